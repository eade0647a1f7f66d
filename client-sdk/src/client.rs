//! [`Client`]: one Zenoh session, one client id, and the queries of the
//! protocol (discovery, create, status, control).

use std::cmp::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sac_proto::{
    Clock, ControlReply, ControlRequest, CreateRequest, ErrorReply, Format, ModelInfo, ModelList, PROTOCOL_VERSION,
    Param, ServerStatus, SessionInfo, SessionList, SessionStatus, Value, keys,
};
use serde::de::DeserializeOwned;
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::query::{ConsolidationMode, QueryTarget, Reply, ReplyError};

use crate::config::{ConnectConfig, DEFAULT_TIMEOUT};
use crate::error::{ClientError, Result};
use crate::session::Session;

/// A connection to the SAC servers of one namespace: a Zenoh session, this
/// client's id and its liveliness token `{ns}/alive/cli/{id}`.
///
/// Cheap to clone (an [`Arc`] inside); every clone shares the session and the
/// token. The token (and, for [`Client::connect`], the Zenoh session) goes
/// away with the last clone, or at once with [`Client::close`]. Sessions
/// created with [`Client::create`] are bound to the token: the server ends
/// them when it disappears.
#[derive(Clone, Debug)]
pub struct Client {
    inner: Arc<Inner>,
    timeout: Duration,
    /// Creates go to `{ns}/srv/{id}/create/{tenant}` when set.
    tenant: Option<Arc<str>>,
}

#[derive(Debug)]
struct Inner {
    zenoh: zenoh::Session,
    namespace: String,
    id: String,
    token: Mutex<Option<LivelinessToken>>,
    /// Whether `zenoh` was opened by [`Client::connect`] (and so is closed by
    /// [`Client::close`]).
    owns_session: bool,
}

impl Client {
    /// Opens a Zenoh session as `cfg` says and declares this client's
    /// liveliness token.
    ///
    /// In [`Mode::Peer`](crate::Mode::Peer) (the default) this succeeds even
    /// when no server is up yet; use [`Client::wait_for_server`] to wait for
    /// one. In [`Mode::Client`](crate::Mode::Client) it fails when no router
    /// is reachable.
    pub async fn connect(cfg: ConnectConfig) -> Result<Client> {
        let zcfg = cfg.to_zenoh_config()?;
        let id = cfg.resolve_client_id()?;
        if let Some(t) = &cfg.tenant {
            keys::validate_tenant(t).map_err(|e| ClientError::Config(format!("tenant {t:?}: {e}")))?;
        }
        let zenoh = zenoh::open(zcfg)
            .await
            .map_err(|e| ClientError::zenoh(format!("open session to {:?}", cfg.endpoints), e))?;
        let token = declare_token(&zenoh, &cfg.namespace, &id).await?;
        tracing::debug!(client = %id, ns = %cfg.namespace, "connected");
        Ok(Client {
            inner: Arc::new(Inner {
                zenoh,
                namespace: cfg.namespace,
                id,
                token: Mutex::new(Some(token)),
                owns_session: true,
            }),
            timeout: cfg.timeout,
            tenant: cfg.tenant.map(Into::into),
        })
    }

    /// Wraps an existing Zenoh session (configured by the caller) and declares
    /// the liveliness token of `client_id` in `namespace`. [`Client::close`]
    /// leaves the session open. The query timeout is 5 s; change it with
    /// [`Client::with_timeout`].
    pub async fn from_session(
        session: zenoh::Session,
        namespace: impl Into<String>,
        client_id: impl Into<String>,
    ) -> Result<Client> {
        let namespace = namespace.into();
        let id = client_id.into();
        keys::validate_ns(&namespace).map_err(|e| ClientError::Config(format!("namespace {namespace:?}: {e}")))?;
        keys::validate_id(&id).map_err(|e| ClientError::Config(format!("client id {id:?}: {e}")))?;
        let token = declare_token(&session, &namespace, &id).await?;
        Ok(Client {
            inner: Arc::new(Inner {
                zenoh: session,
                namespace,
                id,
                token: Mutex::new(Some(token)),
                owns_session: false,
            }),
            timeout: DEFAULT_TIMEOUT,
            tenant: None,
        })
    }

