//! The workflow panel: runs the solver's jobs in the Web Worker
//! ([`crate::worker`]) and presents what comes back — progress, the
//! calibration report, plots, downloads.
//!
//! The panel owns the worker. Messages that concern the rest of the page —
//! the synthetic rig, a reconstructed set to show — are handed back to the
//! app as [`WorkerEvent`]s; everything else is shown here. The panel's
//! element `#workflow` carries the state for tests and scripts:
//! `data-state` (`idle`, `running`, `calibrated`, `fitted`, `outlined`,
//! `refined`, `error`),
//! `data-calibration-rms-px` (the largest camera's), `data-bar-spread-percent`
//! (the adjusted lengths'), `data-wand-score-percent` (easyWand's: the bar
//! triangulated freely), `data-calibration-verdict` (`good`, `doubtful`),
//! `data-calibration-source` (`synthetic`, `stream`, `files` or `wand files`; compared with a calibration also
//! `data-principal-distance-error-percent` and `data-baseline-error-mm`,
//! the largest against the stream's own cameras),
//! `data-frames`, `data-rms-mm`, `data-triplets-per-s`, and after the
//! markerless job `data-markerless-attractors`, `data-markerless-rays`,
//! `data-markerless-rms-deg`, and after an outline job (state `outlined`)
//! `data-outlines-refined` (a count), `data-outline-from` (`sketch` or
//! `model`), `data-outline-median-px` and `data-outline-within-1px` (its
//! distance from the true outline), and after the skin's refinement
//! `data-skin-rms-before-mm` and `data-skin-rms-after-mm`.

use std::fmt::Write as _;

use serde_json::Value;
use solver::GrayImage;
use solver::camera::Camera;
use solver::rig::Rig;
use solver::wire::WireTarget;
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{Document, HtmlElement, MessageEvent, Worker, WorkerOptions, WorkerType};

use crate::dom::element;
use crate::motion_view::MotionView;
use crate::plots;
use crate::skin_view::typed;

/// What the worker said that the rest of the page shows.
pub enum WorkerEvent {
    /// The synthetic scene's cameras (the worker is ready).
    Ready(Vec<Camera>),
    /// A reconstructed set: per camera its image, targets and outline
    /// (pixels; empty but for the markerless views), and the set's 3-D
    /// points (world frame, metres).
    Set(Vec<View>, Vec<[f64; 3]>),
    /// A fitted motion for the 3-D view and the timeline.
    Motion(MotionView),
    /// The markerless observations' stereo cloud (world frame, metres).
    Cloud(Vec<[f64; 3]>),
    /// A refined outline for camera `.0`'s view (pixels, closed).
    Outline(usize, Vec<[f64; 2]>),
    /// The complete model's skin for the fitted motion (built with the fit,
    /// or refined since).
    Skin(crate::skin_view::SkinView),
    /// Frame `.0` of the fitted motion: the body's outline per camera.
    FrameView(usize, Vec<Vec<[f64; 2]>>),
}

impl WorkerEvent {
    /// What it is, in a few words.
    #[must_use]
    pub fn label(&self) -> &'static str {
        match self {
            Self::Ready(_) => "worker: ready",
            Self::Set(..) => "worker: set",
            Self::Motion(_) => "worker: motion",
            Self::Cloud(_) => "worker: cloud",
            Self::Outline(..) => "worker: outline",
            Self::Skin(_) => "worker: skin",
            Self::FrameView(..) => "worker: frame view",
        }
    }
}

/// One camera's image with what to draw over it.
pub struct View {
    /// The image.
    pub image: GrayImage,
    /// Its targets.
    pub targets: Vec<WireTarget>,
    /// The body's outline, pixels (a closed polyline; may be empty).
    pub outline: Vec<[f64; 2]>,
}

/// The panel and its worker.
pub struct Workflow {
    worker: Worker,
    _on_message: Closure<dyn FnMut(MessageEvent)>,
    _on_error: Closure<dyn FnMut(web_sys::ErrorEvent)>,
    /// Whether the worker said it is ready; jobs wait until it is (a message
    /// posted while its module still loads would be lost).
    ready: bool,
    pending: Vec<String>,
    document: Document,
    panel: HtmlElement,
    progress: HtmlElement,
    report: HtmlElement,
    plots: HtmlElement,
    downloads: HtmlElement,
    /// The calibrated rig, once calibrated: the motion job uses it.
    rig_json: Option<String>,
    object_urls: Vec<String>,
    /// Outlines refined by outline jobs so far.
    outlines_refined: usize,
    /// Catmull–Clark levels of the skin the worker builds for the 3-D view
    /// (`?skin=0|1|2`; 2, the exported skin's, by default).
    pub skin_levels: u8,
}

