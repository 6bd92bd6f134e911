//! The bridge's stream over a real WebSocket: what a client receives, and how
//! the bridge answers bad input without failing anyone else.

use std::time::Duration;

use anyhow::{Context as _, bail};
use bodycap_tests::bridge::{ScratchWebDir, start};
use futures_util::{SinkExt as _, StreamExt as _};
use solver::wire::{
    CLOSE_MESSAGE_TOO_BIG, CLOSE_PROTOCOL_ERROR, ClientMessage, ErrorCode, ImageDelivery,
    MAX_CLIENT_MESSAGE_BYTES, PlaybackCommand, ServerMessage,
};
use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest as _;

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// How long one message may take to come.
const PATIENCE: Duration = Duration::from_secs(10);
/// How long a whole wait may take, however many other messages come
/// meanwhile (a wait that skips the stream would otherwise never end when
/// what it waits for never comes).
const WAIT_LIMIT: Duration = Duration::from_mins(1);

async fn connect(addr: std::net::SocketAddr) -> anyhow::Result<Socket> {
    let (socket, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws")).await?;
    Ok(socket)
}

/// The next bodycap message; when `skip_stream`, the next reply (none of
/// `StreamInfo`, `FrameSet`, `PreviewSet`, `TargetSet`).
async fn next_message(socket: &mut Socket, skip_stream: bool) -> anyhow::Result<ServerMessage> {
    loop {
        let message = tokio::time::timeout(PATIENCE, socket.next())
            .await
            .context("no message within the patience")?
            .context("stream ended")??;
        match message {
            Message::Binary(bytes) => {
                let decoded = ServerMessage::decode(&bytes)?;
                let is_stream = matches!(
                    decoded,
                    ServerMessage::FrameSet(_)
                        | ServerMessage::StreamInfo(_)
                        | ServerMessage::PreviewSet(_)
                        | ServerMessage::TargetSet(_)
                );
                if skip_stream && is_stream {
                    continue;
                }
                return Ok(decoded);
            }
            Message::Ping(_) | Message::Pong(_) => {}
            other => bail!("unexpected {other:?}"),
        }
    }
}

/// The close frame the server sends next, skipping other messages.
async fn next_close(socket: &mut Socket) -> anyhow::Result<(u16, String)> {
    loop {
        let message = tokio::time::timeout(PATIENCE, socket.next())
            .await
            .context("no close within the patience")?
            .context("stream ended without a close frame")??;
        if let Message::Close(frame) = message {
            let frame = frame.context("close without a code")?;
            return Ok((u16::from(frame.code), frame.reason.to_string()));
        }
    }
}

async fn ping(socket: &mut Socket, nonce: u64) -> anyhow::Result<()> {
    socket
        .send(Message::Binary(
            ClientMessage::Ping { nonce }.encode().into(),
        ))
        .await?;
    match next_message(socket, true).await? {
        ServerMessage::Pong { nonce: echoed } if echoed == nonce => Ok(()),
        other => bail!("expected Pong {nonce}, got {other:?}"),
    }
}

async fn expect_error(socket: &mut Socket, expected: ErrorCode) -> anyhow::Result<String> {
    match next_message(socket, true).await? {
        ServerMessage::Error { code, message } if code == expected => Ok(message),
        other => bail!("expected an Error {expected:?}, got {other:?}"),
    }
}

/// Reads messages until `pick` takes one, within [`WAIT_LIMIT`] in all. An
/// Error reply fails the wait: it answers what was waited for.
async fn wait_for<T>(
    socket: &mut Socket,
    what: &str,
    mut pick: impl FnMut(ServerMessage) -> anyhow::Result<Option<T>>,
) -> anyhow::Result<T> {
    let waited = tokio::time::timeout(WAIT_LIMIT, async {
        loop {
            match next_message(socket, false).await? {
                ServerMessage::Error { code, message } => {
                    bail!("waiting for {what}: Error {code:?}: {message}")
                }
                message => {
                    if let Some(picked) = pick(message)? {
                        return Ok(picked);
                    }
                }
            }
        }
    })
    .await;
    waited.with_context(|| format!("no {what} within {WAIT_LIMIT:?}"))?
}

/// The next `count` frame sets' sequence numbers, checked to rise.
async fn frame_sets(socket: &mut Socket, count: usize) -> anyhow::Result<Vec<u64>> {
    let mut sequences: Vec<u64> = Vec::with_capacity(count);
    wait_for(socket, &format!("{count} frame sets"), |message| {
        if let ServerMessage::FrameSet(set) = message {
            if let Some(&last) = sequences.last() {
                anyhow::ensure!(set.sequence > last, "set {} after {last}", set.sequence);
            }
            sequences.push(set.sequence);
        }
        Ok((sequences.len() == count).then(|| std::mem::take(&mut sequences)))
    })
    .await
}

/// The next `StreamInfo` whose source `accept`s.
async fn stream_info(
    socket: &mut Socket,
    accept: impl Fn(&str) -> bool,
) -> anyhow::Result<solver::wire::StreamInfo> {
    wait_for(socket, "the new source's StreamInfo", |message| {
        Ok(match message {
            ServerMessage::StreamInfo(info) if accept(&info.source) => Some(info),
            _ => None,
        })
    })
    .await
}

/// Waits until the running recording holds at least `count` frame sets on
/// disk (however slowly a busy machine makes them).
async fn recorded(server: &bridge::RunningServer, count: u64) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    loop {
        let written = server.recorded_sets().context("no recording runs")?;
        if written >= count {
            return Ok(());
        }
        if started.elapsed() > WAIT_LIMIT {
            bail!("the recording wrote {written} of {count} frame sets in {WAIT_LIMIT:?}");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_get_stream_info_then_ordered_triplets() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("ordered")?;
    let server = start(web.path(), 25.0).await?;
    let mut socket = connect(server.local_addr).await?;

    let ServerMessage::StreamInfo(info) = next_message(&mut socket, false).await? else {
        bail!("the first message is not StreamInfo");
    };
    assert_eq!(info.source, "synthetic");
    assert_eq!(info.cameras.len(), 3);
    let mut last = None;
    for _ in 0..10 {
        let ServerMessage::FrameSet(set) = next_message(&mut socket, false).await? else {
            bail!("expected frame sets after StreamInfo");
        };
        assert_eq!(set.images.len(), 3);
        for (index, camera_image) in set.images.iter().enumerate() {
            assert_eq!(usize::from(camera_image.camera_index), index);
            assert_eq!(
                (camera_image.image.width(), camera_image.image.height()),
                (768, 576)
            );
        }
        if let Some((sequence, time_us)) = last {
            assert!(set.sequence > sequence && set.capture_time_us > time_us);
        }
        last = Some((set.sequence, set.capture_time_us));
    }
    server.shutdown().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_answered_and_other_clients_keep_streaming() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("bad-input")?;
    let server = start(web.path(), 25.0).await?;
    let mut watcher = connect(server.local_addr).await?;
    let mut abuser = connect(server.local_addr).await?;

    // Malformed: not a bodycap message at all.
    abuser
        .send(Message::Binary(b"hello, bridge".to_vec().into()))
        .await?;
    let message = expect_error(&mut abuser, ErrorCode::Malformed).await?;
    assert!(message.contains("magic"), "{message}");
    // Truncated Ping.
    let truncated = ClientMessage::Ping { nonce: 1 }.encode();
    abuser
        .send(Message::Binary(
            truncated[..truncated.len() - 3].to_vec().into(),
        ))
        .await?;
    let message = expect_error(&mut abuser, ErrorCode::Malformed).await?;
    assert!(message.contains("nonce"), "{message}");
    // Unknown kind.
    let mut unknown = ClientMessage::Ping { nonce: 1 }.encode();
    unknown[6..8].copy_from_slice(&0x0777_u16.to_le_bytes());
    abuser.send(Message::Binary(unknown.into())).await?;
    let message = expect_error(&mut abuser, ErrorCode::UnknownKind).await?;
    assert!(message.contains("0x0777"), "{message}");
    // Text.
    abuser.send(Message::Text("{\"hello\": 1}".into())).await?;
    expect_error(&mut abuser, ErrorCode::NotBinary).await?;
    // After all that the connection still works.
    ping(&mut abuser, 42).await?;

    // Oversized: a close with code 1009 and a reason that names the limit.
    let mut oversized = connect(server.local_addr).await?;
    let big = vec![0_u8; 4 * MAX_CLIENT_MESSAGE_BYTES];
    oversized.send(Message::Binary(big.into())).await?;
    let (code, reason) = next_close(&mut oversized).await?;
    assert_eq!(code, CLOSE_MESSAGE_TOO_BIG);
    assert!(
        reason.contains(&MAX_CLIENT_MESSAGE_BYTES.to_string()),
        "{reason}"
    );

    // Far beyond the transport limit: the connection ends, nothing else does.
    let mut huge = connect(server.local_addr).await?;
    let _ = huge.send(Message::Binary(vec![0_u8; 3 << 20].into())).await;
    let ended = tokio::time::timeout(PATIENCE, async {
        while let Some(Ok(_)) = huge.next().await {}
    })
    .await;
    assert!(
        ended.is_ok(),
        "the server kept a connection that sent 3 MiB"
    );

    // Another protocol version: an Error, then a close with 1002.
    let mut future = connect(server.local_addr).await?;
    let mut newer = ClientMessage::Ping { nonce: 1 }.encode();
    newer[4..6].copy_from_slice(&(solver::wire::VERSION + 1).to_le_bytes());
    future.send(Message::Binary(newer.into())).await?;
    let message = expect_error(&mut future, ErrorCode::UnsupportedVersion).await?;
    assert!(message.contains("version 2"), "{message}");
    assert_eq!(next_close(&mut future).await?.0, CLOSE_PROTOCOL_ERROR);

    // The well-behaved client was served all along and still is.
    frame_sets(&mut watcher, 5).await?;
    ping(&mut watcher, 7).await?;
    assert!(
        server
            .stats
            .messages_refused
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 6
    );
    server.shutdown().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_does_not_read_does_not_stall_the_others() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("slow")?;
    let server = start(web.path(), 25.0).await?;
    let stalled = connect(server.local_addr).await?;
    let mut watcher = connect(server.local_addr).await?;
    // The watcher is served, in order, while the other client's queue
    // overflows: 40 sets are about 53 MB unread, far beyond what the socket
    // buffers and the queue hold, so a source that waited for the stalled
    // client would have stopped long before. How many sets a second arrive
    // depends on the machine, not on the code, and is not asserted.
    frame_sets(&mut watcher, 40).await?;
    drop(stalled);
    server.shutdown().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn subscribe_limits_a_clients_frame_rate() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("rate")?;
    let server = start(web.path(), 25.0).await?;
    let mut socket = connect(server.local_addr).await?;
    let rate = ClientMessage::subscribe_all(5.0);
    socket.send(Message::Binary(rate.encode().into())).await?;
    ping(&mut socket, 1).await?; // the subscription is in effect after the Pong
    let mut times_us = Vec::new();
    while times_us.len() < 6 {
        if let ServerMessage::FrameSet(set) = next_message(&mut socket, false).await? {
            times_us.push(set.capture_time_us);
        }
    }
    for pair in times_us[1..].windows(2) {
        assert!(
            pair[1] - pair[0] >= 180_000,
            "sets {pair:?} µs are closer than 5 Hz allows"
        );
    }
    server.shutdown().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_web_app_is_served_over_http() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("http")?;
    let server = start(web.path(), 25.0).await?;
    let addr = server.local_addr;
    let get = |path: &'static str| async move {
        let mut stream = tokio::net::TcpStream::connect(addr).await?;
        let request = format!(
            "GET {path} HTTP/1.1\r\nHost: localhost:{}\r\nConnection: close\r\n\r\n",
            addr.port()
        );
        stream.write_all(request.as_bytes()).await?;
        let mut response = String::new();
        stream.read_to_string(&mut response).await?;
        anyhow::Ok(response)
    };
    let index = get("/").await?;
    assert!(index.starts_with("HTTP/1.1 200"), "{index}");
    assert!(index.contains("<title>test</title>"));
    let missing = get("/no-such-file.js").await?;
    assert!(missing.starts_with("HTTP/1.1 404"), "{missing}");
    server.shutdown().await?;
    Ok(())
}

/// Issue 24, finding 13: requests whose headers never finish (and
/// connections that never send one) are closed after the header time-out,
/// and held ones do not delay the shutdown.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn incomplete_requests_are_timed_out_and_do_not_hold_the_shutdown() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("slowloris")?;
    let server = start(web.path(), 25.0).await?;
    let addr = server.local_addr;
    let mut held = Vec::new();
    for index in 0..40 {
        let mut stream = tokio::net::TcpStream::connect(addr).await?;
        if index % 2 == 0 {
            // A request line and part of a header, then nothing.
            stream
                .write_all(
                    format!(
                        "GET / HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nX-Slow",
                        addr.port()
                    )
                    .as_bytes(),
                )
                .await?;
        }
        held.push(stream);
    }
    // The server closes each (with or without a 408) within the time-out
    // and some slack; the read would otherwise wait for ever.
    let limit = bridge::server::HEADER_TIMEOUT + Duration::from_secs(10);
    for (index, stream) in held.iter_mut().enumerate() {
        let mut rest = Vec::new();
        tokio::time::timeout(limit, stream.read_to_end(&mut rest))
            .await
            .with_context(|| format!("connection {index} still open after {limit:?}"))??;
        let text = String::from_utf8_lossy(&rest);
        assert!(
            rest.is_empty() || text.starts_with("HTTP/1.1 408"),
            "connection {index}: {text}"
        );
    }
    // The server still serves.
    let mut watcher = connect(addr).await?;
    frame_sets(&mut watcher, 2).await?;

    // Fresh incomplete requests, then a shutdown: it ends within its limit
    // (the test allows slack for a busy machine), not after the time-out.
    let mut again = Vec::new();
    for _ in 0..20 {
        let mut stream = tokio::net::TcpStream::connect(addr).await?;
        stream.write_all(b"GET / HTTP/1.1\r\nHost: 127.").await?;
        again.push(stream);
    }
    let asked = std::time::Instant::now();
    tokio::time::timeout(bridge::server::HEADER_TIMEOUT, server.shutdown())
        .await
        .context("the shutdown waited for incomplete requests")??;
    println!(
        "shutdown with 20 incomplete requests and a client: {:.0} ms",
        asked.elapsed().as_secs_f64() * 1e3
    );
    drop(again);
    Ok(())
}

