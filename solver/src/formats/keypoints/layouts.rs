//! Skeleton layouts of the detectors, and where their landmarks sit on the
//! body model.
//!
//! [`LANDMARKS_ON_BODY`] is the table. A landmark that is a joint centre
//! maps to the origin of the [`BodyModel::standard`] joint whose frame
//! starts there (see [`crate::body`]): `Hips` at the middle between the
//! hip joints (OpenPose's `MidHip`, HALPE's `hip`), `Neck` at the middle
//! between the shoulders (OpenPose's and HALPE's `neck`), `LeftArm` the
//! left shoulder, `LeftForeArm` the elbow, `LeftHand` the wrist,
//! `LeftUpLeg` the hip, `LeftLeg` the knee, `LeftFoot` the ankle (and
//! `Right*` alike). Detectors are trained on what annotators see on the
//! skin, not the joint centre: their hips sit above and outside the hip
//! joint centre by centimetres, and no mapping here corrects that.
//!
//! The others (nose, eyes, ears, the top of the head, mouth, toes, heels,
//! knuckles) are points fixed in a joint's frame, metres, placed on the
//! standard body of 1.75 m and not scaled with the fitted shape: they are
//! approximate, to a centimetre or two. The frames at rest (the body faces
//! `−y`, `+x` its left, `z` up): `Head` has `z` up from the top of the neck
//! (about the level of the jaw) to the top of the head at 0.22 m, `−y`
//! forward; a foot has `z` forward along the foot from the ankle (0.20 m
//! to the toe tips), `y` up, `x` to the body's left, the sole about 0.07 m
//! below the ankle; a hand has `z` from the wrist to the finger tips
//! (0.18 m), `x` to the body's left, `y` forward, the palm facing forward
//! (its flexion turns about `x`), so the thumb is lateral (`+x` on the
//! left hand, `−x` on the right).

use nalgebra::Point3;

use crate::body::BodyModel;

/// The skeleton layout of a detector: which landmark each index is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum KeypointLayout {
    /// OpenPose's `BODY_25` ([`BODY25`]).
    Body25,
    /// COCO's 17 keypoints ([`COCO17`]): MMPose, RTMPose, Pose2Sim's `COCO_17`.
    Coco17,
    /// HALPE's 26 ([`COCO17`] then [`HALPE26_BEYOND_COCO`]): COCO-17 and the head, neck, hip and feet
    /// (RTMPose's body8-halpe26, Pose2Sim's default).
    Halpe26,
    /// MediaPipe Pose's (BlazePose's) 33 landmarks ([`MEDIAPIPE33`]).
    MediaPipe33,
    /// Landmarks named by the file: DeepLabCut's bodyparts, OpenPose's
    /// COCO-18 ([`OPENPOSE_COCO18`]).
    Named(Vec<String>),
}

/// OpenPose's `BODY_25`, in its order.
pub const BODY25: [&str; 25] = [
    "Nose",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "MidHip",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "REye",
    "LEye",
    "REar",
    "LEar",
    "LBigToe",
    "LSmallToe",
    "LHeel",
    "RBigToe",
    "RSmallToe",
    "RHeel",
];

/// OpenPose's COCO-18 model, in its order.
pub const OPENPOSE_COCO18: [&str; 18] = [
    "Nose",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "REye",
    "LEye",
    "REar",
    "LEar",
];

/// COCO's 17 keypoints, in their order.
pub const COCO17: [&str; 17] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// HALPE's 26 keypoints beyond COCO's 17 (HALPE-26 is [`COCO17`] and
/// these, in this order).
pub const HALPE26_BEYOND_COCO: [&str; 9] = [
    "head",
    "neck",
    "hip",
    "left_big_toe",
    "right_big_toe",
    "left_small_toe",
    "right_small_toe",
    "left_heel",
    "right_heel",
];

/// MediaPipe Pose's 33 landmarks, in its documented order.
pub const MEDIAPIPE33: [&str; 33] = [
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
];

impl KeypointLayout {
    /// The landmark name of each index.
    #[must_use]
    pub fn names(&self) -> Vec<&str> {
        match self {
            Self::Body25 => BODY25.to_vec(),
            Self::Coco17 => COCO17.to_vec(),
            Self::Halpe26 => COCO17.iter().chain(&HALPE26_BEYOND_COCO).copied().collect(),
            Self::MediaPipe33 => MEDIAPIPE33.to_vec(),
            Self::Named(names) => names.iter().map(String::as_str).collect(),
        }
    }

