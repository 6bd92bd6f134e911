//! Animation export: the fitted skeleton and its motion as BVH.
//!
//! BVH joints have no rest rotation: each joint's channels rotate a frame
//! that is aligned with the world in the rest pose. For a joint `J` of
//! [`BodyModel`] with cumulative rest rotation `C_J` (root to `J`) and DOF
//! rotation `R_J`, that frame's local rotation is `L_J = C_J R_J C_Jᵀ`, and
//! its offset is the joint's offset turned into world orientation,
//! `C_parent · offset`. The file is written in BVH's usual `y`-up frame
//! (`x_bvh = x`, `y_bvh = z`, `z_bvh = −y`), in centimetres, with the
//! channel order `Zrotation Xrotation Yrotation` that Blender and
//! `MotionBuilder` read, and one `End Site` per bone tip. [`crate::bvh`]
//! reads it back (with `metres_per_unit = 0.01`) to the same joint
//! positions.

use std::fmt::Write as _;

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::body::{BodyModel, DofKind, PoseLengthError};

/// Metres per BVH unit written (centimetres).
pub const BVH_METRES_PER_UNIT: f64 = 0.01;

/// From this crate's world (`z` up) to BVH's (`y` up).
fn bvh_from_world() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0)
}

/// Per joint, the rotation of its DOFs alone (`R_J`, in the joint's frame).
fn dof_rotation(model: &BodyModel, joint: usize, pose: &[f64]) -> Matrix3<f64> {
    model.joints[joint]
        .dofs
        .iter()
        .filter_map(|&k| match model.dofs[k].kind {
            DofKind::Rotation(axis) => Some(
                Rotation3::from_axis_angle(
                    &nalgebra::Unit::new_unchecked(axis.unit()),
                    pose.get(k).copied().unwrap_or(0.0),
                )
                .into_inner(),
            ),
            DofKind::Translation(_) => None,
        })
        .fold(Matrix3::identity(), |r, step| r * step)
}

/// `Z X Y` Euler angles (degrees) of `r = R_z(a) R_x(b) R_y(c)`.
pub(crate) fn euler_zxy_deg(r: &Matrix3<f64>) -> [f64; 3] {
    // r = Rz(a) Rx(b) Ry(c): r[2][1] = sin b; r[0][1] = −sin a cos b;
    // r[1][1] = cos a cos b; r[2][0] = −cos b sin c; r[2][2] = cos b cos c.
    let b = r[(2, 1)].clamp(-1.0, 1.0).asin();
    let a = (-r[(0, 1)]).atan2(r[(1, 1)]);
    let c = (-r[(2, 0)]).atan2(r[(2, 2)]);
    [a.to_degrees(), b.to_degrees(), c.to_degrees()]
}

/// Every pose of `poses` (and `shape`, when given) of `model`'s length.
fn check_lengths(
    model: &BodyModel,
    shape: Option<&[f64]>,
    poses: &[Vec<f64>],
) -> Result<(), PoseLengthError> {
    let shape = shape.unwrap_or(&model.standard_shape);
    model.check_lengths(shape, &model.rest_pose())?;
    poses
        .iter()
        .try_for_each(|pose| model.check_lengths(shape, pose))
}

/// Writes the model with shape `shape` and the poses of `frames` as BVH,
/// `frame_time_s` apart.
///
/// # Errors
/// A shape or a pose of another length than the model's.
pub fn to_bvh(
    model: &BodyModel,
    shape: &[f64],
    frames: &[Vec<f64>],
    frame_time_s: f64,
) -> Result<String, PoseLengthError> {
    check_lengths(model, Some(shape), frames)?;
    // Cumulative rest rotations, root to joint.
    let mut cumulative: Vec<Matrix3<f64>> = Vec::with_capacity(model.joints.len());
    for joint in &model.joints {
        let parent = joint
            .parent
            .map_or_else(Matrix3::identity, |p| cumulative[p]);
        cumulative.push(parent * joint.rest_rotation.matrix());
    }
    let mut writer = BvhWriter {
        model,
        shape,
        cumulative,
        bvh_from_world: bvh_from_world(),
        text: String::from("HIERARCHY\n"),
        order: Vec::with_capacity(model.joints.len()),
    };
    for root in (0..model.joints.len()).filter(|&j| model.joints[j].parent.is_none()) {
        writer.joint(root, 0);
    }
    let _ = writeln!(
        writer.text,
        "MOTION\nFrames: {}\nFrame Time: {frame_time_s:.6}",
        frames.len()
    );
    for pose in frames {
        writer.frame(pose);
    }
    Ok(writer.text)
}

