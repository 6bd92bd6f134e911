//! The normal equations `JᵀWJ δ = JᵀWe` of the adjustment in the block
//! form of the module documentation (`U`, `W`, `V` and the gradient), from
//! whitened Jacobian rows; and the gradient alone, for a chord step.

use nalgebra::{DMatrix, Point3, SMatrix, SVector, Vector3};

use super::problem::{Block, BlockMatrix, BlockVector, BundleProblem, Estimate, Layout};
use super::weights::Weights;
use crate::camera::Camera;

/// The linearised system at the current estimate, `P` unknowns per camera.
pub(super) struct Normals<const P: usize> {
    pub(super) u: Vec<SMatrix<f64, P, P>>,
    pub(super) g_camera: Vec<SVector<f64, P>>,
    pub(super) v: Vec<BlockMatrix>,
    pub(super) g_block: Vec<BlockVector>,
    /// Per block, per camera slot (parallel to `Block::cameras`), flat:
    /// block `b`'s start is `w_start[b]`.
    pub(super) w: Vec<SMatrix<f64, P, 6>>,
    pub(super) w_start: Vec<usize>,
}

/// What a linearisation reads besides the estimate: the problem, its
/// blocks and active observations, the layout of the unknowns, the weights.
#[derive(Clone, Copy)]
pub(super) struct Linearisation<'a> {
    pub(super) problem: &'a BundleProblem,
    pub(super) blocks: &'a [Block],
    pub(super) active: &'a [bool],
    pub(super) layout: &'a Layout,
    pub(super) weights: &'a Weights,
}

/// Builds the normal equations at `estimate`; `recycled`, an earlier
/// system, lends its memory.
pub(super) fn linearise<const P: usize>(
    linearisation: Linearisation<'_>,
    estimate: &Estimate,
    recycled: Option<Normals<P>>,
) -> Normals<P> {
    let Linearisation {
        problem,
        blocks,
        active,
        layout,
        weights,
    } = linearisation;
    let camera_count = problem.cameras.len();
    let mut w_start = Vec::with_capacity(blocks.len() + 1);
    let mut total = 0;
    for block in blocks {
        w_start.push(total);
        total += block.cameras.len();
    }
    w_start.push(total);
    // `W` is most of the system's memory: the last system's is written
    // over (each half where an observation first reaches it, not zero-filled
    // first), and only the halves no observation reached are zeroed at the
    // end.
    let mut w_written = vec![[false; 2]; total];
    let mut w = recycled.map(|normals| normals.w).unwrap_or_default();
    w.resize_with(total, SMatrix::<f64, P, 6>::zeros);
    let mut normals = Normals::<P> {
        u: vec![SMatrix::<f64, P, P>::zeros(); camera_count],
        g_camera: vec![SVector::<f64, P>::zeros(); camera_count],
        v: vec![BlockMatrix::zeros(); blocks.len()],
        g_block: vec![BlockVector::zeros(); blocks.len()],
        w,
        w_start,
    };
    // Each camera's whitened Jacobian rows `R J_camera`, as the columns of
    // a `P × 2m` matrix: `U = Σ Jᵀ H J` is then one matrix product per
    // camera instead of a rank-2 update per observation.
    let mut views = vec![0_usize; camera_count];
    for (observation, _) in problem.observations.iter().zip(active).filter(|(_, a)| **a) {
        views[observation.camera] += 1;
    }
    let projectors: Vec<_> = estimate.cameras.iter().map(Camera::projector).collect();
    let mut whitened_rows: Vec<Vec<f64>> = views
        .iter()
        .map(|&count| Vec::with_capacity(2 * P * count))
        .collect();
    for (observation, _) in problem.observations.iter().zip(active).filter(|(_, a)| **a) {
        let (block_index, slot) = layout.slot_of_point[observation.point];
        let block = &blocks[block_index];
        if !block.active {
            continue;
        }
        let Some(projection) = projectors[observation.camera]
            .project_with_jacobians(&estimate.points[observation.point])
        else {
            continue;
        };
        let e = observation.uv_px - projection.uv_px;
        let (root, weight) = weights.image_weights(&e);
        let weighted_e = [e.x * weight, e.y * weight];
        let c = observation.camera;
        // Plain arrays from here: these few products per observation are
        // most of the linearisation, and fixed loops over arrays compile
        // to straight vector code where nalgebra's generic products do not.
        let jacobian = free_jacobian::<P>(&layout.columns[c], &projection);
        let d_point = projection.d_point;
        let mut whitened = [[0.0; P]; 2];
        let mut whitened_point = [[0.0; 3]; 2];
        for row in 0..2 {
            let (r0, r1) = (root[(row, 0)], root[(row, 1)]);
            for slot in 0..P {
                whitened[row][slot] = r0 * jacobian[0][slot] + r1 * jacobian[1][slot];
            }
            for axis in 0..3 {
                whitened_point[row][axis] = r0 * d_point[(0, axis)] + r1 * d_point[(1, axis)];
            }
        }
        whitened_rows[c].extend_from_slice(&whitened[0]);
        whitened_rows[c].extend_from_slice(&whitened[1]);
        let g_camera = &mut normals.g_camera[c];
        for slot in 0..P {
            g_camera[slot] += jacobian[0][slot] * weighted_e[0] + jacobian[1][slot] * weighted_e[1];
        }
        // W's columns of this point: `(R J_camera)ᵀ (R J_point)`.
        let entry = normals.w_start[block_index] + block.cameras.binary_search(&c).unwrap_or(0);
        let first_write = !w_written[entry][slot];
        w_written[entry][slot] = true;
        let w_columns = &mut normals.w[entry].as_mut_slice()[3 * slot * P..(3 * slot + 3) * P];
        for (axis, column) in w_columns.chunks_exact_mut(P).enumerate() {
            let (a0, a1) = (whitened_point[0][axis], whitened_point[1][axis]);
            for (i, value) in column.iter_mut().enumerate() {
                let term = whitened[0][i] * a0 + whitened[1][i] * a1;
                *value = if first_write { term } else { *value + term };
            }
        }
        let v = &mut normals.v[block_index];
        let g_block = &mut normals.g_block[block_index];
        for i in 0..3 {
            for j in 0..3 {
                v[(3 * slot + i, 3 * slot + j)] += whitened_point[0][i] * whitened_point[0][j]
                    + whitened_point[1][i] * whitened_point[1][j];
            }
            g_block[3 * slot + i] +=
                d_point[(0, i)] * weighted_e[0] + d_point[(1, i)] * weighted_e[1];
        }
    }
    for (u, rows) in normals.u.iter_mut().zip(&whitened_rows) {
        *u = gram::<P>(rows);
    }
    add_bar_terms(&mut normals, problem, estimate, blocks, weights);
    hold_what_nothing_observed(&mut normals, blocks, &w_written);
    normals
}

