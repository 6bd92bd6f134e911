//! The worker's markerless jobs: a frame of the fitted motion rendered in
//! textured clothing, observed by stereo and silhouettes and fitted
//! (`markerless`); its outlines sketched or started from the model and
//! refined (`outline`); and the frame fitted again with them (`refit`).
//! The frame stays in the worker between the jobs.

use solver::GrayImage;
use solver::body::BodyModel;
use solver::body::surface::BodySurface;
use solver::camera::Point2;
use solver::fit::markers::{MarkerObservations, MarkerSet};
use solver::fit::{BodyState, FitConfig, FitSolution, ObservationType};
use solver::markerless::{
    FrameObservations, MarkerlessConfig, MarkerlessRig, ObservationSwitches, fit_frame,
};
use solver::silhouette::snake::Snake;
use solver::silhouette::{OutlineRefinement, model_outline_start, refine_outline};
use solver::synth::SyntheticScene;
use solver::synth::surface::{OutlineErrors, SurfaceRendering, outline_errors, tracked_start};
use solver::workflow::WorkflowConfig;
use web_sys::DedicatedWorkerGlobalScope;

use crate::worker::fitted::{self, FittedBody};
use crate::worker::reply::{now_ms, post, post_images, post_progress};
use crate::worker_protocol::{
    Markerless, Outline, OutlineDistances, OutlineFrom, Reply, SkinRefined, StereoPair, TypeCost,
    WidthError,
};

/// Attractors sent to the page at most (the cloud thinned evenly).
const SHOWN_ATTRACTORS: usize = 4000;

/// σ of the pull towards the start (the previous frame's pose), radians:
/// a tracking prior. The fit's own default (3 rad) barely holds what the
/// views leave loose, and the short neck's twist and bend then wander to
/// their limits with the nearly round head on top.
const TRACKING_PRIOR_RAD: f64 = 0.3;

/// The frame the markerless jobs work on.
pub(super) struct MarkerlessFrame {
    /// Its index in the fitted motion.
    frame: usize,
    model: BodyModel,
    /// The fitted motion's body at the frame: the views' truth.
    truth: BodyState,
    truth_surface: BodySurface,
    /// The fit's start (a tracked frame's).
    start: BodyState,
    /// The last fit's outcome.
    fitted: Option<BodyState>,
    images: Vec<GrayImage>,
    rig: MarkerlessRig,
    cameras: Vec<solver::Camera>,
    observations: FrameObservations,
    switches: ObservationSwitches,
    use_markers: bool,
}

/// [`crate::worker_protocol::Request::Markerless`]: the last fitted
/// motion's body at frame `frame` (clamped to the motion), dressed
/// in textured clothing, rendered in the synthetic rig with its clean
/// plates; its stereo attractors and silhouettes observed
/// ([`solver::markerless`]) and fitted with the chosen types from a start
/// 3° off in every angle with the sequence's shape (a tracked frame's),
/// against that body as truth.
/// Posts [`Reply::Markerless`] (counts, timings, the fit's errors, the
/// thinned cloud) and the three views as a [`Reply::Set`] with the cloud
/// and the outlines.
pub(super) fn markerless_job(
    scope: &DedicatedWorkerGlobalScope,
    slot: &mut Option<MarkerlessFrame>,
    last_fit: Option<&FittedBody>,
    frame: usize,
    switches: ObservationSwitches,
    use_markers: bool,
) -> Result<(), String> {
    let (shape, poses) =
        last_fit.ok_or("fit a motion first (2 · Reconstruct & fit): its body is the truth here")?;
    let frame = frame.min(poses.len().saturating_sub(1));
    let pose = poses.get(frame).ok_or("the fitted motion has no frames")?;
    let model = BodyModel::standard();
    let truth = BodyState {
        shape: shape.clone(),
        pose: pose.clone(),
    };
    let scene = SyntheticScene::new(WorkflowConfig::default().scene);
    let cameras = scene.cameras().to_vec();
    let step = |stage: &str, done: usize| post_progress(scope, stage, done, 3);
    let started = now_ms(scope);
    step("markerless: rendering the textured body", 0);
    let truth_surface =
        BodySurface::new(&model, &truth.shape, &truth.pose).map_err(|e| e.to_string())?;
    let (images, plates) = truth_surface.render_with_plates(&cameras, &SurfaceRendering::default());
    let rendered = now_ms(scope);
    step("markerless: stereo of three pairs, three outlines", 1);
    // As tracking starts it: the previous frame's pose, 3° off in every
    // angle, with the sequence's shape (bone lengths a wrong start shape
    // gets wrong send the pose-only stage into wrong minima).
    let start = BodyState {
        shape: truth.shape.clone(),
        ..tracked_start(&model, &truth, 3.0)
    };
    // The pairs' rectification maps depend on the cameras alone: the last
    // frame's serve again (copied: that frame stays until this one is made).
    let previous_rig = slot
        .as_ref()
        .filter(|previous| previous.cameras == cameras)
        .map(|previous| previous.rig.clone());
    let rig = match previous_rig {
        Some(rig) => rig,
        None => MarkerlessRig::new(&cameras).map_err(|e| e.to_string())?,
    };
    let joints = model
        .joint_positions(&start.shape, &start.pose)
        .map_err(|e| e.to_string())?;
    let observations = rig
        .observe(&images, &plates, &joints, &MarkerlessConfig::default())
        .map_err(|e| e.to_string())?;
    let observed = now_ms(scope);
    step("markerless: fitting", 2);
    let mut made = MarkerlessFrame {
        frame,
        model,
        truth,
        truth_surface,
        start,
        fitted: None,
        images,
        rig,
        cameras,
        observations,
        switches,
        use_markers,
    };
    let result = fit_and_post(scope, &mut made, [rendered - started, observed - rendered]);
    *slot = Some(made);
    result
}

