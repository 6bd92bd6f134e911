//! Multi-view correspondence: which targets in different views are images of
//! the same 3-D point (section 2.3; Maas' trinocular epipolar scheme).
//!
//! 1. **Pairs.** For every two views and every two targets, the two rays are
//!    intersected; the pair is a candidate when the point reprojects within
//!    [`CorrespondConfig::tolerance_px`] of both targets — the epipolar band,
//!    measured through the full camera model, so lens distortion bends the
//!    band as it bends the lines. A cheap ray–ray distance test discards most
//!    pairs first.
//! 2. **Confirmation.** Each pair's point is projected into every other view;
//!    every target within the tolerance there makes a candidate set with it
//!    (the nearest is not always the right one when targets crowd).
//! 3. **Selection.** Candidate sets are taken greedily, most views first, then
//!    smallest normalised ray residual, each target used once. Sets seen in
//!    only two views are taken only when neither target had another candidate
//!    in that view pair (otherwise the pair is reported ambiguous), since a
//!    lone epipolar coincidence cannot be confirmed.
//! 4. Every accepted set is intersected with all its rays ([`crate::intersect`]).
//!
//! Targets in no accepted set are reported, per view, as unmatched.

use nalgebra::{Point2, Point3};
use thiserror::Error;

use crate::camera::Camera;
use crate::intersect::{Intersection, Ray, intersect};

/// Settings of the correspondence search. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorrespondConfig {
    /// Half-width of the epipolar band and the confirmation radius, pixels.
    pub tolerance_px: f64,
    /// Image measurement standard deviation, pixels (weights and precision).
    pub sigma_px: f64,
    /// Accept points seen in only two views (when unambiguous).
    pub accept_two_views: bool,
}

impl Default for CorrespondConfig {
    fn default() -> Self {
        Self {
            tolerance_px: 1.0,
            sigma_px: 0.1,
            accept_two_views: true,
        }
    }
}

/// One 3-D point and the targets it was made of.
#[derive(Clone, Debug, PartialEq)]
pub struct Matched {
    /// Per view, the index of the target used, if any.
    pub targets: Vec<Option<usize>>,
    /// The forward intersection of their rays.
    pub intersection: Intersection,
}

impl Matched {
    /// Number of views that see the point.
    #[must_use]
    pub fn view_count(&self) -> usize {
        self.targets.iter().flatten().count()
    }
}

/// The outcome of [`correspond`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Correspondences {
    /// The points found.
    pub points: Vec<Matched>,
    /// Per view, targets left in no point.
    pub unmatched: Vec<Vec<usize>>,
    /// Two-view pairs refused because a target had several candidates.
    pub ambiguous_pairs: usize,
}

/// Why correspondence could not run.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum CorrespondError {
    /// `targets` does not hold one list per camera.
    #[error("{targets} target lists for {cameras} cameras")]
    ViewCount {
        /// Cameras given.
        cameras: usize,
        /// Target lists given.
        targets: usize,
    },
    /// Fewer than two views.
    #[error("correspondence needs at least two views, got {0}")]
    TooFewViews(usize),
}

/// A candidate set of targets, one per view at most.
#[derive(Clone, Debug)]
struct Candidate {
    targets: Vec<Option<usize>>,
    views: usize,
    cost: f64,
    intersection: Intersection,
    /// For a two-view set: did either target have another partner?
    contested: bool,
}

/// Matches `targets[v]` (image coordinates, pixels) across the views of
/// `cameras` (see the module documentation).
pub fn correspond(
    cameras: &[Camera],
    targets: &[Vec<Point2<f64>>],
    config: &CorrespondConfig,
) -> Result<Correspondences, CorrespondError> {
    if cameras.len() != targets.len() {
        return Err(CorrespondError::ViewCount {
            cameras: cameras.len(),
            targets: targets.len(),
        });
    }
    if cameras.len() < 2 {
        return Err(CorrespondError::TooFewViews(cameras.len()));
    }
    let rays: Vec<Vec<Option<Ray>>> = cameras
        .iter()
        .zip(targets)
        .map(|(camera, list)| {
            list.iter()
                .map(|uv| Ray::from_image(camera, uv, config.sigma_px))
                .collect()
        })
        .collect();
    let candidates = candidate_sets(cameras, targets, &rays, config);
    Ok(select(candidates, targets, config))
}

