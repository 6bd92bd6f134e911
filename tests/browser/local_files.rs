//! Calibration and fitting from files: a bar recording on the bridge, local
//! videos and local image files with wand files.

use std::time::{Duration, Instant};

use anyhow::{Context as _, ensure};
use bodycap_tests::chrome::{self, ChromeDriver, Graphics};
use fantoccini::{Client, Locator};

use crate::workflow_checks::workflow_number;
use crate::{WORKFLOW_PATIENCE, workflow_progress};
use crate::{
    built_app, camera_shot, click_and_wait, download, grey_bright_pixels, nearest_m,
    no_console_errors, page_points, point_of, standalone_page, synth_capture, wait_for_frame_sets,
    wait_for_workflow,
};

/// A bar waved through the volume, as the bridge replays its recording:
/// the page collects 150 sets, the worker detects the bar in each and
/// calibrates the rig, and the calibration (in the first camera's frame)
/// matches the recording's own cameras.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
pub(super) async fn calibration_from_a_bar_recording_on_the_bridge_in_chromium()
-> anyhow::Result<()> {
    let web_dir = built_app()?;
    let scratch = bodycap_tests::bridge::ScratchWebDir::new("browser-bar")?;
    let capture = synth_capture(scratch.path(), "bar", true, 150)?;
    let server = bodycap_tests::bridge::start_replay(&web_dir, &capture).await?;
    let driver = ChromeDriver::start()?;
    let client = driver.session(Graphics::WebGl2).await?;
    let outcome = async {
        client
            .goto(&format!("http://{}/?backend=webgl2", server.local_addr))
            .await?;
        wait_for_frame_sets(&client).await?;
        let seconds = click_and_wait(&client, "run-stream-calibration", "calibrated").await?;
        let (percent, baseline_mm) = calibrated_against_source(&client, "stream").await?;
        let rms_px = workflow_number(&client, "data-calibration-rms-px").await?;
        let spread = workflow_number(&client, "data-bar-spread-percent").await?;
        ensure!(rms_px > 0.0 && rms_px < 0.2, "reprojection RMS {rms_px} px");
        let report = client
            .find(Locator::Id("calibration-report"))
            .await?
            .text()
            .await?;
        ensure!(
            report.contains("against the stream's own calibration"),
            "{report}"
        );
        println!(
            "calibration from the bridge's bar recording in {seconds:.1} s (150 sets): \
             principal distances within {percent:.4} %, baselines within {baseline_mm:.2} mm, \
             RMS {rms_px:.3} px, bar spread {spread:.4} %"
        );
        no_console_errors(&client).await
    }
    .await;
    let _ = client.close().await;
    server.shutdown().await?;
    outcome
}

/// **Reconstruct & fit files** on the opened files, waited for until they
/// are fitted; the seconds it took and the status line, which must say
/// that `frames` frames were fitted.
pub(super) async fn fit_local_files(
    client: &Client,
    frames: usize,
) -> anyhow::Result<(f64, String)> {
    let seconds = click_and_wait(client, "local-fit", "fitted").await?;
    let progress = workflow_progress(client).await?;
    ensure!(
        progress.contains(&format!("fitted: {frames} frames")),
        "{progress}"
    );
    Ok((seconds, progress))
}

/// After a calibration from `source` (`stream`, `files`): the rig against
/// the source's own cameras — the largest principal distance error (%) and
/// baseline error (mm), both bounded.
pub(super) async fn calibrated_against_source(
    client: &Client,
    source: &str,
) -> anyhow::Result<(f64, f64)> {
    let found = chrome::attribute(client, "workflow", "data-calibration-source").await?;
    ensure!(
        found.as_deref() == Some(source),
        "calibrated from {found:?}"
    );
    let percent = workflow_number(client, "data-principal-distance-error-percent").await?;
    let baseline_mm = workflow_number(client, "data-baseline-error-mm").await?;
    ensure!(percent < 0.2, "principal distance off by {percent} %");
    ensure!(baseline_mm < 3.0, "a baseline off by {baseline_mm} mm");
    Ok((percent, baseline_mm))
}

