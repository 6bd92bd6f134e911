//! The HTTP and WebSocket server.
//!
//! - `GET /` and every other path: the web app's static files (`index.html`,
//!   `pkg/web.js`, `pkg/web_bg.wasm`) from the web directory.
//! - `GET /ws?token=…`: the stream ([`crate::access`]: a token where the
//!   bridge listens beyond loopback, and no cross-origin pages; refusals are
//!   HTTP 401 / 403 with the reason). On connect the server sends `StreamInfo`, then every
//!   frame set the source publishes, through a bounded per-client queue that
//!   drops the oldest set when the client falls behind. Client messages are
//!   [`solver::wire::ClientMessage`]s; anything else gets an Error reply or a
//!   close with a reason (see the limits in [`solver::wire`]), and never
//!   affects other clients.
//!
//! Each client chooses what it receives of each set (`Subscribe`): the full
//! images, JPEG previews, the targets detected in the bridge, at most so
//! many sets a second ([`crate::products`] makes previews and targets once
//! per set for all who ask). A client may also leave the live stream to watch
//! a recording of the library (the `--record` directory, or the one holding
//! the `--replay` recording) on its own, playing, pausing, stepping and
//! seeking, without touching what the others see. Operators may start and
//! stop recordings and change the source everyone watches.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use anyhow::Context as _;
use axum::Router;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse as _, Response};
use axum::routing::get;
use bytes::Bytes;
use solver::GrayImage;
use solver::wire::{
    CLOSE_MESSAGE_TOO_BIG, CLOSE_PROTOCOL_ERROR, CameraImage, ClientMessage, ErrorCode, FrameSet,
    ImageDelivery, MAX_CLIENT_MESSAGE_BYTES, MAX_CLOSE_REASON_BYTES, PlaybackCommand,
    ServerMessage, WireError, truncate_utf8,
};
use tokio::sync::{broadcast, mpsc, watch};
use tower_http::services::ServeDir;

use crate::access::{Access, Denied, Role};
use crate::products::{Product, ProductCache};
use crate::recorder::Recording;
use crate::recording::{Capture, Library};
use crate::source::{RunningSource, SourceError, SourceKind};

/// Largest WebSocket message the transport buffers before it gives up on the
/// connection, bytes. Messages between [`MAX_CLIENT_MESSAGE_BYTES`] and this
/// get a close with a reason; larger ones end the connection at once.
const TRANSPORT_MESSAGE_LIMIT_BYTES: usize = 1 << 20;

/// Settings of `bodycap serve`.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// Address to listen on; port 0 picks a free port.
    pub listen: SocketAddr,
    /// Directory with `index.html` and `pkg/` (built by `cargo xtask`).
    pub web_dir: PathBuf,
    /// The source of frame sets.
    pub source: SourceKind,
    /// Frame rate of the source, frames per second.
    pub frame_rate_hz: f64,
    /// Who may connect ([`Access::for_address`] for the usual rule).
    pub access: Access,
    /// Where recordings go (`--record DIR`); recording starts at launch and
    /// operators may stop it and start new ones. `None`: no recording.
    pub recordings: Option<PathBuf>,
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The web app is missing.
    #[error(
        "no web app at {}: index.html is missing (build it with `cargo xtask run`, or pass --web-dir)",
        .0.display()
    )]
    WebAppMissing(PathBuf),
    /// The frame rate is not usable.
    #[error("frame rate {0} frames/s is not in [0.01, 1000]")]
    BadFrameRate(f64),
    /// The listening socket could not be opened.
    #[error("cannot listen on {addr}: {cause}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The cause (in the message, so not also a `source`).
        cause: std::io::Error,
    },
    /// The source could not start.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The recording could not start.
    #[error("cannot record: {0}")]
    Recording(String),
}

