//! Capture directories written and read: the format is
//! [`solver::formats::capture`] (`capture.json`, `frames.jsonl` and one
//! folder of PNGs per camera); this module does the files.
//!
//! `capture.json` is written first, each frame set's images before its line,
//! so a capture cut short (a crash, a full disk) keeps every frame set whose
//! line is complete; a torn last line is skipped and reported.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use solver::GrayImage;

use crate::image_io::{read_gray8, write_png};

pub use solver::formats::capture::{CaptureCamera, CaptureHeader, FORMAT, FrameRecord, VERSION};

/// Reads an 8-bit grey image of `camera`, which must have its size.
///
/// # Errors
/// An image that cannot be read, or of another size.
pub fn read_camera_image(camera: &CaptureCamera, path: &Path) -> anyhow::Result<GrayImage> {
    let image = read_gray8(path)?;
    if (image.width(), image.height()) != (camera.width_px, camera.height_px) {
        bail!(
            "{}: {}×{} px, but camera {} is {}×{}",
            path.display(),
            image.width(),
            image.height(),
            camera.name,
            camera.width_px,
            camera.height_px
        );
    }
    Ok(image)
}

/// Writes a capture directory.
pub struct CaptureWriter {
    dir: PathBuf,
    cameras: Vec<CaptureCamera>,
    index: std::fs::File,
    /// Files written since the last batch went to the syncer.
    unsynced: Vec<PathBuf>,
    /// The thread that puts written batches on the disk.
    syncer: Option<Syncer>,
}

/// Frame sets a writer appends between syncs to the disk. Syncing keeps
/// the recording's dirty pages few: left to the kernel, gigabytes of them
/// build up and their writeback stalls every thread that allocates (the
/// stream's latency p99 went from 56 ms to 0.9 s in a ten-minute soak). The
/// wait falls on a thread of its own, so the writer goes on encoding while a
/// batch goes to the disk, and the sets queued for it (2.7 MB each at
/// 3 × 1280 × 720) do not pile up during every sync.
const SYNC_EVERY_SETS: usize = 15;

/// A thread that syncs batches of written files, and the index, to the disk:
/// one batch in progress and at most one waiting, so the writer is never
/// more than two batches (a second of video) ahead of the disk.
struct Syncer {
    batches: std::sync::mpsc::SyncSender<Vec<PathBuf>>,
    thread: std::thread::JoinHandle<anyhow::Result<()>>,
}

impl Syncer {
    fn start(index: std::fs::File, index_path: PathBuf) -> anyhow::Result<Self> {
        let (batches, received) = std::sync::mpsc::sync_channel::<Vec<PathBuf>>(1);
        let thread = std::thread::Builder::new()
            .name("capture-sync".into())
            .spawn(move || {
                while let Ok(batch) = received.recv() {
                    for path in batch {
                        std::fs::File::open(&path)
                            .and_then(|file| file.sync_data())
                            .with_context(|| {
                                format!("cannot write {} to the disk", path.display())
                            })?;
                    }
                    index.sync_data().with_context(|| {
                        format!("cannot write {} to the disk", index_path.display())
                    })?;
                }
                Ok(())
            })
            .context("cannot start the recording's disk sync")?;
        Ok(Self { batches, thread })
    }

    /// Waits for every batch sent to be on the disk.
    fn finish(self) -> anyhow::Result<()> {
        drop(self.batches);
        self.thread
            .join()
            .map_err(|_| anyhow::anyhow!("the recording's disk sync stopped unexpectedly"))?
    }
}

