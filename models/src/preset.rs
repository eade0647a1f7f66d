//! Presets: every parameter a controller (and a simulated plant) is built from,
//! as one dimension-free record with a flat, named field view.
//!
//! The flat view (`"sac.horizon"`, `"cost.q"`, `"params.h"`, …) is what clients
//! override when they create a session and what the server returns as the
//! resolved parameters; [`Preset::set`] checks each field's type, and building a
//! controller checks the rest (dimensions, R > 0, bounds against the saturation
//! method) through `sac-core`'s validation.

use std::fmt;

use sac_core::{
    AdjointKind, Alpha, ApplyWindow, Barrier, ConfigError, Fallback, LineSearch, SacConfig, Saturation, TimeSearch,
};

/// The value of one preset field.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// A number.
    Num(f64),
    /// A list of numbers (vectors; matrices row-major).
    List(Vec<f64>),
    /// A name (an enumerated choice).
    Text(String),
    /// A switch.
    Bool(bool),
}

impl Value {
    fn kind(&self) -> &'static str {
        match self {
            Value::Num(_) => "number",
            Value::List(_) => "list",
            Value::Text(_) => "text",
            Value::Bool(_) => "bool",
        }
    }
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Num(v) => write!(f, "{v}"),
            Value::List(v) => write!(f, "{v:?}"),
            Value::Text(s) => write!(f, "{s}"),
            Value::Bool(b) => write!(f, "{b}"),
        }
    }
}

/// Why a preset cannot be changed or built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PresetError {
    /// No model of that name.
    #[error("unknown model {0:?}")]
    UnknownModel(String),
    /// No preset of that name for the model.
    #[error("model {model:?} has no preset {preset:?}")]
    UnknownPreset {
        /// The model.
        model: String,
        /// The preset asked for.
        preset: String,
    },
    /// No field of that name.
    #[error("unknown parameter {0:?}")]
    UnknownKey(String),
    /// A field got a value of the wrong kind.
    #[error("parameter {key:?} takes a {expected}, got a {got}")]
    WrongType {
        /// The field.
        key: String,
        /// The kind it takes.
        expected: &'static str,
        /// The kind given.
        got: &'static str,
    },
    /// A field got a value of the right kind but not an allowed one.
    #[error("parameter {key:?}: {reason}")]
    BadValue {
        /// The field.
        key: String,
        /// Why.
        reason: String,
    },
    /// A list has the wrong length for the model.
    #[error("parameter {key:?} has {got} entries, the model needs {expected}")]
    Dimension {
        /// The field.
        key: String,
        /// What the model needs.
        expected: String,
        /// What was given.
        got: usize,
    },
    /// The assembled controller fails `sac-core`'s validation.
    #[error("invalid parameters: {0}")]
    Invalid(#[from] ConfigError),
}

impl PresetError {
    /// The field the error is about, when there is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            PresetError::UnknownKey(k)
            | PresetError::WrongType { key: k, .. }
            | PresetError::BadValue { key: k, .. }
            | PresetError::Dimension { key: k, .. } => Some(k),
            _ => None,
        }
    }
}

/// The reference x_d(t) of a preset.
#[derive(Clone, Debug, PartialEq)]
pub enum ReferenceSpec {
    /// The constant goal in `Preset::goal`.
    Constant,
    /// Samples flattened as [t, x₁ … xₙ, t, x₁ … xₙ, …], interpolated linearly.
    Samples(Vec<f64>),
    /// A path the model defines by name (e.g. the differential drive's "circle"),
    /// with its numeric parameters.
    Path(String, Vec<f64>),
}

/// An extra running cost the model defines by name (e.g. the SLIP's
/// "terrain-clearance"), with its numeric parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct PenaltySpec {
    /// The model's name for it.
    pub name: String,
    /// Its parameters, in the model's order.
    pub params: Vec<f64>,
}

/// A linear terminal controller, dimension-free.
#[derive(Clone, Debug, PartialEq)]
pub struct TerminalSpec {
    /// K, m × n, row-major; u = −K e.
    pub gain: Vec<f64>,
    /// Entry thresholds on |eᵢ| (n of them; ≥ 1e9 means "any").
    pub enter: Vec<f64>,
    /// Exit thresholds on |eᵢ| (n of them).
    pub exit: Vec<f64>,
}

