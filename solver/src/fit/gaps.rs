//! Filling short marker gaps before the body fit.
//!
//! A marker hidden for a few frames (an arm across the body, a foot behind
//! the other leg) drops out of the fit and comes back. Each time it does,
//! the fitted pose moves by that marker's share of the residual, so the
//! motion jumps where the marker drops out and again where it returns.
//! Filling short gaps keeps the fit's observations the same through the
//! gap. Long gaps stay missing: there the fit does better without the
//! marker than with a guess made far from any frame that saw it.
//!
//! A gap is a run of frames in which one marker is missing (`None`, or a
//! non-finite position). It is filled only if it is at most
//! [`GapConfig::max_gap_s`] long (`n` missing frames last
//! `n / frame_rate_hz` seconds). Both methods use the same limit. Rigid
//! fill copies the marker's offset from a frame outside the gap, and skin
//! moves against bone more the farther that frame is. Besides, when three
//! other markers of the bone are seen, the fit already has the bone
//! without this one, and filling adds little except continuity. Each gap is
//! filled in two passes.
//!
//! ## 1. Rigid fill
//!
//! Frame `f` of a gap of marker `m` is filled from the other markers on the
//! same bone ([`super::markers::Marker::joint`], technical markers
//! included). We look for the reference frame `r` nearest to `f` in which
//! `m` was seen and at least [`GapConfig::rigid_min_markers`] (at least 3)
//! other markers of the bone were seen in both `r` and `f`. Only frames
//! within `max_gap` frames before or after the gap are tried, and only
//! positions from the input count (not fills). Let `x_i` be those markers'
//! positions in `r` and `y_i` in `f`, with centroids `x̄` and `ȳ`. The
//! rotation that minimises `Σ |R (x_i − x̄) − (y_i − ȳ)|²` is Kabsch's
//! (no scale):
//!
//! ```text
//! H = Σ (x_i − x̄)(y_i − ȳ)ᵀ = U Σ Vᵀ    (SVD, Σ ≥ 0)
//! d = sign det(V Uᵀ)
//! R = V diag(1, 1, d) Uᵀ                 (d on the smallest singular value)
//! t = ȳ − R x̄
//! m_f = R m_r + t
//! ```
//!
//! Without `d`, `V Uᵀ` can be a reflection. This always happens to some
//! frames when only three markers are shared: three points lie in a plane,
//! so `H` has rank 2 and the sign of its third singular vector is
//! arbitrary. The reflection would put `m` on the mirror side of that
//! plane. When the second singular value is below [`DEGENERATE_RATIO`] of
//! the first, the markers are nearly collinear and leave the rotation about
//! their line open. That reference frame is then skipped and the next
//! nearest one is tried.
//!
//! ## 2. Spline fill
//!
//! What the rigid pass left missing is filled per coordinate by the cubic
//! through two known frames on each side (the input's or rigid fills): the
//! Lagrange polynomial through times `s−2, s−1, e, e+1` of the run `s..e`.
//! Where only one frame on a side is known, fewer nodes are used (a
//! quadratic or a straight line). It reproduces cubic motion exactly. For a
//! smooth motion its error is `|x⁗|/24 · Π|t − t_i|`: about 0.1 mm in the
//! middle of a 10-frame gap at 100 Hz in a 1 Hz, 0.1 m sine. A run is filled
//! only if it has a known frame on both sides. Gaps at the start or end of
//! the take are not extrapolated. Measurement noise in the four nodes is
//! about 3× larger in the middle of a 10-frame gap.
//!
//! ## Limits
//!
//! Memory is one byte per input slot, plus the report. The rigid pass costs
//! `O(2·max_gap · k)` per missing frame (`k` markers on the bone). The spline
//! pass costs `O(1)` per missing frame. In total the work is linear in
//! frames × markers for a fixed `max_gap`.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, Vector3};

use super::markers::MarkerSet;

/// Least number of shared markers a rigid fill needs: three points fix a
/// rotation. Lower [`GapConfig::rigid_min_markers`] counts as this.
pub const MIN_RIGID_MARKERS: usize = 3;

/// Ratio of the second singular value of the rigid fill's cross-covariance
/// to the first below which the shared markers are taken as collinear.
pub const DEGENERATE_RATIO: f64 = 1e-6;

/// Settings of [`fill_gaps`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GapConfig {
    /// Longest gap filled, seconds. A gap of `n` missing frames lasts
    /// `n / frame_rate_hz`. Applies to rigid and spline fill alike. Longer
    /// gaps are left open and reported.
    pub max_gap_s: f64,
    /// Least number of other markers on the same bone, seen both in the
    /// frame being filled and in the reference frame, for a rigid fill
    /// (values below [`MIN_RIGID_MARKERS`] count as it).
    pub rigid_min_markers: usize,
}

impl Default for GapConfig {
    fn default() -> Self {
        Self {
            max_gap_s: 0.2,
            rigid_min_markers: MIN_RIGID_MARKERS,
        }
    }
}

