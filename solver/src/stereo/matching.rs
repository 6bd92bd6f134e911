//! Correlation matching along the rows of a rectified pair, coarse to fine.
//!
//! The normalised cross-correlation of the `n = w × w` windows around left
//! pixel `(x, y)` and right pixel `(x − s, y)` is
//!
//! ```text
//! ρ(x, y, s) = (Σ L R − n μ_L μ_R) / (‖L − μ_L‖ ‖R − μ_R‖)
//! ```
//!
//! (the windows' means and norms come from integral images, once per image).
//!
//! 1. **Coarse**: both images halved (2 × 2 means); every shift of the whole
//!    range at once per shift, `Σ L R` by running box sums over the region
//!    where the left image has texture. Each left pixel keeps its best
//!    shift, each right pixel its own (the left–right check).
//! 2. **Fine**: at full resolution, each textured left pixel searches
//!    `±r` pixels around twice its coarse shift (or its best coarse
//!    neighbour's) with `Σ L R` summed directly; the peak is refined to
//!    sub-pixel by the parabola through it and its two neighbours,
//!    `δ = (ρ₋ − ρ₊) / (2 (ρ₋ − 2ρ₀ + ρ₊))`.
//! 3. **Left–right check**: the right pixel found searches back over
//!    `±r`; its best shift must be within [`super::StereoConfig::max_left_right_px`]
//!    of the left pixel's, else the match is dropped (occlusions, repeated
//!    texture).
//!
//! **Precision.** For two windows of one signal with independent noise of
//! variance `σ_n²`, `ρ ≈ σ_s² / (σ_s² + σ_n²)`, so `σ_n² ≈ (1 − ρ) var_L`;
//! the shift of a window then has the variance (Förstner's, the inverse of
//! the translation's normal equation, both images noisy)
//! `σ_d² = 2 σ_n² / Σ g_x²` (`g_x` the left window's horizontal gradient),
//! to which the sub-pixel interpolation's own error is added
//! ([`super::StereoConfig::subpixel_floor_px`]). The loss of correlation by
//! foreshortening on slanted surfaces raises `σ_d` there, as it should.

use super::config::{StereoConfig, StereoError};
use super::lsm;
use super::rectify::RectifiedImage;

/// Per pixel of a rectified image, its window's mean and norm — stored over
/// the covered pixels' bounding box only (with a foreground mask, a small
/// part of the image; nothing outside it has a full window).
#[derive(Clone, Debug)]
struct WindowStats {
    width: usize,
    height: usize,
    half: usize,
    /// The box: first column and row, width and height.
    x0: usize,
    y0: usize,
    box_width: usize,
    box_height: usize,
    /// Window mean, grey levels.
    mean: Vec<f32>,
    /// `‖I − μ‖` over the window (0 where the window is not fully covered).
    norm: Vec<f32>,
}

/// Inclusive-exclusive integral image (`(w + 1) × (h + 1)`).
fn integral(width: usize, height: usize, value: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    let stride = width + 1;
    let mut sums = vec![0.0; stride * (height + 1)];
    for y in 0..height {
        let mut row = 0.0;
        for x in 0..width {
            row += value(x, y);
            sums[(y + 1) * stride + x + 1] = sums[y * stride + x + 1] + row;
        }
    }
    sums
}

impl WindowStats {
    /// The statistics of every window that lies wholly on covered pixels.
    fn new(image: &RectifiedImage, half: usize) -> Self {
        let (w, h) = (image.width, image.height);
        let [x0, x1, y0, y1] = image.covered_box;
        let (bw, bh) = (x1 - x0, y1 - y0);
        let mut mean = vec![0.0; bw * bh];
        let mut norm = vec![0.0; bw * bh];
        let at = |x: usize, y: usize| f64::from(image.values[(y0 + y) * w + x0 + x]);
        let sum = integral(bw, bh, at);
        let squares = integral(bw, bh, |x, y| at(x, y) * at(x, y));
        let uncovered = integral(bw, bh, |x, y| {
            if image.covered[(y0 + y) * w + x0 + x] {
                0.0
            } else {
                1.0
            }
        });
        let n = ((2 * half + 1) * (2 * half + 1)) as f64;
        let stride = bw + 1;
        for y in half..bh.saturating_sub(half) {
            for x in half..bw.saturating_sub(half) {
                let box_sum = |s: &[f64]| {
                    let (xa, xb, ya, yb) = (x - half, x + half + 1, y - half, y + half + 1);
                    s[yb * stride + xb] - s[ya * stride + xb] - s[yb * stride + xa]
                        + s[ya * stride + xa]
                };
                if box_sum(&uncovered) > 0.5 {
                    continue;
                }
                let m = box_sum(&sum) / n;
                let variance_sum = (box_sum(&squares) - n * m * m).max(0.0);
                mean[y * bw + x] = m as f32;
                norm[y * bw + x] = variance_sum.sqrt() as f32;
            }
        }
        Self {
            width: w,
            height: h,
            half,
            x0,
            y0,
            box_width: bw,
            box_height: bh,
            mean,
            norm,
        }
    }

