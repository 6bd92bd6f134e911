//! The workflow panel: runs the solver's jobs in the Web Worker
//! ([`crate::worker`]) and presents what comes back — progress, the
//! calibration report, plots, downloads.
//!
//! The panel owns the worker and speaks to it in the typed messages of
//! [`crate::worker_protocol`]. Messages that concern the rest of the page —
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

mod downloads;
mod report;

use solver::GrayImage;
use solver::camera::Camera;
use solver::rig::Rig;
use solver::wire::WireTarget;
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{Document, HtmlElement, MessageEvent, Worker, WorkerOptions, WorkerType};

use crate::dom::element;
use crate::motion_view::MotionView;
use crate::worker_protocol::{self, CalibrationSource, Payload, Reply, Request, SetMeta};
use downloads::Downloads;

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

/// The synthetic workflow's steps, each a job of the worker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SyntheticJob {
    /// Calibrate from the synthetic bar.
    Calibrate,
    /// Reconstruct and fit the synthetic walk (with the page's calibration
    /// when it has one).
    Motion,
    /// Time the method on the walk.
    Bench,
}

/// The panel and its worker.
pub struct Workflow {
    worker: Worker,
    _on_message: Closure<dyn FnMut(MessageEvent)>,
    _on_error: Closure<dyn FnMut(web_sys::ErrorEvent)>,
    /// Whether the worker said it is ready; jobs wait until it is (a message
    /// posted while its module still loads would be lost).
    ready: bool,
    pending: Vec<Request>,
    document: Document,
    panel: HtmlElement,
    progress: HtmlElement,
    report: HtmlElement,
    plots: HtmlElement,
    downloads: Downloads,
    /// The calibrated rig, once calibrated: the motion job uses it.
    rig_json: Option<String>,
    /// Outlines refined by outline jobs so far.
    outlines_refined: usize,
    /// Catmull–Clark levels of the skin the worker builds for the 3-D view
    /// (`?skin=0|1|2`; 2, the exported skin's, by default).
    pub skin_levels: u8,
}

/// What holds the workflow panel (the app does): the panels that start
/// jobs get the panel through it, not through the app.
pub trait HasWorkflow {
    /// The solver's worker and its panel, once started.
    fn workflow_mut(&mut self) -> Option<&mut Workflow>;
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
            downloads: Downloads::new(document, element(document, "downloads")?),
            rig_json: None,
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

    /// Posts a step of the synthetic workflow, once the worker is ready.
    pub fn run(&mut self, job: SyntheticJob) {
        let request = match job {
            SyntheticJob::Calibrate => Request::Calibrate { bar_sets: None },
            SyntheticJob::Motion => Request::Motion {
                walk_sets: None,
                rig_json: self.rig_json.clone(),
                skin_levels: Some(self.skin_levels),
            },
            SyntheticJob::Bench => Request::Bench { walk_sets: None },
        };
        let name = request.name();
        self.set_state("running");
        if !self.ready {
            self.progress
                .set_text_content(Some(&format!("{name}: waiting for the solver to load…")));
            self.pending.push(request);
            return;
        }
        self.progress
            .set_text_content(Some(&format!("{name}: starting…")));
        self.post(&request, Payload::none());
    }

    /// Posts `job` under `label`, once the worker is ready.
    fn post_job(&mut self, job: Request, label: &str) {
        self.set_state("running");
        self.progress
            .set_text_content(Some(&format!("{label}: starting…")));
        self.post_when_ready(job);
    }

    /// Posts `job` now, or once the worker is ready.
    fn post_when_ready(&mut self, job: Request) {
        if self.ready {
            self.post(&job, Payload::none());
        } else {
            self.pending.push(job);
        }
    }

    fn post(&self, request: &Request, payload: Payload) {
        worker_protocol::post_or_warn(&self.worker, request, payload);
    }

    /// Posts the markerless job for frame `frame` of the fitted motion with
    /// the observation types switched on.
    pub fn run_markerless(&mut self, frame: usize, stereo: bool, silhouettes: bool, markers: bool) {
        let job = Request::Markerless {
            frame,
            stereo,
            silhouettes,
            markers,
        };
        self.post_job(job, "markerless");
    }

