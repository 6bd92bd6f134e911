//! The files of wand calibration tools (easyWand, DLTdv, Argus): wand and
//! background point CSVs, easyWand camera profiles and DLT coefficients.
//! Text in, text out: the command line and the page read the same bytes.
//!
//! ## Pixel origin
//!
//! DLTdv, easyWand and Argus measure `y` up from the image's bottom edge
//! ([`CsvOrigin::BottomLeft`]: `v = height − y`); with
//! [`CsvOrigin::TopLeft`] coordinates are this project's (`v` down from the
//! top pixel's centre). Every function here takes the origin and converts.
//!
//! ## Wand points (`wandPts.csv`)
//!
//! A header row, then one row per frame: `pt1_cam1_X, pt1_cam1_Y, …,
//! pt1_camN_Y, pt2_cam1_X, …, pt2_camN_Y`, pixels, `NaN` (or empty) where a
//! camera did not see an end. The ends are labelled: `pt1` is the same end
//! in every camera.
//!
//! ## Background points (`bkgdPts.csv`)
//!
//! Optionally a header (`cam1_X, cam1_Y, …`), then one row per point:
//! `cam1_X, cam1_Y, …, camN_Y`.
//!
//! ## easyWand camera profile
//!
//! One line per camera, whitespace or comma separated: `camera f w h u0 v0
//! AR k1 k2 t1 t2 k3` — the camera's number, principal distance `f` (px),
//! image size, principal point (px, in the CSV's origin), aspect ratio
//! (`fx / fy`; this crate's affinity `b₁ = AR − 1`), radial `k1 k2 k3` and
//! tangential `t1 t2` on normalised coordinates. Lines starting with `%` or
//! `#` are comments. With the bottom-left origin `y` is mirrored, which
//! flips the sign of the first tangential term (`p₁ = −t1`).
//!
//! ## DLT coefficients (`*_dltCoefs.csv`)
//!
//! Eleven rows, one column per camera: `L1 … L11` of
//! `x = (L1 X + L2 Y + L3 Z + L4) / (L9 X + L10 Y + L11 Z + 1)`,
//! `y = (L5 X + L6 Y + L7 Z + L8) / (L9 X + L10 Y + L11 Z + 1)`, world
//! metres, image pixels in the chosen origin. A DLT has no distortion: it
//! maps to the ideal (undistorted) image positions.

use std::fmt::Write as _;

use nalgebra::{Matrix3, Matrix3x4, Point2, Point3};
use thiserror::Error;

use crate::calibrate::{BarObservations, Calibration, ImageSize};
use crate::camera::{Camera, Distortion, Interior};

/// Where CSV pixel coordinates start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CsvOrigin {
    /// `y` up from the bottom edge (DLTdv, easyWand, Argus).
    #[default]
    BottomLeft,
    /// This project's image coordinates (`v` down from the top pixel's
    /// centre).
    TopLeft,
}

impl CsvOrigin {
    /// This project's image point of a file's `(x, y)`.
    #[must_use]
    pub fn to_image(self, x: f64, y: f64, height_px: u32) -> Point2<f64> {
        match self {
            Self::BottomLeft => Point2::new(x, f64::from(height_px) - y),
            Self::TopLeft => Point2::new(x, y),
        }
    }

    /// A file's `(x, y)` of this project's image point.
    #[must_use]
    pub fn from_image(self, uv: &Point2<f64>, height_px: u32) -> (f64, f64) {
        match self {
            Self::BottomLeft => (uv.x, f64::from(height_px) - uv.y),
            Self::TopLeft => (uv.x, uv.y),
        }
    }
}

/// What is wrong with a file, with its line (from 1).
#[derive(Debug, Error, PartialEq)]
pub enum WandFileError {
    /// The file has no rows.
    #[error("empty file; expected {0}")]
    Empty(&'static str),
    /// The header is not the one expected.
    #[error(
        "line 1: expected the header pt1_cam1_X, pt1_cam1_Y, …, pt2_camN_Y (4 columns per camera, at most {MAX_CAMERAS} cameras), found {columns} columns"
    )]
    Header {
        /// Its columns.
        columns: usize,
    },
    /// A row with a wrong field.
    #[error("line {line}: {reason}")]
    Row {
        /// The line, from 1.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Image sizes given for another number of cameras.
    #[error("{sizes} image sizes for {cameras} cameras: give one for all or one per camera")]
    SizeCount {
        /// Sizes given.
        sizes: usize,
        /// Cameras in the file.
        cameras: usize,
    },
    /// No image size, and no profile that holds one.
    #[error("no image size: give it (WxH), or a camera profile that holds it")]
    NoImageSize,
    /// A profile of another number of cameras than the wand file.
    #[error("the profile has {profile} cameras, the wand points {wand}")]
    ProfileCameras {
        /// Cameras of the profile.
        profile: usize,
        /// Cameras of the wand file.
        wand: usize,
    },
    /// An image size that is not `WxH`.
    #[error("image size {text:?}: expected WxH, e.g. 2560x1600")]
    BadSize {
        /// What was given.
        text: String,
    },
}

