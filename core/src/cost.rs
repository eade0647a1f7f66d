//! The quadratic tracking cost (eq. 12):
//!
//! J₁ = ½ ∫ₜ₀^ₜf ‖e(t)‖²_{Q(x)} dt + ½ ‖e(t_f)‖²_{P₁},  e = x − x_d(t),
//!
//! with angle components of e wrapped to [-π, π], a reference x_d(t) that may vary
//! in time, and a state-dependent Q(x) = Q₀ + Σ barrier terms, the paper's way of
//! keeping the cart inside [-2, 2] m with the weight (x_c/2)⁸ (Sec. III-A1).
//! R is the control metric of l₂ (eq. 6); it does not enter J₁. A model may add
//! one [`Penalty`] p(x) to l₁ where a constraint couples several components
//! (not in the paper; the SLIP's terrain clearance).

use std::fmt;
use std::sync::Arc;

use crate::model::{Matrix, Vector, wrap_angle};

/// A desired trajectory x_d(t).
#[derive(Clone)]
pub enum Reference<const N: usize> {
    /// A fixed goal.
    Constant(Vector<N>),
    /// Samples (t, x_d) interpolated linearly and held constant outside their span.
    /// Times must increase strictly; [`Cost::validate`] checks it.
    Samples(Arc<[(f64, Vector<N>)]>),
    /// An arbitrary function of time (e.g. a parametric path).
    Function(Arc<dyn Fn(f64) -> Vector<N> + Send + Sync>),
    /// A reference that depends on the state as well, with its Jacobian:
    /// (x_d(t, x), D_x x_d). The SLIP tracks a height above the terrain under
    /// the body this way. Gradients include the (I − D_x x_d)ᵀ factor.
    OfState(StateReference<N>),
    /// A goal recomputed from the measured state at each sampling instant and
    /// held over the horizon: x_d = law(t₀, x₀), its Jacobian unused. The
    /// authors' SLIP tracks "the terrain under the toe now, plus a height" this
    /// way, so a step edge ahead does not pull the prediction. [`Reference::hold`]
    /// sets `value`.
    Held {
        /// x_d(t₀, x₀) (the Jacobian is ignored).
        law: StateReference<N>,
        /// The goal held since the last [`Reference::hold`].
        value: Vector<N>,
    },
}

/// x_d(t, x) and D_x x_d(t, x).
pub type StateReference<const N: usize> = Arc<dyn Fn(f64, &Vector<N>) -> (Vector<N>, Matrix<N, N>) + Send + Sync>;

/// An extra running cost p(x) ≥ 0 with its gradient D_x p, added to l₁. The
/// barriers of Q(x) weigh one state component each; a penalty can weigh a
/// function of several, such as the SLIP body's clearance over the terrain
/// under it (z − z_G(x)).
#[derive(Clone)]
pub struct Penalty<const N: usize>(pub Arc<PenaltyFn<N>>);

/// p(x) and D_x p(x).
pub type PenaltyFn<const N: usize> = dyn Fn(&Vector<N>) -> (f64, Vector<N>) + Send + Sync;

impl<const N: usize> fmt::Debug for Penalty<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Penalty(..)")
    }
}

impl<const N: usize> fmt::Debug for Reference<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reference::Constant(x) => f.debug_tuple("Constant").field(&x.as_slice()).finish(),
            Reference::Samples(s) => write!(f, "Samples({} points)", s.len()),
            Reference::Function(_) => f.write_str("Function(..)"),
            Reference::OfState(_) => f.write_str("OfState(..)"),
            Reference::Held { value, .. } => f.debug_struct("Held").field("value", &value.as_slice()).finish(),
        }
    }
}

impl<const N: usize> Reference<N> {
    /// x_d(t) (a state-dependent reference is evaluated at the zero state;
    /// use [`Reference::at_state`]).
    #[inline(always)]
    pub fn at(&self, t: f64) -> Vector<N> {
        match self {
            Reference::Constant(x) => *x,
            _ => self.at_varying(t),
        }
    }

    // Out of line so the constant goal, by far the common case, inlines.
    #[inline(never)]
    fn at_varying(&self, t: f64) -> Vector<N> {
        match self {
            Reference::Constant(x) => *x,
            Reference::Samples(s) => {
                let i = s.partition_point(|(ts, _)| *ts <= t);
                if i == 0 {
                    s[0].1
                } else if i == s.len() {
                    s[s.len() - 1].1
                } else {
                    let (t0, x0) = s[i - 1];
                    let (t1, x1) = s[i];
                    x0 + (x1 - x0) * ((t - t0) / (t1 - t0))
                }
            }
            Reference::Function(f) => f(t),
            Reference::OfState(f) => f(t, &Vector::<N>::zeros()).0,
            Reference::Held { value, .. } => *value,
        }
    }

