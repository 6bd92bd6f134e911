//! One client's connection: the live stream as the client asked for it, its
//! messages answered or refused, and the close handshake.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::extract::ws::{CloseFrame, Message, WebSocket};
use solver::wire::{
    CLOSE_MESSAGE_TOO_BIG, CLOSE_PROTOCOL_ERROR, ClientMessage, ErrorCode, ImageDelivery,
    MAX_CLIENT_MESSAGE_BYTES, MAX_CLOSE_REASON_BYTES, ServerMessage, WireError, truncate_utf8,
};
use tokio::sync::broadcast;

use super::operator::{OperatorCommand, run_command};
use super::playback::{Playback, WatchRequest, advance, watch_request};
use super::preferences::{ClientPreferences, min_interval_us};
use super::reply::send_server_message;
use super::state::AppState;
use crate::access::Role;

pub(super) async fn run_client(
    mut socket: WebSocket,
    state: Arc<AppState>,
    role: Role,
) -> Result<&'static str, axum::Error> {
    let mut sources = state.sources.subscribe();
    let mut frames = {
        let source = sources.borrow_and_update().clone();
        socket
            .send(Message::Binary(source.stream_info.clone()))
            .await?;
        source.frames.subscribe()
    };
    let mut stopping = state.stopping.clone();
    let mut preferences = ClientPreferences {
        min_interval_us: 0,
        last_sent_us: None,
        images: ImageDelivery::Full,
        targets: false,
    };
    let mut playback: Option<Playback> = None;
    loop {
        let next_due = playback.as_ref().and_then(|p| p.playing.then_some(p.due));
        tokio::select! {
            // The only change ever made is to `true`.
            Ok(()) = stopping.changed() => {
                close(&mut socket, CLOSE_GOING_AWAY, "the bridge is shutting down").await;
                return Ok("server shutdown");
            }
            Ok(()) = sources.changed() => {
                let source = sources.borrow_and_update().clone();
                frames = source.frames.subscribe();
                if playback.is_none() {
                    socket.send(Message::Binary(source.stream_info.clone())).await?;
                }
            }
            published = frames.recv(), if playback.is_none() => match published {
                Ok(published) => {
                    if preferences.wants(published.capture_time_us) {
                        deliver_live(&mut socket, &state, &preferences, &published).await?;
                        state.stats.frame_sets_sent.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Err(broadcast::error::RecvError::Lagged(count)) => {
                    state.stats.frame_sets_dropped.fetch_add(count, Ordering::Relaxed);
                }
                Err(broadcast::error::RecvError::Closed) => {
                    // A source an operator replaced ends; the new one is
                    // already in `sources`.
                    if sources.has_changed().unwrap_or(false) {
                        continue;
                    }
                    close(&mut socket, CLOSE_GOING_AWAY, "the source stopped").await;
                    return Ok("source stopped");
                }
            },
            () = sleep_until_due(next_due) => {
                if let Some(playback) = playback.as_mut() {
                    advance(&mut socket, &preferences, playback).await?;
                }
            }
            incoming = socket.recv() => {
                let Some(incoming) = incoming else { return Ok("closed by client") };
                match handle_incoming(incoming?, &mut preferences) {
                    Reply::Nothing => {}
                    Reply::Send(message) => send_server_message(&mut socket, &message).await?,
                    Reply::Command(command) => {
                        if let Some(reply) = run_command(&state, role, command).await {
                            send_server_message(&mut socket, &reply).await?;
                        }
                    }
                    Reply::Watch(request) => {
                        let leaving_playback = matches!(request, WatchRequest::Live) && playback.is_some();
                        watch_request(&mut socket, &state, &preferences, &mut playback, request).await?;
                        if leaving_playback {
                            // Fresh from the newest set, not the queue left behind.
                            let source = sources.borrow_and_update().clone();
                            frames = source.frames.subscribe();
                        }
                    }
                    Reply::Refuse { code, message, close_with } => {
                        state.stats.messages_refused.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(?code, message, "refused a client message");
                        if let Some(close_code) = close_with {
                            if close_code != CLOSE_MESSAGE_TOO_BIG {
                                let error = ServerMessage::Error { code, message: message.clone() };
                                send_server_message(&mut socket, &error).await?;
                            }
                            close(&mut socket, close_code, &message).await;
                            return Ok("closed by server after a refused message");
                        }
                        send_server_message(&mut socket, &ServerMessage::Error { code, message })
                            .await?;
                    }
                    Reply::Closed => return Ok("closed by client"),
                }
            }
        }
    }
}

/// Sleeps until `due`, or forever when there is nothing due.
async fn sleep_until_due(due: Option<tokio::time::Instant>) {
    match due {
        Some(due) => tokio::time::sleep_until(due).await,
        None => std::future::pending().await,
    }
}

/// Sends a live set as the client asked: targets, then the full images or a
/// preview (shared with every other client asking the same).
async fn deliver_live(
    socket: &mut WebSocket,
    state: &AppState,
    preferences: &ClientPreferences,
    published: &crate::source::PublishedFrameSet,
) -> Result<(), axum::Error> {
    for product in preferences.products() {
        match state
            .products
            .get(
                product,
                published.sequence,
                published.capture_time_us,
                &published.images,
            )
            .await
        {
            Ok(bytes) => socket.send(Message::Binary(bytes)).await?,
            Err(error) => {
                tracing::warn!(%error, sequence = published.sequence, "a product was not sent");
            }
        }
    }
    if preferences.images == ImageDelivery::Full {
        socket
            .send(Message::Binary(published.message.clone()))
            .await?;
    }
    Ok(())
}

enum Reply {
    Nothing,
    Send(ServerMessage),
    /// Needs the operator's role.
    Command(OperatorCommand),
    /// About what this client watches.
    Watch(WatchRequest),
    Refuse {
        code: ErrorCode,
        message: String,
        close_with: Option<u16>,
    },
    Closed,
}

fn handle_incoming(incoming: Message, preferences: &mut ClientPreferences) -> Reply {
    let bytes = match incoming {
        Message::Binary(bytes) => bytes,
        Message::Text(text) => {
            if text.len() > MAX_CLIENT_MESSAGE_BYTES {
                return too_big(text.len());
            }
            return Reply::Refuse {
                code: ErrorCode::NotBinary,
                message: "text messages are not part of the bodycap protocol; \
                          send binary messages as solver::wire specifies"
                    .into(),
                close_with: None,
            };
        }
        Message::Ping(_) | Message::Pong(_) => return Reply::Nothing,
        Message::Close(_) => return Reply::Closed,
    };
    if bytes.len() > MAX_CLIENT_MESSAGE_BYTES {
        return too_big(bytes.len());
    }
    match ClientMessage::decode(&bytes) {
        Ok(ClientMessage::Ping { nonce }) => Reply::Send(ServerMessage::Pong { nonce }),
        Ok(ClientMessage::StartRecording) => Reply::Command(OperatorCommand::StartRecording),
        Ok(ClientMessage::StopRecording) => Reply::Command(OperatorCommand::StopRecording),
        Ok(ClientMessage::ChangeSource { recording }) => {
            Reply::Command(OperatorCommand::ChangeSource(recording))
        }
        Ok(ClientMessage::ListRecordings) => Reply::Watch(WatchRequest::List),
        Ok(ClientMessage::OpenRecording { name }) => Reply::Watch(WatchRequest::Open(name)),
        Ok(ClientMessage::Playback(command)) => Reply::Watch(WatchRequest::Control(command)),
        Ok(ClientMessage::WatchLive) => Reply::Watch(WatchRequest::Live),
        Ok(ClientMessage::Subscribe {
            max_frame_rate_hz,
            images,
            targets,
        }) => {
            preferences.min_interval_us = min_interval_us(max_frame_rate_hz);
            preferences.images = images;
            preferences.targets = targets;
            Reply::Nothing
        }
        Err(error @ WireError::UnsupportedVersion { .. }) => Reply::Refuse {
            code: error.code(),
            message: error.to_string(),
            close_with: Some(CLOSE_PROTOCOL_ERROR),
        },
        Err(error) => Reply::Refuse {
            code: error.code(),
            message: error.to_string(),
            close_with: None,
        },
    }
}

fn too_big(length: usize) -> Reply {
    Reply::Refuse {
        code: ErrorCode::TooLarge,
        message: format!(
            "message of {length} bytes exceeds the {MAX_CLIENT_MESSAGE_BYTES}-byte limit"
        ),
        close_with: Some(CLOSE_MESSAGE_TOO_BIG),
    }
}

/// WebSocket close code for an endpoint going away (RFC 6455).
const CLOSE_GOING_AWAY: u16 = 1001;

/// How long a close handshake may take before the connection is dropped.
const CLOSE_TIMEOUT: Duration = Duration::from_secs(2);

async fn close(socket: &mut WebSocket, code: u16, reason: &str) {
    let frame = CloseFrame {
        code,
        reason: truncate_utf8(reason, MAX_CLOSE_REASON_BYTES).into(),
    };
    // The closing handshake (RFC 6455, 7.1.1): send our close frame, then read
    // until the client's answers, so that neither end sees a reset.
    let handshake = async {
        socket.send(Message::Close(Some(frame))).await?;
        while let Some(message) = socket.recv().await {
            if matches!(message?, Message::Close(_)) {
                break;
            }
        }
        Ok::<(), axum::Error>(())
    };
    let _ = tokio::time::timeout(CLOSE_TIMEOUT, handshake).await;
}
