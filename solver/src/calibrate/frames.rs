//! The wand frames: which are usable, and their ends triangulated in a
//! common order across the views (the pairing of every view's two targets
//! chosen by reprojection).

use nalgebra::{Matrix3, Point2, Point3, Vector3};

use super::input::{BarObservations, CalibrateError, ImageSize};
use crate::camera::{Camera, Interior, WorldFromCamera};
use crate::intersect::{Ray, intersect};
use crate::orient::{homography_dlt, sampson_px2};

/// A pairing of every view's ends: its capped reprojection error, the views
/// in that order and the ends triangulated from them.
type ScoredPairing = (f64, Vec<[Point2<f64>; 2]>, [Point3<f64>; 2]);

/// A frame usable for calibration: its index and per camera the two targets.
#[derive(Clone, Debug)]
pub(super) struct UsableFrame {
    pub(super) index: usize,
    pub(super) views: Vec<Option<[Point2<f64>; 2]>>,
}

/// A reconstructed frame: the two ends (in a common order) and per camera
/// the targets in that order.
#[derive(Clone, Debug)]
pub(super) struct Reconstructed {
    pub(super) ends: Option<[Point3<f64>; 2]>,
    pub(super) ordered: Vec<Option<[Point2<f64>; 2]>>,
}

/// Tie points with one view per camera and finite coordinates.
pub(super) fn check_tie_points(observations: &BarObservations) -> Result<(), CalibrateError> {
    let camera_count = observations.cameras.len();
    for (index, views) in observations.tie_points.iter().enumerate() {
        if views.len() != camera_count {
            return Err(CalibrateError::BadTiePoint {
                point: index,
                reason: format!("{} views for {camera_count} cameras", views.len()),
            });
        }
        if views
            .iter()
            .flatten()
            .any(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(CalibrateError::BadTiePoint {
                point: index,
                reason: "a coordinate is not finite".into(),
            });
        }
    }
    Ok(())
}

/// Frames that two or more cameras see, checked.
pub(super) fn usable_frames(
    observations: &BarObservations,
) -> Result<Vec<UsableFrame>, CalibrateError> {
    let camera_count = observations.cameras.len();
    let mut usable = Vec::new();
    for (index, frame) in observations.frames.iter().enumerate() {
        if frame.len() != camera_count {
            return Err(CalibrateError::BadFrame {
                frame: index,
                reason: format!("{} views for {camera_count} cameras", frame.len()),
            });
        }
        for (camera, view) in frame.iter().enumerate() {
            if let Some(view) = view
                && !view.iter().all(|p| p.x.is_finite() && p.y.is_finite())
            {
                return Err(CalibrateError::BadFrame {
                    frame: index,
                    reason: format!("camera {camera}: a coordinate is not finite"),
                });
            }
        }
        // Two targets on one pixel are no bar.
        let views: Vec<Option<[Point2<f64>; 2]>> = frame
            .iter()
            .map(|v| v.filter(|[a, b]| (a - b).norm() > 1.0))
            .collect();
        if views.iter().flatten().count() >= 2 {
            usable.push(UsableFrame { index, views });
        }
    }
    Ok(usable)
}

/// A camera of `size` with `interior`, at the origin looking along `+z`.
pub(super) fn camera_with(size: &ImageSize, interior: Interior) -> Camera {
    Camera {
        name: size.name.clone(),
        width_px: size.width_px,
        height_px: size.height_px,
        interior,
        world_from_camera: WorldFromCamera(nalgebra::Isometry3::identity()),
    }
}

/// Whether a homography explains the correspondences about as well as the
/// fundamental matrix: the points lie in one plane.
pub(super) fn is_planar(
    pairs: &[(Point2<f64>, Point2<f64>)],
    f: &Matrix3<f64>,
    unit_px: f64,
) -> bool {
    let Some(h) = homography_dlt(pairs) else {
        return false;
    };
    let mut h_errors: Vec<f64> = pairs
        .iter()
        .map(|(a, b)| {
            let p = h * Vector3::new(a.x, a.y, 1.0);
            if p.z.abs() < f64::EPSILON {
                return f64::INFINITY;
            }
            (Point2::new(p.x / p.z, p.y / p.z) - b).norm() * unit_px
        })
        .collect();
    let mut f_errors: Vec<f64> = pairs
        .iter()
        .map(|(a, b)| sampson_px2(f, a, b).sqrt() * unit_px)
        .collect();
    h_errors.sort_unstable_by(f64::total_cmp);
    f_errors.sort_unstable_by(f64::total_cmp);
    let (h_median, f_median) = (h_errors[h_errors.len() / 2], f_errors[f_errors.len() / 2]);
    h_median < (4.0 * f_median).max(PLANAR_TRANSFER_PX)
}

/// A homography explaining the pairs within this many pixels (median)
/// means a planar bar sequence.
pub(super) const PLANAR_TRANSFER_PX: f64 = 1.0;

/// Least-squares intersection of the rays of `views`.
pub(super) fn triangulate(views: &[(&Camera, Point2<f64>)]) -> Option<Point3<f64>> {
    let rays: Vec<Ray> = views
        .iter()
        .filter_map(|(camera, uv)| Ray::from_image(camera, uv, 1.0))
        .collect();
    let point = intersect(&rays).ok()?.point_in_world;
    views
        .iter()
        .all(|(camera, _)| camera.point_in_camera(&point).z > 0.0)
        .then_some(point)
}

