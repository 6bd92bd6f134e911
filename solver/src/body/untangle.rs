//! Untangling the skin where the trunk meets the limbs: what skinning and
//! the contact ([`super::contact`]) leave crossed at the shoulders and the
//! hips. There the skin's weights blend the trunk's and the limb's motion
//! over a band several centimetres wide; when the arm comes down against
//! the chest (the walk's arms hang 45° below the bind pose's) or the thigh
//! lifts into the groin, the band is squeezed, and neighbouring sheets of it
//! pass through each other. No plane or field separates them everywhere (the
//! band is where the two parts' shapes blend), so the crossings are found
//! and taken apart where they are.
//!
//! ## One round
//!
//! Among the triangles with a vertex in a shoulder's or a hip's band (both
//! joints weighted at least [`BAND_WEIGHT`]), the pairs that cross and whose
//! triangles belong to joints that meet are found
//! ([`super::mesh::self_intersections`]). For each pair `(A, B)`, each
//! vertex `a` of `A` is compared with `B`'s plane in the bind pose, where the
//! skin crosses nowhere, and in the pose:
//!
//! ```text
//! s_bind = n_B,bind · (a_bind − b_bind)      the side a belongs on, σ = sign s_bind
//! s      = n_B · (a − b)                     the side it is on now
//! σ (s − σ g) < 0   ⇒   δ = (σ g − s) n_B,   a += δ / 2,  each corner of B −= δ / 6
//! ```
//!
//! with `g` = [`GAP_M`]: each vertex goes back to its own side of the other
//! triangle, a gap `g` off it, the other triangle giving way by half as
//! much. Where a triangle straddles the other's plane already in the bind
//! pose (two near-coplanar neighbours of a fold), sides say nothing: the
//! pair's vertices are also drawn half way to their neighbours' mean, which
//! unfolds the crease; so are they where no vertex had a side to go back to
//! (each within 0.1 mm of the other's plane in the bind pose). Each vertex
//! takes the mean of what its pairs ask. Rounds repeat until no pair
//! crosses, at most [`MAX_ROUNDS`].
//!
//! After [`SIDES_ROUNDS`] rounds, a pair of neighbouring triangles that
//! straddle each other's planes in the bind pose (the tight creases of the
//! armpits, where the faces are split finest) is only unfolded: the sides
//! its corners would be pushed to can disagree from one round to the next
//! and keep the fold crossed, while the neighbours' means take it apart.
//!
//! Only the first round searches every triangle of the bands: a pair of
//! triangles that no round moved is as it was, and a pair that crossed had
//! its corners moved, so later rounds search the triangles the last one
//! moved against their surroundings
//! ([`super::mesh::intersections_of_active`]).
//!
//! The bind pose crosses nowhere, so it is left exactly as it is; a pose
//! that crosses nowhere in the bands costs one search.

use nalgebra::{Point3, Vector3};

use super::mesh::{intersections_of_active, vertex_neighbours};
use super::{BodyModel, INFLUENCES};

/// The least weight of both the trunk's and the limb's joint that puts a
/// vertex in a shoulder's or a hip's band.
pub const BAND_WEIGHT: f32 = 0.05;

/// The gap each vertex is put back at from the other triangle, metres.
pub const GAP_M: f64 = 0.002;

/// The most rounds of search and repair in one pose.
pub const MAX_ROUNDS: usize = 100;

/// Rounds after which a pair of neighbouring triangles (a corner of one
/// shares an edge with a corner of the other) that straddle each other's
/// planes in the bind pose is only unfolded toward the neighbours' means:
/// the sides its vertices are pushed to there can disagree from round to
/// round and keep a fold crossed.
pub const SIDES_ROUNDS: usize = 25;

/// How far from the other triangle's plane a vertex must lie in the bind
/// pose to have a side to keep, metres.
const SIDE_MIN_M: f64 = 1e-4;

/// Grid cell of the crossing search, metres.
const CELL_M: f64 = 0.02;

/// The limbs' first joints, whose bands with their parents (the trunk) are
/// untangled.
const LIMB_ROOTS: [&str; 4] = ["LeftArm", "RightArm", "LeftUpLeg", "RightUpLeg"];

