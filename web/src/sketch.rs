//! The markerless panel: its buttons (fit the timeline's frame by stereo
//! and silhouettes; outlines from the fitted model; fit again; refine the
//! complete model's skin against the stereo cloud) and the
//! sketch tool — with **Sketch outline** pressed, dragging on a camera view
//! draws a rough outline around the body, which the worker refines to the
//! image's edges ([`solver::silhouette::refine_outline`]) and puts in that
//! view's observations in place of the automatic outline.

use std::cell::RefCell;
use std::rc::Rc;

use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{Document, HtmlElement, HtmlInputElement, PointerEvent};

use crate::dom::element;
use crate::workflow::HasWorkflow;

/// Points of a sketch are at least this far apart, canvas pixels.
const SKETCH_STEP_PX: f64 = 3.0;
/// A sketch needs this many points to be refined.
const SKETCH_MIN_POINTS: usize = 8;

/// The sketch tool's state.
#[derive(Debug, Default)]
pub struct SketchTool {
    /// Whether dragging on a view sketches.
    enabled: bool,
    /// The sketch being drawn: its camera and points (pixels).
    drawing: Option<(usize, Vec<[f64; 2]>)>,
}

impl SketchTool {
    /// Whether dragging on a view sketches.
    #[must_use]
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Starts a sketch on camera `camera` at `at` (pixels).
    pub fn begin(&mut self, camera: usize, at: [f64; 2]) {
        if self.enabled {
            self.drawing = Some((camera, vec![at]));
        }
    }

    /// Extends the sketch on `camera` to `at`; the sketch when it grew.
    pub fn extend(&mut self, camera: usize, at: [f64; 2]) -> Option<&[[f64; 2]]> {
        let (on, points) = self.drawing.as_mut()?;
        let last = points.last()?;
        if *on != camera || (at[0] - last[0]).hypot(at[1] - last[1]) < SKETCH_STEP_PX {
            return None;
        }
        points.push(at);
        Some(points)
    }

    /// Ends the sketch: its camera and points, when long enough to refine.
    pub fn finish(&mut self) -> Option<(usize, Vec<[f64; 2]>)> {
        self.drawing
            .take()
            .filter(|(_, points)| points.len() >= SKETCH_MIN_POINTS)
    }
}

/// What the markerless panel and the sketch tool need of the page (the app
/// has it), so that this panel does not import the app.
pub trait SketchHost: HasWorkflow {
    /// The frame the timeline shows.
    fn timeline_frame(&self) -> usize;
    /// The page's sketch tool.
    fn sketch_tool(&mut self) -> &mut SketchTool;
    /// The element that holds the camera views.
    fn camera_container(&self) -> HtmlElement;
    /// Camera `camera`'s image pixel under the viewport position
    /// `(client_x, client_y)`, if the view exists.
    fn canvas_px_at_client(&self, camera: usize, client_x: f64, client_y: f64) -> Option<[f64; 2]>;
    /// Shows the sketch being drawn on camera `camera`'s view (none: empty).
    fn show_sketch(&mut self, camera: usize, points: &[[f64; 2]]);
}

/// What a pointer event on camera `.1`'s view at image pixel `.2` does.
type PointerHandler<H> = fn(&mut H, usize, [f64; 2], &PointerEvent);

/// The camera index of a pointer event's canvas (`camera-N`).
fn camera_of(event: &PointerEvent) -> Option<usize> {
    let target = event.target()?.dyn_into::<web_sys::Element>().ok()?;
    target.id().strip_prefix("camera-")?.parse().ok()
}

