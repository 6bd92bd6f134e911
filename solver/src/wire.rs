//! The wire format between the bridge and the browser, version 2.
//!
//! Every message is one binary WebSocket message. Integers are little-endian,
//! floats are IEEE 754 little-endian, and a *string* is a `u16` byte length
//! followed by that many bytes of UTF-8 (at most [`MAX_STRING_BYTES`]).
//! Bytes left over after a message's last field make the message malformed.
//!
//! ## Header (8 bytes, every message)
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `[u8; 4]` | magic `"BCAP"` |
//! | 4 | `u16` | protocol version, [`VERSION`] |
//! | 6 | `u16` | message kind |
//!
//! ## Server → client
//!
//! **`0x0001` `StreamInfo`** — sent first on every connection and again when the
//! source changes.
//! `source: string`, `frame_rate_hz: f64`, `started_unix_us: u64` (the
//! bridge's wall-clock time of `capture_time_us = 0`, microseconds since
//! 1970: frames placed in real time, latency measured), `camera_count: u8` (1 to
//! [`MAX_CAMERAS`]), then per camera: `name: string`, `width_px: u16`,
//! `height_px: u16`, the interior orientation `f64 × 10` in the order of
//! [`crate::camera::INTERIOR_PARAMETERS`] (c, u₀, v₀ in pixels; k₁, k₂, k₃, p₁,
//! p₂, b₁, b₂ dimensionless), `world_from_camera` rotation as a unit quaternion
//! `f64 × 4` (w, x, y, z) and translation `f64 × 3` (metres). Conventions as in
//! [`crate::camera`].
//!
//! **`0x0002` `FrameSet`** — one synchronized set of images (a triplet for three
//! cameras).
//! `sequence: u64` (counts every set the source produced, so a gap seen by a
//! client is the number of sets dropped for it), `capture_time_us: u64`
//! (microseconds since the stream started), `image_count: u8`, then per image:
//! `camera_index: u8` (into the `StreamInfo` cameras), `pixel_format: u8`
//! (`1` = 8-bit grey), `width_px: u16`, `height_px: u16`, and
//! `width_px × height_px` pixel bytes, row-major, top row first.
//!
//! **`0x0003` `Error`** — the reply to a message the server could not accept.
//! `code: u16` ([`ErrorCode`]), `message: string` (for people).
//!
//! **`0x0004` `Pong`** — the reply to `Ping`. `nonce: u64`, echoed.
//!
//! **`0x0005` `RecordingStatus`** — the recorder's state, the reply to Start /
//! `StopRecording`. `recording: u8` (0 or 1), `frame_sets_written: u64`,
//! `frame_sets_lost: u64`, `directory: string`.
//!
//! **`0x0006` `PreviewSet`** — a frame set as compressed, possibly reduced
//! images, for viewers on slow links (instead of `FrameSet`, when asked for).
//! `sequence: u64`, `capture_time_us: u64`, `image_count: u8`, then per
//! image: `camera_index: u8`, `pixel_format: u8` (`2` = baseline JPEG, grey),
//! `downscale: u8` (the preview is the image reduced by this factor, so a
//! preview pixel (x, y) covers image pixels `downscale·x … downscale·x +
//! downscale − 1`), `width_px: u16`, `height_px: u16` (of the preview),
//! `byte_count: u32` (at most [`MAX_PREVIEW_BYTES`]) and the JPEG stream.
//!
//! **`0x0007` `TargetSet`** — the targets the bridge detected in a frame set
//! (`solver::detect` with its default settings), in full-image pixel
//! coordinates whatever the preview's size. `sequence: u64`,
//! `capture_time_us: u64`, `camera_count: u8`, then per camera:
//! `camera_index: u8`, `target_count: u32` (at most
//! [`MAX_TARGETS_PER_CAMERA`]), and per target `x_px: f64`, `y_px: f64`,
//! `pixel_count: u32`.
//!
//! **`0x0008` `RecordingList`** — the reply to `ListRecordings`.
//! `count: u16` (at most [`MAX_RECORDINGS_LISTED`]), then per recording:
//! `name: string`, `frame_sets: u64`, `duration_s: f64`, `frame_rate_hz: f64`,
//! `camera_count: u8`.
//!
//! **`0x0009` `PlaybackStatus`** — where this client's private playback of a
//! recording stands, after every Open, `Playback` command and at its end.
//! `name: string`, `position: u64` (index of the set shown last),
//! `frame_sets: u64`, `playing: u8` (0 or 1).
//!
//! ## Client → server
//!
//! **`0x0101` `Subscribe`** — `max_frame_rate_hz: f32`; the server sends this
//! client at most that many frame sets per second (`0` = every set).
//! `images: u8` (`0` = none, `1` = full `FrameSet`s, `2` = `PreviewSet`s),
//! `downscale: u8` (1 to [`MAX_PREVIEW_DOWNSCALE`]; 1 when not a preview),
//! `jpeg_quality: u8` (1 to 100; 0 when not a preview), `targets: u8` (1 =
//! also send a `TargetSet` before each set's images).
//!
//! **`0x0102` `Ping`** — `nonce: u64`.
//!
//! **`0x0103` `StartRecording`**, **`0x0104` `StopRecording`** — operators
//! only; no fields.
//!
//! **`0x0105` `ListRecordings`** — no fields.
//!
//! **`0x0106` `OpenRecording`** — `name: string` (as `RecordingList` names it).
//! This client leaves the live stream and watches the recording alone: a
//! `StreamInfo` for it, then its sets at recorded speed, paused at the end.
//!
//! **`0x0107` `Playback`** — `command: u8` (`0` play, `1` pause, `2` step,
//! `3` seek), `value: i64` (step: sets to move, negative backwards; seek: the
//! set's index; 0 otherwise). Stepping and seeking pause the playback.
//!
//! **`0x0108` `WatchLive`** — back to the live stream (a fresh `StreamInfo`).
//!
//! **`0x0109` `ChangeSource`** — operators only: `recording: string`, the
//! recording to replay to every client, or `""` for the source the bridge
//! was started with. Every client gets a new `StreamInfo`; a running
//! recording is closed and a new one started on the new source.
//!
//! ## Examples
//!
//! Every message kind once, as the codec writes it (hex, 16 bytes a line);
//! the test `the_specs_examples_are_the_codecs_bytes` checks each against
//! the encoder and the decoder.
//!
//! Example `StreamInfo`: source `synthetic`, 25 frames/s, `started_unix_us` 1 765 000 000 000 000, one camera `c0` of 4 × 2 pixels, c = 800 px, principal point (2, 1), no distortion, at the origin unturned.
//!
//! ```text
//! 42 43 41 50 02 00 01 00 09 00 73 79 6e 74 68 65
//! 74 69 63 00 00 00 00 00 00 39 40 00 50 07 16 42
//! 45 06 00 01 02 00 63 30 04 00 02 00 00 00 00 00
//! 00 00 89 40 00 00 00 00 00 00 00 40 00 00 00 00
//! 00 00 f0 3f 00 00 00 00 00 00 00 00 00 00 00 00
//! 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00
//! 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00
//! 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00
//! 00 00 f0 3f 00 00 00 00 00 00 00 00 00 00 00 00
//! 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00
//! 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00
//! 00 00 00 00
//! ```
//!
//! Example `FrameSet`: sequence 2 at 80 000 µs, camera 0's 2 × 2 image with pixels 0, 64, 128, 255.
//!
//! ```text
//! 42 43 41 50 02 00 02 00 02 00 00 00 00 00 00 00
//! 80 38 01 00 00 00 00 00 01 00 01 02 00 02 00 00
//! 40 80 ff
//! ```
//!
//! Example `Error`: code 3 (`UnknownKind`), message `no`.
//!
//! ```text
//! 42 43 41 50 02 00 03 00 03 00 02 00 6e 6f
//! ```
//!
//! Example `Pong`: nonce 1.
//!
//! ```text
//! 42 43 41 50 02 00 04 00 01 00 00 00 00 00 00 00
//! ```
//!
//! Example `RecordingStatus`: recording, 12 sets written, 0 lost, directory `rec-1`.
//!
//! ```text
//! 42 43 41 50 02 00 05 00 01 0c 00 00 00 00 00 00
//! 00 00 00 00 00 00 00 00 00 05 00 72 65 63 2d 31
//! ```
//!
//! Example `PreviewSet`: sequence 9 at 360 000 µs, camera 1 reduced 2×, a 2 × 1 preview whose JPEG stream is the 4 bytes `ff d8 ff d9`.
//!
//! ```text
//! 42 43 41 50 02 00 06 00 09 00 00 00 00 00 00 00
//! 40 7e 05 00 00 00 00 00 01 01 02 02 02 00 01 00
//! 04 00 00 00 ff d8 ff d9
//! ```
//!
//! Example `TargetSet`: sequence 9 at 360 000 µs, camera 0 with one target at (10.5, 20.25) px of 7 pixels.
//!
//! ```text
//! 42 43 41 50 02 00 07 00 09 00 00 00 00 00 00 00
//! 40 7e 05 00 00 00 00 00 01 00 01 00 00 00 00 00
//! 00 00 00 00 25 40 00 00 00 00 00 40 34 40 07 00
//! 00 00
//! ```
//!
//! Example `RecordingList`: one recording, `rec-1`: 90 sets, 3.6 s, 25 frames/s, 3 cameras.
//!
//! ```text
//! 42 43 41 50 02 00 08 00 01 00 05 00 72 65 63 2d
//! 31 5a 00 00 00 00 00 00 00 cd cc cc cc cc cc 0c
//! 40 00 00 00 00 00 00 39 40 03
//! ```
//!
//! Example `PlaybackStatus`: `rec-1` at set 4 of 90, playing.
//!
//! ```text
//! 42 43 41 50 02 00 09 00 05 00 72 65 63 2d 31 04
//! 00 00 00 00 00 00 00 5a 00 00 00 00 00 00 00 01
//! ```
//!
//! Example `Subscribe`: every set (`max_frame_rate_hz` 0), previews reduced 4× at JPEG quality 70, with targets.
//!
//! ```text
//! 42 43 41 50 02 00 01 01 00 00 00 00 02 04 46 01
//! ```
//!
//! Example `Ping`: nonce 7.
//!
//! ```text
//! 42 43 41 50 02 00 02 01 07 00 00 00 00 00 00 00
//! ```
//!
//! Example `StartRecording`: no fields.
//!
//! ```text
//! 42 43 41 50 02 00 03 01
//! ```
//!
//! Example `StopRecording`: no fields.
//!
//! ```text
//! 42 43 41 50 02 00 04 01
//! ```
//!
//! Example `ListRecordings`: no fields.
//!
//! ```text
//! 42 43 41 50 02 00 05 01
//! ```
//!
//! Example `OpenRecording`: `rec-1`.
//!
//! ```text
//! 42 43 41 50 02 00 06 01 05 00 72 65 63 2d 31
//! ```
//!
//! Example `Playback`: step two sets back (`command` 2, `value` −2).
//!
//! ```text
//! 42 43 41 50 02 00 07 01 02 fe ff ff ff ff ff ff
//! ff
//! ```
//!
//! Example `WatchLive`: no fields.
//!
//! ```text
//! 42 43 41 50 02 00 08 01
//! ```
//!
//! Example `ChangeSource`: replay `rec-1` to every client.
//!
//! ```text
//! 42 43 41 50 02 00 09 01 05 00 72 65 63 2d 31
//! ```
//!
//! ## Limits and errors
//!
//! A client message longer than [`MAX_CLIENT_MESSAGE_BYTES`] is answered by a
//! close with code 1009 (message too big) and a reason. A malformed message, an
//! unknown kind or a text message is answered by an `Error` message and the
//! connection stays open; a message of another protocol version is answered by
//! an `Error` and a close with code 1002 (protocol error).

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use thiserror::Error;

