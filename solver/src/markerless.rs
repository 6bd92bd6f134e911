//! The image-based observations of one frame set, which need no markers
//! (sections 3, 5.2 and 5.3 of the paper), and the fit to any subset of
//! them.
//!
//! 1. **Stereo**: every camera pair is rectified once
//!    ([`MarkerlessRig::new`]); each frame set's pairs are matched inside
//!    their foreground masks over the depths around the body's current
//!    joints (the model guides the search), giving attractors
//!    ([`crate::stereo`]).
//! 2. **Silhouettes**: each camera's outline against its clean plate,
//!    refined by a snake, becomes camera rays ([`crate::silhouette`]).
//! 3. **Fit**: attractors (Eq. 9) and silhouette rays (exact tangency, see
//!    [`crate::fit::silhouettes`]), each switched on or off, with weights
//!    homogenised by their σ (Eq. 7), plus any other observations (markers);
//!    the pose first, then pose and shape with narrowing outlier cutoffs
//!    ([`fit_frame`]).

use nalgebra::{Point2, Point3};
use thiserror::Error;

use crate::body::BodyModel;
use crate::camera::Camera;
use crate::fit::attractors::AttractorObservations;
use crate::fit::silhouettes::SilhouetteObservations;
use crate::fit::{BodyState, FitConfig, FitError, FitSolution, ObservationType};
use crate::image::GrayImage;
use crate::silhouette::snake::{SnakeConfig, SnakeReport};
use crate::silhouette::{
    ForegroundConfig, Outline, SilhouetteError, SilhouetteRay, foreground, outline_of_mask, rays,
};
use crate::stereo::{Attractor, MatchCounts, RectifiedPair, StereoConfig, StereoError, match_pair};

/// Settings of the markerless observations. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerlessConfig {
    /// Correlation stereo.
    pub stereo: StereoConfig,
    /// Background subtraction.
    pub foreground: ForegroundConfig,
    /// The snakes.
    pub snake: SnakeConfig,
    /// How far the body's surface may lie beyond its joints' depths, metres
    /// (the stereo search covers the joints' depths widened by this).
    pub depth_margin_m: f64,
    /// σ of an attractor's distance to the surface in the fit, metres.
    pub attractor_sigma_m: f64,
    /// σ of a silhouette point, pixels (turned into metres at the body's
    /// depth).
    pub silhouette_sigma_px: f64,
}

impl Default for MarkerlessConfig {
    fn default() -> Self {
        Self {
            stereo: StereoConfig::default(),
            foreground: ForegroundConfig::default(),
            snake: SnakeConfig::default(),
            depth_margin_m: 0.3,
            attractor_sigma_m: 0.003,
            silhouette_sigma_px: 0.5,
        }
    }
}

/// Why the markerless observations failed.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum MarkerlessError {
    /// Stereo failed for a pair.
    #[error("stereo of cameras {a} and {b}: {source}")]
    Stereo {
        /// The pair's first camera (index).
        a: usize,
        /// Its second.
        b: usize,
        /// Why.
        source: StereoError,
    },
    /// A silhouette failed.
    #[error("silhouette in camera {camera}: {source}")]
    Silhouette {
        /// The camera (index).
        camera: usize,
        /// Why.
        source: SilhouetteError,
    },
    /// Not one image and one clean plate per camera.
    #[error("{cameras} cameras but {images} images and {backgrounds} clean plates")]
    Count {
        /// Cameras.
        cameras: usize,
        /// Images given.
        images: usize,
        /// Clean plates given.
        backgrounds: usize,
    },
    /// The body's joints are not in front of a pair.
    #[error("the body is not in front of cameras {a} and {b}")]
    NotInView {
        /// The pair's first camera.
        a: usize,
        /// Its second.
        b: usize,
    },
    /// A camera index beyond the rig (or observations of another rig).
    #[error("no camera {camera}: the rig has {count}")]
    NoSuchCamera {
        /// The index asked for.
        camera: usize,
        /// Cameras in the rig.
        count: usize,
    },
}

/// The cameras with every pair rectified (once per calibration).
#[derive(Clone, Debug)]
pub struct MarkerlessRig {
    cameras: Vec<Camera>,
    /// `(a, b, pair)` for every pair `a < b`.
    pairs: Vec<(usize, usize, RectifiedPair)>,
}

/// One pair's stereo outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct PairSummary {
    /// The pair's cameras.
    pub cameras: (usize, usize),
    /// Match counts.
    pub counts: MatchCounts,
}

