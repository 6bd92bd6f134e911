//! Retargeting a BVH clip (CMU's, say) onto the body model, so that a
//! clip's motion drives this crate's skeleton: synthetic truth from real
//! motion, and the standard body animated from a motion library.
//!
//! Each model joint is paired with the clip's joint at the same anatomical
//! place ([`CMU_JOINTS`] for the CMU skeletons; a model joint may also be
//! paired with a clip joint at the far end of its bone, such as the toe).
//! The pairs become markers — at the model joint's centre, or along its
//! bone at the clip's bone length — fitted to the clip's joint positions as in
//! [`super::markers`]: one body shape over the first frames of the clip,
//! then each frame from the previous frame's pose. What joint centres cannot
//! determine (a twist about a bone with no paired child, the hands' angles)
//! stays where the prior holds it; the result is an exact pose of the model
//! either way, which is what synthetic truth needs.

use nalgebra::Point3;
use thiserror::Error;

use super::markers::{Marker, MarkerSet};
use super::{FitConfig, FitError};
use crate::body::BodyModel;
use crate::bvh::Motion;

/// Where a model joint's paired clip joint sits on the model's bone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// At the joint's centre.
    Centre,
    /// At the far end of the joint's (standard) bone.
    End,
}

/// The CMU skeletons' joints paired with the standard model's.
pub const CMU_JOINTS: &[(&str, Place, &str)] = &[
    ("Spine", Place::Centre, "lowerback"),
    ("Head", Place::Centre, "Head"),
    ("LeftArm", Place::Centre, "LeftShoulder"),
    ("LeftForeArm", Place::Centre, "LeftElbow"),
    ("LeftHand", Place::Centre, "LeftWrist"),
    ("RightArm", Place::Centre, "RightShoulder"),
    ("RightForeArm", Place::Centre, "RightElbow"),
    ("RightHand", Place::Centre, "RightWrist"),
    ("LeftUpLeg", Place::Centre, "LeftHip"),
    ("LeftLeg", Place::Centre, "LeftKnee"),
    ("LeftFoot", Place::Centre, "LeftAnkle"),
    ("LeftFoot", Place::End, "LeftToe"),
    ("RightUpLeg", Place::Centre, "RightHip"),
    ("RightLeg", Place::Centre, "RightKnee"),
    ("RightFoot", Place::Centre, "RightAnkle"),
    ("RightFoot", Place::End, "RightToe"),
];

/// The joint-centre markers of [`crate::synth::walker`]'s walking body
/// ([`crate::synth::TARGET_NAMES`]; its sternum sits on the chest, not on a
/// joint's centre, and the walker adds it).
pub const WALKER_JOINTS: &[(&str, Place, &str)] = &[
    ("Head", Place::End, "head"),
    ("LeftArm", Place::Centre, "left_shoulder"),
    ("RightArm", Place::Centre, "right_shoulder"),
    ("LeftForeArm", Place::Centre, "left_elbow"),
    ("RightForeArm", Place::Centre, "right_elbow"),
    ("LeftHand", Place::Centre, "left_wrist"),
    ("RightHand", Place::Centre, "right_wrist"),
    ("LeftUpLeg", Place::Centre, "left_hip"),
    ("RightUpLeg", Place::Centre, "right_hip"),
    ("LeftLeg", Place::Centre, "left_knee"),
    ("RightLeg", Place::Centre, "right_knee"),
    ("LeftFoot", Place::Centre, "left_ankle"),
    ("RightFoot", Place::Centre, "right_ankle"),
];

