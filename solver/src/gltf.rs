//! The animated virtual human as glTF 2.0 binary (`.glb`): the skin mesh,
//! the skeleton as a node hierarchy, the skin binding and the recovered
//! motion as one animation.
//!
//! ## Layout
//!
//! - Node 0, `Body`, turns this crate's world (`z` up) into glTF's (`y`
//!   up): a rotation of −90° about `x`, `C`. The joints hang below it, named
//!   as in the BVH export ([`crate::export::to_bvh`]), each with its local
//!   transform in the bind pose ([`crate::body::skin::bind_pose`]).
//! - The mesh node `Skin` sits at the scene's root without a transform, as
//!   the specification asks of skinned meshes; its vertices are in glTF's
//!   frame, `C x`. Joint `j`'s inverse bind matrix is `(C W_j)⁻¹`, `W_j` its
//!   world frame in the bind pose, so that `C W_j(t) (C W_j)⁻¹ C x =
//!   C W_j(t) W_j⁻¹ x`: the skin posed as [`SkinMesh::pose_linear`] poses it.
//! - The knees' and elbows' contact ([`crate::body::contact`]) and the
//!   shoulders' and hips' untangling ([`crate::body::untangle`]), which
//!   skinning cannot carry, are one sparse morph target per frame that
//!   presses the skin, switched on at its frame by the animation's
//!   `weights` channel on `Skin` (target names in the mesh's
//!   `extras.targetNames`, as Blender reads them): with them the file plays
//!   the skin as [`SkinMesh::pose`] poses it at every frame.
//! - One animation, `motion`: per joint a rotation channel (its local
//!   rotation per frame), the root's translation, and the skin's morph
//!   weights, sampled linearly at the BVH's frame times.
//!
//! Attributes: `POSITION`, `NORMAL` (float), `JOINTS_0` (unsigned short),
//! `WEIGHTS_0` (float); triangles as unsigned int indices.

use nalgebra::{Isometry3, Matrix4, Point3, UnitQuaternion, Vector3};
use serde_json::{Value, json};
use thiserror::Error;

use crate::body::mesh::vertex_normals;
use crate::body::skin::SkinMesh;
use crate::body::untangle::FrameOffsets;
use crate::body::{BodyModel, Kinematics, PoseLengthError};

