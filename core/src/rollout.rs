//! Forward simulation: fixed-step RK4 over a planned grid, with the running cost
//! integrated alongside the state (Mayer form), and, for hybrid models, every
//! guard crossing located by a bracketing root finder and its reset applied.
//!
//! Every node stores g(x) and h(x), so f(x, u) for any u is an affine update, the
//! cubic Hermite interpolant between nodes needs no extra evaluation, and u₂*
//! (eq. 8) needs no extra model call.

use crate::cost::Cost;
use crate::deadline::{Deadline, Halt, ROLLOUT_CHECK};
use crate::error::SacError;
use crate::model::{Location, Matrix, Model, Vector};

/// Marks a node whose successor is not a flow step but a reset at the same time.
pub const NO_EVENT: u16 = u16::MAX;

/// One node of a predicted trajectory.
#[derive(Clone, Copy, Debug)]
pub struct Node<const N: usize, const M: usize> {
    /// Time.
    pub t: f64,
    /// Location (always 0 for smooth models).
    pub q: Location,
    /// Guard index when the step from this node to the next is a reset (t equal),
    /// else [`NO_EVENT`].
    pub event: u16,
    /// State.
    pub x: Vector<N>,
    /// Drift g(x).
    pub g: Vector<N>,
    /// Input matrix h(x).
    pub h: Matrix<N, M>,
    /// D_x f(x, u) with this node's `u` (valid when `has_a`).
    pub a: Matrix<N, N>,
    /// Whether `a` was computed.
    pub has_a: bool,
    /// Control on the step that starts here (u₁ for a nominal prediction).
    pub u: Vector<M>,
    /// ∫ l from the prediction's start to t (plus any prefix the rollout began with).
    pub cost: f64,
    /// Adjoint ρ(t), filled by the backward pass.
    pub rho: Vector<N>,
    /// u₂*(t) (eq. 8), filled after the adjoint.
    pub u2: Vector<M>,
    /// Mode insertion gradient dJ₁/dλ⁺ of u₂*(t) (eq. 4).
    pub mig: f64,
}

impl<const N: usize, const M: usize> Node<N, M> {
    /// f(x, u) at this node for an arbitrary u.
    #[inline]
    pub fn f(&self, u: &Vector<M>) -> Vector<N> {
        self.g + self.h * u
    }
}

/// How a rollout ended, besides its nodes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RolloutEnd {
    /// Guard crossings taken.
    pub events: usize,
    /// Too many crossings: the prediction stopped at the last one (Zeno chatter).
    pub zeno: bool,
    /// A crossing was tangent to its guard (D_xΦ·f ≈ 0), so Π is undefined there.
    pub grazing: bool,
    /// The integrated cost passed `Options::budget` and the rollout stopped early.
    pub over_budget: bool,
}

/// Where a rollout starts.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Start<const N: usize> {
    pub t: f64,
    pub q: Location,
    pub x: Vector<N>,
    pub cost: f64,
}

/// Integration options.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Options {
    /// Add ½uᵀRu to the integrated cost (eq. 19's metric), for plant bookkeeping.
    pub control_cost: bool,
    /// Most guard crossings before declaring Zeno.
    pub max_events: usize,
    /// Root-finding tolerance on event times, in seconds.
    pub event_tol: f64,
    /// Compute D_x f at every node (for the adjoint that follows).
    pub jacobians: bool,
    /// Stop once the integrated cost exceeds this: with l ≥ 0 and m ≥ 0 the
    /// final cost can only be higher, so a line-search trial that crosses its
    /// acceptance threshold is rejected without simulating the rest.
    pub budget: f64,
    /// Keep every node in `out`; when false only the last one is kept (a
    /// line-search trial needs only the final cost, and copying ~1 kB nodes
    /// was a tenth of a hybrid step).
    pub record: bool,
}

