//! The views of one frame of the fitted motion: the fitted body's outline
//! projected into every camera (the ellipsoid model's silhouette,
//! [`solver::silhouette::model_outline_start`]) and, when the motion was
//! the synthetic walk, that frame's images rendered again (the scene is
//! deterministic) with their targets detected again and the frame's
//! reconstructed points, so that scrubbing
//! the timeline shows what the cameras saw and where the model sits in it.

use serde_json::json;
use solver::body::BodyModel;
use solver::body::surface::BodySurface;
use solver::camera::{Camera, Point3};
use solver::detect::{DetectConfig, Detector};
use solver::silhouette::model_outline_start;
use solver::synth::{SynthConfig, SyntheticScene};
use solver::workflow::SyntheticMotion;
use web_sys::DedicatedWorkerGlobalScope;

use super::{LAST_FIT, post, post_images};

/// Every how many outline pixels one is sent.
const OUTLINE_EVERY: usize = 2;

/// What the last fitted motion was observed with.
struct ObservedMotion {
    cameras: Vec<Camera>,
    /// The synthetic scene that rendered it, if it was synthetic.
    scene: Option<SynthConfig>,
    /// Per frame, the reconstructed 3-D points (world frame, metres).
    points: Vec<Vec<Point3<f64>>>,
}

thread_local! {
    static OBSERVED: std::cell::RefCell<Option<ObservedMotion>> =
        const { std::cell::RefCell::new(None) };
}

/// Remembers the fitted `motion`'s cameras (and its synthetic scene).
pub(super) fn remember(cameras: Vec<Camera>, scene: Option<SynthConfig>, motion: &SyntheticMotion) {
    OBSERVED.with(|slot| {
        *slot.borrow_mut() = Some(ObservedMotion {
            cameras,
            scene,
            points: motion.points.clone(),
        });
    });
}

/// `frame_view` for frame `frame` (0-based; clamped to the motion): the
/// synthetic frame's images as a `set`, then `frame_view` with the body's
/// outline per camera (pixels; empty where the body is out of view, or
/// everywhere before a motion is fitted).
pub(super) fn frame_view_job(scope: &DedicatedWorkerGlobalScope, frame: usize) {
    let fitted = LAST_FIT.with(|last| last.borrow().clone());
    let outlines = OBSERVED.with(|slot| {
        let observed = slot.borrow();
        let (Some(observed), Some((shape, poses))) = (observed.as_ref(), fitted) else {
            return (frame, Vec::new());
        };
        let frame = frame.min(poses.len().saturating_sub(1));
        let Some(pose) = poses.get(frame) else {
            return (frame, Vec::new());
        };
        if let Some(config) = &observed.scene {
            let images = SyntheticScene::new(config.clone()).render_frame(frame as u64);
            let points: Vec<[f64; 3]> = observed
                .points
                .get(frame)
                .map(|p| p.iter().map(|p| [p.x, p.y, p.z]).collect())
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
            post_images(
                scope,
                json!({"index": frame, "targets": targets, "points": points}),
                &images,
            );
        }
        let surface = BodySurface::new(&BodyModel::standard(), &shape, pose);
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
    });
    post(
        scope,
        &json!({"kind": "frame_view", "frame": outlines.0, "outlines": outlines.1}),
    );
}
