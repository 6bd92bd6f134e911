//! `bodycap import`: an image-folder sequence made elsewhere turned into a
//! capture directory ([`crate::recording`]), which `bodycap serve --replay`,
//! `bodycap reconstruct` and `bodycap calibrate` read.
//!
//! Two layouts are understood (8-bit grey PNG, TIFF or PGM; the content, not
//! the extension, says which):
//!
//! - OpenPTV's: `camN.FRAME` files side by side (`cam1.10001`, `cam2.10001`,
//!   …), camera `N` from 1, frames by their number;
//! - a folder per camera, `cam1/`, `cam2/`, … (or any names, in sorted order),
//!   each holding one image per frame in name order.
//!
//! A frame that some camera lacks is left out and counted; images of one
//! camera must share a size.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};

use crate::image_io::read_gray8;
use crate::recording::{CaptureCamera, CaptureWriter, read_camera_image};

/// Arguments of `bodycap import`.
#[derive(Clone, Debug, clap::Args)]
pub struct ImportArgs {
    /// The image folder (OpenPTV `camN.FRAME` files, or one folder per camera).
    pub images: PathBuf,
    /// The capture directory to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame rate of the sequence, frames per second.
    #[arg(long, default_value_t = 25.0)]
    pub fps: f64,
}

/// What the command did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ImportSummary {
    /// Cameras found.
    pub cameras: usize,
    /// Frame sets written.
    pub frame_sets: usize,
    /// Frame numbers left out because a camera lacks them.
    pub incomplete: Vec<u64>,
}

/// Per camera (in order), per frame number, its image file.
type Layout = Vec<BTreeMap<u64, PathBuf>>;

/// OpenPTV's `camN.FRAME` names in `dir`, if any.
fn openptv_layout(dir: &Path) -> anyhow::Result<Option<Layout>> {
    let mut cameras: BTreeMap<usize, BTreeMap<u64, PathBuf>> = BTreeMap::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let path = entry?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let Some((camera, frame)) = name
            .strip_prefix("cam")
            .and_then(|rest| rest.split_once('.'))
        else {
            continue;
        };
        if let (Ok(camera), Ok(frame)) = (camera.parse::<usize>(), frame.parse::<u64>())
            && path.is_file()
        {
            cameras.entry(camera).or_default().insert(frame, path);
        }
    }
    Ok((!cameras.is_empty()).then(|| cameras.into_values().collect()))
}

/// One folder per camera, images in name order.
fn folder_layout(dir: &Path) -> anyhow::Result<Layout> {
    let mut folders: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    folders.sort();
    let mut layout = Vec::with_capacity(folders.len());
    for folder in folders {
        let mut files: Vec<PathBuf> = std::fs::read_dir(&folder)
            .with_context(|| format!("cannot read {}", folder.display()))?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        if !files.is_empty() {
            layout.push((0..).zip(files).collect());
        }
    }
    Ok(layout)
}

/// Runs the command; progress goes to standard error.
pub fn run(args: &ImportArgs) -> anyhow::Result<ImportSummary> {
    if !(args.fps > 0.0 && args.fps.is_finite()) {
        bail!("--fps {} is not a frame rate", args.fps);
    }
    let layout = match openptv_layout(&args.images)? {
        Some(layout) => layout,
        None => folder_layout(&args.images)?,
    };
    if layout.is_empty() {
        bail!(
            "{}: no images found (expected OpenPTV camN.FRAME files or one folder per camera)",
            args.images.display()
        );
    }
    // Frames every camera has.
    let mut all_frames: Vec<u64> = layout.iter().flat_map(|c| c.keys().copied()).collect();
    all_frames.sort_unstable();
    all_frames.dedup();
    let (complete, incomplete): (Vec<u64>, Vec<u64>) = all_frames
        .into_iter()
        .partition(|f| layout.iter().all(|c| c.contains_key(f)));
    if complete.is_empty() {
        bail!("{}: no frame that every camera has", args.images.display());
    }
    // The cameras' sizes from their first image.
    let mut cameras = Vec::with_capacity(layout.len());
    for (index, files) in layout.iter().enumerate() {
        let first = &files[&complete[0]];
        let image = read_gray8(first)?;
        cameras.push(CaptureCamera {
            name: format!("cam{}", index + 1),
            width_px: image.width(),
            height_px: image.height(),
        });
    }
    let mut writer = CaptureWriter::create(&args.out, args.fps, cameras.clone())?;
    for (sequence, frame) in complete.iter().enumerate() {
        let mut images = Vec::with_capacity(layout.len());
        for (files, camera) in layout.iter().zip(&cameras) {
            images.push(read_camera_image(camera, &files[frame])?);
        }
        let time_us = (sequence as f64 * 1e6 / args.fps).round() as u64;
        writer.append(sequence as u64, time_us, &images)?;
        if (sequence + 1) % 100 == 0 || sequence + 1 == complete.len() {
            eprintln!("import: {}/{} frame sets", sequence + 1, complete.len());
        }
    }
    writer.finish()?;
    if !incomplete.is_empty() {
        eprintln!(
            "import: {} frames left out because a camera lacks them: {incomplete:?}",
            incomplete.len()
        );
    }
    eprintln!(
        "import: {} cameras, {} frame sets into {}",
        layout.len(),
        complete.len(),
        args.out.display()
    );
    Ok(ImportSummary {
        cameras: layout.len(),
        frame_sets: complete.len(),
        incomplete,
    })
}