/// The skin's subdivision levels unless the page asks otherwise.
pub const DEFAULT_SKIN_LEVELS: u8 = 2;

impl Workflow {
    /// Starts the worker (`worker.js` beside the page); `on_message` gets
    /// every message it posts.
    pub fn start(
        document: &Document,
        on_message: impl FnMut(MessageEvent) + 'static,
    ) -> Result<Self, JsValue> {
        let options = WorkerOptions::new();
        options.set_type(WorkerType::Module);
        let worker = Worker::new_with_options("./worker.js", &options)?;
        let on_message = Closure::<dyn FnMut(MessageEvent)>::new(on_message);
        worker.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
        let progress: HtmlElement = element(document, "workflow-progress")?;
        let shown = progress.clone();
        let on_error =
            Closure::<dyn FnMut(web_sys::ErrorEvent)>::new(move |event: web_sys::ErrorEvent| {
                let text = format!("the solver's worker failed: {}", event.message());
                shown.set_text_content(Some(&text));
                web_sys::console::error_1(&text.into());
            });
        worker.set_onerror(Some(on_error.as_ref().unchecked_ref()));
        let workflow = Self {
            worker,
            _on_message: on_message,
            _on_error: on_error,
            ready: false,
            pending: Vec::new(),
            document: document.clone(),
            panel: element(document, "workflow")?,
            progress,
            report: element(document, "calibration-report")?,
            plots: element(document, "plots")?,
            downloads: element(document, "downloads")?,
            rig_json: None,
            object_urls: Vec::new(),
            outlines_refined: 0,
            skin_levels: DEFAULT_SKIN_LEVELS,
        };
        workflow.set_state("idle");
        Ok(workflow)
    }

    fn set_state(&self, state: &str) {
        let _ = self.panel.set_attribute("data-state", state);
    }

    fn set_data(&self, name: &str, value: &str) {
        let _ = self.panel.set_attribute(name, value);
    }

    /// Posts a job (see [`crate::worker`]), once the worker is ready.
    pub fn run(&mut self, job: &str) {
        let message = match job {
            "motion" => serde_json::json!({"job": "motion", "rig_json": self.rig_json,
                                           "skin_levels": self.skin_levels}),
            other => serde_json::json!({ "job": other }),
        };
        self.set_state("running");
        if !self.ready {
            self.progress
                .set_text_content(Some(&format!("{job}: waiting for the solver to load…")));
            self.pending.push(message.to_string());
            return;
        }
        self.progress
            .set_text_content(Some(&format!("{job}: starting…")));
        self.post(&message.to_string());
    }

    /// Posts `job` (a worker job's JSON) under `label`, once the worker is
    /// ready.
    fn post_job(&mut self, job: &Value, label: &str) {
        self.set_state("running");
        self.progress
            .set_text_content(Some(&format!("{label}: starting…")));
        if self.ready {
            self.post(&job.to_string());
        } else {
            self.pending.push(job.to_string());
        }
    }

    /// Posts the markerless job for frame `frame` of the fitted motion with
    /// the observation types switched on (see [`crate::worker`]).
    pub fn run_markerless(&mut self, frame: usize, stereo: bool, silhouettes: bool, markers: bool) {
        let job = serde_json::json!({"job": "markerless", "frame": frame, "stereo": stereo,
                                     "silhouettes": silhouettes, "markers": markers});
        self.post_job(&job, "markerless");
    }

    /// Posts an outline job: a sketch on camera `camera` (pixels), or
    /// without one the fitted body's projected outline in `camera` (every
    /// camera when `None`), refined to the image's edges.
    pub fn run_outline(&mut self, camera: Option<usize>, sketch: Option<&[[f64; 2]]>) {
        let mut job = serde_json::json!({"job": "outline"});
        if let Some(camera) = camera {
            job["camera"] = camera.into();
        }
        if let Some(points) = sketch {
            job["points"] = serde_json::json!(points);
        }
        let label = if sketch.is_some() {
            "refining the sketch"
        } else {
            "refining the model's outlines"
        };
        self.post_job(&job, label);
    }

