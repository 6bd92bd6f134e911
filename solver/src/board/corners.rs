//! The checkerboard's inner corners in one image: saddle points of the
//! smoothed intensity, kept where a circle about them crosses two dark and
//! two bright squares, then refined to sub-pixel precision.
//!
//! ## Candidates
//!
//! An inner corner of a checkerboard (an "X-corner") is a saddle of the
//! intensity: along one diagonal it rises, along the other it falls. With
//! `L` the image smoothed by a Gaussian of σ [`CornerConfig::smoothing_px`]
//! and `H` its Hessian, the saddle strength is
//!
//! ```text
//! S = L_xy² − L_xx L_yy = −det H
//! ```
//!
//! positive at saddles, near zero along edges, negative on blobs. Local
//! maxima of `S` (over a window of ± [`CornerConfig::suppression_px`]) are
//! the candidates, the strongest first.
//!
//! ## The circle test
//!
//! Clutter has saddles too (window blinds, cables). A candidate is kept
//! when the circle of radius [`CornerConfig::circle_px`] about it, sampled
//! at 32 angles, splits about its mean into exactly four runs, alternately
//! bright and dark, with a contrast of at least
//! [`CornerConfig::min_contrast`] grey levels between the bright and the
//! dark ones. The four crossings give the two edge lines through the
//! corner (crossings 1–3 and 2–4), the directions the grid is grown along.
//!
//! ## Sub-pixel refinement
//!
//! As OpenCV's `cornerSubPix` (Förstner and Gülch 1987): at the true
//! corner `q`, the gradient `g(p)` at every point `p` of the window about it
//! is orthogonal to `p − q` (on a uniform square `g = 0`; on an edge through
//! `q`, `g` is normal to the edge). So `q` minimises
//! `Σ w(p) (g(p)ᵀ (p − q))²`, whence
//!
//! ```text
//! (Σ w g gᵀ) q = Σ w g gᵀ p
//! ```
//!
//! solved again about the new `q` until it moves less than
//! [`CornerConfig::subpixel_tolerance_px`], `w` a Gaussian over the window
//! of half-size [`CornerConfig::window_px`] about `q`, the gradients
//! central differences of the bilinearly interpolated image (as OpenCV
//! samples its window).

use nalgebra::{Matrix2, Point2, Vector2};

use crate::image::GrayImage;

/// Settings of the corner detection, pixels and grey levels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CornerConfig {
    /// σ of the Gaussian the saddle strength is measured on, pixels.
    pub smoothing_px: f64,
    /// Half-size of the non-maximum suppression window, pixels.
    pub suppression_px: u32,
    /// Radius of the circle test, pixels (under half the smallest square).
    pub circle_px: f64,
    /// Least contrast between the bright and dark runs of the circle.
    pub min_contrast: f64,
    /// Most candidates put to the circle test, strongest first.
    pub max_candidates: usize,
    /// Half-size of the sub-pixel window while detecting, pixels (OpenCV's
    /// `winSize`); once the board's grid is known each corner is refined
    /// again in a window of [`CornerConfig::board_window_fraction`] of its
    /// spacing, at most [`CornerConfig::max_window_px`].
    pub window_px: u32,
    /// The refinement window's half-size on the board, as a fraction of
    /// the distance to the corner's nearest neighbour on the grid.
    pub board_window_fraction: f64,
    /// The largest half-size of that window, pixels (Pose2Sim gives
    /// OpenCV 11).
    pub max_window_px: u32,
    /// The refinement stops when the corner moves less than this, pixels.
    pub subpixel_tolerance_px: f64,
    /// …or after this many iterations.
    pub subpixel_iterations: usize,
}

impl Default for CornerConfig {
    fn default() -> Self {
        Self {
            smoothing_px: 2.0,
            suppression_px: 5,
            circle_px: 6.0,
            min_contrast: 25.0,
            max_candidates: 4000,
            window_px: 5,
            board_window_fraction: 0.4,
            max_window_px: 11,
            subpixel_tolerance_px: 0.001,
            subpixel_iterations: 30,
        }
    }
}

/// An X-corner found in an image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct XCorner {
    /// Position, pixels (`(0, 0)` the centre of the top-left pixel).
    pub position_px: Point2<f64>,
    /// The two edge lines through it, unit vectors in the image.
    pub edges: [Vector2<f64>; 2],
    /// Bright minus dark on its circle, grey levels.
    pub contrast: f64,
}

