//! The bundle problem of a calibration: observations from the frames and
//! tie points, those far off the initial approximations left out, and the
//! robust σ and weak distortion read from an adjustment.

use std::fmt::Write as _;

use nalgebra::Point2;

use super::frames::{UsableFrame, reprojection_px};
use super::initial;
use super::input::{BarObservations, CalibrateConfig, CalibrateError};
use super::report::UsedObservations;
use crate::bundle::{BundleProblem, BundleReport, Observation, ParameterGroups};
use crate::camera::Camera;

/// The a-priori σ in pixels times this is the least inlier threshold of the
/// initial approximations (3 σ on the distance of a correspondence, whose two
/// points each carry σ).
pub(super) const SIGMA_TO_THRESHOLD: f64 = 4.25;
/// Observations this many inlier thresholds off the initial approximations
/// are left out of the adjustment from the start (reported).
pub(super) const LEFT_OUT_THRESHOLDS: f64 = 20.0;
/// The residuals' robust σ replaces the a-priori one when it is this much
/// larger.
pub(super) const SIGMA_UPDATE_RATIO: f64 = 1.2;
/// A radial distortion less certain than this (`σ k₁`, dimensionless) is not
/// determined by the data.
pub(super) const WEAK_K1_SIGMA: f64 = 0.03;

/// The robust σ of an image coordinate from an adjustment's residuals: the
/// median residual length over `√(2 ln 2)` (the median of a 2-D Gaussian's
/// radius), rejected observations left out, times `√(n / (n − u))` — the
/// residuals are smaller than the noise by the share of the `n` coordinates
/// that the `u` unknowns absorb (a point seen twice keeps a quarter of its
/// four coordinates' freedom).
pub(super) fn robust_sigma_px(
    report: &BundleReport,
    problem: &BundleProblem,
    free: ParameterGroups,
) -> f64 {
    let rejected: std::collections::HashSet<usize> =
        report.rejected_observations.iter().copied().collect();
    let mut lengths: Vec<f64> = report
        .residuals_px
        .iter()
        .enumerate()
        .filter(|(k, _)| !rejected.contains(k))
        .filter_map(|(_, r)| r.map(|r| r.norm()))
        .collect();
    if lengths.is_empty() {
        return 0.0;
    }
    lengths.sort_unstable_by(f64::total_cmp);
    let scale = lengths[lengths.len() / 2] / (2.0 * std::f64::consts::LN_2).sqrt();
    let coordinates = 2 * lengths.len() + problem.bars.len() - report.dropped_bars.len();
    let per_camera = free.mask(false).iter().filter(|f| **f).count();
    let unknowns = 3 * (problem.points.len() - report.dropped_points.len())
        + per_camera * problem.cameras.len();
    if coordinates <= unknowns {
        return scale;
    }
    scale * (coordinates as f64 / (coordinates - unknowns) as f64).sqrt()
}

/// Cameras whose radial distortion was free and came out undetermined
/// (`σ k₁` over [`WEAK_K1_SIGMA`], or no σ at all), with that σ.
pub(super) fn weak_distortion(
    report: &BundleReport,
    cameras: &[Camera],
    free: ParameterGroups,
) -> Vec<(String, f64)> {
    if !free.radial {
        return Vec::new();
    }
    report
        .cameras
        .iter()
        .zip(cameras)
        .filter_map(|(camera_report, camera)| {
            let sigma = camera_report.sigmas[9].unwrap_or(f64::INFINITY);
            (sigma > WEAK_K1_SIGMA || !sigma.is_finite()).then(|| (camera.name.clone(), sigma))
        })
        .collect()
}

/// The observations of `problem` the adjustment kept, in the input's layout.
pub(super) fn used_observations(
    observations: &BarObservations,
    problem: &BundleProblem,
    layout: &ProblemLayout,
    report: &BundleReport,
) -> UsedObservations {
    let camera_count = observations.cameras.len();
    let rejected: std::collections::HashSet<usize> =
        report.rejected_observations.iter().copied().collect();
    let mut ends: Vec<Vec<[Option<Point2<f64>>; 2]>> =
        vec![vec![[None, None]; camera_count]; observations.frames.len()];
    let mut tie_points = vec![vec![None; camera_count]; observations.tie_points.len()];
    let mut tie_of_point = std::collections::HashMap::new();
    for (tie, index) in layout.tie_point_index.iter().enumerate() {
        if let Some(index) = index {
            tie_of_point.insert(*index, tie);
        }
    }
    for (index, observation) in problem.observations.iter().enumerate() {
        if rejected.contains(&index)
            || report
                .dropped_points
                .binary_search(&observation.point)
                .is_ok()
        {
            continue;
        }
        if observation.point < layout.bar_points {
            let bar = observation.point / 2;
            if let Some(&frame) = layout.frame_of_bar.get(bar) {
                ends[frame][observation.camera][observation.point % 2] = Some(observation.uv_px);
            }
        } else if let Some(&tie) = tie_of_point.get(&observation.point) {
            tie_points[tie][observation.camera] = Some(observation.uv_px);
        }
    }
    UsedObservations {
        frames: ends
            .into_iter()
            .map(|views| views.into_iter().map(|[a, b]| Some([a?, b?])).collect())
            .collect(),
        tie_points,
    }
}

