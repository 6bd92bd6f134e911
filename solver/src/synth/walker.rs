//! The synthetic walker: the body model itself walking on the spot, with
//! fourteen markers fixed to its bones, so that a capture of it has an exact
//! joint-angle truth.
//!
//! The body is [`BodyModel::standard`] with its own proportions
//! ([`WALKER_PROPORTIONS`]: broader shoulders and hips, shorter arms and
//! trunk than the standard body), which a fit starting from the standard
//! body has to find. With gait phase `φ = 2π t / T` (`T` the gait period),
//! the legs swing `∓24° sin φ` in opposition, the arms `±18° sin φ` against
//! them, the knees bend `10°` to `40°` and the elbows `15°` to `35°`; the
//! pelvis turns `∓5° sin φ` and rolls `3° sin φ`, the trunk counter-turns
//! `6° sin φ` and leans `4°` forward; the root sways `3 cm sin φ` sideways
//! and bobs `1.5 cm cos 2φ` ([`Walker::pose_at`]).
//!
//! The markers sit on the joint centres of [`WALKER_JOINTS`] (the head's on
//! its crown) plus one on the sternum, in the order of
//! [`super::TARGET_NAMES`]. Joint-centre markers cannot see a rotation about
//! the line through two of them, so the walker leaves those at rest: the
//! forearms' twists, the hands, the feet, the neck and the head (the one
//! head marker cannot split the neck's bend from the head's). Every other
//! rotation moves, and [`AngleErrors::between`] compares a fit with the truth
//! over the rotations its report calls determined.

use nalgebra::Point3;

use crate::body::{BodyModel, DofKind};
use crate::fit::BodyState;
use crate::fit::markers::{Marker, MarkerSet};
use crate::fit::retarget::{WALKER_JOINTS, paired_markers};

/// The walker's own dimensions: shape values of [`BodyModel::standard`]
/// that differ from the standard body's, metres.
pub const WALKER_PROPORTIONS: &[(&str, f64)] = &[
    ("shoulders.half_width", 0.20),
    ("hips.half_width", 0.10),
    ("Spine.length", 0.42),
    ("LeftArm.length", 0.28),
    ("RightArm.length", 0.28),
    ("LeftForeArm.length", 0.25),
    ("RightForeArm.length", 0.25),
    ("LeftUpLeg.length", 0.44),
    ("RightUpLeg.length", 0.44),
    ("LeftLeg.length", 0.42),
    ("RightLeg.length", 0.42),
];

/// Where the sternum marker sits in the spine's frame, metres: on the chest,
/// in front (the body faces `−y`).
const STERNUM_IN_SPINE_M: [f64; 3] = [0.0, -0.09, 0.30];

/// Height of the hips' joint at the middle of the bob, metres.
const HIPS_HEIGHT_M: f64 = 0.93;

/// The walking body model and its markers.
#[derive(Clone, Debug)]
pub struct Walker {
    model: BodyModel,
    shape: Vec<f64>,
    markers: MarkerSet,
}

impl Default for Walker {
    fn default() -> Self {
        Self::new()
    }
}

impl Walker {
    /// The standard body with [`WALKER_PROPORTIONS`] and its fourteen
    /// markers.
    #[must_use]
    pub fn new() -> Self {
        let model = BodyModel::standard();
        let mut shape = model.standard_shape.clone();
        for &(name, value) in WALKER_PROPORTIONS {
            if let Some(k) = model.shape_names.iter().position(|n| n == name) {
                shape[k] = value;
            }
        }
        // The standard model has every joint the walker's pairs name, so the
        // set is complete; an empty set would only leave the scene markerless.
        let mut markers =
            paired_markers(&model, WALKER_JOINTS, None).unwrap_or_else(|_| MarkerSet {
                markers: Vec::new(),
            });
        if let Some(spine) = model.joint_index("Spine") {
            markers.markers.push(Marker::new(
                "sternum",
                spine,
                Point3::from(STERNUM_IN_SPINE_M),
            ));
        }
        Self {
            model,
            shape,
            markers,
        }
    }

    /// The body model the walker is made of.
    #[must_use]
    pub fn model(&self) -> &BodyModel {
        &self.model
    }

