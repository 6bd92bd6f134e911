//! System calibration speed: three cameras 2 m from the volume, 200, 500
//! and 1000 bar positions with 0.1 px noise.
//!
//! - `bundle/N`: the bundle adjustment alone, from a start perturbed from the
//!   truth (5 cm, 1–2°, 3 % principal distance, 2 cm per point), free:
//!   exterior, principal distance, principal point, k1, k2;
//! - `calibrate/N`: the whole chain from unordered detections (relative
//!   orientation, principal distance search, resection, two adjustments).
//!
//! - `bundle/field` and `calibrate/field`: the field-like wand of
//!   [`solver::synth::field`] (seed 1: four 2560 × 1600 cameras, 100 wand
//!   frames of which about 30 reach two cameras, 300 background points,
//!   1.5 px noise): the adjustment from a start perturbed from the truth
//!   (1 cm, 0.5°, 2 % principal distance, 1 cm per point; the gross errors
//!   left out so that the reference tools solve the same problem), and the
//!   whole chain from the digitised points (gross errors in) with the
//!   intrinsics known.
//!
//! Before timing, each size is solved once and its iterations, time per
//! iteration, the median and fastest of a few more solves (to set beside
//! the reference script's medians) and peak heap memory (counted by the
//! bench's allocator) are printed. With
//! `BODYCAP_BENCH_BUNDLE=DIR` the bundle problems are written there as JSON
//! for `solver/benches/bundle_reference.py`, which solves the same problems
//! from the same start with scipy and with Ceres through pycolmap (`cargo
//! xtask bench-calibrate` runs both).

use std::alloc::{GlobalAlloc, Layout, System};
use std::fmt::Write as _;
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use solver::bundle::{BundleConfig, BundleProblem, Observation, ParameterGroups, adjust};
use solver::calibrate::{BarObservations, CalibrateConfig, ImageSize, calibrate};
use solver::synth::field::{FieldWandSettings, field_wand};
use solver::synth::{BarRecordingSettings, SynthConfig, SyntheticScene};

const SIZES: [usize; 3] = [200, 500, 1000];
const NOISE_PX: f64 = 0.1;
/// Solves timed before criterion's runs, for the median and the fastest.
const SOLVES_TIMED: usize = 15;

