//! The body's surface as the cameras see it: the posed ellipsoid body
//! ([`crate::body`], one spheroid per bone) dressed in tight, well-textured
//! clothing (section 3 of the paper proposes it so that stereo has
//! something to match), ray cast into every camera, with its exact depth
//! along any ray for truth.
//!
//! ## Rendering
//!
//! Per pixel `s × s` sub-pixel rays ([`SurfaceRendering::supersampling`])
//! are cast from the projection centre. Bone `j`'s spheroid, in its joint
//! frame, is `(x/ω)² + (y/ω)² + ((z − l)/l)² = 1`; with the ray in that
//! frame scaled by the radii, `o + t d`, the nearest hit is the smaller root
//! of `|o + t d|² = 1`. Only the spheroids whose projected bounding box
//! holds the pixel are tried. A hit at `x` with unit normal `n` has the grey
//! level
//!
//! ```text
//! I = B_body · a(x_j) · (k_a + (1 − k_a) · max(0, n · l))
//! ```
//!
//! — Lambertian, so the same from every camera, as correlation assumes —
//! with `l` the light's direction and `a` the albedo of the clothing, a solid
//! texture evaluated at the point in the joint's frame `x_j` (so it moves
//! with the limb): two octaves of value noise on lattices of
//! [`SurfaceRendering::texture_cell_m`] and half of it, sharpened into
//! blotches. The sub-pixel values are averaged (the pixel's area), the
//! background is flat, and Gaussian read noise is added per pixel.

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use rand::SeedableRng as _;

use super::random::{Gaussian, SceneRng};
use crate::body::BodyModel;
use crate::body::surface::Spheroid;
pub use crate::body::surface::{BodySurface, SurfaceHit};
use crate::camera::Camera;
use crate::image::GrayImage;

/// How the textured body is rendered. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceRendering {
    /// Sub-pixel rays per pixel along each axis (the pixel's area is
    /// averaged over `s²` rays; 1 = point sampling).
    pub supersampling: u32,
    /// Size of the coarse lattice of the clothing's texture, metres (the
    /// blotches are about this big; the fine octave is half of it).
    pub texture_cell_m: f64,
    /// Grey level of the flat background.
    pub background_grey: f64,
    /// Grey level of fully lit white clothing.
    pub body_grey: f64,
    /// Share of the light that is ambient (reaches every side), 0–1.
    pub ambient: f64,
    /// Direction towards the light, world frame (need not be unit).
    pub light_in_world: Vector3<f64>,
    /// Read noise standard deviation, grey levels.
    pub read_noise_grey: f64,
    /// Seed of the noise; the same seed gives the same images.
    pub seed: u64,
}

impl Default for SurfaceRendering {
    fn default() -> Self {
        Self {
            supersampling: 2,
            texture_cell_m: 0.02,
            background_grey: 12.0,
            body_grey: 235.0,
            ambient: 0.35,
            // From above, in front (the cameras' side) and to the left.
            light_in_world: Vector3::new(-0.4, -1.0, 1.2),
            read_noise_grey: 2.0,
            seed: 1997,
        }
    }
}

/// A pose of the standard body for image tests: standing at the origin (feet
/// on the ground), the left forearm bent forward (slanting away from the
/// cameras), the right arm raised sideways and the left thigh forward.
#[must_use]
pub fn reaching_pose(model: &BodyModel) -> Vec<f64> {
    let mut pose = model.rest_pose();
    for (name, value) in [
        ("Hips.z", 0.95),
        ("LeftForeArm.flex", (-60_f64).to_radians()),
        ("RightArm.abduct", (-50_f64).to_radians()),
        ("LeftUpLeg.flex", (-20_f64).to_radians()),
    ] {
        if let Some(k) = model.dof_index(name) {
            pose[k] = value;
        }
    }
    pose
}

/// A start as tracking gives it (the previous frame's fit): every angle of
/// `truth` off by up to `degrees` (a fixed pattern, clamped to the limits),
/// the root by up to `degrees / 2` centimetres, the standard body's shape —
/// for tests, benchmarks and the app's markerless demonstration.
#[must_use]
pub fn tracked_start(
    model: &BodyModel,
    truth: &crate::fit::BodyState,
    degrees: f64,
) -> crate::fit::BodyState {
    let mut state = crate::fit::BodyState::standard(model);
    for (k, dof) in model.dofs.iter().enumerate() {
        let offset = libm::sin(k as f64 * 2.3);
        state.pose[k] = match dof.kind {
            crate::body::DofKind::Translation(_) => truth.pose[k] + 0.005 * degrees * offset,
            crate::body::DofKind::Rotation(_) => {
                let (low, high) = dof.limits;
                (truth.pose[k] + degrees.to_radians() * offset).clamp(low, high)
            }
        };
    }
    state
}

