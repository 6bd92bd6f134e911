//! The least-squares fit of the body model to observations (section 5.1 of
//! the paper).
//!
//! ## Framework
//!
//! Observations of several types each give residuals `v = obs − f(S)` with an
//! a-priori σ per type; the weights are homogenised by Eq. 7,
//! `p_i / p_j = σ_j² / σ_i²`, i.e. every residual is divided by its σ, and the
//! joint minimum of Eq. 8, `Σ_type vᵀ P v`, is found by Gauss–Newton with
//! Levenberg–Marquardt damping on the normal equations. Each type is one file
//! implementing [`ObservationType`]: it writes its residuals (already divided
//! by σ) and their gradients with respect to the state. Residuals beyond
//! [`FitConfig::huber_threshold`] σ are down-weighted by Huber's loss,
//! iteratively reweighted.
//!
//! ## State
//!
//! `S_body = [S_motion, S_skel]`: the pose (one value per DOF of
//! [`crate::body::BodyModel`]) then the shape; the shape is adjusted or held
//! ([`FitConfig::fit_shape`]). Weak priors keep what the observations cannot
//! determine where it started: every shape value near the standard body
//! (σ [`FitConfig::shape_prior_fraction`] of its value) and every angle near
//! its start (σ [`FitConfig::pose_prior_rad`]). The report names the DOFs and
//! shape values the observations themselves leave undetermined (their
//! information is below [`UNDETERMINED_INFORMATION`] of the prior's, or an
//! angle's a-posteriori σ is above [`FitConfig::determined_sigma_rad`] — a
//! twist about the axis of a cylindrically symmetric limb, say).
//! Angles are kept inside their anatomical limits: a step is clamped to them,
//! and a DOF at a limit that the next step would push beyond is held there
//! for that step (an active set), so that the fit does not crawl along it.

pub mod attractors;
pub mod functional;
pub mod gaps;
pub mod keypoints;
pub mod labelling;
pub mod marker_sets;
pub mod markers;
pub mod opensim;
pub mod placement;
pub mod retarget;
pub mod sequence;
pub mod silhouettes;
pub mod static_trial;

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::body::{BodyModel, Kinematics, PoseLengthError};
use crate::lsq::robust::Loss;
use crate::lsq::{LmConfig, Minimum, Problem, dense_step, minimise};

/// A body's state: shape and pose.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyState {
    /// Shape values, metres ([`BodyModel::shape_names`]).
    pub shape: Vec<f64>,
    /// Pose values, radians or metres ([`BodyModel::dofs`]).
    pub pose: Vec<f64>,
}

impl BodyState {
    /// The standard body at rest.
    #[must_use]
    pub fn standard(model: &BodyModel) -> Self {
        Self {
            shape: model.standard_shape.clone(),
            pose: model.rest_pose(),
        }
    }

    /// The body turned to `heading` (radians about `z`) with its root at
    /// `translation` (world, metres); its posture unchanged.
    pub fn place(&mut self, model: &BodyModel, heading: f64, translation: &nalgebra::Vector3<f64>) {
        for (value, dof) in self.pose.iter_mut().zip(&model.dofs) {
            match dof.kind {
                crate::body::DofKind::Translation(axis) => *value = translation.dot(&axis.unit()),
                crate::body::DofKind::Rotation(_) if dof.places_the_body() => *value = heading,
                crate::body::DofKind::Rotation(_) => {}
            }
        }
    }
}

/// One residual, divided by its σ, with its gradient: `(state index, ∂r/∂s)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Residual {
    /// `(obs − f(S)) / σ`.
    pub value: f64,
    /// Nonzero entries of `∂f/∂S / σ` (the Jacobian of the model, not of the
    /// residual).
    pub gradient: Vec<(usize, f64)>,
}

/// A state of the model and its pose: what every observation type's
/// residuals are evaluated at.
#[derive(Clone, Copy, Debug)]
pub struct Posed<'a> {
    /// The body model.
    pub model: &'a BodyModel,
    /// The state `[pose | shape]`.
    pub state: &'a BodyState,
    /// `state` posed: the joints' world transforms.
    pub kinematics: &'a Kinematics,
}

