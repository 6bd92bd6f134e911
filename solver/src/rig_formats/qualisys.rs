//! Qualisys Track Manager's calibration export, `.qca.txt` (XML), read as
//! Pose2Sim's `calib_qca_fun` reads it, so that a rig imported here
//! projects points where Pose2Sim's converted one does.
//!
//! ```xml
//! <calibration …><cameras>
//!   <camera serial="cam01" model="none" active="1" avg-residual="0.40" …>
//!     <fov_video left="0" top="0" right="1087" bottom="1919"/>
//!     <transform x="1460.2" y="-1909.2" z="1896.5" r11="…" … r33="…"/>
//!     <intrinsic focalLengthU="107599.7" focalLengthV="107588.8"
//!       centerPointU="34110.3" centerPointV="60680.8"
//!       radialDistortion1="-0.046" radialDistortion2="0.14"
//!       tangentalDistortion1="0.0006" tangentalDistortion2="0.0007" …/>
//!   </camera> …
//! </cameras></calibration>
//! ```
//!
//! - **Cameras:** those whose `model` names a video camera (`video`,
//!   `hybrid` or `none`, as Pose2Sim keeps them), in the natural order of
//!   their `serial`s (`cam2` before `cam10`). Marker-only cameras are left
//!   out.
//! - **Image:** the video field of view, `right − left + 1` by
//!   `bottom − top + 1` pixels.
//! - **Intrinsics:** Qualisys counts in sub-pixels, 64 to a pixel:
//!   `fx = focalLengthU / 64`, `fy = focalLengthV / 64`,
//!   `cx = centerPointU / 64 − left`, `cy = centerPointV / 64 − top`.
//!   Pose2Sim divides the distortion coefficients by 64 too, and keeps
//!   `radialDistortion1`, `2` and the two tangential ones (no `k3`); so do
//!   we, for the same projections.
//! - **Extrinsics:** the camera's position in the world, millimetres
//!   (`x`, `y`, `z`), and `R = [r11 r12 r13; r21 r22 r23; r31 r32 r33]`,
//!   which takes world directions into the camera's frame with `y` and `z`
//!   reversed from OpenCV's: `x_cam = diag(1, −1, −1) R (X − x)`.
//!
//! Qualisys's `viewrotation` (a camera mounted on its side) is not applied,
//! as Pose2Sim does not apply it: the demo's portrait cameras are exported
//! already turned.

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::{OpenCvCamera, rig_from_opencv, whole_pixels};
use crate::rig::{Rig, RigFileError};

/// Sub-pixels per pixel in Qualisys's intrinsics.
const SUBPIXELS_PER_PIXEL: f64 = 64.0;

/// The attribute `name` of `node` as a number, or an error naming the
/// camera and the attribute.
fn number(node: roxmltree::Node<'_, '_>, camera: &str, name: &str) -> Result<f64, RigFileError> {
    let text = node.attribute(name).ok_or_else(|| {
        RigFileError::Other(format!(
            "Qualisys: camera {camera:?}: <{}> has no attribute {name:?}",
            node.tag_name().name()
        ))
    })?;
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| {
            RigFileError::Other(format!(
                "Qualisys: camera {camera:?}: {name}={text:?} is not a finite number"
            ))
        })
}

/// The child element `tag` of `camera`.
fn child<'a, 'input>(
    camera: roxmltree::Node<'a, 'input>,
    serial: &str,
    tag: &str,
) -> Result<roxmltree::Node<'a, 'input>, RigFileError> {
    camera
        .children()
        .find(|n| n.has_tag_name(tag))
        .ok_or_else(|| RigFileError::Other(format!("Qualisys: camera {serial:?} has no <{tag}>")))
}

/// Sort key of natural order: runs of digits compare as numbers.
pub(super) fn natural_key(name: &str) -> Vec<(u8, u64, String)> {
    let mut key = Vec::new();
    let mut chars = name.chars().peekable();
    while let Some(&c) = chars.peek() {
        let digits = c.is_ascii_digit();
        let mut run = String::new();
        while let Some(&c) = chars.peek() {
            if c.is_ascii_digit() != digits {
                break;
            }
            run.push(c.to_ascii_lowercase());
            chars.next();
        }
        let value = if digits {
            run.parse().unwrap_or(u64::MAX)
        } else {
            0
        };
        key.push((u8::from(digits), value, run));
    }
    key
}