    /// Asks for frame `frame`'s views of the fitted motion (without
    /// touching the panel's state: it is no step of the workflow).
    pub fn request_frame_view(&mut self, frame: usize) {
        let job = serde_json::json!({"job": "frame_view", "frame": frame}).to_string();
        if self.ready {
            self.post(&job);
        } else {
            self.pending.push(job);
        }
    }

    /// Posts the refit job: the markerless frame fitted again with its
    /// outlines as they now are.
    pub fn run_refit(&mut self) {
        self.post_job(&serde_json::json!({"job": "refit"}), "fitting again");
    }

    /// Posts the skin refinement against the markerless frame's cloud.
    pub fn run_refine_skin(&mut self) {
        let job = serde_json::json!({"job": "refine_skin", "skin_levels": self.skin_levels});
        self.post_job(&job, "refining the skin");
    }

    /// Shows the skin refinement's report (the new skin follows in a `skin`).
    fn show_refined_skin(&mut self, message: &Value) {
        let number = |name: &str| {
            message
                .get(name)
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        };
        let timing = |name: &str| {
            message
                .get("timings_ms")
                .and_then(|t| t.get(name))
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        };
        let (before, after) = (number("rms_before_mm"), number("rms_after_mm"));
        self.set_data("data-skin-rms-before-mm", &format!("{before:.3}"));
        self.set_data("data-skin-rms-after-mm", &format!("{after:.3}"));
        self.progress.set_text_content(Some(&format!(
            "skin refined against {} stereo points ({} rejected) in {} iterations: \
             {before:.2} mm → {after:.2} mm RMS from the skin (refine {:.0} ms, skin {:.0} ms)",
            number("points"),
            number("rejected"),
            number("iterations"),
            timing("refine"),
            timing("skin"),
        )));
        self.set_state("refined");
    }

    /// Shows an outline job's outcome for one camera; the outline for its
    /// view.
    fn show_outline(&mut self, message: &Value) -> Option<WorkerEvent> {
        let camera = usize::try_from(message.get("camera").and_then(Value::as_u64)?).ok()?;
        let points = point2_list(message.get("points"));
        let from = message.get("from").and_then(Value::as_str).unwrap_or("");
        let error = |set: &str, name: &str| {
            message
                .get(set)
                .and_then(|e| e.get(name))
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        };
        let (median, within) = (error("errors", "median_px"), error("errors", "within_1px"));
        self.outlines_refined += 1;
        self.set_data("data-outlines-refined", &self.outlines_refined.to_string());
        self.set_data("data-outline-from", from);
        self.set_data("data-outline-median-px", &format!("{median:.3}"));
        self.set_data("data-outline-within-1px", &format!("{within:.3}"));
        self.progress.set_text_content(Some(&format!(
            "camera {camera}: the {from}'s outline refined in {:.0} ms ({} iterations): \
             {:.2} px median from the true outline ({:.0} % within 1 px), was {:.2} px; \
             fit again to use it",
            message
                .get("refine_ms")
                .and_then(Value::as_f64)
                .unwrap_or(0.0),
            message
                .get("iterations")
                .and_then(Value::as_u64)
                .unwrap_or(0),
            median,
            100.0 * within,
            error("start_errors", "median_px"),
        )));
        self.set_state("outlined");
        Some(WorkerEvent::Outline(camera, points))
    }

    /// Shows the markerless job's outcome; its stereo cloud for the 3-D view.
    fn show_markerless(&self, message: &Value) -> WorkerEvent {
        let number = |name: &str| message.get(name).and_then(Value::as_f64).unwrap_or(0.0);
        let (attractors, rms) = (number("attractors"), number("angle_rms_deg"));
        self.set_data("data-markerless-attractors", &format!("{attractors}"));
        self.set_data("data-markerless-rays", &format!("{}", number("rays")));
        self.set_data("data-markerless-rms-deg", &format!("{rms:.3}"));
        let timings = message.get("timings_ms");
        let timing = |name: &str| {
            timings
                .and_then(|t| t.get(name))
                .and_then(Value::as_f64)
                .unwrap_or(0.0)
        };
        self.progress.set_text_content(Some(&format!(
            "markerless, frame {}: {attractors} stereo attractors, {} silhouette rays; \
             joint angles {rms:.2}° RMS over the {} determined \
             (render {:.0} ms, observe {:.0} ms, fit {:.0} ms)",
            number("frame"),
            number("rays"),
            number("determined"),
            timing("render"),
            timing("observe"),
            timing("fit"),
        )));
        self.set_state("fitted");
        let cloud = message
            .get("cloud")
            .and_then(Value::as_array)
            .map(|points| points.iter().filter_map(point3).collect())
            .unwrap_or_default();
        WorkerEvent::Cloud(cloud)
    }

