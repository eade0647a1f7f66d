//! One controller session: its inbox (the newest state), its controller core,
//! its publishers and its counters.
//!
//! Ownership: the ingest callback writes the inbox; exactly one compute thread
//! at a time takes one state from it and steps the controller under the core
//! lock (the `queued` flag keeps a session in the work queue at most once, and
//! a session with more work goes to the back of the queue: round robin). The
//! control loop never waits on the core lock: status reads the `view`, and an
//! update that finds the core busy is left in `update` for the compute thread
//! to swap in before its next step.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use sac_core::{DynController, DynOutcome, SacError};
use sac_models::{ModelEntry, Preset};
use sac_proto::auth::{SessionKey, Signer};
use sac_proto::codec::{self, Format};
use sac_proto::{ActionMsg, Counters, ErrorCode, ErrorReply, Param, SessionStatus, SessionSummary, StateMsg, keys};
use sac_record::{ActionRecord, EndRecord, ErrorRecord, Record, SessionRecorder, StateRecord, UpdateRecord, unix_ns};
use zenoh::Wait;
use zenoh::pubsub::Publisher;

use crate::batch::{Channel, Outbox};
use crate::convert;
use crate::request::Options;
use crate::stats::{Bucket, Ring};

/// Steps a session takes on compute threads before it may step inline.
pub(crate) const INLINE_AFTER: u64 = 8;
/// Of those, the first ones, run cold (caches, page faults), which do not
/// count towards its slowest step; the rest do.
const COLD_STEPS: u64 = 3;

/// Locks a mutex, recovering the data if a thread panicked while holding it:
/// a panic in one session must not take the daemon down.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A state waiting to be computed.
#[derive(Debug)]
pub struct Pending {
    /// The plant's sequence number.
    pub seq: u64,
    /// Plant time.
    pub t: f64,
    /// State.
    pub x: Vec<f64>,
    /// Location.
    pub q: u16,
    /// When the sample reached the server.
    pub arrived: Instant,
    /// The batch channel it came on, where its action goes back (`None`:
    /// the session's own keys).
    pub(crate) route: Option<Arc<Channel>>,
}

/// The ingest side of a session.
#[derive(Debug)]
pub struct Inbox {
    /// The newest state not yet computed (newer states replace it).
    pub pending: Option<Pending>,
    /// The largest accepted seq.
    pub last_seq: Option<u64>,
    /// The rate limit.
    pub bucket: Bucket,
    /// A spare state vector, so steady-state ingest does not allocate.
    pub spare: Vec<f64>,
}

/// The compute side of a session.
pub struct Core {
    /// The controller.
    pub controller: Box<dyn DynController>,
    /// Its prediction horizon, s (bounds the adaptive t_calc).
    pub horizon: f64,
    /// The plant's sampling time, s (the deadline when t_calc = 0).
    pub sample_time: f64,
    /// Reused step outcome.
    pub outcome: DynOutcome,
    /// Reused action message and its encoding buffer.
    pub action: ActionMsg,
    buf: Vec<u8>,
    /// The preset's own t_calc, the floor of the adaptive one.
    pub t_calc_base: f64,
    /// The t_calc in use.
    pub t_calc: f64,
    /// Whether t_calc follows the measured latency.
    pub adapt: bool,
}

impl std::fmt::Debug for Core {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Core")
            .field("t_calc", &self.t_calc)
            .field("adapt", &self.adapt)
            .finish_non_exhaustive()
    }
}

/// A new controller from an update, waiting for the compute thread.
pub struct Update {
    /// The controller built from the updated parameters.
    pub controller: Box<dyn DynController>,
    /// Their horizon, sample time and t_calc.
    pub horizon: f64,
    /// Sample time, s.
    pub sample_time: f64,
    /// t_calc, s.
    pub t_calc: f64,
    /// Adaptive t_calc.
    pub adapt: bool,
    /// The overrides asked for and the parameters in force after them (for
    /// the recording).
    pub overrides: Vec<Param>,
    /// All parameters after the update.
    pub params: Vec<Param>,
}

impl std::fmt::Debug for Update {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Update")
            .field("t_calc", &self.t_calc)
            .finish_non_exhaustive()
    }
}

impl Core {
    /// Swaps in an update's controller, keeping the committed schedule.
    pub fn apply(&mut self, u: Update) {
        let mut controller = u.controller;
        carry_schedule(&*self.controller, &mut *controller);
        self.controller = controller;
        self.horizon = u.horizon;
        self.sample_time = u.sample_time;
        self.t_calc_base = u.t_calc;
        self.t_calc = u.t_calc;
        self.adapt = u.adapt;
    }
}

