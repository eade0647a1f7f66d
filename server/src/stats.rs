//! Bounded-memory statistics: a ring of recent samples for percentiles, and a
//! token bucket for rate limits.

use std::time::Instant;

use sac_proto::Percentiles;

/// The last `N` samples of a quantity (µs), for percentiles on demand.
#[derive(Clone, Debug)]
pub struct Ring {
    samples: Vec<f32>,
    next: usize,
    count: u64,
    max: f32,
}

/// Samples a ring keeps: enough for a stable p99, small enough to sort per query.
pub const RING: usize = 2048;

impl Default for Ring {
    fn default() -> Self {
        Ring {
            samples: Vec::with_capacity(RING),
            next: 0,
            count: 0,
            max: 0.0,
        }
    }
}

impl Ring {
    /// Records one sample.
    pub fn push(&mut self, v: f32) {
        if self.samples.len() < RING {
            self.samples.push(v);
        } else {
            self.samples[self.next] = v;
        }
        self.next = (self.next + 1) % RING;
        self.count += 1;
        self.max = self.max.max(v);
    }

    /// The p-th percentile (0–100) of the kept samples, 0 when empty.
    pub fn percentile(&self, p: f64) -> f64 {
        if self.samples.is_empty() {
            return 0.0;
        }
        let mut v = self.samples.clone();
        v.sort_unstable_by(f32::total_cmp);
        v[((p / 100.0) * (v.len() - 1) as f64).round() as usize] as f64
    }

    /// Summary for the wire: count over the whole life, percentiles over the
    /// kept window, max over the whole life.
    pub fn summary(&self) -> Percentiles {
        if self.samples.is_empty() {
            return Percentiles {
                count: 0,
                p50: 0.0,
                p90: 0.0,
                p99: 0.0,
                max: 0.0,
            };
        }
        let mut v = self.samples.clone();
        v.sort_unstable_by(f32::total_cmp);
        let at = |p: f64| v[((p / 100.0) * (v.len() - 1) as f64).round() as usize] as f64;
        Percentiles {
            count: self.count,
            p50: at(50.0),
            p90: at(90.0),
            p99: at(99.0),
            max: self.max as f64,
        }
    }

    /// Samples recorded over the ring's life.
    pub fn count(&self) -> u64 {
        self.count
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
        assert_eq!(r.percentile(50.0), 50.0);
        assert_eq!(r.summary().max, 99.0);
        for _ in 0..RING {
            r.push(1.0);
        }
        assert_eq!(r.percentile(99.0), 1.0);
        assert_eq!(r.summary().count, 100 + RING as u64);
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
