//! The solver in a Web Worker, so the page never blocks on the method.
//!
//! `worker.js` loads this same module and calls [`worker_start`]. The page
//! posts a job as a JSON string; the worker runs it ([`solver::workflow`])
//! and posts JSON strings back — `ready` (with the synthetic rig), `progress`,
//! `iteration`, the job's result or `error` — and, while reconstructing,
//! some camera sets to show as an array `["set", meta JSON, pixels…]`.
//!
//! Jobs:
//! - `{"job": "calibrate", "bar_sets": 200}` → `calibrated`: the report text,
//!   the rig as JSON, Anipose TOML and DLT coefficients, per camera RMS and
//!   coverage, the freely triangulated bar lengths and the residuals (for the
//!   plots), the wand score and verdict, the errors against the truth;
//! - `{"job": "motion", "walk_sets": 75, "rig_json": "…", "skin_levels": 2}`
//!   → `fitted`: the BVH, joint-angle CSV, points and trajectories JSON,
//!   angle curves and, for the built-in walk, the angles' errors against
//!   its truth, with its download texts as strings and the 3-D view's parts
//!   (the ellipsoid body, points and trajectories) as typed arrays beside it
//!   (see [`post_fitted_parts`]); then
//!   `skin`: the joint frames per frame and the complete animation model's
//!   skin on the fitted body (`skin_levels` Catmull–Clark levels), as an
//!   object of typed arrays (see [`post_skin`]: the page copies them, it
//!   parses nothing); then a `Uint8Array`: the animated body as glTF binary;
//! - `{"job": "markerless", "frame": 12, "stereo": true, "silhouettes": true,
//!   "markers": false}` → `markerless`: the last fitted body at that frame,
//!   rendered textured, observed by stereo and silhouettes and fitted with
//!   the chosen observation types (see [`markerless_job`]), then its views
//!   as a `set` with the stereo cloud and the outlines;
//! - `{"job": "outline", "camera": 1, "points": [[x, y], …]}` → `outline`:
//!   a sketch on camera 1's markerless view refined to its edges; without
//!   `points`, the fitted body's projected outline refined, in `camera` or
//!   (no `camera`) in every view; the outline replaces the view's in the
//!   frame's observations;
//! - `{"job": "refit"}` → `markerless`: the frame fitted again with its
//!   observations as they now are (outlines sketched or refined included);
//! - `{"job": "refine_skin", "skin_levels": 2}` → `skin_refined`: the
//!   complete model's metaballs refined against the markerless frame's
//!   stereo cloud and the skin built again (see [`markerless`]), then that
//!   skin as a `skin`;
//! - `{"job": "frame_view", "frame": k}` (0-based) → `frame_view`: the
//!   last fitted body's outline projected into every camera at frame `k`,
//!   preceded by that frame's images as a `set` when the motion was the
//!   synthetic walk (see [`frame_view`]);
//! - `{"job": "bench", "walk_sets": 100}` → `bench`: the walk rendered first,
//!   then timed through detect → correspond → intersect → track → fit:
//!   triplets per second, and the poses;
//! - `{"job": "calibrate_wand", "files": ["…", …], "image_size": "2560x1600",
//!   "bar_length_m": 0.29}` → `calibrated` (`"source": "wand files"`): a
//!   wand calibration from easyWand / DLTdv texts (each file told apart by
//!   its content, [`solver::wand_files::kind_of`]: the wand points, and
//!   where given background points and a camera profile, whose intrinsics
//!   are then held and whose sizes stand in for `image_size`), the same
//!   chain and report as the command line's;
//! - `{"job": "stream_begin", "rig_json": "…", "frame_rate_hz": 25}`, then
//!   the sets as arrays `["stream_set", width, height, pixels…]`, then
//!   `{"job": "stream_end", "skin_levels": 2}` → `fitted`: the motion step on sets the page
//!   received from a bridge (live, or a recording it plays), each
//!   reconstructed as it comes (`"cameras_label"` says whose cameras they
//!   are in the report; local files use it too); with `"purpose": "calibrate",
//!   "bar_length_m": 0.5` in `stream_begin` → `calibrated` instead: the bar
//!   detected in each set as it comes, the rig calibrated from them at the
//!   end (world frame: the first camera's), compared with the stream's own
//!   cameras (`against_stream`) unless `"compare": false` (nominal cameras);
//!   `"source"` (`stream`, `files`) is passed on.

use serde_json::{Value, json};
use solver::GrayImage;
use solver::body::BodyModel;
use solver::body::skin::SkinMesh;
use solver::body::untangle::FrameOffsets;
use solver::calibrate::CalibrateConfig;
use solver::camera::Camera;
use solver::formats::points::{PointRecord, PointsFile, PointsFrame};
use solver::formats::trajectories::TrajectoriesFile;
use solver::pipeline::{FramePoints, anonymous_trajectories};
use solver::rig::Rig;
use solver::synth::SyntheticScene;
use solver::synth::walker::AngleErrors;
use solver::workflow::{
    CalibrationBuilder, MotionBuilder, Progress, SyntheticMotion, WorkflowConfig,
    calibrate_synthetic, image_sizes, reconstruct_and_fit, render_walk, walk_angle_errors,
};
mod frame_view;
mod markerless;

use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{DedicatedWorkerGlobalScope, MessageEvent};

/// A fitted motion's body: its shape and one pose per frame.
type FittedBody = (Vec<f64>, Vec<Vec<f64>>);

/// A stream job under way.
enum StreamJob {
    /// The motion step: the builder, the frame interval (seconds) and what
    /// the cameras are (for the report).
    Motion(MotionBuilder, f64, String),
    /// A calibration from the bar in the stream: the builder, the bar's
    /// length (metres), the stream's own cameras when they are a
    /// calibration to compare with, and where the sets come from.
    Calibration(Box<CalibrationBuilder>, f64, Option<Vec<Camera>>, String),
}