/// The marker set of `pairs`: per pair a marker named after the other
/// skeleton's joint, at the model joint's centre or along its bone — at the
/// other skeleton's bone length in `clip`'s frame when given (from the joint
/// paired with this one's centre), else at the standard bone's.
///
/// # Errors
/// A pair naming a joint the model (or the clip, when given) lacks.
pub fn paired_markers(
    model: &BodyModel,
    pairs: &[(&str, Place, &str)],
    clip: Option<(&Motion, usize)>,
) -> Result<MarkerSet, RetargetError> {
    let unknown = |name: &str, side| RetargetError::UnknownJoint {
        name: name.to_owned(),
        side,
    };
    let clip_index =
        |name: &str| clip.and_then(|(motion, _)| motion.joints.iter().position(|j| j.name == name));
    let mut markers = Vec::with_capacity(pairs.len());
    for &(ours, place, theirs) in pairs {
        let joint = model
            .joint_index(ours)
            .ok_or_else(|| unknown(ours, "model"))?;
        if clip.is_some() && clip_index(theirs).is_none() {
            return Err(unknown(theirs, "clip"));
        }
        let standard = model.standard_shape[model.joints[joint].length];
        let along = match place {
            Place::Centre => 0.0,
            Place::End => match (clip, clip_index(theirs)) {
                (Some((motion, frame)), Some(end)) => pairs
                    .iter()
                    .find(|&&(o, p, _)| o == ours && p == Place::Centre)
                    .and_then(|&(_, _, centre)| clip_index(centre))
                    .map_or(standard, |centre| {
                        let positions = motion.joint_positions(frame);
                        (positions[end] - positions[centre]).norm()
                    }),
                _ => standard,
            },
        };
        markers.push(Marker::new(theirs, joint, Point3::new(0.0, 0.0, along)));
    }
    Ok(MarkerSet { markers })
}

