//! `sac.Action`: what one step produced, in process or over the network, with
//! the wire's field names (`lambda_` for λ, a keyword in Python).

use numpy::PyArray1;
use pyo3::prelude::*;

use sac_core::DynOutcome;
use sac_proto::ActionMsg;

use crate::values;

/// One step's action (u, λ, τ) and what the step saw.
///
/// `status` is "applied", "deferred", "no_improvement", "no_descent",
/// "terminal" or "timeout". When `u` is not None, `u` applies on the window
/// [`start`, `end`) = [τ − λ/2, τ + λ/2). `j_init` is the predicted cost
/// without acting, `j_pred` with the action; `dj_dlambda` the mode insertion
/// gradient at τ. `seq` is the state's sequence number (over the network;
/// None in process), `compute_us` the step's compute time.
#[pyclass(module = "sac", frozen, name = "Action")]
#[derive(Clone)]
pub struct Action {
    /// The wire message (over the network), kept for `ActionSchedule.insert`.
    pub msg: Option<ActionMsg>,
    status: &'static str,
    u: Option<Vec<f64>>,
    t0: f64,
    tau: f64,
    lambda: f64,
    tau_m: f64,
    j_init: f64,
    j_pred: f64,
    dj_dlambda: f64,
    t_calc: f64,
    compute_us: f64,
    iterations: Option<u32>,
}

impl Action {
    /// The committed action of an in-process step.
    pub fn from_outcome(t0: f64, o: &DynOutcome, t_calc: f64, compute_ns: u64) -> Self {
        let (u, tau, lambda) = if o.has_applied {
            (Some(o.applied.u.clone()), o.applied.tau, o.applied.lambda)
        } else {
            (None, 0.0, 0.0)
        };
        Action {
            msg: None,
            status: o.status.name(),
            u,
            t0,
            tau,
            lambda,
            tau_m: o.tau,
            j_init: o.j_init,
            j_pred: o.j_pred,
            dj_dlambda: o.dj_dlambda,
            t_calc,
            compute_us: compute_ns as f64 * 1e-3,
            iterations: Some(o.iterations),
        }
    }

    /// An action received from `sacd`.
    pub fn from_msg(a: ActionMsg) -> Self {
        Action {
            status: a.status.name(),
            u: (!a.u.is_empty()).then(|| a.u.clone()),
            t0: a.t0,
            tau: a.tau,
            lambda: a.lambda,
            tau_m: a.tau_m,
            j_init: a.j_init,
            j_pred: a.j_pred,
            dj_dlambda: a.dj_dlambda,
            t_calc: a.t_calc,
            compute_us: a.compute_us as f64,
            iterations: None,
            msg: Some(a),
        }
    }
}

#[pymethods]
impl Action {
    /// "applied", "deferred", "no_improvement", "no_descent", "terminal", "timeout".
    #[getter]
    fn status(&self) -> &'static str {
        self.status
    }

    /// The control value (m numbers), or None when the step has none to apply.
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.u.as_deref().map(|u| values::array(py, u))
    }

    /// Whether the action carries a control (`u` is not None).
    #[getter]
    fn has_control(&self) -> bool {
        self.u.is_some()
    }

    /// The state's sequence number (network actions), else None.
    #[getter]
    fn seq(&self) -> Option<u64> {
        self.msg.as_ref().map(|m| m.seq)
    }

    /// The plant time of the state the step started from.
    #[getter]
    fn t0(&self) -> f64 {
        self.t0
    }

    /// τ: the centre of the window, plant seconds.
    #[getter]
    fn tau(&self) -> f64 {
        self.tau
    }

    /// λ: the window's duration, seconds.
    #[getter]
    fn lambda_(&self) -> f64 {
        self.lambda
    }

    /// τ_m: the application time the time search (eq. 17) chose, plant
    /// seconds; the window is fitted around it and starts no earlier than
    /// t0 + t_calc, so `tau` may differ. NaN when none was chosen.
    #[getter]
    fn tau_m(&self) -> f64 {
        self.tau_m
    }

    /// τ − λ/2: where `u` starts to apply.
    #[getter]
    fn start(&self) -> f64 {
        self.tau - 0.5 * self.lambda
    }

    /// τ + λ/2: where `u` stops applying (exclusive).
    #[getter]
    fn end(&self) -> f64 {
        self.tau + 0.5 * self.lambda
    }

    /// Predicted cost over the horizon without acting (NaN for the terminal controller).
    #[getter]
    fn j_init(&self) -> f64 {
        self.j_init
    }

    /// Predicted cost with the action (NaN for the terminal controller).
    #[getter]
    fn j_pred(&self) -> f64 {
        self.j_pred
    }

    /// dJ/dλ at τ for u: negative when the action helps.
    #[getter]
    fn dj_dlambda(&self) -> f64 {
        self.dj_dlambda
    }

    /// The computation allowance the step used, seconds.
    #[getter]
    fn t_calc(&self) -> f64 {
        self.t_calc
    }

    /// The step's compute time, microseconds.
    #[getter]
    fn compute_us(&self) -> f64 {
        self.compute_us
    }

    /// Line-search trials (in process), else None.
    #[getter]
    fn iterations(&self) -> Option<u32> {
        self.iterations
    }

    fn __repr__(&self) -> String {
        match &self.u {
            Some(u) => format!(
                "Action(status={:?}, u={:?}, tau={}, lambda_={}, j_init={}, j_pred={})",
                self.status, u, self.tau, self.lambda, self.j_init, self.j_pred
            ),
            None => format!("Action(status={:?}, u=None, j_init={})", self.status, self.j_init),
        }
    }
}
