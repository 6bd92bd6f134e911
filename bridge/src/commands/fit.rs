//! `bodycap fit`: joint angles and body dimensions from marker trajectories,
//! written as BVH (and the joint angles in degrees as CSV or JSON).
//!
//! Input: marker trajectories — an OpenSim TRC file, a C3D file (Vicon,
//! Qualisys), or our own reconstruction's `trajectories.json` (anonymous
//! tracks, named by the body model: [`solver::fit::labelling`]); by
//! extension — and a marker set file ([`solver::fit::markers`]
//! JSON: per marker its bone and its offset in the bone's frame). Markers of
//! the input that the set does not name are ignored; markers of the set that
//! the input lacks are missing in every frame.
//!
//! Shape and motion: one set of body dimensions and a pose per frame are
//! adjusted together over the first `--shape-frames` frames
//! ([`solver::fit::sequence`]), then every frame is fitted with that shape
//! held, each from the previous frame's pose (the first from the automatic
//! upright start). Frames with fewer than [`MIN_MARKERS`] markers
//! keep the previous pose and are reported.
//!
//! With a static trial (`--static TRIAL`), the subject standing in any
//! posture: the body's dimensions, the joint centres from the set's
//! landmarks (Harrington's hips, epicondyle and malleolus midpoints) and each
//! marker's place on its bone come from it ([`solver::fit::static_trial`]),
//! and the motion is fitted with them held. With a functional trial as well
//! (`--functional TRIAL`), the hips come from SCoRE and the knees from their
//! SARA axes ([`solver::fit::functional`]).
//!
//! Marker placement on the motion: unless `--keep-placement`, a first pass
//! over every few frames places each marker where the motion sees it on its
//! bone ([`solver::fit::placement`]), then every frame is fitted.
//!
//! Temporal smoothness (`--smoothness σ`): after the tracking pass, the
//! poses' second differences are added to the cost
//! ([`solver::fit::sequence::smooth_poses`]).

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use solver::body::BodyModel;
use solver::c3d::read_c3d;
use solver::camera::Point3;
use solver::export::to_bvh;
use solver::fit::functional::{
    FunctionalCentre, FunctionalConfig, FunctionalMethod, functional_centres,
};
use solver::fit::labelling::{LabelConfig, label};
use solver::fit::markers::{MarkerObservations, MarkerSet, Tracked};
use solver::fit::placement::{FittedMotion, PlacementConfig, refine};
use solver::fit::sequence::{SMOOTHING_SWEEPS, smooth_poses};
use solver::fit::static_trial::{HipCentre, StaticTrial, StaticTrialConfig};
use solver::fit::{FitConfig, ObservationType};
use solver::formats::trajectories::TrajectoriesFile;
use solver::pipeline::{MotionFitConfig, fit_poses, shape_frames};
use solver::trc::read_trc;

