//! The worker's replies for a fitted motion: [`Reply::Fitted`] (the report,
//! the download texts and the 3-D view's parts), [`Reply::Skin`] (the
//! complete animation model's skin on the fitted body) and [`Reply::Glb`]
//! (the animated body as glTF binary).

use solver::body::BodyModel;
use solver::body::skin::SkinMesh;
use solver::body::untangle::FrameOffsets;
use solver::formats::points::{PointRecord, PointsFile, PointsFrame};
use solver::formats::trajectories::TrajectoriesFile;
use solver::pipeline::anonymous_trajectories;
use solver::synth::walker::AngleErrors;
use solver::workflow::SyntheticMotion;
use wasm_bindgen::JsValue;
use web_sys::DedicatedWorkerGlobalScope;

use crate::worker::reply::post_progress;
use crate::worker_protocol::{self, AngleCurve, FITTED_TEXTS, Fitted, Payload, Reply, TruthAngles};

/// The points as `bodycap reconstruct`'s `points.json` has them (without
/// the per-view target indices).
fn points_file(motion: &SyntheticMotion) -> PointsFile {
    PointsFile {
        frames: motion
            .points
            .iter()
            .zip(&motion.ray_rms_m)
            .enumerate()
            .map(|(sequence, (points, rays))| PointsFrame {
                sequence: sequence as u64,
                points: points
                    .iter()
                    .zip(rays)
                    .map(|(p, r)| PointRecord::at(p, *r))
                    .collect(),
                ..PointsFrame::default()
            })
            .collect(),
    }
}

/// Degrees-of-freedom shown as curves: flexions of the legs and arms.
const PLOTTED_DOFS: [&str; 6] = [
    "LeftUpLeg.flex",
    "RightUpLeg.flex",
    "LeftLeg.flex",
    "RightLeg.flex",
    "LeftArm.flex",
    "RightArm.flex",
];

/// The [`Fitted`] report; `cameras` says which cameras reconstructed it,
/// `limbs` how many the payload's `body` has per frame.
fn fitted(model: &BodyModel, motion: &SyntheticMotion, cameras: &str, limbs: usize) -> Fitted {
    let fitted = &motion.fitted;
    let curves = PLOTTED_DOFS
        .iter()
        .filter_map(|name| {
            let index = model.dofs.iter().position(|d| d.name == *name)?;
            Some(AngleCurve {
                name: (*name).to_owned(),
                degrees: fitted.poses.iter().map(|p| p[index].to_degrees()).collect(),
            })
        })
        .collect();
    Fitted {
        cameras: cameras.to_owned(),
        frames: fitted.poses.len(),
        frame_time_s: motion.frame_time_s,
        named: fitted.labels.marker_of.iter().flatten().count(),
        markers: motion.marker_set.markers.len(),
        trajectories: motion.tracks.trajectories.len(),
        rms_mm: fitted.rms_m * 1e3,
        skipped: fitted.skipped.clone(),
        ray_rms_mm: motion.ray_rms_m.iter().flatten().map(|r| r * 1e3).collect(),
        curves,
        truth_angles: None,
        limbs,
    }
}

/// The [`FITTED_TEXTS`] of `motion`, in their order.
fn fitted_texts(model: &BodyModel, motion: &SyntheticMotion) -> Result<[String; 4], String> {
    let fitted = &motion.fitted;
    let trajectories = TrajectoriesFile {
        frame_rate_hz: 1.0 / motion.frame_time_s,
        frames: motion.points.len(),
        trajectories: anonymous_trajectories(&motion.tracks.trajectories),
    };
    let refused = |e: solver::body::PoseLengthError| format!("the fitted motion: {e}");
    Ok([
        solver::export::to_bvh(model, &fitted.shape, &fitted.poses, motion.frame_time_s)
            .map_err(refused)?,
        solver::export::angles_csv(model, &fitted.poses, motion.frame_time_s).map_err(refused)?,
        points_file(motion).to_json().unwrap_or_default(),
        // Serialising numbers and nulls cannot fail.
        trajectories.to_json().unwrap_or_default(),
    ])
}

