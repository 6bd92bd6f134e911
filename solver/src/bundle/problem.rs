//! What the adjustment takes — cameras, points, observations, bars, the
//! settings — and its checks; the point blocks and the layout of the
//! unknowns that the normal equations are built on.

use nalgebra::{Point2, Point3, SMatrix, SVector};
use thiserror::Error;

use crate::camera::Camera;

/// Unknowns per camera: 6 pose + 10 interior.
pub const CAMERA_PARAMETERS: usize = 16;

/// Names of a camera's unknowns, in their order.
pub const CAMERA_PARAMETER_NAMES: [&str; CAMERA_PARAMETERS] = [
    "rx", "ry", "rz", "tx", "ty", "tz", "c", "u0", "v0", "k1", "k2", "k3", "p1", "p2", "b1", "b2",
];

/// A camera's full parameter vector (all 16, fixed ones zero in a step).
pub(super) type CameraVector = SVector<f64, CAMERA_PARAMETERS>;
pub(super) type BlockMatrix = SMatrix<f64, 6, 6>;
pub(super) type BlockVector = SVector<f64, 6>;

/// One image observation: camera `camera` sees point `point` at `uv_px`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Index into the cameras.
    pub camera: usize,
    /// Index into the points.
    pub point: usize,
    /// Measured image coordinates, pixels.
    pub uv_px: Point2<f64>,
}

/// Which parameter groups are adjusted (`true`) or held (`false`), for every
/// camera alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[allow(
    clippy::struct_excessive_bools,
    reason = "each group is free or held on its own, as the user names them"
)]
pub struct ParameterGroups {
    /// Rotation and projection centre (never for the reference camera).
    pub exterior: bool,
    /// Principal distance `c`.
    pub principal_distance: bool,
    /// Principal point `(u₀, v₀)`.
    pub principal_point: bool,
    /// Radial distortion `k₁, k₂`.
    pub radial: bool,
    /// Radial distortion `k₃` (weakly determined by a bar: held by default).
    pub radial_k3: bool,
    /// Decentring distortion `p₁, p₂` (held by default: small in today's
    /// lenses, and a bar alone ties it to the principal point and the
    /// cameras' depth).
    pub decentring: bool,
    /// Affinity and shear `b₁, b₂` (held by default).
    pub affinity: bool,
}

/// The group names accepted by [`ParameterGroups::with_fixed`].
pub const GROUP_NAMES: [&str; 7] = [
    "exterior",
    "principal-distance",
    "principal-point",
    "radial",
    "k3",
    "decentring",
    "affinity",
];

impl Default for ParameterGroups {
    fn default() -> Self {
        Self {
            exterior: true,
            principal_distance: true,
            principal_point: true,
            radial: true,
            radial_k3: false,
            decentring: false,
            affinity: false,
        }
    }
}

impl ParameterGroups {
    /// Everything interior held: only poses (and points) adjusted, for
    /// cameras whose intrinsics are known.
    pub const EXTERIOR_ONLY: Self = Self {
        exterior: true,
        principal_distance: false,
        principal_point: false,
        radial: false,
        radial_k3: false,
        decentring: false,
        affinity: false,
    };