/// A floating-point copy of an image, for interpolation and filtering.
pub(super) struct Plane {
    width: usize,
    height: usize,
    values: Vec<f32>,
}

impl Plane {
    pub(super) fn of(image: &GrayImage) -> Self {
        Self {
            width: image.width() as usize,
            height: image.height() as usize,
            values: image.pixels().iter().map(|&v| f32::from(v)).collect(),
        }
    }

    fn at(&self, x: usize, y: usize) -> f32 {
        self.values[y * self.width + x]
    }

    /// Bilinear interpolation at `(x, y)`, `None` outside the image.
    pub(super) fn sample(&self, x: f64, y: f64) -> Option<f64> {
        let max_x = self.width.checked_sub(1)? as f64;
        let max_y = self.height.checked_sub(1)? as f64;
        if !(x >= 0.0 && y >= 0.0 && x <= max_x && y <= max_y) {
            return None;
        }
        // In range: non-negative and at most the last index.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let (x0, y0) = (
            (x.floor() as usize).min(self.width.saturating_sub(2)),
            (y.floor() as usize).min(self.height.saturating_sub(2)),
        );
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let top = f64::from(self.at(x0, y0)) * (1.0 - fx) + f64::from(self.at(x1, y0)) * fx;
        let bottom = f64::from(self.at(x0, y1)) * (1.0 - fx) + f64::from(self.at(x1, y1)) * fx;
        Some(top * (1.0 - fy) + bottom * fy)
    }

    /// The plane smoothed by a Gaussian of σ `sigma_px` (separable, edges
    /// clamped).
    fn smoothed(&self, sigma_px: f64) -> Self {
        // Three σ each side; at least the centre.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let radius = (3.0 * sigma_px).ceil().max(1.0) as usize;
        let kernel: Vec<f32> = {
            let raw: Vec<f64> = (0..=2 * radius)
                .map(|k| {
                    let d = k as f64 - radius as f64;
                    (-d * d / (2.0 * sigma_px * sigma_px)).exp()
                })
                .collect();
            let sum: f64 = raw.iter().sum();
            #[allow(clippy::cast_possible_truncation)]
            raw.iter().map(|v| (v / sum) as f32).collect()
        };
        let (w, h) = (self.width, self.height);
        let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1).unsigned_abs();
        let mut across = vec![0.0_f32; w * h];
        // Each row padded by its end values, so the taps need no bounds.
        let mut padded = vec![0.0_f32; w + 2 * radius];
        for y in 0..h {
            let row = &self.values[y * w..(y + 1) * w];
            for (k, slot) in padded.iter_mut().enumerate() {
                *slot = row[clamp(k as isize - radius as isize, w)];
            }
            for (x, out) in across[y * w..(y + 1) * w].iter_mut().enumerate() {
                *out = kernel
                    .iter()
                    .zip(&padded[x..x + kernel.len()])
                    .map(|(k, v)| k * v)
                    .sum();
            }
        }
        let mut down = vec![0.0_f32; w * h];
        for (k, weight) in kernel.iter().enumerate() {
            for y in 0..h {
                let yy = clamp(y as isize + k as isize - radius as isize, h);
                let (out, source) = (&mut down[y * w..(y + 1) * w], &across[yy * w..(yy + 1) * w]);
                for (o, s) in out.iter_mut().zip(source) {
                    *o += weight * s;
                }
            }
        }
        Self {
            width: w,
            height: h,
            values: down,
        }
    }
}

/// `S = L_xy² − L_xx L_yy` at every interior pixel (zero on the border).
fn saddle_strength(smooth: &Plane) -> Vec<f32> {
    let (w, h) = (smooth.width, smooth.height);
    let mut strength = vec![0.0_f32; w * h];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let c = smooth.at(x, y);
            let lxx = smooth.at(x + 1, y) - 2.0 * c + smooth.at(x - 1, y);
            let lyy = smooth.at(x, y + 1) - 2.0 * c + smooth.at(x, y - 1);
            let lxy = 0.25
                * (smooth.at(x + 1, y + 1) - smooth.at(x + 1, y - 1) - smooth.at(x - 1, y + 1)
                    + smooth.at(x - 1, y - 1));
            strength[y * w + x] = lxy * lxy - lxx * lyy;
        }
    }
    strength
}

