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

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use axum::Router;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse as _, Response};
use axum::routing::get;
use solver::wire::{
    CLOSE_MESSAGE_TOO_BIG, CLOSE_PROTOCOL_ERROR, ClientMessage, ErrorCode,
    MAX_CLIENT_MESSAGE_BYTES, MAX_CLOSE_REASON_BYTES, ServerMessage, WireError, truncate_utf8,
};
use tokio::sync::{broadcast, mpsc, watch};
use tower_http::services::ServeDir;

use crate::access::{Access, Denied, Role, check_origin};
use crate::recorder::Recording;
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
    #[error("frame rate {0} frames/s is not in (0, 1000]")]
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
    source: RunningSource,
    access: Access,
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
    pub async fn shutdown(mut self) -> std::io::Result<()> {
        self.stopping.send_replace(true);
        let served = (&mut self.task).await;
        let state = Arc::clone(&self.state);
        let closed = tokio::task::spawn_blocking(move || state.recorder.stop(&state.source)).await;
        if let Ok(Err(error)) = closed {
            tracing::error!(
                error = format!("{error:#}"),
                "the recording did not close cleanly"
            );
        }
        // Let every client finish its close handshake before the runtime goes.
        drop(self.state);
        let _ = tokio::time::timeout(2 * CLOSE_TIMEOUT, self.all_gone.recv()).await;
        served.unwrap_or_else(|error| Err(std::io::Error::other(error)))
    }

    /// The running recording's directory, if one runs.
    #[must_use]
    pub fn recording_dir(&self) -> Option<PathBuf> {
        self.state.recorder.account().map(|(_, _, dir)| dir)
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
    if !(config.frame_rate_hz > 0.0 && config.frame_rate_hz <= 1000.0) {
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
        source,
        access: config.access,
        recorder: Arc::clone(&recorder),
        stats: Arc::clone(&stats),
        stopping: stopping_signal.clone(),
        _alive: alive,
    });
    tokio::spawn(log_counters(
        Arc::clone(&stats),
        Arc::clone(&state.source.stats),
        stopping_signal.clone(),
    ));
    let app = Router::new()
        .route("/ws", get(stream_handler))
        .fallback_service(ServeDir::new(&config.web_dir))
        .with_state(Arc::clone(&state));
    let task = tokio::spawn(async move {
        axum::serve(
            listener,
            app.into_make_service_with_connect_info::<SocketAddr>(),
        )
        .with_graceful_shutdown(async {
            let mut stopping = stopping_signal;
            let _ = stopping.wait_for(|&stop| stop).await;
        })
        .await
    });
    Ok(RunningServer {
        local_addr,
        state: Arc::clone(&state),
        stats,
        stopping,
        all_gone,
        task,
    })
}

/// How often the counters are logged.
const COUNTER_LOG_INTERVAL: Duration = Duration::from_secs(10);

