//! Saturating u₂*(τ) to the control bounds: the Appendix's three methods.
//!
//! With Γ = ρᵀh(x) (a row), the mode insertion gradient of an action u against
//! the nominal u₁ is Γ(u − u₁) (eq. 49). Each method returns a feasible u; when the
//! method's precondition holds and u₁ = 0, the result keeps Γu < 0 or is zero.

use crate::config::{Bounds, Saturation};
use crate::model::{Matrix, Vector};

/// Saturates `u` (the unconstrained u₂*(τ)) with `method`.
///
/// `gamma` is Γᵀ, `u1` the nominal control at τ, `alpha` α_d and `r` R; the QP
/// uses them to minimize l₂ (eq. 6) over the box exactly.
pub fn saturate<const M: usize>(
    method: Saturation,
    u: &Vector<M>,
    gamma: &Vector<M>,
    u1: &Vector<M>,
    alpha: f64,
    r: &Matrix<M, M>,
    bounds: &Bounds<M>,
) -> Vector<M> {
    match method {
        Saturation::Elementwise => bounds.clamp(u),
        Saturation::VectorScaling => scale_into(u, bounds),
        Saturation::BoxQp => {
            // l₂(u) = ½(Γ(u − u₁) − α)² + ½ uᵀRu  =  ½ uᵀHu + cᵀu + const.
            let h = gamma * gamma.transpose() + r;
            let c = -gamma * (gamma.dot(u1) + alpha);
            box_qp(&h, &c, bounds).x
        }
    }
}

/// Prop. 2: the largest s ∈ [0, 1] with s·u inside the box.
fn scale_into<const M: usize>(u: &Vector<M>, b: &Bounds<M>) -> Vector<M> {
    let mut s = 1.0_f64;
    for k in 0..M {
        if u[k] > b.max[k] {
            s = s.min(b.max[k] / u[k]);
        } else if u[k] < b.min[k] {
            s = s.min(b.min[k] / u[k]);
        }
    }
    u * s.max(0.0)
}

/// Result of [`box_qp`].
#[derive(Clone, Copy, Debug)]
pub struct QpSolution<const M: usize> {
    /// The minimizer.
    pub x: Vector<M>,
    /// Active-set iterations used.
    pub iterations: u32,
}

