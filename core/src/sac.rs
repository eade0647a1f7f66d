//! The controller: one call of [`Sac::step`] is one pass of Algorithm 1's loop.

use crate::adjoint;
use crate::config::{ApplyWindow, Bounds, Fallback, SacConfig, TimeSearch};
use crate::cost::{Cost, Reference};
use crate::deadline::{Deadline, Halt, NoDeadline, SCAN_CHECK, unbounded};
use crate::error::{ConfigError, SacError};
use crate::grid::{fill_plan, sort_breaks};
use crate::model::{Location, Matrix, Model, Vector};
use crate::rollout::{self, NO_EVENT, Node, Options, RolloutEnd, Start};
use crate::saturation::saturate;
use crate::schedule::Schedule;
use crate::terminal::TerminalController;
use crate::work::{self, Work};

/// What the controller controls: the model, the cost, the bounds and an optional
/// terminal controller.
#[derive(Clone, Debug)]
pub struct Problem<P, const N: usize, const M: usize> {
    /// The dynamics.
    pub model: P,
    /// The tracking cost and control metric.
    pub cost: Cost<N, M>,
    /// Control bounds.
    pub bounds: Bounds<M>,
    /// Linear feedback that takes over near the goal, if any.
    pub terminal: Option<TerminalController<N, M>>,
}

impl<P, const N: usize, const M: usize> Problem<P, N, M> {
    /// Checks the cost, the bounds against `config`'s saturation method, and the
    /// terminal controller.
    pub fn validate(&self, config: &SacConfig) -> Result<(), ConfigError> {
        let c = &self.cost;
        check_psd("Q", &c.q)?;
        check_psd("P1", &c.p1)?;
        if c.r.iter().any(|v| !v.is_finite()) {
            return Err(ConfigError::NotFinite { field: "R" });
        }
        if (c.r - c.r.transpose()).abs().max() > 1e-12 * c.r.abs().max() {
            return Err(ConfigError::RNotSymmetric);
        }
        if c.r.cholesky().is_none() {
            return Err(ConfigError::RNotPositiveDefinite);
        }
        if c.barriers.len() > crate::config::MAX_BARRIERS {
            return Err(ConfigError::OutOfRange {
                field: "barriers",
                value: c.barriers.len() as f64,
                expected: "at most 64 barrier terms (each is evaluated at every RK4 stage)",
            });
        }
        for (i, b) in c.barriers.iter().enumerate() {
            if b.index >= N || b.of_state >= N {
                return Err(ConfigError::BadBarrier {
                    index: i,
                    reason: "state index out of range",
                });
            }
            if !(b.scale.is_finite() && b.scale != 0.0 && b.center.is_finite()) {
                return Err(ConfigError::BadBarrier {
                    index: i,
                    reason: "scale must be finite and non-zero",
                });
            }
            if b.power < 2 || b.power % 2 != 0 || b.power > 32 {
                return Err(ConfigError::BadBarrier {
                    index: i,
                    reason: "power must be even, 2 to 32",
                });
            }
        }
        match &c.reference {
            Reference::Constant(x) => {
                if x.iter().any(|v| !v.is_finite()) {
                    return Err(ConfigError::NotFinite { field: "goal" });
                }
            }
            Reference::Samples(s) => {
                if s.len() > crate::config::MAX_REFERENCE_SAMPLES {
                    return Err(ConfigError::OutOfRange {
                        field: "reference.samples",
                        value: s.len() as f64,
                        expected: "at most 100000 reference samples",
                    });
                }
                let ok = !s.is_empty()
                    && s.windows(2).all(|w| w[1].0 > w[0].0)
                    && s.iter().all(|(t, x)| t.is_finite() && x.iter().all(|v| v.is_finite()));
                if !ok {
                    return Err(ConfigError::BadReference);
                }
            }
            Reference::Function(_) | Reference::OfState(_) | Reference::Held { .. } => {}
        }
        self.bounds.validate_for(config.saturation, &c.r)?;
        if let Some(t) = &self.terminal {
            t.validate()?;
        }
        Ok(())
    }
}

fn check_psd<const N: usize>(field: &'static str, m: &Matrix<N, N>) -> Result<(), ConfigError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(ConfigError::NotFinite { field });
    }
    let scale = m.abs().max().max(1e-300);
    if (m - m.transpose()).abs().max() > 1e-12 * scale {
        return Err(ConfigError::WeightNotPsd { field });
    }
    let eig = nalgebra::DMatrix::from_column_slice(N, N, m.as_slice()).symmetric_eigenvalues();
    if eig.iter().any(|&l| l < -1e-10 * scale) {
        return Err(ConfigError::WeightNotPsd { field });
    }
    Ok(())
}

/// An action (Def. 1): the value u applied on [τ − λ/2, τ + λ/2].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Action<const M: usize> {
    /// The control value.
    pub u: Vector<M>,
    /// The application time τ (centre of the window).
    pub tau: f64,
    /// The duration λ.
    pub lambda: f64,
}

impl<const M: usize> Action<M> {
    /// First instant of the window.
    pub fn start(&self) -> f64 {
        self.tau - 0.5 * self.lambda
    }
    /// End of the window.
    pub fn end(&self) -> f64 {
        self.tau + 0.5 * self.lambda
    }
    fn from_window(u: Vector<M>, start: f64, end: f64) -> Self {
        Action {
            u,
            tau: 0.5 * (start + end),
            lambda: end - start,
        }
    }
}