    /// Posts an outline job: a sketch on camera `camera` (pixels), or
    /// without one the fitted body's projected outline in `camera` (every
    /// camera when `None`), refined to the image's edges.
    pub fn run_outline(&mut self, camera: Option<usize>, sketch: Option<&[[f64; 2]]>) {
        let label = if sketch.is_some() {
            "refining the sketch"
        } else {
            "refining the model's outlines"
        };
        let job = Request::Outline {
            camera,
            points: sketch.map(<[_]>::to_vec),
        };
        self.post_job(job, label);
    }

    /// Asks for frame `frame`'s views of the fitted motion (without
    /// touching the panel's state: it is no step of the workflow).
    pub fn request_frame_view(&mut self, frame: usize) {
        self.post_when_ready(Request::FrameView { frame });
    }

    /// Posts the refit job: the markerless frame fitted again with its
    /// outlines as they now are.
    pub fn run_refit(&mut self) {
        self.post_job(Request::Refit, "fitting again");
    }

    /// Posts the skin refinement against the markerless frame's cloud.
    pub fn run_refine_skin(&mut self) {
        let job = Request::RefineSkin {
            skin_levels: Some(self.skin_levels),
        };
        self.post_job(job, "refining the skin");
    }

    /// Starts the motion step on sets the page will pass on one by one
    /// ([`Self::stream_set`]), taken by `cameras` at `frame_rate_hz`;
    /// `cameras_label` says whose cameras they are.
    pub fn begin_stream(&mut self, cameras: &[Camera], frame_rate_hz: f64, cameras_label: &str) {
        let job = Request::StreamMotion {
            rig_json: rig_json_of(cameras),
            frame_rate_hz,
            cameras_label: cameras_label.to_owned(),
        };
        self.post_job(job, "collecting the sets");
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

    /// Shows how far a step is (`stage`: `done` of `total`).
    pub fn show_progress(&self, stage: &str, done: usize, total: usize) {
        self.progress
            .set_text_content(Some(&format!("{stage}: {done}/{total}")));
    }

    /// Starts a calibration from sets the page will pass on one by one
    /// ([`Self::stream_set`]): the bar (`bar_length_m` long) seen by
    /// `cameras` (their image sizes; the result is compared with them).
    /// `source` says where the sets come from; `compare` whether `cameras`
    /// are a calibration to compare with.
    pub fn begin_stream_calibration(
        &mut self,
        cameras: &[Camera],
        bar_length_m: f64,
        source: CalibrationSource,
        compare: bool,
    ) {
        let job = Request::StreamCalibration {
            rig_json: rig_json_of(cameras),
            bar_length_m,
            source,
            compare,
        };
        let label = format!("collecting the {}'s sets of the bar", source.label());
        self.post_job(job, &label);
    }

    /// Calibrates from wand files' texts: the bar `bar_length_m` long,
    /// `image_size` (`WxH`, or empty where a camera profile is among the
    /// files).
    pub fn calibrate_wand(&mut self, files: &[String], image_size: &str, bar_length_m: f64) {
        let label = format!("calibrating from {} wand files", files.len());
        let job = Request::CalibrateWand {
            files: files.to_vec(),
            image_size: image_size.to_owned(),
            bar_length_m,
        };
        self.post_job(job, &label);
    }

    /// One set of the stream job (all cameras, in camera order).
    pub fn stream_set(&self, images: &[&GrayImage]) {
        if images.is_empty() {
            return;
        }
        let sizes = images.iter().map(|i| [i.width(), i.height()]).collect();
        self.post(
            &Request::StreamSet { sizes },
            Payload::images(images.iter().copied()),
        );
    }

    /// Ends the stream job: tracking and fit.
    pub fn end_stream(&self) {
        let job = Request::StreamEnd {
            skin_levels: Some(self.skin_levels),
        };
        self.post(&job, Payload::none());
    }

    /// Shows or forwards one message of the worker.
    pub fn handle(&mut self, data: &JsValue) -> Option<WorkerEvent> {
        let (reply, payload) = match worker_protocol::receive::<Reply>(data) {
            Ok(message) => message,
            Err(error) => {
                web_sys::console::warn_1(&format!("bodycap worker: {error}").into());
                return None;
            }
        };
        match reply {
            Reply::Ready { rig_json } => {
                self.ready = true;
                for job in std::mem::take(&mut self.pending) {
                    self.post(&job, Payload::none());
                }
                return Rig::from_json(&rig_json)
                    .ok()
                    .map(|r| WorkerEvent::Ready(r.cameras));
            }
            Reply::Progress { stage, done, total } => self.show_progress(&stage, done, total),
            Reply::Iteration {
                round,
                iteration,
                rms_px,
                ..
            } => {
                self.progress.set_text_content(Some(&format!(
                    "calibrating: pass {} iteration {iteration}, RMS {rms_px:.4} px",
                    round + 1
                )));
            }
            Reply::Calibrated(calibrated) => self.show_calibration(&calibrated),
            Reply::Fitted(fitted) => return self.show_fitted(&fitted, &payload),
            Reply::Skin { error: Some(error) } => {
                web_sys::console::warn_1(&format!("bodycap: no skin to show: {error}").into());
            }
            Reply::Skin { error: None } => {
                return crate::skin_view::SkinView::from_object(&payload).map(WorkerEvent::Skin);
            }
            Reply::Glb => match payload.dyn_into::<js_sys::Uint8Array>() {
                Ok(bytes) => self.downloads.add_blob(
                    "download-glb",
                    "motion.glb",
                    "model/gltf-binary",
                    &js_sys::Array::of1(&bytes),
                ),
                Err(_) => web_sys::console::warn_1(&"bodycap worker: a glb without bytes".into()),
            },
            Reply::SkinRefined(refined) => self.show_refined_skin(&refined),
            Reply::Markerless(markerless) => return Some(self.show_markerless(*markerless)),
            Reply::Outline(outline) => return Some(self.show_outline(*outline)),
            Reply::FrameView { frame, outlines } => {
                return Some(WorkerEvent::FrameView(frame, outlines));
            }
            Reply::Set(meta) => return set_event(*meta, &payload),
            Reply::Bench(bench) => {
                let rate = bench.triplets_per_s;
                self.set_data("data-triplets-per-s", &format!("{rate:.2}"));
                self.progress.set_text_content(Some(&format!(
                    "benchmark: {rate:.1} triplets/s through detect → correspond → intersect → track → fit ({} sets)",
                    bench.sets
                )));
                self.set_state("idle");
            }
            Reply::Error { message } => self.fail(&message),
        }
        None
    }

    fn set_plot(&self, id: &str, svg: &str) {
        if let Some(old) = self.document.get_element_by_id(id) {
            old.remove();
        }
        let _ = self.plots.insert_adjacent_html("beforeend", svg);
    }
}

/// The rig file's JSON of `cameras`.
fn rig_json_of(cameras: &[Camera]) -> String {
    Rig {
        cameras: cameras.to_vec(),
    }
    .to_json()
    .unwrap_or_default()
}

/// A [`Reply::Set`] as images, targets and outlines.
fn set_event(meta: SetMeta, payload: &JsValue) -> Option<WorkerEvent> {
    let images = match worker_protocol::images_of(payload, &meta.sizes) {
        Ok(images) => images,
        Err(error) => {
            web_sys::console::warn_1(&format!("bodycap worker: set: {error}").into());
            return None;
        }
    };
    let mut outlines = meta.outlines.into_iter();
    let views = images
        .into_iter()
        .zip(meta.targets)
        .map(|(image, targets)| View {
            image,
            targets: targets
                .into_iter()
                .map(|[x_px, y_px]| WireTarget {
                    x_px,
                    y_px,
                    pixel_count: 0,
                })
                .collect(),
            outline: outlines.next().unwrap_or_default(),
        })
        .collect();
    Some(WorkerEvent::Set(views, meta.points))
}

impl Drop for Workflow {
    fn drop(&mut self) {
        self.worker.terminate();
    }
}
