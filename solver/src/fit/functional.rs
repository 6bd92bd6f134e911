//! Functional joint centres and axes: where two segments turn about each
//! other, found from a trial in which they do, rather than from where the
//! landmarks and a regression put it.
//!
//! ## Segments from their markers
//!
//! A segment is the markers on one bone (technical and anatomical), three or
//! more. Its shape ([`Cluster`]) is the markers' mean configuration over the
//! frames that see them all: the frame in the middle, then each of those
//! frames turned onto it by Kabsch's fit ([`super::gaps::rigid_motion`]) and
//! averaged. In every frame that sees three of its markers, the segment's
//! pose `(R, t)` is the rigid motion that takes the shape onto them. Skin
//! moves its markers against the bone; the fit takes the mean of that.
//!
//! ## SCoRE: the centre of rotation
//!
//! Ehrig et al. 2006 (J. Biomech. 39:2798). A joint centre is one point fixed
//! in both segments: `c_p` in the parent's frame and `c_c` in the child's
//! land on the same world point in every frame `f`,
//! `R_p,f c_p + t_p,f = R_c,f c_c + t_c,f`. Stacked over the frames,
//!
//! `A x = b`,  `A_f = [R_p,f  −R_c,f]` (3×6),  `b_f = t_c,f − t_p,f`,
//! `x = (c_p, c_c)`,
//!
//! solved by its normal equations `N = Σ A_fᵀ A_f`, `g = Σ A_fᵀ b_f`. The
//! residual `r_f = A_f x − b_f` is how far apart the two points are, per
//! frame. `N`'s smallest eigenvalue `λ₁` is how much the trial moved the
//! joint: the a-posteriori σ of the centre along its least determined
//! direction is `s / √λ₁`, `s² = Σ|r_f|² / (3F − 6)`. A trial that turns the
//! joint about one axis only (a knee) leaves `λ₁ ≈ 0`: any point on that axis
//! serves, and SCoRE refuses it.
//!
//! ## SARA: the axis of rotation
//!
//! Ehrig et al. 2007 (J. Biomech. 40:2150). For a hinge, the eigenvector `v`
//! of `λ₁` is the axis: `(a_p, a_c)`, its direction in the parent's frame and
//! the child's. The point of least norm on it is `x = Σ_{i≥2} (u_iᵀ g / λ_i)
//! u_i`, and its σ across the axis `s / √λ₂`. The point used is the one on
//! the axis nearest to a point the caller names (the epicondyles' midpoint,
//! or the middle between the segments).
//!
//! ## Using them
//!
//! [`functional_centres`] finds the hips by SCoRE (the pelvis and each
//! thigh) and the knees by SARA (each thigh and shank), in a trial with the
//! range of motion, and expresses them in the pelvis's and thighs' marker
//! frames, so that the static trial ([`super::static_trial`]) can place them
//! among its markers as joint-centre observations, in place of the
//! regression's and the midpoints'.

use nalgebra::{Isometry3, Matrix6, Point3, SymmetricEigen, Unit, Vector3, Vector6};
use thiserror::Error;

use super::gaps::rigid_motion;
use super::markers::MarkerSet;
use crate::body::BodyModel;

/// Settings of [`score`], [`sara`] and [`functional_centres`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FunctionalConfig {
    /// Fewest frames in which both segments are seen.
    pub min_frames: usize,
    /// Largest a-posteriori σ of a centre (across the axis, for SARA) for it
    /// to be used, metres: above it the trial did not move the joint enough.
    pub max_sigma_m: f64,
    /// For SARA: the axis must be this much better determined than any
    /// other direction (`λ₂ / λ₁`), or the joint turned about several axes
    /// and has a centre rather than an axis.
    pub min_axis_ratio: f64,
}

impl Default for FunctionalConfig {
    fn default() -> Self {
        Self {
            min_frames: 30,
            max_sigma_m: 0.01,
            min_axis_ratio: 10.0,
        }
    }
}