impl BodySurface {
    /// Renders the body in `camera`'s image (see the module doc).
    #[must_use]
    pub fn render(&self, camera: &Camera, settings: &SurfaceRendering) -> GrayImage {
        let (w, h) = (camera.width_px, camera.height_px);
        let footprints = self.footprints(camera);
        let light = settings
            .light_in_world
            .try_normalize(f64::MIN_POSITIVE)
            .unwrap_or_else(Vector3::z);
        let centre = camera.world_from_camera.centre_in_world();
        let s = settings.supersampling.max(1);
        let per_ray = 1.0 / f64::from(s * s);
        let mut radiance = vec![settings.background_grey; camera.pixel_count()];
        let mut candidates: Vec<&Spheroid> = Vec::with_capacity(self.spheroids.len());
        for v in 0..h {
            for u in 0..w {
                candidates.clear();
                candidates.extend(
                    self.spheroids
                        .iter()
                        .zip(&footprints)
                        .filter(|(_, f)| u >= f[0] && u < f[1] && v >= f[2] && v < f[3])
                        .map(|(s, _)| s),
                );
                if candidates.is_empty() {
                    continue;
                }
                let mut sum = 0.0;
                for k in 0..s * s {
                    let uv = Point2::new(
                        f64::from(u) - 0.5 + (f64::from(k % s) + 0.5) / f64::from(s),
                        f64::from(v) - 0.5 + (f64::from(k / s) + 0.5) / f64::from(s),
                    );
                    let hit = camera.ray_direction_in_world(&uv).and_then(|direction| {
                        Self::first_hit_among(&centre, &direction, candidates.iter().copied())
                    });
                    sum += hit.map_or(settings.background_grey, |hit| {
                        self.shade(&hit, &light, settings)
                    });
                }
                radiance[v as usize * w as usize + u as usize] = sum * per_ray;
            }
        }
        let standard_normal = Gaussian::new();
        let mut rng = SceneRng::seed_from_u64(settings.seed ^ hash_name(&camera.name));
        let sigma = settings.read_noise_grey as f32;
        let pixels = radiance
            .into_iter()
            .map(|value| {
                let noisy = value as f32 + sigma * standard_normal.sample(&mut rng);
                noisy.round().clamp(0.0, 255.0) as u8
            })
            .collect();
        GrayImage::from_pixels(w, h, pixels).unwrap_or_else(|_| GrayImage::new(w, h))
    }

    /// The body in every camera, and the clean plates (the empty scene, with
    /// other noise: recorded before the performer stepped in), camera by
    /// camera.
    #[must_use]
    pub fn render_with_plates(
        &self,
        cameras: &[Camera],
        settings: &SurfaceRendering,
    ) -> (Vec<GrayImage>, Vec<GrayImage>) {
        let plate_settings = SurfaceRendering {
            seed: settings.seed.wrapping_add(1),
            ..*settings
        };
        let empty = Self::empty();
        (
            cameras.iter().map(|c| self.render(c, settings)).collect(),
            cameras
                .iter()
                .map(|c| empty.render(c, &plate_settings))
                .collect(),
        )
    }

    /// The grey level of a hit (see the module doc).
    fn shade(&self, hit: &SurfaceHit, light: &Vector3<f64>, settings: &SurfaceRendering) -> f64 {
        let frame = self
            .spheroids
            .iter()
            .find(|s| s.joint == hit.joint)
            .map_or_else(Isometry3::identity, |s| s.world_from_joint);
        let local = frame.inverse_transform_point(&hit.point_in_world);
        let albedo = clothing_albedo(&local, hit.joint, settings.texture_cell_m);
        let lit =
            settings.ambient + (1.0 - settings.ambient) * hit.normal_in_world.dot(light).max(0.0);
        settings.body_grey * albedo * lit
    }
}

/// How far an outline lies from the true body's projected outline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlineErrors {
    /// Median distance, pixels.
    pub median_px: f64,
    /// 90th percentile, pixels.
    pub p90_px: f64,
    /// Share of the points within 1 px, 0–1.
    pub within_1px: f64,
    /// Points measured.
    pub count: usize,
}

/// Distance from an outline point to the truth when none lies within reach,
/// pixels (also the reach).
const OUTLINE_REACH_PX: f64 = 15.0;

/// The distances of `snake`'s points (4 per span) from `truth`'s outline in
/// `camera`, along the snake's normals ([`BodySurface::outline_offset_px`];
/// 15 px where none is within 15 px).
#[must_use]
pub fn outline_errors(
    snake: &crate::silhouette::snake::Snake,
    truth: &BodySurface,
    camera: &Camera,
) -> OutlineErrors {
    const PER_SPAN: usize = 4;
    let mut distances: Vec<f64> = (0..snake.control_points.len() * PER_SPAN)
        .map(|k| {
            let (point, normal) = snake.point_and_normal(k as f64 / PER_SPAN as f64);
            truth
                .outline_offset_px(camera, &point, &normal, OUTLINE_REACH_PX)
                .map_or(OUTLINE_REACH_PX, f64::abs)
        })
        .collect();
    distances.sort_by(f64::total_cmp);
    let quantile = |q: f64| {
        distances
            .get(((distances.len().max(1) - 1) as f64 * q).round() as usize)
            .copied()
            .unwrap_or(OUTLINE_REACH_PX)
    };
    OutlineErrors {
        median_px: quantile(0.5),
        p90_px: quantile(0.9),
        within_1px: distances.iter().filter(|d| **d <= 1.0).count() as f64
            / distances.len().max(1) as f64,
        count: distances.len(),
    }
}