impl GapConfig {
    /// The longest gap filled, in frames: `⌊max_gap_s · frame_rate_hz⌋`. It
    /// is 0 (nothing filled) for a non-finite or non-positive frame rate or
    /// a negative or NaN `max_gap_s`.
    #[must_use]
    pub fn max_gap_frames(&self, frame_rate_hz: f64) -> usize {
        if !(frame_rate_hz.is_finite() && frame_rate_hz > 0.0 && self.max_gap_s >= 0.0) {
            return 0;
        }
        // A hair over so that 0.2 s · 100 Hz is 20 frames however it rounds;
        // `as` saturates at usize::MAX for an infinite max_gap_s.
        (self.max_gap_s * frame_rate_hz + 1e-9).floor() as usize
    }
}

/// How a gap was filled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GapMethod {
    /// From the other markers of the bone (Kabsch).
    Rigid,
    /// By the cubic through the frames either side.
    Spline,
}

/// A run of frames of one marker that was filled by one method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FilledGap {
    /// The marker's index in the set.
    pub marker: usize,
    /// The run's first frame.
    pub first_frame: usize,
    /// Its length, frames.
    pub frames: usize,
    /// How it was filled.
    pub method: GapMethod,
}

/// What [`fill_gaps`] filled and what it left missing.
///
/// Entries are ordered by marker, then frame. One gap can give several
/// runs: rigid fill where the bone allowed and spline fill between them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct GapReport {
    /// Runs filled.
    pub filled: Vec<FilledGap>,
    /// Runs left missing: `(marker, first_frame, frames)`. These are gaps
    /// longer than the limit, runs at the start or end of the take that
    /// the rigid fill could not reach, and runs whose neighbours are no
    /// slot (a row shorter than the set).
    pub left_open: Vec<(usize, usize, usize)>,
}

impl GapReport {
    /// Frames filled in all, over all markers.
    #[must_use]
    pub fn frames_filled(&self) -> usize {
        self.filled.iter().map(|g| g.frames).sum()
    }

    /// One line per marker that had gaps, in marker order. For example:
    /// `R.Heel: 3 gaps, 14 frames filled (spline 9, rigid 5); 1 gap of 40
    /// frames left open`. Touching runs, such as rigid then spline within
    /// one gap, count as one gap. Empty when there were no gaps.
    #[must_use]
    pub fn summary(&self, set: &MarkerSet) -> String {
        let last = self
            .filled
            .iter()
            .map(|g| g.marker)
            .chain(self.left_open.iter().map(|&(m, _, _)| m))
            .max();
        let Some(last) = last else {
            return String::new();
        };
        let mut lines = Vec::new();
        for marker in 0..=last {
            let mut gaps = 0;
            let (mut rigid, mut spline) = (0, 0);
            let mut end = None;
            for g in self.filled.iter().filter(|g| g.marker == marker) {
                if end != Some(g.first_frame) {
                    gaps += 1;
                }
                end = Some(g.first_frame.saturating_add(g.frames));
                match g.method {
                    GapMethod::Rigid => rigid += g.frames,
                    GapMethod::Spline => spline += g.frames,
                }
            }
            let (open_gaps, open_frames) = self
                .left_open
                .iter()
                .filter(|&&(m, _, _)| m == marker)
                .fold((0, 0), |(n, f), &(_, _, frames)| (n + 1, f + frames));
            if gaps == 0 && open_gaps == 0 {
                continue;
            }
            let name = set
                .markers
                .get(marker)
                .map_or_else(|| format!("#{marker}"), |m| m.name.clone());
            let mut parts = Vec::new();
            if gaps > 0 {
                let methods: Vec<String> = [("spline", spline), ("rigid", rigid)]
                    .iter()
                    .filter(|(_, n)| *n > 0)
                    .map(|(label, n)| format!("{label} {n}"))
                    .collect();
                parts.push(format!(
                    "{}, {} filled ({})",
                    count(gaps, "gap"),
                    count(rigid + spline, "frame"),
                    methods.join(", ")
                ));
            }
            if open_gaps == 1 {
                parts.push(format!(
                    "1 gap of {} left open",
                    count(open_frames, "frame")
                ));
            } else if open_gaps > 1 {
                parts.push(format!(
                    "{}, {} left open",
                    count(open_gaps, "gap"),
                    count(open_frames, "frame")
                ));
            }
            lines.push(format!("{name}: {}", parts.join("; ")));
        }
        lines.join("\n")
    }
}

/// `n thing` or `n things`.
fn count(n: usize, thing: &str) -> String {
    if n == 1 {
        format!("1 {thing}")
    } else {
        format!("{n} {thing}s")
    }
}

/// What a slot holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Cell {
    /// The row is shorter than the set.
    NoSlot,
    /// Missing and not (yet) filled.
    Missing,
    /// Seen in the input.
    Seen,
    /// Filled by the rigid pass.
    Rigid,
    /// Filled by the spline pass.
    Spline,
}

impl Cell {
    /// A position to interpolate from.
    fn known(self) -> bool {
        matches!(self, Self::Seen | Self::Rigid)
    }
}

/// The state of every slot, frame-major.
struct Cells {
    cells: Vec<Cell>,
    markers: usize,
}

