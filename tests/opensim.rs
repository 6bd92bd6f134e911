//! The marker fit on a real running trial (`tests/data/opensim_hamner`: 41
//! skin markers at 60 Hz, a static trial with the arms abducted), compared
//! coordinate by coordinate with OpenSim's own inverse kinematics, as a
//! biomechanics user would: `bodycap fit run.trc --markers opensim-gait
//! --static static.trc --angles run.mot`, then `bodycap compare`.

use bodycap_tests::bridge::ScratchWebDir;
use bridge::commands::compare::{CompareArgs, run as compare};
use bridge::commands::fit::{FitArgs, FitSummary, HipCentreArg, run as fit};
use solver::fit::opensim::CoordinateComparison;

fn data(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/opensim_hamner")
        .join(name)
}

/// `bodycap fit run.trc --markers opensim-gait --static static.trc --out
/// DIR/run.bvh` with the defaults.
fn run_args(dir: &std::path::Path) -> FitArgs {
    FitArgs {
        input: data("subject02_running.trc"),
        markers: "opensim-gait".into(),
        out: dir.join("run.bvh"),
        angles: None,
        up: None,
        sigma: 0.002,
        shape_frames: 10,
        static_trial: Some(data("subject02_static.trc")),
        markers_out: None,
        functional: None,
        hip_centre: HipCentreArg::Harrington,
        smoothness: None,
        keep_placement: false,
        max_gap_s: 0.2,
    }
}

/// `args` with `--angles DIR/run.mot`, fitted, then `bodycap compare`d with
/// OpenSim's IK: the fit's summary and the table.
fn fit_and_compare(
    dir: &std::path::Path,
    args: FitArgs,
) -> anyhow::Result<(FitSummary, Vec<CoordinateComparison>)> {
    let mot = dir.join("run.mot");
    let summary = fit(&FitArgs {
        angles: Some(mot.clone()),
        ..args
    })?;
    let table = compare(&CompareArgs {
        ours: mot,
        reference: data("subject02_running_ik.mot"),
        coordinates: Vec::new(),
    })?;
    Ok((summary, table))
}

/// The RMS of coordinate `name` in `table` (infinite when missing).
fn rms(table: &[CoordinateComparison], name: &str) -> f64 {
    table
        .iter()
        .find(|c| c.name == name)
        .map_or(f64::INFINITY, |c| c.rms)
}

/// Asserts each coordinate's RMS within its bound, degrees.
fn assert_within(table: &[CoordinateComparison], bounds: &[(&str, f64)]) {
    for &(name, bound) in bounds {
        let rms = rms(table, name);
        assert!(rms <= bound, "{name}: {rms:.2}° RMS");
    }
}

#[test]
fn a_real_run_fits_close_to_opensims_inverse_kinematics() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("opensim-run")?;
    let (summary, table) = fit_and_compare(scratch.path(), run_args(scratch.path()))?;
    assert_eq!(summary.frames, 600);
    assert!(
        summary.skipped.is_empty(),
        "frames lost: {:?}",
        summary.skipped
    );
    println!(
        "opensim: marker residual {:.1} mm 3-D RMS",
        summary.rms_m * 1e3
    );
    // The bounds are 3° for these and 15 mm for the residual; what
    // holds today is guarded here, a little above what was measured (hip
    // flexion 2.0°, knee 2.8–3.0°, ankle 2.5–3.0°, 6.5 mm).
    assert_within(
        &table,
        &[
            ("hip_flexion_r", 2.5),
            ("hip_flexion_l", 2.5),
            ("knee_angle_r", 3.2),
            ("knee_angle_l", 3.2),
            ("ankle_angle_r", 3.2),
            ("ankle_angle_l", 3.2),
            ("hip_adduction_r", 6.0),
            ("hip_adduction_l", 6.0),
            ("hip_rotation_r", 6.0),
            ("hip_rotation_l", 6.0),
            ("pelvis_tilt", 6.0),
            ("pelvis_list", 6.0),
            ("pelvis_rotation", 6.0),
        ],
    );
    // Every leg coordinate moves with OpenSim's.
    for name in [
        "hip_flexion_r",
        "knee_angle_r",
        "ankle_angle_r",
        "knee_angle_l",
    ] {
        let r = table
            .iter()
            .find(|c| c.name == name)
            .map_or(0.0, |c| c.correlation);
        assert!(r > 0.98, "{name}: r = {r:.3}");
    }
    assert!(summary.rms_m < 0.010, "{:.1} mm", summary.rms_m * 1e3);
    Ok(())
}

#[test]
fn functional_hips_and_knees_from_the_run_itself_keep_the_angles_close() -> anyhow::Result<()> {
    // The run moves the hips and knees through their range: SCoRE and SARA
    // find their centres in it (what `--functional` adds to the static
    // trial's landmarks).
    let scratch = ScratchWebDir::new("opensim-functional")?;
    let (summary, table) = fit_and_compare(
        scratch.path(),
        FitArgs {
            functional: Some(data("subject02_running.trc")),
            ..run_args(scratch.path())
        },
    )?;
    assert!(summary.skipped.is_empty() && summary.rms_m < 0.010);
    // Measured: knee 2.6–3.0°, hip flexion 3.9° (SCoRE's hip sits elsewhere
    // than OpenSim's scaled generic pelvis puts it).
    assert_within(
        &table,
        &[
            ("knee_angle_r", 3.2),
            ("knee_angle_l", 3.2),
            ("hip_flexion_r", 4.5),
            ("hip_flexion_l", 4.5),
        ],
    );
    Ok(())
}

