//! Recordings listed, played, stepped and seeked by one client, and the
//! source changed for everyone.

use anyhow::{Context as _, bail};
use bodycap_tests::bridge::ScratchWebDir;
use futures_util::SinkExt as _;
use solver::wire::{ClientMessage, ErrorCode, ImageDelivery, PlaybackCommand, ServerMessage};
use tokio_tungstenite::tungstenite::Message;

use crate::{
    Socket, command, connect, expect_error, next_message, ping, recorded, stream_info, wait_for,
};

/// A bridge recording from the start, once the recording holds `sets`
/// frame sets. The server, the recording's name and its directory.
pub(super) async fn server_with_a_recording(
    web: &ScratchWebDir,
    sets: u64,
    access: bridge::access::Access,
) -> anyhow::Result<(bridge::RunningServer, String, std::path::PathBuf)> {
    let recordings = web.path().join("recordings");
    let server =
        bodycap_tests::bridge::start_recording(web.path(), 25.0, access, Some(recordings)).await?;
    let dir = server.recording_dir().context("recording from the start")?;
    recorded(&server, sets).await?;
    let name = dir
        .file_name()
        .and_then(|n| n.to_str())
        .context("recording name")?
        .to_owned();
    Ok((server, name, dir))
}

/// The set a command shows, then the status it answers.
pub(super) async fn shown(
    viewer: &mut Socket,
    command: PlaybackCommand,
) -> anyhow::Result<(Option<u64>, u64, bool)> {
    viewer
        .send(Message::Binary(
            ClientMessage::Playback(command).encode().into(),
        ))
        .await?;
    let mut set = None;
    wait_for(viewer, "the playback status", |message| {
        Ok(match message {
            ServerMessage::FrameSet(frame_set) => {
                set = Some(frame_set.sequence);
                None
            }
            ServerMessage::PlaybackStatus {
                position, playing, ..
            } => Some((set, position, playing)),
            _ => None,
        })
    })
    .await
}

/// The list names the one recording; nothing outside the library opens, and
/// playback commands need an open recording.
pub(super) async fn check_listing(
    viewer: &mut Socket,
    name: &str,
    count: usize,
) -> anyhow::Result<()> {
    let ServerMessage::RecordingList(list) = command(viewer, ClientMessage::ListRecordings).await?
    else {
        bail!("no recording list");
    };
    assert_eq!(list.len(), 1);
    assert_eq!(
        (list[0].name.as_str(), list[0].frame_sets),
        (name, count as u64)
    );
    assert_eq!(list[0].camera_count, 3);

    // Nothing outside the library opens.
    for bad in ["../recordings", "/etc", "missing"] {
        let open = ClientMessage::OpenRecording { name: bad.into() };
        viewer.send(Message::Binary(open.encode().into())).await?;
        let message = expect_error(viewer, ErrorCode::Unavailable).await?;
        assert!(
            message.contains(bad) || message.contains("recording"),
            "{message}"
        );
    }
    // Playback commands need an open recording.
    viewer
        .send(Message::Binary(
            ClientMessage::Playback(PlaybackCommand::Pause)
                .encode()
                .into(),
        ))
        .await?;
    expect_error(viewer, ErrorCode::Unavailable).await?;
    Ok(())
}