/// [`crate::worker_protocol::Request::Refit`]: the markerless frame fitted
/// again from the same start with its observations as they now are.
pub(super) fn refit_job(
    scope: &DedicatedWorkerGlobalScope,
    slot: &mut Option<MarkerlessFrame>,
) -> Result<(), String> {
    let frame = frame_of(slot)?;
    post_progress(scope, "markerless: fitting again", 0, 1);
    fit_and_post(scope, frame, [0.0, 0.0])
}

/// The markerless frame, once the markerless job made it.
fn frame_of(frame: &mut Option<MarkerlessFrame>) -> Result<&mut MarkerlessFrame, String> {
    frame.as_mut().ok_or_else(|| {
        "run 3 · Stereo & silhouettes first: its frame is what is outlined and fitted".into()
    })
}

/// Fits the frame with its switched-on types and posts `markerless` and the
/// views; `[render, observe]` are the timings so far, ms.
fn fit_and_post(
    scope: &DedicatedWorkerGlobalScope,
    state: &mut MarkerlessFrame,
    [render_ms, observe_ms]: [f64; 2],
) -> Result<(), String> {
    let before = now_ms(scope);
    let set = MarkerSet::standard(&state.model);
    let positions = set
        .seen_exactly(&state.model, &state.truth)
        .map_err(|e| e.to_string())?;
    let markers = MarkerObservations {
        set: &set,
        positions: &positions,
        sigma_m: 0.001,
    };
    let others: Vec<&dyn ObservationType> = if state.use_markers {
        vec![&markers]
    } else {
        vec![]
    };
    let solution = fit_frame(
        &state.model,
        &state.start,
        &state.observations,
        state.switches,
        &others,
        &MarkerlessConfig::default(),
        &FitConfig {
            pose_prior_rad: TRACKING_PRIOR_RAD,
            ..FitConfig::default()
        },
    )
    .map_err(|e| e.to_string())?;
    let timings = [render_ms, observe_ms, now_ms(scope) - before];
    let (message, cloud) = markerless_message(state, &solution, timings);
    state.fitted = Some(solution.state);
    post(scope, &Reply::Markerless(Box::new(message)));
    post_views(scope, &state.images, &cloud, &state.observations.outlines);
    Ok(())
}

