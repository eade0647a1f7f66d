//! [`Gateway`]: many plants' states in one sample, their actions back in
//! another, for a process hosting a fleet (the protocol's batches).

use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};

use sac_proto::auth::Signer;
use sac_proto::batch::{BatchReader, BatchWriter};
use sac_proto::{ActionMsg, ErrorReply, Format, MAX_MESSAGE_BYTES, StateMsg, keys};
use zenoh::bytes::Encoding;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};

use crate::client::{Client, decode_sample};
use crate::error::{ClientError, Result, ends_session};
use crate::session::{Session, enqueue};

/// Capacity of a gateway's queue of samples (batches count once).
const QUEUE_CAPACITY: usize = 4096;

/// A plant of a gateway: the index [`Gateway::add`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PlantId(pub usize);

/// One state for [`Gateway::publish`].
#[derive(Clone, Copy, Debug)]
pub struct PlantState<'a> {
    /// Whose.
    pub plant: PlantId,
    /// Strictly increasing per plant, as [`Session::publish`].
    pub seq: u64,
    /// Plant time, s.
    pub t: f64,
    /// State, `nx` entries.
    pub x: &'a [f64],
    /// Location (0 for smooth models).
    pub q: u16,
}

/// What [`Gateway::next_event`] received.
#[derive(Clone, Debug, PartialEq)]
pub enum GatewayEvent {
    /// The action answering one of a plant's states.
    Action(PlantId, ActionMsg),
    /// An error sample of one plant's session (a state refused, or the
    /// session ended: see [`ends_session`]).
    Error(PlantId, ErrorReply),
    /// The server refused a whole batch (it could not read it, or it answers
    /// too many channels already).
    Refused(ErrorReply),
    /// The server's liveliness token disappeared: no more actions will come.
    ServerGone,
}

enum Incoming {
    Actions(Sample),
    Error(usize, Sample),
    Refused(Sample),
    Alive(Sample),
}

struct Plant {
    session: Session,
    state_sig: Signer,
    action_sig: Signer,
    error_sig: Signer,
    _errors: Subscriber<()>,
}

/// Many sessions on one server, driven as one: [`publish`](Self::publish)
/// sends the states of any number of plants in one sample (split only where a
/// message would exceed its limit), and the server answers with their
/// actions batched. Each plant keeps its own session (its key, its checks,
/// its counters, its lease): a batch only saves Zenoh's fixed cost per
/// sample, which is most of what a small SAC step costs around it.
///
/// Add sessions with [`add`](Self::add) (they must be on the gateway's
/// server); from then on the gateway receives their actions and errors, and
/// the session itself answers status, update and close as before. One
/// receiver at a time, as for a session.
pub struct Gateway {
    client: Client,
    server: String,
    channel: String,
    publisher: Publisher<'static>,
    tx: flume::Sender<Incoming>,
    events: flume::Receiver<Incoming>,
    _actions: Subscriber<()>,
    _refused: Subscriber<()>,
    _alive: Subscriber<()>,
    plants: Vec<Plant>,
    index: HashMap<String, usize>,
    /// Decoded events not yet handed out (a batch brings many).
    ready: Mutex<VecDeque<GatewayEvent>>,
    /// Reused encoding buffers.
    scratch: Mutex<(StateMsg, Vec<u8>, BatchWriter)>,
    gone: AtomicBool,
    forged: AtomicU64,
    failovers: u32,
}

impl std::fmt::Debug for Gateway {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gateway")
            .field("server", &self.server)
            .field("channel", &self.channel)
            .field("plants", &self.plants.len())
            .finish_non_exhaustive()
    }
}

/// Channel ids made by this process so far (unique with the Zenoh id).
static CHANNELS: AtomicU32 = AtomicU32::new(0);