    /// Re-evaluates a [`Reference::Held`] goal at the sampling instant (t₀, x₀);
    /// a no-op for every other kind.
    #[inline]
    pub fn hold(&mut self, t0: f64, x0: &Vector<N>) {
        if let Reference::Held { law, value } = self {
            *value = law(t0, x0).0;
        }
    }

    /// x_d(t, x).
    #[inline(always)]
    pub fn at_state(&self, t: f64, x: &Vector<N>) -> Vector<N> {
        match self {
            Reference::Constant(g) => *g,
            Reference::Held { value, .. } => *value,
            Reference::OfState(f) => f(t, x).0,
            _ => self.at_varying(t),
        }
    }
}

/// One state-dependent term of Q(x): adds `((x[of_state] − center) / scale)^power`
/// to the diagonal entry `Q[index][index]`. With `index = of_state = 2`,
/// `scale = 2`, `power = 8` it is the paper's cart barrier (x_c/2)⁸.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Barrier {
    /// Diagonal entry of Q that the term adds to.
    pub index: usize,
    /// State component the term depends on.
    pub of_state: usize,
    /// Offset subtracted from the state before scaling.
    pub center: f64,
    /// Divisor of the offset state; larger means a wider allowed region.
    pub scale: f64,
    /// Even power ≥ 2 so the weight is non-negative and smooth.
    pub power: u32,
}

/// The tracking cost J₁ of eq. 12 plus the control metric R of eq. 6.
#[derive(Clone, Debug)]
pub struct Cost<const N: usize, const M: usize> {
    /// Constant part of the running weight Q (symmetric, positive semi-definite).
    pub q: Matrix<N, N>,
    /// State-dependent additions to Q's diagonal.
    pub barriers: Vec<Barrier>,
    /// Terminal weight P₁ (symmetric, positive semi-definite).
    pub p1: Matrix<N, N>,
    /// Control metric R of l₂ (symmetric, positive definite).
    pub r: Matrix<M, M>,
    /// The reference x_d(t).
    pub reference: Reference<N>,
    /// An extra running cost beyond the paper's quadratic form, if any.
    pub penalty: Option<Penalty<N>>,
    /// Which error components wrap to [-π, π] (normally the model's angles).
    pub angles: [bool; N],
    /// Q's diagonal when Q is diagonal, set by [`Cost::prepare`]: the quadratic
    /// form is then N multiplies instead of N² (most of a rollout's cost for
    /// the 7- and 8-state hybrid models).
    #[doc(hidden)]
    pub q_diag: Option<Vector<N>>,
}

impl<const N: usize, const M: usize> Cost<N, M> {
    /// A cost with constant Q, no barriers and a constant goal.
    pub fn new(q: Matrix<N, N>, p1: Matrix<N, N>, r: Matrix<M, M>, goal: Vector<N>, angles: [bool; N]) -> Self {
        Cost {
            q,
            barriers: Vec::new(),
            p1,
            r,
            reference: Reference::Constant(goal),
            penalty: None,
            angles,
            q_diag: None,
        }
    }

    /// Caches what the hot path can use (Q's diagonal, when Q is diagonal).
    /// Controllers and plants call it when they take the cost over; a cost
    /// whose Q is changed afterwards must be prepared again.
    pub fn prepare(&mut self) {
        let d = self.q.diagonal();
        self.q_diag = (self.q == Matrix::<N, N>::from_diagonal(&d)).then_some(d);
    }

    /// Q e, using the cached diagonal when there is one.
    #[inline(always)]
    fn q_times(&self, e: &Vector<N>) -> Vector<N> {
        match &self.q_diag {
            Some(d) => d.component_mul(e),
            None => self.q * e,
        }
    }

    /// The tracking error e = x − x_d(t), with angle components wrapped.
    #[inline(always)]
    pub fn error(&self, t: f64, x: &Vector<N>) -> Vector<N> {
        let mut e = x - self.reference.at_state(t, x);
        for i in 0..N {
            if self.angles[i] {
                e[i] = wrap_angle(e[i]);
            }
        }
        e
    }

    #[inline]
    fn weight_diag_extra(&self, x: &Vector<N>) -> Vector<N> {
        let mut d = Vector::<N>::zeros();
        for b in &self.barriers {
            d[b.index] += ((x[b.of_state] - b.center) / b.scale).powi(b.power as i32);
        }
        d
    }

