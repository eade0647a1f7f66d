//! Over the network: a client of `sacd`, through the Rust SDK (`sac-client`),
//! so the wire is implemented once.
//!
//! Every wait releases the GIL and runs on one tokio runtime shared by the
//! module, in slices of 100 ms between which Python's signal handlers run:
//! Ctrl-C interrupts a wait. Replies and statuses come back as the wire's JSON
//! (`docs/protocol.md`) parsed into dicts.

use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use numpy::PyArray1;
use pyo3::exceptions::{PyStopIteration, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use sac_client::{ClientError, ConnectConfig, Event, Insertion, Mode, SessionRequest};
use sac_proto::{Clock, Format, Param};
use serde::Serialize;

use crate::action::Action;
use crate::errors;
use crate::values::{self, read_vector};

/// The module's runtime: two workers are plenty for the SDK's few tasks (Zenoh
/// runs its own).
fn runtime() -> &'static tokio::runtime::Runtime {
    static RT: OnceLock<tokio::runtime::Runtime> = OnceLock::new();
    RT.get_or_init(|| {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("sac-py")
            .enable_all()
            .build()
            .expect("a tokio runtime")
    })
}

/// Runs `fut` to completion without the GIL, checking for signals every
/// 100 ms; after `timeout` (if any) raises `sac.Timeout` naming `what`.
pub(crate) fn wait<F>(py: Python<'_>, fut: F, timeout: Option<Duration>, what: &str) -> PyResult<F::Output>
where
    F: Future + Send,
    F::Output: Send,
{
    let rt = runtime();
    let mut fut = Box::pin(fut);
    let deadline = timeout.map(|t| Instant::now() + t);
    loop {
        let slice = match deadline {
            Some(d) => d
                .saturating_duration_since(Instant::now())
                .min(Duration::from_millis(100)),
            None => Duration::from_millis(100),
        };
        let r = py.detach(|| rt.block_on(async { tokio::time::timeout(slice, &mut fut).await }));
        match r {
            Ok(v) => return Ok(v),
            Err(_) => {
                py.check_signals()?;
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    return Err(errors::timeout(format!("timed out waiting for {what}")));
                }
            }
        }
    }
}

pub(crate) fn secs(what: &str, s: f64) -> PyResult<Duration> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| errors::parameter(format!("{what}: {s} is not a duration in seconds"), None))
}

/// A wire message as the dict of its JSON form.
pub(crate) fn to_dict<'py, T: Serialize>(py: Python<'py>, msg: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = sac_proto::encode(msg, Format::Json);
    py.import("json")?
        .call_method1("loads", (pyo3::types::PyBytes::new(py, &text),))
}

/// Wire messages as a list of dicts.
fn to_list<'py, T: Serialize>(py: Python<'py>, msgs: &[T]) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for m in msgs {
        out.append(to_dict(py, m)?)?;
    }
    Ok(out)
}

pub(crate) fn params_dict<'py>(py: Python<'py>, params: &[Param]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for p in params {
        d.set_item(&p.key, values::from_proto(py, &p.value)?)?;
    }
    Ok(d)
}

