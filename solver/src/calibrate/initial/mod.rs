//! Initial approximations of every camera from every correspondence: the
//! wand's ends and the tie points together (the tie points give geometry,
//! the wand the scale).
//!
//! ## Working coordinates
//!
//! With known interior orientations every observation is mapped to ideal
//! normalised coordinates `(X/Z, Y/Z)` (affinity and distortion removed), so
//! the epipolar geometry is an essential matrix and the resection a pose.
//! Without them the coordinates stay pixels: the epipolar geometry is a
//! fundamental matrix and the principal distance is searched for.
//!
//! ## Correspondence items
//!
//! RANSAC samples *items*: a tie point (one correspondence) or a frame's two
//! ends (two). Where the ends' labels are unknown (targets detected in a
//! capture), an item is scored by the better of its two pairings and a
//! sample tries every pairing of the frames it holds; labelled ends (a wand
//! CSV's `pt1`, `pt2`) are taken as given — a mislabelled view is an
//! outlier like any other. Samples stop when the standard bound
//! `log(1 − 0.999) / log(1 − wᵐ)` (inlier share `w`, sample size `m`) is
//! met.
//!
//! ## The chain
//!
//! 1. **View graph**: camera pairs ranked by their shared correspondences
//!    times the share of the image they cover (an 8 × 6 grid, the smaller of
//!    the two views).
//! 2. **Starting pair**: the epipolar geometry by RANSAC (threshold from the
//!    a-priori image σ), refused when planar (a homography explains it as
//!    well), when under half the correspondences fit, or when the median
//!    angle between the inliers' rays is under [`MIN_PARALLAX_RAD`]; else the
//!    essential matrix's relative orientation, baseline 1.
//! 3. **Resection** of the camera that sees most triangulated points (tie
//!    points and wand ends) by RANSAC over the DLT, refined by Gauss–Newton
//!    on its pose with Huber weights; then every point is triangulated again
//!    (a view far off is left out while three or more remain).
//! 4. **Scale**: the median length of the triangulated wand positions made
//!    the wand's.
//!
//! A starting pair that fails at any step hands over to the next one in the
//! graph's order; when every pair fails, the error lists what each had.

mod ransac;
mod resection;

use std::fmt::Write as _;

use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use rand::rngs::SmallRng;

use super::frames::{
    Reconstructed, UsableFrame, camera_with, golden_section, is_planar, reprojection_px,
    triangulate_frames,
};
use super::input::ImageSize;
use crate::camera::{Camera, Interior, WorldFromCamera};
use crate::orient::{
    decompose_essential, fundamental_eight_point, intrinsic_matrix, sampson_px2,
    triangulate_normalised,
};
pub(super) use ransac::PairFailure;
use ransac::Pixels;
use ransac::{Correspondences, Estimator, Item, PairFailures, PairItems, RansacFit, ransac};
use resection::{refine_pose, resected_camera, robust_triangulation};

/// Fewest correspondences a starting pair must share.
pub(super) const MIN_PAIR_CORRESPONDENCES: usize = 16;
/// Fewest correspondences a resection must fit.
const MIN_RESECTION_POINTS: usize = 12;
/// Smallest median angle between a starting pair's rays, radians (1°).
pub(super) const MIN_PARALLAX_RAD: f64 = 0.017_453_292_519_943_295;
/// Without known interiors the distortion is not yet modelled: it bends the
/// epipolar lines by up to this fraction of the image diagonal (a `k₁` of
/// 0.15 at a 0.75 normalised radius), so the thresholds are at least this.
const UNMODELLED_DISTORTION_FRACTION: f64 = 0.004;
/// The principal distance search, image widths.
const MIN_RELATIVE_C: f64 = 0.3;
const MAX_RELATIVE_C: f64 = 4.0;
/// Wand positions the principal distance search scores, at most.
const SEARCH_FRAMES: usize = 120;
/// Wand positions a starting pair needs to search the principal distance by
/// the wand's constancy; with fewer the essential matrix's singular values
/// decide.
const MIN_SEARCH_FRAMES: usize = 8;

