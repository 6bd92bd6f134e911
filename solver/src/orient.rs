//! Initial approximations for the bundle adjustment: relative orientation of
//! a camera pair from the fundamental and essential matrices, and spatial
//! resection of further cameras by the direct linear transform.
//!
//! ## Relative orientation
//!
//! For corresponding image points `a` (first view) and `b` (second view), in
//! pixels, `bᵀ F a = 0`. [`fundamental_eight_point`] solves the linear system
//! after Hartley's normalisation (centroid at the origin, mean distance √2) and
//! forces rank 2. With interior orientations `K₁`, `K₂`, `E = K₂ᵀ F K₁`; its
//! closest essential matrix has two equal singular values and a zero one.
//! [`decompose_essential`] gives the four `(R, t)` with `E ≅ [t]× R` (second
//! camera `x₂ = R x₁ + t`, `|t| = 1`) and keeps the one that puts the most
//! points in front of both cameras.
//!
//! ## Resection
//!
//! [`resect_dlt`] solves `x ≅ P X` for the 3×4 projection matrix from six or
//! more world points (normalised in both spaces), and [`decompose_projection`]
//! splits `P = K [R | −R C]` by an RQ decomposition into principal distance,
//! principal point, rotation and centre.
//!
//! ## When it fails
//!
//! The eight-point method needs points off any single plane (a bar moved in one
//! plane gives a homography, not a fundamental matrix) and a baseline; the
//! resection needs six points off any plane. Callers test the results: each
//! function returns `None` where its linear system is degenerate.

use nalgebra::{
    DMatrix, Matrix3, Matrix3x4, Point2, Point3, Rotation3, SMatrix, SymmetricEigen, Vector3,
    Vector4,
};

/// Hartley's normalisation of image points: `T` with the points' centroid at
/// the origin and their mean distance √2.
pub(crate) fn normalisation(
    points: impl Iterator<Item = Point2<f64>> + Clone,
) -> Option<Matrix3<f64>> {
    let count = points.clone().count() as f64;
    if count < 1.0 {
        return None;
    }
    let centroid = points
        .clone()
        .fold(Vector3::zeros(), |s, p| s + Vector3::new(p.x, p.y, 0.0))
        / count;
    let mean_distance = points
        .map(|p| ((p.x - centroid.x).powi(2) + (p.y - centroid.y).powi(2)).sqrt())
        .sum::<f64>()
        / count;
    if mean_distance <= f64::EPSILON {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_distance;
    Some(Matrix3::new(
        s,
        0.0,
        -s * centroid.x,
        0.0,
        s,
        -s * centroid.y,
        0.0,
        0.0,
        1.0,
    ))
}

fn apply(t: &Matrix3<f64>, p: &Point2<f64>) -> Vector3<f64> {
    t * Vector3::new(p.x, p.y, 1.0)
}

/// The eigenvector of the smallest eigenvalue of a symmetric matrix.
fn smallest_eigenvector<const N: usize>(m: SMatrix<f64, N, N>) -> SMatrix<f64, N, 1> {
    let eigen = SymmetricEigen::new(DMatrix::from_column_slice(N, N, m.as_slice()));
    let smallest = eigen.eigenvalues.argmin().0;
    SMatrix::<f64, N, 1>::from_iterator(eigen.eigenvectors.column(smallest).iter().copied())
}

/// The 3 × 3 matrix `M` (row-major, up to scale) that minimises
/// `Σ |row · vec(M)|²` over the rows `rows(a, b)` of the Hartley-normalised
/// pairs, with the normalisations `(T_a, T_b)`.
fn normalised_null_matrix<const R: usize>(
    pairs: &[(Point2<f64>, Point2<f64>)],
    rows: impl Fn(&Vector3<f64>, &Vector3<f64>) -> [[f64; 9]; R],
) -> Option<(Matrix3<f64>, Matrix3<f64>, Matrix3<f64>)> {
    let ta = normalisation(pairs.iter().map(|p| p.0))?;
    let tb = normalisation(pairs.iter().map(|p| p.1))?;
    let mut normal = SMatrix::<f64, 9, 9>::zeros();
    for (a, b) in pairs {
        for row in rows(&apply(&ta, a), &apply(&tb, b)) {
            let row = SMatrix::<f64, 9, 1>::from_column_slice(&row);
            normal += row * row.transpose();
        }
    }
    let m = smallest_eigenvector(normal);
    Some((
        Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]),
        ta,
        tb,
    ))
}

