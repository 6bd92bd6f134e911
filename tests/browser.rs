//! End-to-end in a real browser: a bridge on a free loopback port, headless
//! Debian Chromium through chromedriver, the built web app.
//!
//! These tests need the wasm app built (`cargo xtask test` builds it first and
//! runs them); plain `cargo test` skips them as ignored.

use std::time::{Duration, Instant};

use anyhow::{Context as _, bail, ensure};
use bodycap_tests::bridge::{built_web_dir, start, start_recording};
use bodycap_tests::chrome::{self, ChromeDriver, Graphics};
use bodycap_tests::pixels::Picture;
use fantoccini::{Client, Locator};

/// Frame sets the page must have received before the screenshot.
const REQUIRED_FRAME_SETS: u64 = 50;
/// Longest wait for them (2 s at 25 frames/s, plus a slow start).
const ARRIVAL_TIMEOUT: Duration = Duration::from_mins(1);
/// How long the delivered frame rate is measured for.
const DELIVERY_SAMPLE: Duration = Duration::from_secs(4);
/// Frustum colours of cameras 0, 1, 2 as the 3-D view draws them (sRGB bytes).
const FRUSTUM_COLOURS: [[u8; 3]; 3] = [[255, 140, 26], [26, 204, 255], [242, 51, 217]];

async fn status(client: &Client, name: &str) -> anyhow::Result<String> {
    Ok(chrome::attribute(client, "status", name)
        .await?
        .unwrap_or_default())
}