    /// The same client with another query timeout.
    pub fn with_timeout(mut self, timeout: Duration) -> Client {
        self.timeout = timeout;
        self
    }

    /// The same client creating on behalf of `tenant` (see
    /// [`ConnectConfig::tenant`]).
    pub fn with_tenant(mut self, tenant: &str) -> Result<Client> {
        keys::validate_tenant(tenant).map_err(|e| ClientError::Config(format!("tenant {tenant:?}: {e}")))?;
        self.tenant = Some(tenant.into());
        Ok(self)
    }

    /// The tenant this client creates for, if any.
    pub fn tenant(&self) -> Option<&str> {
        self.tenant.as_deref()
    }

    /// The query timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// This client's id.
    pub fn id(&self) -> &str {
        &self.inner.id
    }

    /// The namespace.
    pub fn namespace(&self) -> &str {
        &self.inner.namespace
    }

    /// The underlying Zenoh session.
    pub fn zenoh(&self) -> &zenoh::Session {
        &self.inner.zenoh
    }

    /// Undeclares the liveliness token (the servers then end every session
    /// bound to this client) and, if [`Client::connect`] opened it, closes the
    /// Zenoh session. Affects every clone.
    pub async fn close(&self) -> Result<()> {
        let token = self.inner.token.lock().map(|mut t| t.take()).unwrap_or(None);
        if let Some(token) = token {
            token
                .undeclare()
                .await
                .map_err(|e| ClientError::zenoh("undeclare the client token", e))?;
        }
        if self.inner.owns_session {
            self.inner
                .zenoh
                .close()
                .await
                .map_err(|e| ClientError::zenoh("close the zenoh session", e))?;
        }
        Ok(())
    }

    /// The models of the first server that answers (`{ns}/models`).
    ///
    /// [`ClientError::NoServer`] when no server answered,
    /// [`ClientError::Timeout`] when none answered in time.
    pub async fn models(&self) -> Result<Vec<ModelInfo>> {
        let key = keys::models(self.namespace());
        let list: ModelList = self
            .query_first(&key, None, None, QueryTarget::All, self.timeout)
            .await?
            .ok_or(ClientError::NoServer)?;
        Ok(list.models)
    }

    /// The status of every server that answers in time (`{ns}/srv/*/status`),
    /// sorted by server id; empty when none does.
    pub async fn servers(&self) -> Result<Vec<ServerStatus>> {
        self.servers_within(self.timeout).await
    }

    pub(crate) async fn servers_within(&self, timeout: Duration) -> Result<Vec<ServerStatus>> {
        let key = keys::all_server_status(self.namespace());
        let mut all: Vec<ServerStatus> = self.query_all(&key, timeout).await?;
        all.retain(|s| {
            let ok = keys::validate_id(&s.server).is_ok();
            if !ok {
                tracing::warn!(server = %s.server, "ignoring a server status with an invalid server id");
            }
            ok
        });
        all.sort_by(|a, b| a.server.cmp(&b.server));
        all.dedup_by(|a, b| a.server == b.server);
        Ok(all)
    }