    /// The window's mean and norm at `(x, y)` (a norm of 0: no full window).
    #[inline]
    fn get(&self, x: usize, y: usize) -> (f32, f32) {
        let (bx, by) = (x.wrapping_sub(self.x0), y.wrapping_sub(self.y0));
        if bx < self.box_width && by < self.box_height {
            let k = by * self.box_width + bx;
            (self.mean[k], self.norm[k])
        } else {
            (0.0, 0.0)
        }
    }

    /// The pixels with a full window of at least `min_norm`.
    fn textured(&self, min_norm: f32) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.norm
            .iter()
            .enumerate()
            .filter(move |(_, n)| **n >= min_norm)
            .map(|(k, _)| (self.x0 + k % self.box_width, self.y0 + k / self.box_width))
    }
}

/// The image halved: 2 × 2 means, covered where all four are.
fn halve(image: &RectifiedImage) -> RectifiedImage {
    let (w, h) = (image.width / 2, image.height / 2);
    let mut values = vec![0.0; w * h];
    let mut covered = vec![false; w * h];
    let [x0, x1, y0, y1] = image.covered_box;
    let covered_box = [x0 / 2, x1.div_ceil(2).min(w), y0 / 2, y1.div_ceil(2).min(h)];
    for y in covered_box[2]..covered_box[3] {
        for x in covered_box[0]..covered_box[1] {
            let k = [
                2 * y * image.width + 2 * x,
                2 * y * image.width + 2 * x + 1,
                (2 * y + 1) * image.width + 2 * x,
                (2 * y + 1) * image.width + 2 * x + 1,
            ];
            values[y * w + x] = 0.25 * k.iter().map(|&i| image.values[i]).sum::<f32>();
            covered[y * w + x] = k.iter().all(|&i| image.covered[i]);
        }
    }
    RectifiedImage {
        width: w,
        height: h,
        values,
        covered_box,
        covered,
    }
}

/// One accepted match of a left rectified pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelMatch {
    /// The left rectified pixel's column and row.
    pub x: u32,
    /// Its row.
    pub y: u32,
    /// Shift `s` (left column minus right column), pixels, sub-pixel.
    pub shift_px: f32,
    /// Correlation of the left window with the warped right one.
    pub correlation: f32,
    /// Standard deviation of the shift, pixels.
    pub sigma_px: f32,
}

/// The matches of a rectified left image, row by row.
#[derive(Clone, Debug, PartialEq)]
pub struct DisparityMap {
    /// Width of the left rectified image, pixels.
    pub width: usize,
    /// Its height, pixels.
    pub height: usize,
    /// The accepted matches, in row order.
    pub matches: Vec<PixelMatch>,
}

/// Counts of why pixels did not get a disparity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MatchCounts {
    /// Textured pixels that were searched.
    pub searched: usize,
    /// Accepted matches.
    pub matched: usize,
    /// No coarse start within reach.
    pub no_start: usize,
    /// Best correlation below the threshold.
    pub weak: usize,
    /// Peak at the end of the search range.
    pub at_range_end: usize,
    /// Failed the left–right check.
    pub inconsistent: usize,
    /// The least-squares refinement diverged or left the image.
    pub not_refined: usize,
}

/// Per pixel of a whole image, its window's mean and `1 / ‖I − μ‖` — 0
/// where the window is not full or its texture below `min_norm`, so that
/// its correlation comes out 0 and never wins.
fn dense_stats(stats: &WindowStats, min_norm: f32) -> (Vec<f32>, Vec<f32>) {
    let mut mean = vec![0.0; stats.width * stats.height];
    let mut inverse_norm = vec![0.0; stats.width * stats.height];
    for by in 0..stats.box_height {
        for bx in 0..stats.box_width {
            let (m, norm) = (
                stats.mean[by * stats.box_width + bx],
                stats.norm[by * stats.box_width + bx],
            );
            if norm >= min_norm && norm > 0.0 {
                let k = (stats.y0 + by) * stats.width + stats.x0 + bx;
                mean[k] = m;
                inverse_norm[k] = 1.0 / norm;
            }
        }
    }
    (mean, inverse_norm)
}

