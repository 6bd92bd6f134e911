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

use std::collections::HashMap;

use nalgebra::{Isometry3, Point3, Vector3};
use thiserror::Error;

use super::contact::{HingeContact, SideContact};
use super::metaballs::{MetaballBody, THRESHOLD, bisect};
use super::untangle::{FrameOffsets, Untangle, Untangled};
use super::{BodyModel, Kinematics};

/// What can go wrong building the skin.
#[derive(Debug, Error, PartialEq)]
pub enum SkinError {
    /// A joint the construction needs is missing from the model.
    #[error("the body model has no joint named {0}")]
    MissingJoint(String),
    /// A cross-section's centre lies outside the skin (a bone too thin for
    /// its metaballs, or a shape far from human).
    #[error("the cross-section of {joint} at {centre:?} starts outside the skin (F = {field:.3})")]
    OutsideSkin {
        /// The joint of the part.
        joint: String,
        /// The centre, world metres (bind pose).
        centre: [f64; 3],
        /// The field there.
        field: f64,
    },
    /// A ray never left the skin.
    #[error("a ray of {joint} does not leave the skin within {0} m", MAX_RAY_M)]
    RayDoesNotExit {
        /// The joint of the part.
        joint: String,
    },
}

/// Unit vectors without NaN: a zero vector (which the construction never
/// makes) becomes `z`.
trait Unit {
    fn unit(self) -> Vector3<f64>;
}

impl Unit for Vector3<f64> {
    fn unit(self) -> Vector3<f64> {
        self.try_normalize(1e-12).unwrap_or_else(Vector3::z)
    }
}

/// Farthest a sample may lie from its cross-section's centre, metres.
const MAX_RAY_M: f64 = 0.6;
/// Ray marching step before bisection, metres.
const RAY_STEP_M: f64 = 0.002;

/// How finely the skin is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkinConfig {
    /// Catmull–Clark levels: 2 gives about 28 000 triangles, 1 about 7 000.
    pub subdivision_levels: usize,
    /// Iterations of the interpolation of the samples.
    pub interpolation_iterations: usize,
    /// How far the skin weights are blended across the mesh, metres: the
    /// joints' densities are smoothed by Laplacian passes, as many as make a
    /// diffusion this wide on the mesh's edges (`(d / ℓ)²` passes for mean
    /// edge `ℓ`), so that the blend is the same at every subdivision level.
    /// Wider blends bend joints more softly (the knee's and the shoulder's
    /// skin then cross itself less when they bend far) at the price of
    /// volume.
    pub weight_blend_m: f64,
    /// The blend on the limbs (the skin that moves mostly with the thighs,
    /// shanks, feet, upper arms, forearms and hands), metres: the knee and
    /// the elbow bend far over a thin limb and want a wider blend than the
    /// trunk, whose wide blends pull the belly and the back through each
    /// other. Vertices between trunk and limb mix the two blends in the
    /// share of their limb weight.
    pub limb_weight_blend_m: f64,
    /// Whether the tessellated vertices are finally brought within
    /// [`SNAP_TOLERANCE_M`] of the implicit surface along the field's
    /// gradient: the B-spline surface interpolates the samples but strays up
    /// to centimetres between sparse rings (the shoulders). Where moving
    /// would make the skin cross itself (gradient lines converge in concave
    /// corners, the front of the neck), the vertices move less, or stay on
    /// the B-spline surface.
    pub snap_to_skin: bool,
    /// Whether, after the snap, the faces whose centres still lie farther
    /// than [`FACE_TOLERANCE_M`] from the implicit surface have their long
    /// edges split and the new vertices snapped, up to four rounds. Such
    /// faces are slivers over the shoulders' curve, from the neck to the
    /// arm, and faces bridging the armpits' creases, between vertices on
    /// the skin: on the CMU walk's body 0.3 % of the faces, up to 24 mm
    /// off, all within 8.3 mm after three rounds, for 1.5 % more triangles
    /// and about half as much build time again. The armpits' new vertices
    /// sit in the creases, which linear blend skinning folds when the arms
    /// come down: the untangling ([`super::untangle`]) takes those apart.
    /// Edges under 1 cm are not split, and a body with far faces everywhere
    /// (over 1 %: lumpy metaballs) is not refined.
    pub refine_far_faces: bool,
}

impl Default for SkinConfig {
    fn default() -> Self {
        Self {
            subdivision_levels: 2,
            interpolation_iterations: 3,
            weight_blend_m: 0.12,
            limb_weight_blend_m: 0.16,
            snap_to_skin: true,
            refine_far_faces: true,
        }
    }
}

pub use super::INFLUENCES;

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

/// A distance statistic over the skin's vertices.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Deviation {
    /// Root mean square, metres.
    pub rms_m: f64,
    /// Largest, metres.
    pub max_m: f64,
}

/// How far of the way a vertex moves at each level of
/// [`snap_without_crossings`]: all, a half, a quarter, none.
const FRACTIONS: [f64; 4] = [1.0, 0.5, 0.25, 0.0];

/// How near the implicit surface `snap_without_crossings` brings a
/// vertex, metres.
pub const SNAP_TOLERANCE_M: f64 = 0.004;

/// Rounds of [`snap_without_crossings`] before it gives up moving any
/// vertex.
const MAX_SNAP_ROUNDS: usize = 10;

impl Deviation {
    /// RMS and largest of `distances` (metres).
    fn of(distances: impl ExactSizeIterator<Item = f64>) -> Self {
        let count = distances.len().max(1) as f64;
        let (squares, max_m) = distances.fold((0.0, 0.0_f64), |(squares, max_m), distance| {
            (squares + distance * distance, max_m.max(distance))
        });
        Self {
            rms_m: (squares / count).sqrt(),
            max_m,
        }
    }
}

/// Per vertex, its distance from the implicit surface along the field's
/// gradient (capped at [`MAX_DEVIATION_M`]): RMS and largest.
fn deviation(body: &MetaballBody, kinematics: &Kinematics, positions: &[Point3<f64>]) -> Deviation {
    Deviation::of(positions.iter().map(|x| {
        body.distance_to_skin_m(kinematics, x, MAX_DEVIATION_M)
            .unwrap_or(MAX_DEVIATION_M)
    }))
}