impl CaptureWriter {
    /// Creates `dir` (which must not hold a capture yet) and its header.
    pub fn create(
        dir: &Path,
        frame_rate_hz: f64,
        cameras: Vec<CaptureCamera>,
    ) -> anyhow::Result<Self> {
        if dir.join("capture.json").exists() {
            bail!(
                "{} already holds a capture; choose another directory",
                dir.display()
            );
        }
        for index in 1..=cameras.len() {
            let folder = dir.join(format!("cam{index}"));
            std::fs::create_dir_all(&folder)
                .with_context(|| format!("cannot create {}", folder.display()))?;
        }
        let header = CaptureHeader::new(frame_rate_hz, cameras);
        std::fs::write(
            dir.join("capture.json"),
            serde_json::to_string_pretty(&header)?,
        )
        .with_context(|| format!("cannot write {}", dir.join("capture.json").display()))?;
        let index_path = dir.join("frames.jsonl");
        let index = std::fs::File::create(&index_path)
            .with_context(|| format!("cannot create {}", index_path.display()))?;
        let syncer = Syncer::start(
            index
                .try_clone()
                .with_context(|| format!("cannot open {} twice", index_path.display()))?,
            index_path,
        )?;
        Ok(Self {
            dir: dir.to_owned(),
            cameras: header.cameras,
            index,
            unsynced: Vec::new(),
            syncer: Some(syncer),
        })
    }

    /// Appends one frame set (one image per camera, in camera order); every
    /// [`SYNC_EVERY_SETS`] sets, hands them to the syncer (waiting only while
    /// it still has a batch queued).
    pub fn append(
        &mut self,
        sequence: u64,
        capture_time_us: u64,
        images: &[GrayImage],
    ) -> anyhow::Result<()> {
        if images.len() != self.cameras.len() {
            bail!(
                "frame set {sequence}: {} images for {} cameras",
                images.len(),
                self.cameras.len()
            );
        }
        let mut names = Vec::with_capacity(images.len());
        for (index, image) in images.iter().enumerate() {
            let name = format!("cam{}/{sequence:06}.png", index + 1);
            let path = self.dir.join(&name);
            write_png(image, &path)?;
            self.unsynced.push(path);
            names.push(name);
        }
        let record = FrameRecord {
            sequence,
            capture_time_us,
            images: names,
        };
        writeln!(self.index, "{}", serde_json::to_string(&record)?)
            .and_then(|()| self.index.flush())
            .with_context(|| {
                format!(
                    "cannot append to {}",
                    self.dir.join("frames.jsonl").display()
                )
            })?;
        if self.unsynced.len() >= SYNC_EVERY_SETS * self.cameras.len() {
            self.send_batch()?;
        }
        Ok(())
    }

    /// Hands the files written since the last batch to the syncer (waiting
    /// while it still has one queued); its error, if it stopped on one.
    fn send_batch(&mut self) -> anyhow::Result<()> {
        let batch = std::mem::take(&mut self.unsynced);
        let Some(syncer) = &self.syncer else {
            return Ok(());
        };
        if syncer.batches.send(batch).is_err() {
            // The syncer ended on an error: that error.
            if let Some(syncer) = self.syncer.take() {
                syncer.finish()?;
            }
            bail!("the recording's disk sync stopped");
        }
        Ok(())
    }

    /// Puts everything written on the disk and ends the syncer.
    ///
    /// # Errors
    /// A file that could not be written to the disk.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.send_batch()?;
        self.syncer.take().map_or(Ok(()), Syncer::finish)
    }
}

impl Drop for CaptureWriter {
    /// A writer dropped without [`Self::finish`] still syncs what it wrote
    /// (errors are then only logged).
    fn drop(&mut self) {
        if self.syncer.is_some() {
            let result = self
                .send_batch()
                .and_then(|()| self.syncer.take().map_or(Ok(()), Syncer::finish));
            if let Err(error) = result {
                tracing::warn!("{}: {error:#}", self.dir.display());
            }
        }
    }
}

/// A capture directory opened for reading.
#[derive(Debug)]
pub struct Capture {
    /// The directory.
    pub dir: PathBuf,
    /// `capture.json`.
    pub header: CaptureHeader,
    /// Every complete line of `frames.jsonl`.
    pub frames: Vec<FrameRecord>,
    /// Lines that could not be read (a torn last line after a crash), with
    /// the reason.
    pub skipped: Vec<(usize, String)>,
    /// The directory with its links resolved: every image must lie in it.
    resolved_dir: PathBuf,
}