/// An observation type: residuals of the state, already divided by the
/// type's σ (Eq. 7).
pub trait ObservationType {
    /// A name for the report.
    fn name(&self) -> &str;
    /// Appends this type's residuals at `posed`; gradients index the state
    /// vector `[pose | shape]`.
    fn residuals(&self, posed: &Posed<'_>, out: &mut Vec<Residual>);
}

/// Settings of [`fit`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitConfig {
    /// Adjust the shape (else hold it).
    pub fit_shape: bool,
    /// Most iterations.
    pub max_iterations: usize,
    /// Converged when the cost falls by less than this fraction…
    pub cost_tolerance: f64,
    /// … or by less than this much (the cost is in σ² units: a step that
    /// lowers it by `δ` moved the unknowns by about `√(2δ)` of their σ
    /// along it, so `0.01` stops once the steps are a seventh of the
    /// precision — the saturating attractor cost otherwise crawls on for
    /// iterations that change nothing that can be measured).
    pub cost_tolerance_sigma2: f64,
    /// Huber threshold, in σ.
    pub huber_threshold: f64,
    /// σ of the shape prior, as a fraction of the standard value.
    pub shape_prior_fraction: f64,
    /// Bounds of every shape value, as fractions of the standard value:
    /// anatomical limits for the dimensions, as the joints have them for
    /// the angles (a limb swollen far beyond them would gather stray points
    /// on its surface).
    pub shape_bounds_fraction: (f64, f64),
    /// σ of the pose prior (towards the start), radians or metres.
    pub pose_prior_rad: f64,
    /// A DOF whose a-posteriori σ exceeds this (radians) counts as
    /// undetermined by the observations.
    pub determined_sigma_rad: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            fit_shape: true,
            max_iterations: 50,
            cost_tolerance: 1e-7,
            cost_tolerance_sigma2: 1e-2,
            huber_threshold: 3.0,
            shape_prior_fraction: 0.3,
            shape_bounds_fraction: (0.5, 1.6),
            pose_prior_rad: 3.0,
            determined_sigma_rad: 5_f64.to_radians(),
        }
    }
}

impl FitConfig {
    /// Shape value `q` held inside its bounds.
    pub(crate) fn bounded_shape(&self, model: &BodyModel, q: usize, value: f64) -> f64 {
        let standard = model.standard_shape[q].abs();
        let (low, high) = self.shape_bounds_fraction;
        value.clamp((low * standard).max(1e-3), (high * standard).max(1e-3))
    }

    /// The relative tolerance at `cost`: the larger of the two.
    pub(crate) fn tolerance_at(&self, cost: f64) -> f64 {
        self.cost_tolerance
            .max(self.cost_tolerance_sigma2 / cost.max(f64::MIN_POSITIVE))
    }
}

/// A DOF this close to a limit (radians or metres) counts as at it.
const LIMIT_SLACK: f64 = 1e-9;

/// Information below this fraction of the prior's leaves an unknown
/// undetermined by the observations.
pub const UNDETERMINED_INFORMATION: f64 = 1.0;

/// Why a fit could not run.
#[derive(Debug, Error, PartialEq)]
pub enum FitError {
    /// A pose, a shape or a list of poses of another length than the model
    /// (or the frames) need.
    #[error("{what}: {found} values where {expected} are needed")]
    WrongLength {
        /// What was given ("start pose", "shape", "start poses, one per frame" …).
        what: &'static str,
        /// Its length.
        found: usize,
        /// The length needed.
        expected: usize,
    },
    /// One frame's start pose of another length than the model's DOFs.
    #[error("the start pose of frame {frame} has {found} values; the model has {expected} DOFs")]
    FramePoseLength {
        /// The frame.
        frame: usize,
        /// Its pose's length.
        found: usize,
        /// The model's DOFs.
        expected: usize,
    },
    /// A start value that is not a finite number.
    #[error("start state: {what} value {index} is not finite")]
    NotFinite {
        /// "pose" or "shape".
        what: &'static str,
        /// Its index.
        index: usize,
    },
    /// No residual at all.
    #[error("no observations to fit")]
    NoObservations,
}

impl From<PoseLengthError> for FitError {
    fn from(error: PoseLengthError) -> Self {
        Self::WrongLength {
            what: error.what,
            found: error.found,
            expected: error.expected,
        }
    }
}

/// How a fit ended: the least-squares core's verdict.
pub use crate::lsq::Termination as FitTermination;

