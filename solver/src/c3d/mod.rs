//! C3D marker files — the binary format of Vicon, Qualisys, Motion Analysis,
//! Codamotion and most biomechanics labs — read and written after the
//! C3D.org specification ("The C3D File Format: A Technical User Guide").
//!
//! # The format
//!
//! A file is a run of 512-byte blocks, numbered from 1:
//!
//! - **Header** (block 1), 16-bit words: byte 1 is the parameter section's
//!   block; word 2 the points per frame; word 3 the analog values per frame
//!   (channels × samples per frame); words 4 and 5 the first and last frame
//!   (1-based, so at most 65 535 frames); words 7–8 the scale (a float, its
//!   sign the data's type); word 9 the data section's block; word 10 the
//!   analog samples per frame; words 11–12 the frame rate (a float). The
//!   header repeats what the parameters say, in fewer bits.
//! - **Parameter section**: 4 bytes (its first block, the key `0x50`, its
//!   block count — often wrong — and the processor type), then records.
//!   Each record: the name's length (`i8`, negative when locked; 0 ends the
//!   section), an id (`i8`: negative for a group, positive for a parameter
//!   of the group with that id), the name, a `u16` offset from that word to
//!   the next record (0: this is the last), then a group's description, or
//!   a parameter's type (`−1` char, `1` byte, `2` `i16`, `4` float), its
//!   dimension count (0 for a scalar) and dimensions (`u8` each, first
//!   varying fastest), its data, and its description. A label list of more
//!   than 255 entries continues in `LABELS2`, `LABELS3`, …
//! - **Data section** (from `POINT:DATA_START`): per frame, per point `x`,
//!   `y`, `z` and a residual word, then the frame's analog values (samples
//!   per frame × channels). Where `POINT:SCALE` is negative every value is
//!   a float in `POINT:UNITS`; where positive an `i16` times the scale, and
//!   the residual word's high byte is a camera mask, its low byte the
//!   residual. A negative residual word marks a point not seen.
//! - **Processor types** (byte 4 of the parameter section): 84 Intel
//!   (little-endian, IEEE floats), 85 DEC (little-endian integers, VAX
//!   F-floats: IEEE's bits with the 16-bit halves swapped, a quarter of
//!   IEEE's value), 86 MIPS (big-endian, IEEE). Every number in the file,
//!   the header's included, is in that format.
//!
//! # Here
//!
//! [`read_c3d`] reads the `POINT` data — labels, rate, units, per frame each
//! point's position — and steps over analog data, force plates, events and
//! any other group. Parameters win over the header (`POINT:USED`, `SCALE`,
//! `RATE`; a zero-length one counts as absent), except where readers take
//! the header first: the data section's block (word 9, else
//! `POINT:DATA_START`) and the frame count (words 4–5; past 16 bits, or
//! where those are no count, `TRIAL:ACTUAL_START_FIELD`..`ACTUAL_END_FIELD`
//! or `POINT:FRAMES`). Every count is checked against the bytes there
//! before anything is allocated, so hostile bytes give a [`C3dError`]
//! naming the section, parameter or frame, never a panic. A point counts as missing
//! where its residual word is negative or where it is exactly at the origin
//! (how several exporters write a gap). Positions come back in metres in the
//! file's own axes, as [`crate::trc::read_trc`] gives them; most C3D files
//! are `z` up, like this crate's world
//! ([`crate::trc::MarkerTrajectories::to_world`] turns a `y`-up file).
//!
//! [`write_c3d`] writes Intel, float data in millimetres, with the
//! parameters readers look for (`POINT:USED`, `FRAMES`, `SCALE`, `RATE`,
//! `DATA_START`, `UNITS`, `LABELS…`, `DESCRIPTIONS…`; `ANALOG:USED` 0;
//! `TRIAL:ACTUAL_START_FIELD`/`END_FIELD`).

mod read;
mod write;

pub use read::read_c3d;
pub use write::write_c3d;

use thiserror::Error;

/// A C3D block, bytes.
const BLOCK_BYTES: usize = 512;
/// Byte 2 of the header and of the parameter section.
const KEY: u8 = 0x50;

/// How a file's numbers are stored: its processor type, byte 4 of the
/// parameter section.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
enum Processor {
    Intel = 84,
    Dec = 85,
    Mips = 86,
}

