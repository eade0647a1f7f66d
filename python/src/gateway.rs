//! `sac.Gateway`: many sessions of one server driven as one, through the
//! Rust SDK's `Gateway` (protocol batches: all due states in one sample,
//! their actions back batched). The per-plant bookkeeping a Python caller
//! would otherwise repeat (sequence numbers, dimensions) lives here.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, RwLock};

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use sac_client::{ClientError, GatewayEvent, PlantId, PlantState};

use crate::action::Action;
use crate::errors;
use crate::remote::{Client, Session, params_dict, proto_overrides, secs, to_dict, wait};
use crate::values::read_vector;

/// Many sessions on one server driven as one: `publish` sends the states of
/// any number of plants in one message and the server answers with their
/// actions batched, which saves most of the per-message cost a small SAC
/// step pays around it. Each plant keeps its own session (its checks,
/// counters and lease). Open one with `Client.gateway(server)`.
///
/// `add(session)` hands a session over and returns its plant number; from
/// then on its actions and errors come from `next_events`, and the
/// gateway's `status(plant)`, `update(plant, overrides)` and `close()`
/// stand in for the session's own.
#[pyclass(module = "sac", frozen, name = "Gateway")]
pub struct Gateway {
    /// `None` once closed. Calls clone the `Arc` for the length of a wait;
    /// `add` and `close` need it alone.
    inner: RwLock<Option<Arc<sac_client::Gateway>>>,
    plants: Mutex<Vec<Plant>>,
    gone: AtomicBool,
    /// Both change on a failover.
    server: RwLock<String>,
    channel: RwLock<String>,
}

struct Plant {
    nx: usize,
    seq: u64,
}

impl Gateway {
    fn get(&self) -> PyResult<Arc<sac_client::Gateway>> {
        self.inner
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
            .ok_or_else(|| errors::client(&ClientError::Closed))
    }

    /// The gateway alone (no wait of another thread holds it).
    fn take(&self) -> PyResult<sac_client::Gateway> {
        let mut slot = self.inner.write().unwrap_or_else(|e| e.into_inner());
        let Some(gw) = slot.take() else {
            return Err(errors::client(&ClientError::Closed));
        };
        Arc::try_unwrap(gw).map_err(|gw| {
            *slot = Some(gw);
            errors::client(&ClientError::Config(
                "the gateway is in use by another thread (a publish or next_events): let it return first".into(),
            ))
        })
    }

    fn put_back(&self, gw: sac_client::Gateway) {
        *self.inner.write().unwrap_or_else(|e| e.into_inner()) = Some(Arc::new(gw));
    }

    fn plant(&self, p: usize) -> PyResult<PlantId> {
        let n = self.plants.lock().unwrap_or_else(|e| e.into_inner()).len();
        if p < n {
            Ok(PlantId(p))
        } else {
            Err(errors::parameter(
                format!("plant {p}: this gateway has {n} plants (0 to {})", n.saturating_sub(1)),
                None,
            ))
        }
    }
}

/// Opens a gateway on `server` for `client` (the `Client.gateway` method).
pub(crate) fn open(py: Python<'_>, client: &Client, server: Option<String>) -> PyResult<Gateway> {
    let c = client.inner.clone();
    let server = match server {
        Some(s) => s,
        None => {
            let all = wait(py, c.servers(), None, "server statuses")?.map_err(|e| errors::client(&e))?;
            match all.as_slice() {
                [one] => one.server.clone(),
                [] => return Err(errors::client(&ClientError::NoServer)),
                _ => {
                    return Err(errors::parameter(
                        format!("{} servers answer: name the gateway's", all.len()),
                        Some("server"),
                    ));
                }
            }
        }
    };
    let gw = wait(py, sac_client::Gateway::open(&c, &server), None, "the gateway")?.map_err(|e| errors::client(&e))?;
    Ok(Gateway {
        server: RwLock::new(gw.server().to_string()),
        channel: RwLock::new(gw.channel().to_string()),
        inner: RwLock::new(Some(Arc::new(gw))),
        plants: Mutex::new(Vec::new()),
        gone: AtomicBool::new(false),
    })
}

