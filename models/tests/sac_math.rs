//! The algorithm's mathematics checked on real models: the mode insertion
//! gradient (eq. 4) against a finite difference of the simulated cost, u₂* as the
//! minimizer of l₂ (eq. 6) with a non-zero nominal control, the line search's
//! acceptance rule, determinism, and typed errors for bad input.

use sac_core::{
    Alpha, Bounds, ConfigError, Cost, Fallback, Matrix, Model, Problem, Sac, SacError, Saturation, StepStatus,
    TimeSearch, Vector,
};
use sac_models::cart_pendulum::{CartPendulum, CartPendulumReduced};
use sac_models::diff_drive::{DiffDrive, circle};
use sac_models::two_link::{Actuation, TwoLink, TwoLinkParams};

mod common;
use common::config;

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

fn diag<const N: usize>(d: [f64; N]) -> Matrix<N, N> {
    Matrix::<N, N>::from_diagonal(&Vector::<N>::from_column_slice(&d))
}

/// Compares ρ(s)ᵀ(f(x(s), w) − f(x(s), u₁(s))) with (J(w on [s, s+λ)) − J(u₁ on the same grid)) / λ.
fn check_mig<P: Model<N, M> + Clone, const N: usize, const M: usize>(
    name: &str,
    mut sac: Sac<P, N, M>,
    x0: Vector<N>,
    w: Vector<M>,
    times: &[f64],
) {
    sac.sensitivity(0.0, &x0, 0).unwrap();
    for &s in times {
        let node = *sac
            .nominal()
            .iter()
            .find(|n| (n.t - s).abs() < 1e-9)
            .expect("s is a node");
        let predicted = node.rho.dot(&(node.f(&w) - node.f(&node.u)));
        assert!(
            predicted.abs() > 1e-6,
            "{name}: choose a time where the gradient is not zero"
        );
        let mut errors = vec![];
        for lambda in [1e-2, 1e-3, 1e-4, 1e-5] {
            let jw = sac.cost_with_action(s, s + lambda, &w).unwrap();
            let j0 = sac.cost_with_action(s, s + lambda, &node.u).unwrap();
            let fd = (jw - j0) / lambda;
            errors.push(((fd - predicted) / predicted).abs());
        }
        let last = *errors.last().unwrap();
        assert!(
            last < 0.01,
            "{name} at s = {s}: relative errors {errors:?} (predicted {predicted})"
        );
        assert!(
            errors[3] < errors[0],
            "{name} at s = {s}: error does not shrink as λ → 0: {errors:?}"
        );
    }
}

#[test]
fn mode_insertion_gradient_matches_finite_differences() {
    // Reduced cart-pendulum with the cp-1khz cost (terminal only) and a running cost.
    for (q, p1) in [([0.0, 0.0], [500.0, 0.0]), ([1000.0, 10.0], [0.0, 0.0])] {
        let model = CartPendulumReduced {
            length: 2.0,
            gravity: 9.81,
        };
        let cost = Cost::new(
            diag(q),
            diag(p1),
            Matrix::<1, 1>::new(0.3),
            Vector::<2>::zeros(),
            model.angles(),
        );
        let problem = Problem {
            model,
            cost,
            bounds: Bounds::symmetric(Vector::<1>::new(25.0)),
            terminal: None,
        };
        let sac = Sac::new(problem, config(0.5, 0.001)).unwrap();
        check_mig(
            "cart-pendulum-reduced",
            sac,
            Vector::<2>::new(2.5, -1.0),
            Vector::<1>::new(7.0),
            &[0.0, 0.05, 0.2, 0.41],
        );
    }
    // The 4-state cart-pendulum with the barrier weight (x_c/2)^8.
    let model = CartPendulum {
        length: 2.0,
        gravity: 9.81,
    };
    let mut cost = Cost::new(
        diag([200.0, 0.0, 0.0, 50.0]),
        diag([0.0; 4]),
        Matrix::<1, 1>::new(0.3),
        Vector::<4>::zeros(),
        model.angles(),
    );
    cost.barriers.push(sac_core::Barrier {
        index: 2,
        of_state: 2,
        center: 0.0,
        scale: 2.0,
        power: 8,
    });
    let problem = Problem {
        model,
        cost,
        bounds: Bounds::symmetric(Vector::<1>::new(4.8)),
        terminal: None,
    };
    let sac = Sac::new(problem, config(1.5, 0.001)).unwrap();
    check_mig(
        "cart-pendulum",
        sac,
        Vector::<4>::new(2.0, 1.0, 1.5, 0.5),
        Vector::<1>::new(-3.0),
        &[0.0, 0.3, 0.9],
    );
    // The pendubot, a strongly coupled two-link system.
    let model = pendubot();
    let cost = Cost::new(
        diag([100.0, 1e-4, 200.0, 1e-4]),
        diag([10.0, 0.0, 10.0, 0.0]),
        Matrix::<1, 1>::new(0.1),
        Vector::<4>::zeros(),
        model.angles(),
    );
    let problem = Problem {
        model,
        cost,
        bounds: Bounds::symmetric(Vector::<1>::new(7.0)),
        terminal: None,
    };
    let sac = Sac::new(problem, config(0.5, 0.001)).unwrap();
    check_mig(
        "pendubot",
        sac,
        Vector::<4>::new(2.8, 0.5, 3.0, -1.0),
        Vector::<1>::new(2.0),
        &[0.0, 0.1, 0.25],
    );
    // A two-input system tracking a moving reference.
    let model = DiffDrive;
    let mut cost = Cost::new(
        diag([20.0, 20.0, 2.0]),
        diag([5.0, 5.0, 0.5]),
        diag([0.1, 0.1]),
        Vector::<3>::zeros(),
        model.angles(),
    );
    cost.reference = circle(1.0, 0.5, 0.0, 0.0);
    let problem = Problem {
        model,
        cost,
        bounds: Bounds {
            min: Vector::<2>::new(-1.0, -2.0),
            max: Vector::<2>::new(1.0, 2.0),
        },
        terminal: None,
    };
    let sac = Sac::new(problem, config(1.0, 0.001)).unwrap();
    check_mig(
        "diff-drive",
        sac,
        Vector::<3>::new(0.2, -0.1, 0.3),
        Vector::<2>::new(0.8, -1.5),
        &[0.0, 0.2, 0.6],
    );
}