/// Arguments of `bodycap fit`.
#[derive(Clone, Debug, clap::Args)]
pub struct FitArgs {
    /// Marker trajectories: an OpenSim TRC file (`.trc`), a C3D file
    /// (`.c3d`), or the `trajectories.json` of `bodycap reconstruct`
    /// (anonymous tracks, named by the body model with the marker set).
    pub input: PathBuf,
    /// The marker set: the name of one shipped (`opensim-gait`; see
    /// `solver::fit::marker_sets`) or a bodycap-markerset JSON file (each
    /// marker's bone and offset).
    #[arg(long)]
    pub markers: PathBuf,
    /// The motion to write: BVH, or when the name ends in `.glb` the
    /// animated virtual human as glTF 2.0 binary (the complete animation
    /// model's skin on the fitted skeleton, with the motion).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the joint angles (degrees; translations in metres): CSV,
    /// JSON when the name ends in `.json`, or OpenSim's coordinates
    /// (`hip_flexion_r`, `knee_angle_r` … with OpenSim's signs) as a `.mot`
    /// when it ends in `.mot`.
    #[arg(long)]
    pub angles: Option<PathBuf>,
    /// The input's up axis, `y` or `z` (default: `y` for TRC, OpenSim's
    /// convention; `z` for C3D, Vicon's and Qualisys').
    #[arg(long)]
    pub up: Option<String>,
    /// A-priori σ of a marker coordinate, metres.
    #[arg(long, default_value_t = 0.002)]
    pub sigma: f64,
    /// Frames whose fits set the body's dimensions.
    #[arg(long, default_value_t = 10)]
    pub shape_frames: usize,
    /// A static trial (TRC or C3D, the same markers) of the subject standing
    /// still, in any posture: the body's dimensions, the joint centres and
    /// the markers' places on their bones come from it, the marker set's
    /// offsets serving as the start.
    #[arg(long = "static")]
    pub static_trial: Option<PathBuf>,
    /// Where the static trial puts the hip centres: `harrington`
    /// (Harrington 2007's regression from the ASIS and PSIS or sacrum) or
    /// `set` (where the marker set's own pelvis markers put them; for
    /// `opensim-gait`, OpenSim's scaled generic pelvis, to compare like with
    /// like with OpenSim's inverse kinematics).
    #[arg(long, value_enum, default_value_t = HipCentreArg::Harrington)]
    pub hip_centre: HipCentreArg,
    /// A functional trial (TRC or C3D, the same markers) that moves the hips
    /// and knees through their range (a star arc, squats, walking or
    /// running; the motion trial itself serves): with `--static`, the hip
    /// centres by SCoRE and the knees' by their SARA axis replace the
    /// regression's and the midpoints' (`solver::fit::functional`).
    #[arg(long)]
    pub functional: Option<PathBuf>,
    /// Write the marker set with the offsets used (fitted with `--static`).
    #[arg(long)]
    pub markers_out: Option<PathBuf>,
    /// The longest marker gap filled before the fit, seconds (by the
    /// segment's other markers where three are seen, else by a cubic
    /// through the frames either side); 0 fills none.
    #[arg(long = "max-gap", default_value_t = 0.2)]
    pub max_gap_s: f64,
    /// Keep the markers where the static trial (or the set) placed them on
    /// their bones. By default each marker's placement is refined on the
    /// motion itself after a first pass (the mean of where every frame sees
    /// it on its bone, the first placement as a prior of σ 20 mm), and the
    /// motion is fitted again: skin and the shoulder girdle move between a
    /// static trial and the motion.
    #[arg(long)]
    pub keep_placement: bool,
    /// Temporal smoothness: σ of a frame's departure from constant angular
    /// velocity, degrees (the root's translation takes the same value in
    /// radians as metres: 1° is 17 mm). Off by default; 1–3° steadies noisy
    /// markers without visible lag.
    #[arg(long)]
    pub smoothness: Option<f64>,
}

/// `--hip-centre`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum HipCentreArg {
    /// Harrington 2007's regression.
    Harrington,
    /// The marker set's pelvis geometry.
    Set,
}

impl From<HipCentreArg> for HipCentre {
    fn from(arg: HipCentreArg) -> Self {
        match arg {
            HipCentreArg::Harrington => Self::Harrington,
            HipCentreArg::Set => Self::MarkerSet,
        }
    }
}

/// Fewest markers for a frame to be fitted.
pub const MIN_MARKERS: usize = 6;

/// What the command did.
#[derive(Clone, Debug, PartialEq)]
pub struct FitSummary {
    /// Frames written.
    pub frames: usize,
    /// Frames that kept the previous pose (too few markers).
    pub skipped: Vec<usize>,
    /// 3-D RMS marker residual over the fitted frames, metres.
    pub rms_m: f64,
    /// The fitted shape.
    pub shape: Vec<f64>,
    /// The fitted poses, one per frame.
    pub poses: Vec<Vec<f64>>,
    /// Per frame, the DOFs its markers left undetermined (before any
    /// smoothing).
    pub undetermined_dofs: Vec<Vec<usize>>,
}