/// What the chain starts from.
pub(super) struct Setup<'a> {
    /// The cameras' names and image sizes.
    pub sizes: &'a [ImageSize],
    /// The frames two or more cameras see.
    pub frames: &'a [UsableFrame],
    /// Whether the frames' ends carry the same labels in every view.
    pub labelled: bool,
    /// Per tie point, per camera its image position.
    pub tie_points: &'a [Vec<Option<Point2<f64>>>],
    /// Known interior orientations.
    pub known: Option<&'a [Interior]>,
    /// Inlier threshold, pixels.
    pub threshold_px: f64,
    /// Most RANSAC samples.
    pub ransac_samples: usize,
    /// The wand's length, metres.
    pub bar_length_m: f64,
}

/// The initial approximations.
pub(super) struct Initial {
    /// Every camera, scaled to the wand's length.
    pub cameras: Vec<Camera>,
    /// Per usable frame: its ends (where triangulated) and its views in
    /// that order.
    pub frames: Vec<Reconstructed>,
    /// Per tie point its position, where triangulated.
    pub tie_points: Vec<Option<Point3<f64>>>,
    /// How they were found, in words.
    pub description: String,
}

/// The chain of the module documentation: from the best starting pair that
/// works, every camera; per starting pair tried and failed, its names and
/// why.
pub(super) fn initialise(setup: &Setup<'_>, rng: &mut SmallRng) -> Result<Initial, PairFailures> {
    let mut failures = Vec::new();
    for (a, b) in setup.ranked_pairs() {
        match setup.start_from(a, b, rng) {
            Ok(initial) => return Ok(initial),
            Err(failure) => failures.push(((a, b), failure)),
        }
    }
    Err(failures)
}

