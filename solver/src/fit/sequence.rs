//! Shape and motion together (sections 4.2.2 and 6): one set of body
//! dimensions shared by every frame of a sequence and a pose per frame, in
//! one adjustment.
//!
//! The normal equations have an arrow structure — each frame's pose block
//! couples only to itself and to the shape —
//!
//! ```text
//! | H_ss   H_s1  H_s2  … |   shape
//! | H_1s   H_11          |   frame 1's pose
//! | H_2s         H_22    |   frame 2's pose
//! ```
//!
//! so the poses are eliminated frame by frame (Schur complement):
//! `(H_ss − Σ H_sf H_ff⁻¹ H_fs) δ_s = g_s − Σ H_sf H_ff⁻¹ g_f`, then
//! `δ_f = H_ff⁻¹ (g_f − H_fs δ_s)`. The cost of an iteration is linear in the
//! number of frames. The shape prior enters once, each frame's pose prior
//! (towards its start) per frame; damping, limits and Huber weights are those
//! of [`super::fit`].

use nalgebra::{DMatrix, DVector};

use super::{
    BodyState, FitConfig, FitError, FitTermination, ObservationType, Residual, all_residuals,
    cost_of, normal_equations,
};
use crate::body::BodyModel;
use crate::lsq::damping::Damping;
use crate::lsq::{LmConfig, Problem, minimise};

/// The result of [`fit_sequence`].
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceSolution {
    /// The shared shape.
    pub shape: Vec<f64>,
    /// One pose per frame.
    pub poses: Vec<Vec<f64>>,
    /// How it ended.
    pub termination: FitTermination,
    /// Iterations.
    pub iterations: usize,
    /// Final cost (Σ r², σ units, Huber-weighted).
    pub cost: f64,
}

/// Per frame its residuals and observation count at a state.
fn frame_residuals(
    model: &BodyModel,
    shape: &[f64],
    pose: &[f64],
    start_pose: &[f64],
    observations: &[&dyn ObservationType],
    frame_config: &FitConfig,
) -> (Vec<Residual>, usize) {
    let state = BodyState {
        shape: shape.to_vec(),
        pose: pose.to_vec(),
    };
    let start = BodyState {
        shape: shape.to_vec(),
        pose: start_pose.to_vec(),
    };
    let (residuals, counts) = all_residuals(model, &state, &start, observations, frame_config);
    (residuals, counts.iter().sum())
}

/// The shape prior's residuals (once per sequence).
fn shape_prior(model: &BodyModel, shape: &[f64], config: &FitConfig) -> Vec<Residual> {
    let n_pose = model.dofs.len();
    shape
        .iter()
        .zip(&model.standard_shape)
        .enumerate()
        .map(|(q, (value, standard))| {
            let sigma = (config.shape_prior_fraction * standard.abs()).max(1e-3);
            Residual {
                value: (standard - value) / sigma,
                gradient: vec![(n_pose + q, 1.0 / sigma)],
            }
        })
        .collect()
}

/// The unknowns of a sequence: the shared shape and a pose per frame.
#[derive(Clone)]
struct SequenceState {
    shape: Vec<f64>,
    poses: Vec<Vec<f64>>,
}

/// Per frame its residuals and observation count, and the total cost.
struct SequenceEvaluation {
    per_frame: Vec<(Vec<Residual>, usize)>,
    cost: f64,
}

/// The arrow-shaped normal equations: the shape block, and per frame its
/// pose block, its coupling to the shape and its gradient.
struct ArrowNormals {
    h_ss: DMatrix<f64>,
    g_s: DVector<f64>,
    blocks: Vec<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)>,
}

/// Shape and motion as a problem of the least-squares core.
struct SequenceProblem<'a> {
    model: &'a BodyModel,
    start_poses: &'a [Vec<f64>],
    frames: &'a [Vec<&'a dyn ObservationType>],
    config: &'a FitConfig,
    frame_config: FitConfig,
}