/// One `<camera>` as OpenCV describes it.
fn camera_of(camera: roxmltree::Node<'_, '_>, serial: &str) -> Result<OpenCvCamera, RigFileError> {
    let fov = child(camera, serial, "fov_video")?;
    let [left, top, right, bottom] =
        ["left", "top", "right", "bottom"].map(|name| number(fov, serial, name));
    let (left, top) = (left?, top?);
    let (width, height) = (right? - left + 1.0, bottom? - top + 1.0);
    let size = |v: f64| {
        whole_pixels(v).ok_or_else(|| {
            RigFileError::Other(format!(
                "Qualisys: camera {serial:?}: <fov_video> spans {v} pixels"
            ))
        })
    };
    let intrinsic = child(camera, serial, "intrinsic")?;
    let value = |name: &str| number(intrinsic, serial, name).map(|v| v / SUBPIXELS_PER_PIXEL);
    let camera_matrix = [
        [value("focalLengthU")?, 0.0, value("centerPointU")? - left],
        [0.0, value("focalLengthV")?, value("centerPointV")? - top],
        [0.0, 0.0, 1.0],
    ];
    let dist_coeffs = [
        value("radialDistortion1")?,
        value("radialDistortion2")?,
        value("tangentalDistortion1")?,
        value("tangentalDistortion2")?,
        0.0,
    ];
    let transform = child(camera, serial, "transform")?;
    let entry = |r: usize, c: usize| number(transform, serial, &format!("r{}{}", r + 1, c + 1));
    let mut camera_from_world = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            camera_from_world[(r, c)] = entry(r, c)?;
        }
    }
    // Qualisys's camera axes to OpenCV's: y and z reversed.
    let camera_from_world =
        Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)) * camera_from_world;
    let rotation =
        Rotation3::from_matrix_eps(&camera_from_world, 1e-12, 100, Rotation3::identity());
    if (rotation.matrix() - camera_from_world).abs().max() > 1e-6 {
        return Err(RigFileError::Other(format!(
            "Qualisys: camera {serial:?}: <transform> r11…r33 is not a rotation"
        )));
    }
    let centre_m = Vector3::new(
        number(transform, serial, "x")?,
        number(transform, serial, "y")?,
        number(transform, serial, "z")?,
    ) / 1000.0;
    Ok(OpenCvCamera {
        name: serial.to_owned(),
        image_size: [size(width)?, size(height)?],
        camera_matrix,
        dist_coeffs,
        rvec: rotation.scaled_axis().into(),
        tvec: (-(rotation * centre_m)).into(),
    })
}