/// Steps 1 and 2 of the module documentation: every candidate set.
fn candidate_sets(
    cameras: &[Camera],
    targets: &[Vec<Point2<f64>>],
    rays: &[Vec<Option<Ray>>],
    config: &CorrespondConfig,
) -> Vec<Candidate> {
    let views = cameras.len();
    let mut candidates: Vec<Candidate> = Vec::new();
    for first in 0..views {
        for second in first + 1..views {
            let pairs = epipolar_pairs(cameras, targets, rays, first, second, config);
            let mut partners_first = vec![0_usize; targets[first].len()];
            let mut partners_second = vec![0_usize; targets[second].len()];
            for &(a, b, _) in &pairs {
                partners_first[a] += 1;
                partners_second[b] += 1;
            }
            for (a, b, point) in pairs {
                let mut base = vec![None; views];
                base[first] = Some(a);
                base[second] = Some(b);
                // Every combination of the targets within the tolerance in
                // the other views (the nearest is not always the right one).
                let mut sets = vec![base];
                for view in (0..views).filter(|&v| v != first && v != second) {
                    let near = within(&cameras[view], &targets[view], &point, config.tolerance_px);
                    if near.is_empty() {
                        continue;
                    }
                    sets = sets
                        .into_iter()
                        .flat_map(|set| {
                            near.iter().map(move |&t| {
                                let mut extended = set.clone();
                                extended[view] = Some(t);
                                extended
                            })
                        })
                        .collect();
                }
                for set in sets {
                    // A set confirmed in another view is found from each of
                    // its view pairs; keep it once, from its first two views.
                    let mut seen_in = set.iter().enumerate().filter_map(|(v, t)| t.map(|_| v));
                    if (seen_in.next(), seen_in.next()) != (Some(first), Some(second)) {
                        continue;
                    }
                    let set_rays: Vec<Ray> = set
                        .iter()
                        .enumerate()
                        .filter_map(|(v, t)| t.and_then(|t| rays[v][t]))
                        .collect();
                    let Ok(intersection) = intersect(&set_rays) else {
                        continue;
                    };
                    candidates.push(Candidate {
                        views: set_rays.len(),
                        targets: set,
                        cost: intersection.normalised_rms,
                        intersection,
                        contested: partners_first[a] > 1 || partners_second[b] > 1,
                    });
                }
            }
        }
    }
    candidates
}

/// Step 3 of the module documentation: the greedy selection.
fn select(
    mut candidates: Vec<Candidate>,
    targets: &[Vec<Point2<f64>>],
    config: &CorrespondConfig,
) -> Correspondences {
    candidates.sort_by(|p, q| q.views.cmp(&p.views).then(p.cost.total_cmp(&q.cost)));
    let mut used: Vec<Vec<bool>> = targets.iter().map(|list| vec![false; list.len()]).collect();
    let mut result = Correspondences::default();
    for candidate in candidates {
        let free = candidate
            .targets
            .iter()
            .enumerate()
            .all(|(view, target)| target.is_none_or(|t| !used[view][t]));
        if !free {
            continue;
        }
        if candidate.views == 2 {
            if !config.accept_two_views {
                continue;
            }
            if candidate.contested {
                result.ambiguous_pairs += 1;
                continue;
            }
        }
        for (view, target) in candidate.targets.iter().enumerate() {
            if let Some(t) = target {
                used[view][*t] = true;
            }
        }
        result.points.push(Matched {
            targets: candidate.targets,
            intersection: candidate.intersection,
        });
    }
    result.unmatched = used
        .iter()
        .map(|flags| {
            flags
                .iter()
                .enumerate()
                .filter(|(_, u)| !**u)
                .map(|(i, _)| i)
                .collect()
        })
        .collect();
    result
}

/// The epipolar curve in `to` of image point `uv_px` of `from`: the ray's
/// points from `near_m` to `far_m` in front of `from` (`samples` of them,
/// spaced evenly in inverse depth, so that the curve is sampled evenly where
/// it bends), projected through `to`'s full camera model — straight for a
/// pinhole, bent by distortion. Points behind `to` or outside its image are
/// left out, which may split the curve: each run is one polyline.
#[must_use]
pub fn epipolar_curve(
    from: &Camera,
    uv_px: &Point2<f64>,
    to: &Camera,
    near_m: f64,
    far_m: f64,
    samples: usize,
) -> Vec<Vec<Point2<f64>>> {
    let Some(ray) = Ray::from_image(from, uv_px, 1.0) else {
        return Vec::new();
    };
    let (near, far) = (near_m.max(1e-3), far_m.max(near_m.max(1e-3)));
    let (width, height) = (f64::from(to.width_px), f64::from(to.height_px));
    let mut runs = vec![Vec::new()];
    for k in 0..samples.max(2) {
        let t = k as f64 / (samples.max(2) - 1) as f64;
        let depth = 1.0 / (1.0 / near + t * (1.0 / far - 1.0 / near));
        let point = ray.origin_in_world + ray.direction_in_world.as_ref() * depth;
        let inside = to.project(&point).filter(|uv| {
            (-0.5..width - 0.5).contains(&uv.x) && (-0.5..height - 0.5).contains(&uv.y)
        });
        match (inside, runs.last_mut()) {
            (Some(uv), Some(run)) => run.push(uv),
            (None, Some(run)) if !run.is_empty() => runs.push(Vec::new()),
            _ => {}
        }
    }
    runs.retain(|run| run.len() >= 2);
    runs
}

