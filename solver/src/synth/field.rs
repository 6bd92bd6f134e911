//! A wand calibration as field users digitise one: few wand frames seen by
//! more than one camera, many background points, strong lens distortion,
//! hand-digitising noise and a few gross errors.
//!
//! ## The scene
//!
//! - `cameras` cameras of `width_px × height_px` on a ring around a volume
//!   centred at [`FieldWandSettings::volume_centre_m`], at azimuths spread
//!   evenly with jitter (with four cameras, the first and third face each
//!   other across the volume), at 0.7–0.95 m from its centre, looking at it
//!   with a few degrees' error; principal distance 0.72–0.88 image widths,
//!   principal point within 20 px of the centre, radial distortion `k₁` in
//!   [−0.17, −0.13], `k₂` in [0.08, 0.14].
//! - The wand: `frames` positions uniformly in a ball of
//!   [`FieldWandSettings::volume_radius_m`] around the centre, its direction
//!   uniform on the sphere — so within about a metre of the cameras that see
//!   it, spanning several hundred pixels. A camera whose image holds both
//!   ends digitises the frame with probability
//!   [`FieldWandSettings::digitised_fraction`]: the user marked only some
//!   frames in some cameras, and most frames end up in one camera or none.
//! - Background points uniformly in a box around the volume (floor to
//!   ceiling), kept when two or more cameras digitise them (each with
//!   probability [`FieldWandSettings::background_digitised_fraction`] where
//!   the point is in its image), until [`FieldWandSettings::background_points`]
//!   are kept.
//!
//! ## The errors
//!
//! Every image coordinate gets Gaussian noise of
//! [`FieldWandSettings::noise_px`]; a fraction
//! [`FieldWandSettings::gross_error_fraction`] of the observations is
//! wrong: half of the wrong wand views have their two ends swapped (a
//! mislabelled end), the other wrong observations are moved 15–150 px in a
//! random direction. The noise-only observations are kept beside them
//! ([`FieldWand::clean_frames`]) for the floor of the wand score.
//!
//! The views are labelled: end 0 is `pt1` and end 1 `pt2` in every camera
//! (except the mislabelled ones), as easyWand's CSV gives them.

use std::f64::consts::TAU;

use nalgebra::{Point2, Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

use super::random::SceneRng;
use crate::camera::{Camera, Distortion, Interior, WorldFromCamera};

/// Settings of [`field_wand`]; units as named.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldWandSettings {
    /// Seed of everything random (the rig, the wand's path, the noise).
    pub seed: u64,
    /// Number of cameras.
    pub cameras: usize,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Wand frames (rows of the CSV).
    pub frames: usize,
    /// The wand's length, metres.
    pub bar_length_m: f64,
    /// Radius of the ball the wand's centre moves in, metres.
    pub volume_radius_m: f64,
    /// Centre of the volume, world frame (`z` up), metres.
    pub volume_centre_m: [f64; 3],
    /// Chance that a camera seeing the whole wand has it digitised.
    pub digitised_fraction: f64,
    /// Background points to keep (each digitised in two or more cameras).
    pub background_points: usize,
    /// Chance that a camera seeing a background point has it digitised.
    pub background_digitised_fraction: f64,
    /// Standard deviation of the digitising noise, pixels per coordinate.
    pub noise_px: f64,
    /// Fraction of the observations that are gross errors.
    pub gross_error_fraction: f64,
}

impl Default for FieldWandSettings {
    fn default() -> Self {
        Self {
            seed: 1,
            cameras: 4,
            width_px: 2560,
            height_px: 1600,
            frames: 100,
            bar_length_m: 0.2896,
            volume_radius_m: 0.3,
            volume_centre_m: [0.0, 0.0, 1.0],
            digitised_fraction: 0.3,
            background_points: 300,
            background_digitised_fraction: 0.85,
            noise_px: 1.5,
            gross_error_fraction: 0.02,
        }
    }
}

/// A field-like wand calibration with its truth.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldWand {
    /// The true cameras (world frame `z` up, metres).
    pub cameras: Vec<Camera>,
    /// Per frame, per camera: the wand's ends `[pt1, pt2]` as digitised
    /// (noise and gross errors), or `None`.
    pub frames: Vec<Vec<Option<[Point2<f64>; 2]>>>,
    /// The same views with the noise alone (no gross errors).
    pub clean_frames: Vec<Vec<Option<[Point2<f64>; 2]>>>,
    /// The true ends per frame, world frame, metres.
    pub ends: Vec<[Point3<f64>; 2]>,
    /// Per background point, per camera: its image position as digitised,
    /// or `None`.
    pub tie_points: Vec<Vec<Option<Point2<f64>>>>,
    /// The true background points, world frame, metres.
    pub tie_points_in_world: Vec<Point3<f64>>,
    /// Observations made gross errors (wand ends and background points).
    pub gross_errors: usize,
}