    /// Waits until at least one server answers [`Client::servers`], and
    /// returns the one [`pick_server`] prefers. This is how a plant started
    /// before `sacd` waits for it (in peer mode the Zenoh session keeps trying
    /// to connect in the background).
    ///
    /// [`ClientError::NoServer`] if none answered within `timeout` (not a
    /// `Timeout`: nothing was lost in transit, nobody is there).
    pub async fn wait_for_server(&self, timeout: Duration) -> Result<ServerStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let servers = self.servers_within(left.min(self.timeout)).await?;
            if let Some(s) = pick_server(&servers) {
                return Ok(s.clone());
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                tracing::debug!(ns = %self.namespace(), ms = timeout.as_millis(), "no server answered");
                return Err(ClientError::NoServer);
            }
            tokio::time::sleep(left.min(Duration::from_millis(200))).await;
        }
    }

    /// Every server's session list (`{ns}/srv/*/sessions`, no payload),
    /// sorted by server id.
    pub async fn sessions(&self) -> Result<Vec<SessionList>> {
        let key = keys::all_sessions(self.namespace());
        let mut all: Vec<SessionList> = self.query_all(&key, self.timeout).await?;
        all.sort_by(|a, b| a.server.cmp(&b.server));
        Ok(all)
    }

    /// The status of session `id` (`{ns}/ses/{id}/status`).
    ///
    /// [`ClientError::Timeout`] when no one answered (unknown session, or its
    /// server unreachable).
    pub async fn session_status(&self, id: &str) -> Result<SessionStatus> {
        check_id("session", id)?;
        let key = keys::session_status(self.namespace(), id);
        self.status_at(&key).await
    }

    pub(crate) async fn status_at(&self, key: &str) -> Result<SessionStatus> {
        let s: SessionStatus = self
            .query_first(key, None, None, QueryTarget::BestMatching, self.timeout)
            .await?
            .ok_or_else(|| ClientError::UnknownSession {
                session: session_of(key),
            })?;
        check_version(s.version)?;
        Ok(s)
    }

    /// The status of every session of every server (`{ns}/ses/*/status`),
    /// sorted by server then session id.
    pub async fn session_statuses(&self) -> Result<Vec<SessionStatus>> {
        let key = keys::all_session_status(self.namespace());
        let mut all: Vec<SessionStatus> = self.query_all(&key, self.timeout).await?;
        all.sort_by(|a, b| (&a.server, &a.session).cmp(&(&b.server, &b.session)));
        Ok(all)
    }

    /// The status of server `server` (`{ns}/srv/{server}/status`).
    pub async fn server_status(&self, server: &str) -> Result<ServerStatus> {
        check_id("server", server)?;
        let key = keys::server_status(self.namespace(), server);
        let s: ServerStatus = self
            .query_first(&key, None, None, QueryTarget::BestMatching, self.timeout)
            .await?
            .ok_or(ClientError::NoServer)?;
        check_version(s.version)?;
        Ok(s)
    }

    /// Creates a session and subscribes to its actions and errors.
    ///
    /// The request goes to `req.server`, or else to the server
    /// [`pick_server`] prefers among those hosting `req.model` (among all if
    /// none lists it, so that the server's `unknown_model` reply explains).
    /// It is always sent to that server's concrete key
    /// `{ns}/srv/{server}/create`, never to a wildcard.
    ///
    /// Errors: [`ClientError::Rejected`] with the server's reason
    /// (`unknown_model`, `unknown_preset`, `invalid_params`,
    /// `too_many_sessions` ...), [`ClientError::NoServer`],
    /// [`ClientError::Version`], [`ClientError::Timeout`].
    pub async fn create(&self, req: SessionRequest) -> Result<Session> {
        let server = match &req.server {
            Some(s) => {
                check_id("server", s)?;
                s.clone()
            }
            None => {
                let servers = self.servers().await?;
                // An inline model is hosted wherever it is sent.
                let hosting: Vec<ServerStatus> = servers
                    .iter()
                    .filter(|s| req.model_text.is_some() || s.models.contains(&req.model))
                    .cloned()
                    .collect();
                let pool = if hosting.is_empty() { &servers } else { &hosting };
                pick_server(pool).ok_or(ClientError::NoServer)?.server.clone()
            }
        };
        let info = self.create_on(&server, &req).await?;
        Session::open(self.clone(), info, req.action_format, req.clone()).await
    }

    pub(crate) async fn create_on(&self, server: &str, req: &SessionRequest) -> Result<SessionInfo> {
        let key = match self.tenant() {
            Some(t) => keys::create_as(self.namespace(), server, t),
            None => keys::create(self.namespace(), server),
        };
        let payload = sac_proto::encode(&req.to_create_request(self.id()), Format::Json);
        let info: SessionInfo = self
            .query_first(&key, Some(payload), None, QueryTarget::BestMatching, self.timeout)
            .await?
            .ok_or(ClientError::NoServer)?;
        check_version(info.version)?;
        check_id("session", &info.session)?;
        check_id("server", &info.server)?;
        tracing::debug!(session = %info.session, server = %info.server, model = %info.model, "session created");
        Ok(info)
    }

    /// Registers a model file's model on server `server` (or, with `None`,
    /// on the server [`pick_server`] chooses), for every client of that
    /// server; returns it as the server lists it.
    pub async fn register_model(&self, server: Option<&str>, text: &str) -> Result<ModelInfo> {
        let req = sac_proto::ModelRequest::Register {
            version: PROTOCOL_VERSION,
            text: text.to_string(),
        };
        self.model_request(server, &req).await
    }

    /// Removes a registered model from server `server` (or the one chosen).
    pub async fn remove_model(&self, server: Option<&str>, name: &str) -> Result<ModelInfo> {
        let req = sac_proto::ModelRequest::Remove {
            version: PROTOCOL_VERSION,
            name: name.to_string(),
        };
        self.model_request(server, &req).await
    }

    async fn model_request(&self, server: Option<&str>, req: &sac_proto::ModelRequest) -> Result<ModelInfo> {
        let server = match server {
            Some(s) => {
                check_id("server", s)?;
                s.to_string()
            }
            None => pick_server(&self.servers().await?)
                .ok_or(ClientError::NoServer)?
                .server
                .clone(),
        };
        let key = keys::model_admin(self.namespace(), &server);
        let payload = sac_proto::encode(req, Format::Json);
        self.query_first(&key, Some(payload), None, QueryTarget::BestMatching, self.timeout)
            .await?
            .ok_or(ClientError::NoServer)
    }

    /// Sends a control request to session `id` (`{ns}/ses/{id}/control`),
    /// attaching `owner`, the session's capability ([`SessionInfo::owner`]);
    /// without the right one the server answers `not_owner`.
    pub async fn control(&self, id: &str, owner: &str, req: &ControlRequest) -> Result<ControlReply> {
        check_id("session", id)?;
        self.control_at(&keys::control(self.namespace(), id), owner, req).await
    }

    pub(crate) async fn control_at(&self, key: &str, owner: &str, req: &ControlRequest) -> Result<ControlReply> {
        let payload = sac_proto::encode(req, Format::Json);
        let session_key = sac_proto::auth::SessionKey::from_hex(owner)
            .map_err(|e| ClientError::Config(format!("owner capability: {e}")))?;
        let tag = session_key.signer(key).tag(&payload);
        self.query_first(key, Some(payload), Some(&tag), QueryTarget::BestMatching, self.timeout)
            .await?
            .ok_or_else(|| ClientError::UnknownSession {
                session: session_of(key),
            })
    }

    /// Closes session `id` held by the owner of capability `owner` (`"close"`
    /// on its control key).
    pub async fn close_session(&self, id: &str, owner: &str) -> Result<ControlReply> {
        self.control(id, owner, &ControlRequest::Close).await
    }

    /// Updates parameters of session `id` (capability `owner`); returns the
    /// resolved set in force.
    pub async fn update_session(&self, id: &str, owner: &str, overrides: Vec<Param>) -> Result<Vec<Param>> {
        Ok(self
            .control(id, owner, &ControlRequest::Update { overrides })
            .await?
            .params)
    }

    /// Sends a get and returns its reply channel.
    async fn get(
        &self,
        key: &str,
        payload: Option<Vec<u8>>,
        attachment: Option<&[u8]>,
        target: QueryTarget,
        timeout: Duration,
    ) -> Result<zenoh::handlers::FifoChannelHandler<Reply>> {
        let mut get = self
            .zenoh()
            .get(key)
            .target(target)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout);
        if let Some(p) = payload {
            get = get.payload(p).encoding(Encoding::APPLICATION_JSON);
        }
        if let Some(a) = attachment {
            get = get.attachment(a.to_vec());
        }
        get.await.map_err(|e| ClientError::zenoh(format!("get {key}"), e))
    }

    /// The first valid reply on `key`: `Ok(None)` when the query ended without
    /// any reply. An [`ErrorReply`] error reply is returned at once as
    /// [`ClientError::Rejected`]; undecodable replies are skipped, and their
    /// error returned if nothing better came.
    async fn query_first<T: DeserializeOwned>(
        &self,
        key: &str,
        payload: Option<Vec<u8>>,
        attachment: Option<&[u8]>,
        target: QueryTarget,
        timeout: Duration,
    ) -> Result<Option<T>> {
        let rx = self.get(key, payload, attachment, target, timeout).await?;
        let mut first_err = None;
        let deadline = tokio::time::Instant::now() + timeout + Duration::from_millis(500);
        loop {
            let reply = match tokio::time::timeout_at(deadline, rx.recv_async()).await {
                Err(_) => return Err(first_err.unwrap_or_else(|| ClientError::timeout(format!("a reply on {key}")))),
                Ok(Err(_)) => break, // the query is over
                Ok(Ok(r)) => r,
            };
            match reply.result() {
                Ok(sample) => match decode_sample::<T>(sample.encoding(), &sample.payload().to_bytes()) {
                    Ok(v) => return Ok(Some(v)),
                    Err(e) => {
                        tracing::warn!(%key, error = %e, "ignoring an undecodable reply");
                        first_err.get_or_insert(e);
                    }
                },
                Err(err) => match map_reply_error(key, err) {
                    e @ ClientError::Rejected(_) => return Err(e),
                    e => {
                        first_err.get_or_insert(e);
                    }
                },
            }
        }
        match first_err {
            Some(e) => Err(e),
            None => Ok(None),
        }
    }

    /// Every valid reply on `key` until the query ends; undecodable and error
    /// replies are logged and skipped.
    async fn query_all<T: DeserializeOwned>(&self, key: &str, timeout: Duration) -> Result<Vec<T>> {
        let rx = self.get(key, None, None, QueryTarget::All, timeout).await?;
        let deadline = tokio::time::Instant::now() + timeout + Duration::from_millis(500);
        let mut out = Vec::new();
        while let Ok(Ok(reply)) = tokio::time::timeout_at(deadline, rx.recv_async()).await {
            match reply.result() {
                Ok(sample) => match decode_sample::<T>(sample.encoding(), &sample.payload().to_bytes()) {
                    Ok(v) => out.push(v),
                    Err(e) => {
                        tracing::warn!(%key, from = %sample.key_expr(), error = %e, "ignoring an undecodable reply")
                    }
                },
                Err(err) => match map_reply_error(key, err) {
                    ClientError::Timeout { .. } => {}
                    e => tracing::warn!(%key, error = %e, "ignoring an error reply"),
                },
            }
        }
        Ok(out)
    }
}

