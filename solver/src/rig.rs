//! The rig: the calibrated cameras of a capture, and its calibration file.
//!
//! ## Calibration file, version 1 (JSON)
//!
//! ```json
//! {
//!   "format": "bodycap-rig",
//!   "version": 1,
//!   "cameras": [
//!     {
//!       "name": "left",
//!       "image_size_px": [768, 576],
//!       "principal_distance_px": 800.0,
//!       "principal_point_px": [383.5, 287.5],
//!       "distortion": { "k1": 0.0, "k2": 0.0, "k3": 0.0, "p1": 0.0, "p2": 0.0 },
//!       "affinity": 0.0,
//!       "shear": 0.0,
//!       "world_from_camera": {
//!         "rotation_wxyz": [0.659, -0.732, 0.128, -0.115],
//!         "translation_m": [-1.3, -3.6, 1.4]
//!       }
//!     }
//!   ]
//! }
//! ```
//!
//! Conventions (the same as [`crate::camera`]):
//!
//! - `image_size_px`: width, height in pixels.
//! - Image coordinates in pixels, `u` right, `v` down, `(0, 0)` at the centre of
//!   the top-left pixel (OpenPTV's coordinates are these plus ½).
//! - `principal_distance_px` (`c`) and `principal_point_px` (`u₀, v₀`) in pixels;
//!   `distortion` (Brown: radial `k1 k2 k3`, decentring `p1 p2`), `affinity`
//!   (`b₁`) and `shear` (`b₂`) are dimensionless and act on normalised image
//!   coordinates as the camera module's formula states.
//! - `world_from_camera` maps camera coordinates (`x` right, `y` down, `z`
//!   forward) to world coordinates (metres, `z` up):
//!   `point_in_world = R · point_in_camera + t`, with `R` the unit quaternion
//!   `rotation_wxyz` (scalar first) and `t` = `translation_m`, the projection
//!   centre in the world.
//!
//! Reading rejects, with the camera and field named: another `format`, another
//! `version`, unknown fields (typos), non-finite or out-of-range values, a
//! quaternion whose norm is not 1 within 10⁻⁶, and repeated camera names.

use nalgebra::{Isometry3, Point2, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::camera::{Camera, Distortion, Interior, WorldFromCamera};

/// The `format` field of a calibration file.
pub const FORMAT: &str = "bodycap-rig";
/// The calibration file version this module reads and writes.
pub const VERSION: u32 = 1;
/// Largest accepted deviation of the rotation quaternion's norm from 1.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-6;

/// Calibrated cameras.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// The cameras, in capture order.
    pub cameras: Vec<Camera>,
}

