//! The command-line path from a synthetic capture to trajectories, checked
//! against the capture's exact truth: `bodycap synth`, then `bodycap
//! reconstruct` (in process, through the same functions the binary calls).

use anyhow::Context as _;
use bodycap_tests::bridge::{ScratchWebDir, synth_args};
use bridge::commands::reconstruct::{self, ReconstructArgs};
use bridge::commands::synth::{self, SynthArgs};
use nalgebra::Point3;
use serde_json::Value;

/// `bodycap reconstruct CAPTURE --calib CAPTURE/rig.json` with the defaults.
fn reconstruct_args(capture: &std::path::Path) -> ReconstructArgs {
    ReconstructArgs {
        capture: capture.to_owned(),
        calib: capture.join("rig.json"),
        out: None,
        tolerance_px: 1.5,
        max_velocity: 6.0,
        max_acceleration: 40.0,
    }
}

/// A JSON list of strings (`what` names it in the error).
fn strings<'a>(value: &'a Value, what: &str) -> anyhow::Result<Vec<&'a str>> {
    Ok(value
        .as_array()
        .with_context(|| format!("no list of {what}"))?
        .iter()
        .filter_map(Value::as_str)
        .collect())
}

fn points_of(value: &Value) -> Vec<Point3<f64>> {
    value
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|p| {
            let c = p.as_array()?;
            Some(Point3::new(
                c.first()?.as_f64()?,
                c.get(1)?.as_f64()?,
                c.get(2)?.as_f64()?,
            ))
        })
        .collect()
}

#[test]
fn synthetic_capture_reconstructs_to_its_truth() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("reconstruct")?;
    let capture = scratch.path().join("capture");
    synth::run(&SynthArgs {
        frames: 40,
        seed: 3,
        ..synth_args(capture.clone())
    })?;
    let summary = reconstruct::run(&reconstruct_args(&capture))?;
    assert_eq!(summary.frames, 40);

    let truth: Value = serde_json::from_str(&std::fs::read_to_string(capture.join("truth.json"))?)?;
    let found: Value =
        serde_json::from_str(&std::fs::read_to_string(summary.out.join("points.json"))?)?;
    let truth_frames = truth["frames"].as_array().expect("frames");
    let found_frames = found["frames"].as_array().expect("frames");
    assert_eq!(truth_frames.len(), found_frames.len());
    let (mut markers, mut matched, mut sum_sq) = (0_u32, 0_u32, 0.0);
    for (t, f) in truth_frames.iter().zip(found_frames) {
        let reconstructed: Vec<Point3<f64>> = f["points"]
            .as_array()
            .into_iter()
            .flatten()
            .flat_map(|p| points_of(&Value::Array(vec![p["position_m"].clone()])))
            .collect();
        for marker in points_of(&t["markers_m"]) {
            markers += 1;
            let nearest = reconstructed
                .iter()
                .map(|p| (p - marker).norm())
                .fold(f64::INFINITY, f64::min);
            if nearest < 0.005 {
                matched += 1;
                sum_sq += nearest * nearest;
            }
        }
    }
    let found_ratio = f64::from(matched) / f64::from(markers);
    let rms_mm = (sum_sq / f64::from(matched)).sqrt() * 1e3;
    println!(
        "reconstruct: {matched} of {markers} true markers found within 5 mm, RMS {rms_mm:.3} mm, \
         {} trajectories of mean length {:.1}",
        summary.trajectories, summary.mean_trajectory_length
    );
    // Where two markers' spots merge in a view the point is missing for a few
    // frames; everything else is found, sub-millimetre.
    assert!(found_ratio >= 0.95, "found {found_ratio:.3}");
    assert!(rms_mm < 1.0, "3-D RMS {rms_mm:.3} mm");
    assert!(
        (14..=20).contains(&summary.trajectories),
        "{} trajectories",
        summary.trajectories
    );
    assert!(summary.mean_trajectory_length > 30.0);
    let csv = std::fs::read_to_string(summary.out.join("trajectories.csv"))?;
    assert!(csv.starts_with("trajectory,frame,sequence,x_m,y_m,z_m\n"));
    Ok(())
}

