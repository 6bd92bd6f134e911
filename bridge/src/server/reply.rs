//! Replies to a client: an Error reply that says why, and any server message
//! sent.

use axum::extract::ws::{Message, WebSocket};
use solver::wire::{ErrorCode, ServerMessage};

/// Why a client's request could not be met: its Error reply.
pub(super) fn refusal(code: ErrorCode, message: impl Into<String>) -> ServerMessage {
    ServerMessage::Error {
        code,
        message: message.into(),
    }
}

pub(super) async fn send_server_message(
    socket: &mut WebSocket,
    message: &ServerMessage,
) -> Result<(), axum::Error> {
    match message.encode() {
        Ok(bytes) => socket.send(Message::Binary(bytes.into())).await,
        Err(error) => {
            tracing::error!(%error, "cannot encode a reply");
            Ok(())
        }
    }
}
