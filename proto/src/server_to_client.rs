//! Messages a server sends to clients: actions, errors, replies to queries.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::codec::Format;
use crate::keys;
use crate::value::{Param, flex_f64, flex_vec};

/// What the SAC step produced for one state.
///
/// bincode: `u32` variant index (the discriminant below). JSON: the
/// snake_case name (`"applied"`, `"deferred"`, `"no_improvement"`,
/// `"no_descent"`, `"terminal"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionStatus {
    /// An improving action (or part of it) is to be applied: `u` and the
    /// window are set.
    Applied = 0,
    /// The time search's τ lies so late that every duration the line search
    /// had left to try starts after this sample, so nothing is committed:
    /// `u` is empty (the server sends no control it has not committed); the
    /// action answering a later state acts.
    Deferred = 1,
    /// The line search found no duration that improves the cost enough: `u`
    /// is empty, apply the default (zero) control.
    NoImprovement = 2,
    /// No action can lower the cost to first order (the mode insertion
    /// gradient is non-negative everywhere): `u` is empty.
    NoDescent = 3,
    /// The terminal linear feedback produced it (the state is inside the
    /// terminal region): `u` is set, `j_init` / `j_pred` are NaN.
    Terminal = 4,
}

impl ActionStatus {
    /// The snake_case JSON name.
    pub fn name(self) -> &'static str {
        match self {
            ActionStatus::Applied => "applied",
            ActionStatus::Deferred => "deferred",
            ActionStatus::NoImprovement => "no_improvement",
            ActionStatus::NoDescent => "no_descent",
            ActionStatus::Terminal => "terminal",
        }
    }

    /// Whether an action with this status carries a control (`u` non-empty).
    pub fn has_control(self) -> bool {
        matches!(self, ActionStatus::Applied | ActionStatus::Terminal)
    }
}

impl fmt::Display for ActionStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The answer to one [`StateMsg`](crate::StateMsg), put on
/// [`keys::action`](crate::keys::action).
///
/// The hot-path reply: bincode unless the session asked for JSON. bincode
/// layout, 80 + 8·m bytes: `seq` u64, `t0` f64, `status` u32, `u` (u64 length
/// m, then m f64), `tau` f64, `lambda` f64, `j_init` f64, `j_pred` f64,
/// `dj_dlambda` f64, `t_calc` f64, `compute_us` u32.
///
/// # The action window
///
/// `u` applies on the half-open plant-time interval `[start, end)` with
/// `start = tau - 0.5 * lambda` and `end = tau + 0.5 * lambda`, computed with
/// exactly those IEEE-754 double operations so that client and server agree
/// to the bit on where the window begins and ends. Outside every window the
/// control is zero; where windows of several actions overlap, the newest
/// action (largest `seq`) wins.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionMsg {
    /// `seq` of the state this action answers.
    pub seq: u64,
    /// `t` of the state this action answers (plant seconds): the start of
    /// the prediction.
    #[serde(with = "flex_f64")]
    pub t0: f64,
    /// What the step produced.
    pub status: ActionStatus,
    /// The control value (`nu` entries, model units, within the model's
    /// bounds); empty when there is no action (`no_improvement`,
    /// `no_descent`).
    #[serde(with = "flex_vec")]
    pub u: Vec<f64>,
    /// Centre of the window, plant seconds (the application time τ). 0 and
    /// meaningless when `u` is empty.
    #[serde(with = "flex_f64")]
    pub tau: f64,
    /// Duration of the window in seconds (λ ≥ 0). 0 and meaningless when
    /// `u` is empty.
    #[serde(with = "flex_f64")]
    pub lambda: f64,
    /// The application time τ_m that the time search (eq. 17) chose, plant
    /// seconds (`t0 + t_calc` with the search off). The window is fitted
    /// around it and then moved to start no earlier than `t0 + t_calc` (and
    /// to end within the horizon), so `tau` can differ from it. Set for
    /// `deferred`, `no_improvement` and `no_descent` too (where the action
    /// would have acted); NaN for `terminal`.
    #[serde(with = "flex_f64")]
    pub tau_m: f64,
    /// Predicted cost over the horizon without the action (cost units). NaN
    /// (JSON `"nan"`) when the terminal controller produced the action.
    #[serde(with = "flex_f64")]
    pub j_init: f64,
    /// Predicted cost over the horizon with the action applied (cost units);
    /// NaN for the terminal controller.
    #[serde(with = "flex_f64")]
    pub j_pred: f64,
    /// Mode insertion gradient dJ/dλ at `tau` for `u` (cost units per
    /// second): the first-order change of the cost per second of action;
    /// negative when the action helps. NaN when not computed.
    #[serde(with = "flex_f64")]
    pub dj_dlambda: f64,
    /// The computation allowance the server used for this step, seconds: the
    /// action never starts before `t0 + t_calc`.
    #[serde(with = "flex_f64")]
    pub t_calc: f64,
    /// Wall-clock time the server spent computing this step, microseconds
    /// (saturates at `u32::MAX`).
    pub compute_us: u32,
}

