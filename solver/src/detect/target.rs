//! One detected target and the lines of the frame it was found on.

use nalgebra::Point2;

/// One detected target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// Centroid, image coordinates (pixels; `(0, 0)` is the centre of the
    /// top-left pixel).
    pub position_px: Point2<f64>,
    /// Number of pixels in the region.
    pub pixel_count: u32,
    /// Width of the region's bounding box, pixels.
    pub extent_x_px: u32,
    /// Height of the region's bounding box, pixels.
    pub extent_y_px: u32,
    /// Sum of the high-passed grey values over the region.
    pub sum_grey: u32,
    /// Which lines of the frame the target was found on.
    pub field: Field,
}

/// The lines an image was taken from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Field {
    /// A whole (progressive) frame.
    #[default]
    Frame,
    /// The even lines 0, 2, 4 … of an interlaced frame.
    Even,
    /// The odd lines 1, 3, 5 … of an interlaced frame.
    Odd,
}
