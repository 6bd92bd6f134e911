//! System calibration from a moving reference bar: from the bar's image
//! positions to calibrated cameras, with no input beyond the bar's length
//! (section 2.2 of the paper).
//!
//! ## The chain
//!
//! 1. **Frames**: a frame counts for every camera that sees exactly the bar's
//!    two targets; a frame that fewer than two cameras see is skipped (and
//!    counted). Which target is which end is not known: each step below finds
//!    it.
//! 2. **Relative orientation** of the camera pair that shares the most frames:
//!    the fundamental matrix by RANSAC over frames (samples of four frames, all
//!    sixteen ways of pairing their ends, each frame scored by its better
//!    pairing), refined on the inliers. A homography that explains the frames as
//!    well means the bar stayed in one plane: refused.
//! 3. **Principal distance**: with the principal point at the image centre,
//!    the principal distance is the one whose essential matrix triangulates the
//!    bar with the most constant length (a search over 0.3–4 image widths,
//!    refined by golden section); the scale then makes the mean length the
//!    bar's.
//! 4. **Resection** of each further camera (the one sharing the most
//!    triangulated frames first) by RANSAC over frames with the DLT, then
//!    triangulation of the frames it adds.
//! 5. **Bundle adjustment** ([`crate::bundle`]): first the exterior
//!    orientations and principal distances, then every free group, with the
//!    bar lengths as observations and the wrong detections rejected.
//! 6. **World frame**: origin and axes of the first camera (camera frame:
//!    `x` right, `y` down, `z` forward), or the floor and axes from three
//!    reference points ([`WorldFrame`]).
//!
//! Known intrinsics ([`CalibrateConfig::known_interiors`]) replace step 3 and
//! the principal point guess.
//!
//! ## Failure
//!
//! Every way this chain can fail is a [`CalibrateError`] naming the problem:
//! a camera that never sees the bar, a bar kept in one plane, a bar length
//! that is not positive, fewer bar positions than the unknowns need, or a
//! relative orientation that no pairing of the ends explains.

use std::fmt::Write as _;

use nalgebra::{Matrix3, Point2, Point3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use thiserror::Error;

use crate::bundle::{
    self, BundleConfig, BundleError, BundleProblem, BundleReport, IterationReport, Observation,
    ParameterGroups,
};
use crate::camera::{Camera, Interior, WorldFromCamera};
use crate::intersect::{Ray, intersect};
use crate::orient::{
    decompose_essential, decompose_projection, essential_from_fundamental, fundamental_eight_point,
    homography_dlt, intrinsic_matrix, resect_dlt, sampson_px2,
};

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
    #[error("camera {camera} ({name}) never sees the bar together with another camera")]
    CameraNeverSeesBar {
        /// The camera.
        camera: usize,
        /// Its name.
        name: String,
    },
    /// Too few bar positions for the unknowns.
    #[error("{found} usable bar positions {context}; at least {needed} are needed")]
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
    /// No relative orientation explains the frames.
    #[error(
        "no relative orientation of {first} and {second} explains the bar positions ({inliers} of {frames} frames fit): {hint}"
    )]
    NoRelativeOrientation {
        /// First camera name.
        first: String,
        /// Second camera name.
        second: String,
        /// Frames that fit the best hypothesis.
        inliers: usize,
        /// Frames tried.
        frames: usize,
        /// What to check.
        hint: &'static str,
    },
    /// A camera could not be resected.
    #[error(
        "camera {name}: no resection fits the bar positions it shares with the calibrated cameras ({inliers} of {frames})"
    )]
    NoResection {
        /// Its name.
        name: String,
        /// Inliers.
        inliers: usize,
        /// Frames tried.
        frames: usize,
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
    /// The adjustment's own report (iterations, σ₀, parameter sigmas,
    /// rejections).
    pub bundle: BundleReport,
    /// Weak coverage or geometry, in words.
    pub warnings: Vec<String>,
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
    /// Quality.
    pub report: CalibrationReport,
}

