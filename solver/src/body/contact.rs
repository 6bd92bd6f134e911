//! Contact where the body's parts press against each other: what linear
//! blend skinning alone cannot do. Bent far, the calf presses against the
//! thigh and the forearm against the upper arm; hanging close, the upper arm
//! presses against the chest. Skinning only follows the bones, so the two
//! skins pass into each other. The hinges (knees, elbows) are pressed
//! against a plane ([`HingeContact`]), the upper arms out of the trunk's own
//! metaballs ([`SideContact`]); [`press`] does both, after skinning.
//!
//! ## The contact plane
//!
//! With the hinge's centre `c` (the distal joint's origin, the knee), the
//! proximal end `p` (the hip) and the distal end `d` (the ankle), and
//! `u_p = (p − c)/|p − c|`, `u_d = (d − c)/|d − c|`:
//!
//! ```text
//! n = (u_p − u_d) / |u_p − u_d|      normal of the plane through c that bisects
//!                                    the hinge's angle; the proximal side n·(x − c) > 0
//! b = u_p + u_d                      into the crease (zero when straight)
//! ```
//!
//! In the crease, `b·(x − c) > 0`, every vertex of the two segments is kept
//! on its own side: a vertex that moves mostly with the proximal segment at
//! `s = n·(x − c) < g` moves along `n` to `s = g`, one of the distal segment
//! at `s > −g` to `s = −g`. Both skins then end on the plane where they meet,
//! a gap `2g` apart, as two soft bodies pressed together flatten against each
//! other. Outside the crease (the kneecap's side, which stretches) nothing
//! moves.
//!
//! The bound `g` is [`CONTACT_GAP_M`], or a vertex's own plane coordinate in
//! the bind pose where that lies nearer the plane or beyond it (a thigh
//! vertex below the knee's centre, which the thigh's weights reach): the bind
//! pose is left exactly as it is, and the vertices near the plane keep their
//! order across it. The plane turns with the bones, so the correction grows
//! continuously from nothing as the hinge bends.
//!
//! glTF's skins carry linear blend skinning only; the `.glb` export carries
//! the correction as one sparse morph target per frame
//! ([`crate::gltf`]).

use nalgebra::{Isometry3, Point3, Vector3};

use super::metaballs::{Metaball, MetaballBody, THRESHOLD};
use super::{BodyModel, INFLUENCES, Kinematics};

/// Half the gap left between the two skins pressed together, metres.
pub const CONTACT_GAP_M: f64 = 0.002;

/// How far from the hinge's centre its segments' vertices are pressed, as a
/// share of the shorter segment (the contact of a knee bent to 135° reaches
/// about 40 % of the calf along it).
const REACH_SHARE: f64 = 0.7;

/// The upper arms, pressed against the trunk's sides.
const SIDES: [&str; 2] = ["LeftArm", "RightArm"];

/// The hinges: the joint at each one's centre (`LeftLeg` is the knee).
const HINGES: [&str; 4] = ["LeftLeg", "RightLeg", "LeftForeArm", "RightForeArm"];

/// One hinge's contact plane in one pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HingePlane {
    /// The hinge's centre, world metres.
    pub centre: Point3<f64>,
    /// Unit normal, towards the proximal segment.
    pub normal: Vector3<f64>,
    /// Into the crease (not unit; zero for a straight hinge).
    pub crease: Vector3<f64>,
}

impl HingePlane {
    /// The plane of a hinge at `centre` between the proximal end `proximal`
    /// and the distal end `distal` (world metres); `None` when a segment has
    /// no length.
    #[must_use]
    pub fn new(centre: Point3<f64>, proximal: Point3<f64>, distal: Point3<f64>) -> Option<Self> {
        let u_p = (proximal - centre).try_normalize(1e-9)?;
        let u_d = (distal - centre).try_normalize(1e-9)?;
        Some(Self {
            centre,
            normal: (u_p - u_d).try_normalize(1e-9)?,
            crease: u_p + u_d,
        })
    }

    /// The signed distance of `x` from the plane, metres (positive on the
    /// proximal side).
    #[must_use]
    pub fn side_m(&self, x: &Point3<f64>) -> f64 {
        self.normal.dot(&(x - self.centre))
    }