pub(crate) fn proto_overrides(d: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<Param>> {
    Ok(values::overrides(d)?
        .into_iter()
        .map(|(k, v)| Param {
            key: k,
            value: values::to_proto(v),
        })
        .collect())
}

/// A connection to the SAC servers (`sacd`) of one namespace over Zenoh.
///
/// `Client(endpoint=None, *, config=None, mode="peer", namespace="sac",
/// client_id=None, timeout=5.0, tenant=None, listen=None)`: connect to the
/// Zenoh `endpoint` ("tcp/127.0.0.1:7447", the default), or with the Zenoh
/// configuration file `config` (TLS, credentials; `endpoint` then adds to
/// it). `mode` is "peer" (talk to sacd directly) or "client" (through a
/// router). `timeout` bounds every query, in seconds. Use it as a context
/// manager, or call `close()`.
#[pyclass(module = "sac", frozen, name = "Client")]
pub struct Client {
    pub(crate) inner: sac_client::Client,
}

#[pymethods]
impl Client {
    #[new]
    #[pyo3(signature = (endpoint=None, *, config=None, mode="peer", namespace="sac", client_id=None, timeout=5.0, tenant=None, listen=None))]
    fn new(
        py: Python<'_>,
        endpoint: Option<String>,
        config: Option<std::path::PathBuf>,
        mode: &str,
        namespace: &str,
        client_id: Option<String>,
        timeout: f64,
        tenant: Option<String>,
        listen: Option<Vec<String>>,
    ) -> PyResult<Self> {
        let mode = match mode {
            "peer" => Mode::Peer,
            "client" => Mode::Client,
            other => {
                return Err(errors::parameter(
                    format!("mode {other:?}: \"peer\" or \"client\""),
                    Some("mode"),
                ));
            }
        };
        let mut cfg = ConnectConfig {
            mode,
            namespace: namespace.to_owned(),
            client_id,
            timeout: secs("timeout", timeout)?,
            tenant,
            listen: listen.unwrap_or_default(),
            ..ConnectConfig::default()
        };
        match (endpoint, &config) {
            (Some(ep), _) => cfg.endpoints = vec![ep],
            // A configuration file keeps its own endpoints.
            (None, Some(_)) => cfg.endpoints.clear(),
            (None, None) => {}
        }
        cfg.zenoh_config = config;
        let inner =
            wait(py, sac_client::Client::connect(cfg), None, "the Zenoh session")?.map_err(|e| errors::client(&e))?;
        Ok(Client { inner })
    }

    /// This client's id (announced to the servers; owner of its sessions).
    #[getter]
    fn id(&self) -> &str {
        self.inner.id()
    }

    /// The namespace.
    #[getter]
    fn namespace(&self) -> &str {
        self.inner.namespace()
    }

    /// Every server's status (a list of dicts: server, sessions, models, load ...).
    fn servers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let s = wait(py, self.inner.servers(), None, "server statuses")?.map_err(|e| errors::client(&e))?;
        to_list(py, &s)
    }

    /// Waits until a server answers (up to `timeout` seconds) and returns its status.
    /// Raises `NoServer`.
    #[pyo3(signature = (timeout=10.0))]
    fn wait_for_server<'py>(&self, py: Python<'py>, timeout: f64) -> PyResult<Bound<'py, PyAny>> {
        let t = secs("timeout", timeout)?;
        let s = wait(py, self.inner.wait_for_server(t), None, "a server")?.map_err(|e| errors::client(&e))?;
        to_dict(py, &s)
    }

    /// The models the servers offer (dicts: name, description, states,
    /// controls, params, presets, origin).
    fn models<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let m = wait(py, self.inner.models(), None, "the models")?.map_err(|e| errors::client(&e))?;
        to_list(py, &m)
    }

    /// Every server's session listing.
    fn sessions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let m = wait(py, self.inner.sessions(), None, "the session listings")?.map_err(|e| errors::client(&e))?;
        to_list(py, &m)
    }

    /// Any session's status by id (readable by anyone, as with a Zenoh GET).
    fn session_status<'py>(&self, py: Python<'py>, session: String) -> PyResult<Bound<'py, PyAny>> {
        let s =
            wait(py, self.inner.session_status(&session), None, "a session status")?.map_err(|e| errors::client(&e))?;
        to_dict(py, &s)
    }

    /// Creates a controller session on a server and returns its `Session`.
    ///
    /// `model` is a model the servers offer, `preset` one of its presets,
    /// `overrides` a dict of dotted keys, `server` a server id (default: the
    /// least loaded), `lease_ms` the idle lease, `model_text` a model file's
    /// text sent inline (`model` is then its name), `json` to use JSON
    /// instead of bincode on the session's keys, `record` to ask the server
    /// to record the session to an MCAP file (`True`), not to (`False`), or
    /// leave it to the server (`None`); `status()["recording"]` says where.
    /// `clock` says how the plant keeps time: "lockstep" (it waits for each
    /// action: the server never adapts t_calc, so identical runs give
    /// identical actions) or "real_time"; None leaves it unsaid.
    ///
    /// Raises `UnknownModel`, `UnknownPreset`, `ParameterError`,
    /// `ModelFileError`, `NoServer`, `Rejected`.
    #[pyo3(signature = (model, preset=None, overrides=None, *, server=None, lease_ms=None, model_text=None, json=false, record=None, clock=None))]
    fn create(
        &self,
        py: Python<'_>,
        model: String,
        preset: Option<String>,
        overrides: Option<&Bound<'_, PyDict>>,
        server: Option<String>,
        lease_ms: Option<u32>,
        model_text: Option<String>,
        json: bool,
        record: Option<bool>,
        clock: Option<&str>,
    ) -> PyResult<Session> {
        let clock = match clock {
            None => None,
            Some("lockstep") => Some(Clock::Lockstep),
            Some("real_time") => Some(Clock::RealTime),
            Some(other) => {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "clock must be \"lockstep\", \"real_time\" or None, not {other:?}"
                )));
            }
        };
        let mut req = SessionRequest::new(model).overrides(proto_overrides(overrides)?);
        req.preset = preset;
        req.server = server;
        req.lease_ms = lease_ms;
        req.model_text = model_text;
        req.action_format = if json { Format::Json } else { Format::Bincode };
        req.record = record;
        req.clock = clock;
        let s = wait(py, self.inner.create(req), None, "the create reply")?.map_err(|e| errors::client(&e))?;
        Ok(Session::new(self.inner.clone(), s))
    }

    /// Registers a model file's text on a server (`server`, or the only one);
    /// returns the model's description.
    #[pyo3(signature = (text, server=None))]
    fn register_model<'py>(
        &self,
        py: Python<'py>,
        text: String,
        server: Option<String>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let m = wait(
            py,
            self.inner.register_model(server.as_deref(), &text),
            None,
            "the register reply",
        )?
        .map_err(|e| errors::client(&e))?;
        to_dict(py, &m)
    }

    /// Removes a registered model.
    #[pyo3(signature = (name, server=None))]
    fn remove_model<'py>(&self, py: Python<'py>, name: String, server: Option<String>) -> PyResult<Bound<'py, PyAny>> {
        let m = wait(
            py,
            self.inner.remove_model(server.as_deref(), &name),
            None,
            "the remove reply",
        )?
        .map_err(|e| errors::client(&e))?;
        to_dict(py, &m)
    }

    /// A `Gateway` on `server` (None: the only server that answers), to drive
    /// many sessions of that server as one (batches).
    #[pyo3(signature = (server=None))]
    fn gateway(&self, py: Python<'_>, server: Option<String>) -> PyResult<crate::gateway::Gateway> {
        crate::gateway::open(py, self, server)
    }

    /// Withdraws this client's token and closes its Zenoh session.
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        wait(py, self.inner.close(), None, "closing")?.map_err(|e| errors::client(&e))
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    fn __exit__(&self, py: Python<'_>, _t: Py<PyAny>, _v: Py<PyAny>, _tb: Py<PyAny>) -> PyResult<bool> {
        self.close(py)?;
        Ok(false)
    }

    fn __repr__(&self) -> String {
        format!(
            "Client(id={:?}, namespace={:?})",
            self.inner.id(),
            self.inner.namespace()
        )
    }
}