/// Target pairs of views `first` and `second` within the epipolar band, with
/// their two-ray point.
fn epipolar_pairs(
    cameras: &[Camera],
    targets: &[Vec<Point2<f64>>],
    rays: &[Vec<Option<Ray>>],
    first: usize,
    second: usize,
    config: &CorrespondConfig,
) -> Vec<(usize, usize, Point3<f64>)> {
    let mut pairs = Vec::new();
    let baseline = cameras[second].world_from_camera.centre_in_world()
        - cameras[first].world_from_camera.centre_in_world();
    let principal_distance_px = cameras[first]
        .interior
        .principal_distance_px
        .min(cameras[second].interior.principal_distance_px);
    for (a, ray_a) in rays[first].iter().enumerate() {
        let Some(ray_a) = ray_a else { continue };
        for (b, ray_b) in rays[second].iter().enumerate() {
            let Some(ray_b) = ray_b else { continue };
            let normal = ray_a.direction_in_world.cross(&ray_b.direction_in_world);
            let sine = normal.norm();
            if sine < 1e-9 {
                continue;
            }
            // Ray–ray distance, and the depth of the closest point along
            // each ray: an offset of d metres at depth z is about c·d / z px.
            let distance_m = baseline.dot(&normal).abs() / sine;
            let (da, db) = (
                ray_a.direction_in_world.as_ref(),
                ray_b.direction_in_world.as_ref(),
            );
            let cosine = da.dot(db);
            let denominator = 1.0 - cosine * cosine;
            let depth_a = (baseline.dot(da) - cosine * baseline.dot(db)) / denominator;
            let depth_b = (cosine * baseline.dot(da) - baseline.dot(db)) / denominator;
            if depth_a <= 0.0 || depth_b <= 0.0 {
                continue;
            }
            let offset_px = distance_m * principal_distance_px / depth_a.max(depth_b);
            if offset_px > 2.0 * config.tolerance_px {
                continue;
            }
            let Ok(found) = intersect(&[*ray_a, *ray_b]) else {
                continue;
            };
            let point = found.point_in_world;
            let within = |camera: &Camera, uv: &Point2<f64>| {
                camera
                    .project(&point)
                    .is_some_and(|p| (p - uv).norm() <= config.tolerance_px)
            };
            if within(&cameras[first], &targets[first][a])
                && within(&cameras[second], &targets[second][b])
            {
                pairs.push((a, b, point));
            }
        }
    }
    pairs
}

