//! The standalone synthetic workflow, from calibration to animation: what
//! the browser app runs with no bridge and no camera, and what its tests
//! compare with the native build.
//!
//! 1. **Calibration**: [`SyntheticScene`] renders a bar sequence (two
//!    targets [`SynthConfig::bar_length_m`] apart); each view's two targets
//!    ([`BarDetector`]) and three floor marks (origin, `+x`, `+y`: the axis
//!    points a user measures once, here projected with 0.02 px of noise) go
//!    to [`calibrate`], which places the world frame on the marks, `z` up.
//! 2. **Motion**: the scene renders the walking body model; each set is
//!    reconstructed with the calibrated cameras ([`Reconstructor`]), the
//!    points are tracked ([`track`]), and the trajectories are named and
//!    fitted with the walker's marker set ([`fit_trajectories`]). The fitted
//!    joint angles are compared with the walker's own
//!    ([`walk_angle_errors`]).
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
use crate::pipeline::{
    BarDetector, FittedMotion, FramePoints, MotionFitConfig, PipelineError, Reconstructor,
    anonymous_trajectories, fit_trajectories,
};
use crate::synth::walker::{AngleErrors, Walker};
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
    /// The fit failed.
    #[error("fit: {0}")]
    Fit(#[from] PipelineError),
    /// A set without one image per camera.
    #[error("set {set} has {images} images for {cameras} cameras")]
    SetImages {
        /// The set (0-based, in the order given).
        set: usize,
        /// Images in it.
        images: usize,
        /// Cameras.
        cameras: usize,
    },
    /// A set's image does not have its camera's size.
    #[error("set {set}, camera {camera}: the image is {found:?} pixels, the camera's {expected:?}")]
    ImageSize {
        /// The set (0-based, in the order given).
        set: usize,
        /// The camera (index).
        camera: usize,
        /// The image's width and height.
        found: (u32, u32),
        /// The camera's.
        expected: (u32, u32),
    },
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
    let mut builder = CalibrationBuilder::new(image_sizes(&truth));
    for index in 0..config.bar_sets {
        builder.push(&scene.render_bar_frame(index as u64))?;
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
    let calibrate_config = CalibrateConfig {
        bar_length_m: config.scene.bar_length_m,
        world: WorldFrame::ThreePoints {
            origin: 0,
            x_axis: 1,
            plane: 2,
        },
        ..CalibrateConfig::default()
    };
    let (calibration, bar_lengths_m) = builder.finish(marks, &calibrate_config, iteration)?;
    Ok(SyntheticCalibration {
        truth_errors: errors_in_world(&calibration.cameras, &truth),
        calibration,
        bar_lengths_m,
    })
}

/// The image sizes of `cameras`, as [`BarObservations`] names them.
#[must_use]
pub fn image_sizes(cameras: &[Camera]) -> Vec<ImageSize> {
    cameras
        .iter()
        .map(|c| ImageSize {
            name: c.name.clone(),
            width_px: c.width_px,
            height_px: c.height_px,
        })
        .collect()
}

/// A calibration from bar sets that come one by one (rendered, or a
/// bridge's stream of a bar waved through the volume): each set's two
/// targets per view detected as it comes ([`BarDetector`]), the bundle
/// adjustment run at the end ([`calibrate`]).
#[derive(Clone, Debug)]
pub struct CalibrationBuilder {
    cameras: Vec<ImageSize>,
    detector: BarDetector,
    frames: Vec<Vec<Option<[Point2<f64>; 2]>>>,
}

impl CalibrationBuilder {
    /// For sets of cameras of these image sizes.
    #[must_use]
    pub fn new(cameras: Vec<ImageSize>) -> Self {
        Self {
            detector: BarDetector::new(cameras.len()),
            cameras,
            frames: Vec::new(),
        }
    }

    /// Sets taken so far.
    #[must_use]
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no set came yet.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Sets in which at least two views saw exactly the bar's two targets.
    #[must_use]
    pub fn usable(&self) -> usize {
        self.frames
            .iter()
            .filter(|views| views.iter().flatten().count() >= 2)
            .count()
    }

    /// Detects the bar in one set (one image per camera, in camera order).
    ///
    /// # Errors
    /// A set of another camera count, or an image of another size than its
    /// camera's.
    pub fn push(&mut self, images: &[GrayImage]) -> Result<(), WorkflowError> {
        if images.len() != self.cameras.len() {
            return Err(WorkflowError::SetImages {
                set: self.frames.len(),
                images: images.len(),
                cameras: self.cameras.len(),
            });
        }
        for (camera, (image, size)) in images.iter().zip(&self.cameras).enumerate() {
            if (image.width(), image.height()) != (size.width_px, size.height_px) {
                return Err(WorkflowError::ImageSize {
                    set: self.frames.len(),
                    camera,
                    found: (image.width(), image.height()),
                    expected: (size.width_px, size.height_px),
                });
            }
        }
        self.frames.push(self.detector.views(images));
        Ok(())
    }

    /// Calibrates from the sets taken and `tie_points` (per point, per
    /// camera; empty for none): the calibration and the adjusted bar length
    /// of every position used, metres.
    ///
    /// # Errors
    /// As [`calibrate`] (too few usable sets, a camera that never saw the
    /// bar, a degenerate sequence…).
    pub fn finish(
        self,
        tie_points: Vec<Vec<Option<Point2<f64>>>>,
        config: &CalibrateConfig,
        iteration: &mut dyn FnMut(&IterationReport),
    ) -> Result<(Calibration, Vec<f64>), WorkflowError> {
        let observations = BarObservations {
            cameras: self.cameras,
            frames: self.frames,
            tie_points,
            ends_labelled: false,
        };
        let calibration = calibrate(&observations, config, iteration)?;
        let bar_lengths_m = calibration
            .bar_ends
            .iter()
            .map(|(_, [a, b])| (b - a).norm())
            .collect();
        Ok((calibration, bar_lengths_m))
    }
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

    /// The cameras the sets are reconstructed with.
    #[must_use]
    pub fn cameras(&self) -> &[Camera] {
        self.reconstructor.cameras()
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
        let walker = Walker::new();
        let (model, marker_set) = (walker.model(), walker.markers().clone());
        let fitted = fit_trajectories(
            model,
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

/// The walk's true poses, set by set: the first `sets` frames of the scene
/// of `config` (`None` when its performer is not the walker).
#[must_use]
pub fn walk_truth(config: &WorkflowConfig, sets: usize) -> Option<Vec<Vec<f64>>> {
    SyntheticScene::new(config.scene.clone()).walker_poses(sets)
}

/// How far the fit of the walk (its sets the scene's first frames) is from
/// the walker's true joint angles, over the rotations each frame's fit
/// determined.
#[must_use]
pub fn walk_angle_errors(config: &WorkflowConfig, fitted: &FittedMotion) -> Option<AngleErrors> {
    let truth = walk_truth(config, fitted.poses.len())?;
    Some(AngleErrors::between(
        &BodyModel::standard(),
        &truth,
        &fitted.poses,
        &fitted.undetermined_dofs,
    ))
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

    // Native only: rendering and detecting its sets was most of the wasm
    // suite's time, which must stay under its runner's 30 s (it reached
    // 28–29.6 s in fresh-clone CI runs); the browser's standalone workflow
    // test runs this pipeline in wasm in full.
    #[cfg(not(target_arch = "wasm32"))]
    #[test]
    fn the_synthetic_workflow_calibrates_then_fits_the_walk() {
        let (bar_sets, walk_sets) = (150, 30);
        let config = WorkflowConfig {
            bar_sets,
            walk_sets,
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
        assert_eq!(motion.fitted.poses.len(), walk_sets);
        assert!(motion.fitted.rms_m < 0.002, "{} m", motion.fitted.rms_m);
        assert!(motion.fitted.labels.marker_of.iter().flatten().count() >= 13);
        // With the calibrated cameras, the walker's angles come back.
        let errors = walk_angle_errors(&config, &motion.fitted).expect("the walker performs");
        println!("workflow: joint angles {errors:?}");
        assert!(errors.dofs >= 20 && errors.rms_deg < 2.0, "{errors:?}");
    }

    /// Sets as a bridge streams them: no floor marks, so the world frame is
    /// the first camera's and only what it does not fix is compared — the
    /// principal distances and the distances between the cameras (the
    /// bar's scale).
    #[test]
    fn bar_sets_streamed_one_by_one_calibrate_the_rig() {
        let config = SynthConfig::default();
        let mut scene = SyntheticScene::new(config.clone());
        let truth = scene.cameras().to_vec();
        let mut builder = CalibrationBuilder::new(image_sizes(&truth));
        assert!(builder.is_empty());
        let first = scene.render_bar_frame(0);
        assert!(matches!(
            builder.push(&first[..2]),
            Err(WorkflowError::SetImages {
                set: 0,
                images: 2,
                cameras: 3
            })
        ));
        let small = vec![GrayImage::new(64, 48); 3];
        assert!(matches!(
            builder.push(&small),
            Err(WorkflowError::ImageSize { camera: 0, .. })
        ));
        for index in 0..120 {
            builder.push(&scene.render_bar_frame(index)).expect("a set");
        }
        assert_eq!(builder.len(), 120);
        assert!(builder.usable() > 100, "{} usable", builder.usable());
        let calibrate_config = CalibrateConfig {
            bar_length_m: config.bar_length_m,
            ..CalibrateConfig::default()
        };
        let (calibration, bar_lengths_m) = builder
            .finish(Vec::new(), &calibrate_config, &mut |_| {})
            .expect("calibrates");
        assert_eq!(bar_lengths_m.len(), calibration.bar_ends.len());
        let centre = |c: &Camera| c.world_from_camera.centre_in_world();
        for (found, true_camera) in calibration.cameras.iter().zip(&truth) {
            let relative = (found.interior.principal_distance_px
                - true_camera.interior.principal_distance_px)
                .abs()
                / true_camera.interior.principal_distance_px;
            assert!(relative < 1e-3, "principal distance off by {relative}");
        }
        for (a, b) in [(0, 1), (0, 2), (1, 2)] {
            let found = (centre(&calibration.cameras[a]) - centre(&calibration.cameras[b])).norm();
            let true_m = (centre(&truth[a]) - centre(&truth[b])).norm();
            assert!(
                (found - true_m).abs() < 2e-3,
                "cameras {a}–{b}: {found} m apart, truly {true_m} m"
            );
        }
        // Too few sets: the calibration's own error, named.
        let mut short = CalibrationBuilder::new(image_sizes(&truth));
        short.push(&first).expect("a set");
        assert!(matches!(
            short.finish(Vec::new(), &calibrate_config, &mut |_| {}),
            Err(WorkflowError::Calibrate(_))
        ));
    }
}
