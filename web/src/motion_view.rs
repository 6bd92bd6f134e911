//! The fitted motion in the 3-D view: per frame the reconstructed points
//! (crosses), the trajectories (faint polylines through all frames), the
//! ellipsoid body (three great ellipses per limb), the skeleton and the
//! skin, stepped by the timeline; the last three can be switched off.

use crate::scene::Segment;
use crate::skin_view::SkinView;

/// Which parts of the body the view draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layers {
    /// The bones, joint to joint.
    pub skeleton: bool,
    /// The fitted ellipsoids.
    pub ellipsoids: bool,
    /// The shaded skin.
    pub skin: bool,
}

impl Default for Layers {
    fn default() -> Self {
        Self {
            skeleton: true,
            ellipsoids: false,
            skin: true,
        }
    }
}

const SKELETON_COLOUR: [f32; 3] = [1.0, 0.85, 0.3];

/// Segments per ellipse.
const ELLIPSE_SEGMENTS: usize = 20;
/// Half the size of a point's cross, metres.
const CROSS_HALF_M: f32 = 0.025;

const POINT_COLOUR: [f32; 3] = [1.0, 1.0, 1.0];
const TRAJECTORY_COLOUR: [f32; 3] = [0.25, 0.45, 0.6];
const BODY_COLOUR: [f32; 3] = [0.35, 0.88, 0.44];

/// Colour of the stereo cloud's crosses.
const CLOUD_COLOUR: [f32; 3] = [0.3, 0.82, 1.0];
/// Half the size of a stereo point's cross, metres (they are dense).
const CLOUD_CROSS_HALF_M: f32 = 0.006;

/// The stereo cloud as small crosses.
#[must_use]
pub fn cloud_segments(points: &[[f64; 3]]) -> Vec<Segment> {
    points
        .iter()
        .flat_map(|p| {
            let centre = [p[0] as f32, p[1] as f32, p[2] as f32];
            (0..3).map(move |axis| {
                let (mut from, mut to) = (centre, centre);
                from[axis] -= CLOUD_CROSS_HALF_M;
                to[axis] += CLOUD_CROSS_HALF_M;
                Segment {
                    from,
                    to,
                    colour: CLOUD_COLOUR,
                }
            })
        })
        .collect()
}

/// A fitted motion ready to draw.
pub struct MotionView {
    /// Per frame, the 3-D points.
    points: Vec<Vec<[f32; 3]>>,
    /// The trajectories' segments (all frames).
    trajectories: Vec<Segment>,
    /// Per frame, per limb: centre and three semi-axes.
    body: Vec<Vec<[f32; 12]>>,
    /// Seconds per frame.
    pub frame_time_s: f64,
    /// The complete animation model's skin, when the worker built one (it
    /// comes in a `skin` message of its own, after `fitted`).
    pub skin: Option<SkinView>,
}

/// A fitted motion's parts for the 3-D view, as the worker sends them (see
/// its `post_fitted_parts`).
pub struct MotionParts {
    /// Seconds per frame.
    pub frame_time_s: f64,
    /// Ellipsoids per frame.
    pub limbs: usize,
    /// Per frame, per limb: centre and three semi-axes (12 values), metres.
    pub body: Vec<f32>,
    /// x y z of every frame's points, metres.
    pub points: Vec<f32>,
    /// Points per frame.
    pub point_counts: Vec<u32>,
    /// x y z of every trajectory's samples, NaN where it was not seen.
    pub trajectories: Vec<f32>,
    /// Samples per trajectory.
    pub trajectory_lengths: Vec<u32>,
}

/// The next `count` points (x y z) of `values` from `at`, if there are.
fn take_points(values: &[f32], at: &mut usize, count: u32) -> Option<Vec<[f32; 3]>> {
    let end = *at + 3 * count as usize;
    let points = values
        .get(*at..end)?
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    *at = end;
    Some(points)
}

impl MotionView {
    /// From the worker's parts; `None` if their sizes do not agree.
    #[must_use]
    pub fn from_parts(parts: &MotionParts) -> Option<Self> {
        let mut at = 0;
        let points = parts
            .point_counts
            .iter()
            .map(|&count| take_points(&parts.points, &mut at, count))
            .collect::<Option<Vec<_>>>()?;
        let mut at = 0;
        let mut trajectories = Vec::new();
        for &length in &parts.trajectory_lengths {
            let path = take_points(&parts.trajectories, &mut at, length)?;
            for pair in path.windows(2) {
                if pair.iter().flatten().all(|v| v.is_finite()) {
                    trajectories.push(Segment {
                        from: pair[0],
                        to: pair[1],
                        colour: TRAJECTORY_COLOUR,
                    });
                }
            }
        }
        let (body, limbs) = (&parts.body, parts.limbs);
        let body = if limbs == 0 {
            Vec::new()
        } else {
            body.chunks_exact(12 * limbs)
                .map(|frame| {
                    frame
                        .chunks_exact(12)
                        .filter_map(|limb| limb.try_into().ok())
                        .collect()
                })
                .collect()
        };
        Some(Self {
            points,
            trajectories,
            body,
            frame_time_s: parts.frame_time_s,
            skin: None,
        })
    }

    /// The mean of the first frame's points: where to look.
    #[must_use]
    pub fn centre(&self) -> Option<[f32; 3]> {
        let first = self.points.iter().find(|p| !p.is_empty())?;
        let n = first.len() as f32;
        Some([0, 1, 2].map(|i| first.iter().map(|p| p[i]).sum::<f32>() / n))
    }

    /// Frames in the motion.
    #[must_use]
    pub fn frame_count(&self) -> usize {
        self.points.len().max(self.body.len())
    }

    /// What the 3-D view shows at `frame` as lines.
    #[must_use]
    pub fn segments(&self, frame: usize, layers: Layers) -> Vec<Segment> {
        let mut segments = self.trajectories.clone();
        if let (true, Some(skin)) = (layers.skeleton, &self.skin) {
            segments.extend(skin.skeleton(frame).into_iter().map(|(from, to)| Segment {
                from,
                to,
                colour: SKELETON_COLOUR,
            }));
        }
        for p in self.points.get(frame).into_iter().flatten() {
            for axis in 0..3 {
                let (mut from, mut to) = (*p, *p);
                from[axis] -= CROSS_HALF_M;
                to[axis] += CROSS_HALF_M;
                segments.push(Segment {
                    from,
                    to,
                    colour: POINT_COLOUR,
                });
            }
        }
        let ellipsoids = if layers.ellipsoids || self.skin.is_none() {
            self.body.get(frame)
        } else {
            None
        };
        for limb in ellipsoids.into_iter().flatten() {
            let centre = [limb[0], limb[1], limb[2]];
            let axes = [
                [limb[3], limb[4], limb[5]],
                [limb[6], limb[7], limb[8]],
                [limb[9], limb[10], limb[11]],
            ];
            for (u, v) in [(0, 1), (0, 2), (1, 2)] {
                let at = |k: usize| {
                    let angle = std::f32::consts::TAU * k as f32 / ELLIPSE_SEGMENTS as f32;
                    let (sin, cos) = angle.sin_cos();
                    [0, 1, 2].map(|i| centre[i] + cos * axes[u][i] + sin * axes[v][i])
                };
                for k in 0..ELLIPSE_SEGMENTS {
                    segments.push(Segment {
                        from: at(k),
                        to: at(k + 1),
                        colour: BODY_COLOUR,
                    });
                }
            }
        }
        segments
    }
}