/// The fundamental matrix of eight or more correspondences `(a, b)` (pixels,
/// `bᵀ F a = 0`), rank 2, `|F| = 1`; `None` when there are fewer than eight or
/// they are degenerate.
#[must_use]
pub fn fundamental_eight_point(pairs: &[(Point2<f64>, Point2<f64>)]) -> Option<Matrix3<f64>> {
    if pairs.len() < 8 {
        return None;
    }
    let (f, ta, tb) = normalised_null_matrix(pairs, |a, b| {
        [[
            b.x * a.x,
            b.x * a.y,
            b.x,
            b.y * a.x,
            b.y * a.y,
            b.y,
            a.x,
            a.y,
            1.0,
        ]]
    })?;
    let mut svd = f.svd(true, true);
    svd.singular_values[2] = 0.0;
    let f = svd.recompose().ok()?;
    let f = tb.transpose() * f * ta;
    let norm = f.norm();
    (norm > 0.0 && norm.is_finite()).then(|| f / norm)
}

/// Sampson's first-order distance of a correspondence to `F`, pixels
/// squared.
#[must_use]
pub fn sampson_px2(f: &Matrix3<f64>, a: &Point2<f64>, b: &Point2<f64>) -> f64 {
    let (xa, xb) = (Vector3::new(a.x, a.y, 1.0), Vector3::new(b.x, b.y, 1.0));
    let fa = f * xa;
    let ftb = f.transpose() * xb;
    let numerator = xb.dot(&fa);
    let denominator = fa.x * fa.x + fa.y * fa.y + ftb.x * ftb.x + ftb.y * ftb.y;
    if denominator <= 0.0 {
        return f64::INFINITY;
    }
    numerator * numerator / denominator
}

/// The intrinsic matrix of a pinhole with principal distance `c` and
/// principal point `(u0, v0)`, pixels.
#[must_use]
pub fn intrinsic_matrix(c: f64, principal_point: &Point2<f64>) -> Matrix3<f64> {
    Matrix3::new(
        c,
        0.0,
        principal_point.x,
        0.0,
        c,
        principal_point.y,
        0.0,
        0.0,
        1.0,
    )
}

/// The closest essential matrix to `K_bᵀ F K_a`.
#[must_use]
pub fn essential_from_fundamental(
    f: &Matrix3<f64>,
    k_a: &Matrix3<f64>,
    k_b: &Matrix3<f64>,
) -> Matrix3<f64> {
    let e = k_b.transpose() * f * k_a;
    let mut svd = e.svd(true, true);
    let mean = f64::midpoint(svd.singular_values[0], svd.singular_values[1]);
    svd.singular_values = Vector3::new(mean, mean, 0.0);
    svd.recompose().unwrap_or(e)
}

