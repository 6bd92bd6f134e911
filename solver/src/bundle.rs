//! Self-calibrating bundle adjustment with a reference bar (section 2.2 of
//! the paper, after Maas 1998).
//!
//! ## Unknowns
//!
//! Per camera 16 parameters: the pose increment `(δθ, δt)` of
//! [`crate::camera`] (`R ← R · exp([δθ]×)`, `t ← t + δt`) and the ten interior
//! parameters in the order of [`crate::camera::INTERIOR_PARAMETERS`]; groups of
//! them are free or fixed ([`ParameterGroups`]). Per 3-D point its world
//! position. The datum: the reference camera's exterior orientation is fixed
//! (origin and axes), the bar fixes the scale.
//!
//! ## Observations
//!
//! - image coordinates `(u, v)` of a point in a camera, a-priori σ
//!   [`BundleConfig::image_sigma_px`] per coordinate:
//!   `e = (u, v) − project(camera, point)`;
//! - for each bar, its length: `e = L − |A − B|`, σ
//!   [`BundleConfig::bar_length_sigma_m`]; `∂|A − B|/∂A = dᵀ`,
//!   `∂|A − B|/∂B = −dᵀ` with `d = (A − B)/|A − B|`.
//!
//! ## Solution
//!
//! Levenberg–Marquardt on the normal equations `(JᵀWJ + λD) δ = JᵀWe`
//! (`D` the diagonal of `JᵀWJ`). The points are grouped in blocks — a bar's
//! two ends (6 unknowns, coupled by the length), or a lone tie point (3) —
//! so the normal matrix is
//!
//! ```text
//! | U   W |   camera × camera (dense, 16 n)   camera × block
//! | Wᵀ  V |   V block diagonal (6 × 6 per block)
//! ```
//!
//! and the blocks are eliminated (Schur complement): `S = U − W V⁻¹ Wᵀ`,
//! `S δ_cam = g_cam − W V⁻¹ g_pt`, then `δ_b = V_b⁻¹ (g_b − W_bᵀ δ_cam)` per
//! block. The cost of an iteration is linear in the number of bar positions;
//! only `S` (one row per free camera unknown) is solved densely.
//!
//! Every term is a product of whitened rows `R J` (`RᵀR` the observation's
//! weight): `U` is one matrix product per camera, `S −= Y_b Y_bᵀ` with
//! `Y_b = W_b L_b⁻ᵀ` (`V_b = L_b L_bᵀ`) one product per batch of blocks.
//!
//! ## Convergence
//!
//! An iteration has converged when the cost fell by less than
//! [`BundleConfig::cost_tolerance`] (relative), or when what further steps
//! can still gain — extrapolated from the contraction of the last two
//! decreases — is below it (`crate::lsq::damping::Decreases`): the step that
//! would only confirm the minimum is not paid for. Close to the minimum
//! (the last decrease below 10 %) a step is first tried with the last
//! system's factors held for the new gradient (a chord step: no `U`, `W`,
//! `V` or `S` formed, a third of an iteration); the system is formed anew
//! when that step does not lower the cost or contracts slowly.
//!
//! ## Robustness
//!
//! Image residuals are weighted by Huber's loss at
//! [`BundleConfig::huber_threshold`] σ (iteratively reweighted). After
//! convergence, an observation whose residual exceeds
//! [`BundleConfig::rejection_threshold`] times the robust scale of all
//! residuals (their median over `√(2 ln 2)`, the median of a 2-D Gaussian's
//! radius) is rejected and the adjustment repeated; a point left in fewer than
//! two views drops out with its bar. Everything rejected is reported.
//!
//! ## Precision
//!
//! With `σ₀² = cost / redundancy` (a posteriori variance of unit weight) the
//! camera parameters' covariance is `σ₀² S⁻¹` at the solution: the factor
//! of the converging step's `S` where its damping is below 10⁻⁶ (it changes
//! the standard deviations by less than a millionth), else `S` formed
//! undamped.

use nalgebra::{
    DMatrix, DVector, Matrix2, Point2, Point3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3,
};
use thiserror::Error;

use crate::camera::{Camera, Interior};
use crate::lsq::damping::{Damping, Decreases, TRUSTED_CONTRACTION, Verdict};
use crate::lsq::robust::Loss;

/// Unknowns per camera: 6 pose + 10 interior.
pub const CAMERA_PARAMETERS: usize = 16;

/// Names of a camera's unknowns, in their order.
pub const CAMERA_PARAMETER_NAMES: [&str; CAMERA_PARAMETERS] = [
    "rx", "ry", "rz", "tx", "ty", "tz", "c", "u0", "v0", "k1", "k2", "k3", "p1", "p2", "b1", "b2",
];

/// A camera's full parameter vector (all 16, fixed ones zero in a step).
type CameraVector = SVector<f64, CAMERA_PARAMETERS>;
type BlockMatrix = SMatrix<f64, 6, 6>;
type BlockVector = SVector<f64, 6>;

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
    #[must_use]
    pub fn from_bar_views(
        cameras: Vec<Camera>,
        views: &[Vec<Option<[Point2<f64>; 2]>>],
        ends: &[[Point3<f64>; 2]],
        bar_length_m: f64,
    ) -> Self {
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
        problem
    }
}

/// Why the adjustment could not run.
#[derive(Debug, Error, PartialEq)]
pub enum BundleError {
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

/// How the adjustment ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The cost stopped falling.
    Converged,
    /// [`BundleConfig::max_iterations`] reached.
    MaxIterations,
    /// No step lowered the cost (damping at its limit).
    NoProgress,
    /// The reduced camera system could not be factored even with damping:
    /// the geometry leaves some parameters undetermined.
    Singular,
}

/// One iteration, as handed to the progress callback.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationReport {
    /// Rejection round (0 first).
    pub round: usize,
    /// Iteration within the round (1 first).
    pub iteration: usize,
    /// Robust cost after the iteration (weighted squared residuals).
    pub cost: f64,
    /// RMS of the image residuals per coordinate, pixels.
    pub rms_px: f64,
    /// The damping λ.
    pub damping: f64,
    /// Whether the step was taken.
    pub accepted: bool,
}

/// Results per camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraReport {
    /// Active observations.
    pub observations: usize,
    /// Rejected observations.
    pub rejected: usize,
    /// RMS of the residuals per coordinate, pixels.
    pub rms_px: f64,
    /// Standard deviation of each unknown in the order of
    /// [`CAMERA_PARAMETER_NAMES`] (rad, m, px, dimensionless), `None` where
    /// held.
    pub sigmas: [Option<f64>; CAMERA_PARAMETERS],
}

/// The adjusted cameras and points with the adjustment's report.
#[derive(Clone, Debug)]
pub struct BundleSolution {
    /// Cameras after adjustment.
    pub cameras: Vec<Camera>,
    /// Points after adjustment (those dropped keep their last estimate).
    pub points: Vec<Point3<f64>>,
    /// Report.
    pub report: BundleReport,
}

/// What the adjustment did and how well it fits.
#[derive(Clone, Debug, PartialEq)]
pub struct BundleReport {
    /// How it ended (last round).
    pub termination: Termination,
    /// Iterations over all rounds.
    pub iterations: usize,
    /// Rejection rounds run.
    pub rounds: usize,
    /// Final robust cost.
    pub cost: f64,
    /// A-posteriori σ of unit weight (1 when the a-priori σ were right).
    pub sigma0: f64,
    /// Per camera.
    pub cameras: Vec<CameraReport>,
    /// Rejected observations (indices into the problem's observations).
    pub rejected_observations: Vec<usize>,
    /// Bars dropped (an end left in fewer than two views).
    pub dropped_bars: Vec<usize>,
    /// Points dropped (left in fewer than two views, or an end of a dropped
    /// bar), sorted.
    pub dropped_points: Vec<usize>,
    /// Adjusted length of each bar, metres (`None` for a dropped bar).
    pub bar_lengths_m: Vec<Option<f64>>,
    /// Image residuals `(u, v)` of every observation, pixels (after the
    /// adjustment; rejected ones included; `None` where a point cannot be
    /// projected, behind its camera or dropped).
    pub residuals_px: Vec<Option<Vector2<f64>>>,
}

/// A point block: one bar (two points) or one lone point.
#[derive(Clone, Debug)]
struct Block {
    points: [Option<usize>; 2],
    bar: Option<usize>,
    /// Cameras observing the block, sorted, unique.
    cameras: Vec<usize>,
    active: bool,
}