/// Everything needed to build a controller and its plant for one model.
#[derive(Clone, Debug, PartialEq)]
pub struct Preset {
    /// The preset's name within its model.
    pub name: String,
    /// What it reproduces, and where the unstated choices came from.
    pub description: String,
    /// The model's physical parameters, in the model's order.
    pub params: Vec<(String, f64)>,
    /// SAC's parameters.
    pub sac: SacConfig,
    /// Q: n entries (diagonal) or n² (row-major).
    pub q: Vec<f64>,
    /// P₁: n or n² entries.
    pub p1: Vec<f64>,
    /// R: m or m² entries.
    pub r: Vec<f64>,
    /// State-dependent barrier terms of Q.
    pub barriers: Vec<Barrier>,
    /// An extra running cost beyond eq. 12's quadratic form, if any.
    pub penalty: Option<PenaltySpec>,
    /// The reference.
    pub reference: ReferenceSpec,
    /// The constant goal (and the terminal controller's set point).
    pub goal: Vec<f64>,
    /// Lower control bounds (m).
    pub bounds_min: Vec<f64>,
    /// Upper control bounds (m).
    pub bounds_max: Vec<f64>,
    /// The terminal controller, if any.
    pub terminal: Option<TerminalSpec>,
    /// The plant's initial state (n).
    pub x0: Vec<f64>,
    /// The plant's initial location.
    pub q0: u16,
    /// The simulated plant's integration step, in seconds.
    pub plant_dt: f64,
}

/// The names [`Preset::set`] accepts besides `params.<name>`, with what each holds.
pub const FIELDS: &[(&str, &str)] = &[
    ("sac.horizon", "prediction horizon T [s]"),
    ("sac.dt", "prediction integration step (RK4) [s]"),
    ("sac.sample_time", "sampling time t_s [s]"),
    (
        "sac.t_calc",
        "computation allowance t_calc: actions start at t0 + t_calc [s]",
    ),
    (
        "sac.alpha_mode",
        "\"fixed\" (alpha_d = sac.alpha) or \"relative\" (alpha_d = sac.gamma * J_init)",
    ),
    ("sac.alpha", "fixed alpha_d < 0"),
    ("sac.gamma", "gamma < 0 for alpha_d = gamma * J_init"),
    (
        "sac.time_search",
        "search the application time by eq. 17 (else act at t0 + t_calc)",
    ),
    ("sac.beta", "exponent of the waiting cost in eq. 17"),
    ("sac.refine", "refine the time search between prediction nodes"),
    ("sac.dt_init", "first duration the line search tries [s]"),
    ("sac.omega", "line-search factor omega in (0, 1)"),
    ("sac.k_max", "line-search retries after the first"),
    (
        "sac.dj_min",
        "accept when J_new - J_init < dj_min + dj_min_frac * J_init (dj_min <= 0)",
    ),
    ("sac.dj_min_frac", "relative part of the acceptance threshold (<= 0)"),
    (
        "sac.fallback",
        "when no duration meets the threshold: \"last-if-no-worse\" (apply the last, shortest trial if J_new <= J_init, as Algorithm 1 and the authors' code) or \"nothing\"",
    ),
    ("sac.saturation", "\"elementwise\", \"vector-scaling\" or \"box-qp\""),
    ("sac.apply", "\"sample\" (cut actions to one sample) or \"full\""),
    (
        "sac.adjoint",
        "\"hybrid\" (eq. 40) or \"smooth\" (eq. 5) for hybrid models",
    ),
    (
        "sac.max_events",
        "guard crossings per prediction before it is declared Zeno",
    ),
    ("cost.q", "running weight Q: n entries (diagonal) or n*n (row-major)"),
    ("cost.p1", "terminal weight P1: n or n*n entries"),
    ("cost.r", "control metric R: m or m*m entries"),
    (
        "cost.barriers",
        "state-dependent Q terms, 5 numbers each: index, of_state, center, scale, power",
    ),
    (
        "cost.penalty",
        "\"none\" or a model's extra running cost by name (e.g. slip's \"terrain-clearance\")",
    ),
    ("cost.penalty_params", "numeric parameters of cost.penalty"),
    (
        "reference",
        "\"constant\" (the goal), \"samples\", or a model path name",
    ),
    (
        "reference.samples",
        "flattened samples [t, x1..xn, t, ...] for reference = \"samples\"",
    ),
    ("reference.params", "numeric parameters of a model path"),
    ("goal", "constant goal x_d (n entries)"),
    ("bounds.min", "lower control bounds (m entries)"),
    ("bounds.max", "upper control bounds (m entries)"),
    ("terminal", "enable the terminal linear-feedback controller"),
    ("terminal.gain", "terminal gain K (m*n, row-major), u = -K e"),
    (
        "terminal.enter",
        "engage when every |e_i| <= enter_i (n entries; >= 1e9 means any)",
    ),
    ("terminal.exit", "disengage when some |e_i| > exit_i (n entries)"),
    ("x0", "plant initial state (n entries)"),
    ("q0", "plant initial location"),
    ("plant.dt", "simulated plant integration step [s]"),
];

