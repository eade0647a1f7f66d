//! Two-link pendula under one torque: the pendubot (torque at the base joint) and
//! the acrobot (torque at the elbow), Sec. III-B.
//!
//! Angle convention: both angles are absolute, each link measured from upright
//! (θ₁ of the first link, θ₂ of the second, 0 = pointing up, π = hanging), which
//! is the convention the paper's LQR gains stabilize. State (θ₁, θ̇₁, θ₂, θ̇₂).
//!
//! With Δ = θ₁ − θ₂ the Lagrangian equations are M(Δ) q̈ = r(x) + B τ with
//!
//! M = [[a, b cos Δ], [b cos Δ, c]],  a = m₁l_c1² + I₁ + m₂l₁²,  b = m₂l₁l_c2,  c = m₂l_c2² + I₂,
//! r = (d₁ sin θ₁ − b sin Δ θ̇₂²,  d₂ sin θ₂ + b sin Δ θ̇₁²),  d₁ = (m₁l_c1 + m₂l₁) g,  d₂ = m₂l_c2 g,
//!
//! and, because a joint torque τ₂ between the links does work τ₂ δ(θ₂ − θ₁),
//! B = (1, 0) for the pendubot and B = (−1, 1) for the acrobot. I₁, I₂ are about
//! each link's centre of mass.

use sac_core::{Alpha, Fallback, LineSearch, Location, Matrix, Model, SacConfig, TimeSearch, Vector};

use crate::build::{RegistryModel, positive};
use crate::preset::{Preset, PresetError, ReferenceSpec, TerminalSpec, base_config};

/// Where the single torque acts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Actuation {
    /// At the base joint: the pendubot.
    Base,
    /// At the elbow: the acrobot.
    Elbow,
}

/// A two-link pendulum with one actuated joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoLink {
    /// Which joint is actuated.
    pub actuation: Actuation,
    a: f64,
    b: f64,
    c: f64,
    d1: f64,
    d2: f64,
}

/// The physical parameters of a two-link pendulum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoLinkParams {
    /// Link masses [kg].
    pub m1: f64,
    /// Second link mass [kg].
    pub m2: f64,
    /// First link length [m].
    pub l1: f64,
    /// Distance from the base joint to link 1's centre of mass [m].
    pub lc1: f64,
    /// Distance from the elbow to link 2's centre of mass [m].
    pub lc2: f64,
    /// Link 1's inertia about its centre of mass [kg m²].
    pub i1: f64,
    /// Link 2's inertia about its centre of mass [kg m²].
    pub i2: f64,
    /// Gravity [m/s²].
    pub g: f64,
}

impl TwoLink {
    /// A two-link model from its physical parameters.
    pub fn new(actuation: Actuation, p: TwoLinkParams) -> Self {
        TwoLink {
            actuation,
            a: p.m1 * p.lc1 * p.lc1 + p.i1 + p.m2 * p.l1 * p.l1,
            b: p.m2 * p.l1 * p.lc2,
            c: p.m2 * p.lc2 * p.lc2 + p.i2,
            d1: (p.m1 * p.lc1 + p.m2 * p.l1) * p.g,
            d2: p.m2 * p.lc2 * p.g,
        }
    }

    #[inline]
    fn input(&self) -> (f64, f64) {
        match self.actuation {
            Actuation::Base => (1.0, 0.0),
            Actuation::Elbow => (-1.0, 1.0),
        }
    }

    /// Mass-matrix inverse entries (i11, i12, i22) and sin/cos pieces.
    #[inline]
    fn parts(&self, x: &Vector<4>) -> Parts {
        let (s1, c1) = x[0].sin_cos();
        let (s2, c2) = x[2].sin_cos();
        let (sd, cd) = (x[0] - x[2]).sin_cos();
        let m12 = self.b * cd;
        let det = self.a * self.c - m12 * m12;
        let inv = 1.0 / det;
        Parts {
            s1,
            c1,
            s2,
            c2,
            sd,
            cd,
            i11: self.c * inv,
            i12: -m12 * inv,
            i22: self.a * inv,
        }
    }
}

