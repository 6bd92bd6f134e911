//! What the app does with the worker's results that concern the whole
//! page: the synthetic rig, the fitted motion and its skin in the 3-D view
//! and the timeline, the sets and outlines in the camera views, and the
//! views of a frame of the motion, asked for one at a time.

use std::rc::Rc;

use wasm_bindgen::JsValue;

use super::{APP, App, BridgeMode, MOTION_VIEW_DISTANCE_M};
use crate::local_files::LocalFilesHost as _;
use crate::workflow::WorkerEvent;

impl App {
    /// A message of the solver's worker.
    pub(super) fn on_worker_message(&mut self, data: &JsValue) {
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

    /// Shows the views of motion frame `frame` (paused on it): the images
    /// — the synthetic walk's rendered again by the worker, or the local
    /// files' set — and the fitted body's outline in each. Only where the
    /// views belong to the motion (standalone, or its local files).
    pub(super) fn want_frame_view(&mut self, frame: usize) {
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
}