    /// Starts the motion step on sets the page will pass on one by one
    /// ([`Self::stream_set`]), taken by `cameras` at `frame_rate_hz`;
    /// `cameras_label` says whose cameras they are.
    pub fn begin_stream(&mut self, cameras: &[Camera], frame_rate_hz: f64, cameras_label: &str) {
        let mut job = stream_begin(cameras);
        job["frame_rate_hz"] = frame_rate_hz.into();
        job["cameras_label"] = cameras_label.into();
        self.post_job(&job, "collecting the sets");
    }

    /// The page's calibration (from a calibration job), if any.
    #[must_use]
    pub fn calibrated_cameras(&self) -> Option<Vec<Camera>> {
        Rig::from_json(self.rig_json.as_deref()?)
            .ok()
            .map(|rig| rig.cameras)
    }

    /// Shows `text` as a failure of the page's own (not the worker's).
    pub fn fail(&self, text: &str) {
        self.progress
            .set_text_content(Some(&format!("failed: {text}")));
        self.set_state("error");
    }

    /// Shows how far a page-side step is (`stage`: `done` of `total`).
    pub fn show_progress(&self, stage: &str, done: usize, total: usize) {
        self.progress
            .set_text_content(Some(&format!("{stage}: {done}/{total}")));
    }

    /// Starts a calibration from sets the page will pass on one by one
    /// ([`Self::stream_set`]): the bar (`bar_length_m` long) seen by
    /// `cameras` (their image sizes; the result is compared with them).
    /// `source` names where the sets come from (`stream`, `files`);
    /// `compare` whether `cameras` are a calibration to compare with.
    pub fn begin_stream_calibration(
        &mut self,
        cameras: &[Camera],
        bar_length_m: f64,
        source: &str,
        compare: bool,
    ) {
        let mut job = stream_begin(cameras);
        job["purpose"] = "calibrate".into();
        job["bar_length_m"] = bar_length_m.into();
        job["source"] = source.into();
        job["compare"] = compare.into();
        self.post_job(&job, &format!("collecting the {source}'s sets of the bar"));
    }

    /// Calibrates from wand files' texts (see the worker's
    /// `calibrate_wand`): the bar `bar_length_m` long, `image_size` (`WxH`,
    /// or empty where a camera profile is among the files).
    pub fn calibrate_wand(&mut self, files: &[String], image_size: &str, bar_length_m: f64) {
        let job = serde_json::json!({"job": "calibrate_wand", "files": files,
                                     "image_size": image_size, "bar_length_m": bar_length_m});
        self.post_job(
            &job,
            &format!("calibrating from {} wand files", files.len()),
        );
    }

    /// One set of the stream job (all cameras, in camera order).
    pub fn stream_set(&self, images: &[&GrayImage]) {
        let Some(first) = images.first() else { return };
        let message = js_sys::Array::new();
        message.push(&JsValue::from_str("stream_set"));
        message.push(&JsValue::from(first.width()));
        message.push(&JsValue::from(first.height()));
        for image in images {
            message.push(&js_sys::Uint8Array::from(image.pixels()));
        }
        if let Err(error) = self.worker.post_message(&message) {
            web_sys::console::warn_1(&error);
        }
    }

    /// Ends the stream job: tracking and fit.
    pub fn end_stream(&self) {
        self.post(
            &serde_json::json!({"job": "stream_end", "skin_levels": self.skin_levels}).to_string(),
        );
    }

    fn post(&self, message: &str) {
        if let Err(error) = self.worker.post_message(&JsValue::from_str(message)) {
            web_sys::console::warn_1(&error);
        }
    }

