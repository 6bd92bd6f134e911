//! Refinement of the metaballs against observations of the skin: after the
//! layered model is initialised from the fitted simplified one
//! ([`MetaballBody::standard`]), each metaball's thickness scale `s_i` is
//! adjusted so that the skin passes through observed surface points
//! (stereo attractors, or markers' skin points) in the poses they were seen
//! in — the step the paper's follow-up work takes from the ellipsoid fit to
//! the complete model.
//!
//! ## Residuals
//!
//! For an observed point `x_k` (world, in a pose with joint frames `K_k`),
//! `r_k = (F(x_k; s) − T) / (g_k σ)`, with `g_k = |∇_x F(x_k)|` taken at the
//! start of each iteration: to first order the signed distance of the point
//! from the skin over its σ. The unknowns are `u_i = ln s_i` (a scale stays
//! positive), so `∂r_k/∂u_i = s_i ∂f_i/∂s_i (x_k) / (g_k σ)`
//! ([`super::metaballs::Metaball::density_by_thickness`]), tested against
//! central differences. A weak prior `u_i / σ_u` holds metaballs no point
//! sees at their start. Gauss–Newton with Levenberg–Marquardt damping;
//! residuals beyond [`RefineConfig::huber_threshold`] are down-weighted by
//! Huber's loss (wrong matches), and points more than
//! [`RefineConfig::reject_m`] from the skin at the end are reported as
//! rejected.

use nalgebra::{DMatrix, DVector, Point3};
use thiserror::Error;

use super::Kinematics;
use super::metaballs::{MetaballBody, THRESHOLD};
use crate::lsq::robust::Loss;
use crate::lsq::{LmConfig, Problem, Termination, dense_step, minimise};

/// Surface points seen in one pose.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoints<'a> {
    /// The pose's joint frames.
    pub kinematics: &'a Kinematics,
    /// Points on the skin, world metres.
    pub points: &'a [Point3<f64>],
}

/// Settings of the refinement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineConfig {
    /// σ of a surface point across the skin, metres (stereo's depth
    /// precision).
    pub sigma_m: f64,
    /// σ of the prior on `ln s_i` (0.3: a metaball may grow or shrink by
    /// about a third before the prior weighs as much as one point).
    pub prior_sigma: f64,
    /// Huber's threshold, in σ.
    pub huber_threshold: f64,
    /// Gauss–Newton iterations at most.
    pub max_iterations: usize,
    /// A point farther than this from the refined skin is reported as
    /// rejected, metres.
    pub reject_m: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            sigma_m: 0.003,
            prior_sigma: 0.3,
            huber_threshold: 2.0,
            max_iterations: 20,
            reject_m: 0.015,
        }
    }
}

/// What the refinement did.
#[derive(Clone, Debug, PartialEq)]
pub struct RefineReport {
    /// Iterations run.
    pub iterations: usize,
    /// RMS distance of the points from the skin before, metres (first
    /// order, `|F − T| / |∇F|`), over the points kept at the end.
    pub rms_before_m: f64,
    /// The same after.
    pub rms_after_m: f64,
    /// Points farther than [`RefineConfig::reject_m`] from the refined skin
    /// (wrong matches), or where no metaball reaches.
    pub rejected: usize,
    /// Points used.
    pub points: usize,
    /// How the adjustment ended.
    pub termination: Termination,
}

/// Why the refinement could not run.
#[derive(Debug, Error, PartialEq)]
pub enum RefineError {
    /// No point lies within any metaball's reach.
    #[error("none of the {0} points lies within reach of a metaball")]
    NoPointsInReach(usize),
    /// The settings are not usable.
    #[error("σ ({0} m) and the prior's σ must be positive")]
    Settings(f64),
}

/// One point's residual and its gradient with respect to `ln s`.
struct Row {
    residual: f64,
    gradient: Vec<(usize, f64)>,
}

/// `r = (F − T) / (g σ)` for the point, with `g` given, and `∂r/∂u_i`.
fn row(body: &MetaballBody, kinematics: &Kinematics, point: &Point3<f64>, scale: f64) -> Row {
    let mut value = 0.0;
    let mut gradient = Vec::new();
    for (i, (ball, local)) in body
        .in_joint_frames(&kinematics.world_from_joint, point)
        .enumerate()
    {
        let f = ball.density(&local);
        if f > 0.0 {
            value += f;
            gradient.push((
                i,
                ball.thickness * ball.density_by_thickness(&local) / scale,
            ));
        }
    }
    Row {
        residual: (value - THRESHOLD) / scale,
        gradient,
    }
}

