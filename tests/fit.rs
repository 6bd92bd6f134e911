//! `bodycap fit` end to end: a TRC of the standard body's 60 markers (y up,
//! millimetres, 0.5 mm noise) walking through random smooth poses, fitted
//! back to joint angles and dimensions, the BVH read back.

use std::fmt::Write as _;

use anyhow::Context as _;
use bodycap_tests::bridge::ScratchWebDir;
use bridge::commands::fit::{self, FitArgs, HipCentreArg};
use solver::body::{BodyModel, DofKind};
use solver::fit::BodyState;
use solver::fit::markers::MarkerSet;

/// The truth: `frames` smooth poses and a body 4 % taller than standard.
fn truth(model: &BodyModel, frames: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
    let shape: Vec<f64> = model.standard_shape.iter().map(|v| v * 1.04).collect();
    let poses = (0..frames)
        .map(|f| {
            let t = f as f64 / 25.0;
            model
                .dofs
                .iter()
                .enumerate()
                .map(|(k, dof)| {
                    let phase = (k as f64 * 0.77).sin() * 3.0;
                    let wave = (std::f64::consts::TAU * t / 1.3 + phase).sin();
                    match dof.kind {
                        DofKind::Translation(_) if dof.name == "Hips.z" => 0.95,
                        DofKind::Translation(_) => 0.3 * wave,
                        DofKind::Rotation(_) => {
                            let (low, high) = dof.limits;
                            (0.35 * wave).clamp(low + 0.05, high - 0.05)
                        }
                    }
                })
                .collect()
        })
        .collect();
    (shape, poses)
}

fn trc_text(model: &BodyModel, set: &MarkerSet, shape: &[f64], poses: &[Vec<f64>]) -> String {
    trc_text_with_noise(model, set, shape, poses, 0.0005)
}

/// [`trc_text`] with deterministic noise of amplitude `noise_m`.
fn trc_text_with_noise(
    model: &BodyModel,
    set: &MarkerSet,
    shape: &[f64],
    poses: &[Vec<f64>],
    noise_m: f64,
) -> String {
    let mut text = String::from("PathFileType\t4\t(X/Y/Z)\tsynthetic.trc\n");
    text.push_str("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n");
    let _ = writeln!(
        text,
        "25\t25\t{}\t{}\tmm\t25\t1\t{}",
        poses.len(),
        set.markers.len(),
        poses.len()
    );
    text.push_str("Frame#\tTime");
    for marker in &set.markers {
        let _ = write!(text, "\t{}\t\t", marker.name);
    }
    text.push_str("\n\t");
    for k in 1..=set.markers.len() {
        let _ = write!(text, "\tX{k}\tY{k}\tZ{k}");
    }
    text.push('\n');
    for (f, pose) in poses.iter().enumerate() {
        let state = BodyState {
            shape: shape.to_vec(),
            pose: pose.clone(),
        };
        let _ = write!(text, "{}\t{:.4}", f + 1, f as f64 / 25.0);
        for (m, p) in set
            .positions(model, &state)
            .unwrap_or_else(|e| panic!("{e}"))
            .iter()
            .enumerate()
        {
            // Deterministic noise; y up: (x, z, −y).
            let n = |axis: usize| noise_m * ((f * 131 + m * 17 + axis * 7) as f64).sin();
            let _ = write!(
                text,
                "\t{:.3}\t{:.3}\t{:.3}",
                (p.x + n(0)) * 1e3,
                (p.z + n(1)) * 1e3,
                (-p.y + n(2)) * 1e3
            );
        }
        text.push('\n');
    }
    text
}

fn args(dir: &std::path::Path) -> FitArgs {
    FitArgs {
        input: dir.join("walk.trc"),
        markers: dir.join("markers.json"),
        out: dir.join("motion.bvh"),
        angles: Some(dir.join("angles.csv")),
        up: None,
        sigma: 0.0005,
        shape_frames: 10,
        smoothness: None,
        keep_placement: false,
        max_gap_s: 0.2,
        static_trial: None,
        markers_out: None,
        functional: None,
        hip_centre: HipCentreArg::Harrington,
    }
}