impl Setup<'_> {
    fn camera_count(&self) -> usize {
        self.sizes.len()
    }

    fn name(&self, camera: usize) -> &str {
        &self.sizes[camera].name
    }

    /// An observation in working coordinates.
    fn work(&self, camera: usize, uv: &Pixels) -> Option<Point2<f64>> {
        match self.known {
            Some(known) => known[camera].normalised_from_image(uv),
            None => Some(*uv),
        }
    }

    /// Pixels of one working unit at camera `camera` (its principal
    /// distance with known interiors, else 1).
    fn unit_px(&self, camera: usize) -> f64 {
        self.known
            .map_or(1.0, |known| known[camera].principal_distance_px)
    }

    /// The threshold in pixels, widened where the distortion is not
    /// modelled yet.
    fn working_threshold_px(&self, camera: usize) -> f64 {
        if self.known.is_some() {
            return self.threshold_px;
        }
        let size = &self.sizes[camera];
        let diagonal = f64::from(size.width_px).hypot(f64::from(size.height_px));
        self.threshold_px
            .max(UNMODELLED_DISTORTION_FRACTION * diagonal)
    }

    /// The correspondences of cameras `a` and `b` (working coordinates),
    /// with the pixel positions they came from.
    fn pair_items(&self, a: usize, b: usize) -> PairItems {
        let mut items = Vec::new();
        let mut pixels = Vec::new();
        for frame in self.frames {
            let (Some(va), Some(vb)) = (frame.views[a], frame.views[b]) else {
                continue;
            };
            let work =
                |c: usize, v: [Pixels; 2]| Some([self.work(c, &v[0])?, self.work(c, &v[1])?]);
            if let (Some(wa), Some(wb)) = (work(a, va), work(b, vb)) {
                items.push(Item::Ends(wa, wb, self.labelled));
                pixels.extend([[va[0], vb[0]], [va[1], vb[1]]]);
            }
        }
        for views in self.tie_points {
            let (Some(pa), Some(pb)) = (views[a], views[b]) else {
                continue;
            };
            if let (Some(wa), Some(wb)) = (self.work(a, &pa), self.work(b, &pb)) {
                items.push(Item::Point(wa, wb));
                pixels.push([pa, pb]);
            }
        }
        (items, pixels)
    }

    /// Camera pairs, best first: shared correspondences times the smaller
    /// share of the image they cover.
    fn ranked_pairs(&self) -> Vec<(usize, usize)> {
        let n = self.camera_count();
        let mut ranked = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                let (items, pixels) = self.pair_items(a, b);
                let count: usize = items.iter().map(Item::size).sum();
                let coverage =
                    |side: usize, size: &ImageSize| coverage(pixels.iter().map(|p| p[side]), size);
                let spread = coverage(0, &self.sizes[a]).min(coverage(1, &self.sizes[b]));
                ranked.push(((a, b), count as f64 * spread, count));
            }
        }
        ranked.sort_by(|x, y| y.1.total_cmp(&x.1).then(y.2.cmp(&x.2)));
        ranked.into_iter().map(|(pair, _, _)| pair).collect()
    }

    /// The whole chain from the pair `(a, b)`.
    fn start_from(&self, a: usize, b: usize, rng: &mut SmallRng) -> Result<Initial, PairFailure> {
        let (items, _) = self.pair_items(a, b);
        let total: usize = items.iter().map(Item::size).sum();
        let frames_shared = items.iter().filter(|i| matches!(i, Item::Ends(..))).count();
        let counts = format!(
            "{total} shared correspondences ({frames_shared} wand frames, {} tie points)",
            items.len() - frames_shared
        );
        if total < MIN_PAIR_CORRESPONDENCES {
            return Err(PairFailure::TooFew(total));
        }
        let (pair, pair_description) =
            self.relative_orientation(a, b, &items, rng)
                .map_err(|failure| match failure {
                    PairFailure::Other(reason) => PairFailure::Other(format!("{counts}: {reason}")),
                    other => other,
                })?;
        let mut description = format!(
            "relative orientation of {} and {} from {counts}: {pair_description}",
            self.name(a),
            self.name(b)
        );
        let mut state = State::new(self);
        state.cameras[a] = Some(pair[0].clone());
        state.cameras[b] = Some(pair[1].clone());
        state.triangulate(self);
        while let Some(next) = state.next_camera(self) {
            match state.resect(self, next, rng) {
                Ok((camera, inliers, candidates)) => {
                    let _ = write!(
                        description,
                        "; {} resected from {inliers} of {candidates} correspondences",
                        self.name(next)
                    );
                    state.cameras[next] = Some(camera);
                    state.triangulate(self);
                }
                Err(reason) => {
                    return Err(PairFailure::Other(format!(
                        "{counts}; then {}: {reason}",
                        self.name(next)
                    )));
                }
            }
        }
        if let Some(unseen) = (0..self.camera_count()).find(|&c| state.cameras[c].is_none()) {
            return Err(PairFailure::Other(format!(
                "{counts}; {} shares no triangulated point with the others",
                self.name(unseen)
            )));
        }
        let scale = state.scale(self).ok_or_else(|| {
            PairFailure::Other(format!(
                "{counts}; no wand position was triangulated in two calibrated views, so the scale is undefined"
            ))
        })?;
        let _ = write!(description, "; scale from {} wand positions", scale.1);
        Ok(state.into_initial(scale.0, description))
    }

    /// The starting pair's cameras (the first at the origin, baseline 1).
    fn relative_orientation(
        &self,
        a: usize,
        b: usize,
        items: &[Item<Point2<f64>, Point2<f64>>],
        rng: &mut SmallRng,
    ) -> Result<([Camera; 2], String), PairFailure> {
        let unit = (self.unit_px(a) * self.unit_px(b)).sqrt();
        let threshold = self
            .working_threshold_px(a)
            .max(self.working_threshold_px(b))
            / unit;
        let essential = self.known.is_some();
        let fit = |pairs: &[(Point2<f64>, Point2<f64>)]| {
            let f = fundamental_eight_point(pairs)?;
            Some(if essential { closest_essential(&f) } else { f })
        };
        let error =
            |m: &Matrix3<f64>, p: &Point2<f64>, q: &Point2<f64>| sampson_px2(m, p, q).sqrt();
        let estimator = Estimator {
            minimal: 8,
            fit: &fit,
            error: &error,
            threshold,
            max_samples: self.ransac_samples,
        };
        let total: usize = items.iter().map(Item::size).sum();
        let Some(found) = ransac(items, &estimator, rng) else {
            return Err(PairFailure::Other("no epipolar geometry fits them".into()));
        };
        if found.inlier_pairs * 2 < total {
            return Err(PairFailure::Other(format!(
                "only {} fit one epipolar geometry within {:.1} px",
                found.inlier_pairs,
                threshold * unit
            )));
        }
        let pairs = found.pairs(items);
        if is_planar(&pairs, &found.model, unit) {
            return Err(PairFailure::Planar);
        }
        // A wand moved in one plane with a handful of tie points: the few
        // points off the plane cannot carry the geometry.
        let (wand_pairs, tie_count) = split_by_kind(items, &found);
        if tie_count < MIN_PAIR_CORRESPONDENCES
            && wand_pairs.len() >= 8
            && is_planar(&wand_pairs, &found.model, unit)
        {
            return Err(PairFailure::Planar);
        }
        // Interiors, and the correspondences in normalised coordinates.
        let (interiors, search) = match self.known {
            Some(known) => ([known[a], known[b]], String::new()),
            None => self.search_principal_distance(a, b, &found, items)?,
        };
        let k = interiors.map(|i| intrinsic_matrix(i.principal_distance_px, &i.principal_point_px));
        let normalised: Vec<(Point2<f64>, Point2<f64>)> = if essential {
            pairs
        } else {
            pairs
                .iter()
                .filter_map(|(p, q)| {
                    Some((pinhole_normalised(&k[0], p)?, pinhole_normalised(&k[1], q)?))
                })
                .collect()
        };
        let e = if essential {
            found.model
        } else {
            closest_essential(&(k[1].transpose() * found.model * k[0]))
        };
        let Some((rotation, t, in_front)) = decompose_essential(&e, &normalised) else {
            return Err(PairFailure::Other(
                "the essential matrix does not decompose".into(),
            ));
        };
        if in_front * 10 < normalised.len() * 9 {
            return Err(PairFailure::Other(format!(
                "the relative orientation puts only {in_front} of {} points in front of both cameras",
                normalised.len()
            )));
        }
        let parallax = median_parallax(&rotation, &normalised);
        if parallax < MIN_PARALLAX_RAD {
            return Err(PairFailure::Other(format!(
                "median parallax {:.2}° (at least {:.0}° needed): the baseline is too short for the points' distance",
                parallax.to_degrees(),
                MIN_PARALLAX_RAD.to_degrees()
            )));
        }
        let first = camera_with(&self.sizes[a], interiors[0]);
        let mut second = camera_with(&self.sizes[b], interiors[1]);
        // x_b = R x_a + t: camera b's centre is −Rᵀ t, its axes Rᵀ.
        second.world_from_camera = WorldFromCamera(Isometry3::from_parts(
            Translation3::from(-(rotation.inverse() * t)),
            UnitQuaternion::from_rotation_matrix(&rotation.inverse()),
        ));
        Ok((
            [first, second],
            format!(
                "{} inliers within {:.1} px, median parallax {:.1}°{search}",
                found.inlier_pairs,
                threshold * unit,
                parallax.to_degrees()
            ),
        ))
    }

    /// Without known interiors: the principal distance (the same in image
    /// widths for both, principal points at the image centres) whose
    /// essential matrix makes the wand's length most constant, or — with
    /// too few wand positions — whose essential matrix has the most equal
    /// singular values (Mendonça and Cipolla).
    fn search_principal_distance(
        &self,
        a: usize,
        b: usize,
        found: &RansacFit<Matrix3<f64>>,
        items: &[Item<Point2<f64>, Point2<f64>>],
    ) -> Result<([Interior; 2], String), PairFailure> {
        let nominal = |c: usize, relative: f64| {
            let size = &self.sizes[c];
            Interior::pinhole(
                relative * f64::from(size.width_px),
                Point2::new(
                    (f64::from(size.width_px) - 1.0) / 2.0,
                    (f64::from(size.height_px) - 1.0) / 2.0,
                ),
            )
        };
        let bars: Vec<[(Point2<f64>, Point2<f64>); 2]> = items
            .iter()
            .zip(&found.inliers)
            .zip(&found.swaps)
            .filter(|((item, inlier), _)| **inlier && matches!(item, Item::Ends(..)))
            .map(|((item, _), swap)| {
                let mut pairs = Vec::with_capacity(2);
                item.push_pairs(*swap, &mut pairs);
                [pairs[0], pairs[1]]
            })
            .collect();
        // A spread subset scores the search: enough for the length's
        // constancy, and the cost stays flat in the sequence's length.
        let stride = bars.len().div_ceil(SEARCH_FRAMES).max(1);
        let bars: Vec<[(Point2<f64>, Point2<f64>); 2]> = bars.into_iter().step_by(stride).collect();
        let by_wand = bars.len() >= MIN_SEARCH_FRAMES;
        let f = found.model;
        let score = |relative: f64| -> f64 {
            let (ia, ib) = (nominal(a, relative), nominal(b, relative));
            let ka = intrinsic_matrix(ia.principal_distance_px, &ia.principal_point_px);
            let kb = intrinsic_matrix(ib.principal_distance_px, &ib.principal_point_px);
            let e = kb.transpose() * f * ka;
            if !by_wand {
                let s = e.svd(false, false).singular_values;
                return (s[0] - s[1]).abs() / s[0].max(f64::MIN_POSITIVE);
            }
            let e = closest_essential(&e);
            let normalised: Vec<(Point2<f64>, Point2<f64>)> = bars
                .iter()
                .flatten()
                .filter_map(|(p, q)| {
                    Some((pinhole_normalised(&ka, p)?, pinhole_normalised(&kb, q)?))
                })
                .collect();
            if normalised.len() != 2 * bars.len() {
                return f64::INFINITY;
            }
            let Some((rotation, t, _)) = decompose_essential(&e, &normalised) else {
                return f64::INFINITY;
            };
            let lengths: Vec<f64> = normalised
                .chunks_exact(2)
                .filter_map(|ends| {
                    let p = triangulate_normalised(&rotation, &t, &ends[0].0, &ends[0].1)?;
                    let q = triangulate_normalised(&rotation, &t, &ends[1].0, &ends[1].1)?;
                    Some((p - q).norm())
                })
                .collect();
            robust_spread(&lengths).unwrap_or(f64::INFINITY)
        };
        let grid: Vec<f64> = (0..=40)
            .map(|k| MIN_RELATIVE_C * (MAX_RELATIVE_C / MIN_RELATIVE_C).powf(f64::from(k) / 40.0))
            .collect();
        let scores: Vec<f64> = grid.iter().map(|&c| score(c)).collect();
        let best = (0..grid.len())
            .min_by(|&x, &y| scores[x].total_cmp(&scores[y]))
            .unwrap_or(0);
        if !scores[best].is_finite() {
            return Err(PairFailure::Other(
                "no principal distance gives a consistent relative orientation".into(),
            ));
        }
        let (low, high) = (
            grid[best.saturating_sub(1)],
            grid[(best + 1).min(grid.len() - 1)],
        );
        let relative = golden_section(low.ln(), high.ln(), |x| score(x.exp())).exp();
        let criterion = if by_wand {
            format!("wand length spread {:.2} %", score(relative) * 100.0)
        } else {
            format!(
                "essential singular values {:.2} % apart; {} wand positions too few to search by the wand",
                score(relative) * 100.0,
                bars.len()
            )
        };
        Ok((
            [nominal(a, relative), nominal(b, relative)],
            format!(
                "; principal distance {:.0} px ({relative:.2} image widths, {criterion})",
                relative * f64::from(self.sizes[a].width_px)
            ),
        ))
    }
}