/// One controller session on a server, created by `Client.create`.
///
/// Lockstep: `step(t, x)` sends a state and waits for its action. Streaming:
/// `publish(t, x)` sends without waiting; receive with `next_action()`,
/// iterate `actions()`, or have `on_action(callback)` call you from a thread
/// of the package; publishing and receiving may run on different threads.
/// When the server goes away (killed, shut down, the session ended), every
/// wait raises `ServerGone` within about the Zenoh lease (1 s by default)
/// instead of hanging.
#[pyclass(module = "sac", frozen, name = "Session")]
pub struct Session {
    client: sac_client::Client,
    session: Mutex<Option<Arc<sac_client::Session>>>,
    info: sac_proto::SessionInfo,
    seq: AtomicU64,
    /// Handed to a `Gateway` (which now owns it).
    moved: AtomicBool,
}

impl Session {
    fn new(client: sac_client::Client, s: sac_client::Session) -> Self {
        Session {
            client,
            info: s.info().clone(),
            session: Mutex::new(Some(Arc::new(s))),
            seq: AtomicU64::new(0),
            moved: AtomicBool::new(false),
        }
    }

    fn get(&self) -> PyResult<Arc<sac_client::Session>> {
        if self.moved.load(Ordering::Acquire) {
            return Err(errors::client(&ClientError::Config(format!(
                "session {} belongs to a Gateway now: use its status, update and close",
                self.info.session
            ))));
        }
        self.session
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
            .ok_or_else(|| errors::client(&ClientError::Closed))
    }

