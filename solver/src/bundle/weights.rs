//! The robust weighting of the residuals: Huber's loss with a scale
//! estimated with the fit, IRLS far from the minimum and Newton's Hessian
//! near it; the residuals of an estimate and their cost.

use nalgebra::{Matrix2, Vector2};

use super::problem::{Block, BundleConfig, BundleProblem, Estimate, Observation};
use crate::camera::Camera;
use crate::lsq::robust::Loss;

/// Inverse variances and the robust threshold.
///
/// The Huber threshold is `huber_threshold` times the larger of the
/// a-priori σ and the robust σ of the current residuals (their median
/// length over `√(2 ln 2)`, that of a 2-D normal), after Huber's proposal 2
/// of estimating the scale with the fit: from a start whose residuals are
/// all large, a threshold at the a-priori σ would down-weight every
/// observation and the first steps would solve a distorted problem.
///
/// Far from the minimum each residual beyond the threshold enters the
/// normal equations with its IRLS weight `ρ' = h / s` (Ceres' choice for
/// a loss with `ρ'' < 0`); that fixed point converges only linearly, at the
/// share of each point's information that comes from such residuals. Near
/// the minimum (`newton`) they enter with Newton's Hessian of the Huber
/// cost instead, `ρ' Jᵀ (I − r̂ r̂ᵀ) J` (the cone has no curvature along the
/// residual): the last iterations then converge quadratically. Far from
/// it that Hessian lets large residuals pull freely, so it waits until a
/// step lowers the cost by less than [`NEAR_MINIMUM`].
pub(super) struct Weights {
    pub(super) image: f64,
    /// `√image`, the whitening of a residual inside the threshold.
    pub(super) image_root: f64,
    pub(super) bar: f64,
    /// Huber threshold on a residual's length, a-priori σ.
    pub(super) huber: f64,
    pub(super) newton: bool,
}

impl Weights {
    pub(super) fn new(config: &BundleConfig) -> Self {
        Self {
            image: 1.0 / (config.image_sigma_px * config.image_sigma_px),
            image_root: 1.0 / config.image_sigma_px,
            bar: 1.0 / (config.bar_length_sigma_m * config.bar_length_sigma_m),
            huber: config.huber_threshold,
            newton: false,
        }
    }

    /// The threshold at `residuals`' robust scale, never below the
    /// configured one.
    pub(super) fn adapt(&mut self, residuals: &Residuals, config: &BundleConfig) {
        self.huber = config.huber_threshold * residuals.robust_scale().max(1.0);
    }

    /// The square root `R` of the 2 × 2 weight `H = RᵀR` of image residual
    /// `e` (pixels) in the normal equations, and the scalar weight of its
    /// gradient `ρ'/σ²`. `R` whitens the residual's Jacobian rows, so that
    /// every term of the normal equations is a product of whitened rows:
    /// `R = √w I` inside the threshold, `R = √w (I − r̂ r̂ᵀ)` beyond it with
    /// Newton's Hessian (a projection: `RᵀR = w (I − r̂ r̂ᵀ)`).
    pub(super) fn image_weights(&self, e: &Vector2<f64>) -> (Matrix2<f64>, f64) {
        let s2 = e.norm_squared() * self.image;
        if s2 <= self.huber * self.huber {
            // Inside the threshold (most residuals): no square roots.
            return (Matrix2::identity() * self.image_root, self.image);
        }
        let weight = self.image * self.huber(s2).1;
        let root = weight.sqrt();
        if !self.newton || s2.sqrt() <= self.huber {
            return (Matrix2::identity() * root, weight);
        }
        let radial = e / e.norm();
        (
            (Matrix2::identity() - radial * radial.transpose()) * root,
            weight,
        )
    }

    /// Huber's `ρ(s²)` for a residual of `s` σ, and its IRLS weight `ρ'`.
    pub(super) fn huber(&self, s2: f64) -> (f64, f64) {
        let loss = Loss::Huber {
            threshold: self.huber,
        };
        (loss.rho(s2), loss.weight(s2))
    }
}