/// What a fit did.
#[derive(Clone, Debug, PartialEq)]
pub struct FitReport {
    /// How it ended.
    pub termination: FitTermination,
    /// Iterations.
    pub iterations: usize,
    /// Per observation type: name, residual count, cost (Σ r², σ units).
    pub cost_by_type: Vec<(String, usize, f64)>,
    /// Standard deviation of each pose value (a posteriori).
    pub pose_sigmas: Vec<f64>,
    /// Standard deviation of each shape value (`None` where held).
    pub shape_sigmas: Vec<Option<f64>>,
    /// DOFs the observations leave undetermined (held by the prior).
    pub undetermined_dofs: Vec<usize>,
    /// Shape values the observations leave undetermined.
    pub undetermined_shape: Vec<usize>,
}

impl FitReport {
    /// The names of the DOFs of `model` the report names undetermined.
    #[must_use]
    pub fn undetermined_dof_names<'a>(&self, model: &'a BodyModel) -> Vec<&'a str> {
        self.undetermined_dofs
            .iter()
            .filter_map(|&k| model.dofs.get(k))
            .map(|dof| dof.name.as_str())
            .collect()
    }
}

/// The fitted state and its report.
#[derive(Clone, Debug, PartialEq)]
pub struct FitSolution {
    /// The state found.
    pub state: BodyState,
    /// The report.
    pub report: FitReport,
}

/// The RMS error, degrees, of the angles `solution` determines (the
/// rotations its report does not name undetermined) against `truth_pose`,
/// and how many they are — the figure of merit of a fit on synthetic truth.
#[must_use]
pub fn determined_angle_rms(
    model: &BodyModel,
    truth_pose: &[f64],
    solution: &FitSolution,
) -> (f64, usize) {
    let (mut squared, mut count) = (0.0, 0);
    for error in determined_angle_errors_deg(model, truth_pose, solution) {
        squared += error * error;
        count += 1;
    }
    ((squared / count.max(1) as f64).sqrt(), count)
}

/// The errors, degrees, of the angles `solution` determines against
/// `truth_pose`, in DOF order: what [`determined_angle_rms`] sums.
pub(crate) fn determined_angle_errors_deg<'a>(
    model: &'a BodyModel,
    truth_pose: &'a [f64],
    solution: &'a FitSolution,
) -> impl Iterator<Item = f64> + 'a {
    model
        .dofs
        .iter()
        .enumerate()
        .filter(move |(k, dof)| {
            matches!(dof.kind, crate::body::DofKind::Rotation(_))
                && !solution.report.undetermined_dofs.contains(k)
        })
        .map(move |(k, _)| {
            (solution.state.pose[k] - truth_pose.get(k).copied().unwrap_or(0.0)).to_degrees()
        })
}

/// `p` with noise drawn from `noise` added to each coordinate in turn.
#[cfg(test)]
pub(crate) fn jittered(
    p: nalgebra::Point3<f64>,
    noise: &rand_distr::Normal<f64>,
    rng: &mut impl rand::Rng,
) -> nalgebra::Point3<f64> {
    use rand_distr::Distribution;
    p + nalgebra::Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng))
}

/// Asserts that the gradient of `observations`' first residual at `state`
/// (the model's: the negative of the residual's, summed per index) matches
/// central differences in every pose and shape value.
#[cfg(test)]
pub(crate) fn assert_gradient_matches(
    model: &BodyModel,
    state: &BodyState,
    observations: &dyn ObservationType,
) {
    let residual_at = |state: &BodyState| {
        let mut out = Vec::new();
        let kinematics = model.forward(&state.shape, &state.pose).unwrap();
        let posed = Posed {
            model,
            state,
            kinematics: &kinematics,
        };
        observations.residuals(&posed, &mut out);
        out.swap_remove(0)
    };
    let analytic = residual_at(state);
    let n_pose = model.dofs.len();
    let h = 1e-6;
    for index in 0..n_pose + model.standard_shape.len() {
        let (mut plus, mut minus) = (state.clone(), state.clone());
        if index < n_pose {
            plus.pose[index] += h;
            minus.pose[index] -= h;
        } else {
            plus.shape[index - n_pose] += h;
            minus.shape[index - n_pose] -= h;
        }
        let numeric = -(residual_at(&plus).value - residual_at(&minus).value) / (2.0 * h);
        let found: f64 = analytic
            .gradient
            .iter()
            .filter(|(i, _)| *i == index)
            .map(|(_, d)| *d)
            .sum();
        assert!(
            (numeric - found).abs() < 1e-4 * (1.0 + found.abs()),
            "state {index}: numeric {numeric} analytic {found}"
        );
    }
}