#[test]
fn a_calibration_of_another_rig_is_refused() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("reconstruct-mismatch")?;
    let capture = scratch.path().join("capture");
    synth::run(&SynthArgs {
        frames: 2,
        ..synth_args(capture.clone())
    })?;
    let mut rig = solver::rig::Rig::from_json(&std::fs::read_to_string(capture.join("rig.json"))?)?;
    rig.cameras.pop();
    let calib = scratch.path().join("two-cameras.json");
    std::fs::write(&calib, rig.to_json()?)?;
    let error = reconstruct::run(&ReconstructArgs {
        calib,
        ..reconstruct_args(&capture)
    })
    .expect_err("two cameras for a three-camera capture");
    assert!(
        error.to_string().contains("calibrates 2 cameras"),
        "{error}"
    );
    Ok(())
}

#[test]
fn a_bar_seen_through_distorting_lenses_keeps_its_length() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("reconstruct-bar")?;
    let capture = scratch.path().join("bar");
    synth::run(&SynthArgs {
        frames: 30,
        bar: true,
        k1: -0.15,
        ..synth_args(capture.clone())
    })?;
    let summary = reconstruct::run(&reconstruct_args(&capture))?;
    let found: Value =
        serde_json::from_str(&std::fs::read_to_string(summary.out.join("points.json"))?)?;
    let lengths: Vec<f64> = found["frames"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|frame| {
            let points: Vec<Point3<f64>> = frame["points"]
                .as_array()?
                .iter()
                .flat_map(|p| points_of(&Value::Array(vec![p["position_m"].clone()])))
                .collect();
            (points.len() == 2).then(|| (points[0] - points[1]).norm())
        })
        .collect();
    assert_eq!(lengths.len(), 30, "both bar targets in every frame");
    let worst_mm = lengths
        .iter()
        .map(|l| (l - 0.5).abs() * 1e3)
        .fold(0.0, f64::max);
    println!("bar length: worst error {worst_mm:.3} mm over 30 frames");
    assert!(worst_mm < 1.0, "bar length off by {worst_mm:.3} mm");
    assert_eq!(summary.trajectories, 2);
    Ok(())
}

#[test]
fn four_hd_cameras_work_the_same_way() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("reconstruct-four")?;
    let capture = scratch.path().join("four");
    synth::run(&SynthArgs {
        frames: 10,
        cameras: 4,
        width: 1280,
        height: 720,
        ..synth_args(capture.clone())
    })?;
    let summary = reconstruct::run(&reconstruct_args(&capture))?;
    assert_eq!(summary.mean_targets_per_view.len(), 4);
    assert!(summary.mean_points_per_frame >= 13.0, "{summary:?}");
    Ok(())
}

#[test]
fn a_cmu_walk_reconstructs_to_its_truth() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("reconstruct-bvh")?;
    let capture = scratch.path().join("walk");
    let bvh = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/cmu/131_01.bvh");
    synth::run(&SynthArgs {
        frames: 25,
        bvh: Some(bvh.clone()),
        ..synth_args(capture.clone())
    })?;
    let summary = reconstruct::run(&reconstruct_args(&capture))?;
    let truth: Value = serde_json::from_str(&std::fs::read_to_string(capture.join("truth.json"))?)?;
    assert_eq!(truth["marker_names"].as_array().map(Vec::len), Some(21));
    println!("CMU walk: {summary:?}");
    // 21 joint markers; where two project onto each other in a view a few
    // frames lose a point.
    assert!(summary.mean_points_per_frame >= 18.0, "{summary:?}");
    assert!(summary.mean_ray_rms_m < 0.001, "{summary:?}");
    truth_joint_angles_pose_the_markers(&truth, &bvh)?;
    Ok(())
}

#[test]
fn the_walkers_reconstruction_fits_the_body() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("reconstruct-fit")?;
    let capture = scratch.path().join("walk");
    synth::run(&SynthArgs {
        frames: 25,
        ..synth_args(capture.clone())
    })?;
    reconstruct::run(&reconstruct_args(&capture))?;
    let truth: Value = serde_json::from_str(&std::fs::read_to_string(capture.join("truth.json"))?)?;
    our_reconstruction_fits_the_body(&capture, &truth)
}

