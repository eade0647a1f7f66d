//! Every model's analytic Jacobian D_x f against central finite differences, at
//! many pseudo-random states and controls, and the two-link models' angle
//! convention against the paper's LQR gains.

use sac_core::lqr::{closed_loop_stable, linearize, lqr};
use sac_core::{Matrix, Model, Vector};
use sac_models::cart_pendulum::{CartPendulum, CartPendulumReduced};
use sac_models::diff_drive::DiffDrive;
use sac_models::two_link::{Actuation, TwoLink, TwoLinkParams};

struct Lcg(u64);
impl Lcg {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }
}

fn check<P: Model<N, M>, const N: usize, const M: usize>(name: &str, model: &P, scale: f64) {
    check_with(name, model, |r| Vector::<N>::from_fn(|_, _| r.uniform(-scale, scale)));
}

/// D_x f against central differences in every location, at states drawn by `sample`.
fn check_with<P: Model<N, M>, const N: usize, const M: usize>(
    name: &str,
    model: &P,
    sample: impl Fn(&mut Lcg) -> Vector<N>,
) {
    let mut rng = Lcg(42);
    for _ in 0..500 {
        let x = sample(&mut rng);
        let u = Vector::<M>::from_fn(|_, _| rng.uniform(-10.0, 10.0));
        for q in 0..model.locations() as u16 {
            let a = model.jacobian(0.0, q, &x, &u);
            let mut fd = Matrix::<N, N>::zeros();
            for j in 0..N {
                let h = 1e-6 * (1.0 + x[j].abs());
                let mut xp = x;
                let mut xm = x;
                xp[j] += h;
                xm[j] -= h;
                let col = (model.dynamics(0.0, q, &xp, &u) - model.dynamics(0.0, q, &xm, &u)) / (2.0 * h);
                fd.set_column(j, &col);
            }
            let err = (a - fd).abs().max();
            assert!(
                err <= 1e-6 * (1.0 + a.abs().max()),
                "{name}: Jacobian in location {q} off by {err} at x={x:?} u={u:?}\n{a}\n{fd}"
            );
            // f = g + h u must equal the model's own dynamics().
            let (g, hm) = model.affine(0.0, q, &x);
            assert!((g + hm * u - model.dynamics(0.0, q, &x, &u)).norm() < 1e-12 * (1.0 + g.norm()));
        }
    }
}

fn pendubot() -> TwoLink {
    TwoLink::new(
        Actuation::Base,
        TwoLinkParams {
            m1: 1.0367,
            m2: 0.5549,
            l1: 0.1508,
            lc1: 0.1206,
            lc2: 0.1135,
            i1: 0.0031,
            i2: 0.0035,
            g: 9.81,
        },
    )
}

fn acrobot() -> TwoLink {
    TwoLink::new(
        Actuation::Elbow,
        TwoLinkParams {
            m1: 1.0,
            m2: 1.0,
            l1: 1.0,
            lc1: 0.5,
            lc2: 1.0,
            i1: 0.083,
            i2: 0.33,
            g: 9.81,
        },
    )
}

#[test]
fn jacobians_match_finite_differences() {
    check(
        "cart-pendulum",
        &CartPendulum {
            length: 2.0,
            gravity: 9.81,
        },
        4.0,
    );
    check(
        "cart-pendulum-reduced",
        &CartPendulumReduced {
            length: 2.0,
            gravity: 9.81,
        },
        4.0,
    );
    check("pendubot", &pendubot(), 4.0);
    check("acrobot", &acrobot(), 4.0);
    check("diff-drive", &DiffDrive, 4.0);
}

