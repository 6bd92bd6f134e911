//! The stereo stage's settings and what can go wrong in it.

use thiserror::Error;

/// Settings of the correlation. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoConfig {
    /// Side of the square correlation window, pixels (odd, ≥ 3).
    pub window_px: usize,
    /// Smallest standard deviation of the grey levels in a left window for
    /// it to be matched (flat background and shadow carry no match).
    pub min_texture_grey: f64,
    /// Smallest correlation of the integer match that the least-squares
    /// matching refines.
    pub seed_min_correlation: f64,
    /// Smallest correlation of an accepted match, after least-squares
    /// matching has warped the right window onto the left.
    pub min_correlation: f64,
    /// Side of the window at half resolution, where the coarse shift that
    /// seeds the fine search is found, pixels of the halved image (odd, ≥ 3).
    pub coarse_window_px: usize,
    /// Smallest correlation of a coarse (half-resolution) match that seeds
    /// the fine search.
    pub coarse_min_correlation: f64,
    /// Half width of the fine search around the coarse shift, pixels.
    pub refine_radius_px: usize,
    /// Largest difference of the left-to-right and right-to-left shifts,
    /// pixels.
    pub max_left_right_px: f64,
    /// Error of the sub-pixel interpolation itself, pixels (added to the
    /// noise's in quadrature).
    pub subpixel_floor_px: f64,
    /// Match every `step`-th pixel of every `step`-th row (1: all).
    pub step_px: usize,
}

impl Default for StereoConfig {
    fn default() -> Self {
        Self {
            window_px: 7,
            min_texture_grey: 6.0,
            seed_min_correlation: 0.7,
            min_correlation: 0.9,
            coarse_window_px: 5,
            coarse_min_correlation: 0.6,
            refine_radius_px: 2,
            max_left_right_px: 1.0,
            subpixel_floor_px: 0.1,
            step_px: 1,
        }
    }
}

/// Why a pair could not be matched.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum StereoError {
    /// The two cameras have one projection centre: no baseline.
    #[error("the two cameras have the same projection centre: stereo needs a baseline")]
    CoincidentCentres,
    /// The cameras look along their baseline.
    #[error("the cameras look along their baseline: the pair cannot be rectified")]
    AlongTheBaseline,
    /// One camera turns too far from the other's view for one image plane.
    #[error(
        "camera {camera:?} converges too strongly with the other to be rectified onto one plane"
    )]
    TooConvergent {
        /// The camera's name.
        camera: String,
    },
    /// An image does not have its camera's size.
    #[error(
        "the image of camera {camera:?} is {found:?} pixels, its calibration says {expected:?}"
    )]
    ImageSize {
        /// The camera's name.
        camera: String,
        /// Its calibrated size.
        expected: (u32, u32),
        /// The image's.
        found: (u32, u32),
    },
    /// A side other than 0 (`a`) or 1 (`b`).
    #[error("a pair has sides 0 and 1, not {side}")]
    NoSuchSide {
        /// The side asked for.
        side: usize,
    },
    /// The rectified images have different heights.
    #[error("the rectified images have {left} and {right} rows")]
    RowsDiffer {
        /// The left's rows.
        left: usize,
        /// The right's rows.
        right: usize,
    },
    /// A depth range that is empty or behind the cameras.
    #[error("the depth range {near_m} m to {far_m} m is not an interval in front of the cameras")]
    DepthRange {
        /// Nearest depth, metres.
        near_m: f64,
        /// Farthest depth, metres.
        far_m: f64,
    },
    /// A setting out of its range.
    #[error("stereo setting {name} = {value} is out of range: {why}")]
    Setting {
        /// The field of [`StereoConfig`].
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
}

impl StereoConfig {
    pub(super) fn validate(&self) -> Result<(), StereoError> {
        let setting = |name, value: f64, why| Err(StereoError::Setting { name, value, why });
        for (name, window) in [
            ("window_px", self.window_px),
            ("coarse_window_px", self.coarse_window_px),
        ] {
            if window < 3 || window % 2 == 0 {
                return setting(name, window as f64, "an odd number ≥ 3");
            }
        }
        if !(self.min_correlation > 0.0 && self.min_correlation < 1.0) {
            return setting("min_correlation", self.min_correlation, "between 0 and 1");
        }
        if !(self.coarse_min_correlation > -1.0 && self.coarse_min_correlation < 1.0) {
            return setting(
                "coarse_min_correlation",
                self.coarse_min_correlation,
                "between −1 and 1",
            );
        }
        if !(self.max_left_right_px >= 0.0 && self.subpixel_floor_px >= 0.0) {
            return setting(
                "max_left_right_px / subpixel_floor_px",
                self.max_left_right_px.min(self.subpixel_floor_px),
                "≥ 0",
            );
        }
        Ok(())
    }
}
