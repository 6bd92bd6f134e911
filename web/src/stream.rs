//! The WebSocket connection to the bridge.
//!
//! Every binary message is decoded with [`solver::wire::ServerMessage::decode`]
//! and handed to the owner; a message that does not decode is reported, not
//! fatal. The owner decides about reconnecting when the socket closes.

use solver::wire::{ClientMessage, ServerMessage, WireError};
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{BinaryType, CloseEvent, MessageEvent, WebSocket};

/// What the connection tells its owner.
pub enum StreamEvent {
    /// The socket is open.
    Opened,
    /// A message arrived and decoded.
    Message(ServerMessage),
    /// A message arrived that does not decode.
    BadMessage(WireError),
    /// The socket closed (or could not open), with the close code and reason.
    Closed {
        /// WebSocket close code (1006: closed without a close frame).
        code: u16,
        /// The peer's reason, possibly empty.
        reason: String,
    },
}

/// An open or opening connection; dropping it closes the socket.
pub struct Stream {
    socket: WebSocket,
    _on_open: Closure<dyn FnMut()>,
    _on_message: Closure<dyn FnMut(MessageEvent)>,
    _on_close: Closure<dyn FnMut(CloseEvent)>,
}

impl Stream {
    /// Opens a connection to `url`; `handler` receives every event.
    pub fn connect(url: &str, handler: impl Fn(StreamEvent) + 'static) -> Result<Self, JsValue> {
        let socket = WebSocket::new(url)?;
        socket.set_binary_type(BinaryType::Arraybuffer);
        let handler = std::rc::Rc::new(handler);

        let on_open = {
            let handler = handler.clone();
            Closure::<dyn FnMut()>::new(move || handler(StreamEvent::Opened))
        };
        let on_message = {
            let handler = handler.clone();
            Closure::<dyn FnMut(MessageEvent)>::new(move |event: MessageEvent| {
                let Ok(buffer) = event.data().dyn_into::<js_sys::ArrayBuffer>() else {
                    handler(StreamEvent::BadMessage(WireError::Invalid {
                        field: "message",
                        reason: "a text message arrived; the protocol is binary".into(),
                    }));
                    return;
                };
                let bytes = js_sys::Uint8Array::new(&buffer).to_vec();
                handler(match ServerMessage::decode(&bytes) {
                    Ok(message) => StreamEvent::Message(message),
                    Err(error) => StreamEvent::BadMessage(error),
                });
            })
        };
        let on_close = Closure::<dyn FnMut(CloseEvent)>::new(move |event: CloseEvent| {
            handler(StreamEvent::Closed {
                code: event.code(),
                reason: event.reason(),
            });
        });
        socket.set_onopen(Some(on_open.as_ref().unchecked_ref()));
        socket.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
        socket.set_onclose(Some(on_close.as_ref().unchecked_ref()));
        Ok(Self {
            socket,
            _on_open: on_open,
            _on_message: on_message,
            _on_close: on_close,
        })
    }

    /// Sends a message to the bridge.
    pub fn send(&self, message: &ClientMessage) -> Result<(), JsValue> {
        self.socket.send_with_u8_array(&message.encode())
    }
}

impl Drop for Stream {
    fn drop(&mut self) {
        self.socket.set_onopen(None);
        self.socket.set_onmessage(None);
        self.socket.set_onclose(None);
        let _ = self.socket.close();
    }
}