/// Why a functional centre or axis was not found.
#[derive(Debug, Error, PartialEq)]
pub enum FunctionalError {
    /// Too few frames saw both segments.
    #[error("{seen} frames see both segments, fewer than the {needed} needed")]
    TooFewFrames {
        /// Frames that did.
        seen: usize,
        /// Frames needed.
        needed: usize,
    },
    /// The trial did not move the joint enough.
    #[error(
        "the trial moves the joint too little: the centre's σ is {sigma_mm:.1} mm (at most {max_mm:.1} mm)"
    )]
    TooLittleMotion {
        /// The σ found, mm.
        sigma_mm: f64,
        /// The largest accepted, mm.
        max_mm: f64,
    },
    /// SARA on a joint that turned about more than one axis.
    #[error(
        "the joint turned about more than one axis (λ₂/λ₁ = {ratio:.1}): it has a centre, not an axis"
    )]
    NotAHinge {
        /// `λ₂ / λ₁`.
        ratio: f64,
    },
    /// The normal equations had non-finite values.
    #[error("non-finite segment poses")]
    NonFinite,
}

/// A centre of rotation found by [`score`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Centre {
    /// In the parent segment's frame, metres.
    pub in_parent: Point3<f64>,
    /// In the child segment's frame, metres.
    pub in_child: Point3<f64>,
    /// RMS distance between the two over the frames, metres.
    pub rms_m: f64,
    /// Its a-posteriori σ along its least determined direction, metres.
    pub sigma_m: f64,
    /// Frames used.
    pub frames: usize,
}

/// An axis of rotation found by [`sara`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Axis {
    /// Its point of least norm, in the parent's frame.
    pub point_in_parent: Point3<f64>,
    /// Its direction in the parent's frame.
    pub in_parent: Unit<Vector3<f64>>,
    /// The same point, in the child's frame.
    pub point_in_child: Point3<f64>,
    /// Its direction in the child's frame.
    pub in_child: Unit<Vector3<f64>>,
    /// RMS distance between the two points over the frames, metres.
    pub rms_m: f64,
    /// The σ of its point across the axis, metres.
    pub sigma_m: f64,
    /// Frames used.
    pub frames: usize,
}

impl Axis {
    /// The point of the axis nearest to `point` (parent's frame).
    #[must_use]
    pub fn nearest_to(&self, point: &Point3<f64>) -> Point3<f64> {
        let along = self.in_parent.dot(&(point - self.point_in_parent));
        self.point_in_parent + self.in_parent.into_inner() * along
    }
}

/// The normal equations of the module documentation over the frames where
/// both poses are known: `N`, `g`, `Σ|b_f|²` and the frame count.
fn normal_equations(
    parent: &[Option<Isometry3<f64>>],
    child: &[Option<Isometry3<f64>>],
) -> (Matrix6<f64>, Vector6<f64>, f64, usize) {
    let mut n = Matrix6::zeros();
    let mut g = Vector6::zeros();
    let (mut bb, mut frames) = (0.0, 0);
    for (p, c) in parent.iter().zip(child) {
        let (Some(p), Some(c)) = (p, c) else { continue };
        let rp = p.rotation.to_rotation_matrix().into_inner();
        let rc = c.rotation.to_rotation_matrix().into_inner();
        let b = c.translation.vector - p.translation.vector;
        // Aᵀ A = [[I, −R_pᵀ R_c], [−R_cᵀ R_p, I]], Aᵀ b = [R_pᵀ b, −R_cᵀ b].
        let cross = rp.transpose() * rc;
        for i in 0..3 {
            n[(i, i)] += 1.0;
            n[(i + 3, i + 3)] += 1.0;
            for j in 0..3 {
                n[(i, j + 3)] -= cross[(i, j)];
                n[(j + 3, i)] -= cross[(i, j)];
            }
        }
        let top = rp.transpose() * b;
        let bottom = -(rc.transpose() * b);
        for i in 0..3 {
            g[i] += top[i];
            g[i + 3] += bottom[i];
        }
        bb += b.norm_squared();
        frames += 1;
    }
    (n, g, bb, frames)
}

/// Eigenvalues ascending, with their eigenvectors.
fn sorted_eigen(n: &Matrix6<f64>) -> Option<Vec<(f64, Vector6<f64>)>> {
    if !n.iter().all(|v| v.is_finite()) {
        return None;
    }
    let eigen = SymmetricEigen::new(*n);
    let mut pairs: Vec<(f64, Vector6<f64>)> = (0..6)
        .map(|i| {
            (
                eigen.eigenvalues[i],
                eigen.eigenvectors.column(i).into_owned(),
            )
        })
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    Some(pairs)
}

