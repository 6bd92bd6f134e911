//! Target detection: high-pass filter, threshold, connected regions, centroid
//! (section 2.3 of the paper).
//!
//! Retro-reflective targets are small bright blobs on a darker, uneven
//! background. Detection subtracts a local mean (a box high-pass), then grows
//! regions from local maxima above a grey threshold and reports each region's
//! intensity-weighted centroid.
//!
//! ## OpenPTV-compatible mode
//!
//! [`openptv_highpass`] and [`detect_openptv`] reproduce OpenPTV 0.3.2
//! (`preprocess_image` with `lowpass_dim = 25`, then `target_recognition` after
//! H.-G. Maas, 1990) exactly, integer arithmetic included:
//!
//! - **High-pass**: a box mean `B` of side `n = 2·25 + 1` is subtracted,
//!   `hp = max(image − B, 0)`. Rows first: at column `j` the half-width is
//!   `h = min(25, distance to the nearer edge)`, `R = ⌊S · n / (2h + 1)⌋` with
//!   `S` the sum over `j − h … j + h`. Then columns over `R`: `C` sums rows
//!   `i − h … i + h` and `B = ⌊⌊C / n⌋ / (2h + 1)⌋`, except that near the bottom
//!   edge OpenPTV divides by `2h + 3` (its own quirk, kept for parity).
//! - **Peaks** are scanned in row-major order over rows `1 … H − 2` and columns
//!   `1 … W − 2` on a working copy `M` of `hp` whose accepted pixels are zeroed
//!   at once: a peak is `M(p) > thr` and `M(p) ≥` each of its 8 neighbours.
//! - **Growth** (4-connected, inside the same area): a neighbour `p` of an
//!   accepted pixel `q` joins when `M(p) > thr`, `hp(p) ≤ hp(q) + disco` and
//!   every 4-neighbour of `p` has `hp ≤ hp(q) + disco`.
//! - **Filters**: pixel count and extents within their inclusive limits,
//!   `Σ hp > sumg_min`.
//! - **Position**: `x = Σ j · (hp − thr) / Σ (hp − thr)`, likewise `y`, in this
//!   crate's image coordinates (OpenPTV reports these plus ½).
//!
//! [`write_openptv_targets`] and [`read_openptv_targets`] handle OpenPTV's
//! `_targets` text files.

use std::fmt::Write as _;

use nalgebra::Point2;
use thiserror::Error;

use crate::image::GrayImage;

/// One detected target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// Centroid, image coordinates (pixels; `(0, 0)` is the centre of the
    /// top-left pixel).
    pub position_px: Point2<f64>,
    /// Number of pixels in the region.
    pub pixel_count: u32,
    /// Width of the region's bounding box, pixels.
    pub extent_x_px: u32,
    /// Height of the region's bounding box, pixels.
    pub extent_y_px: u32,
    /// Sum of the high-passed grey values over the region.
    pub sum_grey: u32,
    /// Which lines of the frame the target was found on.
    pub field: Field,
}

/// The lines an image was taken from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Field {
    /// A whole (progressive) frame.
    #[default]
    Frame,
    /// The even lines 0, 2, 4 … of an interlaced frame.
    Even,
    /// The odd lines 1, 3, 5 … of an interlaced frame.
    Odd,
}

/// OpenPTV's `targ_rec.par` settings for one camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OpenPtvTargetParams {
    /// Grey threshold on the high-passed image (strict: `hp > threshold`).
    pub threshold_grey: u8,
    /// Largest allowed grey step between a pixel and the one it grows from
    /// (`disco`), grey levels.
    pub discontinuity_grey: u16,
    /// Fewest pixels in a target.
    pub min_pixels: u32,
    /// Most pixels in a target.
    pub max_pixels: u32,
    /// Smallest bounding-box width, pixels.
    pub min_extent_x_px: u32,
    /// Largest bounding-box width, pixels.
    pub max_extent_x_px: u32,
    /// Smallest bounding-box height, pixels.
    pub min_extent_y_px: u32,
    /// Largest bounding-box height, pixels.
    pub max_extent_y_px: u32,
    /// A target's `Σ hp` must exceed this (strict).
    pub min_sum_grey: u32,
}

/// OpenPTV's high-pass half-width (`lowpass_dim`), pixels.
pub const OPENPTV_HIGHPASS_HALF_WIDTH_PX: usize = 25;