/// A triangle's centre.
fn centre(positions: &[Point3<f64>], triangle: &[u32; 3]) -> Point3<f64> {
    let [a, b, c] = triangle.map(|v| positions[v as usize].coords);
    Point3::from((a + b + c) / 3.0)
}

/// How far a triangle's centre lies from the implicit surface: the nearer
/// of the skin points along the field's gradient line and along the face's
/// normal through it (each bounds the true distance from above; in a
/// crease the gradient line can run along the skin where the normal meets
/// it), capped at [`MAX_DEVIATION_M`].
fn face_distance_m(
    body: &MetaballBody,
    kinematics: &Kinematics,
    positions: &[Point3<f64>],
    triangle: &[u32; 3],
) -> f64 {
    let [a, b, c] = triangle.map(|v| positions[v as usize]);
    let centre = centre(positions, triangle);
    let normal = (b - a).cross(&(c - a));
    let along_normal = body
        .skin_along(kinematics, &centre, &normal, MAX_DEVIATION_M)
        .map_or(MAX_DEVIATION_M, |on_skin| (on_skin - centre).norm());
    body.distance_to_skin_m(kinematics, &centre, along_normal)
        .unwrap_or(MAX_DEVIATION_M)
        .min(along_normal)
}

/// Per triangle, how far its centre lies from the implicit surface (see
/// `face_distance_m`): RMS and largest.
#[must_use]
pub fn face_deviation(
    body: &MetaballBody,
    kinematics: &Kinematics,
    positions: &[Point3<f64>],
    triangles: &[[u32; 3]],
) -> Deviation {
    Deviation::of(
        triangles
            .iter()
            .map(|t| face_distance_m(body, kinematics, positions, t)),
    )
}

/// A face whose centre lies farther than this from the implicit surface
/// has its long edges split under [`SkinConfig::refine_far_faces`],
/// metres.
pub const FACE_TOLERANCE_M: f64 = 0.008;

/// Rounds of [`SkinConfig::refine_far_faces`] at most.
const MAX_REFINE_ROUNDS: usize = 4;

/// The edges of a far face that [`split_edges`] splits: at least this share
/// of the face's longest.
const LONG_EDGE_SHARE: f64 = 0.5;

/// The refinement splits the far faces only while they are fewer than one
/// in this many: a few slivers and creases, not a lumpy body's every bump
/// (whose splits would multiply the build's time).
const MAX_FAR_SHARE: usize = 100;

/// The shortest edge [`split_edges`] splits, metres: a face this small that
/// is still far from the implicit surface sits in a crease the snap could
/// not follow without folding, and splitting it again only multiplies such
/// faces.
const MIN_SPLIT_EDGE_M: f64 = 0.01;

/// The faces farther than [`FACE_TOLERANCE_M`] from the implicit surface,
/// among those with a vertex from `first_new` on (after a split, the others
/// are as near as they were). The first-order distance `|F − T| / |∇F|` at
/// the centre picks the candidates (most faces are far nearer); those are
/// measured exactly.
fn far_faces(
    body: &MetaballBody,
    kinematics: &Kinematics,
    positions: &[Point3<f64>],
    triangles: &[[u32; 3]],
    first_new: usize,
) -> Vec<usize> {
    triangles
        .iter()
        .enumerate()
        .filter(|(_, triangle)| has_vertex_from(triangle, first_new))
        .filter(|(_, triangle)| {
            let (value, gradient) = body.field_gradient(kinematics, &centre(positions, triangle));
            let first_order_m = (value - THRESHOLD).abs() / gradient.norm().max(1e-12);
            first_order_m > 0.25 * FACE_TOLERANCE_M
                && face_distance_m(body, kinematics, positions, triangle) > FACE_TOLERANCE_M
        })
        .map(|(index, _)| index)
        .collect()
}

/// Splits the long edges of the faces `far` (those at least
/// [`LONG_EDGE_SHARE`] of the face's longest) at their midpoints on the
/// surface as it stands (`current`); `spline`, the positions the next snap
/// starts from, gains the new vertices there. The far faces are slivers
/// across a curve (over the shoulders, from the neck to the arm) or faces
/// bridging a crease (the armpits): halving their long edges follows the
/// curve without the slivers' splinters that splitting every edge leaves.
/// Each triangle touching a split edge is divided into two, three or four,
/// keeping the orientation. The split is decided per edge, so neighbours
/// agree and the mesh stays closed.
fn split_edges(
    spline: &mut Vec<Point3<f64>>,
    current: &[Point3<f64>],
    triangles: &[[u32; 3]],
    far: &[usize],
) -> Vec<[u32; 3]> {
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let mut midpoints: HashMap<(u32, u32), u32> = HashMap::new();
    for &face in far {
        let t = triangles[face];
        let length = |a: u32, b: u32| (current[a as usize] - current[b as usize]).norm();
        let longest = length(t[0], t[1])
            .max(length(t[1], t[2]))
            .max(length(t[2], t[0]));
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            if length(a, b) < (LONG_EDGE_SHARE * longest).max(MIN_SPLIT_EDGE_M) {
                continue;
            }
            midpoints.entry(key(a, b)).or_insert_with(|| {
                spline.push(nalgebra::center(&current[a as usize], &current[b as usize]));
                (spline.len() - 1) as u32
            });
        }
    }
    let mut refined = Vec::with_capacity(triangles.len() + 3 * midpoints.len());
    for &[a, b, c] in triangles {
        let middle = |p: u32, q: u32| midpoints.get(&key(p, q)).copied();
        match (middle(a, b), middle(b, c), middle(c, a)) {
            (None, None, None) => refined.push([a, b, c]),
            (Some(ab), Some(bc), Some(ca)) => {
                refined.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            }
            // One or two split edges: rotated so that the first split one
            // runs from `p` to `q` (`p q r` in the triangle's order).
            splits => {
                let rotations = [
                    ([a, b, c], [splits.0, splits.1, splits.2]),
                    ([b, c, a], [splits.1, splits.2, splits.0]),
                    ([c, a, b], [splits.2, splits.0, splits.1]),
                ];
                let ([p, q, r], [pq, qr, rp]) = rotations
                    .into_iter()
                    .find(|(_, m)| m[0].is_some() && (m[2].is_none() || m[1].is_some()))
                    .unwrap_or(rotations[0]);
                match (pq, qr, rp) {
                    (Some(pq), None, None) => refined.extend([[p, pq, r], [pq, q, r]]),
                    (Some(pq), Some(qr), None) => {
                        // The quad p, pq, qr, r cut along its shorter diagonal.
                        refined.push([pq, q, qr]);
                        let at = |v: u32| current.get(v as usize).unwrap_or(&spline[v as usize]);
                        if (at(p) - at(qr)).norm() <= (at(pq) - at(r)).norm() {
                            refined.extend([[p, pq, qr], [p, qr, r]]);
                        } else {
                            refined.extend([[p, pq, r], [pq, qr, r]]);
                        }
                    }
                    _ => refined.push([a, b, c]),
                }
            }
        }
    }
    refined
}

