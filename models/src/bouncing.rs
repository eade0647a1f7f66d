//! Impacting point masses (Sec. V-A, V-B): the 1D bouncing mass and the 2D
//! bouncing ball over a flat or sinusoidal floor. Impacts reflect the velocity
//! about the floor's normal (restitution e, 1 = conservative).
//!
//! One location each, with a guard back into it: the paper's q₁ and q₂ of the
//! bouncing mass have the same dynamics, so a self-transition is the same
//! hybrid system (and the same Π, eq. 34).

use sac_core::{Alpha, Fallback, LineSearch, Location, Matrix, Model, SacConfig, TimeSearch, Vector};

use crate::build::{RegistryModel, positive};
use crate::preset::{Preset, PresetError, ReferenceSpec, base_config};

/// The 1D bouncing mass: state (z, ż), control u (an added acceleration),
/// guard z = 0, reset (z, ż) → (z, −e ż).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BouncingMass {
    /// Gravity [m/s²].
    pub gravity: f64,
    /// Coefficient of restitution.
    pub restitution: f64,
}

impl Model<2, 1> for BouncingMass {
    const HYBRID: bool = true;
    #[inline]
    fn affine(&self, _t: f64, _q: Location, x: &Vector<2>) -> (Vector<2>, Matrix<2, 1>) {
        (Vector::<2>::new(x[1], -self.gravity), Matrix::<2, 1>::new(0.0, 1.0))
    }
    #[inline]
    fn jacobian(&self, _t: f64, _q: Location, _x: &Vector<2>, _u: &Vector<1>) -> Matrix<2, 2> {
        Matrix::<2, 2>::new(0.0, 1.0, 0.0, 0.0)
    }
    fn state_names(&self) -> [&'static str; 2] {
        ["z", "z_dot"]
    }
    fn control_names(&self) -> [&'static str; 1] {
        ["u"]
    }
    fn guard_count(&self, _q: Location) -> usize {
        1
    }
    fn guard(&self, _t: f64, _q: Location, _k: usize, x: &Vector<2>) -> f64 {
        x[0]
    }
    fn guard_gradient(&self, _t: f64, _q: Location, _k: usize, _x: &Vector<2>) -> Vector<2> {
        Vector::<2>::new(1.0, 0.0)
    }
    fn reset(&self, _t: f64, q: Location, _k: usize, x: &Vector<2>) -> (Location, Vector<2>) {
        (q, Vector::<2>::new(x[0], -self.restitution * x[1]))
    }
    fn reset_jacobian(&self, _t: f64, _q: Location, _k: usize, _x: &Vector<2>) -> Matrix<2, 2> {
        Matrix::<2, 2>::new(1.0, 0.0, 0.0, -self.restitution)
    }
}

impl crate::build::FromPreset<2, 1> for BouncingMass {
    fn from_preset(p: &Preset) -> Result<Self, PresetError> {
        Ok(BouncingMass {
            gravity: positive(p, "g")?,
            restitution: restitution(p)?,
        })
    }
}

impl RegistryModel<2, 1> for BouncingMass {}

fn restitution(p: &Preset) -> Result<f64, PresetError> {
    let e = p.param("e");
    if (0.0..=1.0).contains(&e) {
        Ok(e)
    } else {
        Err(PresetError::BadValue {
            key: "params.e".into(),
            reason: format!("restitution must be in [0, 1], got {e}"),
        })
    }
}

/// The 2D bouncing ball: state (x, z, ẋ, ż), control (a_x, a_z), floor
/// z_F(x) = A cos(κ x) (flat when A = 0), guard z − z_F(x), reset reflecting the
/// velocity about the floor's unit normal: v⁺ = v − (1 + e)(v·n) n.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BouncingBall {
    /// Gravity [m/s²].
    pub gravity: f64,
    /// Coefficient of restitution.
    pub restitution: f64,
    /// Floor amplitude A [m].
    pub amplitude: f64,
    /// Floor wavenumber κ [rad/m].
    pub wavenumber: f64,
}

impl BouncingBall {
    /// The floor's slope s = dz_F/dx and its derivative.
    fn slope(&self, x: f64) -> (f64, f64) {
        let (s, c) = (self.wavenumber * x).sin_cos();
        (
            -self.amplitude * self.wavenumber * s,
            -self.amplitude * self.wavenumber * self.wavenumber * c,
        )
    }

