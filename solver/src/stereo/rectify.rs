//! Rectification of a calibrated camera pair (after Fusiello, Trucco and
//! Verri 2000): both cameras turned about their centres to one rotation
//! whose `x` axis runs along the baseline, with one principal distance and
//! one vertical principal point, so that a world point appears on the same
//! row of both rectified images and its depth follows from the horizontal
//! offset alone.
//!
//! With centres `C_a`, `C_b` and optical axes `z_a`, `z_b` (world):
//!
//! ```text
//! e₁ = (C_b − C_a) / |C_b − C_a|,  e₂ = (z_a + z_b) × e₁ / |…|,  e₃ = e₁ × e₂
//! ```
//!
//! are the rectified camera's axes (`x` right, `y` down, `z` forward, as
//! every camera here). Each rectified image is as large as the original's
//! outline seen in the rectified frame (its border sampled and undistorted,
//! so lens distortion is removed too); both share the rows. A rectified
//! pixel is looked up in the original image through a per-pixel map
//! computed once per pair, with bilinear interpolation.
//!
//! In rectified pixels, a point at depth `Z` (along `e₃`) seen at `u_a` and
//! `u_b` has the disparity `d = (u_a − u₀ₐ) − (u_b − u₀ᵦ) = c B / Z`.

use nalgebra::{Point2, Point3, Rotation3, UnitQuaternion, Vector3};

use super::config::StereoError;
use crate::camera::{Camera, Interior, WorldFromCamera};
use crate::image::{GrayImage, Mask};

/// Points sampled along each side of an image's border to find its outline
/// in the rectified frame.
const BORDER_SAMPLES: u32 = 32;

/// A rectified image may be at most this many times the original's width or
/// height (a pair that converges so much that it would be larger cannot be
/// rectified usefully onto one plane).
const MAX_GROWTH: f64 = 3.0;

/// A rectified image: grey values as floats, with the pixels that fall
/// outside the original image marked.
#[derive(Clone, Debug, PartialEq)]
pub struct RectifiedImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Grey levels, row by row (0 where not covered).
    pub values: Vec<f32>,
    /// The bounding box of the covered pixels, `[x0, x1) × [y0, y1)` as
    /// `[x0, x1, y0, y1]` (all zero when none is).
    pub covered_box: [usize; 4],
    /// Whether the pixel lies inside the original image.
    pub covered: Vec<bool>,
}

/// A camera pair turned onto one image plane.
#[derive(Clone, Debug, PartialEq)]
pub struct RectifiedPair {
    /// The rectified cameras `a` and `b`: pinhole, one rotation, one
    /// principal distance and one vertical principal point.
    pub cameras: [Camera; 2],
    /// The original cameras, as calibrated.
    pub originals: [Camera; 2],
    /// Distance between the projection centres, metres.
    pub baseline_m: f64,
    /// Per rectified pixel of each camera, where it lies in the original
    /// image (pixels; `NaN` outside it).
    maps: [Vec<[f32; 2]>; 2],
}