impl ActionMsg {
    /// Makes `self` a copy of `other`, reusing `self.u`'s allocation (a
    /// `clone` would allocate a new vector).
    pub fn copy_from(&mut self, other: &ActionMsg) {
        let ActionMsg {
            seq,
            t0,
            status,
            u,
            tau,
            lambda,
            tau_m,
            j_init,
            j_pred,
            dj_dlambda,
            t_calc,
            compute_us,
        } = other;
        self.u.clear();
        self.u.extend_from_slice(u);
        (self.seq, self.t0, self.status, self.tau, self.lambda, self.tau_m) =
            (*seq, *t0, *status, *tau, *lambda, *tau_m);
        (self.j_init, self.j_pred, self.dj_dlambda) = (*j_init, *j_pred, *dj_dlambda);
        (self.t_calc, self.compute_us) = (*t_calc, *compute_us);
    }

    /// Plant time at which `u` starts to apply: `tau - 0.5 * lambda`.
    pub fn start(&self) -> f64 {
        self.tau - 0.5 * self.lambda
    }

    /// Plant time at which `u` stops applying (exclusive): `tau + 0.5 * lambda`.
    pub fn end(&self) -> f64 {
        self.tau + 0.5 * self.lambda
    }
}

/// Why a server refused something. Each code has a stable number
/// ([`code`](Self::code)) and a stable snake_case JSON name
/// ([`name`](Self::name)); both never change meaning. JSON carries the name.
/// (No version-1 message carries an `ErrorCode` in bincode; there it would be
/// serde's variant index, `code() - 1`.)
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u16)]
pub enum ErrorCode {
    /// A payload could not be decoded (bad JSON/bincode, wrong field types,
    /// unknown fields, trailing bytes, an invalid id).
    Malformed = 1,
    /// `version` (or the bincode encoding's `v2`) is not one this server speaks.
    UnsupportedVersion = 2,
    /// The sample's or query's encoding is not JSON, SAC bincode, or a
    /// sniffable `zenoh/bytes`.
    UnsupportedEncoding = 3,
    /// A create request names a model the server does not have.
    UnknownModel = 4,
    /// A create request names a preset the model does not have.
    UnknownPreset = 5,
    /// An override names an unknown parameter, has the wrong kind or length,
    /// or is out of range; `field` names it.
    InvalidParams = 6,
    /// A state's `x` has not `nx` entries (or its `q` is not a location of the
    /// model).
    DimensionMismatch = 7,
    /// A state contains a NaN or infinite `t` or `x` entry.
    NonFinite = 8,
    /// A payload is larger than [`MAX_MESSAGE_BYTES`](crate::MAX_MESSAGE_BYTES).
    PayloadTooLarge = 9,
    /// A state or control request names a session this server does not
    /// (or no longer) host. Sent on the session's error key or as an error
    /// reply.
    UnknownSession = 10,
    /// A state's `seq` is not larger than the last accepted one.
    OutOfOrder = 11,
    /// The client sends states faster than the server accepts for one
    /// session; the state was dropped.
    RateLimited = 12,
    /// The server already hosts its maximum number of sessions.
    TooManySessions = 13,
    /// A control request comes from another client than the session's owner.
    NotOwner = 14,
    /// The server is shutting down and accepts no new work.
    ShuttingDown = 15,
    /// A server-side failure (a bug, a diverging model); the message says
    /// what.
    Internal = 16,
    /// A step ran past the server's step deadline and was interrupted: no
    /// action answers that state (the plant keeps what it has); `seq` names it.
    Timeout = 17,
    /// A create or update would cost more than the server's budget: the
    /// estimated step time or the controller's memory (one session, or all
    /// together). The message gives the estimate and the limit.
    OverBudget = 18,
    /// A model file (registered, or inline in a create) was refused: the
    /// message starts with the kind in brackets (`[syntax]`, `[unknown_symbol]`,
    /// `[not_affine]`, ...; `docs/models.md` lists them) and names the place,
    /// with line and column when it can.
    BadModel = 19,
    /// A model of that name already exists on this server (built in, loaded
    /// from a file or registered): a registration never replaces one.
    ModelExists = 20,
}

