//! # sac-server: `sacd`, the Zenoh host of SAC controller sessions
//!
//! Clients create sessions (a registry model plus overrides of its preset),
//! publish plant states, and receive action triplets (u, λ, τ). The server
//! answers status queries in JSON so any Zenoh CLI can read them.
//!
//! ## Layout
//! - [`config`]: the configuration file and its documented defaults.
//! - [`session`]: one session: inbox (newest state wins), controller, counters.
//! - `ingest`: the state subscriber's callback: decode, validate, queue.
//! - `batch`: batch channels (many sessions' states in one sample, their
//!   actions back in another) and the compute threads' outboxes.
//! - `control`: queries: models, create/list, status, update/close.
//! - `convert`: wire types ↔ algorithm types (the only place naming both).
//! - [`stats`]: percentile rings and rate buckets.
//! - [`replay`]: a recording stepped again through the same code, offline.
//!
//! Recording (`sac-record`) hooks in where the session already is: `offer`
//! records a state, `compute` its action or failure, updates where they take
//! effect; the recorder's own thread does the writing.
//!
//! ## Threads and ownership
//! Zenoh's own threads run the state callback, which only decodes, checks and
//! stores the newest state. A fixed pool of compute threads steps controllers;
//! a session is in the work queue at most once, so exactly one thread steps it
//! at a time. One async task (the control loop in [`run`]) owns session
//! creation and removal and answers queries.

#![deny(missing_docs)]

mod batch;
pub mod catalogue;
pub mod config;
mod control;
mod convert;
mod ingest;
pub mod replay;
pub mod request;
pub mod session;
pub mod stats;

use std::collections::HashMap;
use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use sac_proto::{ErrorCode, ErrorReply, keys};
use zenoh::bytes::Encoding;
use zenoh::sample::SampleKind;

pub use config::ServerConfig;
use session::{EndReason, SessionRef, lock};

/// State shared by the control loop, the ingest callback and the compute pool.
#[derive(Debug)]
pub(crate) struct Shared {
    pub cfg: ServerConfig,
    pub id: String,
    pub ns: String,
    pub zenoh: zenoh::Session,
    pub sessions: RwLock<HashMap<String, SessionRef>>,
    pub queue: crossbeam_channel::Sender<SessionRef>,
    /// Errors raised inside zenoh callbacks, published by the control loop.
    pub errors: tokio::sync::mpsc::Sender<ingest::Report>,
    pub started: Instant,
    pub draining: AtomicBool,
    pub pool: Arc<PoolStats>,
    pub total_states: AtomicU64,
    /// Unknown session ids recently told so (throttling).
    pub unknown_told: Mutex<HashMap<String, Instant>>,
    /// The budget of unknown_session errors over all ids.
    pub unknown_bucket: Mutex<stats::Bucket>,
    /// The models, each with its measured time per prediction node.
    pub catalogue: Arc<catalogue::Catalogue>,
    /// The controller memory all sessions hold, bytes.
    pub memory_bytes: AtomicUsize,
    /// Other servers of the namespace whose liveliness tokens are up.
    pub peers: Mutex<std::collections::HashSet<String>>,
    /// Sessions that ended here, newest last (bounded): in a mesh only their
    /// last host may call them unknown.
    pub ended: Mutex<std::collections::VecDeque<String>>,
    pub rates: Mutex<Rates>,
    pub bincode_encoding: Encoding,
    /// Writes the recorded sessions' files (its own thread).
    pub recorder: Arc<sac_record::Recorder>,
    /// The batch channels clients opened.
    pub channels: batch::Channels,
    /// Channels just opened, for the control loop to declare their own
    /// subscribers.
    pub new_channels: tokio::sync::mpsc::Sender<Arc<batch::Channel>>,
}

/// What the compute threads add up. Kept apart from [`Shared`] so the threads
/// do not keep the work queue's sender alive at shutdown.
#[derive(Debug)]
pub(crate) struct PoolStats {
    pub busy_ns: AtomicU64,
    pub actions: AtomicU64,
    /// Per thread: when its running step started (ns after `epoch`), 0 when
    /// idle, so the load counts a step that has not finished yet.
    pub running: Vec<AtomicU64>,
    pub epoch: Instant,
    /// Set at shutdown: threads stop after their current step.
    pub stop: AtomicBool,
    /// Threads asleep waiting for work (past their spin).
    pub parked: AtomicUsize,
    /// Whether a short step may run on the thread that received its state
    /// (`compute_inline_us`): only where the compute threads spin, i.e.
    /// where a sleeping one is woken on another CPU.
    pub step_here: bool,
}

