//! Anipose / Pose2Sim TOML (see the [module documentation](super)); also
//! what FreeMoCap writes (Anipose's format), and Caliscope's camera array:
//! `[cameras.N]` tables without a `name` (`cam_N` is used), the rotation a
//! Rodrigues vector or, in older files, a 3 × 3 matrix.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Rotation3};
use serde::{Deserialize, Serialize};

use super::{OpenCvCamera, distortion_of, rig_from_opencv};
use crate::rig::{Rig, RigFileError};

#[derive(Serialize, Deserialize)]
struct AniposeCamera {
    #[serde(default)]
    name: String,
    size: [u32; 2],
    matrix: [[f64; 3]; 3],
    distortions: Vec<f64>,
    rotation: RotationField,
    translation: [f64; 3],
    #[serde(default)]
    fisheye: bool,
}

/// A rotation as a Rodrigues vector, or (Caliscope's older files) a matrix.
#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum RotationField {
    Rodrigues([f64; 3]),
    Matrix([[f64; 3]; 3]),
}

impl RotationField {
    fn rodrigues(&self, section: &str) -> Result<[f64; 3], RigFileError> {
        match self {
            Self::Rodrigues(r) => Ok(*r),
            Self::Matrix(m) => {
                let matrix = Matrix3::from_fn(|r, c| m[r][c]);
                let rotation =
                    Rotation3::from_matrix_eps(&matrix, 1e-12, 100, Rotation3::identity());
                if (rotation.matrix() - matrix).abs().max() > 1e-6 {
                    return Err(RigFileError::Other(format!(
                        "TOML: [{section}]: rotation is not a rotation matrix"
                    )));
                }
                Ok(rotation.scaled_axis().into())
            }
        }
    }
}

#[derive(Serialize)]
struct AniposeMetadata {
    adjusted: bool,
    error: f64,
}

/// Writes Anipose / Pose2Sim TOML (metres).
///
/// # Errors
/// Serialisation failure (not expected for finite cameras).
pub fn to_anipose_toml(rig: &Rig) -> Result<String, RigFileError> {
    let mut sections: BTreeMap<String, toml::Value> = BTreeMap::new();
    for (index, camera) in rig.cameras.iter().enumerate() {
        let cv = OpenCvCamera::from_camera(camera);
        let section = AniposeCamera {
            name: cv.name,
            size: cv.image_size,
            matrix: cv.camera_matrix,
            distortions: cv.dist_coeffs.to_vec(),
            rotation: RotationField::Rodrigues(cv.rvec),
            translation: cv.tvec,
            fisheye: false,
        };
        sections.insert(
            format!("cam_{index}"),
            toml::Value::try_from(section).map_err(|e| RigFileError::Other(e.to_string()))?,
        );
    }
    sections.insert(
        "metadata".into(),
        toml::Value::try_from(AniposeMetadata {
            adjusted: false,
            error: 0.0,
        })
        .map_err(|e| RigFileError::Other(e.to_string()))?,
    );
    toml::to_string(&sections).map_err(|e| RigFileError::Other(e.to_string()))
}

/// Reads Anipose / Pose2Sim TOML; translations are multiplied by
/// `metres_per_unit` (1 for Pose2Sim).
///
/// # Errors
/// Not TOML, a `[cam_N]` section of another shape, a fisheye camera, a
/// distortion vector of another length, or a camera the rig checks refuse.
pub fn from_anipose_toml(text: &str, metres_per_unit: f64) -> Result<Rig, RigFileError> {
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| RigFileError::Other(format!("TOML: {e}")))?;
    let mut sections: Vec<(u32, AniposeCamera)> = Vec::new();
    let mut section = |index: &str, key: String, value: toml::Value| {
        let index: u32 = index.parse().map_err(|_| {
            RigFileError::Other(format!("TOML: section [{key}]: not a camera number"))
        })?;
        let camera: AniposeCamera = value
            .try_into()
            .map_err(|e: toml::de::Error| RigFileError::Other(format!("TOML: [{key}]: {e}")))?;
        sections.push((index, camera));
        Ok::<_, RigFileError>(())
    };
    for (key, value) in table {
        if let Some(number) = key.strip_prefix("cam_") {
            section(number, key.clone(), value)?;
        } else if key == "cameras"
            && let toml::Value::Table(cameras) = value
        {
            // Caliscope's camera array.
            for (number, camera) in cameras {
                section(&number, format!("cameras.{number}"), camera)?;
            }
        }
    }
    if sections.is_empty() {
        return Err(RigFileError::Other(
            "TOML: no [cam_N] (Anipose) or [cameras.N] (Caliscope) section".into(),
        ));
    }
    sections.sort_by_key(|(index, _)| *index);
    let cameras = sections
        .into_iter()
        .map(|(index, camera)| {
            if camera.fisheye {
                return Err(RigFileError::Other(format!(
                    "TOML: [cam_{index}] {}: fisheye cameras are not supported",
                    camera.name
                )));
            }
            let dist_coeffs = distortion_of(
                &camera.distortions,
                &format!("TOML: [cam_{index}] {}", camera.name),
            )?;
            Ok(OpenCvCamera {
                // Caliscope names no camera: its section's name serves.
                name: if camera.name.is_empty() {
                    format!("cam_{index}")
                } else {
                    camera.name
                },
                image_size: camera.size,
                camera_matrix: camera.matrix,
                dist_coeffs,
                rvec: camera.rotation.rodrigues(&format!("cam_{index}"))?,
                tvec: camera.translation.map(|t| t * metres_per_unit),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    rig_from_opencv(&cameras)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    /// Caliscope's camera array: nested tables, no names, extra keys, one
    /// rotation as a Rodrigues vector and one as a matrix.
    const CALISCOPE: &str = r"
[cameras.1]
cam_id = 1
size = [1280, 720]
rotation_count = 0
error = 0.4
matrix = [[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]]
distortions = [-0.1, 0.02, 0.0, 0.0, 0.0]
translation = [0.0, 0.0, 3.0]
rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
exposure = -6
grid_count = 30
fisheye = false

[cameras.0]
cam_id = 0
size = [1280, 720]
matrix = [[910.0, 0.0, 641.0], [0.0, 911.0, 359.0], [0.0, 0.0, 1.0]]
distortions = [-0.1, 0.02, 0.0, 0.0, 0.0]
translation = [0.0, 0.0, 3.0]
rotation = [0.0, 0.3, 0.0]
";

    #[test]
    fn a_caliscope_camera_array_reads_in_camera_order() {
        let rig = from_anipose_toml(CALISCOPE, 1.0).unwrap();
        let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["cam_0", "cam_1"]);
        let straight = &rig.cameras[1];
        let origin = straight.project(&nalgebra::Point3::origin()).unwrap();
        assert!((origin - nalgebra::Point2::new(640.0, 360.0)).norm() < 1e-9);
        let skewed = CALISCOPE.replace(
            "[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
            "[0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]",
        );
        let error = from_anipose_toml(&skewed, 1.0).unwrap_err().to_string();
        assert!(
            error.contains("cam_1") && error.contains("rotation"),
            "{error}"
        );
        assert!(
            from_anipose_toml("[metadata]\nerror = 0\n", 1.0)
                .unwrap_err()
                .to_string()
                .contains("Caliscope")
        );
    }
}