/// Why OpenPTV parameters or target files could not be read.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum OpenPtvFileError {
    /// A line is missing or not a number.
    #[error("{file}, line {line}: {reason}")]
    Line {
        /// Which file kind.
        file: &'static str,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

impl OpenPtvTargetParams {
    /// Reads `targ_rec.par` (one value per line: the thresholds of every
    /// camera, then disco, min/max pixels, min/max x extent, min/max y
    /// extent, `sumg_min`, cross size) for the camera at `camera_index`
    /// (0-based) of `camera_count`.
    pub fn from_targ_rec_par(
        text: &str,
        camera_count: usize,
        camera_index: usize,
    ) -> Result<Self, OpenPtvFileError> {
        let values: Vec<&str> = text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .collect();
        let number = |index: usize| -> Result<u32, OpenPtvFileError> {
            let text = values.get(index).ok_or_else(|| OpenPtvFileError::Line {
                file: "targ_rec.par",
                line: index + 1,
                reason: format!("missing; expected {camera_count} thresholds and 9 more values"),
            })?;
            text.parse::<u32>().map_err(|error| OpenPtvFileError::Line {
                file: "targ_rec.par",
                line: index + 1,
                reason: format!("{text:?} is not a non-negative integer: {error}"),
            })
        };
        if camera_index >= camera_count {
            return Err(OpenPtvFileError::Line {
                file: "targ_rec.par",
                line: 1,
                reason: format!("camera {camera_index} asked for, only {camera_count} cameras"),
            });
        }
        let threshold = number(camera_index)?;
        let threshold_grey = u8::try_from(threshold).map_err(|_| OpenPtvFileError::Line {
            file: "targ_rec.par",
            line: camera_index + 1,
            reason: format!("threshold {threshold} exceeds 255"),
        })?;
        let base = camera_count;
        let discontinuity = number(base)?;
        Ok(Self {
            threshold_grey,
            discontinuity_grey: u16::try_from(discontinuity).unwrap_or(u16::MAX),
            min_pixels: number(base + 1)?,
            max_pixels: number(base + 2)?,
            min_extent_x_px: number(base + 3)?,
            max_extent_x_px: number(base + 4)?,
            min_extent_y_px: number(base + 5)?,
            max_extent_y_px: number(base + 6)?,
            min_sum_grey: number(base + 7)?,
        })
    }
}

/// OpenPTV's box high-pass, bit for bit (see the module documentation).
#[must_use]
pub fn openptv_highpass(image: &GrayImage, half_width_px: usize) -> GrayImage {
    let (width, height) = (image.width() as usize, image.height() as usize);
    let n = 2 * half_width_px as u64 + 1;
    let pixels = image.pixels();
    // Row pass: R = ⌊S · n / (2h + 1)⌋, with prefix sums per row.
    let mut rows = vec![0_u32; width * height];
    let mut prefix = vec![0_u64; width + 1];
    for (row_in, row_out) in pixels.chunks_exact(width).zip(rows.chunks_exact_mut(width)) {
        for (j, &value) in row_in.iter().enumerate() {
            prefix[j + 1] = prefix[j] + u64::from(value);
        }
        for (j, out) in row_out.iter_mut().enumerate() {
            let h = half_width_px.min(j).min(width - 1 - j);
            let sum = prefix[j + h + 1] - prefix[j - h];
            *out = (sum * n / (2 * h as u64 + 1)) as u32;
        }
    }
    // Column pass over R, with running prefix sums per column.
    let mut column_prefix = vec![0_u64; (height + 1) * width];
    for i in 0..height {
        for j in 0..width {
            column_prefix[(i + 1) * width + j] =
                column_prefix[i * width + j] + u64::from(rows[i * width + j]);
        }
    }
    let mut highpass = vec![0_u8; width * height];
    for i in 0..height {
        let to_bottom = height - 1 - i;
        let (h, divisor) = if i < half_width_px && i <= to_bottom {
            (i, 2 * i as u64 + 1)
        } else if to_bottom < half_width_px {
            // OpenPTV's quirk: the bottom rows divide by two rows more than
            // they sum.
            (to_bottom, 2 * to_bottom as u64 + 3)
        } else {
            (half_width_px, n)
        };
        for j in 0..width {
            let sum = column_prefix[(i + h + 1) * width + j] - column_prefix[(i - h) * width + j];
            let mean = sum / n / divisor;
            let value = u64::from(pixels[i * width + j]);
            highpass[i * width + j] = value.saturating_sub(mean) as u8;
        }
    }
    GrayImage::from_pixels(image.width(), image.height(), highpass)
        .unwrap_or_else(|_| GrayImage::new(image.width(), image.height()))
}

/// OpenPTV's target recognition on a high-passed image, bit for bit (see the
/// module documentation). Targets are sorted by `y`.
#[must_use]
pub fn detect_openptv(highpass: &GrayImage, params: &OpenPtvTargetParams) -> Vec<Target> {
    let (width, height) = (highpass.width() as usize, highpass.height() as usize);
    if width < 3 || height < 3 {
        return Vec::new();
    }
    let mut candidates = Vec::new();
    let limits = vec![params.threshold_grey; width];
    candidates_above(highpass.pixels(), width, &limits, height, &mut candidates);
    let mut labels = vec![0; width * height];
    let mut touched = Vec::new();
    let grower = RegionGrower {
        highpass: highpass.pixels(),
        width,
        height,
        threshold: params.threshold_grey,
        discontinuity: u32::from(params.discontinuity_grey),
    };
    let regions = grower.grow(&candidates, &mut labels, &mut touched);
    let mut targets: Vec<Target> = regions
        .iter()
        .filter_map(|region| region.target(params))
        .collect();
    openptv_sort_by_y(&mut targets);
    targets
}

/// Pixels above their limit, row-major, inside the search area (one pixel in
/// from the border): `limits` holds one row of per-column limits for each band
/// of `band_rows` image rows. Chunks are skipped by a vectorised test
/// (`OR` of the saturated differences), so the cost is one pass over the bytes
/// plus the hits.
fn candidates_above(
    pixels: &[u8],
    width: usize,
    limits: &[u8],
    band_rows: usize,
    candidates: &mut Vec<usize>,
) {
    candidates.clear();
    let height = pixels.len() / width.max(1);
    for y in 1..height.saturating_sub(1) {
        let start = y * width;
        let row = &pixels[start..start + width];
        let band = y / band_rows.max(1);
        let limit_row = &limits[band * width..(band + 1) * width];
        let before = candidates.len();
        let chunks = row.chunks_exact(SCAN_CHUNK);
        let limit_chunks = limit_row.chunks_exact(SCAN_CHUNK);
        let (tail, limit_tail) = (chunks.remainder(), limit_chunks.remainder());
        for (chunk_index, (chunk, limit)) in chunks.zip(limit_chunks).enumerate() {
            if let (Ok(chunk), Ok(limit)) = (chunk.try_into(), limit.try_into()) {
                push_chunk_above(chunk, limit, start + chunk_index * SCAN_CHUNK, candidates);
            }
        }
        if !tail.is_empty() {
            // Padded with pixels that are never above their limit.
            let (mut chunk, mut limit) = ([0_u8; SCAN_CHUNK], [u8::MAX; SCAN_CHUNK]);
            chunk[..tail.len()].copy_from_slice(tail);
            limit[..tail.len()].copy_from_slice(limit_tail);
            push_chunk_above(&chunk, &limit, start + row.len() - tail.len(), candidates);
        }
        // Whole rows were scanned (so that rows of a multiple of 64 pixels
        // have no tail); the border columns leave the few hits here.
        if candidates.len() > before {
            let (first, last) = (start, start + width - 1);
            let mut kept = before;
            for k in before..candidates.len() {
                let index = candidates[k];
                if index != first && index != last {
                    candidates[kept] = index;
                    kept += 1;
                }
            }
            candidates.truncate(kept);
        }
    }
}

/// Pixels per chunk of the candidate scan, tested at once.
const SCAN_CHUNK: usize = 64;

/// Appends the index of every pixel of a chunk above its limit. Fixed-size
/// saturated subtractions and `OR`s test the chunk in a few vector
/// instructions; only chunks with a hit look at their nonzero bytes.
#[inline]
fn push_chunk_above(
    chunk: &[u8; SCAN_CHUNK],
    limit: &[u8; SCAN_CHUNK],
    first_index: usize,
    candidates: &mut Vec<usize>,
) {
    let mut excess = [0_u8; SCAN_CHUNK];
    for k in 0..SCAN_CHUNK {
        excess[k] = chunk[k].saturating_sub(limit[k]);
    }
    let mut any = [0_u8; 16];
    for k in 0..16 {
        any[k] = excess[k] | excess[k + 16] | excess[k + 32] | excess[k + 48];
    }
    if u128::from_ne_bytes(any) == 0 {
        return;
    }
    for piece in 0..SCAN_CHUNK / 16 {
        let mut bytes = [0_u8; 16];
        bytes.copy_from_slice(&excess[piece * 16..piece * 16 + 16]);
        let mut bits = u128::from_le_bytes(bytes);
        while bits != 0 {
            let byte = bits.trailing_zeros() / 8;
            candidates.push(first_index + piece * 16 + byte as usize);
            bits &= !(0xff_u128 << (byte * 8));
        }
    }
}

/// High-passed grey values, read by index (with the pixel's row `y`, which
/// callers know without a division).
trait Highpass {
    fn at(&self, index: usize, y: usize) -> u8;
}

/// A high-passed image held in memory (OpenPTV mode).
impl Highpass for &[u8] {
    #[inline]
    fn at(&self, index: usize, _y: usize) -> u8 {
        self[index]
    }
}

/// `max(image − background, 0)` computed where it is read: the default mode
/// never writes a high-passed image, since region growing reads only the
/// pixels around targets.
struct BackgroundSubtracted<'a> {
    pixels: &'a [u8],
    width: usize,
    /// Background per pixel of one row, one row per band of blocks.
    background_rows: &'a [u8],
    /// Per image row: the offset of its band's row in `background_rows`.
    band_offset: &'a [usize],
}

