//! What only operators may do: start and stop recordings, change the source
//! everyone watches; and the server's recorder.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use solver::wire::{ErrorCode, ServerMessage};

use super::reply::refusal;
use super::state::AppState;
use crate::access::Role;
use crate::source::{RunningSource, SourceKind};

/// Commands only operators may give.
#[derive(Clone, Debug)]
pub(super) enum OperatorCommand {
    StartRecording,
    StopRecording,
    /// A recording of the library to replay to everyone, or `None` for the
    /// bridge's own source.
    ChangeSource(Option<String>),
}

/// [`operate`] on a blocking thread; a refusal is counted.
pub(super) async fn run_command(
    state: &Arc<AppState>,
    role: Role,
    command: OperatorCommand,
) -> Option<ServerMessage> {
    let shared = Arc::clone(state);
    let reply = tokio::task::spawn_blocking(move || operate(&shared, role, command))
        .await
        .unwrap_or_else(|error| {
            Some(refusal(
                ErrorCode::Unavailable,
                format!("the command failed: {error}"),
            ))
        });
    if matches!(reply, Some(ServerMessage::Error { .. })) {
        state.stats.messages_refused.fetch_add(1, Ordering::Relaxed);
    }
    reply
}

/// Carries out `command` for a client of `role` (on a blocking thread: it
/// waits for disks and threads): the reply, if any, or an error saying why
/// not. A changed source needs no reply: every client gets its `StreamInfo`.
fn operate(state: &AppState, role: Role, command: OperatorCommand) -> Option<ServerMessage> {
    if role != Role::Operator {
        return Some(refusal(
            ErrorCode::Forbidden,
            "viewers watch only: recording and changing the source need the operator token",
        ));
    }
    let source = state.sources.borrow().clone();
    let outcome = match command {
        OperatorCommand::ChangeSource(recording) => {
            return change_source(state, recording.as_deref())
                .err()
                .map(|error| refusal(ErrorCode::Unavailable, format!("{error:#}")));
        }
        _ if state.recorder.base.is_none() => {
            return Some(refusal(
                ErrorCode::Unavailable,
                "this bridge was started without --record DIR: it has nowhere to record",
            ));
        }
        OperatorCommand::StartRecording => state
            .recorder
            .start(&source)
            .map(|()| recording_status(true, state.recorder.account())),
        // Closing waits for the queued sets to reach the disk (at most a
        // few seconds of video). The status is the closed recording's final
        // account.
        OperatorCommand::StopRecording => state
            .recorder
            .stop(&source)
            .map(|last| recording_status(false, last)),
    };
    Some(outcome.unwrap_or_else(|error| refusal(ErrorCode::Unavailable, format!("{error:#}"))))
}

/// Replaces the live source: the recording `name` of the library replayed,
/// or the bridge's own source. A running recording is closed on the old
/// source and a new one started on the new.
fn change_source(state: &AppState, name: Option<&str>) -> anyhow::Result<()> {
    let kind = match name {
        None => state.home_source.clone(),
        Some(name) => {
            let library = state.library.as_ref().ok_or_else(|| {
                anyhow::anyhow!("this bridge has no recordings: start it with --record DIR")
            })?;
            SourceKind::Replay(library.resolve(name)?)
        }
    };
    let started = RunningSource::start(kind, state.frame_rate_hz)?;
    let current = state.sources.borrow().clone();
    let was_recording = state.recorder.stop(&current)?.is_some();
    drop(current);
    let replaced = state.sources.send_replace(Arc::new(started));
    tracing::info!(
        source = name.unwrap_or("the bridge's own"),
        "an operator changed the source"
    );
    if was_recording {
        let source = state.sources.borrow().clone();
        state.recorder.start(&source)?;
    }
    // The old source's thread stops when the last client lets go of it.
    drop(replaced);
    Ok(())
}

/// A [`ServerMessage::RecordingStatus`] from a recording's account.
fn recording_status(recording: bool, account: Option<(u64, u64, PathBuf)>) -> ServerMessage {
    let (written, lost, dir) = account.unwrap_or((0, 0, PathBuf::new()));
    ServerMessage::RecordingStatus {
        recording,
        frame_sets_written: written,
        frame_sets_lost: lost,
        directory: dir.display().to_string(),
    }
}