impl Capture {
    /// Opens `dir`.
    pub fn open(dir: &Path) -> anyhow::Result<Self> {
        let header_path = dir.join("capture.json");
        let text = std::fs::read_to_string(&header_path).with_context(|| {
            format!(
                "{} is not a capture: cannot read capture.json",
                dir.display()
            )
        })?;
        let header = CaptureHeader::parse(&text)
            .with_context(|| format!("{}: cannot open the capture", header_path.display()))?;
        let index_path = dir.join("frames.jsonl");
        let index = std::fs::read_to_string(&index_path)
            .with_context(|| format!("cannot read {}", index_path.display()))?;
        let (mut frames, mut skipped) = (Vec::new(), Vec::new());
        for (number, line) in index
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            match FrameRecord::parse_line(line, header.cameras.len()) {
                Ok(record) => match record.images.iter().find_map(|name| inside(name).err()) {
                    Some(reason) => skipped.push((number + 1, reason)),
                    None => frames.push(record),
                },
                Err(error) => skipped.push((number + 1, error.to_string())),
            }
        }
        let resolved_dir = dir
            .canonicalize()
            .with_context(|| format!("cannot read {}", dir.display()))?;
        Ok(Self {
            dir: dir.to_owned(),
            header,
            frames,
            skipped,
            resolved_dir,
        })
    }

    /// Reads the images of frame set `index` (position in [`Self::frames`]).
    pub fn images(&self, index: usize) -> anyhow::Result<Vec<GrayImage>> {
        let record = self.frames.get(index).context("frame index out of range")?;
        let mut images = Vec::with_capacity(record.images.len());
        for (name, camera) in record.images.iter().zip(&self.header.cameras) {
            images.push(read_camera_image(camera, &self.confined(name)?)?);
        }
        Ok(images)
    }

    /// Checks that the capture can be played: it has frame sets, and its
    /// first and last read, each image of its camera's size (a recording
    /// whose images are missing or of another size is refused when opened,
    /// not streamed as nothing).
    ///
    /// # Errors
    /// No frame set, or one of those two that cannot be read, named.
    pub fn verify(&self) -> anyhow::Result<()> {
        let Some(last) = self.frames.len().checked_sub(1) else {
            bail!("{}: no complete frame set", self.dir.display());
        };
        for index in [0, last] {
            self.images(index).with_context(|| {
                format!(
                    "{}: frame set {} cannot be read",
                    self.dir.display(),
                    self.frames[index].sequence
                )
            })?;
        }
        Ok(())
    }

    /// The path of image `name` of this capture: relative, inside the
    /// directory once links are resolved, a regular file of at most
    /// [`MAX_IMAGE_FILE_BYTES`].
    fn confined(&self, name: &str) -> anyhow::Result<PathBuf> {
        inside(name).map_err(anyhow::Error::msg)?;
        let path = self.dir.join(name);
        let resolved = path
            .canonicalize()
            .with_context(|| format!("cannot read {}", path.display()))?;
        if !resolved.starts_with(&self.resolved_dir) {
            bail!(
                "image {name:?} leads outside the capture directory {} (to {})",
                self.dir.display(),
                resolved.display()
            );
        }
        let metadata = std::fs::metadata(&resolved)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if !metadata.is_file() {
            bail!("image {name:?} is not a regular file");
        }
        if metadata.len() > MAX_IMAGE_FILE_BYTES {
            bail!(
                "image {name:?} is {} bytes, more than an image of this format holds ({MAX_IMAGE_FILE_BYTES})",
                metadata.len()
            );
        }
        Ok(resolved)
    }
}

/// The largest image file a capture may name, bytes (an 8-bit 8192 × 8192
/// image uncompressed, with room for its container).
pub const MAX_IMAGE_FILE_BYTES: u64 = 72 << 20;

/// Whether an image path of `frames.jsonl` stays inside its capture
/// directory by its words alone: relative, each part a plain name (no `..`,
/// no root, no drive).
fn inside(name: &str) -> Result<(), String> {
    let path = Path::new(name);
    let plain = !name.is_empty()
        && path
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_)));
    if plain {
        Ok(())
    } else {
        Err(format!(
            "image path {name:?} leaves the capture directory (paths are relative, without ..)"
        ))
    }
}

