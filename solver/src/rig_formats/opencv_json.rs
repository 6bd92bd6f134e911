//! OpenCV-style JSON (see the [module documentation](super)).

use serde::{Deserialize, Serialize};

use super::{OpenCvCamera, distortion_of, rig_from_opencv};
use crate::rig::{Rig, RigFileError};

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OpenCvFile {
    format: String,
    cameras: Vec<OpenCvCameraFile>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OpenCvCameraFile {
    name: String,
    image_size: [u32; 2],
    camera_matrix: [[f64; 3]; 3],
    dist_coeffs: Vec<f64>,
    rvec: [f64; 3],
    tvec: [f64; 3],
}

/// The `format` of OpenCV-style JSON.
pub const OPENCV_FORMAT: &str = "opencv-cameras";

/// Writes OpenCV-style JSON.
///
/// # Errors
/// Serialisation failure.
pub fn to_opencv_json(rig: &Rig) -> Result<String, RigFileError> {
    let file = OpenCvFile {
        format: OPENCV_FORMAT.into(),
        cameras: rig
            .cameras
            .iter()
            .map(|camera| {
                let cv = OpenCvCamera::from_camera(camera);
                OpenCvCameraFile {
                    name: cv.name,
                    image_size: cv.image_size,
                    camera_matrix: cv.camera_matrix,
                    dist_coeffs: cv.dist_coeffs.to_vec(),
                    rvec: cv.rvec,
                    tvec: cv.tvec,
                }
            })
            .collect(),
    };
    Ok(serde_json::to_string_pretty(&file)?)
}

/// Reads OpenCV-style JSON (4, 5 coefficients; more are refused).
///
/// # Errors
/// Another shape or format, or a camera the rig checks refuse.
pub fn from_opencv_json(text: &str) -> Result<Rig, RigFileError> {
    let file: OpenCvFile = serde_json::from_str(text)?;
    if file.format != OPENCV_FORMAT {
        return Err(RigFileError::Other(format!(
            "format is {:?}, expected {OPENCV_FORMAT:?}",
            file.format
        )));
    }
    let cameras = file
        .cameras
        .into_iter()
        .map(|c| {
            let dist_coeffs = distortion_of(&c.dist_coeffs, &format!("camera {}", c.name))?;
            Ok(OpenCvCamera {
                name: c.name,
                image_size: c.image_size,
                camera_matrix: c.camera_matrix,
                dist_coeffs,
                rvec: c.rvec,
                tvec: c.tvec,
            })
        })
        .collect::<Result<Vec<_>, RigFileError>>()?;
    rig_from_opencv(&cameras)
}