    /// The floor height z_F(x).
    pub fn floor(&self, x: f64) -> f64 {
        self.amplitude * (self.wavenumber * x).cos()
    }
}

impl Model<4, 2> for BouncingBall {
    const HYBRID: bool = true;
    #[inline]
    fn affine(&self, _t: f64, _q: Location, x: &Vector<4>) -> (Vector<4>, Matrix<4, 2>) {
        let g = Vector::<4>::new(x[2], x[3], 0.0, -self.gravity);
        let h = Matrix::<4, 2>::new(0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0);
        (g, h)
    }
    #[inline]
    fn jacobian(&self, _t: f64, _q: Location, _x: &Vector<4>, _u: &Vector<2>) -> Matrix<4, 4> {
        let mut a = Matrix::<4, 4>::zeros();
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        a
    }
    fn state_names(&self) -> [&'static str; 4] {
        ["x", "z", "x_dot", "z_dot"]
    }
    fn control_names(&self) -> [&'static str; 2] {
        ["a_x", "a_z"]
    }
    fn guard_count(&self, _q: Location) -> usize {
        1
    }
    fn guard(&self, _t: f64, _q: Location, _k: usize, x: &Vector<4>) -> f64 {
        x[1] - self.floor(x[0])
    }
    fn guard_gradient(&self, _t: f64, _q: Location, _k: usize, x: &Vector<4>) -> Vector<4> {
        Vector::<4>::new(-self.slope(x[0]).0, 1.0, 0.0, 0.0)
    }
    fn reset(&self, _t: f64, q: Location, _k: usize, x: &Vector<4>) -> (Location, Vector<4>) {
        let (s, _) = self.slope(x[0]);
        let r = (1.0 + s * s).sqrt();
        let (nx, nz) = (-s / r, 1.0 / r);
        let vn = x[2] * nx + x[3] * nz;
        let k = (1.0 + self.restitution) * vn;
        (q, Vector::<4>::new(x[0], x[1], x[2] - k * nx, x[3] - k * nz))
    }
    fn reset_jacobian(&self, _t: f64, _q: Location, _k: usize, x: &Vector<4>) -> Matrix<4, 4> {
        let (s, ds) = self.slope(x[0]);
        let r = (1.0 + s * s).sqrt();
        let n = [-s / r, 1.0 / r];
        // dn/dx = dn/ds · ds/dx, dn/ds = (−1, −s)/r³.
        let dn = [-ds / (r * r * r), -s * ds / (r * r * r)];
        let v = [x[2], x[3]];
        let vn = v[0] * n[0] + v[1] * n[1];
        let vdn = v[0] * dn[0] + v[1] * dn[1];
        let e1 = 1.0 + self.restitution;
        let mut j = Matrix::<4, 4>::identity();
        for i in 0..2 {
            j[(2 + i, 0)] = -e1 * (vdn * n[i] + vn * dn[i]);
            for k in 0..2 {
                j[(2 + i, 2 + k)] = if i == k { 1.0 } else { 0.0 } - e1 * n[i] * n[k];
            }
        }
        j
    }
}

impl crate::build::FromPreset<4, 2> for BouncingBall {
    fn from_preset(p: &Preset) -> Result<Self, PresetError> {
        let a = p.param("amplitude");
        let k = p.param("wavenumber");
        if !(a.is_finite() && a >= 0.0 && k.is_finite() && k >= 0.0) {
            return Err(PresetError::BadValue {
                key: "params.amplitude".into(),
                reason: "floor amplitude and wavenumber must be finite and >= 0".into(),
            });
        }
        Ok(BouncingBall {
            gravity: positive(p, "g")?,
            restitution: restitution(p)?,
            amplitude: a,
            wavenumber: k,
        })
    }
}

impl RegistryModel<4, 2> for BouncingBall {}