impl PoolStats {
    fn new(threads: usize, step_here: bool) -> Self {
        PoolStats {
            busy_ns: AtomicU64::new(0),
            actions: AtomicU64::new(0),
            running: (0..threads).map(|_| AtomicU64::new(0)).collect(),
            epoch: Instant::now(),
            stop: AtomicBool::new(false),
            parked: AtomicUsize::new(0),
            step_here,
        }
    }

    /// Counts one turn that began at `tic` and whether it published.
    pub fn took(&self, tic: Instant, published: bool) {
        self.busy_ns
            .fetch_add(tic.elapsed().as_nanos() as u64, Ordering::Relaxed);
        self.actions.fetch_add(u64::from(published), Ordering::Relaxed);
    }

    /// Every thread is asleep: handing it work costs a wake-up on another
    /// CPU, and nothing queued waits behind a step taken elsewhere.
    pub fn all_parked(&self) -> bool {
        self.parked.load(Ordering::Relaxed) == self.running.len()
    }

    /// Busy time of steps still running, ns.
    fn in_progress_ns(&self, now: Instant) -> u64 {
        let now = now.saturating_duration_since(self.epoch).as_nanos() as u64;
        self.running
            .iter()
            .map(|r| match r.load(Ordering::Relaxed) {
                0 => 0,
                t => now.saturating_sub(t),
            })
            .sum()
    }
}

/// Rates measured over the last second.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Rates {
    pub load: f64,
    pub states_per_s: f64,
    pub actions_per_s: f64,
}

impl Shared {
    pub fn session(&self, id: &str) -> Option<SessionRef> {
        self.sessions.read().unwrap_or_else(|e| e.into_inner()).get(id).cloned()
    }

    pub fn session_count(&self) -> usize {
        self.sessions.read().unwrap_or_else(|e| e.into_inner()).len()
    }

    pub fn all_sessions(&self) -> Vec<SessionRef> {
        let mut v: Vec<SessionRef> = self
            .sessions
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .cloned()
            .collect();
        v.sort_by(|a, b| a.id.cmp(&b.id));
        v
    }

    /// Removes a session and tells its client why.
    /// Whether this server may answer "unknown session" for `id`: when it is
    /// the namespace's only server, or the session ended here. Otherwise
    /// another server may host it, and silence lets that one answer.
    pub fn may_deny(&self, id: &str) -> bool {
        lock(&self.peers).is_empty() || lock(&self.ended).iter().any(|e| e == id)
    }

    pub async fn end(&self, id: &str, reason: EndReason) {
        let removed = self.sessions.write().unwrap_or_else(|e| e.into_inner()).remove(id);
        if let Some(s) = removed {
            self.memory_bytes
                .fetch_sub(lock(&s.view).memory_bytes, Ordering::Relaxed);
            {
                let mut ended = lock(&self.ended);
                if ended.len() >= 4096 {
                    ended.pop_front();
                }
                ended.push_back(id.to_string());
            }
            s.closed.store(true, Ordering::Release);
            s.end_recording(reason);
            // Undeclaring its subscriber breaks the callback's reference cycle.
            drop(lock(&s.state_sub).take());
            tracing::info!(session = %id, model = %s.entry.info.name, "session ended: {}", reason.describe());
            if reason != EndReason::Closed {
                let code = if reason == EndReason::Shutdown {
                    ErrorCode::ShuttingDown
                } else {
                    ErrorCode::UnknownSession
                };
                let e = ErrorReply::new(code, format!("session ended: {}", reason.describe()));
                let payload = sac_proto::codec::encode(&e, sac_proto::Format::Json);
                let tag = s.error_tag(&payload);
                let _ = s
                    .error_pub
                    .put(payload)
                    .encoding(sac_proto::codec::JSON_ENCODING)
                    .attachment(tag.to_vec())
                    .await;
            }
        }
    }
}

