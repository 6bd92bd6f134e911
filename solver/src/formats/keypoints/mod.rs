//! 2-D keypoints of people, as 2-D pose detectors write them, read into one
//! neutral type ([`Keypoints2d`]: one frame of one camera), and where each
//! detector's landmarks sit on this project's body model
//! ([`KeypointLayout::body_points`]), so that they can be fitted
//! ([`crate::fit::keypoints`]).
//!
//! ## Formats
//!
//! | reader | tool | file |
//! |---|---|---|
//! | [`read_openpose_json`] | OpenPose, and Pose2Sim's files in its schema (RTMPose, MMPose, BlazePose through Pose2Sim) | one file per frame per camera: `{"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": [x₀, y₀, c₀, x₁, …]}]}` |
//! | [`read_mmpose_json`] | MMPose's and RTMPose's own predictions | `[{"instances": [{"keypoints": [[x, y], …], "keypoint_scores": [s, …]}]}, …]`, one entry per frame; or the inferencer's `{"meta_info": …, "instance_info": [{"frame_id": 1, "instances": […]}, …]}`; or one image's instances `[{"keypoints": …, "keypoint_scores": …}, …]` |
//! | [`read_deeplabcut_csv`] | DeepLabCut | `scorer`, (`individuals`,) `bodyparts` and `coords` header rows, then one row per frame: its index or image path, then `x, y, likelihood` per bodypart (per individual) |
//! | [`read_mediapipe_json`] | MediaPipe Pose | per frame `{"landmarks": [[{"x": …, "y": …, "z": …, "visibility": …}, × 33], …]}`, one list per person; a file holds one frame or a list of them |
//!
//! The layout follows from the count where the file does not name it:
//! 25 keypoints are OpenPose's `BODY_25`, 17 COCO's, 26 HALPE's, 33
//! MediaPipe's (BlazePose), and 18 OpenPose's COCO-18 (read as
//! [`KeypointLayout::Named`] with OpenPose's names, [`OPENPOSE_COCO18`]).
//! Other counts (the whole-body layouts of 133 and 136 keypoints, hands,
//! faces) are refused with the counts that are read, never cut to a
//! prefix.
//!
//! ## Conventions
//!
//! - Pixels as in [`crate::camera`]: `u` right, `v` down, `(0, 0)` the
//!   centre of the top-left pixel. OpenPose's, MMPose's and DeepLabCut's
//!   coordinates are read as they stand: they index pixels as OpenCV does,
//!   centres at integers (a tool whose convention differs by half a pixel
//!   differs by less than its error).
//!   MediaPipe's `x, y` are fractions of the image from its left and top
//!   edges: `u = x W − ½`, `v = y H − ½`.
//! - A confidence (OpenPose's `c`, MMPose's score, DeepLabCut's likelihood,
//!   MediaPipe's visibility) of exactly 0 is a keypoint not detected
//!   (`None`), as OpenPose writes `0, 0, 0` for one; an empty DeepLabCut
//!   cell is one too. A negative confidence is refused. Confidences above 1
//!   (some heatmap peaks) are kept.
//! - Every value must be a finite number. JSON has no NaN (Python writes a
//!   bare `NaN`, which is refused as JSON); a CSV cell `nan` or `inf` is
//!   refused, naming its line and column.
//!
//! ## Bounds
//!
//! Every list is parsed from the text, so its length is bounded by the
//! bytes that hold it; a DeepLabCut row's grid of individuals × bodyparts
//! may be at most [`MAX_GRID_PER_COLUMN_GROUP`] times the groups of columns
//! its header gives (a header whose individuals each have their own
//! bodyparts would otherwise make every row a square of mostly empty
//! slots).
//!
//! Where each landmark sits on the body: [`layouts`].

mod deeplabcut;
mod json;
pub mod layouts;

use nalgebra::Point2;
use serde_json::Value;
use thiserror::Error;

pub use deeplabcut::{MAX_GRID_PER_COLUMN_GROUP, read_deeplabcut_csv};
pub use json::{read_mediapipe_json, read_mmpose_json, read_openpose_json};
pub use layouts::{
    BODY25, BodyPoint, COCO17, HALPE26_BEYOND_COCO, KeypointLayout, LANDMARKS_ON_BODY,
    LandmarkOnBody, MEDIAPIPE33, OPENPOSE_COCO18, landmark_on_body,
};

/// One detected keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Where, image pixels (see the module documentation).
    pub position_px: Point2<f64>,
    /// The detector's confidence, `> 0` (usually at most 1).
    pub confidence: f64,
}

/// The keypoints of one frame of one camera: every person detected, each a
/// keypoint (or `None`: not detected) per landmark of the layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Keypoints2d {
    /// The skeleton the keypoints follow.
    pub layout: KeypointLayout,
    /// Per person, one entry per landmark of [`Self::layout`]. DeepLabCut's
    /// individuals keep their header's order in every frame; other
    /// detectors' people are in the detector's order (not an identity).
    pub people: Vec<Vec<Option<Keypoint>>>,
    /// The frame's name in the file, where it gives one (DeepLabCut's index
    /// or image path, MMPose's `frame_id`).
    pub frame_label: Option<String>,
}

/// Where in a file a value is: the parts that apply.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Place {
    /// Line, from 1 (a CSV file).
    pub line: Option<usize>,
    /// Frame, from 0, in the file's order.
    pub frame: Option<usize>,
    /// Person, from 0, in the frame's order.
    pub person: Option<usize>,
    /// Keypoint, from 0, in the layout's order.
    pub keypoint: Option<usize>,
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = [
            self.line.map(|v| format!("line {v}")),
            self.frame.map(|v| format!("frame {v}")),
            self.person.map(|v| format!("person {v}")),
            self.keypoint.map(|v| format!("keypoint {v}")),
        ]
        .into_iter()
        .flatten()
        .collect();
        if parts.is_empty() {
            f.write_str("the file")
        } else {
            f.write_str(&parts.join(", "))
        }
    }
}

