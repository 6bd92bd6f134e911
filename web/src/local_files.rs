//! Local files opened in the page: image sequences or videos, one per
//! camera, decoded by the browser itself, with the capture's calibration and
//! frame rate when they come along.
//!
//! **Naming.** A file's camera is its folder (a capture directory opened as
//! a folder: `cam1/000000.png`), or without one the name before its last
//! number (`cam1_000000.png`, `left-0001.jpg`); its frame is that last
//! number. Cameras are taken in natural order (`cam2` before `cam10`); a
//! set is a frame number every camera has (the others are counted and left
//! out). `rig.json` (any bodycap calibration file) gives the cameras;
//! `capture.json` the frame rate. Without a calibration the page's own
//! (from **1 ·** or **1b ·**) is used, when it has as many cameras.
//!
//! **Videos** (`webm`, `mp4`, …): one per camera, the camera named by the
//! file's stem (`cam1.webm`), frames at the frame rate of `capture.json`
//! or of the page's field (25 by default), frame `k` read at `(k + ½)/fps`
//! seconds — the middle of its display interval, so rounding of the
//! timestamps cannot land on a neighbour. The sets are as many as the
//! shortest video has frames.
//!
//! **Decoding.** Each image is decoded by `createImageBitmap` (a video
//! frame by the `<video>` element, seeked to it), drawn on a scratch canvas
//! and read back; colour becomes grey by its luma (Rec. 601 weights).

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::{Rc, Weak};

use solver::GrayImage;
use solver::camera::Camera;
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::JsFuture;
use web_sys::{
    CanvasRenderingContext2d, Document, File, HtmlCanvasElement, HtmlElement, HtmlInputElement,
    HtmlVideoElement, Window,
};

use crate::dom::element;
use crate::worker_protocol::CalibrationSource;
use crate::workflow::HasWorkflow;

/// What the local-file controls need of the page (the app has it), so that
/// this panel does not import the app.
pub trait LocalFilesHost: HasWorkflow {
    /// The page's window and document.
    fn window_and_document(&self) -> (Window, Document);
    /// Shows opened local files in the views with their first set; a
    /// summary of them.
    fn open_local(&mut self, sequence: Rc<LocalSequence>, first: &[GrayImage]) -> String;
    /// The opened local files, their cameras and whose calibration those
    /// are (`None`: nominal).
    fn local_files(&self) -> Option<(Rc<LocalSequence>, Vec<Camera>, Option<&'static str>)>;
    /// Shows one set of the local files in the views.
    fn show_local_set(&mut self, images: &[GrayImage]);
    /// Closes the local files: the views go back to what they showed.
    fn close_local(&mut self);
}

/// Image file extensions the page decodes (the browser's own formats).
const IMAGE_EXTENSIONS: [&str; 7] = ["png", "jpg", "jpeg", "bmp", "webp", "gif", "avif"];
/// Video file extensions (what the browser plays: `WebM` and `MP4` above all).
const VIDEO_EXTENSIONS: [&str; 6] = ["webm", "mp4", "m4v", "mkv", "mov", "ogv"];

/// Frame rate assumed when no `capture.json` says otherwise, frames/s.
pub const DEFAULT_FRAME_RATE_HZ: f64 = 25.0;

/// An opened image sequence.
pub struct LocalSequence {
    /// Camera names (their folder or file prefix), in camera order.
    pub camera_names: Vec<String>,
    /// Where the sets' images come from.
    frames: Frames,
    /// Frame numbers of the sets.
    pub frame_numbers: Vec<u64>,
    /// The cameras of a calibration file among the files, if any.
    pub rig: Option<Vec<Camera>>,
    /// Frame rate, frames per second.
    pub frame_rate_hz: f64,
    /// Frames left out because some camera lacks them.
    pub incomplete_frames: usize,
    /// Files not understood (neither image nor calibration nor capture).
    pub ignored: Vec<String>,
}

/// Where a sequence's images come from.
enum Frames {
    /// Per set, per camera, its image file.
    Images(Vec<Vec<File>>),
    /// Per camera, its video, loaded, and the frames every video has.
    Videos(Vec<HtmlVideoElement>, usize),
}

impl LocalSequence {
    /// Number of sets.
    #[must_use]
    pub fn len(&self) -> usize {
        match &self.frames {
            Frames::Images(sets) => sets.len(),
            Frames::Videos(_, frames) => *frames,
        }
    }