use crate::camera::{Camera, INTERIOR_PARAMETERS, Interior, WorldFromCamera};
use crate::image::GrayImage;

/// The four bytes every message starts with.
pub const MAGIC: [u8; 4] = *b"BCAP";
/// The protocol version this module speaks.
pub const VERSION: u16 = 2;
/// Size of the header, bytes.
pub const HEADER_BYTES: usize = 8;
/// Longest string field, bytes of UTF-8.
pub const MAX_STRING_BYTES: usize = 1024;
/// Most cameras in one stream.
pub const MAX_CAMERAS: usize = 16;
/// Longest message a server accepts from a client, bytes.
pub const MAX_CLIENT_MESSAGE_BYTES: usize = 4096;
/// WebSocket close code for a message over the size limit (RFC 6455).
pub const CLOSE_MESSAGE_TOO_BIG: u16 = 1009;
/// WebSocket close code for a protocol error (RFC 6455).
pub const CLOSE_PROTOCOL_ERROR: u16 = 1002;
/// Longest close reason, bytes: a close frame's payload is at most 125 bytes,
/// two of them the code (RFC 6455, section 5.5).
pub const MAX_CLOSE_REASON_BYTES: usize = 123;
/// Largest JPEG stream of one preview image, bytes.
pub const MAX_PREVIEW_BYTES: usize = 16 << 20;
/// Largest reduction factor of a preview.
pub const MAX_PREVIEW_DOWNSCALE: u8 = 8;
/// Most targets sent for one camera image.
pub const MAX_TARGETS_PER_CAMERA: usize = 65_535;
/// Most recordings in one `RecordingList`.
pub const MAX_RECORDINGS_LISTED: usize = 1000;

/// Message kinds (header field).
pub mod kind {
    /// Server → client: stream description.
    pub const STREAM_INFO: u16 = 0x0001;
    /// Server → client: one synchronized set of images.
    pub const FRAME_SET: u16 = 0x0002;
    /// Server → client: a request was refused.
    pub const ERROR: u16 = 0x0003;
    /// Server → client: reply to a ping.
    pub const PONG: u16 = 0x0004;
    /// Server → client: the recorder's state.
    pub const RECORDING_STATUS: u16 = 0x0005;
    /// Server → client: a frame set as compressed previews.
    pub const PREVIEW_SET: u16 = 0x0006;
    /// Server → client: the targets detected in a frame set.
    pub const TARGET_SET: u16 = 0x0007;
    /// Server → client: the recordings that can be opened.
    pub const RECORDING_LIST: u16 = 0x0008;
    /// Server → client: the state of this client's playback.
    pub const PLAYBACK_STATUS: u16 = 0x0009;
    /// Client → server: delivery preferences.
    pub const SUBSCRIBE: u16 = 0x0101;
    /// Client → server: liveness check.
    pub const PING: u16 = 0x0102;
    /// Client → server (operators only): start recording.
    pub const START_RECORDING: u16 = 0x0103;
    /// Client → server (operators only): stop recording.
    pub const STOP_RECORDING: u16 = 0x0104;
    /// Client → server: list the recordings.
    pub const LIST_RECORDINGS: u16 = 0x0105;
    /// Client → server: watch a recording alone.
    pub const OPEN_RECORDING: u16 = 0x0106;
    /// Client → server: play, pause, step or seek the open recording.
    pub const PLAYBACK: u16 = 0x0107;
    /// Client → server: back to the live stream.
    pub const WATCH_LIVE: u16 = 0x0108;
    /// Client → server (operators only): change every client's source.
    pub const CHANGE_SOURCE: u16 = 0x0109;
}

/// Pixel format codes.
pub mod pixel_format {
    /// 8-bit grey, one byte per pixel.
    pub const GRAY8: u8 = 1;
    /// A baseline JPEG stream of a grey image.
    pub const JPEG: u8 = 2;
}

/// Why a message could not be encoded or decoded.
#[derive(Debug, Error, PartialEq)]
pub enum WireError {
    /// The message ended inside a field.
    #[error("message truncated: {field} needs {needed} bytes at offset {offset}, {available} left")]
    Truncated {
        /// The field being read.
        field: &'static str,
        /// Offset of the field, bytes from the start of the message.
        offset: usize,
        /// Bytes the field needs.
        needed: usize,
        /// Bytes that were left.
        available: usize,
    },
    /// The first four bytes are not `"BCAP"`.
    #[error("not a bodycap message: magic {found:02x?}, expected \"BCAP\"")]
    BadMagic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// The header names a protocol version this module does not speak.
    #[error("protocol version {found} is not supported; this end speaks version {VERSION}")]
    UnsupportedVersion {
        /// The version in the header.
        found: u16,
    },
    /// The header names a kind not defined for this direction.
    #[error("unknown message kind 0x{kind:04x}")]
    UnknownKind {
        /// The kind in the header.
        kind: u16,
    },
    /// A field holds a value outside its range.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Bytes follow the message's last field.
    #[error("{extra} unexpected bytes after the end of the message")]
    TrailingBytes {
        /// How many.
        extra: usize,
    },
}

impl WireError {
    /// The error code to put in an `Error` reply about this error.
    #[must_use]
    pub fn code(&self) -> ErrorCode {
        match self {
            Self::UnsupportedVersion { .. } => ErrorCode::UnsupportedVersion,
            Self::UnknownKind { .. } => ErrorCode::UnknownKind,
            Self::Truncated { .. }
            | Self::BadMagic { .. }
            | Self::Invalid { .. }
            | Self::TrailingBytes { .. } => ErrorCode::Malformed,
        }
    }
}