fn l2<const M: usize>(gamma: &Vector<M>, u1: &Vector<M>, u: &Vector<M>, alpha: f64, r: &Matrix<M, M>) -> f64 {
    let d = gamma.dot(&(u - u1)) - alpha;
    0.5 * d * d + 0.5 * (u.transpose() * r * u)[0]
}

#[test]
fn u2_star_minimizes_l2_with_a_nonzero_nominal_control() {
    let model = DiffDrive;
    let r = Matrix::<2, 2>::new(0.2, 0.05, 0.05, 0.1);
    let mut cost = Cost::new(
        diag([20.0, 20.0, 2.0]),
        diag([5.0, 5.0, 0.5]),
        r,
        Vector::<3>::zeros(),
        model.angles(),
    );
    cost.reference = circle(1.0, 0.5, 0.0, 0.0);
    let problem = Problem {
        model,
        cost,
        bounds: Bounds::none(),
        terminal: None,
    };
    let mut cfg = config(1.0, 0.01);
    cfg.saturation = Saturation::BoxQp;
    let mut sac = Sac::new(problem, cfg).unwrap();
    // A committed action makes u₁ non-zero over part of the horizon.
    sac.schedule_mut().insert(0.0, 0.4, Vector::<2>::new(0.6, -0.8));
    let (_, alpha) = sac.sensitivity(0.0, &Vector::<3>::new(0.3, -0.2, 0.5), 0).unwrap();
    let mut nonzero_u1 = 0;
    let mut k = 1u64;
    for n in sac.nominal() {
        let gamma = n.h.tr_mul(&n.rho);
        if n.u.norm() > 0.0 {
            nonzero_u1 += 1;
        }
        let best = l2(&gamma, &n.u, &n.u2, alpha, &r);
        for mag in [1e-4, 1e-2, 1.0, 10.0] {
            for _ in 0..16 {
                k = k.wrapping_mul(6364136223846793005).wrapping_add(1);
                let a = ((k >> 20) % 1000) as f64 / 500.0 - 1.0;
                let b = ((k >> 40) % 1000) as f64 / 500.0 - 1.0;
                let v = n.u2 + Vector::<2>::new(a, b) * mag;
                assert!(
                    l2(&gamma, &n.u, &v, alpha, &r) >= best - 1e-9 * best.abs().max(1.0),
                    "a perturbation lowered l2"
                );
            }
        }
    }
    assert!(nonzero_u1 > 10, "the test must cover u1 != 0");
}

fn cp1khz() -> Sac<CartPendulumReduced, 2, 1> {
    cp1khz_with(Fallback::LastIfNoWorse)
}

fn cp1khz_with(fallback: Fallback) -> Sac<CartPendulumReduced, 2, 1> {
    let model = CartPendulumReduced {
        length: 2.0,
        gravity: 9.81,
    };
    let cost = Cost::new(
        diag([0.0, 0.0]),
        diag([500.0, 0.0]),
        Matrix::<1, 1>::new(0.3),
        Vector::<2>::zeros(),
        model.angles(),
    );
    let problem = Problem {
        model,
        cost,
        bounds: Bounds::symmetric(Vector::<1>::new(25.0)),
        terminal: None,
    };
    let mut cfg = config(0.28, 0.01);
    cfg.sample_time = 0.001;
    cfg.t_calc = 0.001;
    cfg.time_search = TimeSearch::PAPER;
    cfg.line_search.dj_min = -0.5;
    cfg.line_search.fallback = fallback;
    Sac::new(problem, cfg).unwrap()
}

