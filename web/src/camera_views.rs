//! Two stacked 2-D canvases per camera: below, its latest image — full grey
//! pixels, or a JPEG preview the browser decoded, drawn at the camera's size —
//! and above, transparent, the targets the bridge detected, the reprojected
//! points, outlines, sketches and epipolar curves.
//!
//! The image layer is painted off the main thread where the browser can: its
//! canvas is handed to the paint worker (`paint_worker.js`) as an
//! `OffscreenCanvas`, and each new image goes there as grey bytes (a quarter of
//! RGBA), so the page spends no time on grey → RGBA and `putImageData` for
//! three 768 × 576 views 25 times a second. The views' new images go in one
//! message per animation frame, and the next only once the worker has
//! painted the last: the newest wins, none queue up. Without
//! `OffscreenCanvas` (or the worker) the page paints the layer itself. The
//! two layers can show neighbouring sets for one frame.
//!
//! The overlay canvas is as large as it is shown (CSS size × device pixel
//! ratio, at most the image's size) and draws in image pixels through a
//! scale: a quarter of the pixels to clear, draw and composite at 768 × 576
//! shown at half size. Its `data-image-width` and `data-image-height` give
//! the image's size, for scripts that point at image pixels.

use std::cell::{Cell, RefCell};
use std::rc::Rc;

use solver::GrayImage;
use solver::wire::WireTarget;
use wasm_bindgen::prelude::Closure;
use wasm_bindgen::{Clamped, JsCast as _, JsValue};
use web_sys::{
    CanvasRenderingContext2d, Document, ErrorEvent, HtmlCanvasElement, HtmlElement, ImageBitmap,
    ImageData, MessageEvent, Worker,
};

/// Colour of the detected targets' rings.
const TARGET_COLOUR: &str = "#35e06f";
/// Colour of the reprojected 3-D points' crosses.
const REPROJECTED_COLOUR: &str = "#ff8c1a";
/// The body's outline (a snake).
const OUTLINE_COLOUR: &str = "#4dd2ff";
/// The fitted body's projected outline.
const MODEL_OUTLINE_COLOUR: &str = "#c77dff";
/// A sketch being drawn.
const SKETCH_COLOUR: &str = "#ffd84d";
/// Every how many outline points one goes into `data-outline`.
const OUTLINE_ATTRIBUTE_EVERY: usize = 8;
/// A view's image is painted at most this often, ms (30 Hz: the cameras'
/// rate or above; a faster source, such as the benchmark's, would only
/// cost the compositor frames).
const IMAGE_INTERVAL_MS: f64 = 1000.0 / 30.0;
/// Colour of the hovered target's ring.
const HOVER_COLOUR: &str = "#ffffff";

/// What the image layer shows.
enum Background {
    Nothing,
    /// Full grey pixels.
    Pixels(GrayImage),
    /// A decoded preview, scaled up to the canvas.
    Preview(ImageBitmap),
}

/// The paint worker (`paint_worker.js`): it owns the image layers' canvases.
/// The views queue their new images during an animation frame and
/// [`Painter::flush`] sends them in one message, so the worker paints them
/// together and the compositor takes them in one frame (three canvases
/// committed apart would cost it three).
pub struct Painter {
    worker: Worker,
    /// A batch sent and not yet painted.
    busy: Rc<Cell<bool>>,
    /// The batch being gathered: its items and the buffers to transfer.
    queued: RefCell<(js_sys::Array, js_sys::Array)>,
    _on_message: Closure<dyn FnMut(MessageEvent)>,
    _on_error: Closure<dyn FnMut(ErrorEvent)>,
}

