//! The JSON readers: OpenPose's schema (and Pose2Sim's files in it),
//! MMPose's predictions, MediaPipe's landmarks.

use serde_json::Value;

use super::layouts::{KNOWN_COUNTS, MEDIAPIPE33};
use super::{Keypoint, KeypointLayout, Keypoints2d, KeypointsError, Place, Source, kind_of};

/// The layout of a frame's people: the first person's (by `count`), which
/// every other person must share; a frame without people has none
/// (an empty [`KeypointLayout::Named`]).
fn frame_layout(
    source: &Source<'_>,
    counts: &[usize],
    per_keypoint: usize,
    at: &Place,
    field: &str,
) -> Result<KeypointLayout, KeypointsError> {
    let Some(&first) = counts.first() else {
        return Ok(KeypointLayout::Named(Vec::new()));
    };
    let person_at = |person| Place {
        person: Some(person),
        ..at.clone()
    };
    let layout = KeypointLayout::from_count(first).ok_or_else(|| {
        source.count(
            &person_at(0),
            field,
            first * per_keypoint,
            if per_keypoint == 1 {
                format!("a layout has {KNOWN_COUNTS} keypoints")
            } else {
                format!("{per_keypoint} per keypoint of a layout of {KNOWN_COUNTS} keypoints")
            },
        )
    })?;
    if let Some(person) = counts.iter().position(|&c| c != first) {
        return Err(source.count(
            &person_at(person),
            field,
            counts[person] * per_keypoint,
            format!("person 0 has {}", first * per_keypoint),
        ));
    }
    Ok(layout)
}

/// Reads one OpenPose-style JSON file (one frame of one camera): OpenPose's
/// own, and Pose2Sim's in the same schema. `file` names it in the errors.
///
/// # Errors
/// Not JSON; no `people` list, or a person without `pose_keypoints_2d`; a
/// count that is not 3 per keypoint of a known layout, or that differs
/// between people; a value that is not a number; a negative confidence.
pub fn read_openpose_json(text: &str, file: &str) -> Result<Keypoints2d, KeypointsError> {
    const FIELD: &str = "pose_keypoints_2d";
    let source = Source { file };
    let root = source.parse(text)?;
    let top = Place::default();
    let people = source.list(&root, &top, "people")?;
    let mut values = Vec::with_capacity(people.len());
    for (person, record) in people.iter().enumerate() {
        let at = Place {
            person: Some(person),
            ..Place::default()
        };
        let list = source.list(record, &at, FIELD)?;
        if list.len() % 3 != 0 {
            return Err(source.count(
                &at,
                FIELD,
                list.len(),
                format!(
                    "3 per keypoint (x, y, confidence) of a layout of {KNOWN_COUNTS} keypoints"
                ),
            ));
        }
        values.push(list);
    }
    let counts: Vec<usize> = values.iter().map(|list| list.len() / 3).collect();
    let layout = frame_layout(&source, &counts, 3, &top, FIELD)?;
    let mut read = Vec::with_capacity(values.len());
    for (person, list) in values.iter().enumerate() {
        let mut keypoints = Vec::with_capacity(list.len() / 3);
        for (keypoint, triple) in list.chunks_exact(3).enumerate() {
            let at = Place {
                person: Some(person),
                keypoint: Some(keypoint),
                ..Place::default()
            };
            let mut xyc = [0.0; 3];
            for (offset, (slot, value)) in xyc.iter_mut().zip(triple).enumerate() {
                *slot =
                    source.number(value, &at, || format!("{FIELD}[{}]", 3 * keypoint + offset))?;
            }
            keypoints.push(
                source.keypoint(xyc.into(), &at, || format!("{FIELD}[{}]", 3 * keypoint + 2))?,
            );
        }
        read.push(keypoints);
    }
    Ok(Keypoints2d {
        layout,
        people: read,
        frame_label: None,
    })
}