/// The same fit written as glTF: the joints named as the BVH's, as many
/// frames.
fn same_fit_as_gltf(
    dir: &std::path::Path,
    model: &BodyModel,
    bvh: &solver::bvh::Motion,
) -> anyhow::Result<()> {
    let glb_args = FitArgs {
        out: dir.join("motion.glb"),
        angles: None,
        ..args(dir)
    };
    fit::run(&glb_args)?;
    let glb = std::fs::read(dir.join("motion.glb"))?;
    assert_eq!(&glb[..4], b"glTF");
    let json_length = u32::from_le_bytes(glb[12..16].try_into()?) as usize;
    let document: serde_json::Value = serde_json::from_slice(&glb[20..20 + json_length])?;
    let node_names: Vec<&str> = document["nodes"]
        .as_array()
        .map(|nodes| nodes.iter().filter_map(|n| n["name"].as_str()).collect())
        .unwrap_or_default();
    // (The BVH's end sites, `…_end`, are bone tips, not joints.)
    for joint in bvh.joints.iter().filter(|j| !j.name.ends_with("_end")) {
        assert!(node_names.contains(&joint.name.as_str()), "{}", joint.name);
    }
    assert_eq!(
        bvh.joints
            .iter()
            .filter(|j| !j.name.ends_with("_end"))
            .count(),
        model.joints.len()
    );
    let input = document["animations"][0]["samplers"][0]["input"]
        .as_u64()
        .unwrap_or(u64::MAX) as usize;
    assert_eq!(document["accessors"][input]["count"], bvh.frames.len());
    // For the Khronos validator and Blender (`cargo xtask test`).
    if let Some(check) = std::env::var_os("BODYCAP_BVH_CHECK_DIR") {
        let check = std::path::PathBuf::from(check);
        std::fs::create_dir_all(&check)?;
        std::fs::write(check.join("motion.glb"), &glb)?;
        let joints: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
        let targets = document["meshes"][0]["primitives"][0]["targets"]
            .as_array()
            .map_or(0, Vec::len);
        std::fs::write(
            check.join("gltf_expected.json"),
            serde_json::json!({ "joints": joints, "frames": bvh.frames.len(), "targets": targets })
                .to_string(),
        )?;
    }
    Ok(())
}

