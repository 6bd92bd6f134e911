//! `bodycap detect`: targets in 8-bit grey images, as JSON or as OpenPTV
//! `_targets` files.
//!
//! ## JSON output, version 1
//!
//! ```json
//! { "format": "bodycap-targets", "version": 1,
//!   "images": [ { "image": "img/cam1.10001", "width_px": 1280, "height_px": 1024,
//!                 "mode": "openptv",
//!                 "targets": [ { "x_px": 1024.2973, "y_px": 1.4775, "pixel_count": 15,
//!                                "extent_x_px": 8, "extent_y_px": 2, "sum_grey": 246,
//!                                "field": "frame" } ] } ] }
//! ```
//!
//! `x_px`, `y_px` are image coordinates with `(0, 0)` at the centre of the
//! top-left pixel (OpenPTV's are ½ larger); `field` is `frame`, `even` or `odd`.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::Serialize;
use solver::detect::{
    DetectConfig, Field, OPENPTV_HIGHPASS_HALF_WIDTH_PX, OpenPtvTargetParams, Target, detect,
    detect_openptv, openptv_highpass, write_openptv_targets,
};

use crate::image_io::read_gray8;

/// Which detector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// The default: background-subtracted regions, windowed sub-pixel centroid.
    Default,
    /// OpenPTV's high-pass and target recognition, bit for bit (needs
    /// `--targ-rec`).
    Openptv,
}

/// Output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// One JSON document for all images (see the command's documentation).
    Json,
    /// OpenPTV `_targets` text files, one per image (`IMAGE_targets`).
    Openptv,
}

/// Arguments of `bodycap detect`.
#[derive(Clone, Debug, clap::Args)]
pub struct DetectArgs {
    /// Images (8-bit grey TIFF, PNG or PGM; OpenPTV's `camN.NNNNN` names work).
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Detector.
    #[arg(long, value_enum, default_value = "default")]
    pub mode: Mode,
    /// OpenPTV `targ_rec.par` (for `--mode openptv`).
    #[arg(long)]
    pub targ_rec: Option<PathBuf>,
    /// Number of cameras in `targ_rec.par`.
    #[arg(long, default_value_t = 4)]
    pub cameras: usize,
    /// 0-based camera whose threshold applies; default: the `N` of `camN` in
    /// the image name, minus one.
    #[arg(long)]
    pub camera: Option<usize>,
    /// Grey threshold of the default detector.
    #[arg(long)]
    pub threshold: Option<u8>,
    /// Treat even and odd lines as separate fields (interlaced video).
    #[arg(long)]
    pub interlaced: bool,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    pub format: Format,
    /// Where to write: a file for JSON (default: standard output), a directory
    /// for `_targets` files (default: beside each image).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Serialize)]
struct JsonOutput<'a> {
    format: &'static str,
    version: u32,
    images: Vec<JsonImage<'a>>,
}

#[derive(Serialize)]
struct JsonImage<'a> {
    image: &'a Path,
    width_px: u32,
    height_px: u32,
    mode: &'static str,
    targets: Vec<JsonTarget>,
}

#[derive(Serialize)]
struct JsonTarget {
    x_px: f64,
    y_px: f64,
    pixel_count: u32,
    extent_x_px: u32,
    extent_y_px: u32,
    sum_grey: u32,
    field: &'static str,
}

impl From<&Target> for JsonTarget {
    fn from(target: &Target) -> Self {
        Self {
            x_px: target.position_px.x,
            y_px: target.position_px.y,
            pixel_count: target.pixel_count,
            extent_x_px: target.extent_x_px,
            extent_y_px: target.extent_y_px,
            sum_grey: target.sum_grey,
            field: match target.field {
                Field::Frame => "frame",
                Field::Even => "even",
                Field::Odd => "odd",
            },
        }
    }
}