/// What is wrong with one value.
#[derive(Clone, Debug, PartialEq)]
pub enum ValueProblem {
    /// Not a number: what it is instead.
    NotANumber(String),
    /// A number that is not finite (a CSV's `nan`, `inf`).
    NotFinite,
    /// A negative confidence.
    NegativeConfidence(f64),
}

impl std::fmt::Display for ValueProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotANumber(found) => write!(f, "{found}, not a number"),
            Self::NotFinite => f.write_str("not a finite number"),
            Self::NegativeConfidence(value) => write!(f, "a negative confidence ({value})"),
        }
    }
}

/// Why a keypoint file was refused: each names the file and where in it.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum KeypointsError {
    /// Not JSON, or JSON cut short.
    #[error("{file}: not JSON: {message}")]
    Json {
        /// The file.
        file: String,
        /// Line of the error, from 1.
        line: usize,
        /// Column of the error, from 1.
        column: usize,
        /// What the parser found, with the line and column.
        message: String,
    },
    /// A value that is not what the field holds.
    #[error("{file}: {at}: {field} is {problem}")]
    Value {
        /// The file.
        file: String,
        /// Where (boxed: the error stays small).
        at: Box<Place>,
        /// The field (`pose_keypoints_2d[7]`, `x`, `visibility` …).
        field: String,
        /// What is wrong with it.
        problem: ValueProblem,
    },
    /// A list of another length than it must have.
    #[error("{file}: {at}: {field} holds {found} values; {expected}")]
    Count {
        /// The file.
        file: String,
        /// Where (boxed: the error stays small).
        at: Box<Place>,
        /// The list.
        field: String,
        /// Its length.
        found: usize,
        /// What it must be.
        expected: String,
    },
    /// A field that is not there, or not of the kind it must be.
    #[error("{file}: {at}: {field}: {problem}")]
    Shape {
        /// The file.
        file: String,
        /// Where (boxed: the error stays small).
        at: Box<Place>,
        /// The field.
        field: String,
        /// What is wrong ("missing", "not a list" …).
        problem: String,
    },
    /// A DeepLabCut header or row that is not of the format's shape.
    #[error("{file}: line {line}: {problem}")]
    Csv {
        /// The file.
        file: String,
        /// The line, from 1.
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// An image size that is not one (MediaPipe's coordinates are scaled by
    /// it).
    #[error("image size {width_px} × {height_px} px is not an image's")]
    ImageSize {
        /// Width, pixels.
        width_px: u32,
        /// Height, pixels.
        height_px: u32,
    },
}

/// The readers' common parts: the file's name and error builders.
struct Source<'a> {
    file: &'a str,
}

/// What a JSON value is, for the errors.
fn kind_of(value: &Value) -> String {
    match value {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("{b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => {
            let short: String = s.chars().take(24).collect();
            format!("the string {short:?}")
        }
        Value::Array(_) => "a list".into(),
        Value::Object(_) => "an object".into(),
    }
}

impl Source<'_> {
    fn parse(&self, text: &str) -> Result<Value, KeypointsError> {
        serde_json::from_str(text).map_err(|e| KeypointsError::Json {
            file: self.file.to_owned(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })
    }

    fn shape(&self, at: &Place, field: &str, problem: &str) -> KeypointsError {
        KeypointsError::Shape {
            file: self.file.to_owned(),
            at: Box::new(at.clone()),
            field: field.to_owned(),
            problem: problem.to_owned(),
        }
    }

    fn value(&self, at: &Place, field: String, problem: ValueProblem) -> KeypointsError {
        KeypointsError::Value {
            file: self.file.to_owned(),
            at: Box::new(at.clone()),
            field,
            problem,
        }
    }

    fn count(&self, at: &Place, field: &str, found: usize, expected: String) -> KeypointsError {
        KeypointsError::Count {
            file: self.file.to_owned(),
            at: Box::new(at.clone()),
            field: field.to_owned(),
            found,
            expected,
        }
    }

    fn csv(&self, line: usize, problem: String) -> KeypointsError {
        KeypointsError::Csv {
            file: self.file.to_owned(),
            line,
            problem,
        }
    }

    /// `value` as a number (JSON numbers are finite).
    fn number(
        &self,
        value: &Value,
        at: &Place,
        field: impl Fn() -> String,
    ) -> Result<f64, KeypointsError> {
        value
            .as_f64()
            .ok_or_else(|| self.value(at, field(), ValueProblem::NotANumber(kind_of(value))))
    }

    /// The list `field` of `object`.
    fn list<'v>(
        &self,
        object: &'v Value,
        at: &Place,
        field: &str,
    ) -> Result<&'v [Value], KeypointsError> {
        match object.get(field) {
            Some(Value::Array(items)) => Ok(items),
            Some(other) => Err(self.shape(at, field, &format!("{}, not a list", kind_of(other)))),
            None => Err(self.shape(at, field, "missing")),
        }
    }

    /// A keypoint at `(u, v)` of `confidence`: `None` at confidence 0, an
    /// error below.
    fn keypoint(
        &self,
        (u, v, confidence): (f64, f64, f64),
        at: &Place,
        field: impl Fn() -> String,
    ) -> Result<Option<Keypoint>, KeypointsError> {
        if confidence < 0.0 {
            return Err(self.value(at, field(), ValueProblem::NegativeConfidence(confidence)));
        }
        Ok((confidence > 0.0).then(|| Keypoint {
            position_px: Point2::new(u, v),
            confidence,
        }))
    }
}
