//! Marker placement refined on the motion: where on its bone each marker sits,
//! estimated from every frame of the trial, with the placement it came with
//! (the static trial's, or the set's) as the prior.
//!
//! A static trial places each marker once, in one posture. Skin and the
//! shoulder girdle do not hold still between that posture and the motion:
//! the acromia of a subject who stood with the arms raised sit centimetres
//! higher on the trunk than while they run with the arms down, and a marker
//! knocked or re-stuck between trials sits elsewhere. The motion itself says
//! where the marker is on its bone, in every frame.
//!
//! ## The estimate
//!
//! With the poses held, marker `m` on bone `j` is seen at `x_f` in frames
//! `f = 1…n`; in the bone's frame that is `u_f = R_jᵀ (x_f − p_j)`. With
//! observations of σ `s` and the prior placement `u₀` of σ `s₀`, the
//! placement of least cost is the weighted mean
//!
//! `u = (Σ_f u_f / s² + u₀ / s₀²) / (n / s² + 1 / s₀²)`,
//!
//! in closed form, per marker. The poses are then fitted again. Both steps
//! lower the same cost; one round takes out the displacement between trials,
//! which is what the static trial leaves.
//!
//! ## What it cannot do
//!
//! Turning a bone and all its markers' placements together changes no
//! marker, so placements estimated with the poses held keep the bones'
//! orientations of the first fit: a bone whose markers were all placed wrong
//! in the same way stays turned. Refining corrects markers that disagree
//! with the others on their bone, not a wrong anatomical frame — that comes
//! from the static trial's landmarks.

use nalgebra::{Point3, Vector3};

use super::markers::MarkerSet;
use crate::body::BodyModel;
use crate::fit::ObservationType;
use crate::fit::markers::ReferencePose;

/// Settings of [`refine`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacementConfig {
    /// σ of a marker's observed position, metres (the fit's).
    pub sigma_m: f64,
    /// σ of the placement a marker came with, metres: how far skin markers
    /// move between a static trial and the motion.
    pub prior_sigma_m: f64,
    /// Fewest frames that see a marker for its placement to be refined.
    pub min_frames: usize,
}

impl Default for PlacementConfig {
    fn default() -> Self {
        Self {
            sigma_m: 0.01,
            prior_sigma_m: 0.02,
            min_frames: 10,
        }
    }
}

/// The placements refined.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    /// The set with the refined placements.
    pub set: MarkerSet,
    /// Per marker, how far its placement moved, metres (`None` when too few
    /// frames saw it).
    pub moved_m: Vec<Option<f64>>,
}

impl Placement {
    /// The markers that moved farther than `threshold_m`, farthest first,
    /// with the distance in metres.
    #[must_use]
    pub fn moved_beyond(&self, threshold_m: f64) -> Vec<(usize, f64)> {
        let mut moved: Vec<(usize, f64)> = self
            .moved_m
            .iter()
            .enumerate()
            .filter_map(|(m, d)| d.filter(|&d| d > threshold_m).map(|d| (m, d)))
            .collect();
        moved.sort_by(|a, b| b.1.total_cmp(&a.1));
        moved
    }
}

/// A trial's markers and the motion fitted to them, which placements are
/// refined on.
#[derive(Clone, Copy, Debug)]
pub struct FittedMotion<'a> {
    /// The body model.
    pub model: &'a BodyModel,
    /// The body's shape.
    pub shape: &'a [f64],
    /// One pose per frame.
    pub poses: &'a [Vec<f64>],
    /// Per frame, per marker, its observed world position, metres.
    pub frames: &'a [Vec<Option<Point3<f64>>>],
    /// Frames not fitted, left out.
    pub skipped: &'a [usize],
}

/// The placements of `set`'s markers refined on `motion`: see the module
/// documentation.
#[must_use]
pub fn refine(set: &MarkerSet, motion: &FittedMotion<'_>, config: &PlacementConfig) -> Placement {
    let sums = sums_on_bones(set, motion);
    let observation_weight = 1.0 / config.sigma_m.powi(2);
    let prior_weight = 1.0 / config.prior_sigma_m.powi(2);
    let mut refined = set.clone();
    let moved_m = refined
        .markers
        .iter_mut()
        .zip(&sums)
        .map(|(marker, &(sum, seen))| {
            if seen < config.min_frames.max(1) {
                return None;
            }
            let placed = (sum * observation_weight + marker.local_m.coords * prior_weight)
                / (seen as f64 * observation_weight + prior_weight);
            let moved = (placed - marker.local_m.coords).norm();
            marker.local_m = Point3::from(placed);
            Some(moved)
        })
        .collect();
    Placement {
        set: refined,
        moved_m,
    }
}

