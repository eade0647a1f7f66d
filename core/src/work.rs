//! What a configuration costs: the sizes of a controller's buffers and an upper
//! bound on the work of one step, both computed from the configuration alone
//! (in `f64`, checked against their caps before any cast, so no parameter can
//! overflow a size).

use crate::config::{MAX_EVENTS, MAX_GRID_NODES, MAX_SCHEDULE, SacConfig, TimeSearch};

/// The cost of a controller, for admission control by a host of many sessions.
///
/// `nodes × rollouts_per_step` bounds the node evaluations of one step, in
/// units of one node of a nominal prediction without Jacobians (one RK4 step:
/// four dynamics and four running-cost evaluations, the node's g and h). A
/// server that measures the time of one such node (e.g. [`crate::Sac::predict`]
/// divided by its node count) multiplies to bound a step's compute time.
/// A guard crossing counts as the two nodes it occupies; its root finding
/// (about 7 to 12 RK4 state evaluations for the registry's models) is part of
/// the per-node time measured on a hybrid model's own predictions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Work {
    /// Capacity of one prediction, in nodes: the uniform grid
    /// (⌈T/dt⌉ + 1), every break a prediction may add (two per schedule entry,
    /// t₀ + t_calc and an action's edges, with slack) and two nodes per event
    /// of the event budget. No prediction of this controller has more.
    pub nodes: usize,
    /// Upper bound on the prediction-equivalents (of `nodes` nodes each) one
    /// step costs: the nominal rollout with Jacobians
    /// ([`NOMINAL_WEIGHT`]), the adjoint with u₂* at every node
    /// ([`ADJOINT_WEIGHT`]), one full prediction per line-search trial
    /// k = 0, …, k_max (a trial re-simulates from the action's start, at most the
    /// whole horizon), and, with the time search on, its node scan
    /// ([`SCAN_WEIGHT`]) plus its golden-section refinement (14 interpolated
    /// evaluations, each at most one node: 14 / `nodes`).
    pub rollouts_per_step: f64,
    /// Estimate of the controller's heap, in bytes: the capacities of its node,
    /// plan, break and waiting-cost buffers and of its schedule times their
    /// element sizes, its barriers and sampled reference, and the controller
    /// value itself. Closures behind `Arc`s (paths, penalties) are not counted.
    pub memory_bytes: usize,
}

/// Prediction-equivalents of the nominal rollout with Jacobians: D_x f at every
/// node costs at most as much as the RK4 step itself for the registry's models.
pub const NOMINAL_WEIGHT: f64 = 2.0;
/// Prediction-equivalents of the adjoint (RK4 backward with a Jacobian at each
/// midpoint and three cost gradients per node) and of u₂* at every node.
/// Measured with the nominal rollout, the pair costs 1.1 (pendubot) to 3.3
/// (bouncing mass, whose dynamics are so cheap that the per-node bookkeeping
/// dominates) bare predictions; 2 + 2 bounds them all.
pub const ADJOINT_WEIGHT: f64 = 2.0;
/// Prediction-equivalents of the time search's scan of the nodes (‖u₂*‖ and a
/// table look-up per node).
pub const SCAN_WEIGHT: f64 = 0.25;
/// Interpolated evaluations of the time search's refinement: two, then one per
/// golden-section iteration (at most 12).
pub const REFINE_EVALS: usize = 14;

/// Buffer sizes of a controller, all bounded by the caps of [`crate::config`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Layout {
    /// Schedule entries kept alive at once.
    pub schedule: usize,
    /// Breaks a prediction may add.
    pub breaks: usize,
    /// Planned nodes (uniform grid plus breaks).
    pub plan: usize,
    /// Nodes of one prediction (plan plus two per event).
    pub nodes: usize,
    /// Entries of the waiting-cost table (0 without the time search).
    pub wait: usize,
}

/// ⌈T/dt⌉ + 1 in `f64` (+∞ when the ratio overflows), before any cast.
pub(crate) fn grid_nodes_f64(c: &SacConfig) -> f64 {
    (c.horizon / c.dt).ceil() + 1.0
}

/// Schedule entries a configuration keeps alive: the samples in
/// T + Δt_init + t_calc + t_s, plus 4, in `f64`.
pub(crate) fn schedule_f64(c: &SacConfig) -> f64 {
    let span = c.horizon + c.line_search.dt_init + c.t_calc + c.sample_time;
    (span / c.sample_time).ceil() + 4.0
}

/// The buffer sizes of a configuration that passed [`SacConfig::validate`]
/// (its sizes are then within their caps; out-of-range values are clamped to
/// the caps here so this can never overflow, whatever it is given).
pub(crate) fn layout(c: &SacConfig) -> Layout {
    let grid = to_size(grid_nodes_f64(c), MAX_GRID_NODES);
    let schedule = to_size(schedule_f64(c), MAX_SCHEDULE).max(4);
    let breaks = 2 * schedule + 8;
    let plan = grid + breaks + 4;
    let nodes = plan + 2 * c.max_events.min(MAX_EVENTS) + 4;
    let wait = match c.time_search {
        TimeSearch::On { .. } => grid + 2,
        TimeSearch::Off => 0,
    };
    Layout {
        schedule,
        breaks,
        plan,
        nodes,
        wait,
    }
}

/// Prediction-equivalents per step (see [`Work::rollouts_per_step`]) for a
/// prediction of `nodes` nodes.
pub(crate) fn rollouts_per_step(c: &SacConfig, nodes: usize) -> f64 {
    let trials = f64::from(c.line_search.k_max) + 1.0;
    let search = match c.time_search {
        TimeSearch::On { refine, .. } => {
            SCAN_WEIGHT
                + if refine {
                    REFINE_EVALS as f64 / nodes.max(1) as f64
                } else {
                    0.0
                }
        }
        TimeSearch::Off => 0.0,
    };
    NOMINAL_WEIGHT + ADJOINT_WEIGHT + trials + search
}

/// `v` as a size, clamped to [0, cap] in `f64` first (NaN gives `cap`).
fn to_size(v: f64, cap: usize) -> usize {
    if v.is_nan() || v > cap as f64 {
        cap
    } else if v < 0.0 {
        0
    } else {
        v as usize
    }
}
