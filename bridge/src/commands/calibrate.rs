//! `bodycap calibrate`: calibrated cameras from a moving reference bar.
//!
//! Input is either
//!
//! - a capture directory of a bar sequence (the [`crate::recording`] format):
//!   every frame set is detected ([`solver::detect`]) and each view with
//!   exactly two targets is a bar observation; or
//! - a wand CSV as easyWand and Argus read it: a header row, then one row per
//!   frame with columns `pt1_cam1_X, pt1_cam1_Y, …, pt1_camN_Y, pt2_cam1_X, …,
//!   pt2_camN_Y` in pixels, `NaN` (or empty) where a camera did not see an end.
//!   DLTdv, easyWand and Argus measure `y` up from the image's bottom edge
//!   (`--csv-origin bottom-left`, the default: `v = height − y`); with
//!   `--csv-origin top-left` the values are taken as this project's image
//!   coordinates. Image sizes come with `--image-size WxH` (one for all
//!   cameras, or one per camera).
//!
//! Tie points (`--tie-points`) and axis points (`--axes`: origin, a point on
//! `+x`, a point in the `x-y` plane, in that order) come as CSV with columns
//! `cam1_X, cam1_Y, …, camN_Y`, one row per point, in the input's pixel
//! convention.
//!
//! Writes the calibration ([`solver::rig`] JSON) to `--out`, with
//! `--export FILE` also as Anipose/Pose2Sim TOML (`.toml`) or OpenCV-style
//! JSON (`.opencv.json`); prints one progress line per iteration and the
//! report on standard error (`--report FILE` also writes it as JSON).

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use solver::bundle::{BundleConfig, ParameterGroups};
use solver::calibrate::{
    BarObservations, CalibrateConfig, Calibration, ImageSize, WorldFrame, calibrate,
};
use solver::camera::Point2;
use solver::formats::calibration_report::CalibrationReportFile;
use solver::pipeline::BarDetector;
use solver::rig::Rig;
use solver::wand_files;

use crate::recording::Capture;

/// Arguments of `bodycap calibrate`.
#[derive(Clone, Debug, clap::Args)]
pub struct CalibrateArgs {
    /// A capture directory of a bar sequence, or a wand CSV (easyWand, Argus).
    pub input: PathBuf,
    /// The bar's length (distance between its two targets), metres.
    #[arg(long)]
    pub bar_length: f64,
    /// Where to write the calibration (bodycap JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// Parameter groups to hold, comma separated: exterior,
    /// principal-distance, principal-point, radial, k3, decentring, affinity,
    /// interior.
    #[arg(long, value_delimiter = ',')]
    pub fix: Vec<String>,
    /// Parameter groups to adjust besides the default ones (principal
    /// distance, principal point, radial k1 k2), same names as `--fix`.
    #[arg(long, value_delimiter = ',')]
    pub free: Vec<String>,
    /// Known intrinsics: a calibration file (bodycap JSON, Anipose/Pose2Sim
    /// TOML, OpenCV-style JSON, Qualisys, Vicon, EasyMocap) or an easyWand camera profile (`.txt` or
    /// `.csv`: `camera f w h u0 v0 AR k1 k2 t1 t2 k3` per line, principal
    /// point in the `--csv-origin` convention) whose interior orientations
    /// are used and held (free them again with `--free`).
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// Image size per camera for a CSV input, `WxH` (one for all cameras, or
    /// one per camera, comma separated).
    #[arg(long, value_delimiter = ',')]
    pub image_size: Vec<String>,
    /// Pixel origin of CSV coordinates.
    #[arg(long, value_enum, default_value_t = CsvOrigin::BottomLeft)]
    pub csv_origin: CsvOrigin,
    /// Background tie points (CSV `cam1_X, cam1_Y, …`), adjusted with the bar.
    #[arg(long)]
    pub tie_points: Option<PathBuf>,
    /// Three axis points (CSV `cam1_X, cam1_Y, …`: origin, a point on +x, a
    /// point in the x-y plane) that set the world frame (z up); without them
    /// the world frame is the first camera's.
    #[arg(long)]
    pub axes: Option<PathBuf>,
    /// A-priori standard deviation of an image coordinate, pixels.
    #[arg(long, default_value_t = 0.5)]
    pub image_sigma: f64,
    /// Also write the calibration in another format: `.toml` (Anipose,
    /// Pose2Sim), `.opencv.json` (OpenCV-style matrices) or `.dlt.csv` (11
    /// DLT coefficients per camera, DLTdv/easyWand layout, in the
    /// `--csv-origin` convention); repeatable.
    #[arg(long)]
    pub export: Vec<PathBuf>,
    /// Also write the wand and background points the adjustment used (the
    /// rejected ones as NaN) to `PREFIX-wandpts.csv` and
    /// `PREFIX-bkgdpts.csv`, in the `--csv-origin` convention.
    #[arg(long)]
    pub used_points: Option<PathBuf>,
    /// Also write the report as JSON.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// Where CSV pixel coordinates start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CsvOrigin {
    /// `y` up from the bottom edge (DLTdv, easyWand, Argus).
    BottomLeft,
    /// This project's image coordinates (`v` down from the top pixel's centre).
    TopLeft,
}