impl Cells {
    fn get(&self, frame: usize, marker: usize) -> Cell {
        if marker >= self.markers {
            return Cell::NoSlot;
        }
        frame
            .checked_mul(self.markers)
            .and_then(|i| i.checked_add(marker))
            .and_then(|i| self.cells.get(i))
            .copied()
            .unwrap_or(Cell::NoSlot)
    }

    fn set(&mut self, frame: usize, marker: usize, cell: Cell) {
        if marker >= self.markers {
            return;
        }
        if let Some(slot) = frame
            .checked_mul(self.markers)
            .and_then(|i| i.checked_add(marker))
            .and_then(|i| self.cells.get_mut(i))
        {
            *slot = cell;
        }
    }
}

/// The position in a slot, if any.
fn position(
    frames: &[Vec<Option<Point3<f64>>>],
    frame: usize,
    marker: usize,
) -> Option<Point3<f64>> {
    frames.get(frame)?.get(marker).copied().flatten()
}

/// Writes a filled position.
fn write(frames: &mut [Vec<Option<Point3<f64>>>], frame: usize, marker: usize, p: Point3<f64>) {
    if let Some(slot) = frames.get_mut(frame).and_then(|row| row.get_mut(marker)) {
        *slot = Some(p);
    }
}

fn is_finite(p: &Point3<f64>) -> bool {
    p.coords.iter().all(|c| c.is_finite())
}

/// Fills short gaps of `frames` in place and reports what it filled.
///
/// `frames[f][m]` is marker `m` of `set` in frame `f`, in world metres, or
/// `None` where it is missing. Frames are `1 / frame_rate_hz` seconds apart.
/// Non-finite positions count as missing: they are set to `None` and
/// filled like any other missing slot. A row shorter than the set has no
/// slot for its last markers, and those are neither filled nor reported.
/// Entries beyond the set's length are left alone. Positions seen in the
/// input are never changed. See the module doc for the method.
pub fn fill_gaps(
    set: &MarkerSet,
    frames: &mut [Vec<Option<Point3<f64>>>],
    frame_rate_hz: f64,
    config: &GapConfig,
) -> GapReport {
    let mut report = GapReport::default();
    let markers = set.markers.len();
    let frame_count = frames.len();
    if markers == 0 || frame_count == 0 {
        return report;
    }
    let max_gap = config.max_gap_frames(frame_rate_hz).min(frame_count);
    let min_shared = config.rigid_min_markers.max(MIN_RIGID_MARKERS);

    let mut cells = Cells {
        cells: vec![Cell::NoSlot; frame_count.saturating_mul(markers)],
        markers,
    };
    for (f, row) in frames.iter_mut().enumerate() {
        for (m, slot) in row.iter_mut().take(markers).enumerate() {
            if slot.is_some_and(|p| !is_finite(&p)) {
                *slot = None;
            }
            let cell = if slot.is_some() {
                Cell::Seen
            } else {
                Cell::Missing
            };
            cells.set(f, m, cell);
        }
    }

    // Marker indices grouped by bone.
    let mut by_bone: Vec<usize> = (0..markers).collect();
    by_bone.sort_by_key(|&m| set.markers.get(m).map_or(usize::MAX, |k| k.joint));
    let joint_of = |m: usize| set.markers.get(m).map_or(usize::MAX, |k| k.joint);

    for m in 0..markers {
        let joint = joint_of(m);
        let start = by_bone.partition_point(|&j| joint_of(j) < joint);
        let end = by_bone.partition_point(|&j| joint_of(j) <= joint);
        let bone = by_bone.get(start..end).unwrap_or(&[]);
        let rigid_possible = bone.len() > min_shared;

        let mut f = 0;
        while f < frame_count {
            if cells.get(f, m) != Cell::Missing {
                f += 1;
                continue;
            }
            let a = f;
            while f < frame_count && cells.get(f, m) == Cell::Missing {
                f += 1;
            }
            let gap = Gap {
                marker: m,
                first: a,
                end: f,
            };
            if gap.end - gap.first > max_gap {
                report.left_open.push((m, a, gap.end - a));
                continue;
            }
            if rigid_possible {
                for g in gap.first..gap.end {
                    if let Some(p) = rigid_fill(frames, &cells, bone, &gap, g, max_gap, min_shared)
                    {
                        write(frames, g, m, p);
                        cells.set(g, m, Cell::Rigid);
                    }
                }
            }
            spline_fill(frames, &mut cells, &gap);
            gap.report(&cells, &mut report);
        }
    }
    report
}

/// One gap of one marker: frames `first..end`.
struct Gap {
    marker: usize,
    first: usize,
    end: usize,
}

impl Gap {
    /// Appends the gap's runs, by how each frame ended up, to the report.
    fn report(&self, cells: &Cells, report: &mut GapReport) {
        let mut f = self.first;
        while f < self.end {
            let cell = cells.get(f, self.marker);
            let run_start = f;
            while f < self.end && cells.get(f, self.marker) == cell {
                f += 1;
            }
            let frames = f - run_start;
            let method = match cell {
                Cell::Rigid => GapMethod::Rigid,
                Cell::Spline => GapMethod::Spline,
                _ => {
                    report.left_open.push((self.marker, run_start, frames));
                    continue;
                }
            };
            report.filled.push(FilledGap {
                marker: self.marker,
                first_frame: run_start,
                frames,
                method,
            });
        }
    }
}