/// The running sums of `values` over windows of `2 half + 1` into `out`
/// (at the windows' centres).
fn window_sums(values: &[f32], half: usize, out: &mut [f32]) {
    let n = values.len();
    let mut running: f32 = values[..(2 * half + 1).min(n)].iter().sum();
    for c in half..n.saturating_sub(half) {
        out[c] = running;
        if c + half + 1 < n {
            running += values[c + half + 1] - values[c - half];
        }
    }
}

/// Where `rho` beats `best`, takes it and shift `s`.
fn keep_best(rho: &[f32], s: i32, best: &mut [f32], best_shift: &mut [i32]) {
    for (&value, (best, shift)) in rho.iter().zip(best.iter_mut().zip(best_shift)) {
        if value > *best {
            *best = value;
            *shift = s;
        }
    }
}

/// The shift of the best coarse match per left pixel (`i32::MIN`: none) and
/// its correlation: every shift of `range` swept over the region of
/// textured left pixels, each right pixel keeping its own best (the
/// left–right check). The loops run over contiguous rows, so they
/// vectorise.
fn coarse_shifts(
    left: &RectifiedImage,
    right: &RectifiedImage,
    range: (i32, i32),
    config: &StereoConfig,
) -> (Vec<i32>, Vec<f32>) {
    let half = config.coarse_window_px / 2;
    let n = ((2 * half + 1) * (2 * half + 1)) as f32;
    let (ls, rs) = (WindowStats::new(left, half), WindowStats::new(right, half));
    let min_norm = config.min_texture_grey as f32 * n.sqrt();
    let (w, h) = (left.width, left.height);
    // The region of textured left pixels.
    let Some((x_lo, x_hi, y_lo, y_hi)) = ls.textured(min_norm).fold(None, |b, (x, y)| {
        Some(b.map_or(
            (x, x, y, y),
            |(a, b, c, d): (usize, usize, usize, usize)| (a.min(x), b.max(x), c.min(y), d.max(y)),
        ))
    }) else {
        return (vec![i32::MIN; w * h], vec![f32::NAN; w * h]);
    };
    let (rows, cols) = (y_hi - y_lo + 1 + 2 * half, x_hi - x_lo + 1 + 2 * half);
    let mut sweep = Sweep {
        left,
        right,
        half,
        n,
        origin: (x_lo - half, y_lo - half),
        size: (cols, rows),
        left_stats: dense_stats(&ls, min_norm),
        right_stats: dense_stats(&rs, f32::MIN_POSITIVE),
        best_left: (vec![f32::NEG_INFINITY; w * h], vec![i32::MIN; w * h]),
        best_right: (
            vec![f32::NEG_INFINITY; right.width * right.height],
            vec![i32::MIN; right.width * right.height],
        ),
        row_sums: vec![0.0; rows * cols],
        products: vec![0.0; cols],
        column: vec![0.0; cols],
        rho: vec![0.0; cols],
    };
    for s in range.0..=range.1 {
        sweep.shift(s);
    }
    sweep.consistent(config.coarse_min_correlation as f32)
}

/// The state of the coarse sweep over the region `origin`, `size` (columns,
/// rows) of the left image.
struct Sweep<'a> {
    left: &'a RectifiedImage,
    right: &'a RectifiedImage,
    half: usize,
    n: f32,
    origin: (usize, usize),
    size: (usize, usize),
    /// Per pixel of either image, window mean and inverse norm.
    left_stats: (Vec<f32>, Vec<f32>),
    right_stats: (Vec<f32>, Vec<f32>),
    /// Per pixel of either image, its best correlation and shift so far.
    best_left: (Vec<f32>, Vec<i32>),
    best_right: (Vec<f32>, Vec<i32>),
    row_sums: Vec<f32>,
    products: Vec<f32>,
    column: Vec<f32>,
    rho: Vec<f32>,
}

