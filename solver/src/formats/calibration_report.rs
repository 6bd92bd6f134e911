//! `report.json` of a calibration: what `bodycap calibrate --report` and
//! the page write beside the calibration, for a person or a script to judge
//! it by.
//!
//! ```json
//! {"format": "bodycap-calibration-report", "version": 1,
//!  "initialisation": "relative orientation of left and right from …",
//!  "frames_used": 480, "frames_skipped": 20, "iterations": 6,
//!  "termination": "Converged", "sigma0": 1.01,
//!  "bar_mean_m": 0.5, "bar_spread_m": 0.0003,
//!  "cameras": [{"name": "left", "frames": 470, "rms_px": 0.07,
//!               "coverage": 0.62, "rejected": 2,
//!               "sigmas": {"rx": 1e-4, "c": 0.3, …}}],
//!  "rejected_observations": [17], "dropped_bars": [], "warnings": []}
//! ```
//!
//! `termination` is the bundle adjustment's ([`crate::lsq::Termination`],
//! by its variant's name); `sigmas` hold the standard deviation of every
//! free camera parameter by its name ([`crate::bundle::CAMERA_PARAMETER_NAMES`]:
//! radians, metres, pixels, dimensionless), the held ones left out.
//! `rejected_observations` index the adjustment's image observations,
//! `dropped_bars` its wand positions.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{FormatMismatch, check_format};
use crate::bundle::CAMERA_PARAMETER_NAMES;
use crate::calibrate::Calibration;

/// The format's name, as its `format` field says.
pub const FORMAT: &str = "bodycap-calibration-report";
/// The version written and read.
pub const VERSION: u32 = 1;

/// The report (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReportFile {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// How the initial approximations were found, in words.
    pub initialisation: String,
    /// Wand frames the adjustment used.
    pub frames_used: usize,
    /// Wand frames left out (too few views, unusable).
    pub frames_skipped: usize,
    /// Iterations of the adjustment, over all its rounds.
    pub iterations: usize,
    /// How the adjustment ended.
    pub termination: String,
    /// A-posteriori σ of unit weight.
    pub sigma0: f64,
    /// Mean freely triangulated wand length, metres.
    pub bar_mean_m: f64,
    /// Its spread, metres.
    pub bar_spread_m: f64,
    /// Per camera.
    pub cameras: Vec<CameraReportFile>,
    /// Image observations the adjustment rejected.
    pub rejected_observations: Vec<usize>,
    /// Wand positions it dropped.
    pub dropped_bars: Vec<usize>,
    /// What to doubt, and what to re-record.
    pub warnings: Vec<String>,
}

/// One camera of a [`CalibrationReportFile`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraReportFile {
    /// Its name.
    pub name: String,
    /// Frames it saw the wand in.
    pub frames: usize,
    /// RMS of its image residuals per coordinate, pixels.
    pub rms_px: f64,
    /// Share of its image the wand covered.
    pub coverage: f64,
    /// Its rejected observations.
    pub rejected: usize,
    /// Standard deviations by parameter name (held ones left out).
    pub sigmas: BTreeMap<String, f64>,
}

impl CalibrationReportFile {
    /// The report of `calibration`.
    #[must_use]
    pub fn new(calibration: &Calibration) -> Self {
        let report = &calibration.report;
        Self {
            format: FORMAT.into(),
            version: VERSION,
            initialisation: report.initialisation.clone(),
            frames_used: report.frames_used,
            frames_skipped: report.frames_skipped,
            iterations: report.bundle.iterations,
            termination: format!("{:?}", report.bundle.termination),
            sigma0: report.bundle.sigma0,
            bar_mean_m: report.bar_mean_m,
            bar_spread_m: report.bar_spread_m,
            cameras: report
                .cameras
                .iter()
                .zip(&report.bundle.cameras)
                .map(|(quality, bundle)| CameraReportFile {
                    name: quality.name.clone(),
                    frames: quality.frames,
                    rms_px: quality.rms_px,
                    coverage: quality.coverage,
                    rejected: quality.rejected,
                    sigmas: CAMERA_PARAMETER_NAMES
                        .iter()
                        .zip(&bundle.sigmas)
                        .filter_map(|(name, sigma)| Some(((*name).to_owned(), (*sigma)?)))
                        .collect(),
                })
                .collect(),
            rejected_observations: report.bundle.rejected_observations.clone(),
            dropped_bars: report.bundle.dropped_bars.clone(),
            warnings: report.warnings.clone(),
        }
    }

    /// The report as pretty-printed JSON (a non-finite number as `null`).
    ///
    /// # Errors
    /// None in practice: every key is a string.
    pub fn to_json(&self) -> serde_json::Result<String> {
        serde_json::to_string_pretty(self)
    }

    /// Reads a report.
    ///
    /// # Errors
    /// Text that is not a report of this format and version (the message
    /// names the field or the format found).
    pub fn parse(text: &str) -> Result<Self, ReportFormatError> {
        let report: Self =
            serde_json::from_str(text).map_err(|e| ReportFormatError::Json(e.to_string()))?;
        check_format(report.format.clone(), report.version, FORMAT, VERSION)?;
        Ok(report)
    }
}

/// Why a calibration report could not be read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReportFormatError {
    /// Not JSON of the report's shape.
    #[error("not a calibration report: {0}")]
    Json(String),
    /// Another format or version.
    #[error(transparent)]
    Format(#[from] FormatMismatch),
}
