//! The views of one frame of the fitted motion: the fitted body's outline
//! projected into every camera (the ellipsoid model's silhouette,
//! [`solver::silhouette::model_outline_start`]) and, when the motion was
//! the synthetic walk, that frame's images rendered again (the scene is
//! deterministic) with their targets detected again and the frame's
//! reconstructed points, so that scrubbing
//! the timeline shows what the cameras saw and where the model sits in it.

use solver::body::BodyModel;
use solver::body::surface::BodySurface;
use solver::camera::{Camera, Point3};
use solver::detect::{DetectConfig, Detector};
use solver::silhouette::model_outline_start;
use solver::synth::{SynthConfig, SyntheticScene};
use solver::workflow::SyntheticMotion;
use web_sys::DedicatedWorkerGlobalScope;

use crate::worker::fitted::FittedBody;
use crate::worker::reply::{post, post_images, xyz_list};
use crate::worker_protocol::Reply;

/// Every how many outline pixels one is sent.
const OUTLINE_EVERY: usize = 2;

/// What the last fitted motion was observed with.
pub(super) struct ObservedMotion {
    cameras: Vec<Camera>,
    /// The synthetic scene that rendered it, if it was synthetic.
    scene: Option<SynthConfig>,
    /// Per frame, the reconstructed 3-D points (world frame, metres).
    points: Vec<Vec<Point3<f64>>>,
}

impl ObservedMotion {
    /// The fitted `motion`'s cameras (and its synthetic scene).
    pub(super) fn of(
        cameras: Vec<Camera>,
        scene: Option<SynthConfig>,
        motion: &SyntheticMotion,
    ) -> Self {
        Self {
            cameras,
            scene,
            points: motion.points.clone(),
        }
    }
}

/// [`crate::worker_protocol::Request::FrameView`] for frame `frame`
/// (0-based; clamped to the motion): the synthetic frame's images as a
/// [`Reply::Set`], then [`Reply::FrameView`] with the body's
/// outline per camera (pixels; empty where the body is out of view, or
/// everywhere before a motion is fitted).
pub(super) fn frame_view_job(
    scope: &DedicatedWorkerGlobalScope,
    observed: Option<&ObservedMotion>,
    fitted: Option<&FittedBody>,
    frame: usize,
) {
    let (frame, outlines) = outlines_at(scope, observed, fitted, frame);
    post(scope, &Reply::FrameView { frame, outlines });
}

/// The frame (clamped) and the body's outline per camera in it, the
/// synthetic frame's images posted on the way.
fn outlines_at(
    scope: &DedicatedWorkerGlobalScope,
    observed: Option<&ObservedMotion>,
    fitted: Option<&FittedBody>,
    frame: usize,
) -> (usize, Vec<Vec<[f64; 2]>>) {
    let (Some(observed), Some((shape, poses))) = (observed, fitted) else {
        return (frame, Vec::new());
    };
    let frame = frame.min(poses.len().saturating_sub(1));
    let Some(pose) = poses.get(frame) else {
        return (frame, Vec::new());
    };
    if let Some(config) = &observed.scene {
        let images = SyntheticScene::new(config.clone()).render_frame(frame as u64);
        let points = observed
            .points
            .get(frame)
            .map(|p| xyz_list(p))
            .unwrap_or_default();
        // The targets detected again, as the reconstruction saw them.
        let mut detector = Detector::new(DetectConfig::default());
        let targets: Vec<Vec<[f64; 2]>> = images
            .iter()
            .map(|image| {
                detector
                    .detect(image)
                    .iter()
                    .map(|t| [t.position_px.x, t.position_px.y])
                    .collect()
            })
            .collect();
        post_images(scope, frame, targets, points, Vec::new(), &images);
    }
    let Ok(surface) = BodySurface::new(&BodyModel::standard(), shape, pose) else {
        return (frame, Vec::new());
    };
    let outlines: Vec<Vec<[f64; 2]>> = observed
        .cameras
        .iter()
        .map(|camera| {
            model_outline_start(camera, &surface)
                .map(|boundary| {
                    boundary
                        .iter()
                        .step_by(OUTLINE_EVERY)
                        .map(|p| [p.x, p.y])
                        .collect()
                })
                .unwrap_or_default()
        })
        .collect();
    (frame, outlines)
}