#[test]
fn a_trc_fits_to_angles_and_plays_back_from_bvh() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("fit-trc")?;
    let model = BodyModel::standard();
    let set = MarkerSet::standard(&model);
    let (shape, poses) = truth(&model, 40);
    std::fs::write(
        scratch.path().join("walk.trc"),
        trc_text(&model, &set, &shape, &poses),
    )?;
    std::fs::write(scratch.path().join("markers.json"), set.to_json(&model))?;
    let summary = fit::run(&args(scratch.path()))?;
    assert_eq!(summary.frames, 40);
    assert!(summary.skipped.is_empty());
    println!("fit: marker RMS {:.3} mm", summary.rms_m * 1e3);
    assert!(summary.rms_m < 0.001);
    let rms = angle_rms_deg(&model, &summary.poses, &poses);
    println!("fit: joint-angle RMS {rms:.3}°");
    assert!(rms < 1.0, "joint-angle RMS {rms}°");
    for joint in &model.joints {
        let has_child = model
            .joints
            .iter()
            .any(|j| j.parent.is_some_and(|p| model.joints[p].name == joint.name));
        if has_child {
            let error =
                (summary.shape[joint.length] - shape[joint.length]).abs() / shape[joint.length];
            assert!(
                error < 0.01,
                "{}: length off by {:.2} %",
                joint.name,
                error * 100.0
            );
        }
    }
    // The BVH plays back to the fitted joint positions.
    let bvh = solver::bvh::Motion::parse(
        &std::fs::read_to_string(scratch.path().join("motion.bvh"))?,
        solver::export::BVH_METRES_PER_UNIT,
    )?;
    assert_eq!(bvh.frames.len(), 40);
    for (f, pose) in summary.poses.iter().enumerate().step_by(7) {
        let ours = model
            .joint_positions(&summary.shape, pose)
            .unwrap_or_else(|e| panic!("{e}"));
        let played = bvh.joint_positions(f);
        for (index, joint) in model.joints.iter().enumerate() {
            let b = bvh
                .joints
                .iter()
                .position(|j| j.name == joint.name)
                .expect("joint");
            assert!(
                (played[b] - ours[index]).norm() < 1e-3,
                "frame {f} {}",
                joint.name
            );
        }
    }
    same_fit_as_gltf(scratch.path(), &model, &bvh)?;
    // For the independent reader (`tests/bvh_independent.py`, run by
    // `cargo xtask test`): the BVH and every joint's expected position in BVH
    // axes (x, z, −y) and units.
    if let Some(dir) = std::env::var_os("BODYCAP_BVH_CHECK_DIR") {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir)?;
        std::fs::copy(scratch.path().join("motion.bvh"), dir.join("motion.bvh"))?;
        let unit = solver::export::BVH_METRES_PER_UNIT;
        let frames: Vec<serde_json::Value> = summary
            .poses
            .iter()
            .map(|pose| {
                let positions = model
                    .joint_positions(&summary.shape, pose)
                    .unwrap_or_else(|e| panic!("{e}"));
                serde_json::Value::Object(
                    model
                        .joints
                        .iter()
                        .zip(&positions)
                        .map(|(joint, p)| {
                            (
                                joint.name.clone(),
                                serde_json::json!([p.x / unit, p.z / unit, -p.y / unit]),
                            )
                        })
                        .collect(),
                )
            })
            .collect();
        std::fs::write(
            dir.join("expected.json"),
            serde_json::json!({"metres_per_unit": unit, "frames": frames}).to_string(),
        )?;
    }
    let csv = std::fs::read_to_string(scratch.path().join("angles.csv"))?;
    assert!(csv.starts_with("frame,time_s,Hips.heading"));
    assert_eq!(csv.lines().count(), 41);
    Ok(())
}

/// The truth's markers as C3D (z up, millimetres), through the solver's
/// writer; read back by the solver's own reader (`solver::c3d`).
fn c3d_file(
    model: &BodyModel,
    set: &MarkerSet,
    shape: &[f64],
    poses: &[Vec<f64>],
) -> anyhow::Result<Vec<u8>> {
    let frames = poses
        .iter()
        .enumerate()
        .map(|(f, pose)| {
            let state = BodyState {
                shape: shape.to_vec(),
                pose: pose.clone(),
            };
            let markers = set
                .positions(model, &state)
                .unwrap_or_else(|e| panic!("{e}"))
                .iter()
                .enumerate()
                .map(|(m, p)| {
                    let n = |axis: usize| 0.0005 * ((f * 131 + m * 17 + axis * 7) as f64).sin();
                    // One marker hidden in every fifth frame.
                    (f % 5 != 0 || m != 3).then(|| p + nalgebra::Vector3::new(n(0), n(1), n(2)))
                })
                .collect();
            (f as f64 / 25.0, markers)
        })
        .collect();
    let trajectories = solver::trc::MarkerTrajectories {
        data_rate_hz: 25.0,
        names: set.markers.iter().map(|m| m.name.clone()).collect(),
        frames,
    };
    Ok(solver::c3d::write_c3d(&trajectories)?)
}