thread_local! {
    /// The stream job under way.
    static STREAM: std::cell::RefCell<Option<StreamJob>> =
        const { std::cell::RefCell::new(None) };
    /// The last fitted motion's body: shape and one pose per frame (the
    /// truth of the markerless job's synthetic views).
    static LAST_FIT: std::cell::RefCell<Option<FittedBody>> =
        const { std::cell::RefCell::new(None) };
}

/// One set of a stream job: `["stream_set", width, height, pixels…]`.
fn stream_set(scope: &DedicatedWorkerGlobalScope, array: &js_sys::Array) -> Result<(), String> {
    if array.get(0).as_string().as_deref() != Some("stream_set") {
        return Err("an array message is [\"stream_set\", width, height, pixels…]".into());
    }
    let size = |k: u32| {
        array
            .get(k)
            .as_f64()
            .map(|v| v as u32)
            .ok_or_else(|| format!("stream_set: item {k} is not a size"))
    };
    let (width, height) = (size(1)?, size(2)?);
    let images = (3..array.length())
        .map(|k| {
            let pixels = array
                .get(k)
                .dyn_into::<js_sys::Uint8Array>()
                .map_err(|_| format!("stream_set: item {k} is not pixels"))?
                .to_vec();
            GrayImage::from_pixels(width, height, pixels).map_err(|e| e.to_string())
        })
        .collect::<Result<Vec<_>, String>>()?;
    STREAM.with(|stream| {
        let mut stream = stream.borrow_mut();
        match stream.as_mut().ok_or("stream_set before stream_begin")? {
            StreamJob::Motion(builder, ..) => {
                builder.push(&images).map_err(|e| e.to_string())?;
                post(
                    scope,
                    &json!({"kind": "progress", "stage": "reconstructing the stream's sets",
                            "done": builder.len(), "total": builder.len()}),
                );
            }
            StreamJob::Calibration(builder, ..) => {
                builder.push(&images).map_err(|e| e.to_string())?;
                post(
                    scope,
                    &json!({"kind": "progress",
                            "stage": format!("detecting the bar in the stream's sets ({} usable)", builder.usable()),
                            "done": builder.len(), "total": builder.len()}),
                );
            }
        }
        Ok(())
    })
}

/// Every how many reconstructed sets one is posted for showing.
const SHOW_EVERY_SETS: usize = 3;

/// Starts answering jobs; called by `worker.js` in the worker.
///
/// # Errors
/// When not run in a dedicated worker.
#[wasm_bindgen]
pub fn worker_start() -> Result<(), JsValue> {
    let scope: DedicatedWorkerGlobalScope = js_sys::global().dyn_into()?;
    let poster = scope.clone();
    let on_message = Closure::<dyn FnMut(MessageEvent)>::new(move |event: MessageEvent| {
        let data = event.data();
        let outcome = match (data.as_string(), data.dyn_ref::<js_sys::Array>()) {
            (Some(text), _) => run_job(&poster, &text),
            (None, Some(array)) => stream_set(&poster, array),
            (None, None) => Err("a job is a JSON string".to_owned()),
        };
        if let Err(message) = outcome {
            post(&poster, &json!({"kind": "error", "message": message}));
        }
    });
    scope.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
    // The handler lives as long as the worker.
    on_message.forget();
    let scene = SyntheticScene::new(WorkflowConfig::default().scene);
    post(
        &scope,
        &json!({"kind": "ready", "rig_json": rig_json(scene.cameras())?}),
    );
    Ok(())
}

fn rig_json(cameras: &[Camera]) -> Result<String, JsValue> {
    Rig {
        cameras: cameras.to_vec(),
    }
    .to_json()
    .map_err(|e| JsValue::from_str(&e.to_string()))
}

fn post(scope: &DedicatedWorkerGlobalScope, value: &Value) {
    if let Err(error) = scope.post_message(&JsValue::from_str(&value.to_string())) {
        web_sys::console::warn_1(&error);
    }
}

/// Milliseconds on the worker's clock.
fn now_ms(scope: &DedicatedWorkerGlobalScope) -> f64 {
    scope.performance().map_or(0.0, |p| p.now())
}

/// A progress reporter posting at most every 100 ms (and at each end).
fn progress_poster(scope: &DedicatedWorkerGlobalScope) -> impl FnMut(Progress) + '_ {
    let mut last_ms = f64::NEG_INFINITY;
    move |progress: Progress| {
        let now = now_ms(scope);
        if now - last_ms >= 100.0 || progress.done == progress.total {
            last_ms = now;
            post(
                scope,
                &json!({"kind": "progress", "stage": progress.stage,
                        "done": progress.done, "total": progress.total}),
            );
        }
    }
}

/// Posts each bundle adjustment iteration as `iteration`.
fn iteration_poster(
    scope: &DedicatedWorkerGlobalScope,
) -> impl FnMut(&solver::bundle::IterationReport) + '_ {
    move |step| {
        post(
            scope,
            &json!({"kind": "iteration", "round": step.round, "iteration": step.iteration,
                    "cost": step.cost, "rms_px": step.rms_px}),
        );
    }
}

