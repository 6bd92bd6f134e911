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

/// Screenshots of a live camera view taken before its count of bright
/// targets is called wrong.
const LIVE_SHOT_TRIES: usize = 5;

async fn check_live_page(graphics: Graphics, query: &str) -> anyhow::Result<()> {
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
async fn live_stream_in_chromium_with_webgpu() -> anyhow::Result<()> {
    check_live_page(Graphics::WebGpu, "").await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn live_stream_in_chromium_forcing_webgl2() -> anyhow::Result<()> {
    // The images painted in the page, the fallback where OffscreenCanvas is
    // missing, tested here too.
    check_live_page(Graphics::WebGl2, "?backend=webgl2&paint=page").await
}

/// Colour of the fitted body's ellipses in the 3-D view (sRGB bytes).
const BODY_COLOUR: [u8; 3] = [89, 224, 112];

/// Colour of the rings the camera views draw round detected targets.
const TARGET_RING: [u8; 3] = [0x35, 0xe0, 0x6f];
/// The colour of a snake's outline in a camera view (`#4dd2ff`).
const OUTLINE: [u8; 3] = [0x4d, 0xd2, 0xff];
/// The fitted body's projected outline in the camera views (`#c77dff`).
const MODEL_OUTLINE: [u8; 3] = [0xc7, 0x7d, 0xff];

/// The markerless step on the timeline's frame: stereo attractors of three
/// pairs, three snake outlines, the fit's joint angles against the body
/// it rendered, and the outline drawn in camera 0.
async fn check_markerless(client: &Client) -> anyhow::Result<String> {
    let started = Instant::now();
    client
        .find(Locator::Id("run-markerless"))
        .await?
        .click()
        .await?;
    wait_for_workflow(client, "fitted", WORKFLOW_PATIENCE).await?;
    let seconds = started.elapsed().as_secs_f64();
    let number = |text: Option<String>| text.and_then(|t| t.parse::<f64>().ok()).unwrap_or(0.0);
    let attractors =
        number(chrome::attribute(client, "workflow", "data-markerless-attractors").await?);
    let rays = number(chrome::attribute(client, "workflow", "data-markerless-rays").await?);
    let rms = number(chrome::attribute(client, "workflow", "data-markerless-rms-deg").await?);
    ensure!(attractors > 5000.0, "{attractors} stereo attractors");
    ensure!(rays > 1000.0, "{rays} silhouette rays");
    ensure!(rms < 5.0, "markerless joint angles {rms}° RMS");
    // The views show the textured body with its outline.
    let deadline = Instant::now() + Duration::from_secs(30);
    let outline_pixels = loop {
        let points = client
            .find(Locator::Id("camera-0"))
            .await?
            .attr("data-outline-points")
            .await?
            .and_then(|t| t.parse::<usize>().ok())
            .unwrap_or(0);
        let shot = camera_shot(client, 0).await?;
        let pixels = shot.count_colour(OUTLINE, 60);
        if points > 100 && pixels >= 50 {
            break pixels;
        }
        ensure!(
            Instant::now() < deadline,
            "no outline drawn in camera 0 ({points} points, {pixels} pixels of its colour)"
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    };
    let progress = workflow_progress(client).await?;
    Ok(format!(
        "markerless in {seconds:.1} s: {progress}; outline {outline_pixels} px in camera 0"
    ))
}

/// The timeline scrubbed to motion frame `frame`: the
/// camera views show that frame's images again, with the fitted body's
/// projected outline drawn over them.
async fn check_frame_view(client: &Client, frame: usize) -> anyhow::Result<String> {
    client
        .execute(
            "const [frame] = arguments; const s = document.getElementById('timeline-scrub'); \
             s.value = String(frame); s.dispatchEvent(new Event('input'));",
            vec![serde_json::json!(frame)],
        )
        .await?;
    let deadline = Instant::now() + Duration::from_secs(30);
    let canvas = client.find(Locator::Id("camera-0")).await?;
    let (points, pixels) = loop {
        let shown = canvas.attr("data-view-frame").await?;
        let points = canvas
            .attr("data-model-outline-points")
            .await?
            .and_then(|t| t.parse::<usize>().ok())
            .unwrap_or(0);
        if shown.as_deref() == Some(frame.to_string().as_str()) && points > 50 {
            let pixels = camera_shot(client, 0)
                .await?
                .count_colour(MODEL_OUTLINE, 60);
            if pixels >= 50 {
                break (points, pixels);
            }
        }
        ensure!(
            Instant::now() < deadline,
            "frame {frame}'s view: shown {shown:?}, {points} outline points"
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    };
    Ok(format!(
        "frame {frame}'s views: the fitted body's outline of {points} points drawn ({pixels} px \
         in camera 0)"
    ))
}

/// After the markerless step: the complete model's metaballs refined
/// against the frame's stereo cloud bring the skin nearer the points, and
/// the refined skin is drawn.
async fn check_refined_skin(client: &Client) -> anyhow::Result<String> {
    let seconds = click_and_wait(client, "refine-skin", "refined").await?;
    let before = workflow_number(client, "data-skin-rms-before-mm").await?;
    let after = workflow_number(client, "data-skin-rms-after-mm").await?;
    ensure!(
        after > 0.0 && after < before,
        "the skin's RMS from the stereo points went {before} → {after} mm"
    );
    let triangles: usize = status(client, "data-skin-triangles").await?.parse()?;
    ensure!(
        triangles > 20_000,
        "the refined skin has {triangles} triangles"
    );
    Ok(format!(
        "skin refined against the stereo cloud in {seconds:.1} s: {before:.2} → {after:.2} mm RMS; \
         {triangles} triangles drawn"
    ))
}

/// The workflow panel's attribute `name` as a number (0 when absent).
async fn workflow_number(client: &Client, name: &str) -> anyhow::Result<f64> {
    Ok(chrome::attribute(client, "workflow", name)
        .await?
        .and_then(|t| t.parse::<f64>().ok())
        .unwrap_or(0.0))
}

/// Waits until the outline jobs refined `count` outlines in all.
async fn wait_for_outlines(client: &Client, count: f64) -> anyhow::Result<()> {
    let started = Instant::now();
    while workflow_number(client, "data-outlines-refined").await? < count {
        let state = chrome::attribute(client, "workflow", "data-state").await?;
        if state.as_deref() == Some("error") || started.elapsed() > WORKFLOW_PATIENCE {
            let progress = workflow_progress(client).await?;
            bail!("{count} outlines not refined ({state:?}): {progress}");
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    Ok(())
}

/// After the markerless step: outlines from the fitted model refined in
/// every view; a rough sketch drawn with pointer events around the body
/// in camera 1 and refined; the frame fitted again with those outlines.
async fn check_outlines(client: &Client) -> anyhow::Result<String> {
    let distance = async |from: &str| -> anyhow::Result<(f64, f64)> {
        let got = chrome::attribute(client, "workflow", "data-outline-from").await?;
        ensure!(
            got.as_deref() == Some(from),
            "the last outline is from {got:?}"
        );
        Ok((
            workflow_number(client, "data-outline-median-px").await?,
            workflow_number(client, "data-outline-within-1px").await?,
        ))
    };
    let before = workflow_number(client, "data-outlines-refined").await?;
    client
        .find(Locator::Id("model-outlines"))
        .await?
        .click()
        .await?;
    wait_for_outlines(client, before + 3.0).await?;
    let (model_median, model_within) = distance("model").await?;
    ensure!(
        model_median < 1.0 && model_within > 0.7,
        "model outline {model_median} px median from the truth, {model_within} within 1 px"
    );
    // The sketch: the outline shown in camera 1, every 16th point pushed
    // outwards by a wobble of up to 4 px, drawn by pointer events.
    let outline: Vec<[f64; 2]> = serde_json::from_str(
        &client
            .find(Locator::Id("camera-1"))
            .await?
            .attr("data-outline")
            .await?
            .context("camera 1 shows no outline")?,
    )?;
    ensure!(outline.len() > 40, "{} outline points", outline.len());
    let n = outline.len();
    let sketch: Vec<[f64; 2]> = (0..n)
        .step_by(2)
        .map(|k| {
            let (a, b) = (outline[(k + n - 1) % n], outline[(k + 1) % n]);
            let (tx, ty) = (b[0] - a[0], b[1] - a[1]);
            let length = tx.hypot(ty).max(1e-9);
            // Right of the way round: outwards for a clockwise outline.
            let (nx, ny) = (ty / length, -tx / length);
            let wobble = 4.0 * (k as f64 * 0.3).sin();
            [outline[k][0] + nx * wobble, outline[k][1] + ny * wobble]
        })
        .collect();
    client
        .find(Locator::Id("sketch-outline"))
        .await?
        .click()
        .await?;
    let script = "const [points] = arguments;                   const canvas = document.getElementById('camera-1');                   const rect = canvas.getBoundingClientRect();                   const at = ([x, y]) => ({clientX: rect.left + (x + 0.5) * rect.width / canvas.dataset.imageWidth,                                            clientY: rect.top + (y + 0.5) * rect.height / canvas.dataset.imageHeight,                                            pointerId: 1, bubbles: true, buttons: 1});                   canvas.dispatchEvent(new PointerEvent('pointerdown', at(points[0])));                   for (const p of points.slice(1)) canvas.dispatchEvent(new PointerEvent('pointermove', at(p)));                   canvas.dispatchEvent(new PointerEvent('pointerup', at(points[points.length - 1])));";
    client
        .execute(script, vec![serde_json::to_value(&sketch)?])
        .await?;
    wait_for_outlines(client, before + 4.0).await?;
    let (sketch_median, sketch_within) = distance("sketch").await?;
    ensure!(
        sketch_median < 1.0 && sketch_within > 0.6,
        "sketched outline {sketch_median} px median from the truth, {sketch_within} within 1 px"
    );
    let refit_s = click_and_wait(client, "refit-markerless", "fitted").await?;
    let rms = workflow_number(client, "data-markerless-rms-deg").await?;
    ensure!(rms < 5.0, "refitted with the outlines: {rms}° RMS");
    Ok(format!(
        "outlines from the model: {model_median:.2} px median from the truth ({:.0} % within \
         1 px); a sketch of {} points in camera 1: {sketch_median:.2} px ({:.0} %); fitted \
         again in {:.1} s: {rms:.2}° RMS",
        100.0 * model_within,
        sketch.len(),
        100.0 * sketch_within,
        refit_s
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
async fn previews_targets_and_a_recording_stepped_in_chromium() -> anyhow::Result<()> {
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

/// The page's `motion.glb`: glTF binary with the model's joints and a key
/// per fitted frame.
async fn check_glb_download(
    client: &Client,
    model: &solver::body::BodyModel,
    frames: usize,
) -> anyhow::Result<()> {
    let script = "const done = arguments[0]; const link = document.getElementById('download-glb'); \
         if (!link) { done(null); return; } \
         fetch(link.href).then(r => r.arrayBuffer()).then(b => { \
           const magic = String.fromCharCode(...new Uint8Array(b, 0, 4)); \
           const length = new DataView(b).getUint32(12, true); \
           const gltf = JSON.parse(new TextDecoder().decode(new Uint8Array(b, 20, length))); \
           const input = gltf.animations[0].samplers[0].input; \
           done([magic, gltf.nodes.map(n => n.name), gltf.accessors[input].count, b.byteLength]); \
         }, e => done('fetch failed: ' + e));";
    let started = Instant::now();
    let summary = loop {
        let summary = client.execute_async(script, vec![]).await?;
        if !summary.is_null() {
            break summary;
        }
        ensure!(
            started.elapsed() < Duration::from_mins(1),
            "no motion.glb download"
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    };
    ensure!(
        summary[0] == "glTF",
        "motion.glb is not glTF binary: {summary:?}"
    );
    let names: Vec<&str> = summary[1]
        .as_array()
        .map(|names| names.iter().filter_map(serde_json::Value::as_str).collect())
        .unwrap_or_default();
    for joint in &model.joints {
        ensure!(
            names.contains(&joint.name.as_str()),
            "motion.glb lacks {}",
            joint.name
        );
    }
    ensure!(
        summary[2].as_u64() == Some(frames as u64),
        "motion.glb animates {} frames, expected {frames}",
        summary[2]
    );
    println!(
        "motion.glb from the page: {} kB, {} nodes, {frames} frames",
        summary[3].as_u64().unwrap_or(0) / 1000,
        names.len()
    );
    Ok(())
}

/// How long the in-page workflow may take on two slow cores.
const WORKFLOW_PATIENCE: Duration = Duration::from_mins(6);

/// Runs the calibration in the page and checks its report and files: the
/// calibration and a line about it.
async fn calibrate_in_page(client: &Client) -> anyhow::Result<(solver::rig::Rig, String)> {
    // 1. Calibration from the synthetic bar, in the worker.
    let started = Instant::now();
    client
        .find(Locator::Id("run-calibration"))
        .await?
        .click()
        .await?;
    wait_for_workflow(client, "calibrated", WORKFLOW_PATIENCE).await?;
    let number =
        |text: Option<String>| text.and_then(|t| t.parse::<f64>().ok()).unwrap_or(f64::NAN);
    let rms_px = number(chrome::attribute(client, "workflow", "data-calibration-rms-px").await?);
    let spread = number(chrome::attribute(client, "workflow", "data-bar-spread-percent").await?);
    ensure!(rms_px < 0.2, "reprojection RMS {rms_px} px");
    ensure!(spread < 0.05, "bar-length spread {spread} %");
    let report = client
        .find(Locator::Id("calibration-report"))
        .await?
        .text()
        .await?;
    ensure!(
        report.contains("wand score") && report.contains("synthetic truth"),
        "{report}"
    );
    let rig = bridge_free_rig(&download(client, "download-calibration-json").await?)?;
    ensure!(
        rig.cameras.len() == 3,
        "{} cameras in calibration.json",
        rig.cameras.len()
    );
    let toml = download(client, "download-calibration-toml").await?;
    ensure!(toml.contains("[cam_0]"), "calibration.toml: {toml}");
    let calibration_s = started.elapsed().as_secs_f64();
    Ok((
        rig,
        format!("calibration {calibration_s:.1} s (RMS {rms_px:.4} px, bar spread {spread:.4} %)"),
    ))
}

/// Pointing at a target of camera 0 draws its epipolar curves in the other
/// two views. The views show the walk's set `frame`, whose targets are
/// found natively here.
async fn check_epipolar_hover(client: &Client, frame: u64) -> anyhow::Result<()> {
    let config = solver::workflow::WorkflowConfig::default();
    let mut scene = solver::synth::SyntheticScene::new(config.scene.clone());
    let images = scene.render_frame(frame);
    let targets = solver::detect::detect(&images[0], &solver::detect::DetectConfig::default());
    let target = targets.first().context("no target in camera 0")?;
    let canvas = client.find(Locator::Id("camera-0")).await?;
    client
        .execute(
            "const [canvas, x, y] = arguments; canvas.scrollIntoView({block: 'center'}); \
             const r = canvas.getBoundingClientRect(); \
             const scale = r.width / canvas.dataset.imageWidth; \
             canvas.dispatchEvent(new MouseEvent('mousemove', {bubbles: true, \
                 clientX: r.left + (x + 0.5) * scale, clientY: r.top + (y + 0.5) * scale}));",
            vec![
                serde_json::to_value(&canvas)?,
                serde_json::Value::from(target.position_px.x),
                serde_json::Value::from(target.position_px.y),
            ],
        )
        .await?;
    wait_for_status(client, "data-epipolar-curves", "hovering a target", |n| {
        n.parse::<usize>().is_ok_and(|n| n >= 2)
    })
    .await?;
    Ok(())
}

/// The fitted body in the 3-D view, stepped by the timeline.
async fn check_timeline_and_body(client: &Client) -> anyhow::Result<()> {
    // Playing: the frame moves on by itself.
    let first: u64 = status(client, "data-timeline-frame").await?.parse()?;
    wait_for_status(client, "data-timeline-frame", "the timeline playing", |f| {
        f.parse::<u64>().is_ok_and(|f| f != first)
    })
    .await?;
    // Scrubbing pauses on the chosen frame.
    client
        .execute(
            "const s = document.getElementById('timeline-scrub'); s.value = '40'; \
             s.dispatchEvent(new Event('input'));",
            vec![],
        )
        .await?;
    wait_for_status(client, "data-timeline-frame", "scrubbing", |f| f == "40").await?;
    let label = client
        .find(Locator::Id("timeline-label"))
        .await?
        .text()
        .await?;
    ensure!(label.contains("frame 40 of 75"), "{label}");
    let view = client.find(Locator::Id("view3d")).await?;
    client
        .execute(
            "arguments[0].scrollIntoView({block: 'center'});",
            vec![serde_json::to_value(&view)?],
        )
        .await?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    // The skin (shaded, warm: red above green above blue) and the skeleton.
    let triangles: usize = status(client, "data-skin-triangles").await?.parse()?;
    ensure!(
        triangles > 20_000,
        "the skin is not drawn ({triangles} triangles)"
    );
    // The walk's knees and elbows bend enough for the contact to press the
    // shown frame's skin, as the solver's pose does.
    let pressed = wait_for_status(
        client,
        "data-skin-pressed",
        "the contact pressing the skin",
        |n| n.parse::<usize>().is_ok_and(|n| n > 0),
    )
    .await?;
    // The fitted walk's arms swing down against the chest: the worker
    // untangles the shoulders of many of its frames (43 of 75).
    let untangled: usize = status(client, "data-skin-untangled").await?.parse()?;
    ensure!(untangled > 0, "no frame of the fitted walk was untangled");
    println!(
        "the shown frame's skin: {pressed} of its vertices pressed by the contact and the \
         untangling; the motion's shoulders or hips untangled in {untangled} frames"
    );
    let shot = Picture::from_png(&view.screenshot().await?)?;
    let skin = shot.count_where(|[r, g, b]| r > 60 && r > g && g > b && r - b > 30);
    ensure!(skin >= 2000, "the skin is not drawn ({skin} pixels)");
    let points = shot.count_colour([255, 255, 255], 30);
    ensure!(
        points >= 20,
        "the 3-D points are not drawn ({points} pixels)"
    );
    // The switches: the ellipsoids on, the skin off.
    client
        .execute(
            "for (const [id, on] of [['layer-ellipsoids', true], ['layer-skin', false]]) { \
               const s = document.getElementById(id); s.checked = on; \
               s.dispatchEvent(new Event('change')); }",
            vec![],
        )
        .await?;
    wait_for_status(
        client,
        "data-skin-triangles",
        "the skin switched off",
        |t| t == "0",
    )
    .await?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let shot = Picture::from_png(&view.screenshot().await?)?;
    let body = shot.count_colour(BODY_COLOUR, 40);
    ensure!(
        body >= 200,
        "the ellipsoid body is not drawn ({body} pixels)"
    );
    client
        .execute(
            "for (const [id, on] of [['layer-ellipsoids', false], ['layer-skin', true]]) { \
               const s = document.getElementById(id); s.checked = on; \
               s.dispatchEvent(new Event('change')); }",
            vec![],
        )
        .await?;
    skin_playback_rate(client, triangles).await
}

/// The page's frame rate over 3 s: frames, mean interval and 95th
/// percentile, milliseconds.
async fn page_frame_rate(client: &Client) -> anyhow::Result<(u64, f64, f64)> {
    let gaps = client
        .execute_async(
            "const done = arguments[arguments.length - 1]; const t = []; \
             const tick = (now) => { t.push(now); \
               if (now - t[0] < 3000) { requestAnimationFrame(tick); return; } \
               const gaps = []; for (let i = 1; i < t.length; i++) gaps.push(t[i] - t[i - 1]); \
               gaps.sort((a, b) => a - b); \
               done([t.length - 1, (t[t.length - 1] - t[0]) / (t.length - 1), \
                     gaps[Math.floor(0.95 * (gaps.length - 1))]]); }; \
             requestAnimationFrame(tick);",
            vec![],
        )
        .await?;
    Ok((
        gaps[0].as_u64().unwrap_or(0),
        gaps[1].as_f64().unwrap_or(f64::NAN),
        gaps[2].as_f64().unwrap_or(f64::NAN),
    ))
}

/// The skin animated by the fitted motion at playback speed: the page's
/// frame rate while it plays, with the skin and without it, printed.
async fn skin_playback_rate(client: &Client, triangles: usize) -> anyhow::Result<()> {
    client
        .find(Locator::Id("timeline-play"))
        .await?
        .click()
        .await?;
    let (frames, mean_ms, p95_ms) = page_frame_rate(client).await?;
    let skin_shown: usize = status(client, "data-skin-triangles").await?.parse()?;
    ensure!(skin_shown == triangles, "the skin went away while playing");
    client
        .find(Locator::Id("timeline-play"))
        .await?
        .click()
        .await?;
    let (_, paused_ms, _) = page_frame_rate(client).await?;
    client
        .find(Locator::Id("timeline-play"))
        .await?
        .click()
        .await?;
    let skin_switch = client.find(Locator::Id("layer-skin")).await?;
    skin_switch.clone().click().await?;
    let (_, bare_mean_ms, _) = page_frame_rate(client).await?;
    skin_switch.click().await?;
    println!(
        "skin playback: {triangles} triangles posed (at the motion's frame rate) and drawn, \
         {frames} page frames in 3 s: {:.1} fps (mean interval {mean_ms:.1} ms, 95 % within \
         {p95_ms:.1} ms); paused (drawn, not posed): {:.1} fps; without the skin: {:.1} fps",
        1e3 / mean_ms,
        1e3 / paused_ms,
        1e3 / bare_mean_ms
    );
    Ok(())
}

/// The same motion step natively: the same 3-D points, and the fitted
/// body's joints that carry markers in the same places; a line about it.
async fn compare_with_native(
    client: &Client,
    rig: &solver::rig::Rig,
    motion: &solver::bvh::Motion,
) -> anyhow::Result<String> {
    // The 3-D points must agree to rounding (the scene renders the same
    // pixels on both targets). So must the joints that carry markers;
    // angles the markers leave undetermined — neck against head with one
    // head marker, limb twists — could settle apart if the maths libraries'
    // last bits differed, so their difference is reported, not asserted.
    let (native_motion, native_points) = native_workflow(rig)?;
    let points = download(client, "download-points").await?;
    let worst_point_m = worst_point_difference(&points, &native_points)?;
    ensure!(
        worst_point_m < 1e-6,
        "wasm and native 3-D points differ by up to {worst_point_m} m"
    );
    let worst = worst_marker_joint_difference(motion, &native_motion);
    ensure!(
        worst < 1e-3,
        "wasm and native marker joints differ by up to {worst} m"
    );
    let channels = motion
        .frames
        .iter()
        .zip(&native_motion.frames)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0_f64, f64::max);
    Ok(format!(
        "3-D points within {worst_point_m:.1e} m of native, marker joints within {worst:.1e} m, \
         BVH channels within {channels:.1e}"
    ))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn standalone_workflow_from_calibration_to_bvh_in_chromium() -> anyhow::Result<()> {
    let web_dir = built_app()?;
    let (site, _driver, client) = standalone_page(&web_dir).await?;
    let mut outcome = workflow_to_bvh(&client, "standalone", true).await;
    if outcome.is_ok() {
        outcome = renderer_floor(&client, &site).await;
    }
    let _ = client.close().await;
    outcome
}

/// What this browser's renderer allows at all: a page of the app's origin
/// with nothing but a canvas of the 3-D view's size, drawing the skin's
/// number of flat triangles (and 20 000, the goal's) from a static buffer
/// by WebGPU every frame, and an empty page; the frame rates printed beside
/// the app's own.
async fn renderer_floor(
    client: &Client,
    site: &bodycap_tests::static_site::StaticSite,
) -> anyhow::Result<()> {
    let triangles: u64 = status(client, "data-skin-triangles").await?.parse()?;
    let size = client
        .execute(
            "const r = document.getElementById('view3d').getBoundingClientRect(); \
             return [Math.round(r.width), Math.round(r.height)];",
            vec![],
        )
        .await?;
    let (width, height) = (size[0].as_u64().unwrap_or(0), size[1].as_u64().unwrap_or(0));
    ensure!(width > 0 && height > 0, "the 3-D view has no size");
    // A page of the same origin without the app (WebGPU wants a secure
    // context; Chromium's page for a missing file is not one): the
    // worker's script, shown as text.
    client
        .goto(&format!("http://{}/worker.js", site.local_addr))
        .await?;
    let mut rates = Vec::new();
    for count in [0, 20_000, triangles] {
        let rate = client
            .execute_async(
                "const [count, width, height, done] = arguments; \
                 (async () => { \
                 document.body.innerHTML = ''; \
                 const canvas = document.createElement('canvas'); \
                 canvas.style.cssText = `display:block;width:${width}px;height:${height}px`; \
                 canvas.width = width; canvas.height = height; document.body.append(canvas); \
                 const device = await (await navigator.gpu.requestAdapter()).requestDevice(); \
                 const context = canvas.getContext('webgpu'); \
                 const format = navigator.gpu.getPreferredCanvasFormat(); \
                 context.configure({device, format, alphaMode: 'opaque'}); \
                 const side = Math.ceil(Math.sqrt(Math.max(count, 1) / 2)); \
                 const v = new Float32Array(Math.max(count, 1) * 9); \
                 for (let k = 0; k < count; k++) { \
                   const i = Math.floor(k / 2 / side), j = (k >> 1) % side, d = 0.4 / side, e = 1.6 / side; \
                   const x = -0.2 + 0.4 * i / side, y = -0.8 + 1.6 * j / side; \
                   v.set(k % 2 ? [x, y, 0.5, x + d, y, 0.5, x, y + e, 0.5] \
                               : [x + d, y, 0.5, x + d, y + e, 0.5, x, y + e, 0.5], 9 * k); } \
                 const buffer = device.createBuffer({size: v.byteLength, \
                   usage: GPUBufferUsage.VERTEX | GPUBufferUsage.COPY_DST}); \
                 device.queue.writeBuffer(buffer, 0, v); \
                 const module = device.createShaderModule({code: \
                   '@vertex fn vs(@location(0) p: vec3f) -> @builtin(position) vec4f { return vec4f(p, 1); } \
                    @fragment fn fs() -> @location(0) vec4f { return vec4f(0.8, 0.6, 0.5, 1); }'}); \
                 const depth = device.createTexture({size: [width, height], format: 'depth24plus', \
                   usage: GPUTextureUsage.RENDER_ATTACHMENT}); \
                 const pipeline = device.createRenderPipeline({layout: 'auto', \
                   vertex: {module, entryPoint: 'vs', buffers: [{arrayStride: 12, \
                     attributes: [{shaderLocation: 0, offset: 0, format: 'float32x3'}]}]}, \
                   fragment: {module, entryPoint: 'fs', targets: [{format}]}, \
                   depthStencil: {format: 'depth24plus', depthWriteEnabled: true, depthCompare: 'less'}}); \
                 const t = []; \
                 const tick = (now) => { \
                   const encoder = device.createCommandEncoder(); \
                   const pass = encoder.beginRenderPass({colorAttachments: [{ \
                       view: context.getCurrentTexture().createView(), loadOp: 'clear', storeOp: 'store', \
                       clearValue: {r: 0, g: 0, b: 0.1, a: 1}}], \
                     depthStencilAttachment: {view: depth.createView(), depthClearValue: 1, \
                       depthLoadOp: 'clear', depthStoreOp: 'store'}}); \
                   pass.setPipeline(pipeline); pass.setVertexBuffer(0, buffer); \
                   if (count > 0) pass.draw(3 * count); \
                   pass.end(); device.queue.submit([encoder.finish()]); \
                   t.push(now); \
                   if (now - t[0] < 3000) requestAnimationFrame(tick); \
                   else done((t.length - 1) * 1000 / (t[t.length - 1] - t[0])); }; \
                 requestAnimationFrame(tick); \
                 })().catch((error) => done(String(error)));",
                vec![count.into(), width.into(), height.into()],
            )
            .await?;
        rates.push(
            rate.as_f64()
                .ok_or_else(|| anyhow::anyhow!("the renderer floor failed: {rate}"))?,
        );
    }
    println!(
        "renderer floor ({width}×{height} px canvas, WebGPU, nothing else on the page): \
         {:.1} fps clearing it, {:.1} fps drawing 20000 flat triangles, {:.1} fps drawing \
         {triangles}",
        rates[0], rates[1], rates[2]
    );
    ensure!(
        rates.iter().all(|r| r.is_finite() && *r > 0.0),
        "the renderer floor drew no frames: {rates:?}"
    );
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn the_workflow_beside_a_live_bridge_in_chromium() -> anyhow::Result<()> {
    let web_dir = built_app()?;
    let server = start(&web_dir, 25.0).await?;
    let driver = ChromeDriver::start()?;
    let client = driver.session(Graphics::WebGl2).await?;
    let outcome = async {
        client
            .goto(&format!("http://{}/?backend=webgl2", server.local_addr))
            .await?;
        wait_for_frame_sets(&client).await?;
        // The camera views stay the live stream's.
        workflow_to_bvh(&client, "beside a live bridge, WebGL2", false).await?;
        // The same motion step on the next 75 sets the bridge sends.
        client
            .find(Locator::Id("run-stream"))
            .await?
            .click()
            .await?;
        wait_for_workflow(&client, "fitted", WORKFLOW_PATIENCE).await?;
        let progress = workflow_progress(&client).await?;
        ensure!(
            progress.contains("fitted: 75 frames") && progress.contains("the stream's cameras"),
            "{progress}"
        );
        println!("browser workflow on the live stream: {progress}");
        // The live stream went on meanwhile.
        ensure!(
            status(&client, "data-connected").await? == "true",
            "the bridge connection dropped"
        );
        anyhow::Ok(())
    }
    .await;
    let _ = client.close().await;
    server.shutdown().await?;
    outcome
}

/// A bar waved through the volume, as the bridge replays its recording:
/// the page collects 150 sets, the worker detects the bar in each and
/// calibrates the rig, and the calibration (in the first camera's frame)
/// matches the recording's own cameras.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn calibration_from_a_bar_recording_on_the_bridge_in_chromium() -> anyhow::Result<()> {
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

/// **Reconstruct & fit files** on the opened files, waited for until they
/// are fitted; the seconds it took and the status line, which must say
/// that `frames` frames were fitted.
async fn fit_local_files(client: &Client, frames: usize) -> anyhow::Result<(f64, String)> {
    let seconds = click_and_wait(client, "local-fit", "fitted").await?;
    let progress = workflow_progress(client).await?;
    ensure!(
        progress.contains(&format!("fitted: {frames} frames")),
        "{progress}"
    );
    Ok((seconds, progress))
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

/// After a calibration from `source` (`stream`, `files`): the rig against
/// the source's own cameras — the largest principal distance error (%) and
/// baseline error (mm), both bounded.
async fn calibrated_against_source(client: &Client, source: &str) -> anyhow::Result<(f64, f64)> {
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
fn flat_capture(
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
fn video_capture(capture: &std::path::Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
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
async fn calibrate_wand_files(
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
async fn open_files(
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
async fn open_in(client: &Client, input: &str, list: &str, sets: usize) -> anyhow::Result<String> {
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
async fn local_videos_are_fitted_in_chromium() -> anyhow::Result<()> {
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
fn worst_frame_median_from_truth(points: &str, truth: &std::path::Path) -> anyhow::Result<f64> {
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

/// Image sequences opened as local files in a standalone page: a walk
/// (with its calibration) reconstructed and fitted, then a bar sequence
/// calibrated, each against the capture's own truth.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn local_image_files_are_fitted_and_calibrated_in_chromium() -> anyhow::Result<()> {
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

/// The page's handlers over 30 ms (its `data-long-work`) that started at
/// or after `since_ms` on its clock.
async fn handlers_since(client: &Client, since_ms: f64) -> anyhow::Result<String> {
    let all = status(client, "data-long-work").await?;
    let since: Vec<&str> = all
        .split(", ")
        .filter(|entry| {
            entry
                .rsplit_once(" at ")
                .and_then(|(_, at)| at.trim_end_matches(" ms").parse::<f64>().ok())
                .is_some_and(|at| at >= since_ms)
        })
        .collect();
    Ok(if since.is_empty() {
        "none".to_owned()
    } else {
        since.join(", ")
    })
}

/// Calibration, then reconstruction and fit, from the page's workflow
/// panel, every result checked (downloads against native, plots, the body
/// in 3-D, the console).
async fn workflow_to_bvh(
    client: &Client,
    setting: &str,
    views_from_worker: bool,
) -> anyhow::Result<()> {
    // 1. Calibration from the synthetic bar, in the worker.
    let (rig, calibrated) = calibrate_in_page(client).await?;

    // 2. Reconstruction, tracking and fit of the walk with it, the page's
    // long tasks (over 50 ms, the Long Tasks API) watched meanwhile.
    watch_long_tasks(client, "__fitTasks").await?;
    let clicked_ms = client
        .execute("return performance.now();", vec![])
        .await?
        .as_f64()
        .unwrap_or(0.0);
    let started = Instant::now();
    client
        .find(Locator::Id("run-motion"))
        .await?
        .click()
        .await?;
    wait_for_workflow(client, "fitted", WORKFLOW_PATIENCE).await?;
    let motion_s = started.elapsed().as_secs_f64();
    // The fit's results shown too: the skin arrives after `fitted`, and is
    // drawn a second.
    wait_for_status(client, "data-skin-triangles", "the fitted skin", |t| {
        t.parse::<u64>().is_ok_and(|n| n > 0)
    })
    .await?;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let (long_count, longest_ms) = long_tasks(client, "__fitTasks").await?;
    let long_work = handlers_since(client, clicked_ms).await?;
    let long_tasks = format!(
        "main-thread tasks over 50 ms during it, its results and skin shown: {long_count} \
         (longest {longest_ms:.0} ms; the page's handlers over 30 ms: {long_work})"
    );
    let bvh = download(client, "download-bvh").await?;
    let motion = solver::bvh::Motion::parse(&bvh, 1.0)?;
    let model = solver::body::BodyModel::standard();
    let frames = solver::workflow::WorkflowConfig::default().walk_sets;
    ensure!(
        motion.frames.len() == frames,
        "{} BVH frames, expected {frames}",
        motion.frames.len()
    );
    let names: Vec<&str> = motion.joints.iter().map(|j| j.name.as_str()).collect();
    for bone in &model.joints {
        ensure!(
            names.contains(&bone.name.as_str()),
            "joint {} missing from {names:?}",
            bone.name
        );
    }
    let compared = compare_with_native(client, &rig, &motion).await?;
    let truth = check_against_the_walker(client, &motion).await?;
    let csv = download(client, "download-angles").await?;
    ensure!(
        csv.lines().count() == frames + 1,
        "angles.csv has {} lines",
        csv.lines().count()
    );
    let trajectories = download(client, "download-trajectories").await?;
    ensure!(
        trajectories.contains("bodycap-trajectories"),
        "trajectories.json"
    );
    check_glb_download(client, &model, frames).await?;
    for plot in [
        "plot-angles",
        "plot-rays",
        "plot-bar-lengths",
        "plot-residuals",
    ] {
        ensure!(client.find(Locator::Id(plot)).await.is_ok(), "no {plot}");
    }
    check_timeline_and_body(client).await?;
    if views_from_worker {
        println!("{}", check_frame_view(client, 20).await?);
        // The views show frame 20 now.
        check_epipolar_hover(client, 20).await?;
        // The worker's sets, targets ringed, in the camera views.
        let shot = camera_shot(client, 0).await?;
        ensure!(
            grey_bright_pixels(&shot) >= 14,
            "the walk is not drawn in camera 0"
        );
        ensure!(
            shot.count_colour(TARGET_RING, 60) >= 50,
            "the targets are not ringed"
        );
        println!("{}", check_markerless(client).await?);
        println!("{}", check_outlines(client).await?);
        println!("{}", check_refined_skin(client).await?);
    }
    println!(
        "browser workflow ({setting}, wasm in a worker): {calibrated}; reconstruction + fit \
         of {frames} sets {motion_s:.1} s ({long_tasks}); {compared}; {truth}"
    );
    no_console_errors(client).await?;
    Ok(())
}

/// The downloaded BVH against the walker's true joint angles, and the
/// page's own figure for them; a line about both.
async fn check_against_the_walker(
    client: &Client,
    motion: &solver::bvh::Motion,
) -> anyhow::Result<String> {
    let errors = bodycap_tests::truth::bvh_against_walker(motion)?;
    ensure!(
        errors.rms_deg < TRUTH_ANGLE_RMS_DEG,
        "the BVH's joints turn {:.2}° RMS from the walker's (worst {:.1}° at {})",
        errors.rms_deg,
        errors.max_deg,
        errors.worst_joint
    );
    let number = |text: Option<String>| text.and_then(|t| t.parse::<f64>().ok());
    let page_rms = number(chrome::attribute(client, "workflow", "data-truth-angle-rms-deg").await?)
        .context("the page reports no angles against the truth")?;
    let dofs = number(chrome::attribute(client, "workflow", "data-truth-angle-dofs").await?)
        .unwrap_or(0.0);
    ensure!(
        page_rms < TRUTH_ANGLE_RMS_DEG && dofs >= 20.0,
        "the page's fit is {page_rms}° RMS from the walker over {dofs} DOFs"
    );
    Ok(format!(
        "BVH joint rotations {:.2}° RMS from the walker's (worst {:.1}° at {}, {} compared); \
         the page's angles {page_rms:.2}° RMS over {dofs} DOFs",
        errors.rms_deg, errors.max_deg, errors.worst_joint, errors.compared
    ))
}

/// The body-fit bound on joint angles against synthetic truth, degrees RMS.
const TRUTH_ANGLE_RMS_DEG: f64 = 2.0;

/// A calibration file as the page downloaded it.
fn bridge_free_rig(text: &str) -> anyhow::Result<solver::rig::Rig> {
    Ok(solver::rig::Rig::from_json(text)?)
}

/// The motion step run natively with the page's calibration: the BVH
/// motion and the 3-D points per frame.
fn native_workflow(
    rig: &solver::rig::Rig,
) -> anyhow::Result<(solver::bvh::Motion, Vec<Vec<[f64; 3]>>)> {
    let config = solver::workflow::WorkflowConfig::default();
    let mut scene = solver::synth::SyntheticScene::new(config.scene.clone());
    let mut sets = (0..config.walk_sets as u64).map(|k| scene.render_frame(k));
    let motion = solver::workflow::reconstruct_and_fit(
        &config,
        &rig.cameras,
        &mut sets,
        &mut |_| {},
        &mut |_, _, _| {},
    )?;
    let bvh = bodycap_tests::truth::fitted_bvh(&motion)?;
    let points = motion
        .points
        .iter()
        .map(|frame| frame.iter().map(|p| [p.x, p.y, p.z]).collect())
        .collect();
    Ok((bvh, points))
}

/// The largest distance from a point of the page's `points.json` to the
/// nearest native point of its frame, metres.
fn worst_point_difference(text: &str, native: &[Vec<[f64; 3]>]) -> anyhow::Result<f64> {
    let frames = page_points(text)?;
    ensure!(
        frames.len() == native.len(),
        "{} frames of points, native {}",
        frames.len(),
        native.len()
    );
    let mut worst = 0.0_f64;
    for (points, native) in frames.iter().zip(native) {
        ensure!(
            points.len() == native.len(),
            "{} points, native {}",
            points.len(),
            native.len()
        );
        for p in points {
            worst = worst.max(nearest_m(p, native));
        }
    }
    Ok(worst)
}

/// The largest distance between the two motions' positions of the joints
/// the walker's markers sit on, metres.
fn worst_marker_joint_difference(a: &solver::bvh::Motion, b: &solver::bvh::Motion) -> f64 {
    let carrying: Vec<usize> = solver::fit::retarget::WALKER_JOINTS
        .iter()
        .filter(|(_, place, _)| *place == solver::fit::retarget::Place::Centre)
        .filter_map(|(name, _, _)| a.joints.iter().position(|j| j.name == *name))
        .collect();
    (0..a.frames.len().min(b.frames.len()))
        .flat_map(|frame| {
            let (pa, pb) = (a.joint_positions(frame), b.joint_positions(frame));
            carrying
                .iter()
                .map(move |&j| (pa[j] - pb[j]).norm())
                .collect::<Vec<_>>()
        })
        .fold(0.0, f64::max)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
async fn benchmark_triplets_per_second_in_chromium() -> anyhow::Result<()> {
    let web_dir = built_app()?;
    let (_site, _driver, client) = standalone_page(&web_dir).await?;
    let outcome = async {
        // The page's own frames while the worker computes: the gaps between
        // animation frames are what a user feels.
        client
            .execute(
                "window.__frameTimes = []; \
                 const tick = (t) => { window.__frameTimes.push(t); requestAnimationFrame(tick); }; \
                 requestAnimationFrame(tick);",
                vec![],
            )
            .await?;
        watch_long_tasks(&client, "__longTasks").await?;
        // The observer sees a task the page is known to block for: a busy
        // wait of 70 ms, then its record is cleared for the benchmark.
        client
            .execute(
                "setTimeout(() => { const t0 = performance.now(); \
                   while (performance.now() - t0 < 70) {} }, 0);",
                vec![],
            )
            .await?;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let (probe, _) = long_tasks(&client, "__longTasks").await?;
        ensure!(probe >= 1, "the Long Tasks observer missed a 70 ms task");
        client
            .execute("window.__longTasks.length = 0;", vec![])
            .await?;
        client.find(Locator::Id("run-bench")).await?.click().await?;
        let started = Instant::now();
        let rate = loop {
            if let Some(rate) = chrome::attribute(&client, "workflow", "data-triplets-per-s").await?
            {
                break rate.parse::<f64>()?;
            }
            ensure!(started.elapsed() < WORKFLOW_PATIENCE, "no benchmark figure");
            tokio::time::sleep(Duration::from_millis(250)).await;
        };
        let gaps = client
            .execute(
                "const t = window.__frameTimes; const gaps = []; \
                 for (let i = 1; i < t.length; i++) gaps.push(t[i] - t[i - 1]); \
                 gaps.sort((a, b) => a - b); \
                 const mean = gaps.reduce((a, b) => a + b, 0) / Math.max(gaps.length, 1); \
                 return [gaps[gaps.length - 1] || 0, t.length, mean, gaps[Math.floor(0.95 * (gaps.length - 1))] || 0, \
                         gaps.filter((g) => g > 50).length];",
                vec![],
            )
            .await?;
        let worst_gap_ms = gaps[0].as_f64().unwrap_or(f64::NAN);
        let frames = gaps[1].as_u64().unwrap_or(0);
        let (mean_gap_ms, p95_gap_ms) = (
            gaps[2].as_f64().unwrap_or(f64::NAN),
            gaps[3].as_f64().unwrap_or(f64::NAN),
        );
        // Tasks of the page's main thread over 50 ms (the Long Tasks API):
        // what blocks the page itself, apart from the gaps the machine's
        // scheduling leaves between frames.
        let (long_count, longest_task_ms) = long_tasks(&client, "__longTasks").await?;
        let long_gaps = gaps[4].as_u64().unwrap_or(0);
        println!(
            "browser benchmark (wasm, SIMD, in a Web Worker): {rate:.1} triplets/s through \
             detect → correspond → intersect → track → fit at 3 × 768 × 576 (100 sets); \
             the page drew {frames} frames meanwhile, {mean_gap_ms:.1} ms apart on average, \
             95 % within {p95_gap_ms:.1} ms, {long_gaps} over 50 ms, longest {worst_gap_ms:.1} ms; \
             main-thread tasks \
             over 50 ms: {long_count} (longest {longest_task_ms:.1} ms) \
             (native: `cargo bench -p solver --bench pipeline -- workflow`)"
        );
        ensure!(rate > 0.0, "no throughput");
        no_console_errors(&client).await?;
        anyhow::Ok(())
    }
    .await;
    let _ = client.close().await;
    outcome
}