impl From<CsvOrigin> for wand_files::CsvOrigin {
    fn from(origin: CsvOrigin) -> Self {
        match origin {
            CsvOrigin::BottomLeft => Self::BottomLeft,
            CsvOrigin::TopLeft => Self::TopLeft,
        }
    }
}

/// Runs the command; returns the calibration (for tests).
pub fn run(args: &CalibrateArgs) -> anyhow::Result<Calibration> {
    if !(args.bar_length > 0.0 && args.bar_length.is_finite()) {
        bail!(
            "--bar-length {} is not a positive length in metres",
            args.bar_length
        );
    }
    if !(args.image_sigma > 0.0 && args.image_sigma.is_finite()) {
        bail!(
            "--image-sigma {} is not a positive number of pixels",
            args.image_sigma
        );
    }
    let (observations, world) = read_input(args)?;
    let config = config_for(args, observations.cameras.len(), world)?;
    eprintln!(
        "calibrate: {} frames, {} cameras, {} tie points; bar {} m",
        observations.frames.len(),
        observations.cameras.len(),
        observations.tie_points.len(),
        args.bar_length
    );
    let calibration = calibrate(&observations, &config, &mut |step| {
        eprintln!(
            "calibrate: pass {} iteration {:>2}: cost {:.4e}, RMS {:.4} px, damping {:.1e}{}",
            step.round + 1,
            step.iteration,
            step.cost,
            step.rms_px,
            step.damping,
            if step.accepted { "" } else { " (step refused)" }
        );
    })?;
    let rig = Rig {
        cameras: calibration.cameras.clone(),
    };
    std::fs::write(&args.out, rig.to_json()?)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    for path in &args.export {
        if is_dlt(path) {
            let (text, moved_to) =
                wand_files::calibration_dlt_csv(&calibration, args.csv_origin.into())
                    .map_err(anyhow::Error::msg)?;
            if let Some(centre) = moved_to {
                eprintln!(
                    "calibrate: the DLT coefficients' world frame is the calibration's moved to the wand's mean position ({:.4}, {:.4}, {:.4}) m: a DLT is undefined with the origin on a camera's focal plane (give --axes to choose the frame)",
                    centre.x, centre.y, centre.z
                );
            }
            std::fs::write(path, text)
                .with_context(|| format!("cannot write {}", path.display()))?;
        } else {
            crate::calib_files::write_rig(path, &rig)?;
        }
    }
    if let Some(prefix) = &args.used_points {
        write_used_points(prefix, &observations.cameras, &calibration, args.csv_origin)?;
    }
    eprint!("{}", calibration.report_text(args.bar_length));
    if let Some(path) = &args.report {
        std::fs::write(path, CalibrationReportFile::new(&calibration).to_json()?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    eprintln!("calibrate: wrote {}", args.out.display());
    Ok(calibration)
}

/// The bar observations with the tie and axis points, and the world frame.
fn read_input(args: &CalibrateArgs) -> anyhow::Result<(BarObservations, WorldFrame)> {
    let mut observations = if args.input.is_dir() {
        bar_observations_from_capture(&args.input)?
    } else {
        let sizes = image_sizes(&args.image_size)?;
        read_wand_csv(&args.input, &sizes, args.csv_origin)?
    };
    let origin = args.csv_origin;
    if let Some(path) = &args.tie_points {
        observations
            .tie_points
            .extend(read_points_csv(path, &observations.cameras, origin)?);
    }
    let mut world = WorldFrame::FirstCamera;
    if let Some(path) = &args.axes {
        let axes = read_points_csv(path, &observations.cameras, origin)?;
        if axes.len() != 3 {
            bail!(
                "{}: {} points; the axes need exactly three (origin, +x, plane)",
                path.display(),
                axes.len()
            );
        }
        let first = observations.tie_points.len();
        observations.tie_points.extend(axes);
        world = WorldFrame::ThreePoints {
            origin: first,
            x_axis: first + 1,
            plane: first + 2,
        };
    }
    Ok((observations, world))
}

/// The calibration settings of the arguments.
fn config_for(
    args: &CalibrateArgs,
    camera_count: usize,
    world: WorldFrame,
) -> anyhow::Result<CalibrateConfig> {
    let known_interiors = match &args.intrinsics {
        Some(path) if is_profile(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            let profile = wand_files::read_easywand_profile(&text, args.csv_origin.into())
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            if profile.len() != camera_count {
                bail!(
                    "{} has {} cameras, the input {camera_count}",
                    path.display(),
                    profile.len()
                );
            }
            Some(profile.iter().map(|c| c.interior).collect())
        }
        Some(path) => {
            let rig = crate::calib_files::read_rig(path)?;
            if rig.cameras.len() != camera_count {
                bail!(
                    "{} has {} cameras, the input {camera_count}",
                    path.display(),
                    rig.cameras.len()
                );
            }
            Some(rig.cameras.iter().map(|c| c.interior).collect())
        }
        None => None,
    };
    let free = if known_interiors.is_some() {
        ParameterGroups::EXTERIOR_ONLY
    } else {
        ParameterGroups::default()
    }
    .with_free(args.free.iter().map(String::as_str))?
    .with_fixed(args.fix.iter().map(String::as_str))?;
    Ok(CalibrateConfig {
        bar_length_m: args.bar_length,
        bundle: BundleConfig {
            image_sigma_px: args.image_sigma,
            free,
            ..BundleConfig::default()
        },
        known_interiors,
        world,
        ..CalibrateConfig::default()
    })
}

/// Detects every frame set of a capture; views with exactly two targets are
/// bar observations.
fn bar_observations_from_capture(dir: &Path) -> anyhow::Result<BarObservations> {
    let capture = Capture::open(dir)?;
    for (line, reason) in &capture.skipped {
        eprintln!("calibrate: frames.jsonl line {line} skipped: {reason}");
    }
    let cameras: Vec<ImageSize> = capture
        .header
        .cameras
        .iter()
        .map(|c| ImageSize {
            name: c.name.clone(),
            width_px: c.width_px,
            height_px: c.height_px,
        })
        .collect();
    let mut bar = BarDetector::new(cameras.len());
    let mut frames = Vec::with_capacity(capture.frames.len());
    for index in 0..capture.frames.len() {
        let images = match capture.images(index) {
            Ok(images) => images,
            Err(error) => {
                eprintln!("calibrate: frame set {index} skipped: {error:#}");
                continue;
            }
        };
        frames.push(bar.views(&images));
        if (index + 1) % 50 == 0 || index + 1 == capture.frames.len() {
            eprintln!(
                "calibrate: detected {}/{} frame sets",
                index + 1,
                capture.frames.len()
            );
        }
    }
    for (camera, count) in cameras.iter().zip(&bar.other_counts) {
        if *count > 0 {
            eprintln!(
                "calibrate: {}: {count} views without exactly two targets left out",
                camera.name
            );
        }
    }
    Ok(BarObservations {
        cameras,
        frames,
        tie_points: Vec::new(),
        ends_labelled: false,
    })
}

/// `--image-size` values: `WxH` each.
fn image_sizes(values: &[String]) -> anyhow::Result<Vec<(u32, u32)>> {
    if values.is_empty() {
        bail!("a CSV input needs --image-size WxH (one for all cameras, or one per camera)");
    }
    values
        .iter()
        .map(|value| {
            wand_files::parse_image_size(value)
                .map_err(|error| anyhow::anyhow!("--image-size: {error}"))
        })
        .collect()
}

/// Reads a wand CSV (see [`solver::wand_files`]).
fn read_wand_csv(
    path: &Path,
    sizes: &[(u32, u32)],
    origin: CsvOrigin,
) -> anyhow::Result<BarObservations> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    wand_files::read_wand_csv(&text, sizes, origin.into())
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Reads a point CSV (`cam1_X, cam1_Y, …`), one row per point.
fn read_points_csv(
    path: &Path,
    cameras: &[ImageSize],
    origin: CsvOrigin,
) -> anyhow::Result<Vec<Vec<Option<Point2<f64>>>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    wand_files::read_points_csv(&text, cameras, origin.into())
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Whether `path` names an easyWand camera profile (`.txt`, `.csv`) rather
/// than a calibration file.
fn is_profile(path: &Path) -> bool {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .is_some_and(|e| e == "txt" || e == "csv")
}

/// Whether `path` names a DLT coefficient export (`….dlt.csv`).
fn is_dlt(path: &Path) -> bool {
    path.file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .is_some_and(|n| n.ends_with(".dlt.csv"))
}

/// Writes the observations the calibration used as `PREFIX-wandpts.csv` and
/// `PREFIX-bkgdpts.csv`.
fn write_used_points(
    prefix: &Path,
    cameras: &[ImageSize],
    calibration: &Calibration,
    origin: CsvOrigin,
) -> anyhow::Result<()> {
    let name = |suffix: &str| {
        let mut file = prefix.as_os_str().to_owned();
        file.push(suffix);
        PathBuf::from(file)
    };
    let wand = name("-wandpts.csv");
    std::fs::write(
        &wand,
        wand_files::write_wand_csv(cameras, &calibration.used.frames, origin.into()),
    )
    .with_context(|| format!("cannot write {}", wand.display()))?;
    let background = name("-bkgdpts.csv");
    std::fs::write(
        &background,
        wand_files::write_points_csv(cameras, &calibration.used.tie_points, origin.into()),
    )
    .with_context(|| format!("cannot write {}", background.display()))?;
    eprintln!(
        "calibrate: wrote the points used to {} and {}",
        wand.display(),
        background.display()
    );
    Ok(())
}