/// The residuals of every type and of the priors, with `(type, count)`
/// spans.
pub(crate) fn all_residuals(
    model: &BodyModel,
    state: &BodyState,
    start: &BodyState,
    observations: &[&dyn ObservationType],
    config: &FitConfig,
) -> (Vec<Residual>, Vec<usize>) {
    let Ok(kinematics) = model.forward(&state.shape, &state.pose) else {
        // Not reached: the fits check the lengths on entry and the steps
        // keep them. A NaN cost ends a fit as non-finite instead of reading
        // missing values as zeros.
        let nan = Residual {
            value: f64::NAN,
            gradient: Vec::new(),
        };
        return (vec![nan], vec![0; observations.len()]);
    };
    let posed = Posed {
        model,
        state,
        kinematics: &kinematics,
    };
    let mut residuals = Vec::new();
    let mut counts = Vec::with_capacity(observations.len());
    for observation in observations {
        let before = residuals.len();
        observation.residuals(&posed, &mut residuals);
        counts.push(residuals.len() - before);
    }
    let n_pose = model.dofs.len();
    for (k, (value, start_value)) in state.pose.iter().zip(&start.pose).enumerate() {
        let sigma = config.pose_prior_rad;
        residuals.push(Residual {
            value: (start_value - value) / sigma,
            gradient: vec![(k, 1.0 / sigma)],
        });
    }
    if config.fit_shape {
        for (q, (value, standard)) in state.shape.iter().zip(&model.standard_shape).enumerate() {
            let sigma = (config.shape_prior_fraction * standard.abs()).max(1e-3);
            residuals.push(Residual {
                value: (standard - value) / sigma,
                gradient: vec![(n_pose + q, 1.0 / sigma)],
            });
        }
    }
    (residuals, counts)
}

/// The robust cost of residuals (observation residuals through Huber, the
/// priors plain).
pub(crate) fn cost_of(residuals: &[Residual], observed: usize, huber: f64) -> f64 {
    residuals
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let squared = r.value * r.value;
            if k < observed {
                Loss::Huber { threshold: huber }.rho(squared)
            } else {
                squared
            }
        })
        .sum()
}

/// The normal equations `(H, g)` of `residuals` over the first `n`
/// unknowns (the first `observed` residuals Huber-weighted at `huber` σ), with
/// the information the observations alone give each unknown.
///
/// Residuals of one bone share their gradient's pattern (the chain of DOFs
/// above it): each pattern's `Jᵀ J` is summed densely in its own small
/// matrix and added into `H` once, which keeps the inner loop contiguous.
pub(crate) fn normal_equations(
    residuals: &[Residual],
    observed: usize,
    n: usize,
    huber: f64,
) -> (DMatrix<f64>, DVector<f64>, DVector<f64>) {
    /// A gradient pattern and its `Jᵀ J`, lower triangle, row-major.
    struct Pattern {
        indices: Vec<usize>,
        sum: Vec<f64>,
    }
    let mut h = DMatrix::<f64>::zeros(n, n);
    let mut g = DVector::<f64>::zeros(n);
    let mut observed_information = DVector::<f64>::zeros(n);
    let mut patterns: Vec<Pattern> = Vec::new();
    let mut last = 0;
    let (mut indices, mut values) = (Vec::new(), Vec::new());
    for (k, r) in residuals.iter().enumerate() {
        let weight = if k < observed {
            Loss::Huber { threshold: huber }.weight(r.value * r.value)
        } else {
            1.0
        };
        indices.clear();
        values.clear();
        for &(i, gi) in r.gradient.iter().filter(|(i, _)| *i < n) {
            indices.push(i);
            values.push(gi);
            g[i] += weight * gi * r.value;
            if k < observed {
                observed_information[i] += gi * gi;
            }
        }
        if indices.is_empty() {
            continue;
        }
        let found = if patterns.get(last).is_some_and(|p| p.indices == indices) {
            last
        } else if let Some(p) = patterns.iter().position(|p| p.indices == indices) {
            p
        } else {
            patterns.push(Pattern {
                indices: indices.clone(),
                sum: vec![0.0; indices.len() * (indices.len() + 1) / 2],
            });
            patterns.len() - 1
        };
        last = found;
        let sum = &mut patterns[found].sum;
        let mut at = 0;
        for (a, &va) in values.iter().enumerate() {
            let scaled = weight * va;
            for (slot, &vb) in sum[at..=at + a].iter_mut().zip(&values[..=a]) {
                *slot += scaled * vb;
            }
            at += a + 1;
        }
    }
    // Into the lower triangle of H (column-major `h[(row, column)]` at
    // `column · n + row`, row ≥ column), then mirrored.
    let h_data = h.as_mut_slice();
    for pattern in &patterns {
        let mut at = 0;
        for (a, &ia) in pattern.indices.iter().enumerate() {
            for (b, &ib) in pattern.indices[..=a].iter().enumerate() {
                // A repeated index gets the pair from both sides.
                let twice = if ia == ib && a != b { 2.0 } else { 1.0 };
                h_data[ia.min(ib) * n + ia.max(ib)] += twice * pattern.sum[at + b];
            }
            at += a + 1;
        }
    }
    for c in 0..n {
        for r in 0..c {
            h[(r, c)] = h[(c, r)];
        }
    }
    (h, g, observed_information)
}