/// The bands of one skin and what untangling them needs: the searched
/// triangles, their joints, the mesh's neighbours.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Untangle {
    /// The searched triangles: those with a corner in a band.
    pub triangles: Vec<[u32; 3]>,
    /// Each searched triangle's joint (its first corner's heaviest).
    pub joints: Vec<u16>,
    /// Per pair of the model's joints, whether they meet at a joint
    /// ([`BodyModel::meet_at_a_joint`]).
    pub meet: Vec<Vec<bool>>,
    /// Per vertex, the vertices it shares an edge with.
    pub neighbours: Vec<Vec<usize>>,
}

/// What one pose's untangling did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Untangled {
    /// Rounds that moved vertices.
    pub rounds: usize,
    /// Crossing pairs left after the last round (0 but in a pose the
    /// rounds did not untangle).
    pub pairs_left: usize,
}

impl Untangle {
    /// The bands of a skin on `model` with `triangles` and `influences`
    /// (per vertex, as the skin ([`super::skin`]) has them).
    #[must_use]
    pub fn of_skin(
        model: &BodyModel,
        triangles: &[[u32; 3]],
        influences: &[[(u16, f32); INFLUENCES]],
    ) -> Self {
        let pairs: Vec<(usize, usize)> = LIMB_ROOTS
            .iter()
            .filter_map(|name| {
                let limb = model.joint_index(name)?;
                Some((model.joints[limb].parent?, limb))
            })
            .collect();
        let weight = |w: &[(u16, f32); INFLUENCES], joint: usize| -> f32 {
            w.iter()
                .filter(|(j, _)| usize::from(*j) == joint)
                .map(|(_, weight)| *weight)
                .sum()
        };
        let in_band: Vec<bool> = influences
            .iter()
            .map(|w| {
                pairs.iter().any(|&(trunk, limb)| {
                    weight(w, trunk) >= BAND_WEIGHT && weight(w, limb) >= BAND_WEIGHT
                })
            })
            .collect();
        let searched: Vec<[u32; 3]> = triangles
            .iter()
            .filter(|t| {
                t.iter()
                    .any(|&v| in_band.get(v as usize).copied().unwrap_or(false))
            })
            .copied()
            .collect();
        let joints = searched
            .iter()
            .map(|t| influences.get(t[0] as usize).map_or(0, |w| w[0].0))
            .collect();
        let joint_count = model.joints.len();
        Self {
            triangles: searched,
            joints,
            meet: (0..joint_count)
                .map(|a| {
                    (0..joint_count)
                        .map(|b| model.meet_at_a_joint(a, b))
                        .collect()
                })
                .collect(),
            neighbours: vertex_neighbours(influences.len(), triangles),
        }
    }

    /// Whether the searched triangles `i` and `j` belong to joints that
    /// meet (the same joint, or a joint and its parent).
    fn meet(&self, i: usize, j: usize) -> bool {
        let (a, b) = (usize::from(self.joints[i]), usize::from(self.joints[j]));
        self.meet
            .get(a)
            .and_then(|row| row.get(b))
            .copied()
            .unwrap_or(false)
    }

    /// The searched triangles' pairs that cross at a joint in `positions`.
    #[must_use]
    pub fn crossing_pairs(&self, positions: &[Point3<f64>]) -> Vec<(usize, usize)> {
        self.crossing_pairs_of(positions, None)
    }

    /// [`Self::crossing_pairs`] with at least one triangle marked in
    /// `active` (all when `None`).
    fn crossing_pairs_of(
        &self,
        positions: &[Point3<f64>],
        active: Option<&[bool]>,
    ) -> Vec<(usize, usize)> {
        intersections_of_active(positions, &self.triangles, CELL_M, active)
            .into_iter()
            .filter(|&(i, j)| self.meet(i, j))
            .collect()
    }

