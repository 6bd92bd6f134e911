//! Joint angles as OpenSim names and measures them, so that a fit can be set
//! beside OpenSim's inverse kinematics coordinate by coordinate, and the
//! `.mot` files that carry them.
//!
//! ## Coordinates from segment frames
//!
//! OpenSim's full-body gait models (`gait2392`, Hamner 2010, Rajagopal 2015)
//! give every body a frame with `x` forward, `y` up and `z` to the right,
//! aligned with its parent's at zero angles. A bone of [`crate::body`] has
//! other axes (`z` along the bone, `x` to the left), so each OpenSim frame is
//! the bone's frame turned by a constant rotation `A` (the OpenSim axes in the
//! bone's frame at zero angles), and the coordinates follow from the relative
//! rotation of two such frames, `R = R_parentᵀ R_child`, decomposed as the
//! model's joints are defined:
//!
//! | coordinates | joint | decomposition of `R` |
//! |---|---|---|
//! | `pelvis_tilt/list/rotation` | ground → pelvis | `R_z(tilt) R_x(list) R_y(rotation)` |
//! | `pelvis_tx/ty/tz` | ground → pelvis | the pelvis origin in OpenSim's ground (metres) |
//! | `hip_flexion/adduction/rotation_r` | pelvis → femur | `R_z R_x R_y` |
//! | `…_l` | | `R_z R_{−x} R_{−y}` (mirrored) |
//! | `knee_angle_r/l` | femur → tibia | the turn about `z` (negative is flexion) |
//! | `ankle_angle_r/l` | tibia → foot | the turn about the model's oblique ankle axis |
//! | `lumbar_extension/bending/rotation` | pelvis → torso | `R_z R_x R_y` |
//! | `arm_flex/add/rot_r`, `…_l` | torso → humerus | as the hip's |
//! | `elbow_flex_r/l`, `pro_sup_r/l` | humerus → radius | a turn about the elbow axis, then one about the forearm's |
//!
//! "The turn about an axis `a`" of a rotation is its twist about `a`
//! (swing–twist decomposition: from its quaternion `(w, v)`,
//! `2 atan2(v·a, w)`); it is the joint's angle exactly when the rotation is
//! one about `a`, and its closest such angle otherwise (the bodycap foot has a
//! second DOF, for one). The ankle axis (`(∓0.105, ∓0.174, 0.979)` in the
//! tibia's frame) and the elbow's and forearm's are the Hamner 2010 model's,
//! shared with `gait2392`.
//!
//! The ground is OpenSim's `y`-up frame, `x_os = x`, `y_os = z`,
//! `z_os = −y` of this crate's world ([`crate::trc`]'s mapping, reversed).
//! `pelvis_t*` are the pelvis frame's origin, which in these models lies
//! 0.0707 m forward and 0.0661 m above the midpoint of the hip centres for a
//! hip half width of 0.0835 m; the offset is scaled with the fitted hip
//! width.
//!
//! ## `.mot`
//!
//! A header (`name`, `version=1`, `nRows=`, `nColumns=`, `inDegrees=yes`,
//! `endheader`), then a tab-separated table whose first column is `time`.
//! [`read_mot`] reads OpenSim's own (and ours), in degrees or radians.

use std::fmt::Write as _;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use thiserror::Error;

use crate::body::BodyModel;

/// A coordinate of OpenSim's full-body models and how it follows from the
/// bodycap skeleton.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Measure {
    /// Component `index` (0, 1, 2) of a `Z X Y` decomposition of the relative
    /// rotation `parent → child`, times `sign`.
    Euler {
        parent: Segment,
        child: Segment,
        index: usize,
        sign: f64,
    },
    /// The twist of `parent → child` about `axis` (in the parent's OpenSim
    /// frame).
    Twist {
        parent: Segment,
        child: Segment,
        axis: [f64; 3],
    },
    /// The first (`second = false`) or second angle of `parent → child` as a
    /// turn about `first_axis` (parent frame) then one about `second_axis`
    /// (child frame).
    TwoAxes {
        parent: Segment,
        child: Segment,
        first_axis: [f64; 3],
        second_axis: [f64; 3],
        second: bool,
    },
    /// Component `index` of the pelvis origin in OpenSim's ground, metres.
    PelvisTranslation { index: usize },
}

