//! 2-D keypoints of several calibrated views associated and intersected in
//! 3-D: which detected person in each view is the one tracked, whether a
//! view has left and right swapped, and each landmark's point from the
//! views that agree on it.
//!
//! 1. **The person.** Every pair of people seen by the two views with the
//!    most people is tried: their common confident landmarks are
//!    intersected ([`crate::intersect`]), each kept where its two rays
//!    reproject within [`Keypoints3dConfig::gate_px`]. Of the pairs that
//!    agree on at least half as many landmarks as the best, the one largest
//!    in the two images (the sum of its bounding boxes' diagonals: the
//!    person nearest the cameras, not one in the background) gives a first
//!    skeleton. In each other view the person whose
//!    landmarks lie nearest that skeleton's reprojection, within the gate
//!    for their median, is taken; a view with none (the tracked person out
//!    of view, only others in it) is left out. A person in the background
//!    projects far from the skeleton and is not taken.
//! 2. **Left and right.** Detectors swap a person's sides when he turns
//!    away. A view whose median reprojection error falls when its left and
//!    right landmarks are exchanged (`LeftKnee`/`RightKnee`,
//!    `left_knee`/`right_knee`, `LKnee`/`RKnee`) is exchanged.
//! 3. **Each landmark.** Its rays from the chosen people are intersected;
//!    while more than two remain and the worst reprojects beyond the gate,
//!    it is dropped (Pose2Sim's triangulation drops views the same way).
//!
//! Keypoints below [`Keypoints3dConfig::min_confidence`] are not used; a
//! ray's σ is [`Keypoints3dConfig::sigma_px`] over its confidence.

use nalgebra::Point3;

use crate::camera::Camera;
use crate::formats::keypoints::{Keypoint, Keypoints2d};
use crate::intersect::{Ray, intersect};

/// Settings of the association and intersection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoints3dConfig {
    /// Keypoints of less confidence are not used.
    pub min_confidence: f64,
    /// σ of a keypoint of confidence 1, pixels.
    pub sigma_px: f64,
    /// Reprojection error beyond which a landmark's view disagrees, pixels.
    pub gate_px: f64,
}

impl Default for Keypoints3dConfig {
    fn default() -> Self {
        Self {
            min_confidence: 0.3,
            sigma_px: 2.0,
            gate_px: 15.0,
        }
    }
}

/// One landmark in 3-D.
#[derive(Clone, Debug, PartialEq)]
pub struct Landmark3d {
    /// The point, world metres.
    pub point_m: Point3<f64>,
    /// The views (indices into the cameras) whose rays it was intersected
    /// from.
    pub views: Vec<usize>,
    /// RMS reprojection error in those views, pixels.
    pub rms_px: f64,
}

/// The tracked person in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Person3d {
    /// Per view, the detected person taken (`None`: the view is left out).
    pub person_in_view: Vec<Option<usize>>,
    /// Per view, whether its left and right were exchanged.
    pub swapped: Vec<bool>,
    /// Per landmark of the layout, its point where two views or more agree.
    pub landmarks: Vec<Option<Landmark3d>>,
}

/// The landmark that mirrors `name` (left for right and back), if any.
#[must_use]
pub fn mirrored_name(name: &str) -> Option<String> {
    for (a, b) in [("Left", "Right"), ("left", "right"), ("LEFT", "RIGHT")] {
        if let Some(rest) = name.strip_prefix(a) {
            return Some(format!("{b}{rest}"));
        }
        if let Some(rest) = name.strip_prefix(b) {
            return Some(format!("{a}{rest}"));
        }
    }
    // OpenPose's `LKnee` / `RKnee`.
    let mut chars = name.chars();
    match (chars.next(), chars.next()) {
        (Some('L'), Some(c)) if c.is_ascii_uppercase() => Some(format!("R{}", &name[1..])),
        (Some('R'), Some(c)) if c.is_ascii_uppercase() => Some(format!("L{}", &name[1..])),
        _ => None,
    }
}

