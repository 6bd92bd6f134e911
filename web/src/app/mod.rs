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
//!
//! The app's own parts are `panels` (the workflow buttons, and what the
//! markerless and local-file panels get of the page through the traits they
//! define) and `worker_events` (the worker's results that concern the whole
//! page); the status line, the controls, the timeline and the URL
//! parameters are leaf modules of their own.

mod panels;
mod worker_events;

use std::cell::RefCell;
use std::rc::{Rc, Weak};

use solver::wire::{
    ClientMessage, FrameSet, ImageDelivery, PreviewSet, ServerMessage, StreamInfo, TargetSet,
};
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{Document, HtmlCanvasElement, HtmlElement, MouseEvent, WheelEvent, Window};

use crate::camera_views::{CameraView, Painter};
use crate::controls::{self, Controls};
use crate::dom::{element, js_error};
use crate::orbit::Orbit;
use crate::params::PageParams;
use crate::scene::Scene;
use crate::status::{self, BridgeMode, Connection, FrameTimes, LongWork, PageFacts, ReceiveStats};
use crate::stream::{Stream, StreamEvent};
use crate::timeline::{Timeline, TimelineEvent};
use crate::worker_protocol::CalibrationSource;
use crate::workflow::Workflow;

thread_local! {
    /// The page's one app; it lives as long as the page does.
    static APP: RefCell<Option<Rc<RefCell<App>>>> = const { RefCell::new(None) };
}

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
    sketch: crate::sketch::SketchTool,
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

/// Local files opened in the page.
struct LocalFiles {
    sequence: Rc<crate::local_files::LocalSequence>,
    /// Whose calibration the views' cameras are (`None`: nominal).
    calibration: Option<&'static str>,
}

impl App {
    /// Finds the page's elements, connects to the bridge, starts the 3-D view
    /// and the animation loop.
    pub async fn launch() -> Result<(), String> {
        let window = web_sys::window().ok_or("no window")?;
        let document = window.document().ok_or("no document")?;
        let params = PageParams::of(&window.location())?;
        let standalone = params.standalone;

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
            bridge_url: params.bridge_url,
            subscription: params.subscription,
            views: Vec::new(),
            // `?paint=page`: the camera images painted in the page.
            painter: if params.paint_in_page {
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
            } else if params.explicit_bridge {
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
        Self::start_workflow(&app, params.skin_levels).map_err(|e| js_error(&e))?;
        if !standalone {
            connect(&app);
        }
        install_listeners(&app, &canvas_3d).map_err(|e| js_error(&e))?;
        start_animation_loop(&app).map_err(|e| js_error(&e))?;

        match Scene::new(canvas_3d, params.backend).await {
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
        self.timeline.draw(self.scene.as_mut(), &self.cloud);
    }

    /// What the timeline's controls did.
    fn on_timeline(&mut self, event: TimelineEvent) {
        match event {
            TimelineEvent::Play => {
                if let Some(frame) = self.timeline.toggle_play() {
                    self.want_frame_view(frame);
                }
            }
            TimelineEvent::Scrub => {
                if let Some(frame) = self.timeline.scrubbed() {
                    self.show_timeline_frame();
                    self.want_frame_view(frame);
                }
            }
            TimelineEvent::Switch => {
                self.timeline.read_switches();
                self.show_timeline_frame();
            }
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
        let facts = PageFacts {
            backend: self.scene.as_ref().map(|s| s.backend().label()),
            scene_problem: self.scene_problem.as_deref(),
            connection: &self.connection,
            bridge_mode: self.bridge_mode,
            bridge_url: &self.bridge_url,
            stream_info: self.stream_info.as_ref(),
            playback_position: self.playback.as_ref().map(|p| p.1),
            stats: &self.stats,
            frame_work: &self.frame_work_ms,
            long_work: &self.long_work,
            timeline_frame: self.timeline.frame(),
            skin_pressed: self.timeline.skin_pressed(),
            skin_untangled: self.timeline.untangled_frames(),
            skin_triangles: self.scene.as_ref().map_or(0, Scene::skin_triangles_shown),
            epipolar_curves: self.views.iter().map(CameraView::epipolar_count).sum(),
            targets: self.views.iter().map(CameraView::target_count).sum(),
        };
        status::show(&self.status, now_ms, &facts);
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
    let weak = Rc::downgrade(app);
    let send: Rc<dyn Fn(&ClientMessage)> = Rc::new(move |message: &ClientMessage| {
        if let Some(app) = weak.upgrade() {
            app.borrow().send(message);
        }
    });
    let page = app.borrow();
    controls::install(&page.controls, &page.document, &send)?;
    let weak = Rc::downgrade(app);
    page.timeline.install(move |event| {
        if let Some(app) = weak.upgrade() {
            app.borrow_mut().on_timeline(event);
        }
    })?;
    drop(page);
    install_hover(app)
}
