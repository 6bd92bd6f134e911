//! `bodycap import VIDEOS… --out CAPTURE` as a user with phone videos runs
//! it: Pose2Sim's demo videos (H.264 and VP9, portrait, 60 fps) keep their
//! rate, size and frame count; videos that start at different times are
//! aligned; videos of different rates are refused by name.

use std::path::{Path, PathBuf};
use std::process::Command;

use bodycap_tests::bridge::ScratchWebDir;
use bridge::commands::import::{ImportArgs, run as import};
use bridge::recording::Capture;

fn demo(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/pose2sim_demo/videos")
        .join(name)
}

/// A test-pattern video made by ffmpeg: `frames` at `rate` fps, its
/// timestamps starting at `start_s`.
fn pattern(path: &Path, rate: u32, frames: u32, start_s: f64) -> anyhow::Result<()> {
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "lavfi", "-i"])
        .arg(format!("testsrc=size=64x48:rate={rate}"))
        .args([
            "-frames:v",
            &frames.to_string(),
            "-pix_fmt",
            "yuv420p",
            "-output_ts_offset",
        ])
        .arg(format!("{start_s}"))
        .arg(path)
        .status()?;
    anyhow::ensure!(
        status.success(),
        "ffmpeg could not write {}",
        path.display()
    );
    Ok(())
}

#[test]
fn the_demo_videos_import_at_their_own_rate_and_size() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("video-import")?;
    let out = scratch.path().join("demo");
    let summary = import(&ImportArgs {
        images: vec![demo("cam01.mp4"), demo("cam02.mp4")],
        out: out.clone(),
        fps: None,
    })?;
    assert_eq!((summary.cameras, summary.frame_sets), (2, 100));
    let capture = Capture::open(&out)?;
    assert!(
        (capture.header.frame_rate_hz - 60.0).abs() < 1e-9,
        "{}",
        capture.header.frame_rate_hz
    );
    let images = capture.images(50)?;
    // Portrait, as filmed.
    assert_eq!((images[0].width(), images[0].height()), (1080, 1920));
    assert_eq!((images[1].width(), images[1].height()), (1080, 1920));
    // A person and a lab: not a blank frame.
    let mean = images[1]
        .pixels()
        .iter()
        .map(|&v| f64::from(v))
        .sum::<f64>()
        / images[1].pixels().len() as f64;
    assert!(mean > 20.0 && mean < 235.0, "{mean}");
    Ok(())
}

#[test]
fn videos_starting_apart_are_aligned_and_other_rates_refused() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("video-align")?;
    let (early, late, fast) = (
        scratch.path().join("early.mp4"),
        scratch.path().join("late.mp4"),
        scratch.path().join("fast.mp4"),
    );
    pattern(&early, 25, 20, 0.0)?;
    // Starts 0.2 s (5 frames) later and runs 3 frames longer.
    pattern(&late, 25, 18, 0.2)?;
    pattern(&fast, 50, 20, 0.0)?;
    let summary = import(&ImportArgs {
        images: vec![early.clone(), late.clone()],
        out: scratch.path().join("aligned"),
        fps: None,
    })?;
    // early has frames 5..20 left after the 5 it drops: 15 shared.
    assert_eq!((summary.cameras, summary.frame_sets), (2, 15));
    let error = import(&ImportArgs {
        images: vec![early.clone(), fast.clone()],
        out: scratch.path().join("mixed"),
        fps: None,
    })
    .expect_err("two rates")
    .to_string();
    assert!(
        error.contains("frame rates differ") && error.contains("fast.mp4"),
        "{error}"
    );
    // --fps settles it.
    let summary = import(&ImportArgs {
        images: vec![early.clone(), fast],
        out: scratch.path().join("forced"),
        fps: Some(25.0),
    })?;
    assert_eq!(summary.frame_sets, 20);
    let not_video = scratch.path().join("notes.mp4");
    std::fs::write(&not_video, "not a video")?;
    let error = format!(
        "{:#}",
        import(&ImportArgs {
            images: vec![early, not_video],
            out: scratch.path().join("bad"),
            fps: None,
        })
        .expect_err("not a video")
    );
    assert!(error.contains("notes.mp4"), "{error}");
    Ok(())
}