/// Reads MMPose's (and RTMPose's) predictions: a list of frames, each
/// `{"instances": [...]}`; the inferencer's `{"instance_info": [{"frame_id":
/// …, "instances": [...]}, …]}`; or one image's list of instances. Each
/// instance holds `keypoints` (`[x, y]` per keypoint) and `keypoint_scores`
/// (one per keypoint); the layout follows from the count (17: COCO, 26:
/// HALPE, 33: MediaPipe's, 25: `BODY_25`, 18: COCO-18).
///
/// # Errors
/// Not JSON, or not of one of these shapes; keypoints that are not pairs
/// of numbers, scores of another count, a count of no known layout, people
/// of different counts in one frame, a negative score.
pub fn read_mmpose_json(text: &str, file: &str) -> Result<Vec<Keypoints2d>, KeypointsError> {
    let source = Source { file };
    let root = source.parse(text)?;
    let frames = mmpose_frames(&source, &root)?;
    let mut read = Vec::with_capacity(frames.len());
    for (frame, (frame_label, instances)) in frames.into_iter().enumerate() {
        let frame_at = Place {
            frame: Some(frame),
            ..Place::default()
        };
        let mut lists = Vec::with_capacity(instances.len());
        for (person, instance) in instances.iter().enumerate() {
            let at = Place {
                person: Some(person),
                ..frame_at.clone()
            };
            let keypoints = source.list(instance, &at, "keypoints")?;
            let scores = source.list(instance, &at, "keypoint_scores")?;
            if scores.len() != keypoints.len() {
                return Err(source.count(
                    &at,
                    "keypoint_scores",
                    scores.len(),
                    format!("one per keypoint ({})", keypoints.len()),
                ));
            }
            lists.push((keypoints, scores));
        }
        let counts: Vec<usize> = lists.iter().map(|(k, _)| k.len()).collect();
        let layout = frame_layout(&source, &counts, 1, &frame_at, "keypoints")?;
        let mut people = Vec::with_capacity(lists.len());
        for (person, (keypoints, scores)) in lists.into_iter().enumerate() {
            let at = Place {
                person: Some(person),
                ..frame_at.clone()
            };
            people.push(mmpose_person(&source, keypoints, scores, &at)?);
        }
        read.push(Keypoints2d {
            layout,
            people,
            frame_label,
        });
    }
    Ok(read)
}

/// An MMPose frame: its label and its instances.
type MmposeFrame<'v> = (Option<String>, &'v [Value]);

/// The frames of an MMPose file, each its label (`frame_id`) and
/// instances, in any of its three shapes.
fn mmpose_frames<'v>(
    source: &Source<'_>,
    root: &'v Value,
) -> Result<Vec<MmposeFrame<'v>>, KeypointsError> {
    let top = Place::default();
    let frame_at = |frame| Place {
        frame: Some(frame),
        ..Place::default()
    };
    match root {
        Value::Object(_) => source
            .list(root, &top, "instance_info")?
            .iter()
            .enumerate()
            .map(|(frame, record)| {
                let label = record.get("frame_id").map(|id| match id {
                    Value::String(s) => s.clone(),
                    other => other.to_string(),
                });
                Ok((label, source.list(record, &frame_at(frame), "instances")?))
            })
            .collect(),
        Value::Array(items)
            if !items.is_empty() && items.iter().all(|item| item.get("keypoints").is_some()) =>
        {
            Ok(vec![(None, items.as_slice())])
        }
        Value::Array(items) => items
            .iter()
            .enumerate()
            .map(|(frame, record)| Ok((None, source.list(record, &frame_at(frame), "instances")?)))
            .collect(),
        other => Err(source.shape(
            &top,
            "the top level",
            &format!(
                "{}, not a list of frames or an object with instance_info",
                kind_of(other)
            ),
        )),
    }
}