/// [`crate::worker_protocol::Request::Outline`]: the sketch `points`
/// (camera `camera`'s pixels) refined to the edges of that view; without
/// them, the last fit's body projected into camera `camera` (every camera
/// when none is given) and its outline refined. Either way the outline
/// replaces the view's in the frame's observations, and one
/// [`Reply::Outline`] per camera gives its points and its errors against
/// the truth's outline.
pub(super) fn outline_job(
    scope: &DedicatedWorkerGlobalScope,
    slot: &mut Option<MarkerlessFrame>,
    camera: Option<usize>,
    points: Option<&[[f64; 2]]>,
) -> Result<(), String> {
    let sketch = points.map(sketch_points).transpose()?;
    let state = frame_of(slot)?;
    let count = state.cameras.len();
    let chosen: Vec<usize> = match (camera, &sketch) {
        (Some(c), _) if c >= count => {
            return Err(format!("no camera {c}: the rig has {count}"));
        }
        (Some(c), _) => vec![c],
        (None, Some(_)) => return Err("a sketch needs the camera it was drawn on".into()),
        (None, None) => (0..count).collect(),
    };
    let body = state.fitted.as_ref().unwrap_or(&state.start);
    let model_surface =
        BodySurface::new(&state.model, &body.shape, &body.pose).map_err(|e| e.to_string())?;
    for c in chosen {
        let started = now_ms(scope);
        let start = match &sketch {
            Some(points) => points.clone(),
            None => model_outline_start(&state.cameras[c], &model_surface)
                .map_err(|e| format!("camera {c}: the model's outline: {e}"))?,
        };
        let config = OutlineRefinement::default();
        let outline = refine_outline(&start, &state.images[c], &config)
            .map_err(|e| format!("camera {c}: the outline: {e}"))?;
        let refined_ms = now_ms(scope) - started;
        let camera = &state.cameras[c];
        let before = Snake::through(&start, &config.snake)
            .map(|s| outline_errors(&s, &state.truth_surface, camera))
            .ok();
        let after = outline_errors(&outline.snake, &state.truth_surface, camera);
        let message = Outline {
            camera: c,
            from: if sketch.is_some() {
                OutlineFrom::Sketch
            } else {
                OutlineFrom::Model
            },
            points: outline.points.iter().map(|p| [p.x, p.y]).collect(),
            iterations: outline.report.iterations,
            observed: outline.report.observed,
            samples: outline.report.samples,
            start_errors: before.as_ref().map(distances),
            errors: distances(&after),
            refine_ms: refined_ms,
        };
        state
            .rig
            .replace_outline(&mut state.observations, c, outline)
            .map_err(|e| e.to_string())?;
        post(scope, &Reply::Outline(Box::new(message)));
    }
    Ok(())
}

/// [`crate::worker_protocol::Request::RefineSkin`]: the complete model's
/// metaballs, initialised from the fitted body, refined against the
/// markerless frame's stereo attractors in its fitted pose
/// ([`solver::body::refine`]), and the skin built again from them. Posts
/// [`Reply::SkinRefined`]: the refinement's report and timings, then the
/// new skin as a [`Reply::Skin`] with the motion's joint frames (as after
/// the fit).
pub(super) fn refine_skin_job(
    scope: &DedicatedWorkerGlobalScope,
    slot: &mut Option<MarkerlessFrame>,
    last_fit: Option<&FittedBody>,
    skin_levels: usize,
) -> Result<(), String> {
    use solver::body::metaballs::MetaballBody;
    use solver::body::refine::{RefineConfig, SurfacePoints};
    use solver::body::skin::{SkinConfig, SkinMesh};
    let (_, poses) = last_fit.ok_or("fit a motion first")?;
    let state = frame_of(slot)?;
    let fitted = state
        .fitted
        .as_ref()
        .ok_or("the markerless frame has no fit yet")?;
    let started = now_ms(scope);
    post_progress(
        scope,
        "refining the metaballs against the stereo cloud",
        0,
        2,
    );
    let kinematics = state
        .model
        .forward(&fitted.shape, &fitted.pose)
        .map_err(|e| e.to_string())?;
    let points: Vec<_> = state
        .observations
        .attractors
        .iter()
        .map(|a| a.point_in_world)
        .collect();
    let mut body = MetaballBody::standard(&state.model, &fitted.shape);
    let report = body
        .refine_thickness(
            &[SurfacePoints {
                kinematics: &kinematics,
                points: &points,
            }],
            &RefineConfig::default(),
        )
        .map_err(|e| e.to_string())?;
    let refined = now_ms(scope);
    post_progress(scope, "building the refined skin", 1, 2);
    let config = SkinConfig {
        subdivision_levels: skin_levels,
        ..SkinConfig::default()
    };
    let skin =
        SkinMesh::build(&state.model, &fitted.shape, &body, &config).map_err(|e| e.to_string());
    let built = now_ms(scope);
    let skin = fitted::untangle_motion(scope, &state.model, skin, &fitted.shape, poses);
    post(
        scope,
        &Reply::SkinRefined(SkinRefined {
            iterations: report.iterations,
            points: report.points,
            rejected: report.rejected,
            rms_before_mm: report.rms_before_m * 1e3,
            rms_after_mm: report.rms_after_m * 1e3,
            refine_ms: refined - started,
            skin_ms: built - refined,
        }),
    );
    fitted::post_skin(scope, &state.model, &skin, &fitted.shape, poses);
    Ok(())
}