/// Where [`snap_without_crossings`] takes each vertex: its target within
/// [`SNAP_TOLERANCE_M`] of the implicit surface and how far of the way it
/// went (an index into [`FRACTIONS`]).
struct Snap {
    targets: Vec<Point3<f64>>,
    levels: Vec<usize>,
    /// Whether the vertices where it put them cross nowhere (it gave up on
    /// the last new ones otherwise, and their start may cross).
    crossing_free: bool,
}

impl Snap {
    /// The vertices where the snap has put them.
    fn positions(&self, spline: &[Point3<f64>]) -> Vec<Point3<f64>> {
        spline
            .iter()
            .zip(&self.targets)
            .zip(&self.levels)
            .map(|((x, target), &level)| x + (target - x) * FRACTIONS[level])
            .collect()
    }
}

/// The vertices brought within [`SNAP_TOLERANCE_M`] of the implicit
/// surface, but for those (and their neighbours) on triangles that would
/// then cross another, which are moved only part of the way, then not at
/// all; repeated until nothing crosses. The vertices an earlier snap
/// (`settled`) placed stay where it put them: only the new ones move.
fn snap_without_crossings(
    body: &MetaballBody,
    kinematics: &Kinematics,
    spline: &[Point3<f64>],
    triangles: &[[u32; 3]],
    settled: Option<Snap>,
) -> (Vec<Point3<f64>>, Snap) {
    let mut snap = settled.unwrap_or(Snap {
        targets: Vec::new(),
        levels: Vec::new(),
        crossing_free: false,
    });
    let fixed = snap.levels.len();
    // Each vertex moves only as far as brings it within the tolerance: the
    // smooth B-spline surface is kept wherever it is close enough.
    snap.targets.extend(spline[fixed..].iter().map(|x| {
        body.project_to_skin(kinematics, x, MAX_DEVIATION_M)
            .map_or(*x, |on_skin| {
                let distance = (on_skin - x).norm();
                let part = (1.0 - SNAP_TOLERANCE_M / distance.max(1e-12)).max(0.0);
                x + (on_skin - x) * part
            })
    }));
    snap.levels.resize(spline.len(), 0);
    let mut around: Vec<Vec<usize>> = vec![Vec::new(); spline.len()];
    for (t, triangle) in triangles.iter().enumerate() {
        for &v in triangle {
            around[v as usize].push(t);
        }
    }
    // After a split, only the triangles with a new vertex can cross: the
    // others are where the last snap left them, crossing nothing (if it
    // found no crossing; everything is searched otherwise).
    let moving: Option<Vec<bool>> = (fixed > 0 && snap.crossing_free).then(|| {
        triangles
            .iter()
            .map(|t| has_vertex_from(t, fixed))
            .collect()
    });
    for _ in 0..MAX_SNAP_ROUNDS {
        let positions = snap.positions(spline);
        let crossings =
            super::mesh::intersections_of_active(&positions, triangles, CELL_M, moving.as_deref());
        if crossings.is_empty() {
            snap.crossing_free = true;
            return (positions, snap);
        }
        // The crossing triangles' vertices and their one-ring move less.
        let mut marked = Vec::new();
        for (i, j) in crossings {
            for t in [i, j] {
                marked.extend(triangles[t].iter().map(|&v| v as usize));
            }
        }
        let mut lower = vec![false; spline.len()];
        for v in marked {
            for &t in &around[v] {
                for &w in &triangles[t] {
                    lower[w as usize] = true;
                }
            }
        }
        for (level, lower) in snap.levels.iter_mut().zip(lower).skip(fixed) {
            if lower {
                *level = (*level + 1).min(FRACTIONS.len() - 1);
            }
        }
    }
    // Still crossing: the new vertices stay where they were.
    for level in &mut snap.levels[fixed..] {
        *level = FRACTIONS.len() - 1;
    }
    snap.crossing_free = false;
    (snap.positions(spline), snap)
}

/// Whether triangle `t` has a vertex numbered `first` or above (one added
/// by a split).
fn has_vertex_from(t: &[u32; 3], first: usize) -> bool {
    t.iter().any(|&v| v as usize >= first)
}

/// The most Laplacian passes the weights get (a blend far wider than the
/// mesh's edges).
const MAX_SMOOTHING_PASSES: usize = 2000;

/// The cap of the measured deviation (and of the search for the implicit
/// surface from a vertex), metres.
const MAX_DEVIATION_M: f64 = 0.08;

/// The bind pose: every DOF at zero but the arms lowered halfway from
/// horizontal (45° from the trunk) and the legs 15° apart each.
#[must_use]
pub fn bind_pose(model: &BodyModel, shape: &[f64]) -> Vec<f64> {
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
        let rest_x = model.joint_positions(shape, &pose)[end].x;
        pose[dof] = angle.to_radians();
        let turned_x = model.joint_positions(shape, &pose)[end].x;
        if (turned_x - rest_x) * rest_x.signum() < 0.0 {
            pose[dof] = -pose[dof];
        }
    }
    pose
}

/// One sampling ray of the control net.
#[derive(Clone, Copy, Debug)]
struct Ray {
    origin: Point3<f64>,
    direction: Vector3<f64>,
}

