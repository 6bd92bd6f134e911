//! Checks of a triangle mesh: closed (watertight) and free of
//! self-intersections, with vertex normals for shading.
//!
//! A mesh is closed when every edge is shared by exactly two triangles that
//! run along it in opposite directions (a consistently oriented 2-manifold
//! without boundary); the skin is one closed surface of genus 0, so its
//! Euler characteristic `V − E + F` is 2. Self-intersections are found by
//! testing each edge of a triangle against the triangles near it (a uniform
//! grid of cells); triangles sharing a vertex are neighbours on the surface
//! and are not tested against each other.

use std::collections::{HashMap, HashSet};

use nalgebra::{Point3, Vector3};

/// What [`topology`] finds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topology {
    /// Vertices used by some triangle.
    pub vertices: usize,
    /// Distinct edges.
    pub edges: usize,
    /// Triangles.
    pub triangles: usize,
    /// Edges not shared by exactly two triangles (a hole's rim, or a fin).
    pub open_or_nonmanifold_edges: usize,
    /// Edges whose two triangles run along it the same way (flipped).
    pub misoriented_edges: usize,
    /// Connected pieces.
    pub components: usize,
}

impl Topology {
    /// `V − E + F`: 2 for one closed surface of genus 0.
    #[must_use]
    pub fn euler_characteristic(&self) -> i64 {
        let count = |n: usize| i64::try_from(n).unwrap_or(i64::MAX);
        count(self.vertices) - count(self.edges) + count(self.triangles)
    }

    /// One closed, consistently oriented surface of genus 0.
    #[must_use]
    pub fn is_closed_sphere(&self) -> bool {
        self.open_or_nonmanifold_edges == 0
            && self.misoriented_edges == 0
            && self.components == 1
            && self.euler_characteristic() == 2
    }
}

/// The mesh's edges, orientation and pieces.
#[must_use]
pub fn topology(triangles: &[[u32; 3]]) -> Topology {
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    let mut vertices = HashSet::new();
    for t in triangles {
        for k in 0..3 {
            *directed.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            vertices.insert(t[k]);
        }
    }
    let mut undirected: HashMap<(u32, u32), (usize, usize)> = HashMap::new();
    for (&(a, b), &count) in &directed {
        let entry = undirected.entry((a.min(b), a.max(b))).or_insert((0, 0));
        if a < b {
            entry.0 += count;
        } else {
            entry.1 += count;
        }
    }
    let open = undirected
        .values()
        .filter(|&&(forward, backward)| forward + backward != 2)
        .count();
    let misoriented = undirected
        .values()
        .filter(|&&(forward, backward)| forward + backward == 2 && forward != 1)
        .count();
    Topology {
        vertices: vertices.len(),
        edges: undirected.len(),
        triangles: triangles.len(),
        open_or_nonmanifold_edges: open,
        misoriented_edges: misoriented,
        components: components(triangles),
    }
}

/// Union–find's root of `v`, compressing the path.
fn find(parent: &mut HashMap<u32, u32>, v: u32) -> u32 {
    let mut root = v;
    while let Some(&p) = parent.get(&root) {
        if p == root {
            break;
        }
        root = p;
    }
    let mut current = v;
    while current != root {
        let next = parent.get(&current).copied().unwrap_or(root);
        parent.insert(current, root);
        current = next;
    }
    root
}

/// Connected pieces, by union–find over the triangles' vertices.
fn components(triangles: &[[u32; 3]]) -> usize {
    let mut parent: HashMap<u32, u32> = HashMap::new();
    for t in triangles {
        for &v in t {
            parent.entry(v).or_insert(v);
        }
        let a = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = find(&mut parent, v);
            if a != b {
                parent.insert(b, a);
            }
        }
    }
    let keys: Vec<u32> = parent.keys().copied().collect();
    keys.into_iter()
        .map(|v| find(&mut parent, v))
        .collect::<HashSet<_>>()
        .len()
}