fn run_job(scope: &DedicatedWorkerGlobalScope, text: &str) -> Result<(), String> {
    let job: Value = serde_json::from_str(text).map_err(|e| format!("a job is JSON: {e}"))?;
    let count = |name: &str, default: usize, max: usize| -> Result<usize, String> {
        match job.get(name) {
            None => Ok(default),
            Some(value) => value
                .as_u64()
                .map(|n| n as usize)
                .filter(|n| (1..=max).contains(n))
                .ok_or_else(|| format!("{name} {value} is not a count from 1 to {max}")),
        }
    };
    match job.get("job").and_then(Value::as_str) {
        Some("calibrate") => {
            let config = WorkflowConfig {
                bar_sets: count("bar_sets", WorkflowConfig::default().bar_sets, 2000)?,
                ..WorkflowConfig::default()
            };
            let result = calibrate_synthetic(
                &config,
                &mut progress_poster(scope),
                &mut iteration_poster(scope),
            )
            .map_err(|e| e.to_string())?;
            post(
                scope,
                &calibrated(
                    &result.calibration,
                    config.scene.bar_length_m,
                    Some(&result.truth_errors),
                )?,
            );
            Ok(())
        }
        Some("motion") => {
            let config = WorkflowConfig {
                walk_sets: count("walk_sets", WorkflowConfig::default().walk_sets, 2000)?,
                ..WorkflowConfig::default()
            };
            let mut scene = SyntheticScene::new(config.scene.clone());
            let (cameras, calibrated) = match job.get("rig_json").and_then(Value::as_str) {
                Some(text) => (
                    Rig::from_json(text)
                        .map_err(|e| format!("rig_json: {e}"))?
                        .cameras,
                    "the calibrated cameras",
                ),
                None => (
                    scene.cameras().to_vec(),
                    "the true cameras: calibrate first to use yours",
                ),
            };
            let mut sets = (0..config.walk_sets as u64).map(|k| scene.render_frame(k));
            let motion = reconstruct_and_fit(
                &config,
                &cameras,
                &mut sets,
                &mut progress_poster(scope),
                &mut |index, images, frame| {
                    if index % SHOW_EVERY_SETS == 0 {
                        post_set(scope, index, images, frame);
                    }
                },
            )
            .map_err(|e| e.to_string())?;
            frame_view::remember(cameras, Some(config.scene.clone()), &motion);
            let truth = walk_angle_errors(&config, &motion.fitted);
            post_fitted(scope, &motion, calibrated, truth, skin_levels(&job));
            Ok(())
        }
        Some("bench") => bench_job(scope, count("walk_sets", 100, 2000)?),
        Some("markerless") => markerless::markerless_job(scope, &job),
        Some("outline") => markerless::outline_job(scope, &job),
        Some("refit") => markerless::refit_job(scope),
        Some("refine_skin") => markerless::refine_skin_job(scope, skin_levels(&job)),
        Some("frame_view") => {
            let frame = job.get("frame").and_then(Value::as_u64).unwrap_or(0);
            frame_view::frame_view_job(scope, usize::try_from(frame).unwrap_or(usize::MAX));
            Ok(())
        }
        Some("calibrate_wand") => calibrate_wand_job(scope, &job),
        Some("stream_begin") => begin_stream_job(&job),
        Some("stream_end") => end_stream_job(scope, skin_levels(&job)),
        other => Err(format!(
            "unknown job {other:?}: calibrate, calibrate_wand, motion, bench, markerless, \
             outline, refit, refine_skin, frame_view, stream_begin or stream_end"
        )),
    }
}

/// Largest wand file text the worker reads, bytes (a wand CSV of 100 000
/// frames of 16 cameras is about 80 MB; far beyond any field recording).
const MAX_WAND_FILE_BYTES: usize = 64 << 20;

/// `calibrate_wand`: a calibration from easyWand / DLTdv files.
fn calibrate_wand_job(scope: &DedicatedWorkerGlobalScope, job: &Value) -> Result<(), String> {
    use solver::wand_files::{self, CsvOrigin, WandFileKind};
    let bar_length_m = job
        .get("bar_length_m")
        .and_then(Value::as_f64)
        .filter(|l| *l > 0.0 && l.is_finite())
        .ok_or("bar_length_m: the bar length must be a positive number of metres")?;
    let files = job
        .get("files")
        .and_then(Value::as_array)
        .ok_or("files: the texts of the wand files")?;
    let (mut wand, mut background, mut profile) = (None, None, None);
    for (k, file) in files.iter().enumerate() {
        let text = file
            .as_str()
            .ok_or_else(|| format!("file {k} is not text"))?;
        if text.len() > MAX_WAND_FILE_BYTES {
            return Err(format!(
                "file {k}: {} bytes, more than a wand file holds",
                text.len()
            ));
        }
        let slot = match wand_files::kind_of(text) {
            WandFileKind::WandPoints => &mut wand,
            WandFileKind::BackgroundPoints => &mut background,
            WandFileKind::Profile => &mut profile,
            WandFileKind::Other => {
                return Err(format!(
                    "file {k} is neither wand points (pt1_cam1_X, …), background points (cam1_X, …) nor a camera profile (camera f w h u0 v0 AR k1 k2 t1 t2 k3)"
                ));
            }
        };
        if slot.replace(text).is_some() {
            return Err(format!("file {k}: two files of the same kind"));
        }
    }
    let wand =
        wand.ok_or("no wand points among the files (a CSV with the header pt1_cam1_X, …)")?;
    let sizes = match job.get("image_size").and_then(Value::as_str).map(str::trim) {
        Some(text) if !text.is_empty() => {
            vec![wand_files::parse_image_size(text).map_err(|e| e.to_string())?]
        }
        _ => Vec::new(),
    };
    let input =
        wand_files::read_wand_input(wand, background, profile, &sizes, CsvOrigin::BottomLeft)
            .map_err(|e| e.to_string())?;
    let known = input.known_interiors.is_some();
    let config = CalibrateConfig {
        bar_length_m,
        known_interiors: input.known_interiors,
        bundle: solver::bundle::BundleConfig {
            free: if known {
                solver::bundle::ParameterGroups::EXTERIOR_ONLY
            } else {
                solver::bundle::ParameterGroups::default()
            },
            ..solver::bundle::BundleConfig::default()
        },
        ..CalibrateConfig::default()
    };
    let calibration =
        solver::calibrate::calibrate(&input.observations, &config, &mut iteration_poster(scope))
            .map_err(|e| format!("wand calibration: {e}"))?;
    let mut message = calibrated(&calibration, bar_length_m, None)?;
    message["source"] = json!("wand files");
    post(scope, &message);
    Ok(())
}

