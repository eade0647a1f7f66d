//! [`ActionSchedule`]: which control a plant applies at plant time `t`.
//!
//! See [`ActionSchedule`] for the rules.

use sac_proto::ActionMsg;

/// What [`ActionSchedule::insert`] did with an action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Insertion {
    /// The whole window lies at or after `now`: it was scheduled as is.
    Applied,
    /// The window started before `now` but ends after it: it applies from
    /// `now` to its end (the past is not rewritten).
    PartlyLate,
    /// The window ended at or before `now` (`end <= now`): dropped.
    Late,
    /// Nothing to apply: `u` is empty (`no_improvement`, `no_descent`), or the
    /// window is empty or not a number (`lambda <= 0`, NaN), or `u` does not
    /// have `nu` entries. The schedule is unchanged.
    Empty,
}

/// One window of an [`ActionSchedule`]: the control of action `seq` applies
/// on `[start, end)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// First plant time at which the control applies.
    pub start: f64,
    /// First plant time after it (exclusive).
    pub end: f64,
    /// `seq` of the action the control comes from.
    pub seq: u64,
}

/// Which control applies at plant time `t`: plain data, no Zenoh inside.
///
/// The protocol's timing rules (`docs/protocol.md`, section 8):
///
/// - an action's control `u` applies on the half-open plant-time window
///   `[tau - 0.5*lambda, tau + 0.5*lambda)`, computed with exactly those two
///   IEEE-754 operations each ([`ActionMsg::start`], [`ActionMsg::end`]);
/// - where windows overlap, the **newest** action (largest `seq`) wins;
/// - where no window applies, the control is **zero**;
/// - an action that arrives after its window started applies for the rest of
///   it; one that arrives after its end has no effect;
/// - an action with an empty `u` changes nothing (it does not cancel an
///   earlier window).
///
/// The schedule holds sorted, non-overlapping windows, each with the `seq` of
/// the action it came from and its control. Inserting an action overrides the
/// parts of older windows (smaller or equal `seq`) it covers, splitting or
/// trimming them; where a newer window (larger `seq`, inserted earlier because
/// the network reordered the actions) already covers time, the older action
/// only fills the gaps. Window edges are stored as computed, never recomputed,
/// so they are bit-identical to what the server and any other client compute.
///
/// ```
/// use sac_client::{ActionSchedule, Insertion};
/// # use sac_client::proto::{ActionMsg, ActionStatus};
/// # let action = |seq, tau, lambda, u: f64| ActionMsg { seq, t0: 0.0, status: ActionStatus::Applied,
/// #     u: vec![u], tau, lambda, tau_m: f64::NAN, j_init: 0.0, j_pred: 0.0, dj_dlambda: 0.0, t_calc: 0.0, compute_us: 0 };
/// let mut s = ActionSchedule::new(1);
/// // u = 2 on [0.5, 1.5), inserted at plant time 0.
/// assert_eq!(s.insert(&action(1, 1.0, 1.0, 2.0), 0.0), Insertion::Applied);
/// // A newer action, u = -1 on [1.0, 1.25).
/// assert_eq!(s.insert(&action(2, 1.125, 0.25, -1.0), 0.0), Insertion::Applied);
/// let mut u = [0.0];
/// for (t, want) in [(0.25, 0.0), (0.75, 2.0), (1.1, -1.0), (1.3, 2.0), (1.5, 0.0)] {
///     s.control(t, &mut u);
///     assert_eq!(u[0], want, "t = {t}");
/// }
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct ActionSchedule {
    nu: usize,
    /// Sorted by `start`, non-overlapping, each with `start < end`.
    windows: Vec<Window>,
    /// `nu` control entries per window, in the order of `windows`.
    values: Vec<f64>,
    applied: u64,
    partly_late: u64,
    late: u64,
    empty: u64,
}

impl ActionSchedule {
    /// An empty schedule for controls of `nu` entries (zero everywhere).
    pub fn new(nu: usize) -> Self {
        Self::with_capacity(nu, 16)
    }