/// Codes of the `Error` message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorCode {
    /// The message could not be parsed.
    Malformed,
    /// The message is of another protocol version.
    UnsupportedVersion,
    /// The message kind is unknown.
    UnknownKind,
    /// The message is over the size limit.
    TooLarge,
    /// A text message was sent; the protocol is binary.
    NotBinary,
    /// The client's role does not allow the request (a viewer's operator
    /// command).
    Forbidden,
    /// The request cannot be met (recording with no recordings directory,
    /// a disk that refuses the files).
    Unavailable,
    /// A code this end does not know (from a newer peer).
    Other(u16),
}

impl ErrorCode {
    fn to_u16(self) -> u16 {
        match self {
            Self::Malformed => 1,
            Self::UnsupportedVersion => 2,
            Self::UnknownKind => 3,
            Self::TooLarge => 4,
            Self::NotBinary => 5,
            Self::Forbidden => 6,
            Self::Unavailable => 7,
            Self::Other(code) => code,
        }
    }

    fn from_u16(code: u16) -> Self {
        match code {
            1 => Self::Malformed,
            2 => Self::UnsupportedVersion,
            3 => Self::UnknownKind,
            4 => Self::TooLarge,
            5 => Self::NotBinary,
            6 => Self::Forbidden,
            7 => Self::Unavailable,
            other => Self::Other(other),
        }
    }
}

/// Description of a stream: where it comes from and the cameras' calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamInfo {
    /// Human-readable source name ("synthetic", a device path, a recording).
    pub source: String,
    /// Nominal frame rate, frames per second.
    pub frame_rate_hz: f64,
    /// Wall-clock time of `capture_time_us = 0`, microseconds since 1970
    /// (the bridge's clock): frames placed in real time, latency measured.
    pub started_unix_us: u64,
    /// The cameras, in the order `camera_index` refers to.
    pub cameras: Vec<Camera>,
}

/// One camera's image within a frame set.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraImage {
    /// Index into [`StreamInfo::cameras`].
    pub camera_index: u8,
    /// The image.
    pub image: GrayImage,
}

/// One synchronized set of images.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSet {
    /// Number of sets the source produced before this one.
    pub sequence: u64,
    /// Capture time, microseconds since the stream started.
    pub capture_time_us: u64,
    /// One image per camera that delivered.
    pub images: Vec<CameraImage>,
}

/// One camera's compressed preview within a [`PreviewSet`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PreviewImage {
    /// Index into [`StreamInfo::cameras`].
    pub camera_index: u8,
    /// The image was reduced by this factor (1 = full size).
    pub downscale: u8,
    /// Preview width, pixels.
    pub width_px: u32,
    /// Preview height, pixels.
    pub height_px: u32,
    /// The JPEG stream.
    pub jpeg: Vec<u8>,
}

/// A frame set as compressed previews.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PreviewSet {
    /// As [`FrameSet::sequence`].
    pub sequence: u64,
    /// As [`FrameSet::capture_time_us`].
    pub capture_time_us: u64,
    /// One preview per camera that delivered.
    pub images: Vec<PreviewImage>,
}

/// One detected target, full-image pixel coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WireTarget {
    /// Centroid column, pixels (`0` is the centre of the left column).
    pub x_px: f64,
    /// Centroid row, pixels (`0` is the centre of the top row).
    pub y_px: f64,
    /// Pixels in the target's region.
    pub pixel_count: u32,
}

/// The targets detected in one camera's image.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraTargets {
    /// Index into [`StreamInfo::cameras`].
    pub camera_index: u8,
    /// The targets, in the detector's order.
    pub targets: Vec<WireTarget>,
}

/// The targets detected in one frame set.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetSet {
    /// As [`FrameSet::sequence`].
    pub sequence: u64,
    /// As [`FrameSet::capture_time_us`].
    pub capture_time_us: u64,
    /// One entry per camera image of the set.
    pub cameras: Vec<CameraTargets>,
}

/// A recording the bridge can play.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingSummary {
    /// Its name (the directory's), as `OpenRecording` takes it.
    pub name: String,
    /// Complete frame sets in it.
    pub frame_sets: u64,
    /// From its first set to its last, seconds.
    pub duration_s: f64,
    /// Its recorded frame rate, frames per second.
    pub frame_rate_hz: f64,
    /// Its cameras.
    pub camera_count: u8,
}

/// A message from the bridge to a client.
#[derive(Clone, Debug, PartialEq)]
pub enum ServerMessage {
    /// Stream description.
    StreamInfo(StreamInfo),
    /// One synchronized set of images.
    FrameSet(FrameSet),
    /// A request was refused.
    Error {
        /// What kind of problem.
        code: ErrorCode,
        /// Explanation for people.
        message: String,
    },
    /// Reply to [`ClientMessage::Ping`].
    Pong {
        /// The ping's nonce.
        nonce: u64,
    },
    /// The recorder's state, sent to the operator who started or stopped it.
    RecordingStatus {
        /// Whether a recording is running.
        recording: bool,
        /// Frame sets written to it so far.
        frame_sets_written: u64,
        /// Frame sets the recorder could not keep up with.
        frame_sets_lost: u64,
        /// Its directory on the bridge's machine ("" when none).
        directory: String,
    },
    /// A frame set as compressed previews.
    PreviewSet(PreviewSet),
    /// The targets detected in a frame set.
    TargetSet(TargetSet),
    /// The recordings that can be opened, newest first.
    RecordingList(Vec<RecordingSummary>),
    /// The state of this client's playback of a recording.
    PlaybackStatus {
        /// The recording.
        name: String,
        /// Index of the set shown last.
        position: u64,
        /// Sets in the recording.
        frame_sets: u64,
        /// Whether it plays on.
        playing: bool,
    },
}

/// How a client wants each frame set's images.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageDelivery {
    /// No images (targets only, or nothing).
    None,
    /// Every image as it was captured ([`FrameSet`]).
    Full,
    /// Reduced JPEG previews ([`PreviewSet`]).
    Preview {
        /// Reduction factor, 1 to [`MAX_PREVIEW_DOWNSCALE`].
        downscale: u8,
        /// JPEG quality, 1 to 100.
        jpeg_quality: u8,
    },
}

/// What a client asks of its open recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlaybackCommand {
    /// Play on at the recorded speed (from the start again after the end).
    Play,
    /// Hold the current set.
    Pause,
    /// Move by this many sets (negative: back) and pause.
    Step(i64),
    /// Go to the set of this index and pause.
    Seek(u64),
}

/// A message from a client to the bridge.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientMessage {
    /// Delivery preferences.
    Subscribe {
        /// Most frame sets per second to send this client; 0 = all.
        max_frame_rate_hz: f32,
        /// How the images come.
        images: ImageDelivery,
        /// Whether the bridge's detected targets come too.
        targets: bool,
    },
    /// Liveness check, answered by a `Pong`.
    Ping {
        /// Echoed in the `Pong`.
        nonce: u64,
    },
    /// Start recording every frame set (operators only).
    StartRecording,
    /// Stop recording (operators only).
    StopRecording,
    /// Ask for the recordings.
    ListRecordings,
    /// Watch a recording alone.
    OpenRecording {
        /// Its name, as the `RecordingList` gives it.
        name: String,
    },
    /// Play, pause, step or seek the open recording.
    Playback(PlaybackCommand),
    /// Back to the live stream.
    WatchLive,
    /// Replay a recording to every client, or (`None`) go back to the
    /// bridge's own source (operators only).
    ChangeSource {
        /// The recording's name.
        recording: Option<String>,
    },
}

impl ClientMessage {
    /// A subscription to every full frame set, the default.
    #[must_use]
    pub fn subscribe_all(max_frame_rate_hz: f32) -> Self {
        Self::Subscribe {
            max_frame_rate_hz,
            images: ImageDelivery::Full,
            targets: false,
        }
    }
}

/// The fixed header of every message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    /// Protocol version.
    pub version: u16,
    /// Message kind, see [`kind`].
    pub kind: u16,
}