/// Reads a Qualisys `.qca.txt` calibration (see the module documentation).
///
/// # Errors
/// Not XML, no `<cameras>` with a video camera, or a camera lacking an
/// element or attribute, or one the rig checks refuse; each names the
/// camera and what was wrong.
pub fn from_qualisys_qca(text: &str) -> Result<Rig, RigFileError> {
    let document = roxmltree::Document::parse(text)
        .map_err(|e| RigFileError::Other(format!("Qualisys: not XML: {e}")))?;
    let root = document.root_element();
    if !root.has_tag_name("calibration") {
        return Err(RigFileError::Other(format!(
            "Qualisys: the root element is <{}>, not <calibration>",
            root.tag_name().name()
        )));
    }
    let mut cameras: Vec<(String, roxmltree::Node<'_, '_>)> = root
        .children()
        .filter(|n| n.has_tag_name("cameras"))
        .flat_map(|cameras| cameras.children().filter(|n| n.has_tag_name("camera")))
        .filter(|camera| {
            let model = camera.attribute("model").unwrap_or("").to_ascii_lowercase();
            ["video", "hybrid", "none"]
                .iter()
                .any(|kind| model.contains(kind))
        })
        .enumerate()
        .map(|(k, camera)| {
            let serial = camera
                .attribute("serial")
                .map_or_else(|| format!("#{k}"), str::to_owned);
            (serial, camera)
        })
        .collect();
    if cameras.is_empty() {
        return Err(RigFileError::Other(
            "Qualisys: no video camera (model video, hybrid or none) in <cameras>".into(),
        ));
    }
    cameras.sort_by_cached_key(|(serial, _)| natural_key(serial));
    let cameras = cameras
        .iter()
        .map(|(serial, camera)| camera_of(*camera, serial))
        .collect::<Result<Vec<_>, _>>()?;
    rig_from_opencv(&cameras)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    /// One camera at (1, −2, 1.5) m looking along the world's +y with the
    /// world's z up in its image (Qualisys axes: y up, z backwards).
    fn file(model: &str, serial: &str) -> String {
        format!(
            r#"<?xml version='1.0'?>
<calibration type="regular"><cameras>
<camera active="1" serial="{serial}" model="{model}" avg-residual="0.4">
  <fov_video left="8" top="4" right="1087" bottom="1923"/>
  <transform x="1000" y="-2000" z="1500" r11="1" r12="0" r13="0" r21="0" r22="0" r23="1" r31="0" r32="-1" r33="0"/>
  <intrinsic focalLengthU="64000" focalLengthV="64064" centerPointU="35328" centerPointV="61696" radialDistortion1="0" radialDistortion2="0" radialDistortion3="0" tangentalDistortion1="0" tangentalDistortion2="0"/>
</camera></cameras></calibration>"#
        )
    }

    #[test]
    fn a_camera_reads_in_pixels_metres_and_opencvs_axes() {
        let rig = from_qualisys_qca(&file("none", "cam01")).unwrap();
        let camera = &rig.cameras[0];
        assert_eq!((camera.width_px, camera.height_px), (1080, 1920));
        assert!((camera.interior.principal_distance_px - 1001.0).abs() < 1e-12);
        assert!((camera.interior.principal_point_px.x - (552.0 - 8.0)).abs() < 1e-12);
        assert!((camera.interior.principal_point_px.y - (964.0 - 4.0)).abs() < 1e-12);
        let centre = camera.world_from_camera.centre_in_world();
        assert!((centre.coords - Vector3::new(1.0, -2.0, 1.5)).norm() < 1e-12);
        // A point ahead (+y) and above (+z) of the camera is in front of it
        // and in the upper half of the image.
        let above = camera
            .project(&nalgebra::Point3::new(1.0, 1.0, 2.5))
            .unwrap();
        assert!((above.x - 544.0).abs() < 1e-9 && above.y < 960.0, "{above}");
    }

    #[test]
    fn cameras_sort_naturally_and_bad_files_name_what_is_wrong() {
        let two = file("none", "cam10").replace(
            "</cameras>",
            &file("Miqus Video", "cam2")
                .split("<cameras>")
                .nth(1)
                .unwrap()
                .replace("</calibration>", ""),
        );
        let rig = from_qualisys_qca(&two).unwrap();
        let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["cam2", "cam10"]);
        let marker_only = from_qualisys_qca(&file("Miqus M3", "cam01")).unwrap_err();
        assert!(
            marker_only.to_string().contains("no video camera"),
            "{marker_only}"
        );
        let missing =
            from_qualisys_qca(&file("none", "cam01").replace(" focalLengthV=\"64064\"", ""))
                .unwrap_err();
        assert!(
            missing.to_string().contains("\"cam01\"")
                && missing.to_string().contains("focalLengthV"),
            "{missing}"
        );
        let not_a_rotation = file("none", "cam01").replace("r11=\"1\"", "r11=\"2\"");
        assert!(
            from_qualisys_qca(&not_a_rotation)
                .unwrap_err()
                .to_string()
                .contains("not a rotation")
        );
        assert!(from_qualisys_qca("<calibration>").is_err());
        assert!(
            from_qualisys_qca("<rig/>")
                .unwrap_err()
                .to_string()
                .contains("<rig>")
        );
        let nan = file("none", "cam01").replace("x=\"1000\"", "x=\"NaN\"");
        assert!(
            from_qualisys_qca(&nan)
                .unwrap_err()
                .to_string()
                .contains("finite")
        );
        assert!(natural_key("Cam2") < natural_key("cam10"));
    }
}
