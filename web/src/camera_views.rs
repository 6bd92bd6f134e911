//! One 2-D canvas per camera: its latest image — full grey pixels, or a JPEG
//! preview the browser decoded, drawn at the camera's size — and over it the
//! targets the bridge detected.

use solver::GrayImage;
use solver::wire::WireTarget;
use wasm_bindgen::{Clamped, JsCast as _, JsValue};
use web_sys::{
    CanvasRenderingContext2d, Document, HtmlCanvasElement, HtmlElement, ImageBitmap, ImageData,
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
/// Colour of the hovered target's ring.
const HOVER_COLOUR: &str = "#ffffff";

/// What the canvas shows under the targets.
enum Background {
    Nothing,
    /// Full grey pixels, as RGBA in [`CameraView::rgba`] (an `ImageData` is
    /// made at each paint: one kept would view wasm memory, which moves when
    /// it grows).
    Pixels {
        /// Image width, pixels.
        width_px: u32,
        /// Image height, pixels.
        height_px: u32,
    },
    /// A decoded preview, scaled up to the canvas.
    Preview(ImageBitmap),
}

/// The live view of one camera.
pub struct CameraView {
    canvas: HtmlCanvasElement,
    context: CanvasRenderingContext2d,
    rgba: Vec<u8>,
    background: Background,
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
    /// Whether the canvas is behind what it should show.
    stale: bool,
}

impl CameraView {
    /// Adds a captioned canvas for camera `index` named `name` to `container`.
    pub fn create(
        document: &Document,
        container: &HtmlElement,
        index: usize,
        name: &str,
        width_px: u32,
        height_px: u32,
    ) -> Result<Self, JsValue> {
        let figure = document.create_element("figure")?;
        figure.set_class_name("camera");
        let canvas: HtmlCanvasElement = document.create_element("canvas")?.dyn_into()?;
        canvas.set_id(&format!("camera-{index}"));
        canvas.set_width(width_px);
        canvas.set_height(height_px);
        canvas.set_attribute("aria-label", &format!("camera {index} ({name}) live image"))?;
        let caption = document.create_element("figcaption")?;
        caption.set_text_content(Some(&format!("{index}: {name} — {width_px}×{height_px}")));
        figure.append_child(&canvas)?;
        figure.append_child(&caption)?;
        container.append_child(&figure)?;
        let context: CanvasRenderingContext2d = canvas
            .get_context("2d")?
            .ok_or_else(|| JsValue::from_str("the browser gave no 2-D canvas context"))?
            .dyn_into()?;
        Ok(Self {
            canvas,
            context,
            rgba: Vec::new(),
            background: Background::Nothing,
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

    /// Shows `image`, resizing the canvas if the image size changed.
    pub fn set_image(&mut self, image: &GrayImage) -> Result<(), JsValue> {
        if self.canvas.width() != image.width() || self.canvas.height() != image.height() {
            self.canvas.set_width(image.width());
            self.canvas.set_height(image.height());
        }
        self.rgba.clear();
        self.rgba.reserve(image.pixels().len() * 4);
        for &grey in image.pixels() {
            self.rgba.extend_from_slice(&[grey, grey, grey, u8::MAX]);
        }
        self.background = Background::Pixels {
            width_px: image.width(),
            height_px: image.height(),
        };
        self.stale = true;
        Ok(())
    }

    /// Shows a decoded preview (drawn at the canvas's size).
    pub fn set_preview(&mut self, bitmap: ImageBitmap) {
        if let Background::Preview(old) = &self.background {
            old.close();
        }
        self.background = Background::Preview(bitmap);
        self.stale = true;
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

    /// The canvas pixel under a pointer at CSS offset `(x, y)` in it.
    #[must_use]
    pub fn canvas_px(&self, offset_x: f64, offset_y: f64) -> [f64; 2] {
        let scale_x = f64::from(self.canvas.width()) / f64::from(self.canvas.client_width().max(1));
        let scale_y =
            f64::from(self.canvas.height()) / f64::from(self.canvas.client_height().max(1));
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

    /// Draws the canvas if it is behind.
    pub fn paint(&mut self) -> Result<(), JsValue> {
        if !self.stale {
            return Ok(());
        }
        self.stale = false;
        let (width, height) = (
            f64::from(self.canvas.width()),
            f64::from(self.canvas.height()),
        );
        match &self.background {
            Background::Nothing => {
                self.context.set_fill_style_str("#000");
                self.context.fill_rect(0.0, 0.0, width, height);
            }
            Background::Pixels {
                width_px,
                height_px,
            } => {
                let data = ImageData::new_with_u8_clamped_array_and_sh(
                    Clamped(&self.rgba),
                    *width_px,
                    *height_px,
                )?;
                self.context.put_image_data(&data, 0.0, 0.0)?;
            }
            Background::Preview(bitmap) => self
                .context
                .draw_image_with_image_bitmap_and_dw_and_dh(bitmap, 0.0, 0.0, width, height)?,
        }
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
