//! Target detection: high-pass filter, threshold, connected regions, centroid
//! (section 2.3 of the paper).
//!
//! Retro-reflective targets are small bright blobs on a darker, uneven
//! background. Detection subtracts a local mean (a box high-pass), then grows
//! regions from local maxima above a grey threshold and reports each region's
//! intensity-weighted centroid.
//!
//! ## OpenPTV-compatible mode
//!
//! [`openptv_highpass`] and [`detect_openptv`] reproduce OpenPTV 0.3.2
//! (`preprocess_image` with `lowpass_dim = 25`, then `target_recognition` after
//! H.-G. Maas, 1990) exactly, integer arithmetic included:
//!
//! - **High-pass**: a box mean `B` of side `n = 2·25 + 1` is subtracted,
//!   `hp = max(image − B, 0)`. Rows first: at column `j` the half-width is
//!   `h = min(25, distance to the nearer edge)`, `R = ⌊S · n / (2h + 1)⌋` with
//!   `S` the sum over `j − h … j + h`. Then columns over `R`: `C` sums rows
//!   `i − h … i + h` and `B = ⌊⌊C / n⌋ / (2h + 1)⌋`, except that near the bottom
//!   edge OpenPTV divides by `2h + 3` (its own quirk, kept for parity).
//! - **Peaks** are scanned in row-major order over rows `1 … H − 2` and columns
//!   `1 … W − 2` on a working copy `M` of `hp` whose accepted pixels are zeroed
//!   at once: a peak is `M(p) > thr` and `M(p) ≥` each of its 8 neighbours.
//! - **Growth** (4-connected, inside the same area): a neighbour `p` of an
//!   accepted pixel `q` joins when `M(p) > thr`, `hp(p) ≤ hp(q) + disco` and
//!   every 4-neighbour of `p` has `hp ≤ hp(q) + disco`.
//! - **Filters**: pixel count and extents within their inclusive limits,
//!   `Σ hp > sumg_min`.
//! - **Position**: `x = Σ j · (hp − thr) / Σ (hp − thr)`, likewise `y`, in this
//!   crate's image coordinates (OpenPTV reports these plus ½).
//!
//! [`write_openptv_targets`] and [`read_openptv_targets`] handle OpenPTV's
//! `_targets` text files.

mod detector;
mod openptv;
mod regions;
mod target;

pub use detector::{DetectConfig, Detector, detect};
pub use openptv::{
    OPENPTV_HIGHPASS_HALF_WIDTH_PX, OpenPtvFileError, OpenPtvTargetParams, detect_openptv,
    openptv_highpass, read_openptv_targets, write_openptv_targets,
};
pub use target::{Field, Target};