/// The most cameras a file may name (columns are checked against it before
/// anything is allocated).
pub const MAX_CAMERAS: usize = 64;

/// One CSV number: `NaN`, empty or missing is `None`.
fn number(field: Option<&str>, line: usize, column: usize) -> Result<Option<f64>, WandFileError> {
    let Some(field) = field.map(str::trim) else {
        return Ok(None);
    };
    if field.is_empty() || field.eq_ignore_ascii_case("nan") {
        return Ok(None);
    }
    let value: f64 = field.parse().map_err(|_| WandFileError::Row {
        line,
        reason: format!("column {}: {field:?} is not a number", column + 1),
    })?;
    if !value.is_finite() {
        return Err(WandFileError::Row {
            line,
            reason: format!("column {}: {field:?} is not finite", column + 1),
        });
    }
    Ok(Some(value))
}

/// The non-empty lines with their numbers (from 1).
fn lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(k, l)| (k + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty())
}

/// One size per camera: one for all, or one each.
fn per_camera(sizes: &[(u32, u32)], cameras: usize) -> Result<Vec<(u32, u32)>, WandFileError> {
    match sizes.len() {
        1 => Ok(vec![sizes[0]; cameras]),
        n if n == cameras => Ok(sizes.to_vec()),
        n => Err(WandFileError::SizeCount { sizes: n, cameras }),
    }
}

/// Reads a wand CSV (module documentation) for cameras of `sizes` (one for
/// all or one per camera); the cameras are named `cam1 …`.
///
/// # Errors
/// A header without `pt1_cam1_X` or not 4 columns per camera, a row of
/// another width, a field that is not a number.
pub fn read_wand_csv(
    text: &str,
    sizes: &[(u32, u32)],
    origin: CsvOrigin,
) -> Result<BarObservations, WandFileError> {
    let mut rows = lines(text);
    let (_, header) = rows
        .next()
        .ok_or(WandFileError::Empty("a header pt1_cam1_X, …"))?;
    let columns = header.split(',').count();
    if columns % 4 != 0
        || columns / 4 > MAX_CAMERAS
        || !header.to_ascii_lowercase().contains("pt1_cam1_x")
    {
        return Err(WandFileError::Header { columns });
    }
    let camera_count = columns / 4;
    let sizes = per_camera(sizes, camera_count)?;
    let cameras: Vec<ImageSize> = sizes
        .iter()
        .enumerate()
        .map(|(k, &(width_px, height_px))| ImageSize {
            name: format!("cam{}", k + 1),
            width_px,
            height_px,
        })
        .collect();
    let mut frames = Vec::new();
    for (line, row) in rows {
        let fields: Vec<&str> = row.split(',').collect();
        if fields.len() != columns {
            return Err(WandFileError::Row {
                line,
                reason: format!("{} columns, the header has {columns}", fields.len()),
            });
        }
        let mut views = Vec::with_capacity(camera_count);
        for (camera, &(_, height_px)) in sizes.iter().enumerate() {
            let mut ends = [None, None];
            for (end, slot) in ends.iter_mut().enumerate() {
                let column = end * 2 * camera_count + 2 * camera;
                let x = number(fields.get(column).copied(), line, column)?;
                let y = number(fields.get(column + 1).copied(), line, column + 1)?;
                *slot = x.zip(y).map(|(x, y)| origin.to_image(x, y, height_px));
            }
            views.push(match ends {
                [Some(a), Some(b)] => Some([a, b]),
                _ => None,
            });
        }
        frames.push(views);
    }
    Ok(BarObservations {
        cameras,
        frames,
        tie_points: Vec::new(),
        ends_labelled: true,
    })
}

