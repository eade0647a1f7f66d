//! Bounded-memory statistics: a ring of recent samples for percentiles, and a
//! token bucket for rate limits.

use std::time::Instant;

use sac_proto::Percentiles;
use sac_proto::stats::LatencyRing;

/// The last [`RING`] samples of a quantity (µs), for percentiles on demand
/// (nearest rank, `sac_proto::stats`). Pushing never allocates (it runs on
/// the compute threads); the memory is the ring's `f32`s plus, once
/// [`Ring::percentile`] was asked, a scratch copy of the same size.
#[derive(Clone, Debug)]
pub struct Ring {
    samples: LatencyRing<f32>,
    scratch: Vec<f32>,
}

/// Samples a ring keeps: enough for a stable p99, small enough to sort per query.
pub const RING: usize = 2048;

impl Default for Ring {
    fn default() -> Self {
        Ring {
            samples: LatencyRing::new(RING),
            scratch: Vec::new(),
        }
    }
}

impl Ring {
    /// Records one sample.
    pub fn push(&mut self, v: f32) {
        self.samples.push(v);
    }

    /// The p-th percentile (0–100) of the kept samples, 0 when empty. The
    /// first call allocates the scratch buffer; later ones do not.
    pub fn percentile(&mut self, p: f64) -> f64 {
        self.samples.percentile_with(p, &mut self.scratch).unwrap_or(0.0)
    }

    /// Summary for the wire: count over the whole life, percentiles over the
    /// kept window, max over the whole life.
    pub fn summary(&self) -> Percentiles {
        self.samples.lifetime_summary()
    }

    /// Samples recorded over the ring's life.
    pub fn count(&self) -> u64 {
        self.samples.total()
    }
}

/// A token bucket: `rate` tokens per second, bursts up to `burst`.
#[derive(Clone, Debug)]
pub struct Bucket {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
}

impl Bucket {
    /// A full bucket.
    pub fn new(rate: f64) -> Self {
        // A tenth of a second of burst absorbs network jitter without letting a
        // flood through.
        let burst = (rate * 0.1).max(10.0);
        Bucket {
            rate,
            burst,
            tokens: burst,
            last: Instant::now(),
        }
    }

    /// Takes one token if there is one.
    pub fn take(&mut self, now: Instant) -> bool {
        let dt = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * self.rate).min(self.burst);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn ring_percentiles_follow_the_last_samples() {
        let mut r = Ring::default();
        for i in 0..100 {
            r.push(i as f32);
        }
        // Nearest rank: the 50th of 0..=99 is 49 (the old round(p·(n−1)) index gave 50).
        assert_eq!(r.percentile(50.0), 49.0);
        assert_eq!(r.summary().p50, 49.0);
        assert_eq!(r.summary().max, 99.0);
        for _ in 0..RING {
            r.push(1.0);
        }
        assert_eq!(r.percentile(99.0), 1.0);
        assert_eq!(r.summary().count, 100 + RING as u64);
        assert_eq!(r.summary().max, 99.0, "the max is over the whole life");
    }

    #[test]
    fn bucket_limits_a_flood_and_refills() {
        let t0 = Instant::now();
        let mut b = Bucket::new(100.0);
        let taken = (0..1000).filter(|_| b.take(t0)).count();
        assert_eq!(taken, 10);
        assert!(b.take(t0 + Duration::from_millis(20)));
    }
}
