//! Forward intersection: the 3-D point where the rays of one target in
//! several calibrated views meet (section 2.3 of the paper).
//!
//! Each ray `k` has an origin `C_k` (the projection centre), a unit direction
//! `d_k` and an angular standard deviation `σ_k = σ_px / c` (image precision
//! over principal distance). The point minimises the weighted sum of squared
//! perpendicular distances to the rays,
//!
//! ```text
//! X̂ = argmin Σ w_k |(I − d_k d_kᵀ)(X − C_k)|²,   w_k = 1 / (σ_k s_k)²
//! ```
//!
//! where `s_k = (X − C_k)·d_k` is the distance along ray `k`, so that
//! `σ_k s_k` is the ray's lateral standard deviation in metres at the point.
//! The normal equations are `N X = Σ w_k P_k C_k` with `P_k = I − d_k d_kᵀ`
//! and `N = Σ w_k P_k`; the first solution uses `s_k = 1`, a second one the
//! distances found. `N⁻¹` is the point's covariance (m²): for image errors of
//! the stated σ this is the precision of the intersection, to first order.

use nalgebra::{Matrix3, Point2, Point3, Unit, Vector3};
use thiserror::Error;

use crate::camera::Camera;

/// One observation ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Where the ray starts (the camera's projection centre), world frame, m.
    pub origin_in_world: Point3<f64>,
    /// Its direction, world frame.
    pub direction_in_world: Unit<Vector3<f64>>,
    /// Angular standard deviation, radians.
    pub sigma_rad: f64,
}

impl Ray {
    /// The ray of image point `uv_px` observed with standard deviation
    /// `sigma_px` in `camera`; `None` where the camera's distortion model
    /// cannot be inverted.
    #[must_use]
    pub fn from_image(camera: &Camera, uv_px: &Point2<f64>, sigma_px: f64) -> Option<Self> {
        Some(Self {
            origin_in_world: camera.world_from_camera.centre_in_world(),
            direction_in_world: Unit::new_unchecked(camera.ray_direction_in_world(uv_px)?),
            sigma_rad: sigma_px / camera.interior.principal_distance_px,
        })
    }
}

/// A forward-intersected point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intersection {
    /// The point, world frame, metres.
    pub point_in_world: Point3<f64>,
    /// Its covariance from the rays' standard deviations, m².
    pub covariance_m2: Matrix3<f64>,
    /// RMS perpendicular distance from the point to the rays, metres.
    pub ray_rms_m: f64,
    /// `√(Σ (distance / lateral σ)² / rays)`: about `√((2n − 3) / n)` when the
    /// stated σ is right and the rays belong together (1 for three rays).
    pub normalised_rms: f64,
}

impl Intersection {
    /// The standard deviation of the position, `√trace(Σ)`, metres.
    #[must_use]
    pub fn sigma_m(&self) -> f64 {
        self.covariance_m2.trace().max(0.0).sqrt()
    }
}

/// Why rays could not be intersected.
#[derive(Debug, Error, PartialEq)]
pub enum IntersectError {
    /// Fewer than two rays.
    #[error("forward intersection needs at least two rays, got {0}")]
    TooFewRays(usize),
    /// A ray's σ is not a positive finite number.
    #[error("ray {index}: σ {sigma_rad} rad is not a positive finite number")]
    BadSigma {
        /// Which ray.
        index: usize,
        /// Its σ.
        sigma_rad: f64,
    },
    /// The rays are (nearly) parallel: the point is not determined.
    #[error("the rays are parallel; the point is not determined")]
    Degenerate,
    /// The point lies behind one of the cameras.
    #[error("the rays meet behind camera of ray {0}")]
    BehindCamera(usize),
}

/// Smallest ratio of Cholesky pivots (squared) of the normal matrix accepted:
/// rays closer to parallel than about 0.001° are refused.
const DEGENERATE_PIVOT_RATIO: f64 = 1e-10;

