//! The whole marker fit of a real trial, as `bodycap fit` runs it on one
//! thread: `tests/data/opensim_hamner` (41 skin markers, 600 frames at 60 Hz,
//! and its 300-frame static trial), `--markers opensim-gait --static … --out
//! run.bvh --angles run.mot`: reading both trials, the static calibration
//! (joint centres, scaling, placement), 600 tracked frames, the BVH and the
//! `.mot` written. The goal: at most 2 s on one core.

use std::path::PathBuf;

use bridge::commands::fit::{FitArgs, HipCentreArg, run};
use criterion::{Criterion, criterion_group, criterion_main};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/data/opensim_hamner")
        .join(name)
}

fn fit_a_real_run(c: &mut Criterion) {
    let out = std::env::temp_dir().join(format!("bodycap-bench-fit-{}", std::process::id()));
    if let Err(error) = std::fs::create_dir_all(&out) {
        eprintln!("cannot make {}: {error}", out.display());
        return;
    }
    let args = FitArgs {
        input: data("subject02_running.trc"),
        markers: "opensim-gait".into(),
        out: out.join("run.bvh"),
        angles: Some(out.join("run.mot")),
        up: None,
        sigma: 0.002,
        shape_frames: 10,
        static_trial: Some(data("subject02_static.trc")),
        markers_out: None,
        functional: None,
        hip_centre: HipCentreArg::Harrington,
        smoothness: None,
        keep_placement: false,
        max_gap_s: 0.2,
    };
    let mut group = c.benchmark_group("fit_opensim");
    group.sample_size(10);
    group.bench_function("hamner_run_600_frames_with_static", |b| {
        b.iter(|| run(&args).map(|summary| summary.frames));
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&out);
}

criterion_group!(benches, fit_a_real_run);
criterion_main!(benches);
