//! Type-erased controllers and plants, for the registry boundary only.
//!
//! Inside, everything is statically sized; a server that picks a model by name at
//! run time holds a `Box<dyn DynController>` instead. The erased calls check
//! dimensions once and then forward to the typed code; [`DynOutcome`] is reused
//! across steps so the erased step does not allocate either.

use crate::deadline::{Deadline, NoDeadline};
use crate::error::{ConfigError, SacError};
use crate::model::{Location, Model, Vector};
use crate::plant::{ControlSource, Plant};
use crate::rollout::RolloutEnd;
use crate::sac::{Action, Sac, StepStatus};
use crate::schedule::Scheduled;
use crate::work::Work;

/// An action with a run-time-sized control.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DynAction {
    /// The control value.
    pub u: Vec<f64>,
    /// Application time τ.
    pub tau: f64,
    /// Duration λ.
    pub lambda: f64,
}

impl DynAction {
    fn set<const M: usize>(&mut self, a: &Action<M>) {
        self.u.clear();
        self.u.extend_from_slice(a.u.as_slice());
        self.tau = a.tau;
        self.lambda = a.lambda;
    }
}

/// The outcome of an erased step; see [`crate::StepOutcome`] for the fields.
#[derive(Clone, Debug, PartialEq)]
pub struct DynOutcome {
    /// What happened.
    pub status: StepStatus,
    /// Whether `applied` holds this step's committed action.
    pub has_applied: bool,
    /// The committed action (valid when `has_applied`).
    pub applied: DynAction,
    /// Whether `searched` holds the line search's accepted action.
    pub has_searched: bool,
    /// The accepted action before it was cut to the sample.
    pub searched: DynAction,
    /// J₁,init (NaN when the terminal controller acted).
    pub j_init: f64,
    /// Predicted J₁ with the action.
    pub j_pred: f64,
    /// dJ₁/dλ⁺ at τ.
    pub dj_dlambda: f64,
    /// τ of eq. 17 ([`StepOutcome::tau`]); NaN when none was chosen.
    pub tau: f64,
    /// α_d.
    pub alpha: f64,
    /// Line-search trials.
    pub iterations: u32,
    /// Events, Zeno and grazing flags of the nominal prediction.
    pub prediction: RolloutEnd,
}