/// The inlier wand ends' correspondences and the count of inlier tie points.
fn split_by_kind(
    items: &[Item<Point2<f64>, Point2<f64>>],
    found: &RansacFit<Matrix3<f64>>,
) -> (Correspondences, usize) {
    let mut wand = Vec::new();
    let mut ties = 0;
    for ((item, inlier), swap) in items.iter().zip(&found.inliers).zip(&found.swaps) {
        if !*inlier {
            continue;
        }
        match item {
            Item::Point(..) => ties += 1,
            Item::Ends(..) => item.push_pairs(*swap, &mut wand),
        }
    }
    (wand, ties)
}

/// The median relative deviation of `values` from their mean.
fn robust_spread(values: &[f64]) -> Option<f64> {
    if values.len() < 4 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    if !(mean > 0.0 && mean.is_finite()) {
        return None;
    }
    let mut deviations: Vec<f64> = values.iter().map(|l| (l / mean - 1.0).abs()).collect();
    deviations.sort_unstable_by(f64::total_cmp);
    Some(deviations[deviations.len() / 2])
}

/// `K⁻¹ (u, v, 1)` as a point.
fn pinhole_normalised(k: &Matrix3<f64>, uv: &Point2<f64>) -> Option<Point2<f64>> {
    let x = k.try_inverse()? * Vector3::new(uv.x, uv.y, 1.0);
    (x.z.abs() > f64::EPSILON).then(|| Point2::new(x.x / x.z, x.y / x.z))
}

