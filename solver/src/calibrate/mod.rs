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

use std::fmt::Write as _;

use nalgebra::{Matrix3, Point2, Point3, Rotation3, UnitQuaternion, Vector3};
use rand::{SeedableRng, rngs::SmallRng};
use thiserror::Error;

use crate::bundle::{
    self, BundleConfig, BundleError, BundleProblem, BundleReport, BundleSolution, IterationReport,
    Observation, ParameterGroups,
};
use crate::camera::{Camera, Interior, WorldFromCamera};
use crate::intersect::{Ray, intersect};
use crate::orient::{homography_dlt, sampson_px2};

mod initial;

/// A camera's name and image size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ImageSize {
    /// Camera name.
    pub name: String,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
}

impl From<&Camera> for ImageSize {
    fn from(camera: &Camera) -> Self {
        Self {
            name: camera.name.clone(),
            width_px: camera.width_px,
            height_px: camera.height_px,
        }
    }
}

/// The bar's image positions: per frame, per camera, its two targets (either
/// order) or `None`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BarObservations {
    /// The cameras.
    pub cameras: Vec<ImageSize>,
    /// Per frame, per camera.
    pub frames: Vec<Vec<Option<[Point2<f64>; 2]>>>,
    /// Tie points of unknown position (background points, reference points):
    /// per point, per camera its image position or `None`; those seen in two
    /// or more views join the adjustment.
    pub tie_points: Vec<Vec<Option<Point2<f64>>>>,
    /// Whether the first target of every view is the same end of the bar in
    /// every camera (a wand CSV's `pt1`, `pt2`); `false` where targets were
    /// detected and which is which is unknown.
    pub ends_labelled: bool,
}

/// How the world frame is placed after the adjustment.
#[derive(Clone, Debug, PartialEq)]
pub enum WorldFrame {
    /// The first camera's frame (`x` right, `y` down, `z` forward).
    FirstCamera,
    /// Three tie points (indices into [`BarObservations::tie_points`]), as
    /// adjusted: `origin` at the origin, `x_axis` on the `+x` axis, `plane` in
    /// the `x-y` plane on the side of `+y`, `z` up (right-handed) — e.g. marks
    /// on the floor, as Argus' axis points.
    ThreePoints {
        /// The origin.
        origin: usize,
        /// A point on `+x`.
        x_axis: usize,
        /// A point in the `x-y` plane, `+y` side.
        plane: usize,
    },
}

/// Settings of [`calibrate`].
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrateConfig {
    /// The bar's length, metres.
    pub bar_length_m: f64,
    /// The adjustment's settings (free groups, σ, robustness).
    pub bundle: BundleConfig,
    /// Known interior orientations, one per camera (held unless freed in
    /// [`BundleConfig::free`]).
    pub known_interiors: Option<Vec<Interior>>,
    /// RANSAC samples for the relative orientation and each resection.
    pub ransac_samples: usize,
    /// Largest distance of an inlier from its epipolar line or projection,
    /// pixels.
    pub inlier_threshold_px: f64,
    /// Seed of the RANSAC samples (the result is deterministic).
    pub seed: u64,
    /// Where the world frame goes.
    pub world: WorldFrame,
}

impl Default for CalibrateConfig {
    fn default() -> Self {
        Self {
            bar_length_m: 0.5,
            bundle: BundleConfig::default(),
            known_interiors: None,
            ransac_samples: 300,
            inlier_threshold_px: 3.0,
            seed: 1998,
            world: WorldFrame::FirstCamera,
        }
    }
}

