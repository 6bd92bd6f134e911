//! BVH motion files: the skeleton hierarchy and its motion (Biovision
//! hierarchy, as written by the CMU motion capture database, Blender,
//! `MotionBuilder`).
//!
//! A BVH file has a `HIERARCHY` of joints — each with an `OFFSET` from its
//! parent and `CHANNELS` (positions and Euler rotations, in degrees, in the
//! order listed) — and a `MOTION` block of one line of channel values per
//! frame. A joint's transform relative to its parent is
//!
//! ```text
//! T = Translate(offset + position channels) · R₁(θ₁) · R₂(θ₂) · R₃(θ₃)
//! ```
//!
//! with the rotations in the order the channels list them, and the world
//! transform is the product from the root down. BVH frames are `y` up; this
//! module returns positions in this crate's world frame, `z` up
//! (`(x, y, z)_bvh → (x, −z, y)`), in metres after multiplying by
//! [`Motion::metres_per_unit`].

use nalgebra::{Matrix4, Point3, Rotation3, Translation3, Vector3};
use thiserror::Error;

/// The CMU database's unit, metres: `(1 / 0.45) · 2.54 / 100`.
pub const CMU_METRES_PER_UNIT: f64 = 2.54 / 45.0;

/// Why a BVH file could not be read.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("BVH line {line}: {reason}")]
pub struct BvhError {
    /// 1-based line.
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

/// One channel of a joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// Translation along x.
    XPosition,
    /// Translation along y.
    YPosition,
    /// Translation along z.
    ZPosition,
    /// Rotation about x, degrees.
    XRotation,
    /// Rotation about y, degrees.
    YRotation,
    /// Rotation about z, degrees.
    ZRotation,
}

/// One joint of the hierarchy.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Its name (`Hips`, `LeftUpLeg`, …); end sites are named after their
    /// parent with "_end".
    pub name: String,
    /// Index of its parent, `None` for the root.
    pub parent: Option<usize>,
    /// Offset from the parent, BVH units.
    pub offset: Vector3<f64>,
    /// Its channels.
    pub channels: Vec<Channel>,
    /// Index of its first channel in a frame's values.
    pub first_channel: usize,
}

/// A skeleton and its motion.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// Joints in file order (parents before children).
    pub joints: Vec<Joint>,
    /// Time per frame, seconds.
    pub frame_time_s: f64,
    /// Channel values per frame.
    pub frames: Vec<Vec<f64>>,
    /// Scale from BVH units to metres.
    pub metres_per_unit: f64,
}

