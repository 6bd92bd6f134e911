//! Semi-automatic silhouettes (issue 8): an outline sketched roughly on the
//! image, or the current model's projected outline, refined coarse to fine
//! by a snake to the textured body's edges in the image itself (no clean
//! plate), measured against the true body's projected outline.
#![allow(
    clippy::expect_used,
    reason = "test code: a failed set-up should stop the test"
)]

use nalgebra::{Point2, Vector2};
use solver::body::BodyModel;
use solver::body::surface::BodySurface;
use solver::camera::Camera;
use solver::fit::BodyState;
use solver::silhouette::snake::Snake;
use solver::silhouette::{OutlineRefinement, model_outline_start, refine_outline};
use solver::synth::surface::{SurfaceRendering, outline_errors, reaching_pose, tracked_start};
use solver::synth::{SynthConfig, SyntheticScene};

struct View {
    model: BodyModel,
    truth: BodyState,
    surface: BodySurface,
    camera: Camera,
    image: solver::GrayImage,
}

fn view() -> View {
    let model = BodyModel::standard();
    let truth = BodyState {
        shape: model.standard_shape.clone(),
        pose: reaching_pose(&model),
    };
    let surface =
        BodySurface::new(&model, &truth.shape, &truth.pose).unwrap_or_else(|e| panic!("{e}"));
    let scene = SyntheticScene::new(SynthConfig::default());
    let camera = scene.cameras()[0].clone();
    let image = surface.render(&camera, &SurfaceRendering::default());
    View {
        model,
        truth,
        surface,
        camera,
        image,
    }
}

#[test]
fn a_rough_sketch_is_refined_to_the_body_outline_in_the_image() {
    let View {
        surface,
        camera,
        image,
        ..
    } = view();
    // A user's sketch: a point every 15 px or so along the true outline,
    // each pushed along the outline's normal by a wobble of ±5 px, drawn
    // the other way round (counter-clockwise on screen).
    let truth_outline = model_outline_start(&camera, &surface).expect("in view");
    let n = truth_outline.len();
    let sketch: Vec<Point2<f64>> = (0..n)
        .step_by(15)
        .rev()
        .map(|k| {
            let (before, after) = (truth_outline[(k + n - 4) % n], truth_outline[(k + 4) % n]);
            let along = after - before;
            let outwards = Vector2::new(along.y, -along.x)
                .try_normalize(f64::MIN_POSITIVE)
                .unwrap_or_default();
            let wobble = 5.0 * (k as f64 * 0.05).sin() + 1.5 * (k as f64 * 0.7).cos();
            truth_outline[k] + outwards * wobble
        })
        .collect();
    let config = OutlineRefinement::default();
    let start = Snake::through(&sketch, &config.snake).expect("start");
    let before = outline_errors(&start, &surface, &camera);
    let outline = refine_outline(&sketch, &image, &config).expect("refined");
    let after = outline_errors(&outline.snake, &surface, &camera);
    eprintln!(
        "sketch: {before:?} → refined: {after:?} ({} of {} samples on edges, {} iterations at the \
         finest level)",
        outline.report.observed, outline.report.samples, outline.report.iterations,
    );
    assert!(before.median_px > 2.0, "the sketch is rough");
    assert!(after.median_px < 0.5, "{after:?}");
    assert!(after.within_1px > 0.8, "{after:?}");
}

#[test]
fn the_models_projected_outline_is_refined_to_the_body_outline_in_the_image() {
    let View {
        model,
        truth,
        surface,
        camera,
        image,
    } = view();
    // The model as tracking has it: 3° off in every angle, the standard
    // body's widths.
    let start = tracked_start(&model, &truth, 3.0);
    let projected = model_outline_start(
        &camera,
        &BodySurface::new(&model, &start.shape, &start.pose).unwrap_or_else(|e| panic!("{e}")),
    )
    .expect("in view");
    let config = OutlineRefinement::default();
    let before = outline_errors(
        &Snake::through(&projected, &config.snake).expect("start"),
        &surface,
        &camera,
    );
    let outline = refine_outline(&projected, &image, &config).expect("refined");
    let after = outline_errors(&outline.snake, &surface, &camera);
    eprintln!("model start: {before:?} → refined: {after:?}");
    assert!(after.median_px < 0.5 * before.median_px, "{after:?}");
    assert!(after.within_1px > 0.85, "{after:?}");
}
