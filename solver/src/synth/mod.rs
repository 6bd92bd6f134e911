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
//! The targets stand in for markers on a person: fourteen markers on the
//! bones of the body model walking on the spot ([`walker`]), so that their
//! paths are smooth, the body rigid and its joint angles known exactly
//! ([`SyntheticScene::walker_state_at`]), or the joints of a recorded BVH
//! motion ([`SyntheticScene::with_motion`]). Either body hides markers behind
//! its limbs, each bone a capsule ([`SyntheticScene::visibility_at`]).
//!
//! [`surface`] renders the posed ellipsoid body in textured clothing, for
//! stereo and silhouettes, with the exact depth along any ray for truth.
//! [`spot_field`] draws spots alone, with their exact centres, for testing
//! and benchmarking detection.

pub mod board;
pub mod field;
mod random;
mod spots;
pub mod surface;
pub mod walker;

pub(crate) use random::Gaussian;
pub use random::SceneRng;
use std::f64::consts::TAU;

use nalgebra::{Point2, Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use crate::bvh::Motion;
use crate::camera::{Camera, Distortion, Interior, WorldFromCamera};
use crate::fit::BodyState;
use crate::image::GrayImage;
use spots::splat_gaussian;

pub use spots::{SpotField, nearest_rms_px, spot_field};

/// Settings of the synthetic capture. Every field carries its unit.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Frame rate, frames per second (PAL: 25).
    pub frame_rate_hz: f64,
    /// Number of cameras (3: the paper's left, right and bottom).
    pub camera_count: usize,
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
    /// Photon (shot) noise: variance per grey level of signal above the
    /// background (the inverse gain, grey levels per photo-electron).
    pub shot_noise_grey_per_grey: f64,
    /// Lens distortion of every camera (rendered and in the exact calibration).
    pub distortion: Distortion,
    /// Render interlaced frames: the odd lines are exposed half a frame
    /// interval after the even lines, as a PAL camera does.
    pub interlaced: bool,
    /// Length of the calibration bar, metres (distance of its two targets).
    pub bar_length_m: f64,
    /// Radius of the capsule around each bone of a recorded motion, metres:
    /// the body that hides markers from cameras (0 = no occlusion).
    pub limb_radius_m: f64,
    /// Period of one walking cycle, seconds.
    pub gait_period_s: f64,
    /// Distance of every camera from the centre of the volume `(0, 0, 1)`,
    /// metres, along its usual direction; `None`: the paper's placements
    /// (about 3.8 m).
    pub camera_distance_m: Option<f64>,
    /// Seed of the noise generator; the same seed gives the same images.
    pub seed: u64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            width_px: 768,
            height_px: 576,
            frame_rate_hz: 25.0,
            camera_count: 3,
            principal_distance_px: 800.0,
            target_diameter_m: 0.025,
            min_spot_sigma_px: 1.0,
            target_peak_grey: 220.0,
            background_grey: 20.0,
            read_noise_grey: 2.0,
            shot_noise_grey_per_grey: 0.25,
            distortion: Distortion::NONE,
            interlaced: false,
            bar_length_m: 0.5,
            limb_radius_m: 0.05,
            gait_period_s: 1.2,
            camera_distance_m: None,
            seed: 1998,
        }
    }
}

/// The walker's marker names, in the order of [`SyntheticScene::targets_at`].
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

/// The walker's bones, as pairs of [`TARGET_NAMES`] indices: the capsules
/// that hide its markers.
pub const WALKER_BONES: [(usize, usize); 14] = [
    (0, 13),
    (13, 1),
    (13, 2),
    (1, 3),
    (2, 4),
    (3, 5),
    (4, 6),
    (13, 7),
    (13, 8),
    (7, 8),
    (7, 9),
    (8, 10),
    (9, 11),
    (10, 12),
];

