//! Correlation stereo (section 5.2 of the paper, after Fua 1997): calibrated
//! camera pairs rectified ([`rectify`]), matched by normalised
//! cross-correlation with sub-pixel disparities and a left–right check
//! ([`matching`]), and the matches turned into 3-D attractor points with a
//! standard deviation each — the observations [`crate::fit::attractors`]
//! fits the body to.
//!
//! ## From a disparity to a point
//!
//! A left rectified pixel `(x, y)` matched at shift `s` (left column minus
//! right column) has the disparity `d = s − (u₀ₐ − u₀ᵦ)` and the depth
//! `Z = c B / d` along the rectified axis, so the point in the left
//! rectified camera's frame is
//!
//! ```text
//! P = Z · ((x − u₀ₐ) / c, (y − v₀) / c, 1)
//! ```
//!
//! and, to first order, its error lies along the ray with the standard
//! deviation `σ = (Z / d) · σ_d · |r| / r_z` (`r` the ray's direction in the
//! rectified frame, `σ_d` the shift's, see [`matching`]). The attractor's
//! confidence is its peak correlation.

mod config;
pub mod lsm;
pub mod matching;
pub mod rectify;

use nalgebra::{Point2, Point3, Vector3};

use crate::image::{GrayImage, Mask};
pub use config::{StereoConfig, StereoError};
pub use matching::{DisparityMap, MatchCounts, PixelMatch};
pub use rectify::{RectifiedImage, RectifiedPair};

/// A 3-D point on the observed surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attractor {
    /// The point, world frame, metres.
    pub point_in_world: Point3<f64>,
    /// Standard deviation of its position along the left camera's ray,
    /// metres.
    pub sigma_m: f64,
    /// Peak correlation of its match (its confidence), up to 1.
    pub correlation: f64,
    /// Where camera `a` sees it, original image pixels.
    pub pixel_in_a: Point2<f64>,
}

/// The outcome of matching one pair.
#[derive(Clone, Debug, PartialEq)]
pub struct PairStereo {
    /// The disparities on the left rectified image's grid.
    pub disparities: DisparityMap,
    /// The 3-D points.
    pub attractors: Vec<Attractor>,
    /// Why pixels did or did not match.
    pub counts: MatchCounts,
}

/// Matches images `image_a`, `image_b` of `pair`'s cameras over the depths
/// `depth_range_m` (`(near, far)`, metres along the rectified axis; see
/// [`RectifiedPair::depth_range_of`]), inside their foreground masks when
/// given (from [`crate::silhouette::foreground()`]: windows then stay inside
/// the body's outline, where a window across it would take the body's
/// disparity for the background's).
///
/// # Errors
/// A setting out of range, an empty depth range, or an image or mask of the
/// wrong size.
pub fn match_pair(
    pair: &RectifiedPair,
    image_a: &GrayImage,
    image_b: &GrayImage,
    foregrounds: Option<(&Mask, &Mask)>,
    depth_range_m: (f64, f64),
    config: &StereoConfig,
) -> Result<PairStereo, StereoError> {
    config.validate()?;
    let (near_m, far_m) = depth_range_m;
    if !(near_m > 0.0 && far_m > near_m && far_m.is_finite()) {
        return Err(StereoError::DepthRange { near_m, far_m });
    }
    let (left, right) = (
        pair.rectify_masked(0, image_a, foregrounds.map(|f| f.0))?,
        pair.rectify_masked(1, image_b, foregrounds.map(|f| f.1))?,
    );
    let offset = principal_offset_px(pair);
    let (d_far, d_near) = {
        let (near, far) = pair.disparity_range_px(near_m, far_m);
        (far, near)
    };
    let (disparities, counts) =
        matching::match_rows(&left, &right, (d_far + offset, d_near + offset), config)?;
    let attractors = attractors(pair, &disparities);
    Ok(PairStereo {
        disparities,
        attractors,
        counts,
    })
}

/// `u₀ₐ − u₀ᵦ`: the shift of a point at infinity.
fn principal_offset_px(pair: &RectifiedPair) -> f64 {
    pair.cameras[0].interior.principal_point_px.x - pair.cameras[1].interior.principal_point_px.x
}