    /// An empty schedule with room for `windows` windows before it allocates.
    pub fn with_capacity(nu: usize, windows: usize) -> Self {
        ActionSchedule {
            nu,
            windows: Vec::with_capacity(windows),
            values: Vec::with_capacity(windows * nu),
            applied: 0,
            partly_late: 0,
            late: 0,
            empty: 0,
        }
    }

    /// The number of control entries.
    pub fn nu(&self) -> usize {
        self.nu
    }

    /// The number of windows held.
    pub fn len(&self) -> usize {
        self.windows.len()
    }

    /// Whether no window is held (the control is zero everywhere).
    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }

    /// The windows, sorted by start and non-overlapping, each with its control.
    pub fn windows(&self) -> impl ExactSizeIterator<Item = (Window, &[f64])> + '_ {
        self.windows
            .iter()
            .enumerate()
            .map(move |(i, w)| (*w, &self.values[i * self.nu..(i + 1) * self.nu]))
    }

    /// Removes every window (the counters are kept).
    pub fn clear(&mut self) {
        self.windows.clear();
        self.values.clear();
    }

    /// Schedules action `a`, received at plant time `now`.
    ///
    /// The window is `[a.start(), a.end())`, clipped to `[now, end)` when it
    /// started before `now` ([`Insertion::PartlyLate`]). Within it, `a.u`
    /// overrides the windows of actions with a `seq` smaller than or equal to
    /// `a.seq`, and leaves those of newer actions alone.
    pub fn insert(&mut self, a: &ActionMsg, now: f64) -> Insertion {
        let (start, end) = (a.start(), a.end());
        // `!(start < end)` also catches NaN.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        let empty_window = !(start < end);
        if a.u.is_empty() || a.u.len() != self.nu || empty_window {
            self.empty += 1;
            return Insertion::Empty;
        }
        if end <= now {
            self.late += 1;
            return Insertion::Late;
        }
        let outcome = if start < now {
            self.partly_late += 1;
            Insertion::PartlyLate
        } else {
            self.applied += 1;
            Insertion::Applied
        };
        let start = if start < now { now } else { start };
        self.insert_window(start, end, a.seq, &a.u);
        outcome
    }

    /// Overrides older windows with `u` on `[s, e)` (`s < e`), around newer ones.
    fn insert_window(&mut self, s: f64, e: f64, seq: u64, u: &[f64]) {
        // 1. Trim, split or remove the windows of older (or equal) actions
        //    that overlap [s, e).
        let mut i = self.windows.partition_point(|w| w.end <= s);
        while i < self.windows.len() && self.windows[i].start < e {
            let w = self.windows[i];
            if w.seq > seq {
                i += 1;
            } else if w.start < s && w.end > e {
                // Straddles the whole new window: keep both ends.
                self.windows[i].end = s;
                self.duplicate_after(i, Window { start: e, ..w });
                i += 2;
            } else if w.start < s {
                self.windows[i].end = s;
                i += 1;
            } else if w.end > e {
                self.windows[i].start = e;
                i += 1;
            } else {
                self.remove(i);
            }
        }
        // 2. Fill what newer windows leave free in [s, e).
        let mut c = s;
        let mut j = self.windows.partition_point(|w| w.end <= s);
        while c < e {
            if j < self.windows.len() && self.windows[j].start < e {
                let (ws, we) = (self.windows[j].start, self.windows[j].end);
                if ws > c {
                    self.insert_at(j, Window { start: c, end: ws, seq }, u);
                    j += 1;
                }
                if we > c {
                    c = we;
                }
                j += 1;
            } else {
                self.insert_at(j, Window { start: c, end: e, seq }, u);
                break;
            }
        }
    }

    /// Inserts window `w` with control `u` at index `i`.
    fn insert_at(&mut self, i: usize, w: Window, u: &[f64]) {
        self.windows.insert(i, w);
        self.values.extend_from_slice(u);
        self.values[i * self.nu..].rotate_right(self.nu);
    }

    /// Inserts window `w` at index `i + 1` with the control of window `i`.
    fn duplicate_after(&mut self, i: usize, w: Window) {
        let nu = self.nu;
        self.windows.insert(i + 1, w);
        self.values.extend_from_within(i * nu..(i + 1) * nu);
        self.values[(i + 1) * nu..].rotate_right(nu);
    }

    fn remove(&mut self, i: usize) {
        self.windows.remove(i);
        self.values.drain(i * self.nu..(i + 1) * self.nu);
    }

    /// Writes the control applying at plant time `t` into `out`: the control
    /// of the window holding `t`, else zeros.
    ///
    /// # Panics
    ///
    /// If `out.len()` is not [`nu`](Self::nu).
    #[inline]
    pub fn control(&self, t: f64, out: &mut [f64]) {
        assert_eq!(out.len(), self.nu, "control buffer has the wrong length");
        let i = self.windows.partition_point(|w| w.start <= t);
        if i > 0 && t < self.windows[i - 1].end {
            out.copy_from_slice(&self.values[(i - 1) * self.nu..i * self.nu]);
        } else {
            out.fill(0.0);
        }
    }

    /// The window holding plant time `t`, if any.
    pub fn window_at(&self, t: f64) -> Option<Window> {
        let i = self.windows.partition_point(|w| w.start <= t);
        (i > 0 && t < self.windows[i - 1].end).then(|| self.windows[i - 1])
    }

    /// Calls `f`, in increasing order and once each, with every window edge
    /// (start or end) strictly inside `(a, b)`: the instants where the
    /// control may switch. An integrator should put a step boundary on each.
    pub fn switch_times(&self, a: f64, b: f64, mut f: impl FnMut(f64)) {
        let mut last = f64::NAN;
        let first = self.windows.partition_point(|w| w.end <= a);
        for w in &self.windows[first..] {
            if w.start >= b {
                break;
            }
            for edge in [w.start, w.end] {
                if edge > a && edge < b && edge != last {
                    f(edge);
                    last = edge;
                }
            }
        }
    }

    /// Drops the windows that end at or before `t` (call it as plant time
    /// advances, so the schedule stays small).
    pub fn prune_before(&mut self, t: f64) {
        let n = self.windows.partition_point(|w| w.end <= t);
        if n > 0 {
            self.windows.drain(..n);
            self.values.drain(..n * self.nu);
        }
    }

    /// Actions inserted whole ([`Insertion::Applied`]).
    pub fn applied(&self) -> u64 {
        self.applied
    }

    /// Actions inserted from `now` on ([`Insertion::PartlyLate`]).
    pub fn partly_late(&self) -> u64 {
        self.partly_late
    }

    /// Actions dropped because their window had ended ([`Insertion::Late`]).
    pub fn late(&self) -> u64 {
        self.late
    }

    /// Actions that carried nothing to apply ([`Insertion::Empty`]).
    pub fn empty(&self) -> u64 {
        self.empty
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sac_proto::ActionStatus;

    fn act(seq: u64, tau: f64, lambda: f64, u: &[f64]) -> ActionMsg {
        ActionMsg {
            seq,
            t0: 0.0,
            status: if u.is_empty() {
                ActionStatus::NoImprovement
            } else {
                ActionStatus::Applied
            },
            u: u.to_vec(),
            tau,
            lambda,
            tau_m: tau,
            j_init: 1.0,
            j_pred: 0.5,
            dj_dlambda: -1.0,
            t_calc: 0.0,
            compute_us: 1,
        }
    }

    /// An action whose window is exactly [start, end) (dyadic values).
    fn win(seq: u64, start: f64, end: f64, u: f64) -> ActionMsg {
        act(seq, 0.5 * (start + end), end - start, &[u])
    }

    fn u_at(s: &ActionSchedule, t: f64) -> f64 {
        let mut out = vec![0.0; s.nu()];
        s.control(t, &mut out);
        out[0]
    }

    fn edges(s: &ActionSchedule) -> Vec<(f64, f64, u64, f64)> {
        s.windows().map(|(w, u)| (w.start, w.end, w.seq, u[0])).collect()
    }

    /// The schedule's invariant: sorted, non-overlapping, non-empty windows.
    fn check(s: &ActionSchedule) {
        assert_eq!(s.values.len(), s.windows.len() * s.nu);
        for w in &s.windows {
            assert!(w.start < w.end, "{w:?}");
        }
        for p in s.windows.windows(2) {
            assert!(p[0].end <= p[1].start, "{p:?}");
        }
    }

    #[test]
    fn zero_elsewhere_and_half_open_windows() {
        let mut s = ActionSchedule::new(1);
        assert_eq!(u_at(&s, 0.0), 0.0);
        assert_eq!(s.insert(&win(1, 1.0, 2.0, 3.0), 0.0), Insertion::Applied);
        assert_eq!(u_at(&s, 0.999), 0.0);
        assert_eq!(u_at(&s, 1.0), 3.0);
        assert_eq!(u_at(&s, 1.5), 3.0);
        assert_eq!(u_at(&s, 2.0f64.next_down()), 3.0);
        assert_eq!(u_at(&s, 2.0), 0.0);
        assert_eq!(u_at(&s, 5.0), 0.0);
        assert_eq!(s.window_at(1.5).map(|w| w.seq), Some(1));
        assert_eq!(s.window_at(2.0), None);
        check(&s);
    }

    #[test]
    fn newest_wins_and_splits_older_window() {
        let mut s = ActionSchedule::new(1);
        s.insert(&win(1, 0.0, 1.0, 1.0), 0.0);
        s.insert(&win(2, 0.5, 0.75, 2.0), 0.0);
        check(&s);
        assert_eq!(
            edges(&s),
            vec![(0.0, 0.5, 1, 1.0), (0.5, 0.75, 2, 2.0), (0.75, 1.0, 1, 1.0)]
        );
        assert_eq!(u_at(&s, 0.25), 1.0);
        assert_eq!(u_at(&s, 0.5), 2.0);
        assert_eq!(u_at(&s, 0.75), 1.0);
        assert_eq!(u_at(&s, 1.0), 0.0);
        // A newer action covering everything replaces all of it.
        s.insert(&win(3, -1.0, 2.0, 3.0), -2.0);
        check(&s);
        assert_eq!(edges(&s), vec![(-1.0, 2.0, 3, 3.0)]);
    }

    #[test]
    fn partial_overlaps_trim_both_neighbours() {
        let mut s = ActionSchedule::new(1);
        s.insert(&win(1, 0.0, 1.0, 1.0), 0.0);
        s.insert(&win(2, 1.0, 2.0, 2.0), 0.0);
        s.insert(&win(3, 0.5, 1.5, 3.0), 0.0);
        check(&s);
        assert_eq!(
            edges(&s),
            vec![(0.0, 0.5, 1, 1.0), (0.5, 1.5, 3, 3.0), (1.5, 2.0, 2, 2.0)]
        );
        let mut sw = vec![];
        s.switch_times(0.0, 2.0, |t| sw.push(t));
        assert_eq!(sw, vec![0.5, 1.5]);
        let mut sw = vec![];
        s.switch_times(-1.0, 3.0, |t| sw.push(t));
        assert_eq!(sw, vec![0.0, 0.5, 1.5, 2.0]);
        let mut sw = vec![];
        s.switch_times(0.5, 1.5, |t| sw.push(t));
        assert!(sw.is_empty(), "{sw:?}");
    }

    #[test]
    fn removes_older_windows_inside_the_new_one() {
        let mut s = ActionSchedule::new(1);
        for k in 0..4 {
            s.insert(&win(k + 1, k as f64, k as f64 + 1.0, k as f64), 0.0);
        }
        assert_eq!(s.len(), 4);
        s.insert(&win(9, 0.5, 3.5, 9.0), 0.0);
        check(&s);
        assert_eq!(
            edges(&s),
            vec![(0.0, 0.5, 1, 0.0), (0.5, 3.5, 9, 9.0), (3.5, 4.0, 4, 3.0)]
        );
    }

    #[test]
    fn older_action_only_fills_time_newer_ones_leave_free() {
        let mut s = ActionSchedule::new(1);
        // Newer actions arrive first (reordered by the network)...
        s.insert(&win(5, 1.0, 2.0, 5.0), 0.0);
        s.insert(&win(7, 3.0, 4.0, 7.0), 0.0);
        // ...then an older one spanning them both.
        s.insert(&win(3, 0.0, 5.0, 3.0), 0.0);
        check(&s);
        assert_eq!(
            edges(&s),
            vec![
                (0.0, 1.0, 3, 3.0),
                (1.0, 2.0, 5, 5.0),
                (2.0, 3.0, 3, 3.0),
                (3.0, 4.0, 7, 7.0),
                (4.0, 5.0, 3, 3.0),
            ]
        );
        // An old action entirely under a newer window changes nothing...
        let before = edges(&s);
        assert_eq!(s.insert(&win(4, 1.25, 1.75, 4.0), 0.0), Insertion::Applied);
        assert_eq!(edges(&s), before);
        // ...and one overlapping its start only fills up to it.
        s.insert(&win(6, 4.5, 6.0, 6.0), 0.0);
        s.insert(&win(2, 5.5, 7.0, 2.0), 0.0);
        check(&s);
        assert_eq!(
            &edges(&s)[4..],
            &[(4.0, 4.5, 3, 3.0), (4.5, 6.0, 6, 6.0), (6.0, 7.0, 2, 2.0)]
        );
    }

    #[test]
    fn older_action_starting_inside_a_newer_window() {
        let mut s = ActionSchedule::new(1);
        s.insert(&win(5, 0.0, 1.0, 5.0), 0.0);
        s.insert(&win(4, 0.5, 2.0, 4.0), 0.0);
        check(&s);
        assert_eq!(edges(&s), vec![(0.0, 1.0, 5, 5.0), (1.0, 2.0, 4, 4.0)]);
    }

    #[test]
    fn same_seq_reinserted_overrides() {
        let mut s = ActionSchedule::new(1);
        s.insert(&win(1, 0.0, 1.0, 1.0), 0.0);
        s.insert(&win(1, 0.0, 1.0, 1.0), 0.0);
        check(&s);
        assert_eq!(edges(&s), vec![(0.0, 1.0, 1, 1.0)]);
        s.insert(&win(1, 0.25, 0.5, 2.0), 0.0);
        check(&s);
        assert_eq!(
            edges(&s),
            vec![(0.0, 0.25, 1, 1.0), (0.25, 0.5, 1, 2.0), (0.5, 1.0, 1, 1.0)]
        );
    }

    #[test]
    fn late_and_partly_late() {
        let mut s = ActionSchedule::new(1);
        // end <= now: dropped.
        assert_eq!(s.insert(&win(1, 0.0, 1.0, 1.0), 1.0), Insertion::Late);
        assert_eq!(s.insert(&win(2, 0.0, 1.0, 1.0), 7.0), Insertion::Late);
        assert!(s.is_empty());
        // Started before now: applies from now on, the past is untouched.
        s.insert(&win(3, 0.0, 1.0, 3.0), 0.0);
        assert_eq!(s.insert(&win(4, 0.5, 2.0, 4.0), 0.75), Insertion::PartlyLate);
        check(&s);
        assert_eq!(edges(&s), vec![(0.0, 0.75, 3, 3.0), (0.75, 2.0, 4, 4.0)]);
        assert_eq!(u_at(&s, 0.6), 3.0);
        assert_eq!(u_at(&s, 0.75), 4.0);
        // start == now is on time.
        assert_eq!(s.insert(&win(5, 3.0, 4.0, 5.0), 3.0), Insertion::Applied);
        assert_eq!((s.applied(), s.partly_late(), s.late(), s.empty()), (2, 1, 2, 0));
    }

    #[test]
    fn empty_actions_change_nothing() {
        let mut s = ActionSchedule::new(1);
        s.insert(&win(1, 0.0, 1.0, 1.0), 0.0);
        let before = s.clone();
        assert_eq!(s.insert(&act(2, 0.0, 0.0, &[]), 0.0), Insertion::Empty);
        assert_eq!(s.insert(&act(3, 0.5, 0.5, &[]), 0.0), Insertion::Empty);
        // Zero-length, negative or NaN windows, and a u of the wrong length.
        assert_eq!(s.insert(&act(4, 0.5, 0.0, &[9.0]), 0.0), Insertion::Empty);
        assert_eq!(s.insert(&act(5, 0.5, -1.0, &[9.0]), 0.0), Insertion::Empty);
        assert_eq!(s.insert(&act(6, f64::NAN, 1.0, &[9.0]), 0.0), Insertion::Empty);
        assert_eq!(s.insert(&act(7, 0.5, f64::NAN, &[9.0]), 0.0), Insertion::Empty);
        assert_eq!(s.insert(&act(8, 0.5, 0.5, &[9.0, 9.0]), 0.0), Insertion::Empty);
        assert_eq!(s.empty(), 7);
        assert_eq!(s.windows, before.windows);
        assert_eq!(s.values, before.values);
    }

    #[test]
    fn window_edges_are_bit_exact() {
        // Values whose window edges round: the schedule must hold exactly
        // tau - 0.5*lambda and tau + 0.5*lambda, never a recomputed variant.
        let cases = [
            (0.1, 0.3),
            (2.5625, 0.0625),
            (1.0 / 3.0, 0.2),
            (12345.678901, 0.001953125 * 3.0),
            (0.7, 1e-9),
        ];
        for (k, &(tau, lambda)) in cases.iter().enumerate() {
            let mut s = ActionSchedule::new(1);
            let a = act(k as u64, tau, lambda, &[1.0]);
            s.insert(&a, f64::NEG_INFINITY);
            let (w, _) = s.windows().next().unwrap();
            let start: f64 = tau - 0.5 * lambda;
            let end: f64 = tau + 0.5 * lambda;
            assert_eq!(w.start.to_bits(), start.to_bits(), "start of ({tau}, {lambda})");
            assert_eq!(w.end.to_bits(), end.to_bits(), "end of ({tau}, {lambda})");
            assert_eq!(w.start.to_bits(), a.start().to_bits());
            assert_eq!(w.end.to_bits(), a.end().to_bits());
            // The last instant before `end` is inside, `end` is not.
            assert_eq!(u_at(&s, end.next_down()), 1.0);
            assert_eq!(u_at(&s, end), 0.0);
            assert_eq!(u_at(&s, start), 1.0);
            assert_eq!(u_at(&s, start.next_down()), 0.0);
        }
        // (0.1, 0.3): 0.1 - 0.15 is not -0.05 in binary64.
        let a = act(1, 0.1, 0.3, &[1.0]);
        assert_eq!(a.start(), 0.1 - 0.15);
        // Pieces produced by splitting keep the original edges bit for bit.
        let mut s = ActionSchedule::new(1);
        s.insert(&act(1, 0.1, 0.3, &[1.0]), f64::NEG_INFINITY);
        let inner = act(2, 0.1, 0.1, &[2.0]);
        s.insert(&inner, f64::NEG_INFINITY);
        let e: Vec<_> = s.windows().map(|(w, _)| (w.start.to_bits(), w.end.to_bits())).collect();
        let outer = act(1, 0.1, 0.3, &[1.0]);
        assert_eq!(
            e,
            vec![
                (outer.start().to_bits(), inner.start().to_bits()),
                (inner.start().to_bits(), inner.end().to_bits()),
                (inner.end().to_bits(), outer.end().to_bits()),
            ]
        );
    }

    #[test]
    fn multi_dimensional_controls() {
        let mut s = ActionSchedule::new(3);
        s.insert(&act(1, 1.0, 2.0, &[1.0, 2.0, 3.0]), 0.0);
        s.insert(&act(2, 1.0, 0.5, &[4.0, 5.0, 6.0]), 0.0);
        check(&s);
        let mut out = [9.0; 3];
        s.control(0.25, &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0]);
        s.control(1.0, &mut out);
        assert_eq!(out, [4.0, 5.0, 6.0]);
        s.control(1.5, &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0]);
        s.control(2.0, &mut out);
        assert_eq!(out, [0.0; 3]);
        let got: Vec<_> = s.windows().map(|(w, u)| (w.seq, u.to_vec())).collect();
        assert_eq!(
            got,
            vec![
                (1, vec![1.0, 2.0, 3.0]),
                (2, vec![4.0, 5.0, 6.0]),
                (1, vec![1.0, 2.0, 3.0])
            ]
        );
    }

    #[test]
    #[should_panic(expected = "wrong length")]
    fn control_checks_the_buffer_length() {
        ActionSchedule::new(2).control(0.0, &mut [0.0]);
    }

    #[test]
    fn prune_before_drops_ended_windows() {
        let mut s = ActionSchedule::new(1);
        for k in 0..5 {
            s.insert(&win(k, k as f64, k as f64 + 1.0, k as f64), 0.0);
        }
        s.prune_before(2.0);
        check(&s);
        assert_eq!(s.len(), 3);
        assert_eq!(u_at(&s, 2.5), 2.0);
        s.prune_before(2.5); // the window holding 2.5 stays
        assert_eq!(s.len(), 3);
        s.prune_before(100.0);
        assert!(s.is_empty());
        assert_eq!(s.values.len(), 0);
    }

    #[test]
    fn switch_times_report_each_edge_once_in_order() {
        let mut s = ActionSchedule::new(1);
        s.insert(&win(1, 0.0, 1.0, 1.0), 0.0);
        s.insert(&win(2, 1.0, 2.0, 2.0), 0.0);
        s.insert(&win(3, 3.0, 4.0, 3.0), 0.0);
        let mut sw = vec![];
        s.switch_times(-1.0, 10.0, |t| sw.push(t));
        assert_eq!(sw, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
        let mut sw = vec![];
        s.switch_times(1.0, 3.0, |t| sw.push(t));
        assert_eq!(sw, vec![2.0]);
    }

    /// The schedule against a brute-force model: for every time, the control
    /// of the inserted action with the largest seq whose (clipped) window
    /// holds it.
    #[test]
    fn matches_a_brute_force_model() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for _ in 0..200 {
            let mut s = ActionSchedule::new(1);
            let mut model: Vec<(f64, f64, u64, f64)> = vec![];
            let mut now = 0.0;
            let mut seqs: Vec<u64> = (0..12).collect();
            // Shuffle mildly: reordering by the network.
            for i in 0..seqs.len() {
                let j = rng.gen_range(i..seqs.len().min(i + 3));
                seqs.swap(i, j);
            }
            for &seq in &seqs {
                let start = rng.gen_range(0..40) as f64 * 0.125;
                let len = rng.gen_range(0..12) as f64 * 0.125;
                let a = win(seq, start, start + len, seq as f64 + 1.0);
                let r = s.insert(&a, now);
                check(&s);
                match r {
                    Insertion::Applied | Insertion::PartlyLate => {
                        model.push((a.start().max(now), a.end(), seq, seq as f64 + 1.0))
                    }
                    Insertion::Late => assert!(a.end() <= now),
                    Insertion::Empty => assert_eq!(len, 0.0),
                }
                if rng.gen_bool(0.3) {
                    now += 0.125;
                }
            }
            for k in -4..60 {
                let t = k as f64 * 0.0625;
                let want = model
                    .iter()
                    .filter(|m| m.0 <= t && t < m.1)
                    .max_by_key(|m| m.2)
                    .map_or(0.0, |m| m.3);
                assert_eq!(u_at(&s, t), want, "t = {t}, model {model:?}, schedule {:?}", edges(&s));
            }
        }
    }
}