/// `g σ` of a point, or `None` where no metaball reaches.
fn point_scale(
    body: &MetaballBody,
    kinematics: &Kinematics,
    point: &Point3<f64>,
    sigma: f64,
) -> Option<f64> {
    let (_, gradient) = body.field_gradient(kinematics, point);
    let g = gradient.norm();
    (g > 1e-9).then_some(g * sigma)
}

impl MetaballBody {
    /// Adjusts each metaball's thickness so that the skin passes through
    /// the observed points (see the module documentation).
    ///
    /// # Errors
    /// No point within reach of a metaball, or settings that are not
    /// positive ([`RefineError`]).
    pub fn refine_thickness(
        &mut self,
        observations: &[SurfacePoints<'_>],
        config: &RefineConfig,
    ) -> Result<RefineReport, RefineError> {
        if !(config.sigma_m > 0.0 && config.prior_sigma > 0.0) {
            return Err(RefineError::Settings(config.sigma_m));
        }
        let total: usize = observations.iter().map(|o| o.points.len()).sum();
        let start: Vec<f64> = self.metaballs.iter().map(|b| b.thickness.ln()).collect();
        let in_reach = observations
            .iter()
            .flat_map(|o| o.points.iter().map(move |p| (o, p)))
            .filter(|(o, p)| point_scale(self, o.kinematics, p, 1.0).is_some())
            .count();
        if in_reach == 0 {
            return Err(RefineError::NoPointsInReach(total));
        }
        let before = self.clone();
        let mut problem = ThicknessProblem {
            observations,
            config,
            start: &start,
        };
        let minimum = minimise(
            &mut problem,
            self.clone(),
            &LmConfig {
                max_iterations: config.max_iterations,
                initial_damping: 1e-3,
                max_refusals: 10,
                extrapolate_convergence: false,
            },
        );
        *self = minimum.state;
        let iterations = minimum.iterations;
        let (rms_after_m, kept) = distance_rms(self, observations, config);
        // The "before" figure over the same points the refined skin keeps.
        let (rms_before_m, _) = distance_rms(&before, observations, config);
        Ok(RefineReport {
            iterations,
            rms_before_m,
            rms_after_m,
            rejected: total - kept,
            points: total,
            termination: minimum.termination,
        })
    }
}

/// The thicknesses (as `u = ln t`, through the body) as a problem of the
/// least-squares core.
struct ThicknessProblem<'a> {
    observations: &'a [SurfacePoints<'a>],
    config: &'a RefineConfig,
    /// `u₀`, the prior's centre.
    start: &'a [f64],
}

impl Problem for ThicknessProblem<'_> {
    type State = MetaballBody;
    type Evaluation = f64;
    type Normals = (DMatrix<f64>, DVector<f64>);

    fn evaluate(&self, body: &MetaballBody) -> f64 {
        cost(body, self.observations, self.config, self.start)
    }

    fn cost(&self, evaluation: &f64) -> f64 {
        *evaluation
    }

    fn linearise(&mut self, body: &MetaballBody, _cost: &f64) -> Self::Normals {
        normal_equations(body, self.observations, self.config, self.start)
    }

    fn propose(
        &mut self,
        body: &MetaballBody,
        (normal, rhs): &Self::Normals,
        lambda: f64,
    ) -> Option<(MetaballBody, f64)> {
        let (step, predicted) = dense_step(normal, rhs, lambda)?;
        let mut trial = body.clone();
        for (ball, du) in trial.metaballs.iter_mut().zip(step.iter()) {
            // At most a factor e^0.5 a step: the field is far from linear
            // in the thickness.
            ball.thickness *= du.clamp(-0.5, 0.5).exp();
        }
        Some((trial, predicted))
    }

    fn tolerance(&self, cost: f64) -> f64 {
        REFINE_TOLERANCE * (1e-12 / cost.max(f64::MIN_POSITIVE)).max(1.0)
    }
}

/// Relative decrease of the cost below which the refinement has converged.
const REFINE_TOLERANCE: f64 = 1e-6;

