//! The byte-level reader and writer of the wire format: little-endian
//! integers and floats, length-prefixed strings, counts checked against
//! their limits and against the bytes that remain.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use super::{
    CameraImage, CameraTargets, FrameSet, GrayImage, Header, MAGIC, MAX_CAMERAS, MAX_PREVIEW_BYTES,
    MAX_PREVIEW_DOWNSCALE, MAX_RECORDINGS_LISTED, MAX_STRING_BYTES, MAX_TARGETS_PER_CAMERA,
    PreviewImage, PreviewSet, RecordingSummary, TargetSet, VERSION, WireError, WireTarget, kind,
    pixel_format, truncate_utf8,
};
use crate::camera::{Camera, INTERIOR_PARAMETERS, Interior, WorldFromCamera};

#[derive(Default)]
pub(super) struct Writer {
    pub(super) bytes: Vec<u8>,
}

impl Writer {
    pub(super) fn header(&mut self, kind: u16) {
        self.bytes.extend_from_slice(&MAGIC);
        self.u16(VERSION);
        self.u16(kind);
    }

    pub(super) fn u8(&mut self, value: u8) {
        self.bytes.push(value);
    }

    pub(super) fn u16(&mut self, value: u16) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    pub(super) fn u32(&mut self, value: u32) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    /// A `u32` count or byte length of at most `max`.
    pub(super) fn length(
        &mut self,
        field: &'static str,
        length: usize,
        max: usize,
    ) -> Result<(), WireError> {
        if length > max {
            return Err(WireError::Invalid {
                field,
                reason: format!("{length} exceeds {max}"),
            });
        }
        self.u32(length as u32);
        Ok(())
    }

    /// A string cut to [`MAX_STRING_BYTES`] on a character boundary (client
    /// messages cannot fail to encode).
    pub(super) fn string_cut(&mut self, text: &str) {
        let text = truncate_utf8(text, MAX_STRING_BYTES);
        self.u16(text.len() as u16);
        self.bytes(text.as_bytes());
    }

    pub(super) fn u64(&mut self, value: u64) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    pub(super) fn f64(&mut self, value: f64) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    pub(super) fn bytes(&mut self, bytes: &[u8]) {
        self.bytes.extend_from_slice(bytes);
    }

    pub(super) fn string(&mut self, field: &'static str, text: &str) -> Result<(), WireError> {
        if text.len() > MAX_STRING_BYTES {
            return Err(WireError::Invalid {
                field,
                reason: format!(
                    "{} bytes exceed the {MAX_STRING_BYTES}-byte limit",
                    text.len()
                ),
            });
        }
        self.u16(text.len() as u16);
        self.bytes(text.as_bytes());
        Ok(())
    }

    pub(super) fn count(
        &mut self,
        field: &'static str,
        count: usize,
        min: usize,
        max: usize,
    ) -> Result<(), WireError> {
        if !(min..=max).contains(&count) {
            return Err(WireError::Invalid {
                field,
                reason: format!("{count} is outside {min}..={max}"),
            });
        }
        self.u8(count as u8);
        Ok(())
    }

    pub(super) fn dimension(&mut self, field: &'static str, pixels: u32) -> Result<(), WireError> {
        let value = u16::try_from(pixels).map_err(|_| WireError::Invalid {
            field,
            reason: format!("{pixels} px does not fit 16 bits"),
        })?;
        self.u16(value);
        Ok(())
    }

    pub(super) fn camera(&mut self, camera: &Camera) -> Result<(), WireError> {
        self.string("camera name", &camera.name)?;
        self.dimension("width_px", camera.width_px)?;
        self.dimension("height_px", camera.height_px)?;
        for value in camera.interior.to_array() {
            self.f64(value);
        }
        let isometry = &camera.world_from_camera.0;
        let q = isometry.rotation.quaternion();
        for value in [q.w, q.i, q.j, q.k] {
            self.f64(value);
        }
        for value in isometry.translation.vector.iter() {
            self.f64(*value);
        }
        Ok(())
    }

