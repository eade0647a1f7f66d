//! # sac-sim: the remote plant simulator
//!
//! A plant simulated with its own integrator (a registry model, optionally with
//! physical parameters different from the controller's), closing its loop over
//! Zenoh through `sacd` with the client SDK. Two modes:
//!
//! - **lockstep**: each state waits for its action before the plant moves on:
//!   deterministic, bit-identical to an in-process run, for tests;
//! - **real time**: the plant runs on the wall clock; actions apply when they
//!   arrive, the nominal (zero) control applies where none has, and actions
//!   that arrive after their window are dropped and counted.
//!
//! Runs are recorded with `sac-cases`' trace and judged with the same criteria
//! as `paper-cases`.

#![deny(missing_docs)]

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use sac_cases::case::{Check, Limit};
use sac_cases::{Case, StepRecord, Trace, Verdict};
use sac_client::proto::{ActionMsg, ActionStatus, Percentiles};
use sac_client::{ActionSchedule, Client, ClientError, Clock, Event, SessionRequest};
use sac_core::{ControlSource, DynPlant, StepStatus};
use sac_models::{Metric, Value};

/// How the plant's clock relates to the wall clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Wait for every action.
    Lockstep,
    /// Run in real time.
    RealTime,
}

/// What a plant runs.
#[derive(Clone, Debug)]
pub struct PlantSpec {
    /// The paper case it reproduces, if any (duration, metric, criterion).
    pub case: Option<Case>,
    /// Registry model.
    pub model: String,
    /// Registry preset (`None`: the model's default).
    pub preset: Option<String>,
    /// Overrides of the controller's preset (and the plant's, unless overridden below).
    pub overrides: Vec<(String, Value)>,
    /// Overrides for the plant only (e.g. `params.h` for a robustness run).
    pub plant_overrides: Vec<(String, Value)>,
    /// The metric the plant integrates.
    pub metric: Metric,
    /// Simulated seconds.
    pub duration: f64,
    /// Lockstep or real time.
    pub mode: Mode,
    /// How long a lockstep step may wait for its action.
    pub step_timeout: Duration,
    /// Server to use (`None`: the least loaded).
    pub server: Option<String>,
    /// When the server goes, re-create the session on another one within this
    /// time and keep going ([`sac_client::Session::failover`]); `None` ends the
    /// run with the server-gone error.
    pub failover: Option<Duration>,
    /// A model file's text: the plant simulates it and the session sends it
    /// inline, so the server needs no registered model of that name.
    pub model_text: Option<String>,
    /// Without a case: the run succeeds only if it ends within this distance
    /// of the preset's goal (wrapped angles, Euclidean norm).
    pub goal_tolerance: Option<f64>,
    /// Ask the server to record the session (`docs/recording.md`); `None`:
    /// the server's default.
    pub record: Option<bool>,
}

impl PlantSpec {
    /// The spec of a paper case.
    pub fn for_case(case: Case, mode: Mode) -> Self {
        PlantSpec {
            model: case.model.to_string(),
            preset: Some(case.preset.to_string()),
            overrides: case.overrides.clone(),
            plant_overrides: vec![],
            metric: case.metric.clone(),
            duration: case.duration,
            mode,
            step_timeout: Duration::from_secs(5),
            server: None,
            failover: Some(Duration::from_secs(5)),
            model_text: None,
            goal_tolerance: None,
            record: None,
            case: Some(case),
        }
    }
}

/// One move of the session to another server.
#[derive(Clone, Debug, PartialEq)]
pub struct Failover {
    /// Plant time when the old server was found gone.
    pub t: f64,
    /// The server that took the session.
    pub to: String,
    /// Plant time from the last fresh action before the loss to the first
    /// after it (t_s when nothing was missed).
    pub gap_s: f64,
}

/// What a run produced.
#[derive(Debug)]
pub struct PlantReport {
    /// The session it used.
    pub session: String,
    /// The server that hosted it.
    pub server: String,
    /// The recorded run (step `compute_ns` holds the state-to-action round trip).
    pub trace: Trace,
    /// The case's verdict, when running a case.
    pub verdict: Option<Verdict>,
    /// State-to-action round trips, µs.
    pub rtt_us: Percentiles,
    /// Actions inserted whole, partly late, and dropped as late.
    pub applied: u64,
    /// Actions that arrived after their window started (applied from arrival).
    pub partly_late: u64,
    /// Actions that arrived after their window ended (dropped).
    pub late: u64,
    /// Error samples the server sent.
    pub errors: u64,
    /// Every failover the run went through.
    pub failovers: Vec<Failover>,
    /// The longest stretch of plant time between two fresh actions.
    pub max_gap_s: f64,
}