    /// Shows or forwards one message of the worker.
    pub fn handle(&mut self, data: &JsValue) -> Option<WorkerEvent> {
        if let Some(array) = data.dyn_ref::<js_sys::Array>() {
            return set_event(array);
        }
        if let Some(bytes) = data.dyn_ref::<js_sys::Uint8Array>() {
            self.add_download_blob(
                "download-glb",
                "motion.glb",
                "model/gltf-binary",
                &js_sys::Array::of1(bytes),
            );
            return None;
        }
        if data.is_object() {
            // An object with typed arrays: the skin or the fitted motion.
            let kind = js_sys::Reflect::get(data, &JsValue::from_str("kind")).ok()?;
            match kind.as_string().as_deref() {
                Some("skin") => {
                    return crate::skin_view::SkinView::from_object(data).map(WorkerEvent::Skin);
                }
                Some("fitted") => return self.show_fitted(data),
                _ => {}
            }
            web_sys::console::warn_1(&format!("bodycap worker: unknown message {kind:?}").into());
            return None;
        }
        let text = data.as_string()?;
        let message: Value = match serde_json::from_str(&text) {
            Ok(message) => message,
            Err(error) => {
                web_sys::console::warn_1(&format!("bodycap worker: {error}").into());
                return None;
            }
        };
        match message.get("kind").and_then(Value::as_str) {
            Some("ready") => {
                self.ready = true;
                for job in std::mem::take(&mut self.pending) {
                    self.post(&job);
                }
                let rig = message.get("rig_json").and_then(Value::as_str)?;
                return Rig::from_json(rig)
                    .ok()
                    .map(|r| WorkerEvent::Ready(r.cameras));
            }
            Some("progress") => {
                let (done, total) = (
                    message.get("done").and_then(Value::as_u64).unwrap_or(0),
                    message.get("total").and_then(Value::as_u64).unwrap_or(0),
                );
                let stage = message.get("stage").and_then(Value::as_str).unwrap_or("");
                self.progress
                    .set_text_content(Some(&format!("{stage}: {done}/{total}")));
            }
            Some("iteration") => {
                let number = |name: &str| message.get(name).and_then(Value::as_f64).unwrap_or(0.0);
                self.progress.set_text_content(Some(&format!(
                    "calibrating: pass {} iteration {}, RMS {:.4} px",
                    number("round") + 1.0,
                    number("iteration"),
                    number("rms_px")
                )));
            }
            Some("calibrated") => self.show_calibration(&message),
            Some("markerless") => return Some(self.show_markerless(&message)),
            Some("outline") => return self.show_outline(&message),
            Some("skin_refined") => self.show_refined_skin(&message),
            Some("frame_view") => {
                let frame = usize::try_from(message.get("frame").and_then(Value::as_u64)?).ok()?;
                let outlines = message
                    .get("outlines")
                    .and_then(Value::as_array)
                    .map(|per_camera| per_camera.iter().map(|o| point2_list(Some(o))).collect())
                    .unwrap_or_default();
                return Some(WorkerEvent::FrameView(frame, outlines));
            }
            Some("bench") => {
                let rate = message
                    .get("triplets_per_s")
                    .and_then(Value::as_f64)
                    .unwrap_or(0.0);
                self.set_data("data-triplets-per-s", &format!("{rate:.2}"));
                self.progress.set_text_content(Some(&format!(
                    "benchmark: {rate:.1} triplets/s through detect → correspond → intersect → track → fit ({} sets)",
                    message.get("sets").and_then(Value::as_u64).unwrap_or(0)
                )));
                self.set_state("idle");
            }
            Some("error") => {
                let text = message
                    .get("message")
                    .and_then(Value::as_str)
                    .unwrap_or("unknown");
                self.progress
                    .set_text_content(Some(&format!("failed: {text}")));
                self.set_state("error");
            }
            _ => {}
        }
        None
    }