impl RectifiedPair {
    /// Rectifies cameras `a` (the left one, for upright images: the
    /// rectified `x` runs from `a` towards `b`) and `b`.
    ///
    /// # Errors
    /// Coincident projection centres, optical axes that cancel, or a pair
    /// that converges too strongly for one image plane.
    pub fn new(a: &Camera, b: &Camera) -> Result<Self, StereoError> {
        let (centre_a, centre_b) = (
            a.world_from_camera.centre_in_world(),
            b.world_from_camera.centre_in_world(),
        );
        let baseline = centre_b - centre_a;
        let baseline_m = baseline.norm();
        let e1 = baseline
            .try_normalize(1e-6)
            .ok_or(StereoError::CoincidentCentres)?;
        let axis = |c: &Camera| c.world_from_camera.0.rotation * Vector3::z();
        let e2 = (axis(a) + axis(b))
            .cross(&e1)
            .try_normalize(1e-6)
            .ok_or(StereoError::AlongTheBaseline)?;
        let e3 = e1.cross(&e2);
        let rotation =
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[e1, e2, e3]));
        let principal_distance_px =
            0.5 * (a.interior.principal_distance_px + b.interior.principal_distance_px);
        let outline_a = outline(a, &rotation, principal_distance_px)?;
        let outline_b = outline(b, &rotation, principal_distance_px)?;
        // Shared rows; each image its own columns.
        let (top, bottom) = (
            outline_a.1.min(outline_b.1).floor(),
            outline_a.3.max(outline_b.3).ceil(),
        );
        let height = (bottom - top) as u32 + 1;
        let rectified = |original: &Camera, (left, _, right, _): (f64, f64, f64, f64)| {
            let width = (right.ceil() - left.floor()) as u32 + 1;
            let grown = f64::from(width) / f64::from(original.width_px) > MAX_GROWTH
                || f64::from(height) / f64::from(original.height_px) > MAX_GROWTH;
            if grown {
                return Err(StereoError::TooConvergent {
                    camera: original.name.clone(),
                });
            }
            Ok(Camera {
                name: format!("{} (rectified)", original.name),
                width_px: width,
                height_px: height,
                interior: Interior::pinhole(
                    principal_distance_px,
                    Point2::new(-left.floor(), -top),
                ),
                world_from_camera: WorldFromCamera(nalgebra::Isometry3::from_parts(
                    original.world_from_camera.0.translation,
                    rotation,
                )),
            })
        };
        let cameras = [rectified(a, outline_a)?, rectified(b, outline_b)?];
        let maps = [map(&cameras[0], a), map(&cameras[1], b)];
        Ok(Self {
            cameras,
            originals: [a.clone(), b.clone()],
            baseline_m,
            maps,
        })
    }

    /// `image` of camera `side` (0 = `a`, 1 = `b`) rectified.
    ///
    /// # Errors
    /// An image of another size than that camera's.
    pub fn rectify(&self, side: usize, image: &GrayImage) -> Result<RectifiedImage, StereoError> {
        self.rectify_masked(side, image, None)
    }

    /// `image` rectified with only the pixels of `foreground` (original
    /// image, nearest pixel) marked covered, so that no correlation window
    /// reaches past the body's outline.
    ///
    /// # Errors
    /// An image or mask of another size than that camera's.
    pub fn rectify_masked(
        &self,
        side: usize,
        image: &GrayImage,
        foreground: Option<&Mask>,
    ) -> Result<RectifiedImage, StereoError> {
        let (Some(original), Some(map)) = (self.originals.get(side), self.maps.get(side)) else {
            return Err(StereoError::NoSuchSide { side });
        };
        if (image.width(), image.height()) != (original.width_px, original.height_px) {
            return Err(StereoError::ImageSize {
                camera: original.name.clone(),
                expected: (original.width_px, original.height_px),
                found: (image.width(), image.height()),
            });
        }
        if let Some(mask) = foreground
            && (mask.width(), mask.height()) != (original.width_px, original.height_px)
        {
            return Err(StereoError::ImageSize {
                camera: format!("{} (foreground mask)", original.name),
                expected: (original.width_px, original.height_px),
                found: (mask.width(), mask.height()),
            });
        }
        let (w, h) = (image.width() as usize, image.height() as usize);
        let pixels = image.pixels();
        let at = |x: usize, y: usize| f32::from(pixels[y * w + x]);
        let rectified = &self.cameras[side];
        let (rw, rh) = (rectified.width_px as usize, rectified.height_px as usize);
        let mut values = vec![0.0; map.len()];
        let mut covered = vec![false; map.len()];
        // Only the rectified pixels that can fall on the foreground.
        let (x0, x1, y0, y1) = match foreground {
            Some(mask) => self.rectified_bounds(side, mask).unwrap_or((0, 0, 0, 0)),
            None => (0, rw, 0, rh),
        };
        let (mut box_lo, mut box_hi) = ((usize::MAX, usize::MAX), (0, 0));
        for y in y0..y1 {
            for x in x0..x1 {
                let k = y * rw + x;
                let [u, v] = map[k];
                // Outside the image or the foreground: not covered, and not
                // interpolated (no window that holds it is used).
                let inside = u.is_finite()
                    && v.is_finite()
                    && foreground.is_none_or(|mask| mask.get((u + 0.5) as u32, (v + 0.5) as u32));
                if !inside {
                    continue;
                }
                // Bilinear, clamped at the image's last row and column.
                let (u, v) = (u.clamp(0.0, (w - 1) as f32), v.clamp(0.0, (h - 1) as f32));
                let (u0, v0) = (u as usize, v as usize);
                let (u1, v1) = ((u0 + 1).min(w - 1), (v0 + 1).min(h - 1));
                let (fx, fy) = (u - u0 as f32, v - v0 as f32);
                let top = at(u0, v0) + fx * (at(u1, v0) - at(u0, v0));
                let bottom = at(u0, v1) + fx * (at(u1, v1) - at(u0, v1));
                values[k] = top + fy * (bottom - top);
                covered[k] = true;
                box_lo = (box_lo.0.min(x), box_lo.1.min(y));
                box_hi = (box_hi.0.max(x + 1), box_hi.1.max(y + 1));
            }
        }
        let covered_box = if box_hi.0 > 0 {
            [box_lo.0, box_hi.0, box_lo.1, box_hi.1]
        } else {
            [0; 4]
        };
        Ok(RectifiedImage {
            width: self.cameras[side].width_px as usize,
            height: self.cameras[side].height_px as usize,
            values,
            covered_box,
            covered,
        })
    }

    /// The rectified pixels `[x0, x1) × [y0, y1)` of camera `side` that can
    /// see a set pixel of `mask` (its bounding box's outline mapped, with a
    /// margin); `None` when the mask is empty.
    fn rectified_bounds(&self, side: usize, mask: &Mask) -> Option<(usize, usize, usize, usize)> {
        /// Pixels added around the mapped outline (its sides bend between
        /// the samples).
        const MARGIN_PX: f64 = 3.0;
        let (original, rectified) = (&self.originals[side], &self.cameras[side]);
        let w = mask.width() as usize;
        let (mut u0, mut u1, mut v0, mut v1) = (usize::MAX, 0, usize::MAX, 0);
        for (k, _) in mask.bits().iter().enumerate().filter(|(_, b)| **b) {
            let (u, v) = (k % w, k / w);
            (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
        }
        if u0 > u1 {
            return None;
        }
        let centre = original.world_from_camera.centre_in_world();
        let (mut lo, mut hi) = (
            Point2::new(f64::INFINITY, f64::INFINITY),
            Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        let (a, b, c, d) = (
            u0 as f64 - 0.5,
            u1 as f64 + 0.5,
            v0 as f64 - 0.5,
            v1 as f64 + 0.5,
        );
        for k in 0..=BORDER_SAMPLES {
            let t = f64::from(k) / f64::from(BORDER_SAMPLES);
            for (u, v) in [
                (a + t * (b - a), c),
                (a + t * (b - a), d),
                (a, c + t * (d - c)),
                (b, c + t * (d - c)),
            ] {
                let seen = original
                    .ray_direction_in_world(&Point2::new(u, v))
                    .and_then(|ray| rectified.project(&(centre + ray)));
                let Some(uv) = seen else {
                    // A ray the rectified camera cannot see: take it all.
                    return Some((
                        0,
                        rectified.width_px as usize,
                        0,
                        rectified.height_px as usize,
                    ));
                };
                lo = lo.inf(&uv);
                hi = hi.sup(&uv);
            }
        }
        let clip = |x: f64, n: u32| (x.max(0.0) as usize).min(n as usize);
        Some((
            clip((lo.x - MARGIN_PX).floor(), rectified.width_px),
            clip((hi.x + MARGIN_PX).ceil() + 1.0, rectified.width_px),
            clip((lo.y - MARGIN_PX).floor(), rectified.height_px),
            clip((hi.y + MARGIN_PX).ceil() + 1.0, rectified.height_px),
        ))
    }

    /// Where rectified pixel `(x, y)` of camera `side` lies in the original
    /// image, if inside it.
    #[must_use]
    pub fn original_pixel(&self, side: usize, x: usize, y: usize) -> Option<Point2<f64>> {
        let camera = self.cameras.get(side)?;
        let &[u, v] = self.maps.get(side)?.get(y * camera.width_px as usize + x)?;
        (u.is_finite() && v.is_finite()).then(|| Point2::new(f64::from(u), f64::from(v)))
    }

    /// The rectified disparities `(nearest, farthest)`, pixels, of points at
    /// depths (along the rectified axis) between `near_m` and `far_m`.
    #[must_use]
    pub fn disparity_range_px(&self, near_m: f64, far_m: f64) -> (f64, f64) {
        let cb = self.cameras[0].interior.principal_distance_px * self.baseline_m;
        (cb / near_m, cb / far_m)
    }

    /// The depth range, along the rectified axis, of `points_in_world`
    /// widened by `margin_m` on either side (the body's joints, say, so that
    /// the search covers the body and nothing else); `None` when no point is
    /// in front of the cameras.
    #[must_use]
    pub fn depth_range_of(
        &self,
        points_in_world: &[Point3<f64>],
        margin_m: f64,
    ) -> Option<(f64, f64)> {
        let depths = points_in_world
            .iter()
            .map(|p| self.cameras[0].point_in_camera(p).z)
            .filter(|z| *z > 0.0);
        let (near, far) = depths.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| {
            (lo.min(z), hi.max(z))
        });
        (near <= far).then(|| ((near - margin_m).max(0.05), far + margin_m))
    }
}

