//! 3-D tracking: linking the points of successive frames into trajectories
//! (section 2.4 of the paper, after Malik, Dracos and Papantoniou 1992).
//!
//! The paper's rule over three frames, with `Δt` the frame interval:
//!
//! - A point of frame `i` that starts a trajectory looks for its successor in
//!   a **search volume**, a sphere of radius `v_max · Δt` around it.
//! - Each candidate `c` is **extrapolated** to frame `i + 2` (`2c − xᵢ`) and
//!   looked for there in a **reduced volume** of radius `a_max · Δt²`; the
//!   candidate whose continuation needs the **smallest acceleration** (the
//!   distance from the extrapolation to the nearest point) is preferred.
//! - A trajectory with two or more points predicts its next point by constant
//!   velocity, `x̂ᵢ₊₁ = 2xᵢ − xᵢ₋₁`, and looks in the reduced volume around the
//!   prediction; each candidate costs its deviation from the prediction plus,
//!   as above, the deviation of its own continuation one frame further.
//!
//! All proposals of a frame are decided together, smallest deviation first,
//! each point used once. A point left over starts a new trajectory (a birth).
//!
//! **Gaps** (the paper's future work): a trajectory that finds no successor is
//! not ended at once. For up to [`TrackConfig::max_gap_frames`] frames it keeps
//! predicting by constant velocity, `x̂ = xᵢ + k (xᵢ − xᵢ₋₁)` after `k` frames,
//! in a reduced volume that grows as `a_max (k Δt)²`, so a marker hidden for a
//! few frames continues the same trajectory when it reappears. Trajectories
//! whose gap grows longer end (a death).

use nalgebra::{Point3, Vector3};
use thiserror::Error;

/// Settings of the tracker. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackConfig {
    /// Time between frames, seconds (PAL: 0.04).
    pub frame_interval_s: f64,
    /// Largest speed of a point, m/s: sets the search volume.
    pub max_velocity_m_per_s: f64,
    /// Largest acceleration of a point, m/s²: sets the reduced volume.
    pub max_acceleration_m_per_s2: f64,
    /// Longest run of frames a trajectory may miss and still continue.
    pub max_gap_frames: usize,
}

impl Default for TrackConfig {
    fn default() -> Self {
        Self {
            frame_interval_s: 0.04,
            max_velocity_m_per_s: 6.0,
            max_acceleration_m_per_s2: 40.0,
            max_gap_frames: 5,
        }
    }
}

/// One trajectory: a point per frame from `start_frame`, `None` where it was
/// not seen (a bridged gap).
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Frame of the first point.
    pub start_frame: usize,
    /// Per frame from `start_frame`, the index of the point in that frame.
    pub point_indices: Vec<Option<usize>>,
    /// Per frame from `start_frame`, the position, world frame, metres.
    pub points: Vec<Option<Point3<f64>>>,
}

impl Trajectory {
    /// Frames with a point.
    #[must_use]
    pub fn len_seen(&self) -> usize {
        self.points.iter().flatten().count()
    }

    /// The last frame with a point.
    #[must_use]
    pub fn end_frame(&self) -> usize {
        self.start_frame + self.points.len() - 1
    }
}

/// The outcome of [`track`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tracks {
    /// Every trajectory, in order of birth.
    pub trajectories: Vec<Trajectory>,
    /// Gaps bridged (a trajectory continued after missing frames).
    pub gaps_bridged: usize,
}

/// Why tracking could not run.
#[derive(Debug, Error, PartialEq)]
pub enum TrackError {
    /// A setting is not a positive finite number.
    #[error("track config: {field} = {value} is not a positive finite number")]
    BadConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A point is not finite.
    #[error("frame {frame}, point {index}: not a finite position")]
    BadPoint {
        /// The frame.
        frame: usize,
        /// The point.
        index: usize,
    },
}

/// A trajectory being built.
struct Active {
    trajectory: usize,
    last: Point3<f64>,
    velocity_per_frame: Option<Vector3<f64>>,
    frames_missed: usize,
}