impl Painter {
    /// Starts the worker, where the browser offers `OffscreenCanvas` (none
    /// otherwise: the page paints the images itself).
    #[must_use]
    pub fn start() -> Option<Rc<Self>> {
        let global = js_sys::global();
        let offscreen =
            js_sys::Reflect::has(&global, &JsValue::from_str("OffscreenCanvas")).unwrap_or(false);
        if !offscreen {
            return None;
        }
        let worker = Worker::new("./paint_worker.js")
            .map_err(|error| web_sys::console::warn_1(&error))
            .ok()?;
        let busy = Rc::new(Cell::new(false));
        let painted = Rc::clone(&busy);
        // The only message back: the last batch is painted.
        let on_message =
            Closure::<dyn FnMut(MessageEvent)>::new(move |_: MessageEvent| painted.set(false));
        worker.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
        let on_error = Closure::<dyn FnMut(ErrorEvent)>::new(|event: ErrorEvent| {
            web_sys::console::error_1(
                &format!(
                    "bodycap: the camera views' paint worker failed: {}",
                    event.message()
                )
                .into(),
            );
        });
        worker.set_onerror(Some(on_error.as_ref().unchecked_ref()));
        Some(Rc::new(Self {
            worker,
            busy,
            queued: RefCell::new((js_sys::Array::new(), js_sys::Array::new())),
            _on_message: on_message,
            _on_error: on_error,
        }))
    }

    /// Hands camera `camera`'s image canvas to the worker.
    fn adopt(&self, camera: usize, canvas: &HtmlCanvasElement) -> Result<(), JsValue> {
        let offscreen = canvas.transfer_control_to_offscreen()?;
        let message = item("canvas", camera)?;
        js_sys::Reflect::set(&message, &JsValue::from_str("canvas"), &offscreen)?;
        self.worker
            .post_message_with_transfer(&message, &js_sys::Array::of1(&offscreen))
    }

    /// Whether the worker is still painting the last batch.
    fn is_busy(&self) -> bool {
        self.busy.get()
    }

    /// Queues `background` for camera `camera`: grey bytes copied out of
    /// wasm memory, a preview bitmap to be transferred.
    fn queue(&self, camera: usize, background: &Background) -> Result<(), JsValue> {
        let (items, transfer) = &*self.queued.borrow();
        let queued = match background {
            Background::Nothing => item("clear", camera)?,
            Background::Pixels(image) => {
                let queued = item("grey", camera)?;
                let pixels = js_sys::Uint8Array::from(image.pixels()).buffer();
                js_sys::Reflect::set(&queued, &"width".into(), &image.width().into())?;
                js_sys::Reflect::set(&queued, &"height".into(), &image.height().into())?;
                js_sys::Reflect::set(&queued, &"pixels".into(), &pixels)?;
                transfer.push(&pixels);
                queued
            }
            Background::Preview(bitmap) => {
                let queued = item("bitmap", camera)?;
                js_sys::Reflect::set(&queued, &"bitmap".into(), bitmap)?;
                transfer.push(bitmap);
                queued
            }
        };
        items.push(&queued);
        Ok(())
    }

    /// Sends the queued images, if any, as one `{kind: "paint", items}`.
    pub fn flush(&self) -> Result<(), JsValue> {
        let (items, transfer) = self
            .queued
            .replace((js_sys::Array::new(), js_sys::Array::new()));
        if items.length() == 0 {
            return Ok(());
        }
        let message = js_sys::Object::new();
        js_sys::Reflect::set(&message, &"kind".into(), &"paint".into())?;
        js_sys::Reflect::set(&message, &"items".into(), &items)?;
        self.worker
            .post_message_with_transfer(&message, &transfer)?;
        self.busy.set(true);
        Ok(())
    }
}

impl Drop for Painter {
    fn drop(&mut self) {
        self.worker.set_onmessage(None);
        self.worker.set_onerror(None);
        self.worker.terminate();
    }
}

/// `{kind, camera}`, the start of every item for the paint worker.
fn item(kind: &str, camera: usize) -> Result<js_sys::Object, JsValue> {
    let message = js_sys::Object::new();
    js_sys::Reflect::set(&message, &"kind".into(), &kind.into())?;
    js_sys::Reflect::set(&message, &"camera".into(), &(camera as f64).into())?;
    Ok(message)
}

/// Who paints a view's image layer.
enum ImageLayer {
    /// The paint worker, which owns the canvas.
    Worker(Rc<Painter>),
    /// The page: the canvas's own context, and the RGBA it was last given (an
    /// `ImageData` is made at each paint: one kept would view wasm memory,
    /// which moves when it grows).
    Page {
        canvas: HtmlCanvasElement,
        context: CanvasRenderingContext2d,
        rgba: Vec<u8>,
    },
}