impl Calibration {
    /// The report in words and tables, a line each starting
    /// `calibrate: ` (as the command line prints it and the app shows it).
    #[must_use]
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
        let _ = writeln!(
            text,
            "calibrate: bar length {:.3} mm ± {:.3} mm ({:.3} % of {:.1} mm: the wand score)",
            report.bar_mean_m * 1e3,
            report.bar_spread_m * 1e3,
            report.bar_spread_m / bar_length_m * 100.0,
            bar_length_m * 1e3
        );
        let _ = writeln!(
            text,
            "calibrate: {:<10} {:>6} {:>9} {:>9} {:>8}  {:>10} {:>9} {:>9} {:>10} {:>10}",
            "camera",
            "frames",
            "RMS px",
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
                "calibrate: {:<10} {:>6} {:>9.4} {:>8.0}% {:>8}  {:>10.2} {:>9.2} {:>9.2} {:>10.5} {:>10.5}",
                quality.name,
                quality.frames,
                quality.rms_px,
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
                "calibrate: {:<10} {:>46}  {:>10} {:>9} {:>9} {:>10} {:>10}",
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

/// A frame's two ends in one view and in another.
type ViewPair = ([Point2<f64>; 2], [Point2<f64>; 2]);
/// A frame's two ends in the world and in one view.
type EndsSeen = ([Point3<f64>; 2], [Point2<f64>; 2]);
/// A pairing of every view's ends: its capped reprojection error, the views
/// in that order and the ends triangulated from them.
type ScoredPairing = (f64, Vec<[Point2<f64>; 2]>, [Point3<f64>; 2]);
/// World points with their image points.
type PointMatches = Vec<(Point3<f64>, Point2<f64>)>;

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
    let frames_skipped = observations.frames.len() - frames.len();
    for (camera, size) in observations.cameras.iter().enumerate() {
        if !frames.iter().any(|f| f.views[camera].is_some()) {
            return Err(CalibrateError::CameraNeverSeesBar {
                camera,
                name: size.name.clone(),
            });
        }
    }
    let mut rng = SmallRng::seed_from_u64(config.seed);

    // 2. The pair sharing the most frames.
    let mut best_pair = (0, 1, 0);
    for a in 0..camera_count {
        for b in a + 1..camera_count {
            let shared = frames
                .iter()
                .filter(|f| f.views[a].is_some() && f.views[b].is_some())
                .count();
            if shared > best_pair.2 {
                best_pair = (a, b, shared);
            }
        }
    }
    let (first, second, shared) = best_pair;
    let name = |c: usize| observations.cameras[c].name.clone();
    if shared < MIN_PAIR_FRAMES {
        return Err(CalibrateError::TooFewPositions {
            found: shared,
            needed: MIN_PAIR_FRAMES,
            context: format!("are seen by both {} and {}", name(first), name(second)),
        });
    }
    let pair_frames: Vec<usize> = frames
        .iter()
        .enumerate()
        .filter(|(_, f)| f.views[first].is_some() && f.views[second].is_some())
        .map(|(k, _)| k)
        .collect();
    let views_of = |k: usize, c: usize| frames[k].views[c].unwrap_or([Point2::origin(); 2]);
    let (fundamental, swaps, inliers) = fundamental_ransac(
        &pair_frames
            .iter()
            .map(|&k| (views_of(k, first), views_of(k, second)))
            .collect::<Vec<_>>(),
        config,
        &mut rng,
    );
    let inlier_count = inliers.iter().filter(|i| **i).count();
    if fundamental.is_none() || inlier_count < MIN_PAIR_FRAMES.min(pair_frames.len()) {
        return Err(CalibrateError::NoRelativeOrientation {
            first: name(first),
            second: name(second),
            inliers: inlier_count,
            frames: pair_frames.len(),
            hint: "check that each view holds exactly the bar's two targets",
        });
    }
    let fundamental = fundamental.unwrap_or_else(Matrix3::zeros);
    let correspondences: Vec<(Point2<f64>, Point2<f64>)> = pair_frames
        .iter()
        .zip(&swaps)
        .zip(&inliers)
        .filter(|(_, inlier)| **inlier)
        .flat_map(|((&k, &swap), _)| {
            let (a, b) = (views_of(k, first), views_of(k, second));
            let b = if swap { [b[1], b[0]] } else { b };
            [(a[0], b[0]), (a[1], b[1])]
        })
        .collect();
    if is_planar(&correspondences, &fundamental) {
        return Err(CalibrateError::Planar {
            first: name(first),
            second: name(second),
        });
    }

    // 3. Principal distance and the pair's orientation.
    let nominal_interior = |c: usize, principal_distance_px: f64| -> Interior {
        if let Some(known) = &config.known_interiors {
            return known[c];
        }
        let size = &observations.cameras[c];
        Interior::pinhole(
            principal_distance_px * f64::from(size.width_px),
            Point2::new(
                (f64::from(size.width_px) - 1.0) / 2.0,
                (f64::from(size.height_px) - 1.0) / 2.0,
            ),
        )
    };
    // The search scores a spread subset of the frames: enough for the
    // length's constancy, and the cost stays flat in the sequence's length.
    let stride = (correspondences.len() / 2).div_ceil(SEARCH_FRAMES).max(1);
    let search_pairs: Vec<(Point2<f64>, Point2<f64>)> = correspondences
        .chunks_exact(2)
        .step_by(stride)
        .flatten()
        .copied()
        .collect();
    let pair_setup = |relative_c: f64,
                      pairs: &[(Point2<f64>, Point2<f64>)]|
     -> Option<(Vec<Camera>, f64, f64)> {
        let (ia, ib) = (
            nominal_interior(first, relative_c),
            nominal_interior(second, relative_c),
        );
        relative_pair(
            pairs,
            &fundamental,
            [
                camera_with(&observations.cameras[first], ia),
                camera_with(&observations.cameras[second], ib),
            ],
            config.bar_length_m,
        )
    };
    let (pair_cameras, relative_c, length_cv) = if config.known_interiors.is_some() {
        let (cameras, cv, _) = pair_setup(1.0, &correspondences).ok_or_else(|| {
            CalibrateError::NoRelativeOrientation {
                first: name(first),
                second: name(second),
                inliers: inlier_count,
                frames: pair_frames.len(),
                hint: "the essential matrix has no solution in front of both cameras",
            }
        })?;
        (cameras, 1.0, cv)
    } else {
        let cv_of = |c: f64| pair_setup(c, &search_pairs).map_or(f64::INFINITY, |s| s.1);
        let grid: Vec<f64> = (0..=40)
            .map(|k| MIN_RELATIVE_C * (MAX_RELATIVE_C / MIN_RELATIVE_C).powf(f64::from(k) / 40.0))
            .collect();
        let mut best = 0;
        let scores: Vec<f64> = grid.iter().map(|&c| cv_of(c)).collect();
        for k in 1..grid.len() {
            if scores[k] < scores[best] {
                best = k;
            }
        }
        let (low, high) = (
            grid[best.saturating_sub(1)],
            grid[(best + 1).min(grid.len() - 1)],
        );
        let relative_c = golden_section(low.ln(), high.ln(), |x| cv_of(x.exp())).exp();
        let (cameras, cv, _) = pair_setup(relative_c, &correspondences).ok_or_else(|| {
            CalibrateError::NoRelativeOrientation {
                first: name(first),
                second: name(second),
                inliers: inlier_count,
                frames: pair_frames.len(),
                hint: "no principal distance gives the bar a constant length",
            }
        })?;
        (cameras, relative_c, cv)
    };
    let mut cameras: Vec<Option<Camera>> = vec![None; camera_count];
    let [camera_a, camera_b] = [pair_cameras[0].clone(), pair_cameras[1].clone()];
    cameras[first] = Some(camera_a);
    cameras[second] = Some(camera_b);
    let mut initialisation = format!(
        "relative orientation of {} and {} from {} of {} shared frames; principal distance {:.0} px ({:.2} image widths, bar length spread {:.2} %)",
        name(first),
        name(second),
        inlier_count,
        pair_frames.len(),
        relative_c * f64::from(observations.cameras[first].width_px),
        relative_c,
        length_cv * 100.0
    );

    // 4. Triangulate, resect the others, triangulate again.
    let mut reconstructed: Vec<Reconstructed> = frames
        .iter()
        .map(|f| Reconstructed {
            ends: None,
            ordered: vec![None; f.views.len()],
        })
        .collect();
    triangulate_frames(
        &frames,
        &cameras,
        &mut reconstructed,
        config.inlier_threshold_px,
    );
    while cameras.iter().any(Option::is_none) {
        let next = (0..camera_count)
            .filter(|&c| cameras[c].is_none())
            .max_by_key(|&c| {
                frames
                    .iter()
                    .zip(&reconstructed)
                    .filter(|(f, r)| f.views[c].is_some() && r.ends.is_some())
                    .count()
            })
            .unwrap_or(0);
        let samples: Vec<EndsSeen> = frames
            .iter()
            .zip(&reconstructed)
            .filter_map(|(f, r)| Some((r.ends?, f.views[next]?)))
            .collect();
        if samples.len() < MIN_RESECTION_FRAMES {
            return Err(CalibrateError::TooFewPositions {
                found: samples.len(),
                needed: MIN_RESECTION_FRAMES,
                context: format!("are shared by {} with the calibrated cameras", name(next)),
            });
        }
        let size = &observations.cameras[next];
        let (camera, inliers) = resect_ransac(&samples, size, config, &mut rng, &|c: f64| {
            nominal_interior(next, c / f64::from(size.width_px))
        });
        let Some(camera) = camera else {
            return Err(CalibrateError::NoResection {
                name: name(next),
                inliers,
                frames: samples.len(),
            });
        };
        let _ = write!(
            initialisation,
            "; {} resected from {inliers} of {} frames",
            name(next),
            samples.len()
        );
        cameras[next] = Some(camera);
        triangulate_frames(
            &frames,
            &cameras,
            &mut reconstructed,
            config.inlier_threshold_px,
        );
    }
    let cameras: Vec<Camera> = cameras.into_iter().flatten().collect();

    // 5. The adjustment, exterior and principal distance first.
    let kept: Vec<(usize, &Reconstructed, [Point3<f64>; 2])> = frames
        .iter()
        .zip(&reconstructed)
        .filter_map(|(frame, r)| Some((frame.index, r, r.ends?)))
        .collect();
    let frame_of_bar: Vec<usize> = kept.iter().map(|(index, _, _)| *index).collect();
    let views: Vec<Vec<Option<[Point2<f64>; 2]>>> =
        kept.iter().map(|(_, r, _)| r.ordered.clone()).collect();
    let ends: Vec<[Point3<f64>; 2]> = kept.iter().map(|(_, _, ends)| *ends).collect();
    let mut problem = BundleProblem::from_bar_views(cameras, &views, &ends, config.bar_length_m);
    let bar_points = problem.points.len();
    let tie_point_index = add_tie_points(observations, &mut problem)?;
    let unknowns = camera_count * 16 + 6;
    if 2 * problem.bars.len() * 3 < unknowns {
        return Err(CalibrateError::TooFewPositions {
            found: problem.bars.len(),
            needed: unknowns.div_ceil(6),
            context: "could be reconstructed".into(),
        });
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
    let solution = bundle::adjust(
        &problem,
        &BundleConfig {
            reference_camera: reference,
            ..config.bundle
        },
        progress,
    )?;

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
            let point = tie_point_index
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
        .zip(&frame_of_bar)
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

    let tie_points = tie_point_index
        .iter()
        .map(|index| {
            index
                .filter(|&p| solution.report.dropped_points.binary_search(&p).is_err())
                .map(|p| world_from_old * solution.points[p])
        })
        .collect();
    let report = quality_report(
        observations,
        &problem,
        bar_points,
        &solution.report,
        (frames.len(), frames_skipped),
        initialisation,
        config.bar_length_m,
    );
    Ok(Calibration {
        cameras,
        bar_ends,
        tie_points,
        report,
    })
}

/// Triangulates the tie points seen by two or more cameras and adds them to
/// the problem; per tie point its index among the problem's points.
fn add_tie_points(
    observations: &BarObservations,
    problem: &mut BundleProblem,
) -> Result<Vec<Option<usize>>, CalibrateError> {
    let camera_count = problem.cameras.len();
    let mut indices = Vec::with_capacity(observations.tie_points.len());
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
        let seen: Vec<(&Camera, Point2<f64>)> = views
            .iter()
            .zip(&problem.cameras)
            .filter_map(|(view, camera)| Some((camera, (*view)?)))
            .collect();
        let point = (seen.len() >= 2).then(|| triangulate(&seen)).flatten();
        indices.push(point.map(|point| {
            let point_index = problem.points.len();
            problem.points.push(point);
            for (camera, view) in views.iter().enumerate() {
                if let Some(uv) = view {
                    problem.observations.push(Observation {
                        camera,
                        point: point_index,
                        uv_px: *uv,
                    });
                }
            }
            point_index
        }));
    }
    Ok(indices)
}

/// Frames the principal distance search scores (at most).
const SEARCH_FRAMES: usize = 120;

/// Fewest frames the first pair must share.
const MIN_PAIR_FRAMES: usize = 12;
/// Fewest triangulated frames a camera must see to be resected.
const MIN_RESECTION_FRAMES: usize = 6;
/// Range of the principal distance search, image widths.
const MIN_RELATIVE_C: f64 = 0.3;
const MAX_RELATIVE_C: f64 = 4.0;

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

/// The fundamental matrix of frames `(ends in a, ends in b)` by RANSAC,
/// with each frame's pairing (`true`: b's ends swapped) and inlier flag.
fn fundamental_ransac(
    frames: &[ViewPair],
    config: &CalibrateConfig,
    rng: &mut SmallRng,
) -> (Option<Matrix3<f64>>, Vec<bool>, Vec<bool>) {
    let threshold2 = config.inlier_threshold_px * config.inlier_threshold_px;
    let score = |f: &Matrix3<f64>| -> (usize, f64, Vec<bool>, Vec<bool>) {
        let mut inliers = 0;
        let mut total = 0.0;
        let mut swaps = Vec::with_capacity(frames.len());
        let mut flags = Vec::with_capacity(frames.len());
        for (a, b) in frames {
            let straight = sampson_px2(f, &a[0], &b[0]).max(sampson_px2(f, &a[1], &b[1]));
            let swapped = sampson_px2(f, &a[0], &b[1]).max(sampson_px2(f, &a[1], &b[0]));
            let (error, swap) = if swapped < straight {
                (swapped, true)
            } else {
                (straight, false)
            };
            swaps.push(swap);
            let inlier = error < threshold2;
            flags.push(inlier);
            if inlier {
                inliers += 1;
                total += error;
            } else {
                total += threshold2;
            }
        }
        (inliers, total, swaps, flags)
    };
    let mut best: Option<(Matrix3<f64>, usize, f64)> = None;
    if frames.len() < 4 {
        return (None, vec![false; frames.len()], vec![false; frames.len()]);
    }
    for _ in 0..config.ransac_samples {
        let picks: [usize; 4] = distinct_sample(rng, frames.len());
        for combination in 0..16_u32 {
            let pairs: Vec<(Point2<f64>, Point2<f64>)> = picks
                .iter()
                .enumerate()
                .flat_map(|(k, &frame)| {
                    let (a, b) = frames[frame];
                    let b = swapped_if(b, combination & (1 << k) != 0);
                    [(a[0], b[0]), (a[1], b[1])]
                })
                .collect();
            let Some(f) = fundamental_eight_point(&pairs) else {
                continue;
            };
            let (inliers, total, _, _) = score(&f);
            if best
                .as_ref()
                .is_none_or(|b| (inliers, -total) > (b.1, -b.2))
            {
                best = Some((f, inliers, total));
            }
        }
        if best.as_ref().is_some_and(|b| b.1 * 20 >= frames.len() * 19) {
            break;
        }
    }
    let Some((mut f, _, _)) = best else {
        return (None, vec![false; frames.len()], vec![false; frames.len()]);
    };
    // Refine on the inliers (twice: the pairing may change).
    for _ in 0..2 {
        let (_, _, swaps, flags) = score(&f);
        let pairs: Vec<(Point2<f64>, Point2<f64>)> = frames
            .iter()
            .zip(&swaps)
            .zip(&flags)
            .filter(|(_, inlier)| **inlier)
            .flat_map(|(((a, b), &swap), _)| {
                let b = if swap { [b[1], b[0]] } else { *b };
                [(a[0], b[0]), (a[1], b[1])]
            })
            .collect();
        if let Some(refined) = fundamental_eight_point(&pairs) {
            f = refined;
        }
    }
    let (_, _, swaps, flags) = score(&f);
    (Some(f), swaps, flags)
}

/// `K` distinct indices below `len` (`len ≥ K`), uniformly.
fn distinct_sample<const K: usize>(rng: &mut SmallRng, len: usize) -> [usize; K] {
    let mut picks = [0_usize; K];
    for k in 0..K {
        loop {
            let candidate = rng.random_range(0..len);
            if !picks[..k].contains(&candidate) {
                picks[k] = candidate;
                break;
            }
        }
    }
    picks
}

/// The pair in the other order where `swap`.
fn swapped_if<T: Copy>([a, b]: [T; 2], swap: bool) -> [T; 2] {
    if swap { [b, a] } else { [a, b] }
}

/// Whether a homography explains the correspondences about as well as the
/// fundamental matrix: the points lie in one plane.
fn is_planar(pairs: &[(Point2<f64>, Point2<f64>)], f: &Matrix3<f64>) -> bool {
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
            (Point2::new(p.x / p.z, p.y / p.z) - b).norm()
        })
        .collect();
    let mut f_errors: Vec<f64> = pairs
        .iter()
        .map(|(a, b)| sampson_px2(f, a, b).sqrt())
        .collect();
    h_errors.sort_unstable_by(f64::total_cmp);
    f_errors.sort_unstable_by(f64::total_cmp);
    let (h_median, f_median) = (h_errors[h_errors.len() / 2], f_errors[f_errors.len() / 2]);
    h_median < (4.0 * f_median).max(PLANAR_TRANSFER_PX)
}