    /// Where `x`, a vertex of the `distal` (or proximal) segment kept to
    /// the plane coordinate `limit_m` (at most, or at least), goes: `None` if
    /// it stays.
    #[must_use]
    pub fn press(&self, x: &Point3<f64>, distal: bool, limit_m: f64) -> Option<Point3<f64>> {
        if self.crease.dot(&(x - self.centre)) <= 0.0 {
            return None;
        }
        let s = self.side_m(x);
        let beyond = if distal { s > limit_m } else { s < limit_m };
        beyond.then(|| x + self.normal * (limit_m - s))
    }
}

/// A vertex near a hinge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactVertex {
    /// Index into the skin's vertices.
    pub index: u32,
    /// Whether it moves mostly with the distal segment.
    pub distal: bool,
    /// The plane coordinate it is kept to (at most, for a distal vertex; at
    /// least, for a proximal one), metres.
    pub limit_m: f64,
}

/// One hinge and the skin's vertices it presses.
#[derive(Clone, Debug, PartialEq)]
pub struct HingeContact {
    /// The joints at the hinge's centre, the proximal end and the distal end
    /// (`LeftLeg`, `LeftUpLeg`, `LeftFoot`): their origins make the plane.
    pub joints: [u16; 3],
    /// The vertices of the two segments within reach of the centre.
    pub vertices: Vec<ContactVertex>,
}

impl HingeContact {
    /// The hinges of `model` and the vertices of a skin bound to it
    /// (`positions_bind` and `influences` in the bind pose `bind`). Hinges
    /// whose joints the model lacks are left out.
    #[must_use]
    pub fn of_skin(
        model: &BodyModel,
        bind: &Kinematics,
        positions_bind: &[Point3<f64>],
        influences: &[[(u16, f32); INFLUENCES]],
    ) -> Vec<Self> {
        HINGES
            .iter()
            .filter_map(|name| {
                let hinge = model.joint_index(name)?;
                let proximal = model.joints[hinge].parent?;
                let distal = model.children(hinge).next()?;
                let origin = |j: usize| Point3::from(bind.world_from_joint[j].translation.vector);
                let (c, p, d) = (origin(hinge), origin(proximal), origin(distal));
                let plane = HingePlane::new(c, p, d)?;
                let reach_m = REACH_SHARE * (p - c).norm().min((d - c).norm());
                let vertices = positions_bind
                    .iter()
                    .zip(influences)
                    .enumerate()
                    .filter(|(_, (x, w))| {
                        // The segments' own vertices: those that move
                        // mostly with one of them.
                        let dominant = usize::from(w[0].0);
                        (dominant == proximal || dominant == hinge) && (*x - c).norm() < reach_m
                    })
                    .filter_map(|(index, (x, w))| {
                        let s = plane.side_m(x);
                        let distal = usize::from(w[0].0) == hinge;
                        Some(ContactVertex {
                            index: u32::try_from(index).ok()?,
                            distal,
                            limit_m: if distal {
                                s.max(-CONTACT_GAP_M)
                            } else {
                                s.min(CONTACT_GAP_M)
                            },
                        })
                    })
                    .collect();
                Some(Self {
                    joints: [hinge, proximal, distal].map(|j| j as u16),
                    vertices,
                })
            })
            .collect()
    }

    /// The hinge's plane in the pose whose joint origins `origin` gives.
    #[must_use]
    pub fn plane(&self, origin: impl Fn(usize) -> Point3<f64>) -> Option<HingePlane> {
        let [c, p, d] = self.joints.map(|j| origin(usize::from(j)));
        HingePlane::new(c, p, d)
    }

    /// Presses the skin posed at `positions` (by skinning, with the joint
    /// frames `world_from_joint`) at this hinge.
    pub fn press(&self, world_from_joint: &[Isometry3<f64>], positions: &mut [Point3<f64>]) {
        let Some(plane) = self.plane(|j| {
            world_from_joint
                .get(j)
                .map_or_else(Point3::origin, |f| Point3::from(f.translation.vector))
        }) else {
            return;
        };
        for v in &self.vertices {
            if let Some(x) = positions.get_mut(v.index as usize)
                && let Some(pressed) = plane.press(x, v.distal, v.limit_m)
            {
                *x = pressed;
            }
        }
    }
}