/// `bodycap fit` on the reconstruction's anonymous trajectories with the
/// capture's marker set (the walker's own): the fitted body puts its markers
/// where the truth has them, with the walker's joint angles.
fn our_reconstruction_fits_the_body(
    capture: &std::path::Path,
    truth: &Value,
) -> anyhow::Result<()> {
    use bridge::commands::fit::{self, FitArgs, HipCentreArg};
    let out = capture.join("motion.bvh");
    let summary = fit::run(&FitArgs {
        input: capture.join("reconstruction/trajectories.json"),
        markers: capture.join("markers.json"),
        out: out.clone(),
        angles: None,
        up: None,
        sigma: 0.01,
        shape_frames: 10,
        static_trial: None,
        markers_out: None,
        functional: None,
        hip_centre: HipCentreArg::Harrington,
        smoothness: None,
        keep_placement: false,
        max_gap_s: 0.2,
    })?;
    let model = solver::body::BodyModel::standard();
    let set = solver::fit::markers::MarkerSet::from_json(
        &std::fs::read_to_string(capture.join("markers.json"))?,
        &model,
    )?;
    let names = strings(&truth["marker_names"], "marker_names")?;
    let (mut squared, mut count) = (0.0, 0);
    for (frame, pose) in truth["frames"]
        .as_array()
        .context("frames")?
        .iter()
        .zip(&summary.poses)
    {
        let markers = points_of(&frame["markers_m"]);
        let state = solver::fit::BodyState {
            shape: summary.shape.clone(),
            pose: pose.clone(),
        };
        for (marker, fitted) in set.markers.iter().zip(set.positions(&model, &state)?) {
            let k = names
                .iter()
                .position(|n| *n == marker.name)
                .context("marker in truth")?;
            squared += (fitted - markers[k]).norm_squared();
            count += 1;
        }
    }
    let rms = (squared / f64::from(count)).sqrt();
    // The walker's joint angles, from truth.json's poses of the model.
    let dof_names = strings(&truth["dof_names"], "dof_names in the walker's truth")?;
    let model_names: Vec<&str> = model.dofs.iter().map(|d| d.name.as_str()).collect();
    assert_eq!(dof_names, model_names);
    let true_poses: Vec<Vec<f64>> = truth["frames"]
        .as_array()
        .context("frames")?
        .iter()
        .map(|frame| {
            frame["pose"]
                .as_array()
                .map(|pose| pose.iter().filter_map(Value::as_f64).collect())
                .context("a frame without a pose")
        })
        .collect::<anyhow::Result<_>>()?;
    let angles = solver::synth::walker::AngleErrors::between(
        &model,
        &true_poses,
        &summary.poses,
        &summary.undetermined_dofs,
    );
    println!(
        "reconstruction → fit: the body's markers within {:.2} mm RMS of the walker's; joint \
         angles {:.2}° RMS (worst {:.1}°) over the {} DOFs the markers determine",
        rms * 1e3,
        angles.rms_deg,
        angles.max_deg,
        angles.dofs
    );
    assert_eq!(summary.frames, 25);
    assert!(rms < 0.002, "{rms} m");
    assert!(angles.dofs >= 20 && angles.rms_deg < 2.0, "{angles:?}");
    assert!(out.exists());
    Ok(())
}

/// The truth's skeleton and joint angles put every marker where the truth
/// says, relative to the root marker (the root's path is in the markers).
fn truth_joint_angles_pose_the_markers(truth: &Value, bvh: &std::path::Path) -> anyhow::Result<()> {
    let motion = solver::bvh::Motion::parse(
        &std::fs::read_to_string(bvh)?,
        solver::bvh::CMU_METRES_PER_UNIT,
    )?;
    let skeleton = truth["skeleton"].as_array().context("skeleton")?;
    assert_eq!(skeleton.len(), motion.joints.len());
    let names = strings(&truth["marker_names"], "marker_names")?;
    let joint_of = |name: &str| motion.joints.iter().position(|j| j.name == name);
    for (joint, entry) in motion.joints.iter().zip(skeleton) {
        let length = entry["bone_length_m"].as_f64().context("length")?;
        assert!((length - joint.offset.norm() * motion.metres_per_unit).abs() < 1e-12);
    }
    for frame in truth["frames"].as_array().context("frames")? {
        // Only the root's translation comes from the file; every rotation
        // from the truth.
        let time_s = frame["time_s"].as_f64().context("time")?;
        let mut values = motion.channels_at(time_s);
        let angles = frame["joint_angles_deg"].as_array().context("angles")?;
        for (joint, joint_angles) in motion.joints.iter().zip(angles) {
            let rotations = joint.channels.iter().enumerate().filter(|(_, c)| {
                !matches!(
                    c,
                    solver::bvh::Channel::XPosition
                        | solver::bvh::Channel::YPosition
                        | solver::bvh::Channel::ZPosition
                )
            });
            for ((k, _), angle) in rotations.zip(joint_angles.as_array().context("joint")?) {
                values[joint.first_channel + k] = angle.as_f64().context("angle")?;
            }
        }
        let posed = motion.joint_positions_for(&values);
        let markers = points_of(&frame["markers_m"]);
        let root = joint_of(names[0]).context("root marker")?;
        for (name, marker) in names.iter().zip(&markers) {
            let joint = joint_of(name).context("marker joint")?;
            let expected = posed[joint] - posed[root];
            let found = marker - markers[0];
            assert!(
                (expected - found).norm() < 1e-9,
                "{name} at {time_s} s: {expected} vs {found}"
            );
        }
    }
    Ok(())
}