impl Highpass for BackgroundSubtracted<'_> {
    #[inline]
    fn at(&self, index: usize, y: usize) -> u8 {
        let level = self.background_rows[index - y * self.width + self.band_offset[y]];
        self.pixels[index].saturating_sub(level)
    }
}

/// Maas' region growing over a high-passed image (see the module
/// documentation). OpenPTV's working copy `M` is `hp` with taken pixels
/// zeroed; here a pixel is taken when its label is not 0, which reads the
/// same: `M(p) > thr` ⇔ untaken and `hp(p) > thr`.
struct RegionGrower<H> {
    highpass: H,
    width: usize,
    height: usize,
    threshold: u8,
    discontinuity: u32,
}

impl<H: Highpass> RegionGrower<H> {
    /// Grows a region from every candidate that is a peak when its turn
    /// comes, in the candidates' (row-major) order. Region `k` (0-based)
    /// labels its pixels `k + 1`; every labelled pixel is appended to
    /// `touched`.
    fn grow(
        &self,
        candidates: &[usize],
        labels: &mut [u32],
        touched: &mut Vec<usize>,
    ) -> Vec<RegionStats> {
        let (width, height, hp) = (self.width, self.height, &self.highpass);
        let mut regions = Vec::new();
        let mut queue: Vec<(usize, usize)> = Vec::new();
        for &index in candidates {
            if labels[index] != 0 {
                continue;
            }
            let (x, y) = (index % width, index / width);
            let peak = hp.at(index, y);
            let seen = |n: usize, ny: usize| if labels[n] != 0 { 0 } else { hp.at(n, ny) };
            let is_peak = [
                (index - width - 1, y - 1),
                (index - width, y - 1),
                (index - width + 1, y - 1),
                (index - 1, y),
                (index + 1, y),
                (index + width - 1, y + 1),
                (index + width, y + 1),
                (index + width + 1, y + 1),
            ]
            .iter()
            .all(|&(n, ny)| peak >= seen(n, ny));
            if !is_peak {
                continue;
            }
            let id = regions.len() as u32 + 1;
            let mut region = RegionStats::new(x, y);
            region.add(x, y, peak, self.threshold);
            labels[index] = id;
            touched.push(index);
            queue.clear();
            queue.push((x, y));
            let mut next = 0;
            while next < queue.len() {
                let (qx, qy) = queue[next];
                next += 1;
                let reference = u32::from(hp.at(qy * width + qx, qy)) + self.discontinuity;
                for (nx, ny) in [(qx - 1, qy), (qx + 1, qy), (qx, qy - 1), (qx, qy + 1)] {
                    if nx < 1 || ny < 1 || nx > width - 2 || ny > height - 2 {
                        continue;
                    }
                    let n = ny * width + nx;
                    if labels[n] != 0 {
                        continue;
                    }
                    let value = hp.at(n, ny);
                    let grows = value > self.threshold
                        && u32::from(value) <= reference
                        && [
                            (n - width, ny - 1),
                            (n + width, ny + 1),
                            (n - 1, ny),
                            (n + 1, ny),
                        ]
                        .iter()
                        .all(|&(around, ay)| u32::from(hp.at(around, ay)) <= reference);
                    if grows {
                        region.add(nx, ny, value, self.threshold);
                        labels[n] = id;
                        touched.push(n);
                        queue.push((nx, ny));
                    }
                }
            }
            regions.push(region);
        }
        regions
    }
}

/// OpenPTV's sort of targets by `y`: Hoare's quicksort with the middle element
/// as pivot, comparing OpenPTV's `y` (ours + ½). It is not stable; repeating
/// it exactly makes targets with equal `y` come out in OpenPTV's order.
fn openptv_sort_by_y(targets: &mut [Target]) {
    fn key(target: &Target) -> f64 {
        target.position_px.y + 0.5
    }
    fn sort(targets: &mut [Target], left: usize, right: usize) {
        let (mut i, mut j) = (left as isize, right as isize);
        let pivot = key(&targets[usize::midpoint(left, right)]);
        loop {
            while key(&targets[i as usize]) < pivot && i < right as isize {
                i += 1;
            }
            while pivot < key(&targets[j as usize]) && j > left as isize {
                j -= 1;
            }
            if i <= j {
                targets.swap(i as usize, j as usize);
                i += 1;
                j -= 1;
            }
            if i > j {
                break;
            }
        }
        if (left as isize) < j {
            sort(targets, left, j as usize);
        }
        if i < right as isize {
            sort(targets, i as usize, right);
        }
    }
    if targets.len() > 1 {
        sort(targets, 0, targets.len() - 1);
    }
}

/// Running sums over a growing region.
struct RegionStats {
    pixel_count: u32,
    sum_grey: u32,
    weight: f64,
    weighted_x: f64,
    weighted_y: f64,
    min: (usize, usize),
    max: (usize, usize),
}

impl RegionStats {
    fn new(x: usize, y: usize) -> Self {
        Self {
            pixel_count: 0,
            sum_grey: 0,
            weight: 0.0,
            weighted_x: 0.0,
            weighted_y: 0.0,
            min: (x, y),
            max: (x, y),
        }
    }