/// Why a calibration could not be made.
#[derive(Debug, Error, PartialEq)]
pub enum CalibrateError {
    /// The bar length is not a positive length.
    #[error("the bar length {0} m is not a positive length")]
    BadBarLength(f64),
    /// Fewer than two cameras.
    #[error("{0} camera(s): a calibration needs two or more")]
    TooFewCameras(usize),
    /// A frame with the wrong number of cameras, or a non-finite coordinate.
    #[error("frame {frame}: {reason}")]
    BadFrame {
        /// The frame.
        frame: usize,
        /// What is wrong.
        reason: String,
    },
    /// A camera that sees the bar in no usable frame.
    #[error(
        "camera {camera} ({name}) sees neither the bar nor a tie point together with another camera"
    )]
    CameraNeverSeesBar {
        /// The camera.
        camera: usize,
        /// Its name.
        name: String,
    },
    /// Too few bar positions for the unknowns.
    #[error("{found} usable correspondences {context}; at least {needed} are needed")]
    TooFewPositions {
        /// Positions found.
        found: usize,
        /// Positions needed.
        needed: usize,
        /// Where.
        context: String,
    },
    /// The bar stayed in one plane.
    #[error(
        "the bar positions seen by {first} and {second} lie in one plane (a homography explains them): move the bar through the depth of the volume"
    )]
    Planar {
        /// First camera name.
        first: String,
        /// Second camera name.
        second: String,
    },
    /// No bar position seen (or triangulated) in two or more views: nothing
    /// gives the scale.
    #[error(
        "no bar position is seen by two or more cameras (or none could be triangulated): the bar gives the scale"
    )]
    NoScale,
    /// No camera pair could start the reconstruction.
    #[error(
        "no camera pair starts a reconstruction; per pair tried:{attempts}\nthe data lacks correspondences shared by the cameras: add background points seen by two or more cameras (tie points), or wand frames seen by three or more"
    )]
    NoStartingPair {
        /// Per pair tried, a line with its counts and why it failed.
        attempts: String,
    },
    /// Known interiors given for the wrong number of cameras.
    #[error("{given} known interior orientations for {cameras} cameras")]
    InteriorCount {
        /// Given.
        given: usize,
        /// Cameras.
        cameras: usize,
    },
    /// The three reference points of the world frame are (nearly) on one line.
    #[error("the three reference points of the world frame are (nearly) on one line")]
    DegenerateWorldFrame,
    /// A reference point of the world frame is not among the adjusted tie
    /// points.
    #[error(
        "reference point {0} of the world frame was not seen in two views (or is not a tie point)"
    )]
    ReferencePointMissing(usize),
    /// A tie point with the wrong number of views or a non-finite coordinate.
    #[error("tie point {point}: {reason}")]
    BadTiePoint {
        /// The point.
        point: usize,
        /// What is wrong.
        reason: String,
    },
    /// The adjustment refused the problem.
    #[error("bundle adjustment: {0}")]
    Bundle(#[from] BundleError),
}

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
fn free_length(end_rays: [&[Ray]; 2]) -> Option<(f64, f64)> {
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

/// A pairing of every view's ends: its capped reprojection error, the views
/// in that order and the ends triangulated from them.
type ScoredPairing = (f64, Vec<[Point2<f64>; 2]>, [Point3<f64>; 2]);

/// A frame usable for calibration: its index and per camera the two targets.
#[derive(Clone, Debug)]
struct UsableFrame {
    index: usize,
    views: Vec<Option<[Point2<f64>; 2]>>,
}

/// A reconstructed frame: the two ends (in a common order) and per camera
/// the targets in that order.
#[derive(Clone, Debug)]
struct Reconstructed {
    ends: Option<[Point3<f64>; 2]>,
    ordered: Vec<Option<[Point2<f64>; 2]>>,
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
        bundle_problem(observations, &frames, &start, config, cap_px, &[]);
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
            bundle_problem(observations, &frames, &start, config, cap_px, &inconsistent);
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

/// The a-priori σ in pixels times this is the least inlier threshold of the
/// initial approximations (3 σ on the distance of a correspondence, whose two
/// points each carry σ).
const SIGMA_TO_THRESHOLD: f64 = 4.25;
/// Observations this many inlier thresholds off the initial approximations
/// are left out of the adjustment from the start (reported).
const LEFT_OUT_THRESHOLDS: f64 = 20.0;
/// The residuals' robust σ replaces the a-priori one when it is this much
/// larger.
const SIGMA_UPDATE_RATIO: f64 = 1.2;
/// A wand position whose free length is this many of its σ from the wand's
/// length is dropped.
pub const BAR_OUTLIER_SIGMAS: f64 = 5.0;
/// A radial distortion less certain than this (`σ k₁`, dimensionless) is not
/// determined by the data.
const WEAK_K1_SIGMA: f64 = 0.03;

/// The robust σ of an image coordinate from an adjustment's residuals: the
/// median residual length over `√(2 ln 2)` (the median of a 2-D Gaussian's
/// radius), rejected observations left out, times `√(n / (n − u))` — the
/// residuals are smaller than the noise by the share of the `n` coordinates
/// that the `u` unknowns absorb (a point seen twice keeps a quarter of its
/// four coordinates' freedom).
fn robust_sigma_px(report: &BundleReport, problem: &BundleProblem, free: ParameterGroups) -> f64 {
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
fn weak_distortion(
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
fn used_observations(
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
struct ProblemLayout {
    /// Per bar of the problem, its frame's index in the input.
    frame_of_bar: Vec<usize>,
    /// Points `0..bar_points` are bar ends (bar `k`: `2k`, `2k + 1`).
    bar_points: usize,
    /// Per input tie point, its index among the problem's points.
    tie_point_index: Vec<Option<usize>>,
    /// Observations left out: more than the cap off the initial
    /// approximations.
    left_out: usize,
}

/// The adjustment's problem from the initial approximations: every frame
/// with both ends triangulated as a bar, every triangulated tie point, and
/// every observation of them except those more than `cap_px` off; the
/// frames `excluded_frames` (input indices) left out.
fn bundle_problem(
    observations: &BarObservations,
    frames: &[UsableFrame],
    start: &initial::Initial,
    config: &CalibrateConfig,
    cap_px: f64,
    excluded_frames: &[usize],
) -> (BundleProblem, ProblemLayout) {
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
        BundleProblem::from_bar_views(start.cameras.clone(), &views, &ends, config.bar_length_m);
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
    (
        problem,
        ProblemLayout {
            frame_of_bar,
            bar_points,
            tie_point_index,
            left_out,
        },
    )
}

/// The error of a chain that no starting pair could begin.
fn initialisation_error(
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

/// Tie points with one view per camera and finite coordinates.
fn check_tie_points(observations: &BarObservations) -> Result<(), CalibrateError> {
    let camera_count = observations.cameras.len();
    for (index, views) in observations.tie_points.iter().enumerate() {
        if views.len() != camera_count {
            return Err(CalibrateError::BadTiePoint {
                point: index,
                reason: format!("{} views for {camera_count} cameras", views.len()),
            });
        }
        if views
            .iter()
            .flatten()
            .any(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(CalibrateError::BadTiePoint {
                point: index,
                reason: "a coordinate is not finite".into(),
            });
        }
    }
    Ok(())
}

/// Frames that two or more cameras see, checked.
fn usable_frames(observations: &BarObservations) -> Result<Vec<UsableFrame>, CalibrateError> {
    let camera_count = observations.cameras.len();
    let mut usable = Vec::new();
    for (index, frame) in observations.frames.iter().enumerate() {
        if frame.len() != camera_count {
            return Err(CalibrateError::BadFrame {
                frame: index,
                reason: format!("{} views for {camera_count} cameras", frame.len()),
            });
        }
        for (camera, view) in frame.iter().enumerate() {
            if let Some(view) = view
                && !view.iter().all(|p| p.x.is_finite() && p.y.is_finite())
            {
                return Err(CalibrateError::BadFrame {
                    frame: index,
                    reason: format!("camera {camera}: a coordinate is not finite"),
                });
            }
        }
        // Two targets on one pixel are no bar.
        let views: Vec<Option<[Point2<f64>; 2]>> = frame
            .iter()
            .map(|v| v.filter(|[a, b]| (a - b).norm() > 1.0))
            .collect();
        if views.iter().flatten().count() >= 2 {
            usable.push(UsableFrame { index, views });
        }
    }
    Ok(usable)
}

/// A camera of `size` with `interior`, at the origin looking along `+z`.
fn camera_with(size: &ImageSize, interior: Interior) -> Camera {
    Camera {
        name: size.name.clone(),
        width_px: size.width_px,
        height_px: size.height_px,
        interior,
        world_from_camera: WorldFromCamera(nalgebra::Isometry3::identity()),
    }
}

/// Whether a homography explains the correspondences about as well as the
/// fundamental matrix: the points lie in one plane.
fn is_planar(pairs: &[(Point2<f64>, Point2<f64>)], f: &Matrix3<f64>, unit_px: f64) -> bool {
    let Some(h) = homography_dlt(pairs) else {
        return false;
    };
    let mut h_errors: Vec<f64> = pairs
        .iter()
        .map(|(a, b)| {
            let p = h * Vector3::new(a.x, a.y, 1.0);
            if p.z.abs() < f64::EPSILON {
                return f64::INFINITY;
            }
            (Point2::new(p.x / p.z, p.y / p.z) - b).norm() * unit_px
        })
        .collect();
    let mut f_errors: Vec<f64> = pairs
        .iter()
        .map(|(a, b)| sampson_px2(f, a, b).sqrt() * unit_px)
        .collect();
    h_errors.sort_unstable_by(f64::total_cmp);
    f_errors.sort_unstable_by(f64::total_cmp);
    let (h_median, f_median) = (h_errors[h_errors.len() / 2], f_errors[f_errors.len() / 2]);
    h_median < (4.0 * f_median).max(PLANAR_TRANSFER_PX)
}

/// A homography explaining the pairs within this many pixels (median)
/// means a planar bar sequence.
const PLANAR_TRANSFER_PX: f64 = 1.0;

/// Least-squares intersection of the rays of `views`.
fn triangulate(views: &[(&Camera, Point2<f64>)]) -> Option<Point3<f64>> {
    let rays: Vec<Ray> = views
        .iter()
        .filter_map(|(camera, uv)| Ray::from_image(camera, uv, 1.0))
        .collect();
    let point = intersect(&rays).ok()?.point_in_world;
    views
        .iter()
        .all(|(camera, _)| camera.point_in_camera(&point).z > 0.0)
        .then_some(point)
}

/// Triangulates every frame that two or more of the initialised cameras see,
/// ordering each view's ends consistently: every way of pairing the views'
/// ends with the first view's (up to [`EXHAUSTIVE_VIEWS`] views; beyond, view
/// by view) is triangulated from all views and the one that reprojects best
/// is kept — two views alone cannot tell a swap when the bar lies along their
/// epipolar lines, a third can. A view far off every pairing (a wrong
/// detection) is left out of the triangulation and left to the adjustment.
fn triangulate_frames(
    frames: &[UsableFrame],
    cameras: &[Option<Camera>],
    reconstructed: &mut [Reconstructed],
    threshold_px: f64,
) {
    let cap_px = 20.0 * threshold_px;
    for (frame, result) in frames.iter().zip(reconstructed.iter_mut()) {
        let seen: Vec<(usize, &Camera, [Point2<f64>; 2])> = frame
            .views
            .iter()
            .enumerate()
            .filter_map(|(c, v)| Some((c, cameras[c].as_ref()?, (*v)?)))
            .collect();
        if seen.len() < 2 {
            continue;
        }
        let pairing = |swaps: u32| -> Vec<[Point2<f64>; 2]> {
            seen.iter()
                .enumerate()
                .map(|(k, &(_, _, v))| {
                    if k > 0 && swaps & (1 << (k - 1)) != 0 {
                        [v[1], v[0]]
                    } else {
                        v
                    }
                })
                .collect()
        };
        // Both ends from all views of a pairing, with its capped error.
        let solve = |views: &[[Point2<f64>; 2]]| -> Option<(f64, [Point3<f64>; 2])> {
            let mut ends = [Point3::origin(); 2];
            let mut error = 0.0;
            for (k, end) in ends.iter_mut().enumerate() {
                let rays: Vec<(&Camera, Point2<f64>)> = seen
                    .iter()
                    .zip(views)
                    .map(|(&(_, camera, _), view)| (camera, view[k]))
                    .collect();
                *end = triangulate(&rays)?;
                error += rays
                    .iter()
                    .map(|(camera, uv)| reprojection_px(camera, end, uv).min(cap_px))
                    .sum::<f64>();
            }
            Some((error, ends))
        };
        let mut best: Option<ScoredPairing> = None;
        if seen.len() <= EXHAUSTIVE_VIEWS {
            for swaps in 0..(1_u32 << (seen.len() - 1)) {
                let views = pairing(swaps);
                if let Some((error, ends)) = solve(&views)
                    && best.as_ref().is_none_or(|b| error < b.0)
                {
                    best = Some((error, views, ends));
                }
            }
        } else {
            // View by view: the better pairing of each against the ends so far.
            let mut views = pairing(0);
            for k in 1..seen.len() {
                let mut trial = views.clone();
                trial[k] = [views[k][1], views[k][0]];
                let score = |v: &[[Point2<f64>; 2]]| solve(&v[..=k]).map_or(f64::INFINITY, |s| s.0);
                if score(&trial) < score(&views) {
                    views = trial;
                }
            }
            best = solve(&views).map(|(error, ends)| (error, views, ends));
        }
        let Some((_, views, first_ends)) = best else {
            continue;
        };
        let mut ordered = vec![None; frame.views.len()];
        for (&(c, _, _), view) in seen.iter().zip(&views) {
            ordered[c] = Some(*view);
        }
        // Again without the views far off.
        let ends: Vec<Point3<f64>> = (0..2)
            .filter_map(|k| {
                let rays: Vec<(&Camera, Point2<f64>)> = seen
                    .iter()
                    .zip(&views)
                    .map(|(&(_, camera, _), view)| (camera, view[k]))
                    .filter(|(camera, uv)| reprojection_px(camera, &first_ends[k], uv) < cap_px)
                    .collect();
                if rays.len() >= 2 {
                    triangulate(&rays)
                } else {
                    Some(first_ends[k])
                }
            })
            .collect();
        if ends.len() == 2 {
            result.ends = Some([ends[0], ends[1]]);
            result.ordered = ordered;
        }
    }
}

/// Up to this many views every pairing of the ends is tried.
const EXHAUSTIVE_VIEWS: usize = 6;

/// Distance of `point`'s projection from `uv`, pixels (infinite behind).
fn reprojection_px(camera: &Camera, point: &Point3<f64>, uv: &Point2<f64>) -> f64 {
    camera
        .project(point)
        .map_or(f64::INFINITY, |p| (p - uv).norm())
}

/// The minimum of `f` on `[low, high]` by golden-section search.
fn golden_section(mut low: f64, mut high: f64, f: impl Fn(f64) -> f64) -> f64 {
    let ratio = (5_f64.sqrt() - 1.0) / 2.0;
    let mut x1 = high - ratio * (high - low);
    let mut x2 = low + ratio * (high - low);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..30 {
        if f1 < f2 {
            high = x2;
            x2 = x1;
            f2 = f1;
            x1 = high - ratio * (high - low);
            f1 = f(x1);
        } else {
            low = x1;
            x1 = x2;
            f1 = f2;
            x2 = low + ratio * (high - low);
            f2 = f(x2);
        }
    }
    f64::midpoint(low, high)
}

/// Per camera figures, bar statistics and warnings.
#[allow(
    clippy::too_many_lines,
    reason = "per camera figures, then the bar's, then the warnings, as reported"
)]
fn quality_report(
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
fn doubts(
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
fn held_interiors_that_move(held: &[Camera], freed: &BundleSolution) -> Vec<String> {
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
fn mean_and_deviation(values: &[f64]) -> (f64, f64) {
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
fn free_bar_lengths(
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
const WEAK_COVERAGE: f64 = 0.5;
/// A principal distance less certain than this fraction is weak.
const WEAK_PRINCIPAL_DISTANCE: f64 = 0.005;
/// A bar spread above this fraction of its length is suspicious.
const WEAK_BAR_SPREAD: f64 = 0.002;

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use rand_distr::{Distribution, Normal};

    use super::*;
    use crate::synth::{BarRecordingSettings, SynthConfig, SyntheticScene};

    /// The acceptance rig: three cameras 2 m from the volume, `positions` bar
    /// positions with `noise_px` noise, a fraction `outliers` of the targets
    /// moved anywhere; the ends in random order in each view.
    fn bar_sequence(
        positions: usize,
        noise_px: f64,
        outliers: f64,
    ) -> (BarObservations, Vec<Camera>) {
        let scene = SyntheticScene::new(SynthConfig {
            camera_distance_m: Some(2.0),
            ..SynthConfig::default()
        });
        let truth = scene.cameras().to_vec();
        let recording = scene.bar_recording(&BarRecordingSettings {
            positions,
            noise_px,
            outlier_fraction: outliers,
            ..BarRecordingSettings::default()
        });
        let mut rng = SmallRng::seed_from_u64(11);
        let noise = Normal::new(0.0, noise_px).expect("σ");
        let frames = recording.unordered_views(11);
        // Three marks on a table 0.6 m high (origin, +x, +y) and a few
        // background points, as tie points.
        let marks = [
            Point3::new(0.0, 0.0, TABLE_HEIGHT_M),
            Point3::new(0.7, 0.0, TABLE_HEIGHT_M),
            Point3::new(0.0, 0.5, TABLE_HEIGHT_M),
            Point3::new(-0.5, 0.6, 1.6),
            Point3::new(0.5, 0.5, 1.4),
            Point3::new(0.3, -0.3, 0.5),
        ];
        let tie_points = marks
            .iter()
            .map(|mark| {
                truth
                    .iter()
                    .map(|camera| {
                        let uv = camera.project(mark)?;
                        let inside = (0.0..f64::from(camera.width_px)).contains(&uv.x)
                            && (0.0..f64::from(camera.height_px)).contains(&uv.y);
                        inside.then(|| {
                            uv + nalgebra::Vector2::new(
                                noise.sample(&mut rng),
                                noise.sample(&mut rng),
                            )
                        })
                    })
                    .collect()
            })
            .collect();
        let observations = BarObservations {
            tie_points,
            cameras: truth.iter().map(ImageSize::from).collect(),
            frames,
            ends_labelled: false,
        };
        (observations, truth)
    }

    const TABLE_HEIGHT_M: f64 = 0.6;

    #[test]
    fn three_marks_set_the_world_frame() {
        let (observations, truth) = bar_sequence(150, 0.1, 0.0);
        let calibration = calibrate(
            &observations,
            &CalibrateConfig {
                world: WorldFrame::ThreePoints {
                    origin: 0,
                    x_axis: 1,
                    plane: 2,
                },
                ..config()
            },
            &mut |_| {},
        )
        .expect("calibrates");
        // The marks' frame is the truth's world frame raised by the table;
        // a mark's 0.1 px noise tilts the axes by about 1 mrad over the
        // marks' 0.7 m, which moves cameras 2 m away by a few millimetres.
        for (found, camera) in calibration.cameras.iter().zip(&truth) {
            let expected =
                camera.world_from_camera.centre_in_world() - Vector3::new(0.0, 0.0, TABLE_HEIGHT_M);
            let error = (found.world_from_camera.centre_in_world() - expected).norm();
            println!(
                "{}: centre {error:.4} m from the truth in the marks' frame",
                found.name
            );
            assert!(error < 8e-3, "{}: {error} m", found.name);
        }
        let origin = calibration.tie_points[0].expect("origin adjusted");
        assert!(origin.coords.norm() < 1e-9);
        let plane = calibration.tie_points[2].expect("plane point");
        assert!(plane.z.abs() < 1e-9 && plane.y > 0.0);
        // A mark seen by fewer than two cameras cannot set the frame.
        let mut unseen = observations.clone();
        unseen.tie_points[1] = vec![None, None, None];
        let error = calibrate(
            &unseen,
            &CalibrateConfig {
                world: WorldFrame::ThreePoints {
                    origin: 0,
                    x_axis: 1,
                    plane: 2,
                },
                ..config()
            },
            &mut |_| {},
        )
        .expect_err("unseen mark");
        assert_eq!(error, CalibrateError::ReferencePointMissing(1));
    }

    fn config() -> CalibrateConfig {
        CalibrateConfig {
            bar_length_m: 0.5,
            bundle: BundleConfig {
                image_sigma_px: 0.1,
                ..BundleConfig::default()
            },
            ..CalibrateConfig::default()
        }
    }

    fn check(calibration: &Calibration, truth: &[Camera]) {
        let report = &calibration.report;
        println!("{}", report.initialisation);
        println!(
            "bar {:.3} mm ± {:.4} %, σ₀ {:.3}, {} rejected, warnings {:?}",
            report.bar_mean_m * 1e3,
            report.bar_spread_m / 0.5 * 100.0,
            report.bundle.sigma0,
            report.bundle.rejected_observations.len(),
            report.warnings
        );
        for ((c, centre), camera) in errors_against_truth(&calibration.cameras, truth)
            .into_iter()
            .zip(truth)
        {
            println!(
                "{}: principal distance {:.4} %, centre {:.3} mm",
                camera.name,
                c * 100.0,
                centre * 1e3
            );
            assert!(c < 1e-3, "principal distance off by {c}");
            assert!(centre < 1e-3, "centre off by {centre} m");
        }
        assert!(report.bar_spread_m / 0.5 < 5e-4);
        let noise_estimate_px = report.bundle.sigma0 * 0.1;
        assert!(
            (noise_estimate_px - 0.1).abs() < 0.01,
            "noise estimate {noise_estimate_px}"
        );
    }

    #[test]
    fn a_bar_sequence_calibrates_three_cameras_from_nothing() {
        let (observations, truth) = bar_sequence(300, 0.1, 0.0);
        let calibration = calibrate(&observations, &config(), &mut |_| {}).expect("calibrates");
        check(&calibration, &truth);
        assert_eq!(
            calibration.report.frames_used + calibration.report.frames_skipped,
            300
        );
    }

    #[test]
    fn wrong_detections_do_not_spoil_the_calibration() {
        let (observations, truth) = bar_sequence(300, 0.1, 0.05);
        let calibration = calibrate(&observations, &config(), &mut |_| {}).expect("calibrates");
        check(&calibration, &truth);
        assert!(!calibration.report.bundle.rejected_observations.is_empty());
    }

    #[test]
    fn degenerate_set_ups_are_named() {
        let (observations, _) = bar_sequence(60, 0.1, 0.0);
        // A camera that never sees the bar.
        let mut blind = observations.clone();
        for frame in &mut blind.frames {
            frame[2] = None;
        }
        for views in &mut blind.tie_points {
            views[2] = None;
        }
        assert!(matches!(
            calibrate(&blind, &config(), &mut |_| {}),
            Err(CalibrateError::CameraNeverSeesBar { camera: 2, .. })
        ));
        // A bar length that is not positive.
        let zero = CalibrateConfig {
            bar_length_m: 0.0,
            ..config()
        };
        assert_eq!(
            calibrate(&observations, &zero, &mut |_| {}).err(),
            Some(CalibrateError::BadBarLength(0.0))
        );
        // Fewer positions than the unknowns need.
        let few = BarObservations {
            frames: observations.frames[..3].to_vec(),
            ..observations.clone()
        };
        assert!(matches!(
            calibrate(&few, &config(), &mut |_| {}),
            Err(CalibrateError::TooFewPositions { .. })
        ));
        // Every position in one plane.
        let scene = SyntheticScene::new(SynthConfig {
            camera_distance_m: Some(2.0),
            ..SynthConfig::default()
        });
        let planar = BarObservations {
            frames: (0..80)
                .map(|k| {
                    let [a, b] = scene.bar_at(k * 3);
                    let flatten = |p: Point3<f64>| Point3::new(p.x, 0.1, p.z);
                    scene
                        .cameras()
                        .iter()
                        .map(|camera| {
                            Some([camera.project(&flatten(a))?, camera.project(&flatten(b))?])
                        })
                        .collect()
                })
                .collect(),
            ..observations.clone()
        };
        let error = calibrate(&planar, &config(), &mut |_| {}).expect_err("planar");
        assert!(matches!(error, CalibrateError::Planar { .. }), "{error}");
        // NaN in a view.
        let mut nan = observations.clone();
        nan.frames[3][1] = Some([Point2::new(f64::NAN, 1.0), Point2::new(2.0, 3.0)]);
        assert!(matches!(
            calibrate(&nan, &config(), &mut |_| {}),
            Err(CalibrateError::BadFrame { frame: 3, .. })
        ));
    }
}
