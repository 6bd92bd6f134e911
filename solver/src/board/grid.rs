//! The board's corners put in order: a seed cell of four X-corners grown
//! one grid position at a time where the board's homography predicts the
//! next corner, and the one complete `columns × rows` grid kept.
//!
//! - **Seed:** a corner, its nearest neighbours along each of its two edges
//!   (within [`GridConfig::max_angle_deg`] of the edge, and with an edge of
//!   their own along it), and the corner diagonally across the cell from
//!   it: four corners at grid positions `(0, 0)`, `(1, 0)`, `(0, 1)`,
//!   `(1, 1)`.
//! - **Growth:** the homography from grid positions to the image, fitted to
//!   the corners placed so far, predicts each empty position next to them;
//!   the nearest unplaced corner within [`GridConfig::max_prediction_error`]
//!   of the local spacing takes it, if one of its edges runs along the
//!   predicted grid line. Refit, repeat until nothing is added. Growing by
//!   prediction, never by the nearest corner along a line, neither skips a
//!   missed corner nor strays into clutter.
//! - **Kept:** a grid of exactly `columns × rows` positions, all filled
//!   (turned a quarter if the board lies the other way), whose homography
//!   reproduces every corner within [`GridConfig::max_homography_error`] of
//!   the median spacing (lens distortion bends a board's image by a
//!   fraction of a square; a stray corner sits a square away). Two such
//!   grids are ambiguous and give none.

use std::collections::HashMap;

use nalgebra::{Matrix3, Point2, Vector2};

use super::XCorner;
use super::zhang::homography;

/// Settings of the grid assembly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridConfig {
    /// Most angle between a link and the edge it follows, degrees.
    pub max_angle_deg: f64,
    /// Most distance of a corner from its predicted position while
    /// growing, as a fraction of the local spacing.
    pub max_prediction_error: f64,
    /// Most distance of a corner from the board's homography, as a fraction
    /// of the median distance between neighbours.
    pub max_homography_error: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            max_angle_deg: 22.0,
            max_prediction_error: 0.3,
            max_homography_error: 0.2,
        }
    }
}

/// Whether `corner` has an edge within the angle of `direction` (a unit
/// vector), either way.
fn has_edge_along(corner: &XCorner, direction: &Vector2<f64>, cos_max: f64) -> bool {
    corner
        .edges
        .iter()
        .any(|e| e.dot(direction).abs() > cos_max)
}

