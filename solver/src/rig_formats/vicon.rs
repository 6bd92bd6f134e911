//! Vicon Nexus's calibration, `.xcp` (XML), read as Pose2Sim's
//! `calib_vicon_fun` reads it.
//!
//! ```xml
//! <Cameras>
//!   <Camera DEVICEID="2114498" SYSTEM="DV" PIXEL_ASPECT_RATIO="1"
//!       SENSOR_SIZE="1920 1080" …>
//!     <KeyFrames><KeyFrame FOCAL_LENGTH="1460.3" PRINCIPAL_POINT="958.1 545.2"
//!         ORIENTATION="qx qy qz qw" POSITION="x y z" VICON_RADIAL2="… k1 k2 …"
//!         WORLD_ERROR="0.2" …/></KeyFrames>
//!   </Camera> …
//! </Cameras>
//! ```
//!
//! - **Cameras:** the video cameras (`SYSTEM="DV"`; the infrared ones
//!   see only markers), named by `DEVICEID`, in natural order.
//! - **Intrinsics** (the first key frame): `fx = FOCAL_LENGTH`,
//!   `fy = fx / PIXEL_ASPECT_RATIO`, the principal point less the offset of
//!   the video's region on the sensor, `(SENSOR_SIZE − image size) / 2`.
//!   The radial terms are `VICON_RADIAL2`'s fourth and fifth values (else
//!   `VICON_RADIAL`'s two), the tangential ones zero.
//! - **Image size:** the video's, which the file does not hold (Pose2Sim
//!   opens the videos for it); given by the caller, else the sensor's.
//! - **Extrinsics:** `POSITION`, millimetres, the camera's centre in the
//!   world; `ORIENTATION`, a quaternion `(x, y, z, w)` whose rotation takes
//!   world directions into the camera's frame (OpenCV's axes).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::qualisys::natural_key;
use super::{OpenCvCamera, rig_from_opencv, whole_pixels};
use crate::rig::{Rig, RigFileError};

/// The numbers of attribute `name` of `node`, exactly `count` of them
/// unless `count` is `None`.
fn numbers(
    node: roxmltree::Node<'_, '_>,
    camera: &str,
    name: &str,
    count: Option<usize>,
) -> Result<Vec<f64>, RigFileError> {
    let fail =
        |reason: String| RigFileError::Other(format!("Vicon: camera {camera:?}: {name}: {reason}"));
    let text = node
        .attribute(name)
        .ok_or_else(|| fail(format!("missing from <{}>", node.tag_name().name())))?;
    let values = text
        .split_whitespace()
        .map(|v| v.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| {
            fail(format!(
                "{text:?} holds a value that is not a finite number"
            ))
        })?;
    match count {
        Some(count) if values.len() != count => Err(fail(format!(
            "{} values where {count} are needed",
            values.len()
        ))),
        _ => Ok(values),
    }
}

/// One `<Camera>` as OpenCV describes it.
fn camera_of(
    camera: roxmltree::Node<'_, '_>,
    name: &str,
    image_size_px: Option<[u32; 2]>,
) -> Result<OpenCvCamera, RigFileError> {
    let key = camera
        .descendants()
        .find(|n| n.has_tag_name("KeyFrame"))
        .ok_or_else(|| RigFileError::Other(format!("Vicon: camera {name:?} has no <KeyFrame>")))?;
    let one = |node, attribute| numbers(node, name, attribute, Some(1)).map(|v| v[0]);
    let fx = one(key, "FOCAL_LENGTH")?;
    let aspect = one(camera, "PIXEL_ASPECT_RATIO")?;
    let centre = numbers(key, name, "PRINCIPAL_POINT", Some(2))?;
    let sensor = numbers(camera, name, "SENSOR_SIZE", Some(2))?;
    let whole = |v: f64| {
        whole_pixels(v).ok_or_else(|| {
            RigFileError::Other(format!(
                "Vicon: camera {name:?}: SENSOR_SIZE {v} is not a whole number of pixels"
            ))
        })
    };
    let image_size = match image_size_px {
        Some(size) => size,
        None => [whole(sensor[0])?, whole(sensor[1])?],
    };
    let offset = |axis: usize| (sensor[axis] - f64::from(image_size[axis])) / 2.0;
    let radial = match numbers(key, name, "VICON_RADIAL2", None) {
        Ok(values) if values.len() >= 5 => [values[3], values[4]],
        _ => {
            let values = numbers(key, name, "VICON_RADIAL", None)?;
            match *values.as_slice() {
                [k1, k2, ..] => [k1, k2],
                _ => {
                    return Err(RigFileError::Other(format!(
                        "Vicon: camera {name:?}: VICON_RADIAL has {} values; 2 are needed",
                        values.len()
                    )));
                }
            }
        }
    };
    let q = numbers(key, name, "ORIENTATION", Some(4))?;
    let quaternion = Quaternion::new(q[3], q[0], q[1], q[2]);
    if (quaternion.norm() - 1.0).abs() > 1e-3 {
        return Err(RigFileError::Other(format!(
            "Vicon: camera {name:?}: ORIENTATION has norm {}, not 1",
            quaternion.norm()
        )));
    }
    let camera_from_world = UnitQuaternion::from_quaternion(quaternion);
    let centre_m = Vector3::from_vec(numbers(key, name, "POSITION", Some(3))?) / 1000.0;
    Ok(OpenCvCamera {
        name: name.to_owned(),
        image_size,
        camera_matrix: [
            [fx, 0.0, centre[0] - offset(0)],
            [0.0, fx / aspect, centre[1] - offset(1)],
            [0.0, 0.0, 1.0],
        ],
        dist_coeffs: [radial[0], radial[1], 0.0, 0.0, 0.0],
        rvec: camera_from_world.scaled_axis().into(),
        tvec: (-(camera_from_world * centre_m)).into(),
    })
}

