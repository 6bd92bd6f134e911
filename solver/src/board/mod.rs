//! Intrinsics from photos of a checkerboard: its inner corners found in
//! each image ([`corners`], [`grid`]), Zhang's closed form from their
//! homographies ([`zhang`]), then the interior orientation and every
//! board pose refined together on the corners' reprojection errors
//! ([`refine`]), in this crate's camera model ([`crate::camera`]).
//!
//! A board of `columns × rows` inner corners `square_m` apart has its
//! corner `(c, r)` at `(c · square_m, r · square_m, 0)` in its own frame;
//! the corners of an image are listed row by row, as OpenCV lists them. A
//! board whose corners are not all in view, or that the detection cannot
//! put in order unambiguously, gives no view (as OpenCV's
//! `findChessboardCorners` gives none); a board with as many rows as
//! columns is ambiguous by a quarter turn and is refused (use one with an
//! even and an odd count, as Pose2Sim advises).
//!
//! The result is the interior orientation, per view the board's pose and
//! RMS reprojection error, and the a-posteriori standard deviations of the
//! free interior parameters: how well the views determine the principal
//! point, which a few views of a small board often do not.

pub mod corners;
pub mod grid;
mod refine;
pub mod zhang;

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion};
use thiserror::Error;

pub use corners::{CornerConfig, XCorner, x_corners};
pub use grid::{GridConfig, board_grid};

use crate::camera::{Camera, Distortion, INTERIOR_PARAMETERS, Interior, WorldFromCamera};
use crate::image::GrayImage;
use crate::lsq::Termination;
use refine::{BoardProblem, BoardState, interior_index};

/// The largest a-posteriori σ of the focal length, as a fraction of it, of
/// a calibration the views determine.
pub const MAX_FOCAL_SIGMA_FRACTION: f64 = 0.05;

/// A checkerboard and how to find and calibrate with it.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardConfig {
    /// Inner corners along a row.
    pub columns: usize,
    /// Inner corners along a column.
    pub rows: usize,
    /// The side of a square, metres.
    pub square_m: f64,
    /// The corner detection.
    pub corners: CornerConfig,
    /// The grid assembly.
    pub grid: GridConfig,
    /// Interior parameters adjusted ([`INTERIOR_PARAMETERS`] names); the
    /// others are held at zero (distortion, shear) or at their start. By
    /// default `c`, `u0`, `v0`, `k1`, `k2` and the affinity `b1`: the
    /// decentring terms `p1`, `p2` trade with the principal point when a
    /// few views of a small board are all there is (on Pose2Sim's demo,
    /// freeing them leaves the principal point's σ at 5–8 px instead of
    /// 1–1.5 px for the same residual), and `k3` with `k2`.
    pub free: Vec<String>,
    /// Most iterations of the refinement.
    pub max_iterations: usize,
}

impl BoardConfig {
    /// A board of `columns × rows` inner corners `square_m` apart, with the
    /// default detection and refinement.
    #[must_use]
    pub fn new(columns: usize, rows: usize, square_m: f64) -> Self {
        Self {
            columns,
            rows,
            square_m,
            corners: CornerConfig::default(),
            grid: GridConfig::default(),
            free: ["c", "u0", "v0", "k1", "k2", "b1"]
                .map(String::from)
                .to_vec(),
            max_iterations: 100,
        }
    }

    /// The board's corners in its own frame, row by row, metres.
    #[must_use]
    pub fn board_points_m(&self) -> Vec<Point3<f64>> {
        corner_points_m(self.columns, self.rows, self.square_m)
    }

    fn check(&self) -> Result<(), BoardError> {
        if self.columns < 2
            || self.rows < 2
            || self.columns == self.rows
            || self.columns * self.rows > 10_000
        {
            return Err(BoardError::Config(format!(
                "a board of {} × {} inner corners: both at least 2, unequal, at most 10 000 corners",
                self.columns, self.rows
            )));
        }
        if !(self.square_m > 0.0 && self.square_m.is_finite()) {
            return Err(BoardError::Config(format!(
                "square side {} m is not a positive length",
                self.square_m
            )));
        }
        if let Some(name) = self.free.iter().find(|n| interior_index(n).is_none()) {
            return Err(BoardError::Config(format!(
                "{name:?} is not an interior parameter (one of {})",
                INTERIOR_PARAMETERS.join(", ")
            )));
        }
        Ok(())
    }
}

