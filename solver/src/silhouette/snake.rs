//! Least-squares B-spline snakes (after Gruen and Li 1997, image-space
//! version): a closed uniform cubic B-spline refined by least squares so
//! that it runs along the edges of an edge field, held smooth by its own
//! geometry.
//!
//! ## The curve
//!
//! `N` control points `P_i` (cyclic), on span `i` at `u ∈ [0, 1)`:
//!
//! ```text
//! c(i + u) = b₀(u) P_{i−1} + b₁(u) P_i + b₂(u) P_{i+1} + b₃(u) P_{i+2},
//! b₀ = (1 − u)³/6, b₁ = (3u³ − 6u² + 4)/6, b₂ = (−3u³ + 3u² + 3u + 1)/6, b₃ = u³/6
//! ```
//!
//! ## Observations, per iteration
//!
//! - **Edges**: at each of [`SnakeConfig::samples_per_span`] samples per span,
//!   point `c_k` with unit normal `n_k`, the edge is searched along the normal
//!   within ±[`SnakeConfig::search_px`] — the strongest rise of the edge field
//!   `p` along `n` (outside to inside), nearer edges preferred (a rise at the
//!   reach counts 30 % of one on the curve: a coarse level's long reach
//!   would otherwise jump to a neighbouring limb or a strong texture edge;
//!   on the textured body refined from its projected outline, 91.5 % of the
//!   points end within 1 px of the truth instead of 79 %), its sub-pixel
//!   place `e_k` from the
//!   parabola through the peak — and observed as `n_kᵀ (c(t_k) − e_k) = 0`,
//!   weighted by the edge's strength relative to the strongest. Samples with
//!   no edge above [`SnakeConfig::min_edge`] observe nothing.
//! - **Smoothness**: `P_{i−1} − 2 P_i + P_{i+1} = 0`, in both coordinates,
//!   weight [`SnakeConfig::smoothness`] (the snake's internal energy, as
//!   pseudo-observations).
//!
//! The normal equations are block-banded and cyclic (2 × 2 blocks, three
//! off-diagonals), solved by conjugate gradients with a Jacobi
//! preconditioner; the iterations stop when no control point moves by more
//! than [`SnakeConfig::converged_px`].
//!
//! ## The edge field
//!
//! [`EdgeField::from_mask`] blurs a foreground mask (the silhouette against
//! the clean plate: the clothing's texture adds no edges);
//! [`EdgeField::from_image`] takes the grey levels (for an outline sketched
//! on an image with no plate).

use nalgebra::{Matrix2, Point2, Vector2};

use super::foreground::SilhouetteError;
use crate::image::{GrayImage, Mask};

/// Settings of a snake. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnakeConfig {
    /// Distance of the control points along the outline, pixels.
    pub control_spacing_px: f64,
    /// Edge samples per span.
    pub samples_per_span: usize,
    /// How far along the normal an edge is searched, pixels.
    pub search_px: f64,
    /// Weight of the smoothness pseudo-observations against an edge of full
    /// strength.
    pub smoothness: f64,
    /// Weakest edge observed, as a fraction of the strongest.
    pub min_edge: f64,
    /// Most iterations.
    pub max_iterations: usize,
    /// Converged when the curve moves less across itself (RMS), pixels.
    pub converged_px: f64,
}

impl Default for SnakeConfig {
    fn default() -> Self {
        Self {
            control_spacing_px: 4.0,
            samples_per_span: 4,
            search_px: 3.0,
            smoothness: 0.3,
            min_edge: 0.2,
            max_iterations: 12,
            converged_px: 0.05,
        }
    }
}

/// Weight of the pseudo-observation "no step" per control point, against
/// an edge of full strength.
const STEP_DAMPING: f64 = 0.1;

/// How much weaker an edge at the search's reach counts than one on the
/// curve (0: not at all).
const EDGE_DISTANCE_PRIOR: f64 = 0.7;