impl ServerMessage {
    /// Encodes the message; fails only when a value does not fit its field.
    pub fn encode(&self) -> Result<Vec<u8>, WireError> {
        let mut writer = Writer::default();
        match self {
            Self::StreamInfo(info) => {
                writer.header(kind::STREAM_INFO);
                writer.string("source", &info.source)?;
                writer.f64(info.frame_rate_hz);
                writer.u64(info.started_unix_us);
                writer.count("camera_count", info.cameras.len(), 1, MAX_CAMERAS)?;
                for camera in &info.cameras {
                    writer.camera(camera)?;
                }
            }
            Self::FrameSet(frame_set) => writer.frame_set(frame_set)?,
            Self::Error { code, message } => {
                writer.header(kind::ERROR);
                writer.u16(code.to_u16());
                writer.string("message", truncate_utf8(message, MAX_STRING_BYTES))?;
            }
            Self::Pong { nonce } => {
                writer.header(kind::PONG);
                writer.u64(*nonce);
            }
            Self::RecordingStatus {
                recording,
                frame_sets_written,
                frame_sets_lost,
                directory,
            } => {
                writer.header(kind::RECORDING_STATUS);
                writer.u8(u8::from(*recording));
                writer.u64(*frame_sets_written);
                writer.u64(*frame_sets_lost);
                writer.string("directory", directory)?;
            }
            Self::PreviewSet(set) => writer.preview_set(set)?,
            Self::TargetSet(set) => writer.target_set(set)?,
            Self::RecordingList(recordings) => {
                writer.header(kind::RECORDING_LIST);
                if recordings.len() > MAX_RECORDINGS_LISTED {
                    return Err(WireError::Invalid {
                        field: "count",
                        reason: format!(
                            "{} recordings exceed the {MAX_RECORDINGS_LISTED} a list holds",
                            recordings.len()
                        ),
                    });
                }
                writer.u16(recordings.len() as u16);
                for recording in recordings {
                    writer.string("name", &recording.name)?;
                    writer.u64(recording.frame_sets);
                    writer.f64(recording.duration_s);
                    writer.f64(recording.frame_rate_hz);
                    writer.u8(recording.camera_count);
                }
            }
            Self::PlaybackStatus {
                name,
                position,
                frame_sets,
                playing,
            } => {
                writer.header(kind::PLAYBACK_STATUS);
                writer.string("name", name)?;
                writer.u64(*position);
                writer.u64(*frame_sets);
                writer.u8(u8::from(*playing));
            }
        }
        Ok(writer.finish())
    }

    /// Decodes one message from the server.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        let mut reader = Reader::new(bytes);
        let header = reader.header()?;
        let message = match header.kind {
            kind::STREAM_INFO => {
                let source = reader.string("source")?;
                let frame_rate_hz = reader.f64("frame_rate_hz")?;
                let started_unix_us = reader.u64("started_unix_us")?;
                let camera_count = reader.count("camera_count", 1, MAX_CAMERAS)?;
                let cameras = (0..camera_count)
                    .map(|_| reader.camera())
                    .collect::<Result<_, _>>()?;
                Self::StreamInfo(StreamInfo {
                    source,
                    frame_rate_hz,
                    started_unix_us,
                    cameras,
                })
            }
            kind::FRAME_SET => {
                let sequence = reader.u64("sequence")?;
                let capture_time_us = reader.u64("capture_time_us")?;
                let image_count = reader.count("image_count", 0, MAX_CAMERAS)?;
                let images = (0..image_count)
                    .map(|_| reader.camera_image())
                    .collect::<Result<_, _>>()?;
                Self::FrameSet(FrameSet {
                    sequence,
                    capture_time_us,
                    images,
                })
            }
            kind::ERROR => {
                let code = ErrorCode::from_u16(reader.u16("code")?);
                let message = reader.string("message")?;
                Self::Error { code, message }
            }
            kind::PONG => Self::Pong {
                nonce: reader.u64("nonce")?,
            },
            kind::RECORDING_STATUS => Self::RecordingStatus {
                recording: reader.flag("recording")?,
                frame_sets_written: reader.u64("frame_sets_written")?,
                frame_sets_lost: reader.u64("frame_sets_lost")?,
                directory: reader.string("directory")?,
            },
            kind::PREVIEW_SET => Self::PreviewSet(reader.preview_set()?),
            kind::TARGET_SET => Self::TargetSet(reader.target_set()?),
            kind::RECORDING_LIST => Self::RecordingList(reader.recording_list()?),
            kind::PLAYBACK_STATUS => Self::PlaybackStatus {
                name: reader.string("name")?,
                position: reader.u64("position")?,
                frame_sets: reader.u64("frame_sets")?,
                playing: reader.flag("playing")?,
            },
            other => return Err(WireError::UnknownKind { kind: other }),
        };
        reader.finish()?;
        Ok(message)
    }
}

impl FrameSet {
    /// Encodes the set as a `FrameSet` message, as [`ServerMessage::encode`]
    /// would, without moving it into one (a source keeps its images).
    pub fn encode(&self) -> Result<Vec<u8>, WireError> {
        let mut writer = Writer::default();
        writer.frame_set(self)?;
        Ok(writer.finish())
    }
}

impl ServerMessage {
    /// The sequence number and capture time of a `FrameSet` message without
    /// decoding its images (`None` for the other kinds): for monitors that
    /// only count and time the stream.
    pub fn peek_frame_set(bytes: &[u8]) -> Result<Option<(u64, u64)>, WireError> {
        let mut reader = Reader::new(bytes);
        if reader.header()?.kind != kind::FRAME_SET {
            return Ok(None);
        }
        Ok(Some((
            reader.u64("sequence")?,
            reader.u64("capture_time_us")?,
        )))
    }
}

impl ClientMessage {
    /// Encodes the message.
    #[must_use]
    pub fn encode(&self) -> Vec<u8> {
        let mut writer = Writer::default();
        match self {
            Self::Subscribe {
                max_frame_rate_hz,
                images,
                targets,
            } => {
                writer.header(kind::SUBSCRIBE);
                writer.bytes(&max_frame_rate_hz.to_le_bytes());
                let (tag, downscale, jpeg_quality) = match *images {
                    ImageDelivery::None => (0, 1, 0),
                    ImageDelivery::Full => (1, 1, 0),
                    ImageDelivery::Preview {
                        downscale,
                        jpeg_quality,
                    } => (2, downscale, jpeg_quality),
                };
                writer.bytes(&[tag, downscale, jpeg_quality, u8::from(*targets)]);
            }
            Self::Ping { nonce } => {
                writer.header(kind::PING);
                writer.u64(*nonce);
            }
            Self::StartRecording => writer.header(kind::START_RECORDING),
            Self::StopRecording => writer.header(kind::STOP_RECORDING),
            Self::ListRecordings => writer.header(kind::LIST_RECORDINGS),
            Self::OpenRecording { name } => {
                writer.header(kind::OPEN_RECORDING);
                writer.string_cut(name);
            }
            Self::Playback(command) => {
                writer.header(kind::PLAYBACK);
                let (tag, value) = match *command {
                    PlaybackCommand::Play => (0, 0),
                    PlaybackCommand::Pause => (1, 0),
                    PlaybackCommand::Step(sets) => (2, sets),
                    PlaybackCommand::Seek(index) => (3, i64::try_from(index).unwrap_or(i64::MAX)),
                };
                writer.u8(tag);
                writer.bytes(&i64::to_le_bytes(value));
            }
            Self::WatchLive => writer.header(kind::WATCH_LIVE),
            Self::ChangeSource { recording } => {
                writer.header(kind::CHANGE_SOURCE);
                writer.string_cut(recording.as_deref().unwrap_or(""));
            }
        }
        writer.finish()
    }

