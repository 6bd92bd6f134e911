//! Least-squares matching (after Gruen 1985): the correlation's integer
//! shift refined, with the window's shape, by Gauss–Newton on the grey
//! levels themselves.
//!
//! Along the rows of a rectified pair the right window is the left one
//! displaced by a disparity that varies over it — the surface is slanted
//! and curved, which a fixed window ignores (the wider the baseline, the
//! more). Left pixel `(x + i, y + j)` of the window is observed as
//!
//! ```text
//! L(x + i, y + j) = r₀ + r₁ · R(x + i − s(i, j), y + j) + e,
//! s(i, j) = s₀ + s_x i + s_y j + s_xx i² + s_yy j²
//! ```
//!
//! (radiometric offset and gain `r₀`, `r₁`; `R` interpolated bilinearly).
//! With `R_x` the right image's horizontal gradient there, the Jacobian rows
//! are
//!
//! ```text
//! ∂/∂(s₀, s_x, s_y, s_xx, s_yy) = −r₁ R_x · (1, i, j, i², j²),   ∂/∂r₀ = 1,   ∂/∂r₁ = R
//! ```
//!
//! of the model's derivative (the residual's is their negative).
//!
//! `s₀` is the disparity at the window's centre itself, not its average
//! over the window (which a curved limb biases towards the far side). Its
//! standard deviation is the adjustment's own,
//! `σ_s₀ = σ̂₀ √((JᵀJ)⁻¹)₀₀` with `σ̂₀² = Σ e² / (n − u)` — so the
//! misfit of the window model (foreshortening, occlusion) raises it.

use nalgebra::{SMatrix, SVector};

use super::rectify::RectifiedImage;

/// Shape parameters `s₀, s_x, s_y, s_xx, s_yy`, then `r₀`, `r₁`.
const SHAPE: usize = 5;
const OFFSET: usize = SHAPE;
const GAIN: usize = SHAPE + 1;
const PARAMETERS: usize = SHAPE + 2;

/// Iterations at most, and the shift change that ends them, pixels.
const MAX_ITERATIONS: usize = 4;
const CONVERGED_PX: f64 = 0.05;

/// How far the refined shift may move from the correlation's, pixels
/// (beyond: another match, not a refinement of this one).
const MAX_MOVE_PX: f64 = 1.5;

/// Lanes of the sums (the arrays are padded to a multiple, so that the
/// compiler keeps them in SIMD registers).
const LANES: usize = 8;

/// A refined match.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Refined {
    /// `s₀`, pixels.
    pub shift_px: f64,
    /// Its standard deviation, pixels.
    pub sigma_px: f64,
    /// Correlation of the left window with the warped right one.
    pub correlation: f64,
    /// All the parameters, to start a neighbour from.
    pub parameters: Parameters,
}

/// The adjustment's parameters `s₀, s_x, s_y, s_xx, s_yy, r₀, r₁` (the
/// shape terms per scaled window offset).
pub(super) type Parameters = SVector<f64, PARAMETERS>;

/// The right image with what the refinement samples from it: its
/// horizontal gradient (central differences, 0 at the ends) and, per row,
/// the count of covered pixels before each (so a row's stretch is checked
/// at once).
#[derive(Clone, Debug)]
pub(super) struct RightImage<'a> {
    image: &'a RectifiedImage,
    gradient: Vec<f32>,
    /// `covered_before[y (w + 1) + x]`: covered pixels left of `x` in row `y`.
    covered_before: Vec<u32>,
}

impl<'a> RightImage<'a> {
    pub(super) fn new(image: &'a RectifiedImage) -> Self {
        let w = image.width;
        let mut gradient = vec![0.0; image.values.len()];
        let mut covered_before = vec![0; (w + 1) * image.height];
        let [x0, x1, y0, y1] = image.covered_box;
        for y in y0..y1 {
            let row = &image.values[y * w..(y + 1) * w];
            let out = &mut gradient[y * w..(y + 1) * w];
            for x in x0.max(1)..x1.min(w - 1) {
                out[x] = 0.5 * (row[x + 1] - row[x - 1]);
            }
            let counts = &mut covered_before[y * (w + 1)..(y + 1) * (w + 1)];
            let mut count = 0;
            for (x, &c) in image.covered[y * w..(y + 1) * w].iter().enumerate() {
                count += u32::from(c);
                counts[x + 1] = count;
            }
        }
        Self {
            image,
            gradient,
            covered_before,
        }
    }

