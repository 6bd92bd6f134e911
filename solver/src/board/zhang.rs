//! Zhang's closed form (Zhang 2000, *A flexible new technique for camera
//! calibration*, IEEE PAMI 22:1330): intrinsics and board poses from the
//! homographies of a planar board, the start of the refinement.
//!
//! A board point `(X, Y, 0)` images at `s m̃ = K [r₁ r₂ t] (X, Y, 1)ᵀ`, so
//! each view's homography `H = [h₁ h₂ h₃] = λ K [r₁ r₂ t]`. With
//! `B = K⁻ᵀ K⁻¹` (symmetric, six values `b`), `r₁ ⟂ r₂` and `|r₁| = |r₂|`
//! give two linear constraints per view:
//!
//! ```text
//! v₁₂ᵀ b = 0,   (v₁₁ − v₂₂)ᵀ b = 0,
//! v_ij = (h_i1 h_j1, h_i1 h_j2 + h_i2 h_j1, h_i2 h_j2,
//!         h_i3 h_j1 + h_i1 h_j3, h_i3 h_j2 + h_i2 h_j3, h_i3 h_j3)
//! ```
//!
//! `b` is the null vector of the stacked `v`s (three views or more), `K`
//! follows from `B` in closed form (Zhang's appendix B), and each view's
//! pose from `K⁻¹ H`, its rotation the nearest orthonormal matrix. With two
//! views, or a degenerate set, the pixels are taken square and unskewed and
//! the principal point at the image's centre, and the focal length alone
//! is solved for. Homographies are fitted by the normalised direct linear
//! transform (Hartley 1997).

use nalgebra::{DMatrix, Matrix3, Point2, Rotation3, Vector3};

use crate::orient::normalisation;

/// The homography taking `from[i]` to `to[i]` (four points or more), by
/// the normalised DLT; `None` for fewer points or a degenerate set.
#[must_use]
pub fn homography(from: &[Point2<f64>], to: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    if from.len() < 4 || from.len() != to.len() {
        return None;
    }
    let (t_from, t_to) = (
        normalisation(from.iter().copied())?,
        normalisation(to.iter().copied())?,
    );
    let mut a = DMatrix::zeros(2 * from.len(), 9);
    for (k, (p, q)) in from.iter().zip(to).enumerate() {
        let p = t_from * p.to_homogeneous();
        let q = t_to * q.to_homogeneous();
        let (x, y, u, v) = (p.x / p.z, p.y / p.z, q.x / q.z, q.y / q.z);
        let rows = [
            [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u],
            [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v],
        ];
        for (r, row) in rows.iter().enumerate() {
            for (c, value) in row.iter().enumerate() {
                a[(2 * k + r, c)] = *value;
            }
        }
    }
    let h = null_vector(&a)?;
    let normalised = Matrix3::from_row_slice(h.as_slice());
    let h = t_to.try_inverse()? * normalised * t_from;
    (h[(2, 2)].abs() > f64::EPSILON).then(|| h / h[(2, 2)])
}

/// The unit vector `x` minimising `|A x|`: the eigenvector of `AᵀA` of the
/// least eigenvalue.
fn null_vector(a: &DMatrix<f64>) -> Option<nalgebra::DVector<f64>> {
    let normal = a.transpose() * a;
    let eigen = normal.symmetric_eigen();
    let (index, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))?;
    Some(eigen.eigenvectors.column(index).into_owned())
}

/// A camera matrix `K` and per view `(R, t)` (board → camera).
#[derive(Clone, Debug, PartialEq)]
pub struct ClosedForm {
    /// `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`, pixels.
    pub camera_matrix: Matrix3<f64>,
    /// Per view, the board's rotation and translation into the camera.
    pub poses: Vec<(Rotation3<f64>, Vector3<f64>)>,
}

fn v(h: &Matrix3<f64>, i: usize, j: usize) -> [f64; 6] {
    let (hi, hj) = (h.column(i), h.column(j));
    [
        hi[0] * hj[0],
        hi[0] * hj[1] + hi[1] * hj[0],
        hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2],
        hi[2] * hj[1] + hi[1] * hj[2],
        hi[2] * hj[2],
    ]
}

/// `K` from `b` (Zhang's appendix B), `None` where `B` is not positive.
fn camera_matrix_of(b: &[f64]) -> Option<Matrix3<f64>> {
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let denominator = b11 * b22 - b12 * b12;
    if denominator.abs() <= f64::EPSILON || b11.abs() <= f64::EPSILON {
        return None;
    }
    let v0 = (b12 * b13 - b11 * b23) / denominator;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let (alpha2, beta2) = (lambda / b11, lambda * b11 / denominator);
    if !(alpha2 > 0.0 && beta2 > 0.0) {
        return None;
    }
    let (alpha, beta) = (alpha2.sqrt(), beta2.sqrt());
    let gamma = -b12 * alpha2 * beta / lambda;
    let u0 = gamma * v0 / beta - b13 * alpha2 / lambda;
    Some(Matrix3::new(alpha, gamma, u0, 0.0, beta, v0, 0.0, 0.0, 1.0))
}