/// Intersects `rays` (see the module documentation).
pub fn intersect(rays: &[Ray]) -> Result<Intersection, IntersectError> {
    if rays.len() < 2 {
        return Err(IntersectError::TooFewRays(rays.len()));
    }
    if let Some((index, ray)) = rays
        .iter()
        .enumerate()
        .find(|(_, r)| !(r.sigma_rad.is_finite() && r.sigma_rad > 0.0))
    {
        return Err(IntersectError::BadSigma {
            index,
            sigma_rad: ray.sigma_rad,
        });
    }
    let solve =
        |distances: &dyn Fn(usize) -> f64| -> Result<(Point3<f64>, Matrix3<f64>), IntersectError> {
            let mut normal = Matrix3::zeros();
            let mut rhs = Vector3::zeros();
            for (k, ray) in rays.iter().enumerate() {
                let d = ray.direction_in_world.as_ref();
                let projector = Matrix3::identity() - d * d.transpose();
                let lateral_sigma = ray.sigma_rad * distances(k);
                let weight = 1.0 / (lateral_sigma * lateral_sigma);
                normal += weight * projector;
                rhs += weight * (projector * ray.origin_in_world.coords);
            }
            let cholesky = normal.cholesky().ok_or(IntersectError::Degenerate)?;
            // Relative conditioning from the Cholesky pivots: nearly parallel
            // rays leave one pivot near zero.
            let pivots = cholesky.l_dirty().diagonal().map(|p| p * p);
            if pivots.min() <= pivots.max() * DEGENERATE_PIVOT_RATIO {
                return Err(IntersectError::Degenerate);
            }
            Ok((Point3::from(cholesky.solve(&rhs)), cholesky.inverse()))
        };
    let (first, _) = solve(&|_| 1.0)?;
    let along = |k: usize, point: &Point3<f64>| {
        (point - rays[k].origin_in_world).dot(rays[k].direction_in_world.as_ref())
    };
    if let Some(k) = (0..rays.len()).find(|&k| along(k, &first) <= 0.0) {
        return Err(IntersectError::BehindCamera(k));
    }
    let (point, covariance) = solve(&|k| along(k, &first))?;
    let (mut sum_sq, mut sum_sq_normalised) = (0.0, 0.0);
    for (k, ray) in rays.iter().enumerate() {
        let offset = point - ray.origin_in_world;
        let d = ray.direction_in_world.as_ref();
        let distance = (offset - d * offset.dot(d)).norm();
        sum_sq += distance * distance;
        let lateral_sigma = ray.sigma_rad * along(k, &point).max(f64::EPSILON);
        sum_sq_normalised += (distance / lateral_sigma).powi(2);
    }
    let n = rays.len() as f64;
    Ok(Intersection {
        point_in_world: point,
        covariance_m2: covariance,
        ray_rms_m: (sum_sq / n).sqrt(),
        normalised_rms: (sum_sq_normalised / n).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use rand::SeedableRng as _;
    use rand_distr::Distribution as _;

    use super::*;
    use crate::synth::{SynthConfig, SyntheticScene};

    #[test]
    fn exact_rays_meet_at_the_point() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let truth = Point3::new(0.2, -0.1, 1.3);
        let rays: Vec<Ray> = scene
            .cameras()
            .iter()
            .map(|c| Ray::from_image(c, &c.project(&truth).expect("visible"), 0.1).expect("ray"))
            .collect();
        let found = intersect(&rays).expect("intersects");
        assert!((found.point_in_world - truth).norm() < 1e-9);
        assert!(found.ray_rms_m < 1e-9);
    }

    #[test]
    fn error_matches_the_predicted_precision() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let sigma_px = 0.05;
        let noise = rand_distr::Normal::new(0.0, sigma_px).expect("valid");
        let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
        let (mut error_sq, mut predicted_sq, mut normalised_sq) = (0.0, 0.0, 0.0);
        let trials = 2000;
        for trial in 0..trials {
            let truth = Point3::new(
                -0.4 + 0.8 * f64::from(trial % 10) / 10.0,
                -0.3 + 0.6 * f64::from(trial % 7) / 7.0,
                0.2 + 1.6 * f64::from(trial % 13) / 13.0,
            );
            let rays: Vec<Ray> = scene
                .cameras()
                .iter()
                .map(|camera| {
                    let uv = camera.project(&truth).expect("visible");
                    let noisy =
                        Point2::new(uv.x + noise.sample(&mut rng), uv.y + noise.sample(&mut rng));
                    Ray::from_image(camera, &noisy, sigma_px).expect("ray")
                })
                .collect();
            let found = intersect(&rays).expect("intersects");
            error_sq += (found.point_in_world - truth).norm_squared();
            predicted_sq += found.sigma_m().powi(2);
            normalised_sq += found.normalised_rms.powi(2);
        }
        let ratio = (error_sq / predicted_sq).sqrt();
        assert!(
            (0.8..1.25).contains(&ratio),
            "actual/predicted 3-D error {ratio:.3}"
        );
        // Each ray's offset has two components: three rays and a 3-D point leave
        // 2·3 − 3 = 3 degrees of freedom, so Σ(d/σ)² ≈ 3 and its mean per ray ≈ 1.
        let normalised = (normalised_sq / f64::from(trials)).sqrt();
        assert!(
            (0.85..1.15).contains(&normalised),
            "normalised RMS {normalised:.3}"
        );
    }

    #[test]
    fn bad_input_is_refused() {
        let ray = Ray {
            origin_in_world: Point3::origin(),
            direction_in_world: Vector3::z_axis(),
            sigma_rad: 1e-4,
        };
        assert_eq!(intersect(&[ray]), Err(IntersectError::TooFewRays(1)));
        let shifted = Ray {
            origin_in_world: Point3::new(1.0, 0.0, 0.0),
            ..ray
        };
        assert_eq!(intersect(&[ray, shifted]), Err(IntersectError::Degenerate));
        let nan = Ray {
            sigma_rad: f64::NAN,
            ..shifted
        };
        assert!(matches!(
            intersect(&[ray, nan]),
            Err(IntersectError::BadSigma { index: 1, .. })
        ));
        let away = Ray {
            origin_in_world: Point3::new(1.0, 0.0, 0.0),
            direction_in_world: Unit::new_normalize(Vector3::new(1.0, 0.0, -1.0)),
            sigma_rad: 1e-4,
        };
        let towards = Ray {
            direction_in_world: Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)),
            ..ray
        };
        assert!(matches!(
            intersect(&[towards, away]),
            Err(IntersectError::BehindCamera(_))
        ));
    }
}