/// Reads a Vicon `.xcp` calibration (see the module documentation);
/// `image_size_px`, the videos' size, else the sensors'.
///
/// # Errors
/// Not XML, no video camera, or a camera lacking an attribute or holding
/// one out of range, each named.
pub fn from_vicon_xcp(text: &str, image_size_px: Option<[u32; 2]>) -> Result<Rig, RigFileError> {
    let document = roxmltree::Document::parse(text)
        .map_err(|e| RigFileError::Other(format!("Vicon: not XML: {e}")))?;
    let mut cameras: Vec<(String, roxmltree::Node<'_, '_>)> = document
        .root_element()
        .descendants()
        .filter(|n| n.has_tag_name("Camera") && n.attribute("SYSTEM") == Some("DV"))
        .enumerate()
        .map(|(k, camera)| {
            let name = camera
                .attribute("DEVICEID")
                .map_or_else(|| format!("#{k}"), str::to_owned);
            (name, camera)
        })
        .collect();
    if cameras.is_empty() {
        return Err(RigFileError::Other(
            "Vicon: no video camera (<Camera SYSTEM=\"DV\">) in the file".into(),
        ));
    }
    cameras.sort_by_cached_key(|(name, _)| natural_key(name));
    let cameras = cameras
        .iter()
        .map(|(name, camera)| camera_of(*camera, name, image_size_px))
        .collect::<Result<Vec<_>, _>>()?;
    rig_from_opencv(&cameras)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    fn file(radial: &str) -> String {
        // Camera at (0, −3, 1) m looking along +y, OpenCV axes: a turn of
        // 90° about x takes the world's +y onto the camera's z.
        let half = std::f64::consts::FRAC_1_SQRT_2;
        format!(
            r#"<?xml version="1.0"?><Cameras VERSION="1.0">
<Camera DEVICEID="2114498" SYSTEM="DV" PIXEL_ASPECT_RATIO="1.0" SENSOR_SIZE="1936 1096" USERID="1">
<KeyFrames><KeyFrame FOCAL_LENGTH="1400" PRINCIPAL_POINT="970 550" ORIENTATION="{half} 0 0 {half}" POSITION="0 -3000 1000" {radial} WORLD_ERROR="0.2"/></KeyFrames>
</Camera>
<Camera DEVICEID="9" SYSTEM="MX" PIXEL_ASPECT_RATIO="1" SENSOR_SIZE="1 1"><KeyFrames/></Camera>
</Cameras>"#
        )
    }

    #[test]
    fn a_video_camera_reads_with_its_region_and_orientation() {
        let rig = from_vicon_xcp(
            &file(r#"VICON_RADIAL2="0 0 0 -0.1 0.02 0""#),
            Some([1920, 1080]),
        )
        .unwrap();
        assert_eq!(rig.cameras.len(), 1, "the MX camera sees markers only");
        let camera = &rig.cameras[0];
        assert_eq!(camera.name, "2114498");
        assert!((camera.interior.principal_point_px.x - 962.0).abs() < 1e-12);
        assert!((camera.interior.principal_point_px.y - 542.0).abs() < 1e-12);
        assert!((camera.interior.distortion.k1 + 0.1).abs() < 1e-15);
        let ahead = camera
            .project(&nalgebra::Point3::new(0.0, 1.0, 1.0))
            .unwrap();
        assert!(
            (ahead - nalgebra::Point2::new(962.0, 542.0)).norm() < 1e-6,
            "{ahead}"
        );
        let above = camera
            .project(&nalgebra::Point3::new(0.0, 1.0, 2.0))
            .unwrap();
        assert!(above.y < 542.0);
        let sensor = from_vicon_xcp(&file(r#"VICON_RADIAL="-0.1 0.02""#), None).unwrap();
        assert_eq!(sensor.cameras[0].width_px, 1936);
    }

    #[test]
    fn missing_and_bad_attributes_are_named() {
        let none = from_vicon_xcp(&file(""), None).unwrap_err().to_string();
        assert!(
            none.contains("VICON_RADIAL") && none.contains("2114498"),
            "{none}"
        );
        let bad = file(r#"VICON_RADIAL="a b""#);
        assert!(
            from_vicon_xcp(&bad, None)
                .unwrap_err()
                .to_string()
                .contains("finite")
        );
        let unnormal = file(r#"VICON_RADIAL="0 0""#).replace("ORIENTATION=\"", "ORIENTATION=\"3");
        assert!(
            from_vicon_xcp(&unnormal, None)
                .unwrap_err()
                .to_string()
                .contains("norm")
        );
        assert!(
            from_vicon_xcp("<Cameras/>", None)
                .unwrap_err()
                .to_string()
                .contains("no video camera")
        );
    }
}
