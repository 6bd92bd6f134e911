//! The solver in a Web Worker, so the page never blocks on the method.
//!
//! `worker.js` loads this same module and calls [`worker_start`]. The page
//! posts [`Request`]s; the worker runs each ([`solver::workflow`]) and posts
//! [`Reply`]s back — [`Reply::Ready`] (with the synthetic rig) first, then
//! per job its progress, iterations, result or error — as
//! [`crate::worker_protocol`] defines them, which also says what each job
//! does and answers.
//!
//! What the worker keeps between jobs is one [`WorkerState`]. The jobs are
//! one module each where they keep state (`markerless`, `frame_view`,
//! `stream`); `calibration` and `fitted` write the two large replies.

mod calibration;
mod fitted;
mod frame_view;
mod markerless;
mod stream;

use std::cell::RefCell;

use solver::GrayImage;
use solver::camera::Camera;
use solver::pipeline::FramePoints;
use solver::rig::Rig;
use solver::synth::SyntheticScene;
use solver::workflow::{
    Progress, WorkflowConfig, calibrate_synthetic, reconstruct_and_fit, render_walk,
    walk_angle_errors,
};
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{DedicatedWorkerGlobalScope, MessageEvent};

use crate::worker_protocol::{self, Bench, Payload, Reply, Request, SetMeta};

/// A fitted motion's body: its shape and one pose per frame.
type FittedBody = (Vec<f64>, Vec<Vec<f64>>);

/// Everything the worker keeps between jobs.
struct WorkerState {
    /// The stream job under way.
    stream: Option<stream::StreamJob>,
    /// The last fitted motion's body: shape and one pose per frame (the
    /// truth of the markerless job's synthetic views).
    last_fit: Option<FittedBody>,
    /// What the last fitted motion was observed with.
    observed: Option<frame_view::ObservedMotion>,
    /// The markerless jobs' frame, once the markerless job made it.
    markerless: Option<markerless::MarkerlessFrame>,
}

impl WorkerState {
    const fn new() -> Self {
        Self {
            stream: None,
            last_fit: None,
            observed: None,
            markerless: None,
        }
    }
}

thread_local! {
    /// The worker's one state; it lives as long as the worker.
    static STATE: RefCell<WorkerState> = const { RefCell::new(WorkerState::new()) };
}

/// Every how many reconstructed sets one is posted for showing.
const SHOW_EVERY_SETS: usize = 3;
/// The most sets a synthetic job renders.
const MAX_SETS: usize = 2000;
/// Sets of the walk the benchmark times unless asked otherwise.
const BENCH_SETS: usize = 100;

/// Starts answering jobs; called by `worker.js` in the worker.
///
/// # Errors
/// When not run in a dedicated worker.
#[wasm_bindgen]
pub fn worker_start() -> Result<(), JsValue> {
    let scope: DedicatedWorkerGlobalScope = js_sys::global().dyn_into()?;
    let poster = scope.clone();
    let on_message = Closure::<dyn FnMut(MessageEvent)>::new(move |event: MessageEvent| {
        let outcome = worker_protocol::receive::<Request>(&event.data())
            .map_err(|e| e.to_string())
            .and_then(|(request, payload)| {
                STATE.with(|state| match state.try_borrow_mut() {
                    Ok(mut state) => run_job(&poster, &mut state, request, &payload),
                    Err(_) => Err("a job arrived while another ran".to_owned()),
                })
            });
        if let Err(message) = outcome {
            post(&poster, &Reply::Error { message });
        }
    });
    scope.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
    // The handler lives as long as the worker.
    on_message.forget();
    let scene = SyntheticScene::new(WorkflowConfig::default().scene);
    post(
        &scope,
        &Reply::Ready {
            rig_json: rig_json(scene.cameras())?,
        },
    );
    Ok(())
}

fn rig_json(cameras: &[Camera]) -> Result<String, String> {
    Rig {
        cameras: cameras.to_vec(),
    }
    .to_json()
    .map_err(|e| e.to_string())
}

/// The cameras of a rig file's JSON.
fn cameras_of(rig_json: &str) -> Result<Vec<Camera>, String> {
    Ok(Rig::from_json(rig_json)
        .map_err(|e| format!("rig_json: {e}"))?
        .cameras)
}

/// Posts `reply` (without a payload).
fn post(scope: &DedicatedWorkerGlobalScope, reply: &Reply) {
    worker_protocol::post_or_warn(scope, reply, Payload::none());
}

/// Posts how far a job is.
fn post_progress(scope: &DedicatedWorkerGlobalScope, stage: &str, done: usize, total: usize) {
    post(
        scope,
        &Reply::Progress {
            stage: stage.to_owned(),
            done,
            total,
        },
    );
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
            post_progress(scope, progress.stage, progress.done, progress.total);
        }
    }
}

/// Posts each bundle adjustment iteration as [`Reply::Iteration`].
fn iteration_poster(
    scope: &DedicatedWorkerGlobalScope,
) -> impl FnMut(&solver::bundle::IterationReport) + '_ {
    move |step| {
        post(
            scope,
            &Reply::Iteration {
                round: step.round,
                iteration: step.iteration,
                cost: step.cost,
                rms_px: step.rms_px,
            },
        );
    }
}

/// `value` (`default` when absent) if it is a count from 1 to [`MAX_SETS`].
fn count(name: &str, value: Option<usize>, default: usize) -> Result<usize, String> {
    match value {
        None => Ok(default),
        Some(n) if (1..=MAX_SETS).contains(&n) => Ok(n),
        Some(n) => Err(format!("{name} {n} is not a count from 1 to {MAX_SETS}")),
    }
}