    /// Whether there is no set.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Decodes set `index` (one image per camera).
    ///
    /// # Errors
    /// No such set, or a file the browser cannot decode.
    pub async fn decode_set(
        &self,
        window: &Window,
        document: &Document,
        index: usize,
    ) -> Result<Vec<GrayImage>, String> {
        match &self.frames {
            Frames::Images(sets) => {
                let files = sets
                    .get(index)
                    .ok_or_else(|| format!("no set {index}: there are {}", sets.len()))?;
                let mut images = Vec::with_capacity(files.len());
                for file in files {
                    images.push(decode(window, document, file).await?);
                }
                Ok(images)
            }
            Frames::Videos(videos, frames) => {
                if index >= *frames {
                    return Err(format!("no set {index}: the videos have {frames} frames"));
                }
                let time_s = (index as f64 + 0.5) / self.frame_rate_hz;
                let mut images = Vec::with_capacity(videos.len());
                for video in videos {
                    images.push(video_frame(document, video, time_s).await?);
                }
                Ok(images)
            }
        }
    }
}

/// Resolves when `target` fires `name`, fails when it fires `error`.
async fn next_event(target: &web_sys::EventTarget, name: &str) -> Result<(), String> {
    let promise = js_sys::Promise::new(&mut |resolve, reject| {
        let options = web_sys::AddEventListenerOptions::new();
        options.set_once(true);
        let _ = target.add_event_listener_with_callback_and_add_event_listener_options(
            name, &resolve, &options,
        );
        let _ = target.add_event_listener_with_callback_and_add_event_listener_options(
            "error", &reject, &options,
        );
    });
    JsFuture::from(promise)
        .await
        .map(|_| ())
        .map_err(|_| format!("the browser failed waiting for {name}"))
}

/// A video file loaded far enough to seek in: its element, and its length
/// in frames at `frame_rate_hz`.
async fn load_video(
    document: &Document,
    file: &File,
    frame_rate_hz: f64,
) -> Result<(HtmlVideoElement, usize), String> {
    let fail = |why: String| format!("{}: {why}", file.name());
    let video: HtmlVideoElement = document
        .create_element("video")
        .map_err(|e| fail(format!("no video element: {e:?}")))?
        .unchecked_into();
    video.set_muted(true);
    video.set_preload("auto");
    let url = web_sys::Url::create_object_url_with_blob(file)
        .map_err(|e| fail(format!("no object URL: {e:?}")))?;
    let loaded = next_event(&video, "loadeddata");
    video.set_src(&url);
    loaded.await.map_err(fail)?;
    let duration_s = video.duration();
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(fail(format!(
            "its duration is {duration_s} s: a video the browser cannot seek in"
        )));
    }
    // The duration ends with the last frame's display interval.
    Ok((video, (duration_s * frame_rate_hz).round() as usize))
}

/// The video's frame at `time_s`, grey.
async fn video_frame(
    document: &Document,
    video: &HtmlVideoElement,
    time_s: f64,
) -> Result<GrayImage, String> {
    let seeked = next_event(video, "seeked");
    video.set_current_time(time_s);
    seeked.await?;
    let (width, height) = (video.video_width(), video.video_height());
    let context = scratch_context(document, width, height)?;
    context
        .draw_image_with_html_video_element(video, 0.0, 0.0)
        .map_err(|e| format!("cannot draw the video frame: {e:?}"))?;
    grey_of(&context, width, height)
}

/// A file's path as opened: its path within an opened folder, else its
/// name.
fn path_of(file: &File) -> String {
    let relative = js_sys::Reflect::get(file, &JsValue::from_str("webkitRelativePath"))
        .ok()
        .and_then(|v| v.as_string())
        .unwrap_or_default();
    if relative.is_empty() {
        file.name()
    } else {
        relative
    }
}

