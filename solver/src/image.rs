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

/// An 8-bit grey image, row-major, no padding between rows.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl GrayImage {
    /// A black image.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            pixels: vec![0; width as usize * height as usize],
        }
    }

    /// An image from a row-major pixel buffer of exactly `width × height` bytes.
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<u8>) -> Result<Self, ImageError> {
        let expected = width as usize * height as usize;
        if pixels.len() != expected {
            return Err(ImageError::SizeMismatch {
                width,
                height,
                expected,
                actual: pixels.len(),
            });
        }
        Ok(Self {
            width,
            height,
            pixels,
        })
    }

    /// Width in pixels.
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The row-major pixel buffer.
    #[must_use]
    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    /// The row-major pixel buffer, mutable.
    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.pixels
    }

    /// The grey value at `(x, y)`, or `None` outside the image.
    #[must_use]
    pub fn get(&self, x: u32, y: u32) -> Option<u8> {
        (x < self.width && y < self.height)
            .then(|| self.pixels[y as usize * self.width as usize + x as usize])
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
}
