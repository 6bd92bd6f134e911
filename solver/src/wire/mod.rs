#![doc = include_str!("spec.md")]

use thiserror::Error;

use crate::camera::Camera;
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
            kind::FRAME_SET => Self::FrameSet(reader.frame_set()?),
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

mod codec;
#[cfg(test)]
mod tests;

use codec::{Reader, Writer};
