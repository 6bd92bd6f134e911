//! The intrinsics and the board poses refined together: Levenberg–Marquardt
//! on the corners' reprojection errors ([`crate::lsq::minimise`]).
//!
//! The unknowns are the free interior parameters of this crate's camera
//! model ([`crate::camera::INTERIOR_PARAMETERS`]; by default `c`, `u0`,
//! `v0`, `k1`, `k2`, `p1`, `p2` and the affinity `b1`, with `k3` and the
//! shear held at zero as Pose2Sim holds OpenCV's `k3`) and, per view, the
//! camera's pose in the board's frame, a rotation increment in the camera
//! frame and a translation in the board's, as [`crate::camera::Projection`]
//! differentiates them. The residual of a corner is `observed − projected`
//! in pixels, two per corner, each of σ 1 px; after the fit the covariance
//! of the unknowns is `σ̂² (JᵀJ)⁻¹` with `σ̂²` the residual variance.

use nalgebra::{DMatrix, DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::camera::{Camera, INTERIOR_PARAMETERS, Interior, WorldFromCamera};
use crate::lsq::{LmConfig, Problem, Termination, dense_step, minimise};

/// The state: one interior and a pose per view (board ← camera).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct BoardState {
    pub(super) interior: Interior,
    pub(super) board_from_camera: Vec<Isometry3<f64>>,
}

/// Corners of every view: board points (metres, `z = 0`) and pixels.
pub(super) struct BoardProblem<'a> {
    pub(super) board_m: &'a [Point3<f64>],
    pub(super) views_px: &'a [Vec<nalgebra::Point2<f64>>],
    /// Indices into [`INTERIOR_PARAMETERS`] that are adjusted.
    pub(super) free_interior: Vec<usize>,
    pub(super) image_size: (u32, u32),
}

/// Residuals (pixels) and their Jacobian rows, or `None` where a corner
/// falls behind its camera.
pub(super) struct Evaluated {
    residuals: DVector<f64>,
    jacobian: DMatrix<f64>,
}

impl BoardProblem<'_> {
    fn unknowns(&self) -> usize {
        self.free_interior.len() + 6 * self.views_px.len()
    }

    fn camera(&self, interior: &Interior, pose: &Isometry3<f64>) -> Camera {
        Camera {
            name: String::new(),
            width_px: self.image_size.0,
            height_px: self.image_size.1,
            interior: *interior,
            world_from_camera: WorldFromCamera(*pose),
        }
    }

    /// Per view, the RMS reprojection error of `state`, pixels.
    pub(super) fn view_rms_px(&self, evaluated: &Evaluated) -> Vec<f64> {
        let per_view = 2 * self.board_m.len();
        evaluated
            .residuals
            .as_slice()
            .chunks(per_view)
            .map(|r| (r.iter().map(|v| v * v).sum::<f64>() / (r.len() / 2).max(1) as f64).sqrt())
            .collect()
    }

    /// `σ̂² (JᵀJ)⁻¹`'s diagonal for the free interior parameters, as
    /// standard deviations (`None` where singular).
    pub(super) fn interior_sigmas(&self, evaluated: &Evaluated) -> Option<Vec<f64>> {
        let rows = evaluated.residuals.len();
        let unknowns = self.unknowns();
        let dof = rows.checked_sub(unknowns).filter(|&d| d > 0)?;
        let variance = evaluated.residuals.norm_squared() / dof as f64;
        let normal = evaluated.jacobian.transpose() * &evaluated.jacobian;
        let inverse = normal.cholesky()?.inverse();
        Some(
            (0..self.free_interior.len())
                .map(|k| (variance * inverse[(k, k)]).sqrt())
                .collect(),
        )
    }
}