/// A bodycap bone seen as an OpenSim body: the joint, and the OpenSim axes
/// in the joint's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Segment {
    /// OpenSim's ground.
    Ground,
    /// A joint of the bodycap model, with the OpenSim body's axes in it.
    Bone(&'static str, Frame),
}

/// The three kinds of bone axes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Frame {
    /// `Hips`, `Spine`: `x_os = −y`, `y_os = z`, `z_os = −x`.
    Trunk,
    /// Thighs, shanks, upper arms, forearms (`z` down the bone):
    /// `x_os = y`, `y_os = −z`, `z_os = −x`.
    Limb,
    /// Feet (`z` forward along the foot): `x_os = z`, `y_os = y`, `z_os = −x`.
    Foot,
}

impl Frame {
    /// Columns: OpenSim's `x`, `y`, `z` in the bone's frame.
    fn axes(self) -> Matrix3<f64> {
        match self {
            Self::Trunk => Matrix3::new(0.0, 0.0, -1.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
            Self::Limb => Matrix3::new(0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
            Self::Foot => Matrix3::new(0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0),
        }
    }
}

/// OpenSim's ground axes in this crate's world (columns).
fn ground_axes() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
}

const PELVIS: Segment = Segment::Bone("Hips", Frame::Trunk);
const TORSO: Segment = Segment::Bone("Spine", Frame::Trunk);

/// The Hamner 2010 model's ankle axis (right; the left mirrors `x`, `y`).
const ANKLE_AXIS_R: [f64; 3] = [-0.105_013_55, -0.174_022_45, 0.979_126_32];
/// Its elbow axis, in the humerus (right).
const ELBOW_AXIS_R: [f64; 3] = [0.226_046_96, 0.022_269, 0.973_861_83];
/// Its pronation–supination axis, in the ulna (right).
const FOREARM_AXIS_R: [f64; 3] = [0.056_398_03, 0.998_406_46, 0.001_952];

/// Pelvis origin from the midpoint of the hip centres, in the pelvis frame
/// (OpenSim axes), for a hip half width of [`MODEL_HIP_HALF_WIDTH_M`].
const PELVIS_ORIGIN_FROM_HIPS_M: [f64; 3] = [0.0707, 0.0661, 0.0];
/// The generic model's hip half width, metres.
const MODEL_HIP_HALF_WIDTH_M: f64 = 0.0835;

/// The coordinates written, in OpenSim's order and names.
#[allow(
    clippy::too_many_lines,
    reason = "the coordinates read best as one table"
)]
fn coordinates() -> Vec<(String, Measure)> {
    let mut list: Vec<(String, Measure)> = Vec::new();
    let ground_pelvis = |index| Measure::Euler {
        parent: Segment::Ground,
        child: PELVIS,
        index,
        sign: 1.0,
    };
    list.push(("pelvis_tilt".into(), ground_pelvis(0)));
    list.push(("pelvis_list".into(), ground_pelvis(1)));
    list.push(("pelvis_rotation".into(), ground_pelvis(2)));
    for (name, index) in [("pelvis_tx", 0), ("pelvis_ty", 1), ("pelvis_tz", 2)] {
        list.push((name.into(), Measure::PelvisTranslation { index }));
    }
    for (letter, mirror, [thigh, shank, foot]) in [
        ("r", 1.0, ["RightUpLeg", "RightLeg", "RightFoot"]),
        ("l", -1.0, ["LeftUpLeg", "LeftLeg", "LeftFoot"]),
    ] {
        let thigh = Segment::Bone(thigh, Frame::Limb);
        let shank = Segment::Bone(shank, Frame::Limb);
        let foot = Segment::Bone(foot, Frame::Foot);
        for (name, index, sign) in [
            ("hip_flexion", 0, 1.0),
            ("hip_adduction", 1, mirror),
            ("hip_rotation", 2, mirror),
        ] {
            list.push((
                format!("{name}_{letter}"),
                Measure::Euler {
                    parent: PELVIS,
                    child: thigh,
                    index,
                    sign,
                },
            ));
        }
        list.push((
            format!("knee_angle_{letter}"),
            Measure::Twist {
                parent: thigh,
                child: shank,
                axis: [0.0, 0.0, 1.0],
            },
        ));
        list.push((
            format!("ankle_angle_{letter}"),
            Measure::Twist {
                parent: shank,
                child: foot,
                axis: mirrored(ANKLE_AXIS_R, mirror),
            },
        ));
    }
    for (name, index) in [
        ("lumbar_extension", 0),
        ("lumbar_bending", 1),
        ("lumbar_rotation", 2),
    ] {
        list.push((
            name.into(),
            Measure::Euler {
                parent: PELVIS,
                child: TORSO,
                index,
                sign: 1.0,
            },
        ));
    }
    for (letter, mirror, [arm, forearm]) in [
        ("r", 1.0, ["RightArm", "RightForeArm"]),
        ("l", -1.0, ["LeftArm", "LeftForeArm"]),
    ] {
        let arm = Segment::Bone(arm, Frame::Limb);
        let forearm = Segment::Bone(forearm, Frame::Limb);
        for (name, index, sign) in [
            ("arm_flex", 0, 1.0),
            ("arm_add", 1, mirror),
            ("arm_rot", 2, mirror),
        ] {
            list.push((
                format!("{name}_{letter}"),
                Measure::Euler {
                    parent: TORSO,
                    child: arm,
                    index,
                    sign,
                },
            ));
        }
        for (name, second) in [("elbow_flex", false), ("pro_sup", true)] {
            list.push((
                format!("{name}_{letter}"),
                Measure::TwoAxes {
                    parent: arm,
                    child: forearm,
                    first_axis: mirrored(ELBOW_AXIS_R, mirror),
                    second_axis: mirrored(FOREARM_AXIS_R, mirror),
                    second,
                },
            ));
        }
    }
    list
}

