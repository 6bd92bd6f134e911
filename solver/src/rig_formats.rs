//! Calibration files of other tools: Anipose / Pose2Sim TOML and
//! OpenCV-style JSON camera matrices.
//!
//! Both describe a camera as OpenCV does: `x_cam = R X_world + t` with `R`
//! the Rodrigues vector `rvec` (world → camera), `t` = `tvec` in metres, the
//! camera matrix `K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]` and distortion
//! coefficients `(k1, k2, p1, p2, k3)` on normalised coordinates, pixel
//! `(0, 0)` at the centre of the top-left pixel. The mapping to this crate's
//! model ([`crate::camera`]): `c = fy`, `u₀ = cx`, `v₀ = cy`, affinity
//! `b₁ = fx / fy − 1`, shear `b₂ = s / fy`; the distortion coefficients are the
//! same numbers; `world_from_camera = (Rᵀ, −Rᵀ t)`.
//!
//! ## Anipose / Pose2Sim TOML
//!
//! ```toml
//! [cam_0]
//! name = "left"
//! size = [768, 576]
//! matrix = [[800.0, 0.0, 383.5], [0.0, 800.0, 287.5], [0.0, 0.0, 1.0]]
//! distortions = [0.0, 0.0, 0.0, 0.0, 0.0]
//! rotation = [1.2, -0.1, 0.1]
//! translation = [0.5, 0.3, 3.7]
//! fisheye = false
//!
//! [metadata]
//! adjusted = false
//! error = 0.0
//! ```
//!
//! Sections `[cam_N]` in any order (sorted by `N`); four distortion
//! coefficients (Pose2Sim) are `k3 = 0`; translations are read as metres
//! (Pose2Sim's unit; Anipose writes its board's unit — scale such files with
//! `metres_per_unit`). Fisheye cameras are refused: this model has none.
//!
//! ## OpenCV-style JSON
//!
//! ```json
//! {"format": "opencv-cameras", "cameras": [{"name": "left",
//!   "image_size": [768, 576], "camera_matrix": [[…], […], […]],
//!   "dist_coeffs": [k1, k2, p1, p2, k3], "rvec": [...], "tvec": [...]}]}
//! ```

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Distortion, Interior, WorldFromCamera};
use crate::rig::{Rig, RigFileError};

/// One camera as OpenCV describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenCvCamera {
    /// Name.
    pub name: String,
    /// Width, height, pixels.
    pub image_size: [u32; 2],
    /// `K`.
    pub camera_matrix: [[f64; 3]; 3],
    /// `(k1, k2, p1, p2, k3)`.
    pub dist_coeffs: [f64; 5],
    /// Rodrigues vector of `R` (world → camera).
    pub rvec: [f64; 3],
    /// `t` (world → camera), metres.
    pub tvec: [f64; 3],
}

impl OpenCvCamera {
    /// The OpenCV description of `camera`.
    #[must_use]
    pub fn from_camera(camera: &Camera) -> Self {
        let interior = &camera.interior;
        let c = interior.principal_distance_px;
        let d = &interior.distortion;
        let camera_from_world = camera.world_from_camera.0.inverse();
        let rvec = camera_from_world.rotation.scaled_axis();
        let tvec = camera_from_world.translation.vector;
        Self {
            name: camera.name.clone(),
            image_size: [camera.width_px, camera.height_px],
            camera_matrix: [
                [
                    c * (1.0 + interior.affinity),
                    c * interior.shear,
                    interior.principal_point_px.x,
                ],
                [0.0, c, interior.principal_point_px.y],
                [0.0, 0.0, 1.0],
            ],
            dist_coeffs: [d.k1, d.k2, d.p1, d.p2, d.k3],
            rvec: rvec.into(),
            tvec: tvec.into(),
        }
    }

