//! Detection speed at realistic sizes: 60 targets of σ 1.5 px at 768×576,
//! 1280×720 and 1920×1080, default mode and OpenPTV mode.
//!
//! With `BODYCAP_BENCH_FRAMES=DIR` the frames are also written there as PGM,
//! so that `solver/benches/opencv_detect.py` times OpenCV on the very same
//! images (`cargo xtask bench-detect` runs both).

use std::fmt::Write as _;
use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use solver::detect::{
    DetectConfig, Detector, OPENPTV_HIGHPASS_HALF_WIDTH_PX, OpenPtvTargetParams, detect,
    detect_openptv, openptv_highpass,
};
use solver::synth::{SpotField, nearest_rms_px, spot_field};

const SIZES: [(u32, u32); 3] = [(768, 576), (1280, 720), (1920, 1080)];

const OPENPTV_PARAMS: OpenPtvTargetParams = OpenPtvTargetParams {
    threshold_grey: 20,
    discontinuity_grey: 100,
    min_pixels: 2,
    max_pixels: 500,
    min_extent_x_px: 1,
    max_extent_x_px: 100,
    min_extent_y_px: 1,
    max_extent_y_px: 100,
    min_sum_grey: 80,
};

#[allow(
    clippy::disallowed_methods,
    reason = "the bench hands its frames to the OpenCV script"
)]
fn write_frame(dir: &str, image: &solver::GrayImage, centres: &[nalgebra::Point2<f64>]) {
    let (width, height) = (image.width(), image.height());
    let mut pgm = format!("P5\n{width} {height}\n255\n").into_bytes();
    pgm.extend_from_slice(image.pixels());
    let truth = centres.iter().fold(String::new(), |mut text, c| {
        let _ = writeln!(text, "{} {}", c.x, c.y);
        text
    });
    let base = std::path::Path::new(dir).join(format!("spots_{width}x{height}"));
    let written = std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(base.with_extension("pgm"), pgm))
        .and_then(|()| std::fs::write(format!("{}_truth.txt", base.display()), truth));
    if let Err(error) = written {
        eprintln!("cannot write {}: {error}", base.display());
    }
}

fn rms_px(found: &[solver::detect::Target], centres: &[nalgebra::Point2<f64>]) -> f64 {
    let positions: Vec<_> = found.iter().map(|t| t.position_px).collect();
    nearest_rms_px(&positions, centres)
}

fn detection(c: &mut Criterion) {
    let frames_dir = std::env::var("BODYCAP_BENCH_FRAMES").ok();
    let mut group = c.benchmark_group("detect");
    for (width, height) in SIZES {
        let (image, centres) = spot_field(&SpotField {
            width_px: width,
            height_px: height,
            ..SpotField::default()
        });
        if let Some(dir) = &frames_dir {
            write_frame(dir, &image, &centres);
        }
        let found = detect(&image, &DetectConfig::default());
        assert_eq!(
            found.len(),
            centres.len(),
            "{width}×{height}: the bench must find every spot"
        );
        let hp = openptv_highpass(&image, OPENPTV_HIGHPASS_HALF_WIDTH_PX);
        println!(
            "bodycap {width}x{height}: centroid RMS {:.4} px default, {:.4} px OpenPTV mode",
            rms_px(&found, &centres),
            rms_px(&detect_openptv(&hp, &OPENPTV_PARAMS), &centres)
        );
        group.throughput(Throughput::Bytes(u64::from(width * height)));
        let mut detector = Detector::new(DetectConfig::default());
        group.bench_function(format!("default/{width}x{height}"), |b| {
            b.iter(|| detector.detect(black_box(&image)));
        });
        // The floor: one vectorised read of every byte (a maximum).
        group.bench_function(format!("one-pass/{width}x{height}"), |b| {
            b.iter(|| {
                black_box(&image)
                    .pixels()
                    .iter()
                    .fold(0_u8, |m, &v| m.max(v))
            });
        });
        group.bench_function(format!("openptv/{width}x{height}"), |b| {
            b.iter(|| {
                let hp = openptv_highpass(black_box(&image), OPENPTV_HIGHPASS_HALF_WIDTH_PX);
                detect_openptv(&hp, &OPENPTV_PARAMS)
            });
        });
    }
    group.finish();
}

criterion_group!(benches, detection);
criterion_main!(benches);
