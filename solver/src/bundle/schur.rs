//! The blocks eliminated: the reduced camera system `S = U − W V⁻¹ Wᵀ`
//! (Schur complement), its damped factorisation, the back-substitution of
//! the blocks, and the step applied to the estimate.

use nalgebra::{DMatrix, DVector, SMatrix, SVector, UnitQuaternion, Vector3};

use super::normals::Normals;
use super::problem::{Block, BlockMatrix, BlockVector, CameraVector, Estimate, Layout};
use crate::camera::Interior;

/// A step of the unknowns: per camera, per block.
pub(super) struct Step {
    pub(super) cameras: Vec<CameraVector>,
    pub(super) blocks: Vec<BlockVector>,
}

/// Blocks per matrix product of the Schur update: 64 blocks of 27 camera
/// unknowns are 81 KiB of `Y`, which stays in cache.
const SCHUR_BATCH_BLOCKS: usize = 64;

/// The reduced camera system `S` and its right-hand side, with damping
/// `λ` applied as `λ · diag` to `U` and every `V_b`; with each block's
/// `L⁻¹` (`V_b⁻¹ = L⁻ᵀ L⁻¹`) for the back-substitution.
///
/// `S` has a row per free camera unknown ([`Layout::offsets`]): the slots a
/// camera does not use would only add rows of zeros to every product.
/// Per block, with `V_b = L Lᵀ` and `Y_b = W_b L⁻ᵀ` (the block's `W` with
/// a row per camera unknown, zero for the cameras that do not see it),
/// `S −= Y_b Y_bᵀ` and `g −= Y_b (L⁻¹ g_b)`. The `Y_b` of a batch of blocks
/// stand side by side, so that the update is one matrix product (the
/// `matrixmultiply` kernels of nalgebra, vectorised for the CPU they run
/// on) instead of many small ones.
fn reduced_system<const P: usize>(
    normals: &Normals<P>,
    blocks: &[Block],
    layout: &Layout,
    damping: f64,
) -> Option<(DMatrix<f64>, DVector<f64>, Vec<BlockMatrix>)> {
    let n = layout.unknowns;
    let mut s = DMatrix::<f64>::zeros(n, n);
    let mut rhs = DVector::<f64>::zeros(n);
    for (c, u) in normals.u.iter().enumerate() {
        let (offset, free) = (layout.offsets[c], layout.columns[c].len());
        let mut u = u.view((0, 0), (free, free)).clone_owned();
        for k in 0..free {
            u[(k, k)] += damping * u[(k, k)].clamp(1e-6, 1e32);
        }
        s.view_mut((offset, offset), (free, free)).copy_from(&u);
        rhs.rows_mut(offset, free)
            .copy_from(&normals.g_camera[c].rows(0, free));
    }
    let mut y_batch = DMatrix::<f64>::zeros(n, 6 * SCHUR_BATCH_BLOCKS);
    let mut h_batch = DVector::<f64>::zeros(6 * SCHUR_BATCH_BLOCKS);
    let mut filled = 0;
    let mut l_inverses = Vec::with_capacity(blocks.len());
    for (index, block) in blocks.iter().enumerate() {
        let mut v = normals.v[index];
        for k in 0..6 {
            v[(k, k)] += damping * v[(k, k)].clamp(1e-6, 1e32);
        }
        let l_inverse = cholesky_factor_inverse(&v)?;
        let ws = &normals.w[normals.w_start[index]..normals.w_start[index + 1]];
        let columns = &mut y_batch.as_mut_slice()[6 * filled * n..6 * (filled + 1) * n];
        // Every camera's rows are written: `Y_b` of the cameras that see the
        // block, zero for the others (usually none: zeroing all first cost
        // as much as the rest of this loop).
        let mut seen = block.cameras.iter().zip(ws).peekable();
        for (c, &offset) in layout.offsets.iter().enumerate() {
            let free = layout.columns[c].len();
            match seen.peek() {
                Some(&(&seen_by, w)) if seen_by == c => {
                    times_lower_transpose(w, free, &l_inverse, columns, n, offset);
                    seen.next();
                }
                _ => {
                    for column in columns.chunks_exact_mut(n) {
                        column[offset..offset + free].fill(0.0);
                    }
                }
            }
        }
        h_batch
            .fixed_rows_mut::<6>(6 * filled)
            .copy_from(&(l_inverse * normals.g_block[index]));
        l_inverses.push(l_inverse);
        filled += 1;
        if filled == SCHUR_BATCH_BLOCKS {
            subtract_batch(&mut s, &mut rhs, &y_batch, &h_batch, filled);
            filled = 0;
        }
    }
    subtract_batch(&mut s, &mut rhs, &y_batch, &h_batch, filled);
    Some((s, rhs, l_inverses))
}