/// Logs the stream's counters every [`COUNTER_LOG_INTERVAL`] until the server
/// stops.
async fn log_counters(
    server: Arc<ServerStats>,
    source: Arc<crate::source::SourceStats>,
    mut stopping: watch::Receiver<bool>,
) {
    let mut ticks = tokio::time::interval(COUNTER_LOG_INTERVAL);
    ticks.tick().await;
    loop {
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

async fn stream_handler(
    upgrade: WebSocketUpgrade,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    State(state): State<Arc<AppState>>,
    Query(query): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> Response {
    let header = |name: header::HeaderName| headers.get(name).and_then(|v| v.to_str().ok());
    let role = check_origin(header(header::ORIGIN), header(header::HOST))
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
                Denied::CrossOrigin { .. } => StatusCode::FORBIDDEN,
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
            let outcome = run_client(socket, &state, role).await;
            state.stats.clients.fetch_sub(1, Ordering::Relaxed);
            match outcome {
                Ok(reason) => tracing::info!(%peer, reason, "client left"),
                Err(error) => tracing::info!(%peer, %error, "client connection ended"),
            }
        })
}

/// What one client asked for.
struct ClientPreferences {
    min_interval_us: u64,
    last_sent_us: Option<u64>,
}

impl ClientPreferences {
    fn wants(&mut self, capture_time_us: u64) -> bool {
        let due = self
            .last_sent_us
            .is_none_or(|last| capture_time_us >= last + self.min_interval_us);
        if due {
            self.last_sent_us = Some(capture_time_us);
        }
        due
    }
}

/// Slack when pacing a client to its requested rate, so that a set arriving a
/// little early is not skipped (fraction of the requested interval).
const RATE_SLACK: f64 = 0.1;

async fn run_client(
    mut socket: WebSocket,
    state: &AppState,
    role: Role,
) -> Result<&'static str, axum::Error> {
    let mut frames = state.source.frames.subscribe();
    socket
        .send(Message::Binary(state.source.stream_info.clone()))
        .await?;
    let mut stopping = state.stopping.clone();
    let mut preferences = ClientPreferences {
        min_interval_us: 0,
        last_sent_us: None,
    };
    loop {
        tokio::select! {
            // The only change ever made is to `true`.
            Ok(()) = stopping.changed() => {
                close(&mut socket, CLOSE_GOING_AWAY, "the bridge is shutting down").await;
                return Ok("server shutdown");
            }
            published = frames.recv() => match published {
                Ok(published) => {
                    if preferences.wants(published.capture_time_us) {
                        socket.send(Message::Binary(published.message)).await?;
                        state.stats.frame_sets_sent.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Err(broadcast::error::RecvError::Lagged(count)) => {
                    state.stats.frame_sets_dropped.fetch_add(count, Ordering::Relaxed);
                }
                Err(broadcast::error::RecvError::Closed) => {
                    close(&mut socket, CLOSE_GOING_AWAY, "the source stopped").await;
                    return Ok("source stopped");
                }
            },
            incoming = socket.recv() => {
                let Some(incoming) = incoming else { return Ok("closed by client") };
                match handle_incoming(incoming?, &mut preferences) {
                    Reply::Nothing => {}
                    Reply::Send(message) => send_server_message(&mut socket, &message).await?,
                    Reply::Command(command) => {
                        let reply = operate(state, role, command);
                        if matches!(reply, ServerMessage::Error { .. }) {
                            state.stats.messages_refused.fetch_add(1, Ordering::Relaxed);
                        }
                        send_server_message(&mut socket, &reply).await?;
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

enum Reply {
    Nothing,
    Send(ServerMessage),
    /// Needs the operator's role.
    Command(OperatorCommand),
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
        Ok(ClientMessage::Subscribe { max_frame_rate_hz }) => {
            preferences.min_interval_us = if max_frame_rate_hz > 0.0 {
                (1e6 / f64::from(max_frame_rate_hz) * (1.0 - RATE_SLACK)) as u64
            } else {
                0
            };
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
#[derive(Clone, Copy, Debug)]
enum OperatorCommand {
    StartRecording,
    StopRecording,
}

/// Carries out `command` for a client of `role`: the recorder's status, or
/// an error saying why not.
fn operate(state: &AppState, role: Role, command: OperatorCommand) -> ServerMessage {
    if role != Role::Operator {
        return ServerMessage::Error {
            code: ErrorCode::Forbidden,
            message:
                "viewers watch only: starting and stopping recordings needs the operator token"
                    .into(),
        };
    }
    if state.recorder.base.is_none() {
        return ServerMessage::Error {
            code: ErrorCode::Unavailable,
            message: "this bridge was started without --record DIR: it has nowhere to record"
                .into(),
        };
    }
    let outcome = match command {
        OperatorCommand::StartRecording => state
            .recorder
            .start(&state.source)
            .map(|()| recording_status(true, state.recorder.account())),
        // Closing waits for the queued sets to reach the disk (at most a
        // few seconds of video); only this client's task waits. The status
        // is the closed recording's final account.
        OperatorCommand::StopRecording => state
            .recorder
            .stop(&state.source)
            .map(|last| recording_status(false, last)),
    };
    outcome.unwrap_or_else(|error| ServerMessage::Error {
        code: ErrorCode::Unavailable,
        message: format!("{error:#}"),
    })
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