/// Where the cameras stand: the paper's left, right and bottom for three;
/// otherwise `count` cameras on an arc of 140° in front of the person,
/// 3.8 m away, alternately at 1.4 m and 0.4 m height.
fn camera_placements(count: usize) -> Vec<(String, Point3<f64>)> {
    if count == 3 {
        return vec![
            ("left".into(), Point3::new(-1.3, -3.6, 1.4)),
            ("right".into(), Point3::new(1.3, -3.6, 1.4)),
            ("bottom".into(), Point3::new(0.0, -3.4, 0.25)),
        ];
    }
    let arc = 140_f64.to_radians();
    (0..count)
        .map(|k| {
            let fraction = if count > 1 {
                k as f64 / (count - 1) as f64
            } else {
                0.5
            };
            let angle = -std::f64::consts::FRAC_PI_2 + arc * (fraction - 0.5);
            let height = if k % 2 == 0 { 1.4 } else { 0.4 };
            (
                format!("cam{}", k + 1),
                Point3::new(3.8 * libm::cos(angle), 3.8 * libm::sin(angle), height),
            )
        })
        .collect()
}

/// Who moves in front of the cameras.
#[derive(Clone, Debug)]
enum Performer {
    /// The body model walking on the spot.
    Walking(Box<walker::Walker>),
    /// Markers on the joints of a recorded motion.
    Recorded {
        motion: Motion,
        /// Joints that carry a marker.
        markers: Vec<usize>,
        /// Added to every position so the path is centred on the origin.
        shift: Vector3<f64>,
    },
}

/// Shortest distance of a joint from its parent for it to carry a marker,
/// metres: joints closer than this coincide with their parent's marker.
const MIN_MARKER_SPACING_M: f64 = 0.05;

/// Where the middle of a recorded performance's path is put, metres along
/// world `y` (away from the cameras): beyond the rig's aim point, so that a
/// performer walking towards the cameras stays in view to the end.
const RECORDED_PATH_CENTRE_Y_M: f64 = 0.8;

/// A virtual capture: the rig and the moving targets.
#[derive(Clone, Debug)]
pub struct SyntheticScene {
    config: SynthConfig,
    cameras: Vec<Camera>,
    noise: SceneRng,
    performer: Performer,
}

impl SyntheticScene {
    /// The paper's three-camera rig around a person at the origin.
    #[must_use]
    pub fn new(config: SynthConfig) -> Self {
        let look_at = Point3::new(0.0, 0.0, 1.0);
        let cameras = camera_placements(config.camera_count)
            .into_iter()
            .filter_map(|(name, eye)| {
                let eye = match config.camera_distance_m {
                    Some(distance) => look_at + (eye - look_at).try_normalize(1e-9)? * distance,
                    None => eye,
                };
                Some(Camera {
                    name,
                    width_px: config.width_px,
                    height_px: config.height_px,
                    interior: Interior {
                        distortion: config.distortion,
                        ..Interior::pinhole(
                            config.principal_distance_px,
                            Point2::new(
                                (f64::from(config.width_px) - 1.0) / 2.0,
                                (f64::from(config.height_px) - 1.0) / 2.0,
                            ),
                        )
                    },
                    world_from_camera: WorldFromCamera::look_at(eye, look_at)?,
                })
            })
            .collect();
        let noise = SceneRng::seed_from_u64(config.seed);
        Self {
            config,
            cameras,
            noise,
            performer: Performer::Walking(Box::default()),
        }
    }

    /// The rig filming markers on the joints of `motion` (every joint at least
    /// 5 cm from its parent carries one), its path centred across the volume
    /// and `RECORDED_PATH_CENTRE_Y_M` deep.
    #[must_use]
    pub fn with_motion(config: SynthConfig, motion: Motion) -> Self {
        let markers: Vec<usize> = motion
            .joints
            .iter()
            .enumerate()
            .filter(|(_, joint)| {
                joint.offset.norm() * motion.metres_per_unit >= MIN_MARKER_SPACING_M
            })
            .map(|(index, _)| index)
            .collect();
        let (first, last) = (
            motion.joint_positions(0),
            motion.joint_positions(usize::MAX),
        );
        let shift = match (first.first(), last.first()) {
            (Some(a), Some(b)) => Vector3::new(
                -f64::midpoint(a.x, b.x),
                RECORDED_PATH_CENTRE_Y_M - f64::midpoint(a.y, b.y),
                0.0,
            ),
            _ => Vector3::zeros(),
        };
        Self {
            performer: Performer::Recorded {
                motion,
                markers,
                shift,
            },
            ..Self::new(config)
        }
    }

    /// How long the performance lasts, seconds (`None`: for ever).
    #[must_use]
    pub fn duration_s(&self) -> Option<f64> {
        match &self.performer {
            Performer::Walking(_) => None,
            Performer::Recorded { motion, .. } => Some(motion.duration_s()),
        }
    }

