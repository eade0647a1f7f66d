//! [`Session`]: one controlled plant, its hot path (states out, actions in)
//! and its control requests.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use sac_proto::auth::{SessionKey, Signer};
use sac_proto::stats::LatencyRing;
use sac_proto::{
    ActionMsg, ControlRequest, ErrorCode, ErrorReply, Format, Param, Percentiles, ServerStatus, SessionInfo,
    SessionStatus, StateMsg, keys,
};
use zenoh::bytes::Encoding;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};

use crate::client::{Client, SessionRequest, decode_sample};
use crate::error::{ClientError, Result, ends_session};

/// Capacity of the action and error channels: a plant that stops reading
/// actions stalls its Zenoh session once this many are queued.
const CHANNEL_CAPACITY: usize = 1024;

/// A sample for a session, by the key it came on.
enum Incoming {
    Action(Sample),
    Error(Sample),
    Alive(Sample),
}

/// The callback of one of a session's subscribers: queues the sample. One
/// queue for the three (rather than a channel each) makes waiting for the
/// next event one registration instead of three, which is most of what a
/// process hosting many plants spends per action outside Zenoh. A full queue
/// (the application stopped reading) waits for room, as Zenoh's own FIFO
/// handler does: nothing is lost.
pub(crate) fn enqueue<T: Send + 'static>(
    tx: &flume::Sender<T>,
    wrap: fn(Sample) -> T,
) -> impl Fn(Sample) + Send + Sync + 'static {
    let tx = tx.clone();
    move |s| {
        let _ = tx.send(wrap(s));
    }
}

/// How many round-trip latencies [`Session::latency_stats`] summarises.
pub const LATENCY_WINDOW: usize = 4096;

/// Whether a sample carries `sig`'s tag of its payload.
fn tagged(sig: &Signer, s: &Sample) -> bool {
    sig.verify(&s.payload().to_bytes(), s.attachment().map(|a| a.to_bytes()).as_deref())
}

/// What [`Session::next_event`] received.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// An action on the session's action key.
    Action(ActionMsg),
    /// An error sample on the session's error key: a state was rejected
    /// (`out_of_order`, `rate_limited`, `dimension_mismatch` ...; `seq` names
    /// it when known), or the session ended (`unknown_session`,
    /// `shutting_down`: the following calls then report
    /// [`Event::ServerGone`]).
    Error(ErrorReply),
    /// The server's liveliness token disappeared, or it reported that the
    /// session no longer exists: no more actions will come.
    ServerGone,
}

/// One session on a server: created by [`Client::create`].
///
/// It holds a publisher on the session's state key and subscribers on its
/// action and error keys, plus a liveliness subscriber on the hosting server's
/// token, so that waiting for an action never hangs once the server is gone.
/// Dropping it undeclares them all; the server ends the session when its
/// lease expires or the client's token disappears. [`Session::close`] ends it
/// at once.
///
/// Receiving ([`next_event`](Self::next_event), [`next_action`](Self::next_action),
/// [`step`](Self::step)) takes `&self`: share the session through an `Arc` to
/// publish from one task while another waits for actions. Run one receiver at
/// a time; two would split the actions between them.
pub struct Session {
    client: Client,
    info: SessionInfo,
    publisher: Publisher<'static>,
    state_format: Format,
    state_encoding: Encoding,
    bincode_encoding: Encoding,
    /// Its actions, errors and the server's liveliness, in arrival order,
    /// fed by the three subscribers below.
    events: flume::Receiver<Incoming>,
    /// `None` once a [`Gateway`](crate::Gateway) took the session's actions
    /// and errors over.
    actions: Option<Subscriber<()>>,
    errors: Option<Subscriber<()>>,
    alive: Subscriber<()>,
    /// Reused state message, so publishing allocates only the payload.
    scratch: Mutex<StateMsg>,
    /// Tags states; checks the server's actions and errors (the session key
    /// is the owner's capability, `SessionInfo::owner`).
    state_sig: Signer,
    action_sig: Signer,
    error_sig: Signer,
    // Atomics and a lock, not plain fields: receiving takes `&self`, so one
    // task (or a Python thread) can wait for actions while another publishes.
    gone: AtomicBool,
    error_samples: AtomicU64,
    forged: AtomicU64,
    latency: Mutex<LatencyRing>,
    /// What created it, with every later update appended: what a failover
    /// re-creates.
    request: Mutex<SessionRequest>,
    failovers: u32,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("session", &self.info.session)
            .field("server", &self.info.server)
            .field("model", &self.info.model)
            .field("state_format", &self.state_format)
            .field("gone", &self.gone)
            .field("error_samples", &self.error_samples)
            .finish_non_exhaustive()
    }
}

