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
//!
//! This module starts the server and accepts connections; its parts:
//! `client` (one client's connection: the live stream, its messages, the
//! close), `playback` (a client's own playback of a recording), `operator`
//! (the operators' commands and the recorder), and the leaves both sides
//! use, `preferences` (what a client asked for) and `reply` (Error replies
//! and sending server messages).

mod client;
mod operator;
mod playback;
mod preferences;
mod reply;
mod state;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::Router;
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::{ConnectInfo, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse as _, Response};
use axum::routing::get;
use tokio::sync::{mpsc, watch};
use tower_http::services::ServeDir;

use crate::access::{Access, Denied};
use crate::products::ProductCache;
use crate::recording::Library;
pub use crate::source::MIN_FRAME_RATE_HZ;
use crate::source::{RunningSource, SourceError, SourceKind};
use client::run_client;
pub use state::ServerStats;
use state::{AppState, RecorderControl};

/// Largest WebSocket message the transport buffers before it gives up on the
/// connection, bytes. Messages between
/// [`solver::wire::MAX_CLIENT_MESSAGE_BYTES`] and this get a close with a
/// reason; larger ones end the connection at once.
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