    /// A set message of kind `kind`: its header, the set's sequence number
    /// and capture time, the count of its per-camera entries (`count_field`,
    /// at most [`MAX_CAMERAS`]) and the entries, each written by `entry`.
    fn set<T>(
        &mut self,
        kind: u16,
        (sequence, capture_time_us): (u64, u64),
        count_field: &'static str,
        entries: &[T],
        mut entry: impl FnMut(&mut Self, &T) -> Result<(), WireError>,
    ) -> Result<(), WireError> {
        self.header(kind);
        self.u64(sequence);
        self.u64(capture_time_us);
        self.count(count_field, entries.len(), 0, MAX_CAMERAS)?;
        for item in entries {
            entry(self, item)?;
        }
        Ok(())
    }

    pub(super) fn frame_set(&mut self, set: &FrameSet) -> Result<(), WireError> {
        let stamp = (set.sequence, set.capture_time_us);
        self.set(
            kind::FRAME_SET,
            stamp,
            "image_count",
            &set.images,
            Self::camera_image,
        )
    }

    pub(super) fn preview_set(&mut self, set: &PreviewSet) -> Result<(), WireError> {
        let stamp = (set.sequence, set.capture_time_us);
        self.set(
            kind::PREVIEW_SET,
            stamp,
            "image_count",
            &set.images,
            Self::preview_image,
        )
    }

    pub(super) fn target_set(&mut self, set: &TargetSet) -> Result<(), WireError> {
        let stamp = (set.sequence, set.capture_time_us);
        self.set(
            kind::TARGET_SET,
            stamp,
            "camera_count",
            &set.cameras,
            Self::camera_targets,
        )
    }

    fn camera_image(&mut self, camera_image: &CameraImage) -> Result<(), WireError> {
        self.u8(camera_image.camera_index);
        self.u8(pixel_format::GRAY8);
        self.dimension("width_px", camera_image.image.width())?;
        self.dimension("height_px", camera_image.image.height())?;
        self.bytes(camera_image.image.pixels());
        Ok(())
    }

    fn preview_image(&mut self, image: &PreviewImage) -> Result<(), WireError> {
        self.u8(image.camera_index);
        self.u8(pixel_format::JPEG);
        self.u8(image.downscale);
        self.dimension("width_px", image.width_px)?;
        self.dimension("height_px", image.height_px)?;
        self.length("byte_count", image.jpeg.len(), MAX_PREVIEW_BYTES)?;
        self.bytes(&image.jpeg);
        Ok(())
    }

    fn camera_targets(&mut self, camera: &CameraTargets) -> Result<(), WireError> {
        self.u8(camera.camera_index);
        self.length("target_count", camera.targets.len(), MAX_TARGETS_PER_CAMERA)?;
        for target in &camera.targets {
            self.f64(target.x_px);
            self.f64(target.y_px);
            self.u32(target.pixel_count);
        }
        Ok(())
    }

    pub(super) fn finish(self) -> Vec<u8> {
        self.bytes
    }
}