/// Runs the command; progress goes to standard error.
pub fn run(args: &FitArgs) -> anyhow::Result<FitSummary> {
    check_settings(args)?;
    let model = BodyModel::standard();
    let mut set = read_set(&args.markers, &model)?;
    let (mut observed, data_rate_hz) = read_observed(&args.input, &set, args.up.as_deref())?;
    fill_gaps(&set, &mut observed, data_rate_hz, args.max_gap_s);
    let config = MotionFitConfig {
        sigma_m: args.sigma,
        shape_frames: args.shape_frames,
        min_markers: MIN_MARKERS,
        ..MotionFitConfig::default()
    };
    // 1. The body's dimensions: one shape and a pose per frame adjusted
    //    together over the first frames.
    let chosen = shape_frames(&observed, &config)?;
    let shape = fit_shape(args, &model, &mut set, &chosen, &config.fit)?;
    // 2. The markers placed on the motion (a first pass over every few
    //    frames).
    if !args.keep_placement {
        set = place_on_motion(&model, &set, &shape, &observed, &config)?;
    }
    if let Some(path) = &args.markers_out {
        std::fs::write(path, set.to_json(&model))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    // 3. Every frame with that shape, warm started.
    let tracked = fit_poses(
        &model,
        &set,
        &shape,
        &observed,
        &config,
        &mut |done, frames| {
            // About a hundred lines however long the take.
            if done % frames.div_ceil(100).max(1) == 0 || done == frames {
                eprintln!("fit: {done}/{frames} frames");
            }
        },
    )?;
    let Tracked {
        mut poses,
        skipped,
        undetermined_dofs,
    } = tracked;
    let held = FitConfig {
        fit_shape: false,
        ..config.fit
    };
    if let Some(smoothness_deg) = args.smoothness {
        let observations: Vec<MarkerObservations<'_>> = observed
            .iter()
            .map(|positions| MarkerObservations {
                set: &set,
                positions,
                sigma_m: args.sigma,
            })
            .collect();
        let frames: Vec<Vec<&dyn ObservationType>> = observations
            .iter()
            .enumerate()
            .map(|(k, o)| {
                if skipped.contains(&k) {
                    Vec::new()
                } else {
                    vec![o as &dyn ObservationType]
                }
            })
            .collect();
        smooth_poses(
            &model,
            &shape,
            &frames,
            &mut poses,
            smoothness_deg.to_radians(),
            &held,
            &mut |sweep| eprintln!("fit: smoothing sweep {}/{SMOOTHING_SWEEPS}", sweep + 1),
        )?;
    }
    let frame_time_s = 1.0 / data_rate_hz;
    let bytes = motion_file(&args.out, &model, &shape, &poses, frame_time_s)?;
    std::fs::write(&args.out, bytes)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if let Some(path) = &args.angles {
        write_angles(path, &model, &shape, &poses, frame_time_s)?;
    }
    let rms_m = set.rms_m(&model, &shape, &poses, &observed)?;
    eprintln!(
        "fit: {} frames, {} kept the previous pose; marker residual {:.2} mm 3-D RMS ({:.2} mm per coordinate); wrote {}",
        poses.len(),
        skipped.len(),
        rms_m * 1e3,
        rms_m * 1e3 / 3_f64.sqrt(),
        args.out.display()
    );
    report_worst_markers(&model, &set, &shape, &poses, &observed)?;
    Ok(FitSummary {
        frames: poses.len(),
        skipped,
        rms_m,
        shape,
        poses,
        undetermined_dofs,
    })
}

/// Names the markers with the largest residuals.
fn report_worst_markers(
    model: &BodyModel,
    set: &MarkerSet,
    shape: &[f64],
    poses: &[Vec<f64>],
    observed: &[Vec<Option<Point3<f64>>>],
) -> anyhow::Result<()> {
    let mut worst: Vec<(f64, &str)> = set
        .rms_per_marker_m(model, shape, poses, observed)?
        .iter()
        .zip(&set.markers)
        .filter_map(|(rms, marker)| Some(((*rms)?, marker.name.as_str())))
        .collect();
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    if !worst.is_empty() {
        eprintln!(
            "fit: largest marker residuals (mm, 3-D RMS): {}",
            listing(worst.iter().map(|&(rms, name)| (name, rms)))
        );
    }
    Ok(())
}

/// How many markers a report names.
const MARKERS_LISTED: usize = 6;

/// Markers named with a length in millimetres, the first
/// [`MARKERS_LISTED`].
fn listing<'a>(markers: impl Iterator<Item = (&'a str, f64)>) -> String {
    markers
        .take(MARKERS_LISTED)
        .map(|(name, length_m)| format!("{name} {:.1}", length_m * 1e3))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Step 2 of [`run`]: every marker's placement refined on the motion
/// ([`solver::fit::placement`]) tracked over every few frames (about
/// [`PLACEMENT_FRAMES`] of them, which place a marker as well as all do), and
/// the moves reported.
fn place_on_motion(
    model: &BodyModel,
    set: &MarkerSet,
    shape: &[f64],
    observed: &[Vec<Option<Point3<f64>>>],
    config: &MotionFitConfig,
) -> anyhow::Result<MarkerSet> {
    let stride = (observed.len() / PLACEMENT_FRAMES).max(1);
    let sampled: Vec<Vec<Option<Point3<f64>>>> = observed.iter().step_by(stride).cloned().collect();
    let first = fit_poses(model, set, shape, &sampled, config, &mut |done, frames| {
        if done % frames.div_ceil(10).max(1) == 0 || done == frames {
            eprintln!("fit: placing the markers on the motion, {done}/{frames} frames");
        }
    })?;
    let motion = FittedMotion {
        model,
        shape,
        poses: &first.poses,
        frames: &sampled,
        skipped: &first.skipped,
    };
    let placement = refine(
        set,
        &motion,
        &PlacementConfig {
            sigma_m: config.sigma_m,
            ..PlacementConfig::default()
        },
    );
    let moved = placement.moved_beyond(REPORTED_MOVE_M);
    if moved.is_empty() {
        eprintln!(
            "fit: marker placement refined on the motion: none moved more than {:.0} mm",
            REPORTED_MOVE_M * 1e3
        );
    } else {
        eprintln!(
            "fit: marker placement refined on the motion, moved more than {:.0} mm (mm): {}{}",
            REPORTED_MOVE_M * 1e3,
            listing(
                moved
                    .iter()
                    .map(|&(m, d)| (placement.set.markers[m].name.as_str(), d))
            ),
            if moved.len() > MARKERS_LISTED {
                format!(" and {} more", moved.len() - MARKERS_LISTED)
            } else {
                String::new()
            }
        );
    }
    Ok(placement.set)
}

/// About how many frames the placement is refined on.
const PLACEMENT_FRAMES: usize = 200;

/// Placement moves reported, metres.
const REPORTED_MOVE_M: f64 = 0.015;

/// The numbers among the arguments, each in its range.
fn check_settings(args: &FitArgs) -> anyhow::Result<()> {
    if !(args.sigma > 0.0 && args.sigma.is_finite()) {
        bail!("--sigma {} is not a positive length", args.sigma);
    }
    if !(args.max_gap_s >= 0.0 && args.max_gap_s.is_finite()) {
        bail!("--max-gap {} is not a duration in seconds", args.max_gap_s);
    }
    if let Some(smoothness) = args.smoothness
        && !(smoothness > 0.0 && smoothness.is_finite())
    {
        bail!("--smoothness {smoothness} is not a positive angle in degrees");
    }
    Ok(())
}

/// Short gaps filled, so that a frame does not jump as a marker drops out
/// and back in ([`solver::fit::gaps`]); what was filled goes to standard
/// error.
fn fill_gaps(set: &MarkerSet, observed: &mut MarkerFrames, data_rate_hz: f64, max_gap_s: f64) {
    let mut gaps = solver::fit::gaps::fill_gaps(
        set,
        observed,
        data_rate_hz,
        &solver::fit::gaps::GapConfig {
            max_gap_s,
            ..solver::fit::gaps::GapConfig::default()
        },
    );
    // A marker the take never sees is reported missing already, not as a gap.
    let frames = observed.len();
    gaps.left_open.retain(|&(_, _, length)| length < frames);
    if !gaps.filled.is_empty() || !gaps.left_open.is_empty() {
        eprintln!(
            "fit: gaps: {} frames filled, {} gaps left open (longer than {max_gap_s} s or at the ends)",
            gaps.frames_filled(),
            gaps.left_open.len(),
        );
        for line in gaps.summary(set).lines() {
            eprintln!("fit:   {line}");
        }
    }
}

/// Our own reconstruction: its anonymous trajectories named with `set`
/// by the body model ([`solver::fit::labelling`]); world frame already.
fn read_reconstruction(
    path: &std::path::Path,
    set: &MarkerSet,
) -> anyhow::Result<(MarkerFrames, f64)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let TrajectoriesFile {
        frame_rate_hz,
        frames,
        trajectories,
    } = TrajectoriesFile::from_json(&text).with_context(|| path.display().to_string())?;
    let model = BodyModel::standard();
    let labels = label(&model, set, &trajectories, frames, &LabelConfig::default())
        .with_context(|| format!("{}: cannot name the trajectories", path.display()))?;
    let named = labels.marker_of.iter().flatten().count();
    eprintln!(
        "fit: named {named} of {} trajectories with the marker set (from frame {}, {:.1} mm RMS)",
        trajectories.len(),
        labels.first_frame,
        labels.first_rms_m * 1e3
    );
    Ok((
        labels.marker_frames(&trajectories, set.markers.len(), frames),
        frame_rate_hz,
    ))
}