impl Sweep<'_> {
    /// Correlates every window of the region at shift `s`.
    fn shift(&mut self, s: i32) {
        let (w, rw) = (self.left.width, self.right.width);
        let ((col0, row0), (cols, rows), half) = (self.origin, self.size, self.half);
        // The columns c whose right pixel col0 + c − s is in the image.
        let c_lo = (i64::from(s) - col0 as i64).clamp(0, cols as i64) as usize;
        let c_hi =
            (rw as i64 + i64::from(s) - col0 as i64).clamp(c_lo as i64, cols as i64) as usize;
        if c_hi <= c_lo {
            return;
        }
        let right_start = (col0 as i64 + c_lo as i64 - i64::from(s)) as usize;
        // Σ over each row's window of L(x) R(x − s), then down the columns.
        for r in 0..rows {
            let y = row0 + r;
            self.products.fill(0.0);
            let lrow = &self.left.values[y * w + col0 + c_lo..y * w + col0 + c_hi];
            let rrow =
                &self.right.values[y * rw + right_start..y * rw + right_start + (c_hi - c_lo)];
            for ((p, l), r) in self.products[c_lo..c_hi].iter_mut().zip(lrow).zip(rrow) {
                *p = l * r;
            }
            window_sums(
                &self.products,
                half,
                &mut self.row_sums[r * cols..(r + 1) * cols],
            );
        }
        self.column.fill(0.0);
        for r in 0..(2 * half + 1).min(rows) {
            for (c, v) in self
                .column
                .iter_mut()
                .zip(&self.row_sums[r * cols..(r + 1) * cols])
            {
                *c += v;
            }
        }
        let (a, b) = (c_lo.max(half), c_hi.min(cols.saturating_sub(half)));
        for r in half..rows.saturating_sub(half) {
            if a < b {
                let y = row0 + r;
                let (left_at, right_at) = (y * w + col0 + a, y * rw + right_start + (a - c_lo));
                self.correlate_row(s, (a, b), (left_at, right_at));
            }
            if r + half + 1 < rows {
                let (add, sub) = ((r + half + 1) * cols, (r - half) * cols);
                for (c, value) in self.column.iter_mut().enumerate() {
                    *value += self.row_sums[add + c] - self.row_sums[sub + c];
                }
            }
        }
    }

    /// `ρ` of region columns `a..b` of one row (left pixels from `left_at`,
    /// right from `right_at`), kept where it is either side's best.
    fn correlate_row(
        &mut self,
        s: i32,
        (a, b): (usize, usize),
        (left_at, right_at): (usize, usize),
    ) {
        let len = b - a;
        let (l, r) = (left_at..left_at + len, right_at..right_at + len);
        let terms = self.column[a..b]
            .iter()
            .zip(&self.left_stats.0[l.clone()])
            .zip(&self.left_stats.1[l.clone()])
            .zip(&self.right_stats.0[r.clone()])
            .zip(&self.right_stats.1[r.clone()]);
        for (value, ((((sum, ml), il), mr), ir)) in self.rho[..len].iter_mut().zip(terms) {
            *value = (sum - self.n * ml * mr) * il * ir;
        }
        let rho = &self.rho[..len];
        keep_best(
            rho,
            s,
            &mut self.best_left.0[l.clone()],
            &mut self.best_left.1[l],
        );
        keep_best(
            rho,
            s,
            &mut self.best_right.0[r.clone()],
            &mut self.best_right.1[r],
        );
    }

    /// Per left pixel, its best shift and correlation where the correlation
    /// reaches `min_correlation` and the right pixel's own best shift is
    /// within one pixel of it.
    fn consistent(self, min_correlation: f32) -> (Vec<i32>, Vec<f32>) {
        let (w, rw) = (self.left.width, self.right.width);
        let (best, shifts) = &self.best_left;
        let keep = |k: usize| {
            let s = shifts[k];
            if s == i32::MIN || best[k] < min_correlation || self.left_stats.1[k] == 0.0 {
                return false;
            }
            let (x, y) = (k % w, k / w);
            let back = self.best_right.1[y * rw + (x as i64 - i64::from(s)) as usize];
            back != i32::MIN && (back - s).abs() <= 1
        };
        (0..best.len())
            .map(|k| {
                if keep(k) {
                    (shifts[k], best[k])
                } else {
                    (i32::MIN, f32::NAN)
                }
            })
            .unzip()
    }
}