impl Problem for BoardProblem<'_> {
    type State = BoardState;
    type Evaluation = Option<Evaluated>;
    type Normals = (DMatrix<f64>, DVector<f64>);

    fn evaluate(&self, state: &BoardState) -> Option<Evaluated> {
        let rows = 2 * self.board_m.len() * self.views_px.len();
        let mut residuals = DVector::zeros(rows);
        let mut jacobian = DMatrix::zeros(rows, self.unknowns());
        let n_interior = self.free_interior.len();
        for (v, (pose, observed)) in state
            .board_from_camera
            .iter()
            .zip(self.views_px)
            .enumerate()
        {
            let camera = self.camera(&state.interior, pose);
            let projector = camera.projector();
            for (k, (point, seen)) in self.board_m.iter().zip(observed).enumerate() {
                let projection = projector.project_with_jacobians(point)?;
                let row = 2 * (v * self.board_m.len() + k);
                residuals[row] = seen.x - projection.uv_px.x;
                residuals[row + 1] = seen.y - projection.uv_px.y;
                for (column, &parameter) in self.free_interior.iter().enumerate() {
                    jacobian[(row, column)] = projection.d_interior[(0, parameter)];
                    jacobian[(row + 1, column)] = projection.d_interior[(1, parameter)];
                }
                for c in 0..6 {
                    jacobian[(row, n_interior + 6 * v + c)] = projection.d_pose[(0, c)];
                    jacobian[(row + 1, n_interior + 6 * v + c)] = projection.d_pose[(1, c)];
                }
            }
        }
        Some(Evaluated {
            residuals,
            jacobian,
        })
    }

    fn cost(&self, evaluation: &Option<Evaluated>) -> f64 {
        evaluation
            .as_ref()
            .map_or(f64::INFINITY, |e| e.residuals.norm_squared())
    }

    fn linearise(&mut self, _state: &BoardState, evaluation: &Option<Evaluated>) -> Self::Normals {
        let n = self.unknowns();
        evaluation.as_ref().map_or_else(
            || (DMatrix::zeros(n, n), DVector::zeros(n)),
            |e| {
                let transposed = e.jacobian.transpose();
                (&transposed * &e.jacobian, transposed * &e.residuals)
            },
        )
    }

    fn propose(
        &mut self,
        state: &BoardState,
        (h, g): &Self::Normals,
        lambda: f64,
    ) -> Option<(BoardState, f64)> {
        let (step, predicted) = dense_step(h, g, lambda)?;
        let mut next = state.clone();
        let mut interior = next.interior.to_array();
        for (k, &parameter) in self.free_interior.iter().enumerate() {
            interior[parameter] += step[k];
        }
        next.interior = Interior::from_array(interior);
        let n_interior = self.free_interior.len();
        for (v, pose) in next.board_from_camera.iter_mut().enumerate() {
            let delta = step.fixed_rows::<6>(n_interior + 6 * v);
            pose.rotation *=
                UnitQuaternion::from_scaled_axis(Vector3::new(delta[0], delta[1], delta[2]));
            pose.translation = Translation3::from(
                pose.translation.vector + Vector3::new(delta[3], delta[4], delta[5]),
            );
        }
        Some((next, predicted))
    }

    fn tolerance(&self, _cost: f64) -> f64 {
        1e-12
    }
}

/// The refined state, its evaluation, iterations and how it ended.
pub(super) fn refine(
    problem: &mut BoardProblem<'_>,
    start: BoardState,
    max_iterations: usize,
) -> (BoardState, Option<Evaluated>, usize, Termination) {
    let minimum = minimise(
        problem,
        start,
        &LmConfig {
            max_iterations,
            ..LmConfig::default()
        },
    );
    (
        minimum.state,
        minimum.evaluation,
        minimum.iterations,
        minimum.termination,
    )
}

/// The index of interior parameter `name` in [`INTERIOR_PARAMETERS`].
pub(super) fn interior_index(name: &str) -> Option<usize> {
    INTERIOR_PARAMETERS.iter().position(|p| *p == name)
}