/// Keeps a copy of `a` as the session's last action, reusing the copy's
/// vector: the compute threads must not allocate per action for the status.
fn keep_last(last: &mut Option<ActionMsg>, a: &ActionMsg) {
    match last {
        Some(l) => l.copy_from(a),
        None => *last = Some(a.clone()),
    }
}

/// What an updated controller takes over from the one it replaces: the
/// committed action schedule (so the plant's current action stands).
pub fn carry_schedule(old: &dyn DynController, new: &mut dyn DynController) {
    new.import_schedule(&old.export_schedule());
}

/// What the control loop reads and writes without touching the core: the
/// parameters in force (or accepted and about to be) and the t_calc in use.
#[derive(Debug)]
pub struct View {
    /// The latest accepted parameters (updates build on these).
    pub preset: Preset,
    /// Their wire form.
    pub params: Vec<Param>,
    /// The t_calc in use.
    pub t_calc: f64,
    /// The server-side options in force (whether t_calc adapts; the clock).
    pub opts: Options,
    /// The admission estimate of one step, s.
    pub step_estimate_s: f64,
    /// The controller's memory, bytes.
    pub memory_bytes: usize,
}

/// An idle lease: the time of the last accepted state, lock-free, and the
/// rule that ends the session after `lease` without one. Every method takes
/// the time, so the rule is tested with made-up instants instead of sleeps.
#[derive(Debug)]
pub struct Lease {
    /// The server's start: `last_ns` counts from it.
    epoch: Instant,
    /// Nanoseconds after `epoch` of the last accepted state (or the creation).
    last_ns: AtomicU64,
    /// How long without a state ends the session.
    lease: Duration,
}

impl Lease {
    /// A lease that starts at `now`.
    pub fn new(epoch: Instant, now: Instant, lease: Duration) -> Self {
        let l = Lease {
            epoch,
            last_ns: AtomicU64::new(0),
            lease,
        };
        l.touch(now);
        l
    }

    /// A state was accepted at `now`.
    pub fn touch(&self, now: Instant) {
        let ns = now
            .saturating_duration_since(self.epoch)
            .as_nanos()
            .min(u64::MAX as u128) as u64;
        self.last_ns.store(ns, Ordering::Relaxed);
    }

    /// How long since the last state, at `now`.
    pub fn idle(&self, now: Instant) -> Duration {
        let last = Duration::from_nanos(self.last_ns.load(Ordering::Relaxed));
        now.saturating_duration_since(self.epoch).saturating_sub(last)
    }

    /// Whether the session has gone longer than its lease without a state.
    pub fn expired(&self, now: Instant) -> bool {
        self.idle(now) > self.lease
    }
}

/// Counters, updated lock-free.
#[derive(Debug, Default)]
pub struct Count {
    /// States accepted.
    pub states: AtomicU64,
    /// Actions published.
    pub actions: AtomicU64,
    /// States replaced by a newer one before they were computed.
    pub skipped: AtomicU64,
    /// States dropped for a seq not above the last one.
    pub stale: AtomicU64,
    /// States rejected (malformed, wrong size, non-finite, rate limited, too large).
    pub rejected: AtomicU64,
    /// Steps that found no improving action.
    pub no_action: AtomicU64,
    /// Actions published later than their deadline.
    pub deadline_misses: AtomicU64,
    /// Steps that failed.
    pub errors: AtomicU64,
    /// States and control requests without the owner capability.
    pub not_owner: AtomicU64,
    /// Steps interrupted at the step deadline.
    pub timeouts: AtomicU64,
}

/// What the status reply reports about recent steps.
#[derive(Debug, Default)]
pub struct Recent {
    /// Step compute times, µs.
    pub compute: Ring,
    /// State arrival to action publication, µs.
    pub latency: Ring,
    /// The last step.
    pub last: Option<ActionMsg>,
}

/// Why a session ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EndReason {
    /// Its client asked.
    Closed,
    /// No state within the lease.
    LeaseExpired,
    /// Its client's liveliness token disappeared.
    OwnerGone,
    /// The server is stopping.
    Shutdown,
}

impl EndReason {
    /// Human-readable reason.
    pub fn describe(self) -> &'static str {
        match self {
            EndReason::Closed => "closed by its client",
            EndReason::LeaseExpired => "lease expired without states",
            EndReason::OwnerGone => "its client's liveliness token disappeared",
            EndReason::Shutdown => "the server is shutting down",
        }
    }
}