/// The bundle problem (perturbed start) and the unordered detections of `positions`.
fn problems(positions: usize) -> (BundleProblem, BarObservations) {
    let scene = SyntheticScene::new(SynthConfig {
        camera_distance_m: Some(2.0),
        ..SynthConfig::default()
    });
    let recording = scene.bar_recording(&BarRecordingSettings {
        positions,
        noise_px: NOISE_PX,
        // Every frame: 1000 positions fit in the path's first minutes.
        frame_step: 1,
        ..BarRecordingSettings::default()
    });
    let mut rng = SmallRng::seed_from_u64(5);
    let starts: Vec<[Point3<f64>; 2]> = recording
        .ends
        .iter()
        .map(|ends| {
            ends.map(|end| end + Vector3::new(rng.random(), rng.random(), rng.random()) * 0.02)
        })
        .collect();
    let cameras = scene.rough_cameras();
    let problem = BundleProblem::from_bar_views(
        cameras,
        &recording.views,
        &starts,
        scene.config().bar_length_m,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let observations = BarObservations {
        cameras: scene.cameras().iter().map(ImageSize::from).collect(),
        frames: recording.unordered_views(5),
        tie_points: Vec::new(),
        ends_labelled: false,
    };
    (problem, observations)
}

/// The field-like problem: the bundle from a perturbed start (gross errors
/// left out) and the digitised observations with the true intrinsics.
fn field_problems() -> (BundleProblem, BarObservations, CalibrateConfig) {
    let wand = field_wand(&FieldWandSettings::default());
    let mut rng = SmallRng::seed_from_u64(9);
    let mut jitter = |scale: f64| {
        Vector3::new(
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
        ) * 2.0
            * scale
    };
    let cameras: Vec<_> = wand
        .cameras
        .iter()
        .map(|camera| {
            let mut start = camera.clone();
            let pose = &mut start.world_from_camera.0;
            pose.rotation *= UnitQuaternion::from_scaled_axis(jitter(0.5_f64.to_radians()));
            pose.translation.vector += jitter(0.01);
            start.interior.principal_distance_px *= 1.02;
            start
        })
        .collect();
    let starts: Vec<[Point3<f64>; 2]> = wand
        .ends
        .iter()
        .map(|ends| ends.map(|end| end + jitter(0.01)))
        .collect();
    let mut problem = BundleProblem::from_bar_views(
        cameras,
        &wand.clean_frames,
        &starts,
        FieldWandSettings::default().bar_length_m,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    // Frames seen by fewer than two cameras are no bars.
    let seen: Vec<usize> = wand
        .clean_frames
        .iter()
        .map(|views| views.iter().flatten().count())
        .collect();
    let keep: Vec<bool> = (0..problem.points.len())
        .map(|p| seen[p / 2] >= 2)
        .collect();
    problem.observations.retain(|o| keep[o.point]);
    problem.bars.retain(|[a, _]| keep[*a]);
    for (views, point) in wand.tie_points.iter().zip(&wand.tie_points_in_world) {
        let index = problem.points.len();
        let near: Vec<(usize, nalgebra::Point2<f64>)> = views
            .iter()
            .enumerate()
            .filter_map(|(c, uv)| Some((c, (*uv)?)))
            .filter(|(c, uv)| {
                wand.cameras[*c]
                    .project(point)
                    .is_some_and(|truth| (truth - uv).norm() < 10.0)
            })
            .collect();
        if near.len() < 2 {
            continue;
        }
        problem.points.push(point + jitter(0.01));
        for (camera, uv_px) in near {
            problem.observations.push(Observation {
                camera,
                point: index,
                uv_px,
            });
        }
    }
    let observations = BarObservations {
        cameras: wand.cameras.iter().map(ImageSize::from).collect(),
        frames: wand.frames.clone(),
        tie_points: wand.tie_points.clone(),
        ends_labelled: true,
    };
    let config = CalibrateConfig {
        bar_length_m: FieldWandSettings::default().bar_length_m,
        known_interiors: Some(wand.cameras.iter().map(|c| c.interior).collect()),
        bundle: BundleConfig {
            free: ParameterGroups::EXTERIOR_ONLY,
            ..BundleConfig::default()
        },
        ..CalibrateConfig::default()
    };
    (problem, observations, config)
}

fn bundle_config() -> BundleConfig {
    BundleConfig {
        image_sigma_px: NOISE_PX,
        ..BundleConfig::default()
    }
}

/// Counts the bytes allocated, to report the peak memory of a solve.
struct CountingAllocator;

static ALLOCATED_BYTES: AtomicUsize = AtomicUsize::new(0);
static PEAK_BYTES: AtomicUsize = AtomicUsize::new(0);

#[allow(
    unsafe_code,
    reason = "a counting wrapper around the system allocator, to report peak memory"
)]
// SAFETY: every call is forwarded unchanged to the system allocator; the
// counters only observe sizes.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract is the system allocator's.
        let pointer = unsafe { System.alloc(layout) };
        if !pointer.is_null() {
            let now = ALLOCATED_BYTES.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK_BYTES.fetch_max(now, Ordering::Relaxed);
        }
        pointer
    }

    unsafe fn dealloc(&self, pointer: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is the system allocator's.
        unsafe { System.dealloc(pointer, layout) };
        ALLOCATED_BYTES.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, pointer: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: the caller's contract is the system allocator's.
        let moved = unsafe { System.realloc(pointer, layout, new_size) };
        if !moved.is_null() {
            let now = if new_size >= layout.size() {
                ALLOCATED_BYTES.fetch_add(new_size - layout.size(), Ordering::Relaxed) + new_size
                    - layout.size()
            } else {
                ALLOCATED_BYTES.fetch_sub(layout.size() - new_size, Ordering::Relaxed)
            };
            PEAK_BYTES.fetch_max(now, Ordering::Relaxed);
        }
        moved
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Peak heap memory `work` adds, kibibytes.
fn peak_kib(work: impl FnOnce()) -> usize {
    let before = ALLOCATED_BYTES.load(Ordering::Relaxed);
    PEAK_BYTES.store(before, Ordering::Relaxed);
    work();
    (PEAK_BYTES.load(Ordering::Relaxed) - before) / 1024
}

/// The problem as JSON for the reference script.
fn problem_json(problem: &BundleProblem, image_sigma_px: f64) -> String {
    let mut text = String::from("{\"bar_length_m\": ");
    let (width, height) = problem
        .cameras
        .first()
        .map_or((0, 0), |c| (c.width_px, c.height_px));
    let _ = write!(
        text,
        "{}, \"image_sigma_px\": {image_sigma_px}, \"bar_sigma_m\": {}, \"width_px\": {width}, \"height_px\": {height}, \"cameras\": [",
        problem.bar_length_m,
        bundle_config().bar_length_sigma_m
    );
    for (k, camera) in problem.cameras.iter().enumerate() {
        let pose = camera.world_from_camera.0;
        let q = pose.rotation.quaternion();
        let i = &camera.interior;
        let _ = write!(
            text,
            "{}{{\"c\": {}, \"u0\": {}, \"v0\": {}, \"k1\": {}, \"k2\": {}, \"rotation_wxyz\": [{}, {}, {}, {}], \"centre_m\": [{}, {}, {}]}}",
            if k > 0 { ", " } else { "" },
            i.principal_distance_px,
            i.principal_point_px.x,
            i.principal_point_px.y,
            i.distortion.k1,
            i.distortion.k2,
            q.w,
            q.i,
            q.j,
            q.k,
            pose.translation.vector.x,
            pose.translation.vector.y,
            pose.translation.vector.z
        );
    }
    text.push_str("], \"points_m\": [");
    for (k, p) in problem.points.iter().enumerate() {
        let _ = write!(
            text,
            "{}[{}, {}, {}]",
            if k > 0 { ", " } else { "" },
            p.x,
            p.y,
            p.z
        );
    }
    text.push_str("], \"observations\": [");
    for (k, o) in problem.observations.iter().enumerate() {
        let _ = write!(
            text,
            "{}[{}, {}, {}, {}]",
            if k > 0 { ", " } else { "" },
            o.camera,
            o.point,
            o.uv_px.x,
            o.uv_px.y
        );
    }
    text.push_str("], \"bars\": [");
    for (k, [a, b]) in problem.bars.iter().enumerate() {
        let _ = write!(text, "{}[{a}, {b}]", if k > 0 { ", " } else { "" });
    }
    text.push_str("]}");
    text
}

#[allow(
    clippy::disallowed_methods,
    reason = "the bench hands its problems to the reference script"
)]
fn export(dir: &str, name: &str, problem: &BundleProblem, image_sigma_px: f64) {
    let path = std::path::Path::new(dir).join(format!("bundle_{name}.json"));
    let written = std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&path, problem_json(problem, image_sigma_px)));
    if let Err(error) = written {
        eprintln!("cannot write {}: {error}", path.display());
    }
}

