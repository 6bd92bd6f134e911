//! The complete animation model's speed: building the skin of the standard
//! body (metaballs, ray-cast cross-sections, B-spline patches tessellated
//! by two Catmull–Clark levels, about 28 000 triangles), posing it by one
//! frame of linear blend skinning, and writing a 75-frame glTF; and the
//! metaballs refined against 1700 surface points.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use solver::body::BodyModel;
use solver::body::metaballs::MetaballBody;
use solver::body::refine::{RefineConfig, SurfacePoints};
use solver::body::skin::{SkinConfig, SkinMesh};

fn skin(c: &mut Criterion) {
    let model = BodyModel::standard();
    let shape = model.standard_shape.clone();
    let body = MetaballBody::standard(&model, &shape);
    let config = SkinConfig::default();
    let Ok(skin) = SkinMesh::build(&model, &shape, &body, &config) else {
        return;
    };
    let mut group = c.benchmark_group("skin");
    group.sample_size(10);
    group.bench_function("build (28k triangles)", |b| {
        b.iter(|| SkinMesh::build(&model, &shape, &body, &config).map(|s| s.triangles.len()));
    });
    let mut pose = skin.bind_pose.clone();
    if let Some(knee) = model.dof_index("LeftLeg.flex") {
        pose[knee] = 0.8;
    }
    let kinematics = model
        .forward(&shape, &pose)
        .unwrap_or_else(|e| panic!("{e}"));
    group.bench_function("pose one frame", |b| {
        b.iter(|| black_box(skin.pose(black_box(&kinematics))).len());
    });
    let poses = vec![pose.clone(); 75];
    group.bench_function("glTF of 75 frames", |b| {
        b.iter(|| solver::gltf::to_glb(&model, &shape, &skin, &poses, 0.04).map(|g| g.len()));
    });
    // Points on the skin of a body 10 % thicker than the start.
    let mut thicker = body.clone();
    for ball in &mut thicker.metaballs {
        ball.thickness = 1.1;
    }
    let bind = model
        .forward(&shape, &skin.bind_pose)
        .unwrap_or_else(|e| panic!("{e}"));
    let points: Vec<_> = skin
        .samples
        .iter()
        .filter_map(|x| thicker.project_to_skin(&bind, x, 0.03))
        .collect();
    group.bench_function("refine against 1700 points", |b| {
        b.iter(|| {
            let mut start = body.clone();
            start.refine_thickness(
                &[SurfacePoints {
                    kinematics: &bind,
                    points: &points,
                }],
                &RefineConfig::default(),
            )
        });
    });
    group.finish();
}

criterion_group!(benches, skin);
criterion_main!(benches);