/// Each bar's length observation into its block's `V` and `g`; the
/// identity for a lone point's unused half.
fn add_bar_terms<const P: usize>(
    normals: &mut Normals<P>,
    problem: &BundleProblem,
    estimate: &Estimate,
    blocks: &[Block],
    weights: &Weights,
) {
    for (index, block) in blocks.iter().enumerate() {
        if !block.active {
            continue;
        }
        if let Some((j, e)) = bar_term(problem, estimate, block) {
            normals.v[index] += j * j.transpose() * weights.bar;
            normals.g_block[index] += j * (e * weights.bar);
        } else {
            normals.v[index]
                .fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&nalgebra::Matrix3::identity());
        }
    }
}

/// `A Aᵀ` for the `P × m` column-major `A` in `rows`, as one matrix product.
fn gram<const P: usize>(rows: &[f64]) -> SMatrix<f64, P, P> {
    let m = rows.len() / P;
    if m == 0 {
        return SMatrix::zeros();
    }
    let a = nalgebra::DMatrixView::from_slice(rows, P, m);
    // Aᵀ without a copy: the same column-major data with swapped strides.
    let a_transpose = nalgebra::DMatrixView::from_slice_with_strides(rows, m, P, P, 1);
    let mut product = DMatrix::<f64>::zeros(P, P);
    product.gemm(1.0, &a, &a_transpose, 0.0);
    SMatrix::<f64, P, P>::from_iterator(product.iter().copied())
}

/// The free columns of a projection's `[∂/∂pose | ∂/∂interior]`, row by
/// row, `P` wide (unused slots zero).
fn free_jacobian<const P: usize>(
    columns: &[usize],
    projection: &crate::camera::Projection,
) -> [[f64; P]; 2] {
    let mut jacobian = [[0.0; P]; 2];
    for (slot, &k) in columns.iter().enumerate() {
        for (row, values) in jacobian.iter_mut().enumerate() {
            values[slot] = if k < 6 {
                projection.d_pose[(row, k)]
            } else {
                projection.d_interior[(row, k - 6)]
            };
        }
    }
    jacobian
}

