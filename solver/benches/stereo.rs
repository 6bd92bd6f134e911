//! Correlation stereo's speed on the paper's rig (768 × 576, the left and
//! right cameras, 2.6 m apart): rectifying the pair (once per calibration),
//! background subtraction of one image, and matching one pair of images of
//! the textured body (rectification of both images, coarse and fine
//! correlation, least-squares matching, attractors).

use criterion::{Criterion, criterion_group, criterion_main};
use solver::body::BodyModel;
use solver::silhouette::{ForegroundConfig, foreground};
use solver::stereo::{RectifiedPair, StereoConfig, match_pair};
use solver::synth::surface::{BodySurface, SurfaceRendering, reaching_pose};
use solver::synth::{SynthConfig, SyntheticScene};

fn stereo(c: &mut Criterion) {
    let model = BodyModel::standard();
    let (shape, pose) = (model.standard_shape.clone(), reaching_pose(&model));
    let surface = BodySurface::new(&model, &shape, &pose);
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
    let Some(range) = pair.depth_range_of(&model.joint_positions(&shape, &pose), 0.4) else {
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
    group.finish();
}

criterion_group!(benches, stereo);
criterion_main!(benches);
