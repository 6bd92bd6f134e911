//! `trajectories.json`: the anonymous 3-D trajectories of a reconstruction,
//! as `bodycap reconstruct` and the page write them and `bodycap fit` reads
//! them (naming them with a marker set, [`crate::fit::labelling`]).
//!
//! ```json
//! {"format": "bodycap-trajectories", "version": 1,
//!  "frame_rate_hz": 25.0, "frames": 120,
//!  "trajectories": [{"start_frame": 0, "points_m": [[x, y, z], null, …]}]}
//! ```
//!
//! World frame, metres. `points_m` holds one entry per frame from
//! `start_frame`; `null` is a frame where the trajectory was not seen (a
//! non-finite point reads as one too). A trajectory may not run past
//! `frames`, and `frames` is at most [`MAX_TRAJECTORY_FRAMES`]: the frame
//! count sizes the reader's marker table before any trajectory reaches that
//! far.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::{FormatMismatch, check_format};
use thiserror::Error;

use crate::fit::labelling::Trajectory;

/// The format's name, as its `format` field says.
pub const FORMAT: &str = "bodycap-trajectories";
/// The version written and read.
pub const VERSION: u32 = 1;
/// The most frames a file may state (over 11 hours at 25 frames/s).
pub const MAX_TRAJECTORY_FRAMES: usize = 1_000_000;

/// A `trajectories.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoriesFile {
    /// Frame rate of the capture, frames per second.
    pub frame_rate_hz: f64,
    /// Frames of the capture.
    pub frames: usize,
    /// The trajectories.
    pub trajectories: Vec<Trajectory>,
}