impl Gateway {
    /// Opens a batch channel to `server`: a publisher for its states and
    /// subscribers for its actions, its refusals and the server's liveliness.
    /// The channel id is `g` + this Zenoh session's id + a counter, after
    /// `{tenant}_` when the client has a tenant (a tenant's channel carries
    /// only that tenant's sessions).
    pub async fn open(client: &Client, server: &str) -> Result<Gateway> {
        keys::validate_id(server).map_err(|e| ClientError::Config(format!("server id {server:?}: {e}")))?;
        let z = client.zenoh();
        let ns = client.namespace();
        let n = CHANNELS.fetch_add(1, Ordering::Relaxed);
        let base = format!("g{}x{n}", z.zid());
        let channel = match client.tenant() {
            Some(t) => format!("{}{base}", keys::tenant_session_prefix(t)),
            None => base,
        };
        keys::validate_id(&channel).map_err(|e| ClientError::Config(format!("channel id {channel:?}: {e}")))?;
        let state_key = keys::batch_state(ns, server, &channel);
        let key = z
            .declare_keyexpr(state_key.clone())
            .await
            .map_err(|e| ClientError::zenoh(format!("declare key expression {state_key}"), e))?;
        // As a session's states: droppable, newest wins anyway.
        let publisher = z
            .declare_publisher(key)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .encoding(Encoding::from(sac_proto::BINCODE_ENCODING))
            .await
            .map_err(|e| ClientError::zenoh(format!("declare publisher on {state_key}"), e))?;
        let (tx, events) = flume::bounded(QUEUE_CAPACITY);
        let on = |wrap| enqueue(&tx, wrap);
        let action_key = keys::batch_action(ns, server, &channel);
        let actions = z
            .declare_subscriber(action_key.clone())
            .callback(on(Incoming::Actions))
            .await
            .map_err(|e| ClientError::zenoh(format!("declare subscriber on {action_key}"), e))?;
        let error_key = keys::batch_error(ns, server, &channel);
        let refused = z
            .declare_subscriber(error_key.clone())
            .callback(on(Incoming::Refused))
            .await
            .map_err(|e| ClientError::zenoh(format!("declare subscriber on {error_key}"), e))?;
        let alive_key = keys::server_alive(ns, server);
        let alive = z
            .liveliness()
            .declare_subscriber(alive_key.clone())
            .history(true)
            .callback(on(Incoming::Alive))
            .await
            .map_err(|e| ClientError::zenoh(format!("declare liveliness subscriber on {alive_key}"), e))?;
        Ok(Gateway {
            client: client.clone(),
            server: server.to_string(),
            channel,
            publisher,
            tx,
            events,
            _actions: actions,
            _refused: refused,
            _alive: alive,
            plants: Vec::new(),
            index: HashMap::new(),
            ready: Mutex::new(VecDeque::new()),
            scratch: Mutex::new((
                StateMsg {
                    seq: 0,
                    t: 0.0,
                    x: Vec::new(),
                    q: 0,
                },
                Vec::new(),
                BatchWriter::new(),
            )),
            gone: AtomicBool::new(false),
            forged: AtomicU64::new(0),
            failovers: 0,
        })
    }

    /// Takes a session over: its actions and errors now come from
    /// [`next_event`](Self::next_event) (its own
    /// [`Session::next_event`] sees only the server's loss).
    ///
    /// Errors: [`ClientError::Config`] when the session is on another server.
    pub async fn add(&mut self, mut session: Session) -> Result<PlantId> {
        if session.server() != self.server {
            return Err(ClientError::Config(format!(
                "session {} is on server {}, this gateway's is {}",
                session.id(),
                session.server(),
                self.server
            )));
        }
        let i = self.plants.len();
        let error_key = session.info().keys.error.clone();
        let tx = self.tx.clone();
        let errors = self
            .client
            .zenoh()
            .declare_subscriber(error_key.clone())
            .callback(move |s| {
                let _ = tx.send(Incoming::Error(i, s));
            })
            .await
            .map_err(|e| ClientError::zenoh(format!("declare subscriber on {error_key}"), e))?;
        let (state_sig, action_sig, error_sig) = session.hand_over();
        self.index.insert(session.id().to_string(), i);
        self.plants.push(Plant {
            session,
            state_sig,
            action_sig,
            error_sig,
            _errors: errors,
        });
        Ok(PlantId(i))
    }

    /// A plant's session (status, update; close through [`close`](Self::close)).
    pub fn session(&self, p: PlantId) -> &Session {
        &self.plants[p.0].session
    }

    /// Plants added so far.
    pub fn len(&self) -> usize {
        self.plants.len()
    }

    /// Whether no plant was added.
    pub fn is_empty(&self) -> bool {
        self.plants.is_empty()
    }

    /// The server this gateway talks to.
    pub fn server(&self) -> &str {
        &self.server
    }

    /// The channel id (`{ns}/srv/{server}/batch/{channel}/...`).
    pub fn channel(&self) -> &str {
        &self.channel
    }

