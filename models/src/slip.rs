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

use sac_core::{
    Alpha, Fallback, LineSearch, Location, Matrix, Model, Penalty, Reference, SacConfig, TimeSearch, Vector,
};

use crate::build::{RegistryModel, positive};
use crate::preset::{PenaltySpec, Preset, PresetError, ReferenceSpec, base_config};

/// Stance (the paper's q₁): the toe is pinned, the spring pushes the body.
pub const STANCE: Location = 0;
/// Flight (the paper's q₂): ballistic body, the toe swings under control.
pub const FLIGHT: Location = 1;
/// Scuff (not in the paper; `params.scuff = 1`): the toe slides along the
/// terrain with the leg at rest length, where stance and flight would chatter.
pub const SCUFF: Location = 2;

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
            let a = self.sharpness * (x - i as f64 * self.run);
            // Beyond |a| = 37 the logistic is 0 or 1 to the last bit: skip the
            // exponential (at most one edge is ever in between).
            if a > 37.0 {
                z += self.rise;
            } else if a > -37.0 {
                let s = 1.0 / (1.0 + (-a).exp());
                z += self.rise * s;
                dz += self.rise * self.sharpness * s * (1.0 - s);
            }
        }
        (z, dz)
    }

    /// An upper bound on z_G(x) without an exponential: each step counts whole
    /// from 4/s before its edge (the logistic is 0.018 there) and as 0.02 of
    /// its rise within the last 37/s before that. For cheap early-outs.
    #[inline]
    pub fn height_bound(&self, x: f64) -> f64 {
        let mut z = 0.0;
        for i in 1..=self.steps {
            let a = self.sharpness * (x - i as f64 * self.run);
            if a > -4.0 {
                z += self.rise;
            } else if a > -37.0 {
                z += 0.02 * self.rise;
            }
        }
        z
    }

    /// The terrain's second derivative z_G''(x).
    #[inline]
    pub fn curvature(&self, x: f64) -> f64 {
        let mut c = 0.0;
        for i in 1..=self.steps {
            let a = self.sharpness * (x - i as f64 * self.run);
            if a.abs() >= 37.0 {
                continue;
            }
            let s = 1.0 / (1.0 + (-a).exp());
            c += self.rise * self.sharpness * self.sharpness * s * (1.0 - s) * (1.0 - 2.0 * s);
        }
        c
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
    /// Whether the scuff location resolves toe-against-terrain chatter; without
    /// it (the paper's two locations) that chatter ends in a Zeno outcome.
    pub scuff: bool,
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
        [
            (0, dd[0]),
            (2, dd[1]),
            (4, dd[2]),
            (6, -dd[0] - slope * dd[2]),
            (7, -dd[1]),
        ]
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
        } else if q == FLIGHT {
            g[5] = -self.gravity;
            g[6] = x[1];
            g[7] = x[3];
            h[(6, 0)] = 1.0;
            h[(7, 1)] = 1.0;
        } else {
            // Scuff: the unloaded leg exerts no force; the toe moves at θ times
            // the body's horizontal velocity, θ = N / D keeping l = l₀.
            g[5] = -self.gravity;
            let (theta, _, _) = self.scuff_rate(x);
            g[6] = theta * x[1];
            g[7] = theta * x[3];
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
        } else if q == FLIGHT {
            a[(6, 1)] = 1.0;
            a[(7, 3)] = 1.0;
        } else {
            // ∂θ = (∂N − θ ∂D) / D; the toe rows are ∂(θ v_h) = v_h ∂θ + θ ∂v_h.
            let (theta, dn, dd) = self.scuff_rate(x);
            let den = self.scuff_den(x);
            let dtheta = (dn - dd * theta) / den;
            for (row, vel) in [(6, 1), (7, 3)] {
                for j in 0..8 {
                    a[(row, j)] = x[vel] * dtheta[j];
                }
                a[(row, vel)] += theta;
            }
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
        if self.scuff { 3 } else { 2 }
    }

    fn guard_count(&self, q: Location) -> usize {
        if q == SCUFF { 2 } else { 1 }
    }

    #[inline]
    fn guard(&self, _t: f64, q: Location, k: usize, x: &Vector<8>) -> f64 {
        let leg = self.leg(x);
        match (q, k) {
            (STANCE, _) => self.rest_length - leg.l,
            (FLIGHT, _) => leg.l - self.rest_length,
            // Scuff ends when flight would lift the toe (D − N = d_z(s ẋ − ż) ≤ 0)
            // or stance would load the spring (N = d·v ≤ 0).
            (_, 0) => leg.d[2] * (leg.slope * x[1] - x[5]),
            _ => leg.d[0] * x[1] + leg.d[1] * x[3] + leg.d[2] * x[5],
        }
    }

    fn guard_gradient(&self, _t: f64, q: Location, k: usize, x: &Vector<8>) -> Vector<8> {
        let leg = self.leg(x);
        let mut g = Vector::<8>::zeros();
        match (q, k) {
            (STANCE | FLIGHT, _) => {
                let sign = if q == STANCE { -1.0 } else { 1.0 };
                for (col, v) in Self::chain(leg.d.map(|v| sign * v / leg.l), leg.slope) {
                    g[col] += v;
                }
            }
            (_, 0) => {
                let (s, c) = (leg.slope, self.terrain.curvature(x[6]));
                let w = s * x[1] - x[5];
                g[4] = w;
                g[6] = -s * w + leg.d[2] * c * x[1];
                g[1] = leg.d[2] * s;
                g[5] = -leg.d[2];
            }
            _ => g = self.scuff_rate(x).1,
        }
        g
    }

    fn reset(&self, _t: f64, q: Location, k: usize, x: &Vector<8>) -> (Location, Vector<8>) {
        let next = match q {
            // Liftoff: flight, unless flight would drive the toe straight back
            // into the terrain (ż < s ẋ).
            STANCE => {
                if self.scuff && self.flight_pushes_in(x) {
                    SCUFF
                } else {
                    FLIGHT
                }
            }
            // Touchdown: stance, unless the body is already leaving the toe
            // (N > 0) while flight pushes it in: the toe would chatter.
            FLIGHT => {
                if self.scuff && self.guard(0.0, SCUFF, 1, x) > 0.0 && self.flight_pushes_in(x) {
                    SCUFF
                } else {
                    STANCE
                }
            }
            _ => {
                if k == 0 {
                    FLIGHT
                } else {
                    STANCE
                }
            }
        };
        (next, *x)
    }
}