/// An image path's camera key and frame number (see the module doc).
fn camera_and_frame(path: &str) -> Option<(String, u64)> {
    let (folder, name) = match path.rsplit_once('/') {
        Some((folder, name)) => (Some(folder), name),
        None => (None, path),
    };
    let (stem, extension) = name.rsplit_once('.')?;
    if !IMAGE_EXTENSIONS.contains(&extension.to_ascii_lowercase().as_str()) {
        return None;
    }
    // The last run of digits in the stem.
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .char_indices()
        .rev()
        .find(|(_, c)| !c.is_ascii_digit())
        .map_or(0, |(k, c)| k + c.len_utf8());
    let frame = stem[start..end].parse().ok()?;
    let camera = match folder {
        // Within an opened capture folder: the camera's own folder.
        Some(folder) => folder.rsplit('/').next().unwrap_or(folder).to_owned(),
        None => stem[..start].to_owned(),
    };
    Some((camera, frame))
}

/// `a` before `b` with runs of digits compared as numbers (`cam2` before
/// `cam10`).
fn natural_order(a: &str, b: &str) -> std::cmp::Ordering {
    fn chunks(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let bytes = s.as_bytes();
        for k in 1..=bytes.len() {
            if k == bytes.len() || bytes[k].is_ascii_digit() != bytes[start].is_ascii_digit() {
                out.push((bytes[start].is_ascii_digit(), &s[start..k]));
                start = k;
            }
        }
        out
    }
    for ((a_digits, a), (b_digits, b)) in chunks(a).into_iter().zip(chunks(b)) {
        let order = if a_digits && b_digits {
            a.len().cmp(&b.len()).then_with(|| a.cmp(b))
        } else {
            a.cmp(b)
        };
        if order.is_ne() {
            return order;
        }
    }
    a.len().cmp(&b.len())
}

/// A video path's camera: its file stem.
fn video_camera(path: &str) -> Option<String> {
    let name = path.rsplit('/').next()?;
    let (stem, extension) = name.rsplit_once('.')?;
    VIDEO_EXTENSIONS
        .contains(&extension.to_ascii_lowercase().as_str())
        .then(|| stem.to_owned())
}

/// A calibration of as many cameras as `names`, or what is wrong.
fn check_camera_count<'a>(
    rig: Option<&Vec<Camera>>,
    names: impl Iterator<Item = &'a str>,
) -> Result<(), String> {
    let names: Vec<&str> = names.collect();
    match rig {
        Some(rig) if rig.len() != names.len() => Err(format!(
            "the calibration has {} cameras, the files {} ({})",
            rig.len(),
            names.len(),
            names.join(", ")
        )),
        _ => Ok(()),
    }
}

/// The sequence of one video per camera.
async fn open_videos(
    mut videos: Vec<(String, File)>,
    rig: Option<Vec<Camera>>,
    frame_rate_hz: f64,
    ignored: Vec<String>,
) -> Result<LocalSequence, String> {
    videos.sort_by(|a, b| natural_order(&a.0, &b.0));
    check_camera_count(rig.as_ref(), videos.iter().map(|(name, _)| name.as_str()))?;
    let document = web_sys::window()
        .and_then(|w| w.document())
        .ok_or("no document")?;
    let mut elements = Vec::with_capacity(videos.len());
    let mut frames = usize::MAX;
    for (_, file) in &videos {
        let (video, count) = load_video(&document, file, frame_rate_hz).await?;
        frames = frames.min(count);
        elements.push(video);
    }
    if frames == 0 || frames == usize::MAX {
        return Err("the videos hold no frame".into());
    }
    Ok(LocalSequence {
        camera_names: videos.into_iter().map(|(name, _)| name).collect(),
        frames: Frames::Videos(elements, frames),
        frame_numbers: (0..frames as u64).collect(),
        rig,
        frame_rate_hz,
        incomplete_frames: 0,
        ignored,
    })
}

/// Reads a file's text.
async fn text_of(file: &File) -> Result<String, String> {
    JsFuture::from(file.text())
        .await
        .map_err(|e| format!("{}: {e:?}", file.name()))?
        .as_string()
        .ok_or_else(|| format!("{}: not text", file.name()))
}