/// `bench`: the walk rendered (not timed), then timed through the method.
fn bench_job(scope: &DedicatedWorkerGlobalScope, walk_sets: usize) -> Result<(), String> {
    let config = WorkflowConfig {
        walk_sets,
        ..WorkflowConfig::default()
    };
    post(
        scope,
        &json!({"kind": "progress", "stage": "rendering the walk (not timed)",
                "done": 0, "total": config.walk_sets}),
    );
    let rendered = render_walk(&config);
    let cameras = SyntheticScene::new(config.scene.clone()).cameras().to_vec();
    let started = now_ms(scope);
    let motion = reconstruct_and_fit(
        &config,
        &cameras,
        &mut rendered.into_iter(),
        &mut |_| {},
        &mut |_, _, _| {},
    )
    .map_err(|e| e.to_string())?;
    let seconds = (now_ms(scope) - started) / 1e3;
    post(
        scope,
        &json!({"kind": "bench", "sets": config.walk_sets, "seconds": seconds,
                "triplets_per_s": config.walk_sets as f64 / seconds,
                "poses": motion.fitted.poses,
                "points": points_json(&motion.points)}),
    );
    Ok(())
}

/// `stream_begin`: a builder for the sets to come, with the stream's rig —
/// the motion step's, or with `"purpose": "calibrate"` a calibration's from
/// the bar in the sets (`bar_length_m`, metres).
fn begin_stream_job(job: &Value) -> Result<(), String> {
    let rig = job
        .get("rig_json")
        .and_then(Value::as_str)
        .ok_or("stream_begin needs rig_json")?;
    let cameras = Rig::from_json(rig)
        .map_err(|e| format!("rig_json: {e}"))?
        .cameras;
    let stream_job = match job.get("purpose").and_then(Value::as_str) {
        None | Some("motion") => {
            let rate = job
                .get("frame_rate_hz")
                .and_then(Value::as_f64)
                .filter(|r| *r > 0.0 && r.is_finite())
                .ok_or("stream_begin needs a positive frame_rate_hz")?;
            let label = job
                .get("cameras_label")
                .and_then(Value::as_str)
                .unwrap_or("the stream's cameras")
                .to_owned();
            StreamJob::Motion(MotionBuilder::new(cameras), 1.0 / rate, label)
        }
        Some("calibrate") => {
            let bar_length_m = job
                .get("bar_length_m")
                .and_then(Value::as_f64)
                .filter(|l| *l > 0.0 && l.is_finite())
                .ok_or("the bar length must be a positive number of metres")?;
            let compare = job.get("compare").and_then(Value::as_bool).unwrap_or(true);
            let source = job
                .get("source")
                .and_then(Value::as_str)
                .unwrap_or("stream")
                .to_owned();
            StreamJob::Calibration(
                Box::new(CalibrationBuilder::new(image_sizes(&cameras))),
                bar_length_m,
                compare.then_some(cameras),
                source,
            )
        }
        Some(other) => {
            return Err(format!(
                "stream_begin: purpose {other:?} is neither motion nor calibrate"
            ));
        }
    };
    STREAM.with(|stream| *stream.borrow_mut() = Some(stream_job));
    Ok(())
}

/// `stream_end`: tracking and fit of the sets that came, or the
/// calibration from them.
fn end_stream_job(scope: &DedicatedWorkerGlobalScope, skin_levels: usize) -> Result<(), String> {
    let stream_job = STREAM
        .with(|stream| stream.borrow_mut().take())
        .ok_or("stream_end before stream_begin")?;
    match stream_job {
        StreamJob::Motion(builder, frame_time_s, label) => {
            let cameras = builder.cameras().to_vec();
            let motion = builder
                .finish(frame_time_s, &mut progress_poster(scope))
                .map_err(|e| e.to_string())?;
            frame_view::remember(cameras, None, &motion);
            post_fitted(scope, &motion, &label, None, skin_levels);
        }
        StreamJob::Calibration(builder, bar_length_m, stream_cameras, source) => {
            let (sets, usable) = (builder.len(), builder.usable());
            let config = CalibrateConfig {
                bar_length_m,
                ..CalibrateConfig::default()
            };
            let (calibration, _) = builder
                .finish(Vec::new(), &config, &mut iteration_poster(scope))
                .map_err(|e| format!("calibration from {sets} sets ({usable} usable): {e}"))?;
            let mut message = calibrated(&calibration, bar_length_m, None)?;
            message["source"] = json!(source);
            message["sets"] = json!(sets);
            if let Some(stream_cameras) = stream_cameras {
                message["against_stream"] = against_stream(&calibration.cameras, &stream_cameras);
            }
            post(scope, &message);
        }
    }
    Ok(())
}

