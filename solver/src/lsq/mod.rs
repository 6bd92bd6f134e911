//! The least-squares core: one Levenberg–Marquardt driver, the problem apart
//! from it, as Ceres and tiny-solver split them.
//!
//! A [`Problem`] knows its state, how to evaluate its (robust) cost, how to
//! linearise it into normal equations, and how to turn those equations,
//! damped, into a candidate state — a dense Cholesky solve
//! ([`dense_step`]), or one that eliminates a block structure first. The
//! driver ([`minimise`]) owns the iteration and nothing else:
//!
//! 1. linearise at the current state;
//! 2. propose a step with the damping `λ`; a singular damped system raises
//!    `λ` tenfold, a step that does not lower the cost raises it fourfold
//!    ([`damping`]), at most [`LmConfig::max_refusals`] times;
//! 3. take the first step that lowers the cost (then `λ` shrinks by 3); the
//!    iteration has converged when it lowered the cost by less than the
//!    problem's relative tolerance.
//!
//! It ends with one [`Termination`], reported as it happened:
//!
//! - **converged** — a step lowered the cost by less than the tolerance, or
//!   no step could, and the Gauss–Newton model predicted less than the
//!   tolerance to gain (the start was the minimum);
//! - **no progress** — no step lowered the cost, though the model predicted
//!   more than the tolerance (stuck: a bad linearisation, or a cost the
//!   model does not describe);
//! - **iteration limit** — [`LmConfig::max_iterations`] linearisations;
//! - **non-finite** — the start's cost is not a finite number.
//!
//! The predicted decrease of a step `δ` of `H δ = g` (with `g = −½ ∇C`, as
//! the normal equations `Jᵀ W J δ = Jᵀ W r` give it) is `2 gᵀδ − δᵀ H δ`.
//!
//! A problem may also take part through hooks with defaults:
//! [`Problem::shortcut`] offers a cheaper candidate before each
//! linearisation (the bundle's chord step with held factors),
//! [`Problem::took`] re-weights after each step taken (IRLS with a robust
//! scale: the cost to go on from is then measured in the new weights),
//! [`Problem::retire`] keeps an iteration's normal equations, and
//! [`Problem::iterated`] hears of every iteration. With
//! [`LmConfig::extrapolate_convergence`] an iteration has also converged
//! when what further steps can gain, extrapolated from the last two
//! decreases, is below the tolerance. A system that no damping up to 10¹⁶
//! makes solvable ends the minimisation as **singular**.
//!
//! [`robust`] holds the losses the problems use; [`check`] the numerical
//! Jacobian checker their tests use.

pub mod check;
pub(crate) mod damping;
pub mod robust;

use nalgebra::{DMatrix, DVector};

use damping::{Damping, Decreases, Verdict};

/// A least-squares problem, for [`minimise`].
///
/// The first five methods are the problem; the rest are hooks with
/// defaults, for a problem that re-weights its residuals as it goes, keeps
/// a factorisation for cheaper steps, or reports its progress (the bundle
/// adjustment does all three).
pub trait Problem {
    /// The unknowns.
    type State;
    /// What an evaluation computed (residuals and their gradients), kept for
    /// the linearisation.
    type Evaluation;
    /// The normal equations at a state, in whatever form [`Problem::propose`]
    /// solves.
    type Normals;

    /// Evaluates the problem at `state`.
    fn evaluate(&self, state: &Self::State) -> Self::Evaluation;
    /// The cost of an evaluation (`Σ ρ(r²)` with the residuals in σ).
    fn cost(&self, evaluation: &Self::Evaluation) -> f64;
    /// The normal equations at `state`.
    fn linearise(&mut self, state: &Self::State, evaluation: &Self::Evaluation) -> Self::Normals;
    /// The candidate state of the normal equations damped by `lambda`, with
    /// the decrease of the cost the Gauss–Newton model predicts for it;
    /// `None` where the damped system is singular.
    fn propose(
        &mut self,
        state: &Self::State,
        normals: &Self::Normals,
        lambda: f64,
    ) -> Option<(Self::State, f64)>;
    /// The relative decrease below which a step has converged, at `cost`.
    fn tolerance(&self, cost: f64) -> f64;

