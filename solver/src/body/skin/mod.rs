//! The skin of the complete animation model (section 4.1 of the paper): the
//! metaballs' implicit surface sampled along cross-sections by ray casting,
//! the samples made the control points of B-spline patches, the patches
//! tessellated into one seamless mesh that the skeleton deforms.
//!
//! ## Cross-sections
//!
//! Each body part is a chain of cross-sections perpendicular to its axis in
//! the bind pose ([`bind_pose`]: arms lowered halfway, legs a little apart,
//! so that no limb touches another): the trunk, neck and head share one
//! vertical chain; each leg runs from the crotch through the knee and a
//! bent ankle to the toes; each arm from a hole in the trunk's side to the
//! fingertips; the head, hands and feet end in a cap of tilted rays and an
//! apex. A cross-section's samples are rays from its centre (inside the
//! skin, `F > T`) in the section's plane; each sample is the ray's first
//! crossing of `F = T` (marched, then bisected).
//!
//! ## Patches and their joins
//!
//! The samples of a part form a closed grid (rings × angles): the control
//! net of a periodic bicubic B-spline patch. The parts meet at the crotch
//! (the trunk's lowest ring split into two leg loops through a crotch
//! vertex), at the arm holes (the trunk's 2 × 2 faces around the shoulder
//! removed, their boundary the arm's first ring) and at the caps. The
//! patches are evaluated and tessellated by Catmull–Clark subdivision,
//! which *is* uniform bicubic B-spline refinement on a regular grid and
//! extends it to the extraordinary vertices where the parts meet: the skin
//! is one closed mesh by construction, with no seam to stitch.
//!
//! B-spline patches approximate their control points; so that the skin
//! passes through the samples, the control points are found by progressive
//! iterative approximation: `P ← P + (S − V(P))`, `V` the tessellated
//! position of each control vertex, `S` its sample. Subdivision is linear,
//! and the iteration converges to the interpolating net.
//!
//! ## Deformation
//!
//! Linear blend skinning: a vertex moves with the joints whose metaballs
//! give it density, `x = Σ_j w_j T_j(pose) T_j(bind)⁻¹ x_bind`, the weights
//! the joints' densities at the vertex in the bind pose, smoothed over the
//! mesh, the four largest kept (as glTF carries them). The skeleton alone
//! animates the skin. Skinning only follows the bones, so where a knee or an
//! elbow bends far, or an upper arm hangs against the chest, two parts'
//! skins would pass into each other; [`SkinMesh::pose`] then presses them
//! against each other ([`super::contact`]).

mod cage;
mod config;
mod refine;
mod subdivision;
mod weights;

use nalgebra::{Isometry3, Point3, Vector3};

pub use super::INFLUENCES;
use super::contact::{HingeContact, SideContact};
use super::metaballs::MetaballBody;
use super::untangle::{FrameOffsets, Untangle, Untangled};
use super::{BodyModel, Kinematics, PoseLengthError};
use cage::{Cage, arm, leg, trunk};
use config::CELL_M;
pub use config::{SkinConfig, SkinError};
pub use refine::{Deviation, FACE_TOLERANCE_M, SNAP_TOLERANCE_M, face_deviation};
use refine::{
    MAX_FAR_SHARE, MAX_REFINE_ROUNDS, deviation, far_faces, snap_without_crossings, split_edges,
};
use subdivision::tessellate;
use weights::{is_limb_joint, skin_weights};

/// The tessellated skin, bound to the skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct SkinMesh {
    /// The pose the skin was built in ([`bind_pose`]).
    pub bind_pose: Vec<f64>,
    /// Joint frames in the bind pose.
    pub world_from_joint_bind: Vec<Isometry3<f64>>,
    /// Vertex positions in the bind pose, world metres.
    pub positions_bind: Vec<Point3<f64>>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Per vertex, up to four joints and their weights (summing to 1).
    pub influences: Vec<[(u16, f32); INFLUENCES]>,
    /// The control net's samples on the implicit surface, bind pose.
    pub samples: Vec<Point3<f64>>,
    /// How far the tessellated B-spline surface lies from the implicit one
    /// (per vertex, along the field's gradient; capped at 8 cm).
    pub spline_deviation: Deviation,
    /// How far the skin's vertices lie from the implicit surface, after
    /// [`SkinConfig::snap_to_skin`].
    pub deviation: Deviation,
    /// The knees' and elbows' contact planes and the vertices they press
    /// ([`super::contact`]).
    pub contacts: Vec<HingeContact>,
    /// The upper arms' contacts with the trunk's sides.
    pub sides: Vec<SideContact>,
    /// The shoulders' and hips' bands, untangled after the contact
    /// ([`super::untangle`]).
    pub untangle: Untangle,
}