/// Runs `model` over the nodes of `plan` from `start`, applying `control(t_mid)`
/// on each planned step, and appends the nodes to `out` (which is cleared).
/// At its first planned step and every [`ROLLOUT_CHECK`] after, it asks `deadline`, and stops with
/// [`Halt::Deadline`] once it has passed (`out` then holds a partial prediction).
#[allow(clippy::too_many_arguments)]
pub(crate) fn rollout<P, const N: usize, const M: usize>(
    model: &P,
    cost: &Cost<N, M>,
    plan: &[f64],
    start: Start<N>,
    control: impl Fn(f64) -> Vector<M>,
    opts: Options,
    out: &mut Vec<Node<N, M>>,
    deadline: &dyn Deadline,
) -> Result<RolloutEnd, Halt>
where
    P: Model<N, M>,
{
    out.clear();
    let mut end = RolloutEnd::default();
    let last = plan.len() - 1;
    // The control of planned step i (constant on it: switches are nodes).
    let control_of = |i: usize| {
        if i < last {
            control(0.5 * (plan[i] + plan[i + 1]))
        } else {
            control(plan[last])
        }
    };
    let mut node = make_node(
        model,
        start.t,
        start.q,
        start.x,
        start.cost,
        control_of(0),
        opts.jacobians,
    );
    // Times of the last ZENO_BURST events, oldest first (a ring).
    let mut burst = [f64::NEG_INFINITY; ZENO_BURST];
    let mut just_reset = false;
    let mut carried = Carried::default();
    for i in 0..last {
        if i.is_multiple_of(ROLLOUT_CHECK) && deadline.passed() {
            out.push(node);
            return Err(Halt::Deadline);
        }
        let b = plan[i + 1];
        let u = node.u;
        loop {
            let hstep = b - node.t;
            let (x1, c1) = rk4(model, cost, &node, &u, hstep, opts.control_cost);
            if P::HYBRID
                && !end.zeno
                && let Some((k, ts)) = first_crossing(model, &node, &u, &x1, hstep, just_reset, &mut carried, opts)
            {
                {
                    // Flow to the crossing, then reset: two nodes at the same time.
                    let (xe, ce) = rk4(model, cost, &node, &u, ts - node.t, opts.control_cost);
                    let (ge, he) = model.affine(ts, node.q, &xe);
                    let fe = ge + he * u;
                    let dphi = model.guard_gradient(ts, node.q, k, &xe);
                    if dphi.dot(&fe).abs() <= 1e-9 * (dphi.norm() * fe.norm()).max(1e-300) {
                        end.grazing = true;
                    }
                    if opts.record {
                        out.push(node);
                        out.push(Node {
                            t: ts,
                            x: xe,
                            g: ge,
                            h: he,
                            cost: ce,
                            event: k as u16,
                            has_a: false,
                            ..node
                        });
                    }
                    let (q2, x2) = model.reset(ts, node.q, k, &xe);
                    advance(&mut node, model, ts, q2, x2, ce, u, opts.jacobians);
                    just_reset = true;
                    // Zeno chatter: too many events in all, or a burst of them
                    // in a vanishing time (a contact the model cannot resolve).
                    let oldest = burst[end.events % ZENO_BURST];
                    burst[end.events % ZENO_BURST] = ts;
                    end.events += 1;
                    if end.events >= opts.max_events || ts - oldest <= ZENO_WINDOW {
                        end.zeno = true;
                    }
                    if b - ts > 0.0 {
                        continue;
                    }
                    break;
                }
            }
            if opts.record {
                out.push(node);
            }
            just_reset = false;
            if !x1.iter().all(|v| v.is_finite()) || !c1.is_finite() {
                return Err(SacError::Diverged { t: b }.into());
            }
            // The values at x1 were taken at node.t + hstep: carry them only if
            // that is b to the bit (a time-varying guard would differ otherwise).
            carried.valid = node.t + hstep == b;
            let q = node.q;
            advance(&mut node, model, b, q, x1, c1, control_of(i + 1), opts.jacobians);
            if c1 > opts.budget {
                end.over_budget = true;
                out.push(node);
                return Ok(end);
            }
            break;
        }
    }
    out.push(node);
    Ok(end)
}