/// The nearest corner to `from` along `direction` (a unit vector) with an
/// edge of its own along it.
fn neighbour(
    corners: &[XCorner],
    from: usize,
    direction: &Vector2<f64>,
    cos_max: f64,
) -> Option<usize> {
    let origin = corners[from].position_px;
    corners
        .iter()
        .enumerate()
        .filter(|&(k, _)| k != from)
        .filter_map(|(k, c)| {
            let v = c.position_px - origin;
            let distance = v.norm();
            (distance > 2.0
                && v.dot(direction) > cos_max * distance
                && has_edge_along(c, direction, cos_max))
            .then_some((k, distance))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}

/// The nearest corner to `target` within `radius`, not yet used.
fn nearest(corners: &[XCorner], used: &[bool], target: &Point2<f64>, radius: f64) -> Option<usize> {
    corners
        .iter()
        .enumerate()
        .filter(|&(k, _)| !used[k])
        .map(|(k, c)| (k, (c.position_px - target).norm()))
        .filter(|&(_, d)| d <= radius)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}

fn apply(h: &Matrix3<f64>, (i, j): (i32, i32)) -> Option<Point2<f64>> {
    let x = h * nalgebra::Vector3::new(f64::from(i), f64::from(j), 1.0);
    (x.z.abs() > f64::EPSILON).then(|| Point2::new(x.x / x.z, x.y / x.z))
}

/// The seed cell at corner `a` (see the module documentation).
fn seed(
    corners: &[XCorner],
    a: usize,
    cos_max: f64,
    config: &GridConfig,
) -> Option<HashMap<(i32, i32), usize>> {
    let [e0, e1] = corners[a].edges;
    let (b, c) = (
        neighbour(corners, a, &e0, cos_max)?,
        neighbour(corners, a, &e1, cos_max)?,
    );
    let origin = corners[a].position_px;
    let (u, v) = (
        corners[b].position_px - origin,
        corners[c].position_px - origin,
    );
    let predicted = origin + u + v;
    let used = vec![false; corners.len()];
    let radius = config.max_prediction_error * u.norm().min(v.norm());
    let d = nearest(corners, &used, &predicted, radius)?;
    if [b, c].contains(&d) || d == a {
        return None;
    }
    Some(HashMap::from([
        ((0, 0), a),
        ((1, 0), b),
        ((0, 1), c),
        ((1, 1), d),
    ]))
}

/// The grid grown from `cell` (see the module documentation), or `None`
/// where it outgrows `most` positions along either axis.
fn grow(
    corners: &[XCorner],
    mut grid: HashMap<(i32, i32), usize>,
    most: i32,
    cos_max: f64,
    config: &GridConfig,
) -> Option<HashMap<(i32, i32), usize>> {
    let mut used = vec![false; corners.len()];
    for &k in grid.values() {
        used[k] = true;
    }
    loop {
        let (from, to): (Vec<Point2<f64>>, Vec<Point2<f64>>) = grid
            .iter()
            .map(|(&(i, j), &k)| {
                (
                    Point2::new(f64::from(i), f64::from(j)),
                    corners[k].position_px,
                )
            })
            .unzip();
        let h = homography(&from, &to)?;
        let mut frontier: Vec<(i32, i32)> = grid
            .keys()
            .flat_map(|&(i, j)| [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)])
            .filter(|p| !grid.contains_key(p))
            .collect();
        frontier.sort_unstable();
        frontier.dedup();
        let mut added = false;
        for position in frontier {
            let (i, j) = position;
            let (Some(at), Some(right), Some(down)) = (
                apply(&h, position),
                apply(&h, (i + 1, j)),
                apply(&h, (i, j + 1)),
            ) else {
                continue;
            };
            let (along_i, along_j) = (right - at, down - at);
            let spacing = along_i.norm().min(along_j.norm());
            let Some(k) = nearest(corners, &used, &at, config.max_prediction_error * spacing)
            else {
                continue;
            };
            let aligned = [along_i, along_j]
                .iter()
                .filter_map(|d| d.try_normalize(1e-9))
                .all(|d| has_edge_along(&corners[k], &d, cos_max));
            if !aligned {
                continue;
            }
            grid.insert(position, k);
            used[k] = true;
            added = true;
        }
        let extent = |axis: fn(&(i32, i32)) -> i32| {
            let (low, high) = grid
                .keys()
                .map(axis)
                .fold((i32::MAX, i32::MIN), |(l, h), v| (l.min(v), h.max(v)));
            high - low + 1
        };
        if extent(|p| p.0) > most || extent(|p| p.1) > most {
            return None;
        }
        if !added {
            return Some(grid);
        }
    }
}

/// The `columns × rows` corners of the board in `corners`, row by row, or
/// `None` where no complete, consistent grid of that size is there.
#[must_use]
pub fn board_grid(
    corners: &[XCorner],
    columns: usize,
    rows: usize,
    config: &GridConfig,
) -> Option<Vec<Point2<f64>>> {
    let cos_max = config.max_angle_deg.to_radians().cos();
    let most = i32::try_from(columns.max(rows)).ok()?;
    let mut taken = vec![false; corners.len()];
    let mut found: Vec<Vec<Point2<f64>>> = Vec::new();
    for a in 0..corners.len() {
        if taken[a] {
            continue;
        }
        let Some(grid) = seed(corners, a, cos_max, config)
            .and_then(|cell| grow(corners, cell, most, cos_max, config))
        else {
            continue;
        };
        let Some(ordered) = ordered(&grid, corners, columns, rows) else {
            continue;
        };
        if fits_a_homography(&ordered, columns, rows, config.max_homography_error) {
            for &k in grid.values() {
                taken[k] = true;
            }
            found.push(ordered);
        }
    }
    // Two complete boards of the same size are ambiguous.
    (found.len() == 1).then(|| found.swap_remove(0))
}

/// The grid's corners row by row when it is exactly `columns × rows` (or
/// turned a quarter) and full.
fn ordered(
    grid: &HashMap<(i32, i32), usize>,
    corners: &[XCorner],
    columns: usize,
    rows: usize,
) -> Option<Vec<Point2<f64>>> {
    if grid.len() != columns * rows {
        return None;
    }
    let (i_min, i_max) = grid
        .keys()
        .fold((i32::MAX, i32::MIN), |(l, h), &(i, _)| (l.min(i), h.max(i)));
    let (j_min, j_max) = grid
        .keys()
        .fold((i32::MAX, i32::MIN), |(l, h), &(_, j)| (l.min(j), h.max(j)));
    let (width, height) = (
        usize::try_from(i_max - i_min + 1).ok()?,
        usize::try_from(j_max - j_min + 1).ok()?,
    );
    let transposed = if (width, height) == (columns, rows) {
        false
    } else if (width, height) == (rows, columns) {
        true
    } else {
        return None;
    };
    let mut out = Vec::with_capacity(columns * rows);
    for r in 0..i32::try_from(rows).ok()? {
        for c in 0..i32::try_from(columns).ok()? {
            let key = if transposed {
                (i_min + r, j_min + c)
            } else {
                (i_min + c, j_min + r)
            };
            out.push(corners[*grid.get(&key)?].position_px);
        }
    }
    // A board seen from its front has one handedness: along a row and
    // down a column turn clockwise in the image (whose y is down) as the
    // board's x and y do seen from +z. A labelling of the other is its
    // mirror image, which no pose produces: the columns are reversed.
    let (along_row, down_column) = (out[1] - out[0], out[columns] - out[0]);
    if along_row.x * down_column.y - along_row.y * down_column.x > 0.0 {
        for row in out.chunks_mut(columns) {
            row.reverse();
        }
    }
    Some(out)
}

/// Whether a homography from the board's plane puts every corner within
/// `fraction` of the median neighbour spacing.
fn fits_a_homography(points: &[Point2<f64>], columns: usize, rows: usize, fraction: f64) -> bool {
    let plane: Vec<Point2<f64>> = (0..rows)
        .flat_map(|r| (0..columns).map(move |c| Point2::new(c as f64, r as f64)))
        .collect();
    let Some(h) = homography(&plane, points) else {
        return false;
    };
    let mut spacing: Vec<f64> = (0..rows)
        .flat_map(|r| (1..columns).map(move |c| (r, c)))
        .map(|(r, c)| (points[r * columns + c] - points[r * columns + c - 1]).norm())
        .collect();
    if spacing.is_empty() {
        return false;
    }
    let middle = spacing.len() / 2;
    let median = *spacing.select_nth_unstable_by(middle, f64::total_cmp).1;
    plane.iter().zip(points).all(|(x, p)| {
        let mapped = h * x.to_homogeneous();
        mapped.z.abs() > f64::EPSILON
            && (Point2::new(mapped.x / mapped.z, mapped.y / mapped.z) - p).norm()
                <= fraction * median
    })
}