#[derive(Clone, Copy)]
struct Parts {
    s1: f64,
    c1: f64,
    s2: f64,
    c2: f64,
    sd: f64,
    cd: f64,
    i11: f64,
    i12: f64,
    i22: f64,
}

impl TwoLink {
    #[inline(always)]
    fn affine_from(&self, p: &Parts, x: &Vector<4>) -> (Vector<4>, Matrix<4, 1>) {
        let r1 = self.d1 * p.s1 - self.b * p.sd * x[3] * x[3];
        let r2 = self.d2 * p.s2 + self.b * p.sd * x[1] * x[1];
        let (b1, b2) = self.input();
        let g = Vector::<4>::new(x[1], p.i11 * r1 + p.i12 * r2, x[3], p.i12 * r1 + p.i22 * r2);
        let h = Matrix::<4, 1>::new(0.0, p.i11 * b1 + p.i12 * b2, 0.0, p.i12 * b1 + p.i22 * b2);
        (g, h)
    }

    #[inline(always)]
    fn jacobian_from(&self, p: &Parts, x: &Vector<4>, u: &Vector<1>) -> Matrix<4, 4> {
        let (w1d2, w2d1) = (x[3] * x[3], x[1] * x[1]);
        let (b1, b2) = self.input();
        let w1 = self.d1 * p.s1 - self.b * p.sd * w1d2 + b1 * u[0];
        let w2 = self.d2 * p.s2 + self.b * p.sd * w2d1 + b2 * u[0];
        let qdd1 = p.i11 * w1 + p.i12 * w2;
        let qdd2 = p.i12 * w1 + p.i22 * w2;
        // ∂q̈/∂z = M⁻¹ (∂w/∂z − ∂M/∂z q̈); only θ₁ and θ₂ enter M, through Δ.
        let bs = self.b * p.sd;
        let bc = self.b * p.cd;
        // ∂M/∂θ₁ = [[0, −b sin Δ], [−b sin Δ, 0]] = −∂M/∂θ₂.
        let dm_q1 = (-bs * qdd2, -bs * qdd1);
        let dw_t1 = (self.d1 * p.c1 - bc * w1d2 - dm_q1.0, bc * w2d1 - dm_q1.1);
        let dw_t2 = (bc * w1d2 + dm_q1.0, self.d2 * p.c2 - bc * w2d1 + dm_q1.1);
        let dw_v1 = (0.0, 2.0 * bs * x[1]);
        let dw_v2 = (-2.0 * bs * x[3], 0.0);
        let col = |d: (f64, f64)| (p.i11 * d.0 + p.i12 * d.1, p.i12 * d.0 + p.i22 * d.1);
        let (a10, a30) = col(dw_t1);
        let (a11, a31) = col(dw_v1);
        let (a12, a32) = col(dw_t2);
        let (a13, a33) = col(dw_v2);
        Matrix::<4, 4>::new(
            0.0, 1.0, 0.0, 0.0, //
            a10, a11, a12, a13, //
            0.0, 0.0, 0.0, 1.0, //
            a30, a31, a32, a33,
        )
    }
}

impl Model<4, 1> for TwoLink {
    #[inline]
    fn affine(&self, _t: f64, _q: Location, x: &Vector<4>) -> (Vector<4>, Matrix<4, 1>) {
        self.affine_from(&self.parts(x), x)
    }

    #[inline]
    fn jacobian(&self, _t: f64, _q: Location, x: &Vector<4>, u: &Vector<1>) -> Matrix<4, 4> {
        self.jacobian_from(&self.parts(x), x, u)
    }

    #[inline]
    fn affine_jacobian(
        &self,
        _t: f64,
        _q: Location,
        x: &Vector<4>,
        u: &Vector<1>,
    ) -> (Vector<4>, Matrix<4, 1>, Matrix<4, 4>) {
        let p = self.parts(x);
        let (g, h) = self.affine_from(&p, x);
        (g, h, self.jacobian_from(&p, x, u))
    }

    fn state_names(&self) -> [&'static str; 4] {
        ["theta1", "theta1_dot", "theta2", "theta2_dot"]
    }
    fn control_names(&self) -> [&'static str; 1] {
        ["tau"]
    }
    fn angles(&self) -> [bool; 4] {
        [true, false, true, false]
    }
}