/// A node at (t, q, x) whose outgoing step applies `u`, with g and h, and the
/// Jacobian D_x f(x, u) when the adjoint will need it (computed together so a
/// model can share its trigonometry between them); everything else zero.
#[inline(always)]
fn make_node<P, const N: usize, const M: usize>(
    model: &P,
    t: f64,
    q: Location,
    x: Vector<N>,
    cost: f64,
    u: Vector<M>,
    jacobian: bool,
) -> Node<N, M>
where
    P: Model<N, M>,
{
    let mut node = Node {
        t,
        q,
        event: NO_EVENT,
        x,
        g: Vector::<N>::zeros(),
        h: Matrix::<N, M>::zeros(),
        a: Matrix::<N, N>::zeros(),
        has_a: false,
        u,
        cost,
        rho: Vector::<N>::zeros(),
        u2: Vector::<M>::zeros(),
        mig: 0.0,
    };
    advance(&mut node, model, t, q, x, cost, u, jacobian);
    node
}

/// Moves `node` on to (t, q, x) with outgoing control `u`, in place: the
/// fields a rollout never writes (ρ, u₂*, the mode insertion gradient, and
/// `a` when it computes no Jacobians) keep the zeros [`make_node`] gave them,
/// so every node it stores is what a fresh one would be, without building
/// (and zeroing, and moving) a whole node per step: for the walker's 7×7
/// Jacobian that was 2% of a step in `memset` alone.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn advance<P, const N: usize, const M: usize>(
    node: &mut Node<N, M>,
    model: &P,
    t: f64,
    q: Location,
    x: Vector<N>,
    cost: f64,
    u: Vector<M>,
    jacobian: bool,
) where
    P: Model<N, M>,
{
    if jacobian {
        (node.g, node.h, node.a) = model.affine_jacobian(t, q, &x, &u);
    } else {
        (node.g, node.h) = model.affine(t, q, &x);
    }
    node.t = t;
    node.q = q;
    node.event = NO_EVENT;
    node.x = x;
    node.has_a = jacobian;
    node.u = u;
    node.cost = cost;
}

/// One RK4 step of size `hs` from `n` under constant `u`, with the running cost.
#[inline(always)]
fn rk4<P, const N: usize, const M: usize>(
    model: &P,
    cost: &Cost<N, M>,
    n: &Node<N, M>,
    u: &Vector<M>,
    hs: f64,
    control_cost: bool,
) -> (Vector<N>, f64)
where
    P: Model<N, M>,
{
    let (t, q, x) = (n.t, n.q, n.x);
    let half = 0.5 * hs;
    let k1 = n.f(u);
    let l1 = cost.running(t, &x);
    let x2 = x + k1 * half;
    let k2 = model.dynamics(t + half, q, &x2, u);
    let l2 = cost.running(t + half, &x2);
    let x3 = x + k2 * half;
    let k3 = model.dynamics(t + half, q, &x3, u);
    let l3 = cost.running(t + half, &x3);
    let x4 = x + k3 * hs;
    let k4 = model.dynamics(t + hs, q, &x4, u);
    let l4 = cost.running(t + hs, &x4);
    let sixth = hs / 6.0;
    let x1 = x + (k1 + (k2 + k3) * 2.0 + k4) * sixth;
    let mut c = n.cost + (l1 + 2.0 * (l2 + l3) + l4) * sixth;
    if control_cost {
        c += 0.5 * (u.transpose() * cost.r * u)[0] * hs;
    }
    (x1, c)
}

