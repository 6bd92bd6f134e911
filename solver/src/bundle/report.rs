//! What the adjustment reports: per iteration, per camera, and in all.

use nalgebra::{DMatrix, Point3, Vector2};

use super::problem::{Block, BundleConfig, BundleProblem, CAMERA_PARAMETERS, Estimate, Layout};
use super::weights::{Residuals, Weights, image_rms_px};
use crate::camera::Camera;
use crate::lsq::Termination;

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

/// What the rounds of adjustment and rejection did, for the report.
pub(super) struct Adjusted {
    /// How the last round ended.
    pub termination: Termination,
    /// Iterations over all rounds.
    pub iterations: usize,
    /// Rounds run.
    pub rounds: usize,
    /// Rejected observations, in the order rejected.
    pub rejected: Vec<usize>,
    /// Bars dropped, in the order dropped.
    pub dropped_bars: Vec<usize>,
    /// Every observation's residual at the last round's estimate.
    pub residuals_px: Vec<Option<Vector2<f64>>>,
}

impl Adjusted {
    /// Before the first round.
    pub(super) fn new() -> Self {
        Self {
            termination: Termination::Converged,
            iterations: 0,
            rounds: 0,
            rejected: Vec::new(),
            dropped_bars: Vec::new(),
            residuals_px: Vec::new(),
        }
    }

    /// The solution at `estimate` with its report: the a-posteriori σ₀, and
    /// per camera the counts, the RMS and the standard deviations from
    /// `covariance` (`S⁻¹` at the solution, when it could be formed).
    pub(super) fn into_solution(
        mut self,
        problem: &BundleProblem,
        config: &BundleConfig,
        estimate: Estimate,
        (blocks, active, layout): (&[Block], &[bool], &Layout),
        masks: &[[bool; CAMERA_PARAMETERS]],
        covariance: Option<&DMatrix<f64>>,
    ) -> BundleSolution {
        // The estimate has not moved since the last round's residuals.
        let final_residuals = &self.residuals_px;
        let a_priori = Weights::new(config);
        let active_residuals = final_residuals
            .iter()
            .zip(active)
            .filter(|(_, a)| **a)
            .map(|(r, _)| *r);
        let cost = Residuals::from_image_residuals(
            active_residuals,
            problem,
            &estimate,
            blocks,
            &a_priori,
        )
        .cost(&a_priori);
        let (scalar_observations, unknowns) = super::problem::counts(blocks, active, masks);
        let redundancy = scalar_observations.saturating_sub(unknowns).max(1);
        let sigma0 = (cost / redundancy as f64).sqrt();
        let cameras = (0..problem.cameras.len())
            .map(|c| {
                let count = |want: bool| {
                    problem
                        .observations
                        .iter()
                        .zip(active)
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
                    rms_px: image_rms_px(problem, final_residuals, active, c),
                    sigmas,
                }
            })
            .collect();
        let bar_lengths_m = bar_lengths_m(problem, &estimate.points, blocks);
        self.rejected.sort_unstable();
        self.dropped_bars.sort_unstable();
        let mut dropped_points: Vec<usize> = blocks
            .iter()
            .filter(|b| !b.active)
            .flat_map(|b| b.points.iter().flatten().copied())
            .collect();
        dropped_points.sort_unstable();
        BundleSolution {
            cameras: estimate.cameras,
            points: estimate.points,
            report: BundleReport {
                termination: self.termination,
                iterations: self.iterations,
                rounds: self.rounds,
                cost,
                sigma0,
                cameras,
                rejected_observations: self.rejected,
                dropped_bars: self.dropped_bars,
                dropped_points,
                bar_lengths_m,
                residuals_px: self.residuals_px,
            },
        }
    }
}

/// Each bar's adjusted length, metres; `None` for a dropped bar.
fn bar_lengths_m(
    problem: &BundleProblem,
    points: &[Point3<f64>],
    blocks: &[Block],
) -> Vec<Option<f64>> {
    let mut lengths = vec![None; problem.bars.len()];
    for block in blocks {
        if let (Some(bar), [Some(a), Some(b)], true) = (block.bar, block.points, block.active)
            && let Some(length) = lengths.get_mut(bar)
        {
            *length = Some((points[a] - points[b]).norm());
        }
    }
    lengths
}
