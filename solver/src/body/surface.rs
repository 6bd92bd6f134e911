//! The posed ellipsoid body as a surface: one spheroid per bone
//! ([`crate::body`]), ray cast. Where a camera ray meets the body first
//! ([`BodySurface::first_hit`]), which pixels the body covers
//! ([`BodySurface::coverage`]: the model's projected silhouette, the start
//! of a snake) and where its projected outline lies along a line in the
//! image ([`BodySurface::outline_offset_px`]: the truth silhouettes are
//! measured against). [`crate::synth::surface`] renders it textured.
//!
//! Bone `j`'s spheroid, in its joint frame, is
//! `(x/ω)² + (y/ω)² + ((z − l)/l)² = 1`; with the ray in that frame scaled by
//! the radii, `o + t d`, the nearest hit is the smaller root of
//! `|o + t d|² = 1`. Only the spheroids whose projected bounding box holds
//! a pixel are tried for it.

use nalgebra::{Isometry3, Point2, Point3, Vector2, Vector3};

use super::{BodyModel, PoseLengthError};
use crate::camera::Camera;
use crate::image::Mask;

/// Where a ray meets the body first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceHit {
    /// Distance from the ray's origin, metres (along a unit direction).
    pub distance_m: f64,
    /// The joint whose bone's spheroid was hit.
    pub joint: usize,
    /// The point, world frame, metres.
    pub point_in_world: Point3<f64>,
    /// The outward unit normal there, world frame.
    pub normal_in_world: Vector3<f64>,
}

/// One bone's spheroid, placed.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Spheroid {
    pub(crate) joint: usize,
    pub(crate) world_from_joint: Isometry3<f64>,
    half_width_m: f64,
    half_length_m: f64,
}

impl Spheroid {
    /// The nearer root of the ray against the spheroid, if in front.
    fn hit(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> Option<f64> {
        let local_origin = self.world_from_joint.inverse_transform_point(origin);
        let local_direction = self.world_from_joint.inverse_transform_vector(direction);
        let radii = Vector3::new(self.half_width_m, self.half_width_m, self.half_length_m);
        let o = (local_origin.coords - Vector3::new(0.0, 0.0, self.half_length_m))
            .component_div(&radii);
        let d = local_direction.component_div(&radii);
        let (a, b, c) = (d.norm_squared(), o.dot(&d), o.norm_squared() - 1.0);
        let discriminant = b * b - a * c;
        if discriminant < 0.0 || a <= 0.0 {
            return None;
        }
        let root = discriminant.sqrt();
        let near = (-b - root) / a;
        let t = if near > 0.0 { near } else { (-b + root) / a };
        (t > 0.0).then_some(t)
    }

    /// The outward unit normal at a world point on the spheroid.
    fn normal(&self, point_in_world: &Point3<f64>) -> Vector3<f64> {
        let p = self
            .world_from_joint
            .inverse_transform_point(point_in_world);
        let (w2, l2) = (
            self.half_width_m * self.half_width_m,
            self.half_length_m * self.half_length_m,
        );
        let gradient = Vector3::new(p.x / w2, p.y / w2, (p.z - self.half_length_m) / l2);
        self.world_from_joint.transform_vector(
            &gradient
                .try_normalize(f64::MIN_POSITIVE)
                .unwrap_or_default(),
        )
    }

    /// The corners of its bounding box in the joint frame, in the world.
    fn box_corners(&self) -> [Point3<f64>; 8] {
        let (w, l2) = (self.half_width_m, 2.0 * self.half_length_m);
        let mut corners = [Point3::origin(); 8];
        for (k, corner) in corners.iter_mut().enumerate() {
            let local = Point3::new(
                if k & 1 == 0 { -w } else { w },
                if k & 2 == 0 { -w } else { w },
                if k & 4 == 0 { 0.0 } else { l2 },
            );
            *corner = self.world_from_joint.transform_point(&local);
        }
        corners
    }
}

/// The posed ellipsoid body as a surface to render and to measure against.
#[derive(Clone, Debug)]
pub struct BodySurface {
    pub(crate) spheroids: Vec<Spheroid>,
}

impl BodySurface {
    /// The body `model` of shape `shape` (metres) in pose `pose`.
    ///
    /// # Errors
    /// A shape or pose of another length than the model's.
    pub fn new(model: &BodyModel, shape: &[f64], pose: &[f64]) -> Result<Self, PoseLengthError> {
        let kinematics = model.forward(shape, pose)?;
        // In range: `forward` checked the shape's length.
        let value = |k: usize| shape.get(k).copied().unwrap_or(0.0);
        let spheroids = model
            .joints
            .iter()
            .zip(&kinematics.world_from_joint)
            .enumerate()
            .filter_map(|(joint, (j, frame))| {
                let (half_width_m, half_length_m) = (value(j.width), 0.5 * value(j.length));
                (half_width_m > 0.0 && half_length_m > 0.0).then_some(Spheroid {
                    joint,
                    world_from_joint: *frame,
                    half_width_m,
                    half_length_m,
                })
            })
            .collect();
        Ok(Self { spheroids })
    }

