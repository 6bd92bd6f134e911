//! Labelling anonymous trajectories with a marker set by the body model —
//! what Vicon's and Qualisys' auto-labelling do — so that our own
//! reconstructions (tracks with no names) fit like a labelled TRC or C3D.
//!
//! 1. The earliest frame that sees nearly all trajectories (four fifths of
//!    the most any frame sees: captures start with the subject standing,
//!    close to the upright start) is fitted with the points
//!    unlabelled: from the standard body standing at the points' centroid,
//!    turned to each of [`HEADINGS`] headings, each point is given to the
//!    nearest marker the body predicts — the body scaled to the points'
//!    height — (one point per marker, nearest pairs
//!    first, none beyond [`LabelConfig::gate_m`]), the body is fitted to those
//!    pairs, and the two alternate ([`LabelConfig::rounds`] times); the
//!    heading whose pairs lie closest wins.
//! 2. One frame cannot tell a body standing still from its mirror image
//!    facing the other way: the [`MIRROR_CANDIDATES`] best pairings are
//!    tracked through the sequence (where knees and elbows bend one way
//!    only) and the one the body follows closest names those trajectories.
//! 3. The named trajectories are fitted through the sequence (shape held)
//!    and each trajectory still unnamed takes the marker it stays nearest to
//!    (median distance over its frames, within the gate) among those whose
//!    named trajectories are not seen at the same time — the pieces of a
//!    track broken by an occlusion share their marker.

use nalgebra::Point3;

use super::markers::{MarkerObservations, MarkerSet};
use super::{BodyState, FitConfig, FitError, fit};
use crate::body::BodyModel;

/// Headings tried for the first fit.
pub const HEADINGS: usize = 8;

/// The first fit's best pairings tracked through the sequence to choose
/// between a body and its mirror image.
pub const MIRROR_CANDIDATES: usize = 3;

/// Settings of [`label`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelConfig {
    /// Farthest a point may be from its marker, metres.
    pub gate_m: f64,
    /// Rounds of pairing and fitting per heading.
    pub rounds: usize,
    /// A-priori σ of a marker coordinate, metres.
    pub sigma_m: f64,
}

impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            gate_m: 0.08,
            rounds: 8,
            sigma_m: 0.01,
        }
    }
}

/// Anonymous trajectories: per trajectory its first frame and its points.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Frame of its first point.
    pub start_frame: usize,
    /// Per frame from `start_frame`, its point or `None` (a gap).
    pub points: Vec<Option<Point3<f64>>>,
}

impl Trajectory {
    /// Its point in `frame`, if it has one.
    #[must_use]
    pub fn at(&self, frame: usize) -> Option<Point3<f64>> {
        frame
            .checked_sub(self.start_frame)
            .and_then(|k| self.points.get(k).copied().flatten())
    }
}

/// What [`label`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Labels {
    /// Per trajectory, the index of its marker in the set, or `None`.
    pub marker_of: Vec<Option<usize>>,
    /// The frame of the first fit.
    pub first_frame: usize,
    /// RMS distance of the first frame's pairs, metres.
    pub first_rms_m: f64,
}

impl Labels {
    /// Per frame (`frames` of them), per marker of the set, its labelled
    /// trajectory's point.
    #[must_use]
    pub fn marker_frames(
        &self,
        trajectories: &[Trajectory],
        markers: usize,
        frames: usize,
    ) -> Vec<Vec<Option<Point3<f64>>>> {
        let mut out = vec![vec![None; markers]; frames];
        for (trajectory, marker) in trajectories.iter().zip(&self.marker_of) {
            let Some(marker) = *marker else { continue };
            for (frame, slots) in out.iter_mut().enumerate() {
                if let Some(point) = trajectory.at(frame) {
                    slots[marker] = Some(point);
                }
            }
        }
        out
    }
}

