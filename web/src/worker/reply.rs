//! How the worker replies: the helpers every job posts with (a leaf of the
//! worker's modules).

use solver::GrayImage;
use solver::workflow::Progress;
use web_sys::DedicatedWorkerGlobalScope;

use crate::worker_protocol::{self, Payload, Reply, SetMeta};

/// Posts `reply` (without a payload).
pub(super) fn post(scope: &DedicatedWorkerGlobalScope, reply: &Reply) {
    worker_protocol::post_or_warn(scope, reply, Payload::none());
}

/// Posts how far a job is.
pub(super) fn post_progress(
    scope: &DedicatedWorkerGlobalScope,
    stage: &str,
    done: usize,
    total: usize,
) {
    post(
        scope,
        &Reply::Progress {
            stage: stage.to_owned(),
            done,
            total,
        },
    );
}

/// Milliseconds on the worker's clock.
pub(super) fn now_ms(scope: &DedicatedWorkerGlobalScope) -> f64 {
    scope.performance().map_or(0.0, |p| p.now())
}

/// A progress reporter posting at most every 100 ms (and at each end).
pub(super) fn progress_poster(scope: &DedicatedWorkerGlobalScope) -> impl FnMut(Progress) + '_ {
    let mut last_ms = f64::NEG_INFINITY;
    move |progress: Progress| {
        let now = now_ms(scope);
        if now - last_ms >= 100.0 || progress.done == progress.total {
            last_ms = now;
            post_progress(scope, progress.stage, progress.done, progress.total);
        }
    }
}

/// Posts each bundle adjustment iteration as [`Reply::Iteration`].
pub(super) fn iteration_poster(
    scope: &DedicatedWorkerGlobalScope,
) -> impl FnMut(&solver::bundle::IterationReport) + '_ {
    move |step| {
        post(
            scope,
            &Reply::Iteration {
                round: step.round,
                iteration: step.iteration,
                cost: step.cost,
                rms_px: step.rms_px,
            },
        );
    }
}

/// Points as `[x, y, z]`.
pub(super) fn xyz_list(points: &[solver::camera::Point3<f64>]) -> Vec<[f64; 3]> {
    points.iter().map(|p| [p.x, p.y, p.z]).collect()
}

/// Posts `images` to show as a [`Reply::Set`] with what to draw over them.
pub(super) fn post_images(
    scope: &DedicatedWorkerGlobalScope,
    index: usize,
    targets: Vec<Vec<[f64; 2]>>,
    points: Vec<[f64; 3]>,
    outlines: Vec<Vec<[f64; 2]>>,
    images: &[GrayImage],
) {
    let meta = SetMeta {
        index,
        sizes: images.iter().map(|i| [i.width(), i.height()]).collect(),
        targets,
        points,
        outlines,
    };
    worker_protocol::post_or_warn(scope, &Reply::Set(Box::new(meta)), Payload::images(images));
}
