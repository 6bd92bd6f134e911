//! Exported motion against the synthetic walker's truth, read from the BVH
//! file alone (what a user's animation package would get).

use anyhow::Context as _;
use solver::bvh::Motion;
use solver::synth::walker::Walker;
use solver::workflow::{SyntheticMotion, WorkflowConfig, walk_truth};

/// The workflow's fitted motion as its BVH export, read back.
///
/// # Errors
/// When the export does not parse.
pub fn fitted_bvh(motion: &SyntheticMotion) -> anyhow::Result<Motion> {
    let bvh = solver::export::to_bvh(
        &solver::body::BodyModel::standard(),
        &motion.fitted.shape,
        &motion.fitted.poses,
        motion.frame_time_s,
    )?;
    Ok(Motion::parse(&bvh, 1.0)?)
}

/// How far a BVH's joint rotations are from the walker's.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhAngleErrors {
    /// RMS over joints and frames of the angle of the rotation taking the
    /// file's local rotation to the truth's, degrees.
    pub rms_deg: f64,
    /// The largest such angle, degrees.
    pub max_deg: f64,
    /// The joint it belongs to.
    pub worst_joint: String,
    /// Joint rotations compared (joints × frames).
    pub compared: usize,
}

/// Compares every rotating joint of `found` (a BVH of the standard model,
/// its frames the first sets of the workflow's walk) with the walker's true
/// motion exported the same way. Joints are matched by name; the walker
/// holds what its markers cannot see at rest (hands, feet, neck, head,
/// forearm twists), so a fit that holds them there too compares them
/// fairly.
///
/// # Errors
/// When the scene has no walker or the truth's BVH does not parse.
pub fn bvh_against_walker(found: &Motion) -> anyhow::Result<BvhAngleErrors> {
    let config = WorkflowConfig::default();
    let poses =
        walk_truth(&config, found.frames.len()).context("the workflow's scene has no walker")?;
    let walker = Walker::new();
    let text = solver::export::to_bvh(
        walker.model(),
        walker.shape(),
        &poses,
        1.0 / config.scene.frame_rate_hz,
    )?;
    let truth = Motion::parse(&text, 1.0)?;
    let pairs: Vec<(usize, usize)> = found
        .joints
        .iter()
        .enumerate()
        .filter(|(_, joint)| !joint.channels.is_empty())
        .filter_map(|(k, joint)| {
            let t = truth.joints.iter().position(|j| j.name == joint.name)?;
            Some((k, t))
        })
        .collect();
    anyhow::ensure!(!pairs.is_empty(), "no joint of the BVH is the walker's");
    let (mut squared, mut max_deg, mut worst_joint, mut compared) =
        (0.0, 0.0_f64, String::new(), 0_usize);
    for (values, true_values) in found.frames.iter().zip(&truth.frames) {
        let (ours, theirs) = (
            found.local_rotations_for(values),
            truth.local_rotations_for(true_values),
        );
        for &(k, t) in &pairs {
            let angle = (ours[k].inverse() * theirs[t]).angle().to_degrees();
            squared += angle * angle;
            compared += 1;
            if angle > max_deg {
                max_deg = angle;
                worst_joint.clone_from(&found.joints[k].name);
            }
        }
    }
    Ok(BvhAngleErrors {
        rms_deg: (squared / compared.max(1) as f64).sqrt(),
        max_deg,
        worst_joint,
        compared,
    })
}