    /// A cheaper candidate to try before linearising (a chord step with a
    /// factorisation held from an earlier iteration); the driver takes it
    /// when it lowers the cost and linearises otherwise. None by default.
    fn shortcut(
        &mut self,
        _state: &Self::State,
        _evaluation: &Self::Evaluation,
    ) -> Option<Self::State> {
        None
    }
    /// The driver moved to `evaluation`'s state, by `step` (`None` at the
    /// start): the cost to go on from. A problem that adapts its weights to
    /// the residuals (IRLS, a robust scale) does so here and measures the
    /// cost in the new weights. By default, `cost`: the evaluation's
    /// [`Problem::cost`].
    fn took(&mut self, _evaluation: &Self::Evaluation, cost: f64, _step: Option<&Taken>) -> f64 {
        cost
    }
    /// An iteration is done with its normal equations: a problem may keep
    /// them (their memory, or a factorisation for [`Problem::shortcut`]).
    fn retire(&mut self, _normals: Self::Normals) {}
    /// Hears of every iteration, once it is over.
    fn iterated(&mut self, _iteration: &Iteration) {}
}

/// A step [`minimise`] took, as [`Problem::took`] hears of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Taken {
    /// `(C − C') / C`, in the weights the step was judged in.
    pub relative_decrease: f64,
    /// The damping the step was proposed with (that of the held system for
    /// a shortcut).
    pub lambda: f64,
    /// Whether it was [`Problem::shortcut`]'s.
    pub shortcut: bool,
}

/// One iteration of [`minimise`], as [`Problem::iterated`] hears of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Iteration {
    /// 1 first.
    pub number: usize,
    /// The cost after it (that of the start when no step was taken).
    pub cost: f64,
    /// The damping `λ` after it.
    pub lambda: f64,
    /// Whether a step was taken.
    pub accepted: bool,
}

/// Settings of [`minimise`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmConfig {
    /// Most linearisations.
    pub max_iterations: usize,
    /// The damping `λ` to start with.
    pub initial_damping: f64,
    /// Most refused or singular steps in one iteration.
    pub max_refusals: usize,
    /// Converge also when what further steps can gain, extrapolated from
    /// the contraction of the last two decreases, is below the tolerance
    /// ([`damping::Decreases`]): it saves the linearisation that would
    /// only show it.
    pub extrapolate_convergence: bool,
}

impl Default for LmConfig {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            initial_damping: 1e-3,
            max_refusals: 30,
            extrapolate_convergence: false,
        }
    }
}

/// The damping beyond which a system no step could be solved for is
/// [`Termination::Singular`].
const MAX_DAMPING: f64 = 1e16;

/// How a minimisation ended (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The cost stopped falling: at a minimum.
    Converged,
    /// No step lowered the cost, though the model promised it would.
    NoProgress,
    /// The iteration limit was reached.
    IterationLimit,
    /// The cost is not finite at the start.
    NonFinite,
    /// No damping made the normal equations solvable: the observations
    /// leave some unknowns undetermined.
    Singular,
}

impl std::fmt::Display for Termination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Converged => "converged",
            Self::NoProgress => "no progress",
            Self::IterationLimit => "iteration limit",
            Self::NonFinite => "non-finite cost",
            Self::Singular => "singular",
        })
    }
}

/// Where [`minimise`] ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Minimum<S, E> {
    /// The state.
    pub state: S,
    /// Its evaluation.
    pub evaluation: E,
    /// Its cost.
    pub cost: f64,
    /// Iterations made (each a linearisation or a shortcut).
    pub iterations: usize,
    /// How it ended.
    pub termination: Termination,
}

/// A candidate the driver took: its state, evaluation and cost, the step,
/// and whether it converged.
struct Accepted<P: Problem> {
    state: P::State,
    evaluation: P::Evaluation,
    cost: f64,
    step: Taken,
    converged: bool,
}

/// What became of one iteration's damped solves.
enum Outcome<P: Problem> {
    Took(Accepted<P>),
    /// None lowered the cost; the least damped one's predicted decrease.
    Refused(Option<f64>),
    Singular,
}

