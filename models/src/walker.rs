//! Geyer's compliant bipedal walker (Sec. V-C's "more recent results"; Geyer,
//! Seyfarth & Blickhan 2006, the model of the authors' code): a point mass m on
//! two massless spring legs of stiffness k and rest length L₀, walking on flat
//! ground z = 0 in the sagittal plane.
//!
//! State x = (x, ẋ, z, ż, t_l, t_r, α): the body's position and velocity, the
//! ground positions of the left and right toes, and α, the swing leg's angle of
//! attack, measured from the ground ahead (α < π/2 points the leg forward; its
//! toe would be at (x + L₀ cos α, z − L₀ sin α)). Controls u = (α̇, a_x): the
//! swing leg's angular rate and a horizontal acceleration added to the body.
//!
//! Three locations: 0 = left single support (left toe on the ground at t_l, the
//! right leg swinging at α), 1 = double support, 2 = right single support. A
//! stance leg with its toe at t has length L = √((x − t)² + z²) and pushes the
//! body along itself with k(L₀ − L), i.e. adds (x − t)C/m to ẍ and zC/m to z̈
//! with C = k(L₀/L − 1). Toes on the ground stay put (ṫ = 0); the swing toe's
//! stored position is unused in flight and also has ṫ = 0 (the touchdown
//! overwrites it). α̇ = u₀ in single support; in double support α is unused and
//! frozen (α̇ = 0, u₀ has no effect), while a_x acts in every location.
//!
//! Guards and resets (each fires when its value goes from positive to ≤ 0):
//! - single support, touchdown of the swing leg: Φ = z − L₀ sin α, its toe's
//!   height. → double support, with the swing toe placed at x + L₀ cos α
//!   (D_xΩ: the identity except the swing toe's row, 1 under x, −L₀ sin α under
//!   α and 0 on its own diagonal).
//! - double support, liftoff of either leg: Φ = L₀ − L, positive while the leg
//!   is compressed; guard 0 lifts the left leg (→ right single support), guard
//!   1 the right leg (→ left single support). Normally the trailing leg lifts;
//!   a leading leg that reaches L₀ first lifts the same way. Only α is reset
//!   (below); D_xΩ is the identity except α's row, which holds α's gradient
//!   in x, z and the lifted toe (all zero for a fixed swing angle).
//!
//! At liftoff α is reset to the lifted leg's angle with the ground,
//! atan2(z, |x − t|) (the authors' rule: for the trailing leg this is its angle
//! measured from behind, so the swing leg mirrors it forward). Its literal
//! angle from the ground ahead, π minus that, would point the swing toe behind
//! the body and under the ground as the leg passes the vertical. With the
//! mirrored angle a symmetric gait touches down at the angle it lifted off at,
//! and in practice that keeps the vertical motion steady. The other option,
//! Geyer's fixed angle of attack, is kept as `swing_angle` > 0 (see
//! [`Walker::swing_angle`]); under SAC it steps cleanly but the vertical
//! bounce grows slowly, because the cost only weighs ẋ. With it, a liftoff
//! below z = L₀ sin α while descending puts the swing toe under the ground,
//! and the rollout's just-after-a-reset rule fires the touchdown at once with
//! the new leg already compressed.
//! Right after a mirrored liftoff the swing toe is at the ground height it left
//! (Φ = z(1 − L₀/L) ≥ 0, zero to the root finder's tolerance), so if the body
//! is descending at that instant the new swing leg lands at once, about
//! 2(x − t) ahead: a single support of (near) zero length. The massless legs
//! allow it; it happens in transients, not in the steady gait.
//!
//! Single support has no liftoff guard: a flight phase is out of scope, so a
//! stance spring stretched past L₀ would pull the body down (at walking speeds
//! it is always compressed). The springs are conservative and the (mirrored)
//! resets move only the swing toe and α, with the new or lifted leg at rest
//! length, so with zero control the energy m(ẋ² + ż²)/2 + m g z + Σ k(L₀ − L)²/2 is constant
//! across events ([`Walker::energy`]).

use sac_core::{Alpha, Fallback, LineSearch, Location, Matrix, Model, SacConfig, TimeSearch, Vector};

use crate::build::{RegistryModel, positive};
use crate::preset::{Preset, PresetError, ReferenceSpec, base_config};

/// Left single support: the left toe on the ground, the right leg swinging.
pub const LEFT_STANCE: Location = 0;
/// Double support: both toes on the ground.
pub const DOUBLE_STANCE: Location = 1;
/// Right single support: the right toe on the ground, the left leg swinging.
pub const RIGHT_STANCE: Location = 2;

/// State indices of the toes and the swing angle.
const TL: usize = 4;
const TR: usize = 5;
const ALPHA: usize = 6;