/// Reads a point CSV (`cam1_X, cam1_Y, …`), one row per point.
///
/// # Errors
/// A row of another width than two per camera, a field that is not a
/// number.
pub fn read_points_csv(
    text: &str,
    cameras: &[ImageSize],
    origin: CsvOrigin,
) -> Result<Vec<Vec<Option<Point2<f64>>>>, WandFileError> {
    let mut points = Vec::new();
    for (line, row) in lines(text) {
        if row.to_ascii_lowercase().contains("cam1_x") {
            continue;
        }
        let fields: Vec<&str> = row.split(',').collect();
        if fields.len() != 2 * cameras.len() {
            return Err(WandFileError::Row {
                line,
                reason: format!(
                    "{} columns for {} cameras (cam1_X, cam1_Y, …)",
                    fields.len(),
                    cameras.len()
                ),
            });
        }
        let mut views = Vec::with_capacity(cameras.len());
        for (camera, size) in cameras.iter().enumerate() {
            let x = number(fields.get(2 * camera).copied(), line, 2 * camera)?;
            let y = number(fields.get(2 * camera + 1).copied(), line, 2 * camera + 1)?;
            views.push(x.zip(y).map(|(x, y)| origin.to_image(x, y, size.height_px)));
        }
        points.push(views);
    }
    Ok(points)
}

/// A coordinate for a CSV field (`NaN` for none).
fn field(value: Option<f64>) -> String {
    value.map_or_else(|| "NaN".to_owned(), |v| format!("{v:.4}"))
}

/// Writes a wand CSV (module documentation) of `frames` (per frame, per
/// camera `[pt1, pt2]`, or `None`).
#[must_use]
pub fn write_wand_csv(
    cameras: &[ImageSize],
    frames: &[Vec<Option<[Point2<f64>; 2]>>],
    origin: CsvOrigin,
) -> String {
    let mut text = String::new();
    let header: Vec<String> = (1..=2)
        .flat_map(|pt| {
            (1..=cameras.len())
                .flat_map(move |cam| [format!("pt{pt}_cam{cam}_X"), format!("pt{pt}_cam{cam}_Y")])
        })
        .collect();
    let _ = writeln!(text, "{}", header.join(","));
    for views in frames {
        let mut fields = Vec::with_capacity(4 * cameras.len());
        for end in 0..2 {
            for (camera, size) in cameras.iter().enumerate() {
                let xy = views
                    .get(camera)
                    .copied()
                    .flatten()
                    .map(|v| origin.from_image(&v[end], size.height_px));
                fields.push(field(xy.map(|p| p.0)));
                fields.push(field(xy.map(|p| p.1)));
            }
        }
        let _ = writeln!(text, "{}", fields.join(","));
    }
    text
}

/// Writes a point CSV (`cam1_X, cam1_Y, …` with that header).
#[must_use]
pub fn write_points_csv(
    cameras: &[ImageSize],
    points: &[Vec<Option<Point2<f64>>>],
    origin: CsvOrigin,
) -> String {
    let mut text = String::new();
    let header: Vec<String> = (1..=cameras.len())
        .flat_map(|cam| [format!("cam{cam}_X"), format!("cam{cam}_Y")])
        .collect();
    let _ = writeln!(text, "{}", header.join(","));
    for views in points {
        let fields: Vec<String> = cameras
            .iter()
            .enumerate()
            .flat_map(|(camera, size)| {
                let xy = views
                    .get(camera)
                    .copied()
                    .flatten()
                    .map(|uv| origin.from_image(&uv, size.height_px));
                [field(xy.map(|p| p.0)), field(xy.map(|p| p.1))]
            })
            .collect();
        let _ = writeln!(text, "{}", fields.join(","));
    }
    text
}

/// One camera of an easyWand profile: its image size and interior.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileCamera {
    /// The camera's number in the profile.
    pub number: u32,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// The interior orientation, this project's conventions.
    pub interior: Interior,
}