async fn declare_token(z: &zenoh::Session, ns: &str, id: &str) -> Result<LivelinessToken> {
    let key = keys::client_alive(ns, id);
    z.liveliness()
        .declare_token(key.clone())
        .await
        .map_err(|e| ClientError::zenoh(format!("declare liveliness token {key}"), e))
}

fn check_id(what: &'static str, id: &str) -> Result<()> {
    keys::validate_id(id).map_err(|e| ClientError::InvalidId {
        what,
        id: id.to_string(),
        reason: e.to_string(),
    })
}

/// The session id in a session key `{ns}/ses/{id}/...`.
fn session_of(key: &str) -> String {
    key.split('/')
        .skip_while(|c| *c != "ses")
        .nth(1)
        .unwrap_or(key)
        .to_string()
}

fn check_version(got: u16) -> Result<()> {
    if got == PROTOCOL_VERSION {
        Ok(())
    } else {
        Err(ClientError::Version { got })
    }
}

/// Decodes a JSON (or sniffable) payload with the decoder its encoding names.
pub(crate) fn decode_sample<T: DeserializeOwned>(encoding: &Encoding, bytes: &[u8]) -> Result<T> {
    let f = sac_proto::format_for_encoding(&encoding.to_string(), bytes)?;
    Ok(sac_proto::decode(bytes, f)?)
}