/// Why a calibration file could not be read or written.
#[derive(Debug, Error)]
pub enum RigFileError {
    /// Not JSON, or JSON of another shape.
    #[error("calibration file: {0}")]
    Json(#[from] serde_json::Error),
    /// Another kind of file.
    #[error("calibration file: format is {found:?}, expected {FORMAT:?}")]
    Format {
        /// The `format` found.
        found: String,
    },
    /// Another version.
    #[error(
        "calibration file: version {found} is not supported; this build reads version {VERSION}"
    )]
    Version {
        /// The version found.
        found: u32,
    },
    /// Another tool's file that could not be read.
    #[error("calibration file: {0}")]
    Other(String),
    /// A value out of range.
    #[error("calibration file: camera {camera:?}: {field}: {reason}")]
    Invalid {
        /// Name (or index) of the camera.
        camera: String,
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileV1 {
    format: String,
    version: u32,
    cameras: Vec<CameraV1>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraV1 {
    name: String,
    image_size_px: [u32; 2],
    principal_distance_px: f64,
    principal_point_px: [f64; 2],
    distortion: DistortionV1,
    affinity: f64,
    shear: f64,
    world_from_camera: PoseV1,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DistortionV1 {
    k1: f64,
    k2: f64,
    k3: f64,
    p1: f64,
    p2: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseV1 {
    rotation_wxyz: [f64; 4],
    translation_m: [f64; 3],
}

impl Rig {
    /// Reads a calibration file.
    pub fn from_json(text: &str) -> Result<Self, RigFileError> {
        // Check format and version before the shape, so that a file of
        // another version is reported as such rather than as a shape error.
        #[derive(Deserialize)]
        struct Envelope {
            format: Option<String>,
            version: Option<u32>,
        }
        let envelope: Envelope = serde_json::from_str(text)?;
        let format = envelope.format.unwrap_or_default();
        if format != FORMAT {
            return Err(RigFileError::Format { found: format });
        }
        let version = envelope.version.unwrap_or(0);
        if version != VERSION {
            return Err(RigFileError::Version { found: version });
        }
        let file: FileV1 = serde_json::from_str(text)?;
        let mut cameras = Vec::with_capacity(file.cameras.len());
        for (index, camera) in file.cameras.into_iter().enumerate() {
            let camera = camera_from_file(index, camera)?;
            if cameras
                .iter()
                .any(|other: &Camera| other.name == camera.name)
            {
                return Err(RigFileError::Invalid {
                    camera: camera.name,
                    field: "name",
                    reason: "two cameras have this name".into(),
                });
            }
            cameras.push(camera);
        }
        if cameras.is_empty() {
            return Err(RigFileError::Other("no cameras".into()));
        }
        Ok(Self { cameras })
    }

    /// Writes the calibration file (pretty-printed).
    ///
    /// # Errors
    /// A rig without cameras (no file of it could be read back).
    pub fn to_json(&self) -> Result<String, RigFileError> {
        if self.cameras.is_empty() {
            return Err(RigFileError::Other("no cameras to write".into()));
        }
        let file = FileV1 {
            format: FORMAT.into(),
            version: VERSION,
            cameras: self.cameras.iter().map(camera_to_file).collect(),
        };
        Ok(serde_json::to_string_pretty(&file)?)
    }
}

fn camera_to_file(camera: &Camera) -> CameraV1 {
    let interior = &camera.interior;
    let d = &interior.distortion;
    let pose = &camera.world_from_camera.0;
    let q = pose.rotation.quaternion();
    CameraV1 {
        name: camera.name.clone(),
        image_size_px: [camera.width_px, camera.height_px],
        principal_distance_px: interior.principal_distance_px,
        principal_point_px: [interior.principal_point_px.x, interior.principal_point_px.y],
        distortion: DistortionV1 {
            k1: d.k1,
            k2: d.k2,
            k3: d.k3,
            p1: d.p1,
            p2: d.p2,
        },
        affinity: interior.affinity,
        shear: interior.shear,
        world_from_camera: PoseV1 {
            rotation_wxyz: [q.w, q.i, q.j, q.k],
            translation_m: pose.translation.vector.into(),
        },
    }
}

fn camera_from_file(index: usize, file: CameraV1) -> Result<Camera, RigFileError> {
    let label = if file.name.is_empty() {
        format!("#{index}")
    } else {
        file.name.clone()
    };
    let invalid = |field: &'static str, reason: String| RigFileError::Invalid {
        camera: label.clone(),
        field,
        reason,
    };
    if file.name.is_empty() {
        return Err(invalid("name", "is empty".into()));
    }
    let [width_px, height_px] = file.image_size_px;
    if width_px == 0 || height_px == 0 {
        return Err(invalid(
            "image_size_px",
            format!("{width_px}×{height_px} is empty"),
        ));
    }
    let d = &file.distortion;
    let numbers = [
        ("principal_distance_px", file.principal_distance_px),
        ("principal_point_px", file.principal_point_px[0]),
        ("principal_point_px", file.principal_point_px[1]),
        ("distortion.k1", d.k1),
        ("distortion.k2", d.k2),
        ("distortion.k3", d.k3),
        ("distortion.p1", d.p1),
        ("distortion.p2", d.p2),
        ("affinity", file.affinity),
        ("shear", file.shear),
    ];
    let pose = &file.world_from_camera;
    let pose_numbers = pose
        .rotation_wxyz
        .iter()
        .map(|&v| ("world_from_camera.rotation_wxyz", v))
        .chain(
            pose.translation_m
                .iter()
                .map(|&v| ("world_from_camera.translation_m", v)),
        );
    for (field, value) in numbers.into_iter().chain(pose_numbers) {
        if !value.is_finite() {
            return Err(invalid(field, format!("{value} is not a finite number")));
        }
    }
    if file.principal_distance_px <= 0.0 {
        return Err(invalid(
            "principal_distance_px",
            format!("{} is not positive", file.principal_distance_px),
        ));
    }
    if file.affinity <= -1.0 {
        return Err(invalid(
            "affinity",
            format!("{} makes the u scale non-positive", file.affinity),
        ));
    }
    let [w, x, y, z] = pose.rotation_wxyz;
    let quaternion = Quaternion::new(w, x, y, z);
    let norm = quaternion.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(invalid(
            "world_from_camera.rotation_wxyz",
            format!("norm {norm} is not 1 (a unit quaternion, scalar first, is expected)"),
        ));
    }
    let [tx, ty, tz] = pose.translation_m;
    Ok(Camera {
        name: file.name,
        width_px,
        height_px,
        interior: Interior {
            principal_distance_px: file.principal_distance_px,
            principal_point_px: Point2::new(file.principal_point_px[0], file.principal_point_px[1]),
            distortion: Distortion {
                k1: d.k1,
                k2: d.k2,
                k3: d.k3,
                p1: d.p1,
                p2: d.p2,
            },
            affinity: file.affinity,
            shear: file.shear,
        },
        world_from_camera: WorldFromCamera(Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::from_quaternion(quaternion),
        )),
    })
}

/// The synthetic scene's rig with every interior term a file must carry:
/// `distortion` on camera 1, an affinity of 10⁻³ on `affine_camera`, a shear
/// of −5·10⁻⁴ on camera 2.
#[cfg(test)]
pub(crate) fn synthetic_rig_with(distortion: Distortion, affine_camera: usize) -> Rig {
    use crate::synth::{SynthConfig, SyntheticScene};
    let mut cameras = SyntheticScene::new(SynthConfig::default())
        .cameras()
        .to_vec();
    cameras[1].interior.distortion = distortion;
    cameras[affine_camera].interior.affinity = 1e-3;
    cameras[2].interior.shear = -5e-4;
    Rig { cameras }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    fn rig() -> Rig {
        let distortion = Distortion {
            k1: -0.2,
            k2: 0.05,
            k3: 0.0,
            p1: 1e-3,
            p2: -2e-3,
        };
        synthetic_rig_with(distortion, 1)
    }

    /// Issue 24, finding 17: a rig without cameras is neither read nor
    /// written.
    #[test]
    fn a_rig_without_cameras_is_refused() {
        let text = r#"{"format": "bodycap-calibration", "version": 1, "cameras": []}"#;
        let text = text.replace("bodycap-calibration", FORMAT);
        assert!(matches!(Rig::from_json(&text), Err(RigFileError::Other(_))));
        assert!(
            Rig {
                cameras: Vec::new()
            }
            .to_json()
            .is_err()
        );
    }

    #[test]
    fn round_trips_every_parameter() {
        let rig = rig();
        let text = rig.to_json().expect("serialisable");
        let read = Rig::from_json(&text).expect("readable");
        assert_eq!(read.cameras.len(), 3);
        for (a, b) in rig.cameras.iter().zip(&read.cameras) {
            assert_eq!(a.name, b.name);
            assert_eq!(a.interior, b.interior);
            let error = a.world_from_camera.0.inverse() * b.world_from_camera.0;
            assert!(error.translation.vector.norm() < 1e-15 && error.rotation.angle() < 1e-15);
        }
    }

    fn edited(edit: impl FnOnce(&mut serde_json::Value)) -> String {
        let mut value: serde_json::Value =
            serde_json::from_str(&rig().to_json().expect("serialisable")).expect("json");
        edit(&mut value);
        value.to_string()
    }

    fn error_of(text: &str) -> String {
        Rig::from_json(text)
            .expect_err("must be rejected")
            .to_string()
    }

    #[test]
    fn problems_are_named() {
        assert!(error_of("{").contains("EOF"));
        assert!(error_of(&edited(|v| v["format"] = "other".into())).contains("format"));
        let text = error_of(&edited(|v| v["version"] = 2.into()));
        assert!(text.contains("version 2"), "{text}");
        let text = error_of(&edited(|v| {
            v["cameras"][0]["distortion"]["k_1"] = 0.1.into();
        }));
        assert!(text.contains("k_1"), "{text}");
        let text = error_of(&edited(|v| {
            v["cameras"][1]["principal_distance_px"] = (-5.0).into();
        }));
        assert!(
            text.contains("\"right\"") && text.contains("principal_distance_px"),
            "{text}"
        );
        let text = error_of(&edited(|v| {
            v["cameras"][2]["world_from_camera"]["rotation_wxyz"] = serde_json::json!([1, 1, 0, 0]);
        }));
        assert!(
            text.contains("\"bottom\"") && text.contains("norm"),
            "{text}"
        );
        let text = error_of(&edited(|v| v["cameras"][1]["name"] = "left".into()));
        assert!(text.contains("two cameras"), "{text}");
        let text = error_of(&edited(|v| {
            v["cameras"][0]["image_size_px"] = serde_json::json!([0, 576]);
        }));
        assert!(text.contains("image_size_px"), "{text}");
        // JSON has no NaN; a number too large for f64 is refused by the parser.
        assert!(Rig::from_json(&edited(|v| v["cameras"][0]["shear"] = "NaN".into())).is_err());
        let huge = rig()
            .to_json()
            .expect("ok")
            .replacen("\"shear\": 0.0", "\"shear\": 1e999", 1);
        assert!(Rig::from_json(&huge).is_err());
    }
}
