//! In process: the registry, model files, the controller and a simulated plant.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use sac_core::{ControlSource, DynController, DynOutcome, DynPlant, ScheduleOf};
use sac_models::{Metric, ModelEntry, Origin, Preset};

use crate::action::Action;
use crate::errors;
use crate::values::{self, read_vector};

/// A model: a registry entry or a model file, with its states, controls,
/// parameters and presets.
///
/// Get one with `sac.model(name)`, `sac.models()`, `sac.load_model(text)` or
/// `sac.load_model_file(path)`; pass it (or its name) to `Controller` and
/// `Plant`.
#[pyclass(module = "sac", frozen, name = "Model")]
pub struct Model {
    pub entry: Arc<ModelEntry>,
}

impl Model {
    fn preset(&self, preset: Option<&str>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Preset> {
        let ov: Vec<(String, sac_models::Value)> = values::overrides(overrides)?
            .into_iter()
            .map(|(k, v)| (k, values::to_models(v)))
            .collect();
        self.entry.resolve(preset, &ov).map_err(|e| errors::preset(&e))
    }
}

fn info_dicts<'py>(py: Python<'py>, rows: Vec<Vec<(&str, Bound<'py, PyAny>)>>) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for r in rows {
        let d = PyDict::new(py);
        for (k, v) in r {
            d.set_item(k, v)?;
        }
        out.append(d)?;
    }
    Ok(out)
}

#[pymethods]
impl Model {
    /// The model's name.
    #[getter]
    fn name(&self) -> &str {
        &self.entry.info.name
    }

    /// One line on what it is, with its conventions.
    #[getter]
    fn description(&self) -> &str {
        &self.entry.info.description
    }

    /// Whether it has guards and resets (a hybrid model).
    #[getter]
    fn hybrid(&self) -> bool {
        self.entry.info.hybrid
    }

    /// Where it came from: "built-in", "file PATH" or "inline".
    #[getter]
    fn origin(&self) -> String {
        self.entry.origin.to_string()
    }

    /// State dimension n.
    #[getter]
    fn nx(&self) -> usize {
        self.entry.info.states.len()
    }

    /// Control dimension m.
    #[getter]
    fn nu(&self) -> usize {
        self.entry.info.controls.len()
    }

    /// The states, in order: dicts with name, unit, angle.
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let rows = self
            .entry
            .info
            .states
            .iter()
            .map(|s| {
                Ok(vec![
                    ("name", s.name.clone().into_pyobject(py)?.into_any()),
                    ("unit", s.unit.clone().into_pyobject(py)?.into_any()),
                    ("angle", pyo3::types::PyBool::new(py, s.angle).to_owned().into_any()),
                ])
            })
            .collect::<PyResult<_>>()?;
        info_dicts(py, rows)
    }

    /// The controls, in order: dicts with name, unit, min, max (the default
    /// preset's bounds).
    #[getter]
    fn controls<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let rows = self
            .entry
            .info
            .controls
            .iter()
            .map(|c| {
                Ok(vec![
                    ("name", c.name.clone().into_pyobject(py)?.into_any()),
                    ("unit", c.unit.clone().into_pyobject(py)?.into_any()),
                    ("min", c.min.into_pyobject(py)?.into_any()),
                    ("max", c.max.into_pyobject(py)?.into_any()),
                ])
            })
            .collect::<PyResult<_>>()?;
        info_dicts(py, rows)
    }

    /// The physical parameters: dicts with name, unit, description, default
    /// (override one as "params.NAME").
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let rows = self
            .entry
            .info
            .params
            .iter()
            .map(|p| {
                Ok(vec![
                    ("name", p.name.clone().into_pyobject(py)?.into_any()),
                    ("unit", p.unit.clone().into_pyobject(py)?.into_any()),
                    ("description", p.description.clone().into_pyobject(py)?.into_any()),
                    ("default", p.default.into_pyobject(py)?.into_any()),
                ])
            })
            .collect::<PyResult<_>>()?;
        info_dicts(py, rows)
    }

    /// The presets' names; the first is the default.
    #[getter]
    fn presets(&self) -> Vec<String> {
        self.entry.presets().into_iter().map(|p| p.name).collect()
    }

    /// The full parameter set a controller would get from `preset` (default:
    /// the model's first) with `overrides`: a dict of dotted keys
    /// ("sac.horizon", "cost.q", "params.m", ...) to values.
    ///
    /// Raises `UnknownPreset`, or `ParameterError` naming the field.
    #[pyo3(signature = (preset=None, overrides=None))]
    fn parameters<'py>(
        &self,
        py: Python<'py>,
        preset: Option<&str>,
        overrides: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        fields(py, &self.preset(preset, overrides)?)
    }

    /// The preset's description: what it reproduces and why its choices.
    #[pyo3(signature = (preset=None))]
    fn preset_description(&self, preset: Option<&str>) -> PyResult<String> {
        Ok(self.preset(preset, None)?.description)
    }

    fn __repr__(&self) -> String {
        format!(
            "Model({:?}, nx={}, nu={}, hybrid={}, presets={:?})",
            self.entry.info.name,
            self.nx(),
            self.nu(),
            if self.entry.info.hybrid { "True" } else { "False" },
            self.presets()
        )
    }
}