/// A capture written by `bodycap synth` as a user would pick its files:
/// flat, named `camN_FRAME.png`, with `rig.json` and `capture.json`.
pub(super) fn flat_capture(
    scratch: &std::path::Path,
    name: &str,
    bar: bool,
    frames: u64,
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    let capture = synth_capture(scratch, name, bar, frames)?;
    let flat = scratch.join(format!("{name}-files"));
    std::fs::create_dir_all(&flat)?;
    let mut paths = Vec::new();
    for file in ["rig.json", "capture.json"] {
        std::fs::copy(capture.join(file), flat.join(file))?;
        paths.push(flat.join(file));
    }
    for camera in 1..=3 {
        for entry in std::fs::read_dir(capture.join(format!("cam{camera}")))? {
            let path = entry?.path();
            let target = flat.join(format!(
                "cam{camera}_{}",
                path.file_name()
                    .and_then(|n| n.to_str())
                    .unwrap_or_default()
            ));
            std::fs::copy(&path, &target)?;
            paths.push(target);
        }
    }
    Ok(paths)
}

/// The walk of `capture` as one lossless VP9 `WebM` per camera
/// (`camN.webm`, by Debian's ffmpeg), with its `rig.json`.
pub(super) fn video_capture(capture: &std::path::Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
    let mut paths = vec![capture.join("rig.json")];
    for camera in 1..=3 {
        let video = capture.join(format!("cam{camera}.webm"));
        let status = std::process::Command::new("ffmpeg")
            .args([
                "-loglevel",
                "error",
                "-y",
                "-framerate",
                "25",
                "-start_number",
                "0",
                "-i",
            ])
            .arg(capture.join(format!("cam{camera}/%06d.png")))
            .args([
                "-c:v",
                "libvpx-vp9",
                "-lossless",
                "1",
                "-pix_fmt",
                "yuv420p",
            ])
            .arg(&video)
            .status()
            .context("ffmpeg (Debian package ffmpeg) is needed to encode the test videos")?;
        ensure!(status.success(), "ffmpeg failed on camera {camera}");
        paths.push(video);
    }
    Ok(paths)
}