    /// The walker's true dimensions ([`BodyModel::shape_names`]), metres.
    #[must_use]
    pub fn shape(&self) -> &[f64] {
        &self.shape
    }

    /// The fourteen markers, in the order of [`super::TARGET_NAMES`].
    #[must_use]
    pub fn markers(&self) -> &MarkerSet {
        &self.markers
    }

    /// The true pose at `time_s` of a gait of period `gait_period_s`
    /// ([`BodyModel::dofs`]: radians and metres).
    #[must_use]
    pub fn pose_at(&self, time_s: f64, gait_period_s: f64) -> Vec<f64> {
        let phase = std::f64::consts::TAU * time_s / gait_period_s;
        let (swing, lift) = (libm::sin(phase), libm::sin(phase - 1.0));
        let mut pose = self.model.rest_pose();
        let mut set = |name: &str, value: f64| {
            if let Some(k) = self.model.dof_index(name) {
                pose[k] = value;
            }
        };
        set("Hips.x", 0.03 * swing);
        set("Hips.z", HIPS_HEIGHT_M + 0.015 * libm::cos(2.0 * phase));
        set("Hips.heading", (-5.0 * swing).to_radians());
        set("Hips.tilt", 2_f64.to_radians());
        set("Hips.roll", (3.0 * swing).to_radians());
        set("Spine.flex", 4_f64.to_radians());
        set("Spine.twist", (6.0 * swing).to_radians());
        for (side, sign) in [("Left", 1.0), ("Right", -1.0)] {
            let swing = sign * swing;
            let lift = sign * lift;
            // Forward is a negative flexion of hip and shoulder, a positive
            // one of the knee and a negative one of the elbow.
            set(&format!("{side}UpLeg.flex"), (-24.0 * swing).to_radians());
            set(&format!("{side}UpLeg.abduct"), (sign * 2.0).to_radians());
            set(&format!("{side}UpLeg.twist"), (sign * 3.0).to_radians());
            set(
                &format!("{side}Leg.flex"),
                (25.0 + 15.0 * lift).to_radians(),
            );
            set(&format!("{side}Arm.flex"), (18.0 * swing).to_radians());
            set(&format!("{side}Arm.abduct"), (sign * 5.0).to_radians());
            set(&format!("{side}Arm.twist"), (sign * 6.0).to_radians());
            set(
                &format!("{side}ForeArm.flex"),
                (-25.0 + 10.0 * swing).to_radians(),
            );
        }
        pose
    }

    /// The true body at `time_s`.
    #[must_use]
    pub fn state_at(&self, time_s: f64, gait_period_s: f64) -> BodyState {
        BodyState {
            shape: self.shape.clone(),
            pose: self.pose_at(time_s, gait_period_s),
        }
    }

    /// The markers' positions at `time_s`, world frame, metres, in the order
    /// of [`super::TARGET_NAMES`].
    #[must_use]
    pub fn targets_at(&self, time_s: f64, gait_period_s: f64) -> Vec<Point3<f64>> {
        // Never an error: the walker's shape and poses are made for its own
        // model, and its fields are private.
        self.markers
            .positions(&self.model, &self.state_at(time_s, gait_period_s))
            .unwrap_or_default()
    }
}

/// How far fitted joint angles are from the truth, over the rotations the
/// fit's report calls determined.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleErrors {
    /// RMS of the angle errors, degrees.
    pub rms_deg: f64,
    /// The largest error, degrees.
    pub max_deg: f64,
    /// Angle values compared (DOFs × frames).
    pub compared: usize,
    /// Rotational DOFs compared in at least one frame.
    pub dofs: usize,
}

