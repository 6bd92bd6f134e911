//! Catmull–Clark subdivision of the cage's quad mesh and its tessellation
//! into the skin's triangles.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};

use super::config::SkinConfig;

/// A polygon mesh for Catmull–Clark subdivision.
#[derive(Clone, Debug)]
pub(super) struct PolyMesh {
    pub(super) positions: Vec<Vector3<f64>>,
    pub(super) faces: Vec<Vec<usize>>,
}

impl PolyMesh {
    /// One Catmull–Clark step on a closed mesh. New vertices: the old
    /// ones first (so that a control vertex keeps its index), then one per
    /// face, then one per edge.
    pub(super) fn subdivide(&self) -> Self {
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
pub(super) fn tessellate(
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