/// The file being written, with the joints in the order of their channels.
struct BvhWriter<'a> {
    model: &'a BodyModel,
    shape: &'a [f64],
    cumulative: Vec<Matrix3<f64>>,
    bvh_from_world: Matrix3<f64>,
    text: String,
    order: Vec<usize>,
}

impl BvhWriter<'_> {
    fn value(&self, q: usize) -> f64 {
        self.shape.get(q).copied().unwrap_or(0.0)
    }

    /// Joint `index` and its children, depth first.
    fn joint(&mut self, index: usize, depth: usize) {
        let model = self.model;
        let joint = &model.joints[index];
        let indent = "  ".repeat(depth);
        let parent_rotation = joint
            .parent
            .map_or_else(Matrix3::identity, |p| self.cumulative[p]);
        let offset: Vector3<f64> = joint.offset.iter().map(|(q, v)| v * self.value(*q)).sum();
        let offset = self.bvh_from_world * (parent_rotation * offset) / BVH_METRES_PER_UNIT;
        let keyword = if joint.parent.is_none() {
            "ROOT"
        } else {
            "JOINT"
        };
        let _ = writeln!(self.text, "{indent}{keyword} {}\n{indent}{{", joint.name);
        let _ = writeln!(
            self.text,
            "{indent}  OFFSET {:.6} {:.6} {:.6}",
            offset.x, offset.y, offset.z
        );
        let channels = if joint.parent.is_none() {
            "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
        } else {
            "3 Zrotation Xrotation Yrotation"
        };
        let _ = writeln!(self.text, "{indent}  CHANNELS {channels}");
        self.order.push(index);
        let children: Vec<usize> = model.children(index).collect();
        if children.is_empty() {
            let tip = self.bvh_from_world
                * (self.cumulative[index] * Vector3::z() * self.value(joint.length))
                / BVH_METRES_PER_UNIT;
            let _ = writeln!(
                self.text,
                "{indent}  End Site\n{indent}  {{\n{indent}    OFFSET {:.6} {:.6} {:.6}\n{indent}  }}",
                tip.x, tip.y, tip.z
            );
        }
        for child in children {
            self.joint(child, depth + 1);
        }
        let _ = writeln!(self.text, "{indent}}}");
    }

    /// One frame's channel values.
    fn frame(&mut self, pose: &[f64]) {
        let model = self.model;
        let m = self.bvh_from_world;
        let mut line = String::new();
        for &index in &self.order {
            let joint = &model.joints[index];
            if joint.parent.is_none() {
                let mut translation = Vector3::zeros();
                for &k in &joint.dofs {
                    if let DofKind::Translation(axis) = model.dofs[k].kind {
                        translation += axis.unit() * pose.get(k).copied().unwrap_or(0.0);
                    }
                }
                let t = m * translation / BVH_METRES_PER_UNIT;
                let _ = write!(line, "{:.6} {:.6} {:.6} ", t.x, t.y, t.z);
            }
            let c = self.cumulative[index];
            let local = c * dof_rotation(model, index, pose) * c.transpose();
            let [a, b, angle_c] = euler_zxy_deg(&(m * local * m.transpose()));
            let _ = write!(line, "{a:.6} {b:.6} {angle_c:.6} ");
        }
        let _ = writeln!(self.text, "{}", line.trim_end());
    }
}

/// A DOF's value as the angle files give it: rotations in degrees,
/// translations in metres; and that unit.
fn shown(dof: &crate::body::Dof, value: f64) -> (f64, &'static str) {
    match dof.kind {
        DofKind::Rotation(_) => (value.to_degrees(), "deg"),
        DofKind::Translation(_) => (value, "m"),
    }
}

