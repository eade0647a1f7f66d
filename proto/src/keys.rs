//! Key expressions: one function per key of the protocol.
//!
//! Every key starts with a namespace `ns` ([`DEFAULT_NS`] = `"sac"`; tests
//! use unique ones so that they do not see each other's traffic). A namespace
//! is one or more `/`-separated chunks, each a valid id (see
//! [`validate_ns`]). Ids of servers, sessions and clients are single chunks of
//! 1 to [`MAX_ID_LEN`] characters from `[A-Za-z0-9_-]` (see [`validate_id`]),
//! so they can never contain a Zenoh wildcard (`*`, `**`), a `$` sequence or
//! a `/`.
//!
//! The builders do not validate their arguments: check ids received from the
//! network with [`validate_id`] before building keys from them. The parsers
//! (`*_of_*_key`) validate what they extract.
//!
//! | function | key |
//! |---|---|
//! | [`models`] | `{ns}/models` |
//! | [`create`] | `{ns}/srv/{server}/create` |
//! | [`create_as`] | `{ns}/srv/{server}/create/{tenant}` |
//! | [`model_admin`] | `{ns}/srv/{server}/model` |
//! | [`sessions`] / [`all_sessions`] | `{ns}/srv/{server}/sessions` / `{ns}/srv/*/sessions` |
//! | [`server_status`] / [`all_server_status`] | `{ns}/srv/{server}/status` / `{ns}/srv/*/status` |
//! | [`state`] / [`all_states`] | `{ns}/ses/{session}/state` / `{ns}/ses/*/state` |
//! | [`action`] | `{ns}/ses/{session}/action` |
//! | [`error`] | `{ns}/ses/{session}/error` |
//! | [`session_status`] / [`all_session_status`] | `{ns}/ses/{session}/status` / `{ns}/ses/*/status` |
//! | [`control`] | `{ns}/ses/{session}/control` |
//! | [`batch_state`] / [`all_batch_states`] | `{ns}/srv/{server}/batch/{channel}/state` / `{ns}/srv/{server}/batch/*/state` |
//! | [`batch_action`] | `{ns}/srv/{server}/batch/{channel}/action` |
//! | [`batch_error`] | `{ns}/srv/{server}/batch/{channel}/error` |
//! | [`server_alive`] / [`all_servers_alive`] | `{ns}/alive/srv/{server}` / `{ns}/alive/srv/*` |
//! | [`client_alive`] / [`all_clients_alive`] | `{ns}/alive/cli/{client}` / `{ns}/alive/cli/*` |

use thiserror::Error;

/// The namespace used when none is configured.
pub const DEFAULT_NS: &str = "sac";

/// The longest id (server, session or client) in bytes.
pub const MAX_ID_LEN: usize = 64;

/// Why an id or a namespace is not acceptable.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum KeyError {
    /// The id (or a namespace chunk) is empty.
    #[error("id is empty")]
    Empty,
    /// The id is longer than [`MAX_ID_LEN`] bytes.
    #[error("id is {len} bytes long, at most {max} allowed")]
    TooLong {
        /// Length of the offending id in bytes.
        len: usize,
        /// [`MAX_ID_LEN`].
        max: usize,
    },
    /// The id contains a character outside `[A-Za-z0-9_-]`.
    #[error("id contains {ch:?} at byte {index}; only A-Z a-z 0-9 _ - are allowed")]
    InvalidChar {
        /// The first offending character.
        ch: char,
        /// Its byte offset in the id.
        index: usize,
    },
}

/// Checks that `id` is a valid server, session or client id: 1 to
/// [`MAX_ID_LEN`] characters from `[A-Za-z0-9_-]`.
pub fn validate_id(id: &str) -> Result<(), KeyError> {
    if id.is_empty() {
        return Err(KeyError::Empty);
    }
    if let Some((index, ch)) = id
        .char_indices()
        .find(|&(_, c)| !(c.is_ascii_alphanumeric() || c == '_' || c == '-'))
    {
        return Err(KeyError::InvalidChar { ch, index });
    }
    if id.len() > MAX_ID_LEN {
        return Err(KeyError::TooLong {
            len: id.len(),
            max: MAX_ID_LEN,
        });
    }
    Ok(())
}