impl Problem for SequenceProblem<'_> {
    type State = SequenceState;
    type Evaluation = SequenceEvaluation;
    type Normals = ArrowNormals;

    fn evaluate(&self, state: &SequenceState) -> SequenceEvaluation {
        let per_frame: Vec<(Vec<Residual>, usize)> = state
            .poses
            .iter()
            .zip(self.start_poses)
            .zip(self.frames)
            .map(|((pose, start), observations)| {
                frame_residuals(
                    self.model,
                    &state.shape,
                    pose,
                    start,
                    observations,
                    &self.frame_config,
                )
            })
            .collect();
        let huber = self.config.huber_threshold;
        let cost = per_frame
            .iter()
            .map(|(r, observed)| cost_of(r, *observed, huber))
            .sum::<f64>()
            + cost_of(
                &shape_prior(self.model, &state.shape, self.config),
                0,
                huber,
            );
        SequenceEvaluation { per_frame, cost }
    }

    fn cost(&self, evaluation: &SequenceEvaluation) -> f64 {
        evaluation.cost
    }

    fn linearise(
        &mut self,
        state: &SequenceState,
        evaluation: &SequenceEvaluation,
    ) -> ArrowNormals {
        let (n_pose, n_shape) = (self.model.dofs.len(), self.model.standard_shape.len());
        let n = n_pose + n_shape;
        let huber = self.config.huber_threshold;
        let mut h_ss = DMatrix::<f64>::zeros(n_shape, n_shape);
        let mut g_s = DVector::<f64>::zeros(n_shape);
        let (prior_h, prior_g, _) = normal_equations(
            &shape_prior(self.model, &state.shape, self.config),
            0,
            n,
            huber,
        );
        h_ss += prior_h.view((n_pose, n_pose), (n_shape, n_shape));
        g_s += prior_g.rows(n_pose, n_shape);
        let blocks = evaluation
            .per_frame
            .iter()
            .map(|(residuals, observed)| {
                let (h, g, _) = normal_equations(residuals, *observed, n, huber);
                h_ss += h.view((n_pose, n_pose), (n_shape, n_shape));
                g_s += g.rows(n_pose, n_shape);
                (
                    h.view((0, 0), (n_pose, n_pose)).into_owned(),
                    h.view((0, n_pose), (n_pose, n_shape)).into_owned(),
                    g.rows(0, n_pose).into_owned(),
                )
            })
            .collect();
        ArrowNormals { h_ss, g_s, blocks }
    }

    fn propose(
        &mut self,
        state: &SequenceState,
        normals: &ArrowNormals,
        lambda: f64,
    ) -> Option<(SequenceState, f64)> {
        let damping = Damping::new(lambda);
        // Eliminate the poses.
        let mut reduced = damping.damped(&normals.h_ss);
        let mut rhs = normals.g_s.clone();
        let mut factors = Vec::with_capacity(normals.blocks.len());
        for (h_ff, h_fs, g_f) in &normals.blocks {
            let cholesky = damping.damped(h_ff).cholesky()?;
            let x = cholesky.solve(h_fs);
            let y = cholesky.solve(g_f);
            reduced -= h_fs.transpose() * &x;
            rhs -= h_fs.transpose() * &y;
            factors.push((x, y));
        }
        let step_shape = reduced.cholesky()?.solve(&rhs);
        // The Gauss–Newton model's decrease, 2 gᵀδ − δᵀHδ, over the arrow.
        let mut predicted =
            2.0 * normals.g_s.dot(&step_shape) - step_shape.dot(&(&normals.h_ss * &step_shape));
        for ((h_ff, h_fs, g_f), (x, y)) in normals.blocks.iter().zip(&factors) {
            let step = y - x * &step_shape;
            predicted += 2.0 * g_f.dot(&step)
                - step.dot(&(h_ff * &step))
                - 2.0 * step.dot(&(h_fs * &step_shape));
        }
        let (model, config) = (self.model, self.config);
        let shape: Vec<f64> = state
            .shape
            .iter()
            .zip(step_shape.iter())
            .enumerate()
            .map(|(q, (v, d))| config.bounded_shape(model, q, v + d))
            .collect();
        // The poses follow the shape step as taken (inside the bounds).
        let step_shape = DVector::from_iterator(
            shape.len(),
            shape.iter().zip(&state.shape).map(|(c, v)| c - v),
        );
        let poses = state
            .poses
            .iter()
            .zip(&factors)
            .map(|(pose, (x, y))| {
                let step = y - x * &step_shape;
                pose.iter()
                    .zip(step.iter())
                    .zip(&model.dofs)
                    .map(|((v, d), dof)| (v + d).clamp(dof.limits.0, dof.limits.1))
                    .collect()
            })
            .collect();
        Some((SequenceState { shape, poses }, predicted))
    }

    fn tolerance(&self, cost: f64) -> f64 {
        self.config.tolerance_at(cost)
    }
}

