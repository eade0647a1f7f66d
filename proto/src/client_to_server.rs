//! Messages a client (plant) sends to a server.

use serde::{Deserialize, Serialize};

use crate::codec::Format;
use crate::value::{Param, flex_f64, flex_vec};

/// One measured state of the plant, put on [`keys::state`](crate::keys::state).
///
/// The hot-path message: bincode (or JSON), one per plant sample. bincode
/// layout, 26 + 8·n bytes: `seq` u64, `t` f64, `x` (u64 length n, then n
/// f64), `q` u16.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateMsg {
    /// Plant sequence number, strictly increasing within a session (gaps are
    /// fine). The server rejects a state whose `seq` is not larger than the
    /// last accepted one (`out_of_order`) and echoes it in the action.
    pub seq: u64,
    /// Plant time of the measurement in seconds, on the plant's own clock
    /// (no clock synchronisation with the server is needed or assumed). Must
    /// be finite and should be non-decreasing; actions are scheduled on this
    /// clock.
    #[serde(with = "flex_f64")]
    pub t: f64,
    /// The state vector, `nx` entries in the order of
    /// [`SessionInfo::state_names`](crate::SessionInfo::state_names), in the
    /// model's units (SI, angles in radians). Non-finite entries are rejected
    /// (`non_finite`), a wrong length too (`dimension_mismatch`).
    #[serde(with = "flex_vec")]
    pub x: Vec<f64>,
    /// Hybrid location (discrete mode) of the plant; 0 for smooth models.
    pub q: u16,
}

/// A request to create a session: the payload of a get on
/// [`keys::sessions`](crate::keys::sessions). Always JSON.
///
/// Optional fields (`preset`, `overrides`, `client`, `lease_ms`,
/// `action_format`, `model_text`, `record`) may be absent or `null` (`overrides` absent = `[]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateRequest {
    /// The protocol version the client speaks; must equal
    /// [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION) or the server replies
    /// `unsupported_version`.
    pub version: u16,
    /// Name of the model to control, one of [`ModelList`](crate::ModelList).
    pub model: String,
    /// Optional preset of that model (a named parameter set); `None` = the
    /// model's default preset.
    #[serde(default)]
    pub preset: Option<String>,
    /// Optional parameter overrides applied on top of the preset, in order
    /// (a later entry for the same key wins).
    #[serde(default)]
    pub overrides: Vec<Param>,
    /// Optional client id (a valid [`keys`](crate::keys) id). When set, the
    /// session is bound to the client's liveliness token
    /// [`keys::client_alive`](crate::keys::client_alive) and ends when that
    /// token disappears; only then does the server also report it as the
    /// session's `owner`.
    #[serde(default)]
    pub client: Option<String>,
    /// Optional idle lease in milliseconds: the server closes the session
    /// when it has received no state for this long. `None` = server default;
    /// servers may clamp it (the value in force is in
    /// [`SessionInfo::lease_ms`](crate::SessionInfo::lease_ms)).
    #[serde(default)]
    pub lease_ms: Option<u32>,
    /// Optional encoding of the actions the server puts for this session;
    /// `None` = [`Format::Bincode`].
    #[serde(default)]
    pub action_format: Option<Format>,
    /// Optional model file text (`docs/models.md`): the session controls
    /// this model, private to it, instead of a registered one; `model` must
    /// be the file's `name`. Refused with `bad_model` (the file's error) or
    /// `invalid_params` when the server does not accept inline models.
    #[serde(default)]
    pub model_text: Option<String>,
    /// Optional: record this session to an MCAP file on the server
    /// (`docs/recording.md`): `true` asks for it, `false` declines it, `None`
    /// takes the server's default (`record.all`). Refused with
    /// `invalid_params` (field `record`) when the server has recording
    /// requests turned off (`record.allow_request`).
    #[serde(default)]
    pub record: Option<bool>,
    /// Optional: how the client's plant keeps time. [`Clock::Lockstep`]
    /// sessions never adapt t_calc (their actions depend on the states
    /// alone, so two identical runs give identical actions; an explicit
    /// `server.adapt_t_calc: true` is refused); [`Clock::RealTime`] and
    /// `None` take the server's default (`timing.adapt_t_calc`) unless the
    /// overrides set `server.adapt_t_calc`.
    #[serde(default)]
    pub clock: Option<Clock>,
}

/// How a client's plant keeps time ([`CreateRequest::clock`]); JSON
/// `"lockstep"` or `"real_time"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// The plant waits for each action before it advances (simulation,
    /// tests, replays): plant time is not wall time.
    Lockstep,
    /// The plant runs on a wall clock and applies whatever action has
    /// arrived: late actions are lost.
    RealTime,
}

impl CreateRequest {
    /// A request for `model` with every optional field left out and the
    /// current [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
    pub fn new(model: impl Into<String>) -> Self {
        CreateRequest {
            version: crate::PROTOCOL_VERSION,
            model: model.into(),
            preset: None,
            overrides: Vec::new(),
            client: None,
            lease_ms: None,
            action_format: None,
            model_text: None,
            record: None,
            clock: None,
        }
    }
}

/// A request on a running session: the payload of a get on
/// [`keys::control`](crate::keys::control). Always JSON.
///
/// JSON forms: `{"update":{"overrides":[...]}}` and `"close"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ControlRequest {
    /// Change parameters of the running session, applied from the next state
    /// on. The reply's `params` is the full resolved set after the update;
    /// an invalid set is refused as a whole (`invalid_params`) and the
    /// session keeps its previous parameters.
    Update {
        /// Overrides applied in order on top of the session's current
        /// parameters.
        overrides: Vec<Param>,
    },
    /// End the session: the server stops computing for it, undeclares its
    /// queryables and replies with `closed: true`.
    Close,
}

/// A request to change a server's model registry: the payload of a get on
/// [`keys::model_admin`](crate::keys::model_admin). Always JSON.
///
/// JSON forms: `{"register":{"version":3,"text":"..."}}` and
/// `{"remove":{"version":3,"name":"..."}}`. The reply is the
/// [`ModelInfo`](crate::ModelInfo) registered or removed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ModelRequest {
    /// Add a model from its model file text, validated whole (every preset
    /// builds). A name already in the registry is refused (`model_exists`).
    Register {
        /// [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
        version: u16,
        /// The model file.
        text: String,
    },
    /// Remove a registered model. Sessions already running on it keep it;
    /// built-in and file models cannot be removed (`invalid_params`).
    Remove {
        /// [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
        version: u16,
        /// Its name.
        name: String,
    },
}