/// The bind pose: every DOF at zero but the arms lowered halfway from
/// horizontal (45° from the trunk) and the legs 15° apart each.
///
/// # Errors
/// A shape of another length than the model's.
pub fn bind_pose(model: &BodyModel, shape: &[f64]) -> Result<Vec<f64>, PoseLengthError> {
    let mut pose = model.rest_pose();
    for (joint, distal, angle) in [
        ("LeftArm", "LeftHand", 45.0_f64),
        ("RightArm", "RightHand", 45.0),
        ("LeftUpLeg", "LeftFoot", 15.0),
        ("RightUpLeg", "RightFoot", 15.0),
    ] {
        let (Some(dof), Some(end)) = (
            model.dof_index(&format!("{joint}.abduct")),
            model.joint_index(distal),
        ) else {
            continue;
        };
        // Outward is away from the body's midline, whichever sign that is.
        let rest_x = model.joint_positions(shape, &pose)?[end].x;
        pose[dof] = angle.to_radians();
        let turned_x = model.joint_positions(shape, &pose)?[end].x;
        if (turned_x - rest_x) * rest_x.signum() < 0.0 {
            pose[dof] = -pose[dof];
        }
    }
    Ok(pose)
}

impl SkinMesh {
    /// Builds the skin of `body` on the skeleton `model` of shape `shape`.
    ///
    /// # Errors
    /// A shape of another length than the model's, a joint of the standard
    /// skeleton missing, or a cross-section that does not start inside the
    /// skin ([`SkinError`]).
    pub fn build(
        model: &BodyModel,
        shape: &[f64],
        body: &MetaballBody,
        config: &SkinConfig,
    ) -> Result<Self, SkinError> {
        let bind = bind_pose(model, shape)?;
        let kinematics = model.forward(shape, &bind)?;
        let mut cage = Cage {
            model,
            body,
            kinematics: &kinematics,
            samples: Vec::new(),
            faces: Vec::new(),
        };
        let branches = trunk(&mut cage, shape)?;
        for (side, leg_loop) in [("Left", branches.left_leg), ("Right", branches.right_leg)] {
            leg(&mut cage, shape, side, leg_loop)?;
        }
        for (side, arm_loop) in [("Left", branches.left_arm), ("Right", branches.right_arm)] {
            arm(&mut cage, shape, side, arm_loop)?;
        }
        let Cage { samples, faces, .. } = cage;
        let (mut spline_positions, mut triangles) = tessellate(&samples, &faces, config);
        // How far the B-spline surface strays from the implicit one between
        // its samples; then its vertices onto the implicit surface where
        // that folds nothing, and the faces still far from it (over the
        // shoulders, across the armpits) split and snapped again.
        let spline_deviation = deviation(body, &kinematics, &spline_positions);
        let positions_bind = if config.snap_to_skin {
            let (mut snapped, mut snap) =
                snap_without_crossings(body, &kinematics, &spline_positions, &triangles, None);
            let rounds = if config.refine_far_faces {
                MAX_REFINE_ROUNDS
            } else {
                0
            };
            let mut first_new = 0;
            for _ in 0..rounds {
                let far = far_faces(body, &kinematics, &snapped, &triangles, first_new);
                // A few slivers and creases are split; a lumpy body with far
                // faces everywhere is left as the snap made it.
                if far.is_empty() || far.len() > triangles.len() / MAX_FAR_SHARE {
                    break;
                }
                first_new = spline_positions.len();
                triangles = split_edges(&mut spline_positions, &snapped, &triangles, &far);
                (snapped, snap) = snap_without_crossings(
                    body,
                    &kinematics,
                    &spline_positions,
                    &triangles,
                    Some(snap),
                );
            }
            snapped
        } else {
            spline_positions
        };
        let deviation = deviation(body, &kinematics, &positions_bind);
        let limb_joints: Vec<bool> = model
            .joints
            .iter()
            .map(|j| is_limb_joint(&j.name))
            .collect();
        let influences = skin_weights(
            body,
            &kinematics,
            &positions_bind,
            &triangles,
            (config.weight_blend_m, config.limb_weight_blend_m),
            &limb_joints,
        );
        let contacts = HingeContact::of_skin(model, &kinematics, &positions_bind, &influences);
        let sides = SideContact::of_skin(model, body, &kinematics, &positions_bind, &influences);
        let untangle = Untangle::of_skin(model, &triangles, &influences);
        Ok(Self {
            bind_pose: bind,
            world_from_joint_bind: kinematics.world_from_joint.clone(),
            positions_bind,
            triangles,
            influences,
            samples,
            spline_deviation,
            deviation,
            contacts,
            sides,
            untangle,
        })
    }

