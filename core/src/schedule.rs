//! The action schedule: which control applies at any time t.
//!
//! Actions are committed windows [start, end) of a constant control. A newer
//! action overrides older ones where they overlap ("newest wins"); outside every
//! window the control is zero. The schedule is both what the plant applies and
//! the nominal control u₁ of the next steps' predictions (Algorithm 1's last line).

use crate::model::Vector;

/// One committed action: u on [start, end).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scheduled<const M: usize> {
    /// First instant the action applies.
    pub start: f64,
    /// First instant after it.
    pub end: f64,
    /// The control value.
    pub u: Vector<M>,
}

/// Sorted, non-overlapping committed actions with a fixed capacity.
///
/// The capacity is reserved at construction, so inserting never allocates; when
/// it is full the oldest entry is dropped first.
#[derive(Clone, Debug)]
pub struct Schedule<const M: usize> {
    entries: Vec<Scheduled<M>>,
    capacity: usize,
}

impl<const M: usize> Schedule<M> {
    /// An empty schedule holding at most `capacity` (≥ 2) entries.
    pub fn with_capacity(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Schedule {
            // An insert that splits an entry adds two before the oldest is dropped.
            entries: Vec::with_capacity(capacity + 2),
            capacity,
        }
    }

    /// Most entries kept.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Bytes of the reserved entries.
    pub(crate) fn heap_bytes(&self) -> usize {
        self.entries.capacity() * size_of::<Scheduled<M>>()
    }

    /// The committed actions, sorted by start.
    pub fn entries(&self) -> &[Scheduled<M>] {
        &self.entries
    }

    /// Removes every action.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// The control applying at `t`: the action whose window holds t, else zero.
    #[inline]
    pub fn at(&self, t: f64) -> Vector<M> {
        let i = self.entries.partition_point(|e| e.start <= t);
        if i > 0 {
            let e = &self.entries[i - 1];
            if t < e.end {
                return e.u;
            }
        }
        Vector::<M>::zeros()
    }

    /// Drops actions that ended at or before `t`.
    pub fn prune_before(&mut self, t: f64) {
        let n = self.entries.partition_point(|e| e.end <= t);
        if n > 0 {
            self.entries.drain(..n);
        }
    }

    /// Commits u on [start, end), overriding whatever was there.
    pub fn insert(&mut self, start: f64, end: f64, u: Vector<M>) {
        if end.is_nan() || start.is_nan() || end <= start {
            return;
        }
        // An entry that straddles the whole new window is split in two.
        let mut right_piece = None;
        let mut i = 0;
        while i < self.entries.len() {
            let e = self.entries[i];
            if e.end <= start || e.start >= end {
                i += 1;
                continue;
            }
            if e.start < start && e.end > end {
                right_piece = Some(Scheduled {
                    start: end,
                    end: e.end,
                    u: e.u,
                });
                self.entries[i].end = start;
                i += 1;
            } else if e.start < start {
                self.entries[i].end = start;
                i += 1;
            } else if e.end > end {
                self.entries[i].start = end;
                i += 1;
            } else {
                self.entries.remove(i);
            }
        }
        let pos = self.entries.partition_point(|e| e.start < start);
        self.entries.insert(pos, Scheduled { start, end, u });
        if let Some(r) = right_piece {
            self.entries.insert(pos + 1, r);
        }
        while self.entries.len() > self.capacity {
            self.entries.remove(0);
        }
    }

    /// Calls `f` with every instant in (a, b) where the scheduled control switches.
    pub fn switch_times(&self, a: f64, b: f64, mut f: impl FnMut(f64)) {
        for e in &self.entries {
            if e.start > a && e.start < b {
                f(e.start);
            }
            if e.end > a && e.end < b {
                f(e.end);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64) -> Vector<1> {
        Vector::<1>::new(x)
    }

    #[test]
    fn newest_wins_and_zero_elsewhere() {
        let mut s = Schedule::<1>::with_capacity(8);
        s.insert(0.0, 1.0, v(1.0));
        s.insert(0.5, 0.7, v(2.0));
        assert_eq!(s.at(-0.1)[0], 0.0);
        assert_eq!(s.at(0.2)[0], 1.0);
        assert_eq!(s.at(0.6)[0], 2.0);
        assert_eq!(s.at(0.8)[0], 1.0);
        assert_eq!(s.at(1.0)[0], 0.0);
        assert_eq!(s.entries().len(), 3);
        s.insert(-1.0, 2.0, v(3.0));
        assert_eq!(s.entries().len(), 1);
        assert_eq!(s.at(0.6)[0], 3.0);
    }

    #[test]
    fn partial_overlaps_trim() {
        let mut s = Schedule::<1>::with_capacity(8);
        s.insert(0.0, 1.0, v(1.0));
        s.insert(1.0, 2.0, v(2.0));
        s.insert(0.5, 1.5, v(3.0));
        let e = s.entries();
        assert_eq!(e.len(), 3);
        assert_eq!((e[0].start, e[0].end), (0.0, 0.5));
        assert_eq!((e[1].start, e[1].end), (0.5, 1.5));
        assert_eq!((e[2].start, e[2].end), (1.5, 2.0));
        let mut sw = vec![];
        s.switch_times(0.0, 2.0, |t| sw.push(t));
        sw.sort_by(f64::total_cmp);
        sw.dedup();
        assert_eq!(sw, vec![0.5, 1.5]);
    }

    #[test]
    fn prune_and_capacity() {
        let mut s = Schedule::<1>::with_capacity(3);
        for k in 0..10 {
            s.insert(k as f64, k as f64 + 1.0, v(k as f64));
        }
        assert_eq!(s.entries().len(), 3);
        assert_eq!(s.entries()[0].start, 7.0);
        s.prune_before(8.0);
        assert_eq!(s.entries().len(), 2);
        assert_eq!(s.at(8.5)[0], 8.0);
    }

    #[test]
    fn a_split_at_full_capacity_does_not_reallocate() {
        // A split adds two entries before the oldest is dropped: the reserve
        // must cover it, or a step allocates (it once reserved one).
        let mut s = Schedule::<1>::with_capacity(3);
        for k in 0..3 {
            s.insert(k as f64, k as f64 + 1.0, v(k as f64));
        }
        let (bytes, ptr) = (s.heap_bytes(), s.entries().as_ptr());
        s.insert(2.25, 2.5, v(9.0)); // inside [2, 3): splits it
        s.insert(1.25, 1.5, v(8.0));
        assert_eq!(s.entries().len(), 3);
        assert_eq!((s.heap_bytes(), s.entries().as_ptr()), (bytes, ptr));
    }
}