    /// These groups with the ones named in `names` held (see [`GROUP_NAMES`];
    /// `interior` holds every interior group).
    ///
    /// # Errors
    /// An unknown name, with the accepted ones.
    pub fn with_fixed<'a>(
        self,
        names: impl IntoIterator<Item = &'a str>,
    ) -> Result<Self, BundleError> {
        self.with_groups(names, false)
    }

    /// These groups with the ones named in `names` freed (see
    /// [`GROUP_NAMES`]; `interior` frees every interior group).
    ///
    /// # Errors
    /// An unknown name, with the accepted ones.
    pub fn with_free<'a>(
        self,
        names: impl IntoIterator<Item = &'a str>,
    ) -> Result<Self, BundleError> {
        self.with_groups(names, true)
    }

    /// The groups named in `names` set to `free`.
    fn with_groups<'a>(
        mut self,
        names: impl IntoIterator<Item = &'a str>,
        free: bool,
    ) -> Result<Self, BundleError> {
        for name in names {
            match name.trim() {
                "" => {}
                "exterior" => self.exterior = free,
                "principal-distance" => self.principal_distance = free,
                "principal-point" => self.principal_point = free,
                "radial" => self.radial = free,
                "k3" => self.radial_k3 = free,
                "decentring" => self.decentring = free,
                "affinity" => self.affinity = free,
                "interior" => {
                    self = Self {
                        exterior: self.exterior,
                        principal_distance: free,
                        principal_point: free,
                        radial: free,
                        radial_k3: free,
                        decentring: free,
                        affinity: free,
                    };
                }
                other => return Err(BundleError::UnknownGroup(other.to_owned())),
            }
        }
        Ok(self)
    }

    /// Per camera unknown: adjusted or not.
    /// Per camera unknown whether it is free (the reference camera's
    /// exterior never is).
    #[must_use]
    pub fn mask(self, reference: bool) -> [bool; CAMERA_PARAMETERS] {
        let exterior = self.exterior && !reference;
        [
            exterior,
            exterior,
            exterior,
            exterior,
            exterior,
            exterior,
            self.principal_distance,
            self.principal_point,
            self.principal_point,
            self.radial,
            self.radial,
            self.radial_k3,
            self.decentring,
            self.decentring,
            self.affinity,
            self.affinity,
        ]
    }
}

/// Settings of [`adjust`]. Units as named.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BundleConfig {
    /// A-priori σ of an image coordinate, pixels.
    pub image_sigma_px: f64,
    /// A-priori σ of the bar's length, metres.
    pub bar_length_sigma_m: f64,
    /// Free and held parameter groups.
    pub free: ParameterGroups,
    /// The camera whose exterior orientation defines the world frame.
    pub reference_camera: usize,
    /// Most Levenberg–Marquardt iterations per round.
    pub max_iterations: usize,
    /// Huber threshold on a residual's length, in a-priori σ.
    pub huber_threshold: f64,
    /// Rejection threshold, in robust σ of all residuals.
    pub rejection_threshold: f64,
    /// Most rounds of rejection and re-adjustment.
    pub max_rejection_rounds: usize,
    /// Converged when the cost falls by less than this fraction.
    pub cost_tolerance: f64,
}

impl Default for BundleConfig {
    fn default() -> Self {
        Self {
            image_sigma_px: 0.5,
            bar_length_sigma_m: 1e-4,
            free: ParameterGroups::default(),
            reference_camera: 0,
            max_iterations: 100,
            huber_threshold: 3.0,
            rejection_threshold: 5.0,
            max_rejection_rounds: 4,
            cost_tolerance: 1e-6,
        }
    }
}

/// What to adjust: cameras and points (initial approximations), the image
/// observations, and the bars as pairs of point indices of length
/// `bar_length_m`.
#[derive(Clone, Debug)]
pub struct BundleProblem {
    /// Cameras, initial approximations.
    pub cameras: Vec<Camera>,
    /// 3-D points, world frame, metres, initial approximations.
    pub points: Vec<Point3<f64>>,
    /// Image observations.
    pub observations: Vec<Observation>,
    /// Bars: indices of their two end points.
    pub bars: Vec<[usize; 2]>,
    /// The bar's known length, metres.
    pub bar_length_m: f64,
}