impl Processor {
    /// The processor of type byte `code`, or `None` for another byte.
    fn from_code(code: u8) -> Option<Self> {
        [Self::Intel, Self::Dec, Self::Mips]
            .into_iter()
            .find(|processor| *processor as u8 == code)
    }
}

/// A label or description list's entries per parameter (its count is one
/// `u8` dimension); more go in `LABELS2`, `LABELS3`, …
const ENTRIES_PER_PARAMETER: usize = 255;

/// Why a C3D file could not be read or written.
#[derive(Debug, Error, PartialEq)]
pub enum C3dError {
    /// Fewer bytes than the header.
    #[error("C3D: {bytes} bytes, shorter than the 512-byte header")]
    TooShort {
        /// The file's length.
        bytes: usize,
    },
    /// The header's first byte does not point at a parameter section.
    #[error(
        "C3D header: the parameter section's block {block} is not after the header and inside the file ({blocks} blocks)"
    )]
    ParameterBlock {
        /// Header byte 1.
        block: u8,
        /// Blocks in the file (the last may be partial).
        blocks: usize,
    },
    /// An unknown processor type.
    #[error(
        "C3D parameter section: processor type {0}: expected 84 (Intel), 85 (DEC) or 86 (MIPS)"
    )]
    Processor(u8),
    /// A parameter the reader needs is malformed.
    #[error("C3D parameter {name}: {reason}")]
    Parameter {
        /// `GROUP:NAME`.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// Neither the header nor `POINT:DATA_START` points at a data section.
    #[error(
        "C3D: the data section's block {block} is not after the parameters (block {parameter_block}) and inside the file ({blocks} blocks)"
    )]
    DataStart {
        /// Header word 9, or `POINT:DATA_START` where that word is unusable.
        block: usize,
        /// The parameter section's block.
        parameter_block: usize,
        /// Blocks in the file (the last may be partial).
        blocks: usize,
    },
    /// No points per frame.
    #[error("C3D: no 3D points (POINT:USED and header word 2 are 0)")]
    NoPoints,
    /// A scale of 0 or not a number.
    #[error(
        "C3D: POINT:SCALE {0} is neither a positive (integer data) nor a negative (float data) number"
    )]
    Scale(f32),
    /// No frame count the header or parameters agree on.
    #[error(
        "C3D: no frame count: header frames {first}..={last}, and no TRIAL:ACTUAL_END_FIELD or POINT:FRAMES"
    )]
    FrameCount {
        /// Header word 4.
        first: u16,
        /// Header word 5.
        last: u16,
    },
    /// The data section ends before its last frame.
    #[error(
        "C3D data section: frame {frame} of {frames} ({frame_bytes} bytes each) runs past the end of the file ({available} bytes of data)"
    )]
    Truncated {
        /// The first frame that is cut off, 1-based.
        frame: usize,
        /// Frames the file says it holds.
        frames: usize,
        /// Bytes per frame: points and analog values.
        frame_bytes: usize,
        /// Bytes from the data section's start to the end of the file.
        available: usize,
    },
    /// Points in units other than mm, cm or m.
    #[error("C3D: POINT:UNITS {0:?}: expected mm, cm or m")]
    Units(String),
    /// No frame rate for the points.
    #[error("C3D: POINT:RATE {0} is not a positive frame rate")]
    Rate(f32),
    /// Fewer labels than points.
    #[error("C3D: {points} points but {labels} POINT:LABELS")]
    Labels {
        /// Points per frame.
        points: usize,
        /// Labels given.
        labels: usize,
    },
    /// More markers than one file holds.
    #[error("C3D: {0} markers: at most 65535 (a 16-bit count)")]
    TooManyMarkers(usize),
    /// More frames than one file holds.
    #[error("C3D: {0} frames: at most 4294967295 (TRIAL:ACTUAL_END_FIELD's 32 bits)")]
    TooManyFrames(usize),
    /// A label longer than a label list's width holds.
    #[error("C3D: the label {label:?} is {bytes} bytes: at most 255")]
    LabelTooLong {
        /// The label.
        label: String,
        /// Its length in bytes.
        bytes: usize,
    },
    /// Labels that overflow the parameter section.
    #[error(
        "C3D: {markers} labels need {blocks} parameter blocks: at most 255 (shorter names would fit)"
    )]
    ParametersTooLarge {
        /// Markers.
        markers: usize,
        /// Blocks the parameters would take.
        blocks: usize,
    },
}