    /// The skin posed with the joint frames of `kinematics` (of the same
    /// model): linear blend skinning, then the knees' and elbows' creases
    /// and the upper arms against the trunk pressed ([`Self::press`]), then
    /// what still crosses at the shoulders and hips untangled
    /// ([`Self::untangle`]).
    #[must_use]
    pub fn pose(&self, kinematics: &Kinematics) -> Vec<Point3<f64>> {
        let mut positions = self.pose_linear(kinematics);
        self.press(&kinematics.world_from_joint, &mut positions);
        self.untangle(&mut positions);
        positions
    }

    /// Takes apart the crossings left at the shoulders and hips of the skin
    /// posed at `positions` ([`super::untangle`]).
    pub fn untangle(&self, positions: &mut [Point3<f64>]) -> Untangled {
        self.untangle.untangle(&self.positions_bind, positions)
    }

    /// Presses the skin posed by skinning at `positions` (with the joint
    /// frames `world_from_joint`) where its parts meet: the knees' and
    /// elbows' creases, then the upper arms against the trunk
    /// ([`super::contact`]).
    pub fn press(&self, world_from_joint: &[Isometry3<f64>], positions: &mut [Point3<f64>]) {
        super::contact::press(&self.contacts, &self.sides, world_from_joint, positions);
    }

    /// The skin posed by linear blend skinning alone (what a glTF skin
    /// carries).
    #[must_use]
    pub fn pose_linear(&self, kinematics: &Kinematics) -> Vec<Point3<f64>> {
        let moves: Vec<Isometry3<f64>> = kinematics
            .world_from_joint
            .iter()
            .zip(&self.world_from_joint_bind)
            .map(|(now, bind)| now * bind.inverse())
            .collect();
        self.positions_bind
            .iter()
            .zip(&self.influences)
            .map(|(x, influences)| {
                let mut sum = Vector3::zeros();
                let mut total = 0.0;
                for &(joint, weight) in influences {
                    if weight > 0.0 {
                        sum += (moves[usize::from(joint)] * x).coords * f64::from(weight);
                        total += f64::from(weight);
                    }
                }
                // The f32 weights sum to 1 only to 1e-7.
                if total > 0.0 {
                    Point3::from(sum / total)
                } else {
                    *x
                }
            })
            .collect()
    }
}

/// Crossings of a posed skin, split by where they are: at a joint (the
/// two triangles move mostly with the same bone or with a bone and its
/// parent), or a contact between parts that do not meet at a joint (a hand
/// brushing the thigh, the inner thighs).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Crossings {
    /// Crossing triangle pairs at a joint.
    pub at_joints: usize,
    /// Crossing triangle pairs between parts apart on the skeleton.
    pub contacts: usize,
    /// Per pair of dominant joints (lower index first), its crossings.
    pub by_joints: Vec<((usize, usize), usize)>,
}

