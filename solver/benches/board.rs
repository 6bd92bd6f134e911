//! Checkerboard calibration speed on photos like Pose2Sim's demo: a 4 × 7
//! board of 60 mm squares rendered 1 m before a portrait 1088 × 1920 camera
//! (focal length 1675 px, barrel distortion, noise, a cluttered background).
//!
//! - `board/detect 1088x1920`: the inner corners found and ordered in one
//!   photo (OpenCV's `findChessboardCorners` + `cornerSubPix` take 31–73 ms
//!   on the demo's real photos on this machine,
//!   `tests/data/pose2sim_demo/opencv_chessboard.json`);
//! - `board/calibrate 6 views`: Zhang's closed form and the refinement.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use solver::board::{BoardConfig, calibrate_intrinsics, detect_board};
use solver::camera::{Camera, Distortion, Interior, WorldFromCamera};
use solver::synth::board::BoardPhoto;

fn camera(photo: &BoardPhoto, about_x: f64, about_y: f64) -> Camera {
    let centre = Point3::new(
        0.5 * (photo.columns as f64 - 1.0) * photo.square_m,
        0.5 * (photo.rows as f64 - 1.0) * photo.square_m,
        0.0,
    );
    let square_on = Rotation3::from_basis_unchecked(&[Vector3::x(), -Vector3::y(), -Vector3::z()]);
    let rotation = Rotation3::from_euler_angles(about_x, about_y, 0.2) * square_on;
    let eye = centre - 1.0 * (rotation * Vector3::z());
    Camera {
        name: "bench".into(),
        width_px: 1088,
        height_px: 1920,
        interior: Interior {
            principal_distance_px: 1675.0,
            principal_point_px: Point2::new(556.0, 935.0),
            distortion: Distortion {
                k1: -0.05,
                k2: 0.14,
                ..Distortion::default()
            },
            affinity: 0.0,
            shear: 0.0,
        },
        world_from_camera: WorldFromCamera(Isometry3::from_parts(
            Translation3::from(eye.coords),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )),
    }
}

fn bench(c: &mut Criterion) {
    let photo = BoardPhoto {
        margin_m: 0.05,
        ..BoardPhoto::default()
    };
    let config = BoardConfig::new(photo.columns, photo.rows, photo.square_m);
    let tilts = [
        (0.0, 0.0),
        (0.4, 0.0),
        (-0.4, 0.1),
        (0.1, 0.4),
        (0.0, -0.4),
        (0.3, 0.3),
    ];
    let images: Vec<_> = tilts
        .iter()
        .map(|&(ax, ay)| photo.render(&camera(&photo, ax, ay)).0)
        .collect();
    let views: Vec<Vec<Point2<f64>>> = images
        .iter()
        .map(|image| {
            detect_board(image, &config).unwrap_or_else(|| panic!("a rendered board is found"))
        })
        .collect();
    let calibration = calibrate_intrinsics(&views, (1088, 1920), "bench", &config)
        .unwrap_or_else(|e| panic!("{e}"));
    println!(
        "board: {} views, focal {:.1} px (truth 1675), {:.3} px RMS, {} iterations",
        views.len(),
        calibration.camera.interior.principal_distance_px,
        calibration.rms_px,
        calibration.iterations
    );
    let mut group = c.benchmark_group("board");
    group.sample_size(20);
    group.bench_function("detect 1088x1920", |b| {
        b.iter(|| detect_board(black_box(&images[1]), &config));
    });
    group.bench_function("calibrate 6 views", |b| {
        b.iter(|| calibrate_intrinsics(black_box(&views), (1088, 1920), "bench", &config));
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