    fn add(&mut self, x: usize, y: usize, value: u8, threshold: u8) {
        let weight = f64::from(value - threshold);
        self.pixel_count += 1;
        self.sum_grey += u32::from(value);
        self.weight += weight;
        self.weighted_x += x as f64 * weight;
        self.weighted_y += y as f64 * weight;
        self.min = (self.min.0.min(x), self.min.1.min(y));
        self.max = (self.max.0.max(x), self.max.1.max(y));
    }

    /// The thresholded, intensity-weighted centroid (OpenPTV's estimate).
    fn centroid(&self) -> Point2<f64> {
        if self.weight > 0.0 {
            Point2::new(self.weighted_x / self.weight, self.weighted_y / self.weight)
        } else {
            Point2::new(self.min.0 as f64, self.min.1 as f64)
        }
    }

    fn target(&self, params: &OpenPtvTargetParams) -> Option<Target> {
        let extent_x_px = (self.max.0 - self.min.0 + 1) as u32;
        let extent_y_px = (self.max.1 - self.min.1 + 1) as u32;
        let keep = (params.min_pixels..=params.max_pixels).contains(&self.pixel_count)
            && (params.min_extent_x_px..=params.max_extent_x_px).contains(&extent_x_px)
            && (params.min_extent_y_px..=params.max_extent_y_px).contains(&extent_y_px)
            && self.sum_grey > params.min_sum_grey
            && self.weight > 0.0;
        keep.then(|| Target {
            position_px: self.centroid(),
            pixel_count: self.pixel_count,
            extent_x_px,
            extent_y_px,
            sum_grey: self.sum_grey,
            field: Field::Frame,
        })
    }
}

/// Settings of the default detector. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectConfig {
    /// Side of the blocks over which the background is averaged, pixels; a
    /// pixel's background is the mean over its block and the eight around it,
    /// a window of three blocks square: well above a target's size, well below
    /// the scale of lighting changes.
    pub background_block_px: usize,
    /// Grey threshold on the background-subtracted image (strict).
    pub threshold_grey: u8,
    /// Largest grey step between a pixel and the one it grows from; smaller
    /// values split touching targets sooner.
    pub discontinuity_grey: u16,
    /// Fewest pixels above the threshold in a target.
    pub min_pixels: u32,
    /// Most pixels above the threshold in a target.
    pub max_pixels: u32,
    /// Smallest sum of background-subtracted grey values over a target.
    pub min_sum_grey: u32,
    /// Half-size of the square window of the sub-pixel centroid, pixels
    /// (about 3σ of the largest spot expected).
    pub centroid_radius_px: usize,
    /// Standard deviation of the centroid's Gaussian weighting window,
    /// pixels: best near the spots' own σ; any value leaves symmetric spots
    /// unbiased.
    pub centroid_sigma_px: f64,
    /// Treat the even and odd lines as two fields (interlaced video), each
    /// detected on its own.
    pub interlaced: bool,
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            background_block_px: 16,
            threshold_grey: 20,
            discontinuity_grey: 60,
            min_pixels: 2,
            max_pixels: 4000,
            min_sum_grey: 80,
            centroid_radius_px: 4,
            centroid_sigma_px: 1.5,
            interlaced: false,
        }
    }
}

/// Most taps of the centroid window per axis (`2 · radius + 1`); larger radii
/// keep the thresholded centroid.
const MAX_CENTROID_TAPS: usize = 33;
/// Over-relaxation of each re-centring. For a Gaussian spot of σₛ under a
/// window of `σ_w`, one step shrinks the error by `r = σₛ² / (σₛ² + σ_w²)`
/// (½ for matched σ); stepping `ω` times as far shrinks it by
/// `|1 − ω (1 − r)|`, which is below 1 for any `r` when `ω < 2`, and a
/// quarter for `ω = 1.5` at `r = ½`. The fixed point is the same.
const CENTROID_OVER_RELAXATION: f64 = 1.5;
/// Most re-centrings of the default centroid.
const MAX_CENTROID_ITERATIONS: usize = 8;
/// The default centroid stops when it moves less than this, pixels.
const CENTROID_CONVERGENCE_PX: f64 = 2e-3;

/// Detects targets with the default estimator: background-subtracted regions
/// found as in OpenPTV, then each position refined by an iterated
/// Gaussian-weighted centroid over a square window, after subtracting the
/// local background measured on a ring around the window.
///
/// The thresholded centroid (OpenPTV's) only sees the pixels above the
/// threshold, so it cuts each spot's tails where the pixel grid happens to
/// put them and pulls estimates towards pixel centres. The windowed centroid
/// keeps the tails; its Gaussian weights (σ [`DetectConfig::centroid_sigma_px`])
/// keep the background noise out, and re-centring the window on each new
/// estimate removes the window's own pull. Pixels of other regions are left
/// out. Targets are sorted by `y`; with [`DetectConfig::interlaced`] each
/// field is detected separately and positions are given in frame coordinates.
#[must_use]
pub fn detect(image: &GrayImage, config: &DetectConfig) -> Vec<Target> {
    Detector::new(*config).detect(image)
}

/// The default detector with its scratch memory, for detecting image after
/// image without allocating (see [`detect`] for the method).
///
/// Cost per image: block means over a quarter of the rows, one vectorised
/// comparison of every pixel with its block's limit (background + threshold),
/// then work proportional to the pixels of the targets only: the high-passed
/// value is computed where region growing reads it, never written out.
#[derive(Clone, Debug)]
pub struct Detector {
    config: DetectConfig,
    width: usize,
    /// Per pixel: 0, or the 1-based region that took it; reset after each image.
    labels: Vec<u32>,
    /// Pixels labelled in the current image.
    touched: Vec<usize>,
    /// Above-threshold pixels, row-major.
    candidates: Vec<usize>,
    /// Background per block, grey levels.
    background: Vec<u8>,
    block_sums: Vec<u32>,
    block_counts: Vec<u32>,
    /// Column sums over one row of blocks.
    column_sums: Vec<u16>,
    /// The background of each row of blocks, expanded to one value per column.
    background_rows: Vec<u8>,
    /// `background_rows + threshold`, saturated: a pixel above its limit is a
    /// candidate.
    limit_rows: Vec<u8>,
    /// Per image row: the offset of its band's row in `background_rows`.
    band_offset: Vec<usize>,
    /// Background-subtracted values around the target being refined.
    centroid_window: Vec<f64>,
    /// `exp(−d² / 2σ²)` of the centroid window at `d = k / GAUSSIAN_LUT_STEPS_PER_PX`.
    gaussian_lut: Vec<f64>,
}

/// The background is averaged over every this many rows: the lighting varies
/// over tens of pixels, so a quarter of the rows measure it as well as all of
/// them, at a quarter of the reading.
const BACKGROUND_ROW_STEP: usize = 4;