/// The kinds of marker input, by file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum InputFormat {
    Trc,
    C3d,
    /// `bodycap reconstruct`'s `trajectories.json`: anonymous tracks.
    Trajectories,
}

impl InputFormat {
    fn of(path: &std::path::Path) -> anyhow::Result<Self> {
        let extension = path.extension().map(|e| e.to_string_lossy().to_lowercase());
        match extension.as_deref() {
            Some("trc") => Ok(Self::Trc),
            Some("c3d") => Ok(Self::C3d),
            Some("json") => Ok(Self::Trajectories),
            _ => bail!(
                "{}: expected marker trajectories as .trc (OpenSim), .c3d (Vicon, Qualisys) or bodycap reconstruct's trajectories.json",
                path.display()
            ),
        }
    }
}

/// The functional joint centres of the trial at `path`, each reported.
fn functional_trial(
    path: &std::path::Path,
    args: &FitArgs,
    model: &BodyModel,
    set: &MarkerSet,
) -> anyhow::Result<Vec<FunctionalCentre>> {
    let (frames, _) = read_observed(path, set, args.up.as_deref())
        .with_context(|| format!("functional trial {}", path.display()))?;
    let report = functional_centres(model, set, &frames, &FunctionalConfig::default());
    for centre in &report.centres {
        eprintln!(
            "fit: functional trial: {} by {} over {} frames, the two segments' centres {:.1} mm apart (RMS), σ {:.1} mm",
            model.joints[centre.joint].name,
            match centre.method {
                FunctionalMethod::Score => "SCoRE",
                FunctionalMethod::Sara => "SARA",
            },
            centre.frames,
            centre.rms_m * 1e3,
            centre.sigma_m * 1e3
        );
    }
    for (joint, why) in &report.failed {
        eprintln!("fit: functional trial: no centre for {joint}: {why}");
    }
    Ok(report.centres)
}