/// What a JSON file among the opened ones is.
enum JsonFile {
    /// `capture.json`, with its frame rate, frames/s.
    Capture(f64),
    /// A calibration's cameras.
    Calibration(Vec<Camera>),
    /// Something else (`truth.json`, say).
    Other,
}

/// The fields that tell the JSON files apart.
#[derive(serde::Deserialize)]
struct JsonKind {
    format: Option<String>,
    cameras: Option<serde::de::IgnoredAny>,
}

/// Reads the JSON file at `path`, of text `text`: a capture header
/// ([`solver::formats::capture`]), a calibration ([`solver::rig`]), or
/// something else.
fn read_json(path: &str, text: &str) -> Result<JsonFile, String> {
    let kind: JsonKind =
        serde_json::from_str(text).map_err(|e| format!("{path}: not JSON: {e}"))?;
    Ok(match kind.format.as_deref() {
        Some(solver::formats::capture::FORMAT) => JsonFile::Capture(
            solver::formats::capture::CaptureHeader::parse(text)
                .map_err(|e| format!("{path}: {e}"))?
                .frame_rate_hz,
        ),
        _ if kind.cameras.is_some() && !path.ends_with("truth.json") => JsonFile::Calibration(
            solver::rig::Rig::from_json(text)
                .map_err(|e| format!("{path}: not a calibration: {e}"))?
                .cameras,
        ),
        _ => JsonFile::Other,
    })
}

/// Groups `files` into a sequence (see the module doc), reading the
/// calibration and capture files among them; videos without a
/// `capture.json` are read at `default_rate_hz`.
///
/// # Errors
/// No image files, a calibration file that does not parse, or a
/// calibration with another camera count than the images.
pub async fn open(files: Vec<File>, default_rate_hz: f64) -> Result<LocalSequence, String> {
    let mut by_camera: BTreeMap<String, BTreeMap<u64, File>> = BTreeMap::new();
    let mut rig = None;
    let mut frame_rate_hz = None;
    let mut ignored = Vec::new();
    let mut videos: Vec<(String, File)> = Vec::new();
    for file in files {
        let path = path_of(&file);
        if let Some((camera, frame)) = camera_and_frame(&path) {
            by_camera.entry(camera).or_default().insert(frame, file);
            continue;
        }
        if let Some(camera) = video_camera(&path) {
            videos.push((camera, file));
            continue;
        }
        if !path.to_ascii_lowercase().ends_with(".json") {
            ignored.push(path);
            continue;
        }
        match read_json(&path, &text_of(&file).await?)? {
            JsonFile::Capture(rate) => frame_rate_hz = Some(rate),
            JsonFile::Calibration(cameras) => rig = Some(cameras),
            JsonFile::Other => ignored.push(path),
        }
    }
    if !videos.is_empty() {
        if !by_camera.is_empty() {
            return Err("open image sequences or videos, not both at once".into());
        }
        return open_videos(
            videos,
            rig,
            frame_rate_hz.unwrap_or(default_rate_hz),
            ignored,
        )
        .await;
    }
    let frame_rate_hz = frame_rate_hz.unwrap_or(DEFAULT_FRAME_RATE_HZ);
    if by_camera.is_empty() {
        return Err(format!(
            "no image or video files among those opened (extensions {}, {}); ignored: {}",
            IMAGE_EXTENSIONS.join(", "),
            VIDEO_EXTENSIONS.join(", "),
            ignored.join(", ")
        ));
    }
    let mut cameras: Vec<(String, BTreeMap<u64, File>)> = by_camera.into_iter().collect();
    cameras.sort_by(|a, b| natural_order(&a.0, &b.0));
    check_camera_count(rig.as_ref(), cameras.iter().map(|(name, _)| name.as_str()))?;
    let all_frames: std::collections::BTreeSet<u64> = cameras
        .iter()
        .flat_map(|(_, frames)| frames.keys().copied())
        .collect();
    let mut sets = Vec::new();
    let mut frame_numbers = Vec::new();
    let mut incomplete_frames = 0;
    for frame in all_frames {
        let files: Option<Vec<File>> = cameras
            .iter()
            .map(|(_, frames)| frames.get(&frame).cloned())
            .collect();
        match files {
            Some(files) => {
                sets.push(files);
                frame_numbers.push(frame);
            }
            None => incomplete_frames += 1,
        }
    }
    if sets.is_empty() {
        return Err(format!(
            "no frame that every camera ({}) has",
            cameras.len()
        ));
    }
    Ok(LocalSequence {
        camera_names: cameras.into_iter().map(|(name, _)| name).collect(),
        frames: Frames::Images(sets),
        frame_numbers,
        rig,
        frame_rate_hz,
        incomplete_frames,
        ignored,
    })
}