    /// The names of the targets, in the order of [`Self::targets_at`].
    #[must_use]
    pub fn target_names(&self) -> Vec<String> {
        match &self.performer {
            Performer::Walking(_) => TARGET_NAMES.iter().map(|&n| n.to_owned()).collect(),
            Performer::Recorded {
                motion, markers, ..
            } => markers
                .iter()
                .map(|&j| motion.joints[j].name.clone())
                .collect(),
        }
    }

    /// The cameras as a rough initial guess of them: every camera but the
    /// first moved by 7 cm and turned by 1.6°, every principal distance off by
    /// up to 3 % and every principal point by 5 px — the start a bundle
    /// adjustment's tests and benchmarks take.
    #[must_use]
    pub fn rough_cameras(&self) -> Vec<Camera> {
        self.cameras
            .iter()
            .enumerate()
            .map(|(c, camera)| {
                let mut start = camera.clone();
                if c != 0 {
                    start.world_from_camera.0.translation.vector += Vector3::new(0.05, -0.04, 0.03);
                    start.world_from_camera.0.rotation *=
                        nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(
                            0.01, -0.02, 0.015,
                        ));
                }
                start.interior.principal_distance_px *= 1.0 + 0.03 * (c as f64 - 1.0);
                start.interior.principal_point_px += Vector2::new(4.0, -3.0);
                start
            })
            .collect()
    }

    /// The recorded motion driving the markers, if any: its skeleton gives
    /// the true body dimensions and [`Motion::channels_at`] the true joint
    /// angles at any time (the walker's are [`Self::walker_state_at`]).
    #[must_use]
    pub fn motion(&self) -> Option<&Motion> {
        match &self.performer {
            Performer::Walking(_) => None,
            Performer::Recorded { motion, .. } => Some(motion),
        }
    }

    /// The walking body model, when it is the performer.
    #[must_use]
    pub fn walker(&self) -> Option<&walker::Walker> {
        match &self.performer {
            Performer::Walking(walker) => Some(walker),
            Performer::Recorded { .. } => None,
        }
    }

    /// The walker's true dimensions and pose at `time_s` (`None` when a
    /// recorded motion performs instead).
    #[must_use]
    pub fn walker_state_at(&self, time_s: f64) -> Option<BodyState> {
        self.walker()
            .map(|walker| walker.state_at(time_s, self.config.gait_period_s))
    }

    /// The walker's true poses in frames `0..frames` (`None` when a recorded
    /// motion performs instead).
    #[must_use]
    pub fn walker_poses(&self, frames: usize) -> Option<Vec<Vec<f64>>> {
        (0..frames as u64)
            .map(|k| {
                self.walker_state_at(self.frame_time_s(k))
                    .map(|state| state.pose)
            })
            .collect()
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
    /// order of [`Self::target_names`].
    #[must_use]
    pub fn targets_at(&self, time_s: f64) -> Vec<Point3<f64>> {
        match &self.performer {
            Performer::Walking(walker) => walker.targets_at(time_s, self.config.gait_period_s),
            Performer::Recorded {
                motion,
                markers,
                shift,
            } => {
                let joints = motion.joint_positions_at(time_s);
                markers.iter().map(|&j| joints[j] + shift).collect()
            }
        }
    }

    /// Renders frame `index` for every camera (images in camera order).
    pub fn render_frame(&mut self, index: u64) -> Vec<GrayImage> {
        let time_s = self.frame_time_s(index);
        let odd_time_s = if self.config.interlaced {
            time_s + self.field_interval_s()
        } else {
            time_s
        };
        let (even, odd) = (self.targets_at(time_s), self.targets_at(odd_time_s));
        let (even_seen, odd_seen) = (self.visibility_at(time_s), self.visibility_at(odd_time_s));
        let cameras = self.cameras.clone();
        let seen = |points: &[Point3<f64>], visible: &[bool]| -> Vec<Point3<f64>> {
            points
                .iter()
                .zip(visible)
                .filter(|(_, v)| **v)
                .map(|(p, _)| *p)
                .collect()
        };
        cameras
            .iter()
            .enumerate()
            .map(|(c, camera)| {
                let even = seen(&even, &even_seen[c]);
                let odd = seen(&odd, &odd_seen[c]);
                self.render_view(camera, &even, &odd)
            })
            .collect()
    }

    /// Per camera, per target (in the order of [`Self::targets_at`]): whether
    /// the camera sees the target at `time_s`. Each bone (of a recorded
    /// motion, or [`WALKER_BONES`] of the walker) is a capsule of radius
    /// [`SynthConfig::limb_radius_m`]; a marker is hidden when its line of
    /// sight passes through a capsule of a bone that does not end at its own
    /// joint.
    #[must_use]
    pub fn visibility_at(&self, time_s: f64) -> Vec<Vec<bool>> {
        let targets = self.targets_at(time_s);
        let radius = self.config.limb_radius_m;
        // Joint positions, bones as joint pairs, and each target's joint.
        let (joints, bones, markers) = match &self.performer {
            Performer::Walking(_) => (
                targets.clone(),
                WALKER_BONES.to_vec(),
                (0..targets.len()).collect::<Vec<usize>>(),
            ),
            Performer::Recorded {
                motion,
                markers,
                shift,
            } => (
                motion
                    .joint_positions_at(time_s)
                    .into_iter()
                    .map(|p| p + shift)
                    .collect::<Vec<_>>(),
                motion
                    .joints
                    .iter()
                    .enumerate()
                    .filter_map(|(child, joint)| {
                        let parent = joint.parent?;
                        (joint.offset.norm() * motion.metres_per_unit >= MIN_MARKER_SPACING_M)
                            .then_some((parent, child))
                    })
                    .collect::<Vec<_>>(),
                markers.clone(),
            ),
        };
        self.cameras
            .iter()
            .map(|camera| {
                let eye = camera.world_from_camera.centre_in_world();
                markers
                    .iter()
                    .zip(&targets)
                    .map(|(&joint, target)| {
                        radius <= 0.0
                            || !bones.iter().any(|&(a, b)| {
                                // Bones that end at the marker's joint carry it.
                                if a == joint || b == joint {
                                    return false;
                                }
                                // The last stretch of the sight line, within two
                                // radii of the marker, runs inside its own limb.
                                let toward = eye - target;
                                let length = toward.norm();
                                if length <= 2.0 * radius {
                                    return false;
                                }
                                let start = target + toward * (2.0 * radius / length);
                                segment_distance(&start, &eye, &joints[a], &joints[b]) < radius
                            })
                    })
                    .collect()
            })
            .collect()
    }

    /// Time between the even and the odd field of an interlaced frame, seconds.
    #[must_use]
    pub fn field_interval_s(&self) -> f64 {
        0.5 / self.config.frame_rate_hz
    }

    /// Renders targets at `points_in_world` for every camera (images in camera
    /// order), with this scene's optics and noise.
    pub fn render_points(&mut self, points_in_world: &[Point3<f64>]) -> Vec<GrayImage> {
        self.render_fields(points_in_world, points_in_world)
    }

    /// Renders the even lines from `even_in_world` and the odd lines from
    /// `odd_in_world` (an interlaced frame when they differ).
    fn render_fields(
        &mut self,
        even_in_world: &[Point3<f64>],
        odd_in_world: &[Point3<f64>],
    ) -> Vec<GrayImage> {
        let cameras = self.cameras.clone();
        cameras
            .iter()
            .map(|camera| self.render_view(camera, even_in_world, odd_in_world))
            .collect()
    }

    /// The two targets of the calibration bar in frame `index` of a bar
    /// sequence, world frame, metres, exactly [`SynthConfig::bar_length_m`]
    /// apart. The bar's centre sweeps the capture volume (±0.6 m across, ±0.4
    /// m deep, 0.3–1.7 m high) on a Lissajous path while it turns through
    /// every direction, so that a few hundred frames cover the images.
    #[must_use]
    pub fn bar_at(&self, index: u64) -> [Point3<f64>; 2] {
        let t = index as f64 / self.config.frame_rate_hz;
        let centre = Point3::new(
            0.6 * libm::sin(TAU * t / 7.3),
            0.4 * libm::sin(TAU * t / 5.1),
            1.0 + 0.7 * libm::sin(TAU * t / 4.3),
        );
        let azimuth = TAU * t / 3.7;
        let elevation = 1.2 * libm::sin(TAU * t / 6.1);
        let direction = Vector3::new(
            libm::cos(elevation) * libm::cos(azimuth),
            libm::cos(elevation) * libm::sin(azimuth),
            libm::sin(elevation),
        );
        let half = 0.5 * self.config.bar_length_m * direction;
        [centre - half, centre + half]
    }

    /// The bar sequence as the cameras' detections would report it, without
    /// rendering: the first `settings.positions` frames (every
    /// `settings.frame_step`-th) that two or more cameras see whole, each end
    /// projected with Gaussian noise of `settings.noise_px` per coordinate; a
    /// fraction `settings.outlier_fraction` of the ends is replaced by a point
    /// anywhere in the image (a wrong detection).
    #[must_use]
    pub fn bar_recording(&self, settings: &BarRecordingSettings) -> BarRecording {
        let mut rng = SceneRng::seed_from_u64(settings.seed);
        let noise = Normal::new(0.0, settings.noise_px.max(0.0)).ok();
        let inside = |camera: &Camera, end: &Point3<f64>| {
            camera.project(end).filter(|uv| {
                (0.0..f64::from(camera.width_px)).contains(&uv.x)
                    && (0.0..f64::from(camera.height_px)).contains(&uv.y)
            })
        };
        let mut recording = BarRecording::default();
        let step = settings.frame_step.max(1);
        // Bounded: a rig that never sees the bar ends the search.
        for index in (0..settings.positions.saturating_mul(50) as u64).map(|k| k * step) {
            if recording.ends.len() >= settings.positions {
                break;
            }
            let ends = self.bar_at(index);
            let views: Vec<Option<[Point2<f64>; 2]>> = self
                .cameras
                .iter()
                .map(|camera| Some([inside(camera, &ends[0])?, inside(camera, &ends[1])?]))
                .collect();
            if views.iter().flatten().count() < 2 {
                continue;
            }
            let views = views
                .into_iter()
                .zip(&self.cameras)
                .map(|(view, camera)| {
                    view.map(|ends| {
                        ends.map(|uv| {
                            if rng.random::<f64>() < settings.outlier_fraction {
                                return Point2::new(
                                    rng.random::<f64>() * f64::from(camera.width_px),
                                    rng.random::<f64>() * f64::from(camera.height_px),
                                );
                            }
                            let mut jitter = || noise.map_or(0.0, |n| n.sample(&mut rng));
                            uv + Vector2::new(jitter(), jitter())
                        })
                    })
                })
                .collect();
            recording.views.push(views);
            recording.ends.push(ends);
        }
        recording
    }

    /// Renders frame `index` of the calibration bar sequence.
    pub fn render_bar_frame(&mut self, index: u64) -> Vec<GrayImage> {
        let bar = self.bar_at(index);
        self.render_points(&bar)
    }

    fn render_view(
        &mut self,
        camera: &Camera,
        even_in_world: &[Point3<f64>],
        odd_in_world: &[Point3<f64>],
    ) -> GrayImage {
        let config = &self.config;
        let background = config.background_grey as f32;
        let splat_all = |targets: &[Point3<f64>]| {
            let mut radiance = vec![background; camera.pixel_count()];
            for target in targets {
                let Some(uv) = camera.project(target) else {
                    continue;
                };
                let depth_m = camera.point_in_camera(target).z.max(f64::EPSILON);
                let diameter_px =
                    camera.interior.principal_distance_px * config.target_diameter_m / depth_m;
                let sigma_px = (diameter_px / 4.0).max(config.min_spot_sigma_px);
                splat_gaussian(&mut radiance, camera, uv, sigma_px, config.target_peak_grey);
            }
            radiance
        };
        let mut radiance = splat_all(even_in_world);
        if odd_in_world != even_in_world {
            let odd = splat_all(odd_in_world);
            let width = camera.width_px as usize;
            for (row, (even_row, odd_row)) in radiance
                .chunks_exact_mut(width)
                .zip(odd.chunks_exact(width))
                .enumerate()
            {
                if row % 2 == 1 {
                    even_row.copy_from_slice(odd_row);
                }
            }
        }
        let standard_normal = Gaussian::new();
        let (read_variance, shot) = (
            (config.read_noise_grey * config.read_noise_grey) as f32,
            config.shot_noise_grey_per_grey as f32,
        );
        let pixels = radiance
            .into_iter()
            .map(|value| {
                // Read noise everywhere, photon noise on the signal above the
                // background (its variance grows with the signal).
                let sigma = (read_variance + shot * (value - background).max(0.0)).sqrt();
                let noise = sigma * standard_normal.sample(&mut self.noise);
                (value + noise).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        GrayImage::from_pixels(camera.width_px, camera.height_px, pixels)
            .unwrap_or_else(|_| GrayImage::new(camera.width_px, camera.height_px))
    }
}

/// Settings of [`SyntheticScene::bar_recording`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BarRecordingSettings {
    /// Bar positions to record.
    pub positions: usize,
    /// Frames between positions considered.
    pub frame_step: u64,
    /// Standard deviation of the image noise, pixels per coordinate.
    pub noise_px: f64,
    /// Fraction of ends replaced by a wrong detection.
    pub outlier_fraction: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for BarRecordingSettings {
    fn default() -> Self {
        Self {
            positions: 300,
            frame_step: 3,
            noise_px: 0.1,
            outlier_fraction: 0.0,
            seed: 11,
        }
    }
}

/// A recorded bar sequence with its truth.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BarRecording {
    /// Per position, per camera: the two ends in the order of `ends`, or
    /// `None` where the camera does not see both.
    pub views: Vec<Vec<Option<[Point2<f64>; 2]>>>,
    /// The true ends per position, world frame, metres.
    pub ends: Vec<[Point3<f64>; 2]>,
}

impl BarRecording {
    /// The views as a detector reports them: in each, the two ends in a
    /// random order (seeded).
    #[must_use]
    pub fn unordered_views(&self, seed: u64) -> Vec<Vec<Option<[Point2<f64>; 2]>>> {
        let mut rng = SceneRng::seed_from_u64(seed);
        self.views
            .iter()
            .map(|views| {
                views
                    .iter()
                    .map(|view| {
                        view.map(|[a, b]| if rng.random::<bool>() { [b, a] } else { [a, b] })
                    })
                    .collect()
            })
            .collect()
    }
}

/// The shortest distance between segments `p0 p1` and `q0 q1`, metres.
fn segment_distance(p0: &Point3<f64>, p1: &Point3<f64>, q0: &Point3<f64>, q1: &Point3<f64>) -> f64 {
    let (u, v, w) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, b, c, d, e) = (u.dot(&u), u.dot(&v), v.dot(&v), u.dot(&w), v.dot(&w));
    let denominator = a * c - b * b;
    let mut s = if denominator > f64::EPSILON {
        ((b * e - c * d) / denominator).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = if c > f64::EPSILON {
        ((b * s + e) / c).clamp(0.0, 1.0)
    } else {
        0.0
    };
    // Re-project s for the clamped t.
    if a > f64::EPSILON {
        s = ((b * t - d) / a).clamp(0.0, 1.0);
    }
    if c > f64::EPSILON {
        t = ((b * s + e) / c).clamp(0.0, 1.0);
    }
    ((p0 + u * s) - (q0 + v * t)).norm()
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::random::normal_quantile;
    use super::*;

    #[test]
    fn the_tabulated_normal_has_unit_variance_and_normal_quantiles() {
        assert!((normal_quantile(0.975) - 1.959_963_985).abs() < 1e-8);
        assert!((normal_quantile(0.001) + 3.090_232_306).abs() < 1e-8);
        assert!(normal_quantile(0.5).abs() < 1e-15);
        let gaussian = Gaussian::new();
        let mut rng = SceneRng::seed_from_u64(5);
        let samples: Vec<f64> = (0..200_000)
            .map(|_| f64::from(gaussian.sample(&mut rng)))
            .collect();
        let mean = samples.iter().sum::<f64>() / samples.len() as f64;
        let variance =
            samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / samples.len() as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((variance - 1.0).abs() < 0.01, "variance {variance}");
        let beyond = samples.iter().filter(|x| x.abs() > 1.96).count() as f64;
        assert!((beyond / samples.len() as f64 - 0.05).abs() < 0.003);
    }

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
        let visible = scene.visibility_at(scene.frame_time_s(7));
        assert_eq!(images.len(), 3);
        for ((camera, image), seen) in scene.cameras().iter().zip(&images).zip(&visible) {
            let shown = targets.iter().zip(seen).filter(|(_, seen)| **seen);
            for (target, _) in shown {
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

    #[test]
    fn distorted_cameras_render_spots_at_their_distorted_projections() {
        let distortion = Distortion {
            k1: -0.25,
            k2: 0.1,
            ..Distortion::NONE
        };
        let mut scene = SyntheticScene::new(SynthConfig {
            distortion,
            ..SynthConfig::default()
        });
        let images = scene.render_frame(4);
        let targets = scene.targets_at(scene.frame_time_s(4));
        let visible = scene.visibility_at(scene.frame_time_s(4));
        let camera = &scene.cameras()[0];
        assert_eq!(camera.interior.distortion, distortion);
        let shown = targets.iter().zip(&visible[0]).filter(|(_, seen)| **seen);
        for (target, _) in shown {
            let uv = camera.project(target).expect("in front");
            let peak = images[0]
                .get(uv.x.round() as u32, uv.y.round() as u32)
                .expect("inside");
            assert!(peak > 120, "spot at the distorted position {uv}: {peak}");
        }
    }

    #[test]
    fn interlaced_frames_show_the_odd_field_half_a_frame_later() {
        let config = SynthConfig {
            interlaced: true,
            read_noise_grey: 0.0,
            ..SynthConfig::default()
        };
        let mut scene = SyntheticScene::new(config);
        // At frame 15 the legs swing fastest.
        let frame = 15;
        let images = scene.render_frame(frame);
        let camera = &scene.cameras()[0];
        let later = scene.frame_time_s(frame) + scene.field_interval_s();
        // The marker that moves most in this image between the fields.
        let (even, odd) = scene
            .targets_at(scene.frame_time_s(frame))
            .iter()
            .zip(scene.targets_at(later).iter())
            .filter_map(|(a, b)| Some((camera.project(a)?, camera.project(b)?)))
            .max_by(|p, q| (p.0 - p.1).norm().total_cmp(&(q.0 - q.1).norm()))
            .expect("markers in view");
        assert!(
            (even - odd).norm() > 1.5,
            "a marker must move between fields"
        );
        // Detected field by field, each field's target sits where its own
        // exposure time puts it.
        let config = crate::detect::DetectConfig {
            interlaced: true,
            ..Default::default()
        };
        let targets = crate::detect::detect(&images[0], &config);
        let nearest = |field: crate::detect::Field, uv: Point2<f64>| {
            targets
                .iter()
                .filter(|t| t.field == field)
                .map(|t| (t.position_px - uv).norm())
                .fold(f64::INFINITY, f64::min)
        };
        assert!(nearest(crate::detect::Field::Even, even) < 0.3);
        assert!(nearest(crate::detect::Field::Odd, odd) < 0.3);
    }

    #[test]
    fn the_bar_keeps_its_length_and_sweeps_the_images() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let mut covered = vec![[false; 9]; 3];
        for index in 0..500 {
            let [a, b] = scene.bar_at(index);
            assert!(((a - b).norm() - 0.5).abs() < 1e-12);
            for (camera, cells) in scene.cameras().iter().zip(&mut covered) {
                for end in [a, b] {
                    let uv = camera.project(&end).expect("in front");
                    let (u, v) = (uv.x / 768.0 * 3.0, uv.y / 576.0 * 3.0);
                    if (0.0..3.0).contains(&u) && (0.0..3.0).contains(&v) {
                        cells[(v as usize) * 3 + u as usize] = true;
                    }
                }
            }
        }
        for (camera, cells) in scene.cameras().iter().zip(&covered) {
            let count = cells.iter().filter(|&&c| c).count();
            assert!(
                count >= 7,
                "{} sees the bar in {count} of 9 image cells",
                camera.name
            );
        }
    }

    #[test]
    fn other_rigs_see_every_target() {
        for count in [2, 4, 6] {
            let scene = SyntheticScene::new(SynthConfig {
                camera_count: count,
                width_px: 1280,
                height_px: 720,
                principal_distance_px: 1100.0,
                ..SynthConfig::default()
            });
            assert_eq!(scene.cameras().len(), count);
            for camera in scene.cameras() {
                for target in scene.targets_at(0.3) {
                    let uv = camera.project(&target).expect("in front");
                    assert!((0.0..1280.0).contains(&uv.x) && (0.0..720.0).contains(&uv.y));
                }
            }
        }
    }

    use crate::bvh::cmu_walk;

    #[test]
    fn a_cmu_walk_drives_the_markers() {
        let motion = cmu_walk();
        let frames = motion.frames.len();
        let mut scene = SyntheticScene::with_motion(SynthConfig::default(), motion);
        let names = scene.target_names();
        assert_eq!(names.len(), 21, "{names:?}");
        assert!(names.iter().any(|n| n == "Head") && names.iter().any(|n| n == "LeftAnkle"));
        assert!((scene.duration_s().expect("finite") - frames as f64 / 120.0).abs() < 0.01);
        // Bones keep their length through the walk (to interpolation between
        // the 120 Hz frames): ankle to toe.
        let (ankle, toe) = (
            names.iter().position(|n| n == "LeftAnkle").expect("ankle"),
            names.iter().position(|n| n == "LeftToe").expect("toe"),
        );
        let lengths: Vec<f64> = (0..8)
            .map(|k| {
                let p = scene.targets_at(f64::from(k));
                (p[ankle] - p[toe]).norm()
            })
            .collect();
        assert!(
            lengths.iter().all(|l| (l - lengths[0]).abs() < 1e-5),
            "{lengths:?}"
        );
        // Every marker stays in view of every camera, and renders.
        for k in 0..40 {
            let time_s = f64::from(k) * 0.2;
            for camera in scene.cameras() {
                for p in scene.targets_at(time_s) {
                    let uv = camera.project(&p).expect("in front");
                    assert!(
                        (0.0..768.0).contains(&uv.x) && (0.0..576.0).contains(&uv.y),
                        "{uv} at {time_s} s"
                    );
                }
            }
        }
        assert_eq!(scene.render_frame(10).len(), 3);
    }

    #[test]
    fn segment_distance_is_the_closest_approach() {
        let o = Point3::origin();
        let x = Point3::new(1.0, 0.0, 0.0);
        assert!(
            (segment_distance(
                &o,
                &x,
                &Point3::new(0.5, 1.0, -1.0),
                &Point3::new(0.5, 1.0, 1.0)
            ) - 1.0)
                .abs()
                < 1e-12
        );
        assert!(
            (segment_distance(
                &o,
                &x,
                &Point3::new(2.0, 0.0, 0.0),
                &Point3::new(3.0, 0.0, 0.0)
            ) - 1.0)
                .abs()
                < 1e-12
        );
        assert!(
            segment_distance(
                &o,
                &x,
                &Point3::new(0.5, -1.0, 0.0),
                &Point3::new(0.5, 1.0, 0.0)
            ) < 1e-12
        );
    }

    #[test]
    fn the_body_hides_some_markers_from_some_cameras() {
        let motion = cmu_walk();
        let scene = SyntheticScene::with_motion(SynthConfig::default(), motion);
        let (mut hidden, mut total) = (0, 0);
        for k in 0..40 {
            for camera in scene.visibility_at(f64::from(k) * 0.2) {
                hidden += camera.iter().filter(|v| !**v).count();
                total += camera.len();
            }
        }
        let fraction = f64::from(hidden as u32) / f64::from(total as u32);
        println!("occlusion: {hidden} of {total} marker views hidden");
        assert!(
            (0.01..0.4).contains(&fraction),
            "{hidden} of {total} marker views hidden"
        );
        let open = SyntheticScene::with_motion(
            SynthConfig {
                limb_radius_m: 0.0,
                ..SynthConfig::default()
            },
            cmu_walk(),
        );
        assert!(open.visibility_at(1.0).iter().flatten().all(|v| *v));
    }

    #[test]
    fn the_stick_figure_hides_markers_behind_its_limbs() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let period_s = scene.config().gait_period_s;
        let (mut hidden, mut total) = (0, 0);
        for k in 0..50 {
            let time_s = period_s * f64::from(k) / 50.0;
            for camera in scene.visibility_at(time_s) {
                hidden += camera.iter().filter(|v| !**v).count();
                total += camera.len();
            }
        }
        println!("walker: {hidden} of {total} marker views hidden");
        assert!(hidden > 0 && hidden * 5 < total, "{hidden} of {total}");
    }
}