fn num(key: &str, v: &Value) -> Result<f64, PresetError> {
    match v {
        Value::Num(x) => Ok(*x),
        other => Err(PresetError::WrongType {
            key: key.into(),
            expected: "number",
            got: other.kind(),
        }),
    }
}

fn int(key: &str, v: &Value, max: f64) -> Result<u64, PresetError> {
    let x = num(key, v)?;
    if x.fract() != 0.0 || !(0.0..=max).contains(&x) {
        return Err(PresetError::BadValue {
            key: key.into(),
            reason: format!("must be an integer in 0..={max}, got {x}"),
        });
    }
    Ok(x as u64)
}

fn list(key: &str, v: &Value) -> Result<Vec<f64>, PresetError> {
    match v {
        Value::List(x) => Ok(x.clone()),
        // A single number is a one-element list, which reads naturally for m = 1.
        Value::Num(x) => Ok(vec![*x]),
        other => Err(PresetError::WrongType {
            key: key.into(),
            expected: "list",
            got: other.kind(),
        }),
    }
}

fn text<'a>(key: &str, v: &'a Value) -> Result<&'a str, PresetError> {
    match v {
        Value::Text(s) => Ok(s),
        other => Err(PresetError::WrongType {
            key: key.into(),
            expected: "text",
            got: other.kind(),
        }),
    }
}

fn boolean(key: &str, v: &Value) -> Result<bool, PresetError> {
    match v {
        Value::Bool(b) => Ok(*b),
        other => Err(PresetError::WrongType {
            key: key.into(),
            expected: "bool",
            got: other.kind(),
        }),
    }
}

fn choice<T: Copy>(key: &str, v: &Value, options: &[(&str, T)]) -> Result<T, PresetError> {
    let s = text(key, v)?;
    options
        .iter()
        .find(|(n, _)| *n == s)
        .map(|(_, t)| *t)
        .ok_or_else(|| PresetError::BadValue {
            key: key.into(),
            reason: format!(
                "must be one of {:?}, got {s:?}",
                options.iter().map(|(n, _)| *n).collect::<Vec<_>>()
            ),
        })
}

const SATURATIONS: &[(&str, Saturation)] = &[
    ("elementwise", Saturation::Elementwise),
    ("vector-scaling", Saturation::VectorScaling),
    ("box-qp", Saturation::BoxQp),
];
const APPLY: &[(&str, ApplyWindow)] = &[("sample", ApplyWindow::Sample), ("full", ApplyWindow::Full)];
const FALLBACKS: &[(&str, Fallback)] = &[
    ("last-if-no-worse", Fallback::LastIfNoWorse),
    ("nothing", Fallback::Nothing),
];
const ADJOINTS: &[(&str, AdjointKind)] = &[("hybrid", AdjointKind::Hybrid), ("smooth", AdjointKind::Smooth)];

