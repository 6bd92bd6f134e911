//! One round of the adjustment — a fixed set of active observations and
//! blocks — as a problem of the least-squares core ([`crate::lsq`]): the
//! robust weights adapt as the driver moves (IRLS, then Newton's Hessian
//! near the minimum, [`Weights`]), and close to the minimum a chord step
//! with the held factors is offered before a linearisation.

use nalgebra::Dyn;
use nalgebra::linalg::Cholesky;

use super::normals::{Linearisation, Normals, linearise};
use super::problem::{Block, BundleConfig, BundleProblem, Estimate, Layout};
use super::report::IterationReport;
use super::schur::{Factored, apply_step, solve_held, solve_step};
use super::weights::{Residuals, Weights};
use crate::lsq::damping::TRUSTED_CONTRACTION;
use crate::lsq::{Iteration, Problem, Taken};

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

/// One round's problem for [`crate::lsq::minimise`].
pub(super) struct Round<'a, const P: usize> {
    problem: &'a BundleProblem,
    config: &'a BundleConfig,
    blocks: &'a [Block],
    active: &'a [bool],
    layout: &'a Layout,
    /// Rejection round, 0 first.
    number: usize,
    progress: &'a mut dyn FnMut(&IterationReport),
    weights: Weights,
    /// The RMS of the image residuals at the current estimate, pixels.
    rms_px: f64,
    /// The relative decrease of the last step taken (infinite before one).
    last_decrease: f64,
    /// The last linearisation: its memory serves the next, its `W` and `V`
    /// the chord steps, and it the precision at the end.
    normals: Option<Normals<P>>,
    /// The factors of the last step proposed.
    proposed: Option<Factored>,
    /// The factors held for chord steps: those of the last full step taken
    /// with `λ ≤` [`HOLD_DAMPING`], while chord steps contract fast.
    held: Option<Factored>,
    /// Whether `held`'s reduced system stands for the undamped one in the
    /// precision ([`COVARIANCE_DAMPING`]) at the current estimate.
    held_serves_covariance: bool,
}

impl<'a, const P: usize> Round<'a, P> {
    /// A round over the active `blocks` and observations; `recycled`, the
    /// last round's normals, lends its memory.
    pub(super) fn new(
        problem: &'a BundleProblem,
        config: &'a BundleConfig,
        (blocks, active, layout): (&'a [Block], &'a [bool], &'a Layout),
        round: usize,
        recycled: Option<Normals<P>>,
        progress: &'a mut dyn FnMut(&IterationReport),
    ) -> Self {
        Self {
            problem,
            config,
            blocks,
            active,
            layout,
            number: round,
            progress,
            weights: Weights::new(config),
            rms_px: 0.0,
            last_decrease: f64::INFINITY,
            normals: recycled,
            proposed: None,
            held: None,
            held_serves_covariance: false,
        }
    }

    /// What a linearisation at this round's weights reads.
    fn linearisation(&self) -> Linearisation<'_> {
        Linearisation {
            problem: self.problem,
            blocks: self.blocks,
            active: self.active,
            layout: self.layout,
            weights: &self.weights,
        }
    }

    /// The round is over at `estimate`: the normal equations there (those
    /// of the last linearisation when it `converged`, its last step being
    /// tiny), and the converging step's reduced system where it serves the
    /// precision.
    pub(super) fn finish(
        mut self,
        estimate: &Estimate,
        converged: bool,
    ) -> (Normals<P>, Option<Cholesky<f64, Dyn>>) {
        let converging = self
            .held
            .take()
            .filter(|_| converged && self.held_serves_covariance)
            .map(|factored| factored.reduced);
        let normals = match (self.normals.take(), converged) {
            (Some(normals), true) => normals,
            (recycled, _) => linearise::<P>(self.linearisation(), estimate, recycled),
        };
        (normals, converging)
    }
}

impl<const P: usize> Problem for Round<'_, P> {
    type State = Estimate;
    type Evaluation = Residuals;
    type Normals = Normals<P>;

    fn evaluate(&self, estimate: &Estimate) -> Residuals {
        Residuals::of(
            self.problem,
            estimate,
            self.blocks,
            self.active,
            &self.weights,
        )
    }

    fn cost(&self, residuals: &Residuals) -> f64 {
        residuals.cost(&self.weights)
    }

    fn linearise(&mut self, estimate: &Estimate, _residuals: &Residuals) -> Normals<P> {
        // A full linearisation: the held system is out of date.
        self.held = None;
        self.held_serves_covariance = false;
        // One system alive at a time: the last one's memory serves.
        let recycled = self.normals.take();
        linearise::<P>(self.linearisation(), estimate, recycled)
    }

    fn propose(
        &mut self,
        estimate: &Estimate,
        normals: &Normals<P>,
        lambda: f64,
    ) -> Option<(Estimate, f64)> {
        let (step, factored, predicted) = solve_step(normals, self.blocks, self.layout, lambda)?;
        self.proposed = Some(factored);
        Some((apply_step(estimate, self.blocks, &step), predicted))
    }

    fn tolerance(&self, _cost: f64) -> f64 {
        self.config.cost_tolerance
    }

    fn shortcut(&mut self, estimate: &Estimate, _residuals: &Residuals) -> Option<Estimate> {
        // Close to the minimum the steps are small and the system barely
        // changes: a step with the held system, for the gradient here,
        // costs a third of a linearisation and solve.
        if self.last_decrease >= NEAR_MINIMUM {
            return None;
        }
        let (Some(factored), Some(normals)) = (&self.held, &self.normals) else {
            return None;
        };
        let gradient = self.linearisation().gradient::<P>(estimate);
        let step = solve_held(normals, factored, self.blocks, self.layout, &gradient)?;
        Some(apply_step(estimate, self.blocks, &step))
    }

    fn took(&mut self, residuals: &Residuals, _cost: f64, step: Option<&Taken>) -> f64 {
        if let Some(step) = step {
            if step.shortcut {
                // A slow contraction: the system has moved on.
                if step.relative_decrease > TRUSTED_CONTRACTION * self.last_decrease {
                    self.held = None;
                }
                self.held_serves_covariance = self.held.is_some();
            } else {
                let factored = self.proposed.take();
                self.held = factored.filter(|_| step.lambda <= HOLD_DAMPING);
                self.held_serves_covariance =
                    self.held.is_some() && step.lambda <= COVARIANCE_DAMPING;
            }
            self.last_decrease = step.relative_decrease;
            // Near the minimum, Newton's Hessian of the Huber cost from here
            // on: the IRLS weights have settled.
            self.weights.newton |= step.relative_decrease < NEAR_MINIMUM;
        }
        self.weights.adapt(residuals, self.config);
        self.rms_px = residuals.rms_px;
        residuals.cost(&self.weights)
    }

    fn retire(&mut self, normals: Normals<P>) {
        self.normals = Some(normals);
    }

    fn iterated(&mut self, iteration: &Iteration) {
        (self.progress)(&IterationReport {
            round: self.number,
            iteration: iteration.number,
            cost: iteration.cost,
            rms_px: self.rms_px,
            damping: iteration.lambda,
            accepted: iteration.accepted,
        });
    }
}
