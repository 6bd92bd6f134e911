//! Camera model: collinearity with interior orientation, Brown distortion,
//! affinity and shear, and exterior orientation.
//!
//! ## Frames and conventions
//!
//! - **World frame**: right-handed, metres, `z` up; the ground is `z = 0`.
//! - **Camera frame**: origin at the projection centre, `x` right, `y` down,
//!   `z` along the viewing direction (in front of the camera `z > 0`).
//! - **Image coordinates**: pixels, `u` right and `v` down, `(0, 0)` at the
//!   centre of the top-left pixel (pixel `(j, i)` covers `[j − ½, j + ½) ×
//!   [i − ½, i + ½)`). OpenPTV puts `(0, 0)` at the top-left *corner*; its
//!   coordinates are ours plus ½.
//! - `world_from_camera = (R, t)` maps camera-frame coordinates into the world:
//!   `point_in_world = R · point_in_camera + t`; `t` is the projection centre
//!   in the world and the columns of `R` are the camera axes in the world.
//!
//! ## Projection
//!
//! For a point in the camera frame `P_c = (X, Y, Z)`:
//!
//! ```text
//! x = X / Z,  y = Y / Z,  r² = x² + y²                       (ideal, normalised)
//! ρ = 1 + k₁ r² + k₂ r⁴ + k₃ r⁶                                 (radial, Brown)
//! x_d = x ρ + 2 p₁ x y + p₂ (r² + 2 x²)                         (decentring, Brown)
//! y_d = y ρ + p₁ (r² + 2 y²) + 2 p₂ x y
//! u = u₀ + c · ((1 + b₁) x_d + b₂ y_d)                          (affinity b₁, shear b₂)
//! v = v₀ + c · y_d
//! ```
//!
//! with principal distance `c` and principal point `(u₀, v₀)` in pixels; the
//! distortion coefficients are dimensionless (normalised coordinates), so they
//! are `OpenCV`'s `(k1, k2, p1, p2, k3)` with `fx = c (1 + b₁)`, `fy = c`,
//! `skew = c b₂`.
//!
//! ## Jacobians
//!
//! [`Camera::project_with_jacobians`] returns, besides `(u, v)`:
//!
//! - `∂(u, v)/∂point_in_world` (2×3) `= J_c · Rᵀ`, with `J_c = ∂(u, v)/∂P_c`;
//! - `∂(u, v)/∂pose` (2×6) for the perturbation `R ← R · exp([δθ]×)`,
//!   `t ← t + δt` (rotation increment in the camera frame, then translation in
//!   the world): `P_c ← P_c + [P_c]× δθ − Rᵀ δt`, so the blocks are
//!   `J_c · [P_c]×` and `−J_c · Rᵀ`;
//! - `∂(u, v)/∂interior` (2×10) in the order of [`INTERIOR_PARAMETERS`].
//!
//! Each is tested against central differences.

use nalgebra::{Isometry3, Matrix2, Matrix2x3, Matrix3, Translation3, UnitQuaternion, Vector3};
pub use nalgebra::{Point2, Point3};

/// Names of the interior parameters, in the order of the interior Jacobian.
pub const INTERIOR_PARAMETERS: [&str; 10] =
    ["c", "u0", "v0", "k1", "k2", "k3", "p1", "p2", "b1", "b2"];

/// The rigid transform that maps camera-frame coordinates into the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldFromCamera(pub Isometry3<f64>);

impl WorldFromCamera {
    /// A camera at `eye_in_world` looking at `target_in_world`, with image `v`
    /// pointing as close to world `−z` (down) as the viewing direction allows.
    ///
    /// Returns `None` when eye and target coincide or the camera looks straight
    /// up or down (the image axes are then undefined).
    #[must_use]
    pub fn look_at(eye_in_world: Point3<f64>, target_in_world: Point3<f64>) -> Option<Self> {
        let up_in_world = Vector3::z();
        let z_axis = (target_in_world - eye_in_world).try_normalize(f64::EPSILON)?;
        let x_axis = z_axis.cross(&up_in_world).try_normalize(1e-9)?;
        let y_axis = z_axis.cross(&x_axis);
        let rotation = nalgebra::Rotation3::from_basis_unchecked(&[x_axis, y_axis, z_axis]);
        Some(Self(Isometry3::from_parts(
            Translation3::from(eye_in_world.coords),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )))
    }