/// `x = Σ_{i ≥ from} (u_iᵀ g / λ_i) u_i` and its residual `|Ax − b|²`
/// (`xᵀ N x − 2 xᵀ g + Σ|b|²`).
fn solve_from(
    eigen: &[(f64, Vector6<f64>)],
    from: usize,
    n: &Matrix6<f64>,
    g: &Vector6<f64>,
    bb: f64,
) -> (Vector6<f64>, f64) {
    let x = eigen
        .iter()
        .skip(from)
        .fold(Vector6::zeros(), |x, (lambda, u)| {
            x + u * (u.dot(g) / lambda)
        });
    let squared = (x.dot(&(n * x)) - 2.0 * x.dot(g) + bb).max(0.0);
    (x, squared)
}

/// The centre of rotation of `child` about `parent` (per frame, each
/// segment's world pose; `None` where unseen): SCoRE.
///
/// # Errors
/// Too few frames, too little motion, or non-finite poses.
pub fn score(
    parent: &[Option<Isometry3<f64>>],
    child: &[Option<Isometry3<f64>>],
    config: &FunctionalConfig,
) -> Result<Centre, FunctionalError> {
    let problem = Eigenproblem::new(parent, child, config)?;
    let (x, squared, sigma_m) = problem.solve(0, config)?;
    let frames = problem.frames;
    Ok(Centre {
        in_parent: Point3::new(x[0], x[1], x[2]),
        in_child: Point3::new(x[3], x[4], x[5]),
        rms_m: (squared / frames as f64).sqrt(),
        sigma_m,
        frames,
    })
}

/// The axis of rotation of `child` about `parent`: SARA.
///
/// # Errors
/// Too few frames, too little motion, a joint that is not a hinge, or
/// non-finite poses.
pub fn sara(
    parent: &[Option<Isometry3<f64>>],
    child: &[Option<Isometry3<f64>>],
    config: &FunctionalConfig,
) -> Result<Axis, FunctionalError> {
    let problem = Eigenproblem::new(parent, child, config)?;
    let eigen = &problem.eigen;
    let ratio = eigen[1].0 / eigen[0].0.max(f64::MIN_POSITIVE);
    if ratio < config.min_axis_ratio {
        return Err(FunctionalError::NotAHinge { ratio });
    }
    let (x, squared, sigma_m) = problem.solve(1, config)?;
    let frames = problem.frames;
    let v = eigen[0].1;
    let in_parent = Unit::try_new(Vector3::new(v[0], v[1], v[2]), 1e-9);
    let in_child = Unit::try_new(Vector3::new(v[3], v[4], v[5]), 1e-9);
    let (Some(in_parent), Some(in_child)) = (in_parent, in_child) else {
        return Err(FunctionalError::NonFinite);
    };
    Ok(Axis {
        point_in_parent: Point3::new(x[0], x[1], x[2]),
        in_parent,
        point_in_child: Point3::new(x[3], x[4], x[5]),
        in_child,
        rms_m: (squared / frames as f64).sqrt(),
        sigma_m,
        frames,
    })
}

/// The normal equations of SCoRE and SARA and the eigenvectors of `N`
/// they are solved in.
struct Eigenproblem {
    n: Matrix6<f64>,
    g: Vector6<f64>,
    /// `Σ|b_f|²`.
    bb: f64,
    frames: usize,
    /// Eigenvalues of `N` ascending, with their eigenvectors.
    eigen: Vec<(f64, Vector6<f64>)>,
}

impl Eigenproblem {
    /// # Errors
    /// Too few frames, or non-finite poses.
    fn new(
        parent: &[Option<Isometry3<f64>>],
        child: &[Option<Isometry3<f64>>],
        config: &FunctionalConfig,
    ) -> Result<Self, FunctionalError> {
        let (n, g, bb, frames) = normal_equations(parent, child);
        enough_frames(frames, config)?;
        let eigen = sorted_eigen(&n).ok_or(FunctionalError::NonFinite)?;
        Ok(Self {
            n,
            g,
            bb,
            frames,
            eigen,
        })
    }

    /// The solution without the eigenvectors below `from` (the axis, for
    /// SARA), its residual `|Ax − b|²`, and its σ along the weakest
    /// eigenvector kept: `σ̂₀ / √λ_from` with `σ̂₀² = |Ax − b|² / (3n − u)`,
    /// `u = 6 − from` unknowns.
    ///
    /// # Errors
    /// A σ beyond the configuration's: too little motion.
    fn solve(
        &self,
        from: usize,
        config: &FunctionalConfig,
    ) -> Result<(Vector6<f64>, f64, f64), FunctionalError> {
        let (x, squared) = solve_from(&self.eigen, from, &self.n, &self.g, self.bb);
        let s = (squared / (3 * self.frames - (6 - from)) as f64).sqrt();
        let weakest = self.eigen.get(from).map_or(0.0, |pair| pair.0);
        let sigma_m = s / weakest.max(f64::MIN_POSITIVE).sqrt();
        check_sigma(sigma_m, config)?;
        Ok((x, squared, sigma_m))
    }
}