/// Minimises `problem` from `start` by Levenberg–Marquardt (see the module
/// documentation).
pub fn minimise<P: Problem>(
    problem: &mut P,
    start: P::State,
    config: &LmConfig,
) -> Minimum<P::State, P::Evaluation> {
    let mut state = start;
    let mut evaluation = problem.evaluate(&state);
    let mut cost = problem.cost(&evaluation);
    if cost.is_finite() {
        cost = problem.took(&evaluation, cost, None);
    }
    if !cost.is_finite() {
        return Minimum {
            state,
            evaluation,
            cost,
            iterations: 0,
            termination: Termination::NonFinite,
        };
    }
    let mut damping = Damping::new(config.initial_damping);
    let mut decreases = Decreases::default();
    let mut termination = Termination::IterationLimit;
    let mut iterations = 0;
    while iterations < config.max_iterations {
        iterations += 1;
        let tolerance = problem.tolerance(cost);
        // The problem's shortcut first, when it offers one that lowers the
        // cost.
        let shortcut = problem
            .shortcut(&state, &evaluation)
            .and_then(|candidate| judged(problem, candidate, cost, tolerance, &mut damping, true));
        let outcome = match shortcut {
            Some(accepted) => Outcome::Took(accepted),
            None => damped_step(
                problem,
                &state,
                &evaluation,
                cost,
                tolerance,
                &mut damping,
                config,
            ),
        };
        let (accepted, stop) = match outcome {
            Outcome::Took(mut accepted) => {
                let rest_below = config.extrapolate_convergence
                    && decreases.rest_below(accepted.step.relative_decrease, tolerance);
                state = accepted.state;
                cost = problem.took(&accepted.evaluation, accepted.cost, Some(&accepted.step));
                evaluation = accepted.evaluation;
                accepted.converged |= rest_below;
                if accepted.converged {
                    termination = Termination::Converged;
                }
                (true, accepted.converged)
            }
            Outcome::Refused(predicted) => {
                let at_minimum = predicted
                    .is_some_and(|d| d.is_finite() && d <= tolerance * cost.max(f64::MIN_POSITIVE));
                termination = if at_minimum {
                    Termination::Converged
                } else {
                    Termination::NoProgress
                };
                (false, true)
            }
            Outcome::Singular => {
                termination = Termination::Singular;
                (false, true)
            }
        };
        problem.iterated(&Iteration {
            number: iterations,
            cost,
            lambda: damping.lambda,
            accepted,
        });
        if stop {
            break;
        }
    }
    Minimum {
        state,
        evaluation,
        cost,
        iterations,
        termination,
    }
}

/// `candidate` evaluated and judged from `cost`: taken when it lowers the
/// cost. A refused damped step raises the damping ([`Damping::judge`]); a
/// refused `shortcut` costs none, the full step being tried next at the
/// same `λ`.
fn judged<P: Problem>(
    problem: &P,
    candidate: P::State,
    cost: f64,
    tolerance: f64,
    damping: &mut Damping,
    shortcut: bool,
) -> Option<Accepted<P>> {
    let evaluation = problem.evaluate(&candidate);
    let candidate_cost = problem.cost(&evaluation);
    if shortcut && !(candidate_cost.is_finite() && candidate_cost < cost) {
        return None;
    }
    let lambda = damping.lambda;
    let Verdict::Accepted { converged } = damping.judge(cost, candidate_cost, tolerance) else {
        return None;
    };
    Some(Accepted {
        state: candidate,
        evaluation,
        cost: candidate_cost,
        step: Taken {
            relative_decrease: (cost - candidate_cost) / cost.max(f64::MIN_POSITIVE),
            lambda,
            shortcut,
        },
        converged,
    })
}

/// Linearises and tries damped steps until one lowers the cost.
fn damped_step<P: Problem>(
    problem: &mut P,
    state: &P::State,
    evaluation: &P::Evaluation,
    cost: f64,
    tolerance: f64,
    damping: &mut Damping,
    config: &LmConfig,
) -> Outcome<P> {
    let normals = problem.linearise(state, evaluation);
    // The least damped step's prediction, for a verdict when none is taken.
    let mut predicted = None;
    let mut outcome = None;
    for _ in 0..config.max_refusals {
        let lambda = damping.lambda;
        let Some((candidate, decrease)) = problem.propose(state, &normals, lambda) else {
            damping.lambda *= 10.0;
            if damping.lambda > MAX_DAMPING {
                break;
            }
            continue;
        };
        predicted.get_or_insert(decrease);
        outcome = judged(problem, candidate, cost, tolerance, damping, false);
        if outcome.is_some() {
            break;
        }
        if damping.lambda > MAX_DAMPING {
            break;
        }
    }
    problem.retire(normals);
    match (outcome, predicted) {
        (Some(accepted), _) => Outcome::Took(accepted),
        (None, None) => Outcome::Singular,
        (None, predicted) => Outcome::Refused(predicted),
    }
}