#[test]
fn a_c3d_fits_like_a_trc() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("fit-c3d")?;
    let model = BodyModel::standard();
    let set = MarkerSet::standard(&model);
    let (shape, poses) = truth(&model, 20);
    std::fs::write(
        scratch.path().join("walk.c3d"),
        c3d_file(&model, &set, &shape, &poses)?,
    )?;
    std::fs::write(scratch.path().join("markers.json"), set.to_json(&model))?;
    let summary = fit::run(&FitArgs {
        input: scratch.path().join("walk.c3d"),
        ..args(scratch.path())
    })?;
    assert_eq!(summary.frames, 20);
    let rms = angle_rms_deg(&model, &summary.poses, &poses);
    println!("fit from C3D: joint-angle RMS {rms:.3}°");
    // The angles as JSON too, in degrees.
    fit::run(&FitArgs {
        input: scratch.path().join("walk.c3d"),
        angles: Some(scratch.path().join("angles.json")),
        ..args(scratch.path())
    })?;
    let angles: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(
        scratch.path().join("angles.json"),
    )?)?;
    assert_eq!(angles["format"], "bodycap-joint-angles");
    let knee = model.dof_index("LeftLeg.flex").context("knee")?;
    assert_eq!(angles["dofs"][knee]["unit"], "deg");
    let written = angles["frames"][5][knee].as_f64().context("angle")?;
    assert!(
        (written - summary.poses[5][knee].to_degrees()).abs() < 0.5,
        "{written}"
    );
    assert!(rms < 1.0, "joint-angle RMS {rms}°");
    // A file that is not C3D, and one of another extension, are named.
    std::fs::write(scratch.path().join("broken.c3d"), b"not a c3d file")?;
    let broken = FitArgs {
        input: scratch.path().join("broken.c3d"),
        ..args(scratch.path())
    };
    let error = format!("{:#}", fit::run(&broken).map(|_| ()).expect_err("broken"));
    assert!(
        error.contains("broken.c3d") && error.contains("C3D"),
        "{error}"
    );
    let other = FitArgs {
        input: scratch.path().join("walk.csv"),
        ..args(scratch.path())
    };
    let error = format!("{:#}", fit::run(&other).map(|_| ()).expect_err("csv"));
    assert!(error.contains(".trc") && error.contains(".c3d"), "{error}");
    Ok(())
}

/// RMS of the rotations' errors, degrees.
fn angle_rms_deg(model: &BodyModel, found: &[Vec<f64>], truth: &[Vec<f64>]) -> f64 {
    let (mut squared, mut count) = (0.0, 0);
    for (found, true_pose) in found.iter().zip(truth) {
        for (k, dof) in model.dofs.iter().enumerate() {
            if matches!(dof.kind, DofKind::Rotation(_)) {
                squared += (found[k] - true_pose[k]).to_degrees().powi(2);
                count += 1;
            }
        }
    }
    (squared / f64::from(count)).sqrt()
}

#[test]
fn smoothness_steadies_noisy_markers() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("fit-smooth")?;
    let model = BodyModel::standard();
    let set = MarkerSet::standard(&model);
    let (shape, poses) = truth(&model, 40);
    std::fs::write(
        scratch.path().join("walk.trc"),
        trc_text_with_noise(&model, &set, &shape, &poses, 0.008),
    )?;
    std::fs::write(scratch.path().join("markers.json"), set.to_json(&model))?;
    let noisy = FitArgs {
        sigma: 0.008,
        ..args(scratch.path())
    };
    let rough = fit::run(&noisy)?;
    let smooth = fit::run(&FitArgs {
        smoothness: Some(1.5),
        ..noisy.clone()
    })?;
    let (rough_rms, smooth_rms) = (
        angle_rms_deg(&model, &rough.poses, &poses),
        angle_rms_deg(&model, &smooth.poses, &poses),
    );
    println!(
        "8 mm markers: joint-angle RMS {rough_rms:.2}° frame by frame, {smooth_rms:.2}° smoothed"
    );
    assert!(
        smooth_rms < 0.8 * rough_rms,
        "{smooth_rms}° vs {rough_rms}°"
    );
    let error = format!(
        "{:#}",
        fit::run(&FitArgs {
            smoothness: Some(-1.0),
            ..noisy
        })
        .map(|_| ())
        .expect_err("negative")
    );
    assert!(error.contains("--smoothness"), "{error}");
    Ok(())
}