/// Counters over all clients.
#[derive(Debug, Default)]
pub struct ServerStats {
    /// Clients connected now.
    pub clients: AtomicU64,
    /// Frame sets sent, all clients together.
    pub frame_sets_sent: AtomicU64,
    /// Frame sets dropped from client queues, all clients together.
    pub frame_sets_dropped: AtomicU64,
    /// Client messages refused (malformed, unknown, oversized, text, or an
    /// operator's command from a viewer).
    pub messages_refused: AtomicU64,
    /// Connections refused (no or a wrong token, cross-origin).
    pub connections_refused: AtomicU64,
}

struct AppState {
    /// The live source; replaced when an operator changes it.
    sources: watch::Sender<Arc<RunningSource>>,
    /// The source the bridge was started with.
    home_source: SourceKind,
    frame_rate_hz: f64,
    /// Where recordings are listed and opened from.
    library: Option<Library>,
    products: ProductCache,
    access: Access,
    /// The port the bridge listens on (a loopback `Host` must name it).
    port: u16,
    recorder: Arc<RecorderControl>,
    stats: Arc<ServerStats>,
    /// Becomes `true` when the server shuts down, so clients get a close frame.
    stopping: watch::Receiver<bool>,
    /// Held by every task that holds the state; its receiver learns when the
    /// last one is gone.
    _alive: mpsc::Sender<()>,
}