/// Pairs `points` with `predicted` markers: nearest pairs first, each at
/// most once, none beyond `gate_m`. Per point its marker.
fn pair(points: &[Point3<f64>], predicted: &[Point3<f64>], gate_m: f64) -> Vec<Option<usize>> {
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for (p, point) in points.iter().enumerate() {
        for (m, marker) in predicted.iter().enumerate() {
            let distance = (point - marker).norm();
            if distance <= gate_m {
                candidates.push((distance, p, m));
            }
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut marker_of = vec![None; points.len()];
    let mut taken = vec![false; predicted.len()];
    for (_, p, m) in candidates {
        if marker_of[p].is_none() && !taken[m] {
            marker_of[p] = Some(m);
            taken[m] = true;
        }
    }
    marker_of
}

/// Per point its marker, and the body fitted to those pairs.
type Pairing = (Vec<Option<usize>>, BodyState);

/// Step 1: the body fitted to unlabelled `points`, from each heading; per
/// distinct pairing (per point its marker) the fitted state, best first.
fn fit_unlabelled(
    model: &BodyModel,
    set: &MarkerSet,
    points: &[Point3<f64>],
    config: &LabelConfig,
) -> Result<Vec<Pairing>, FitError> {
    let fit_config = FitConfig::default();
    // 1. The first frame, unlabelled, from each heading.
    // The standard body scaled to the points' height (a child and a tall
    // adult differ by more than the pairing's gate).
    let mut rest = BodyState::standard(model);
    let height = |points: &[Point3<f64>]| {
        let (low, high) = points
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p.z), h.max(p.z)));
        high - low
    };
    let (standard_height, seen_height) = (height(&set.positions(model, &rest)?), height(points));
    if standard_height > 0.0 && seen_height > 0.0 {
        let scale = (seen_height / standard_height).clamp(0.6, 1.4);
        for value in &mut rest.shape {
            *value *= scale;
        }
    }
    let rest_centre = centroid(&set.positions(model, &rest)?);
    let centre = centroid(points);
    let mut candidates: Vec<(f64, Vec<Option<usize>>, BodyState)> = Vec::new();
    for k in 0..HEADINGS {
        let mut state = rest.clone();
        let heading = std::f64::consts::TAU * k as f64 / HEADINGS as f64;
        let turned = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), heading)
            * rest_centre.coords;
        state.place(model, heading, &(centre.coords - turned));
        let mut pairs = Vec::new();
        for round in 0..config.rounds.max(1) {
            // Wide gate first, narrowing: the start is only roughly placed.
            let gate = config.gate_m * (4.0 - 0.75 * round as f64).max(1.0);
            pairs = pair(points, &set.positions(model, &state)?, gate);
            let mut positions = vec![None; set.markers.len()];
            for (point, marker) in points.iter().zip(&pairs) {
                if let Some(m) = marker {
                    positions[*m] = Some(*point);
                }
            }
            if positions.iter().flatten().count() < 3 {
                break;
            }
            let observations = MarkerObservations {
                set,
                positions: &positions,
                sigma_m: config.sigma_m,
            };
            state = fit(model, &state, &[&observations], &fit_config)?.state;
        }
        let predicted = set.positions(model, &state)?;
        // Unpaired points cost the gate: more pairs, closer, win.
        let score: f64 = points
            .iter()
            .zip(&pairs)
            .map(|(point, marker)| {
                marker.map_or(config.gate_m * config.gate_m, |m| {
                    (point - predicted[m]).norm_squared()
                })
            })
            .sum();
        if !candidates.iter().any(|(_, p, _)| *p == pairs) {
            candidates.push((score, pairs, state));
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(candidates
        .into_iter()
        .map(|(_, pairs, state)| (pairs, state))
        .collect())
}

