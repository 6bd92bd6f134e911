//! Silhouettes (section 3 of the paper): where the body's outline is in each
//! image, and the camera rays through it that the fit holds tangent to the
//! body ([`crate::fit::silhouettes`]).
//!
//! The automatic start is background subtraction ([`foreground`]): the
//! pixels that differ from an image of the empty scene, their largest
//! region's outline traced ([`contour`]); a sketched outline or the current
//! model's projected outline start the same way. A least-squares B-spline
//! snake ([`snake`]) refines the start to the image's edges, and its points
//! become rays ([`rays`]).

pub mod contour;
pub mod foreground;
pub mod snake;

use nalgebra::{Point2, Point3, Vector3};

pub use foreground::{ForegroundConfig, SilhouetteError, foreground};

use crate::camera::Camera;
use crate::image::Mask;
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
/// blurred edges (the mask of [`foreground`], or of the current model's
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
