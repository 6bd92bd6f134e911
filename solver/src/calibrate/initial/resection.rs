//! A camera resected from 3-D points (the DLT), its pose refined by
//! Gauss–Newton, and robust triangulation for the points the chain adds.

use nalgebra::{
    Isometry3, Point2, Point3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
};

use super::ransac::{Pixels, WorldMatches};
use crate::calibrate::frames::{camera_with, reprojection_px};
use crate::calibrate::input::ImageSize;
use crate::camera::{Camera, Interior, WorldFromCamera};
use crate::intersect::{Ray, intersect};
use crate::orient::{decompose_projection, resect_dlt};

/// A camera of `size` from the DLT of `matches`: with a known interior the
/// DLT is solved in its normalised coordinates and only the pose is kept,
/// else the interior is the decomposition's principal distance with the
/// principal point at the image centre.
pub(super) fn resected_camera(
    matches: &[(Point3<f64>, Pixels)],
    size: &ImageSize,
    known: Option<Interior>,
) -> Option<Camera> {
    let (observed, interior): (WorldMatches, Option<Interior>) = match known {
        Some(interior) => (
            matches
                .iter()
                .filter_map(|(p, uv)| Some((*p, interior.normalised_from_image(uv)?)))
                .collect(),
            Some(interior),
        ),
        None => (matches.to_vec(), None),
    };
    let d = decompose_projection(&resect_dlt(&observed)?)?;
    if !(d.principal_distance_px > 0.0 && d.principal_distance_px.is_finite()) {
        return None;
    }
    let interior = interior.unwrap_or_else(|| {
        Interior::pinhole(
            d.principal_distance_px,
            Point2::new(
                (f64::from(size.width_px) - 1.0) / 2.0,
                (f64::from(size.height_px) - 1.0) / 2.0,
            ),
        )
    });
    Some(Camera {
        world_from_camera: WorldFromCamera(Isometry3::from_parts(
            Translation3::from(d.centre_in_world.coords),
            UnitQuaternion::from_rotation_matrix(&d.camera_from_world.inverse()),
        )),
        ..camera_with(size, interior)
    })
}

/// Gauss–Newton iterations of the pose refinement.
pub(super) const POSE_ITERATIONS: usize = 15;

/// `camera`'s pose refined to `matches` by damped Gauss–Newton with Huber
/// weights at `huber_px`: `r = uv − project(camera, X)`, `∂r/∂pose = −∂(u,
/// v)/∂pose` (2 × 6, the increment of [`crate::camera`]).
pub(super) fn refine_pose(
    camera: &Camera,
    matches: &[(Point3<f64>, Pixels)],
    huber_px: f64,
) -> Camera {
    let cost = |camera: &Camera| -> f64 {
        matches
            .iter()
            .map(|(p, uv)| {
                let e = reprojection_px(camera, p, uv);
                if e <= huber_px {
                    e * e
                } else {
                    2.0 * huber_px * e - huber_px * huber_px
                }
            })
            .sum()
    };
    let mut camera = camera.clone();
    let mut current = cost(&camera);
    let mut lambda = 1e-3;
    for _ in 0..POSE_ITERATIONS {
        let mut normal = SMatrix::<f64, 6, 6>::zeros();
        let mut gradient = SVector::<f64, 6>::zeros();
        for (point, uv) in matches {
            let Some(projection) = camera.project_with_jacobians(point) else {
                continue;
            };
            let residual = uv - projection.uv_px;
            let length = residual.norm();
            let weight = if length <= huber_px {
                1.0
            } else {
                huber_px / length
            };
            let j = projection.d_pose;
            normal += j.transpose() * j * weight;
            gradient += j.transpose() * residual * weight;
        }
        let mut improved = false;
        for _ in 0..6 {
            let mut damped = normal;
            for k in 0..6 {
                damped[(k, k)] *= 1.0 + lambda;
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&gradient)) else {
                lambda *= 10.0;
                continue;
            };
            let mut trial = camera.clone();
            let pose = &mut trial.world_from_camera.0;
            pose.rotation *=
                UnitQuaternion::from_scaled_axis(Vector3::new(step[0], step[1], step[2]));
            pose.translation.vector += Vector3::new(step[3], step[4], step[5]);
            let trial_cost = cost(&trial);
            if trial_cost < current {
                let converged = current - trial_cost < 1e-10 * current.max(1e-12);
                camera = trial;
                current = trial_cost;
                lambda = (lambda / 10.0).max(1e-9);
                improved = !converged;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    camera
}

/// A point triangulated from `views`, the view farthest off left out while
/// it is more than `drop_px` off and three or more remain; `None` where the
/// rays do not meet within `drop_px` in front of every camera.
pub(super) fn robust_triangulation(
    views: &[(&Camera, Pixels)],
    drop_px: f64,
) -> Option<Point3<f64>> {
    let mut kept: Vec<(&Camera, Pixels)> = views.to_vec();
    loop {
        if kept.len() < 2 {
            return None;
        }
        let rays: Vec<Ray> = kept
            .iter()
            .filter_map(|(camera, uv)| Ray::from_image(camera, uv, 1.0))
            .collect();
        if rays.len() != kept.len() {
            return None;
        }
        let point = intersect(&rays).ok()?.point_in_world;
        let errors: Vec<f64> = kept
            .iter()
            .map(|(camera, uv)| reprojection_px(camera, &point, uv))
            .collect();
        let (worst, error) = errors
            .iter()
            .copied()
            .enumerate()
            .max_by(|x, y| x.1.total_cmp(&y.1))?;
        if error <= drop_px {
            return Some(point);
        }
        if kept.len() <= 2 {
            return None;
        }
        kept.remove(worst);
    }
}