fn from_preset(p: &Preset, actuation: Actuation) -> Result<TwoLink, PresetError> {
    Ok(TwoLink::new(
        actuation,
        TwoLinkParams {
            m1: positive(p, "m1")?,
            m2: positive(p, "m2")?,
            l1: positive(p, "l1")?,
            lc1: positive(p, "lc1")?,
            lc2: positive(p, "lc2")?,
            i1: positive(p, "I1")?,
            i2: positive(p, "I2")?,
            g: positive(p, "g")?,
        },
    ))
}

/// The pendubot's registry wrapper (torque at the base).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pendubot(pub TwoLink);
/// The acrobot's registry wrapper (torque at the elbow).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Acrobot(pub TwoLink);

macro_rules! delegate {
    ($t:ty, $act:expr) => {
        impl Model<4, 1> for $t {
            #[inline]
            fn affine(&self, t: f64, q: Location, x: &Vector<4>) -> (Vector<4>, Matrix<4, 1>) {
                self.0.affine(t, q, x)
            }
            #[inline]
            fn jacobian(&self, t: f64, q: Location, x: &Vector<4>, u: &Vector<1>) -> Matrix<4, 4> {
                self.0.jacobian(t, q, x, u)
            }
            #[inline]
            fn affine_jacobian(
                &self,
                t: f64,
                q: Location,
                x: &Vector<4>,
                u: &Vector<1>,
            ) -> (Vector<4>, Matrix<4, 1>, Matrix<4, 4>) {
                self.0.affine_jacobian(t, q, x, u)
            }
            fn state_names(&self) -> [&str; 4] {
                self.0.state_names()
            }
            fn control_names(&self) -> [&str; 1] {
                self.0.control_names()
            }
            fn angles(&self) -> [bool; 4] {
                self.0.angles()
            }
        }
        impl crate::build::FromPreset<4, 1> for $t {
            fn from_preset(p: &Preset) -> Result<Self, PresetError> {
                Ok(Self(from_preset(p, $act)?))
            }
        }

        impl RegistryModel<4, 1> for $t {}
    };
}
delegate!(Pendubot, Actuation::Base);
delegate!(Acrobot, Actuation::Elbow);

fn named(v: &[(&str, f64)]) -> Vec<(String, f64)> {
    v.iter().map(|(k, x)| (k.to_string(), *x)).collect()
}

/// The pendubot's parameters (Sec. III-B, from the paper's refs. [1], [48]).
pub(crate) fn pendubot_params() -> Vec<(String, f64)> {
    named(&[
        ("m1", 1.0367),
        ("m2", 0.5549),
        ("l1", 0.1508),
        ("l2", 0.2667),
        ("lc1", 0.1206),
        ("lc2", 0.1135),
        ("I1", 0.0031),
        ("I2", 0.0035),
        ("g", 9.81),
    ])
}

/// The acrobot's parameters (Sec. III-B, from the paper's refs. [59], [78]).
pub(crate) fn acrobot_params() -> Vec<(String, f64)> {
    named(&[
        ("m1", 1.0),
        ("m2", 1.0),
        ("l1", 1.0),
        ("l2", 2.0),
        ("lc1", 0.5),
        ("lc2", 1.0),
        ("I1", 0.083),
        ("I2", 0.33),
        ("g", 9.81),
    ])
}

const ANY: f64 = 1e9;

