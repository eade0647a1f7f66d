//! The 3D spring-loaded inverted pendulum (Sec. V-C, eq. 44–47) over a terrain
//! z_G(x): logistic stairs (the paper's staircase) or a flat floor.
//!
//! State x = (x_m, ẋ_m, y_m, ẏ_m, z_m, ż_m, x_t, y_t): the body and the toe's
//! ground point; the location q is kept beside the state (0 = stance, 1 = flight,
//! the paper's q₁ and q₂). Controls u = (u_tx, u_ty, u_s): toe velocities
//! relative to the body (they act in flight only) and leg thrust (stance only).
//!
//! In both locations l = ‖(x_m − x_t, y_m − y_t, z_m − z_G(x_t))‖ is the distance
//! from the body to the toe's ground point. Eq. 47's guard φ = (z_m − z_G)(1 − l₀/l)
//! is the toe's height when the leg, held at its rest length l₀, points at that
//! ground point. The guards here are φ divided by the positive factor
//! (z_m − z_G)/l: l − l₀ in flight (touchdown when it reaches 0) and l₀ − l in
//! stance (liftoff). They have the same zero set and, there, gradients along the
//! same direction, so the same jump Π (eq. 34); but they stay one-signed where
//! the product would not: eq. 47 keeps its sign when both factors change sign in
//! one step, which hides a toe driven into a riser from the event search.
//! Resets only change the location.

use std::sync::Arc;

use sac_core::{Alpha, LineSearch, Location, Matrix, Model, Reference, SacConfig, TimeSearch, Vector};

use crate::build::{RegistryModel, positive};
use crate::preset::{Preset, PresetError, ReferenceSpec, base_config};

/// Stance (the paper's q₁): the toe is pinned, the spring pushes the body.
pub const STANCE: Location = 0;
/// Flight (the paper's q₂): ballistic body, the toe swings under control.
pub const FLIGHT: Location = 1;

/// A staircase of logistic steps: z_G(x) = Σᵢ₌₁..ₙ rise / (1 + e^{−s (x − i·run)}).
/// `steps = 0` is a flat floor at z = 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stairs {
    /// Number of steps n.
    pub steps: u32,
    /// Height of each step [m].
    pub rise: f64,
    /// Depth of each step [m].
    pub run: f64,
    /// Logistic sharpness s [1/m] (75 in the paper).
    pub sharpness: f64,
}

impl Stairs {
    /// The terrain height z_G(x) and its slope.
    #[inline]
    pub fn height(&self, x: f64) -> (f64, f64) {
        let (mut z, mut dz) = (0.0, 0.0);
        for i in 1..=self.steps {
            let e = (-self.sharpness * (x - i as f64 * self.run)).exp();
            if e.is_infinite() {
                continue; // far below this step's edge: σ = 0, σ' = 0
            }
            let s = 1.0 / (1.0 + e);
            z += self.rise * s;
            dz += self.rise * self.sharpness * s * (1.0 - s);
        }
        (z, dz)
    }
}

/// The SLIP of eq. 44–47.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slip {
    /// Body mass m [kg].
    pub mass: f64,
    /// Leg spring constant k [N/m].
    pub stiffness: f64,
    /// Leg rest length l₀ [m].
    pub rest_length: f64,
    /// Gravity [m/s²].
    pub gravity: f64,
    /// The terrain.
    pub terrain: Stairs,
}

/// The leg geometry shared by the dynamics, the Jacobian and the guard.
struct Leg {
    /// Body minus toe ground point.
    d: [f64; 3],
    /// ‖d‖.
    l: f64,
    /// Terrain slope at the toe.
    slope: f64,
}

impl Slip {
    #[inline]
    fn leg(&self, x: &Vector<8>) -> Leg {
        let (zg, slope) = self.terrain.height(x[6]);
        let d = [x[0] - x[6], x[2] - x[7], x[4] - zg];
        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        Leg { d, l, slope }
    }

    /// Maps a derivative with respect to the leg vector d (three entries) onto
    /// the state: d = (x_m − x_t, y_m − y_t, z_m − z_G(x_t)).
    #[inline]
    fn chain(dd: [f64; 3], slope: f64) -> [(usize, f64); 5] {
        [(0, dd[0]), (2, dd[1]), (4, dd[2]), (6, -dd[0] - slope * dd[2]), (7, -dd[1])]
    }

