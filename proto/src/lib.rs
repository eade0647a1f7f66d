//! The wire protocol of `sacd`, the networked Sequential Action Control
//! server: key expressions, messages and their encodings.
//!
//! This crate knows nothing of Zenoh or of the controller: keys are plain
//! `String`s, messages are plain structs, and [`codec`] turns them into bytes.
//! The full specification, written for client authors in any language, is
//! `docs/protocol.md` in the repository.
//!
//! # Keys
//!
//! Every key lives under a namespace (`"sac"` by default, see [`keys`]):
//!
//! - `{ns}/models`, `{ns}/srv/{server}/create`, `{ns}/srv/{server}/sessions`,
//!   `{ns}/srv/{server}/status`: queryables of each server (discover models,
//!   create sessions, list them, server health);
//! - `{ns}/ses/{session}/{state,action,error,status,control}`: one session's
//!   hot path (the client puts states, the server puts actions and errors) and
//!   its queryables (status, parameter updates, close);
//! - `{ns}/srv/{server}/batch/{channel}/{state,action,error}`: many sessions'
//!   states in one sample and their actions back in another ([`batch`]),
//!   for a process hosting many plants;
//! - `{ns}/alive/srv/{server}`, `{ns}/alive/cli/{client}`: liveliness tokens;
//!   a session bound to a client ends when the client's token disappears.
//!
//! Server, session and client ids are single key chunks matching
//! `[A-Za-z0-9_-]{1,64}` ([`keys::validate_id`]).
//!
//! # Messages
//!
//! - Client → server ([`client_to_server`]): [`StateMsg`] (hot path),
//!   [`CreateRequest`], [`ControlRequest`].
//! - Server → client ([`server_to_client`]): [`ActionMsg`] (hot path),
//!   [`ErrorReply`], [`SessionInfo`], [`ControlReply`], [`SessionList`],
//!   [`SessionStatus`], [`ServerStatus`], [`ModelList`].
//! - Parameters ([`value`]): [`Param`] = dotted key + [`Value`] (number,
//!   list, text or bool).
//!
//! Decoding is strict: unknown JSON fields, trailing bytes and oversized
//! payloads ([`MAX_MESSAGE_BYTES`]) are errors.
//!
//! # Encodings
//!
//! The hot-path messages travel as bincode ([`BINCODE_ENCODING`],
//! `application/x-sac-bincode;v3`: little-endian, fixed-width integers, u64
//! lengths, no field names) or, on request, JSON; everything else is JSON
//! ([`JSON_ENCODING`]). A receiver picks the decoder from the Zenoh encoding
//! with [`format_for_encoding`], sniffing untyped `zenoh/bytes` payloads.
//! Non-finite floats are the strings `"inf"`, `"-inf"`, `"nan"` in JSON.
//!
//! # Versioning
//!
//! [`PROTOCOL_VERSION`] is carried in [`CreateRequest::version`],
//! [`SessionInfo::version`], [`SessionStatus::version`] and
//! [`ServerStatus::version`], and as the `v3` schema of the bincode encoding.
//! It is bumped when a hot-path layout changes; a server refuses other
//! versions with [`ErrorCode::UnsupportedVersion`].
//!
//! # One exchange
//!
//! ```
//! use sac_proto::*;
//!
//! // 1. The client creates a session: a get on the server's create key
//! //    with a JSON CreateRequest as payload.
//! let key = keys::create(keys::DEFAULT_NS, "srv-1");
//! assert_eq!(key, "sac/srv/srv-1/create");
//! let mut req = CreateRequest::new("cart-pendulum");
//! req.overrides.push(Param::new("sac.horizon", 1.5));
//! let query_payload = encode(&req, Format::Json);
//!
//! // 2. The server decodes it and replies with a SessionInfo (JSON)...
//! let got: CreateRequest = decode(&query_payload, Format::Json).unwrap();
//! assert_eq!(got, req);
//! let info_keys = SessionKeys::new(keys::DEFAULT_NS, "s-0001");
//!
//! // 3. The client puts states (bincode) on info_keys.state...
//! let state = StateMsg { seq: 42, t: 2.5, x: vec![0.25, -0.5, 3.0, 1.5], q: 0 };
//! let bytes = encode(&state, Format::Bincode);
//! assert_eq!(bytes.len(), 26 + 8 * 4);
//!
//! // 4. ...the server picks the decoder from the sample's encoding...
//! let f = format_for_encoding(BINCODE_ENCODING, &bytes).unwrap();
//! let decoded: StateMsg = decode(&bytes, f).unwrap();
//! assert_eq!(keys::session_of_state_key("sac", &info_keys.state), Some("s-0001"));
//!
//! // 5. ...and answers with an action on info_keys.action.
//! let action = ActionMsg {
//!     seq: decoded.seq,
//!     t0: decoded.t,
//!     status: ActionStatus::Applied,
//!     u: vec![-3.5],
//!     tau: 2.5625,
//!     lambda: 0.0625,
//!     tau_m: 2.5625,
//!     j_init: 12.5,
//!     j_pred: 11.75,
//!     dj_dlambda: -24.0,
//!     t_calc: 0.015625,
//!     compute_us: 850,
//! };
//! let a: ActionMsg = decode(&encode(&action, Format::Bincode), Format::Bincode).unwrap();
//! assert_eq!((a.start(), a.end()), (2.53125, 2.59375));
//! ```

#![deny(missing_docs)]

pub mod auth;
pub mod batch;
pub mod client_to_server;
pub mod codec;
pub mod keys;
pub mod server_to_client;
pub mod stats;
pub mod value;

#[cfg(test)]
mod tests;

/// The protocol version: sent in [`CreateRequest::version`] and every
/// status/info message. Version 4 added `ActionMsg::tau_m` (so the bincode
/// schema of [`BINCODE_ENCODING`] is `v3`) and `CreateRequest::clock`.
/// Version 3 added model files (the `model` admin key,
/// `CreateRequest::model_text`, `ModelInfo::origin`, `bad_model` and
/// `model_exists`) with the bincode layouts of version 2.
pub const PROTOCOL_VERSION: u16 = 4;

pub use client_to_server::{Clock, ControlRequest, CreateRequest, ModelRequest, StateMsg};
pub use codec::{
    BINCODE_ENCODING, BINCODE_MIME, BINCODE_SCHEMA, DecodeError, Format, JSON_ENCODING, MAX_MESSAGE_BYTES,
    ZENOH_RX_LIMIT_CLIENT, ZENOH_RX_LIMIT_DAEMON, decode, encode, encode_into, format_for_encoding, to_json_string,
};
pub use keys::KeyError;
pub use server_to_client::{
    ActionMsg, ActionStatus, ControlInfo, ControlReply, Counters, ErrorCode, ErrorReply, ModelInfo, ModelList,
    ParamInfo, Percentiles, PresetInfo, RecordingStatus, ServerStatus, SessionInfo, SessionKeys, SessionList,
    SessionStatus, SessionSummary, StateInfo,
};
pub use value::{Param, Value};