/// The closest essential matrix (two equal singular values, one zero).
fn closest_essential(m: &Matrix3<f64>) -> Matrix3<f64> {
    let mut svd = m.svd(true, true);
    let mean = f64::midpoint(svd.singular_values[0], svd.singular_values[1]);
    svd.singular_values = Vector3::new(mean, mean, 0.0);
    svd.recompose().unwrap_or(*m)
}

/// The median angle between the two rays of each correspondence (normalised
/// coordinates, `x₂ = R x₁ + t`), radians.
fn median_parallax(rotation: &Rotation3<f64>, pairs: &[(Point2<f64>, Point2<f64>)]) -> f64 {
    let mut angles: Vec<f64> = pairs
        .iter()
        .map(|(p, q)| {
            let ray_a = Vector3::new(p.x, p.y, 1.0);
            let ray_b = rotation.inverse() * Vector3::new(q.x, q.y, 1.0);
            ray_a.angle(&ray_b)
        })
        .collect();
    if angles.is_empty() {
        return 0.0;
    }
    angles.sort_unstable_by(f64::total_cmp);
    angles[angles.len() / 2]
}

/// The share of an 8 × 6 grid over the image that `points` fall in.
pub(super) fn coverage(points: impl Iterator<Item = Pixels>, size: &ImageSize) -> f64 {
    const COLUMNS: usize = 8;
    const ROWS: usize = 6;
    let mut cells = [[false; COLUMNS]; ROWS];
    for p in points {
        let column = (p.x / f64::from(size.width_px) * COLUMNS as f64)
            .clamp(0.0, COLUMNS as f64 - 1.0) as usize;
        let row =
            (p.y / f64::from(size.height_px) * ROWS as f64).clamp(0.0, ROWS as f64 - 1.0) as usize;
        cells[row][column] = true;
    }
    cells.iter().flatten().filter(|c| **c).count() as f64 / (COLUMNS * ROWS) as f64
}

