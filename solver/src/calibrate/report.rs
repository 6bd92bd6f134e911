//! What a calibration reports: per camera quality, the bar's free lengths
//! and wand score, the doubts that name what to re-record, and the
//! calibration with the observations it used.

use std::fmt::Write as _;

use nalgebra::{Point2, Point3, Vector3};

use super::initial;
use super::input::BarObservations;

use crate::bundle::{self, BundleProblem, BundleReport, BundleSolution};
use crate::camera::Camera;
use crate::intersect::{Ray, intersect};

/// Per camera quality figures.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraQuality {
    /// Camera name.
    pub name: String,
    /// Frames in which it saw the bar (used).
    pub frames: usize,
    /// Reprojection RMS per coordinate, pixels.
    pub rms_px: f64,
    /// Reprojection RMS per coordinate of the bar ends alone, pixels (`NaN`
    /// where it saw none).
    pub bar_rms_px: f64,
    /// Reprojection RMS per coordinate of the tie points alone, pixels
    /// (`NaN` where it saw none).
    pub tie_rms_px: f64,
    /// Tie point observations used.
    pub tie_observations: usize,
    /// Share of the image the bar covered: cells of an 8 × 6 grid with an
    /// observation, 0–1.
    pub coverage: f64,
    /// Observations rejected as wrong detections.
    pub rejected: usize,
}

/// What a calibration found and how good it is.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationReport {
    /// Frames used (seen by two or more cameras).
    pub frames_used: usize,
    /// Frames skipped (seen by fewer than two cameras).
    pub frames_skipped: usize,
    /// How the initial approximations were found.
    pub initialisation: String,
    /// Per camera.
    pub cameras: Vec<CameraQuality>,
    /// Mean adjusted bar length, metres.
    pub bar_mean_m: f64,
    /// Standard deviation of the adjusted bar lengths, metres (the "wand
    /// score" is this as a percentage of the length).
    pub bar_spread_m: f64,
    /// easyWand's wand score: the bar triangulated freely with the final
    /// cameras.
    pub wand_score: WandScore,
    /// Observations left out before the adjustment: far off the initial
    /// approximations (gross errors, mislabelled ends).
    pub left_out_observations: usize,
    /// Wand positions (input frame indices) dropped because their freely
    /// triangulated length disagreed with the wand's by more than
    /// [`BAR_OUTLIER_SIGMAS`] of its σ (an undetectable error in a view).
    pub inconsistent_positions: Vec<usize>,
    /// Robust σ of an image coordinate from the final adjustment's
    /// residuals, pixels (the first pass's estimate replaced the a-priori σ
    /// where it exceeded it).
    pub estimated_sigma_px: f64,
    /// The adjustment's own report (iterations, σ₀, parameter sigmas,
    /// rejections).
    pub bundle: BundleReport,
    /// Weak coverage or geometry, in words.
    pub warnings: Vec<String>,
    /// Why the calibration should not be trusted, in words; empty when it
    /// is good (see [`CalibrationReport::is_good`]).
    pub doubts: Vec<String>,
}

impl CalibrationReport {
    /// Whether nothing speaks against the calibration: the adjustment
    /// converged, its σ₀ is near 1 with the estimated image σ, no camera
    /// fits much worse than the others or has a free principal distance less
    /// certain than [`DOUBTFUL_PRINCIPAL_DISTANCE`], no distortion had to be
    /// held, held principal distances fit the data, and at least
    /// [`MIN_FREE_POSITIONS`] positions give a wand score under
    /// [`DOUBTFUL_WAND_SCORE_PERCENT`].
    #[must_use]
    pub fn is_good(&self) -> bool {
        self.doubts.is_empty()
    }
}

/// Calibrated cameras with their report.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The cameras, in the input's order, world frame as configured.
    pub cameras: Vec<Camera>,
    /// The adjusted bar ends per frame used (world frame), in frame order.
    pub bar_ends: Vec<(usize, [Point3<f64>; 2])>,
    /// The adjusted tie points (world frame); `None` for those seen in fewer
    /// than two views or rejected.
    pub tie_points: Vec<Option<Point3<f64>>>,
    /// The observations the adjustment kept (not left out, rejected or
    /// dropped): per input frame, per camera the view of both ends in the
    /// order of [`Self::bar_ends`]; per tie point, per camera.
    pub used: UsedObservations,
    /// Quality.
    pub report: CalibrationReport,
}