/// The skin's contacts as flat arrays, for the worker's message: per
/// contact its three joints and its vertex count; per vertex its index, with
/// the top bit set on the distal side, and its plane limit (metres).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ContactArrays {
    /// Three joints per contact.
    pub joints: Vec<u16>,
    /// Vertices per contact.
    pub counts: Vec<u32>,
    /// Vertex indices, the top bit set on the distal side.
    pub vertices: Vec<u32>,
    /// Plane limits, metres.
    pub limits_m: Vec<f32>,
}

/// Marks a contact vertex on the distal side.
const DISTAL_BIT: u32 = 1 << 31;

impl ContactArrays {
    /// The arrays of `contacts`.
    #[must_use]
    pub fn of(contacts: &[HingeContact]) -> Self {
        let mut out = Self::default();
        for contact in contacts {
            out.joints.extend(contact.joints);
            out.counts.push(contact.vertices.len() as u32);
            for v in &contact.vertices {
                out.vertices
                    .push(v.index | if v.distal { DISTAL_BIT } else { 0 });
                out.limits_m.push(v.limit_m as f32);
            }
        }
        out
    }

    /// The contacts back; `None` if the arrays do not agree.
    #[must_use]
    pub fn contacts(&self) -> Option<Vec<HingeContact>> {
        let total: usize = self.counts.iter().map(|&n| n as usize).sum();
        if self.joints.len() != 3 * self.counts.len()
            || self.vertices.len() != total
            || self.limits_m.len() != total
        {
            return None;
        }
        let mut start = 0;
        let contacts = self
            .joints
            .chunks_exact(3)
            .zip(&self.counts)
            .map(|(joints, &count)| {
                let end = start + count as usize;
                let vertices = self.vertices[start..end]
                    .iter()
                    .zip(&self.limits_m[start..end])
                    .map(|(&v, &limit_m)| ContactVertex {
                        index: v & !DISTAL_BIT,
                        distal: v & DISTAL_BIT != 0,
                        limit_m: f64::from(limit_m),
                    })
                    .collect();
                start = end;
                HingeContact {
                    joints: [joints[0], joints[1], joints[2]],
                    vertices,
                }
            })
            .collect();
        Some(contacts)
    }
}

/// The field level of the trunk's own metaballs that an arm's vertices are
/// kept at or below: a little outside the trunk's skin (`F = T`).
const SIDE_FIELD: f64 = 0.9 * THRESHOLD;

/// Newton steps that bring a vertex out to its level.
const SIDE_STEPS: usize = 8;

/// An upper arm pressed against the trunk's side (the arm hanging close
/// against the chest, the trunk twisting or bending by it): the arm's
/// vertices kept out of the trunk's own metaballs' field, `F_trunk(x) ≤ L`,
/// `L` a little below `T` (0.9 T) or the vertex's own level in the
/// bind pose where that lies deeper (near the shoulder, where the two
/// blend). A vertex deeper in goes out along the field's gradient by Newton
/// steps, `x ← x − (F − L) ∇F / |∇F|²`, onto the trunk's skin where the arm
/// presses it. The trunk itself keeps its shape.
#[derive(Clone, Debug, PartialEq)]
pub struct SideContact {
    /// The trunk's metaballs, each in its joint's frame.
    pub trunk: MetaballBody,
    /// The arm's vertices, with the level each is kept at or below.
    pub vertices: Vec<(u32, f64)>,
}

impl SideContact {
    /// Both upper arms' contacts with the trunk of a skin on `model` with
    /// the metaballs `body` (`positions_bind` and `influences` in the bind
    /// pose `bind`).
    #[must_use]
    pub fn of_skin(
        model: &BodyModel,
        body: &MetaballBody,
        bind: &Kinematics,
        positions_bind: &[Point3<f64>],
        influences: &[[(u16, f32); INFLUENCES]],
    ) -> Vec<Self> {
        SIDES
            .iter()
            .filter_map(|name| {
                let arm = model.joint_index(name)?;
                let trunk = model.joints[arm].parent?;
                let trunk = MetaballBody {
                    metaballs: body
                        .metaballs
                        .iter()
                        .filter(|m| m.joint == trunk)
                        .cloned()
                        .collect(),
                };
                let vertices = positions_bind
                    .iter()
                    .zip(influences)
                    .enumerate()
                    .filter(|(_, (_, w))| usize::from(w[0].0) == arm)
                    .filter_map(|(v, (x, _))| {
                        let (field, _) = trunk.field_gradient(bind, x);
                        Some((u32::try_from(v).ok()?, field.max(SIDE_FIELD)))
                    })
                    .collect();
                Some(Self { trunk, vertices })
            })
            .collect()
    }

