//! Simulating a plant: the "real" system a controller acts on, integrated with its
//! own (usually finer) step under a piecewise-constant control, with guard
//! crossings located and resets applied exactly as in the predictions.
//!
//! It also integrates a performance metric ∫ (l(x) + ½ uᵀRu) dt alongside, which
//! with the paper's weights is J_pend of eq. 19.

use crate::cost::Cost;
use crate::deadline::NoDeadline;
use crate::error::SacError;
use crate::grid::{fill_plan, sort_breaks};
use crate::model::{Location, Model, Vector};
use crate::rollout::{self, Node, Options, RolloutEnd, Start};
use crate::schedule::Schedule;

/// A source of the control a plant applies: which u at time t, and where it switches.
pub trait ControlSource {
    /// Writes the control applying at `t` into `u` (zero where nothing is scheduled).
    fn control(&self, t: f64, u: &mut [f64]);
    /// Calls `f` with every switching instant in (a, b).
    fn switches(&self, a: f64, b: f64, f: &mut dyn FnMut(f64));
}

impl<const M: usize> ControlSource for Schedule<M> {
    fn control(&self, t: f64, u: &mut [f64]) {
        u.copy_from_slice(self.at(t).as_slice());
    }
    fn switches(&self, a: f64, b: f64, f: &mut dyn FnMut(f64)) {
        self.switch_times(a, b, f);
    }
}

/// The plant's settings.
#[derive(Clone, Debug)]
pub struct PlantConfig<const N: usize, const M: usize> {
    /// Integration step (RK4), in seconds.
    pub dt: f64,
    /// The metric integrated along the way (eq. 19 with the paper's weights).
    pub metric: Cost<N, M>,
    /// Most guard crossings one `advance` may take before it reports Zeno.
    pub max_events: usize,
}

/// A simulated plant.
#[derive(Clone, Debug)]
pub struct Plant<P, const N: usize, const M: usize> {
    model: P,
    config: PlantConfig<N, M>,
    t: f64,
    q: Location,
    x: Vector<N>,
    metric: f64,
    nodes: Vec<Node<N, M>>,
    plan: Vec<f64>,
    breaks: Vec<f64>,
}

impl<P: Model<N, M>, const N: usize, const M: usize> Plant<P, N, M> {
    /// A plant at state `x` in location `q` at time `t`.
    pub fn new(model: P, mut config: PlantConfig<N, M>, t: f64, x: Vector<N>, q: Location) -> Self {
        config.metric.prepare();
        Plant {
            model,
            config,
            t,
            q,
            x,
            metric: 0.0,
            nodes: Vec::new(),
            plan: Vec::new(),
            breaks: Vec::new(),
        }
    }

    /// Current time.
    pub fn time(&self) -> f64 {
        self.t
    }
    /// Current state.
    pub fn state(&self) -> &Vector<N> {
        &self.x
    }
    /// Current location.
    pub fn location(&self) -> Location {
        self.q
    }
    /// The metric integrated so far.
    pub fn metric(&self) -> f64 {
        self.metric
    }
    /// The model.
    pub fn model(&self) -> &P {
        &self.model
    }
    /// The substeps (and event nodes) of the last `advance`.
    pub fn last_nodes(&self) -> &[Node<N, M>] {
        &self.nodes
    }

    /// Moves the plant to a new state (e.g. a disturbance, or a restart).
    pub fn set_state(&mut self, t: f64, x: Vector<N>, q: Location) {
        self.t = t;
        self.x = x;
        self.q = q;
    }

    /// Integrates to `t_end` under `control`.
    pub fn advance(&mut self, t_end: f64, control: &dyn ControlSource) -> Result<RolloutEnd, SacError> {
        if t_end.is_nan() || t_end <= self.t {
            return Ok(RolloutEnd::default());
        }
        self.config.metric.reference.hold(self.t, &self.x);
        self.breaks.clear();
        let breaks = &mut self.breaks;
        control.switches(self.t, t_end, &mut |t| breaks.push(t));
        sort_breaks(&mut self.breaks);
        fill_plan(&mut self.plan, self.t, self.config.dt, self.t, t_end, &self.breaks);
        let opts = Options {
            control_cost: true,
            max_events: self.config.max_events,
            event_tol: 1e-12,
            jacobians: false,
            budget: f64::INFINITY,
            record: true,
        };
        let start = Start {
            t: self.t,
            q: self.q,
            x: self.x,
            cost: self.metric,
        };
        let ctl = |t: f64| {
            let mut u = Vector::<M>::zeros();
            control.control(t, u.as_mut_slice());
            u
        };
        let end = rollout::rollout(
            &self.model,
            &self.config.metric,
            &self.plan,
            start,
            ctl,
            opts,
            &mut self.nodes,
            &NoDeadline,
        );
        let end = crate::deadline::unbounded(end)?;
        let last = self.nodes[self.nodes.len() - 1];
        self.t = t_end;
        self.x = last.x;
        self.q = last.q;
        self.metric = last.cost;
        Ok(end)
    }
}
