//! The bridge's stream over a real WebSocket: what a client receives, and how
//! the bridge answers bad input without failing anyone else.

mod access;
mod load;
mod recordings;

use std::time::Duration;

use anyhow::{Context as _, bail};
use bodycap_tests::bridge::{ScratchWebDir, start};
use futures_util::{SinkExt as _, StreamExt as _};
use solver::wire::{
    CLOSE_MESSAGE_TOO_BIG, CLOSE_PROTOCOL_ERROR, ClientMessage, ErrorCode,
    MAX_CLIENT_MESSAGE_BYTES, ServerMessage,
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