/// The body's dimensions over the `chosen` frames, or with `--static` from
/// the static trial, which also places the markers of `set`
/// ([`solver::fit::static_trial`]).
fn fit_shape(
    args: &FitArgs,
    model: &BodyModel,
    set: &mut MarkerSet,
    chosen: &[Vec<Option<Point3<f64>>>],
    config: &FitConfig,
) -> anyhow::Result<Vec<f64>> {
    let Some(path) = &args.static_trial else {
        return Ok(set.fit_sequence(model, chosen, args.sigma, config)?.shape);
    };
    let (trial, _) = read_observed(path, set, args.up.as_deref())?;
    let functional = match &args.functional {
        Some(functional_path) => functional_trial(functional_path, args, model, set)?,
        None => Vec::new(),
    };
    let calibrated = solver::fit::static_trial::calibrate_with_functional(
        model,
        set,
        &trial,
        &functional,
        &StaticTrialConfig {
            hip_centre: args.hip_centre.into(),
            ..StaticTrialConfig::default()
        },
        config,
    )
    .with_context(|| path.display().to_string())?;
    if args.hip_centre == HipCentreArg::Set && args.functional.is_none() {
        eprintln!(
            "fit: hip centres where the marker set's pelvis markers put them (--hip-centre set)"
        );
    }
    report_static(model, set, &calibrated, path);
    if !calibrated.centres.is_empty() {
        *set = calibrated.set;
        return Ok(calibrated.shape);
    }
    // No landmarks: in one pose a bone's length and its markers' offsets
    // along it trade off exactly, so the motion's first frames decide them,
    // the static pose found holding the trial's posture.
    eprintln!(
        "fit: no joint centre from landmarks: the offsets and lengths are fitted over the static trial and the first {} frames",
        chosen.len()
    );
    let (placed, solution) = calibrated.set.fit_sequence_with_offsets(
        model,
        &calibrated.frame,
        &calibrated.pose,
        chosen,
        args.sigma,
        config,
        OFFSET_ROUNDS,
    )?;
    *set = placed;
    Ok(solution.shape)
}

