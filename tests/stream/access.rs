//! Tokens, roles and origins, and the operator's control of the recording.

use anyhow::{Context as _, bail};
use bodycap_tests::bridge::ScratchWebDir;
use solver::wire::{ClientMessage, ErrorCode, ServerMessage};
use tokio_tungstenite::tungstenite::client::IntoClientRequest as _;

use crate::{command, connect, next_message, ping, recorded, refused_status};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
pub(super) async fn tokens_roles_and_origins_are_enforced() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-access")?;
    let access =
        bridge::access::Access::with_tokens("operator-token".into(), "viewer-token".into());
    let server = bodycap_tests::bridge::start_with_access(web.path(), 25.0, access).await?;
    let addr = server.local_addr;
    assert_eq!(refused_status(&format!("ws://{addr}/ws"), None).await?, 401);
    assert_eq!(
        refused_status(&format!("ws://{addr}/ws?token=guess"), None).await?,
        401
    );
    assert_eq!(
        refused_status(
            &format!("ws://{addr}/ws?token=operator-token"),
            Some("https://evil.example")
        )
        .await?,
        403
    );
    // A viewer watches but may not record.
    let (mut viewer, _) =
        tokio_tungstenite::connect_async(format!("ws://{addr}/ws?token=viewer-token")).await?;
    assert!(matches!(
        next_message(&mut viewer, false).await?,
        ServerMessage::StreamInfo(_)
    ));
    match command(&mut viewer, ClientMessage::StartRecording).await? {
        ServerMessage::Error {
            code: ErrorCode::Forbidden,
            message,
        } => {
            assert!(message.contains("operator"), "{message}");
        }
        other => bail!("a viewer's command: {other:?}"),
    }
    ping(&mut viewer, 3).await?;
    // The operator may, but this bridge has nowhere to record; the page's
    // own origin passes.
    let mut request = format!("ws://{addr}/ws?token=operator-token").into_client_request()?;
    request
        .headers_mut()
        .insert("Origin", format!("http://{addr}").parse()?);
    let (mut operator, _) = tokio_tungstenite::connect_async(request).await?;
    match command(&mut operator, ClientMessage::StartRecording).await? {
        ServerMessage::Error {
            code: ErrorCode::Unavailable,
            message,
        } => {
            assert!(message.contains("--record"), "{message}");
        }
        other => bail!("recording without --record: {other:?}"),
    }
    assert_eq!(
        server
            .stats
            .connections_refused
            .load(std::sync::atomic::Ordering::Relaxed),
        3
    );
    server.shutdown().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
pub(super) async fn an_operator_stops_and_restarts_the_recording() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-record")?;
    let recordings = web.path().join("recordings");
    let server = bodycap_tests::bridge::start_recording(
        web.path(),
        25.0,
        bridge::access::Access::open(),
        Some(recordings.clone()),
    )
    .await?;
    let first = server.recording_dir().context("recording from the start")?;
    let mut operator = connect(server.local_addr).await?;
    recorded(&server, 10).await?;
    match command(&mut operator, ClientMessage::StopRecording).await? {
        ServerMessage::RecordingStatus {
            recording: false, ..
        } => {}
        other => bail!("after stopping: {other:?}"),
    }
    // Stopping writes every queued set.
    let written = bridge::recording::Capture::open(&first)?.frames.len();
    assert!(written >= 10, "{written} of at least 10 frame sets on disk");
    let second = match command(&mut operator, ClientMessage::StartRecording).await? {
        ServerMessage::RecordingStatus {
            recording: true,
            directory,
            ..
        } => std::path::PathBuf::from(directory),
        other => bail!("after starting: {other:?}"),
    };
    assert_ne!(second, first);
    recorded(&server, 5).await?;
    // Shutting down closes the recording with every queued set written.
    server.shutdown().await?;
    let again = bridge::recording::Capture::open(&second)?;
    assert!(
        again.frames.len() >= 5 && again.skipped.is_empty(),
        "{:?}",
        again.skipped
    );
    Ok(())
}
