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
}