/// A sketch's points: `[x, y]` pixels, finite, at least four.
fn sketch_points(points: &[[f64; 2]]) -> Result<Vec<Point2<f64>>, String> {
    if let Some((k, p)) = points
        .iter()
        .enumerate()
        .find(|(_, p)| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(format!("points[{k}] {p:?} is not an [x, y] pixel pair"));
    }
    if points.len() < 4 {
        return Err(format!(
            "a sketch of {} points is too short: draw around the body",
            points.len()
        ));
    }
    Ok(points.iter().map(|&[x, y]| Point2::new(x, y)).collect())
}

fn distances(errors: &OutlineErrors) -> OutlineDistances {
    OutlineDistances {
        median_px: errors.median_px,
        p90_px: errors.p90_px,
        within_1px: errors.within_1px,
        count: errors.count,
    }
}

/// The [`Markerless`] reply: counts, the fit's errors against the truth,
/// timings (render, observe, fit, ms) and the thinned cloud (returned too).
fn markerless_message(
    state: &MarkerlessFrame,
    solution: &FitSolution,
    [render_ms, observe_ms, fit_ms]: [f64; 3],
) -> (Markerless, Vec<[f64; 3]>) {
    let (model, truth, observations) = (&state.model, &state.truth, &state.observations);
    let (rms, determined) = solver::fit::determined_angle_rms(model, &truth.pose, solution);
    let width_errors = model
        .joints
        .iter()
        .map(|j| WidthError {
            joint: j.name.clone(),
            percent: 100.0 * (solution.state.shape[j.width] - truth.shape[j.width])
                / truth.shape[j.width],
        })
        .collect();
    let every = observations
        .attractors
        .len()
        .div_ceil(SHOWN_ATTRACTORS)
        .max(1);
    let cloud: Vec<[f64; 3]> = observations
        .attractors
        .iter()
        .step_by(every)
        .map(|a| [a.point_in_world.x, a.point_in_world.y, a.point_in_world.z])
        .collect();
    let message = Markerless {
        frame: state.frame,
        attractors: observations.attractors.len(),
        rays: observations.rays.len(),
        pairs: observations
            .pairs
            .iter()
            .map(|p| StereoPair {
                cameras: [p.cameras.0, p.cameras.1],
                matched: p.counts.matched,
                searched: p.counts.searched,
            })
            .collect(),
        angle_rms_deg: rms,
        determined,
        width_errors,
        cost_by_type: solution
            .report
            .cost_by_type
            .iter()
            .map(|(name, count, cost)| TypeCost {
                name: name.clone(),
                count: *count,
                cost: *cost,
            })
            .collect(),
        render_ms,
        observe_ms,
        fit_ms,
        cloud: cloud.clone(),
    };
    (message, cloud)
}

/// The markerless views as a [`Reply::Set`]: the images, the cloud
/// (reprojected by the page) and per view its outline.
fn post_views(
    scope: &DedicatedWorkerGlobalScope,
    images: &[GrayImage],
    cloud: &[[f64; 3]],
    outlines: &[Vec<Point2<f64>>],
) {
    post_images(
        scope,
        0,
        images.iter().map(|_| Vec::new()).collect(),
        cloud.to_vec(),
        outlines
            .iter()
            .map(|o| o.iter().map(|p| [p.x, p.y]).collect())
            .collect(),
        images,
    );
}
