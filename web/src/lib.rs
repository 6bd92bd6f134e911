//! # web — the bodycap browser app
//!
//! Compiled to `wasm32-unknown-unknown` only; natively this crate is empty.
//! It connects to a bridge over WebSocket, decodes [`solver::wire`] messages,
//! paints the camera images and draws the rig in 3-D with wgpu (WebGPU where
//! the browser offers it, WebGL2 otherwise).
//!
//! | module | what it does |
//! |---|---|
//! | [`app`] | page state, the animation loop; the worker's results for the whole page |
//! | `status` | the status line and its `data-` attributes (a leaf) |
//! | `controls` | the recording and playback controls (a leaf) |
//! | `timeline` | the fitted motion's timeline and layer switches (a leaf) |
//! | `params` | the page's URL parameters (a leaf) |
//! | [`stream`] | the WebSocket connection to the bridge |
//! | [`camera_views`] | one 2-D canvas per camera |
//! | [`local_files`] | image sequences opened in the page, decoded by the browser |
//! | [`scene`] | the wgpu 3-D view: ground grid and camera frustums |
//! | [`orbit`] | the orbiting viewpoint of the 3-D view |
//! | [`motion_view`] | the fitted motion in 3-D: points, trajectories, ellipsoid body |
//! | [`skin_view`] | the animation model's skin in the 3-D view |
//! | [`workflow`] | the workflow panel: jobs, progress, report, plots, downloads |
//! | [`sketch`] | the markerless panel's buttons and the sketch tool on the camera views |
//! | [`worker`] | the solver in a Web Worker (`worker.js` starts it) |
//! | [`worker_protocol`] | the typed messages between the page and the worker (a leaf) |
//! | `dom` | small DOM helpers every panel uses (a leaf) |
//! | [`plots`] | SVG curves and histograms |
//!
//! URL parameters: `bridge=ws://HOST:PORT/ws` (default: the page's own host),
//! `token=…` (passed on to the bridge's stream; needed beyond loopback),
//! `backend=webgpu|webgl2` (default: WebGPU when available), `fps=N` (ask the
//! bridge for at most N frame sets per second), `paint=page` (the camera
//! images painted in the page, not in the paint worker), `standalone=1` (no bridge:
//! the synthetic capture and the workflows run in the page alone — also
//! chosen when no bridge answers).
#![cfg(target_arch = "wasm32")]

pub mod app;
pub mod camera_views;
mod controls;
mod dom;
pub mod local_files;
pub mod motion_view;
pub mod orbit;
mod params;
pub mod plots;
pub mod scene;
pub mod sketch;
pub mod skin_view;
mod status;
pub mod stream;
mod timeline;
pub mod worker;
pub mod worker_protocol;
pub mod workflow;

use wasm_bindgen::prelude::*;

/// Entry point, run once when the module is instantiated.
#[wasm_bindgen(start)]
pub fn start() {
    console_error_panic_hook::set_once();
    // In the Web Worker `worker.js` starts the solver instead.
    if web_sys::window().is_none() {
        return;
    }
    wasm_bindgen_futures::spawn_local(async {
        if let Err(error) = app::App::launch().await {
            web_sys::console::error_1(&format!("bodycap: {error}").into());
        }
    });
}