/// Reads an easyWand camera profile (module documentation), cameras in the
/// file's order.
///
/// # Errors
/// A line without its 12 numbers, a size that is not a positive whole
/// number, a principal distance that is not positive.
pub fn read_easywand_profile(
    text: &str,
    origin: CsvOrigin,
) -> Result<Vec<ProfileCamera>, WandFileError> {
    let mut cameras = Vec::new();
    for (line, row) in lines(text) {
        let row = row.trim();
        if row.starts_with('%') || row.starts_with('#') {
            continue;
        }
        let values: Vec<&str> = row
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        if values.len() != 12 {
            return Err(WandFileError::Row {
                line,
                reason: format!(
                    "{} values; a profile line is `camera f w h u0 v0 AR k1 k2 t1 t2 k3` (12)",
                    values.len()
                ),
            });
        }
        let mut numbers = [0.0; 12];
        for (k, (slot, value)) in numbers.iter_mut().zip(&values).enumerate() {
            *slot = number(Some(value), line, k)?.ok_or_else(|| WandFileError::Row {
                line,
                reason: format!("value {} is missing", k + 1),
            })?;
        }
        if cameras.len() >= MAX_CAMERAS {
            return Err(WandFileError::Row {
                line,
                reason: format!("more than {MAX_CAMERAS} cameras"),
            });
        }
        let whole = |k: usize, what: &str| -> Result<u32, WandFileError> {
            let v = numbers[k];
            if v >= 1.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0 {
                Ok(v as u32)
            } else {
                Err(WandFileError::Row {
                    line,
                    reason: format!("{what} {v} is not a positive whole number"),
                })
            }
        };
        let number_of_camera = whole(0, "camera number")?;
        let (width_px, height_px) = (whole(2, "width")?, whole(3, "height")?);
        let [_, f, _, _, u0, v0, aspect, k1, k2, t1, t2, k3] = numbers;
        if !(f > 0.0 && aspect > 0.0) {
            return Err(WandFileError::Row {
                line,
                reason: format!(
                    "principal distance {f} and aspect ratio {aspect} must be positive"
                ),
            });
        }
        let p1 = match origin {
            CsvOrigin::BottomLeft => -t1,
            CsvOrigin::TopLeft => t1,
        };
        cameras.push(ProfileCamera {
            number: number_of_camera,
            width_px,
            height_px,
            interior: Interior {
                principal_distance_px: f,
                principal_point_px: origin.to_image(u0, v0, height_px),
                distortion: Distortion {
                    k1,
                    k2,
                    k3,
                    p1,
                    p2: t2,
                },
                affinity: aspect - 1.0,
                shear: 0.0,
            },
        });
    }
    if cameras.is_empty() {
        return Err(WandFileError::Empty(
            "a line `camera f w h u0 v0 AR k1 k2 t1 t2 k3` per camera",
        ));
    }
    Ok(cameras)
}

/// Writes an easyWand camera profile (module documentation) of `cameras`
/// (numbered from 1).
#[must_use]
pub fn write_easywand_profile(cameras: &[Camera], origin: CsvOrigin) -> String {
    let mut text = String::from("% camera f w h u0 v0 AR k1 k2 t1 t2 k3\n");
    for (k, camera) in cameras.iter().enumerate() {
        let interior = &camera.interior;
        let (u0, v0) = origin.from_image(&interior.principal_point_px, camera.height_px);
        let t1 = match origin {
            CsvOrigin::BottomLeft => -interior.distortion.p1,
            CsvOrigin::TopLeft => interior.distortion.p1,
        };
        let _ = writeln!(
            text,
            "{} {:.6} {} {} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
            k + 1,
            interior.principal_distance_px,
            camera.width_px,
            camera.height_px,
            u0,
            v0,
            1.0 + interior.affinity,
            interior.distortion.k1,
            interior.distortion.k2,
            t1,
            interior.distortion.p2,
            interior.distortion.k3
        );
    }
    text
}

/// What a text file of a wand calibration is, by its content.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WandFileKind {
    /// Wand points (`pt1_cam1_X, …` header).
    WandPoints,
    /// Background points (`cam1_X, …` header, or rows of an even number of
    /// numbers).
    BackgroundPoints,
    /// An easyWand camera profile (rows of 12 numbers, `%` comments).
    Profile,
    /// None of these.
    Other,
}

/// The kind of `text` (see [`WandFileKind`]): the first line that is not a
/// comment decides.
#[must_use]
pub fn kind_of(text: &str) -> WandFileKind {
    let Some((_, first)) = lines(text).find(|(_, l)| {
        let l = l.trim();
        !(l.starts_with('%') || l.starts_with('#'))
    }) else {
        return WandFileKind::Other;
    };
    let lower = first.to_ascii_lowercase();
    if lower.contains("pt1_cam1_x") {
        return WandFileKind::WandPoints;
    }
    if lower.contains("cam1_x") {
        return WandFileKind::BackgroundPoints;
    }
    let commas = first.split(',').count();
    let words = first.split_whitespace().count();
    if words == 12 || (commas == 12 && words <= 1) {
        return WandFileKind::Profile;
    }
    if commas >= 4 && commas % 2 == 0 {
        return WandFileKind::BackgroundPoints;
    }
    WandFileKind::Other
}

