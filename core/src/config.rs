//! SAC's parameters (Algorithm 1's "Initialize" line) and their validation.
//!
//! Everything that can arrive from a user or over the wire is checked here once,
//! when a controller is built or reconfigured, so the step itself has no
//! parameter checks left to do.

use crate::error::ConfigError;
use crate::model::{Matrix, Vector};
use crate::work::{self, Work};

/// How α_d, the desired mode insertion gradient, is chosen each step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Alpha {
    /// A fixed α_d < 0.
    Fixed(f64),
    /// α_d = γ · J₁,init with γ < 0 (Sec. III-B), so actions shrink as the cost falls.
    Relative(f64),
}

impl Alpha {
    /// α_d for a nominal cost `j_init`.
    #[inline]
    pub fn value(self, j_init: f64) -> f64 {
        match self {
            Alpha::Fixed(a) => a,
            Alpha::Relative(g) => g * j_init,
        }
    }
}

/// How the application time τ is chosen (Sec. II-B).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeSearch {
    /// Act at t₀ + t_calc, the earliest time the new action can reach the plant.
    Off,
    /// Minimize J_τ(t) = ‖u₂*(t)‖ + dJ₁/dλ⁺(t) + (t − t₀)^β (eq. 17) over
    /// [t₀ + t_calc, t_f], first on the prediction nodes, then (when `refine`) by a
    /// golden-section search between the best node's neighbours.
    On {
        /// The exponent β > 0 of the waiting cost; the paper uses 1.6.
        beta: f64,
        /// Refine between nodes with interpolated states and adjoints.
        refine: bool,
    },
}

impl TimeSearch {
    /// The paper's choice: β = 1.6, with refinement.
    pub const PAPER: TimeSearch = TimeSearch::On {
        beta: 1.6,
        refine: true,
    };
}

/// The backtracking line search on the action's duration (Sec. II-C, Algorithm 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineSearch {
    /// Δt_init, the first duration tried, in seconds.
    pub dt_init: f64,
    /// ω ∈ (0, 1): each retry tries λ = ωᵏ Δt_init.
    pub omega: f64,
    /// k_max: the search stops after trying k = 0, …, k_max.
    pub k_max: u32,
    /// ΔJ_min ≤ 0: an action is accepted once J₁,new − J₁,init < ΔJ_min + frac·J₁,init.
    pub dj_min: f64,
    /// A further threshold relative to J₁,init (≤ 0; 0 disables it).
    pub dj_min_frac: f64,
    /// What the step does when no trial met the threshold.
    pub fallback: Fallback,
}

/// What a step does when every duration the line search tried missed the
/// acceptance threshold.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Fallback {
    /// Apply the last (shortest) trial if it did not raise the cost,
    /// J₁,new ≤ J₁,init: Algorithm 1 returns its last λ whatever ΔJ was, and
    /// the authors' code keeps it when the cost did not rise.
    #[default]
    LastIfNoWorse,
    /// Apply nothing (`NoImprovement`): only actions that met the threshold
    /// are ever applied.
    Nothing,
}

/// How u₂*(τ) is saturated to the control bounds (Sec. II-D and the Appendix).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Saturation {
    /// Clamp each component (Prop. 3). Needs R = cI and u_min ≤ 0 ≤ u_max.
    Elementwise,
    /// Scale the whole vector until it fits (Prop. 2). Needs u_min < 0 < u_max.
    VectorScaling,
    /// Solve the box-constrained QP of Prop. 1 exactly. Works for any R > 0; needs
    /// u_min ≤ 0 ≤ u_max for the descent guarantee.
    BoxQp,
}

/// Which part of an accepted action enters the schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ApplyWindow {
    /// Algorithm 1's intersection: only the part in [t₀ + t_calc, t₀ + t_calc + t_s]
    /// is applied, because the next sample computes a new action for what follows.
    Sample,
    /// The whole window [τ − λ/2, τ + λ/2] is committed; later actions override it
    /// where they overlap, and until then it is the nominal control u₁.
    Full,
}