/// A directory of recordings (`--record DIR`): each capture directory in it
/// is one recording, named by its directory's name.
#[derive(Clone, Debug)]
pub struct Library {
    /// The directory.
    pub dir: PathBuf,
}

impl Library {
    /// The recordings in it, newest (last modified) first; directories that
    /// are not captures are left out, at most
    /// [`solver::wire::MAX_RECORDINGS_LISTED`].
    pub fn list(&self) -> anyhow::Result<Vec<solver::wire::RecordingSummary>> {
        let entries = std::fs::read_dir(&self.dir)
            .with_context(|| format!("cannot list the recordings in {}", self.dir.display()))?;
        let mut found = Vec::new();
        for entry in entries.flatten() {
            let path = entry.path();
            let Some(name) = path.file_name().and_then(|n| n.to_str()).map(str::to_owned) else {
                continue;
            };
            if !path.join("capture.json").is_file() {
                continue;
            }
            let Ok(capture) = Capture::open(&path) else {
                continue;
            };
            let modified = std::fs::metadata(path.join("frames.jsonl"))
                .and_then(|m| m.modified())
                .ok();
            let span_us = match (capture.frames.first(), capture.frames.last()) {
                (Some(first), Some(last)) => last.capture_time_us - first.capture_time_us,
                _ => 0,
            };
            found.push((
                modified,
                solver::wire::RecordingSummary {
                    name,
                    frame_sets: capture.frames.len() as u64,
                    duration_s: span_us as f64 * 1e-6,
                    frame_rate_hz: capture.header.frame_rate_hz,
                    camera_count: capture.header.cameras.len().min(255) as u8,
                },
            ));
        }
        found.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| b.1.name.cmp(&a.1.name)));
        found.truncate(solver::wire::MAX_RECORDINGS_LISTED);
        Ok(found.into_iter().map(|(_, summary)| summary).collect())
    }

    /// The directory of the recording `name`: one plain component naming a
    /// capture in the library (so no name reaches outside it).
    pub fn resolve(&self, name: &str) -> anyhow::Result<PathBuf> {
        let mut components = Path::new(name).components();
        let plain = matches!(
            (components.next(), components.next()),
            (Some(std::path::Component::Normal(_)), None)
        );
        if !plain {
            bail!("{name:?} is not a recording's name (one directory name, as the list gives it)");
        }
        let dir = self.dir.join(name);
        if !dir.join("capture.json").is_file() {
            bail!("no recording {name:?} in {}", self.dir.display());
        }
        Ok(dir)
    }
}