/// The state of one RK4 step alone: the event search needs no cost, and its
/// states are bit for bit those of [`rk4`].
#[inline(always)]
fn rk4_state<P, const N: usize, const M: usize>(model: &P, n: &Node<N, M>, u: &Vector<M>, hs: f64) -> Vector<N>
where
    P: Model<N, M>,
{
    let (t, q, x) = (n.t, n.q, n.x);
    let half = 0.5 * hs;
    let k1 = n.f(u);
    let k2 = model.dynamics(t + half, q, &(x + k1 * half), u);
    let k3 = model.dynamics(t + half, q, &(x + k2 * half), u);
    let k4 = model.dynamics(t + hs, q, &(x + k3 * hs), u);
    x + (k1 + (k2 + k3) * 2.0 + k4) * (hs / 6.0)
}

/// Guard values carried from one step's end to the next step's start (the
/// same state at the same time, so the same values): most steps cross
/// nothing, and evaluating every guard twice per step showed in profiles.
/// Only the first few guards of a location are carried.
#[derive(Default)]
struct Carried {
    values: [f64; 4],
    valid: bool,
}

/// A burst of this many events within [`ZENO_WINDOW`] seconds is Zeno chatter.
pub const ZENO_BURST: usize = 8;
/// See [`ZENO_BURST`].
pub const ZENO_WINDOW: f64 = 1e-6;

/// The earliest guard of `n.q` that goes from positive to non-positive during the
/// step to `x1`, and its crossing time, located on the RK4 step itself (not on an
/// interpolant) so event times do not depend on where the step started.
///
/// Right after a reset (`just_reset`) the state may sit on a guard of the new
/// location (at or just past zero). If the flow pushes it further out the
/// guard fires at once: the reset landed outside the location's domain (a
/// toe that touches a riser and is pulled off it, say). If the flow lifts it
/// off and it comes back within the same step (a small bounce), the crossing
/// is bracketed from a point where the guard is positive. Skipping either
/// would let the state flow on through the guard unseen.
#[allow(clippy::too_many_arguments)]
fn first_crossing<P, const N: usize, const M: usize>(
    model: &P,
    n: &Node<N, M>,
    u: &Vector<M>,
    x1: &Vector<N>,
    hs: f64,
    just_reset: bool,
    carried: &mut Carried,
    opts: Options,
) -> Option<(usize, f64)>
where
    P: Model<N, M>,
{
    let t1 = n.t + hs;
    let mut best: Option<(usize, f64)> = None;
    let have = carried.valid;
    carried.valid = false;
    for k in 0..model.guard_count(n.q) {
        let p0 = match carried.values.get(k) {
            Some(&v) if have => v,
            _ => model.guard(n.t, n.q, k, &n.x),
        };
        let p1 = model.guard(t1, n.q, k, x1);
        if let Some(slot) = carried.values.get_mut(k) {
            *slot = p1;
        }
        let phi = |s: f64| model.guard(n.t + s, n.q, k, &rk4_state(model, n, u, s));
        // The bracket's positive end: the step's start, or right after a reset
        // that left the state on the guard, a point the flow has lifted off it.
        let (mut a, mut pa) = (0.0, p0);
        if just_reset && p0 <= 0.0 {
            if model.guard_gradient(n.t, n.q, k, &n.x).dot(&n.f(u)) < 0.0 {
                best = Some((k, n.t));
                break;
            }
            if p1 > 0.0 {
                continue;
            }
            // Off the guard and back within the step (a small bounce): find
            // where it is above, scanning down from mid-step.
            let mut s = 0.5 * hs;
            while s > 1e-9 * hs && phi(s) <= 0.0 {
                s *= 0.5;
            }
            pa = phi(s);
            if pa <= 0.0 {
                continue;
            }
            a = s;
        }
        if !(pa > 0.0 && p1 <= 0.0) {
            continue;
        }
        let s = regula_falsi(phi, a, pa, hs, p1, opts.event_tol);
        let ts = n.t + s;
        if best.is_none_or(|(_, tb)| ts < tb) {
            best = Some((k, ts));
        }
    }
    best
}

