//! Checking analytic Jacobians against central differences, for tests.
//!
//! `∂f_i/∂x_j ≈ (f_i(x + h e_j) − f_i(x − h e_j)) / 2h`, with an error of
//! order `h² f‴` from the expansion and `ε |f| / h` from rounding; a step of
//! `h = 10⁻⁶ · max(1, |x_j|)` balances the two for functions of order one.
//! [`compare`] reports the worst entry relative to the Jacobian's scale,
//! so one tolerance serves residuals of any size.

use nalgebra::{DMatrix, DVector};

/// The Jacobian of `f` at `x` by central differences (rows: outputs,
/// columns: inputs).
pub fn central_differences(
    f: &mut dyn FnMut(&DVector<f64>) -> DVector<f64>,
    x: &DVector<f64>,
) -> DMatrix<f64> {
    let outputs = f(x).len();
    let mut jacobian = DMatrix::zeros(outputs, x.len());
    let mut shifted = x.clone();
    for j in 0..x.len() {
        let h = 1e-6 * x[j].abs().max(1.0);
        shifted[j] = x[j] + h;
        let plus = f(&shifted);
        shifted[j] = x[j] - h;
        let minus = f(&shifted);
        shifted[j] = x[j];
        for i in 0..outputs.min(plus.len()).min(minus.len()) {
            jacobian[(i, j)] = (plus[i] - minus[i]) / (2.0 * h);
        }
    }
    jacobian
}

/// The worst disagreement between an analytic Jacobian and a numerical one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disagreement {
    /// Its row (output).
    pub row: usize,
    /// Its column (input).
    pub column: usize,
    /// `|analytic − numerical|` over `max(1, the largest |entry|)`.
    pub relative: f64,
}

/// The entry where `analytic` and `numerical` disagree most; `None` for
/// Jacobians of different shapes.
#[must_use]
pub fn compare(analytic: &DMatrix<f64>, numerical: &DMatrix<f64>) -> Option<Disagreement> {
    if analytic.shape() != numerical.shape() {
        return None;
    }
    let scale = numerical.amax().max(analytic.amax()).max(1.0);
    let mut worst = Disagreement {
        row: 0,
        column: 0,
        relative: 0.0,
    };
    for j in 0..analytic.ncols() {
        for i in 0..analytic.nrows() {
            let relative = (analytic[(i, j)] - numerical[(i, j)]).abs() / scale;
            // A NaN anywhere is the worst disagreement there is.
            if relative.is_nan() || relative > worst.relative {
                worst = Disagreement {
                    row: i,
                    column: j,
                    relative: if relative.is_nan() {
                        f64::INFINITY
                    } else {
                        relative
                    },
                };
            }
        }
    }
    Some(worst)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    fn f(x: &DVector<f64>) -> DVector<f64> {
        DVector::from_vec(vec![x[0] * x[1], x[0].sin() + 3.0 * x[1] * x[1]])
    }

    fn analytic(x: &DVector<f64>) -> DMatrix<f64> {
        DMatrix::from_row_slice(2, 2, &[x[1], x[0], x[0].cos(), 6.0 * x[1]])
    }

    #[test]
    fn a_right_jacobian_agrees_and_a_wrong_one_is_found() {
        let x = DVector::from_vec(vec![0.7, -1.3]);
        let numerical = central_differences(&mut f, &x);
        let right = compare(&analytic(&x), &numerical).unwrap_or_else(|| panic!());
        assert!(right.relative < 1e-8, "{right:?}");
        let mut wrong = analytic(&x);
        wrong[(1, 0)] += 0.01;
        let found = compare(&wrong, &numerical).unwrap_or_else(|| panic!());
        assert_eq!((found.row, found.column), (1, 0));
        assert!(found.relative > 1e-3);
        assert!(compare(&wrong, &DMatrix::zeros(3, 2)).is_none());
        wrong[(0, 1)] = f64::NAN;
        let nan = compare(&wrong, &numerical).unwrap_or_else(|| panic!());
        assert_eq!((nan.row, nan.column, nan.relative), (0, 1, f64::INFINITY));
    }
}