fn name_of<T: PartialEq>(options: &[(&'static str, T)], t: &T) -> &'static str {
    options.iter().find(|(_, o)| o == t).map(|(n, _)| *n).unwrap_or("?")
}

impl Preset {
    /// The flat field view: every field with its current value, `params.*` first.
    pub fn fields(&self) -> Vec<(String, Value)> {
        let mut v: Vec<(String, Value)> = self
            .params
            .iter()
            .map(|(k, x)| (format!("params.{k}"), Value::Num(*x)))
            .collect();
        let s = &self.sac;
        let (mode, alpha, gamma) = match s.alpha {
            Alpha::Fixed(a) => ("fixed", a, -10.0),
            Alpha::Relative(g) => ("relative", -1000.0, g),
        };
        let (ts, beta, refine) = match s.time_search {
            TimeSearch::Off => (false, 1.6, true),
            TimeSearch::On { beta, refine } => (true, beta, refine),
        };
        let (reference, samples, rparams) = match &self.reference {
            ReferenceSpec::Constant => ("constant".to_string(), vec![], vec![]),
            ReferenceSpec::Samples(x) => ("samples".to_string(), x.clone(), vec![]),
            ReferenceSpec::Path(n, p) => (n.clone(), vec![], p.clone()),
        };
        let barriers: Vec<f64> = self
            .barriers
            .iter()
            .flat_map(|b| [b.index as f64, b.of_state as f64, b.center, b.scale, b.power as f64])
            .collect();
        let (penalty, pparams) = match &self.penalty {
            Some(p) => (p.name.clone(), p.params.clone()),
            None => ("none".to_string(), vec![]),
        };
        let (te, tg, tin, tout) = match &self.terminal {
            Some(t) => (true, t.gain.clone(), t.enter.clone(), t.exit.clone()),
            None => (false, vec![], vec![], vec![]),
        };
        let entries: Vec<(&str, Value)> = vec![
            ("sac.horizon", Value::Num(s.horizon)),
            ("sac.dt", Value::Num(s.dt)),
            ("sac.sample_time", Value::Num(s.sample_time)),
            ("sac.t_calc", Value::Num(s.t_calc)),
            ("sac.alpha_mode", Value::Text(mode.into())),
            ("sac.alpha", Value::Num(alpha)),
            ("sac.gamma", Value::Num(gamma)),
            ("sac.time_search", Value::Bool(ts)),
            ("sac.beta", Value::Num(beta)),
            ("sac.refine", Value::Bool(refine)),
            ("sac.dt_init", Value::Num(s.line_search.dt_init)),
            ("sac.omega", Value::Num(s.line_search.omega)),
            ("sac.k_max", Value::Num(s.line_search.k_max as f64)),
            ("sac.dj_min", Value::Num(s.line_search.dj_min)),
            ("sac.dj_min_frac", Value::Num(s.line_search.dj_min_frac)),
            (
                "sac.fallback",
                Value::Text(name_of(FALLBACKS, &s.line_search.fallback).into()),
            ),
            (
                "sac.saturation",
                Value::Text(name_of(SATURATIONS, &s.saturation).into()),
            ),
            ("sac.apply", Value::Text(name_of(APPLY, &s.apply).into())),
            ("sac.adjoint", Value::Text(name_of(ADJOINTS, &s.adjoint).into())),
            ("sac.max_events", Value::Num(s.max_events as f64)),
            ("cost.q", Value::List(self.q.clone())),
            ("cost.p1", Value::List(self.p1.clone())),
            ("cost.r", Value::List(self.r.clone())),
            ("cost.barriers", Value::List(barriers)),
            ("cost.penalty", Value::Text(penalty)),
            ("cost.penalty_params", Value::List(pparams)),
            ("reference", Value::Text(reference)),
            ("reference.samples", Value::List(samples)),
            ("reference.params", Value::List(rparams)),
            ("goal", Value::List(self.goal.clone())),
            ("bounds.min", Value::List(self.bounds_min.clone())),
            ("bounds.max", Value::List(self.bounds_max.clone())),
            ("terminal", Value::Bool(te)),
            ("terminal.gain", Value::List(tg)),
            ("terminal.enter", Value::List(tin)),
            ("terminal.exit", Value::List(tout)),
            ("x0", Value::List(self.x0.clone())),
            ("q0", Value::Num(self.q0 as f64)),
            ("plant.dt", Value::Num(self.plant_dt)),
        ];
        // Only what is in force: a value of a mode not selected (β with the
        // time search off, γ with a fixed α_d, the terminal gains with the
        // terminal controller off …) would switch that mode on when sent
        // back, so `apply(fields())` is the identity.
        let relative = matches!(s.alpha, Alpha::Relative(_));
        let in_force = |k: &str| match k {
            "sac.alpha" => !relative,
            "sac.gamma" => relative,
            "sac.beta" | "sac.refine" => ts,
            "reference.samples" => matches!(self.reference, ReferenceSpec::Samples(_)),
            "reference.params" => matches!(self.reference, ReferenceSpec::Path(..)),
            "cost.penalty_params" => self.penalty.is_some(),
            "terminal.gain" | "terminal.enter" | "terminal.exit" => te,
            _ => true,
        };
        v.extend(
            entries
                .into_iter()
                .filter(|(k, _)| in_force(k))
                .map(|(k, x)| (k.to_string(), x)),
        );
        v
    }

    /// The current value of one field.
    pub fn get(&self, key: &str) -> Option<Value> {
        self.fields().into_iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// Sets one field, checking its kind (numbers, lists, names, switches) and
    /// enumerated names; dimensions and ranges are checked when building.
    pub fn set(&mut self, key: &str, value: &Value) -> Result<(), PresetError> {
        if let Some(name) = key.strip_prefix("params.") {
            let x = num(key, value)?;
            let slot = self
                .params
                .iter_mut()
                .find(|(n, _)| n == name)
                .ok_or_else(|| PresetError::UnknownKey(key.into()))?;
            slot.1 = x;
            return Ok(());
        }
        let s = &mut self.sac;
        match key {
            "sac.horizon" => s.horizon = num(key, value)?,
            "sac.dt" => s.dt = num(key, value)?,
            "sac.sample_time" => s.sample_time = num(key, value)?,
            "sac.t_calc" => s.t_calc = num(key, value)?,
            "sac.alpha_mode" => {
                let relative = choice(key, value, &[("fixed", false), ("relative", true)])?;
                s.alpha = match (relative, s.alpha) {
                    (true, Alpha::Fixed(_)) => Alpha::Relative(-10.0),
                    (false, Alpha::Relative(_)) => Alpha::Fixed(-1000.0),
                    (_, a) => a,
                };
            }
            "sac.alpha" => s.alpha = Alpha::Fixed(num(key, value)?),
            "sac.gamma" => s.alpha = Alpha::Relative(num(key, value)?),
            "sac.time_search" => {
                let on = boolean(key, value)?;
                s.time_search = match (on, s.time_search) {
                    (false, _) => TimeSearch::Off,
                    (true, TimeSearch::Off) => TimeSearch::PAPER,
                    (true, ts) => ts,
                };
            }
            "sac.beta" => {
                let beta = num(key, value)?;
                let refine = match s.time_search {
                    TimeSearch::On { refine, .. } => refine,
                    TimeSearch::Off => true,
                };
                s.time_search = TimeSearch::On { beta, refine };
            }
            "sac.refine" => {
                let refine = boolean(key, value)?;
                if let TimeSearch::On { beta, .. } = s.time_search {
                    s.time_search = TimeSearch::On { beta, refine };
                }
            }
            "sac.dt_init" => s.line_search.dt_init = num(key, value)?,
            "sac.omega" => s.line_search.omega = num(key, value)?,
            "sac.k_max" => s.line_search.k_max = int(key, value, 60.0)? as u32,
            "sac.dj_min" => s.line_search.dj_min = num(key, value)?,
            "sac.dj_min_frac" => s.line_search.dj_min_frac = num(key, value)?,
            "sac.fallback" => s.line_search.fallback = choice(key, value, FALLBACKS)?,
            "sac.saturation" => s.saturation = choice(key, value, SATURATIONS)?,
            "sac.apply" => s.apply = choice(key, value, APPLY)?,
            "sac.adjoint" => s.adjoint = choice(key, value, ADJOINTS)?,
            "sac.max_events" => s.max_events = int(key, value, 10_000.0)? as usize,
            "cost.q" => self.q = list(key, value)?,
            "cost.p1" => self.p1 = list(key, value)?,
            "cost.r" => self.r = list(key, value)?,
            "cost.barriers" => {
                let v = list(key, value)?;
                if v.len() % 5 != 0 {
                    return Err(PresetError::BadValue {
                        key: key.into(),
                        reason: "takes groups of 5 numbers".into(),
                    });
                }
                let mut out = Vec::new();
                for c in v.chunks(5) {
                    let idx = |x: f64| {
                        if x.fract() == 0.0 && (0.0..1e6).contains(&x) {
                            Ok(x as usize)
                        } else {
                            Err(PresetError::BadValue {
                                key: key.into(),
                                reason: format!("index {x} is not a state index"),
                            })
                        }
                    };
                    let power = idx(c[4])? as u32;
                    out.push(Barrier {
                        index: idx(c[0])?,
                        of_state: idx(c[1])?,
                        center: c[2],
                        scale: c[3],
                        power,
                    });
                }
                self.barriers = out;
            }
            "cost.penalty" => {
                self.penalty = match text(key, value)? {
                    "none" => None,
                    name => Some(PenaltySpec {
                        name: name.to_string(),
                        params: self.penalty.take().map(|p| p.params).unwrap_or_default(),
                    }),
                }
            }
            "cost.penalty_params" => match &mut self.penalty {
                Some(p) => p.params = list(key, value)?,
                None => {
                    if !list(key, value)?.is_empty() {
                        return Err(PresetError::BadValue {
                            key: key.into(),
                            reason: "set cost.penalty first: \"none\" takes no parameters".into(),
                        });
                    }
                }
            },
            "reference" => {
                self.reference = match text(key, value)? {
                    "constant" => ReferenceSpec::Constant,
                    "samples" => ReferenceSpec::Samples(match &self.reference {
                        ReferenceSpec::Samples(x) => x.clone(),
                        _ => vec![],
                    }),
                    path => ReferenceSpec::Path(
                        path.to_string(),
                        match &self.reference {
                            ReferenceSpec::Path(_, p) => p.clone(),
                            _ => vec![],
                        },
                    ),
                }
            }
            "reference.samples" => self.reference = ReferenceSpec::Samples(list(key, value)?),
            "reference.params" => match &mut self.reference {
                ReferenceSpec::Path(_, p) => *p = list(key, value)?,
                _ => {
                    let given = list(key, value)?;
                    if !given.is_empty() {
                        return Err(PresetError::BadValue {
                            key: key.into(),
                            reason: "only a path reference takes parameters".into(),
                        });
                    }
                }
            },
            "goal" => self.goal = list(key, value)?,
            "bounds.min" => self.bounds_min = list(key, value)?,
            "bounds.max" => self.bounds_max = list(key, value)?,
            "terminal" => {
                let on = boolean(key, value)?;
                if !on {
                    self.terminal = None;
                } else if self.terminal.is_none() {
                    self.terminal = Some(TerminalSpec {
                        gain: vec![],
                        enter: vec![],
                        exit: vec![],
                    });
                }
            }
            "terminal.gain" | "terminal.enter" | "terminal.exit" => {
                let v = list(key, value)?;
                let t = self.terminal.get_or_insert_with(|| TerminalSpec {
                    gain: vec![],
                    enter: vec![],
                    exit: vec![],
                });
                match key {
                    "terminal.gain" => t.gain = v,
                    "terminal.enter" => t.enter = v,
                    _ => t.exit = v,
                }
            }
            "x0" => self.x0 = list(key, value)?,
            "q0" => self.q0 = int(key, value, u16::MAX as f64)? as u16,
            "plant.dt" => self.plant_dt = num(key, value)?,
            _ => return Err(PresetError::UnknownKey(key.into())),
        }
        Ok(())
    }

    /// Applies several overrides in order; the first failure stops and is returned.
    pub fn apply(&mut self, overrides: &[(String, Value)]) -> Result<(), PresetError> {
        for (k, v) in overrides {
            self.set(k, v)?;
        }
        Ok(())
    }

    /// A physical parameter by name.
    pub fn param(&self, name: &str) -> f64 {
        self.params
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| *v)
            .unwrap_or(f64::NAN)
    }
}

/// SAC defaults shared by the presets unless they say otherwise.
pub fn base_config() -> SacConfig {
    SacConfig {
        horizon: 1.0,
        dt: 0.01,
        sample_time: 0.01,
        t_calc: 0.0,
        alpha: Alpha::Relative(-10.0),
        time_search: TimeSearch::Off,
        line_search: LineSearch {
            dt_init: 0.1,
            omega: 0.5,
            k_max: 4,
            dj_min: 0.0,
            dj_min_frac: 0.0,
            fallback: Fallback::LastIfNoWorse,
        },
        saturation: Saturation::Elementwise,
        apply: ApplyWindow::Sample,
        adjoint: AdjointKind::Hybrid,
        max_events: 64,
    }
}
