//! The method end to end over frame sets, as the bridge's commands and the
//! browser's worker both run it:
//!
//! - a bar sequence → each view's two targets ([`BarDetector`]) →
//!   [`crate::calibrate::calibrate`];
//! - a target sequence → per set, detection, correspondence and forward
//!   intersection ([`Reconstructor`]) → [`crate::track::track`] →
//!   trajectories named by the body model and the body's dimensions and
//!   motion fitted to them ([`fit_trajectories`]).
//!
//! Each stage is its own module; this one only chains them, so that both
//! ends give the same answer for the same frames.

use nalgebra::Point2;
use thiserror::Error;

use crate::GrayImage;
use crate::body::BodyModel;
use crate::camera::{Camera, Point3};
use crate::correspond::{CorrespondConfig, CorrespondError, Correspondences, correspond};
use crate::detect::{DetectConfig, Detector};
use crate::fit::labelling::{LabelConfig, Labels, label};
use crate::fit::markers::{MarkerSet, Tracked};
use crate::fit::{FitConfig, FitError};
use crate::track::Trajectory;

/// Each camera's two bar targets per frame set.
#[derive(Clone, Debug)]
pub struct BarDetector {
    detectors: Vec<Detector>,
    /// Per camera, views left out for not holding exactly two targets.
    pub other_counts: Vec<usize>,
}

impl BarDetector {
    /// A detector per camera, default settings.
    #[must_use]
    pub fn new(camera_count: usize) -> Self {
        Self {
            detectors: vec![Detector::new(DetectConfig::default()); camera_count],
            other_counts: vec![0; camera_count],
        }
    }

    /// Per camera of the set, its two targets, or `None` when it does not
    /// see exactly two.
    pub fn views(&mut self, images: &[GrayImage]) -> Vec<Option<[Point2<f64>; 2]>> {
        images
            .iter()
            .zip(&mut self.detectors)
            .zip(&mut self.other_counts)
            .map(|((image, detector), other)| {
                if let [a, b] = detector.detect(image).as_slice() {
                    Some([a.position_px, b.position_px])
                } else {
                    *other += 1;
                    None
                }
            })
            .collect()
    }
}

/// One frame set reconstructed.
#[derive(Clone, Debug, PartialEq)]
pub struct FramePoints {
    /// Per view, the detected targets' centroids (pixels), in the
    /// detector's order (the indices of [`Correspondences`]).
    pub targets: Vec<Vec<Point2<f64>>>,
    /// The 3-D points and what was left over.
    pub correspondences: Correspondences,
}

impl FramePoints {
    /// The 3-D points, world frame, metres.
    #[must_use]
    pub fn positions(&self) -> Vec<Point3<f64>> {
        self.correspondences
            .points
            .iter()
            .map(|m| m.intersection.point_in_world)
            .collect()
    }
}

/// Counts over the sets a [`Reconstructor`] has seen.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReconstructionTotals {
    /// Frame sets.
    pub frames: usize,
    /// Per view, targets detected.
    pub target_counts: Vec<usize>,
    /// 3-D points made.
    pub point_count: usize,
    /// Sum of the points' ray residuals (RMS distance of the rays from the
    /// point), metres.
    pub ray_rms_sum_m: f64,
    /// Targets left in no point.
    pub unmatched_targets: usize,
    /// Two-view pairs refused as ambiguous.
    pub ambiguous_pairs: usize,
}

/// Detection, correspondence and intersection of frame set after frame set
/// of one calibrated rig (the detectors keep their scratch memory).
#[derive(Clone, Debug)]
pub struct Reconstructor {
    cameras: Vec<Camera>,
    detectors: Vec<Detector>,
    config: CorrespondConfig,
    /// What it has seen so far.
    pub totals: ReconstructionTotals,
}

impl Reconstructor {
    /// For the calibrated `cameras`.
    #[must_use]
    pub fn new(cameras: Vec<Camera>, config: CorrespondConfig) -> Self {
        let count = cameras.len();
        Self {
            cameras,
            detectors: vec![Detector::new(DetectConfig::default()); count],
            config,
            totals: ReconstructionTotals {
                target_counts: vec![0; count],
                ..ReconstructionTotals::default()
            },
        }
    }