/// What a step decided.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StepStatus {
    /// An improving action was found and (part of) it enters the schedule.
    Applied,
    /// The time search chose to wait (Sec. II-B): with the applied window cut
    /// to the sample, the durations the line search had left to try all start
    /// after this sample's end, so none could commit anything and the search
    /// stopped there. Nothing is applied now; `searched` is `None`.
    Deferred,
    /// The line search found no duration that lowers the cost enough.
    NoImprovement,
    /// The saturated action has dJ₁/dλ⁺ ≥ 0 at τ (e.g. Γ = 0): nothing can help.
    NoDescent,
    /// The terminal controller is engaged and produced the action.
    Terminal,
    /// The step's deadline passed before it finished ([`Sac::step_until`]):
    /// nothing was committed and the schedule is unchanged, so a plant keeps
    /// applying what it already has. `j_init` is NaN if the nominal prediction
    /// itself was interrupted.
    Timeout,
}

impl StepStatus {
    /// The snake_case name: the wire's action status names (`"applied"`,
    /// `"deferred"`, `"no_improvement"`, `"no_descent"`, `"terminal"`), and
    /// `"timeout"`.
    pub fn name(self) -> &'static str {
        match self {
            StepStatus::Applied => "applied",
            StepStatus::Deferred => "deferred",
            StepStatus::NoImprovement => "no_improvement",
            StepStatus::NoDescent => "no_descent",
            StepStatus::Terminal => "terminal",
            StepStatus::Timeout => "timeout",
        }
    }

    /// Whether this step put a new action in the schedule (never for
    /// [`StepStatus::Timeout`]).
    pub fn applied(self) -> bool {
        matches!(self, StepStatus::Applied | StepStatus::Terminal)
    }
}

/// The result of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome<const M: usize> {
    /// What happened.
    pub status: StepStatus,
    /// The action committed to the schedule this step, if any.
    pub applied: Option<Action<M>>,
    /// The action the line search accepted (before cutting it to the sample):
    /// of durations that commit the same slice, the first it tried.
    pub searched: Option<Action<M>>,
    /// J₁ of the nominal prediction (NaN when the terminal controller acted).
    pub j_init: f64,
    /// J₁ predicted with the accepted action (J₁,init when none was accepted).
    pub j_pred: f64,
    /// dJ₁/dλ⁺ of the saturated action at τ (eq. 4).
    pub dj_dlambda: f64,
    /// τ: the application time chosen by eq. 17 (t₀ + t_calc with the time
    /// search off); the action's window is fitted around it, then moved to
    /// start no earlier than t₀ + t_calc. NaN when no τ was chosen (the
    /// terminal controller, or a step that stopped before).
    pub tau: f64,
    /// α_d used this step.
    pub alpha: f64,
    /// Durations tried by the line search.
    pub iterations: u32,
    /// Events in the nominal prediction (hybrid models).
    pub prediction: RolloutEnd,
}

impl<const M: usize> StepOutcome<M> {
    fn empty(status: StepStatus) -> Self {
        StepOutcome {
            status,
            applied: None,
            searched: None,
            j_init: f64::NAN,
            j_pred: f64::NAN,
            dj_dlambda: 0.0,
            tau: f64::NAN,
            alpha: 0.0,
            iterations: 0,
            prediction: RolloutEnd::default(),
        }
    }
}

/// Buffers sized once at construction so a step never allocates.
#[derive(Clone, Debug)]
struct Workspace<const N: usize, const M: usize> {
    /// (k·dt)^β for the time search's waiting cost on uniform nodes.
    wait: Vec<f64>,
    nominal: Vec<Node<N, M>>,
    trial: Vec<Node<N, M>>,
    plan: Vec<f64>,
    breaks: Vec<f64>,
}

impl<const N: usize, const M: usize> Workspace<N, M> {
    /// Buffers for a validated configuration (sizes from [`work::layout`],
    /// within the caps of [`crate::config`]).
    fn new(config: &SacConfig, layout: &work::Layout) -> Self {
        let wait = match config.time_search {
            TimeSearch::On { beta, .. } => (0..layout.wait).map(|k| (k as f64 * config.dt).powf(beta)).collect(),
            TimeSearch::Off => Vec::new(),
        };
        Workspace {
            wait,
            nominal: Vec::with_capacity(layout.nodes),
            trial: Vec::with_capacity(layout.nodes),
            plan: Vec::with_capacity(layout.plan),
            breaks: Vec::with_capacity(layout.breaks),
        }
    }

    fn heap_bytes(&self) -> usize {
        let node = size_of::<Node<N, M>>();
        let f = size_of::<f64>();
        (self.nominal.capacity() + self.trial.capacity()) * node
            + (self.wait.capacity() + self.plan.capacity() + self.breaks.capacity()) * f
    }
}

/// The relative tolerance on times: a few units in the last place of t, so it
/// stays far below any time step wherever [`Sac::step`] accepts t (see
/// [`crate::config::TIME_RESOLUTION`]).
#[inline]
pub(crate) fn time_tol(t: f64) -> f64 {
    4.0 * f64::EPSILON * (1.0 + t.abs())
}

/// A Sequential Action Controller for a model with N states and M controls.
///
/// It owns its schedule of committed actions, which is the nominal control u₁ of
/// the following steps. It reads no clock: time is the plant's, passed to `step`.
#[derive(Clone, Debug)]
pub struct Sac<P, const N: usize, const M: usize> {
    problem: Problem<P, N, M>,
    config: SacConfig,
    r_inv: Matrix<M, M>,
    schedule: Schedule<M>,
    ws: Workspace<N, M>,
    terminal_engaged: bool,
    /// Search durations strictly in order, as Algorithm 1 lists them: the
    /// reference the reordered search is tested against.
    #[cfg(test)]
    in_order: bool,
}