/// Maps an error reply: an [`ErrorReply`] (JSON) is [`ClientError::Rejected`];
/// Zenoh's own timeout is [`ClientError::Timeout`]; anything else is
/// [`ClientError::Zenoh`]. Zenoh 1.x has no typed timeout: its query timeout
/// is an error reply it builds itself, payload `Timeout` with encoding
/// `zenoh/string` exactly, so that pair (and nothing a server could send as
/// JSON) is what is recognised.
pub(crate) fn map_reply_error(key: &str, err: &ReplyError) -> ClientError {
    map_error_payload(key, &err.encoding().to_string(), &err.payload().to_bytes())
}

fn map_error_payload(key: &str, encoding: &str, bytes: &[u8]) -> ClientError {
    if let Ok(e) = sac_proto::decode::<ErrorReply>(bytes, Format::Json) {
        return ClientError::Rejected(e);
    }
    if bytes == b"Timeout" && encoding == Encoding::ZENOH_STRING.to_string() {
        return ClientError::timeout(format!("a reply on {key}"));
    }
    let text = String::from_utf8_lossy(bytes);
    ClientError::Zenoh(format!("error reply on {key} ({encoding}): {text}"))
}

/// The server [`Client::create`] picks when none is named: the lowest
/// `sessions / max_sessions` (a server with `max_sessions == 0` counts as
/// full), ties broken by the lowest `load`, then the smallest id. `None` for
/// an empty slice.
pub fn pick_server(servers: &[ServerStatus]) -> Option<&ServerStatus> {
    servers.iter().min_by(|a, b| {
        fill_cmp(a, b)
            .then_with(|| a.load.total_cmp(&b.load))
            .then_with(|| a.server.cmp(&b.server))
    })
}

