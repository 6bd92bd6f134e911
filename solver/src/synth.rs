//! Synthetic capture: a virtual rig filming moving retro-reflective targets,
//! with the truth known exactly.
//!
//! The default rig follows the paper (section 2.1): three cameras — left,
//! right and bottom — 768×576 px, 8-bit, 25 frames/s, all looking at a capture
//! volume of about 2 m around a standing person at the world origin.
//!
//! A target of diameter `d` metres at depth `z` covers `c · d / z` pixels
//! (`c` the principal distance). It is drawn as a Gaussian spot with
//! `σ = max(σ_min, c·d / (4z))` and peak `A`, on a background `B` with
//! Gaussian read noise of standard deviation `σ_read`, all in grey levels:
//!
//! ```text
//! I(u, v) = clamp(B + A · exp(−|(u, v) − (u_t, v_t)|² / (2σ²)) + n,  0, 255),  n ~ N(0, σ_read²)
//! ```
//!
//! The targets stand in for markers on a person: fourteen points on a stick
//! figure that walks on the spot, so their paths are smooth and known in
//! closed form ([`SyntheticScene::targets_at`]).

use std::f64::consts::TAU;

use nalgebra::{Point2, Point3};
use rand::{SeedableRng, rngs::SmallRng};
use rand_distr::{Distribution, Normal};

use crate::camera::{Camera, Interior, WorldFromCamera};
use crate::image::GrayImage;

/// Settings of the synthetic capture. Every field carries its unit.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Frame rate, frames per second (PAL: 25).
    pub frame_rate_hz: f64,
    /// Principal distance, pixels.
    pub principal_distance_px: f64,
    /// Target (marker) diameter, metres.
    pub target_diameter_m: f64,
    /// Smallest spot standard deviation, pixels (optics and pixel blur).
    pub min_spot_sigma_px: f64,
    /// Peak brightness of a target above the background, grey levels.
    pub target_peak_grey: f64,
    /// Background level, grey levels.
    pub background_grey: f64,
    /// Read noise standard deviation, grey levels.
    pub read_noise_grey: f64,
    /// Period of one walking cycle, seconds.
    pub gait_period_s: f64,
    /// Seed of the noise generator; the same seed gives the same images.
    pub seed: u64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            width_px: 768,
            height_px: 576,
            frame_rate_hz: 25.0,
            principal_distance_px: 800.0,
            target_diameter_m: 0.025,
            min_spot_sigma_px: 1.0,
            target_peak_grey: 220.0,
            background_grey: 20.0,
            read_noise_grey: 2.0,
            gait_period_s: 1.2,
            seed: 1998,
        }
    }
}

/// Stick-figure marker names, in the order of [`SyntheticScene::targets_at`].
pub const TARGET_NAMES: [&str; 14] = [
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "sternum",
];

/// A virtual capture: the rig and the moving targets.
#[derive(Clone, Debug)]
pub struct SyntheticScene {
    config: SynthConfig,
    cameras: Vec<Camera>,
    noise: SmallRng,
}

impl SyntheticScene {
    /// The paper's three-camera rig around a person at the origin.
    #[must_use]
    pub fn new(config: SynthConfig) -> Self {
        let look_at = Point3::new(0.0, 0.0, 1.0);
        let placements = [
            ("left", Point3::new(-1.3, -3.6, 1.4)),
            ("right", Point3::new(1.3, -3.6, 1.4)),
            ("bottom", Point3::new(0.0, -3.4, 0.25)),
        ];
        let cameras = placements
            .into_iter()
            .filter_map(|(name, eye)| {
                Some(Camera {
                    name: name.to_owned(),
                    width_px: config.width_px,
                    height_px: config.height_px,
                    interior: Interior::pinhole(
                        config.principal_distance_px,
                        Point2::new(
                            (f64::from(config.width_px) - 1.0) / 2.0,
                            (f64::from(config.height_px) - 1.0) / 2.0,
                        ),
                    ),
                    world_from_camera: WorldFromCamera::look_at(eye, look_at)?,
                })
            })
            .collect();
        let noise = SmallRng::seed_from_u64(config.seed);
        Self {
            config,
            cameras,
            noise,
        }
    }

    /// The settings this scene was made with.
    #[must_use]
    pub fn config(&self) -> &SynthConfig {
        &self.config
    }

    /// The cameras, exactly calibrated.
    #[must_use]
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// Capture time of frame `index`, seconds.
    #[must_use]
    pub fn frame_time_s(&self, index: u64) -> f64 {
        index as f64 / self.config.frame_rate_hz
    }

