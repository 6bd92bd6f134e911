//! Silhouettes (section 3 of the paper): where the body's outline is in each
//! image, and the camera rays through it that the fit holds tangent to the
//! body ([`crate::fit::silhouettes`]).
//!
//! The automatic start is background subtraction ([`foreground()`]): the
//! pixels that differ from an image of the empty scene, their largest
//! region's outline traced ([`contour`]) and refined by a least-squares
//! B-spline snake ([`snake`]) to the mask's blurred edges
//! ([`outline_of_mask`]). Where there is no clean plate, the start is the
//! user's sketch or the current model's projected outline
//! ([`model_outline_start`]), refined to the image's own edges coarse to
//! fine ([`refine_outline`]): each level blurs the image and searches along
//! the normals twice as far as the next, so a start several pixels off is
//! pulled in before the fine level settles it. The points become rays
//! ([`rays`]).

pub mod contour;
pub mod foreground;
pub mod snake;

use nalgebra::{Point2, Point3, Vector3};

pub use foreground::{ForegroundConfig, SilhouetteError, foreground};

use crate::body::surface::BodySurface;
use crate::camera::Camera;
use crate::image::{GrayImage, Mask};
use snake::{EdgeField, Snake, SnakeConfig, SnakeReport};

/// A camera ray through a silhouette point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SilhouetteRay {
    /// The projection centre, world frame, metres.
    pub origin: Point3<f64>,
    /// Unit direction, world frame.
    pub direction: Vector3<f64>,
}

/// The rays of `camera` through image points `points` (pixels; points where
/// the lens model cannot be inverted are left out).
#[must_use]
pub fn rays(camera: &Camera, points: &[Point2<f64>]) -> Vec<SilhouetteRay> {
    let origin = camera.world_from_camera.centre_in_world();
    points
        .iter()
        .filter_map(|p| {
            camera
                .ray_direction_in_world(p)
                .map(|direction| SilhouetteRay { origin, direction })
        })
        .collect()
}

/// A refined outline.
#[derive(Clone, Debug, PartialEq)]
pub struct Outline {
    /// The snake.
    pub snake: Snake,
    /// How its refinement went.
    pub report: SnakeReport,
    /// Its points, image pixels ([`Snake::points`] at the snake's sampling).
    pub points: Vec<Point2<f64>>,
}

/// Blur of the foreground mask whose edges the snake follows, pixels.
const MASK_BLUR_PX: f64 = 1.0;

/// The outline of a mask's largest region, refined by a snake to the mask's
/// blurred edges (the mask of [`foreground()`], or of the current model's
/// projection).
///
/// # Errors
/// An empty mask, or a snake that cannot be refined.
pub fn outline_of_mask(
    mask: &Mask,
    snake_config: &SnakeConfig,
) -> Result<Outline, SilhouetteError> {
    let region = contour::largest_region(mask).ok_or(SilhouetteError::NoForeground)?;
    let boundary = contour::outer_boundary(&region);
    let mut snake = Snake::through(&boundary, snake_config)?;
    let report = snake.refine(&EdgeField::from_mask(&region, MASK_BLUR_PX), snake_config)?;
    let points = snake.points(snake_config.samples_per_span);
    Ok(Outline {
        snake,
        report,
        points,
    })
}

/// How a start away from the edges (a sketch, the model's projected
/// outline) is refined to an image's edges. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlineRefinement {
    /// The snake at the finest level (its search reach doubles per level
    /// above).
    pub snake: SnakeConfig,
    /// Levels, coarse to fine.
    pub levels: usize,
    /// Blur of the image at the finest level, pixels (doubling per level
    /// above).
    pub finest_blur_px: f64,
}

impl Default for OutlineRefinement {
    fn default() -> Self {
        Self {
            snake: SnakeConfig::default(),
            levels: 2,
            finest_blur_px: 1.0,
        }
    }
}

/// Twice the signed area of a closed polyline, pixels² (positive when it
/// runs clockwise on screen, with y down).
fn twice_signed_area(polyline: &[Point2<f64>]) -> f64 {
    polyline
        .iter()
        .zip(polyline.iter().cycle().skip(1))
        .map(|(a, b)| a.x * b.y - b.x * a.y)
        .sum()
}

/// The closed polyline `start` (a sketch, image pixels, either way round;
/// a body brighter than its surroundings) refined to the edges of `image`
/// coarse to fine (see the module doc).
///
/// # Errors
/// A start too short for a snake, or one with no edge within reach.
pub fn refine_outline(
    start: &[Point2<f64>],
    image: &GrayImage,
    config: &OutlineRefinement,
) -> Result<Outline, SilhouetteError> {
    // The snake's normals point to its right: outwards when clockwise.
    let mut start = start.to_vec();
    if twice_signed_area(&start) < 0.0 {
        start.reverse();
    }
    let mut snake = Snake::through(&start, &config.snake)?;
    let levels = config.levels.max(1);
    let mut report = None;
    for level in (0..levels).rev() {
        let scale = f64::from(1_u32 << level.min(8));
        let level_config = SnakeConfig {
            search_px: config.snake.search_px * scale,
            ..config.snake
        };
        let field = EdgeField::from_image(image, config.finest_blur_px * scale);
        report = Some(snake.refine(&field, &level_config)?);
    }
    let report = report.ok_or(SilhouetteError::NoEdges)?;
    let points = snake.points(config.snake.samples_per_span);
    Ok(Outline {
        snake,
        report,
        points,
    })
}

/// The outline of `surface` (the current model, posed) projected into
/// `camera`: its silhouette's outer boundary, pixels, clockwise on screen —
/// the start of [`refine_outline`] when there is no sketch.
///
/// # Errors
/// A body out of `camera`'s view.
pub fn model_outline_start(
    camera: &Camera,
    surface: &BodySurface,
) -> Result<Vec<Point2<f64>>, SilhouetteError> {
    let region =
        contour::largest_region(&surface.coverage(camera)).ok_or(SilhouetteError::NoForeground)?;
    Ok(contour::outer_boundary(&region))
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn a_traced_boundary_runs_clockwise_and_a_reversed_one_is_turned() {
        let bits = (0..20 * 20)
            .map(|k| {
                let (x, y) = (k % 20, k / 20);
                (5..15).contains(&x) && (4..16).contains(&y)
            })
            .collect();
        let mask = Mask::from_bits(20, 20, bits).expect("20 × 20");
        let boundary = contour::outer_boundary(&mask);
        assert!(twice_signed_area(&boundary) > 0.0);
        let reversed: Vec<_> = boundary.iter().rev().copied().collect();
        assert!(twice_signed_area(&reversed) < 0.0);
    }
}
