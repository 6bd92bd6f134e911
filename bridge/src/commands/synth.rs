//! `bodycap synth`: writes the synthetic capture with its exact truth.
//!
//! Output directory:
//!
//! - the capture in the [`crate::recording`] format;
//! - `rig.json`: the exact calibration ([`solver::rig`] format);
//! - `truth.json`: the true 3-D markers per frame set,
//!   `{"format": "bodycap-truth", "version": 1, "frame_rate_hz": 25.0,
//!     "marker_names": ["head", …],
//!     "frames": [{"sequence": 0, "time_s": 0.0, "markers_m": [[x, y, z], …]}]}`,
//!   marker `k` of every frame being `marker_names[k]`, world frame, metres.
//!
//! The scene is the walking stand-in of [`solver::synth`]; joint angles and
//! body dimensions join the truth file with the articulated body model.

use std::path::PathBuf;

use anyhow::Context as _;
use serde::Serialize;
use solver::rig::Rig;
use solver::synth::{SynthConfig, SyntheticScene, TARGET_NAMES};

use crate::recording::{CaptureCamera, CaptureWriter};

/// Arguments of `bodycap synth`.
#[derive(Clone, Debug, clap::Args)]
pub struct SynthArgs {
    /// Directory to write (created; must not hold a capture yet).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of frame sets.
    #[arg(long, default_value_t = 50)]
    pub frames: u64,
    /// Frame rate, frames per second.
    #[arg(long, default_value_t = 25.0)]
    pub fps: f64,
    /// Seed of the image noise.
    #[arg(long, default_value_t = 1998)]
    pub seed: u64,
}

#[derive(Serialize)]
struct Truth {
    format: &'static str,
    version: u32,
    frame_rate_hz: f64,
    marker_names: &'static [&'static str],
    frames: Vec<TruthFrame>,
}

#[derive(Serialize)]
struct TruthFrame {
    sequence: u64,
    time_s: f64,
    markers_m: Vec<[f64; 3]>,
}

/// Runs the command; progress goes to standard error.
pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    if !(args.fps > 0.0 && args.fps.is_finite()) {
        anyhow::bail!("--fps {} is not a positive frame rate", args.fps);
    }
    let mut scene = SyntheticScene::new(SynthConfig {
        frame_rate_hz: args.fps,
        seed: args.seed,
        ..SynthConfig::default()
    });
    let cameras = scene
        .cameras()
        .iter()
        .map(|c| CaptureCamera {
            name: c.name.clone(),
            width_px: c.width_px,
            height_px: c.height_px,
        })
        .collect();
    let mut writer = CaptureWriter::create(&args.out, args.fps, cameras)?;
    let rig = Rig {
        cameras: scene.cameras().to_vec(),
    };
    std::fs::write(args.out.join("rig.json"), rig.to_json()?)
        .with_context(|| format!("cannot write {}", args.out.join("rig.json").display()))?;
    let mut truth = Truth {
        format: "bodycap-truth",
        version: 1,
        frame_rate_hz: args.fps,
        marker_names: &TARGET_NAMES,
        frames: Vec::new(),
    };
    for sequence in 0..args.frames {
        let time_s = scene.frame_time_s(sequence);
        let images = scene.render_frame(sequence);
        writer.append(sequence, (time_s * 1e6).round() as u64, &images)?;
        truth.frames.push(TruthFrame {
            sequence,
            time_s,
            markers_m: scene
                .targets_at(time_s)
                .iter()
                .map(|p| [p.x, p.y, p.z])
                .collect(),
        });
        if (sequence + 1) % 25 == 0 || sequence + 1 == args.frames {
            eprintln!("synth: {}/{} frame sets", sequence + 1, args.frames);
        }
    }
    std::fs::write(args.out.join("truth.json"), serde_json::to_string(&truth)?)
        .with_context(|| format!("cannot write {}", args.out.join("truth.json").display()))?;
    eprintln!(
        "synth: wrote {} frame sets of {} cameras, rig.json and truth.json to {}",
        args.frames,
        rig.cameras.len(),
        args.out.display()
    );
    Ok(())
}