impl BundleProblem {
    /// The problem of a bar sequence: per position its two ends (start
    /// values) and per camera the ends' image positions in the same order
    /// (`None`: not seen); point `2k` and `2k + 1` are position `k`'s ends.
    ///
    /// # Errors
    /// Another count of positions in `views` than in `ends`, or a position
    /// with more views than cameras.
    pub fn from_bar_views(
        cameras: Vec<Camera>,
        views: &[Vec<Option<[Point2<f64>; 2]>>],
        ends: &[[Point3<f64>; 2]],
        bar_length_m: f64,
    ) -> Result<Self, BundleError> {
        if views.len() != ends.len() {
            return Err(BundleError::PositionCount {
                views: views.len(),
                ends: ends.len(),
            });
        }
        if let Some((position, frame)) = views
            .iter()
            .enumerate()
            .find(|(_, frame)| frame.len() > cameras.len())
        {
            return Err(BundleError::ViewCount {
                position,
                views: frame.len(),
                cameras: cameras.len(),
            });
        }
        let mut problem = Self {
            cameras,
            points: Vec::with_capacity(2 * ends.len()),
            observations: Vec::new(),
            bars: Vec::with_capacity(ends.len()),
            bar_length_m,
        };
        for (position, (frame, start)) in views.iter().zip(ends).enumerate() {
            let base = 2 * position;
            problem.points.extend(start);
            for (camera, view) in frame.iter().enumerate() {
                for (end, uv) in view.iter().flatten().enumerate() {
                    problem.observations.push(Observation {
                        camera,
                        point: base + end,
                        uv_px: *uv,
                    });
                }
            }
            problem.bars.push([base, base + 1]);
        }
        Ok(problem)
    }
}

/// Why the adjustment could not run.
#[derive(Debug, Error, PartialEq)]
pub enum BundleError {
    /// Bar views for another number of positions than start values.
    #[error("bar views of {views} positions but start values for {ends}")]
    PositionCount {
        /// Positions in the views.
        views: usize,
        /// Positions with start values.
        ends: usize,
    },
    /// A bar position seen by more views than there are cameras.
    #[error("bar position {position}: {views} views for {cameras} cameras")]
    ViewCount {
        /// The position.
        position: usize,
        /// Its views.
        views: usize,
        /// The cameras.
        cameras: usize,
    },
    /// No camera or no observation.
    #[error("nothing to adjust: {0}")]
    Empty(&'static str),
    /// An index beyond the cameras or points.
    #[error("observation {observation}: {what} index {index} out of range")]
    IndexOutOfRange {
        /// The observation.
        observation: usize,
        /// "camera" or "point".
        what: &'static str,
        /// The index given.
        index: usize,
    },
    /// A bar whose ends are not two distinct points, or a point in two bars.
    #[error("bar {bar}: {reason}")]
    BadBar {
        /// The bar.
        bar: usize,
        /// What is wrong.
        reason: String,
    },
    /// A value that is not finite.
    #[error("{0} is not finite")]
    NonFinite(String),
    /// The bar length is not a positive length.
    #[error("the bar length {0} m is not positive")]
    BadBarLength(f64),
    /// A camera without enough observations to determine its unknowns.
    #[error(
        "camera {camera} ({name}) has {observations} observations: too few for its {unknowns} free parameters"
    )]
    CameraUnderdetermined {
        /// The camera.
        camera: usize,
        /// Its name.
        name: String,
        /// Its (active) observations.
        observations: usize,
        /// Its free parameters.
        unknowns: usize,
    },
    /// Fewer observations than unknowns overall.
    #[error("{observations} observations for {unknowns} unknowns: more bar positions are needed")]
    TooFewObservations {
        /// Scalar observations.
        observations: usize,
        /// Unknowns.
        unknowns: usize,
    },
    /// Every camera parameter held: nothing to adjust.
    #[error(
        "every camera parameter is held (the reference camera's exterior is always): free a group (exterior, principal-distance, …)"
    )]
    NothingFree,
    /// No bar: the scale is undefined.
    #[error("no bar seen in two or more views: the scale is undefined")]
    NoScale,
    /// An unknown parameter group name.
    #[error(
        "unknown parameter group {0:?}; groups: exterior, principal-distance, principal-point, radial, k3, decentring, affinity, interior"
    )]
    UnknownGroup(String),
    /// The reference camera index is out of range.
    #[error("reference camera {0} out of range")]
    BadReference(usize),
}

/// A point block: one bar (two points) or one lone point.
#[derive(Clone, Debug)]
pub(super) struct Block {
    pub(super) points: [Option<usize>; 2],
    pub(super) bar: Option<usize>,
    /// Cameras observing the block, sorted, unique.
    pub(super) cameras: Vec<usize>,
    pub(super) active: bool,
}

