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

mod format;
mod read;
mod write;

pub use format::C3dError;
pub use read::read_c3d;
pub use write::write_c3d;