impl PlantReport {
    /// Whether the run counts as a success: the case's criterion held (or, with
    /// no case, the run finished without errors).
    pub fn success(&self) -> bool {
        match &self.verdict {
            Some(v) => v.pass,
            None => self.errors == 0,
        }
    }
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The server or the network.
    #[error(transparent)]
    Client(#[from] ClientError),
    /// The preset does not build a plant.
    #[error(transparent)]
    Preset(#[from] sac_models::PresetError),
    /// The plant's integration failed.
    #[error("plant: {0}")]
    Plant(#[from] sac_core::SacError),
    /// The model file does not compile.
    #[error("model file: {0}")]
    ModelFile(#[from] sac_modelfile::ModelError),
}

/// The SDK's schedule as the control a `sac-core` plant applies.
struct Applied<'a>(&'a ActionSchedule);

impl ControlSource for Applied<'_> {
    fn control(&self, t: f64, u: &mut [f64]) {
        self.0.control(t, u);
    }
    fn switches(&self, a: f64, b: f64, f: &mut dyn FnMut(f64)) {
        self.0.switch_times(a, b, f);
    }
}

fn status_in(s: ActionStatus) -> StepStatus {
    match s {
        ActionStatus::Applied => StepStatus::Applied,
        ActionStatus::Deferred => StepStatus::Deferred,
        ActionStatus::NoImprovement => StepStatus::NoImprovement,
        ActionStatus::NoDescent => StepStatus::NoDescent,
        ActionStatus::Terminal => StepStatus::Terminal,
    }
}

fn record(a: &ActionMsg, x: &[f64], q: u16, rtt: Duration) -> StepRecord {
    StepRecord {
        t0: a.t0,
        x: x.to_vec(),
        q,
        status: status_in(a.status),
        action: (!a.u.is_empty()).then(|| (a.u.clone(), a.tau, a.lambda)),
        j_init: a.j_init,
        j_pred: a.j_pred,
        dj_dlambda: a.dj_dlambda,
        iterations: 0,
        compute_ns: rtt.as_nanos() as u64,
    }
}

fn to_proto(v: &Value) -> sac_client::proto::Value {
    use sac_client::proto::Value as W;
    match v {
        Value::Num(x) => W::Num(*x),
        Value::List(x) => W::List(x.clone()),
        Value::Text(s) => W::Text(s.clone()),
        Value::Bool(b) => W::Bool(*b),
    }
}

/// Runs one plant against a server through `client`.
pub async fn run_plant(client: &Client, spec: &PlantSpec) -> Result<PlantReport, SimError> {
    let started = Instant::now();
    let entry = match &spec.model_text {
        Some(text) => std::sync::Arc::new(sac_modelfile::load(text, sac_models::Origin::Inline)?),
        None => std::sync::Arc::new(sac_models::model(&spec.model)?.clone()),
    };
    let preset = entry.resolve(spec.preset.as_deref(), &spec.overrides)?;
    let mut plant_preset = preset.clone();
    plant_preset.apply(&spec.plant_overrides)?;
    let mut plant = entry.plant(&plant_preset, &spec.metric)?;

    let mut req = match &spec.model_text {
        Some(text) => SessionRequest::inline(entry.info.name.clone(), text.clone()),
        None => SessionRequest::new(spec.model.clone()),
    };
    if let Some(p) = &spec.preset {
        req = req.preset(p.clone());
    }
    for (k, v) in &spec.overrides {
        req = req.set(k.clone(), to_proto(v));
    }
    // t_calc is part of the math: a lockstep session keeps the preset's, so it
    // is reproducible; a real-time plant lets the server keep it above its latency.
    req = match spec.mode {
        Mode::Lockstep => req.clock(Clock::Lockstep),
        Mode::RealTime => req.clock(Clock::RealTime).set("server.adapt_t_calc", true),
    };
    if let Some(s) = &spec.server {
        req = req.server(s.clone());
    }
    req.record = spec.record;
    let mut session = client.create(req).await?;
    let info = session.info().clone();
    let nu = info.nu as usize;
    let ts = preset.sac.sample_time;
    let n = (spec.duration / ts).round() as u64;

    let mut trace = Trace {
        state_names: info.state_names.clone(),
        control_names: info.control_names.clone(),
        angles: entry.info.states.iter().map(|s| s.angle).collect(),
        ..Trace::default()
    };
    trace.plant.push(sac_cases::PlantSample {
        t: plant.time(),
        q: plant.location(),
        x: plant.state().to_vec(),
        u: vec![0.0; nu],
    });
    let mut schedule = ActionSchedule::new(nu);
    let mut rtts = Vec::with_capacity(n as usize);
    let mut errors = 0;
    let mut failovers = Vec::new();
    let mut x = vec![0.0; plant.state_dim()];

    match spec.mode {
        Mode::Lockstep => {
            for k in 0..n {
                let t = k as f64 * ts;
                x.copy_from_slice(plant.state());
                let q = plant.location();
                let tic = Instant::now();
                let a = match session.step(k + 1, t, &x, q, spec.step_timeout).await {
                    Ok(a) => a,
                    Err(ClientError::ServerGone { server }) => {
                        // The plant waits (lockstep): re-create and redo this step.
                        let to = fail_over(&mut session, spec, &server).await?;
                        failovers.push((t, to));
                        match session.step(k + 1, t, &x, q, spec.step_timeout).await {
                            Ok(a) => a,
                            Err(e) => return Err(e.into()),
                        }
                    }
                    Err(ClientError::Rejected(_)) => {
                        errors += 1;
                        advance_sample(&mut *plant, &mut trace, &mut schedule, k, ts)?;
                        continue;
                    }
                    Err(e) => return Err(e.into()),
                };
                let rtt = tic.elapsed();
                rtts.push(rtt.as_secs_f64() * 1e6);
                schedule.insert(&a, t);
                trace.steps.push(record(&a, &x, q, rtt));
                advance_sample(&mut *plant, &mut trace, &mut schedule, k, ts)?;
            }
        }
        Mode::RealTime => {
            let epoch = Instant::now();
            let mut ticks = Ticker::start(epoch, Duration::from_secs_f64(ts), n);
            let mut sent: VecDeque<(u64, Instant, Vec<f64>, u16)> = VecDeque::new();
            ticks.next().await;
            let mut k = 0;
            while k < n {
                let t = k as f64 * ts;
                let tick = epoch + Duration::from_secs_f64(t);
                x.copy_from_slice(plant.state());
                let q = plant.location();
                // Timed before the publish: an action can arrive while the
                // publish is still being awaited, and a clock read after it
                // would leave that wait out of the round trip.
                let sent_at = Instant::now();
                session.publish(k + 1, t, &x, q).await?;
                sent.push_back((k + 1, sent_at, x.clone(), q));
                if sent.len() > 256 {
                    sent.pop_front();
                }
                // Take actions as they come until the next sample is due.
                let mut gone = None;
                loop {
                    tokio::select! {
                        ev = session.next_event() => match ev? {
                            Event::Action(a) => {
                                let now = t + tick.elapsed().as_secs_f64().min(ts);
                                schedule.insert(&a, now);
                                if let Some((_, at, xs, qs)) = sent.iter().find(|(s, ..)| *s == a.seq) {
                                    let rtt = at.elapsed();
                                    rtts.push(rtt.as_secs_f64() * 1e6);
                                    trace.steps.push(record(&a, xs, *qs, rtt));
                                }
                            }
                            Event::Error(_) => errors += 1,
                            Event::ServerGone => {
                                gone = Some(session.server().to_string());
                                break;
                            }
                        },
                        _ = ticks.next() => break,
                    }
                }
                let Some(gone) = gone else {
                    advance_sample(&mut *plant, &mut trace, &mut schedule, k, ts)?;
                    k += 1;
                    continue;
                };
                // The plant keeps moving on the wall clock, under the schedule
                // it has, while the session moves; the state of the sample in
                // which the new server answered goes out at once.
                let mut moving = std::pin::pin!(fail_over(&mut session, spec, &gone));
                let moved = loop {
                    tokio::select! {
                        to = &mut moving => break Some(to?),
                        _ = ticks.next() => {
                            advance_sample(&mut *plant, &mut trace, &mut schedule, k, ts)?;
                            k += 1;
                            if k == n {
                                break None;
                            }
                        }
                    }
                };
                if let Some(to) = moved {
                    failovers.push((t, to));
                }
            }
        }
    }
    trace.metric = plant.metric();
    trace.wall_s = started.elapsed().as_secs_f64();
    let (applied, partly_late, late) = (schedule.applied(), schedule.partly_late(), schedule.late());
    let errors = errors.max(session.error_samples());
    let (session_id, server) = (session.id().to_string(), session.server().to_string());
    let _ = session.close().await;
    let verdict = match (&spec.case, spec.goal_tolerance) {
        (Some(c), _) => Some(c.judge(&trace)),
        (None, Some(tol)) => {
            let e = sac_cases::case::final_error(&trace, &preset.goal);
            Some(Verdict::of(
                vec![
                    Check::bound(
                        "final_error",
                        e,
                        Limit::AtMost(tol),
                        format!("final error to the goal {e:.4} <= {tol} (angles wrapped)"),
                    ),
                    Check::bound(
                        "errors",
                        errors as f64,
                        Limit::AtMost(0.0),
                        format!("{errors} error samples from the server"),
                    ),
                ],
                e,
            ))
        }
        (None, None) => None,
    };
    // Fresh actions answer states sampled every t_s; the longest stretch of
    // plant time without one is the failover gap (t_s when nothing failed).
    let failovers: Vec<Failover> = failovers
        .into_iter()
        .map(|(t, to): (f64, String)| {
            let before = trace.steps.iter().rev().find(|s| s.t0 <= t).map_or(0.0, |s| s.t0);
            let after = trace.steps.iter().find(|s| s.t0 > t).map_or(f64::INFINITY, |s| s.t0);
            Failover {
                t,
                to,
                gap_s: after - before,
            }
        })
        .collect();
    let mut max_gap_s: f64 = 0.0;
    for w in trace.steps.windows(2) {
        max_gap_s = max_gap_s.max(w[1].t0 - w[0].t0);
    }
    if let (Some(last), Some(end)) = (trace.steps.last(), trace.plant.last()) {
        max_gap_s = max_gap_s.max(end.t - ts - last.t0);
    }
    Ok(PlantReport {
        session: session_id,
        server,
        trace,
        verdict,
        rtt_us: Percentiles::of_samples(rtts),
        applied,
        partly_late,
        late,
        errors,
        failovers,
        max_gap_s,
    })
}

/// Moves the plant through sample `k` to `(k + 1)·ts` under `schedule`,
/// records it, and forgets the windows that ended before the sample began.
fn advance_sample(
    plant: &mut dyn DynPlant,
    trace: &mut Trace,
    schedule: &mut ActionSchedule,
    k: u64,
    ts: f64,
) -> Result<(), SimError> {
    let end = plant.advance((k + 1) as f64 * ts, &Applied(schedule))?;
    trace.events += end.events;
    trace.zeno |= end.zeno;
    trace.grazing |= end.grazing;
    trace.record_plant(plant);
    schedule.prune_before(k as f64 * ts);
    Ok(())
}

/// Sample instants on the wall clock, `epoch + k·period` for k = 0..=n, from a
/// thread of their own. tokio's timer rounds every deadline up to a whole
/// millisecond, which at 1 kHz is a whole sample of jitter: states went out up
/// to a sample late and their actions missed the start of their window. The
/// OS sleep wakes within tens of microseconds.
struct Ticker {
    rx: tokio::sync::mpsc::Receiver<u64>,
}

impl Ticker {
    fn start(epoch: Instant, period: Duration, n: u64) -> Self {
        // A small buffer: a plant loop that falls behind catches up at once
        // (as with missed deadlines) instead of drifting without bound.
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        std::thread::Builder::new()
            .name("sac-plant-ticker".into())
            .spawn(move || {
                for k in 0..=n {
                    let at = epoch + period.mul_f64(k as f64);
                    let now = Instant::now();
                    if at > now {
                        std::thread::sleep(at - now);
                    }
                    if tx.blocking_send(k).is_err() {
                        break; // the plant stopped
                    }
                }
            })
            .expect("spawn the ticker thread");
        Self { rx }
    }

    /// Waits for the next instant (cancel-safe: usable in `select!`). Once the
    /// last one is taken it never resolves.
    async fn next(&mut self) {
        if self.rx.recv().await.is_none() {
            std::future::pending::<()>().await;
        }
    }
}

/// Moves the session off `gone` if the spec allows, else reports it gone.
async fn fail_over(session: &mut sac_client::Session, spec: &PlantSpec, gone: &str) -> Result<String, SimError> {
    let Some(within) = spec.failover else {
        return Err(ClientError::ServerGone {
            server: gone.to_string(),
        }
        .into());
    };
    match session.failover(within).await {
        Ok(to) => {
            tracing::warn!(from = %gone, to = %to, "server gone: session re-created");
            Ok(to)
        }
        Err(e) => {
            tracing::error!(error = %e, "server {gone} gone and no other server took the session");
            Err(ClientError::ServerGone {
                server: gone.to_string(),
            }
            .into())
        }
    }
}