#[test]
fn the_sets_own_pelvis_puts_the_hips_where_opensim_measures_the_knee_from() -> anyhow::Result<()> {
    // `--hip-centre set`: the hips where opensim-gait's pelvis markers (the
    // generic model's) put them, not Harrington's regression. The femur's
    // axis then runs as OpenSim's does, and the knees' bias shrinks.
    let scratch = ScratchWebDir::new("opensim-set-hips")?;
    let (summary, table) = fit_and_compare(
        scratch.path(),
        FitArgs {
            hip_centre: HipCentreArg::Set,
            ..run_args(scratch.path())
        },
    )?;
    assert!(summary.skipped.is_empty() && summary.rms_m < 0.010);
    // Measured: knee 2.1 / 2.5°, ankle 2.4 / 2.4°, hip flexion 3.0 / 3.1°.
    assert_within(
        &table,
        &[
            ("knee_angle_r", 2.7),
            ("knee_angle_l", 2.7),
            ("ankle_angle_r", 2.7),
            ("ankle_angle_l", 2.7),
            ("hip_flexion_r", 3.5),
            ("hip_flexion_l", 3.5),
        ],
    );
    Ok(())
}

#[test]
fn a_static_trial_with_too_few_markers_is_refused_by_name() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("opensim-few")?;
    // The static trial cut to three markers.
    let text = std::fs::read_to_string(data("subject02_static.trc"))?;
    let lines: Vec<&str> = text.lines().collect();
    let keep = 2 + 3 * 3;
    let mut cut: Vec<String> = lines[..3].iter().map(|l| (*l).to_owned()).collect();
    cut[2] = cut[2].replacen("\t49\t", "\t3\t", 1);
    for line in &lines[3..] {
        let cells: Vec<&str> = line.split('\t').collect();
        cut.push(cells[..keep.min(cells.len())].join("\t"));
    }
    let short = scratch.path().join("static.trc");
    std::fs::write(&short, cut.join("\n"))?;
    let error = fit(&FitArgs {
        static_trial: Some(short),
        ..run_args(scratch.path())
    })
    .err()
    .ok_or_else(|| anyhow::anyhow!("a three-marker static trial was accepted"))?;
    let message = format!("{error:#}");
    assert!(
        message.contains("sees 3 of the marker set's markers") && message.contains("R.Knee.Lat"),
        "{message}"
    );
    Ok(())
}

#[test]
fn an_unknown_marker_set_name_lists_the_shipped_ones() {
    let error = fit(&FitArgs {
        markers: "plug-in-gaitt".into(),
        static_trial: None,
        ..run_args(&std::env::temp_dir())
    })
    .err()
    .map(|e| format!("{e:#}"))
    .unwrap_or_default();
    assert!(error.contains("opensim-gait"), "{error}");
}

#[test]
fn a_short_gap_is_filled_and_the_fit_does_not_jump() -> anyhow::Result<()> {
    let scratch = ScratchWebDir::new("opensim-gap")?;
    let text = std::fs::read_to_string(data("subject02_running.trc"))?;
    let lines: Vec<&str> = text.lines().collect();
    let names: Vec<&str> = lines[3]
        .split('\t')
        .skip(2)
        .filter(|n| !n.is_empty())
        .collect();
    let heel = names
        .iter()
        .position(|n| *n == "R.Heel")
        .ok_or_else(|| anyhow::anyhow!("no R.Heel"))?;
    // Frames 100–109 (0.17 s at 60 Hz) without the right heel.
    let mut cut: Vec<String> = lines.iter().map(|l| (*l).to_owned()).collect();
    for line in &mut cut[5 + 100..5 + 110] {
        let mut cells: Vec<&str> = line.split('\t').collect();
        for c in 0..3 {
            cells[2 + 3 * heel + c] = "";
        }
        *line = cells.join("\t");
    }
    let holed = scratch.path().join("run.trc");
    std::fs::write(&holed, cut.join("\n"))?;
    let args = |input: std::path::PathBuf, max_gap_s: f64| FitArgs {
        input,
        max_gap_s,
        ..run_args(scratch.path())
    };
    let whole = fit(&args(data("subject02_running.trc"), 0.2))?;
    let filled = fit(&args(holed.clone(), 0.2))?;
    let open = fit(&args(holed, 0.0))?;
    assert!(filled.skipped.is_empty() && open.skipped.is_empty());
    let largest = |a: &[Vec<f64>], b: &[Vec<f64>]| {
        a[100..110]
            .iter()
            .zip(&b[100..110])
            .flat_map(|(p, q)| p.iter().zip(q).skip(6).map(|(x, y)| (x - y).abs()))
            .fold(0.0_f64, f64::max)
            .to_degrees()
    };
    let (with_fill, without) = (
        largest(&filled.poses, &whole.poses),
        largest(&open.poses, &whole.poses),
    );
    println!("gap: largest angle change {with_fill:.2}° filled, {without:.2}° left open");
    assert!(with_fill < 1.0, "{with_fill}°");
    assert!(with_fill <= without, "{with_fill}° vs {without}°");
    Ok(())
}