/// A server that is accepting connections.
pub struct RunningServer {
    /// The address it listens on.
    pub local_addr: SocketAddr,
    state: Arc<AppState>,
    /// Counters.
    pub stats: Arc<ServerStats>,
    stopping: watch::Sender<bool>,
    all_gone: mpsc::Receiver<()>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl RunningServer {
    /// Stops accepting, closes every connection, closes the recording (every
    /// queued set written) and waits for the server task.
    ///
    /// Connections get [`SHUTDOWN_GRACE`], clients their close handshake
    /// within what is left of [`SHUTDOWN_LIMIT`]; only the recording's queue
    /// is waited for in full (it holds a few seconds of video at most, and
    /// is never dropped).
    pub async fn shutdown(mut self) -> std::io::Result<()> {
        let deadline = tokio::time::Instant::now() + SHUTDOWN_LIMIT;
        self.stopping.send_replace(true);
        let served = if let Ok(served) = tokio::time::timeout_at(deadline, &mut self.task).await {
            served
        } else {
            self.task.abort();
            Ok(Ok(()))
        };
        let state = Arc::clone(&self.state);
        let closed = tokio::task::spawn_blocking(move || {
            let source = state.sources.borrow().clone();
            state.recorder.stop(&source)
        })
        .await;
        if let Ok(Err(error)) = closed {
            tracing::error!(
                error = format!("{error:#}"),
                "the recording did not close cleanly"
            );
        }
        // Let every client finish its close handshake before the runtime goes.
        drop(self.state);
        let _ = tokio::time::timeout_at(deadline, self.all_gone.recv()).await;
        served.unwrap_or_else(|error| Err(std::io::Error::other(error)))
    }

    /// The running recording's directory, if one runs.
    #[must_use]
    pub fn recording_dir(&self) -> Option<PathBuf> {
        self.state.recorder.account().map(|(_, _, dir)| dir)
    }

    /// Frame sets the running recording has written to disk so far, if one
    /// runs.
    #[must_use]
    pub fn recorded_sets(&self) -> Option<u64> {
        self.state.recorder.account().map(|(written, _, _)| written)
    }

    /// Serves until `signal` completes, then shuts down as [`Self::shutdown`];
    /// returns early if the server fails.
    pub async fn serve_until(mut self, signal: impl Future<Output = ()>) -> std::io::Result<()> {
        tokio::select! {
            result = &mut self.task => {
                result.unwrap_or_else(|error| Err(std::io::Error::other(error)))
            }
            () = signal => self.shutdown().await,
        }
    }
}

/// Starts the source and the server; returns once the socket listens.
pub async fn serve(config: ServeConfig) -> Result<RunningServer, ServeError> {
    if !config.web_dir.join("index.html").is_file() {
        return Err(ServeError::WebAppMissing(config.web_dir));
    }
    if !(config.frame_rate_hz >= MIN_FRAME_RATE_HZ && config.frame_rate_hz <= 1000.0) {
        return Err(ServeError::BadFrameRate(config.frame_rate_hz));
    }
    let listener = tokio::net::TcpListener::bind(config.listen)
        .await
        .map_err(|cause| ServeError::Bind {
            addr: config.listen,
            cause,
        })?;
    let local_addr = listener.local_addr().map_err(|cause| ServeError::Bind {
        addr: config.listen,
        cause,
    })?;
    let library = match (&config.recordings, &config.source) {
        (Some(dir), _) => Some(dir.clone()),
        (None, SourceKind::Replay(recording)) => recording.parent().map(PathBuf::from),
        (None, _) => None,
    }
    .map(|dir| Library { dir });
    let home_source = config.source.clone();
    let source = RunningSource::start(config.source, config.frame_rate_hz)?;
    let stats = Arc::new(ServerStats::default());
    let (stopping, stopping_signal) = watch::channel(false);
    let (alive, all_gone) = mpsc::channel(1);
    let recorder = Arc::new(RecorderControl {
        base: config.recordings,
        running: std::sync::Mutex::new(None),
    });
    if recorder.base.is_some() {
        recorder
            .start(&source)
            .map_err(|error| ServeError::Recording(format!("{error:#}")))?;
    }
    let state = Arc::new(AppState {
        sources: watch::Sender::new(Arc::new(source)),
        home_source,
        frame_rate_hz: config.frame_rate_hz,
        library,
        products: ProductCache::default(),
        access: config.access,
        port: local_addr.port(),
        recorder: Arc::clone(&recorder),
        stats: Arc::clone(&stats),
        stopping: stopping_signal.clone(),
        _alive: alive,
    });
    tokio::spawn(log_counters(
        Arc::clone(&stats),
        state.sources.subscribe(),
        stopping_signal.clone(),
    ));
    let app = Router::new()
        .route("/ws", get(stream_handler))
        .fallback_service(ServeDir::new(&config.web_dir))
        .layer(axum::middleware::from_fn_with_state(
            Arc::clone(&state),
            host_guard,
        ))
        .with_state(Arc::clone(&state));
    let task = tokio::spawn(serve_connections(listener, app, stopping_signal));
    Ok(RunningServer {
        local_addr,
        state: Arc::clone(&state),
        stats,
        stopping,
        all_gone,
        task,
    })
}

/// How long a client may take to send a request's headers, from its first
/// byte (or from the connection) to the blank line; then the connection is
/// closed. Incomplete requests would otherwise hold a connection for ever.
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(5);

/// How long [`RunningServer::shutdown`] takes at most, the recording's
/// queue aside.
pub const SHUTDOWN_LIMIT: Duration = Duration::from_secs(1);

/// How long connections may take to finish once the server stops, before
/// they are dropped (a request still arriving, a response still leaving).
pub const SHUTDOWN_GRACE: Duration = Duration::from_millis(500);

/// Accepts and serves HTTP/1 connections (upgrades to WebSocket included)
/// until `stopping`; then stops accepting, lets the open connections finish
/// within [`SHUTDOWN_GRACE`] and drops the rest.
async fn serve_connections(
    listener: tokio::net::TcpListener,
    app: Router,
    mut stopping: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let mut connections = tokio::task::JoinSet::new();
    loop {
        tokio::select! {
            () = stopped(&mut stopping) => break,
            Some(_) = connections.join_next() => {}
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    connections.spawn(serve_connection(stream, peer, app.clone(), stopping.clone()));
                }
                // Out of descriptors and the like: the listener stays, the
                // next accept may succeed.
                Err(error) => {
                    tracing::warn!(%error, "accepting a connection failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
        }
    }
    drop(listener);
    let finished = tokio::time::timeout(SHUTDOWN_GRACE, async {
        while connections.join_next().await.is_some() {}
    })
    .await;
    if finished.is_err() {
        tracing::info!(
            connections = connections.len(),
            "connections still open at shutdown were dropped"
        );
        connections.shutdown().await;
    }
    Ok(())
}

/// Completes once `stopping` turns `true` (or its sender is gone).
async fn stopped(stopping: &mut watch::Receiver<bool>) {
    let _ = stopping.wait_for(|&stop| stop).await;
}

/// One connection: its requests through `app` (which sees the peer as
/// `ConnectInfo`), headers within [`HEADER_TIMEOUT`]; on `stopping`, no
/// further request on it.
async fn serve_connection(
    stream: tokio::net::TcpStream,
    peer: SocketAddr,
    app: Router,
    mut stopping: watch::Receiver<bool>,
) {
    let service = hyper::service::service_fn(move |mut request: hyper::Request<_>| {
        request.extensions_mut().insert(ConnectInfo(peer));
        tower_service::Service::call(&mut app.clone(), request)
    });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(HEADER_TIMEOUT);
    let connection = builder
        .serve_connection(hyper_util::rt::TokioIo::new(stream), service)
        .with_upgrades();
    tokio::pin!(connection);
    tokio::select! {
        served = connection.as_mut() => {
            if let Err(error) = served {
                tracing::debug!(%peer, %error, "connection ended");
            }
        }
        () = stopped(&mut stopping) => {
            connection.as_mut().graceful_shutdown();
            // The caller drops it after the grace.
            let _ = connection.await;
        }
    }
}

/// The slowest frame rate a source runs at and a client may ask for,
/// frames/s (one set every 100 s).
pub const MIN_FRAME_RATE_HZ: f64 = 0.01;

/// How often the counters are logged.
const COUNTER_LOG_INTERVAL: Duration = Duration::from_secs(10);

/// Logs the stream's counters every [`COUNTER_LOG_INTERVAL`] until the server
/// stops.
async fn log_counters(
    server: Arc<ServerStats>,
    sources: watch::Receiver<Arc<RunningSource>>,
    mut stopping: watch::Receiver<bool>,
) {
    let mut ticks = tokio::time::interval(COUNTER_LOG_INTERVAL);
    ticks.tick().await;
    loop {
        let source = Arc::clone(&sources.borrow().stats);
        tokio::select! {
            _ = ticks.tick() => tracing::info!(
                clients = server.clients.load(Ordering::Relaxed),
                produced = source.produced.load(Ordering::Relaxed),
                late = source.late.load(Ordering::Relaxed),
                sent = server.frame_sets_sent.load(Ordering::Relaxed),
                dropped = server.frame_sets_dropped.load(Ordering::Relaxed),
                refused = server.messages_refused.load(Ordering::Relaxed),
                "stream counters (frame sets; dropped = lost from slow clients' queues)"
            ),
            _ = stopping.changed() => return,
        }
    }
}

/// Refuses, for every request (the stream and the static files alike), a
/// `Host` that does not name this loopback bridge ([`Access::check_host`]).
async fn host_guard(
    State(state): State<Arc<AppState>>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let host = request
        .headers()
        .get(header::HOST)
        .and_then(|v| v.to_str().ok());
    if let Err(denied) = state.access.check_host(host, state.port) {
        state
            .stats
            .connections_refused
            .fetch_add(1, Ordering::Relaxed);
        tracing::warn!(%peer, %denied, "request refused");
        return (StatusCode::FORBIDDEN, denied.to_string()).into_response();
    }
    next.run(request).await
}

async fn stream_handler(
    upgrade: WebSocketUpgrade,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    State(state): State<Arc<AppState>>,
    Query(query): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> Response {
    let header = |name: header::HeaderName| headers.get(name).and_then(|v| v.to_str().ok());
    let role = state
        .access
        .check_origin(header(header::ORIGIN), header(header::HOST))
        .and_then(|()| state.access.role_of(query.get("token").map(String::as_str)));
    let role = match role {
        Ok(role) => role,
        Err(denied) => {
            state
                .stats
                .connections_refused
                .fetch_add(1, Ordering::Relaxed);
            tracing::warn!(%peer, %denied, "connection refused");
            let status = match denied {
                Denied::CrossOrigin { .. } | Denied::ForeignHost(_) => StatusCode::FORBIDDEN,
                Denied::NoToken | Denied::WrongToken => StatusCode::UNAUTHORIZED,
            };
            return (status, denied.to_string()).into_response();
        }
    };
    upgrade
        .max_message_size(TRANSPORT_MESSAGE_LIMIT_BYTES)
        .max_frame_size(TRANSPORT_MESSAGE_LIMIT_BYTES)
        .on_upgrade(move |socket| async move {
            state.stats.clients.fetch_add(1, Ordering::Relaxed);
            tracing::info!(%peer, ?role, "client connected");
            let outcome = run_client(socket, Arc::clone(&state), role).await;
            state.stats.clients.fetch_sub(1, Ordering::Relaxed);
            match outcome {
                Ok(reason) => tracing::info!(%peer, reason, "client left"),
                Err(error) => tracing::info!(%peer, %error, "client connection ended"),
            }
        })
}

/// The least interval between the sets a client that asked for at most
/// `max_frame_rate_hz` gets, microseconds (0: every set). A rate below the
/// slowest a source runs at would ask for intervals of ages (1e-45 Hz: 1e51
/// µs), which the limiter's sums cannot hold: it means the slowest rate.
fn min_interval_us(max_frame_rate_hz: f32) -> u64 {
    if max_frame_rate_hz > 0.0 {
        (1e6 / f64::from(max_frame_rate_hz).max(MIN_FRAME_RATE_HZ) * (1.0 - RATE_SLACK)) as u64
    } else {
        0
    }
}

/// What one client asked for.
struct ClientPreferences {
    min_interval_us: u64,
    last_sent_us: Option<u64>,
    images: ImageDelivery,
    targets: bool,
}

impl ClientPreferences {
    fn wants(&mut self, capture_time_us: u64) -> bool {
        let due = self
            .last_sent_us
            .is_none_or(|last| capture_time_us >= last.saturating_add(self.min_interval_us));
        if due {
            self.last_sent_us = Some(capture_time_us);
        }
        due
    }

    /// The products to make of each set, in the order they are sent:
    /// targets first, so a viewer can draw them on the images they belong to.
    fn products(&self) -> Vec<Product> {
        let mut products = Vec::new();
        if self.targets {
            products.push(Product::Targets);
        }
        if let ImageDelivery::Preview {
            downscale,
            jpeg_quality,
        } = self.images
        {
            products.push(Product::Preview {
                downscale,
                jpeg_quality,
            });
        }
        products
    }
}

/// Slack when pacing a client to its requested rate, so that a set arriving a
/// little early is not skipped (fraction of the requested interval).
const RATE_SLACK: f64 = 0.1;

/// A client's own playback of a recording.
struct Playback {
    name: String,
    capture: Arc<Capture>,
    /// Index of the set shown last.
    position: usize,
    playing: bool,
    /// When the next set is due, while playing.
    due: tokio::time::Instant,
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

/// Why a client's request could not be met: its Error reply.
fn refusal(code: ErrorCode, message: impl Into<String>) -> ServerMessage {
    ServerMessage::Error {
        code,
        message: message.into(),
    }
}

async fn run_client(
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

/// [`operate`] on a blocking thread; a refusal is counted.
async fn run_command(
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
async fn advance(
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
async fn watch_request(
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

/// A client's request about what it watches (any role).
enum WatchRequest {
    List,
    Open(String),
    Control(PlaybackCommand),
    Live,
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

/// Commands only operators may give.
#[derive(Clone, Debug)]
enum OperatorCommand {
    StartRecording,
    StopRecording,
    /// A recording of the library to replay to everyone, or `None` for the
    /// bridge's own source.
    ChangeSource(Option<String>),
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

/// The recorder of a server: where recordings go and the running one.
struct RecorderControl {
    base: Option<PathBuf>,
    running: std::sync::Mutex<Option<Recording>>,
}

impl RecorderControl {
    /// Starts a recording unless one runs.
    fn start(&self, source: &RunningSource) -> anyhow::Result<()> {
        let Some(base) = &self.base else {
            anyhow::bail!("no recordings directory");
        };
        let mut running = self
            .running
            .lock()
            .map_err(|_| anyhow::anyhow!("the recorder's lock is poisoned"))?;
        if running.is_some() {
            return Ok(());
        }
        let (recording, feed) = Recording::start(
            base,
            source.frame_rate_hz,
            source.cameras.clone(),
            &source.calibration,
        )?;
        *source
            .recorder
            .lock()
            .map_err(|_| anyhow::anyhow!("the source's recorder lock is poisoned"))? = Some(feed);
        *running = Some(recording);
        Ok(())
    }

    /// Stops the running recording, if any, once every queued set is
    /// written; its final (sets written, lost, directory).
    fn stop(&self, source: &RunningSource) -> anyhow::Result<Option<(u64, u64, PathBuf)>> {
        // The source lets go of its feed first, so the writer's queue ends.
        if let Ok(mut feed) = source.recorder.lock() {
            feed.take();
        }
        let Some(recording) = self.running.lock().ok().and_then(|mut r| r.take()) else {
            return Ok(None);
        };
        let (counters, dir) = (Arc::clone(&recording.counters), recording.dir.clone());
        recording.finish()?;
        Ok(Some((
            counters.written.load(Ordering::Relaxed),
            counters.lost.load(Ordering::Relaxed),
            dir,
        )))
    }

    /// (frame sets written, lost, directory) of the running recording.
    fn account(&self) -> Option<(u64, u64, PathBuf)> {
        let running = self.running.lock().ok()?;
        running.as_ref().map(|r| {
            (
                r.counters.written.load(Ordering::Relaxed),
                r.counters.lost.load(Ordering::Relaxed),
                r.dir.clone(),
            )
        })
    }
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

fn too_big(length: usize) -> Reply {
    Reply::Refuse {
        code: ErrorCode::TooLarge,
        message: format!(
            "message of {length} bytes exceeds the {MAX_CLIENT_MESSAGE_BYTES}-byte limit"
        ),
        close_with: Some(CLOSE_MESSAGE_TOO_BIG),
    }
}

async fn send_server_message(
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 24, finding 11: a vanishing rate is the slowest one, not a
    /// limiter that wraps and sends every set.
    #[test]
    fn a_vanishing_subscription_rate_is_the_slowest() {
        assert_eq!(min_interval_us(0.0), 0);
        assert_eq!(min_interval_us(f32::NAN), 0);
        let slowest = min_interval_us(MIN_FRAME_RATE_HZ as f32);
        for rate in [1e-45_f32, 1e-30, 1e-3] {
            assert_eq!(min_interval_us(rate), slowest, "{rate}");
        }
        assert!(min_interval_us(25.0) < 40_000);
        let mut preferences = ClientPreferences {
            min_interval_us: min_interval_us(1e-45),
            last_sent_us: None,
            images: ImageDelivery::Full,
            targets: false,
        };
        let sent = (0..1000_u64)
            .filter(|k| preferences.wants(k * 40_000))
            .count();
        assert_eq!(sent, 1, "one set in 40 s at the slowest rate");
        preferences.last_sent_us = Some(u64::MAX - 1);
        assert!(
            !preferences.wants(u64::MAX - 1),
            "no wrap at the clock's end"
        );
    }
}