/// The residuals of a state, per observation type, for the fit's
/// [`Problem`].
struct Evaluated {
    /// Every residual, observation types first, priors last.
    residuals: Vec<Residual>,
    /// Residuals per observation type.
    counts: Vec<usize>,
    /// Residuals of the observation types (the first `observed`; the
    /// priors' are never robust).
    observed: usize,
}

/// The body fit as a problem of the least-squares core.
struct BodyProblem<'a> {
    model: &'a BodyModel,
    start: &'a BodyState,
    observations: &'a [&'a dyn ObservationType],
    config: &'a FitConfig,
    /// Unknowns: the pose, then the shape when it is fitted.
    n: usize,
}

impl Problem for BodyProblem<'_> {
    type State = BodyState;
    type Evaluation = Evaluated;
    type Normals = (DMatrix<f64>, DVector<f64>);

    fn evaluate(&self, state: &BodyState) -> Evaluated {
        let (residuals, counts) = all_residuals(
            self.model,
            state,
            self.start,
            self.observations,
            self.config,
        );
        let observed = counts.iter().sum();
        Evaluated {
            residuals,
            counts,
            observed,
        }
    }

    fn cost(&self, evaluation: &Evaluated) -> f64 {
        cost_of(
            &evaluation.residuals,
            evaluation.observed,
            self.config.huber_threshold,
        )
    }

    fn linearise(&mut self, state: &BodyState, evaluation: &Evaluated) -> Self::Normals {
        let (mut h, mut g, _) = normal_equations(
            &evaluation.residuals,
            evaluation.observed,
            self.n,
            self.config.huber_threshold,
        );
        // Active set: a DOF at a limit that the step would push beyond stays
        // there (projecting such steps crawls).
        for (k, dof) in self.model.dofs.iter().enumerate() {
            let (low, high) = dof.limits;
            let value = state.pose[k];
            let pinned = (value <= low + LIMIT_SLACK && g[k] < 0.0)
                || (value >= high - LIMIT_SLACK && g[k] > 0.0);
            if pinned {
                h.row_mut(k).fill(0.0);
                h.column_mut(k).fill(0.0);
                h[(k, k)] = 1.0;
                g[k] = 0.0;
            }
        }
        (h, g)
    }

    fn propose(
        &mut self,
        state: &BodyState,
        (h, g): &Self::Normals,
        lambda: f64,
    ) -> Option<(BodyState, f64)> {
        let (step, predicted) = dense_step(h, g, lambda)?;
        let mut candidate = state.clone();
        for (k, value) in candidate.pose.iter_mut().enumerate() {
            let (low, high) = self.model.dofs[k].limits;
            *value = (*value + step[k]).clamp(low, high);
        }
        if self.config.fit_shape {
            let n_pose = self.model.dofs.len();
            for (q, value) in candidate.shape.iter_mut().enumerate() {
                *value = self
                    .config
                    .bounded_shape(self.model, q, *value + step[n_pose + q]);
            }
        }
        Some((candidate, predicted))
    }

    fn tolerance(&self, cost: f64) -> f64 {
        self.config.tolerance_at(cost)
    }
}