/// Fits one shape and a pose per frame to `frames` (each frame's
/// observation types) from `shape` and `start_poses`.
///
/// # Errors
/// Start poses that do not match the frames or the model, or no frame with
/// an observation.
pub fn fit_sequence(
    model: &BodyModel,
    shape: &[f64],
    start_poses: &[Vec<f64>],
    frames: &[Vec<&dyn ObservationType>],
    config: &FitConfig,
) -> Result<SequenceSolution, FitError> {
    let (n_pose, n_shape) = (model.dofs.len(), model.standard_shape.len());
    super::check_length(
        "start poses, one per frame",
        start_poses.len(),
        frames.len(),
    )?;
    super::check_length("shape", shape.len(), n_shape)?;
    if let Some((frame, pose)) = start_poses
        .iter()
        .enumerate()
        .find(|(_, p)| p.len() != n_pose)
    {
        return Err(FitError::FramePoseLength {
            frame,
            found: pose.len(),
            expected: n_pose,
        });
    }
    let mut problem = SequenceProblem {
        model,
        start_poses,
        frames,
        config,
        frame_config: FitConfig {
            fit_shape: false,
            ..*config
        },
    };
    let start = SequenceState {
        shape: shape.to_vec(),
        poses: start_poses.to_vec(),
    };
    let minimum = minimise(
        &mut problem,
        start,
        &LmConfig {
            max_iterations: config.max_iterations,
            initial_damping: 1e-3,
            max_refusals: 30,
            extrapolate_convergence: false,
        },
    );
    if minimum
        .evaluation
        .per_frame
        .iter()
        .all(|(_, observed)| *observed == 0)
    {
        return Err(FitError::NoObservations);
    }
    Ok(SequenceSolution {
        shape: minimum.state.shape,
        poses: minimum.state.poses,
        termination: minimum.termination,
        iterations: minimum.iterations,
        cost: minimum.cost,
    })
}

/// Sweeps of [`smooth_poses`].
pub const SMOOTHING_SWEEPS: usize = 4;

