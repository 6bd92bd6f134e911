//! `bodycap calibrate-board` on Pose2Sim's demo photos (4 × 7 inner
//! corners, 60 mm squares, two portrait phone cameras), as a user would run
//! it, compared with OpenCV's `findChessboardCorners` + `cornerSubPix` and
//! `calibrateCamera` on the same photos (`tests/data/pose2sim_demo/
//! opencv_chessboard.json`, from `tests/reference/opencv_chessboard.py`)
//! and with the rig's Qualisys calibration (`Calib.qca.txt`).

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use bodycap_tests::bridge::ScratchWebDir;
use bridge::commands::board::{BoardArgs, run as calibrate_board};
use solver::board::{BoardConfig, calibrate_intrinsics};
use solver::camera::Point2;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

fn photos(camera: &str) -> anyhow::Result<Vec<PathBuf>> {
    let mut photos: Vec<PathBuf> =
        std::fs::read_dir(data(&format!("pose2sim_demo/intrinsics/int_{camera}_img")))?
            .filter_map(|entry| Some(entry.ok()?.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
            .collect();
    photos.sort();
    Ok(photos)
}

fn args(camera: &str, scratch: &Path) -> anyhow::Result<BoardArgs> {
    Ok(BoardArgs {
        images: photos(camera)?,
        corners: (4, 7),
        square_mm: 60.0,
        fix: Vec::new(),
        free: Vec::new(),
        name: camera.into(),
        out: Some(scratch.join(format!("{camera}.json"))),
        report: Some(scratch.join(format!("{camera}-report.json"))),
    })
}

/// OpenCV's result for `camera`.
fn opencv(camera: &str) -> anyhow::Result<serde_json::Value> {
    let all: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(data(
        "pose2sim_demo/opencv_chessboard.json",
    ))?)?;
    Ok(all["cameras"][camera].clone())
}

fn points(value: &serde_json::Value) -> Vec<Point2<f64>> {
    value
        .as_array()
        .map(|list| {
            list.iter()
                .map(|p| {
                    Point2::new(
                        p[0].as_f64().unwrap_or(f64::NAN),
                        p[1].as_f64().unwrap_or(f64::NAN),
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn the_demo_photos_calibrate_as_well_as_opencv_and_within_a_percent_of_qualisys()
-> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("board")?;
    let qualisys = solver::rig_formats::from_qualisys_qca(&std::fs::read_to_string(data(
        "pose2sim_demo/Calib.qca.txt",
    ))?)?;
    for camera in ["cam01", "cam02"] {
        let ours = calibrate_board(&args(camera, scratch.path())?)?;
        let reference = opencv(camera)?;
        let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(
            scratch.path().join(format!("{camera}-report.json")),
        )?)?;
        let (ours_found, theirs_found) = (
            report["photos"]
                .as_array()
                .context("photos")?
                .iter()
                .filter(|p| p["found"] == true)
                .count(),
            reference["images"]
                .as_array()
                .context("images")?
                .iter()
                .filter(|p| p["found"] == true)
                .count(),
        );
        // Corners where both find the board: the same to hundredths.
        let mut differences = Vec::new();
        for (photo, theirs) in report["photos"]
            .as_array()
            .context("photos")?
            .iter()
            .zip(reference["images"].as_array().context("images")?)
        {
            if photo["found"] != true || theirs["found"] != true {
                continue;
            }
            let theirs = points(&theirs["corners_px"]);
            for p in points(&photo["corners_px"]) {
                differences.push(
                    theirs
                        .iter()
                        .map(|q| (q - p).norm())
                        .fold(f64::INFINITY, f64::min),
                );
            }
        }
        differences.sort_by(f64::total_cmp);
        let median = differences[differences.len() / 2];
        let truth = qualisys
            .cameras
            .iter()
            .find(|c| c.name == camera)
            .context("the Qualisys camera")?;
        let interior = &ours.camera.interior;
        let focal_error =
            interior.principal_distance_px / truth.interior.principal_distance_px - 1.0;
        let k = &reference["camera_matrix"];
        let opencv_centre = Point2::new(
            k[0][2].as_f64().context("cx")?,
            k[1][2].as_f64().context("cy")?,
        );
        let centre_from_opencv = (interior.principal_point_px - opencv_centre).norm();
        let centre_from_qualisys =
            (interior.principal_point_px - truth.interior.principal_point_px).norm();
        println!(
            "{camera}: board in {ours_found} photos (OpenCV {theirs_found}); corners {median:.3} px median from OpenCV's; focal {:.1} px, {:+.2} % from Qualisys; principal point {:.1} px from OpenCV's, {:.1} px from Qualisys's; {:.3} px RMS (OpenCV {:.3})",
            interior.principal_distance_px,
            100.0 * focal_error,
            centre_from_opencv,
            centre_from_qualisys,
            ours.rms_px,
            reference["calibrate_rms_px"].as_f64().unwrap_or(f64::NAN)
        );
        assert!(
            ours_found >= theirs_found,
            "{camera}: {ours_found} < {theirs_found}"
        );
        assert!(median < 0.05, "{camera}: {median} px");
        assert!(
            focal_error.abs() < 0.01,
            "{camera}: {:.2} %",
            100.0 * focal_error
        );
        assert!(ours.rms_px <= 0.5, "{camera}: {} px", ours.rms_px);
        assert!(
            centre_from_opencv < 10.0,
            "{camera}: {centre_from_opencv} px from OpenCV"
        );
        // The camera file reads back as a calibration.
        let rig = bridge::calib_files::read_rig(&scratch.path().join(format!("{camera}.json")))?;
        assert_eq!(rig.cameras[0].name, camera);
    }
    Ok(())
}

#[test]
fn our_corners_fit_a_camera_at_least_as_well_as_opencvs() -> anyhow::Result<()> {
    // Both corner sets of the photos both find the board, calibrated the
    // same way: the residual measures how far each is from a camera's
    // projection of a flat board (the truth being unknown).
    let scratch = ScratchWebDir::new("board-corners")?;
    let config = BoardConfig::new(4, 7, 0.06);
    for camera in ["cam01", "cam02"] {
        calibrate_board(&args(camera, scratch.path())?)?;
        let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(
            scratch.path().join(format!("{camera}-report.json")),
        )?)?;
        let reference = opencv(camera)?;
        let (mut ours, mut theirs) = (Vec::new(), Vec::new());
        for (photo, opencv) in report["photos"]
            .as_array()
            .context("photos")?
            .iter()
            .zip(reference["images"].as_array().context("images")?)
        {
            if photo["found"] == true && opencv["found"] == true {
                ours.push(points(&photo["corners_px"]));
                // OpenCV's order may start from another corner of the board:
                // each of ours takes its nearest.
                let cv = points(&opencv["corners_px"]);
                theirs.push(
                    points(&photo["corners_px"])
                        .iter()
                        .map(|p| {
                            *cv.iter()
                                .min_by(|a, b| (*a - p).norm().total_cmp(&(*b - p).norm()))
                                .unwrap_or(p)
                        })
                        .collect(),
                );
            }
        }
        let size = (1088, 1920);
        let with_ours = calibrate_intrinsics(&ours, size, camera, &config)?;
        let with_theirs = calibrate_intrinsics(&theirs, size, camera, &config)?;
        println!(
            "{camera}: {} photos; reprojection with our corners {:.4} px RMS, with OpenCV's {:.4} px",
            ours.len(),
            with_ours.rms_px,
            with_theirs.rms_px
        );
        assert!(with_ours.rms_px <= with_theirs.rms_px * 1.02, "{camera}");
    }
    Ok(())
}

#[test]
fn bad_photo_sets_are_refused_with_the_reason() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("board-errors")?;
    // One photo is not enough.
    let mut one = args("cam01", scratch.path())?;
    one.images.truncate(1);
    let error = format!("{:#}", calibrate_board(&one).expect_err("one view"));
    assert!(error.contains("at least 2"), "{error}");
    // Photos of two sizes.
    let small = scratch.path().join("small.png");
    image_of_size(&small, 64, 48)?;
    let mut mixed = args("cam01", scratch.path())?;
    mixed.images.push(small);
    let error = format!("{:#}", calibrate_board(&mixed).expect_err("two sizes"));
    assert!(
        error.contains("small.png") && error.contains("one camera's photos"),
        "{error}"
    );
    // A board of another size is found in none.
    let mut other = args("cam01", scratch.path())?;
    other.corners = (5, 7);
    let error = format!("{:#}", calibrate_board(&other).expect_err("no board"));
    assert!(error.contains("0 photos with the board found"), "{error}");
    Ok(())
}

fn image_of_size(path: &Path, width: u32, height: u32) -> anyhow::Result<()> {
    let image = solver::image::GrayImage::new(width, height);
    bridge::image_io::write_png(&image, path)?;
    Ok(())
}