/// Per camera, the free parameters (indices into the 16) in the order of
/// the compact unknowns: the per-camera normal equations carry `P` (the
/// most any camera has; unused slots are zero), the reduced camera system
/// only the free ones, camera after camera from `offsets`. Per point, its
/// block and its slot in it.
struct Layout {
    columns: Vec<Vec<usize>>,
    offsets: Vec<usize>,
    /// Free camera unknowns in all: the reduced system's size.
    unknowns: usize,
    slot_of_point: Vec<(usize, usize)>,
}

impl Layout {
    fn new(masks: &[[bool; CAMERA_PARAMETERS]], blocks: &[Block], point_count: usize) -> Self {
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
fn widest(masks: &[[bool; CAMERA_PARAMETERS]]) -> usize {
    masks
        .iter()
        .map(|mask| mask.iter().filter(|&&free| free).count())
        .max()
        .unwrap_or(0)
}

/// The linearised system at the current estimate, `P` unknowns per camera.
struct Normals<const P: usize> {
    u: Vec<SMatrix<f64, P, P>>,
    g_camera: Vec<SVector<f64, P>>,
    v: Vec<BlockMatrix>,
    g_block: Vec<BlockVector>,
    /// Per block, per camera slot (parallel to `Block::cameras`), flat:
    /// block `b`'s start is `w_start[b]`.
    w: Vec<SMatrix<f64, P, 6>>,
    w_start: Vec<usize>,
}

/// State of the unknowns.
#[derive(Clone)]
struct Estimate {
    cameras: Vec<Camera>,
    points: Vec<Point3<f64>>,
}

/// Checks and prepares a problem; blocks of points.
fn validate(problem: &BundleProblem, config: &BundleConfig) -> Result<Vec<Block>, BundleError> {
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

/// Adjusts `problem`; `progress` hears of every iteration.
///
/// # Errors
/// Input that cannot be adjusted (see [`BundleError`]); a geometry that does
/// not converge is a [`Termination`] in the report, not an error.
pub fn adjust(
    problem: &BundleProblem,
    config: &BundleConfig,
    progress: &mut dyn FnMut(&IterationReport),
) -> Result<BundleSolution, BundleError> {
    let blocks = validate(problem, config)?;
    let masks: Vec<[bool; CAMERA_PARAMETERS]> = (0..problem.cameras.len())
        .map(|c| config.free.mask(c == config.reference_camera))
        .collect();
    if masks.iter().flatten().all(|free| !free) {
        return Err(BundleError::NothingFree);
    }
    // The normal equations are sized at compile time: the smallest of a few
    // widths that holds every camera's free parameters.
    match widest(&masks) {
        0..=5 => adjust_sized::<5>(problem, config, progress, blocks, &masks),
        6 => adjust_sized::<6>(problem, config, progress, blocks, &masks),
        7..=8 => adjust_sized::<8>(problem, config, progress, blocks, &masks),
        9..=11 => adjust_sized::<11>(problem, config, progress, blocks, &masks),
        12..=13 => adjust_sized::<13>(problem, config, progress, blocks, &masks),
        _ => adjust_sized::<16>(problem, config, progress, blocks, &masks),
    }
}

/// [`adjust`] with `P` compact unknowns per camera.
#[allow(
    clippy::too_many_lines,
    reason = "the rounds of adjustment and rejection read best in one place"
)]
fn adjust_sized<const P: usize>(
    problem: &BundleProblem,
    config: &BundleConfig,
    progress: &mut dyn FnMut(&IterationReport),
    mut blocks: Vec<Block>,
    masks: &[[bool; CAMERA_PARAMETERS]],
) -> Result<BundleSolution, BundleError> {
    let layout = Layout::new(masks, &blocks, problem.points.len());
    let mut active = vec![true; problem.observations.len()];
    let mut estimate = Estimate {
        cameras: problem.cameras.clone(),
        points: problem.points.clone(),
    };
    let mut rejected: Vec<usize> = Vec::new();
    let mut dropped_bars: Vec<usize> = Vec::new();
    let mut termination = Termination::Converged;
    let mut iterations = 0;
    let mut rounds = 0;
    let mut last_system = None;
    // The reduced system of the converging step, when its damping is small
    // enough for the covariance.
    let mut final_system: Option<nalgebra::linalg::Cholesky<f64, nalgebra::Dyn>> = None;
    // Every observation's residual at the estimate of the last round.
    let mut final_residuals = Vec::new();
    for round in 0..=config.max_rejection_rounds {
        rounds = round + 1;
        drop_weak_blocks(problem, &mut blocks, &mut active, &mut dropped_bars);
        check_counts(problem, &blocks, &active, masks)?;
        let mut damping = Damping::new(1e-4);
        let mut descent = Descent::start(problem, &estimate, &blocks, &active, config);
        termination = Termination::MaxIterations;
        // The factors of the last accepted full step's system (that of
        // `last_system`).
        let mut held: Option<Factored> = None;
        for iteration in 1..=config.max_iterations {
            iterations += 1;
            let mut accepted = false;
            final_system = None;
            // Close to the minimum the steps are small and the system
            // barely changes: a step with the held system, for the gradient
            // here, costs a third of a linearisation and solve.
            if let (Some(factored), Some(normals)) = (&held, &last_system)
                && descent.last_decrease() < NEAR_MINIMUM
            {
                let gradient = gradient::<P>(
                    problem,
                    &estimate,
                    &blocks,
                    &active,
                    &layout,
                    &descent.weights,
                );
                let candidate = solve_held(normals, factored, &blocks, &layout, &gradient)
                    .map(|step| apply_step(&estimate, &blocks, &step));
                if let Some(candidate) = candidate {
                    let candidate_residuals =
                        Residuals::of(problem, &candidate, &blocks, &active, &descent.weights);
                    let candidate_cost = candidate_residuals.cost(&descent.weights);
                    if candidate_cost < descent.cost {
                        let converged =
                            damping.judge(descent.cost, candidate_cost, config.cost_tolerance)
                                == Verdict::Accepted { converged: true };
                        // A slow contraction: the system has moved on.
                        if descent.decrease_to(candidate_cost)
                            > TRUSTED_CONTRACTION * descent.last_decrease()
                        {
                            held = None;
                        }
                        let rest_below = descent.take(candidate_residuals, candidate_cost, config);
                        estimate = candidate;
                        accepted = true;
                        if converged || rest_below {
                            termination = Termination::Converged;
                            final_system = held.as_ref().map(|f| f.reduced.clone());
                        }
                    }
                }
            }
            if !accepted {
                held = None;
                // One system alive at a time: the last one's memory serves.
                let normals = linearise::<P>(
                    problem,
                    &estimate,
                    &blocks,
                    &active,
                    &layout,
                    &descent.weights,
                    last_system.take(),
                );
                let mut tries = 0;
                loop {
                    tries += 1;
                    let lambda = damping.lambda;
                    let Some((step, factored)) = solve_step(&normals, &blocks, &layout, lambda)
                    else {
                        damping.lambda *= 10.0;
                        if damping.lambda > 1e16 {
                            termination = Termination::Singular;
                            break;
                        }
                        continue;
                    };
                    let candidate = apply_step(&estimate, &blocks, &step);
                    let candidate_residuals =
                        Residuals::of(problem, &candidate, &blocks, &active, &descent.weights);
                    let candidate_cost = candidate_residuals.cost(&descent.weights);
                    if let Verdict::Accepted { converged } =
                        damping.judge(descent.cost, candidate_cost, config.cost_tolerance)
                    {
                        let rest_below = descent.take(candidate_residuals, candidate_cost, config);
                        estimate = candidate;
                        accepted = true;
                        if converged || rest_below {
                            termination = Termination::Converged;
                            if lambda <= COVARIANCE_DAMPING {
                                final_system = Some(factored.reduced.clone());
                            }
                        }
                        held = (lambda <= HOLD_DAMPING).then_some(factored);
                        break;
                    }
                    if damping.lambda > 1e16 || tries > 30 {
                        termination = Termination::NoProgress;
                        break;
                    }
                }
                // On convergence the last step is tiny: these normals serve
                // for the precision without linearising again.
                last_system = Some(normals);
            }
            progress(&IterationReport {
                round,
                iteration,
                cost: descent.cost,
                rms_px: descent.residuals.rms_px,
                damping: damping.lambda,
                accepted,
            });
            if !accepted {
                // No step helps: the current estimate is the minimum.
                if termination == Termination::NoProgress {
                    termination = Termination::Converged;
                }
                break;
            }
            if termination == Termination::Converged {
                break;
            }
        }
        if termination != Termination::Converged {
            last_system = Some(linearise::<P>(
                problem,
                &estimate,
                &blocks,
                &active,
                &layout,
                &descent.weights,
                last_system.take(),
            ));
        }
        // Rejection against the robust scale of the residuals.
        final_residuals = residuals_px(problem, &estimate);
        let lengths: Vec<f64> = final_residuals
            .iter()
            .zip(&active)
            .filter(|(_, a)| **a)
            .filter_map(|(r, _)| r.map(|r| r.norm()))
            .collect();
        // Residuals are smaller than the noise by the share of the
        // observations spent on the unknowns: undo that for the scale.
        let (scalar, unknowns) = counts(&blocks, &active, masks);
        let redundancy_share =
            (scalar.saturating_sub(unknowns).max(1) as f64 / scalar.max(1) as f64).sqrt();
        let scale = median(lengths) / (2.0 * std::f64::consts::LN_2).sqrt() / redundancy_share;
        let limit = config.rejection_threshold * scale.max(1e-9);
        let mut newly = 0;
        for (index, residual) in final_residuals.iter().enumerate() {
            if active[index] && residual.is_none_or(|r| r.norm() > limit) {
                active[index] = false;
                rejected.push(index);
                newly += 1;
            }
        }
        if newly == 0 || termination == Termination::Singular {
            break;
        }
    }
    // The estimate has not moved since the last round's residuals.
    let a_priori = Weights::new(config);
    let active_residuals = final_residuals
        .iter()
        .zip(&active)
        .filter(|(_, a)| **a)
        .map(|(r, _)| *r);
    let cost =
        Residuals::from_image_residuals(active_residuals, problem, &estimate, &blocks, &a_priori)
            .cost(&a_priori);
    let (scalar_observations, unknowns) = counts(&blocks, &active, masks);
    let redundancy = scalar_observations.saturating_sub(unknowns).max(1);
    let sigma0 = (cost / redundancy as f64).sqrt();
    let covariance = match final_system {
        Some(reduced) if termination == Termination::Converged => Some(reduced.inverse()),
        _ => last_system
            .as_ref()
            .and_then(|normals| camera_covariance(normals, &blocks, &layout)),
    };
    let cameras = (0..problem.cameras.len())
        .map(|c| {
            let count = |want: bool| {
                problem
                    .observations
                    .iter()
                    .zip(&active)
                    .filter(|(o, a)| o.camera == c && **a == want)
                    .count()
            };
            let mut sigmas = [None; CAMERA_PARAMETERS];
            if let Some(covariance) = &covariance {
                for (slot, &k) in layout.columns[c].iter().enumerate() {
                    let index = layout.offsets[c] + slot;
                    let variance = covariance[(index, index)];
                    sigmas[k] = Some(sigma0 * variance.max(0.0).sqrt());
                }
            }
            CameraReport {
                observations: count(true),
                rejected: count(false),
                rms_px: image_rms_px(problem, &final_residuals, &active, c),
                sigmas,
            }
        })
        .collect();
    let bar_lengths_m = blocks
        .iter()
        .filter_map(|block| {
            let bar = block.bar?;
            let length = match block.points {
                [Some(a), Some(b)] if block.active => {
                    Some((estimate.points[a] - estimate.points[b]).norm())
                }
                _ => None,
            };
            Some((bar, length))
        })
        .fold(
            vec![None; problem.bars.len()],
            |mut lengths, (bar, length)| {
                lengths[bar] = length;
                lengths
            },
        );
    let residuals_px = final_residuals;
    rejected.sort_unstable();
    dropped_bars.sort_unstable();
    let mut dropped_points: Vec<usize> = blocks
        .iter()
        .filter(|b| !b.active)
        .flat_map(|b| b.points.iter().flatten().copied())
        .collect();
    dropped_points.sort_unstable();
    Ok(BundleSolution {
        cameras: estimate.cameras,
        points: estimate.points,
        report: BundleReport {
            termination,
            iterations,
            rounds,
            cost,
            sigma0,
            cameras,
            rejected_observations: rejected,
            dropped_bars,
            dropped_points,
            bar_lengths_m,
            residuals_px,
        },
    })
}

/// The largest damping `λ` at which the converging step's reduced system
/// stands for the undamped one in the covariance: `λ · diag` then changes
/// the parameters' standard deviations by less than a millionth, and the
/// reduction is not formed once more for them.
const COVARIANCE_DAMPING: f64 = 1e-6;

/// The largest damping `λ` of a system held for chord steps: one damped
/// more is far from the Gauss–Newton step.
const HOLD_DAMPING: f64 = 1e-3;

/// A step that lowers the cost by less than this fraction is close to the
/// minimum:
/// - the residuals beyond the Huber threshold enter with Newton's Hessian
///   from then on ([`Weights`]);
/// - the next step is first tried with the last system held (its factors,
///   for the new gradient): a chord step. It contracts by the system's
///   change over the last step, and by the IRLS weights' difference from
///   Newton's where the system has them (the share of information from
///   residuals beyond the threshold); a chord step that contracts less
///   than [`TRUSTED_CONTRACTION`] drops the held system.
const NEAR_MINIMUM: f64 = 0.1;

/// A round's cost at the current estimate, with the weights it is measured
/// in and the decreases so far.
struct Descent {
    weights: Weights,
    residuals: Residuals,
    cost: f64,
    decreases: Decreases,
}

impl Descent {
    /// At `estimate`, the weights adapted to its residuals.
    fn start(
        problem: &BundleProblem,
        estimate: &Estimate,
        blocks: &[Block],
        active: &[bool],
        config: &BundleConfig,
    ) -> Self {
        let mut weights = Weights::new(config);
        let residuals = Residuals::of(problem, estimate, blocks, active, &weights);
        weights.adapt(&residuals, config);
        let cost = residuals.cost(&weights);
        Self {
            weights,
            residuals,
            cost,
            decreases: Decreases::default(),
        }
    }