impl Slip {
    /// Whether, with the leg at rest length, the flight flow (toe carried with
    /// the body) would shorten the leg: d_z (s ẋ − ż) > 0.
    fn flight_pushes_in(&self, x: &Vector<8>) -> bool {
        let leg = self.leg(x);
        leg.d[2] * (leg.slope * x[1] - x[5]) > 0.0
    }

    /// D = (d_x + d_z s) ẋ + d_y ẏ, the rate at which carrying the toe with the
    /// body would shorten the leg (times l).
    fn scuff_den(&self, x: &Vector<8>) -> f64 {
        let leg = self.leg(x);
        (leg.d[0] + leg.d[2] * leg.slope) * x[1] + leg.d[1] * x[3]
    }

    /// θ = N / D with N = d·v, and the gradients of N and D.
    fn scuff_rate(&self, x: &Vector<8>) -> (f64, Vector<8>, Vector<8>) {
        let leg = self.leg(x);
        let (d, s, c) = (leg.d, leg.slope, self.terrain.curvature(x[6]));
        let (vx, vy, vz) = (x[1], x[3], x[5]);
        let n = d[0] * vx + d[1] * vy + d[2] * vz;
        let den = (d[0] + d[2] * s) * vx + d[1] * vy;
        let mut dn = Vector::<8>::zeros();
        dn[0] = vx;
        dn[2] = vy;
        dn[4] = vz;
        dn[6] = -vx - s * vz;
        dn[7] = -vy;
        dn[1] = d[0];
        dn[3] = d[1];
        dn[5] = d[2];
        let mut dd = Vector::<8>::zeros();
        dd[0] = vx;
        dd[2] = vy;
        dd[4] = s * vx;
        dd[6] = (-1.0 - s * s + d[2] * c) * vx;
        dd[7] = -vy;
        dd[1] = d[0] + d[2] * s;
        dd[3] = d[1];
        // D > N > 0 inside scuff; guard against a vanishing D elsewhere.
        let theta = if den.abs() > 1e-12 { n / den } else { 0.0 };
        (theta, dn, dd)
    }
}

