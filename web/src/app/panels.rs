//! The app's side of the panels: the workflow buttons, and what the
//! markerless panel ([`SketchHost`]) and the local files ([`LocalFilesHost`])
//! get of the page — the app implements the traits those panels define, so
//! that they need not import it.

use std::cell::RefCell;
use std::rc::Rc;

use solver::GrayImage;
use solver::camera::Camera;
use solver::wire::StreamInfo;
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{Document, HtmlElement, HtmlInputElement, Window};

use super::{App, BridgeMode, CALIBRATION_STREAM_SETS, LocalFiles, STREAM_SETS};
use crate::dom::element;
use crate::local_files::{self, LocalFilesHost, LocalSequence};
use crate::sketch::{self, SketchHost, SketchTool};
use crate::workflow::{DEFAULT_SKIN_LEVELS, HasWorkflow, SyntheticJob, Workflow};

/// A camera of nominal geometry for images of `width` × `height` (a
/// principal distance of one image width, at the origin): enough to show
/// and to calibrate from, not to reconstruct with.
fn nominal_camera(name: &str, width: u32, height: u32) -> Camera {
    Camera {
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

impl HasWorkflow for App {
    fn workflow_mut(&mut self) -> Option<&mut Workflow> {
        self.workflow.as_mut()
    }
}

impl SketchHost for App {
    fn timeline_frame(&self) -> usize {
        self.timeline.frame()
    }

    fn sketch_tool(&mut self) -> &mut SketchTool {
        &mut self.sketch
    }

    /// The element that holds the camera views.
    fn camera_container(&self) -> HtmlElement {
        self.camera_container.clone()
    }

    /// Camera `camera`'s image pixel under the viewport position
    /// `(client_x, client_y)`, if the view exists.
    fn canvas_px_at_client(&self, camera: usize, client_x: f64, client_y: f64) -> Option<[f64; 2]> {
        self.views
            .get(camera)
            .map(|view| view.canvas_px_at_client(client_x, client_y))
    }

    /// Shows the sketch being drawn on camera `camera`'s view (none: empty).
    fn show_sketch(&mut self, camera: usize, points: &[[f64; 2]]) {
        if let Some(view) = self.views.get_mut(camera) {
            view.set_sketch(points);
        }
    }
}

impl LocalFilesHost for App {
    /// The page's window and document.
    fn window_and_document(&self) -> (Window, Document) {
        (self.window.clone(), self.document.clone())
    }

    /// Shows opened local files: their cameras — from a calibration file
    /// among them, else the page's calibration when it has as many cameras
    /// of the images' sizes, else nominal ones (enough to calibrate from a
    /// bar) — in the views, with the first set. Returns a summary.
    fn open_local(&mut self, sequence: Rc<LocalSequence>, first: &[GrayImage]) -> String {
        let sizes: Vec<(u32, u32)> = first.iter().map(|i| (i.width(), i.height())).collect();
        let fits = |cameras: &[Camera]| {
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
    fn local_files(&self) -> Option<(Rc<LocalSequence>, Vec<Camera>, Option<&'static str>)> {
        let local = self.local.as_ref()?;
        let cameras = self.stream_info.as_ref()?.cameras.clone();
        Some((Rc::clone(&local.sequence), cameras, local.calibration))
    }

    /// Shows one set of the local files in the views.
    fn show_local_set(&mut self, images: &[GrayImage]) {
        for (view, image) in self.views.iter_mut().zip(images) {
            view.set_image(image);
            view.set_targets(Vec::new());
            view.set_reprojected(Vec::new());
        }
    }

    /// Closes the local files: the views go back to the bridge's stream,
    /// or to the synthetic scene when standalone.
    fn close_local(&mut self) {
        if self.local.take().is_none() {
            return;
        }
        match self.held_stream_info.take() {
            Some(info) => self.set_stream_info(info),
            None if self.bridge_mode == BridgeMode::Standalone => self.go_standalone(),
            None => {}
        }
    }
}

/// What a workflow button does.
#[derive(Clone, Copy)]
enum Button {
    /// A step of the synthetic workflow.
    Synthetic(SyntheticJob),
    /// The motion step on the stream's next sets.
    StreamMotion,
    /// A calibration from the bar in the stream's next sets.
    StreamCalibration,
}

impl App {
    /// Starts the solver's worker and wires the workflow buttons to its jobs.
    pub(super) fn start_workflow(
        app: &Rc<RefCell<Self>>,
        skin_levels: Option<u8>,
    ) -> Result<(), JsValue> {
        let document = app.borrow().document.clone();
        let weak = Rc::downgrade(app);
        let mut workflow = Workflow::start(&document, move |event: web_sys::MessageEvent| {
            if let Some(app) = weak.upgrade() {
                app.borrow_mut().on_worker_message(&event.data());
            }
        })?;
        workflow.skin_levels = skin_levels.map_or(DEFAULT_SKIN_LEVELS, |levels| levels.min(2));
        app.borrow_mut().workflow = Some(workflow);
        sketch::install(app, &document)?;
        local_files::install(app, &document)?;
        for (id, button_does) in [
            (
                "run-calibration",
                Button::Synthetic(SyntheticJob::Calibrate),
            ),
            ("run-motion", Button::Synthetic(SyntheticJob::Motion)),
            ("run-bench", Button::Synthetic(SyntheticJob::Bench)),
            ("run-stream", Button::StreamMotion),
            ("run-stream-calibration", Button::StreamCalibration),
        ] {
            let weak = Rc::downgrade(app);
            let bar_length: HtmlInputElement = element(&document, "bar-length-m")?;
            let button: HtmlElement = element(&document, id)?;
            let on_click = Closure::<dyn FnMut()>::new(move || {
                let Some(app) = weak.upgrade() else { return };
                let mut app = app.borrow_mut();
                match button_does {
                    Button::Synthetic(job) => {
                        if let Some(workflow) = &mut app.workflow {
                            workflow.run(job);
                        }
                    }
                    Button::StreamMotion => app.start_collecting(STREAM_SETS, None),
                    Button::StreamCalibration => {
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
}
