//! What the reader and the writer share: the block size, the parameter
//! layout, the processor types and the errors.

use thiserror::Error;

/// A C3D block, bytes.
pub(super) const BLOCK_BYTES: usize = 512;

/// Byte 2 of the header and of the parameter section.
pub(super) const KEY: u8 = 0x50;

/// How a file's numbers are stored: its processor type, byte 4 of the
/// parameter section.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub(super) enum Processor {
    Intel = 84,
    Dec = 85,
    Mips = 86,
}

impl Processor {
    /// The processor of type byte `code`, or `None` for another byte.
    pub(super) fn from_code(code: u8) -> Option<Self> {
        [Self::Intel, Self::Dec, Self::Mips]
            .into_iter()
            .find(|processor| *processor as u8 == code)
    }
}

/// A label or description list's entries per parameter (its count is one
/// `u8` dimension); more go in `LABELS2`, `LABELS3`, …
pub(super) const ENTRIES_PER_PARAMETER: usize = 255;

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