/// Most rounds of the offsets' fit over the motion, without landmarks.
pub const OFFSET_ROUNDS: usize = 100;

/// What the static trial found, on standard error.
fn report_static(
    model: &BodyModel,
    set: &MarkerSet,
    calibrated: &StaticTrial,
    path: &std::path::Path,
) {
    let names = |markers: &[usize]| {
        markers
            .iter()
            .map(|&m| set.markers[m].name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    eprintln!(
        "fit: static trial {} ({} frames): anatomical markers {:.1} mm 3-D RMS from the set's offsets before placement",
        path.display(),
        calibrated.frames,
        calibrated.residual_m * 1e3
    );
    let from_rest = calibrated.from_rest_deg(model);
    let shown: Vec<String> = from_rest
        .iter()
        .take(4)
        .map(|&(k, deg)| format!("{} {deg:.1}°", model.dofs[k].name))
        .collect();
    eprintln!(
        "fit: static pose from the rest pose: {}",
        if shown.is_empty() {
            "at rest".to_owned()
        } else {
            shown.join(", ")
        }
    );
    for centre in &calibrated.centres {
        eprintln!(
            "fit: joint centre {}: {}",
            model.joints[centre.joint].name, centre.method
        );
    }
    if !calibrated.unseen.is_empty() {
        eprintln!(
            "fit: not in the static trial, offsets kept from the set: {}",
            names(&calibrated.unseen)
        );
    }
    if !calibrated.undetermined.is_empty() {
        eprintln!(
            "fit: on bones with fewer than three anatomical points, placed by the standing prior: {}",
            names(&calibrated.undetermined)
        );
    }
    if !calibrated.excluded.is_empty() {
        eprintln!(
            "fit: left out of the static pose, far from the set's offsets: {}",
            names(&calibrated.excluded)
        );
    }
    for &m in &calibrated.implausible {
        eprintln!(
            "fit: warning: marker {} moved {:.0} mm from the set's offset on {}: mislabelled or misplaced?",
            set.markers[m].name,
            calibrated.moved_m[m] * 1e3,
            model.joints[set.markers[m].joint].name
        );
    }
    if let Some((m, moved)) = calibrated
        .moved_m
        .iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))
    {
        eprintln!(
            "fit: markers placed, moved up to {:.1} mm from the set's offsets ({})",
            moved * 1e3,
            set.markers[m].name
        );
    }
}

/// Per frame, per marker of the set, its world position or `None`.
type MarkerFrames = Vec<Vec<Option<Point3<f64>>>>;