/// A smoothed scalar image whose rise marks the outline.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeField {
    width: usize,
    height: usize,
    /// The field's gradient (central differences of the blurred values).
    gradient: Vec<[f32; 2]>,
}

/// A separable Gaussian blur of σ `sigma_px` (kernel to ±3σ, clamped edges).
fn blur(width: usize, height: usize, values: &[f32], sigma_px: f64) -> Vec<f32> {
    if sigma_px <= 0.0 {
        return values.to_vec();
    }
    let radius = (3.0 * sigma_px).ceil() as i64;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|k| libm::exp(-(k * k) as f64 / (2.0 * sigma_px * sigma_px)) as f32)
        .collect();
    let total: f32 = kernel.iter().sum();
    let pass = |input: &[f32], along_x: bool| {
        let mut out = vec![0.0; input.len()];
        for y in 0..height {
            for x in 0..width {
                let mut sum = 0.0;
                for (k, weight) in kernel.iter().enumerate() {
                    let offset = k as i64 - radius;
                    let (sx, sy) = if along_x {
                        ((x as i64 + offset).clamp(0, width as i64 - 1) as usize, y)
                    } else {
                        (x, (y as i64 + offset).clamp(0, height as i64 - 1) as usize)
                    };
                    sum += weight * input[sy * width + sx];
                }
                out[y * width + x] = sum / total;
            }
        }
        out
    };
    pass(&pass(values, true), false)
}

impl EdgeField {
    /// The foreground `mask` (1 inside) blurred by `sigma_px`.
    #[must_use]
    pub fn from_mask(mask: &Mask, sigma_px: f64) -> Self {
        let (w, h) = (mask.width() as usize, mask.height() as usize);
        let values: Vec<f32> = mask
            .bits()
            .iter()
            .map(|&b| f32::from(u8::from(b)))
            .collect();
        Self::new(w, h, &blur(w, h, &values, sigma_px))
    }

    fn new(width: usize, height: usize, values: &[f32]) -> Self {
        let mut gradient = vec![[0.0; 2]; width * height];
        for y in 1..height.saturating_sub(1) {
            for x in 1..width.saturating_sub(1) {
                let k = y * width + x;
                gradient[k] = [
                    0.5 * (values[k + 1] - values[k - 1]),
                    0.5 * (values[k + width] - values[k - width]),
                ];
            }
        }
        Self {
            width,
            height,
            gradient,
        }
    }

    /// The grey levels of `image` blurred by `sigma_px` (for a body brighter
    /// than its surroundings; a darker one is found with the sketch's
    /// orientation reversed).
    #[must_use]
    pub fn from_image(image: &GrayImage, sigma_px: f64) -> Self {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let values: Vec<f32> = image.pixels().iter().map(|&p| f32::from(p)).collect();
        Self::new(w, h, &blur(w, h, &values, sigma_px))
    }

    /// The field's gradient at `p` (bilinear; `None` outside the image).
    fn gradient_at(&self, p: &Point2<f64>) -> Option<Vector2<f64>> {
        let inside = p.x >= 0.0
            && p.y >= 0.0
            && p.x < (self.width - 1) as f64
            && p.y < (self.height - 1) as f64;
        if !inside {
            return None;
        }
        let (x0, y0) = (p.x as usize, p.y as usize);
        let (fx, fy) = (p.x - x0 as f64, p.y - y0 as f64);
        let g = |x: usize, y: usize| {
            let [gx, gy] = self.gradient[y * self.width + x];
            Vector2::new(f64::from(gx), f64::from(gy))
        };
        let top = g(x0, y0) + (g(x0 + 1, y0) - g(x0, y0)) * fx;
        let bottom = g(x0, y0 + 1) + (g(x0 + 1, y0 + 1) - g(x0, y0 + 1)) * fx;
        Some(top + (bottom - top) * fy)
    }
}

/// A closed uniform cubic B-spline in image coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct Snake {
    /// The control points, pixels.
    pub control_points: Vec<Point2<f64>>,
}