    /// The projection centre in the world frame, metres.
    #[must_use]
    pub fn centre_in_world(&self) -> Point3<f64> {
        Point3::from(self.0.translation.vector)
    }
}

/// Brown's lens distortion, coefficients of normalised image coordinates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Distortion {
    /// Radial, r² term.
    pub k1: f64,
    /// Radial, r⁴ term.
    pub k2: f64,
    /// Radial, r⁶ term.
    pub k3: f64,
    /// Decentring (tangential), first coefficient.
    pub p1: f64,
    /// Decentring (tangential), second coefficient.
    pub p2: f64,
}

impl Distortion {
    /// No distortion.
    pub const NONE: Self = Self {
        k1: 0.0,
        k2: 0.0,
        k3: 0.0,
        p1: 0.0,
        p2: 0.0,
    };

    /// Distorts ideal normalised coordinates.
    #[must_use]
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// `∂(x_d, y_d)/∂(x, y)`.
    #[must_use]
    pub fn jacobian(&self, x: f64, y: f64) -> Matrix2<f64> {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // dρ/d(r²)
        let radial_slope = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let cross = 2.0 * x * y * radial_slope + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
        Matrix2::new(
            radial + 2.0 * x * x * radial_slope + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
            cross,
            cross,
            radial + 2.0 * y * y * radial_slope + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
        )
    }

    /// Inverts [`Self::apply`] by Newton's method; `None` when it does not
    /// converge (far outside the calibrated field, where the model folds).
    #[must_use]
    pub fn remove(&self, x_d: f64, y_d: f64) -> Option<(f64, f64)> {
        /// Converged when the distorted point is this close, normalised units
        /// (≈ 10⁻⁹ px for c = 1000 px).
        const TOLERANCE: f64 = 1e-12;
        const MAX_ITERATIONS: usize = 20;
        let (mut x, mut y) = (x_d, y_d);
        for _ in 0..MAX_ITERATIONS {
            let (xe, ye) = self.apply(x, y);
            let (rx, ry) = (xe - x_d, ye - y_d);
            if rx.abs().max(ry.abs()) < TOLERANCE {
                return Some((x, y));
            }
            let step = self.jacobian(x, y).try_inverse()? * nalgebra::Vector2::new(rx, ry);
            x -= step.x;
            y -= step.y;
            if !(x.is_finite() && y.is_finite()) {
                return None;
            }
        }
        let (xe, ye) = self.apply(x, y);
        ((xe - x_d).abs().max((ye - y_d).abs()) < 1e-9).then_some((x, y))
    }
}

/// Interior orientation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interior {
    /// Principal distance `c`, pixels.
    pub principal_distance_px: f64,
    /// Principal point `(u₀, v₀)`, pixels.
    pub principal_point_px: Point2<f64>,
    /// Lens distortion.
    pub distortion: Distortion,
    /// Affinity `b₁`: the `u` scale is `c (1 + b₁)`, dimensionless.
    pub affinity: f64,
    /// Shear `b₂`, dimensionless.
    pub shear: f64,
}

impl Interior {
    /// A distortion-free camera with square pixels.
    #[must_use]
    pub fn pinhole(principal_distance_px: f64, principal_point_px: Point2<f64>) -> Self {
        Self {
            principal_distance_px,
            principal_point_px,
            distortion: Distortion::NONE,
            affinity: 0.0,
            shear: 0.0,
        }
    }

    /// The parameters in the order of [`INTERIOR_PARAMETERS`].
    #[must_use]
    pub fn to_array(&self) -> [f64; 10] {
        let d = &self.distortion;
        [
            self.principal_distance_px,
            self.principal_point_px.x,
            self.principal_point_px.y,
            d.k1,
            d.k2,
            d.k3,
            d.p1,
            d.p2,
            self.affinity,
            self.shear,
        ]
    }

    /// The inverse of [`Self::to_array`].
    #[must_use]
    pub fn from_array(values: [f64; 10]) -> Self {
        let [c, u0, v0, k1, k2, k3, p1, p2, b1, b2] = values;
        Self {
            principal_distance_px: c,
            principal_point_px: Point2::new(u0, v0),
            distortion: Distortion { k1, k2, k3, p1, p2 },
            affinity: b1,
            shear: b2,
        }
    }