/// A crude closed loop on the controller's own model, for tests that only need
/// states the controller would really meet.
fn closed_loop<P: Model<N, M> + Clone, const N: usize, const M: usize>(
    sac: &mut Sac<P, N, M>,
    x0: Vector<N>,
    steps: usize,
    mut each: impl FnMut(&Sac<P, N, M>, &sac_core::StepOutcome<M>, f64, Vector<N>),
) -> Vec<Vector<M>> {
    let ts = sac.config().sample_time;
    let mut x = x0;
    let mut actions = vec![];
    for k in 0..steps {
        let t = k as f64 * ts;
        let before = sac.clone();
        let out = sac.step(t, &x).unwrap();
        each(&before, &out, t, x);
        if let Some(a) = out.applied {
            actions.push(a.u);
        }
        // Explicit midpoint steps under the schedule: accurate enough for a test plant.
        let n = 10;
        let h = ts / n as f64;
        for i in 0..n {
            let ti = t + i as f64 * h;
            let u = sac.schedule().at(ti + 0.5 * h);
            let k1 = sac.problem().model.dynamics(ti, 0, &x, &u);
            let xm = x + k1 * (0.5 * h);
            x += sac.problem().model.dynamics(ti + 0.5 * h, 0, &xm, &u) * h;
        }
    }
    actions
}

#[test]
fn accepted_actions_lower_the_simulated_cost_by_at_least_dj_min() {
    // With the paper's fallback an action that missed the threshold may stand
    // if it is the last trial and did not raise the cost; with `Nothing`,
    // every accepted action met the threshold and the rest apply nothing.
    for fallback in [Fallback::LastIfNoWorse, Fallback::Nothing] {
        let mut sac = cp1khz_with(fallback);
        let ls = sac.config().line_search;
        let (mut applied, mut fell_back, mut none) = (0, 0, 0);
        closed_loop(
            &mut sac,
            Vector::<2>::new(std::f64::consts::PI, 0.0),
            3000,
            |before, out, t, x| match out.status {
                StepStatus::Applied => {
                    applied += 1;
                    if out.j_pred - out.j_init >= ls.dj_min {
                        fell_back += 1;
                        assert_eq!(
                            fallback,
                            Fallback::LastIfNoWorse,
                            "accepted without the required decrease: {out:?}"
                        );
                        assert_eq!(
                            out.iterations,
                            ls.k_max + 1,
                            "only the last trial may fall back: {out:?}"
                        );
                        assert!(out.j_pred <= out.j_init, "a fallback raised the cost: {out:?}");
                    }
                    // Re-simulate the accepted action independently of the line search.
                    let a = out.searched.unwrap();
                    let mut probe = before.clone();
                    probe.sensitivity(t, &x, 0).unwrap();
                    let j = probe.cost_with_action(a.start(), a.end(), &a.u).unwrap();
                    assert!(
                        (j - out.j_pred).abs() <= 1e-9 * j.abs().max(1.0),
                        "j_pred {} != re-simulated {j}",
                        out.j_pred
                    );
                }
                StepStatus::NoImprovement => {
                    none += 1;
                    assert_eq!(out.applied, None);
                    assert_eq!(out.j_pred, out.j_init);
                }
                // The search stopped where its windows left the sample.
                StepStatus::Deferred => {
                    assert_eq!((out.applied, out.searched), (None, None));
                    assert_eq!(out.j_pred, out.j_init);
                }
                _ => {}
            },
        );
        assert!(applied > 100, "{fallback:?}: the run must accept actions ({applied})");
        match fallback {
            // The swing-up meets exhausted searches: the fallback is exercised.
            Fallback::LastIfNoWorse => assert!(fell_back > 0, "no step fell back"),
            Fallback::Nothing => assert!(fell_back == 0 && none > 0, "{fell_back} {none}"),
        }
    }
}

#[test]
fn the_same_run_twice_gives_bit_identical_actions() {
    let run = || {
        closed_loop(
            &mut cp1khz(),
            Vector::<2>::new(std::f64::consts::PI, 0.0),
            2000,
            |_, _, _, _| {},
        )
    };
    let (a, b) = (run(), run());
    assert!(!a.is_empty());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x[0].to_bits(), y[0].to_bits());
    }
}

