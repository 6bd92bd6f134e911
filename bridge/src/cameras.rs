//! V4L2 cameras (Linux) through the `v4l` crate: listing the devices and
//! their formats, opening one at a size and rate, and turning its frames —
//! GREY, YUYV or MJPG — into 8-bit grey images.
//!
//! The conversions are plain functions of a captured buffer, so they are
//! tested on sample buffers; the device calls need a camera.

use solver::image::GrayImage;

/// The pixel formats the bridge reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// 8-bit grey (`GREY`).
    Grey,
    /// 4:2:2 luma–chroma, `Y0 U Y1 V` (`YUYV`): the luma is the grey image.
    Yuyv,
    /// Motion JPEG (`MJPG`), each frame a JPEG, decoded to its luma.
    Mjpg,
}

impl PixelFormat {
    /// The format of a V4L2 four-character code, if the bridge reads it.
    #[must_use]
    pub fn from_fourcc(code: [u8; 4]) -> Option<Self> {
        match &code {
            b"GREY" => Some(Self::Grey),
            b"YUYV" => Some(Self::Yuyv),
            b"MJPG" | b"JPEG" => Some(Self::Mjpg),
            _ => None,
        }
    }

    /// Its four-character code.
    #[must_use]
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            Self::Grey => *b"GREY",
            Self::Yuyv => *b"YUYV",
            Self::Mjpg => *b"MJPG",
        }
    }
}

/// Why a buffer could not be turned into an image.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ConvertError {
    /// Fewer bytes than the size and line stride need.
    #[error(
        "{format:?} {width}×{height} with {stride} bytes per line needs {needed} bytes, the buffer has {available}"
    )]
    Short {
        /// The format.
        format: PixelFormat,
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// Bytes per line.
        stride: usize,
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        available: usize,
    },
    /// A line stride shorter than a line.
    #[error("{stride} bytes per line is less than a line of {width} pixels")]
    Stride {
        /// Bytes per line.
        stride: usize,
        /// Width, pixels.
        width: u32,
    },
    /// The JPEG did not decode, or has another size.
    #[error("MJPG frame: {0}")]
    Jpeg(String),
}

/// The grey image of a captured buffer of `format`, `width` × `height`
/// pixels with `stride` bytes per line (0: packed).
///
/// # Errors
/// A buffer too short for its size, a stride shorter than a line, a JPEG
/// that does not decode or has another size.
pub fn to_gray(
    format: PixelFormat,
    width: u32,
    height: u32,
    stride: usize,
    data: &[u8],
) -> Result<GrayImage, ConvertError> {
    let bytes_per_pixel = match format {
        PixelFormat::Grey => 1,
        PixelFormat::Yuyv => 2,
        PixelFormat::Mjpg => return decode_jpeg(width, height, data),
    };
    let line = width as usize * bytes_per_pixel;
    let stride = if stride == 0 { line } else { stride };
    if stride < line {
        return Err(ConvertError::Stride { stride, width });
    }
    let needed = stride * (height as usize).saturating_sub(1) + line;
    if height > 0 && data.len() < needed {
        return Err(ConvertError::Short {
            format,
            width,
            height,
            stride,
            needed,
            available: data.len(),
        });
    }
    let mut pixels = Vec::with_capacity(width as usize * height as usize);
    for row in data.chunks(stride).take(height as usize) {
        let row = &row[..line];
        match format {
            PixelFormat::Grey => pixels.extend_from_slice(row),
            // Y0 U Y1 V: every even byte is a luma sample.
            _ => pixels.extend(row.iter().step_by(2)),
        }
    }
    GrayImage::from_pixels(width, height, pixels).map_err(|e| ConvertError::Jpeg(e.to_string()))
}

fn decode_jpeg(width: u32, height: u32, data: &[u8]) -> Result<GrayImage, ConvertError> {
    let decoded = image::load_from_memory_with_format(data, image::ImageFormat::Jpeg)
        .map_err(|e| ConvertError::Jpeg(e.to_string()))?
        .into_luma8();
    if decoded.dimensions() != (width, height) {
        return Err(ConvertError::Jpeg(format!(
            "{}×{} px, the format says {width}×{height}",
            decoded.width(),
            decoded.height()
        )));
    }
    GrayImage::from_pixels(width, height, decoded.into_raw())
        .map_err(|e| ConvertError::Jpeg(e.to_string()))
}

/// One capture format of a device.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FormatInfo {
    /// Four-character code (`YUYV`).
    pub code: String,
    /// The driver's description.
    pub description: String,
    /// The discrete sizes it lists, pixels (none for stepwise ranges).
    pub sizes: Vec<(u32, u32)>,
}