/// Where the adjustment's points came from.
pub(super) struct ProblemLayout {
    /// Per bar of the problem, its frame's index in the input.
    pub(super) frame_of_bar: Vec<usize>,
    /// Points `0..bar_points` are bar ends (bar `k`: `2k`, `2k + 1`).
    pub(super) bar_points: usize,
    /// Per input tie point, its index among the problem's points.
    pub(super) tie_point_index: Vec<Option<usize>>,
    /// Observations left out: more than the cap off the initial
    /// approximations.
    pub(super) left_out: usize,
}

/// The adjustment's problem from the initial approximations: every frame
/// with both ends triangulated as a bar, every triangulated tie point, and
/// every observation of them except those more than `cap_px` off; the
/// frames `excluded_frames` (input indices) left out.
pub(super) fn bundle_problem(
    observations: &BarObservations,
    frames: &[UsableFrame],
    start: &initial::Initial,
    config: &CalibrateConfig,
    cap_px: f64,
    excluded_frames: &[usize],
) -> Result<(BundleProblem, ProblemLayout), CalibrateError> {
    let mut left_out = 0;
    let mut frame_of_bar = Vec::new();
    let mut views = Vec::new();
    let mut ends = Vec::new();
    for (frame, r) in frames.iter().zip(&start.frames) {
        let Some(frame_ends) = r.ends else {
            continue;
        };
        if excluded_frames.contains(&frame.index) {
            continue;
        }
        let kept: Vec<Option<[Point2<f64>; 2]>> = r
            .ordered
            .iter()
            .zip(&start.cameras)
            .map(|(view, camera)| {
                let view = (*view)?;
                let off =
                    (0..2).any(|k| reprojection_px(camera, &frame_ends[k], &view[k]) > cap_px);
                if off {
                    left_out += 2;
                    None
                } else {
                    Some(view)
                }
            })
            .collect();
        if kept.iter().flatten().count() < 2 {
            continue;
        }
        frame_of_bar.push(frame.index);
        views.push(kept);
        ends.push(frame_ends);
    }
    let mut problem =
        BundleProblem::from_bar_views(start.cameras.clone(), &views, &ends, config.bar_length_m)?;
    let bar_points = problem.points.len();
    let mut tie_point_index = Vec::with_capacity(observations.tie_points.len());
    for (views, point) in observations.tie_points.iter().zip(&start.tie_points) {
        let Some(point) = point else {
            tie_point_index.push(None);
            continue;
        };
        let kept: Vec<(usize, Point2<f64>)> = views
            .iter()
            .enumerate()
            .filter_map(|(camera, uv)| Some((camera, (*uv)?)))
            .filter(|(camera, uv)| {
                let near = reprojection_px(&start.cameras[*camera], point, uv) <= cap_px;
                if !near {
                    left_out += 1;
                }
                near
            })
            .collect();
        if kept.len() < 2 {
            tie_point_index.push(None);
            continue;
        }
        let index = problem.points.len();
        problem.points.push(*point);
        for (camera, uv) in kept {
            problem.observations.push(Observation {
                camera,
                point: index,
                uv_px: uv,
            });
        }
        tie_point_index.push(Some(index));
    }
    Ok((
        problem,
        ProblemLayout {
            frame_of_bar,
            bar_points,
            tie_point_index,
            left_out,
        },
    ))
}

/// The error of a chain that no starting pair could begin.
pub(super) fn initialisation_error(
    observations: &BarObservations,
    failures: &[((usize, usize), initial::PairFailure)],
) -> CalibrateError {
    let name = |c: usize| observations.cameras[c].name.clone();
    if let Some(((a, b), initial::PairFailure::Planar)) = failures.first()
        && failures
            .iter()
            .all(|(_, f)| matches!(f, initial::PairFailure::Planar))
    {
        return CalibrateError::Planar {
            first: name(*a),
            second: name(*b),
        };
    }
    let too_few: Vec<usize> = failures
        .iter()
        .filter_map(|(_, f)| match f {
            initial::PairFailure::TooFew(count) => Some(*count),
            _ => None,
        })
        .collect();
    if too_few.len() == failures.len() {
        return CalibrateError::TooFewPositions {
            found: too_few.iter().copied().max().unwrap_or(0),
            needed: initial::MIN_PAIR_CORRESPONDENCES,
            context: "(wand ends and tie points) are shared by the best camera pair".into(),
        };
    }
    let mut attempts = String::new();
    for ((a, b), failure) in failures {
        let reason = match failure {
            initial::PairFailure::Planar => {
                "the points lie in one plane (a homography explains them)".to_owned()
            }
            initial::PairFailure::TooFew(count) => format!(
                "{count} shared correspondences, fewer than the {} needed",
                initial::MIN_PAIR_CORRESPONDENCES
            ),
            initial::PairFailure::Other(reason) => reason.clone(),
        };
        let _ = write!(attempts, "\n  {}–{}: {reason}", name(*a), name(*b));
    }
    CalibrateError::NoStartingPair { attempts }
}