/// Temporal smoothness: `poses` (one per frame, each fitted to `frames`'
/// observations with `shape` held) adjusted so that the second differences
/// `Σ_k |θ_{k+1} − 2θ_k + θ_{k−1}|² / σ²` join the cost — steady motion costs
/// nothing, so it does not pull towards standing still.
///
/// Minimised frame by frame in [`SMOOTHING_SWEEPS`] sweeps: with its
/// neighbours held, frame `k`'s share of the sum is `W |θ_k − c_k|²`, `c_k`
/// the weighted mean of what each second difference it appears in asks of
/// it (`(θ_{k−1} + θ_{k+1})/2` with weight 4, `2θ_{k−1} − θ_{k−2}` and
/// `2θ_{k+1} − θ_{k+2}` with weight 1, those that exist): the fit's pose
/// prior centred at `c_k` with σ `σ/√W`. Frames with no observations keep
/// their pose. `progress` hears of each sweep.
///
/// # Errors
/// As [`super::fit`].
pub fn smooth_poses(
    model: &BodyModel,
    shape: &[f64],
    frames: &[Vec<&dyn ObservationType>],
    poses: &mut [Vec<f64>],
    sigma_rad: f64,
    config: &FitConfig,
    progress: &mut dyn FnMut(usize),
) -> Result<(), FitError> {
    let count = poses.len().min(frames.len());
    let held = FitConfig {
        fit_shape: false,
        ..*config
    };
    for sweep in 0..SMOOTHING_SWEEPS {
        for k in 0..count {
            if frames[k].is_empty() {
                continue;
            }
            // (weight, target) of each second difference with frame k in it.
            let mix = |a: &[f64], b: &[f64], wa: f64, wb: f64| -> Vec<f64> {
                a.iter().zip(b).map(|(x, y)| wa * x + wb * y).collect()
            };
            let mut wishes: Vec<(f64, Vec<f64>)> = Vec::with_capacity(3);
            if k >= 1 && k + 1 < count {
                wishes.push((4.0, mix(&poses[k - 1], &poses[k + 1], 0.5, 0.5)));
            }
            if k >= 2 {
                wishes.push((1.0, mix(&poses[k - 1], &poses[k - 2], 2.0, -1.0)));
            }
            if k + 2 < count {
                wishes.push((1.0, mix(&poses[k + 1], &poses[k + 2], 2.0, -1.0)));
            }
            let weight: f64 = wishes.iter().map(|(w, _)| w).sum();
            if weight <= 0.0 {
                continue;
            }
            let mut centre = vec![0.0; poses[k].len()];
            for (w, target) in &wishes {
                for (c, t) in centre.iter_mut().zip(target) {
                    *c += w / weight * t;
                }
            }
            for (c, dof) in centre.iter_mut().zip(&model.dofs) {
                *c = c.clamp(dof.limits.0, dof.limits.1);
            }
            let start = BodyState {
                shape: shape.to_vec(),
                pose: centre,
            };
            let smoothed = FitConfig {
                pose_prior_rad: sigma_rad / weight.sqrt(),
                ..held
            };
            poses[k] = super::fit(model, &start, &frames[k], &smoothed)?.state.pose;
        }
        progress(sweep);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use nalgebra::Point3;
    use rand::{Rng, SeedableRng, rngs::SmallRng};
    use rand_distr::Normal;

    use super::*;
    use crate::body::DofKind;
    use crate::fit::markers::MarkerSet;

    type Truth = (Vec<f64>, Vec<Vec<f64>>, Vec<Vec<Option<Point3<f64>>>>);

    /// A body 7 % off the standard, `frames` random poses, their markers
    /// with 0.5 mm noise.
    fn sequence_truth(model: &BodyModel, set: &MarkerSet, frames: usize) -> Truth {
        let mut rng = SmallRng::seed_from_u64(8);
        let truth_shape: Vec<f64> = model
            .standard_shape
            .iter()
            .map(|v| v * rng.random_range(0.93..1.07))
            .collect();
        let truth_poses: Vec<Vec<f64>> = (0..frames)
            .map(|_| {
                model
                    .dofs
                    .iter()
                    .map(|dof| match dof.kind {
                        DofKind::Translation(_) if dof.name == "Hips.z" => 0.95,
                        DofKind::Translation(_) => rng.random_range(-0.3..0.3),
                        DofKind::Rotation(_) => {
                            let (low, high) = dof.limits;
                            rng.random_range(low.max(-0.5)..high.min(0.5))
                        }
                    })
                    .collect()
            })
            .collect();
        let noise = Normal::new(0.0, 0.0005).expect("σ");
        let observed: Vec<Vec<Option<Point3<f64>>>> = truth_poses
            .iter()
            .map(|pose| {
                let state = BodyState {
                    shape: truth_shape.clone(),
                    pose: pose.clone(),
                };
                set.positions(model, &state)
                    .unwrap()
                    .into_iter()
                    .map(|p| Some(super::super::jittered(p, &noise, &mut rng)))
                    .collect()
            })
            .collect();
        (truth_shape, truth_poses, observed)
    }

    #[test]
    fn one_shape_and_every_pose_come_from_a_sequence() {
        let model = BodyModel::standard();
        let set = MarkerSet::standard(&model);
        let (truth_shape, truth_poses, observed) = sequence_truth(&model, &set, 12);
        let solution = set
            .fit_sequence(&model, &observed, 0.0005, &FitConfig::default())
            .expect("fits");
        println!(
            "sequence: {:?} after {} iterations",
            solution.termination, solution.iterations
        );
        let (mut squared, mut count) = (0.0, 0);
        for (found, truth) in solution.poses.iter().zip(&truth_poses) {
            for (k, dof) in model.dofs.iter().enumerate() {
                if matches!(dof.kind, DofKind::Rotation(_)) {
                    squared += (found[k] - truth[k]).to_degrees().powi(2);
                    count += 1;
                }
            }
        }
        let rms = (squared / f64::from(count)).sqrt();
        let mut worst: f64 = 0.0;
        for joint in &model.joints {
            let has_child = model
                .joints
                .iter()
                .any(|j| j.parent.is_some_and(|p| model.joints[p].name == joint.name));
            if has_child {
                let q = joint.length;
                worst = worst.max((solution.shape[q] - truth_shape[q]).abs() / truth_shape[q]);
            }
        }
        println!(
            "sequence: joint-angle RMS {rms:.3}°, worst bone length {:.3} %",
            worst * 100.0
        );
        assert!(rms < 1.0, "joint-angle RMS {rms}°");
        assert!(worst < 0.005, "bone length off by {:.2} %", worst * 100.0);
        // Start poses that do not match the frames are refused.
        let frames: Vec<Vec<&dyn ObservationType>> = vec![Vec::new(); 2];
        assert!(matches!(
            fit_sequence(
                &model,
                &model.standard_shape,
                &[model.rest_pose()],
                &frames,
                &FitConfig::default()
            ),
            Err(FitError::WrongLength { .. } | FitError::FramePoseLength { .. })
        ));
    }
}