/// Checks a namespace: one or more `/`-separated chunks, each a valid id
/// (so `"sac"` and `"test/run-42"` are fine, `""`, `"a//b"`, `"a/*"` are not).
pub fn validate_ns(ns: &str) -> Result<(), KeyError> {
    ns.split('/').try_for_each(validate_id)
}

/// `{ns}/models`.
///
/// - Declared by: every server, as a queryable.
/// - Read by: clients and tools with a get (payload ignored).
/// - Reply: [`ModelList`](crate::ModelList), JSON. In a mesh every server
///   replies; the lists may differ between servers.
pub fn models(ns: &str) -> String {
    format!("{ns}/models")
}

/// `{ns}/srv/{server}/model`.
///
/// - Declared by: server `server`, as a queryable.
/// - Get with: a [`ModelRequest`](crate::ModelRequest) (JSON) to register
///   or remove a model on that server only; reply: the
///   [`ModelInfo`](crate::ModelInfo). Deployments restrict it by ACL.
pub fn model_admin(ns: &str, server: &str) -> String {
    format!("{ns}/srv/{server}/model")
}

/// `{ns}/srv/{server}/create`.
///
/// - Declared by: server `server`, as a queryable.
/// - Read by: clients with a get whose payload is a
///   [`CreateRequest`](crate::CreateRequest) (JSON).
/// - Reply: a [`SessionInfo`](crate::SessionInfo) (JSON), or an error reply
///   carrying an [`ErrorReply`](crate::ErrorReply) (JSON). Servers create
///   sessions only for queries addressed to this exact concrete key, never
///   for a wildcard query (which would create one on every server).
/// - Separate from [`sessions`] so that access control can let plants create
///   without letting them list everyone's sessions.
pub fn create(ns: &str, server: &str) -> String {
    format!("{ns}/srv/{server}/create")
}

/// `{ns}/srv/{server}/create/{tenant}`: a create on behalf of `tenant`.
///
/// Like [`create`], but the session's id starts with `{tenant}_` (see
/// [`tenant_session_prefix`]) and the server counts it against the tenant's
/// quota (`limits.max_sessions_per_tenant`). The tenant is a chunk of the key,
/// not a field of the payload, so a router's access control can bind it to
/// an identity: in `deploy/secure/` a plant's certificate may create only on
/// its own tenant key and reach only its own sessions' keys. Check a tenant
/// received from the network with [`validate_tenant`].
pub fn create_as(ns: &str, server: &str, tenant: &str) -> String {
    format!("{ns}/srv/{server}/create/{tenant}")
}

/// The longest tenant name in bytes (a tenant's session id is the name, `_`
/// and 32 hex digits, within [`MAX_ID_LEN`]).
pub const MAX_TENANT_LEN: usize = 24;

/// Checks a tenant name: 1 to [`MAX_TENANT_LEN`] characters from
/// `[A-Za-z0-9-]`. No `_`: it separates the tenant from the rest of its
/// session ids, so no tenant's prefix is a prefix of another's.
pub fn validate_tenant(tenant: &str) -> Result<(), KeyError> {
    if let Some((index, ch)) = tenant.char_indices().find(|&(_, c)| c == '_') {
        return Err(KeyError::InvalidChar { ch, index });
    }
    validate_id(tenant)?;
    if tenant.len() > MAX_TENANT_LEN {
        return Err(KeyError::TooLong {
            len: tenant.len(),
            max: MAX_TENANT_LEN,
        });
    }
    Ok(())
}

/// What every session id of `tenant` starts with: `{tenant}_`. Untenanted
/// session ids are 32 hex digits and never contain `_`.
pub fn tenant_session_prefix(tenant: &str) -> String {
    format!("{tenant}_")
}

/// The tenant a session id belongs to, if any (`None` for an untenanted id).
pub fn tenant_of_session(session: &str) -> Option<&str> {
    session.split_once('_').map(|(t, _)| t)
}

