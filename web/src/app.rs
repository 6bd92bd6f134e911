//! Page state, the animation loop and the status line.
//!
//! Data flows one way: the [`Stream`] delivers decoded messages into [`App`];
//! the animation loop (`requestAnimationFrame`) paints the newest frame set,
//! draws the 3-D view and refreshes the status line. Painting only the newest
//! set keeps the page responsive when sets arrive faster than it can draw.
//!
//! Page parameters choose what the bridge sends: `?fps=N` at most N sets a
//! second, `?preview=S` JPEG previews reduced S times (`&quality=Q`, default
//! 70) instead of full images, `?targets=1` the targets the bridge detects,
//! drawn over the images. The controls list the bridge's recordings, play,
//! pause, step and seek one privately, and (with the operator's token)
//! record or replay a recording to every viewer.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::{Rc, Weak};

use solver::wire::{
    ClientMessage, FrameSet, ImageDelivery, PlaybackCommand, PreviewSet, RecordingSummary,
    ServerMessage, StreamInfo, TargetSet,
};
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{
    Document, HtmlCanvasElement, HtmlElement, HtmlInputElement, MouseEvent, WheelEvent, Window,
};

use crate::camera_views::{CameraView, Painter};
use crate::dom::element;
use crate::motion_view::{Layers, MotionView};
use crate::orbit::Orbit;
use crate::scene::{BackendChoice, Scene};
use crate::stream::{Stream, StreamEvent};
use crate::worker_protocol::CalibrationSource;
use crate::workflow::{SyntheticJob, WorkerEvent, Workflow};

thread_local! {
    /// The page's one app; it lives as long as the page does.
    static APP: RefCell<Option<Rc<RefCell<App>>>> = const { RefCell::new(None) };
}

/// Window over which the received frame rate is measured, milliseconds.
const RATE_WINDOW_MS: f64 = 2000.0;
/// Least time between two status-line updates, milliseconds.
const STATUS_INTERVAL_MS: f64 = 250.0;
/// Sets of the stream the motion step takes.
const STREAM_SETS: usize = 75;
/// Sets of the stream a calibration from the bar takes (6 s at 25 fps).
const CALIBRATION_STREAM_SETS: usize = 150;
/// How near the pointer must be to a target to hover it, pixels.
const HOVER_RADIUS_PX: f64 = 10.0;
/// Depths between which epipolar curves are drawn, metres.
const EPIPOLAR_RANGE_M: (f64, f64) = (0.3, 15.0);
/// Points along an epipolar curve.
const EPIPOLAR_SAMPLES: usize = 80;
/// The cameras' colours, as the 3-D view's frustums have them.
const CAMERA_CSS_COLOURS: [&str; 6] = [
    "#ff8c1a", "#1accff", "#f233d9", "#66ff4d", "#ffff33", "#9980ff",
];
/// Eye distance when a fitted motion is shown, metres.
const MOTION_VIEW_DISTANCE_M: f32 = 4.0;
/// Wait before reconnecting after the bridge went away, milliseconds.
const RECONNECT_DELAY_MS: i32 = 2000;

/// Counts of what arrived.
#[derive(Default)]
struct ReceiveStats {
    received: u64,
    dropped: u64,
    last_sequence: Option<u64>,
    arrivals_ms: VecDeque<f64>,
    bad_messages: u64,
}

impl ReceiveStats {
    fn record(&mut self, sequence: u64, now_ms: f64) {
        self.received += 1;
        if let Some(last) = self.last_sequence
            && sequence > last
        {
            self.dropped += sequence - last - 1;
        }
        self.last_sequence = Some(sequence);
        self.arrivals_ms.push_back(now_ms);
        while self
            .arrivals_ms
            .front()
            .is_some_and(|&t| now_ms - t > RATE_WINDOW_MS)
        {
            self.arrivals_ms.pop_front();
        }
    }

    /// Frame sets per second over the last [`RATE_WINDOW_MS`].
    fn rate_hz(&self, now_ms: f64) -> f64 {
        let recent = self
            .arrivals_ms
            .iter()
            .filter(|&&t| now_ms - t <= RATE_WINDOW_MS)
            .count();
        match self.arrivals_ms.front() {
            Some(&first) if recent > 1 => {
                let span_ms = (now_ms - first).clamp(1.0, RATE_WINDOW_MS);
                (recent as f64 - 1.0) * 1000.0 / span_ms
            }
            _ => 0.0,
        }
    }
}

enum Connection {
    Connecting,
    Open,
    Closed(String),
}

/// How the page stands with the bridge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum BridgeMode {
    /// Trying to reach the bridge of the page's host, which may not exist.
    Probing,
    /// A bridge answered, or the page named one (`?bridge=`): keep trying
    /// when it goes away.
    Bridged,
    /// No bridge: the synthetic capture runs in the page.
    Standalone,
}

/// The whole page.
pub struct App {
    window: Window,
    document: Document,
    status: HtmlElement,
    camera_container: HtmlElement,
    canvas_3d: HtmlCanvasElement,
    bridge_url: String,
    /// The subscription the page's parameters ask for, if any.
    subscription: Option<ClientMessage>,
    views: Vec<CameraView>,
    /// The worker that paints the views' images (none: the page does).
    painter: Option<Rc<Painter>>,
    /// Newest preview decoded per camera (decoding is asynchronous).
    preview_sequences: Vec<u64>,
    controls: Controls,
    /// This page's playback of a recording: (name, position, sets, playing).
    playback: Option<(String, u64, u64, bool)>,
    /// The solver's worker and its panel.
    workflow: Option<Workflow>,
    /// Whether the page has a bridge, or runs alone.
    bridge_mode: BridgeMode,
    /// The worker's synthetic rig, shown when standalone.
    synthetic_rig: Option<Vec<solver::camera::Camera>>,
    /// The fitted motion in the 3-D view, and where the timeline stands.
    timeline: Timeline,
    /// The markerless job's stereo cloud, drawn over the motion.
    cloud: Vec<crate::scene::Segment>,
    /// The sketch tool of the camera views.
    pub(crate) sketch: crate::sketch::SketchTool,
    /// Local files opened in the page: while open, the views are theirs.
    local: Option<LocalFiles>,
    /// The bridge's stream description that came while local files were
    /// open (shown again when they are closed).
    held_stream_info: Option<StreamInfo>,
    /// The motion frame whose views the worker is preparing, and the one
    /// asked for since (requests go one at a time).
    frame_view_in_flight: Option<usize>,
    frame_view_wanted: Option<usize>,
    /// Sets of the stream still to pass to the worker's motion step.
    collecting: usize,
    scene: Option<Scene>,
    scene_problem: Option<String>,
    orbit: Orbit,
    dragging: bool,
    stream: Option<Stream>,
    connection: Connection,
    stream_info: Option<StreamInfo>,
    latest: Option<FrameSet>,
    latest_painted: bool,
    stats: ReceiveStats,
    last_status_ms: f64,
    frame_work_ms: FrameTimes,
    long_work: LongWork,
}

/// Exponentially weighted mean and the maximum of the page's per-frame work.
#[derive(Default)]
struct FrameTimes {
    mean_ms: f64,
    max_ms: f64,
}

impl FrameTimes {
    /// Weight of the newest frame in the running mean.
    const SMOOTHING: f64 = 0.05;

    fn record(&mut self, work_ms: f64) {
        self.mean_ms = if self.mean_ms == 0.0 {
            work_ms
        } else {
            self.mean_ms + Self::SMOOTHING * (work_ms - self.mean_ms)
        };
        self.max_ms = self.max_ms.max(work_ms);
    }
}