/// The live view of one camera.
pub struct CameraView {
    index: usize,
    /// The overlay canvas, on top: it takes the pointer and carries the
    /// `data-` attributes.
    canvas: HtmlCanvasElement,
    context: CanvasRenderingContext2d,
    image_layer: ImageLayer,
    /// The image's size, pixels: the overlay's drawing coordinates.
    image_size_px: (u32, u32),
    background: Background,
    /// Whether the image layer is behind [`Self::background`].
    image_stale: bool,
    /// When the image layer was last painted (or sent), ms on the page's
    /// clock.
    image_painted_ms: f64,
    targets: Vec<WireTarget>,
    /// Reprojected 3-D points, pixels.
    reprojected: Vec<[f64; 2]>,
    /// Epipolar curves of a target hovered in another view: polylines in
    /// pixels and that view's colour.
    epipolar: Vec<(Vec<[f64; 2]>, String)>,
    /// The hovered target, pixels.
    hovered: Option<[f64; 2]>,
    /// The body's outline (a snake's points), pixels.
    outline: Vec<[f64; 2]>,
    /// A sketch being drawn, pixels (an open polyline).
    sketch: Vec<[f64; 2]>,
    /// The fitted body's projected outline, pixels (boundary pixels in
    /// order around it).
    model_outline: Vec<[f64; 2]>,
    /// Whether the overlay canvas is behind what it should show.
    stale: bool,
}

impl CameraView {
    /// Adds a captioned pair of canvases for camera `index` named `name` to
    /// `container`; `painter`, where there is one, paints the image layer.
    pub fn create(
        document: &Document,
        container: &HtmlElement,
        painter: Option<&Rc<Painter>>,
        (index, name): (usize, &str),
        (width_px, height_px): (u32, u32),
    ) -> Result<Self, JsValue> {
        let figure = document.create_element("figure")?;
        figure.set_class_name("camera");
        let new_canvas = |id: String, class: &str| -> Result<HtmlCanvasElement, JsValue> {
            let canvas: HtmlCanvasElement = document.create_element("canvas")?.dyn_into()?;
            canvas.set_id(&id);
            canvas.set_class_name(class);
            canvas.set_width(width_px);
            canvas.set_height(height_px);
            Ok(canvas)
        };
        let image_canvas = new_canvas(format!("camera-image-{index}"), "image")?;
        let canvas = new_canvas(format!("camera-{index}"), "overlay")?;
        canvas.set_attribute("aria-label", &format!("camera {index} ({name}) live image"))?;
        let caption = document.create_element("figcaption")?;
        caption.set_text_content(Some(&format!("{index}: {name} — {width_px}×{height_px}")));
        figure.append_child(&image_canvas)?;
        figure.append_child(&canvas)?;
        figure.append_child(&caption)?;
        container.append_child(&figure)?;
        let context_of = |canvas: &HtmlCanvasElement| -> Result<CanvasRenderingContext2d, JsValue> {
            canvas
                .get_context("2d")?
                .ok_or_else(|| JsValue::from_str("the browser gave no 2-D canvas context"))?
                .dyn_into()
                .map_err(JsValue::from)
        };
        let context = context_of(&canvas)?;
        let adopted = painter.and_then(|painter| {
            painter
                .adopt(index, &image_canvas)
                .map_err(|error| web_sys::console::warn_1(&error))
                .ok()
                .map(|()| Rc::clone(painter))
        });
        let image_layer = match adopted {
            Some(painter) => ImageLayer::Worker(painter),
            None => ImageLayer::Page {
                context: context_of(&image_canvas)?,
                canvas: image_canvas,
                rgba: Vec::new(),
            },
        };
        // For tests and scripts: who paints the images.
        let painted_by = match image_layer {
            ImageLayer::Worker(_) => "worker",
            ImageLayer::Page { .. } => "page",
        };
        canvas.set_attribute("data-image-painter", painted_by)?;
        canvas.set_attribute("data-image-width", &width_px.to_string())?;
        canvas.set_attribute("data-image-height", &height_px.to_string())?;
        Ok(Self {
            index,
            canvas,
            context,
            image_layer,
            image_size_px: (width_px, height_px),
            background: Background::Nothing,
            image_stale: true,
            image_painted_ms: f64::NEG_INFINITY,
            targets: Vec::new(),
            reprojected: Vec::new(),
            epipolar: Vec::new(),
            hovered: None,
            outline: Vec::new(),
            sketch: Vec::new(),
            model_outline: Vec::new(),
            stale: true,
        })
    }