    /// Takes apart the crossings at the shoulders and hips of a skin posed
    /// at `positions` (its bind pose at `positions_bind`, where it crosses
    /// nowhere).
    pub fn untangle(
        &self,
        positions_bind: &[Point3<f64>],
        positions: &mut [Point3<f64>],
    ) -> Untangled {
        let mut report = Untangled::default();
        if positions.len() != positions_bind.len()
            || positions.len() != self.neighbours.len()
            || self
                .triangles
                .iter()
                .flatten()
                .any(|&v| v as usize >= positions.len())
        {
            return report;
        }
        // After the first round, only triangles the last round moved can
        // cross: pairs of unmoved ones are as they were, and any that
        // crossed had their vertices moved.
        let mut active: Option<Vec<bool>> = None;
        for round in 0..=MAX_ROUNDS {
            let pairs = self.crossing_pairs_of(positions, active.as_deref());
            report.pairs_left = pairs.len();
            if pairs.is_empty() || round == MAX_ROUNDS {
                break;
            }
            let mut moves = vec![(Vector3::zeros(), 0_u32); positions.len()];
            for &(i, j) in &pairs {
                let (ti, tj) = (self.triangles[i], self.triangles[j]);
                let unfold_only = round >= SIDES_ROUNDS
                    && self.touch(i, j)
                    && (straddles(positions_bind, (ti, tj)) || straddles(positions_bind, (tj, ti)));
                let (mut straddled, mut asked) = (unfold_only, false);
                if !unfold_only {
                    for pair in [(ti, tj), (tj, ti)] {
                        let (straddle, ask) = separate(positions_bind, positions, pair, &mut moves);
                        straddled |= straddle;
                        asked |= ask;
                    }
                }
                if straddled || !asked {
                    for v in ti.iter().chain(&tj) {
                        self.toward_neighbours(positions, *v as usize, &mut moves);
                    }
                }
            }
            for (x, (sum, count)) in positions.iter_mut().zip(&moves) {
                if *count > 0 {
                    *x += sum / f64::from(*count);
                }
            }
            active = Some(
                self.triangles
                    .iter()
                    .map(|t| t.iter().any(|&v| moves[v as usize].1 > 0))
                    .collect(),
            );
            report.rounds = round + 1;
        }
        report
    }

    /// Whether a corner of searched triangle `i` shares an edge with a
    /// corner of `j`.
    fn touch(&self, i: usize, j: usize) -> bool {
        let (ti, tj) = (self.triangles[i], self.triangles[j]);
        ti.iter().any(|&a| {
            self.neighbours.get(a as usize).is_some_and(|around| {
                tj.iter()
                    .any(|&b| around.binary_search(&(b as usize)).is_ok())
            })
        })
    }

    /// Asks vertex `v` half way to its neighbours' mean.
    fn toward_neighbours(
        &self,
        positions: &[Point3<f64>],
        v: usize,
        moves: &mut [(Vector3<f64>, u32)],
    ) {
        let neighbours = &self.neighbours[v];
        if neighbours.is_empty() {
            return;
        }
        let mean = neighbours
            .iter()
            .map(|&u| positions[u].coords)
            .sum::<Vector3<f64>>()
            / neighbours.len() as f64;
        let entry = &mut moves[v];
        entry.0 += (mean - positions[v].coords) * 0.5;
        entry.1 += 1;
    }
}

/// What the untangling moved in each frame of a motion, as flat arrays for
/// the worker's message: the page poses and presses the skin itself, but
/// the crossing search costs more than drawing a frame, so the worker
/// untangles each frame once and the page adds these offsets.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameOffsets {
    /// Per frame, how many vertices it moved.
    pub counts: Vec<u32>,
    /// The moved vertices, frame after frame.
    pub vertices: Vec<u32>,
    /// Their offsets, `[dx, dy, dz]` each, world metres.
    pub offsets_m: Vec<f32>,
}

impl FrameOffsets {
    /// Adds frame `frame`'s offsets to a skin posed and pressed at
    /// `positions`; `false` (nothing moved) if the arrays disagree or name a
    /// vertex beyond `positions`.
    pub fn apply(&self, frame: usize, positions: &mut [Point3<f64>]) -> bool {
        let total: usize = self.counts.iter().map(|&c| c as usize).sum();
        if total != self.vertices.len() || 3 * total != self.offsets_m.len() {
            return false;
        }
        let Some(&count) = self.counts.get(frame) else {
            return false;
        };
        let start: usize = self.counts[..frame].iter().map(|&c| c as usize).sum();
        let range = start..start + count as usize;
        if self.vertices[range.clone()]
            .iter()
            .any(|&v| v as usize >= positions.len())
        {
            return false;
        }
        for (&v, d) in self.vertices[range.clone()]
            .iter()
            .zip(self.offsets_m[3 * range.start..3 * range.end].chunks_exact(3))
        {
            positions[v as usize] += Vector3::new(d[0], d[1], d[2]).cast::<f64>();
        }
        true
    }
}

/// The unit normal of triangle `t`'s plane at `positions`, `None` if it is
/// degenerate.
fn plane_normal(positions: &[Point3<f64>], t: [u32; 3]) -> Option<Vector3<f64>> {
    let at = |v: u32| positions[v as usize];
    (at(t[1]) - at(t[0]))
        .cross(&(at(t[2]) - at(t[0])))
        .try_normalize(1e-18)
}