/// A fitted motion's body: its shape and one pose per frame.
pub(super) type FittedBody = (Vec<f64>, Vec<Vec<f64>>);

/// Builds the skin, posts [`Reply::Fitted`] and [`Reply::Skin`], then the
/// animated body as [`Reply::Glb`]; returns the fitted body, or why the
/// fitted motion cannot be exported.
/// `truth`: the fit against the synthetic walker's joint angles, when the
/// sets are the built-in scene's.
pub(super) fn post_fitted(
    scope: &DedicatedWorkerGlobalScope,
    motion: &SyntheticMotion,
    cameras: &str,
    truth: Option<AngleErrors>,
    skin_levels: usize,
) -> Result<FittedBody, String> {
    post_progress(
        scope,
        "building the skin (metaballs, B-spline patches)",
        0,
        1,
    );
    let model = BodyModel::standard();
    let shape = &motion.fitted.shape;
    let body = solver::body::metaballs::MetaballBody::standard(&model, shape);
    let config = solver::body::skin::SkinConfig {
        subdivision_levels: skin_levels,
        ..solver::body::skin::SkinConfig::default()
    };
    let skin = SkinMesh::build(&model, shape, &body, &config).map_err(|e| e.to_string());
    let skin = untangle_motion(scope, &model, skin, shape, &motion.fitted.poses);
    let ellipsoids = body_frames(&model, shape, &motion.fitted.poses);
    let limbs = ellipsoids.first().map_or(0, Vec::len);
    let mut report = fitted(&model, motion, cameras, limbs);
    report.truth_angles = truth.map(|truth| TruthAngles {
        rms_deg: truth.rms_deg,
        max_deg: truth.max_deg,
        dofs: truth.dofs,
        compared: truth.compared,
    });
    let parts = fitted_parts(motion, &ellipsoids, limbs);
    for (text, value) in FITTED_TEXTS.iter().zip(fitted_texts(&model, motion)?) {
        parts.set(text.field, &JsValue::from_str(&value));
    }
    worker_protocol::post_or_warn(scope, &Reply::Fitted(Box::new(report)), parts);
    post_skin(scope, &model, &skin, shape, &motion.fitted.poses);
    if let Ok((skin, untangled)) = &skin {
        match solver::gltf::to_glb_untangled(
            &model,
            shape,
            skin,
            &motion.fitted.poses,
            untangled,
            motion.frame_time_s,
        ) {
            Ok(glb) => worker_protocol::post_or_warn(scope, &Reply::Glb, Payload::bytes(&glb)),
            Err(error) => web_sys::console::warn_1(&format!("bodycap: no glTF: {error}").into()),
        }
    }
    Ok((shape.clone(), motion.fitted.poses.clone()))
}