impl Session {
    /// Declares the session's publisher and subscribers.
    pub(crate) async fn open(
        client: Client,
        info: SessionInfo,
        state_format: Format,
        request: SessionRequest,
    ) -> Result<Session> {
        let z = client.zenoh();
        let k = &info.keys;
        let state_encoding = Encoding::from(state_format.encoding());
        // A declared key expression travels as a numeric id, and the server
        // routes it through a cached resource instead of matching the key
        // against every declaration on each sample.
        let state_key = z
            .declare_keyexpr(k.state.clone())
            .await
            .map_err(|e| ClientError::zenoh(format!("declare key expression {}", k.state), e))?;
        // Droppable: states are newest-wins anyway, and a blocking put would
        // stall this plant (and, through its links, others) behind any
        // subscriber that stopped reading.
        let publisher = z
            .declare_publisher(state_key)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            // Not express: an idle link sends at once anyway, and under load
            // zenoh batches states instead of one write per state.
            .encoding(state_encoding.clone())
            .await
            .map_err(|e| ClientError::zenoh(format!("declare publisher on {}", k.state), e))?;
        let (tx, events) = flume::bounded(CHANNEL_CAPACITY);
        let actions = z
            .declare_subscriber(k.action.clone())
            .callback(enqueue(&tx, Incoming::Action))
            .await
            .map_err(|e| ClientError::zenoh(format!("declare subscriber on {}", k.action), e))?;
        let errors = z
            .declare_subscriber(k.error.clone())
            .callback(enqueue(&tx, Incoming::Error))
            .await
            .map_err(|e| ClientError::zenoh(format!("declare subscriber on {}", k.error), e))?;
        let alive_key = keys::server_alive(client.namespace(), &info.server);
        let alive = z
            .liveliness()
            .declare_subscriber(alive_key.clone())
            .history(true)
            .callback(enqueue(&tx, Incoming::Alive))
            .await
            .map_err(|e| ClientError::zenoh(format!("declare liveliness subscriber on {alive_key}"), e))?;
        let scratch = Mutex::new(StateMsg {
            seq: 0,
            t: 0.0,
            x: Vec::with_capacity(info.nx as usize),
            q: 0,
        });
        let key = SessionKey::from_hex(&info.owner)
            .map_err(|e| ClientError::Config(format!("the server's session key: {e}")))?;
        Ok(Session {
            client,
            state_sig: key.signer(&k.state),
            action_sig: key.signer(&k.action),
            error_sig: key.signer(&k.error),
            forged: AtomicU64::new(0),
            info,
            publisher,
            state_format,
            state_encoding,
            bincode_encoding: Encoding::from(sac_proto::BINCODE_ENCODING),
            events,
            actions: Some(actions),
            errors: Some(errors),
            alive,
            scratch,
            gone: AtomicBool::new(false),
            error_samples: AtomicU64::new(0),
            latency: Mutex::new(LatencyRing::new(LATENCY_WINDOW)),
            request: Mutex::new(request),
            failovers: 0,
        })
    }

