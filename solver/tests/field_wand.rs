//! Issue 23's acceptance: the wand calibration on field-like data
//! ([`solver::synth::field`]: four 2560 × 1600 cameras, some facing each
//! other, strong radial distortion, about 30 of 100 wand frames in two or
//! more cameras, 300 background points, 1.5 px noise, 2 % gross errors),
//! over many seeds, with the intrinsics known and unknown, and with the
//! command line's defaults (a-priori σ 0.5 px: no hints).
//!
//! Native only: twenty calibrations are too slow for the wasm test run,
//! which runs the generator's own test.
#![cfg(not(target_arch = "wasm32"))]
#![allow(
    clippy::expect_used,
    reason = "test code: a failed set-up should stop the test"
)]

use nalgebra::{Matrix3, Point3, Vector3};
use solver::bundle::{BundleConfig, ParameterGroups};
use solver::calibrate::{
    BarObservations, CalibrateConfig, Calibration, ImageSize, calibrate, free_lengths,
};
use solver::camera::Camera;
use solver::synth::field::{FieldWand, FieldWandSettings, field_wand};

const SEEDS: u64 = 20;

fn observations(wand: &FieldWand) -> BarObservations {
    BarObservations {
        cameras: wand.cameras.iter().map(ImageSize::from).collect(),
        frames: wand.frames.clone(),
        tie_points: wand.tie_points.clone(),
        ends_labelled: true,
    }
}

fn config(wand: &FieldWand, known: bool) -> CalibrateConfig {
    CalibrateConfig {
        bar_length_m: FieldWandSettings::default().bar_length_m,
        known_interiors: known.then(|| wand.cameras.iter().map(|c| c.interior).collect()),
        bundle: BundleConfig {
            free: if known {
                ParameterGroups::EXTERIOR_ONLY
            } else {
                ParameterGroups::default()
            },
            ..BundleConfig::default()
        },
        ..CalibrateConfig::default()
    }
}

/// The centres of `found` moved onto the truth's by the rigid motion that
/// fits them best (Kabsch): per camera the distance left, metres.
fn centre_errors(found: &[Camera], truth: &[Camera]) -> Vec<f64> {
    let a: Vec<Point3<f64>> = found
        .iter()
        .map(|c| c.world_from_camera.centre_in_world())
        .collect();
    let b: Vec<Point3<f64>> = truth
        .iter()
        .map(|c| c.world_from_camera.centre_in_world())
        .collect();
    let mean =
        |p: &[Point3<f64>]| p.iter().fold(Vector3::zeros(), |s, q| s + q.coords) / p.len() as f64;
    let (ma, mb) = (mean(&a), mean(&b));
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(&b) {
        h += (p.coords - ma) * (q.coords - mb).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u.expect("U"), svd.v_t.expect("Vᵀ"));
    let mut d = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let rotation = v_t.transpose() * d * u.transpose();
    a.iter()
        .zip(&b)
        .map(|(p, q)| (rotation * (p.coords - ma) + mb - q.coords).norm())
        .collect()
}

/// The wand score (percent) that the digitising noise alone gives with the
/// true cameras, over the positions the calibration scored.
fn floor_percent(wand: &FieldWand, calibration: &Calibration) -> f64 {
    let frames: Vec<_> = calibration
        .report
        .wand_score
        .frames
        .iter()
        .map(|frame| wand.clean_frames[*frame].clone())
        .collect();
    let lengths: Vec<f64> = free_lengths(&wand.cameras, &frames)
        .into_iter()
        .map(|l| l.expect("seen in two views").0)
        .collect();
    let mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
    let variance = lengths.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lengths.len() as f64;
    variance.sqrt() / mean * 100.0
}

struct Outcome {
    score_percent: f64,
    floor_percent: f64,
    worst_centre_fraction: f64,
    good: bool,
}

fn run(seed: u64, known: bool) -> Result<Outcome, String> {
    run_with(seed, known, &|_| {})
}

