//! Robust losses: how much a residual costs once it is too large to be a
//! normal error.
//!
//! A loss `ρ(s)` takes the *squared* residual `s = r²` (the residual already
//! divided by its σ) to its cost, as Ceres' `LossFunction` does. The fit
//! minimises `Σ ρ(r_i²)`; Gauss–Newton with iteratively reweighted least
//! squares enters residual `i` into the normal equations with the weight
//! `ρ′(r_i²)` (and, where a solver uses second-order corrections, with
//! `ρ″`).
//!
//! ## The contract
//!
//! Every loss here satisfies, for `s ≥ 0`:
//!
//! - `ρ(0) = 0`, `ρ′(0) = 1`: small residuals cost what least squares
//!   charges them;
//! - `ρ′(s) ≥ 0`, `ρ″(s) ≤ 0`: the cost never falls as a residual grows, and
//!   grows ever slower;
//! - [`Loss::weight`] is `dρ/ds` and [`Loss::curvature`] is `d²ρ/ds²`
//!   (tested against finite differences).
//!
//! | loss | `ρ(s)` | `ρ′(s)` |
//! |---|---|---|
//! | squared | `s` | `1` |
//! | Huber (`k`) | `s` for `s ≤ k²`, else `2k√s − k²` | `1`, else `k / √s` |
//! | Cauchy (`k`) | `k² ln(1 + s/k²)` | `1 / (1 + s/k²)` |
//! | Tukey (`k`) | `k²/3 (1 − (1 − s/k²)³)` for `s ≤ k²`, else `k²/3` | `(1 − s/k²)²`, else `0` |
//!
//! Huber's is convex and keeps a unique minimum; Cauchy's and Tukey's
//! redescend (a gross outlier ends up costing almost or exactly nothing
//! more), so they want a start near the solution.

/// A robust loss; its threshold `k` is in σ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Loss {
    /// Plain least squares.
    Squared,
    /// Huber's: quadratic within `threshold` σ, linear beyond.
    Huber {
        /// `k`, σ.
        threshold: f64,
    },
    /// Cauchy's (Lorentzian): logarithmic beyond `scale` σ.
    Cauchy {
        /// `k`, σ.
        scale: f64,
    },
    /// Tukey's biweight: constant beyond `threshold` σ (such residuals no
    /// longer pull at all).
    Tukey {
        /// `k`, σ.
        threshold: f64,
    },
}

impl Loss {
    /// `ρ(s)`, the cost of a residual whose square is `s`.
    #[must_use]
    pub fn rho(self, s: f64) -> f64 {
        match self {
            Self::Squared => s,
            Self::Huber { threshold: k } => {
                if s <= k * k {
                    s
                } else {
                    2.0 * k * s.sqrt() - k * k
                }
            }
            Self::Cauchy { scale: k } => k * k * (s / (k * k)).ln_1p(),
            Self::Tukey { threshold: k } => {
                let k2 = k * k;
                if s <= k2 {
                    k2 / 3.0 * (1.0 - (1.0 - s / k2).powi(3))
                } else {
                    k2 / 3.0
                }
            }
        }
    }

    /// `ρ′(s)`: the weight of the residual in the normal equations.
    #[must_use]
    pub fn weight(self, s: f64) -> f64 {
        match self {
            Self::Squared => 1.0,
            Self::Huber { threshold: k } => {
                if s <= k * k {
                    1.0
                } else {
                    k / s.sqrt()
                }
            }
            Self::Cauchy { scale: k } => 1.0 / (1.0 + s / (k * k)),
            Self::Tukey { threshold: k } => {
                let k2 = k * k;
                if s <= k2 { (1.0 - s / k2).powi(2) } else { 0.0 }
            }
        }
    }

    /// `ρ″(s)`.
    #[must_use]
    pub fn curvature(self, s: f64) -> f64 {
        match self {
            Self::Squared => 0.0,
            Self::Huber { threshold: k } => {
                if s <= k * k {
                    0.0
                } else {
                    -0.5 * k / (s * s.sqrt())
                }
            }
            Self::Cauchy { scale: k } => {
                let k2 = k * k;
                -1.0 / (k2 * (1.0 + s / k2).powi(2))
            }
            Self::Tukey { threshold: k } => {
                let k2 = k * k;
                if s <= k2 {
                    -2.0 / k2 * (1.0 - s / k2)
                } else {
                    0.0
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    const LOSSES: [Loss; 4] = [
        Loss::Squared,
        Loss::Huber { threshold: 2.0 },
        Loss::Cauchy { scale: 1.5 },
        Loss::Tukey { threshold: 3.0 },
    ];

    #[test]
    fn every_loss_keeps_the_contract() {
        for loss in LOSSES {
            assert!(loss.rho(0.0).abs() < 1e-15, "{loss:?}");
            assert!((loss.weight(0.0) - 1.0).abs() < 1e-12, "{loss:?}");
            let mut previous = 0.0;
            for k in 1..400 {
                let s = f64::from(k) * 0.05;
                let rho = loss.rho(s);
                assert!(rho >= previous - 1e-12, "{loss:?} falls at s = {s}");
                assert!(
                    loss.weight(s) >= 0.0 && loss.curvature(s) <= 1e-12,
                    "{loss:?} at {s}"
                );
                previous = rho;
            }
        }
    }

    #[test]
    fn weight_and_curvature_are_the_derivatives_of_rho() {
        for loss in LOSSES {
            // Away from the kinks at s = k², where ρ″ jumps.
            for s in [0.3_f64, 1.0, 2.5, 6.0, 8.5, 15.0, 40.0] {
                let h = 1e-6 * s.max(1.0);
                let weight = (loss.rho(s + h) - loss.rho(s - h)) / (2.0 * h);
                let curvature = (loss.weight(s + h) - loss.weight(s - h)) / (2.0 * h);
                assert!(
                    (weight - loss.weight(s)).abs() < 1e-6,
                    "{loss:?} at {s}: ρ′ {} vs {weight}",
                    loss.weight(s)
                );
                assert!(
                    (curvature - loss.curvature(s)).abs() < 1e-5,
                    "{loss:?} at {s}: ρ″ {} vs {curvature}",
                    loss.curvature(s)
                );
            }
        }
    }

    #[test]
    fn huber_is_what_the_fits_charged() {
        // The body fit's and the bundle's Huber: r² inside, 2k|r| − k²
        // beyond, IRLS weight k/|r|.
        let loss = Loss::Huber { threshold: 3.0 };
        for r in [0.5_f64, 2.9, 3.1, 10.0] {
            let (rho, weight) = if r <= 3.0 {
                (r * r, 1.0)
            } else {
                (6.0 * r - 9.0, 3.0 / r)
            };
            assert!((loss.rho(r * r) - rho).abs() < 1e-12);
            assert!((loss.weight(r * r) - weight).abs() < 1e-12);
        }
    }
}
