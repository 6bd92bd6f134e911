//! The workflow from calibration to BVH in the page, standalone and beside
//! a live bridge, compared with the native workflow and the walker's truth.

use std::time::{Duration, Instant};

use anyhow::{Context as _, ensure};
use bodycap_tests::bridge::start;
use bodycap_tests::chrome::{self, ChromeDriver, Graphics};
use fantoccini::{Client, Locator};

use crate::workflow_checks::{
    TARGET_RING, check_epipolar_hover, check_frame_view, check_glb_download, check_markerless,
    check_outlines, check_refined_skin, check_timeline_and_body, compare_with_native,
};
use crate::{WORKFLOW_PATIENCE, workflow_progress};
use crate::{
    built_app, camera_shot, download, grey_bright_pixels, long_tasks, no_console_errors,
    standalone_page, status, wait_for_frame_sets, wait_for_status, wait_for_workflow,
    watch_long_tasks,
};

/// Runs the calibration in the page and checks its report and files: the
/// calibration and a line about it.
pub(super) async fn calibrate_in_page(
    client: &Client,
) -> anyhow::Result<(solver::rig::Rig, String)> {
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
pub(super) async fn standalone_workflow_from_calibration_to_bvh_in_chromium() -> anyhow::Result<()>
{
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
pub(super) async fn renderer_floor(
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
pub(super) async fn the_workflow_beside_a_live_bridge_in_chromium() -> anyhow::Result<()> {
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

/// The page's handlers over 30 ms (its `data-long-work`) that started at
/// or after `since_ms` on its clock.
pub(super) async fn handlers_since(client: &Client, since_ms: f64) -> anyhow::Result<String> {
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
pub(super) async fn workflow_to_bvh(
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
pub(super) async fn check_against_the_walker(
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
pub(super) const TRUTH_ANGLE_RMS_DEG: f64 = 2.0;

/// A calibration file as the page downloaded it.
pub(super) fn bridge_free_rig(text: &str) -> anyhow::Result<solver::rig::Rig> {
    Ok(solver::rig::Rig::from_json(text)?)
}
