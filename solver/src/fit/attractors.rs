//! Stereo attractor points as observations of the fit (section 5.2, Eq. 9).
//!
//! An attractor `x` (world) is written, at every iteration, against the
//! ellipsoid whose Eq. 9 gives the smallest `|ε|` (scaled by the limb's
//! standard half width, so the nearest surface) — in the joint frame of bone
//! `j`, `u = R_jᵀ (x − p_j)` and
//!
//! ```text
//! E(u) = (u_x/ω)² + (u_y/ω)² + ((u_z − l)/l)²,   1 − E = ε
//! ```
//!
//! (`l` half the bone's length, `ω` its half width). The residual is scaled
//! by `ω₀/2` (the standard body's half width of that limb, a constant),
//! which makes it about the distance to the surface near the side of the
//! limb (`E ≈ 1 + 2d/ω`), so that one σ in metres
//! ([`AttractorObservations::sigma_m`]) weights every limb alike (Eq. 7).
//! Points with `E` above [`AttractorObservations::max_value`] for every
//! ellipsoid, and residuals beyond [`AttractorObservations::cutoff_sigma`],
//! saturate: a constant cost and no pull (outliers, and points of parts the
//! model does not have).
//!
//! Derivatives: for a DOF turning about world axis `a` through `p`,
//! `∂u/∂θ = −R_jᵀ (a × (x − p))`; for a root translation `e`,
//! `∂u/∂t = −R_jᵀ e`; for an offset's shape value, `−R_jᵀ` times the
//! offset's world direction — the negatives of a point fixed at `u`
//! ([`BodyModel::point_jacobian`]); and `E` depends on the bone's own length
//! and width directly.

use nalgebra::{Point3, Vector3};

use super::{BodyState, ObservationType, Residual};
use crate::body::{BodyModel, Kinematics};

/// The residual, in σ, of a point beyond [`AttractorObservations::max_value`]
/// of every ellipsoid (where no cutoff is narrower).
const SATURATED_FAR_SIGMA: f64 = 30.0;

/// 3-D surface points (from stereo) with their σ.
#[derive(Clone, Copy, Debug)]
pub struct AttractorObservations<'a> {
    /// The points, world frame, metres.
    pub points: &'a [Point3<f64>],
    /// A-priori σ of a point's distance to the surface, metres.
    pub sigma_m: f64,
    /// Points whose smallest Eq. 9 value exceeds this are left out.
    pub max_value: f64,
    /// Residuals beyond this many σ saturate there: an outlier costs the same
    /// wherever it lies and pulls nothing (a redescending rule: start wide,
    /// then narrow it as the fit settles, see [`fit_annealed`]).
    pub cutoff_sigma: f64,
}

/// Fits with attractors in stages of narrowing outlier cutoffs
/// (`cutoffs_sigma`, widest first), each stage starting from the last.
///
/// # Errors
/// As [`super::fit`].
pub fn fit_annealed(
    model: &BodyModel,
    start: &BodyState,
    observations: &AttractorObservations<'_>,
    others: &[&dyn ObservationType],
    cutoffs_sigma: &[f64],
    config: &super::FitConfig,
) -> Result<super::FitSolution, super::FitError> {
    let mut state = start.clone();
    let mut last = None;
    for &cutoff in cutoffs_sigma {
        let stage = AttractorObservations {
            cutoff_sigma: cutoff,
            ..*observations
        };
        let mut all: Vec<&dyn ObservationType> = vec![&stage];
        all.extend_from_slice(others);
        let solution = super::fit(model, &state, &all, config)?;
        state = solution.state.clone();
        last = Some(solution);
    }
    match last {
        Some(solution) => Ok(solution),
        None => super::fit(model, start, &[observations], config),
    }
}

impl AttractorObservations<'_> {
    /// The ellipsoid (joint) with the smallest Eq. 9 value for `point`, with
    /// the point in its frame and the value.
    fn nearest(
        model: &BodyModel,
        shape: &[f64],
        kinematics: &Kinematics,
        point: &Point3<f64>,
    ) -> Option<(usize, Point3<f64>, f64)> {
        // The smallest |ε| of Eq. 9, in distance (scaled by the limb's
        // standard half width): the surface nearest the point.
        let distance = |j: usize, value: f64| {
            (1.0 - value).abs() * model.standard_shape[model.joints[j].width]
        };
        (0..model.joints.len())
            .map(|j| {
                let local = kinematics.world_from_joint[j].inverse_transform_point(point);
                (j, local, model.ellipsoid(shape, j, &local))
            })
            .filter(|(_, _, value)| value.is_finite())
            .min_by(|a, b| distance(a.0, a.2).total_cmp(&distance(b.0, b.2)))
    }
}