impl Default for DynOutcome {
    fn default() -> Self {
        DynOutcome {
            status: StepStatus::NoDescent,
            has_applied: false,
            applied: DynAction::default(),
            has_searched: false,
            searched: DynAction::default(),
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

/// A committed action with a run-time-sized control.
#[derive(Clone, Debug, PartialEq)]
pub struct DynScheduled {
    /// First instant.
    pub start: f64,
    /// End of the window.
    pub end: f64,
    /// The control.
    pub u: Vec<f64>,
}

/// A SAC controller whose model was chosen at run time.
pub trait DynController: Send {
    /// State dimension n.
    fn state_dim(&self) -> usize;
    /// Control dimension m.
    fn control_dim(&self) -> usize;
    /// Number of hybrid locations (1 for smooth models).
    fn locations(&self) -> usize;
    /// Changes t_calc between steps without rebuilding (0 ≤ t_calc < T).
    fn set_t_calc(&mut self, t_calc: f64) -> Result<(), ConfigError>;
    /// One step of Algorithm 1; `out` is overwritten.
    fn step(&mut self, t0: f64, x0: &[f64], q0: Location, out: &mut DynOutcome) -> Result<(), SacError> {
        self.step_until(t0, x0, q0, out, &NoDeadline)
    }
    /// One step that gives up once `deadline` has passed ([`Sac::step_until`]):
    /// then `out.status` is [`StepStatus::Timeout`] and the schedule is unchanged.
    fn step_until(
        &mut self,
        t0: f64,
        x0: &[f64],
        q0: Location,
        out: &mut DynOutcome,
        deadline: &dyn Deadline,
    ) -> Result<(), SacError>;
    /// What the controller costs: prediction capacity, a bound on one step's
    /// work in prediction-equivalents, and its heap ([`Work`]).
    fn work(&self) -> Work;
    /// The bare nominal prediction, returning J₁,init.
    fn predict(&mut self, t0: f64, x0: &[f64], q0: Location) -> Result<f64, SacError>;
    /// The nominal prediction with Jacobians, the adjoint and u₂* at every
    /// node ([`Sac::sensitivity`]): a step's work before it picks τ and
    /// searches λ. Returns (J₁,init, α_d); the schedule is not changed.
    fn sensitivity(&mut self, t0: f64, x0: &[f64], q0: Location) -> Result<(f64, f64), SacError>;
    /// The scheduled control at `t` (zero where nothing is scheduled).
    fn control_at(&self, t: f64, u: &mut [f64]);
    /// Calls `f` with every instant in (a, b) where the scheduled control switches.
    fn switch_times(&self, a: f64, b: f64, f: &mut dyn FnMut(f64));
    /// A copy of the committed schedule.
    fn export_schedule(&self) -> Vec<DynScheduled>;
    /// Replaces the schedule (after a reconfiguration rebuilt the controller).
    fn import_schedule(&mut self, entries: &[DynScheduled]);
    /// Whether the terminal controller is engaged.
    fn terminal_engaged(&self) -> bool;
    /// Forgets the schedule.
    fn reset(&mut self);
}

fn to_vector<const N: usize>(x: &[f64]) -> Result<Vector<N>, SacError> {
    if x.len() != N {
        return Err(SacError::StateDimension {
            expected: N,
            got: x.len(),
        });
    }
    Ok(Vector::<N>::from_column_slice(x))
}

impl<P, const N: usize, const M: usize> DynController for Sac<P, N, M>
where
    P: Model<N, M> + 'static,
{
    fn state_dim(&self) -> usize {
        N
    }
    fn control_dim(&self) -> usize {
        M
    }
    fn locations(&self) -> usize {
        self.problem().model.locations()
    }
    fn set_t_calc(&mut self, t_calc: f64) -> Result<(), ConfigError> {
        Sac::set_t_calc(self, t_calc)
    }
    fn step_until(
        &mut self,
        t0: f64,
        x0: &[f64],
        q0: Location,
        out: &mut DynOutcome,
        deadline: &dyn Deadline,
    ) -> Result<(), SacError> {
        let x = to_vector::<N>(x0)?;
        let o = Sac::step_until(self, t0, &x, q0, deadline)?;
        out.status = o.status;
        out.has_applied = o.applied.is_some();
        if let Some(a) = &o.applied {
            out.applied.set(a);
        }
        out.has_searched = o.searched.is_some();
        if let Some(a) = &o.searched {
            out.searched.set(a);
        }
        out.j_init = o.j_init;
        out.j_pred = o.j_pred;
        out.dj_dlambda = o.dj_dlambda;
        out.tau = o.tau;
        out.alpha = o.alpha;
        out.iterations = o.iterations;
        out.prediction = o.prediction;
        Ok(())
    }
    fn work(&self) -> Work {
        Sac::work(self)
    }
    fn predict(&mut self, t0: f64, x0: &[f64], q0: Location) -> Result<f64, SacError> {
        let x = to_vector::<N>(x0)?;
        Sac::predict(self, t0, &x, q0)
    }
    fn sensitivity(&mut self, t0: f64, x0: &[f64], q0: Location) -> Result<(f64, f64), SacError> {
        let x = to_vector::<N>(x0)?;
        Sac::sensitivity(self, t0, &x, q0)
    }
    fn control_at(&self, t: f64, u: &mut [f64]) {
        u.copy_from_slice(self.schedule().at(t).as_slice());
    }
    fn switch_times(&self, a: f64, b: f64, f: &mut dyn FnMut(f64)) {
        self.schedule().switch_times(a, b, f);
    }
    fn export_schedule(&self) -> Vec<DynScheduled> {
        self.schedule()
            .entries()
            .iter()
            .map(|e| DynScheduled {
                start: e.start,
                end: e.end,
                u: e.u.as_slice().to_vec(),
            })
            .collect()
    }
    fn import_schedule(&mut self, entries: &[DynScheduled]) {
        let s = self.schedule_mut();
        s.clear();
        for e in entries {
            if e.u.len() == M {
                s.insert(e.start, e.end, Vector::<M>::from_column_slice(&e.u));
            }
        }
    }
    fn terminal_engaged(&self) -> bool {
        Sac::terminal_engaged(self)
    }
    fn reset(&mut self) {
        Sac::reset(self)
    }
}

/// The schedule of an erased controller, as the control a plant applies.
#[derive(Clone, Copy)]
pub struct ScheduleOf<'a>(pub &'a dyn DynController);

impl std::fmt::Debug for ScheduleOf<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ScheduleOf(..)")
    }
}

