//! Refinement of the skin towards the metaball surface: the deviation of
//! vertices and faces, far faces split, and vertices snapped to the
//! surface without making the mesh cross itself.

use std::collections::HashMap;

use nalgebra::Point3;

use super::config::CELL_M;
use crate::body::Kinematics;
use crate::body::metaballs::{MetaballBody, THRESHOLD};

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
pub(super) const FRACTIONS: [f64; 4] = [1.0, 0.5, 0.25, 0.0];

/// How near the implicit surface `snap_without_crossings` brings a
/// vertex, metres.
pub const SNAP_TOLERANCE_M: f64 = 0.004;

/// Rounds of [`snap_without_crossings`] before it gives up moving any
/// vertex.
pub(super) const MAX_SNAP_ROUNDS: usize = 10;

impl Deviation {
    /// RMS and largest of `distances` (metres).
    pub(super) fn of(distances: impl ExactSizeIterator<Item = f64>) -> Self {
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
pub(super) fn deviation(
    body: &MetaballBody,
    kinematics: &Kinematics,
    positions: &[Point3<f64>],
) -> Deviation {
    Deviation::of(positions.iter().map(|x| {
        body.distance_to_skin_m(kinematics, x, MAX_DEVIATION_M)
            .unwrap_or(MAX_DEVIATION_M)
    }))
}

/// A triangle's centre.
pub(super) fn centre(positions: &[Point3<f64>], triangle: &[u32; 3]) -> Point3<f64> {
    let [a, b, c] = triangle.map(|v| positions[v as usize].coords);
    Point3::from((a + b + c) / 3.0)
}

/// How far a triangle's centre lies from the implicit surface: the nearer
/// of the skin points along the field's gradient line and along the face's
/// normal through it (each bounds the true distance from above; in a
/// crease the gradient line can run along the skin where the normal meets
/// it), capped at [`MAX_DEVIATION_M`].
pub(super) fn face_distance_m(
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
pub(super) const MAX_REFINE_ROUNDS: usize = 4;

/// The edges of a far face that [`split_edges`] splits: at least this share
/// of the face's longest.
pub(super) const LONG_EDGE_SHARE: f64 = 0.5;

/// The refinement splits the far faces only while they are fewer than one
/// in this many: a few slivers and creases, not a lumpy body's every bump
/// (whose splits would multiply the build's time).
pub(super) const MAX_FAR_SHARE: usize = 100;

/// The shortest edge [`split_edges`] splits, metres: a face this small that
/// is still far from the implicit surface sits in a crease the snap could
/// not follow without folding, and splitting it again only multiplies such
/// faces.
pub(super) const MIN_SPLIT_EDGE_M: f64 = 0.01;

/// The faces farther than [`FACE_TOLERANCE_M`] from the implicit surface,
/// among those with a vertex from `first_new` on (after a split, the others
/// are as near as they were). The first-order distance `|F − T| / |∇F|` at
/// the centre picks the candidates (most faces are far nearer); those are
/// measured exactly.
pub(super) fn far_faces(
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
pub(super) fn split_edges(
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
pub(super) struct Snap {
    pub(super) targets: Vec<Point3<f64>>,
    pub(super) levels: Vec<usize>,
    /// Whether the vertices where it put them cross nowhere (it gave up on
    /// the last new ones otherwise, and their start may cross).
    pub(super) crossing_free: bool,
}

impl Snap {
    /// The vertices where the snap has put them.
    pub(super) fn positions(&self, spline: &[Point3<f64>]) -> Vec<Point3<f64>> {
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
pub(super) fn snap_without_crossings(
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
        let crossings = crate::body::mesh::intersections_of_active(
            &positions,
            triangles,
            CELL_M,
            moving.as_deref(),
        );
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
pub(super) fn has_vertex_from(t: &[u32; 3], first: usize) -> bool {
    t.iter().any(|&v| v as usize >= first)
}

/// The cap of the measured deviation (and of the search for the implicit
/// surface from a vertex), metres.
pub(super) const MAX_DEVIATION_M: f64 = 0.08;
