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
mod reply;
mod stream;

use std::cell::RefCell;

use solver::GrayImage;
use solver::camera::Camera;
use solver::pipeline::FramePoints;
use solver::rig::Rig;
use solver::synth::SyntheticScene;
use solver::workflow::{
    WorkflowConfig, calibrate_synthetic, reconstruct_and_fit, render_walk, walk_angle_errors,
};
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{DedicatedWorkerGlobalScope, MessageEvent};

use crate::worker_protocol::{self, Bench, Reply, Request};
use reply::{
    iteration_poster, now_ms, post, post_images, post_progress, progress_poster, xyz_list,
};
use stream::cameras_of;

/// Everything the worker keeps between jobs.
struct WorkerState {
    /// The stream job under way.
    stream: Option<stream::StreamJob>,
    /// The last fitted motion's body: shape and one pose per frame (the
    /// truth of the markerless job's synthetic views).
    last_fit: Option<fitted::FittedBody>,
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
        Request::CalibrateWand {
            files,
            image_size,
            bar_length_m,
        } => calibration::calibrate_wand_job(scope, &files, &image_size, bar_length_m),
        Request::FrameView { frame } => {
            frame_view::frame_view_job(
                scope,
                state.observed.as_ref(),
                state.last_fit.as_ref(),
                frame,
            );
            Ok(())
        }
        request @ (Request::Markerless { .. }
        | Request::Outline { .. }
        | Request::Refit
        | Request::RefineSkin { .. }) => markerless_request(scope, state, request),
        request @ (Request::StreamMotion { .. }
        | Request::StreamCalibration { .. }
        | Request::StreamSet { .. }
        | Request::StreamEnd { .. }) => stream_request(state, scope, request, payload),
    }
}

/// The markerless jobs' requests.
fn markerless_request(
    scope: &DedicatedWorkerGlobalScope,
    state: &mut WorkerState,
    request: Request,
) -> Result<(), String> {
    let slot = &mut state.markerless;
    match request {
        Request::Markerless {
            frame,
            stereo,
            silhouettes,
            markers,
        } => markerless::markerless_job(
            scope,
            slot,
            state.last_fit.as_ref(),
            frame,
            solver::markerless::ObservationSwitches {
                stereo,
                silhouettes,
            },
            markers,
        ),
        Request::Outline { camera, points } => {
            markerless::outline_job(scope, slot, camera, points.as_deref())
        }
        Request::Refit => markerless::refit_job(scope, slot),
        Request::RefineSkin {
            skin_levels: levels,
        } => markerless::refine_skin_job(scope, slot, state.last_fit.as_ref(), skin_levels(levels)),
        other => Err(format!("{} is no markerless job", other.name())),
    }
}

/// The stream jobs' requests; a set's images are in `payload`.
fn stream_request(
    state: &mut WorkerState,
    scope: &DedicatedWorkerGlobalScope,
    request: Request,
    payload: &JsValue,
) -> Result<(), String> {
    match request {
        Request::StreamMotion {
            rig_json,
            frame_rate_hz,
            cameras_label,
        } => {
            state.stream = Some(stream::motion(&rig_json, frame_rate_hz, cameras_label)?);
        }
        Request::StreamCalibration {
            rig_json,
            bar_length_m,
            source,
            compare,
        } => {
            let job = stream::calibration(&rig_json, bar_length_m, source, compare)?;
            state.stream = Some(job);
        }
        Request::StreamSet { sizes } => {
            stream::stream_set(scope, state.stream.as_mut(), &sizes, payload)?;
        }
        Request::StreamEnd {
            skin_levels: levels,
        } => {
            let fitted = stream::end_stream_job(scope, state.stream.take(), skin_levels(levels))?;
            if let Some((observed, body)) = fitted {
                state.observed = Some(observed);
                state.last_fit = Some(body);
            }
        }
        other => return Err(format!("{} is no stream job", other.name())),
    }
    Ok(())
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
    state.last_fit = Some(fitted::post_fitted(
        scope,
        &motion,
        calibrated,
        truth,
        skin_levels(levels),
    )?);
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