impl ControlSource for ScheduleOf<'_> {
    fn control(&self, t: f64, u: &mut [f64]) {
        self.0.control_at(t, u);
    }
    fn switches(&self, a: f64, b: f64, f: &mut dyn FnMut(f64)) {
        self.0.switch_times(a, b, f);
    }
}

/// A callback over plant nodes: (t, location, x, u).
pub type NodeVisitor<'a> = dyn FnMut(f64, Location, &[f64], &[f64]) + 'a;

/// A simulated plant whose model was chosen at run time.
pub trait DynPlant: Send {
    /// State dimension n.
    fn state_dim(&self) -> usize;
    /// Control dimension m.
    fn control_dim(&self) -> usize;
    /// Current time.
    fn time(&self) -> f64;
    /// Current state.
    fn state(&self) -> &[f64];
    /// Current location.
    fn location(&self) -> Location;
    /// The integrated metric.
    fn metric(&self) -> f64;
    /// Integrates to `t_end` under `control`.
    fn advance(&mut self, t_end: f64, control: &dyn ControlSource) -> Result<RolloutEnd, SacError>;
    /// Moves the plant to a new state.
    fn set_state(&mut self, t: f64, x: &[f64], q: Location) -> Result<(), SacError>;
    /// Visits the substep nodes of the last advance as (t, location, x, u).
    fn visit_last(&self, f: &mut NodeVisitor<'_>);
}

impl<P, const N: usize, const M: usize> DynPlant for Plant<P, N, M>
where
    P: Model<N, M> + 'static,
{
    fn state_dim(&self) -> usize {
        N
    }
    fn control_dim(&self) -> usize {
        M
    }
    fn time(&self) -> f64 {
        Plant::time(self)
    }
    fn state(&self) -> &[f64] {
        Plant::state(self).as_slice()
    }
    fn location(&self) -> Location {
        Plant::location(self)
    }
    fn metric(&self) -> f64 {
        Plant::metric(self)
    }
    fn advance(&mut self, t_end: f64, control: &dyn ControlSource) -> Result<RolloutEnd, SacError> {
        Plant::advance(self, t_end, control)
    }
    fn set_state(&mut self, t: f64, x: &[f64], q: Location) -> Result<(), SacError> {
        let x = to_vector::<N>(x)?;
        Plant::set_state(self, t, x, q);
        Ok(())
    }
    fn visit_last(&self, f: &mut NodeVisitor<'_>) {
        for n in self.last_nodes() {
            f(n.t, n.q, n.x.as_slice(), n.u.as_slice());
        }
    }
}

impl<const M: usize> From<&Scheduled<M>> for DynScheduled {
    fn from(e: &Scheduled<M>) -> Self {
        DynScheduled {
            start: e.start,
            end: e.end,
            u: e.u.as_slice().to_vec(),
        }
    }
}

/// A model's functions with run-time-sized arguments, for tools and tests
/// (`sac model check`, comparing a model file with a compiled model); not for
/// the hot path, which stays typed. Matrices are column-major.
pub trait DynModel: Send + Sync {
    /// n.
    fn states(&self) -> usize;
    /// m.
    fn controls(&self) -> usize;
    /// |Q|.
    fn locations(&self) -> usize;
    /// f(t, x, u) at location `q`.
    fn dynamics(&self, t: f64, q: Location, x: &[f64], u: &[f64]) -> Vec<f64>;
    /// g and h (n·m, column-major).
    fn affine(&self, t: f64, q: Location, x: &[f64]) -> (Vec<f64>, Vec<f64>);
    /// D_x f (n·n, column-major).
    fn jacobian(&self, t: f64, q: Location, x: &[f64], u: &[f64]) -> Vec<f64>;
    /// Guards leaving `q`.
    fn guard_count(&self, q: Location) -> usize;
    /// Φ of guard `k`.
    fn guard(&self, t: f64, q: Location, k: usize, x: &[f64]) -> f64;
    /// D_x Φ of guard `k`.
    fn guard_gradient(&self, t: f64, q: Location, k: usize, x: &[f64]) -> Vec<f64>;
    /// The next location and Ω of guard `k`.
    fn reset(&self, t: f64, q: Location, k: usize, x: &[f64]) -> (Location, Vec<f64>);
    /// D_x Ω of guard `k` (n·n, column-major).
    fn reset_jacobian(&self, t: f64, q: Location, k: usize, x: &[f64]) -> Vec<f64>;
}

/// A typed model behind [`DynModel`].
#[derive(Clone, Debug)]
pub struct ErasedModel<P, const N: usize, const M: usize>(pub P);

impl<P: Model<N, M>, const N: usize, const M: usize> DynModel for ErasedModel<P, N, M> {
    fn states(&self) -> usize {
        N
    }
    fn controls(&self) -> usize {
        M
    }
    fn locations(&self) -> usize {
        self.0.locations()
    }
    fn dynamics(&self, t: f64, q: Location, x: &[f64], u: &[f64]) -> Vec<f64> {
        let f = self.0.dynamics(
            t,
            q,
            &Vector::<N>::from_column_slice(x),
            &Vector::<M>::from_column_slice(u),
        );
        f.as_slice().to_vec()
    }
    fn affine(&self, t: f64, q: Location, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (g, h) = self.0.affine(t, q, &Vector::<N>::from_column_slice(x));
        (g.as_slice().to_vec(), h.as_slice().to_vec())
    }
    fn jacobian(&self, t: f64, q: Location, x: &[f64], u: &[f64]) -> Vec<f64> {
        let a = self.0.jacobian(
            t,
            q,
            &Vector::<N>::from_column_slice(x),
            &Vector::<M>::from_column_slice(u),
        );
        a.as_slice().to_vec()
    }
    fn guard_count(&self, q: Location) -> usize {
        if P::HYBRID { self.0.guard_count(q) } else { 0 }
    }
    fn guard(&self, t: f64, q: Location, k: usize, x: &[f64]) -> f64 {
        self.0.guard(t, q, k, &Vector::<N>::from_column_slice(x))
    }
    fn guard_gradient(&self, t: f64, q: Location, k: usize, x: &[f64]) -> Vec<f64> {
        self.0
            .guard_gradient(t, q, k, &Vector::<N>::from_column_slice(x))
            .as_slice()
            .to_vec()
    }
    fn reset(&self, t: f64, q: Location, k: usize, x: &[f64]) -> (Location, Vec<f64>) {
        let (q2, x2) = self.0.reset(t, q, k, &Vector::<N>::from_column_slice(x));
        (q2, x2.as_slice().to_vec())
    }
    fn reset_jacobian(&self, t: f64, q: Location, k: usize, x: &[f64]) -> Vec<f64> {
        self.0
            .reset_jacobian(t, q, k, &Vector::<N>::from_column_slice(x))
            .as_slice()
            .to_vec()
    }
}