/// When each error code was last reported: one slot per code of
/// [`ErrorCode::ALL`], indexed by its number (1 to 20), and how long a code
/// stays quiet after it was reported (`limits.error_interval_ms`: a flood of
/// bad states must not become a flood of errors).
#[derive(Debug)]
pub struct ErrorThrottle {
    interval: Duration,
    last: Mutex<[Option<Instant>; ErrorCode::ALL.len() + 1]>,
}

impl Default for ErrorThrottle {
    /// The default interval, 100 ms.
    fn default() -> Self {
        ErrorThrottle::new(Duration::from_millis(100))
    }
}

impl ErrorThrottle {
    /// A throttle that reports each code at most once per `interval`.
    pub fn new(interval: Duration) -> Self {
        ErrorThrottle {
            interval,
            last: Mutex::new([None; ErrorCode::ALL.len() + 1]),
        }
    }

    /// Whether an error of `code` may be reported at `now`, recording it if so.
    pub fn may_report(&self, code: ErrorCode, now: Instant) -> bool {
        let mut last = lock(&self.last);
        let slot = &mut last[code.code() as usize];
        match slot {
            Some(t) if now.saturating_duration_since(*t) < self.interval => false,
            _ => {
                *slot = Some(now);
                true
            }
        }
    }
}

/// The error a failed step reports.
pub fn step_error(e: SacError) -> ErrorReply {
    let (code, text) = match e {
        SacError::NonFiniteState { .. } | SacError::NonFiniteTime => (ErrorCode::NonFinite, e.to_string()),
        SacError::StateDimension { .. } | SacError::UnknownLocation(_) => (ErrorCode::DimensionMismatch, e.to_string()),
        SacError::TimeResolution { .. } => (
            ErrorCode::InvalidParams,
            format!("{e}: shift the plant's clock so its times stay small"),
        ),
        SacError::Diverged { .. } => (ErrorCode::Internal, e.to_string()),
    };
    ErrorReply::new(code, format!("step failed: {text}"))
}

/// One session.
pub struct Session {
    /// Unguessable id (128 random bits, hex).
    pub id: String,
    /// The registry entry.
    pub entry: Arc<ModelEntry>,
    /// The model's measured time per prediction node, ns (admission of updates).
    pub node_ns: f64,
    /// The preset it started from.
    pub preset_name: String,
    /// The creating client's id, if it gave one.
    pub owner: Option<String>,
    /// Tags the owner's states and control requests must carry, and the
    /// server's actions and errors do (never shown in status or listings).
    state_sig: Signer,
    control_sig: Signer,
    action_sig: Signer,
    error_sig: Signer,
    /// State and control dimensions, locations.
    pub nx: usize,
    /// Control dimension.
    pub nu: usize,
    /// Number of hybrid locations.
    pub locations: usize,
    /// The encoding of its actions.
    pub format: Format,
    /// Lease without states, ms.
    pub lease_ms: u32,
    /// When the last state came, against the lease.
    pub lease: Lease,
    /// A step still running after this long is interrupted.
    pub step_deadline: Duration,
    /// Creation time.
    pub created: Instant,
    /// In the work queue.
    pub queued: AtomicBool,
    /// The longest step after the first [`COLD_STEPS`], µs (steps that
    /// failed or timed out included): only a session whose steps are all
    /// short is stepped on the thread that received its state
    /// ([`Session::may_step_inline`]).
    slowest_us: AtomicU64,
    /// Ended: no more work.
    pub closed: AtomicBool,
    /// The inbox.
    pub inbox: Mutex<Inbox>,
    /// The controller (compute threads; the control loop only try-locks it).
    pub core: Mutex<Core>,
    /// Parameters and t_calc for status and updates.
    pub view: Mutex<View>,
    /// An update the compute thread swaps in before its next step.
    pub update: Mutex<Option<Update>>,
    /// Counters.
    pub count: Count,
    /// Recent steps.
    pub recent: Mutex<Recent>,
    errors: ErrorThrottle,
    /// Publisher of actions.
    pub action_pub: Publisher<'static>,
    /// Publisher of errors.
    pub error_pub: Publisher<'static>,
    /// The session's own state subscriber (set once declared).
    pub state_sub: Mutex<Option<zenoh::pubsub::Subscriber<()>>>,
    /// The zenoh session, for timestamps.
    pub zenoh: zenoh::Session,
    /// Network allowance added to the latency for adaptive t_calc, s.
    pub allowance_s: f64,
    /// Its recording, when it is recorded.
    pub recording: Option<SessionRecorder>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("id", &self.id)
            .field("model", &self.entry.info.name)
            .finish_non_exhaustive()
    }
}