#[test]
fn a_static_trial_fits_the_markers_offsets() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("fit-static")?;
    let model = BodyModel::standard();
    let nominal = MarkerSet::standard(&model);
    // Where the markers really sit: up to 15 mm off the marker set's.
    let mut placed = nominal.clone();
    for (m, marker) in placed.markers.iter_mut().enumerate() {
        let k = m as f64;
        marker.local_m +=
            nalgebra::Vector3::new((k * 1.3).sin(), (k * 2.1).cos(), (k * 0.7).sin()) * 0.015;
    }
    let (shape, poses) = truth(&model, 40);
    let mut standing = model.rest_pose();
    for (k, dof) in model.dofs.iter().enumerate() {
        match dof.name.as_str() {
            "Hips.heading" => standing[k] = 0.3,
            "Hips.z" => standing[k] = 0.95,
            _ => {}
        }
    }
    std::fs::write(
        scratch.path().join("walk.trc"),
        trc_text(&model, &placed, &shape, &poses),
    )?;
    std::fs::write(
        scratch.path().join("static.trc"),
        trc_text(&model, &placed, &shape, &[standing]),
    )?;
    std::fs::write(scratch.path().join("markers.json"), nominal.to_json(&model))?;
    let naive = fit::run(&args(scratch.path()))?;
    let calibrated = fit::run(&FitArgs {
        static_trial: Some(scratch.path().join("static.trc")),
        markers_out: Some(scratch.path().join("calibrated.json")),
        ..args(scratch.path())
    })?;
    let (naive_rms, rms) = (
        angle_rms_deg(&model, &naive.poses, &poses),
        angle_rms_deg(&model, &calibrated.poses, &poses),
    );
    println!(
        "markers 15 mm off: joint-angle RMS {naive_rms:.2}° with the nominal set, {rms:.2}° with a static trial"
    );
    // The static posture is found, not given (a standing prior, σ 10°, the
    // arms free): without landmarks, the twists of limbs whose markers are
    // 15 mm off stay a few degrees uncertain, and so do the motion's.
    assert!(rms < 0.8 * naive_rms, "{rms}° vs {naive_rms}°");
    let written = MarkerSet::from_json(
        &std::fs::read_to_string(scratch.path().join("calibrated.json"))?,
        &model,
    )?;
    let offset_rms_of = |set: &MarkerSet| {
        (set.markers
            .iter()
            .zip(&placed.markers)
            .map(|(a, b)| (a.local_m - b.local_m).norm_squared())
            .sum::<f64>()
            / set.markers.len() as f64)
            .sqrt()
    };
    let (offset_rms, nominal_rms) = (offset_rms_of(&written), offset_rms_of(&nominal));
    println!(
        "offsets within {:.1} mm RMS (the set's: {:.1} mm)",
        offset_rms * 1e3,
        nominal_rms * 1e3
    );
    // Along a bone, its length and its markers' offsets trade off, and the
    // static posture is itself uncertain: the offsets come nearer, not home.
    assert!(
        offset_rms < 0.8 * nominal_rms,
        "offsets off by {:.1} mm RMS",
        offset_rms * 1e3
    );
    Ok(())
}

#[test]
fn bad_inputs_are_named() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("fit-bad")?;
    let model = BodyModel::standard();
    let set = MarkerSet::standard(&model);
    let (shape, poses) = truth(&model, 3);
    std::fs::write(
        scratch.path().join("walk.trc"),
        trc_text(&model, &set, &shape, &poses),
    )?;
    let message = |args: &FitArgs| fit::run(args).map(|_| ()).expect_err("refused").to_string();
    std::fs::write(
        scratch.path().join("markers.json"),
        set.to_json(&model).replacen("\"Hips\"", "\"Tail\"", 1),
    )?;
    let error = format!(
        "{:#}",
        fit::run(&args(scratch.path()))
            .map(|_| ())
            .expect_err("unknown bone")
    );
    assert!(error.contains("Tail"), "{error}");
    std::fs::write(
        scratch.path().join("markers.json"),
        set.to_json(&model).replace("\"name\": \"", "\"name\": \"X"),
    )?;
    assert!(message(&args(scratch.path())).contains("none of the marker set"));
    std::fs::write(scratch.path().join("markers.json"), set.to_json(&model))?;
    std::fs::write(scratch.path().join("walk.trc"), "")?;
    let error = format!(
        "{:#}",
        fit::run(&args(scratch.path()))
            .map(|_| ())
            .expect_err("empty")
    );
    assert!(error.contains("TRC"), "{error}");
    Ok(())
}