impl ErrorCode {
    /// Every code, in numeric order.
    pub const ALL: [ErrorCode; 20] = [
        ErrorCode::Malformed,
        ErrorCode::UnsupportedVersion,
        ErrorCode::UnsupportedEncoding,
        ErrorCode::UnknownModel,
        ErrorCode::UnknownPreset,
        ErrorCode::InvalidParams,
        ErrorCode::DimensionMismatch,
        ErrorCode::NonFinite,
        ErrorCode::PayloadTooLarge,
        ErrorCode::UnknownSession,
        ErrorCode::OutOfOrder,
        ErrorCode::RateLimited,
        ErrorCode::TooManySessions,
        ErrorCode::NotOwner,
        ErrorCode::ShuttingDown,
        ErrorCode::Internal,
        ErrorCode::Timeout,
        ErrorCode::OverBudget,
        ErrorCode::BadModel,
        ErrorCode::ModelExists,
    ];

    /// The stable numeric code (1 to 20).
    pub fn code(self) -> u16 {
        self as u16
    }

    /// The error code with this number, `None` for an unknown one.
    pub fn from_code(code: u16) -> Option<Self> {
        Self::ALL.iter().copied().find(|c| c.code() == code)
    }

    /// The stable snake_case name, the same as in JSON.
    pub fn name(self) -> &'static str {
        match self {
            ErrorCode::Malformed => "malformed",
            ErrorCode::UnsupportedVersion => "unsupported_version",
            ErrorCode::UnsupportedEncoding => "unsupported_encoding",
            ErrorCode::UnknownModel => "unknown_model",
            ErrorCode::UnknownPreset => "unknown_preset",
            ErrorCode::InvalidParams => "invalid_params",
            ErrorCode::DimensionMismatch => "dimension_mismatch",
            ErrorCode::NonFinite => "non_finite",
            ErrorCode::PayloadTooLarge => "payload_too_large",
            ErrorCode::UnknownSession => "unknown_session",
            ErrorCode::OutOfOrder => "out_of_order",
            ErrorCode::RateLimited => "rate_limited",
            ErrorCode::TooManySessions => "too_many_sessions",
            ErrorCode::NotOwner => "not_owner",
            ErrorCode::ShuttingDown => "shutting_down",
            ErrorCode::Internal => "internal",
            ErrorCode::Timeout => "timeout",
            ErrorCode::OverBudget => "over_budget",
            ErrorCode::BadModel => "bad_model",
            ErrorCode::ModelExists => "model_exists",
        }
    }
}

impl fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An error, always JSON: the payload of an error reply to a query, or a
/// sample on [`keys::error`](crate::keys::error).
///
/// `seq` and `field` are optional (absent or `null`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorReply {
    /// What went wrong, machine-readable.
    pub code: ErrorCode,
    /// What went wrong, for humans (English, one line).
    pub message: String,
    /// Optional: the `seq` of the rejected state, when the error is about one
    /// and it could be decoded.
    #[serde(default)]
    pub seq: Option<u64>,
    /// Optional: the offending field or parameter key (e.g. `"x"`,
    /// `"cost.q"`, `"version"`).
    #[serde(default)]
    pub field: Option<String>,
}