    /// Re-creates this session on another live server after its own has gone
    /// ([`ClientError::ServerGone`] / [`Event::ServerGone`]), with the same
    /// model, preset and overrides (updates included), and switches every key
    /// over; the session id changes. Tries every `retry` until `timeout`.
    /// Latency statistics and error counts carry over. Returns the new server.
    ///
    /// The new controller starts with an empty schedule: actions the old one
    /// committed keep playing in the caller's [`crate::ActionSchedule`].
    ///
    /// Errors: [`ClientError::NoServer`] when no other server answered in time,
    /// or the last create's rejection.
    pub async fn failover(&mut self, timeout: Duration) -> Result<String> {
        let gone = self.info.server.clone();
        let req = self.request_anywhere();
        let deadline = Instant::now() + timeout;
        let retry = Duration::from_millis(20);
        let mut last = ClientError::NoServer;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let servers = self
                .client
                .servers_within(left.min(self.client.timeout()))
                .await
                .unwrap_or_default();
            let live: Vec<ServerStatus> = servers
                .into_iter()
                .filter(|s| s.server != gone && s.models.contains(&req.model))
                .collect();
            if let Some(s) = crate::client::pick_server(&live) {
                match self.client.create_on(&s.server, &req).await {
                    Ok(info) => {
                        self.replace_with(info, req.clone()).await?;
                        return Ok(self.info.server.clone());
                    }
                    Err(e) => last = e,
                }
            }
            if Instant::now() >= deadline {
                return Err(last);
            }
            tokio::time::sleep(retry).await;
        }
    }

    /// What a failover re-creates: the request with every update, on any server.
    pub(crate) fn request_anywhere(&self) -> SessionRequest {
        let mut req = self.request.lock().unwrap_or_else(|e| e.into_inner()).clone();
        req.server = None;
        req
    }

    /// Becomes the session `info` (just created from `req` elsewhere), keeping
    /// the statistics, and lets go of the old one (closed on its server unless
    /// that server is known gone: then only the local declarations go).
    pub(crate) async fn replace_with(&mut self, info: SessionInfo, req: SessionRequest) -> Result<()> {
        let fresh = Session::open(self.client.clone(), info, self.state_format, req).await?;
        let old = std::mem::replace(self, fresh);
        *self.latency.get_mut().unwrap_or_else(|e| e.into_inner()) =
            old.latency.lock().unwrap_or_else(|e| e.into_inner()).clone();
        *self.error_samples.get_mut() = old.error_samples.load(Ordering::Relaxed);
        *self.forged.get_mut() = old.forged.load(Ordering::Relaxed);
        self.failovers = old.failovers + 1;
        tracing::info!(from = %old.info.server, to = %self.info.server, session = %self.info.session, "failed over");
        let _ = old.close().await;
        Ok(())
    }

    /// Marks the server gone (a gateway saw its token go): a close then
    /// does not ask it.
    pub(crate) fn mark_gone(&self) {
        self.gone.store(true, Ordering::Release);
    }

    /// How many times [`Session::failover`] moved this session.
    pub fn failovers(&self) -> u32 {
        self.failovers
    }

    /// What the server said when it created the session (dimensions, names,
    /// resolved parameters, keys).
    pub fn info(&self) -> &SessionInfo {
        &self.info
    }

    /// The session id.
    pub fn id(&self) -> &str {
        &self.info.session
    }

    /// The id of the hosting server.
    pub fn server(&self) -> &str {
        &self.info.server
    }

    /// The client this session belongs to.
    pub fn client(&self) -> &Client {
        &self.client
    }

    /// Whether the server is known to be gone (its token disappeared, or it
    /// reported `unknown_session` / `shutting_down`).
    pub fn is_server_gone(&self) -> bool {
        self.gone.load(Ordering::Acquire)
    }

    /// Error samples received on the session's error key so far (including
    /// those [`Session::next_action`] skipped).
    pub fn error_samples(&self) -> u64 {
        self.error_samples.load(Ordering::Relaxed)
    }

    /// Action and error samples dropped because they did not carry the
    /// server's tag under this session's key: someone else published them
    /// (or an older server without this session's key, e.g. one restarted).
    pub fn forged_samples(&self) -> u64 {
        self.forged.load(Ordering::Relaxed)
    }

    /// Puts one state: `seq` (strictly increasing), plant time `t`, state `x`
    /// (`nx` entries), location `q` (0 for smooth models).
    ///
    /// Sent in bincode (`application/x-sac-bincode;v3`), or JSON if the
    /// session was created with [`Format::Json`].
    pub async fn publish(&self, seq: u64, t: f64, x: &[f64], q: u16) -> Result<()> {
        let payload = {
            let mut s = self.scratch.lock().unwrap_or_else(|p| p.into_inner());
            s.seq = seq;
            s.t = t;
            s.x.clear();
            s.x.extend_from_slice(x);
            s.q = q;
            sac_proto::encode(&*s, self.state_format)
        };
        let tag = self.state_sig.tag(&payload);
        self.publisher
            .put(payload)
            .encoding(self.state_encoding.clone())
            .attachment(tag.to_vec())
            .await
            .map_err(|e| ClientError::zenoh(format!("put on {}", self.info.keys.state), e))
    }

    /// Waits for the next action.
    ///
    /// Error samples that do not end the session are skipped (counted in
    /// [`Session::error_samples`]; use [`Session::next_event`] to see them).
    /// Returns [`ClientError::ServerGone`] once the server's liveliness token
    /// is deleted or it reports `unknown_session` / `shutting_down` (actions
    /// already received are delivered first), and [`ClientError::Closed`] if
    /// the Zenoh session ended.
    pub async fn next_action(&self) -> Result<ActionMsg> {
        loop {
            match self.next_event().await? {
                Event::Action(a) => return Ok(a),
                Event::Error(e) if ends_session(e.code) => return Err(self.gone_error()),
                Event::Error(e) => tracing::debug!(session = %self.info.session, error = %e, "error sample skipped"),
                Event::ServerGone => return Err(self.gone_error()),
            }
        }
    }

    /// Waits for the next action, error sample or loss of the server.
    ///
    /// Once the server is gone, every call returns the actions still queued,
    /// then [`Event::ServerGone`] at once.
    pub async fn next_event(&self) -> Result<Event> {
        loop {
            if self.gone.load(Ordering::Acquire) {
                return loop {
                    match self.events.try_recv() {
                        Ok(Incoming::Action(s)) if tagged(&self.action_sig, &s) => {
                            break Ok(Event::Action(self.decode_action(&s)?));
                        }
                        Ok(Incoming::Action(_)) => {
                            self.forged.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(_) => {}
                        Err(_) => break Ok(Event::ServerGone),
                    }
                };
            }
            let raw = self.events.recv_async().await.map_err(|_| ClientError::Closed)?;
            match raw {
                Incoming::Action(s) if !tagged(&self.action_sig, &s) => self.dropped(&s),
                Incoming::Error(s) if !tagged(&self.error_sig, &s) => self.dropped(&s),
                Incoming::Action(s) => return Ok(Event::Action(self.decode_action(&s)?)),
                Incoming::Error(s) => {
                    self.error_samples.fetch_add(1, Ordering::Relaxed);
                    let e: ErrorReply = decode_sample(s.encoding(), &s.payload().to_bytes())?;
                    if ends_session(e.code) {
                        tracing::debug!(session = %self.info.session, error = %e, "session ended by the server");
                        self.gone.store(true, Ordering::Release);
                    }
                    return Ok(Event::Error(e));
                }
                Incoming::Alive(s) if s.kind() == SampleKind::Delete => {
                    tracing::debug!(server = %self.info.server, "server liveliness token deleted");
                    self.gone.store(true, Ordering::Release);
                }
                Incoming::Alive(_) => {}
            }
        }
    }

    /// Gives the session's actions and errors to a gateway: undeclares their
    /// subscribers and returns the signers that check them (and tag states).
    pub(crate) fn hand_over(&mut self) -> (Signer, Signer, Signer) {
        self.actions = None;
        self.errors = None;
        (self.state_sig.clone(), self.action_sig.clone(), self.error_sig.clone())
    }

    fn dropped(&self, s: &Sample) {
        self.forged.fetch_add(1, Ordering::Relaxed);
        tracing::debug!(session = %self.info.session, key = %s.key_expr(), "dropped a sample without the server's tag");
    }

    fn decode_action(&self, s: &Sample) -> Result<ActionMsg> {
        let bytes = s.payload().to_bytes();
        // Fast path for the usual encoding; the general rules otherwise.
        let f = if *s.encoding() == self.bincode_encoding {
            Format::Bincode
        } else {
            sac_proto::format_for_encoding(&s.encoding().to_string(), &bytes)?
        };
        Ok(sac_proto::decode(&bytes, f)?)
    }

    fn gone_error(&self) -> ClientError {
        ClientError::ServerGone {
            server: self.info.server.clone(),
        }
    }

    /// Lockstep helper: publishes a state, then waits for the action
    /// answering it (`seq` equal to this one), discarding other actions.
    ///
    /// Errors: [`ClientError::Rejected`] for an error sample carrying this
    /// `seq` (or no `seq`: a state the server could not even decode),
    /// [`ClientError::Timeout`] after `timeout`, [`ClientError::ServerGone`].
    /// The publish-to-action time is recorded for
    /// [`Session::latency_stats`].
    pub async fn step(&self, seq: u64, t: f64, x: &[f64], q: u16, timeout: Duration) -> Result<ActionMsg> {
        let sent = Instant::now();
        self.publish(seq, t, x, q).await?;
        let deadline = tokio::time::Instant::from_std(sent) + timeout;
        loop {
            let ev = tokio::time::timeout_at(deadline, self.next_event())
                .await
                .map_err(|_| ClientError::timeout(format!("the action answering seq {seq} on {}", self.id())))??;
            match ev {
                Event::Action(a) if a.seq == seq => {
                    self.latency
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push(sent.elapsed().as_secs_f64() * 1e6);
                    return Ok(a);
                }
                Event::Action(a) => {
                    tracing::debug!(want = seq, got = a.seq, "discarding an action for another state");
                }
                Event::Error(e) if ends_session(e.code) => return Err(self.gone_error()),
                // This session always attaches its capability, so `not_owner`
                // is about someone else's state on our key: not our answer.
                Event::Error(e) if e.code == ErrorCode::NotOwner => {
                    tracing::debug!(error = %e, "a stranger's state on this session was refused")
                }
                Event::Error(e) if e.seq.is_none() || e.seq == Some(seq) => return Err(ClientError::Rejected(e)),
                Event::Error(e) => tracing::debug!(error = %e, "error sample about another state"),
                Event::ServerGone => return Err(self.gone_error()),
            }
        }
    }

    /// Summary of the round-trip latencies [`Session::step`] measured (from
    /// publishing the state to receiving its action), in microseconds, over
    /// the last [`LATENCY_WINDOW`] steps; `count` is the number summarised.
    pub fn latency_stats(&self) -> Percentiles {
        self.latency.lock().unwrap_or_else(|e| e.into_inner()).summary()
    }

    /// Changes parameters from the next state on (`update` on the control
    /// key) and returns the full resolved set now in force. An invalid set is
    /// refused as a whole ([`ClientError::Rejected`] with `invalid_params`).
    pub async fn update(&self, overrides: Vec<Param>) -> Result<Vec<Param>> {
        let reply = self
            .client
            .control_at(
                &self.info.keys.control,
                &self.info.owner,
                &ControlRequest::Update {
                    overrides: overrides.clone(),
                },
            )
            .await?;
        // A failover re-creates the session as it is now.
        self.request
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .overrides
            .extend(overrides);
        Ok(reply.params)
    }

    /// The session's status (counters, compute and latency percentiles, last
    /// step) as the server sees it.
    pub async fn status(&self) -> Result<SessionStatus> {
        self.client.status_at(&self.info.keys.status).await
    }

    /// Ends the session (`close` on the control key) and undeclares the
    /// publisher and subscribers. When the server is already gone only the
    /// local part is done. The first error is returned, after everything was
    /// attempted.
    pub async fn close(self) -> Result<()> {
        let mut result = if self.gone.load(Ordering::Acquire) {
            Ok(())
        } else {
            self.client
                .control_at(&self.info.keys.control, &self.info.owner, &ControlRequest::Close)
                .await
                .map(|_| ())
        };
        let Session {
            info,
            publisher,
            actions,
            errors,
            alive,
            ..
        } = self;
        let undeclare = async |s: Option<Subscriber<()>>| match s {
            Some(s) => s.undeclare().await,
            None => Ok(()),
        };
        let undeclared = [
            publisher.undeclare().await,
            undeclare(actions).await,
            undeclare(errors).await,
            alive.undeclare().await,
        ];
        for r in undeclared {
            if let Err(e) = r
                && result.is_ok()
            {
                result = Err(ClientError::zenoh(format!("undeclare session {}", info.session), e));
            }
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_ring_percentiles() {
        // The SDK summarises the kept window (count = samples summarised), nearest rank.
        let mut r = LatencyRing::new(LATENCY_WINDOW);
        assert_eq!(r.summary(), Percentiles::default());
        r.push(7.0);
        let s = r.summary();
        assert_eq!((s.count, s.p50, s.p90, s.p99, s.max), (1, 7.0, 7.0, 7.0, 7.0));
        let mut r = LatencyRing::new(LATENCY_WINDOW);
        for k in (1..=100).rev() {
            r.push(k as f64);
        }
        let s = r.summary();
        assert_eq!((s.count, s.p50, s.p90, s.p99, s.max), (100, 50.0, 90.0, 99.0, 100.0));
        r.push(Duration::from_millis(2).as_secs_f64() * 1e6);
        assert_eq!(r.summary().max, 2000.0);
    }

    #[test]
    fn latency_ring_keeps_only_the_last_samples() {
        let mut r = LatencyRing::new(4);
        for k in 0..10 {
            r.push(k as f64);
        }
        let s = r.summary();
        assert_eq!(s.count, 4);
        assert_eq!(s.max, 9.0);
        assert_eq!(s.p50, 7.0); // of 6, 7, 8, 9
        assert_eq!(r.len(), 4);
    }
}

/// The session's sample handling against hand-written samples put by a
/// second Zenoh session (no server involved: nothing answers queries).
#[cfg(test)]
mod wire_tests {
    use super::*;
    use crate::config::ConnectConfig;
    use sac_proto::{ActionStatus, ErrorCode, SessionKeys};
    use zenoh::handlers::FifoChannelHandler;

    const SERVER: &str = "srv-test";
    const KEY: &str = "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef";
    const SESSION: &str = "s-test";

    struct Rig {
        net: zenoh::Session,
        ns: String,
        client: Client,
        token: Option<zenoh::liveliness::LivelinessToken>,
        states: Subscriber<FifoChannelHandler<Sample>>,
    }

    async fn setup(state_format: Format) -> (Rig, Session) {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut c = zenoh::Config::default();
        for (k, v) in [
            ("mode", r#""peer""#.to_owned()),
            ("listen/endpoints", format!(r#"["tcp/127.0.0.1:{port}"]"#)),
            ("connect/endpoints", "[]".to_owned()),
            ("scouting/multicast/enabled", "false".to_owned()),
        ] {
            c.insert_json5(k, &v).unwrap();
        }
        let net = zenoh::open(c).await.unwrap();
        let ns = format!("test-wire-{}-{:08x}", std::process::id(), rand::random::<u32>());
        let token = net
            .liveliness()
            .declare_token(keys::server_alive(&ns, SERVER))
            .await
            .unwrap();
        let states = net.declare_subscriber(keys::state(&ns, SESSION)).await.unwrap();
        let client = Client::connect(ConnectConfig {
            namespace: ns.clone(),
            timeout: Duration::from_millis(500),
            ..ConnectConfig::endpoint(&format!("tcp/127.0.0.1:{port}"))
        })
        .await
        .unwrap();
        let info = SessionInfo {
            version: 1,
            session: SESSION.into(),
            server: SERVER.into(),
            model: "m".into(),
            preset: "p".into(),
            nx: 2,
            nu: 1,
            state_names: vec!["a".into(), "b".into()],
            control_names: vec!["u".into()],
            params: vec![],
            lease_ms: 1000,
            action_format: Format::Bincode,
            keys: SessionKeys::new(&ns, SESSION),
            owner: KEY.into(),
        };
        let session = Session::open(client.clone(), info, state_format, SessionRequest::new("m"))
            .await
            .unwrap();
        // Publish until the network side hears a state: from then on it also
        // knows the session's subscriptions (declared before the puts).
        let mut seq = 0;
        loop {
            seq += 1;
            assert!(seq < 200, "the two sessions never connected");
            session.publish(seq, 0.0, &[0.0, 0.0], 0).await.unwrap();
            if states.recv_timeout(Duration::from_millis(50)).unwrap().is_some() {
                break;
            }
        }
        while states.try_recv().unwrap().is_some() {}
        let rig = Rig {
            net,
            ns,
            client,
            token: Some(token),
            states,
        };
        (rig, session)
    }

    fn action(seq: u64) -> ActionMsg {
        ActionMsg {
            seq,
            t0: seq as f64 * 0.5,
            status: ActionStatus::Applied,
            u: vec![-3.5],
            tau: 2.5625,
            lambda: 0.0625,
            tau_m: 0.25,
            j_init: 12.5,
            j_pred: 11.75,
            dj_dlambda: -24.0,
            t_calc: 0.015625,
            compute_us: 850,
        }
    }

    impl Rig {
        /// Puts as the server would: tagged under the session key.
        async fn put_tagged(&self, key: String, payload: Vec<u8>, enc: &str) {
            let tag = SessionKey::from_hex(KEY).unwrap().signer(&key).tag(&payload);
            self.net
                .put(key, payload)
                .encoding(enc.to_string())
                .attachment(tag.to_vec())
                .await
                .unwrap();
        }

        async fn put_action(&self, a: &ActionMsg, f: Format) {
            self.put_tagged(keys::action(&self.ns, SESSION), sac_proto::encode(a, f), f.encoding())
                .await;
        }

        async fn put_error(&self, e: &ErrorReply) {
            self.put_tagged(
                keys::error(&self.ns, SESSION),
                sac_proto::encode(e, Format::Json),
                sac_proto::JSON_ENCODING,
            )
            .await;
        }
    }

    async fn bounded<T>(f: impl Future<Output = T>) -> T {
        tokio::time::timeout(Duration::from_secs(10), f)
            .await
            .expect("timed out")
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn actions_errors_and_server_loss() {
        let (mut rig, s) = bounded(setup(Format::Bincode)).await;
        assert_eq!((s.id(), s.server()), (SESSION, SERVER));

        // States go out in bincode with the SAC encoding.
        s.publish(1000, 2.5, &[0.25, -0.5], 3).await.unwrap();
        let smp = bounded(rig.states.recv_async()).await.unwrap();
        assert_eq!(smp.encoding().to_string(), sac_proto::BINCODE_ENCODING);
        let st: StateMsg = sac_proto::decode(&smp.payload().to_bytes(), Format::Bincode).unwrap();
        assert_eq!(
            st,
            StateMsg {
                seq: 1000,
                t: 2.5,
                x: vec![0.25, -0.5],
                q: 3
            }
        );

        // Actions in either encoding, errors as events.
        rig.put_action(&action(1), Format::Bincode).await;
        assert_eq!(bounded(s.next_event()).await.unwrap(), Event::Action(action(1)));
        rig.put_action(&action(2), Format::Json).await;
        assert_eq!(bounded(s.next_event()).await.unwrap(), Event::Action(action(2)));
        let oo = ErrorReply::new(ErrorCode::OutOfOrder, "old").with_seq(2);
        rig.put_error(&oo).await;
        assert_eq!(bounded(s.next_event()).await.unwrap(), Event::Error(oo));

        // next_action skips errors that do not end the session.
        // (When both are queued, actions are served first: so the action is
        // put only once next_action is waiting.)
        rig.put_error(&ErrorReply::new(ErrorCode::RateLimited, "slow down").with_seq(3))
            .await;
        let (got, ()) = tokio::join!(bounded(s.next_action()), async {
            tokio::time::sleep(Duration::from_millis(300)).await;
            rig.put_action(&action(4), Format::Bincode).await;
        });
        assert_eq!(got.unwrap(), action(4));
        assert_eq!(s.error_samples(), 2);

        // step: an error about this state is a rejection...
        rig.put_error(&ErrorReply::new(ErrorCode::NonFinite, "nan").with_seq(10))
            .await;
        match bounded(s.step(10, 1.0, &[0.0, 0.0], 0, Duration::from_secs(5))).await {
            Err(ClientError::Rejected(e)) => assert_eq!((e.code, e.seq), (ErrorCode::NonFinite, Some(10))),
            other => panic!("{other:?}"),
        }
        // ...older actions are discarded, the matching one is returned...
        rig.put_action(&action(5), Format::Bincode).await;
        rig.put_action(&action(12), Format::Bincode).await;
        let a = bounded(s.step(12, 1.0, &[0.0, 0.0], 0, Duration::from_secs(5)))
            .await
            .unwrap();
        assert_eq!(a.seq, 12);
        assert_eq!(s.latency_stats().count, 1);
        // ...and nothing in time is a timeout.
        let t = Instant::now();
        assert!(matches!(
            s.step(13, 1.0, &[0.0, 0.0], 0, Duration::from_millis(200)).await,
            Err(ClientError::Timeout { .. })
        ));
        assert!(t.elapsed() < Duration::from_secs(2));

        // The server's token disappears: waiting ends with ServerGone.
        drop(rig.token.take());
        assert_eq!(
            bounded(s.next_action()).await,
            Err(ClientError::ServerGone { server: SERVER.into() })
        );
        assert!(s.is_server_gone());
        assert_eq!(bounded(s.next_event()).await.unwrap(), Event::ServerGone);
        assert!(matches!(
            bounded(s.step(14, 1.0, &[0.0, 0.0], 0, Duration::from_secs(5))).await,
            Err(ClientError::ServerGone { .. })
        ));
        // Closing a session whose server is gone only cleans up locally.
        bounded(s.close()).await.unwrap();
        rig.client.close().await.unwrap();
        rig.net.close().await.unwrap();
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn json_states_and_unknown_session() {
        let (rig, s) = bounded(setup(Format::Json)).await;
        s.publish(7, 0.5, &[1.0, f64::INFINITY], 0).await.unwrap();
        let smp = bounded(rig.states.recv_async()).await.unwrap();
        assert_eq!(smp.encoding().to_string(), sac_proto::JSON_ENCODING);
        let st: StateMsg = sac_proto::decode(&smp.payload().to_bytes(), Format::Json).unwrap();
        assert_eq!((st.seq, st.t, st.x[1]), (7, 0.5, f64::INFINITY));

        // An action queued before the session ends is still delivered.
        rig.put_action(&action(7), Format::Bincode).await;
        let gone = ErrorReply::new(ErrorCode::UnknownSession, "closed");
        rig.put_error(&gone).await;
        assert_eq!(bounded(s.next_action()).await.unwrap(), action(7));
        assert_eq!(
            bounded(s.next_action()).await,
            Err(ClientError::ServerGone { server: SERVER.into() })
        );
        assert_eq!(bounded(s.next_event()).await.unwrap(), Event::ServerGone);

        // A malformed action is a decode error, not a hang.
        let (rig, s) = bounded(setup(Format::Bincode)).await;
        // Untagged samples (a forger's) are dropped and counted, never decoded.
        rig.net
            .put(
                keys::action(&rig.ns, SESSION),
                sac_proto::encode(&action(99), Format::Bincode),
            )
            .encoding(sac_proto::BINCODE_ENCODING)
            .await
            .unwrap();
        rig.net
            .put(
                keys::error(&rig.ns, SESSION),
                sac_proto::encode(&ErrorReply::new(ErrorCode::UnknownSession, "forged"), Format::Json),
            )
            .encoding(sac_proto::JSON_ENCODING)
            .attachment(vec![0u8; 16])
            .await
            .unwrap();
        // Nothing authentic arrives: the wait times out, both were dropped.
        assert!(
            tokio::time::timeout(Duration::from_millis(700), s.next_event())
                .await
                .is_err()
        );
        assert_eq!(s.forged_samples(), 2);
        assert!(!s.is_server_gone(), "a forged unknown_session must not end the session");
        rig.put_tagged(
            keys::action(&rig.ns, SESSION),
            vec![1u8, 2, 3],
            sac_proto::BINCODE_ENCODING,
        )
        .await;
        assert!(matches!(bounded(s.next_event()).await, Err(ClientError::Decode(_))));
        rig.put_tagged(
            keys::action(&rig.ns, SESSION),
            vec![1u8, 2, 3],
            "application/x-sac-bincode;v1",
        )
        .await;
        assert!(matches!(
            bounded(s.next_event()).await,
            Err(ClientError::Decode(sac_proto::DecodeError::UnsupportedVersion(_)))
        ));
        assert!(format!("{s:?}").contains("s-test"));
    }
}