/// DNS rebinding (issue 24, finding 14): a page of `attacker.example`, its
/// name pointed at 127.0.0.1, sends `Host` and `Origin` naming itself. The
/// loopback bridge refuses the handshake and the static files with 403.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rebound_host_is_refused() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("rebinding")?;
    let server = start(web.path(), 25.0).await?;
    let addr = server.local_addr;
    let foreign = format!("attacker.example:{}", addr.port());
    let mut stream = tokio::net::TcpStream::connect(addr).await?;
    let request = format!("GET / HTTP/1.1\r\nHost: {foreign}\r\nConnection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).await?;
    let mut response = String::new();
    stream.read_to_string(&mut response).await?;
    assert!(response.starts_with("HTTP/1.1 403"), "{response}");
    let mut request = format!("ws://{addr}/ws").into_client_request()?;
    request.headers_mut().insert("Host", foreign.parse()?);
    request
        .headers_mut()
        .insert("Origin", format!("http://{foreign}").parse()?);
    match tokio_tungstenite::connect_async(request).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
            assert_eq!(response.status().as_u16(), 403);
        }
        Ok(_) => bail!("the rebound handshake was accepted"),
        Err(other) => bail!("the rebound handshake: {other}"),
    }
    // A foreign Origin with the bridge's own Host is refused too.
    assert_eq!(
        refused_status(&format!("ws://{addr}/ws"), Some("http://attacker.example")).await?,
        403
    );
    // The bridge's own page connects.
    let mut request = format!("ws://{addr}/ws").into_client_request()?;
    request
        .headers_mut()
        .insert("Origin", format!("http://{addr}").parse()?);
    let (mut own, _) = tokio_tungstenite::connect_async(request).await?;
    assert!(matches!(
        next_message(&mut own, false).await?,
        ServerMessage::StreamInfo(_)
    ));
    server.shutdown().await?;
    Ok(())
}