    /// Image coordinates of distorted normalised coordinates.
    fn image_from_distorted(&self, x_d: f64, y_d: f64) -> Point2<f64> {
        let c = self.principal_distance_px;
        Point2::new(
            self.principal_point_px.x + c * ((1.0 + self.affinity) * x_d + self.shear * y_d),
            self.principal_point_px.y + c * y_d,
        )
    }

    /// Ideal (undistorted) normalised coordinates `(X/Z, Y/Z)` of an image
    /// point: the affine part and the distortion removed; `None` where the
    /// distortion cannot be inverted.
    #[must_use]
    pub fn normalised_from_image(&self, uv: &Point2<f64>) -> Option<Point2<f64>> {
        let (x_d, y_d) = self.distorted_from_image(uv);
        let (x, y) = self.distortion.remove(x_d, y_d)?;
        Some(Point2::new(x, y))
    }

    /// Distorted normalised coordinates of an image point (inverse of the
    /// affine part).
    fn distorted_from_image(&self, uv: &Point2<f64>) -> (f64, f64) {
        let c = self.principal_distance_px;
        let y_d = (uv.y - self.principal_point_px.y) / c;
        let x_d =
            ((uv.x - self.principal_point_px.x) / c - self.shear * y_d) / (1.0 + self.affinity);
        (x_d, y_d)
    }
}

/// The result of [`Camera::project_with_jacobians`].
#[derive(Clone, Copy, Debug)]
pub struct Projection {
    /// Image coordinates, pixels.
    pub uv_px: Point2<f64>,
    /// `∂(u, v)/∂point_in_world`, px/m.
    pub d_point: Matrix2x3<f64>,
    /// `∂(u, v)/∂(δθ, δt)`: px/rad for the rotation increment (camera frame),
    /// px/m for the translation (world frame).
    pub d_pose: nalgebra::SMatrix<f64, 2, 6>,
    /// `∂(u, v)/∂interior`, in the order of [`INTERIOR_PARAMETERS`].
    pub d_interior: nalgebra::SMatrix<f64, 2, 10>,
}

/// A camera's projection with its rotation as a matrix
/// ([`Camera::projector`]): the bundle adjustment projects thousands of
/// points per camera and iteration, and turning the quaternion into a
/// matrix once per camera instead of once per point is a tenth of that
/// work.
#[derive(Clone, Copy, Debug)]
pub struct Projector<'a> {
    camera_from_world: Matrix3<f64>,
    centre_in_world: Vector3<f64>,
    interior: &'a Interior,
}