impl crate::build::FromPreset<8, 3> for Slip {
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
            return Err(PresetError::BadValue {
                key: "params.rise".into(),
                reason: "must be finite".into(),
            });
        }
        let scuff = p.param("scuff");
        if scuff != 0.0 && scuff != 1.0 {
            return Err(PresetError::BadValue {
                key: "params.scuff".into(),
                reason: format!("must be 0 (the paper's two locations) or 1, got {scuff}"),
            });
        }
        Ok(Slip {
            scuff: scuff == 1.0,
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
}

impl RegistryModel<8, 3> for Slip {
    fn penalty(&self, name: &str, params: &[f64]) -> Result<Penalty<8>, PresetError> {
        if name != "terrain-clearance" {
            return Err(PresetError::BadValue {
                key: "cost.penalty".into(),
                reason: format!("the slip's penalty is \"terrain-clearance\", got {name:?}"),
            });
        }
        let &[depth, weight] = params else {
            return Err(PresetError::Dimension {
                key: "cost.penalty_params".into(),
                expected: "2 (clearance depth [m], weight)".into(),
                got: params.len(),
            });
        };
        if !(depth > 0.0 && weight >= 0.0 && depth.is_finite() && weight.is_finite()) {
            return Err(PresetError::BadValue {
                key: "cost.penalty_params".into(),
                reason: format!("need depth > 0 and weight >= 0, got {depth} and {weight}"),
            });
        }
        let terrain = self.terrain;
        Ok(Penalty(Arc::new(move |x: &Vector<8>| {
            clearance_penalty(&terrain, depth, weight, x)
        })))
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
            return Err(PresetError::BadValue {
                key: "reference.params".into(),
                reason: "must be finite".into(),
            });
        }
        let terrain = self.terrain;
        let goal = move |x: &Vector<8>| {
            let (zg, slope) = terrain.height(x[6]);
            let mut d = Matrix::<8, 8>::zeros();
            d[(4, 6)] = slope;
            (
                Vector::<8>::from_column_slice(&[0.0, vx, 0.0, vy, zg + height, 0.0, 0.0, 0.0]),
                d,
            )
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

/// p = w · max(0, d − (z − z_G(x)))³: the body's clearance over the terrain
/// under it, priced once it is below d. The model has no body–terrain contact,
/// so without it a prediction that drops the body past a tread costs only its
/// height error, and pulling the toe back to skip a touchdown on an edge looks
/// cheap (what tripped the faster gaits). Cubic, so l₁ stays C².
fn clearance_penalty(terrain: &Stairs, depth: f64, weight: f64, x: &Vector<8>) -> (f64, Vector<8>) {
    let mut g = Vector::<8>::zeros();
    // Most of the time the body is well clear: skip the exponentials.
    if x[4] - terrain.height_bound(x[0]) >= depth {
        return (0.0, g);
    }
    let (zg, slope) = terrain.height(x[0]);
    let s = depth - (x[4] - zg);
    if s <= 0.0 {
        return (0.0, g);
    }
    let d = 3.0 * weight * s * s;
    g[4] = -d;
    g[0] = d * slope;
    (weight * s * s * s, g)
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
        ("scuff".into(), 1.0),
    ]
}

/// slip (Sec. V-C) as the paper states it: up four logistic steps at 0.7 m/s
/// in x and y, 1.4 m over the ground under the toe (held over each horizon, as
/// the authors' code does); Q = Diag[0, 70, 0, 70, 50, 0, 0, 0], R = I, P₁ = 0,
/// T = 0.6 s, γ = −10, 100 Hz, the time search on. Chosen: t_calc = t_s,
/// Δt_init = 0.2 s, four halvings, the 1% rule (the authors' code); RK4 at
/// 20 ms (stance oscillates at 10 rad/s; 10 ms gives the same runs at twice
/// the cost).
pub(crate) fn paper_preset() -> Preset {
    Preset {
        name: "paper-stairs".into(),
        description: "Sec. V-C as printed: 1.4 m over the terrain, T = 0.6 s, time search on (falls here)".into(),
        params: slip_params(4.0),
        sac: SacConfig {
            horizon: 0.6,
            dt: 0.02,
            sample_time: 0.01,
            t_calc: 0.01,
            alpha: Alpha::Relative(-10.0),
            time_search: TimeSearch::On {
                beta: 1.6,
                refine: true,
            },
            line_search: LineSearch {
                dt_init: 0.2,
                omega: 0.5,
                k_max: 4,
                dj_min: 0.0,
                dj_min_frac: -0.01,
                fallback: Fallback::LastIfNoWorse,
            },
            ..base_config()
        },
        q: vec![0.0, 70.0, 0.0, 70.0, 50.0, 0.0, 0.0, 0.0],
        p1: vec![0.0; 8],
        r: vec![1.0, 1.0, 1.0],
        barriers: vec![],
        penalty: None,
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

/// The default: the paper's horizon, γ and rate with the authors' height of
/// 1.75 m over the terrain under the toe (1.4 m hops too low to clear a 0.5 m
/// step here) and the time search off (the authors' t^1.6 term uses the
/// absolute time, which turns the search off after about a second; on, it
/// tracks speed better but trips on the step edges far more often). Two
/// departures from the printed cost, both measured: the velocity weights are
/// 250 rather than 70 (at 1.75 m the height error dominates the paper's Q and
/// the gait settles at 0.55 m/s in flight for a 0.7 goal; 250 gives 0.65) and
/// a terrain-clearance penalty 10⁴·max(0, 0.5 − (z − z_G))³ (without it the
/// faster gait falls in 8 of 25 random trials: see [`clearance_penalty`]).
/// And a shorter line search, Δt_init = 50 ms with two halvings (50, 25,
/// 12.5 ms) instead of the authors' 200 ms and four: the same shortest trial,
/// at most one sample (10 ms) of an action is applied anyway, and 62% of the
/// authors' searches tried all five durations and found nothing. Measured:
/// the same climb (0.585/0.590 vs 0.585/0.589 m/s, 25/25 random trials, all
/// six perturbed starts pass) for 0.8 of the compute.
pub(crate) fn stairs_preset() -> Preset {
    let mut p = paper_preset();
    p.name = "stairs".into();
    p.description =
        "Sec. V-C with the authors' 1.75 m height, no time search, velocity weight 250, a terrain-clearance penalty, a three-trial line search"
            .into();
    p.sac.time_search = TimeSearch::Off;
    p.sac.line_search.dt_init = 0.05;
    p.sac.line_search.k_max = 2;
    p.q = vec![0.0, 250.0, 0.0, 250.0, 50.0, 0.0, 0.0, 0.0];
    p.penalty = Some(PenaltySpec {
        name: "terrain-clearance".into(),
        params: vec![0.5, 1e4],
    });
    p.reference = ReferenceSpec::Path("held-height".into(), vec![0.7, 0.7, 1.75]);
    p.goal[4] = 1.75;
    p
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
        <Self as crate::build::FromPreset<8, 3>>::from_preset(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stairs() -> Slip {
        Slip::of_preset(&stairs_preset()).unwrap()
    }

    #[test]
    fn the_clearance_penalty_has_its_gradient_and_is_zero_above_the_depth() {
        let slip = stairs();
        let p = slip.penalty("terrain-clearance", &[0.5, 1e4]).unwrap();
        // On a riser (x = 0.7 is the first edge) and on a tread, under the depth.
        for (bx, bz) in [(0.69, 0.6), (0.72, 0.7), (1.0, 0.8), (-0.3, 0.1)] {
            let x = Vector::<8>::from_column_slice(&[bx, 0.5, 0.2, 0.5, bz, -1.0, bx - 0.1, 0.1]);
            let (v, g) = (p.0)(&x);
            assert!(
                v > 0.0,
                "clearance {} under 0.5 is priced",
                bz - slip.terrain.height(bx).0
            );
            for i in 0..8 {
                let h = 1e-6;
                let (mut a, mut b) = (x, x);
                a[i] += h;
                b[i] -= h;
                let fd = ((p.0)(&a).0 - (p.0)(&b).0) / (2.0 * h);
                assert!(
                    (fd - g[i]).abs() <= 1e-5 * (1.0 + fd.abs()),
                    "d/dx{i}: {fd} vs {}",
                    g[i]
                );
            }
        }
        let high = Vector::<8>::from_column_slice(&[1.0, 0.5, 0.0, 0.5, 1.01, 0.0, 1.0, 0.0]);
        assert_eq!((p.0)(&high), (0.0, Vector::<8>::zeros()));
        // The early-out's bound is one.
        for k in 0..4000 {
            let x = -0.5 + k as f64 * 0.001;
            assert!(slip.terrain.height_bound(x) >= slip.terrain.height(x).0, "x = {x}");
        }
    }

    #[test]
    fn bad_penalties_are_refused_with_the_field() {
        let slip = stairs();
        let key = |r: Result<Penalty<8>, PresetError>| match r.expect_err("must be refused") {
            PresetError::BadValue { key, .. } | PresetError::Dimension { key, .. } => key,
            other => panic!("{other:?}"),
        };
        assert_eq!(key(slip.penalty("clearance", &[0.5, 1.0])), "cost.penalty");
        assert_eq!(key(slip.penalty("terrain-clearance", &[0.5])), "cost.penalty_params");
        assert_eq!(
            key(slip.penalty("terrain-clearance", &[0.0, 1.0])),
            "cost.penalty_params"
        );
        assert_eq!(
            key(slip.penalty("terrain-clearance", &[0.5, -1.0])),
            "cost.penalty_params"
        );
        assert_eq!(
            key(slip.penalty("terrain-clearance", &[f64::NAN, 1.0])),
            "cost.penalty_params"
        );
    }
}