/// The step `δ` of the dense normal equations `H δ = g` damped by `lambda`
/// (Marquardt's `λ · max(H_ii, 10⁻⁹)` on the diagonal), with its predicted
/// decrease `2 gᵀδ − δᵀ H δ`; `None` where the damped `H` is not positive
/// definite.
#[must_use]
pub fn dense_step(h: &DMatrix<f64>, g: &DVector<f64>, lambda: f64) -> Option<(DVector<f64>, f64)> {
    let step = Damping::new(lambda).damped(h).cholesky()?.solve(g);
    let predicted = 2.0 * g.dot(&step) - step.dot(&(h * &step));
    Some((step, predicted))
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    /// Rosenbrock's valley as residuals `(10 (y − x²), 1 − x)`.
    struct Rosenbrock;

    impl Problem for Rosenbrock {
        type State = DVector<f64>;
        type Evaluation = DVector<f64>;
        type Normals = (DMatrix<f64>, DVector<f64>);

        fn evaluate(&self, x: &DVector<f64>) -> DVector<f64> {
            DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]])
        }
        fn cost(&self, r: &DVector<f64>) -> f64 {
            r.norm_squared()
        }
        fn linearise(&mut self, x: &DVector<f64>, r: &DVector<f64>) -> Self::Normals {
            let j = DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]);
            (j.transpose() * &j, -(j.transpose() * r))
        }
        fn propose(
            &mut self,
            x: &DVector<f64>,
            (h, g): &Self::Normals,
            lambda: f64,
        ) -> Option<(DVector<f64>, f64)> {
            let (step, predicted) = dense_step(h, g, lambda)?;
            Some((x + step, predicted))
        }
        fn tolerance(&self, cost: f64) -> f64 {
            // Relative, with an absolute floor (as the body fit's): at a
            // zero-residual minimum rounding ends the decrease.
            (1e-24 / cost.max(f64::MIN_POSITIVE)).max(1e-12)
        }
    }

    #[test]
    fn the_driver_finds_rosenbrocks_minimum_and_says_so() {
        let start = DVector::from_vec(vec![-1.2, 1.0]);
        let minimum = minimise(&mut Rosenbrock, start, &LmConfig::default());
        assert_eq!(minimum.termination, Termination::Converged);
        assert!((minimum.state[0] - 1.0).abs() < 1e-6, "{}", minimum.state);
        assert!((minimum.state[1] - 1.0).abs() < 1e-6);
        assert!(minimum.cost < 1e-12);
    }

    #[test]
    fn a_start_at_the_minimum_converges_and_a_short_budget_says_so() {
        let at = DVector::from_vec(vec![1.0, 1.0]);
        let minimum = minimise(&mut Rosenbrock, at, &LmConfig::default());
        assert_eq!(minimum.termination, Termination::Converged);
        assert_eq!(minimum.iterations, 1);
        let short = LmConfig {
            max_iterations: 2,
            ..LmConfig::default()
        };
        let far = DVector::from_vec(vec![-1.2, 1.0]);
        assert_eq!(
            minimise(&mut Rosenbrock, far, &short).termination,
            Termination::IterationLimit
        );
        let nan = DVector::from_vec(vec![f64::NAN, 1.0]);
        assert_eq!(
            minimise(&mut Rosenbrock, nan, &LmConfig::default()).termination,
            Termination::NonFinite
        );
    }

    /// A cost the model does not describe: the residuals say one thing, the
    /// linearisation (a wrong sign) another.
    struct Misled;

    impl Problem for Misled {
        type State = f64;
        type Evaluation = f64;
        type Normals = (f64, f64);

        fn evaluate(&self, x: &f64) -> f64 {
            x - 3.0
        }
        fn cost(&self, r: &f64) -> f64 {
            r * r
        }
        fn linearise(&mut self, _x: &f64, r: &f64) -> (f64, f64) {
            // The true g is −r; this one points uphill.
            (1.0, *r)
        }
        fn propose(&mut self, x: &f64, &(h, g): &(f64, f64), lambda: f64) -> Option<(f64, f64)> {
            let step = g / (h * (1.0 + lambda));
            Some((x + step, 2.0 * g * step - h * step * step))
        }
        fn tolerance(&self, _cost: f64) -> f64 {
            1e-9
        }
    }

    #[test]
    fn a_misleading_linearisation_is_no_progress_not_convergence() {
        let minimum = minimise(&mut Misled, 0.0, &LmConfig::default());
        assert_eq!(minimum.termination, Termination::NoProgress);
        assert!((minimum.state - 0.0).abs() < 1e-12);
        assert_eq!(format!("{}", minimum.termination), "no progress");
    }

    /// Rosenbrock with a shortcut that offers the exact minimum once, a
    /// re-weighting that halves the cost, and a count of what it heard.
    struct Hooked {
        shortcuts: usize,
        took: Vec<bool>,
        iterations: usize,
        retired: usize,
    }

    impl Problem for Hooked {
        type State = DVector<f64>;
        type Evaluation = DVector<f64>;
        type Normals = (DMatrix<f64>, DVector<f64>);

        fn evaluate(&self, x: &DVector<f64>) -> DVector<f64> {
            Rosenbrock.evaluate(x)
        }
        fn cost(&self, r: &DVector<f64>) -> f64 {
            Rosenbrock.cost(r)
        }
        fn linearise(&mut self, x: &DVector<f64>, r: &DVector<f64>) -> Self::Normals {
            Rosenbrock.linearise(x, r)
        }
        fn propose(
            &mut self,
            x: &DVector<f64>,
            normals: &Self::Normals,
            lambda: f64,
        ) -> Option<(DVector<f64>, f64)> {
            Rosenbrock.propose(x, normals, lambda)
        }
        fn tolerance(&self, cost: f64) -> f64 {
            Rosenbrock.tolerance(cost)
        }
        fn shortcut(&mut self, _x: &DVector<f64>, _r: &DVector<f64>) -> Option<DVector<f64>> {
            self.shortcuts += 1;
            (self.shortcuts == 2).then(|| DVector::from_vec(vec![1.0, 1.0]))
        }
        fn took(&mut self, _r: &DVector<f64>, cost: f64, step: Option<&Taken>) -> f64 {
            self.took.push(step.is_some_and(|s| s.shortcut));
            cost
        }
        fn retire(&mut self, _normals: Self::Normals) {
            self.retired += 1;
        }
        fn iterated(&mut self, iteration: &Iteration) {
            self.iterations = iteration.number;
        }
    }

    #[test]
    fn the_hooks_hear_of_every_step_and_a_taken_shortcut_skips_the_linearisation() {
        let mut hooked = Hooked {
            shortcuts: 0,
            took: Vec::new(),
            iterations: 0,
            retired: 0,
        };
        let start = DVector::from_vec(vec![-1.2, 1.0]);
        let minimum = minimise(&mut hooked, start, &LmConfig::default());
        assert_eq!(minimum.termination, Termination::Converged);
        assert!(minimum.cost < 1e-20, "{}", minimum.cost);
        // The start, a damped step, the shortcut to the minimum, then a last
        // linearisation that finds nothing to gain.
        assert_eq!(hooked.took, [false, false, true]);
        assert_eq!(hooked.iterations, minimum.iterations);
        assert_eq!(hooked.retired, minimum.iterations - 1);
    }

    /// A problem no damping makes solvable.
    struct Unsolvable;

    impl Problem for Unsolvable {
        type State = f64;
        type Evaluation = f64;
        type Normals = ();

        fn evaluate(&self, x: &f64) -> f64 {
            *x
        }
        fn cost(&self, r: &f64) -> f64 {
            r * r
        }
        fn linearise(&mut self, _x: &f64, _r: &f64) {}
        fn propose(&mut self, _x: &f64, (): &(), _lambda: f64) -> Option<(f64, f64)> {
            None
        }
        fn tolerance(&self, _cost: f64) -> f64 {
            1e-9
        }
    }

    #[test]
    fn a_system_no_damping_solves_is_singular() {
        let minimum = minimise(&mut Unsolvable, 1.0, &LmConfig::default());
        assert_eq!(minimum.termination, Termination::Singular);
        assert_eq!(minimum.iterations, 1);
        assert_eq!(format!("{}", minimum.termination), "singular");
    }
}