/// Playing from near the end shows every remaining set at the recorded
/// speed and pauses on the last.
pub(super) async fn check_playing_to_the_end(viewer: &mut Socket, last: u64) -> anyhow::Result<()> {
    // Ten sets before the end: the ten that follow, at the recorded speed.
    assert_eq!(
        shown(viewer, PlaybackCommand::Seek(last - 10)).await?.1,
        last - 10
    );
    let started = std::time::Instant::now();
    viewer
        .send(Message::Binary(
            ClientMessage::Playback(PlaybackCommand::Play)
                .encode()
                .into(),
        ))
        .await?;
    let mut played = Vec::new();
    let position = wait_for(viewer, "the pause at the end", |message| {
        Ok(match message {
            ServerMessage::FrameSet(set) => {
                played.push(set.sequence);
                None
            }
            ServerMessage::PlaybackStatus {
                playing: false,
                position,
                ..
            } => Some(position),
            _ => None,
        })
    })
    .await?;
    assert_eq!(position, last);
    let elapsed = started.elapsed().as_secs_f64();
    assert_eq!(played, (last - 9..=last).collect::<Vec<_>>());
    // Never faster than recorded: nine intervals of 40 ms between the first
    // set and the last (a busy machine may only make it slower).
    assert!(elapsed >= 0.3, "{elapsed} s for 10 sets at 25 Hz");
    // Play at the end starts again from the first set.
    let (first, _, playing) = shown(viewer, PlaybackCommand::Play).await?;
    assert_eq!((first, playing), (Some(0), true));
    let (_, _, playing) = shown(viewer, PlaybackCommand::Pause).await?;
    assert!(!playing);
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
pub(super) async fn recordings_are_listed_and_played_stepped_and_seeked_by_one_client()
-> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-playback")?;
    let (server, name, dir) =
        server_with_a_recording(&web, 20, bridge::access::Access::open()).await?;
    let mut operator = connect(server.local_addr).await?;
    assert!(matches!(
        command(&mut operator, ClientMessage::StopRecording).await?,
        ServerMessage::RecordingStatus {
            recording: false,
            ..
        }
    ));
    let capture = bridge::recording::Capture::open(&dir)?;
    let count = capture.frames.len();
    assert!(count >= 20, "{count} of at least 20 sets on disk");

    let mut viewer = connect(server.local_addr).await?;
    check_listing(&mut viewer, &name, count).await?;

    let open = ClientMessage::OpenRecording { name: name.clone() };
    viewer.send(Message::Binary(open.encode().into())).await?;
    // Its StreamInfo, then the first set.
    let info = stream_info(&mut viewer, |source| source.starts_with("recording")).await?;
    assert!(info.source.contains(&name), "{}", info.source);
    let ServerMessage::FrameSet(first) = next_message(&mut viewer, false).await? else {
        bail!("the recording's first set");
    };
    assert_eq!(first.sequence, 0);
    assert_eq!(first.images[0].image, capture.images(0)?[0]);
    assert!(matches!(
        next_message(&mut viewer, false).await?,
        ServerMessage::PlaybackStatus {
            position: 0,
            playing: true,
            ..
        }
    ));

    let (_, _, playing) = shown(&mut viewer, PlaybackCommand::Pause).await?;
    assert!(!playing);
    assert_eq!(
        shown(&mut viewer, PlaybackCommand::Seek(5)).await?,
        (Some(5), 5, false)
    );
    assert_eq!(
        shown(&mut viewer, PlaybackCommand::Step(-2)).await?,
        (Some(3), 3, false)
    );
    assert_eq!(
        shown(&mut viewer, PlaybackCommand::Step(-100)).await?,
        (Some(0), 0, false)
    );
    let last = count as u64 - 1;
    assert_eq!(
        shown(&mut viewer, PlaybackCommand::Step(1000)).await?,
        (Some(last), last, false)
    );
    viewer
        .send(Message::Binary(
            ClientMessage::Playback(PlaybackCommand::Seek(last + 1))
                .encode()
                .into(),
        ))
        .await?;
    let message = expect_error(&mut viewer, ErrorCode::Malformed).await?;
    assert!(message.contains(&last.to_string()), "{message}");

    check_playing_to_the_end(&mut viewer, last).await?;

    // Back to live: a fresh StreamInfo of the synthetic source.
    viewer
        .send(Message::Binary(ClientMessage::WatchLive.encode().into()))
        .await?;
    let info = stream_info(&mut viewer, |_| true).await?;
    assert_eq!(info.source, "synthetic");
    assert!(matches!(
        next_message(&mut viewer, false).await?,
        ServerMessage::FrameSet(_)
    ));
    server.shutdown().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
pub(super) async fn an_operator_changes_the_source_everyone_watches() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-change-source")?;
    let access = bridge::access::Access::with_tokens("op".into(), "view".into());
    let (server, name, first_recording) = server_with_a_recording(&web, 10, access).await?;
    let addr = server.local_addr;
    let (mut viewer, _) =
        tokio_tungstenite::connect_async(format!("ws://{addr}/ws?token=view")).await?;
    let (mut operator, _) =
        tokio_tungstenite::connect_async(format!("ws://{addr}/ws?token=op")).await?;
    // The operator takes no images: this test reads its socket only for
    // replies, and a client whose socket is full is not read from either
    // (the bridge answers each client's commands in order with its stream).
    let no_images = ClientMessage::Subscribe {
        max_frame_rate_hz: 0.0,
        images: ImageDelivery::None,
        targets: false,
    };
    operator
        .send(Message::Binary(no_images.encode().into()))
        .await?;
    ping(&mut operator, 1).await?;
    let change = ClientMessage::ChangeSource {
        recording: Some(name.clone()),
    };
    viewer.send(Message::Binary(change.encode().into())).await?;
    expect_error(&mut viewer, ErrorCode::Forbidden).await?;
    operator
        .send(Message::Binary(change.encode().into()))
        .await?;
    // The operator first: a refusal comes to it alone.
    for socket in [&mut operator, &mut viewer] {
        let info = stream_info(socket, |source| source.starts_with("replay")).await?;
        assert!(info.source.contains(&name), "{}", info.source);
    }
    assert!(matches!(
        next_message(&mut viewer, false).await?,
        ServerMessage::FrameSet(_)
    ));
    // The recording was closed on the old source and a new one started.
    let second_recording = server.recording_dir().context("still recording")?;
    assert_ne!(second_recording, first_recording);
    assert!(
        bridge::recording::Capture::open(&first_recording)?
            .frames
            .len()
            >= 10
    );

    let back = ClientMessage::ChangeSource { recording: None };
    operator.send(Message::Binary(back.encode().into())).await?;
    stream_info(&mut viewer, |source| source == "synthetic").await?;
    let missing = ClientMessage::ChangeSource {
        recording: Some("no-such".into()),
    };
    operator
        .send(Message::Binary(missing.encode().into()))
        .await?;
    let message = expect_error(&mut operator, ErrorCode::Unavailable).await?;
    assert!(message.contains("no-such"), "{message}");
    ping(&mut viewer, 3).await?;
    server.shutdown().await?;
    Ok(())
}
