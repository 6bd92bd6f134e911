//! Calibration files by extension: `.toml` is Anipose / Pose2Sim,
//! `.opencv.json` OpenCV-style JSON, any other `.json` this project's
//! [`solver::rig`] file (an OpenCV-style JSON is recognised by its `format`
//! whatever its name).

use std::path::Path;

use anyhow::Context as _;
use solver::rig::Rig;
use solver::rig_formats::{from_anipose_toml, from_opencv_json, to_anipose_toml, to_opencv_json};

/// The formats this module reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CalibFormat {
    /// [`solver::rig`] JSON.
    Bodycap,
    /// Anipose / Pose2Sim TOML.
    AniposeToml,
    /// OpenCV-style JSON.
    OpenCvJson,
}

impl CalibFormat {
    /// The format a file name implies.
    #[must_use]
    pub fn of_path(path: &Path) -> Self {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let extension = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        if extension.as_deref() == Some("toml") {
            Self::AniposeToml
        } else if name.ends_with(".opencv.json") {
            Self::OpenCvJson
        } else {
            Self::Bodycap
        }
    }
}

/// Reads a calibration in any supported format; TOML translations are in
/// metres (Pose2Sim).
///
/// # Errors
/// The file cannot be read or is not a calibration, with the path named.
pub fn read_rig(path: &Path) -> anyhow::Result<Rig> {
    read_rig_scaled(path, 1.0)
}

/// [`read_rig`] with TOML translations multiplied by `metres_per_unit`.
///
/// # Errors
/// As [`read_rig`].
pub fn read_rig_scaled(path: &Path, metres_per_unit: f64) -> anyhow::Result<Rig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let rig = match CalibFormat::of_path(path) {
        CalibFormat::AniposeToml => from_anipose_toml(&text, metres_per_unit),
        CalibFormat::OpenCvJson => from_opencv_json(&text),
        CalibFormat::Bodycap if text.contains(solver::rig_formats::OPENCV_FORMAT) => {
            from_opencv_json(&text)
        }
        CalibFormat::Bodycap => Rig::from_json(&text),
    };
    rig.with_context(|| path.display().to_string())
}

/// Writes a calibration in the format its name implies.
///
/// # Errors
/// The file cannot be written.
pub fn write_rig(path: &Path, rig: &Rig) -> anyhow::Result<()> {
    if rig.cameras.is_empty() {
        anyhow::bail!(
            "{}: a calibration without cameras is not written",
            path.display()
        );
    }
    let text = match CalibFormat::of_path(path) {
        CalibFormat::AniposeToml => to_anipose_toml(rig)?,
        CalibFormat::OpenCvJson => to_opencv_json(rig)?,
        CalibFormat::Bodycap => rig.to_json()?,
    };
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}