/// The observations a calibration used, in the input's layout.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UsedObservations {
    /// Per input frame, per camera: the two ends where both were used.
    pub frames: Vec<Vec<Option<[Point2<f64>; 2]>>>,
    /// Per input tie point, per camera: its image position where used.
    pub tie_points: Vec<Vec<Option<Point2<f64>>>>,
}

impl Calibration {
    /// The mean of the adjusted bar ends (world frame): the middle of the
    /// calibrated volume; `None` without bar positions.
    #[must_use]
    pub fn wand_centre(&self) -> Option<Point3<f64>> {
        if self.bar_ends.is_empty() {
            return None;
        }
        let sum = self
            .bar_ends
            .iter()
            .flat_map(|(_, ends)| ends.iter().map(|p| p.coords))
            .sum::<Vector3<f64>>();
        Some(Point3::from(sum / (2 * self.bar_ends.len()) as f64))
    }

    /// The report in words and tables, a line each starting
    /// `calibrate: ` (as the command line prints it and the app shows it).
    #[must_use]
    #[allow(
        clippy::too_many_lines,
        reason = "the report's lines in the order they are printed"
    )]
    pub fn report_text(&self, bar_length_m: f64) -> String {
        let calibration = self;
        let report = &calibration.report;
        let mut text = String::new();
        let _ = writeln!(text, "calibrate: {}", report.initialisation);
        let _ = writeln!(
            text,
            "calibrate: {} frames used, {} skipped (seen by fewer than two cameras); {} iterations, {:?}; σ₀ {:.3}",
            report.frames_used,
            report.frames_skipped,
            report.bundle.iterations,
            report.bundle.termination,
            report.bundle.sigma0
        );
        let score = &report.wand_score;
        let _ = writeln!(
            text,
            "calibrate: wand score {:.3} % (easyWand's measure: the bar triangulated freely from {} positions, {:.3} mm ± {:.3} mm; {} ill-conditioned positions left out, {:.3} % with them)",
            score.percent(),
            score.frames.len(),
            score.mean_m * 1e3,
            score.spread_m * 1e3,
            score.ill_conditioned.len(),
            score.all_percent()
        );
        let _ = writeln!(
            text,
            "calibrate: adjusted bar length {:.3} mm ± {:.3} mm ({:.3} % of {:.1} mm, the length imposed with its σ)",
            report.bar_mean_m * 1e3,
            report.bar_spread_m * 1e3,
            report.bar_spread_m / bar_length_m * 100.0,
            bar_length_m * 1e3
        );
        let _ = writeln!(
            text,
            "calibrate: image σ estimated {:.2} px from the residuals; {} observations left out before the adjustment (far off the initial approximations); {} wand positions dropped (their rays disagree with the wand's length by over {BAR_OUTLIER_SIGMAS} σ)",
            report.estimated_sigma_px,
            report.left_out_observations,
            report.inconsistent_positions.len()
        );
        let _ = writeln!(
            text,
            "calibrate: {:<10} {:>6} {:>9} {:>9} {:>9} {:>9} {:>8}  {:>10} {:>9} {:>9} {:>10} {:>10}",
            "camera",
            "frames",
            "RMS px",
            "bar px",
            "tie px",
            "coverage",
            "rejected",
            "c px",
            "u0 px",
            "v0 px",
            "k1",
            "k2"
        );
        for (quality, (camera, bundle)) in report
            .cameras
            .iter()
            .zip(calibration.cameras.iter().zip(&report.bundle.cameras))
        {
            let interior = &camera.interior;
            let sigma = |k: usize| {
                bundle.sigmas[k].map_or_else(|| "held".to_owned(), |s| format!("±{s:.2e}"))
            };
            let _ = writeln!(
                text,
                "calibrate: {:<10} {:>6} {:>9.4} {:>9.4} {:>9.4} {:>8.0}% {:>8}  {:>10.2} {:>9.2} {:>9.2} {:>10.5} {:>10.5}",
                quality.name,
                quality.frames,
                quality.rms_px,
                quality.bar_rms_px,
                quality.tie_rms_px,
                quality.coverage * 100.0,
                quality.rejected,
                interior.principal_distance_px,
                interior.principal_point_px.x,
                interior.principal_point_px.y,
                interior.distortion.k1,
                interior.distortion.k2
            );
            let _ = writeln!(
                text,
                "calibrate: {:<10} {:>66}  {:>10} {:>9} {:>9} {:>10} {:>10}",
                "",
                "σ",
                sigma(6),
                sigma(7),
                sigma(8),
                sigma(9),
                sigma(10)
            );
        }
        if !report.bundle.rejected_observations.is_empty() {
            let _ = writeln!(
                text,
                "calibrate: {} observations rejected as wrong detections, {} bar positions dropped",
                report.bundle.rejected_observations.len(),
                report.bundle.dropped_bars.len()
            );
        }
        for warning in &report.warnings {
            let _ = writeln!(text, "calibrate: warning: {warning}");
        }
        if report.is_good() {
            let _ = writeln!(text, "calibrate: verdict: good");
        } else {
            let _ = writeln!(
                text,
                "calibrate: verdict: doubtful — {}",
                report.doubts.join("; ")
            );
        }
        text
    }
}