/// `(u, v)` measured minus projected, pixels, through the cameras'
/// projectors; `None` behind the camera.
pub(super) fn residual_px(
    projectors: &[crate::camera::Projector<'_>],
    estimate: &Estimate,
    observation: &Observation,
) -> Option<Vector2<f64>> {
    let projected = projectors[observation.camera].project(&estimate.points[observation.point])?;
    Some(observation.uv_px - projected)
}

/// Every observation's `(u, v)` measured minus projected, pixels; `None`
/// behind the camera.
pub(super) fn residuals_px(
    problem: &BundleProblem,
    estimate: &Estimate,
) -> Vec<Option<Vector2<f64>>> {
    let projectors: Vec<_> = estimate.cameras.iter().map(Camera::projector).collect();
    problem
        .observations
        .iter()
        .map(|o| residual_px(&projectors, estimate, o))
        .collect()
}

/// RMS per coordinate of one camera's active image residuals (those of
/// [`residuals_px`]).
pub(super) fn image_rms_px(
    problem: &BundleProblem,
    residuals: &[Option<Vector2<f64>>],
    active: &[bool],
    camera: usize,
) -> f64 {
    let (sum, count) = problem
        .observations
        .iter()
        .zip(residuals)
        .zip(active)
        .filter(|((o, _), a)| **a && o.camera == camera)
        .filter_map(|((_, r), _)| *r)
        .fold((0.0, 0_usize), |(s, n), r| (s + r.norm_squared(), n + 1));
    (sum / (2 * count.max(1)) as f64).sqrt()
}

/// The residuals of one estimate: each active image residual's squared
/// length in a-priori σ² (infinite behind a camera), the weighted bar-length
/// cost, and the RMS of the image residuals per coordinate, pixels.
pub(super) struct Residuals {
    pub(super) image_s2: Vec<f64>,
    pub(super) bar_cost: f64,
    pub(super) rms_px: f64,
}

impl Residuals {
    pub(super) fn of(
        problem: &BundleProblem,
        estimate: &Estimate,
        blocks: &[Block],
        active: &[bool],
        weights: &Weights,
    ) -> Self {
        let projectors: Vec<_> = estimate.cameras.iter().map(Camera::projector).collect();
        let image_residuals = problem
            .observations
            .iter()
            .zip(active)
            .filter(|(_, a)| **a)
            .map(|(o, _)| residual_px(&projectors, estimate, o));
        Self::from_image_residuals(image_residuals, problem, estimate, blocks, weights)
    }

    /// [`Self::of`] with the active image residuals given (`None` behind a
    /// camera).
    pub(super) fn from_image_residuals(
        image_residuals: impl Iterator<Item = Option<Vector2<f64>>>,
        problem: &BundleProblem,
        estimate: &Estimate,
        blocks: &[Block],
        weights: &Weights,
    ) -> Self {
        let mut image_s2 = Vec::with_capacity(problem.observations.len());
        let mut squared_px = 0.0;
        for residual in image_residuals {
            let s2 = residual.map_or(f64::INFINITY, |r| {
                let r2 = r.norm_squared();
                squared_px += r2;
                r2 * weights.image
            });
            image_s2.push(s2);
        }
        let mut bar_cost = 0.0;
        for block in blocks.iter().filter(|b| b.active) {
            if let (Some(_), [Some(a), Some(b)]) = (block.bar, block.points) {
                let e = problem.bar_length_m - (estimate.points[a] - estimate.points[b]).norm();
                bar_cost += e * e * weights.bar;
            }
        }
        let rms_px = (squared_px / (2 * image_s2.len().max(1)) as f64).sqrt();
        Self {
            image_s2,
            bar_cost,
            rms_px,
        }
    }

    /// The robust cost: image terms through Huber at `weights`' threshold,
    /// bar terms squared; infinite when a point is behind a camera.
    pub(super) fn cost(&self, weights: &Weights) -> f64 {
        self.image_s2
            .iter()
            .map(|&s2| {
                if s2.is_finite() {
                    weights.huber(s2).0
                } else {
                    f64::INFINITY
                }
            })
            .sum::<f64>()
            + self.bar_cost
    }

    /// The robust σ of the image residuals, a-priori σ: their median length
    /// over `√(2 ln 2)`.
    pub(super) fn robust_scale(&self) -> f64 {
        let lengths: Vec<f64> = self.image_s2.iter().map(|s2| s2.sqrt()).collect();
        median(lengths) / (2.0 * std::f64::consts::LN_2).sqrt()
    }
}

/// The median (0 for none).
pub(super) fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let middle = values.len() / 2;
    *values.select_nth_unstable_by(middle, f64::total_cmp).1
}
