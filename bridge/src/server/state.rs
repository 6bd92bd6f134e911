//! The state every connection of the server shares.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicU64;
use std::sync::atomic::Ordering;

use tokio::sync::{mpsc, watch};

use crate::access::Access;
use crate::products::ProductCache;
use crate::recorder::Recording;
use crate::recording::Library;
use crate::source::{RunningSource, SourceKind};

pub(super) struct AppState {
    /// The live source; replaced when an operator changes it.
    pub(super) sources: watch::Sender<Arc<RunningSource>>,
    /// The source the bridge was started with.
    pub(super) home_source: SourceKind,
    pub(super) frame_rate_hz: f64,
    /// Where recordings are listed and opened from.
    pub(super) library: Option<Library>,
    pub(super) products: ProductCache,
    pub(super) access: Access,
    /// The port the bridge listens on (a loopback `Host` must name it).
    pub(super) port: u16,
    pub(super) recorder: Arc<RecorderControl>,
    pub(super) stats: Arc<ServerStats>,
    /// Becomes `true` when the server shuts down, so clients get a close frame.
    pub(super) stopping: watch::Receiver<bool>,
    /// Held by every task that holds the state; its receiver learns when the
    /// last one is gone.
    pub(super) _alive: mpsc::Sender<()>,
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

/// The recorder of a server: where recordings go and the running one.
pub(super) struct RecorderControl {
    pub(super) base: Option<PathBuf>,
    pub(super) running: std::sync::Mutex<Option<Recording>>,
}

impl RecorderControl {
    /// Starts a recording unless one runs.
    pub(super) fn start(&self, source: &RunningSource) -> anyhow::Result<()> {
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
    pub(super) fn stop(
        &self,
        source: &RunningSource,
    ) -> anyhow::Result<Option<(u64, u64, PathBuf)>> {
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
    pub(super) fn account(&self) -> Option<(u64, u64, PathBuf)> {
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