/// The CMU walk `131_01` at 30 Hz (every fourth frame), retargeted to the
/// standard body, and the complete animation model's skin on it: built once
/// for the tests that share it.
struct Walk {
    model: BodyModel,
    shape: Vec<f64>,
    poses: Vec<Vec<f64>>,
    body: solver::body::metaballs::MetaballBody,
    skin: solver::body::skin::SkinMesh,
}

fn walk() -> anyhow::Result<&'static Walk> {
    use solver::body::metaballs::MetaballBody;
    use solver::body::skin::{SkinConfig, SkinMesh};
    use solver::bvh::{CMU_METRES_PER_UNIT, Motion};
    use solver::fit::retarget::{CMU_JOINTS, retarget};

    static WALK: std::sync::OnceLock<Result<Walk, String>> = std::sync::OnceLock::new();
    let built = WALK.get_or_init(|| {
        let build = || -> anyhow::Result<Walk> {
            let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/cmu/131_01.bvh");
            let motion = Motion::parse(&std::fs::read_to_string(path)?, CMU_METRES_PER_UNIT)?;
            let model = BodyModel::standard();
            let frames: Vec<usize> = (0..motion.frames.len()).step_by(4).collect();
            let walk = retarget(&model, &motion, CMU_JOINTS, &frames, 8)?;
            let body = MetaballBody::standard(&model, &walk.shape);
            let skin = SkinMesh::build(&model, &walk.shape, &body, &SkinConfig::default())?;
            Ok(Walk {
                model,
                shape: walk.shape,
                poses: walk.poses,
                body,
                skin,
            })
        };
        build().map_err(|e| format!("{e:#}"))
    });
    built
        .as_ref()
        .map_err(|e| anyhow::anyhow!("the CMU walk: {e}"))
}

/// The skin on the whole CMU walk crosses itself nowhere at a joint: the
/// knees' and elbows' creases and the arms against the chest pressed, the
/// shoulders' and hips' bands untangled.
#[test]
fn a_real_walk_skin_crosses_nowhere_at_the_joints() -> anyhow::Result<()> {
    let Walk {
        model,
        shape,
        poses,
        skin,
        ..
    } = walk()?;
    let mut untangled_frames = 0;
    for (frame, pose) in poses.iter().enumerate() {
        let kinematics = model.forward(shape, pose).unwrap_or_else(|e| panic!("{e}"));
        let mut positions = skin.pose_linear(&kinematics);
        skin.press(&kinematics.world_from_joint, &mut positions);
        let report = skin.untangle(&mut positions);
        untangled_frames += usize::from(report.rounds > 0);
        let crossings = skin.crossings(model, &positions);
        anyhow::ensure!(
            crossings.at_joints == 0 && report.pairs_left == 0,
            "frame {frame}: {crossings:?}, {report:?}"
        );
    }
    // The contact leaves crossings at the shoulders and hips in some frames
    // (206 of 249, most in the armpits' finest creases); the untangling takes
    // them apart.
    anyhow::ensure!(untangled_frames > 0, "nothing left to untangle");
    println!(
        "CMU 131_01, {} frames: {untangled_frames} untangled at the shoulders or hips; none \
         crosses at a joint",
        poses.len()
    );
    Ok(())
}