/// Labels `trajectories` (over `frames` frames) with `set`'s markers (see
/// the module documentation).
///
/// # Errors
/// No frame with a point, or a fit that cannot run.
pub fn label(
    model: &BodyModel,
    set: &MarkerSet,
    trajectories: &[Trajectory],
    frames: usize,
    config: &LabelConfig,
) -> Result<Labels, FitError> {
    let seen_in = |frame: usize| {
        trajectories
            .iter()
            .filter(|t| t.at(frame).is_some())
            .count()
    };
    // The earliest frame that sees nearly all of them: captures start with
    // the subject standing, where the upright start is closest.
    let most = (0..frames).map(seen_in).max().unwrap_or(0);
    if most == 0 {
        return Err(FitError::NoObservations);
    }
    let first_frame = (0..frames)
        .find(|&f| 5 * seen_in(f) >= 4 * most)
        .ok_or(FitError::NoObservations)?;
    let present: Vec<(usize, Point3<f64>)> = trajectories
        .iter()
        .enumerate()
        .filter_map(|(t, trajectory)| Some((t, trajectory.at(first_frame)?)))
        .collect();
    let points: Vec<Point3<f64>> = present.iter().map(|(_, p)| *p).collect();
    let fit_config = FitConfig::default();
    // One frame cannot tell a body standing still from its mirror image
    // facing the other way (joint centres in a plane): the best pairings
    // are tracked through the sequence, where knees and elbows bend only
    // one way, and the one that follows it closest wins.
    let mut best: Option<(f64, Vec<Option<usize>>, BodyState)> = None;
    for (pairs, state) in fit_unlabelled(model, set, &points, config)?
        .into_iter()
        .take(MIRROR_CANDIDATES)
    {
        let mut named = vec![None; trajectories.len()];
        for ((t, _), marker) in present.iter().zip(&pairs) {
            named[*t] = *marker;
        }
        let frames_of = Labels {
            marker_of: named,
            first_frame,
            first_rms_m: 0.0,
        }
        .marker_frames(trajectories, set.markers.len(), frames);
        let Ok(tracked) = set.track(
            model,
            &state.shape,
            &frames_of,
            config.sigma_m,
            3,
            &fit_config,
            &mut |_, _| {},
        ) else {
            continue;
        };
        let rms = set.rms_m(model, &state.shape, &tracked.poses, &frames_of)?;
        if best.as_ref().is_none_or(|(b, _, _)| rms < *b) {
            best = Some((rms, pairs, state));
        }
    }
    let (_, pairs, state) = best.ok_or(FitError::NoObservations)?;
    // 2. The first frame's pairs name their trajectories.
    let mut marker_of = vec![None; trajectories.len()];
    let predicted = set.positions(model, &state)?;
    let (mut squared, mut count) = (0.0, 0_usize);
    for ((t, point), marker) in present.iter().zip(&pairs) {
        if let Some(m) = marker {
            marker_of[*t] = Some(*m);
            squared += (point - predicted[*m]).norm_squared();
            count += 1;
        }
    }
    // 3. The rest by where the named ones put the body in their frames.
    name_the_rest(
        model,
        set,
        trajectories,
        frames,
        &state.shape,
        &mut marker_of,
        config,
    )?;
    Ok(Labels {
        marker_of,
        first_frame,
        first_rms_m: (squared / count.max(1) as f64).sqrt(),
    })
}

