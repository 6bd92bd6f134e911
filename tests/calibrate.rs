//! `bodycap calibrate` end to end: a rendered bar sequence (`bodycap synth
//! --bar`) detected and calibrated from nothing, checked against the
//! sequence's exact rig; a wand CSV in easyWand's convention; the exports;
//! and the errors a user meets first.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use bodycap_tests::bridge::{ScratchWebDir, synth_args};
use bridge::commands::calibrate::{self, CalibrateArgs, CsvOrigin};
use bridge::commands::synth::{self, SynthArgs};
use solver::camera::{Camera, Point2};
use solver::rig::Rig;

fn calibrate_args(input: &Path, out: PathBuf) -> CalibrateArgs {
    CalibrateArgs {
        input: input.to_owned(),
        bar_length: 0.5,
        out,
        fix: Vec::new(),
        free: Vec::new(),
        intrinsics: None,
        image_size: Vec::new(),
        csv_origin: CsvOrigin::BottomLeft,
        tie_points: None,
        axes: None,
        image_sigma: 0.5,
        export: Vec::new(),
        report: None,
        used_points: None,
    }
}

/// Per camera: name, principal distance error (fraction), centre error (m).
fn errors(found: &[Camera], truth: &[Camera]) -> Vec<(String, f64, f64)> {
    solver::calibrate::errors_against_truth(found, truth)
        .into_iter()
        .zip(found)
        .map(|((c, centre), camera)| (camera.name.clone(), c, centre))
        .collect()
}

#[test]
fn a_rendered_bar_sequence_calibrates_the_rig() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("calibrate-bar")?;
    let capture = scratch.path().join("bar");
    synth::run(&SynthArgs {
        frames: 300,
        seed: 3,
        bar: true,
        k1: -0.1,
        ..synth_args(capture.clone())
    })?;
    let out = scratch.path().join("calib.json");
    let toml = scratch.path().join("calib.toml");
    let opencv = scratch.path().join("calib.opencv.json");
    let report = scratch.path().join("report.json");
    let calibration = calibrate::run(&CalibrateArgs {
        export: vec![toml.clone(), opencv.clone()],
        report: Some(report.clone()),
        ..calibrate_args(&capture, out.clone())
    })?;
    let truth = Rig::from_json(&std::fs::read_to_string(capture.join("rig.json"))?)?;
    let written = Rig::from_json(&std::fs::read_to_string(&out)?)?;
    for (a, b) in written.cameras.iter().zip(&calibration.cameras) {
        assert_eq!(a.interior, b.interior);
        let moved =
            (a.world_from_camera.centre_in_world() - b.world_from_camera.centre_in_world()).norm();
        assert!(moved < 1e-12);
    }
    for (name, c, centre) in errors(&written.cameras, &truth.cameras) {
        println!(
            "{name}: principal distance {:.3} %, centre {:.2} mm",
            c * 100.0,
            centre * 1e3
        );
        // Detected spots (σ ≈ 0.02 px) from 3.8 m away.
        assert!(c < 2e-3, "{name}: principal distance off by {c}");
        assert!(centre < 5e-3, "{name}: centre off by {centre} m");
    }
    for found in &written.cameras {
        let k1 = found.interior.distortion.k1;
        assert!((k1 + 0.1).abs() < 0.01, "{}: k1 {k1}", found.name);
    }
    let spread = calibration.report.bar_spread_m / 0.5;
    println!("wand score {:.4} %", spread * 100.0);
    assert!(spread < 5e-4);
    // The exports read back to the same cameras.
    for path in [&toml, &opencv] {
        let back = bridge::calib_files::read_rig(path)?;
        for (a, b) in back.cameras.iter().zip(&written.cameras) {
            let p = b.world_from_camera.centre_in_world()
                + b.world_from_camera.0.rotation * nalgebra::Vector3::new(0.1, -0.2, 3.0);
            let (u, v) = (a.project(&p).expect("front"), b.project(&p).expect("front"));
            assert!((u - v).norm() < 1e-6, "{}: {u} vs {v}", path.display());
        }
    }
    let report_text = std::fs::read_to_string(&report)?;
    // The report reads back through its one definition.
    let parsed = solver::formats::calibration_report::CalibrationReportFile::parse(&report_text)?;
    assert_eq!(parsed.cameras.len(), written.cameras.len());
    assert_eq!(parsed.termination, "Converged");
    let report: serde_json::Value = serde_json::from_str(&report_text)?;
    assert_eq!(report["format"], "bodycap-calibration-report");
    assert!(
        report["cameras"][1]["sigmas"]["c"]
            .as_f64()
            .is_some_and(|s| s > 0.0)
    );
    Ok(())
}

