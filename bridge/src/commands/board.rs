//! `bodycap calibrate-board`: a camera's intrinsics from photos of a
//! checkerboard ([`solver::board`]): the inner corners found in each
//! photo, then Zhang's closed form refined on every corner.
//!
//! ```sh
//! bodycap calibrate-board int_cam01_img/*.jpg --corners 4x7 --square-mm 60 \
//!     --name cam01 --out cam01.json --report cam01-report.json
//! ```
//!
//! `--out` is a calibration file of one camera in the format its name
//! implies ([`crate::calib_files`]), usable as `bodycap calibrate
//! --intrinsics`; its pose is the first view's (the board's frame).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context as _, bail};
use serde::Serialize;
use solver::board::{BoardCalibration, BoardConfig, calibrate_intrinsics, detect_board};
use solver::camera::Point2;
use solver::rig::Rig;

use crate::calib_files::write_rig;
use crate::image_io::read_luma8;

/// Arguments of `bodycap calibrate-board`.
#[derive(Clone, Debug, clap::Args)]
pub struct BoardArgs {
    /// Photos of the board, all from the one camera (JPEG, PNG, TIFF, PGM).
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Inner corners of the board, `COLUMNSxROWS` (Pose2Sim's and OpenCV's
    /// `4x7` for a board of 5 × 8 squares).
    #[arg(long, value_parser = parse_corners)]
    pub corners: (usize, usize),
    /// The side of a square, millimetres.
    #[arg(long)]
    pub square_mm: f64,
    /// Interior parameters to hold (at zero, or the affinity at square
    /// pixels), comma separated: of `c, u0, v0, k1, k2, k3, p1, p2, b1, b2`
    /// the refinement adjusts `c, u0, v0, k1, k2, b1` unless told.
    #[arg(long, value_delimiter = ',')]
    pub fix: Vec<String>,
    /// Interior parameters to adjust besides the default ones (`p1,p2` for
    /// the decentring distortion, `k3`, `b2`).
    #[arg(long, value_delimiter = ',')]
    pub free: Vec<String>,
    /// The camera's name in the calibration file.
    #[arg(long, default_value = "camera")]
    pub name: String,
    /// Where to write the camera (`.json`, `.toml`, `.opencv.json`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where to write the report: per photo whether the board was found,
    /// its corners and its RMS reprojection error; the intrinsics with
    /// their standard deviations.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

fn parse_corners(text: &str) -> Result<(usize, usize), String> {
    let (c, r) = text
        .split_once(['x', 'X', '×'])
        .ok_or_else(|| format!("{text:?}: expected COLUMNSxROWS, e.g. 4x7"))?;
    let number = |s: &str| {
        s.trim()
            .parse::<usize>()
            .map_err(|_| format!("{text:?}: {s:?} is not a count of corners"))
    };
    Ok((number(c)?, number(r)?))
}

/// One photo in the report.
#[derive(Serialize)]
struct PhotoReport {
    image: String,
    found: bool,
    detect_ms: f64,
    corners_px: Vec<[f64; 2]>,
    rms_px: Option<f64>,
}

/// The report file.
#[derive(Serialize)]
struct Report {
    format: &'static str,
    version: u32,
    corners: [usize; 2],
    square_m: f64,
    image_size_px: [u32; 2],
    photos: Vec<PhotoReport>,
    rms_px: f64,
    camera_matrix: [[f64; 3]; 3],
    dist_coeffs: [f64; 5],
    interior_sigmas: Vec<(String, f64)>,
    termination: String,
    iterations: usize,
}

/// The photos' size in pixels, a report per photo, and the corners of
/// each photo where the board was found.
type Detected = ((u32, u32), Vec<PhotoReport>, Vec<Vec<Point2<f64>>>);

/// The board found in each photo: the photos' size, the report of each,
/// and the corners of those where it was found.
fn detect_photos(images: &[PathBuf], config: &BoardConfig) -> anyhow::Result<Detected> {
    let mut size: Option<(u32, u32)> = None;
    let (mut photos, mut views) = (Vec::new(), Vec::new());
    for path in images {
        let image = read_luma8(path)?;
        let this = (image.width(), image.height());
        match size {
            None => size = Some(this),
            Some(first) if first != this => bail!(
                "{}: {} × {} pixels, where the first photo is {} × {}: one camera's photos only",
                path.display(),
                this.0,
                this.1,
                first.0,
                first.1
            ),
            Some(_) => {}
        }
        let started = Instant::now();
        let corners = detect_board(&image, config);
        let detect_ms = started.elapsed().as_secs_f64() * 1e3;
        eprintln!(
            "calibrate-board: {}: {} in {detect_ms:.0} ms",
            path.display(),
            if corners.is_some() {
                "board found"
            } else {
                "no complete board"
            }
        );
        photos.push(PhotoReport {
            image: path.display().to_string(),
            found: corners.is_some(),
            detect_ms,
            corners_px: corners
                .iter()
                .flatten()
                .map(|p: &Point2<f64>| [p.x, p.y])
                .collect(),
            rms_px: None,
        });
        views.extend(corners);
    }
    Ok((size.context("no photo given")?, photos, views))
}

/// Runs the command: the calibration, with what was written reported on
/// standard error.
///
/// # Errors
/// A photo that cannot be read, photos of different sizes, a board found in
/// fewer than two photos, or a calibration that cannot be made; each named.
pub fn run(args: &BoardArgs) -> anyhow::Result<BoardCalibration> {
    let (columns, rows) = args.corners;
    let mut config = BoardConfig::new(columns, rows, args.square_mm / 1000.0);
    for name in &args.fix {
        if !solver::camera::INTERIOR_PARAMETERS.contains(&name.as_str()) {
            bail!(
                "--fix {name}: not an interior parameter (one of {})",
                solver::camera::INTERIOR_PARAMETERS.join(", ")
            );
        }
    }
    config.free.retain(|n| !args.fix.contains(n));
    for name in &args.free {
        if !config.free.contains(name) {
            config.free.push(name.clone());
        }
    }
    let (size, mut photos, views) = detect_photos(&args.images, &config)?;
    let calibration = calibrate_intrinsics(&views, size, &args.name, &config)
        .with_context(|| format!("{} photos with the board found", views.len()))?;
    let mut rms = calibration.view_rms_px.iter();
    for photo in photos.iter_mut().filter(|p| p.found) {
        photo.rms_px = rms.next().copied();
    }
    let interior = &calibration.camera.interior;
    let cv = solver::rig_formats::OpenCvCamera::from_camera(&calibration.camera);
    eprintln!(
        "calibrate-board: {} of {} photos; fx {:.1} fy {:.1} px, principal point ({:.1}, {:.1}) px, k1 {:.4} k2 {:.4}; reprojection {:.3} px RMS ({:?} after {} iterations)",
        views.len(),
        args.images.len(),
        cv.camera_matrix[0][0],
        cv.camera_matrix[1][1],
        interior.principal_point_px.x,
        interior.principal_point_px.y,
        interior.distortion.k1,
        interior.distortion.k2,
        calibration.rms_px,
        calibration.termination,
        calibration.iterations
    );
    for (name, sigma) in &calibration.interior_sigmas {
        eprintln!("calibrate-board:   σ({name}) = {sigma:.3e}");
    }
    if let Some(out) = &args.out {
        write_rig(
            out,
            &Rig {
                cameras: vec![calibration.camera.clone()],
            },
        )?;
        eprintln!("calibrate-board: wrote {}", out.display());
    }
    if let Some(path) = &args.report {
        let report = Report {
            format: "bodycap-board-report",
            version: 1,
            corners: [columns, rows],
            square_m: config.square_m,
            image_size_px: [size.0, size.1],
            photos,
            rms_px: calibration.rms_px,
            camera_matrix: cv.camera_matrix,
            dist_coeffs: cv.dist_coeffs,
            interior_sigmas: calibration.interior_sigmas.clone(),
            termination: format!("{:?}", calibration.termination),
            iterations: calibration.iterations,
        };
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("calibrate-board: wrote {}", path.display());
    }
    Ok(calibration)
}