    /// Running cost l₁ = ½ eᵀ Q(x) e.
    #[inline(always)]
    pub fn running(&self, t: f64, x: &Vector<N>) -> f64 {
        let e = self.error(t, x);
        let mut l = 0.5 * e.dot(&self.q_times(&e));
        if !self.barriers.is_empty() {
            let d = self.weight_diag_extra(x);
            for i in 0..N {
                l += 0.5 * d[i] * e[i] * e[i];
            }
        }
        if let Some(p) = &self.penalty {
            l += (p.0)(x).0;
        }
        l
    }

    /// Gradient D_x l₁ (as a column). The wrap is treated as the identity, so the
    /// gradient points at the nearest equivalent goal; the barrier's own derivative
    /// ½ eᵢ² ∂Qᵢᵢ/∂x is included.
    #[inline]
    pub fn running_gradient(&self, t: f64, x: &Vector<N>) -> Vector<N> {
        let e = self.error(t, x);
        // Q is symmetric, so D_e (½ eᵀQe) = Q e; the barrier adds w eᵢ.
        let mut v = self.q_times(&e);
        for b in &self.barriers {
            let s = (x[b.of_state] - b.center) / b.scale;
            v[b.index] += s.powi(b.power as i32) * e[b.index];
        }
        let mut g = self.chain(t, x, v);
        // The barrier weight's own derivative, ½ eᵢ² ∂wᵢ/∂x.
        for b in &self.barriers {
            let s = (x[b.of_state] - b.center) / b.scale;
            let dw = b.power as f64 * s.powi(b.power as i32 - 1) / b.scale;
            g[b.of_state] += 0.5 * dw * e[b.index] * e[b.index];
        }
        if let Some(p) = &self.penalty {
            g += (p.0)(x).1;
        }
        g
    }

    /// (D_x e)ᵀ v: v itself unless the reference depends on the state.
    #[inline(always)]
    fn chain(&self, t: f64, x: &Vector<N>, v: Vector<N>) -> Vector<N> {
        match &self.reference {
            Reference::OfState(f) => v - f(t, x).1.tr_mul(&v),
            _ => v,
        }
    }

    /// Terminal cost m = ½ e(t_f)ᵀ P₁ e(t_f).
    #[inline]
    pub fn terminal(&self, t: f64, x: &Vector<N>) -> f64 {
        let e = self.error(t, x);
        0.5 * (e.transpose() * self.p1 * e)[0]
    }

