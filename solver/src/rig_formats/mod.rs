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

mod anipose;
mod easymocap;
mod opencv_json;
mod qualisys;
mod vicon;

use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};

pub use anipose::{from_anipose_toml, to_anipose_toml};
pub use easymocap::from_easymocap_yml;
pub use opencv_json::{OPENCV_FORMAT, from_opencv_json, to_opencv_json};
pub use qualisys::from_qualisys_qca;
pub use vicon::from_vicon_xcp;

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

/// OpenCV's `(k1, k2, p1, p2[, k3])` as five coefficients; `what` names
/// the camera in the error.
fn distortion_of(coefficients: &[f64], what: &str) -> Result<[f64; 5], RigFileError> {
    match *coefficients {
        [k1, k2, p1, p2] => Ok([k1, k2, p1, p2, 0.0]),
        [k1, k2, p1, p2, k3] => Ok([k1, k2, p1, p2, k3]),
        _ => Err(RigFileError::Other(format!(
            "{what}: {} distortion coefficients; expected 4 or 5 (k1, k2, p1, p2[, k3])",
            coefficients.len()
        ))),
    }
}

/// `value` as a count of pixels along an image side: a whole number from 1
/// to 65 535, else `None`.
fn whole_pixels(value: f64) -> Option<u32> {
    // Kept only in range and whole, where the cast is exact.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    (value >= 1.0 && value <= f64::from(u16::MAX) && value.fract() == 0.0).then_some(value as u32)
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
    use nalgebra::Vector3;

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