impl ErrorReply {
    /// An error without `seq` or `field`.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        ErrorReply {
            code,
            message: message.into(),
            seq: None,
            field: None,
        }
    }

    /// The same error naming the rejected state's `seq`.
    pub fn with_seq(mut self, seq: u64) -> Self {
        self.seq = Some(seq);
        self
    }

    /// The same error naming the offending field.
    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }
}

impl fmt::Display for ErrorReply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.code, self.message)?;
        if let Some(field) = &self.field {
            write!(f, " (field {field})")?;
        }
        if let Some(seq) = self.seq {
            write!(f, " (seq {seq})")?;
        }
        Ok(())
    }
}

impl std::error::Error for ErrorReply {}

/// The keys of one session, as returned in [`SessionInfo`]: clients use them
/// verbatim instead of building them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionKeys {
    /// Where the client puts [`StateMsg`](crate::StateMsg)s ([`keys::state`]).
    pub state: String,
    /// Where the server puts [`ActionMsg`]s ([`keys::action`]).
    pub action: String,
    /// Where the server puts asynchronous [`ErrorReply`]s ([`keys::error`]).
    pub error: String,
    /// The session's status queryable ([`keys::session_status`]).
    pub status: String,
    /// The session's control queryable ([`keys::control`]).
    pub control: String,
}

impl SessionKeys {
    /// The keys of session `session` in namespace `ns`.
    pub fn new(ns: &str, session: &str) -> Self {
        SessionKeys {
            state: keys::state(ns, session),
            action: keys::action(ns, session),
            error: keys::error(ns, session),
            status: keys::session_status(ns, session),
            control: keys::control(ns, session),
        }
    }
}

/// The reply to a successful [`CreateRequest`](crate::CreateRequest). JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionInfo {
    /// The server's [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
    pub version: u16,
    /// The new session's id (a valid [`keys`] id, unique in the mesh).
    pub session: String,
    /// Id of the server hosting it.
    pub server: String,
    /// The model controlled.
    pub model: String,
    /// The preset in force (the default preset's name when none was asked).
    pub preset: String,
    /// State dimension: length of [`StateMsg::x`](crate::StateMsg::x).
    pub nx: u32,
    /// Control dimension: length of a non-empty [`ActionMsg::u`].
    pub nu: u32,
    /// Names of the `nx` state entries, in order.
    pub state_names: Vec<String>,
    /// Names of the `nu` control entries, in order.
    pub control_names: Vec<String>,
    /// The full resolved parameter set (preset + overrides): every field the
    /// session has, with the value in force.
    pub params: Vec<Param>,
    /// Idle lease in force, milliseconds: the session ends after this long
    /// without a state.
    pub lease_ms: u32,
    /// Encoding of the actions the server will put.
    pub action_format: Format,
    /// The session's keys.
    pub keys: SessionKeys,
    /// The owner's capability: the 32-byte session key as 64 hex digits,
    /// known only to the creator (a query reply reaches only the querier) and
    /// never sent again. Every state put on `keys.state` and every request on
    /// `keys.control` carries as its Zenoh attachment the tag of
    /// [`auth`](crate::auth) computed with it; anything else is refused with
    /// `not_owner` and counted. The server tags its actions and errors the same
    /// way, so a client drops samples it did not get from the server. Status
    /// reads need none. Listings and status replies never show it.
    pub owner: String,
}

/// The reply to a successful [`ControlRequest`](crate::ControlRequest). JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlReply {
    /// The session controlled.
    pub session: String,
    /// `true` after a `close` (the session no longer exists), `false` after
    /// an `update`.
    pub closed: bool,
    /// The full resolved parameter set now in force (after an update);
    /// empty after a close.
    pub params: Vec<Param>,
}

