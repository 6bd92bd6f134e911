//! Calibrations of other systems, imported as a user would (`bodycap
//! convert`, the files `--calib` reads), projecting points where Pose2Sim's
//! own converters put them: `tests/data/pose2sim_demo/projections.json`,
//! written by `tests/reference/pose2sim_calibration.py` from Pose2Sim's
//! `calib_qca_fun` and `calib_easymocap_fun` and OpenCV's `projectPoints`.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use bodycap_tests::bridge::ScratchWebDir;
use bridge::calib_files::read_rig;
use bridge::commands::convert::{ConvertArgs, run as convert};
use solver::camera::Point3;
use solver::rig::Rig;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

/// The largest distance, pixels, between `rig`'s projections of the
/// fixture's points and Pose2Sim's, over the points in front of each
/// camera; and how many were compared.
fn largest_difference_px(rig: &Rig, system: &str) -> anyhow::Result<(f64, usize)> {
    let fixture: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(data(
        "pose2sim_demo/projections.json",
    ))?)?;
    let points: Vec<Point3<f64>> = fixture["points_m"]
        .as_array()
        .context("points_m")?
        .iter()
        .map(|p| {
            let c = |k: usize| p[k].as_f64().unwrap_or(f64::NAN);
            Point3::new(c(0), c(1), c(2))
        })
        .collect();
    let cameras = fixture[system].as_array().context("the system's cameras")?;
    anyhow::ensure!(
        cameras.len() == rig.cameras.len(),
        "{system}: Pose2Sim has {} cameras, we have {}",
        cameras.len(),
        rig.cameras.len()
    );
    let (mut largest, mut compared) = (0.0_f64, 0);
    for (theirs, ours) in cameras.iter().zip(&rig.cameras) {
        anyhow::ensure!(
            theirs["name"] == ours.name.as_str(),
            "{system}: camera order"
        );
        let size = [f64::from(ours.width_px), f64::from(ours.height_px)];
        anyhow::ensure!(
            theirs["size"][0].as_f64() == Some(size[0])
                && theirs["size"][1].as_f64() == Some(size[1]),
            "{system} {}: size {size:?} vs {}",
            ours.name,
            theirs["size"]
        );
        for (k, point) in points.iter().enumerate() {
            if theirs["in_front"][k] != true {
                assert!(
                    ours.project(point).is_none(),
                    "{} sees point {k} behind it",
                    ours.name
                );
                continue;
            }
            let pixel = ours
                .project(point)
                .context("in front for Pose2Sim, behind for us")?;
            let (u, v) = (
                theirs["pixels"][k][0].as_f64().context("u")?,
                theirs["pixels"][k][1].as_f64().context("v")?,
            );
            largest = largest.max((pixel.x - u).hypot(pixel.y - v));
            compared += 1;
        }
    }
    Ok((largest, compared))
}

#[test]
fn a_qualisys_calibration_projects_where_pose2sims_conversion_does() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("qualisys-import")?;
    let out = scratch.path().join("rig.json");
    convert(&ConvertArgs {
        input: data("pose2sim_demo/Calib.qca.txt"),
        output: out.clone(),
        toml_unit_m: 1.0,
    })?;
    let rig = read_rig(&out)?;
    let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["cam01", "cam02", "cam03", "cam04"]);
    let (largest, compared) = largest_difference_px(&rig, "qualisys")?;
    println!(
        "Qualisys import: {compared} projections, largest difference from Pose2Sim's {largest:.2e} px"
    );
    assert!(compared > 250, "{compared}");
    assert!(largest < 0.01, "{largest} px");
    Ok(())
}

#[test]
fn an_easymocap_calibration_projects_where_pose2sims_conversion_does() -> anyhow::Result<()> {
    // Either file names the pair.
    let rig = read_rig(&data("easymocap/extri.yml"))?;
    let (largest, compared) = largest_difference_px(&rig, "easymocap")?;
    println!(
        "EasyMocap import: {compared} projections, largest difference from Pose2Sim's {largest:.2e} px"
    );
    assert!(compared > 200 && largest < 0.01, "{compared}: {largest} px");
    Ok(())
}

#[test]
fn other_systems_files_are_read_not_written_and_bad_ones_are_named() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("calib-import-errors")?;
    let refused = convert(&ConvertArgs {
        input: data("easymocap/intri.yml"),
        output: scratch.path().join("out.qca.txt"),
        toml_unit_m: 1.0,
    })
    .expect_err("no Qualisys writer");
    assert!(
        refused.to_string().contains("read, not written"),
        "{refused}"
    );
    let broken = scratch.path().join("broken.qca.txt");
    std::fs::write(
        &broken,
        "<calibration><cameras><camera model=\"none\" serial=\"c1\"/></cameras></calibration>",
    )?;
    let error = format!("{:#}", read_rig(&broken).expect_err("no fov_video"));
    assert!(
        error.contains("broken.qca.txt") && error.contains("\"c1\"") && error.contains("fov_video"),
        "{error}"
    );
    let lonely = scratch.path().join("intri.yml");
    std::fs::copy(data("easymocap/intri.yml"), &lonely)?;
    let error = format!("{:#}", read_rig(&lonely).expect_err("no extri.yml"));
    assert!(error.contains("extri.yml"), "{error}");
    Ok(())
}
