//! Previews and targets of a bridge's source, and a recording watched and
//! stepped in the page.

use std::time::{Duration, Instant};

use anyhow::ensure;
use bodycap_tests::bridge::start_recording;
use bodycap_tests::chrome::{ChromeDriver, Graphics};
use fantoccini::{Client, Locator};

use crate::workflow_checks::TARGET_RING;
use crate::{
    ARRIVAL_TIMEOUT, built_app, camera_shot, grey_bright_pixels, no_console_errors, status,
    wait_for_frame_sets, wait_for_status,
};

/// The slow link's view: 3 × 14 targets drawn as rings over grey previews.
pub(super) async fn check_preview_view(client: &Client) -> anyhow::Result<()> {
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
pub(super) async fn watch_and_step_the_recording(client: &Client) -> anyhow::Result<()> {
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
    // Paused once the position stands still (the pause and the status line
    // each take a moment to arrive on a loaded machine).
    let started = Instant::now();
    let mut before: u64 = status(client, "data-playback-position").await?.parse()?;
    loop {
        tokio::time::sleep(Duration::from_millis(500)).await;
        let now: u64 = status(client, "data-playback-position").await?.parse()?;
        if now == before {
            break;
        }
        before = now;
        ensure!(
            started.elapsed() < ARRIVAL_TIMEOUT,
            "the playback does not pause"
        );
    }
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
pub(super) async fn previews_targets_and_a_recording_stepped_in_chromium() -> anyhow::Result<()> {
    let web_dir = built_app()?;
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
        no_console_errors(&client).await?;
        anyhow::Ok(())
    }
    .await;
    let _ = client.close().await;
    server.shutdown().await?;
    let _ = std::fs::remove_dir_all(&recordings);
    outcome
}