/// What a session is built from.
pub struct Spec {
    /// Session id.
    pub id: String,
    /// Registry entry.
    pub entry: Arc<ModelEntry>,
    /// Its time per prediction node, ns.
    pub node_ns: f64,
    /// Preset name.
    pub preset_name: String,
    /// Resolved preset.
    pub preset: Preset,
    /// The controller built from it.
    pub controller: Box<dyn DynController>,
    /// Owner client id.
    pub owner: Option<String>,
    /// The session key (the owner's capability).
    pub key: SessionKey,
    /// The namespace, for the keys the tags are bound to.
    pub ns: String,
    /// Action encoding.
    pub format: Format,
    /// Lease, ms.
    pub lease_ms: u32,
    /// Max state rate, Hz.
    pub max_rate_hz: f64,
    /// Server-side options (adaptive t_calc, clock).
    pub opts: Options,
    /// Allowance, s.
    pub allowance_s: f64,
    /// Step deadline.
    pub step_deadline: Duration,
    /// Error samples per code at most this often.
    pub error_interval: Duration,
    /// Admission estimate of a step, s.
    pub step_estimate_s: f64,
    /// Controller memory, bytes.
    pub memory_bytes: usize,
    /// Its recording, when it is recorded.
    pub recording: Option<SessionRecorder>,
}

impl std::fmt::Debug for Spec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Spec")
            .field("id", &self.id)
            .field("model", &self.entry.info.name)
            .finish_non_exhaustive()
    }
}

impl Session {
    /// A new session with its publishers declared.
    pub fn new(
        spec: Spec,
        epoch: Instant,
        zenoh: zenoh::Session,
        action_pub: Publisher<'static>,
        error_pub: Publisher<'static>,
    ) -> Self {
        let nx = spec.controller.state_dim();
        let nu = spec.controller.control_dim();
        let t_calc = spec.preset.sac.t_calc;
        let sample_time = spec.preset.sac.sample_time;
        let horizon = spec.preset.sac.horizon;
        let now = Instant::now();
        let sig = |k: String| spec.key.signer(&k);
        Session {
            state_sig: sig(keys::state(&spec.ns, &spec.id)),
            control_sig: sig(keys::control(&spec.ns, &spec.id)),
            action_sig: sig(keys::action(&spec.ns, &spec.id)),
            error_sig: sig(keys::error(&spec.ns, &spec.id)),
            id: spec.id,
            entry: spec.entry,
            node_ns: spec.node_ns,
            preset_name: spec.preset_name,
            owner: spec.owner,
            nx,
            nu,
            locations: spec.controller.locations(),
            format: spec.format,
            lease_ms: spec.lease_ms,
            step_deadline: spec.step_deadline,
            created: now,
            lease: Lease::new(epoch, now, Duration::from_millis(u64::from(spec.lease_ms))),
            queued: AtomicBool::new(false),
            slowest_us: AtomicU64::new(0),
            closed: AtomicBool::new(false),
            inbox: Mutex::new(Inbox {
                pending: None,
                last_seq: None,
                bucket: Bucket::new(spec.max_rate_hz),
                spare: Vec::with_capacity(nx),
            }),
            view: Mutex::new(View {
                params: crate::request::params_in_force(&spec.preset, spec.opts),
                preset: spec.preset,
                t_calc,
                opts: spec.opts,
                step_estimate_s: spec.step_estimate_s,
                memory_bytes: spec.memory_bytes,
            }),
            update: Mutex::new(None),
            core: Mutex::new(Core {
                controller: spec.controller,
                horizon,
                sample_time,
                outcome: DynOutcome::default(),
                action: convert::empty_action(),
                buf: Vec::with_capacity(256),
                t_calc_base: t_calc,
                t_calc,
                adapt: spec.opts.adapt,
            }),
            count: Count::default(),
            recent: Mutex::new(Recent::default()),
            errors: ErrorThrottle::new(spec.error_interval),
            action_pub,
            error_pub,
            state_sub: Mutex::new(None),
            zenoh,
            allowance_s: spec.allowance_s,
            recording: spec.recording,
        }
    }

    /// Whether `tag` (a state's attachment, or its batch entry's tag) is the
    /// owner's tag of its payload.
    pub fn authentic_state(&self, payload: &[u8], tag: Option<&[u8]>) -> bool {
        self.state_sig.verify(payload, tag)
    }

    /// Whether a control request's attachment is the owner's tag of its payload.
    pub fn authentic_control(&self, payload: &[u8], attachment: Option<&zenoh::bytes::ZBytes>) -> bool {
        self.control_sig
            .verify(payload, attachment.map(|a| a.to_bytes()).as_deref())
    }