/// Which adjoint the controller integrates through a reset (Sec. IV-G).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AdjointKind {
    /// The hybrid adjoint of eq. 40: ρ(tᵢ⁻) = Πᵀ ρ(tᵢ⁺) at every transition.
    Hybrid,
    /// The smooth adjoint of eq. 5, which flows through resets unchanged; kept to
    /// reproduce the paper's comparisons.
    Smooth,
}

/// Everything Algorithm 1 initializes, besides the model and the cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SacConfig {
    /// Prediction horizon T, in seconds.
    pub horizon: f64,
    /// Integration step of the predictions (fixed-step RK4), in seconds.
    pub dt: f64,
    /// Sampling time t_s, in seconds: the controller is stepped every t_s.
    pub sample_time: f64,
    /// t_calc: the most time a step may take; the new action can act from t₀ + t_calc.
    pub t_calc: f64,
    /// How α_d is chosen.
    pub alpha: Alpha,
    /// How τ is chosen.
    pub time_search: TimeSearch,
    /// The duration search.
    pub line_search: LineSearch,
    /// The saturation method.
    pub saturation: Saturation,
    /// Which part of an action is applied.
    pub apply: ApplyWindow,
    /// Hybrid or smooth adjoint (no effect on smooth models).
    pub adjoint: AdjointKind,
    /// Most guard crossings a prediction may contain before it is declared Zeno.
    pub max_events: usize,
}

impl SacConfig {
    /// The buffer sizes and the bound on one step's work of this configuration
    /// (without the model's sizes, so `memory_bytes` is 0: see
    /// [`crate::Sac::work`]). Meaningful once [`SacConfig::validate`] passed.
    pub fn work(&self) -> Work {
        let nodes = work::layout(self).nodes;
        Work {
            nodes,
            rollouts_per_step: work::rollouts_per_step(self, nodes),
            memory_bytes: 0,
        }
    }