    /// Gives the session up to a gateway, if nothing else holds it.
    pub(crate) fn take_for_gateway(&self) -> PyResult<sac_client::Session> {
        self.get()?; // closed, or already a gateway's
        let mut slot = self.session.lock().unwrap_or_else(|e| e.into_inner());
        let Some(s) = slot.take() else {
            return Err(errors::client(&ClientError::Closed));
        };
        match Arc::try_unwrap(s) {
            Ok(s) => {
                self.moved.store(true, Ordering::Release);
                Ok(s)
            }
            Err(s) => {
                *slot = Some(s);
                Err(errors::client(&ClientError::Config(format!(
                    "session {} has a listener or an action iterator: stop it before adding the session to a gateway",
                    self.info.session
                ))))
            }
        }
    }

    /// The state dimension.
    pub(crate) fn nx_of(&self) -> usize {
        self.info.nx as usize
    }

    fn state(&self, x: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let mut v = Vec::with_capacity(self.info.nx as usize);
        read_vector("x", x, self.info.nx as usize, &mut v)?;
        Ok(v)
    }
}

#[pymethods]
impl Session {
    /// The session id.
    #[getter]
    fn id(&self) -> &str {
        &self.info.session
    }

    /// The hosting server's id.
    #[getter]
    fn server(&self) -> &str {
        &self.info.server
    }

    /// The model's name.
    #[getter]
    fn model(&self) -> &str {
        &self.info.model
    }

    /// The preset in force.
    #[getter]
    fn preset(&self) -> &str {
        &self.info.preset
    }

    /// State dimension n.
    #[getter]
    fn nx(&self) -> u32 {
        self.info.nx
    }

    /// Control dimension m.
    #[getter]
    fn nu(&self) -> u32 {
        self.info.nu
    }

    /// The state names.
    #[getter]
    fn state_names(&self) -> Vec<String> {
        self.info.state_names.clone()
    }

    /// The control names.
    #[getter]
    fn control_names(&self) -> Vec<String> {
        self.info.control_names.clone()
    }