fn fields<'py>(py: Python<'py>, p: &Preset) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in p.fields() {
        d.set_item(k, values::from_models(py, &v)?)?;
    }
    Ok(d)
}

/// Every model of the registry (the built-in plants).
#[pyfunction]
pub fn models() -> Vec<Model> {
    sac_models::models()
        .iter()
        .map(|e| Model {
            entry: Arc::new(e.clone()),
        })
        .collect()
}

/// The registry model called `name`. Raises `UnknownModel`.
#[pyfunction]
pub fn model(name: &str) -> PyResult<Model> {
    let e = sac_models::model(name).map_err(|e| errors::preset(&e))?;
    Ok(Model {
        entry: Arc::new(e.clone()),
    })
}

/// A model from the text of a model file (JSON5; the format is the
/// repository's docs/models.md). Its derivatives are derived symbolically and
/// it is compiled to native code in the background. Raises `ModelFileError`
/// with the line and column of the mistake.
#[pyfunction]
pub fn load_model(py: Python<'_>, text: &str) -> PyResult<Model> {
    let text = text.to_owned();
    let e = py
        .detach(move || sac_modelfile::load(&text, Origin::Inline))
        .map_err(|e| errors::model_file(&e))?;
    Ok(Model { entry: Arc::new(e) })
}