    /// Brings the arm's vertices, posed at `positions` (by skinning with
    /// the joint frames `world_from_joint`), out of the trunk.
    pub fn press(&self, world_from_joint: &[Isometry3<f64>], positions: &mut [Point3<f64>]) {
        for &(v, level) in &self.vertices {
            let Some(x) = positions.get_mut(v as usize) else {
                continue;
            };
            for _ in 0..SIDE_STEPS {
                let (field, gradient) = self.trunk.field_gradient_in_frames(world_from_joint, x);
                let excess = field - level;
                let g2 = gradient.norm_squared();
                if excess <= 1e-6 || g2 < 1e-12 {
                    break;
                }
                *x -= gradient * (excess / g2);
            }
        }
    }
}

/// Presses a skin posed by skinning at `positions` (with the joint frames
/// `world_from_joint`) where its parts meet: the hinges' creases, then the
/// upper arms against the trunk.
pub fn press(
    hinges: &[HingeContact],
    sides: &[SideContact],
    world_from_joint: &[Isometry3<f64>],
    positions: &mut [Point3<f64>],
) {
    for hinge in hinges {
        hinge.press(world_from_joint, positions);
    }
    for side in sides {
        side.press(world_from_joint, positions);
    }
}

/// The arms' contacts with the trunk as flat arrays, for the worker's
/// message: per contact its metaball and vertex counts; per metaball its
/// joint and `[cx, cy, cz, rx, ry, rz, thickness]`; per vertex its index and
/// level.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SideArrays {
    /// Metaballs per contact.
    pub metaball_counts: Vec<u32>,
    /// Each metaball's joint.
    pub metaball_joints: Vec<u16>,
    /// Seven numbers per metaball.
    pub metaballs: Vec<f32>,
    /// Vertices per contact.
    pub vertex_counts: Vec<u32>,
    /// Vertex indices.
    pub vertices: Vec<u32>,
    /// Field levels.
    pub levels: Vec<f32>,
}

impl SideArrays {
    /// The arrays of `sides`.
    #[must_use]
    pub fn of(sides: &[SideContact]) -> Self {
        let mut out = Self::default();
        for side in sides {
            out.metaball_counts.push(side.trunk.metaballs.len() as u32);
            for m in &side.trunk.metaballs {
                out.metaball_joints.push(m.joint as u16);
                let (c, r) = (m.centre_in_joint, m.radii_m);
                out.metaballs
                    .extend([c.x, c.y, c.z, r.x, r.y, r.z, m.thickness].map(|v| v as f32));
            }
            out.vertex_counts.push(side.vertices.len() as u32);
            for &(v, level) in &side.vertices {
                out.vertices.push(v);
                out.levels.push(level as f32);
            }
        }
        out
    }