/// Minimizes ½ xᵀHx + cᵀx over the box `b`, for symmetric positive definite H.
///
/// A primal active-set method: exact in finitely many iterations for a strictly
/// convex problem, allocation-free, and fast for the handful of controls SAC has.
pub fn box_qp<const M: usize>(h: &Matrix<M, M>, c: &Vector<M>, b: &Bounds<M>) -> QpSolution<M> {
    // Active set: 0 free, -1 at lower bound, +1 at upper bound.
    let mut active = [0i8; M];
    // Start from the projected unconstrained minimizer; it is feasible.
    let mut x = match h.cholesky() {
        Some(ch) => b.clamp(&ch.solve(&(-c))),
        None => b.clamp(&Vector::<M>::zeros()),
    };
    for k in 0..M {
        if x[k] <= b.min[k] {
            x[k] = b.min[k];
            active[k] = -1;
        } else if x[k] >= b.max[k] {
            x[k] = b.max[k];
            active[k] = 1;
        }
    }
    let max_iter = 4 * M as u32 + 16;
    let mut it = 0;
    while it < max_iter {
        it += 1;
        // Minimize over the free components with the active ones fixed.
        let mut hr = *h;
        let mut rhs = -c;
        for k in 0..M {
            if active[k] != 0 {
                for j in 0..M {
                    if j != k && active[j] == 0 {
                        rhs[j] -= h[(j, k)] * x[k];
                    }
                }
            }
        }
        for k in 0..M {
            if active[k] != 0 {
                for j in 0..M {
                    hr[(k, j)] = 0.0;
                    hr[(j, k)] = 0.0;
                }
                hr[(k, k)] = 1.0;
                rhs[k] = x[k];
            }
        }
        let target = match hr.cholesky() {
            Some(ch) => ch.solve(&rhs),
            None => break,
        };
        // Walk from x toward the target, stopping at the first bound met.
        let mut step = 1.0_f64;
        let mut blocking = None;
        for k in 0..M {
            if active[k] != 0 {
                continue;
            }
            let d = target[k] - x[k];
            if d > 0.0 && target[k] > b.max[k] {
                let s = (b.max[k] - x[k]) / d;
                if s < step {
                    step = s;
                    blocking = Some((k, 1i8));
                }
            } else if d < 0.0 && target[k] < b.min[k] {
                let s = (b.min[k] - x[k]) / d;
                if s < step {
                    step = s;
                    blocking = Some((k, -1i8));
                }
            }
        }
        x += (target - x) * step.max(0.0);
        if let Some((k, side)) = blocking {
            active[k] = side;
            x[k] = if side > 0 { b.max[k] } else { b.min[k] };
            continue;
        }
        // At the subspace minimizer: release the active bound whose multiplier has
        // the wrong sign, if any.
        let g = h * x + c;
        let mut worst = None;
        let mut worst_v = 0.0;
        for k in 0..M {
            // At a lower bound, optimality needs g ≥ 0; at an upper bound, g ≤ 0.
            let v = match active[k] {
                -1 => -g[k],
                1 => g[k],
                _ => 0.0,
            };
            if v > worst_v + 1e-14 * (1.0 + g[k].abs()) {
                worst_v = v;
                worst = Some(k);
            }
        }
        match worst {
            Some(k) => active[k] = 0,
            None => break,
        }
    }
    QpSolution { x, iterations: it }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// KKT conditions of the box QP at x, to a tolerance.
    fn kkt_holds<const M: usize>(h: &Matrix<M, M>, c: &Vector<M>, b: &Bounds<M>, x: &Vector<M>) -> bool {
        let g = h * x + c;
        let tol = 1e-9 * (1.0 + g.norm() + c.norm());
        (0..M).all(|k| {
            let at_lo = (x[k] - b.min[k]).abs() <= 1e-12 * (1.0 + b.min[k].abs());
            let at_hi = (x[k] - b.max[k]).abs() <= 1e-12 * (1.0 + b.max[k].abs());
            let inside = x[k] >= b.min[k] - 1e-12 && x[k] <= b.max[k] + 1e-12;
            inside && (g[k].abs() <= tol || (at_lo && g[k] >= -tol) || (at_hi && g[k] <= tol))
        })
    }

    /// A tiny deterministic generator, so the tests need no RNG crate.
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    #[test]
    fn box_qp_satisfies_kkt_on_random_problems() {
        let mut rng = Lcg(7);
        for _ in 0..2000 {
            let a = Matrix::<3, 3>::from_fn(|_, _| rng.next());
            let h = a * a.transpose() + Matrix::<3, 3>::identity() * 0.05;
            let c = Vector::<3>::from_fn(|_, _| 5.0 * rng.next());
            let lo = Vector::<3>::from_fn(|_, _| -rng.next().abs() * 2.0);
            let hi = Vector::<3>::from_fn(|_, _| rng.next().abs() * 2.0);
            let b = Bounds { min: lo, max: hi };
            let s = box_qp(&h, &c, &b);
            assert!(kkt_holds(&h, &c, &b, &s.x), "KKT fails: H={h} c={c} x={}", s.x);
        }
    }

    #[test]
    fn box_qp_matches_unconstrained_when_inactive() {
        let h = Matrix::<2, 2>::new(2.0, 0.5, 0.5, 1.0);
        let c = Vector::<2>::new(-0.1, 0.2);
        let b = Bounds::<2>::none();
        let s = box_qp(&h, &c, &b);
        let exact = h.cholesky().unwrap().solve(&(-c));
        assert!((s.x - exact).norm() < 1e-12);
    }

    fn mig<const M: usize>(gamma: &Vector<M>, u: &Vector<M>) -> f64 {
        gamma.dot(u)
    }

    #[test]
    fn every_method_keeps_descent_when_its_precondition_holds() {
        let mut rng = Lcg(11);
        for _ in 0..2000 {
            let gamma = Vector::<3>::from_fn(|_, _| 10.0 * rng.next());
            let alpha = -100.0 * rng.next().abs() - 1.0;
            let c = 0.1 + rng.next().abs();
            let r_scalar = Matrix::<3, 3>::identity() * c;
            let a = Matrix::<3, 3>::from_fn(|_, _| rng.next());
            let r_general = a * a.transpose() + Matrix::<3, 3>::identity() * 0.1;
            let b = Bounds {
                min: Vector::<3>::from_fn(|_, _| -(0.01 + rng.next().abs())),
                max: Vector::<3>::from_fn(|_, _| 0.01 + rng.next().abs()),
            };
            let u1 = Vector::<3>::zeros();
            for (method, r) in [
                (Saturation::Elementwise, r_scalar),
                (Saturation::VectorScaling, r_scalar),
                (Saturation::VectorScaling, r_general),
                (Saturation::BoxQp, r_general),
            ] {
                // u₂* = R⁻¹Γ α / (1 + ΓᵀR⁻¹Γ) for u₁ = 0.
                let rinv = r.try_inverse().unwrap();
                let u = rinv * gamma * (alpha / (1.0 + gamma.dot(&(rinv * gamma))));
                assert!(mig(&gamma, &u) < 0.0);
                let s = saturate(method, &u, &gamma, &u1, alpha, &r, &b);
                for k in 0..3 {
                    assert!(
                        s[k] >= b.min[k] - 1e-12 && s[k] <= b.max[k] + 1e-12,
                        "{method:?} infeasible"
                    );
                }
                assert!(mig(&gamma, &s) < 0.0, "{method:?} lost descent: Γ={gamma} u={u} s={s}");
            }
        }
    }

    #[test]
    fn one_sided_bounds_still_descend_elementwise() {
        // The ball's a_z ∈ [-10, 0]: Prop. 3 allows a bound at zero.
        let gamma = Vector::<2>::new(0.3, -2.0);
        let r = Matrix::<2, 2>::identity();
        let b = Bounds {
            min: Vector::<2>::new(-10.0, -10.0),
            max: Vector::<2>::new(10.0, 0.0),
        };
        let alpha = -50.0;
        let u = gamma * (alpha / (1.0 + gamma.dot(&gamma)));
        let s = saturate(
            Saturation::Elementwise,
            &u,
            &gamma,
            &Vector::<2>::zeros(),
            alpha,
            &r,
            &b,
        );
        assert!(gamma.dot(&s) < 0.0);
        let q = saturate(Saturation::BoxQp, &u, &gamma, &Vector::<2>::zeros(), alpha, &r, &b);
        assert!(gamma.dot(&q) < 0.0);
    }
}
