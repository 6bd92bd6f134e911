//! Tests of the bundle adjustment.

use nalgebra::{Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng, rngs::SmallRng};
#[cfg(target_arch = "wasm32")]
use wasm_bindgen_test::wasm_bindgen_test as test;

use super::normals::{Linearisation, bar_length_with_jacobian, linearise};
use super::problem::BlockMatrix;
use super::schur::{cholesky_factor_inverse, solve_held, solve_step};
use super::weights::{Residuals, Weights};
use super::*;
use crate::camera::Camera;
use crate::synth::{BarRecordingSettings, SynthConfig, SyntheticScene};

/// The synthetic rig and `positions` bar positions observed with
/// `noise_px` Gaussian noise, a fraction `outliers` of them moved
/// anywhere in the image; start values perturbed from the truth.
fn bar_problem(
    positions: usize,
    noise_px: f64,
    outliers: f64,
    seed: u64,
) -> (BundleProblem, Vec<Camera>) {
    let scene = SyntheticScene::new(SynthConfig {
        camera_distance_m: Some(2.0),
        ..SynthConfig::default()
    });
    let truth = scene.cameras().to_vec();
    let recording = scene.bar_recording(&BarRecordingSettings {
        positions,
        noise_px,
        outlier_fraction: outliers,
        seed,
        ..BarRecordingSettings::default()
    });
    let mut rng = SmallRng::seed_from_u64(seed);
    let starts: Vec<[Point3<f64>; 2]> = recording
        .ends
        .iter()
        .map(|ends| {
            ends.map(|end| end + Vector3::new(rng.random(), rng.random(), rng.random()) * 0.02)
        })
        .collect();
    let problem = BundleProblem::from_bar_views(
        scene.rough_cameras(),
        &recording.views,
        &starts,
        scene.config().bar_length_m,
    )
    .expect("one view per camera and start values per position");
    (problem, truth)
}

fn check_against_truth(
    solution: &BundleSolution,
    truth: &[Camera],
    noise_px: f64,
    config_sigma_px: f64,
) {
    for (found, true_camera) in solution.cameras.iter().zip(truth) {
        let c_error = (found.interior.principal_distance_px
            - true_camera.interior.principal_distance_px)
            .abs()
            / true_camera.interior.principal_distance_px;
        let centre_error = (found.world_from_camera.centre_in_world()
            - true_camera.world_from_camera.centre_in_world())
        .norm();
        let report =
            &solution.report.cameras[truth.iter().position(|t| t.name == found.name).unwrap_or(0)];
        println!(
            "{}: principal distance error {:.4} % (σ {:.4} %), centre error {:.3} mm (σ {:?} mm)",
            found.name,
            c_error * 100.0,
            report.sigmas[6].unwrap_or(0.0) / true_camera.interior.principal_distance_px * 100.0,
            centre_error * 1e3,
            report.sigmas[3..6]
                .iter()
                .map(|s| s.unwrap_or(0.0) * 1e3)
                .collect::<Vec<_>>()
        );
        assert!(
            c_error < 1e-3,
            "{}: principal distance off by {c_error}",
            found.name
        );
        assert!(
            centre_error < 1e-3,
            "{}: centre off by {centre_error} m",
            found.name
        );
    }
    let lengths: Vec<f64> = solution
        .report
        .bar_lengths_m
        .iter()
        .flatten()
        .copied()
        .collect();
    let mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
    let spread =
        (lengths.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lengths.len() as f64).sqrt();
    println!("bar {:.3} mm ± {:.4} %", mean * 1e3, spread / 0.5 * 100.0);
    assert!(spread / 0.5 < 5e-4, "bar spread {spread} m");
    // The residuals' RMS is below the noise by the share of the
    // observations spent on the unknowns; σ₀ corrects for it.
    let noise_estimate_px = solution.report.sigma0 * config_sigma_px;
    println!("image noise estimate {noise_estimate_px:.4} px");
    assert!(
        (noise_estimate_px - noise_px).abs() < 0.1 * noise_px,
        "noise estimate {noise_estimate_px} px for noise {noise_px} px"
    );
    for camera in &solution.report.cameras {
        assert!(camera.rms_px < noise_px, "RMS {} px", camera.rms_px);
    }
}