    /// Shows `image` (the overlays follow its size).
    pub fn set_image(&mut self, image: &GrayImage) {
        let size = (image.width(), image.height());
        if self.image_size_px != size {
            self.image_size_px = size;
            let _ = self
                .canvas
                .set_attribute("data-image-width", &size.0.to_string());
            let _ = self
                .canvas
                .set_attribute("data-image-height", &size.1.to_string());
            self.stale = true;
        }
        if let Background::Preview(old) = &self.background {
            old.close();
        }
        self.background = Background::Pixels(image.clone());
        self.image_stale = true;
    }

    /// Shows a decoded preview (drawn at the canvas's size).
    pub fn set_preview(&mut self, bitmap: ImageBitmap) {
        if let Background::Preview(old) = &self.background {
            old.close();
        }
        self.background = Background::Preview(bitmap);
        self.image_stale = true;
    }

    /// Shows these targets over the image.
    pub fn set_targets(&mut self, targets: Vec<WireTarget>) {
        self.targets = targets;
        self.stale = true;
    }

    /// Shows these reprojected 3-D points (pixels) as crosses.
    pub fn set_reprojected(&mut self, points: Vec<[f64; 2]>) {
        self.reprojected = points;
        self.stale = true;
    }

    /// Shows the body's outline (a closed polyline, pixels), or none.
    pub fn set_outline(&mut self, outline: Vec<[f64; 2]>) {
        // For tests and scripts: how many points the outline drawn has, and
        // every eighth of them (pixels, to 0.1 px).
        let _ = self
            .canvas
            .set_attribute("data-outline-points", &outline.len().to_string());
        let thinned: Vec<[f64; 2]> = outline
            .iter()
            .step_by(OUTLINE_ATTRIBUTE_EVERY)
            .map(|[x, y]| [(x * 10.0).round() / 10.0, (y * 10.0).round() / 10.0])
            .collect();
        let _ = self.canvas.set_attribute(
            "data-outline",
            &serde_json::to_string(&thinned).unwrap_or_default(),
        );
        self.outline = outline;
        self.stale = true;
    }

    /// Shows the fitted body's projected outline at motion frame `frame`
    /// (an empty outline: none).
    pub fn set_model_outline(&mut self, outline: Vec<[f64; 2]>, frame: usize) {
        // For tests and scripts: the outline's size and the frame shown.
        let _ = self
            .canvas
            .set_attribute("data-model-outline-points", &outline.len().to_string());
        let _ = self
            .canvas
            .set_attribute("data-view-frame", &frame.to_string());
        self.model_outline = outline;
        self.stale = true;
    }

    /// Shows a sketch being drawn (an open polyline, pixels), or none.
    pub fn set_sketch(&mut self, sketch: &[[f64; 2]]) {
        self.sketch = sketch.to_vec();
        self.stale = true;
    }

    /// Shows epipolar curves (polylines, pixels) in `colour` (CSS).
    pub fn set_epipolar(&mut self, curves: Vec<Vec<[f64; 2]>>, colour: &str) {
        self.epipolar = curves.into_iter().map(|c| (c, colour.to_owned())).collect();
        self.stale = true;
    }

    /// Marks the hovered target, or none.
    pub fn set_hovered(&mut self, hovered: Option<[f64; 2]>) {
        if self.hovered != hovered {
            self.hovered = hovered;
            self.stale = true;
        }
    }

    /// The image pixel under a pointer at CSS offset `(x, y)` in the view.
    #[must_use]
    pub fn canvas_px(&self, offset_x: f64, offset_y: f64) -> [f64; 2] {
        let (width, height) = self.image_size_px;
        let scale_x = f64::from(width) / f64::from(self.canvas.client_width().max(1));
        let scale_y = f64::from(height) / f64::from(self.canvas.client_height().max(1));
        // Canvas pixel corners to the wire's pixel centres.
        [offset_x * scale_x - 0.5, offset_y * scale_y - 0.5]
    }