/// The inner corners of a board of `columns × rows` of them `square_m`
/// apart, in its own frame, row by row, metres.
#[must_use]
pub fn corner_points_m(columns: usize, rows: usize, square_m: f64) -> Vec<Point3<f64>> {
    (0..rows)
        .flat_map(|r| (0..columns).map(move |c| (c, r)))
        .map(|(c, r)| Point3::new(c as f64 * square_m, r as f64 * square_m, 0.0))
        .collect()
}

/// Why a board calibration could not be made.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum BoardError {
    /// The board's description is not usable.
    #[error("board: {0}")]
    Config(String),
    /// A view with another number of corners than the board has.
    #[error("board view {view}: {found} corners where the board has {expected}")]
    CornerCount {
        /// The view.
        view: usize,
        /// Its corners.
        found: usize,
        /// The board's.
        expected: usize,
    },
    /// Too few views to calibrate from.
    #[error("{found} views of the board where at least {needed} are needed")]
    TooFewViews {
        /// Views given.
        found: usize,
        /// Views needed.
        needed: usize,
    },
    /// The closed form found no camera (views all parallel, say).
    #[error("the views of the board determine no camera (are they all seen square-on?)")]
    Degenerate,
    /// A corner not finite, or the image of no size.
    #[error("board view {view}: {reason}")]
    BadView {
        /// The view.
        view: usize,
        /// What is wrong.
        reason: String,
    },
}

/// The board's corners in `image`, row by row, or `None` where the whole
/// board is not found (see the module documentation).
#[must_use]
pub fn detect_board(image: &GrayImage, config: &BoardConfig) -> Option<Vec<Point2<f64>>> {
    let plane = corners::Plane::of(image);
    let found = corners::x_corners_of(&plane, &config.corners);
    let grid = board_grid(&found, config.columns, config.rows, &config.grid)?;
    // Refined again in windows as large as the board's squares allow.
    let (columns, rows) = (config.columns, config.rows);
    (0..rows * columns)
        .map(|k| {
            let (r, c) = (k / columns, k % columns);
            let neighbours = [
                (c > 0).then(|| k - 1),
                (c + 1 < columns).then(|| k + 1),
                (r > 0).then(|| k - columns),
                (r + 1 < rows).then(|| k + columns),
            ];
            let spacing = neighbours
                .iter()
                .flatten()
                .map(|&n| (grid[n] - grid[k]).norm())
                .fold(f64::INFINITY, f64::min);
            // A whole number of pixels, between 2 and the largest window.
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let half = (config.corners.board_window_fraction * spacing)
                .floor()
                .clamp(2.0, f64::from(config.corners.max_window_px)) as u32;
            let window = CornerConfig {
                window_px: half,
                ..config.corners
            };
            // A corner the large window loses (it slides along an edge
            // where glare hides one diagonal) keeps its detected position.
            Some(corners::refine_subpixel(&plane, &grid[k], &window).unwrap_or(grid[k]))
        })
        .collect()
}

/// Every view of `expected` finite corners, two views at least, an image
/// of some size.
fn check_views(
    views: &[Vec<Point2<f64>>],
    image_size: (u32, u32),
    expected: usize,
) -> Result<(), BoardError> {
    for (view, corners) in views.iter().enumerate() {
        if corners.len() != expected {
            return Err(BoardError::CornerCount {
                view,
                found: corners.len(),
                expected,
            });
        }
        if corners
            .iter()
            .any(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(BoardError::BadView {
                view,
                reason: "a corner is not finite".into(),
            });
        }
    }
    if views.len() < 2 {
        return Err(BoardError::TooFewViews {
            found: views.len(),
            needed: 2,
        });
    }
    if image_size.0 == 0 || image_size.1 == 0 {
        return Err(BoardError::BadView {
            view: 0,
            reason: format!("the image is {} × {} pixels", image_size.0, image_size.1),
        });
    }
    Ok(())
}

/// The refinement's start from Zhang's closed form: the interior of its
/// camera matrix (the affinity and shear only where `free`), no
/// distortion, its poses.
fn start_state(closed: &zhang::ClosedForm, free: &[usize]) -> BoardState {
    let k = closed.camera_matrix;
    let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
    let shear_free = free.contains(&9);
    let interior = Interior {
        principal_distance_px: fy,
        principal_point_px: Point2::new(k[(0, 2)], k[(1, 2)]),
        distortion: Distortion::default(),
        affinity: if free.contains(&8) {
            fx / fy - 1.0
        } else {
            0.0
        },
        shear: if shear_free { k[(0, 1)] / fy } else { 0.0 },
    };
    let board_from_camera = closed
        .poses
        .iter()
        .map(|(r, t)| {
            Isometry3::from_parts(
                Translation3::from(*t),
                UnitQuaternion::from_rotation_matrix(r),
            )
            .inverse()
        })
        .collect();
    BoardState {
        interior,
        board_from_camera,
    }
}

