//! RANSAC over correspondence items (a tie point, or a frame's two wand
//! ends in either pairing), one generic search for the fundamental matrix
//! and for resection: the sample count adapts to the inlier share, and the
//! best model is refitted on its inliers.

use nalgebra::{Point2, Point3};
use rand::{Rng, rngs::SmallRng};

/// One correspondence unit: a point, or a frame's two ends.
#[derive(Clone, Copy, Debug)]
pub(super) enum Item<P: Copy, Q: Copy> {
    /// A point seen on both sides.
    Point(P, Q),
    /// A frame's two ends; `true`: labelled (the pairing is known).
    Ends([P; 2], [Q; 2], bool),
}

impl<P: Copy, Q: Copy> Item<P, Q> {
    pub(super) fn size(&self) -> usize {
        match self {
            Self::Point(..) => 1,
            Self::Ends(..) => 2,
        }
    }

    pub(super) fn labelled(&self) -> bool {
        match self {
            Self::Point(..) => true,
            Self::Ends(_, _, labelled) => *labelled,
        }
    }

    /// Its correspondences under the pairing `swap`.
    pub(super) fn push_pairs(&self, swap: bool, out: &mut Vec<(P, Q)>) {
        match *self {
            Self::Point(p, q) => out.push((p, q)),
            Self::Ends(p, q, _) => {
                let q = if swap { [q[1], q[0]] } else { q };
                out.push((p[0], q[0]));
                out.push((p[1], q[1]));
            }
        }
    }

    /// Its error under `error` and the pairing that gives it.
    pub(super) fn error(&self, error: &dyn Fn(&P, &Q) -> f64) -> (f64, bool) {
        match self {
            Self::Point(p, q) => (error(p, q), false),
            Self::Ends(p, q, labelled) => {
                let straight = error(&p[0], &q[0]).max(error(&p[1], &q[1]));
                if *labelled {
                    return (straight, false);
                }
                let swapped = error(&p[0], &q[1]).max(error(&p[1], &q[0]));
                if swapped < straight {
                    (swapped, true)
                } else {
                    (straight, false)
                }
            }
        }
    }
}

/// A model found by [`ransac`]: per item whether it fits and its pairing.
pub(super) struct RansacFit<M> {
    pub(super) model: M,
    pub(super) inliers: Vec<bool>,
    pub(super) swaps: Vec<bool>,
    /// Correspondences of the inlier items.
    pub(super) inlier_pairs: usize,
}

impl<M> RansacFit<M> {
    /// The inlier items' correspondences in their pairing.
    pub(super) fn pairs<P: Copy, Q: Copy>(&self, items: &[Item<P, Q>]) -> Vec<(P, Q)> {
        let mut pairs = Vec::new();
        for ((item, inlier), swap) in items.iter().zip(&self.inliers).zip(&self.swaps) {
            if *inlier {
                item.push_pairs(*swap, &mut pairs);
            }
        }
        pairs
    }
}

/// A model fitted to some correspondences.
pub(super) type FitFn<'a, P, Q, M> = &'a dyn Fn(&[(P, Q)]) -> Option<M>;
/// Correspondences of two views.
pub(super) type Correspondences = Vec<(Point2<f64>, Point2<f64>)>;
/// World points with their image positions.
pub(super) type WorldMatches = Vec<(Point3<f64>, Point2<f64>)>;
/// Per starting pair tried, why it failed.
pub(super) type PairFailures = Vec<((usize, usize), PairFailure)>;
/// A pair's correspondence items with the pixel positions they came from.
pub(super) type PairItems = (Vec<Item<Point2<f64>, Point2<f64>>>, Vec<[Pixels; 2]>);

/// Everything [`ransac`] needs to know of a model.
pub(super) struct Estimator<'a, P, Q, M> {
    /// Correspondences a minimal sample holds.
    pub(super) minimal: usize,
    /// The model of some correspondences.
    pub(super) fit: FitFn<'a, P, Q, M>,
    /// A correspondence's error under a model.
    pub(super) error: &'a dyn Fn(&M, &P, &Q) -> f64,
    /// Largest error of an inlier.
    pub(super) threshold: f64,
    /// Most samples.
    pub(super) max_samples: usize,
}

