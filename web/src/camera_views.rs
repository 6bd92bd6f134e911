//! One 2-D canvas per camera, showing its latest image.

use solver::GrayImage;
use wasm_bindgen::{Clamped, JsCast as _, JsValue};
use web_sys::{CanvasRenderingContext2d, Document, HtmlCanvasElement, HtmlElement, ImageData};

/// The live view of one camera.
pub struct CameraView {
    canvas: HtmlCanvasElement,
    context: CanvasRenderingContext2d,
    rgba: Vec<u8>,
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
        })
    }

    /// Paints `image`, resizing the canvas if the image size changed.
    pub fn paint(&mut self, image: &GrayImage) -> Result<(), JsValue> {
        if self.canvas.width() != image.width() || self.canvas.height() != image.height() {
            self.canvas.set_width(image.width());
            self.canvas.set_height(image.height());
        }
        self.rgba.clear();
        self.rgba.reserve(image.pixels().len() * 4);
        for &grey in image.pixels() {
            self.rgba.extend_from_slice(&[grey, grey, grey, u8::MAX]);
        }
        let data = ImageData::new_with_u8_clamped_array_and_sh(
            Clamped(&self.rgba),
            image.width(),
            image.height(),
        )?;
        self.context.put_image_data(&data, 0.0, 0.0)
    }
}