    /// Checks every field; `Ok` means a controller built with it cannot fail for
    /// a parameter reason, its buffers are within the caps of this module and
    /// one step's work within [`MAX_STEP_WORK`].
    ///
    /// Every size is computed in `f64` and compared with its cap before it is
    /// cast, so extreme values (1e300, 1e-300, subnormals) are refused rather
    /// than wrapped.
    pub fn validate(&self) -> Result<(), ConfigError> {
        finite_positive("horizon", self.horizon)?;
        finite_positive("dt", self.dt)?;
        finite_positive("sample_time", self.sample_time)?;
        finite("t_calc", self.t_calc)?;
        if self.t_calc < 0.0 {
            return Err(ConfigError::OutOfRange {
                field: "t_calc",
                value: self.t_calc,
                expected: "t_calc >= 0",
            });
        }
        if self.dt > self.horizon {
            return Err(ConfigError::OutOfRange {
                field: "dt",
                value: self.dt,
                expected: "dt <= horizon",
            });
        }
        if self.t_calc >= self.horizon {
            return Err(ConfigError::OutOfRange {
                field: "t_calc",
                value: self.t_calc,
                expected: "t_calc < horizon",
            });
        }
        if !within(work::grid_nodes_f64(self), MAX_GRID_NODES as f64) {
            return Err(ConfigError::OutOfRange {
                field: "dt",
                value: self.dt,
                expected: "horizon / dt <= 99999 prediction steps (100000 nodes)",
            });
        }
        if !resolves(self.horizon, self.dt.min(self.sample_time)) {
            return Err(ConfigError::OutOfRange {
                field: if self.dt <= self.sample_time {
                    "dt"
                } else {
                    "sample_time"
                },
                value: self.dt.min(self.sample_time),
                expected: "dt and sample_time >= 2.2e-13 * (1 + horizon) s \
                           (finer steps are below the resolution of f64 times)",
            });
        }
        match self.alpha {
            Alpha::Fixed(a) => negative("alpha", a)?,
            Alpha::Relative(g) => negative("gamma", g)?,
        }
        if let TimeSearch::On { beta, .. } = self.time_search {
            finite_positive("beta", beta)?;
        }
        let ls = &self.line_search;
        finite_positive("dt_init", ls.dt_init)?;

        finite("omega", ls.omega)?;
        if !(ls.omega > 0.0 && ls.omega < 1.0) {
            return Err(ConfigError::OutOfRange {
                field: "omega",
                value: ls.omega,
                expected: "0 < omega < 1",
            });
        }
        if ls.k_max > MAX_K {
            return Err(ConfigError::OutOfRange {
                field: "k_max",
                value: ls.k_max as f64,
                expected: "k_max <= 60",
            });
        }
        finite("dj_min", ls.dj_min)?;
        if ls.dj_min > 0.0 {
            return Err(ConfigError::OutOfRange {
                field: "dj_min",
                value: ls.dj_min,
                expected: "dj_min <= 0 (a positive value would accept actions that raise the cost)",
            });
        }
        finite("dj_min_frac", ls.dj_min_frac)?;
        if ls.dj_min_frac > 0.0 {
            return Err(ConfigError::OutOfRange {
                field: "dj_min_frac",
                value: ls.dj_min_frac,
                expected: "dj_min_frac <= 0",
            });
        }
        if self.max_events == 0 || self.max_events > MAX_EVENTS {
            return Err(ConfigError::OutOfRange {
                field: "max_events",
                value: self.max_events as f64,
                expected: "1 <= max_events <= 10000",
            });
        }
        // Checked last: it needs every other size in range.
        if !within(work::schedule_f64(self), MAX_SCHEDULE as f64) {
            return Err(ConfigError::OutOfRange {
                field: "sample_time",
                value: self.sample_time,
                expected: "(horizon + dt_init + t_calc + sample_time) / sample_time <= 4092 samples",
            });
        }
        let w = self.work();
        if !within(w.nodes as f64 * w.rollouts_per_step, MAX_STEP_WORK as f64) {
            return Err(ConfigError::OutOfRange {
                field: "k_max",
                value: f64::from(ls.k_max),
                expected: "prediction nodes * (k_max + 5) <= 4000000 node evaluations per step \
                           (lower k_max, horizon / dt or max_events)",
            });
        }
        Ok(())
    }
}

/// Most nodes on a prediction's uniform grid (⌈T/dt⌉ + 1), so a typo in `dt`
/// cannot ask for gigabytes.
pub const MAX_GRID_NODES: usize = 100_000;

/// Most schedule entries a controller keeps alive:
/// ⌈(T + Δt_init + t_calc + t_s) / t_s⌉ + 4 ≤ this, i.e. at most 4092 samples
/// per horizon. Beyond it the schedule would drop entries that still apply.
pub const MAX_SCHEDULE: usize = 4096;

/// The largest k_max: a line search tries at most 61 durations.
pub const MAX_K: u32 = 60;

/// Most barrier terms in a cost (each is evaluated at every RK4 stage, so
/// they multiply the cost of a node).
pub const MAX_BARRIERS: usize = 64;

/// Most samples of a sampled reference (`Reference::Samples`), which the
/// controller keeps on its heap.
pub const MAX_REFERENCE_SAMPLES: usize = 100_000;

/// Most events (guard crossings) a prediction may contain (`max_events`).
pub const MAX_EVENTS: usize = 10_000;

/// Most nodes one prediction can have under the caps above: the grid, two
/// breaks per schedule entry plus 12, and two nodes per event plus 4.
pub const MAX_PREDICTION_NODES: usize = MAX_GRID_NODES + 2 * MAX_SCHEDULE + 12 + 2 * MAX_EVENTS + 4;

/// Most node evaluations one step may cost: [`Work::nodes`] ×
/// [`Work::rollouts_per_step`] (about k_max + 5 predictions) must not exceed
/// it. Four million nodes are 0.3 to 2 s of one core for the registry's models
/// (0.07 to 0.5 µs a node): a sanity bound that keeps a step finite; a
/// server's admission control, from a measured time per node, is the real limit.
pub const MAX_STEP_WORK: usize = 4_000_000;