impl<P, const N: usize, const M: usize> Sac<P, N, M>
where
    P: Model<N, M>,
{
    /// Builds a controller after validating the problem and the configuration.
    pub fn new(mut problem: Problem<P, N, M>, config: SacConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        problem.validate(&config)?;
        problem.cost.prepare();
        let r_inv = problem
            .cost
            .r
            .cholesky()
            .ok_or(ConfigError::RNotPositiveDefinite)?
            .inverse();
        let layout = work::layout(&config);
        Ok(Sac {
            problem,
            config,
            r_inv,
            schedule: Schedule::with_capacity(layout.schedule),
            ws: Workspace::new(&config, &layout),
            terminal_engaged: false,
            #[cfg(test)]
            in_order: false,
        })
    }

    /// Replaces the problem and configuration between steps, keeping the committed
    /// schedule, so a live session can be retuned without dropping a step.
    pub fn reconfigure(&mut self, mut problem: Problem<P, N, M>, config: SacConfig) -> Result<(), ConfigError> {
        config.validate()?;
        problem.validate(&config)?;
        problem.cost.prepare();
        self.r_inv = problem
            .cost
            .r
            .cholesky()
            .ok_or(ConfigError::RNotPositiveDefinite)?
            .inverse();
        let layout = work::layout(&config);
        let mut schedule = Schedule::with_capacity(layout.schedule);
        for e in self.schedule.entries() {
            schedule.insert(e.start, e.end, e.u);
        }
        self.schedule = schedule;
        self.ws = Workspace::new(&config, &layout);
        self.problem = problem;
        self.config = config;
        Ok(())
    }

    /// Changes t_calc between steps, without reallocating: the rest of the
    /// configuration stays. A server raises it above its measured latency.
    pub fn set_t_calc(&mut self, t_calc: f64) -> Result<(), ConfigError> {
        let mut c = self.config;
        c.t_calc = t_calc;
        c.validate()?;
        self.config = c;
        Ok(())
    }

    /// The problem being controlled.
    pub fn problem(&self) -> &Problem<P, N, M> {
        &self.problem
    }

    /// The configuration.
    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    /// What this controller costs: prediction capacity, a bound on one step's
    /// work and its heap (see [`Work`]).
    pub fn work(&self) -> Work {
        let nodes = self.ws.nominal.capacity();
        let cost = &self.problem.cost;
        let reference = match &cost.reference {
            Reference::Samples(s) => size_of_val::<[(f64, Vector<N>)]>(s) + 16,
            _ => 0,
        };
        Work {
            nodes,
            rollouts_per_step: work::rollouts_per_step(&self.config, nodes),
            memory_bytes: size_of::<Self>()
                + self.ws.heap_bytes()
                + self.schedule.heap_bytes()
                + cost.barriers.capacity() * size_of::<crate::cost::Barrier>()
                + reference,
        }
    }

    /// The committed actions: what the plant should apply, and u₁ of later steps.
    pub fn schedule(&self) -> &Schedule<M> {
        &self.schedule
    }

    /// Mutable access to the schedule (to seed it, or to mirror a remote plant's).
    pub fn schedule_mut(&mut self) -> &mut Schedule<M> {
        &mut self.schedule
    }

    /// Whether the terminal controller is engaged.
    pub fn terminal_engaged(&self) -> bool {
        self.terminal_engaged
    }

    /// The last step's nominal prediction with ρ, u₂* and dJ₁/dλ⁺ at every node.
    pub fn nominal(&self) -> &[Node<N, M>] {
        &self.ws.nominal
    }

    /// The prediction of the last [`Sac::cost_with_action`] (line-search trials
    /// keep only their last node).
    pub fn trial(&self) -> &[Node<N, M>] {
        &self.ws.trial
    }

    /// Forgets the schedule and the terminal controller's state.
    pub fn reset(&mut self) {
        self.schedule.clear();
        self.terminal_engaged = false;
    }

    /// One step of Algorithm 1 from the smooth state x₀ at plant time t₀.
    pub fn step(&mut self, t0: f64, x0: &Vector<N>) -> Result<StepOutcome<M>, SacError> {
        self.step_until(t0, x0, 0, &NoDeadline)
    }

    /// One step of Algorithm 1 from state x₀ in location q₀ at plant time t₀.
    pub fn step_at(&mut self, t0: f64, x0: &Vector<N>, q0: Location) -> Result<StepOutcome<M>, SacError> {
        self.step_until(t0, x0, q0, &NoDeadline)
    }

    /// [`Sac::step_at`] that gives up once `deadline` has passed. The deadline is
    /// asked every 256 nodes of a rollout or of the adjoint, before each
    /// line-search trial and every 1024 nodes of the time search; when it has
    /// passed the step returns `Ok` with [`StepStatus::Timeout`] and the schedule
    /// exactly as it was (not even pruned). The controller reads no clock:
    /// the caller decides what "too late" means. With [`NoDeadline`] this is
    /// `step_at`, bit for bit.
    pub fn step_until(
        &mut self,
        t0: f64,
        x0: &Vector<N>,
        q0: Location,
        deadline: &dyn Deadline,
    ) -> Result<StepOutcome<M>, SacError> {
        self.check_input(t0, x0, q0)?;
        let mut out = StepOutcome::empty(StepStatus::NoDescent);
        match self.step_inner(t0, x0, q0, &mut out, deadline) {
            Ok(()) => {
                // Expired entries play no part in a prediction from t₀; they are
                // dropped only when the step completes (before its insert, if it
                // commits), so a timeout changes nothing.
                if !out.status.applied() {
                    self.schedule.prune_before(t0);
                }
                Ok(out)
            }
            Err(Halt::Deadline) => {
                out.status = StepStatus::Timeout;
                out.applied = None;
                out.searched = None;
                Ok(out)
            }
            Err(Halt::Failed(e)) => Err(e),
        }
    }

    /// The step after its input checks; fills `out` as it goes, so a timeout
    /// still reports what was computed. Commits only at the end.
    fn step_inner(
        &mut self,
        t0: f64,
        x0: &Vector<N>,
        q0: Location,
        out: &mut StepOutcome<M>,
        deadline: &dyn Deadline,
    ) -> Result<(), Halt> {
        self.problem.cost.reference.hold(t0, x0);
        let cfg = self.config;
        let tf = t0 + cfg.horizon;
        let t_act = t0 + cfg.t_calc;

        if let Some(tc) = &self.problem.terminal {
            let e = self.problem.cost.error(t0, x0);
            let region = if self.terminal_engaged { &tc.exit } else { &tc.enter };
            self.terminal_engaged = TerminalController::<N, M>::inside(region, &e);
            if self.terminal_engaged {
                let u = self.problem.bounds.clamp(&tc.control(&e));
                let action = Action::from_window(u, t_act, t_act + cfg.sample_time);
                self.schedule.prune_before(t0);
                self.schedule.insert(action.start(), action.end(), u);
                *out = StepOutcome::empty(StepStatus::Terminal);
                out.applied = Some(action);
                return Ok(());
            }
        }

        // Simulate (x, ρ) from f₁ over [t₀, t_f], compute J₁,init, α_d and u₂*.
        let (j_init, prediction) = self.nominal_cost(t0, x0, q0, deadline)?;
        let alpha = cfg.alpha.value(j_init);
        (out.j_init, out.j_pred, out.alpha, out.prediction) = (j_init, j_init, alpha, prediction);
        self.insertion_gradients(alpha, deadline)?;

        // The application time τ > t₀ + t_calc, and u₂*(τ).
        let at = match cfg.time_search {
            TimeSearch::Off => self.eval_at_node(self.node_at(t_act)),
            TimeSearch::On { beta, refine } => self.search_time(t0, t_act, tf, alpha, beta, refine, deadline)?,
        };

        out.tau = at.t;

        // Saturate u₂*(τ).
        let p = &self.problem;
        let u = saturate(cfg.saturation, &at.u2, &at.gamma, &at.u1, alpha, &p.cost.r, &p.bounds);
        let dj_dlambda = at.gamma.dot(&(u - at.u1));
        out.dj_dlambda = dj_dlambda;
        // NaN counts as no descent.
        if dj_dlambda.is_nan() || dj_dlambda >= 0.0 {
            return Ok(());
        }

        // Line search on the duration λ, then commit.
        #[cfg(test)]
        if self.in_order {
            return self.line_search_in_order(t0, t_act, tf, at.t, &u, out, deadline);
        }
        self.line_search(t0, t_act, tf, at.t, &u, out, deadline)
    }

    /// The line search of Algorithm 1: λₖ = ωᵏ Δt_init, k = 0, …, k_max, until
    /// J₁,new − J₁,init < ΔJ_min; the last trial may stand if it does not raise
    /// the cost (the fallback). Commits the accepted action's slice.
    ///
    /// With the applied window cut to the sample, consecutive durations often
    /// commit the very same slice (each window starts at t₀ + t_calc and
    /// outlasts the sample), so whichever of such a run is accepted, the
    /// schedule gets the same action. A run is tried from the shortest
    /// duration whose first-order decrease λ·dJ₁/dλ⁺ meets the threshold,
    /// which is accepted sooner than the longest (whose prediction strays
    /// furthest from what is applied), then the longer ones, then the rest.
    /// The committed action is Algorithm 1's bit for bit; only which λ of the
    /// run is reported (`searched`, `j_pred`, `iterations`) can differ.
    #[allow(clippy::too_many_arguments)]
    fn line_search(
        &mut self,
        t0: f64,
        t_act: f64,
        tf: f64,
        tau: f64,
        u: &Vector<M>,
        out: &mut StepOutcome<M>,
        deadline: &dyn Deadline,
    ) -> Result<(), Halt> {
        let cfg = self.config;
        let ls = cfg.line_search;
        let j_init = out.j_init;
        let threshold = ls.dj_min + ls.dj_min_frac * j_init;
        let sample_end = t_act + cfg.sample_time;
        let last = ls.k_max as usize;
        let fallback = ls.fallback == Fallback::LastIfNoWorse;
        // λ by repeated products, as Algorithm 1 writes it (bit for bit).
        let (mut windows, mut lambdas) = ([(0.0, 0.0); MAX_TRIALS], [0.0; MAX_TRIALS]);
        let mut lambda = ls.dt_init;
        for k in 0..=last {
            (windows[k], lambdas[k]) = (fit_window(tau, lambda, t_act, tf), lambda);
            lambda *= ls.omega;
        }
        let slice = |(s, e): (f64, f64)| match cfg.apply {
            ApplyWindow::Sample => (s, e.min(sample_end)),
            ApplyWindow::Full => (s, e),
        };
        let mut first = 0;
        while first <= last {
            // A window starting after the sample commits nothing whether
            // accepted or not, and every shorter one starts no earlier
            // (`fit_window`): the rest of the search cannot change the schedule.
            if cfg.apply == ApplyWindow::Sample && windows[first].0 >= sample_end {
                out.status = StepStatus::Deferred;
                return Ok(());
            }
            let cut = slice(windows[first]);
            let end = (first + 1..=last)
                .find(|&k| slice(windows[k]) != cut)
                .unwrap_or(last + 1);
            // The shortest duration whose first-order decrease, λ dJ₁/dλ⁺,
            // meets the threshold leads, then the longer ones, then the rest.
            let dj = out.dj_dlambda;
            let lead = (first..end)
                .rev()
                .find(|&k| dj * lambdas[k] < threshold)
                .unwrap_or(first);
            let mut last_cost = f64::INFINITY;
            for k in (first..=lead).rev().chain(lead + 1..end) {
                if deadline.passed() {
                    return Err(Halt::Deadline);
                }
                // A trial is cut once its cost passes what could still be accepted.
                let budget = if k == last && fallback {
                    j_init
                } else {
                    j_init + threshold
                };
                let (s, e) = windows[k];
                let j_new = self.trial_cost(t0, t_act, tf, s, e, u, budget, false, deadline)?;
                out.iterations += 1;
                if j_new - j_init < threshold {
                    self.commit(windows[k], cut, j_new, u, t0, out);
                    return Ok(());
                }
                if k == last {
                    last_cost = j_new;
                }
            }
            if end > last && fallback && last_cost <= j_init {
                self.commit(windows[last], cut, last_cost, u, t0, out);
                return Ok(());
            }
            first = end;
        }
        out.status = StepStatus::NoImprovement;
        Ok(())
    }

    /// Puts the slice [a, b) of the accepted window [s, e) in the schedule.
    fn commit(
        &mut self,
        (s, e): (f64, f64),
        (a, b): (f64, f64),
        j_new: f64,
        u: &Vector<M>,
        t0: f64,
        out: &mut StepOutcome<M>,
    ) {
        // Not empty: s < e, and with `Sample` s is before the sample's end.
        debug_assert!(b > a, "empty window [{a}, {b})");
        out.j_pred = j_new;
        out.searched = Some(Action::from_window(*u, s, e));
        // The schedule holds exactly the window a client rebuilds from
        // (u, τ, λ), so remote and local plants switch at the same instants.
        let action = Action::from_window(*u, a, b);
        self.schedule.prune_before(t0);
        self.schedule.insert(action.start(), action.end(), *u);
        out.applied = Some(action);
        out.status = StepStatus::Applied;
    }

    /// Algorithm 1 up to Theorem 1, without choosing or committing an action:
    /// simulates the nominal trajectory, integrates ρ, and fills u₂*(t) and
    /// dJ₁/dλ⁺(t) at every node of [`Sac::nominal`]. Returns (J₁,init, α_d).
    /// The schedule is not changed.
    pub fn sensitivity(&mut self, t0: f64, x0: &Vector<N>, q0: Location) -> Result<(f64, f64), SacError> {
        self.check_input(t0, x0, q0)?;
        self.schedule.prune_before(t0);
        let (j, _) = unbounded(self.nominal_cost(t0, x0, q0, &NoDeadline))?;
        let a = self.config.alpha.value(j);
        unbounded(self.insertion_gradients(a, &NoDeadline))?;
        Ok((j, a))
    }

    /// The nominal prediction with Jacobians and its J₁,init.
    fn nominal_cost(
        &mut self,
        t0: f64,
        x0: &Vector<N>,
        q0: Location,
        deadline: &dyn Deadline,
    ) -> Result<(f64, RolloutEnd), Halt> {
        let prediction = self.predict_nominal(t0, x0, q0, true, deadline)?;
        let last = &self.ws.nominal[self.ws.nominal.len() - 1];
        let j_init = last.cost + self.problem.cost.terminal(last.t, &last.x);
        Ok((j_init, prediction))
    }

    /// The adjoint on the nominal prediction, then u₂* and dJ₁/dλ⁺ at its nodes.
    fn insertion_gradients(&mut self, alpha: f64, deadline: &dyn Deadline) -> Result<(), Halt> {
        adjoint::integrate(
            &self.problem.model,
            &self.problem.cost,
            self.config.adjoint,
            &mut self.ws.nominal,
            deadline,
        )?;
        // u₂* from (x, ρ) by Theorem 1, with the mode insertion gradient of each.
        for n in self.ws.nominal.iter_mut() {
            let gamma = n.h.tr_mul(&n.rho);
            n.u2 = u2_star(&self.r_inv, &gamma, &n.u, alpha);
            n.mig = gamma.dot(&(n.u2 - n.u));
        }
        Ok(())
    }

    /// The nominal prediction alone (J₁,init), with no adjoint or search: the
    /// "bare rollout" a step is benchmarked against.
    pub fn predict(&mut self, t0: f64, x0: &Vector<N>, q0: Location) -> Result<f64, SacError> {
        self.check_input(t0, x0, q0)?;
        unbounded(self.predict_nominal(t0, x0, q0, false, &NoDeadline))?;
        let last = &self.ws.nominal[self.ws.nominal.len() - 1];
        Ok(last.cost + self.problem.cost.terminal(last.t, &last.x))
    }

    /// J₁ of the last nominal prediction with `u` applied on [s, e) instead of the
    /// schedule (the line search's evaluation, exposed for analysis and tests).
    /// Call after [`Sac::sensitivity`] or [`Sac::predict`]; s and e must lie in
    /// its horizon.
    pub fn cost_with_action(&mut self, s: f64, e: f64, u: &Vector<M>) -> Result<f64, SacError> {
        let t0 = self.ws.nominal[0].t;
        let tf = self.ws.nominal[self.ws.nominal.len() - 1].t;
        unbounded(self.trial_cost(
            t0,
            t0 + self.config.t_calc,
            tf,
            s,
            e,
            u,
            f64::INFINITY,
            true,
            &NoDeadline,
        ))
    }

    fn check_input(&self, t0: f64, x0: &Vector<N>, q0: Location) -> Result<(), SacError> {
        if !t0.is_finite() {
            return Err(SacError::NonFiniteTime);
        }
        // Past this the spacing of f64 near t₀ is a visible fraction of a step.
        let step = self.config.dt.min(self.config.sample_time);
        if !crate::config::resolves(t0.abs() + self.config.horizon, step) {
            return Err(SacError::TimeResolution { t: t0, dt: step });
        }
        if let Some(index) = x0.iter().position(|v| !v.is_finite()) {
            return Err(SacError::NonFiniteState { index });
        }
        if q0 as usize >= self.problem.model.locations() {
            return Err(SacError::UnknownLocation(q0));
        }
        Ok(())
    }

    fn options(&self, jacobians: bool) -> Options {
        Options {
            control_cost: false,
            max_events: self.config.max_events,
            event_tol: 1e-12,
            jacobians,
            budget: f64::INFINITY,
            record: true,
        }
    }

    /// The nominal rollout; `jacobians` when the adjoint follows.
    fn predict_nominal(
        &mut self,
        t0: f64,
        x0: &Vector<N>,
        q0: Location,
        jacobians: bool,
        deadline: &dyn Deadline,
    ) -> Result<RolloutEnd, Halt> {
        // A held goal is a function of this sampling instant only.
        self.problem.cost.reference.hold(t0, x0);
        let cfg = self.config;
        let tf = t0 + cfg.horizon;
        let opts = self.options(jacobians);
        let ws = &mut self.ws;
        ws.breaks.clear();
        if cfg.t_calc > 0.0 {
            ws.breaks.push(t0 + cfg.t_calc);
        }
        self.schedule.switch_times(t0, tf, |t| ws.breaks.push(t));
        sort_breaks(&mut ws.breaks);
        fill_plan(&mut ws.plan, t0, cfg.dt, t0, tf, &ws.breaks);
        let start = Start {
            t: t0,
            q: q0,
            x: *x0,
            cost: 0.0,
        };
        let schedule = &self.schedule;
        let p = &self.problem;
        rollout::rollout(
            &p.model,
            &p.cost,
            &ws.plan,
            start,
            |t| schedule.at(t),
            opts,
            &mut ws.nominal,
            deadline,
        )
    }

    /// J₁ with `u` applied on [s, e) and the schedule elsewhere, re-simulating only
    /// from the last nominal node at or before s.
    /// Returns +∞ as soon as the cost passes `budget` (the trial cannot be accepted).
    /// `record` keeps every node in `ws.trial`, else only the last.
    #[allow(clippy::too_many_arguments)]
    fn trial_cost(
        &mut self,
        t0: f64,
        t_act: f64,
        tf: f64,
        s: f64,
        e: f64,
        u: &Vector<M>,
        budget: f64,
        record: bool,
        deadline: &dyn Deadline,
    ) -> Result<f64, Halt> {
        let k0 = self.node_at(s);
        // Only what the trial starts from: a whole node is ~1 kB for the larger models.
        let n0 = {
            let n = &self.ws.nominal[k0];
            Start {
                t: n.t,
                q: n.q,
                x: n.x,
                cost: n.cost,
            }
        };
        let (opts, dt) = (
            Options {
                budget,
                record,
                ..self.options(false)
            },
            self.config.dt,
        );
        let ws = &mut self.ws;
        ws.breaks.clear();
        if t_act > n0.t {
            ws.breaks.push(t_act);
        }
        self.schedule.switch_times(n0.t, tf, |t| ws.breaks.push(t));
        ws.breaks.push(s);
        ws.breaks.push(e);
        sort_breaks(&mut ws.breaks);
        fill_plan(&mut ws.plan, t0, dt, n0.t, tf, &ws.breaks);
        let start = n0;
        let schedule = &self.schedule;
        let p = &self.problem;
        let control = |t: f64| if t >= s && t < e { *u } else { schedule.at(t) };
        let end = rollout::rollout(
            &p.model,
            &p.cost,
            &ws.plan,
            start,
            control,
            opts,
            &mut ws.trial,
            deadline,
        )?;
        // Past a Zeno burst the prediction flows through guards unseen, so its
        // cost means nothing: an action that leads there is not an improvement.
        if end.over_budget || end.zeno {
            return Ok(f64::INFINITY);
        }
        let last = &ws.trial[ws.trial.len() - 1];
        Ok(last.cost + p.cost.terminal(last.t, &last.x))
    }

    /// Index of the last nominal node at or before `t` that starts a flow step.
    fn node_at(&self, t: f64) -> usize {
        let n = &self.ws.nominal;
        let tiny = time_tol(t);
        let mut i = n.partition_point(|node| node.t <= t + tiny).saturating_sub(1);
        // The node before a reset belongs to the old location: start after the reset.
        while i + 1 < n.len() && n[i].event != NO_EVENT {
            i += 1;
        }
        i.min(n.len() - 1)
    }

    fn eval_at_node(&self, i: usize) -> AtTime<M> {
        let n = &self.ws.nominal[i];
        AtTime {
            t: n.t,
            u2: n.u2,
            gamma: n.h.tr_mul(&n.rho),
            u1: n.u,
        }
    }

    /// u₂*, Γ and u₁ at an arbitrary time inside a flow step, from the Hermite
    /// interpolant of x and a linear interpolant of ρ.
    fn eval_between(&self, i: usize, t: f64, alpha: f64) -> AtTime<M> {
        let (a, b) = (&self.ws.nominal[i], &self.ws.nominal[i + 1]);
        let hs = b.t - a.t;
        let s = ((t - a.t) / hs).clamp(0.0, 1.0);
        let (fa, fb) = (a.f(&a.u), b.f(&a.u));
        let (s2, s3) = (s * s, s * s * s);
        let x = a.x * (2.0 * s3 - 3.0 * s2 + 1.0)
            + fa * (hs * (s3 - 2.0 * s2 + s))
            + b.x * (-2.0 * s3 + 3.0 * s2)
            + fb * (hs * (s3 - s2));
        let rho = a.rho + (b.rho - a.rho) * s;
        let (_, h) = self.problem.model.affine(t, a.q, &x);
        let gamma = h.tr_mul(&rho);
        let u2 = u2_star(&self.r_inv, &gamma, &a.u, alpha);
        AtTime { t, u2, gamma, u1: a.u }
    }

    /// Minimizes J_τ (eq. 17) over [t_act, t_f).
    #[allow(clippy::too_many_arguments)]
    fn search_time(
        &self,
        t0: f64,
        t_act: f64,
        tf: f64,
        alpha: f64,
        beta: f64,
        refine: bool,
        deadline: &dyn Deadline,
    ) -> Result<AtTime<M>, Halt> {
        let n = &self.ws.nominal;
        let dt = self.config.dt;
        let table = &self.ws.wait;
        // (t − t₀)^β: nodes on the uniform grid read it from a table built once.
        let wait = |t: f64| {
            let s = (t - t0).max(0.0);
            let k = (s / dt).round();
            match table.get(k as usize) {
                Some(w) if (s - k * dt).abs() <= 1e-9 * dt => *w,
                _ => s.powf(beta),
            }
        };
        let j_tau = |t: f64, u2: &Vector<M>, mig: f64| u2.norm() + mig + wait(t);
        let first = self.node_at(t_act);
        let mut best = first;
        let mut best_j = f64::INFINITY;
        let early = t_act - time_tol(t_act).max(1e-12);
        for i in first..n.len() - 1 {
            if (i - first) % SCAN_CHECK == SCAN_CHECK - 1 && deadline.passed() {
                return Err(Halt::Deadline);
            }
            let node = &n[i];
            if node.event != NO_EVENT || node.t < early {
                continue;
            }
            let j = j_tau(node.t, &node.u2, node.mig);
            if j < best_j {
                best_j = j;
                best = i;
            }
        }
        let mut at = self.eval_at_node(best);
        if !refine {
            return Ok(at);
        }
        // Golden-section search on the flow steps either side of the best node.
        let lo_i = if best > first && n[best - 1].event == NO_EVENT {
            best - 1
        } else {
            best
        };
        let hi_i = if best + 1 < n.len() - 1 && n[best].event == NO_EVENT {
            best + 1
        } else {
            best
        };
        let (mut lo, mut hi) = (n[lo_i].t.max(t_act), n[hi_i].t.min(tf));
        if hi - lo <= 0.0 {
            return Ok(at);
        }
        let eval = |t: f64| {
            let i = (lo_i..hi_i).find(|&i| n[i + 1].t >= t).unwrap_or(lo_i);
            let a = self.eval_between(i, t, alpha);
            let mig = a.gamma.dot(&(a.u2 - a.u1));
            (j_tau(t, &a.u2, mig), a)
        };
        const INV_PHI: f64 = 0.618_033_988_749_894_9;
        let mut c = hi - INV_PHI * (hi - lo);
        let mut d = lo + INV_PHI * (hi - lo);
        let (mut fc, mut ac) = eval(c);
        let (mut fd, mut ad) = eval(d);
        // Actions start on the sample grid's scale: finer τ buys nothing.
        let resolution = self.config.sample_time;
        for _ in 0..12 {
            if hi - lo < resolution {
                break;
            }
            if fc < fd {
                hi = d;
                d = c;
                fd = fc;
                ad = ac;
                c = hi - INV_PHI * (hi - lo);
                (fc, ac) = eval(c);
            } else {
                lo = c;
                c = d;
                fc = fd;
                ac = ad;
                d = lo + INV_PHI * (hi - lo);
                (fd, ad) = eval(d);
            }
        }
        let (fbest, abest) = if fc < fd { (fc, ac) } else { (fd, ad) };
        if fbest < best_j {
            at = abest;
        }
        Ok(at)
    }
}

