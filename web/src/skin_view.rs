//! The complete animation model's skin in the 3-D view: the worker builds it
//! on the fitted body (`solver::body::skin`) and sends it once with the joint
//! frames of every frame; the page poses it per shown frame by linear blend
//! skinning, `x = Σ_j w_j T_j(frame) T_j(bind)⁻¹ x_bind`, then presses the
//! knees' and elbows' creases and the upper arms against the trunk as the
//! solver does ([`solver::body::contact`]), adds the frame's untangling of
//! the shoulders and hips that the worker computed
//! ([`solver::body::untangle::FrameOffsets`]), and shades it with normals
//! recomputed from the posed triangles.

use glam::{Affine3A, Quat, Vec3};
use nalgebra::Point3;
use solver::body::contact::{ContactArrays, HingeContact, SideArrays, SideContact};
use solver::body::untangle::FrameOffsets;
use wasm_bindgen::{JsCast, JsValue};

/// How far the contact and the untangling must move a vertex to count it as
/// pressed, metres.
const PRESSED_M: f64 = 1e-4;

/// A posed skin vertex as the scene's mesh pipeline reads it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MeshVertex {
    /// World position, metres.
    pub position_in_world: [f32; 3],
    /// Unit outward normal.
    pub normal: [f32; 3],
}

/// The skin, bound to the skeleton, and the motion's joint frames.
pub struct SkinView {
    positions_bind: Vec<Vec3>,
    /// Triangle corners, counter-clockwise from outside.
    pub triangles: Vec<u32>,
    influences: Vec<[(usize, f32); 4]>,
    bind_inverse: Vec<Affine3A>,
    /// Per frame, per joint, its world frame.
    joint_frames: Vec<Vec<Affine3A>>,
    /// Each joint's parent, for the skeleton's lines.
    parents: Vec<Option<usize>>,
    /// The knees' and elbows' contacts.
    contacts: Vec<HingeContact>,
    /// The upper arms' contacts with the trunk.
    sides: Vec<SideContact>,
    /// Per frame, what the untangling moved.
    untangled: FrameOffsets,
}

/// `[tx, ty, tz, qi, qj, qk, qw]` as a rigid frame.
fn frame(v: &[f32]) -> Option<Affine3A> {
    let [tx, ty, tz, qi, qj, qk, qw] = *v else {
        return None;
    };
    Some(Affine3A::from_rotation_translation(
        Quat::from_xyzw(qi, qj, qk, qw).normalize(),
        Vec3::new(tx, ty, tz),
    ))
}

/// The typed array `name` of a worker's message payload `object`.
fn typed<T: JsCast>(object: &JsValue, name: &str) -> Option<T> {
    crate::worker_protocol::field(object, name).ok()
}

impl SkinView {
    /// From the payload of the worker's
    /// [`crate::worker_protocol::Reply::Skin`] (an object of typed arrays,
    /// see the worker's `post_skin`): `None` if its arrays are missing or do
    /// not agree.
    #[must_use]
    pub fn from_object(message: &JsValue) -> Option<Self> {
        let positions = typed::<js_sys::Float32Array>(message, "positions_bind")?.to_vec();
        let positions_bind: Vec<Vec3> = positions.chunks_exact(3).map(Vec3::from_slice).collect();
        let triangles = typed::<js_sys::Uint32Array>(message, "triangles")?.to_vec();
        let joints = typed::<js_sys::Uint16Array>(message, "joints")?.to_vec();
        let weights = typed::<js_sys::Float32Array>(message, "weights")?.to_vec();
        let influences: Vec<[(usize, f32); 4]> = joints
            .chunks_exact(4)
            .zip(weights.chunks_exact(4))
            .map(|(j, w)| [0, 1, 2, 3].map(|k| (usize::from(j[k]), w[k])))
            .collect();
        let bind = typed::<js_sys::Float32Array>(message, "world_from_joint_bind")?.to_vec();
        let bind_inverse: Vec<Affine3A> = bind
            .chunks_exact(7)
            .map(|f| frame(f).map(|f| f.inverse()))
            .collect::<Option<_>>()?;
        let joint_count = bind_inverse.len();
        let per_frame = typed::<js_sys::Float32Array>(message, "joint_frames")?.to_vec();
        if joint_count == 0 || per_frame.len() % (7 * joint_count) != 0 {
            return None;
        }
        let joint_frames: Vec<Vec<Affine3A>> = per_frame
            .chunks_exact(7 * joint_count)
            .map(|joints| joints.chunks_exact(7).map(frame).collect())
            .collect::<Option<_>>()?;
        let parents = typed::<js_sys::Int32Array>(message, "parents")?
            .to_vec()
            .into_iter()
            .map(|p| usize::try_from(p).ok())
            .collect();
        let contacts = ContactArrays {
            joints: typed::<js_sys::Uint16Array>(message, "contact_joints")?.to_vec(),
            counts: typed::<js_sys::Uint32Array>(message, "contact_counts")?.to_vec(),
            vertices: typed::<js_sys::Uint32Array>(message, "contact_vertices")?.to_vec(),
            limits_m: typed::<js_sys::Float32Array>(message, "contact_limits")?.to_vec(),
        }
        .contacts()?;
        let sides = SideArrays {
            metaball_counts: typed::<js_sys::Uint32Array>(message, "side_metaball_counts")?
                .to_vec(),
            metaball_joints: typed::<js_sys::Uint16Array>(message, "side_metaball_joints")?
                .to_vec(),
            metaballs: typed::<js_sys::Float32Array>(message, "side_metaballs")?.to_vec(),
            vertex_counts: typed::<js_sys::Uint32Array>(message, "side_vertex_counts")?.to_vec(),
            vertices: typed::<js_sys::Uint32Array>(message, "side_vertices")?.to_vec(),
            levels: typed::<js_sys::Float32Array>(message, "side_levels")?.to_vec(),
        }
        .sides()?;
        let untangled = FrameOffsets {
            counts: typed::<js_sys::Uint32Array>(message, "untangle_counts")?.to_vec(),
            vertices: typed::<js_sys::Uint32Array>(message, "untangle_vertices")?.to_vec(),
            offsets_m: typed::<js_sys::Float32Array>(message, "untangle_offsets")?.to_vec(),
        };
        let consistent = influences.len() == positions_bind.len()
            && contacts.iter().all(|c| {
                c.joints.iter().all(|&j| usize::from(j) < joint_count)
                    && c.vertices
                        .iter()
                        .all(|v| (v.index as usize) < positions_bind.len())
            })
            && sides.iter().all(|side| {
                side.trunk.metaballs.iter().all(|m| m.joint < joint_count)
                    && side
                        .vertices
                        .iter()
                        .all(|&(v, _)| (v as usize) < positions_bind.len())
            })
            && triangles
                .iter()
                .all(|&v| (v as usize) < positions_bind.len())
            && influences.iter().flatten().all(|&(j, _)| j < joint_count)
            && joint_frames.iter().all(|f| f.len() == joint_count)
            && untangled.counts.len() == joint_frames.len()
            && untangled
                .vertices
                .iter()
                .all(|&v| (v as usize) < positions_bind.len());
        consistent.then_some(Self {
            positions_bind,
            triangles,
            influences,
            bind_inverse,
            joint_frames,
            parents,
            contacts,
            sides,
            untangled,
        })
    }

