//! System calibration from a moving reference bar: from the bar's image
//! positions (and any tie points) to calibrated cameras, with no input beyond
//! the bar's length (section 2.2 of the paper).
//!
//! ## The chain
//!
//! 1. **Frames**: a frame counts for every camera that sees exactly the bar's
//!    two targets; a frame that fewer than two cameras see is skipped (and
//!    counted). Where the ends are labelled ([`BarObservations::ends_labelled`],
//!    a wand CSV's `pt1`, `pt2`) the labels are taken as given; where they are
//!    not (detected targets) every step finds the pairing.
//! 2. **Initial approximations** from every correspondence, the bar's ends
//!    and the tie points together ([`initial`]): camera pairs ranked by a view
//!    graph, the starting pair's relative orientation by RANSAC (essential
//!    matrix on normalised coordinates with known interiors, else the
//!    fundamental matrix and a principal distance search), resection of the
//!    others from every triangulated point with a pose refinement, the scale
//!    from the bar; the next pair is tried when one fails.
//! 3. **Bundle adjustment** ([`crate::bundle`]): first the exterior
//!    orientations and principal distances, then every free group, with the
//!    bar lengths as observations, the tie points as free points, a Huber loss
//!    and the wrong detections rejected. Between the passes the image σ is
//!    estimated from the residuals (corrected for the redundancy) and replaces
//!    the a-priori one where larger. Observations [`LEFT_OUT_THRESHOLDS`]
//!    thresholds off the initial approximations never enter; a radial
//!    distortion with `σ k₁` over [`WEAK_K1_SIGMA`] is held, with a warning; a
//!    position whose freely triangulated length is [`BAR_OUTLIER_SIGMAS`] of
//!    its σ off the bar's is dropped (an error along the epipolar line of its
//!    only two views, which the images cannot show).
//! 4. **World frame**: origin and axes of the first camera (camera frame:
//!    `x` right, `y` down, `z` forward), or the floor and axes from three
//!    reference points ([`WorldFrame`]).
//!
//! ## The report
//!
//! Besides the adjustment's own figures: easyWand's wand score
//! ([`WandScore`]: the bar triangulated freely with the final cameras, its
//! ill-conditioned positions left out and counted), reprojection RMS per
//! camera for bar ends and tie points apart, coverage, warnings, and the
//! [`CalibrationReport::doubts`] that keep a calibration from being called
//! good — with known interiors also the test of freeing the held principal
//! distances once.
//!
//! ## Failure
//!
//! Every way this chain can fail is a [`CalibrateError`] naming the problem:
//! a camera that sees neither the bar nor a tie point with another camera, a
//! bar kept in one plane, a bar length that is not positive, fewer
//! correspondences than a starting pair needs, or — per camera pair tried —
//! the counts it had and where it failed.

mod frames;
mod initial;
mod input;
mod problem;
mod report;

use nalgebra::{Point3, Rotation3, UnitQuaternion};
use rand::{SeedableRng, rngs::SmallRng};

use crate::bundle::{self, BundleConfig, IterationReport, ParameterGroups};
use crate::camera::{Camera, WorldFromCamera};
use frames::{check_tie_points, usable_frames};
pub use input::{BarObservations, CalibrateConfig, CalibrateError, ImageSize, WorldFrame};
use problem::{
    LEFT_OUT_THRESHOLDS, SIGMA_TO_THRESHOLD, SIGMA_UPDATE_RATIO, bundle_problem,
    initialisation_error, robust_sigma_px, used_observations, weak_distortion,
};
pub use report::BAR_OUTLIER_SIGMAS;
pub use report::{
    Calibration, CalibrationReport, CameraQuality, DOUBTFUL_PRINCIPAL_DISTANCE, DOUBTFUL_RMS_RATIO,
    DOUBTFUL_SIGMA0, DOUBTFUL_WAND_SCORE_PERCENT, HELD_MOVE_FRACTION, HELD_MOVE_SIGMAS,
    ILL_CONDITIONED_FACTOR, MIN_FREE_POSITIONS, UsedObservations, WandScore, errors_against_truth,
    free_lengths,
};
use report::{doubts, free_bar_lengths, held_interiors_that_move, quality_report};

impl From<&Camera> for ImageSize {
    fn from(camera: &Camera) -> Self {
        Self {
            name: camera.name.clone(),
            width_px: camera.width_px,
            height_px: camera.height_px,
        }
    }
}