async fn wait_for_frame_sets(client: &Client) -> anyhow::Result<()> {
    let started = Instant::now();
    loop {
        let received: u64 = status(client, "data-received").await?.parse().unwrap_or(0);
        if received >= REQUIRED_FRAME_SETS {
            return Ok(());
        }
        if started.elapsed() > ARRIVAL_TIMEOUT {
            let text = client.find(Locator::Id("status")).await?.text().await?;
            let console = chrome::console(client).await.unwrap_or_default();
            bail!(
                "only {received} frame sets after {ARRIVAL_TIMEOUT:?}; status: {text}; \
                 console: {console:#?}"
            );
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn check_live_page(graphics: Graphics, query: &str) -> anyhow::Result<()> {
    let web_dir = built_web_dir();
    ensure!(
        web_dir.join("pkg/web_bg.wasm").is_file(),
        "the web app is not built in {}; run `cargo xtask test`",
        web_dir.display()
    );
    let server = start(&web_dir, 25.0).await?;
    let driver = ChromeDriver::start()?;
    let client = driver.session(graphics).await?;
    let outcome = async {
        client.goto(&format!("http://{}/{query}", server.local_addr)).await?;
        wait_for_frame_sets(&client).await?;

        let backend = status(&client, "data-backend").await?;
        let expected = match graphics {
            Graphics::WebGpu => "WebGPU",
            Graphics::WebGl2 => "WebGL2",
        };
        ensure!(backend == expected, "the page draws with {backend:?}, expected {expected}");
        ensure!(status(&client, "data-scene-ok").await? == "true", "the 3-D view reports a problem");
        // Delivered rate over a steady stretch, measured here rather than by
        // the page, so that the start-up burst does not count.
        let count = |text: String| text.parse::<f64>().unwrap_or(0.0);
        let (first, started) = (count(status(&client, "data-received").await?), Instant::now());
        tokio::time::sleep(DELIVERY_SAMPLE).await;
        let last = count(status(&client, "data-received").await?);
        let delivered_hz = (last - first) / started.elapsed().as_secs_f64();
        let fps = status(&client, "data-fps").await?;
        let dropped = status(&client, "data-dropped").await?;
        let received = status(&client, "data-received").await?;
        let work_ms = status(&client, "data-frame-work-ms").await?;
        let work_max_ms = status(&client, "data-frame-work-max-ms").await?;
        println!(
            "browser e2e ({expected}): {delivered_hz:.1} frame sets/s delivered over \
             {DELIVERY_SAMPLE:?} (status line: {fps}), {dropped} dropped, \
             {received} total; page work per animation frame {work_ms} ms mean, {work_max_ms} ms max"
        );

        for index in 0..3 {
            let shot = camera_shot(&client, index).await?;
            let blobs = shot.bright_blobs(110, 2);
            let background = shot.median_luma();
            ensure!(
                (10..=20).contains(&blobs),
                "camera {index} shows {blobs} bright targets, expected the 14 markers"
            );
            ensure!(background < 60, "camera {index} background is not dark: median {background}");
        }

        let view = client.find(Locator::Id("view3d")).await?;
        let shot = Picture::from_png(&view.screenshot().await?)?;
        let drawn = shot.fraction_unlike_corner(12);
        ensure!(drawn > 0.005, "the 3-D canvas is blank ({:.3}% drawn)", 100.0 * drawn);
        for (index, colour) in FRUSTUM_COLOURS.iter().enumerate() {
            let pixels = shot.count_colour(*colour, 40);
            ensure!(pixels >= 20, "camera {index}'s frustum is not drawn ({pixels} pixels)");
        }

        let console = chrome::console(&client).await?;
        let errors = chrome::errors(&console);
        ensure!(errors.is_empty(), "console errors: {errors:#?}");
        anyhow::Ok(())
    }
    .await;
    let _ = client.close().await;
    server.shutdown().await?;
    outcome
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn live_stream_in_chromium_with_webgpu() -> anyhow::Result<()> {
    check_live_page(Graphics::WebGpu, "").await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn live_stream_in_chromium_forcing_webgl2() -> anyhow::Result<()> {
    check_live_page(Graphics::WebGl2, "?backend=webgl2").await
}

/// Colour of the rings the camera views draw round detected targets.
const TARGET_RING: [u8; 3] = [0x35, 0xe0, 0x6f];

/// A screenshot of camera `index`'s canvas.
async fn camera_shot(client: &Client, index: usize) -> anyhow::Result<Picture> {
    let canvas = client
        .find(Locator::Id(&format!("camera-{index}")))
        .await
        .with_context(|| format!("no canvas for camera {index}"))?;
    Picture::from_png(&canvas.screenshot().await?)
}

/// Pixels brighter than 70 in every channel and nearly grey: the targets
/// (reduced previews make them dimmer), not the green rings round them.
fn grey_bright_pixels(shot: &Picture) -> usize {
    (0..shot.height)
        .flat_map(|y| (0..shot.width).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let rgb = shot.rgb(x, y);
            let (low, high) = (
                rgb.iter().min().copied().unwrap_or(0),
                rgb.iter().max().copied().unwrap_or(0),
            );
            low > 70 && high - low < 30
        })
        .count()
}

/// Polls status attribute `name` until `done` accepts it.
async fn wait_for_status(
    client: &Client,
    name: &str,
    what: &str,
    done: impl Fn(&str) -> bool,
) -> anyhow::Result<String> {
    let started = Instant::now();
    loop {
        let value = status(client, name).await?;
        if done(&value) {
            return Ok(value);
        }
        if started.elapsed() > ARRIVAL_TIMEOUT {
            let notice = client.find(Locator::Id("notice")).await?.text().await?;
            let console = chrome::console(client).await.unwrap_or_default();
            bail!(
                "{what}: {name} is {value:?} after {ARRIVAL_TIMEOUT:?}; notice: {notice}; console: {console:#?}"
            );
        }
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
}

/// The slow link's view: 3 × 14 targets drawn as rings over grey previews.
async fn check_preview_view(client: &Client) -> anyhow::Result<()> {
    let targets: usize = status(client, "data-targets").await?.parse().unwrap_or(0);
    ensure!(
        (30..=60).contains(&targets),
        "{targets} targets drawn on 3 cameras, expected 3 × 14"
    );
    let shot = camera_shot(client, 0).await?;
    // The targets' grey-white pixels (the green rings are not grey).
    let grey_bright = grey_bright_pixels(&shot);
    ensure!(
        grey_bright >= 14,
        "the preview shows {grey_bright} bright target pixels"
    );
    let rings = shot.count_colour(TARGET_RING, 60);
    ensure!(
        rings >= 100,
        "the target rings are not drawn ({rings} pixels)"
    );
    Ok(())
}

/// Stops the recording the bridge started with, lists it, watches it,
/// pauses and steps it from the page's controls.
async fn watch_and_step_the_recording(client: &Client) -> anyhow::Result<()> {
    // Stop the recording the bridge started with, list it, watch it.
    client
        .find(Locator::Id("record-stop"))
        .await?
        .click()
        .await?;
    let started = Instant::now();
    while !client
        .find(Locator::Id("notice"))
        .await?
        .text()
        .await?
        .contains("recorded")
    {
        ensure!(
            started.elapsed() < ARRIVAL_TIMEOUT,
            "no word from the recorder"
        );
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    client
        .find(Locator::Id("list-recordings"))
        .await?
        .click()
        .await?;
    let watch = Locator::Css("#recordings button[data-action=watch]");
    let started = Instant::now();
    let button = loop {
        if let Ok(button) = client.find(watch).await {
            break button;
        }
        ensure!(started.elapsed() < ARRIVAL_TIMEOUT, "no recording listed");
        tokio::time::sleep(Duration::from_millis(150)).await;
    };
    button.click().await?;
    wait_for_status(client, "data-source", "opening the recording", |s| {
        s.starts_with("recording ")
    })
    .await?;
    client.find(Locator::Id("pause")).await?.click().await?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let before: u64 = status(client, "data-playback-position").await?.parse()?;
    let forward = if before == 0 {
        "step-forward"
    } else {
        "step-back"
    };
    client.find(Locator::Id(forward)).await?.click().await?;
    let expected = if before == 0 { 1 } else { before - 1 };
    wait_for_status(client, "data-playback-position", "stepping", |p| {
        p == expected.to_string()
    })
    .await?;
    let label = client
        .find(Locator::Id("playback-label"))
        .await?
        .text()
        .await?;
    ensure!(
        label.contains(&format!("set {expected} of")) && label.contains("paused"),
        "{label}"
    );
    // The stepped set is drawn, targets and all.
    let grey_bright = grey_bright_pixels(&camera_shot(client, 1).await?);
    ensure!(
        grey_bright >= 14,
        "the recorded set is not drawn ({grey_bright} target pixels)"
    );
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn previews_targets_and_a_recording_stepped_in_chromium() -> anyhow::Result<()> {
    let web_dir = built_web_dir();
    ensure!(
        web_dir.join("pkg/web_bg.wasm").is_file(),
        "the web app is not built in {}; run `cargo xtask test`",
        web_dir.display()
    );
    let recordings =
        std::env::temp_dir().join(format!("bodycap-browser-rec-{}", std::process::id()));
    let server = start_recording(
        &web_dir,
        25.0,
        bridge::access::Access::open(),
        Some(recordings.clone()),
    )
    .await?;
    let driver = ChromeDriver::start()?;
    let client = driver.session(Graphics::WebGl2).await?;
    let outcome = async {
        // A slow link's view: half-size JPEG previews and the bridge's targets.
        client
            .goto(&format!(
                "http://{}/?preview=2&targets=1&backend=webgl2",
                server.local_addr
            ))
            .await?;
        wait_for_frame_sets(&client).await?;
        check_preview_view(&client).await?;
        watch_and_step_the_recording(&client).await?;
        client.find(Locator::Id("live")).await?.click().await?;
        wait_for_status(&client, "data-source", "back to live", |s| s == "synthetic").await?;
        let console = chrome::console(&client).await?;
        let errors = chrome::errors(&console);
        ensure!(errors.is_empty(), "console errors: {errors:#?}");
        anyhow::Ok(())
    }
    .await;
    let _ = client.close().await;
    server.shutdown().await?;
    let _ = std::fs::remove_dir_all(&recordings);
    outcome
}