/// Triangulates every frame that two or more of the initialised cameras see,
/// ordering each view's ends consistently: every way of pairing the views'
/// ends with the first view's (up to [`EXHAUSTIVE_VIEWS`] views; beyond, view
/// by view) is triangulated from all views and the one that reprojects best
/// is kept — two views alone cannot tell a swap when the bar lies along their
/// epipolar lines, a third can. A view far off every pairing (a wrong
/// detection) is left out of the triangulation and left to the adjustment.
pub(super) fn triangulate_frames(
    frames: &[UsableFrame],
    cameras: &[Option<Camera>],
    reconstructed: &mut [Reconstructed],
    threshold_px: f64,
) {
    let cap_px = 20.0 * threshold_px;
    for (frame, result) in frames.iter().zip(reconstructed.iter_mut()) {
        let seen: Vec<(usize, &Camera, [Point2<f64>; 2])> = frame
            .views
            .iter()
            .enumerate()
            .filter_map(|(c, v)| Some((c, cameras[c].as_ref()?, (*v)?)))
            .collect();
        if seen.len() < 2 {
            continue;
        }
        let pairing = |swaps: u32| -> Vec<[Point2<f64>; 2]> {
            seen.iter()
                .enumerate()
                .map(|(k, &(_, _, v))| {
                    if k > 0 && swaps & (1 << (k - 1)) != 0 {
                        [v[1], v[0]]
                    } else {
                        v
                    }
                })
                .collect()
        };
        // Both ends from all views of a pairing, with its capped error.
        let solve = |views: &[[Point2<f64>; 2]]| -> Option<(f64, [Point3<f64>; 2])> {
            let mut ends = [Point3::origin(); 2];
            let mut error = 0.0;
            for (k, end) in ends.iter_mut().enumerate() {
                let rays: Vec<(&Camera, Point2<f64>)> = seen
                    .iter()
                    .zip(views)
                    .map(|(&(_, camera, _), view)| (camera, view[k]))
                    .collect();
                *end = triangulate(&rays)?;
                error += rays
                    .iter()
                    .map(|(camera, uv)| reprojection_px(camera, end, uv).min(cap_px))
                    .sum::<f64>();
            }
            Some((error, ends))
        };
        let mut best: Option<ScoredPairing> = None;
        if seen.len() <= EXHAUSTIVE_VIEWS {
            for swaps in 0..(1_u32 << (seen.len() - 1)) {
                let views = pairing(swaps);
                if let Some((error, ends)) = solve(&views)
                    && best.as_ref().is_none_or(|b| error < b.0)
                {
                    best = Some((error, views, ends));
                }
            }
        } else {
            // View by view: the better pairing of each against the ends so far.
            let mut views = pairing(0);
            for k in 1..seen.len() {
                let mut trial = views.clone();
                trial[k] = [views[k][1], views[k][0]];
                let score = |v: &[[Point2<f64>; 2]]| solve(&v[..=k]).map_or(f64::INFINITY, |s| s.0);
                if score(&trial) < score(&views) {
                    views = trial;
                }
            }
            best = solve(&views).map(|(error, ends)| (error, views, ends));
        }
        let Some((_, views, first_ends)) = best else {
            continue;
        };
        let mut ordered = vec![None; frame.views.len()];
        for (&(c, _, _), view) in seen.iter().zip(&views) {
            ordered[c] = Some(*view);
        }
        // Again without the views far off.
        let ends: Vec<Point3<f64>> = (0..2)
            .filter_map(|k| {
                let rays: Vec<(&Camera, Point2<f64>)> = seen
                    .iter()
                    .zip(&views)
                    .map(|(&(_, camera, _), view)| (camera, view[k]))
                    .filter(|(camera, uv)| reprojection_px(camera, &first_ends[k], uv) < cap_px)
                    .collect();
                if rays.len() >= 2 {
                    triangulate(&rays)
                } else {
                    Some(first_ends[k])
                }
            })
            .collect();
        if ends.len() == 2 {
            result.ends = Some([ends[0], ends[1]]);
            result.ordered = ordered;
        }
    }
}

/// Up to this many views every pairing of the ends is tried.
pub(super) const EXHAUSTIVE_VIEWS: usize = 6;

/// Distance of `point`'s projection from `uv`, pixels (infinite behind).
pub(super) fn reprojection_px(camera: &Camera, point: &Point3<f64>, uv: &Point2<f64>) -> f64 {
    camera
        .project(point)
        .map_or(f64::INFINITY, |p| (p - uv).norm())
}

/// The minimum of `f` on `[low, high]` by golden-section search.
pub(super) fn golden_section(mut low: f64, mut high: f64, f: impl Fn(f64) -> f64) -> f64 {
    let ratio = (5_f64.sqrt() - 1.0) / 2.0;
    let mut x1 = high - ratio * (high - low);
    let mut x2 = low + ratio * (high - low);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..30 {
        if f1 < f2 {
            high = x2;
            x2 = x1;
            f2 = f1;
            x1 = high - ratio * (high - low);
            f1 = f(x1);
        } else {
            low = x1;
            x1 = x2;
            f1 = f2;
            x2 = low + ratio * (high - low);
            f2 = f(x2);
        }
    }
    f64::midpoint(low, high)
}