/// A 2-D context on a scratch canvas of `width` × `height`, read back often.
fn scratch_context(
    document: &Document,
    width: u32,
    height: u32,
) -> Result<CanvasRenderingContext2d, String> {
    let canvas: HtmlCanvasElement = document
        .create_element("canvas")
        .map_err(|e| format!("no canvas: {e:?}"))?
        .unchecked_into();
    canvas.set_width(width);
    canvas.set_height(height);
    let options = js_sys::Object::new();
    let _ = js_sys::Reflect::set(&options, &"willReadFrequently".into(), &JsValue::TRUE);
    Ok(canvas
        .get_context_with_context_options("2d", &options)
        .map_err(|e| format!("no 2-D context: {e:?}"))?
        .ok_or("no 2-D context")?
        .unchecked_into())
}

/// What `context` holds, as grey (Rec. 601 luma).
fn grey_of(
    context: &CanvasRenderingContext2d,
    width: u32,
    height: u32,
) -> Result<GrayImage, String> {
    let rgba = context
        .get_image_data(0.0, 0.0, f64::from(width), f64::from(height))
        .map_err(|e| format!("cannot read the canvas back: {e:?}"))?
        .data();
    let grey = rgba
        .chunks_exact(4)
        .map(|p| {
            let luma = 299 * u32::from(p[0]) + 587 * u32::from(p[1]) + 114 * u32::from(p[2]);
            ((luma + 500) / 1000) as u8
        })
        .collect();
    GrayImage::from_pixels(width, height, grey).map_err(|e| e.to_string())
}

/// Decodes one image file to grey.
///
/// # Errors
/// A file the browser cannot decode, or no 2-D canvas.
pub async fn decode(
    window: &Window,
    document: &Document,
    file: &File,
) -> Result<GrayImage, String> {
    let fail = |what: &str, error: JsValue| format!("{}: {what}: {error:?}", file.name());
    let promise = window
        .create_image_bitmap_with_blob(file)
        .map_err(|e| fail("cannot decode", e))?;
    let bitmap: web_sys::ImageBitmap = JsFuture::from(promise)
        .await
        .map_err(|e| fail("cannot decode", e))?
        .unchecked_into();
    let (width, height) = (bitmap.width(), bitmap.height());
    let context =
        scratch_context(document, width, height).map_err(|e| format!("{}: {e}", file.name()))?;
    context
        .draw_image_with_image_bitmap(&bitmap, 0.0, 0.0)
        .map_err(|e| fail("cannot draw", e))?;
    bitmap.close();
    grey_of(&context, width, height).map_err(|e| format!("{}: {e}", file.name()))
}

/// What a button's click asks of the local files (`None`: a bad setting).
type PurposeOfClick = Box<dyn Fn() -> Option<Purpose>>;

/// What a run over the local files does with them.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Purpose {
    /// Calibrate from the bar in them (its length, metres).
    Calibrate(f64),
    /// Reconstruct, track and fit.
    Motion,
}