#[test]
fn bad_parameters_give_typed_errors() {
    let model = CartPendulumReduced {
        length: 2.0,
        gravity: 9.81,
    };
    let good_cost = || {
        Cost::new(
            diag([1.0, 1.0]),
            diag([1.0, 0.0]),
            Matrix::<1, 1>::new(0.3),
            Vector::<2>::zeros(),
            [true, false],
        )
    };
    let problem = |cost, bounds| Problem {
        model,
        cost,
        bounds,
        terminal: None,
    };
    let sym = Bounds::symmetric(Vector::<1>::new(25.0));
    let cfg = config(0.5, 0.01);
    let err = |p, c| Sac::new(p, c).expect_err("must be rejected");

    let mut c = good_cost();
    c.r = Matrix::<1, 1>::new(-0.3);
    assert_eq!(err(problem(c, sym), cfg), ConfigError::RNotPositiveDefinite);
    let mut c = good_cost();
    c.q = diag([-1.0, 1.0]);
    assert_eq!(err(problem(c, sym), cfg), ConfigError::WeightNotPsd { field: "Q" });
    let mut bad = cfg;
    bad.horizon = 0.0;
    assert!(matches!(
        err(problem(good_cost(), sym), bad),
        ConfigError::NotPositive { field: "horizon", .. }
    ));
    bad.horizon = -1.0;
    assert!(matches!(
        err(problem(good_cost(), sym), bad),
        ConfigError::NotPositive { field: "horizon", .. }
    ));
    bad = cfg;
    bad.dt = f64::NAN;
    assert!(matches!(
        err(problem(good_cost(), sym), bad),
        ConfigError::NotFinite { field: "dt" }
    ));
    bad = cfg;
    bad.alpha = Alpha::Fixed(10.0);
    assert!(matches!(
        err(problem(good_cost(), sym), bad),
        ConfigError::OutOfRange { field: "alpha", .. }
    ));
    // Bounds that do not straddle zero, for each method.
    let one_sided = Bounds {
        min: Vector::<1>::new(1.0),
        max: Vector::<1>::new(2.0),
    };
    for method in [Saturation::Elementwise, Saturation::VectorScaling, Saturation::BoxQp] {
        let mut c = cfg;
        c.saturation = method;
        assert!(matches!(
            err(problem(good_cost(), one_sided), c),
            ConfigError::BoundsDoNotStraddleZero { .. }
        ));
    }
    // Vector scaling needs strict straddling (Prop. 2); element-wise accepts a bound at 0 (Prop. 3).
    let at_zero = Bounds {
        min: Vector::<1>::new(-1.0),
        max: Vector::<1>::new(0.0),
    };
    let mut c = cfg;
    c.saturation = Saturation::VectorScaling;
    assert!(matches!(
        err(problem(good_cost(), at_zero), c),
        ConfigError::BoundsDoNotStraddleZero { .. }
    ));
    assert!(Sac::new(problem(good_cost(), at_zero), cfg).is_ok());
    // Element-wise needs R = cI (Prop. 3).
    let dd = Problem {
        model: DiffDrive,
        cost: Cost::new(
            diag([1.0; 3]),
            diag([0.0; 3]),
            Matrix::<2, 2>::new(1.0, 0.2, 0.2, 1.0),
            Vector::<3>::zeros(),
            [false, false, true],
        ),
        bounds: Bounds::symmetric(Vector::<2>::new(1.0, 1.0)),
        terminal: None,
    };
    assert_eq!(
        Sac::new(dd.clone(), cfg).err(),
        Some(ConfigError::ElementwiseNeedsScalarR)
    );
    let mut qp = cfg;
    qp.saturation = Saturation::BoxQp;
    assert!(Sac::new(dd, qp).is_ok());

    // Bad states are typed errors from the step, never panics.
    let mut sac = Sac::new(problem(good_cost(), sym), cfg).unwrap();
    assert_eq!(
        sac.step(0.0, &Vector::<2>::new(f64::NAN, 0.0)),
        Err(SacError::NonFiniteState { index: 0 })
    );
    assert_eq!(
        sac.step(0.0, &Vector::<2>::new(0.0, f64::INFINITY)),
        Err(SacError::NonFiniteState { index: 1 })
    );
    assert_eq!(sac.step(f64::NAN, &Vector::<2>::zeros()), Err(SacError::NonFiniteTime));
    assert_eq!(
        sac.step_at(0.0, &Vector::<2>::zeros(), 3),
        Err(SacError::UnknownLocation(3))
    );
    // Wrong dimensions at the type-erased boundary.
    let mut dynsac: Box<dyn sac_core::DynController> = Box::new(sac);
    let mut out = sac_core::DynOutcome::default();
    assert_eq!(
        dynsac.step(0.0, &[1.0, 2.0, 3.0], 0, &mut out),
        Err(SacError::StateDimension { expected: 2, got: 3 })
    );
    assert!(dynsac.step(0.0, &[1.0, 2.0], 0, &mut out).is_ok());
}