#[test]
fn a_bar_sequence_recovers_the_cameras() {
    let (problem, truth) = bar_problem(300, 0.1, 0.0, 1);
    let config = BundleConfig {
        image_sigma_px: 0.1,
        ..BundleConfig::default()
    };
    let mut iterations = 0;
    let solution = adjust(&problem, &config, &mut |_| iterations += 1).expect("adjusts");
    println!(
        "{:?} after {iterations} iterations, σ₀ {}",
        solution.report.termination, solution.report.sigma0
    );
    assert_eq!(solution.report.termination, Termination::Converged);
    assert!(solution.report.rejected_observations.is_empty());
    check_against_truth(&solution, &truth, 0.1, config.image_sigma_px);
    // The a-priori σ was right: σ₀ near 1, and the sigmas are small.
    assert!(
        (solution.report.sigma0 - 1.0).abs() < 0.1,
        "σ₀ {}",
        solution.report.sigma0
    );
    let c_sigma = solution.report.cameras[1].sigmas[6].expect("c free");
    assert!(c_sigma > 0.0 && c_sigma < 0.5, "σ(c) {c_sigma} px");
    assert!(
        solution.report.cameras[0].sigmas[0].is_none(),
        "reference pose held"
    );
}

#[test]
fn wrong_detections_are_rejected_and_reported() {
    let (problem, truth) = bar_problem(300, 0.1, 0.05, 2);
    let config = BundleConfig {
        image_sigma_px: 0.1,
        ..BundleConfig::default()
    };
    let solution = adjust(&problem, &config, &mut |_| {}).expect("adjusts");
    let rejected = solution.report.rejected_observations.len();
    println!("rejected {rejected} of {}", problem.observations.len());
    assert!(rejected as f64 > 0.04 * problem.observations.len() as f64);
    check_against_truth(&solution, &truth, 0.1, config.image_sigma_px);
}

#[test]
fn a_held_system_at_its_own_estimate_gives_the_full_step() {
    let (problem, _) = bar_problem(40, 0.1, 0.0, 7);
    let config = BundleConfig {
        image_sigma_px: 0.1,
        ..BundleConfig::default()
    };
    let blocks = validate(&problem, &config).expect("a valid problem");
    let masks: Vec<[bool; CAMERA_PARAMETERS]> = (0..problem.cameras.len())
        .map(|c| config.free.mask(c == config.reference_camera))
        .collect();
    assert_eq!(widest(&masks), 11);
    let layout = Layout::new(&masks, &blocks, problem.points.len());
    let estimate = Estimate {
        cameras: problem.cameras.clone(),
        points: problem.points.clone(),
    };
    let active = vec![true; problem.observations.len()];
    let mut weights = Weights::new(&config);
    weights.newton = true;
    let linearisation = Linearisation {
        problem: &problem,
        blocks: &blocks,
        active: &active,
        layout: &layout,
        weights: &weights,
    };
    let normals = linearise::<11>(linearisation, &estimate, None);
    let (full, factored, _) =
        solve_step(&normals, &blocks, &layout, 1e-3).expect("a positive definite system");
    let gradient = linearisation.gradient::<11>(&estimate);
    for (g, expected) in gradient.0.iter().zip(&normals.g_camera) {
        assert!(
            (g - expected).norm() <= 1e-9 * expected.norm(),
            "{g} vs {expected}"
        );
    }
    for (g, expected) in gradient.1.iter().zip(&normals.g_block) {
        assert!((g - expected).norm() <= 1e-9 * expected.norm().max(1e-12));
    }
    let held = solve_held(&normals, &factored, &blocks, &layout, &gradient)
        .expect("the held factors solve");
    for (a, b) in held.cameras.iter().zip(&full.cameras) {
        assert!((a - b).norm() <= 1e-9 * b.norm(), "{a} vs {b}");
    }
    for (a, b) in held.blocks.iter().zip(&full.blocks) {
        assert!((a - b).norm() <= 1e-9 * b.norm().max(1e-12), "{a} vs {b}");
    }
}

#[test]
fn the_block_factor_inverse_inverts() {
    let a = BlockMatrix::from_fn(|r, c| ((r * 7 + c * 3) % 5) as f64 - 2.0);
    let v = a * a.transpose() + BlockMatrix::identity() * 0.5;
    let l_inverse = cholesky_factor_inverse(&v).expect("positive definite");
    let v_inverse = l_inverse.transpose() * l_inverse;
    assert!((v_inverse * v - BlockMatrix::identity()).norm() < 1e-9);
    assert!(cholesky_factor_inverse(&(-v)).is_none());
}

#[test]
fn the_newton_weight_is_the_huber_cost_hessian() {
    // Cost of residual e: ρ(e) = huber(w |e|²); gradient ∇ρ/2 = ρ' w e
    // (the weight applied to e), Hessian ∇²ρ/2 = the 2 × 2 weight.
    let config = BundleConfig {
        image_sigma_px: 0.2,
        ..BundleConfig::default()
    };
    let mut weights = Weights::new(&config);
    let half_gradient = |weights: &Weights, e: Vector2<f64>| e * weights.image_weights(&e).1;
    for (e, newton) in [
        (Vector2::new(0.1, -0.05), false),
        (Vector2::new(0.1, -0.05), true),
        (Vector2::new(1.3, 0.7), true),
        (Vector2::new(-2.0, 0.4), true),
    ] {
        weights.newton = newton;
        let (root, _) = weights.image_weights(&e);
        let hessian = root.transpose() * root;
        let h = 1e-7;
        for k in 0..2 {
            let mut step = Vector2::zeros();
            step[k] = h;
            let numeric =
                (half_gradient(&weights, e + step) - half_gradient(&weights, e - step)) / (2.0 * h);
            let analytic = hessian.column(k);
            assert!(
                (numeric - analytic).norm() < 1e-5 * analytic.norm().max(1.0),
                "e {e:?}, column {k}: {numeric:?} vs {analytic:?}"
            );
        }
    }
}