/// Step 3: each trajectory still unnamed takes the marker it stays nearest
/// to on the body tracked by the named ones (see the module documentation).
fn name_the_rest(
    model: &BodyModel,
    set: &MarkerSet,
    trajectories: &[Trajectory],
    frames: usize,
    shape: &[f64],
    marker_of: &mut [Option<usize>],
    config: &LabelConfig,
) -> Result<(), FitError> {
    let unnamed: Vec<usize> = (0..trajectories.len())
        .filter(|&t| marker_of[t].is_none())
        .collect();
    if !unnamed.is_empty() {
        let partial = Labels {
            marker_of: marker_of.to_vec(),
            first_frame: 0,
            first_rms_m: 0.0,
        };
        let named = partial.marker_frames(trajectories, set.markers.len(), frames);
        let tracked = set.track(
            model,
            shape,
            &named,
            config.sigma_m,
            3,
            &FitConfig::default(),
            &mut |_, _| {},
        )?;
        // The markers where the named ones put the body, per frame tracked.
        let predicted = (0..frames)
            .map(|f| {
                if tracked.skipped.contains(&f) {
                    return Ok(None);
                }
                let body = BodyState {
                    shape: shape.to_vec(),
                    pose: tracked.poses[f].clone(),
                };
                set.positions(model, &body).map(Some)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
        for &t in &unnamed {
            let trajectory = &trajectories[t];
            for m in 0..set.markers.len() {
                if holders_overlap(trajectories, marker_of, m, trajectory) {
                    continue;
                }
                let mut distances: Vec<f64> = predicted
                    .iter()
                    .enumerate()
                    .filter_map(|(f, at)| Some((trajectory.at(f)? - at.as_ref()?[m]).norm()))
                    .collect();
                if distances.is_empty() {
                    continue;
                }
                let middle = distances.len() / 2;
                let median = *distances.select_nth_unstable_by(middle, f64::total_cmp).1;
                if median <= config.gate_m {
                    candidates.push((median, t, m));
                }
            }
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, t, m) in candidates {
            if marker_of[t].is_none()
                && !holders_overlap(trajectories, marker_of, m, &trajectories[t])
            {
                marker_of[t] = Some(m);
            }
        }
    }
    Ok(())
}

/// Whether a trajectory already named `marker` is seen in a frame where
/// `trajectory` is (a marker is one point per frame; the pieces of a broken
/// track share it).
fn holders_overlap(
    trajectories: &[Trajectory],
    marker_of: &[Option<usize>],
    marker: usize,
    trajectory: &Trajectory,
) -> bool {
    let end = trajectory.start_frame + trajectory.points.len();
    trajectories
        .iter()
        .zip(marker_of)
        .filter(|(_, m)| **m == Some(marker))
        .any(|(holder, _)| {
            (trajectory.start_frame..end)
                .any(|f| trajectory.at(f).is_some() && holder.at(f).is_some())
        })
}

fn centroid(points: &[Point3<f64>]) -> Point3<f64> {
    let sum: nalgebra::Vector3<f64> = points.iter().map(|p| p.coords).sum();
    Point3::from(sum / points.len().max(1) as f64)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::body::DofKind;

    /// The standard body's 60 markers standing, then moving every joint,
    /// shuffled into anonymous trajectories, some cut in two, some starting
    /// late: every piece is named back.
    #[test]
    fn anonymous_trajectories_are_named_by_the_body() {
        let model = BodyModel::standard();
        let set = MarkerSet::standard(&model);
        let frames = 30;
        let mut shape = model.standard_shape.clone();
        for (q, value) in shape.iter_mut().enumerate() {
            *value *= 1.0 + 0.05 * (q as f64 * 0.9).sin();
        }
        let poses: Vec<Vec<f64>> = (0..frames)
            .map(|f| {
                let t = f as f64 / 25.0;
                // Standing for the first five frames, then moving.
                let amplitude = 0.3 * ((f as f64 - 4.0) / 6.0).clamp(0.0, 1.0);
                model
                    .dofs
                    .iter()
                    .enumerate()
                    .map(|(k, dof)| {
                        let wave = (std::f64::consts::TAU * t / 1.2 + k as f64).sin();
                        match (dof.name.as_str(), dof.kind) {
                            ("Hips.heading", _) => 2.2,
                            ("Hips.z", _) => 0.95,
                            (_, DofKind::Translation(_)) => 0.4 * t,
                            (_, DofKind::Rotation(_)) => {
                                let (low, high) = dof.limits;
                                (amplitude * wave).clamp(low + 0.05, high - 0.05)
                            }
                        }
                    })
                    .collect()
            })
            .collect();
        let positions: Vec<Vec<Point3<f64>>> = poses
            .iter()
            .map(|pose| {
                set.positions(
                    &model,
                    &BodyState {
                        shape: shape.clone(),
                        pose: pose.clone(),
                    },
                )
                .unwrap()
            })
            .collect();
        // Trajectory t carries marker (t · 37) mod 60; every fifth is cut at
        // frame 12 (its second part another trajectory), every seventh starts
        // late.
        let mut trajectories = Vec::new();
        let mut truth = Vec::new();
        for t in 0..60 {
            let m = (t * 37) % 60;
            let track: Vec<Option<Point3<f64>>> =
                (0..frames).map(|f| Some(positions[f][m])).collect();
            if t % 5 == 0 {
                trajectories.push(Trajectory {
                    start_frame: 0,
                    points: track[..12].to_vec(),
                });
                truth.push(m);
                trajectories.push(Trajectory {
                    start_frame: 14,
                    points: track[14..].to_vec(),
                });
                truth.push(m);
            } else if t % 7 == 0 {
                trajectories.push(Trajectory {
                    start_frame: 20,
                    points: track[20..].to_vec(),
                });
                truth.push(m);
            } else {
                trajectories.push(Trajectory {
                    start_frame: 0,
                    points: track,
                });
                truth.push(m);
            }
        }
        // A stray track near the body, which no marker should take.
        trajectories.push(Trajectory {
            start_frame: 0,
            points: (0..frames)
                .map(|f| Some(positions[f][0] + nalgebra::Vector3::new(0.5, 0.5, 0.0)))
                .collect(),
        });
        let labels =
            label(&model, &set, &trajectories, frames, &LabelConfig::default()).expect("labels");
        let wrong: Vec<(usize, Option<usize>, usize)> = labels
            .marker_of
            .iter()
            .zip(&truth)
            .enumerate()
            .filter(|(_, (found, m))| **found != Some(**m))
            .map(|(t, (found, m))| (t, *found, *m))
            .collect();
        println!(
            "labelled from frame {} ({:.1} mm RMS); wrong {wrong:?}",
            labels.first_frame,
            labels.first_rms_m * 1e3
        );
        assert!(wrong.is_empty(), "wrong labels {wrong:?}");
        assert_eq!(labels.marker_of.last(), Some(&None), "the stray track");
    }
}