    /// Every parameter in force when the session was created.
    #[getter]
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        params_dict(py, &self.info.params)
    }

    /// The idle lease, milliseconds.
    #[getter]
    fn lease_ms(&self) -> u32 {
        self.info.lease_ms
    }

    /// Lockstep: sends state `x` at plant time `t` (location `q`) and waits up
    /// to `timeout` seconds for the action answering it.
    ///
    /// Raises `Rejected` (or `DimensionError`, `NonFiniteState`) for a state
    /// the server refused, `Timeout`, `ServerGone`.
    #[pyo3(signature = (t, x, q=0, timeout=5.0))]
    fn step(&self, py: Python<'_>, t: f64, x: &Bound<'_, PyAny>, q: u16, timeout: f64) -> PyResult<Action> {
        let x = self.state(x)?;
        let to = secs("timeout", timeout)?;
        let s = self.get()?;
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        let a = wait(py, s.step(seq, t, &x, q, to), None, "an action")?.map_err(|e| errors::client(&e))?;
        Ok(Action::from_msg(a))
    }

    /// Streaming: sends state `x` at plant time `t` without waiting; returns
    /// its sequence number (the `seq` of the action that answers it).
    #[pyo3(signature = (t, x, q=0))]
    fn publish(&self, py: Python<'_>, t: f64, x: &Bound<'_, PyAny>, q: u16) -> PyResult<u64> {
        let x = self.state(x)?;
        let s = self.get()?;
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        wait(py, s.publish(seq, t, &x, q), None, "a publication")?.map_err(|e| errors::client(&e))?;
        Ok(seq)
    }

    /// The next action, waiting up to `timeout` seconds (None: until one
    /// comes or the server goes). Raises `Timeout`, `ServerGone`.
    #[pyo3(signature = (timeout=None))]
    fn next_action(&self, py: Python<'_>, timeout: Option<f64>) -> PyResult<Action> {
        let to = timeout.map(|t| secs("timeout", t)).transpose()?;
        let s = self.get()?;
        let a = wait(py, async move { s.next_action().await }, to, "an action")?.map_err(|e| errors::client(&e))?;
        Ok(Action::from_msg(a))
    }

    /// An iterator over the actions as they come (each wait up to `timeout`
    /// seconds, None: no limit). It ends when the session is closed and raises
    /// `ServerGone` when the server goes away.
    #[pyo3(signature = (timeout=None))]
    fn actions(&self, timeout: Option<f64>) -> PyResult<ActionIterator> {
        Ok(ActionIterator {
            session: self.get()?,
            timeout: timeout.map(|t| secs("timeout", t)).transpose()?,
        })
    }

    /// Calls `callback(action)` for every action, from a thread of the
    /// package, until `stop()` on the returned `Listener`, the session's end,
    /// or an exception in the callback. `on_error(exc)`, if given, is called
    /// once with the error that ended it (`ServerGone`, ...).
    #[pyo3(signature = (callback, on_error=None))]
    fn on_action(&self, callback: Py<PyAny>, on_error: Option<Py<PyAny>>) -> PyResult<Listener> {
        let s = self.get()?;
        let stop = Arc::new(AtomicBool::new(false));
        let error: Arc<Mutex<Option<PyErr>>> = Arc::new(Mutex::new(None));
        let (stop2, error2) = (stop.clone(), error.clone());
        let thread = std::thread::Builder::new()
            .name("sac-py-listener".into())
            .spawn(move || listen(s, callback, on_error, stop2, error2))
            .map_err(|e| pyo3::exceptions::PyOSError::new_err(e.to_string()))?;
        Ok(Listener {
            stop,
            error,
            thread: Mutex::new(Some(thread)),
        })
    }

    /// Changes parameters from the next state on; returns every parameter now
    /// in force. Raises `ParameterError` (the whole set is refused).
    fn update<'py>(&self, py: Python<'py>, overrides: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyDict>> {
        let ov = proto_overrides(Some(overrides))?;
        let s = self.get()?;
        let p =
            wait(py, async move { s.update(ov).await }, None, "the update reply")?.map_err(|e| errors::client(&e))?;
        params_dict(py, &p)
    }

    /// The session's status as the server sees it (counters, compute and
    /// latency percentiles, the last step).
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = self.get()?;
        let st = wait(py, async move { s.status().await }, None, "the status")?.map_err(|e| errors::client(&e))?;
        to_dict(py, &st)
    }

    /// Round trips `step` measured, microseconds: count, p50, p90, p99, max.
    fn latency<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_dict(py, &self.get()?.latency_stats())
    }

    /// Ends the session on the server and undeclares its keys. Closing a
    /// closed session does nothing (nor does closing one a gateway owns:
    /// the gateway's `close` ends it).
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        let Some(s) = self.session.lock().unwrap_or_else(|e| e.into_inner()).take() else {
            return Ok(());
        };
        match Arc::try_unwrap(s) {
            Ok(s) => wait(py, s.close(), None, "the close reply")?.map_err(|e| errors::client(&e)),
            // A listener or an iterator still holds it: end the session on the
            // server; the declarations go when the last holder drops.
            Err(s) => {
                if s.is_server_gone() {
                    return Ok(());
                }
                let (c, id, owner) = (self.client.clone(), self.info.session.clone(), self.info.owner.clone());
                wait(
                    py,
                    async move { c.close_session(&id, &owner).await },
                    None,
                    "the close reply",
                )?
                .map(|_| ())
                .map_err(|e| errors::client(&e))
            }
        }
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    fn __exit__(&self, py: Python<'_>, _t: Py<PyAny>, _v: Py<PyAny>, _tb: Py<PyAny>) -> PyResult<bool> {
        // A session whose server is gone has nothing left to close remotely.
        match self.close(py) {
            Err(e) if errors::is(py, &e, "ServerGone") => Ok(false),
            r => r.map(|_| false),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Session(id={:?}, server={:?}, model={:?})",
            self.info.session, self.info.server, self.info.model
        )
    }
}