    /// Whether pixels `x0..=x1` of row `y` are all inside and covered.
    #[inline]
    fn covered(&self, y: usize, x0: f64, x1: f64) -> bool {
        let w = self.image.width;
        if !(x0 >= 0.0 && x1 < (w - 1) as f64) {
            return false;
        }
        let (a, b) = (x0 as usize, x1 as usize + 1);
        let base = y * (w + 1);
        self.covered_before[base + b + 1] - self.covered_before[base + a] == (b - a + 1) as u32
    }
}

/// The window's fixed arrays: per pixel its offset `(i, j)` (scaled by the
/// half side, so the shape terms are of order 1 and the sums keep their
/// precision in `f32`) and the products of the shape terms, padded with
/// zero-weight pixels to a multiple of [`LANES`].
#[derive(Clone, Debug)]
pub(super) struct Window {
    half: usize,
    /// Pixels in the window.
    count: usize,
    offsets: Vec<(i64, i64)>,
    /// `1, i, j, i², j²` per pixel (0 on padding).
    terms: [Vec<f32>; SHAPE],
    /// `terms[a] · terms[b]` for `a ≤ b`, row by row.
    products: Vec<Vec<f32>>,
    scratch: Scratch,
}

/// Per-pixel arrays of one refinement, kept between pixels (padding stays
/// zero).
#[derive(Clone, Debug)]
struct Scratch {
    /// The left window's grey levels.
    observed: Vec<f32>,
    /// The warped right window's.
    value: Vec<f32>,
    /// `∂(r₀ + r₁ R)/∂s₀` per pixel.
    d: Vec<f32>,
    /// Residuals.
    e: Vec<f32>,
    /// `d²`, `d R`, `d e`.
    dd: Vec<f32>,
    dv: Vec<f32>,
    de: Vec<f32>,
}

impl Window {
    pub(super) fn new(half: usize) -> Self {
        let h = half as i64;
        let offsets: Vec<(i64, i64)> = (-h..=h)
            .flat_map(|j| (-h..=h).map(move |i| (i, j)))
            .collect();
        let count = offsets.len();
        let padded = count.div_ceil(LANES) * LANES;
        let scale = 1.0 / half.max(1) as f32;
        let mut terms: [Vec<f32>; SHAPE] = std::array::from_fn(|_| vec![0.0; padded]);
        for (k, &(i, j)) in offsets.iter().enumerate() {
            let (fi, fj) = (i as f32 * scale, j as f32 * scale);
            let all = [1.0, fi, fj, fi * fi, fj * fj];
            for (t, term) in terms.iter_mut().enumerate() {
                term[k] = all[t];
            }
        }
        let mut products = Vec::new();
        for a in 0..SHAPE {
            for b in a..SHAPE {
                products.push(terms[a].iter().zip(&terms[b]).map(|(x, y)| x * y).collect());
            }
        }
        let zeros = vec![0.0; padded];
        Self {
            half,
            count,
            offsets,
            terms,
            products,
            scratch: Scratch {
                observed: zeros.clone(),
                value: zeros.clone(),
                d: zeros.clone(),
                e: zeros.clone(),
                dd: zeros.clone(),
                dv: zeros.clone(),
                de: zeros,
            },
        }
    }
}

/// `Σ aₖ bₖ` in [`LANES`] partial sums.
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0_f32; LANES];
    for (ca, cb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for l in 0..LANES {
            lanes[l] += ca[l] * cb[l];
        }
    }
    lanes.iter().sum()
}

