//! The paper's cases (its section III): what to run and what each must show.
//!
//! The parameters live in the registry presets (so a user of the server gets the
//! same result); a case adds the duration, the metric it reports, and the
//! criterion it is judged by.

use std::borrow::Cow;
use std::f64::consts::PI;
use std::fmt;

use sac_core::{StepStatus, wrap_angle};
use sac_models::{Metric, Value};
use serde::{Deserialize, Deserializer, Serialize};

use crate::run::Setup;
use crate::trace::Trace;

/// What a check's measured value is judged against.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Limit {
    /// value ≤ bound.
    AtMost(f64),
    /// value < bound.
    Below(f64),
    /// value ≥ bound.
    AtLeast(f64),
    /// value > bound.
    Above(f64),
    /// |value − target| ≤ tol.
    Within {
        /// The value aimed at.
        target: f64,
        /// The largest deviation allowed.
        tol: f64,
    },
}

impl Limit {
    /// Whether `value` meets the limit (never for NaN).
    pub fn holds(&self, value: f64) -> bool {
        match *self {
            Limit::AtMost(b) => value <= b,
            Limit::Below(b) => value < b,
            Limit::AtLeast(b) => value >= b,
            Limit::Above(b) => value > b,
            Limit::Within { target, tol } => (value - target).abs() <= tol,
        }
    }
}

/// One judged criterion of a case: what was measured and whether it passed.
///
/// Tools and tests match on [`Check::name`] and read [`Check::pass`] and
/// [`Check::value`]; [`Check::detail`] is the sentence for people, and
/// `Display` writes it as the reports print it: `[ok] …` or `[FAIL] …`.
/// In JSON a non-finite value (`inf` for something that never happened,
/// such as an inversion time) is `null`, read back as NaN.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// Identifier of the criterion, unique within its case (`cost`,
    /// `inverted_from`, `cart_travel`, …, snake case).
    pub name: Cow<'static, str>,
    /// Whether it holds.
    pub pass: bool,
    /// The measured figure, in the unit the detail names.
    #[serde(deserialize_with = "nan_if_null")]
    pub value: f64,
    /// The bound `value` is judged against, when it is one: `pass` is then
    /// `limit.holds(value)`. `None` for a check that asks whether something
    /// happened at all (its value is then when or how much).
    pub limit: Option<Limit>,
    /// What was checked, with the measured values, in words.
    pub detail: String,
}

fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl Check {
    /// A check of `value` against `limit`: it passes when the limit holds.
    pub fn bound(name: &'static str, value: f64, limit: Limit, detail: impl Into<String>) -> Check {
        Check {
            name: Cow::Borrowed(name),
            pass: limit.holds(value),
            value,
            limit: Some(limit),
            detail: detail.into(),
        }
    }

    /// A check decided otherwise (did something happen?), reporting `value`.
    pub fn flag(name: &'static str, pass: bool, value: f64, detail: impl Into<String>) -> Check {
        Check {
            name: Cow::Borrowed(name),
            pass,
            value,
            limit: None,
            detail: detail.into(),
        }
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{}] {}", if self.pass { "ok" } else { "FAIL" }, self.detail)
    }
}

/// A judged outcome.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Verdict {
    /// Whether the case shows what it must: every check passes.
    pub pass: bool,
    /// What was checked, with the measured values.
    pub checks: Vec<Check>,
    /// Norm of the wrapped tracking error at the end.
    pub final_error: f64,
}

impl Verdict {
    /// The verdict of `checks`: a pass when every one passes.
    pub fn of(checks: Vec<Check>, final_error: f64) -> Verdict {
        Verdict {
            pass: checks.iter().all(|c| c.pass),
            checks,
            final_error,
        }
    }

    /// The check named `name`, if the case has one.
    pub fn check(&self, name: &str) -> Option<&Check> {
        self.checks.iter().find(|c| c.name == name)
    }

    /// The checks that failed.
    pub fn failures(&self) -> impl Iterator<Item = &Check> {
        self.checks.iter().filter(|c| !c.pass)
    }

    /// One line per check, as the reports print them (`[ok] …`, `[FAIL] …`).
    pub fn lines(&self) -> Vec<String> {
        self.checks.iter().map(Check::to_string).collect()
    }
}

impl fmt::Display for Verdict {
    /// The checks, one per line.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, c) in self.checks.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{c}")?;
        }
        Ok(())
    }
}