/// Per landmark index, its mirror's index (itself on the midline).
fn mirror_indices(names: &[&str]) -> Vec<usize> {
    (0..names.len())
        .map(|k| {
            mirrored_name(names[k])
                .and_then(|m| names.iter().position(|n| *n == m))
                .unwrap_or(k)
        })
        .collect()
}

/// A person's keypoints with sides exchanged by `mirror` when `swap`.
fn side(person: &[Option<Keypoint>], mirror: &[usize], swap: bool, k: usize) -> Option<Keypoint> {
    let index = if swap { mirror[k] } else { k };
    *person.get(index)?
}

/// Intersects the rays of landmark `k` from `views` `(camera, keypoint)`,
/// dropping the worst while more than two remain and it is beyond the gate.
fn landmark(
    cameras: &[Camera],
    mut views: Vec<(usize, Keypoint)>,
    config: &Keypoints3dConfig,
) -> Option<Landmark3d> {
    loop {
        if views.len() < 2 {
            return None;
        }
        let rays = views
            .iter()
            .map(|(c, kp)| {
                Ray::from_image(
                    &cameras[*c],
                    &kp.position_px,
                    config.sigma_px / kp.confidence.min(1.0),
                )
            })
            .collect::<Option<Vec<_>>>()?;
        let point = intersect(&rays).ok()?.point_in_world;
        let errors: Vec<f64> = views
            .iter()
            .map(|(c, kp)| {
                cameras[*c]
                    .project(&point)
                    .map_or(f64::INFINITY, |uv| (uv - kp.position_px).norm())
            })
            .collect();
        let (worst, worst_error) = errors
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(k, e)| (k, *e))?;
        if worst_error <= config.gate_px || views.len() == 2 {
            if worst_error > config.gate_px {
                return None;
            }
            let rms_px = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
            return Some(Landmark3d {
                point_m: point,
                views: views.iter().map(|(c, _)| *c).collect(),
                rms_px,
            });
        }
        views.remove(worst);
    }
}

/// A person in each of the two seed views and what they agree on.
struct SeedPair {
    /// Landmarks intersected within the gate.
    count: usize,
    /// The sum of their bounding boxes' diagonals, pixels.
    extent_px: f64,
    /// The landmarks.
    skeleton: Vec<Option<Landmark3d>>,
    /// The person in each view.
    people: (usize, usize),
}

/// The diagonal of the bounding box of a person's confident keypoints,
/// pixels (0 for none).
fn extent_px(person: &[Option<Keypoint>], config: &Keypoints3dConfig) -> f64 {
    let points: Vec<_> = person
        .iter()
        .flatten()
        .filter(|kp| kp.confidence >= config.min_confidence)
        .map(|kp| kp.position_px)
        .collect();
    let Some(first) = points.first() else {
        return 0.0;
    };
    let (low, high) = points
        .iter()
        .fold((*first, *first), |(l, h), p| (l.inf(p), h.sup(p)));
    (high - low).norm()
}

/// The median of `values` (`None` when empty).
fn median(mut values: Vec<f64>) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let middle = values.len() / 2;
    Some(*values.select_nth_unstable_by(middle, f64::total_cmp).1)
}

/// The median reprojection error of `person` (sides `swap`ped or not) in
/// camera `camera` from `skeleton`, and how many landmarks it compares.
fn agreement(
    camera: &Camera,
    person: &[Option<Keypoint>],
    skeleton: &[Option<Landmark3d>],
    mirror: &[usize],
    swap: bool,
    config: &Keypoints3dConfig,
) -> Option<(f64, usize)> {
    let errors: Vec<f64> = skeleton
        .iter()
        .enumerate()
        .filter_map(|(k, l)| {
            let kp = side(person, mirror, swap, k)
                .filter(|kp| kp.confidence >= config.min_confidence)?;
            Some((camera.project(&l.as_ref()?.point_m)? - kp.position_px).norm())
        })
        .collect();
    let count = errors.len();
    Some((median(errors)?, count))
}