/// A step refuses a plant time t₀ when the floating-point spacing there is no
/// longer small against its time steps:
/// ε·(1 + |t₀| + T) > `TIME_RESOLUTION` · min(dt, t_s) gives
/// [`crate::SacError::TimeResolution`]. The controller's time tolerance is
/// 4ε·(1 + |t|) (a few units in the last place), so it then stays below 0.4 %
/// of the smallest step. With 1e-3, UNIX time (t ≈ 1.8e9 s, ε·t ≈ 4e-7 s) works
/// down to 0.4 ms steps; t ≈ 1e15 s never does. At t₀ = 0 the same rule asks
/// min(dt, t_s) ≥ 2.2e-13·(1 + T) s, which [`SacConfig::validate`] checks.
pub const TIME_RESOLUTION: f64 = 1e-3;

/// Whether times up to `t_max` in magnitude resolve steps of `step` seconds
/// (see [`TIME_RESOLUTION`]).
pub(crate) fn resolves(t_max: f64, step: f64) -> bool {
    f64::EPSILON * (1.0 + t_max) <= TIME_RESOLUTION * step
}

/// Box bounds u_min ≤ u ≤ u_max on the control.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds<const M: usize> {
    /// Lower bounds (may be −∞).
    pub min: Vector<M>,
    /// Upper bounds (may be +∞).
    pub max: Vector<M>,
}

impl<const M: usize> Bounds<M> {
    /// Symmetric bounds |u_k| ≤ limit_k.
    pub fn symmetric(limit: Vector<M>) -> Self {
        Bounds {
            min: -limit,
            max: limit,
        }
    }

    /// No bounds.
    pub fn none() -> Self {
        Bounds {
            min: Vector::<M>::repeat(f64::NEG_INFINITY),
            max: Vector::<M>::repeat(f64::INFINITY),
        }
    }

    /// Clamps `u` into the box.
    #[inline]
    pub fn clamp(&self, u: &Vector<M>) -> Vector<M> {
        let mut v = *u;
        for k in 0..M {
            v[k] = v[k].clamp(self.min[k], self.max[k]);
        }
        v
    }

    /// Checks the bounds themselves and what `method` needs of them and of `r`.
    pub fn validate_for(&self, method: Saturation, r: &Matrix<M, M>) -> Result<(), ConfigError> {
        for k in 0..M {
            let (lo, hi) = (self.min[k], self.max[k]);
            if lo.is_nan() || hi.is_nan() {
                return Err(ConfigError::NotFinite { field: "bounds" });
            }
            if lo > hi {
                return Err(ConfigError::BoundsInverted {
                    index: k,
                    min: lo,
                    max: hi,
                });
            }
            let straddles = match method {
                Saturation::VectorScaling => lo < 0.0 && 0.0 < hi,
                Saturation::Elementwise | Saturation::BoxQp => lo <= 0.0 && 0.0 <= hi,
            };
            if !straddles {
                return Err(ConfigError::BoundsDoNotStraddleZero {
                    index: k,
                    min: lo,
                    max: hi,
                    method,
                });
            }
        }
        if method == Saturation::Elementwise {
            let c = r[(0, 0)];
            let scalar = (0..M).all(|i| (0..M).all(|j| if i == j { r[(i, j)] == c } else { r[(i, j)] == 0.0 }));
            if !scalar {
                return Err(ConfigError::ElementwiseNeedsScalarR);
            }
        }
        Ok(())
    }
}

/// `v ≤ cap`, false for NaN: sizes are compared in `f64` before any cast.
fn within(v: f64, cap: f64) -> bool {
    matches!(
        v.partial_cmp(&cap),
        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
    )
}

pub(crate) fn finite(field: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::NotFinite { field })
    }
}

pub(crate) fn finite_positive(field: &'static str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::NotPositive { field, value: v })
    }
}

fn negative(field: &'static str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v < 0.0 {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            field,
            value: v,
            expected: "a negative value (it sets the desired cost decrease)",
        })
    }
}