    /// The contacts back; `None` if the arrays do not agree.
    #[must_use]
    pub fn sides(&self) -> Option<Vec<SideContact>> {
        let balls: usize = self.metaball_counts.iter().map(|&n| n as usize).sum();
        let vertices: usize = self.vertex_counts.iter().map(|&n| n as usize).sum();
        if self.metaball_counts.len() != self.vertex_counts.len()
            || self.metaball_joints.len() != balls
            || self.metaballs.len() != 7 * balls
            || self.vertices.len() != vertices
            || self.levels.len() != vertices
        {
            return None;
        }
        let (mut ball_start, mut vertex_start) = (0, 0);
        let sides = self
            .metaball_counts
            .iter()
            .zip(&self.vertex_counts)
            .map(|(&balls, &vertices)| {
                let ball_end = ball_start + balls as usize;
                let metaballs = (ball_start..ball_end)
                    .map(|k| {
                        let m = &self.metaballs[7 * k..7 * k + 7];
                        let m: [f64; 7] = std::array::from_fn(|i| f64::from(m[i]));
                        Metaball {
                            joint: usize::from(self.metaball_joints[k]),
                            centre_in_joint: Point3::new(m[0], m[1], m[2]),
                            radii_m: Vector3::new(m[3], m[4], m[5]),
                            thickness: m[6],
                        }
                    })
                    .collect();
                let vertex_end = vertex_start + vertices as usize;
                let vertices = self.vertices[vertex_start..vertex_end]
                    .iter()
                    .zip(&self.levels[vertex_start..vertex_end])
                    .map(|(&v, &level)| (v, f64::from(level)))
                    .collect();
                (ball_start, vertex_start) = (ball_end, vertex_end);
                SideContact {
                    trunk: MetaballBody { metaballs },
                    vertices,
                }
            })
            .collect();
        Some(sides)
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn a_right_angle_presses_each_side_onto_its_half_of_the_plane() {
        // Knee at the origin, thigh up (+z), calf bent back to +y.
        let plane = HingePlane::new(
            Point3::origin(),
            Point3::new(0.0, 0.0, 0.4),
            Point3::new(0.0, 0.4, 0.0),
        )
        .expect("plane");
        let r = std::f64::consts::FRAC_1_SQRT_2;
        assert!((plane.normal - Vector3::new(0.0, -r, r)).norm() < 1e-12);
        // A thigh point that went past the bisector, in the crease: pressed
        // back to 2 mm on the thigh's side, along the normal only.
        let x = Point3::new(0.01, 0.08, 0.05);
        let pressed = plane.press(&x, false, 0.002).expect("pressed");
        assert!((plane.side_m(&pressed) - 0.002).abs() < 1e-12);
        assert!((pressed - x).cross(&plane.normal).norm() < 1e-12);
        // The same point is on the calf's side already: it stays.
        assert_eq!(plane.press(&x, true, -0.002), None);
        // In front of the knee (outside the crease) nothing moves.
        assert_eq!(
            plane.press(&Point3::new(0.0, -0.05, -0.02), false, 0.002),
            None
        );
    }

    #[test]
    fn a_straight_hinge_has_a_plane_across_the_bone() {
        let plane = HingePlane::new(
            Point3::origin(),
            Point3::new(0.0, 0.0, 0.4),
            Point3::new(0.0, 0.0, -0.4),
        )
        .expect("plane");
        assert!((plane.normal - Vector3::z()).norm() < 1e-12);
        assert!(plane.crease.norm() < 1e-12);
        assert_eq!(
            HingePlane::new(Point3::origin(), Point3::origin(), Point3::origin()),
            None
        );
    }

    #[test]
    fn knees_and_elbows_bent_to_contact_do_not_cross_themselves() {
        let (model, shape, _, skin) = crate::body::skin::standard_skin(1);
        assert_eq!(skin.contacts.len(), 4);
        let mut pose = skin.bind_pose.clone();
        for (dof, degrees) in [
            ("LeftLeg.flex", 145.0),
            ("RightLeg.flex", 140.0),
            ("LeftForeArm.flex", -145.0),
            ("RightForeArm.flex", -140.0),
        ] {
            pose[model.dof_index(dof).expect("dof")] = f64::to_radians(degrees);
        }
        let kinematics = model.forward(&shape, &pose).unwrap();
        let linear = skin.crossings(&model, &skin.pose_linear(&kinematics));
        let pressed = skin.crossings(&model, &skin.pose(&kinematics));
        // Skinning alone passes the calves into the thighs and the forearms
        // into the upper arms; pressed, the skins meet and do not cross.
        assert!(linear.at_joints > 20, "{linear:?}");
        assert_eq!(pressed.at_joints, 0, "{pressed:?} (linear: {linear:?})");
    }

    #[test]
    fn contacts_survive_their_flat_arrays() {
        let (_, _, _, skin) = crate::body::skin::standard_skin(1);
        let arrays = ContactArrays::of(&skin.contacts);
        let back = arrays.contacts().expect("arrays agree");
        assert_eq!(back.len(), skin.contacts.len());
        for (a, b) in back.iter().zip(&skin.contacts) {
            assert_eq!(a.joints, b.joints);
            assert_eq!(a.vertices.len(), b.vertices.len());
            for (u, v) in a.vertices.iter().zip(&b.vertices) {
                assert_eq!((u.index, u.distal), (v.index, v.distal));
                // Carried as f32: to within a few hundredths of a micrometre.
                assert!((u.limit_m - v.limit_m).abs() < 1e-7);
            }
        }
        let mut short = arrays;
        short.limits_m.pop();
        assert_eq!(short.contacts(), None);
    }

    #[test]
    fn an_arm_hanging_against_a_twisted_trunk_stays_outside_it() {
        let (model, shape, _, skin) = crate::body::skin::standard_skin(1);
        assert_eq!(skin.sides.len(), SIDES.len());
        // Arms down (the rest pose), the trunk bent forward and twisted
        // towards the right arm, which swings forward and in against the
        // chest: its inner side passes into the trunk under skinning alone.
        let mut pose = model.rest_pose();
        for (dof, degrees) in [
            ("Spine.flex", 40.0),
            ("Spine.twist", -25.0),
            ("RightArm.twist", 35.0),
            ("RightArm.flex", 25.0),
            ("RightArm.abduct", 15.0),
        ] {
            pose[model.dof_index(dof).expect("dof")] = f64::to_radians(degrees);
        }
        let kinematics = model.forward(&shape, &pose).unwrap();
        let (spine, arm) = (
            model.joint_index("Spine").expect("spine"),
            model.joint_index("RightArm").expect("arm"),
        );
        let arm_into_trunk = |positions: &[Point3<f64>]| {
            let crossings = skin.crossings(&model, positions);
            crossings
                .by_joints
                .iter()
                .filter(|(pair, _)| *pair == (spine.min(arm), spine.max(arm)))
                .map(|(_, n)| n)
                .sum::<usize>()
        };
        let mut hinges_only = skin.pose_linear(&kinematics);
        press(
            &skin.contacts,
            &[],
            &kinematics.world_from_joint,
            &mut hinges_only,
        );
        let pressed = skin.pose(&kinematics);
        assert!(
            arm_into_trunk(&hinges_only) > 5,
            "{}",
            arm_into_trunk(&hinges_only)
        );
        assert_eq!(arm_into_trunk(&pressed), 0);
        // Every arm vertex ends at or below its level of the trunk's field.
        for side in &skin.sides {
            for &(v, level) in &side.vertices {
                let (field, _) = side.trunk.field_gradient(&kinematics, &pressed[v as usize]);
                assert!(field <= level + 1e-4, "vertex {v}: {field} > {level}");
            }
        }
        // In the bind pose nothing moves (beyond rounding).
        let bind = model.forward(&shape, &skin.bind_pose).unwrap();
        let moved = skin
            .pose(&bind)
            .iter()
            .zip(&skin.pose_linear(&bind))
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(moved < 1e-9, "{moved} m");
    }

    #[test]
    fn sides_survive_their_flat_arrays() {
        let (_, _, _, skin) = crate::body::skin::standard_skin(1);
        let arrays = SideArrays::of(&skin.sides);
        let back = arrays.sides().expect("arrays agree");
        assert_eq!(back.len(), skin.sides.len());
        for (a, b) in back.iter().zip(&skin.sides) {
            assert_eq!(a.trunk.metaballs.len(), b.trunk.metaballs.len());
            for (m, n) in a.trunk.metaballs.iter().zip(&b.trunk.metaballs) {
                assert_eq!(m.joint, n.joint);
                assert!((m.centre_in_joint - n.centre_in_joint).norm() < 1e-6);
                assert!((m.radii_m - n.radii_m).norm() < 1e-6);
            }
            assert_eq!(a.vertices.len(), b.vertices.len());
            for (u, v) in a.vertices.iter().zip(&b.vertices) {
                assert_eq!(u.0, v.0);
                assert!((u.1 - v.1).abs() < 1e-6);
            }
        }
        let mut short = arrays;
        short.levels.pop();
        assert_eq!(short.sides(), None);
    }
}
