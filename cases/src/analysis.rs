//! mass-1d (Sec. V-A, Fig. 10–12): not a closed loop but an analysis of one
//! nominal trajectory — the needle variation, the hybrid adjoint, the reset's
//! Π and the sensitivity to when the needle is applied.

use sac_core::rollout::NO_EVENT;
use sac_core::variation::needle;
use sac_core::{Bounds, Cost, Matrix, Node, Problem, Sac, Vector};
use sac_models::bouncing::BouncingMass;

use crate::case::{Check, Limit};
use crate::plot::Series;

/// Everything the mass-1d analysis measures, with the series for its plots.
#[derive(Clone, Debug)]
pub struct Mass1d {
    /// The horizon t_f the analysis uses.
    pub tf: f64,
    /// ν(t_f): the cost variation's direction at the final time.
    pub nu_tf: f64,
    /// Largest |ρ̄·Ψ̄ − ν(t_f)| / |ν(t_f)| over [τ, t_f] (eq. 38 says 0).
    pub inner_dev: f64,
    /// The nominal impact time.
    pub impact: f64,
    /// The first-order impact-time change ε dΔt/dε for ε = 0.1 s.
    pub impact_shift: f64,
    /// The impact time of the real perturbed simulation minus the nominal one.
    pub impact_shift_real: f64,
    /// Π at the impact (eq. 34).
    pub pi: Matrix<2, 2>,
    /// Eq. 34's Π for this system: [[−1, 0], [2(u − g)/ż⁻, −1]].
    pub pi_expected: Matrix<2, 2>,
    /// Largest |z_n + εΨ_z − z_real| away from the impacts, for ε = 0.1 and 0.01.
    pub first_order_err: (f64, f64),
    /// Whether dJ/dλ of the needle is positive before the impact and negative after.
    pub sign_change: bool,
    /// Fig. 10: z of the nominal, the perturbed simulation and the first-order model.
    pub heights: Vec<Series>,
    /// Fig. 11: ν, Ψ_z, Ψ_ż and ρ̄·Ψ̄ over time.
    pub variations: Vec<Series>,
    /// Fig. 12: ρ̄·Ψ̄ at τ (the needle's sensitivity) against τ.
    pub sensitivity: Vec<Series>,
}