/// Per camera, the free parameters (indices into the 16) in the order of
/// the compact unknowns: the per-camera normal equations carry `P` (the
/// most any camera has; unused slots are zero), the reduced camera system
/// only the free ones, camera after camera from `offsets`. Per point, its
/// block and its slot in it.
pub(super) struct Layout {
    pub(super) columns: Vec<Vec<usize>>,
    pub(super) offsets: Vec<usize>,
    /// Free camera unknowns in all: the reduced system's size.
    pub(super) unknowns: usize,
    pub(super) slot_of_point: Vec<(usize, usize)>,
}

impl Layout {
    pub(super) fn new(
        masks: &[[bool; CAMERA_PARAMETERS]],
        blocks: &[Block],
        point_count: usize,
    ) -> Self {
        let mut slot_of_point = vec![(0, 0); point_count];
        for (index, block) in blocks.iter().enumerate() {
            for (slot, point) in block.points.iter().enumerate() {
                if let Some(point) = point {
                    slot_of_point[*point] = (index, slot);
                }
            }
        }
        let columns: Vec<Vec<usize>> = masks
            .iter()
            .map(|mask| (0..CAMERA_PARAMETERS).filter(|&k| mask[k]).collect())
            .collect();
        let mut offsets = Vec::with_capacity(columns.len());
        let mut unknowns = 0;
        for free in &columns {
            offsets.push(unknowns);
            unknowns += free.len();
        }
        Self {
            columns,
            offsets,
            unknowns,
            slot_of_point,
        }
    }
}

/// The most free parameters of any camera.
pub(super) fn widest(masks: &[[bool; CAMERA_PARAMETERS]]) -> usize {
    masks
        .iter()
        .map(|mask| mask.iter().filter(|&&free| free).count())
        .max()
        .unwrap_or(0)
}

/// State of the unknowns.
#[derive(Clone)]
pub(super) struct Estimate {
    pub(super) cameras: Vec<Camera>,
    pub(super) points: Vec<Point3<f64>>,
}

/// Checks and prepares a problem; blocks of points.
pub(super) fn validate(
    problem: &BundleProblem,
    config: &BundleConfig,
) -> Result<Vec<Block>, BundleError> {
    if problem.cameras.is_empty() {
        return Err(BundleError::Empty("no cameras"));
    }
    if problem.observations.is_empty() {
        return Err(BundleError::Empty("no observations"));
    }
    if config.reference_camera >= problem.cameras.len() {
        return Err(BundleError::BadReference(config.reference_camera));
    }
    if !(problem.bar_length_m > 0.0 && problem.bar_length_m.is_finite()) {
        return Err(BundleError::BadBarLength(problem.bar_length_m));
    }
    for (index, camera) in problem.cameras.iter().enumerate() {
        let pose = camera.world_from_camera.0;
        let finite = camera.interior.to_array().iter().all(|v| v.is_finite())
            && pose.translation.vector.iter().all(|v| v.is_finite())
            && pose.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(BundleError::NonFinite(format!(
                "camera {index} ({})",
                camera.name
            )));
        }
    }
    for (index, point) in problem.points.iter().enumerate() {
        if !point.coords.iter().all(|v| v.is_finite()) {
            return Err(BundleError::NonFinite(format!("point {index}")));
        }
    }
    for (index, observation) in problem.observations.iter().enumerate() {
        if observation.camera >= problem.cameras.len() {
            return Err(BundleError::IndexOutOfRange {
                observation: index,
                what: "camera",
                index: observation.camera,
            });
        }
        if observation.point >= problem.points.len() {
            return Err(BundleError::IndexOutOfRange {
                observation: index,
                what: "point",
                index: observation.point,
            });
        }
        if !(observation.uv_px.x.is_finite() && observation.uv_px.y.is_finite()) {
            return Err(BundleError::NonFinite(format!("observation {index}")));
        }
    }
    if problem.bars.is_empty() {
        return Err(BundleError::NoScale);
    }
    let mut block_of_point = vec![None; problem.points.len()];
    let mut blocks = Vec::new();
    for (bar, &[a, b]) in problem.bars.iter().enumerate() {
        if a == b || a >= problem.points.len() || b >= problem.points.len() {
            return Err(BundleError::BadBar {
                bar,
                reason: format!("ends {a} and {b} are not two of the points"),
            });
        }
        for end in [a, b] {
            if block_of_point[end].is_some() {
                return Err(BundleError::BadBar {
                    bar,
                    reason: format!("point {end} is already the end of another bar"),
                });
            }
            block_of_point[end] = Some((blocks.len(), usize::from(end == b)));
        }
        blocks.push(Block {
            points: [Some(a), Some(b)],
            bar: Some(bar),
            cameras: Vec::new(),
            active: true,
        });
    }
    for (point, slot) in block_of_point.iter_mut().enumerate() {
        if slot.is_none() {
            *slot = Some((blocks.len(), 0));
            blocks.push(Block {
                points: [Some(point), None],
                bar: None,
                cameras: Vec::new(),
                active: true,
            });
        }
    }
    for observation in &problem.observations {
        if let Some((block, _)) = block_of_point[observation.point] {
            blocks[block].cameras.push(observation.camera);
        }
    }
    for block in &mut blocks {
        block.cameras.sort_unstable();
        block.cameras.dedup();
    }
    Ok(blocks)
}