/// The field-like wand ([`solver::synth::field`]) written as easyWand files
/// under `scratch` and picked in the page's wand-file input (the profile
/// gives the image size): the seconds until calibrated, the wand score (%)
/// and the verdict.
pub(super) async fn calibrate_wand_files(
    client: &Client,
    scratch: &std::path::Path,
) -> anyhow::Result<(f64, f64, String)> {
    use solver::wand_files::{CsvOrigin, write_easywand_profile, write_points_csv, write_wand_csv};
    let wand = solver::synth::field::field_wand(&solver::synth::field::FieldWandSettings {
        seed: 3,
        ..Default::default()
    });
    let sizes: Vec<solver::calibrate::ImageSize> = wand
        .cameras
        .iter()
        .map(solver::calibrate::ImageSize::from)
        .collect();
    let files = [
        (
            "wandPts.csv",
            write_wand_csv(&sizes, &wand.frames, CsvOrigin::BottomLeft),
        ),
        (
            "bkgdPts.csv",
            write_points_csv(&sizes, &wand.tie_points, CsvOrigin::BottomLeft),
        ),
        (
            "profile.txt",
            write_easywand_profile(&wand.cameras, CsvOrigin::BottomLeft),
        ),
    ];
    let mut paths = Vec::new();
    for (name, text) in files {
        let path = scratch.join(name);
        std::fs::write(&path, text)?;
        paths.push(path.display().to_string());
    }
    // The bar length field is the wand's.
    let length = client.find(Locator::Id("bar-length-m")).await?;
    length.clear().await?;
    length.send_keys("0.2896").await?;
    let started = Instant::now();
    client
        .find(Locator::Id("wand-files"))
        .await?
        .send_keys(&paths.join("\n"))
        .await?;
    // The page is "calibrated" already, from the files before: wait for
    // this calibration's source, not only the state.
    let waited = Instant::now();
    loop {
        wait_for_workflow(client, "calibrated", WORKFLOW_PATIENCE).await?;
        let source = chrome::attribute(client, "workflow", "data-calibration-source").await?;
        if source.as_deref() == Some("wand files") {
            break;
        }
        ensure!(
            waited.elapsed() < WORKFLOW_PATIENCE,
            "calibrated from {source:?}, not the wand files"
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    let score = workflow_number(client, "data-wand-score-percent").await?;
    ensure!(score > 0.0 && score < 1.5, "wand score {score} %");
    let verdict = chrome::attribute(client, "workflow", "data-calibration-verdict")
        .await?
        .unwrap_or_default();
    ensure!(verdict == "good", "the field wand's verdict: {verdict}");
    let report = client.find(Locator::Id("calibration-report")).await;
    if let Ok(report) = report {
        let text = report.text().await?;
        ensure!(text.contains("wand score"), "the report: {text}");
    }
    Ok((started.elapsed().as_secs_f64(), score, verdict))
}

/// Picks `paths` in the page's file input and waits until they are open.
pub(super) async fn open_files(
    client: &Client,
    paths: &[std::path::PathBuf],
    sets: usize,
) -> anyhow::Result<String> {
    let list = paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join("\n");
    open_in(client, "open-files", &list, sets).await
}

/// Gives `input` (a file input of the page) `list` (paths, one a line) and
/// waits until `sets` sets are open.
pub(super) async fn open_in(
    client: &Client,
    input: &str,
    list: &str,
    sets: usize,
) -> anyhow::Result<String> {
    client
        .find(Locator::Id(input))
        .await?
        .send_keys(list)
        .await?;
    let started = Instant::now();
    loop {
        let state = chrome::attribute(client, "local-files", "data-state").await?;
        let text = client
            .find(Locator::Id("local-files"))
            .await?
            .text()
            .await?;
        let opened = chrome::attribute(client, "local-files", "data-sets")
            .await?
            .and_then(|t| t.parse::<usize>().ok());
        if state.as_deref() == Some("open") && opened == Some(sets) {
            return Ok(text);
        }
        ensure!(
            state.as_deref() != Some("error") && started.elapsed() < Duration::from_mins(1),
            "the files did not open ({state:?}, {opened:?} sets): {text}"
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// Videos opened as local files in a standalone page (one `WebM` per camera
/// and the rig, no `capture.json`: the page's 25 fps): decoded frame by
/// frame by the browser, reconstructed and fitted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app, Chromium and ffmpeg; run by `cargo xtask test`"]
pub(super) async fn local_videos_are_fitted_in_chromium() -> anyhow::Result<()> {
    let web_dir = built_app()?;
    let scratch = bodycap_tests::bridge::ScratchWebDir::new("browser-videos")?;
    let capture = synth_capture(scratch.path(), "walk", false, 30)?;
    let videos = video_capture(&capture)?;
    let (_site, _driver, client) = standalone_page(&web_dir).await?;
    let outcome = async {
        let opened = open_files(&client, &videos, 30).await?;
        ensure!(opened.contains("the files' calibration"), "{opened}");
        let (fit_s, progress) = fit_local_files(&client, 30).await?;
        let rms_mm = workflow_number(&client, "data-rms-mm").await?;
        ensure!(rms_mm > 0.0 && rms_mm < 20.0, "marker RMS {rms_mm} mm");
        // Every set is the frame it is said to be: its points are where the
        // truth has that frame's markers (a neighbour's are centimetres off).
        let points = download(&client, "download-points").await?;
        let worst_mm = 1e3 * worst_frame_median_from_truth(&points, &capture.join("truth.json"))?;
        ensure!(
            worst_mm < 2.0,
            "a set's points are {worst_mm:.1} mm (median) from its frame's truth"
        );
        println!(
            "local videos: 3 × 30 frames decoded, reconstructed and fitted in {fit_s:.1} s \
             ({progress}); every set's points within {worst_mm:.2} mm (median) of its frame's \
             truth"
        );
        no_console_errors(&client).await
    }
    .await;
    let _ = client.close().await;
    outcome
}

/// The largest, over the frames of a page's `points.json`, of the median
/// distance from a point to the nearest true marker of that frame
/// (`truth.json` of `bodycap synth`), metres.
pub(super) fn worst_frame_median_from_truth(
    points: &str,
    truth: &std::path::Path,
) -> anyhow::Result<f64> {
    let frames = page_points(points)?;
    let truth: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(truth)?)?;
    let true_frames = truth["frames"].as_array().context("truth.json frames")?;
    ensure!(
        frames.len() <= true_frames.len(),
        "more sets than the truth has frames"
    );
    let mut worst = 0.0_f64;
    for (points, true_frame) in frames.iter().zip(true_frames) {
        let markers = true_frame["markers_m"]
            .as_array()
            .context("markers_m")?
            .iter()
            .map(point_of)
            .collect::<anyhow::Result<Vec<_>>>()?;
        let mut distances: Vec<f64> = points.iter().map(|p| nearest_m(p, &markers)).collect();
        ensure!(!distances.is_empty(), "a set without points");
        distances.sort_by(f64::total_cmp);
        worst = worst.max(distances[distances.len() / 2]);
    }
    Ok(worst)
}

/// Image sequences opened as local files in a standalone page: a walk
/// (with its calibration) reconstructed and fitted, then a bar sequence
/// calibrated, each against the capture's own truth.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
pub(super) async fn local_image_files_are_fitted_and_calibrated_in_chromium() -> anyhow::Result<()>
{
    let web_dir = built_app()?;
    let scratch = bodycap_tests::bridge::ScratchWebDir::new("browser-local")?;
    let walk = flat_capture(scratch.path(), "walk", false, 30)?;
    let bar = flat_capture(scratch.path(), "bar", true, 120)?;
    let (_site, _driver, client) = standalone_page(&web_dir).await?;
    let outcome = async {
        let opened = open_files(&client, &walk, 30).await?;
        ensure!(opened.contains("the files' calibration"), "{opened}");
        let (fit_s, progress) = fit_local_files(&client, 30).await?;
        ensure!(progress.contains("the files' calibration"), "{progress}");
        let bvh = download(&client, "download-bvh").await?;
        let motion = solver::bvh::Motion::parse(&bvh, 1.0)?;
        ensure!(
            motion.frames.len() == 30,
            "{} BVH frames",
            motion.frames.len()
        );
        // The views show the files' last set.
        let shot = camera_shot(&client, 0).await?;
        ensure!(
            grey_bright_pixels(&shot) >= 14,
            "the files' images are not drawn in camera 0"
        );
        client
            .find(Locator::Id("close-files"))
            .await?
            .click()
            .await?;
        open_files(&client, &bar, 120).await?;
        let calibrate_s = click_and_wait(&client, "local-calibrate", "calibrated").await?;
        let (percent, baseline_mm) = calibrated_against_source(&client, "files").await?;
        let (wand_s, wand_score, verdict) = calibrate_wand_files(&client, scratch.path()).await?;
        // The walk's capture directory as a folder (`cam1/000000.png`, …,
        // its rig.json, capture.json and the files it does not need).
        client
            .find(Locator::Id("close-files"))
            .await?
            .click()
            .await?;
        let folder = scratch.path().join("walk");
        let opened = open_in(&client, "open-folder", &folder.display().to_string(), 30).await?;
        ensure!(opened.contains("the files' calibration"), "{opened}");
        let (folder_fit_s, _) = fit_local_files(&client, 30).await?;
        println!(
            "local files: 30 walk sets reconstructed and fitted in {fit_s:.1} s ({progress}); \
             120 bar sets calibrated in {calibrate_s:.1} s: principal distances within \
             {percent:.4} %, baselines within {baseline_mm:.2} mm; a field-like wand's \
             easyWand files calibrated in {wand_s:.1} s (wand score {wand_score:.3} %, \
             {verdict}); the capture directory opened as a folder and fitted in \
             {folder_fit_s:.1} s ({opened})"
        );
        no_console_errors(&client).await
    }
    .await;
    let _ = client.close().await;
    outcome
}