/// Marker `gap.marker` in frame `frame` of its gap, carried rigidly from
/// the nearest reference frame within `window` frames of the gap.
fn rigid_fill(
    frames: &[Vec<Option<Point3<f64>>>],
    cells: &Cells,
    bone: &[usize],
    gap: &Gap,
    frame: usize,
    window: usize,
    min_shared: usize,
) -> Option<Point3<f64>> {
    let m = gap.marker;
    let lowest = gap.first.saturating_sub(window);
    let highest = gap.end.saturating_add(window).min(frames.len());
    // Next candidates before and after the gap, walked outwards.
    let mut before = gap.first.checked_sub(1).filter(|&r| r >= lowest);
    let mut after = Some(gap.end).filter(|&r| r < highest);
    loop {
        let reference = match (before, after) {
            (None, None) => return None,
            (Some(b), Some(a)) if frame - b <= a - frame => {
                before = b.checked_sub(1).filter(|&r| r >= lowest);
                b
            }
            (Some(b), None) => {
                before = b.checked_sub(1).filter(|&r| r >= lowest);
                b
            }
            (_, Some(a)) => {
                after = Some(a + 1).filter(|&r| r < highest);
                a
            }
        };
        if cells.get(reference, m) != Cell::Seen {
            continue;
        }
        let Some(marker_in_reference) = position(frames, reference, m) else {
            continue;
        };
        let pairs = bone.iter().filter_map(|&j| {
            let both = j != m
                && cells.get(reference, j) == Cell::Seen
                && cells.get(frame, j) == Cell::Seen;
            if !both {
                return None;
            }
            Some((position(frames, reference, j)?, position(frames, frame, j)?))
        });
        if pairs.clone().count() < min_shared {
            continue;
        }
        if let Some(p) = carry_rigidly(pairs, &marker_in_reference) {
            return Some(p);
        }
    }
}

/// `point` moved by the rigid motion that best takes each pair's first
/// point to its second ([`rigid_motion`]). `None` where that is.
fn carry_rigidly<I>(pairs: I, point: &Point3<f64>) -> Option<Point3<f64>>
where
    I: Iterator<Item = (Point3<f64>, Point3<f64>)> + Clone,
{
    let carried = rigid_motion(pairs)? * point;
    is_finite(&carried).then_some(carried)
}

/// The rigid motion that best takes each pair's first point to its second
/// (Kabsch, no scale, never a reflection: the module documentation). `None`
/// for fewer than three pairs, nearly collinear ones, or non-finite values.
pub fn rigid_motion<I>(pairs: I) -> Option<Isometry3<f64>>
where
    I: Iterator<Item = (Point3<f64>, Point3<f64>)> + Clone,
{
    let (n, sum_x, sum_y) = pairs.clone().fold(
        (0_usize, Vector3::zeros(), Vector3::zeros()),
        |(n, sx, sy), (x, y)| (n + 1, sx + x.coords, sy + y.coords),
    );
    if n < MIN_RIGID_MARKERS {
        return None;
    }
    let centroid_x = sum_x / n as f64;
    let centroid_y = sum_y / n as f64;
    // H = Σ (x − x̄)(y − ȳ)ᵀ: 3×3.
    let h = pairs.fold(Matrix3::zeros(), |h, (x, y)| {
        h + (x.coords - centroid_x) * (y.coords - centroid_y).transpose()
    });
    if !h.iter().all(|v| v.is_finite()) {
        return None;
    }
    let svd = h.try_svd(true, true, f64::EPSILON, 1000)?;
    let (mut u, v_t) = (svd.u?, svd.v_t?);
    let v = v_t.transpose();
    // Make H = U Σ Vᵀ hold with Σ ≥ 0 whatever signs the SVD chose:
    // σ_i = u_iᵀ H v_i.
    let mut sigma = [0.0; 3];
    for (i, s) in sigma.iter_mut().enumerate() {
        let value = u.column(i).dot(&(h * v.column(i)));
        if value < 0.0 {
            u.column_mut(i).neg_mut();
        }
        *s = value.abs();
    }
    let smallest = if sigma[0] <= sigma[1] && sigma[0] <= sigma[2] {
        0
    } else if sigma[1] <= sigma[2] {
        1
    } else {
        2
    };
    let largest = sigma[0].max(sigma[1]).max(sigma[2]);
    let middle = sigma[0] + sigma[1] + sigma[2] - largest - sigma[smallest];
    if !(middle.is_finite() && largest.is_finite()) || middle <= DEGENERATE_RATIO * largest {
        return None;
    }
    // R = V diag(1, 1, d) Uᵀ, d = sign det(V Uᵀ) on the smallest value.
    let d = if (v * u.transpose()).determinant() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let mut rotation = Matrix3::zeros();
    for i in 0..3 {
        let sign = if i == smallest { d } else { 1.0 };
        rotation += v.column(i) * u.column(i).transpose() * sign;
    }
    let translation = centroid_y - rotation * centroid_x;
    let rotation = Rotation3::from_matrix_unchecked(rotation);
    let motion = Isometry3::from_parts(Translation3::from(translation), rotation.into());
    motion
        .to_homogeneous()
        .iter()
        .all(|v| v.is_finite())
        .then_some(motion)
}