/// A rigid frame as `[tx, ty, tz, qi, qj, qk, qw]`.
fn frame_values(frame: &nalgebra::Isometry3<f64>) -> [f64; 7] {
    let (t, q) = (frame.translation.vector, frame.rotation);
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// The payload of [`Reply::Fitted`] but for its texts: the 3-D view's
/// parts as typed arrays (see [`Reply::Fitted`]); `body` per frame `limbs`
/// ellipsoids (see [`body_frames`]).
fn fitted_parts(motion: &SyntheticMotion, body: &[Vec<[f64; 12]>], limbs: usize) -> Payload {
    let parts = Payload::object();
    let body: Vec<f32> = body
        .iter()
        .filter(|frame| frame.len() == limbs)
        .flatten()
        .flatten()
        .map(|&v| v as f32)
        .collect();
    parts.typed("body", js_sys::Float32Array::from(&body[..]));
    let xyz = |p: &solver::camera::Point3<f64>| [p.x as f32, p.y as f32, p.z as f32];
    let points: Vec<f32> = motion.points.iter().flatten().flat_map(xyz).collect();
    let counts: Vec<u32> = motion.points.iter().map(|p| p.len() as u32).collect();
    parts.typed("points", js_sys::Float32Array::from(&points[..]));
    parts.typed("point_counts", js_sys::Uint32Array::from(&counts[..]));
    let trajectories = &motion.tracks.trajectories;
    let samples: Vec<f32> = trajectories
        .iter()
        .flat_map(|t| &t.points)
        .flat_map(|p| p.as_ref().map_or([f32::NAN; 3], xyz))
        .collect();
    let lengths: Vec<u32> = trajectories.iter().map(|t| t.points.len() as u32).collect();
    parts.typed("trajectories", js_sys::Float32Array::from(&samples[..]));
    parts.typed(
        "trajectory_lengths",
        js_sys::Uint32Array::from(&lengths[..]),
    );
    parts
}

/// Posts the complete animation model's skin on the fitted body, for the
/// page to pose, as [`Reply::Skin`] with a payload of typed arrays:
/// `positions_bind` (`Float32Array`, x y z per vertex, metres),
/// `triangles` (`Uint32Array`, three corners each), `joints` (`Uint16Array`)
/// and `weights` (`Float32Array`), four per vertex; `world_from_joint_bind`
/// (`Float32Array`, `[tx, ty, tz, qi, qj, qk, qw]` per joint),
/// `joint_frames` (`Float32Array`, the same per joint per frame of `poses`)
/// and `parents` (`Int32Array`, −1 for the root); the knees' and elbows'
/// contacts as `contact_joints`, `contact_counts`, `contact_vertices` and
/// `contact_limits` ([`solver::body::contact::ContactArrays`]), the upper
/// arms' with the trunk as `side_…` ([`solver::body::contact::SideArrays`]),
/// and each frame's untangling of the shoulders and hips as
/// `untangle_counts`, `untangle_vertices` and `untangle_offsets`
/// ([`solver::body::untangle::FrameOffsets`]).
/// Its `error` (and no payload) if the skin could not be built.
pub(super) fn post_skin(
    scope: &DedicatedWorkerGlobalScope,
    model: &BodyModel,
    skin: &Result<(SkinMesh, FrameOffsets), String>,
    shape: &[f64],
    poses: &[Vec<f64>],
) {
    let message = Payload::object();
    let error = match skin {
        Ok((skin, untangled)) => {
            let positions: Vec<f32> = skin
                .positions_bind
                .iter()
                .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect();
            message.typed("positions_bind", js_sys::Float32Array::from(&positions[..]));
            let triangles: Vec<u32> = skin.triangles.iter().flatten().copied().collect();
            message.typed("triangles", js_sys::Uint32Array::from(&triangles[..]));
            let (joints, weights): (Vec<u16>, Vec<f32>) =
                skin.influences.iter().flatten().copied().unzip();
            message.typed("joints", js_sys::Uint16Array::from(&joints[..]));
            message.typed("weights", js_sys::Float32Array::from(&weights[..]));
            let frames = |frames: &[nalgebra::Isometry3<f64>]| -> Vec<f32> {
                frames
                    .iter()
                    .flat_map(|f| frame_values(f).map(|v| v as f32))
                    .collect()
            };
            let bind = frames(&skin.world_from_joint_bind);
            message.typed(
                "world_from_joint_bind",
                js_sys::Float32Array::from(&bind[..]),
            );
            let per_frame: Vec<f32> = poses
                .iter()
                // Every pose's length was checked by the untangling.
                .flat_map(|pose| {
                    model
                        .forward(shape, pose)
                        .map(|k| frames(&k.world_from_joint))
                        .unwrap_or_default()
                })
                .collect();
            message.typed("joint_frames", js_sys::Float32Array::from(&per_frame[..]));
            let parents: Vec<i32> = model
                .joints
                .iter()
                .map(|j| j.parent.map_or(-1, |p| p as i32))
                .collect();
            message.typed("parents", js_sys::Int32Array::from(&parents[..]));
            let contacts = solver::body::contact::ContactArrays::of(&skin.contacts);
            message.typed(
                "contact_joints",
                js_sys::Uint16Array::from(&contacts.joints[..]),
            );
            message.typed(
                "contact_counts",
                js_sys::Uint32Array::from(&contacts.counts[..]),
            );
            message.typed(
                "contact_vertices",
                js_sys::Uint32Array::from(&contacts.vertices[..]),
            );
            message.typed(
                "contact_limits",
                js_sys::Float32Array::from(&contacts.limits_m[..]),
            );
            let sides = solver::body::contact::SideArrays::of(&skin.sides);
            for (name, values) in [
                ("side_metaball_counts", &sides.metaball_counts),
                ("side_vertex_counts", &sides.vertex_counts),
                ("side_vertices", &sides.vertices),
            ] {
                message.typed(name, js_sys::Uint32Array::from(&values[..]));
            }
            message.typed(
                "side_metaball_joints",
                js_sys::Uint16Array::from(&sides.metaball_joints[..]),
            );
            for (name, values) in [
                ("side_metaballs", &sides.metaballs),
                ("side_levels", &sides.levels),
            ] {
                message.typed(name, js_sys::Float32Array::from(&values[..]));
            }
            for (name, values) in [
                ("untangle_counts", &untangled.counts),
                ("untangle_vertices", &untangled.vertices),
            ] {
                message.typed(name, js_sys::Uint32Array::from(&values[..]));
            }
            message.typed(
                "untangle_offsets",
                js_sys::Float32Array::from(&untangled.offsets_m[..]),
            );
            None
        }
        Err(error) => Some(error.clone()),
    };
    let payload = if error.is_some() {
        Payload::none()
    } else {
        message
    };
    worker_protocol::post_or_warn(scope, &Reply::Skin { error }, payload);
}

/// The skin with its untangling in each frame of `poses`, done once
/// ([`SkinMesh::untangling_offsets`]: the page and the `.glb` export share it)
/// and said so in a progress message. Called before the stage's summary
/// message, which the progress would overwrite.
pub(super) fn untangle_motion(
    scope: &DedicatedWorkerGlobalScope,
    model: &BodyModel,
    skin: Result<SkinMesh, String>,
    shape: &[f64],
    poses: &[Vec<f64>],
) -> Result<(SkinMesh, FrameOffsets), String> {
    let skin = skin?;
    post_progress(
        scope,
        "untangling the skin's shoulders and hips in each frame",
        0,
        poses.len(),
    );
    let untangled = skin
        .untangling_offsets(model, shape, poses)
        .map_err(|e| e.to_string())?;
    Ok((skin, untangled))
}

/// Per frame, per joint with a bone, its ellipsoid: centre and the three
/// semi-axes in the world, `[cx, cy, cz, ax, ay, az, bx, by, bz, lx, ly, lz]`
/// (metres; the last is along the bone).
fn body_frames(model: &BodyModel, shape: &[f64], poses: &[Vec<f64>]) -> Vec<Vec<[f64; 12]>> {
    poses
        .iter()
        .map(|pose| {
            // A pose of another length than the model's has no ellipsoids.
            let Ok(kinematics) = model.forward(shape, pose) else {
                return Vec::new();
            };
            model
                .joints
                .iter()
                .zip(&kinematics.world_from_joint)
                .filter_map(|(joint, frame)| {
                    let half_length = 0.5 * shape.get(joint.length).copied()?;
                    let half_width = shape.get(joint.width).copied()?;
                    if !(half_length > 0.0 && half_width > 0.0) {
                        return None;
                    }
                    let centre = frame * solver::camera::Point3::new(0.0, 0.0, half_length);
                    let axis = |v: nalgebra::Vector3<f64>| frame.rotation * v;
                    let (a, b, l) = (
                        axis(nalgebra::Vector3::x() * half_width),
                        axis(nalgebra::Vector3::y() * half_width),
                        axis(nalgebra::Vector3::z() * half_length),
                    );
                    Some([
                        centre.x, centre.y, centre.z, a.x, a.y, a.z, b.x, b.y, b.z, l.x, l.y, l.z,
                    ])
                })
                .collect()
        })
        .collect()
}