/// The left side's axis: `x` and `y` negated, as the models mirror them.
fn mirrored(axis: [f64; 3], mirror: f64) -> [f64; 3] {
    [axis[0] * mirror, axis[1] * mirror, axis[2]]
}

/// OpenSim coordinates of a fitted motion.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// Coordinate names, in column order (without `time`).
    pub names: Vec<String>,
    /// Seconds, per row.
    pub times_s: Vec<f64>,
    /// Per row, per coordinate: degrees, or metres for translations.
    pub rows: Vec<Vec<f64>>,
}

/// Why OpenSim coordinates could not be computed.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum OpenSimError {
    /// The model lacks a bone the coordinates are measured on.
    #[error("the body model has no joint {0:?}, which OpenSim's coordinates are measured on")]
    MissingJoint(String),
    /// A shape or a pose of another length than the model's.
    #[error(transparent)]
    Lengths(#[from] crate::body::PoseLengthError),
}

/// The OpenSim coordinates of `poses` (`frame_time_s` apart) of `model` with
/// `shape`.
///
/// # Errors
/// A model without the standard body's joints, or a shape or pose of
/// another length than the model's.
pub fn motion(
    model: &BodyModel,
    shape: &[f64],
    poses: &[Vec<f64>],
    frame_time_s: f64,
) -> Result<Motion, OpenSimError> {
    let list = coordinates();
    let joint = |segment: Segment| -> Result<Option<(usize, Frame)>, OpenSimError> {
        match segment {
            Segment::Ground => Ok(None),
            Segment::Bone(name, frame) => model
                .joint_index(name)
                .map(|j| Some((j, frame)))
                .ok_or_else(|| OpenSimError::MissingJoint(name.to_owned())),
        }
    };
    let mut resolved = Vec::with_capacity(list.len());
    for (_, measure) in &list {
        let (parent, child) = match *measure {
            Measure::Euler { parent, child, .. }
            | Measure::Twist { parent, child, .. }
            | Measure::TwoAxes { parent, child, .. } => (joint(parent)?, joint(child)?),
            Measure::PelvisTranslation { .. } => (None, joint(PELVIS)?),
        };
        resolved.push((parent, child));
    }
    let hip_half_width = model
        .shape_names
        .iter()
        .position(|n| n == "hips.half_width")
        .and_then(|k| shape.get(k).copied())
        .unwrap_or(MODEL_HIP_HALF_WIDTH_M);
    let ground = ground_axes();
    let rows = poses
        .iter()
        .map(|pose| {
            let posed = model.forward(shape, pose)?;
            let frame_of = |segment: Option<(usize, Frame)>| -> Matrix3<f64> {
                segment.map_or(ground, |(j, frame)| {
                    posed.world_from_joint[j]
                        .rotation
                        .to_rotation_matrix()
                        .into_inner()
                        * frame.axes()
                })
            };
            Ok(list
                .iter()
                .zip(&resolved)
                .map(|((_, measure), &(parent, child))| {
                    let relative = frame_of(parent).transpose() * frame_of(child);
                    match *measure {
                        Measure::Euler { index, sign, .. } => {
                            crate::export::euler_zxy_deg(&relative)[index] * sign
                        }
                        Measure::Twist { axis, .. } => {
                            twist(&relative, &Vector3::from(axis)).to_degrees()
                        }
                        Measure::TwoAxes {
                            first_axis,
                            second_axis,
                            second,
                            ..
                        } => {
                            let (a, b) = two_axes(
                                &relative,
                                &Vector3::from(first_axis),
                                &Vector3::from(second_axis),
                            );
                            if second { b } else { a }.to_degrees()
                        }
                        Measure::PelvisTranslation { index } => {
                            let Some((j, _)) = child else { return 0.0 };
                            let pelvis = frame_of(child);
                            let scale = hip_half_width / MODEL_HIP_HALF_WIDTH_M;
                            let origin = posed.world_from_joint[j].translation.vector
                                + pelvis * Vector3::from(PELVIS_ORIGIN_FROM_HIPS_M) * scale;
                            (ground.transpose() * origin)[index]
                        }
                    }
                })
                .collect())
        })
        .collect::<Result<_, OpenSimError>>()?;
    Ok(Motion {
        names: list.into_iter().map(|(name, _)| name).collect(),
        times_s: (0..poses.len()).map(|k| k as f64 * frame_time_s).collect(),
        rows,
    })
}

