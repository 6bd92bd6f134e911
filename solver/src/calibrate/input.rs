//! What a calibration takes: the cameras' image sizes, the wand
//! observations and tie points, the settings, and what can go wrong.

use nalgebra::Point2;
use thiserror::Error;

use crate::bundle::{BundleConfig, BundleError};
use crate::camera::Interior;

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