/// Refines the match of left pixel `(x, y)` at shift `start_px` over
/// `window`, the window's shape and radiometry starting from `neighbour`'s
/// (the last refined pixel beside it: the disparity field is smooth, so the
/// adjustment starts close) or else flat; `None` where the window leaves
/// the right image or the adjustment diverges, moves too far or
/// degenerates.
pub(super) fn refine(
    left: &RectifiedImage,
    right: &RightImage<'_>,
    (x, y): (usize, usize),
    window: &mut Window,
    start_px: f64,
    neighbour: Option<&Parameters>,
) -> Option<Refined> {
    let mut p = neighbour.copied().unwrap_or_else(|| {
        let mut flat = Parameters::zeros();
        flat[GAIN] = 1.0;
        flat
    });
    p[0] = start_px;
    for (k, &(i, j)) in window.offsets.iter().enumerate() {
        window.scratch.observed[k] =
            left.values[(y as i64 + j) as usize * left.width + (x as i64 + i) as usize];
    }
    let n = window.count as f64;
    for iteration in 0..MAX_ITERATIONS {
        window.warp(right, (x, y), &p)?;
        let (normal, rhs) = window.normal_equations();
        let factor = Cholesky::new(&normal)?;
        let step = factor.solve(&rhs);
        p += step;
        if !p.iter().all(|v| v.is_finite())
            || (p[0] - start_px).abs() > MAX_MOVE_PX
            || p[GAIN] <= 0.0
        {
            return None;
        }
        if step[0].abs() < CONVERGED_PX || iteration + 1 == MAX_ITERATIONS {
            let Scratch {
                observed, value, e, ..
            } = &window.scratch;
            let sigma0_squared = f64::from(dot(e, e)) / (n - PARAMETERS as f64);
            let ones = &window.terms[0];
            let moments = [
                f64::from(dot(observed, ones)),
                f64::from(dot(value, ones)),
                f64::from(dot(observed, observed)),
                f64::from(dot(value, value)),
                f64::from(dot(observed, value)),
            ];
            return Some(Refined {
                shift_px: p[0],
                sigma_px: (sigma0_squared * factor.inverse_first_diagonal()).sqrt(),
                correlation: correlation_of(&moments, n)?,
                parameters: p,
            });
        }
    }
    None
}

impl Window {
    /// Samples the right window warped by `p` for left pixel `(x, y)`: its
    /// values, the model's derivative by `s₀` and the residuals; `None`
    /// where it leaves the right image's covered pixels.
    fn warp(
        &mut self,
        right: &RightImage<'_>,
        (x, y): (usize, usize),
        p: &Parameters,
    ) -> Option<()> {
        let (offset, gain) = (p[OFFSET] as f32, p[GAIN] as f32);
        let scale = self.half.max(1) as f64;
        let (side, h) = (2 * self.half + 1, self.half as f64);
        let w = right.image.width;
        let Scratch {
            observed,
            value,
            d,
            e,
            ..
        } = &mut self.scratch;
        for (row, j) in (-(self.half as i64)..=self.half as i64).enumerate() {
            // Along the row the right column is x + i − s(i, j), a quadratic
            // in i: its ends and its vertex bound it.
            let fj = j as f64 / scale;
            let (c0, c1, c2) = (
                p[0] + p[2] * fj + if SHAPE > 4 { p[4] * fj * fj } else { 0.0 },
                p[1] / scale,
                p[3] / (scale * scale),
            );
            let column = |i: f64| x as f64 + i - (c0 + c1 * i + c2 * i * i);
            let (mut lo, mut hi) = (column(-h).min(column(h)), column(-h).max(column(h)));
            if c2 != 0.0 {
                let vertex = ((1.0 - c1) / (2.0 * c2)).clamp(-h, h);
                lo = lo.min(column(vertex));
                hi = hi.max(column(vertex));
            }
            let yy = (y as i64 + j) as usize;
            if !right.covered(yy, lo, hi) {
                return None;
            }
            let values = &right.image.values[yy * w..(yy + 1) * w];
            let gradients = &right.gradient[yy * w..(yy + 1) * w];
            for (k, i) in (row * side..(row + 1) * side).zip(-(self.half as i64)..) {
                let at = column(i as f64);
                let x0 = at as usize;
                let f = (at - x0 as f64) as f32;
                let r = values[x0] + f * (values[x0 + 1] - values[x0]);
                let slope = gradients[x0] + f * (gradients[x0 + 1] - gradients[x0]);
                value[k] = r;
                // ∂(r₀ + r₁ R)/∂s = −r₁ R_x.
                d[k] = -gain * slope;
                e[k] = observed[k] - (offset + gain * r);
            }
        }
        Some(())
    }