/// Local maxima of `strength` over `± radius`, strongest first, at most
/// `most` of them.
fn local_maxima(
    strength: &[f32],
    width: usize,
    height: usize,
    radius: usize,
    most: usize,
) -> Vec<(usize, usize)> {
    // Saddles a thousandth as strong as the strongest are left out: the
    // strength goes as the contrast squared, so that is a corner of a
    // thirtieth of the strongest one's contrast, below any board's.
    let floor = strength.iter().copied().fold(0.0_f32, f32::max) * MIN_RELATIVE_STRENGTH;
    let mut maxima: Vec<(f32, usize, usize)> = Vec::new();
    for y in radius..height.saturating_sub(radius) {
        for x in radius..width.saturating_sub(radius) {
            let value = strength[y * width + x];
            if value <= floor || value <= 0.0 {
                continue;
            }
            let mut is_max = true;
            'window: for yy in y - radius..=y + radius {
                for xx in x - radius..=x + radius {
                    let other = strength[yy * width + xx];
                    // Ties go to the first in raster order.
                    if other > value || (other >= value && (yy, xx) < (y, x)) {
                        is_max = false;
                        break 'window;
                    }
                }
            }
            if is_max {
                maxima.push((value, x, y));
            }
        }
    }
    maxima.sort_by(|a, b| b.0.total_cmp(&a.0));
    maxima.truncate(most);
    maxima.into_iter().map(|(_, x, y)| (x, y)).collect()
}

/// The weakest saddle kept, as a fraction of the strongest one's strength.
const MIN_RELATIVE_STRENGTH: f32 = 1e-3;

/// Samples on the circle test's circle.
const CIRCLE_SAMPLES: usize = 32;

/// The circle test (see the module documentation): the edges and the
/// contrast of an X-corner at `centre`, or `None`.
fn circle_test(
    plane: &Plane,
    centre: &Point2<f64>,
    config: &CornerConfig,
) -> Option<([Vector2<f64>; 2], f64)> {
    let angle = |k: f64| std::f64::consts::TAU * k / CIRCLE_SAMPLES as f64;
    let values = (0..CIRCLE_SAMPLES)
        .map(|k| {
            let a = angle(k as f64);
            plane.sample(
                centre.x + config.circle_px * a.cos(),
                centre.y + config.circle_px * a.sin(),
            )
        })
        .collect::<Option<Vec<f64>>>()?;
    let mean = values.iter().sum::<f64>() / CIRCLE_SAMPLES as f64;
    let bright: Vec<bool> = values.iter().map(|&v| v > mean).collect();
    // The crossings, as fractional sample indices.
    let mut crossings = Vec::with_capacity(4);
    for k in 0..CIRCLE_SAMPLES {
        let next = (k + 1) % CIRCLE_SAMPLES;
        if bright[k] != bright[next] {
            if crossings.len() == 4 {
                return None;
            }
            let (a, b) = (values[k] - mean, values[next] - mean);
            crossings.push(k as f64 + a / (a - b));
        }
    }
    if crossings.len() != 4 {
        return None;
    }
    // Runs of at least two samples each.
    for k in 0..4 {
        let gap = (crossings[(k + 1) % 4] - crossings[k]).rem_euclid(CIRCLE_SAMPLES as f64);
        if gap < 2.0 {
            return None;
        }
    }
    let (mut high, mut low, mut n_high, mut n_low) = (0.0, 0.0, 0_u32, 0_u32);
    for (value, is_bright) in values.iter().zip(&bright) {
        if *is_bright {
            high += value;
            n_high += 1;
        } else {
            low += value;
            n_low += 1;
        }
    }
    let contrast = high / f64::from(n_high.max(1)) - low / f64::from(n_low.max(1));
    if contrast < config.min_contrast {
        return None;
    }
    let direction = |k: usize| {
        let a = angle(crossings[k]);
        Vector2::new(a.cos(), a.sin())
    };
    let edge = |a: usize, b: usize| (direction(a) - direction(b)).try_normalize(1e-9);
    Some(([edge(0, 2)?, edge(1, 3)?], contrast))
}