/// Triangulates one correspondence in normalised coordinates for cameras
/// `[I | 0]` and `[R | t]` (linear: the four rows `x p₃ᵀ − p₁ᵀ`, … of the
/// DLT solved for the inhomogeneous point by its 3 × 3 normal equations); the
/// point in the first camera's frame, `None` for parallel rays.
#[must_use]
pub fn triangulate_normalised(
    rotation: &Rotation3<f64>,
    translation: &Vector3<f64>,
    a: &Point2<f64>,
    b: &Point2<f64>,
) -> Option<Point3<f64>> {
    let r = rotation.matrix();
    // Rows (n, d) of n · X = d.
    let rows = [
        (Vector3::new(-1.0, 0.0, a.x), 0.0),
        (Vector3::new(0.0, -1.0, a.y), 0.0),
        (
            r.row(2).transpose() * b.x - r.row(0).transpose(),
            translation.x - b.x * translation.z,
        ),
        (
            r.row(2).transpose() * b.y - r.row(1).transpose(),
            translation.y - b.y * translation.z,
        ),
    ];
    let mut normal = Matrix3::zeros();
    let mut right = Vector3::zeros();
    for (n, d) in &rows {
        normal += n * n.transpose();
        right += n * *d;
    }
    let point = normal.cholesky()?.solve(&right);
    point
        .iter()
        .all(|v| v.is_finite())
        .then(|| Point3::from(point))
}

/// The relative orientation `(R, t)` (`x₂ = R x₁ + t`, `|t| = 1`) of an
/// essential matrix that puts the most of `pairs` (normalised coordinates)
/// in front of both cameras, with that count.
#[must_use]
pub fn decompose_essential(
    e: &Matrix3<f64>,
    pairs: &[(Point2<f64>, Point2<f64>)],
) -> Option<(Rotation3<f64>, Vector3<f64>, usize)> {
    let svd = e.svd(true, true);
    let (mut u, mut v_t) = (svd.u?, svd.v_t?);
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v_t.determinant() < 0.0 {
        v_t = -v_t;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let t = u.column(2).into_owned();
    let candidates = [
        (u * w * v_t, t),
        (u * w * v_t, -t),
        (u * w.transpose() * v_t, t),
        (u * w.transpose() * v_t, -t),
    ];
    candidates
        .into_iter()
        .map(|(r, t)| {
            let rotation = Rotation3::from_matrix_unchecked(r);
            let in_front = pairs
                .iter()
                .filter(|(a, b)| {
                    triangulate_normalised(&rotation, &t, a, b).is_some_and(|p| {
                        let second = rotation * p.coords + t;
                        p.z > 0.0 && second.z > 0.0
                    })
                })
                .count();
            (rotation, t, in_front)
        })
        .max_by_key(|(_, _, in_front)| *in_front)
}

/// The homography `b ≅ H a` of four or more pairs (normalised DLT); `None`
/// when degenerate.
#[must_use]
pub fn homography_dlt(pairs: &[(Point2<f64>, Point2<f64>)]) -> Option<Matrix3<f64>> {
    if pairs.len() < 4 {
        return None;
    }
    let (h, ta, tb) = normalised_null_matrix(pairs, |a, b| {
        [
            [0.0, 0.0, 0.0, -a.x, -a.y, -1.0, b.y * a.x, b.y * a.y, b.y],
            [a.x, a.y, 1.0, 0.0, 0.0, 0.0, -b.x * a.x, -b.x * a.y, -b.x],
        ]
    })?;
    Some(tb.try_inverse()? * h * ta)
}

/// The projection matrix `x ≅ P X` of six or more correspondences of world
/// points and image points (pixels); `None` when degenerate.
#[must_use]
pub fn resect_dlt(points: &[(Point3<f64>, Point2<f64>)]) -> Option<Matrix3x4<f64>> {
    if points.len() < 6 {
        return None;
    }
    let t_image = normalisation(points.iter().map(|p| p.1))?;
    let count = points.len() as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |s, p| s + p.0.coords) / count;
    let mean_distance = points
        .iter()
        .map(|p| (p.0.coords - centroid).norm())
        .sum::<f64>()
        / count;
    if mean_distance <= f64::EPSILON {
        return None;
    }
    let s = 3_f64.sqrt() / mean_distance;
    let mut t_world = nalgebra::Matrix4::identity() * s;
    t_world[(3, 3)] = 1.0;
    t_world
        .fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&(-s * centroid));
    let mut normal = SMatrix::<f64, 12, 12>::zeros();
    for (world, image) in points {
        let x = t_world * Vector4::new(world.x, world.y, world.z, 1.0);
        let u = apply(&t_image, image);
        let (u, v) = (u.x / u.z, u.y / u.z);
        let row_u = SMatrix::<f64, 12, 1>::from_column_slice(&[
            x.x,
            x.y,
            x.z,
            x.w,
            0.0,
            0.0,
            0.0,
            0.0,
            -u * x.x,
            -u * x.y,
            -u * x.z,
            -u * x.w,
        ]);
        let row_v = SMatrix::<f64, 12, 1>::from_column_slice(&[
            0.0,
            0.0,
            0.0,
            0.0,
            x.x,
            x.y,
            x.z,
            x.w,
            -v * x.x,
            -v * x.y,
            -v * x.z,
            -v * x.w,
        ]);
        normal += row_u * row_u.transpose() + row_v * row_v.transpose();
    }
    let p = smallest_eigenvector(normal);
    let p = Matrix3x4::new(
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11],
    );
    let p = t_image.try_inverse()? * p * t_world;
    let norm = p.norm();
    (norm > 0.0 && norm.is_finite()).then(|| p / norm)
}