/// The twist of `r` about the unit-length `axis`, radians in (−π, π].
fn twist(r: &Matrix3<f64>, axis: &Vector3<f64>) -> f64 {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let axis = axis.try_normalize(1e-12).unwrap_or_else(Vector3::z);
    let along = q.imag().dot(&axis);
    let angle = 2.0 * along.atan2(q.w);
    // q and −q are one rotation: keep the angle in (−π, π].
    if angle > std::f64::consts::PI {
        angle - 2.0 * std::f64::consts::PI
    } else if angle <= -std::f64::consts::PI {
        angle + 2.0 * std::f64::consts::PI
    } else {
        angle
    }
}

/// `(a, b)` with `r ≈ R_first(a) R_second(b)`: `a` turns `second` onto
/// `r · second` about `first` (as far as a turn about `first` can), and `b` is
/// the twist that remains about `second`.
fn two_axes(r: &Matrix3<f64>, first: &Vector3<f64>, second: &Vector3<f64>) -> (f64, f64) {
    let unit = |v: &Vector3<f64>| v.try_normalize(1e-12).unwrap_or_else(Vector3::z);
    let (e, p) = (unit(first), unit(second));
    let moved = r * p;
    // Both projected onto the plane normal to `e`.
    let from = p - e * e.dot(&p);
    let to = moved - e * e.dot(&moved);
    let a = e.dot(&from.cross(&to)).atan2(from.dot(&to));
    let first_turn = Rotation3::from_axis_angle(&nalgebra::Unit::new_unchecked(e), a);
    let rest = first_turn.inverse().into_inner() * r;
    (a, twist(&rest, &p))
}

/// The motion as an OpenSim `.mot` (degrees; translations in metres).
#[must_use]
pub fn to_mot(motion: &Motion, name: &str) -> String {
    let mut text = String::new();
    let _ = writeln!(text, "{name}");
    let _ = writeln!(text, "version=1");
    let _ = writeln!(text, "nRows={}", motion.rows.len());
    let _ = writeln!(text, "nColumns={}", motion.names.len() + 1);
    let _ = writeln!(text, "inDegrees=yes");
    let _ = writeln!(text);
    let _ = writeln!(
        text,
        "Written by bodycap: OpenSim's coordinate names and sign conventions (solver::fit::opensim)."
    );
    let _ = writeln!(text, "endheader");
    let _ = write!(text, "time");
    for name in &motion.names {
        let _ = write!(text, "\t{name}");
    }
    text.push('\n');
    for (time, row) in motion.times_s.iter().zip(&motion.rows) {
        let _ = write!(text, "{time:.6}");
        for value in row {
            let _ = write!(text, "\t{value:.6}");
        }
        text.push('\n');
    }
    text
}