/// A calibration in the first camera's frame against the stream's own
/// cameras, in what the datum does not fix: per camera the principal
/// distance (relative), per pair the distance between the centres (mm).
fn against_stream(found: &[Camera], stream: &[Camera]) -> Value {
    let centre = |c: &Camera| c.world_from_camera.centre_in_world();
    let mut baselines = Vec::new();
    for a in 0..found.len().min(stream.len()) {
        for b in a + 1..found.len().min(stream.len()) {
            let found_m = (centre(&found[a]) - centre(&found[b])).norm();
            let stream_m = (centre(&stream[a]) - centre(&stream[b])).norm();
            baselines.push(json!({"cameras": [a, b], "found_m": found_m, "error_mm": (found_m - stream_m) * 1e3}));
        }
    }
    json!({
        "principal_distance_percent": found.iter().zip(stream).map(|(f, s)| {
            100.0 * (f.interior.principal_distance_px - s.interior.principal_distance_px)
                / s.interior.principal_distance_px
        }).collect::<Vec<_>>(),
        "baselines": baselines,
    })
}

/// A reconstructed set for showing: its images and targets.
fn post_set(
    scope: &DedicatedWorkerGlobalScope,
    index: usize,
    images: &[GrayImage],
    frame: &FramePoints,
) {
    let targets: Vec<Vec<[f64; 2]>> = frame
        .targets
        .iter()
        .map(|view| view.iter().map(|p| [p.x, p.y]).collect())
        .collect();
    let points: Vec<[f64; 3]> = frame.positions().iter().map(|p| [p.x, p.y, p.z]).collect();
    post_images(
        scope,
        json!({"index": index, "targets": targets, "points": points}),
        images,
    );
}

/// Posts `images` to show as `["set", meta JSON, pixels…]`: `meta` (the
/// set's index, targets, 3-D points, outlines) with the images' sizes added.
fn post_images(scope: &DedicatedWorkerGlobalScope, mut meta: Value, images: &[GrayImage]) {
    meta["sizes"] = json!(
        images
            .iter()
            .map(|i| [i.width(), i.height()])
            .collect::<Vec<_>>()
    );
    let message = js_sys::Array::new();
    message.push(&JsValue::from_str("set"));
    message.push(&JsValue::from_str(&meta.to_string()));
    for image in images {
        message.push(&js_sys::Uint8Array::from(image.pixels()));
    }
    if let Err(error) = scope.post_message(&message) {
        web_sys::console::warn_1(&error);
    }
}

fn points_json(points: &[Vec<solver::camera::Point3<f64>>]) -> Value {
    Value::Array(
        points
            .iter()
            .map(|frame| json!(frame.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>()))
            .collect(),
    )
}

/// The points as `bodycap reconstruct`'s `points.json` has them (without
/// the per-view target indices).
fn points_file(motion: &SyntheticMotion) -> PointsFile {
    PointsFile {
        frames: motion
            .points
            .iter()
            .zip(&motion.ray_rms_m)
            .enumerate()
            .map(|(sequence, (points, rays))| PointsFrame {
                sequence: sequence as u64,
                points: points
                    .iter()
                    .zip(rays)
                    .map(|(p, r)| PointRecord::at(p, *r))
                    .collect(),
                ..PointsFrame::default()
            })
            .collect(),
    }
}

/// The `calibrated` message: the report, the rig as JSON, TOML and DLT
/// coefficients, per camera figures, the freely triangulated bar lengths and
/// the residuals for the plots, the wand score and verdict, and the
/// errors against the truth's cameras when known (`truth_errors`: per
/// camera the principal distance's relative error and the centre's
/// distance, metres).
fn calibrated(
    calibration: &solver::calibrate::Calibration,
    bar_length_m: f64,
    truth_errors: Option<&[(f64, f64)]>,
) -> Result<Value, String> {
    let report = &calibration.report;
    let rig = Rig {
        cameras: calibration.cameras.clone(),
    };
    Ok(json!({
        "kind": "calibrated",
        "report": calibration.report_text(bar_length_m),
        "rig_json": rig.to_json().map_err(|e| e.to_string())?,
        "rig_toml": solver::rig_formats::to_anipose_toml(&rig).map_err(|e| e.to_string())?,
        "cameras": report.cameras.iter().map(|c| json!({
            "name": c.name, "frames": c.frames, "rms_px": c.rms_px,
            "coverage": c.coverage, "rejected": c.rejected,
        })).collect::<Vec<_>>(),
        "bar_length_mm": bar_length_m * 1e3,
        "bar_mean_mm": report.bar_mean_m * 1e3,
        "bar_spread_mm": report.bar_spread_m * 1e3,
        "bar_spread_percent": report.bar_spread_m / bar_length_m * 100.0,
        "residuals_px": report.bundle.residuals_px.iter().flatten()
            .flat_map(|r| [r.x, r.y]).collect::<Vec<_>>(),
        "iterations": report.bundle.iterations,
        "frames_used": report.frames_used,
        "truth_errors": truth_errors.unwrap_or(&[]).iter().map(|(relative, centre_m)| json!({
            "principal_distance_percent": relative * 100.0, "centre_mm": centre_m * 1e3,
        })).collect::<Vec<_>>(),
        "warnings": report.warnings,
        "wand_score_percent": report.wand_score.percent(),
        "free_bar_lengths_mm": report.wand_score.lengths_m.iter().map(|l| l * 1e3).collect::<Vec<_>>(),
        "verdict": if report.is_good() { "good" } else { "doubtful" },
        "doubts": report.doubts,
        "rig_dlt_csv": dlt_text(calibration),
    }))
}

/// The calibration's DLT coefficients (DLTdv's layout, y up from the
/// bottom), or `null` where a camera has none.
fn dlt_text(calibration: &solver::calibrate::Calibration) -> Value {
    solver::wand_files::calibration_dlt_csv(calibration, solver::wand_files::CsvOrigin::BottomLeft)
        .map_or(Value::Null, |(text, _)| Value::from(text))
}