/// A bar block's length observation: its Jacobian with respect to the
/// block's six unknowns `(dᵀ, −dᵀ)` and its residual `L − |A − B|`, metres;
/// `None` for a lone point.
fn bar_term(
    problem: &BundleProblem,
    estimate: &Estimate,
    block: &Block,
) -> Option<(BlockVector, f64)> {
    let (Some(_), [Some(a), Some(b)]) = (block.bar, block.points) else {
        return None;
    };
    let (length, d) = bar_length_with_jacobian(&estimate.points[a], &estimate.points[b]);
    let mut j = BlockVector::zeros();
    j.fixed_rows_mut::<3>(0).copy_from(&d);
    j.fixed_rows_mut::<3>(3).copy_from(&(-d));
    Some((j, problem.bar_length_m - length))
}

impl Linearisation<'_> {
    /// The gradient half `Jᵀ W e` of the normal equations at `estimate`, per
    /// camera and per block, for a step with a held system: the projections'
    /// Jacobians without the products that build `U`, `W` and `V`.
    pub(super) fn gradient<const P: usize>(
        &self,
        estimate: &Estimate,
    ) -> (Vec<SVector<f64, P>>, Vec<BlockVector>) {
        let mut g_camera = vec![SVector::<f64, P>::zeros(); estimate.cameras.len()];
        let mut g_block = vec![BlockVector::zeros(); self.blocks.len()];
        let projectors: Vec<_> = estimate.cameras.iter().map(Camera::projector).collect();
        for (observation, _) in self
            .problem
            .observations
            .iter()
            .zip(self.active)
            .filter(|(_, a)| **a)
        {
            let (block_index, slot) = self.layout.slot_of_point[observation.point];
            if !self.blocks[block_index].active {
                continue;
            }
            let c = observation.camera;
            let Some(projection) =
                projectors[c].project_with_jacobians(&estimate.points[observation.point])
            else {
                continue;
            };
            let e = observation.uv_px - projection.uv_px;
            let weighted_e = e * self.weights.image_weights(&e).1;
            let jacobian = free_jacobian::<P>(&self.layout.columns[c], &projection);
            for (slot, value) in g_camera[c].iter_mut().enumerate() {
                *value += jacobian[0][slot] * weighted_e.x + jacobian[1][slot] * weighted_e.y;
            }
            let mut g_view = g_block[block_index].fixed_rows_mut::<3>(3 * slot);
            g_view += projection.d_point.transpose() * weighted_e;
        }
        for (block, g) in self.blocks.iter().zip(&mut g_block) {
            if !block.active {
                *g = BlockVector::zeros();
            } else if let Some((j, e)) = bar_term(self.problem, estimate, block) {
                *g += j * (e * self.weights.bar);
            }
        }
        (g_camera, g_block)
    }
}

/// The rest of the system: zero where no observation reached `W`, and
/// identity blocks (no coupling) for the blocks left out.
fn hold_what_nothing_observed<const P: usize>(
    normals: &mut Normals<P>,
    blocks: &[Block],
    w_written: &[[bool; 2]],
) {
    for (w, written) in normals.w.iter_mut().zip(w_written) {
        for (half, &written) in written.iter().enumerate() {
            if !written {
                w.fixed_view_mut::<P, 3>(0, 3 * half).fill(0.0);
            }
        }
    }
    for (index, block) in blocks.iter().enumerate() {
        if !block.active {
            normals.v[index] = BlockMatrix::identity();
            normals.g_block[index] = BlockVector::zeros();
            let range = normals.w_start[index]..normals.w_start[index + 1];
            for w in &mut normals.w[range] {
                *w = SMatrix::<f64, P, 6>::zeros();
            }
        }
    }
}

/// `|A − B|` and its derivative with respect to `A`, `d = (A − B)/|A − B|`
/// (that with respect to `B` is `−d`).
pub(super) fn bar_length_with_jacobian(a: &Point3<f64>, b: &Point3<f64>) -> (f64, Vector3<f64>) {
    let difference = a - b;
    let length = difference.norm().max(f64::MIN_POSITIVE);
    (length, difference / length)
}