/// A wand calibration's inputs read from its files.
#[derive(Clone, Debug, PartialEq)]
pub struct WandInput {
    /// The wand frames and background points.
    pub observations: BarObservations,
    /// The profile's interiors, where one was given.
    pub known_interiors: Option<Vec<Interior>>,
}

/// Reads a wand calibration from its files' texts: the wand points, the
/// background points and an easyWand profile where given; the image sizes
/// from `image_sizes` (one for all or one per camera) or, when that is
/// empty, from the profile.
///
/// # Errors
/// Any file's own error, no image size, or a profile of another camera
/// count than the wand points.
pub fn read_wand_input(
    wand_csv: &str,
    background_csv: Option<&str>,
    profile: Option<&str>,
    image_sizes: &[(u32, u32)],
    origin: CsvOrigin,
) -> Result<WandInput, WandFileError> {
    let profile = profile
        .map(|text| read_easywand_profile(text, origin))
        .transpose()?;
    let sizes: Vec<(u32, u32)> = if image_sizes.is_empty() {
        profile
            .as_ref()
            .map(|p| p.iter().map(|c| (c.width_px, c.height_px)).collect())
            .ok_or(WandFileError::NoImageSize)?
    } else {
        image_sizes.to_vec()
    };
    let mut observations = read_wand_csv(wand_csv, &sizes, origin)?;
    if let Some(profile) = &profile
        && profile.len() != observations.cameras.len()
    {
        return Err(WandFileError::ProfileCameras {
            profile: profile.len(),
            wand: observations.cameras.len(),
        });
    }
    if let Some(text) = background_csv {
        observations.tie_points = read_points_csv(text, &observations.cameras, origin)?;
    }
    Ok(WandInput {
        observations,
        known_interiors: profile.map(|p| p.into_iter().map(|c| c.interior).collect()),
    })
}

/// Parses `WxH` (e.g. `2560x1600`).
///
/// # Errors
/// Not two positive whole numbers around an `x`.
pub fn parse_image_size(text: &str) -> Result<(u32, u32), WandFileError> {
    let bad = || WandFileError::BadSize {
        text: text.to_owned(),
    };
    let (w, h) = text.trim().split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if w == 0 || h == 0 {
        return Err(bad());
    }
    Ok((w, h))
}

/// The cameras for a DLT export: as given, unless the world origin lies on
/// a camera's focal plane (the first camera's frame puts it at its centre),
/// where a DLT is undefined — then moved so that `fallback_origin` is the
/// origin, which is returned.
#[must_use]
pub fn dlt_cameras(
    cameras: &[Camera],
    fallback_origin: Option<Point3<f64>>,
) -> (Vec<Camera>, Option<Point3<f64>>) {
    let origin = Point3::origin();
    let defined = cameras
        .iter()
        .all(|c| c.point_in_camera(&origin).z.abs() > DLT_MIN_DEPTH_M);
    match fallback_origin {
        Some(centre) if !defined => (
            cameras
                .iter()
                .map(|camera| {
                    let mut moved = camera.clone();
                    moved.world_from_camera.0.translation.vector -= centre.coords;
                    moved
                })
                .collect(),
            Some(centre),
        ),
        _ => (cameras.to_vec(), None),
    }
}

/// The DLT coefficient file of `calibration` ([`write_dlt_csv`]), its world
/// frame moved to the wand's mean position where the origin lies on a
/// camera's focal plane ([`dlt_cameras`]); with the position moved to, if
/// the frame was moved.
///
/// # Errors
/// As [`write_dlt_csv`].
pub fn calibration_dlt_csv(
    calibration: &Calibration,
    origin: CsvOrigin,
) -> Result<(String, Option<Point3<f64>>), String> {
    let (cameras, moved_to) = dlt_cameras(&calibration.cameras, calibration.wand_centre());
    Ok((write_dlt_csv(&cameras, origin)?, moved_to))
}

/// A world origin nearer than this to a camera's focal plane, metres, makes
/// its DLT ill-defined.
const DLT_MIN_DEPTH_M: f64 = 1e-3;

