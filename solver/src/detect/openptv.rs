//! The OpenPTV-compatible mode: OpenPTV 0.3.2's high-pass and target
//! recognition bit for bit, its `targ_rec.par` settings and its `_targets`
//! files (the method is in the documentation of [`crate::detect`]).

use std::fmt::Write as _;

use nalgebra::Point2;
use thiserror::Error;

use super::regions::{RegionGrower, RegionStats, candidates_above};
use super::target::{Field, Target};
use crate::image::GrayImage;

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
        let (h, divisor) = column_window(i, height, half_width_px);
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

/// The rows the column pass sums at row `i` of `height`, `i − h … i + h`, and
/// what it divides by: `(h, 2h + 1)`, `h = min(half_width_px, i)`, except
/// near the bottom edge, where OpenPTV divides by `2h + 3`.
fn column_window(i: usize, height: usize, half_width_px: usize) -> (usize, u64) {
    let to_bottom = height - 1 - i;
    if i < half_width_px && i <= to_bottom {
        (i, 2 * i as u64 + 1)
    } else if to_bottom < half_width_px {
        // OpenPTV's quirk: the bottom rows divide by two rows more than
        // they sum.
        (to_bottom, 2 * to_bottom as u64 + 3)
    } else {
        (half_width_px, 2 * half_width_px as u64 + 1)
    }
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

impl RegionStats {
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
pub(super) mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    /// OpenPTV settings for the test images (the default detector's tests
    /// compare with them too).
    pub(in crate::detect) const PARAMS: OpenPtvTargetParams = OpenPtvTargetParams {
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
            let (h, div) = column_window(i, hgt, half);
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
}