/// Degrees-of-freedom shown as curves: flexions of the legs and arms.
const PLOTTED_DOFS: [&str; 6] = [
    "LeftUpLeg.flex",
    "RightUpLeg.flex",
    "LeftLeg.flex",
    "RightLeg.flex",
    "LeftArm.flex",
    "RightArm.flex",
];

/// The `fitted` message; `cameras` says which cameras reconstructed it.
fn fitted(model: &BodyModel, motion: &SyntheticMotion, cameras: &str) -> Value {
    let fitted = &motion.fitted;
    let curves: Vec<Value> = PLOTTED_DOFS
        .iter()
        .filter_map(|name| {
            let index = model.dofs.iter().position(|d| d.name == *name)?;
            Some(json!({
                "name": name,
                "degrees": fitted.poses.iter().map(|p| p[index].to_degrees()).collect::<Vec<_>>(),
            }))
        })
        .collect();
    let trajectories = TrajectoriesFile {
        frame_rate_hz: 1.0 / motion.frame_time_s,
        frames: motion.points.len(),
        trajectories: anonymous_trajectories(&motion.tracks.trajectories),
    };
    json!({
        "kind": "fitted",
        "cameras": cameras,
        "frames": fitted.poses.len(),
        "frame_time_s": motion.frame_time_s,
        "named": fitted.labels.marker_of.iter().flatten().count(),
        "markers": motion.marker_set.markers.len(),
        "trajectories": motion.tracks.trajectories.len(),
        "rms_mm": fitted.rms_m * 1e3,
        "skipped": fitted.skipped,
        "bvh": solver::export::to_bvh(model, &fitted.shape, &fitted.poses, motion.frame_time_s),
        "angles_csv": solver::export::angles_csv(model, &fitted.poses, motion.frame_time_s),
        "points_json": points_file(motion).to_json().unwrap_or_default(),
        // Serialising numbers and nulls cannot fail.
        "trajectories_json": trajectories.to_json().unwrap_or_default(),
        "ray_rms_mm": motion.ray_rms_m.iter().flatten().map(|r| r * 1e3).collect::<Vec<_>>(),
        "curves": curves,
    })
}

/// The job's `skin_levels` (0–2), or the exported skin's 2.
fn skin_levels(job: &Value) -> usize {
    job.get("skin_levels")
        .and_then(Value::as_u64)
        .map_or(2, |levels| levels.min(2) as usize)
}

/// Builds the skin, posts the `fitted` message, then the animated body as
/// glTF binary (a `Uint8Array`, the page's `motion.glb`).
/// `truth`: the fit against the synthetic walker's joint angles, when the
/// sets are the built-in scene's.
fn post_fitted(
    scope: &DedicatedWorkerGlobalScope,
    motion: &SyntheticMotion,
    cameras: &str,
    truth: Option<AngleErrors>,
    skin_levels: usize,
) {
    post(
        scope,
        &json!({"kind": "progress", "stage": "building the skin (metaballs, B-spline patches)",
                "done": 0, "total": 1}),
    );
    let model = BodyModel::standard();
    let shape = &motion.fitted.shape;
    let body = solver::body::metaballs::MetaballBody::standard(&model, shape);
    let config = solver::body::skin::SkinConfig {
        subdivision_levels: skin_levels,
        ..solver::body::skin::SkinConfig::default()
    };
    LAST_FIT.with(|last| {
        *last.borrow_mut() = Some((shape.clone(), motion.fitted.poses.clone()));
    });
    let skin = SkinMesh::build(&model, shape, &body, &config).map_err(|e| e.to_string());
    let skin = untangle_motion(scope, &model, skin, shape, &motion.fitted.poses);
    let mut message = fitted(&model, motion, cameras);
    if let Some(truth) = truth {
        message["truth_angles"] = json!({"rms_deg": truth.rms_deg, "max_deg": truth.max_deg,
                                         "dofs": truth.dofs, "compared": truth.compared});
    }
    let ellipsoids = body_frames(&model, shape, &motion.fitted.poses);
    post_fitted_parts(scope, message, motion, &ellipsoids);
    post_skin(scope, &model, &skin, shape, &motion.fitted.poses);
    let Ok((skin, untangled)) = &skin else { return };
    match solver::gltf::to_glb_untangled(
        &model,
        shape,
        skin,
        &motion.fitted.poses,
        untangled,
        motion.frame_time_s,
    ) {
        Ok(glb) => {
            if let Err(error) = scope.post_message(&js_sys::Uint8Array::from(glb.as_slice())) {
                web_sys::console::warn_1(&error);
            }
        }
        Err(error) => web_sys::console::warn_1(&format!("bodycap: no glTF: {error}").into()),
    }
}