fn next_job(rx: &crossbeam_channel::Receiver<SessionRef>, spin: Duration, pool: &PoolStats) -> Option<SessionRef> {
    if !spin.is_zero() {
        let until = Instant::now() + spin;
        loop {
            match rx.try_recv() {
                Ok(s) => return Some(s),
                Err(crossbeam_channel::TryRecvError::Disconnected) => return None,
                Err(crossbeam_channel::TryRecvError::Empty) if Instant::now() < until => std::hint::spin_loop(),
                Err(crossbeam_channel::TryRecvError::Empty) => break,
            }
        }
    }
    // Wakes now and then to see the stop flag (the threads hold a sender, to
    // requeue, so the channel never disconnects while they run).
    pool.parked.fetch_add(1, Ordering::Relaxed);
    let job = loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(s) => break Some(s),
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break None,
            Err(crossbeam_channel::RecvTimeoutError::Timeout) if pool.stop.load(Ordering::Acquire) => break None,
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
        }
    };
    pool.parked.fetch_sub(1, Ordering::Relaxed);
    job
}

fn compute_worker(
    me: usize,
    rx: crossbeam_channel::Receiver<SessionRef>,
    tx: crossbeam_channel::Sender<SessionRef>,
    stats: Arc<PoolStats>,
    spin: Duration,
    mut out: batch::Outbox,
) {
    loop {
        if stats.stop.load(Ordering::Acquire) {
            break;
        }
        // Batched actions go out before this thread waits for work: none is
        // held while the thread is idle.
        let job = match rx.try_recv() {
            Ok(s) => Some(s),
            Err(_) => {
                out.flush();
                next_job(&rx, spin, &stats)
            }
        };
        let Some(s) = job else { break };
        let tic = Instant::now();
        let since = tic.saturating_duration_since(stats.epoch).as_nanos().max(1) as u64;
        stats.running[me].store(since, Ordering::Relaxed);
        let (published, more) = s.process(&mut out);
        if !out.is_empty() && out.due(Instant::now()) {
            out.flush();
        }
        stats.running[me].store(0, Ordering::Relaxed);
        stats.took(tic, published);
        if more {
            // To the back of the queue: one step per turn, round robin.
            let _ = tx.send(s);
        }
    }
    out.flush();
}

