//! Body fit speed: one frame of the standard 39-DOF body with its 60 markers
//! (0.5 mm noise), pose and shape adjusted, from the automatic upright start
//! and from the previous frame's solution (warm start); and one frame of
//! 3000 stereo attractors from the previous frame's solution; and a
//! 1000-frame sequence adjusted as one (shared shape, a pose per frame).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use solver::body::{BodyModel, DofKind};
use solver::fit::attractors::AttractorObservations;
use solver::fit::markers::{MarkerObservations, MarkerSet};
use solver::fit::{BodyState, FitConfig, fit};

/// A pose with every rotation half a radian or less from rest.
fn pose(model: &BodyModel) -> BodyState {
    let mut state = BodyState::standard(model);
    for (k, dof) in model.dofs.iter().enumerate() {
        let t = (k as f64 * 1.37).sin();
        let (low, high) = dof.limits;
        state.pose[k] = match dof.kind {
            DofKind::Translation(_) => 0.2 * t,
            DofKind::Rotation(_) => (0.5 * t).clamp(low, high),
        };
    }
    state
}

fn fitting(c: &mut Criterion) {
    let model = BodyModel::standard();
    let set = MarkerSet::standard(&model);
    let truth = pose(&model);
    let observed: Vec<Option<Point3<f64>>> = set
        .positions(&model, &truth)
        .unwrap_or_else(|e| panic!("{e}"))
        .into_iter()
        .enumerate()
        .map(|(k, p)| {
            let jitter = 0.0005 * (k as f64 * 2.3).sin();
            Some(p + Vector3::new(jitter, -jitter, 0.5 * jitter))
        })
        .collect();
    let observations = MarkerObservations {
        set: &set,
        positions: &observed,
        sigma_m: 0.0005,
    };
    let config = FitConfig::default();
    let start = set.initial_state(&model, &observed);
    if let Ok(solution) = fit(&model, &start, &[&observations], &config) {
        println!(
            "bodycap fit: 39 DOF + {} shape values, 60 markers: {:?} after {} iterations",
            model.standard_shape.len(),
            solution.report.termination,
            solution.report.iterations
        );
    }
    let warm = fit(&model, &start, &[&observations], &config).map_or(start.clone(), |s| s.state);
    let mut group = c.benchmark_group("fit");
    group.bench_function("markers-60/upright-start", |b| {
        b.iter(|| fit(&model, black_box(&start), &[&observations], &config));
    });
    group.bench_function("markers-60/warm-start", |b| {
        b.iter(|| fit(&model, black_box(&warm), &[&observations], &config));
    });
    // 3000 attractors on the body's surface (3 mm noise), fitted from the
    // previous frame's state.
    let kinematics = model
        .forward(&truth.shape, &truth.pose)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut points = Vec::new();
    for (j, joint) in model.joints.iter().enumerate() {
        let (l, w) = (0.5 * truth.shape[joint.length], truth.shape[joint.width]);
        for k in 0..188 {
            let f = f64::from(k);
            let (theta, t) = (f * 2.399, ((f * 0.618).fract() - 0.5) * 1.8);
            let radial = (1.0 - t * t).sqrt() * w;
            let jitter = 0.003 * (f * 1.7).sin();
            let local = Point3::new(
                (radial + jitter) * theta.cos(),
                (radial + jitter) * theta.sin(),
                l + t * l,
            );
            points.push(kinematics.world_from_joint[j] * local);
        }
    }
    let attractors = AttractorObservations {
        points: &points,
        sigma_m: 0.003,
        max_value: 4.0,
        cutoff_sigma: 4.0,
    };
    if let Ok(solution) = fit(&model, &warm, &[&attractors], &config) {
        println!(
            "bodycap fit: {} attractors from the previous frame: {:?} after {} iterations",
            points.len(),
            solution.report.termination,
            solution.report.iterations
        );
    }
    group.bench_function(format!("attractors-{}/warm-start", points.len()), |b| {
        b.iter(|| fit(&model, black_box(&warm), &[&attractors], &config));
    });
    group.finish();
}

/// A 1000-frame sequence: one shape and every pose together.
fn sequence_fitting(c: &mut Criterion) {
    let model = BodyModel::standard();
    let set = MarkerSet::standard(&model);
    let truth = pose(&model);
    let config = FitConfig::default();
    let frames = 1000;
    let sequence: Vec<Vec<Option<Point3<f64>>>> = (0..frames)
        .map(|f| {
            let mut state = truth.clone();
            for (k, value) in state.pose.iter_mut().enumerate() {
                let (low, high) = model.dofs[k].limits;
                *value = (*value + 0.2 * (f64::from(f) * 0.05 + k as f64).sin()).clamp(low, high);
            }
            set.positions(&model, &state)
                .unwrap_or_else(|e| panic!("{e}"))
                .into_iter()
                .map(Some)
                .collect()
        })
        .collect();
    if let Ok(solution) = set.fit_sequence(&model, &sequence, 0.0005, &config) {
        println!(
            "bodycap fit: {frames}-frame sequence: {:?} after {} iterations",
            solution.termination, solution.iterations
        );
    }
    let mut group = c.benchmark_group("fit-sequence");
    group.sample_size(10);
    group.bench_function(format!("markers-60/{frames}-frames"), |b| {
        b.iter(|| set.fit_sequence(&model, black_box(&sequence), 0.0005, &config));
    });
    group.finish();
}

criterion_group!(benches, fitting, sequence_fitting);
criterion_main!(benches);