/// The words of a BVH file with their line numbers.
struct Tokens<'a> {
    words: Box<dyn Iterator<Item = (usize, &'a str)> + 'a>,
    line: usize,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str) -> Self {
        let words = text
            .lines()
            .enumerate()
            .flat_map(|(line, content)| content.split_whitespace().map(move |w| (line + 1, w)));
        Self {
            words: Box::new(words),
            line: 1,
        }
    }

    fn error(&self, reason: String) -> BvhError {
        BvhError {
            line: self.line,
            reason,
        }
    }

    /// The next word; `what` names it in the error when the file ends.
    fn word(&mut self, what: &str) -> Result<&'a str, BvhError> {
        let (line, word) = self
            .words
            .next()
            .ok_or_else(|| self.error(format!("the file ends; expected {what}")))?;
        self.line = line;
        Ok(word)
    }

    fn expect(&mut self, keyword: &str) -> Result<(), BvhError> {
        let word = self.word(keyword)?;
        if word == keyword {
            Ok(())
        } else {
            Err(self.error(format!("{word:?}, expected {keyword}")))
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, BvhError> {
        let word = self.word(what)?;
        word.parse::<f64>()
            .map_err(|e| self.error(format!("{what}: {word:?}: {e}")))
    }
}

impl Motion {
    /// Parses BVH text; `metres_per_unit` scales its lengths
    /// ([`CMU_METRES_PER_UNIT`] for the CMU database).
    pub fn parse(text: &str, metres_per_unit: f64) -> Result<Self, BvhError> {
        let mut tokens = Tokens::new(text);
        tokens.expect("HIERARCHY")?;
        let mut joints: Vec<Joint> = Vec::new();
        let mut stack: Vec<usize> = Vec::new();
        let mut channel_count = 0;
        loop {
            match tokens.word("a joint or MOTION")? {
                kind @ ("ROOT" | "JOINT" | "End") => {
                    if joints.len() >= MAX_JOINTS {
                        return Err(tokens.error(format!(
                            "more than {MAX_JOINTS} joints: no skeleton has so many (a file of them would make every per-joint step, such as one marker hidden by another bone, slow)"
                        )));
                    }
                    let name = tokens.word("a joint name")?;
                    let name = if kind == "End" {
                        let parent = stack.last().map_or("root", |&p| joints[p].name.as_str());
                        format!("{parent}_end")
                    } else {
                        name.to_owned()
                    };
                    tokens.expect("{")?;
                    tokens.expect("OFFSET")?;
                    let offset = Vector3::new(
                        tokens.number("offset x")?,
                        tokens.number("offset y")?,
                        tokens.number("offset z")?,
                    );
                    let channels = if kind == "End" {
                        Vec::new()
                    } else {
                        parse_channels(&mut tokens)?
                    };
                    let first_channel = channel_count;
                    channel_count += channels.len();
                    joints.push(Joint {
                        name,
                        parent: stack.last().copied(),
                        offset,
                        channels,
                        first_channel,
                    });
                    stack.push(joints.len() - 1);
                }
                "}" => {
                    if stack.pop().is_none() {
                        return Err(tokens.error("unbalanced }".into()));
                    }
                }
                "MOTION" => break,
                other => return Err(tokens.error(format!("unexpected {other:?}"))),
            }
        }
        let (frame_time_s, frames) = parse_motion(&mut tokens, channel_count, text.len())?;
        Ok(Self {
            joints,
            frame_time_s,
            frames,
            metres_per_unit,
        })
    }

    /// Duration, seconds.
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        self.frames.len() as f64 * self.frame_time_s
    }

    /// World positions of every joint in frame `index` (clamped to the
    /// sequence), this crate's world frame (`z` up), metres.
    #[must_use]
    pub fn joint_positions(&self, index: usize) -> Vec<Point3<f64>> {
        match self
            .frames
            .get(index.min(self.frames.len().saturating_sub(1)))
        {
            Some(values) => self.joint_positions_for(values),
            None => vec![Point3::origin(); self.joints.len()],
        }
    }

    /// The channel values at time `time_s` (clamped to the sequence):
    /// linear between frames, rotations along the shorter way round.
    #[must_use]
    pub fn channels_at(&self, time_s: f64) -> Vec<f64> {
        let last = self.frames.len().saturating_sub(1);
        let position = (time_s / self.frame_time_s).clamp(0.0, last as f64);
        let index = (position.floor() as usize).min(last);
        let fraction = position - index as f64;
        let (Some(a), Some(b)) = (
            self.frames.get(index),
            self.frames.get((index + 1).min(last)),
        ) else {
            return Vec::new();
        };
        let mut kinds = vec![false; a.len()];
        for joint in &self.joints {
            for (k, channel) in joint.channels.iter().enumerate() {
                if let Some(is_rotation) = kinds.get_mut(joint.first_channel + k) {
                    *is_rotation = matches!(
                        channel,
                        Channel::XRotation | Channel::YRotation | Channel::ZRotation
                    );
                }
            }
        }
        a.iter()
            .zip(b)
            .zip(kinds)
            .map(|((&p, &q), is_rotation)| {
                let step = if is_rotation {
                    (q - p + 180.0).rem_euclid(360.0) - 180.0
                } else {
                    q - p
                };
                p + step * fraction
            })
            .collect()
    }

    /// Each joint's rotation relative to its parent for one frame's channel
    /// `values`, in the file's frame (the channels' rotations composed in
    /// their order).
    #[must_use]
    pub fn local_rotations_for(&self, values: &[f64]) -> Vec<Rotation3<f64>> {
        self.joints
            .iter()
            .map(|joint| Self::local_motion(joint, values).1)
            .collect()
    }

    /// A joint's translation (offset plus position channels) and rotation
    /// relative to its parent for one frame's channel `values`.
    fn local_motion(joint: &Joint, values: &[f64]) -> (Vector3<f64>, Rotation3<f64>) {
        let mut translation = joint.offset;
        let mut rotation = Rotation3::identity();
        for (k, channel) in joint.channels.iter().enumerate() {
            let value = values.get(joint.first_channel + k).copied().unwrap_or(0.0);
            let axis = match channel {
                Channel::XPosition => {
                    translation.x += value;
                    continue;
                }
                Channel::YPosition => {
                    translation.y += value;
                    continue;
                }
                Channel::ZPosition => {
                    translation.z += value;
                    continue;
                }
                Channel::XRotation => Vector3::x_axis(),
                Channel::YRotation => Vector3::y_axis(),
                Channel::ZRotation => Vector3::z_axis(),
            };
            rotation *= Rotation3::from_axis_angle(&axis, value.to_radians());
        }
        (translation, rotation)
    }

    /// World positions of every joint for one frame's channel `values`, this
    /// crate's world frame (`z` up), metres.
    #[must_use]
    pub fn joint_positions_for(&self, values: &[f64]) -> Vec<Point3<f64>> {
        let mut world: Vec<Matrix4<f64>> = Vec::with_capacity(self.joints.len());
        for joint in &self.joints {
            let (translation, rotation) = Self::local_motion(joint, values);
            let local =
                Translation3::from(translation).to_homogeneous() * rotation.to_homogeneous();
            world.push(joint.parent.map_or(local, |p| world[p] * local));
        }
        let scale = self.metres_per_unit;
        world
            .iter()
            .map(|m| Point3::new(m[(0, 3)] * scale, -m[(2, 3)] * scale, m[(1, 3)] * scale))
            .collect()
    }

    /// Joint positions at time `time_s`: the skeleton posed with the channel
    /// values interpolated by [`Self::channels_at`].
    #[must_use]
    pub fn joint_positions_at(&self, time_s: f64) -> Vec<Point3<f64>> {
        self.joint_positions_for(&self.channels_at(time_s))
    }
}

