//! The live stream in the page: previews, targets and the body drawn, with
//! WebGPU and with WebGL2.

use std::time::{Duration, Instant};

use anyhow::ensure;
use bodycap_tests::bridge::start;
use bodycap_tests::chrome::{self, ChromeDriver, Graphics};
use bodycap_tests::pixels::Picture;
use fantoccini::Locator;

use crate::{
    DELIVERY_SAMPLE, FRUSTUM_COLOURS, built_app, camera_shot, long_tasks, no_console_errors,
    status, wait_for_frame_sets, watch_long_tasks,
};

/// Screenshots of a live camera view taken before its count of bright
/// targets is called wrong.
pub(super) const LIVE_SHOT_TRIES: usize = 5;

pub(super) async fn check_live_page(graphics: Graphics, query: &str) -> anyhow::Result<()> {
    let web_dir = built_app()?;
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
        // Chromium has OffscreenCanvas: the paint worker draws the images
        // unless the page is asked to (the bright targets counted below are
        // the painter's pixels).
        let expected_painter = if query.contains("paint=page") {
            "page"
        } else {
            "worker"
        };
        for camera in 0..3 {
            let painter = chrome::attribute(&client, &format!("camera-{camera}"), "data-image-painter")
                .await?
                .unwrap_or_default();
            ensure!(
                painter == expected_painter,
                "camera {camera}'s images are painted by {painter:?}, expected {expected_painter}"
            );
        }
        // Delivered rate over a steady stretch, measured here rather than by
        // the page, so that the start-up burst does not count.
        let count = |text: String| text.parse::<f64>().unwrap_or(0.0);
        watch_long_tasks(&client, "__streamTasks").await?;
        let (first, started) = (count(status(&client, "data-received").await?), Instant::now());
        tokio::time::sleep(DELIVERY_SAMPLE).await;
        let last = count(status(&client, "data-received").await?);
        let (long_count, longest_ms) = long_tasks(&client, "__streamTasks").await?;
        let delivered_hz = (last - first) / started.elapsed().as_secs_f64();
        let fps = status(&client, "data-fps").await?;
        let dropped = status(&client, "data-dropped").await?;
        let received = status(&client, "data-received").await?;
        let work_ms = status(&client, "data-frame-work-ms").await?;
        let work_max_ms = status(&client, "data-frame-work-max-ms").await?;
        println!(
            "browser e2e ({expected}): {delivered_hz:.1} frame sets/s delivered over \
             {DELIVERY_SAMPLE:?} (status line: {fps}), {dropped} dropped, \
             {received} total; page work per animation frame {work_ms} ms mean, {work_max_ms} ms max; \
             main-thread tasks over 50 ms: {long_count} (longest {longest_ms:.0} ms)"
        );

        for index in 0..3 {
            // The walker's limbs hide markers and two markers can merge in a
            // view for a moment: a few frames of the live stream are looked
            // at before the count is called wrong.
            let mut counts = Vec::new();
            let mut background = 0;
            for _ in 0..LIVE_SHOT_TRIES {
                let shot = camera_shot(&client, index).await?;
                counts.push(shot.bright_blobs(110, 2));
                background = shot.median_luma();
                if counts.last().is_some_and(|blobs| (10..=20).contains(blobs)) {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(170)).await;
            }
            ensure!(
                counts.last().is_some_and(|blobs| (10..=20).contains(blobs)),
                "camera {index} shows {counts:?} bright targets in {LIVE_SHOT_TRIES} shots, \
                 expected the 14 markers"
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

        no_console_errors(&client).await?;
        anyhow::Ok(())
    }
    .await;
    let _ = client.close().await;
    server.shutdown().await?;
    outcome
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
pub(super) async fn live_stream_in_chromium_with_webgpu() -> anyhow::Result<()> {
    check_live_page(Graphics::WebGpu, "").await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
pub(super) async fn live_stream_in_chromium_forcing_webgl2() -> anyhow::Result<()> {
    // The images painted in the page, the fallback where OffscreenCanvas is
    // missing, tested here too.
    check_live_page(Graphics::WebGl2, "?backend=webgl2&paint=page").await
}