/// The reconstruction while cameras are added.
struct State {
    cameras: Vec<Option<Camera>>,
    frames: Vec<Reconstructed>,
    ties: Vec<Option<Point3<f64>>>,
}

impl State {
    fn new(setup: &Setup<'_>) -> Self {
        Self {
            cameras: vec![None; setup.camera_count()],
            frames: setup
                .frames
                .iter()
                .map(|f| Reconstructed {
                    ends: None,
                    ordered: vec![None; f.views.len()],
                })
                .collect(),
            ties: vec![None; setup.tie_points.len()],
        }
    }

    /// Triangulates every point seen by two or more placed cameras.
    fn triangulate(&mut self, setup: &Setup<'_>) {
        let drop_px = 4.0
            * (0..setup.camera_count())
                .map(|c| setup.working_threshold_px(c))
                .fold(0.0, f64::max);
        for (views, tie) in setup.tie_points.iter().zip(&mut self.ties) {
            let seen: Vec<(&Camera, Pixels)> = views
                .iter()
                .zip(&self.cameras)
                .filter_map(|(uv, camera)| Some((camera.as_ref()?, (*uv)?)))
                .collect();
            *tie = robust_triangulation(&seen, drop_px);
        }
        if setup.labelled {
            for (frame, result) in setup.frames.iter().zip(&mut self.frames) {
                let mut ends = [None, None];
                for (k, end) in ends.iter_mut().enumerate() {
                    let seen: Vec<(&Camera, Pixels)> = frame
                        .views
                        .iter()
                        .zip(&self.cameras)
                        .filter_map(|(view, camera)| Some((camera.as_ref()?, (*view)?[k])))
                        .collect();
                    *end = robust_triangulation(&seen, drop_px);
                }
                result.ends = ends[0].zip(ends[1]).map(|(p, q)| [p, q]);
                result.ordered = frame
                    .views
                    .iter()
                    .zip(&self.cameras)
                    .map(|(view, camera)| camera.as_ref().and(*view))
                    .collect();
            }
        } else {
            triangulate_frames(setup.frames, &self.cameras, &mut self.frames, drop_px / 4.0);
        }
    }