#[test]
fn paper_lqr_gains_stabilize_the_absolute_angle_convention() {
    // The paper's gains (u = -K x) must stabilize the upright in the documented
    // convention; this is what pins the angle convention down.
    for (name, model, k) in [
        ("pendubot", pendubot(), [-0.23, -1.74, -28.99, -3.86]),
        ("acrobot", acrobot(), [-142.73, -54.27, -95.23, -48.42]),
    ] {
        let (a, b) = linearize(&model, 0.0, 0, &Vector::<4>::zeros(), &Vector::<1>::zeros());
        let k = Matrix::<1, 4>::from_row_slice(&k);
        assert!(closed_loop_stable(&a, &b, &k), "{name}: paper gain does not stabilize");
        // And our own LQR solve stabilizes it too.
        let (ours, _) = lqr(&a, &b, &Matrix::<4, 4>::identity(), &Matrix::<1, 1>::new(1.0)).unwrap();
        assert!(closed_loop_stable(&a, &b, &ours));
    }
}

/// Energy of a two-link pendulum in the absolute-angle convention.
fn energy(p: &TwoLinkParams, x: &Vector<4>) -> f64 {
    let a = p.m1 * p.lc1 * p.lc1 + p.i1 + p.m2 * p.l1 * p.l1;
    let b = p.m2 * p.l1 * p.lc2;
    let c = p.m2 * p.lc2 * p.lc2 + p.i2;
    let kinetic = 0.5 * (a * x[1] * x[1] + 2.0 * b * (x[0] - x[2]).cos() * x[1] * x[3] + c * x[3] * x[3]);
    let potential = (p.m1 * p.lc1 + p.m2 * p.l1) * p.g * x[0].cos() + p.m2 * p.lc2 * p.g * x[2].cos();
    kinetic + potential
}

#[test]
fn two_link_energy_changes_only_by_the_work_of_the_torque() {
    // dE/dt = τ θ̇₁ for the pendubot (base torque) and τ (θ̇₂ − θ̇₁) for the acrobot
    // (elbow torque): this pins the equations of motion to the Lagrangian, which
    // the Jacobian test alone does not.
    let pp = TwoLinkParams {
        m1: 1.0367,
        m2: 0.5549,
        l1: 0.1508,
        lc1: 0.1206,
        lc2: 0.1135,
        i1: 0.0031,
        i2: 0.0035,
        g: 9.81,
    };
    for (act, power) in [(Actuation::Base, [1.0, 0.0]), (Actuation::Elbow, [-1.0, 1.0])] {
        let m = TwoLink::new(act, pp);
        let mut rng = Lcg(3);
        for _ in 0..200 {
            let x = Vector::<4>::from_fn(|_, _| rng.uniform(-6.0, 6.0));
            let tau = rng.uniform(-5.0, 5.0);
            let f = m.dynamics(0.0, 0, &x, &Vector::<1>::new(tau));
            let h = 1e-6;
            let de = (energy(&pp, &(x + f * h)) - energy(&pp, &(x - f * h))) / (2.0 * h);
            let work = tau * (power[0] * x[1] + power[1] * x[3]);
            assert!(
                (de - work).abs() < 1e-5 * (1.0 + work.abs()),
                "{act:?}: dE/dt = {de}, work = {work}"
            );
        }
    }
}

fn check_combined<P: Model<N, M>, const N: usize, const M: usize>(model: &P) {
    let mut rng = Lcg(9);
    for _ in 0..100 {
        let x = Vector::<N>::from_fn(|_, _| rng.uniform(-4.0, 4.0));
        let u = Vector::<M>::from_fn(|_, _| rng.uniform(-10.0, 10.0));
        let (g, h, a) = model.affine_jacobian(0.0, 0, &x, &u);
        let (g2, h2) = model.affine(0.0, 0, &x);
        assert_eq!((g, h), (g2, h2));
        assert_eq!(a, model.jacobian(0.0, 0, &x, &u));
    }
}

#[test]
fn combined_evaluation_agrees_with_the_separate_ones() {
    check_combined(&CartPendulum {
        length: 2.0,
        gravity: 9.81,
    });
    check_combined(&CartPendulumReduced {
        length: 2.0,
        gravity: 9.81,
    });
    check_combined(&pendubot());
    check_combined(&acrobot());
    check_combined(&DiffDrive);
}