    /// How many landmarks it has.
    #[must_use]
    pub fn len(&self) -> usize {
        match self {
            Self::Body25 => BODY25.len(),
            Self::Coco17 => COCO17.len(),
            Self::Halpe26 => COCO17.len() + HALPE26_BEYOND_COCO.len(),
            Self::MediaPipe33 => MEDIAPIPE33.len(),
            Self::Named(names) => names.len(),
        }
    }

    /// Whether it has no landmarks (a frame without people whose file does
    /// not name its layout).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The layout an OpenPose-style file of `count` keypoints per person
    /// follows, if any.
    #[must_use]
    pub fn from_count(count: usize) -> Option<Self> {
        match count {
            25 => Some(Self::Body25),
            17 => Some(Self::Coco17),
            26 => Some(Self::Halpe26),
            33 => Some(Self::MediaPipe33),
            18 => Some(Self::Named(
                OPENPOSE_COCO18.iter().map(|&n| n.to_owned()).collect(),
            )),
            _ => None,
        }
    }

    /// Where each landmark sits on `model`: per index, the point of
    /// [`LANDMARKS_ON_BODY`] its name answers to (`None` for a landmark the
    /// table does not place, or on a joint `model` does not have).
    #[must_use]
    pub fn body_points(&self, model: &BodyModel) -> Vec<Option<BodyPoint>> {
        self.names()
            .iter()
            .map(|name| landmark_on_body(model, name))
            .collect()
    }
}

/// The counts [`KeypointLayout::from_count`] knows, for the errors.
pub(super) const KNOWN_COUNTS: &str =
    "25 (BODY_25), 17 (COCO-17), 18 (COCO-18), 26 (HALPE-26) or 33 (MediaPipe)";

/// A point fixed in a joint's frame: where a landmark sits on the body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyPoint {
    /// The joint whose frame carries it ([`BodyModel::joints`]).
    pub joint: usize,
    /// Where, in that frame, metres.
    pub local_m: Point3<f64>,
}

/// One row of [`LANDMARKS_ON_BODY`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkOnBody {
    /// The names it answers to, lower case without separators (a file's
    /// name is compared after the same folding: `LShoulder`, `left_shoulder`
    /// and `Left Shoulder` are `lshoulder` or `leftshoulder`).
    pub names: &'static [&'static str],
    /// The joint of [`BodyModel::standard`] that carries it.
    pub joint: &'static str,
    /// Where, in the joint's frame, metres (see the module documentation).
    pub local_m: [f64; 3],
}

/// Builds a row of the table.
const fn on(
    names: &'static [&'static str],
    joint: &'static str,
    local_m: [f64; 3],
) -> LandmarkOnBody {
    LandmarkOnBody {
        names,
        joint,
        local_m,
    }
}

