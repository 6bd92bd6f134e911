//! Camera model (collinearity, pinhole part).
//!
//! Frames and conventions:
//!
//! - **World frame**: right-handed, metres, `z` up; the ground is `z = 0`.
//! - **Camera frame**: origin at the projection centre, `x` right, `y` down,
//!   `z` along the viewing direction (in front of the camera `z > 0`).
//! - **Image coordinates**: pixels, `u` right and `v` down, `(0, 0)` at the
//!   centre of the top-left pixel.
//! - `world_from_camera` maps a point in the camera frame into the world frame:
//!   `point_in_world = R · point_in_camera + t`, so `t` is the projection centre
//!   in the world and the columns of `R` are the camera axes in the world.
//!
//! Projection of a point in the camera frame `(x, y, z)`:
//!
//! ```text
//! u = u₀ + c · x / z
//! v = v₀ + c · y / z
//! ```
//!
//! with principal distance `c` and principal point `(u₀, v₀)`, both in pixels.
//! Lens distortion and affinity extend this model in the photogrammetric core.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
pub use nalgebra::{Point2, Point3};

/// The rigid transform that maps camera-frame coordinates into the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldFromCamera(pub Isometry3<f64>);

impl WorldFromCamera {
    /// A camera at `eye_in_world` looking at `target_in_world`, with image `v`
    /// pointing as close to world `-z` (down) as the viewing direction allows.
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

/// One calibrated camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// A short human-readable name ("left", "right", "bottom").
    pub name: String,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Principal distance `c`, pixels.
    pub principal_distance_px: f64,
    /// Principal point `(u₀, v₀)`, pixels.
    pub principal_point_px: Point2<f64>,
    /// Exterior orientation.
    pub world_from_camera: WorldFromCamera,
}

impl Camera {
    /// Number of pixels in this camera's image.
    #[must_use]
    pub fn pixel_count(&self) -> usize {
        self.width_px as usize * self.height_px as usize
    }

    /// Projects a world point into the image; `None` when it lies behind the
    /// camera (or on its principal plane).
    #[must_use]
    pub fn project(&self, point_in_world: &Point3<f64>) -> Option<Point2<f64>> {
        let point_in_camera = self
            .world_from_camera
            .0
            .inverse_transform_point(point_in_world);
        if point_in_camera.z <= f64::EPSILON {
            return None;
        }
        let c = self.principal_distance_px;
        Some(Point2::new(
            self.principal_point_px.x + c * point_in_camera.x / point_in_camera.z,
            self.principal_point_px.y + c * point_in_camera.y / point_in_camera.z,
        ))
    }

    /// The world point at depth `depth_m` (along the camera `z` axis) that
    /// projects to `uv_in_image`.
    #[must_use]
    pub fn back_project(&self, uv_in_image: &Point2<f64>, depth_m: f64) -> Point3<f64> {
        let c = self.principal_distance_px;
        let point_in_camera = Point3::new(
            (uv_in_image.x - self.principal_point_px.x) / c * depth_m,
            (uv_in_image.y - self.principal_point_px.y) / c * depth_m,
            depth_m,
        );
        self.world_from_camera.0.transform_point(&point_in_camera)
    }

    /// The outline of the image in the world at depth `depth_m`: the corners
    /// top-left, top-right, bottom-right, bottom-left (pixel-edge corners).
    #[must_use]
    pub fn image_corners_in_world(&self, depth_m: f64) -> [Point3<f64>; 4] {
        let (w, h) = (
            f64::from(self.width_px) - 0.5,
            f64::from(self.height_px) - 0.5,
        );
        [(-0.5, -0.5), (w, -0.5), (w, h), (-0.5, h)]
            .map(|(u, v)| self.back_project(&Point2::new(u, v), depth_m))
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
            principal_distance_px: 800.0,
            principal_point_px: Point2::new(383.5, 287.5),
            world_from_camera: WorldFromCamera::look_at(
                Point3::new(1.0, -3.0, 1.5),
                Point3::new(0.0, 0.0, 1.0),
            )
            .expect("eye differs from target"),
        }
    }

    #[test]
    fn look_at_puts_the_target_on_the_principal_point_and_up_is_up() {
        let camera = camera();
        let uv = camera
            .project(&Point3::new(0.0, 0.0, 1.0))
            .expect("target is in front");
        assert!((uv - camera.principal_point_px).norm() < 1e-9);
        // A point above the target appears higher in the image (smaller v).
        let above = camera
            .project(&Point3::new(0.0, 0.0, 1.5))
            .expect("in front");
        assert!(above.y < uv.y);
    }

    #[test]
    fn look_at_rejects_degenerate_views() {
        let eye = Point3::new(0.0, 0.0, 3.0);
        assert!(WorldFromCamera::look_at(eye, eye).is_none());
        assert!(WorldFromCamera::look_at(eye, Point3::origin()).is_none());
    }

    #[test]
    fn back_projection_inverts_projection() {
        let camera = camera();
        let uv = Point2::new(100.25, 500.75);
        let point = camera.back_project(&uv, 2.5);
        let reprojected = camera.project(&point).expect("in front");
        assert!((reprojected - uv).norm() < 1e-9);
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let camera = camera();
        let behind = camera.back_project(&Point2::new(300.0, 200.0), -1.0);
        assert!(camera.project(&behind).is_none());
    }
}