/// The marker set shipped under that name, or the marker set file.
fn read_set(path: &std::path::Path, model: &BodyModel) -> anyhow::Result<MarkerSet> {
    if let Some(set) = path
        .to_str()
        .and_then(|name| solver::fit::marker_sets::named(name, model))
    {
        return set.with_context(|| format!("the shipped marker set {}", path.display()));
    }
    if !path.exists() {
        bail!(
            "--markers {}: neither a marker set file nor one shipped ({})",
            path.display(),
            solver::fit::marker_sets::names().join(", ")
        );
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    MarkerSet::from_json(&text, model).with_context(|| path.display().to_string())
}

/// Per frame, `set`'s markers of the trajectories file `path` in the world
/// frame (`None` where missing), with its frame rate.
fn read_observed(
    path: &std::path::Path,
    set: &MarkerSet,
    up: Option<&str>,
) -> anyhow::Result<(MarkerFrames, f64)> {
    let format = InputFormat::of(path)?;
    let y_up = match up {
        None => format == InputFormat::Trc,
        Some("y" | "Y") => true,
        Some("z" | "Z") => false,
        Some(other) => bail!("--up {other:?}: y or z"),
    };
    let trajectories = match format {
        InputFormat::Trc => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            read_trc(&text).with_context(|| path.display().to_string())?
        }
        InputFormat::C3d => {
            let bytes =
                std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
            read_c3d(&bytes).with_context(|| path.display().to_string())?
        }
        InputFormat::Trajectories => return read_reconstruction(path, set),
    };
    if trajectories.frames.is_empty() {
        bail!("{}: no frames", path.display());
    }
    // Columns of the set's markers in the file.
    let columns: Vec<Option<usize>> = set
        .markers
        .iter()
        .map(|m| trajectories.names.iter().position(|n| m.answers_to(n)))
        .collect();
    let absent: Vec<&str> = set
        .markers
        .iter()
        .zip(&columns)
        .filter(|(_, c)| c.is_none())
        .map(|(m, _)| m.name.as_str())
        .collect();
    if absent.len() == set.markers.len() {
        bail!(
            "none of the marker set's markers is in {} (it has {})",
            path.display(),
            trajectories.names.join(", ")
        );
    }
    if !absent.is_empty() {
        eprintln!(
            "fit: markers missing from {}: {}",
            path.display(),
            absent.join(", ")
        );
    }
    let world = trajectories.to_world(y_up);
    let observed = world
        .iter()
        .map(|frame| columns.iter().map(|c| c.and_then(|c| frame[c])).collect())
        .collect();
    Ok((observed, trajectories.data_rate_hz))
}

/// Joint angles as CSV ([`solver::export::angles_csv`]), for a `.json`
/// path JSON ([`solver::export::angles_json`]), for a `.mot` OpenSim's
/// coordinates ([`solver::fit::opensim`]).
fn write_angles(
    path: &std::path::Path,
    model: &BodyModel,
    shape: &[f64],
    poses: &[Vec<f64>],
    frame_time_s: f64,
) -> anyhow::Result<()> {
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let text = match extension.as_str() {
        "json" => solver::export::angles_json(model, poses, frame_time_s)?,
        "mot" => {
            let motion = solver::fit::opensim::motion(model, shape, poses, frame_time_s)?;
            let name = path
                .file_stem()
                .map_or_else(|| "bodycap".into(), |s| s.to_string_lossy().into_owned());
            solver::fit::opensim::to_mot(&motion, &name)
        }
        _ => solver::export::angles_csv(model, poses, frame_time_s)?,
    };
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The fitted motion as the file `out` names: BVH, or glTF binary for a
/// `.glb` (the skin of the complete animation model on the fitted body).
fn motion_file(
    out: &std::path::Path,
    model: &BodyModel,
    shape: &[f64],
    poses: &[Vec<f64>],
    frame_time_s: f64,
) -> anyhow::Result<Vec<u8>> {
    let is_glb = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("glb"));
    if !is_glb {
        return Ok(to_bvh(model, shape, poses, frame_time_s)?.into_bytes());
    }
    eprintln!("fit: building the skin (metaballs, B-spline patches)");
    let body = solver::body::metaballs::MetaballBody::standard(model, shape);
    let skin = solver::body::skin::SkinMesh::build(
        model,
        shape,
        &body,
        &solver::body::skin::SkinConfig::default(),
    )
    .context("cannot build the skin for the glTF")?;
    solver::gltf::to_glb(model, shape, &skin, poses, frame_time_s).context("cannot write the glTF")
}
