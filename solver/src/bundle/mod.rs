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

mod normals;
mod problem;
mod report;
mod round;
mod schur;
mod weights;

pub use crate::lsq::Termination;
use crate::lsq::{LmConfig, minimise};
use problem::{Block, Estimate, Layout, check_counts, counts, drop_weak_blocks, validate, widest};
pub use problem::{
    BundleConfig, BundleError, BundleProblem, CAMERA_PARAMETER_NAMES, CAMERA_PARAMETERS,
    GROUP_NAMES, Observation, ParameterGroups,
};
use report::Adjusted;
pub use report::{BundleReport, BundleSolution, CameraReport, IterationReport};
use round::Round;
use schur::camera_covariance;
use weights::{median, residuals_px};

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

/// [`adjust`] with `P` compact unknowns per camera: rounds of adjustment
/// (each a minimisation by the least-squares core, [`Round`]) and rejection.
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
    let mut adjusted = Adjusted::new();
    // The last linearisation (memory for the next round's, and the
    // precision at the end), and the converging step's reduced system
    // where it serves the precision.
    let mut normals = None;
    let mut final_system = None;
    for round in 0..=config.max_rejection_rounds {
        adjusted.rounds = round + 1;
        drop_weak_blocks(
            problem,
            &mut blocks,
            &mut active,
            &mut adjusted.dropped_bars,
        );
        check_counts(problem, &blocks, &active, masks)?;
        let mut adjustment = Round::<P>::new(
            problem,
            config,
            (&blocks, &active, &layout),
            round,
            normals.take(),
            &mut *progress,
        );
        let minimum = minimise(
            &mut adjustment,
            estimate,
            &LmConfig {
                max_iterations: config.max_iterations,
                initial_damping: 1e-4,
                max_refusals: 31,
                extrapolate_convergence: true,
            },
        );
        adjusted.iterations += minimum.iterations;
        adjusted.termination = minimum.termination;
        estimate = minimum.state;
        let (last_normals, converging_system) =
            adjustment.finish(&estimate, minimum.termination == Termination::Converged);
        normals = Some(last_normals);
        final_system = converging_system;
        let newly = reject(
            problem,
            config,
            &estimate,
            (&blocks, &mut active),
            masks,
            &mut adjusted,
        );
        if newly == 0 || minimum.termination == Termination::Singular {
            break;
        }
    }
    let covariance = match final_system {
        Some(reduced) => Some(reduced.inverse()),
        None => normals
            .as_ref()
            .and_then(|normals| camera_covariance(normals, &blocks, &layout)),
    };
    Ok(adjusted.into_solution(
        problem,
        config,
        estimate,
        (&blocks, &active, &layout),
        masks,
        covariance.as_ref(),
    ))
}

/// Rejects, against the robust scale of the residuals at `estimate`, the
/// active observations beyond [`BundleConfig::rejection_threshold`]; keeps
/// every residual in `adjusted` and returns how many were rejected now.
fn reject(
    problem: &BundleProblem,
    config: &BundleConfig,
    estimate: &Estimate,
    (blocks, active): (&[Block], &mut [bool]),
    masks: &[[bool; CAMERA_PARAMETERS]],
    adjusted: &mut Adjusted,
) -> usize {
    let residuals = residuals_px(problem, estimate);
    let lengths: Vec<f64> = residuals
        .iter()
        .zip(&*active)
        .filter(|(_, a)| **a)
        .filter_map(|(r, _)| r.map(|r| r.norm()))
        .collect();
    // Residuals are smaller than the noise by the share of the
    // observations spent on the unknowns: undo that for the scale.
    let (scalar, unknowns) = counts(blocks, active, masks);
    let redundancy_share =
        (scalar.saturating_sub(unknowns).max(1) as f64 / scalar.max(1) as f64).sqrt();
    let scale = median(lengths) / (2.0 * std::f64::consts::LN_2).sqrt() / redundancy_share;
    let limit = config.rejection_threshold * scale.max(1e-9);
    let mut newly = 0;
    for (index, residual) in residuals.iter().enumerate() {
        if active[index] && residual.is_none_or(|r| r.norm() > limit) {
            active[index] = false;
            adjusted.rejected.push(index);
            newly += 1;
        }
    }
    adjusted.residuals_px = residuals;
    newly
}

#[cfg(test)]
mod tests;
