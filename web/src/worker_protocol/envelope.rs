//! The messages as they travel: `[header JSON, payload]`, the payload's
//! buffers transferred (see [`super`]).

use serde::Serialize;
use serde::de::DeserializeOwned;
use solver::GrayImage;
use wasm_bindgen::{JsCast, JsValue};
use web_sys::{DedicatedWorkerGlobalScope, Worker};

/// What was wrong with a message.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// Not the `[header, payload]` array.
    #[error("a message is an array [header JSON, payload]; this one is {0}")]
    NotAnEnvelope(&'static str),
    /// The header is not a message of this direction.
    #[error("a bad message: {0}")]
    Header(#[from] serde_json::Error),
    /// The payload lacks what the header says it carries.
    #[error("the payload: {0}")]
    Payload(String),
    /// The browser refused to post it.
    #[error("cannot post the message: {0}")]
    Post(String),
}

/// Where messages are posted: the page's worker, or the worker's scope.
pub trait Port {
    /// Posts `message`, moving the buffers in `transfer`.
    ///
    /// # Errors
    /// The browser's, when it cannot clone the message.
    fn post_with_transfer(&self, message: &JsValue, transfer: &JsValue) -> Result<(), JsValue>;
}

impl Port for Worker {
    fn post_with_transfer(&self, message: &JsValue, transfer: &JsValue) -> Result<(), JsValue> {
        self.post_message_with_transfer(message, transfer)
    }
}

impl Port for DedicatedWorkerGlobalScope {
    fn post_with_transfer(&self, message: &JsValue, transfer: &JsValue) -> Result<(), JsValue> {
        self.post_message_with_transfer(message, transfer)
    }
}

/// The binary parts beside a message, and the buffers they move.
pub struct Payload {
    value: JsValue,
    transfer: js_sys::Array,
}

impl Payload {
    /// No payload.
    #[must_use]
    pub fn none() -> Self {
        Self {
            value: JsValue::UNDEFINED,
            transfer: js_sys::Array::new(),
        }
    }

    /// An object, to be filled with [`Self::set`] and [`Self::typed`].
    #[must_use]
    pub fn object() -> Self {
        Self {
            value: js_sys::Object::new().into(),
            transfer: js_sys::Array::new(),
        }
    }

    /// Images' pixels, an array of `Uint8Array`s (transferred).
    #[must_use]
    pub fn images<'a>(images: impl IntoIterator<Item = &'a GrayImage>) -> Self {
        let list = js_sys::Array::new();
        let transfer = js_sys::Array::new();
        for image in images {
            let pixels = js_sys::Uint8Array::from(image.pixels());
            transfer.push(&pixels.buffer());
            list.push(&pixels);
        }
        Self {
            value: list.into(),
            transfer,
        }
    }

    /// Bytes, one `Uint8Array` (transferred).
    #[must_use]
    pub fn bytes(bytes: &[u8]) -> Self {
        let array = js_sys::Uint8Array::from(bytes);
        Self {
            transfer: js_sys::Array::of1(&array.buffer()),
            value: array.into(),
        }
    }

    /// Field `name` of an object payload.
    pub fn set(&self, name: &str, value: &JsValue) {
        if js_sys::Reflect::set(&self.value, &JsValue::from_str(name), value).is_err() {
            web_sys::console::warn_1(&format!("bodycap: cannot set the payload's {name}").into());
        }
    }

    /// Field `name` of an object payload, a typed array whose buffer moves
    /// with the message.
    pub fn typed(&self, name: &str, array: impl Into<js_sys::Object>) {
        let array = array.into();
        self.set(name, &array);
        if let Ok(buffer) = js_sys::Reflect::get(&array, &JsValue::from_str("buffer")) {
            self.transfer.push(&buffer);
        }
    }
}

/// Posts `message` with `payload` beside it (see the module documentation).
///
/// # Errors
/// The message cannot be written as JSON, or the browser refused it.
pub fn post<M: Serialize>(
    port: &impl Port,
    message: &M,
    payload: Payload,
) -> Result<(), ProtocolError> {
    // Posted, the payload's buffers are gone: it is consumed.
    let Payload { value, transfer } = payload;
    let header = serde_json::to_string(message)?;
    let envelope = js_sys::Array::of2(&JsValue::from_str(&header), &value);
    port.post_with_transfer(&envelope, &transfer)
        .map_err(|e| ProtocolError::Post(format!("{e:?}")))
}

/// Posts `message` and its payload, or logs why it could not be.
pub fn post_or_warn<M: Serialize>(port: &impl Port, message: &M, payload: Payload) {
    if let Err(error) = post(port, message, payload) {
        web_sys::console::warn_1(&format!("bodycap: {error}").into());
    }
}

/// A posted message read back: its header and its payload (`undefined`
/// where it has none).
///
/// # Errors
/// Not an envelope, or a header that is not a message `M`.
pub fn receive<M: DeserializeOwned>(data: &JsValue) -> Result<(M, JsValue), ProtocolError> {
    let envelope = data
        .dyn_ref::<js_sys::Array>()
        .ok_or(ProtocolError::NotAnEnvelope("no array"))?;
    let header = envelope
        .get(0)
        .as_string()
        .ok_or(ProtocolError::NotAnEnvelope("without a header string"))?;
    Ok((serde_json::from_str(&header)?, envelope.get(1)))
}

/// The images of a payload of [`Payload::images`], one per `sizes`.
///
/// # Errors
/// Not as many images as sizes, or pixels that do not fill their size.
pub fn images_of(payload: &JsValue, sizes: &[[u32; 2]]) -> Result<Vec<GrayImage>, ProtocolError> {
    let list = payload
        .dyn_ref::<js_sys::Array>()
        .ok_or_else(|| ProtocolError::Payload("no list of images".into()))?;
    if list.length() as usize != sizes.len() {
        return Err(ProtocolError::Payload(format!(
            "{} images for {} sizes",
            list.length(),
            sizes.len()
        )));
    }
    sizes
        .iter()
        .zip(list.iter())
        .enumerate()
        .map(|(k, (&[width, height], pixels))| {
            let pixels = pixels
                .dyn_into::<js_sys::Uint8Array>()
                .map_err(|_| ProtocolError::Payload(format!("image {k} is not pixels")))?
                .to_vec();
            GrayImage::from_pixels(width, height, pixels)
                .map_err(|e| ProtocolError::Payload(format!("image {k}: {e}")))
        })
        .collect()
}

/// Field `name` of an object payload, as a `T`.
///
/// # Errors
/// No such field, or not a `T`.
pub fn field<T: JsCast>(payload: &JsValue, name: &str) -> Result<T, ProtocolError> {
    js_sys::Reflect::get(payload, &JsValue::from_str(name))
        .ok()
        .and_then(|value| value.dyn_into::<T>().ok())
        .ok_or_else(|| ProtocolError::Payload(format!("no {name} of the expected type")))
}