/// How far `found` cameras are from `truth`, the truth moved into its first
/// camera's frame (the default world frame): per camera the principal
/// distance's relative error and the projection centre's distance, metres.
#[must_use]
pub fn errors_against_truth(found: &[Camera], truth: &[Camera]) -> Vec<(f64, f64)> {
    let Some(first) = truth.first() else {
        return Vec::new();
    };
    let first_from_world = first.world_from_camera.0.inverse();
    found
        .iter()
        .zip(truth)
        .map(|(f, t)| {
            let c = (f.interior.principal_distance_px - t.interior.principal_distance_px).abs()
                / t.interior.principal_distance_px;
            let centre = (f.world_from_camera.centre_in_world()
                - first_from_world * t.world_from_camera.centre_in_world())
            .norm();
            (c, centre)
        })
        .collect()
}

/// easyWand's wand score with its conditioning.
///
/// Each end of each position is triangulated freely (the bar length not
/// imposed) from its rays, with the covariance of [`intersect`] for rays of
/// 1 px: the length's standard deviation `σ_L = √(dᵀ (Σ_A + Σ_B) d)` (`d`
/// the bar's direction) says how well the rays fix it. A position whose
/// `σ_L` exceeds [`ILL_CONDITIONED_FACTOR`] times the median (the bar along
/// an epipolar plane of its only two views) measures the rays' geometry, not
/// the cameras: it is left out of the score and counted.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WandScore {
    /// Mean of the scored lengths, metres.
    pub mean_m: f64,
    /// Standard deviation of the scored lengths, metres.
    pub spread_m: f64,
    /// The scored positions (frame indices of the input).
    pub frames: Vec<usize>,
    /// Their free lengths, metres (for a histogram).
    pub lengths_m: Vec<f64>,
    /// The positions left out as ill-conditioned (frame indices).
    pub ill_conditioned: Vec<usize>,
    /// Mean and standard deviation over every position, metres.
    pub all_mean_m: f64,
    /// Standard deviation over every position, metres.
    pub all_spread_m: f64,
}

impl WandScore {
    /// The score in percent: `100 · spread / mean`.
    #[must_use]
    pub fn percent(&self) -> f64 {
        self.spread_m / self.mean_m * 100.0
    }

    /// The score over every position, ill-conditioned ones included, percent.
    #[must_use]
    pub fn all_percent(&self) -> f64 {
        self.all_spread_m / self.all_mean_m * 100.0
    }

    /// The score of freely triangulated positions `(frame, length m, σ_L
    /// m)`.
    #[must_use]
    pub fn of_lengths(lengths: &[(usize, f64, f64)]) -> Self {
        let mut sigmas: Vec<f64> = lengths.iter().map(|l| l.2).collect();
        sigmas.sort_unstable_by(f64::total_cmp);
        let limit = sigmas
            .get(sigmas.len() / 2)
            .map_or(f64::INFINITY, |median| ILL_CONDITIONED_FACTOR * median);
        let (kept, ill): (Vec<&(usize, f64, f64)>, Vec<_>) =
            lengths.iter().partition(|l| l.2 <= limit);
        let (mean_m, spread_m) = mean_and_deviation(&kept.iter().map(|l| l.1).collect::<Vec<_>>());
        let (all_mean_m, all_spread_m) =
            mean_and_deviation(&lengths.iter().map(|l| l.1).collect::<Vec<_>>());
        Self {
            mean_m,
            spread_m,
            frames: kept.iter().map(|l| l.0).collect(),
            lengths_m: kept.iter().map(|l| l.1).collect(),
            ill_conditioned: ill.iter().map(|l| l.0).collect(),
            all_mean_m,
            all_spread_m,
        }
    }
}

