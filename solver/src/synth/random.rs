//! The scene's random numbers: one generator on every target and
//! standard normal samples cheap enough for every pixel.

use rand::RngCore;

/// The scene's random generator: the same stream on every target (rand's
/// `SmallRng` is another generator on 32-bit targets such as wasm).
pub type SceneRng = rand_xoshiro::Xoshiro256PlusPlus;

/// Intervals of the tabulated normal quantile function.
pub(super) const QUANTILE_INTERVALS: usize = 4096;

/// Standard normal samples that are the same on every target and cheap
/// enough for every pixel: the normal quantile function tabulated at
/// [`QUANTILE_INTERVALS`] + 1 probabilities (by Acklam's rational
/// approximation, relative error 1e-9, with `libm`'s software logarithm
/// rather than the platform's, whose last bits differ between native and
/// wasm) and interpolated linearly at a uniform variate. The tails end at
/// ±3.7 σ (the quantile of 1 / 8192), which sensor noise never needs.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Gaussian {
    quantiles: &'static [f32],
}

impl Gaussian {
    pub(crate) fn new() -> Self {
        static QUANTILES: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
        let quantiles = QUANTILES.get_or_init(|| {
            (0..=QUANTILE_INTERVALS)
                .map(|i| {
                    // Cell edges at the cells' mid-probabilities, so the
                    // ends stay finite.
                    let p = (i as f64 + 0.5) / (QUANTILE_INTERVALS + 1) as f64;
                    normal_quantile(p) as f32
                })
                .collect()
        });
        Self { quantiles }
    }

    pub(crate) fn sample(&self, rng: &mut SceneRng) -> f32 {
        // 24 random bits: the cell and the place in it.
        let u = (rng.next_u32() >> 8) as f32 * (1.0 / (1 << 24) as f32);
        let x = u * QUANTILE_INTERVALS as f32;
        let cell = (x as usize).min(QUANTILE_INTERVALS - 1);
        let (low, high) = (self.quantiles[cell], self.quantiles[cell + 1]);
        low + (x - cell as f32) * (high - low)
    }
}

/// The standard normal quantile at `p` in (0, 1): P. J. Acklam's rational
/// approximation (relative error below 1.15e-9).
pub(super) fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const LOW: f64 = 0.024_25;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < LOW {
        tail((-2.0 * libm::log(p)).sqrt())
    } else if p > 1.0 - LOW {
        -tail((-2.0 * libm::log(1.0 - p)).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}