/// A model from a model file on disk (see `load_model`).
#[pyfunction]
pub fn load_model_file(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Model> {
    let text = std::fs::read_to_string(&path)
        .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{}: {e}", path.display())))?;
    let origin = Origin::File(path.display().to_string());
    let e = py
        .detach(move || sac_modelfile::load(&text, origin))
        .map_err(|e| errors::model_file(&e))?;
    Ok(Model { entry: Arc::new(e) })
}

/// A model argument: a `Model`, or a registry name.
pub fn model_arg(m: &Bound<'_, PyAny>) -> PyResult<Arc<ModelEntry>> {
    if let Ok(m) = m.cast::<Model>() {
        return Ok(m.get().entry.clone());
    }
    let name: String = m
        .extract()
        .map_err(|_| pyo3::exceptions::PyTypeError::new_err("model: a sac.Model or a registry name (str)"))?;
    Ok(model(&name)?.entry)
}

/// A SAC controller in this process: one closed-form action per sample.
///
/// `Controller(model, preset=None, overrides=None)`: `model` is a `Model` or a
/// registry name ("cart-pendulum", ...); `preset` a preset name (default: the
/// model's first); `overrides` a dict of dotted keys to values
/// ({"sac.horizon": 1.2, "cost.q": [...]}), the keys every other SAC tool
/// takes. `step(t, x)` runs Algorithm 1 at plant time `t` from state `x` and
/// returns the `Action`; it releases the GIL, so threads can step separate
/// controllers in parallel (one controller is stepped by one thread at a
/// time).
///
/// Raises `UnknownModel`, `UnknownPreset`, `ParameterError`.
#[pyclass(module = "sac", name = "Controller")]
pub struct Controller {
    // A mutex only to make the class `Sync`, as PyO3 requires: stepping takes
    // `&mut self` (PyO3's borrow flag), which reaches it without locking.
    ctl: Mutex<Box<dyn DynController>>,
    entry: Arc<ModelEntry>,
    preset: Preset,
    out: DynOutcome,
    x: Vec<f64>,
    last_ns: u64,
}

impl Controller {
    fn ctl(&self) -> MutexGuard<'_, Box<dyn DynController>> {
        self.ctl.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl Controller {
    #[new]
    #[pyo3(signature = (model, preset=None, overrides=None))]
    fn new(model: &Bound<'_, PyAny>, preset: Option<&str>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let entry = model_arg(model)?;
        let m = Model { entry: entry.clone() };
        let preset = m.preset(preset, overrides)?;
        let ctl = entry.controller(&preset).map_err(|e| errors::preset(&e))?;
        let n = ctl.state_dim();
        Ok(Controller {
            ctl: Mutex::new(ctl),
            entry,
            preset,
            out: DynOutcome::default(),
            x: Vec::with_capacity(n),
            last_ns: 0,
        })
    }

    /// One SAC step at plant time `t` from state `x` (n numbers) in location
    /// `q` (0 for smooth models). Returns the `Action`; an action that applies
    /// enters this controller's schedule (`control(t)`).
    ///
    /// Raises `DimensionError`, `NonFiniteState`, `StepError`.
    #[pyo3(signature = (t, x, q=0))]
    fn step(&mut self, py: Python<'_>, t: f64, x: &Bound<'_, PyAny>, q: u16) -> PyResult<Action> {
        let n = self.ctl().state_dim();
        read_vector("x", x, n, &mut self.x)?;
        let ctl = self.ctl.get_mut().unwrap_or_else(|e| e.into_inner());
        let (x, out) = (&self.x, &mut self.out);
        let (r, ns) = py.detach(|| {
            let tic = Instant::now();
            let r = ctl.step(t, x, q, out);
            (r, tic.elapsed().as_nanos() as u64)
        });
        r.map_err(|e| errors::step(&e))?;
        self.last_ns = ns;
        Ok(Action::from_outcome(t, &self.out, self.preset.sac.t_calc, ns))
    }

    /// The bare nominal prediction from (t, x, q): J₁,init, without acting.
    #[pyo3(signature = (t, x, q=0))]
    fn predict(&mut self, py: Python<'_>, t: f64, x: &Bound<'_, PyAny>, q: u16) -> PyResult<f64> {
        let n = self.ctl().state_dim();
        read_vector("x", x, n, &mut self.x)?;
        let ctl = self.ctl.get_mut().unwrap_or_else(|e| e.into_inner());
        let x = &self.x;
        py.detach(|| ctl.predict(t, x, q)).map_err(|e| errors::step(&e))
    }

    /// The scheduled control at plant time `t` (zeros where nothing is scheduled).
    fn control<'py>(&self, py: Python<'py>, t: f64) -> Bound<'py, PyArray1<f64>> {
        let mut u = vec![0.0; self.ctl().control_dim()];
        self.ctl().control_at(t, &mut u);
        values::array(py, &u)
    }

    /// The committed schedule: a list of (start, end, u) windows.
    fn schedule<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let out = PyList::empty(py);
        for e in self.ctl().export_schedule() {
            out.append((e.start, e.end, values::array(py, &e.u)))?;
        }
        Ok(out)
    }

    /// Forgets the schedule (the controller starts over).
    fn reset(&mut self) {
        self.ctl().reset();
    }

    /// Changes t_calc (the computation allowance: actions start at t + t_calc)
    /// without rebuilding. Raises `ParameterError` outside 0 ≤ t_calc < T.
    fn set_t_calc(&mut self, t_calc: f64) -> PyResult<()> {
        self.ctl()
            .set_t_calc(t_calc)
            .map_err(|e| errors::parameter(e.to_string(), Some("sac.t_calc")))?;
        self.preset.sac.t_calc = t_calc;
        Ok(())
    }

    /// The model.
    #[getter]
    fn model(&self) -> Model {
        Model {
            entry: self.entry.clone(),
        }
    }

    /// The preset's name.
    #[getter]
    fn preset(&self) -> &str {
        &self.preset.name
    }

    /// State dimension n.
    #[getter]
    fn nx(&self) -> usize {
        self.ctl().state_dim()
    }

    /// Control dimension m.
    #[getter]
    fn nu(&self) -> usize {
        self.ctl().control_dim()
    }

    /// The sampling time t_s, seconds (`sac.sample_time`).
    #[getter]
    fn sample_time(&self) -> f64 {
        self.preset.sac.sample_time
    }

    /// The preset's initial state x0 (n numbers), as a simulated plant starts.
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        values::array(py, &self.preset.x0)
    }

    /// Every parameter in force, as a dict of dotted keys.
    #[getter]
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        fields(py, &self.preset)
    }

    /// Whether the terminal controller (the LQR catch) is engaged.
    #[getter]
    fn terminal_engaged(&self) -> bool {
        self.ctl().terminal_engaged()
    }

    fn __repr__(&self) -> String {
        // One guard: the mutex is not reentrant.
        let ctl = self.ctl();
        format!(
            "Controller({:?}, preset={:?}, nx={}, nu={})",
            self.entry.info.name,
            self.preset.name,
            ctl.state_dim(),
            ctl.control_dim()
        )
    }
}