    /// The canvas pixel under a pointer at viewport position `(x, y)` (CSS
    /// pixels: a pointer event's client position).
    #[must_use]
    pub fn canvas_px_at_client(&self, client_x: f64, client_y: f64) -> [f64; 2] {
        let rect = self.canvas.get_bounding_client_rect();
        self.canvas_px(client_x - rect.left(), client_y - rect.top())
    }

    /// The shown target nearest `at` (pixels), within `radius_px`.
    #[must_use]
    pub fn nearest_target(&self, at: [f64; 2], radius_px: f64) -> Option<[f64; 2]> {
        self.targets
            .iter()
            .map(|t| ([t.x_px, t.y_px], (t.x_px - at[0]).hypot(t.y_px - at[1])))
            .filter(|(_, d)| *d <= radius_px)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(p, _)| p)
    }

    /// Number of epipolar curves shown.
    #[must_use]
    pub fn epipolar_count(&self) -> usize {
        self.epipolar.len()
    }

    /// Number of targets shown.
    #[must_use]
    pub fn target_count(&self) -> usize {
        self.targets.len()
    }

    /// Draws what is behind at `now_ms` (the page's clock): the image layer
    /// (or sends it to the paint worker, once that has painted the last
    /// one; at most every [`IMAGE_INTERVAL_MS`]), then the overlays.
    pub fn paint(&mut self, now_ms: f64) -> Result<(), JsValue> {
        if self.image_stale && now_ms - self.image_painted_ms >= IMAGE_INTERVAL_MS {
            self.paint_image()?;
            if !self.image_stale {
                self.image_painted_ms = now_ms;
            }
        }
        self.fit_overlay();
        if !self.stale {
            return Ok(());
        }
        self.stale = false;
        let (width, height) = (
            f64::from(self.image_size_px.0),
            f64::from(self.image_size_px.1),
        );
        let scale = f64::from(self.canvas.width()) / width.max(1.0);
        self.context
            .set_transform(scale, 0.0, 0.0, scale, 0.0, 0.0)?;
        self.context.clear_rect(0.0, 0.0, width, height);
        self.paint_overlays(width)?;
        if self.targets.is_empty() {
            return Ok(());
        }
        self.context.set_stroke_style_str(TARGET_COLOUR);
        // Two pixels at 768 wide, so the rings stay visible on a canvas shown
        // at half size.
        self.context.set_line_width((width / 384.0).max(1.5));
        self.context.begin_path();
        for target in &self.targets {
            // Wire positions put (0, 0) at the centre of the top-left pixel;
            // the canvas puts it at the pixel's corner.
            let (x, y) = (target.x_px + 0.5, target.y_px + 0.5);
            let radius = (f64::from(target.pixel_count) / std::f64::consts::PI)
                .sqrt()
                .max(2.0)
                + 3.0;
            self.context.move_to(x + radius, y);
            self.context.arc(x, y, radius, 0.0, std::f64::consts::TAU)?;
        }
        self.context.stroke();
        Ok(())
    }

    /// Sizes the overlay canvas as it is shown (device pixels, at most the
    /// image's size; the image's size while it is not laid out).
    fn fit_overlay(&mut self) {
        let (width, height) = self.image_size_px;
        let ratio = web_sys::window().map_or(1.0, |w| w.device_pixel_ratio().max(1.0));
        let shown = f64::from(self.canvas.client_width()) * ratio;
        let wanted = if shown >= 1.0 {
            (shown.round() as u32).min(width)
        } else {
            width
        }
        .max(1);
        let wanted_height = ((f64::from(wanted) * f64::from(height) / f64::from(width.max(1)))
            .round() as u32)
            .max(1);
        if (self.canvas.width(), self.canvas.height()) != (wanted, wanted_height) {
            self.canvas.set_width(wanted);
            self.canvas.set_height(wanted_height);
            self.stale = true;
        }
    }

    /// Paints the image layer, or hands the image to the paint worker when
    /// it is free.
    fn paint_image(&mut self) -> Result<(), JsValue> {
        match &mut self.image_layer {
            ImageLayer::Worker(painter) => {
                if painter.is_busy() {
                    return Ok(());
                }
                painter.queue(self.index, &self.background)?;
                // A bitmap is transferred: the worker closes it.
                if matches!(self.background, Background::Preview(_)) {
                    self.background = Background::Nothing;
                }
            }
            ImageLayer::Page {
                canvas,
                context,
                rgba,
            } => {
                let (width, height) = (f64::from(canvas.width()), f64::from(canvas.height()));
                match &self.background {
                    Background::Nothing => {
                        context.set_fill_style_str("#000");
                        context.fill_rect(0.0, 0.0, width, height);
                    }
                    Background::Pixels(image) => {
                        if canvas.width() != image.width() || canvas.height() != image.height() {
                            canvas.set_width(image.width());
                            canvas.set_height(image.height());
                        }
                        rgba.clear();
                        rgba.reserve(image.pixels().len() * 4);
                        for &grey in image.pixels() {
                            rgba.extend_from_slice(&[grey, grey, grey, u8::MAX]);
                        }
                        let data = ImageData::new_with_u8_clamped_array_and_sh(
                            Clamped(rgba),
                            image.width(),
                            image.height(),
                        )?;
                        context.put_image_data(&data, 0.0, 0.0)?;
                    }
                    Background::Preview(bitmap) => context
                        .draw_image_with_image_bitmap_and_dw_and_dh(
                            bitmap, 0.0, 0.0, width, height,
                        )?,
                }
            }
        }
        self.image_stale = false;
        Ok(())
    }

    /// Strokes a polyline of pixel positions (closed if `closed`) in the
    /// current style.
    fn stroke_polyline(&self, points: &[[f64; 2]], closed: bool) {
        self.context.begin_path();
        for (k, [x, y]) in points.iter().enumerate() {
            // Pixel centres to the canvas's pixel corners.
            let (x, y) = (x + 0.5, y + 0.5);
            if k == 0 {
                self.context.move_to(x, y);
            } else {
                self.context.line_to(x, y);
            }
        }
        if closed {
            self.context.close_path();
        }
        self.context.stroke();
    }

    /// Reprojected points, epipolar curves, outline, sketch and the hovered
    /// target.
    fn paint_overlays(&self, width: f64) -> Result<(), JsValue> {
        let line_width = (width / 384.0).max(1.5);
        self.context.set_line_width(line_width);
        for (curve, colour) in &self.epipolar {
            self.context.set_stroke_style_str(colour);
            self.stroke_polyline(curve, false);
        }
        if !self.outline.is_empty() {
            self.context.set_stroke_style_str(OUTLINE_COLOUR);
            self.stroke_polyline(&self.outline, true);
        }
        if !self.model_outline.is_empty() {
            self.context.set_stroke_style_str(MODEL_OUTLINE_COLOUR);
            self.stroke_polyline(&self.model_outline, true);
        }
        if !self.sketch.is_empty() {
            self.context.set_stroke_style_str(SKETCH_COLOUR);
            self.stroke_polyline(&self.sketch, false);
        }
        if !self.reprojected.is_empty() {
            self.context.set_stroke_style_str(REPROJECTED_COLOUR);
            self.context.begin_path();
            let arm = 3.0 * line_width;
            for [x, y] in &self.reprojected {
                let (x, y) = (x + 0.5, y + 0.5);
                self.context.move_to(x - arm, y);
                self.context.line_to(x + arm, y);
                self.context.move_to(x, y - arm);
                self.context.line_to(x, y + arm);
            }
            self.context.stroke();
        }
        if let Some([x, y]) = self.hovered {
            self.context.set_stroke_style_str(HOVER_COLOUR);
            self.context.begin_path();
            self.context.arc(
                x + 0.5,
                y + 0.5,
                9.0 * line_width / 2.0,
                0.0,
                std::f64::consts::TAU,
            )?;
            self.context.stroke();
        }
        Ok(())
    }
}
