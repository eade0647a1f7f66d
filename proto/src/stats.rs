//! Percentiles and the latency ring: the one definition every part of the
//! workspace (server, SDK, plant simulator, tests, benchmarks) uses.
//!
//! # Definition: nearest rank
//!
//! The p-th percentile (0 ≤ p ≤ 100) of n samples is the sample of rank
//! ⌈p/100 · n⌉ (1-based) in ascending order, with the rank held to 1..=n: the
//! smallest sample that at least p % of the samples do not exceed. It is
//! always one of the samples (no interpolation); p = 0 gives the minimum,
//! p = 100 the maximum, and p50 of an even count is the lower of the two
//! middle samples. For 1, 2, …, 10: p50 = 5, p90 = 9, p99 = 10, p10 = 1. A
//! rank within 1e-9 (relative) of a whole number counts as that number, so a
//! binary fraction does not push 99.9 % of 1000 samples to rank 1000.
//!
//! [`Percentiles::of_sorted`] summarises a sorted slice for the wire;
//! [`LatencyRing`] keeps the last N samples of a stream in fixed memory.

use std::cmp::Ordering;

use crate::Percentiles;

/// A number that can be ranked: a total order (NaN sorts above +∞, as
/// `f64::total_cmp` has it) and a conversion to `f64` for reporting.
pub trait Sample: Copy + Default + std::fmt::Debug {
    /// The total order samples are ranked in.
    fn cmp_total(&self, other: &Self) -> Ordering;
    /// The sample as an `f64` (exact for `f32`; `u64` above 2^53 rounds).
    fn to_f64(self) -> f64;
}

