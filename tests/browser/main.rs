//! End-to-end in a real browser: a bridge on a free loopback port, headless
//! Debian Chromium through chromedriver, the built web app.
//!
//! These tests need the wasm app built (`cargo xtask test` builds it first and
//! runs them); plain `cargo test` skips them as ignored.

mod benchmark;
mod live;
mod local_files;
mod recording;
mod workflow;
mod workflow_checks;

use std::time::{Duration, Instant};

use anyhow::{Context as _, bail, ensure};
use bodycap_tests::bridge::built_web_dir;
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

/// The built web app's directory, or why it is missing.
fn built_app() -> anyhow::Result<std::path::PathBuf> {
    let web_dir = built_web_dir();
    ensure!(
        web_dir.join("pkg/web_bg.wasm").is_file(),
        "the web app is not built in {}; run `cargo xtask test`",
        web_dir.display()
    );
    Ok(web_dir)
}

/// The app served as plain static files (no bridge anywhere), open in
/// Chromium with WebGPU and gone standalone.
async fn standalone_page(
    web_dir: &std::path::Path,
) -> anyhow::Result<(bodycap_tests::static_site::StaticSite, ChromeDriver, Client)> {
    let site = bodycap_tests::static_site::StaticSite::serve(web_dir).await?;
    let driver = ChromeDriver::start()?;
    let client = driver.session(Graphics::WebGpu).await?;
    client
        .goto(&format!("http://{}/?standalone=1", site.local_addr))
        .await?;
    wait_for_status(&client, "data-standalone", "standalone", |s| s == "true").await?;
    Ok((site, driver, client))
}

/// Fails with the page's console errors, if any.
async fn no_console_errors(client: &Client) -> anyhow::Result<()> {
    let console = chrome::console(client).await?;
    let errors = chrome::errors(&console);
    ensure!(errors.is_empty(), "console errors: {errors:#?}");
    Ok(())
}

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

/// Starts recording the page's main-thread tasks over 50 ms (the Long
/// Tasks API) into `window[list]`.
async fn watch_long_tasks(client: &Client, list: &str) -> anyhow::Result<()> {
    client
        .execute(
            &format!(
                "window.{list} = []; new PerformanceObserver((entries) => {{ \
                   for (const e of entries.getEntries()) window.{list}.push(e.duration); \
                 }}).observe({{entryTypes: ['longtask']}});"
            ),
            vec![],
        )
        .await?;
    Ok(())
}

/// The long tasks recorded in `window[list]` so far: how many and the
/// longest, ms.
async fn long_tasks(client: &Client, list: &str) -> anyhow::Result<(u64, f64)> {
    let tasks = client
        .execute(
            &format!("return [window.{list}.length, Math.max(0, ...window.{list})];"),
            vec![],
        )
        .await?;
    Ok((
        tasks[0].as_u64().unwrap_or(0),
        tasks[1].as_f64().unwrap_or(f64::NAN),
    ))
}

/// A screenshot of camera `index`'s canvas.
async fn camera_shot(client: &Client, index: usize) -> anyhow::Result<Picture> {
    let canvas = client
        .find(Locator::Id(&format!("camera-{index}")))
        .await
        .with_context(|| format!("no canvas for camera {index}"))?;
    // A screenshot is clipped to the viewport: bring the canvas into it.
    client
        .execute(
            "arguments[0].scrollIntoView({block: 'center'});",
            vec![serde_json::to_value(&canvas)?],
        )
        .await?;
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

/// Polls `#workflow`'s `data-state` until it is `wanted` (or `error`).
async fn wait_for_workflow(
    client: &Client,
    wanted: &str,
    patience: Duration,
) -> anyhow::Result<()> {
    let started = Instant::now();
    loop {
        let state = chrome::attribute(client, "workflow", "data-state")
            .await?
            .unwrap_or_default();
        if state == wanted {
            return Ok(());
        }
        let progress = workflow_progress(client).await?;
        if state == "error" || started.elapsed() > patience {
            let console = chrome::console(client).await.unwrap_or_default();
            bail!("workflow is {state:?}, not {wanted:?}: {progress}; console: {console:#?}");
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// The text behind download link `id` (a blob URL of the page).
async fn download(client: &Client, id: &str) -> anyhow::Result<String> {
    let script = "const [id, done] = arguments; \
                  fetch(document.getElementById(id).href).then(r => r.text()).then(done, e => done('fetch failed: ' + e));";
    let text = client
        .execute_async(script, vec![serde_json::Value::from(id)])
        .await?;
    text.as_str()
        .map(str::to_owned)
        .with_context(|| format!("download {id} is not text: {text:?}"))
}

/// Clicks button `id` and waits until the workflow is `state`: the
/// seconds it took.
/// The workflow panel's status line.
async fn workflow_progress(client: &Client) -> anyhow::Result<String> {
    Ok(client
        .find(Locator::Id("workflow-progress"))
        .await?
        .text()
        .await?)
}

async fn click_and_wait(client: &Client, id: &str, state: &str) -> anyhow::Result<f64> {
    let started = Instant::now();
    client.find(Locator::Id(id)).await?.click().await?;
    wait_for_workflow(client, state, WORKFLOW_PATIENCE).await?;
    Ok(started.elapsed().as_secs_f64())
}

/// A synthetic capture (`bodycap synth`) of `frames` sets in `scratch/name`:
/// the bar sequence (a 0.5 m bar) or the walk, three cameras of 768 × 576.
fn synth_capture(
    scratch: &std::path::Path,
    name: &str,
    bar: bool,
    frames: u64,
) -> anyhow::Result<std::path::PathBuf> {
    use bridge::commands::synth::{self, SynthArgs};
    let capture = scratch.join(name);
    synth::run(&SynthArgs {
        frames,
        seed: 7,
        bar,
        ..bodycap_tests::bridge::synth_args(capture.clone())
    })?;
    Ok(capture)
}

/// `[x, y, z]` from JSON.
fn point_of(value: &serde_json::Value) -> anyhow::Result<[f64; 3]> {
    let p: Vec<f64> = value
        .as_array()
        .context("a point is not a list")?
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    <[f64; 3]>::try_from(p.as_slice()).map_err(|_| anyhow::anyhow!("a point of {p:?}"))
}

/// Per frame, the points of a page's `points.json` (world, metres).
fn page_points(text: &str) -> anyhow::Result<Vec<Vec<[f64; 3]>>> {
    let file: serde_json::Value = serde_json::from_str(text)?;
    file["frames"]
        .as_array()
        .context("points.json has no frames")?
        .iter()
        .map(|frame| {
            frame["points"]
                .as_array()
                .context("a frame without points")?
                .iter()
                .map(|point| point_of(&point["position_m"]))
                .collect()
        })
        .collect()
}

/// Distance from `p` to the nearest of `set`, metres (infinite for none).
fn nearest_m(p: &[f64; 3], set: &[[f64; 3]]) -> f64 {
    set.iter()
        .map(|q| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt())
        .fold(f64::INFINITY, f64::min)
}

/// How long the in-page workflow may take on two slow cores.
const WORKFLOW_PATIENCE: Duration = Duration::from_mins(6);