/// The targets within `tolerance_px` of `point`'s projection.
fn within(
    camera: &Camera,
    targets: &[Point2<f64>],
    point: &Point3<f64>,
    tolerance_px: f64,
) -> Vec<usize> {
    let Some(projected) = camera.project(point) else {
        return Vec::new();
    };
    targets
        .iter()
        .enumerate()
        .filter(|(_, uv)| (*uv - projected).norm() <= tolerance_px)
        .map(|(index, _)| index)
        .collect()
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use rand::{Rng as _, SeedableRng as _};
    use rand_distr::Distribution as _;

    use super::*;

    #[test]
    fn a_points_epipolar_curve_passes_through_its_image_in_the_other_view() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let cameras = scene.cameras();
        let point = Point3::new(0.1, -0.2, 1.1);
        let (uv_a, uv_b) = (
            cameras[0].project(&point).expect("seen by 0"),
            cameras[1].project(&point).expect("seen by 1"),
        );
        let runs = epipolar_curve(&cameras[0], &uv_a, &cameras[1], 0.3, 20.0, 200);
        assert!(!runs.is_empty());
        // The nearest curve vertex to the true image, then the distance
        // from the image to the curve's segment there.
        let nearest = runs
            .iter()
            .flat_map(|run| run.windows(2))
            .map(|pair| {
                let (a, b) = (pair[0], pair[1]);
                let along = ((uv_b - a).dot(&(b - a)) / (b - a).norm_squared()).clamp(0.0, 1.0);
                (a + (b - a) * along - uv_b).norm()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(nearest < 0.05, "{nearest} px from the curve");
    }
    use crate::synth::{SynthConfig, SyntheticScene};

    /// `count` random points in a person-sized volume, seen by the default
    /// rig with noise σ; each view's targets shuffled. Returns the views'
    /// targets and, per view, the true point index of each target.
    /// Cameras, targets per view, the true point of each target, the points.
    type Scene = (
        Vec<Camera>,
        Vec<Vec<Point2<f64>>>,
        Vec<Vec<usize>>,
        Vec<Point3<f64>>,
    );

    fn scene(count: usize, seed: u64, hide_in_bottom: usize) -> Scene {
        let cameras = SyntheticScene::new(SynthConfig::default())
            .cameras()
            .to_vec();
        let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
        let noise = rand_distr::Normal::new(0.0, 0.05).expect("valid");
        let points: Vec<Point3<f64>> = (0..count)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.3..0.3),
                    rng.random_range(0.05..1.85),
                )
            })
            .collect();
        let mut targets = Vec::new();
        let mut truth = Vec::new();
        for (view, camera) in cameras.iter().enumerate() {
            let mut order: Vec<usize> = (0..count).collect();
            if view == 2 {
                order.truncate(count - hide_in_bottom);
            }
            for i in (1..order.len()).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            targets.push(
                order
                    .iter()
                    .map(|&p| {
                        let uv = camera.project(&points[p]).expect("visible");
                        Point2::new(uv.x + noise.sample(&mut rng), uv.y + noise.sample(&mut rng))
                    })
                    .collect(),
            );
            truth.push(order);
        }
        (cameras, targets, truth, points)
    }

    fn score(found: &Correspondences, truth: &[Vec<usize>]) -> (usize, usize) {
        let (mut correct, mut ghosts) = (0, 0);
        for point in &found.points {
            let ids: Vec<usize> = point
                .targets
                .iter()
                .enumerate()
                .filter_map(|(view, t)| t.map(|t| truth[view][t]))
                .collect();
            if ids.windows(2).all(|w| w[0] == w[1]) {
                correct += 1;
            } else {
                ghosts += 1;
            }
        }
        (correct, ghosts)
    }

    #[test]
    fn sixty_markers_in_three_views_are_matched_correctly() {
        let (mut correct, mut ghosts, mut total) = (0_usize, 0_usize, 0_usize);
        for seed in 0..20 {
            let (cameras, targets, truth, points) = scene(60, seed, 0);
            let found = correspond(&cameras, &targets, &CorrespondConfig::default()).expect("runs");
            let (c, g) = score(&found, &truth);
            correct += c;
            ghosts += g;
            total += 60;
            for point in &found.points {
                if point.view_count() == 3 {
                    let id = truth[0][point.targets[0].expect("view 0")];
                    assert!((point.intersection.point_in_world - points[id]).norm() < 0.01);
                }
            }
        }
        let correct_ratio = correct as f64 / total as f64;
        let ghost_ratio = ghosts as f64 / (correct + ghosts) as f64;
        assert!(correct_ratio >= 0.995, "correct {correct_ratio:.4}");
        assert!(ghost_ratio <= 0.005, "ghosts {ghost_ratio:.4}");
    }

    #[test]
    fn points_hidden_in_one_view_are_found_in_two_or_reported() {
        let (cameras, targets, truth, _) = scene(40, 99, 5);
        let found = correspond(&cameras, &targets, &CorrespondConfig::default()).expect("runs");
        let (correct, ghosts) = score(&found, &truth);
        assert_eq!(ghosts, 0);
        let two_view = found.points.iter().filter(|p| p.view_count() == 2).count();
        // Every hidden point is either matched in two views or left unmatched
        // (ambiguous), never matched wrongly.
        assert_eq!(
            correct + found.unmatched[0].len(),
            40,
            "{two_view} two-view points"
        );
        assert!(found.unmatched[2].is_empty());
    }

    #[test]
    fn bad_input_is_refused() {
        let cameras = SyntheticScene::new(SynthConfig::default())
            .cameras()
            .to_vec();
        let config = CorrespondConfig::default();
        assert_eq!(
            correspond(&cameras, &[vec![]], &config),
            Err(CorrespondError::ViewCount {
                cameras: 3,
                targets: 1
            })
        );
        assert_eq!(
            correspond(&cameras[..1], &[vec![]], &config),
            Err(CorrespondError::TooFewViews(1))
        );
        let empty = correspond(&cameras, &[vec![], vec![], vec![]], &config).expect("runs");
        assert!(empty.points.is_empty());
    }
}