/// A rigid frame as `[tx, ty, tz, qi, qj, qk, qw]`.
fn frame_values(frame: &nalgebra::Isometry3<f64>) -> [f64; 7] {
    let (t, q) = (frame.translation.vector, frame.rotation);
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// A message of named fields, typed arrays among them, whose buffers are
/// transferred when it is posted (no copy, no parse on the page).
struct TypedMessage {
    kind: &'static str,
    object: js_sys::Object,
    transfer: js_sys::Array,
}

impl TypedMessage {
    /// `{kind}`, to be filled.
    fn new(kind: &'static str) -> Self {
        let message = Self {
            kind,
            object: js_sys::Object::new(),
            transfer: js_sys::Array::new(),
        };
        message.set("kind", &JsValue::from_str(kind));
        message
    }

    fn set(&self, name: &str, value: &JsValue) {
        if js_sys::Reflect::set(&self.object, &JsValue::from_str(name), value).is_err() {
            let kind = self.kind;
            web_sys::console::warn_1(&format!("bodycap worker: cannot set {kind}.{name}").into());
        }
    }

    /// Field `name`, a typed array whose buffer goes with the message.
    fn typed(&self, name: &str, array: impl Into<js_sys::Object>) {
        let array = array.into();
        self.set(name, &array);
        if let Ok(buffer) = js_sys::Reflect::get(&array, &JsValue::from_str("buffer")) {
            self.transfer.push(&buffer);
        }
    }

    fn post(self, scope: &DedicatedWorkerGlobalScope) {
        if let Err(error) = scope.post_message_with_transfer(&self.object, &self.transfer) {
            web_sys::console::warn_1(&error);
        }
    }
}

/// One of the `fitted` message's download texts: a string of its own beside
/// its JSON, so the page parses none of them, and the page's download of it.
pub(crate) struct FittedText {
    /// The message's field.
    pub field: &'static str,
    /// The id of the page's download link.
    pub link_id: &'static str,
    /// The downloaded file's name.
    pub file_name: &'static str,
    /// Its MIME type.
    pub mime: &'static str,
}

/// The `fitted` message's download texts.
pub(crate) const FITTED_TEXTS: [FittedText; 4] = [
    FittedText {
        field: "bvh",
        link_id: "download-bvh",
        file_name: "motion.bvh",
        mime: "text/plain",
    },
    FittedText {
        field: "angles_csv",
        link_id: "download-angles",
        file_name: "angles.csv",
        mime: "text/csv",
    },
    FittedText {
        field: "points_json",
        link_id: "download-points",
        file_name: "points.json",
        mime: "application/json",
    },
    FittedText {
        field: "trajectories_json",
        link_id: "download-trajectories",
        file_name: "trajectories.json",
        mime: "application/json",
    },
];

/// Posts the `fitted` message `message` for `motion` as
/// `{kind: "fitted", json, bvh, angles_csv, points_json, trajectories_json,
/// limbs, body, points, point_counts, trajectories, trajectory_lengths}`:
/// `json` the message's text but for the [`FITTED_TEXTS`], which come as
/// strings; the 3-D view's parts as typed arrays, transferred: `body` a
/// `Float32Array` of `limbs` × 12 per frame (see [`body_frames`]); `points`
/// x y z of every frame's points (`point_counts` per frame, `Uint32Array`);
/// `trajectories` x y z of every trajectory's samples, NaN where it was not
/// seen (`trajectory_lengths` per trajectory).
fn post_fitted_parts(
    scope: &DedicatedWorkerGlobalScope,
    mut message: Value,
    motion: &SyntheticMotion,
    body: &[Vec<[f64; 12]>],
) {
    let parts = TypedMessage::new("fitted");
    if let Some(fields) = message.as_object_mut() {
        for text in &FITTED_TEXTS {
            if let Some(Value::String(value)) = fields.remove(text.field) {
                parts.set(text.field, &JsValue::from_str(&value));
            }
        }
    }
    parts.set("json", &JsValue::from_str(&message.to_string()));
    let limbs = body.first().map_or(0, Vec::len);
    let body: Vec<f32> = body
        .iter()
        .filter(|frame| frame.len() == limbs)
        .flatten()
        .flatten()
        .map(|&v| v as f32)
        .collect();
    parts.set("limbs", &JsValue::from_f64(limbs as f64));
    parts.typed("body", js_sys::Float32Array::from(&body[..]));
    let xyz = |p: &solver::camera::Point3<f64>| [p.x as f32, p.y as f32, p.z as f32];
    let points: Vec<f32> = motion.points.iter().flatten().flat_map(xyz).collect();
    let counts: Vec<u32> = motion.points.iter().map(|p| p.len() as u32).collect();
    parts.typed("points", js_sys::Float32Array::from(&points[..]));
    parts.typed("point_counts", js_sys::Uint32Array::from(&counts[..]));
    let trajectories = &motion.tracks.trajectories;
    let samples: Vec<f32> = trajectories
        .iter()
        .flat_map(|t| &t.points)
        .flat_map(|p| p.as_ref().map_or([f32::NAN; 3], xyz))
        .collect();
    let lengths: Vec<u32> = trajectories.iter().map(|t| t.points.len() as u32).collect();
    parts.typed("trajectories", js_sys::Float32Array::from(&samples[..]));
    parts.typed(
        "trajectory_lengths",
        js_sys::Uint32Array::from(&lengths[..]),
    );
    parts.post(scope);
}

/// Posts the complete animation model's skin on the fitted body, for the
/// page to pose, as `{kind: "skin", …}` with typed arrays, transferred:
/// `positions_bind` (`Float32Array`, x y z per vertex, metres),
/// `triangles` (`Uint32Array`, three corners each), `joints` (`Uint16Array`)
/// and `weights` (`Float32Array`), four per vertex; `world_from_joint_bind`
/// (`Float32Array`, `[tx, ty, tz, qi, qj, qk, qw]` per joint),
/// `joint_frames` (`Float32Array`, the same per joint per frame of `poses`)
/// and `parents` (`Int32Array`, −1 for the root); the knees' and elbows'
/// contacts as `contact_joints`, `contact_counts`, `contact_vertices` and
/// `contact_limits` ([`solver::body::contact::ContactArrays`]), the upper
/// arms' with the trunk as `side_…` ([`solver::body::contact::SideArrays`]),
/// and each frame's untangling of the shoulders and hips as
/// `untangle_counts`, `untangle_vertices` and `untangle_offsets`
/// ([`solver::body::untangle::FrameOffsets`]).
/// `{kind: "skin", error}` if the skin could not be built.
pub(crate) fn post_skin(
    scope: &DedicatedWorkerGlobalScope,
    model: &BodyModel,
    skin: &Result<(SkinMesh, FrameOffsets), String>,
    shape: &[f64],
    poses: &[Vec<f64>],
) {
    let message = TypedMessage::new("skin");
    match skin {
        Ok((skin, untangled)) => {
            let positions: Vec<f32> = skin
                .positions_bind
                .iter()
                .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect();
            message.typed("positions_bind", js_sys::Float32Array::from(&positions[..]));
            let triangles: Vec<u32> = skin.triangles.iter().flatten().copied().collect();
            message.typed("triangles", js_sys::Uint32Array::from(&triangles[..]));
            let (joints, weights): (Vec<u16>, Vec<f32>) =
                skin.influences.iter().flatten().copied().unzip();
            message.typed("joints", js_sys::Uint16Array::from(&joints[..]));
            message.typed("weights", js_sys::Float32Array::from(&weights[..]));
            let frames = |frames: &[nalgebra::Isometry3<f64>]| -> Vec<f32> {
                frames
                    .iter()
                    .flat_map(|f| frame_values(f).map(|v| v as f32))
                    .collect()
            };
            let bind = frames(&skin.world_from_joint_bind);
            message.typed(
                "world_from_joint_bind",
                js_sys::Float32Array::from(&bind[..]),
            );
            let per_frame: Vec<f32> = poses
                .iter()
                .flat_map(|pose| frames(&model.forward(shape, pose).world_from_joint))
                .collect();
            message.typed("joint_frames", js_sys::Float32Array::from(&per_frame[..]));
            let parents: Vec<i32> = model
                .joints
                .iter()
                .map(|j| j.parent.map_or(-1, |p| p as i32))
                .collect();
            message.typed("parents", js_sys::Int32Array::from(&parents[..]));
            let contacts = solver::body::contact::ContactArrays::of(&skin.contacts);
            message.typed(
                "contact_joints",
                js_sys::Uint16Array::from(&contacts.joints[..]),
            );
            message.typed(
                "contact_counts",
                js_sys::Uint32Array::from(&contacts.counts[..]),
            );
            message.typed(
                "contact_vertices",
                js_sys::Uint32Array::from(&contacts.vertices[..]),
            );
            message.typed(
                "contact_limits",
                js_sys::Float32Array::from(&contacts.limits_m[..]),
            );
            let sides = solver::body::contact::SideArrays::of(&skin.sides);
            for (name, values) in [
                ("side_metaball_counts", &sides.metaball_counts),
                ("side_vertex_counts", &sides.vertex_counts),
                ("side_vertices", &sides.vertices),
            ] {
                message.typed(name, js_sys::Uint32Array::from(&values[..]));
            }
            message.typed(
                "side_metaball_joints",
                js_sys::Uint16Array::from(&sides.metaball_joints[..]),
            );
            for (name, values) in [
                ("side_metaballs", &sides.metaballs),
                ("side_levels", &sides.levels),
            ] {
                message.typed(name, js_sys::Float32Array::from(&values[..]));
            }
            for (name, values) in [
                ("untangle_counts", &untangled.counts),
                ("untangle_vertices", &untangled.vertices),
            ] {
                message.typed(name, js_sys::Uint32Array::from(&values[..]));
            }
            message.typed(
                "untangle_offsets",
                js_sys::Float32Array::from(&untangled.offsets_m[..]),
            );
        }
        Err(error) => message.set("error", &JsValue::from_str(error)),
    }
    message.post(scope);
}

/// The skin with its untangling in each frame of `poses`, done once
/// ([`SkinMesh::untangling_offsets`]: the page and the `.glb` export share it)
/// and said so in a progress message. Called before the stage's summary
/// message, which the progress would overwrite.
pub(crate) fn untangle_motion(
    scope: &DedicatedWorkerGlobalScope,
    model: &BodyModel,
    skin: Result<SkinMesh, String>,
    shape: &[f64],
    poses: &[Vec<f64>],
) -> Result<(SkinMesh, FrameOffsets), String> {
    let skin = skin?;
    post(
        scope,
        &json!({"kind": "progress",
                "stage": "untangling the skin's shoulders and hips in each frame",
                "done": 0, "total": poses.len()}),
    );
    let untangled = skin.untangling_offsets(model, shape, poses);
    Ok((skin, untangled))
}

/// Per frame, per joint with a bone, its ellipsoid: centre and the three
/// semi-axes in the world, `[cx, cy, cz, ax, ay, az, bx, by, bz, lx, ly, lz]`
/// (metres; the last is along the bone).
fn body_frames(model: &BodyModel, shape: &[f64], poses: &[Vec<f64>]) -> Vec<Vec<[f64; 12]>> {
    poses
        .iter()
        .map(|pose| {
            let kinematics = model.forward(shape, pose);
            model
                .joints
                .iter()
                .zip(&kinematics.world_from_joint)
                .filter_map(|(joint, frame)| {
                    let half_length = 0.5 * shape.get(joint.length).copied()?;
                    let half_width = shape.get(joint.width).copied()?;
                    if !(half_length > 0.0 && half_width > 0.0) {
                        return None;
                    }
                    let centre = frame * solver::camera::Point3::new(0.0, 0.0, half_length);
                    let axis = |v: nalgebra::Vector3<f64>| frame.rotation * v;
                    let (a, b, l) = (
                        axis(nalgebra::Vector3::x() * half_width),
                        axis(nalgebra::Vector3::y() * half_width),
                        axis(nalgebra::Vector3::z() * half_length),
                    );
                    Some([
                        centre.x, centre.y, centre.z, a.x, a.y, a.z, b.x, b.y, b.z, l.x, l.y, l.z,
                    ])
                })
                .collect()
        })
        .collect()
}
