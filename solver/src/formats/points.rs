//! `points.json`: the 3-D points of a reconstruction, frame by frame, as
//! `bodycap reconstruct` and the page write them.
//!
//! ```json
//! {"format": "bodycap-points", "version": 1, "frames": [
//!   {"sequence": 0,
//!    "points": [{"position_m": [x, y, z], "sigma_m": 0.0004, "ray_rms_m": 0.0002,
//!                "targets": [3, null, 7]}],
//!    "unmatched": [[0, 5], [], [2]], "ambiguous_pairs": 0}]}
//! ```
//!
//! World frame, metres. Per point: its position, its a-posteriori σ and the
//! RMS distance of its rays (both metres), and per camera the index of its
//! target (each image's targets sorted by `y`, as `bodycap detect` lists
//! them) or `null`. Per frame, the targets in no point (`unmatched`, per
//! camera) and the two-view pairs refused because a target had several
//! candidates (`ambiguous_pairs`). `sigma_m`, `targets`, `unmatched` and
//! `ambiguous_pairs` are left out by writers that do not know them (the page
//! has no detections of its own in a synthetic run); readers take them as
//! absent.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::{FormatMismatch, check_format};

/// The format's name, as its `format` field says.
pub const FORMAT: &str = "bodycap-points";
/// The version written.
pub const VERSION: u32 = 1;

/// A `points.json`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointsFile {
    /// One entry per frame set.
    pub frames: Vec<PointsFrame>,
}

/// One frame set's points.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointsFrame {
    /// The set's sequence number.
    pub sequence: u64,
    /// Its points.
    pub points: Vec<PointRecord>,
    /// Per camera, the targets in no point.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unmatched: Vec<Vec<usize>>,
    /// Two-view pairs refused for an ambiguous target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ambiguous_pairs: Option<usize>,
}

/// One 3-D point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointRecord {
    /// Position, world frame, metres.
    pub position_m: [f64; 3],
    /// Its a-posteriori σ, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_m: Option<f64>,
    /// RMS distance of its rays from it, metres.
    pub ray_rms_m: f64,
    /// Per camera, the index of its target.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub targets: Vec<Option<usize>>,
}

impl PointRecord {
    /// A point at `position` with its rays' RMS, nothing else known.
    #[must_use]
    pub fn at(position: &Point3<f64>, ray_rms_m: f64) -> Self {
        Self {
            position_m: [position.x, position.y, position.z],
            sigma_m: None,
            ray_rms_m,
            targets: Vec::new(),
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRecord {
    format: String,
    version: u32,
    frames: Vec<PointsFrame>,
}

/// Why a `points.json` was refused.
#[derive(Debug, thiserror::Error)]
pub enum PointsError {
    /// Not JSON of this shape.
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// Another format or version.
    #[error(transparent)]
    Format(#[from] FormatMismatch),
}

impl PointsFile {
    /// The file's text (compact JSON; a non-finite number is written as
    /// `null`).
    ///
    /// # Errors
    /// Only if serialisation fails, which numbers and lists do not.
    pub fn to_json(&self) -> Result<String, PointsError> {
        #[derive(Serialize)]
        struct Borrowed<'a> {
            format: &'static str,
            version: u32,
            frames: &'a [PointsFrame],
        }
        Ok(serde_json::to_string(&Borrowed {
            format: FORMAT,
            version: VERSION,
            frames: &self.frames,
        })?)
    }

    /// Reads a file's text.
    ///
    /// # Errors
    /// Not JSON of this shape, or another format or version.
    pub fn from_json(text: &str) -> Result<Self, PointsError> {
        let file: FileRecord = serde_json::from_str(text)?;
        check_format(file.format, file.version, FORMAT, VERSION)?;
        Ok(Self {
            frames: file.frames,
        })
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn full_and_bare_files_round_trip() {
        let full = PointsFile {
            frames: vec![PointsFrame {
                sequence: 3,
                points: vec![PointRecord {
                    position_m: [0.1, -0.2, 1.5],
                    sigma_m: Some(4e-4),
                    ray_rms_m: 2e-4,
                    targets: vec![Some(3), None, Some(7)],
                }],
                unmatched: vec![vec![0, 5], vec![], vec![2]],
                ambiguous_pairs: Some(1),
            }],
        };
        let text = full.to_json().unwrap_or_else(|e| panic!("{e}"));
        assert!(text.starts_with(r#"{"format":"bodycap-points","version":1,"#));
        assert_eq!(PointsFile::from_json(&text).ok(), Some(full));
        // The page's: positions and ray RMS only.
        let bare = PointsFile {
            frames: vec![PointsFrame {
                sequence: 0,
                points: vec![PointRecord::at(&Point3::new(1.0, 2.0, 3.0), 1e-3)],
                ..PointsFrame::default()
            }],
        };
        let text = bare.to_json().unwrap_or_else(|e| panic!("{e}"));
        assert!(
            !text.contains("sigma_m") && !text.contains("unmatched"),
            "{text}"
        );
        assert_eq!(PointsFile::from_json(&text).ok(), Some(bare));
        let other = r#"{"format":"bodycap-trajectories","version":1,"frames":[]}"#;
        let error = PointsFile::from_json(other).err().map(|e| e.to_string());
        assert!(error.is_some_and(|e| e.contains("expected bodycap-points")));
    }
}