/// The double-spring walker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Walker {
    /// Body mass m [kg].
    pub mass: f64,
    /// Leg stiffness k [N/m].
    pub stiffness: f64,
    /// Leg rest length L₀ [m].
    pub rest_length: f64,
    /// Gravity [m/s²].
    pub gravity: f64,
    /// The swing leg's angle of attack right after a liftoff [rad]. 0 (the
    /// authors' rule) takes the lifted leg's angle with the ground, so a
    /// symmetric gait touches down at the angle it lifted off at; a value in
    /// (0, π/2) is Geyer's fixed angle of attack instead.
    pub swing_angle: f64,
}

/// One stance leg's acceleration of the body and its derivatives with respect to
/// x and z (those with respect to its toe are minus the x ones).
struct Leg {
    ax: f64,
    az: f64,
    dax_dx: f64,
    dax_dz: f64,
    daz_dz: f64,
}

impl Walker {
    #[inline(always)]
    fn leg(&self, x: &Vector<7>, toe: f64) -> Leg {
        let (dx, z) = (x[0] - toe, x[2]);
        let inv_l = 1.0 / (dx * dx + z * z).sqrt();
        let km = self.stiffness / self.mass;
        let c = km * (self.rest_length * inv_l - 1.0);
        // dC/dx = −d·dx, dC/dz = −d·z.
        let d = km * self.rest_length * inv_l * inv_l * inv_l;
        Leg {
            ax: dx * c,
            az: z * c,
            dax_dx: c - d * dx * dx,
            dax_dz: -d * dx * z,
            daz_dz: c - d * z * z,
        }
    }

    /// The legs' and gravity's acceleration of the body, (ẍ, z̈) without control.
    #[inline]
    fn accelerations(&self, q: Location, x: &Vector<7>) -> (f64, f64) {
        let (mut ax, mut az) = (0.0, -self.gravity);
        for &i in Self::stance(q) {
            let leg = self.leg(x, x[i]);
            ax += leg.ax;
            az += leg.az;
        }
        (ax, az)
    }

    #[inline]
    fn drift(&self, q: Location, x: &Vector<7>) -> Vector<7> {
        let (ax, az) = self.accelerations(q, x);
        Vector::<7>::from_column_slice(&[x[1], ax, x[3], az, 0.0, 0.0, 0.0])
    }

    /// h: u₀ drives α in single support only, u₁ adds to ẍ everywhere.
    #[inline]
    fn input(q: Location) -> Matrix<7, 2> {
        let mut h = Matrix::<7, 2>::zeros();
        h[(1, 1)] = 1.0;
        if q != DOUBLE_STANCE {
            h[(ALPHA, 0)] = 1.0;
        }
        h
    }

    /// The toe indices of the legs on the ground at `q`.
    #[inline(always)]
    fn stance(q: Location) -> &'static [usize] {
        match q {
            LEFT_STANCE => &[TL],
            RIGHT_STANCE => &[TR],
            _ => &[TL, TR],
        }
    }

    /// Length of the leg whose toe is at state index `toe`.
    #[inline]
    pub fn leg_length(&self, x: &Vector<7>, toe: usize) -> f64 {
        let dx = x[0] - x[toe];
        (dx * dx + x[2] * x[2]).sqrt()
    }

    /// Total mechanical energy at (q, x) [J]: kinetic, gravitational and the
    /// stance springs'.
    pub fn energy(&self, q: Location, x: &Vector<7>) -> f64 {
        let springs: f64 = Self::stance(q)
            .iter()
            .map(|&i| 0.5 * self.stiffness * (self.rest_length - self.leg_length(x, i)).powi(2))
            .sum();
        0.5 * self.mass * (x[1] * x[1] + x[3] * x[3]) + self.mass * self.gravity * x[2] + springs
    }

    /// The swing angle after the leg with its toe at index `toe` lifts off, and
    /// its gradient with respect to (x, z, t).
    fn lifted_angle(&self, x: &Vector<7>, toe: usize) -> (f64, [f64; 3]) {
        if self.swing_angle > 0.0 {
            return (self.swing_angle, [0.0; 3]);
        }
        let (dx, z) = (x[0] - x[toe], x[2]);
        let s = if dx < 0.0 { -1.0 } else { 1.0 };
        let l2 = dx * dx + z * z;
        (z.atan2(s * dx), [-s * z / l2, s * dx / l2, s * z / l2])
    }
}

impl Model<7, 2> for Walker {
    const HYBRID: bool = true;

    #[inline]
    fn affine(&self, _t: f64, q: Location, x: &Vector<7>) -> (Vector<7>, Matrix<7, 2>) {
        (self.drift(q, x), Self::input(q))
    }

