//! Photos of a checkerboard with their exact corners: a board of
//! `columns × rows` inner corners held before a camera, rendered as a phone
//! photographs one (antialiased edges, sensor noise, uneven light, a
//! cluttered background with saddles of its own), for the tests and
//! benchmarks of [`crate::board`].
//!
//! Each pixel is the mean of 3 × 3 rays through it (the camera's own
//! distortion inverted), each coloured by where it meets the board's plane:
//! the squares (black where `i + j` is even, counting the squares from the
//! board's corner), the white margin, or the background behind. The
//! background is a pattern of stripes and small dark-and-light quadrants
//! (X-shapes that a corner detector sees as saddles, as it does window
//! blinds and cables in a lab).

use nalgebra::{Point2, Point3};
use rand::{RngCore, SeedableRng};

use super::random::{Gaussian, SceneRng};
use crate::camera::Camera;
use crate::image::GrayImage;

/// A board and how it is photographed.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardPhoto {
    /// Inner corners along a row.
    pub columns: usize,
    /// Inner corners along a column.
    pub rows: usize,
    /// Side of a square, metres.
    pub square_m: f64,
    /// White margin around the squares, metres.
    pub margin_m: f64,
    /// Grey of the black squares and of the white ones.
    pub levels: (f64, f64),
    /// Light falling off across the board, fraction of its level at one
    /// side.
    pub shading: f64,
    /// σ of the sensor noise, grey levels.
    pub noise: f64,
    /// Seed of the noise and the background.
    pub seed: u64,
}

impl Default for BoardPhoto {
    fn default() -> Self {
        Self {
            columns: 4,
            rows: 7,
            square_m: 0.06,
            margin_m: 0.04,
            levels: (35.0, 215.0),
            shading: 0.2,
            noise: 2.0,
            seed: 1,
        }
    }
}

impl BoardPhoto {
    /// The grey of the board's plane at `(x, y)` (board metres), or `None`
    /// off the board.
    fn board_grey(&self, x: f64, y: f64) -> Option<f64> {
        let s = self.square_m;
        let (low, high) = (-s - self.margin_m, self.margin_m);
        let (width, height) = (self.columns as f64 * s, self.rows as f64 * s);
        if x < low || y < low || x > width + high || y > height + high {
            return None;
        }
        let light = 1.0 - self.shading * (x - low) / (width + high - low);
        let inside = x >= -s && y >= -s && x < width && y < height;
        let dark = inside && ((x / s).floor() as i64 + (y / s).floor() as i64).rem_euclid(2) == 0;
        Some(if dark {
            self.levels.0
        } else {
            self.levels.1 * light
        })
    }

    /// The background's grey along a ray leaving through normalised image
    /// point `(u, v)`.
    fn background_grey(u: f64, v: f64, phase: f64) -> f64 {
        let stripes = if ((u * 9.0 + phase).floor() as i64).rem_euclid(2) == 0 {
            70.0
        } else {
            150.0
        };
        // Small checker quadrants every so often: saddles off the board.
        let (cu, cv) = ((u * 3.0 + phase).fract(), (v * 3.0).fract());
        if (0.4..0.6).contains(&cu) && (0.4..0.6).contains(&cv) {
            return if (cu < 0.5) == (cv < 0.5) {
                20.0
            } else {
                230.0
            };
        }
        stripes
    }

    /// The board's corners, row by row, in the board's frame (metres).
    #[must_use]
    pub fn corners_m(&self) -> Vec<Point3<f64>> {
        crate::board::corner_points_m(self.columns, self.rows, self.square_m)
    }

    /// The photo `camera` takes of the board (its world is the board's
    /// frame), and the board's corners in it, row by row (`None` where one
    /// is behind the camera).
    #[must_use]
    pub fn render(&self, camera: &Camera) -> (GrayImage, Option<Vec<Point2<f64>>>) {
        let (w, h) = (camera.width_px, camera.height_px);
        let mut rng = SceneRng::seed_from_u64(self.seed);
        let phase = f64::from(rng.next_u32() % 1000) / 1000.0;
        let gaussian = Gaussian::new();
        let centre = camera.world_from_camera.centre_in_world();
        let mut pixels = Vec::with_capacity(w as usize * h as usize);
        for y in 0..h {
            for x in 0..w {
                let mut sum = 0.0;
                for sy in [-1.0_f64 / 3.0, 0.0, 1.0 / 3.0] {
                    for sx in [-1.0_f64 / 3.0, 0.0, 1.0 / 3.0] {
                        let uv = Point2::new(f64::from(x) + sx, f64::from(y) + sy);
                        sum += camera.ray_direction_in_world(&uv).map_or(0.0, |d| {
                            let on_board = (d.z.abs() > 1e-12)
                                .then(|| -centre.z / d.z)
                                .filter(|&t| t > 0.0)
                                .and_then(|t| {
                                    self.board_grey(centre.x + t * d.x, centre.y + t * d.y)
                                });
                            on_board.unwrap_or_else(|| {
                                let in_camera = camera.world_from_camera.0.rotation.inverse() * d;
                                Self::background_grey(
                                    in_camera.x / in_camera.z.max(1e-6),
                                    in_camera.y / in_camera.z.max(1e-6),
                                    phase,
                                )
                            })
                        });
                    }
                }
                let value = sum / 9.0 + self.noise * f64::from(gaussian.sample(&mut rng));
                // Clamped to the byte range first.
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                pixels.push(value.round().clamp(0.0, 255.0) as u8);
            }
        }
        let corners = self
            .corners_m()
            .iter()
            .map(|p| camera.project(p))
            .collect::<Option<Vec<_>>>();
        let image = GrayImage::from_pixels(w, h, pixels).unwrap_or_else(|_| GrayImage::new(w, h));
        (image, corners)
    }
}