/// A position whose length the rays fix this many times worse than the
/// median is ill-conditioned.
pub const ILL_CONDITIONED_FACTOR: f64 = 4.0;

/// A bar triangulated freely from its two ends' rays: its length and that
/// length's standard deviation for rays of 1 px, metres.
pub(super) fn free_length(end_rays: [&[Ray]; 2]) -> Option<(f64, f64)> {
    let a = intersect(end_rays[0]).ok()?;
    let b = intersect(end_rays[1]).ok()?;
    let difference = a.point_in_world - b.point_in_world;
    let length = difference.norm();
    let direction = difference.try_normalize(f64::MIN_POSITIVE)?;
    let variance = direction.dot(&((a.covariance_m2 + b.covariance_m2) * direction));
    Some((length, variance.max(0.0).sqrt()))
}

/// Per frame (per camera the two ends in a common order, or `None`) its
/// free length through `cameras` and that length's σ for 1 px rays, metres
/// (see [`WandScore`]); `None` for a frame not seen in two views.
#[must_use]
pub fn free_lengths(
    cameras: &[Camera],
    frames: &[Vec<Option<[Point2<f64>; 2]>>],
) -> Vec<Option<(f64, f64)>> {
    frames
        .iter()
        .map(|views| {
            let rays = |k: usize| -> Vec<Ray> {
                views
                    .iter()
                    .zip(cameras)
                    .filter_map(|(view, camera)| Ray::from_image(camera, &(*view)?[k], 1.0))
                    .collect()
            };
            free_length([&rays(0), &rays(1)])
        })
        .collect()
}

/// Per camera figures, bar statistics and warnings.
#[allow(
    clippy::too_many_lines,
    reason = "per camera figures, then the bar's, then the warnings, as reported"
)]
pub(super) fn quality_report(
    observations: &BarObservations,
    problem: &BundleProblem,
    (bar_points, frame_of_bar): (usize, &[usize]),
    solution: &BundleSolution,
    (frames_used, frames_skipped): (usize, usize),
    initialisation: String,
    bar_length_m: f64,
) -> CalibrationReport {
    let bundle = &solution.report;
    let mut warnings = Vec::new();
    let rejected: std::collections::HashSet<usize> =
        bundle.rejected_observations.iter().copied().collect();
    let cameras: Vec<CameraQuality> = observations
        .cameras
        .iter()
        .enumerate()
        .map(|(c, size)| {
            let mut frames = std::collections::HashSet::new();
            // Sums of squared residuals and counts: bar ends, tie points.
            let mut sums = [(0.0, 0_usize); 2];
            let used = problem
                .observations
                .iter()
                .enumerate()
                .filter(|(index, o)| o.camera == c && !rejected.contains(index));
            for (index, observation) in used.clone() {
                let tie = usize::from(observation.point >= bar_points);
                if tie == 0 {
                    frames.insert(observation.point / 2);
                }
                if let Some(Some(r)) = bundle.residuals_px.get(index) {
                    sums[tie].0 += r.norm_squared();
                    sums[tie].1 += 1;
                }
            }
            let rms = |(sum, count): (f64, usize)| {
                if count == 0 {
                    f64::NAN
                } else {
                    (sum / (2 * count) as f64).sqrt()
                }
            };
            let coverage = initial::coverage(used.map(|(_, o)| o.uv_px), size);
            if coverage < WEAK_COVERAGE {
                warnings.push(format!(
                    "{}: the bar and tie points covered {:.0} % of the image; move the bar nearer the edges and corners, or the distortion is poorly determined there",
                    size.name,
                    coverage * 100.0
                ));
            }
            let report = &bundle.cameras[c];
            if let Some(sigma) = report.sigmas[6] {
                let relative = sigma / problem.cameras[c].interior.principal_distance_px;
                if relative > WEAK_PRINCIPAL_DISTANCE {
                    warnings.push(format!(
                        "{}: principal distance uncertain by {:.2} %: move the bar through more depth",
                        size.name,
                        relative * 100.0
                    ));
                }
            }
            CameraQuality {
                name: size.name.clone(),
                frames: frames.len(),
                rms_px: report.rms_px,
                bar_rms_px: rms(sums[0]),
                tie_rms_px: rms(sums[1]),
                tie_observations: sums[1].1,
                coverage,
                rejected: report.rejected,
            }
        })
        .collect();
    let lengths: Vec<f64> = bundle.bar_lengths_m.iter().flatten().copied().collect();
    let (bar_mean_m, bar_spread_m) = mean_and_deviation(&lengths);
    if bar_spread_m / bar_length_m > WEAK_BAR_SPREAD {
        warnings.push(format!(
            "the bar length varies by {:.2} % of its length: check for wrong detections or a bar that bends",
            bar_spread_m / bar_length_m * 100.0
        ));
    }
    let wand_score = WandScore::of_lengths(&free_bar_lengths(problem, solution, frame_of_bar));
    if wand_score.frames.len() < MIN_FREE_POSITIONS {
        warnings.push(format!(
            "only {} bar positions could be triangulated freely and well: the wand score says little",
            wand_score.frames.len()
        ));
    }
    if bundle.termination != bundle::Termination::Converged {
        warnings.push(format!(
            "the adjustment ended without converging: {:?}",
            bundle.termination
        ));
    }
    CalibrationReport {
        frames_used,
        frames_skipped,
        initialisation,
        cameras,
        bar_mean_m,
        bar_spread_m,
        wand_score,
        left_out_observations: 0,
        inconsistent_positions: Vec::new(),
        estimated_sigma_px: 0.0,
        bundle: bundle.clone(),
        warnings,
        doubts: Vec::new(),
    }
}

