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
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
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

/// Image sets the writer has finished with, for the feed to fill again.
///
/// The backlog between the source and the disk grows and shrinks with the
/// disk's pace. Were each set's copy allocated and freed, the allocator would
/// hand the memory back whenever the backlog shrank and take it again when
/// it grew, and the bridge's resident memory would follow the disk. Reused,
/// the buffers stay what the largest backlog so far needed (at most
/// [`RECORDER_QUEUE_FRAME_SETS`] sets), and the memory stays flat.
type Spares = Arc<Mutex<Vec<Vec<GrayImage>>>>;

/// The source's end of a recording: hand it every set.
#[derive(Clone)]
pub struct RecorderFeed {
    sender: SyncSender<RecordedSet>,
    counters: Arc<RecordingCounters>,
    spares: Spares,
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

    /// Queues a copy of `images`, made in buffers the writer has finished
    /// with when their sizes match ([`Spares`]); never blocks.
    pub fn offer_copy(&self, sequence: u64, capture_time_us: u64, images: &[GrayImage]) {
        // A poisoned lock only costs the reuse.
        let spare = self.spares.lock().ok().and_then(|mut spares| spares.pop());
        let images = match spare {
            Some(mut buffers) if same_sizes(&buffers, images) => {
                for (buffer, image) in buffers.iter_mut().zip(images) {
                    buffer.pixels_mut().copy_from_slice(image.pixels());
                }
                buffers
            }
            _ => images.to_vec(),
        };
        self.offer(RecordedSet {
            sequence,
            capture_time_us,
            images,
        });
    }
}

/// Whether two image sets have the same number of images, of the same sizes.
fn same_sizes(a: &[GrayImage], b: &[GrayImage]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.width() == y.width() && x.height() == y.height())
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
        let spares = Spares::default();
        let thread = {
            let counters = Arc::clone(&counters);
            let spares = Arc::clone(&spares);
            std::thread::Builder::new()
                .name("recorder".into())
                .spawn(move || write_sets(writer, &receiver, &counters, &spares))
                .context("cannot start the recorder thread")?
        };
        tracing::info!(dir = %dir.display(), "recording started");
        Ok((
            Self {
                dir,
                counters: Arc::clone(&counters),
                thread: Some(thread),
            },
            RecorderFeed {
                sender,
                counters,
                spares,
            },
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
    spares: &Mutex<Vec<Vec<GrayImage>>>,
) -> anyhow::Result<()> {
    // Ends when every feed is gone and the queue is empty.
    while let Ok(set) = receiver.recv() {
        writer.append(set.sequence, set.capture_time_us, &set.images)?;
        counters.written.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut spares) = spares.lock()
            && spares.len() < RECORDER_QUEUE_FRAME_SETS
        {
            spares.push(set.images);
        }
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

    #[test]
    fn copies_reuse_the_writers_buffers_and_keep_every_set() -> anyhow::Result<()> {
        let base =
            std::env::temp_dir().join(format!("bodycap-recorder-reuse-{}", std::process::id()));
        let cameras = vec![
            CaptureCamera {
                name: "left".into(),
                width_px: 8,
                height_px: 4,
            };
            2
        ];
        let (recording, feed) = Recording::start(&base, 25.0, cameras, &[])?;
        for sequence in 0..12_u64 {
            let images = vec![
                GrayImage::from_pixels(8, 4, vec![sequence as u8; 32])?,
                GrayImage::from_pixels(8, 4, vec![100 + sequence as u8; 32])?,
            ];
            feed.offer_copy(sequence, sequence * 40_000, &images);
            // Each set written before the next is offered: the next copy
            // goes into its buffers.
            let waited = std::time::Instant::now();
            while recording.counters.written.load(Ordering::Relaxed) <= sequence {
                anyhow::ensure!(
                    waited.elapsed().as_secs() < 10,
                    "set {sequence} not written"
                );
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
        // One set of buffers served all twelve.
        let spares = feed.spares.lock().map(|s| s.len()).unwrap_or(usize::MAX);
        assert_eq!(spares, 1);
        drop(feed);
        let dir = recording.dir.clone();
        recording.finish()?;
        let capture = Capture::open(&dir)?;
        assert_eq!(capture.frames.len(), 12);
        for k in 0..12 {
            let images = capture.images(k)?;
            assert_eq!(images[0].pixels()[31], k as u8);
            assert_eq!(images[1].pixels()[0], 100 + k as u8);
        }
        let _ = std::fs::remove_dir_all(&base);
        // Buffers of other sizes are not filled: a copy is made anew.
        let set = [GrayImage::new(8, 4), GrayImage::new(8, 4)];
        assert!(same_sizes(&set, &set.clone()));
        assert!(!same_sizes(
            &set,
            &[GrayImage::new(4, 8), GrayImage::new(8, 4)]
        ));
        assert!(!same_sizes(&set, &set[..1]));
        Ok(())
    }
}