    /// Decodes one message from a client.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        let mut reader = Reader::new(bytes);
        let header = reader.header()?;
        let message = match header.kind {
            kind::SUBSCRIBE => {
                let rate = f32::from_le_bytes(reader.array("max_frame_rate_hz")?);
                if !(rate.is_finite() && rate >= 0.0) {
                    return Err(WireError::Invalid {
                        field: "max_frame_rate_hz",
                        reason: format!("{rate} is not a finite rate ≥ 0"),
                    });
                }
                let tag = reader.u8("images")?;
                let downscale = reader.u8("downscale")?;
                let jpeg_quality = reader.u8("jpeg_quality")?;
                let images = match tag {
                    0 => ImageDelivery::None,
                    1 => ImageDelivery::Full,
                    2 => {
                        if !(1..=MAX_PREVIEW_DOWNSCALE).contains(&downscale) {
                            return Err(WireError::Invalid {
                                field: "downscale",
                                reason: format!(
                                    "{downscale} is outside 1..={MAX_PREVIEW_DOWNSCALE}"
                                ),
                            });
                        }
                        if !(1..=100).contains(&jpeg_quality) {
                            return Err(WireError::Invalid {
                                field: "jpeg_quality",
                                reason: format!("{jpeg_quality} is outside 1..=100"),
                            });
                        }
                        ImageDelivery::Preview {
                            downscale,
                            jpeg_quality,
                        }
                    }
                    other => {
                        return Err(WireError::Invalid {
                            field: "images",
                            reason: format!("{other} is not 0 (none), 1 (full) or 2 (preview)"),
                        });
                    }
                };
                Self::Subscribe {
                    max_frame_rate_hz: rate,
                    images,
                    targets: reader.flag("targets")?,
                }
            }
            kind::PING => Self::Ping {
                nonce: reader.u64("nonce")?,
            },
            kind::START_RECORDING => Self::StartRecording,
            kind::STOP_RECORDING => Self::StopRecording,
            kind::LIST_RECORDINGS => Self::ListRecordings,
            kind::OPEN_RECORDING => Self::OpenRecording {
                name: reader.string("name")?,
            },
            kind::PLAYBACK => {
                let tag = reader.u8("command")?;
                let value = i64::from_le_bytes(reader.array("value")?);
                Self::Playback(match (tag, value) {
                    (0, 0) => PlaybackCommand::Play,
                    (1, 0) => PlaybackCommand::Pause,
                    (2, sets) => PlaybackCommand::Step(sets),
                    (3, index) if index >= 0 => PlaybackCommand::Seek(index as u64),
                    (0 | 1, other) => {
                        return Err(WireError::Invalid {
                            field: "value",
                            reason: format!("{other}: play and pause take 0"),
                        });
                    }
                    (3, index) => {
                        return Err(WireError::Invalid {
                            field: "value",
                            reason: format!("seek to {index}: an index is ≥ 0"),
                        });
                    }
                    (other, _) => {
                        return Err(WireError::Invalid {
                            field: "command",
                            reason: format!(
                                "{other} is not 0 (play), 1 (pause), 2 (step) or 3 (seek)"
                            ),
                        });
                    }
                })
            }
            kind::WATCH_LIVE => Self::WatchLive,
            kind::CHANGE_SOURCE => {
                let name = reader.string("recording")?;
                Self::ChangeSource {
                    recording: (!name.is_empty()).then_some(name),
                }
            }
            other => return Err(WireError::UnknownKind { kind: other }),
        };
        reader.finish()?;
        Ok(message)
    }
}

/// The longest prefix of `text` of at most `max_bytes` bytes that ends on a
/// character boundary.
#[must_use]
pub fn truncate_utf8(text: &str, max_bytes: usize) -> &str {
    if text.len() <= max_bytes {
        return text;
    }
    let end = (0..=max_bytes)
        .rev()
        .find(|&i| text.is_char_boundary(i))
        .unwrap_or(0);
    &text[..end]
}

#[derive(Default)]
struct Writer {
    bytes: Vec<u8>,
}

impl Writer {
    fn header(&mut self, kind: u16) {
        self.bytes.extend_from_slice(&MAGIC);
        self.u16(VERSION);
        self.u16(kind);
    }

    fn u8(&mut self, value: u8) {
        self.bytes.push(value);
    }

    fn u16(&mut self, value: u16) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    fn u32(&mut self, value: u32) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    /// A `u32` count or byte length of at most `max`.
    fn length(&mut self, field: &'static str, length: usize, max: usize) -> Result<(), WireError> {
        if length > max {
            return Err(WireError::Invalid {
                field,
                reason: format!("{length} exceeds {max}"),
            });
        }
        self.u32(length as u32);
        Ok(())
    }

    /// A string cut to [`MAX_STRING_BYTES`] on a character boundary (client
    /// messages cannot fail to encode).
    fn string_cut(&mut self, text: &str) {
        let text = truncate_utf8(text, MAX_STRING_BYTES);
        self.u16(text.len() as u16);
        self.bytes(text.as_bytes());
    }

    fn u64(&mut self, value: u64) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    fn f64(&mut self, value: f64) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    fn bytes(&mut self, bytes: &[u8]) {
        self.bytes.extend_from_slice(bytes);
    }

    fn string(&mut self, field: &'static str, text: &str) -> Result<(), WireError> {
        if text.len() > MAX_STRING_BYTES {
            return Err(WireError::Invalid {
                field,
                reason: format!(
                    "{} bytes exceed the {MAX_STRING_BYTES}-byte limit",
                    text.len()
                ),
            });
        }
        self.u16(text.len() as u16);
        self.bytes(text.as_bytes());
        Ok(())
    }

    fn count(
        &mut self,
        field: &'static str,
        count: usize,
        min: usize,
        max: usize,
    ) -> Result<(), WireError> {
        if !(min..=max).contains(&count) {
            return Err(WireError::Invalid {
                field,
                reason: format!("{count} is outside {min}..={max}"),
            });
        }
        self.u8(count as u8);
        Ok(())
    }

    fn dimension(&mut self, field: &'static str, pixels: u32) -> Result<(), WireError> {
        let value = u16::try_from(pixels).map_err(|_| WireError::Invalid {
            field,
            reason: format!("{pixels} px does not fit 16 bits"),
        })?;
        self.u16(value);
        Ok(())
    }

    fn camera(&mut self, camera: &Camera) -> Result<(), WireError> {
        self.string("camera name", &camera.name)?;
        self.dimension("width_px", camera.width_px)?;
        self.dimension("height_px", camera.height_px)?;
        for value in camera.interior.to_array() {
            self.f64(value);
        }
        let isometry = &camera.world_from_camera.0;
        let q = isometry.rotation.quaternion();
        for value in [q.w, q.i, q.j, q.k] {
            self.f64(value);
        }
        for value in isometry.translation.vector.iter() {
            self.f64(*value);
        }
        Ok(())
    }

    fn frame_set(&mut self, frame_set: &FrameSet) -> Result<(), WireError> {
        self.header(kind::FRAME_SET);
        self.u64(frame_set.sequence);
        self.u64(frame_set.capture_time_us);
        self.count("image_count", frame_set.images.len(), 0, MAX_CAMERAS)?;
        for camera_image in &frame_set.images {
            self.u8(camera_image.camera_index);
            self.u8(pixel_format::GRAY8);
            self.dimension("width_px", camera_image.image.width())?;
            self.dimension("height_px", camera_image.image.height())?;
            self.bytes(camera_image.image.pixels());
        }
        Ok(())
    }

    fn preview_set(&mut self, set: &PreviewSet) -> Result<(), WireError> {
        self.header(kind::PREVIEW_SET);
        self.u64(set.sequence);
        self.u64(set.capture_time_us);
        self.count("image_count", set.images.len(), 0, MAX_CAMERAS)?;
        for image in &set.images {
            self.u8(image.camera_index);
            self.u8(pixel_format::JPEG);
            self.u8(image.downscale);
            self.dimension("width_px", image.width_px)?;
            self.dimension("height_px", image.height_px)?;
            self.length("byte_count", image.jpeg.len(), MAX_PREVIEW_BYTES)?;
            self.bytes(&image.jpeg);
        }
        Ok(())
    }

    fn target_set(&mut self, set: &TargetSet) -> Result<(), WireError> {
        self.header(kind::TARGET_SET);
        self.u64(set.sequence);
        self.u64(set.capture_time_us);
        self.count("camera_count", set.cameras.len(), 0, MAX_CAMERAS)?;
        for camera in &set.cameras {
            self.u8(camera.camera_index);
            self.length("target_count", camera.targets.len(), MAX_TARGETS_PER_CAMERA)?;
            for target in &camera.targets {
                self.f64(target.x_px);
                self.f64(target.y_px);
                self.u32(target.pixel_count);
            }
        }
        Ok(())
    }