/// One of the paper's cases.
#[derive(Clone, Debug)]
pub struct Case {
    /// Short id (`cp-10hz`, …).
    pub id: &'static str,
    /// Section and what it reproduces.
    pub title: &'static str,
    /// Registry model.
    pub model: &'static str,
    /// Registry preset.
    pub preset: &'static str,
    /// Extra overrides on top of the preset (none for the paper cases).
    pub overrides: Vec<(String, Value)>,
    /// Simulated time.
    pub duration: f64,
    /// The metric the plant integrates (empty: the preset's Q and R).
    pub metric: Metric,
    /// The paper's own figures, for the report.
    pub paper: &'static str,
    /// A model (a model file's) to run instead of the registry's `model`:
    /// the file must name the same presets (`paper-cases --model-file`).
    pub model_file: Option<std::sync::Arc<sac_models::ModelEntry>>,
    judge: fn(&Case, &Trace) -> Vec<Check>,
}

impl Case {
    /// The simulation this case runs (its own presets always resolve; only
    /// extra overrides can fail, see [`Case::try_setup`]).
    pub fn setup(&self) -> Setup {
        self.try_setup().expect("paper presets resolve")
    }

    /// The simulation this case runs, or why its overrides do not apply.
    pub fn try_setup(&self) -> Result<Setup, sac_models::PresetError> {
        let entry = match &self.model_file {
            Some(e) => e.clone(),
            None => std::sync::Arc::new(sac_models::model(self.model)?.clone()),
        };
        let preset = entry.resolve(Some(self.preset), &self.overrides)?;
        Ok(Setup {
            entry,
            plant: preset.clone(),
            preset,
            metric: self.metric.clone(),
            duration: self.duration,
        })
    }

    /// Judges a run of this case: its own checks, then the plant's hybrid
    /// integration (no Zeno or grazing events).
    pub fn judge(&self, trace: &Trace) -> Verdict {
        let mut checks = (self.judge)(self, trace);
        let flags = u8::from(trace.zeno) + u8::from(trace.grazing);
        checks.push(Check::bound(
            "zeno_grazing",
            f64::from(flags),
            Limit::AtMost(0.0),
            if flags == 0 {
                "no Zeno or grazing in the plant's integration".to_string()
            } else {
                format!("plant reported zeno={} grazing={}", trace.zeno, trace.grazing)
            },
        ));
        Verdict::of(checks, final_error(trace, &self.setup().preset.goal))
    }
}

/// Norm of the wrapped error between the last plant state and `goal`.
pub fn final_error(trace: &Trace, goal: &[f64]) -> f64 {
    let last = trace.last();
    last.x
        .iter()
        .zip(goal)
        .zip(&trace.angles)
        .map(|((x, g), a)| {
            let e = x - g;
            let e = if *a { wrap_angle(e) } else { e };
            e * e
        })
        .sum::<f64>()
        .sqrt()
}

/// First time after which |wrap(x[i])| ≤ tol holds to the end, if any.
fn held_from(trace: &Trace, i: usize, tol: f64) -> Option<f64> {
    let mut from = None;
    for s in &trace.plant {
        if wrap_angle(s.x[i]).abs() <= tol {
            from.get_or_insert(s.t);
        } else {
            from = None;
        }
    }
    from
}

fn judge_cp10(_case: &Case, trace: &Trace) -> Vec<Check> {
    let held = held_from(trace, 0, 0.1);
    let max_xc = trace.plant.iter().map(|s| s.x[2].abs()).fold(0.0, f64::max);
    // A swing is a reversal of the pendulum's angular velocity before inversion.
    let until = held.unwrap_or(f64::INFINITY);
    let mut swings = 0;
    let mut last_sign = 0.0;
    for s in trace.plant.iter().filter(|s| s.t < until) {
        let sign = s.x[1].signum();
        if s.x[1].abs() > 0.05 {
            if last_sign != 0.0 && sign != last_sign {
                swings += 1;
            }
            last_sign = sign;
        }
    }
    vec![
        Check::bound(
            "inverted_from",
            held.unwrap_or(f64::INFINITY),
            Limit::AtMost(20.0),
            format!(
                "inverted (|theta| <= 0.1) and held to {:.0} s from t = {} (by 20 s)",
                trace.last().t,
                fmt_opt(held)
            ),
        ),
        Check::bound(
            "cart_travel",
            max_xc,
            Limit::AtMost(2.0),
            format!("cart stays in [-2, 2] m: max |x_c| = {max_xc:.3} m"),
        ),
        Check::bound(
            "swings",
            f64::from(swings),
            Limit::AtLeast(2.0),
            format!("several swings before inversion: {swings} reversals"),
        ),
    ]
}