/// Calibrates the cameras of `observations`; `progress` hears of every
/// iteration of the adjustment.
///
/// # Errors
/// See [`CalibrateError`]: each names what is wrong with the data.
#[allow(
    clippy::too_many_lines,
    reason = "the chain of the module documentation, step by step"
)]
pub fn calibrate(
    observations: &BarObservations,
    config: &CalibrateConfig,
    progress: &mut dyn FnMut(&IterationReport),
) -> Result<Calibration, CalibrateError> {
    let camera_count = observations.cameras.len();
    if !(config.bar_length_m > 0.0 && config.bar_length_m.is_finite()) {
        return Err(CalibrateError::BadBarLength(config.bar_length_m));
    }
    if camera_count < 2 {
        return Err(CalibrateError::TooFewCameras(camera_count));
    }
    if let Some(known) = &config.known_interiors
        && known.len() != camera_count
    {
        return Err(CalibrateError::InteriorCount {
            given: known.len(),
            cameras: camera_count,
        });
    }
    let frames = usable_frames(observations)?;
    check_tie_points(observations)?;
    let frames_skipped = observations.frames.len() - frames.len();
    for (camera, size) in observations.cameras.iter().enumerate() {
        let sees_bar = frames.iter().any(|f| f.views[camera].is_some());
        let sees_tie = observations
            .tie_points
            .iter()
            .any(|views| views[camera].is_some() && views.iter().flatten().count() >= 2);
        if !sees_bar && !sees_tie {
            return Err(CalibrateError::CameraNeverSeesBar {
                camera,
                name: size.name.clone(),
            });
        }
    }
    if frames.is_empty() {
        return Err(CalibrateError::NoScale);
    }
    let mut rng = SmallRng::seed_from_u64(config.seed);

    // 1–4. Initial approximations from every correspondence.
    let threshold_px = config
        .inlier_threshold_px
        .max(SIGMA_TO_THRESHOLD * config.bundle.image_sigma_px);
    let setup = initial::Setup {
        sizes: &observations.cameras,
        frames: &frames,
        labelled: observations.ends_labelled,
        tie_points: &observations.tie_points,
        known: config.known_interiors.as_deref(),
        threshold_px,
        ransac_samples: config.ransac_samples,
        bar_length_m: config.bar_length_m,
    };
    let start = initial::initialise(&setup, &mut rng)
        .map_err(|failures| initialisation_error(observations, &failures))?;

    // 5. The adjustment, exterior and principal distance first.
    let cap_px = LEFT_OUT_THRESHOLDS
        * threshold_px
        * if config.known_interiors.is_some() {
            1.0
        } else {
            4.0
        };
    let (mut problem, mut layout) =
        bundle_problem(observations, &frames, &start, config, cap_px, &[])?;
    if problem.bars.is_empty() {
        return Err(CalibrateError::NoScale);
    }
    let reference = 0;
    let staged = BundleConfig {
        free: ParameterGroups {
            principal_point: false,
            radial: false,
            radial_k3: false,
            decentring: false,
            affinity: false,
            ..config.bundle.free
        },
        reference_camera: reference,
        ..config.bundle
    };
    let first_pass = bundle::adjust(&problem, &staged, progress)?;
    problem.cameras = first_pass.cameras;
    problem.points = first_pass.points;
    // The a-priori σ is the user's guess: where the residuals say it is
    // larger, the robust loss and the thresholds follow the residuals.
    let sigma_estimate_px = robust_sigma_px(&first_pass.report, &problem, staged.free);
    let mut bundle_config = BundleConfig {
        reference_camera: reference,
        ..config.bundle
    };
    if sigma_estimate_px > SIGMA_UPDATE_RATIO * config.bundle.image_sigma_px {
        bundle_config.image_sigma_px = sigma_estimate_px;
    }
    let mut warnings = Vec::new();
    let mut solution = bundle::adjust(&problem, &bundle_config, progress)?;
    let weak = weak_distortion(&solution.report, &problem.cameras, bundle_config.free);
    if !weak.is_empty() {
        for (name, sigma_k1) in &weak {
            warnings.push(format!(
                "{name}: the data cannot determine the radial distortion (σ k1 {sigma_k1:.3}): held at its start value for every camera; add points near the image edges, or give the intrinsics"
            ));
        }
        bundle_config.free.radial = false;
        bundle_config.free.radial_k3 = false;
        solution = bundle::adjust(&problem, &bundle_config, progress)?;
    }
    // Wand positions whose rays, triangulated freely, disagree with the
    // wand's length: an error the images alone cannot show (along the
    // epipolar line of a position's only two views).
    let sigma_px = bundle_config.image_sigma_px.max(sigma_estimate_px);
    let inconsistent: Vec<usize> = free_bar_lengths(&problem, &solution, &layout.frame_of_bar)
        .into_iter()
        .filter(|(_, length, sigma)| {
            (length - config.bar_length_m).abs() > BAR_OUTLIER_SIGMAS * sigma * sigma_px
        })
        .map(|(frame, _, _)| frame)
        .collect();
    if !inconsistent.is_empty() && inconsistent.len() < layout.frame_of_bar.len() {
        (problem, layout) =
            bundle_problem(observations, &frames, &start, config, cap_px, &inconsistent)?;
        problem.cameras.clone_from(&solution.cameras);
        solution = bundle::adjust(&problem, &bundle_config, progress)?;
    }

    // 6. World frame.
    let first_pose = solution.cameras[reference].world_from_camera.0;
    let mut world_from_old = first_pose.inverse();
    if let WorldFrame::ThreePoints {
        origin,
        x_axis,
        plane,
    } = &config.world
    {
        let adjusted = |tie: usize| -> Result<Point3<f64>, CalibrateError> {
            let point = layout
                .tie_point_index
                .get(tie)
                .copied()
                .flatten()
                .filter(|&p| solution.report.dropped_points.binary_search(&p).is_err())
                .ok_or(CalibrateError::ReferencePointMissing(tie))?;
            Ok(world_from_old * solution.points[point])
        };
        let (origin, x_axis, plane) = (adjusted(*origin)?, adjusted(*x_axis)?, adjusted(*plane)?);
        let x = (x_axis - origin).try_normalize(1e-9);
        let in_plane = plane - origin;
        let z = x.and_then(|x| x.cross(&in_plane).try_normalize(1e-9));
        let (Some(x), Some(z)) = (x, z) else {
            return Err(CalibrateError::DegenerateWorldFrame);
        };
        let y = z.cross(&x);
        let rotation = Rotation3::from_basis_unchecked(&[x, y, z]);
        // world = Rᵀ (p_first − origin), p_first in the first camera's frame.
        let first_from_world = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(origin.coords),
            UnitQuaternion::from_rotation_matrix(&rotation),
        );
        world_from_old = first_from_world.inverse() * world_from_old;
    }
    let cameras: Vec<Camera> = solution
        .cameras
        .iter()
        .map(|camera| Camera {
            world_from_camera: WorldFromCamera(world_from_old * camera.world_from_camera.0),
            ..camera.clone()
        })
        .collect();
    let bar_ends = problem
        .bars
        .iter()
        .zip(&layout.frame_of_bar)
        .enumerate()
        .filter(|(bar, _)| !solution.report.dropped_bars.contains(bar))
        .map(|(_, (&[a, b], &frame))| {
            (
                frame,
                [
                    world_from_old * solution.points[a],
                    world_from_old * solution.points[b],
                ],
            )
        })
        .collect();

    let tie_points = layout
        .tie_point_index
        .iter()
        .map(|index| {
            index
                .filter(|&p| solution.report.dropped_points.binary_search(&p).is_err())
                .map(|p| world_from_old * solution.points[p])
        })
        .collect();
    let mut report = quality_report(
        observations,
        &problem,
        (layout.bar_points, &layout.frame_of_bar),
        &solution,
        (frames.len(), frames_skipped),
        start.description,
        config.bar_length_m,
    );
    report.left_out_observations = layout.left_out;
    report.inconsistent_positions = inconsistent;
    report.estimated_sigma_px = robust_sigma_px(&solution.report, &problem, bundle_config.free);
    let held_distortion = !warnings.is_empty();
    report.warnings.splice(0..0, warnings);
    report.doubts = doubts(&report, &solution, &problem, held_distortion);
    // Held principal distances are a hypothesis the data can test: freed
    // once from the solution, does any move by more than its σ allows?
    if config.known_interiors.is_some() && !bundle_config.free.principal_distance {
        let mut trial = problem.clone();
        trial.cameras.clone_from(&solution.cameras);
        trial.points.clone_from(&solution.points);
        let freed = BundleConfig {
            free: ParameterGroups {
                principal_distance: true,
                ..bundle_config.free
            },
            max_rejection_rounds: 0,
            ..bundle_config
        };
        if let Ok(test) = bundle::adjust(&trial, &freed, &mut |_| {}) {
            report
                .doubts
                .extend(held_interiors_that_move(&solution.cameras, &test));
        }
    }
    let used = used_observations(observations, &problem, &layout, &solution.report);
    Ok(Calibration {
        cameras,
        bar_ends,
        tie_points,
        used,
        report,
    })
}

#[cfg(test)]
mod tests;