/// Why a `trajectories.json` was refused.
#[derive(Debug, Error)]
pub enum TrajectoriesError {
    /// Not JSON of this shape.
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// Another format or version.
    #[error(transparent)]
    Format(#[from] FormatMismatch),
    /// A frame rate that is not a positive number.
    #[error("frame_rate_hz {0} is not a rate")]
    Rate(f64),
    /// More frames than [`MAX_TRAJECTORY_FRAMES`].
    #[error("{0} frames, more than the {MAX_TRAJECTORY_FRAMES} a trajectories file may hold")]
    TooManyFrames(usize),
    /// A trajectory reaching past the frame count.
    #[error(
        "trajectory {index} runs from frame {start_frame} for {length} frames, past the file's {frames} frames"
    )]
    PastTheEnd {
        /// Its index.
        index: usize,
        /// Its first frame.
        start_frame: usize,
        /// Its length, frames.
        length: usize,
        /// The file's frames.
        frames: usize,
    },
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRecord {
    format: String,
    version: u32,
    frame_rate_hz: f64,
    frames: usize,
    trajectories: Vec<TrajectoryRecord>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrajectoryRecord {
    start_frame: usize,
    points_m: Vec<Option<[f64; 3]>>,
}

impl TrajectoriesFile {
    /// The file's text (compact JSON).
    ///
    /// # Errors
    /// Only if serialisation fails (it does not for finite values; a
    /// non-finite point is written as `null`).
    pub fn to_json(&self) -> Result<String, TrajectoriesError> {
        let record = FileRecord {
            format: FORMAT.to_owned(),
            version: VERSION,
            frame_rate_hz: self.frame_rate_hz,
            frames: self.frames,
            trajectories: self
                .trajectories
                .iter()
                .map(|t| TrajectoryRecord {
                    start_frame: t.start_frame,
                    points_m: t
                        .points
                        .iter()
                        .map(|p| {
                            p.filter(|p| p.coords.iter().all(|v| v.is_finite()))
                                .map(|p| [p.x, p.y, p.z])
                        })
                        .collect(),
                })
                .collect(),
        };
        Ok(serde_json::to_string(&record)?)
    }

    /// Reads a file's text.
    ///
    /// # Errors
    /// Not that format or version, a rate that is not positive, more frames
    /// than [`MAX_TRAJECTORY_FRAMES`], or a trajectory reaching past the
    /// frame count.
    pub fn from_json(text: &str) -> Result<Self, TrajectoriesError> {
        let file: FileRecord = serde_json::from_str(text)?;
        check_format(file.format, file.version, FORMAT, VERSION)?;
        if !(file.frame_rate_hz > 0.0 && file.frame_rate_hz.is_finite()) {
            return Err(TrajectoriesError::Rate(file.frame_rate_hz));
        }
        if file.frames > MAX_TRAJECTORY_FRAMES {
            return Err(TrajectoriesError::TooManyFrames(file.frames));
        }
        for (index, trajectory) in file.trajectories.iter().enumerate() {
            let end = trajectory
                .start_frame
                .checked_add(trajectory.points_m.len());
            if end.is_none_or(|end| end > file.frames) {
                return Err(TrajectoriesError::PastTheEnd {
                    index,
                    start_frame: trajectory.start_frame,
                    length: trajectory.points_m.len(),
                    frames: file.frames,
                });
            }
        }
        let trajectories = file
            .trajectories
            .into_iter()
            .map(|t| Trajectory {
                start_frame: t.start_frame,
                points: t
                    .points_m
                    .into_iter()
                    .map(|p| {
                        p.filter(|p| p.iter().all(|v| v.is_finite()))
                            .map(Point3::from)
                    })
                    .collect(),
            })
            .collect();
        Ok(Self {
            frame_rate_hz: file.frame_rate_hz,
            frames: file.frames,
            trajectories,
        })
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn a_file_round_trips_and_gaps_stay_gaps() {
        let file = TrajectoriesFile {
            frame_rate_hz: 25.0,
            frames: 4,
            trajectories: vec![
                Trajectory {
                    start_frame: 1,
                    points: vec![
                        Some(Point3::new(0.1, 0.2, 0.3)),
                        None,
                        Some(Point3::new(f64::NAN, 0.0, 0.0)),
                    ],
                },
                Trajectory {
                    start_frame: 0,
                    points: vec![Some(Point3::new(-1.0, 2.5, 0.0))],
                },
            ],
        };
        let text = file.to_json().unwrap_or_else(|e| panic!("{e}"));
        assert!(text.starts_with(r#"{"format":"bodycap-trajectories","version":1,"#));
        let read = TrajectoriesFile::from_json(&text).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(read.frames, 4);
        assert_eq!(
            read.trajectories[0].points[0],
            Some(Point3::new(0.1, 0.2, 0.3))
        );
        // The NaN point was written as null: a gap.
        assert_eq!(read.trajectories[0].points[1..], [None, None]);
        assert_eq!(read.trajectories[1], file.trajectories[1]);
    }

    #[test]
    fn bad_files_name_what_is_wrong() {
        let file = |format: &str, rate: &str, frames: &str, start: usize| {
            format!(
                r#"{{"format":"{format}","version":1,"frame_rate_hz":{rate},"frames":{frames},"trajectories":[{{"start_frame":{start},"points_m":[[0,0,0],null]}}]}}"#
            )
        };
        let error = |text: String| {
            TrajectoriesFile::from_json(&text)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(
            error(file("bodycap-points", "25", "10", 0)).contains("expected bodycap-trajectories")
        );
        assert!(error(file(FORMAT, "0", "10", 0)).contains("not a rate"));
        assert!(error(file(FORMAT, "25", "1000001", 0)).contains("more than the 1000000"));
        assert!(error(file(FORMAT, "25", "10", 9)).contains("trajectory 0 runs from frame 9"));
        assert!(error(file(FORMAT, "25", "10", usize::MAX)).contains("past the file's 10 frames"));
        assert!(error("{".into()).contains("EOF"));
        assert!(TrajectoriesFile::from_json(&file(FORMAT, "25", "10", 8)).is_ok());
    }
}