/// Where the landmarks of the layouts sit on the body (see the module
/// documentation). Joint centres first (at a joint's origin), then points
/// fixed in a frame, placed on the standard body and approximate: the face
/// on the head (nose 10 cm in front of the head's axis, 7 cm above its
/// origin; eyes 3.2 cm to each side, 11 cm up; ears 7.5 cm to each side,
/// 9 cm up; the top of the head at the tip of its 0.22 m bone), the feet
/// (heel 5 cm behind and 5 cm below the ankle; the big toe 19 cm forward,
/// 2.5 cm medial, 5 cm below; the small toe 15 cm forward, 4.5 cm
/// lateral), the hands (index and pinky knuckles 8 cm down the hand, 2.5
/// and 3 cm to either side; the thumb 5 cm down, 4.5 cm lateral, 2 cm
/// forward).
pub const LANDMARKS_ON_BODY: &[LandmarkOnBody] = &[
    on(&["midhip", "hip", "pelvis"], "Hips", [0.0, 0.0, 0.0]),
    on(&["neck"], "Neck", [0.0, 0.0, 0.0]),
    on(&["lshoulder", "leftshoulder"], "LeftArm", [0.0, 0.0, 0.0]),
    on(&["rshoulder", "rightshoulder"], "RightArm", [0.0, 0.0, 0.0]),
    on(&["lelbow", "leftelbow"], "LeftForeArm", [0.0, 0.0, 0.0]),
    on(&["relbow", "rightelbow"], "RightForeArm", [0.0, 0.0, 0.0]),
    on(&["lwrist", "leftwrist"], "LeftHand", [0.0, 0.0, 0.0]),
    on(&["rwrist", "rightwrist"], "RightHand", [0.0, 0.0, 0.0]),
    on(&["lhip", "lefthip"], "LeftUpLeg", [0.0, 0.0, 0.0]),
    on(&["rhip", "righthip"], "RightUpLeg", [0.0, 0.0, 0.0]),
    on(&["lknee", "leftknee"], "LeftLeg", [0.0, 0.0, 0.0]),
    on(&["rknee", "rightknee"], "RightLeg", [0.0, 0.0, 0.0]),
    on(&["lankle", "leftankle"], "LeftFoot", [0.0, 0.0, 0.0]),
    on(&["rankle", "rightankle"], "RightFoot", [0.0, 0.0, 0.0]),
    // The face.
    on(&["nose"], "Head", [0.0, -0.10, 0.07]),
    on(&["leye", "lefteye"], "Head", [0.032, -0.075, 0.11]),
    on(&["reye", "righteye"], "Head", [-0.032, -0.075, 0.11]),
    on(&["lefteyeinner"], "Head", [0.015, -0.08, 0.11]),
    on(&["righteyeinner"], "Head", [-0.015, -0.08, 0.11]),
    on(&["lefteyeouter"], "Head", [0.05, -0.065, 0.11]),
    on(&["righteyeouter"], "Head", [-0.05, -0.065, 0.11]),
    on(&["lear", "leftear"], "Head", [0.075, 0.0, 0.09]),
    on(&["rear", "rightear"], "Head", [-0.075, 0.0, 0.09]),
    on(&["mouthleft"], "Head", [0.025, -0.085, 0.035]),
    on(&["mouthright"], "Head", [-0.025, -0.085, 0.035]),
    on(&["head", "headtop", "tophead"], "Head", [0.0, 0.0, 0.22]),
    // The feet: z forward, y up, x to the body's left.
    on(&["lheel", "leftheel"], "LeftFoot", [0.0, -0.05, -0.05]),
    on(&["rheel", "rightheel"], "RightFoot", [0.0, -0.05, -0.05]),
    on(
        &["lbigtoe", "leftbigtoe"],
        "LeftFoot",
        [-0.025, -0.05, 0.19],
    ),
    on(
        &["rbigtoe", "rightbigtoe"],
        "RightFoot",
        [0.025, -0.05, 0.19],
    ),
    on(
        &["lsmalltoe", "leftsmalltoe"],
        "LeftFoot",
        [0.045, -0.05, 0.15],
    ),
    on(
        &["rsmalltoe", "rightsmalltoe"],
        "RightFoot",
        [-0.045, -0.05, 0.15],
    ),
    on(&["leftfootindex"], "LeftFoot", [-0.01, -0.05, 0.19]),
    on(&["rightfootindex"], "RightFoot", [0.01, -0.05, 0.19]),
    // The hands: z down the hand, x to the body's left, y forward.
    on(&["leftindex"], "LeftHand", [0.025, 0.0, 0.08]),
    on(&["rightindex"], "RightHand", [-0.025, 0.0, 0.08]),
    on(&["leftpinky"], "LeftHand", [-0.03, 0.0, 0.08]),
    on(&["rightpinky"], "RightHand", [0.03, 0.0, 0.08]),
    on(&["leftthumb"], "LeftHand", [0.045, 0.02, 0.05]),
    on(&["rightthumb"], "RightHand", [-0.045, 0.02, 0.05]),
];

/// `name` lower case without separators: what [`LandmarkOnBody::names`]
/// holds.
fn folded(name: &str) -> String {
    name.chars()
        .filter(char::is_ascii_alphanumeric)
        .map(|c| c.to_ascii_lowercase())
        .collect()
}

