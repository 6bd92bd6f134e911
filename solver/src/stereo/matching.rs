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

use super::lsm;
use super::rectify::RectifiedImage;
use super::{StereoConfig, StereoError};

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
        let covered = (0..w * h).filter(|&k| image.covered[k]);
        let bounds = covered.fold(None, |b: Option<(usize, usize, usize, usize)>, k| {
            let (x, y) = (k % w, k / w);
            Some(b.map_or((x, x, y, y), |(x0, x1, y0, y1)| {
                (x0.min(x), x1.max(x), y0.min(y), y1.max(y))
            }))
        });
        let (x0, x1, y0, y1) = bounds.unwrap_or((0, 0, 0, 0));
        let (bw, bh) = if bounds.is_some() {
            (x1 - x0 + 1, y1 - y0 + 1)
        } else {
            (0, 0)
        };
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
    let mut values = Vec::with_capacity(w * h);
    let mut covered = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let k = [
                2 * y * image.width + 2 * x,
                2 * y * image.width + 2 * x + 1,
                (2 * y + 1) * image.width + 2 * x,
                (2 * y + 1) * image.width + 2 * x + 1,
            ];
            values.push(0.25 * k.iter().map(|&i| image.values[i]).sum::<f32>());
            covered.push(k.iter().all(|&i| image.covered[i]));
        }
    }
    RectifiedImage {
        width: w,
        height: h,
        values,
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

impl DisparityMap {
    /// The shifts as an image (row-major, `NaN` where no match), to show.
    #[must_use]
    pub fn shift_image(&self) -> Vec<f32> {
        let mut image = vec![f32::NAN; self.width * self.height];
        for m in &self.matches {
            image[m.y as usize * self.width + m.x as usize] = m.shift_px;
        }
        image
    }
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

/// The shift of the best coarse match per left pixel (`i32::MIN`: none).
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
    let mut best_left = vec![(f32::NEG_INFINITY, i32::MIN); w * h];
    let mut best_right = vec![(f32::NEG_INFINITY, i32::MIN); right.width * right.height];
    // The region of textured left pixels.
    let Some((x_lo, x_hi, y_lo, y_hi)) = ls.textured(min_norm).fold(None, |b, (x, y)| {
        Some(b.map_or(
            (x, x, y, y),
            |(a, b, c, d): (usize, usize, usize, usize)| (a.min(x), b.max(x), c.min(y), d.max(y)),
        ))
    }) else {
        return (vec![i32::MIN; w * h], vec![f32::NAN; w * h]);
    };
    let window = 2 * half + 1;
    let (rows, cols) = (y_hi - y_lo + 1 + 2 * half, x_hi - x_lo + 1 + 2 * half);
    let (row0, col0) = (y_lo - half, x_lo - half);
    let mut row_sums = vec![0.0_f32; rows * cols];
    let mut column = vec![0.0_f32; cols];
    for s in range.0..=range.1 {
        // Σ over each row's window of L(x) R(x − s), then down the columns.
        for r in 0..rows {
            let y = row0 + r;
            let (lrow, rrow) = (
                &left.values[y * w..(y + 1) * w],
                &right.values[y * right.width..(y + 1) * right.width],
            );
            let product = |x: usize| {
                let xr = x as i32 - s;
                if xr >= 0 && (xr as usize) < right.width {
                    lrow[x] * rrow[xr as usize]
                } else {
                    0.0
                }
            };
            let out = &mut row_sums[r * cols..(r + 1) * cols];
            let mut running: f32 = (col0..col0 + window.min(cols)).map(product).sum();
            for c in half..cols.saturating_sub(half) {
                out[c] = running;
                if c + half + 1 < cols {
                    running += product(col0 + c + half + 1) - product(col0 + c - half);
                }
            }
        }
        column.iter_mut().for_each(|c| *c = 0.0);
        for r in 0..window.min(rows) {
            for (c, v) in column.iter_mut().zip(&row_sums[r * cols..(r + 1) * cols]) {
                *c += v;
            }
        }
        for r in half..rows.saturating_sub(half) {
            let y = row0 + r;
            for c in half..cols.saturating_sub(half) {
                let x = col0 + c;
                let k = y * w + x;
                let xr = x as i32 - s;
                let (mean_l, norm_l) = ls.get(x, y);
                if norm_l < min_norm || xr < 0 || xr as usize >= right.width {
                    continue;
                }
                let kr = y * right.width + xr as usize;
                let (mean_r, norm_r) = rs.get(xr as usize, y);
                if norm_r <= 0.0 {
                    continue;
                }
                let rho = (column[c] - n * mean_l * mean_r) / (norm_l * norm_r);
                if rho > best_left[k].0 {
                    best_left[k] = (rho, s);
                }
                if rho > best_right[kr].0 {
                    best_right[kr] = (rho, s);
                }
            }
            if r + half + 1 < rows {
                let (add, sub) = ((r + half + 1) * cols, (r - half) * cols);
                for (c, value) in column.iter_mut().enumerate() {
                    *value += row_sums[add + c] - row_sums[sub + c];
                }
            }
        }
    }
    let mut shifts = vec![i32::MIN; w * h];
    let mut rhos = vec![f32::NAN; w * h];
    for (k, &(rho, s)) in best_left.iter().enumerate() {
        if s == i32::MIN || rho < config.coarse_min_correlation as f32 {
            continue;
        }
        let (x, y) = (k % w, k / w);
        let xr = x as i32 - s;
        let back = best_right[y * right.width + xr as usize].1;
        if back != i32::MIN && (back - s).abs() <= 1 {
            shifts[k] = s;
            rhos[k] = rho;
        }
    }
    (shifts, rhos)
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
    let radius = config.refine_radius_px as i32;
    let tolerance = config.max_left_right_px as f32;
    let floor = config.subpixel_floor_px * config.subpixel_floor_px;
    let right_samples = lsm::RightImage::new(right);
    let window = lsm::Window::new(half);
    let (w, h) = (left.width, left.height);
    let mut map = DisparityMap {
        width: w,
        height: h,
        matches: Vec::new(),
    };
    let mut counts = MatchCounts::default();
    let step = config.step_px.max(1);
    let mut scores = Vec::with_capacity(2 * config.refine_radius_px + 3);
    for y in (half..h.saturating_sub(half)).step_by(step) {
        for x in (half..w.saturating_sub(half)).step_by(step) {
            let k = y * w + x;
            if ls.get(x, y).1 < min_norm {
                continue;
            }
            counts.searched += 1;
            let Some(start) = coarse_start(&shifts, &rhos, coarse_left.width, (x, y)) else {
                counts.no_start += 1;
                continue;
            };
            let (s_lo, s_hi) = ((start - radius).max(lo), (start + radius).min(hi));
            scores.clear();
            scores.extend(
                (s_lo - 1..=s_hi + 1).map(|s| correlation(left, right, &ls, &rs, (x, y), s)),
            );
            let best = (1..scores.len() - 1)
                .filter_map(|i| scores[i].map(|rho| (i, rho)))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let Some((i, rho)) = best else {
                counts.no_start += 1;
                continue;
            };
            if rho < config.seed_min_correlation as f32 {
                counts.weak += 1;
                continue;
            }
            let (Some(before), Some(after)) = (scores[i - 1], scores[i + 1]) else {
                counts.at_range_end += 1;
                continue;
            };
            let curvature = before - 2.0 * rho + after;
            if curvature >= 0.0 || before > rho || after > rho {
                counts.at_range_end += 1;
                continue;
            }
            let delta = 0.5 * (before - after) / curvature;
            let s = s_lo - 1 + i as i32;
            let xr = (x as i32 - s) as usize;
            let back = (s - radius..=s + radius)
                .filter_map(|t| {
                    correlation_from_right(left, right, &ls, &rs, (xr, y), t).map(|r| (t, r))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if back.is_none_or(|(t, _)| ((t - s) as f32).abs() > tolerance) {
                counts.inconsistent += 1;
                continue;
            }
            let Some(refined) = lsm::refine(
                left,
                &right_samples,
                (x, y),
                &window,
                f64::from(s as f32 + delta),
            ) else {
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