/// The most joints (end sites included) a motion file may have: animation
/// rigs with fingers and faces stay under a few hundred.
pub const MAX_JOINTS: usize = 1024;

fn parse_channels(tokens: &mut Tokens<'_>) -> Result<Vec<Channel>, BvhError> {
    tokens.expect("CHANNELS")?;
    let count = tokens.number("a channel count")? as usize;
    (0..count)
        .map(|_| {
            let name = tokens.word("a channel")?;
            Ok(match name.to_ascii_lowercase().as_str() {
                "xposition" => Channel::XPosition,
                "yposition" => Channel::YPosition,
                "zposition" => Channel::ZPosition,
                "xrotation" => Channel::XRotation,
                "yrotation" => Channel::YRotation,
                "zrotation" => Channel::ZRotation,
                other => return Err(tokens.error(format!("unknown channel {other:?}"))),
            })
        })
        .collect()
}

/// The `MOTION` block after its keyword: the frame time and every frame's
/// `channel_count` values.
fn parse_motion(
    tokens: &mut Tokens<'_>,
    channel_count: usize,
    text_len: usize,
) -> Result<(f64, Vec<Vec<f64>>), BvhError> {
    tokens.expect("Frames:")?;
    let count = tokens.number("a frame count")?;
    // Each frame's values take at least two bytes each (a digit and a
    // space): a count the text cannot hold is refused before anything is
    // allocated.
    let most = text_len / (2 * channel_count.max(1)) + 1;
    if !(count >= 0.0 && count.fract() == 0.0 && count <= most as f64) {
        return Err(tokens.error(format!(
            "frame count {count} is not a whole number the file can hold (at most {most} frames of {channel_count} values)"
        )));
    }
    let frame_count = count as usize;
    tokens.expect("Frame")?;
    tokens.expect("Time:")?;
    let frame_time_s = tokens.number("a frame time")?;
    if frame_time_s.is_nan() || frame_time_s <= 0.0 {
        return Err(tokens.error(format!("frame time {frame_time_s} is not positive")));
    }
    let mut frames = Vec::with_capacity(frame_count);
    for frame in 0..frame_count {
        let values = (0..channel_count)
            .map(|_| tokens.number(&format!("frame {frame} of {frame_count} (incomplete)")))
            .collect::<Result<Vec<f64>, BvhError>>()?;
        frames.push(values);
    }
    Ok((frame_time_s, frames))
}