    /// The relative decrease of the last accepted step (infinite before
    /// the first).
    fn last_decrease(&self) -> f64 {
        self.decreases.last().unwrap_or(f64::INFINITY)
    }

    /// The relative decrease from the current cost to `candidate_cost`.
    fn decrease_to(&self, candidate_cost: f64) -> f64 {
        (self.cost - candidate_cost) / self.cost
    }

    /// Moves to a candidate of lower cost, with its residuals: the weights
    /// adapt (near the minimum, Newton's Hessian of the Huber cost from here
    /// on, the IRLS weights having settled); `true` when what further steps
    /// can gain is below the tolerance ([`Decreases`]).
    fn take(&mut self, residuals: Residuals, candidate_cost: f64, config: &BundleConfig) -> bool {
        let relative = self.decrease_to(candidate_cost);
        let rest_below = self.decreases.rest_below(relative, config.cost_tolerance);
        self.weights.newton |= relative < NEAR_MINIMUM;
        self.residuals = residuals;
        self.weights.adapt(&self.residuals, config);
        self.cost = self.residuals.cost(&self.weights);
        rest_below
    }
}

/// Inverse variances and the robust threshold.
///
/// The Huber threshold is `huber_threshold` times the larger of the
/// a-priori σ and the robust σ of the current residuals (their median
/// length over `√(2 ln 2)`, that of a 2-D normal), after Huber's proposal 2
/// of estimating the scale with the fit: from a start whose residuals are
/// all large, a threshold at the a-priori σ would down-weight every
/// observation and the first steps would solve a distorted problem.
///
/// Far from the minimum each residual beyond the threshold enters the
/// normal equations with its IRLS weight `ρ' = h / s` (Ceres' choice for
/// a loss with `ρ'' < 0`); that fixed point converges only linearly, at the
/// share of each point's information that comes from such residuals. Near
/// the minimum (`newton`) they enter with Newton's Hessian of the Huber
/// cost instead, `ρ' Jᵀ (I − r̂ r̂ᵀ) J` (the cone has no curvature along the
/// residual): the last iterations then converge quadratically. Far from
/// it that Hessian lets large residuals pull freely, so it waits until a
/// step lowers the cost by less than [`NEAR_MINIMUM`].
struct Weights {
    image: f64,
    /// `√image`, the whitening of a residual inside the threshold.
    image_root: f64,
    bar: f64,
    /// Huber threshold on a residual's length, a-priori σ.
    huber: f64,
    newton: bool,
}

impl Weights {
    fn new(config: &BundleConfig) -> Self {
        Self {
            image: 1.0 / (config.image_sigma_px * config.image_sigma_px),
            image_root: 1.0 / config.image_sigma_px,
            bar: 1.0 / (config.bar_length_sigma_m * config.bar_length_sigma_m),
            huber: config.huber_threshold,
            newton: false,
        }
    }

    /// The threshold at `residuals`' robust scale, never below the
    /// configured one.
    fn adapt(&mut self, residuals: &Residuals, config: &BundleConfig) {
        self.huber = config.huber_threshold * residuals.robust_scale().max(1.0);
    }

