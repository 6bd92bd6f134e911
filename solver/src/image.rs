//! 8-bit grey images.
//!
//! Pixel `(x, y)` is stored at `pixels[y * width + x]`; `x` grows to the right,
//! `y` downwards, and the centre of the top-left pixel is image coordinate
//! `(0, 0)` (see [`crate::camera`] for the image coordinate convention).

use thiserror::Error;

/// Errors building an image from raw parts.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum ImageError {
    /// The pixel buffer does not hold `width × height` bytes.
    #[error("image of {width}×{height} px needs {expected} bytes, got {actual}")]
    SizeMismatch {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// `width × height`.
        expected: usize,
        /// Length of the buffer given.
        actual: usize,
    },
}

/// A row-major `width × height` buffer of values, no padding between rows:
/// what [`GrayImage`] and [`Mask`] hold.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Grid<T> {
    width: u32,
    height: u32,
    values: Vec<T>,
}

impl<T: Clone> Grid<T> {
    fn filled(width: u32, height: u32, value: T) -> Self {
        Self {
            width,
            height,
            values: vec![value; width as usize * height as usize],
        }
    }
}

impl<T> Grid<T> {
    /// The grid of `values`, which must be exactly `width × height`.
    fn new(width: u32, height: u32, values: Vec<T>) -> Result<Self, ImageError> {
        let expected = width as usize * height as usize;
        if values.len() != expected {
            return Err(ImageError::SizeMismatch {
                width,
                height,
                expected,
                actual: values.len(),
            });
        }
        Ok(Self {
            width,
            height,
            values,
        })
    }

    /// The value at `(x, y)`, or `None` outside the grid.
    fn get(&self, x: u32, y: u32) -> Option<&T> {
        (x < self.width && y < self.height)
            .then(|| &self.values[y as usize * self.width as usize + x as usize])
    }
}

/// `width()` and `height()` of a type that holds its pixels in a [`Grid`]
/// named `grid`.
macro_rules! grid_dimensions {
    () => {
        /// Width in pixels.
        #[must_use]
        pub fn width(&self) -> u32 {
            self.grid.width
        }

        /// Height in pixels.
        #[must_use]
        pub fn height(&self) -> u32 {
            self.grid.height
        }
    };
}

/// An 8-bit grey image, row-major, no padding between rows.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    grid: Grid<u8>,
}

impl GrayImage {
    /// A black image.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            grid: Grid::filled(width, height, 0),
        }
    }

    /// An image from a row-major pixel buffer of exactly `width × height` bytes.
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<u8>) -> Result<Self, ImageError> {
        Grid::new(width, height, pixels).map(|grid| Self { grid })
    }

    grid_dimensions!();

    /// The row-major pixel buffer.
    #[must_use]
    pub fn pixels(&self) -> &[u8] {
        &self.grid.values
    }

    /// The row-major pixel buffer, mutable.
    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.grid.values
    }

    /// The grey value at `(x, y)`, or `None` outside the image.
    #[must_use]
    pub fn get(&self, x: u32, y: u32) -> Option<u8> {
        self.grid.get(x, y).copied()
    }
}

/// A binary image (a foreground mask, say), row-major like [`GrayImage`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    grid: Grid<bool>,
}

impl Mask {
    /// A mask of `width × height` pixels, all `value`.
    #[must_use]
    pub fn filled(width: u32, height: u32, value: bool) -> Self {
        Self {
            grid: Grid::filled(width, height, value),
        }
    }

    /// A mask from a row-major buffer of exactly `width × height` values.
    pub fn from_bits(width: u32, height: u32, bits: Vec<bool>) -> Result<Self, ImageError> {
        Grid::new(width, height, bits).map(|grid| Self { grid })
    }

    grid_dimensions!();

    /// The row-major values.
    #[must_use]
    pub fn bits(&self) -> &[bool] {
        &self.grid.values
    }

    /// Whether `(x, y)` is set (`false` outside the mask).
    #[must_use]
    pub fn get(&self, x: u32, y: u32) -> bool {
        self.grid.get(x, y).copied().unwrap_or(false)
    }

    /// How many pixels are set.
    #[must_use]
    pub fn count(&self) -> usize {
        self.grid.values.iter().filter(|b| **b).count()
    }

    /// Set where any pixel of the `(2r + 1)²` square around it is set.
    #[must_use]
    pub fn dilated(&self, radius_px: u32) -> Self {
        self.square_filter(radius_px, |set, _| set > 0)
    }

    /// Set where every pixel of the `(2r + 1)²` square around it (inside the
    /// image) is set.
    #[must_use]
    pub fn eroded(&self, radius_px: u32) -> Self {
        self.square_filter(radius_px, |set, inside| set == inside)
    }

    /// Per pixel, `keep(set, inside)` of the square's set and in-image counts
    /// (by an integral image, so any radius costs the same).
    fn square_filter(&self, radius_px: u32, keep: impl Fn(u32, u32) -> bool) -> Self {
        let (w, h, r) = (
            self.grid.width as usize,
            self.grid.height as usize,
            radius_px as usize,
        );
        let stride = w + 1;
        let mut sums = vec![0_u32; stride * (h + 1)];
        for y in 0..h {
            let mut row = 0;
            for x in 0..w {
                row += u32::from(self.grid.values[y * w + x]);
                sums[(y + 1) * stride + x + 1] = sums[y * stride + x + 1] + row;
            }
        }
        let mut bits = Vec::with_capacity(w * h);
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let set = sums[y1 * stride + x1] + sums[y0 * stride + x0]
                    - sums[y0 * stride + x1]
                    - sums[y1 * stride + x0];
                bits.push(keep(set, ((x1 - x0) * (y1 - y0)) as u32));
            }
        }
        Self {
            grid: Grid {
                width: self.grid.width,
                height: self.grid.height,
                values: bits,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn from_pixels_checks_the_length() {
        assert_eq!(
            GrayImage::from_pixels(3, 2, vec![0; 5]),
            Err(ImageError::SizeMismatch {
                width: 3,
                height: 2,
                expected: 6,
                actual: 5
            })
        );
        let image = GrayImage::from_pixels(3, 2, vec![0, 1, 2, 3, 4, 5]).expect("6 bytes fit 3×2");
        assert_eq!(image.get(2, 1), Some(5));
        assert_eq!(image.get(3, 0), None);
        assert_eq!(image.get(0, 2), None);
    }

    #[test]
    fn a_closing_fills_small_holes_and_keeps_the_outline() {
        // A 9×9 square with a one-pixel hole, in a 15×15 mask.
        let bits = (0..225)
            .map(|k| {
                let (x, y) = (k % 15, k / 15);
                (3..12).contains(&x) && (3..12).contains(&y) && (x, y) != (7, 7)
            })
            .collect();
        let mask = Mask::from_bits(15, 15, bits).expect("15×15");
        assert_eq!(mask.count(), 80);
        let closed = mask.dilated(1).eroded(1);
        assert_eq!(closed.count(), 81);
        assert!(closed.get(7, 7) && closed.get(3, 3) && !closed.get(2, 3));
        assert_eq!(mask.eroded(1).count(), 7 * 7 - 9);
        assert!(!mask.get(15, 0));
        assert!(Mask::from_bits(2, 2, vec![true; 3]).is_err());
    }
}