#[allow(
    clippy::disallowed_methods,
    reason = "the bench times one solve with the wall clock before criterion's runs"
)]
fn calibration(c: &mut Criterion) {
    let export_dir = std::env::var("BODYCAP_BENCH_BUNDLE").ok();
    let mut group = c.benchmark_group("calibration");
    group.sample_size(20);
    for positions in SIZES {
        let (problem, observations) = problems(positions);
        if let Some(dir) = &export_dir {
            export(dir, &positions.to_string(), &problem, NOISE_PX);
        }
        let config = bundle_config();
        let start = Instant::now();
        let mut iterations = 0_u32;
        let verbose = std::env::var_os("BODYCAP_BENCH_VERBOSE").is_some();
        let Ok(solution) = adjust(&problem, &config, &mut |report| {
            iterations += 1;
            if verbose {
                println!("  {report:?}");
            }
        }) else {
            eprintln!("bundle {positions}: the adjustment refused the problem");
            continue;
        };
        let elapsed = start.elapsed().as_secs_f64();
        // The machine's speed drifts: the median and the fastest of a few
        // solves, to set beside the reference script's.
        let mut times_ms: Vec<f64> = (0..SOLVES_TIMED)
            .map(|_| {
                let start = Instant::now();
                black_box(adjust(&problem, &config, &mut |_| {}).ok());
                start.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times_ms.sort_by(f64::total_cmp);
        let peak = peak_kib(|| {
            black_box(adjust(&problem, &config, &mut |_| {}).ok());
        });
        println!(
            "bodycap bundle {positions}: {} observations, {iterations} iterations ({:?}), first solve {:.2} ms, median of {SOLVES_TIMED} {:.2} ms (fastest {:.2} ms), {:.3} ms per iteration, RMS {:.4} px, σ₀ {:.3}, peak heap {peak} KiB",
            problem.observations.len(),
            solution.report.termination,
            elapsed * 1e3,
            times_ms[SOLVES_TIMED / 2],
            times_ms[0],
            times_ms[SOLVES_TIMED / 2] / f64::from(iterations.max(1)),
            (solution
                .report
                .cameras
                .iter()
                .map(|c| c.rms_px * c.rms_px * c.observations as f64)
                .sum::<f64>()
                / solution
                    .report
                    .cameras
                    .iter()
                    .map(|c| c.observations as f64)
                    .sum::<f64>())
            .sqrt(),
            solution.report.sigma0,
        );
        let calibrate_config = CalibrateConfig {
            bar_length_m: problem.bar_length_m,
            bundle: config,
            ..CalibrateConfig::default()
        };
        let mut calibrate_iterations = 0;
        let start = Instant::now();
        let mut calibrated = None;
        let peak = peak_kib(|| {
            calibrated = calibrate(&observations, &calibrate_config, &mut |step| {
                calibrate_iterations += 1;
                if std::env::var_os("BODYCAP_BENCH_VERBOSE").is_some() {
                    println!("  {step:?}");
                }
            })
            .ok();
        });
        println!(
            "bodycap calibrate {positions}: {:.1} ms, {calibrate_iterations} iterations in both passes, {}, peak heap {peak} KiB",
            start.elapsed().as_secs_f64() * 1e3,
            calibrated.map_or_else(|| "failed".to_owned(), |c| c.report.initialisation)
        );
        group.bench_function(format!("bundle/{positions}"), |b| {
            b.iter(|| adjust(black_box(&problem), &config, &mut |_| {}));
        });
        group.bench_function(format!("calibrate/{positions}"), |b| {
            b.iter(|| calibrate(black_box(&observations), &calibrate_config, &mut |_| {}));
        });
    }
    field_calibration(&mut group, export_dir.as_deref());
    group.finish();
}

/// The field-like problem's figures and benchmarks.
#[allow(
    clippy::disallowed_methods,
    reason = "the bench times solves with the wall clock before criterion's runs"
)]
fn field_calibration(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    export_dir: Option<&str>,
) {
    let (problem, observations, calibrate_config) = field_problems();
    let config = BundleConfig {
        image_sigma_px: FieldWandSettings::default().noise_px,
        ..BundleConfig::default()
    };
    if let Some(dir) = export_dir {
        export(dir, "field", &problem, config.image_sigma_px);
    }
    let mut iterations = 0_u32;
    let mut times_ms: Vec<f64> = (0..SOLVES_TIMED)
        .map(|_| {
            let start = Instant::now();
            black_box(adjust(&problem, &config, &mut |_| iterations += 1).ok());
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times_ms.sort_by(f64::total_cmp);
    let solved = adjust(&problem, &config, &mut |_| {});
    println!(
        "bodycap bundle field: {} observations, {} iterations, median of {SOLVES_TIMED} {:.2} ms (fastest {:.2} ms), σ₀ {}",
        problem.observations.len(),
        iterations / SOLVES_TIMED as u32,
        times_ms[SOLVES_TIMED / 2],
        times_ms[0],
        solved.map_or_else(|e| e.to_string(), |s| format!("{:.3}", s.report.sigma0))
    );
    let start = Instant::now();
    let mut calibrated = None;
    let peak = peak_kib(|| {
        calibrated = calibrate(&observations, &calibrate_config, &mut |_| {}).ok();
    });
    println!(
        "bodycap calibrate field: {:.1} ms, peak heap {peak} KiB, {}",
        start.elapsed().as_secs_f64() * 1e3,
        calibrated.map_or_else(
            || "failed".to_owned(),
            |c| format!(
                "wand score {:.3} %: {}",
                c.report.wand_score.percent(),
                c.report.initialisation
            )
        )
    );
    group.bench_function("bundle/field", |b| {
        b.iter(|| adjust(black_box(&problem), &config, &mut |_| {}));
    });
    group.bench_function("calibrate/field", |b| {
        b.iter(|| calibrate(black_box(&observations), &calibrate_config, &mut |_| {}));
    });
}

criterion_group!(benches, calibration);
criterion_main!(benches);