#[tokio::test]
async fn a_missing_web_app_is_explained() {
    let missing = std::env::temp_dir().join("bodycap-no-web-app-here");
    let Err(error) = start(&missing, 25.0).await else {
        panic!("served a directory without index.html");
    };
    let text = error.to_string();
    assert!(
        text.contains("index.html") && text.contains("cargo xtask run"),
        "{text}"
    );
}

/// Issue 24, finding 3: a frame rate whose period no clock can hold is
/// refused before the source starts.
#[tokio::test]
async fn an_unusable_frame_rate_is_refused() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-fps")?;
    for fps in [1e-300, 0.0, -1.0, f64::NAN, 1e6] {
        let Err(error) = start(web.path(), fps).await else {
            bail!("a source at {fps} frames/s was started");
        };
        assert!(error.to_string().contains("frame rate"), "{fps}: {error}");
    }
    Ok(())
}

/// The HTTP status a refused handshake gets.
async fn refused_status(url: &str, origin: Option<&str>) -> anyhow::Result<u16> {
    let mut request = url.into_client_request()?;
    if let Some(origin) = origin {
        request.headers_mut().insert("Origin", origin.parse()?);
    }
    match tokio_tungstenite::connect_async(request).await {
        Ok(_) => bail!("{url} was accepted"),
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
            Ok(response.status().as_u16())
        }
        Err(other) => bail!("{url}: {other}"),
    }
}