fn judge_cp1khz(_case: &Case, trace: &Trace) -> Vec<Check> {
    let held = held_from(trace, 0, 0.05);
    vec![
        Check::bound(
            "cost",
            trace.metric,
            Limit::AtMost(2660.0),
            format!("J_pend = {:.1} <= 2660 (paper best 2215)", trace.metric),
        ),
        Check::flag(
            "inverted_from",
            held.is_some(),
            held.unwrap_or(f64::INFINITY),
            format!("inverted (|theta| <= 0.05) from t = {} to the end", fmt_opt(held)),
        ),
    ]
}

/// Whether a cp-740 trajectory converged: |θ| < 1e-3 rad and |θ̇| < 1e-3 rad/s at the end.
pub fn converged_740(trace: &Trace) -> (bool, f64, f64) {
    let x = &trace.last().x;
    let (th, thd) = (wrap_angle(x[0]).abs(), x[1].abs());
    (th < 1e-3 && thd < 1e-3, th, thd)
}

fn judge_cp740_one(_case: &Case, trace: &Trace) -> Vec<Check> {
    let (_, th, thd) = converged_740(trace);
    vec![
        Check::bound(
            "theta_end",
            th,
            Limit::Below(1e-3),
            format!("|theta(10)| = {th:.2e} rad (< 1e-3)"),
        ),
        Check::bound(
            "theta_dot_end",
            thd,
            Limit::Below(1e-3),
            format!("|theta_dot(10)| = {thd:.2e} rad/s (< 1e-3)"),
        ),
    ]
}

fn judge_two_link(_case: &Case, trace: &Trace) -> Vec<Check> {
    let first_terminal = trace
        .steps
        .iter()
        .find(|s| s.status == StepStatus::Terminal)
        .map(|s| s.t0);
    let last_sac = trace
        .steps
        .iter()
        .rev()
        .find(|s| s.status != StepStatus::Terminal)
        .map(|s| s.t0);
    let takeover = match (first_terminal, last_sac) {
        (Some(_), Some(l)) => trace.steps.iter().find(|s| s.t0 > l).map(|s| s.t0),
        (Some(f), None) => Some(f),
        _ => None,
    };
    let last = trace.last();
    let (th1, th2) = (wrap_angle(last.x[0]).abs(), wrap_angle(last.x[2]).abs());
    vec![
        Check::flag(
            "lqr_from",
            first_terminal.is_some(),
            first_terminal.unwrap_or(f64::INFINITY),
            format!("LQR takes over at t = {}", fmt_opt(first_terminal)),
        ),
        Check::flag(
            "lqr_holds_from",
            takeover.is_some(),
            takeover.unwrap_or(f64::INFINITY),
            format!("LQR holds without handing back from t = {}", fmt_opt(takeover)),
        ),
        Check::bound(
            "upright_error",
            // Not f64::max: a NaN angle must fail the check, not be skipped.
            if th1 >= th2 || th1.is_nan() { th1 } else { th2 },
            Limit::Below(0.05),
            format!(
                "inverted at {:.0} s: |theta1| = {th1:.2e}, |theta2| = {th2:.2e} (both < 0.05)",
                last.t
            ),
        ),
    ]
}