/// The camera index OpenPTV's naming implies: `cam3.10001` → 2.
fn camera_from_name(path: &Path) -> Option<usize> {
    let name = path.file_name()?.to_str()?;
    let digits: String = name
        .strip_prefix("cam")?
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    digits.parse::<usize>().ok()?.checked_sub(1)
}

/// Runs the command; progress and the summary go to standard error.
pub fn run(args: &DetectArgs) -> anyhow::Result<()> {
    let targ_rec = match (&args.mode, &args.targ_rec) {
        (Mode::Openptv, Some(path)) => Some(
            std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?,
        ),
        (Mode::Openptv, None) => anyhow::bail!("--mode openptv needs --targ-rec PATH/targ_rec.par"),
        (Mode::Default, _) => None,
    };
    let mut config = DetectConfig {
        interlaced: args.interlaced,
        ..DetectConfig::default()
    };
    if let Some(threshold) = args.threshold {
        config.threshold_grey = threshold;
    }
    let mut images = Vec::with_capacity(args.images.len());
    for (index, path) in args.images.iter().enumerate() {
        let image = read_gray8(path)?;
        let targets = match &targ_rec {
            Some(text) => {
                let camera = args
                    .camera
                    .or_else(|| camera_from_name(path))
                    .with_context(|| {
                        format!(
                            "{}: name the camera with --camera N (0-based)",
                            path.display()
                        )
                    })?;
                let params = OpenPtvTargetParams::from_targ_rec_par(text, args.cameras, camera)?;
                detect_openptv(
                    &openptv_highpass(&image, OPENPTV_HIGHPASS_HALF_WIDTH_PX),
                    &params,
                )
            }
            None => detect(&image, &config),
        };
        eprintln!(
            "[{}/{}] {}: {} targets ({}×{})",
            index + 1,
            args.images.len(),
            path.display(),
            targets.len(),
            image.width(),
            image.height()
        );
        images.push((path, image.width(), image.height(), targets));
    }
    match args.format {
        Format::Openptv => {
            for (path, _, _, targets) in &images {
                let file_name = format!(
                    "{}_targets",
                    path.file_name()
                        .map(|n| n.to_string_lossy())
                        .unwrap_or_default()
                );
                let out = match &args.out {
                    Some(dir) => dir.join(&file_name),
                    None => path.with_file_name(&file_name),
                };
                std::fs::write(&out, write_openptv_targets(targets))
                    .with_context(|| format!("cannot write {}", out.display()))?;
            }
        }
        Format::Json => {
            let mode = match args.mode {
                Mode::Default => "default",
                Mode::Openptv => "openptv",
            };
            let output = JsonOutput {
                format: "bodycap-targets",
                version: 1,
                images: images
                    .iter()
                    .map(|(path, width_px, height_px, targets)| JsonImage {
                        image: path,
                        width_px: *width_px,
                        height_px: *height_px,
                        mode,
                        targets: targets.iter().map(JsonTarget::from).collect(),
                    })
                    .collect(),
            };
            let text = serde_json::to_string_pretty(&output)?;
            match &args.out {
                Some(path) => std::fs::write(path, text)
                    .with_context(|| format!("cannot write {}", path.display()))?,
                None => write_stdout(&text)?,
            }
        }
    }
    let total: usize = images.iter().map(|(.., targets)| targets.len()).sum();
    eprintln!("{} images, {total} targets", images.len());
    Ok(())
}

/// Writes `text` and a newline to standard output; a reader that has gone
/// (`bodycap detect … | head -c0`) ends the output quietly, as in any Unix
/// tool, instead of a panic.
fn write_stdout(text: &str) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        Err(error) if error.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other.context("cannot write to standard output"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_index_comes_from_openptv_names() {
        assert_eq!(camera_from_name(Path::new("img/cam3.10001")), Some(2));
        assert_eq!(camera_from_name(Path::new("cam12.png")), Some(11));
        assert_eq!(camera_from_name(Path::new("left.png")), None);
        assert_eq!(camera_from_name(Path::new("cam0.png")), None);
    }
}