/// The markerless observations of one frame set.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameObservations {
    /// Stereo attractors of every pair.
    pub attractors: Vec<Attractor>,
    /// Silhouette rays of every camera.
    pub rays: Vec<SilhouetteRay>,
    /// Per pair, its counts.
    pub pairs: Vec<PairSummary>,
    /// Per camera, its snake's refinement.
    pub snakes: Vec<SnakeReport>,
    /// Per camera, its outline's points, image pixels.
    pub outlines: Vec<Vec<Point2<f64>>>,
    /// σ of the silhouette rays at the body's depth, metres.
    pub silhouette_sigma_m: f64,
}

impl MarkerlessRig {
    /// Rectifies every pair of `cameras` whose geometry allows it (a pair
    /// converging too strongly for one image plane is left out).
    ///
    /// # Errors
    /// A pair with coincident centres.
    pub fn new(cameras: &[Camera]) -> Result<Self, MarkerlessError> {
        let mut pairs = Vec::new();
        for a in 0..cameras.len() {
            for b in a + 1..cameras.len() {
                match RectifiedPair::new(&cameras[a], &cameras[b]) {
                    Ok(pair) => pairs.push((a, b, pair)),
                    Err(StereoError::TooConvergent { .. } | StereoError::AlongTheBaseline) => {}
                    Err(source) => return Err(MarkerlessError::Stereo { a, b, source }),
                }
            }
        }
        Ok(Self {
            cameras: cameras.to_vec(),
            pairs,
        })
    }

    /// Replaces camera `camera`'s outline in `observations` by `outline` (a
    /// sketch refined, say), and its rays by the new outline's.
    ///
    /// # Errors
    /// No such camera.
    pub fn replace_outline(
        &self,
        observations: &mut FrameObservations,
        camera: usize,
        outline: Outline,
    ) -> Result<(), MarkerlessError> {
        let count = self.cameras.len();
        if camera >= count
            || observations.outlines.len() != count
            || observations.snakes.len() != count
        {
            return Err(MarkerlessError::NoSuchCamera { camera, count });
        }
        observations.outlines[camera] = outline.points;
        observations.snakes[camera] = outline.report;
        observations.rays = self
            .cameras
            .iter()
            .zip(&observations.outlines)
            .flat_map(|(c, points)| rays(c, points))
            .collect();
        Ok(())
    }

    /// The pairs used, as camera indices.
    #[must_use]
    pub fn pairs(&self) -> Vec<(usize, usize)> {
        self.pairs.iter().map(|(a, b, _)| (*a, *b)).collect()
    }

    /// The observations of one frame set: `images` and their clean plates
    /// `backgrounds` in camera order, the body's joints about where
    /// `joints_in_world` says (the last frame's fit, say).
    ///
    /// # Errors
    /// A count that does not match the cameras, images of the wrong size, a
    /// body out of view, or an empty foreground.
    pub fn observe(
        &self,
        images: &[GrayImage],
        backgrounds: &[GrayImage],
        joints_in_world: &[Point3<f64>],
        config: &MarkerlessConfig,
    ) -> Result<FrameObservations, MarkerlessError> {
        let n = self.cameras.len();
        if images.len() != n || backgrounds.len() != n {
            return Err(MarkerlessError::Count {
                cameras: n,
                images: images.len(),
                backgrounds: backgrounds.len(),
            });
        }
        let masks: Vec<_> = images
            .iter()
            .zip(backgrounds)
            .enumerate()
            .map(|(camera, (image, background))| {
                foreground(image, background, &config.foreground)
                    .map_err(|source| MarkerlessError::Silhouette { camera, source })
            })
            .collect::<Result<_, _>>()?;
        let mut attractors = Vec::new();
        let mut pairs = Vec::new();
        for (a, b, pair) in &self.pairs {
            let (a, b) = (*a, *b);
            let range = pair
                .depth_range_of(joints_in_world, config.depth_margin_m)
                .ok_or(MarkerlessError::NotInView { a, b })?;
            let stereo = match_pair(
                pair,
                &images[a],
                &images[b],
                Some((&masks[a], &masks[b])),
                range,
                &config.stereo,
            )
            .map_err(|source| MarkerlessError::Stereo { a, b, source })?;
            attractors.extend(stereo.attractors);
            pairs.push(PairSummary {
                cameras: (a, b),
                counts: stereo.counts,
            });
        }
        let mut all_rays = Vec::new();
        let mut snakes = Vec::new();
        let mut outlines = Vec::new();
        let mut depth_per_px = 0.0;
        for (camera_index, (camera, mask)) in self.cameras.iter().zip(&masks).enumerate() {
            let outline = outline_of_mask(mask, &config.snake).map_err(|source| {
                MarkerlessError::Silhouette {
                    camera: camera_index,
                    source,
                }
            })?;
            all_rays.extend(rays(camera, &outline.points));
            snakes.push(outline.report);
            outlines.push(outline.points);
            depth_per_px +=
                median_depth(camera, joints_in_world) / camera.interior.principal_distance_px;
        }
        Ok(FrameObservations {
            attractors,
            rays: all_rays,
            pairs,
            snakes,
            outlines,
            silhouette_sigma_m: config.silhouette_sigma_px * depth_per_px / n.max(1) as f64,
        })
    }
}

