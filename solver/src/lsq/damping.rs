//! Levenberg–Marquardt damping, one schedule for the bundle adjustment and
//! the body fit: a step is taken when it lowers the cost (then `λ` shrinks by
//! 3, down to 10⁻¹²), refused otherwise (then `λ` grows by 4); the
//! iteration has converged when the cost fell by less than a fraction.

use nalgebra::DMatrix;

/// The damping `λ` of the normal equations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Damping {
    /// Its current value.
    pub lambda: f64,
}

/// What became of a candidate step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Verdict {
    /// Taken; `converged` when the cost fell by less than the tolerance.
    Accepted {
        /// The relative decrease was below the tolerance.
        converged: bool,
    },
    /// Refused: the cost did not fall (or is not finite).
    Rejected,
}

impl Damping {
    /// Starting at `lambda`.
    pub(crate) fn new(lambda: f64) -> Self {
        Self { lambda }
    }

    /// Judges a step from `cost` to `candidate` and adapts `λ`.
    pub(crate) fn judge(&mut self, cost: f64, candidate: f64, tolerance: f64) -> Verdict {
        if candidate.is_finite() && candidate < cost {
            let relative = (cost - candidate) / cost.max(f64::MIN_POSITIVE);
            self.lambda = (self.lambda / 3.0).max(1e-12);
            Verdict::Accepted {
                converged: relative < tolerance,
            }
        } else {
            self.lambda *= 4.0;
            Verdict::Rejected
        }
    }

    /// `m` with `λ · max(m_ii, 10⁻⁹)` added to its diagonal (Marquardt).
    pub(crate) fn damped(self, m: &DMatrix<f64>) -> DMatrix<f64> {
        let mut m = m.clone();
        for i in 0..m.nrows().min(m.ncols()) {
            m[(i, i)] += self.lambda * m[(i, i)].max(1e-9);
        }
        m
    }
}

/// The relative decreases of the accepted steps, for a convergence test on
/// what is left to gain rather than on the last gain alone.
///
/// Near the minimum the relative decreases `r_k` of Gauss–Newton shrink
/// at least geometrically. With the contraction `q = r_k / r_{k−1}` seen
/// in the last two, what all further steps can still gain is bounded by
/// `r_k q / (1 − q)` (the geometric series). When that is below the
/// tolerance, the next step would gain less than the tolerance: the
/// iteration has converged without paying a linearisation to learn it.
/// The bound is trusted only for a clear contraction (`q ≤`
/// [`TRUSTED_CONTRACTION`]); otherwise the test is the last gain alone.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Decreases {
    last: Option<f64>,
}

/// The largest contraction of successive decreases for which
/// [`Decreases`] extrapolates.
pub(crate) const TRUSTED_CONTRACTION: f64 = 0.1;

impl Decreases {
    /// Records an accepted step's relative decrease; `true` when what is
    /// left to gain, extrapolated, is below `tolerance`.
    pub(crate) fn rest_below(&mut self, relative: f64, tolerance: f64) -> bool {
        let previous = self.last.replace(relative);
        let Some(previous) = previous.filter(|&p| p > 0.0) else {
            return false;
        };
        let contraction = relative / previous;
        contraction <= TRUSTED_CONTRACTION
            && relative * contraction / (1.0 - contraction) < tolerance
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn steps_that_lower_the_cost_are_taken_and_shrink_the_damping() {
        let mut damping = Damping::new(1e-3);
        assert_eq!(
            damping.judge(10.0, 5.0, 1e-6),
            Verdict::Accepted { converged: false }
        );
        assert!((damping.lambda - 1e-3 / 3.0).abs() < 1e-18);
        assert_eq!(
            damping.judge(5.0, 5.0 - 1e-9, 1e-6),
            Verdict::Accepted { converged: true }
        );
        let before = damping.lambda;
        assert_eq!(damping.judge(5.0, 6.0, 1e-6), Verdict::Rejected);
        assert_eq!(damping.judge(5.0, f64::NAN, 1e-6), Verdict::Rejected);
        assert!((damping.lambda - before * 16.0).abs() < 1e-18);
        let m = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 0.0]);
        let d = Damping::new(0.5).damped(&m);
        assert_eq!((d[(0, 0)], d[(0, 1)], d[(1, 1)]), (3.0, 1.0, 0.5e-9));
    }

    #[test]
    fn the_rest_is_extrapolated_only_from_a_clear_contraction() {
        // Quadratic convergence: 1e-2, 1e-4 (q 0.01: the rest ≈ 1e-6).
        let mut decreases = Decreases::default();
        assert!(
            !decreases.rest_below(1e-2, 1e-5),
            "no contraction known yet"
        );
        assert!(decreases.rest_below(1e-4, 1e-5));
        assert!(!Decreases { last: Some(1e-2) }.rest_below(1e-4, 1e-7));
        // A slow contraction (q 0.5) is not extrapolated, however small.
        let mut slow = Decreases { last: Some(2e-6) };
        assert!(!slow.rest_below(1e-6, 1.0));
        // A growing decrease is no contraction.
        assert!(!Decreases { last: Some(1e-6) }.rest_below(1e-3, 1.0));
    }
}