    fn finish(self) -> Vec<u8> {
        self.bytes
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, offset: 0 }
    }

    fn take(&mut self, field: &'static str, needed: usize) -> Result<&'a [u8], WireError> {
        let available = self.bytes.len() - self.offset;
        if needed > available {
            return Err(WireError::Truncated {
                field,
                offset: self.offset,
                needed,
                available,
            });
        }
        let slice = &self.bytes[self.offset..self.offset + needed];
        self.offset += needed;
        Ok(slice)
    }

    fn array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], WireError> {
        let slice = self.take(field, N)?;
        let mut array = [0; N];
        array.copy_from_slice(slice);
        Ok(array)
    }

    fn header(&mut self) -> Result<Header, WireError> {
        let magic = self.array::<4>("magic")?;
        if magic != MAGIC {
            return Err(WireError::BadMagic { found: magic });
        }
        let version = self.u16("version")?;
        if version != VERSION {
            return Err(WireError::UnsupportedVersion { found: version });
        }
        let kind = self.u16("kind")?;
        Ok(Header { version, kind })
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, WireError> {
        Ok(self.array::<1>(field)?[0])
    }

    fn u16(&mut self, field: &'static str) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.array(field)?))
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }

    /// A `u32` count or byte length of at most `max`.
    fn length(&mut self, field: &'static str, max: usize) -> Result<usize, WireError> {
        let length = self.u32(field)? as usize;
        if length > max {
            return Err(WireError::Invalid {
                field,
                reason: format!("{length} exceeds {max}"),
            });
        }
        Ok(length)
    }

    /// Fails unless `needed` more bytes follow.
    fn ensure(&self, field: &'static str, needed: usize) -> Result<(), WireError> {
        let available = self.bytes.len() - self.offset;
        if needed > available {
            return Err(WireError::Truncated {
                field,
                offset: self.offset,
                needed,
                available,
            });
        }
        Ok(())
    }

    /// A `u8` that must be 0 or 1.
    fn flag(&mut self, field: &'static str) -> Result<bool, WireError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            other => Err(WireError::Invalid {
                field,
                reason: format!("{other} is not 0 or 1"),
            }),
        }
    }

    fn u64(&mut self, field: &'static str) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }

    fn f64(&mut self, field: &'static str) -> Result<f64, WireError> {
        let value = f64::from_le_bytes(self.array(field)?);
        if !value.is_finite() {
            return Err(WireError::Invalid {
                field,
                reason: format!("{value} is not finite"),
            });
        }
        Ok(value)
    }

    fn string(&mut self, field: &'static str) -> Result<String, WireError> {
        let length = usize::from(self.u16(field)?);
        if length > MAX_STRING_BYTES {
            return Err(WireError::Invalid {
                field,
                reason: format!("{length} bytes exceed the {MAX_STRING_BYTES}-byte limit"),
            });
        }
        let bytes = self.take(field, length)?;
        String::from_utf8(bytes.to_vec()).map_err(|error| WireError::Invalid {
            field,
            reason: format!("not UTF-8: {error}"),
        })
    }

    fn count(&mut self, field: &'static str, min: usize, max: usize) -> Result<usize, WireError> {
        let count = usize::from(self.u8(field)?);
        if !(min..=max).contains(&count) {
            return Err(WireError::Invalid {
                field,
                reason: format!("{count} is outside {min}..={max}"),
            });
        }
        Ok(count)
    }

    fn camera(&mut self) -> Result<Camera, WireError> {
        let name = self.string("camera name")?;
        let width_px = u32::from(self.u16("width_px")?);
        let height_px = u32::from(self.u16("height_px")?);
        let mut interior = [0.0; 10];
        for (value, name) in interior.iter_mut().zip(INTERIOR_PARAMETERS) {
            *value = self.f64(name)?;
        }
        let interior = Interior::from_array(interior);
        if interior.principal_distance_px <= 0.0 {
            return Err(WireError::Invalid {
                field: "c",
                reason: format!(
                    "principal distance {} is not positive",
                    interior.principal_distance_px
                ),
            });
        }
        let (w, x, y, z) = (
            self.f64("qw")?,
            self.f64("qx")?,
            self.f64("qy")?,
            self.f64("qz")?,
        );
        let quaternion = Quaternion::new(w, x, y, z);
        let norm = quaternion.norm();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(WireError::Invalid {
                field: "world_from_camera rotation",
                reason: format!("quaternion norm {norm} is not 1"),
            });
        }
        let translation = Translation3::new(self.f64("tx")?, self.f64("ty")?, self.f64("tz")?);
        Ok(Camera {
            name,
            width_px,
            height_px,
            interior,
            world_from_camera: WorldFromCamera(Isometry3::from_parts(
                translation,
                UnitQuaternion::new_unchecked(quaternion),
            )),
        })
    }

    fn camera_image(&mut self) -> Result<CameraImage, WireError> {
        let camera_index = self.u8("camera_index")?;
        let format = self.u8("pixel_format")?;
        if format != pixel_format::GRAY8 {
            return Err(WireError::Invalid {
                field: "pixel_format",
                reason: format!("{format} is not a known format (1 = 8-bit grey)"),
            });
        }
        let width_px = u32::from(self.u16("width_px")?);
        let height_px = u32::from(self.u16("height_px")?);
        let pixels = self
            .take("pixels", width_px as usize * height_px as usize)?
            .to_vec();
        let image = GrayImage::from_pixels(width_px, height_px, pixels).map_err(|error| {
            WireError::Invalid {
                field: "pixels",
                reason: error.to_string(),
            }
        })?;
        Ok(CameraImage {
            camera_index,
            image,
        })
    }

    fn preview_set(&mut self) -> Result<PreviewSet, WireError> {
        let sequence = self.u64("sequence")?;
        let capture_time_us = self.u64("capture_time_us")?;
        let image_count = self.count("image_count", 0, MAX_CAMERAS)?;
        let images = (0..image_count)
            .map(|_| self.preview_image())
            .collect::<Result<_, _>>()?;
        Ok(PreviewSet {
            sequence,
            capture_time_us,
            images,
        })
    }

    fn target_set(&mut self) -> Result<TargetSet, WireError> {
        let sequence = self.u64("sequence")?;
        let capture_time_us = self.u64("capture_time_us")?;
        let camera_count = self.count("camera_count", 0, MAX_CAMERAS)?;
        let mut cameras = Vec::with_capacity(camera_count);
        for _ in 0..camera_count {
            let camera_index = self.u8("camera_index")?;
            let count = self.length("target_count", MAX_TARGETS_PER_CAMERA)?;
            // 20 bytes a target: a count the message cannot hold is refused
            // before anything is allocated for it.
            self.ensure("targets", count * 20)?;
            let targets = (0..count)
                .map(|_| {
                    Ok(WireTarget {
                        x_px: self.f64("x_px")?,
                        y_px: self.f64("y_px")?,
                        pixel_count: self.u32("pixel_count")?,
                    })
                })
                .collect::<Result<_, WireError>>()?;
            cameras.push(CameraTargets {
                camera_index,
                targets,
            });
        }
        Ok(TargetSet {
            sequence,
            capture_time_us,
            cameras,
        })
    }

    fn recording_list(&mut self) -> Result<Vec<RecordingSummary>, WireError> {
        let count = usize::from(self.u16("count")?);
        if count > MAX_RECORDINGS_LISTED {
            return Err(WireError::Invalid {
                field: "count",
                reason: format!("{count} exceeds {MAX_RECORDINGS_LISTED}"),
            });
        }
        (0..count)
            .map(|_| {
                Ok(RecordingSummary {
                    name: self.string("name")?,
                    frame_sets: self.u64("frame_sets")?,
                    duration_s: self.f64("duration_s")?,
                    frame_rate_hz: self.f64("frame_rate_hz")?,
                    camera_count: self.u8("camera_count")?,
                })
            })
            .collect()
    }

    fn preview_image(&mut self) -> Result<PreviewImage, WireError> {
        let camera_index = self.u8("camera_index")?;
        let format = self.u8("pixel_format")?;
        if format != pixel_format::JPEG {
            return Err(WireError::Invalid {
                field: "pixel_format",
                reason: format!("{format} is not a preview format (2 = JPEG)"),
            });
        }
        let downscale = self.u8("downscale")?;
        if !(1..=MAX_PREVIEW_DOWNSCALE).contains(&downscale) {
            return Err(WireError::Invalid {
                field: "downscale",
                reason: format!("{downscale} is outside 1..={MAX_PREVIEW_DOWNSCALE}"),
            });
        }
        let width_px = u32::from(self.u16("width_px")?);
        let height_px = u32::from(self.u16("height_px")?);
        let byte_count = self.length("byte_count", MAX_PREVIEW_BYTES)?;
        let jpeg = self.take("jpeg", byte_count)?.to_vec();
        Ok(PreviewImage {
            camera_index,
            downscale,
            width_px,
            height_px,
            jpeg,
        })
    }

    fn finish(&self) -> Result<(), WireError> {
        match self.bytes.len() - self.offset {
            0 => Ok(()),
            extra => Err(WireError::TrailingBytes { extra }),
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::synth::{SynthConfig, SyntheticScene};

    fn small_scene() -> SyntheticScene {
        SyntheticScene::new(SynthConfig {
            width_px: 64,
            height_px: 48,
            ..SynthConfig::default()
        })
    }

    fn server_messages() -> Vec<ServerMessage> {
        let mut scene = small_scene();
        let images = scene.render_frame(2);
        vec![
            ServerMessage::StreamInfo(StreamInfo {
                source: "synthetic ✓".into(),
                frame_rate_hz: 25.0,
                started_unix_us: 1_765_000_000_000_000,
                cameras: scene.cameras().to_vec(),
            }),
            ServerMessage::FrameSet(FrameSet {
                sequence: 2,
                capture_time_us: 80_000,
                images: images
                    .into_iter()
                    .enumerate()
                    .map(|(i, image)| CameraImage {
                        camera_index: i as u8,
                        image,
                    })
                    .collect(),
            }),
            ServerMessage::Error {
                code: ErrorCode::UnknownKind,
                message: "no".into(),
            },
            ServerMessage::Error {
                code: ErrorCode::Other(77),
                message: String::new(),
            },
            ServerMessage::Pong { nonce: u64::MAX },
            ServerMessage::RecordingStatus {
                recording: true,
                frame_sets_written: 1234,
                frame_sets_lost: 0,
                directory: "/tmp/recordings/rec-1".into(),
            },
            ServerMessage::Error {
                code: ErrorCode::Forbidden,
                message: "viewers may not record".into(),
            },
            ServerMessage::PreviewSet(PreviewSet {
                sequence: 9,
                capture_time_us: 360_000,
                images: vec![PreviewImage {
                    camera_index: 1,
                    downscale: 2,
                    width_px: 32,
                    height_px: 24,
                    jpeg: vec![0xff, 0xd8, 0xff, 0xd9],
                }],
            }),
            ServerMessage::TargetSet(TargetSet {
                sequence: 9,
                capture_time_us: 360_000,
                cameras: vec![
                    CameraTargets {
                        camera_index: 0,
                        targets: vec![WireTarget {
                            x_px: 12.25,
                            y_px: 40.125,
                            pixel_count: 31,
                        }],
                    },
                    CameraTargets {
                        camera_index: 2,
                        targets: vec![],
                    },
                ],
            }),
            ServerMessage::RecordingList(vec![RecordingSummary {
                name: "rec-1765000000".into(),
                frame_sets: 250,
                duration_s: 9.96,
                frame_rate_hz: 25.0,
                camera_count: 3,
            }]),
            ServerMessage::RecordingList(vec![]),
            ServerMessage::PlaybackStatus {
                name: "rec-1".into(),
                position: 17,
                frame_sets: 250,
                playing: false,
            },
        ]
    }

    #[test]
    fn server_messages_round_trip() {
        for message in server_messages() {
            let bytes = message.encode().expect("encodable");
            let decoded = ServerMessage::decode(&bytes).expect("decodable");
            match (&message, &decoded) {
                (ServerMessage::StreamInfo(a), ServerMessage::StreamInfo(b)) => {
                    assert_eq!(a.source, b.source);
                    for (ca, cb) in a.cameras.iter().zip(&b.cameras) {
                        assert_eq!(ca.name, cb.name);
                        let error = ca.world_from_camera.0.inverse() * cb.world_from_camera.0;
                        assert!(error.translation.vector.norm() < 1e-12);
                        assert!(error.rotation.angle() < 1e-12);
                    }
                }
                _ => assert_eq!(message, decoded),
            }
        }
    }

    #[test]
    fn a_frame_set_encodes_alone_as_in_its_message() {
        for message in server_messages() {
            if let ServerMessage::FrameSet(set) = &message {
                assert_eq!(set.encode(), message.encode());
            }
        }
    }

    #[test]
    fn a_frame_sets_header_is_read_without_its_images() {
        for message in server_messages() {
            let bytes = message.encode().expect("encodable");
            let peeked = ServerMessage::peek_frame_set(&bytes).expect("peeks");
            match message {
                ServerMessage::FrameSet(set) => {
                    assert_eq!(peeked, Some((set.sequence, set.capture_time_us)));
                }
                _ => assert_eq!(peeked, None),
            }
        }
        assert!(ServerMessage::peek_frame_set(&[1, 2, 3]).is_err());
    }

    #[test]
    fn client_messages_round_trip() {
        for message in [
            ClientMessage::subscribe_all(12.5),
            ClientMessage::Subscribe {
                max_frame_rate_hz: 0.0,
                images: ImageDelivery::Preview {
                    downscale: 4,
                    jpeg_quality: 70,
                },
                targets: true,
            },
            ClientMessage::Subscribe {
                max_frame_rate_hz: 5.0,
                images: ImageDelivery::None,
                targets: true,
            },
            ClientMessage::Ping { nonce: 7 },
            ClientMessage::StartRecording,
            ClientMessage::StopRecording,
            ClientMessage::ListRecordings,
            ClientMessage::OpenRecording {
                name: "rec-1765000000".into(),
            },
            ClientMessage::Playback(PlaybackCommand::Play),
            ClientMessage::Playback(PlaybackCommand::Pause),
            ClientMessage::Playback(PlaybackCommand::Step(-3)),
            ClientMessage::Playback(PlaybackCommand::Seek(120)),
            ClientMessage::WatchLive,
            ClientMessage::ChangeSource { recording: None },
            ClientMessage::ChangeSource {
                recording: Some("rec-2".into()),
            },
        ] {
            assert_eq!(ClientMessage::decode(&message.encode()), Ok(message));
        }
    }

    #[test]
    fn bad_subscriptions_and_playback_commands_are_named() {
        let preview = |downscale, jpeg_quality| {
            ClientMessage::Subscribe {
                max_frame_rate_hz: 0.0,
                images: ImageDelivery::Preview {
                    downscale,
                    jpeg_quality,
                },
                targets: false,
            }
            .encode()
        };
        for (bytes, field) in [
            (preview(0, 80), "downscale"),
            (preview(MAX_PREVIEW_DOWNSCALE + 1, 80), "downscale"),
            (preview(2, 0), "jpeg_quality"),
            (preview(2, 101), "jpeg_quality"),
        ] {
            assert!(
                matches!(ClientMessage::decode(&bytes), Err(WireError::Invalid { field: f, .. }) if f == field),
                "{field}"
            );
        }
        let mut bytes = ClientMessage::subscribe_all(0.0).encode();
        bytes[12] = 3;
        assert!(matches!(
            ClientMessage::decode(&bytes),
            Err(WireError::Invalid {
                field: "images",
                ..
            })
        ));
        let mut bytes = ClientMessage::Playback(PlaybackCommand::Seek(1)).encode();
        bytes[9..17].copy_from_slice(&(-1_i64).to_le_bytes());
        assert!(matches!(
            ClientMessage::decode(&bytes),
            Err(WireError::Invalid { field: "value", .. })
        ));
        bytes[8] = 9;
        assert!(matches!(
            ClientMessage::decode(&bytes),
            Err(WireError::Invalid {
                field: "command",
                ..
            })
        ));
    }

    #[test]
    fn a_target_count_the_message_cannot_hold_is_refused_before_allocating() {
        let mut bytes = ServerMessage::TargetSet(TargetSet {
            sequence: 0,
            capture_time_us: 0,
            cameras: vec![CameraTargets {
                camera_index: 0,
                targets: vec![],
            }],
        })
        .encode()
        .expect("encodable");
        let count_at = bytes.len() - 4;
        bytes[count_at..].copy_from_slice(&60_000_u32.to_le_bytes());
        assert!(matches!(
            ServerMessage::decode(&bytes),
            Err(WireError::Truncated {
                field: "targets",
                ..
            })
        ));
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        for message in server_messages() {
            let bytes = message.encode().expect("encodable");
            for length in 0..bytes.len() {
                assert!(
                    ServerMessage::decode(&bytes[..length]).is_err(),
                    "prefix {length}"
                );
            }
        }
        let ping = ClientMessage::Ping { nonce: 1 }.encode();
        for length in 0..ping.len() {
            assert!(matches!(
                ClientMessage::decode(&ping[..length]),
                Err(WireError::Truncated { .. })
            ));
        }
    }

    #[test]
    fn header_problems_are_named() {
        let mut bytes = ClientMessage::Ping { nonce: 1 }.encode();
        bytes[0] = b'X';
        assert!(matches!(
            ClientMessage::decode(&bytes),
            Err(WireError::BadMagic { .. })
        ));

        let mut bytes = ClientMessage::Ping { nonce: 1 }.encode();
        bytes[4..6].copy_from_slice(&9_u16.to_le_bytes());
        let error = ClientMessage::decode(&bytes).expect_err("version 9");
        assert_eq!(error, WireError::UnsupportedVersion { found: 9 });
        assert_eq!(error.code(), ErrorCode::UnsupportedVersion);

        let mut bytes = ClientMessage::Ping { nonce: 1 }.encode();
        bytes[6..8].copy_from_slice(&0x0fff_u16.to_le_bytes());
        assert_eq!(
            ClientMessage::decode(&bytes),
            Err(WireError::UnknownKind { kind: 0x0fff })
        );

        // Server kinds are unknown to the server's decoder and vice versa.
        let pong = ServerMessage::Pong { nonce: 3 }
            .encode()
            .expect("encodable");
        assert!(matches!(
            ClientMessage::decode(&pong),
            Err(WireError::UnknownKind { .. })
        ));

        let mut bytes = ClientMessage::Ping { nonce: 1 }.encode();
        bytes.push(0);
        assert_eq!(
            ClientMessage::decode(&bytes),
            Err(WireError::TrailingBytes { extra: 1 })
        );
    }

    #[test]
    fn invalid_values_are_rejected() {
        let mut bytes = ClientMessage::subscribe_all(1.0).encode();
        bytes[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(matches!(
            ClientMessage::decode(&bytes),
            Err(WireError::Invalid { .. })
        ));

        let too_long = ServerMessage::StreamInfo(StreamInfo {
            source: "x".repeat(MAX_STRING_BYTES + 1),
            frame_rate_hz: 25.0,
            started_unix_us: 1_765_000_000_000_000,
            cameras: small_scene().cameras().to_vec(),
        });
        assert!(matches!(
            too_long.encode(),
            Err(WireError::Invalid {
                field: "source",
                ..
            })
        ));

        let no_cameras = ServerMessage::StreamInfo(StreamInfo {
            source: String::new(),
            frame_rate_hz: 25.0,
            started_unix_us: 1_765_000_000_000_000,
            cameras: vec![],
        });
        assert!(no_cameras.encode().is_err());
    }

    #[test]
    fn long_error_messages_are_cut_on_a_character_boundary() {
        let message = ServerMessage::Error {
            code: ErrorCode::Malformed,
            message: "é".repeat(600),
        };
        let bytes = message.encode().expect("encodable");
        let ServerMessage::Error { message, .. } = ServerMessage::decode(&bytes).expect("ok")
        else {
            panic!("decoded another kind");
        };
        assert_eq!(message.len(), MAX_STRING_BYTES);
    }

    #[test]
    fn a_default_triplet_has_the_documented_size() {
        let mut scene = SyntheticScene::new(SynthConfig::default());
        let images = scene.render_frame(0);
        let frame_set = ServerMessage::FrameSet(FrameSet {
            sequence: 0,
            capture_time_us: 0,
            images: images
                .into_iter()
                .enumerate()
                .map(|(i, image)| CameraImage {
                    camera_index: i as u8,
                    image,
                })
                .collect(),
        });
        let bytes = frame_set.encode().expect("encodable");
        assert_eq!(bytes.len(), HEADER_BYTES + 8 + 8 + 1 + 3 * (6 + 768 * 576));
    }

    /// The messages the specification's examples show, by the name each
    /// example gives.
    #[allow(
        clippy::too_many_lines,
        reason = "one value per message kind, as the spec lists them"
    )]
    fn spec_messages() -> Vec<(&'static str, Vec<u8>)> {
        let camera = Camera {
            name: "c0".into(),
            width_px: 4,
            height_px: 2,
            interior: Interior::pinhole(800.0, nalgebra::Point2::new(2.0, 1.0)),
            world_from_camera: WorldFromCamera(Isometry3::identity()),
        };
        let image =
            GrayImage::from_pixels(2, 2, vec![0, 64, 128, 255]).unwrap_or_else(|e| panic!("{e}"));
        let server = [
            (
                "StreamInfo",
                ServerMessage::StreamInfo(StreamInfo {
                    source: "synthetic".into(),
                    frame_rate_hz: 25.0,
                    started_unix_us: 1_765_000_000_000_000,
                    cameras: vec![camera],
                }),
            ),
            (
                "FrameSet",
                ServerMessage::FrameSet(FrameSet {
                    sequence: 2,
                    capture_time_us: 80_000,
                    images: vec![CameraImage {
                        camera_index: 0,
                        image,
                    }],
                }),
            ),
            (
                "Error",
                ServerMessage::Error {
                    code: ErrorCode::UnknownKind,
                    message: "no".into(),
                },
            ),
            ("Pong", ServerMessage::Pong { nonce: 1 }),
            (
                "RecordingStatus",
                ServerMessage::RecordingStatus {
                    recording: true,
                    frame_sets_written: 12,
                    frame_sets_lost: 0,
                    directory: "rec-1".into(),
                },
            ),
            (
                "PreviewSet",
                ServerMessage::PreviewSet(PreviewSet {
                    sequence: 9,
                    capture_time_us: 360_000,
                    images: vec![PreviewImage {
                        camera_index: 1,
                        downscale: 2,
                        width_px: 2,
                        height_px: 1,
                        jpeg: vec![0xff, 0xd8, 0xff, 0xd9],
                    }],
                }),
            ),
            (
                "TargetSet",
                ServerMessage::TargetSet(TargetSet {
                    sequence: 9,
                    capture_time_us: 360_000,
                    cameras: vec![CameraTargets {
                        camera_index: 0,
                        targets: vec![WireTarget {
                            x_px: 10.5,
                            y_px: 20.25,
                            pixel_count: 7,
                        }],
                    }],
                }),
            ),
            (
                "RecordingList",
                ServerMessage::RecordingList(vec![RecordingSummary {
                    name: "rec-1".into(),
                    frame_sets: 90,
                    duration_s: 3.6,
                    frame_rate_hz: 25.0,
                    camera_count: 3,
                }]),
            ),
            (
                "PlaybackStatus",
                ServerMessage::PlaybackStatus {
                    name: "rec-1".into(),
                    position: 4,
                    frame_sets: 90,
                    playing: true,
                },
            ),
        ];
        let client = [
            (
                "Subscribe",
                ClientMessage::Subscribe {
                    max_frame_rate_hz: 0.0,
                    images: ImageDelivery::Preview {
                        downscale: 4,
                        jpeg_quality: 70,
                    },
                    targets: true,
                },
            ),
            ("Ping", ClientMessage::Ping { nonce: 7 }),
            ("StartRecording", ClientMessage::StartRecording),
            ("StopRecording", ClientMessage::StopRecording),
            ("ListRecordings", ClientMessage::ListRecordings),
            (
                "OpenRecording",
                ClientMessage::OpenRecording {
                    name: "rec-1".into(),
                },
            ),
            (
                "Playback",
                ClientMessage::Playback(PlaybackCommand::Step(-2)),
            ),
            ("WatchLive", ClientMessage::WatchLive),
            (
                "ChangeSource",
                ClientMessage::ChangeSource {
                    recording: Some("rec-1".into()),
                },
            ),
        ];
        let mut all: Vec<(&'static str, Vec<u8>)> = server
            .into_iter()
            .map(|(name, message)| {
                let bytes = message.encode().unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!(
                    ServerMessage::decode(&bytes).as_ref(),
                    Ok(&message),
                    "{name}"
                );
                (name, bytes)
            })
            .collect();
        all.extend(client.into_iter().map(|(name, message)| {
            let bytes = message.encode();
            assert_eq!(
                ClientMessage::decode(&bytes).as_ref(),
                Ok(&message),
                "{name}"
            );
            (name, bytes)
        }));
        all
    }

    /// The examples of this module's documentation: per "Example `NAME`",
    /// the bytes of the hex block that follows it.
    fn spec_examples() -> Vec<(String, Vec<u8>)> {
        let mut examples: Vec<(String, Vec<u8>)> = Vec::new();
        let mut in_block = false;
        for line in include_str!("wire.rs").lines() {
            let Some(doc) = line.strip_prefix("//!") else {
                continue;
            };
            let doc = doc.trim();
            if let Some(rest) = doc.strip_prefix("Example `") {
                let name = rest.split('`').next().unwrap_or_default();
                examples.push((name.to_owned(), Vec::new()));
            } else if doc.starts_with("```") {
                in_block = !in_block && !examples.is_empty();
            } else if in_block && let Some((_, bytes)) = examples.last_mut() {
                for hex in doc.split_whitespace() {
                    bytes
                        .push(u8::from_str_radix(hex, 16).unwrap_or_else(|e| panic!("{hex}: {e}")));
                }
            }
        }
        examples
    }

    #[test]
    fn the_specs_examples_are_the_codecs_bytes() {
        let messages = spec_messages();
        let examples = spec_examples();
        if std::env::var_os("BODYCAP_PRINT_WIRE_EXAMPLES").is_some() {
            for (name, bytes) in &messages {
                println!("{name}");
                for row in bytes.chunks(16) {
                    let hex: Vec<String> = row.iter().map(|b| format!("{b:02x}")).collect();
                    println!("{}", hex.join(" "));
                }
            }
        }
        assert_eq!(
            examples.len(),
            messages.len(),
            "one example per message kind"
        );
        for ((name, bytes), (example_name, example)) in messages.iter().zip(&examples) {
            assert_eq!(name, example_name, "examples in the order of the kinds");
            assert_eq!(
                bytes, example,
                "{name}: the spec's bytes differ from the codec's"
            );
        }
        // Every kind has its example.
        let kinds: std::collections::BTreeSet<u16> = messages
            .iter()
            .map(|(_, bytes)| u16::from_le_bytes([bytes[6], bytes[7]]))
            .collect();
        assert_eq!(kinds.len(), messages.len());
    }
}