/// Wires the markerless panel's buttons and the sketch tool's pointer
/// handling on the camera views.
pub fn install<H: SketchHost + 'static>(
    app: &Rc<RefCell<H>>,
    document: &Document,
) -> Result<(), JsValue> {
    let switches: [HtmlInputElement; 3] = [
        element(document, "use-stereo")?,
        element(document, "use-silhouettes")?,
        element(document, "use-markers")?,
    ];
    on_click(app, document, "run-markerless", move |app| {
        let frame = app.timeline_frame();
        let [stereo, silhouettes, markers] = switches.each_ref().map(HtmlInputElement::checked);
        if let Some(workflow) = app.workflow_mut() {
            workflow.run_markerless(frame, stereo, silhouettes, markers);
        }
    })?;
    on_click(app, document, "model-outlines", |app| {
        if let Some(workflow) = app.workflow_mut() {
            workflow.run_outline(None, None);
        }
    })?;
    on_click(app, document, "refit-markerless", |app| {
        if let Some(workflow) = app.workflow_mut() {
            workflow.run_refit();
        }
    })?;
    on_click(app, document, "refine-skin", |app| {
        if let Some(workflow) = app.workflow_mut() {
            workflow.run_refine_skin();
        }
    })?;
    let toggle: HtmlElement = element(document, "sketch-outline")?;
    let container = app.borrow().camera_container();
    let (shown_toggle, shown_container) = (toggle.clone(), container.clone());
    on_click(app, document, "sketch-outline", move |app| {
        let tool = app.sketch_tool();
        tool.enabled = !tool.enabled;
        let enabled = tool.enabled;
        let _ = shown_toggle.set_attribute("aria-pressed", &enabled.to_string());
        let _ = shown_container
            .class_list()
            .toggle_with_force("sketching", enabled);
    })?;
    let _ = toggle.set_attribute("aria-pressed", "false");
    let handlers: [(&str, PointerHandler<H>); 2] = [
        ("pointerdown", |app, camera, at, event| {
            if !app.sketch_tool().enabled() {
                return;
            }
            event.prevent_default();
            if let Some(canvas) = event
                .target()
                .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
            {
                // Moves outside the canvas still extend the sketch; a
                // synthetic event's pointer cannot be captured.
                let _ = canvas.set_pointer_capture(event.pointer_id());
            }
            app.sketch_tool().begin(camera, at);
            app.show_sketch(camera, &[at]);
        }),
        ("pointermove", |app, camera, at, _| {
            if let Some(points) = app.sketch_tool().extend(camera, at).map(<[_]>::to_vec) {
                app.show_sketch(camera, &points);
            }
        }),
    ];
    for (name, handler) in handlers {
        let weak = Rc::downgrade(app);
        let listener = Closure::<dyn FnMut(PointerEvent)>::new(move |event: PointerEvent| {
            let (Some(app), Some(camera)) = (weak.upgrade(), camera_of(&event)) else {
                return;
            };
            let mut app = app.borrow_mut();
            let Some(at) = app.canvas_px_at_client(
                camera,
                f64::from(event.client_x()),
                f64::from(event.client_y()),
            ) else {
                return;
            };
            handler(&mut app, camera, at, &event);
        });
        container.add_event_listener_with_callback(name, listener.as_ref().unchecked_ref())?;
        // The listeners live as long as the page.
        listener.forget();
    }
    let weak = Rc::downgrade(app);
    let on_up = Closure::<dyn FnMut(PointerEvent)>::new(move |_event: PointerEvent| {
        let Some(app) = weak.upgrade() else { return };
        let mut app = app.borrow_mut();
        let Some((camera, points)) = app.sketch_tool().finish() else {
            return;
        };
        app.show_sketch(camera, &[]);
        if let Some(workflow) = app.workflow_mut() {
            workflow.run_outline(Some(camera), Some(&points));
        }
    });
    for name in ["pointerup", "pointercancel"] {
        container.add_event_listener_with_callback(name, on_up.as_ref().unchecked_ref())?;
    }
    on_up.forget();
    Ok(())
}

/// Runs `action` on the app when the button `id` is clicked.
fn on_click<H: 'static>(
    app: &Rc<RefCell<H>>,
    document: &Document,
    id: &str,
    mut action: impl FnMut(&mut H) + 'static,
) -> Result<(), JsValue> {
    let weak = Rc::downgrade(app);
    let button: HtmlElement = element(document, id)?;
    let listener = Closure::<dyn FnMut()>::new(move || {
        if let Some(app) = weak.upgrade() {
            action(&mut app.borrow_mut());
        }
    });
    button.add_event_listener_with_callback("click", listener.as_ref().unchecked_ref())?;
    // The listener lives as long as the page.
    listener.forget();
    Ok(())
}