/// A cross-section: centre, the axis it is perpendicular to (its samples
/// run counter-clockwise about it) and the reference direction of its
/// first sample.
#[derive(Clone, Copy, Debug)]
struct Section {
    centre: Point3<f64>,
    axis: Vector3<f64>,
    reference: Vector3<f64>,
}

/// The control net under construction: samples and faces.
struct Cage<'a> {
    model: &'a BodyModel,
    body: &'a MetaballBody,
    kinematics: &'a Kinematics,
    samples: Vec<Point3<f64>>,
    faces: Vec<Vec<usize>>,
}

impl Cage<'_> {
    fn joint(&self, name: &str) -> Result<usize, SkinError> {
        self.model
            .joint_index(name)
            .ok_or_else(|| SkinError::MissingJoint(name.to_owned()))
    }

    fn origin_of(&self, joint: usize) -> Point3<f64> {
        Point3::from(self.kinematics.world_from_joint[joint].translation.vector)
    }

    /// The joint's bone direction and length in the bind pose.
    fn bone(&self, joint: usize, shape: &[f64]) -> (Vector3<f64>, f64) {
        let frame = &self.kinematics.world_from_joint[joint];
        let length = shape
            .get(self.model.joints[joint].length)
            .copied()
            .unwrap_or(0.0);
        (frame.rotation * Vector3::z(), length)
    }

    /// Casts one ray to the skin: its first crossing of `F = T`.
    fn cast(&self, ray: Ray, joint: usize) -> Result<Point3<f64>, SkinError> {
        let field = |t: f64| {
            self.body
                .field(self.kinematics, &(ray.origin + ray.direction * t))
        };
        let start = field(0.0);
        if start <= THRESHOLD {
            return Err(SkinError::OutsideSkin {
                joint: self.model.joints[joint].name.clone(),
                centre: [ray.origin.x, ray.origin.y, ray.origin.z],
                field: start,
            });
        }
        let mut inside = 0.0;
        let mut t = RAY_STEP_M;
        while t <= MAX_RAY_M {
            if field(t) <= THRESHOLD {
                let crossing = bisect(inside, t, 40, |mid| field(mid) > THRESHOLD);
                return Ok(ray.origin + ray.direction * crossing);
            }
            inside = t;
            t += RAY_STEP_M;
        }
        Err(SkinError::RayDoesNotExit {
            joint: self.model.joints[joint].name.clone(),
        })
    }

    fn sample(&mut self, ray: Ray, joint: usize) -> Result<usize, SkinError> {
        let point = self.cast(ray, joint)?;
        self.samples.push(point);
        Ok(self.samples.len() - 1)
    }

    /// A ring of samples counter-clockwise about `section.axis`, at the
    /// given angles from the reference (radians), tilted towards `+axis` by
    /// `elevation` (0: in the section's plane).
    fn ring(
        &mut self,
        section: &Section,
        angles: &[f64],
        elevation: f64,
        joint: usize,
    ) -> Result<Vec<usize>, SkinError> {
        self.ring_above(section, angles, elevation, joint, &[])
    }

    /// [`Self::ring`], each ray's tilt raised until its sample lies at
    /// least `floors_m[k]` along the axis from the centre, so that a dome
    /// of tilted rays (the crown) rises above the ring before it.
    fn ring_above(
        &mut self,
        section: &Section,
        angles: &[f64],
        elevation: f64,
        joint: usize,
        floors_m: &[f64],
    ) -> Result<Vec<usize>, SkinError> {
        let axis = section.axis.unit();
        let e1 = (section.reference - axis * section.reference.dot(&axis)).unit();
        let e2 = axis.cross(&e1);
        let step = 2.0_f64.to_radians();
        let highest = 85.0_f64.to_radians();
        angles
            .iter()
            .enumerate()
            .map(|(k, &angle)| {
                let radial = e1 * angle.cos() + e2 * angle.sin();
                let cast = |tilt: f64| {
                    self.cast(
                        Ray {
                            origin: section.centre,
                            direction: (radial * tilt.cos() + axis * tilt.sin()).unit(),
                        },
                        joint,
                    )
                };
                let height = |point: &Point3<f64>| (point - section.centre).dot(&axis);
                let mut tilt = elevation;
                let mut point = cast(tilt)?;
                if let Some(&floor) = floors_m.get(k) {
                    while height(&point) < floor && tilt < highest {
                        tilt = (tilt + step).min(highest);
                        point = cast(tilt)?;
                    }
                }
                self.samples.push(point);
                Ok(self.samples.len() - 1)
            })
            .collect()
    }

    /// Quads between two rings of equal size, both counter-clockwise about
    /// the direction from `lower` to `upper`.
    fn connect(&mut self, lower: &[usize], upper: &[usize]) {
        let n = lower.len();
        for a in 0..n {
            let b = (a + 1) % n;
            self.faces
                .push(vec![lower[a], lower[b], upper[b], upper[a]]);
        }
    }

    /// Closes a ring with triangles to an apex beyond it (away from the
    /// ring's chain).
    fn close(&mut self, ring: &[usize], apex: usize) {
        let n = ring.len();
        for a in 0..n {
            self.faces.push(vec![ring[(a + 1) % n], ring[a], apex]);
        }
    }

    /// A loop's angles relative to its first vertex about its own normal
    /// (Newell's) through its centroid, unwrapped to increase; the loop
    /// first put in the order in which the faces already built run along it
    /// (so that the faces attached to it run the other way, as a closed
    /// surface needs). Returns the first vertex's direction from the
    /// centroid, the angles and the normal.
    fn loop_angles(&self, ring: &mut [usize]) -> (Vector3<f64>, Vec<f64>, Vector3<f64>) {
        let runs_along = |a: usize, b: usize| {
            self.faces.iter().any(|face| {
                (0..face.len()).any(|k| face[k] == a && face[(k + 1) % face.len()] == b)
            })
        };
        if ring.len() > 1 && !runs_along(ring[0], ring[1]) {
            ring.reverse();
            ring.rotate_right(1);
        }
        let points: Vec<Point3<f64>> = ring.iter().map(|&v| self.samples[v]).collect();
        let centroid = Point3::from(
            points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len().max(1) as f64,
        );
        let normal = (0..points.len())
            .map(|k| {
                let (p, q) = (
                    points[k] - centroid,
                    points[(k + 1) % points.len()] - centroid,
                );
                p.cross(&q)
            })
            .sum::<Vector3<f64>>()
            .try_normalize(1e-30)
            .unwrap_or_else(Vector3::z);
        let flat = |p: &Point3<f64>| {
            let v = p - centroid;
            v - normal * v.dot(&normal)
        };
        let reference = points[0] - centroid;
        let e1 = flat(&points[0])
            .try_normalize(1e-30)
            .unwrap_or_else(Vector3::x);
        let e2 = normal.cross(&e1);
        let mut previous = 0.0;
        let angles = points
            .iter()
            .enumerate()
            .map(|(k, p)| {
                if k == 0 {
                    return 0.0;
                }
                let p = flat(p);
                let mut angle = p.dot(&e2).atan2(p.dot(&e1));
                while angle < previous {
                    angle += std::f64::consts::TAU;
                }
                previous = angle;
                angle
            })
            .collect();
        (reference, angles, normal)
    }
}