/// `{ns}/srv/{server}/sessions`.
///
/// - Declared by: server `server`, as a queryable.
/// - Read by: clients and tools with a get without payload.
/// - Reply: a [`SessionList`](crate::SessionList) (JSON). A query with a
///   payload gets an error reply (`malformed`) naming [`create`].
pub fn sessions(ns: &str, server: &str) -> String {
    format!("{ns}/srv/{server}/sessions")
}

/// `{ns}/srv/*/sessions`: one get without payload lists the sessions of every
/// server of the mesh (one [`SessionList`](crate::SessionList) reply per
/// server).
pub fn all_sessions(ns: &str) -> String {
    format!("{ns}/srv/*/sessions")
}

/// `{ns}/srv/{server}/status`.
///
/// - Declared by: server `server`, as a queryable.
/// - Read by: clients and tools with a get (payload ignored).
/// - Reply: [`ServerStatus`](crate::ServerStatus), JSON.
pub fn server_status(ns: &str, server: &str) -> String {
    format!("{ns}/srv/{server}/status")
}

/// `{ns}/srv/*/status`: one get reaches every server's [`server_status`].
pub fn all_server_status(ns: &str) -> String {
    format!("{ns}/srv/*/status")
}

/// `{ns}/ses/{session}/state`.
///
/// - Put by: the client (plant) owning the session, once per sample.
/// - Read by: the server hosting the session (via its [`all_states`]
///   subscriber).
/// - Payload: [`StateMsg`](crate::StateMsg), bincode
///   ([`BINCODE_ENCODING`](crate::BINCODE_ENCODING)) or JSON
///   ([`JSON_ENCODING`](crate::JSON_ENCODING)); see
///   [`format_for_encoding`](crate::format_for_encoding).
pub fn state(ns: &str, session: &str) -> String {
    format!("{ns}/ses/{session}/state")
}

/// `{ns}/ses/*/state`: the wildcard subscriber of a server; it handles the
/// states of the sessions it hosts and ignores the others. Use
/// [`session_of_state_key`] to get the session id of a sample.
pub fn all_states(ns: &str) -> String {
    format!("{ns}/ses/*/state")
}

/// `{ns}/ses/{session}/action`.
///
/// - Put by: the server hosting the session, once per computed state.
/// - Read by: the client (subscriber).
/// - Payload: [`ActionMsg`](crate::ActionMsg), bincode, or JSON if the
///   session was created with `action_format: "json"`; the sample's encoding
///   says which.
pub fn action(ns: &str, session: &str) -> String {
    format!("{ns}/ses/{session}/action")
}

/// `{ns}/ses/{session}/error`.
///
/// - Put by: the server when it rejects a state asynchronously (malformed,
///   out of order, wrong dimension, non-finite, rate limited …).
/// - Read by: the client (subscriber).
/// - Payload: [`ErrorReply`](crate::ErrorReply), always JSON; its `seq` names
///   the rejected state when it could be decoded.
pub fn error(ns: &str, session: &str) -> String {
    format!("{ns}/ses/{session}/error")
}

/// `{ns}/ses/{session}/status`.
///
/// - Declared by: the server hosting the session, as a queryable.
/// - Read by: clients and tools with a get (payload ignored).
/// - Reply: [`SessionStatus`](crate::SessionStatus), JSON.
pub fn session_status(ns: &str, session: &str) -> String {
    format!("{ns}/ses/{session}/status")
}

/// `{ns}/ses/*/status`: one get reaches the [`session_status`] of every session.
pub fn all_session_status(ns: &str) -> String {
    format!("{ns}/ses/*/status")
}

/// `{ns}/ses/{session}/control`.
///
/// - Declared by: the server hosting the session, as a queryable.
/// - Read by: the session's client with a get carrying a payload.
/// - Query payload: [`ControlRequest`](crate::ControlRequest), JSON. Reply:
///   [`ControlReply`](crate::ControlReply) JSON, or an error reply with an
///   [`ErrorReply`](crate::ErrorReply) (JSON).
/// - Queries without a payload get no reply at all, so that a tool's
///   `get {ns}/**` is not polluted by errors.
pub fn control(ns: &str, session: &str) -> String {
    format!("{ns}/ses/{session}/control")
}