/// u₂*, Γ = hᵀρ and u₁ at one instant.
#[derive(Clone, Copy, Debug)]
struct AtTime<const M: usize> {
    t: f64,
    u2: Vector<M>,
    gamma: Vector<M>,
    u1: Vector<M>,
}

/// Eq. 8, u₂* = (Λ + Rᵀ)⁻¹ [Λu₁ + hᵀρ α_d] with Λ = ΓΓᵀ, in its Sherman–Morrison
/// form u₂* = R⁻¹Γ (Γᵀu₁ + α_d) / (1 + ΓᵀR⁻¹Γ): no matrix is inverted per node.
#[inline]
pub fn u2_star<const M: usize>(r_inv: &Matrix<M, M>, gamma: &Vector<M>, u1: &Vector<M>, alpha: f64) -> Vector<M> {
    let rg = r_inv * gamma;
    rg * ((gamma.dot(u1) + alpha) / (1.0 + gamma.dot(&rg)))
}

/// The window [τ − λ/2, τ + λ/2], shifted (not cut) to lie inside [lo, hi].
/// Durations a line search can try (k = 0, …, [`crate::config::MAX_K`]).
const MAX_TRIALS: usize = crate::config::MAX_K as usize + 1;

fn fit_window(tau: f64, lambda: f64, lo: f64, hi: f64) -> (f64, f64) {
    let lambda = lambda.min(hi - lo);
    let mut s = (tau - 0.5 * lambda).max(lo);
    let mut e = s + lambda;
    if e > hi {
        e = hi;
        s = (hi - lambda).max(lo);
    }
    (s, e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Alpha, LineSearch, Saturation};
    use crate::plant::{Plant, PlantConfig};
    use crate::test_models::{Bounce, Pendulum};

    impl<P: Model<N, M>, const N: usize, const M: usize> Sac<P, N, M> {
        /// Algorithm 1's line search verbatim: every duration in order, the
        /// first accepted one commits (or defers), nothing skipped.
        #[allow(clippy::too_many_arguments)]
        pub(super) fn line_search_in_order(
            &mut self,
            t0: f64,
            t_act: f64,
            tf: f64,
            tau: f64,
            u: &Vector<M>,
            out: &mut StepOutcome<M>,
            deadline: &dyn Deadline,
        ) -> Result<(), Halt> {
            let (cfg, j_init) = (self.config, out.j_init);
            let ls = cfg.line_search;
            let threshold = ls.dj_min + ls.dj_min_frac * j_init;
            let mut lambda = ls.dt_init;
            for k in 0..=ls.k_max {
                let fallback = k == ls.k_max && ls.fallback == Fallback::LastIfNoWorse;
                let budget = if fallback { j_init } else { j_init + threshold };
                let (s, e) = fit_window(tau, lambda, t_act, tf);
                let j_new = self.trial_cost(t0, t_act, tf, s, e, u, budget, false, deadline)?;
                out.iterations = k + 1;
                if j_new - j_init < threshold || (fallback && j_new <= j_init) {
                    let (a, b) = match cfg.apply {
                        ApplyWindow::Sample => (s, e.min(t_act + cfg.sample_time)),
                        ApplyWindow::Full => (s, e),
                    };
                    if b > a {
                        self.commit((s, e), (a, b), j_new, u, t0, out);
                    } else {
                        out.status = StepStatus::Deferred;
                    }
                    return Ok(());
                }
                lambda *= ls.omega;
            }
            out.status = StepStatus::NoImprovement;
            Ok(())
        }
    }

    fn config(
        dt_init: f64,
        k_max: u32,
        fallback: Fallback,
        frac: f64,
        t_calc: f64,
        time_search: TimeSearch,
    ) -> SacConfig {
        SacConfig {
            horizon: 0.5,
            dt: 0.01,
            sample_time: 0.01,
            t_calc,
            alpha: Alpha::Relative(-15.0),
            time_search,
            line_search: LineSearch {
                dt_init,
                omega: 0.5,
                k_max,
                dj_min: 0.0,
                dj_min_frac: frac,
                fallback,
            },
            saturation: Saturation::Elementwise,
            apply: ApplyWindow::Sample,
            adjoint: crate::config::AdjointKind::Hybrid,
            max_events: 50,
        }
    }

    /// Closes the loop with the reordered search and, at every step, runs a
    /// copy of the controller through Algorithm 1's ordered search: both must
    /// commit the same action and leave the same schedule. Counts the steps
    /// whose trials differ, that deferred early, and that committed the
    /// fallback.
    fn compare<P: Model<2, 1> + Clone>(
        model: P,
        goal: Vector<2>,
        x0: Vector<2>,
        limit: f64,
        config: SacConfig,
        steps: usize,
    ) -> [usize; 3] {
        let angles = model.angles();
        let cost = Cost::new(
            Matrix::<2, 2>::from_diagonal(&Vector::<2>::new(100.0, 0.1)),
            Matrix::<2, 2>::zeros(),
            Matrix::<1, 1>::new(0.1),
            goal,
            angles,
        );
        let problem = Problem {
            model: model.clone(),
            cost: cost.clone(),
            bounds: Bounds::symmetric(Vector::<1>::new(limit)),
            terminal: None,
        };
        let mut c = Sac::new(problem, config).unwrap();
        let plant_config = PlantConfig {
            dt: 0.001,
            metric: cost,
            max_events: 50,
        };
        let mut plant = Plant::new(model, plant_config, 0.0, x0, 0);
        let ls = config.line_search;
        let mut seen = [0; 3];
        for k in 0..steps {
            let (t, x, q) = (plant.time(), *plant.state(), plant.location());
            let mut r = c.clone();
            r.in_order = true;
            let o = c.step_at(t, &x, q).unwrap();
            let ro = r.step_at(t, &x, q).unwrap();
            assert_eq!(o.applied, ro.applied, "step {k}: {o:?} vs {ro:?}");
            assert_eq!(c.schedule().entries(), r.schedule().entries(), "step {k}");
            use StepStatus::*;
            match (o.status, ro.status) {
                (Deferred | NoImprovement, Deferred | NoImprovement) => {
                    seen[1] += usize::from(o.status == Deferred && o.iterations < ro.iterations);
                }
                (a, b) => assert_eq!(a, b, "step {k}"),
            }
            seen[0] += usize::from(o.iterations != ro.iterations);
            let threshold = ls.dj_min + ls.dj_min_frac * o.j_init;
            seen[2] += usize::from(o.status == Applied && o.j_pred - o.j_init >= threshold);
            plant.advance(t + config.sample_time, c.schedule()).unwrap();
        }
        seen
    }

    #[test]
    fn the_reordered_line_search_commits_what_algorithm_1_commits() {
        let paper = TimeSearch::PAPER;
        let up = Vector::<2>::new(std::f64::consts::PI, 0.0);
        let cases = [
            (0.2, 6, Fallback::LastIfNoWorse, 0.0, 0.0, paper),
            (0.2, 6, Fallback::Nothing, -0.001, 0.01, paper),
            (0.3, 4, Fallback::LastIfNoWorse, 0.0, 0.01, TimeSearch::Off),
            (0.05, 3, Fallback::LastIfNoWorse, 0.0, 0.0, paper),
            // Every window starts at t₀: one run, the fallback's trial in it,
            // and a threshold that the fallback often stands in for.
            (0.2, 3, Fallback::LastIfNoWorse, -0.02, 0.0, TimeSearch::Off),
            (0.2, 6, Fallback::LastIfNoWorse, -0.02, 0.0, paper),
        ];
        let mut seen = [0; 3];
        for &(dt_init, k_max, fallback, frac, t_calc, ts) in &cases {
            let cfg = config(dt_init, k_max, fallback, frac, t_calc, ts);
            // A swing-up that needs several pumps, and a ball held at 1 m.
            let a = compare(Pendulum, up, Vector::<2>::new(0.1, 0.0), 3.0, cfg, 600);
            let b = compare(
                Bounce(0.9),
                Vector::<2>::new(1.0, 0.0),
                Vector::<2>::new(0.5, 0.0),
                20.0,
                cfg,
                300,
            );
            for j in 0..3 {
                seen[j] += a[j] + b[j];
            }
        }
        // Every path ran: another order, the early stop, the fallback.
        assert!(seen.iter().all(|&n| n > 10), "{seen:?}");
    }

    #[test]
    fn a_window_shrinks_towards_its_centre_or_against_the_bounds() {
        // What the early stop relies on: shorter durations never start earlier.
        let mut prev = f64::NEG_INFINITY;
        for tau in [0.0, 0.05, 0.3, 0.49, 0.5] {
            prev = f64::NEG_INFINITY;
            let mut lambda = 0.8;
            for _ in 0..40 {
                let (s, e) = fit_window(tau, lambda, 0.01, 0.5);
                assert!(
                    s >= prev && s < e && (0.01..=0.5).contains(&s) && e <= 0.5,
                    "{tau} {lambda}: [{s}, {e})"
                );
                prev = s;
                lambda *= 0.5;
            }
        }
        assert!(prev > 0.0);
    }
}