/// Links the points of `frames` (one list per frame) into trajectories (see
/// the module documentation).
pub fn track(frames: &[Vec<Point3<f64>>], config: &TrackConfig) -> Result<Tracks, TrackError> {
    validate(frames, config)?;
    let dt = config.frame_interval_s;
    let search_radius = config.max_velocity_m_per_s * dt;
    let reduced_radius = config.max_acceleration_m_per_s2 * dt * dt;
    let mut tracks = Tracks::default();
    let mut active: Vec<Active> = Vec::new();
    for (frame, points) in frames.iter().enumerate() {
        let mut proposals = propose(frames, frame, &active, search_radius, reduced_radius);
        proposals.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut point_taken = vec![false; points.len()];
        let mut active_linked = vec![false; active.len()];
        for (_, a, p) in proposals {
            if point_taken[p] || active_linked[a] {
                continue;
            }
            point_taken[p] = true;
            active_linked[a] = true;
            let state = &mut active[a];
            let steps = (state.frames_missed + 1) as f64;
            let trajectory = &mut tracks.trajectories[state.trajectory];
            for _ in 0..state.frames_missed {
                trajectory.points.push(None);
                trajectory.point_indices.push(None);
            }
            if state.frames_missed > 0 {
                tracks.gaps_bridged += 1;
            }
            trajectory.points.push(Some(points[p]));
            trajectory.point_indices.push(Some(p));
            state.velocity_per_frame = Some((points[p] - state.last) / steps);
            state.last = points[p];
            state.frames_missed = 0;
        }
        for (a, state) in active.iter_mut().enumerate() {
            if !active_linked[a] {
                state.frames_missed += 1;
            }
        }
        // A trajectory of one point with no successor is noise, not a gap:
        // only trajectories with a velocity wait.
        active.retain(|state| {
            state.frames_missed == 0
                || (state.velocity_per_frame.is_some()
                    && state.frames_missed <= config.max_gap_frames)
        });
        for (p, point) in points.iter().enumerate() {
            if point_taken[p] {
                continue;
            }
            tracks.trajectories.push(Trajectory {
                start_frame: frame,
                point_indices: vec![Some(p)],
                points: vec![Some(*point)],
            });
            active.push(Active {
                trajectory: tracks.trajectories.len() - 1,
                last: *point,
                velocity_per_frame: None,
                frames_missed: 0,
            });
        }
    }
    Ok(tracks)
}

fn validate(frames: &[Vec<Point3<f64>>], config: &TrackConfig) -> Result<(), TrackError> {
    for (field, value) in [
        ("frame_interval_s", config.frame_interval_s),
        ("max_velocity_m_per_s", config.max_velocity_m_per_s),
        (
            "max_acceleration_m_per_s2",
            config.max_acceleration_m_per_s2,
        ),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(TrackError::BadConfig { field, value });
        }
    }
    for (frame, points) in frames.iter().enumerate() {
        if let Some(index) = points
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(TrackError::BadPoint { frame, index });
        }
    }
    Ok(())
}

/// Every (deviation, active trajectory, point) link proposed for `frame`. A
/// trajectory with a velocity looks in the reduced volume around its
/// prediction; a new one in the search volume around its point. Either way
/// the candidate's continuation into the next frame adds its deviation, so
/// the smallest acceleration over three frames wins.
fn propose(
    frames: &[Vec<Point3<f64>>],
    frame: usize,
    active: &[Active],
    search_radius: f64,
    reduced_radius: f64,
) -> Vec<(f64, usize, usize)> {
    let mut proposals = Vec::new();
    for (a, state) in active.iter().enumerate() {
        let steps = (state.frames_missed + 1) as f64;
        let (centre, radius, weight) = match state.velocity_per_frame {
            Some(velocity) => (
                state.last + velocity * steps,
                reduced_radius * steps * steps,
                1.0 / (steps * steps),
            ),
            None => (state.last, search_radius * steps, 0.0),
        };
        for (p, point) in frames[frame].iter().enumerate() {
            let deviation = (point - centre).norm();
            if deviation > radius {
                continue;
            }
            let onward = next_deviation(
                frames.get(frame + 1),
                point,
                &velocity_from(state, point, steps),
                reduced_radius,
            );
            proposals.push((weight * deviation + onward, a, p));
        }
    }
    proposals
}

/// The velocity per frame a trajectory would have if `point` followed.
fn velocity_from(state: &Active, point: &Point3<f64>, steps: f64) -> Vector3<f64> {
    (point - state.last) / steps
}

/// How far the nearest point of `next` lies from `point + velocity` (within the
/// reduced volume), or a penalty when none does — a weak proposal, taken only
/// when nothing better claims the point.
fn next_deviation(
    next: Option<&Vec<Point3<f64>>>,
    point: &Point3<f64>,
    velocity: &Vector3<f64>,
    reduced_radius: f64,
) -> f64 {
    let predicted = point + velocity;
    next.and_then(|next| {
        next.iter()
            .map(|q| (q - predicted).norm())
            .filter(|d| *d <= reduced_radius)
            .min_by(f64::total_cmp)
    })
    .unwrap_or(reduced_radius * UNCONFIRMED_PENALTY)
}