/// A constant control, as a plant's control source.
struct Hold<'a>(&'a [f64]);

impl ControlSource for Hold<'_> {
    fn control(&self, _t: f64, u: &mut [f64]) {
        u.copy_from_slice(self.0);
    }
    fn switches(&self, _a: f64, _b: f64, _f: &mut dyn FnMut(f64)) {}
}

/// The SDK's schedule as the control a plant applies (as `sac-plant` does).
struct Windows<'a>(&'a sac_client::ActionSchedule);

impl ControlSource for Windows<'_> {
    fn control(&self, t: f64, u: &mut [f64]) {
        self.0.control(t, u);
    }
    fn switches(&self, a: f64, b: f64, f: &mut dyn FnMut(f64)) {
        self.0.switch_times(a, b, f);
    }
}

/// A simulated plant of a model: the same integrator (fixed-step RK4 at the
/// preset's `plant.dt`, guards located and resets applied for hybrid models)
/// that `paper-cases` and `sac-plant` use.
///
/// `Plant(model, preset=None, overrides=None)` starts at the preset's x0 and
/// location at t = 0. `advance(t_end, controller)` integrates under the
/// controller's schedule (what it has committed), `advance(t_end, u=...)`
/// under a constant control. `metric` is ∫ ½(eᵀQe + uᵀRu) dt toward the goal
/// with the preset's Q and R, or `metric_q` / `metric_r` if given.
#[pyclass(module = "sac", name = "Plant")]
pub struct Plant {
    plant: Mutex<Box<dyn DynPlant>>,
    u: Vec<f64>,
}