    /// No body: the empty scene (the background alone, a clean plate).
    #[must_use]
    pub fn empty() -> Self {
        Self {
            spheroids: Vec::new(),
        }
    }

    /// The first point of the body on the ray from `origin` along
    /// `direction` (unit), if any.
    #[must_use]
    pub fn first_hit(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> Option<SurfaceHit> {
        Self::first_hit_among(origin, direction, self.spheroids.iter())
    }

    pub(crate) fn first_hit_among<'a>(
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        candidates: impl Iterator<Item = &'a Spheroid>,
    ) -> Option<SurfaceHit> {
        let (t, spheroid) = candidates
            .filter_map(|s| s.hit(origin, direction).map(|t| (t, s)))
            .min_by(|a, b| a.0.total_cmp(&b.0))?;
        let point_in_world = origin + direction * t;
        Some(SurfaceHit {
            distance_m: t,
            joint: spheroid.joint,
            point_in_world,
            normal_in_world: spheroid.normal(&point_in_world),
        })
    }

    /// The pixel rectangle `[u0, u1) × [v0, v1)` of each spheroid in
    /// `camera`'s image (the whole image where its box reaches behind the
    /// camera), clipped to the image.
    pub(crate) fn footprints(&self, camera: &Camera) -> Vec<[u32; 4]> {
        let (w, h) = (camera.width_px, camera.height_px);
        self.spheroids
            .iter()
            .map(|s| {
                let corners: Option<Vec<Point2<f64>>> =
                    s.box_corners().iter().map(|c| camera.project(c)).collect();
                let Some(corners) = corners else {
                    return [0, w, 0, h];
                };
                let (mut lo, mut hi) = (
                    Point2::new(f64::INFINITY, f64::INFINITY),
                    Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
                );
                for c in &corners {
                    lo = lo.inf(c);
                    hi = hi.sup(c);
                }
                // One pixel of margin for the lens' bending of box edges.
                let clip = |x: f64, n: u32| (x.max(0.0) as u32).min(n);
                [
                    clip((lo.x - 1.0).floor(), w),
                    clip((hi.x + 2.0).ceil(), w),
                    clip((lo.y - 1.0).floor(), h),
                    clip((hi.y + 2.0).ceil(), h),
                ]
            })
            .collect()
    }

    /// The pixels of `camera`'s image whose centre's ray meets the body: the
    /// body's projected silhouette.
    #[must_use]
    pub fn coverage(&self, camera: &Camera) -> Mask {
        let (w, h) = (camera.width_px, camera.height_px);
        let footprints = self.footprints(camera);
        let centre = camera.world_from_camera.centre_in_world();
        let mut bits = vec![false; camera.pixel_count()];
        for (spheroid, [u0, u1, v0, v1]) in self.spheroids.iter().zip(&footprints) {
            for v in *v0..*v1 {
                for u in *u0..*u1 {
                    let k = v as usize * w as usize + u as usize;
                    if bits[k] {
                        continue;
                    }
                    let pixel = Point2::new(f64::from(u), f64::from(v));
                    bits[k] = camera
                        .ray_direction_in_world(&pixel)
                        .is_some_and(|direction| spheroid.hit(&centre, &direction).is_some());
                }
            }
        }
        Mask::from_bits(w, h, bits).unwrap_or_else(|_| Mask::filled(w, h, false))
    }

    /// Whether the ray of `camera` through image point `pixel` meets the body.
    fn covers(&self, camera: &Camera, pixel: &Point2<f64>) -> bool {
        let centre = camera.world_from_camera.centre_in_world();
        camera
            .ray_direction_in_world(pixel)
            .is_some_and(|direction| self.first_hit(&centre, &direction).is_some())
    }

    /// The signed distance, pixels, from image point `point` along the unit
    /// image direction `normal` to the nearest place within `reach_px` where
    /// the body's projection begins or ends (positive along `normal`), to
    /// 0.001 px; `None` when there is none within reach. Scanned in quarter
    /// pixels, then bisected.
    #[must_use]
    pub fn outline_offset_px(
        &self,
        camera: &Camera,
        point: &Point2<f64>,
        normal: &Vector2<f64>,
        reach_px: f64,
    ) -> Option<f64> {
        const STEP_PX: f64 = 0.25;
        let at = |s: f64| self.covers(camera, &(point + normal * s));
        let steps = (reach_px / STEP_PX).ceil() as i64;
        let inside_here = at(0.0);
        // Outwards from the point, both ways at once: the first change of
        // coverage is the nearest.
        for k in 1..=steps {
            for sign in [1.0, -1.0] {
                let (near, far) = (sign * STEP_PX * (k - 1) as f64, sign * STEP_PX * k as f64);
                if at(far) == inside_here {
                    continue;
                }
                let (mut a, mut b) = (near, far);
                while (b - a).abs() > 1e-3 {
                    let middle = 0.5 * (a + b);
                    if at(middle) == inside_here {
                        a = middle;
                    } else {
                        b = middle;
                    }
                }
                return Some(0.5 * (a + b));
            }
        }
        None
    }
}