impl ObservationType for AttractorObservations<'_> {
    fn name(&self) -> &'static str {
        "attractors"
    }

    fn residuals(
        &self,
        model: &BodyModel,
        state: &BodyState,
        kinematics: &Kinematics,
        out: &mut Vec<Residual>,
    ) {
        let n_pose = model.dofs.len();
        let shape = &state.shape;
        for point in self.points {
            let Some((j, u, value)) = Self::nearest(model, shape, kinematics, point) else {
                continue;
            };
            if value > self.max_value {
                out.push(Residual {
                    value: -self.cutoff_sigma.min(SATURATED_FAR_SIGMA),
                    gradient: Vec::new(),
                });
                continue;
            }
            let joint = &model.joints[j];
            let half_length = 0.5 * shape[joint.length];
            let half_width = shape[joint.width];
            // A constant weight per limb (its standard half width), so that
            // the cost is Eq. 9's with Eq. 7's weights.
            let scale = 0.5 * model.standard_shape[joint.width] / self.sigma_m;
            // ∂E/∂u.
            let d_e_du = Vector3::new(
                2.0 * u.x / (half_width * half_width),
                2.0 * u.y / (half_width * half_width),
                2.0 * (u.z - half_length) / (half_length * half_length),
            );
            // ∂u/∂state = −R_jᵀ ∂x_fixed/∂state for a point fixed at u.
            let fixed = model.point_jacobian(kinematics, j, &u);
            let to_local = kinematics.world_from_joint[j].rotation.inverse();
            let mut gradient = Vec::new();
            // The model value f = E (the residual is scale · (1 − f)), so the
            // gradient entries are scale · ∂E/∂s.
            for k in 0..n_pose {
                let column = Vector3::new(
                    fixed.d_pose[(0, k)],
                    fixed.d_pose[(1, k)],
                    fixed.d_pose[(2, k)],
                );
                if column != Vector3::zeros() {
                    let d = -d_e_du.dot(&(to_local * column));
                    gradient.push((k, scale * d));
                }
            }
            let mut shape_gradient = vec![0.0; shape.len()];
            for (q, slot) in shape_gradient.iter_mut().enumerate() {
                let column = Vector3::new(
                    fixed.d_shape[(0, q)],
                    fixed.d_shape[(1, q)],
                    fixed.d_shape[(2, q)],
                );
                if column != Vector3::zeros() {
                    *slot -= d_e_du.dot(&(to_local * column));
                }
            }
            // E's own dependence on the bone's length (l = L/2) and width.
            let z_over_l = u.z / half_length;
            shape_gradient[joint.length] +=
                0.5 * 2.0 * (z_over_l - 1.0) * (-u.z / (half_length * half_length));
            shape_gradient[joint.width] += -2.0 * (u.x * u.x + u.y * u.y) / half_width.powi(3);
            for (q, d) in shape_gradient.into_iter().enumerate() {
                if d != 0.0 {
                    gradient.push((n_pose + q, scale * d));
                }
            }
            let residual = scale * (1.0 - value);
            if residual.abs() > self.cutoff_sigma {
                // Saturated: an outlier costs the same wherever it is, so
                // that pushing points beyond the cutoff gains nothing.
                out.push(Residual {
                    value: self.cutoff_sigma.copysign(residual),
                    gradient: Vec::new(),
                });
                continue;
            }
            out.push(Residual {
                value: residual,
                gradient,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn the_residual_gradient_matches_central_differences() {
        let model = BodyModel::standard();
        let mut state = BodyState::standard(&model);
        for (k, value) in state.pose.iter_mut().enumerate() {
            *value = 0.2 * (k as f64 * 0.7).sin();
        }
        let point = [Point3::new(0.12, -0.03, -0.35)];
        let observations = AttractorObservations {
            points: &point,
            sigma_m: 0.003,
            max_value: f64::INFINITY,
            cutoff_sigma: f64::INFINITY,
        };
        let residual_at = |state: &BodyState| {
            let mut out = Vec::new();
            observations.residuals(
                &model,
                state,
                &model.forward(&state.shape, &state.pose),
                &mut out,
            );
            out.remove(0)
        };
        let analytic = residual_at(&state);
        let n_pose = model.dofs.len();
        let h = 1e-6;
        for index in 0..n_pose + model.standard_shape.len() {
            let (mut plus, mut minus) = (state.clone(), state.clone());
            if index < n_pose {
                plus.pose[index] += h;
                minus.pose[index] -= h;
            } else {
                plus.shape[index - n_pose] += h;
                minus.shape[index - n_pose] -= h;
            }
            // The gradient is the model's, the negative of the residual's.
            let numeric = -(residual_at(&plus).value - residual_at(&minus).value) / (2.0 * h);
            let found = analytic
                .gradient
                .iter()
                .find(|(i, _)| *i == index)
                .map_or(0.0, |(_, d)| *d);
            assert!(
                (numeric - found).abs() < 1e-4 * (1.0 + found.abs()),
                "state {index}: numeric {numeric} analytic {found}"
            );
        }
    }
}