impl Plant {
    fn plant(&self) -> MutexGuard<'_, Box<dyn DynPlant>> {
        self.plant.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl Plant {
    #[new]
    #[pyo3(signature = (model, preset=None, overrides=None, metric_q=None, metric_r=None))]
    fn new(
        model: &Bound<'_, PyAny>,
        preset: Option<&str>,
        overrides: Option<&Bound<'_, PyDict>>,
        metric_q: Option<Vec<f64>>,
        metric_r: Option<Vec<f64>>,
    ) -> PyResult<Self> {
        let entry = model_arg(model)?;
        let m = Model { entry: entry.clone() };
        let preset = m.preset(preset, overrides)?;
        let metric = Metric {
            q: metric_q.unwrap_or_default(),
            r: metric_r.unwrap_or_default(),
        };
        let plant = entry.plant(&preset, &metric).map_err(|e| errors::preset(&e))?;
        let nu = plant.control_dim();
        Ok(Plant {
            plant: Mutex::new(plant),
            u: vec![0.0; nu],
        })
    }

    /// Integrates to `t_end` under `controller`'s schedule, the actions of an
    /// `ActionSchedule` (a remote controller's, with the protocol's window
    /// arithmetic), or the constant control `u` (zeros if none is given), with
    /// every control switch on an integration node. Returns the state.
    ///
    /// Raises `StepError` if the integration diverges.
    #[pyo3(signature = (t_end, controller=None, u=None, schedule=None))]
    fn advance<'py>(
        &mut self,
        py: Python<'py>,
        t_end: f64,
        controller: Option<PyRef<'py, Controller>>,
        u: Option<&Bound<'py, PyAny>>,
        schedule: Option<PyRef<'py, crate::remote::ActionSchedule>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        if !t_end.is_finite() {
            return Err(errors::step(&sac_core::SacError::NonFiniteTime));
        }
        let given = controller.is_some() as u8 + u.is_some() as u8 + schedule.is_some() as u8;
        if given > 1 {
            return Err(pyo3::exceptions::PyTypeError::new_err(
                "advance: give one of controller, u and schedule",
            ));
        }
        if let Some(s) = schedule {
            let plant = self.plant.get_mut().unwrap_or_else(|e| e.into_inner());
            if s.inner.nu() != plant.control_dim() {
                return Err(errors::dimension(format!(
                    "the schedule has nu={}, the plant nu={}",
                    s.inner.nu(),
                    plant.control_dim()
                )));
            }
            plant.advance(t_end, &Windows(&s.inner)).map_err(|e| errors::step(&e))?;
            return Ok(values::array(py, plant.state()));
        }
        match (controller, u) {
            (Some(_), Some(_)) => unreachable!("checked above"),
            (Some(c), None) => {
                let ctl = c.ctl();
                let mut plant = self.plant();
                if ctl.control_dim() != plant.control_dim() || ctl.state_dim() != plant.state_dim() {
                    return Err(errors::dimension(format!(
                        "the controller is for (nx={}, nu={}), the plant is (nx={}, nu={})",
                        ctl.state_dim(),
                        ctl.control_dim(),
                        plant.state_dim(),
                        plant.control_dim()
                    )));
                }
                // The GIL stays held: the controller's schedule is not `Sync`,
                // and integrating one sample is cheap next to a step.
                plant
                    .advance(t_end, &ScheduleOf(&**ctl))
                    .map_err(|e| errors::step(&e))?;
            }
            (None, u) => {
                let nu = self.plant().control_dim();
                match u {
                    Some(u) => read_vector("u", u, nu, &mut self.u)?,
                    None => {
                        self.u.clear();
                        self.u.resize(nu, 0.0);
                    }
                }
                let plant = self.plant.get_mut().unwrap_or_else(|e| e.into_inner());
                let u = &self.u;
                py.detach(|| plant.advance(t_end, &Hold(u)))
                    .map_err(|e| errors::step(&e))?;
            }
        }
        Ok(values::array(py, self.plant().state()))
    }

    /// Moves the plant to state `x` in location `q` at time `t`.
    #[pyo3(signature = (t, x, q=0))]
    fn set_state(&mut self, t: f64, x: &Bound<'_, PyAny>, q: u16) -> PyResult<()> {
        let mut v = Vec::new();
        let mut plant = self.plant();
        read_vector("x", x, plant.state_dim(), &mut v)?;
        plant.set_state(t, &v, q).map_err(|e| errors::step(&e))
    }

    /// The integration nodes of the last `advance`: (t, x, u) as NumPy arrays
    /// of shapes (k,), (k, n), (k, m), for plots at the integrator's resolution.
    fn last_nodes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        let plant = self.plant();
        let (n, m) = (plant.state_dim(), plant.control_dim());
        let (mut ts, mut xs, mut us) = (Vec::new(), Vec::new(), Vec::new());
        plant.visit_last(&mut |t, _q, x, u| {
            ts.push(t);
            xs.extend_from_slice(x);
            us.extend_from_slice(u);
        });
        let k = ts.len();
        let xs = values::array(py, &xs).call_method1("reshape", ((k, n),))?;
        let us = values::array(py, &us).call_method1("reshape", ((k, m),))?;
        pyo3::types::PyTuple::new(py, [values::array(py, &ts).into_any(), xs, us])
    }

    /// Plant time.
    #[getter]
    fn t(&self) -> f64 {
        self.plant().time()
    }

    /// The state (a copy).
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        values::array(py, self.plant().state())
    }

    /// The hybrid location (0 for smooth models).
    #[getter]
    fn q(&self) -> u16 {
        self.plant().location()
    }

    /// The integrated metric so far.
    #[getter]
    fn metric(&self) -> f64 {
        self.plant().metric()
    }

    /// State dimension n.
    #[getter]
    fn nx(&self) -> usize {
        self.plant().state_dim()
    }

    /// Control dimension m.
    #[getter]
    fn nu(&self) -> usize {
        self.plant().control_dim()
    }

    fn __repr__(&self) -> String {
        let p = self.plant();
        format!("Plant(t={}, x={:?}, q={})", p.time(), p.state(), p.location())
    }
}