/// [`run`] with the configuration changed by `change`.
fn run_with(
    seed: u64,
    known: bool,
    change: &dyn Fn(&mut CalibrateConfig),
) -> Result<Outcome, String> {
    let wand = field_wand(&FieldWandSettings {
        seed,
        ..FieldWandSettings::default()
    });
    let mut config = config(&wand, known);
    change(&mut config);
    let calibration =
        calibrate(&observations(&wand), &config, &mut |_| {}).map_err(|e| e.to_string())?;
    let report = &calibration.report;
    let score_percent = report.wand_score.percent();
    let floor_percent = floor_percent(&wand, &calibration);
    let volume = wand.volume_size_m();
    let worst = centre_errors(&calibration.cameras, &wand.cameras)
        .into_iter()
        .fold(0.0, f64::max);
    println!(
        "seed {seed:>2}: wand score {score_percent:.3} % (floor {floor_percent:.3} %, ratio {:.3}); {} ill-conditioned left out; worst centre {:.2} mm ({:.3} % of the {volume:.2} m volume); σ est {:.2} px, {} left out, {} rejected; doubts {:?}",
        score_percent / floor_percent,
        report.wand_score.ill_conditioned.len(),
        worst * 1e3,
        worst / volume * 100.0,
        report.estimated_sigma_px,
        report.left_out_observations,
        report.bundle.rejected_observations.len(),
        report.doubts
    );
    Ok(Outcome {
        score_percent,
        floor_percent,
        worst_centre_fraction: worst / volume,
        good: report.is_good(),
    })
}

#[test]
fn known_intrinsics_calibrate_nineteen_of_twenty_field_wands() {
    let mut good = 0;
    for seed in 1..=SEEDS {
        match run(seed, true) {
            Ok(outcome) => {
                let ratio = outcome.score_percent / outcome.floor_percent;
                let holds = (ratio - 1.0).abs() <= 0.15 && outcome.worst_centre_fraction <= 0.005;
                if holds {
                    good += 1;
                } else {
                    println!("seed {seed}: calibrated but outside the acceptance");
                }
            }
            Err(error) => println!("seed {seed}: {error}"),
        }
    }
    println!("known intrinsics: {good} of {SEEDS} seeds within the acceptance");
    assert!(good >= 19, "{good} of {SEEDS}");
}

#[test]
fn unknown_intrinsics_calibrate_or_say_what_is_missing() {
    let (mut calibrated, mut good) = (0, 0);
    for seed in 1..=SEEDS {
        match run(seed, false) {
            Ok(outcome) => {
                calibrated += 1;
                // Reported good means good: the cameras where they are and
                // the wand score near its floor.
                if outcome.good {
                    good += 1;
                    assert!(
                        outcome.worst_centre_fraction <= 0.01,
                        "seed {seed}: reported good with a centre {:.2} % of the volume off",
                        outcome.worst_centre_fraction * 100.0
                    );
                    assert!(
                        outcome.score_percent <= 1.3 * outcome.floor_percent,
                        "seed {seed}: reported good with a wand score {:.3} % over its floor {:.3} %",
                        outcome.score_percent,
                        outcome.floor_percent
                    );
                }
            }
            Err(error) => {
                println!("seed {seed}: refused: {error}");
                assert!(error.len() > 20, "{error}");
            }
        }
    }
    println!("unknown intrinsics: {calibrated} of {SEEDS} seeds calibrated, {good} reported good");
    // Refusing is allowed, but a chain that refused everything would pass
    // the loop above unseen: most seeds calibrate (20 of 20 when written).
    assert!(calibrated >= 15, "{calibrated} of {SEEDS} calibrated");
}

/// Intrinsics that are wrong (one camera's principal distance 4 % or 12 %
/// off, held) cannot be reported as a good calibration: they are refused,
/// or calibrated and called doubtful. At 4 % every seed calibrated when this
/// was written (only freeing the held principal distance gives it away on
/// most); at 12 % every seed was refused.
#[test]
fn wrong_intrinsics_are_not_reported_good() {
    let mut judged = 0;
    for factor in [1.04, 1.12] {
        for seed in 1..=5 {
            let outcome = run_with(seed, true, &|config| {
                if let Some(known) = config.known_interiors.as_mut() {
                    known[1].principal_distance_px *= factor;
                }
            });
            match outcome {
                Ok(outcome) => {
                    judged += 1;
                    assert!(
                        !outcome.good,
                        "seed {seed}: intrinsics {factor}× off reported good"
                    );
                }
                Err(error) => println!("seed {seed}: intrinsics {factor}× off refused: {error}"),
            }
        }
    }
    // Refusing wrong intrinsics is fine, but the verdict must be tested.
    assert!(judged >= 1, "no seed calibrated with the wrong intrinsics");
}

