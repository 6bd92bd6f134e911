//! The standalone synthetic workflow, from calibration to animation: what
//! the browser app runs with no bridge and no camera, and what its tests
//! compare with the native build.
//!
//! 1. **Calibration**: [`SyntheticScene`] renders a bar sequence (two
//!    targets [`SynthConfig::bar_length_m`] apart); each view's two targets
//!    ([`BarDetector`]) and three floor marks (origin, `+x`, `+y`: the axis
//!    points a user measures once, here projected with 0.02 px of noise) go
//!    to [`calibrate`], which places the world frame on the marks, `z` up.
//! 2. **Motion**: the scene renders the walking figure; each set is
//!    reconstructed with the calibrated cameras ([`Reconstructor`]), the
//!    points are tracked ([`track`]), and the trajectories are named and
//!    fitted with the walker's marker set ([`fit_trajectories`]).
//!
//! Everything is deterministic: the same settings give the same numbers on
//! every target.

use nalgebra::{Point2, Vector2};
use rand::SeedableRng as _;
use thiserror::Error;

use crate::GrayImage;
use crate::body::BodyModel;
use crate::bundle::IterationReport;
use crate::calibrate::{
    BarObservations, CalibrateConfig, CalibrateError, Calibration, ImageSize, WorldFrame, calibrate,
};
use crate::camera::{Camera, Point3};
use crate::correspond::{CorrespondConfig, CorrespondError};
use crate::fit::markers::MarkerSet;
use crate::fit::retarget::{RetargetError, WALKER_JOINTS, paired_markers};
use crate::pipeline::{
    BarDetector, FittedMotion, FramePoints, MotionFitConfig, PipelineError, Reconstructor,
    anonymous_trajectories, fit_trajectories,
};
use crate::synth::{Gaussian, SceneRng, SynthConfig, SyntheticScene};
use crate::track::{TrackConfig, TrackError, Tracks, track};

/// Where a long step stands, for a progress bar.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    /// What is being done ("rendering and detecting the bar", …).
    pub stage: &'static str,
    /// Units done.
    pub done: usize,
    /// Units in all.
    pub total: usize,
}

/// Settings of the workflow.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkflowConfig {
    /// The scene: rig, image size, frame rate, noise seed.
    pub scene: SynthConfig,
    /// Frame sets of the bar sequence.
    pub bar_sets: usize,
    /// Frame sets of the walk.
    pub walk_sets: usize,
    /// σ of the floor marks' image positions, pixels: retro-reflective
    /// marks measured as the targets are, to a few hundredths of a pixel
    /// (the adjustment weights tie points as it weights the bar).
    pub mark_noise_px: f64,
}

impl Default for WorkflowConfig {
    fn default() -> Self {
        Self {
            scene: SynthConfig::default(),
            bar_sets: 200,
            walk_sets: 75,
            mark_noise_px: 0.02,
        }
    }
}

