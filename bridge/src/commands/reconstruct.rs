//! `bodycap reconstruct`: 3-D points per frame and trajectories from a
//! capture and its calibration — detect → correspond → intersect → track.
//!
//! Writes to `--out` (default `CAPTURE/reconstruction`):
//!
//! - `points.json` ([`solver::formats::points`]: per frame set its points
//!   with their σ, ray RMS and the target of each view, the targets in no
//!   point, and the two-view pairs refused as ambiguous);
//! - `trajectories.csv`: `trajectory,frame,sequence,x_m,y_m,z_m`, one row per
//!   point of a trajectory;
//! - `trajectories.json` ([`solver::formats::trajectories`]: per trajectory
//!   its first frame and a point or `null` per frame; `bodycap fit` reads
//!   it, naming the trajectories with a marker set).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context as _, bail};
use solver::correspond::CorrespondConfig;
use solver::formats::points::{PointRecord, PointsFile, PointsFrame};
use solver::formats::trajectories::TrajectoriesFile;
use solver::pipeline::{ReconstructionTotals, Reconstructor, anonymous_trajectories};
use solver::rig::Rig;
use solver::track::{TrackConfig, Trajectory, track};

use crate::recording::Capture;

/// Arguments of `bodycap reconstruct`.
#[derive(Clone, Debug, clap::Args)]
pub struct ReconstructArgs {
    /// The capture directory.
    pub capture: PathBuf,
    /// Calibration file (JSON, `solver::rig` format).
    #[arg(long)]
    pub calib: PathBuf,
    /// Output directory (default: CAPTURE/reconstruction).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Epipolar band half-width and confirmation radius, pixels.
    #[arg(long, default_value_t = 1.5)]
    pub tolerance_px: f64,
    /// Largest marker speed, m/s.
    #[arg(long, default_value_t = TrackConfig::default().max_velocity_m_per_s)]
    pub max_velocity: f64,
    /// Largest marker acceleration, m/s².
    #[arg(long, default_value_t = TrackConfig::default().max_acceleration_m_per_s2)]
    pub max_acceleration: f64,
}

/// What a reconstruction found.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Frame sets processed.
    pub frames: usize,
    /// Mean targets per view and frame.
    pub mean_targets_per_view: Vec<f64>,
    /// Mean 3-D points per frame.
    pub mean_points_per_frame: f64,
    /// Mean RMS distance of a point to its rays, metres.
    pub mean_ray_rms_m: f64,
    /// Targets left in no point, all views and frames.
    pub unmatched_targets: usize,
    /// Two-view pairs refused as ambiguous, all frames.
    pub ambiguous_pairs: usize,
    /// Trajectories of two or more points.
    pub trajectories: usize,
    /// Their mean length, frames with a point.
    pub mean_trajectory_length: f64,
    /// Where the files went.
    pub out: PathBuf,
}

/// Per-frame results before tracking.
struct FramePoints {
    points: Vec<Vec<solver::camera::Point3<f64>>>,
    file: PointsFile,
    totals: ReconstructionTotals,
}

/// Runs the command; progress and the summary go to standard error.
pub fn run(args: &ReconstructArgs) -> anyhow::Result<Summary> {
    let (capture, rig) = open(args)?;
    let reconstructed = points_per_frame(&capture, &rig, args)?;
    let track_config = TrackConfig {
        frame_interval_s: 1.0 / capture.header.frame_rate_hz,
        max_velocity_m_per_s: args.max_velocity,
        max_acceleration_m_per_s2: args.max_acceleration,
        ..TrackConfig::default()
    };
    let tracks = track(&reconstructed.points, &track_config)?;
    let long: Vec<&Trajectory> = tracks
        .trajectories
        .iter()
        .filter(|t| t.len_seen() >= 2)
        .collect();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.capture.join("reconstruction"));
    write_outputs(&out, &capture, &reconstructed.file, &long)?;

    let frames = capture.frames.len();
    let summary = Summary {
        frames,
        mean_targets_per_view: reconstructed
            .totals
            .target_counts
            .iter()
            .map(|&n| n as f64 / frames.max(1) as f64)
            .collect(),
        mean_points_per_frame: reconstructed.totals.point_count as f64 / frames.max(1) as f64,
        mean_ray_rms_m: reconstructed.totals.ray_rms_sum_m
            / reconstructed.totals.point_count.max(1) as f64,
        unmatched_targets: reconstructed.totals.unmatched_targets,
        ambiguous_pairs: reconstructed.totals.ambiguous_pairs,
        trajectories: long.len(),
        mean_trajectory_length: long.iter().map(|t| t.len_seen()).sum::<usize>() as f64
            / long.len().max(1) as f64,
        out,
    };
    eprintln!(
        "reconstruct: {} frame sets; targets per view {:?}; {:.1} points per frame; \
         mean ray residual {:.2} mm; {} targets unmatched, {} ambiguous pairs; \
         {} trajectories, mean length {:.1} frames; {} gaps bridged; files in {}",
        summary.frames,
        summary
            .mean_targets_per_view
            .iter()
            .map(|n| (n * 10.0).round() / 10.0)
            .collect::<Vec<_>>(),
        summary.mean_points_per_frame,
        summary.mean_ray_rms_m * 1e3,
        summary.unmatched_targets,
        summary.ambiguous_pairs,
        summary.trajectories,
        summary.mean_trajectory_length,
        tracks.gaps_bridged,
        summary.out.display()
    );
    Ok(summary)
}