/// One session in a [`SessionList`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionSummary {
    /// Session id.
    pub session: String,
    /// Model controlled.
    pub model: String,
    /// Preset in force.
    pub preset: String,
    /// Optional: the client id the session is bound to
    /// ([`CreateRequest::client`](crate::CreateRequest::client)).
    #[serde(default)]
    pub owner: Option<String>,
    /// Seconds since the session was created (server clock).
    #[serde(with = "flex_f64")]
    pub age_s: f64,
    /// States received so far.
    pub states: u64,
    /// Actions put so far.
    pub actions: u64,
}

/// The reply to a get without payload on [`keys::sessions`]. JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionList {
    /// Id of the replying server.
    pub server: String,
    /// Its sessions, in creation order.
    pub sessions: Vec<SessionSummary>,
}

/// Per-session event counters, since the session was created.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Counters {
    /// States received (decoded or not).
    pub states: u64,
    /// Actions put (every status).
    pub actions: u64,
    /// States never computed because a newer state of the session arrived
    /// before computation began (the server computes only the newest).
    pub skipped: u64,
    /// States dropped because they were too old when their turn came.
    pub stale: u64,
    /// States rejected with an [`ErrorReply`] on the error key.
    pub rejected: u64,
    /// Actions put with an empty `u` (`no_improvement`, `no_descent`).
    pub no_action: u64,
    /// Steps whose compute time exceeded the `t_calc` allowance.
    pub deadline_misses: u64,
    /// Errors of any kind reported for this session (rejections and
    /// internal failures).
    pub errors: u64,
    /// States and control requests refused for a missing or wrong owner
    /// attachment (also counted in `rejected` for states).
    pub not_owner: u64,
    /// Steps interrupted at the server's step deadline (each answered by a
    /// `timeout` error instead of an action).
    pub timeouts: u64,
}

/// Summary of a distribution of samples. All values are 0 when `count` is 0.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Percentiles {
    /// Number of samples summarised.
    pub count: u64,
    /// Median, in the unit of the field holding it.
    #[serde(with = "flex_f64")]
    pub p50: f64,
    /// 90th percentile.
    #[serde(with = "flex_f64")]
    pub p90: f64,
    /// 99th percentile.
    #[serde(with = "flex_f64")]
    pub p99: f64,
    /// Largest sample.
    #[serde(with = "flex_f64")]
    pub max: f64,
}

/// The reply to a get on [`keys::session_status`]. JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionStatus {
    /// The server's [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
    pub version: u16,
    /// Session id.
    pub session: String,
    /// Id of the hosting server.
    pub server: String,
    /// Model controlled.
    pub model: String,
    /// Preset in force.
    pub preset: String,
    /// Optional: the client id the session is bound to.
    #[serde(default)]
    pub owner: Option<String>,
    /// The full resolved parameter set in force.
    pub params: Vec<Param>,
    /// Event counters.
    pub counters: Counters,
    /// Compute time per step, microseconds.
    pub compute_us: Percentiles,
    /// Server-side latency per state, microseconds: from the state's arrival
    /// at the server to the put of its action (queueing included).
    pub latency_us: Percentiles,
    /// The computation allowance in force, seconds (`sac.t_calc`).
    #[serde(with = "flex_f64")]
    pub t_calc_s: f64,
    /// Idle lease in force, milliseconds.
    pub lease_ms: u32,
    /// Seconds since the session was created (server clock).
    #[serde(with = "flex_f64")]
    pub age_s: f64,
    /// Seconds since the last state was received (server clock); `age_s`
    /// before the first state.
    #[serde(with = "flex_f64")]
    pub idle_s: f64,
    /// Optional: the action of the last step computed, as it was published
    /// (`null` before the first one).
    #[serde(default)]
    pub last: Option<ActionMsg>,
    /// Optional: the session's recording on the server, when it is recorded
    /// (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingStatus>,
}

/// Where a recorded session's MCAP file is and how its recording goes
/// (`docs/recording.md`). Recording never delays a step: when the disk is
/// slower than the session, records are dropped and counted here.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingStatus {
    /// The file being written (the newest part), on the server's file system.
    pub path: String,
    /// Bytes written so far, all parts together.
    pub bytes: u64,
    /// Records written so far.
    pub records: u64,
    /// Records dropped: the recorder's queue was full, or recording stopped.
    pub dropped: u64,
    /// Files written so far (a file is closed and the next one started at
    /// `record.max_file_mib`).
    pub parts: u32,
    /// Optional: why recording stopped (a write error such as a full disk or
    /// an unwritable directory, or the size cap); the session steps on.
    #[serde(default)]
    pub error: Option<String>,
}

