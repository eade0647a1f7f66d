//! The hybrid machinery checked against the paper's 1D bouncing mass (Sec. V-A)
//! and against finite differences through a reset.

use sac_core::variation::needle;
use sac_core::{AdjointKind, Bounds, Cost, Matrix, Problem, Sac, SacConfig, Vector};
use sac_models::bouncing::{BouncingBall, BouncingMass};

mod common;

fn config(horizon: f64, dt: f64, adjoint: AdjointKind) -> SacConfig {
    SacConfig {
        adjoint,
        ..common::config(horizon, dt)
    }
}

fn mass_sac(tf: f64) -> Sac<BouncingMass, 2, 1> {
    let model = BouncingMass {
        gravity: 9.81,
        restitution: 1.0,
    };
    // The paper's J = ∫ xᵀQx has no ½: Q here is twice Diag[200, 0.01].
    let cost = Cost::new(
        Matrix::<2, 2>::from_diagonal(&Vector::<2>::new(400.0, 0.02)),
        Matrix::<2, 2>::zeros(),
        Matrix::<1, 1>::new(1.0),
        Vector::<2>::zeros(),
        [false, false],
    );
    let problem = Problem {
        model,
        cost,
        bounds: Bounds::symmetric(Vector::<1>::new(10.0)),
        terminal: None,
    };
    Sac::new(problem, config(tf, 0.001, AdjointKind::Hybrid)).unwrap()
}

#[test]
fn mass_1d_reproduces_the_papers_variation_adjoint_and_reset() {
    // ν(t_f) moves by ~340 per second of horizon here (the cost of the rebound
    // grows fast): 0.6916 s is where it reaches the paper's 4 (0.69 s gives 3.47).
    let tf = 0.6916;
    let mut sac = mass_sac(tf);
    sac.sensitivity(0.0, &Vector::<2>::new(1.0, 0.0), 0).unwrap();
    let model = sac.problem().model;
    let cost = sac.problem().cost.clone();
    let nodes = sac.nominal().to_vec();
    let w = Vector::<1>::new(-5.0);
    let (var, shifts) = needle(&model, &cost, &nodes, 0.1, &w, 1.0);
    let nu_tf = var.last().unwrap().nu;
    // ρ̄·Ψ̄ is constant after τ and equals ν(t_f) (Fig. 11's dashed line).
    for p in &var {
        assert!(
            (p.inner - nu_tf).abs() <= 1e-6 * nu_tf.abs(),
            "ρ̄·Ψ̄ = {} at t = {} vs ν(t_f) = {nu_tf}",
            p.inner,
            p.t
        );
    }
    assert!(
        (nu_tf - 4.0).abs() < 0.05,
        "ν(t_f) = {nu_tf} (paper 4, independent check 4.01)"
    );
    // The predicted impact-time change, ε dΔt/dε with ε = 0.1 s.
    assert_eq!(shifts.len(), 1, "one impact in the horizon");
    let dt = 0.1 * shifts[0].dt_deps;
    assert!(
        (dt - (-0.04)).abs() <= 0.05 * 0.04,
        "impact time change {dt} (paper -0.04 s)"
    );
    // Π of eq. 34: [[-1, 0], [2(u - g)/ż⁻, -1]] with ż⁻ = -√(2g).
    let i = nodes
        .iter()
        .position(|n| n.event != sac_core::rollout::NO_EVENT)
        .unwrap();
    let pi = sac_core::adjoint::reset_matrix(&model, &nodes[i], &nodes[i + 1]);
    let zdot = nodes[i].x[1];
    let expected = Matrix::<2, 2>::new(-1.0, 0.0, 2.0 * (0.0 - 9.81) / zdot, -1.0);
    assert!((pi - expected).norm() < 1e-9, "Π = {pi} vs {expected}");
    assert!((pi[(1, 0)] - 4.43).abs() < 0.01, "lower-left {} ≈ 4.43", pi[(1, 0)]);

    // The first-order model z_n + εΨ follows the real perturbed simulation
    // (Fig. 10) away from the impacts, with an error of second order in ε:
    // the paper's ε = 0.1 s is large (its needle drifts the position by a
    // further −½wε² ≈ −0.025 m), so check ε = 0.1 and 0.01 against each other.
    let at = |nodes: &[sac_core::Node<2, 1>], t: f64| {
        nodes
            .iter()
            .find(|n| (n.t - t).abs() < 1e-9 && n.event == sac_core::rollout::NO_EVENT)
            .unwrap()
            .x
    };
    for t in [0.2, 0.3, 0.55, 0.65] {
        let p = var.iter().find(|p| (p.t - t).abs() < 1e-9).unwrap();
        let mut errs = vec![];
        for eps in [0.1, 0.01] {
            // The needle of duration ε ending at τ (Sec. IV-A).
            sac.cost_with_action(0.1 - eps, 0.1, &w).unwrap();
            let real = at(sac.trial(), t)[0];
            let model = at(&nodes, t)[0] + eps * p.psi[0];
            errs.push(((model - real).abs(), (real - at(&nodes, t)[0]).abs()));
        }
        let (e1, e2) = (errs[0].0, errs[1].0);
        assert!(
            e2 < 0.1 * errs[1].1,
            "t = {t}: first-order error {e2} vs change {}",
            errs[1].1
        );
        let order = (e1 / e2).log10();
        assert!(
            order > 1.6,
            "t = {t}: error should shrink like ε² (ratio 10^{order:.2})"
        );
    }

    // The sensitivity to the perturbation changes sign at the impact (Fig. 12):
    // pushing down helps only once the mass moves away from the floor.
    let t_impact = nodes[i].t;
    for n in nodes.iter().filter(|n| n.event == sac_core::rollout::NO_EVENT) {
        let s = n.rho.dot(&(n.f(&w) - n.f(&n.u)));
        // (Very early pushes, before ~0.09 s, lower the cost too: they move the
        // whole bounce earlier. The paper's figure starts at the needle's τ.)
        if n.t >= 0.1 && n.t < t_impact - 0.01 {
            assert!(
                s > 0.0,
                "before the impact (t = {}) the perturbation should raise the cost: {s}",
                n.t
            );
        } else if n.t > t_impact + 0.01 && n.t < tf - 0.05 {
            assert!(s < 0.0, "after the impact (t = {}) it should lower the cost: {s}", n.t);
        }
    }
}