    /// The cameras.
    #[must_use]
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// Reconstructs one set (one image per camera, in camera order).
    ///
    /// # Errors
    /// When the set does not hold one image per camera.
    pub fn frame(&mut self, images: &[GrayImage]) -> Result<FramePoints, CorrespondError> {
        if images.len() != self.cameras.len() {
            return Err(CorrespondError::ViewCount {
                cameras: self.cameras.len(),
                targets: images.len(),
            });
        }
        let targets: Vec<Vec<Point2<f64>>> = self
            .detectors
            .iter_mut()
            .zip(images)
            .map(|(detector, image)| {
                detector
                    .detect(image)
                    .iter()
                    .map(|t| t.position_px)
                    .collect()
            })
            .collect();
        let correspondences = correspond(&self.cameras, &targets, &self.config)?;
        let totals = &mut self.totals;
        totals.frames += 1;
        for (count, list) in totals.target_counts.iter_mut().zip(&targets) {
            *count += list.len();
        }
        totals.point_count += correspondences.points.len();
        totals.ray_rms_sum_m += correspondences
            .points
            .iter()
            .map(|m| m.intersection.ray_rms_m)
            .sum::<f64>();
        totals.unmatched_targets += correspondences
            .unmatched
            .iter()
            .map(Vec::len)
            .sum::<usize>();
        totals.ambiguous_pairs += correspondences.ambiguous_pairs;
        Ok(FramePoints {
            targets,
            correspondences,
        })
    }
}

/// Settings of [`fit_trajectories`].
#[derive(Clone, Debug)]
pub struct MotionFitConfig {
    /// σ of a marker position, metres.
    pub sigma_m: f64,
    /// Frames the body's dimensions are fitted over (the first with enough
    /// markers).
    pub shape_frames: usize,
    /// Fewest markers of the set in a frame for it to be fitted; frames
    /// with fewer keep the previous pose.
    pub min_markers: usize,
    /// How trajectories are named.
    pub label: LabelConfig,
    /// The least-squares settings.
    pub fit: FitConfig,
}

impl Default for MotionFitConfig {
    fn default() -> Self {
        Self {
            sigma_m: 0.002,
            shape_frames: 10,
            min_markers: 6,
            label: LabelConfig::default(),
            fit: FitConfig::default(),
        }
    }
}

/// The body fitted to a sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct FittedMotion {
    /// How the trajectories were named.
    pub labels: Labels,
    /// Per frame, per marker of the set, its observed position.
    pub marker_frames: Vec<Vec<Option<Point3<f64>>>>,
    /// The body's dimensions.
    pub shape: Vec<f64>,
    /// One pose per frame.
    pub poses: Vec<Vec<f64>>,
    /// Frames with too few markers, which kept the previous pose.
    pub skipped: Vec<usize>,
    /// Per frame, the DOFs its markers left undetermined (every DOF in a
    /// skipped frame).
    pub undetermined_dofs: Vec<Vec<usize>>,
    /// RMS distance of the markers from the model's, per coordinate, metres.
    pub rms_m: f64,
}

/// Why a stage of the pipeline failed.
#[derive(Debug, Error)]
pub enum PipelineError {
    /// The fit (or the naming of the trajectories) failed.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// No frame has enough markers.
    #[error("no frame has {0} or more of the marker set's markers")]
    TooFewMarkers(usize),
}

/// The tracker's trajectories as the labelling takes them.
#[must_use]
pub fn anonymous_trajectories<'a>(
    trajectories: impl IntoIterator<Item = &'a Trajectory>,
) -> Vec<crate::fit::labelling::Trajectory> {
    trajectories
        .into_iter()
        .map(|t| crate::fit::labelling::Trajectory {
            start_frame: t.start_frame,
            points: t.points.clone(),
        })
        .collect()
}

