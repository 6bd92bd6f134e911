//! What the workflow tests check in the page: the markerless fit, the
//! frame view, the refined skin, the outlines, the glTF download, the
//! epipolar hover, the timeline, the frame rates and the native comparison.

use std::time::{Duration, Instant};

use anyhow::{Context as _, bail, ensure};
use bodycap_tests::chrome::{self};
use bodycap_tests::pixels::Picture;
use fantoccini::{Client, Locator};

use crate::{
    WORKFLOW_PATIENCE, camera_shot, click_and_wait, download, nearest_m, page_points, status,
    wait_for_status, wait_for_workflow, workflow_progress,
};

/// Colour of the fitted body's ellipses in the 3-D view (sRGB bytes).
pub(super) const BODY_COLOUR: [u8; 3] = [89, 224, 112];

/// Colour of the rings the camera views draw round detected targets.
pub(super) const TARGET_RING: [u8; 3] = [0x35, 0xe0, 0x6f];
/// The colour of a snake's outline in a camera view (`#4dd2ff`).
pub(super) const OUTLINE: [u8; 3] = [0x4d, 0xd2, 0xff];
/// The fitted body's projected outline in the camera views (`#c77dff`).
pub(super) const MODEL_OUTLINE: [u8; 3] = [0xc7, 0x7d, 0xff];

/// The markerless step on the timeline's frame: stereo attractors of three
/// pairs, three snake outlines, the fit's joint angles against the body
/// it rendered, and the outline drawn in camera 0.
pub(super) async fn check_markerless(client: &Client) -> anyhow::Result<String> {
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
pub(super) async fn check_frame_view(client: &Client, frame: usize) -> anyhow::Result<String> {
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
pub(super) async fn check_refined_skin(client: &Client) -> anyhow::Result<String> {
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
pub(super) async fn workflow_number(client: &Client, name: &str) -> anyhow::Result<f64> {
    Ok(chrome::attribute(client, "workflow", name)
        .await?
        .and_then(|t| t.parse::<f64>().ok())
        .unwrap_or(0.0))
}

/// Waits until the outline jobs refined `count` outlines in all.
pub(super) async fn wait_for_outlines(client: &Client, count: f64) -> anyhow::Result<()> {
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
pub(super) async fn check_outlines(client: &Client) -> anyhow::Result<String> {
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

/// The page's `motion.glb`: glTF binary with the model's joints and a key
/// per fitted frame.
pub(super) async fn check_glb_download(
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

/// Pointing at a target of camera 0 draws its epipolar curves in the other
/// two views. The views show the walk's set `frame`, whose targets are
/// found natively here.
pub(super) async fn check_epipolar_hover(client: &Client, frame: u64) -> anyhow::Result<()> {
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
pub(super) async fn check_timeline_and_body(client: &Client) -> anyhow::Result<()> {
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
pub(super) async fn page_frame_rate(client: &Client) -> anyhow::Result<(u64, f64, f64)> {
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
pub(super) async fn skin_playback_rate(client: &Client, triangles: usize) -> anyhow::Result<()> {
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
pub(super) async fn compare_with_native(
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

/// The motion step run natively with the page's calibration: the BVH
/// motion and the 3-D points per frame.
pub(super) fn native_workflow(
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
pub(super) fn worst_point_difference(text: &str, native: &[Vec<[f64; 3]>]) -> anyhow::Result<f64> {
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
pub(super) fn worst_marker_joint_difference(
    a: &solver::bvh::Motion,
    b: &solver::bvh::Motion,
) -> f64 {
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
