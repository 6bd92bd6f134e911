//! Spot fields: round Gaussian spots with exactly known centres on a sloped,
//! noisy background, for testing and benchmarking detection; and the
//! Gaussian spot every synthetic target is drawn as.

use nalgebra::Point2;
use rand::SeedableRng as _;
use rand_distr::{Distribution as _, Normal};

use super::random::SceneRng;
use crate::camera::{Camera, Interior, WorldFromCamera};
use crate::image::GrayImage;

/// Settings of [`spot_field`]: round Gaussian spots on a sloped background.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpotField {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Number of spots, placed on a jittered grid so that none touch.
    pub spot_count: usize,
    /// Spot standard deviation, pixels.
    pub sigma_px: f64,
    /// Spot peak above the background, grey levels.
    pub peak_grey: f64,
    /// Background at the left edge, grey levels; it rises by
    /// `background_slope_grey_per_px` per column.
    pub background_grey: f64,
    /// Background slope, grey levels per pixel.
    pub background_slope_grey_per_px: f64,
    /// Read noise standard deviation, grey levels.
    pub read_noise_grey: f64,
    /// Seed of the generator.
    pub seed: u64,
}

impl Default for SpotField {
    fn default() -> Self {
        Self {
            width_px: 768,
            height_px: 576,
            spot_count: 60,
            sigma_px: 1.5,
            peak_grey: 150.0,
            background_grey: 30.0,
            background_slope_grey_per_px: 0.02,
            read_noise_grey: 2.0,
            seed: 7,
        }
    }
}

/// An image of well-separated spots with exactly known centres (image
/// coordinates), for testing and benchmarking detection.
#[must_use]
pub fn spot_field(settings: &SpotField) -> (GrayImage, Vec<Point2<f64>>) {
    use rand::Rng as _;
    let mut rng = SceneRng::seed_from_u64(settings.seed);
    let (width, height) = (f64::from(settings.width_px), f64::from(settings.height_px));
    let margin = 6.0 * settings.sigma_px + 4.0;
    let columns = ((settings.spot_count as f64 * width / height).sqrt().ceil() as usize).max(1);
    let rows = settings.spot_count.div_ceil(columns);
    let (step_x, step_y) = (
        (width - 2.0 * margin) / columns as f64,
        (height - 2.0 * margin) / rows.max(1) as f64,
    );
    let mut centres = Vec::with_capacity(settings.spot_count);
    for index in 0..settings.spot_count {
        let (column, row) = ((index % columns) as f64, (index / columns) as f64);
        let jitter = 0.25 * step_x.min(step_y);
        centres.push(Point2::new(
            margin + (column + 0.5) * step_x + jitter * (rng.random::<f64>() - 0.5),
            margin + (row + 0.5) * step_y + jitter * (rng.random::<f64>() - 0.5),
        ));
    }
    let camera_like = Camera {
        name: String::new(),
        width_px: settings.width_px,
        height_px: settings.height_px,
        interior: Interior::pinhole(1.0, Point2::origin()),
        world_from_camera: WorldFromCamera(nalgebra::Isometry3::identity()),
    };
    let mut radiance: Vec<f32> = (0..camera_like.pixel_count())
        .map(|index| {
            let column = (index % settings.width_px as usize) as f64;
            (settings.background_grey + settings.background_slope_grey_per_px * column) as f32
        })
        .collect();
    for centre in &centres {
        splat_gaussian(
            &mut radiance,
            &camera_like,
            *centre,
            settings.sigma_px,
            settings.peak_grey,
        );
    }
    let noise = Normal::new(0.0_f32, settings.read_noise_grey as f32).ok();
    let pixels = radiance
        .into_iter()
        .map(|value| {
            let n = noise.map_or(0.0, |n| n.sample(&mut rng));
            (value + n).round().clamp(0.0, 255.0) as u8
        })
        .collect();
    let image = GrayImage::from_pixels(settings.width_px, settings.height_px, pixels)
        .unwrap_or_else(|_| GrayImage::new(settings.width_px, settings.height_px));
    (image, centres)
}

/// The RMS distance from each true position to the nearest found one, pixels
/// (infinite when nothing was found): the accuracy of a detector on a
/// [`spot_field`].
#[must_use]
pub fn nearest_rms_px(found: &[Point2<f64>], truth: &[Point2<f64>]) -> f64 {
    let sum: f64 = truth
        .iter()
        .map(|t| {
            found
                .iter()
                .map(|f| (f - t).norm_squared())
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    (sum / truth.len().max(1) as f64).sqrt()
}

/// Spot radius in standard deviations beyond which its contribution is below
/// a tenth of a grey level for any peak up to 255.
const SPOT_EXTENT_SIGMAS: f64 = 4.0;

/// Adds a Gaussian spot of `sigma_px` and `peak` at `centre_px` to a
/// camera's radiance, out to [`SPOT_EXTENT_SIGMAS`].
pub(super) fn splat_gaussian(
    radiance: &mut [f32],
    camera: &Camera,
    centre_px: Point2<f64>,
    sigma_px: f64,
    peak: f64,
) {
    let reach = SPOT_EXTENT_SIGMAS * sigma_px;
    let (width, height) = (f64::from(camera.width_px), f64::from(camera.height_px));
    let u_range = (centre_px.x - reach).max(0.0).ceil()..=(centre_px.x + reach).min(width - 1.0);
    let v_range = (centre_px.y - reach).max(0.0).ceil()..=(centre_px.y + reach).min(height - 1.0);
    if u_range.is_empty() || v_range.is_empty() {
        return;
    }
    let inv_two_sigma_sq = 1.0 / (2.0 * sigma_px * sigma_px);
    let (u_min, u_max) = (*u_range.start() as usize, *u_range.end() as usize);
    let (v_min, v_max) = (*v_range.start() as usize, *v_range.end() as usize);
    for v in v_min..=v_max {
        let dv = v as f64 - centre_px.y;
        let row = v * camera.width_px as usize;
        for u in u_min..=u_max {
            let du = u as f64 - centre_px.x;
            let value = peak * libm::exp(-(du * du + dv * dv) * inv_two_sigma_sq);
            radiance[row + u] += value as f32;
        }
    }
}