/// `S −= Y Yᵀ`, `g −= Y h` over the first `filled` blocks of a batch.
fn subtract_batch(
    s: &mut DMatrix<f64>,
    rhs: &mut DVector<f64>,
    y_batch: &DMatrix<f64>,
    h_batch: &DVector<f64>,
    filled: usize,
) {
    if filled == 0 {
        return;
    }
    let (n, columns) = (y_batch.nrows(), 6 * filled);
    let y = y_batch.columns(0, columns);
    // Yᵀ without a copy: the same column-major data read with swapped strides.
    let y_transpose = nalgebra::DMatrixView::from_slice_with_strides(
        &y_batch.as_slice()[..n * columns],
        columns,
        n,
        n,
        1,
    );
    s.gemm(-1.0, &y, &y_transpose, 1.0);
    rhs.gemv(-1.0, &y, &h_batch.rows(0, columns), 1.0);
}

/// `Y = W L⁻ᵀ` for a lower-triangular `L⁻¹`: column `k` is
/// `Σ_{m ≤ k} L⁻¹[k, m] · W[:, m]`. Its first `free` rows are written to
/// rows `offset…` of the six `n`-long columns in `y` (column-major, a
/// block's columns of the batch). The product is formed at the fixed size
/// `P`, which the compiler vectorises, and then copied.
fn times_lower_transpose<const P: usize>(
    w: &SMatrix<f64, P, 6>,
    free: usize,
    l_inverse: &BlockMatrix,
    y: &mut [f64],
    n: usize,
    offset: usize,
) {
    let mut product = SMatrix::<f64, P, 6>::zeros();
    for k in 0..6 {
        let mut column = w.column(0) * l_inverse[(k, 0)];
        for m in 1..=k {
            column += w.column(m) * l_inverse[(k, m)];
        }
        product.set_column(k, &column);
    }
    for (column, values) in y
        .chunks_exact_mut(n)
        .zip(product.as_slice().chunks_exact(P))
    {
        column[offset..offset + free].copy_from_slice(&values[..free]);
    }
}