/// `Ok` when `what` has the `expected` length.
pub(crate) fn check_length(
    what: &'static str,
    found: usize,
    expected: usize,
) -> Result<(), FitError> {
    if found == expected {
        Ok(())
    } else {
        Err(FitError::WrongLength {
            what,
            found,
            expected,
        })
    }
}

/// Fits the body to `observations` from `start` (see the module
/// documentation).
///
/// # Errors
/// A start state of the wrong size or with values that are not finite, or
/// observations that give no residual.
#[allow(
    clippy::too_many_lines,
    reason = "the minimisation and its report (precisions, what the data determine) in one place"
)]
pub fn fit(
    model: &BodyModel,
    start: &BodyState,
    observations: &[&dyn ObservationType],
    config: &FitConfig,
) -> Result<FitSolution, FitError> {
    let (n_pose, n_shape) = (model.dofs.len(), model.standard_shape.len());
    check_length("start pose", start.pose.len(), n_pose)?;
    check_length("start shape", start.shape.len(), n_shape)?;
    for (what, values) in [("pose", &start.pose), ("shape", &start.shape)] {
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(FitError::NotFinite { what, index });
        }
    }
    let n = n_pose + if config.fit_shape { n_shape } else { 0 };
    let mut problem = BodyProblem {
        model,
        start,
        observations,
        config,
        n,
    };
    let Minimum {
        state,
        evaluation:
            Evaluated {
                residuals,
                counts,
                observed,
            },
        cost,
        iterations,
        termination,
    } = minimise(
        &mut problem,
        start.clone(),
        &LmConfig {
            max_iterations: config.max_iterations,
            initial_damping: 1e-3,
            max_refusals: 30,
            extrapolate_convergence: false,
        },
    );
    if observed == 0 {
        return Err(FitError::NoObservations);
    }
    // Precision and what the observations determine, at the solution.
    let (h, _, information) = normal_equations(&residuals, observed, n, config.huber_threshold);
    let redundancy = residuals.len().saturating_sub(n).max(1);
    let sigma0 = (cost / redundancy as f64).sqrt().max(f64::MIN_POSITIVE);
    // Only the variances: with H = L Lᵀ, (H⁻¹)_ii = |column i of L⁻¹|².
    let variances: Option<Vec<f64>> = h.clone().cholesky().and_then(|c| {
        let l_inverse = c.l().solve_lower_triangular(&DMatrix::identity(n, n))?;
        Some(
            l_inverse
                .column_iter()
                .map(|column| column.norm_squared())
                .collect(),
        )
    });
    let sigma_of = |i: usize| {
        variances
            .as_ref()
            .map_or(f64::NAN, |v| sigma0 * v[i].max(0.0).sqrt())
    };
    let prior_information = |i: usize| -> f64 {
        if i < n_pose {
            1.0 / (config.pose_prior_rad * config.pose_prior_rad)
        } else {
            let standard = model.standard_shape[i - n_pose];
            let sigma = (config.shape_prior_fraction * standard.abs()).max(1e-3);
            1.0 / (sigma * sigma)
        }
    };
    let undetermined = |i: usize| information[i] < UNDETERMINED_INFORMATION * prior_information(i);
    let mut cost_by_type = Vec::with_capacity(observations.len());
    let mut start_index = 0;
    for (observation, &count) in observations.iter().zip(&counts) {
        let type_cost = residuals[start_index..start_index + count]
            .iter()
            .map(|r| r.value * r.value)
            .sum();
        cost_by_type.push((observation.name().to_owned(), count, type_cost));
        start_index += count;
    }
    Ok(FitSolution {
        report: FitReport {
            termination,
            iterations,
            cost_by_type,
            pose_sigmas: (0..n_pose).map(sigma_of).collect(),
            shape_sigmas: (0..n_shape)
                .map(|q| config.fit_shape.then(|| sigma_of(n_pose + q)))
                .collect(),
            undetermined_dofs: (0..n_pose)
                .filter(|&k| {
                    undetermined(k)
                        || (matches!(model.dofs[k].kind, crate::body::DofKind::Rotation(_))
                            && sigma_of(k) > config.determined_sigma_rad)
                })
                .collect(),
            undetermined_shape: if config.fit_shape {
                (0..n_shape).filter(|&q| undetermined(n_pose + q)).collect()
            } else {
                Vec::new()
            },
        },
        state,
    })
}