/// What can go wrong writing a glTF file.
#[derive(Debug, Error, PartialEq)]
pub enum GltfError {
    /// A shape or a pose of another length than the model's.
    #[error(transparent)]
    Lengths(#[from] PoseLengthError),
    /// No frames to animate.
    #[error("no poses to animate")]
    NoFrames,
    /// The frame time is not a positive number.
    #[error("the frame time {seconds} s is not positive")]
    FrameTime {
        /// The frame time given, seconds.
        seconds: f64,
    },
    /// The skin was built for another skeleton.
    #[error("the skin binds {skin} joints but the model has {model}")]
    JointCount {
        /// The skin's joints.
        skin: usize,
        /// The model's.
        model: usize,
    },
    /// The untangling given is of another motion.
    #[error("the untangling covers {untangled} frames but the motion has {poses}")]
    UntangledFrames {
        /// The untangling's frames.
        untangled: usize,
        /// The motion's.
        poses: usize,
    },
    /// The file would pass glTF's 4 GiB limit.
    #[error("the glTF buffer would be too large ({0} bytes)")]
    TooLarge(usize),
}

/// glTF component types and targets.
const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// The binary buffer and the views and accessors into it.
#[derive(Default)]
struct Buffer {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Buffer {
    /// Appends one accessor's data (4-byte aligned) and returns its index.
    fn push(
        &mut self,
        data: &[u8],
        (component, kind, count): (u32, &str, usize),
        target: Option<u32>,
        bounds: Option<(Vec<f32>, Vec<f32>)>,
    ) -> usize {
        while !self.bytes.len().is_multiple_of(4) {
            self.bytes.push(0);
        }
        let mut view = json!({
            "buffer": 0,
            "byteOffset": self.bytes.len(),
            "byteLength": data.len(),
        });
        if let Some(target) = target {
            view["target"] = json!(target);
        }
        self.bytes.extend_from_slice(data);
        self.views.push(view);
        let mut accessor = json!({
            "bufferView": self.views.len() - 1,
            "componentType": component,
            "count": count,
            "type": kind,
        });
        if let Some((min, max)) = bounds {
            accessor["min"] = json!(min);
            accessor["max"] = json!(max);
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    /// Appends a buffer view of `data` (4-byte aligned) and returns its index.
    fn view(&mut self, data: &[u8]) -> usize {
        while !self.bytes.len().is_multiple_of(4) {
            self.bytes.push(0);
        }
        self.views.push(json!({
            "buffer": 0,
            "byteOffset": self.bytes.len(),
            "byteLength": data.len(),
        }));
        self.bytes.extend_from_slice(data);
        self.views.len() - 1
    }

    /// A sparse float accessor of `count` elements of `width` components
    /// (`kind`), zero but at the increasing `indices`, which hold `values`
    /// (`width` each); with its bounds (as glTF requires of morph targets'
    /// positions).
    fn sparse_floats(
        &mut self,
        (kind, width, count): (&str, usize, usize),
        indices: &[u32],
        values: &[f32],
    ) -> usize {
        let (mut min, mut max) = (vec![0.0_f32; width], vec![0.0_f32; width]);
        for row in values.chunks_exact(width) {
            for (k, &v) in row.iter().enumerate() {
                min[k] = min[k].min(v);
                max[k] = max[k].max(v);
            }
        }
        let index_bytes: Vec<u8> = indices.iter().flat_map(|i| i.to_le_bytes()).collect();
        let value_bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let index_view = self.view(&index_bytes);
        let value_view = self.view(&value_bytes);
        self.accessors.push(json!({
            "componentType": FLOAT,
            "count": count,
            "type": kind,
            "min": min,
            "max": max,
            "sparse": {
                "count": indices.len(),
                "indices": { "bufferView": index_view, "componentType": UNSIGNED_INT },
                "values": { "bufferView": value_view },
            },
        }));
        self.accessors.len() - 1
    }

    fn floats(&mut self, values: &[f32], kind: &str, width: usize, target: Option<u32>) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.push(&bytes, (FLOAT, kind, values.len() / width), target, None)
    }

    /// [`Self::floats`] with each component's bounds, as glTF requires of
    /// positions and of animation times.
    fn bounded_floats(
        &mut self,
        values: &[f32],
        kind: &str,
        width: usize,
        target: Option<u32>,
    ) -> usize {
        let (mut min, mut max) = (vec![f32::INFINITY; width], vec![f32::NEG_INFINITY; width]);
        for row in values.chunks_exact(width) {
            for (k, &v) in row.iter().enumerate() {
                min[k] = min[k].min(v);
                max[k] = max[k].max(v);
            }
        }
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.push(
            &bytes,
            (FLOAT, kind, values.len() / width),
            target,
            Some((min, max)),
        )
    }
}

#[allow(clippy::cast_possible_truncation, reason = "glTF stores f32")]
fn f32s(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

#[allow(clippy::cast_possible_truncation, reason = "glTF stores f32")]
fn quaternion(q: &UnitQuaternion<f64>) -> [f32; 4] {
    [q.i as f32, q.j as f32, q.k as f32, q.w as f32]
}

/// `C`: this crate's world (`z` up) into glTF's (`y` up).
fn z_up_to_y_up() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2)
}

/// Each joint's frame relative to its parent's (the root's to the world).
fn local_frames(model: &BodyModel, kinematics: &Kinematics) -> Vec<Isometry3<f64>> {
    model
        .joints
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            let world = kinematics.world_from_joint[j];
            joint
                .parent
                .map_or(world, |p| kinematics.world_from_joint[p].inverse() * world)
        })
        .collect()
}

/// The skinned, animated body as a `.glb` file: each frame's skin as
/// [`SkinMesh::pose`] puts it (skinned, pressed, untangled).
///
/// # Errors
/// No poses, a frame time that is not positive, a skin of another model,
/// or a buffer past 4 GiB ([`GltfError`]).
pub fn to_glb(
    model: &BodyModel,
    shape: &[f64],
    skin: &SkinMesh,
    poses: &[Vec<f64>],
    frame_time_s: f64,
) -> Result<Vec<u8>, GltfError> {
    check(model, shape, skin, poses, frame_time_s)?;
    let untangled = skin.untangling_offsets(model, shape, poses)?;
    to_glb_untangled(model, shape, skin, poses, &untangled, frame_time_s)
}

