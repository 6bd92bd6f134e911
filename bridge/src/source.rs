//! Frame-set sources.
//!
//! Every source implements [`Source`] ([`open`] makes the one a
//! [`SourceKind`] names). A source runs on its own named thread, produces synchronized frame sets at
//! its frame rate and publishes each one, encoded once as a
//! [`solver::wire::ServerMessage::FrameSet`], on a broadcast channel. The
//! channel keeps the newest few sets only: a receiver that falls behind loses
//! the oldest ones (and sees the gap in the sequence numbers), so a slow client
//! can never stall the source.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use bytes::Bytes;
use nalgebra::Isometry3;
use solver::camera::{Camera, Interior, Point2, WorldFromCamera};
use solver::image::GrayImage;
use solver::rig::Rig;
use solver::synth::{SynthConfig, SyntheticScene};
use solver::wire::{CameraImage, FrameSet, ServerMessage, StreamInfo, WireError};
use tokio::sync::broadcast;

use crate::recorder::{RecordedSet, RecorderFeed};
use crate::recording::{Capture, CaptureCamera};

/// Frame sets a client may fall behind before it loses the oldest.
pub const CLIENT_QUEUE_FRAME_SETS: usize = 4;

/// Which source feeds the stream.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum SourceKind {
    /// The built-in synthetic capture of `solver::synth`.
    #[default]
    Synthetic,
    /// The synthetic capture at another image size (load tests).
    SyntheticSized {
        /// Image width, pixels.
        width: u32,
        /// Image height, pixels.
        height: u32,
    },
    /// A capture directory (a recording, `bodycap synth`'s output) played at
    /// its recorded speed, over and over.
    Replay(PathBuf),
    /// V4L2 cameras (Linux), free running, grouped into sets by their
    /// timestamps ([`crate::triplets`]).
    Cameras {
        /// Device paths, in camera order.
        paths: Vec<PathBuf>,
        /// Image width, pixels.
        width: u32,
        /// Image height, pixels.
        height: u32,
    },
}

impl std::str::FromStr for SourceKind {
    type Err = String;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        match name {
            "synthetic" => Ok(Self::Synthetic),
            other => Err(format!("unknown source {other:?}; available: synthetic")),
        }
    }
}

/// One published frame set.
#[derive(Clone, Debug)]
pub struct PublishedFrameSet {
    /// The set's sequence number.
    pub sequence: u64,
    /// Capture time, microseconds since the stream started.
    pub capture_time_us: u64,
    /// The encoded wire message.
    pub message: Bytes,
    /// The images, each with its camera index (for previews and targets).
    pub images: Arc<Vec<(u8, GrayImage)>>,
}

/// Counters a running source keeps.
#[derive(Debug, Default)]
pub struct SourceStats {
    /// Frame sets produced.
    pub produced: AtomicU64,
    /// Frame sets that could not be produced on time (the source fell behind
    /// its frame rate and skipped a slot).
    pub late: AtomicU64,
    /// Cameras that stopped delivering mid-capture.
    pub cameras_lost: AtomicU64,
}