/// Wires the local-file controls: the file and folder pickers, the two
/// runs over the opened files, and closing them.
pub fn install<H: LocalFilesHost + 'static>(
    app: &Rc<RefCell<H>>,
    document: &Document,
) -> Result<(), JsValue> {
    let summary: HtmlElement = element(document, "local-files")?;
    for id in ["open-files", "open-folder"] {
        let input: HtmlInputElement = element(document, id)?;
        let weak = Rc::downgrade(app);
        let shown = summary.clone();
        let picker = input.clone();
        let on_change = Closure::<dyn FnMut()>::new(move || {
            let files = picked(&picker);
            if files.is_empty() {
                return;
            }
            let (weak, shown) = (weak.clone(), shown.clone());
            wasm_bindgen_futures::spawn_local(async move {
                if let Err(error) = open_in_page(&weak, files, &shown).await {
                    shown.set_text_content(Some(&format!("local files: {error}")));
                    let _ = shown.set_attribute("data-state", "error");
                }
            });
        });
        input.add_event_listener_with_callback("change", on_change.as_ref().unchecked_ref())?;
        // The listeners live as long as the page.
        on_change.forget();
    }
    let bar_length: HtmlInputElement = element(document, "bar-length-m")?;
    let runs: [(&str, PurposeOfClick); 2] = [
        (
            "local-calibrate",
            Box::new(move || {
                let length = bar_length.value_as_number();
                (length.is_finite() && length > 0.0).then_some(Purpose::Calibrate(length))
            }),
        ),
        ("local-fit", Box::new(|| Some(Purpose::Motion))),
    ];
    for (id, purpose) in runs {
        let button: HtmlElement = element(document, id)?;
        let weak = Rc::downgrade(app);
        let on_click = Closure::<dyn FnMut()>::new(move || {
            let Some(purpose) = purpose() else {
                fail(&weak, "the bar length must be a positive number of metres");
                return;
            };
            let weak = weak.clone();
            wasm_bindgen_futures::spawn_local(async move {
                if let Err(error) = run(&weak, purpose).await {
                    fail(&weak, &error);
                }
            });
        });
        button.add_event_listener_with_callback("click", on_click.as_ref().unchecked_ref())?;
        on_click.forget();
    }
    install_wand_files(app, document)?;
    let close: HtmlElement = element(document, "close-files")?;
    let weak = Rc::downgrade(app);
    let shown = summary;
    let on_close = Closure::<dyn FnMut()>::new(move || {
        if let Some(app) = weak.upgrade() {
            app.borrow_mut().close_local();
            shown.set_text_content(Some(""));
            let _ = shown.set_attribute("data-sets", "0");
            let _ = shown.set_attribute("data-state", "closed");
        }
    });
    close.add_event_listener_with_callback("click", on_close.as_ref().unchecked_ref())?;
    on_close.forget();
    Ok(())
}

/// The files picked in a file input.
fn picked(input: &HtmlInputElement) -> Vec<File> {
    input
        .files()
        .map(|list| (0..list.length()).filter_map(|k| list.get(k)).collect())
        .unwrap_or_default()
}

/// Wires the wand-file picker: the picked texts (wand points, and where
/// given background points and a camera profile) go to the worker's
/// `calibrate_wand` with the image size and bar length beside it.
fn install_wand_files<H: LocalFilesHost + 'static>(
    app: &Rc<RefCell<H>>,
    document: &Document,
) -> Result<(), JsValue> {
    let input: HtmlInputElement = element(document, "wand-files")?;
    let size: HtmlInputElement = element(document, "wand-image-size")?;
    let bar_length: HtmlInputElement = element(document, "bar-length-m")?;
    let weak = Rc::downgrade(app);
    let picker = input.clone();
    let on_change = Closure::<dyn FnMut()>::new(move || {
        let files = picked(&picker);
        if files.is_empty() {
            return;
        }
        let length = bar_length.value_as_number();
        if !(length.is_finite() && length > 0.0) {
            fail(&weak, "the bar length must be a positive number of metres");
            return;
        }
        let (weak, image_size) = (weak.clone(), size.value());
        wasm_bindgen_futures::spawn_local(async move {
            let mut texts = Vec::with_capacity(files.len());
            for file in &files {
                match text_of(file).await {
                    Ok(text) => texts.push(text),
                    Err(error) => {
                        fail(&weak, &format!("wand files: {error}"));
                        return;
                    }
                }
            }
            let Some(app) = weak.upgrade() else {
                return;
            };
            let mut app = app.borrow_mut();
            if let Some(workflow) = app.workflow_mut() {
                workflow.calibrate_wand(&texts, &image_size, length);
            }
        });
    });
    input.add_event_listener_with_callback("change", on_change.as_ref().unchecked_ref())?;
    // The listener lives as long as the page.
    on_change.forget();
    Ok(())
}