    /// This crate's camera, checked as a calibration file's camera is.
    ///
    /// # Errors
    /// Non-finite values, a matrix that is not a camera matrix, a
    /// non-positive focal length or an empty image.
    pub fn to_camera(&self, index: usize) -> Result<Camera, RigFileError> {
        let invalid = |field: &'static str, reason: String| RigFileError::Invalid {
            camera: if self.name.is_empty() {
                format!("#{index}")
            } else {
                self.name.clone()
            },
            field,
            reason,
        };
        let k = Matrix3::from_fn(|r, c| self.camera_matrix[r][c]);
        if k.iter().any(|v| !v.is_finite()) {
            return Err(invalid(
                "camera_matrix",
                "holds a value that is not finite".into(),
            ));
        }
        let bottom_ok = k[(1, 0)].abs() < 1e-9
            && k[(2, 0)].abs() < 1e-9
            && k[(2, 1)].abs() < 1e-9
            && (k[(2, 2)] - 1.0).abs() < 1e-9;
        if !bottom_ok {
            return Err(invalid(
                "camera_matrix",
                "is not upper triangular with K[2][2] = 1".into(),
            ));
        }
        let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
        if !(fx > 0.0 && fy > 0.0) {
            return Err(invalid(
                "camera_matrix",
                format!("focal lengths {fx}, {fy} are not positive"),
            ));
        }
        if self
            .dist_coeffs
            .iter()
            .chain(&self.rvec)
            .chain(&self.tvec)
            .any(|v| !v.is_finite())
        {
            return Err(invalid(
                "dist_coeffs/rvec/tvec",
                "hold a value that is not finite".into(),
            ));
        }
        let [k1, k2, p1, p2, k3] = self.dist_coeffs;
        let camera_from_world = Isometry3::from_parts(
            Translation3::from(Vector3::from(self.tvec)),
            UnitQuaternion::from_scaled_axis(Vector3::from(self.rvec)),
        );
        let camera = Camera {
            name: self.name.clone(),
            width_px: self.image_size[0],
            height_px: self.image_size[1],
            interior: Interior {
                principal_distance_px: fy,
                principal_point_px: Point2::new(k[(0, 2)], k[(1, 2)]),
                distortion: Distortion { k1, k2, k3, p1, p2 },
                affinity: fx / fy - 1.0,
                shear: k[(0, 1)] / fy,
            },
            world_from_camera: WorldFromCamera(camera_from_world.inverse()),
        };
        // The rig file's checks (names, sizes, ranges).
        let checked = Rig::from_json(
            &Rig {
                cameras: vec![camera],
            }
            .to_json()?,
        )?;
        checked
            .cameras
            .into_iter()
            .next()
            .ok_or_else(|| invalid("camera", "lost in checking".into()))
    }
}

/// Cameras from OpenCV descriptions, with unique names.
fn rig_from_opencv(cameras: &[OpenCvCamera]) -> Result<Rig, RigFileError> {
    let cameras = cameras
        .iter()
        .enumerate()
        .map(|(k, c)| c.to_camera(k))
        .collect::<Result<Vec<_>, _>>()?;
    // The whole rig through the JSON checks once more (repeated names).
    Rig::from_json(&Rig { cameras }.to_json()?)
}