impl AngleErrors {
    /// Compares `fitted` poses with `truth`, frame by frame, over the
    /// rotational DOFs of `model` that are not in that frame's
    /// `undetermined` list (a frame without a list counts every DOF as
    /// determined). Frames beyond the shorter sequence are not compared.
    #[must_use]
    pub fn between(
        model: &BodyModel,
        truth: &[Vec<f64>],
        fitted: &[Vec<f64>],
        undetermined: &[Vec<usize>],
    ) -> Self {
        let (mut squared, mut max_deg, mut compared) = (0.0, 0.0_f64, 0_usize);
        let mut seen = vec![false; model.dofs.len()];
        for (frame, (true_pose, pose)) in truth.iter().zip(fitted).enumerate() {
            let skipped = undetermined.get(frame).map_or(&[][..], Vec::as_slice);
            for (k, dof) in model.dofs.iter().enumerate() {
                if !matches!(dof.kind, DofKind::Rotation(_)) || skipped.contains(&k) {
                    continue;
                }
                let (Some(a), Some(b)) = (pose.get(k), true_pose.get(k)) else {
                    continue;
                };
                let error = (a - b).to_degrees().abs();
                squared += error * error;
                max_deg = max_deg.max(error);
                compared += 1;
                seen[k] = true;
            }
        }
        Self {
            rms_deg: if compared == 0 {
                0.0
            } else {
                (squared / compared as f64).sqrt()
            },
            max_deg,
            compared,
            dofs: seen.iter().filter(|&&s| s).count(),
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::synth::TARGET_NAMES;

    #[test]
    fn the_walker_is_rigid_and_its_markers_are_named_in_order() {
        let walker = Walker::new();
        let names: Vec<&str> = walker
            .markers()
            .markers
            .iter()
            .map(|m| m.name.as_str())
            .collect();
        assert_eq!(names, TARGET_NAMES);
        // Every proportion names a shape value of the model.
        for (name, _) in WALKER_PROPORTIONS {
            assert!(
                walker.model().shape_names.iter().any(|n| n == name),
                "{name}"
            );
        }
        // Bones keep their length through the gait.
        let distance = |targets: &[Point3<f64>], a: &str, b: &str| {
            let index = |n: &str| TARGET_NAMES.iter().position(|&t| t == n).expect("name");
            (targets[index(a)] - targets[index(b)]).norm()
        };
        let first = walker.targets_at(0.0, 1.2);
        for k in 1..30 {
            let targets = walker.targets_at(f64::from(k) * 0.04, 1.2);
            for (a, b) in [
                ("left_hip", "left_knee"),
                ("right_knee", "right_ankle"),
                ("left_shoulder", "left_elbow"),
                ("right_elbow", "right_wrist"),
                ("left_shoulder", "sternum"),
            ] {
                let change = (distance(&targets, a, b) - distance(&first, a, b)).abs();
                assert!(change < 1e-12, "{a}–{b} changes by {change} m");
            }
        }
        assert!((distance(&first, "left_hip", "left_knee") - 0.44).abs() < 1e-12);
        // A person's height: the crown at about 1.75 m, the ankles near the floor.
        let head = first[0].z;
        assert!((1.6..1.9).contains(&head), "head at {head} m");
        assert!(
            first[11].z > 0.0 && first[11].z < 0.2,
            "ankle at {} m",
            first[11].z
        );
    }

    #[test]
    fn the_gait_keeps_every_angle_inside_its_limits() {
        let walker = Walker::new();
        for k in 0..60 {
            let pose = walker.pose_at(f64::from(k) * 0.02, 1.2);
            for (value, dof) in pose.iter().zip(&walker.model().dofs) {
                if let DofKind::Rotation(_) = dof.kind {
                    let (low, high) = dof.limits;
                    assert!(
                        (low..=high).contains(value),
                        "{} at {}°",
                        dof.name,
                        value.to_degrees()
                    );
                }
            }
        }
    }

    #[test]
    fn angle_errors_skip_what_a_frame_leaves_undetermined() {
        let model = BodyModel::standard();
        let truth = vec![model.rest_pose(); 2];
        let mut fitted = truth.clone();
        let knee = model.dof_index("LeftLeg.flex").expect("knee");
        let wrist = model.dof_index("LeftHand.flex").expect("hand");
        fitted[0][knee] = 2_f64.to_radians();
        fitted[1][wrist] = 30_f64.to_radians();
        let errors = AngleErrors::between(&model, &truth, &fitted, &[vec![], vec![wrist]]);
        let rotations = model
            .dofs
            .iter()
            .filter(|d| matches!(d.kind, DofKind::Rotation(_)))
            .count();
        assert_eq!(errors.compared, 2 * rotations - 1);
        assert_eq!(errors.dofs, rotations);
        assert!((errors.max_deg - 2.0).abs() < 1e-9);
        let rms = (4.0 / (2 * rotations - 1) as f64).sqrt();
        assert!((errors.rms_deg - rms).abs() < 1e-9);
    }
}