impl SkinMesh {
    /// Self-intersections of the skin posed at `positions` (from
    /// [`Self::pose`]), by kind.
    #[must_use]
    pub fn crossings(&self, model: &BodyModel, positions: &[Point3<f64>]) -> Crossings {
        let dominant = |t: usize| usize::from(self.influences[self.triangles[t][0] as usize][0].0);
        let mut out = Crossings::default();
        let mut by_joints = std::collections::BTreeMap::new();
        for (i, j) in super::mesh::self_intersections(positions, &self.triangles, CELL_M) {
            let (a, b) = (dominant(i), dominant(j));
            *by_joints.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            if model.meet_at_a_joint(a, b) {
                out.at_joints += 1;
            } else {
                out.contacts += 1;
            }
        }
        out.by_joints = by_joints.into_iter().collect();
        out
    }
}

/// The standard body's skin at `levels` of subdivision, for tests: built
/// once per level and handed out as copies (several tests share a level,
/// and in wasm each build costs seconds of the suite's 30).
#[cfg(test)]
#[allow(clippy::expect_used, reason = "test fixture")]
pub(crate) fn standard_skin(levels: usize) -> (BodyModel, Vec<f64>, MetaballBody, SkinMesh) {
    type Fixture = (BodyModel, Vec<f64>, MetaballBody, SkinMesh);
    static BUILT: std::sync::Mutex<Vec<(usize, Fixture)>> = std::sync::Mutex::new(Vec::new());
    let mut built = BUILT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((_, fixture)) = built.iter().find(|(level, _)| *level == levels) {
        return fixture.clone();
    }
    let model = BodyModel::standard();
    let shape = model.standard_shape.clone();
    let body = MetaballBody::standard(&model, &shape);
    let config = SkinConfig {
        subdivision_levels: levels,
        ..SkinConfig::default()
    };
    let skin = SkinMesh::build(&model, &shape, &body, &config).expect("builds");
    let fixture = (model, shape, body, skin);
    built.push((levels, fixture.clone()));
    fixture
}