/// Fills each run of `gap` still missing by the cubic through the two known
/// frames either side (fewer where fewer are known). Runs without a known
/// frame on both sides stay missing.
fn spline_fill(frames: &mut [Vec<Option<Point3<f64>>>], cells: &mut Cells, gap: &Gap) {
    let m = gap.marker;
    let mut f = gap.first;
    while f < gap.end {
        if cells.get(f, m) != Cell::Missing {
            f += 1;
            continue;
        }
        let s = f;
        while f < gap.end && cells.get(f, m) == Cell::Missing {
            f += 1;
        }
        let e = f;
        // Nodes: up to two known frames each side, next to the run.
        let mut nodes = [(0.0, Vector3::zeros()); 4];
        let mut count = 0;
        let candidates = [
            s.checked_sub(2),
            s.checked_sub(1),
            Some(e),
            e.checked_add(1),
        ];
        let inner = [false, true, true, false];
        let mut both_sides = true;
        for (candidate, needed) in candidates.into_iter().zip(inner) {
            let node = candidate
                .filter(|&r| cells.get(r, m).known())
                .and_then(|r| {
                    let p = position(frames, r, m)?;
                    Some((r as f64, p.coords))
                });
            match (node, nodes.get_mut(count)) {
                (Some(node), Some(slot)) => {
                    *slot = node;
                    count += 1;
                }
                (None, _) if needed => both_sides = false,
                _ => {}
            }
        }
        if !both_sides {
            continue;
        }
        let nodes = nodes.get(..count).unwrap_or(&[]);
        for g in s..e {
            let p = Point3::from(lagrange(nodes, g as f64));
            if is_finite(&p) {
                write(frames, g, m, p);
                cells.set(g, m, Cell::Spline);
            }
        }
    }
}

/// The polynomial through `nodes` (time, value) at time `t`.
fn lagrange(nodes: &[(f64, Vector3<f64>)], t: f64) -> Vector3<f64> {
    let mut value = Vector3::zeros();
    for (i, &(t_i, p_i)) in nodes.iter().enumerate() {
        let mut weight = 1.0;
        for (j, &(t_j, _)) in nodes.iter().enumerate() {
            if i != j {
                weight *= (t - t_j) / (t_i - t_j);
            }
        }
        value += p_i * weight;
    }
    value
}