/// The tracked person of one frame from `views[c]`, the detections of
/// camera `c` (see the module documentation); `None` where no two views
/// agree on a person.
#[must_use]
pub fn associate_and_intersect(
    cameras: &[Camera],
    views: &[&Keypoints2d],
    config: &Keypoints3dConfig,
) -> Option<Person3d> {
    let layout = &views.first()?.layout;
    if views.len() != cameras.len() || views.iter().any(|v| v.layout != *layout) {
        return None;
    }
    let names = layout.names();
    let mirror = mirror_indices(&names);
    let confident = |kp: &Option<Keypoint>| kp.filter(|kp| kp.confidence >= config.min_confidence);
    // 1. The seed pair: the two views with the most people.
    let mut by_people: Vec<usize> = (0..views.len()).collect();
    by_people.sort_by_key(|&c| std::cmp::Reverse(views[c].people.len()));
    let (a, b) = (*by_people.first()?, *by_people.get(1)?);
    let mut pairs: Vec<SeedPair> = Vec::new();
    for (i, pa) in views[a].people.iter().enumerate() {
        for (j, pb) in views[b].people.iter().enumerate() {
            let skeleton: Vec<Option<Landmark3d>> = (0..names.len())
                .map(|k| {
                    let (ka, kb) = (confident(pa.get(k)?), confident(pb.get(k)?));
                    landmark(cameras, vec![(a, ka?), (b, kb?)], config)
                })
                .collect();
            let count = skeleton.iter().flatten().count();
            if count >= 3 {
                pairs.push(SeedPair {
                    count,
                    extent_px: extent_px(pa, config) + extent_px(pb, config),
                    skeleton,
                    people: (i, j),
                });
            }
        }
    }
    let most = pairs.iter().map(|p| p.count).max()?;
    let SeedPair {
        skeleton,
        people: (i, j),
        ..
    } = pairs
        .into_iter()
        .filter(|p| 2 * p.count >= most)
        .max_by(|x, y| x.extent_px.total_cmp(&y.extent_px))?;
    let (skeleton, mirror) = (&skeleton, &mirror);
    // 2. Each view's person and sides.
    let mut person_in_view = vec![None; views.len()];
    let mut swapped = vec![false; views.len()];
    for (c, view) in views.iter().enumerate() {
        let candidates: Vec<(usize, bool, f64)> = view
            .people
            .iter()
            .enumerate()
            .filter(|(p, _)| (c != a || *p == i) && (c != b || *p == j))
            .flat_map(|(p, person)| {
                [false, true].into_iter().filter_map(move |swap| {
                    let (error, count) =
                        agreement(&cameras[c], person, skeleton, mirror, swap, config)?;
                    (count >= 3).then_some((p, swap, error))
                })
            })
            .collect();
        if let Some(&(p, swap, error)) = candidates.iter().min_by(|x, y| x.2.total_cmp(&y.2))
            && error <= config.gate_px
        {
            person_in_view[c] = Some(p);
            swapped[c] = swap;
        }
    }
    // 3. Each landmark from every chosen view.
    let landmarks = (0..names.len())
        .map(|k| {
            let rays: Vec<(usize, Keypoint)> = (0..views.len())
                .filter_map(|c| {
                    let person = &views[c].people[person_in_view[c]?];
                    Some((
                        c,
                        side(person, mirror, swapped[c], k)
                            .filter(|kp| kp.confidence >= config.min_confidence)?,
                    ))
                })
                .collect();
            landmark(cameras, rays, config)
        })
        .collect();
    Some(Person3d {
        person_in_view,
        swapped,
        landmarks,
    })
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use nalgebra::{Point2, Vector3};

    use super::*;
    use crate::body::BodyModel;
    use crate::formats::keypoints::KeypointLayout;

    /// The standard body's joints, named, and four cameras about it.
    fn scene() -> (Vec<String>, Vec<Point3<f64>>, Vec<Camera>) {
        let model = BodyModel::standard();
        let joints = model
            .joint_positions(&model.standard_shape, &model.rest_pose())
            .unwrap();
        let names = model.joints.iter().map(|j| j.name.clone()).collect();
        let scene = crate::synth::SyntheticScene::new(crate::synth::SynthConfig {
            camera_count: 4,
            ..crate::synth::SynthConfig::default()
        });
        (names, joints, scene.cameras().to_vec())
    }

    fn detections(
        camera: &Camera,
        points: &[Point3<f64>],
        shift: &Vector3<f64>,
        k0: usize,
    ) -> Vec<Option<Keypoint>> {
        points
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let uv = camera.project(&(p + shift))?;
                // Deterministic noise of about a pixel.
                let n = |s: usize| ((k * 31 + k0 * 17 + s * 7) as f64).sin();
                Some(Keypoint {
                    position_px: uv + nalgebra::Vector2::new(n(0), n(1)),
                    confidence: 0.9,
                })
            })
            .collect()
    }

    #[test]
    fn the_person_is_found_in_every_view_past_a_bystander_and_a_swap() {
        let (names, joints, cameras) = scene();
        let layout = KeypointLayout::Named(names.clone());
        let bystander = Vector3::new(1.2, 1.5, 0.0);
        let views: Vec<Keypoints2d> = cameras
            .iter()
            .enumerate()
            .map(|(c, camera)| {
                let mut person = detections(camera, &joints, &Vector3::zeros(), c);
                let other = detections(camera, &joints, &bystander, c + 10);
                if c == 2 {
                    // This view's detector swapped the sides.
                    let mirror =
                        mirror_indices(&names.iter().map(String::as_str).collect::<Vec<_>>());
                    person = (0..person.len()).map(|k| person[mirror[k]]).collect();
                }
                if c == 1 {
                    person[5] = None;
                }
                // The bystander first in some views, second in others.
                let people = if c % 2 == 0 {
                    vec![other, person]
                } else {
                    vec![person, other]
                };
                Keypoints2d {
                    layout: layout.clone(),
                    people,
                    frame_label: None,
                }
            })
            .collect();
        let refs: Vec<&Keypoints2d> = views.iter().collect();
        let found =
            associate_and_intersect(&cameras, &refs, &Keypoints3dConfig::default()).unwrap();
        assert_eq!(
            found.person_in_view,
            vec![Some(1), Some(0), Some(1), Some(0)]
        );
        assert_eq!(found.swapped, vec![false, false, true, false]);
        let mut worst = 0.0_f64;
        for (landmark, truth) in found.landmarks.iter().zip(&joints) {
            let landmark = landmark.as_ref().expect("every joint");
            worst = worst.max((landmark.point_m - truth).norm());
        }
        assert!(worst < 0.01, "{worst} m");
        assert_eq!(mirrored_name("LeftUpLeg").as_deref(), Some("RightUpLeg"));
        assert_eq!(mirrored_name("RKnee").as_deref(), Some("LKnee"));
        assert_eq!(mirrored_name("left_eye").as_deref(), Some("right_eye"));
        assert_eq!(mirrored_name("Neck"), None);
        let _ = Point2::<f64>::origin();
    }

    #[test]
    fn a_view_of_someone_else_only_is_left_out_and_nobody_gives_none() {
        let (names, joints, cameras) = scene();
        let layout = KeypointLayout::Named(names);
        let (elsewhere, here) = (Vector3::new(-2.0, 3.0, 0.0), Vector3::zeros());
        let views: Vec<Keypoints2d> = cameras
            .iter()
            .enumerate()
            .map(|(c, camera)| Keypoints2d {
                layout: layout.clone(),
                people: vec![detections(
                    camera,
                    &joints,
                    if c == 3 { &elsewhere } else { &here },
                    c,
                )],
                frame_label: None,
            })
            .collect();
        let refs: Vec<&Keypoints2d> = views.iter().collect();
        let found =
            associate_and_intersect(&cameras, &refs, &Keypoints3dConfig::default()).unwrap();
        assert_eq!(found.person_in_view[3], None);
        assert!(
            found
                .landmarks
                .iter()
                .flatten()
                .all(|l| !l.views.contains(&3))
        );
        let empty: Vec<Keypoints2d> = views
            .iter()
            .map(|v| Keypoints2d {
                people: Vec::new(),
                ..v.clone()
            })
            .collect();
        let refs: Vec<&Keypoints2d> = empty.iter().collect();
        assert!(associate_and_intersect(&cameras, &refs, &Keypoints3dConfig::default()).is_none());
    }
}
