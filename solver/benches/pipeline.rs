//! Tracking over 1000 frames, one triplet through detect → correspond →
//! intersect at 3 × 768×576 with 60 markers, and — the native figure beside
//! the browser benchmark's — the standalone workflow's walk (100 sets,
//! rendered beforehand) through detect → correspond → intersect → track →
//! fit, as triplets per second.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point2, Point3, Vector3};
use solver::correspond::{CorrespondConfig, correspond};
use solver::detect::{DetectConfig, Detector};
use solver::synth::{SynthConfig, SyntheticScene};
use solver::track::{TrackConfig, track};

/// `count` markers on the walking stand-in at `time_s` (fixed offsets around
/// its 14 points, deterministic).
fn markers(scene: &SyntheticScene, time_s: f64, count: usize) -> Vec<Point3<f64>> {
    let body = scene.targets_at(time_s);
    (0..count)
        .map(|m| {
            let f = m as f64;
            let offset = if m < 14 {
                Vector3::zeros()
            } else {
                0.07 * Vector3::new((f * 1.7).sin(), (f * 2.3).cos(), (f * 0.9).sin())
            };
            body[m % 14] + offset
        })
        .collect()
}

fn pipeline(c: &mut Criterion) {
    let mut scene = SyntheticScene::new(SynthConfig::default());
    let frames: Vec<Vec<Point3<f64>>> = (0..1000)
        .map(|f| markers(&scene, scene.frame_time_s(f), 40))
        .collect();
    let config = TrackConfig::default();
    c.bench_function("track/40 markers/1000 frames", |b| {
        b.iter(|| track(black_box(&frames), &config));
    });

    let images = scene.render_points(&markers(&scene, 0.3, 60));
    let cameras = scene.cameras().to_vec();
    let mut detectors: Vec<Detector> = cameras
        .iter()
        .map(|_| Detector::new(DetectConfig::default()))
        .collect();
    let correspond_config = CorrespondConfig {
        tolerance_px: 1.5,
        ..CorrespondConfig::default()
    };
    let targets: Vec<Vec<Point2<f64>>> = detectors
        .iter_mut()
        .zip(&images)
        .map(|(d, image)| d.detect(image).iter().map(|t| t.position_px).collect())
        .collect();
    let points = correspond(&cameras, &targets, &correspond_config).map_or(0, |c| c.points.len());
    println!(
        "pipeline bench: {:?} targets per view, {points} points",
        targets.iter().map(Vec::len).collect::<Vec<_>>()
    );
    c.bench_function(
        "triplet/detect+correspond+intersect/3x768x576/60 markers",
        |b| {
            b.iter(|| {
                let targets: Vec<Vec<Point2<f64>>> = detectors
                    .iter_mut()
                    .zip(&images)
                    .map(|(d, image)| {
                        d.detect(black_box(image))
                            .iter()
                            .map(|t| t.position_px)
                            .collect()
                    })
                    .collect();
                correspond(&cameras, &targets, &correspond_config)
            });
        },
    );
}

fn workflow(c: &mut Criterion) {
    let config = solver::workflow::WorkflowConfig {
        walk_sets: 100,
        ..solver::workflow::WorkflowConfig::default()
    };
    let rendered = solver::workflow::render_walk(&config);
    let cameras = SyntheticScene::new(config.scene.clone()).cameras().to_vec();
    let mut group = c.benchmark_group("workflow");
    group.sample_size(10);
    group.throughput(criterion::Throughput::Elements(config.walk_sets as u64));
    group.bench_function(
        "walk/100 triplets/detect+correspond+intersect+track+fit",
        |b| {
            b.iter(|| {
                solver::workflow::reconstruct_and_fit(
                    &config,
                    &cameras,
                    &mut rendered.iter().cloned(),
                    &mut |_| {},
                    &mut |_, _, _| {},
                )
            });
        },
    );
    group.finish();
}

criterion_group!(benches, pipeline, workflow);
criterion_main!(benches);
