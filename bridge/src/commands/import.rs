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
//!
//! Or video files, one per camera (`bodycap import cam01.mp4 cam02.mp4 …
//! --out CAPTURE`), decoded by Debian's `ffmpeg` ([`crate::video`]): each
//! file's own frame rate (they must agree; `--fps` overrides them all),
//! frames aligned by the files' start times (a camera that started earlier
//! drops its first frames), the capture as long as the shortest; what was
//! dropped is reported.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};

use crate::image_io::read_gray8;
use crate::recording::{CaptureCamera, CaptureWriter, read_camera_image};
use crate::video::{GrayFrames, VideoInfo, probe};

/// Arguments of `bodycap import`.
#[derive(Clone, Debug, clap::Args)]
pub struct ImportArgs {
    /// The image folder (OpenPTV `camN.FRAME` files, or one folder per
    /// camera), or one video file per camera.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// The capture directory to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame rate, frames per second: an image sequence's (25 unless
    /// given); for videos, overrides the files' own.
    #[arg(long)]
    pub fps: Option<f64>,
}

/// Extensions of the video files [`run`] decodes.
const VIDEO_EXTENSIONS: [&str; 7] = ["mp4", "m4v", "mov", "mkv", "webm", "avi", "mts"];

fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.iter().any(|v| e.eq_ignore_ascii_case(v)))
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
    if let Some(fps) = args.fps
        && !(fps > 0.0 && fps.is_finite())
    {
        bail!("--fps {fps} is not a frame rate");
    }
    if args.images.iter().any(|p| is_video(p)) {
        return import_videos(args);
    }
    let [folder] = args.images.as_slice() else {
        bail!(
            "{} inputs: give one image folder, or one video file per camera ({})",
            args.images.len(),
            VIDEO_EXTENSIONS.join(", ")
        );
    };
    let fps = args.fps.unwrap_or(25.0);
    let layout = match openptv_layout(folder)? {
        Some(layout) => layout,
        None => folder_layout(folder)?,
    };
    if layout.is_empty() {
        bail!(
            "{}: no images found (expected OpenPTV camN.FRAME files or one folder per camera)",
            folder.display()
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
        bail!("{}: no frame that every camera has", folder.display());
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
    let mut writer = CaptureWriter::create(&args.out, fps, cameras.clone())?;
    for (sequence, frame) in complete.iter().enumerate() {
        let mut images = Vec::with_capacity(layout.len());
        for (files, camera) in layout.iter().zip(&cameras) {
            images.push(read_camera_image(camera, &files[frame])?);
        }
        let time_us = (sequence as f64 * 1e6 / fps).round() as u64;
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

/// The video import (see the module documentation).
fn import_videos(args: &ImportArgs) -> anyhow::Result<ImportSummary> {
    if let Some(other) = args.images.iter().find(|p| !is_video(p)) {
        bail!(
            "{}: not a video file ({}); videos and image folders do not mix",
            other.display(),
            VIDEO_EXTENSIONS.join(", ")
        );
    }
    let videos = args
        .images
        .iter()
        .map(|p| probe(p))
        .collect::<anyhow::Result<Vec<VideoInfo>>>()?;
    let fps = args.fps.map_or_else(|| common_rate(&videos), Ok)?;
    // Aligned on the latest start: earlier cameras drop their first frames.
    let start_s = videos
        .iter()
        .map(|v| v.start_s)
        .fold(f64::NEG_INFINITY, f64::max);
    let skips: Vec<u64> = videos
        .iter()
        // A few frames: non-negative and small.
        .map(|v| {
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let skip = ((start_s - v.start_s) * fps).round().max(0.0) as u64;
            skip
        })
        .collect();
    for (video, skip) in videos.iter().zip(&skips) {
        eprintln!(
            "import: {}: {} × {} px, {:.3} fps, {} frames, {}, starts at {:.3} s{}",
            video.path.display(),
            video.width_px,
            video.height_px,
            video.frame_rate_hz,
            video.frames,
            video.codec,
            video.start_s,
            if *skip > 0 {
                format!(" ({skip} frames dropped to align)")
            } else {
                String::new()
            }
        );
    }
    let lengths: Vec<u64> = videos
        .iter()
        .zip(&skips)
        .map(|(v, s)| v.frames.saturating_sub(*s))
        .collect();
    if lengths.iter().any(|&l| l != lengths[0]) {
        eprintln!(
            "import: the videos differ in length after alignment ({lengths:?} frames): the capture is as long as the shortest"
        );
    }
    let cameras: Vec<CaptureCamera> = videos
        .iter()
        .enumerate()
        .map(|(k, v)| CaptureCamera {
            name: v.path.file_stem().map_or_else(
                || format!("cam{}", k + 1),
                |s| s.to_string_lossy().into_owned(),
            ),
            width_px: v.width_px,
            height_px: v.height_px,
        })
        .collect();
    write_videos(args, &videos, &skips, cameras, fps)
}

/// The videos' one frame rate, or an error naming two that differ.
fn common_rate(videos: &[VideoInfo]) -> anyhow::Result<f64> {
    let first = &videos[0];
    if let Some(other) = videos
        .iter()
        .find(|v| (v.frame_rate_hz / first.frame_rate_hz - 1.0).abs() > 1e-3)
    {
        bail!(
            "the videos' frame rates differ: {} at {:.3} fps, {} at {:.3} fps (give --fps to use one rate for all)",
            first.path.display(),
            first.frame_rate_hz,
            other.path.display(),
            other.frame_rate_hz
        );
    }
    Ok(first.frame_rate_hz)
}

/// The videos decoded into the capture, each after dropping `skips` of
/// its first frames, until one ends.
fn write_videos(
    args: &ImportArgs,
    videos: &[VideoInfo],
    skips: &[u64],
    cameras: Vec<CaptureCamera>,
    fps: f64,
) -> anyhow::Result<ImportSummary> {
    let mut streams = videos
        .iter()
        .map(GrayFrames::open)
        .collect::<anyhow::Result<Vec<_>>>()?;
    for (stream, &skip) in streams.iter_mut().zip(skips) {
        for _ in 0..skip {
            stream.next_frame()?;
        }
    }
    let mut writer = CaptureWriter::create(&args.out, fps, cameras)?;
    let mut sequence = 0_u64;
    'frames: loop {
        let mut images = Vec::with_capacity(streams.len());
        for stream in &mut streams {
            match stream.next_frame()? {
                Some(image) => images.push(image),
                None => break 'frames,
            }
        }
        // Microseconds of a frame index: exact below 2⁵³.
        #[allow(
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss,
            clippy::cast_precision_loss
        )]
        let time_us = (sequence as f64 * 1e6 / fps).round() as u64;
        writer.append(sequence, time_us, &images)?;
        sequence += 1;
        if sequence.is_multiple_of(100) {
            eprintln!("import: {sequence} frame sets");
        }
    }
    writer.finish()?;
    if sequence == 0 {
        bail!("the videos hold no frame that all of them have");
    }
    let frame_sets = usize::try_from(sequence)?;
    eprintln!(
        "import: {} cameras, {frame_sets} frame sets at {fps:.3} fps into {}",
        videos.len(),
        args.out.display()
    );
    Ok(ImportSummary {
        cameras: videos.len(),
        frame_sets,
        incomplete: Vec::new(),
    })
}