    /// A calibration from the stream against the stream's own cameras:
    /// lines for the report, and the largest errors as `data-` attributes
    /// (against the stream's, or the opened files', own calibration).
    fn show_against_stream(&self, against: &Value, source: &str, report: &mut String) {
        let mut worst_percent: f64 = 0.0;
        for (camera, percent) in against
            .get("principal_distance_percent")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
            .filter_map(Value::as_f64)
            .enumerate()
        {
            worst_percent = worst_percent.max(percent.abs());
            let _ = writeln!(
                report,
                "against {source} own calibration: camera {camera}: principal distance {percent:+.4} %"
            );
        }
        let mut worst_mm: f64 = 0.0;
        for baseline in against
            .get("baselines")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let value = |name: &str| {
                baseline
                    .get(name)
                    .and_then(Value::as_f64)
                    .unwrap_or(f64::NAN)
            };
            let pair = baseline
                .get("cameras")
                .map_or_else(String::new, Value::to_string);
            worst_mm = worst_mm.max(value("error_mm").abs());
            let _ = writeln!(
                report,
                "against {source} own calibration: cameras {pair}: {:.4} m apart, {:+.2} mm off",
                value("found_m"),
                value("error_mm")
            );
        }
        self.set_data(
            "data-principal-distance-error-percent",
            &format!("{worst_percent:.5}"),
        );
        self.set_data("data-baseline-error-mm", &format!("{worst_mm:.3}"));
    }

    fn show_calibration(&mut self, message: &Value) {
        let text = |name: &str| message.get(name).and_then(Value::as_str).unwrap_or("");
        let numbers = |name: &str| -> Vec<f64> {
            message
                .get(name)
                .and_then(Value::as_array)
                .map(|a| a.iter().filter_map(Value::as_f64).collect())
                .unwrap_or_default()
        };
        let worst_rms = message
            .get("cameras")
            .and_then(Value::as_array)
            .map_or(0.0, |cameras| {
                cameras
                    .iter()
                    .filter_map(|c| c.get("rms_px").and_then(Value::as_f64))
                    .fold(0.0, f64::max)
            });
        let spread = message
            .get("bar_spread_percent")
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN);
        let mut report = text("report").to_owned();
        if let Some(errors) = message.get("truth_errors").and_then(Value::as_array) {
            for (camera, error) in errors.iter().enumerate() {
                let value =
                    |name: &str| error.get(name).and_then(Value::as_f64).unwrap_or(f64::NAN);
                let _ = writeln!(
                    report,
                    "against the synthetic truth: camera {camera}: principal distance {:.4} %, centre {:.2} mm",
                    value("principal_distance_percent"),
                    value("centre_mm")
                );
            }
        }
        if let Some(against) = message.get("against_stream") {
            let source = match message.get("source").and_then(Value::as_str) {
                Some("files") => "the files'",
                _ => "the stream's",
            };
            self.show_against_stream(against, source, &mut report);
        }
        self.set_data(
            "data-calibration-source",
            message
                .get("source")
                .and_then(Value::as_str)
                .unwrap_or("synthetic"),
        );
        self.report.set_text_content(Some(&report));
        self.rig_json = Some(text("rig_json").to_owned());
        self.set_data("data-calibration-rms-px", &format!("{worst_rms:.5}"));
        self.set_data("data-bar-spread-percent", &format!("{spread:.5}"));
        let wand_score = message
            .get("wand_score_percent")
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN);
        self.set_data("data-wand-score-percent", &format!("{wand_score:.5}"));
        self.set_data(
            "data-calibration-verdict",
            message
                .get("verdict")
                .and_then(Value::as_str)
                .unwrap_or("?"),
        );
        self.add_calibration_downloads(message);
        self.set_plot(
            "plot-bar-lengths",
            &plots::histogram(
                "plot-bar-lengths",
                &format!(
                    "bar triangulated freely: wand score {wand_score:.3} % (adjusted: spread {spread:.4} %)"
                ),
                &numbers("free_bar_lengths_mm"),
                24,
                "mm",
            ),
        );
        self.set_plot(
            "plot-residuals",
            &plots::histogram(
                "plot-residuals",
                &format!("image residuals (worst camera RMS {worst_rms:.3} px)"),
                &numbers("residuals_px"),
                30,
                "px",
            ),
        );
        self.progress.set_text_content(Some(&format!(
            "calibrated: {} iterations, wand score {wand_score:.3} %, {}",
            message
                .get("iterations")
                .and_then(Value::as_u64)
                .unwrap_or(0),
            message
                .get("verdict")
                .and_then(Value::as_str)
                .unwrap_or("?")
        )));
        self.set_state("calibrated");
    }

    /// The calibration's downloads: the rig as JSON, TOML and (where
    /// defined) DLT coefficients.
    fn add_calibration_downloads(&mut self, message: &Value) {
        let text = |name: &str| message.get(name).and_then(Value::as_str).unwrap_or("");
        self.add_download(
            "download-calibration-json",
            "calibration.json",
            "application/json",
            text("rig_json"),
        );
        self.add_download(
            "download-calibration-toml",
            "calibration.toml",
            "application/toml",
            text("rig_toml"),
        );
        if let Some(dlt) = message.get("rig_dlt_csv").and_then(Value::as_str) {
            self.add_download(
                "download-calibration-dlt",
                "calibration.dlt.csv",
                "text/csv",
                dlt,
            );
        }
    }

    /// The worker's `fitted` object (see the worker's `post_fitted_parts`):
    /// the report and downloads shown, the motion for the 3-D view.
    fn show_fitted(&mut self, data: &JsValue) -> Option<WorkerEvent> {
        let field = |name: &str| js_sys::Reflect::get(data, &JsValue::from_str(name)).ok();
        let message: Value = match serde_json::from_str(&field("json")?.as_string()?) {
            Ok(message) => message,
            Err(error) => {
                web_sys::console::warn_1(&format!("bodycap worker: fitted: {error}").into());
                return None;
            }
        };
        // The texts are downloads: blobs made of the strings as they came.
        for text in &crate::worker::FITTED_TEXTS {
            if let Some(value) = field(text.field).filter(JsValue::is_string) {
                self.add_download_blob(
                    text.link_id,
                    text.file_name,
                    text.mime,
                    &js_sys::Array::of1(&value),
                );
            }
        }
        self.show_motion(&message);
        let floats = |name: &str| typed::<js_sys::Float32Array>(data, name).map(|a| a.to_vec());
        let counts = |name: &str| typed::<js_sys::Uint32Array>(data, name).map(|a| a.to_vec());
        let parts = crate::motion_view::MotionParts {
            frame_time_s: message.get("frame_time_s")?.as_f64()?,
            limbs: field("limbs")?.as_f64()? as usize,
            body: floats("body")?,
            points: floats("points")?,
            point_counts: counts("point_counts")?,
            trajectories: floats("trajectories")?,
            trajectory_lengths: counts("trajectory_lengths")?,
        };
        MotionView::from_parts(&parts).map(WorkerEvent::Motion)
    }

    /// The fitted motion's report and plots (its downloads are made by
    /// [`Self::show_fitted`]).
    fn show_motion(&mut self, message: &Value) {
        let number = |name: &str| {
            message
                .get(name)
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        };
        let series: Vec<(String, Vec<f64>)> = message
            .get("curves")
            .and_then(Value::as_array)
            .map(|curves| {
                curves
                    .iter()
                    .filter_map(|c| {
                        let name = c.get("name")?.as_str()?.to_owned();
                        let values = c
                            .get("degrees")?
                            .as_array()?
                            .iter()
                            .filter_map(Value::as_f64)
                            .collect();
                        Some((name, values))
                    })
                    .collect()
            })
            .unwrap_or_default();
        self.set_plot(
            "plot-angles",
            &plots::curves(
                "plot-angles",
                "joint angles (flexion)",
                &series,
                number("frame_time_s"),
                "s",
                "°",
            ),
        );
        let rays: Vec<f64> = message
            .get("ray_rms_mm")
            .and_then(Value::as_array)
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        self.set_plot(
            "plot-rays",
            &plots::histogram(
                "plot-rays",
                "ray residuals of the 3-D points",
                &rays,
                30,
                "mm",
            ),
        );
        let frames = number("frames");
        self.set_data("data-frames", &format!("{frames}"));
        self.set_data("data-rms-mm", &format!("{:.3}", number("rms_mm")));
        let truth = self.show_truth_angles(message);
        self.progress.set_text_content(Some(&format!(
            "fitted: {frames} frames, {} of {} trajectories named, marker RMS {:.2} mm{}{}",
            number("named"),
            number("trajectories"),
            number("rms_mm"),
            message
                .get("cameras")
                .and_then(Value::as_str)
                .map(|c| format!(" (with {c})"))
                .unwrap_or_default(),
            truth
        )));
        self.set_state("fitted");
    }

    /// The fit against the built-in walker's own joint angles, when it was
    /// the source: `data-` attributes and a clause for the status line
    /// (empty, and the attributes removed, for any other source).
    fn show_truth_angles(&self, message: &Value) -> String {
        let Some(truth) = message.get("truth_angles") else {
            for name in ["data-truth-angle-rms-deg", "data-truth-angle-dofs"] {
                let _ = self.panel.remove_attribute(name);
            }
            return String::new();
        };
        let value = |name: &str| truth.get(name).and_then(Value::as_f64).unwrap_or(0.0);
        self.set_data(
            "data-truth-angle-rms-deg",
            &format!("{:.3}", value("rms_deg")),
        );
        self.set_data("data-truth-angle-dofs", &format!("{}", value("dofs")));
        format!(
            "; joint angles {:.2}° RMS from the walker's truth (worst {:.1}°) over the {} \
             rotations the markers determine",
            value("rms_deg"),
            value("max_deg"),
            value("dofs")
        )
    }

    fn set_plot(&self, id: &str, svg: &str) {
        if let Some(old) = self.document.get_element_by_id(id) {
            old.remove();
        }
        let _ = self.plots.insert_adjacent_html("beforeend", svg);
    }

    /// A download link `id` for `text` as `file_name`, replacing an older one.
    fn add_download(&mut self, id: &str, file_name: &str, mime: &str, text: &str) {
        self.add_download_blob(
            id,
            file_name,
            mime,
            &js_sys::Array::of1(&JsValue::from_str(text)),
        );
    }

    /// A download link `id` for the blob of `parts` (strings or byte
    /// arrays) as `file_name`, replacing an older one.
    fn add_download_blob(&mut self, id: &str, file_name: &str, mime: &str, parts: &js_sys::Array) {
        let made = (|| {
            let options = web_sys::BlobPropertyBag::new();
            options.set_type(mime);
            let blob = web_sys::Blob::new_with_u8_array_sequence_and_options(parts, &options)?;
            let url = web_sys::Url::create_object_url_with_blob(&blob)?;
            if let Some(old) = self.document.get_element_by_id(id) {
                if let Some(href) = old.get_attribute("href") {
                    let _ = web_sys::Url::revoke_object_url(&href);
                    self.object_urls.retain(|u| *u != href);
                }
                old.remove();
            }
            let link = self.document.create_element("a")?;
            link.set_id(id);
            link.set_attribute("href", &url)?;
            link.set_attribute("download", file_name)?;
            link.set_text_content(Some(file_name));
            let item = self.document.create_element("li")?;
            item.append_child(&link)?;
            self.downloads.append_child(&item)?;
            self.object_urls.push(url);
            Ok::<(), JsValue>(())
        })();
        if let Err(error) = made {
            web_sys::console::warn_1(&error);
        }
    }
}

