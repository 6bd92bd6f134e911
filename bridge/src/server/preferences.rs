//! What one client asked for of each set: images, targets, a most frame
//! rate.

use solver::wire::ImageDelivery;

use crate::products::Product;
use crate::source::MIN_FRAME_RATE_HZ;

/// The least interval between the sets a client that asked for at most
/// `max_frame_rate_hz` gets, microseconds (0: every set). A rate below the
/// slowest a source runs at would ask for intervals of ages (1e-45 Hz: 1e51
/// µs), which the limiter's sums cannot hold: it means the slowest rate.
pub(super) fn min_interval_us(max_frame_rate_hz: f32) -> u64 {
    if max_frame_rate_hz > 0.0 {
        (1e6 / f64::from(max_frame_rate_hz).max(MIN_FRAME_RATE_HZ) * (1.0 - RATE_SLACK)) as u64
    } else {
        0
    }
}

/// What one client asked for.
pub(super) struct ClientPreferences {
    pub(super) min_interval_us: u64,
    pub(super) last_sent_us: Option<u64>,
    pub(super) images: ImageDelivery,
    pub(super) targets: bool,
}

impl ClientPreferences {
    pub(super) fn wants(&mut self, capture_time_us: u64) -> bool {
        let due = self
            .last_sent_us
            .is_none_or(|last| capture_time_us >= last.saturating_add(self.min_interval_us));
        if due {
            self.last_sent_us = Some(capture_time_us);
        }
        due
    }

    /// The products to make of each set, in the order they are sent:
    /// targets first, so a viewer can draw them on the images they belong to.
    pub(super) fn products(&self) -> Vec<Product> {
        let mut products = Vec::new();
        if self.targets {
            products.push(Product::Targets);
        }
        if let ImageDelivery::Preview {
            downscale,
            jpeg_quality,
        } = self.images
        {
            products.push(Product::Preview {
                downscale,
                jpeg_quality,
            });
        }
        products
    }
}

/// Slack when pacing a client to its requested rate, so that a set arriving a
/// little early is not skipped (fraction of the requested interval).
const RATE_SLACK: f64 = 0.1;

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 24, finding 11: a vanishing rate is the slowest one, not a
    /// limiter that wraps and sends every set.
    #[test]
    fn a_vanishing_subscription_rate_is_the_slowest() {
        assert_eq!(min_interval_us(0.0), 0);
        assert_eq!(min_interval_us(f32::NAN), 0);
        let slowest = min_interval_us(MIN_FRAME_RATE_HZ as f32);
        for rate in [1e-45_f32, 1e-30, 1e-3] {
            assert_eq!(min_interval_us(rate), slowest, "{rate}");
        }
        assert!(min_interval_us(25.0) < 40_000);
        let mut preferences = ClientPreferences {
            min_interval_us: min_interval_us(1e-45),
            last_sent_us: None,
            images: ImageDelivery::Full,
            targets: false,
        };
        let sent = (0..1000_u64)
            .filter(|k| preferences.wants(k * 40_000))
            .count();
        assert_eq!(sent, 1, "one set in 40 s at the slowest rate");
        preferences.last_sent_us = Some(u64::MAX - 1);
        assert!(
            !preferences.wants(u64::MAX - 1),
            "no wrap at the clock's end"
        );
    }
}