/// One MMPose instance's keypoints (`[x, y]` each) and scores, of one
/// length.
fn mmpose_person(
    source: &Source<'_>,
    keypoints: &[Value],
    scores: &[Value],
    person_at: &Place,
) -> Result<Vec<Option<Keypoint>>, KeypointsError> {
    let mut read = Vec::with_capacity(keypoints.len());
    for (keypoint, (pair, score)) in keypoints.iter().zip(scores).enumerate() {
        let at = Place {
            keypoint: Some(keypoint),
            ..person_at.clone()
        };
        let field = || format!("keypoints[{keypoint}]");
        let (u, v) = match pair.as_array().map(Vec::as_slice) {
            Some([x, y]) => (
                source.number(x, &at, || format!("keypoints[{keypoint}][0]"))?,
                source.number(y, &at, || format!("keypoints[{keypoint}][1]"))?,
            ),
            Some(other) => {
                return Err(source.count(&at, &field(), other.len(), "2 (x, y)".into()));
            }
            None => {
                return Err(source.shape(&at, &field(), &format!("{}, not [x, y]", kind_of(pair))));
            }
        };
        let score_field = || format!("keypoint_scores[{keypoint}]");
        let confidence = source.number(score, &at, score_field)?;
        read.push(source.keypoint((u, v, confidence), &at, score_field)?);
    }
    Ok(read)
}