    /// The tag the server attaches to an error sample of this session.
    pub fn error_tag(&self, payload: &[u8]) -> [u8; sac_proto::auth::TAG_LEN] {
        self.error_sig.tag(payload)
    }

    /// Changes the state rate limit (after an update changed the sample time).
    pub fn set_rate(&self, hz: f64) {
        lock(&self.inbox).bucket = Bucket::new(hz);
    }

    /// Seconds since the last accepted state (or creation).
    pub fn idle(&self, now: Instant) -> Duration {
        self.lease.idle(now)
    }

    /// Accepts a decoded state into the inbox, or says why not. Returns whether
    /// the session must be queued for compute.
    pub(crate) fn offer(&self, msg: StateMsg, now: Instant, route: Option<Arc<Channel>>) -> Result<bool, ErrorReply> {
        crate::request::check_state(&msg, self.nx, self.locations, &self.entry.info.name)?;
        let reject = |code, text: String| ErrorReply::new(code, text).with_seq(msg.seq);
        let mut inbox = lock(&self.inbox);
        if let Some(last) = inbox.last_seq
            && msg.seq <= last
        {
            self.count.stale.fetch_add(1, Ordering::Relaxed);
            return Err(reject(
                ErrorCode::OutOfOrder,
                format!("seq {} is not above the last accepted {last}", msg.seq),
            ));
        }
        if !inbox.bucket.take(now) {
            return Err(reject(
                ErrorCode::RateLimited,
                "states arrive faster than this server's limit".into(),
            ));
        }
        inbox.last_seq = Some(msg.seq);
        // Counted before a compute thread can see it: a status read right
        // after the client got this state's action must include it.
        self.count.states.fetch_add(1, Ordering::Relaxed);
        let mut x = std::mem::take(&mut inbox.spare);
        x.clear();
        x.extend_from_slice(&msg.x);
        // Queued before the session can be: the state precedes its action
        // in the recording.
        if let Some(r) = &self.recording {
            r.record(Record::State(StateRecord {
                seq: msg.seq,
                t: msg.t,
                x: msg.x,
                q: msg.q,
                received_ns: unix_ns(),
            }));
        }
        if let Some(old) = inbox.pending.replace(Pending {
            seq: msg.seq,
            t: msg.t,
            x,
            q: msg.q,
            arrived: now,
            route,
        }) {
            self.count.skipped.fetch_add(1, Ordering::Relaxed);
            inbox.spare = old.x;
        }
        drop(inbox);
        self.lease.touch(now);
        Ok(!self.queued.swap(true, Ordering::AcqRel))
    }

    /// Whether an error of this code may be published now (throttling),
    /// noting it; an error that may be is also recorded.
    pub fn may_report(&self, e: &ErrorReply, now: Instant) -> bool {
        let may = self.errors.may_report(e.code, now);
        if may {
            self.record_error(e, false);
        }
        may
    }

    /// Records an error (an input rejected, or with `step` a failed step).
    pub fn record_error(&self, e: &ErrorReply, step: bool) {
        if let Some(r) = &self.recording {
            r.record(Record::Error(ErrorRecord::of(e, step, unix_ns())));
        }
    }

    /// Records an update about to take effect (call under the core lock, so
    /// that it lands between the steps it separates).
    pub fn record_update(&self, u: &Update) {
        if let Some(r) = &self.recording {
            r.record(Record::Update(UpdateRecord {
                overrides: u.overrides.clone(),
                params: u.params.clone(),
                t_calc: u.t_calc,
                adapt: u.adapt,
                time_ns: unix_ns(),
            }));
        }
    }

    /// Ends the recording, if any, with why the session ended.
    pub fn end_recording(&self, reason: EndReason) {
        if let Some(r) = &self.recording {
            r.close(EndRecord {
                reason: reason.describe().to_string(),
                counters: Some(self.counters()),
                dropped: 0,
                time_ns: unix_ns(),
            });
        }
    }

    /// Publishes an error sample on the session's error key (throttled). Safe to
    /// call from compute threads; ingest callbacks go through the error task.
    pub fn publish_error(&self, e: &ErrorReply) {
        if self.may_report(e, Instant::now()) {
            self.put_error(e);
        }
    }

    /// [`publish_error`](Self::publish_error) for an error already recorded.
    fn publish_error_unrecorded(&self, e: &ErrorReply) {
        if self.errors.may_report(e.code, Instant::now()) {
            self.put_error(e);
        }
    }