#[pymethods]
impl Gateway {
    /// The server's id.
    #[getter]
    fn server(&self) -> String {
        self.server.read().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The batch channel's id (`docs/protocol.md`, batches).
    #[getter]
    fn channel(&self) -> String {
        self.channel.read().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Samples on the channel's action key without the server's tags
    /// (dropped, counted).
    #[getter]
    fn forged_samples(&self) -> PyResult<u64> {
        Ok(self.get()?.forged_samples())
    }

    fn __len__(&self) -> usize {
        self.plants.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Hands `session` (on this gateway's server) over; returns its plant
    /// number (0, 1, ...). The session object itself then refuses to step,
    /// publish or wait: the gateway does that. Raises `ClientError` if the
    /// session is on another server, closed, or has a listener or iterator.
    fn add(&self, py: Python<'_>, session: &Session) -> PyResult<usize> {
        let s = session.take_for_gateway()?;
        let mut gw = self.take()?;
        let r = wait(py, gw.add(s), None, "the gateway's subscription");
        self.put_back(gw);
        let p = r?.map_err(|e| errors::client(&e))?;
        let mut plants = self.plants.lock().unwrap_or_else(|e| e.into_inner());
        debug_assert_eq!(p.0, plants.len());
        plants.push(Plant {
            nx: session.nx_of(),
            seq: 0,
        });
        Ok(p.0)
    }

    /// Sends states of any number of plants at once: `states` is a list of
    /// `(plant, t, x)` or `(plant, t, x, q)`. Returns each state's sequence
    /// number (the `seq` of the action that answers it), in order. Nothing
    /// is sent if any state is malformed (`DimensionError`, `ParameterError`).
    fn publish(&self, py: Python<'_>, states: &Bound<'_, PyList>) -> PyResult<Vec<u64>> {
        let mut rows: Vec<(PlantId, f64, Vec<f64>, u16)> = Vec::with_capacity(states.len());
        {
            let plants = self.plants.lock().unwrap_or_else(|e| e.into_inner());
            for (i, item) in states.iter().enumerate() {
                let t = item.cast::<PyTuple>().map_err(|_| {
                    errors::parameter(format!("states[{i}]: expected (plant, t, x) or (plant, t, x, q)"), None)
                })?;
                if !(3..=4).contains(&t.len()) {
                    return Err(errors::parameter(
                        format!("states[{i}]: a tuple of 3 or 4, got {}", t.len()),
                        None,
                    ));
                }
                let p: usize = t.get_item(0)?.extract()?;
                let Some(plant) = plants.get(p) else {
                    return Err(errors::parameter(
                        format!("states[{i}]: plant {p}: this gateway has {} plants", plants.len()),
                        None,
                    ));
                };
                let time: f64 = t.get_item(1)?.extract()?;
                let mut x = Vec::with_capacity(plant.nx);
                read_vector(&format!("states[{i}] x"), &t.get_item(2)?, plant.nx, &mut x)?;
                let q: u16 = if t.len() == 4 { t.get_item(3)?.extract()? } else { 0 };
                rows.push((PlantId(p), time, x, q));
            }
        }
        let gw = self.get()?;
        let seqs: Vec<u64> = {
            let mut plants = self.plants.lock().unwrap_or_else(|e| e.into_inner());
            rows.iter()
                .map(|(p, ..)| {
                    plants[p.0].seq += 1;
                    plants[p.0].seq
                })
                .collect()
        };
        let fut = async move {
            let batch: Vec<PlantState<'_>> = rows
                .iter()
                .zip(&seqs)
                .map(|((plant, t, x, q), &seq)| PlantState {
                    plant: *plant,
                    seq,
                    t: *t,
                    x,
                    q: *q,
                })
                .collect();
            gw.publish(&batch).await.map(|()| seqs)
        };
        wait(py, fut, None, "a publication")?.map_err(|e| errors::client(&e))
    }

    /// What arrived: waits up to `timeout` seconds (None: until something
    /// comes) for at least one event and returns every one ready, as a list
    /// of `(plant, item)`: `item` is an `Action`, or the exception a plant's
    /// refused state raises (`Rejected`, `DimensionError` ...; `plant` is
    /// None when the server refused a whole batch). Raises `Timeout`, and
    /// `ServerGone` once the server is gone (after the events before it).
    #[pyo3(signature = (timeout=None))]
    fn next_events<'py>(&self, py: Python<'py>, timeout: Option<f64>) -> PyResult<Bound<'py, PyList>> {
        let gone = || errors::client(&ClientError::ServerGone { server: self.server() });
        if self.gone.load(Ordering::Acquire) {
            return Err(gone());
        }
        let to = timeout.map(|t| secs("timeout", t)).transpose()?;
        let gw = self.get()?;
        let events = wait(
            py,
            async move {
                let mut out = Vec::new();
                gw.next_events(&mut out).await.map(|()| out)
            },
            to,
            "an event",
        )?
        .map_err(|e| errors::client(&e))?;
        let list = PyList::empty(py);
        for e in events {
            match e {
                GatewayEvent::Action(p, a) => list.append((p.0, Action::from_msg(a)))?,
                GatewayEvent::Error(p, e) => {
                    list.append((p.0, errors::client(&ClientError::Rejected(e)).into_value(py)))?
                }
                GatewayEvent::Refused(e) => {
                    list.append((py.None(), errors::client(&ClientError::Rejected(e)).into_value(py)))?
                }
                GatewayEvent::ServerGone => {
                    self.gone.store(true, Ordering::Release);
                    break;
                }
            }
        }
        if list.is_empty() && self.gone.load(Ordering::Acquire) {
            return Err(gone());
        }
        Ok(list)
    }

    /// A plant's session status as the server sees it (a dict).
    fn status<'py>(&self, py: Python<'py>, plant: usize) -> PyResult<Bound<'py, PyAny>> {
        let p = self.plant(plant)?;
        let gw = self.get()?;
        let st = wait(py, async move { gw.session(p).status().await }, None, "the status")?
            .map_err(|e| errors::client(&e))?;
        to_dict(py, &st)
    }