    /// The 3D toe in flight: at (x_t, y_t), the leg at its rest length below the
    /// body (horizontal if the toe is farther than l₀ from the body).
    pub fn toe(&self, x: &Vector<8>) -> [f64; 3] {
        let r2 = (x[0] - x[6]).powi(2) + (x[2] - x[7]).powi(2);
        let drop = (self.rest_length * self.rest_length - r2).max(0.0).sqrt();
        [x[6], x[7], x[4] - drop]
    }
}

impl Model<8, 3> for Slip {
    const HYBRID: bool = true;

    #[inline]
    fn affine(&self, _t: f64, q: Location, x: &Vector<8>) -> (Vector<8>, Matrix<8, 3>) {
        let mut g = Vector::<8>::zeros();
        let mut h = Matrix::<8, 3>::zeros();
        g[0] = x[1];
        g[2] = x[3];
        g[4] = x[5];
        if q == STANCE {
            let leg = self.leg(x);
            let ml = self.mass * leg.l;
            let f0 = self.stiffness * (self.rest_length - leg.l);
            for i in 0..3 {
                g[1 + 2 * i] = f0 * leg.d[i] / ml;
                h[(1 + 2 * i, 2)] = leg.d[i] / ml;
            }
            g[5] -= self.gravity;
        } else {
            g[5] = -self.gravity;
            g[6] = x[1];
            g[7] = x[3];
            h[(6, 0)] = 1.0;
            h[(7, 1)] = 1.0;
        }
        (g, h)
    }

    #[inline]
    fn jacobian(&self, _t: f64, q: Location, x: &Vector<8>, u: &Vector<3>) -> Matrix<8, 8> {
        let mut a = Matrix::<8, 8>::zeros();
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        a[(4, 5)] = 1.0;
        if q == STANCE {
            // acc_i = F n_i / m with F = k(l₀ − l) + u_s and n = d / l:
            // ∂acc_i/∂d_j = (−k n_i n_j + F (δ_ij − n_i n_j) / l) / m.
            let leg = self.leg(x);
            let f = self.stiffness * (self.rest_length - leg.l) + u[2];
            let n = leg.d.map(|v| v / leg.l);
            for i in 0..3 {
                let dd = [0, 1, 2].map(|j| {
                    let delta = if i == j { 1.0 } else { 0.0 };
                    (-self.stiffness * n[i] * n[j] + f * (delta - n[i] * n[j]) / leg.l) / self.mass
                });
                for (col, v) in Self::chain(dd, leg.slope) {
                    a[(1 + 2 * i, col)] += v;
                }
            }
        } else {
            a[(6, 1)] = 1.0;
            a[(7, 3)] = 1.0;
        }
        a
    }

    fn state_names(&self) -> [&'static str; 8] {
        ["x", "x_dot", "y", "y_dot", "z", "z_dot", "x_toe", "y_toe"]
    }

    fn control_names(&self) -> [&'static str; 3] {
        ["u_tx", "u_ty", "u_s"]
    }

    fn locations(&self) -> usize {
        2
    }

    fn guard_count(&self, _q: Location) -> usize {
        1
    }

    #[inline]
    fn guard(&self, _t: f64, q: Location, _k: usize, x: &Vector<8>) -> f64 {
        let leg = self.leg(x);
        if q == STANCE { self.rest_length - leg.l } else { leg.l - self.rest_length }
    }

    fn guard_gradient(&self, _t: f64, q: Location, _k: usize, x: &Vector<8>) -> Vector<8> {
        let leg = self.leg(x);
        let sign = if q == STANCE { -1.0 } else { 1.0 };
        let mut g = Vector::<8>::zeros();
        for (col, v) in Self::chain(leg.d.map(|v| sign * v / leg.l), leg.slope) {
            g[col] += v;
        }
        g
    }

    fn reset(&self, _t: f64, q: Location, _k: usize, x: &Vector<8>) -> (Location, Vector<8>) {
        (if q == STANCE { FLIGHT } else { STANCE }, *x)
    }
}

impl RegistryModel<8, 3> for Slip {
    fn from_preset(p: &Preset) -> Result<Self, PresetError> {
        let steps = p.param("steps");
        if !(steps.is_finite() && steps >= 0.0 && steps.fract() == 0.0 && steps <= 64.0) {
            return Err(PresetError::BadValue {
                key: "params.steps".into(),
                reason: format!("must be a whole number from 0 (flat) to 64, got {steps}"),
            });
        }
        let rise = p.param("rise");
        if !rise.is_finite() {
            return Err(PresetError::BadValue { key: "params.rise".into(), reason: "must be finite".into() });
        }
        Ok(Slip {
            mass: positive(p, "m")?,
            stiffness: positive(p, "k")?,
            rest_length: positive(p, "l0")?,
            gravity: positive(p, "g")?,
            terrain: Stairs {
                steps: steps as u32,
                rise,
                run: positive(p, "run")?,
                sharpness: positive(p, "sharpness")?,
            },
        })
    }

