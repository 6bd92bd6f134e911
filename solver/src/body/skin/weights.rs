//! Skinning weights: per vertex the bones' influences, from the distance
//! to each bone smoothed over the mesh, mixed by limb share and cut to the
//! strongest few.

use nalgebra::Point3;

use crate::body::metaballs::MetaballBody;
use crate::body::{INFLUENCES, Kinematics};

/// The most Laplacian passes the weights get (a blend far wider than the
/// mesh's edges).
pub(super) const MAX_SMOOTHING_PASSES: usize = 2000;

/// Skin weights from the joints' densities at each vertex in the bind
/// pose, smoothed over the mesh's edges, the four largest kept.
pub(super) fn skin_weights(
    body: &MetaballBody,
    kinematics: &Kinematics,
    positions: &[Point3<f64>],
    triangles: &[[u32; 3]],
    (blend_m, limb_blend_m): (f64, f64),
    limb_joints: &[bool],
) -> Vec<[(u16, f32); INFLUENCES]> {
    // Vertex-major rows of one weight per joint: each vertex's densities,
    // normalised.
    let joints = kinematics.world_from_joint.len();
    let mut current: Vec<f64> = positions
        .iter()
        .flat_map(|x| {
            let densities = body.joint_densities(kinematics, x);
            let total: f64 = densities.iter().sum();
            densities
                .into_iter()
                .map(move |d| if total > 0.0 { d / total } else { d })
        })
        .collect();
    let neighbours = crate::body::mesh::vertex_neighbours(positions.len(), triangles);
    let (edge_sum, edge_count) = neighbours
        .iter()
        .enumerate()
        .flat_map(|(v, list)| list.iter().map(move |&n| (v, n)))
        .fold((0.0, 0_usize), |(sum, count), (v, n)| {
            (sum + (positions[v] - positions[n]).norm(), count + 1)
        });
    let mean_edge_m = edge_sum / edge_count.max(1) as f64;
    #[allow(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "a small positive count, capped"
    )]
    let passes_for = |blend_m: f64| {
        if mean_edge_m > 0.0 {
            ((blend_m / mean_edge_m).powi(2).ceil() as usize).min(MAX_SMOOTHING_PASSES)
        } else {
            0
        }
    };
    let (trunk_passes, limb_passes) = (passes_for(blend_m), passes_for(limb_blend_m));
    // Jacobi passes, into a second buffer and back; the weights after the
    // fewer passes kept for the mix.
    let mut next = vec![0.0; current.len()];
    let mut fewer = None;
    for pass in 0..trunk_passes.max(limb_passes) {
        if pass == trunk_passes.min(limb_passes) {
            fewer = Some(current.clone());
        }
        for (v, list) in neighbours.iter().enumerate() {
            let row = &mut next[v * joints..(v + 1) * joints];
            row.copy_from_slice(&current[v * joints..(v + 1) * joints]);
            for &n in list {
                for (m, w) in row.iter_mut().zip(&current[n * joints..(n + 1) * joints]) {
                    *m += w;
                }
            }
            let count = 1.0 + list.len() as f64;
            for m in row.iter_mut() {
                *m /= count;
            }
        }
        std::mem::swap(&mut current, &mut next);
    }
    if let Some(fewer) = fewer {
        // `current` holds the wider blend.
        current = if trunk_passes < limb_passes {
            mix_by_limb_share(&fewer, &current, &fewer, joints, limb_joints)
        } else {
            mix_by_limb_share(&current, &fewer, &fewer, joints, limb_joints)
        };
    }
    current
        .chunks_exact(joints.max(1))
        .map(strongest_influences)
        .collect()
}

/// Per vertex (rows of `joints` weights), the trunk's blend and the
/// limbs' mixed in the share `s` of its limb weight in `share_from`:
/// `(1 − s) trunk + s limb`. The share comes from the narrower blend, so
/// that it changes as sharply as the body's parts do where trunk meets
/// limb.
pub(super) fn mix_by_limb_share(
    trunk: &[f64],
    limb: &[f64],
    share_from: &[f64],
    joints: usize,
    limb_joints: &[bool],
) -> Vec<f64> {
    share_from
        .chunks_exact(joints.max(1))
        .zip(trunk.chunks_exact(joints.max(1)))
        .zip(limb.chunks_exact(joints.max(1)))
        .flat_map(|((share_row, trunk_row), limb_row)| {
            let share: f64 = share_row
                .iter()
                .zip(limb_joints)
                .filter(|&(_, &is_limb)| is_limb)
                .map(|(w, _)| w)
                .sum();
            trunk_row
                .iter()
                .zip(limb_row)
                .map(move |(t, l)| (1.0 - share) * t + share * l)
        })
        .collect()
}

/// A vertex's four largest joint weights, renormalised; an unused slot
/// names joint 0 (as glTF asks).
pub(super) fn strongest_influences(w: &[f64]) -> [(u16, f32); INFLUENCES] {
    let mut order: Vec<usize> = (0..w.len()).collect();
    order.sort_by(|&a, &b| w[b].total_cmp(&w[a]));
    let kept = &order[..INFLUENCES.min(order.len())];
    let total: f64 = kept.iter().map(|&j| w[j]).sum();
    let mut out = [(0_u16, 0.0_f32); INFLUENCES];
    for (slot, &j) in out.iter_mut().zip(kept) {
        let weight = if total > 0.0 { w[j] / total } else { 0.0 };
        #[allow(clippy::cast_possible_truncation, reason = "a weight in [0, 1]")]
        let weight = weight as f32;
        let joint = if weight > 0.0 {
            u16::try_from(j).unwrap_or(0)
        } else {
            0
        };
        *slot = (joint, weight);
    }
    out
}

/// Whether a joint of the standard skeleton carries a limb (thigh, shank,
/// foot, upper arm, forearm, hand) rather than the trunk, neck or head.
pub(super) fn is_limb_joint(name: &str) -> bool {
    ["UpLeg", "Leg", "Foot", "Arm", "ForeArm", "Hand"]
        .iter()
        .any(|part| name.ends_with(part))
}