    /// Changes a plant's parameters from its next state on; returns every
    /// parameter now in force. Raises `ParameterError`.
    fn update<'py>(
        &self,
        py: Python<'py>,
        plant: usize,
        overrides: &Bound<'py, PyDict>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = self.plant(plant)?;
        let ov = proto_overrides(Some(overrides))?;
        let gw = self.get()?;
        let params = wait(
            py,
            async move { gw.session(p).update(ov).await },
            None,
            "the update reply",
        )?
        .map_err(|e| errors::client(&e))?;
        params_dict(py, &params)
    }

    /// Moves the whole fleet to one other live server once this one has
    /// gone (`next_events` raised `ServerGone`): every plant's session is
    /// re-created there with its model, preset and overrides (updates
    /// included) and keeps its plant number; states go on numbered as
    /// before. Tries until `timeout` seconds; returns the new server. The
    /// new controllers start with empty schedules. Raises `NoServer` when no
    /// other server could take every plant in time.
    #[pyo3(signature = (timeout=10.0))]
    fn failover(&self, py: Python<'_>, timeout: f64) -> PyResult<String> {
        let within = secs("timeout", timeout)?;
        let mut gw = self.take()?;
        let r = wait(py, gw.failover(within), None, "a server for the fleet");
        *self.server.write().unwrap_or_else(|e| e.into_inner()) = gw.server().to_string();
        *self.channel.write().unwrap_or_else(|e| e.into_inner()) = gw.channel().to_string();
        self.put_back(gw);
        let server = r?.map_err(|e| errors::client(&e))?;
        self.gone.store(false, Ordering::Release);
        Ok(server)
    }

    /// How many times `failover` moved this gateway.
    #[getter]
    fn failovers(&self) -> PyResult<u32> {
        Ok(self.get()?.failovers())
    }

    /// Ends every plant's session and the channel. Closing a closed gateway
    /// does nothing.
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        if self.inner.read().unwrap_or_else(|e| e.into_inner()).is_none() {
            return Ok(());
        }
        let gw = self.take()?;
        wait(py, gw.close(), None, "the close replies")?.map_err(|e| errors::client(&e))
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
            "Gateway(server={:?}, channel={:?}, plants={})",
            self.server(),
            self.channel(),
            self.__len__()
        )
    }
}
