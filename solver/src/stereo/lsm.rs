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
//! ```text
//! ```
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
const MAX_ITERATIONS: usize = 8;
const CONVERGED_PX: f64 = 0.02;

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
}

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
        let mut covered_before = Vec::with_capacity((w + 1) * image.height);
        for (y, (row, out)) in image
            .values
            .chunks_exact(w)
            .zip(gradient.chunks_exact_mut(w))
            .enumerate()
        {
            for x in 1..w.saturating_sub(1) {
                out[x] = 0.5 * (row[x + 1] - row[x - 1]);
            }
            let mut count = 0;
            covered_before.push(0);
            for &c in &image.covered[y * w..(y + 1) * w] {
                count += u32::from(c);
                covered_before.push(count);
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
        Self {
            half,
            count,
            offsets,
            terms,
            products,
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
/// `window`; `None` where the window leaves the right image or the
/// adjustment diverges, moves too far or degenerates.
pub(super) fn refine(
    left: &RectifiedImage,
    right: &RightImage<'_>,
    (x, y): (usize, usize),
    window: &Window,
    start_px: f64,
) -> Option<Refined> {
    let padded = window.terms[0].len();
    let scale = window.half.max(1) as f64;
    // The shift's terms in pixels per scaled term: s = Σ p_t · term_t.
    let mut p = SVector::<f64, PARAMETERS>::zeros();
    p[0] = start_px;
    p[GAIN] = 1.0;
    let observed: Vec<f32> = window
        .offsets
        .iter()
        .map(|&(i, j)| left.values[(y as i64 + j) as usize * left.width + (x as i64 + i) as usize])
        .chain(std::iter::repeat(0.0))
        .take(padded)
        .collect();
    let (mut value, mut d, mut e, mut dd, mut dv, mut de) = (
        vec![0.0_f32; padded],
        vec![0.0_f32; padded],
        vec![0.0_f32; padded],
        vec![0.0_f32; padded],
        vec![0.0_f32; padded],
        vec![0.0_f32; padded],
    );
    let n = window.count as f64;
    for iteration in 0..MAX_ITERATIONS {
        let (offset, gain) = (p[OFFSET] as f32, p[GAIN] as f32);
        let side = 2 * window.half + 1;
        let w = right.image.width;
        for (row, j) in (-(window.half as i64)..=window.half as i64).enumerate() {
            // Along the row the right column is x + i − s(i, j), a quadratic
            // in i: its ends and its vertex bound it.
            let fj = j as f64 / scale;
            let (c0, c1, c2) = (
                p[0] + p[2] * fj + p[4] * fj * fj,
                p[1] / scale,
                p[3] / (scale * scale),
            );
            let column = |i: f64| x as f64 + i - (c0 + c1 * i + c2 * i * i);
            let h = window.half as f64;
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
            for (k, i) in (row * side..(row + 1) * side).zip(-(window.half as i64)..) {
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
        for k in 0..window.count {
            dd[k] = d[k] * d[k];
            dv[k] = d[k] * value[k];
            de[k] = d[k] * e[k];
        }
        let ones = &window.terms[0];
        let mut normal = SMatrix::<f64, PARAMETERS, PARAMETERS>::zeros();
        let mut rhs = SVector::<f64, PARAMETERS>::zeros();
        let mut product = window.products.iter();
        for a in 0..SHAPE {
            for b in a..SHAPE {
                let entry = product.next().map_or(0.0, |t| f64::from(dot(&dd, t)));
                normal[(a, b)] = entry;
                normal[(b, a)] = entry;
            }
            let (with_offset, with_gain) = (
                f64::from(dot(&d, &window.terms[a])),
                f64::from(dot(&dv, &window.terms[a])),
            );
            normal[(a, OFFSET)] = with_offset;
            normal[(OFFSET, a)] = with_offset;
            normal[(a, GAIN)] = with_gain;
            normal[(GAIN, a)] = with_gain;
            rhs[a] = f64::from(dot(&de, &window.terms[a]));
        }
        let (sum_r, sum_rr) = (f64::from(dot(&value, ones)), f64::from(dot(&value, &value)));
        normal[(OFFSET, OFFSET)] = n;
        normal[(OFFSET, GAIN)] = sum_r;
        normal[(GAIN, OFFSET)] = sum_r;
        normal[(GAIN, GAIN)] = sum_rr;
        rhs[OFFSET] = f64::from(dot(&e, ones));
        rhs[GAIN] = f64::from(dot(&value, &e));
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
            let sum_squares = f64::from(dot(&e, &e));
            let sigma0_squared = sum_squares / (n - PARAMETERS as f64);
            let cofactor = factor.inverse_first_diagonal();
            let moments = [
                f64::from(dot(&observed, ones)),
                sum_r,
                f64::from(dot(&observed, &observed)),
                sum_rr,
                f64::from(dot(&observed, &value)),
            ];
            return Some(Refined {
                shift_px: p[0],
                sigma_px: (sigma0_squared * cofactor).sqrt(),
                correlation: correlation_of(&moments, n)?,
            });
        }
    }
    None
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
                let partial: f64 = (0..c).map(|k| lower[r][k] * lower[c][k]).sum();
                let value = normal[(r, c)] - partial;
                if r == c {
                    if !(value > 0.0) {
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

    /// `N⁻¹ b`: forward, then back substitution.
    fn solve(&self, b: &SVector<f64, PARAMETERS>) -> SVector<f64, PARAMETERS> {
        let l = &self.lower;
        let mut z = [0.0; PARAMETERS];
        for r in 0..PARAMETERS {
            let partial: f64 = (0..r).map(|k| l[r][k] * z[k]).sum();
            z[r] = (b[r] - partial) / l[r][r];
        }
        let mut x = SVector::<f64, PARAMETERS>::zeros();
        for r in (0..PARAMETERS).rev() {
            let partial: f64 = (r + 1..PARAMETERS).map(|k| l[k][r] * x[k]).sum();
            x[r] = (z[r] - partial) / l[r][r];
        }
        x
    }

    /// `(N⁻¹)₀₀ = |L⁻¹ e₀|²`.
    fn inverse_first_diagonal(&self) -> f64 {
        let l = &self.lower;
        let mut z = [0.0; PARAMETERS];
        for r in 0..PARAMETERS {
            let partial: f64 = (0..r).map(|k| l[r][k] * z[k]).sum();
            z[r] = (if r == 0 { 1.0 } else { 0.0 } - partial) / l[r][r];
        }
        z.iter().map(|v| v * v).sum()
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