/// Runs the server on `zenoh` until `shutdown` resolves, then stops cleanly:
/// stops accepting sessions, tells every client, and closes the session.
///
/// # Errors
/// Fails when a declaration on `zenoh` fails (at startup).
pub async fn run(zenoh: zenoh::Session, cfg: ServerConfig, shutdown: impl Future<Output = ()>) -> Result<()> {
    cfg.validate()?;
    let id = cfg.server_id();
    let ns = cfg.namespace.clone();
    let threads = match cfg.compute_threads {
        0 => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        n => n,
    };
    let (qtx, qrx) = crossbeam_channel::unbounded();
    let models_cfg = cfg.models.clone();
    let catalogue = tokio::task::spawn_blocking(move || catalogue::Catalogue::load(&models_cfg))
        .await
        .context("loading the models failed")??;
    let (etx, mut erx) = tokio::sync::mpsc::channel(1024);
    let (ctx, mut crx) = tokio::sync::mpsc::channel(cfg.limits.max_batch_channels.min(4096));
    let unknown_rate = cfg.limits.unknown_session_errors_per_s;
    let max_batch_channels = cfg.limits.max_batch_channels;
    let recorder = Arc::new(sac_record::Recorder::start(cfg.record.recorder()).context("cannot start the recorder")?);
    // Spinning pays only while another core can hand work over; on one
    // (a daemon pinned to a core) it takes the CPU from the threads that
    // receive the states.
    let spin = match std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) {
        1 => Duration::ZERO,
        _ => Duration::from_micros(cfg.compute_spin_us),
    };
    let step_here = !spin.is_zero() && cfg.compute_inline_us > 0;
    let shared = Arc::new(Shared {
        cfg,
        id: id.clone(),
        ns: ns.clone(),
        zenoh: zenoh.clone(),
        sessions: RwLock::new(HashMap::new()),
        queue: qtx,
        errors: etx,
        started: Instant::now(),
        draining: AtomicBool::new(false),
        pool: Arc::new(PoolStats::new(threads, step_here)),
        total_states: AtomicU64::new(0),
        unknown_told: Mutex::new(HashMap::new()),
        unknown_bucket: Mutex::new(stats::Bucket::new(unknown_rate)),
        catalogue: Arc::new(catalogue),
        memory_bytes: AtomicUsize::new(0),
        peers: Mutex::new(std::collections::HashSet::new()),
        ended: Mutex::new(std::collections::VecDeque::new()),
        rates: Mutex::new(Rates::default()),
        bincode_encoding: Encoding::from(sac_proto::codec::BINCODE_ENCODING),
        recorder: recorder.clone(),
        channels: batch::Channels::new(max_batch_channels, Instant::now()),
        new_channels: ctx,
    });
    let workers: Vec<_> = (0..threads)
        .map(|i| {
            let (rx, tx, stats) = (qrx.clone(), shared.queue.clone(), shared.pool.clone());
            let out = batch::Outbox::new(zenoh.clone());
            std::thread::Builder::new()
                .name(format!("sac-compute-{i}"))
                .spawn(move || compute_worker(i, rx, tx, stats, spin, out))
        })
        .collect::<std::io::Result<_>>()
        .context("cannot start compute threads")?;
    drop(qrx);

    let z = |e: zenoh::Error| anyhow::anyhow!("{e}");
    let state_sub = if shared.cfg.answer_unknown_sessions {
        let sh = shared.clone();
        Some(
            zenoh
                .declare_subscriber(keys::all_states(&ns))
                .callback(move |sample| ingest::on_unknown_state(&sh, sample))
                .await
                .map_err(z)?,
        )
    } else {
        None
    };
    let batch_sub = {
        let sh = shared.clone();
        zenoh
            .declare_subscriber(keys::all_batch_states(&ns, &id))
            .callback(move |sample| ingest::on_batch(&sh, sample))
            .await
            .map_err(z)?
    };
    let models_q = zenoh.declare_queryable(keys::models(&ns)).await.map_err(z)?;
    let sessions_q = zenoh.declare_queryable(keys::sessions(&ns, &id)).await.map_err(z)?;
    let create_q = zenoh.declare_queryable(keys::create(&ns, &id)).await.map_err(z)?;
    let create_as_q = zenoh
        .declare_queryable(keys::create_as(&ns, &id, "*"))
        .await
        .map_err(z)?;
    let model_q = zenoh.declare_queryable(keys::model_admin(&ns, &id)).await.map_err(z)?;
    let status_q = zenoh
        .declare_queryable(keys::server_status(&ns, &id))
        .await
        .map_err(z)?;
    let ses_status_q = zenoh
        .declare_queryable(keys::all_session_status(&ns))
        .await
        .map_err(z)?;
    let control_q = zenoh.declare_queryable(keys::control(&ns, "*")).await.map_err(z)?;
    let clients = zenoh
        .liveliness()
        .declare_subscriber(keys::all_clients_alive(&ns))
        .await
        .map_err(z)?;
    let token = zenoh
        .liveliness()
        .declare_token(keys::server_alive(&ns, &id))
        .await
        .map_err(z)?;
    let servers = zenoh
        .liveliness()
        .declare_subscriber(keys::all_servers_alive(&ns))
        .history(true)
        .await
        .map_err(z)?;
    let _echo = if shared.cfg.bench_echo {
        let pong = zenoh
            .declare_publisher(format!("{ns}/bench/pong"))
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .priority(zenoh::qos::Priority::RealTime)
            .await
            .map_err(z)?;
        let sub = zenoh
            .declare_subscriber(format!("{ns}/bench/ping"))
            .callback(move |s| {
                use zenoh::Wait;
                let _ = pong.put(s.payload().clone()).encoding(s.encoding().clone()).wait();
            })
            .await
            .map_err(z)?;
        Some(sub)
    } else {
        None
    };
    tracing::info!(server = %id, namespace = %ns, compute_threads = threads, "sacd ready");

    let mut lease_tick = tokio::time::interval(Duration::from_millis(50));
    let mut rate_tick = tokio::time::interval(Duration::from_secs(1));
    let mut last_rates = (Instant::now(), 0u64, 0u64, 0u64);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            Ok(q) = models_q.recv_async() => control::reply_raw(&q, &keys::models(&ns), &shared.catalogue.json()).await,
            Ok(q) = model_q.recv_async() => control::model_admin(&shared, q).await,
            Ok(q) = sessions_q.recv_async() => control::sessions(&shared, q).await,
            Ok(q) = create_q.recv_async() => control::create_query(&shared, q).await,
            Ok(q) = create_as_q.recv_async() => control::create_query(&shared, q).await,
            Ok(q) = status_q.recv_async() => control::server_status(&shared, q).await,
            Ok(q) = ses_status_q.recv_async() => control::session_status(&shared, q).await,
            Ok(q) = control_q.recv_async() => control::control(&shared, q).await,
            Ok(s) = clients.recv_async() => {
                if s.kind() == SampleKind::Delete
                    && let Some(client) = keys::client_of_alive_key(&ns, s.key_expr().as_str())
                {
                    let owned: Vec<String> = shared
                        .all_sessions()
                        .into_iter()
                        .filter(|x| x.owner.as_deref() == Some(client))
                        .map(|x| x.id.clone())
                        .collect();
                    for sid in owned {
                        shared.end(&sid, EndReason::OwnerGone).await;
                    }
                }
            }
            Ok(s) = servers.recv_async() => {
                if let Some(other) = keys::server_of_alive_key(&ns, s.key_expr().as_str())
                    && other != id
                {
                    let mut peers = lock(&shared.peers);
                    if s.kind() == SampleKind::Delete {
                        peers.remove(other);
                    } else {
                        peers.insert(other.to_string());
                    }
                    tracing::debug!(peers = peers.len(), "{other} {}", if s.kind() == SampleKind::Delete { "left" } else { "joined" });
                }
            }
            Some(c) = crx.recv() => {
                let (sh, ch) = (shared.clone(), c.clone());
                match zenoh
                    .declare_subscriber(keys::batch_state(&ns, &id, &c.id))
                    .callback(move |sample| ingest::on_channel_batch(&sh, &ch, sample))
                    .await
                {
                    Ok(sub) => *lock(&c.subscriber) = Some(sub),
                    Err(e) => tracing::warn!(channel = %c.id, "cannot declare the channel's subscriber: {e}"),
                }
            }
            Some(r) = erx.recv() => {
                let payload = sac_proto::codec::encode(&r.error, sac_proto::Format::Json);
                let put = zenoh
                    .put(r.key, payload.clone())
                    .encoding(sac_proto::codec::JSON_ENCODING)
                    .congestion_control(zenoh::qos::CongestionControl::Drop);
                let put = match &r.session {
                    Some(s) => put.attachment(s.error_tag(&payload).to_vec()),
                    None => put, // no session, no key: the client treats it as advisory
                };
                if let Err(err) = put.await {
                    tracing::warn!("cannot publish error: {err}");
                }
            }
            _ = lease_tick.tick() => {
                let now = Instant::now();
                let expired: Vec<String> = shared
                    .all_sessions()
                    .into_iter()
                    .filter(|s| s.lease.expired(now))
                    .map(|s| s.id.clone())
                    .collect();
                for sid in expired {
                    shared.end(&sid, EndReason::LeaseExpired).await;
                }
                shared.channels.sweep(now);
            }
            _ = rate_tick.tick() => {
                let now = Instant::now();
                let (busy, st, ac) = (
                    shared.pool.busy_ns.load(Ordering::Relaxed) + shared.pool.in_progress_ns(now),
                    shared.total_states.load(Ordering::Relaxed),
                    shared.pool.actions.load(Ordering::Relaxed),
                );
                let dt = now.saturating_duration_since(last_rates.0).as_secs_f64().max(1e-3);
                *lock(&shared.rates) = Rates {
                    load: busy.saturating_sub(last_rates.1) as f64 * 1e-9 / dt / threads as f64,
                    states_per_s: (st - last_rates.2) as f64 / dt,
                    actions_per_s: (ac - last_rates.3) as f64 / dt,
                };
                last_rates = (now, busy, st, ac);
            }
        }
    }

    // Stop accepting, tell every client, then let the compute pool drain.
    tracing::info!(server = %id, "shutting down");
    shared.draining.store(true, Ordering::Release);
    drop(sessions_q);
    drop(create_q);
    drop(create_as_q);
    drop(model_q);
    drop(state_sub);
    drop(batch_sub);
    shared.channels.close();
    for s in shared.all_sessions() {
        shared.end(&s.id, EndReason::Shutdown).await;
    }
    drop((models_q, status_q, ses_status_q, control_q, clients, token));
    // Every session is closed, so queued work is skipped; a running step ends
    // at its deadline at the latest.
    shared.pool.stop.store(true, Ordering::Release);
    let grace = Duration::from_secs_f64(shared.cfg.budget.step_deadline_ms * 1e-3) + Duration::from_millis(500);
    drop(shared);
    let join = tokio::task::spawn_blocking(move || {
        for w in workers {
            let _ = w.join();
        }
        // After the last step: every record is in the queue, written in order.
        recorder.stop();
    });
    if tokio::time::timeout(grace, join).await.is_err() {
        tracing::warn!(
            "compute threads did not stop within {} ms; exiting anyway",
            grace.as_millis()
        );
    }
    zenoh.close().await.map_err(z)?;
    Ok(())
}