/// For tests: `bodycap-<name>-<process id>` in the temporary folder, emptied.
#[cfg(test)]
pub(crate) fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bodycap-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// For tests: a capture in `dir` of one camera `a`, 4 × 3 px at 25 Hz, one
/// frame set per image of `images`, 40 ms apart.
#[cfg(test)]
pub(crate) fn write_one_camera_capture(dir: &Path, images: &[GrayImage]) {
    let camera = CaptureCamera {
        name: "a".into(),
        width_px: 4,
        height_px: 3,
    };
    let mut writer = CaptureWriter::create(dir, 25.0, vec![camera]).expect("creates");
    for (k, image) in (0..).zip(images) {
        writer
            .append(k, k * 40_000, std::slice::from_ref(image))
            .expect("appends");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_library_lists_its_captures_and_resolves_only_their_names() {
        let base = scratch_dir("library");
        let image = GrayImage::from_pixels(4, 3, vec![9; 12]).expect("sized");
        write_one_camera_capture(&base.join("rec-1"), &vec![image; 3]);
        std::fs::create_dir_all(base.join("not-a-capture")).expect("dir");
        let library = Library { dir: base.clone() };
        let list = library.list().expect("lists");
        assert_eq!(list.len(), 1);
        assert_eq!(list[0].name, "rec-1");
        assert_eq!(list[0].frame_sets, 3);
        assert!((list[0].duration_s - 0.08).abs() < 1e-9);
        assert_eq!(library.resolve("rec-1").expect("found"), base.join("rec-1"));
        for bad in [
            "../rec-1",
            "rec-1/..",
            "/etc",
            "",
            "not-a-capture",
            "missing",
        ] {
            assert!(library.resolve(bad).is_err(), "{bad:?}");
        }
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn round_trip_and_a_torn_last_line_is_skipped() {
        let dir = scratch_dir("recording");
        let cameras = vec![
            CaptureCamera {
                name: "a".into(),
                width_px: 4,
                height_px: 3,
            },
            CaptureCamera {
                name: "b".into(),
                width_px: 4,
                height_px: 3,
            },
        ];
        let mut writer = CaptureWriter::create(&dir, 25.0, cameras).expect("creates");
        let image = GrayImage::from_pixels(4, 3, (0..12).collect()).expect("sized");
        writer
            .append(0, 0, &[image.clone(), image.clone()])
            .expect("appends");
        writer
            .append(1, 40_000, &[image.clone(), image.clone()])
            .expect("appends");
        assert!(
            writer
                .append(2, 80_000, std::slice::from_ref(&image))
                .is_err(),
            "one image for two cameras"
        );
        drop(writer);
        let mut index = std::fs::OpenOptions::new()
            .append(true)
            .open(dir.join("frames.jsonl"))
            .expect("index");
        write!(index, "{{\"sequence\": 2, \"capture_ti").expect("torn line");
        drop(index);

        let capture = Capture::open(&dir).expect("opens");
        assert_eq!(capture.frames.len(), 2);
        assert_eq!(capture.skipped.len(), 1);
        assert_eq!(
            capture.images(1).expect("reads"),
            vec![image.clone(), image]
        );
        assert!(
            CaptureWriter::create(&dir, 25.0, vec![]).is_err(),
            "refuses to overwrite"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Issue 24, findings 9 and 15: `frames.jsonl` naming a file outside the
    /// capture (`../`, an absolute path, `/dev/zero`, a link leading out) is
    /// refused; the frames that stay inside still read.
    #[test]
    fn image_paths_stay_inside_the_capture() {
        let base = scratch_dir("confined");
        let dir = base.join("capture");
        let image = GrayImage::from_pixels(4, 3, (0..12).collect()).expect("sized");
        write_one_camera_capture(&dir, std::slice::from_ref(&image));
        // A secret beside the capture, and a link to it inside.
        write_png(&image, &base.join("secret.png")).expect("secret");
        #[cfg(unix)]
        std::os::unix::fs::symlink(base.join("secret.png"), dir.join("link.png")).expect("link");
        let mut index = std::fs::OpenOptions::new()
            .append(true)
            .open(dir.join("frames.jsonl"))
            .expect("index");
        let secret = base.join("secret.png");
        for path in [
            "../secret.png",
            secret.to_str().expect("utf-8"),
            "/dev/zero",
            "cam0/../../secret.png",
            "",
        ] {
            writeln!(
                index,
                "{}",
                serde_json::json!({"sequence": 1, "capture_time_us": 40_000, "images": [path]})
            )
            .expect("line");
        }
        writeln!(
            index,
            "{}",
            serde_json::json!({"sequence": 2, "capture_time_us": 80_000, "images": ["link.png"]})
        )
        .expect("line");
        drop(index);
        let capture = Capture::open(&dir).expect("opens");
        assert_eq!(capture.skipped.len(), 5, "{:?}", capture.skipped);
        assert!(
            capture
                .skipped
                .iter()
                .all(|(_, reason)| reason.contains("leaves"))
        );
        assert_eq!(capture.images(0).expect("inside"), vec![image]);
        // Its last frame set leads outside: the capture does not verify.
        assert!(capture.verify().is_err());
        #[cfg(unix)]
        {
            let error = format!("{:#}", capture.images(1).expect_err("link out"));
            assert!(error.contains("outside the capture"), "{error}");
        }
        let _ = std::fs::remove_dir_all(&base);
    }
}