    /// `JᵀJ` and `Jᵀe` of the last [`Self::warp`], by dot products of the
    /// per-pixel arrays with the window's fixed terms.
    fn normal_equations(&mut self) -> (SMatrix<f64, PARAMETERS, PARAMETERS>, Parameters) {
        let Scratch {
            value,
            d,
            e,
            dd,
            dv,
            de,
            ..
        } = &mut self.scratch;
        for k in 0..self.count {
            dd[k] = d[k] * d[k];
            dv[k] = d[k] * value[k];
            de[k] = d[k] * e[k];
        }
        let mut normal = SMatrix::<f64, PARAMETERS, PARAMETERS>::zeros();
        let mut rhs = Parameters::zeros();
        let mut product = self.products.iter();
        for a in 0..SHAPE {
            for b in a..SHAPE {
                let entry = product.next().map_or(0.0, |t| f64::from(dot(dd, t)));
                normal[(a, b)] = entry;
                normal[(b, a)] = entry;
            }
            let (with_offset, with_gain) = (
                f64::from(dot(d, &self.terms[a])),
                f64::from(dot(dv, &self.terms[a])),
            );
            normal[(a, OFFSET)] = with_offset;
            normal[(OFFSET, a)] = with_offset;
            normal[(a, GAIN)] = with_gain;
            normal[(GAIN, a)] = with_gain;
            rhs[a] = f64::from(dot(de, &self.terms[a]));
        }
        let ones = &self.terms[0];
        let sum_r = f64::from(dot(value, ones));
        normal[(OFFSET, OFFSET)] = self.count as f64;
        normal[(OFFSET, GAIN)] = sum_r;
        normal[(GAIN, OFFSET)] = sum_r;
        normal[(GAIN, GAIN)] = f64::from(dot(value, value));
        rhs[OFFSET] = f64::from(dot(e, ones));
        rhs[GAIN] = f64::from(dot(value, e));
        (normal, rhs)
    }
}

/// The Cholesky factor `L` of a small positive definite matrix, `N = L Lᵀ`
/// (written out: nalgebra's general one is several times slower at this
/// size, which the refinement factors once per iteration per pixel).
struct Cholesky {
    lower: [[f64; PARAMETERS]; PARAMETERS],
}

impl Cholesky {
    /// `None` where `N` is not positive definite (a degenerate window).
    fn new(normal: &SMatrix<f64, PARAMETERS, PARAMETERS>) -> Option<Self> {
        let mut lower = [[0.0; PARAMETERS]; PARAMETERS];
        for r in 0..PARAMETERS {
            for c in 0..=r {
                let value = normal[(r, c)]
                    - lower[r][..c]
                        .iter()
                        .zip(&lower[c][..c])
                        .map(|(a, b)| a * b)
                        .sum::<f64>();
                if r == c {
                    if value.is_nan() || value <= 0.0 {
                        return None;
                    }
                    lower[r][r] = value.sqrt();
                } else {
                    lower[r][c] = value / lower[c][c];
                }
            }
        }
        Some(Self { lower })
    }

    /// `L⁻¹ b` (forward substitution).
    fn forward(&self, b: &[f64; PARAMETERS]) -> [f64; PARAMETERS] {
        let l = &self.lower;
        let mut z = [0.0; PARAMETERS];
        for r in 0..PARAMETERS {
            let mut value = b[r];
            for k in 0..r {
                value -= l[r][k] * z[k];
            }
            z[r] = value / l[r][r];
        }
        z
    }

    /// `N⁻¹ b`: forward, then back substitution.
    fn solve(&self, b: &SVector<f64, PARAMETERS>) -> SVector<f64, PARAMETERS> {
        let l = &self.lower;
        let z = self.forward(&(*b).into());
        let mut x = SVector::<f64, PARAMETERS>::zeros();
        for r in (0..PARAMETERS).rev() {
            let mut value = z[r];
            for k in r + 1..PARAMETERS {
                value -= l[k][r] * x[k];
            }
            x[r] = value / l[r][r];
        }
        x
    }

    /// `(N⁻¹)₀₀ = |L⁻¹ e₀|²`.
    fn inverse_first_diagonal(&self) -> f64 {
        let mut unit = [0.0; PARAMETERS];
        unit[0] = 1.0;
        self.forward(&unit).iter().map(|v| v * v).sum()
    }
}

