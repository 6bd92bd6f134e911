//! The worker's stream jobs: sets the page passes on one by one — from a
//! bridge's stream (live, or a recording it plays) or from local files —
//! reconstructed as they come and fitted at the end (the motion step), or
//! the bar detected in each and the rig calibrated from them at the end.

use solver::calibrate::CalibrateConfig;
use solver::camera::Camera;
use solver::workflow::{CalibrationBuilder, MotionBuilder, image_sizes};
use wasm_bindgen::JsValue;
use web_sys::DedicatedWorkerGlobalScope;

use super::{
    WorkerState, calibration, cameras_of, fitted, frame_view, iteration_poster, post, post_progress,
};
use crate::worker_protocol::{self, CalibrationSource, Reply};

/// A stream job under way.
pub(super) enum StreamJob {
    /// The motion step: the builder, the frame interval (seconds) and what
    /// the cameras are (for the report).
    Motion(MotionBuilder, f64, String),
    /// A calibration from the bar in the stream: the builder, the bar's
    /// length (metres), the stream's own cameras when they are a
    /// calibration to compare with, and where the sets come from.
    Calibration(
        Box<CalibrationBuilder>,
        f64,
        Option<Vec<Camera>>,
        CalibrationSource,
    ),
}

/// [`crate::worker_protocol::Request::StreamMotion`]: a motion builder for
/// the sets to come.
pub(super) fn begin_motion(
    state: &mut WorkerState,
    rig_json: &str,
    frame_rate_hz: f64,
    cameras_label: String,
) -> Result<(), String> {
    let cameras = cameras_of(rig_json)?;
    if !(frame_rate_hz > 0.0 && frame_rate_hz.is_finite()) {
        return Err("stream_motion needs a positive frame_rate_hz".into());
    }
    state.stream = Some(StreamJob::Motion(
        MotionBuilder::new(cameras),
        1.0 / frame_rate_hz,
        cameras_label,
    ));
    Ok(())
}

/// [`crate::worker_protocol::Request::StreamCalibration`]: a calibration
/// builder for the sets to come.
pub(super) fn begin_calibration(
    state: &mut WorkerState,
    rig_json: &str,
    bar_length_m: f64,
    source: CalibrationSource,
    compare: bool,
) -> Result<(), String> {
    let cameras = cameras_of(rig_json)?;
    if !(bar_length_m > 0.0 && bar_length_m.is_finite()) {
        return Err("the bar length must be a positive number of metres".into());
    }
    state.stream = Some(StreamJob::Calibration(
        Box::new(CalibrationBuilder::new(image_sizes(&cameras))),
        bar_length_m,
        compare.then_some(cameras),
        source,
    ));
    Ok(())
}

/// [`crate::worker_protocol::Request::StreamSet`]: one set of the stream
/// job, its images in `payload`.
pub(super) fn stream_set(
    scope: &DedicatedWorkerGlobalScope,
    state: &mut WorkerState,
    sizes: &[[u32; 2]],
    payload: &JsValue,
) -> Result<(), String> {
    let images =
        worker_protocol::images_of(payload, sizes).map_err(|e| format!("stream_set: {e}"))?;
    match state
        .stream
        .as_mut()
        .ok_or("stream_set before the stream job began")?
    {
        StreamJob::Motion(builder, ..) => {
            builder.push(&images).map_err(|e| e.to_string())?;
            post_progress(
                scope,
                "reconstructing the stream's sets",
                builder.len(),
                builder.len(),
            );
        }
        StreamJob::Calibration(builder, ..) => {
            builder.push(&images).map_err(|e| e.to_string())?;
            post_progress(
                scope,
                &format!(
                    "detecting the bar in the stream's sets ({} usable)",
                    builder.usable()
                ),
                builder.len(),
                builder.len(),
            );
        }
    }
    Ok(())
}

/// [`crate::worker_protocol::Request::StreamEnd`]: tracking and fit of the
/// sets that came, or the calibration from them.
pub(super) fn end_stream_job(
    scope: &DedicatedWorkerGlobalScope,
    state: &mut WorkerState,
    skin_levels: usize,
) -> Result<(), String> {
    let stream_job = state
        .stream
        .take()
        .ok_or("stream_end before the stream job began")?;
    match stream_job {
        StreamJob::Motion(builder, frame_time_s, label) => {
            let cameras = builder.cameras().to_vec();
            let motion = builder
                .finish(frame_time_s, &mut super::progress_poster(scope))
                .map_err(|e| e.to_string())?;
            state.observed = Some(frame_view::ObservedMotion::of(cameras, None, &motion));
            fitted::post_fitted(scope, state, &motion, &label, None, skin_levels);
        }
        StreamJob::Calibration(builder, bar_length_m, stream_cameras, source) => {
            let (sets, usable) = (builder.len(), builder.usable());
            let config = CalibrateConfig {
                bar_length_m,
                ..CalibrateConfig::default()
            };
            let (calibration, _) = builder
                .finish(Vec::new(), &config, &mut iteration_poster(scope))
                .map_err(|e| format!("calibration from {sets} sets ({usable} usable): {e}"))?;
            let mut reply = calibration::calibrated(&calibration, bar_length_m, None)?;
            reply.source = source;
            reply.sets = Some(sets);
            reply.against_stream = stream_cameras
                .map(|cameras| calibration::against_stream(&calibration.cameras, &cameras));
            post(scope, &Reply::Calibrated(Box::new(reply)));
        }
    }
    Ok(())
}