/// The original image's outline in the rectified image plane: `(left, top,
/// right, bottom)`, pixels from the rectified principal point.
fn outline(
    original: &Camera,
    rotation: &UnitQuaternion<f64>,
    principal_distance_px: f64,
) -> Result<(f64, f64, f64, f64), StereoError> {
    let (w, h) = (
        f64::from(original.width_px) - 0.5,
        f64::from(original.height_px) - 0.5,
    );
    let mut bounds = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    let too_convergent = || StereoError::TooConvergent {
        camera: original.name.clone(),
    };
    for k in 0..BORDER_SAMPLES {
        let t = f64::from(k) / f64::from(BORDER_SAMPLES);
        for (u, v) in [
            (-0.5 + t * (w + 0.5), -0.5),
            (w, -0.5 + t * (h + 0.5)),
            (w - t * (w + 0.5), h),
            (-0.5, h - t * (h + 0.5)),
        ] {
            let direction = original
                .ray_direction_in_world(&Point2::new(u, v))
                .ok_or_else(too_convergent)?;
            let r = rotation.inverse_transform_vector(&direction);
            if r.z < 0.1 {
                return Err(too_convergent());
            }
            let (x, y) = (
                principal_distance_px * r.x / r.z,
                principal_distance_px * r.y / r.z,
            );
            bounds = (
                bounds.0.min(x),
                bounds.1.min(y),
                bounds.2.max(x),
                bounds.3.max(y),
            );
        }
    }
    Ok(bounds)
}

