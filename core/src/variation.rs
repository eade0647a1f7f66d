//! First-order state and cost variations from a needle perturbation of the
//! control (Sec. IV-B to IV-E), propagated forward along a nominal trajectory
//! through its resets by Π (eq. 36). The adjoint is defined so that ρ̄·Ψ̄ stays
//! constant after the perturbation (eq. 38); this module is how that is
//! checked, and how the paper's mass-1d figures (Fig. 10–12) are reproduced.

use crate::adjoint::reset_matrix;
use crate::cost::Cost;
use crate::model::{Model, Vector};
use crate::rollout::{NO_EVENT, Node};

/// The variation at one node after the perturbation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VariationPoint<const N: usize> {
    /// Time.
    pub t: f64,
    /// Direction of the running-cost variation ν(t) (the appended state's).
    pub nu: f64,
    /// Direction of the state variation Ψ(t).
    pub psi: Vector<N>,
    /// ρ̄·Ψ̄ = ν + ρᵀΨ with ρ the node's adjoint (constant after τ, eq. 38).
    pub inner: f64,
}

/// An event the variation crossed, with its predicted time shift.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EventShift {
    /// Nominal event time tᵢ.
    pub t: f64,
    /// d(Δtᵢ)/dε of eq. 33: the event moves by about ε times this.
    pub dt_deps: f64,
}

/// Propagates the variation of a needle perturbation w applied at τ (with
/// direction a) along `nodes`, a nominal trajectory with ρ filled in.
pub fn needle<P, const N: usize, const M: usize>(
    model: &P,
    cost: &Cost<N, M>,
    nodes: &[Node<N, M>],
    tau: f64,
    w: &Vector<M>,
    a: f64,
) -> (Vec<VariationPoint<N>>, Vec<EventShift>)
where
    P: Model<N, M>,
{
    let mut out = Vec::new();
    let mut shifts = Vec::new();
    let Some(first) = nodes.iter().position(|n| n.t >= tau - 1e-12 && n.event == NO_EVENT) else {
        return (out, shifts);
    };
    let n0 = &nodes[first];
    // Eq. 26: Ψ(τ) = (f(x(τ), w) − f(x(τ), u(τ))) a; the running cost does not
    // depend on u, so ν(τ) = 0.
    let mut psi = (n0.f(w) - n0.f(&n0.u)) * a;
    let mut nu = 0.0;
    out.push(VariationPoint {
        t: n0.t,
        nu,
        psi,
        inner: nu + n0.rho.dot(&psi),
    });
    for i in first..nodes.len() - 1 {
        let (na, nb) = (&nodes[i], &nodes[i + 1]);
        if na.event != NO_EVENT {
            // Eq. 33 and the appended Π̄: Ψ⁺ = ΠΨ⁻, ν⁺ = ν⁻ + (l⁺ − l⁻) c·Ψ⁻.
            let k = na.event as usize;
            let dphi = model.guard_gradient(na.t, na.q, k, &na.x);
            let rate = dphi.dot(&na.f(&na.u));
            shifts.push(EventShift {
                t: na.t,
                dt_deps: -dphi.dot(&psi) / rate,
            });
            let dl = cost.running(nb.t, &nb.x) - cost.running(na.t, &na.x);
            nu += dl * dphi.dot(&psi) / rate;
            psi = reset_matrix(model, na, nb) * psi;
        } else {
            // RK4 on Ψ̇ = AΨ, ν̇ = D_x l·Ψ with x at the midpoint from the
            // Hermite interpolant, as the adjoint does backward.
            let u = na.u;
            let h = nb.t - na.t;
            let tm = na.t + 0.5 * h;
            let xm = (na.x + nb.x) * 0.5 + (na.f(&u) - nb.f(&u)) * (h / 8.0);
            let aa = model.jacobian(na.t, na.q, &na.x, &u);
            let am = model.jacobian(tm, na.q, &xm, &u);
            let ab = model.jacobian(nb.t, nb.q, &nb.x, &u);
            let (ga, gm, gb) = (
                cost.running_gradient(na.t, &na.x),
                cost.running_gradient(tm, &xm),
                cost.running_gradient(nb.t, &nb.x),
            );
            let k1 = aa * psi;
            let k2 = am * (psi + k1 * (0.5 * h));
            let k3 = am * (psi + k2 * (0.5 * h));
            let k4 = ab * (psi + k3 * h);
            let l1 = ga.dot(&psi);
            let l2 = gm.dot(&(psi + k1 * (0.5 * h)));
            let l3 = gm.dot(&(psi + k2 * (0.5 * h)));
            let l4 = gb.dot(&(psi + k3 * h));
            psi += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
            nu += (l1 + 2.0 * (l2 + l3) + l4) * (h / 6.0);
        }
        out.push(VariationPoint {
            t: nb.t,
            nu,
            psi,
            inner: nu + nb.rho.dot(&psi),
        });
    }
    (out, shifts)
}