/// What [`to_glb`] refuses before any work.
fn check(
    model: &BodyModel,
    shape: &[f64],
    skin: &SkinMesh,
    poses: &[Vec<f64>],
    frame_time_s: f64,
) -> Result<(), GltfError> {
    if poses.is_empty() {
        return Err(GltfError::NoFrames);
    }
    if !(frame_time_s > 0.0 && frame_time_s.is_finite()) {
        return Err(GltfError::FrameTime {
            seconds: frame_time_s,
        });
    }
    if skin.world_from_joint_bind.len() != model.joints.len() {
        return Err(GltfError::JointCount {
            skin: skin.world_from_joint_bind.len(),
            model: model.joints.len(),
        });
    }
    model.check_lengths(shape, &skin.bind_pose)?;
    for pose in poses {
        model.check_lengths(shape, pose)?;
    }
    Ok(())
}

/// [`to_glb`] with the motion's untangling already done (what the app's
/// worker sends the page, [`SkinMesh::untangling_offsets`]), which costs more
/// than the rest of the file.
///
/// # Errors
/// As [`to_glb`], and an untangling of another number of frames than
/// `poses` ([`GltfError::UntangledFrames`]).
pub fn to_glb_untangled(
    model: &BodyModel,
    shape: &[f64],
    skin: &SkinMesh,
    poses: &[Vec<f64>],
    untangled: &FrameOffsets,
    frame_time_s: f64,
) -> Result<Vec<u8>, GltfError> {
    check(model, shape, skin, poses, frame_time_s)?;
    if untangled.counts.len() != poses.len() {
        return Err(GltfError::UntangledFrames {
            untangled: untangled.counts.len(),
            poses: poses.len(),
        });
    }
    let convert = Isometry3::from_parts(nalgebra::Translation3::identity(), z_up_to_y_up());
    let mut buffer = Buffer::default();
    let mesh = mesh_accessors(&mut buffer, skin, &convert);
    // Inverse bind matrices, column-major.
    let inverse_binds: Vec<f32> = skin
        .world_from_joint_bind
        .iter()
        .flat_map(|w| {
            let m: Matrix4<f64> = (convert * w).inverse().to_homogeneous();
            #[allow(clippy::cast_possible_truncation, reason = "glTF stores f32")]
            m.as_slice().iter().map(|&v| v as f32).collect::<Vec<_>>()
        })
        .collect();
    let inverse_bind_accessor = buffer.floats(&inverse_binds, "MAT4", 16, None);
    let bind_locals = local_frames(model, &model.forward(shape, &skin.bind_pose)?);
    let contact = contact_targets(&mut buffer, model, shape, skin, poses, untangled, &convert)?;
    let mut animation = animation(&mut buffer, model, shape, poses, frame_time_s)?;
    if !contact.is_empty() {
        // Per frame one weight per target, 1 for the frame's own target and
        // 0 for the others: sparse, so that the file grows with the frames,
        // not with their square.
        let ones: Vec<u32> = contact
            .iter()
            .enumerate()
            .filter_map(|(t, &(frame, _))| u32::try_from(frame * contact.len() + t).ok())
            .collect();
        animation.weights = Some(buffer.sparse_floats(
            ("SCALAR", 1, poses.len() * contact.len()),
            &ones,
            &vec![1.0; ones.len()],
        ));
    }
    // Nodes: 0 Body, 1.. the joints, then the skin's mesh node.
    let joint_node = |j: usize| j + 1;
    let mut nodes = vec![json!({
        "name": "Body",
        "rotation": quaternion(&z_up_to_y_up()),
        "children": model.joints.iter().enumerate()
            .filter(|(_, joint)| joint.parent.is_none())
            .map(|(j, _)| joint_node(j)).collect::<Vec<_>>(),
    })];
    for (j, joint) in model.joints.iter().enumerate() {
        let local = &bind_locals[j];
        let children: Vec<usize> = model.children(j).map(joint_node).collect();
        let mut node = json!({
            "name": joint.name,
            "translation": f32s(&local.translation.vector),
            "rotation": quaternion(&local.rotation),
        });
        if !children.is_empty() {
            node["children"] = json!(children);
        }
        nodes.push(node);
    }
    let skin_node = nodes.len();
    nodes.push(json!({ "name": "Skin", "mesh": 0, "skin": 0 }));
    let skin_mesh = skin_mesh(&mesh, &contact);
    let document = json!({
        "asset": { "version": "2.0", "generator": "bodycap" },
        "scene": 0,
        "scenes": [{ "name": "bodycap", "nodes": [0, skin_node] }],
        "nodes": nodes,
        "meshes": [skin_mesh],
        "skins": [{
            "name": "skeleton",
            "inverseBindMatrices": inverse_bind_accessor,
            "skeleton": 0,
            "joints": (0..model.joints.len()).map(joint_node).collect::<Vec<_>>(),
        }],
        "animations": [animation.with_nodes(&joint_node, skin_node)],
        "buffers": [{ "byteLength": buffer.bytes.len() }],
        "bufferViews": buffer.views,
        "accessors": buffer.accessors,
    });
    glb(&document.to_string(), &buffer.bytes)
}