    /// The camera not yet placed that sees the most triangulated points.
    fn next_camera(&self, setup: &Setup<'_>) -> Option<usize> {
        (0..setup.camera_count())
            .filter(|&c| self.cameras[c].is_none())
            .map(|c| {
                let ties = setup
                    .tie_points
                    .iter()
                    .zip(&self.ties)
                    .filter(|(views, point)| views[c].is_some() && point.is_some())
                    .count();
                let ends = setup
                    .frames
                    .iter()
                    .zip(&self.frames)
                    .filter(|(frame, r)| frame.views[c].is_some() && r.ends.is_some())
                    .count();
                (c, ties + 2 * ends)
            })
            .filter(|(_, count)| *count > 0)
            .max_by_key(|(c, count)| (*count, std::cmp::Reverse(*c)))
            .map(|(c, _)| c)
    }

    /// Camera `c` resected from the triangulated points it sees: the camera,
    /// the correspondences it fits and those it was given.
    fn resect(
        &self,
        setup: &Setup<'_>,
        c: usize,
        rng: &mut SmallRng,
    ) -> Result<(Camera, usize, usize), String> {
        let mut items: Vec<Item<Point3<f64>, Pixels>> = Vec::new();
        for (views, point) in setup.tie_points.iter().zip(&self.ties) {
            if let (Some(uv), Some(point)) = (views[c], point) {
                items.push(Item::Point(*point, uv));
            }
        }
        for (frame, r) in setup.frames.iter().zip(&self.frames) {
            if let (Some(view), Some(ends)) = (frame.views[c], r.ends) {
                items.push(Item::Ends(ends, view, setup.labelled));
            }
        }
        let total: usize = items.iter().map(Item::size).sum();
        if total < MIN_RESECTION_POINTS {
            return Err(format!(
                "{total} triangulated points seen, fewer than the {MIN_RESECTION_POINTS} a resection needs"
            ));
        }
        let size = &setup.sizes[c];
        let known = setup.known.map(|k| k[c]);
        let fit = |matches: &[(Point3<f64>, Pixels)]| -> Option<Camera> {
            resected_camera(matches, size, known)
        };
        let error =
            |camera: &Camera, point: &Point3<f64>, uv: &Pixels| reprojection_px(camera, point, uv);
        let threshold = 4.0 * setup.working_threshold_px(c);
        let estimator = Estimator {
            minimal: 6,
            fit: &fit,
            error: &error,
            threshold,
            max_samples: setup.ransac_samples,
        };
        let Some(found) = ransac(&items, &estimator, rng) else {
            return Err(format!("no pose fits its {total} triangulated points"));
        };
        if found.inlier_pairs < MIN_RESECTION_POINTS {
            return Err(format!(
                "only {} of its {total} triangulated points fit one pose within {threshold:.1} px",
                found.inlier_pairs
            ));
        }
        let matches = found.pairs(&items);
        let camera = refine_pose(&found.model, &matches, setup.working_threshold_px(c));
        Ok((camera, found.inlier_pairs, total))
    }

    /// The factor that makes the median triangulated wand length the wand's,
    /// with the positions it came from.
    fn scale(&self, setup: &Setup<'_>) -> Option<(f64, usize)> {
        let mut lengths: Vec<f64> = self
            .frames
            .iter()
            .filter_map(|r| r.ends.map(|[p, q]| (p - q).norm()))
            .filter(|l| *l > 0.0 && l.is_finite())
            .collect();
        if lengths.is_empty() {
            return None;
        }
        lengths.sort_unstable_by(f64::total_cmp);
        let median = lengths[lengths.len() / 2];
        Some((setup.bar_length_m / median, lengths.len()))
    }