/// Sub-pixel refinement (see the module documentation) from `start`;
/// `None` where the window leaves the image, the system is singular or
/// the corner wanders off its window. On a sampled X-junction the
/// estimator is biased by a few hundredths of a pixel, depending on where
/// the corner falls between pixels, as OpenCV's `cornerSubPix` is (the
/// test's ideal corners: 0.02–0.09 px here, 0.03–0.10 px for OpenCV).
pub(super) fn refine_subpixel(
    plane: &Plane,
    start: &Point2<f64>,
    config: &CornerConfig,
) -> Option<Point2<f64>> {
    let half = i32::try_from(config.window_px.max(1)).ok()?;
    let scale = f64::from(half);
    let mut q = *start;
    for _ in 0..config.subpixel_iterations {
        let (mut a, mut b) = (Matrix2::zeros(), Vector2::zeros());
        for dy in -half..=half {
            for dx in -half..=half {
                let p = Point2::new(q.x + f64::from(dx), q.y + f64::from(dy));
                let gx = 0.5 * (plane.sample(p.x + 1.0, p.y)? - plane.sample(p.x - 1.0, p.y)?);
                let gy = 0.5 * (plane.sample(p.x, p.y + 1.0)? - plane.sample(p.x, p.y - 1.0)?);
                let weight = (-f64::from(dx * dx + dy * dy) / (scale * scale)).exp();
                let g = Vector2::new(gx, gy);
                let ggt = g * g.transpose() * weight;
                a += ggt;
                b += ggt * p.coords;
            }
        }
        let next = Point2::from(a.try_inverse()? * b);
        let moved = (next - q).norm();
        q = next;
        if (q - start).norm() > scale {
            return None;
        }
        if moved < config.subpixel_tolerance_px {
            break;
        }
    }
    Some(q)
}

/// The X-corners of `image`, strongest candidates first (see the module
/// documentation).
#[must_use]
pub fn x_corners(image: &GrayImage, config: &CornerConfig) -> Vec<XCorner> {
    x_corners_of(&Plane::of(image), config)
}

/// [`x_corners`] of a plane.
pub(super) fn x_corners_of(plane: &Plane, config: &CornerConfig) -> Vec<XCorner> {
    let smooth = plane.smoothed(config.smoothing_px);
    let strength = saddle_strength(&smooth);
    let candidates = local_maxima(
        &strength,
        plane.width,
        plane.height,
        config.suppression_px as usize,
        config.max_candidates,
    );
    candidates
        .into_iter()
        .filter_map(|(x, y)| {
            let at = Point2::new(x as f64, y as f64);
            let (edges, contrast) = circle_test(plane, &at, config)?;
            // A corner whose small window slides along an edge (glare on
            // one diagonal) keeps its saddle: the board's larger window
            // refines it again.
            let position_px = refine_subpixel(plane, &at, config).unwrap_or(at);
            Some(XCorner {
                position_px,
                edges,
                contrast,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    /// An X-corner at `at` whose edges run at `angles` (radians), each pixel
    /// the mean of 8 × 8 samples of it.
    fn x_corner_image(at: Point2<f64>, angles: (f64, f64), size: u32) -> GrayImage {
        let (a, b) = (
            Vector2::new(angles.0.cos(), angles.0.sin()),
            Vector2::new(angles.1.cos(), angles.1.sin()),
        );
        let mut pixels = Vec::new();
        for y in 0..size {
            for x in 0..size {
                let mut sum = 0.0_f64;
                for sy in 0..8 {
                    for sx in 0..8 {
                        let p = Vector2::new(
                            f64::from(x) - 0.5 + (f64::from(sx) + 0.5) / 8.0 - at.x,
                            f64::from(y) - 0.5 + (f64::from(sy) + 0.5) / 8.0 - at.y,
                        );
                        let side = (a.perp(&p) > 0.0) == (b.perp(&p) > 0.0);
                        sum += if side { 40.0 } else { 210.0 };
                    }
                }
                // A grey level.
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                pixels.push((sum / 64.0).round() as u8);
            }
        }
        GrayImage::from_pixels(size, size, pixels).unwrap()
    }

    #[test]
    fn the_refinement_finds_an_ideal_corner_within_a_tenth_of_a_pixel() {
        for (at, angles) in [
            (Point2::new(30.3, 29.6), (0.2, 1.6)),
            (Point2::new(29.8, 30.45), (-0.4, 0.9)),
        ] {
            let image = x_corner_image(at, angles, 61);
            let plane = Plane::of(&image);
            for window_px in [5, 11] {
                let config = CornerConfig {
                    window_px,
                    ..CornerConfig::default()
                };
                let found = refine_subpixel(&plane, &Point2::new(30.0, 30.0), &config).unwrap();
                assert!(
                    (found - at).norm() < 0.1,
                    "window {window_px}: {found} for {at}"
                );
            }
            let corners = x_corners(&image, &CornerConfig::default());
            assert!(
                corners.iter().any(|c| (c.position_px - at).norm() < 0.1),
                "{corners:?}"
            );
        }
    }
}
