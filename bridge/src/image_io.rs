//! Reading and writing 8-bit grey images: TIFF, PNG and PGM.
//!
//! OpenPTV names its images `camN.NNNNN` without an extension, so the format
//! is recognised from the file's first bytes, not its name.

use std::path::{Path, PathBuf};

use solver::GrayImage;

/// Why an image could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    /// The file could not be read.
    #[error("{}: {cause}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause (in the message, so not also a `source`).
        cause: std::io::Error,
    },
    /// The bytes are not an image in a supported format.
    #[error("{}: {cause}", .path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The cause (in the message, so not also a `source`).
        cause: image::ImageError,
    },
    /// The image's stated size is beyond what bodycap reads, or beyond what
    /// the file's bytes can hold.
    #[error("{}: {reason}", .path.display())]
    Size {
        /// The file.
        path: PathBuf,
        /// What is wrong with the size.
        reason: String,
    },
    /// The image is not 8-bit grey.
    #[error("{}: {found} image; bodycap reads 8-bit grey images (convert it, e.g. to 8-bit grey PNG)", .path.display())]
    NotGray8 {
        /// The file.
        path: PathBuf,
        /// What it is.
        found: String,
    },
}

/// Reads an 8-bit grey TIFF, PNG or PGM file.
pub fn read_gray8(path: &Path) -> Result<GrayImage, ImageIoError> {
    let bytes = std::fs::read(path).map_err(|cause| ImageIoError::Io {
        path: path.into(),
        cause,
    })?;
    decode_gray8(&bytes, path)
}

/// Reads a photo (JPEG, PNG, TIFF, PGM; grey or colour) as its luma: what
/// a checkerboard calibration reads from a phone or a webcam.
pub fn read_luma8(path: &Path) -> Result<GrayImage, ImageIoError> {
    let bytes = std::fs::read(path).map_err(|cause| ImageIoError::Io {
        path: path.into(),
        cause,
    })?;
    decode(&bytes, path, true)
}

/// The longest side of an image bodycap reads, pixels.
pub const MAX_IMAGE_SIDE_PX: u32 = 16384;
/// The most a decoder may allocate for one image, bytes.
const MAX_DECODE_BYTES: u64 = 256 << 20;

/// Decodes an 8-bit grey TIFF, PNG or PGM held in memory; `path` names it in
/// errors. The stated size is checked before the pixels are allocated: each
/// side at most [`MAX_IMAGE_SIDE_PX`], and an uncompressed PGM no larger
/// than its bytes.
pub fn decode_gray8(bytes: &[u8], path: &Path) -> Result<GrayImage, ImageIoError> {
    decode(bytes, path, false)
}

/// [`decode_gray8`], with colour images turned to their luma when
/// `colour_as_luma`.
fn decode(bytes: &[u8], path: &Path, colour_as_luma: bool) -> Result<GrayImage, ImageIoError> {
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|cause| ImageIoError::Io {
                path: path.into(),
                cause,
            })
    };
    let size_error = |reason: String| ImageIoError::Size {
        path: path.into(),
        reason,
    };
    let mut decoding = reader()?;
    let format = decoding.format();
    let (width, height) = reader()?
        .into_dimensions()
        .map_err(|cause| ImageIoError::Decode {
            path: path.into(),
            cause,
        })?;
    if width > MAX_IMAGE_SIDE_PX || height > MAX_IMAGE_SIDE_PX {
        return Err(size_error(format!(
            "{width} × {height} pixels: bodycap reads images of at most {MAX_IMAGE_SIDE_PX} pixels a side"
        )));
    }
    if format == Some(image::ImageFormat::Pnm)
        && u64::from(width) * u64::from(height) > bytes.len() as u64
    {
        return Err(size_error(format!(
            "{width} × {height} pixels in {} bytes: the file is cut short",
            bytes.len()
        )));
    }
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(MAX_DECODE_BYTES);
    decoding.limits(limits);
    let decoded = decoding.decode().map_err(|cause| ImageIoError::Decode {
        path: path.into(),
        cause,
    })?;
    let gray = match decoded {
        image::DynamicImage::ImageLuma8(gray) => gray,
        colour if colour_as_luma => colour.into_luma8(),
        other => {
            return Err(ImageIoError::NotGray8 {
                path: path.into(),
                found: format!("{:?}", other.color()),
            });
        }
    };
    let (width, height) = gray.dimensions();
    GrayImage::from_pixels(width, height, gray.into_raw()).map_err(|error| ImageIoError::NotGray8 {
        path: path.into(),
        found: error.to_string(),
    })
}

