//! Calibration files by name: `.toml` is Anipose / Pose2Sim (and FreeMoCap,
//! Caliscope), `.opencv.json` OpenCV-style JSON, `.qca.txt` Qualisys,
//! `.xcp` Vicon, `intri.yml` / `extri.yml` EasyMocap (either names the
//! pair, read from the same folder), any other `.json` this project's
//! [`solver::rig`] file (an OpenCV-style JSON is recognised by its `format`
//! whatever its name). The other systems' files are read, not written.

use std::path::Path;

use anyhow::Context as _;
use solver::rig::Rig;
use solver::rig_formats::{
    from_anipose_toml, from_easymocap_yml, from_opencv_json, from_qualisys_qca, from_vicon_xcp,
    to_anipose_toml, to_opencv_json,
};

/// The formats this module reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CalibFormat {
    /// [`solver::rig`] JSON.
    Bodycap,
    /// Anipose / Pose2Sim TOML.
    AniposeToml,
    /// OpenCV-style JSON.
    OpenCvJson,
    /// Qualisys `.qca.txt`.
    Qualisys,
    /// Vicon `.xcp`.
    Vicon,
    /// EasyMocap `intri.yml` + `extri.yml`.
    EasyMocap,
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
        } else if name.ends_with(".qca.txt") || extension.as_deref() == Some("qca") {
            Self::Qualisys
        } else if extension.as_deref() == Some("xcp") {
            Self::Vicon
        } else if matches!(extension.as_deref(), Some("yml" | "yaml")) {
            Self::EasyMocap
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
    let read = |path: &Path| {
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
    };
    let rig = match CalibFormat::of_path(path) {
        CalibFormat::EasyMocap => {
            let folder = path.parent().unwrap_or_else(|| Path::new("."));
            let (intri, extri) = (folder.join("intri.yml"), folder.join("extri.yml"));
            return from_easymocap_yml(&read(&intri)?, &read(&extri)?).with_context(|| {
                format!("{} and {} (EasyMocap)", intri.display(), extri.display())
            });
        }
        CalibFormat::AniposeToml => from_anipose_toml(&read(path)?, metres_per_unit),
        CalibFormat::Qualisys => from_qualisys_qca(&read(path)?),
        CalibFormat::Vicon => from_vicon_xcp(&read(path)?, None),
        CalibFormat::OpenCvJson => from_opencv_json(&read(path)?),
        CalibFormat::Bodycap => {
            let text = read(path)?;
            if text.contains(solver::rig_formats::OPENCV_FORMAT) {
                from_opencv_json(&text)
            } else {
                Rig::from_json(&text)
            }
        }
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
        CalibFormat::Qualisys | CalibFormat::Vicon | CalibFormat::EasyMocap => anyhow::bail!(
            "{}: Qualisys, Vicon and EasyMocap calibrations are read, not written; write .json, .toml or .opencv.json",
            path.display()
        ),
    };
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}