    fn put_error(&self, e: &ErrorReply) {
        let payload = codec::encode(e, Format::Json);
        let tag = self.error_tag(&payload);
        if let Err(err) = self
            .error_pub
            .put(payload)
            .encoding(codec::JSON_ENCODING)
            .attachment(tag)
            .wait()
        {
            tracing::warn!(session = %self.id, "cannot publish error: {err}");
        }
    }

    /// Whether this session's next step may run on the thread that received
    /// its state instead of waking a compute thread: only after
    /// [`INLINE_AFTER`] steps on the compute threads, and while every step
    /// but the first [`COLD_STEPS`] took at most `limit_us` (a session that
    /// ever took longer, or failed slowly, never again), so a slow or hostile
    /// model holds up the reception of everyone's states for one step at the
    /// most, and only one whose earlier steps were all short. (`limit_us` 0,
    /// "never", is the caller's to check: `PoolStats::step_here`.)
    pub(crate) fn may_step_inline(&self, limit_us: u64) -> bool {
        self.count.actions.load(Ordering::Relaxed) >= INLINE_AFTER
            && self.slowest_us.load(Ordering::Relaxed) <= limit_us
    }

    /// One turn on a compute thread: steps the controller for the newest
    /// state, if any. Returns whether an action was published and whether the
    /// session has more work, in which case the caller queues it again at the
    /// back (round robin: no session holds a thread while others wait).
    pub(crate) fn process(&self, out: &mut Outbox) -> (bool, bool) {
        if self.closed.load(Ordering::Acquire) {
            self.queued.store(false, Ordering::Release);
            return (false, false);
        }
        let next = lock(&self.inbox).pending.take();
        let published = match next {
            Some(p) => {
                let published = self.compute(&p, out);
                let mut inbox = lock(&self.inbox);
                if inbox.spare.capacity() < p.x.capacity() {
                    inbox.spare = p.x;
                }
                published
            }
            None => false,
        };
        if self.closed.load(Ordering::Acquire) {
            self.queued.store(false, Ordering::Release);
            return (published, false);
        }
        if lock(&self.inbox).pending.is_some() {
            return (published, true); // still queued: the caller requeues it
        }
        self.queued.store(false, Ordering::Release);
        // A state may have landed between the check and the store.
        let more = lock(&self.inbox).pending.is_some() && !self.queued.swap(true, Ordering::AcqRel);
        (published, more)
    }