/// Deviation given to a new trajectory's candidate that finds no continuation
/// in the next frame, in units of the reduced volume's radius (ranks it after
/// every confirmed candidate).
const UNCONFIRMED_PENALTY: f64 = 2.0;

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use rand::{Rng as _, SeedableRng as _};
    use rand_distr::Distribution as _;

    use super::*;
    use crate::synth::{SynthConfig, SyntheticScene};

    /// 40 markers on the walking stand-in (each of its 14 points carries up to
    /// three markers at fixed offsets), 1 mm noise, and occlusions: each marker
    /// is hidden for runs of 1–5 frames now and then. Returns the frames and,
    /// per frame, the marker id of each point.
    fn walking_markers(frame_count: usize, seed: u64) -> (Vec<Vec<Point3<f64>>>, Vec<Vec<usize>>) {
        let scene = SyntheticScene::new(SynthConfig::default());
        let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
        let noise = rand_distr::Normal::new(0.0, 0.001).expect("valid");
        let offsets: Vec<Vector3<f64>> = (0..40)
            .map(|m| {
                if m < 14 {
                    Vector3::zeros()
                } else {
                    Vector3::new(
                        rng.random_range(-0.07..0.07),
                        rng.random_range(-0.07..0.07),
                        rng.random_range(-0.07..0.07),
                    )
                }
            })
            .collect();
        let mut hidden_until = vec![0_usize; 40];
        let mut frames = Vec::new();
        let mut ids = Vec::new();
        for frame in 0..frame_count {
            let body = scene.targets_at(scene.frame_time_s(frame as u64));
            let mut points = Vec::new();
            let mut frame_ids = Vec::new();
            for (m, offset) in offsets.iter().enumerate() {
                if frame >= 2 && hidden_until[m] <= frame && rng.random::<f64>() < 0.01 {
                    hidden_until[m] = frame + rng.random_range(1..=5);
                }
                if hidden_until[m] > frame {
                    continue;
                }
                let p = body[m % 14] + offset;
                points.push(Point3::new(
                    p.x + noise.sample(&mut rng),
                    p.y + noise.sample(&mut rng),
                    p.z + noise.sample(&mut rng),
                ));
                frame_ids.push(m);
            }
            // Shuffle so that index order carries no identity.
            let mut order: Vec<usize> = (0..points.len()).collect();
            for i in (1..order.len()).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            frames.push(order.iter().map(|&i| points[i]).collect());
            ids.push(order.iter().map(|&i| frame_ids[i]).collect());
        }
        (frames, ids)
    }

    /// Over several scenes: (links made, links correct, gaps bridged
    /// correctly, true gaps).
    fn score(seeds: std::ops::Range<u64>) -> (u32, u32, u32, u32) {
        let (mut links, mut correct, mut bridged, mut true_gaps) = (0, 0, 0, 0);
        for seed in seeds {
            let (frames, ids) = walking_markers(300, seed);
            let tracks = track(&frames, &TrackConfig::default()).expect("runs");
            for trajectory in &tracks.trajectories {
                let seen: Vec<(usize, usize)> = trajectory
                    .point_indices
                    .iter()
                    .enumerate()
                    .filter_map(|(k, p)| p.map(|p| (trajectory.start_frame + k, p)))
                    .collect();
                for pair in seen.windows(2) {
                    let ((f0, p0), (f1, p1)) = (pair[0], pair[1]);
                    links += 1;
                    if ids[f0][p0] == ids[f1][p1] {
                        correct += 1;
                        bridged += u32::from(f1 > f0 + 1);
                    }
                }
            }
            // Every true gap (≤ 5 frames by construction) is a place where a
            // marker reappears.
            for marker in 0..40 {
                let seen: Vec<usize> = (0..frames.len())
                    .filter(|&f| ids[f].contains(&marker))
                    .collect();
                true_gaps += seen.windows(2).filter(|w| w[1] > w[0] + 1).count() as u32;
            }
        }
        (links, correct, bridged, true_gaps)
    }

    #[test]
    fn links_of_a_walking_body_with_occlusions_are_right_and_gaps_bridged() {
        let (links, correct, bridged, true_gaps) = score(0..4);
        println!(
            "tracking: {correct} of {links} links correct, {bridged} of {true_gaps} gaps bridged"
        );
        assert!(
            f64::from(correct) / f64::from(links) >= 0.99,
            "{correct} of {links} links correct"
        );
        assert!(
            true_gaps > 200,
            "the scenes must hide markers ({true_gaps} gaps)"
        );
        assert!(
            f64::from(bridged) / f64::from(true_gaps) >= 0.95,
            "{bridged} of {true_gaps} gaps bridged"
        );
    }

    #[test]
    fn a_straight_mover_is_one_trajectory() {
        let frames: Vec<Vec<Point3<f64>>> = (0..20)
            .map(|f| vec![Point3::new(0.05 * f64::from(f), 0.0, 1.0)])
            .collect();
        let tracks = track(&frames, &TrackConfig::default()).expect("runs");
        assert_eq!(tracks.trajectories.len(), 1);
        assert_eq!(tracks.trajectories[0].len_seen(), 20);
        assert_eq!(tracks.trajectories[0].end_frame(), 19);
    }

    #[test]
    fn bad_input_is_refused() {
        let bad = TrackConfig {
            max_velocity_m_per_s: f64::NAN,
            ..TrackConfig::default()
        };
        assert!(matches!(
            track(&[], &bad),
            Err(TrackError::BadConfig { .. })
        ));
        let frames = vec![vec![Point3::new(0.0, f64::INFINITY, 0.0)]];
        assert_eq!(
            track(&frames, &TrackConfig::default()),
            Err(TrackError::BadPoint { frame: 0, index: 0 })
        );
        assert!(
            track(&[], &TrackConfig::default())
                .expect("empty is fine")
                .trajectories
                .is_empty()
        );
    }
}