/// Without background points the wand alone must carry the geometry: about
/// 30 frames in two or more of four cameras. With unknown intrinsics that is
/// too little; the calibration refuses, naming the counts per pair, or is
/// reported doubtful — or, where good, is good.
#[test]
fn the_wand_alone_with_unknown_intrinsics_is_not_passed_off_as_good() {
    for seed in 1..=8 {
        let wand = field_wand(&FieldWandSettings {
            seed,
            ..FieldWandSettings::default()
        });
        let mut observations = observations(&wand);
        observations.tie_points.clear();
        match calibrate(&observations, &config(&wand, false), &mut |_| {}) {
            Err(error) => {
                let text = error.to_string();
                println!("seed {seed}: refused: {text}");
                assert!(
                    text.contains("correspondences") || text.contains("camera"),
                    "{text}"
                );
            }
            Ok(calibration) => {
                let report = &calibration.report;
                let worst = centre_errors(&calibration.cameras, &wand.cameras)
                    .into_iter()
                    .fold(0.0, f64::max);
                println!(
                    "seed {seed}: calibrated, {}; worst centre {:.1} mm; doubts {:?}",
                    if report.is_good() { "good" } else { "doubtful" },
                    worst * 1e3,
                    report.doubts
                );
                if report.is_good() {
                    assert!(
                        worst <= 0.01 * wand.volume_size_m(),
                        "seed {seed}: good but {worst} m off"
                    );
                }
            }
        }
    }
}

/// Points only near the images' centres cannot determine the radial
/// distortion: it is held (with a warning and a doubt), not estimated
/// wildly. The paper's rig (three 768 × 576 cameras 2 m away, a 0.5 m bar,
/// 1 px noise), its bar kept only where it stays within a fifth of the
/// image width of every centre.
#[test]
fn distortion_the_data_cannot_determine_is_held() {
    use solver::synth::{BarRecordingSettings, SynthConfig, SyntheticScene};
    let scene = SyntheticScene::new(SynthConfig {
        camera_distance_m: Some(2.0),
        ..SynthConfig::default()
    });
    let recording = scene.bar_recording(&BarRecordingSettings {
        positions: 1500,
        noise_px: 1.0,
        frame_step: 1,
        ..BarRecordingSettings::default()
    });
    let central = |camera: &Camera, uv: &nalgebra::Point2<f64>| {
        let centre = nalgebra::Point2::new(
            f64::from(camera.width_px) / 2.0,
            f64::from(camera.height_px) / 2.0,
        );
        (uv - centre).norm() < CENTRAL_RADIUS * f64::from(camera.width_px)
    };
    let frames: Vec<_> = recording
        .views
        .iter()
        .map(|views| {
            views
                .iter()
                .zip(scene.cameras())
                .map(|(view, camera)| {
                    view.filter(|[a, b]| central(camera, a) && central(camera, b))
                })
                .collect::<Vec<_>>()
        })
        .filter(|views: &Vec<_>| views.iter().flatten().count() >= 2)
        .collect();
    println!("{} central positions", frames.len());
    let observations = BarObservations {
        cameras: scene.cameras().iter().map(ImageSize::from).collect(),
        frames,
        tie_points: Vec::new(),
        ends_labelled: true,
    };
    let config = CalibrateConfig {
        bar_length_m: scene.config().bar_length_m,
        bundle: BundleConfig {
            image_sigma_px: 1.0,
            ..BundleConfig::default()
        },
        ..CalibrateConfig::default()
    };
    let calibration = calibrate(&observations, &config, &mut |_| {}).expect("calibrates");
    let report = &calibration.report;
    println!("warnings {:?}\ndoubts {:?}", report.warnings, report.doubts);
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.contains("radial distortion"))
    );
    assert!(!report.is_good());
    for camera in &calibration.cameras {
        let k1 = camera.interior.distortion.k1;
        assert!(
            k1.abs() < 1e-12,
            "{}: k1 {k1}, not held at its start",
            camera.name
        );
    }
}

/// Points kept within this fraction of the image width of its centre.
const CENTRAL_RADIUS: f64 = 0.2;