/// Why a source could not start.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The stream description could not be encoded.
    #[error("cannot describe the stream: {0}")]
    Wire(#[from] WireError),
    /// The source thread could not be started.
    #[error("cannot start the source thread: {0}")]
    Thread(#[from] std::io::Error),
    /// The capture to replay could not be opened.
    #[error("cannot replay: {0}")]
    Replay(String),
    /// A camera could not be opened.
    #[error("camera: {0}")]
    Camera(String),
}

/// A running source.
pub struct RunningSource {
    /// The encoded `StreamInfo` message, sent first to every client.
    pub stream_info: Bytes,
    /// The nominal frame rate, frames per second.
    pub frame_rate_hz: f64,
    /// Where frame sets are published.
    pub frames: broadcast::Sender<PublishedFrameSet>,
    /// Counters.
    pub stats: Arc<SourceStats>,
    /// The cameras' calibration, as the stream describes it.
    pub calibration: Vec<Camera>,
    /// The running recording's feed, if any: every set goes there first.
    pub recorder: Arc<Mutex<Option<RecorderFeed>>>,
    /// The cameras, as a recording's header names them.
    pub cameras: Vec<CaptureCamera>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// A producer of synchronized frame sets — the synthetic capture, a replay,
/// V4L2 cameras — run by [`RunningSource::run`] on its own thread.
pub trait Source: Send + 'static {
    /// For people, in `StreamInfo` ("synthetic", a recording, device paths).
    fn name(&self) -> String;
    /// Nominal frame rate, frames per second.
    fn frame_rate_hz(&self) -> f64;
    /// The cameras' calibration as the stream describes it.
    fn cameras(&self) -> Vec<Camera>;
    /// Produces sets into `thread.outputs` until `thread.stop`; capture
    /// times count from `thread.started`.
    fn run(self: Box<Self>, thread: SourceThread<'_>);
}

/// Opens the source `kind` names (cameras are opened here, so a missing
/// device is an error before anything runs).
pub fn open(kind: SourceKind, frame_rate_hz: f64) -> Result<Box<dyn Source>, SourceError> {
    let synthetic = SynthConfig {
        frame_rate_hz,
        ..SynthConfig::default()
    };
    Ok(match kind {
        SourceKind::Synthetic => Box::new(Synthetic(SyntheticScene::new(synthetic))),
        SourceKind::SyntheticSized { width, height } => {
            Box::new(Synthetic(SyntheticScene::new(SynthConfig {
                width_px: width,
                height_px: height,
                ..synthetic
            })))
        }
        SourceKind::Replay(dir) => {
            let capture = Capture::open(&dir).map_err(|e| SourceError::Replay(format!("{e:#}")))?;
            capture
                .verify()
                .map_err(|e| SourceError::Replay(format!("{e:#}")))?;
            Box::new(Replay(capture))
        }
        SourceKind::Cameras {
            paths,
            width,
            height,
        } => open_cameras(&paths, width, height, frame_rate_hz)?,
    })
}

/// The built-in synthetic capture.
struct Synthetic(SyntheticScene);

impl Source for Synthetic {
    fn name(&self) -> String {
        "synthetic".into()
    }

    fn frame_rate_hz(&self) -> f64 {
        self.0.config().frame_rate_hz
    }

    fn cameras(&self) -> Vec<Camera> {
        self.0.cameras().to_vec()
    }

    fn run(mut self: Box<Self>, thread: SourceThread<'_>) {
        run_synthetic(&mut self.0, thread);
    }
}

/// A capture directory played over and over at its recorded speed.
struct Replay(Capture);

impl Source for Replay {
    fn name(&self) -> String {
        format!("replay of {}", self.0.dir.display())
    }

    fn frame_rate_hz(&self) -> f64 {
        self.0.header.frame_rate_hz
    }

    fn cameras(&self) -> Vec<Camera> {
        replay_calibration(&self.0)
    }

    fn run(self: Box<Self>, thread: SourceThread<'_>) {
        run_replay(&self.0, thread);
    }
}

impl RunningSource {
    /// Opens the source `kind` names and starts it on its own thread.
    pub fn start(kind: SourceKind, frame_rate_hz: f64) -> Result<Self, SourceError> {
        Self::run(open(kind, frame_rate_hz)?)
    }

    /// Describes `source` to clients and runs it on its own thread.
    pub fn run(source: Box<dyn Source>) -> Result<Self, SourceError> {
        let (name, frame_rate_hz, calibration) =
            (source.name(), source.frame_rate_hz(), source.cameras());
        Self::spawn(name, frame_rate_hz, calibration, move |thread| {
            source.run(thread);
        })
    }

    /// Describes the stream and runs `produce` on the source thread.
    fn spawn(
        name: String,
        frame_rate_hz: f64,
        calibration: Vec<Camera>,
        produce: impl FnOnce(SourceThread<'_>) + Send + 'static,
    ) -> Result<Self, SourceError> {
        // `capture_time_us = 0`, on both clocks.
        let (started, started_unix_us) = (Instant::now(), unix_now_us());
        let stream_info = ServerMessage::StreamInfo(StreamInfo {
            source: name,
            frame_rate_hz,
            started_unix_us,
            cameras: calibration.clone(),
        })
        .encode()?;
        let (frames, _) = broadcast::channel(CLIENT_QUEUE_FRAME_SETS);
        let stats = Arc::new(SourceStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let recorder: Arc<Mutex<Option<RecorderFeed>>> = Arc::new(Mutex::new(None));
        let cameras = calibration.iter().map(CaptureCamera::from).collect();
        let thread = {
            let outputs = Outputs {
                frames: frames.clone(),
                recorder: Arc::clone(&recorder),
            };
            let (stats, stop) = (Arc::clone(&stats), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("source".into())
                .spawn(move || {
                    produce(SourceThread {
                        outputs: &outputs,
                        stats: &stats,
                        stop: &stop,
                        started,
                    });
                })?
        };
        Ok(Self {
            stream_info: stream_info.into(),
            frame_rate_hz,
            frames,
            stats,
            calibration,
            recorder,
            cameras,
            stop,
            thread: Some(thread),
        })
    }
}

/// The `StreamInfo` of a capture a client watches as the recording `name`
/// (its capture times counted from now).
pub fn capture_stream_info(capture: &Capture, name: &str) -> Result<Bytes, WireError> {
    Ok(ServerMessage::StreamInfo(StreamInfo {
        source: format!("recording {name}"),
        frame_rate_hz: capture.header.frame_rate_hz,
        started_unix_us: unix_now_us(),
        cameras: replay_calibration(capture),
    })
    .encode()?
    .into())
}

/// The wall clock, microseconds since 1970 (0 before it).
fn unix_now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// A capture's calibration: its `rig.json` when it has one (recordings and
/// `bodycap synth` write it), else nominal cameras of its image sizes.
fn replay_calibration(capture: &Capture) -> Vec<Camera> {
    let rig = std::fs::read_to_string(capture.dir.join("rig.json"))
        .ok()
        .and_then(|text| Rig::from_json(&text).ok())
        .filter(|rig| rig.cameras.len() == capture.header.cameras.len());
    match rig {
        Some(rig) => rig.cameras,
        None => capture
            .header
            .cameras
            .iter()
            .map(|c| Camera {
                name: c.name.clone(),
                width_px: c.width_px,
                height_px: c.height_px,
                // Uncalibrated: a principal distance of one image width, at
                // the origin looking along +z.
                interior: Interior::pinhole(
                    f64::from(c.width_px),
                    Point2::new(f64::from(c.width_px) / 2.0, f64::from(c.height_px) / 2.0),
                ),
                world_from_camera: WorldFromCamera(Isometry3::identity()),
            })
            .collect(),
    }
}

/// What a source's thread runs with: where its sets go, its counters, the
/// flag that tells it to stop, and the instant its capture times count from.
#[derive(Clone, Copy)]
pub struct SourceThread<'a> {
    /// Where the sets go.
    pub outputs: &'a Outputs,
    /// The source's counters.
    pub stats: &'a SourceStats,
    /// Set when the source is to stop.
    pub stop: &'a AtomicBool,
    /// The instant of `capture_time_us = 0`.
    pub started: Instant,
}

/// Where a source's sets go: the recorder (when one runs) and the clients.
pub struct Outputs {
    frames: broadcast::Sender<PublishedFrameSet>,
    recorder: Arc<Mutex<Option<RecorderFeed>>>,
}

impl Outputs {
    /// A complete set: to the recorder, then to the clients.
    pub fn emit(
        &self,
        stats: &SourceStats,
        sequence: u64,
        capture_time_us: u64,
        images: Vec<GrayImage>,
    ) {
        self.record(sequence, capture_time_us, &images);
        publish(
            self,
            stats,
            sequence,
            capture_time_us,
            images.into_iter().enumerate(),
        );
    }

    /// Hands the set to the recorder (a copy, only while recording).
    fn record(&self, sequence: u64, capture_time_us: u64, images: &[GrayImage]) {
        // A poisoned lock means a panic elsewhere; recording stops, the
        // stream goes on.
        let feed = self.recorder.lock().ok().and_then(|guard| guard.clone());
        if let Some(feed) = feed {
            feed.offer(RecordedSet {
                sequence,
                capture_time_us,
                images: images.to_vec(),
            });
        }
    }
}

/// Renders and publishes frame sets at the scene's frame rate until `stop`.
/// Capture times are the nominal slot times, so they are exact multiples of
/// the frame period even when the thread wakes late.
fn run_synthetic(scene: &mut SyntheticScene, thread: SourceThread<'_>) {
    let frame_rate_hz = scene.config().frame_rate_hz;
    let period = Duration::from_secs_f64(1.0 / frame_rate_hz);
    let mut next_slot = thread.started;
    let mut sequence = 0_u64;
    while !thread.stop.load(Ordering::Relaxed) {
        let capture_time_us = (next_slot - thread.started).as_micros() as u64;
        thread.outputs.emit(
            thread.stats,
            sequence,
            capture_time_us,
            scene.render_frame(sequence),
        );
        sequence += 1;
        next_slot += period;
        let now = Instant::now();
        if now > next_slot + period {
            // Fell behind by more than a frame: skip the missed slots.
            let missed = ((now - next_slot).as_secs_f64() * frame_rate_hz) as u64;
            thread.stats.late.fetch_add(missed, Ordering::Relaxed);
            sequence += missed;
            next_slot += period * missed as u32;
        }
        if let Some(wait) = next_slot.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
}

/// Plays `capture` at its recorded speed, from the start again at its end,
/// until `stop`; sequence numbers and capture times keep counting up.
fn run_replay(capture: &Capture, thread: SourceThread<'_>) {
    let rate_hz = capture.header.frame_rate_hz;
    let rate_hz = if rate_hz.is_finite() && rate_hz > 0.0 {
        rate_hz.clamp(MIN_FRAME_RATE_HZ, 1000.0)
    } else {
        DEFAULT_REPLAY_RATE_HZ
    };
    let period_us = (1e6 / rate_hz) as u64;
    let offsets = replay_offsets_us(capture.frames.iter().map(|f| f.capture_time_us), period_us);
    // One loop lasts the recording plus one frame period.
    let loop_us = offsets.last().copied().unwrap_or(0) + period_us;
    if offsets.is_empty() {
        // Nothing to play: wait for the stop.
        while !thread.stop.load(Ordering::Relaxed) {
            std::thread::sleep(STOP_POLL);
        }
        return;
    }
    let mut sequence = 0_u64;
    for round in 0_u64.. {
        for (index, offset_us) in offsets.iter().enumerate() {
            let capture_time_us = round.saturating_mul(loop_us).saturating_add(*offset_us);
            let Some(due) = thread
                .started
                .checked_add(Duration::from_micros(capture_time_us))
            else {
                return;
            };
            // Sleep in short slices, so that a stop is heard at once.
            loop {
                if thread.stop.load(Ordering::Relaxed) {
                    return;
                }
                let Some(wait) = due.checked_duration_since(Instant::now()) else {
                    break;
                };
                std::thread::sleep(wait.min(STOP_POLL));
            }
            match capture.images(index) {
                Ok(images) => thread
                    .outputs
                    .emit(thread.stats, sequence, capture_time_us, images),
                Err(error) => {
                    // Logged at the first and then every hundredth, not 25 a
                    // second.
                    let unread = thread.stats.late.fetch_add(1, Ordering::Relaxed);
                    if unread.is_multiple_of(UNREAD_LOG_EVERY) {
                        tracing::warn!(
                            error = format!("{error:#}"),
                            index,
                            unread = unread + 1,
                            "cannot read a recorded frame set"
                        );
                    }
                }
            }
            sequence += 1;
        }
    }
}

/// A replayed set that cannot be read is logged once in this many.
const UNREAD_LOG_EVERY: u64 = 100;
/// Replay's frame rate where the recording's is unusable, frames/s.
const DEFAULT_REPLAY_RATE_HZ: f64 = 25.0;
/// The longest pause replay keeps between two recorded sets, µs (a
/// recording paused for an hour replays without the hour).
const MAX_REPLAY_GAP_US: u64 = 5_000_000;
/// How often a sleeping source looks whether it should stop.
const STOP_POLL: Duration = Duration::from_millis(50);

/// Each recorded set's time from the first, µs: the recorded differences,
/// but a time that goes back (an out-of-order or wrapped clock) counts one
/// frame period and a pause counts at most [`MAX_REPLAY_GAP_US`] — never
/// negative, never ages.
fn replay_offsets_us(times_us: impl Iterator<Item = u64>, period_us: u64) -> Vec<u64> {
    let mut offsets = Vec::new();
    let mut previous: Option<u64> = None;
    let mut offset = 0_u64;
    for time in times_us {
        if let Some(previous) = previous {
            let step = time
                .checked_sub(previous)
                .unwrap_or(period_us)
                .min(MAX_REPLAY_GAP_US);
            offset = offset.saturating_add(step);
        }
        offsets.push(offset);
        previous = Some(time);
    }
    offsets
}

/// Encodes a set once and publishes it to every client.
fn publish(
    outputs: &Outputs,
    stats: &SourceStats,
    sequence: u64,
    capture_time_us: u64,
    images: impl IntoIterator<Item = (usize, GrayImage)>,
) {
    let frame_set = FrameSet {
        sequence,
        capture_time_us,
        images: images
            .into_iter()
            .map(|(index, image)| CameraImage {
                camera_index: index as u8,
                image,
            })
            .collect(),
    };
    match frame_set.encode() {
        Ok(message) => {
            let images = frame_set
                .images
                .into_iter()
                .map(|c| (c.camera_index, c.image))
                .collect();
            // No receiver is not an error: nobody is watching yet.
            let _ = outputs.frames.send(PublishedFrameSet {
                sequence,
                capture_time_us,
                message: message.into(),
                images: Arc::new(images),
            });
            stats.produced.fetch_add(1, Ordering::Relaxed);
        }
        Err(error) => {
            tracing::error!(%error, sequence, "cannot encode frame set");
        }
    }
}

/// V4L2 cameras, free running, grouped into sets by their timestamps.
#[cfg(target_os = "linux")]
struct Cameras {
    streams: Vec<crate::cameras::CameraStream>,
    names: Vec<String>,
    frame_rate_hz: f64,
    calibration: Vec<Camera>,
}

#[cfg(target_os = "linux")]
impl Source for Cameras {
    fn name(&self) -> String {
        format!("cameras {}", self.names.join(", "))
    }

    fn frame_rate_hz(&self) -> f64 {
        self.frame_rate_hz
    }

    fn cameras(&self) -> Vec<Camera> {
        self.calibration.clone()
    }

    fn run(self: Box<Self>, thread: SourceThread<'_>) {
        let Self {
            streams,
            names,
            frame_rate_hz,
            ..
        } = *self;
        run_cameras(streams, &names, frame_rate_hz, thread);
    }
}

/// Opens the cameras (each is read on its own thread once running).
#[cfg(target_os = "linux")]
fn open_cameras(
    paths: &[PathBuf],
    width: u32,
    height: u32,
    frame_rate_hz: f64,
) -> Result<Box<dyn Source>, SourceError> {
    use crate::cameras::CameraStream;
    if paths.is_empty() {
        return Err(SourceError::Camera("no camera named".into()));
    }
    let mut streams = Vec::with_capacity(paths.len());
    for path in paths {
        streams.push(
            CameraStream::open(path, width, height, frame_rate_hz)
                .map_err(|e| SourceError::Camera(format!("{e:#}")))?,
        );
    }
    // Uncalibrated until a calibration is loaded: nominal cameras.
    let calibration = paths
        .iter()
        .map(|path| Camera {
            name: path.display().to_string(),
            width_px: width,
            height_px: height,
            interior: Interior::pinhole(
                f64::from(width),
                Point2::new(f64::from(width) / 2.0, f64::from(height) / 2.0),
            ),
            world_from_camera: WorldFromCamera(Isometry3::identity()),
        })
        .collect();
    Ok(Box::new(Cameras {
        streams,
        names: paths.iter().map(|p| p.display().to_string()).collect(),
        frame_rate_hz,
        calibration,
    }))
}

#[cfg(not(target_os = "linux"))]
fn open_cameras(
    _paths: &[PathBuf],
    _width: u32,
    _height: u32,
    _frame_rate_hz: f64,
) -> Result<Box<dyn Source>, SourceError> {
    Err(SourceError::Camera("V4L2 cameras need Linux".into()))
}

/// Reads every camera on its own thread and publishes the grouped sets until
/// `stop`; a camera that fails is reported and the others go on.
#[cfg(target_os = "linux")]
fn run_cameras(
    streams: Vec<crate::cameras::CameraStream>,
    names: &[String],
    frame_rate_hz: f64,
    thread: SourceThread<'_>,
) {
    use crate::triplets::{Grouper, TimedFrame};
    let (sender, receiver) = std::sync::mpsc::channel();
    let stop_readers = Arc::new(AtomicBool::new(false));
    let mut readers = Vec::new();
    for (camera, mut stream) in streams.into_iter().enumerate() {
        let (sender, stop_readers) = (sender.clone(), Arc::clone(&stop_readers));
        let reader = std::thread::Builder::new()
            .name(format!("camera-{camera}"))
            .spawn(move || {
                while !stop_readers.load(Ordering::Relaxed) {
                    let frame = stream.next_frame();
                    let failed = frame.is_err();
                    if sender.send((camera, frame)).is_err() || failed {
                        return;
                    }
                }
            });
        match reader {
            Ok(reader) => readers.push(reader),
            Err(error) => tracing::error!(%error, camera, "cannot start a camera thread"),
        }
    }
    drop(sender);
    let mut grouper = Grouper::new(names.len(), frame_rate_hz);
    let (mut first_us, mut sequence) = (None, 0_u64);
    while !thread.stop.load(Ordering::Relaxed) {
        let Ok((camera, frame)) = receiver.recv_timeout(Duration::from_millis(200)) else {
            continue;
        };
        match frame {
            Ok((image, capture_time_us)) => {
                for set in grouper.push(
                    camera,
                    TimedFrame {
                        capture_time_us,
                        image,
                    },
                ) {
                    // The driver's clock placed on the stream's by the first
                    // set (taken as captured when it arrived).
                    let start = *first_us.get_or_insert_with(|| {
                        set.capture_time_us
                            .saturating_sub(thread.started.elapsed().as_micros() as u64)
                    });
                    let time_us = set.capture_time_us.saturating_sub(start);
                    let images: Vec<GrayImage> =
                        set.images.iter().map(|(_, i)| i.clone()).collect();
                    thread.outputs.record(sequence, time_us, &images);
                    publish(thread.outputs, thread.stats, sequence, time_us, set.images);
                    sequence += 1;
                }
            }
            Err(error) => {
                thread.stats.cameras_lost.fetch_add(1, Ordering::Relaxed);
                tracing::error!(
                    camera = names[camera],
                    error = format!("{error:#}"),
                    "a camera stopped; the others go on (and a recording keeps what it has)"
                );
                grouper.remove_camera(camera);
            }
        }
    }
    stop_readers.store(true, Ordering::Relaxed);
    drop(receiver);
    for reader in readers {
        let _ = reader.join();
    }
    let grouped = grouper.stats();
    tracing::info!(
        sets = grouped.sets,
        dropped = grouped.dropped_frames,
        skew_max_us = ?grouped.skew_max_us,
        "cameras closed"
    );
}

/// How long a stopped source's thread may take to end before it is left
/// to end on its own (a camera that no longer delivers blocks its read).
const SOURCE_STOP_WAIT: Duration = Duration::from_millis(500);

impl Drop for RunningSource {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let Some(thread) = self.thread.take() else {
            return;
        };
        let asked = Instant::now();
        while !thread.is_finished() && asked.elapsed() < SOURCE_STOP_WAIT {
            std::thread::sleep(Duration::from_millis(5));
        }
        if !thread.is_finished() {
            tracing::warn!(
                "the source thread did not stop within {SOURCE_STOP_WAIT:?}; it is left to end on its own"
            );
        } else if thread.join().is_err() {
            tracing::error!("the source thread panicked");
        }
    }
}

/// The slowest frame rate a source runs at and a client may ask for,
/// frames/s (one set every 100 s).
pub const MIN_FRAME_RATE_HZ: f64 = 0.01;

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 24, finding 10: out-of-order capture times neither wrap nor
    /// sleep for ages; a long pause is kept short.
    #[test]
    fn replay_times_never_go_back_or_wait_for_ages() {
        let times = [1_000_000, 1_040_000, 500, 1_080_000, 9_000_000_000];
        let offsets = replay_offsets_us(times.into_iter(), 40_000);
        assert_eq!(offsets, vec![0, 40_000, 80_000, 1_159_500, 6_159_500]);
        assert!(offsets.windows(2).all(|w| w[0] <= w[1]));
        assert!(replay_offsets_us(std::iter::empty(), 40_000).is_empty());
    }

    #[test]
    fn synthetic_source_publishes_decodable_triplets_in_order() {
        let source = RunningSource::start(SourceKind::Synthetic, 50.0).expect("starts");
        let mut frames = source.frames.subscribe();
        let info = ServerMessage::decode(&source.stream_info).expect("stream info decodes");
        let ServerMessage::StreamInfo(info) = info else {
            panic!("not a StreamInfo")
        };
        assert_eq!(info.cameras.len(), 3);

        let mut last_sequence = None;
        for _ in 0..5 {
            let published = frames.blocking_recv().expect("source runs");
            let Ok(ServerMessage::FrameSet(set)) = ServerMessage::decode(&published.message) else {
                panic!("frame set does not decode");
            };
            assert_eq!(set.sequence, published.sequence);
            assert_eq!(set.images.len(), 3);
            assert!(last_sequence.is_none_or(|last| set.sequence > last));
            last_sequence = Some(set.sequence);
        }
    }

    #[test]
    fn a_missing_camera_is_named() {
        let missing = PathBuf::from("/dev/video-none");
        let error = RunningSource::start(
            SourceKind::Cameras {
                paths: vec![missing],
                width: 640,
                height: 480,
            },
            25.0,
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(error.contains("/dev/video-none"), "{error}");
    }

    /// Issue 24, finding 12: a recording whose images are missing or of
    /// another size is refused as a source (`ChangeSource`, `--replay`), not
    /// streamed as nothing.
    #[test]
    fn a_recording_that_cannot_be_read_is_refused() {
        use crate::recording::{scratch_dir, write_one_camera_capture};
        let base = scratch_dir("unreadable");
        let image = GrayImage::from_pixels(4, 3, vec![0; 12]).expect("sized");
        let wrong = GrayImage::from_pixels(5, 3, vec![0; 15]).expect("sized");
        let missing = base.join("missing");
        write_one_camera_capture(&missing, &[image]);
        for entry in std::fs::read_dir(missing.join("cam1"))
            .expect("folder")
            .flatten()
        {
            std::fs::remove_file(entry.path()).expect("removes");
        }
        let sized = base.join("sized");
        write_one_camera_capture(&sized, &[wrong]);
        for dir in [missing, sized] {
            let error = RunningSource::start(SourceKind::Replay(dir.clone()), 25.0)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(
                error.contains("cannot be read"),
                "{}: {error}",
                dir.display()
            );
        }
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn unknown_source_names_are_explained() {
        let error = "webcam".parse::<SourceKind>().expect_err("not a source");
        assert!(error.contains("synthetic"), "{error}");
    }
}
