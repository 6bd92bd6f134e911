//! The complete animation model's skin in the 3-D view: the worker builds it
//! on the fitted body (`solver::body::skin`) and sends it once with the joint
//! frames of every frame; the page poses it per shown frame by linear blend
//! skinning, `x = Σ_j w_j T_j(frame) T_j(bind)⁻¹ x_bind`, and shades it with
//! normals recomputed from the posed triangles.

use glam::{Affine3A, Quat, Vec3};
use serde_json::Value;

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
}

fn frame(value: &Value) -> Option<Affine3A> {
    let v: Vec<f32> = value
        .as_array()?
        .iter()
        .map(|x| x.as_f64().map(|x| x as f32))
        .collect::<Option<_>>()?;
    let [tx, ty, tz, qi, qj, qk, qw] = v[..] else {
        return None;
    };
    Some(Affine3A::from_rotation_translation(
        Quat::from_xyzw(qi, qj, qk, qw).normalize(),
        Vec3::new(tx, ty, tz),
    ))
}

fn numbers(value: &Value) -> Option<Vec<f64>> {
    value.as_array()?.iter().map(Value::as_f64).collect()
}

impl SkinView {
    /// From the worker's `fitted` message: `None` if it has no skin (or
    /// the skin could not be built — its `error` is then logged).
    #[must_use]
    pub fn from_message(message: &Value) -> Option<Self> {
        let skin = message.get("skin")?;
        if let Some(error) = skin.get("error").and_then(Value::as_str) {
            web_sys::console::warn_1(&format!("bodycap: no skin to show: {error}").into());
            return None;
        }
        let positions: Vec<f64> = numbers(skin.get("positions_bind")?)?;
        let positions_bind: Vec<Vec3> = positions
            .chunks_exact(3)
            .map(|p| Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect();
        let triangles: Vec<u32> = numbers(skin.get("triangles")?)?
            .iter()
            .map(|&v| v as u32)
            .collect();
        let joints = numbers(skin.get("joints")?)?;
        let weights = numbers(skin.get("weights")?)?;
        let influences: Vec<[(usize, f32); 4]> = joints
            .chunks_exact(4)
            .zip(weights.chunks_exact(4))
            .map(|(j, w)| [0, 1, 2, 3].map(|k| (j[k] as usize, w[k] as f32)))
            .collect();
        let bind_inverse: Vec<Affine3A> = skin
            .get("world_from_joint_bind")?
            .as_array()?
            .iter()
            .map(|f| frame(f).map(|f| f.inverse()))
            .collect::<Option<_>>()?;
        let joint_frames: Vec<Vec<Affine3A>> = message
            .get("joint_frames")?
            .as_array()?
            .iter()
            .map(|joints| joints.as_array()?.iter().map(frame).collect())
            .collect::<Option<_>>()?;
        let parents = skin
            .get("parents")?
            .as_array()?
            .iter()
            .map(|p| p.as_u64().map(|p| p as usize))
            .collect();
        let joint_count = bind_inverse.len();
        let consistent = influences.len() == positions_bind.len()
            && triangles
                .iter()
                .all(|&v| (v as usize) < positions_bind.len())
            && influences.iter().flatten().all(|&(j, _)| j < joint_count)
            && joint_frames.iter().all(|f| f.len() == joint_count);
        consistent.then_some(Self {
            positions_bind,
            triangles,
            influences,
            bind_inverse,
            joint_frames,
            parents,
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

    /// The skin posed at `frame` (clamped to the motion), into `out`.
    pub fn pose(&self, frame: usize, out: &mut Vec<MeshVertex>) {
        let Some(frames) = self
            .joint_frames
            .get(frame.min(self.joint_frames.len().saturating_sub(1)))
        else {
            return;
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