/// Per rectified pixel, its position in the original image (`NaN` outside).
fn map(rectified: &Camera, original: &Camera) -> Vec<[f32; 2]> {
    let centre = rectified.world_from_camera.centre_in_world();
    let rotation = rectified.world_from_camera.0.rotation;
    let c = rectified.interior.principal_distance_px;
    let p0 = rectified.interior.principal_point_px;
    let (w, h) = (
        f64::from(original.width_px) - 0.5,
        f64::from(original.height_px) - 0.5,
    );
    let mut map = Vec::with_capacity(rectified.pixel_count());
    for y in 0..rectified.height_px {
        for x in 0..rectified.width_px {
            let ray = Vector3::new(f64::from(x) - p0.x, f64::from(y) - p0.y, c);
            let at = original
                .project(&(centre + rotation * ray))
                .filter(|uv| uv.x >= -0.5 && uv.y >= -0.5 && uv.x < w && uv.y < h);
            map.push(at.map_or([f32::NAN; 2], |uv| [uv.x as f32, uv.y as f32]));
        }
    }
    map
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::camera::Distortion;
    use crate::synth::{SynthConfig, SyntheticScene};

    #[test]
    fn a_world_point_lies_on_one_row_of_both_rectified_images() {
        let config = SynthConfig {
            distortion: Distortion {
                k1: -0.12,
                k2: 0.03,
                ..Distortion::NONE
            },
            ..SynthConfig::default()
        };
        let scene = SyntheticScene::new(config);
        let [a, b, ..] = scene.cameras() else {
            panic!("three cameras");
        };
        let pair = RectifiedPair::new(a, b).expect("rectified");
        assert!((pair.baseline_m - 2.6).abs() < 1e-9);
        for point in [
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(0.4, -0.3, 1.7),
            Point3::new(-0.5, 0.6, 0.1),
        ] {
            let (ua, ub) = (
                pair.cameras[0].project(&point).expect("in front"),
                pair.cameras[1].project(&point).expect("in front"),
            );
            assert!((ua.y - ub.y).abs() < 1e-9, "{ua} {ub}");
            // The disparity gives the depth back.
            let depth = pair.cameras[0].point_in_camera(&point).z;
            let disparity = (ua.x - pair.cameras[0].interior.principal_point_px.x)
                - (ub.x - pair.cameras[1].interior.principal_point_px.x);
            let (d, _) = pair.disparity_range_px(depth, depth);
            assert!((disparity - d).abs() < 1e-9);
            // The map leads back to where the original camera (with its
            // distortion) sees the point.
            for side in 0..2 {
                let rectified = pair.cameras[side].project(&point).expect("in front");
                let (x, y) = (rectified.x.round() as usize, rectified.y.round() as usize);
                let mapped = pair.original_pixel(side, x, y).expect("inside");
                let ray = pair.cameras[side]
                    .ray_direction_in_world(&Point2::new(x as f64, y as f64))
                    .expect("ray");
                let centre = pair.cameras[side].world_from_camera.centre_in_world();
                let seen = pair.originals[side]
                    .project(&(centre + ray * 3.0))
                    .expect("in front");
                assert!((mapped - seen).norm() < 1e-3, "{mapped} {seen}");
            }
        }
    }

    #[test]
    fn rectifying_keeps_the_image_and_checks_its_size() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let [a, b, ..] = scene.cameras() else {
            panic!("three cameras");
        };
        let pair = RectifiedPair::new(a, b).expect("rectified");
        // A horizontal ramp stays a smooth function of the original column.
        let (w, h) = (a.width_px, a.height_px);
        let ramp: Vec<u8> = (0..w * h).map(|i| ((i % w) / 3) as u8).collect();
        let image = GrayImage::from_pixels(w, h, ramp).expect("image");
        let rectified = pair.rectify(0, &image).expect("rectified");
        let covered = rectified.covered.iter().filter(|c| **c).count();
        assert!(covered as f64 > 0.9 * f64::from(w * h), "{covered}");
        for (k, value) in rectified.values.iter().enumerate() {
            if rectified.covered[k] {
                let (x, y) = (k % rectified.width, k / rectified.width);
                let uv = pair.original_pixel(0, x, y).expect("inside");
                let expected = (uv.x.clamp(0.0, f64::from(w - 1)) / 3.0).floor();
                assert!(
                    (f64::from(*value) - expected).abs() <= 1.0,
                    "{value} at {uv}"
                );
            }
        }
        let wrong = GrayImage::new(w / 2, h);
        assert!(matches!(
            pair.rectify(1, &wrong),
            Err(StereoError::ImageSize { .. })
        ));
        assert!(matches!(
            RectifiedPair::new(a, a),
            Err(StereoError::CoincidentCentres)
        ));
    }
}