#[derive(Serialize, Deserialize)]
struct AniposeCamera {
    name: String,
    size: [u32; 2],
    matrix: [[f64; 3]; 3],
    distortions: Vec<f64>,
    rotation: [f64; 3],
    translation: [f64; 3],
    #[serde(default)]
    fisheye: bool,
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
            rotation: cv.rvec,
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
    for (key, value) in table {
        let Some(number) = key.strip_prefix("cam_") else {
            continue;
        };
        let index: u32 = number
            .parse()
            .map_err(|_| RigFileError::Other(format!("TOML: section [{key}]: not cam_<number>")))?;
        let camera: AniposeCamera = value
            .try_into()
            .map_err(|e: toml::de::Error| RigFileError::Other(format!("TOML: [{key}]: {e}")))?;
        sections.push((index, camera));
    }
    if sections.is_empty() {
        return Err(RigFileError::Other("TOML: no [cam_N] section".into()));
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
            let dist_coeffs = match camera.distortions.as_slice() {
                &[k1, k2, p1, p2] => [k1, k2, p1, p2, 0.0],
                &[k1, k2, p1, p2, k3] => [k1, k2, p1, p2, k3],
                other => {
                    return Err(RigFileError::Other(format!(
                        "TOML: [cam_{index}] {}: {} distortion coefficients; expected 4 or 5 (k1, k2, p1, p2[, k3])",
                        camera.name,
                        other.len()
                    )));
                }
            };
            Ok(OpenCvCamera {
                name: camera.name,
                image_size: camera.size,
                camera_matrix: camera.matrix,
                dist_coeffs,
                rvec: camera.rotation,
                tvec: camera.translation.map(|t| t * metres_per_unit),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    rig_from_opencv(&cameras)
}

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
            let dist_coeffs = match c.dist_coeffs.as_slice() {
                &[k1, k2, p1, p2] => [k1, k2, p1, p2, 0.0],
                &[k1, k2, p1, p2, k3] => [k1, k2, p1, p2, k3],
                other => {
                    return Err(RigFileError::Other(format!(
                        "camera {}: {} distortion coefficients; this model takes 4 or 5",
                        c.name,
                        other.len()
                    )));
                }
            };
            Ok(OpenCvCamera {
                name: c.name,
                image_size: c.image_size,
                camera_matrix: c.camera_matrix,
                dist_coeffs,
                rvec: c.rvec,
                tvec: c.tvec,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    rig_from_opencv(&cameras)
}

/// `R` of a Rodrigues vector (for tests and callers holding matrices).
#[must_use]
pub fn rotation_of_rodrigues(rvec: &[f64; 3]) -> Rotation3<f64> {
    Rotation3::from_scaled_axis(Vector3::from(*rvec))
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::synth::{SynthConfig, SyntheticScene};

    fn rig() -> Rig {
        let distortion = Distortion {
            k1: -0.12,
            k2: 0.03,
            k3: 0.001,
            p1: 1e-4,
            p2: -2e-4,
        };
        crate::rig::synthetic_rig_with(distortion, 2)
    }

    fn assert_same_projections(a: &Rig, b: &Rig) {
        let points = SyntheticScene::new(SynthConfig::default()).bar_at(17);
        for (x, y) in a.cameras.iter().zip(&b.cameras) {
            assert_eq!(x.name, y.name);
            for p in &points {
                let (u, v) = (x.project(p).expect("front"), y.project(p).expect("front"));
                assert!((u - v).norm() < 1e-9, "{}: {u} vs {v}", x.name);
            }
        }
    }

    #[test]
    fn anipose_toml_round_trips() {
        let rig = rig();
        let text = to_anipose_toml(&rig).expect("writes");
        assert!(text.contains("[cam_0]") && text.contains("fisheye = false"));
        let back = from_anipose_toml(&text, 1.0).expect("reads");
        assert_same_projections(&rig, &back);
        // Millimetres scale to metres.
        let millimetres = to_anipose_toml(&Rig {
            cameras: rig
                .cameras
                .iter()
                .map(|c| {
                    let mut c = c.clone();
                    c.world_from_camera.0.translation.vector *= 1000.0;
                    c
                })
                .collect(),
        })
        .expect("writes");
        assert_same_projections(&rig, &from_anipose_toml(&millimetres, 1e-3).expect("reads"));
    }

    #[test]
    fn opencv_json_round_trips_and_names_its_errors() {
        let rig = rig();
        let text = to_opencv_json(&rig).expect("writes");
        assert_same_projections(&rig, &from_opencv_json(&text).expect("reads"));
        let fisheye =
            to_anipose_toml(&rig)
                .expect("writes")
                .replacen("fisheye = false", "fisheye = true", 1);
        assert!(
            from_anipose_toml(&fisheye, 1.0)
                .expect_err("fisheye")
                .to_string()
                .contains("fisheye")
        );
        let bad = text.replacen("\"dist_coeffs\": [", "\"dist_coeffs\": [0.0, 0.0, 0.0, ", 1);
        assert!(
            from_opencv_json(&bad)
                .expect_err("8 coefficients")
                .to_string()
                .contains("distortion")
        );
        let nan = to_anipose_toml(&rig).expect("writes").replacen(
            "translation = [",
            "translation = [nan, ",
            1,
        );
        assert!(from_anipose_toml(&nan, 1.0).is_err());
        // The rotation convention: rvec maps world to camera.
        let cv = OpenCvCamera::from_camera(&rig.cameras[0]);
        let r = rotation_of_rodrigues(&cv.rvec);
        let centre = rig.cameras[0].world_from_camera.centre_in_world();
        let in_camera = r * centre.coords + Vector3::from(cv.tvec);
        assert!(in_camera.norm() < 1e-9);
    }
}