/// pendubot (Sec. III-B): 200 Hz, |τ| ≤ 7 N m, Q = Diag[100, 1e-4, 200, 1e-4],
/// P₁ = 0, R = 0.1, γ = −15, T = 0.5 s, LQR K = (−0.23, −1.74, −28.99, −3.86)
/// once |θ₁|, |θ₂| ≤ 0.05. Unstated and chosen: Δt_init = 5 ms, ω = 0.5,
/// k_max = 8, the time search on (β = 1.6), t_calc = 0, RK4 at 10 ms. The
/// pendubot's links are light (a 7 N m torque gives ~230 rad/s²), so the
/// first-order cost model holds only for actions of a few ms: longer first
/// durations make the line search fail and the links spin.
pub(crate) fn pendubot_preset() -> Preset {
    Preset {
        name: "paper".into(),
        description: "Sec. III-B: pendubot swing-up with an LQR catch (Fig. 8)".into(),
        params: pendubot_params(),
        sac: SacConfig {
            horizon: 0.5,
            dt: 0.01,
            sample_time: 0.005,
            t_calc: 0.0,
            alpha: Alpha::Relative(-15.0),
            time_search: TimeSearch::PAPER,
            line_search: LineSearch {
                dt_init: 0.005,
                omega: 0.5,
                k_max: 8,
                dj_min: 0.0,
                dj_min_frac: 0.0,
                fallback: Fallback::LastIfNoWorse,
            },
            ..base_config()
        },
        q: vec![100.0, 1e-4, 200.0, 1e-4],
        p1: vec![0.0; 4],
        r: vec![0.1],
        barriers: vec![],
        penalty: None,
        reference: ReferenceSpec::Constant,
        goal: vec![0.0; 4],
        bounds_min: vec![-7.0],
        bounds_max: vec![7.0],
        terminal: Some(TerminalSpec {
            gain: vec![-0.23, -1.74, -28.99, -3.86],
            enter: vec![0.05, ANY, 0.05, ANY],
            exit: vec![0.5, ANY, 0.5, ANY],
        }),
        x0: vec![std::f64::consts::PI, 0.0, std::f64::consts::PI, 0.0],
        q0: 0,
        plant_dt: 0.001,
    }
}

/// acrobot (Sec. III-B): 400 Hz, |τ| ≤ 15 N m, Q = Diag[1000, 0, 250, 0],
/// P₁ = Diag[100, 0, 100, 0], R = 0.1, γ = −15, T = 0.6 s, LQR K =
/// (−142.73, −54.27, −95.23, −48.42) once every configuration variable is within
/// 0.25. Unstated and chosen: Δt_init = 0.2 s, ω = 0.5, k_max = 4, acceptance
/// only when the cost falls by 1% of J₁,init (the authors' own rule), no time
/// search, t_calc = 0, RK4 at 10 ms. The catch is fragile: from the paper's
/// start it swings up and LQR holds from 2.76 s, but starts 0.01 rad away reach
/// the LQR region too fast to be held within 20 s. For the same reason this is
/// the one paper preset whose line search applies nothing when no trial meets
/// the threshold (`Fallback::Nothing`): with the paper's fallback (apply the
/// last trial if it did not raise the cost) it reaches the region at 2.52 s,
/// too fast, and LQR never holds.
pub(crate) fn acrobot_preset() -> Preset {
    Preset {
        name: "paper".into(),
        description: "Sec. III-B: acrobot swing-up with an LQR catch".into(),
        params: acrobot_params(),
        sac: SacConfig {
            horizon: 0.6,
            dt: 0.01,
            sample_time: 0.0025,
            t_calc: 0.0,
            alpha: Alpha::Relative(-15.0),
            time_search: TimeSearch::Off,
            line_search: LineSearch {
                dt_init: 0.2,
                omega: 0.5,
                k_max: 4,
                dj_min: 0.0,
                dj_min_frac: -0.01,
                fallback: Fallback::Nothing,
            },
            ..base_config()
        },
        q: vec![1000.0, 0.0, 250.0, 0.0],
        p1: vec![100.0, 0.0, 100.0, 0.0],
        r: vec![0.1],
        barriers: vec![],
        penalty: None,
        reference: ReferenceSpec::Constant,
        goal: vec![0.0; 4],
        bounds_min: vec![-15.0],
        bounds_max: vec![15.0],
        terminal: Some(TerminalSpec {
            gain: vec![-142.73, -54.27, -95.23, -48.42],
            enter: vec![0.25, ANY, 0.25, ANY],
            exit: vec![1.0, ANY, 1.0, ANY],
        }),
        x0: vec![std::f64::consts::PI, 0.0, std::f64::consts::PI, 0.0],
        q0: 0,
        plant_dt: 0.0005,
    }
}
