//! The outline of a foreground mask: its largest 8-connected region, traced
//! along its outer boundary (Moore-neighbour tracing with Jacob's stopping
//! rule), as the closed chain of boundary pixel centres — the automatic
//! start of a snake.

use nalgebra::Point2;

use crate::image::Mask;

/// The eight neighbours, clockwise on screen (`y` down) from west.
const NEIGHBOURS: [(i64, i64); 8] = [
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
];

/// The pixels of the largest 8-connected region of `mask` (a mask of it),
/// or `None` when nothing is set.
#[must_use]
pub fn largest_region(mask: &Mask) -> Option<Mask> {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    let bits = mask.bits();
    let mut label = vec![0_u32; w * h];
    let mut best: Option<(u32, usize)> = None;
    let mut stack = Vec::new();
    let mut next = 0;
    for start in 0..w * h {
        if !bits[start] || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.push(start);
        let mut size = 0;
        while let Some(k) = stack.pop() {
            size += 1;
            let (x, y) = ((k % w) as i64, (k / w) as i64);
            for (dx, dy) in NEIGHBOURS {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let n = ny as usize * w + nx as usize;
                if bits[n] && label[n] == 0 {
                    label[n] = next;
                    stack.push(n);
                }
            }
        }
        if best.is_none_or(|(_, s)| size > s) {
            best = Some((next, size));
        }
    }
    let (region, _) = best?;
    Mask::from_bits(
        mask.width(),
        mask.height(),
        label.iter().map(|l| *l == region).collect(),
    )
    .ok()
}

/// The outer boundary of `region` (one 8-connected region, as from
/// [`largest_region`]), clockwise on screen from its top-left pixel: the
/// boundary pixels' centres, image coordinates. Empty when nothing is set.
#[must_use]
pub fn outer_boundary(region: &Mask) -> Vec<Point2<f64>> {
    let (w, h) = (i64::from(region.width()), i64::from(region.height()));
    let set = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && region.get(x as u32, y as u32);
    let Some(first) = region.bits().iter().position(|b| *b) else {
        return Vec::new();
    };
    let start = ((first as i64) % w, (first as i64) / w);
    let mut chain = vec![Point2::new(start.0 as f64, start.1 as f64)];
    // Entered from the west (raster order: the west neighbour is clear).
    let (mut current, mut from) = (start, 0_usize);
    let start_from = from;
    loop {
        // Clockwise from the neighbour after the one we came from.
        let step = (1..=8)
            .map(|k| (from + k) % 8)
            .find(|&d| set(current.0 + NEIGHBOURS[d].0, current.1 + NEIGHBOURS[d].1));
        let Some(d) = step else {
            return chain; // A single pixel.
        };
        let next = (current.0 + NEIGHBOURS[d].0, current.1 + NEIGHBOURS[d].1);
        // The backtrack: the clear neighbour before `d`, seen from `next`.
        let before = (d + 7) % 8;
        let clear = (
            current.0 + NEIGHBOURS[before].0 - next.0,
            current.1 + NEIGHBOURS[before].1 - next.1,
        );
        from = NEIGHBOURS
            .iter()
            .position(|&n| n == clear)
            .unwrap_or((d + 4) % 8);
        current = next;
        if current == start && from == start_from {
            return chain;
        }
        if chain.len() > 4 * (w * h) as usize {
            return chain; // Cannot happen on one region; a guard all the same.
        }
        chain.push(Point2::new(current.0 as f64, current.1 as f64));
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn the_outline_of_a_square_runs_around_its_border_once() {
        // A 5×4 rectangle and a stray pixel.
        let bits = (0..12 * 10)
            .map(|k| {
                let (x, y) = (k % 12, k / 12);
                ((2..7).contains(&x) && (3..7).contains(&y)) || (x, y) == (10, 1)
            })
            .collect();
        let mask = Mask::from_bits(12, 10, bits).expect("12×10");
        let region = largest_region(&mask).expect("set");
        assert_eq!(region.count(), 20);
        assert!(!region.get(10, 1));
        let chain = outer_boundary(&region);
        // Every border pixel once: 2·5 + 2·4 − 4.
        assert_eq!(chain.len(), 14, "{chain:?}");
        assert_eq!(chain[0], Point2::new(2.0, 3.0));
        assert_eq!(chain[1], Point2::new(3.0, 3.0), "clockwise on screen");
        for (a, b) in chain.iter().zip(chain.iter().cycle().skip(1)) {
            assert!((a - b).abs().max() <= 1.0, "{a} {b}");
        }
        assert!(outer_boundary(&Mask::filled(3, 3, false)).is_empty());
    }
}