/// A homography explaining the pairs within this many pixels (median)
/// means a planar bar sequence.
const PLANAR_TRANSFER_PX: f64 = 1.0;

/// The pair's cameras (first at the origin) for their interiors, scaled so
/// that the mean bar length is `bar_length_m`, with the bar lengths'
/// coefficient of variation and the count in front. `pairs` come as the two
/// ends of each frame in turn.
fn relative_pair(
    pairs: &[(Point2<f64>, Point2<f64>)],
    f: &Matrix3<f64>,
    [mut a, mut b]: [Camera; 2],
    bar_length_m: f64,
) -> Option<(Vec<Camera>, f64, f64)> {
    let ka = intrinsic_matrix(
        a.interior.principal_distance_px,
        &a.interior.principal_point_px,
    );
    let kb = intrinsic_matrix(
        b.interior.principal_distance_px,
        &b.interior.principal_point_px,
    );
    let e = essential_from_fundamental(f, &ka, &kb);
    let normalise = |camera: &Camera, uv: &Point2<f64>| -> Option<Point2<f64>> {
        let direction = camera.point_in_camera(
            &(camera.world_from_camera.centre_in_world() + camera.ray_direction_in_world(uv)?),
        );
        Some(Point2::new(
            direction.x / direction.z,
            direction.y / direction.z,
        ))
    };
    let normalised: Vec<(Point2<f64>, Point2<f64>)> = pairs
        .iter()
        .filter_map(|(x, y)| Some((normalise(&a, x)?, normalise(&b, y)?)))
        .collect();
    let (rotation, t, in_front) = decompose_essential(&e, &normalised)?;
    if in_front * 10 < normalised.len() * 9 {
        return None;
    }
    // x_b = R x_a + t: camera b's centre is −Rᵀ t, its axes Rᵀ.
    let place = |b: &mut Camera, scale: f64| {
        b.world_from_camera = WorldFromCamera(nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(-(rotation.inverse() * t) * scale),
            UnitQuaternion::from_rotation_matrix(&rotation.inverse()),
        ));
    };
    a.world_from_camera = WorldFromCamera(nalgebra::Isometry3::identity());
    place(&mut b, 1.0);
    let lengths: Vec<f64> = pairs
        .chunks_exact(2)
        .filter_map(|ends| {
            let p: Vec<Point3<f64>> = ends
                .iter()
                .filter_map(|(x, y)| triangulate(&[(&a, *x), (&b, *y)]))
                .collect();
            (p.len() == 2).then(|| (p[0] - p[1]).norm())
        })
        .collect();
    if lengths.len() < 4 {
        return None;
    }
    let mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
    let mut deviations: Vec<f64> = lengths.iter().map(|l| (l / mean - 1.0).abs()).collect();
    deviations.sort_unstable_by(f64::total_cmp);
    // Robust spread: the median relative deviation.
    let cv = deviations[deviations.len() / 2];
    if !(mean > 0.0 && mean.is_finite()) {
        return None;
    }
    place(&mut b, bar_length_m / mean);
    Some((vec![a, b], cv, in_front as f64))
}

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