    /// The square root `R` of the 2 × 2 weight `H = RᵀR` of image residual
    /// `e` (pixels) in the normal equations, and the scalar weight of its
    /// gradient `ρ'/σ²`. `R` whitens the residual's Jacobian rows, so that
    /// every term of the normal equations is a product of whitened rows:
    /// `R = √w I` inside the threshold, `R = √w (I − r̂ r̂ᵀ)` beyond it with
    /// Newton's Hessian (a projection: `RᵀR = w (I − r̂ r̂ᵀ)`).
    fn image_weights(&self, e: &Vector2<f64>) -> (Matrix2<f64>, f64) {
        let s2 = e.norm_squared() * self.image;
        if s2 <= self.huber * self.huber {
            // Inside the threshold (most residuals): no square roots.
            return (Matrix2::identity() * self.image_root, self.image);
        }
        let weight = self.image * self.huber(s2).1;
        let root = weight.sqrt();
        if !self.newton || s2.sqrt() <= self.huber {
            return (Matrix2::identity() * root, weight);
        }
        let radial = e / e.norm();
        (
            (Matrix2::identity() - radial * radial.transpose()) * root,
            weight,
        )
    }

    /// Huber's `ρ(s²)` for a residual of `s` σ, and its IRLS weight `ρ'`.
    fn huber(&self, s2: f64) -> (f64, f64) {
        let loss = Loss::Huber {
            threshold: self.huber,
        };
        (loss.rho(s2), loss.weight(s2))
    }
}

/// Blocks with an end seen in fewer than two active views drop out, with
/// their observations.
fn drop_weak_blocks(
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
fn counts(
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
fn check_counts(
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

/// `(u, v)` measured minus projected, pixels, through the cameras'
/// projectors; `None` behind the camera.
fn residual_px(
    projectors: &[crate::camera::Projector<'_>],
    estimate: &Estimate,
    observation: &Observation,
) -> Option<Vector2<f64>> {
    let projected = projectors[observation.camera].project(&estimate.points[observation.point])?;
    Some(observation.uv_px - projected)
}

/// Every observation's `(u, v)` measured minus projected, pixels; `None`
/// behind the camera.
fn residuals_px(problem: &BundleProblem, estimate: &Estimate) -> Vec<Option<Vector2<f64>>> {
    let projectors: Vec<_> = estimate.cameras.iter().map(Camera::projector).collect();
    problem
        .observations
        .iter()
        .map(|o| residual_px(&projectors, estimate, o))
        .collect()
}

/// RMS per coordinate of one camera's active image residuals (those of
/// [`residuals_px`]).
fn image_rms_px(
    problem: &BundleProblem,
    residuals: &[Option<Vector2<f64>>],
    active: &[bool],
    camera: usize,
) -> f64 {
    let (sum, count) = problem
        .observations
        .iter()
        .zip(residuals)
        .zip(active)
        .filter(|((o, _), a)| **a && o.camera == camera)
        .filter_map(|((_, r), _)| *r)
        .fold((0.0, 0_usize), |(s, n), r| (s + r.norm_squared(), n + 1));
    (sum / (2 * count.max(1)) as f64).sqrt()
}

/// The residuals of one estimate: each active image residual's squared
/// length in a-priori σ² (infinite behind a camera), the weighted bar-length
/// cost, and the RMS of the image residuals per coordinate, pixels.
struct Residuals {
    image_s2: Vec<f64>,
    bar_cost: f64,
    rms_px: f64,
}

impl Residuals {
    fn of(
        problem: &BundleProblem,
        estimate: &Estimate,
        blocks: &[Block],
        active: &[bool],
        weights: &Weights,
    ) -> Self {
        let projectors: Vec<_> = estimate.cameras.iter().map(Camera::projector).collect();
        let image_residuals = problem
            .observations
            .iter()
            .zip(active)
            .filter(|(_, a)| **a)
            .map(|(o, _)| residual_px(&projectors, estimate, o));
        Self::from_image_residuals(image_residuals, problem, estimate, blocks, weights)
    }

    /// [`Self::of`] with the active image residuals given (`None` behind a
    /// camera).
    fn from_image_residuals(
        image_residuals: impl Iterator<Item = Option<Vector2<f64>>>,
        problem: &BundleProblem,
        estimate: &Estimate,
        blocks: &[Block],
        weights: &Weights,
    ) -> Self {
        let mut image_s2 = Vec::with_capacity(problem.observations.len());
        let mut squared_px = 0.0;
        for residual in image_residuals {
            let s2 = residual.map_or(f64::INFINITY, |r| {
                let r2 = r.norm_squared();
                squared_px += r2;
                r2 * weights.image
            });
            image_s2.push(s2);
        }
        let mut bar_cost = 0.0;
        for block in blocks.iter().filter(|b| b.active) {
            if let (Some(_), [Some(a), Some(b)]) = (block.bar, block.points) {
                let e = problem.bar_length_m - (estimate.points[a] - estimate.points[b]).norm();
                bar_cost += e * e * weights.bar;
            }
        }
        let rms_px = (squared_px / (2 * image_s2.len().max(1)) as f64).sqrt();
        Self {
            image_s2,
            bar_cost,
            rms_px,
        }
    }

    /// The robust cost: image terms through Huber at `weights`' threshold,
    /// bar terms squared; infinite when a point is behind a camera.
    fn cost(&self, weights: &Weights) -> f64 {
        self.image_s2
            .iter()
            .map(|&s2| {
                if s2.is_finite() {
                    weights.huber(s2).0
                } else {
                    f64::INFINITY
                }
            })
            .sum::<f64>()
            + self.bar_cost
    }

    /// The robust σ of the image residuals, a-priori σ: their median length
    /// over `√(2 ln 2)`.
    fn robust_scale(&self) -> f64 {
        let lengths: Vec<f64> = self.image_s2.iter().map(|s2| s2.sqrt()).collect();
        median(lengths) / (2.0 * std::f64::consts::LN_2).sqrt()
    }
}

/// Builds the normal equations at `estimate`.
fn linearise<const P: usize>(
    problem: &BundleProblem,
    estimate: &Estimate,
    blocks: &[Block],
    active: &[bool],
    layout: &Layout,
    weights: &Weights,
    recycled: Option<Normals<P>>,
) -> Normals<P> {
    let camera_count = problem.cameras.len();
    let mut w_start = Vec::with_capacity(blocks.len() + 1);
    let mut total = 0;
    for block in blocks {
        w_start.push(total);
        total += block.cameras.len();
    }
    w_start.push(total);
    // `W` is most of the system's memory: the last system's is written
    // over (each half where an observation first reaches it, not zero-filled
    // first), and only the halves no observation reached are zeroed at the
    // end.
    let mut w_written = vec![[false; 2]; total];
    let mut w = recycled.map(|normals| normals.w).unwrap_or_default();
    w.resize_with(total, SMatrix::<f64, P, 6>::zeros);
    let mut normals = Normals::<P> {
        u: vec![SMatrix::<f64, P, P>::zeros(); camera_count],
        g_camera: vec![SVector::<f64, P>::zeros(); camera_count],
        v: vec![BlockMatrix::zeros(); blocks.len()],
        g_block: vec![BlockVector::zeros(); blocks.len()],
        w,
        w_start,
    };
    // Each camera's whitened Jacobian rows `R J_camera`, as the columns of
    // a `P × 2m` matrix: `U = Σ Jᵀ H J` is then one matrix product per
    // camera instead of a rank-2 update per observation.
    let mut views = vec![0_usize; camera_count];
    for (observation, _) in problem.observations.iter().zip(active).filter(|(_, a)| **a) {
        views[observation.camera] += 1;
    }
    let projectors: Vec<_> = estimate.cameras.iter().map(Camera::projector).collect();
    let mut whitened_rows: Vec<Vec<f64>> = views
        .iter()
        .map(|&count| Vec::with_capacity(2 * P * count))
        .collect();
    for (observation, _) in problem.observations.iter().zip(active).filter(|(_, a)| **a) {
        let (block_index, slot) = layout.slot_of_point[observation.point];
        let block = &blocks[block_index];
        if !block.active {
            continue;
        }
        let Some(projection) = projectors[observation.camera]
            .project_with_jacobians(&estimate.points[observation.point])
        else {
            continue;
        };
        let e = observation.uv_px - projection.uv_px;
        let (root, weight) = weights.image_weights(&e);
        let weighted_e = [e.x * weight, e.y * weight];
        let c = observation.camera;
        // Plain arrays from here: these few products per observation are
        // most of the linearisation, and fixed loops over arrays compile
        // to straight vector code where nalgebra's generic products do not.
        let jacobian = free_jacobian::<P>(&layout.columns[c], &projection);
        let d_point = projection.d_point;
        let mut whitened = [[0.0; P]; 2];
        let mut whitened_point = [[0.0; 3]; 2];
        for row in 0..2 {
            let (r0, r1) = (root[(row, 0)], root[(row, 1)]);
            for slot in 0..P {
                whitened[row][slot] = r0 * jacobian[0][slot] + r1 * jacobian[1][slot];
            }
            for axis in 0..3 {
                whitened_point[row][axis] = r0 * d_point[(0, axis)] + r1 * d_point[(1, axis)];
            }
        }
        whitened_rows[c].extend_from_slice(&whitened[0]);
        whitened_rows[c].extend_from_slice(&whitened[1]);
        let g_camera = &mut normals.g_camera[c];
        for slot in 0..P {
            g_camera[slot] += jacobian[0][slot] * weighted_e[0] + jacobian[1][slot] * weighted_e[1];
        }
        // W's columns of this point: `(R J_camera)ᵀ (R J_point)`.
        let entry = normals.w_start[block_index] + block.cameras.binary_search(&c).unwrap_or(0);
        let first_write = !w_written[entry][slot];
        w_written[entry][slot] = true;
        let w_columns = &mut normals.w[entry].as_mut_slice()[3 * slot * P..(3 * slot + 3) * P];
        for (axis, column) in w_columns.chunks_exact_mut(P).enumerate() {
            let (a0, a1) = (whitened_point[0][axis], whitened_point[1][axis]);
            for (i, value) in column.iter_mut().enumerate() {
                let term = whitened[0][i] * a0 + whitened[1][i] * a1;
                *value = if first_write { term } else { *value + term };
            }
        }
        let v = &mut normals.v[block_index];
        let g_block = &mut normals.g_block[block_index];
        for i in 0..3 {
            for j in 0..3 {
                v[(3 * slot + i, 3 * slot + j)] += whitened_point[0][i] * whitened_point[0][j]
                    + whitened_point[1][i] * whitened_point[1][j];
            }
            g_block[3 * slot + i] +=
                d_point[(0, i)] * weighted_e[0] + d_point[(1, i)] * weighted_e[1];
        }
    }
    for (u, rows) in normals.u.iter_mut().zip(&whitened_rows) {
        *u = gram::<P>(rows);
    }
    add_bar_terms(&mut normals, problem, estimate, blocks, weights);
    hold_what_nothing_observed(&mut normals, blocks, &w_written);
    normals
}

/// Each bar's length observation into its block's `V` and `g`; the
/// identity for a lone point's unused half.
fn add_bar_terms<const P: usize>(
    normals: &mut Normals<P>,
    problem: &BundleProblem,
    estimate: &Estimate,
    blocks: &[Block],
    weights: &Weights,
) {
    for (index, block) in blocks.iter().enumerate() {
        if !block.active {
            continue;
        }
        if let Some((j, e)) = bar_term(problem, estimate, block) {
            normals.v[index] += j * j.transpose() * weights.bar;
            normals.g_block[index] += j * (e * weights.bar);
        } else {
            normals.v[index]
                .fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&nalgebra::Matrix3::identity());
        }
    }
}

/// `A Aᵀ` for the `P × m` column-major `A` in `rows`, as one matrix product.
fn gram<const P: usize>(rows: &[f64]) -> SMatrix<f64, P, P> {
    let m = rows.len() / P;
    if m == 0 {
        return SMatrix::zeros();
    }
    let a = nalgebra::DMatrixView::from_slice(rows, P, m);
    // Aᵀ without a copy: the same column-major data with swapped strides.
    let a_transpose = nalgebra::DMatrixView::from_slice_with_strides(rows, m, P, P, 1);
    let mut product = DMatrix::<f64>::zeros(P, P);
    product.gemm(1.0, &a, &a_transpose, 0.0);
    SMatrix::<f64, P, P>::from_iterator(product.iter().copied())
}

/// The free columns of a projection's `[∂/∂pose | ∂/∂interior]`, row by
/// row, `P` wide (unused slots zero).
fn free_jacobian<const P: usize>(
    columns: &[usize],
    projection: &crate::camera::Projection,
) -> [[f64; P]; 2] {
    let mut jacobian = [[0.0; P]; 2];
    for (slot, &k) in columns.iter().enumerate() {
        for (row, values) in jacobian.iter_mut().enumerate() {
            values[slot] = if k < 6 {
                projection.d_pose[(row, k)]
            } else {
                projection.d_interior[(row, k - 6)]
            };
        }
    }
    jacobian
}

/// A bar block's length observation: its Jacobian with respect to the
/// block's six unknowns `(dᵀ, −dᵀ)` and its residual `L − |A − B|`, metres;
/// `None` for a lone point.
fn bar_term(
    problem: &BundleProblem,
    estimate: &Estimate,
    block: &Block,
) -> Option<(BlockVector, f64)> {
    let (Some(_), [Some(a), Some(b)]) = (block.bar, block.points) else {
        return None;
    };
    let (length, d) = bar_length_with_jacobian(&estimate.points[a], &estimate.points[b]);
    let mut j = BlockVector::zeros();
    j.fixed_rows_mut::<3>(0).copy_from(&d);
    j.fixed_rows_mut::<3>(3).copy_from(&(-d));
    Some((j, problem.bar_length_m - length))
}

/// The gradient half `Jᵀ W e` of the normal equations at `estimate`, per
/// camera and per block, for a step with a held system: the projections'
/// Jacobians without the products that build `U`, `W` and `V`.
fn gradient<const P: usize>(
    problem: &BundleProblem,
    estimate: &Estimate,
    blocks: &[Block],
    active: &[bool],
    layout: &Layout,
    weights: &Weights,
) -> (Vec<SVector<f64, P>>, Vec<BlockVector>) {
    let mut g_camera = vec![SVector::<f64, P>::zeros(); estimate.cameras.len()];
    let mut g_block = vec![BlockVector::zeros(); blocks.len()];
    let projectors: Vec<_> = estimate.cameras.iter().map(Camera::projector).collect();
    for (observation, _) in problem.observations.iter().zip(active).filter(|(_, a)| **a) {
        let (block_index, slot) = layout.slot_of_point[observation.point];
        if !blocks[block_index].active {
            continue;
        }
        let c = observation.camera;
        let Some(projection) =
            projectors[c].project_with_jacobians(&estimate.points[observation.point])
        else {
            continue;
        };
        let e = observation.uv_px - projection.uv_px;
        let weighted_e = e * weights.image_weights(&e).1;
        let jacobian = free_jacobian::<P>(&layout.columns[c], &projection);
        for (slot, value) in g_camera[c].iter_mut().enumerate() {
            *value += jacobian[0][slot] * weighted_e.x + jacobian[1][slot] * weighted_e.y;
        }
        let mut g_view = g_block[block_index].fixed_rows_mut::<3>(3 * slot);
        g_view += projection.d_point.transpose() * weighted_e;
    }
    for (block, g) in blocks.iter().zip(&mut g_block) {
        if !block.active {
            *g = BlockVector::zeros();
        } else if let Some((j, e)) = bar_term(problem, estimate, block) {
            *g += j * (e * weights.bar);
        }
    }
    (g_camera, g_block)
}

/// The rest of the system: zero where no observation reached `W`, and
/// identity blocks (no coupling) for the blocks left out.
fn hold_what_nothing_observed<const P: usize>(
    normals: &mut Normals<P>,
    blocks: &[Block],
    w_written: &[[bool; 2]],
) {
    for (w, written) in normals.w.iter_mut().zip(w_written) {
        for (half, &written) in written.iter().enumerate() {
            if !written {
                w.fixed_view_mut::<P, 3>(0, 3 * half).fill(0.0);
            }
        }
    }
    for (index, block) in blocks.iter().enumerate() {
        if !block.active {
            normals.v[index] = BlockMatrix::identity();
            normals.g_block[index] = BlockVector::zeros();
            let range = normals.w_start[index]..normals.w_start[index + 1];
            for w in &mut normals.w[range] {
                *w = SMatrix::<f64, P, 6>::zeros();
            }
        }
    }
}

/// `|A − B|` and its derivative with respect to `A`, `d = (A − B)/|A − B|`
/// (that with respect to `B` is `−d`).
fn bar_length_with_jacobian(a: &Point3<f64>, b: &Point3<f64>) -> (f64, Vector3<f64>) {
    let difference = a - b;
    let length = difference.norm().max(f64::MIN_POSITIVE);
    (length, difference / length)
}

/// A step of the unknowns: per camera, per block.
struct Step {
    cameras: Vec<CameraVector>,
    blocks: Vec<BlockVector>,
}

/// Blocks per matrix product of the Schur update: 64 blocks of 27 camera
/// unknowns are 81 KiB of `Y`, which stays in cache.
const SCHUR_BATCH_BLOCKS: usize = 64;

/// The reduced camera system `S` and its right-hand side, with damping
/// `λ` applied as `λ · diag` to `U` and every `V_b`; with each block's
/// `L⁻¹` (`V_b⁻¹ = L⁻ᵀ L⁻¹`) for the back-substitution.
///
/// `S` has a row per free camera unknown ([`Layout::offsets`]): the slots a
/// camera does not use would only add rows of zeros to every product.
/// Per block, with `V_b = L Lᵀ` and `Y_b = W_b L⁻ᵀ` (the block's `W` with
/// a row per camera unknown, zero for the cameras that do not see it),
/// `S −= Y_b Y_bᵀ` and `g −= Y_b (L⁻¹ g_b)`. The `Y_b` of a batch of blocks
/// stand side by side, so that the update is one matrix product (the
/// `matrixmultiply` kernels of nalgebra, vectorised for the CPU they run
/// on) instead of many small ones.
fn reduced_system<const P: usize>(
    normals: &Normals<P>,
    blocks: &[Block],
    layout: &Layout,
    damping: f64,
) -> Option<(DMatrix<f64>, DVector<f64>, Vec<BlockMatrix>)> {
    let n = layout.unknowns;
    let mut s = DMatrix::<f64>::zeros(n, n);
    let mut rhs = DVector::<f64>::zeros(n);
    for (c, u) in normals.u.iter().enumerate() {
        let (offset, free) = (layout.offsets[c], layout.columns[c].len());
        let mut u = u.view((0, 0), (free, free)).clone_owned();
        for k in 0..free {
            u[(k, k)] += damping * u[(k, k)].clamp(1e-6, 1e32);
        }
        s.view_mut((offset, offset), (free, free)).copy_from(&u);
        rhs.rows_mut(offset, free)
            .copy_from(&normals.g_camera[c].rows(0, free));
    }
    let mut y_batch = DMatrix::<f64>::zeros(n, 6 * SCHUR_BATCH_BLOCKS);
    let mut h_batch = DVector::<f64>::zeros(6 * SCHUR_BATCH_BLOCKS);
    let mut filled = 0;
    let mut l_inverses = Vec::with_capacity(blocks.len());
    for (index, block) in blocks.iter().enumerate() {
        let mut v = normals.v[index];
        for k in 0..6 {
            v[(k, k)] += damping * v[(k, k)].clamp(1e-6, 1e32);
        }
        let l_inverse = cholesky_factor_inverse(&v)?;
        let ws = &normals.w[normals.w_start[index]..normals.w_start[index + 1]];
        let columns = &mut y_batch.as_mut_slice()[6 * filled * n..6 * (filled + 1) * n];
        // Every camera's rows are written: `Y_b` of the cameras that see the
        // block, zero for the others (usually none: zeroing all first cost
        // as much as the rest of this loop).
        let mut seen = block.cameras.iter().zip(ws).peekable();
        for (c, &offset) in layout.offsets.iter().enumerate() {
            let free = layout.columns[c].len();
            match seen.peek() {
                Some(&(&seen_by, w)) if seen_by == c => {
                    times_lower_transpose(w, free, &l_inverse, columns, n, offset);
                    seen.next();
                }
                _ => {
                    for column in columns.chunks_exact_mut(n) {
                        column[offset..offset + free].fill(0.0);
                    }
                }
            }
        }
        h_batch
            .fixed_rows_mut::<6>(6 * filled)
            .copy_from(&(l_inverse * normals.g_block[index]));
        l_inverses.push(l_inverse);
        filled += 1;
        if filled == SCHUR_BATCH_BLOCKS {
            subtract_batch(&mut s, &mut rhs, &y_batch, &h_batch, filled);
            filled = 0;
        }
    }
    subtract_batch(&mut s, &mut rhs, &y_batch, &h_batch, filled);
    Some((s, rhs, l_inverses))
}

/// `S −= Y Yᵀ`, `g −= Y h` over the first `filled` blocks of a batch.
fn subtract_batch(
    s: &mut DMatrix<f64>,
    rhs: &mut DVector<f64>,
    y_batch: &DMatrix<f64>,
    h_batch: &DVector<f64>,
    filled: usize,
) {
    if filled == 0 {
        return;
    }
    let (n, columns) = (y_batch.nrows(), 6 * filled);
    let y = y_batch.columns(0, columns);
    // Yᵀ without a copy: the same column-major data read with swapped strides.
    let y_transpose = nalgebra::DMatrixView::from_slice_with_strides(
        &y_batch.as_slice()[..n * columns],
        columns,
        n,
        n,
        1,
    );
    s.gemm(-1.0, &y, &y_transpose, 1.0);
    rhs.gemv(-1.0, &y, &h_batch.rows(0, columns), 1.0);
}

/// `Y = W L⁻ᵀ` for a lower-triangular `L⁻¹`: column `k` is
/// `Σ_{m ≤ k} L⁻¹[k, m] · W[:, m]`. Its first `free` rows are written to
/// rows `offset…` of the six `n`-long columns in `y` (column-major, a
/// block's columns of the batch). The product is formed at the fixed size
/// `P`, which the compiler vectorises, and then copied.
fn times_lower_transpose<const P: usize>(
    w: &SMatrix<f64, P, 6>,
    free: usize,
    l_inverse: &BlockMatrix,
    y: &mut [f64],
    n: usize,
    offset: usize,
) {
    let mut product = SMatrix::<f64, P, 6>::zeros();
    for k in 0..6 {
        let mut column = w.column(0) * l_inverse[(k, 0)];
        for m in 1..=k {
            column += w.column(m) * l_inverse[(k, m)];
        }
        product.set_column(k, &column);
    }
    for (column, values) in y
        .chunks_exact_mut(n)
        .zip(product.as_slice().chunks_exact(P))
    {
        column[offset..offset + free].copy_from_slice(&values[..free]);
    }
}

/// `L⁻¹` of the Cholesky factor `V = L Lᵀ` of a 6 × 6 block (fixed loops:
/// the blocks are many and small); `None` unless positive definite.
fn cholesky_factor_inverse(v: &BlockMatrix) -> Option<BlockMatrix> {
    let mut l = BlockMatrix::zeros();
    for j in 0..6 {
        let mut diagonal = v[(j, j)];
        for k in 0..j {
            diagonal -= l[(j, k)] * l[(j, k)];
        }
        if !(diagonal > 0.0 && diagonal.is_finite()) {
            return None;
        }
        let pivot = diagonal.sqrt();
        l[(j, j)] = pivot;
        for i in j + 1..6 {
            let mut value = v[(i, j)];
            for k in 0..j {
                value -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = value / pivot;
        }
    }
    // Forward substitution of the identity, column by column.
    let mut inverse = BlockMatrix::zeros();
    for column in 0..6 {
        for i in column..6 {
            let mut value = if i == column { 1.0 } else { 0.0 };
            for k in column..i {
                value -= l[(i, k)] * inverse[(k, column)];
            }
            inverse[(i, column)] = value / l[(i, i)];
        }
    }
    Some(inverse)
}

/// A damped system, factored: the Cholesky factor of the reduced camera
/// system and each block's `L⁻¹`.
struct Factored {
    reduced: nalgebra::linalg::Cholesky<f64, nalgebra::Dyn>,
    l_inverses: Vec<BlockMatrix>,
}

/// Solves one damped step, with the factored system; `None` when a system
/// is not positive definite.
fn solve_step<const P: usize>(
    normals: &Normals<P>,
    blocks: &[Block],
    layout: &Layout,
    damping: f64,
) -> Option<(Step, Factored)> {
    let (s, rhs, l_inverses) = reduced_system(normals, blocks, layout, damping)?;
    let factored = Factored {
        reduced: s.cholesky()?,
        l_inverses,
    };
    let step = back_substitute(normals, &factored, &normals.g_block, blocks, layout, &rhs)?;
    Some((step, factored))
}

/// The step of a held system (the normals and factors of an earlier
/// estimate) for the gradient at the current one: `S δ_cam = g_cam −
/// Σ W_b V_b⁻¹ g_b` with the held `S`, `W` and `V`, then the blocks.
fn solve_held<const P: usize>(
    normals: &Normals<P>,
    factored: &Factored,
    blocks: &[Block],
    layout: &Layout,
    (g_camera, g_block): &(Vec<SVector<f64, P>>, Vec<BlockVector>),
) -> Option<Step> {
    let mut rhs = DVector::<f64>::zeros(layout.unknowns);
    for (c, g) in g_camera.iter().enumerate() {
        let (offset, free) = (layout.offsets[c], layout.columns[c].len());
        rhs.rows_mut(offset, free).copy_from(&g.rows(0, free));
    }
    for (index, block) in blocks.iter().enumerate() {
        let l_inverse = &factored.l_inverses[index];
        let h = l_inverse.tr_mul(&(l_inverse * g_block[index]));
        let ws = &normals.w[normals.w_start[index]..normals.w_start[index + 1]];
        for (w, &c) in ws.iter().zip(&block.cameras) {
            let (offset, free) = (layout.offsets[c], layout.columns[c].len());
            let coupled = w * h;
            let mut rows = rhs.rows_mut(offset, free);
            rows -= coupled.rows(0, free);
        }
    }
    back_substitute(normals, factored, g_block, blocks, layout, &rhs)
}

/// The cameras' step from the reduced system's right-hand side `rhs`, and
/// each block's `δ_b = V_b⁻¹ (g_b − W_bᵀ δ_cam)`.
fn back_substitute<const P: usize>(
    normals: &Normals<P>,
    factored: &Factored,
    g_block: &[BlockVector],
    blocks: &[Block],
    layout: &Layout,
    rhs: &DVector<f64>,
) -> Option<Step> {
    let delta = factored.reduced.solve(rhs);
    if !delta.iter().all(|v| v.is_finite()) {
        return None;
    }
    let compact: Vec<SVector<f64, P>> = (0..normals.u.len())
        .map(|c| {
            let (offset, free) = (layout.offsets[c], layout.columns[c].len());
            let mut step = SVector::<f64, P>::zeros();
            step.rows_mut(0, free).copy_from(&delta.rows(offset, free));
            step
        })
        .collect();
    let blocks_step = blocks
        .iter()
        .enumerate()
        .map(|(index, block)| {
            let mut g = g_block[index];
            let ws = &normals.w[normals.w_start[index]..normals.w_start[index + 1]];
            for (slot, &c) in block.cameras.iter().enumerate() {
                g -= ws[slot].transpose() * compact[c];
            }
            let l_inverse = &factored.l_inverses[index];
            l_inverse.tr_mul(&(l_inverse * g))
        })
        .collect();
    let cameras = compact
        .iter()
        .zip(&layout.columns)
        .map(|(step, columns)| {
            let mut full = CameraVector::zeros();
            for (slot, &k) in columns.iter().enumerate() {
                full[k] = step[slot];
            }
            full
        })
        .collect();
    Some(Step {
        cameras,
        blocks: blocks_step,
    })
}

/// The estimate moved by `step`.
fn apply_step(estimate: &Estimate, blocks: &[Block], step: &Step) -> Estimate {
    let mut next = estimate.clone();
    for (camera, delta) in next.cameras.iter_mut().zip(&step.cameras) {
        let pose = &mut camera.world_from_camera.0;
        let rotation_step =
            UnitQuaternion::from_scaled_axis(Vector3::new(delta[0], delta[1], delta[2]));
        pose.rotation *= rotation_step;
        pose.translation.vector += Vector3::new(delta[3], delta[4], delta[5]);
        let mut interior = camera.interior.to_array();
        for (value, d) in interior.iter_mut().zip(delta.fixed_rows::<10>(6).iter()) {
            *value += d;
        }
        camera.interior = Interior::from_array(interior);
    }
    for (block, delta) in blocks.iter().zip(&step.blocks) {
        if !block.active {
            continue;
        }
        for (slot, point) in block.points.iter().enumerate() {
            if let Some(point) = point {
                next.points[*point] += delta.fixed_rows::<3>(3 * slot).into_owned();
            }
        }
    }
    next
}

/// `S⁻¹` at the solution (undamped), for the camera parameters' precision.
fn camera_covariance<const P: usize>(
    normals: &Normals<P>,
    blocks: &[Block],
    layout: &Layout,
) -> Option<DMatrix<f64>> {
    let (s, _, _) = reduced_system(normals, blocks, layout, 0.0)?;
    s.cholesky().map(|c| c.inverse())
}

/// The median (0 for none).
fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let middle = values.len() / 2;
    *values.select_nth_unstable_by(middle, f64::total_cmp).1
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use rand::{Rng, SeedableRng, rngs::SmallRng};

    use super::*;
    use crate::synth::{BarRecordingSettings, SynthConfig, SyntheticScene};

    /// The synthetic rig and `positions` bar positions observed with
    /// `noise_px` Gaussian noise, a fraction `outliers` of them moved
    /// anywhere in the image; start values perturbed from the truth.
    fn bar_problem(
        positions: usize,
        noise_px: f64,
        outliers: f64,
        seed: u64,
    ) -> (BundleProblem, Vec<Camera>) {
        let scene = SyntheticScene::new(SynthConfig {
            camera_distance_m: Some(2.0),
            ..SynthConfig::default()
        });
        let truth = scene.cameras().to_vec();
        let recording = scene.bar_recording(&BarRecordingSettings {
            positions,
            noise_px,
            outlier_fraction: outliers,
            seed,
            ..BarRecordingSettings::default()
        });
        let mut rng = SmallRng::seed_from_u64(seed);
        let starts: Vec<[Point3<f64>; 2]> = recording
            .ends
            .iter()
            .map(|ends| {
                ends.map(|end| end + Vector3::new(rng.random(), rng.random(), rng.random()) * 0.02)
            })
            .collect();
        let mut problem = BundleProblem::from_bar_views(
            Vec::new(),
            &recording.views,
            &starts,
            scene.config().bar_length_m,
        );
        problem.cameras = scene.rough_cameras();
        (problem, truth)
    }

    fn check_against_truth(
        solution: &BundleSolution,
        truth: &[Camera],
        noise_px: f64,
        config_sigma_px: f64,
    ) {
        for (found, true_camera) in solution.cameras.iter().zip(truth) {
            let c_error = (found.interior.principal_distance_px
                - true_camera.interior.principal_distance_px)
                .abs()
                / true_camera.interior.principal_distance_px;
            let centre_error = (found.world_from_camera.centre_in_world()
                - true_camera.world_from_camera.centre_in_world())
            .norm();
            let report = &solution.report.cameras
                [truth.iter().position(|t| t.name == found.name).unwrap_or(0)];
            println!(
                "{}: principal distance error {:.4} % (σ {:.4} %), centre error {:.3} mm (σ {:?} mm)",
                found.name,
                c_error * 100.0,
                report.sigmas[6].unwrap_or(0.0) / true_camera.interior.principal_distance_px
                    * 100.0,
                centre_error * 1e3,
                report.sigmas[3..6]
                    .iter()
                    .map(|s| s.unwrap_or(0.0) * 1e3)
                    .collect::<Vec<_>>()
            );
            assert!(
                c_error < 1e-3,
                "{}: principal distance off by {c_error}",
                found.name
            );
            assert!(
                centre_error < 1e-3,
                "{}: centre off by {centre_error} m",
                found.name
            );
        }
        let lengths: Vec<f64> = solution
            .report
            .bar_lengths_m
            .iter()
            .flatten()
            .copied()
            .collect();
        let mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
        let spread =
            (lengths.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lengths.len() as f64).sqrt();
        println!("bar {:.3} mm ± {:.4} %", mean * 1e3, spread / 0.5 * 100.0);
        assert!(spread / 0.5 < 5e-4, "bar spread {spread} m");
        // The residuals' RMS is below the noise by the share of the
        // observations spent on the unknowns; σ₀ corrects for it.
        let noise_estimate_px = solution.report.sigma0 * config_sigma_px;
        println!("image noise estimate {noise_estimate_px:.4} px");
        assert!(
            (noise_estimate_px - noise_px).abs() < 0.1 * noise_px,
            "noise estimate {noise_estimate_px} px for noise {noise_px} px"
        );
        for camera in &solution.report.cameras {
            assert!(camera.rms_px < noise_px, "RMS {} px", camera.rms_px);
        }
    }

    #[test]
    fn a_bar_sequence_recovers_the_cameras() {
        let (problem, truth) = bar_problem(300, 0.1, 0.0, 1);
        let config = BundleConfig {
            image_sigma_px: 0.1,
            ..BundleConfig::default()
        };
        let mut iterations = 0;
        let solution = adjust(&problem, &config, &mut |_| iterations += 1).expect("adjusts");
        println!(
            "{:?} after {iterations} iterations, σ₀ {}",
            solution.report.termination, solution.report.sigma0
        );
        assert_eq!(solution.report.termination, Termination::Converged);
        assert!(solution.report.rejected_observations.is_empty());
        check_against_truth(&solution, &truth, 0.1, config.image_sigma_px);
        // The a-priori σ was right: σ₀ near 1, and the sigmas are small.
        assert!(
            (solution.report.sigma0 - 1.0).abs() < 0.1,
            "σ₀ {}",
            solution.report.sigma0
        );
        let c_sigma = solution.report.cameras[1].sigmas[6].expect("c free");
        assert!(c_sigma > 0.0 && c_sigma < 0.5, "σ(c) {c_sigma} px");
        assert!(
            solution.report.cameras[0].sigmas[0].is_none(),
            "reference pose held"
        );
    }

    #[test]
    fn wrong_detections_are_rejected_and_reported() {
        let (problem, truth) = bar_problem(300, 0.1, 0.05, 2);
        let config = BundleConfig {
            image_sigma_px: 0.1,
            ..BundleConfig::default()
        };
        let solution = adjust(&problem, &config, &mut |_| {}).expect("adjusts");
        let rejected = solution.report.rejected_observations.len();
        println!("rejected {rejected} of {}", problem.observations.len());
        assert!(rejected as f64 > 0.04 * problem.observations.len() as f64);
        check_against_truth(&solution, &truth, 0.1, config.image_sigma_px);
    }

    #[test]
    fn a_held_system_at_its_own_estimate_gives_the_full_step() {
        let (problem, _) = bar_problem(40, 0.1, 0.0, 7);
        let config = BundleConfig {
            image_sigma_px: 0.1,
            ..BundleConfig::default()
        };
        let blocks = validate(&problem, &config).expect("a valid problem");
        let masks: Vec<[bool; CAMERA_PARAMETERS]> = (0..problem.cameras.len())
            .map(|c| config.free.mask(c == config.reference_camera))
            .collect();
        assert_eq!(widest(&masks), 11);
        let layout = Layout::new(&masks, &blocks, problem.points.len());
        let estimate = Estimate {
            cameras: problem.cameras.clone(),
            points: problem.points.clone(),
        };
        let active = vec![true; problem.observations.len()];
        let mut weights = Weights::new(&config);
        weights.newton = true;
        let normals = linearise::<11>(
            &problem, &estimate, &blocks, &active, &layout, &weights, None,
        );
        let (full, factored) =
            solve_step(&normals, &blocks, &layout, 1e-3).expect("a positive definite system");
        let gradient = gradient::<11>(&problem, &estimate, &blocks, &active, &layout, &weights);
        for (g, expected) in gradient.0.iter().zip(&normals.g_camera) {
            assert!(
                (g - expected).norm() <= 1e-9 * expected.norm(),
                "{g} vs {expected}"
            );
        }
        for (g, expected) in gradient.1.iter().zip(&normals.g_block) {
            assert!((g - expected).norm() <= 1e-9 * expected.norm().max(1e-12));
        }
        let held = solve_held(&normals, &factored, &blocks, &layout, &gradient)
            .expect("the held factors solve");
        for (a, b) in held.cameras.iter().zip(&full.cameras) {
            assert!((a - b).norm() <= 1e-9 * b.norm(), "{a} vs {b}");
        }
        for (a, b) in held.blocks.iter().zip(&full.blocks) {
            assert!((a - b).norm() <= 1e-9 * b.norm().max(1e-12), "{a} vs {b}");
        }
    }

    #[test]
    fn the_block_factor_inverse_inverts() {
        let a = BlockMatrix::from_fn(|r, c| ((r * 7 + c * 3) % 5) as f64 - 2.0);
        let v = a * a.transpose() + BlockMatrix::identity() * 0.5;
        let l_inverse = cholesky_factor_inverse(&v).expect("positive definite");
        let v_inverse = l_inverse.transpose() * l_inverse;
        assert!((v_inverse * v - BlockMatrix::identity()).norm() < 1e-9);
        assert!(cholesky_factor_inverse(&(-v)).is_none());
    }

    #[test]
    fn the_newton_weight_is_the_huber_cost_hessian() {
        // Cost of residual e: ρ(e) = huber(w |e|²); gradient ∇ρ/2 = ρ' w e
        // (the weight applied to e), Hessian ∇²ρ/2 = the 2 × 2 weight.
        let config = BundleConfig {
            image_sigma_px: 0.2,
            ..BundleConfig::default()
        };
        let mut weights = Weights::new(&config);
        let half_gradient = |weights: &Weights, e: Vector2<f64>| e * weights.image_weights(&e).1;
        for (e, newton) in [
            (Vector2::new(0.1, -0.05), false),
            (Vector2::new(0.1, -0.05), true),
            (Vector2::new(1.3, 0.7), true),
            (Vector2::new(-2.0, 0.4), true),
        ] {
            weights.newton = newton;
            let (root, _) = weights.image_weights(&e);
            let hessian = root.transpose() * root;
            let h = 1e-7;
            for k in 0..2 {
                let mut step = Vector2::zeros();
                step[k] = h;
                let numeric = (half_gradient(&weights, e + step)
                    - half_gradient(&weights, e - step))
                    / (2.0 * h);
                let analytic = hessian.column(k);
                assert!(
                    (numeric - analytic).norm() < 1e-5 * analytic.norm().max(1.0),
                    "e {e:?}, column {k}: {numeric:?} vs {analytic:?}"
                );
            }
        }
    }

    #[test]
    fn the_robust_scale_of_normal_residuals_is_their_sigma() {
        let mut rng = SmallRng::seed_from_u64(3);
        let sigma = 1.7;
        let image_s2: Vec<f64> = (0..20_000)
            .map(|_| {
                let e: Vector2<f64> = Vector2::new(
                    rng.sample(rand_distr::StandardNormal),
                    rng.sample(rand_distr::StandardNormal),
                ) * sigma;
                e.norm_squared()
            })
            .collect();
        let residuals = Residuals {
            image_s2,
            bar_cost: 0.0,
            rms_px: 0.0,
        };
        assert!((residuals.robust_scale() - sigma).abs() < 0.03 * sigma);
    }

    #[test]
    fn the_bar_length_jacobian_matches_central_differences() {
        let (a, b) = (Point3::new(0.3, -0.2, 1.1), Point3::new(-0.1, 0.25, 0.9));
        let (_, d) = bar_length_with_jacobian(&a, &b);
        let h = 1e-6;
        for k in 0..3 {
            let mut step = Vector3::zeros();
            step[k] = h;
            let numeric = (bar_length_with_jacobian(&(a + step), &b).0
                - bar_length_with_jacobian(&(a - step), &b).0)
                / (2.0 * h);
            assert!((numeric - d[k]).abs() < 1e-8);
            let numeric_b = (bar_length_with_jacobian(&a, &(b + step)).0
                - bar_length_with_jacobian(&a, &(b - step)).0)
                / (2.0 * h);
            assert!((numeric_b + d[k]).abs() < 1e-8);
        }
    }

    #[test]
    fn bad_problems_are_refused_with_the_reason() {
        let (problem, _) = bar_problem(20, 0.1, 0.0, 3);
        let config = BundleConfig::default();
        let no_bar = BundleProblem {
            bars: Vec::new(),
            ..problem.clone()
        };
        assert_eq!(
            adjust(&no_bar, &config, &mut |_| {}).err(),
            Some(BundleError::NoScale)
        );
        // Issue 24, finding 2: everything held (`--fix exterior,interior`).
        let held = BundleConfig {
            free: ParameterGroups::default()
                .with_fixed(["exterior", "interior"])
                .expect("groups"),
            ..config
        };
        assert_eq!(
            adjust(&problem, &held, &mut |_| {}).err(),
            Some(BundleError::NothingFree)
        );
        let zero = BundleProblem {
            bar_length_m: 0.0,
            ..problem.clone()
        };
        assert_eq!(
            adjust(&zero, &config, &mut |_| {}).err(),
            Some(BundleError::BadBarLength(0.0))
        );
        let few = BundleProblem {
            observations: problem.observations[..12].to_vec(),
            ..problem.clone()
        };
        let error = adjust(&few, &config, &mut |_| {}).expect_err("too few");
        assert!(
            matches!(
                error,
                BundleError::CameraUnderdetermined { .. }
                    | BundleError::TooFewObservations { .. }
                    | BundleError::NoScale
            ),
            "{error}"
        );
        let mut nan = problem.clone();
        nan.observations[3].uv_px.x = f64::NAN;
        assert_eq!(
            adjust(&nan, &config, &mut |_| {}).err(),
            Some(BundleError::NonFinite("observation 3".into()))
        );
        assert!(matches!(
            ParameterGroups::default().with_fixed(["lens"]),
            Err(BundleError::UnknownGroup(_))
        ));
    }
}