/// A video device and what it offers.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceInfo {
    /// Its path (`/dev/video0`).
    pub path: std::path::PathBuf,
    /// Its name, as the driver gives it.
    pub name: String,
    /// Its capture formats.
    pub formats: Vec<FormatInfo>,
    /// Why it could not be queried, if it could not.
    pub error: Option<String>,
}

/// The devices for people: one block per device, or why there is none.
#[must_use]
pub fn report(devices: &[DeviceInfo]) -> String {
    use std::fmt::Write as _;
    if devices.is_empty() {
        return "no video devices (/dev/video*) on this machine; `bodycap serve` uses the \
                synthetic capture without one"
            .into();
    }
    let mut text = String::new();
    for device in devices {
        let _ = writeln!(text, "{}: {}", device.path.display(), device.name);
        if let Some(error) = &device.error {
            let _ = writeln!(text, "  cannot query: {error}");
        }
        for format in &device.formats {
            let readable =
                PixelFormat::from_fourcc(format.code.as_bytes().try_into().unwrap_or([0; 4]))
                    .map_or(" (not read by bodycap)", |_| "");
            let sizes: Vec<String> = format
                .sizes
                .iter()
                .map(|(w, h)| format!("{w}×{h}"))
                .collect();
            let _ = writeln!(
                text,
                "  {} {}{readable}: {}",
                format.code,
                format.description,
                sizes.join(", ")
            );
        }
    }
    text
}

/// The video devices of this machine (none where there are none).
#[must_use]
pub fn list_devices() -> Vec<DeviceInfo> {
    #[cfg(target_os = "linux")]
    {
        linux::list_devices()
    }
    #[cfg(not(target_os = "linux"))]
    {
        Vec::new()
    }
}

#[cfg(target_os = "linux")]
pub use linux::CameraStream;

#[cfg(target_os = "linux")]
mod linux {
    use std::path::Path;

    use anyhow::Context as _;
    use solver::image::GrayImage;
    use v4l::io::traits::CaptureStream as _;
    use v4l::video::Capture as _;

    use crate::cameras::{DeviceInfo, FormatInfo, PixelFormat, to_gray};

    pub(super) fn list_devices() -> Vec<DeviceInfo> {
        let mut devices: Vec<DeviceInfo> = v4l::context::enum_devices()
            .into_iter()
            .map(|node| {
                let path = node.path().to_owned();
                let name = node.name().unwrap_or_default();
                match query(&path) {
                    Ok(formats) => DeviceInfo {
                        path,
                        name,
                        formats,
                        error: None,
                    },
                    Err(error) => DeviceInfo {
                        path,
                        name,
                        formats: Vec::new(),
                        error: Some(format!("{error:#}")),
                    },
                }
            })
            .collect();
        devices.sort_by(|a, b| a.path.cmp(&b.path));
        devices
    }

    fn query(path: &Path) -> anyhow::Result<Vec<FormatInfo>> {
        let device = v4l::Device::with_path(path)?;
        let mut formats = Vec::new();
        for format in device.enum_formats()? {
            let sizes = device
                .enum_framesizes(format.fourcc)?
                .into_iter()
                .filter_map(|size| match size.size {
                    v4l::framesize::FrameSizeEnum::Discrete(d) => Some((d.width, d.height)),
                    v4l::framesize::FrameSizeEnum::Stepwise(_) => None,
                })
                .collect();
            formats.push(FormatInfo {
                code: format.fourcc.str().unwrap_or("????").to_owned(),
                description: format.description,
                sizes,
            });
        }
        Ok(formats)
    }

    /// An open camera streaming frames through memory-mapped buffers.
    pub struct CameraStream {
        stream: v4l::io::mmap::Stream<'static>,
        format: PixelFormat,
        width: u32,
        height: u32,
        stride: usize,
    }

    impl CameraStream {
        /// Opens `path` at `width` × `height` and `frame_rate_hz`, in the
        /// first of GREY, YUYV, MJPG the device takes.
        ///
        /// # Errors
        /// The device cannot be opened, takes none of the formats, or will
        /// not stream.
        pub fn open(
            path: &Path,
            width: u32,
            height: u32,
            frame_rate_hz: f64,
        ) -> anyhow::Result<Self> {
            let device = v4l::Device::with_path(path)
                .with_context(|| format!("cannot open {}", path.display()))?;
            let mut chosen = None;
            for format in [PixelFormat::Grey, PixelFormat::Yuyv, PixelFormat::Mjpg] {
                let wanted = v4l::Format::new(width, height, v4l::FourCC::new(&format.fourcc()));
                let set = device.set_format(&wanted)?;
                if set.fourcc == wanted.fourcc {
                    chosen = Some((format, set));
                    break;
                }
            }
            let (format, set) = chosen
                .with_context(|| format!("{} offers none of GREY, YUYV, MJPG", path.display()))?;
            if (set.width, set.height) != (width, height) {
                anyhow::bail!(
                    "{} gives {}×{}, not the {width}×{height} asked for",
                    path.display(),
                    set.width,
                    set.height
                );
            }
            let interval = v4l::Fraction::new(1000, (frame_rate_hz * 1000.0).round() as u32);
            device.set_params(&v4l::video::capture::Parameters::new(interval))?;
            // The stream borrows the device for as long as it lives.
            let device: &'static v4l::Device = Box::leak(Box::new(device));
            let stream =
                v4l::io::mmap::Stream::with_buffers(device, v4l::buffer::Type::VideoCapture, 4)
                    .with_context(|| format!("{} will not stream", path.display()))?;
            Ok(Self {
                stream,
                format,
                width,
                height,
                stride: set.stride as usize,
            })
        }