/// Guard gradients and reset Jacobians against finite differences.
fn check_hybrid<P: Model<N, M>, const N: usize, const M: usize>(
    name: &str,
    model: &P,
    sample: impl Fn(&mut Lcg) -> Vector<N>,
) {
    let mut rng = Lcg(17);
    for _ in 0..300 {
        let x = sample(&mut rng);
        for q in 0..model.locations() as u16 {
            for k in 0..model.guard_count(q) {
                let g = model.guard_gradient(0.0, q, k, &x);
                let mut jr = Matrix::<N, N>::zeros();
                let mut gf = Vector::<N>::zeros();
                for j in 0..N {
                    let h = 1e-6 * (1.0 + x[j].abs());
                    let (mut xp, mut xm) = (x, x);
                    xp[j] += h;
                    xm[j] -= h;
                    gf[j] = (model.guard(0.0, q, k, &xp) - model.guard(0.0, q, k, &xm)) / (2.0 * h);
                    let col = (model.reset(0.0, q, k, &xp).1 - model.reset(0.0, q, k, &xm).1) / (2.0 * h);
                    jr.set_column(j, &col);
                }
                assert!(
                    (g - gf).abs().max() <= 1e-5 * (1.0 + g.abs().max()),
                    "{name}: guard {q}/{k} gradient {g} vs {gf}"
                );
                let j = model.reset_jacobian(0.0, q, k, &x);
                assert!(
                    (j - jr).abs().max() <= 1e-5 * (1.0 + j.abs().max()),
                    "{name}: reset {q}/{k} Jacobian\n{j}\n{jr}"
                );
            }
        }
    }
}

#[test]
fn hybrid_guards_and_resets_match_finite_differences() {
    use sac_models::bouncing::{BouncingBall, BouncingMass};
    let mass = BouncingMass {
        gravity: 9.81,
        restitution: 0.8,
    };
    check("bouncing-mass", &mass, 3.0);
    check_hybrid("bouncing-mass", &mass, |r| {
        Vector::<2>::new(r.uniform(-0.1, 2.0), r.uniform(-5.0, 5.0))
    });
    for (a, k) in [(0.0, 0.0), (0.3, 8.0), (0.1, 3.0)] {
        let ball = BouncingBall {
            gravity: 9.81,
            restitution: 0.9,
            amplitude: a,
            wavenumber: k,
        };
        check("bouncing-ball", &ball, 3.0);
        check_hybrid("bouncing-ball", &ball, |r| {
            Vector::<4>::new(
                r.uniform(-2.0, 2.0),
                r.uniform(-0.5, 1.5),
                r.uniform(-3.0, 3.0),
                r.uniform(-5.0, 5.0),
            )
        });
    }
}

#[test]
fn slip_dynamics_guards_and_resets_match_finite_differences() {
    use sac_models::slip::{Slip, Stairs};
    for (steps, scuff) in [(0, false), (4, true)] {
        let slip = Slip {
            scuff,
            mass: 1.3,
            stiffness: 100.0,
            rest_length: 1.0,
            gravity: 9.81,
            // A softer edge than the paper's 75 keeps the central differences honest.
            terrain: Stairs {
                steps,
                rise: 0.5,
                run: 0.7,
                sharpness: 9.0,
            },
        };
        // Scuff's toe rate is N / D: keep D = (d_x + d_z s) ẋ + d_y ẏ away from
        // zero, where the rate (and any finite difference of it) blows up.
        let sample = |r: &mut Lcg| loop {
            let x = Vector::<8>::from_fn(|i, _| match i {
                0 | 2 => r.uniform(-0.5, 3.0),
                4 => r.uniform(2.2, 3.5),
                6 | 7 => r.uniform(-0.5, 3.0),
                _ => r.uniform(-2.0, 2.0),
            });
            let (zg, s) = slip.terrain.height(x[6]);
            let den = (x[0] - x[6] + (x[4] - zg) * s) * x[1] + (x[2] - x[7]) * x[3];
            if den.abs() > 0.5 {
                break x;
            }
        };
        check_with("slip", &slip, sample);
        check_hybrid("slip", &slip, sample);
    }
}