/// The `stream_begin` job for sets of `cameras` (its other fields are the
/// caller's).
fn stream_begin(cameras: &[Camera]) -> Value {
    let rig = Rig {
        cameras: cameras.to_vec(),
    }
    .to_json()
    .unwrap_or_default();
    serde_json::json!({"job": "stream_begin", "rig_json": rig})
}

/// A JSON list of `[x, y]` pairs (pixels); malformed pairs left out.
fn point2_list(value: Option<&Value>) -> Vec<[f64; 2]> {
    value
        .and_then(Value::as_array)
        .map(|points| {
            points
                .iter()
                .filter_map(|p| Some([p.get(0)?.as_f64()?, p.get(1)?.as_f64()?]))
                .collect()
        })
        .unwrap_or_default()
}

/// `["set", meta, pixels…]` as images and targets.
fn set_event(array: &js_sys::Array) -> Option<WorkerEvent> {
    let meta: Value = serde_json::from_str(&array.get(1).as_string()?).ok()?;
    let sizes = meta.get("sizes")?.as_array()?;
    let targets = meta.get("targets")?.as_array()?;
    let mut views = Vec::with_capacity(sizes.len());
    for (index, (size, targets)) in sizes.iter().zip(targets).enumerate() {
        let (width, height) = (size.get(0)?.as_u64()? as u32, size.get(1)?.as_u64()? as u32);
        let pixels = array
            .get(2 + index as u32)
            .dyn_into::<js_sys::Uint8Array>()
            .ok()?
            .to_vec();
        let image = GrayImage::from_pixels(width, height, pixels).ok()?;
        let targets = targets
            .as_array()?
            .iter()
            .filter_map(|t| {
                Some(WireTarget {
                    x_px: t.get(0)?.as_f64()?,
                    y_px: t.get(1)?.as_f64()?,
                    pixel_count: 0,
                })
            })
            .collect();
        let outline = point2_list(meta.get("outlines").and_then(|o| o.get(index)));
        views.push(View {
            image,
            targets,
            outline,
        });
    }
    let points = meta
        .get("points")
        .and_then(Value::as_array)
        .map(|points| {
            points
                .iter()
                .filter_map(|p| {
                    let p = p.as_array()?;
                    Some([
                        p.first()?.as_f64()?,
                        p.get(1)?.as_f64()?,
                        p.get(2)?.as_f64()?,
                    ])
                })
                .collect()
        })
        .unwrap_or_default();
    Some(WorkerEvent::Set(views, points))
}

impl Drop for Workflow {
    fn drop(&mut self) {
        self.worker.terminate();
        for url in &self.object_urls {
            let _ = web_sys::Url::revoke_object_url(url);
        }
    }
}

/// `[x, y, z]` from a JSON array.
fn point3(value: &Value) -> Option<[f64; 3]> {
    let p = value.as_array()?;
    Some([
        p.first()?.as_f64()?,
        p.get(1)?.as_f64()?,
        p.get(2)?.as_f64()?,
    ])
}