/// Where the landmark `name` sits on `model` ([`LANDMARKS_ON_BODY`]), if
/// the table places it on a joint `model` has.
#[must_use]
pub fn landmark_on_body(model: &BodyModel, name: &str) -> Option<BodyPoint> {
    let name = folded(name);
    let row = LANDMARKS_ON_BODY
        .iter()
        .find(|row| row.names.contains(&name.as_str()))?;
    Some(BodyPoint {
        joint: model.joint_index(row.joint)?,
        local_m: Point3::from(row.local_m),
    })
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn layouts_have_their_standard_orders() {
        assert_eq!(KeypointLayout::Body25.len(), 25);
        assert_eq!(KeypointLayout::Coco17.len(), 17);
        assert_eq!(KeypointLayout::Halpe26.len(), 26);
        assert_eq!(KeypointLayout::MediaPipe33.len(), 33);
        assert_eq!(KeypointLayout::Halpe26.names()[..17], COCO17);
        assert_eq!(
            KeypointLayout::Halpe26.names()[17..],
            [
                "head",
                "neck",
                "hip",
                "left_big_toe",
                "right_big_toe",
                "left_small_toe",
                "right_small_toe",
                "left_heel",
                "right_heel"
            ]
        );
        assert_eq!(KeypointLayout::Body25.names()[8], "MidHip");
        assert_eq!(KeypointLayout::Body25.names()[24], "RHeel");
        assert_eq!(KeypointLayout::MediaPipe33.names()[11], "left_shoulder");
        assert_eq!(KeypointLayout::MediaPipe33.names()[32], "right_foot_index");
        for layout in [
            KeypointLayout::Body25,
            KeypointLayout::Coco17,
            KeypointLayout::Halpe26,
            KeypointLayout::MediaPipe33,
        ] {
            let names = layout.names();
            for (k, name) in names.iter().enumerate() {
                assert!(!names[..k].contains(name), "{layout:?}: {name} twice");
            }
        }
    }

    #[test]
    fn the_layouts_map_onto_the_body_model() {
        let model = BodyModel::standard();
        let mapped = |layout: &KeypointLayout| layout.body_points(&model).iter().flatten().count();
        // Every landmark of the body layouts is placed; of MediaPipe's all
        // 33 (the face, the hand knuckles and the feet approximately).
        assert_eq!(mapped(&KeypointLayout::Body25), 25);
        assert_eq!(mapped(&KeypointLayout::Coco17), 17);
        assert_eq!(mapped(&KeypointLayout::Halpe26), 26);
        assert_eq!(mapped(&KeypointLayout::MediaPipe33), 33);
        assert_eq!(mapped(&KeypointLayout::from_count(18).unwrap()), 18);
        // Spelling does not matter; unknown names stay unplaced.
        let named = KeypointLayout::Named(vec![
            "Left Shoulder".into(),
            "tailbase".into(),
            "RKnee".into(),
        ]);
        let points = named.body_points(&model);
        assert_eq!(points[0].map(|p| p.joint), model.joint_index("LeftArm"));
        assert_eq!(points[1], None);
        assert_eq!(points[2].map(|p| p.joint), model.joint_index("RightLeg"));
        // Each joint centre is its joint's origin; the others sit where the
        // anatomy puts them on the standard body at rest (faces −y, +x its
        // left, z up).
        let state = crate::fit::BodyState::standard(&model);
        let kinematics = model.forward(&state.shape, &state.pose).unwrap();
        let at = |name: &str| {
            let point = landmark_on_body(&model, name).unwrap();
            kinematics.world_from_joint[point.joint] * point.local_m
        };
        let origin = |joint: &str| {
            kinematics.world_from_joint[model.joint_index(joint).unwrap()]
                .translation
                .vector
        };
        assert!((at("left_shoulder").coords - origin("LeftArm")).norm() < 1e-12);
        assert!((at("RAnkle").coords - origin("RightFoot")).norm() < 1e-12);
        assert!(at("left_shoulder").x > 0.1 && at("right_shoulder").x < -0.1);
        let (nose, neck, head) = (at("nose"), at("neck"), at("head"));
        assert!(nose.y < neck.y - 0.05 && nose.z > neck.z + 0.1 && head.z > nose.z + 0.1);
        assert!(
            at("left_eye").x > 0.0
                && at("left_eye").z > nose.z
                && at("left_ear").x > at("left_eye").x
        );
        let (ankle, toe, small, heel) = (at("LAnkle"), at("LBigToe"), at("LSmallToe"), at("LHeel"));
        assert!(
            toe.y < ankle.y - 0.15 && heel.y > ankle.y + 0.03,
            "toe forward, heel behind"
        );
        assert!(
            toe.z < ankle.z - 0.03 && heel.z < ankle.z - 0.03,
            "both below the ankle"
        );
        assert!(toe.x < small.x, "the big toe is medial on the left foot");
        assert!(at("RBigToe").x > at("RSmallToe").x, "and on the right");
        assert!(
            at("left_thumb").x > at("left_pinky").x && at("right_thumb").x < at("right_pinky").x
        );
        assert!(
            at("left_index").z < at("LWrist").z - 0.05,
            "the knuckles hang below the wrist"
        );
    }
}