    /// Batched actions and error samples dropped because they did not carry
    /// the server's tag for their plant (or named no plant of this gateway).
    pub fn forged_samples(&self) -> u64 {
        self.forged.load(Ordering::Relaxed)
    }

    /// Sends the states in as few samples as fit (each at most
    /// [`MAX_MESSAGE_BYTES`]), in order. Each is tagged under its own
    /// session's key, exactly as [`Session::publish`] would.
    ///
    /// Errors: [`ClientError::Config`] for a [`PlantId`] not of this gateway
    /// or one state too large for a message.
    pub async fn publish(&self, states: &[PlantState<'_>]) -> Result<()> {
        let mut batches = Vec::new();
        {
            let mut guard = self.scratch.lock().unwrap_or_else(|p| p.into_inner());
            let (msg, buf, w) = &mut *guard;
            w.clear();
            for st in states {
                let plant = self
                    .plants
                    .get(st.plant.0)
                    .ok_or_else(|| ClientError::Config(format!("no plant {} in this gateway", st.plant.0)))?;
                msg.seq = st.seq;
                msg.t = st.t;
                msg.x.clear();
                msg.x.extend_from_slice(st.x);
                msg.q = st.q;
                sac_proto::encode_into(&*msg, Format::Bincode, buf);
                let id = plant.session.id();
                let need = BatchWriter::entry_len(id, buf);
                if 8 + need > MAX_MESSAGE_BYTES {
                    return Err(ClientError::Config(format!(
                        "a state of {} bytes does not fit a batch",
                        buf.len()
                    )));
                }
                if w.bytes_len() + need > MAX_MESSAGE_BYTES {
                    batches.push(w.as_bytes().to_vec());
                    w.clear();
                }
                w.push(id, &plant.state_sig.tag(buf), buf);
            }
            if !w.is_empty() {
                batches.push(w.as_bytes().to_vec());
            }
        }
        for b in batches {
            self.publisher
                .put(b)
                .await
                .map_err(|e| ClientError::zenoh(format!("put a batch on channel {}", self.channel), e))?;
        }
        Ok(())
    }

    /// Waits for the next action, error or loss of the server.
    ///
    /// Once the server is gone, the events already received come first, then
    /// [`GatewayEvent::ServerGone`] at once.
    pub async fn next_event(&self) -> Result<GatewayEvent> {
        loop {
            if let Some(e) = self.ready.lock().unwrap_or_else(|p| p.into_inner()).pop_front() {
                return Ok(e);
            }
            let raw = if self.gone.load(Ordering::Acquire) {
                match self.events.try_recv() {
                    Ok(r) => r,
                    Err(_) => return Ok(GatewayEvent::ServerGone),
                }
            } else {
                self.events.recv_async().await.map_err(|_| ClientError::Closed)?
            };
            self.take(raw)?;
        }
    }

    /// Appends to `out` every event already received, waiting for the first
    /// when there is none (a fleet's loop: one wake-up for a whole batch).
    pub async fn next_events(&self, out: &mut Vec<GatewayEvent>) -> Result<()> {
        out.push(self.next_event().await?);
        while let Ok(raw) = self.events.try_recv() {
            self.take(raw)?;
        }
        out.extend(self.ready.lock().unwrap_or_else(|p| p.into_inner()).drain(..));
        Ok(())
    }

    /// Decodes one sample into ready events.
    fn take(&self, raw: Incoming) -> Result<()> {
        let mut ready = self.ready.lock().unwrap_or_else(|p| p.into_inner());
        match raw {
            Incoming::Actions(s) => {
                let bytes = s.payload().to_bytes();
                let Ok(batch) = BatchReader::new(&bytes) else {
                    self.forged.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(channel = %self.channel, "dropped an unreadable batch of actions");
                    return Ok(());
                };
                for e in batch.entries() {
                    let plant = self.index.get(e.session).map(|&i| (i, &self.plants[i]));
                    match plant {
                        Some((i, p)) if p.action_sig.verify(e.payload, Some(e.tag)) => {
                            let a: ActionMsg = sac_proto::decode(e.payload, Format::Bincode)?;
                            ready.push_back(GatewayEvent::Action(PlantId(i), a));
                        }
                        _ => {
                            self.forged.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }
            Incoming::Error(i, s) => {
                let bytes = s.payload().to_bytes();
                let tag = s.attachment().map(|a| a.to_bytes());
                if !self.plants[i].error_sig.verify(&bytes, tag.as_deref()) {
                    self.forged.fetch_add(1, Ordering::Relaxed);
                    return Ok(());
                }
                let e: ErrorReply = decode_sample(s.encoding(), &bytes)?;
                if ends_session(e.code) {
                    tracing::debug!(session = %self.plants[i].session.id(), error = %e, "session ended by the server");
                }
                ready.push_back(GatewayEvent::Error(PlantId(i), e));
            }
            Incoming::Refused(s) => {
                let e: ErrorReply = decode_sample(s.encoding(), &s.payload().to_bytes())?;
                ready.push_back(GatewayEvent::Refused(e));
            }
            Incoming::Alive(s) if s.kind() == SampleKind::Delete => {
                tracing::debug!(server = %self.server, "server liveliness token deleted");
                self.gone.store(true, Ordering::Release);
            }
            Incoming::Alive(_) => {}
        }
        Ok(())
    }

    /// Moves the whole fleet to one other live server after this one has
    /// gone ([`GatewayEvent::ServerGone`]): every plant's session is
    /// re-created there with its model, preset and overrides (updates
    /// included), on a new channel, and each [`PlantId`] stays what it was.
    /// A server is picked as [`Client::create`] picks one, among those with
    /// every plant's model; tries every 20 ms until `timeout`. Returns the
    /// new server.
    ///
    /// All or nothing per server: if one plant cannot be created there (the
    /// server is full, say), the ones already created are closed and the
    /// next try starts over. Events not yet taken from the old server are
    /// dropped. The new controllers start with empty schedules, as after
    /// [`Session::failover`]; keep numbering states as before (a new session
    /// accepts any first `seq`).
    ///
    /// Errors: [`ClientError::NoServer`] when no other server could take the
    /// fleet in time, or the last refusal.
    pub async fn failover(&mut self, timeout: std::time::Duration) -> Result<String> {
        let gone = self.server.clone();
        let requests: Vec<_> = self.plants.iter().map(|p| p.session.request_anywhere()).collect();
        let deadline = std::time::Instant::now() + timeout;
        let mut last = ClientError::NoServer;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let servers = self
                .client
                .servers_within(left.min(self.client.timeout()))
                .await
                .unwrap_or_default();
            let live: Vec<_> = servers
                .into_iter()
                .filter(|s| s.server != gone && requests.iter().all(|r| s.models.contains(&r.model)))
                .collect();
            if let Some(s) = crate::client::pick_server(&live) {
                match self.move_to(&s.server, &requests).await {
                    Ok(()) => {
                        tracing::info!(from = %gone, to = %self.server, plants = self.plants.len(), "gateway failed over");
                        return Ok(self.server.clone());
                    }
                    Err(e) => last = e,
                }
            }
            if std::time::Instant::now() >= deadline {
                return Err(last);
            }
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
    }

    /// Re-creates every plant on `server` (all, or none kept), then becomes
    /// a gateway to it.
    async fn move_to(&mut self, server: &str, requests: &[crate::SessionRequest]) -> Result<()> {
        let mut created = Vec::with_capacity(requests.len());
        for req in requests {
            match self.client.create_on(server, req).await {
                Ok(info) => created.push(info),
                Err(e) => {
                    for info in created {
                        let _ = self.client.close_session(&info.session, &info.owner).await;
                    }
                    return Err(e);
                }
            }
        }
        let mut fresh = Gateway::open(&self.client, server).await?;
        let old_gone = self.gone.load(Ordering::Acquire);
        for (p, (info, req)) in std::mem::take(&mut self.plants)
            .into_iter()
            .zip(created.into_iter().zip(requests.iter().cloned()))
        {
            let mut session = p.session;
            if old_gone {
                session.mark_gone();
            }
            session.replace_with(info, req).await?;
            fresh.add(session).await?;
        }
        *fresh.forged.get_mut() = self.forged.load(Ordering::Relaxed);
        fresh.failovers = self.failovers + 1;
        *self = fresh;
        Ok(())
    }

    /// How many times [`failover`](Self::failover) moved this gateway.
    pub fn failovers(&self) -> u32 {
        self.failovers
    }

    /// Closes every plant's session, then the channel.
    pub async fn close(self) -> Result<()> {
        let mut result = Ok(());
        for p in self.plants {
            if let Err(e) = p.session.close().await
                && result.is_ok()
            {
                result = Err(e);
            }
        }
        result
    }
}