/// mass-1d (Sec. V-A): dropped from 1 m at rest. The paper's J = ∫ xᵀQx dt has
/// no ½, so Q here is twice Diag[200, 0.01]. The horizon 0.6916 s is the t_f at
/// which ν(t_f) = 4.00 for the paper's needle (w = −5 at τ = 0.1 s); ν moves by
/// about 340 per second of horizon there (0.69 s gives 3.47).
pub(crate) fn mass_preset() -> Preset {
    Preset {
        name: "paper".into(),
        description: "Sec. V-A: variations and adjoint through an impact (Fig. 10-12)".into(),
        params: vec![("g".into(), 9.81), ("e".into(), 1.0)],
        sac: SacConfig {
            horizon: 0.6916,
            dt: 0.001,
            sample_time: 0.01,
            t_calc: 0.0,
            alpha: Alpha::Relative(-10.0),
            time_search: TimeSearch::Off,
            line_search: LineSearch {
                dt_init: 0.1,
                omega: 0.5,
                k_max: 6,
                dj_min: 0.0,
                dj_min_frac: 0.0,
                fallback: Fallback::LastIfNoWorse,
            },
            ..base_config()
        },
        q: vec![400.0, 0.02],
        p1: vec![0.0, 0.0],
        r: vec![1.0],
        barriers: vec![],
        penalty: None,
        reference: ReferenceSpec::Constant,
        goal: vec![0.0, 0.0],
        bounds_min: vec![-10.0],
        bounds_max: vec![10.0],
        terminal: None,
        x0: vec![1.0, 0.0],
        q0: 0,
        plant_dt: 0.001,
    }
}

fn ball_params(amplitude: f64, wavenumber: f64) -> Vec<(String, f64)> {
    vec![
        ("g".into(), 9.81),
        ("e".into(), 1.0),
        ("amplitude".into(), amplitude),
        ("wavenumber".into(), wavenumber),
    ]
}

/// ball-up (Sec. V-B): toward (1, 1) from (0, 0.5) at rest, flat floor; a_x ∈
/// [−10, 10], a_z ∈ [−10, 0]; Q = Diag[0, 10, 0, 0], P₁ = Diag[10, 0, 0, 0], R = I,
/// T = 0.5 s, γ = −10, 100 Hz, no time search (footnote 23). Chosen: Δt_init =
/// 0.1 s, ω = 0.5, k_max = 6, RK4 at 20 ms (exact between impacts: the flight
/// is a polynomial), impacts located on the step itself.
pub(crate) fn ball_up_preset() -> Preset {
    Preset {
        name: "paper-up".into(),
        description: "Sec. V-B: bounce toward (1, 1) by pushing into the floor (Fig. 13a)".into(),
        params: ball_params(0.0, 0.0),
        sac: SacConfig {
            horizon: 0.5,
            dt: 0.02,
            sample_time: 0.01,
            t_calc: 0.0,
            alpha: Alpha::Relative(-10.0),
            time_search: TimeSearch::Off,
            line_search: LineSearch {
                dt_init: 0.1,
                omega: 0.5,
                k_max: 6,
                dj_min: 0.0,
                dj_min_frac: 0.0,
                fallback: Fallback::LastIfNoWorse,
            },
            ..base_config()
        },
        q: vec![0.0, 10.0, 0.0, 0.0],
        p1: vec![10.0, 0.0, 0.0, 0.0],
        r: vec![1.0, 1.0],
        barriers: vec![],
        penalty: None,
        reference: ReferenceSpec::Constant,
        goal: vec![1.0, 1.0, 0.0, 0.0],
        bounds_min: vec![-10.0, -10.0],
        bounds_max: vec![10.0, 0.0],
        terminal: None,
        x0: vec![0.0, 0.5, 0.0, 0.0],
        q0: 0,
        plant_dt: 0.001,
    }
}

/// ball-down (Sec. V-B): as ball-up with Q = Diag[0, 0, 0, 10] and goal (1, 0, 0, 0).
pub(crate) fn ball_down_preset() -> Preset {
    let mut p = ball_up_preset();
    p.name = "paper-down".into();
    p.description = "Sec. V-B: remove the bounce's energy by pushing into the floor (Fig. 13b)".into();
    p.q = vec![0.0, 0.0, 0.0, 10.0];
    p.goal = vec![1.0, 0.0, 0.0, 0.0];
    p
}

/// The authors' own ball variant (from their published C++ code): floor z = 0.3 cos 8x, T = 0.75 s,
/// goal (0.8, 1).
pub(crate) fn ball_wavy_preset() -> Preset {
    let mut p = ball_up_preset();
    p.name = "wavy".into();
    p.description = "the authors' variant: floor 0.3 cos 8x, goal (0.8, 1), T = 0.75 s".into();
    p.params = ball_params(0.3, 8.0);
    p.sac.horizon = 0.75;
    p.goal = vec![0.8, 1.0, 0.0, 0.0];
    p.x0 = vec![0.0, 0.8, 0.0, 0.0];
    p
}