/// `{ns}/srv/{server}/batch/{channel}/state`.
///
/// - Put by: a client hosting many plants (a gateway), each sample a batch
///   of states of sessions on `server` ([`batch`](crate::batch)); `channel`
///   is an id the client picks, unique to it. A channel id `{tenant}_...`
///   may carry only that tenant's sessions, any other only untenanted ones.
/// - Read by: server `server` (subscriber on [`all_batch_states`]).
/// - Payload: a batch of bincode `StateMsg`s, encoding
///   [`BINCODE_ENCODING`](crate::BINCODE_ENCODING).
pub fn batch_state(ns: &str, server: &str, channel: &str) -> String {
    format!("{ns}/srv/{server}/batch/{channel}/state")
}

/// `{ns}/srv/{server}/batch/*/state`: server `server`'s subscriber for every
/// channel's batches.
pub fn all_batch_states(ns: &str, server: &str) -> String {
    format!("{ns}/srv/{server}/batch/*/state")
}

/// `{ns}/srv/{server}/batch/{channel}/action`.
///
/// - Put by: server `server`: the actions answering the states that came on
///   `channel`, batched ([`batch`](crate::batch)), each entry tagged as the
///   session's own action sample would be.
/// - Read by: the client that owns the channel (subscriber).
pub fn batch_action(ns: &str, server: &str, channel: &str) -> String {
    format!("{ns}/srv/{server}/batch/{channel}/action")
}

/// `{ns}/srv/{server}/batch/{channel}/error`.
///
/// - Put by: server `server` when it refuses a whole batch (malformed,
///   too large, wrong encoding, too many channels): an
///   [`ErrorReply`](crate::ErrorReply) in JSON, untagged and throttled.
///   Errors about one entry go to that session's [`error`] key as usual.
/// - Read by: the client that owns the channel.
pub fn batch_error(ns: &str, server: &str, channel: &str) -> String {
    format!("{ns}/srv/{server}/batch/{channel}/error")
}

/// `{ns}/alive/srv/{server}`.
///
/// - Declared by: every server, as a liveliness token, for its whole life.
/// - Read by: clients (liveliness get or subscriber) to find servers and to
///   notice a server's loss (its sessions are gone with it).
/// - No payload.
pub fn server_alive(ns: &str, server: &str) -> String {
    format!("{ns}/alive/srv/{server}")
}

/// `{ns}/alive/srv/*`: matches the [`server_alive`] token of every server.
pub fn all_servers_alive(ns: &str) -> String {
    format!("{ns}/alive/srv/*")
}

/// `{ns}/alive/cli/{client}`.
///
/// - Declared by: a client, as a liveliness token, before creating sessions
///   with [`CreateRequest::client`](crate::CreateRequest::client) `= Some(client)`.
/// - Read by: servers (liveliness subscriber on [`all_clients_alive`]): a
///   session created with that client id ends when the token disappears
///   (client exit, crash, or network loss beyond Zenoh's lease).
/// - No payload.
pub fn client_alive(ns: &str, client: &str) -> String {
    format!("{ns}/alive/cli/{client}")
}

/// `{ns}/alive/cli/*`: matches the [`client_alive`] token of every client.
pub fn all_clients_alive(ns: &str) -> String {
    format!("{ns}/alive/cli/*")
}

/// Extracts `{x}` from `{ns}/{prefix}/{x}{suffix}` when `{x}` is a valid id.
fn middle<'k>(ns: &str, prefix: &str, suffix: &str, key: &'k str) -> Option<&'k str> {
    let rest = key.strip_prefix(ns)?.strip_prefix('/')?.strip_prefix(prefix)?;
    let id = rest.strip_suffix(suffix)?;
    validate_id(id).ok()?;
    Some(id)
}

/// The session id of a concrete [`state`] key (`{ns}/ses/{session}/state`),
/// `None` for any other key or an invalid id.
pub fn session_of_state_key<'k>(ns: &str, key: &'k str) -> Option<&'k str> {
    middle(ns, "ses/", "/state", key)
}