    #[inline]
    fn jacobian(&self, _t: f64, q: Location, x: &Vector<7>, _u: &Vector<2>) -> Matrix<7, 7> {
        let mut a = Matrix::<7, 7>::zeros();
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        for &i in Self::stance(q) {
            let leg = self.leg(x, x[i]);
            a[(1, 0)] += leg.dax_dx;
            a[(1, 2)] += leg.dax_dz;
            a[(1, i)] -= leg.dax_dx;
            // ∂a_z/∂x = ∂a_x/∂z (the force derives from a potential).
            a[(3, 0)] += leg.dax_dz;
            a[(3, 2)] += leg.daz_dz;
            a[(3, i)] -= leg.dax_dz;
        }
        a
    }

    #[inline]
    fn affine_jacobian(
        &self,
        _t: f64,
        q: Location,
        x: &Vector<7>,
        _u: &Vector<2>,
    ) -> (Vector<7>, Matrix<7, 2>, Matrix<7, 7>) {
        let mut a = Matrix::<7, 7>::zeros();
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        let (mut ax, mut az) = (0.0, -self.gravity);
        for &i in Self::stance(q) {
            let leg = self.leg(x, x[i]);
            ax += leg.ax;
            az += leg.az;
            a[(1, 0)] += leg.dax_dx;
            a[(1, 2)] += leg.dax_dz;
            a[(1, i)] -= leg.dax_dx;
            a[(3, 0)] += leg.dax_dz;
            a[(3, 2)] += leg.daz_dz;
            a[(3, i)] -= leg.dax_dz;
        }
        let g = Vector::<7>::from_column_slice(&[x[1], ax, x[3], az, 0.0, 0.0, 0.0]);
        (g, Self::input(q), a)
    }

    #[inline]
    fn dynamics(&self, _t: f64, q: Location, x: &Vector<7>, u: &Vector<2>) -> Vector<7> {
        let (ax, az) = self.accelerations(q, x);
        let swing = if q == DOUBLE_STANCE { 0.0 } else { u[0] };
        Vector::<7>::from_column_slice(&[x[1], ax + u[1], x[3], az, 0.0, 0.0, swing])
    }

    fn state_names(&self) -> [&'static str; 7] {
        ["x", "x_dot", "z", "z_dot", "t_l", "t_r", "alpha"]
    }

    fn control_names(&self) -> [&'static str; 2] {
        ["alpha_dot", "a_x"]
    }

    fn angles(&self) -> [bool; 7] {
        [false, false, false, false, false, false, true]
    }

    fn locations(&self) -> usize {
        3
    }

    fn guard_count(&self, q: Location) -> usize {
        if q == DOUBLE_STANCE { 2 } else { 1 }
    }

    fn guard(&self, _t: f64, q: Location, k: usize, x: &Vector<7>) -> f64 {
        if q == DOUBLE_STANCE {
            self.rest_length - self.leg_length(x, TL + k)
        } else {
            x[2] - self.rest_length * x[ALPHA].sin()
        }
    }

    fn guard_gradient(&self, _t: f64, q: Location, k: usize, x: &Vector<7>) -> Vector<7> {
        let mut d = Vector::<7>::zeros();
        if q == DOUBLE_STANCE {
            let toe = TL + k;
            let l = self.leg_length(x, toe);
            let (cx, cz) = ((x[0] - x[toe]) / l, x[2] / l);
            d[0] = -cx;
            d[2] = -cz;
            d[toe] = cx;
        } else {
            d[2] = 1.0;
            d[ALPHA] = -self.rest_length * x[ALPHA].cos();
        }
        d
    }

    fn reset(&self, _t: f64, q: Location, k: usize, x: &Vector<7>) -> (Location, Vector<7>) {
        let mut y = *x;
        match q {
            DOUBLE_STANCE => {
                y[ALPHA] = self.lifted_angle(x, TL + k).0;
                (if k == 0 { RIGHT_STANCE } else { LEFT_STANCE }, y)
            }
            _ => {
                let swing = if q == LEFT_STANCE { TR } else { TL };
                y[swing] = x[0] + self.rest_length * x[ALPHA].cos();
                (DOUBLE_STANCE, y)
            }
        }
    }

    fn reset_jacobian(&self, _t: f64, q: Location, k: usize, x: &Vector<7>) -> Matrix<7, 7> {
        let mut j = Matrix::<7, 7>::identity();
        match q {
            DOUBLE_STANCE => {
                let toe = TL + k;
                let (_, d) = self.lifted_angle(x, toe);
                j[(ALPHA, ALPHA)] = 0.0;
                j[(ALPHA, 0)] = d[0];
                j[(ALPHA, 2)] = d[1];
                j[(ALPHA, toe)] = d[2];
            }
            _ => {
                let swing = if q == LEFT_STANCE { TR } else { TL };
                j[(swing, swing)] = 0.0;
                j[(swing, 0)] = 1.0;
                j[(swing, ALPHA)] = -self.rest_length * x[ALPHA].sin();
            }
        }
        j
    }
}