    /// The true target positions at time `time_s`, world frame, metres, in the
    /// order of [`TARGET_NAMES`].
    #[must_use]
    pub fn targets_at(&self, time_s: f64) -> [Point3<f64>; 14] {
        let phase = TAU * time_s / self.config.gait_period_s;
        let swing = phase.sin();
        // Legs and arms swing in opposition; the body bobs twice per cycle.
        let bob = 0.02 * (2.0 * phase).cos();
        let sway = 0.03 * phase.sin();
        let leg = |side: f64, height: f64, reach: f64| {
            Point3::new(
                side * 0.11 + sway,
                -side * swing * reach,
                height + bob * height,
            )
        };
        let arm = |side: f64, height: f64, reach: f64| {
            Point3::new(side * 0.21 + sway, side * swing * reach, height + bob)
        };
        [
            Point3::new(sway, 0.0, 1.72 + bob),
            arm(1.0, 1.45, 0.0),
            arm(-1.0, 1.45, 0.0),
            arm(1.0, 1.17, 0.12),
            arm(-1.0, 1.17, 0.12),
            arm(1.0, 0.92, 0.25),
            arm(-1.0, 0.92, 0.25),
            leg(1.0, 0.95, 0.0),
            leg(-1.0, 0.95, 0.0),
            leg(1.0, 0.52, 0.18),
            leg(-1.0, 0.52, 0.18),
            Point3::new(0.11 + sway, -swing * 0.32, 0.09 + 0.05 * swing.max(0.0)),
            Point3::new(-0.11 + sway, swing * 0.32, 0.09 + 0.05 * (-swing).max(0.0)),
            Point3::new(sway, 0.06, 1.3 + bob),
        ]
    }

    /// Renders frame `index` for every camera (images in camera order).
    pub fn render_frame(&mut self, index: u64) -> Vec<GrayImage> {
        let targets = self.targets_at(self.frame_time_s(index));
        self.render_points(&targets)
    }

    /// Renders targets at `points_in_world` for every camera (images in camera
    /// order), with this scene's optics and noise.
    pub fn render_points(&mut self, points_in_world: &[Point3<f64>]) -> Vec<GrayImage> {
        let cameras = self.cameras.clone();
        cameras
            .iter()
            .map(|camera| self.render_view(camera, points_in_world))
            .collect()
    }

    fn render_view(&mut self, camera: &Camera, targets_in_world: &[Point3<f64>]) -> GrayImage {
        let config = &self.config;
        let mut radiance = vec![config.background_grey as f32; camera.pixel_count()];
        for target in targets_in_world {
            let Some(uv) = camera.project(target) else {
                continue;
            };
            let depth_m = camera.point_in_camera(target).z.max(f64::EPSILON);
            let diameter_px =
                camera.interior.principal_distance_px * config.target_diameter_m / depth_m;
            let sigma_px = (diameter_px / 4.0).max(config.min_spot_sigma_px);
            splat_gaussian(&mut radiance, camera, uv, sigma_px, config.target_peak_grey);
        }
        let read_noise = Normal::new(0.0_f32, config.read_noise_grey as f32).ok();
        let pixels = radiance
            .into_iter()
            .map(|value| {
                let noise = read_noise.map_or(0.0, |n| n.sample(&mut self.noise));
                (value + noise).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        GrayImage::from_pixels(camera.width_px, camera.height_px, pixels)
            .unwrap_or_else(|_| GrayImage::new(camera.width_px, camera.height_px))
    }
}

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
    let mut rng = SmallRng::seed_from_u64(settings.seed);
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

fn splat_gaussian(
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
            let value = peak * (-(du * du + dv * dv) * inv_two_sigma_sq).exp();
            radiance[row + u] += value as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn default_rig_is_the_papers_three_cameras() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let names: Vec<_> = scene.cameras().iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["left", "right", "bottom"]);
        for camera in scene.cameras() {
            assert_eq!((camera.width_px, camera.height_px), (768, 576));
        }
        assert!((scene.frame_time_s(25) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn every_target_is_seen_by_every_camera_over_a_gait_cycle() {
        let scene = SyntheticScene::new(SynthConfig::default());
        for frame in 0..30 {
            for target in scene.targets_at(scene.frame_time_s(frame)) {
                for camera in scene.cameras() {
                    let uv = camera.project(&target).expect("target in front of camera");
                    assert!(
                        (8.0..760.0).contains(&uv.x) && (8.0..568.0).contains(&uv.y),
                        "{} sees a target at {uv} (frame {frame})",
                        camera.name
                    );
                }
            }
        }
    }

    #[test]
    fn rendered_targets_are_bright_spots_at_their_projections() {
        let mut scene = SyntheticScene::new(SynthConfig::default());
        let images = scene.render_frame(7);
        let targets = scene.targets_at(scene.frame_time_s(7));
        assert_eq!(images.len(), 3);
        for (camera, image) in scene.cameras().iter().zip(&images) {
            for target in &targets {
                let uv = camera.project(target).expect("in front");
                let peak = image
                    .get(uv.x.round() as u32, uv.y.round() as u32)
                    .expect("target inside image");
                assert!(peak > 120, "{}: spot at {uv} only {peak}", camera.name);
            }
            // Far from every target, the image is background plus noise.
            let mean = image.pixels().iter().map(|&p| f64::from(p)).sum::<f64>()
                / image.pixels().len() as f64;
            assert!(
                (19.0..25.0).contains(&mean),
                "{}: mean grey {mean}",
                camera.name
            );
        }
    }

    #[test]
    fn targets_move_between_frames() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let (a, b) = (scene.targets_at(0.0), scene.targets_at(0.3));
        let moved = a
            .iter()
            .zip(&b)
            .filter(|(p, q)| (*p - *q).norm() > 0.05)
            .count();
        assert!(moved >= 8, "only {moved} targets moved by more than 5 cm");
    }

    #[test]
    fn the_same_seed_gives_the_same_images() {
        let mut first = SyntheticScene::new(SynthConfig::default());
        let mut second = SyntheticScene::new(SynthConfig::default());
        assert_eq!(first.render_frame(3), second.render_frame(3));
    }
}