/// Why a calibration should not be trusted (see
/// [`CalibrationReport::is_good`]).
pub(super) fn doubts(
    report: &CalibrationReport,
    solution: &BundleSolution,
    problem: &BundleProblem,
    held_distortion: bool,
) -> Vec<String> {
    let mut doubts = Vec::new();
    let bundle = &solution.report;
    if bundle.termination != bundle::Termination::Converged {
        doubts.push(format!(
            "the adjustment did not converge ({:?})",
            bundle.termination
        ));
    }
    if bundle.sigma0 > DOUBTFUL_SIGMA0 {
        doubts.push(format!(
            "σ₀ {:.2}: the residuals are {:.1} times what the estimated image σ allows (a lens or a camera the model does not fit)",
            bundle.sigma0, bundle.sigma0
        ));
    }
    let score = &report.wand_score;
    if score.frames.len() < MIN_FREE_POSITIONS {
        doubts.push(format!(
            "only {} wand positions could be triangulated freely and well (at least {MIN_FREE_POSITIONS} are needed to judge)",
            score.frames.len()
        ));
    } else if score.percent().is_nan() || score.percent() > DOUBTFUL_WAND_SCORE_PERCENT {
        doubts.push(format!(
            "wand score {:.2} % (over {DOUBTFUL_WAND_SCORE_PERCENT} %)",
            score.percent()
        ));
    }
    let mut rms: Vec<f64> = report.cameras.iter().map(|c| c.rms_px).collect();
    rms.sort_unstable_by(f64::total_cmp);
    let median_rms = rms.get(rms.len() / 2).copied().unwrap_or(0.0);
    for camera in &report.cameras {
        if camera.rms_px > DOUBTFUL_RMS_RATIO * median_rms {
            doubts.push(format!(
                "{} fits {:.1} times worse than the median camera ({:.2} px against {:.2} px)",
                camera.name,
                camera.rms_px / median_rms,
                camera.rms_px,
                median_rms
            ));
        }
    }
    // Datum-free: a camera's centre is uncertain relative to the first
    // camera's fixed frame, which says nothing of the rig itself; its
    // principal distance's σ, where free, does.
    for (camera, camera_report) in problem.cameras.iter().zip(&bundle.cameras) {
        if let Some(sigma) = camera_report.sigmas[6] {
            let relative = sigma / camera.interior.principal_distance_px;
            if relative > DOUBTFUL_PRINCIPAL_DISTANCE {
                doubts.push(format!(
                    "{}'s principal distance is uncertain by {:.2} % (over {:.0} %)",
                    camera.name,
                    relative * 100.0,
                    DOUBTFUL_PRINCIPAL_DISTANCE * 100.0
                ));
            }
        }
    }
    if held_distortion {
        doubts.push("the radial distortion had to be held (see the warnings)".into());
    }
    doubts
}

