//! The adjoint ρ (eq. 5), integrated backward on the forward nodes, and its jump
//! through resets (eq. 40):
//!
//! ρ̇ = −D_x l₁ᵀ − D_x f(x, u₁)ᵀ ρ,   ρ(t_f) = D_x m(x(t_f))ᵀ,
//! ρ(tᵢ⁻) = Πᵀ ρ(tᵢ⁺) + (l⁺ − l⁻) cᵀ,   Π = D_xΩ (I − f⁻c) + f⁺c,   c = D_xΦ / (D_xΦ f⁻).
//!
//! Π is eq. 34; the (l⁺ − l⁻) term is the first row of the appended Π̄ in Mayer
//! form, which vanishes when the running cost is continuous across the reset.
//! Each backward step is classical RK4 with x at the midpoint from the cubic
//! Hermite interpolant of the forward step (x and f at both ends), which keeps
//! the adjoint fourth order without storing RK stages.

use crate::config::AdjointKind;
use crate::cost::Cost;
use crate::deadline::{ADJOINT_CHECK, Deadline, Halt};
use crate::error::SacError;
use crate::model::{Matrix, Model, Vector};
use crate::rollout::{NO_EVENT, Node};

/// Fills `rho` on every node of `nodes`, backward from the terminal condition,
/// asking `deadline` every [`ADJOINT_CHECK`] nodes.
pub(crate) fn integrate<P, const N: usize, const M: usize>(
    model: &P,
    cost: &Cost<N, M>,
    kind: AdjointKind,
    nodes: &mut [Node<N, M>],
    deadline: &dyn Deadline,
) -> Result<(), Halt>
where
    P: Model<N, M>,
{
    let last = nodes.len() - 1;
    let tf = nodes[last].t;
    nodes[last].rho = cost.terminal_gradient(tf, &nodes[last].x);
    // D_x l₁ at nodes[i + 1], kept from the step after it: each node's gradient
    // is computed once (the cost is pure, so the bits are the same).
    let mut g_next: Option<Vector<N>> = None;
    for i in (0..last).rev() {
        if (last - i).is_multiple_of(ADJOINT_CHECK) && deadline.passed() {
            return Err(Halt::Deadline);
        }
        // By reference: a node is ~1 kB for the larger models, and copying two
        // per step (and their Jacobians) cost 6% of a SLIP step.
        let (a, b) = (&nodes[i], &nodes[i + 1]);
        if a.event != NO_EVENT {
            let rho = match kind {
                AdjointKind::Smooth => b.rho,
                AdjointKind::Hybrid => jump(model, cost, a, b),
            };
            nodes[i].rho = rho;
            g_next = None;
            continue;
        }
        let u = a.u;
        let hs = b.t - a.t;
        // Node Jacobians come from the rollout; the right end needs this step's u.
        let (jb, ja);
        let ab = if b.has_a && b.u == u {
            &b.a
        } else {
            jb = model.jacobian(b.t, b.q, &b.x, &u);
            &jb
        };
        let aa = if a.has_a {
            &a.a
        } else {
            ja = model.jacobian(a.t, a.q, &a.x, &u);
            &ja
        };
        let tm = a.t + 0.5 * hs;
        let xm = (a.x + b.x) * 0.5 + (a.f(&u) - b.f(&u)) * (hs / 8.0);
        let am = model.jacobian(tm, a.q, &xm, &u);
        let gb = g_next.take().unwrap_or_else(|| cost.running_gradient(b.t, &b.x));
        let gm = cost.running_gradient(tm, &xm);
        let ga = cost.running_gradient(a.t, &a.x);
        g_next = Some(ga);
        let rhs = |am: &Matrix<N, N>, gl: &Vector<N>, r: &Vector<N>| -gl - am.tr_mul(r);
        let r = b.rho;
        let s1 = rhs(ab, &gb, &r);
        let s2 = rhs(&am, &gm, &(r - s1 * (0.5 * hs)));
        let s3 = rhs(&am, &gm, &(r - s2 * (0.5 * hs)));
        let s4 = rhs(aa, &ga, &(r - s3 * hs));
        let rho = r - (s1 + (s2 + s3) * 2.0 + s4) * (hs / 6.0);
        nodes[i].rho = rho;
    }
    if nodes[0].rho.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SacError::Diverged { t: nodes[0].t }.into())
    }
}

/// ρ(tᵢ⁻) from ρ(tᵢ⁺) across the reset between `pre` and `post`.
pub(crate) fn jump<P, const N: usize, const M: usize>(
    model: &P,
    cost: &Cost<N, M>,
    pre: &Node<N, M>,
    post: &Node<N, M>,
) -> Vector<N>
where
    P: Model<N, M>,
{
    let (c, rate) = guard_row(model, pre);
    let dphi_norm = (c * rate).norm();
    let grazing = rate.abs() <= 1e-12 * dphi_norm * pre.f(&pre.u).norm();
    if grazing || rate.is_nan() {
        // A grazing contact: Π divides by D_xΦ·f ≈ 0. Keep the reset's own
        // linearization rather than a blown-up jump; the rollout reports it.
        let k = pre.event as usize;
        return model.reset_jacobian(pre.t, pre.q, k, &pre.x).tr_mul(&post.rho);
    }
    let pi = reset_matrix(model, pre, post);
    let dl = cost.running(post.t, &post.x) - cost.running(pre.t, &pre.x);
    pi.tr_mul(&post.rho) + c * dl
}

/// c = D_xΦ / (D_xΦ · f⁻) as a column, and D_xΦ · f⁻.
fn guard_row<P, const N: usize, const M: usize>(model: &P, pre: &Node<N, M>) -> (Vector<N>, f64)
where
    P: Model<N, M>,
{
    let k = pre.event as usize;
    let dphi = model.guard_gradient(pre.t, pre.q, k, &pre.x);
    let fm = pre.f(&pre.u);
    let rate = dphi.dot(&fm);
    (dphi / rate, rate)
}

/// Π of eq. 34 for the reset between `pre` (tᵢ⁻) and `post` (tᵢ⁺).
pub fn reset_matrix<P, const N: usize, const M: usize>(model: &P, pre: &Node<N, M>, post: &Node<N, M>) -> Matrix<N, N>
where
    P: Model<N, M>,
{
    let k = pre.event as usize;
    let domega = model.reset_jacobian(pre.t, pre.q, k, &pre.x);
    let (c, _) = guard_row(model, pre);
    let fm = pre.f(&pre.u);
    let fp = post.f(&post.u);
    domega * (Matrix::<N, N>::identity() - fm * c.transpose()) + fp * c.transpose()
}
