//! File formats that the command line, the bridge and the page share, each
//! defined once with its documentation: the writer and the reader of a
//! format live side by side, so that what one side writes the other reads.
//!
//! | module | file |
//! |---|---|
//! | [`calibration_report`] | `report.json` of a calibration: per camera residuals, coverage and precision, the warnings (`bodycap calibrate --report`, the page) |
//! | [`capture`] | a capture directory's `capture.json` and `frames.jsonl` (the bridge's recordings; `bodycap`, the page) |
//! | [`keypoints`] | other tools' 2-D keypoints of people (OpenPose, Pose2Sim, MMPose/RTMPose, DeepLabCut, MediaPipe) read into one type, and where their landmarks sit on the body model (fitted by [`crate::fit::keypoints`]) |
//! | [`points`] | `points.json`: the 3-D points of every frame set, with their precision and targets (`bodycap reconstruct`, the page) |
//! | [`trajectories`] | `trajectories.json`: anonymous 3-D trajectories (`bodycap reconstruct`, the page; read by `bodycap fit`) |
//!
//! Formats of other tools live with their subject: [`crate::trc`],
//! [`crate::c3d`], [`crate::bvh`], [`crate::rig_formats`],
//! [`crate::wand_files`].

pub mod calibration_report;
pub mod capture;
pub mod keypoints;
pub mod points;
pub mod trajectories;

/// A file whose `format` and `version` fields are not the ones expected.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("format {found:?} version {version}, expected {expected} version {expected_version}")]
pub struct FormatMismatch {
    /// Its `format`.
    pub found: String,
    /// Its `version`.
    pub version: u32,
    /// The format expected.
    pub expected: &'static str,
    /// The version expected.
    pub expected_version: u32,
}

/// `Ok` when `found` and `version` are `expected` and `expected_version`.
pub(crate) fn check_format(
    found: String,
    version: u32,
    expected: &'static str,
    expected_version: u32,
) -> Result<(), FormatMismatch> {
    if found == expected && version == expected_version {
        Ok(())
    } else {
        Err(FormatMismatch {
            found,
            version,
            expected,
            expected_version,
        })
    }
}