/// Runs the analysis with the registry's `bouncing-mass` "paper" preset: the
/// mass dropped from 1 m, the needle w = −5 m/s² at τ = 0.1 s with a = 1,
/// ε = 0.1 s.
pub fn mass_1d() -> Mass1d {
    let preset = sac_models::model("bouncing-mass")
        .and_then(|m| m.preset("paper"))
        .expect("the bouncing-mass paper preset");
    let model = BouncingMass {
        gravity: preset.param("g"),
        restitution: preset.param("e"),
    };
    let cost = Cost::new(
        Matrix::<2, 2>::from_diagonal(&Vector::<2>::from_column_slice(&preset.q)),
        Matrix::<2, 2>::from_diagonal(&Vector::<2>::from_column_slice(&preset.p1)),
        Matrix::<1, 1>::new(preset.r[0]),
        Vector::<2>::from_column_slice(&preset.goal),
        [false, false],
    );
    let problem = Problem {
        model,
        cost,
        bounds: Bounds::symmetric(Vector::<1>::new(10.0)),
        terminal: None,
    };
    let mut config = preset.sac;
    config.dt = 0.001;
    let mut sac = Sac::new(problem, config).expect("mass-1d configuration");
    let x0 = Vector::<2>::from_column_slice(&preset.x0);
    sac.sensitivity(0.0, &x0, 0).expect("mass-1d nominal");
    let nodes: Vec<Node<2, 1>> = sac.nominal().to_vec();
    let cost = sac.problem().cost.clone();
    let (tau, w, eps) = (0.1, Vector::<1>::new(-5.0), 0.1);
    let (var, shifts) = needle(&model, &cost, &nodes, tau, &w, 1.0);
    let nu_tf = var.last().map_or(f64::NAN, |p| p.nu);
    let inner_dev = var
        .iter()
        .map(|p| ((p.inner - nu_tf) / nu_tf).abs())
        .fold(0.0, f64::max);
    let i = nodes
        .iter()
        .position(|n| n.event != NO_EVENT)
        .expect("an impact in the horizon");
    let impact = nodes[i].t;
    let pi = sac_core::adjoint::reset_matrix(&model, &nodes[i], &nodes[i + 1]);
    let pi_expected = Matrix::<2, 2>::new(-1.0, 0.0, 2.0 * (0.0 - model.gravity) / nodes[i].x[1], -1.0);

    // The real perturbed simulations (the needle of duration ε ending at τ).
    let flow = |n: &&Node<2, 1>| n.event == NO_EVENT;
    let mut real = Vec::new();
    let mut first_order_err = (0.0, 0.0);
    let mut impact_real = f64::NAN;
    for e in [eps, 0.01] {
        sac.cost_with_action(tau - e, tau, &w).expect("perturbed rollout");
        let trial: Vec<Node<2, 1>> = sac.trial().to_vec();
        let mut worst: f64 = 0.0;
        for p in &var {
            let Some(n) = nodes.iter().filter(flow).find(|n| (n.t - p.t).abs() < 1e-9) else {
                continue;
            };
            let Some(r) = trial.iter().filter(flow).find(|n| (n.t - p.t).abs() < 1e-9) else {
                continue;
            };
            // Away from the impacts the first-order model is smooth.
            let near = (p.t - impact).abs() < 0.06 || (p.t - tau).abs() < 1e-9;
            if !near {
                worst = worst.max((n.x[0] + e * p.psi[0] - r.x[0]).abs());
            }
        }
        if e == eps {
            first_order_err.0 = worst;
            impact_real = trial.iter().find(|n| n.event != NO_EVENT).map_or(f64::NAN, |n| n.t);
            real = trial.iter().filter(flow).map(|n| (n.t, n.x[0])).collect();
        } else {
            first_order_err.1 = worst;
        }
    }
    let impact_shift = eps * shifts.first().map_or(f64::NAN, |s| s.dt_deps);

    // Fig. 12: the needle's sensitivity ρ(τ)ᵀ(f(w) − f(u)) at every τ.
    let sens: Vec<(f64, f64)> = nodes
        .iter()
        .filter(flow)
        .map(|n| (n.t, n.rho.dot(&(n.f(&w) - n.f(&n.u)))))
        .collect();
    let sign_change = sens.iter().all(|&(t, s)| {
        if t >= tau && t < impact - 0.01 {
            s > 0.0
        } else if t > impact + 0.01 && t < config.horizon - 0.05 {
            s < 0.0
        } else {
            true
        }
    });

    let nominal: Vec<(f64, f64)> = nodes.iter().filter(flow).map(|n| (n.t, n.x[0])).collect();
    let first: Vec<(f64, f64)> = var
        .iter()
        .filter_map(|p| {
            nodes
                .iter()
                .filter(flow)
                .find(|n| (n.t - p.t).abs() < 1e-9)
                .map(|n| (p.t, n.x[0] + eps * p.psi[0]))
        })
        .collect();
    Mass1d {
        tf: config.horizon,
        nu_tf,
        inner_dev,
        impact,
        impact_shift,
        impact_shift_real: impact_real - impact,
        pi,
        pi_expected,
        first_order_err,
        sign_change,
        heights: vec![
            ("nominal z_n".into(), nominal),
            ("perturbed (simulated)".into(), real),
            ("first order z_n + eps Psi_z".into(), first),
        ],
        variations: vec![
            ("nu".into(), var.iter().map(|p| (p.t, p.nu)).collect()),
            ("Psi_z".into(), var.iter().map(|p| (p.t, p.psi[0])).collect()),
            ("Psi_zdot".into(), var.iter().map(|p| (p.t, p.psi[1])).collect()),
            ("rho_bar . Psi_bar".into(), var.iter().map(|p| (p.t, p.inner)).collect()),
        ],
        sensitivity: vec![("dJ/dlambda of w = -5 at tau".into(), sens)],
    }
}

impl Mass1d {
    /// The judged checks (the tests in `sac-models` assert the same).
    pub fn checks(&self) -> Vec<Check> {
        let pi_err = (self.pi - self.pi_expected).norm();
        let ratio = self.first_order_err.1 / self.first_order_err.0;
        vec![
            Check::bound(
                "nu_tf",
                self.nu_tf,
                Limit::Within { target: 4.0, tol: 0.05 },
                format!("nu(t_f) = {:.3} with t_f = {} s (paper: 4)", self.nu_tf, self.tf),
            ),
            Check::bound(
                "inner_product_deviation",
                self.inner_dev,
                Limit::AtMost(1e-6),
                format!(
                    "rho_bar . Psi_bar constant after tau: largest relative deviation {:.1e}",
                    self.inner_dev
                ),
            ),
            Check::bound(
                "impact_shift",
                self.impact_shift,
                Limit::Within {
                    target: -0.04,
                    tol: 0.002,
                },
                format!(
                    "impact moves by {:.4} s to first order (paper -0.04 s; simulated {:.4} s) from {:.4} s",
                    self.impact_shift, self.impact_shift_real, self.impact
                ),
            ),
            Check::bound(
                "pi_error",
                pi_err,
                Limit::Below(1e-9),
                format!(
                    "Pi = [[{:.3}, {:.3}], [{:.3}, {:.3}]] is eq. 34's (error {pi_err:.1e})",
                    self.pi[(0, 0)],
                    self.pi[(0, 1)],
                    self.pi[(1, 0)],
                    self.pi[(1, 1)]
                ),
            ),
            Check::bound(
                "first_order_ratio",
                ratio,
                Limit::Below(1.0 / 30.0),
                format!(
                    "first-order model vs simulation away from impacts: {:.4} m at eps = 0.1 s, {:.6} m at 0.01 s (second order)",
                    self.first_order_err.0, self.first_order_err.1
                ),
            ),
            Check::flag(
                "sensitivity_sign_change",
                self.sign_change,
                f64::from(u8::from(self.sign_change)),
                "the needle's sensitivity is positive before the impact, negative after (Fig. 12)",
            ),
        ]
    }
}