/// Why a `.mot` file could not be read.
#[derive(Debug, Error, PartialEq, Eq)]
#[error(".mot line {line}: {reason}")]
pub struct MotError {
    /// 1-based line.
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

/// Reads a `.mot` (or `.sto`) table: its header up to `endheader`, a column
/// line starting with `time`, then rows of numbers. Angles are returned in
/// degrees (converted when the header says `inDegrees=no`); columns whose
/// name ends in `_tx`, `_ty` or `_tz` are translations and kept as they are.
///
/// # Errors
/// No `endheader` or column line, a row of another width, a value that is
/// not a number.
pub fn read_mot(text: &str) -> Result<Motion, MotError> {
    let mut lines = text.lines().enumerate();
    let mut in_degrees = true;
    let mut found_end = false;
    for (_, line) in lines.by_ref() {
        let line = line.trim();
        if line.eq_ignore_ascii_case("endheader") {
            found_end = true;
            break;
        }
        if let Some(value) = line.strip_prefix("inDegrees=") {
            in_degrees = !value.trim().eq_ignore_ascii_case("no");
        }
    }
    if !found_end {
        return Err(MotError {
            line: 1,
            reason: "no endheader line: not an OpenSim .mot or .sto".into(),
        });
    }
    let Some((header_index, header)) = lines.by_ref().find(|(_, l)| !l.trim().is_empty()) else {
        return Err(MotError {
            line: text.lines().count(),
            reason: "no column line after endheader".into(),
        });
    };
    let columns: Vec<&str> = header.split_whitespace().collect();
    if columns
        .first()
        .is_none_or(|c| !c.eq_ignore_ascii_case("time"))
    {
        return Err(MotError {
            line: header_index + 1,
            reason: format!(
                "the first column is {:?}, expected time",
                columns.first().copied().unwrap_or_default()
            ),
        });
    }
    let names: Vec<String> = columns[1..].iter().map(|s| (*s).to_owned()).collect();
    let translation: Vec<bool> = names
        .iter()
        .map(|n| n.ends_with("_tx") || n.ends_with("_ty") || n.ends_with("_tz"))
        .collect();
    let (mut times_s, mut rows) = (Vec::new(), Vec::new());
    for (index, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let mut values = Vec::with_capacity(columns.len());
        for field in line.split_whitespace() {
            let value: f64 = field.parse().map_err(|_| MotError {
                line: index + 1,
                reason: format!("{field:?} is not a number"),
            })?;
            values.push(value);
        }
        if values.len() != columns.len() {
            return Err(MotError {
                line: index + 1,
                reason: format!("{} values, expected {}", values.len(), columns.len()),
            });
        }
        times_s.push(values[0]);
        rows.push(
            values[1..]
                .iter()
                .zip(&translation)
                .map(|(&v, &t)| if in_degrees || t { v } else { v.to_degrees() })
                .collect(),
        );
    }
    Ok(Motion {
        names,
        times_s,
        rows,
    })
}

/// One coordinate of two motions compared.
#[derive(Clone, Debug, PartialEq)]
pub struct CoordinateComparison {
    /// The coordinate.
    pub name: String,
    /// Rows compared.
    pub rows: usize,
    /// Root mean square of `ours − theirs` (degrees, or metres).
    pub rms: f64,
    /// Largest `|ours − theirs|`.
    pub max: f64,
    /// Mean of `ours − theirs`.
    pub bias: f64,
    /// Pearson's correlation (NaN when either side is constant).
    pub correlation: f64,
}

/// The coordinates `ours` and `theirs` both have, compared over the rows
/// whose times match to within half of `ours`' row spacing (times are
/// matched, not row numbers: OpenSim's IK often starts a row late).
#[must_use]
pub fn compare(ours: &Motion, theirs: &Motion) -> Vec<CoordinateComparison> {
    let spacing = ours
        .times_s
        .windows(2)
        .map(|w| w[1] - w[0])
        .find(|d| *d > 0.0)
        .unwrap_or(1.0);
    // Row pairs by time (both sorted in time as written).
    let mut pairs = Vec::new();
    let mut j = 0;
    for (i, &t) in ours.times_s.iter().enumerate() {
        while j + 1 < theirs.times_s.len()
            && (theirs.times_s[j + 1] - t).abs() <= (theirs.times_s[j] - t).abs()
        {
            j += 1;
        }
        if theirs
            .times_s
            .get(j)
            .is_some_and(|&u| (u - t).abs() <= 0.5 * spacing)
        {
            pairs.push((i, j));
        }
    }
    ours.names
        .iter()
        .enumerate()
        .filter_map(|(a, name)| {
            let b = theirs.names.iter().position(|n| n == name)?;
            let values: Vec<(f64, f64)> = pairs
                .iter()
                .filter_map(|&(i, j)| Some((*ours.rows[i].get(a)?, *theirs.rows[j].get(b)?)))
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            let n = values.len() as f64;
            if values.is_empty() {
                return None;
            }
            let differences: Vec<f64> = values.iter().map(|(x, y)| x - y).collect();
            let bias = differences.iter().sum::<f64>() / n;
            let rms = (differences.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
            let max = differences.iter().fold(0.0_f64, |m, d| m.max(d.abs()));
            let (mx, my) = (
                values.iter().map(|v| v.0).sum::<f64>() / n,
                values.iter().map(|v| v.1).sum::<f64>() / n,
            );
            let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
            for (x, y) in &values {
                sxy += (x - mx) * (y - my);
                sxx += (x - mx) * (x - mx);
                syy += (y - my) * (y - my);
            }
            Some(CoordinateComparison {
                name: name.clone(),
                rows: values.len(),
                rms,
                max,
                bias,
                correlation: sxy / (sxx * syy).sqrt(),
            })
        })
        .collect()
}

/// The comparison as a table, one coordinate a line.
#[must_use]
pub fn comparison_table(comparisons: &[CoordinateComparison]) -> String {
    let mut text = format!(
        "{:<20} {:>6} {:>9} {:>9} {:>9} {:>7}\n",
        "coordinate", "rows", "RMS", "max", "bias", "r"
    );
    for c in comparisons {
        let _ = writeln!(
            text,
            "{:<20} {:>6} {:>9.3} {:>9.3} {:>9.3} {:>7.3}",
            c.name, c.rows, c.rms, c.max, c.bias, c.correlation
        );
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(motion: &Motion, row: usize, name: &str) -> f64 {
        let column = motion
            .names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no {name}"));
        motion.rows[row][column]
    }

    /// The standard body turned to face +x (OpenSim's forward), with `set`
    /// DOFs at the given degrees.
    fn posed(model: &BodyModel, set: &[(&str, f64)]) -> Vec<f64> {
        let mut pose = model.rest_pose();
        if let Some(k) = model.dof_index("Hips.heading") {
            pose[k] = 90_f64.to_radians();
        }
        for (name, deg) in set {
            let k = model
                .dof_index(name)
                .unwrap_or_else(|| panic!("no DOF {name}"));
            pose[k] = deg.to_radians();
        }
        pose
    }

    #[test]
    fn the_rest_pose_facing_forward_is_zero_in_every_angle() {
        let model = BodyModel::standard();
        let pose = posed(&model, &[]);
        let motion =
            motion(&model, &model.standard_shape, &[pose], 0.01).unwrap_or_else(|e| panic!("{e}"));
        for (name, v) in motion.names.iter().zip(&motion.rows[0]) {
            if !name.starts_with("pelvis_t") {
                assert!(v.abs() < 1e-9, "{name} = {v}");
            }
        }
    }

    #[test]
    fn single_joint_motions_read_with_opensims_names_and_signs() {
        let model = BodyModel::standard();
        // Our thigh flexes forward with a negative angle about its x (left)
        // axis; OpenSim's hip flexion is positive forward. Our knee flexes
        // with a positive angle; OpenSim's knee_angle is negative in
        // flexion.
        let cases: &[(&str, f64, &str, f64)] = &[
            ("RightUpLeg.flex", -30.0, "hip_flexion_r", 30.0),
            ("LeftUpLeg.flex", -30.0, "hip_flexion_l", 30.0),
            ("RightLeg.flex", 40.0, "knee_angle_r", -40.0),
            ("LeftLeg.flex", 40.0, "knee_angle_l", -40.0),
            ("Hips.tilt", 10.0, "pelvis_tilt", -10.0),
        ];
        for &(dof, ours, coordinate, theirs) in cases {
            let motion = motion(
                &model,
                &model.standard_shape,
                &[posed(&model, &[(dof, ours)])],
                0.01,
            )
            .unwrap_or_else(|e| panic!("{e}"));
            let found = value(&motion, 0, coordinate);
            assert!(
                (found - theirs).abs() < 1e-6,
                "{dof} {ours}° gave {coordinate} {found}°, expected {theirs}°"
            );
        }
        // An outward turn of either leg is abduction, OpenSim's negative
        // adduction (its left axes are mirrored).
        for (dof, coordinate, outward) in [
            ("RightUpLeg.abduct", "hip_adduction_r", -1.0),
            ("LeftUpLeg.abduct", "hip_adduction_l", 1.0),
        ] {
            let away = motion_of(&model, dof, 15.0 * outward, coordinate);
            assert!(
                (away + 15.0).abs() < 1e-6,
                "{dof} outward → {coordinate} {away}"
            );
        }
    }

    fn motion_of(model: &BodyModel, dof: &str, deg: f64, coordinate: &str) -> f64 {
        let motion = motion(
            model,
            &model.standard_shape,
            &[posed(model, &[(dof, deg)])],
            0.01,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        value(&motion, 0, coordinate)
    }

    #[test]
    fn twists_and_two_axis_turns_recover_their_angles() {
        let axis = Vector3::from(ANKLE_AXIS_R);
        for deg in [-40.0_f64, -5.0, 0.0, 12.0, 35.0] {
            let r =
                Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), deg.to_radians())
                    .into_inner();
            assert!((twist(&r, &axis).to_degrees() - deg).abs() < 1e-9);
        }
        let (e, p) = (Vector3::from(ELBOW_AXIS_R), Vector3::from(FOREARM_AXIS_R));
        for (a, b) in [(30.0_f64, 10.0_f64), (100.0, 70.0), (5.0, -20.0)] {
            let r = (Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(e), a.to_radians())
                * Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(p), b.to_radians()))
            .into_inner();
            let (fa, fb) = two_axes(&r, &e, &p);
            assert!(
                (fa.to_degrees() - a).abs() < 1e-6,
                "{a} → {}",
                fa.to_degrees()
            );
            assert!(
                (fb.to_degrees() - b).abs() < 1e-6,
                "{b} → {}",
                fb.to_degrees()
            );
        }
    }