impl Projector<'_> {
    /// The point in the camera frame, `Rᵀ (P − t)`.
    fn point_in_camera(&self, point_in_world: &Point3<f64>) -> Vector3<f64> {
        self.camera_from_world * (point_in_world.coords - self.centre_in_world)
    }

    /// [`Camera::project`].
    #[must_use]
    pub fn project(&self, point_in_world: &Point3<f64>) -> Option<Point2<f64>> {
        let p = self.point_in_camera(point_in_world);
        if p.z <= f64::EPSILON {
            return None;
        }
        let inverse_depth = 1.0 / p.z;
        let (x_d, y_d) = self
            .interior
            .distortion
            .apply(p.x * inverse_depth, p.y * inverse_depth);
        Some(self.interior.image_from_distorted(x_d, y_d))
    }

    /// [`Camera::project_with_jacobians`].
    #[must_use]
    pub fn project_with_jacobians(&self, point_in_world: &Point3<f64>) -> Option<Projection> {
        let p = self.point_in_camera(point_in_world);
        if p.z <= f64::EPSILON {
            return None;
        }
        let interior = self.interior;
        let d = &interior.distortion;
        let c = interior.principal_distance_px;
        let inverse_depth = 1.0 / p.z;
        let (x, y) = (p.x * inverse_depth, p.y * inverse_depth);
        let (x_d, y_d) = d.apply(x, y);
        let uv_px = interior.image_from_distorted(x_d, y_d);

        // ∂(u, v)/∂(x_d, y_d): 2×2
        let d_image = Matrix2::new(c * (1.0 + interior.affinity), c * interior.shear, 0.0, c);
        // ∂(x, y)/∂P_c: 2×3
        let d_normalise = Matrix2x3::new(
            inverse_depth,
            0.0,
            -x * inverse_depth,
            0.0,
            inverse_depth,
            -y * inverse_depth,
        );
        // ∂(u, v)/∂P_c: 2×3
        let d_camera = d_image * d.jacobian(x, y) * d_normalise;
        let d_point = d_camera * self.camera_from_world;
        let mut d_pose = nalgebra::SMatrix::<f64, 2, 6>::zeros();
        d_pose
            .fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&(d_camera * p.cross_matrix()));
        d_pose.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-d_point));

        let r2 = x * x + y * y;
        // ∂(x_d, y_d)/∂(k1, k2, k3, p1, p2): columns.
        let distortion_columns = [
            (x * r2, y * r2),
            (x * r2 * r2, y * r2 * r2),
            (x * r2 * r2 * r2, y * r2 * r2 * r2),
            (2.0 * x * y, r2 + 2.0 * y * y),
            (r2 + 2.0 * x * x, 2.0 * x * y),
        ];
        let mut d_interior = nalgebra::SMatrix::<f64, 2, 10>::zeros();
        d_interior[(0, 0)] = (1.0 + interior.affinity) * x_d + interior.shear * y_d;
        d_interior[(1, 0)] = y_d;
        d_interior[(0, 1)] = 1.0;
        d_interior[(1, 2)] = 1.0;
        for (column, (dx_d, dy_d)) in distortion_columns.into_iter().enumerate() {
            let duv = d_image * nalgebra::Vector2::new(dx_d, dy_d);
            d_interior[(0, 3 + column)] = duv.x;
            d_interior[(1, 3 + column)] = duv.y;
        }
        d_interior[(0, 8)] = c * x_d;
        d_interior[(0, 9)] = c * y_d;
        Some(Projection {
            uv_px,
            d_point,
            d_pose,
            d_interior,
        })
    }
}

/// One calibrated camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// A short human-readable name ("left", "right", "bottom").
    pub name: String,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Interior orientation.
    pub interior: Interior,
    /// Exterior orientation.
    pub world_from_camera: WorldFromCamera,
}

impl Camera {
    /// Number of pixels in this camera's image.
    #[must_use]
    pub fn pixel_count(&self) -> usize {
        self.width_px as usize * self.height_px as usize
    }

    /// The point in the camera frame.
    #[must_use]
    pub fn point_in_camera(&self, point_in_world: &Point3<f64>) -> Point3<f64> {
        self.world_from_camera
            .0
            .inverse_transform_point(point_in_world)
    }

