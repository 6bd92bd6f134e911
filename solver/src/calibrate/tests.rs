//! Tests of the calibration.

use nalgebra::{Point2, Vector3};
use rand_distr::{Distribution, Normal};
#[cfg(target_arch = "wasm32")]
use wasm_bindgen_test::wasm_bindgen_test as test;

use super::report::{Calibration, errors_against_truth};
use super::*;
use crate::synth::{BarRecordingSettings, SynthConfig, SyntheticScene};

/// The acceptance rig: three cameras 2 m from the volume, `positions` bar
/// positions with `noise_px` noise, a fraction `outliers` of the targets
/// moved anywhere; the ends in random order in each view.
fn bar_sequence(positions: usize, noise_px: f64, outliers: f64) -> (BarObservations, Vec<Camera>) {
    let scene = SyntheticScene::new(SynthConfig {
        camera_distance_m: Some(2.0),
        ..SynthConfig::default()
    });
    let truth = scene.cameras().to_vec();
    let recording = scene.bar_recording(&BarRecordingSettings {
        positions,
        noise_px,
        outlier_fraction: outliers,
        ..BarRecordingSettings::default()
    });
    let mut rng = SmallRng::seed_from_u64(11);
    let noise = Normal::new(0.0, noise_px).expect("σ");
    let frames = recording.unordered_views(11);
    // Three marks on a table 0.6 m high (origin, +x, +y) and a few
    // background points, as tie points.
    let marks = [
        Point3::new(0.0, 0.0, TABLE_HEIGHT_M),
        Point3::new(0.7, 0.0, TABLE_HEIGHT_M),
        Point3::new(0.0, 0.5, TABLE_HEIGHT_M),
        Point3::new(-0.5, 0.6, 1.6),
        Point3::new(0.5, 0.5, 1.4),
        Point3::new(0.3, -0.3, 0.5),
    ];
    let tie_points = marks
        .iter()
        .map(|mark| {
            truth
                .iter()
                .map(|camera| {
                    let uv = camera.project(mark)?;
                    let inside = (0.0..f64::from(camera.width_px)).contains(&uv.x)
                        && (0.0..f64::from(camera.height_px)).contains(&uv.y);
                    inside.then(|| {
                        uv + nalgebra::Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng))
                    })
                })
                .collect()
        })
        .collect();
    let observations = BarObservations {
        tie_points,
        cameras: truth.iter().map(ImageSize::from).collect(),
        frames,
        ends_labelled: false,
    };
    (observations, truth)
}

const TABLE_HEIGHT_M: f64 = 0.6;

#[test]
fn three_marks_set_the_world_frame() {
    let (observations, truth) = bar_sequence(150, 0.1, 0.0);
    let calibration = calibrate(
        &observations,
        &CalibrateConfig {
            world: WorldFrame::ThreePoints {
                origin: 0,
                x_axis: 1,
                plane: 2,
            },
            ..config()
        },
        &mut |_| {},
    )
    .expect("calibrates");
    // The marks' frame is the truth's world frame raised by the table;
    // a mark's 0.1 px noise tilts the axes by about 1 mrad over the
    // marks' 0.7 m, which moves cameras 2 m away by a few millimetres.
    for (found, camera) in calibration.cameras.iter().zip(&truth) {
        let expected =
            camera.world_from_camera.centre_in_world() - Vector3::new(0.0, 0.0, TABLE_HEIGHT_M);
        let error = (found.world_from_camera.centre_in_world() - expected).norm();
        println!(
            "{}: centre {error:.4} m from the truth in the marks' frame",
            found.name
        );
        assert!(error < 8e-3, "{}: {error} m", found.name);
    }
    let origin = calibration.tie_points[0].expect("origin adjusted");
    assert!(origin.coords.norm() < 1e-9);
    let plane = calibration.tie_points[2].expect("plane point");
    assert!(plane.z.abs() < 1e-9 && plane.y > 0.0);
    // A mark seen by fewer than two cameras cannot set the frame.
    let mut unseen = observations.clone();
    unseen.tie_points[1] = vec![None, None, None];
    let error = calibrate(
        &unseen,
        &CalibrateConfig {
            world: WorldFrame::ThreePoints {
                origin: 0,
                x_axis: 1,
                plane: 2,
            },
            ..config()
        },
        &mut |_| {},
    )
    .expect_err("unseen mark");
    assert_eq!(error, CalibrateError::ReferencePointMissing(1));
}

