//! `bodycap convert`: a calibration from one file format to another —
//! bodycap JSON, Anipose / Pose2Sim TOML (`.toml`), OpenCV-style JSON
//! (`.opencv.json`), or from Qualisys (`.qca.txt`), Vicon (`.xcp`) and
//! EasyMocap (`intri.yml` + `extri.yml`), chosen by the file names (see
//! [`crate::calib_files`]).

use std::path::PathBuf;

use anyhow::bail;

use crate::calib_files::{read_rig_scaled, write_rig};

/// Arguments of `bodycap convert`.
#[derive(Clone, Debug, clap::Args)]
pub struct ConvertArgs {
    /// The calibration to read.
    pub input: PathBuf,
    /// The calibration to write.
    pub output: PathBuf,
    /// Metres per unit of a TOML input's translations (0.001 for an Anipose
    /// calibration in millimetres).
    #[arg(long, default_value_t = 1.0)]
    pub toml_unit_m: f64,
}

/// Runs the command.
pub fn run(args: &ConvertArgs) -> anyhow::Result<()> {
    if !(args.toml_unit_m > 0.0 && args.toml_unit_m.is_finite()) {
        bail!(
            "--toml-unit-m {} is not a positive length",
            args.toml_unit_m
        );
    }
    let rig = read_rig_scaled(&args.input, args.toml_unit_m)?;
    write_rig(&args.output, &rig)?;
    eprintln!(
        "convert: {} cameras from {} to {}",
        rig.cameras.len(),
        args.input.display(),
        args.output.display()
    );
    Ok(())
}