    /// Triangles of the skin.
    #[must_use]
    pub fn triangle_count(&self) -> usize {
        self.triangles.len() / 3
    }

    /// Vertices of the skin.
    #[must_use]
    pub fn vertex_count(&self) -> usize {
        self.positions_bind.len()
    }

    /// Frames of the motion whose shoulders or hips the worker untangled.
    #[must_use]
    pub fn untangled_frames(&self) -> usize {
        self.untangled.counts.iter().filter(|&&c| c > 0).count()
    }

    /// The skin posed at `frame` (clamped to the motion), into `out`;
    /// returns how many vertices the contact and the untangling moved by
    /// more than a tenth of a millimetre.
    pub fn pose(&self, frame: usize, out: &mut Vec<MeshVertex>) -> usize {
        let frame = frame.min(self.joint_frames.len().saturating_sub(1));
        let Some(frames) = self.joint_frames.get(frame) else {
            return 0;
        };
        let moves: Vec<Affine3A> = frames
            .iter()
            .zip(&self.bind_inverse)
            .map(|(now, bind_inverse)| *now * *bind_inverse)
            .collect();
        out.clear();
        out.extend(
            self.positions_bind
                .iter()
                .zip(&self.influences)
                .map(|(x, w)| {
                    let mut p = Vec3::ZERO;
                    for &(joint, weight) in w {
                        if weight > 0.0 {
                            p += moves[joint].transform_point3(*x) * weight;
                        }
                    }
                    MeshVertex {
                        position_in_world: p.to_array(),
                        normal: [0.0; 3],
                    }
                }),
        );
        // Where the parts meet, pressed as the solver presses them.
        let world_from_joint: Vec<nalgebra::Isometry3<f64>> = frames
            .iter()
            .map(|f| {
                let (_, rotation, translation) = f.to_scale_rotation_translation();
                let [i, j, k, w] = rotation.as_dquat().to_array();
                nalgebra::Isometry3::from_parts(
                    nalgebra::Translation3::from(translation.as_dvec3().to_array()),
                    nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, i, j, k)),
                )
            })
            .collect();
        let mut positions: Vec<Point3<f64>> = out
            .iter()
            .map(|v| Point3::from(v.position_in_world.map(f64::from)))
            .collect();
        solver::body::contact::press(
            &self.contacts,
            &self.sides,
            &world_from_joint,
            &mut positions,
        );
        // Checked against the frames when the message arrived.
        self.untangled.apply(frame, &mut positions);
        let mut pressed = 0;
        for (vertex, x) in out.iter_mut().zip(&positions) {
            let skinned = Point3::from(vertex.position_in_world.map(f64::from));
            pressed += usize::from((x - skinned).norm() > PRESSED_M);
            vertex.position_in_world = [x.x as f32, x.y as f32, x.z as f32];
        }
        // Area-weighted normals of the posed triangles.
        let mut normals = vec![Vec3::ZERO; out.len()];
        for t in self.triangles.chunks_exact(3) {
            let [a, b, c] = [t[0], t[1], t[2]].map(|v| v as usize);
            let at = |v: usize| Vec3::from_array(out[v].position_in_world);
            let n = (at(b) - at(a)).cross(at(c) - at(a));
            for v in [a, b, c] {
                normals[v] += n;
            }
        }
        for (vertex, n) in out.iter_mut().zip(normals) {
            vertex.normal = n.normalize_or_zero().to_array();
        }
        pressed
    }

    /// The skeleton at `frame`: a line from each joint to its parent.
    #[must_use]
    pub fn skeleton(&self, frame: usize) -> Vec<([f32; 3], [f32; 3])> {
        let Some(frames) = self
            .joint_frames
            .get(frame.min(self.joint_frames.len().saturating_sub(1)))
        else {
            return Vec::new();
        };
        self.parents
            .iter()
            .enumerate()
            .filter_map(|(j, parent)| {
                let p = (*parent)?;
                Some((
                    Vec3::from(frames.get(j)?.translation).to_array(),
                    Vec3::from(frames.get(p)?.translation).to_array(),
                ))
            })
            .collect()
    }
}