/// A camera's intrinsics from views of the board.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardCalibration {
    /// The camera: its interior orientation, size and name; its pose is the
    /// first view's (the board's frame as the world).
    pub camera: Camera,
    /// Per view, the camera's pose in the board's frame.
    pub board_from_camera: Vec<WorldFromCamera>,
    /// Per view, the RMS reprojection error, pixels.
    pub view_rms_px: Vec<f64>,
    /// Over all corners, pixels.
    pub rms_px: f64,
    /// A-posteriori standard deviation of each free interior parameter
    /// (`(name, σ)`), empty where the normal equations are singular.
    pub interior_sigmas: Vec<(String, f64)>,
    /// How the refinement ended, and its iterations.
    pub termination: Termination,
    /// Iterations.
    pub iterations: usize,
}

/// The intrinsics of a camera of `image_size` pixels named `name` from the
/// corners of `views` (each row by row, as [`detect_board`] gives them).
///
/// # Errors
/// [`BoardError`]: a bad board description, a view with another number of
/// corners or a non-finite one, fewer than two views, or views that
/// determine no camera.
pub fn calibrate_intrinsics(
    views: &[Vec<Point2<f64>>],
    image_size: (u32, u32),
    name: &str,
    config: &BoardConfig,
) -> Result<BoardCalibration, BoardError> {
    config.check()?;
    let expected = config.columns * config.rows;
    check_views(views, image_size, expected)?;
    let board_m = config.board_points_m();
    let plane: Vec<Point2<f64>> = board_m.iter().map(|p| Point2::new(p.x, p.y)).collect();
    let homographies = views
        .iter()
        .map(|corners| zhang::homography(&plane, corners))
        .collect::<Option<Vec<_>>>()
        .ok_or(BoardError::Degenerate)?;
    let centre = Point2::new(
        0.5 * (f64::from(image_size.0) - 1.0),
        0.5 * (f64::from(image_size.1) - 1.0),
    );
    let closed = zhang::closed_form(&homographies, &centre).ok_or(BoardError::Degenerate)?;
    let free: Vec<usize> = config
        .free
        .iter()
        .filter_map(|n| interior_index(n))
        .collect();
    let start = start_state(&closed, &free);
    let mut problem = BoardProblem {
        board_m: &board_m,
        views_px: views,
        free_interior: free,
        image_size,
    };
    let (state, evaluation, iterations, termination) =
        refine::refine(&mut problem, start, config.max_iterations);
    let evaluation = evaluation.ok_or(BoardError::Degenerate)?;
    let view_rms_px = problem.view_rms_px(&evaluation);
    let corners = views.len() * expected;
    let rms_px =
        (view_rms_px.iter().map(|r| r * r).sum::<f64>() * expected as f64 / corners as f64).sqrt();
    let interior_sigmas: Vec<(String, f64)> = problem
        .interior_sigmas(&evaluation)
        .map(|sigmas| {
            problem
                .free_interior
                .iter()
                .zip(sigmas)
                .map(|(&k, s)| (INTERIOR_PARAMETERS[k].to_owned(), s))
                .collect()
        })
        .unwrap_or_default();
    // Views that leave the focal length undetermined (all parallel, or no
    // perspective) give no camera, whatever the minimiser stopped at.
    let focal = state.interior.principal_distance_px;
    let focal_sigma = interior_sigmas
        .iter()
        .find(|(n, _)| n == "c")
        .map(|(_, s)| *s);
    let determined = focal.is_finite()
        && focal > 0.0
        && match focal_sigma {
            Some(sigma) => sigma.is_finite() && sigma < MAX_FOCAL_SIGMA_FRACTION * focal,
            None => !problem.free_interior.contains(&0),
        };
    if !determined {
        return Err(BoardError::Degenerate);
    }
    let board_from_camera: Vec<WorldFromCamera> = state
        .board_from_camera
        .iter()
        .map(|p| WorldFromCamera(*p))
        .collect();
    Ok(BoardCalibration {
        camera: Camera {
            name: name.to_owned(),
            width_px: image_size.0,
            height_px: image_size.1,
            interior: state.interior,
            world_from_camera: board_from_camera[0],
        },
        board_from_camera,
        view_rms_px,
        rms_px,
        interior_sigmas,
        termination,
        iterations,
    })
}

#[cfg(test)]
mod tests;
