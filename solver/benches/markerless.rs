//! The markerless observations' speed on the paper's rig (768 × 576):
//! correlation stereo of the left and right cameras, 2.6 m apart —
//! rectifying the pair (once per calibration), background subtraction of
//! one image, and matching one pair of images of the textured body
//! (rectification of both images, coarse and fine correlation, least-squares
//! matching, attractors); one view's outline refined by a snake — from the
//! foreground mask, and from the model's projected outline to the image's
//! own edges (the semi-automatic start); and one
//! frame's fit to markers, stereo (three pairs) and silhouettes (three
//! cameras) together.

use criterion::{Criterion, criterion_group, criterion_main};
use solver::body::BodyModel;
use solver::fit::markers::{MarkerObservations, MarkerSet};
use solver::fit::{BodyState, FitConfig};
use solver::markerless::{MarkerlessConfig, MarkerlessRig, ObservationSwitches, fit_frame};
use solver::silhouette::snake::SnakeConfig;
use solver::silhouette::{
    ForegroundConfig, OutlineRefinement, foreground, model_outline_start, outline_of_mask,
    refine_outline,
};
use solver::stereo::{RectifiedPair, StereoConfig, match_pair};
use solver::synth::surface::{BodySurface, SurfaceRendering, reaching_pose, tracked_start};
use solver::synth::{SynthConfig, SyntheticScene};

fn stereo(c: &mut Criterion) {
    let model = BodyModel::standard();
    let (shape, pose) = (model.standard_shape.clone(), reaching_pose(&model));
    let surface = BodySurface::new(&model, &shape, &pose).unwrap_or_else(|e| panic!("{e}"));
    let scene = SyntheticScene::new(SynthConfig::default());
    let [a, b, ..] = scene.cameras() else {
        return;
    };
    let settings = SurfaceRendering::default();
    let (image_a, image_b) = (surface.render(a, &settings), surface.render(b, &settings));
    let empty = BodySurface::empty();
    let (plate_a, plate_b) = (empty.render(a, &settings), empty.render(b, &settings));
    let config = ForegroundConfig::default();
    let (Ok(mask_a), Ok(mask_b), Ok(pair)) = (
        foreground(&image_a, &plate_a, &config),
        foreground(&image_b, &plate_b, &config),
        RectifiedPair::new(a, b),
    ) else {
        return;
    };
    let Some(range) = pair.depth_range_of(
        &model
            .joint_positions(&shape, &pose)
            .unwrap_or_else(|e| panic!("{e}")),
        MarkerlessConfig::default().depth_margin_m,
    ) else {
        return;
    };
    let mut group = c.benchmark_group("stereo");
    group.sample_size(20);
    group.bench_function("rectify the pair (maps)", |bench| {
        bench.iter(|| RectifiedPair::new(a, b).map(|p| p.baseline_m));
    });
    group.bench_function("foreground of one image", |bench| {
        bench.iter(|| foreground(&image_a, &plate_a, &config).map(|m| m.count()));
    });
    let stereo = StereoConfig::default();
    group.bench_function("match one pair (768x576)", |bench| {
        bench.iter(|| {
            match_pair(
                &pair,
                &image_a,
                &image_b,
                Some((&mask_a, &mask_b)),
                range,
                &stereo,
            )
            .map(|s| s.attractors.len())
        });
    });
    group.bench_function("outline of one view (snake)", |bench| {
        bench.iter(|| outline_of_mask(&mask_a, &SnakeConfig::default()).map(|o| o.points.len()));
    });
    // The semi-automatic start: the model 3° off projected, refined coarse
    // to fine to the image's own edges.
    let start_state = tracked_start(
        &model,
        &BodyState {
            shape: shape.clone(),
            pose: pose.clone(),
        },
        3.0,
    );
    let start_surface = BodySurface::new(&model, &start_state.shape, &start_state.pose)
        .unwrap_or_else(|e| panic!("{e}"));
    group.bench_function("model's projected outline (one view)", |bench| {
        bench.iter(|| model_outline_start(a, &start_surface).map(|o| o.len()));
    });
    if let Ok(projected) = model_outline_start(a, &start_surface) {
        let refinement = OutlineRefinement::default();
        group.bench_function("outline refined to image edges (one view)", |bench| {
            bench
                .iter(|| refine_outline(&projected, &image_a, &refinement).map(|o| o.points.len()));
        });
    }
    group.finish();
}

fn fit(c: &mut Criterion) {
    let model = BodyModel::standard();
    let truth = BodyState {
        shape: model.standard_shape.clone(),
        pose: reaching_pose(&model),
    };
    let scene = SyntheticScene::new(SynthConfig::default());
    let (images, plates) = BodySurface::new(&model, &truth.shape, &truth.pose)
        .unwrap_or_else(|e| panic!("{e}"))
        .render_with_plates(scene.cameras(), &SurfaceRendering::default());
    let config = MarkerlessConfig::default();
    let joints = model
        .joint_positions(&truth.shape, &truth.pose)
        .unwrap_or_else(|e| panic!("{e}"));
    let Ok(rig) = MarkerlessRig::new(scene.cameras()) else {
        return;
    };
    let Ok(observations) = rig.observe(&images, &plates, &joints, &config) else {
        return;
    };
    let set = MarkerSet::standard(&model);
    let positions = set
        .seen_exactly(&model, &truth)
        .unwrap_or_else(|e| panic!("{e}"));
    let markers = MarkerObservations {
        set: &set,
        positions: &positions,
        sigma_m: 0.001,
    };
    // The start a tracked frame gives: every angle 3° off.
    let start = tracked_start(&model, &truth, 3.0);
    let mut group = c.benchmark_group("markerless");
    group.sample_size(10);
    group.bench_function("observe one frame set (3 pairs, 3 outlines)", |bench| {
        bench.iter(|| {
            rig.observe(&images, &plates, &joints, &config)
                .map(|o| o.attractors.len())
        });
    });
    let switches = ObservationSwitches {
        stereo: true,
        silhouettes: true,
    };
    group.bench_function("fit markers + stereo + silhouettes", |bench| {
        bench.iter(|| {
            fit_frame(
                &model,
                &start,
                &observations,
                switches,
                &[&markers],
                &config,
                &FitConfig::default(),
            )
            .map(|s| s.report.iterations)
        });
    });
    group.finish();
}

criterion_group!(benches, stereo, fit);
criterion_main!(benches);