/// `ρ` of left pixel `(x, y)` against right pixel `(x − s, y)`, or `None`
/// where either window is not fully inside and covered.
#[inline]
fn correlation(
    left: &RectifiedImage,
    right: &RectifiedImage,
    ls: &WindowStats,
    rs: &WindowStats,
    (x, y): (usize, usize),
    s: i32,
) -> Option<f32> {
    let xr = x as i32 - s;
    let half = ls.half;
    if xr < half as i32 || xr as usize + half >= rs.width || y < half || y + half >= ls.height {
        return None;
    }
    let xr = xr as usize;
    let ((mean_l, norm_l), (mean_r, norm_r)) = (ls.get(x, y), rs.get(xr, y));
    if norm_l <= 0.0 || norm_r <= 0.0 {
        return None;
    }
    let mut cross = 0.0_f32;
    for dy in 0..=2 * half {
        let yy = y + dy - half;
        let l = &left.values[yy * ls.width + x - half..=yy * ls.width + x + half];
        let r = &right.values[yy * rs.width + xr - half..=yy * rs.width + xr + half];
        cross += l.iter().zip(r).map(|(a, b)| a * b).sum::<f32>();
    }
    let n = ((2 * half + 1) * (2 * half + 1)) as f32;
    Some((cross - n * mean_l * mean_r) / (norm_l * norm_r))
}

/// `ρ` of right pixel `(xr, y)` against left pixel `(xr + s, y)`.
#[inline]
fn correlation_from_right(
    left: &RectifiedImage,
    right: &RectifiedImage,
    ls: &WindowStats,
    rs: &WindowStats,
    (xr, y): (usize, usize),
    s: i32,
) -> Option<f32> {
    let x = xr as i32 + s;
    if x < 0 || x as usize >= ls.width {
        return None;
    }
    correlation(left, right, ls, rs, (x as usize, y), s)
}

/// The coarse start of left pixel `(x, y)` (full resolution): twice its
/// coarse pixel's shift, or its best-correlated coarse neighbour's.
fn coarse_start(
    shifts: &[i32],
    rhos: &[f32],
    coarse_width: usize,
    (x, y): (usize, usize),
) -> Option<i32> {
    let (cx, cy) = (x / 2, y / 2);
    let coarse_height = shifts.len() / coarse_width.max(1);
    if cx >= coarse_width || cy >= coarse_height {
        return None;
    }
    let own = shifts[cy * coarse_width + cx];
    if own != i32::MIN {
        return Some(2 * own);
    }
    let mut best: Option<(f32, i32)> = None;
    for ny in cy.saturating_sub(1)..=(cy + 1).min(coarse_height - 1) {
        for nx in cx.saturating_sub(1)..=(cx + 1).min(coarse_width - 1) {
            let k = ny * coarse_width + nx;
            if shifts[k] != i32::MIN && best.is_none_or(|(rho, _)| rhos[k] > rho) {
                best = Some((rhos[k], shifts[k]));
            }
        }
    }
    best.map(|(_, s)| 2 * s)
}

/// Why a pixel's integer search found no match.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Rejection {
    NoStart,
    Weak,
    AtRangeEnd,
    Inconsistent,
}

impl Rejection {
    fn count(self, counts: &mut MatchCounts) {
        match self {
            Self::NoStart => counts.no_start += 1,
            Self::Weak => counts.weak += 1,
            Self::AtRangeEnd => counts.at_range_end += 1,
            Self::Inconsistent => counts.inconsistent += 1,
        }
    }
}

/// A rectified pair at full resolution with its windows' statistics.
struct Level<'a> {
    left: &'a RectifiedImage,
    right: &'a RectifiedImage,
    ls: &'a WindowStats,
    rs: &'a WindowStats,
}