impl Sample for f64 {
    fn cmp_total(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
    fn to_f64(self) -> f64 {
        self
    }
}

impl Sample for f32 {
    fn cmp_total(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl Sample for u64 {
    fn cmp_total(&self, other: &Self) -> Ordering {
        self.cmp(other)
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
}

/// Sorts samples ascending in the order [`percentile`] expects.
pub fn sort<T: Sample>(samples: &mut [T]) {
    samples.sort_unstable_by(T::cmp_total);
}

/// The 1-based nearest rank of the p-th percentile among `n` samples,
/// ⌈p/100 · n⌉ held to 1..=n (p is clamped to [0, 100]); 0 when `n` is 0.
pub fn rank(p: f64, n: usize) -> usize {
    if n == 0 {
        return 0;
    }
    // p·n first: exact for whole p and n, so 7 % of 100 is 7, not 7.000000000000001.
    let x = p.clamp(0.0, 100.0) * n as f64 / 100.0;
    let whole = x.round();
    let r = if (x - whole).abs() <= 1e-9 * whole.max(1.0) {
        whole
    } else {
        x.ceil()
    };
    (r as usize).clamp(1, n)
}

/// The p-th percentile (0–100, nearest rank, see the module) of `sorted`,
/// which must be in ascending order ([`sort`]); `None` when it is empty.
pub fn percentile<T: Sample>(sorted: &[T], p: f64) -> Option<f64> {
    debug_assert!(
        sorted.is_sorted_by(|a, b| a.cmp_total(b).is_le()),
        "percentile of unsorted samples"
    );
    let r = rank(p, sorted.len());
    (r > 0).then(|| sorted[r - 1].to_f64())
}

impl Percentiles {
    /// The summary of `sorted` (ascending, [`sort`]): its count, nearest-rank
    /// p50, p90, p99 and its largest sample; all 0 when it is empty.
    pub fn of_sorted<T: Sample>(sorted: &[T]) -> Percentiles {
        let at = |p| percentile(sorted, p).unwrap_or(0.0);
        Percentiles {
            count: sorted.len() as u64,
            p50: at(50.0),
            p90: at(90.0),
            p99: at(99.0),
            max: at(100.0),
        }
    }

    /// The summary of `samples` in any order (sorted here).
    pub fn of_samples<T: Sample>(mut samples: Vec<T>) -> Percentiles {
        sort(&mut samples);
        Self::of_sorted(&samples)
    }
}

/// The last `capacity` samples of a stream (latencies, compute times), for
/// percentiles on demand, in memory fixed when it is made: [`push`] never
/// allocates, so it can sit on a hot path. Besides the kept window it counts
/// every sample pushed and remembers the largest.
///
/// [`push`]: LatencyRing::push
#[derive(Clone, Debug)]
pub struct LatencyRing<T: Sample = f64> {
    buf: Box<[T]>,
    len: usize,
    next: usize,
    total: u64,
    max: T,
}

impl<T: Sample> LatencyRing<T> {
    /// An empty ring keeping the last `capacity` samples (at least 1); its
    /// memory is allocated here, once.
    pub fn new(capacity: usize) -> Self {
        LatencyRing {
            buf: vec![T::default(); capacity.max(1)].into_boxed_slice(),
            len: 0,
            next: 0,
            total: 0,
            max: T::default(),
        }
    }

    /// Records one sample, replacing the oldest once full. Never allocates.
    pub fn push(&mut self, v: T) {
        self.buf[self.next] = v;
        self.next = (self.next + 1) % self.buf.len();
        self.len = (self.len + 1).min(self.buf.len());
        if self.total == 0 || v.cmp_total(&self.max).is_gt() {
            self.max = v;
        }
        self.total += 1;
    }

    /// How many samples it keeps at most.
    pub fn capacity(&self) -> usize {
        self.buf.len()
    }

    /// How many samples it keeps now (at most [`LatencyRing::capacity`]).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing was pushed yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Samples pushed over the ring's life (kept or not).
    pub fn total(&self) -> u64 {
        self.total
    }

    /// The largest sample pushed over the ring's life, `None` before the first.
    pub fn max_ever(&self) -> Option<f64> {
        (self.total > 0).then(|| self.max.to_f64())
    }

    /// The kept samples, in no particular order.
    pub fn samples(&self) -> &[T] {
        &self.buf[..self.len]
    }

    /// The kept samples, sorted ascending, written into `out` (cleared
    /// first; no allocation once `out` has the capacity).
    pub fn sorted_into(&self, out: &mut Vec<T>) {
        out.clear();
        out.extend_from_slice(self.samples());
        sort(out);
    }

    /// The p-th percentile (0–100, nearest rank) of the kept samples, `None`
    /// when empty. Allocates a copy; see [`LatencyRing::percentile_with`].
    pub fn percentile(&self, p: f64) -> Option<f64> {
        self.percentile_with(p, &mut Vec::new())
    }

    /// [`LatencyRing::percentile`] with a caller's scratch buffer: no
    /// allocation once `scratch` has the ring's capacity, and a selection
    /// (linear time) instead of a sort.
    pub fn percentile_with(&self, p: f64, scratch: &mut Vec<T>) -> Option<f64> {
        let r = rank(p, self.len);
        if r == 0 {
            return None;
        }
        scratch.clear();
        scratch.extend_from_slice(self.samples());
        let (_, v, _) = scratch.select_nth_unstable_by(r - 1, T::cmp_total);
        Some(v.to_f64())
    }

    /// The summary of the kept window: `count` is the number of kept
    /// samples and `max` the largest of them ([`Percentiles::of_sorted`]).
    pub fn summary(&self) -> Percentiles {
        let mut v = Vec::with_capacity(self.len);
        self.sorted_into(&mut v);
        Percentiles::of_sorted(&v)
    }

    /// The summary over the ring's life: percentiles of the kept window, but
    /// `count` and `max` over every sample ever pushed.
    pub fn lifetime_summary(&self) -> Percentiles {
        Percentiles {
            count: self.total,
            max: self.max_ever().unwrap_or(0.0),
            ..self.summary()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_on_small_known_inputs() {
        let ten: Vec<f64> = (1..=10).map(f64::from).collect();
        let at = |p| percentile(&ten, p).unwrap();
        assert_eq!((at(0.0), at(10.0), at(11.0), at(50.0)), (1.0, 1.0, 2.0, 5.0));
        assert_eq!((at(90.0), at(91.0), at(99.0), at(100.0)), (9.0, 10.0, 10.0, 10.0));
        // One sample is every percentile; two: the median is the lower one.
        assert_eq!(percentile(&[7.0], 50.0), Some(7.0));
        assert_eq!(percentile(&[7.0], 99.0), Some(7.0));
        assert_eq!(percentile(&[3.0, 8.0], 50.0), Some(3.0));
        assert_eq!(percentile(&[3.0, 8.0], 51.0), Some(8.0));
        assert_eq!(percentile::<f64>(&[], 50.0), None);
        // Ranks: ⌈p·n/100⌉ in 1..=n, and binary fractions do not round up.
        assert_eq!(rank(50.0, 4), 2);
        assert_eq!(rank(50.0, 5), 3);
        assert_eq!(rank(7.0, 100), 7);
        assert_eq!(rank(99.9, 1000), 999);
        assert_eq!(rank(99.0, 1000), 990);
        assert_eq!(rank(0.0, 3), 1);
        assert_eq!((rank(-5.0, 3), rank(250.0, 3), rank(50.0, 0)), (1, 3, 0));
        // 1..=100: each whole percentile is itself.
        let hundred: Vec<f64> = (1..=100).map(f64::from).collect();
        for p in 1..=100 {
            assert_eq!(percentile(&hundred, f64::from(p)), Some(f64::from(p)));
        }
    }

    #[test]
    fn percentiles_of_a_distribution() {
        assert_eq!(Percentiles::of_sorted::<f64>(&[]), Percentiles::default());
        let p = Percentiles::of_samples(vec![5u64, 1, 4, 2, 3]);
        assert_eq!((p.count, p.p50, p.p90, p.p99, p.max), (5, 3.0, 5.0, 5.0, 5.0));
        let p = Percentiles::of_samples((1..=20).rev().map(f64::from).collect());
        assert_eq!((p.count, p.p50, p.p90, p.p99, p.max), (20, 10.0, 18.0, 20.0, 20.0));
    }

    #[test]
    fn the_ring_keeps_the_last_samples_and_counts_them_all() {
        let mut r = LatencyRing::<f32>::new(4);
        assert!(r.is_empty());
        assert_eq!((r.percentile(50.0), r.max_ever()), (None, None));
        assert_eq!(r.summary(), Percentiles::default());
        for k in [9.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0] {
            r.push(k);
        }
        // Kept: 2, 3, 4, 5 (the 9 is gone but was the largest ever).
        assert_eq!((r.len(), r.capacity(), r.total()), (4, 4, 7));
        let s = r.summary();
        assert_eq!((s.count, s.p50, s.p90, s.max), (4, 3.0, 5.0, 5.0));
        let l = r.lifetime_summary();
        assert_eq!((l.count, l.p50, l.p90, l.max), (7, 3.0, 5.0, 9.0));
        let mut scratch = Vec::new();
        for p in [0.0, 25.0, 50.0, 75.0, 99.0, 100.0] {
            assert_eq!(r.percentile_with(p, &mut scratch), r.percentile(p));
            assert_eq!(r.percentile(p), percentile(&[2.0f32, 3.0, 4.0, 5.0], p));
        }
        // A ring of 0 keeps one.
        let mut one = LatencyRing::<f64>::new(0);
        one.push(1.5);
        one.push(2.5);
        assert_eq!((one.len(), one.percentile(50.0)), (1, Some(2.5)));
    }
}