impl FieldWand {
    /// Frames digitised in two or more cameras.
    #[must_use]
    pub fn frames_in_two_or_more(&self) -> usize {
        self.frames
            .iter()
            .filter(|views| views.iter().flatten().count() >= 2)
            .count()
    }

    /// Per camera pair `(a, b)`, `a < b`: the frames both digitised and the
    /// background points both digitised.
    #[must_use]
    pub fn shared_per_pair(&self) -> Vec<((usize, usize), usize, usize)> {
        let n = self.cameras.len();
        let mut shared = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                let frames = self
                    .frames
                    .iter()
                    .filter(|v| v[a].is_some() && v[b].is_some())
                    .count();
                let points = self
                    .tie_points
                    .iter()
                    .filter(|v| v[a].is_some() && v[b].is_some())
                    .count();
                shared.push(((a, b), frames, points));
            }
        }
        shared
    }

    /// The diagonal of the bounding box of the true wand ends, metres: the
    /// size of the calibrated volume.
    #[must_use]
    pub fn volume_size_m(&self) -> f64 {
        let mut low = Vector3::repeat(f64::INFINITY);
        let mut high = Vector3::repeat(f64::NEG_INFINITY);
        for end in self.ends.iter().flatten() {
            low = low.inf(&end.coords);
            high = high.sup(&end.coords);
        }
        if self.ends.is_empty() {
            0.0
        } else {
            (high - low).norm()
        }
    }
}

/// Whether `uv` lies inside `camera`'s image, `margin_px` from its edges.
fn inside(camera: &Camera, uv: &Point2<f64>, margin_px: f64) -> bool {
    (margin_px..f64::from(camera.width_px) - margin_px).contains(&uv.x)
        && (margin_px..f64::from(camera.height_px) - margin_px).contains(&uv.y)
}

/// The image position of `point` in `camera`, where it is in front (at
/// least `MIN_DEPTH_M`) and inside the image.
fn seen(camera: &Camera, point: &Point3<f64>) -> Option<Point2<f64>> {
    if camera.point_in_camera(point).z < MIN_DEPTH_M {
        return None;
    }
    camera
        .project(point)
        .filter(|uv| inside(camera, uv, EDGE_MARGIN_PX))
}

/// Nearest a digitised point may be to a camera, metres.
const MIN_DEPTH_M: f64 = 0.25;
/// Digitised points keep this far from the image edges, pixels.
const EDGE_MARGIN_PX: f64 = 5.0;

/// The rig of `settings`: cameras on a ring around the volume.
fn field_cameras(settings: &FieldWandSettings, rng: &mut SceneRng) -> Vec<Camera> {
    let centre = Point3::from(Vector3::from(settings.volume_centre_m));
    let width = f64::from(settings.width_px);
    let height = f64::from(settings.height_px);
    (0..settings.cameras)
        .map(|k| {
            let azimuth = TAU * k as f64 / settings.cameras as f64 + rng.random_range(-0.25..0.25);
            let distance = rng.random_range(0.7..0.95);
            let eye = centre
                + Vector3::new(
                    distance * azimuth.cos(),
                    distance * azimuth.sin(),
                    rng.random_range(-0.4..0.5),
                );
            let aim = centre
                + Vector3::new(
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.1..0.1),
                );
            let world_from_camera = WorldFromCamera::look_at(eye, aim)
                .unwrap_or(WorldFromCamera(nalgebra::Isometry3::identity()));
            let interior = Interior {
                principal_distance_px: width * rng.random_range(0.72..0.88),
                principal_point_px: Point2::new(
                    (width - 1.0) / 2.0 + rng.random_range(-20.0..20.0),
                    (height - 1.0) / 2.0 + rng.random_range(-20.0..20.0),
                ),
                distortion: Distortion {
                    k1: rng.random_range(-0.17..-0.13),
                    k2: rng.random_range(0.08..0.14),
                    ..Distortion::NONE
                },
                affinity: 0.0,
                shear: 0.0,
            };
            Camera {
                name: format!("cam{}", k + 1),
                width_px: settings.width_px,
                height_px: settings.height_px,
                interior,
                world_from_camera,
            }
        })
        .collect()
}

/// A unit vector uniform on the sphere.
fn random_direction(rng: &mut SceneRng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
        );
        if let Some(unit) = v.try_normalize(1e-9) {
            return unit;
        }
    }
}

/// A gross error: `uv` moved 15–150 px in a random direction.
fn gross(uv: Point2<f64>, rng: &mut SceneRng) -> Point2<f64> {
    let angle = rng.random_range(0.0..TAU);
    let distance = rng.random_range(15.0..150.0);
    uv + Vector2::new(angle.cos(), angle.sin()) * distance
}

