//! The capture (recording) format, version 1: a directory, as the bridge
//! records it and `bodycap` and the page read it.
//!
//! ```text
//! CAPTURE/
//!   capture.json     {"format": "bodycap-capture", "version": 1,
//!                     "frame_rate_hz": 25.0,
//!                     "cameras": [{"name": "left", "width_px": 768, "height_px": 576}, …]}
//!   frames.jsonl     one line per frame set, appended as it is written:
//!                    {"sequence": 0, "capture_time_us": 0, "images": ["cam1/000000.png", …]}
//!   cam1/000000.png  8-bit grey PNG, one folder per camera (1-based, capture order)
//! ```
//!
//! `capture.json` is written first, each frame set's images before its line,
//! so a capture cut short (a crash, a full disk) keeps every frame set whose
//! line is complete; a torn last line is skipped and reported. The files
//! themselves are the bridge's to read and write; this module defines their
//! contents.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{FormatMismatch, check_format};

/// The `format` field of `capture.json`.
pub const FORMAT: &str = "bodycap-capture";
/// The version written and read.
pub const VERSION: u32 = 1;

/// One camera of a capture.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureCamera {
    /// Name ("left").
    pub name: String,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
}

impl From<&crate::camera::Camera> for CaptureCamera {
    fn from(camera: &crate::camera::Camera) -> Self {
        Self {
            name: camera.name.clone(),
            width_px: camera.width_px,
            height_px: camera.height_px,
        }
    }
}

/// `capture.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureHeader {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// Nominal frame rate, frames per second.
    pub frame_rate_hz: f64,
    /// The cameras, in capture order.
    pub cameras: Vec<CaptureCamera>,
}

/// Why `capture.json` or a line of `frames.jsonl` could not be read.
#[derive(Debug, Error, PartialEq)]
pub enum CaptureFormatError {
    /// Not JSON of the format's shape.
    #[error("not a bodycap capture header: {0}")]
    Json(String),
    /// Another format or version.
    #[error(transparent)]
    Format(#[from] FormatMismatch),
    /// A frame rate that is not a positive finite number.
    #[error("frame_rate_hz {0} is not a positive frame rate")]
    FrameRate(f64),
    /// No camera.
    #[error("the capture names no camera")]
    NoCamera,
    /// A frame set whose image count is not the camera count.
    #[error("{images} images for {cameras} cameras")]
    ImageCount {
        /// Images on the line.
        images: usize,
        /// Cameras of the capture.
        cameras: usize,
    },
    /// A line of `frames.jsonl` that is not a frame record.
    #[error("not a frame record: {0}")]
    Record(String),
}

impl CaptureHeader {
    /// The header of a new capture.
    #[must_use]
    pub fn new(frame_rate_hz: f64, cameras: Vec<CaptureCamera>) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            frame_rate_hz,
            cameras,
        }
    }

    /// Reads `capture.json`.
    ///
    /// # Errors
    /// Text that is not this format's header, another format or version, a
    /// frame rate that is not positive, or no camera.
    pub fn parse(text: &str) -> Result<Self, CaptureFormatError> {
        let header: Self =
            serde_json::from_str(text).map_err(|e| CaptureFormatError::Json(e.to_string()))?;
        check_format(header.format.clone(), header.version, FORMAT, VERSION)?;
        if !(header.frame_rate_hz > 0.0 && header.frame_rate_hz.is_finite()) {
            return Err(CaptureFormatError::FrameRate(header.frame_rate_hz));
        }
        if header.cameras.is_empty() {
            return Err(CaptureFormatError::NoCamera);
        }
        Ok(header)
    }
}

/// One line of `frames.jsonl`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameRecord {
    /// Frame set number from the source.
    pub sequence: u64,
    /// Capture time, microseconds since the capture started.
    pub capture_time_us: u64,
    /// Image paths relative to the capture directory, in camera order.
    pub images: Vec<String>,
}

impl FrameRecord {
    /// Reads one line of `frames.jsonl` of a capture of `cameras` cameras.
    ///
    /// # Errors
    /// A line that is not a record, or one with another image count.
    pub fn parse_line(line: &str, cameras: usize) -> Result<Self, CaptureFormatError> {
        let record: Self =
            serde_json::from_str(line).map_err(|e| CaptureFormatError::Record(e.to_string()))?;
        if record.images.len() != cameras {
            return Err(CaptureFormatError::ImageCount {
                images: record.images.len(),
                cameras,
            });
        }
        Ok(record)
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn a_header_round_trips_and_bad_ones_are_named() {
        let header = CaptureHeader::new(
            25.0,
            vec![CaptureCamera {
                name: "left".into(),
                width_px: 768,
                height_px: 576,
            }],
        );
        let text = serde_json::to_string(&header).unwrap_or_default();
        assert_eq!(CaptureHeader::parse(&text), Ok(header));
        let other = text.replace("bodycap-capture", "bodycap-points");
        assert!(matches!(
            CaptureHeader::parse(&other),
            Err(CaptureFormatError::Format(_))
        ));
        let still = text.replace("25.0", "0.0");
        assert_eq!(
            CaptureHeader::parse(&still),
            Err(CaptureFormatError::FrameRate(0.0))
        );
        let none =
            r#"{"format": "bodycap-capture", "version": 1, "frame_rate_hz": 25.0, "cameras": []}"#;
        assert_eq!(
            CaptureHeader::parse(none),
            Err(CaptureFormatError::NoCamera)
        );
        assert!(matches!(
            CaptureHeader::parse("{\"format\": 3}"),
            Err(CaptureFormatError::Json(_))
        ));
    }

    #[test]
    fn a_frame_line_must_name_one_image_per_camera() {
        let line = r#"{"sequence": 4, "capture_time_us": 160000, "images": ["cam1/000004.png", "cam2/000004.png"]}"#;
        let record = FrameRecord::parse_line(line, 2);
        assert_eq!(record.map(|r| r.sequence), Ok(4));
        assert_eq!(
            FrameRecord::parse_line(line, 3),
            Err(CaptureFormatError::ImageCount {
                images: 2,
                cameras: 3
            })
        );
        assert!(matches!(
            FrameRecord::parse_line("{\"sequence\": 4", 2),
            Err(CaptureFormatError::Record(_))
        ));
    }
}
