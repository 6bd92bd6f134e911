//! The worker's stream jobs: sets the page passes on one by one — from a
//! bridge's stream (live, or a recording it plays) or from local files —
//! reconstructed as they come and fitted at the end (the motion step), or
//! the bar detected in each and the rig calibrated from them at the end.

use solver::calibrate::CalibrateConfig;
use solver::camera::Camera;
use solver::rig::Rig;
use solver::workflow::{CalibrationBuilder, MotionBuilder, image_sizes};
use wasm_bindgen::JsValue;
use web_sys::DedicatedWorkerGlobalScope;

use crate::worker::calibration;
use crate::worker::fitted::{self, FittedBody};
use crate::worker::frame_view::ObservedMotion;
use crate::worker::reply::{iteration_poster, post, post_progress, progress_poster};
use crate::worker_protocol::{self, CalibrationSource, Reply};

/// The cameras of a rig file's JSON.
pub(super) fn cameras_of(rig_json: &str) -> Result<Vec<Camera>, String> {
    Ok(Rig::from_json(rig_json)
        .map_err(|e| format!("rig_json: {e}"))?
        .cameras)
}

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
pub(super) fn motion(
    rig_json: &str,
    frame_rate_hz: f64,
    cameras_label: String,
) -> Result<StreamJob, String> {
    let cameras = cameras_of(rig_json)?;
    if !(frame_rate_hz > 0.0 && frame_rate_hz.is_finite()) {
        return Err("stream_motion needs a positive frame_rate_hz".into());
    }
    Ok(StreamJob::Motion(
        MotionBuilder::new(cameras),
        1.0 / frame_rate_hz,
        cameras_label,
    ))
}

/// [`crate::worker_protocol::Request::StreamCalibration`]: a calibration
/// builder for the sets to come.
pub(super) fn calibration(
    rig_json: &str,
    bar_length_m: f64,
    source: CalibrationSource,
    compare: bool,
) -> Result<StreamJob, String> {
    let cameras = cameras_of(rig_json)?;
    if !(bar_length_m > 0.0 && bar_length_m.is_finite()) {
        return Err("the bar length must be a positive number of metres".into());
    }
    Ok(StreamJob::Calibration(
        Box::new(CalibrationBuilder::new(image_sizes(&cameras))),
        bar_length_m,
        compare.then_some(cameras),
        source,
    ))
}

/// [`crate::worker_protocol::Request::StreamSet`]: one set of the stream
/// job `job`, its images in `payload`.
pub(super) fn stream_set(
    scope: &DedicatedWorkerGlobalScope,
    job: Option<&mut StreamJob>,
    sizes: &[[u32; 2]],
    payload: &JsValue,
) -> Result<(), String> {
    let images =
        worker_protocol::images_of(payload, sizes).map_err(|e| format!("stream_set: {e}"))?;
    match job.ok_or("stream_set before the stream job began")? {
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
/// sets that came, or the calibration from them; a fitted motion's
/// cameras and body, for the jobs after it.
pub(super) fn end_stream_job(
    scope: &DedicatedWorkerGlobalScope,
    job: Option<StreamJob>,
    skin_levels: usize,
) -> Result<Option<(ObservedMotion, FittedBody)>, String> {
    match job.ok_or("stream_end before the stream job began")? {
        StreamJob::Motion(builder, frame_time_s, label) => {
            let cameras = builder.cameras().to_vec();
            let motion = builder
                .finish(frame_time_s, &mut progress_poster(scope))
                .map_err(|e| e.to_string())?;
            let observed = ObservedMotion::of(cameras, None, &motion);
            let body = fitted::post_fitted(scope, &motion, &label, None, skin_levels)?;
            Ok(Some((observed, body)))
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
            Ok(None)
        }
    }
}