    fn path(&self, name: &str, params: &[f64]) -> Result<Reference<8>, PresetError> {
        let &[vx, vy, height] = params else {
            return Err(PresetError::Dimension {
                key: "reference.params".into(),
                expected: "3 (x speed, y speed, height above the terrain)".into(),
                got: params.len(),
            });
        };
        if !(vx.is_finite() && vy.is_finite() && height.is_finite()) {
            return Err(PresetError::BadValue { key: "reference.params".into(), reason: "must be finite".into() });
        }
        let terrain = self.terrain;
        let goal = move |x: &Vector<8>| {
            let (zg, slope) = terrain.height(x[6]);
            let mut d = Matrix::<8, 8>::zeros();
            d[(4, 6)] = slope;
            (Vector::<8>::from_column_slice(&[0.0, vx, 0.0, vy, zg + height, 0.0, 0.0, 0.0]), d)
        };
        match name {
            // The authors' rule: the height over the ground under the toe at the
            // sampling instant, held over the horizon.
            "held-height" => Ok(Reference::Held {
                law: Arc::new(move |_t, x| goal(x)),
                value: Vector::<8>::zeros(),
            }),
            // The same goal re-evaluated along the prediction (with its gradient).
            "terrain-height" => Ok(Reference::OfState(Arc::new(move |_t, x| goal(x)))),
            other => Err(PresetError::BadValue {
                key: "reference".into(),
                reason: format!("slip paths are \"held-height\" and \"terrain-height\", got {other:?}"),
            }),
        }
    }
}

fn slip_params(steps: f64) -> Vec<(String, f64)> {
    vec![
        ("m".into(), 1.0),
        ("k".into(), 100.0),
        ("l0".into(), 1.0),
        ("g".into(), 9.81),
        ("steps".into(), steps),
        ("rise".into(), 0.5),
        ("run".into(), 0.7),
        ("sharpness".into(), 75.0),
    ]
}

/// slip (Sec. V-C): up the paper's four logistic steps at 0.7 m/s in x and y,
/// 1.4 m over the ground; Q = Diag[0, 70, 0, 70, 50, 0, 0, 0], R = I, P₁ = 0,
/// T = 0.6 s, γ = −10, 100 Hz. Chosen as the authors' code does: the height
/// target is the terrain under the toe at each sample, held over the horizon;
/// t_calc = t_s; Δt_init = 0.2 s, four halvings, the 1% rule.
pub(crate) fn stairs_preset() -> Preset {
    Preset {
        name: "paper-stairs".into(),
        description: "Sec. V-C: hop up four logistic steps at 0.7 m/s in x and y (Fig. 15)".into(),
        params: slip_params(4.0),
        sac: SacConfig {
            horizon: 0.6,
            dt: 0.01,
            sample_time: 0.01,
            t_calc: 0.01,
            alpha: Alpha::Relative(-10.0),
            time_search: TimeSearch::On { beta: 1.6, refine: true },
            line_search: LineSearch { dt_init: 0.2, omega: 0.5, k_max: 4, dj_min: 0.0, dj_min_frac: -0.01 },
            ..base_config()
        },
        q: vec![0.0, 70.0, 0.0, 70.0, 50.0, 0.0, 0.0, 0.0],
        p1: vec![0.0; 8],
        r: vec![1.0, 1.0, 1.0],
        barriers: vec![],
        reference: ReferenceSpec::Path("held-height".into(), vec![0.7, 0.7, 1.4]),
        goal: vec![0.0, 0.7, 0.0, 0.7, 1.4, 0.0, 0.0, 0.0],
        bounds_min: vec![-5.0, -5.0, -30.0],
        bounds_max: vec![5.0, 5.0, 30.0],
        terminal: None,
        x0: vec![0.0, 0.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0],
        q0: FLIGHT,
        plant_dt: 0.001,
    }
}

/// The same controller over a flat floor.
pub(crate) fn flat_preset() -> Preset {
    let mut p = stairs_preset();
    p.name = "flat".into();
    p.description = "Sec. V-C's controller hopping over a flat floor".into();
    p.params = slip_params(0.0);
    p
}

impl Slip {
    /// The SLIP a preset describes (its `params.*`, each checked).
    pub fn of_preset(p: &Preset) -> Result<Self, PresetError> {
        Self::from_preset(p)
    }
}