fn judge_diff_drive(_case: &Case, trace: &Trace) -> Vec<Check> {
    // With a zero nominal control SAC duty-cycles the speed, so the robot
    // follows the path with a steady lag behind the moving reference point:
    // judge the path error and bound the lag.
    let r = sac_models::diff_drive::circle(1.0, 0.5, 0.0, 0.0);
    let after: Vec<_> = trace.plant.iter().filter(|s| s.t >= 5.0).collect();
    let radial = after
        .iter()
        .map(|s| ((s.x[0].powi(2) + s.x[1].powi(2)).sqrt() - 1.0).abs())
        .fold(0.0, f64::max);
    let lag = after
        .iter()
        .map(|s| {
            let d = r.at(s.t);
            ((s.x[0] - d[0]).powi(2) + (s.x[1] - d[1]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    vec![
        Check::bound(
            "path_error",
            radial,
            Limit::Below(0.1),
            format!("distance from the path after 5 s <= {radial:.3} m (< 0.1 m)"),
        ),
        Check::bound(
            "reference_lag",
            lag,
            Limit::Below(0.5),
            format!("distance to the moving reference after 5 s <= {lag:.3} m (< 0.5 m)"),
        ),
    ]
}

/// Apex heights (local maxima of z) of a bouncing-ball run after `after` s.
pub fn apexes(trace: &Trace, after: f64) -> Vec<(f64, f64)> {
    let p = &trace.plant;
    (1..p.len().saturating_sub(1))
        .filter(|&i| p[i].t >= after && p[i].x[3] >= 0.0 && p[i + 1].x[3] < 0.0)
        .map(|i| (p[i].t, p[i].x[1]))
        .collect()
}

/// The highest apex after `after` s (0 if none).
fn highest_apex(trace: &Trace, after: f64) -> f64 {
    apexes(trace, after).iter().map(|a| a.1).fold(0.0, f64::max)
}

fn pushes_into_the_floor(trace: &Trace) -> usize {
    trace
        .steps
        .iter()
        .filter(|s| s.action.as_ref().is_some_and(|(u, _, _)| u[1] < -1e-6))
        .count()
}

fn judge_ball_up(_case: &Case, trace: &Trace) -> Vec<Check> {
    let high = highest_apex(trace, 5.0);
    let pushes = pushes_into_the_floor(trace);
    vec![
        reaches_x1(trace, "reaches"),
        Check::bound(
            "apex",
            high,
            Limit::Above(0.75),
            format!("bounces higher than the 0.5 m start, toward 1 m: apex after 5 s up to {high:.3} m (> 0.75 m)"),
        ),
        Check::bound(
            "floor_pushes",
            pushes as f64,
            Limit::Above(0.0),
            format!("by pushing into the floor: {pushes} actions with a_z < 0"),
        ),
    ]
}

/// The bouncing ball's x at the end, within 0.05 m of the goal's 1 m.
fn reaches_x1(trace: &Trace, verb: &str) -> Check {
    let x = trace.last().x[0];
    Check::bound(
        "x_end",
        x,
        Limit::Within { target: 1.0, tol: 0.05 },
        format!("{verb} x = 1: x(10) = {x:.3} m"),
    )
}

fn judge_ball_up_smooth(_case: &Case, trace: &Trace) -> Vec<Check> {
    let high = highest_apex(trace, 5.0);
    vec![
        reaches_x1(trace, "still reaches"),
        Check::bound(
            "apex",
            high,
            Limit::Below(0.6),
            format!("but does not gain height (the paper: it stays at 0.5 m): apex after 5 s {high:.3} m (< 0.6 m)"),
        ),
    ]
}

fn judge_ball_down(_case: &Case, trace: &Trace) -> Vec<Check> {
    let tail = highest_apex(trace, 8.0);
    vec![
        reaches_x1(trace, "reaches"),
        Check::bound(
            "apex_late",
            tail,
            Limit::Below(0.05),
            format!("the bounce height falls toward 0: apex after 8 s up to {tail:.4} m (< 0.05 m)"),
        ),
    ]
}

fn judge_ball_down_smooth(_case: &Case, trace: &Trace) -> Vec<Check> {
    let tail = highest_apex(trace, 8.0);
    vec![
        reaches_x1(trace, "still reaches"),
        Check::bound(
            "apex_late",
            tail,
            Limit::Above(0.15),
            format!("but stalls (the paper: near 0.3 m): apex after 8 s {tail:.3} m (> 0.15 m)"),
        ),
    ]
}

/// Mean forward speed of a walker run and the lowest body height.
pub fn walker_gait(trace: &Trace) -> (f64, f64) {
    let (first, last) = (&trace.plant[0], trace.last());
    let speed = (last.x[0] - first.x[0]) / (last.t - first.t).max(1e-9);
    let low = trace.plant.iter().map(|s| s.x[2]).fold(f64::INFINITY, f64::min);
    (speed, low)
}

fn judge_walker(_case: &Case, trace: &Trace) -> Vec<Check> {
    let (speed, low) = walker_gait(trace);
    // A touchdown and a liftoff per step: fewer than 10 events in 10 s is not walking.
    vec![
        Check::bound(
            "speed",
            speed,
            Limit::Within { target: 1.1, tol: 0.1 },
            format!("walks at 1.1 +/- 0.1 m/s: mean speed {speed:.3} m/s"),
        ),
        Check::bound(
            "lowest_body",
            low,
            Limit::Above(0.6),
            format!("without falling: lowest body height {low:.3} m (> 0.6 m)"),
        ),
        Check::bound(
            "events",
            trace.events as f64,
            Limit::AtLeast(10.0),
            format!("by stepping: {} touchdowns and liftoffs (at least 10)", trace.events),
        ),
    ]
}

/// What a SLIP run shows: mean velocities, clearances and the terrain reached.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlipGait {
    /// Mean x and y velocity over the run.
    pub mean_v: (f64, f64),
    /// Lowest height of the body above the terrain under it.
    pub body_clearance: f64,
    /// Lowest height of the toe above the terrain under it, in flight.
    pub toe_clearance: f64,
    /// Terrain height under the body at the end.
    pub final_terrain: f64,
    /// Whether the body went below the terrain under it or the leg folded (a fall).
    pub fell: bool,
}

/// Measures a SLIP run over `model`'s terrain.
pub fn slip_gait(trace: &Trace, model: &sac_models::slip::Slip) -> SlipGait {
    use sac_models::slip::FLIGHT;
    let (first, last) = (&trace.plant[0], trace.last());
    let dt = (last.t - first.t).max(1e-9);
    let mut body: f64 = f64::INFINITY;
    let mut toe: f64 = f64::INFINITY;
    for s in &trace.plant {
        body = body.min(s.x[4] - model.terrain.height(s.x[0]).0);
        if s.q == FLIGHT {
            let x = sac_core::Vector::<8>::from_column_slice(&s.x);
            let p = model.toe(&x);
            toe = toe.min(p[2] - model.terrain.height(p[0]).0);
        }
    }
    SlipGait {
        mean_v: ((last.x[0] - first.x[0]) / dt, (last.x[2] - first.x[2]) / dt),
        body_clearance: body,
        toe_clearance: toe,
        final_terrain: model.terrain.height(last.x[0]).0,
        // The body under the terrain, or within a tenth of a leg of it.
        fell: body < 0.1 * model.rest_length,
    }
}

/// The paper's SLIP over its four stairs (the registry's default parameters).
pub fn paper_slip() -> sac_models::slip::Slip {
    let p = sac_models::model("slip").expect("slip is registered").default_preset();
    sac_models::slip::Slip::of_preset(&p).expect("the slip preset builds")
}

/// The SLIP and the goal (x speed, y speed, height) of a case's preset.
fn slip_of(case: &Case) -> (sac_models::slip::Slip, [f64; 3]) {
    let p = case.setup().preset;
    let slip = sac_models::slip::Slip::of_preset(&p).expect("slip presets build");
    let goal = match &p.reference {
        sac_models::ReferenceSpec::Path(_, g) if g.len() == 3 => [g[0], g[1], g[2]],
        _ => [p.goal[1], p.goal[3], p.goal[4]],
    };
    (slip, goal)
}

fn judge_slip(case: &Case, trace: &Trace) -> Vec<Check> {
    let (slip, goal) = slip_of(case);
    let g = slip_gait(trace, &slip);
    let top = slip.terrain.steps as f64 * slip.terrain.rise;
    let speed = |name, axis, v: f64, d: f64| {
        Check::bound(
            name,
            v,
            Limit::Within {
                target: d,
                tol: 0.2 * d.abs(),
            },
            format!("mean {axis} velocity {v:.3} m/s within 20% of {d}"),
        )
    };
    vec![
        speed("speed_x", "x", g.mean_v.0, goal[0]),
        speed("speed_y", "y", g.mean_v.1, goal[1]),
        Check::bound(
            "terrain_end",
            g.final_terrain,
            Limit::Above(top - 0.1),
            format!(
                "up all {} steps: terrain under the body at the end {:.3} m",
                slip.terrain.steps, g.final_terrain
            ),
        ),
        body_clearance(&g, &slip, "the body stays above the terrain: lowest clearance"),
        toe_clearance(&g),
    ]
}

/// The SLIP's lowest body clearance, at least a tenth of a leg ([`SlipGait::fell`]).
fn body_clearance(g: &SlipGait, slip: &sac_models::slip::Slip, what: &str) -> Check {
    let floor = 0.1 * slip.rest_length;
    Check::bound(
        "body_clearance",
        g.body_clearance,
        Limit::AtLeast(floor),
        format!("{what} {:.3} m (>= {floor:.3} m)", g.body_clearance),
    )
}

/// The SLIP's lowest toe clearance in flight: the toe never enters a step.
fn toe_clearance(g: &SlipGait) -> Check {
    Check::bound(
        "toe_clearance",
        g.toe_clearance,
        Limit::AtLeast(-1e-6),
        format!(
            "the toe never enters a step in flight: lowest toe clearance {:.4} m",
            g.toe_clearance
        ),
    )
}

/// Number of seeded random SLIP trials.
pub const SLIP_TRIALS: usize = 25;

/// A uniform draw in [-1, 1) from a SplitMix64 stream (seeded, portable).
fn unit(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    2.0 * ((z >> 11) as f64 / (1u64 << 53) as f64) - 1.0
}

/// Trial `i` of the SLIP's random starts and goals: start (−0.1 ± 0.2, 0,
/// 0 ± 0.2, 0, 1.5, 0, 0, 0) in flight, goal speeds 0.5 ± 0.2 in x and
/// 0.7 ± 0.2 in y, height terrain + 1.75.
pub fn slip_trial(i: usize) -> Case {
    let mut s = 0x5AC0_0000 + i as u64;
    let (x, y) = (-0.1 + 0.2 * unit(&mut s), 0.2 * unit(&mut s));
    let (vx, vy) = (0.5 + 0.2 * unit(&mut s), 0.7 + 0.2 * unit(&mut s));
    Case {
        id: "slip-random",
        title: "V-C SLIP from a seeded random start toward a random goal",
        model: "slip",
        preset: "stairs",
        overrides: vec![
            ("x0".into(), Value::List(vec![x, 0.0, y, 0.0, 1.5, 0.0, 0.0, 0.0])),
            ("reference.params".into(), Value::List(vec![vx, vy, 1.75])),
        ],
        duration: 10.0,
        metric: Metric::default(),
        paper: "the authors' code: 16 of 25 finish, 8 fall, 1 hangs",
        judge: judge_slip_trial,
        model_file: None,
    }
}

fn judge_slip_trial(case: &Case, trace: &Trace) -> Vec<Check> {
    let (slip, goal) = slip_of(case);
    let g = slip_gait(trace, &slip);
    let steps = (g.final_terrain / slip.terrain.rise).round();
    vec![
        body_clearance(&g, &slip, "no fall: lowest body clearance"),
        toe_clearance(&g),
        Check::bound(
            "steps_climbed",
            steps,
            Limit::AtLeast(2.0),
            format!(
                "climbs: {steps} steps up at ({:.3}, {:.3}) m/s mean for a goal of ({:.3}, {:.3})",
                g.mean_v.0, g.mean_v.1, goal[0], goal[1]
            ),
        ),
    ]
}

fn fmt_opt(t: Option<f64>) -> String {
    t.map(|t| format!("{t:.3} s")).unwrap_or_else(|| "never".into())
}

fn metric(q: &[f64], r: &[f64]) -> Metric {
    Metric {
        q: q.to_vec(),
        r: r.to_vec(),
    }
}

/// Cases run to show that a printed setting does not reproduce here: their
/// FAIL is reported but does not fail the run. slip-paper: the paper's 1.4 m
/// height and time search, which fall (README, models/src/slip.rs).
pub const DOES_NOT_REPRODUCE: &[&str] = &["slip-paper"];

/// The single-run cases, in the order the report lists them.
pub fn cases() -> Vec<Case> {
    vec![
        Case {
            id: "cp-10hz",
            title: "III-A1 cart-pendulum, 10 Hz constrained inversion",
            model: "cart-pendulum",
            preset: "paper-10hz",
            overrides: vec![],
            duration: 30.0,
            metric: Metric::default(),
            paper: "Fig. 5: inverted after several swings, x_c in [-2, 2]",
            judge: judge_cp10,
            model_file: None,
        },
        Case {
            id: "cp-1khz",
            title: "III-A2 reduced cart-pendulum, 1 kHz inversion",
            model: "cart-pendulum-reduced",
            preset: "paper-1khz",
            overrides: vec![],
            duration: 10.0,
            metric: metric(&[1000.0, 10.0], &[0.3]),
            paper: "J_pend = 2215 (2215-2660 over parameters); < 0.5 s compute",
            judge: judge_cp1khz,
            model_file: None,
        },
        Case {
            id: "pendubot",
            title: "III-B pendubot swing-up with LQR catch, 200 Hz",
            model: "pendubot",
            preset: "paper",
            overrides: vec![],
            duration: 20.0,
            metric: Metric::default(),
            paper: "LQR at t = 1.89 s, inverted in ~3 s; 20 s in 1.23 s",
            judge: judge_two_link,
            model_file: None,
        },
        Case {
            id: "acrobot",
            title: "III-B acrobot swing-up with LQR catch, 400 Hz",
            model: "acrobot",
            preset: "paper",
            overrides: vec![],
            duration: 20.0,
            metric: Metric::default(),
            paper: "swings up, LQR holds; 20 s in 4.7 s",
            judge: judge_two_link,
            model_file: None,
        },
        Case {
            id: "ball-up",
            title: "V-B bouncing ball toward (1, 1), hybrid adjoint",
            model: "bouncing-ball",
            preset: "paper-up",
            overrides: vec![],
            duration: 10.0,
            metric: Metric::default(),
            paper: "Fig. 13a: reaches x = 1, bounces higher by pushing into the floor; 10 s in 0.21 s",
            judge: judge_ball_up,
            model_file: None,
        },
        Case {
            id: "ball-up-smooth",
            title: "V-B bouncing ball toward (1, 1), smooth adjoint (the paper's comparison)",
            model: "bouncing-ball",
            preset: "paper-up",
            overrides: vec![("sac.adjoint".into(), Value::Text("smooth".into()))],
            duration: 10.0,
            metric: Metric::default(),
            paper: "Fig. 13a text: without the jump terms it does not thrust in a_z and keeps bouncing at 0.5 m",
            judge: judge_ball_up_smooth,
            model_file: None,
        },
        Case {
            id: "ball-down",
            title: "V-B bouncing ball toward (1, 0), hybrid adjoint",
            model: "bouncing-ball",
            preset: "paper-down",
            overrides: vec![],
            duration: 10.0,
            metric: Metric::default(),
            paper: "Fig. 13b: the bounce height falls toward 0; 10 s in 0.29 s",
            judge: judge_ball_down,
            model_file: None,
        },
        Case {
            id: "ball-down-smooth",
            title: "V-B bouncing ball toward (1, 0), smooth adjoint (the paper's comparison)",
            model: "bouncing-ball",
            preset: "paper-down",
            overrides: vec![("sac.adjoint".into(), Value::Text("smooth".into()))],
            duration: 10.0,
            metric: Metric::default(),
            paper: "Fig. 13b text: the smooth adjoint cannot reduce the bounce below about 0.3 m",
            judge: judge_ball_down_smooth,
            model_file: None,
        },
        Case {
            id: "slip",
            title: "V-C 3D SLIP up four logistic steps, 100 Hz (1.75 m, velocity weight 250, clearance penalty)",
            model: "slip",
            preset: "stairs",
            overrides: vec![],
            duration: 10.0,
            metric: Metric::default(),
            paper: "Fig. 15: diagonal path up the stairs at ~0.7 m/s each way; 10 s in ~1.6 s",
            judge: judge_slip,
            model_file: None,
        },
        Case {
            id: "slip-paper",
            title: "V-C 3D SLIP up four logistic steps with the paper's printed settings (1.4 m, time search)",
            model: "slip",
            preset: "paper-stairs",
            overrides: vec![],
            duration: 10.0,
            metric: Metric::default(),
            paper: "Fig. 15: diagonal path up the stairs at ~0.7 m/s each way; 10 s in ~1.6 s",
            judge: judge_slip,
            model_file: None,
        },
        Case {
            id: "walker",
            title: "V-C compliant bipedal walker (Geyer's double-spring model)",
            model: "walker",
            preset: "walk",
            overrides: vec![],
            duration: 10.0,
            metric: Metric::default(),
            paper: "video only; the authors' code walks 10.8 m at 1.10 m/s in 1.24 s",
            judge: judge_walker,
            model_file: None,
        },
        Case {
            id: "diff-drive",
            title: "footnote 8: differential drive tracking a circle (not in the paper's results)",
            model: "diff-drive",
            preset: "circle",
            overrides: vec![],
            duration: 20.0,
            metric: Metric::default(),
            paper: "not shown in the paper",
            judge: judge_diff_drive,
            model_file: None,
        },
    ]
}

/// A single case by id (`cp-740/<i>/<j>` selects one grid point of the sweep,
/// `slip-random/<i>` one SLIP trial, `ball-wavy` ball-up over the authors'
/// own wavy floor, 0.3 cos 8x, which the paper does not show).
pub fn case(id: &str) -> Option<Case> {
    if id == "ball-wavy" {
        let mut c = case("ball-up")?;
        (c.id, c.preset) = ("ball-wavy", "wavy");
        return Some(c);
    }
    if let Some(rest) = id.strip_prefix("cp-740/") {
        let (i, j) = rest.split_once('/')?;
        return Some(ic_case(i.parse().ok()?, j.parse().ok()?));
    }
    if let Some(i) = id.strip_prefix("slip-random/") {
        return Some(slip_trial(i.parse().ok()?));
    }
    cases().into_iter().find(|c| c.id == id)
}

/// The cp-740 grid: θ₀ at 20 points in [0, 2π), θ̇₀ at 37 points in [0, 4π].
pub const IC_THETA: usize = 20;
/// Number of initial angular velocities in the cp-740 grid.
pub const IC_OMEGA: usize = 37;

/// Initial condition (θ₀, θ̇₀) of grid point (i, j).
pub fn ic(i: usize, j: usize) -> (f64, f64) {
    (
        2.0 * PI * i as f64 / IC_THETA as f64,
        4.0 * PI * j as f64 / (IC_OMEGA - 1) as f64,
    )
}

/// One trajectory of the cp-740 sweep.
pub fn ic_case(i: usize, j: usize) -> Case {
    let (th, om) = ic(i, j);
    Case {
        id: "cp-740",
        title: "III-A3 sensitivity to initial conditions (one grid point)",
        model: "cart-pendulum-reduced",
        preset: "paper-ic",
        overrides: vec![("x0".into(), Value::List(vec![th, om]))],
        duration: 10.0,
        metric: Metric::default(),
        paper: "740/740 reach |theta| < 0.001, |theta_dot| < 0.001 at 10 s; ~1 s per trajectory",
        judge: judge_cp740_one,
        model_file: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_outside_the_table_resolve() {
        let w = case("ball-wavy").unwrap();
        let up = case("ball-up").unwrap();
        assert_eq!((w.id, w.model, w.preset), ("ball-wavy", up.model, "wavy"));
        assert!(cases().iter().all(|c| c.id != "ball-wavy"), "not a paper case");
        assert_eq!(case("cp-740/6/20").unwrap().id, ic_case(6, 20).id);
        assert!(case("cp-740/x").is_none() && case("ball-flat").is_none());
    }

    #[test]
    fn limits_hold_as_named() {
        assert!(Limit::AtMost(2.0).holds(2.0) && !Limit::AtMost(2.0).holds(2.1));
        assert!(!Limit::Below(2.0).holds(2.0) && Limit::Below(2.0).holds(1.9));
        assert!(Limit::AtLeast(2.0).holds(2.0) && !Limit::Above(2.0).holds(2.0));
        let w = Limit::Within { target: 1.1, tol: 0.1 };
        assert!(w.holds(1.05) && w.holds(1.15) && !w.holds(1.25) && !w.holds(0.95));
        for l in [Limit::AtMost(1.0), Limit::AtLeast(1.0), w] {
            assert!(!l.holds(f64::NAN), "{l:?}");
        }
        assert!(!Limit::AtMost(20.0).holds(f64::INFINITY), "never is not in time");
    }

    #[test]
    fn a_check_prints_as_before_and_serializes_typed() {
        let c = Check::bound("cart_travel", 2.5, Limit::AtMost(2.0), "max |x_c| = 2.500 m");
        assert!(!c.pass);
        assert_eq!(c.to_string(), "[FAIL] max |x_c| = 2.500 m");
        let j = serde_json::to_value(&c).unwrap();
        assert_eq!(
            j,
            serde_json::json!({"name": "cart_travel", "pass": false, "value": 2.5,
                "limit": {"at_most": 2.0}, "detail": "max |x_c| = 2.500 m"})
        );
        assert_eq!(serde_json::from_value::<Check>(j).unwrap(), c);
        // Never: an infinite time is null in JSON and NaN when read back.
        let never = Check::flag("inverted_from", false, f64::INFINITY, "from t = never");
        let j = serde_json::to_value(&never).unwrap();
        assert!(j["value"].is_null() && j["limit"].is_null(), "{j}");
        let back: Check = serde_json::from_value(j).unwrap();
        assert!(back.value.is_nan() && !back.pass && back.name == "inverted_from");
        let w = serde_json::to_value(Limit::Within { target: 1.0, tol: 0.05 }).unwrap();
        assert_eq!(w, serde_json::json!({"within": {"target": 1.0, "tol": 0.05}}));
    }

    #[test]
    fn a_verdict_passes_when_every_check_does() {
        let ok = Check::bound("cost", 2200.0, Limit::AtMost(2660.0), "J = 2200");
        let v = Verdict::of(vec![ok.clone()], 0.0);
        assert!(v.pass);
        let bad = Check::flag("inverted_from", false, f64::INFINITY, "never");
        let v = Verdict::of(vec![ok, bad], 0.0);
        assert!(!v.pass);
        assert_eq!(
            v.failures().map(|c| c.name.as_ref()).collect::<Vec<_>>(),
            ["inverted_from"]
        );
        assert_eq!(v.check("cost").map(|c| c.value), Some(2200.0));
        assert!(v.check("nothing").is_none());
        assert_eq!(v.lines(), ["[ok] J = 2200", "[FAIL] never"]);
        assert_eq!(v.to_string(), "[ok] J = 2200\n[FAIL] never");
    }
}