/// The channel id of a concrete [`batch_state`] key of `server`, `None` for
/// any other key or an invalid id.
pub fn channel_of_batch_state_key<'k>(ns: &str, server: &str, key: &'k str) -> Option<&'k str> {
    middle(ns, &format!("srv/{server}/batch/"), "/state", key)
}

/// The client id of a concrete [`client_alive`] key (`{ns}/alive/cli/{client}`),
/// `None` for any other key or an invalid id.
pub fn client_of_alive_key<'k>(ns: &str, key: &'k str) -> Option<&'k str> {
    middle(ns, "alive/cli/", "", key)
}

/// The server id of a concrete [`server_alive`] key (`{ns}/alive/srv/{server}`),
/// `None` for any other key or an invalid id.
pub fn server_of_alive_key<'k>(ns: &str, key: &'k str) -> Option<&'k str> {
    middle(ns, "alive/srv/", "", key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builders_match_the_documented_strings() {
        let ns = "sac";
        assert_eq!(models(ns), "sac/models");
        assert_eq!(create(ns, "s1"), "sac/srv/s1/create");
        assert_eq!(create_as(ns, "s1", "plant-1"), "sac/srv/s1/create/plant-1");
        assert_eq!(sessions(ns, "s1"), "sac/srv/s1/sessions");
        assert_eq!(all_sessions(ns), "sac/srv/*/sessions");
        assert_eq!(server_status(ns, "s1"), "sac/srv/s1/status");
        assert_eq!(all_server_status(ns), "sac/srv/*/status");
        assert_eq!(state(ns, "abc"), "sac/ses/abc/state");
        assert_eq!(all_states(ns), "sac/ses/*/state");
        assert_eq!(action(ns, "abc"), "sac/ses/abc/action");
        assert_eq!(error(ns, "abc"), "sac/ses/abc/error");
        assert_eq!(session_status(ns, "abc"), "sac/ses/abc/status");
        assert_eq!(all_session_status(ns), "sac/ses/*/status");
        assert_eq!(control(ns, "abc"), "sac/ses/abc/control");
        assert_eq!(server_alive(ns, "s1"), "sac/alive/srv/s1");
        assert_eq!(all_servers_alive(ns), "sac/alive/srv/*");
        assert_eq!(client_alive(ns, "c-1"), "sac/alive/cli/c-1");
        assert_eq!(all_clients_alive(ns), "sac/alive/cli/*");
        // A multi-chunk namespace prefixes the same way.
        assert_eq!(state("t/run_7", "x"), "t/run_7/ses/x/state");
        assert_eq!(DEFAULT_NS, "sac");
    }

    #[test]
    fn parsers_invert_the_builders() {
        for ns in ["sac", "test-123", "a/b_c"] {
            for id in ["x", "Session_01-a", &"z".repeat(MAX_ID_LEN)] {
                assert_eq!(session_of_state_key(ns, &state(ns, id)), Some(id));
                assert_eq!(client_of_alive_key(ns, &client_alive(ns, id)), Some(id));
                assert_eq!(server_of_alive_key(ns, &server_alive(ns, id)), Some(id));
                assert_eq!(
                    channel_of_batch_state_key(ns, "srv-1", &batch_state(ns, "srv-1", id)),
                    Some(id)
                );
            }
        }
    }

    #[test]
    fn batch_keys() {
        assert_eq!(batch_state("sac", "s1", "g1"), "sac/srv/s1/batch/g1/state");
        assert_eq!(batch_action("sac", "s1", "g1"), "sac/srv/s1/batch/g1/action");
        assert_eq!(batch_error("sac", "s1", "g1"), "sac/srv/s1/batch/g1/error");
        assert_eq!(all_batch_states("sac", "s1"), "sac/srv/s1/batch/*/state");
        for key in [
            "sac/srv/s2/batch/g1/state",
            "sac/srv/s1/batch/g1/action",
            "sac/srv/s1/batch/*/state",
            "sac/srv/s1/batch/a/b/state",
            "sac/srv/s1/batch//state",
        ] {
            assert_eq!(channel_of_batch_state_key("sac", "s1", key), None, "{key}");
        }
    }

    #[test]
    fn parsers_reject_other_keys() {
        let ns = "sac";
        for key in [
            "sac/ses/abc/action",
            "sac/ses/abc/state/x",
            "sac/ses//state",
            "sac/ses/*/state",
            "sac/ses/a/b/state",
            "sacx/ses/abc/state",
            "other/ses/abc/state",
            "sac/ses/abc/stat",
            "sac/alive/cli/x",
            "",
        ] {
            assert_eq!(session_of_state_key(ns, key), None, "{key}");
        }
        // Namespace must match exactly, not as a prefix of a chunk.
        assert_eq!(session_of_state_key("sa", "sac/ses/abc/state"), None);
        for key in [
            "sac/alive/cli/",
            "sac/alive/cli/*",
            "sac/alive/cli/a/b",
            "sac/alive/srv/a",
        ] {
            assert_eq!(client_of_alive_key(ns, key), None, "{key}");
        }
        for key in [
            "sac/alive/srv/",
            "sac/alive/srv/**",
            "sac/alive/srv/a/b",
            "sac/alive/cli/a",
        ] {
            assert_eq!(server_of_alive_key(ns, key), None, "{key}");
        }
        let long = state(ns, &"z".repeat(MAX_ID_LEN + 1));
        assert_eq!(session_of_state_key(ns, &long), None);
    }

    #[test]
    fn tenants_are_validated_and_own_a_prefix_no_other_tenant_shares() {
        for ok in ["a", "plant-1", "Robot-42", &"x".repeat(MAX_TENANT_LEN)] {
            assert_eq!(validate_tenant(ok), Ok(()), "{ok}");
            let id = format!("{}{}", tenant_session_prefix(ok), "0".repeat(32));
            assert_eq!(validate_id(&id), Ok(()), "a tenant's session id is an id");
            assert_eq!(tenant_of_session(&id), Some(ok));
        }
        assert_eq!(validate_tenant(""), Err(KeyError::Empty));
        assert_eq!(validate_tenant("a_b"), Err(KeyError::InvalidChar { ch: '_', index: 1 }));
        assert_eq!(validate_tenant("a*"), Err(KeyError::InvalidChar { ch: '*', index: 1 }));
        assert_eq!(validate_tenant("a/b"), Err(KeyError::InvalidChar { ch: '/', index: 1 }));
        assert!(matches!(
            validate_tenant(&"x".repeat(MAX_TENANT_LEN + 1)),
            Err(KeyError::TooLong { .. })
        ));
        // `plant-1_` is not a prefix of `plant-10_...`'s ids.
        assert!(!format!("{}x", tenant_session_prefix("plant-10")).starts_with(&tenant_session_prefix("plant-1")));
        assert_eq!(tenant_of_session(&"f".repeat(32)), None);
    }

    #[test]
    fn ids_are_validated() {
        for ok in ["a", "A-z_09", "plant-7", &"x".repeat(MAX_ID_LEN)] {
            assert_eq!(validate_id(ok), Ok(()), "{ok}");
        }
        assert_eq!(validate_id(""), Err(KeyError::Empty));
        assert_eq!(
            validate_id(&"x".repeat(MAX_ID_LEN + 1)),
            Err(KeyError::TooLong {
                len: MAX_ID_LEN + 1,
                max: MAX_ID_LEN
            })
        );
        for (bad, ch, index) in [
            ("a/b", '/', 1),
            ("*", '*', 0),
            ("**", '*', 0),
            ("a b", ' ', 1),
            ("$*", '$', 0),
            ("x?y", '?', 1),
            ("a#", '#', 1),
            ("é", 'é', 0),
            ("a.b", '.', 1),
        ] {
            assert_eq!(validate_id(bad), Err(KeyError::InvalidChar { ch, index }), "{bad}");
        }
        assert_eq!(validate_ns("sac"), Ok(()));
        assert_eq!(validate_ns("test/run-42"), Ok(()));
        assert_eq!(validate_ns(""), Err(KeyError::Empty));
        assert_eq!(validate_ns("a//b"), Err(KeyError::Empty));
        assert_eq!(validate_ns("a/"), Err(KeyError::Empty));
        assert_eq!(validate_ns("a/*"), Err(KeyError::InvalidChar { ch: '*', index: 0 }));
    }
}
