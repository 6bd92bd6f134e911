//! Body fit speed: one frame of the standard 39-DOF body with its 60 markers
//! (0.5 mm noise), pose and shape adjusted, from the automatic upright start
//! and from the previous frame's solution (warm start).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use solver::body::{BodyModel, DofKind};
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
    group.finish();
}

criterion_group!(benches, fitting);
criterion_main!(benches);