/// The model that most items fit (ties broken by the truncated squared
/// error), refined twice on its inliers.
#[allow(
    clippy::too_many_lines,
    reason = "sampling, pairings, scoring and the adaptive stop read best as one loop"
)]
pub(super) fn ransac<P: Copy, Q: Copy, M>(
    items: &[Item<P, Q>],
    estimator: &Estimator<'_, P, Q, M>,
    rng: &mut SmallRng,
) -> Option<RansacFit<M>> {
    let total: usize = items.iter().map(Item::size).sum();
    if total < estimator.minimal || items.is_empty() {
        return None;
    }
    let threshold2 = estimator.threshold * estimator.threshold;
    let score = |model: &M| -> (usize, f64, Vec<bool>, Vec<bool>) {
        let error = |p: &P, q: &Q| (estimator.error)(model, p, q);
        let (mut count, mut cost) = (0, 0.0);
        let mut inliers = Vec::with_capacity(items.len());
        let mut swaps = Vec::with_capacity(items.len());
        for item in items {
            let (e, swap) = item.error(&error);
            let inlier = e < estimator.threshold;
            if inlier {
                count += item.size();
            }
            cost += (e * e).min(threshold2) * item.size() as f64;
            inliers.push(inlier);
            swaps.push(swap);
        }
        (count, cost, inliers, swaps)
    };
    let mut best: Option<(M, usize, f64)> = None;
    let mut needed = estimator.max_samples;
    let mut sample = Vec::new();
    let mut pairs = Vec::new();
    let mut drawn = 0;
    while drawn < needed.min(estimator.max_samples) {
        drawn += 1;
        sample.clear();
        let mut size = 0;
        let mut attempts = 0;
        while size < estimator.minimal && attempts < 8 * estimator.minimal {
            attempts += 1;
            let pick = rng.random_range(0..items.len());
            if !sample.contains(&pick) {
                sample.push(pick);
                size += items[pick].size();
            }
        }
        if size < estimator.minimal {
            continue;
        }
        let ambiguous: Vec<usize> = sample
            .iter()
            .copied()
            .filter(|&k| !items[k].labelled())
            .collect();
        for combination in 0..(1_u32 << ambiguous.len().min(6)) {
            pairs.clear();
            for &k in &sample {
                let swap = ambiguous
                    .iter()
                    .position(|&a| a == k)
                    .is_some_and(|bit| combination & (1 << bit) != 0);
                items[k].push_pairs(swap, &mut pairs);
            }
            let Some(model) = (estimator.fit)(&pairs) else {
                continue;
            };
            let (count, cost, _, _) = score(&model);
            if best
                .as_ref()
                .is_none_or(|b| count > b.1 || (count == b.1 && cost < b.2))
            {
                best = Some((model, count, cost));
                let share = count as f64 / total as f64;
                let all_good = share.powi(i32::try_from(estimator.minimal).unwrap_or(i32::MAX));
                needed = if share >= ENOUGH_INLIERS {
                    drawn
                } else if all_good <= f64::EPSILON {
                    estimator.max_samples
                } else {
                    (((1.0 - RANSAC_CONFIDENCE).ln() / (1.0 - all_good).ln()).ceil() as usize)
                        .max(MIN_RANSAC_SAMPLES)
                };
            }
        }
    }
    let (mut model, mut count, _) = best?;
    for _ in 0..2 {
        let (_, _, inliers, swaps) = score(&model);
        let fit = RansacFit {
            model,
            inliers,
            swaps,
            inlier_pairs: count,
        };
        let refined = (estimator.fit)(&fit.pairs(items));
        model = fit.model;
        if let Some(refined) = refined {
            let refined_count = score(&refined).0;
            if refined_count >= count {
                model = refined;
                count = refined_count;
            }
        }
    }
    let (inlier_pairs, _, inliers, swaps) = score(&model);
    Some(RansacFit {
        model,
        inliers,
        swaps,
        inlier_pairs,
    })
}

/// RANSAC's confidence that one sample was all inliers.
pub(super) const RANSAC_CONFIDENCE: f64 = 0.999;

/// Fewest RANSAC samples drawn whatever the inlier share.
pub(super) const MIN_RANSAC_SAMPLES: usize = 8;

/// A model this share of the correspondences fit ends the sampling.
pub(super) const ENOUGH_INLIERS: f64 = 0.95;

/// Why a starting pair could not start the chain.
pub enum PairFailure {
    /// Its points lie in one plane.
    Planar,
    /// It shares this many correspondences, fewer than
    /// [`MIN_PAIR_CORRESPONDENCES`].
    TooFew(usize),
    /// Anything else, in words.
    Other(String),
}

/// The observed image positions of one camera in one correspondence.
pub(super) type Pixels = Point2<f64>;
