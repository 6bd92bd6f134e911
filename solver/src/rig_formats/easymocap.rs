//! EasyMocap's calibration, `intri.yml` and `extri.yml` (OpenCV
//! `FileStorage` YAML), read as Pose2Sim's `calib_easymocap_fun` reads
//! them.
//!
//! ```yaml
//! %YAML:1.0
//! ---
//! names:
//!   - "01"
//! K_01: !!opencv-matrix
//!   rows: 3
//!   cols: 3
//!   dt: d
//!   data: [ 1.4e+03, 0., 960., 0., 1.4e+03, 540., 0., 0., 1. ]
//! dist_01: !!opencv-matrix
//!   rows: 1
//!   cols: 5
//!   dt: d
//!   data: [ -0.1, 0.02, 0., 0., 0. ]
//! ```
//!
//! `extri.yml` holds `R_<name>` (a Rodrigues vector, world → camera) and
//! `T_<name>` (metres) for the same `names`. As Pose2Sim does, the image is
//! taken as twice the principal point (the files hold no size) and the
//! distortion's last coefficient is dropped (EasyMocap writes
//! `k1 k2 p1 p2 k3` with `k3` unused).
//!
//! The reader knows the subset of `FileStorage` YAML these files use: a
//! `names` list (block or flow) and `!!opencv-matrix` mappings with `rows`,
//! `cols`, `dt` and `data`, which may run over several lines.

use std::collections::BTreeMap;

use super::{OpenCvCamera, rig_from_opencv, whole_pixels};
use crate::rig::{Rig, RigFileError};

/// A `FileStorage` file's top-level values this reader knows.
#[derive(Debug, Default)]
struct Storage {
    names: Vec<String>,
    matrices: BTreeMap<String, (usize, usize, Vec<f64>)>,
}

/// The value of `key: value` (after `indent` spaces), or `None`.
fn field<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    line.trim_start()
        .strip_prefix(key)?
        .trim_start()
        .strip_prefix(':')
        .map(str::trim)
}

fn unquoted(text: &str) -> String {
    text.trim()
        .trim_matches(|c| c == '"' || c == '\'')
        .to_owned()
}