/// Blocks with an end seen in fewer than two active views drop out, with
/// their observations.
pub(super) fn drop_weak_blocks(
    problem: &BundleProblem,
    blocks: &mut [Block],
    active: &mut [bool],
    dropped_bars: &mut Vec<usize>,
) {
    let mut views = vec![0_usize; problem.points.len()];
    for (observation, _) in problem
        .observations
        .iter()
        .zip(&*active)
        .filter(|(_, a)| **a)
    {
        views[observation.point] += 1;
    }
    let mut dropped_points = vec![false; problem.points.len()];
    for block in blocks.iter_mut().filter(|b| b.active) {
        if block.points.iter().flatten().any(|&p| views[p] < 2) {
            block.active = false;
            if let Some(bar) = block.bar {
                dropped_bars.push(bar);
            }
            for &p in block.points.iter().flatten() {
                dropped_points[p] = true;
            }
        }
    }
    for (observation, flag) in problem.observations.iter().zip(active.iter_mut()) {
        if dropped_points[observation.point] {
            *flag = false;
        }
    }
}

/// Scalar observations and unknowns of the active problem.
pub(super) fn counts(
    blocks: &[Block],
    active: &[bool],
    masks: &[[bool; CAMERA_PARAMETERS]],
) -> (usize, usize) {
    let unknowns = masks
        .iter()
        .map(|m| m.iter().filter(|f| **f).count())
        .sum::<usize>()
        + blocks
            .iter()
            .filter(|b| b.active)
            .map(|b| 3 * b.points.iter().flatten().count())
            .sum::<usize>();
    let observations = 2 * active.iter().filter(|a| **a).count()
        + blocks
            .iter()
            .filter(|b| b.active && b.bar.is_some())
            .count();
    (observations, unknowns)
}

/// Enough observations for every camera and overall.
pub(super) fn check_counts(
    problem: &BundleProblem,
    blocks: &[Block],
    active: &[bool],
    masks: &[[bool; CAMERA_PARAMETERS]],
) -> Result<(), BundleError> {
    if !blocks.iter().any(|b| b.active && b.bar.is_some()) {
        return Err(BundleError::NoScale);
    }
    for (c, camera) in problem.cameras.iter().enumerate() {
        let free = masks[c].iter().filter(|f| **f).count();
        let observations = problem
            .observations
            .iter()
            .zip(active)
            .filter(|(o, a)| o.camera == c && **a)
            .count();
        if 2 * observations < free + 1 {
            return Err(BundleError::CameraUnderdetermined {
                camera: c,
                name: camera.name.clone(),
                observations,
                unknowns: free,
            });
        }
    }
    let (observations, unknowns) = counts(blocks, active, masks);
    if observations <= unknowns {
        return Err(BundleError::TooFewObservations {
            observations,
            unknowns,
        });
    }
    Ok(())
}
