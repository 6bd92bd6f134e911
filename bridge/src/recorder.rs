//! Recording the live stream: every frame set the source produces, written
//! as a capture directory ([`crate::recording`]) on its own thread.
//!
//! The source hands each set to the recorder through a queue of
//! [`RECORDER_QUEUE_FRAME_SETS`] (seconds of video) before it encodes the set
//! for the clients, so a slow client never costs the recording a frame and
//! a slow disk never stalls the stream: if the disk falls that far behind,
//! the sets it could not take are counted as lost, never waited for.
//!
//! Crash safety comes from the format: each set's images are written before
//! its line is appended (and flushed) to `frames.jsonl`, and a torn last line
//! is skipped on reading, so a bridge killed outright (SIGKILL) leaves a
//! capture of every set written before — the operating system keeps what a
//! dead process wrote. The writer also syncs every half second of video to
//! the disk ([`crate::recording::CaptureWriter::append`]), so that a machine
//! that loses power keeps all but the last moments, and the dirty pages of a
//! long recording never pile up into writeback stalls of the whole process.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use anyhow::Context as _;
use solver::camera::Camera;
use solver::image::GrayImage;
use solver::rig::Rig;

use crate::recording::{CaptureCamera, CaptureWriter};

/// Frame sets the recorder may fall behind before sets are lost (about five
/// seconds at 25 frames/s).
pub const RECORDER_QUEUE_FRAME_SETS: usize = 128;

/// One frame set for the recorder.
pub struct RecordedSet {
    /// Its sequence number.
    pub sequence: u64,
    /// Capture time, microseconds since the stream started.
    pub capture_time_us: u64,
    /// One image per camera.
    pub images: Vec<GrayImage>,
}

/// The counters of a recording.
#[derive(Debug, Default)]
pub struct RecordingCounters {
    /// Frame sets written.
    pub written: AtomicU64,
    /// Frame sets the recorder could not take (its queue was full).
    pub lost: AtomicU64,
}

/// The source's end of a recording: hand it every set.
#[derive(Clone)]
pub struct RecorderFeed {
    sender: SyncSender<RecordedSet>,
    counters: Arc<RecordingCounters>,
}

impl RecorderFeed {
    /// Queues a set; never blocks (a full queue counts the set as lost).
    pub fn offer(&self, set: RecordedSet) {
        match self.sender.try_send(set) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.counters.lost.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// A running recording.
pub struct Recording {
    /// Its capture directory.
    pub dir: PathBuf,
    /// Its counters.
    pub counters: Arc<RecordingCounters>,
    thread: Option<JoinHandle<anyhow::Result<()>>>,
}

impl Recording {
    /// Creates a fresh capture directory under `base` (`rec-<seconds since
    /// 1970>`, numbered if taken) with the stream's `calibration` as its
    /// `rig.json`, and starts its writer; the feed goes to the source.
    ///
    /// # Errors
    /// The directory or its header cannot be written.
    pub fn start(
        base: &Path,
        frame_rate_hz: f64,
        cameras: Vec<CaptureCamera>,
        calibration: &[Camera],
    ) -> anyhow::Result<(Self, RecorderFeed)> {
        std::fs::create_dir_all(base)
            .with_context(|| format!("cannot create {}", base.display()))?;
        let seconds = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let dir = (0..1000)
            .map(|n| {
                base.join(if n == 0 {
                    format!("rec-{seconds}")
                } else {
                    format!("rec-{seconds}-{n}")
                })
            })
            .find(|dir| !dir.exists())
            .context("no free recording name")?;
        let writer = CaptureWriter::create(&dir, frame_rate_hz, cameras)?;
        // The stream's calibration, so that a replay describes its cameras
        // (a stream without one leaves it out: replay then takes nominal
        // cameras of the images' sizes).
        if !calibration.is_empty() {
            let rig = Rig {
                cameras: calibration.to_vec(),
            };
            std::fs::write(dir.join("rig.json"), rig.to_json()?)
                .with_context(|| format!("cannot write {}", dir.join("rig.json").display()))?;
        }
        let (sender, receiver) = sync_channel(RECORDER_QUEUE_FRAME_SETS);
        let counters = Arc::new(RecordingCounters::default());
        let thread = {
            let counters = Arc::clone(&counters);
            std::thread::Builder::new()
                .name("recorder".into())
                .spawn(move || write_sets(writer, &receiver, &counters))
                .context("cannot start the recorder thread")?
        };
        tracing::info!(dir = %dir.display(), "recording started");
        Ok((
            Self {
                dir,
                counters: Arc::clone(&counters),
                thread: Some(thread),
            },
            RecorderFeed { sender, counters },
        ))
    }

    /// Waits until every queued set is written (the source must have
    /// dropped its feed); the writer's error, if it stopped on one.
    ///
    /// # Errors
    /// A set that could not be written.
    pub fn finish(mut self) -> anyhow::Result<()> {
        let outcome = match self.thread.take() {
            Some(thread) => thread
                .join()
                .unwrap_or_else(|_| Err(anyhow::anyhow!("the recorder thread panicked"))),
            None => Ok(()),
        };
        tracing::info!(
            dir = %self.dir.display(),
            written = self.counters.written.load(Ordering::Relaxed),
            lost = self.counters.lost.load(Ordering::Relaxed),
            "recording closed"
        );
        outcome
    }
}

fn write_sets(
    mut writer: CaptureWriter,
    receiver: &Receiver<RecordedSet>,
    counters: &RecordingCounters,
) -> anyhow::Result<()> {
    // Ends when every feed is gone and the queue is empty.
    while let Ok(set) = receiver.recv() {
        writer.append(set.sequence, set.capture_time_us, &set.images)?;
        counters.written.fetch_add(1, Ordering::Relaxed);
    }
    writer.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::Capture;

    #[test]
    fn every_offered_set_is_written_and_reads_back() -> anyhow::Result<()> {
        let base = std::env::temp_dir().join(format!("bodycap-recorder-{}", std::process::id()));
        let cameras = vec![
            CaptureCamera {
                name: "left".into(),
                width_px: 8,
                height_px: 4,
            };
            2
        ];
        let (recording, feed) = Recording::start(&base, 25.0, cameras, &[])?;
        for sequence in 0..20 {
            let image = GrayImage::from_pixels(8, 4, vec![sequence as u8; 32])?;
            feed.offer(RecordedSet {
                sequence,
                capture_time_us: sequence * 40_000,
                images: vec![image.clone(), image],
            });
        }
        drop(feed);
        let dir = recording.dir.clone();
        recording.finish()?;
        let capture = Capture::open(&dir)?;
        assert_eq!(capture.frames.len(), 20);
        assert_eq!(capture.images(7)?[1].pixels()[0], 7);
        let _ = std::fs::remove_dir_all(&base);
        Ok(())
    }
}