/// The median depth of `points` in front of `camera`, metres (1 m when none
/// is).
fn median_depth(camera: &Camera, points: &[Point3<f64>]) -> f64 {
    let mut depths: Vec<f64> = points
        .iter()
        .map(|p| camera.point_in_camera(p).z)
        .filter(|z| *z > 0.0)
        .collect();
    if depths.is_empty() {
        return 1.0;
    }
    let middle = depths.len() / 2;
    *depths.select_nth_unstable_by(middle, f64::total_cmp).1
}

/// Which observation types a fit uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObservationSwitches {
    /// Stereo attractors.
    pub stereo: bool,
    /// Silhouette rays.
    pub silhouettes: bool,
}

/// Outlier cutoffs of the annealed fit, σ (widest first).
const CUTOFFS_SIGMA: [f64; 2] = [8.0, 4.0];

/// Attractors whose Eq. 9 value exceeds this for every ellipsoid are left
/// out (points of no limb).
const MAX_ATTRACTOR_VALUE: f64 = 4.0;

/// Fits the body to `observations` (the types `switches` turns on) and
/// `others` (markers, say) from `start`: `others` alone first, when given;
/// then the pose alone with narrowing outlier cutoffs (a limb's width is
/// only worth adjusting once the points it should carry are its own), then
/// pose and shape (when `config` fits the shape), each stage from the last.
/// The cutoffs start narrow (8 σ): a wide first stage lets the points of
/// one limb pull another (the head and neck fold into a wrong minimum),
/// so the start must be within a few degrees — a tracked frame's — and its
/// bone lengths near the body's (the pose-only stage bends a body of the
/// wrong proportions into wrong minima; a sequence's shape, fitted once,
/// is what tracking starts with).
///
/// # Errors
/// No observation switched on, or as [`crate::fit::fit`].
pub fn fit_frame(
    model: &BodyModel,
    start: &BodyState,
    observations: &FrameObservations,
    switches: ObservationSwitches,
    others: &[&dyn ObservationType],
    markerless: &MarkerlessConfig,
    config: &FitConfig,
) -> Result<FitSolution, FitError> {
    if !switches.stereo && !switches.silhouettes && others.is_empty() {
        return Err(FitError::NoObservations);
    }
    let points: Vec<Point3<f64>> = observations
        .attractors
        .iter()
        .map(|a| a.point_in_world)
        .collect();
    let stage = |state: &BodyState, cutoff_sigma: f64, fit_config: &FitConfig| {
        let attractors = AttractorObservations {
            points: &points,
            sigma_m: markerless.attractor_sigma_m,
            max_value: MAX_ATTRACTOR_VALUE,
            cutoff_sigma,
        };
        let silhouettes = SilhouetteObservations {
            rays: &observations.rays,
            sigma_m: observations.silhouette_sigma_m,
            cutoff_sigma,
        };
        let mut all: Vec<&dyn ObservationType> = others.to_vec();
        if switches.stereo {
            all.push(&attractors);
        }
        if switches.silhouettes {
            all.push(&silhouettes);
        }
        crate::fit::fit(model, state, &all, fit_config)
    };
    let pose_only = FitConfig {
        fit_shape: false,
        ..*config
    };
    // Markers (or whatever else is given) first, on their own: they are the
    // surest observations and bring the body within the image-based
    // observations' reach.
    let start = if others.is_empty() {
        start.clone()
    } else {
        crate::fit::fit(model, start, others, config)?.state
    };
    let mut solution = stage(&start, CUTOFFS_SIGMA[0], &pose_only)?;
    for &cutoff in &CUTOFFS_SIGMA[1..] {
        solution = stage(&solution.state, cutoff, &pose_only)?;
    }
    if config.fit_shape {
        for &cutoff in &CUTOFFS_SIGMA[CUTOFFS_SIGMA.len() - 2..] {
            solution = stage(&solution.state, cutoff, config)?;
        }
    }
    Ok(solution)
}