/// Parses the subset of `FileStorage` YAML described in the module
/// documentation; `file` names the file in errors.
fn parse(text: &str, file: &str) -> Result<Storage, RigFileError> {
    let fail = |line: usize, reason: &str| {
        RigFileError::Other(format!("EasyMocap {file}: line {}: {reason}", line + 1))
    };
    let lines: Vec<&str> = text.lines().collect();
    let mut storage = Storage::default();
    let mut k = 0;
    while k < lines.len() {
        let line = lines[k];
        let trimmed = line.trim();
        if trimmed.is_empty()
            || trimmed.starts_with('%')
            || trimmed == "---"
            || trimmed.starts_with('#')
        {
            k += 1;
            continue;
        }
        if let Some(rest) = field(line, "names") {
            if let Some(flow) = rest.strip_prefix('[') {
                let body = flow
                    .strip_suffix(']')
                    .ok_or_else(|| fail(k, "names: [ … ] does not close on its line"))?;
                storage.names = body
                    .split(',')
                    .map(unquoted)
                    .filter(|n| !n.is_empty())
                    .collect();
                k += 1;
            } else {
                k += 1;
                while let Some(item) = lines.get(k).and_then(|l| l.trim().strip_prefix('-')) {
                    storage.names.push(unquoted(item));
                    k += 1;
                }
            }
            continue;
        }
        let Some((key, rest)) = trimmed.split_once(':') else {
            return Err(fail(k, "not a `key: value` line"));
        };
        if rest.trim() != "!!opencv-matrix" {
            // A value this reader does not need (a date, a comment …).
            k += 1;
            continue;
        }
        let key = key.trim().to_owned();
        let (mut rows, mut cols, mut data) = (None, None, String::new());
        k += 1;
        while k < lines.len() && lines[k].starts_with([' ', '\t']) {
            let line = lines[k];
            if let Some(v) = field(line, "rows") {
                rows = v.parse::<usize>().ok();
            } else if let Some(v) = field(line, "cols") {
                cols = v.parse::<usize>().ok();
            } else if let Some(v) = field(line, "data") {
                data.push_str(v);
                while !data.contains(']') {
                    k += 1;
                    let more = lines
                        .get(k)
                        .ok_or_else(|| fail(k, "data: [ … ] does not close"))?;
                    data.push(' ');
                    data.push_str(more.trim());
                }
            }
            k += 1;
        }
        let (Some(rows), Some(cols)) = (rows, cols) else {
            return Err(fail(
                k.saturating_sub(1),
                &format!("{key}: rows or cols missing"),
            ));
        };
        let inner = data
            .trim()
            .strip_prefix('[')
            .and_then(|d| d.strip_suffix(']'))
            .ok_or_else(|| fail(k.saturating_sub(1), &format!("{key}: data is not [ … ]")))?;
        let values = inner
            .split(',')
            .map(str::trim)
            .filter(|v| !v.is_empty())
            .map(|v| v.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect::<Option<Vec<f64>>>()
            .ok_or_else(|| {
                fail(
                    k.saturating_sub(1),
                    &format!("{key}: data holds a value that is not a finite number"),
                )
            })?;
        if values.len() != rows.saturating_mul(cols) {
            return Err(fail(
                k.saturating_sub(1),
                &format!("{key}: {} values for {rows} × {cols}", values.len()),
            ));
        }
        storage.matrices.insert(key, (rows, cols, values));
    }
    Ok(storage)
}

impl Storage {
    /// Matrix `key` with `count` values.
    fn matrix(&self, key: &str, count: usize, file: &str) -> Result<&[f64], RigFileError> {
        let (_, _, values) = self
            .matrices
            .get(key)
            .ok_or_else(|| RigFileError::Other(format!("EasyMocap {file}: no matrix {key}")))?;
        if values.len() == count {
            Ok(values)
        } else {
            Err(RigFileError::Other(format!(
                "EasyMocap {file}: {key} has {} values; {count} are needed",
                values.len()
            )))
        }
    }
}

/// Reads EasyMocap's `intri.yml` and `extri.yml` (see the module
/// documentation).
///
/// # Errors
/// A file this reader cannot parse, no `names`, a camera whose matrices
/// are missing or of another size, or one the rig checks refuse; each
/// names the file, the line or the matrix.
pub fn from_easymocap_yml(intri: &str, extri: &str) -> Result<Rig, RigFileError> {
    let intrinsics = parse(intri, "intri.yml")?;
    let extrinsics = parse(extri, "extri.yml")?;
    if intrinsics.names.is_empty() {
        return Err(RigFileError::Other("EasyMocap intri.yml: no names".into()));
    }
    let cameras = intrinsics
        .names
        .iter()
        .map(|name| {
            let k = intrinsics.matrix(&format!("K_{name}"), 9, "intri.yml")?;
            let key = format!("dist_{name}");
            let dist = intrinsics
                .matrices
                .get(&key)
                .map(|(_, _, v)| v.as_slice())
                .ok_or_else(|| RigFileError::Other(format!("EasyMocap intri.yml: no matrix {key}")))?;
            let dist_coeffs = match *dist {
                // Pose2Sim keeps all but the last.
                [k1, k2, p1, p2, _] | [k1, k2, p1, p2] => [k1, k2, p1, p2, 0.0],
                _ => {
                    return Err(RigFileError::Other(format!(
                        "EasyMocap intri.yml: {key} has {} values; 4 or 5 are needed",
                        dist.len()
                    )));
                }
            };
            let r = extrinsics.matrix(&format!("R_{name}"), 3, "extri.yml")?;
            let t = extrinsics.matrix(&format!("T_{name}"), 3, "extri.yml")?;
            let size = |principal: f64| {
                whole_pixels((2.0 * principal).round()).ok_or_else(|| {
                    RigFileError::Other(format!(
                        "EasyMocap intri.yml: K_{name}'s principal point {principal} gives no image size"
                    ))
                })
            };
            Ok(OpenCvCamera {
                name: name.clone(),
                image_size: [size(k[2])?, size(k[5])?],
                camera_matrix: [[k[0], k[1], k[2]], [k[3], k[4], k[5]], [k[6], k[7], k[8]]],
                dist_coeffs,
                rvec: [r[0], r[1], r[2]],
                tvec: [t[0], t[1], t[2]],
            })
        })
        .collect::<Result<Vec<_>, RigFileError>>()?;
    rig_from_opencv(&cameras)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    const INTRI: &str = "%YAML:1.0\n---\nnames:\n  - \"01\"\n  - \"02\"\nK_01: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 1.4e+03, 0., 960.,\n      0., 1.4e+03, 540., 0., 0., 1. ]\ndist_01: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n  data: [ -0.1, 0.02, 0.001, 0., 0.5 ]\nK_02: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 1000., 0., 640., 0., 1000., 360., 0., 0., 1. ]\ndist_02: !!opencv-matrix\n  rows: 5\n  cols: 1\n  dt: d\n  data: [ 0., 0., 0., 0., 0. ]\n";
    const EXTRI: &str = "%YAML:1.0\n---\nnames: [ \"01\", \"02\" ]\nR_01: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [ 0., 0., 0. ]\nRot_01: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\nT_01: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [ 0., 0., 3. ]\nR_02: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [ 0., 1.5707963267948966, 0. ]\nT_02: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [ 0., 0., 3. ]\n";

    #[test]
    fn both_files_read_into_cameras_as_pose2sim_reads_them() {
        let rig = from_easymocap_yml(INTRI, EXTRI).unwrap();
        let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["01", "02"]);
        let first = &rig.cameras[0];
        assert_eq!((first.width_px, first.height_px), (1920, 1080));
        assert!((first.interior.distortion.p1 - 0.001).abs() < 1e-15);
        assert!(
            first.interior.distortion.k3.abs() < 1e-15,
            "the last value is dropped"
        );
        // Camera 01 sits 3 m behind the origin (t = R C = −centre).
        let centre = first.world_from_camera.centre_in_world();
        assert!((centre.coords - nalgebra::Vector3::new(0.0, 0.0, -3.0)).norm() < 1e-12);
        let origin = first.project(&nalgebra::Point3::origin()).unwrap();
        assert!((origin - nalgebra::Point2::new(960.0, 540.0)).norm() < 1e-9);
    }

    #[test]
    fn missing_matrices_and_bad_values_are_named() {
        let no_t = EXTRI.replace("T_02", "X_02");
        let error = from_easymocap_yml(INTRI, &no_t).unwrap_err().to_string();
        assert!(
            error.contains("extri.yml") && error.contains("T_02"),
            "{error}"
        );
        let short = INTRI.replacen("data: [ 1000., 0., 640.,", "data: [ 0., 640.,", 1);
        let error = from_easymocap_yml(&short, EXTRI).unwrap_err().to_string();
        assert!(error.contains("8 values for 3 × 3"), "{error}");
        let open = INTRI.replacen("0., 0., 1. ]\ndist_01", "0., 0., 1.\ndist_01", 1);
        assert!(from_easymocap_yml(&open, EXTRI).is_err());
        let nan = INTRI.replacen("-0.1", "nan", 1);
        assert!(
            from_easymocap_yml(&nan, EXTRI)
                .unwrap_err()
                .to_string()
                .contains("finite")
        );
        assert!(
            from_easymocap_yml("%YAML:1.0\n", EXTRI)
                .unwrap_err()
                .to_string()
                .contains("no names")
        );
    }
}