    /// One step for one state; whether an action was published.
    fn compute(&self, p: &Pending, out: &mut Outbox) -> bool {
        let mut guard = lock(&self.core);
        let core = &mut *guard;
        if let Some(u) = lock(&self.update).take() {
            self.record_update(&u);
            core.apply(u);
        }
        let tic = Instant::now();
        let due = tic + self.step_deadline;
        let deadline = || Instant::now() >= due;
        let result = core.controller.step_until(p.t, &p.x, p.q, &mut core.outcome, &deadline);
        let compute = tic.elapsed();
        if self.count.actions.load(Ordering::Relaxed) >= COLD_STEPS {
            self.slowest_us
                .fetch_max(compute.as_micros().min(u64::MAX as u128) as u64, Ordering::Relaxed);
        }
        let failure = match result {
            Err(e) => {
                self.count.errors.fetch_add(1, Ordering::Relaxed);
                Some(step_error(e))
            }
            Ok(()) if core.outcome.status == sac_core::StepStatus::Timeout => {
                self.count.timeouts.fetch_add(1, Ordering::Relaxed);
                Some(ErrorReply::new(
                    ErrorCode::Timeout,
                    format!(
                        "step interrupted after {} ms (budget.step_deadline_ms); nothing new was committed",
                        self.step_deadline.as_millis()
                    ),
                ))
            }
            Ok(()) => None,
        };
        if let Some(e) = failure {
            drop(guard);
            let e = e.with_seq(p.seq);
            self.record_error(&e, true);
            self.publish_error_unrecorded(&e);
            return false;
        }
        let compute_us = compute.as_micros().min(u32::MAX as u128) as u32;
        convert::action_into(&mut core.action, p.seq, p.t, &core.outcome, core.t_calc, compute_us);
        // A batch is bincode throughout, whatever the session's own format.
        let format = if p.route.is_some() {
            Format::Bincode
        } else {
            self.format
        };
        codec::encode_into(&core.action, format, &mut core.buf);
        let tag = self.action_sig.tag(&core.buf);
        // Counted and recorded before it goes out: a status read right after
        // the client got the action must include it (taken back if the put
        // fails), and a close right after it must find it in the recording.
        self.count.actions.fetch_add(1, Ordering::Relaxed);
        if let Some(r) = &self.recording {
            r.record(Record::Action(ActionRecord::of(
                &core.action,
                Some(p.arrived.elapsed().as_secs_f64() * 1e6),
                unix_ns(),
            )));
        }
        // Zenoh owns what it sends, so the payload is a copy of the reused
        // encoding buffer (one allocation per action, and zenoh's own
        // reference count; the 16-byte tag goes by value). A batched state's
        // action joins this thread's outbox, sent when the thread runs out
        // of work or the batch fills.
        let put = match &p.route {
            Some(channel) => {
                out.push(channel, &self.id, &tag, &core.buf);
                Ok(())
            }
            None => self
                .action_pub
                .put(core.buf.as_slice())
                .encoding(self.format.encoding())
                .attachment(tag)
                .timestamp(self.zenoh.new_timestamp())
                .wait(),
        };
        let latency = p.arrived.elapsed();
        if let Err(e) = put {
            self.count.actions.fetch_sub(1, Ordering::Relaxed);
            tracing::warn!(session = %self.id, "cannot publish action: {e}");
            let e = ErrorReply::new(ErrorCode::Internal, format!("the action was not published: {e}")).with_seq(p.seq);
            self.record_error(&e, false);
            return false;
        }
        if !core.outcome.status.applied() {
            self.count.no_action.fetch_add(1, Ordering::Relaxed);
        }
        // The action must be out before its window can start (t0 + t_calc), or
        // before the next sample when t_calc is 0.
        let deadline = if core.t_calc > 0.0 {
            core.t_calc
        } else {
            core.sample_time
        };
        if latency.as_secs_f64() > deadline {
            self.count.deadline_misses.fetch_add(1, Ordering::Relaxed);
        }
        let mut recent = lock(&self.recent);
        recent.compute.push(compute.as_secs_f64() as f32 * 1e6);
        recent.latency.push(latency.as_secs_f64() as f32 * 1e6);
        keep_last(&mut recent.last, &core.action);
        if core.adapt && recent.latency.count().is_multiple_of(32) {
            // Keep t_calc above the observed p99 latency plus the allowance; grow
            // at once, shrink only after a clear margin (no thrashing).
            let need = recent.latency.percentile(99.0) * 1e-6 + self.allowance_s;
            let target = core.t_calc_base.max((need * 1e4).ceil() * 1e-4);
            if target > core.t_calc || target < 0.7 * core.t_calc {
                let t = target.min(0.5 * core.horizon);
                if core.controller.set_t_calc(t).is_ok() {
                    core.t_calc = t;
                    lock(&self.view).t_calc = t;
                }
            }
        }
        true
    }

    /// The counters now.
    pub fn counters(&self) -> Counters {
        let c = &self.count;
        Counters {
            states: c.states.load(Ordering::Relaxed),
            actions: c.actions.load(Ordering::Relaxed),
            skipped: c.skipped.load(Ordering::Relaxed),
            stale: c.stale.load(Ordering::Relaxed),
            rejected: c.rejected.load(Ordering::Relaxed),
            no_action: c.no_action.load(Ordering::Relaxed),
            deadline_misses: c.deadline_misses.load(Ordering::Relaxed),
            errors: c.errors.load(Ordering::Relaxed),
            not_owner: c.not_owner.load(Ordering::Relaxed),
            timeouts: c.timeouts.load(Ordering::Relaxed),
        }
    }

    /// The status reply.
    pub fn status(&self, server: &str, now: Instant) -> SessionStatus {
        let counters = self.counters();
        // Never the core lock: a long step must not hold up the control loop.
        let (params, t_calc) = {
            let view = lock(&self.view);
            (view.params.clone(), view.t_calc)
        };
        let recent = lock(&self.recent);
        SessionStatus {
            version: sac_proto::PROTOCOL_VERSION,
            session: self.id.clone(),
            server: server.to_string(),
            model: self.entry.info.name.to_string(),
            preset: self.preset_name.clone(),
            owner: self.owner.clone(),
            params,
            counters,
            compute_us: recent.compute.summary(),
            latency_us: recent.latency.summary(),
            t_calc_s: t_calc,
            lease_ms: self.lease_ms,
            age_s: now.saturating_duration_since(self.created).as_secs_f64(),
            idle_s: self.idle(now).as_secs_f64(),
            last: recent.last.clone(),
            recording: self.recording.as_ref().map(|r| r.status()),
        }
    }