/// A wand CSV of the synthetic rig's bar, easyWand's columns and origin.
fn wand_csv(frames: u64, hide_every: u64) -> (String, Vec<Camera>) {
    let scene = solver::synth::SyntheticScene::new(solver::synth::SynthConfig::default());
    let cameras = scene.cameras().to_vec();
    let n = cameras.len();
    let mut text = String::new();
    let header: Vec<String> = (1..=2)
        .flat_map(|pt| {
            (1..=n)
                .flat_map(move |cam| [format!("pt{pt}_cam{cam}_X"), format!("pt{pt}_cam{cam}_Y")])
        })
        .collect();
    let _ = writeln!(text, "{}", header.join(","));
    for k in 0..frames {
        let ends = scene.bar_at(k * 3);
        let mut fields = Vec::new();
        for end in ends {
            for (c, camera) in cameras.iter().enumerate() {
                let uv = camera
                    .project(&end)
                    .unwrap_or_else(|| Point2::new(f64::NAN, f64::NAN));
                if !uv.x.is_finite()
                    || (hide_every > 0 && (k + c as u64).is_multiple_of(hide_every))
                {
                    fields.extend(["NaN".to_owned(), "NaN".to_owned()]);
                } else {
                    // y up from the bottom edge.
                    fields.push(format!("{:.4}", uv.x));
                    fields.push(format!("{:.4}", f64::from(camera.height_px) - uv.y));
                }
            }
        }
        let _ = writeln!(text, "{}", fields.join(","));
    }
    (text, cameras)
}

#[test]
fn an_easywand_csv_calibrates_with_gaps() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("calibrate-csv")?;
    let (text, truth) = wand_csv(250, 7);
    let csv = scratch.path().join("wand.csv");
    std::fs::write(&csv, text)?;
    let calibration = calibrate::run(&CalibrateArgs {
        image_size: vec!["768x576".into()],
        ..calibrate_args(&csv, scratch.path().join("calib.json"))
    })?;
    for (name, c, centre) in errors(&calibration.cameras, &truth) {
        println!(
            "{name}: principal distance {:.4} %, centre {:.3} mm",
            c * 100.0,
            centre * 1e3
        );
        assert!(c < 1e-3 && centre < 2e-3, "{name}");
    }
    Ok(())
}

