//! A client's own playback of a recording of the library: listing, opening,
//! playing, pausing, stepping and seeking, without touching what the others
//! see.

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use axum::extract::ws::{Message, WebSocket};
use bytes::Bytes;
use solver::GrayImage;
use solver::wire::{
    CameraImage, ErrorCode, FrameSet, ImageDelivery, PlaybackCommand, ServerMessage,
};

use super::preferences::ClientPreferences;
use super::reply::{refusal, send_server_message};
use super::state::AppState;
use crate::recording::{Capture, Library};

/// A client's own playback of a recording.
pub(super) struct Playback {
    name: String,
    capture: Arc<Capture>,
    /// Index of the set shown last.
    position: usize,
    pub(super) playing: bool,
    /// When the next set is due, while playing.
    pub(super) due: tokio::time::Instant,
}

impl Playback {
    /// Time from set `index` to the next one, as recorded.
    fn interval_after(&self, index: usize) -> Duration {
        let frames = &self.capture.frames;
        match (frames.get(index), frames.get(index + 1)) {
            (Some(a), Some(b)) => {
                Duration::from_micros(b.capture_time_us.saturating_sub(a.capture_time_us))
            }
            _ => Duration::ZERO,
        }
    }

    fn status(&self) -> ServerMessage {
        ServerMessage::PlaybackStatus {
            name: self.name.clone(),
            position: self.position as u64,
            frame_sets: self.capture.frames.len() as u64,
            playing: self.playing,
        }
    }
}

/// A client's request about what it watches (any role).
pub(super) enum WatchRequest {
    List,
    Open(String),
    Control(PlaybackCommand),
    Live,
}

/// Reads set `index` of a recording and makes what the client asked for of
/// it, in sending order (on a blocking thread: it reads files).
async fn recorded_messages(
    capture: &Arc<Capture>,
    index: usize,
    preferences: &ClientPreferences,
) -> Result<Vec<Bytes>, String> {
    let capture = Arc::clone(capture);
    let products = preferences.products();
    let full = preferences.images == ImageDelivery::Full;
    tokio::task::spawn_blocking(move || {
        let images = capture.images(index).map_err(|e| format!("{e:#}"))?;
        let first_us = capture.frames.first().map_or(0, |f| f.capture_time_us);
        let time_us = capture
            .frames
            .get(index)
            .map_or(0, |f| f.capture_time_us.saturating_sub(first_us));
        let sequence = index as u64;
        let images: Vec<(u8, GrayImage)> = images
            .into_iter()
            .enumerate()
            .map(|(camera, image)| (camera as u8, image))
            .collect();
        let mut messages = Vec::new();
        for product in products {
            messages.push(
                crate::products::make(product, sequence, time_us, &images)
                    .map_err(|e| e.to_string())?,
            );
        }
        if full {
            let set = FrameSet {
                sequence,
                capture_time_us: time_us,
                images: images
                    .into_iter()
                    .map(|(camera_index, image)| CameraImage {
                        camera_index,
                        image,
                    })
                    .collect(),
            };
            messages.push(set.encode().map_err(|e| e.to_string())?.into());
        }
        Ok(messages)
    })
    .await
    .map_err(|error| error.to_string())?
}

/// Shows set `index` of the client's recording.
async fn show(
    socket: &mut WebSocket,
    preferences: &ClientPreferences,
    playback: &mut Playback,
    index: usize,
) -> Result<(), axum::Error> {
    playback.position = index;
    match recorded_messages(&playback.capture, index, preferences).await {
        Ok(messages) => {
            for message in messages {
                socket.send(Message::Binary(message)).await?;
            }
            Ok(())
        }
        Err(error) => {
            let message = format!("recording {}: set {index}: {error}", playback.name);
            send_server_message(socket, &refusal(ErrorCode::Unavailable, message)).await
        }
    }
}

/// The next set of a playing recording, or the end: paused on the last set.
pub(super) async fn advance(
    socket: &mut WebSocket,
    preferences: &ClientPreferences,
    playback: &mut Playback,
) -> Result<(), axum::Error> {
    let next = playback.position + 1;
    if next >= playback.capture.frames.len() {
        playback.playing = false;
        return send_server_message(socket, &playback.status()).await;
    }
    playback.due += playback.interval_after(next);
    show(socket, preferences, playback, next).await
}