/// Why a clip could not be retargeted.
#[derive(Debug, Error, PartialEq)]
pub enum RetargetError {
    /// A pair names a joint the model or the clip does not have.
    #[error("retarget: no joint {name:?} in the {side}")]
    UnknownJoint {
        /// The joint.
        name: String,
        /// "model" or "clip".
        side: &'static str,
    },
    /// A frame index beyond the clip.
    #[error("retarget: frame {frame} of a clip of {frames}")]
    Frame {
        /// The index asked for.
        frame: usize,
        /// Frames in the clip.
        frames: usize,
    },
    /// The fit refused.
    #[error("retarget: {0}")]
    Fit(#[from] FitError),
}

/// A clip's motion on the model.
#[derive(Clone, Debug, PartialEq)]
pub struct Retargeted {
    /// The body's shape fitted to the clip's skeleton.
    pub shape: Vec<f64>,
    /// One pose per frame asked for.
    pub poses: Vec<Vec<f64>>,
    /// RMS distance of the paired joints after the fit, metres (how well
    /// the model's proportions follow the clip's skeleton).
    pub rms_m: f64,
}

/// Retargets `frames` of `motion` onto `model` through `pairs` (model
/// joint, place on its bone, clip joint); the shape from the first
/// `shape_frames` of them.
///
/// # Errors
/// A pair naming a joint missing on either side, a frame beyond the clip,
/// or a fit that cannot run.
pub fn retarget(
    model: &BodyModel,
    motion: &Motion,
    pairs: &[(&str, Place, &str)],
    frames: &[usize],
    shape_frames: usize,
) -> Result<Retargeted, RetargetError> {
    if let Some(&frame) = frames.iter().find(|&&f| f >= motion.frames.len()) {
        return Err(RetargetError::Frame {
            frame,
            frames: motion.frames.len(),
        });
    }
    let first = frames.first().copied().unwrap_or(0);
    let set = paired_markers(model, pairs, Some((motion, first)))?;
    let clip_joints: Vec<usize> = pairs
        .iter()
        .filter_map(|&(_, _, theirs)| motion.joints.iter().position(|j| j.name == theirs))
        .collect();
    let observed: Vec<Vec<Option<Point3<f64>>>> = frames
        .iter()
        .map(|&f| {
            let positions = motion.joint_positions(f);
            clip_joints.iter().map(|&j| Some(positions[j])).collect()
        })
        .collect();
    // Joint centres are not markers: the model's proportions differ from
    // the clip's by centimetres, so the σ is that of the mismatch.
    let sigma_m = 0.01;
    let config = FitConfig::default();
    if observed.is_empty() {
        return Err(FitError::NoObservations.into());
    }
    let shape_set = &observed[..shape_frames.clamp(1, observed.len())];
    let shape = set.fit_sequence(model, shape_set, sigma_m, &config)?.shape;
    let tracked = set.track(
        model,
        &shape,
        &observed,
        sigma_m,
        1,
        &config,
        &mut |_, _| {},
    )?;
    let rms_m = set
        .rms_m(model, &shape, &tracked.poses, &observed)
        .map_err(FitError::from)?;
    Ok(Retargeted {
        shape,
        poses: tracked.poses,
        rms_m,
    })
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use nalgebra::Vector3;
    use rand::{SeedableRng, rngs::SmallRng};
    use rand_distr::{Distribution, Normal};

    use super::super::BodyState;
    use super::*;
    use crate::body::DofKind;

    use crate::bvh::cmu_walk;

    /// The body-fit acceptance with markers on truth driven by a CMU clip:
    /// the walk retargeted onto the model, its standard 60 markers with
    /// 0.5 mm noise, shape and motion fitted together.
    #[test]
    fn markers_on_a_retargeted_cmu_walk_recover_its_angles_and_dimensions() {
        let model = BodyModel::standard();
        let motion = cmu_walk();
        let frames: Vec<usize> = (0..motion.frames.len()).step_by(40).collect();
        let truth = retarget(&model, &motion, CMU_JOINTS, &frames, 8).expect("retargets");
        println!(
            "retargeted {} frames, joint centres within {:.1} mm RMS",
            frames.len(),
            truth.rms_m * 1e3
        );
        assert!(truth.rms_m < 0.015, "the model follows the clip's skeleton");
        // The walk moves: the knees bend by tens of degrees.
        let knee = model.dof_index("LeftLeg.flex").expect("knee");
        let (low, high) = truth.poses.iter().fold((f64::MAX, f64::MIN), |(l, h), p| {
            (l.min(p[knee]), h.max(p[knee]))
        });
        assert!(
            (high - low).to_degrees() > 30.0,
            "knee range {:.0}°",
            (high - low).to_degrees()
        );
        let set = MarkerSet::standard(&model);
        let noise = Normal::new(0.0, 0.0005).expect("σ");
        let mut rng = SmallRng::seed_from_u64(8);
        let observed: Vec<Vec<Option<Point3<f64>>>> = truth
            .poses
            .iter()
            .map(|pose| {
                let state = BodyState {
                    shape: truth.shape.clone(),
                    pose: pose.clone(),
                };
                set.positions(&model, &state)
                    .unwrap()
                    .into_iter()
                    .map(|p| Some(p + Vector3::from_fn(|_, _| noise.sample(&mut rng))))
                    .collect()
            })
            .collect();
        let solution = set
            .fit_sequence(&model, &observed, 0.0005, &FitConfig::default())
            .expect("fits");
        let (mut squared, mut count) = (0.0, 0);
        for (found, true_pose) in solution.poses.iter().zip(&truth.poses) {
            for (k, dof) in model.dofs.iter().enumerate() {
                if matches!(dof.kind, DofKind::Rotation(_)) {
                    squared += (found[k] - true_pose[k]).to_degrees().powi(2);
                    count += 1;
                }
            }
        }
        let rms = (squared / f64::from(count)).sqrt();
        println!("CMU-driven truth: joint-angle RMS {rms:.3}° over {count} angles");
        assert!(rms <= 1.0, "joint-angle RMS {rms}°");
        for joint in &model.joints {
            let q = joint.length;
            let error = (solution.shape[q] - truth.shape[q]).abs() / truth.shape[q];
            println!("{}: length error {:.3} %", joint.name, error * 100.0);
            assert!(
                error < 0.01,
                "{}: length off by {:.2} %",
                joint.name,
                error * 100.0
            );
        }
    }

    #[test]
    fn unknown_joints_and_frames_are_named() {
        let model = BodyModel::standard();
        let motion = cmu_walk();
        assert_eq!(
            retarget(&model, &motion, &[("Tail", Place::Centre, "Hips")], &[0], 1),
            Err(RetargetError::UnknownJoint {
                name: "Tail".into(),
                side: "model"
            })
        );
        assert_eq!(
            retarget(
                &model,
                &motion,
                &[("Hips", Place::Centre, "Pelvis")],
                &[0],
                1
            ),
            Err(RetargetError::UnknownJoint {
                name: "Pelvis".into(),
                side: "clip"
            })
        );
        assert!(matches!(
            retarget(&model, &motion, CMU_JOINTS, &[100_000], 1),
            Err(RetargetError::Frame { frame: 100_000, .. })
        ));
    }
}