/// The signed distances of `a`'s corners from `b`'s plane at `positions`.
fn sides_of(positions: &[Point3<f64>], (a, b): ([u32; 3], [u32; 3])) -> Option<[f64; 3]> {
    let normal = plane_normal(positions, b)?;
    let origin = positions[b[0] as usize];
    Some(a.map(|v| normal.dot(&(positions[v as usize] - origin))))
}

/// Whether `a` has corners on both sides of `b`'s plane at `positions`.
fn straddles(positions: &[Point3<f64>], pair: ([u32; 3], [u32; 3])) -> bool {
    sides_of(positions, pair).is_some_and(|sides| both_signs(&sides))
}

/// Whether signed distances lie on both sides.
fn both_signs(sides: &[f64; 3]) -> bool {
    sides.iter().any(|&s| s > 0.0) && sides.iter().any(|&s| s < 0.0)
}

/// Asks each corner of `a` that lies on the wrong side of `b` (against
/// the bind pose) back to its side, `b` giving way; returns whether `a`
/// straddles `b`'s plane in the bind pose, and whether a corner was
/// asked to move.
fn separate(
    positions_bind: &[Point3<f64>],
    positions: &[Point3<f64>],
    (a, b): ([u32; 3], [u32; 3]),
    moves: &mut [(Vector3<f64>, u32)],
) -> (bool, bool) {
    let at = |x: &[Point3<f64>], v: u32| x[v as usize];
    let (Some(sides_bind), Some(normal_posed)) =
        (sides_of(positions_bind, (a, b)), plane_normal(positions, b))
    else {
        return (false, false);
    };
    let straddled = both_signs(&sides_bind);
    let mut asked = false;
    for (&v, &side_bind) in a.iter().zip(&sides_bind) {
        // Within a tenth of a millimetre of the plane, no side to keep.
        if side_bind.abs() < SIDE_MIN_M {
            continue;
        }
        let sign = side_bind.signum();
        let side = normal_posed.dot(&(at(positions, v) - at(positions, b[0])));
        if sign * (side - sign * GAP_M) < 0.0 {
            let delta = normal_posed * (sign * GAP_M - side);
            let entry = &mut moves[v as usize];
            entry.0 += delta * 0.5;
            entry.1 += 1;
            asked = true;
            for &u in &b {
                let entry = &mut moves[u as usize];
                entry.0 -= delta * (0.5 / 3.0);
                entry.1 += 1;
            }
        }
    }
    (straddled, asked)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    /// Two triangles of one joint, `a` flat at the origin and `b` a
    /// centimetre above it, and their untangling.
    fn two_sheets() -> (Vec<Point3<f64>>, Untangle) {
        let bind = vec![
            Point3::new(-0.05, -0.05, 0.0),
            Point3::new(0.05, -0.05, 0.0),
            Point3::new(0.0, 0.05, 0.0),
            Point3::new(-0.04, -0.04, 0.01),
            Point3::new(0.04, -0.04, 0.01),
            Point3::new(0.0, 0.04, 0.01),
        ];
        let triangles = vec![[0, 1, 2], [3, 4, 5]];
        let neighbours = vertex_neighbours(bind.len(), &triangles);
        let untangle = Untangle {
            triangles,
            joints: vec![0, 0],
            meet: vec![vec![true]],
            neighbours,
        };
        (bind, untangle)
    }

    #[test]
    fn a_sheet_pushed_through_another_goes_back_to_its_side() {
        let (bind, untangle) = two_sheets();
        assert!(untangle.crossing_pairs(&bind).is_empty());
        // The upper sheet tilted down through the lower one.
        let mut posed = bind.clone();
        posed[3].z = -0.01;
        posed[4].z = 0.012;
        posed[5].z = -0.008;
        assert_eq!(untangle.crossing_pairs(&posed), vec![(0, 1)]);
        let report = untangle.untangle(&bind, &mut posed);
        assert_eq!(report.pairs_left, 0, "{report:?}");
        assert!(report.rounds >= 1);
        assert!(untangle.crossing_pairs(&posed).is_empty());
        // Each corner of the upper sheet is back above the lower one's
        // plane, the lower one having given way downward.
        let lower = (posed[1] - posed[0]).cross(&(posed[2] - posed[0]));
        for v in 3..6 {
            assert!(lower.dot(&(posed[v] - posed[0])) > 0.0, "vertex {v}");
        }
        assert!(posed[..3].iter().any(|x| x.z < 0.0));
        // Only along the sheets' normals: nothing slid sideways.
        for (x, b) in posed.iter().zip(&bind) {
            assert!((x.x - b.x).abs() < 1e-3 && (x.y - b.y).abs() < 1e-3);
        }
    }

    #[test]
    fn triangles_of_joints_that_do_not_meet_are_left_crossed() {
        // Contact between parts (a hand against a thigh) is not a fold.
        let (bind, mut untangle) = two_sheets();
        // Joints 0 and 2 of a chain 0–1–2.
        untangle.joints = vec![0, 2];
        untangle.meet = vec![
            vec![true, true, false],
            vec![true, true, true],
            vec![false, true, true],
        ];
        let mut posed = bind.clone();
        posed[3].z = -0.01;
        posed[5].z = -0.008;
        let before = posed.clone();
        assert_eq!(untangle.untangle(&bind, &mut posed), Untangled::default());
        assert_eq!(posed, before);
    }

    #[test]
    fn frame_offsets_carry_the_untangling_to_a_pressed_skin() {
        // Two frames of the two sheets: apart, then crossed. A hand-made
        // skin needs no body: the offsets are what `untangle` moved.
        let (bind, untangle) = two_sheets();
        let mut crossed = bind.clone();
        crossed[3].z = -0.01;
        crossed[5].z = -0.008;
        let mut untangled = crossed.clone();
        untangle.untangle(&bind, &mut untangled);
        let mut offsets = FrameOffsets {
            counts: vec![0],
            ..FrameOffsets::default()
        };
        let moved: Vec<usize> = (0..bind.len())
            .filter(|&v| untangled[v] != crossed[v])
            .collect();
        offsets
            .counts
            .push(u32::try_from(moved.len()).expect("small"));
        for &v in &moved {
            offsets.vertices.push(u32::try_from(v).expect("small"));
            let d = untangled[v] - crossed[v];
            offsets.offsets_m.extend(d.iter().map(|&x| x as f32));
        }
        let mut first = bind.clone();
        assert!(offsets.apply(0, &mut first));
        assert_eq!(first, bind);
        let mut second = crossed.clone();
        assert!(offsets.apply(1, &mut second));
        for (a, b) in second.iter().zip(&untangled) {
            // Carried as f32.
            assert!((a - b).norm() < 1e-8);
        }
        assert!(untangle.crossing_pairs(&second).is_empty());
        // Arrays that disagree, or a frame beyond them, move nothing.
        assert!(!offsets.apply(2, &mut second));
        offsets.offsets_m.pop();
        let before = second.clone();
        assert!(!offsets.apply(1, &mut second));
        assert_eq!(second, before);
    }

    #[test]
    fn a_motions_offsets_take_the_pressed_skin_to_the_posed_one() {
        let (model, shape, _, skin) = crate::body::skin::standard_skin(1);
        let mut lowered = model.rest_pose();
        for (dof, degrees) in [("LeftArm.flex", 25.0), ("LeftUpLeg.flex", 70.0)] {
            lowered[model.dof_index(dof).expect("dof")] = f64::to_radians(degrees);
        }
        let poses = [skin.bind_pose.clone(), lowered];
        let offsets = skin.untangling_offsets(&model, &shape, &poses).unwrap();
        assert_eq!(offsets.counts.len(), 2);
        assert_eq!(offsets.counts[0], 0, "the bind pose crosses nowhere");
        for (frame, pose) in poses.iter().enumerate() {
            let kinematics = model.forward(&shape, pose).unwrap();
            let mut positions = skin.pose_linear(&kinematics);
            skin.press(&kinematics.world_from_joint, &mut positions);
            assert!(offsets.apply(frame, &mut positions));
            for (a, b) in positions.iter().zip(&skin.pose(&kinematics)) {
                assert!((a - b).norm() < 1e-6, "frame {frame}");
            }
        }
    }

    #[test]
    fn the_bind_pose_is_left_as_it_is() {
        let (_, _, _, skin) = crate::body::skin::standard_skin(1);
        // The shoulders' and hips' bands: a share of the skin, not all of it.
        let searched = skin.untangle.triangles.len();
        assert!(
            searched > skin.triangles.len() / 10 && searched < skin.triangles.len() / 2,
            "{searched} of {} triangles",
            skin.triangles.len()
        );
        let mut positions = skin.positions_bind.clone();
        assert_eq!(skin.untangle(&mut positions), Untangled::default());
        assert_eq!(positions, skin.positions_bind);
    }
}