#[test]
fn bad_inputs_name_what_is_wrong() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("calibrate-bad")?;
    let (text, _) = wand_csv(40, 0);
    let csv = scratch.path().join("wand.csv");
    let message = |args: &CalibrateArgs| {
        calibrate::run(args)
            .map(|_| ())
            .expect_err("refused")
            .to_string()
    };
    std::fs::write(&csv, &text)?;
    let base = CalibrateArgs {
        image_size: vec!["768x576".into()],
        ..calibrate_args(&csv, scratch.path().join("calib.json"))
    };
    assert!(
        message(&CalibrateArgs {
            bar_length: 0.0,
            ..base.clone()
        })
        .contains("--bar-length")
    );
    assert!(
        message(&CalibrateArgs {
            image_size: Vec::new(),
            ..base.clone()
        })
        .contains("--image-size")
    );
    assert!(
        message(&CalibrateArgs {
            fix: vec!["lens".into()],
            ..base.clone()
        })
        .contains("unknown parameter group")
    );
    let mut lines: Vec<&str> = text.lines().collect();
    let broken = lines[5].replacen(',', ",abc", 1);
    lines[5] = &broken;
    std::fs::write(&csv, lines.join("\n"))?;
    let error = message(&base);
    assert!(error.contains("line 6") && error.contains("abc"), "{error}");
    std::fs::write(&csv, "x,y\n1,2\n")?;
    assert!(message(&base).contains("header"));
    // A camera that never sees the bar.
    let blind: String = text
        .lines()
        .enumerate()
        .map(|(k, line)| {
            if k == 0 {
                return line.to_owned();
            }
            let mut fields: Vec<String> = line.split(',').map(str::to_owned).collect();
            for column in [4, 5, 10, 11] {
                fields[column] = "NaN".into();
            }
            fields.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(&csv, blind)?;
    let error = message(&base);
    assert!(
        error.contains("cam3") && error.contains("sees neither the bar"),
        "{error}"
    );
    Ok(())
}

/// `bodycap synth --field-wand` (seed 7, 100 frames, a 0.2896 m wand) into
/// `scratch/field`.
fn field_wand_files(scratch: &Path) -> anyhow::Result<PathBuf> {
    let dir = scratch.join("field");
    synth::run(&SynthArgs {
        frames: 100,
        seed: 7,
        field_wand: true,
        bar_length: 0.2896,
        ..synth_args(dir.clone())
    })?;
    Ok(dir)
}

/// The field-like wand (`bodycap synth --field-wand`) through `bodycap
/// calibrate` as a field user runs it: easyWand's files, the profile as
/// `--intrinsics`, the background points as tie points, the DLT and the
/// points used exported; then with the intrinsics unknown.
#[test]
fn a_field_wand_calibrates_from_easywand_files() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("calibrate-field")?;
    let dir = field_wand_files(scratch.path())?;
    let truth = Rig::from_json(&std::fs::read_to_string(dir.join("rig.json"))?)?;
    let dlt = scratch.path().join("calib.dlt.csv");
    let used = scratch.path().join("used");
    let args = CalibrateArgs {
        bar_length: 0.2896,
        image_size: vec!["2560x1600".into()],
        intrinsics: Some(dir.join("profile.txt")),
        tie_points: Some(dir.join("bkgdPts.csv")),
        export: vec![dlt.clone()],
        used_points: Some(used.clone()),
        ..calibrate_args(&dir.join("wandPts.csv"), scratch.path().join("calib.json"))
    };
    let calibration = calibrate::run(&args)?;
    // Known intrinsics are held: the profile's interiors come back.
    for (found, camera) in calibration.cameras.iter().zip(&truth.cameras) {
        let c =
            (found.interior.principal_distance_px - camera.interior.principal_distance_px).abs();
        assert!(c < 1e-3, "{}: c off by {c} px", found.name);
        assert!(
            (found.interior.principal_point_px - camera.interior.principal_point_px).norm() < 1e-3
        );
    }
    let score = calibration.report.wand_score.percent();
    println!("field wand, known intrinsics: wand score {score:.3} %");
    assert!(score > 0.0 && score < 2.0, "{score}");
    // The DLT file: 11 rows of 4 cameras.
    let text = std::fs::read_to_string(&dlt)?;
    assert_eq!(text.lines().count(), 11);
    assert!(text.lines().all(|l| l.split(',').count() == 4));
    // The points used read back as a wand CSV with fewer views than given.
    let used_wand = std::fs::read_to_string(format!("{}-wandpts.csv", used.display()))?;
    let back = solver::wand_files::read_wand_csv(
        &used_wand,
        &[(2560, 1600)],
        solver::wand_files::CsvOrigin::BottomLeft,
    )?;
    let given = solver::wand_files::read_wand_csv(
        &std::fs::read_to_string(dir.join("wandPts.csv"))?,
        &[(2560, 1600)],
        solver::wand_files::CsvOrigin::BottomLeft,
    )?;
    let count =
        |o: &solver::calibrate::BarObservations| o.frames.iter().flatten().flatten().count();
    assert!(
        count(&back) > 0 && count(&back) < count(&given),
        "{} of {}",
        count(&back),
        count(&given)
    );
    assert!(
        std::fs::read_to_string(format!("{}-bkgdpts.csv", used.display()))?
            .lines()
            .count()
            > 100
    );

    // Unknown intrinsics: it calibrates or says what is missing.
    match calibrate::run(&CalibrateArgs {
        intrinsics: None,
        export: Vec::new(),
        used_points: None,
        ..args.clone()
    }) {
        Ok(unknown) => println!(
            "field wand, unknown intrinsics: wand score {:.3} %",
            unknown.report.wand_score.percent()
        ),
        Err(error) => println!("field wand, unknown intrinsics refused: {error:#}"),
    }

    Ok(())
}

/// The bad wand inputs a user meets: a file of NaN rows, a camera that sees
/// nothing, one frame — each a clear error, none a panic or a hang.
#[test]
fn bad_wand_files_are_refused() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("calibrate-field-bad")?;
    let dir = field_wand_files(scratch.path())?;
    let wand_text = std::fs::read_to_string(dir.join("wandPts.csv"))?;
    let header = wand_text.lines().next().unwrap_or_default().to_owned();
    let bad = scratch.path().join("bad.csv");
    let nan_row = vec!["NaN"; 16].join(",");
    let message = {
        let mut args_bad = calibrate_args(&bad, scratch.path().join("bad.json"));
        args_bad.image_size = vec!["2560x1600".into()];
        std::fs::write(&bad, format!("{header}\n{nan_row}\n{nan_row}\n"))?;
        format!(
            "{:#}",
            calibrate::run(&args_bad).map(|_| ()).expect_err("NaN rows")
        )
    };
    println!("NaN rows: {message}");
    assert!(
        message.contains("never") || message.contains("neither") || message.contains("usable"),
        "{message}"
    );
    let mut one_frame_args = calibrate_args(&bad, scratch.path().join("bad.json"));
    one_frame_args.image_size = vec!["2560x1600".into()];
    // The frame the most cameras see.
    let first_seen = wand_text
        .lines()
        .skip(1)
        .max_by_key(|l| l.split(',').filter(|f| *f != "NaN").count())
        .unwrap_or_default();
    std::fs::write(&bad, format!("{header}\n{first_seen}\n"))?;
    let message = format!(
        "{:#}",
        calibrate::run(&one_frame_args)
            .map(|_| ())
            .expect_err("one frame")
    );
    println!("one frame: {message}");
    assert!(
        message.contains("at least") || message.contains("sees neither"),
        "{message}"
    );
    Ok(())
}
