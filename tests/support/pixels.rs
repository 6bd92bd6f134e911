//! Screenshot analysis: what a person would check by looking.

use anyhow::{Context as _, bail};

/// The eight neighbours of a pixel, `(dx, dy)`.
const NEIGHBOURS: [(isize, isize); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// An RGBA8 picture.
pub struct Picture {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Row-major RGBA, 4 bytes per pixel.
    pub rgba: Vec<u8>,
}

impl Picture {
    /// Decodes a PNG (as WebDriver screenshots are).
    pub fn from_png(bytes: &[u8]) -> anyhow::Result<Self> {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        decoder.set_transformations(png::Transformations::normalize_to_color8());
        let mut reader = decoder.read_info().context("not a PNG")?;
        let mut buffer = vec![0; reader.output_buffer_size().context("PNG too large")?];
        let info = reader.next_frame(&mut buffer).context("corrupt PNG")?;
        buffer.truncate(info.buffer_size());
        let (width, height) = (info.width as usize, info.height as usize);
        let rgba = match info.color_type {
            png::ColorType::Rgba => buffer,
            png::ColorType::Rgb => buffer
                .chunks_exact(3)
                .flat_map(|p| [p[0], p[1], p[2], u8::MAX])
                .collect(),
            png::ColorType::Grayscale => buffer.iter().flat_map(|&g| [g, g, g, u8::MAX]).collect(),
            png::ColorType::GrayscaleAlpha => buffer
                .chunks_exact(2)
                .flat_map(|p| [p[0], p[0], p[0], p[1]])
                .collect(),
            png::ColorType::Indexed => bail!("indexed PNG left after expansion"),
        };
        Ok(Self {
            width,
            height,
            rgba,
        })
    }

    /// The pixel at `(x, y)` as `[r, g, b]`.
    #[must_use]
    pub fn rgb(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 4 * (y * self.width + x);
        [self.rgba[i], self.rgba[i + 1], self.rgba[i + 2]]
    }

    fn luma(&self, x: usize, y: usize) -> u8 {
        let [r, g, b] = self.rgb(x, y);
        ((u16::from(r) + u16::from(g) + u16::from(b)) / 3) as u8
    }

    /// The number of 8-connected groups of at least `min_pixels` pixels
    /// brighter than `threshold` (mean of r, g, b).
    #[must_use]
    pub fn bright_blobs(&self, threshold: u8, min_pixels: usize) -> usize {
        let mut seen = vec![false; self.width * self.height];
        let mut blobs = 0;
        let mut stack = Vec::new();
        for start in 0..self.width * self.height {
            if seen[start] || self.luma(start % self.width, start / self.width) <= threshold {
                continue;
            }
            seen[start] = true;
            stack.push(start);
            let mut size = 0;
            while let Some(index) = stack.pop() {
                size += 1;
                let (x, y) = (index % self.width, index / self.width);
                for (dx, dy) in NEIGHBOURS {
                    let (Some(nx), Some(ny)) = (x.checked_add_signed(dx), y.checked_add_signed(dy))
                    else {
                        continue;
                    };
                    if nx >= self.width || ny >= self.height {
                        continue;
                    }
                    let neighbour = ny * self.width + nx;
                    if !seen[neighbour] && self.luma(nx, ny) > threshold {
                        seen[neighbour] = true;
                        stack.push(neighbour);
                    }
                }
            }
            if size >= min_pixels {
                blobs += 1;
            }
        }
        blobs
    }

    /// The median luma.
    #[must_use]
    pub fn median_luma(&self) -> u8 {
        let mut histogram = [0_usize; 256];
        for y in 0..self.height {
            for x in 0..self.width {
                histogram[usize::from(self.luma(x, y))] += 1;
            }
        }
        let half = self.width * self.height / 2;
        let mut count = 0;
        for (value, n) in histogram.iter().enumerate() {
            count += n;
            if count > half {
                return value as u8;
            }
        }
        u8::MAX
    }

    /// Pixels whose RGB passes `test`.
    #[must_use]
    pub fn count_where(&self, test: impl Fn([u8; 3]) -> bool) -> usize {
        (0..self.height)
            .flat_map(|y| (0..self.width).map(move |x| (x, y)))
            .filter(|&(x, y)| test(self.rgb(x, y)))
            .count()
    }

    /// Pixels within `tolerance` (per channel) of `colour`.
    #[must_use]
    pub fn count_colour(&self, colour: [u8; 3], tolerance: u8) -> usize {
        self.rgba
            .chunks_exact(4)
            .filter(|p| (0..3).all(|c| p[c].abs_diff(colour[c]) <= tolerance))
            .count()
    }

    /// The fraction of pixels that differ from the top-left pixel by more than
    /// `tolerance` in some channel.
    #[must_use]
    pub fn fraction_unlike_corner(&self, tolerance: u8) -> f64 {
        let corner = self.rgb(0, 0);
        let unlike = self
            .rgba
            .chunks_exact(4)
            .filter(|p| (0..3).any(|c| p[c].abs_diff(corner[c]) > tolerance))
            .count();
        unlike as f64 / (self.width * self.height).max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn picture(width: usize, height: usize, lit: &[(usize, usize)]) -> Picture {
        let mut rgba = [10, 10, 10, 255].repeat(width * height);
        for &(x, y) in lit {
            rgba[4 * (y * width + x)..4 * (y * width + x) + 3].copy_from_slice(&[250, 250, 250]);
        }
        Picture {
            width,
            height,
            rgba,
        }
    }

    #[test]
    fn blobs_are_counted_with_diagonal_neighbours_and_a_size_floor() {
        // Two pixels touching diagonally are one blob; a lone pixel is below
        // the floor of two; a 2×1 pair far away is a second blob.
        let picture = picture(10, 10, &[(1, 1), (2, 2), (5, 5), (8, 1), (9, 1)]);
        assert_eq!(picture.bright_blobs(128, 2), 2);
        assert_eq!(picture.bright_blobs(128, 1), 3);
        assert_eq!(picture.median_luma(), 10);
    }

    #[test]
    fn blankness_and_colours_are_measured() {
        let mut blank = picture(4, 4, &[]);
        assert!(blank.fraction_unlike_corner(5).abs() < f64::EPSILON);
        blank.rgba[4 * 5..4 * 5 + 3].copy_from_slice(&[255, 140, 26]);
        assert!((blank.fraction_unlike_corner(5) - 1.0 / 16.0).abs() < 1e-12);
        assert_eq!(blank.count_colour([250, 145, 30], 10), 1);
    }

    #[test]
    fn png_round_trip() {
        let mut bytes = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut bytes, 2, 1);
            encoder.set_color(png::ColorType::Rgb);
            let mut writer = encoder.write_header().expect("header");
            writer.write_image_data(&[1, 2, 3, 4, 5, 6]).expect("data");
        }
        let picture = Picture::from_png(&bytes).expect("decodes");
        assert_eq!((picture.width, picture.height), (2, 1));
        assert_eq!(picture.rgb(1, 0), [4, 5, 6]);
    }
}
