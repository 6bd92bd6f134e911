//! Video files read through Debian's `ffprobe` and `ffmpeg` (any container
//! and codec they know: MP4 with `H.264`, `WebM` with `VP9`, …): each file's
//! size, frame rate, frame count and start time, and its frames as 8-bit
//! grey images, decoded as they are read.
//!
//! `ffmpeg` writes the frames as raw grey bytes on its standard output
//! (`-f rawvideo -pix_fmt gray`), `width × height` per frame; a frame cut
//! short ends the stream with an error naming the file. Nothing is
//! buffered beyond one frame.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use anyhow::{Context as _, bail};
use solver::image::GrayImage;

/// The longest side of a video frame read, pixels.
const MAX_SIDE_PX: u32 = 8192;

/// What `ffprobe` says of a video's first video stream.
#[derive(Clone, Debug, PartialEq)]
pub struct VideoInfo {
    /// The file.
    pub path: PathBuf,
    /// Frame width, pixels.
    pub width_px: u32,
    /// Frame height, pixels.
    pub height_px: u32,
    /// Frames per second (the stream's average rate).
    pub frame_rate_hz: f64,
    /// Frames, as the container counts them (else duration × rate).
    pub frames: u64,
    /// Time of the first frame, seconds.
    pub start_s: f64,
    /// The codec's name.
    pub codec: String,
}

/// A rate `"60000/1001"` or `"30"` as a number.
fn rate(text: &str) -> Option<f64> {
    let value = match text.split_once('/') {
        Some((n, d)) => n.trim().parse::<f64>().ok()? / d.trim().parse::<f64>().ok()?,
        None => text.trim().parse().ok()?,
    };
    (value.is_finite() && value > 0.0).then_some(value)
}

/// The stream's facts of `path` (see the module documentation).
///
/// # Errors
/// `ffprobe` missing or failing, no video stream, or facts out of range;
/// each names the file.
pub fn probe(path: &Path) -> anyhow::Result<VideoInfo> {
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .arg("stream=width,height,avg_frame_rate,r_frame_rate,nb_frames,start_time,duration,codec_name")
        .args(["-of", "json"])
        .arg(path)
        .output()
        .context("cannot run ffprobe (Debian: apt-get install ffmpeg)")?;
    if !output.status.success() {
        bail!(
            "{}: ffprobe: {}",
            path.display(),
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    let json: serde_json::Value = serde_json::from_slice(&output.stdout)
        .with_context(|| format!("{}: ffprobe's answer is not JSON", path.display()))?;
    let stream = &json["streams"][0];
    if stream.is_null() {
        bail!("{}: no video stream", path.display());
    }
    let text = |key: &str| stream[key].as_str().map(str::to_owned);
    let side = |key: &str| -> anyhow::Result<u32> {
        let value = stream[key]
            .as_u64()
            .and_then(|v| u32::try_from(v).ok())
            .unwrap_or(0);
        if value == 0 || value > MAX_SIDE_PX {
            bail!(
                "{}: {key} {value} px is out of range (1 to {MAX_SIDE_PX})",
                path.display()
            );
        }
        Ok(value)
    };
    let frame_rate_hz = text("avg_frame_rate")
        .as_deref()
        .and_then(rate)
        .or_else(|| text("r_frame_rate").as_deref().and_then(rate))
        .with_context(|| format!("{}: no frame rate", path.display()))?;
    let duration = text("duration").and_then(|d| d.parse::<f64>().ok());
    let frames = text("nb_frames")
        .and_then(|n| n.parse::<u64>().ok())
        .or_else(|| {
            // Whole frames in the duration: the count is small and positive.
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            duration.map(|d| (d * frame_rate_hz).round().max(0.0) as u64)
        })
        .with_context(|| format!("{}: neither a frame count nor a duration", path.display()))?;
    Ok(VideoInfo {
        path: path.to_owned(),
        width_px: side("width")?,
        height_px: side("height")?,
        frame_rate_hz,
        frames,
        start_s: text("start_time")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0.0),
        codec: text("codec_name").unwrap_or_default(),
    })
}

/// A video's frames as grey images, decoded by `ffmpeg` as they are read.
pub struct GrayFrames {
    info: VideoInfo,
    child: Child,
    frame: usize,
}

impl GrayFrames {
    /// Starts decoding the video `info` describes.
    ///
    /// # Errors
    /// `ffmpeg` missing or not starting.
    pub fn open(info: &VideoInfo) -> anyhow::Result<Self> {
        let child = Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(&info.path)
            .args(["-map", "0:v:0", "-f", "rawvideo", "-pix_fmt", "gray", "-"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("cannot run ffmpeg (Debian: apt-get install ffmpeg)")?;
        Ok(Self {
            info: info.clone(),
            child,
            frame: 0,
        })
    }

    /// The next frame, `None` at the end.
    ///
    /// # Errors
    /// A frame cut short, or `ffmpeg` failing, with the file and frame named.
    pub fn next_frame(&mut self) -> anyhow::Result<Option<GrayImage>> {
        let (w, h) = (self.info.width_px, self.info.height_px);
        let mut pixels = vec![0_u8; w as usize * h as usize];
        let stdout = self.child.stdout.as_mut().context("ffmpeg's output")?;
        let mut filled = 0;
        while filled < pixels.len() {
            let read = stdout.read(&mut pixels[filled..]).with_context(|| {
                format!("{}: reading frame {}", self.info.path.display(), self.frame)
            })?;
            if read == 0 {
                break;
            }
            filled += read;
        }
        if filled == 0 {
            let status = self.child.wait()?;
            if !status.success() {
                let mut message = String::new();
                if let Some(mut stderr) = self.child.stderr.take() {
                    let _ = stderr.read_to_string(&mut message);
                }
                bail!("{}: ffmpeg: {}", self.info.path.display(), message.trim());
            }
            return Ok(None);
        }
        if filled < pixels.len() {
            bail!(
                "{}: frame {} is cut short ({filled} of {} bytes)",
                self.info.path.display(),
                self.frame,
                pixels.len()
            );
        }
        self.frame += 1;
        Ok(Some(GrayImage::from_pixels(w, h, pixels)?))
    }
}

impl Drop for GrayFrames {
    fn drop(&mut self) {
        // A reader that stops early leaves ffmpeg nothing to write to.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