/// The page's handlers that ran long: the last [`LongWork::KEPT`] over
/// [`LongWork::OVER_MS`], what they handled, for how long and when (in the
/// status line's `data-long-work`, for tests and scripts: which work holds
/// the page).
#[derive(Default)]
struct LongWork {
    /// What, how long (ms) and when it started (ms on the page's clock).
    recent: VecDeque<(&'static str, f64, f64)>,
}

impl LongWork {
    /// A handler over this long is noted, ms.
    const OVER_MS: f64 = 30.0;
    /// How many are kept.
    const KEPT: usize = 24;

    fn record(&mut self, what: &'static str, started_ms: f64, work_ms: f64) {
        if work_ms > Self::OVER_MS {
            if self.recent.len() == Self::KEPT {
                self.recent.pop_front();
            }
            self.recent.push_back((what, work_ms, started_ms));
        }
    }

    /// `what: MS ms at AT ms, …`, oldest first.
    fn summary(&self) -> String {
        self.recent
            .iter()
            .map(|(what, ms, at)| format!("{what}: {ms:.0} ms at {at:.0} ms"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Local files opened in the page.
struct LocalFiles {
    sequence: Rc<crate::local_files::LocalSequence>,
    /// Whose calibration the views' cameras are (`None`: nominal).
    calibration: Option<&'static str>,
}

/// A camera of nominal geometry for images of `width` × `height` (a
/// principal distance of one image width, at the origin): enough to show
/// and to calibrate from, not to reconstruct with.
fn nominal_camera(name: &str, width: u32, height: u32) -> solver::camera::Camera {
    solver::camera::Camera {
        name: name.to_owned(),
        width_px: width,
        height_px: height,
        interior: solver::camera::Interior::pinhole(
            f64::from(width),
            solver::camera::Point2::new(f64::from(width) / 2.0, f64::from(height) / 2.0),
        ),
        world_from_camera: solver::WorldFromCamera(nalgebra::Isometry3::identity()),
    }
}

/// The bridge of the page's own host, with the page's `token` if any.
fn default_bridge_url(
    location: &web_sys::Location,
    params: &web_sys::UrlSearchParams,
) -> Result<String, String> {
    let scheme = if location.protocol().map_err(|e| js_error(&e))? == "https:" {
        "wss"
    } else {
        "ws"
    };
    // A bridge beyond loopback wants the token of the page's URL.
    let token = params
        .get("token")
        .map(|t| format!("?token={}", String::from(js_sys::encode_uri_component(&t))))
        .unwrap_or_default();
    Ok(format!(
        "{scheme}://{}/ws{token}",
        location.host().map_err(|e| js_error(&e))?
    ))
}

fn js_error(value: &JsValue) -> String {
    value.as_string().unwrap_or_else(|| format!("{value:?}"))
}

impl App {
    /// Finds the page's elements, connects to the bridge, starts the 3-D view
    /// and the animation loop.
    pub async fn launch() -> Result<(), String> {
        let window = web_sys::window().ok_or("no window")?;
        let document = window.document().ok_or("no document")?;
        let location = window.location();
        let params =
            web_sys::UrlSearchParams::new_with_str(&location.search().map_err(|e| js_error(&e))?)
                .map_err(|e| js_error(&e))?;
        let default_url = default_bridge_url(&location, &params)?;
        let explicit_bridge = params.get("bridge").is_some();
        let standalone = params
            .get("standalone")
            .is_some_and(|v| v == "1" || v == "true");
        let bridge_url = params.get("bridge").unwrap_or(default_url);
        let choice = match params.get("backend").as_deref() {
            Some("webgl2" | "webgl" | "gl") => BackendChoice::WebGl2,
            Some("webgpu") => BackendChoice::WebGpu,
            _ => BackendChoice::Auto,
        };
        let subscription = subscription_from(&params);

        let status: HtmlElement = element(&document, "status").map_err(|e| js_error(&e))?;
        let camera_container: HtmlElement =
            element(&document, "cameras").map_err(|e| js_error(&e))?;
        let canvas_3d: HtmlCanvasElement =
            element(&document, "view3d").map_err(|e| js_error(&e))?;
        fit_canvas(&window, &canvas_3d);
        let controls = Controls::find(&document).map_err(|e| js_error(&e))?;
        let timeline = Timeline::find(&document).map_err(|e| js_error(&e))?;

        let app = Rc::new(RefCell::new(Self {
            window: window.clone(),
            document,
            status,
            camera_container,
            canvas_3d: canvas_3d.clone(),
            bridge_url,
            subscription,
            views: Vec::new(),
            // `?paint=page`: the camera images painted in the page.
            painter: if params.get("paint").as_deref() == Some("page") {
                None
            } else {
                Painter::start()
            },
            preview_sequences: Vec::new(),
            controls,
            playback: None,
            workflow: None,
            bridge_mode: if standalone {
                BridgeMode::Standalone
            } else if explicit_bridge {
                BridgeMode::Bridged
            } else {
                BridgeMode::Probing
            },
            synthetic_rig: None,
            timeline,
            cloud: Vec::new(),
            sketch: crate::sketch::SketchTool::default(),
            local: None,
            held_stream_info: None,
            frame_view_in_flight: None,
            frame_view_wanted: None,
            collecting: 0,
            scene: None,
            scene_problem: None,
            orbit: Orbit::default(),
            dragging: false,
            stream: None,
            connection: Connection::Connecting,
            stream_info: None,
            latest: None,
            latest_painted: true,
            stats: ReceiveStats::default(),
            last_status_ms: f64::NEG_INFINITY,
            frame_work_ms: FrameTimes::default(),
            long_work: LongWork::default(),
        }));
        APP.with(|slot| *slot.borrow_mut() = Some(Rc::clone(&app)));
        start_workflow(&app).map_err(|e| js_error(&e))?;
        if !standalone {
            connect(&app);
        }
        install_listeners(&app, &canvas_3d).map_err(|e| js_error(&e))?;
        start_animation_loop(&app).map_err(|e| js_error(&e))?;

        match Scene::new(canvas_3d, choice).await {
            Ok(mut scene) => {
                let mut app = app.borrow_mut();
                if let Some(info) = &app.stream_info {
                    scene.set_cameras(&info.cameras);
                }
                app.scene = Some(scene);
            }
            Err(error) => {
                app.borrow_mut().scene_problem = Some(error.to_string());
                return Err(format!("the 3-D view is unavailable: {error}"));
            }
        }
        Ok(())
    }

    fn on_stream_event(&mut self, event: StreamEvent) {
        match event {
            StreamEvent::Opened => {
                self.connection = Connection::Open;
                self.bridge_mode = BridgeMode::Bridged;
                self.playback = None;
                if let Some(subscription) = self.subscription.clone() {
                    self.send(&subscription);
                }
            }
            StreamEvent::Message(ServerMessage::StreamInfo(info)) => {
                if self.local.is_some() {
                    self.held_stream_info = Some(info);
                } else {
                    self.set_stream_info(info);
                }
            }
            StreamEvent::Message(ServerMessage::FrameSet(frame_set)) => {
                self.stats.record(frame_set.sequence, self.now_ms());
                self.collect(&frame_set);
                if self.local.is_none() {
                    self.latest = Some(frame_set);
                    self.latest_painted = false;
                }
            }
            StreamEvent::Message(ServerMessage::PreviewSet(preview)) => {
                self.stats.record(preview.sequence, self.now_ms());
                if self.local.is_none() {
                    self.decode_preview(preview);
                }
            }
            StreamEvent::Message(ServerMessage::TargetSet(targets)) => {
                if self.local.is_none() {
                    self.set_targets(targets);
                }
            }
            StreamEvent::Message(ServerMessage::Error { code, message }) => {
                web_sys::console::warn_1(
                    &format!("bridge refused a message ({code:?}): {message}").into(),
                );
                self.controls.notice(&message);
            }
            StreamEvent::Message(ServerMessage::RecordingList(recordings)) => {
                if let Err(error) = self.controls.show_recordings(&self.document, &recordings) {
                    web_sys::console::warn_1(&error);
                }
            }
            StreamEvent::Message(ServerMessage::PlaybackStatus {
                name,
                position,
                frame_sets,
                playing,
            }) => {
                self.controls
                    .show_playback(&name, position, frame_sets, playing);
                self.playback = Some((name, position, frame_sets, playing));
            }
            StreamEvent::Message(ServerMessage::RecordingStatus {
                recording,
                frame_sets_written,
                frame_sets_lost,
                directory,
            }) => {
                let what = if recording {
                    "recording to"
                } else {
                    "recorded"
                };
                self.controls.notice(&format!(
                    "{what} {directory}: {frame_sets_written} sets written, {frame_sets_lost} lost"
                ));
            }
            StreamEvent::Message(ServerMessage::Pong { .. }) => {}
            StreamEvent::BadMessage(error) => {
                self.stats.bad_messages += 1;
                web_sys::console::warn_1(&format!("bodycap: undecodable message: {error}").into());
            }
            StreamEvent::Closed { code, reason } => {
                let why = if reason.is_empty() {
                    format!("code {code}")
                } else {
                    reason
                };
                self.connection = Connection::Closed(why);
                self.stream = None;
                if self.bridge_mode == BridgeMode::Probing {
                    // Served as plain files: no bridge behind the page.
                    self.go_standalone();
                }
            }
        }
    }

    /// Passes the stream's sets to the worker's motion step while collecting.
    fn collect(&mut self, frame_set: &FrameSet) {
        if self.collecting == 0 {
            return;
        }
        let cameras = self.stream_info.as_ref().map_or(0, |i| i.cameras.len());
        let mut images: Vec<&solver::GrayImage> = Vec::with_capacity(cameras);
        for index in 0..cameras {
            match frame_set
                .images
                .iter()
                .find(|c| usize::from(c.camera_index) == index)
            {
                Some(camera) => images.push(&camera.image),
                // An incomplete set: left out.
                None => return,
            }
        }
        if let Some(workflow) = &self.workflow {
            workflow.stream_set(&images);
            self.collecting -= 1;
            if self.collecting == 0 {
                workflow.end_stream();
            }
        }
    }

    /// Starts reconstructing and fitting the next `sets` sets of the stream,
    /// or with a bar length (metres) calibrating from the bar in them.
    fn start_collecting(&mut self, sets: usize, bar_length_m: Option<f64>) {
        if self.bridge_mode == BridgeMode::Standalone {
            self.controls.notice(
                "standalone: no stream; calibrate and reconstruct the synthetic scene with 1 and 2",
            );
            return;
        }
        let (Some(info), Some(workflow)) = (&self.stream_info, &mut self.workflow) else {
            self.controls
                .notice("no stream to use: connect to a bridge first");
            return;
        };
        match bar_length_m {
            Some(length) => {
                workflow.begin_stream_calibration(
                    &info.cameras,
                    length,
                    CalibrationSource::Stream,
                    true,
                );
            }
            None => {
                workflow.begin_stream(&info.cameras, info.frame_rate_hz, "the stream's cameras");
            }
        }
        self.collecting = sets;
    }

    /// Runs without a bridge: the worker's synthetic rig in the views.
    fn go_standalone(&mut self) {
        self.bridge_mode = BridgeMode::Standalone;
        if let Some(cameras) = self.synthetic_rig.clone() {
            self.set_stream_info(StreamInfo {
                source: "synthetic, in this page".into(),
                frame_rate_hz: solver::synth::SynthConfig::default().frame_rate_hz,
                started_unix_us: 0,
                cameras,
            });
        }
    }

    /// A message of the solver's worker.
    fn on_worker_message(&mut self, data: &JsValue) {
        let started_ms = self.now_ms();
        let what = self.on_worker_event(data);
        let work_ms = self.now_ms() - started_ms;
        self.long_work.record(what, started_ms, work_ms);
    }

    /// Handles a message of the solver's worker; says what it was.
    fn on_worker_event(&mut self, data: &JsValue) -> &'static str {
        let Some(event) = self.workflow.as_mut().and_then(|w| w.handle(data)) else {
            return "worker: panel";
        };
        let what = event.label();
        match event {
            WorkerEvent::Ready(cameras) => {
                self.synthetic_rig = Some(cameras);
                if self.bridge_mode == BridgeMode::Standalone {
                    self.go_standalone();
                }
            }
            WorkerEvent::Motion(motion) => {
                // Look at the body from nearer.
                if let Some(centre) = motion.centre() {
                    self.orbit.target_in_world = glam::Vec3::from_array(centre);
                    self.orbit.distance_m = MOTION_VIEW_DISTANCE_M;
                }
                // Its skin follows in a message of its own.
                if let Some(scene) = &mut self.scene {
                    scene.set_skin_mesh(0, &[]);
                }
                self.timeline.load(motion);
                self.cloud.clear();
                self.show_timeline_frame();
            }
            WorkerEvent::Skin(skin) => {
                if let Some(scene) = &mut self.scene {
                    scene.set_skin_mesh(skin.vertex_count(), &skin.triangles);
                }
                self.timeline.set_skin(skin);
                self.show_timeline_frame();
            }
            WorkerEvent::FrameView(frame, outlines) => {
                self.frame_view_in_flight = None;
                for (view, outline) in self.views.iter_mut().zip(outlines) {
                    view.set_model_outline(outline, frame);
                }
                if let Some(wanted) = self.frame_view_wanted.take()
                    && wanted != frame
                {
                    self.want_frame_view(wanted);
                }
            }
            WorkerEvent::Outline(camera, points) => {
                if let Some(view) = self.views.get_mut(camera) {
                    view.set_outline(points);
                }
            }
            WorkerEvent::Cloud(points) => {
                self.cloud = crate::motion_view::cloud_segments(&points);
                self.show_timeline_frame();
            }
            WorkerEvent::Set(views, points) => {
                if self.bridge_mode != BridgeMode::Standalone || self.local.is_some() {
                    // The live stream, or the local files, own the views.
                    return what;
                }
                let now_ms = self.now_ms();
                let sequence = self.stats.last_sequence.map_or(0, |s| s + 1);
                self.stats.record(sequence, now_ms);
                let cameras = self.stream_info.as_ref().map_or(&[][..], |i| &i.cameras);
                for (index, (view, shown)) in self.views.iter_mut().zip(views).enumerate() {
                    view.set_image(&shown.image);
                    view.set_targets(shown.targets);
                    view.set_outline(shown.outline);
                    // The 3-D points back through the rig: how well they fit.
                    if let Some(camera) = cameras.get(index) {
                        view.set_reprojected(
                            points
                                .iter()
                                .filter_map(|p| {
                                    camera
                                        .project(&solver::camera::Point3::new(p[0], p[1], p[2]))
                                        .map(|uv| [uv.x, uv.y])
                                })
                                .collect(),
                        );
                    }
                }
            }
        }
        what
    }

    /// The page's window and document.
    pub(crate) fn window_and_document(&self) -> (Window, Document) {
        (self.window.clone(), self.document.clone())
    }

    /// Shows opened local files: their cameras — from a calibration file
    /// among them, else the page's calibration when it has as many cameras
    /// of the images' sizes, else nominal ones (enough to calibrate from a
    /// bar) — in the views, with the first set. Returns a summary.
    pub(crate) fn open_local(
        &mut self,
        sequence: Rc<crate::local_files::LocalSequence>,
        first: &[solver::GrayImage],
    ) -> String {
        let sizes: Vec<(u32, u32)> = first.iter().map(|i| (i.width(), i.height())).collect();
        let fits = |cameras: &[solver::camera::Camera]| {
            cameras.len() == sizes.len()
                && cameras
                    .iter()
                    .zip(&sizes)
                    .all(|(c, s)| (c.width_px, c.height_px) == *s)
        };
        let page_calibration = self
            .workflow
            .as_ref()
            .and_then(Workflow::calibrated_cameras)
            .filter(|c| fits(c));
        let (cameras, calibration) = match (&sequence.rig, page_calibration) {
            (Some(rig), _) if fits(rig) => (rig.clone(), Some("the files' calibration")),
            (_, Some(page)) => (page, Some("the page's calibration")),
            _ => (
                sequence
                    .camera_names
                    .iter()
                    .zip(&sizes)
                    .map(|(name, &(w, h))| nominal_camera(name, w, h))
                    .collect(),
                None,
            ),
        };
        let summary = format!(
            "local files: {} cameras ({}) × {} sets of {}×{} px at {} fps{}{}; cameras: {}",
            cameras.len(),
            sequence.camera_names.join(", "),
            sequence.len(),
            sizes.first().map_or(0, |s| s.0),
            sizes.first().map_or(0, |s| s.1),
            sequence.frame_rate_hz,
            if sequence.incomplete_frames > 0 {
                format!(
                    "; {} frames left out (not in every camera)",
                    sequence.incomplete_frames
                )
            } else {
                String::new()
            },
            if sequence.ignored.is_empty() {
                String::new()
            } else {
                format!("; ignored: {}", sequence.ignored.join(", "))
            },
            calibration.unwrap_or("uncalibrated (calibrate from the files first)"),
        );
        if self.local.is_none() && self.bridge_mode != BridgeMode::Standalone {
            self.held_stream_info = self.stream_info.take();
        }
        self.set_stream_info(StreamInfo {
            source: "local files".into(),
            frame_rate_hz: sequence.frame_rate_hz,
            started_unix_us: 0,
            cameras,
        });
        self.local = Some(LocalFiles {
            sequence,
            calibration,
        });
        self.show_local_set(first);
        summary
    }

    /// The opened local files, their cameras and whose calibration those
    /// are (`None`: nominal).
    pub(crate) fn local_files(
        &self,
    ) -> Option<(
        Rc<crate::local_files::LocalSequence>,
        Vec<solver::camera::Camera>,
        Option<&'static str>,
    )> {
        let local = self.local.as_ref()?;
        let cameras = self.stream_info.as_ref()?.cameras.clone();
        Some((Rc::clone(&local.sequence), cameras, local.calibration))
    }

    /// Shows one set of the local files in the views.
    pub(crate) fn show_local_set(&mut self, images: &[solver::GrayImage]) {
        for (view, image) in self.views.iter_mut().zip(images) {
            view.set_image(image);
            view.set_targets(Vec::new());
            view.set_reprojected(Vec::new());
        }
    }

    /// Closes the local files: the views go back to the bridge's stream,
    /// or to the synthetic scene when standalone.
    pub(crate) fn close_local(&mut self) {
        if self.local.take().is_none() {
            return;
        }
        match self.held_stream_info.take() {
            Some(info) => self.set_stream_info(info),
            None if self.bridge_mode == BridgeMode::Standalone => self.go_standalone(),
            None => {}
        }
    }

    /// The frame the timeline shows.
    pub(crate) fn timeline_frame(&self) -> usize {
        self.timeline.frame
    }

    /// The solver's worker and its panel, once started.
    pub(crate) fn workflow_mut(&mut self) -> Option<&mut Workflow> {
        self.workflow.as_mut()
    }

    /// The element that holds the camera views.
    pub(crate) fn camera_container(&self) -> HtmlElement {
        self.camera_container.clone()
    }

    /// Camera `camera`'s image pixel under the viewport position
    /// `(client_x, client_y)`, if the view exists.
    pub(crate) fn canvas_px_at_client(
        &self,
        camera: usize,
        client_x: f64,
        client_y: f64,
    ) -> Option<[f64; 2]> {
        self.views
            .get(camera)
            .map(|view| view.canvas_px_at_client(client_x, client_y))
    }

    /// Shows the sketch being drawn on camera `camera`'s view (none: empty).
    pub(crate) fn show_sketch(&mut self, camera: usize, points: &[[f64; 2]]) {
        if let Some(view) = self.views.get_mut(camera) {
            view.set_sketch(points);
        }
    }

    /// The pointer at CSS offset `(x, y)` over camera `index`'s view: the
    /// target under it ringed and its epipolar curves drawn in the other
    /// views (none when no target is near).
    fn hover(&mut self, index: usize, (x, y): (f64, f64)) {
        let hovered = self
            .views
            .get(index)
            .and_then(|view| view.nearest_target(view.canvas_px(x, y), HOVER_RADIUS_PX));
        let cameras = self.stream_info.as_ref().map_or(&[][..], |i| &i.cameras);
        for (other, view) in self.views.iter_mut().enumerate() {
            if other == index {
                view.set_hovered(hovered);
                continue;
            }
            let curves = match (hovered, cameras.get(index), cameras.get(other)) {
                (Some([u, v]), Some(from), Some(to)) => solver::correspond::epipolar_curve(
                    from,
                    &solver::camera::Point2::new(u, v),
                    to,
                    EPIPOLAR_RANGE_M.0,
                    EPIPOLAR_RANGE_M.1,
                    EPIPOLAR_SAMPLES,
                )
                .into_iter()
                .map(|run| run.iter().map(|p| [p.x, p.y]).collect())
                .collect(),
                _ => Vec::new(),
            };
            view.set_epipolar(curves, CAMERA_CSS_COLOURS[index % CAMERA_CSS_COLOURS.len()]);
        }
    }

    /// Puts the timeline's frame of the motion into the 3-D view.
    fn show_timeline_frame(&mut self) {
        let Some(scene) = &mut self.scene else {
            self.timeline.show();
            return;
        };
        if let Some(motion) = &self.timeline.motion {
            let (frame, layers) = (self.timeline.frame, self.timeline.layers);
            let mut segments = motion.segments(frame, layers);
            segments.extend_from_slice(&self.cloud);
            scene.set_overlay(&segments);
            match (&motion.skin, layers.skin) {
                (Some(skin), true) => {
                    self.timeline.skin_pressed = skin.pose(frame, &mut self.timeline.skin_vertices);
                    scene.set_skin_vertices(Some(&self.timeline.skin_vertices));
                }
                _ => scene.set_skin_vertices(None),
            }
        }
        self.timeline.show();
    }

    /// Shows the views of motion frame `frame` (paused on it): the images
    /// — the synthetic walk's rendered again by the worker, or the local
    /// files' set — and the fitted body's outline in each. Only where the
    /// views belong to the motion (standalone, or its local files).
    fn want_frame_view(&mut self, frame: usize) {
        let local_sequence = self.local.as_ref().map(|l| Rc::clone(&l.sequence));
        if self.bridge_mode != BridgeMode::Standalone && local_sequence.is_none() {
            return;
        }
        if self.frame_view_in_flight.is_some() {
            self.frame_view_wanted = Some(frame);
            return;
        }
        let Some(workflow) = &mut self.workflow else {
            return;
        };
        workflow.request_frame_view(frame);
        self.frame_view_in_flight = Some(frame);
        if let Some(sequence) = local_sequence
            && frame < sequence.len()
        {
            let (window, document) = self.window_and_document();
            wasm_bindgen_futures::spawn_local(async move {
                match sequence.decode_set(&window, &document, frame).await {
                    Ok(images) => APP.with(|slot| {
                        if let Some(app) = slot.borrow().as_ref() {
                            app.borrow_mut().show_local_set(&images);
                        }
                    }),
                    Err(error) => web_sys::console::warn_1(&error.into()),
                }
            });
        }
    }

    /// Sends `message` to the bridge, if connected.
    fn send(&self, message: &ClientMessage) {
        match &self.stream {
            Some(stream) => {
                if let Err(error) = stream.send(message) {
                    web_sys::console::warn_1(&error);
                }
            }
            None => self.controls.notice("not connected to the bridge"),
        }
    }

    /// Hands each preview to the browser's JPEG decoder; the newest decoded
    /// one per camera is shown.
    fn decode_preview(&mut self, preview: PreviewSet) {
        for image in preview.images {
            let camera = usize::from(image.camera_index);
            let decoding = (|| {
                let parts = js_sys::Array::of1(&js_sys::Uint8Array::from(image.jpeg.as_slice()));
                let options = web_sys::BlobPropertyBag::new();
                options.set_type("image/jpeg");
                let blob = web_sys::Blob::new_with_u8_array_sequence_and_options(&parts, &options)?;
                self.window.create_image_bitmap_with_blob(&blob)
            })();
            let promise = match decoding {
                Ok(promise) => promise,
                Err(error) => {
                    web_sys::console::warn_1(&error);
                    continue;
                }
            };
            let sequence = preview.sequence;
            wasm_bindgen_futures::spawn_local(async move {
                match wasm_bindgen_futures::JsFuture::from(promise).await {
                    Ok(bitmap) => APP.with(|slot| {
                        if let Some(app) = slot.borrow().as_ref() {
                            app.borrow_mut().show_preview(
                                camera,
                                sequence,
                                bitmap.unchecked_into(),
                            );
                        }
                    }),
                    Err(error) => web_sys::console::warn_1(&error),
                }
            });
        }
    }

    fn show_preview(&mut self, camera: usize, sequence: u64, bitmap: web_sys::ImageBitmap) {
        let newest = self.preview_sequences.get(camera).copied().unwrap_or(0);
        match self.views.get_mut(camera) {
            Some(view) if sequence >= newest => {
                view.set_preview(bitmap);
                if let Some(slot) = self.preview_sequences.get_mut(camera) {
                    *slot = sequence;
                }
            }
            _ => bitmap.close(),
        }
    }

    fn set_targets(&mut self, targets: TargetSet) {
        if matches!(
            self.subscription,
            Some(ClientMessage::Subscribe {
                images: ImageDelivery::None,
                ..
            })
        ) {
            // Nothing else arrives per set: count these.
            self.stats.record(targets.sequence, self.now_ms());
        }
        for camera in targets.cameras {
            if let Some(view) = self.views.get_mut(usize::from(camera.camera_index)) {
                view.set_targets(camera.targets);
            }
        }
    }

    fn set_stream_info(&mut self, info: StreamInfo) {
        while let Some(child) = self.camera_container.first_child() {
            let _ = self.camera_container.remove_child(&child);
        }
        self.views = info
            .cameras
            .iter()
            .enumerate()
            .filter_map(|(index, camera)| {
                CameraView::create(
                    &self.document,
                    &self.camera_container,
                    self.painter.as_ref(),
                    (index, &camera.name),
                    (camera.width_px, camera.height_px),
                )
                .map_err(|error| web_sys::console::warn_1(&error))
                .ok()
            })
            .collect();
        if let Some(scene) = &mut self.scene {
            scene.set_cameras(&info.cameras);
        }
        self.preview_sequences = vec![0; self.views.len()];
        self.stats.last_sequence = None;
        if !info.source.starts_with("recording ") {
            self.playback = None;
            self.controls.hide_playback();
        }
        self.stream_info = Some(info);
    }

    fn now_ms(&self) -> f64 {
        self.window
            .performance()
            .map_or(0.0, |performance| performance.now())
    }

    fn animation_frame(&mut self) {
        let started_ms = self.now_ms();
        if !self.latest_painted {
            if let Some(frame_set) = &self.latest {
                for camera_image in &frame_set.images {
                    if let Some(view) = self.views.get_mut(usize::from(camera_image.camera_index)) {
                        view.set_image(&camera_image.image);
                    }
                }
            }
            self.latest_painted = true;
        }
        for view in &mut self.views {
            if let Err(error) = view.paint(started_ms) {
                web_sys::console::warn_1(&error);
            }
        }
        if let Some(painter) = &self.painter
            && let Err(error) = painter.flush()
        {
            web_sys::console::warn_1(&error);
        }
        if self.timeline.advance(started_ms) {
            self.show_timeline_frame();
        }
        let (width, height) = fit_canvas(&self.window, &self.canvas_3d);
        if let Some(scene) = &mut self.scene {
            scene.resize(width, height);
            if let Err(error) = scene.render(&self.orbit) {
                self.scene_problem = Some(error.to_string());
            }
        }
        let now_ms = self.now_ms();
        self.frame_work_ms.record(now_ms - started_ms);
        self.long_work
            .record("frame", started_ms, now_ms - started_ms);
        if now_ms - self.last_status_ms >= STATUS_INTERVAL_MS {
            self.last_status_ms = now_ms;
            self.update_status(now_ms);
        }
    }

    fn update_status(&self, now_ms: f64) {
        let backend = match (&self.scene, &self.scene_problem) {
            (Some(scene), None) => scene.backend().label().to_owned(),
            (_, Some(problem)) => format!("3-D view unavailable ({problem})"),
            (None, None) => "starting graphics".to_owned(),
        };
        let connection = match &self.connection {
            _ if self.bridge_mode == BridgeMode::Standalone => {
                "standalone: no bridge; the synthetic capture and the workflows run in this page"
                    .to_owned()
            }
            Connection::Connecting => format!("connecting to {}", self.bridge_url),
            Connection::Open => match (&self.stream_info, &self.playback) {
                (Some(info), Some(_)) => {
                    format!("playback: {} · {} cameras", info.source, info.cameras.len())
                }
                (Some(info), None) => {
                    format!("live: {} · {} cameras", info.source, info.cameras.len())
                }
                (None, _) => "connected".to_owned(),
            },
            Connection::Closed(why) => format!("disconnected ({why}); retrying"),
        };
        let rate_hz = self.stats.rate_hz(now_ms);
        let text = format!(
            "{backend} · {connection} · {rate_hz:.1} frames/s received · {} dropped · {} total",
            self.stats.dropped, self.stats.received
        );
        self.status.set_text_content(Some(&text));
        for (name, value) in self.status_attributes(rate_hz) {
            let _ = self.status.set_attribute(name, &value);
        }
    }

    /// The status line's `data-` attributes, for tests and scripts.
    fn status_attributes(&self, rate_hz: f64) -> [(&'static str, String); 19] {
        [
            (
                "data-backend",
                self.scene
                    .as_ref()
                    .map_or("", |s| s.backend().label())
                    .to_owned(),
            ),
            (
                "data-connected",
                matches!(self.connection, Connection::Open).to_string(),
            ),
            ("data-received", self.stats.received.to_string()),
            ("data-dropped", self.stats.dropped.to_string()),
            ("data-fps", format!("{rate_hz:.2}")),
            ("data-bad-messages", self.stats.bad_messages.to_string()),
            ("data-timeline-frame", self.timeline.frame.to_string()),
            ("data-skin-pressed", self.timeline.skin_pressed.to_string()),
            (
                "data-skin-untangled",
                self.timeline
                    .motion
                    .as_ref()
                    .and_then(|m| m.skin.as_ref())
                    .map_or(0, crate::skin_view::SkinView::untangled_frames)
                    .to_string(),
            ),
            (
                "data-skin-triangles",
                self.scene
                    .as_ref()
                    .map_or(0, Scene::skin_triangles_shown)
                    .to_string(),
            ),
            (
                "data-epipolar-curves",
                self.views
                    .iter()
                    .map(CameraView::epipolar_count)
                    .sum::<usize>()
                    .to_string(),
            ),
            (
                "data-standalone",
                (self.bridge_mode == BridgeMode::Standalone).to_string(),
            ),
            (
                "data-source",
                self.stream_info
                    .as_ref()
                    .map_or(String::new(), |i| i.source.clone()),
            ),
            (
                "data-targets",
                self.views
                    .iter()
                    .map(CameraView::target_count)
                    .sum::<usize>()
                    .to_string(),
            ),
            (
                "data-playback-position",
                self.playback
                    .as_ref()
                    .map_or(String::new(), |p| p.1.to_string()),
            ),
            (
                "data-frame-work-ms",
                format!("{:.2}", self.frame_work_ms.mean_ms),
            ),
            (
                "data-frame-work-max-ms",
                format!("{:.2}", self.frame_work_ms.max_ms),
            ),
            ("data-long-work", self.long_work.summary()),
            (
                "data-scene-ok",
                (self.scene.is_some() && self.scene_problem.is_none()).to_string(),
            ),
        ]
    }
}

/// Sizes the canvas's drawing buffer to its displayed size in device pixels.
fn fit_canvas(window: &Window, canvas: &HtmlCanvasElement) -> (u32, u32) {
    let ratio = window.device_pixel_ratio().max(1.0);
    let width = (f64::from(canvas.client_width()) * ratio).round() as u32;
    let height = (f64::from(canvas.client_height()) * ratio).round() as u32;
    if width > 0 && height > 0 && (canvas.width(), canvas.height()) != (width, height) {
        canvas.set_width(width);
        canvas.set_height(height);
    }
    (canvas.width(), canvas.height())
}

fn connect(app: &Rc<RefCell<App>>) {
    let weak = Rc::downgrade(app);
    let url = app.borrow().bridge_url.clone();
    app.borrow_mut().connection = Connection::Connecting;
    let handler = move |event: StreamEvent| {
        let Some(app) = weak.upgrade() else { return };
        let closed = matches!(event, StreamEvent::Closed { .. });
        let mut page = app.borrow_mut();
        let started_ms = page.now_ms();
        page.on_stream_event(event);
        let work_ms = page.now_ms() - started_ms;
        page.long_work.record("stream", started_ms, work_ms);
        drop(page);
        if closed && app.borrow().bridge_mode != BridgeMode::Standalone {
            schedule_reconnect(&app);
        }
    };
    match Stream::connect(&url, handler) {
        Ok(stream) => app.borrow_mut().stream = Some(stream),
        Err(error) => {
            app.borrow_mut().connection = Connection::Closed(js_error(&error));
            schedule_reconnect(app);
        }
    }
}

fn schedule_reconnect(app: &Rc<RefCell<App>>) {
    let weak: Weak<RefCell<App>> = Rc::downgrade(app);
    let retry = Closure::once_into_js(move || {
        if let Some(app) = weak.upgrade() {
            connect(&app);
        }
    });
    let window = app.borrow().window.clone();
    if let Err(error) = window.set_timeout_with_callback_and_timeout_and_arguments_0(
        retry.unchecked_ref(),
        RECONNECT_DELAY_MS,
    ) {
        web_sys::console::warn_1(&error);
    }
}

fn start_animation_loop(app: &Rc<RefCell<App>>) -> Result<(), JsValue> {
    type Callback = Closure<dyn FnMut()>;
    let slot: Rc<RefCell<Option<Callback>>> = Rc::new(RefCell::new(None));
    let weak = Rc::downgrade(app);
    let window = app.borrow().window.clone();
    let next = Rc::clone(&slot);
    *slot.borrow_mut() = Some(Closure::new(move || {
        let Some(app) = weak.upgrade() else { return };
        app.borrow_mut().animation_frame();
        if let Some(callback) = next.borrow().as_ref() {
            let _ = app
                .borrow()
                .window
                .request_animation_frame(callback.as_ref().unchecked_ref());
        }
    }));
    let first = slot.borrow();
    let callback = first
        .as_ref()
        .ok_or_else(|| JsValue::from_str("no animation callback"))?;
    window.request_animation_frame(callback.as_ref().unchecked_ref())?;
    Ok(())
}

fn install_orbit_controls(
    app: &Rc<RefCell<App>>,
    canvas: &HtmlCanvasElement,
) -> Result<(), JsValue> {
    let window = app.borrow().window.clone();
    let on_down = {
        let weak = Rc::downgrade(app);
        Closure::<dyn FnMut(MouseEvent)>::new(move |_event: MouseEvent| {
            if let Some(app) = weak.upgrade() {
                app.borrow_mut().dragging = true;
            }
        })
    };
    let on_up = {
        let weak = Rc::downgrade(app);
        Closure::<dyn FnMut(MouseEvent)>::new(move |_event: MouseEvent| {
            if let Some(app) = weak.upgrade() {
                app.borrow_mut().dragging = false;
            }
        })
    };
    let on_move = {
        let weak = Rc::downgrade(app);
        Closure::<dyn FnMut(MouseEvent)>::new(move |event: MouseEvent| {
            if let Some(app) = weak.upgrade() {
                let mut app = app.borrow_mut();
                if app.dragging {
                    let (dx, dy) = (event.movement_x() as f32, event.movement_y() as f32);
                    // Shift-drag pans; a plain drag orbits.
                    if event.shift_key() {
                        app.orbit.pan(dx, dy);
                    } else {
                        app.orbit.drag(dx, dy);
                    }
                }
            }
        })
    };
    let on_wheel = {
        let weak = Rc::downgrade(app);
        Closure::<dyn FnMut(WheelEvent)>::new(move |event: WheelEvent| {
            event.prevent_default();
            if let Some(app) = weak.upgrade() {
                app.borrow_mut()
                    .orbit
                    .zoom((event.delta_y() / 100.0) as f32);
            }
        })
    };
    canvas.add_event_listener_with_callback("mousedown", on_down.as_ref().unchecked_ref())?;
    window.add_event_listener_with_callback("mouseup", on_up.as_ref().unchecked_ref())?;
    window.add_event_listener_with_callback("mousemove", on_move.as_ref().unchecked_ref())?;
    canvas.add_event_listener_with_callback("wheel", on_wheel.as_ref().unchecked_ref())?;
    // The listeners live as long as the page.
    on_down.forget();
    on_up.forget();
    on_move.forget();
    on_wheel.forget();
    Ok(())
}

/// The subscription the page's parameters ask for (`fps`, `preview`,
/// `quality`, `targets`), or none for the bridge's default (every full set).
fn subscription_from(params: &web_sys::UrlSearchParams) -> Option<ClientMessage> {
    let rate = params.get("fps").and_then(|text| text.parse::<f32>().ok());
    let downscale = params
        .get("preview")
        .and_then(|text| text.parse::<u8>().ok());
    let targets = params
        .get("targets")
        .is_some_and(|t| t == "1" || t == "true");
    if rate.is_none() && downscale.is_none() && !targets {
        return None;
    }
    let images = match downscale {
        Some(downscale) => ImageDelivery::Preview {
            downscale: downscale.clamp(1, solver::wire::MAX_PREVIEW_DOWNSCALE),
            jpeg_quality: params
                .get("quality")
                .and_then(|text| text.parse::<u8>().ok())
                .unwrap_or(70)
                .clamp(1, 100),
        },
        None => ImageDelivery::Full,
    };
    Some(ClientMessage::Subscribe {
        max_frame_rate_hz: rate.unwrap_or(0.0).max(0.0),
        images,
        targets,
    })
}

/// The recording and playback controls of the page.
struct Controls {
    recordings: HtmlElement,
    playback: HtmlElement,
    seek: HtmlInputElement,
    label: HtmlElement,
    notice: HtmlElement,
}

impl Controls {
    fn find(document: &Document) -> Result<Self, JsValue> {
        Ok(Self {
            recordings: element(document, "recordings")?,
            playback: element(document, "playback")?,
            seek: element(document, "seek")?,
            label: element(document, "playback-label")?,
            notice: element(document, "notice")?,
        })
    }

    fn notice(&self, text: &str) {
        self.notice.set_text_content(Some(text));
    }

    /// One entry per recording: watch it here, or replay it to everyone.
    fn show_recordings(
        &self,
        document: &Document,
        recordings: &[RecordingSummary],
    ) -> Result<(), JsValue> {
        while let Some(child) = self.recordings.first_child() {
            self.recordings.remove_child(&child)?;
        }
        if recordings.is_empty() {
            self.notice("no recordings on the bridge yet");
        }
        for recording in recordings {
            let item = document.create_element("li")?;
            let label = document.create_element("span")?;
            label.set_text_content(Some(&format!(
                "{} · {} sets · {:.1} s",
                recording.name, recording.frame_sets, recording.duration_s
            )));
            item.append_child(&label)?;
            for (action, text) in [("watch", "Watch"), ("replay", "Replay to all")] {
                let button = document.create_element("button")?;
                button.set_attribute("type", "button")?;
                button.set_attribute("data-action", action)?;
                button.set_attribute("data-name", &recording.name)?;
                button.set_text_content(Some(text));
                item.append_child(&button)?;
            }
            self.recordings.append_child(&item)?;
        }
        Ok(())
    }

    fn show_playback(&self, name: &str, position: u64, frame_sets: u64, playing: bool) {
        self.playback.set_hidden(false);
        self.seek.set_max(&frame_sets.saturating_sub(1).to_string());
        self.seek.set_value(&position.to_string());
        let state = if playing { "playing" } else { "paused" };
        self.label.set_text_content(Some(&format!(
            "{name}: set {position} of {frame_sets} · {state}"
        )));
    }

    fn hide_playback(&self) {
        self.playback.set_hidden(true);
    }
}

/// Wires the controls' buttons to the messages they send.
fn install_controls(app: &Rc<RefCell<App>>) -> Result<(), JsValue> {
    let document = app.borrow().document.clone();
    let buttons: [(&str, ClientMessage); 8] = [
        ("record-start", ClientMessage::StartRecording),
        ("record-stop", ClientMessage::StopRecording),
        (
            "own-source",
            ClientMessage::ChangeSource { recording: None },
        ),
        ("list-recordings", ClientMessage::ListRecordings),
        ("play", ClientMessage::Playback(PlaybackCommand::Play)),
        ("pause", ClientMessage::Playback(PlaybackCommand::Pause)),
        (
            "step-back",
            ClientMessage::Playback(PlaybackCommand::Step(-1)),
        ),
        (
            "step-forward",
            ClientMessage::Playback(PlaybackCommand::Step(1)),
        ),
    ];
    let listen = |id: &str, event: &str, handler: Box<dyn FnMut(web_sys::Event)>| {
        let target: HtmlElement = element(&document, id)?;
        let closure = Closure::<dyn FnMut(web_sys::Event)>::new(handler);
        target.add_event_listener_with_callback(event, closure.as_ref().unchecked_ref())?;
        // The listeners live as long as the page.
        closure.forget();
        Ok::<(), JsValue>(())
    };
    for (id, message) in buttons {
        let weak = Rc::downgrade(app);
        listen(
            id,
            "click",
            Box::new(move |_| {
                if let Some(app) = weak.upgrade() {
                    app.borrow().send(&message);
                }
            }),
        )?;
    }
    let weak = Rc::downgrade(app);
    listen(
        "live",
        "click",
        Box::new(move |_| {
            if let Some(app) = weak.upgrade() {
                app.borrow().send(&ClientMessage::WatchLive);
            }
        }),
    )?;
    let weak = Rc::downgrade(app);
    listen(
        "seek",
        "change",
        Box::new(move |_| {
            if let Some(app) = weak.upgrade() {
                let app = app.borrow();
                if let Ok(index) = app.controls.seek.value().parse::<u64>() {
                    app.send(&ClientMessage::Playback(PlaybackCommand::Seek(index)));
                }
            }
        }),
    )?;
    // The recordings' buttons come and go: one listener on their list.
    let weak = Rc::downgrade(app);
    listen(
        "recordings",
        "click",
        Box::new(move |event: web_sys::Event| {
            let Some(button) = event
                .target()
                .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
                .and_then(|e| e.closest("button").ok().flatten())
            else {
                return;
            };
            let (Some(action), Some(name)) = (
                button.get_attribute("data-action"),
                button.get_attribute("data-name"),
            ) else {
                return;
            };
            if let Some(app) = weak.upgrade() {
                let message = if action == "replay" {
                    ClientMessage::ChangeSource {
                        recording: Some(name),
                    }
                } else {
                    ClientMessage::OpenRecording { name }
                };
                app.borrow().send(&message);
            }
        }),
    )?;
    Ok(())
}

/// Starts the solver's worker and wires the workflow buttons to its jobs.
fn start_workflow(app: &Rc<RefCell<App>>) -> Result<(), JsValue> {
    let document = app.borrow().document.clone();
    let weak = Rc::downgrade(app);
    let workflow = Workflow::start(&document, move |event: web_sys::MessageEvent| {
        if let Some(app) = weak.upgrade() {
            app.borrow_mut().on_worker_message(&event.data());
        }
    })?;
    let mut workflow = workflow;
    workflow.skin_levels = web_sys::Url::new(&document.url()?)
        .ok()
        .and_then(|url| url.search_params().get("skin"))
        .and_then(|text| text.parse::<u8>().ok())
        .map_or(crate::workflow::DEFAULT_SKIN_LEVELS, |levels| levels.min(2));
    app.borrow_mut().workflow = Some(workflow);
    crate::sketch::install(app, &document)?;
    crate::local_files::install(app, &document)?;
    for (id, job) in [
        ("run-calibration", Some(SyntheticJob::Calibrate)),
        ("run-motion", Some(SyntheticJob::Motion)),
        ("run-bench", Some(SyntheticJob::Bench)),
        ("run-stream", None),
        ("run-stream-calibration", None),
    ] {
        let weak = Rc::downgrade(app);
        let bar_length: HtmlInputElement = element(&document, "bar-length-m")?;
        let button: HtmlElement = element(&document, id)?;
        let on_click = Closure::<dyn FnMut()>::new(move || {
            let Some(app) = weak.upgrade() else { return };
            let mut app = app.borrow_mut();
            match job {
                Some(job) => {
                    if let Some(workflow) = &mut app.workflow {
                        workflow.run(job);
                    }
                }
                None if id == "run-stream" => app.start_collecting(STREAM_SETS, None),
                None => {
                    let length = bar_length.value_as_number();
                    if length.is_finite() && length > 0.0 {
                        app.start_collecting(CALIBRATION_STREAM_SETS, Some(length));
                    } else {
                        app.controls
                            .notice("the bar length must be a positive number of metres");
                    }
                }
            }
        });
        button.add_event_listener_with_callback("click", on_click.as_ref().unchecked_ref())?;
        // The listeners live as long as the page.
        on_click.forget();
    }
    Ok(())
}

/// The timeline of a fitted motion: play and scrub.
struct Timeline {
    panel: HtmlElement,
    play: HtmlElement,
    scrub: HtmlInputElement,
    label: HtmlElement,
    motion: Option<MotionView>,
    /// The frame shown.
    frame: usize,
    /// What of the body is drawn, from the switches.
    layers: Layers,
    /// The switches: skeleton, ellipsoids, skin.
    switches: [HtmlInputElement; 3],
    /// The posed skin of the frame shown (reused).
    skin_vertices: Vec<crate::skin_view::MeshVertex>,
    /// Vertices of the shown frame's skin that the contact and the
    /// untangling moved.
    skin_pressed: usize,
    playing: bool,
    /// Animation time of the frame shown, milliseconds.
    shown_at_ms: Option<f64>,
}

impl Timeline {
    fn find(document: &Document) -> Result<Self, JsValue> {
        Ok(Self {
            panel: element(document, "timeline")?,
            play: element(document, "timeline-play")?,
            scrub: element(document, "timeline-scrub")?,
            label: element(document, "timeline-label")?,
            motion: None,
            frame: 0,
            layers: Layers::default(),
            switches: [
                element(document, "layer-skeleton")?,
                element(document, "layer-ellipsoids")?,
                element(document, "layer-skin")?,
            ],
            skin_vertices: Vec::new(),
            skin_pressed: 0,
            playing: false,
            shown_at_ms: None,
        })
    }

    fn load(&mut self, motion: MotionView) {
        self.scrub
            .set_max(&motion.frame_count().saturating_sub(1).to_string());
        self.motion = Some(motion);
        self.frame = 0;
        self.playing = true;
        self.shown_at_ms = None;
        self.panel.set_hidden(false);
    }

    /// Moves on at the motion's frame rate while playing (looping); whether
    /// the frame changed.
    fn advance(&mut self, now_ms: f64) -> bool {
        let Some(motion) = &self.motion else {
            return false;
        };
        if !self.playing {
            self.shown_at_ms = None;
            return false;
        }
        let shown_at = *self.shown_at_ms.get_or_insert(now_ms);
        let frame_ms = (motion.frame_time_s * 1e3).max(1.0);
        let steps = ((now_ms - shown_at) / frame_ms) as usize;
        if steps == 0 {
            return false;
        }
        self.shown_at_ms = Some(shown_at + steps as f64 * frame_ms);
        self.frame = (self.frame + steps) % motion.frame_count().max(1);
        true
    }

    /// Gives the motion its skin (built with the fit, or refined since).
    fn set_skin(&mut self, skin: crate::skin_view::SkinView) {
        if let Some(motion) = &mut self.motion {
            motion.skin = Some(skin);
        }
    }

    /// Reads the switches.
    fn read_switches(&mut self) {
        let [skeleton, ellipsoids, skin] = &self.switches;
        self.layers = Layers {
            skeleton: skeleton.checked(),
            ellipsoids: ellipsoids.checked(),
            skin: skin.checked(),
        };
    }

    fn show(&self) {
        let Some(motion) = &self.motion else { return };
        self.scrub.set_value(&self.frame.to_string());
        self.play
            .set_text_content(Some(if self.playing { "Pause" } else { "Play" }));
        self.label.set_text_content(Some(&format!(
            "frame {} of {} · {:.2} s",
            self.frame,
            motion.frame_count(),
            self.frame as f64 * motion.frame_time_s
        )));
    }
}

/// Wires the timeline's play button and scrubber.
fn install_timeline(app: &Rc<RefCell<App>>) -> Result<(), JsValue> {
    let (play, scrub) = {
        let app = app.borrow();
        (app.timeline.play.clone(), app.timeline.scrub.clone())
    };
    let weak = Rc::downgrade(app);
    let on_play = Closure::<dyn FnMut()>::new(move || {
        if let Some(app) = weak.upgrade() {
            let mut app = app.borrow_mut();
            app.timeline.playing = !app.timeline.playing;
            app.timeline.show();
            if !app.timeline.playing && app.timeline.motion.is_some() {
                let frame = app.timeline.frame;
                app.want_frame_view(frame);
            }
        }
    });
    play.add_event_listener_with_callback("click", on_play.as_ref().unchecked_ref())?;
    let weak = Rc::downgrade(app);
    let on_scrub = Closure::<dyn FnMut()>::new(move || {
        if let Some(app) = weak.upgrade() {
            let mut app = app.borrow_mut();
            if let Ok(frame) = app.timeline.scrub.value().parse::<usize>() {
                app.timeline.playing = false;
                app.timeline.frame = frame;
                app.show_timeline_frame();
                app.want_frame_view(frame);
            }
        }
    });
    scrub.add_event_listener_with_callback("input", on_scrub.as_ref().unchecked_ref())?;
    let weak = Rc::downgrade(app);
    let on_switch = Closure::<dyn FnMut()>::new(move || {
        if let Some(app) = weak.upgrade() {
            let mut app = app.borrow_mut();
            app.timeline.read_switches();
            app.show_timeline_frame();
        }
    });
    for switch in &app.borrow().timeline.switches {
        switch.add_event_listener_with_callback("change", on_switch.as_ref().unchecked_ref())?;
    }
    // The listeners live as long as the page.
    on_play.forget();
    on_scrub.forget();
    on_switch.forget();
    Ok(())
}

/// Hovering a camera view: its targets' epipolar curves in the others. They
/// stay until the pointer rests on empty space in a view.
fn install_hover(app: &Rc<RefCell<App>>) -> Result<(), JsValue> {
    let container = app.borrow().camera_container.clone();
    let view_of = |event: &MouseEvent| -> Option<usize> {
        let target = event.target()?.dyn_into::<web_sys::Element>().ok()?;
        target.id().strip_prefix("camera-")?.parse().ok()
    };
    let weak = Rc::downgrade(app);
    let on_move = Closure::<dyn FnMut(MouseEvent)>::new(move |event: MouseEvent| {
        let Some(app) = weak.upgrade() else { return };
        if let Some(index) = view_of(&event) {
            app.borrow_mut().hover(
                index,
                (f64::from(event.offset_x()), f64::from(event.offset_y())),
            );
        }
    });
    container.add_event_listener_with_callback("mousemove", on_move.as_ref().unchecked_ref())?;
    // The listeners live as long as the page.
    on_move.forget();
    Ok(())
}

/// Every listener of the page: orbit, controls, timeline, hover.
fn install_listeners(app: &Rc<RefCell<App>>, canvas_3d: &HtmlCanvasElement) -> Result<(), JsValue> {
    install_orbit_controls(app, canvas_3d)?;
    install_controls(app)?;
    install_timeline(app)?;
    install_hover(app)
}