    /// This camera's projection, ready for many points.
    #[must_use]
    pub fn projector(&self) -> Projector<'_> {
        let pose = &self.world_from_camera.0;
        Projector {
            camera_from_world: pose.rotation.inverse().to_rotation_matrix().into_inner(),
            centre_in_world: pose.translation.vector,
            interior: &self.interior,
        }
    }

    /// Projects a world point into the image; `None` when it lies behind the
    /// camera (or on its principal plane).
    #[must_use]
    pub fn project(&self, point_in_world: &Point3<f64>) -> Option<Point2<f64>> {
        self.projector().project(point_in_world)
    }

    /// Projects with the Jacobians documented in the module.
    #[must_use]
    pub fn project_with_jacobians(&self, point_in_world: &Point3<f64>) -> Option<Projection> {
        self.projector().project_with_jacobians(point_in_world)
    }

    /// The unit direction, in the world frame, of the ray through image point
    /// `uv_in_image`; `None` where the distortion model cannot be inverted.
    #[must_use]
    pub fn ray_direction_in_world(&self, uv_in_image: &Point2<f64>) -> Option<Vector3<f64>> {
        let (x_d, y_d) = self.interior.distorted_from_image(uv_in_image);
        let (x, y) = self.interior.distortion.remove(x_d, y_d)?;
        let direction_in_camera = Vector3::new(x, y, 1.0).try_normalize(f64::MIN_POSITIVE)?;
        Some(self.world_from_camera.0.rotation * direction_in_camera)
    }

    /// The world point at depth `depth_m` (along the camera `z` axis) that
    /// projects to `uv_in_image`; `None` where the distortion model cannot be
    /// inverted.
    #[must_use]
    pub fn back_project(&self, uv_in_image: &Point2<f64>, depth_m: f64) -> Option<Point3<f64>> {
        let (x_d, y_d) = self.interior.distorted_from_image(uv_in_image);
        let (x, y) = self.interior.distortion.remove(x_d, y_d)?;
        let point_in_camera = Point3::new(x * depth_m, y * depth_m, depth_m);
        Some(self.world_from_camera.0.transform_point(&point_in_camera))
    }

    /// The outline of the image in the world at depth `depth_m`: the corners
    /// top-left, top-right, bottom-right, bottom-left (pixel-edge corners);
    /// `None` where the distortion model cannot be inverted there.
    #[must_use]
    pub fn image_corners_in_world(&self, depth_m: f64) -> Option<[Point3<f64>; 4]> {
        let (w, h) = (
            f64::from(self.width_px) - 0.5,
            f64::from(self.height_px) - 0.5,
        );
        let corners = [(-0.5, -0.5), (w, -0.5), (w, h), (-0.5, h)];
        let mut points = [Point3::origin(); 4];
        for (point, (u, v)) in points.iter_mut().zip(corners) {
            *point = self.back_project(&Point2::new(u, v), depth_m)?;
        }
        Some(points)
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    fn camera() -> Camera {
        Camera {
            name: "test".into(),
            width_px: 768,
            height_px: 576,
            interior: Interior {
                principal_distance_px: 800.0,
                principal_point_px: Point2::new(380.25, 290.5),
                distortion: Distortion {
                    k1: -0.21,
                    k2: 0.08,
                    k3: -0.01,
                    p1: 0.0012,
                    p2: -0.0007,
                },
                affinity: 0.002,
                shear: -0.001,
            },
            world_from_camera: WorldFromCamera::look_at(
                Point3::new(1.0, -3.0, 1.5),
                Point3::new(0.0, 0.0, 1.0),
            )
            .expect("eye differs from target"),
        }
    }

    fn pinhole() -> Camera {
        Camera {
            interior: Interior::pinhole(800.0, Point2::new(383.5, 287.5)),
            ..camera()
        }
    }

    /// A point that projects off-centre, where every distortion term matters.
    fn test_point() -> Point3<f64> {
        Point3::new(0.45, 0.3, 1.55)
    }

    #[test]
    fn look_at_puts_the_target_on_the_principal_point_and_up_is_up() {
        let camera = pinhole();
        let uv = camera
            .project(&Point3::new(0.0, 0.0, 1.0))
            .expect("target is in front");
        assert!((uv - camera.interior.principal_point_px).norm() < 1e-9);
        let above = camera
            .project(&Point3::new(0.0, 0.0, 1.5))
            .expect("in front");
        assert!(
            above.y < uv.y,
            "a point above the target appears higher in the image"
        );
    }

    #[test]
    fn look_at_rejects_degenerate_views() {
        let eye = Point3::new(0.0, 0.0, 3.0);
        assert!(WorldFromCamera::look_at(eye, eye).is_none());
        assert!(WorldFromCamera::look_at(eye, Point3::origin()).is_none());
    }

    #[test]
    fn back_projection_inverts_projection_with_distortion() {
        let camera = camera();
        for uv in [
            Point2::new(100.25, 500.75),
            Point2::new(700.0, 20.0),
            Point2::new(384.0, 288.0),
        ] {
            let point = camera
                .back_project(&uv, 2.5)
                .expect("invertible inside the image");
            let reprojected = camera.project(&point).expect("in front");
            assert!((reprojected - uv).norm() < 1e-7, "{uv} → {reprojected}");
            let direction = camera.ray_direction_in_world(&uv).expect("invertible");
            let along = camera.world_from_camera.centre_in_world() + direction * 3.0;
            let reprojected = camera.project(&along).expect("in front");
            assert!((reprojected - uv).norm() < 1e-7);
        }
    }

    #[test]
    fn distortion_inversion_reports_failure_where_the_model_folds() {
        // With strong barrel distortion the model folds back beyond r ≈ 1.
        let folding = Distortion {
            k1: -0.5,
            ..Distortion::NONE
        };
        assert!(folding.remove(0.1, 0.05).is_some());
        assert!(folding.remove(3.0, 3.0).is_none());
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let camera = camera();
        let behind = camera
            .back_project(&Point2::new(300.0, 200.0), -1.0)
            .expect("invertible");
        assert!(camera.project(&behind).is_none());
        assert!(camera.project_with_jacobians(&behind).is_none());
    }

    /// Central difference of `f` along each of `N` parameters with step `h`.
    fn central_difference<const N: usize>(
        h: f64,
        f: impl Fn(usize, f64) -> Point2<f64>,
    ) -> nalgebra::SMatrix<f64, 2, N> {
        let mut jacobian = nalgebra::SMatrix::<f64, 2, N>::zeros();
        for k in 0..N {
            let column = (f(k, h) - f(k, -h)) / (2.0 * h);
            jacobian[(0, k)] = column.x;
            jacobian[(1, k)] = column.y;
        }
        jacobian
    }

    fn assert_close<const N: usize>(
        analytic: &nalgebra::SMatrix<f64, 2, N>,
        numeric: &nalgebra::SMatrix<f64, 2, N>,
        what: &str,
    ) {
        let scale = numeric.abs().max().max(1.0);
        let error = (analytic - numeric).abs().max() / scale;
        assert!(
            error < 1e-6,
            "{what}: relative error {error:e}\n{analytic}\n{numeric}"
        );
    }

    #[test]
    fn point_jacobian_matches_central_differences() {
        let camera = camera();
        let point = test_point();
        let analytic = camera
            .project_with_jacobians(&point)
            .expect("in front")
            .d_point;
        let numeric = central_difference::<3>(1e-6, |k, step| {
            let mut moved = point;
            moved[k] += step;
            camera.project(&moved).expect("in front")
        });
        assert_close(&analytic, &numeric, "∂uv/∂point");
    }

    #[test]
    fn pose_jacobian_matches_central_differences() {
        let camera = camera();
        let point = test_point();
        let analytic = camera
            .project_with_jacobians(&point)
            .expect("in front")
            .d_pose;
        let numeric = central_difference::<6>(1e-7, |k, step| {
            let mut perturbed = camera.clone();
            let pose = &mut perturbed.world_from_camera.0;
            if k < 3 {
                let mut increment = Vector3::zeros();
                increment[k] = step;
                pose.rotation *= UnitQuaternion::from_scaled_axis(increment);
            } else {
                pose.translation.vector[k - 3] += step;
            }
            perturbed.project(&point).expect("in front")
        });
        assert_close(&analytic, &numeric, "∂uv/∂pose");
    }

    #[test]
    fn interior_jacobian_matches_central_differences() {
        let camera = camera();
        let point = test_point();
        let analytic = camera
            .project_with_jacobians(&point)
            .expect("in front")
            .d_interior;
        let numeric = central_difference::<10>(1e-7, |k, step| {
            let mut values = camera.interior.to_array();
            values[k] += step;
            let perturbed = Camera {
                interior: Interior::from_array(values),
                ..camera.clone()
            };
            perturbed.project(&point).expect("in front")
        });
        assert_close(&analytic, &numeric, "∂uv/∂interior");
    }

    #[test]
    fn interior_array_round_trips() {
        let interior = camera().interior;
        assert_eq!(Interior::from_array(interior.to_array()), interior);
    }

    #[test]
    fn opencv_convention_matches() {
        // u = fx x_d + skew y_d + cx with fx = c (1 + b1), skew = c b2.
        let camera = camera();
        let p = camera.point_in_camera(&test_point());
        let (x_d, y_d) = camera.interior.distortion.apply(p.x / p.z, p.y / p.z);
        let i = &camera.interior;
        let fx = i.principal_distance_px * (1.0 + i.affinity);
        let skew = i.principal_distance_px * i.shear;
        let u = fx * x_d + skew * y_d + i.principal_point_px.x;
        let uv = camera.project(&test_point()).expect("in front");
        assert!((uv.x - u).abs() < 1e-9);
    }
}