/// Lists, opens and plays recordings for one client.
pub(super) async fn watch_request(
    socket: &mut WebSocket,
    state: &AppState,
    preferences: &ClientPreferences,
    playback: &mut Option<Playback>,
    request: WatchRequest,
) -> Result<(), axum::Error> {
    let no_library = || {
        refusal(
            ErrorCode::Unavailable,
            "this bridge has no recordings to show: start it with --record DIR (or --replay REC)",
        )
    };
    match request {
        WatchRequest::List => {
            let reply = match state.library.clone() {
                None => no_library(),
                Some(library) => tokio::task::spawn_blocking(move || library.list())
                    .await
                    .map_err(anyhow::Error::from)
                    .and_then(|listed| listed)
                    .map_or_else(
                        |e| refusal(ErrorCode::Unavailable, format!("{e:#}")),
                        ServerMessage::RecordingList,
                    ),
            };
            send_server_message(socket, &reply).await
        }
        WatchRequest::Open(name) => {
            let Some(library) = state.library.clone() else {
                return send_server_message(socket, &no_library()).await;
            };
            open_recording(socket, preferences, playback, library, name).await
        }
        WatchRequest::Control(command) => {
            control_playback(socket, preferences, playback.as_mut(), command).await
        }
        WatchRequest::Live => {
            *playback = None;
            let info = state.sources.borrow().stream_info.clone();
            socket.send(Message::Binary(info)).await
        }
    }
}

/// Opens recording `name` of `library` for this client alone and shows its
/// first set, playing.
async fn open_recording(
    socket: &mut WebSocket,
    preferences: &ClientPreferences,
    playback: &mut Option<Playback>,
    library: Library,
    name: String,
) -> Result<(), axum::Error> {
    let opened = {
        let name = name.clone();
        tokio::task::spawn_blocking(move || {
            let dir = library.resolve(&name)?;
            let capture = Capture::open(&dir)?;
            capture
                .verify()
                .with_context(|| format!("recording {name:?} cannot be played"))?;
            let info = crate::source::capture_stream_info(&capture, &name)?;
            Ok((capture, info))
        })
        .await
        .map_err(anyhow::Error::from)
        .and_then(|opened| opened)
    };
    let (capture, info) = match opened {
        Ok(opened) => opened,
        Err(error) => {
            let reply = refusal(ErrorCode::Unavailable, format!("{error:#}"));
            return send_server_message(socket, &reply).await;
        }
    };
    socket.send(Message::Binary(info)).await?;
    let mut opened = Playback {
        name,
        capture: Arc::new(capture),
        position: 0,
        playing: true,
        due: tokio::time::Instant::now(),
    };
    opened.due += opened.interval_after(0);
    show(socket, preferences, &mut opened, 0).await?;
    send_server_message(socket, &opened.status()).await?;
    *playback = Some(opened);
    Ok(())
}

/// Carries out a playback command on the client's open recording.
async fn control_playback(
    socket: &mut WebSocket,
    preferences: &ClientPreferences,
    playback: Option<&mut Playback>,
    command: PlaybackCommand,
) -> Result<(), axum::Error> {
    let Some(playback) = playback else {
        let reply = refusal(
            ErrorCode::Unavailable,
            "no recording is open: send OpenRecording first",
        );
        return send_server_message(socket, &reply).await;
    };
    let last = playback.capture.frames.len() - 1;
    match command {
        PlaybackCommand::Play => {
            if !playback.playing {
                playback.playing = true;
                if playback.position >= last {
                    show(socket, preferences, playback, 0).await?;
                }
                playback.due =
                    tokio::time::Instant::now() + playback.interval_after(playback.position);
            }
        }
        PlaybackCommand::Pause => playback.playing = false,
        PlaybackCommand::Step(sets) => {
            playback.playing = false;
            let target = (playback.position as i64)
                .saturating_add(sets)
                .clamp(0, last as i64) as usize;
            show(socket, preferences, playback, target).await?;
        }
        PlaybackCommand::Seek(index) => {
            if index > last as u64 {
                let reply = refusal(
                    ErrorCode::Malformed,
                    format!(
                        "seek to set {index}: recording {} has sets 0 to {last}",
                        playback.name
                    ),
                );
                return send_server_message(socket, &reply).await;
            }
            playback.playing = false;
            show(socket, preferences, playback, index as usize).await?;
        }
    }
    send_server_message(socket, &playback.status()).await
}
