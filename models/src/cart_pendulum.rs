//! The cart-pendulum of eq. 16 under cart-acceleration control, and its reduced
//! two-state form (the pendulum alone, Sec. III-A2).
//!
//! State (θ, θ̇, x_c, ẋ_c): θ is the pendulum angle from upright (0 = inverted,
//! π = hanging), x_c the cart position. Control a_c, the cart's acceleration.
//! θ̈ = (g/h) sin θ + a_c cos θ / h.

use sac_core::{
    Alpha, ApplyWindow, Fallback, LineSearch, Location, Matrix, Model, SacConfig, Saturation, TimeSearch, Vector,
};

use crate::build::{RegistryModel, positive};
use crate::preset::{Preset, PresetError, ReferenceSpec, base_config};

/// The 4-state cart-pendulum (eq. 16).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartPendulum {
    /// Pendulum length h [m].
    pub length: f64,
    /// Gravity g [m/s²].
    pub gravity: f64,
}

/// The reduced cart-pendulum: the first two components of eq. 16.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartPendulumReduced {
    /// Pendulum length h [m].
    pub length: f64,
    /// Gravity g [m/s²].
    pub gravity: f64,
}

impl Model<4, 1> for CartPendulum {
    #[inline]
    fn affine(&self, _t: f64, _q: Location, x: &Vector<4>) -> (Vector<4>, Matrix<4, 1>) {
        let (s, c) = x[0].sin_cos();
        let g = Vector::<4>::new(x[1], self.gravity / self.length * s, x[3], 0.0);
        let h = Matrix::<4, 1>::new(0.0, c / self.length, 0.0, 1.0);
        (g, h)
    }
    #[inline]
    fn affine_jacobian(
        &self,
        _t: f64,
        _q: Location,
        x: &Vector<4>,
        u: &Vector<1>,
    ) -> (Vector<4>, Matrix<4, 1>, Matrix<4, 4>) {
        let (s, c) = x[0].sin_cos();
        let g = Vector::<4>::new(x[1], self.gravity / self.length * s, x[3], 0.0);
        let h = Matrix::<4, 1>::new(0.0, c / self.length, 0.0, 1.0);
        let mut a = Matrix::<4, 4>::zeros();
        a[(0, 1)] = 1.0;
        a[(1, 0)] = (self.gravity * c - u[0] * s) / self.length;
        a[(2, 3)] = 1.0;
        (g, h, a)
    }
    #[inline]
    fn dynamics(&self, _t: f64, _q: Location, x: &Vector<4>, u: &Vector<1>) -> Vector<4> {
        let (s, c) = x[0].sin_cos();
        Vector::<4>::new(x[1], (self.gravity * s + u[0] * c) / self.length, x[3], u[0])
    }
    #[inline]
    fn jacobian(&self, _t: f64, _q: Location, x: &Vector<4>, u: &Vector<1>) -> Matrix<4, 4> {
        let (s, c) = x[0].sin_cos();
        let mut a = Matrix::<4, 4>::zeros();
        a[(0, 1)] = 1.0;
        a[(1, 0)] = (self.gravity * c - u[0] * s) / self.length;
        a[(2, 3)] = 1.0;
        a
    }
    fn state_names(&self) -> [&'static str; 4] {
        ["theta", "theta_dot", "x_c", "x_c_dot"]
    }
    fn control_names(&self) -> [&'static str; 1] {
        ["a_c"]
    }
    fn angles(&self) -> [bool; 4] {
        [true, false, false, false]
    }
}

impl Model<2, 1> for CartPendulumReduced {
    #[inline]
    fn affine(&self, _t: f64, _q: Location, x: &Vector<2>) -> (Vector<2>, Matrix<2, 1>) {
        let (s, c) = x[0].sin_cos();
        (
            Vector::<2>::new(x[1], self.gravity / self.length * s),
            Matrix::<2, 1>::new(0.0, c / self.length),
        )
    }
    #[inline]
    fn affine_jacobian(
        &self,
        _t: f64,
        _q: Location,
        x: &Vector<2>,
        u: &Vector<1>,
    ) -> (Vector<2>, Matrix<2, 1>, Matrix<2, 2>) {
        let (s, c) = x[0].sin_cos();
        let g = Vector::<2>::new(x[1], self.gravity / self.length * s);
        let h = Matrix::<2, 1>::new(0.0, c / self.length);
        (
            g,
            h,
            Matrix::<2, 2>::new(0.0, 1.0, (self.gravity * c - u[0] * s) / self.length, 0.0),
        )
    }
    #[inline]
    fn dynamics(&self, _t: f64, _q: Location, x: &Vector<2>, u: &Vector<1>) -> Vector<2> {
        let (s, c) = x[0].sin_cos();
        Vector::<2>::new(x[1], (self.gravity * s + u[0] * c) / self.length)
    }
    #[inline]
    fn jacobian(&self, _t: f64, _q: Location, x: &Vector<2>, u: &Vector<1>) -> Matrix<2, 2> {
        let (s, c) = x[0].sin_cos();
        Matrix::<2, 2>::new(0.0, 1.0, (self.gravity * c - u[0] * s) / self.length, 0.0)
    }
    fn state_names(&self) -> [&'static str; 2] {
        ["theta", "theta_dot"]
    }
    fn control_names(&self) -> [&'static str; 1] {
        ["a_c"]
    }
    fn angles(&self) -> [bool; 2] {
        [true, false]
    }
}

impl crate::build::FromPreset<4, 1> for CartPendulum {
    fn from_preset(p: &Preset) -> Result<Self, PresetError> {
        Ok(CartPendulum {
            length: positive(p, "h")?,
            gravity: positive(p, "g")?,
        })
    }
}