/// The standalone workflow natively, as the page runs it: its BVH, read
/// back, turns every joint as the walker does.
#[test]
fn the_workflows_bvh_turns_the_joints_as_the_walker_does() -> anyhow::Result<()> {
    let config = solver::workflow::WorkflowConfig::default();
    let (_, motion) = solver::workflow::run(&config, &mut |_| {})?;
    let errors =
        bodycap_tests::truth::bvh_against_walker(&bodycap_tests::truth::fitted_bvh(&motion)?)?;
    let angles = solver::workflow::walk_angle_errors(&config, &motion.fitted)
        .context("the walker performs")?;
    println!(
        "workflow BVH against the walker: joint rotations {:.2}° RMS, worst {:.1}° ({}), over \
         {} joint rotations; the fit's angles {:.2}° RMS over {} DOFs",
        errors.rms_deg,
        errors.max_deg,
        errors.worst_joint,
        errors.compared,
        angles.rms_deg,
        angles.dofs
    );
    assert!(errors.compared >= 75 * 15, "{errors:?}");
    assert!(errors.rms_deg < 2.0, "{errors:?}");
    assert!(angles.rms_deg < 2.0, "{angles:?}");
    Ok(())
}

#[test]
fn image_folders_import_as_captures() -> anyhow::Result<()> {
    use bridge::commands::import::{self, ImportArgs};
    let scratch = ScratchWebDir::new("import")?;
    // OpenPTV's layout: the cavity images, camN.1000K side by side.
    let cavity = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/openptv_cavity/img");
    let summary = import::run(&ImportArgs {
        images: vec![cavity],
        out: scratch.path().join("cavity"),
        fps: Some(25.0),
    })?;
    assert_eq!((summary.cameras, summary.frame_sets), (4, 2));
    let capture = bridge::recording::Capture::open(&scratch.path().join("cavity"))?;
    assert_eq!(capture.frames.len(), 2);
    assert_eq!(capture.images(1)?.len(), 4);
    // A folder per camera, one camera short of a frame.
    let folders = scratch.path().join("folders");
    for camera in 1..=3 {
        let dir = folders.join(format!("cam{camera}"));
        std::fs::create_dir_all(&dir)?;
        for frame in 0..if camera == 3 { 2 } else { 3 } {
            let image = solver::image::GrayImage::from_pixels(8, 6, vec![frame * 10 + camera; 48])?;
            bridge::image_io::write_png(&image, &dir.join(format!("{frame:04}.png")))?;
        }
    }
    let summary = import::run(&ImportArgs {
        images: vec![folders],
        out: scratch.path().join("from-folders"),
        fps: Some(30.0),
    })?;
    assert_eq!((summary.cameras, summary.frame_sets), (3, 2));
    assert_eq!(summary.incomplete, vec![2]);
    let capture = bridge::recording::Capture::open(&scratch.path().join("from-folders"))?;
    assert_eq!(capture.images(1)?[2].pixels()[0], 13);
    // An empty folder is explained.
    let empty = scratch.path().join("empty");
    std::fs::create_dir_all(&empty)?;
    let error = import::run(&ImportArgs {
        images: vec![empty],
        out: scratch.path().join("none"),
        fps: Some(25.0),
    })
    .expect_err("no images")
    .to_string();
    assert!(error.contains("no images found"), "{error}");
    Ok(())
}