/// The 3-D points of a disparity map (see the module doc).
#[must_use]
pub fn attractors(pair: &RectifiedPair, disparities: &DisparityMap) -> Vec<Attractor> {
    let camera = &pair.cameras[0];
    let c = camera.interior.principal_distance_px;
    let p0 = camera.interior.principal_point_px;
    let offset = principal_offset_px(pair);
    let cb = c * pair.baseline_m;
    let mut points = Vec::with_capacity(disparities.matches.len());
    for m in &disparities.matches {
        let d = f64::from(m.shift_px) - offset;
        if d.is_nan() || d <= 0.0 {
            continue;
        }
        let (x, y) = (m.x as usize, m.y as usize);
        let Some(pixel_in_a) = pair.original_pixel(0, x, y) else {
            continue;
        };
        let depth = cb / d;
        let ray = Vector3::new((x as f64 - p0.x) / c, (y as f64 - p0.y) / c, 1.0);
        let point_in_camera = Point3::from(ray * depth);
        points.push(Attractor {
            point_in_world: camera.world_from_camera.0.transform_point(&point_in_camera),
            sigma_m: depth / d * f64::from(m.sigma_px) * ray.norm(),
            correlation: f64::from(m.correlation),
            pixel_in_a,
        });
    }
    points
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::body::BodyModel;
    use crate::silhouette::{ForegroundConfig, foreground};
    use crate::synth::surface::{BodySurface, SurfaceRendering, reaching_pose};
    use crate::synth::{SynthConfig, SyntheticScene};

    /// Along-ray errors of the attractors, in their own σ, against the true
    /// surface's first hit on the same ray from camera `a`.
    fn errors_in_sigma(
        pair: &RectifiedPair,
        surface: &BodySurface,
        points: &[Attractor],
    ) -> Vec<f64> {
        let centre = pair.originals[0].world_from_camera.centre_in_world();
        points
            .iter()
            .map(|p| {
                let ray = p.point_in_world - centre;
                let (distance, direction) = (ray.norm(), ray / ray.norm());
                surface
                    .first_hit(&centre, &direction)
                    .map_or(f64::INFINITY, |hit| {
                        (distance - hit.distance_m).abs() / p.sigma_m
                    })
            })
            .collect()
    }

    #[test]
    fn stereo_attractors_lie_on_the_rendered_body_within_their_sigma() {
        let model = BodyModel::standard();
        let (shape, pose) = (model.standard_shape.clone(), reaching_pose(&model));
        let surface = BodySurface::new(&model, &shape, &pose).unwrap();
        let scene = SyntheticScene::new(SynthConfig::default());
        let [a, b, ..] = scene.cameras() else {
            panic!("three cameras");
        };
        let settings = SurfaceRendering::default();
        let (image_a, image_b) = (surface.render(a, &settings), surface.render(b, &settings));
        let pair = RectifiedPair::new(a, b).expect("rectified");
        let joints = model.joint_positions(&shape, &pose).unwrap();
        let range = pair.depth_range_of(&joints, 0.3).expect("in front");
        let empty = BodySurface::empty();
        let clean = |camera, seed| empty.render(camera, &SurfaceRendering { seed, ..settings });
        let masks = (
            foreground(&image_a, &clean(a, 1), &ForegroundConfig::default()).expect("mask"),
            foreground(&image_b, &clean(b, 2), &ForegroundConfig::default()).expect("mask"),
        );
        let stereo = match_pair(
            &pair,
            &image_a,
            &image_b,
            Some((&masks.0, &masks.1)),
            range,
            &StereoConfig::default(),
        )
        .expect("matched");
        let errors = errors_in_sigma(&pair, &surface, &stereo.attractors);
        let within = errors.iter().filter(|e| **e <= 3.0).count() as f64 / errors.len() as f64;
        let mut sigmas: Vec<f64> = stereo.attractors.iter().map(|p| p.sigma_m).collect();
        sigmas.sort_by(f64::total_cmp);
        eprintln!(
            "{} attractors ({:?}), {:.1} % within 3σ, median σ {:.2} mm",
            stereo.attractors.len(),
            stereo.counts,
            100.0 * within,
            1e3 * sigmas[sigmas.len() / 2]
        );
        assert!(
            stereo.attractors.len() > 5000,
            "{}",
            stereo.attractors.len()
        );
        assert!(within >= 0.9, "{within}");
        // The σ are those of a precise method, not inflated to pass.
        assert!(
            sigmas[sigmas.len() / 2] < 0.005,
            "median σ {}",
            sigmas[sigmas.len() / 2]
        );
    }

    #[test]
    fn bad_settings_and_ranges_are_named() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let [a, b, ..] = scene.cameras() else {
            panic!("three cameras");
        };
        let pair = RectifiedPair::new(a, b).expect("rectified");
        let image = GrayImage::new(a.width_px, a.height_px);
        let even = StereoConfig {
            window_px: 8,
            ..StereoConfig::default()
        };
        assert!(matches!(
            match_pair(&pair, &image, &image, None, (3.0, 5.0), &even),
            Err(StereoError::Setting {
                name: "window_px",
                ..
            })
        ));
        assert!(matches!(
            match_pair(
                &pair,
                &image,
                &image,
                None,
                (5.0, 3.0),
                &StereoConfig::default()
            ),
            Err(StereoError::DepthRange { .. })
        ));
        // A flat image has nothing to match, and says so by its counts.
        let flat = match_pair(
            &pair,
            &image,
            &image,
            None,
            (3.0, 5.0),
            &StereoConfig::default(),
        )
        .expect("matched");
        assert!(flat.attractors.is_empty());
        assert_eq!(flat.counts.searched, 0);
    }
}