/// How a refinement went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnakeReport {
    /// Iterations run.
    pub iterations: usize,
    /// Edge samples observed in the last iteration.
    pub observed: usize,
    /// Samples in all.
    pub samples: usize,
    /// RMS distance of the curve to the edges found, pixels.
    pub rms_px: f64,
}

/// The basis weights at `u` and their derivatives.
fn basis(u: f64) -> ([f64; 4], [f64; 4]) {
    let (u2, u3) = (u * u, u * u * u);
    (
        [
            (1.0 - u).powi(3) / 6.0,
            (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
            (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
            u3 / 6.0,
        ],
        [
            -(1.0 - u).powi(2) / 2.0,
            (3.0 * u2 - 4.0 * u) / 2.0,
            (-3.0 * u2 + 2.0 * u + 1.0) / 2.0,
            u2 / 2.0,
        ],
    )
}

/// The cyclic block-banded normal equations: per control point, its 2 × 2
/// blocks with itself and the next three.
struct Banded {
    blocks: Vec<[Matrix2<f64>; 4]>,
    rhs: Vec<Vector2<f64>>,
}

impl Banded {
    fn new(n: usize) -> Self {
        Self {
            blocks: vec![[Matrix2::zeros(); 4]; n],
            rhs: vec![Vector2::zeros(); n],
        }
    }

    /// Adds the observation `Σ_a J_a · P_{i_a} = r` (rows `J_a` are 1 × 2,
    /// weight `w`) to the normal equations.
    fn add(&mut self, indices: &[usize], rows: &[Vector2<f64>], residual: f64, weight: f64) {
        let n = self.blocks.len();
        for (a, (&i, ja)) in indices.iter().zip(rows).enumerate() {
            self.rhs[i] += ja * (weight * residual);
            for (&j, jb) in indices.iter().zip(rows).skip(a) {
                let d = (j + n - i) % n;
                let block = ja * jb.transpose() * weight;
                if d < 4 {
                    self.blocks[i][d] += block;
                } else {
                    // j before i around the cycle: store as (j, i).
                    self.blocks[j][(i + n - j) % n] += block.transpose();
                }
            }
        }
    }

    /// `H x`, with the stored upper band mirrored.
    fn apply(&self, x: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
        let n = x.len();
        let mut y = vec![Vector2::zeros(); n];
        for (i, blocks) in self.blocks.iter().enumerate() {
            y[i] += blocks[0] * x[i];
            for (d, block) in blocks.iter().enumerate().skip(1) {
                let j = (i + d) % n;
                if j == i {
                    continue;
                }
                y[i] += block * x[j];
                y[j] += block.transpose() * x[i];
            }
        }
        y
    }

    /// Conjugate gradients, preconditioned by the diagonal blocks.
    fn solve(&self) -> Option<Vec<Vector2<f64>>> {
        let n = self.rhs.len();
        let inverse: Option<Vec<Matrix2<f64>>> =
            self.blocks.iter().map(|b| b[0].try_inverse()).collect();
        let inverse = inverse?;
        let dot = |a: &[Vector2<f64>], b: &[Vector2<f64>]| {
            a.iter().zip(b).map(|(p, q)| p.dot(q)).sum::<f64>()
        };
        let mut x = vec![Vector2::zeros(); n];
        let mut r = self.rhs.clone();
        let mut z: Vec<Vector2<f64>> = inverse.iter().zip(&r).map(|(m, v)| m * v).collect();
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        let target = 1e-20 * dot(&self.rhs, &self.rhs).max(f64::MIN_POSITIVE);
        for _ in 0..4 * n + 20 {
            if dot(&r, &r) <= target {
                break;
            }
            let hp = self.apply(&p);
            let alpha = rz / dot(&p, &hp);
            if !alpha.is_finite() {
                return None;
            }
            for k in 0..n {
                x[k] += p[k] * alpha;
                r[k] -= hp[k] * alpha;
            }
            z = inverse.iter().zip(&r).map(|(m, v)| m * v).collect();
            let rz_next = dot(&r, &z);
            let beta = rz_next / rz;
            rz = rz_next;
            for k in 0..n {
                p[k] = z[k] + p[k] * beta;
            }
        }
        Some(x)
    }
}

impl Snake {
    /// The snake through a closed polyline (a traced outline or a sketch,
    /// image coordinates): control points every
    /// [`SnakeConfig::control_spacing_px`] along it, fitted to the
    /// polyline's points by least squares.
    ///
    /// # Errors
    /// A polyline too short for four control points.
    pub fn through(
        polyline: &[Point2<f64>],
        config: &SnakeConfig,
    ) -> Result<Self, SilhouetteError> {
        let length: f64 = polyline
            .iter()
            .zip(polyline.iter().cycle().skip(1))
            .map(|(a, b)| (b - a).norm())
            .sum();
        let n = (length / config.control_spacing_px.max(0.5)).round() as usize;
        if n < 4 || polyline.len() < 4 {
            return Err(SilhouetteError::TooShort { length_px: length });
        }
        // The polyline resampled at equal arc lengths: 4 points per span.
        let targets = resample(polyline, 4 * n, length);
        let mut snake = Self {
            control_points: (0..n).map(|i| targets[4 * i]).collect(),
        };
        let mut normal = Banded::new(n);
        for (k, target) in targets.iter().enumerate() {
            let t = k as f64 / 4.0;
            let (indices, weights, _) = snake.span(t);
            for axis in 0..2 {
                let rows: Vec<Vector2<f64>> = weights
                    .iter()
                    .map(|w| {
                        if axis == 0 {
                            Vector2::new(*w, 0.0)
                        } else {
                            Vector2::new(0.0, *w)
                        }
                    })
                    .collect();
                normal.add(&indices, &rows, target[axis], 1.0);
            }
        }
        snake.add_smoothness(&mut normal, 0.05, true);
        let solved = normal.solve().ok_or(SilhouetteError::Degenerate)?;
        snake.control_points = solved.into_iter().map(Point2::from).collect();
        Ok(snake)
    }

    /// Span `t`'s four control point indices, basis weights and their
    /// derivatives.
    fn span(&self, t: f64) -> ([usize; 4], [f64; 4], [f64; 4]) {
        let n = self.control_points.len();
        let span = t.floor();
        let u = t - span;
        let i = (span as i64).rem_euclid(n as i64) as usize;
        let (b, db) = basis(u);
        ([(i + n - 1) % n, i, (i + 1) % n, (i + 2) % n], b, db)
    }

    /// The curve's point and unit normal (to its right on screen: outwards
    /// for a clockwise outline) at parameter `t` (spans).
    #[must_use]
    pub fn point_and_normal(&self, t: f64) -> (Point2<f64>, Vector2<f64>) {
        let (indices, b, db) = self.span(t);
        let mut point = Vector2::zeros();
        let mut tangent = Vector2::zeros();
        for k in 0..4 {
            point += self.control_points[indices[k]].coords * b[k];
            tangent += self.control_points[indices[k]].coords * db[k];
        }
        let normal = Vector2::new(tangent.y, -tangent.x)
            .try_normalize(f64::MIN_POSITIVE)
            .unwrap_or_default();
        (Point2::from(point), normal)
    }

    /// Points along the curve, `per_span` per span.
    #[must_use]
    pub fn points(&self, per_span: usize) -> Vec<Point2<f64>> {
        let m = self.control_points.len() * per_span.max(1);
        (0..m)
            .map(|k| self.point_and_normal(k as f64 / per_span.max(1) as f64).0)
            .collect()
    }

    /// Adds the smoothness pseudo-observations (values: the current second
    /// differences when `absolute`, else their change from now).
    fn add_smoothness(&self, normal: &mut Banded, weight: f64, absolute: bool) {
        let n = self.control_points.len();
        for i in 0..n {
            let indices = [(i + n - 1) % n, i, (i + 1) % n];
            let second = self.control_points[indices[0]].coords
                - 2.0 * self.control_points[i].coords
                + self.control_points[indices[2]].coords;
            for axis in 0..2 {
                let unit = if axis == 0 {
                    Vector2::x()
                } else {
                    Vector2::y()
                };
                let rows = [unit, unit * -2.0, unit];
                let residual = if absolute { 0.0 } else { -second[axis] };
                normal.add(&indices, &rows, residual, weight);
            }
        }
    }

    /// Refines the snake to the edges of `field` (see the module doc).
    ///
    /// # Errors
    /// Normal equations that cannot be solved (no edge anywhere).
    pub fn refine(
        &mut self,
        field: &EdgeField,
        config: &SnakeConfig,
    ) -> Result<SnakeReport, SilhouetteError> {
        let per_span = config.samples_per_span.max(1);
        let mut report = SnakeReport {
            iterations: 0,
            observed: 0,
            samples: self.control_points.len() * per_span,
            rms_px: 0.0,
        };
        for iteration in 0..config.max_iterations {
            let n = self.control_points.len();
            let edges: Vec<Option<(f64, f64)>> = (0..n * per_span)
                .map(|k| {
                    self.edge_along_normal(field, k as f64 / per_span as f64, config.search_px)
                })
                .collect();
            let strongest = edges.iter().flatten().map(|(_, s)| *s).fold(0.0, f64::max);
            if strongest <= 0.0 {
                return Err(SilhouetteError::NoEdges);
            }
            let mut normal = Banded::new(n);
            let (mut observed, mut squares) = (0, 0.0);
            for (k, edge) in edges.iter().enumerate() {
                let Some((offset, strength)) = *edge else {
                    continue;
                };
                if strength < config.min_edge * strongest {
                    continue;
                }
                let t = k as f64 / per_span as f64;
                let (indices, b, _) = self.span(t);
                let (_, direction) = self.point_and_normal(t);
                let rows: Vec<Vector2<f64>> = b.iter().map(|w| direction * *w).collect();
                // Move the curve by `offset` along its normal.
                normal.add(&indices, &rows, offset, strength / strongest);
                observed += 1;
                squares += offset * offset;
            }
            self.add_smoothness(&mut normal, config.smoothness, false);
            // Edges fix the curve across itself, not along: a small pull of
            // every step towards zero keeps the control points from sliding.
            for blocks in &mut normal.blocks {
                blocks[0] += Matrix2::identity() * STEP_DAMPING;
            }
            let step = normal.solve().ok_or(SilhouetteError::Degenerate)?;
            // The curve's RMS move across itself (sliding along itself
            // changes nothing).
            let moves: f64 = (0..n * per_span)
                .map(|k| {
                    let t = k as f64 / per_span as f64;
                    let (indices, b, _) = self.span(t);
                    let (_, direction) = self.point_and_normal(t);
                    let moved: Vector2<f64> = (0..4).map(|a| step[indices[a]] * b[a]).sum();
                    moved.dot(&direction).powi(2)
                })
                .sum();
            let moved_rms = (moves / (n * per_span) as f64).sqrt();
            for (point, s) in self.control_points.iter_mut().zip(&step) {
                *point += s;
            }
            report = SnakeReport {
                iterations: iteration + 1,
                observed,
                samples: n * per_span,
                rms_px: (squares / observed.max(1) as f64).sqrt(),
            };
            if moved_rms < config.converged_px {
                break;
            }
        }
        Ok(report)
    }

    /// The edge along the normal at `t`: its offset from the curve (pixels,
    /// along the normal) and strength, where the field falls fastest going
    /// outwards.
    fn edge_along_normal(&self, field: &EdgeField, t: f64, search_px: f64) -> Option<(f64, f64)> {
        const STEP_PX: f64 = 0.5;
        let (point, direction) = self.point_and_normal(t);
        let steps = (search_px / STEP_PX).ceil() as i64;
        // How fast the field falls outwards at each offset.
        let fall = |k: i64| -> Option<f64> {
            let gradient = field.gradient_at(&(point + direction * (k as f64 * STEP_PX)))?;
            Some(-gradient.dot(&direction))
        };
        let falls: Vec<Option<f64>> = (-steps - 1..=steps + 1).map(fall).collect();
        // The strongest edge, nearer ones preferred: a far edge must be
        // stronger by the tent's ratio to win (a neighbouring limb's).
        let prior = |i: usize| {
            let offset = (i as f64 - (steps + 1) as f64).abs() / (steps + 1) as f64;
            1.0 - EDGE_DISTANCE_PRIOR * offset
        };
        let (i, peak) = (1..falls.len() - 1)
            .filter_map(|i| falls[i].map(|f| (i, f)))
            .max_by(|a, b| (a.1 * prior(a.0)).total_cmp(&(b.1 * prior(b.0))))?;
        if peak <= 0.0 {
            return None;
        }
        let (before, after) = (falls[i - 1]?, falls[i + 1]?);
        let curvature = before - 2.0 * peak + after;
        let delta = if curvature < 0.0 {
            (0.5 * (before - after) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let offset = ((i as i64 - steps - 1) as f64 + delta) * STEP_PX;
        Some((offset, peak))
    }
}

/// `count` points at equal arc lengths around the closed polyline.
fn resample(polyline: &[Point2<f64>], count: usize, length: f64) -> Vec<Point2<f64>> {
    let spacing = length / count as f64;
    let mut out = Vec::with_capacity(count);
    let mut along = 0.0;
    let mut next = 0.0;
    for (a, b) in polyline.iter().zip(polyline.iter().cycle().skip(1)) {
        let segment = (b - a).norm();
        while next < along + segment && out.len() < count {
            let f = if segment > 0.0 {
                (next - along) / segment
            } else {
                0.0
            };
            out.push(a + (b - a) * f);
            next += spacing;
        }
        along += segment;
    }
    while out.len() < count {
        out.push(polyline[0]);
    }
    out
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn a_rough_sketch_snaps_to_a_disc() {
        // A disc of radius 40 px centred at (80.3, 70.6), antialiased by
        // 4 × 4 sub-samples, on a 160 × 140 image.
        let (w, h, r) = (160_u32, 140_u32, 40.0);
        let centre = Point2::new(80.3, 70.6);
        let pixels = (0..w * h)
            .map(|k| {
                let (x, y) = (f64::from(k % w), f64::from(k / w));
                let inside = (0..16)
                    .filter(|s| {
                        let p = Point2::new(
                            x - 0.375 + 0.25 * f64::from(s % 4),
                            y - 0.375 + 0.25 * f64::from(s / 4),
                        );
                        (p - centre).norm() < r
                    })
                    .count();
                (30.0 + 180.0 * inside as f64 / 16.0).round() as u8
            })
            .collect();
        let image = GrayImage::from_pixels(w, h, pixels).expect("image");
        // A sketch: a clockwise (on screen) polygon 2 px off on average.
        let sketch: Vec<Point2<f64>> = (0..12)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 12.0;
                let radius = r + 2.5 * (3.0 * a).sin();
                centre + Vector2::new(a.cos(), a.sin()) * radius
            })
            .collect();
        let config = SnakeConfig::default();
        let mut snake = Snake::through(&sketch, &config).expect("snake");
        let report = snake
            .refine(&EdgeField::from_image(&image, 1.0), &config)
            .expect("refined");
        let errors: Vec<f64> = snake
            .points(4)
            .iter()
            .map(|p| ((p - centre).norm() - r).abs())
            .collect();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        eprintln!("disc: RMS {rms} px after {report:?}");
        assert!(rms < 0.15, "RMS {rms} px after {report:?}");
        assert!(report.observed * 10 > report.samples * 9, "{report:?}");
        assert!(matches!(
            Snake::through(&sketch[..3], &config),
            Err(SilhouetteError::TooShort { .. })
        ));
    }
}