/// Compares `sessions / max_sessions` exactly (cross-multiplied in u64).
fn fill_cmp(a: &ServerStatus, b: &ServerStatus) -> Ordering {
    match (a.max_sessions, b.max_sessions) {
        (0, 0) => Ordering::Equal,
        (0, _) => Ordering::Greater,
        (_, 0) => Ordering::Less,
        (am, bm) => (u64::from(a.sessions) * u64::from(bm)).cmp(&(u64::from(b.sessions) * u64::from(am))),
    }
}

/// What [`Client::create`] asks for: a model, a preset, parameter
/// overrides, a server, a lease and the action encoding.
///
/// ```
/// use sac_client::SessionRequest;
/// use sac_client::proto::Format;
///
/// let req = SessionRequest::new("cart-pendulum")
///     .preset("paper-10hz")
///     .set("sac.t_calc", 0.015625)
///     .set("cost.q", vec![200.0, 0.0, 0.0, 50.0])
///     .set("sac.saturation", "box-qp")
///     .lease_ms(5000)
///     .action_format(Format::Json);
/// assert_eq!(req.overrides.len(), 3);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct SessionRequest {
    /// Model name (one of [`Client::models`]).
    pub model: String,
    /// Preset of the model; `None`: its default (first) preset.
    pub preset: Option<String>,
    /// Overrides applied in order on top of the preset.
    pub overrides: Vec<Param>,
    /// The server to create it on; `None`: chosen by [`pick_server`].
    pub server: Option<String>,
    /// Idle lease in milliseconds; `None`: the server's default.
    pub lease_ms: Option<u32>,
    /// Encoding of the actions the server puts (and of the states this client
    /// sends): bincode (default) or JSON.
    pub action_format: Format,
    /// A model file text to control instead of a registered model (private
    /// to the session); `model` must be its name.
    pub model_text: Option<String>,
    /// Ask the server to record the session to an MCAP file (`Some(true)`),
    /// not to (`Some(false)`), or take its default (`None`).
    pub record: Option<bool>,
    /// How the plant keeps time ([`Clock`]); `None`: not said (the server's
    /// default adaptation applies). Lockstep sessions never adapt t_calc.
    pub clock: Option<Clock>,
}

impl SessionRequest {
    /// A request for `model` with its default preset and nothing else set.
    pub fn new(model: impl Into<String>) -> Self {
        SessionRequest {
            model: model.into(),
            preset: None,
            overrides: Vec::new(),
            server: None,
            lease_ms: None,
            action_format: Format::Bincode,
            model_text: None,
            record: None,
            clock: None,
        }
    }

    /// A request for the model of a model file (its text, `docs/models.md`),
    /// sent inline: the server compiles it for this session alone.
    pub fn inline(name: impl Into<String>, text: impl Into<String>) -> Self {
        SessionRequest {
            model_text: Some(text.into()),
            ..SessionRequest::new(name)
        }
    }

    /// Starts from preset `p`.
    pub fn preset(mut self, p: impl Into<String>) -> Self {
        self.preset = Some(p.into());
        self
    }

    /// Adds the override `key = value` (a later one for the same key wins).
    pub fn set(mut self, key: impl Into<String>, value: impl Into<Value>) -> Self {
        self.overrides.push(Param::new(key, value));
        self
    }

    /// Adds several overrides.
    pub fn overrides(mut self, overrides: impl IntoIterator<Item = Param>) -> Self {
        self.overrides.extend(overrides);
        self
    }

    /// Creates the session on server `s`.
    pub fn server(mut self, s: impl Into<String>) -> Self {
        self.server = Some(s.into());
        self
    }