/// Resolution of the centroid's Gaussian weight table, steps per pixel: the
/// weights' error stays below 0.5 % inside the window.
const GAUSSIAN_LUT_STEPS_PER_PX: f64 = 256.0;

impl Detector {
    /// A detector with `config`.
    #[must_use]
    pub fn new(config: DetectConfig) -> Self {
        Self {
            config,
            width: 0,
            labels: Vec::new(),
            touched: Vec::new(),
            candidates: Vec::new(),
            background: Vec::new(),
            block_sums: Vec::new(),
            block_counts: Vec::new(),
            column_sums: Vec::new(),
            background_rows: Vec::new(),
            limit_rows: Vec::new(),
            band_offset: Vec::new(),
            centroid_window: Vec::new(),
            gaussian_lut: gaussian_table(config.centroid_radius_px, config.centroid_sigma_px),
        }
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &DetectConfig {
        &self.config
    }

    /// Detects the targets of one image (see [`detect`]).
    pub fn detect(&mut self, image: &GrayImage) -> Vec<Target> {
        let mut targets =
            if self.config.interlaced {
                let mut targets = Vec::new();
                for (parity, field) in [(0, Field::Even), (1, Field::Odd)] {
                    let lines = field_lines(image, parity);
                    targets.extend(self.detect_progressive(&lines).into_iter().map(
                        |mut target| {
                            target.position_px.y = 2.0 * target.position_px.y + f64::from(parity);
                            target.extent_y_px *= 2;
                            target.field = field;
                            target
                        },
                    ));
                }
                targets
            } else {
                self.detect_progressive(image)
            };
        targets.sort_by(|a, b| a.position_px.y.total_cmp(&b.position_px.y));
        targets
    }

    fn detect_progressive(&mut self, image: &GrayImage) -> Vec<Target> {
        let (width, height) = (image.width() as usize, image.height() as usize);
        if width < 3 || height < 3 {
            return Vec::new();
        }
        if self.labels.len() != width * height {
            self.labels = vec![0; width * height];
        }
        self.width = width;
        let block = self.config.background_block_px.max(1);
        let blocks_x = width.div_ceil(block);
        self.block_background(image, block, blocks_x);
        self.expand_background(width, height, block, blocks_x);
        candidates_above(
            image.pixels(),
            width,
            &self.limit_rows,
            block,
            &mut self.candidates,
        );
        let grower = RegionGrower {
            highpass: BackgroundSubtracted {
                pixels: image.pixels(),
                width,
                background_rows: &self.background_rows,
                band_offset: &self.band_offset,
            },
            width,
            height,
            threshold: self.config.threshold_grey,
            discontinuity: u32::from(self.config.discontinuity_grey),
        };
        let regions = grower.grow(&self.candidates, &mut self.labels, &mut self.touched);
        let config = self.config;
        let targets = regions
            .iter()
            .enumerate()
            .filter(|(_, region)| {
                (config.min_pixels..=config.max_pixels).contains(&region.pixel_count)
                    && region.sum_grey >= config.min_sum_grey
            })
            .map(|(index, region)| Target {
                position_px: self.refine_centroid(image, index as u32 + 1, region.centroid()),
                pixel_count: region.pixel_count,
                extent_x_px: (region.max.0 - region.min.0 + 1) as u32,
                extent_y_px: (region.max.1 - region.min.1 + 1) as u32,
                sum_grey: region.sum_grey,
                field: Field::Frame,
            })
            .collect();
        for &index in &self.touched {
            self.labels[index] = 0;
        }
        self.touched.clear();
        targets
    }

    /// Background per block: the mean grey over the block and its eight
    /// neighbours (a window of three blocks square), so that one spot raises
    /// it by little, sampled on every [`BACKGROUND_ROW_STEP`]-th row (a
    /// 16-pixel block still averages 9 × 4 × 16 = 576 pixels). Column sums over each row of blocks first (vertical,
    /// vectorised adds), then each block sums its columns.
    fn block_background(&mut self, image: &GrayImage, block: usize, blocks_x: usize) {
        let (width, height) = (image.width() as usize, image.height() as usize);
        let blocks_y = height.div_ceil(block);
        self.block_sums.clear();
        self.block_sums.resize(blocks_x * blocks_y, 0);
        self.block_counts.clear();
        self.block_counts.resize(blocks_x * blocks_y, 0);
        for (by, band) in image.pixels().chunks(width * block).enumerate() {
            let block_row_sums = &mut self.block_sums[by * blocks_x..(by + 1) * blocks_x];
            let mut rows = band.chunks_exact(width).step_by(BACKGROUND_ROW_STEP);
            let mut sampled_rows = 0;
            loop {
                // u16 column sums hold up to 257 rows of 255.
                self.column_sums.clear();
                self.column_sums.resize(width, 0);
                let mut pass_rows = 0;
                for row in rows.by_ref().take(257) {
                    for (sum, &value) in self.column_sums.iter_mut().zip(row) {
                        *sum += u16::from(value);
                    }
                    pass_rows += 1;
                }
                if pass_rows == 0 {
                    break;
                }
                sampled_rows += pass_rows;
                for (total, columns) in block_row_sums
                    .iter_mut()
                    .zip(self.column_sums.chunks(block))
                {
                    *total += columns.iter().map(|&c| u32::from(c)).sum::<u32>();
                }
            }
            for (bx, count) in self.block_counts[by * blocks_x..(by + 1) * blocks_x]
                .iter_mut()
                .enumerate()
            {
                *count = ((width - bx * block).min(block) * sampled_rows) as u32;
            }
        }
        // The 3 × 3 block window: vertical sums of three block rows, then
        // horizontal sums of three; one float division per block.
        self.background.clear();
        for by in 0..blocks_y {
            let rows = by.saturating_sub(1)..=(by + 1).min(blocks_y - 1);
            let column_total = |bx: usize| {
                rows.clone().fold((0_u32, 0_u32), |(sum, count), ny| {
                    let index = ny * blocks_x + bx;
                    (
                        sum + self.block_sums[index],
                        count + self.block_counts[index],
                    )
                })
            };
            let (mut left, mut centre) = ((0, 0), column_total(0));
            for bx in 0..blocks_x {
                let right = if bx + 1 < blocks_x {
                    column_total(bx + 1)
                } else {
                    (0, 0)
                };
                let sum = left.0 + centre.0 + right.0;
                let count = (left.1 + centre.1 + right.1).max(1);
                self.background
                    .push((sum as f32 / count as f32 + 0.5) as u8);
                (left, centre) = (centre, right);
            }
        }
    }

    /// The block backgrounds expanded to one value per column for each row of
    /// blocks, the candidates' limits, and each row's band offset.
    fn expand_background(&mut self, width: usize, height: usize, block: usize, blocks_x: usize) {
        self.background_rows.clear();
        for levels in self.background.chunks(blocks_x) {
            for (bx, &level) in levels.iter().enumerate() {
                let columns = (width - bx * block).min(block);
                self.background_rows
                    .extend(std::iter::repeat_n(level, columns));
            }
        }
        let threshold = self.config.threshold_grey;
        self.limit_rows.clear();
        self.limit_rows.extend(
            self.background_rows
                .iter()
                .map(|&level| level.saturating_add(threshold)),
        );
        self.band_offset.clear();
        self.band_offset
            .extend((0..height).map(|y| (y / block) * width));
    }

    /// The Gaussian-weighted centroid of region `id`, started at `start`.
    ///
    /// The background-subtracted values (other regions' pixels zeroed) are
    /// read once into a window one pixel wider than the centroid's on each
    /// side, so that re-centring by up to a pixel costs no image reads.
    fn refine_centroid(&mut self, image: &GrayImage, id: u32, start: Point2<f64>) -> Point2<f64> {
        let (width, height) = (image.width() as isize, image.height() as isize);
        let pixels = image.pixels();
        let radius = self.config.centroid_radius_px as isize;
        let lut = &self.gaussian_lut;
        let weight_at = |d: f64| -> f64 {
            let slot = (d.abs() * GAUSSIAN_LUT_STEPS_PER_PX + 0.5) as usize;
            lut.get(slot).copied().unwrap_or(0.0)
        };
        let labels = &self.labels;
        let (cx0, cy0) = (start.x.round() as isize, start.y.round() as isize);
        // Local background: the mean over a two-pixel ring just outside the
        // first window, without any region's pixels.
        let (mut ring_sum, mut ring_count) = (0_u32, 0_u32);
        let outer = radius + 2;
        let (x0, x1) = ((cx0 - outer).max(0), (cx0 + outer).min(width - 1));
        for y in (cy0 - outer).max(0)..=(cy0 + outer).min(height - 1) {
            let row = (y * width) as usize;
            let mut add = |xs: std::ops::RangeInclusive<isize>| {
                for x in xs {
                    let index = row + x as usize;
                    if labels[index] == 0 {
                        ring_sum += u32::from(pixels[index]);
                        ring_count += 1;
                    }
                }
            };
            if (y - cy0).abs() > radius {
                add(x0..=x1);
            } else {
                add(x0..=(cx0 - radius - 1).min(x1));
                add((cx0 + radius + 1).max(x0)..=x1);
            }
        }
        let background = f64::from(ring_sum) / f64::from(ring_count.max(1));
        // The cached window: side `2 · (radius + 1) + 1`, centred on
        // (cx0, cy0); pixels outside the image or of other regions are 0.
        let cached = radius + 1;
        let side = (2 * cached + 1) as usize;
        let window = &mut self.centroid_window;
        window.clear();
        window.resize(side * side, 0.0);
        for (wy, y) in (cy0 - cached..=cy0 + cached).enumerate() {
            if !(0..height).contains(&y) {
                continue;
            }
            for (wx, x) in (cx0 - cached..=cx0 + cached).enumerate() {
                if !(0..width).contains(&x) {
                    continue;
                }
                let index = (y * width + x) as usize;
                let label = labels[index];
                if label == 0 || label == id {
                    window[wy * side + wx] = f64::from(pixels[index]) - background;
                }
            }
        }
        let taps = (2 * radius + 1) as usize;
        let (mut gx, mut gy) = ([0.0; MAX_CENTROID_TAPS], [0.0; MAX_CENTROID_TAPS]);
        let mut centre = start;
        for _ in 0..MAX_CENTROID_ITERATIONS {
            let (cx, cy) = (centre.x.round() as isize, centre.y.round() as isize);
            if (cx - cx0).abs() > 1 || (cy - cy0).abs() > 1 || taps > MAX_CENTROID_TAPS {
                // Moved beyond the cache (a blend of two spots): keep the
                // last estimate inside it.
                break;
            }
            // Weights per column, and per column times its window offset.
            let (mut gx_k, mut gy_k) = ([0.0; MAX_CENTROID_TAPS], [0.0; MAX_CENTROID_TAPS]);
            for k in 0..taps {
                let offset = k as isize - radius;
                gx[k] = weight_at((cx + offset) as f64 - centre.x);
                gy[k] = weight_at((cy + offset) as f64 - centre.y);
                gx_k[k] = gx[k] * k as f64;
                gy_k[k] = gy[k] * k as f64;
            }
            let (ox, oy) = ((cx - cx0 + 1) as usize, (cy - cy0 + 1) as usize);
            let (mut weight, mut moment_x, mut moment_y) = (0.0, 0.0, 0.0);
            for ky in 0..taps {
                let row = &window[(oy + ky) * side + ox..(oy + ky) * side + ox + taps];
                let (mut row_weight, mut row_x) = (0.0, 0.0);
                for ((&value, &wx), &wx_k) in row.iter().zip(&gx[..taps]).zip(&gx_k[..taps]) {
                    row_weight += value * wx;
                    row_x += value * wx_k;
                }
                weight += row_weight * gy[ky];
                moment_x += row_x * gy[ky];
                moment_y += row_weight * gy_k[ky];
            }
            if weight <= 0.0 {
                break;
            }
            let previous = centre;
            let estimate = Point2::new(
                (cx - radius) as f64 + moment_x / weight,
                (cy - radius) as f64 + moment_y / weight,
            );
            centre = previous + (estimate - previous) * CENTROID_OVER_RELAXATION;
            if (centre - previous).norm() < CENTROID_CONVERGENCE_PX {
                break;
            }
        }
        centre
    }
}

/// `exp(−d² / 2σ²)` for `d` from 0 to two pixels beyond `radius_px`, in steps
/// of `1 / GAUSSIAN_LUT_STEPS_PER_PX`.
fn gaussian_table(radius_px: usize, sigma_px: f64) -> Vec<f64> {
    let inv_two_sigma_sq = 1.0 / (2.0 * sigma_px * sigma_px);
    let len = ((radius_px as f64 + 2.0) * GAUSSIAN_LUT_STEPS_PER_PX) as usize + 1;
    (0..len)
        .map(|k| {
            let d = k as f64 / GAUSSIAN_LUT_STEPS_PER_PX;
            (-d * d * inv_two_sigma_sq).exp()
        })
        .collect()
}

/// Every other line of `image`, starting at line `parity`.
fn field_lines(image: &GrayImage, parity: u32) -> GrayImage {
    let width = image.width() as usize;
    let pixels: Vec<u8> = image
        .pixels()
        .chunks_exact(width.max(1))
        .skip(parity as usize)
        .step_by(2)
        .flatten()
        .copied()
        .collect();
    let height = (pixels.len() / width.max(1)) as u32;
    GrayImage::from_pixels(image.width(), height, pixels)
        .unwrap_or_else(|_| GrayImage::new(image.width(), 0))
}

/// OpenPTV's `_targets` text: the count, then one line per target
/// `pnr x y n_pixels n_x n_y sum_grey tnr` with OpenPTV's coordinates (ours
/// plus ½) and `tnr = -1`.
#[must_use]
pub fn write_openptv_targets(targets: &[Target]) -> String {
    let mut text = format!("{}\n", targets.len());
    for (number, target) in targets.iter().enumerate() {
        let _ = writeln!(
            text,
            "{:4} {:9.4} {:9.4} {:5} {:5} {:5} {:5} {:5}",
            number,
            target.position_px.x + 0.5,
            target.position_px.y + 0.5,
            target.pixel_count,
            target.extent_x_px,
            target.extent_y_px,
            target.sum_grey,
            -1
        );
    }
    text
}

/// Reads OpenPTV's `_targets` text (see [`write_openptv_targets`]).
pub fn read_openptv_targets(text: &str) -> Result<Vec<Target>, OpenPtvFileError> {
    let bad = |line: usize, reason: String| OpenPtvFileError::Line {
        file: "_targets",
        line,
        reason,
    };
    let mut lines = text.lines().enumerate();
    let (_, first) = lines.next().ok_or_else(|| bad(1, "empty file".into()))?;
    let count: usize = first
        .trim()
        .parse()
        .map_err(|e| bad(1, format!("{first:?} is not a count: {e}")))?;
    // Reserved only as far as the file has lines for: the count is the
    // file's word, checked against what it holds below.
    let mut targets = Vec::with_capacity(count.min(text.lines().count()));
    for (index, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 8 {
            return Err(bad(
                index + 1,
                format!("{} fields, expected 8", fields.len()),
            ));
        }
        let float = |k: usize| -> Result<f64, OpenPtvFileError> {
            fields[k]
                .parse()
                .map_err(|e| bad(index + 1, format!("field {}: {e}", k + 1)))
        };
        let integer = |k: usize| -> Result<u32, OpenPtvFileError> {
            fields[k]
                .parse()
                .map_err(|e| bad(index + 1, format!("field {}: {e}", k + 1)))
        };
        targets.push(Target {
            position_px: Point2::new(float(1)? - 0.5, float(2)? - 0.5),
            pixel_count: integer(3)?,
            extent_x_px: integer(4)?,
            extent_y_px: integer(5)?,
            sum_grey: integer(6)?,
            field: Field::Frame,
        });
    }
    if targets.len() != count {
        return Err(bad(
            1,
            format!("announces {count} targets, holds {}", targets.len()),
        ));
    }
    Ok(targets)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    const PARAMS: OpenPtvTargetParams = OpenPtvTargetParams {
        threshold_grey: 9,
        discontinuity_grey: 100,
        min_pixels: 4,
        max_pixels: 500,
        min_extent_x_px: 2,
        max_extent_x_px: 100,
        min_extent_y_px: 2,
        max_extent_y_px: 100,
        min_sum_grey: 150,
    };

    /// A box mean computed the slow, obvious way, with OpenPTV's rules.
    fn reference_highpass(image: &GrayImage, half: usize) -> Vec<u8> {
        let (w, hgt) = (image.width() as usize, image.height() as usize);
        let n = (2 * half + 1) as u64;
        let px = |i: usize, j: usize| u64::from(image.pixels()[i * w + j]);
        let mut rows = vec![0_u64; w * hgt];
        for i in 0..hgt {
            for j in 0..w {
                let h = half.min(j).min(w - 1 - j);
                let s: u64 = (j - h..=j + h).map(|c| px(i, c)).sum();
                rows[i * w + j] = s * n / (2 * h as u64 + 1);
            }
        }
        let mut out = vec![0_u8; w * hgt];
        for i in 0..hgt {
            let bottom = hgt - 1 - i;
            let (h, div) = if i < half && i <= bottom {
                (i, 2 * i as u64 + 1)
            } else if bottom < half {
                (bottom, 2 * bottom as u64 + 3)
            } else {
                (half, n)
            };
            for j in 0..w {
                let c: u64 = (i - h..=i + h).map(|r| rows[r * w + j]).sum();
                out[i * w + j] = px(i, j).saturating_sub(c / n / div) as u8;
            }
        }
        out
    }

    #[test]
    fn highpass_matches_the_direct_definition() {
        let (w, h) = (61_u32, 57_u32);
        let pixels = (0..w * h)
            .map(|k| ((k * 37 + k / 7 * 11) % 251) as u8)
            .collect();
        let image = GrayImage::from_pixels(w, h, pixels).expect("sized");
        let fast = openptv_highpass(&image, 25);
        assert_eq!(fast.pixels(), reference_highpass(&image, 25).as_slice());
    }

    #[test]
    fn flat_images_have_no_highpass_except_the_bottom_quirk() {
        let image = GrayImage::from_pixels(80, 80, vec![100; 6400]).expect("sized");
        let hp = openptv_highpass(&image, 25);
        assert!(hp.pixels()[..79 * 80 - 25 * 80].iter().all(|&v| v == 0));
        // The last row divides one row's sum by three: 100 − 33 = 67.
        assert_eq!(hp.get(40, 79), Some(67));
    }

    fn image_with_blobs(blobs: &[(f64, f64, f64)]) -> GrayImage {
        let (w, h) = (64_u32, 48_u32);
        let mut pixels = vec![0_u8; (w * h) as usize];
        for (k, p) in pixels.iter_mut().enumerate() {
            let (x, y) = ((k % w as usize) as f64, (k / w as usize) as f64);
            let value: f64 = blobs
                .iter()
                .map(|(bx, by, peak)| peak * (-((x - bx).powi(2) + (y - by).powi(2)) / 2.0).exp())
                .sum();
            *p = value.round().min(255.0) as u8;
        }
        GrayImage::from_pixels(w, h, pixels).expect("sized")
    }

    #[test]
    fn detects_blobs_with_weighted_centroids_sorted_by_y() {
        let image = image_with_blobs(&[(40.3, 30.6, 200.0), (12.0, 10.0, 120.0)]);
        let targets = detect_openptv(&image, &PARAMS);
        assert_eq!(targets.len(), 2);
        assert!(targets[0].position_px.y < targets[1].position_px.y);
        assert!((targets[0].position_px - Point2::new(12.0, 10.0)).norm() < 0.05);
        assert!((targets[1].position_px - Point2::new(40.3, 30.6)).norm() < 0.1);
        assert!(
            targets
                .iter()
                .all(|t| t.pixel_count >= 4 && t.sum_grey > 150)
        );
    }

    #[test]
    fn filters_reject_small_and_faint_regions() {
        let image = image_with_blobs(&[(30.0, 20.0, 14.0)]);
        assert!(
            detect_openptv(&image, &PARAMS).is_empty(),
            "Σhp below sumg_min"
        );
        let strict = OpenPtvTargetParams {
            min_pixels: 200,
            ..PARAMS
        };
        let image = image_with_blobs(&[(30.0, 20.0, 200.0)]);
        assert!(detect_openptv(&image, &strict).is_empty(), "too few pixels");
        assert!(detect_openptv(&GrayImage::new(2, 2), &PARAMS).is_empty());
    }

    #[test]
    fn targets_file_round_trips_and_errors_are_located() {
        let image = image_with_blobs(&[(40.3, 30.6, 200.0), (12.0, 10.0, 120.0)]);
        let targets = detect_openptv(&image, &PARAMS);
        let text = write_openptv_targets(&targets);
        let read = read_openptv_targets(&text).expect("parses");
        for (a, b) in targets.iter().zip(&read) {
            assert!((a.position_px - b.position_px).norm() < 1e-4);
            assert_eq!((a.pixel_count, a.sum_grey), (b.pixel_count, b.sum_grey));
        }
        assert!(matches!(
            read_openptv_targets("3\n   0 1.0 2.0 4 2 2 200 -1\n"),
            Err(OpenPtvFileError::Line { line: 1, .. })
        ));
        assert!(matches!(
            read_openptv_targets("1\n   0 1.0 x 4 2 2 200 -1\n"),
            Err(OpenPtvFileError::Line { line: 2, .. })
        ));
        // Issue 24 (found by the `openptv-targets` fuzz target): a count of
        // 2³² − 1 reserved 171 GB and aborted; now it is only compared with
        // the lines the file holds.
        assert!(matches!(
            read_openptv_targets("4294967295\n   0 1.0 2.0 4 2 2 200 -1\n"),
            Err(OpenPtvFileError::Line { line: 1, .. })
        ));
    }

    #[test]
    fn targ_rec_par_is_read_per_camera() {
        let text = "9\n9\n9\n11\n100\n4\n500\n2\n100\n2\n100\n150\n2\n";
        let params = OpenPtvTargetParams::from_targ_rec_par(text, 4, 3).expect("parses");
        assert_eq!(
            params,
            OpenPtvTargetParams {
                threshold_grey: 11,
                ..PARAMS
            }
        );
        let error = OpenPtvTargetParams::from_targ_rec_par("9\n9\n", 4, 0).expect_err("short");
        assert!(error.to_string().contains("line 5"), "{error}");
    }

    /// 35 spots of σ = 1.5 px and peak 120 on a sloped background with read
    /// noise 2 grey levels, and the detector's RMS error on them.
    fn centroid_rms(seed: u64, detector: impl Fn(&GrayImage) -> Vec<Target>) -> f64 {
        let (image, truth) = crate::synth::spot_field(&crate::synth::SpotField {
            width_px: 256,
            height_px: 192,
            spot_count: 35,
            peak_grey: 120.0,
            seed,
            ..crate::synth::SpotField::default()
        });
        let found = detector(&image);
        assert_eq!(found.len(), truth.len(), "every spot found once");
        let positions: Vec<Point2<f64>> = found.iter().map(|t| t.position_px).collect();
        crate::synth::nearest_rms_px(&positions, &truth)
    }

    #[test]
    fn default_centroid_is_within_five_hundredths_of_a_pixel_and_beats_openptvs() {
        let (mut ours, mut thresholded) = (0.0, 0.0);
        for seed in 0..4 {
            ours += centroid_rms(seed, |image| detect(image, &DetectConfig::default())).powi(2);
            thresholded += centroid_rms(seed, |image| {
                let hp = openptv_highpass(image, OPENPTV_HIGHPASS_HALF_WIDTH_PX);
                detect_openptv(
                    &hp,
                    &OpenPtvTargetParams {
                        threshold_grey: 20,
                        ..PARAMS
                    },
                )
            })
            .powi(2);
        }
        let (ours, thresholded) = ((ours / 4.0).sqrt(), (thresholded / 4.0).sqrt());
        println!("centroid RMS: default {ours:.4} px, thresholded (OpenPTV) {thresholded:.4} px");
        assert!(ours <= 0.05, "default centroid RMS {ours:.4} px");
        assert!(
            ours < thresholded,
            "default {ours:.4} px vs thresholded {thresholded:.4} px"
        );
    }

    #[test]
    fn interlaced_frames_are_detected_per_field_in_frame_coordinates() {
        // A spot drawn only on the even lines (its odd-line copy 6 px right):
        // the two fields of an interlaced frame of a moving target.
        let (w, h) = (96_usize, 64_usize);
        let spot = |x: f64, y: f64, cx: f64, cy: f64| {
            200.0 * (-((x - cx).powi(2) + (y - cy).powi(2)) / 8.0).exp()
        };
        let pixels = (0..w * h)
            .map(|k| {
                let (x, y) = ((k % w) as f64, (k / w) as f64);
                let value = if (k / w) % 2 == 0 {
                    spot(x, y, 40.0, 30.0)
                } else {
                    spot(x, y, 46.0, 31.0)
                };
                (20.0 + value).round() as u8
            })
            .collect();
        let image = GrayImage::from_pixels(w as u32, h as u32, pixels).expect("sized");
        let config = DetectConfig {
            interlaced: true,
            ..DetectConfig::default()
        };
        let targets = detect(&image, &config);
        assert_eq!(targets.len(), 2, "{targets:?}");
        let even = targets
            .iter()
            .find(|t| t.field == Field::Even)
            .expect("even field");
        let odd = targets
            .iter()
            .find(|t| t.field == Field::Odd)
            .expect("odd field");
        assert!((even.position_px.x - 40.0).abs() < 0.1 && (even.position_px.y - 30.0).abs() < 0.3);
        assert!((odd.position_px.x - 46.0).abs() < 0.1 && (odd.position_px.y - 31.0).abs() < 0.3);
    }
}