/// The 11 DLT coefficients of `camera` in the pixel `origin` (module
/// documentation): its ideal pinhole (distortion left out) `P = K [Rᵀ |
/// −Rᵀ t]`, scaled so that its last element is 1; `None` where that element
/// is zero (the world origin on the camera's focal plane).
#[must_use]
pub fn dlt_coefficients(camera: &Camera, origin: CsvOrigin) -> Option<[f64; 11]> {
    let interior = &camera.interior;
    let c = interior.principal_distance_px;
    let (u0, v0) = (interior.principal_point_px.x, interior.principal_point_px.y);
    // u = u₀ + c ((1 + b₁) x + b₂ y), v = v₀ + c y.
    let k = Matrix3::new(
        c * (1.0 + interior.affinity),
        c * interior.shear,
        u0,
        0.0,
        c,
        v0,
        0.0,
        0.0,
        1.0,
    );
    let flip = match origin {
        CsvOrigin::BottomLeft => Matrix3::new(
            1.0,
            0.0,
            0.0,
            0.0,
            -1.0,
            f64::from(camera.height_px),
            0.0,
            0.0,
            1.0,
        ),
        CsvOrigin::TopLeft => Matrix3::identity(),
    };
    let camera_from_world = camera.world_from_camera.0.inverse();
    let mut extrinsic = Matrix3x4::zeros();
    extrinsic
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(camera_from_world.rotation.to_rotation_matrix().matrix());
    extrinsic.set_column(3, &camera_from_world.translation.vector);
    let p = flip * k * extrinsic;
    let last = p[(2, 3)];
    if last.abs() < f64::EPSILON || !last.is_finite() {
        return None;
    }
    let p = p / last;
    Some([
        p[(0, 0)],
        p[(0, 1)],
        p[(0, 2)],
        p[(0, 3)],
        p[(1, 0)],
        p[(1, 1)],
        p[(1, 2)],
        p[(1, 3)],
        p[(2, 0)],
        p[(2, 1)],
        p[(2, 2)],
    ])
}

