//! The offline commands of `bodycap`, one module each; `main.rs` parses the
//! arguments and calls them.

pub mod board;
pub mod calibrate;
pub mod compare;
pub mod convert;
pub mod detect;
pub mod fit;
pub mod import;
pub mod reconstruct;
pub mod synth;