impl crate::build::FromPreset<7, 2> for Walker {
    fn from_preset(p: &Preset) -> Result<Self, PresetError> {
        let swing_angle = p.param("swing_angle");
        if !(0.0..std::f64::consts::FRAC_PI_2).contains(&swing_angle) {
            return Err(PresetError::BadValue {
                key: "params.swing_angle".into(),
                reason: format!("must be 0 (the lifted leg's angle) or an angle in (0, pi/2), got {swing_angle}"),
            });
        }
        Ok(Walker {
            mass: positive(p, "m")?,
            stiffness: positive(p, "k")?,
            rest_length: positive(p, "l0")?,
            gravity: positive(p, "g")?,
            swing_angle,
        })
    }
}

impl RegistryModel<7, 2> for Walker {}

/// walker (Sec. V-C, the authors' code): m = 80 kg, k = 14000 N/m, L₀ = 1 m;
/// from standing on the left leg at its static height 0.944 m with the right
/// leg at α = 69°, walk at ẋ = 1.1 m/s. Q weights only ẋ (100), P₁ = 0, R = I,
/// |u| ≤ 10, T = 1 s, γ = −10, Δt_init = 0.2 s, ω = 0.5, k_max = 4 with the 1%
/// rule (accept when J₁,new − J₁,init < −0.01 J₁,init), t_s = t_calc = 10 ms,
/// no time search, the authors' mirrored swing reset.
///
/// Chosen: RK4 at 20 ms (10 ms gives the same gait, 1.09 m/s, at 1.7 times
/// the cost; 5 ms at 3.5 times). These settings walk as they are; nothing was
/// tuned. At 10 ms: 10 s at 1.09 m/s mean (the first 0.5 s accelerate from
/// rest), lowest body height 0.917 m, 48 events; after a start-up transient the gait settles at about 70.4° and
/// holds 1.10 m/s for 30 s. Tried, 10 s each, all walking: T = 0.5 to 0.8 s
/// is 1.5 to 3 times faster but steps irregularly (up to 18 single supports
/// under 0.1 s); T = 1.2 s is no better and slower; dt = 20 ms (the choice)
/// halves the compute with two more short single supports; k_max 2 or 3, Δt_init 0.1 or
/// 0.4 s, or no 1% rule change the speed by < 0.03 m/s; a fixed swing angle of
/// 69° or 70° steps cleanly but its vertical bounce grows (|ż| up to 1.1 m/s
/// after 30 s). α̇ alone cannot start from rest; a_x alone also walks.
pub(crate) fn paper_preset() -> Preset {
    Preset {
        name: "paper".into(),
        description: "Sec. V-C: Geyer's double-spring walker at 1.1 m/s (the authors' code)".into(),
        params: vec![
            ("m".into(), 80.0),
            ("k".into(), 14000.0),
            ("l0".into(), 1.0),
            ("g".into(), 9.81),
            ("swing_angle".into(), 0.0),
        ],
        sac: SacConfig {
            horizon: 1.0,
            dt: 0.02,
            sample_time: 0.01,
            t_calc: 0.01,
            alpha: Alpha::Relative(-10.0),
            time_search: TimeSearch::Off,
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
        q: vec![0.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        p1: vec![0.0; 7],
        r: vec![1.0, 1.0],
        barriers: vec![],
        penalty: None,
        reference: ReferenceSpec::Constant,
        goal: vec![0.0, 1.1, 0.0, 0.0, 0.0, 0.0, 0.0],
        bounds_min: vec![-10.0, -10.0],
        bounds_max: vec![10.0, 10.0],
        terminal: None,
        x0: vec![0.0, 0.0, 0.944, 0.0, 0.0, 0.0, 69f64.to_radians()],
        q0: LEFT_STANCE,
        plant_dt: 0.001,
    }
}

/// The default: [`paper_preset`] with a shorter line search, Δt_init = 50 ms
/// and two halvings (50, 25, 12.5 ms) instead of 200 ms and four. The same
/// shortest trial, so the same actions can be found; only one sample (10 ms)
/// of an action is applied anyway, and 78% of the authors' searches tried all
/// five durations and found nothing. Measured here: the same gait (1.090 vs
/// 1.079 m/s, 49 vs 50 events, lowest body 0.892 vs 0.903 m) for 0.8 of the
/// compute; at 10 ms prediction steps, 0.5 ms plant steps and T = 0.9 or
/// 1.1 s both walk alike.
pub(crate) fn walk_preset() -> Preset {
    let mut p = paper_preset();
    p.name = "walk".into();
    p.description = "the authors' walker with a three-trial line search (50, 25, 12.5 ms)".into();
    p.sac.line_search.dt_init = 0.05;
    p.sac.line_search.k_max = 2;
    p
}