/// Per marker of `set`, the sum of its positions in its bone's frame,
/// `R_jᵀ (x − p_j)`, over the frames of `motion` that see it (finite) and
/// are not skipped, and how many those are.
pub(crate) fn sums_on_bones(
    set: &MarkerSet,
    motion: &FittedMotion<'_>,
) -> Vec<(Vector3<f64>, usize)> {
    let FittedMotion {
        model,
        shape,
        poses,
        frames,
        skipped,
    } = *motion;
    let mut sums = vec![(Vector3::zeros(), 0_usize); set.markers.len()];
    for (f, (pose, positions)) in poses.iter().zip(frames).enumerate() {
        if skipped.contains(&f) {
            continue;
        }
        // A frame of another length than the model's says nothing of it.
        let Ok(posed) = model.forward(shape, pose) else {
            continue;
        };
        for ((marker, seen), sum) in set.markers.iter().zip(positions).zip(&mut sums) {
            let Some(x) = seen else { continue };
            let Some(bone) = posed.world_from_joint.get(marker.joint) else {
                continue;
            };
            let local = bone.inverse_transform_point(x).coords;
            if local.iter().all(|v| v.is_finite()) {
                sum.0 += local;
                sum.1 += 1;
            }
        }
    }
    sums
}

impl MarkerSet {
    /// Shape, motion and the markers' offsets on their bones together, for
    /// markers whose placement is only roughly known — the way OpenSim's
    /// marker placement and Vicon's subject calibration treat them, from a
    /// static trial in a known pose.
    ///
    /// Markers alone cannot tell a bone's frame from its markers' placement:
    /// turning a bone's offsets and its angles in every frame by the same
    /// rotation changes no marker. The static trial (`static_frame`, the
    /// subject standing in `reference_pose` — the model's rest pose, arms
    /// down, is the usual choice) fixes that: it joins the sequence as one
    /// more frame whose angles are held at the reference ([`super::markers::ReferencePose`];
    /// its root is free). The cost is then lowered in turn over shape and
    /// poses ([`super::sequence::fit_sequence`]) and over the offsets — each
    /// marker's in closed form, the mean over the frames that see it of its
    /// position in its bone's frame, `R_jᵀ (x − p_j)` — until no offset
    /// moves by more than 0.1 mm (at most `rounds` rounds). Both halves lower
    /// the same cost, so the rounds converge.
    ///
    /// # Errors
    /// A reference pose of the wrong size, or as
    /// [`super::sequence::fit_sequence`].
    #[allow(
        clippy::too_many_arguments,
        reason = "the trial, the motion and the fit's settings"
    )]
    pub fn fit_sequence_with_offsets(
        &self,
        model: &BodyModel,
        static_frame: &[Option<Point3<f64>>],
        reference_pose: &[f64],
        frames: &[Vec<Option<Point3<f64>>>],
        sigma_m: f64,
        config: &super::FitConfig,
        rounds: usize,
    ) -> Result<(Self, super::sequence::SequenceSolution), super::FitError> {
        super::check_length("reference pose", reference_pose.len(), model.dofs.len())?;
        let held = vec![1e-3; model.dofs.len()];
        let reference = ReferencePose {
            pose: reference_pose,
            sigmas_rad: &held,
        };
        let all: Vec<Vec<Option<Point3<f64>>>> = std::iter::once(static_frame.to_vec())
            .chain(frames.iter().cloned())
            .collect();
        let mut set = self.clone();
        let mut shape = model.standard_shape.clone();
        let mut poses: Vec<Vec<f64>> = all
            .iter()
            .map(|positions| set.initial_state(model, positions).pose)
            .collect();
        for (k, dof) in model.dofs.iter().enumerate() {
            if !dof.places_the_body() {
                poses[0][k] = reference_pose[k];
            }
        }
        let mut solution = None;
        for _ in 0..rounds.max(1) {
            let observations = set.per_frame_observations(&all, sigma_m);
            let per_frame: Vec<Vec<&dyn ObservationType>> = observations
                .iter()
                .enumerate()
                .map(|(f, o)| {
                    let mut types: Vec<&dyn ObservationType> = vec![o];
                    if f == 0 {
                        types.push(&reference);
                    }
                    types
                })
                .collect();
            let fitted = super::sequence::fit_sequence(model, &shape, &poses, &per_frame, config)?;
            shape.clone_from(&fitted.shape);
            poses.clone_from(&fitted.poses);
            let motion = FittedMotion {
                model,
                shape: &shape,
                poses: &poses,
                frames: &all,
                skipped: &[],
            };
            let sums = sums_on_bones(&set, &motion);
            let mut largest_move: f64 = 0.0;
            for (marker, &(sum, seen)) in set.markers.iter_mut().zip(&sums) {
                if seen > 0 {
                    // Over-relaxed: the rounds creep along the valley where a
                    // bone's length and its markers' offsets trade off.
                    let offset = Point3::from(sum / seen as f64);
                    let step = (offset - marker.local_m) * OFFSET_OVER_RELAXATION;
                    largest_move = largest_move.max(step.norm());
                    marker.local_m += step;
                }
            }
            solution = Some(fitted);
            if largest_move < 1e-4 {
                break;
            }
        }
        let mut solution = solution.ok_or(super::FitError::NoObservations)?;
        // The motion frames only.
        solution.poses.remove(0);
        Ok((set, solution))
    }
}