/// The walk's skin lies within a centimetre of its metaballs' implicit
/// surface: every vertex, and every face's centre (the faces that bridged
/// the armpits' creases or spanned the shoulders' curve split at build).
#[test]
fn a_real_walk_skin_lies_within_a_centimetre_of_the_implicit_surface() -> anyhow::Result<()> {
    let Walk {
        model,
        shape,
        body,
        skin,
        ..
    } = walk()?;
    let kinematics = model
        .forward(shape, &skin.bind_pose)
        .unwrap_or_else(|e| panic!("{e}"));
    let faces = solver::body::skin::face_deviation(
        body,
        &kinematics,
        &skin.positions_bind,
        &skin.triangles,
    );
    anyhow::ensure!(
        skin.deviation.max_m < 0.01 && faces.max_m < 0.01,
        "vertices {:?}, faces {faces:?}",
        skin.deviation
    );
    println!(
        "CMU 131_01 skin, {} triangles, from its implicit surface: vertices RMS {:.1} mm, max \
         {:.1} mm; face centres RMS {:.1} mm, max {:.1} mm",
        skin.triangles.len(),
        1e3 * skin.deviation.rms_m,
        1e3 * skin.deviation.max_m,
        1e3 * faces.rms_m,
        1e3 * faces.max_m
    );
    Ok(())
}

/// The complete animation model on a real walk (CMU `131_01`, every fourth
/// frame: 30 Hz), whose knees bend to 134°: its `.glb` carries the knees'
/// and elbows' contact and the shoulders' and hips' untangling as morph
/// targets. Written with its expectations for the validator and Blender
/// (`cargo xtask test`) as `walk.glb`.
#[test]
fn a_real_walk_exports_its_contact_as_morph_targets() -> anyhow::Result<()> {
    let Walk {
        model,
        shape,
        poses,
        skin,
        ..
    } = walk()?;
    let untangled = skin
        .untangling_offsets(model, shape, poses)
        .unwrap_or_else(|e| panic!("{e}"));
    let glb = solver::gltf::to_glb_untangled(model, shape, skin, poses, &untangled, 4.0 / 120.0)?;
    let json_length = u32::from_le_bytes(glb[12..16].try_into()?) as usize;
    let document: serde_json::Value = serde_json::from_slice(&glb[20..20 + json_length])?;
    let targets = document["meshes"][0]["primitives"][0]["targets"]
        .as_array()
        .map_or(0, Vec::len);
    // The deep knee bends of the clip press the skin in many of its frames.
    anyhow::ensure!(
        targets >= 10 && targets <= poses.len(),
        "{targets} contact targets over {} frames",
        poses.len()
    );
    // Every frame the untangling moves (beyond the file's tenth of a
    // millimetre) has its target: the file plays the skin untangled.
    let names: Vec<&str> = document["meshes"][0]["extras"]["targetNames"]
        .as_array()
        .map(|names| names.iter().filter_map(serde_json::Value::as_str).collect())
        .unwrap_or_default();
    let mut start = 0;
    let mut moved_frames = 0;
    for (frame, &count) in untangled.counts.iter().enumerate() {
        let end = start + count as usize;
        let moved = untangled.offsets_m[3 * start..3 * end]
            .chunks_exact(3)
            .any(|d| f64::from(d[0].hypot(d[1]).hypot(d[2])) >= 2e-4);
        start = end;
        if moved {
            moved_frames += 1;
            anyhow::ensure!(
                names.contains(&format!("contact {frame}").as_str()),
                "frame {frame} is untangled but has no morph target"
            );
        }
    }
    anyhow::ensure!(moved_frames > 0, "nothing untangled over the walk");
    println!(
        "CMU 131_01 as glTF: {} frames, {targets} contact targets ({moved_frames} frames \
         untangled), {} kB",
        poses.len(),
        glb.len() / 1000
    );
    if let Some(dir) = std::env::var_os("BODYCAP_BVH_CHECK_DIR") {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join("walk.glb"), &glb)?;
        let joints: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
        std::fs::write(
            dir.join("walk_expected.json"),
            serde_json::json!({ "joints": joints, "frames": poses.len(), "targets": targets })
                .to_string(),
        )?;
    }
    Ok(())
}