/// RMS distance of the points from the skin (first order) over those
/// within [`RefineConfig::reject_m`], and how many those are.
fn distance_rms(
    body: &MetaballBody,
    observations: &[SurfacePoints<'_>],
    config: &RefineConfig,
) -> (f64, usize) {
    let (mut squares, mut count) = (0.0, 0);
    for o in observations {
        for p in o.points {
            if let Some(scale) = point_scale(body, o.kinematics, p, 1.0) {
                let d = row(body, o.kinematics, p, scale).residual;
                if d.abs() <= config.reject_m {
                    squares += d * d;
                    count += 1;
                }
            }
        }
    }
    ((squares / count.max(1) as f64).sqrt(), count)
}

/// The robust cost: Huber's ρ of every residual plus the prior.
fn cost(
    body: &MetaballBody,
    observations: &[SurfacePoints<'_>],
    config: &RefineConfig,
    start: &[f64],
) -> f64 {
    let mut sum = 0.0;
    for o in observations {
        for p in o.points {
            if let Some(scale) = point_scale(body, o.kinematics, p, config.sigma_m) {
                let r = row(body, o.kinematics, p, scale).residual;
                sum += Loss::Huber {
                    threshold: config.huber_threshold,
                }
                .rho(r * r);
            }
        }
    }
    let prior: f64 = body
        .metaballs
        .iter()
        .zip(start)
        .map(|(b, u0)| ((b.thickness.ln() - u0) / config.prior_sigma).powi(2))
        .sum();
    sum + prior
}

/// `JᵀWJ + P` and `−(JᵀWr + P(u − u₀))` of the reweighted problem.
fn normal_equations(
    body: &MetaballBody,
    observations: &[SurfacePoints<'_>],
    config: &RefineConfig,
    start: &[f64],
) -> (DMatrix<f64>, DVector<f64>) {
    let n = body.metaballs.len();
    let mut normal = DMatrix::<f64>::zeros(n, n);
    let mut rhs = DVector::<f64>::zeros(n);
    for o in observations {
        for p in o.points {
            let Some(scale) = point_scale(body, o.kinematics, p, config.sigma_m) else {
                continue;
            };
            let r = row(body, o.kinematics, p, scale);
            let w = Loss::Huber {
                threshold: config.huber_threshold,
            }
            .weight(r.residual * r.residual);
            for &(i, gi) in &r.gradient {
                rhs[i] -= w * gi * r.residual;
                for &(j, gj) in &r.gradient {
                    normal[(i, j)] += w * gi * gj;
                }
            }
        }
    }
    for (i, u0) in start.iter().enumerate() {
        let prior_weight = 1.0 / (config.prior_sigma * config.prior_sigma);
        normal[(i, i)] += prior_weight;
        rhs[i] -= prior_weight * (body.metaballs[i].thickness.ln() - u0);
    }
    (normal, rhs)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use rand::{Rng, SeedableRng, rngs::SmallRng};

    use super::*;
    use crate::body::BodyModel;
    use crate::body::skin::{SkinConfig, SkinMesh};

    #[test]
    fn the_residual_gradient_matches_central_differences() {
        let model = BodyModel::standard();
        let shape = &model.standard_shape;
        let body = MetaballBody::standard(&model, shape);
        let kinematics = model.forward(shape, &model.rest_pose()).unwrap();
        let knee = model.joint_index("LeftLeg").expect("knee");
        let point = kinematics.world_from_joint[knee] * Point3::new(0.05, 0.01, 0.08);
        let scale = point_scale(&body, &kinematics, &point, 0.003).expect("in reach");
        let analytic = row(&body, &kinematics, &point, scale);
        assert!(!analytic.gradient.is_empty());
        let h: f64 = 1e-6;
        for &(i, g) in &analytic.gradient {
            let (mut plus, mut minus) = (body.clone(), body.clone());
            plus.metaballs[i].thickness *= h.exp();
            minus.metaballs[i].thickness *= (-h).exp();
            let numeric = (row(&plus, &kinematics, &point, scale).residual
                - row(&minus, &kinematics, &point, scale).residual)
                / (2.0 * h);
            assert!(
                (numeric - g).abs() < 1e-5 * g.abs().max(1.0),
                "{i}: {numeric} vs {g}"
            );
        }
    }

    /// Surface points of a body whose metaballs differ from the standard
    /// arrangement by up to ±20 %, seen in two poses with 1 mm noise and 5 %
    /// wrong points (2–5 cm off): the refinement from the standard start
    /// brings the skin onto them.
    #[test]
    fn refinement_brings_the_skin_onto_observed_points() {
        let model = BodyModel::standard();
        let shape = model.standard_shape.clone();
        let mut rng = SmallRng::seed_from_u64(9);
        let mut truth = MetaballBody::standard(&model, &shape);
        for ball in &mut truth.metaballs {
            ball.thickness = rng.random_range(0.8..1.2);
        }
        let config = SkinConfig {
            subdivision_levels: 0,
            ..SkinConfig::default()
        };
        let skin = SkinMesh::build(&model, &shape, &truth, &config).expect("builds");
        let mut bent = skin.bind_pose.clone();
        bent[model.dof_index("LeftLeg.flex").expect("knee")] = 0.7;
        bent[model.dof_index("RightForeArm.flex").expect("elbow")] = -0.8;
        let poses = [skin.bind_pose.clone(), bent];
        let frames: Vec<Kinematics> = poses
            .iter()
            .map(|p| model.forward(&shape, p).unwrap())
            .collect();
        let bind = model.forward(&shape, &skin.bind_pose).unwrap();
        let clouds: Vec<Vec<Point3<f64>>> = frames
            .iter()
            .map(|kinematics| {
                skin.samples
                    .iter()
                    .map(|x| {
                        // The sample carried rigidly by its strongest joint.
                        let densities = truth.joint_densities(&bind, x);
                        let j = (0..densities.len())
                            .max_by(|&a, &b| densities[a].total_cmp(&densities[b]))
                            .unwrap_or(0);
                        let local = bind.world_from_joint[j].inverse_transform_point(x);
                        let on_skin = kinematics.world_from_joint[j] * local;
                        // Back onto the true skin in this pose, then noise.
                        let on_skin = truth
                            .project_to_skin(kinematics, &on_skin, 0.02)
                            .unwrap_or(on_skin);
                        let noise = nalgebra::Vector3::new(
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                        ) * 0.001;
                        let wrong = if rng.random_bool(0.05) {
                            nalgebra::Vector3::new(0.0, 0.0, rng.random_range(0.02..0.05))
                        } else {
                            nalgebra::Vector3::zeros()
                        };
                        on_skin + noise + wrong
                    })
                    .collect()
            })
            .collect();
        let observations: Vec<SurfacePoints<'_>> = frames
            .iter()
            .zip(&clouds)
            .map(|(kinematics, points)| SurfacePoints { kinematics, points })
            .collect();
        let mut body = MetaballBody::standard(&model, &shape);
        let report = body
            .refine_thickness(&observations, &RefineConfig::default())
            .expect("refines");
        let thickness_error = |b: &MetaballBody| {
            (b.metaballs
                .iter()
                .zip(&truth.metaballs)
                .map(|(a, t)| (a.thickness / t.thickness).ln().powi(2))
                .sum::<f64>()
                / b.metaballs.len() as f64)
                .sqrt()
        };
        eprintln!(
            "refinement: {} points, {} rejected, {} iterations; distance RMS {:.2} → {:.2} mm; \
             thickness RMS error {:.1} % → {:.1} %",
            report.points,
            report.rejected,
            report.iterations,
            report.rms_before_m * 1e3,
            report.rms_after_m * 1e3,
            100.0 * thickness_error(&MetaballBody::standard(&model, &shape)),
            100.0 * thickness_error(&body)
        );
        assert!(report.rms_after_m < 0.5 * report.rms_before_m);
        assert!(report.rms_after_m < 0.0025);
        // Wrong points moved along the skin stay on it; the others go.
        assert!((report.points / 100..report.points / 10).contains(&report.rejected));
        assert!(
            thickness_error(&body) < 0.6 * thickness_error(&MetaballBody::standard(&model, &shape))
        );
    }

    #[test]
    fn points_out_of_reach_are_refused() {
        let model = BodyModel::standard();
        let shape = &model.standard_shape;
        let mut body = MetaballBody::standard(&model, shape);
        let kinematics = model.forward(shape, &model.rest_pose()).unwrap();
        let far = [Point3::new(5.0, 5.0, 5.0)];
        let observations = [SurfacePoints {
            kinematics: &kinematics,
            points: &far,
        }];
        assert_eq!(
            body.refine_thickness(&observations, &RefineConfig::default()),
            Err(RefineError::NoPointsInReach(1))
        );
    }
}