fn enough_frames(frames: usize, config: &FunctionalConfig) -> Result<(), FunctionalError> {
    let needed = config.min_frames.max(3);
    if frames < needed {
        return Err(FunctionalError::TooFewFrames {
            seen: frames,
            needed,
        });
    }
    Ok(())
}

fn check_sigma(sigma_m: f64, config: &FunctionalConfig) -> Result<(), FunctionalError> {
    if !sigma_m.is_finite() || sigma_m > config.max_sigma_m {
        return Err(FunctionalError::TooLittleMotion {
            sigma_mm: sigma_m * 1e3,
            max_mm: config.max_sigma_m * 1e3,
        });
    }
    Ok(())
}

/// The markers of one segment and their mean configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Cluster {
    /// The markers' indices in their set.
    pub markers: Vec<usize>,
    /// Each marker's position in the cluster's frame (centroid at the
    /// origin), metres.
    pub shape: Vec<Point3<f64>>,
}

impl Cluster {
    /// The cluster of `markers` as `frames` (per frame, per marker of the
    /// set) see it; `None` for fewer than three markers or fewer than three
    /// frames that see them all.
    #[must_use]
    pub fn from_frames(markers: Vec<usize>, frames: &[Vec<Option<Point3<f64>>>]) -> Option<Self> {
        if markers.len() < 3 {
            return None;
        }
        let full: Vec<Vec<Point3<f64>>> = frames
            .iter()
            .filter_map(|frame| {
                markers
                    .iter()
                    .map(|&m| {
                        frame
                            .get(m)
                            .copied()
                            .flatten()
                            .filter(|p| p.coords.iter().all(|v| v.is_finite()))
                    })
                    .collect::<Option<Vec<_>>>()
            })
            .collect();
        if full.len() < 3 {
            return None;
        }
        let centred = |points: &[Point3<f64>]| -> Vec<Point3<f64>> {
            let centroid =
                points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
            points.iter().map(|p| p - centroid).collect()
        };
        let mut shape = centred(&full[full.len() / 2]);
        for _ in 0..2 {
            let mut sum = vec![Vector3::zeros(); markers.len()];
            let mut count = 0_usize;
            for frame in &full {
                let Some(motion) = rigid_motion(frame.iter().copied().zip(shape.iter().copied()))
                else {
                    continue;
                };
                for (s, p) in sum.iter_mut().zip(frame) {
                    *s += (motion * p).coords;
                }
                count += 1;
            }
            if count == 0 {
                return None;
            }
            let mean: Vec<Point3<f64>> =
                sum.iter().map(|s| Point3::from(s / count as f64)).collect();
            shape = centred(&mean);
        }
        Some(Self { markers, shape })
    }

    /// The cluster's pose in `frame`: the rigid motion taking its shape onto
    /// the markers seen (three at least).
    #[must_use]
    pub fn pose(&self, frame: &[Option<Point3<f64>>]) -> Option<Isometry3<f64>> {
        let pairs: Vec<(Point3<f64>, Point3<f64>)> = self
            .markers
            .iter()
            .zip(&self.shape)
            .filter_map(|(&m, local)| {
                let seen = frame.get(m).copied().flatten()?;
                seen.coords
                    .iter()
                    .all(|v| v.is_finite())
                    .then_some((*local, seen))
            })
            .collect();
        rigid_motion(pairs.iter().copied())
    }

    /// Its pose in every frame.
    #[must_use]
    pub fn poses(&self, frames: &[Vec<Option<Point3<f64>>>]) -> Vec<Option<Isometry3<f64>>> {
        frames.iter().map(|frame| self.pose(frame)).collect()
    }
}

/// How a functional centre was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FunctionalMethod {
    /// SCoRE.
    Score,
    /// The point of the SARA axis nearest to the epicondyles' midpoint, or
    /// to the middle between the two segments' markers.
    Sara,
}