/// Reads MediaPipe Pose's landmarks as JSON: one frame `{"landmarks":
/// [person, …]}` or a list of them, each person 33 objects with `x`, `y`
/// (fractions of the image's width and height), `z` (ignored) and
/// `visibility` (the confidence); `pose_landmarks` is read as `landmarks`.
/// `image_size_px` is the image's width and height, pixels.
///
/// # Errors
/// An image size of zero; not JSON, or not of this shape; a person of
/// another count than 33; `x`, `y` or `visibility` missing or not a
/// number; a negative visibility.
pub fn read_mediapipe_json(
    text: &str,
    file: &str,
    image_size_px: (u32, u32),
) -> Result<Vec<Keypoints2d>, KeypointsError> {
    let (width_px, height_px) = image_size_px;
    if width_px == 0 || height_px == 0 {
        return Err(KeypointsError::ImageSize {
            width_px,
            height_px,
        });
    }
    let source = Source { file };
    let root = source.parse(text)?;
    let frames: Vec<&Value> = match &root {
        Value::Array(items) => items.iter().collect(),
        single => vec![single],
    };
    let mut read = Vec::with_capacity(frames.len());
    for (frame, record) in frames.into_iter().enumerate() {
        let frame_at = Place {
            frame: Some(frame),
            ..Place::default()
        };
        let field = if record.get("landmarks").is_none() && record.get("pose_landmarks").is_some() {
            "pose_landmarks"
        } else {
            "landmarks"
        };
        let people = source.list(record, &frame_at, field)?;
        let mut read_people = Vec::with_capacity(people.len());
        for (person, landmarks) in people.iter().enumerate() {
            let at = Place {
                person: Some(person),
                ..frame_at.clone()
            };
            let Value::Array(landmarks) = landmarks else {
                return Err(source.shape(
                    &at,
                    field,
                    &format!("{}, not a list of landmarks", kind_of(landmarks)),
                ));
            };
            if landmarks.len() != MEDIAPIPE33.len() {
                return Err(source.count(
                    &at,
                    field,
                    landmarks.len(),
                    "MediaPipe Pose has 33 landmarks".into(),
                ));
            }
            let mut keypoints = Vec::with_capacity(landmarks.len());
            for (keypoint, landmark) in landmarks.iter().enumerate() {
                let at = Place {
                    keypoint: Some(keypoint),
                    ..at.clone()
                };
                let mut xyc = [0.0; 3];
                for (slot, name) in xyc.iter_mut().zip(["x", "y", "visibility"]) {
                    let value = landmark
                        .get(name)
                        .ok_or_else(|| source.shape(&at, name, "missing"))?;
                    *slot = source.number(value, &at, || name.to_owned())?;
                }
                let [x, y, visibility] = xyc;
                keypoints.push(source.keypoint(
                    (
                        x * f64::from(width_px) - 0.5,
                        y * f64::from(height_px) - 0.5,
                        visibility,
                    ),
                    &at,
                    || "visibility".to_owned(),
                )?);
            }
            read_people.push(keypoints);
        }
        read.push(Keypoints2d {
            layout: KeypointLayout::MediaPipe33,
            people: read_people,
            frame_label: None,
        });
    }
    Ok(read)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use nalgebra::Point2;

    use super::super::{OPENPOSE_COCO18, ValueProblem};
    use super::*;

    /// One frame of OpenPose 1.7 (`BODY_25`, 1920 × 1080): a person standing
    /// with the left small toe not detected, and a second person half out
    /// of the image; the face and hand fields OpenPose writes beside, empty.
    const OPENPOSE_FRAME: &str = r#"{"version":1.3,"people":[{"person_id":[-1],"pose_keypoints_2d":[962.044,230.87,0.640427,958.126,317.566,0.77949,884.337,321.759,0.555004,861.496,451.97,0.639046,849.976,571.139,0.867855,1033.135,315.368,0.607234,1058.241,447.171,0.748809,1071.258,566.091,0.574332,954.531,586.366,0.664482,908.219,588.379,0.729645,902.421,756.895,0.821369,896.945,921.436,0.854345,1002.597,583.636,0.883969,1010.465,754.936,0.632455,1015.801,917.007,0.788126,947.851,216.085,0.696629,975.404,216.182,0.772016,928.356,226.491,0.902999,993.663,224.361,0.805084,1008.405,962.069,0.916561,0,0,0,1018.332,934.074,0.630227,905.563,965.354,0.658284,882.589,961.301,0.926126,895.651,937.794,0.705975],"face_keypoints_2d":[],"hand_left_keypoints_2d":[],"hand_right_keypoints_2d":[],"pose_keypoints_3d":[],"face_keypoints_3d":[],"hand_left_keypoints_3d":[],"hand_right_keypoints_3d":[]},
{"person_id":[-1],"pose_keypoints_2d":[1890.2,240.1,0.41,1881.7,330.4,0.52,1822.9,333.0,0.49,1801.4,460.8,0.33,0,0,0,0,0,0,0,0,0,0,0,0,1878.5,596.0,0.37,1840.3,597.2,0.35,1833.6,760.0,0.31,0,0,0,0,0,0,0,0,0,0,0,0,1880.0,226.9,0.38,0,0,0,1860.4,236.2,0.44,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0],"face_keypoints_2d":[],"hand_left_keypoints_2d":[],"hand_right_keypoints_2d":[],"pose_keypoints_3d":[],"face_keypoints_3d":[],"hand_left_keypoints_3d":[],"hand_right_keypoints_3d":[]}]}"#;

    fn openpose_with(values: &str) -> String {
        format!(
            r#"{{"version":1.3,"people":[{{"person_id":[-1],"pose_keypoints_2d":[{values}]}}]}}"#
        )
    }

    /// `count` plausible keypoints as OpenPose-style values.
    fn triples(count: usize) -> String {
        (0..count)
            .map(|k| {
                format!(
                    "{:.3},{:.3},0.8",
                    600.0 + 7.0 * k as f64,
                    200.0 + 31.0 * k as f64
                )
            })
            .collect::<Vec<_>>()
            .join(",")
    }

    #[test]
    fn an_openpose_frame_reads_with_missing_keypoints() {
        let frame = read_openpose_json(OPENPOSE_FRAME, "000012_keypoints.json").unwrap();
        assert_eq!(frame.layout, KeypointLayout::Body25);
        assert_eq!(frame.people.len(), 2);
        let first = &frame.people[0];
        assert_eq!(first.len(), 25);
        let nose = first[0].unwrap();
        assert_eq!(nose.position_px, Point2::new(962.044, 230.87));
        assert!((nose.confidence - 0.640_427).abs() < 1e-15);
        assert_eq!(first[20], None, "LSmallToe has confidence 0");
        assert_eq!(first.iter().flatten().count(), 24);
        assert_eq!(frame.people[1].iter().flatten().count(), 9);
        // A frame without people.
        let empty = read_openpose_json(r#"{"version":1.3,"people":[]}"#, "f.json").unwrap();
        assert!(empty.people.is_empty() && empty.layout.is_empty());
    }

    #[test]
    fn pose2sim_files_in_openpose_schema_give_their_layout_by_the_count() {
        for (count, layout) in [
            (17, KeypointLayout::Coco17),
            (26, KeypointLayout::Halpe26),
            (33, KeypointLayout::MediaPipe33),
            (25, KeypointLayout::Body25),
        ] {
            let frame =
                read_openpose_json(&openpose_with(&triples(count)), "cam01_000001.json").unwrap();
            assert_eq!(frame.layout, layout);
            assert_eq!(frame.people[0].len(), count);
            assert_eq!(
                frame.people[0][3].unwrap().position_px,
                Point2::new(621.0, 293.0)
            );
        }
        let coco18 = read_openpose_json(&openpose_with(&triples(18)), "f.json").unwrap();
        assert_eq!(coco18.layout.names(), OPENPOSE_COCO18);
    }

    #[test]
    fn malformed_openpose_files_are_refused_naming_the_place() {
        let file = "cam2/000007_keypoints.json";
        let read = |text: &str| read_openpose_json(text, file).unwrap_err();
        // 74 values: not triples.
        let all = triples(25);
        let values: Vec<&str> = all.split(',').collect();
        let error = read(&openpose_with(&values[..74].join(",")));
        assert!(
            matches!(&error, KeypointsError::Count { at, found: 74, field, .. } if at.person == Some(0) && field == "pose_keypoints_2d"),
            "{error}"
        );
        assert!(error.to_string().starts_with(file), "{error}");
        // 20 triples: no layout.
        let error = read(&openpose_with(&triples(20)));
        assert!(
            matches!(error, KeypointsError::Count { found: 60, .. }),
            "{error}"
        );
        // A string among the numbers.
        let mut bad = values.clone();
        bad[7] = "\"0.8\"";
        let error = read(&openpose_with(&bad.join(",")));
        assert!(
            matches!(&error, KeypointsError::Value { at, field, problem: ValueProblem::NotANumber(_), .. }
                if at.person == Some(0) && at.keypoint == Some(2) && field == "pose_keypoints_2d[7]"),
            "{error}"
        );
        // NaN as Python's json writes it: not JSON.
        let mut nan = values.clone();
        nan[4] = "NaN";
        let error = read(&openpose_with(&nan.join(",")));
        assert!(
            matches!(error, KeypointsError::Json { line: 1, .. }),
            "{error}"
        );
        // Cut short.
        let error = read(&OPENPOSE_FRAME[..OPENPOSE_FRAME.len() / 2]);
        assert!(matches!(error, KeypointsError::Json { .. }), "{error}");
        // A negative confidence.
        let mut negative = values.clone();
        negative[5] = "-0.2";
        let error = read(&openpose_with(&negative.join(",")));
        assert!(
            matches!(
                error,
                KeypointsError::Value {
                    problem: ValueProblem::NegativeConfidence(_),
                    ..
                }
            ),
            "{error}"
        );
        // Two people of different layouts.
        let mixed = format!(
            r#"{{"people":[{{"pose_keypoints_2d":[{}]}},{{"pose_keypoints_2d":[{}]}}]}}"#,
            triples(25),
            triples(17)
        );
        let error = read(&mixed);
        assert!(
            matches!(&error, KeypointsError::Count { at, found: 51, .. } if at.person == Some(1)),
            "{error}"
        );
        // No people list, a person without keypoints.
        assert!(matches!(
            read(r#"{"version":1.3}"#),
            KeypointsError::Shape { .. }
        ));
        let error = read(r#"{"people":[{"person_id":[-1]}]}"#);
        assert!(
            matches!(&error, KeypointsError::Shape { field, .. } if field == "pose_keypoints_2d"),
            "{error}"
        );
    }

    /// One instance of RTMPose (COCO-17) as MMPose writes it.
    fn mmpose_instance(shift_px: f64) -> String {
        let keypoints: Vec<String> = (0..17)
            .map(|k| {
                format!(
                    "[{:.4},{:.4}]",
                    412.5 + shift_px + 3.1 * f64::from(k),
                    96.25 + 22.7 * f64::from(k)
                )
            })
            .collect();
        let scores: Vec<String> = (0..17)
            .map(|k| format!("{:.4}", 0.93 - 0.02 * f64::from(k)))
            .collect();
        format!(
            r#"{{"keypoints":[{}],"keypoint_scores":[{}],"bbox":[[380.1,60.2,520.7,480.9]],"bbox_score":0.97}}"#,
            keypoints.join(","),
            scores.join(",")
        )
    }

    #[test]
    fn mmpose_predictions_read_in_each_of_their_shapes() {
        let frames = format!(
            r#"[{{"instances":[{},{}]}},{{"instances":[]}},{{"instances":[{}]}}]"#,
            mmpose_instance(0.0),
            mmpose_instance(300.0),
            mmpose_instance(2.0)
        );
        let read = read_mmpose_json(&frames, "preds.json").unwrap();
        assert_eq!(read.len(), 3);
        assert_eq!(read[0].layout, KeypointLayout::Coco17);
        assert_eq!(read[0].people.len(), 2);
        assert!(read[1].people.is_empty());
        let k = read[2].people[0][1].unwrap();
        assert_eq!(k.position_px, Point2::new(417.6, 118.95));
        assert!((k.confidence - 0.91).abs() < 1e-12);
        let video = format!(
            r#"{{"meta_info":{{"dataset_name":"coco"}},"instance_info":[{{"frame_id":1,"instances":[{}]}},{{"frame_id":2,"instances":[{}]}}]}}"#,
            mmpose_instance(0.0),
            mmpose_instance(1.0)
        );
        let read = read_mmpose_json(&video, "results_walk.json").unwrap();
        assert_eq!(read.len(), 2);
        assert_eq!(read[1].frame_label.as_deref(), Some("2"));
        let image = format!("[{},{}]", mmpose_instance(0.0), mmpose_instance(5.0));
        let read = read_mmpose_json(&image, "img.json").unwrap();
        assert_eq!(read.len(), 1);
        assert_eq!(read[0].people.len(), 2);
    }

    #[test]
    fn malformed_mmpose_predictions_are_refused_naming_the_place() {
        let read = |text: String| read_mmpose_json(&text, "preds.json").unwrap_err();
        let good = mmpose_instance(0.0);
        // A score missing.
        let error = read(format!(
            r#"[{{"instances":[{}]}}]"#,
            good.replace(",0.9100", "")
        ));
        assert!(
            matches!(&error, KeypointsError::Count { field, found: 16, .. } if field == "keypoint_scores"),
            "{error}"
        );
        // A keypoint of three values.
        let error = read(format!(
            r#"[{{"instances":[{}]}}]"#,
            good.replace("[415.6000,118.9500]", "[415.6,118.95,0.3]")
        ));
        assert!(
            matches!(&error, KeypointsError::Count { at, found: 3, .. } if at.keypoint == Some(1)),
            "{error}"
        );
        // A coordinate that is not a number.
        let error = read(format!(
            r#"[{{"instances":[]}},{{"instances":[{}]}}]"#,
            good.replace("118.9500", "null")
        ));
        assert!(
            matches!(&error, KeypointsError::Value { at, field, problem: ValueProblem::NotANumber(_), .. }
                if at.frame == Some(1) && at.person == Some(0) && field == "keypoints[1][1]"),
            "{error}"
        );
        // Truncated.
        let error = read(format!(r#"[{{"instances":[{good}"#));
        assert!(matches!(error, KeypointsError::Json { .. }), "{error}");
        // A frame without instances.
        let error = read(r#"[{"frame_id":3}]"#.into());
        assert!(
            matches!(&error, KeypointsError::Shape { at, field, .. } if at.frame == Some(0) && field == "instances"),
            "{error}"
        );
    }

    /// One frame of MediaPipe Pose: a person at the middle of a 1280 × 720
    /// image, the right foot out of view (visibility near 0).
    fn mediapipe_frame(count: usize) -> String {
        let landmarks: Vec<String> = (0..count)
            .map(|k| {
                let visibility = if k >= 30 {
                    0.0
                } else {
                    0.9991 - 0.01 * k as f64
                };
                format!(
                    r#"{{"x":{:.6},"y":{:.6},"z":{:.6},"visibility":{visibility:.4}}}"#,
                    0.5 + 0.004 * (k as f64 - 16.0),
                    0.2 + 0.02 * k as f64,
                    -0.1 + 0.003 * k as f64
                )
            })
            .collect();
        format!(r#"{{"landmarks":[[{}]]}}"#, landmarks.join(","))
    }

    #[test]
    fn mediapipe_landmarks_read_scaled_to_the_image() {
        let frames = read_mediapipe_json(&mediapipe_frame(33), "pose.json", (1280, 720)).unwrap();
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].layout, KeypointLayout::MediaPipe33);
        let nose = frames[0].people[0][0].unwrap();
        // x = 0.436 of the width from its left edge, the first pixel's
        // centre half a pixel in.
        assert!((nose.position_px.x - (0.436 * 1280.0 - 0.5)).abs() < 1e-9);
        assert!((nose.position_px.y - (0.2 * 720.0 - 0.5)).abs() < 1e-9);
        assert!((nose.confidence - 0.9991).abs() < 1e-15);
        assert_eq!(frames[0].people[0][31], None, "visibility 0");
        let list = format!("[{},{}]", mediapipe_frame(33), r#"{"landmarks":[]}"#);
        let frames = read_mediapipe_json(&list, "pose.json", (1280, 720)).unwrap();
        assert_eq!(frames.len(), 2);
        assert!(frames[1].people.is_empty());
    }

    #[test]
    fn malformed_mediapipe_files_are_refused_naming_the_place() {
        let read = |text: &str| read_mediapipe_json(text, "pose.json", (1280, 720)).unwrap_err();
        let error = read(&mediapipe_frame(32));
        assert!(
            matches!(&error, KeypointsError::Count { at, found: 32, .. } if at.person == Some(0)),
            "{error}"
        );
        let error = read(&mediapipe_frame(33).replacen(r#","visibility":0.9991"#, "", 1));
        assert!(
            matches!(&error, KeypointsError::Shape { at, field, .. } if at.keypoint == Some(0) && field == "visibility"),
            "{error}"
        );
        let error = read(&mediapipe_frame(33).replacen(r#""y":0.200000"#, r#""y":"0.2""#, 1));
        assert!(
            matches!(&error, KeypointsError::Value { field, .. } if field == "y"),
            "{error}"
        );
        let error = read(&mediapipe_frame(33).replacen("0.200000", "NaN", 1));
        assert!(matches!(error, KeypointsError::Json { .. }), "{error}");
        let text = mediapipe_frame(33);
        assert!(matches!(
            read(&text[..text.len() - 10]),
            KeypointsError::Json { .. }
        ));
        assert_eq!(
            read_mediapipe_json(&text, "pose.json", (0, 720)).unwrap_err(),
            KeypointsError::ImageSize {
                width_px: 0,
                height_px: 720
            }
        );
    }
}
