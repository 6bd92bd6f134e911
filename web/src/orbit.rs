//! The orbiting viewpoint of the 3-D view.
//!
//! The eye sits on a sphere around `target_in_world`:
//! `eye = target + d · (cos φ cos θ, cos φ sin θ, sin φ)` with azimuth θ,
//! elevation φ and distance d, and looks at the target with world `z` up.
//! Projection is a right-handed perspective with depth in `[0, 1]` (wgpu).

use glam::camera::rh;
use glam::{Mat4, Vec3};

/// Smallest and largest elevation, radians: never straight up or down, where
/// "up" would be undefined.
const ELEVATION_LIMIT_RAD: f32 = 1.5;
/// Closest and farthest eye distance, metres.
const DISTANCE_RANGE_M: (f32, f32) = (1.0, 40.0);
/// Azimuth or elevation change per dragged pixel, radians.
const RAD_PER_PIXEL: f32 = 0.008;
/// Target movement per dragged pixel when panning, per metre of distance.
const PAN_PER_PIXEL: f32 = 0.0012;

/// An orbit camera.
#[derive(Clone, Copy, Debug)]
pub struct Orbit {
    /// Point looked at, world frame, metres.
    pub target_in_world: Vec3,
    /// Azimuth θ, radians from world `x` towards `y`.
    pub azimuth_rad: f32,
    /// Elevation φ above the ground plane, radians.
    pub elevation_rad: f32,
    /// Distance from eye to target, metres.
    pub distance_m: f32,
    /// Vertical field of view, radians.
    pub fov_y_rad: f32,
}

impl Default for Orbit {
    fn default() -> Self {
        Self {
            target_in_world: Vec3::new(0.0, -1.5, 0.8),
            azimuth_rad: -2.2,
            elevation_rad: 0.45,
            distance_m: 8.5,
            fov_y_rad: 45_f32.to_radians(),
        }
    }
}

impl Orbit {
    /// The eye position, world frame, metres.
    #[must_use]
    pub fn eye_in_world(&self) -> Vec3 {
        let (sin_el, cos_el) = self.elevation_rad.sin_cos();
        let (sin_az, cos_az) = self.azimuth_rad.sin_cos();
        self.target_in_world + self.distance_m * Vec3::new(cos_el * cos_az, cos_el * sin_az, sin_el)
    }

    /// The matrix from world coordinates to clip coordinates.
    #[must_use]
    pub fn clip_from_world(&self, aspect: f32) -> Mat4 {
        let view = rh::view::look_at_mat4(self.eye_in_world(), self.target_in_world, Vec3::Z);
        // wgpu's clip space has depth in [0, 1] and y up, as Direct3D's.
        let projection =
            rh::proj::directx::perspective(self.fov_y_rad, aspect.max(1e-3), 0.05, 100.0);
        projection * view
    }

    /// Turns the view by a mouse drag of `(dx, dy)` pixels.
    pub fn drag(&mut self, dx_px: f32, dy_px: f32) {
        self.azimuth_rad -= dx_px * RAD_PER_PIXEL;
        self.elevation_rad = (self.elevation_rad + dy_px * RAD_PER_PIXEL)
            .clamp(-ELEVATION_LIMIT_RAD, ELEVATION_LIMIT_RAD);
    }

    /// Moves the target (and the eye with it) by a drag of `(dx, dy)`
    /// pixels in the view plane: the scene follows the pointer, farther
    /// views moving faster.
    pub fn pan(&mut self, dx_px: f32, dy_px: f32) {
        let (sin_az, cos_az) = self.azimuth_rad.sin_cos();
        // Right and up on the screen, in the world.
        let right = Vec3::new(-sin_az, cos_az, 0.0);
        let forward = -Vec3::new(cos_az, sin_az, 0.0) * self.elevation_rad.cos()
            - Vec3::Z * self.elevation_rad.sin();
        let up = right.cross(forward).normalize_or_zero();
        let metres_per_px = PAN_PER_PIXEL * self.distance_m;
        self.target_in_world += (-dx_px * right + dy_px * up) * metres_per_px;
    }

    /// Zooms by a wheel movement (positive = away), in wheel "lines".
    pub fn zoom(&mut self, wheel_lines: f32) {
        self.distance_m = (self.distance_m * 1.1_f32.powf(wheel_lines))
            .clamp(DISTANCE_RANGE_M.0, DISTANCE_RANGE_M.1);
    }
}