/// A joint centre found in a functional trial, in its parent segment's
/// marker frame: placed in another trial by that segment's markers.
#[derive(Clone, Debug, PartialEq)]
pub struct FunctionalCentre {
    /// The joint whose origin it is (the child bone's).
    pub joint: usize,
    /// How it was found.
    pub method: FunctionalMethod,
    /// The parent segment's markers and shape.
    pub parent: Cluster,
    /// The centre in the parent cluster's frame, metres.
    pub centre: Point3<f64>,
    /// For an axis, its direction in the parent cluster's frame.
    pub axis: Option<Unit<Vector3<f64>>>,
    /// RMS distance between the centre as each segment carries it, metres.
    pub rms_m: f64,
    /// Its a-posteriori σ, metres.
    pub sigma_m: f64,
    /// Frames used.
    pub frames: usize,
}

/// What [`functional_centres`] found and what it could not.
#[derive(Clone, Debug, PartialEq)]
pub struct FunctionalReport {
    /// The centres found.
    pub centres: Vec<FunctionalCentre>,
    /// Per joint tried and not found, its name and why.
    pub failed: Vec<(String, String)>,
}

/// The hips (SCoRE) and knees (SARA) of `model` from `frames` of a trial
/// with the range of motion, by the markers `set` puts on the pelvis,
/// thighs and shanks (three or more per bone): see the module documentation.
/// A knee's centre is the point of its axis nearest to the middle between
/// the thigh's and the shank's markers; the static trial moves it along the
/// axis to the epicondyles' midpoint where it has one.
#[must_use]
pub fn functional_centres(
    model: &BodyModel,
    set: &MarkerSet,
    frames: &[Vec<Option<Point3<f64>>>],
    config: &FunctionalConfig,
) -> FunctionalReport {
    let mut report = FunctionalReport {
        centres: Vec::new(),
        failed: Vec::new(),
    };
    // A bone's markers seen in most frames (static-only landmarks are not).
    let seen_in_most = |m: usize| {
        let seen = frames
            .iter()
            .filter(|frame| frame.get(m).copied().flatten().is_some())
            .count();
        2 * seen > frames.len()
    };
    let cluster_of = |joint: usize| {
        let markers: Vec<usize> = (0..set.markers.len())
            .filter(|&m| set.markers[m].joint == joint && seen_in_most(m))
            .collect();
        Cluster::from_frames(markers, frames)
    };
    let joints = [
        ("Hips", "RightUpLeg", FunctionalMethod::Score),
        ("Hips", "LeftUpLeg", FunctionalMethod::Score),
        ("RightUpLeg", "RightLeg", FunctionalMethod::Sara),
        ("LeftUpLeg", "LeftLeg", FunctionalMethod::Sara),
    ];
    for (parent_name, child_name, method) in joints {
        let (Some(parent), Some(child)) = (
            model.joint_index(parent_name),
            model.joint_index(child_name),
        ) else {
            continue;
        };
        let (Some(parent_cluster), Some(child_cluster)) = (cluster_of(parent), cluster_of(child))
        else {
            report.failed.push((
                child_name.to_owned(),
                format!("fewer than three markers seen together on {parent_name} or {child_name}"),
            ));
            continue;
        };
        let parent_poses = parent_cluster.poses(frames);
        let child_poses = child_cluster.poses(frames);
        let found = match method {
            FunctionalMethod::Score => score(&parent_poses, &child_poses, config)
                .map(|c| (c.in_parent, None, c.rms_m, c.sigma_m, c.frames)),
            FunctionalMethod::Sara => sara(&parent_poses, &child_poses, config).map(|axis| {
                // The middle between the segments, in the parent's frame:
                // the child's centroid carried there, averaged over frames.
                let middle = middle_between(&parent_poses, &child_poses);
                let point = axis.nearest_to(&middle);
                (
                    point,
                    Some(axis.in_parent),
                    axis.rms_m,
                    axis.sigma_m,
                    axis.frames,
                )
            }),
        };
        match found {
            Ok((centre, axis, rms_m, sigma_m, frames)) => {
                report.centres.push(FunctionalCentre {
                    joint: child,
                    method,
                    parent: parent_cluster,
                    centre,
                    axis,
                    rms_m,
                    sigma_m,
                    frames,
                });
            }
            Err(error) => report
                .failed
                .push((child_name.to_owned(), error.to_string())),
        }
    }
    report
}