/// The cameras whose held principal distance moves, when freed, by more
/// than [`HELD_MOVE_SIGMAS`] of its σ and [`HELD_MOVE_FRACTION`] of itself.
pub(super) fn held_interiors_that_move(held: &[Camera], freed: &BundleSolution) -> Vec<String> {
    held.iter()
        .zip(&freed.cameras)
        .zip(&freed.report.cameras)
        .filter_map(|((held, free), report)| {
            let (c_held, c_free) = (
                held.interior.principal_distance_px,
                free.interior.principal_distance_px,
            );
            let sigma = report.sigmas[6]?;
            let moved = (c_free - c_held).abs();
            (moved > HELD_MOVE_SIGMAS * sigma && moved > HELD_MOVE_FRACTION * c_held).then(|| {
                format!(
                    "{}: the given principal distance {c_held:.1} px does not fit the data, which puts it at {c_free:.1} ± {sigma:.1} px (wrong intrinsics, or a lens refocused since)",
                    held.name
                )
            })
        })
        .collect()
}

/// A held parameter that moves by more than this many σ when freed does not
/// fit the data…
pub const HELD_MOVE_SIGMAS: f64 = 4.0;
/// …when it also moves by more than this fraction of itself.
pub const HELD_MOVE_FRACTION: f64 = 0.005;

/// A σ₀ above this says the model does not explain the residuals.
pub const DOUBTFUL_SIGMA0: f64 = 2.0;
/// A wand score above this, percent, is doubtful (easyWand users aim for
/// well under 1 %).
pub const DOUBTFUL_WAND_SCORE_PERCENT: f64 = 1.0;
/// A camera whose RMS is this many times the median camera's fits worse.
pub const DOUBTFUL_RMS_RATIO: f64 = 2.0;
/// A principal distance less certain than this fraction is doubtful.
pub const DOUBTFUL_PRINCIPAL_DISTANCE: f64 = 0.01;

/// The mean and standard deviation of `values` (`NaN` for none).
pub(super) fn mean_and_deviation(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let count = values.len() as f64;
    let mean = values.iter().sum::<f64>() / count;
    let variance = values.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / count;
    (mean, variance.sqrt())
}

/// Per bar kept by the adjustment, its frame, its length with each end
/// triangulated from its unrejected rays through the final cameras alone
/// (easyWand's wand score: the bar length not imposed) and that length's σ
/// for 1 px rays.
pub(super) fn free_bar_lengths(
    problem: &BundleProblem,
    solution: &BundleSolution,
    frame_of_bar: &[usize],
) -> Vec<(usize, f64, f64)> {
    let rejected: std::collections::HashSet<usize> = solution
        .report
        .rejected_observations
        .iter()
        .copied()
        .collect();
    let mut rays: Vec<Vec<Ray>> = vec![Vec::new(); problem.points.len()];
    for (index, observation) in problem.observations.iter().enumerate() {
        if rejected.contains(&index) {
            continue;
        }
        if let Some(ray) = Ray::from_image(
            &solution.cameras[observation.camera],
            &observation.uv_px,
            1.0,
        ) {
            rays[observation.point].push(ray);
        }
    }
    problem
        .bars
        .iter()
        .zip(frame_of_bar)
        .enumerate()
        .filter(|(bar, _)| !solution.report.dropped_bars.contains(bar))
        .filter_map(|(_, (&[a, b], &frame))| {
            let (length, sigma) = free_length([&rays[a], &rays[b]])?;
            Some((frame, length, sigma))
        })
        .collect()
}

/// Fewer freely triangulated positions than this make the wand score weak.
pub const MIN_FREE_POSITIONS: usize = 10;

/// Below this share of grid cells the coverage is weak.
pub(super) const WEAK_COVERAGE: f64 = 0.5;
/// A principal distance less certain than this fraction is weak.
pub(super) const WEAK_PRINCIPAL_DISTANCE: f64 = 0.005;
/// A bar spread above this fraction of its length is suspicious.
pub(super) const WEAK_BAR_SPREAD: f64 = 0.002;

/// A wand position whose free length is this many of its σ from the wand's
/// length is dropped.
pub const BAR_OUTLIER_SIGMAS: f64 = 5.0;