    /// Everything scaled about the first camera's origin.
    fn into_initial(self, scale: f64, description: String) -> Initial {
        let cameras = self
            .cameras
            .into_iter()
            .flatten()
            .map(|mut camera| {
                camera.world_from_camera.0.translation.vector *= scale;
                camera
            })
            .collect();
        let frames = self
            .frames
            .into_iter()
            .map(|mut r| {
                r.ends = r
                    .ends
                    .map(|ends| ends.map(|p| Point3::from(p.coords * scale)));
                r
            })
            .collect();
        let tie_points = self
            .ties
            .into_iter()
            .map(|p| p.map(|p| Point3::from(p.coords * scale)))
            .collect();
        Initial {
            cameras,
            frames,
            tie_points,
            description,
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;
    use crate::synth::field::{FieldWandSettings, field_wand};

    #[test]
    fn the_pose_refinement_recovers_a_perturbed_camera() {
        let wand = field_wand(&FieldWandSettings::default());
        let truth = &wand.cameras[1];
        let matches: Vec<(Point3<f64>, Pixels)> = wand
            .tie_points_in_world
            .iter()
            .filter_map(|p| Some((*p, truth.project(p)?)))
            .filter(|(p, _)| truth.point_in_camera(p).z > 0.3)
            .collect();
        assert!(matches.len() > 50);
        let mut start = truth.clone();
        start.world_from_camera.0.rotation *=
            UnitQuaternion::from_scaled_axis(Vector3::new(0.02, -0.01, 0.015));
        start.world_from_camera.0.translation.vector += Vector3::new(0.03, -0.02, 0.01);
        let refined = refine_pose(&start, &matches, 1.0);
        let moved = (refined.world_from_camera.centre_in_world()
            - truth.world_from_camera.centre_in_world())
        .norm();
        assert!(moved < 1e-6, "{moved} m");
    }

    #[test]
    fn ransac_finds_a_line_among_outliers_and_unknown_pairings() {
        // Items are (x, y) correspondences of y = 2 x + 1; ends of unknown
        // pairing are shuffled, a tenth are outliers.
        let mut rng = <SmallRng as rand::SeedableRng>::seed_from_u64(3);
        let mut items = Vec::new();
        for k in 0..60 {
            let x = f64::from(k) * 0.1;
            let y = 2.0 * x + 1.0 + if k % 10 == 0 { 5.0 } else { 0.0 };
            if k % 2 == 0 {
                items.push(Item::Point(x, y));
            } else {
                let x2 = x + 0.05;
                items.push(Item::Ends([x, x2], [2.0 * x2 + 1.0, y], false));
            }
        }
        let fit = |pairs: &[(f64, f64)]| -> Option<(f64, f64)> {
            let n = pairs.len() as f64;
            let (sx, sy) = pairs.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
            let (mx, my) = (sx / n, sy / n);
            let sxx: f64 = pairs.iter().map(|p| (p.0 - mx).powi(2)).sum();
            let sxy: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
            (sxx > 0.0).then(|| (sxy / sxx, my - sxy / sxx * mx))
        };
        let error = |m: &(f64, f64), x: &f64, y: &f64| (y - (m.0 * x + m.1)).abs();
        let found = ransac(
            &items,
            &Estimator {
                minimal: 2,
                fit: &fit,
                error: &error,
                threshold: 0.01,
                max_samples: 200,
            },
            &mut rng,
        )
        .expect("a line");
        assert!((found.model.0 - 2.0).abs() < 1e-9 && (found.model.1 - 1.0).abs() < 1e-9);
        // Every odd item was stored swapped; the outliers (k % 10 == 0) are all points.
        for (k, (inlier, swap)) in found.inliers.iter().zip(&found.swaps).enumerate() {
            assert_eq!(*inlier, k % 10 != 0, "item {k}");
            assert_eq!(*swap, k % 2 == 1, "item {k}");
        }
    }
}