/// The skin's Catmull–Clark levels asked for (at most 2), or the exported
/// skin's 2.
fn skin_levels(levels: Option<u8>) -> usize {
    levels.map_or(2, |levels| usize::from(levels.min(2)))
}

fn run_job(
    scope: &DedicatedWorkerGlobalScope,
    state: &mut WorkerState,
    request: Request,
    payload: &JsValue,
) -> Result<(), String> {
    match request {
        Request::Calibrate { bar_sets } => {
            let config = WorkflowConfig {
                bar_sets: count("bar_sets", bar_sets, WorkflowConfig::default().bar_sets)?,
                ..WorkflowConfig::default()
            };
            let result = calibrate_synthetic(
                &config,
                &mut progress_poster(scope),
                &mut iteration_poster(scope),
            )
            .map_err(|e| e.to_string())?;
            let reply = calibration::calibrated(
                &result.calibration,
                config.scene.bar_length_m,
                Some(&result.truth_errors),
            )?;
            post(scope, &Reply::Calibrated(Box::new(reply)));
            Ok(())
        }
        Request::Motion {
            walk_sets,
            rig_json,
            skin_levels: levels,
        } => motion_job(scope, state, walk_sets, rig_json.as_deref(), levels),
        Request::Bench { walk_sets } => {
            bench_job(scope, count("walk_sets", walk_sets, BENCH_SETS)?)
        }
        Request::Markerless {
            frame,
            stereo,
            silhouettes,
            markers,
        } => markerless::markerless_job(
            scope,
            state,
            frame,
            solver::markerless::ObservationSwitches {
                stereo,
                silhouettes,
            },
            markers,
        ),
        Request::Outline { camera, points } => {
            markerless::outline_job(scope, state, camera, points.as_deref())
        }
        Request::Refit => markerless::refit_job(scope, state),
        Request::RefineSkin {
            skin_levels: levels,
        } => markerless::refine_skin_job(scope, state, skin_levels(levels)),
        Request::FrameView { frame } => {
            frame_view::frame_view_job(scope, state, frame);
            Ok(())
        }
        Request::CalibrateWand {
            files,
            image_size,
            bar_length_m,
        } => calibration::calibrate_wand_job(scope, &files, &image_size, bar_length_m),
        Request::StreamMotion {
            rig_json,
            frame_rate_hz,
            cameras_label,
        } => stream::begin_motion(state, &rig_json, frame_rate_hz, cameras_label),
        Request::StreamCalibration {
            rig_json,
            bar_length_m,
            source,
            compare,
        } => stream::begin_calibration(state, &rig_json, bar_length_m, source, compare),
        Request::StreamSet { sizes } => stream::stream_set(scope, state, &sizes, payload),
        Request::StreamEnd {
            skin_levels: levels,
        } => stream::end_stream_job(scope, state, skin_levels(levels)),
    }
}

/// [`Request::Motion`]: the synthetic walk reconstructed and fitted.
fn motion_job(
    scope: &DedicatedWorkerGlobalScope,
    state: &mut WorkerState,
    walk_sets: Option<usize>,
    rig_json: Option<&str>,
    levels: Option<u8>,
) -> Result<(), String> {
    let config = WorkflowConfig {
        walk_sets: count("walk_sets", walk_sets, WorkflowConfig::default().walk_sets)?,
        ..WorkflowConfig::default()
    };
    let mut scene = SyntheticScene::new(config.scene.clone());
    let (cameras, calibrated) = match rig_json {
        Some(text) => (cameras_of(text)?, "the calibrated cameras"),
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
    state.observed = Some(frame_view::ObservedMotion::of(
        cameras,
        Some(config.scene.clone()),
        &motion,
    ));
    let truth = walk_angle_errors(&config, &motion.fitted);
    fitted::post_fitted(
        scope,
        state,
        &motion,
        calibrated,
        truth,
        skin_levels(levels),
    );
    Ok(())
}

/// [`Request::Bench`]: the walk rendered (not timed), then timed through
/// the method.
fn bench_job(scope: &DedicatedWorkerGlobalScope, walk_sets: usize) -> Result<(), String> {
    let config = WorkflowConfig {
        walk_sets,
        ..WorkflowConfig::default()
    };
    post_progress(scope, "rendering the walk (not timed)", 0, config.walk_sets);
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
        &Reply::Bench(Box::new(Bench {
            sets: config.walk_sets,
            seconds,
            triplets_per_s: config.walk_sets as f64 / seconds,
            poses: motion.fitted.poses,
            points: motion.points.iter().map(|frame| xyz_list(frame)).collect(),
        })),
    );
    Ok(())
}

/// Points as `[x, y, z]`.
fn xyz_list(points: &[solver::camera::Point3<f64>]) -> Vec<[f64; 3]> {
    points.iter().map(|p| [p.x, p.y, p.z]).collect()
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
    post_images(
        scope,
        index,
        targets,
        xyz_list(&frame.positions()),
        Vec::new(),
        images,
    );
}

/// Posts `images` to show as a [`Reply::Set`] with what to draw over them.
fn post_images(
    scope: &DedicatedWorkerGlobalScope,
    index: usize,
    targets: Vec<Vec<[f64; 2]>>,
    points: Vec<[f64; 3]>,
    outlines: Vec<Vec<[f64; 2]>>,
    images: &[GrayImage],
) {
    let meta = SetMeta {
        index,
        sizes: images.iter().map(|i| [i.width(), i.height()]).collect(),
        targets,
        points,
        outlines,
    };
    worker_protocol::post_or_warn(scope, &Reply::Set(Box::new(meta)), Payload::images(images));
}