fn ball_sac(adjoint: AdjointKind) -> Sac<BouncingBall, 4, 2> {
    let model = BouncingBall {
        gravity: 9.81,
        restitution: 1.0,
        amplitude: 0.1,
        wavenumber: 2.0,
    };
    let cost = Cost::new(
        Matrix::<4, 4>::from_diagonal(&Vector::<4>::new(0.0, 10.0, 0.0, 1.0)),
        Matrix::<4, 4>::from_diagonal(&Vector::<4>::new(10.0, 0.0, 0.0, 0.0)),
        Matrix::<2, 2>::identity(),
        Vector::<4>::new(1.0, 1.0, 0.0, 0.0),
        [false; 4],
    );
    let bounds = Bounds {
        min: Vector::<2>::new(-10.0, -10.0),
        max: Vector::<2>::new(10.0, 0.0),
    };
    Sac::new(
        Problem {
            model,
            cost,
            bounds,
            terminal: None,
        },
        config(0.6, 0.001, adjoint),
    )
    .unwrap()
}

#[test]
fn the_hybrid_mode_insertion_gradient_matches_finite_differences_through_a_reset_and_the_smooth_one_does_not() {
    // The ball is falling onto a sloped floor: an action before the impact
    // changes the cost mostly through the bounce that follows.
    let x0 = Vector::<4>::new(0.2, 0.4, 0.5, -1.0);
    let w = Vector::<2>::new(3.0, -6.0);
    for (kind, must_match) in [(AdjointKind::Hybrid, true), (AdjointKind::Smooth, false)] {
        let mut sac = ball_sac(kind);
        sac.sensitivity(0.0, &x0, 0).unwrap();
        let impact = sac
            .nominal()
            .iter()
            .find(|n| n.event != sac_core::rollout::NO_EVENT)
            .unwrap()
            .t;
        for s in [0.02, 0.05, 0.1] {
            assert!(s < impact - 0.02, "the action must come before the impact at {impact}");
            let node = *sac.nominal().iter().find(|n| (n.t - s).abs() < 1e-9).unwrap();
            let predicted = node.rho.dot(&(node.f(&w) - node.f(&node.u)));
            let mut errors = vec![];
            for lambda in [1e-3, 1e-4, 1e-5] {
                let jw = sac.cost_with_action(s, s + lambda, &w).unwrap();
                let j0 = sac.cost_with_action(s, s + lambda, &node.u).unwrap();
                errors.push((((jw - j0) / lambda) - predicted).abs() / predicted.abs());
            }
            let last = *errors.last().unwrap();
            if must_match {
                assert!(last < 0.01, "hybrid at s = {s}: relative errors {errors:?}");
            } else {
                assert!(
                    last > 0.1,
                    "the smooth adjoint should miss the reset's effect at s = {s}: {errors:?}"
                );
            }
        }
    }
}

#[test]
fn impact_times_do_not_depend_on_the_integration_step() {
    use sac_core::{Plant, PlantConfig, Schedule};
    for (a, k) in [(0.0, 0.0), (0.2, 3.0)] {
        let model = BouncingBall {
            gravity: 9.81,
            restitution: 0.9,
            amplitude: a,
            wavenumber: k,
        };
        let mut runs = vec![];
        for dt in [0.001, 0.0037, 0.01] {
            let metric = Cost::new(
                Matrix::<4, 4>::zeros(),
                Matrix::<4, 4>::zeros(),
                Matrix::<2, 2>::identity(),
                Vector::<4>::zeros(),
                [false; 4],
            );
            let mut plant = Plant::new(
                model,
                PlantConfig {
                    dt,
                    metric,
                    max_events: 1000,
                },
                0.0,
                Vector::<4>::new(0.1, 1.0, 0.4, 0.0),
                0,
            );
            let schedule = Schedule::<2>::with_capacity(4);
            let mut impacts = vec![];
            for s in 0..300 {
                plant.advance((s + 1) as f64 * 0.01, &schedule).unwrap();
                impacts.extend(
                    plant
                        .last_nodes()
                        .iter()
                        .filter(|n| n.event != sac_core::rollout::NO_EVENT)
                        .map(|n| n.t),
                );
            }
            assert!(impacts.len() >= 3, "{impacts:?}");
            runs.push(impacts);
        }
        for r in &runs[1..] {
            assert_eq!(r.len(), runs[0].len());
            for (x, y) in r.iter().zip(&runs[0]) {
                assert!((x - y).abs() < 1e-9, "impact at {x} vs {y} (floor amplitude {a})");
            }
        }
    }
}