/// A camera of `size` resected from triangulated frames by RANSAC (samples
/// of three frames, all eight pairings), with its inlier count. `interior`
/// gives the interior for a principal distance.
fn resect_ransac(
    samples: &[EndsSeen],
    size: &ImageSize,
    config: &CalibrateConfig,
    rng: &mut SmallRng,
    interior: &dyn Fn(f64) -> Interior,
) -> (Option<Camera>, usize) {
    let threshold = 4.0 * config.inlier_threshold_px;
    let camera_of = |observed: &[(Point3<f64>, Point2<f64>)]| -> Option<Camera> {
        let p = resect_dlt(observed)?;
        let d = decompose_projection(&p)?;
        if !(d.principal_distance_px > 0.0 && d.principal_distance_px.is_finite()) {
            return None;
        }
        let world_from_camera = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(d.centre_in_world.coords),
            UnitQuaternion::from_rotation_matrix(&d.camera_from_world.inverse()),
        );
        Some(Camera {
            world_from_camera: WorldFromCamera(world_from_camera),
            ..camera_with(size, interior(d.principal_distance_px))
        })
    };
    let score = |camera: &Camera| -> (usize, PointMatches) {
        let mut inliers = Vec::new();
        let mut count = 0;
        for (ends, view) in samples {
            let straight = reprojection_px(camera, &ends[0], &view[0])
                .max(reprojection_px(camera, &ends[1], &view[1]));
            let swapped = reprojection_px(camera, &ends[0], &view[1])
                .max(reprojection_px(camera, &ends[1], &view[0]));
            let (error, view) = if swapped < straight {
                (swapped, [view[1], view[0]])
            } else {
                (straight, *view)
            };
            if error < threshold {
                count += 1;
                inliers.push((ends[0], view[0]));
                inliers.push((ends[1], view[1]));
            }
        }
        (count, inliers)
    };
    let mut best: Option<(Camera, usize)> = None;
    for _ in 0..config.ransac_samples {
        let picks: [usize; 3] = distinct_sample(rng, samples.len());
        for combination in 0..8_u32 {
            let observed: Vec<(Point3<f64>, Point2<f64>)> = picks
                .iter()
                .enumerate()
                .flat_map(|(k, &s)| {
                    let (ends, view) = samples[s];
                    let view = swapped_if(view, combination & (1 << k) != 0);
                    [(ends[0], view[0]), (ends[1], view[1])]
                })
                .collect();
            let Some(camera) = camera_of(&observed) else {
                continue;
            };
            let (count, _) = score(&camera);
            if best.as_ref().is_none_or(|b| count > b.1) {
                best = Some((camera, count));
            }
        }
        if best
            .as_ref()
            .is_some_and(|b| b.1 * 20 >= samples.len() * 19)
        {
            break;
        }
    }
    let Some((mut camera, mut count)) = best else {
        return (None, 0);
    };
    for _ in 0..2 {
        let (_, inliers) = score(&camera);
        if let Some(refined) = camera_of(&inliers) {
            let refined_count = score(&refined).0;
            if refined_count >= count {
                camera = refined;
                count = refined_count;
            }
        }
    }
    if count < MIN_RESECTION_FRAMES {
        return (None, count);
    }
    (Some(camera), count)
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
fn quality_report(
    observations: &BarObservations,
    problem: &BundleProblem,
    bar_points: usize,
    bundle: &BundleReport,
    (frames_used, frames_skipped): (usize, usize),
    initialisation: String,
    bar_length_m: f64,
) -> CalibrationReport {
    let mut warnings = Vec::new();
    let rejected: std::collections::HashSet<usize> =
        bundle.rejected_observations.iter().copied().collect();
    let cameras: Vec<CameraQuality> = observations
        .cameras
        .iter()
        .enumerate()
        .map(|(c, size)| {
            let mut cells = [[false; COVERAGE_COLUMNS]; COVERAGE_ROWS];
            let mut frames = std::collections::HashSet::new();
            for (index, observation) in problem.observations.iter().enumerate() {
                if observation.camera != c || rejected.contains(&index) {
                    continue;
                }
                if observation.point < bar_points {
                    frames.insert(observation.point / 2);
                }
                let column = (observation.uv_px.x / f64::from(size.width_px) * COVERAGE_COLUMNS as f64)
                    .clamp(0.0, COVERAGE_COLUMNS as f64 - 1.0) as usize;
                let row = (observation.uv_px.y / f64::from(size.height_px) * COVERAGE_ROWS as f64)
                    .clamp(0.0, COVERAGE_ROWS as f64 - 1.0) as usize;
                cells[row][column] = true;
            }
            let coverage = cells.iter().flatten().filter(|c| **c).count() as f64
                / (COVERAGE_COLUMNS * COVERAGE_ROWS) as f64;
            if coverage < WEAK_COVERAGE {
                warnings.push(format!(
                    "{}: the bar covered {:.0} % of the image; move it nearer the edges and corners, or the distortion is poorly determined there",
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
                coverage,
                rejected: report.rejected,
            }
        })
        .collect();
    let lengths: Vec<f64> = bundle
        .bar_lengths_m
        .iter()
        .copied()
        .filter(|l| l.is_finite())
        .collect();
    let bar_mean_m = lengths.iter().sum::<f64>() / lengths.len().max(1) as f64;
    let bar_spread_m = (lengths
        .iter()
        .map(|l| (l - bar_mean_m).powi(2))
        .sum::<f64>()
        / lengths.len().max(1) as f64)
        .sqrt();
    if bar_spread_m / bar_length_m > WEAK_BAR_SPREAD {
        warnings.push(format!(
            "the bar length varies by {:.2} % of its length: check for wrong detections or a bar that bends",
            bar_spread_m / bar_length_m * 100.0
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
        bundle: bundle.clone(),
        warnings,
    }
}

/// The coverage grid.
const COVERAGE_COLUMNS: usize = 8;
const COVERAGE_ROWS: usize = 6;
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
            frames: observations.frames[..8].to_vec(),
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
