//! The default detector: background-subtracted regions found as in OpenPTV,
//! each position refined by an iterated Gaussian-weighted centroid.

use nalgebra::Point2;

use super::regions::{Highpass, RegionGrower, candidates_above};
use super::target::{Field, Target};
use crate::image::GrayImage;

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

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::detect::openptv::tests::PARAMS;
    use crate::detect::{
        OPENPTV_HIGHPASS_HALF_WIDTH_PX, OpenPtvTargetParams, detect_openptv, openptv_highpass,
    };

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