/// The capture and a calibration that fits it.
fn open(args: &ReconstructArgs) -> anyhow::Result<(Capture, Rig)> {
    let capture = Capture::open(&args.capture)?;
    for (line, reason) in &capture.skipped {
        eprintln!("reconstruct: frames.jsonl line {line} skipped: {reason}");
    }
    let rig = crate::calib_files::read_rig(&args.calib)?;
    if rig.cameras.len() != capture.header.cameras.len() {
        bail!(
            "{} calibrates {} cameras, the capture has {}",
            args.calib.display(),
            rig.cameras.len(),
            capture.header.cameras.len()
        );
    }
    for (calibrated, recorded) in rig.cameras.iter().zip(&capture.header.cameras) {
        if (calibrated.width_px, calibrated.height_px) != (recorded.width_px, recorded.height_px) {
            bail!(
                "camera {}: calibrated for {}×{} px, recorded at {}×{}",
                recorded.name,
                calibrated.width_px,
                calibrated.height_px,
                recorded.width_px,
                recorded.height_px
            );
        }
    }
    Ok((capture, rig))
}

/// Detect, correspond and intersect every frame set.
fn points_per_frame(
    capture: &Capture,
    rig: &Rig,
    args: &ReconstructArgs,
) -> anyhow::Result<FramePoints> {
    let mut reconstructor = Reconstructor::new(
        rig.cameras.clone(),
        CorrespondConfig {
            tolerance_px: args.tolerance_px,
            ..CorrespondConfig::default()
        },
    );
    let mut result = FramePoints {
        points: Vec::with_capacity(capture.frames.len()),
        file: PointsFile::default(),
        totals: reconstructor.totals.clone(),
    };
    for (index, record) in capture.frames.iter().enumerate() {
        let images = capture.images(index)?;
        let found = reconstructor.frame(&images)?.correspondences;
        let mut points = Vec::with_capacity(found.points.len());
        let mut records = Vec::with_capacity(found.points.len());
        for matched in found.points {
            let p = matched.intersection.point_in_world;
            points.push(p);
            records.push(PointRecord {
                position_m: [p.x, p.y, p.z],
                sigma_m: Some(matched.intersection.sigma_m()),
                ray_rms_m: matched.intersection.ray_rms_m,
                targets: matched.targets,
            });
        }
        result.file.frames.push(PointsFrame {
            sequence: record.sequence,
            points: records,
            unmatched: found.unmatched,
            ambiguous_pairs: Some(found.ambiguous_pairs),
        });
        result.points.push(points);
        if (index + 1) % 25 == 0 || index + 1 == capture.frames.len() {
            eprintln!(
                "reconstruct: {}/{} frame sets",
                index + 1,
                capture.frames.len()
            );
        }
    }
    result.totals = reconstructor.totals;
    Ok(result)
}

fn write_outputs(
    out: &std::path::Path,
    capture: &Capture,
    points: &PointsFile,
    trajectories: &[&Trajectory],
) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let write = |name: &str, text: String| {
        std::fs::write(out.join(name), text)
            .with_context(|| format!("cannot write {}", out.join(name).display()))
    };
    write("points.json", points.to_json()?)?;
    let mut csv = String::from("trajectory,frame,sequence,x_m,y_m,z_m\n");
    for (id, trajectory) in trajectories.iter().enumerate() {
        for (offset, point) in trajectory.points.iter().enumerate() {
            if let Some(p) = point {
                let frame = trajectory.start_frame + offset;
                let sequence = capture.frames[frame].sequence;
                let _ = writeln!(csv, "{id},{frame},{sequence},{},{},{}", p.x, p.y, p.z);
            }
        }
    }
    let file = TrajectoriesFile {
        frame_rate_hz: capture.header.frame_rate_hz,
        frames: capture.frames.len(),
        trajectories: anonymous_trajectories(trajectories.iter().copied()),
    };
    write("trajectories.csv", csv)?;
    write("trajectories.json", file.to_json()?)
}