    /// Gradient D_x m = P₁ e(t_f), the adjoint's terminal condition.
    #[inline]
    pub fn terminal_gradient(&self, t: f64, x: &Vector<N>) -> Vector<N> {
        self.chain(t, x, self.p1 * self.error(t, x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_grad<const N: usize>(f: impl Fn(&Vector<N>) -> f64, x: &Vector<N>) -> Vector<N> {
        let mut g = Vector::<N>::zeros();
        for i in 0..N {
            let h = 1e-6 * (1.0 + x[i].abs());
            let mut xp = *x;
            let mut xm = *x;
            xp[i] += h;
            xm[i] -= h;
            g[i] = (f(&xp) - f(&xm)) / (2.0 * h);
        }
        g
    }

    #[test]
    fn gradients_match_finite_differences_including_the_barrier() {
        let mut c = Cost::<4, 1>::new(
            Matrix::<4, 4>::from_diagonal(&Vector::<4>::new(200.0, 0.0, 0.0, 50.0)),
            Matrix::<4, 4>::from_diagonal(&Vector::<4>::new(3.0, 1.0, 0.5, 0.0)),
            Matrix::<1, 1>::new(0.3),
            Vector::<4>::new(0.0, 0.0, 0.1, 0.0),
            [true, false, false, false],
        );
        c.barriers.push(Barrier {
            index: 2,
            of_state: 2,
            center: 0.0,
            scale: 2.0,
            power: 8,
        });
        for x in [
            Vector::<4>::new(0.3, -1.0, 1.7, 0.2),
            Vector::<4>::new(3.0, 2.0, -1.2, -0.7),
            Vector::<4>::new(-2.5, 0.1, 0.4, 1.1),
        ] {
            let g = c.running_gradient(0.0, &x);
            let gf = fd_grad(|y| c.running(0.0, y), &x);
            assert!((g - gf).norm() < 1e-5 * (1.0 + g.norm()), "{g} vs {gf}");
            let gt = c.terminal_gradient(0.0, &x);
            let gtf = fd_grad(|y| c.terminal(0.0, y), &x);
            assert!((gt - gtf).norm() < 1e-5 * (1.0 + gt.norm()));
        }
    }

    #[test]
    fn a_penalty_adds_its_value_and_gradient_to_the_running_cost() {
        let mut c = Cost::<2, 1>::new(
            Matrix::<2, 2>::identity(),
            Matrix::<2, 2>::zeros(),
            Matrix::<1, 1>::new(1.0),
            Vector::<2>::zeros(),
            [false; 2],
        );
        let x = Vector::<2>::new(0.3, -0.8);
        let (l0, g0) = (c.running(0.0, &x), c.running_gradient(0.0, &x));
        // p = (x₀ x₁)², a function of two components no barrier can express.
        c.penalty = Some(Penalty(Arc::new(|x: &Vector<2>| {
            let s = x[0] * x[1];
            (s * s, Vector::<2>::new(2.0 * s * x[1], 2.0 * s * x[0]))
        })));
        assert!((c.running(0.0, &x) - l0 - 0.0576).abs() < 1e-15);
        let g = c.running_gradient(0.0, &x);
        assert!((g - g0 - Vector::<2>::new(2.0 * -0.24 * -0.8, 2.0 * -0.24 * 0.3)).norm() < 1e-15);
        let gf = fd_grad(|y| c.running(0.0, y), &x);
        assert!((g - gf).norm() < 1e-6, "{g} vs {gf}");
        // The terminal cost is the paper's P₁ form only.
        assert_eq!(c.terminal(0.0, &x), 0.0);
    }

    #[test]
    fn state_dependent_references_have_their_jacobian_in_the_gradient() {
        // Track z − terrain(x) = 1 with terrain(x) = 0.3 sin 2x: x_d = (x, 0.3 sin 2x + 1).
        let mut c = Cost::<2, 1>::new(
            Matrix::<2, 2>::new(2.0, 0.3, 0.3, 5.0),
            Matrix::<2, 2>::new(1.0, 0.0, 0.0, 3.0),
            Matrix::<1, 1>::new(1.0),
            Vector::<2>::zeros(),
            [false, false],
        );
        c.reference = Reference::OfState(Arc::new(|_t, x: &Vector<2>| {
            let xd = Vector::<2>::new(x[0], 0.3 * (2.0 * x[0]).sin() + 1.0);
            let d = Matrix::<2, 2>::new(1.0, 0.0, 0.6 * (2.0 * x[0]).cos(), 0.0);
            (xd, d)
        }));
        for x in [Vector::<2>::new(0.3, 1.7), Vector::<2>::new(-1.2, 0.4)] {
            let g = c.running_gradient(0.0, &x);
            assert!((g - fd_grad(|y| c.running(0.0, y), &x)).norm() < 1e-5 * (1.0 + g.norm()));
            let gt = c.terminal_gradient(0.0, &x);
            assert!((gt - fd_grad(|y| c.terminal(0.0, y), &x)).norm() < 1e-5 * (1.0 + gt.norm()));
        }
    }

    #[test]
    fn angle_errors_wrap_to_the_nearest_goal() {
        let c = Cost::<2, 1>::new(
            Matrix::<2, 2>::identity(),
            Matrix::<2, 2>::zeros(),
            Matrix::<1, 1>::new(1.0),
            Vector::<2>::zeros(),
            [true, false],
        );
        let e = c.error(0.0, &Vector::<2>::new(2.0 * std::f64::consts::PI - 0.1, 0.0));
        assert!((e[0] + 0.1).abs() < 1e-12);
    }

    #[test]
    fn held_references_follow_the_sample_not_the_prediction() {
        let mut r = Reference::<2>::Held {
            law: Arc::new(|_t, x: &Vector<2>| (Vector::<2>::new(0.0, x[0] + 1.0), Matrix::<2, 2>::zeros())),
            value: Vector::<2>::zeros(),
        };
        r.hold(0.0, &Vector::<2>::new(2.0, 0.0));
        assert_eq!(r.at_state(0.3, &Vector::<2>::new(5.0, 1.0))[1], 3.0);
        r.hold(0.01, &Vector::<2>::new(-1.0, 0.0));
        assert_eq!(r.at(0.3)[1], 0.0);
    }

    #[test]
    fn sampled_reference_interpolates_and_holds() {
        let r = Reference::<1>::Samples(Arc::from(vec![
            (0.0, Vector::<1>::new(0.0)),
            (1.0, Vector::<1>::new(2.0)),
        ]));
        assert_eq!(r.at(-1.0)[0], 0.0);
        assert!((r.at(0.25)[0] - 0.5).abs() < 1e-12);
        assert_eq!(r.at(5.0)[0], 2.0);
    }
}
