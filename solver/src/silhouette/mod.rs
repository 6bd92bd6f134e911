//! Silhouettes (section 3 of the paper): where the body's outline is in each
//! image. The automatic start is background subtraction ([`foreground`]):
//! the pixels that differ from an image of the empty scene.

pub mod contour;
pub mod foreground;
pub mod snake;

pub use foreground::{ForegroundConfig, SilhouetteError, foreground};