/// The skin's mesh: one primitive, and the per-frame morph targets (the
/// contact and the untangling) with their names, `contact {frame}`.
fn skin_mesh(mesh: &MeshAccessors, contact: &[(usize, usize)]) -> Value {
    let mut primitive = json!({
        "attributes": {
            "POSITION": mesh.positions,
            "NORMAL": mesh.normals,
            "JOINTS_0": mesh.joints,
            "WEIGHTS_0": mesh.weights,
        },
        "indices": mesh.indices,
        "mode": 4,
    });
    let mut skin_mesh = json!({ "name": "skin" });
    if !contact.is_empty() {
        primitive["targets"] = contact
            .iter()
            .map(|&(_, accessor)| json!({ "POSITION": accessor }))
            .collect();
        skin_mesh["weights"] = json!(vec![0.0; contact.len()]);
        skin_mesh["extras"] = json!({
            "targetNames": contact.iter().map(|(frame, _)| format!("contact {frame}")).collect::<Vec<_>>(),
        });
    }
    skin_mesh["primitives"] = json!([primitive]);
    skin_mesh
}

/// The mesh's accessors.
struct MeshAccessors {
    positions: usize,
    normals: usize,
    joints: usize,
    weights: usize,
    indices: usize,
}

fn mesh_accessors(buffer: &mut Buffer, skin: &SkinMesh, convert: &Isometry3<f64>) -> MeshAccessors {
    let positions: Vec<Point3<f64>> = skin.positions_bind.iter().map(|p| convert * p).collect();
    let normals = vertex_normals(&positions, &skin.triangles);
    let position_data: Vec<f32> = positions.iter().flat_map(|p| f32s(&p.coords)).collect();
    let positions_accessor = buffer.bounded_floats(&position_data, "VEC3", 3, Some(ARRAY_BUFFER));
    let normal_data: Vec<f32> = normals.iter().flat_map(f32s).collect();
    let normals_accessor = buffer.floats(&normal_data, "VEC3", 3, Some(ARRAY_BUFFER));
    let joint_bytes: Vec<u8> = skin
        .influences
        .iter()
        .flat_map(|w| w.iter().flat_map(|(j, _)| j.to_le_bytes()))
        .collect();
    let joints_accessor = buffer.push(
        &joint_bytes,
        (UNSIGNED_SHORT, "VEC4", skin.influences.len()),
        Some(ARRAY_BUFFER),
        None,
    );
    let weight_data: Vec<f32> = skin
        .influences
        .iter()
        .flat_map(|w| w.iter().map(|(_, weight)| *weight))
        .collect();
    let weights_accessor = buffer.floats(&weight_data, "VEC4", 4, Some(ARRAY_BUFFER));
    let index_bytes: Vec<u8> = skin
        .triangles
        .iter()
        .flat_map(|t| t.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    let indices_accessor = buffer.push(
        &index_bytes,
        (UNSIGNED_INT, "SCALAR", skin.triangles.len() * 3),
        Some(ELEMENT_ARRAY_BUFFER),
        None,
    );
    MeshAccessors {
        positions: positions_accessor,
        normals: normals_accessor,
        joints: joints_accessor,
        weights: weights_accessor,
        indices: indices_accessor,
    }
}

/// The animation's samplers, by joint: (joint, path, output accessor),
/// all on one time accessor.
/// and the skin's morph target weights, if it has targets.
struct Animation {
    input: usize,
    channels: Vec<(usize, &'static str, usize)>,
    weights: Option<usize>,
}

impl Animation {
    fn with_nodes(&self, node: &dyn Fn(usize) -> usize, skin_node: usize) -> Value {
        let outputs = self
            .channels
            .iter()
            .map(|&(_, _, output)| output)
            .chain(self.weights);
        let samplers: Vec<Value> = outputs
            .map(|output| {
                json!({ "input": self.input, "output": output, "interpolation": "LINEAR" })
            })
            .collect();
        let targets = self
            .channels
            .iter()
            .map(|&(joint, path, _)| (node(joint), path))
            .chain(self.weights.map(|_| (skin_node, "weights")));
        let channels: Vec<Value> = targets
            .enumerate()
            .map(|(k, (node, path))| {
                json!({ "sampler": k, "target": { "node": node, "path": path } })
            })
            .collect();
        json!({ "name": "motion", "samplers": samplers, "channels": channels })
    }
}

fn animation(
    buffer: &mut Buffer,
    model: &BodyModel,
    shape: &[f64],
    poses: &[Vec<f64>],
    frame_time_s: f64,
) -> Result<Animation, PoseLengthError> {
    #[allow(clippy::cast_possible_truncation, reason = "glTF stores f32 times")]
    let times: Vec<f32> = (0..poses.len())
        .map(|k| (k as f64 * frame_time_s) as f32)
        .collect();
    let input = buffer.bounded_floats(&times, "SCALAR", 1, None);
    let locals: Vec<Vec<Isometry3<f64>>> = poses
        .iter()
        .map(|pose| Ok(local_frames(model, &model.forward(shape, pose)?)))
        .collect::<Result<_, PoseLengthError>>()?;
    let mut channels = Vec::new();
    for (j, joint) in model.joints.iter().enumerate() {
        let mut rotations: Vec<f32> = Vec::with_capacity(4 * poses.len());
        let mut previous: Option<UnitQuaternion<f64>> = None;
        for frame in &locals {
            // The shorter way from one frame's quaternion to the next, so
            // that linear interpolation does not spin the long way round.
            let mut q = frame[j].rotation;
            if previous.is_some_and(|p| p.coords.dot(&q.coords) < 0.0) {
                q = UnitQuaternion::new_unchecked(-q.into_inner());
            }
            previous = Some(q);
            rotations.extend(quaternion(&q));
        }
        let output = buffer.floats(&rotations, "VEC4", 4, None);
        channels.push((j, "rotation", output));
        if joint.parent.is_none() {
            let translations: Vec<f32> = locals
                .iter()
                .flat_map(|frame| f32s(&frame[j].translation.vector))
                .collect();
            let output = buffer.floats(&translations, "VEC3", 3, None);
            channels.push((j, "translation", output));
        }
    }
    Ok(Animation {
        input,
        channels,
        weights: None,
    })
}

/// The least the contact and the untangling move a vertex for the file to
/// carry it, metres: a tenth of a millimetre, below what any view shows (the
/// contact's pressing starts from nothing as a hinge bends).
const MORPH_MIN_M: f64 = 1e-4;

/// The contact at the knees and elbows and the untangling at the shoulders
/// and hips, which glTF's linear blend skinning cannot do, as one sparse
/// morph target per frame that presses the skin (the animation's weights
/// switch each on at its frame): for a vertex
/// whose pressed position `p` differs from its skinned one `l`, the
/// displacement in the mesh's frame is `C M⁻¹ (p − l)`, `M = Σ_j w_j R_j`
/// the blend of its joints' rotations from the bind pose, since glTF skins
/// `C x + d` to `C (l + M C⁻¹ d)`. Returns (frame, accessor) per target.
fn contact_targets(
    buffer: &mut Buffer,
    model: &BodyModel,
    shape: &[f64],
    skin: &SkinMesh,
    poses: &[Vec<f64>],
    untangled: &FrameOffsets,
    convert: &Isometry3<f64>,
) -> Result<Vec<(usize, usize)>, PoseLengthError> {
    let mut targets = Vec::new();
    for (frame, pose) in poses.iter().enumerate() {
        let kinematics = model.forward(shape, pose)?;
        let skinned = skin.pose_linear(&kinematics);
        let mut pressed = skinned.clone();
        skin.press(&kinematics.world_from_joint, &mut pressed);
        untangled.apply(frame, &mut pressed);
        let turns: Vec<nalgebra::Matrix3<f64>> = kinematics
            .world_from_joint
            .iter()
            .zip(&skin.world_from_joint_bind)
            .map(|(now, bind)| {
                (now.rotation * bind.rotation.inverse())
                    .to_rotation_matrix()
                    .into_inner()
            })
            .collect();
        let (mut indices, mut values) = (Vec::new(), Vec::new());
        for (v, (p, l)) in pressed.iter().zip(&skinned).enumerate() {
            let moved = p - l;
            if moved.norm() < MORPH_MIN_M {
                continue;
            }
            let blend: nalgebra::Matrix3<f64> = skin.influences[v]
                .iter()
                .map(|&(j, w)| turns[usize::from(j)] * f64::from(w))
                .sum();
            let (Some(inverse), Ok(index)) = (blend.try_inverse(), u32::try_from(v)) else {
                continue;
            };
            indices.push(index);
            values.extend(f32s(&(convert.rotation * (inverse * moved))));
        }
        if !indices.is_empty() {
            let count = skin.positions_bind.len();
            targets.push((
                frame,
                buffer.sparse_floats(("VEC3", 3, count), &indices, &values),
            ));
        }
    }
    Ok(targets)
}

/// The GLB container: header, JSON chunk (space-padded), BIN chunk
/// (zero-padded).
fn glb(json_text: &str, bin: &[u8]) -> Result<Vec<u8>, GltfError> {
    let pad = |n: usize| (4 - n % 4) % 4;
    let json_length = json_text.len() + pad(json_text.len());
    let bin_length = bin.len() + pad(bin.len());
    let total = 12 + 8 + json_length + 8 + bin_length;
    let size = |n: usize| u32::try_from(n).map_err(|_| GltfError::TooLarge(total));
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2_u32.to_le_bytes());
    out.extend_from_slice(&size(total)?.to_le_bytes());
    out.extend_from_slice(&size(json_length)?.to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(json_text.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad(json_text.len())));
    out.extend_from_slice(&size(bin_length)?.to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(bin);
    out.extend(std::iter::repeat_n(0_u8, pad(bin.len())));
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::body::skin::standard_skin;

    /// Reads a GLB back: its JSON and binary chunk.
    fn read(glb: &[u8]) -> (Value, Vec<u8>) {
        let word = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().expect("4 bytes"));
        assert_eq!(&glb[0..4], b"glTF");
        assert_eq!(word(4), 2);
        assert_eq!(word(8) as usize, glb.len());
        let json_length = word(12) as usize;
        assert_eq!(&glb[16..20], b"JSON");
        let document: Value =
            serde_json::from_slice(&glb[20..20 + json_length]).expect("JSON chunk");
        let bin_at = 20 + json_length;
        let bin_length = word(bin_at) as usize;
        assert_eq!(&glb[bin_at + 4..bin_at + 8], b"BIN\0");
        (document, glb[bin_at + 8..bin_at + 8 + bin_length].to_vec())
    }

    fn view_bytes<'a>(document: &Value, bin: &'a [u8], view: &Value) -> &'a [u8] {
        let view = &document["bufferViews"][view.as_u64().expect("view") as usize];
        let offset = view["byteOffset"].as_u64().expect("offset") as usize;
        let length = view["byteLength"].as_u64().expect("length") as usize;
        &bin[offset..offset + length]
    }

    /// A float accessor's values, dense or sparse (zeros with the sparse
    /// values substituted).
    fn floats(document: &Value, bin: &[u8], accessor: usize) -> Vec<f32> {
        let a = &document["accessors"][accessor];
        let sparse = &a["sparse"];
        if !sparse.is_null() {
            let width = if a["type"] == "VEC3" { 3 } else { 1 };
            let count = a["count"].as_u64().expect("count") as usize;
            let mut values = vec![0.0; count * width];
            let indices = view_bytes(document, bin, &sparse["indices"]["bufferView"]);
            let substitutes = view_bytes(document, bin, &sparse["values"]["bufferView"]);
            for (i, row) in indices
                .chunks_exact(4)
                .zip(substitutes.chunks_exact(4 * width))
            {
                let i = u32::from_le_bytes(i.try_into().expect("4 bytes")) as usize;
                for (k, c) in row.chunks_exact(4).enumerate() {
                    values[width * i + k] = f32::from_le_bytes(c.try_into().expect("4 bytes"));
                }
            }
            return values;
        }
        let view = &document["bufferViews"][a["bufferView"].as_u64().expect("view") as usize];
        let offset = view["byteOffset"].as_u64().expect("offset") as usize;
        let length = view["byteLength"].as_u64().expect("length") as usize;
        bin[offset..offset + length]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect()
    }

    /// Joint matrices in glTF's world at `frame`, from the file's nodes and
    /// animation channels alone.
    fn global_matrices(
        document: &Value,
        bin: &[u8],
        model: &BodyModel,
        frame: usize,
    ) -> Vec<Matrix4<f64>> {
        let convert = Isometry3::from_parts(nalgebra::Translation3::identity(), z_up_to_y_up());
        let mut global: Vec<Matrix4<f64>> = Vec::new();
        let channels = document["animations"][0]["channels"]
            .as_array()
            .expect("channels");
        let samplers = document["animations"][0]["samplers"]
            .as_array()
            .expect("samplers");
        for (j, joint) in model.joints.iter().enumerate() {
            let node = &document["nodes"][j + 1];
            let mut t: Vec<f64> = node["translation"]
                .as_array()
                .expect("t")
                .iter()
                .map(|v| v.as_f64().expect("number"))
                .collect();
            let mut r = vec![0.0; 4];
            for (c, channel) in channels.iter().enumerate() {
                if channel["target"]["node"] != j + 1 {
                    continue;
                }
                let output = samplers[c]["output"].as_u64().expect("output") as usize;
                let values = floats(document, bin, output);
                match channel["target"]["path"].as_str() {
                    Some("rotation") => {
                        r = values[4 * frame..4 * frame + 4]
                            .iter()
                            .map(|&v| f64::from(v))
                            .collect();
                    }
                    Some("translation") => {
                        t = values[3 * frame..3 * frame + 3]
                            .iter()
                            .map(|&v| f64::from(v))
                            .collect();
                    }
                    _ => {}
                }
            }
            let local = Isometry3::from_parts(
                nalgebra::Translation3::new(t[0], t[1], t[2]),
                UnitQuaternion::new_normalize(nalgebra::Quaternion::new(r[3], r[0], r[1], r[2])),
            )
            .to_homogeneous();
            let parent = joint
                .parent
                .map_or_else(|| convert.to_homogeneous(), |p| global[p]);
            global.push(parent * local);
        }
        global
    }

    #[test]
    #[allow(clippy::too_many_lines, reason = "one file read back, step by step")]
    fn the_glb_animates_the_skin_as_the_skeleton_poses_it() {
        let (model, shape, _, skin) = standard_skin(1);
        let mut bent = skin.bind_pose.clone();
        bent[model.dof_index("LeftLeg.flex").expect("knee")] = 2.4;
        bent[model.dof_index("RightForeArm.flex").expect("elbow")] = -2.4;
        bent[model.dof_index("Hips.x").expect("x")] = 0.3;
        let poses = vec![model.rest_pose(), bent.clone(), bent.clone()];
        let glb = to_glb(&model, &shape, &skin, &poses, 0.04).expect("writes");
        let (document, bin) = read(&glb);
        // Joint nodes named as the model's joints; one animation of three
        // frames.
        let names: Vec<&str> = document["nodes"]
            .as_array()
            .expect("nodes")
            .iter()
            .filter_map(|n| n["name"].as_str())
            .collect();
        for joint in &model.joints {
            assert!(names.contains(&joint.name.as_str()), "{}", joint.name);
        }
        let input = document["animations"][0]["samplers"][0]["input"]
            .as_u64()
            .expect("input") as usize;
        assert_eq!(document["accessors"][input]["count"], 3);
        // glTF's skinning from the file's own data — the nodes' animated
        // rotations and the inverse bind matrices — poses a vertex where
        // SkinMesh::pose_linear does (in glTF's frame).
        let inverse_binds = floats(
            &document,
            &bin,
            document["skins"][0]["inverseBindMatrices"]
                .as_u64()
                .expect("ibm") as usize,
        );
        let frame = 1;
        let kinematics = model.forward(&shape, &bent).unwrap();
        let expected = skin.pose_linear(&kinematics);
        let convert = Isometry3::from_parts(nalgebra::Translation3::identity(), z_up_to_y_up());
        let global = global_matrices(&document, &bin, &model, frame);
        // Vertex `v` at `x` (the mesh's frame) skinned as the file says.
        let skinned_in_file = |v: usize, x: Vector3<f64>| {
            let mut posed = nalgebra::Vector4::zeros();
            for &(joint, weight) in &skin.influences[v] {
                let j = usize::from(joint);
                let ibm = Matrix4::from_iterator(
                    inverse_binds[16 * j..16 * j + 16]
                        .iter()
                        .map(|&v| f64::from(v)),
                );
                posed += global[j] * ibm * x.push(1.0) * f64::from(weight);
            }
            posed
        };
        for v in (0..skin.positions_bind.len()).step_by(97) {
            let posed = skinned_in_file(v, (convert * skin.positions_bind[v]).coords);
            let target = convert * expected[v];
            let error = (posed.xyz() - target.coords).norm();
            assert!(error < 1e-4, "vertex {v}: {error} m");
        }
        // The bent knee and elbow press their creases: frame 1's morph
        // target, switched on by the weights at frame 1 alone, moves the
        // skinned vertices to where SkinMesh::pose (with contact) puts them.
        let names = &document["meshes"][0]["extras"]["targetNames"];
        let targets = document["meshes"][0]["primitives"][0]["targets"]
            .as_array()
            .expect("morph targets");
        assert_eq!(names.as_array().map(Vec::len), Some(targets.len()));
        let k = names
            .as_array()
            .and_then(|n| n.iter().position(|n| n == "contact 1"))
            .expect("frame 1 has a target");
        let channels = document["animations"][0]["channels"]
            .as_array()
            .expect("channels");
        let c = channels
            .iter()
            .position(|c| c["target"]["path"] == "weights")
            .expect("weights channel");
        let output = document["animations"][0]["samplers"][c]["output"]
            .as_u64()
            .expect("output") as usize;
        let weights = floats(&document, &bin, output);
        let at_frame = &weights[targets.len() * frame..targets.len() * (frame + 1)];
        for (t, &w) in at_frame.iter().enumerate() {
            let on = if t == k { 1.0 } else { 0.0 };
            assert!((w - on).abs() < 1e-6, "target {t} at frame {frame}: {w}");
        }
        let target_accessor = targets[k]["POSITION"].as_u64().expect("POSITION") as usize;
        let sparse = &document["accessors"][target_accessor]["sparse"];
        let indices: Vec<usize> = view_bytes(&document, &bin, &sparse["indices"]["bufferView"])
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")) as usize)
            .collect();
        let values = floats(&document, &bin, target_accessor);
        let pressed = skin.pose(&kinematics);
        assert!(indices.len() > 20, "{} vertices pressed", indices.len());
        let mut worst_moved: f64 = 0.0;
        for &v in &indices {
            let d = Vector3::new(values[3 * v], values[3 * v + 1], values[3 * v + 2]).cast::<f64>();
            let posed = skinned_in_file(v, (convert * skin.positions_bind[v]).coords + d);
            let target = convert * pressed[v];
            let error = (posed.xyz() - target.coords).norm();
            assert!(error < 1e-4, "pressed vertex {v}: {error} m");
            worst_moved = worst_moved.max((pressed[v] - expected[v]).norm());
        }
        assert!(
            worst_moved > 1e-3,
            "the contact moved nothing ({worst_moved} m)"
        );
    }

    #[test]
    fn bad_input_is_refused() {
        let (model, shape, _, skin) = standard_skin(0);
        assert_eq!(
            to_glb(&model, &shape, &skin, &[], 0.04),
            Err(GltfError::NoFrames)
        );
        assert!(matches!(
            to_glb(&model, &shape, &skin, &[model.rest_pose()], 0.0),
            Err(GltfError::FrameTime { .. })
        ));
    }
}