#[cfg(test)]
#[allow(
    clippy::needless_range_loop,
    reason = "the tests index input, truth and fills by the same frame number"
)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use nalgebra::{Rotation3, Unit};
    use rand::{Rng, SeedableRng, rngs::SmallRng};

    use super::super::markers::Marker;
    use super::*;

    const RATE_HZ: f64 = 100.0;

    /// Markers named `M0…`, on the given joints.
    fn set_on(joints: &[usize]) -> MarkerSet {
        MarkerSet {
            markers: joints
                .iter()
                .enumerate()
                .map(|(i, &joint)| Marker::new(&format!("M{i}"), joint, Point3::origin()))
                .collect(),
        }
    }

    /// Bone pose at frame `f`: turning about a wandering axis and moving.
    fn bone_pose(f: usize, phase: f64) -> (Rotation3<f64>, Vector3<f64>) {
        let t = f as f64 / RATE_HZ;
        let axis = Unit::new_normalize(Vector3::new(
            (1.3 * t + phase).sin(),
            (0.7 * t).cos(),
            0.5 + 0.2 * (2.1 * t).sin(),
        ));
        let rotation = Rotation3::from_axis_angle(&axis, 0.4 + 2.5 * t + phase);
        let translation = Vector3::new(0.3 * t, 0.1 * (3.0 * t).sin(), 1.0 + 0.05 * t);
        (rotation, translation)
    }

    /// Frames of markers rigidly fixed at `locals` on bones `joints`.
    fn rigid_take(
        joints: &[usize],
        locals: &[Vector3<f64>],
        frames: usize,
    ) -> Vec<Vec<Option<Point3<f64>>>> {
        (0..frames)
            .map(|f| {
                joints
                    .iter()
                    .zip(locals)
                    .map(|(&joint, local)| {
                        let (r, t) = bone_pose(f, joint as f64);
                        Some(Point3::from(r * local + t))
                    })
                    .collect()
            })
            .collect()
    }

    fn four_locals() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.05, 0.0, 0.0),
            Vector3::new(0.0, 0.06, 0.01),
            Vector3::new(-0.04, -0.02, 0.03),
            Vector3::new(0.01, 0.02, -0.07),
        ]
    }

    fn error_m(a: Option<Point3<f64>>, b: Option<Point3<f64>>) -> f64 {
        (a.expect("filled") - b.expect("truth")).norm()
    }

    #[test]
    fn rigid_fill_recovers_a_moving_bone() {
        let joints = [2, 2, 2, 2];
        let set = set_on(&joints);
        let truth = rigid_take(&joints, &four_locals(), 100);
        let mut frames = truth.clone();
        let holes = [(0, 30..36), (1, 50..53), (3, 70..71), (2, 90..100)];
        for (m, range) in holes.clone() {
            for f in range {
                frames[f][m] = None;
            }
        }
        let report = fill_gaps(&set, &mut frames, RATE_HZ, &GapConfig::default());
        // Three shared markers each time: coplanar, so this also exercises
        // the reflection fix.
        for (m, range) in holes {
            for f in range {
                assert!(
                    error_m(frames[f][m], truth[f][m]) < 1e-9,
                    "marker {m} frame {f}"
                );
            }
        }
        let rigid = |marker, first_frame, frames| FilledGap {
            marker,
            first_frame,
            frames,
            method: GapMethod::Rigid,
        };
        assert_eq!(
            report.filled,
            vec![
                rigid(0, 30, 6),
                rigid(1, 50, 3),
                rigid(2, 90, 10),
                rigid(3, 70, 1)
            ]
        );
        assert!(report.left_open.is_empty());
        assert_eq!(report.frames_filled(), 20);
    }

    #[test]
    fn kabsch_never_reflects() {
        // Three coplanar markers (rank-2 H) through many rotations, and the
        // point to carry off their plane.
        let x = [
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(0.0, 0.1, 0.0),
            Point3::new(-0.1, -0.05, 0.0),
        ];
        let off_plane = Point3::new(0.02, 0.01, 0.08);
        for k in 0..200 {
            let (r, t) = bone_pose(k * 7, k as f64 * 0.37);
            let y: Vec<Point3<f64>> = x.iter().map(|p| r * p + t).collect();
            let pairs = x.iter().copied().zip(y.iter().copied());
            let carried = carry_rigidly(pairs, &off_plane).expect("rigid");
            assert!((carried - (r * off_plane + t)).norm() < 1e-12, "pose {k}");
        }
    }

    #[test]
    fn kabsch_rejects_collinear_markers() {
        let x = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(0.2, 0.0, 0.0),
        ];
        let pairs = x.iter().map(|p| (*p, *p + Vector3::new(0.0, 0.0, 1.0)));
        assert_eq!(carry_rigidly(pairs, &Point3::new(0.0, 1.0, 0.0)), None);
        let two = x.iter().take(2).map(|p| (*p, *p));
        assert_eq!(carry_rigidly(two, &Point3::origin()), None);
    }

    /// A 1 Hz, 0.1 m sine (and a slower cosine) at 100 Hz.
    fn sine(f: usize) -> Point3<f64> {
        let t = f as f64 / RATE_HZ;
        let tau = std::f64::consts::TAU;
        Point3::new(
            0.1 * (tau * t).sin(),
            0.05 * (0.5 * tau * t).cos(),
            1.0 + 0.1 * (tau * t + 1.0).sin(),
        )
    }

    #[test]
    fn spline_fill_follows_a_smooth_motion() {
        // A marker alone on its bone: only the spline can fill it.
        let set = set_on(&[0, 1]);
        let truth: Vec<Vec<Option<Point3<f64>>>> = (0..100)
            .map(|f| vec![Some(sine(f)), Some(sine(f + 7))])
            .collect();
        let mut frames = truth.clone();
        // 10 frames where the sine is steepest (t ≈ 0.5 s) and one where it
        // turns (t ≈ 0.25 s).
        for f in (45..55).chain(20..30) {
            frames[f][0] = None;
        }
        let report = fill_gaps(&set, &mut frames, RATE_HZ, &GapConfig::default());
        let worst = (20..30)
            .chain(45..55)
            .map(|f| error_m(frames[f][0], truth[f][0]))
            .fold(0.0, f64::max);
        // The bound |x⁗|/24 · Π|t − t_i| is 0.09 mm for the 0.1 m, 1 Hz axis.
        assert!(worst < 0.2e-3, "worst {worst} m");
        assert_eq!(report.filled.len(), 2);
        assert!(
            report
                .filled
                .iter()
                .all(|g| g.method == GapMethod::Spline && g.frames == 10)
        );
    }

    #[test]
    fn spline_fill_is_exact_for_cubic_motion() {
        let cubic = |f: usize| {
            let t = f as f64 / RATE_HZ;
            Point3::new(t * t * t - t, 0.5 * t * t, 2.0 - t)
        };
        let set = set_on(&[0]);
        let mut frames: Vec<Vec<Option<Point3<f64>>>> =
            (0..40).map(|f| vec![Some(cubic(f))]).collect();
        // A full cubic, and a gap with one node on the left (a quadratic:
        // not exact for t³, only filled).
        for f in (10..20).chain(1..3) {
            frames[f][0] = None;
        }
        let report = fill_gaps(&set, &mut frames, RATE_HZ, &GapConfig::default());
        for f in 10..20 {
            assert!(error_m(frames[f][0], Some(cubic(f))) < 1e-12, "frame {f}");
        }
        assert!(frames[1][0].is_some() && frames[2][0].is_some());
        assert_eq!(report.frames_filled(), 12);
    }

    #[test]
    fn long_gaps_stay_open() {
        // Marker 0 alone on its bone, marker 1 with three partners.
        let joints = [0, 1, 1, 1, 1];
        let set = set_on(&joints);
        let mut locals = four_locals();
        locals.insert(0, Vector3::new(0.0, 0.0, 0.1));
        let mut frames = rigid_take(&joints, &locals, 100);
        // 0.2 s at 100 Hz is 20 frames: 20 is filled, 21 is not, whatever
        // the method.
        for f in 10..31 {
            frames[f][0] = None;
            frames[f][1] = None;
        }
        for f in 50..70 {
            frames[f][0] = None;
            frames[f][1] = None;
        }
        let report = fill_gaps(&set, &mut frames, RATE_HZ, &GapConfig::default());
        assert_eq!(report.left_open, vec![(0, 10, 21), (1, 10, 21)]);
        assert!((10..31).all(|f| frames[f][0].is_none() && frames[f][1].is_none()));
        assert!((50..70).all(|f| frames[f][0].is_some() && frames[f][1].is_some()));
        let methods: Vec<(usize, GapMethod)> =
            report.filled.iter().map(|g| (g.marker, g.method)).collect();
        assert_eq!(methods, vec![(0, GapMethod::Spline), (1, GapMethod::Rigid)]);
        assert_eq!(
            report.summary(&set),
            "M0: 1 gap, 20 frames filled (spline 20); 1 gap of 21 frames left open\n\
             M1: 1 gap, 20 frames filled (rigid 20); 1 gap of 21 frames left open"
        );
    }

    #[test]
    fn start_and_end_gaps_are_not_extrapolated() {
        let set = set_on(&[0]);
        let mut frames: Vec<Vec<Option<Point3<f64>>>> =
            (0..50).map(|f| vec![Some(sine(f))]).collect();
        for f in (0..5).chain(45..50) {
            frames[f][0] = None;
        }
        let report = fill_gaps(&set, &mut frames, RATE_HZ, &GapConfig::default());
        assert!(report.filled.is_empty());
        assert_eq!(report.left_open, vec![(0, 0, 5), (0, 45, 5)]);
        assert!((0..5).chain(45..50).all(|f| frames[f][0].is_none()));
        assert_eq!(report.summary(&set), "M0: 2 gaps, 10 frames left open");
    }

    #[test]
    fn rigid_fill_reaches_the_ends_of_the_take() {
        // The other markers fix the bone even where this one never was.
        let joints = [0, 0, 0, 0];
        let set = set_on(&joints);
        let truth = rigid_take(&joints, &four_locals(), 60);
        let mut frames = truth.clone();
        for f in (0..4).chain(55..60) {
            frames[f][0] = None;
        }
        // Frames 2 and 3 also lose a partner: below three shared markers,
        // so the spline takes them, between rigid fill and the seen frames.
        frames[2][1] = None;
        frames[3][1] = None;
        let report = fill_gaps(&set, &mut frames, RATE_HZ, &GapConfig::default());
        for f in (0..2).chain(55..60) {
            assert!(error_m(frames[f][0], truth[f][0]) < 1e-9, "frame {f}");
        }
        let runs: Vec<(usize, usize, GapMethod)> = report
            .filled
            .iter()
            .filter(|g| g.marker == 0)
            .map(|g| (g.first_frame, g.frames, g.method))
            .collect();
        assert_eq!(
            runs,
            vec![
                (0, 2, GapMethod::Rigid),
                (2, 2, GapMethod::Spline),
                (55, 5, GapMethod::Rigid)
            ]
        );
        assert!(
            report
                .summary(&set)
                .starts_with("M0: 2 gaps, 9 frames filled (spline 2, rigid 7)")
        );
    }

    #[test]
    fn nan_counts_as_missing() {
        let set = set_on(&[0]);
        let mut frames: Vec<Vec<Option<Point3<f64>>>> =
            (0..20).map(|f| vec![Some(sine(f))]).collect();
        frames[8][0] = Some(Point3::new(f64::NAN, 0.0, 0.0));
        frames[9][0] = Some(Point3::new(0.0, f64::INFINITY, 0.0));
        let report = fill_gaps(&set, &mut frames, RATE_HZ, &GapConfig::default());
        assert_eq!(report.frames_filled(), 2);
        assert!(error_m(frames[8][0], Some(sine(8))) < 1e-4);
    }

    #[test]
    fn garbage_does_not_panic() {
        let set = set_on(&[0, 0, 0, 0, 1]);
        let empty = MarkerSet {
            markers: Vec::new(),
        };
        let config = GapConfig::default();
        assert_eq!(
            fill_gaps(&set, &mut [], RATE_HZ, &config),
            GapReport::default()
        );
        let mut rows = vec![vec![Some(Point3::origin()); 3]; 4];
        assert_eq!(
            fill_gaps(&empty, &mut rows, RATE_HZ, &config),
            GapReport::default()
        );

        let nasty = [
            f64::NAN,
            f64::INFINITY,
            -f64::INFINITY,
            1e300,
            -1e300,
            0.0,
            1e-300,
        ];
        let mut rng = SmallRng::seed_from_u64(25);
        for _ in 0..300 {
            let count = rng.random_range(0..30);
            let mut frames: Vec<Vec<Option<Point3<f64>>>> = (0..count)
                .map(|_| {
                    let len = rng.random_range(0..8);
                    (0..len)
                        .map(|_| {
                            rng.random_bool(0.7).then(|| {
                                let mut c = || {
                                    if rng.random_bool(0.2) {
                                        nasty[rng.random_range(0..nasty.len())]
                                    } else {
                                        rng.random_range(-1.0..1.0)
                                    }
                                };
                                Point3::new(c(), c(), c())
                            })
                        })
                        .collect()
                })
                .collect();
            let rate = [RATE_HZ, 0.0, -5.0, f64::NAN, f64::INFINITY, 1e300][rng.random_range(0..6)];
            let config = GapConfig {
                max_gap_s: [0.2, f64::NAN, -1.0, f64::INFINITY, 1e300][rng.random_range(0..5)],
                rigid_min_markers: [0, 1, 3, usize::MAX][rng.random_range(0..4)],
            };
            let report = fill_gaps(&set, &mut frames, rate, &config);
            let _ = report.summary(&set);
            for row in &frames {
                for p in row.iter().take(set.markers.len()).flatten() {
                    assert!(is_finite(p));
                }
            }
        }
    }

    #[test]
    fn max_gap_frames_rounds_and_guards() {
        let config = GapConfig::default();
        assert_eq!(config.max_gap_frames(100.0), 20);
        assert_eq!(config.max_gap_frames(60.0), 12);
        assert_eq!(config.max_gap_frames(0.0), 0);
        assert_eq!(config.max_gap_frames(f64::NAN), 0);
        assert_eq!(config.max_gap_frames(-100.0), 0);
        let negative = GapConfig {
            max_gap_s: -0.2,
            ..config
        };
        assert_eq!(negative.max_gap_frames(-100.0), 0);
        let forever = GapConfig {
            max_gap_s: f64::INFINITY,
            ..config
        };
        assert_eq!(forever.max_gap_frames(100.0), usize::MAX);
    }

    /// Random rigid takes with random holes: the report accounts for every
    /// missing slot exactly once, seen positions never change, fills stay
    /// within the limit and rigid fills are exact.
    #[test]
    fn random_takes_are_accounted_for() {
        let mut rng = SmallRng::seed_from_u64(6);
        for case in 0..200 {
            let markers = rng.random_range(1..9);
            let joints: Vec<usize> = (0..markers).map(|_| rng.random_range(0..3)).collect();
            let locals: Vec<Vector3<f64>> = (0..markers)
                .map(|_| {
                    Vector3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                    )
                })
                .collect();
            let set = set_on(&joints);
            let count = rng.random_range(0..80);
            let truth = rigid_take(&joints, &locals, count);
            let mut frames = truth.clone();
            for row in &mut frames {
                for slot in row.iter_mut() {
                    if rng.random_bool(0.15) {
                        *slot = None;
                    }
                }
                if rng.random_bool(0.05) {
                    row.truncate(rng.random_range(0..markers));
                }
            }
            // Some long holes.
            for _ in 0..rng.random_range(0..3) {
                let m = rng.random_range(0..markers);
                let start = rng.random_range(0..count.max(1));
                for row in frames.iter_mut().skip(start).take(rng.random_range(0..30)) {
                    if let Some(slot) = row.get_mut(m) {
                        *slot = None;
                    }
                }
            }
            let input = frames.clone();
            let config = GapConfig {
                max_gap_s: rng.random_range(0.0..0.3),
                rigid_min_markers: rng.random_range(0..5),
            };
            let max_gap = config.max_gap_frames(RATE_HZ);
            let report = fill_gaps(&set, &mut frames, RATE_HZ, &config);

            let mut accounted = vec![vec![0_u32; markers]; count];
            for g in &report.filled {
                assert!(g.frames > 0 && g.frames <= max_gap, "case {case}: {g:?}");
                for f in g.first_frame..g.first_frame + g.frames {
                    accounted[f][g.marker] += 1;
                    let filled = frames[f][g.marker];
                    assert!(filled.is_some_and(|p| is_finite(&p)), "case {case}");
                    if g.method == GapMethod::Rigid {
                        assert!(
                            error_m(filled, truth[f][g.marker]) < 1e-6,
                            "case {case} frame {f}"
                        );
                    }
                }
            }
            for &(m, first, n) in &report.left_open {
                assert!(n > 0, "case {case}");
                for f in first..first + n {
                    accounted[f][m] += 1;
                    assert!(frames[f][m].is_none(), "case {case}");
                }
            }
            for f in 0..count {
                assert_eq!(frames[f].len(), input[f].len());
                for (m, slot) in input[f].iter().enumerate() {
                    match slot {
                        Some(p) => {
                            assert_eq!(frames[f][m], Some(*p), "case {case}");
                            assert_eq!(accounted[f][m], 0, "case {case}");
                        }
                        None => assert_eq!(accounted[f][m], 1, "case {case} frame {f} marker {m}"),
                    }
                }
            }
        }
    }
}
