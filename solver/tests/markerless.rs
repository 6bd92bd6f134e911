//! Issue 8's acceptance on synthetic truth: the textured ellipsoid body in
//! the paper's rig (three cameras, 768 × 576), observed by stereo (all three
//! pairs) and silhouettes (three cameras) with no markers, fitted with and
//! without the silhouettes; and the three types together with markers.
#![allow(
    clippy::expect_used,
    reason = "test code: a failed set-up should stop the test"
)]

use solver::body::BodyModel;
use solver::fit::markers::{MarkerObservations, MarkerSet};
use solver::fit::{BodyState, FitConfig, determined_angle_rms};
use solver::markerless::{
    FrameObservations, MarkerlessConfig, MarkerlessRig, ObservationSwitches, fit_frame,
};
use solver::synth::surface::{BodySurface, SurfaceRendering, reaching_pose, tracked_start};
use solver::synth::{SynthConfig, SyntheticScene};

/// The truth: the reaching pose (the left forearm bent towards the
/// cameras, slanting away from them along their view) on a body whose
/// widths differ from the standard's.
fn truth(model: &BodyModel) -> BodyState {
    let mut state = BodyState {
        shape: model.standard_shape.clone(),
        pose: reaching_pose(model),
    };
    for (name, factor) in [
        ("LeftForeArm.half_width", 1.2),
        ("RightForeArm.half_width", 1.15),
        ("LeftArm.half_width", 0.9),
        ("LeftUpLeg.half_width", 1.1),
        ("Spine.half_width", 0.92),
    ] {
        let q = model
            .shape_names
            .iter()
            .position(|n| n == name)
            .expect(name);
        state.shape[q] *= factor;
    }
    state
}

/// The truth rendered and observed, with a start `degrees` off.
struct Scene {
    model: BodyModel,
    truth: BodyState,
    start: BodyState,
    rig: MarkerlessRig,
    config: MarkerlessConfig,
    observations: FrameObservations,
}

impl Scene {
    fn observed(degrees: f64) -> Self {
        let model = BodyModel::standard();
        let truth = truth(&model);
        let scene = SyntheticScene::new(SynthConfig::default());
        let cameras = scene.cameras();
        let (images, plates) = BodySurface::new(&model, &truth.shape, &truth.pose)
            .unwrap_or_else(|e| panic!("{e}"))
            .render_with_plates(cameras, &SurfaceRendering::default());
        let rig = MarkerlessRig::new(cameras).expect("rig");
        let config = MarkerlessConfig::default();
        let start = tracked_start(&model, &truth, degrees);
        let joints = model
            .joint_positions(&start.shape, &start.pose)
            .unwrap_or_else(|e| panic!("{e}"));
        let observations = rig
            .observe(&images, &plates, &joints, &config)
            .expect("observed");
        Self {
            model,
            truth,
            start,
            rig,
            config,
            observations,
        }
    }
}

#[test]
fn silhouettes_halve_the_width_error_of_a_slanting_limb_and_recover_the_angles() {
    let Scene {
        model,
        truth,
        start,
        rig,
        config,
        observations,
    } = Scene::observed(3.0);
    println!(
        "pairs {:?}: {} attractors; {} silhouette rays (σ {:.2} mm)",
        rig.pairs(),
        observations.attractors.len(),
        observations.rays.len(),
        1e3 * observations.silhouette_sigma_m,
    );
    let fit = |stereo, silhouettes| {
        fit_frame(
            &model,
            &start,
            &observations,
            ObservationSwitches {
                stereo,
                silhouettes,
            },
            &[],
            &config,
            &FitConfig::default(),
        )
        .expect("fitted")
    };
    let (stereo, both) = (fit(true, false), fit(true, true));
    let forearm = model.joint_index("LeftForeArm").expect("forearm");
    let width = model.joints[forearm].width;
    let width_error =
        |state: &BodyState| (state.shape[width] - truth.shape[width]).abs() / truth.shape[width];
    for (name, solution) in [("stereo", &stereo), ("stereo + silhouettes", &both)] {
        let (rms, count) = determined_angle_rms(&model, &truth.pose, solution);
        println!(
            "{name}: slanting forearm's width off by {:.1} %, joint angles RMS {rms:.2}° over the {count} it determines",
            100.0 * width_error(&solution.state),
        );
    }
    assert!(
        width_error(&both.state) <= 0.5 * width_error(&stereo.state),
        "silhouettes should halve the slanting forearm's width error"
    );
    let (rms, count) = determined_angle_rms(&model, &truth.pose, &both);
    assert!(
        rms < 5.0 && count >= 20,
        "joint angles RMS {rms}° over {count}"
    );
}

const MARKER_SIGMA: f64 = 0.001;

#[test]
fn markers_stereo_and_silhouettes_fit_together_from_a_wider_start() {
    // Twice the start error: the markers (the standard set, 1 mm) bring the
    // body within reach of the image-based observations, which fail alone
    // from here (the head and neck fold into a wrong minimum).
    let Scene {
        model,
        truth,
        start,
        config,
        observations,
        ..
    } = Scene::observed(6.0);
    let set = MarkerSet::standard(&model);
    let positions = set
        .seen_exactly(&model, &truth)
        .unwrap_or_else(|e| panic!("{e}"));
    let markers = MarkerObservations {
        set: &set,
        positions: &positions,
        sigma_m: MARKER_SIGMA,
    };
    let switches = ObservationSwitches {
        stereo: true,
        silhouettes: true,
    };
    let solution = fit_frame(
        &model,
        &start,
        &observations,
        switches,
        &[&markers],
        &config,
        &FitConfig::default(),
    )
    .expect("fitted");
    let (rms, count) = determined_angle_rms(&model, &truth.pose, &solution);
    println!(
        "markers + stereo + silhouettes: joint angles RMS {rms:.2}° over the {count} they determine"
    );
    assert!(
        rms < 3.0 && count >= 20,
        "joint angles RMS {rms}° over {count}"
    );
    let none = ObservationSwitches {
        stereo: false,
        silhouettes: false,
    };
    assert!(
        fit_frame(
            &model,
            &start,
            &observations,
            none,
            &[],
            &config,
            &FitConfig::default()
        )
        .is_err()
    );
}