/// Shows `text` as the workflow's failure.
fn fail<H: LocalFilesHost>(app: &Weak<RefCell<H>>, text: &str) {
    if let Some(app) = app.upgrade()
        && let Some(workflow) = app.borrow_mut().workflow_mut()
    {
        workflow.fail(text);
    }
}

/// Groups the picked files, decodes their first set and shows them.
async fn open_in_page<H: LocalFilesHost>(
    app: &Weak<RefCell<H>>,
    files: Vec<File>,
    summary: &HtmlElement,
) -> Result<(), String> {
    let app_rc = app.upgrade().ok_or("the page is gone")?;
    let (window, document) = app_rc.borrow().window_and_document();
    summary.set_text_content(Some(&format!(
        "local files: reading {} files…",
        files.len()
    )));
    let rate: HtmlInputElement = element(&document, "local-fps").map_err(|e| format!("{e:?}"))?;
    let default_rate_hz = Some(rate.value_as_number())
        .filter(|r| r.is_finite() && *r > 0.0)
        .unwrap_or(DEFAULT_FRAME_RATE_HZ);
    let sequence = Rc::new(open(files, default_rate_hz).await?);
    let first = sequence.decode_set(&window, &document, 0).await?;
    let sizes: Vec<(u32, u32)> = first.iter().map(|i| (i.width(), i.height())).collect();
    let text = app_rc.borrow_mut().open_local(Rc::clone(&sequence), &first);
    summary.set_text_content(Some(&text));
    let _ = summary.set_attribute("data-sets", &sequence.len().to_string());
    let _ = summary.set_attribute("data-cameras", &sizes.len().to_string());
    let _ = summary.set_attribute("data-state", "open");
    Ok(())
}

/// Passes every set of the opened files to the worker — decoded one by
/// one, each shown as it goes — for a calibration or the motion step.
async fn run<H: LocalFilesHost>(app: &Weak<RefCell<H>>, purpose: Purpose) -> Result<(), String> {
    let app_rc = app.upgrade().ok_or("the page is gone")?;
    let (window, document) = app_rc.borrow().window_and_document();
    let (sequence, cameras, calibration) = app_rc
        .borrow()
        .local_files()
        .ok_or("no local files open: open image files or a capture folder first")?;
    {
        let mut app = app_rc.borrow_mut();
        let workflow = app
            .workflow_mut()
            .ok_or("the solver's worker is not running")?;
        match purpose {
            Purpose::Calibrate(length) => {
                workflow.begin_stream_calibration(
                    &cameras,
                    length,
                    CalibrationSource::Files,
                    calibration.is_some(),
                );
            }
            Purpose::Motion => {
                let label = calibration.ok_or(
                    "the files have no calibration: open rig.json with them, or calibrate \
                     first (1 ·, 1b · or Calibrate from files)",
                )?;
                workflow.begin_stream(&cameras, sequence.frame_rate_hz, label);
            }
        }
    }
    let total = sequence.len();
    for k in 0..total {
        let images = sequence.decode_set(&window, &document, k).await?;
        if let Some((w, h)) = images
            .iter()
            .zip(&cameras)
            .find(|(i, c)| (i.width(), i.height()) != (c.width_px, c.height_px))
            .map(|(i, _)| (i.width(), i.height()))
        {
            return Err(format!(
                "frame {}: an image of {w}×{h} px among cameras of another size",
                sequence.frame_numbers[k]
            ));
        }
        let mut app = app_rc.borrow_mut();
        app.show_local_set(&images);
        let workflow = app
            .workflow_mut()
            .ok_or("the solver's worker is not running")?;
        workflow.stream_set(&images.iter().collect::<Vec<_>>());
        workflow.show_progress("passing the files' sets to the solver", k + 1, total);
    }
    let mut app = app_rc.borrow_mut();
    if let Some(workflow) = app.workflow_mut() {
        workflow.end_stream();
    }
    Ok(())
}
