//! The model interface: control-affine dynamics f = g(x) + h(x) u (eq. 2), their
//! Jacobian D_x f, and (for hybrid impulsive systems, Sec. IV-A) guards and resets.
//!
//! A smooth model is a hybrid model with one location and no guards. It leaves
//! [`Model::HYBRID`] at `false`, which removes every event check from the rollouts
//! at compile time, so smooth models pay nothing for the hybrid machinery.

use nalgebra::{SMatrix, SVector};

/// Index of a hybrid location q ∈ Q. Smooth models only ever see location 0.
pub type Location = u16;

/// Shorthand for the statically sized column vectors used throughout the crate.
pub type Vector<const D: usize> = SVector<f64, D>;
/// Shorthand for the statically sized matrices used throughout the crate.
pub type Matrix<const R: usize, const C: usize> = SMatrix<f64, R, C>;

/// A control-affine dynamical system with `N` states and `M` controls.
///
/// Implementations must be pure: the same arguments give the same result, with no
/// interior mutability, so that a step is deterministic and a model can be shared.
pub trait Model<const N: usize, const M: usize>: Send + Sync {
    /// Drift g(t, x) and input matrix h(t, x) at location `q`, so that
    /// f(t, x, u) = g + h u.
    fn affine(&self, t: f64, q: Location, x: &Vector<N>) -> (Vector<N>, Matrix<N, M>);

    /// The Jacobian D_x f(t, x, u) at location `q`.
    fn jacobian(&self, t: f64, q: Location, x: &Vector<N>, u: &Vector<M>) -> Matrix<N, N>;

    /// g, h and D_x f(t, x, u) together. Override to share work (typically the
    /// trigonometry) between them; the default calls the two methods.
    #[inline]
    fn affine_jacobian(
        &self,
        t: f64,
        q: Location,
        x: &Vector<N>,
        u: &Vector<M>,
    ) -> (Vector<N>, Matrix<N, M>, Matrix<N, N>) {
        let (g, h) = self.affine(t, q, x);
        (g, h, self.jacobian(t, q, x, u))
    }

    /// The dynamics f(t, x, u) = g + h u. Override when a cheaper form exists.
    #[inline]
    fn dynamics(&self, t: f64, q: Location, x: &Vector<N>, u: &Vector<M>) -> Vector<N> {
        let (g, h) = self.affine(t, q, x);
        g + h * u
    }

    /// Names of the state components, in order.
    fn state_names(&self) -> [&str; N];

    /// Names of the control components, in order.
    fn control_names(&self) -> [&str; M];

    /// Which state components are angles: tracking errors on them wrap to [-π, π]
    /// (the paper's footnote 9). The dynamics always see the unwrapped state.
    fn angles(&self) -> [bool; N] {
        [false; N]
    }

    // ---- Hybrid impulsive systems (Sec. IV). Smooth models keep the defaults. ----

    /// Whether the model has guards at all. When `false`, rollouts never evaluate
    /// guards and the adjoint never jumps.
    const HYBRID: bool = false;

    /// Number of locations |Q|; states name one of 0..locations().
    fn locations(&self) -> usize {
        1
    }

    /// Number of guards Φ_{q,q'} leaving location `q`.
    fn guard_count(&self, _q: Location) -> usize {
        0
    }

    /// Value of guard `k` of location `q`. A transition fires when the value goes
    /// from positive to zero or below along the flow.
    fn guard(&self, _t: f64, _q: Location, _k: usize, _x: &Vector<N>) -> f64 {
        f64::INFINITY
    }

    /// Gradient D_x Φ of guard `k` of location `q` (as a column vector).
    fn guard_gradient(&self, _t: f64, _q: Location, _k: usize, _x: &Vector<N>) -> Vector<N> {
        Vector::<N>::zeros()
    }

    /// Reset Ω_{q,q'} applied when guard `k` of location `q` fires: the next
    /// location and the state just after the transition.
    fn reset(&self, _t: f64, q: Location, _k: usize, x: &Vector<N>) -> (Location, Vector<N>) {
        (q, *x)
    }

    /// Jacobian D_x Ω of the reset taken when guard `k` of location `q` fires.
    fn reset_jacobian(&self, _t: f64, _q: Location, _k: usize, _x: &Vector<N>) -> Matrix<N, N> {
        Matrix::<N, N>::identity()
    }
}

/// Wraps an angle to [-π, π].
#[inline(always)]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    if (-PI..=PI).contains(&a) { a } else { wrap_far(a) }
}

#[inline(never)]
fn wrap_far(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = rem_tau(a + PI) - PI;
    // rem_euclid can return TAU - ε rounding to exactly TAU for tiny negative inputs.
    if w < -PI { w + TAU } else { w }
}

/// `b.rem_euclid(TAU)`, bit for bit, without `fmod` within one turn either
/// side: an angle that went once around (a pendulum swung up the other way)
/// is wrapped at every cost evaluation, and `fmod` is most of that cost.
/// On [TAU, 2 TAU) the remainder is b − TAU, which is exact (Sterbenz); on
/// (−TAU, 0) `rem_euclid` itself returns the rounded b + TAU.
#[inline(always)]
fn rem_tau(b: f64) -> f64 {
    use std::f64::consts::TAU;
    if (TAU..2.0 * TAU).contains(&b) {
        b - TAU
    } else if b < 0.0 && b > -TAU {
        b + TAU
    } else {
        b.rem_euclid(TAU)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_range_and_preserves_direction() {
        for &(a, w) in &[
            (0.0, 0.0),
            (PI, PI),
            (-PI, -PI),
            (3.0 * PI / 2.0, -PI / 2.0),
            (-3.0 * PI / 2.0, PI / 2.0),
            (7.0, 7.0 - 2.0 * PI),
            (-7.0, -7.0 + 2.0 * PI),
            (100.0 * PI + 0.5, 0.5),
        ] {
            assert!((wrap_angle(a) - w).abs() < 1e-9, "wrap({a}) = {} != {w}", wrap_angle(a));
        }
        for i in -1000..1000 {
            let a = i as f64 * 0.0173;
            let w = wrap_angle(a);
            assert!((-PI..=PI).contains(&w));
            assert!(((a - w) / (2.0 * PI)).fract().abs() < 1e-9 || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9);
        }
    }

    #[test]
    fn the_fast_remainder_is_rem_euclid_bit_for_bit() {
        use std::f64::consts::TAU;
        // The branch edges and their neighbours, several turns out, and a
        // sweep of pseudo-random values at every scale.
        let mut xs = vec![0.0, -0.0, f64::MIN_POSITIVE, -f64::MIN_POSITIVE, 1e300, -1e300];
        for k in -6..=6 {
            let edge = k as f64 * TAU;
            let mut up = edge;
            let mut down = edge;
            for _ in 0..64 {
                xs.extend([up, down]);
                up = up.next_up();
                down = down.next_down();
            }
        }
        let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
        for i in 0..400_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let unit = (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            xs.push(unit * [8.0 * TAU, 40.0, 1e6, 1e-3][i % 4]);
        }
        for b in xs {
            let (fast, reference) = (rem_tau(b), b.rem_euclid(TAU));
            assert_eq!(
                fast.to_bits(),
                reference.to_bits(),
                "rem_tau({b:e}) = {fast:e}, rem_euclid {reference:e}"
            );
        }
    }
}