    /// The list entry.
    pub fn summary(&self, now: Instant) -> SessionSummary {
        SessionSummary {
            session: self.id.clone(),
            model: self.entry.info.name.to_string(),
            preset: self.preset_name.clone(),
            owner: self.owner.clone(),
            age_s: now.saturating_duration_since(self.created).as_secs_f64(),
            states: self.count.states.load(Ordering::Relaxed),
            actions: self.count.actions.load(Ordering::Relaxed),
        }
    }
}

/// A shared session.
pub type SessionRef = Arc<Session>;

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts this thread's allocations, so a test can tell that a path does
    /// not allocate (other tests run on other threads).
    #[allow(unsafe_code)] // a global allocator needs it; nothing else here does
    mod counting {
        use std::alloc::{GlobalAlloc, Layout, System};
        use std::cell::Cell;

        thread_local! {
            static COUNT: Cell<u64> = const { Cell::new(0) };
        }

        struct Counting;

        fn note() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }

        // SAFETY: forwards every call to the system allocator unchanged.
        unsafe impl GlobalAlloc for Counting {
            unsafe fn alloc(&self, l: Layout) -> *mut u8 {
                note();
                unsafe { System.alloc(l) }
            }
            unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
                unsafe { System.dealloc(p, l) }
            }
            unsafe fn realloc(&self, p: *mut u8, l: Layout, size: usize) -> *mut u8 {
                note();
                unsafe { System.realloc(p, l, size) }
            }
        }

        #[global_allocator]
        static ALLOCATOR: Counting = Counting;

        pub fn allocations() -> u64 {
            COUNT.with(|c| c.get())
        }
    }

    #[test]
    fn building_encoding_and_keeping_an_action_does_not_allocate() {
        // The compute thread's own part of publishing an action: fill the
        // reused message, encode it into the reused buffer, keep it as the
        // status's last step. (It once cloned `u` for the status.)
        let mut o = DynOutcome {
            status: sac_core::StepStatus::Applied,
            has_applied: true,
            j_init: 2.0,
            j_pred: 1.0,
            tau: 0.5,
            ..DynOutcome::default()
        };
        o.applied.u = vec![1.0, -2.0];
        o.applied.tau = 0.5;
        o.applied.lambda = 0.01;
        for format in [Format::Bincode, Format::Json] {
            let (mut msg, mut buf, mut last) = (convert::empty_action(), Vec::with_capacity(256), None);
            let step = |k: u64, buf: &mut Vec<u8>, msg: &mut ActionMsg, last: &mut Option<ActionMsg>| {
                convert::action_into(msg, k, k as f64 * 1e-3, &o, 1e-3, 7);
                codec::encode_into(&*msg, format, buf);
                keep_last(last, msg);
            };
            step(0, &mut buf, &mut msg, &mut last);
            let before = counting::allocations();
            for k in 1..200 {
                step(k, &mut buf, &mut msg, &mut last);
            }
            assert_eq!(counting::allocations() - before, 0, "{format:?}");
            assert_eq!(last.as_ref(), Some(&msg));
            assert_eq!(last.unwrap().seq, 199);
        }
    }

    #[test]
    fn a_lease_ends_only_after_its_time_without_a_state() {
        // Made-up instants: no sleeping, and no dependence on the machine's load.
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let l = Lease::new(t0, at(10), Duration::from_millis(300));
        assert!(!l.expired(at(310)), "exactly the lease is not past it");
        assert!(l.expired(at(311)));
        l.touch(at(200));
        assert_eq!(l.idle(at(450)), Duration::from_millis(250));
        assert!(!l.expired(at(500)) && l.expired(at(501)));
        // A clock read before the last state (another thread's older `now`)
        // counts as no idle time, never as an overflow.
        assert_eq!(l.idle(at(100)), Duration::ZERO);
    }

    #[test]
    fn every_error_code_is_throttled_on_its_own() {
        // The slots were once clamped to 18, so `timeout` (17) silenced
        // `over_budget`, `bad_model` and `model_exists` for 100 ms.
        let interval = Duration::from_millis(100);
        let t = ErrorThrottle::new(interval);
        let now = Instant::now();
        for code in ErrorCode::ALL {
            assert!(t.may_report(code, now), "{code:?} was silenced by another code");
        }
        for code in ErrorCode::ALL {
            assert!(!t.may_report(code, now + interval / 2), "{code:?} not throttled");
            assert!(
                t.may_report(code, now + interval),
                "{code:?} throttled past the interval"
            );
        }
        // An interval of 0 (limits.error_interval_ms) reports every error.
        let all = ErrorThrottle::new(Duration::ZERO);
        assert!((0..5).all(|_| all.may_report(ErrorCode::Malformed, now)));
    }
}