    /// Asks for an idle lease of `ms` milliseconds.
    pub fn lease_ms(mut self, ms: u32) -> Self {
        self.lease_ms = Some(ms);
        self
    }

    /// Asks the server to record the session (`true`) or not to (`false`);
    /// unset, the server's `record.all` decides.
    pub fn record(mut self, on: bool) -> Self {
        self.record = Some(on);
        self
    }

    /// Says how the plant keeps time: [`Clock::Lockstep`] makes the
    /// session's actions a function of its states alone (t_calc never
    /// adapts to the measured latency).
    pub fn clock(mut self, c: Clock) -> Self {
        self.clock = Some(c);
        self
    }

    /// Asks for actions (and sends states) in format `f`.
    pub fn action_format(mut self, f: Format) -> Self {
        self.action_format = f;
        self
    }

    /// The wire request, sent by client `client`.
    pub fn to_create_request(&self, client: &str) -> CreateRequest {
        CreateRequest {
            version: PROTOCOL_VERSION,
            model: self.model.clone(),
            preset: self.preset.clone(),
            overrides: self.overrides.clone(),
            client: Some(client.to_owned()),
            lease_ms: self.lease_ms,
            action_format: Some(self.action_format),
            model_text: self.model_text.clone(),
            record: self.record,
            clock: self.clock,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sac_proto::ErrorCode;

    fn status(id: &str, sessions: u32, max: u32, load: f64) -> ServerStatus {
        ServerStatus {
            version: 1,
            server: id.into(),
            build: "test".into(),
            uptime_s: 1.0,
            sessions,
            max_sessions: max,
            load,
            states_per_s: 0.0,
            actions_per_s: 0.0,
            models: vec!["m".into()],
        }
    }

    #[test]
    fn pick_server_prefers_the_least_filled() {
        assert!(pick_server(&[]).is_none());
        let s = [
            status("a", 5, 10, 0.0),
            status("b", 1, 10, 0.9),
            status("c", 3, 10, 0.0),
        ];
        assert_eq!(pick_server(&s).unwrap().server, "b");
        // The ratio counts, not the absolute number of sessions.
        let s = [status("a", 2, 4, 0.0), status("b", 10, 100, 0.5)];
        assert_eq!(pick_server(&s).unwrap().server, "b");
        // Ties on the ratio: lowest load, then smallest id.
        let s = [status("a", 1, 4, 0.5), status("b", 2, 8, 0.25), status("c", 1, 4, 0.25)];
        assert_eq!(pick_server(&s).unwrap().server, "b");
        let s = [status("z", 0, 4, 0.0), status("y", 0, 8, 0.0), status("x", 0, 2, 0.0)];
        assert_eq!(pick_server(&s).unwrap().server, "x");
        // max_sessions == 0 is full; full servers are still chosen if alone.
        let s = [status("a", 0, 0, 0.0), status("b", 7, 8, 0.9)];
        assert_eq!(pick_server(&s).unwrap().server, "b");
        let s = [status("a", 0, 0, 0.0)];
        assert_eq!(pick_server(&s).unwrap().server, "a");
        // A NaN load sorts after every number (total order) and never panics.
        let s = [status("a", 1, 2, f64::NAN), status("b", 1, 2, 0.9)];
        assert_eq!(pick_server(&s).unwrap().server, "b");
        // Large values do not overflow.
        let s = [
            status("a", u32::MAX, u32::MAX, 0.0),
            status("b", u32::MAX - 1, u32::MAX, 0.0),
        ];
        assert_eq!(pick_server(&s).unwrap().server, "b");
    }

    #[test]
    fn session_request_builder() {
        let r = SessionRequest::new("cart-pendulum");
        assert_eq!(r.model, "cart-pendulum");
        assert_eq!(r.preset, None);
        assert!(r.overrides.is_empty());
        assert_eq!(r.server, None);
        assert_eq!(r.lease_ms, None);
        assert_eq!(r.action_format, Format::Bincode);

        let r = r
            .preset("paper-10hz")
            .set("sac.t_calc", 0.015625)
            .set("cost.q", vec![200.0, 0.0])
            .set("sac.saturation", "box-qp")
            .set("terminal", true)
            .overrides([Param::new("sac.horizon", 2.0)])
            .server("srv-1")
            .lease_ms(5000)
            .action_format(Format::Json);
        assert_eq!(r.preset.as_deref(), Some("paper-10hz"));
        assert_eq!(
            r.overrides,
            vec![
                Param::new("sac.t_calc", 0.015625),
                Param::new("cost.q", Value::List(vec![200.0, 0.0])),
                Param::new("sac.saturation", Value::Text("box-qp".into())),
                Param::new("terminal", Value::Bool(true)),
                Param::new("sac.horizon", 2.0),
            ]
        );
        assert_eq!(r.server.as_deref(), Some("srv-1"));

        let c = r.to_create_request("plant-7");
        assert_eq!(c.version, PROTOCOL_VERSION);
        assert_eq!(c.model, "cart-pendulum");
        assert_eq!(c.client.as_deref(), Some("plant-7"));
        assert_eq!(c.lease_ms, Some(5000));
        assert_eq!(c.action_format, Some(Format::Json));
        // It is what the protocol's example looks like on the wire.
        let json = sac_proto::to_json_string(&SessionRequest::new("m").to_create_request("c").clone());
        assert_eq!(
            json,
            r#"{"version":4,"model":"m","preset":null,"overrides":[],"client":"c","lease_ms":null,"action_format":"bincode","model_text":null,"record":null,"clock":null}"#
        );
    }

    #[test]
    fn error_replies_are_mapped() {
        let e = ErrorReply::new(ErrorCode::UnknownPreset, "no such preset").with_field("preset");
        let json = sac_proto::to_json_string(&e);
        assert_eq!(
            map_error_payload("k", "application/json", json.as_bytes()),
            ClientError::Rejected(e.clone())
        );
        // Untyped payloads are read as JSON too.
        assert_eq!(
            map_error_payload("k", "zenoh/bytes", json.as_bytes()),
            ClientError::Rejected(e)
        );
        // Zenoh's own timeout reply.
        assert!(matches!(
            map_error_payload("sac/models", "zenoh/string", b"Timeout"),
            ClientError::Timeout { what } if what.contains("sac/models")
        ));
        // Only Zenoh's own form of it: the same word from anyone else is not.
        for (enc, bytes) in [("text/plain", &b"Timeout"[..]), ("zenoh/string", &b" Timeout\n"[..])] {
            assert!(
                matches!(map_error_payload("k", enc, bytes), ClientError::Zenoh(_)),
                "{enc} {bytes:?}"
            );
        }
        // Anything else: a zenoh error naming the key and the text.
        match map_error_payload("sac/x", "text/plain", b"denied") {
            ClientError::Zenoh(m) => assert!(m.contains("sac/x") && m.contains("denied"), "{m}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn replies_are_decoded_by_encoding() {
        let json = br#"{"models":[]}"#;
        let l: ModelList = decode_sample(&Encoding::APPLICATION_JSON, json).unwrap();
        assert!(l.models.is_empty());
        let l: ModelList = decode_sample(&Encoding::ZENOH_BYTES, json).unwrap();
        assert!(l.models.is_empty());
        assert!(matches!(
            decode_sample::<ModelList>(&Encoding::TEXT_PLAIN, json),
            Err(ClientError::Decode(sac_proto::DecodeError::UnsupportedEncoding(_)))
        ));
        assert!(matches!(
            decode_sample::<ModelList>(&Encoding::APPLICATION_JSON, br#"{"models":[],"x":1}"#),
            Err(ClientError::Decode(sac_proto::DecodeError::Malformed(_)))
        ));
    }

    #[test]
    fn versions_and_ids_are_checked() {
        assert!(check_version(PROTOCOL_VERSION).is_ok());
        assert_eq!(check_version(1), Err(ClientError::Version { got: 1 }));
        assert!(check_id("session", "s-1").is_ok());
        let e = check_id("session", "a/*").unwrap_err();
        assert!(matches!(e, ClientError::InvalidId { what: "session", .. }), "{e:?}");
        assert!(e.to_string().starts_with("invalid session id \"a/*\""), "{e}");
        assert!(!e.is_transient());
        assert_eq!(session_of("sac/ses/s-1/status"), "s-1");
        let u = ClientError::UnknownSession { session: "s-1".into() };
        assert!(!u.is_transient() && u.to_string().contains("s-1"), "{u}");
    }
}