/// Joint angles as CSV: `frame,time_s,<DOF>…`, a row per frame; degrees,
/// translations in metres.
///
/// # Errors
/// A pose of another length than the model's.
pub fn angles_csv(
    model: &BodyModel,
    poses: &[Vec<f64>],
    frame_time_s: f64,
) -> Result<String, PoseLengthError> {
    check_lengths(model, None, poses)?;
    let mut text = String::from("frame,time_s");
    for dof in &model.dofs {
        let _ = write!(text, ",{}", dof.name);
    }
    text.push('\n');
    for (index, pose) in poses.iter().enumerate() {
        let _ = write!(text, "{index},{:.6}", index as f64 * frame_time_s);
        for (dof, value) in model.dofs.iter().zip(pose) {
            let _ = write!(text, ",{:.4}", shown(dof, *value).0);
        }
        text.push('\n');
    }
    Ok(text)
}

/// Joint angles as JSON: `{"format": "bodycap-joint-angles", "version": 1,
/// "frame_time_s": …, "dofs": [{"name": "LeftLeg.flex", "unit": "deg"}, …],
/// "frames": [[…], …]}`; degrees, translations in metres.
///
/// # Errors
/// A pose of another length than the model's.
pub fn angles_json(
    model: &BodyModel,
    poses: &[Vec<f64>],
    frame_time_s: f64,
) -> Result<String, PoseLengthError> {
    check_lengths(model, None, poses)?;
    let dofs: Vec<serde_json::Value> = model
        .dofs
        .iter()
        .map(|dof| serde_json::json!({"name": dof.name, "unit": shown(dof, 0.0).1}))
        .collect();
    let frames: Vec<Vec<f64>> = poses
        .iter()
        .map(|pose| {
            model
                .dofs
                .iter()
                .zip(pose)
                .map(|(dof, v)| shown(dof, *v).0)
                .collect()
        })
        .collect();
    Ok(serde_json::json!({
        "format": "bodycap-joint-angles",
        "version": 1,
        "frame_time_s": frame_time_s,
        "dofs": dofs,
        "frames": frames,
    })
    .to_string())
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::bvh::Motion;

    #[test]
    fn zxy_euler_angles_rebuild_the_rotation() {
        let r = (Rotation3::from_axis_angle(&Vector3::z_axis(), 0.7)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), -0.4)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), 1.1))
        .into_inner();
        let [a, b, c] = euler_zxy_deg(&r);
        assert!((a - 0.7_f64.to_degrees()).abs() < 1e-9);
        assert!((b + 0.4_f64.to_degrees()).abs() < 1e-9);
        assert!((c - 1.1_f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn the_bvh_plays_back_to_the_same_joint_positions() {
        let model = BodyModel::standard();
        let shape: Vec<f64> = model
            .standard_shape
            .iter()
            .enumerate()
            .map(|(k, v)| v * (1.0 + 0.01 * (k % 5) as f64))
            .collect();
        let frames: Vec<Vec<f64>> = (0..4)
            .map(|f| {
                model
                    .dofs
                    .iter()
                    .enumerate()
                    .map(|(k, dof)| {
                        let t = (k as f64 * 0.9 + f64::from(f)).sin();
                        match dof.kind {
                            DofKind::Translation(_) => {
                                0.2 * t + if dof.name == "Hips.z" { 0.95 } else { 0.0 }
                            }
                            DofKind::Rotation(_) => {
                                let (low, high) = dof.limits;
                                (0.5 * t).clamp(low, high)
                            }
                        }
                    })
                    .collect()
            })
            .collect();
        let text = to_bvh(&model, &shape, &frames, 1.0 / 25.0).unwrap();
        let motion = Motion::parse(&text, BVH_METRES_PER_UNIT).expect("our BVH parses");
        assert_eq!(motion.frames.len(), 4);
        assert!((motion.frame_time_s - 0.04).abs() < 1e-9);
        for (f, pose) in frames.iter().enumerate() {
            let ours = model.joint_positions(&shape, pose).unwrap();
            let played = motion.joint_positions(f);
            for (index, joint) in model.joints.iter().enumerate() {
                let bvh_index = motion
                    .joints
                    .iter()
                    .position(|j| j.name == joint.name)
                    .expect("joint in the file");
                let error = (played[bvh_index] - ours[index]).norm();
                assert!(error < 1e-4, "frame {f} {}: {error} m", joint.name);
            }
        }
    }
}