        /// The next frame and its capture time (the driver's, microseconds).
        ///
        /// # Errors
        /// The device went away, or a frame that does not convert.
        pub fn next_frame(&mut self) -> anyhow::Result<(GrayImage, u64)> {
            let (data, meta) = self.stream.next()?;
            let used = (meta.bytesused as usize).min(data.len());
            let image = to_gray(
                self.format,
                self.width,
                self.height,
                self.stride,
                &data[..used],
            )?;
            let time_us = u64::try_from(meta.timestamp.sec).unwrap_or(0) * 1_000_000
                + u64::try_from(meta.timestamp.usec).unwrap_or(0);
            Ok((image, time_us))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_and_grey_buffers_become_their_luma() {
        // 4×2 YUYV with an 10-byte stride: Y U Y V Y U Y V + 2 padding bytes.
        let yuyv = [
            10, 200, 11, 201, 12, 202, 13, 203, 0, 0, //
            20, 200, 21, 201, 22, 202, 23, 203, 0, 0,
        ];
        let image = to_gray(PixelFormat::Yuyv, 4, 2, 10, &yuyv).expect("converts");
        assert_eq!(image.pixels(), &[10, 11, 12, 13, 20, 21, 22, 23]);
        let grey = [1, 2, 3, 9, 4, 5, 6, 9];
        let image = to_gray(PixelFormat::Grey, 3, 2, 4, &grey).expect("converts");
        assert_eq!(image.pixels(), &[1, 2, 3, 4, 5, 6]);
        assert!(matches!(
            to_gray(PixelFormat::Yuyv, 4, 2, 10, &yuyv[..15]),
            Err(ConvertError::Short { .. })
        ));
        assert!(matches!(
            to_gray(PixelFormat::Yuyv, 4, 2, 6, &yuyv),
            Err(ConvertError::Stride { .. })
        ));
    }

    #[test]
    fn mjpg_frames_decode_to_their_luma() {
        // A JPEG as a camera would send it, encoded here.
        let (width, height) = (32_u32, 16_u32);
        let pixels: Vec<u8> = (0..width * height)
            .map(|k| ((k % width) * 8) as u8)
            .collect();
        let source = image::GrayImage::from_raw(width, height, pixels.clone()).expect("image");
        let mut jpeg = Vec::new();
        image::DynamicImage::ImageLuma8(source)
            .write_to(
                &mut std::io::Cursor::new(&mut jpeg),
                image::ImageFormat::Jpeg,
            )
            .expect("encodes");
        let decoded = to_gray(PixelFormat::Mjpg, width, height, 0, &jpeg).expect("decodes");
        let worst = decoded
            .pixels()
            .iter()
            .zip(&pixels)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap_or(0);
        assert!(worst <= 12, "JPEG error {worst}");
        assert!(matches!(
            to_gray(PixelFormat::Mjpg, 64, 16, 0, &jpeg),
            Err(ConvertError::Jpeg(_))
        ));
        assert!(to_gray(PixelFormat::Mjpg, 32, 16, 0, &jpeg[..40]).is_err());
        assert_eq!(PixelFormat::from_fourcc(*b"YUYV"), Some(PixelFormat::Yuyv));
        assert_eq!(PixelFormat::from_fourcc(*b"NV12"), None);
    }

    #[test]
    fn listing_devices_works_without_any() {
        // These machines have no camera: whatever the list holds are device
        // nodes, and the report says plainly when there is none.
        for device in list_devices() {
            assert!(
                device.path.to_string_lossy().starts_with("/dev/"),
                "{device:?}"
            );
        }
        let none = report(&[]);
        assert!(none.contains("no video devices"), "{none}");
        let one = report(&[DeviceInfo {
            path: "/dev/video0".into(),
            name: "USB camera".into(),
            formats: vec![FormatInfo {
                code: "YUYV".into(),
                description: "YUYV 4:2:2".into(),
                sizes: vec![(640, 480), (1280, 720)],
            }],
            error: None,
        }]);
        assert!(
            one.contains("/dev/video0") && one.contains("1280×720"),
            "{one}"
        );
    }
}