/// Regula falsi with the Anderson–Björck weighting on [a, b] with
/// f(a) > 0 ≥ f(b): returns the smallest bracket end b with f(b) ≤ 0 once the
/// bracket is below `tol`, so the state reached is on (or just past) the guard
/// and the reset sees a fired guard. Each new point is kept tol/2 inside the
/// bracket, so once the estimate has converged the next evaluation closes the
/// bracket instead of creeping toward it from one side (evaluations per event,
/// Illinois → this: slip 9.8 → 7.8, ball 9.5 → 6.9, walker 12.7 → 11.3).
fn regula_falsi(f: impl Fn(f64) -> f64, mut a: f64, mut fa: f64, mut b: f64, mut fb: f64, tol: f64) -> f64 {
    let margin = 0.5 * tol;
    for _ in 0..200 {
        if b - a <= tol {
            break;
        }
        let mut c = (a * fb - b * fa) / (fb - fa);
        if !(c > a && c < b) {
            c = 0.5 * (a + b);
        }
        let c = c.clamp(a + margin, b - margin);
        let fc = f(c);
        // The retained end's value is scaled by m = 1 − f(c)/f(replaced end)
        // (½ when m ≤ 0), so that end moves next time too.
        if fc > 0.0 {
            let m = 1.0 - fc / fa;
            fb *= if m > 0.0 { m } else { 0.5 };
            a = c;
            fa = fc;
        } else {
            let m = 1.0 - fc / fb;
            fa *= if m > 0.0 { m } else { 0.5 };
            b = c;
            fb = fc;
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::Bounce;

    /// Uniform motion in the plane past a guard that only touches zero:
    /// Φ = x₂ + (x₁ − 1)², tangent to the flow (1, 0) at x₁ = 1.
    struct Skim;
    impl Model<2, 1> for Skim {
        const HYBRID: bool = true;
        fn affine(&self, _t: f64, _q: Location, _x: &Vector<2>) -> (Vector<2>, Matrix<2, 1>) {
            (Vector::<2>::new(1.0, 0.0), Matrix::<2, 1>::zeros())
        }
        fn jacobian(&self, _t: f64, _q: Location, _x: &Vector<2>, _u: &Vector<1>) -> Matrix<2, 2> {
            Matrix::<2, 2>::zeros()
        }
        fn state_names(&self) -> [&'static str; 2] {
            ["x1", "x2"]
        }
        fn control_names(&self) -> [&'static str; 1] {
            ["u"]
        }
        fn locations(&self) -> usize {
            2
        }
        // Location 1, entered by the crossing, has no guard.
        fn guard_count(&self, q: Location) -> usize {
            if q == 0 { 1 } else { 0 }
        }
        fn guard(&self, _t: f64, _q: Location, _k: usize, x: &Vector<2>) -> f64 {
            x[1] + (x[0] - 1.0).powi(2)
        }
        fn reset(&self, _t: f64, _q: Location, _k: usize, x: &Vector<2>) -> (Location, Vector<2>) {
            (1, *x)
        }
        fn guard_gradient(&self, _t: f64, _q: Location, _k: usize, x: &Vector<2>) -> Vector<2> {
            Vector::<2>::new(2.0 * (x[0] - 1.0), 1.0)
        }
    }

    fn run<P: Model<2, 1>>(
        model: &P,
        x0: Vector<2>,
        tf: f64,
        dt: f64,
        max_events: usize,
    ) -> (RolloutEnd, Vec<Node<2, 1>>) {
        let cost = Cost::new(
            Matrix::<2, 2>::zeros(),
            Matrix::<2, 2>::zeros(),
            Matrix::<1, 1>::new(1.0),
            Vector::<2>::zeros(),
            [false; 2],
        );
        let plan: Vec<f64> = (0..=(tf / dt).round() as usize).map(|i| i as f64 * dt).collect();
        let opts = Options {
            control_cost: false,
            max_events,
            event_tol: 1e-12,
            jacobians: false,
            budget: f64::INFINITY,
            record: true,
        };
        let start = Start {
            t: 0.0,
            q: 0,
            x: x0,
            cost: 0.0,
        };
        let mut out = Vec::new();
        let none = crate::deadline::NoDeadline;
        let end = rollout(
            model,
            &cost,
            &plan,
            start,
            |_| Vector::<1>::zeros(),
            opts,
            &mut out,
            &none,
        )
        .unwrap();
        (end, out)
    }

    #[test]
    fn zeno_chatter_is_reported_and_not_looped_on() {
        // With e = 0.5 the bounces pile up at t* = t₁ (1 + 2e / (1 − e)) = 3 t₁
        // ≈ 1.354 s: infinitely many events before 2 s. The burst rule stops it
        // long before the event budget.
        let (end, out) = run(&Bounce(0.5), Vector::<2>::new(1.0, 0.0), 2.0, 0.01, 10_000);
        assert!(end.zeno, "{end:?}");
        assert!(end.events < 60, "stopped after {} events", end.events);
        let t_star = 3.0 * (2.0f64 / 9.81).sqrt();
        let last = out.iter().rev().find(|n| n.event != NO_EVENT).unwrap().t;
        assert!(
            (last - t_star).abs() < 1e-5,
            "last event at {last}, accumulation point {t_star}"
        );
        assert_eq!(out.last().unwrap().t, 2.0, "the rollout still reaches the horizon");
        // Elastic bounces are not Zeno.
        let (end, _) = run(&Bounce(1.0), Vector::<2>::new(1.0, 0.0), 2.0, 0.01, 10_000);
        assert!(!end.zeno && end.events == 2, "{end:?}");
        // And the plain event budget also stops chatter.
        let (end, _) = run(&Bounce(0.5), Vector::<2>::new(1.0, 0.0), 2.0, 0.01, 5);
        assert!(end.zeno && end.events == 5, "{end:?}");
    }

    #[test]
    fn a_tangent_crossing_is_reported_as_grazing() {
        let (end, _) = run(&Skim, Vector::<2>::new(0.0, 0.0), 2.0, 0.25, 100);
        assert!(end.grazing && end.events == 1, "{end:?}");
        // Crossing transversally (the guard shifted down) is not grazing.
        let (end, _) = run(&Skim, Vector::<2>::new(0.0, -0.01), 2.0, 0.25, 100);
        assert!(!end.grazing && end.events == 1, "{end:?}");
    }

    #[test]
    fn regula_falsi_finds_roots_to_tolerance() {
        for r in [0.1, 0.3333, 0.9, 0.999999] {
            let f = |s: f64| r - s; // positive before r
            let s = regula_falsi(f, 0.0, f(0.0), 1.0, f(1.0), 1e-13);
            assert!((s - r).abs() < 1e-12, "{s} vs {r}");
            assert!(f(s) <= 0.0);
        }
        let g = |s: f64| (1.0 - s * s * s) * 3.0; // curved
        let s = regula_falsi(g, 0.0, g(0.0), 2.0, g(2.0), 1e-13);
        assert!((s - 1.0).abs() < 1e-12);
    }

    #[test]
    fn regula_falsi_closes_the_bracket_in_few_evaluations() {
        // A guard along a 20 ms step, gently curved (a falling toe, say), to
        // the rollout's 1e-12 s: Illinois needs 6 to 8 evaluations on these.
        let calls = std::cell::Cell::new(0);
        let h = 0.02;
        for r in [0.0031, 0.0102, 0.0197] {
            let f = |s: f64| {
                calls.set(calls.get() + 1);
                (r - s) * (1.0 + 30.0 * (s + r))
            };
            calls.set(0);
            let s = regula_falsi(f, 0.0, f(0.0), h, f(h), 1e-12);
            assert!(s >= r && s - r <= 1e-12, "{s} vs {r}");
            assert!(calls.get() - 2 <= 6, "{} evaluations for r = {r}", calls.get() - 2);
        }
    }
}
