//! The worker's calibration replies: the [`Calibrated`] report of any
//! calibration (synthetic, from a stream's or files' bar, from wand files)
//! and the wand files' job itself.

use solver::calibrate::{CalibrateConfig, Calibration};
use solver::camera::Camera;
use solver::rig::Rig;
use web_sys::DedicatedWorkerGlobalScope;

use crate::worker::reply::{iteration_poster, post};
use crate::worker_protocol::{
    AgainstStream, Baseline, Calibrated, CalibrationSource, CameraFigures, Reply, TruthError,
    Verdict,
};

/// Largest wand file text the worker reads, bytes (a wand CSV of 100 000
/// frames of 16 cameras is about 80 MB; far beyond any field recording).
const MAX_WAND_FILE_BYTES: usize = 64 << 20;

/// [`crate::worker_protocol::Request::CalibrateWand`]: a calibration from
/// easyWand / DLTdv files.
pub(super) fn calibrate_wand_job(
    scope: &DedicatedWorkerGlobalScope,
    files: &[String],
    image_size: &str,
    bar_length_m: f64,
) -> Result<(), String> {
    use solver::wand_files::{self, CsvOrigin, WandFileKind};
    if !(bar_length_m > 0.0 && bar_length_m.is_finite()) {
        return Err("bar_length_m: the bar length must be a positive number of metres".into());
    }
    let (mut wand, mut background, mut profile) = (None, None, None);
    for (k, text) in files.iter().enumerate() {
        if text.len() > MAX_WAND_FILE_BYTES {
            return Err(format!(
                "file {k}: {} bytes, more than a wand file holds",
                text.len()
            ));
        }
        let slot = match wand_files::kind_of(text) {
            WandFileKind::WandPoints => &mut wand,
            WandFileKind::BackgroundPoints => &mut background,
            WandFileKind::Profile => &mut profile,
            WandFileKind::Other => {
                return Err(format!(
                    "file {k} is neither wand points (pt1_cam1_X, …), background points (cam1_X, …) nor a camera profile (camera f w h u0 v0 AR k1 k2 t1 t2 k3)"
                ));
            }
        };
        if slot.replace(text.as_str()).is_some() {
            return Err(format!("file {k}: two files of the same kind"));
        }
    }
    let wand =
        wand.ok_or("no wand points among the files (a CSV with the header pt1_cam1_X, …)")?;
    let sizes = match image_size.trim() {
        "" => Vec::new(),
        text => vec![wand_files::parse_image_size(text).map_err(|e| e.to_string())?],
    };
    let input =
        wand_files::read_wand_input(wand, background, profile, &sizes, CsvOrigin::BottomLeft)
            .map_err(|e| e.to_string())?;
    let known = input.known_interiors.is_some();
    let config = CalibrateConfig {
        bar_length_m,
        known_interiors: input.known_interiors,
        bundle: solver::bundle::BundleConfig {
            free: if known {
                solver::bundle::ParameterGroups::EXTERIOR_ONLY
            } else {
                solver::bundle::ParameterGroups::default()
            },
            ..solver::bundle::BundleConfig::default()
        },
        ..CalibrateConfig::default()
    };
    let calibration =
        solver::calibrate::calibrate(&input.observations, &config, &mut iteration_poster(scope))
            .map_err(|e| format!("wand calibration: {e}"))?;
    let mut reply = calibrated(&calibration, bar_length_m, None)?;
    reply.source = CalibrationSource::WandFiles;
    post(scope, &Reply::Calibrated(Box::new(reply)));
    Ok(())
}

/// A calibration in the first camera's frame against the stream's own
/// cameras, in what the datum does not fix: per camera the principal
/// distance (relative), per pair the distance between the centres (mm).
pub(super) fn against_stream(found: &[Camera], stream: &[Camera]) -> AgainstStream {
    let centre = |c: &Camera| c.world_from_camera.centre_in_world();
    let mut baselines = Vec::new();
    for a in 0..found.len().min(stream.len()) {
        for b in a + 1..found.len().min(stream.len()) {
            let found_m = (centre(&found[a]) - centre(&found[b])).norm();
            let stream_m = (centre(&stream[a]) - centre(&stream[b])).norm();
            baselines.push(Baseline {
                cameras: [a, b],
                found_m,
                error_mm: (found_m - stream_m) * 1e3,
            });
        }
    }
    AgainstStream {
        principal_distance_percent: found
            .iter()
            .zip(stream)
            .map(|(f, s)| {
                100.0 * (f.interior.principal_distance_px - s.interior.principal_distance_px)
                    / s.interior.principal_distance_px
            })
            .collect(),
        baselines,
    }
}

/// The [`Calibrated`] report: the report text, the rig as JSON, TOML and
/// DLT coefficients, per camera figures, the freely triangulated bar
/// lengths and the residuals for the plots, the wand score and verdict, and
/// the errors against the truth's cameras when known (`truth_errors`: per
/// camera the principal distance's relative error and the centre's
/// distance, metres). Its source is synthetic until the caller says
/// otherwise.
pub(super) fn calibrated(
    calibration: &Calibration,
    bar_length_m: f64,
    truth_errors: Option<&[(f64, f64)]>,
) -> Result<Calibrated, String> {
    let report = &calibration.report;
    let rig = Rig {
        cameras: calibration.cameras.clone(),
    };
    Ok(Calibrated {
        report: calibration.report_text(bar_length_m),
        rig_json: rig.to_json().map_err(|e| e.to_string())?,
        rig_toml: solver::rig_formats::to_anipose_toml(&rig).map_err(|e| e.to_string())?,
        // The DLT coefficients (DLTdv's layout, y up from the bottom), where
        // every camera has them.
        rig_dlt_csv: solver::wand_files::calibration_dlt_csv(
            calibration,
            solver::wand_files::CsvOrigin::BottomLeft,
        )
        .ok()
        .map(|(text, _)| text),
        report_json: solver::formats::calibration_report::CalibrationReportFile::new(calibration)
            .to_json()
            .map_err(|e| e.to_string())?,
        cameras: report
            .cameras
            .iter()
            .map(|c| CameraFigures {
                name: c.name.clone(),
                frames: c.frames,
                rms_px: c.rms_px,
                coverage: c.coverage,
                rejected: c.rejected,
            })
            .collect(),
        bar_length_mm: bar_length_m * 1e3,
        bar_mean_mm: report.bar_mean_m * 1e3,
        bar_spread_mm: report.bar_spread_m * 1e3,
        bar_spread_percent: report.bar_spread_m / bar_length_m * 100.0,
        residuals_px: report
            .bundle
            .residuals_px
            .iter()
            .flatten()
            .flat_map(|r| [r.x, r.y])
            .collect(),
        iterations: report.bundle.iterations,
        frames_used: report.frames_used,
        truth_errors: truth_errors
            .unwrap_or(&[])
            .iter()
            .map(|(relative, centre_m)| TruthError {
                principal_distance_percent: relative * 100.0,
                centre_mm: centre_m * 1e3,
            })
            .collect(),
        warnings: report.warnings.clone(),
        wand_score_percent: report.wand_score.percent(),
        free_bar_lengths_mm: report
            .wand_score
            .lengths_m
            .iter()
            .map(|l| l * 1e3)
            .collect(),
        verdict: if report.is_good() {
            Verdict::Good
        } else {
            Verdict::Doubtful
        },
        doubts: report.doubts.clone(),
        source: CalibrationSource::Synthetic,
        sets: None,
        against_stream: None,
    })
}