pub(super) struct Reader<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl<'a> Reader<'a> {
    pub(super) fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, offset: 0 }
    }

    pub(super) fn take(
        &mut self,
        field: &'static str,
        needed: usize,
    ) -> Result<&'a [u8], WireError> {
        self.ensure(field, needed)?;
        let slice = &self.bytes[self.offset..self.offset + needed];
        self.offset += needed;
        Ok(slice)
    }

    pub(super) fn array<const N: usize>(
        &mut self,
        field: &'static str,
    ) -> Result<[u8; N], WireError> {
        let slice = self.take(field, N)?;
        let mut array = [0; N];
        array.copy_from_slice(slice);
        Ok(array)
    }

    pub(super) fn header(&mut self) -> Result<Header, WireError> {
        let magic = self.array::<4>("magic")?;
        if magic != MAGIC {
            return Err(WireError::BadMagic { found: magic });
        }
        let version = self.u16("version")?;
        if version != VERSION {
            return Err(WireError::UnsupportedVersion { found: version });
        }
        let kind = self.u16("kind")?;
        Ok(Header { version, kind })
    }

    pub(super) fn u8(&mut self, field: &'static str) -> Result<u8, WireError> {
        Ok(self.array::<1>(field)?[0])
    }

    pub(super) fn u16(&mut self, field: &'static str) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.array(field)?))
    }

    pub(super) fn u32(&mut self, field: &'static str) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }

    /// A `u32` count or byte length of at most `max`.
    pub(super) fn length(&mut self, field: &'static str, max: usize) -> Result<usize, WireError> {
        let length = self.u32(field)? as usize;
        if length > max {
            return Err(WireError::Invalid {
                field,
                reason: format!("{length} exceeds {max}"),
            });
        }
        Ok(length)
    }

    /// Fails unless `needed` more bytes follow.
    pub(super) fn ensure(&self, field: &'static str, needed: usize) -> Result<(), WireError> {
        let available = self.bytes.len() - self.offset;
        if needed > available {
            return Err(WireError::Truncated {
                field,
                offset: self.offset,
                needed,
                available,
            });
        }
        Ok(())
    }

    /// A `u8` that must be 0 or 1.
    pub(super) fn flag(&mut self, field: &'static str) -> Result<bool, WireError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            other => Err(WireError::Invalid {
                field,
                reason: format!("{other} is not 0 or 1"),
            }),
        }
    }

    pub(super) fn u64(&mut self, field: &'static str) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }

    pub(super) fn f64(&mut self, field: &'static str) -> Result<f64, WireError> {
        let value = f64::from_le_bytes(self.array(field)?);
        if !value.is_finite() {
            return Err(WireError::Invalid {
                field,
                reason: format!("{value} is not finite"),
            });
        }
        Ok(value)
    }

    pub(super) fn string(&mut self, field: &'static str) -> Result<String, WireError> {
        let length = usize::from(self.u16(field)?);
        if length > MAX_STRING_BYTES {
            return Err(WireError::Invalid {
                field,
                reason: format!("{length} bytes exceed the {MAX_STRING_BYTES}-byte limit"),
            });
        }
        let bytes = self.take(field, length)?;
        String::from_utf8(bytes.to_vec()).map_err(|error| WireError::Invalid {
            field,
            reason: format!("not UTF-8: {error}"),
        })
    }

    pub(super) fn count(
        &mut self,
        field: &'static str,
        min: usize,
        max: usize,
    ) -> Result<usize, WireError> {
        let count = usize::from(self.u8(field)?);
        if !(min..=max).contains(&count) {
            return Err(WireError::Invalid {
                field,
                reason: format!("{count} is outside {min}..={max}"),
            });
        }
        Ok(count)
    }

    pub(super) fn camera(&mut self) -> Result<Camera, WireError> {
        let name = self.string("camera name")?;
        let width_px = u32::from(self.u16("width_px")?);
        let height_px = u32::from(self.u16("height_px")?);
        let mut interior = [0.0; 10];
        for (value, name) in interior.iter_mut().zip(INTERIOR_PARAMETERS) {
            *value = self.f64(name)?;
        }
        let interior = Interior::from_array(interior);
        if interior.principal_distance_px <= 0.0 {
            return Err(WireError::Invalid {
                field: "c",
                reason: format!(
                    "principal distance {} is not positive",
                    interior.principal_distance_px
                ),
            });
        }
        let (w, x, y, z) = (
            self.f64("qw")?,
            self.f64("qx")?,
            self.f64("qy")?,
            self.f64("qz")?,
        );
        let quaternion = Quaternion::new(w, x, y, z);
        let norm = quaternion.norm();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(WireError::Invalid {
                field: "world_from_camera rotation",
                reason: format!("quaternion norm {norm} is not 1"),
            });
        }
        let translation = Translation3::new(self.f64("tx")?, self.f64("ty")?, self.f64("tz")?);
        Ok(Camera {
            name,
            width_px,
            height_px,
            interior,
            world_from_camera: WorldFromCamera(Isometry3::from_parts(
                translation,
                UnitQuaternion::new_unchecked(quaternion),
            )),
        })
    }

    /// An image's camera index, then its pixel format, which must be
    /// `format` (`named`: which that is, for the error).
    fn camera_index_in(&mut self, format: u8, named: &str) -> Result<u8, WireError> {
        let camera_index = self.u8("camera_index")?;
        let found = self.u8("pixel_format")?;
        if found != format {
            return Err(WireError::Invalid {
                field: "pixel_format",
                reason: format!("{found} is not {named}"),
            });
        }
        Ok(camera_index)
    }

    pub(super) fn camera_image(&mut self) -> Result<CameraImage, WireError> {
        let camera_index =
            self.camera_index_in(pixel_format::GRAY8, "a known format (1 = 8-bit grey)")?;
        let width_px = u32::from(self.u16("width_px")?);
        let height_px = u32::from(self.u16("height_px")?);
        let pixels = self
            .take("pixels", width_px as usize * height_px as usize)?
            .to_vec();
        let image = GrayImage::from_pixels(width_px, height_px, pixels).map_err(|error| {
            WireError::Invalid {
                field: "pixels",
                reason: error.to_string(),
            }
        })?;
        Ok(CameraImage {
            camera_index,
            image,
        })
    }

    /// A set message's body after its header: the sequence number, the
    /// capture time and the per-camera entries (their count `count_field`,
    /// at most [`MAX_CAMERAS`]), each read by `entry`.
    pub(super) fn set<T>(
        &mut self,
        count_field: &'static str,
        mut entry: impl FnMut(&mut Self) -> Result<T, WireError>,
    ) -> Result<(u64, u64, Vec<T>), WireError> {
        let sequence = self.u64("sequence")?;
        let capture_time_us = self.u64("capture_time_us")?;
        let count = self.count(count_field, 0, MAX_CAMERAS)?;
        let entries = (0..count).map(|_| entry(self)).collect::<Result<_, _>>()?;
        Ok((sequence, capture_time_us, entries))
    }

    pub(super) fn frame_set(&mut self) -> Result<FrameSet, WireError> {
        let (sequence, capture_time_us, images) = self.set("image_count", Self::camera_image)?;
        Ok(FrameSet {
            sequence,
            capture_time_us,
            images,
        })
    }

    pub(super) fn preview_set(&mut self) -> Result<PreviewSet, WireError> {
        let (sequence, capture_time_us, images) = self.set("image_count", Self::preview_image)?;
        Ok(PreviewSet {
            sequence,
            capture_time_us,
            images,
        })
    }

    pub(super) fn target_set(&mut self) -> Result<TargetSet, WireError> {
        let (sequence, capture_time_us, cameras) =
            self.set("camera_count", Self::camera_targets)?;
        Ok(TargetSet {
            sequence,
            capture_time_us,
            cameras,
        })
    }

    fn camera_targets(&mut self) -> Result<CameraTargets, WireError> {
        let camera_index = self.u8("camera_index")?;
        let count = self.length("target_count", MAX_TARGETS_PER_CAMERA)?;
        // 20 bytes a target: a count the message cannot hold is refused
        // before anything is allocated for it.
        self.ensure("targets", count * 20)?;
        let targets = (0..count)
            .map(|_| {
                Ok(WireTarget {
                    x_px: self.f64("x_px")?,
                    y_px: self.f64("y_px")?,
                    pixel_count: self.u32("pixel_count")?,
                })
            })
            .collect::<Result<_, WireError>>()?;
        Ok(CameraTargets {
            camera_index,
            targets,
        })
    }

    pub(super) fn recording_list(&mut self) -> Result<Vec<RecordingSummary>, WireError> {
        let count = usize::from(self.u16("count")?);
        if count > MAX_RECORDINGS_LISTED {
            return Err(WireError::Invalid {
                field: "count",
                reason: format!("{count} exceeds {MAX_RECORDINGS_LISTED}"),
            });
        }
        (0..count)
            .map(|_| {
                Ok(RecordingSummary {
                    name: self.string("name")?,
                    frame_sets: self.u64("frame_sets")?,
                    duration_s: self.f64("duration_s")?,
                    frame_rate_hz: self.f64("frame_rate_hz")?,
                    camera_count: self.u8("camera_count")?,
                })
            })
            .collect()
    }

    pub(super) fn preview_image(&mut self) -> Result<PreviewImage, WireError> {
        let camera_index =
            self.camera_index_in(pixel_format::JPEG, "a preview format (2 = JPEG)")?;
        let downscale = self.u8("downscale")?;
        if !(1..=MAX_PREVIEW_DOWNSCALE).contains(&downscale) {
            return Err(WireError::Invalid {
                field: "downscale",
                reason: format!("{downscale} is outside 1..={MAX_PREVIEW_DOWNSCALE}"),
            });
        }
        let width_px = u32::from(self.u16("width_px")?);
        let height_px = u32::from(self.u16("height_px")?);
        let byte_count = self.length("byte_count", MAX_PREVIEW_BYTES)?;
        let jpeg = self.take("jpeg", byte_count)?.to_vec();
        Ok(PreviewImage {
            camera_index,
            downscale,
            width_px,
            height_px,
            jpeg,
        })
    }

    pub(super) fn finish(&self) -> Result<(), WireError> {
        match self.bytes.len() - self.offset {
            0 => Ok(()),
            extra => Err(WireError::TrailingBytes { extra }),
        }
    }
}