/// The CMU walk of `tests/data/cmu`, embedded so that tests also run in
/// wasm (no file system there).
#[cfg(test)]
#[allow(clippy::expect_used, reason = "test data that parses")]
pub(crate) fn cmu_walk() -> Motion {
    let text = include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/data/cmu/131_01.bvh"
    ));
    Motion::parse(text, CMU_METRES_PER_UNIT).expect("parses")
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    const TWO_JOINTS: &str = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n JOINT Leg\n {\n  OFFSET 0 -2 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  End Site\n  {\n   OFFSET 0 -2 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n0 10 0 0 0 0 0 0 0\n0 10 0 0 0 0 90 0 0\n";

    use std::fmt::Write as _;

    /// Issue 24, finding 1: a frame count the file cannot hold (`1e18`,
    /// `inf`, `1e12`, negative or fractional) is an error, not an
    /// allocation.
    #[test]
    fn an_impossible_frame_count_is_refused_before_allocating() {
        for count in ["1e18", "inf", "1e12", "-1", "2.5", "NaN"] {
            let text = TWO_JOINTS.replace("Frames: 2", &format!("Frames: {count}"));
            let error = Motion::parse(&text, 0.1).expect_err(count);
            assert!(
                error.to_string().contains("frame count"),
                "{count}: {error}"
            );
        }
        // Issue 24, finding 6: a skeleton of thousands of joints is refused.
        let mut chain = String::from(
            "HIERARCHY\nROOT J0\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Yrotation Xrotation\n",
        );
        for k in 1..=MAX_JOINTS {
            let _ = writeln!(
                chain,
                "JOINT J{k}\n{{\n OFFSET 0 1 0\n CHANNELS 3 Zrotation Yrotation Xrotation"
            );
        }
        let error = Motion::parse(&chain, 0.1).expect_err("too many joints");
        assert!(error.to_string().contains("joints"), "{error}");
        // A count the file can hold but does not: an incomplete frame.
        let text = TWO_JOINTS.replace("Frames: 2", "Frames: 3");
        assert!(Motion::parse(&text, 0.1).is_err());
    }

    #[test]
    fn forward_kinematics_of_a_small_hierarchy() {
        let motion = Motion::parse(TWO_JOINTS, 0.1).expect("parses");
        assert_eq!(motion.joints.len(), 3);
        assert_eq!(motion.joints[2].name, "Leg_end");
        assert_eq!(motion.joints[2].parent, Some(1));
        // Frame 0: hanging straight down from 1 m (BVH y up → our z up).
        let p = motion.joint_positions(0);
        assert!((p[2] - Point3::new(0.0, 0.0, 0.6)).norm() < 1e-12);
        // Frame 1: the leg rotated 90° about BVH z: it points along BVH +x.
        let p = motion.joint_positions(1);
        assert!(
            (p[2] - Point3::new(0.2, 0.0, 0.8)).norm() < 1e-12,
            "{}",
            p[2]
        );
        // Halfway in time is halfway in angle: 45°.
        let halfway = motion.joint_positions_at(0.25);
        let (sin, cos) = 45_f64.to_radians().sin_cos();
        let expected = Point3::new(0.2 * sin, 0.0, 0.8 - 0.2 * cos);
        assert!((halfway[2] - expected).norm() < 1e-12, "{}", halfway[2]);
    }

    #[test]
    fn rotations_interpolate_the_short_way_round() {
        let text = TWO_JOINTS.replace("0 0 0 0 0 0\n0 10", "0 0 0 170 0 0\n0 10");
        let text = text.replace("90 0 0\n", "-170 0 0\n");
        let motion = Motion::parse(&text, 1.0).expect("parses");
        let halfway = motion.channels_at(0.25);
        assert!((halfway[6].abs() - 180.0).abs() < 1e-9, "{}", halfway[6]);
        // Positions interpolate plainly; times beyond the ends clamp.
        assert!((halfway[1] - 10.0).abs() < 1e-12);
        assert_eq!(motion.channels_at(-1.0), motion.frames[0]);
        assert_eq!(motion.channels_at(9.0), motion.frames[1]);
    }

    #[test]
    fn errors_name_the_line() {
        let error =
            Motion::parse("HIERARCHY\nROOT Hips\n{\n OFFSET 0 x 0\n", 1.0).expect_err("bad");
        assert_eq!(error.line, 4);
        assert!(Motion::parse("hello", 1.0).is_err());
        let short = TWO_JOINTS.replace("0 10 0 0 0 0 90 0 0\n", "0 10 0\n");
        assert!(
            Motion::parse(&short, 1.0)
                .expect_err("short")
                .reason
                .contains("incomplete")
        );
    }
}