fn config() -> CalibrateConfig {
    CalibrateConfig {
        bar_length_m: 0.5,
        bundle: BundleConfig {
            image_sigma_px: 0.1,
            ..BundleConfig::default()
        },
        ..CalibrateConfig::default()
    }
}

fn check(calibration: &Calibration, truth: &[Camera]) {
    let report = &calibration.report;
    println!("{}", report.initialisation);
    println!(
        "bar {:.3} mm ± {:.4} %, σ₀ {:.3}, {} rejected, warnings {:?}",
        report.bar_mean_m * 1e3,
        report.bar_spread_m / 0.5 * 100.0,
        report.bundle.sigma0,
        report.bundle.rejected_observations.len(),
        report.warnings
    );
    for ((c, centre), camera) in errors_against_truth(&calibration.cameras, truth)
        .into_iter()
        .zip(truth)
    {
        println!(
            "{}: principal distance {:.4} %, centre {:.3} mm",
            camera.name,
            c * 100.0,
            centre * 1e3
        );
        assert!(c < 1e-3, "principal distance off by {c}");
        assert!(centre < 1e-3, "centre off by {centre} m");
    }
    assert!(report.bar_spread_m / 0.5 < 5e-4);
    let noise_estimate_px = report.bundle.sigma0 * 0.1;
    assert!(
        (noise_estimate_px - 0.1).abs() < 0.01,
        "noise estimate {noise_estimate_px}"
    );
}

#[test]
fn a_bar_sequence_calibrates_three_cameras_from_nothing() {
    let (observations, truth) = bar_sequence(300, 0.1, 0.0);
    let calibration = calibrate(&observations, &config(), &mut |_| {}).expect("calibrates");
    check(&calibration, &truth);
    assert_eq!(
        calibration.report.frames_used + calibration.report.frames_skipped,
        300
    );
}

#[test]
fn wrong_detections_do_not_spoil_the_calibration() {
    let (observations, truth) = bar_sequence(300, 0.1, 0.05);
    let calibration = calibrate(&observations, &config(), &mut |_| {}).expect("calibrates");
    check(&calibration, &truth);
    assert!(!calibration.report.bundle.rejected_observations.is_empty());
}

#[test]
fn degenerate_set_ups_are_named() {
    let (observations, _) = bar_sequence(60, 0.1, 0.0);
    // A camera that never sees the bar.
    let mut blind = observations.clone();
    for frame in &mut blind.frames {
        frame[2] = None;
    }
    for views in &mut blind.tie_points {
        views[2] = None;
    }
    assert!(matches!(
        calibrate(&blind, &config(), &mut |_| {}),
        Err(CalibrateError::CameraNeverSeesBar { camera: 2, .. })
    ));
    // A bar length that is not positive.
    let zero = CalibrateConfig {
        bar_length_m: 0.0,
        ..config()
    };
    assert_eq!(
        calibrate(&observations, &zero, &mut |_| {}).err(),
        Some(CalibrateError::BadBarLength(0.0))
    );
    // Fewer positions than the unknowns need.
    let few = BarObservations {
        frames: observations.frames[..3].to_vec(),
        ..observations.clone()
    };
    assert!(matches!(
        calibrate(&few, &config(), &mut |_| {}),
        Err(CalibrateError::TooFewPositions { .. })
    ));
    // Every position in one plane.
    let scene = SyntheticScene::new(SynthConfig {
        camera_distance_m: Some(2.0),
        ..SynthConfig::default()
    });
    let planar = BarObservations {
        frames: (0..80)
            .map(|k| {
                let [a, b] = scene.bar_at(k * 3);
                let flatten = |p: Point3<f64>| Point3::new(p.x, 0.1, p.z);
                scene
                    .cameras()
                    .iter()
                    .map(|camera| {
                        Some([camera.project(&flatten(a))?, camera.project(&flatten(b))?])
                    })
                    .collect()
            })
            .collect(),
        ..observations.clone()
    };
    let error = calibrate(&planar, &config(), &mut |_| {}).expect_err("planar");
    assert!(matches!(error, CalibrateError::Planar { .. }), "{error}");
    // NaN in a view.
    let mut nan = observations.clone();
    nan.frames[3][1] = Some([Point2::new(f64::NAN, 1.0), Point2::new(2.0, 3.0)]);
    assert!(matches!(
        calibrate(&nan, &config(), &mut |_| {}),
        Err(CalibrateError::BadFrame { frame: 3, .. })
    ));
}