impl Level<'_> {
    /// The integer shift of left pixel `(x, y)` within `±r` of `start` (and
    /// `range`), its parabola's sub-pixel offset, checked from the right.
    fn integer_match(
        &self,
        (x, y): (usize, usize),
        start: i32,
        (lo, hi): (i32, i32),
        config: &StereoConfig,
        scores: &mut Vec<Option<f32>>,
    ) -> Result<(i32, f32), Rejection> {
        let Self {
            left,
            right,
            ls,
            rs,
        } = *self;
        let radius = config.refine_radius_px as i32;
        let (s_lo, s_hi) = ((start - radius).max(lo), (start + radius).min(hi));
        scores.clear();
        scores.extend((s_lo - 1..=s_hi + 1).map(|s| correlation(left, right, ls, rs, (x, y), s)));
        let (i, rho) = (1..scores.len().saturating_sub(1))
            .filter_map(|i| scores[i].map(|rho| (i, rho)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .ok_or(Rejection::NoStart)?;
        if rho < config.seed_min_correlation as f32 {
            return Err(Rejection::Weak);
        }
        let (Some(before), Some(after)) = (scores[i - 1], scores[i + 1]) else {
            return Err(Rejection::AtRangeEnd);
        };
        let curvature = before - 2.0 * rho + after;
        if curvature >= 0.0 || before > rho || after > rho {
            return Err(Rejection::AtRangeEnd);
        }
        let s = s_lo - 1 + i as i32;
        let xr = (x as i32 - s) as usize;
        let back = (s - radius..=s + radius)
            .filter_map(|t| correlation_from_right(left, right, ls, rs, (xr, y), t).map(|r| (t, r)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if back.is_none_or(|(t, _)| f64::from((t - s).abs()) > config.max_left_right_px) {
            return Err(Rejection::Inconsistent);
        }
        Ok((s, 0.5 * (before - after) / curvature))
    }
}

/// Matches the rectified left image against the right over shifts
/// `shift_range_px` (left column minus right column, pixels).
pub(super) fn match_rows(
    left: &RectifiedImage,
    right: &RectifiedImage,
    shift_range_px: (f64, f64),
    config: &StereoConfig,
) -> Result<(DisparityMap, MatchCounts), StereoError> {
    if left.height != right.height {
        return Err(StereoError::RowsDiffer {
            left: left.height,
            right: right.height,
        });
    }
    let (lo, hi) = (
        shift_range_px.0.floor() as i32,
        shift_range_px.1.ceil() as i32,
    );
    let (coarse_left, coarse_right) = (halve(left), halve(right));
    let (shifts, rhos) = coarse_shifts(
        &coarse_left,
        &coarse_right,
        (lo.div_euclid(2) - 1, hi.div_euclid(2) + 1),
        config,
    );
    let half = config.window_px / 2;
    let (ls, rs) = (WindowStats::new(left, half), WindowStats::new(right, half));
    let n = ((2 * half + 1) * (2 * half + 1)) as f32;
    let min_norm = config.min_texture_grey as f32 * n.sqrt();
    let level = Level {
        left,
        right,
        ls: &ls,
        rs: &rs,
    };
    let floor = config.subpixel_floor_px * config.subpixel_floor_px;
    let right_samples = lsm::RightImage::new(right);
    let mut window = lsm::Window::new(half);
    let (w, h) = (left.width, left.height);
    let mut map = DisparityMap {
        width: w,
        height: h,
        matches: Vec::new(),
    };
    let mut counts = MatchCounts::default();
    let step = config.step_px.max(1);
    let mut scores = Vec::with_capacity(2 * config.refine_radius_px + 3);
    // The last refined pixel and its parameters.
    let mut previous: Option<((usize, usize), lsm::Parameters)> = None;
    for y in (half..h.saturating_sub(half)).step_by(step) {
        for x in (half..w.saturating_sub(half)).step_by(step) {
            if ls.get(x, y).1 < min_norm {
                continue;
            }
            counts.searched += 1;
            let Some(start) = coarse_start(&shifts, &rhos, coarse_left.width, (x, y)) else {
                counts.no_start += 1;
                continue;
            };
            let (s, delta) = match level.integer_match((x, y), start, (lo, hi), config, &mut scores)
            {
                Ok(found) => found,
                Err(rejection) => {
                    rejection.count(&mut counts);
                    continue;
                }
            };
            let neighbour = previous
                .as_ref()
                .filter(|(at, _)| *at == (x - step, y))
                .map(|(_, parameters)| parameters);
            let refined = lsm::refine(
                left,
                &right_samples,
                (x, y),
                &mut window,
                f64::from(s as f32 + delta),
                neighbour,
            );
            previous = refined.map(|r| ((x, y), r.parameters));
            let Some(refined) = refined else {
                counts.not_refined += 1;
                continue;
            };
            if refined.correlation < config.min_correlation {
                counts.weak += 1;
                continue;
            }
            map.matches.push(PixelMatch {
                x: x as u32,
                y: y as u32,
                shift_px: refined.shift_px as f32,
                correlation: refined.correlation as f32,
                sigma_px: (refined.sigma_px * refined.sigma_px + floor).sqrt() as f32,
            });
            counts.matched += 1;
        }
    }
    Ok((map, counts))
}