/// `L⁻¹` of the Cholesky factor `V = L Lᵀ` of a 6 × 6 block (fixed loops:
/// the blocks are many and small); `None` unless positive definite.
pub(super) fn cholesky_factor_inverse(v: &BlockMatrix) -> Option<BlockMatrix> {
    let mut l = BlockMatrix::zeros();
    for j in 0..6 {
        let mut diagonal = v[(j, j)];
        for k in 0..j {
            diagonal -= l[(j, k)] * l[(j, k)];
        }
        if !(diagonal > 0.0 && diagonal.is_finite()) {
            return None;
        }
        let pivot = diagonal.sqrt();
        l[(j, j)] = pivot;
        for i in j + 1..6 {
            let mut value = v[(i, j)];
            for k in 0..j {
                value -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = value / pivot;
        }
    }
    // Forward substitution of the identity, column by column.
    let mut inverse = BlockMatrix::zeros();
    for column in 0..6 {
        for i in column..6 {
            let mut value = if i == column { 1.0 } else { 0.0 };
            for k in column..i {
                value -= l[(i, k)] * inverse[(k, column)];
            }
            inverse[(i, column)] = value / l[(i, i)];
        }
    }
    Some(inverse)
}

/// A damped system, factored: the Cholesky factor of the reduced camera
/// system and each block's `L⁻¹`.
pub(super) struct Factored {
    pub(super) reduced: nalgebra::linalg::Cholesky<f64, nalgebra::Dyn>,
    pub(super) l_inverses: Vec<BlockMatrix>,
}

/// Solves one damped step, with the factored system and the decrease the
/// Gauss–Newton model predicts for it; `None` when a system is not
/// positive definite.
pub(super) fn solve_step<const P: usize>(
    normals: &Normals<P>,
    blocks: &[Block],
    layout: &Layout,
    damping: f64,
) -> Option<(Step, Factored, f64)> {
    let (s, rhs, l_inverses) = reduced_system(normals, blocks, layout, damping)?;
    let factored = Factored {
        reduced: s.cholesky()?,
        l_inverses,
    };
    let step = back_substitute(normals, &factored, &normals.g_block, blocks, layout, &rhs)?;
    let predicted = predicted_decrease(normals, layout, &step, damping);
    Some((step, factored, predicted))
}

/// The decrease `2 gᵀδ − δᵀHδ` the Gauss–Newton model predicts for the step
/// `δ` of the system damped by `λD` (`D` the clamped diagonal of
/// [`reduced_system`]): as `Hδ = g − λDδ`, it is `gᵀδ + λ δᵀDδ`, with no
/// product by `H`.
fn predicted_decrease<const P: usize>(
    normals: &Normals<P>,
    layout: &Layout,
    step: &Step,
    damping: f64,
) -> f64 {
    let diagonal = |value: f64| damping * value.clamp(1e-6, 1e32);
    let mut decrease = 0.0;
    for (c, columns) in layout.columns.iter().enumerate() {
        for (slot, &k) in columns.iter().enumerate() {
            let delta = step.cameras[c][k];
            decrease +=
                delta * (normals.g_camera[c][slot] + diagonal(normals.u[c][(slot, slot)]) * delta);
        }
    }
    for ((delta, g), v) in step.blocks.iter().zip(&normals.g_block).zip(&normals.v) {
        for k in 0..6 {
            decrease += delta[k] * (g[k] + diagonal(v[(k, k)]) * delta[k]);
        }
    }
    decrease
}

/// The step of a held system (the normals and factors of an earlier
/// estimate) for the gradient at the current one: `S δ_cam = g_cam −
/// Σ W_b V_b⁻¹ g_b` with the held `S`, `W` and `V`, then the blocks.
pub(super) fn solve_held<const P: usize>(
    normals: &Normals<P>,
    factored: &Factored,
    blocks: &[Block],
    layout: &Layout,
    (g_camera, g_block): &(Vec<SVector<f64, P>>, Vec<BlockVector>),
) -> Option<Step> {
    let mut rhs = DVector::<f64>::zeros(layout.unknowns);
    for (c, g) in g_camera.iter().enumerate() {
        let (offset, free) = (layout.offsets[c], layout.columns[c].len());
        rhs.rows_mut(offset, free).copy_from(&g.rows(0, free));
    }
    for (index, block) in blocks.iter().enumerate() {
        let l_inverse = &factored.l_inverses[index];
        let h = l_inverse.tr_mul(&(l_inverse * g_block[index]));
        let ws = &normals.w[normals.w_start[index]..normals.w_start[index + 1]];
        for (w, &c) in ws.iter().zip(&block.cameras) {
            let (offset, free) = (layout.offsets[c], layout.columns[c].len());
            let coupled = w * h;
            let mut rows = rhs.rows_mut(offset, free);
            rows -= coupled.rows(0, free);
        }
    }
    back_substitute(normals, factored, g_block, blocks, layout, &rhs)
}

/// The cameras' step from the reduced system's right-hand side `rhs`, and
/// each block's `δ_b = V_b⁻¹ (g_b − W_bᵀ δ_cam)`.
fn back_substitute<const P: usize>(
    normals: &Normals<P>,
    factored: &Factored,
    g_block: &[BlockVector],
    blocks: &[Block],
    layout: &Layout,
    rhs: &DVector<f64>,
) -> Option<Step> {
    let delta = factored.reduced.solve(rhs);
    if !delta.iter().all(|v| v.is_finite()) {
        return None;
    }
    let compact: Vec<SVector<f64, P>> = (0..normals.u.len())
        .map(|c| {
            let (offset, free) = (layout.offsets[c], layout.columns[c].len());
            let mut step = SVector::<f64, P>::zeros();
            step.rows_mut(0, free).copy_from(&delta.rows(offset, free));
            step
        })
        .collect();
    let blocks_step = blocks
        .iter()
        .enumerate()
        .map(|(index, block)| {
            let mut g = g_block[index];
            let ws = &normals.w[normals.w_start[index]..normals.w_start[index + 1]];
            for (slot, &c) in block.cameras.iter().enumerate() {
                g -= ws[slot].transpose() * compact[c];
            }
            let l_inverse = &factored.l_inverses[index];
            l_inverse.tr_mul(&(l_inverse * g))
        })
        .collect();
    let cameras = compact
        .iter()
        .zip(&layout.columns)
        .map(|(step, columns)| {
            let mut full = CameraVector::zeros();
            for (slot, &k) in columns.iter().enumerate() {
                full[k] = step[slot];
            }
            full
        })
        .collect();
    Some(Step {
        cameras,
        blocks: blocks_step,
    })
}

/// The estimate moved by `step`.
pub(super) fn apply_step(estimate: &Estimate, blocks: &[Block], step: &Step) -> Estimate {
    let mut next = estimate.clone();
    for (camera, delta) in next.cameras.iter_mut().zip(&step.cameras) {
        let pose = &mut camera.world_from_camera.0;
        let rotation_step =
            UnitQuaternion::from_scaled_axis(Vector3::new(delta[0], delta[1], delta[2]));
        pose.rotation *= rotation_step;
        pose.translation.vector += Vector3::new(delta[3], delta[4], delta[5]);
        let mut interior = camera.interior.to_array();
        for (value, d) in interior.iter_mut().zip(delta.fixed_rows::<10>(6).iter()) {
            *value += d;
        }
        camera.interior = Interior::from_array(interior);
    }
    for (block, delta) in blocks.iter().zip(&step.blocks) {
        if !block.active {
            continue;
        }
        for (slot, point) in block.points.iter().enumerate() {
            if let Some(point) = point {
                next.points[*point] += delta.fixed_rows::<3>(3 * slot).into_owned();
            }
        }
    }
    next
}

/// `S⁻¹` at the solution (undamped), for the camera parameters' precision.
pub(super) fn camera_covariance<const P: usize>(
    normals: &Normals<P>,
    blocks: &[Block],
    layout: &Layout,
) -> Option<DMatrix<f64>> {
    let (s, _, _) = reduced_system(normals, blocks, layout, 0.0)?;
    s.cholesky().map(|c| c.inverse())
}