impl RegistryModel<4, 1> for CartPendulum {}

impl crate::build::FromPreset<2, 1> for CartPendulumReduced {
    fn from_preset(p: &Preset) -> Result<Self, PresetError> {
        Ok(CartPendulumReduced {
            length: positive(p, "h")?,
            gravity: positive(p, "g")?,
        })
    }
}

impl RegistryModel<2, 1> for CartPendulumReduced {}

pub(crate) fn params() -> Vec<(String, f64)> {
    vec![("h".into(), 2.0), ("g".into(), 9.81)]
}

/// cp-10hz (Sec. III-A1): 10 Hz, |a| ≤ 4.8, Q = Diag[200, 0, (x_c/2)⁸, 50], P₁ = 0,
/// R = 0.3, T = 1.5 s, from hanging. Unstated and chosen: a fixed α_d = −1000
/// (the value of the paper's Fig. 4), Δt_init = 0.5 s, ω = 0.5, k_max = 8, the
/// time search on (β = 1.6), whole actions committed (at 10 Hz an action is
/// longer than a sample, as Fig. 5 shows), RK4 at 10 ms, t_calc = 0. Cutting
/// actions to one sample, or turning the time search off, pumps energy too
/// slowly to invert within 20 s.
pub(crate) fn preset_10hz() -> Preset {
    Preset {
        name: "paper-10hz".into(),
        description: "Sec. III-A1: low-frequency constrained inversion (Fig. 5)".into(),
        params: params(),
        sac: SacConfig {
            horizon: 1.5,
            dt: 0.01,
            sample_time: 0.1,
            t_calc: 0.0,
            alpha: Alpha::Fixed(-1000.0),
            time_search: TimeSearch::PAPER,
            apply: ApplyWindow::Full,
            line_search: LineSearch {
                dt_init: 0.5,
                omega: 0.5,
                k_max: 8,
                dj_min: 0.0,
                dj_min_frac: 0.0,
                fallback: Fallback::LastIfNoWorse,
            },
            saturation: Saturation::Elementwise,
            ..base_config()
        },
        q: vec![200.0, 0.0, 0.0, 50.0],
        p1: vec![0.0; 4],
        r: vec![0.3],
        barriers: vec![sac_core::Barrier {
            index: 2,
            of_state: 2,
            center: 0.0,
            scale: 2.0,
            power: 8,
        }],
        penalty: None,
        reference: ReferenceSpec::Constant,
        goal: vec![0.0; 4],
        bounds_min: vec![-4.8],
        bounds_max: vec![4.8],
        terminal: None,
        x0: vec![std::f64::consts::PI, 0.0, 0.0, 0.0],
        q0: 0,
        plant_dt: 0.001,
    }
}

/// cp-1khz (Sec. III-A2): 1 kHz, |a| ≤ 25, Q = 0, P₁ = Diag[500, 0], R = 0.3,
/// T = 0.28 s. Unstated and chosen: α_d = −10·J₁,init, Δt_init = 0.2 s, ω = 0.5,
/// k_max = 4, t_calc = t_s = 1 ms, the time search on (β = 1.6), RK4 at 28 ms
/// (T/10: J_pend is the same to 0.1 from 1 ms to 28 ms steps, because the
/// pendulum is slow, ω = √(g/h) = 2.2 rad/s).
pub(crate) fn preset_1khz() -> Preset {
    Preset {
        name: "paper-1khz".into(),
        description: "Sec. III-A2: high-frequency inversion with a terminal-only cost (Fig. 6)".into(),
        params: params(),
        sac: SacConfig {
            horizon: 0.28,
            dt: 0.028,
            sample_time: 0.001,
            t_calc: 0.001,
            alpha: Alpha::Relative(-10.0),
            time_search: TimeSearch::PAPER,
            line_search: LineSearch {
                dt_init: 0.2,
                omega: 0.5,
                k_max: 4,
                dj_min: 0.0,
                dj_min_frac: 0.0,
                fallback: Fallback::LastIfNoWorse,
            },
            ..base_config()
        },
        q: vec![0.0, 0.0],
        p1: vec![500.0, 0.0],
        r: vec![0.3],
        barriers: vec![],
        penalty: None,
        reference: ReferenceSpec::Constant,
        goal: vec![0.0, 0.0],
        bounds_min: vec![-25.0],
        bounds_max: vec![25.0],
        terminal: None,
        x0: vec![std::f64::consts::PI, 0.0],
        q0: 0,
        plant_dt: 0.001,
    }
}

/// cp-740 (Sec. III-A3): the reduced model at 1 kHz with T = 1.2 s and the
/// running cost of eq. 19, Q = Diag[1000, 10], R = 0.3. Unstated and chosen as
/// for cp-1khz (the time search on), with RK4 at 60 ms (T/20): every grid point
/// settles to the same 1.7e-4 rad, and the sweep fits in a minute. With the
/// time search off, 2 of 740 starts (at rest just past horizontal) are held
/// near θ = 1.9 rad by saturated cart acceleration, a local minimum; waiting by
/// eq. 17 lets them fall through it.
pub(crate) fn preset_ic() -> Preset {
    let mut p = preset_1khz();
    p.name = "paper-ic".into();
    p.description = "Sec. III-A3: convergence from a grid of initial conditions".into();
    p.sac.horizon = 1.2;
    p.sac.dt = 0.06;
    p.q = vec![1000.0, 10.0];
    p.p1 = vec![0.0, 0.0];
    p
}