/// The midpoint of the parent's and child's cluster origins, in the parent's
/// frame, averaged over the frames that see both.
fn middle_between(
    parent: &[Option<Isometry3<f64>>],
    child: &[Option<Isometry3<f64>>],
) -> Point3<f64> {
    let (sum, count) = parent
        .iter()
        .zip(child)
        .filter_map(|(p, c)| {
            let (p, c) = (p.as_ref()?, c.as_ref()?);
            Some(
                p.inverse_transform_point(&Point3::from(c.translation.vector))
                    .coords
                    * 0.5,
            )
        })
        .fold((Vector3::zeros(), 0_usize), |(s, n), v| (s + v, n + 1));
    Point3::from(sum / count.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use nalgebra::{Rotation3, Translation3, UnitQuaternion};

    use super::*;

    /// A deterministic noise in [−1, 1].
    fn noise(seed: u64) -> f64 {
        let mut x = seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0x632B_E59B);
        x ^= x >> 31;
        x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x ^= x >> 29;
        (x % 2_000_001) as f64 / 1_000_000.0 - 1.0
    }

    /// The parent segment's world pose in frame `f`: a pelvis that sways and
    /// moves forward.
    fn parent_pose(f: usize) -> Isometry3<f64> {
        let t = f as f64 * 0.05;
        Isometry3::from_parts(
            Translation3::new(0.3 * t, 0.02 * (2.0 * t).sin(), 1.0),
            UnitQuaternion::from_euler_angles(0.1 * t.sin(), 0.05 * t.cos(), 0.2 * t),
        )
    }

    /// Markers of a segment in its own frame.
    fn markers(offset: Vector3<f64>) -> Vec<Point3<f64>> {
        [
            Vector3::new(0.05, 0.0, 0.0),
            Vector3::new(-0.04, 0.03, 0.01),
            Vector3::new(0.0, -0.05, 0.04),
            Vector3::new(0.01, 0.02, -0.06),
        ]
        .iter()
        .map(|v| Point3::from(v + offset))
        .collect()
    }

    /// Frames of a joint at `centre_in_parent` (the child's frame origin is
    /// the joint), the child turned by `turn(f)`; markers with skin noise of
    /// `noise_m`. Markers 0–3 on the parent, 4–7 on the child.
    fn trial(
        frames: usize,
        centre_in_parent: Point3<f64>,
        turn: impl Fn(usize) -> Rotation3<f64>,
        noise_m: f64,
    ) -> Vec<Vec<Option<Point3<f64>>>> {
        let parent_markers = markers(Vector3::zeros());
        let child_markers = markers(Vector3::new(0.0, 0.0, -0.2));
        (0..frames)
            .map(|f| {
                let parent = parent_pose(f);
                let child = parent
                    * Isometry3::from_parts(
                        Translation3::from(centre_in_parent.coords),
                        UnitQuaternion::from_rotation_matrix(&turn(f)),
                    );
                parent_markers
                    .iter()
                    .map(|p| parent * p)
                    .chain(child_markers.iter().map(|p| child * p))
                    .enumerate()
                    .map(|(m, p)| {
                        let seed = (f * 8 + m) as u64 * 3;
                        Some(
                            p + Vector3::new(noise(seed), noise(seed + 1), noise(seed + 2))
                                * noise_m,
                        )
                    })
                    .collect()
            })
            .collect()
    }

    fn poses(frames: &[Vec<Option<Point3<f64>>>]) -> [Vec<Option<Isometry3<f64>>>; 2] {
        let parent = Cluster::from_frames(vec![0, 1, 2, 3], frames).unwrap_or_else(|| panic!());
        let child = Cluster::from_frames(vec![4, 5, 6, 7], frames).unwrap_or_else(|| panic!());
        [parent.poses(frames), child.poses(frames)]
    }

    /// The cluster frame's pose relative to the segment's: the cluster's
    /// origin is its centroid, its axes are the segment's up to the mean fit.
    fn in_world(
        frames: &[Vec<Option<Point3<f64>>>],
        f: usize,
        cluster: &[usize],
        local: &Point3<f64>,
    ) -> Point3<f64> {
        let c = Cluster::from_frames(cluster.to_vec(), frames).unwrap_or_else(|| panic!());
        c.pose(&frames[f]).unwrap_or_else(|| panic!()) * local
    }

    /// A hip's star arc: flexion, abduction and circumduction, ±30°.
    fn star(f: usize) -> Rotation3<f64> {
        let t = f as f64 * 0.07;
        Rotation3::from_euler_angles(0.5 * t.sin(), 0.4 * (1.3 * t).cos(), 0.1 * t.sin())
    }

    #[test]
    fn score_finds_a_hip_centre_under_skin_noise() {
        let truth = Point3::new(0.08, -0.03, -0.09);
        let frames = trial(300, truth, star, 0.002);
        let [parent, child] = poses(&frames);
        let centre =
            score(&parent, &child, &FunctionalConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        // Compare in the world of a frame, where the cluster's own frame
        // does not matter.
        for f in [0, 150, 299] {
            let found = in_world(&frames, f, &[0, 1, 2, 3], &centre.in_parent);
            let true_world = parent_pose(f) * truth;
            assert!(
                (found - true_world).norm() < 0.004,
                "frame {f}: {found} vs {true_world}"
            );
        }
        assert!(centre.sigma_m < 0.003, "{}", centre.sigma_m);
        assert!(centre.rms_m < 0.01 && centre.frames == 300);
    }

    #[test]
    fn sara_finds_a_knee_axis_and_score_refuses_it() {
        let truth = Point3::new(0.02, 0.01, -0.35);
        let hinge = Unit::new_normalize(Vector3::new(1.0, 0.2, 0.0));
        let flex =
            |f: usize| Rotation3::from_axis_angle(&hinge, 0.8 + 0.7 * (f as f64 * 0.09).sin());
        let frames = trial(200, truth, flex, 0.001);
        let [parent, child] = poses(&frames);
        let config = FunctionalConfig::default();
        let axis = sara(&parent, &child, &config).unwrap_or_else(|e| panic!("{e}"));
        // The axis in the world of a frame: the parent's pose turns it.
        let cluster = Cluster::from_frames(vec![0, 1, 2, 3], &frames).unwrap_or_else(|| panic!());
        let pose = cluster.pose(&frames[10]).unwrap_or_else(|| panic!());
        let found_world = pose.rotation * axis.in_parent.into_inner();
        let true_world = parent_pose(10).rotation * hinge.into_inner();
        let angle = found_world
            .dot(&true_world)
            .abs()
            .min(1.0)
            .acos()
            .to_degrees();
        assert!(angle < 1.0, "{angle}°");
        // The true centre lies on the axis found.
        let true_in_cluster = pose.inverse_transform_point(&(parent_pose(10) * truth));
        let nearest = axis.nearest_to(&true_in_cluster);
        assert!(
            (nearest - true_in_cluster).norm() < 0.003,
            "{nearest} vs {true_in_cluster}"
        );
        assert!(matches!(
            score(&parent, &child, &config),
            Err(FunctionalError::TooLittleMotion { .. })
        ));
        // A hip's star arc is no hinge.
        let frames = trial(300, truth, star, 0.001);
        let [parent, child] = poses(&frames);
        assert!(matches!(
            sara(&parent, &child, &config),
            Err(FunctionalError::NotAHinge { .. })
        ));
    }

    #[test]
    fn a_still_joint_and_missing_frames_are_refused() {
        let truth = Point3::new(0.0, 0.0, -0.3);
        let frames = trial(100, truth, |_| Rotation3::identity(), 0.001);
        let [parent, child] = poses(&frames);
        let config = FunctionalConfig::default();
        assert!(matches!(
            score(&parent, &child, &config),
            Err(FunctionalError::TooLittleMotion { .. })
        ));
        let none = vec![None; 100];
        assert_eq!(
            score(&parent, &none, &config),
            Err(FunctionalError::TooFewFrames {
                seen: 0,
                needed: 30
            })
        );
        // Two markers make no cluster; nor do frames that never see all.
        assert!(Cluster::from_frames(vec![0, 1], &frames).is_none());
        let mut sparse = frames.clone();
        for (f, frame) in sparse.iter_mut().enumerate() {
            frame[f % 4] = None;
        }
        assert!(Cluster::from_frames(vec![0, 1, 2, 3], &sparse).is_none());
    }

    #[test]
    fn the_model_hips_and_knees_are_found_by_name() {
        let model = BodyModel::standard();
        let set = MarkerSet::standard(&model);
        let report = functional_centres(&model, &set, &[], &FunctionalConfig::default());
        // No frames: every joint is named as failed, none found.
        assert!(report.centres.is_empty());
        assert_eq!(report.failed.len(), 4, "{:?}", report.failed);
    }
}