/// Why the workflow stopped.
#[derive(Debug, Error)]
pub enum WorkflowError {
    /// The calibration failed (its reason names the problem).
    #[error("calibration: {0}")]
    Calibrate(#[from] CalibrateError),
    /// A set could not be reconstructed.
    #[error("reconstruction: {0}")]
    Correspond(#[from] CorrespondError),
    /// Tracking failed.
    #[error("tracking: {0}")]
    Track(#[from] TrackError),
    /// The walker's marker set could not be made.
    #[error("marker set: {0}")]
    MarkerSet(#[from] RetargetError),
    /// The fit failed.
    #[error("fit: {0}")]
    Fit(#[from] PipelineError),
    /// The calibrated rig does not match the scene.
    #[error("the calibration has {found} cameras, the scene {scene}")]
    CameraCount {
        /// In the calibration.
        found: usize,
        /// In the scene.
        scene: usize,
    },
}

/// The calibration step's outcome.
#[derive(Clone, Debug)]
pub struct SyntheticCalibration {
    /// The calibration and its report.
    pub calibration: Calibration,
    /// Per camera, (principal distance relative error, projection centre
    /// distance in metres) against the scene's true cameras.
    pub truth_errors: Vec<(f64, f64)>,
    /// The adjusted bar lengths, metres, one per position used.
    pub bar_lengths_m: Vec<f64>,
}

/// The floor marks: origin, on `+x`, on the `+y` side (world frame, metres).
pub const FLOOR_MARKS_M: [[f64; 3]; 3] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];

/// Step 1: renders and detects the bar sequence, calibrates.
///
/// # Errors
/// When the calibration fails.
pub fn calibrate_synthetic(
    config: &WorkflowConfig,
    progress: &mut dyn FnMut(Progress),
    iteration: &mut dyn FnMut(&IterationReport),
) -> Result<SyntheticCalibration, WorkflowError> {
    let mut scene = SyntheticScene::new(config.scene.clone());
    let truth = scene.cameras().to_vec();
    let mut bar = BarDetector::new(truth.len());
    let mut frames = Vec::with_capacity(config.bar_sets);
    for index in 0..config.bar_sets {
        frames.push(bar.views(&scene.render_bar_frame(index as u64)));
        progress(Progress {
            stage: "rendering and detecting the bar",
            done: index + 1,
            total: config.bar_sets,
        });
    }
    let mut rng = SceneRng::seed_from_u64(config.scene.seed ^ 0xf100_4a4b);
    let normal = Gaussian::new();
    let marks: Vec<Vec<Option<Point2<f64>>>> = FLOOR_MARKS_M
        .iter()
        .map(|mark| {
            let point = Point3::from(*mark);
            truth
                .iter()
                .map(|camera| {
                    camera.project(&point).map(|uv| {
                        let mut jitter =
                            || config.mark_noise_px * f64::from(normal.sample(&mut rng));
                        uv + Vector2::new(jitter(), jitter())
                    })
                })
                .collect()
        })
        .collect();
    let observations = BarObservations {
        cameras: truth
            .iter()
            .map(|c| ImageSize {
                name: c.name.clone(),
                width_px: c.width_px,
                height_px: c.height_px,
            })
            .collect(),
        frames,
        tie_points: marks,
    };
    let calibrate_config = CalibrateConfig {
        bar_length_m: config.scene.bar_length_m,
        world: WorldFrame::ThreePoints {
            origin: 0,
            x_axis: 1,
            plane: 2,
        },
        ..CalibrateConfig::default()
    };
    let calibration = calibrate(&observations, &calibrate_config, iteration)?;
    let bar_lengths_m = calibration
        .bar_ends
        .iter()
        .map(|(_, [a, b])| (b - a).norm())
        .collect();
    Ok(SyntheticCalibration {
        truth_errors: errors_in_world(&calibration.cameras, &truth),
        calibration,
        bar_lengths_m,
    })
}

/// Per camera, (principal distance relative error, projection centre
/// distance) between `found` and `truth`, both in the world frame.
fn errors_in_world(found: &[Camera], truth: &[Camera]) -> Vec<(f64, f64)> {
    found
        .iter()
        .zip(truth)
        .map(|(a, b)| {
            (
                (a.interior.principal_distance_px - b.interior.principal_distance_px).abs()
                    / b.interior.principal_distance_px,
                (a.world_from_camera.0.translation.vector
                    - b.world_from_camera.0.translation.vector)
                    .norm(),
            )
        })
        .collect()
}

/// The motion step's outcome.
#[derive(Clone, Debug)]
pub struct SyntheticMotion {
    /// Per set, the reconstructed 3-D points (world frame, metres).
    pub points: Vec<Vec<Point3<f64>>>,
    /// Per set, the ray residual of each point, metres.
    pub ray_rms_m: Vec<Vec<f64>>,
    /// The trajectories.
    pub tracks: Tracks,
    /// The walker's marker set.
    pub marker_set: MarkerSet,
    /// The body fitted to them.
    pub fitted: FittedMotion,
    /// The scene's frame interval, seconds.
    pub frame_time_s: f64,
}

/// The scene's walk, rendered: what [`reconstruct_and_fit`] consumes (kept
/// apart so a benchmark can time the method without the rendering).
#[must_use]
pub fn render_walk(config: &WorkflowConfig) -> Vec<Vec<GrayImage>> {
    let mut scene = SyntheticScene::new(config.scene.clone());
    (0..config.walk_sets as u64)
        .map(|k| scene.render_frame(k))
        .collect()
}

/// Step 2: reconstructs `sets` with `cameras`, tracks and fits; `on_set`
/// hears of every set reconstructed (for showing it).
///
/// # Errors
/// When a stage fails.
pub fn reconstruct_and_fit(
    config: &WorkflowConfig,
    cameras: &[Camera],
    sets: &mut dyn Iterator<Item = Vec<GrayImage>>,
    progress: &mut dyn FnMut(Progress),
    on_set: &mut dyn FnMut(usize, &[GrayImage], &FramePoints),
) -> Result<SyntheticMotion, WorkflowError> {
    let scene_cameras = config.scene.camera_count;
    if cameras.len() != scene_cameras {
        return Err(WorkflowError::CameraCount {
            found: cameras.len(),
            scene: scene_cameras,
        });
    }
    let mut builder = MotionBuilder::new(cameras.to_vec());
    for (index, images) in sets.enumerate() {
        let frame = builder.push(&images)?;
        on_set(index, &images, &frame);
        progress(Progress {
            stage: "reconstructing the walk",
            done: index + 1,
            total: config.walk_sets,
        });
    }
    builder.finish(1.0 / config.scene.frame_rate_hz, progress)
}

/// The motion step set by set, for sets that arrive one at a time (a live
/// stream, a recording played to the page): each is reconstructed when it
/// comes, the tracking and fit run at the end.
#[derive(Clone, Debug)]
pub struct MotionBuilder {
    reconstructor: Reconstructor,
    points: Vec<Vec<Point3<f64>>>,
    ray_rms_m: Vec<Vec<f64>>,
}

impl MotionBuilder {
    /// For sets of the calibrated `cameras`.
    #[must_use]
    pub fn new(cameras: Vec<Camera>) -> Self {
        Self {
            reconstructor: Reconstructor::new(cameras, CorrespondConfig::default()),
            points: Vec::new(),
            ray_rms_m: Vec::new(),
        }
    }

    /// Sets reconstructed so far.
    #[must_use]
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no set came yet.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Reconstructs one set (one image per camera).
    ///
    /// # Errors
    /// When the set does not hold one image per camera.
    pub fn push(&mut self, images: &[GrayImage]) -> Result<FramePoints, WorkflowError> {
        let frame = self.reconstructor.frame(images)?;
        self.points.push(frame.positions());
        self.ray_rms_m.push(
            frame
                .correspondences
                .points
                .iter()
                .map(|m| m.intersection.ray_rms_m)
                .collect(),
        );
        Ok(frame)
    }

    /// Tracks the points (sets `frame_time_s` apart) and fits the body to
    /// the trajectories with the walker's marker set.
    ///
    /// # Errors
    /// When tracking, naming or the fit fails.
    pub fn finish(
        self,
        frame_time_s: f64,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<SyntheticMotion, WorkflowError> {
        let tracks = track(
            &self.points,
            &TrackConfig {
                frame_interval_s: frame_time_s,
                ..TrackConfig::default()
            },
        )?;
        let model = BodyModel::standard();
        let marker_set = paired_markers(&model, WALKER_JOINTS, None)?;
        let fitted = fit_trajectories(
            &model,
            &marker_set,
            &anonymous_trajectories(&tracks.trajectories),
            self.points.len(),
            &MotionFitConfig::default(),
            &mut |done, total| {
                progress(Progress {
                    stage: "fitting the body",
                    done,
                    total,
                });
            },
        )?;
        Ok(SyntheticMotion {
            points: self.points,
            ray_rms_m: self.ray_rms_m,
            tracks,
            marker_set,
            fitted,
            frame_time_s,
        })
    }
}

/// Both steps: the rig calibrated from the bar, then the walk reconstructed
/// and fitted with it.
///
/// # Errors
/// When a stage fails.
pub fn run(
    config: &WorkflowConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<(SyntheticCalibration, SyntheticMotion), WorkflowError> {
    let calibration = calibrate_synthetic(config, progress, &mut |_| {})?;
    let mut scene = SyntheticScene::new(config.scene.clone());
    let mut sets = (0..config.walk_sets as u64).map(|k| scene.render_frame(k));
    let motion = reconstruct_and_fit(
        config,
        &calibration.calibration.cameras,
        &mut sets,
        progress,
        &mut |_, _, _| {},
    )?;
    Ok((calibration, motion))
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn the_synthetic_workflow_calibrates_then_fits_the_walk() {
        let config = WorkflowConfig {
            bar_sets: 150,
            walk_sets: 30,
            ..WorkflowConfig::default()
        };
        let (calibration, motion) = run(&config, &mut |_| {}).expect("runs");
        for (relative, centre_m) in &calibration.truth_errors {
            assert!(*relative < 1e-3, "principal distance off by {relative}");
            // In the frame of the floor marks: their datum error at the
            // cameras' 4 m, not the adjustment's.
            assert!(*centre_m < 0.01, "centre {centre_m} m off");
        }
        let report = &calibration.calibration.report;
        assert!(report.bar_spread_m / config.scene.bar_length_m < 1e-3);
        assert_eq!(motion.fitted.poses.len(), 30);
        assert!(motion.fitted.rms_m < 0.02, "{} m", motion.fitted.rms_m);
        assert!(motion.fitted.labels.marker_of.iter().flatten().count() >= 13);
    }
}