    #[test]
    fn a_mot_reads_back_and_compares_with_itself_exactly() {
        let model = BodyModel::standard();
        let poses: Vec<Vec<f64>> = (0..20)
            .map(|k| {
                posed(
                    &model,
                    &[
                        ("RightUpLeg.flex", -2.0 * f64::from(k)),
                        ("LeftLeg.flex", 3.0 * f64::from(k)),
                    ],
                )
            })
            .collect();
        let ours = motion(&model, &model.standard_shape, &poses, 1.0 / 60.0)
            .unwrap_or_else(|e| panic!("{e}"));
        let text = to_mot(&ours, "run");
        let read = read_mot(&text).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(read.names, ours.names);
        assert_eq!(read.rows.len(), 20);
        let same = compare(&ours, &read);
        let hip = same
            .iter()
            .find(|c| c.name == "hip_flexion_r")
            .unwrap_or_else(|| panic!("no hip_flexion_r"));
        assert!(
            hip.rms < 1e-5 && (hip.correlation - 1.0).abs() < 1e-9,
            "{hip:?}"
        );
        // A reference that starts a row late and reads 2° more.
        let mut later = read.clone();
        later.times_s.remove(0);
        later.rows.remove(0);
        for row in &mut later.rows {
            row[7] += 2.0;
        }
        let shifted = compare(&ours, &later);
        assert_eq!(shifted[7].rows, 19);
        assert!((shifted[7].bias + 2.0).abs() < 1e-5, "{:?}", shifted[7]);
    }

    #[test]
    fn bad_mot_files_are_errors_with_their_line() {
        assert!(read_mot("no header\n").is_err());
        let error = read_mot("x\nendheader\ntime\ta\n0\t1\n0.1\tone\n")
            .err()
            .unwrap_or_else(|| panic!("accepted"));
        assert_eq!(error.line, 5);
        let narrow = read_mot("endheader\ntime a b\n0 1\n")
            .err()
            .unwrap_or_else(|| panic!("accepted"));
        assert!(narrow.reason.contains("2 values, expected 3"), "{narrow}");
        let radians = read_mot("inDegrees=no\nendheader\ntime knee pelvis_tx\n0 1 1\n")
            .unwrap_or_else(|e| panic!("{e}"));
        assert!((radians.rows[0][0] - 57.295_779_5).abs() < 1e-6);
        assert!((radians.rows[0][1] - 1.0).abs() < 1e-12);
    }
}