/// Renders the field-like wand calibration of `settings`.
#[must_use]
pub fn field_wand(settings: &FieldWandSettings) -> FieldWand {
    let mut rng = SceneRng::seed_from_u64(settings.seed);
    let cameras = field_cameras(settings, &mut rng);
    let sigma_px = settings.noise_px.max(0.0);
    let noisy = |uv: Point2<f64>, rng: &mut SceneRng| {
        uv + Vector2::new(
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
        ) * sigma_px
    };
    let centre = Point3::from(Vector3::from(settings.volume_centre_m));
    let half = settings.bar_length_m / 2.0;
    let mut frames = Vec::with_capacity(settings.frames);
    let mut clean_frames = Vec::with_capacity(settings.frames);
    let mut ends = Vec::with_capacity(settings.frames);
    let mut gross_errors = 0;
    for _ in 0..settings.frames {
        let middle = centre
            + random_direction(&mut rng) * settings.volume_radius_m * rng.random::<f64>().cbrt();
        let direction = random_direction(&mut rng);
        let pair = [middle + direction * half, middle - direction * half];
        let mut views = Vec::with_capacity(cameras.len());
        let mut clean = Vec::with_capacity(cameras.len());
        for camera in &cameras {
            let view = match (seen(camera, &pair[0]), seen(camera, &pair[1])) {
                (Some(a), Some(b)) if rng.random::<f64>() < settings.digitised_fraction => {
                    Some([noisy(a, &mut rng), noisy(b, &mut rng)])
                }
                _ => None,
            };
            clean.push(view);
            views.push(view.map(|[a, b]| {
                if rng.random::<f64>() < settings.gross_error_fraction {
                    gross_errors += 1;
                    match rng.random_range(0..3) {
                        0 => [b, a],
                        1 => [gross(a, &mut rng), b],
                        _ => [a, gross(b, &mut rng)],
                    }
                } else {
                    [a, b]
                }
            }));
        }
        frames.push(views);
        clean_frames.push(clean);
        ends.push(pair);
    }
    // Background: a box around the volume, floor to ceiling.
    let mut tie_points = Vec::with_capacity(settings.background_points);
    let mut tie_points_in_world = Vec::with_capacity(settings.background_points);
    let reach = 1.2;
    for _ in 0..settings.background_points * BACKGROUND_TRIES {
        if tie_points.len() == settings.background_points {
            break;
        }
        let point = Point3::new(
            centre.x + rng.random_range(-reach..reach),
            centre.y + rng.random_range(-reach..reach),
            rng.random_range(0.0..2.6),
        );
        let views: Vec<Option<Point2<f64>>> = cameras
            .iter()
            .map(|camera| {
                seen(camera, &point)
                    .filter(|_| rng.random::<f64>() < settings.background_digitised_fraction)
            })
            .collect();
        if views.iter().flatten().count() < 2 {
            continue;
        }
        let views = views
            .into_iter()
            .map(|view| {
                view.map(|uv| {
                    let uv = noisy(uv, &mut rng);
                    if rng.random::<f64>() < settings.gross_error_fraction {
                        gross_errors += 1;
                        gross(uv, &mut rng)
                    } else {
                        uv
                    }
                })
            })
            .collect();
        tie_points.push(views);
        tie_points_in_world.push(point);
    }
    FieldWand {
        cameras,
        frames,
        clean_frames,
        ends,
        tie_points,
        tie_points_in_world,
        gross_errors,
    }
}

/// Candidate background points drawn per point kept, at most.
const BACKGROUND_TRIES: usize = 200;

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn the_field_wand_looks_like_field_data() {
        for seed in 1..=5 {
            let wand = field_wand(&FieldWandSettings {
                seed,
                ..FieldWandSettings::default()
            });
            let multi = wand.frames_in_two_or_more();
            let pairs = wand.shared_per_pair();
            println!(
                "seed {seed}: {multi} frames in ≥ 2 cameras, {} background points, {} gross errors; pairs (frames, points) {:?}",
                wand.tie_points.len(),
                wand.gross_errors,
                pairs.iter().map(|p| (p.1, p.2)).collect::<Vec<_>>()
            );
            assert!((15..=50).contains(&multi), "{multi} multi-camera frames");
            assert_eq!(wand.tie_points.len(), 300);
            assert!(pairs.iter().all(|p| p.1 <= 30));
            // The wand spans hundreds of pixels where it is seen.
            let spans: Vec<f64> = wand
                .clean_frames
                .iter()
                .flatten()
                .flatten()
                .map(|[a, b]| (a - b).norm())
                .collect();
            let mut spans = spans;
            spans.sort_unstable_by(f64::total_cmp);
            let (quartile, median, longest) = (
                spans[spans.len() / 4],
                spans[spans.len() / 2],
                spans[spans.len() - 1],
            );
            println!(
                "  wand spans: quartile {quartile:.0}, median {median:.0}, longest {longest:.0} px"
            );
            assert!(median > 450.0 && longest > 800.0, "{median} {longest}");
        }
    }
}