/// The DLT coefficient file of `cameras`: 11 rows, a column per camera.
///
/// # Errors
/// The name of a camera whose DLT is undefined (see [`dlt_coefficients`]).
pub fn write_dlt_csv(cameras: &[Camera], origin: CsvOrigin) -> Result<String, String> {
    let columns: Vec<[f64; 11]> = cameras
        .iter()
        .map(|camera| {
            dlt_coefficients(camera, origin).ok_or_else(|| {
                format!(
                    "{}: the world origin lies on its focal plane, so its DLT is undefined",
                    camera.name
                )
            })
        })
        .collect::<Result<_, _>>()?;
    let mut text = String::new();
    for row in 0..11 {
        let fields: Vec<String> = columns.iter().map(|c| format!("{:.10e}", c[row])).collect();
        let _ = writeln!(text, "{}", fields.join(","));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::synth::field::{FieldWandSettings, field_wand};

    #[test]
    fn wand_and_point_csvs_read_back_what_was_written() {
        let wand = field_wand(&FieldWandSettings {
            frames: 30,
            background_points: 20,
            ..FieldWandSettings::default()
        });
        let sizes: Vec<ImageSize> = wand.cameras.iter().map(ImageSize::from).collect();
        for origin in [CsvOrigin::BottomLeft, CsvOrigin::TopLeft] {
            let text = write_wand_csv(&sizes, &wand.frames, origin);
            let back = read_wand_csv(&text, &[(2560, 1600)], origin).expect("reads");
            assert_eq!(back.frames.len(), wand.frames.len());
            assert!(back.ends_labelled);
            for (a, b) in back
                .frames
                .iter()
                .flatten()
                .zip(wand.frames.iter().flatten())
            {
                assert_eq!(a.is_some(), b.is_some());
                if let (Some(a), Some(b)) = (a, b) {
                    assert!((a[0] - b[0]).norm() < 1e-3 && (a[1] - b[1]).norm() < 1e-3);
                }
            }
            let text = write_points_csv(&sizes, &wand.tie_points, origin);
            let back = read_points_csv(&text, &sizes, origin).expect("reads");
            assert_eq!(back.len(), wand.tie_points.len());
            for (a, b) in back.iter().flatten().zip(wand.tie_points.iter().flatten()) {
                assert_eq!(a.is_some(), b.is_some());
                if let (Some(a), Some(b)) = (a, b) {
                    assert!((a - b).norm() < 1e-3);
                }
            }
        }
    }

    #[test]
    fn bad_csvs_name_the_line() {
        let sizes = [(640, 480)];
        assert_eq!(
            read_wand_csv("", &sizes, CsvOrigin::BottomLeft),
            Err(WandFileError::Empty("a header pt1_cam1_X, …"))
        );
        assert!(matches!(
            read_wand_csv("x,y\n1,2\n", &sizes, CsvOrigin::BottomLeft),
            Err(WandFileError::Header { .. })
        ));
        let header = "pt1_cam1_X,pt1_cam1_Y,pt1_cam2_X,pt1_cam2_Y,pt2_cam1_X,pt2_cam1_Y,pt2_cam2_X,pt2_cam2_Y";
        let error = read_wand_csv(
            &format!("{header}\n1,2,3,4,5,6,7,8\n1,2,abc,4,5,6,7,8\n"),
            &sizes,
            CsvOrigin::BottomLeft,
        )
        .expect_err("abc");
        assert!(
            error.to_string().contains("line 3") && error.to_string().contains("abc"),
            "{error}"
        );
        let error = read_wand_csv(&format!("{header}\n1,2,3\n"), &sizes, CsvOrigin::BottomLeft)
            .expect_err("short");
        assert!(error.to_string().contains("line 2"), "{error}");
        let error = read_wand_csv(
            &format!("{header}\n1,inf,3,4,5,6,7,8\n"),
            &sizes,
            CsvOrigin::BottomLeft,
        )
        .expect_err("inf");
        assert!(error.to_string().contains("not finite"), "{error}");
        // NaN rows are frames nobody saw.
        let read = read_wand_csv(
            &format!("{header}\nNaN,NaN,NaN,NaN,NaN,NaN,NaN,NaN\n"),
            &sizes,
            CsvOrigin::BottomLeft,
        )
        .expect("NaN row");
        assert_eq!(read.frames, vec![vec![None, None]]);
        // A column count beyond the camera limit is refused before any row.
        let wide = vec!["pt1_cam1_X"; 4 * (MAX_CAMERAS + 1)].join(",");
        assert!(matches!(
            read_wand_csv(&wide, &sizes, CsvOrigin::BottomLeft),
            Err(WandFileError::Header { .. })
        ));
    }

    #[test]
    fn an_easywand_profile_gives_the_interiors() {
        let text = "% easyWand profile\n1 2000 2560 1600 1280 790 1 -0.15 0.1 0.001 0.002 0\n2,2100,2560,1600,1275,805,1,-0.14,0.09,0,0,0.01\n";
        let cameras = read_easywand_profile(text, CsvOrigin::BottomLeft).expect("profile");
        assert_eq!(cameras.len(), 2);
        assert_eq!(cameras[0].number, 1);
        let first = &cameras[0].interior;
        assert!((first.principal_distance_px - 2000.0).abs() < 1e-12);
        assert!((first.principal_point_px.y - 810.0).abs() < 1e-12);
        assert!((first.distortion.k1 + 0.15).abs() < 1e-12);
        assert!((first.distortion.p1 + 0.001).abs() < 1e-12);
        assert!((cameras[1].interior.distortion.k3 - 0.01).abs() < 1e-12);
        assert!(read_easywand_profile("1 2000 2560\n", CsvOrigin::BottomLeft).is_err());
        assert!(
            read_easywand_profile(
                "1 -2000 2560 1600 1280 790 1 0 0 0 0 0\n",
                CsvOrigin::BottomLeft
            )
            .is_err()
        );
        assert!(read_easywand_profile("% nothing\n", CsvOrigin::BottomLeft).is_err());
        // What is written reads back.
        let wand = field_wand(&FieldWandSettings::default());
        let written = write_easywand_profile(&wand.cameras, CsvOrigin::BottomLeft);
        let back = read_easywand_profile(&written, CsvOrigin::BottomLeft).expect("reads");
        for (a, b) in back.iter().zip(&wand.cameras) {
            assert_eq!((a.width_px, a.height_px), (b.width_px, b.height_px));
            assert!((a.interior.principal_point_px - b.interior.principal_point_px).norm() < 1e-5);
            assert!((a.interior.distortion.k1 - b.interior.distortion.k1).abs() < 1e-8);
        }
    }

    #[test]
    fn the_profile_mirror_flips_the_first_tangential_term() {
        // A point projected with the mirrored profile and mirrored back lands
        // where the profile's own convention puts it.
        let line = "1 2000 2560 1600 1280 790 1 -0.15 0.1 0.002 0.003 0\n";
        let bottom = read_easywand_profile(line, CsvOrigin::BottomLeft).expect("profile");
        let top = read_easywand_profile(line, CsvOrigin::TopLeft).expect("profile");
        let project = |interior: &Interior, x: f64, y: f64| {
            let (xd, yd) = interior.distortion.apply(x, y);
            (
                interior.principal_point_px.x + interior.principal_distance_px * xd,
                interior.principal_point_px.y + interior.principal_distance_px * yd,
            )
        };
        // The file's y axis is up: its point (x, y) is ours (x, −y).
        let (u_top, v_top) = project(&top[0].interior, 0.3, 0.2);
        let (u_bottom, v_bottom) = project(&bottom[0].interior, 0.3, -0.2);
        assert!((u_top - u_bottom).abs() < 1e-9);
        assert!(
            (v_top - (1600.0 - v_bottom)).abs() < 1e-9,
            "{v_top} vs {v_bottom}"
        );
    }

    #[test]
    fn files_are_told_apart_and_read_together() {
        let wand = field_wand(&FieldWandSettings {
            frames: 40,
            background_points: 30,
            ..FieldWandSettings::default()
        });
        let sizes: Vec<ImageSize> = wand.cameras.iter().map(ImageSize::from).collect();
        let origin = CsvOrigin::BottomLeft;
        let wand_csv = write_wand_csv(&sizes, &wand.frames, origin);
        let points_csv = write_points_csv(&sizes, &wand.tie_points, origin);
        let profile = write_easywand_profile(&wand.cameras, origin);
        assert_eq!(kind_of(&wand_csv), WandFileKind::WandPoints);
        assert_eq!(kind_of(&points_csv), WandFileKind::BackgroundPoints);
        assert_eq!(kind_of(&profile), WandFileKind::Profile);
        assert_eq!(kind_of("{\"format\": 1}"), WandFileKind::Other);
        assert_eq!(kind_of(""), WandFileKind::Other);
        // The sizes come from the profile.
        let input = read_wand_input(&wand_csv, Some(&points_csv), Some(&profile), &[], origin)
            .expect("reads");
        assert_eq!(input.observations.cameras[0].width_px, 2560);
        assert_eq!(input.observations.tie_points.len(), 30);
        assert_eq!(input.known_interiors.as_ref().map(Vec::len), Some(4));
        // Without a profile they must be given.
        assert!(matches!(
            read_wand_input(&wand_csv, None, None, &[], origin),
            Err(WandFileError::NoImageSize)
        ));
        assert_eq!(parse_image_size(" 2560x1600 "), Ok((2560, 1600)));
        assert!(parse_image_size("2560").is_err() && parse_image_size("0x5").is_err());
        // A DLT of the first camera's frame is moved to the fallback origin.
        let first = wand.cameras[0].world_from_camera.0.inverse();
        let in_first: Vec<Camera> = wand
            .cameras
            .iter()
            .map(|c| {
                let mut moved = c.clone();
                moved.world_from_camera.0 = first * c.world_from_camera.0;
                moved
            })
            .collect();
        assert!(write_dlt_csv(&in_first, origin).is_err());
        let (moved, shift) = dlt_cameras(&in_first, Some(Point3::new(0.0, 0.0, 0.8)));
        assert!(shift.is_some() && write_dlt_csv(&moved, origin).is_ok());
        let (same, shift) = dlt_cameras(&wand.cameras, Some(Point3::origin()));
        assert!(shift.is_none() && same == wand.cameras);
    }

    #[test]
    fn dlt_coefficients_project_as_the_ideal_camera() {
        let wand = field_wand(&FieldWandSettings::default());
        let text = write_dlt_csv(&wand.cameras, CsvOrigin::BottomLeft).expect("dlt");
        let rows: Vec<Vec<f64>> = text
            .lines()
            .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
            .collect();
        assert_eq!(rows.len(), 11);
        for (k, camera) in wand.cameras.iter().enumerate() {
            let l: Vec<f64> = rows.iter().map(|r| r[k]).collect();
            let mut ideal = camera.clone();
            ideal.interior.distortion = Distortion::NONE;
            let point = Point3::new(0.1, -0.2, 1.1);
            let uv = ideal.project(&point).expect("in front");
            let w = l[8] * point.x + l[9] * point.y + l[10] * point.z + 1.0;
            let x = (l[0] * point.x + l[1] * point.y + l[2] * point.z + l[3]) / w;
            let y = (l[4] * point.x + l[5] * point.y + l[6] * point.z + l[7]) / w;
            assert!((x - uv.x).abs() < 1e-6, "{x} vs {}", uv.x);
            assert!((y - (1600.0 - uv.y)).abs() < 1e-6, "{y} vs {}", uv.y);
        }
    }
}