fn listen(
    s: Arc<sac_client::Session>,
    callback: Py<PyAny>,
    on_error: Option<Py<PyAny>>,
    stop: Arc<AtomicBool>,
    error: Arc<Mutex<Option<PyErr>>>,
) {
    let rt = runtime();
    while !stop.load(Ordering::Acquire) {
        let ev = rt.block_on(async { tokio::time::timeout(Duration::from_millis(100), s.next_event()).await });
        let failure = match ev {
            Err(_) => continue,
            Ok(Ok(Event::Action(a))) => {
                match Python::attach(|py| callback.call1(py, (Action::from_msg(a),)).map(|_| ())) {
                    Ok(()) => continue,
                    Err(e) => e,
                }
            }
            // A refused state (or a stranger's, `not_owner`) does not end the
            // stream; `unknown_session` and `shutting_down` do.
            Ok(Ok(Event::Error(e))) if !sac_client::ends_session(e.code) => continue,
            Ok(Ok(Event::Error(_))) => errors::client(&ClientError::ServerGone {
                server: s.info().server.clone(),
            }),
            Ok(Ok(Event::ServerGone)) => errors::client(&ClientError::ServerGone {
                server: s.info().server.clone(),
            }),
            Ok(Err(ClientError::Closed)) => break,
            Ok(Err(e)) => errors::client(&e),
        };
        Python::attach(|py| {
            if let Some(f) = &on_error
                && let Err(e) = f.call1(py, (failure.clone_ref(py),))
            {
                e.print(py);
            }
            *error.lock().unwrap_or_else(|e| e.into_inner()) = Some(failure);
        });
        break;
    }
}

/// The thread `Session.on_action` started.
#[pyclass(module = "sac", frozen, name = "Listener")]
pub struct Listener {
    stop: Arc<AtomicBool>,
    error: Arc<Mutex<Option<PyErr>>>,
    thread: Mutex<Option<std::thread::JoinHandle<()>>>,
}

#[pymethods]
impl Listener {
    /// Asks the thread to stop (it stops within 100 ms) and waits for it.
    fn stop(&self, py: Python<'_>) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.lock().unwrap_or_else(|e| e.into_inner()).take() {
            py.detach(|| {
                let _ = t.join();
            });
        }
    }

    /// Whether the thread still runs.
    #[getter]
    fn running(&self) -> bool {
        self.thread
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .is_some_and(|t| !t.is_finished())
    }

    /// The exception that ended it (`ServerGone`, or the callback's), or None.
    #[getter]
    fn error(&self, py: Python<'_>) -> Option<PyErr> {
        self.error
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .map(|e| e.clone_ref(py))
    }
}