/// The clothing's albedo (0.3–0.95: light against the dark backdrop) at a point of joint `joint`'s frame:
/// two octaves of value noise, sharpened into blotches.
fn clothing_albedo(local: &Point3<f64>, joint: usize, cell_m: f64) -> f64 {
    let seed = (joint as u32).wrapping_mul(0x9E37_79B9);
    let coarse = value_noise(&(local.coords / cell_m), seed);
    let fine = value_noise(&(local.coords * (2.0 / cell_m)), seed ^ 0x5bd1_e995);
    let n = (coarse + 0.7 * fine) / 1.7 - 0.5;
    // A logistic curve: contrast stretched, dark and light patches with
    // shaded edges, no flat areas.
    0.3 + 0.65 / (1.0 + libm::exp(-7.0 * n))
}

/// Smooth value noise in [0, 1] at `p` (lattice units): the lattice values
/// hashed from the corner coordinates and blended with a smoothstep.
fn value_noise(p: &Vector3<f64>, seed: u32) -> f64 {
    let base = p.map(f64::floor);
    let f = p - base;
    let smooth = f.map(|t| t * t * (3.0 - 2.0 * t));
    let (ix, iy, iz) = (base.x as i32, base.y as i32, base.z as i32);
    let mut value = 0.0;
    for corner in 0..8_i32 {
        let (dx, dy, dz) = (corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
        let weight = (if dx == 1 { smooth.x } else { 1.0 - smooth.x })
            * (if dy == 1 { smooth.y } else { 1.0 - smooth.y })
            * (if dz == 1 { smooth.z } else { 1.0 - smooth.z });
        value += weight * lattice_value(ix + dx, iy + dy, iz + dz, seed);
    }
    value
}

/// A pseudo-random value in [0, 1) for a lattice point (an integer hash,
/// the same on every target).
fn lattice_value(x: i32, y: i32, z: i32, seed: u32) -> f64 {
    let mut h = seed
        ^ (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ (z as u32).wrapping_mul(0xCB1A_B31F);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^= h >> 16;
    f64::from(h) / 4_294_967_296.0
}

/// A stable hash of a camera's name, so each camera gets its own noise.
fn hash_name(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::synth::{SynthConfig, SyntheticScene};

    /// The standard body standing at the origin (feet on the ground).
    pub(crate) fn standing() -> (BodyModel, Vec<f64>, Vec<f64>) {
        let model = BodyModel::standard();
        let mut pose = model.rest_pose();
        if let Some(z) = model.dof_index("Hips.z") {
            pose[z] = 0.95;
        }
        let shape = model.standard_shape.clone();
        (model, shape, pose)
    }

    #[test]
    fn a_ray_meets_the_spheroid_where_its_equation_is_one() {
        let (model, shape, pose) = standing();
        let surface = BodySurface::new(&model, &shape, &pose).unwrap();
        let kinematics = model.forward(&shape, &pose).unwrap();
        let origin = Point3::new(0.05, -3.0, 1.1);
        let direction = Vector3::y();
        let hit = surface.first_hit(&origin, &direction).expect("the trunk");
        let local =
            kinematics.world_from_joint[hit.joint].inverse_transform_point(&hit.point_in_world);
        assert!((model.ellipsoid(&shape, hit.joint, &local).unwrap() - 1.0).abs() < 1e-9);
        // Facing the ray, and no other spheroid in front of the point.
        assert!(hit.normal_in_world.dot(&direction) < 0.0);
        assert!(surface.first_hit(&origin, &-direction).is_none());
    }

    #[test]
    fn the_rendered_body_is_textured_and_the_background_flat() {
        let (model, shape, pose) = standing();
        let surface = BodySurface::new(&model, &shape, &pose).unwrap();
        let scene = SyntheticScene::new(SynthConfig::default());
        let camera = &scene.cameras()[0];
        let settings = SurfaceRendering::default();
        let image = surface.render(camera, &settings);
        let centre = camera.world_from_camera.centre_in_world();
        let (mut body, mut background) = (Vec::new(), Vec::new());
        for v in (0..camera.height_px).step_by(3) {
            for u in (0..camera.width_px).step_by(3) {
                let direction = camera
                    .ray_direction_in_world(&Point2::new(f64::from(u), f64::from(v)))
                    .expect("ray");
                let grey = f64::from(image.get(u, v).expect("pixel"));
                match surface.first_hit(&centre, &direction) {
                    Some(_) => body.push(grey),
                    None => background.push(grey),
                }
            }
        }
        let spread = |values: &[f64]| {
            let mean = values.iter().sum::<f64>() / values.len() as f64;
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt()
        };
        // The body covers a tall strip of the image, well textured; the
        // background only has its read noise.
        assert!(body.len() > 1500, "{} body pixels", body.len());
        assert!(spread(&body) > 30.0, "body spread {}", spread(&body));
        assert!(
            spread(&background) < 3.0,
            "background spread {}",
            spread(&background)
        );
    }
}