/// Writes an 8-bit grey PNG with fast compression: a recording encodes
/// every image of a live stream as it comes (three 1280 × 720 images 30
/// times a second), where the default level costs several times the CPU for
/// files a fifth smaller.
pub fn write_png(image: &GrayImage, path: &Path) -> Result<(), ImageIoError> {
    use image::ImageEncoder as _;
    let error = |cause| ImageIoError::Decode {
        path: path.into(),
        cause,
    };
    let file = std::fs::File::create(path).map_err(|e| error(image::ImageError::IoError(e)))?;
    let mut writer = std::io::BufWriter::new(file);
    image::codecs::png::PngEncoder::new_with_quality(
        &mut writer,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    )
    .write_image(
        image.pixels(),
        image.width(),
        image.height(),
        image::ExtendedColorType::L8,
    )
    .map_err(error)?;
    std::io::Write::flush(&mut writer).map_err(|e| error(image::ImageError::IoError(e)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("bodycap-image-io-{}-{name}", std::process::id()))
    }

    #[test]
    fn png_round_trip_and_pgm() {
        let image = GrayImage::from_pixels(3, 2, vec![0, 10, 20, 30, 40, 250]).expect("sized");
        let path = temp("a.png");
        write_png(&image, &path).expect("writes");
        assert_eq!(read_gray8(&path).expect("reads"), image);
        let _ = std::fs::remove_file(&path);

        let mut pgm = b"P5\n3 2\n255\n".to_vec();
        pgm.extend_from_slice(image.pixels());
        assert_eq!(decode_gray8(&pgm, Path::new("x.pgm")).expect("pgm"), image);
    }

    #[test]
    fn bad_files_are_named_and_explained() {
        let error = read_gray8(Path::new("/nonexistent/cam1.10001")).expect_err("missing");
        assert!(error.to_string().contains("/nonexistent/cam1.10001"));

        let error = decode_gray8(b"not an image", Path::new("junk.png")).expect_err("junk");
        assert!(error.to_string().contains("junk.png"), "{error}");

        let mut rgb = b"P6\n1 1\n255\n".to_vec();
        rgb.extend_from_slice(&[1, 2, 3]);
        let error = decode_gray8(&rgb, Path::new("colour.ppm")).expect_err("rgb");
        assert!(error.to_string().contains("8-bit grey"), "{error}");

        let mut sixteen = b"P5\n1 1\n65535\n".to_vec();
        sixteen.extend_from_slice(&[1, 2]);
        let error = decode_gray8(&sixteen, Path::new("deep.pgm")).expect_err("16-bit");
        assert!(error.to_string().contains("8-bit grey"), "{error}");

        let truncated = b"P5\n4 4\n255\n\x01\x02";
        assert!(decode_gray8(truncated, Path::new("short.pgm")).is_err());

        // Issue 24 (found by the `images` fuzz target in a 10-minute run):
        // 19 bytes stating 1 × 294967295 pixels allocated 295 MB before the
        // read failed; the size is now refused first.
        let error =
            decode_gray8(b"P5\n1 294967295\n255\n", Path::new("tall.pgm")).expect_err("too tall");
        assert!(error.to_string().contains("16384"), "{error}");
        let error =
            decode_gray8(b"P5\n4000 4000\n255\n\x01", Path::new("cut.pgm")).expect_err("cut short");
        assert!(error.to_string().contains("cut short"), "{error}");
    }
}