/// Names `trajectories` (over `frame_count` frames) by the body model with
/// `set`, fits the body's dimensions over the first frames, then every frame
/// with them (`progress(done, frames)`).
///
/// # Errors
/// When the trajectories cannot be named or no frame has enough markers.
pub fn fit_trajectories(
    model: &BodyModel,
    set: &MarkerSet,
    trajectories: &[crate::fit::labelling::Trajectory],
    frame_count: usize,
    config: &MotionFitConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<FittedMotion, PipelineError> {
    let labels = label(model, set, trajectories, frame_count, &config.label)?;
    let marker_frames = labels.marker_frames(trajectories, set.markers.len(), frame_count);
    let (
        shape,
        Tracked {
            poses,
            skipped,
            undetermined_dofs,
        },
    ) = fit_marker_frames(model, set, &marker_frames, config, progress)?;
    let rms_m = set
        .rms_m(model, &shape, &poses, &marker_frames)
        .map_err(FitError::from)?
        / 3_f64.sqrt();
    Ok(FittedMotion {
        labels,
        marker_frames,
        shape,
        poses,
        skipped,
        undetermined_dofs,
        rms_m,
    })
}

/// The body's dimensions over the first [`MotionFitConfig::shape_frames`]
/// frames with enough markers, then every frame with them, warm started.
///
/// # Errors
/// When no frame has enough markers, or a fit fails.
pub fn fit_marker_frames(
    model: &BodyModel,
    set: &MarkerSet,
    marker_frames: &[Vec<Option<Point3<f64>>>],
    config: &MotionFitConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Vec<f64>, Tracked), PipelineError> {
    let chosen = shape_frames(marker_frames, config)?;
    let shape = set
        .fit_sequence(model, &chosen, config.sigma_m, &config.fit)?
        .shape;
    let tracked = fit_poses(model, set, &shape, marker_frames, config, progress)?;
    Ok((shape, tracked))
}

/// The frames the body's dimensions are fitted over: the first
/// [`MotionFitConfig::shape_frames`] with at least
/// [`MotionFitConfig::min_markers`] markers.
///
/// # Errors
/// When no frame has enough markers.
pub fn shape_frames(
    marker_frames: &[Vec<Option<Point3<f64>>>],
    config: &MotionFitConfig,
) -> Result<Vec<Vec<Option<Point3<f64>>>>, PipelineError> {
    let chosen: Vec<Vec<Option<Point3<f64>>>> = marker_frames
        .iter()
        .filter(|p| p.iter().flatten().count() >= config.min_markers)
        .take(config.shape_frames.max(1))
        .cloned()
        .collect();
    if chosen.is_empty() {
        return Err(PipelineError::TooFewMarkers(config.min_markers));
    }
    Ok(chosen)
}

/// Every frame with the body's dimensions `shape` held, warm started.
///
/// # Errors
/// When a fit fails.
pub fn fit_poses(
    model: &BodyModel,
    set: &MarkerSet,
    shape: &[f64],
    marker_frames: &[Vec<Option<Point3<f64>>>],
    config: &MotionFitConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Tracked, PipelineError> {
    let held = FitConfig {
        fit_shape: false,
        ..config.fit
    };
    Ok(set.track(
        model,
        shape,
        marker_frames,
        config.sigma_m,
        config.min_markers,
        &held,
        progress,
    )?)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::synth::walker::AngleErrors;
    use crate::synth::{SynthConfig, SyntheticScene};
    use crate::track::{TrackConfig, track};

    #[test]
    fn the_walker_is_reconstructed_tracked_and_fitted() {
        let mut scene = SyntheticScene::new(SynthConfig::default());
        let mut reconstructor =
            Reconstructor::new(scene.cameras().to_vec(), CorrespondConfig::default());
        let frames = 30;
        let mut points = Vec::new();
        for k in 0..frames {
            let images = scene.render_frame(k);
            let frame = reconstructor.frame(&images).expect("three views");
            points.push(frame.positions());
        }
        let totals = &reconstructor.totals;
        assert_eq!(totals.frames, 30);
        // The walker's 14 markers, nearly all found in every frame.
        assert!(
            totals.point_count >= 30 * 13,
            "{} points",
            totals.point_count
        );
        assert!(totals.ray_rms_sum_m / (totals.point_count as f64) < 1e-3);
        let tracks = track(
            &points,
            &TrackConfig {
                frame_interval_s: 1.0 / scene.config().frame_rate_hz,
                ..TrackConfig::default()
            },
        )
        .expect("tracks");
        let walker = scene.walker().expect("the walker performs");
        let (model, set) = (walker.model(), walker.markers());
        let fitted = fit_trajectories(
            model,
            set,
            &anonymous_trajectories(&tracks.trajectories),
            frames as usize,
            &MotionFitConfig::default(),
            &mut |_, _| {},
        )
        .expect("fits");
        assert_eq!(fitted.poses.len(), 30);
        assert!(fitted.labels.marker_of.iter().flatten().count() >= 14);
        // The walker is the model itself: millimetres from its markers.
        assert!(fitted.rms_m < 0.002, "{} m", fitted.rms_m);
        let truth = scene
            .walker_poses(frames as usize)
            .expect("the walker performs");
        let errors = AngleErrors::between(model, &truth, &fitted.poses, &fitted.undetermined_dofs);
        println!(
            "walker: marker RMS {:.2} mm, joint angles {:.2}° RMS (worst {:.1}°) over {} DOFs",
            fitted.rms_m * 1e3,
            errors.rms_deg,
            errors.max_deg,
            errors.dofs
        );
        assert!(errors.dofs >= 20, "{errors:?}");
        assert!(errors.rms_deg < 2.0, "{errors:?}");
        // The body's dimensions: the thigh within 1 cm of the walker's.
        let thigh = model.joints[model.joint_index("LeftUpLeg").expect("thigh")].length;
        assert!((fitted.shape[thigh] - walker.shape()[thigh]).abs() < 0.01);
    }

    #[test]
    fn a_set_of_the_wrong_size_is_refused() {
        let scene = SyntheticScene::new(SynthConfig::default());
        let mut reconstructor =
            Reconstructor::new(scene.cameras().to_vec(), CorrespondConfig::default());
        assert!(matches!(
            reconstructor.frame(&[]),
            Err(CorrespondError::ViewCount { .. })
        ));
    }
}