/// The focal length alone, square pixels and the principal point at
/// `centre`: each view's two constraints are linear in `1/f²`.
fn focal_only(homographies: &[Matrix3<f64>], centre: &Point2<f64>) -> Option<Matrix3<f64>> {
    let shift = Matrix3::new(1.0, 0.0, -centre.x, 0.0, 1.0, -centre.y, 0.0, 0.0, 1.0);
    // With K = diag(f, f, 1) after the shift, B = diag(w, w, 1) with
    // w = 1/f²: v·b = w (a) + c, a least-squares fit of w.
    let (mut aa, mut ac) = (0.0, 0.0);
    for h in homographies {
        let h = shift * h;
        for [p, q] in [[v(&h, 0, 1), [0.0; 6]], [v(&h, 0, 0), v(&h, 1, 1)]] {
            let a = (p[0] - q[0]) + (p[2] - q[2]);
            let c = p[5] - q[5];
            aa += a * a;
            ac += a * c;
        }
    }
    let w = -ac / aa;
    (w > 0.0 && w.is_finite()).then(|| {
        let f = 1.0 / w.sqrt();
        Matrix3::new(f, 0.0, centre.x, 0.0, f, centre.y, 0.0, 0.0, 1.0)
    })
}

/// The pose of the board from `H` and `K`.
fn pose_of(h: &Matrix3<f64>, k_inverse: &Matrix3<f64>) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let m = k_inverse * h;
    let scale = 1.0 / m.column(0).norm();
    // The board in front of the camera: t_z > 0.
    let sign = if m[(2, 2)] * scale < 0.0 { -1.0 } else { 1.0 };
    let (r1, r2, t) = (
        m.column(0) * scale * sign,
        m.column(1) * scale * sign,
        m.column(2) * scale * sign,
    );
    let r3 = r1.cross(&r2);
    let approximate = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = approximate.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut r = u * v_t;
    if r.determinant() < 0.0 {
        r = -r;
    }
    Some((Rotation3::from_matrix_unchecked(r), t))
}

/// Zhang's closed form for the views' homographies of an image whose
/// centre is `centre` (see the module documentation).
#[must_use]
pub fn closed_form(homographies: &[Matrix3<f64>], centre: &Point2<f64>) -> Option<ClosedForm> {
    let full = if homographies.len() >= 3 {
        let mut stacked = DMatrix::zeros(2 * homographies.len(), 6);
        for (k, h) in homographies.iter().enumerate() {
            let (v12, v11, v22) = (v(h, 0, 1), v(h, 0, 0), v(h, 1, 1));
            for c in 0..6 {
                stacked[(2 * k, c)] = v12[c];
                stacked[(2 * k + 1, c)] = v11[c] - v22[c];
            }
        }
        null_vector(&stacked).and_then(|b| {
            camera_matrix_of(b.as_slice()).or_else(|| camera_matrix_of((-b).as_slice()))
        })
    } else {
        None
    };
    let camera_matrix = full.or_else(|| focal_only(homographies, centre))?;
    let k_inverse = camera_matrix.try_inverse()?;
    let poses = homographies
        .iter()
        .map(|h| pose_of(h, &k_inverse))
        .collect::<Option<Vec<_>>>()?;
    Some(ClosedForm {
        camera_matrix,
        poses,
    })
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    fn project(
        k: &Matrix3<f64>,
        (r, t): &(Rotation3<f64>, Vector3<f64>),
        p: &Point2<f64>,
    ) -> Point2<f64> {
        let x = k * (r * Vector3::new(p.x, p.y, 0.0) + t);
        Point2::new(x.x / x.z, x.y / x.z)
    }

    fn views() -> Vec<(Rotation3<f64>, Vector3<f64>)> {
        [
            (0.3, -0.2, 0.1),
            (-0.25, 0.35, -0.2),
            (0.1, 0.4, 0.3),
            (-0.4, -0.1, 0.0),
        ]
        .iter()
        .map(|&(a, b, c)| {
            (
                Rotation3::from_euler_angles(a, b, c),
                Vector3::new(-0.1, -0.15, 1.2),
            )
        })
        .collect()
    }

    #[test]
    fn exact_views_give_back_the_camera_and_the_poses() {
        let k = Matrix3::new(1650.0, 0.0, 540.0, 0.0, 1652.0, 955.0, 0.0, 0.0, 1.0);
        let board: Vec<Point2<f64>> = (0..28)
            .map(|i| Point2::new(f64::from(i % 4) * 0.06, f64::from(i / 4) * 0.06))
            .collect();
        let views = views();
        let homographies: Vec<Matrix3<f64>> = views
            .iter()
            .map(|pose| {
                let image: Vec<Point2<f64>> = board.iter().map(|p| project(&k, pose, p)).collect();
                homography(&board, &image).unwrap()
            })
            .collect();
        let found = closed_form(&homographies, &Point2::new(544.0, 960.0)).unwrap();
        assert!(
            (found.camera_matrix - k).abs().max() < 1e-5,
            "{}",
            found.camera_matrix
        );
        for ((r, t), (r_true, t_true)) in found.poses.iter().zip(&views) {
            assert!(
                (r.matrix() - r_true.matrix()).abs().max() < 1e-7 && (t - t_true).norm() < 1e-6
            );
        }
        // Two views: the focal length alone, about the given centre.
        let centred = Matrix3::new(1650.0, 0.0, 544.0, 0.0, 1650.0, 960.0, 0.0, 0.0, 1.0);
        let two: Vec<Matrix3<f64>> = views[..2]
            .iter()
            .map(|pose| {
                homography(
                    &board,
                    &board
                        .iter()
                        .map(|p| project(&centred, pose, p))
                        .collect::<Vec<_>>(),
                )
                .unwrap()
            })
            .collect();
        let found = closed_form(&two, &Point2::new(544.0, 960.0)).unwrap();
        assert!((found.camera_matrix[(0, 0)] - 1650.0).abs() < 1e-6);
        assert!(homography(&board[..3], &board[..3]).is_none());
    }
}