/// The correlation of a window with its warped match from their moments
/// `Σl, Σr, Σl², Σr², Σlr` (at the last iteration's warp).
fn correlation_of(moments: &[f64; 5], n: f64) -> Option<f64> {
    let [sl, sr, sll, srr, slr] = *moments;
    let cov = slr - sl * sr / n;
    let (vl, vr) = (sll - sl * sl / n, srr - sr * sr / n);
    (vl > 0.0 && vr > 0.0).then(|| cov / (vl * vr).sqrt())
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use nalgebra::{DMatrix, DVector};

    use super::*;
    use crate::lsq::check::{Disagreement, central_differences, compare};

    const WIDTH: usize = 64;
    const HEIGHT: usize = 32;

    /// A fully covered image of `grey(x, y)`.
    fn image(grey: impl Fn(f64, f64) -> f64) -> RectifiedImage {
        let values = (0..HEIGHT)
            .flat_map(|y| (0..WIDTH).map(move |x| (x, y)))
            .map(|(x, y)| grey(x as f64, y as f64) as f32)
            .collect();
        RectifiedImage {
            width: WIDTH,
            height: HEIGHT,
            values,
            covered_box: [0, WIDTH, 0, HEIGHT],
            covered: vec![true; WIDTH * HEIGHT],
        }
    }

    /// A smooth texture of a few wavelengths of 9 to 17 pixels.
    fn texture(x: f64, y: f64) -> f64 {
        100.0
            + 30.0 * (0.37 * x + 0.21 * y).sin()
            + 20.0 * (0.71 * x - 0.45 * y + 1.0).sin()
            + 10.0 * (0.53 * y).cos()
    }

    /// The window's residuals `e` at `p` (left pixel `(x, y)`), and its
    /// analytic Jacobian of the model `r₀ + r₁ R(…)` (the residual's
    /// negative): per pixel `d · (1, i, j, i², j²), 1, R`.
    fn residuals_and_jacobian(
        left: &RectifiedImage,
        right: &RightImage<'_>,
        window: &mut Window,
        (x, y): (usize, usize),
        p: &Parameters,
    ) -> (DVector<f64>, DMatrix<f64>) {
        for (k, &(i, j)) in window.offsets.iter().enumerate() {
            window.scratch.observed[k] =
                left.values[(y as i64 + j) as usize * left.width + (x as i64 + i) as usize];
        }
        window
            .warp(right, (x, y), p)
            .unwrap_or_else(|| panic!("inside"));
        let n = window.count;
        let scratch = &window.scratch;
        let e = DVector::from_iterator(n, scratch.e[..n].iter().map(|&v| f64::from(v)));
        let jacobian = DMatrix::from_fn(n, PARAMETERS, |k, column| match column {
            OFFSET => 1.0,
            GAIN => f64::from(scratch.value[k]),
            a => f64::from(scratch.d[k] * window.terms[a][k]),
        });
        (e, jacobian)
    }

    /// Some states of the adjustment: shifts between pixels, slanted and
    /// curved windows, a gain and an offset.
    fn states() -> [Parameters; 3] {
        [
            Parameters::from_column_slice(&[4.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
            Parameters::from_column_slice(&[3.62, 0.4, -0.3, 0.25, -0.2, 5.0, 0.9]),
            Parameters::from_column_slice(&[5.17, -0.6, 0.5, -0.3, 0.35, -8.0, 1.2]),
        ]
    }

    /// Per state of [`states`], the worst disagreement of the analytic
    /// Jacobian with central differences of the residuals, the left image
    /// [`texture`] matched against `right_image`.
    fn disagreements(right_image: &RectifiedImage) -> Vec<(Parameters, Disagreement)> {
        let left = image(texture);
        let right = RightImage::new(right_image);
        let mut window = Window::new(4);
        let at = (30, 15);
        // The residuals are `f32`: the parameters are scaled by 10³ so that
        // the checker's step is 10⁻³ in them, far above rounding.
        let scale = 1e3;
        states()
            .into_iter()
            .map(|p| {
                let (_, analytic) = residuals_and_jacobian(&left, &right, &mut window, at, &p);
                let mut residual = |q: &DVector<f64>| {
                    let p = Parameters::from_iterator(q.iter().map(|v| v * scale));
                    -residuals_and_jacobian(&left, &right, &mut window, at, &p).0
                };
                let q = DVector::from_iterator(PARAMETERS, p.iter().map(|v| v / scale));
                let numerical = central_differences(&mut residual, &q) / scale;
                let worst = compare(&analytic, &numerical).unwrap_or_else(|| panic!("shapes"));
                (p, worst)
            })
            .collect()
    }

    /// The residual's Jacobian against central differences, on a right
    /// image linear along its rows (slope and level varying from row to
    /// row): there the bilinear interpolation is exact and its derivative
    /// is the sampled gradient, so the two must agree to rounding.
    #[test]
    fn the_jacobian_matches_central_differences_where_rows_are_linear() {
        let right = image(|x, y| 40.0 + 3.0 * y + (1.5 + 0.1 * y) * x);
        for (p, worst) in disagreements(&right) {
            // Measured: below 7·10⁻⁵ (f32 rounding of the residuals).
            assert!(worst.relative < 3e-4, "{p:?}: {worst:?}");
        }
    }

    /// On a smooth texture the model's derivative uses the interpolated
    /// central-difference gradient, not the bilinear interpolant's own
    /// (a step function of the column): they differ by the texture's
    /// curvature over a pixel, a few per cent at these wavelengths.
    #[test]
    fn the_jacobian_follows_central_differences_on_a_smooth_texture() {
        let right = image(|x, y| texture(x + 4.3, y));
        for (p, worst) in disagreements(&right) {
            // Measured: 0.022 to 0.038, all in the shift's columns.
            assert!(worst.relative < 0.06, "{p:?}: {worst:?}");
        }
    }

    /// The normal equations assembled from the window's dot products are
    /// `JᵀJ` and `Jᵀe` of the dense Jacobian.
    #[test]
    fn the_normal_equations_are_those_of_the_jacobian() {
        let left = image(texture);
        let right_image = image(|x, y| 0.8 * texture(x + 4.3, y) + 12.0);
        let right = RightImage::new(&right_image);
        let mut window = Window::new(3);
        let at = (28, 14);
        for p in states() {
            let (e, jacobian) = residuals_and_jacobian(&left, &right, &mut window, at, &p);
            let (normal, rhs) = window.normal_equations();
            let dense_normal = jacobian.transpose() * &jacobian;
            let dense_rhs = jacobian.transpose() * &e;
            let normal = DMatrix::from_column_slice(PARAMETERS, PARAMETERS, normal.as_slice());
            let rhs = DVector::from_column_slice(rhs.as_slice());
            let scale = dense_normal.amax();
            // Sums in f32 lanes: measured below 4·10⁻⁸ of the largest entry.
            assert!((normal - dense_normal).amax() < 1e-6 * scale, "{p:?}");
            assert!((rhs - &dense_rhs).amax() < 1e-6 * scale.max(dense_rhs.amax()));
        }
    }

    /// A texture seen shifted by a known disparity that varies over the
    /// window (slanted: `s = s₀ + a (x − x_c)`), with another gain and
    /// offset: the adjustment, started at the correlation's integer shift,
    /// recovers `s₀` to a small part of a pixel and the slant.
    #[test]
    fn a_known_subpixel_shift_and_slant_are_recovered() {
        let half = 5;
        let (x, y) = (32, 16);
        let left = image(texture);
        for (shift_px, slant) in [(4.37, 0.0), (3.71, 0.04), (6.18, -0.05)] {
            // L(x) = r₀ + r₁ R(x − s(x)): R(u) = (L(x(u)) − r₀) / r₁ with
            // u = x − s₀ − a (x − x_c).
            let (offset, gain) = (6.0, 1.1);
            let right_image = image(|u, v| {
                let at = (u + shift_px - slant * x as f64) / (1.0 - slant);
                (texture(at, v) - offset) / gain
            });
            let right = RightImage::new(&right_image);
            let mut window = Window::new(half);
            let refined = refine(&left, &right, (x, y), &mut window, shift_px.round(), None)
                .unwrap_or_else(|| panic!("refines {shift_px}"));
            // Measured: s₀ within 0.005 px, the slant within 0.005, the level
            // within 0.41 grey levels, correlation above 0.9998.
            assert!(
                (refined.shift_px - shift_px).abs() < 0.01,
                "{shift_px} {slant}: {refined:?}"
            );
            let slant_found = refined.parameters[1] / half as f64;
            assert!((slant_found - slant).abs() < 0.01, "{slant}: {refined:?}");
            // Offset and gain trade against each other over a window whose
            // mean is about 100: their model at that level is what is fixed.
            let level = |offset: f64, gain: f64| offset + gain * 100.0;
            let level_found = level(refined.parameters[OFFSET], refined.parameters[GAIN]);
            assert!(
                (level_found - level(offset, gain)).abs() < 1.0,
                "{refined:?}"
            );
            assert!(
                (refined.parameters[GAIN] - gain).abs() < 0.05,
                "{refined:?}"
            );
            assert!(refined.correlation > 0.999, "{refined:?}");
            assert!(
                refined.sigma_px > 0.0 && refined.sigma_px < 0.05,
                "{refined:?}"
            );
        }
    }
}