#[test]
fn the_robust_scale_of_normal_residuals_is_their_sigma() {
    let mut rng = SmallRng::seed_from_u64(3);
    let sigma = 1.7;
    let image_s2: Vec<f64> = (0..20_000)
        .map(|_| {
            let e: Vector2<f64> = Vector2::new(
                rng.sample(rand_distr::StandardNormal),
                rng.sample(rand_distr::StandardNormal),
            ) * sigma;
            e.norm_squared()
        })
        .collect();
    let residuals = Residuals {
        image_s2,
        bar_cost: 0.0,
        rms_px: 0.0,
    };
    assert!((residuals.robust_scale() - sigma).abs() < 0.03 * sigma);
}

#[test]
fn the_bar_length_jacobian_matches_central_differences() {
    let (a, b) = (Point3::new(0.3, -0.2, 1.1), Point3::new(-0.1, 0.25, 0.9));
    let (_, d) = bar_length_with_jacobian(&a, &b);
    let h = 1e-6;
    for k in 0..3 {
        let mut step = Vector3::zeros();
        step[k] = h;
        let numeric = (bar_length_with_jacobian(&(a + step), &b).0
            - bar_length_with_jacobian(&(a - step), &b).0)
            / (2.0 * h);
        assert!((numeric - d[k]).abs() < 1e-8);
        let numeric_b = (bar_length_with_jacobian(&a, &(b + step)).0
            - bar_length_with_jacobian(&a, &(b - step)).0)
            / (2.0 * h);
        assert!((numeric_b + d[k]).abs() < 1e-8);
    }
}

#[test]
fn bad_problems_are_refused_with_the_reason() {
    let (problem, _) = bar_problem(20, 0.1, 0.0, 3);
    let config = BundleConfig::default();
    // Views and start values of different lengths are refused where they
    // enter, not cut to the shorter.
    let ends = [[Point3::origin(), Point3::new(0.5, 0.0, 0.0)]; 2];
    let seen = Some([
        nalgebra::Point2::new(1.0, 2.0),
        nalgebra::Point2::new(3.0, 4.0),
    ]);
    let two_cameras = problem.cameras[..2].to_vec();
    assert_eq!(
        BundleProblem::from_bar_views(two_cameras.clone(), &[vec![seen; 2]], &ends, 0.5).err(),
        Some(BundleError::PositionCount { views: 1, ends: 2 })
    );
    assert_eq!(
        BundleProblem::from_bar_views(two_cameras, &[vec![seen; 2], vec![seen; 3]], &ends, 0.5)
            .err(),
        Some(BundleError::ViewCount {
            position: 1,
            views: 3,
            cameras: 2
        })
    );
    let no_bar = BundleProblem {
        bars: Vec::new(),
        ..problem.clone()
    };
    assert_eq!(
        adjust(&no_bar, &config, &mut |_| {}).err(),
        Some(BundleError::NoScale)
    );
    // Issue 24, finding 2: everything held (`--fix exterior,interior`).
    let held = BundleConfig {
        free: ParameterGroups::default()
            .with_fixed(["exterior", "interior"])
            .expect("groups"),
        ..config
    };
    assert_eq!(
        adjust(&problem, &held, &mut |_| {}).err(),
        Some(BundleError::NothingFree)
    );
    let zero = BundleProblem {
        bar_length_m: 0.0,
        ..problem.clone()
    };
    assert_eq!(
        adjust(&zero, &config, &mut |_| {}).err(),
        Some(BundleError::BadBarLength(0.0))
    );
    let few = BundleProblem {
        observations: problem.observations[..12].to_vec(),
        ..problem.clone()
    };
    let error = adjust(&few, &config, &mut |_| {}).expect_err("too few");
    assert!(
        matches!(
            error,
            BundleError::CameraUnderdetermined { .. }
                | BundleError::TooFewObservations { .. }
                | BundleError::NoScale
        ),
        "{error}"
    );
    let mut nan = problem.clone();
    nan.observations[3].uv_px.x = f64::NAN;
    assert_eq!(
        adjust(&nan, &config, &mut |_| {}).err(),
        Some(BundleError::NonFinite("observation 3".into()))
    );
    assert!(matches!(
        ParameterGroups::default().with_fixed(["lens"]),
        Err(BundleError::UnknownGroup(_))
    ));
}