impl SkinMesh {
    /// Its untangling ([`super::untangle`]) in every frame of `poses` of
    /// `model` with `shape`: the offsets the untangling adds to the pressed
    /// skin, per frame.
    ///
    /// # Errors
    /// A shape or a pose of another length than the model's.
    pub fn untangling_offsets(
        &self,
        model: &BodyModel,
        shape: &[f64],
        poses: &[Vec<f64>],
    ) -> Result<FrameOffsets, PoseLengthError> {
        let skin = self;
        let mut out = FrameOffsets::default();
        for pose in poses {
            let kinematics = model.forward(shape, pose)?;
            let mut positions = skin.pose_linear(&kinematics);
            skin.press(&kinematics.world_from_joint, &mut positions);
            let pressed = positions.clone();
            skin.untangle(&mut positions);
            let mut count = 0_u32;
            for (v, (after, before)) in positions.iter().zip(&pressed).enumerate() {
                let offset = after - before;
                if offset != Vector3::zeros()
                    && let Ok(v) = u32::try_from(v)
                {
                    out.vertices.push(v);
                    out.offsets_m.extend(offset.iter().map(|&d| d as f32));
                    count += 1;
                }
            }
            out.counts.push(count);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::super::mesh::topology;
    use super::*;
    use crate::body::metaballs::THRESHOLD;

    // Native only: two skins built and refined take over 30 s in wasm, longer
    // than the test runner's browser lets the page block.
    #[cfg(not(target_arch = "wasm32"))]
    #[test]
    fn far_faces_split_bring_every_face_within_a_centimetre_of_the_skin() {
        let (model, shape, body, refined) = standard_skin(SkinConfig::default().subdivision_levels);
        let kinematics = model.forward(&shape, &refined.bind_pose).unwrap();
        let config = SkinConfig {
            refine_far_faces: false,
            ..SkinConfig::default()
        };
        let plain = SkinMesh::build(&model, &shape, &body, &config).expect("builds");
        let before = face_deviation(&body, &kinematics, &plain.positions_bind, &plain.triangles);
        let after = face_deviation(
            &body,
            &kinematics,
            &refined.positions_bind,
            &refined.triangles,
        );
        eprintln!(
            "faces split: {} → {} triangles; their centres from the implicit surface: RMS {:.2} \
             → {:.2} mm, max {:.1} → {:.1} mm",
            plain.triangles.len(),
            refined.triangles.len(),
            1e3 * before.rms_m,
            1e3 * after.rms_m,
            1e3 * before.max_m,
            1e3 * after.max_m
        );
        // The plain skin has faces bridging the armpits' creases and
        // spanning the shoulders' curve; the refined one none,
        // and stays one closed surface that crosses nowhere.
        assert!(before.max_m > 0.01, "{before:?}");
        assert!(after.max_m < 0.01, "{after:?}");
        assert!(refined.triangles.len() < plain.triangles.len() * 11 / 10);
        assert!(topology(&refined.triangles).is_closed_sphere());
        assert!(
            super::super::mesh::self_intersections(
                &refined.positions_bind,
                &refined.triangles,
                CELL_M
            )
            .is_empty()
        );
        assert!(refined.deviation.max_m <= plain.deviation.max_m + 1e-9);
    }

    #[test]
    fn split_edges_keep_the_mesh_closed_and_oriented() {
        // A tetrahedron, one face's edges split: every neighbour follows.
        let (current, triangles) = super::super::mesh::tests::tetrahedron();
        let mut spline = current.clone();
        let refined = split_edges(&mut spline, &current, &triangles, &[0]);
        assert_eq!(spline.len(), 7);
        // 4 for the split face, 2 for each neighbour with one split edge.
        assert_eq!(refined.len(), 4 + 3 * 2);
        assert!(topology(&refined).is_closed_sphere());
        let volume = super::super::mesh::volume_m3;
        assert!((volume(&spline, &refined) - volume(&current, &triangles)).abs() < 1e-12);
        assert!(volume(&current, &triangles) > 0.0);
    }

    // Native only: the full-size skin's build is the largest part of the
    // wasm suite, which must stay under its runner's 30 s (it ran 29.6 s in
    // a fresh-clone CI); the smaller skins' tests build it in wasm, and the
    // browser tests the full one in the app's worker.
    #[cfg(not(target_arch = "wasm32"))]
    #[test]
    fn the_skin_is_one_closed_surface_following_the_implicit_one() {
        let (model, shape, body, skin) = standard_skin(SkinConfig::default().subdivision_levels);
        let shape_topology = topology(&skin.triangles);
        assert!(shape_topology.is_closed_sphere(), "{shape_topology:?}");
        assert!((15_000..30_000).contains(&skin.triangles.len()));
        // The samples lie on the implicit surface, and the tessellation
        // passes through them.
        let kinematics = model.forward(&shape, &skin.bind_pose).unwrap();
        for sample in &skin.samples {
            let field = body.field(&kinematics, sample);
            assert!((field - THRESHOLD).abs() < 1e-6, "{field}");
        }
        let within_1cm = skin
            .positions_bind
            .iter()
            .filter(|x| body.distance_to_skin_m(&kinematics, x, 0.01).is_some())
            .count() as f64
            / skin.positions_bind.len() as f64;
        // Triangle centres too: the faces between the vertices.
        let worst_centre_m =
            face_deviation(&body, &kinematics, &skin.positions_bind, &skin.triangles).max_m;
        eprintln!(
            "skin: {} triangles; B-spline surface from the implicit one: RMS {:.1} mm, max \
             {:.1} mm; the skin's vertices: RMS {:.2} mm, max {:.1} mm, {:.2} % within 1 cm; \
             triangle centres within {:.1} mm",
            skin.triangles.len(),
            1e3 * skin.spline_deviation.rms_m,
            1e3 * skin.spline_deviation.max_m,
            1e3 * skin.deviation.rms_m,
            1e3 * skin.deviation.max_m,
            100.0 * within_1cm,
            1e3 * worst_centre_m
        );
        assert!(skin.spline_deviation.rms_m < 0.005);
        assert!(skin.deviation.rms_m < 0.003);
        assert!(skin.deviation.max_m < 0.015, "{:?}", skin.deviation);
        assert!(within_1cm > 0.999);
        assert_eq!(
            skin.crossings(&model, &skin.positions_bind),
            Crossings::default()
        );
        // Weights: four joints at most, summing to one, moving with the
        // bone under them.
        for influences in &skin.influences {
            let total: f32 = influences.iter().map(|(_, w)| w).sum();
            assert!((total - 1.0).abs() < 1e-4);
        }
    }

    #[test]
    fn a_wider_limb_blend_widens_the_knee_and_leaves_the_trunk() {
        let (model, shape, body, skin) = standard_skin(1);
        let kinematics = model.forward(&shape, &skin.bind_pose).unwrap();
        let limbs: Vec<bool> = model
            .joints
            .iter()
            .map(|j| is_limb_joint(&j.name))
            .collect();
        assert_eq!(limbs.iter().filter(|&&l| l).count(), 12);
        let weights = |blends| {
            skin_weights(
                &body,
                &kinematics,
                &skin.positions_bind,
                &skin.triangles,
                blends,
                &limbs,
            )
        };
        let (even, wide) = (weights((0.12, 0.12)), weights((0.12, 0.2)));
        let weight_of = |influences: &[(u16, f32); INFLUENCES], joint: usize| -> f32 {
            influences
                .iter()
                .filter(|(j, _)| usize::from(*j) == joint)
                .map(|(_, w)| w)
                .sum()
        };
        let (thigh, shank) = (
            model.joint_index("LeftUpLeg").expect("thigh"),
            model.joint_index("LeftLeg").expect("shank"),
        );
        let blended_at_knee = |all: &[[(u16, f32); INFLUENCES]]| {
            all.iter()
                .filter(|w| weight_of(w, thigh) > 0.1 && weight_of(w, shank) > 0.1)
                .count()
        };
        assert!(
            blended_at_knee(&wide) > blended_at_knee(&even) * 5 / 4,
            "{} vs {}",
            blended_at_knee(&wide),
            blended_at_knee(&even)
        );
        // The trunk's skin, far from any limb, keeps its weights.
        let mut trunk_vertices = 0;
        for (a, b) in even.iter().zip(&wide) {
            let limb_share: f32 = (0..limbs.len())
                .filter(|&j| limbs[j])
                .map(|j| weight_of(a, j))
                .sum();
            // A vertex mixes in the wide blend by its limb share `s`: its
            // weights move by `s` at most (and the renormalisation of the
            // four kept).
            if limb_share < 0.01 {
                trunk_vertices += 1;
                for joint in 0..limbs.len() {
                    assert!((weight_of(a, joint) - weight_of(b, joint)).abs() < 0.02);
                }
            }
        }
        assert!(trunk_vertices > 100, "{trunk_vertices}");
    }

    #[test]
    fn the_skeleton_alone_deforms_the_skin() {
        let (model, shape, _, skin) = standard_skin(1);
        let at_bind = skin.pose(&model.forward(&shape, &skin.bind_pose).unwrap());
        for (a, b) in at_bind.iter().zip(&skin.positions_bind) {
            assert!((a - b).norm() < 1e-9);
        }
        // A bent left knee carries the left foot's skin with the foot and
        // leaves the right leg where it was.
        let mut pose = skin.bind_pose.clone();
        pose[model.dof_index("LeftLeg.flex").expect("knee")] = 1.2;
        let kinematics = model.forward(&shape, &pose).unwrap();
        let bent = skin.pose(&kinematics);
        let foot = model.joint_index("LeftFoot").expect("foot");
        let right_foot = model.joint_index("RightFoot").expect("foot");
        let carried = |joint: usize| {
            skin.influences
                .iter()
                .enumerate()
                .filter(|(_, w)| usize::from(w[0].0) == joint && w[0].1 > 0.6)
                .map(|(v, _)| v)
                .collect::<Vec<_>>()
        };
        let rigid = kinematics.world_from_joint[foot] * skin.world_from_joint_bind[foot].inverse();
        let left = carried(foot);
        assert!(!left.is_empty());
        // Nearly rigidly (the weights blend over centimetres).
        let (mut off_rigid, mut moved) = (0.0, 0.0);
        for &v in &left {
            off_rigid += (bent[v] - rigid * skin.positions_bind[v]).norm();
            moved += (bent[v] - skin.positions_bind[v]).norm();
        }
        assert!(off_rigid < 0.1 * moved, "{off_rigid} vs {moved}");
        for &v in &carried(right_foot) {
            assert!((bent[v] - skin.positions_bind[v]).norm() < 1e-9);
        }
    }
}