async fn command(socket: &mut Socket, message: ClientMessage) -> anyhow::Result<ServerMessage> {
    socket
        .send(Message::Binary(message.encode().into()))
        .await?;
    next_message(socket, true).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_roles_and_origins_are_enforced() -> anyhow::Result<()> {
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
async fn an_operator_stops_and_restarts_the_recording() -> anyhow::Result<()> {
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn eight_clients_two_slow_and_one_sending_garbage() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-eight")?;
    let server = start(web.path(), 25.0).await?;
    let addr = server.local_addr;
    // Two clients that read one message a second, and one that sends
    // garbage before it reads.
    let mut slow = Vec::new();
    for _ in 0..2 {
        slow.push(connect(addr).await?);
    }
    let mut rude = connect(addr).await?;
    rude.send(Message::Binary(vec![0xde, 0xad, 0xbe, 0xef].into()))
        .await?;
    let slow_readers = tokio::spawn(async move {
        for _ in 0..3 {
            for socket in &mut slow {
                let _ = next_message(socket, false).await;
            }
            tokio::time::sleep(Duration::from_secs(1)).await;
        }
        slow
    });
    // Five fast readers each count 40 sets and the span they came from.
    let mut fast = Vec::new();
    for _ in 0..5 {
        fast.push(tokio::spawn(async move {
            let mut socket = connect(addr).await?;
            frame_sets(&mut socket, 40).await
        }));
    }
    // Each fast reader gets its 40 sets in order while the slow ones lag;
    // how many it may lose when the machine is busy is the queue's bound,
    // not a rate, and is not asserted.
    for reader in fast {
        reader.await??;
    }
    expect_error(&mut rude, ErrorCode::Malformed).await?;
    ping(&mut rude, 9).await?;
    let _slow = slow_readers.await?;
    server.shutdown().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_on_a_slow_link_gets_previews_and_the_bridges_targets() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-preview")?;
    let server = start(web.path(), 25.0).await?;
    let mut full = connect(server.local_addr).await?;
    let mut slow_link = connect(server.local_addr).await?;
    let preview = ClientMessage::Subscribe {
        max_frame_rate_hz: 0.0,
        images: ImageDelivery::Preview {
            downscale: 4,
            jpeg_quality: 70,
        },
        targets: true,
    };
    slow_link
        .send(Message::Binary(preview.encode().into()))
        .await?;
    ping(&mut slow_link, 1).await?;
    // Six sets as the slow link sees them: targets, then the preview.
    let mut seen = Vec::new();
    while seen.len() < 6 {
        match next_message(&mut slow_link, false).await? {
            ServerMessage::TargetSet(targets) => {
                let ServerMessage::PreviewSet(preview) =
                    next_message(&mut slow_link, false).await?
                else {
                    bail!("a TargetSet not followed by its PreviewSet");
                };
                assert_eq!(preview.sequence, targets.sequence);
                seen.push((targets, preview));
            }
            ServerMessage::FrameSet(_) => bail!("full images for a preview subscriber"),
            _ => {}
        }
    }
    // The full-image client's sets of the same numbers.
    let mut full_sets = std::collections::HashMap::new();
    let last = seen.last().map_or(0, |(t, _)| t.sequence);
    while full_sets.len() < 200 {
        if let ServerMessage::FrameSet(set) = next_message(&mut full, false).await? {
            let sequence = set.sequence;
            full_sets.insert(sequence, set);
            if sequence >= last {
                break;
            }
        }
    }
    let mut compared = 0;
    for (targets, preview) in &seen {
        let raw_bytes: usize = 3 * 768 * 576;
        let preview_bytes: usize = preview.images.iter().map(|i| i.jpeg.len()).sum();
        assert!(
            preview_bytes * 30 < raw_bytes,
            "preview {preview_bytes} bytes vs {raw_bytes} raw"
        );
        for image in &preview.images {
            assert_eq!(
                (image.width_px, image.height_px, image.downscale),
                (192, 144, 4)
            );
            assert_eq!(&image.jpeg[..2], &[0xff, 0xd8], "a JPEG stream");
        }
        // The targets are the detector's on the full images.
        let Some(set) = full_sets.get(&targets.sequence) else {
            continue;
        };
        for (camera, image) in targets.cameras.iter().zip(&set.images) {
            let native =
                solver::detect::detect(&image.image, &solver::detect::DetectConfig::default());
            assert!(!native.is_empty());
            assert_eq!(camera.targets.len(), native.len());
            for (sent, detected) in camera.targets.iter().zip(&native) {
                assert_eq!(
                    (sent.x_px, sent.y_px),
                    (detected.position_px.x, detected.position_px.y)
                );
            }
        }
        compared += 1;
    }
    assert!(compared >= 3, "only {compared} sets seen by both clients");
    // Targets only, no images.
    let targets_only = ClientMessage::Subscribe {
        max_frame_rate_hz: 0.0,
        images: ImageDelivery::None,
        targets: true,
    };
    slow_link
        .send(Message::Binary(targets_only.encode().into()))
        .await?;
    ping(&mut slow_link, 2).await?;
    for _ in 0..3 {
        assert!(matches!(
            next_message(&mut slow_link, false).await?,
            ServerMessage::TargetSet(_)
        ));
    }
    server.shutdown().await?;
    Ok(())
}

/// A bridge recording from the start, once the recording holds `sets`
/// frame sets. The server, the recording's name and its directory.
async fn server_with_a_recording(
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
async fn shown(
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
async fn check_listing(viewer: &mut Socket, name: &str, count: usize) -> anyhow::Result<()> {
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
async fn check_playing_to_the_end(viewer: &mut Socket, last: u64) -> anyhow::Result<()> {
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
async fn recordings_are_listed_and_played_stepped_and_seeked_by_one_client() -> anyhow::Result<()> {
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
async fn an_operator_changes_the_source_everyone_watches() -> anyhow::Result<()> {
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