/// Over-relaxation of the offsets' closed-form update in
/// [`MarkerSet::fit_sequence_with_offsets`].
const OFFSET_OVER_RELAXATION: f64 = 1.8;

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::fit::FitConfig;
    use crate::fit::markers::Tracked;

    /// A walk-like motion of the standard body: the legs and arms swinging.
    fn motion(model: &BodyModel, frames: usize) -> Vec<Vec<f64>> {
        (0..frames)
            .map(|f| {
                let phase = f as f64 * 0.2;
                let mut pose = model.rest_pose();
                for (k, dof) in model.dofs.iter().enumerate() {
                    let swing = match dof.name.as_str() {
                        "LeftUpLeg.flex" => -0.4 * phase.sin(),
                        "RightUpLeg.flex" => 0.4 * phase.sin(),
                        "LeftLeg.flex" | "RightLeg.flex" => 0.5 + 0.4 * phase.cos(),
                        "LeftArm.flex" => 0.3 * phase.sin(),
                        "RightArm.flex" => -0.3 * phase.sin(),
                        "Hips.y" => -0.02 * f as f64,
                        _ => 0.0,
                    };
                    pose[k] += swing;
                }
                pose
            })
            .collect()
    }

    #[test]
    fn a_marker_moved_between_trials_is_found_on_its_bone() {
        let model = BodyModel::standard();
        let shape = model.standard_shape.clone();
        let truth = MarkerSet::standard(&model);
        // The set believes two markers sit 40 and 25 mm from where they are.
        let mut believed = truth.clone();
        believed.markers[3].local_m += Vector3::new(0.0, 0.03, -0.0265);
        believed.markers[9].local_m += Vector3::new(0.025, 0.0, 0.0);
        let poses = motion(&model, 60);
        let frames: Vec<Vec<Option<Point3<f64>>>> = poses
            .iter()
            .map(|pose| {
                let state = crate::fit::BodyState {
                    shape: shape.clone(),
                    pose: pose.clone(),
                };
                truth.seen_exactly(&model, &state).unwrap()
            })
            .collect();
        let config = FitConfig {
            fit_shape: false,
            ..FitConfig::default()
        };
        let first = believed
            .track(&model, &shape, &frames, 0.01, 6, &config, &mut |_, _| {})
            .unwrap_or_else(|e| panic!("{e}"));
        let before = believed
            .rms_m(&model, &shape, &first.poses, &frames)
            .unwrap();
        let motion = FittedMotion {
            model: &model,
            shape: &shape,
            poses: &first.poses,
            frames: &frames,
            skipped: &first.skipped,
        };
        let placement = refine(&believed, &motion, &PlacementConfig::default());
        // The two displaced markers move most, by about their displacement.
        let moved = placement.moved_beyond(0.01);
        let names: Vec<usize> = moved.iter().map(|&(m, _)| m).collect();
        assert!(names.starts_with(&[3]) && names.contains(&9), "{moved:?}");
        assert!((moved[0].1 - 0.04).abs() < 0.012, "{moved:?}");
        let Tracked { poses, .. } = placement
            .set
            .track(&model, &shape, &frames, 0.01, 6, &config, &mut |_, _| {})
            .unwrap_or_else(|e| panic!("{e}"));
        let after = placement
            .set
            .rms_m(&model, &shape, &poses, &frames)
            .unwrap();
        assert!(after < before * 0.5, "{before} → {after}");
        assert!(after < 0.004, "{after}");
    }

    #[test]
    fn markers_seen_too_rarely_keep_their_placement_and_bad_frames_are_skipped() {
        let model = BodyModel::standard();
        let shape = model.standard_shape.clone();
        let set = MarkerSet::standard(&model);
        let poses = motion(&model, 5);
        let mut frames: Vec<Vec<Option<Point3<f64>>>> = vec![vec![None; set.markers.len()]; 5];
        frames[0][0] = Some(Point3::new(f64::NAN, 0.0, 0.0));
        let short_pose = vec![vec![0.0; 2]];
        let motion = FittedMotion {
            model: &model,
            shape: &shape,
            poses: &short_pose,
            frames: &frames,
            skipped: &[],
        };
        let placement = refine(&set, &motion, &PlacementConfig::default());
        assert!(placement.moved_m.iter().all(Option::is_none));
        assert_eq!(placement.set, set);
        let motion = FittedMotion {
            poses: &poses,
            skipped: &[0],
            ..motion
        };
        let placement = refine(
            &set,
            &motion,
            &PlacementConfig {
                min_frames: 0,
                ..PlacementConfig::default()
            },
        );
        assert!(placement.moved_m.iter().all(Option::is_none));
    }
}