/// Whether segment `p–q` crosses triangle `a b c` (Möller–Trumbore; a
/// segment in the triangle's plane does not count).
fn segment_crosses(
    p: &Point3<f64>,
    q: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> bool {
    let direction = q - p;
    let (e1, e2) = (b - a, c - a);
    let h = direction.cross(&e2);
    let det = e1.dot(&h);
    if det.abs() < 1e-18 {
        return false;
    }
    let inv = 1.0 / det;
    let s = p - a;
    let u = inv * s.dot(&h);
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let qv = s.cross(&e1);
    let v = inv * direction.dot(&qv);
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = inv * e2.dot(&qv);
    (0.0..=1.0).contains(&t)
}

/// Pairs of triangles (not sharing a vertex) that intersect, found through
/// a grid of cells `cell_m` wide.
#[must_use]
pub fn self_intersections(
    positions: &[Point3<f64>],
    triangles: &[[u32; 3]],
    cell_m: f64,
) -> Vec<(usize, usize)> {
    intersections_of_active(positions, triangles, cell_m, None)
}

/// [`self_intersections`] restricted to the pairs with at least one
/// triangle marked in `active` (all of them when `None`): after a repair
/// that moved a few vertices, only the triangles touching them can cross
/// anew, and the grid holds only the cells those reach.
#[must_use]
pub fn intersections_of_active(
    positions: &[Point3<f64>],
    triangles: &[[u32; 3]],
    cell_m: f64,
    active: Option<&[bool]>,
) -> Vec<(usize, usize)> {
    let is_active = |index: usize| active.is_none_or(|a| a.get(index).copied().unwrap_or(false));
    #[allow(
        clippy::cast_possible_truncation,
        reason = "cell indices of a body-sized mesh"
    )]
    let cell = |x: f64| (x / cell_m).floor() as i64;
    let cells_of = |t: &[u32; 3]| {
        let (mut low, mut high) = (positions[t[0] as usize], positions[t[0] as usize]);
        for &v in &t[1..] {
            let p = positions[v as usize];
            low = low.inf(&p);
            high = high.sup(&p);
        }
        (cell(low.x)..=cell(high.x)).flat_map(move |i| {
            (cell(low.y)..=cell(high.y))
                .flat_map(move |j| (cell(low.z)..=cell(high.z)).map(move |k| (i, j, k)))
        })
    };
    // The active triangles' cells first; the others join only those.
    let mut grid: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (index, t) in triangles.iter().enumerate() {
        if is_active(index) {
            for key in cells_of(t) {
                grid.entry(key).or_default().push(index);
            }
        }
    }
    if active.is_some() {
        for (index, t) in triangles.iter().enumerate() {
            if !is_active(index) {
                for key in cells_of(t) {
                    if let Some(list) = grid.get_mut(&key) {
                        list.push(index);
                    }
                }
            }
        }
    }
    let mut tested = HashSet::new();
    let mut found = Vec::new();
    for list in grid.values() {
        for (n, &i) in list.iter().enumerate() {
            for &j in &list[n + 1..] {
                let (ti, tj) = (&triangles[i], &triangles[j]);
                if !(is_active(i) || is_active(j))
                    || ti.iter().any(|v| tj.contains(v))
                    || !tested.insert((i.min(j), i.max(j)))
                {
                    continue;
                }
                let crosses = |edges: &[u32; 3], face: &[u32; 3]| {
                    (0..3).any(|k| {
                        segment_crosses(
                            &positions[edges[k] as usize],
                            &positions[edges[(k + 1) % 3] as usize],
                            &positions[face[0] as usize],
                            &positions[face[1] as usize],
                            &positions[face[2] as usize],
                        )
                    })
                };
                if crosses(ti, tj) || crosses(tj, ti) {
                    found.push((i.min(j), i.max(j)));
                }
            }
        }
    }
    found.sort_unstable();
    found
}

/// Per vertex of a mesh of `vertex_count` vertices, the vertices it shares
/// an edge with, in increasing order (corners beyond `vertex_count` are
/// left out).
#[must_use]
pub fn vertex_neighbours(vertex_count: usize, triangles: &[[u32; 3]]) -> Vec<Vec<usize>> {
    let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); vertex_count];
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k] as usize, t[(k + 1) % 3] as usize);
            if a < vertex_count && b < vertex_count {
                neighbours[a].push(b);
                neighbours[b].push(a);
            }
        }
    }
    for list in &mut neighbours {
        list.sort_unstable();
        list.dedup();
    }
    neighbours
}

/// Area-weighted vertex normals (unit, outward for counter-clockwise
/// triangles).
#[must_use]
pub fn vertex_normals(positions: &[Point3<f64>], triangles: &[[u32; 3]]) -> Vec<Vector3<f64>> {
    let mut normals = vec![Vector3::zeros(); positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|v| positions[v as usize]);
        let n = (b - a).cross(&(c - a));
        for &v in t {
            normals[v as usize] += n;
        }
    }
    normals
        .into_iter()
        .map(|n| n.try_normalize(1e-30).unwrap_or_else(Vector3::z))
        .collect()
}

/// The mesh's volume, m³ (positive for an outward-oriented closed mesh).
#[must_use]
pub fn volume_m3(positions: &[Point3<f64>], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| positions[v as usize].coords);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}

#[cfg(test)]
pub(crate) mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    /// A tetrahedron, outward.
    pub(crate) fn tetrahedron() -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        (
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
    }

    #[test]
    fn a_tetrahedron_is_closed_and_a_missing_face_is_found() {
        let (positions, triangles) = tetrahedron();
        let closed = topology(&triangles);
        assert!(closed.is_closed_sphere(), "{closed:?}");
        assert!((volume_m3(&positions, &triangles) - 1.0 / 6.0).abs() < 1e-12);
        let open = topology(&triangles[..3]);
        assert_eq!(open.open_or_nonmanifold_edges, 3);
        let mut flipped = triangles.clone();
        flipped[3] = [1, 3, 2];
        assert_eq!(topology(&flipped).misoriented_edges, 3);
    }

    #[test]
    fn crossing_triangles_are_found_and_neighbours_are_not() {
        let (mut positions, mut triangles) = tetrahedron();
        assert!(self_intersections(&positions, &triangles, 0.5).is_empty());
        // A separate triangle piercing the face x + y + z = 1.
        positions.extend([
            Point3::new(0.3, 0.3, -0.5),
            Point3::new(0.3, 0.3, 2.0),
            Point3::new(0.35, 0.2, 0.3),
        ]);
        triangles.push([4, 5, 6]);
        let found = self_intersections(&positions, &triangles, 0.5);
        assert!(
            found.contains(&(0, 4)) && found.contains(&(3, 4)),
            "{found:?}"
        );
        // Restricted to active triangles: the pairs with one of them, no
        // more; none when only a triangle that crosses nothing is active.
        let mut active = vec![false; triangles.len()];
        active[3] = true;
        let with_face = intersections_of_active(&positions, &triangles, 0.5, Some(&active));
        assert_eq!(with_face, vec![(3, 4)]);
        active[3] = false;
        active[4] = true;
        let with_piercer = intersections_of_active(&positions, &triangles, 0.5, Some(&active));
        assert_eq!(with_piercer, found);
        let mut only_tetrahedron = vec![true; triangles.len()];
        only_tetrahedron[4] = false;
        let among_faces =
            intersections_of_active(&positions, &triangles, 0.5, Some(&only_tetrahedron[..2]));
        assert_eq!(among_faces, vec![(0, 4)]);
    }
}