fn uniform_angles(count: usize) -> Vec<f64> {
    (0..count)
        .map(|a| std::f64::consts::TAU * a as f64 / count as f64)
        .collect()
}

/// Angles part of the way from a loop's to uniform ones.
fn blend_angles(from: &[f64], towards: f64) -> Vec<f64> {
    uniform_angles(from.len())
        .iter()
        .zip(from)
        .map(|(u, f)| f + (u - f) * towards)
        .collect()
}

/// How far a limb's first section lies beyond the loop it starts from,
/// along the limb, at least, metres.
const LOOP_CLEARANCE_M: f64 = 0.025;

/// The trunk's ring at the arm holes' centres.
const SHOULDER: usize = 7;

/// Samples per ring of the trunk, neck and head.
const TRUNK_RING: usize = 16;
/// Trunk ring indices (of [`TRUNK_RING`]): left side, back, right, front.
const LEFT: usize = 0;
const BACK: usize = 4;
const RIGHT: usize = 8;
const FRONT: usize = 12;

/// A point along a polyline of joint positions at fraction `t` of segment
/// `segment`.
fn along(points: &[Point3<f64>], segment: usize, t: f64) -> Point3<f64> {
    let a = points[segment];
    let b = points[(segment + 1).min(points.len() - 1)];
    a + (b - a) * t
}

