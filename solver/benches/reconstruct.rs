//! Correspondence and forward intersection at realistic sizes: 60 points in
//! the default three-camera rig, image noise σ 0.05 px.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point2, Point3};
use solver::correspond::{CorrespondConfig, correspond};
use solver::intersect::{Ray, intersect};
use solver::synth::{SynthConfig, SyntheticScene};

/// 60 points spread over a person-sized volume (deterministic).
fn points() -> Vec<Point3<f64>> {
    (0..60)
        .map(|i| {
            let f = f64::from(i);
            Point3::new(
                0.45 * (f * 0.731).sin(),
                0.25 * (f * 1.37).cos(),
                0.95 + 0.85 * (f * 0.291).sin(),
            )
        })
        .collect()
}

fn reconstruct(c: &mut Criterion) {
    let cameras = SyntheticScene::new(SynthConfig::default())
        .cameras()
        .to_vec();
    let points = points();
    let targets: Vec<Vec<Point2<f64>>> = cameras
        .iter()
        .map(|camera| {
            points
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let uv = camera.project(p).unwrap_or_else(Point2::origin);
                    let jitter = 0.05 * (f64::from(i as u32) * 2.39).sin();
                    Point2::new(uv.x + jitter, uv.y - jitter)
                })
                .rev()
                .collect()
        })
        .collect();
    let config = CorrespondConfig::default();
    let found = correspond(&cameras, &targets, &config).map_or(0, |c| c.points.len());
    assert_eq!(found, 60, "the bench must match every point");
    c.bench_function("correspond+intersect/60 points/3 views", |b| {
        b.iter(|| correspond(black_box(&cameras), black_box(&targets), &config));
    });

    let rays: Vec<[Ray; 3]> = points
        .iter()
        .map(|p| {
            std::array::from_fn(|v| {
                let uv = cameras[v].project(p).unwrap_or_else(Point2::origin);
                Ray::from_image(&cameras[v], &uv, 0.1).unwrap_or(Ray {
                    origin_in_world: Point3::origin(),
                    direction_in_world: nalgebra::Vector3::z_axis(),
                    sigma_rad: 1e-4,
                })
            })
        })
        .collect();
    c.bench_function("intersect/60 points of 3 rays", |b| {
        b.iter(|| {
            for point_rays in &rays {
                let _ = black_box(intersect(black_box(point_rays)));
            }
        });
    });
}

criterion_group!(benches, reconstruct);
criterion_main!(benches);