/// A projection matrix split into interior and exterior orientation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecomposedProjection {
    /// Principal distance, pixels (mean of the two axes' scales).
    pub principal_distance_px: f64,
    /// Principal point, pixels.
    pub principal_point_px: Point2<f64>,
    /// Camera from world rotation (rows: the camera axes in the world).
    pub camera_from_world: Rotation3<f64>,
    /// Projection centre, world frame.
    pub centre_in_world: Point3<f64>,
}

/// `P = K [R | −R C]` by RQ decomposition, with `K`'s diagonal positive and
/// `det R = 1`; `None` when `P`'s left 3×3 block is singular.
#[must_use]
pub fn decompose_projection(p: &Matrix3x4<f64>) -> Option<DecomposedProjection> {
    let mut m = p.fixed_view::<3, 3>(0, 0).into_owned();
    let mut p = *p;
    if m.determinant() < 0.0 {
        m = -m;
        p = -p;
    }
    let centre = -m.try_inverse()? * p.column(3);
    // RQ of M through QR of the row-reversed transpose.
    let reverse = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (reverse * m).transpose().qr();
    let (q, r) = (qr.q(), qr.r());
    let mut k = reverse * r.transpose() * reverse;
    let mut rotation = reverse * q.transpose();
    // Make K's diagonal positive.
    let signs = Matrix3::from_diagonal(&Vector3::new(
        k[(0, 0)].signum(),
        k[(1, 1)].signum(),
        k[(2, 2)].signum(),
    ));
    k *= signs;
    rotation = signs * rotation;
    if rotation.determinant() < 0.0 {
        return None;
    }
    let k = k / k[(2, 2)];
    Some(DecomposedProjection {
        principal_distance_px: f64::midpoint(k[(0, 0)], k[(1, 1)]),
        principal_point_px: Point2::new(k[(0, 2)], k[(1, 2)]),
        camera_from_world: Rotation3::from_matrix(&rotation),
        centre_in_world: Point3::from(centre),
    })
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::synth::{SynthConfig, SyntheticScene};

    fn scene_points() -> (SyntheticScene, Vec<Point3<f64>>) {
        let scene = SyntheticScene::new(SynthConfig::default());
        let points = (0..40).flat_map(|k| scene.bar_at(k * 7)).collect();
        (scene, points)
    }

    #[test]
    fn the_fundamental_matrix_holds_for_every_correspondence() {
        let (scene, points) = scene_points();
        let (a, b) = (&scene.cameras()[0], &scene.cameras()[1]);
        let pairs: Vec<_> = points
            .iter()
            .filter_map(|p| Some((a.project(p)?, b.project(p)?)))
            .collect();
        let f = fundamental_eight_point(&pairs).expect("F");
        for (x, y) in &pairs {
            assert!(sampson_px2(&f, x, y) < 1e-12);
        }
        assert!(fundamental_eight_point(&pairs[..7]).is_none());
    }

    #[test]
    fn the_essential_matrix_gives_the_relative_orientation() {
        let (scene, points) = scene_points();
        let (a, b) = (&scene.cameras()[0], &scene.cameras()[2]);
        let pairs: Vec<_> = points
            .iter()
            .filter_map(|p| Some((a.project(p)?, b.project(p)?)))
            .collect();
        let f = fundamental_eight_point(&pairs).expect("F");
        let ka = intrinsic_matrix(
            a.interior.principal_distance_px,
            &a.interior.principal_point_px,
        );
        let kb = intrinsic_matrix(
            b.interior.principal_distance_px,
            &b.interior.principal_point_px,
        );
        let e = essential_from_fundamental(&f, &ka, &kb);
        let (ka_inv, kb_inv) = (ka.try_inverse().expect("K"), kb.try_inverse().expect("K"));
        let normalised: Vec<_> = pairs
            .iter()
            .map(|(x, y)| {
                let (x, y) = (
                    ka_inv * Vector3::new(x.x, x.y, 1.0),
                    kb_inv * Vector3::new(y.x, y.y, 1.0),
                );
                (
                    Point2::new(x.x / x.z, x.y / x.z),
                    Point2::new(y.x / y.z, y.y / y.z),
                )
            })
            .collect();
        let (rotation, t, in_front) = decompose_essential(&e, &normalised).expect("R, t");
        assert_eq!(in_front, pairs.len());
        // Truth: x_b = R_bᵀ (R_a x_a + t_a − t_b).
        let (pa, pb) = (a.world_from_camera.0, b.world_from_camera.0);
        let true_rotation = pb.rotation.inverse() * pa.rotation;
        let true_t = (pb.rotation.inverse() * (pa.translation.vector - pb.translation.vector))
            .try_normalize(1e-12)
            .expect("baseline");
        let difference = (rotation.matrix() - true_rotation.to_rotation_matrix().matrix()).norm();
        assert!(difference < 1e-9, "{difference}");
        assert!((t - true_t).norm() < 1e-9, "{t} vs {true_t}");
    }

    #[test]
    fn a_plane_maps_through_its_homography() {
        let (scene, points) = scene_points();
        let (a, b) = (&scene.cameras()[0], &scene.cameras()[1]);
        let pairs: Vec<_> = points
            .iter()
            .map(|p| Point3::new(p.x, 0.2, p.z))
            .filter_map(|p| Some((a.project(&p)?, b.project(&p)?)))
            .collect();
        let h = homography_dlt(&pairs).expect("H");
        for (x, y) in &pairs {
            let mapped = h * Vector3::new(x.x, x.y, 1.0);
            let mapped = Point2::new(mapped.x / mapped.z, mapped.y / mapped.z);
            assert!((mapped - y).norm() < 1e-6, "{mapped} vs {y}");
        }
        assert!(homography_dlt(&pairs[..3]).is_none());
    }

    #[test]
    fn resection_recovers_the_camera() {
        let (scene, points) = scene_points();
        let camera = &scene.cameras()[1];
        let observed: Vec<_> = points
            .iter()
            .filter_map(|p| Some((*p, camera.project(p)?)))
            .collect();
        let p = resect_dlt(&observed).expect("P");
        let found = decompose_projection(&p).expect("KRC");
        assert!((found.principal_distance_px - camera.interior.principal_distance_px).abs() < 1e-6);
        assert!((found.principal_point_px - camera.interior.principal_point_px).norm() < 1e-6);
        assert!((found.centre_in_world - camera.world_from_camera.centre_in_world()).norm() < 1e-9);
        let true_rotation = camera
            .world_from_camera
            .0
            .rotation
            .inverse()
            .to_rotation_matrix();
        let difference = (found.camera_from_world.matrix() - true_rotation.matrix()).norm();
        assert!(difference < 1e-9, "{difference}");
    }
}