/// The reply to a get on [`keys::server_status`]. JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerStatus {
    /// The server's [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
    pub version: u16,
    /// Server id (a valid [`keys`] id).
    pub server: String,
    /// Build description (crate version, git revision), for humans.
    pub build: String,
    /// Seconds since the server started.
    #[serde(with = "flex_f64")]
    pub uptime_s: f64,
    /// Sessions hosted now.
    pub sessions: u32,
    /// Most sessions this server accepts (`too_many_sessions` beyond).
    pub max_sessions: u32,
    /// Busy fraction of the compute workers over the last seconds, 0 to 1.
    #[serde(with = "flex_f64")]
    pub load: f64,
    /// States received per second, all sessions, over the last seconds.
    #[serde(with = "flex_f64")]
    pub states_per_s: f64,
    /// Actions put per second, all sessions, over the last seconds.
    #[serde(with = "flex_f64")]
    pub actions_per_s: f64,
    /// Names of the models this server hosts.
    pub models: Vec<String>,
}

/// The reply to a get on [`keys::models`]. JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelList {
    /// The models of the replying server, sorted by name.
    pub models: Vec<ModelInfo>,
}

/// What a client needs to know about one model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelInfo {
    /// Model name, as used in [`CreateRequest::model`](crate::CreateRequest::model).
    pub name: String,
    /// One-line description for humans.
    pub description: String,
    /// Whether the model is hybrid (has several locations `q`, guards and
    /// resets); `false` = smooth, always send `q = 0`.
    pub hybrid: bool,
    /// The state entries, in the order of [`StateMsg::x`](crate::StateMsg::x).
    pub states: Vec<StateInfo>,
    /// The control entries, in the order of [`ActionMsg::u`].
    pub controls: Vec<ControlInfo>,
    /// The model's physical constants (`params.*` keys).
    pub params: Vec<ParamInfo>,
    /// The presets a session can start from; the first is the default.
    pub presets: Vec<PresetInfo>,
    /// Where the model comes from: `"built-in"`, `"file"` (loaded when the
    /// server started), `"registered"` (over the wire, see
    /// [`ModelRequest`](crate::ModelRequest)) or `"inline"` (one session's).
    /// Absent from servers before model files: read as `"built-in"`.
    #[serde(default = "builtin_origin")]
    pub origin: String,
}

fn builtin_origin() -> String {
    "built-in".into()
}

/// One state entry of a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateInfo {
    /// Entry name (e.g. `"theta"`).
    pub name: String,
    /// SI unit (e.g. `"rad"`, `"m/s"`; `""` when dimensionless).
    pub unit: String,
    /// Whether the entry is an angle (errors are wrapped to (−π, π]).
    pub angle: bool,
}

/// One control entry of a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlInfo {
    /// Entry name (e.g. `"force"`).
    pub name: String,
    /// SI unit (e.g. `"N"`).
    pub unit: String,
    /// Default lower bound (`-inf` when unbounded; JSON `"-inf"`).
    #[serde(with = "flex_f64")]
    pub min: f64,
    /// Default upper bound (`inf` when unbounded; JSON `"inf"`).
    #[serde(with = "flex_f64")]
    pub max: f64,
}

/// One physical constant of a model, overridable as `params.{name}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamInfo {
    /// Constant name (the key is `params.{name}`).
    pub name: String,
    /// SI unit.
    pub unit: String,
    /// For humans.
    pub description: String,
    /// Value used when neither preset nor override sets it.
    #[serde(with = "flex_f64")]
    pub default: f64,
}

/// One preset of a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PresetInfo {
    /// Preset name, as used in [`CreateRequest::preset`](crate::CreateRequest::preset).
    pub name: String,
    /// For humans (e.g. the paper and figure it reproduces).
    pub description: String,
}