impl SkinMesh {
    /// Builds the skin of `body` on the skeleton `model` of shape `shape`.
    ///
    /// # Errors
    /// A joint of the standard skeleton missing, or a cross-section that
    /// does not start inside the skin ([`SkinError`]).
    pub fn build(
        model: &BodyModel,
        shape: &[f64],
        body: &MetaballBody,
        config: &SkinConfig,
    ) -> Result<Self, SkinError> {
        let bind = bind_pose(model, shape);
        let kinematics = model.forward(shape, &bind);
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

/// Where the limbs leave the trunk: the loops they start from.
struct Branches {
    left_leg: Vec<usize>,
    right_leg: Vec<usize>,
    left_arm: Vec<usize>,
    right_arm: Vec<usize>,
}

/// The trunk, neck and head: one vertical chain of sections from the
/// crotch to the crown. Returns the two leg loops and the two arm holes.
fn trunk(cage: &mut Cage<'_>, shape: &[f64]) -> Result<Branches, SkinError> {
    let hips = cage.joint("Hips")?;
    let spine = cage.joint("Spine")?;
    let neck = cage.joint("Neck")?;
    let head = cage.joint("Head")?;
    let (head_axis, head_length) = cage.bone(head, shape);
    let chain = [
        cage.origin_of(hips),
        cage.origin_of(spine),
        cage.origin_of(neck),
        cage.origin_of(head),
        cage.origin_of(head) + head_axis * head_length,
    ];
    let (up, _) = cage.bone(spine, shape);
    let left = cage.kinematics.world_from_joint[hips].rotation * Vector3::x();
    let (_, pelvis_length) = cage.bone(hips, shape);
    // (segment of the chain, fraction, tilt up in degrees, joint): crotch
    // level, pelvis, trunk (the arm holes around index SHOULDER), neck,
    // head, the crown.
    let stations: [(usize, f64, f64, usize); 17] = [
        (0, -0.3, 0.0, hips),
        (0, 0.35, 0.0, hips),
        (1, 0.0, 0.0, spine),
        (1, 0.2, 0.0, spine),
        (1, 0.4, 0.0, spine),
        (1, 0.6, 0.0, spine),
        (1, 0.78, 0.0, spine),
        (1, 0.93, 0.0, spine),
        (1, 1.0, 0.0, spine),
        (2, 0.4, 0.0, neck),
        (2, 0.85, 0.0, neck),
        (3, 0.1, 0.0, head),
        (3, 0.25, 0.0, head),
        (3, 0.4, 0.0, head),
        (3, 0.55, 0.0, head),
        (3, 0.55, 35.0, head),
        (3, 0.55, 65.0, head),
    ];
    let mut rings: Vec<Vec<usize>> = Vec::with_capacity(stations.len());
    for &(segment, t, elevation, joint) in &stations {
        let centre = if t < 0.0 {
            chain[0] - up * (-t * pelvis_length)
        } else {
            along(&chain, segment, t)
        };
        let section = Section {
            centre,
            axis: up,
            reference: left,
        };
        // A tilted ring rises 5 mm above the ring before it, at least.
        let floors_m: Vec<f64> = match rings.last() {
            Some(previous) if elevation > 0.0 => previous
                .iter()
                .map(|&v| (cage.samples[v] - centre).dot(&up) + 0.005)
                .collect(),
            _ => Vec::new(),
        };
        rings.push(cage.ring_above(
            &section,
            &uniform_angles(TRUNK_RING),
            elevation.to_radians(),
            joint,
            &floors_m,
        )?);
    }
    // The crown's apex, straight up from the crown's rings' centre.
    let apex = cage.sample(
        Ray {
            origin: along(&chain, 3, 0.55),
            direction: up,
        },
        head,
    )?;
    trunk_faces(cage, &rings, apex);
    let bottom = chain[0] - up * (0.3 * pelvis_length);
    branches(cage, &rings, bottom, up, hips)
}

/// The trunk's faces between consecutive rings, but for the arm holes (the
/// 2 × 2 faces about the shoulder's left and right samples), and the
/// crown's fan.
fn trunk_faces(cage: &mut Cage<'_>, rings: &[Vec<usize>], apex: usize) {
    let hole = |k: usize, a: usize| -> bool {
        (k == SHOULDER - 1 || k == SHOULDER)
            && [LEFT, RIGHT]
                .iter()
                .any(|&side| a == side || a == (side + TRUNK_RING - 1) % TRUNK_RING)
    };
    for k in 0..rings.len() - 1 {
        for a in 0..TRUNK_RING {
            if hole(k, a) {
                continue;
            }
            let b = (a + 1) % TRUNK_RING;
            let (lower, upper) = (&rings[k], &rings[k + 1]);
            cage.faces
                .push(vec![lower[a], lower[b], upper[b], upper[a]]);
        }
    }
    if let Some(last) = rings.last() {
        let n = last.len();
        for a in 0..n {
            cage.faces.push(vec![last[a], last[(a + 1) % n], apex]);
        }
    }
}

/// The crotch (the lowest ring split into two leg loops through one sample
/// straight down from `bottom`) and the arm holes.
fn branches(
    cage: &mut Cage<'_>,
    rings: &[Vec<usize>],
    bottom: Point3<f64>,
    up: Vector3<f64>,
    hips: usize,
) -> Result<Branches, SkinError> {
    let crotch = cage.sample(
        Ray {
            origin: bottom,
            direction: -up,
        },
        hips,
    )?;
    let lowest = &rings[0];
    let mut left_leg: Vec<usize> = (FRONT..TRUNK_RING)
        .chain(0..=BACK)
        .map(|a| lowest[a])
        .collect();
    left_leg.push(crotch);
    let mut right_leg: Vec<usize> = (BACK..=FRONT).map(|a| lowest[a]).collect();
    right_leg.push(crotch);
    let hole_loop = |side: usize| -> Vec<usize> {
        let before = (side + TRUNK_RING - 1) % TRUNK_RING;
        let after = (side + 1) % TRUNK_RING;
        let (below, at, above) = (&rings[SHOULDER - 1], &rings[SHOULDER], &rings[SHOULDER + 1]);
        vec![
            below[before],
            below[side],
            below[after],
            at[after],
            above[after],
            above[side],
            above[before],
            at[before],
        ]
    };
    let (left_hole, right_hole) = (hole_loop(LEFT), hole_loop(RIGHT));
    for (name, hole) in [("LeftArm", &left_hole), ("RightArm", &right_hole)] {
        aim_hole(cage, cage.joint(name)?, up, hole)?;
    }
    Ok(Branches {
        left_leg,
        right_leg,
        left_arm: left_hole,
        right_arm: right_hole,
    })
}

/// Re-samples an arm hole's loop as the arm's root section: rays from the
/// shoulder joint across the arm, tilted 45° towards the hand, so that the
/// loop surrounds the arm wherever the trunk's rings would have met it (a
/// short upper arm, a narrow chest). The loop's order is [`trunk`]'s: below (front, side,
/// back), at, above (back, side, front), at.
fn aim_hole(
    cage: &mut Cage<'_>,
    arm: usize,
    up: Vector3<f64>,
    hole: &[usize],
) -> Result<(), SkinError> {
    let shoulder = cage.origin_of(arm);
    let along = cage.kinematics.world_from_joint[arm].rotation * Vector3::z();
    let vertical = (up - along * up.dot(&along)).unit();
    // Towards trunk index side + 1 (counter-clockwise about up).
    let outward = {
        let v = shoulder.coords - up * shoulder.coords.dot(&up);
        v.try_normalize(1e-12).unwrap_or_else(Vector3::x)
    };
    let tangent = {
        let t = up.cross(&outward);
        (t - along * t.dot(&along)).unit()
    };
    // (vertical, along the tangent) per loop vertex, on a unit circle.
    let diagonal = std::f64::consts::FRAC_1_SQRT_2;
    let offsets = [
        (-diagonal, -diagonal),
        (-1.0, 0.0),
        (-diagonal, diagonal),
        (0.0, 1.0),
        (diagonal, diagonal),
        (1.0, 0.0),
        (diagonal, -diagonal),
        (0.0, -1.0),
    ];
    for (&v, &(up_part, across)) in hole.iter().zip(&offsets) {
        let ray = Ray {
            origin: shoulder,
            // Tilted towards the hand, so that the rays across the arm's
            // root leave through the deltoid and the armpit, not the chest.
            direction: ((vertical * up_part + tangent * across).unit() + along).unit(),
        };
        cage.samples[v] = cage.cast(ray, arm)?;
    }
    Ok(())
}

/// A limb: a chain of sections from the loop where it leaves the trunk,
/// along `stations` (points on the limb's axis with their joints), closed
/// by a cap of tilted rings and an apex along the last direction.
fn limb(
    cage: &mut Cage<'_>,
    mut first: Vec<usize>,
    stations: &[(Point3<f64>, Vector3<f64>, usize)],
    cap: &[f64],
) -> Result<(), SkinError> {
    // The loop's angles about its normal, blended to uniform ones over the
    // first sections.
    let (reference, loop_angles, _) = cage.loop_angles(&mut first);
    // Sections must lie beyond the loop along the limb, or the first
    // faces fold back: drop those too near (a short upper arm, a deep
    // crotch), keeping at least the limb's last ones.
    let Some(&(root, root_direction, _)) = stations.first() else {
        return Ok(());
    };
    let reach = first
        .iter()
        .map(|&v| (cage.samples[v] - root).dot(&root_direction))
        .fold(f64::NEG_INFINITY, f64::max);
    let keep_from = stations
        .iter()
        .position(|(centre, _, _)| (centre - root).dot(&root_direction) > reach + LOOP_CLEARANCE_M)
        .unwrap_or(0)
        .min(stations.len().saturating_sub(3));
    let stations = &stations[keep_from..];
    let mut previous = first;
    let mut reference = reference;
    for (k, &(centre, direction, joint)) in stations.iter().enumerate() {
        let blend = match k {
            0 => 0.35,
            1 => 0.75,
            _ => 1.0,
        };
        // Carry the reference direction along the (bending) axis.
        reference -= direction * reference.dot(&direction);
        let section = Section {
            centre,
            axis: -direction,
            reference,
        };
        let ring = cage.ring(&section, &blend_angles(&loop_angles, blend), 0.0, joint)?;
        cage.connect(&ring, &previous);
        previous = ring;
    }
    let Some(&(centre, direction, joint)) = stations.last() else {
        return Ok(());
    };
    let section = Section {
        centre,
        axis: -direction,
        reference,
    };
    for &elevation in cap {
        let ring = cage.ring(
            &section,
            &uniform_angles(previous.len()),
            // Towards the limb's end, −axis.
            (-elevation).to_radians(),
            joint,
        )?;
        cage.connect(&ring, &previous);
        previous = ring;
    }
    let apex = cage.sample(
        Ray {
            origin: centre,
            direction,
        },
        joint,
    )?;
    cage.close(&previous, apex);
    Ok(())
}

/// Stations along a straight bone: fractions of its length.
fn bone_stations(
    cage: &Cage<'_>,
    shape: &[f64],
    joint: usize,
    fractions: &[f64],
    out: &mut Vec<(Point3<f64>, Vector3<f64>, usize)>,
) {
    let (direction, length) = cage.bone(joint, shape);
    let origin = cage.origin_of(joint);
    for &t in fractions {
        out.push((origin + direction * (t * length), direction, joint));
    }
}

fn leg(
    cage: &mut Cage<'_>,
    shape: &[f64],
    side: &str,
    leg_loop: Vec<usize>,
) -> Result<(), SkinError> {
    let thigh = cage.joint(&format!("{side}UpLeg"))?;
    let shank = cage.joint(&format!("{side}Leg"))?;
    let foot = cage.joint(&format!("{side}Foot"))?;
    let mut stations = Vec::new();
    bone_stations(
        cage,
        shape,
        thigh,
        &[0.2, 0.35, 0.55, 0.75, 0.9],
        &mut stations,
    );
    bone_stations(
        cage,
        shape,
        shank,
        &[0.1, 0.22, 0.35, 0.5, 0.72],
        &mut stations,
    );
    // The ankle: sections swept along a quadratic Bézier from the shank's
    // axis above the ankle, about the ankle, into the foot's axis.
    let (down, _) = cage.bone(shank, shape);
    let (forward, foot_length) = cage.bone(foot, shape);
    let ankle = cage.origin_of(foot);
    let reach = 0.45 * foot_length;
    let (p0, p1, p2) = (ankle - down * reach, ankle, ankle + forward * reach);
    for t in [0.0, 0.3, 0.55, 0.8, 1.0] {
        let point = p0 + (p1 - p0) * (2.0 * t * (1.0 - t)) + (p2 - p0) * (t * t);
        let tangent = ((p1 - p0) * (2.0 * (1.0 - t)) + (p2 - p1) * (2.0 * t)).unit();
        stations.push((point, tangent, if t < 0.5 { shank } else { foot }));
    }
    bone_stations(cage, shape, foot, &[0.6, 0.8], &mut stations);
    limb(cage, leg_loop, &stations, &[40.0, 70.0])
}

fn arm(
    cage: &mut Cage<'_>,
    shape: &[f64],
    side: &str,
    arm_loop: Vec<usize>,
) -> Result<(), SkinError> {
    let upper = cage.joint(&format!("{side}Arm"))?;
    let lower = cage.joint(&format!("{side}ForeArm"))?;
    let hand = cage.joint(&format!("{side}Hand"))?;
    let mut stations = Vec::new();
    bone_stations(
        cage,
        shape,
        upper,
        &[0.2, 0.35, 0.5, 0.7, 0.88],
        &mut stations,
    );
    bone_stations(
        cage,
        shape,
        lower,
        &[0.05, 0.25, 0.5, 0.75, 0.92],
        &mut stations,
    );
    bone_stations(cage, shape, hand, &[0.15, 0.45, 0.72], &mut stations);
    limb(cage, arm_loop, &stations, &[40.0, 70.0])
}

/// A polygon mesh for Catmull–Clark subdivision.
#[derive(Clone, Debug)]
struct PolyMesh {
    positions: Vec<Vector3<f64>>,
    faces: Vec<Vec<usize>>,
}

impl PolyMesh {
    /// One Catmull–Clark step on a closed mesh. New vertices: the old
    /// ones first (so that a control vertex keeps its index), then one per
    /// face, then one per edge.
    fn subdivide(&self) -> Self {
        let vertex_count = self.positions.len();
        let mut edges: HashMap<(usize, usize), usize> = HashMap::new();
        let mut edge_ends: Vec<(usize, usize)> = Vec::new();
        let mut edge_faces: Vec<Vec<usize>> = Vec::new();
        for (f, face) in self.faces.iter().enumerate() {
            for k in 0..face.len() {
                let (a, b) = (face[k], face[(k + 1) % face.len()]);
                let key = (a.min(b), a.max(b));
                let e = *edges.entry(key).or_insert_with(|| {
                    edge_ends.push(key);
                    edge_faces.push(Vec::new());
                    edge_ends.len() - 1
                });
                edge_faces[e].push(f);
            }
        }
        let face_points: Vec<Vector3<f64>> = self
            .faces
            .iter()
            .map(|face| {
                face.iter()
                    .map(|&v| self.positions[v])
                    .sum::<Vector3<f64>>()
                    / face.len() as f64
            })
            .collect();
        let edge_points: Vec<Vector3<f64>> = edge_ends
            .iter()
            .zip(&edge_faces)
            .map(|(&(a, b), faces)| {
                let ends = self.positions[a] + self.positions[b];
                let sides: Vector3<f64> = faces.iter().map(|&f| face_points[f]).sum();
                (ends + sides) / (2.0 + faces.len() as f64)
            })
            .collect();
        // Per vertex: Σ adjacent face points, Σ edge midpoints, valence.
        let mut face_sum = vec![Vector3::zeros(); vertex_count];
        let mut face_count = vec![0_usize; vertex_count];
        for (f, face) in self.faces.iter().enumerate() {
            for &v in face {
                face_sum[v] += face_points[f];
                face_count[v] += 1;
            }
        }
        let mut mid_sum = vec![Vector3::zeros(); vertex_count];
        let mut valence = vec![0_usize; vertex_count];
        for &(a, b) in &edge_ends {
            let mid = 0.5 * (self.positions[a] + self.positions[b]);
            for v in [a, b] {
                mid_sum[v] += mid;
                valence[v] += 1;
            }
        }
        let mut positions: Vec<Vector3<f64>> = (0..vertex_count)
            .map(|v| {
                let n = valence[v] as f64;
                if valence[v] == 0 || face_count[v] == 0 {
                    return self.positions[v];
                }
                let f = face_sum[v] / face_count[v] as f64;
                let r = mid_sum[v] / n;
                (f + 2.0 * r + (n - 3.0) * self.positions[v]) / n
            })
            .collect();
        let face_base = positions.len();
        positions.extend(face_points);
        let edge_base = positions.len();
        positions.extend(edge_points);
        let edge_of = |a: usize, b: usize| edge_base + edges[&(a.min(b), a.max(b))];
        let mut faces = Vec::with_capacity(self.faces.iter().map(Vec::len).sum());
        for (f, face) in self.faces.iter().enumerate() {
            let n = face.len();
            for k in 0..n {
                let (prev, this, next) = (face[(k + n - 1) % n], face[k], face[(k + 1) % n]);
                faces.push(vec![
                    this,
                    edge_of(this, next),
                    face_base + f,
                    edge_of(prev, this),
                ]);
            }
        }
        Self { positions, faces }
    }
}

/// The control net through the samples, subdivided: vertex positions and
/// triangles.
fn tessellate(
    samples: &[Point3<f64>],
    faces: &[Vec<usize>],
    config: &SkinConfig,
) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    // Unused samples (the arm holes' centres) stay in the net, unreferenced:
    // compact them away first.
    let mut used = vec![false; samples.len()];
    for face in faces {
        for &v in face {
            used[v] = true;
        }
    }
    let mut index = vec![usize::MAX; samples.len()];
    let mut targets = Vec::new();
    for (v, sample) in samples.iter().enumerate() {
        if used[v] {
            index[v] = targets.len();
            targets.push(sample.coords);
        }
    }
    let faces: Vec<Vec<usize>> = faces
        .iter()
        .map(|face| face.iter().map(|&v| index[v]).collect())
        .collect();
    let refine = |net: &PolyMesh| -> PolyMesh {
        let mut mesh = net.clone();
        for _ in 0..config.subdivision_levels {
            mesh = mesh.subdivide();
        }
        mesh
    };
    let mut net = PolyMesh {
        positions: targets.clone(),
        faces,
    };
    for _ in 0..config.interpolation_iterations {
        let refined = refine(&net);
        for (v, target) in targets.iter().enumerate() {
            net.positions[v] += target - refined.positions[v];
        }
    }
    let mesh = refine(&net);
    let triangles = mesh
        .faces
        .iter()
        .flat_map(|face| {
            let corners: Vec<u32> = face
                .iter()
                .map(|&v| u32::try_from(v).unwrap_or(u32::MAX))
                .collect();
            let length = |i: u32, j: u32| {
                (mesh.positions[i as usize] - mesh.positions[j as usize]).norm_squared()
            };
            match corners[..] {
                // A quad along its shorter diagonal.
                [a, b, c, d] if length(a, c) <= length(b, d) => vec![[a, b, c], [a, c, d]],
                [a, b, c, d] => vec![[a, b, d], [b, c, d]],
                // Triangles and other polygons (no subdivision): fans.
                _ => (1..corners.len().saturating_sub(1))
                    .map(|k| [corners[0], corners[k], corners[k + 1]])
                    .collect(),
            }
        })
        .collect();
    let positions = mesh.positions.into_iter().map(Point3::from).collect();
    (positions, triangles)
}

/// Skin weights from the joints' densities at each vertex in the bind
/// pose, smoothed over the mesh's edges, the four largest kept.
fn skin_weights(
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
    let neighbours = super::mesh::vertex_neighbours(positions.len(), triangles);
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
fn mix_by_limb_share(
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
fn strongest_influences(w: &[f64]) -> [(u16, f32); INFLUENCES] {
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
fn is_limb_joint(name: &str) -> bool {
    ["UpLeg", "Leg", "Foot", "Arm", "ForeArm", "Hand"]
        .iter()
        .any(|part| name.ends_with(part))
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

/// Grid cell of the self-intersection search, metres.
const CELL_M: f64 = 0.02;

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
    #[must_use]
    pub fn untangling_offsets(
        &self,
        model: &BodyModel,
        shape: &[f64],
        poses: &[Vec<f64>],
    ) -> FrameOffsets {
        let skin = self;
        let mut out = FrameOffsets::default();
        for pose in poses {
            let kinematics = model.forward(shape, pose);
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
        out
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::super::mesh::topology;
    use super::*;

    // Native only: two skins built and refined take over 30 s in wasm, longer
    // than the test runner's browser lets the page block.
    #[cfg(not(target_arch = "wasm32"))]
    #[test]
    fn far_faces_split_bring_every_face_within_a_centimetre_of_the_skin() {
        let (model, shape, body, refined) = standard_skin(SkinConfig::default().subdivision_levels);
        let kinematics = model.forward(&shape, &refined.bind_pose);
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
        let kinematics = model.forward(&shape, &skin.bind_pose);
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
        let kinematics = model.forward(&shape, &skin.bind_pose);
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
        let at_bind = skin.pose(&model.forward(&shape, &skin.bind_pose));
        for (a, b) in at_bind.iter().zip(&skin.positions_bind) {
            assert!((a - b).norm() < 1e-9);
        }
        // A bent left knee carries the left foot's skin with the foot and
        // leaves the right leg where it was.
        let mut pose = skin.bind_pose.clone();
        pose[model.dof_index("LeftLeg.flex").expect("knee")] = 1.2;
        let kinematics = model.forward(&shape, &pose);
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