impl Drop for Listener {
    /// A listener dropped without `stop()` stops too (within 100 ms), so its
    /// thread does not keep the session's declarations alive.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}

/// Iterates over a session's actions (`Session.actions()`).
#[pyclass(module = "sac", name = "ActionIterator")]
pub struct ActionIterator {
    session: Arc<sac_client::Session>,
    timeout: Option<Duration>,
}

#[pymethods]
impl ActionIterator {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__(&self, py: Python<'_>) -> PyResult<Action> {
        let s = self.session.clone();
        match wait(py, async move { s.next_action().await }, self.timeout, "an action")? {
            Ok(a) => Ok(Action::from_msg(a)),
            Err(ClientError::Closed) => Err(PyStopIteration::new_err(())),
            Err(e) => Err(errors::client(&e)),
        }
    }
}

/// Which control applies at plant time t, from the actions received: the
/// protocol's window arithmetic (newest action wins on its window, zero
/// elsewhere), as the Rust SDK's `ActionSchedule` implements it.
///
/// For a real-time plant loop: `insert(action, now)` each action as it
/// arrives, `control(t)` at every integration step.
#[pyclass(module = "sac", name = "ActionSchedule")]
pub struct ActionSchedule {
    pub(crate) inner: sac_client::ActionSchedule,
}

#[pymethods]
impl ActionSchedule {
    #[new]
    fn new(nu: usize) -> PyResult<Self> {
        // Bounds the allocation, far above any model's m.
        const MAX_NU: usize = 4096;
        if nu == 0 || nu > MAX_NU {
            return Err(errors::parameter(format!("nu = {nu}: 1 to {MAX_NU}"), Some("nu")));
        }
        Ok(ActionSchedule {
            inner: sac_client::ActionSchedule::new(nu),
        })
    }

    /// Schedules a received action at plant time `now`. Returns "applied",
    /// "partly_late" (its window had begun: it applies from now), "late"
    /// (already over: dropped) or "empty" (nothing to apply).
    fn insert(&mut self, action: &Action, now: f64) -> PyResult<&'static str> {
        let Some(msg) = &action.msg else {
            return Err(PyTypeError::new_err(
                "an in-process action is already in its controller's schedule: use Controller.control(t)",
            ));
        };
        Ok(match self.inner.insert(msg, now) {
            Insertion::Applied => "applied",
            Insertion::PartlyLate => "partly_late",
            Insertion::Late => "late",
            Insertion::Empty => "empty",
        })
    }

    /// The control at plant time `t` (zeros where no window covers it).
    fn control<'py>(&self, py: Python<'py>, t: f64) -> Bound<'py, PyArray1<f64>> {
        let mut u = vec![0.0; self.inner.nu()];
        self.inner.control(t, &mut u);
        values::array(py, &u)
    }

    /// The window covering `t` as (start, end, seq), or None.
    fn window_at(&self, t: f64) -> Option<(f64, f64, u64)> {
        self.inner.window_at(t).map(|w| (w.start, w.end, w.seq))
    }

    /// Drops the windows that end before `t`.
    fn prune_before(&mut self, t: f64) {
        self.inner.prune_before(t);
    }

    /// Control dimension.
    #[getter]
    fn nu(&self) -> usize {
        self.inner.nu()
    }

    /// Counts of insertions by outcome: applied, partly_late, late, empty.
    #[getter]
    fn counts(&self) -> (u64, u64, u64, u64) {
        (
            self.inner.applied(),
            self.inner.partly_late(),
            self.inner.late(),
            self.inner.empty(),
        )
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }
}
