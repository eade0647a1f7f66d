//! [`ClientError`]: everything that can go wrong talking to `sacd`.

use sac_proto::{DecodeError, ErrorCode, ErrorReply};
use thiserror::Error;

/// The result type of this crate.
pub type Result<T, E = ClientError> = std::result::Result<T, E>;

/// Why a client call failed.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum ClientError {
    /// Zenoh refused an operation (opening the session, declaring an entity,
    /// sending a query or a sample). The text names the operation and the key.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A reply or sample could not be decoded.
    #[error("cannot decode: {0}")]
    Decode(DecodeError),
    /// The server refused the request (an error reply, or an error sample
    /// answering one of this client's states).
    #[error("rejected by the server: {0}")]
    Rejected(ErrorReply),
    /// No (valid) answer arrived in time.
    #[error("timed out waiting for {what}")]
    Timeout {
        /// What was awaited (e.g. `"a reply on sac/models"`).
        what: String,
    },
    /// The server hosting the session went away (its liveliness token was
    /// deleted), or reported that the session no longer exists
    /// (`unknown_session`) or that it is shutting down (`shutting_down`).
    #[error("server {server} is gone (or no longer hosts the session)")]
    ServerGone {
        /// Id of the server.
        server: String,
    },
    /// No server answered (none is running in this namespace, or none is
    /// reachable).
    #[error("no sacd server answered (is one running in this namespace and reachable?)")]
    NoServer,
    /// The server speaks another protocol version.
    #[error(
        "the server speaks protocol version {got}, this client speaks {}",
        sac_proto::PROTOCOL_VERSION
    )]
    Version {
        /// The version the server announced.
        got: u16,
    },
    /// The session or client was closed, or its Zenoh session ended.
    #[error("closed")]
    Closed,
    /// An id given to the client is not a valid key chunk (`keys`: 1 to 64
    /// of `[A-Za-z0-9_-]`): a mistyped session or server id. Nothing was sent.
    #[error("invalid {what} id {id:?}: {reason}")]
    InvalidId {
        /// `"session"` or `"server"`.
        what: &'static str,
        /// The id as given.
        id: String,
        /// What is wrong with it.
        reason: String,
    },
    /// No server answered for this session: the query ended before its
    /// timeout with no reply, so no server this client can reach declares the
    /// session's keys. Not transient: the id is wrong, the session ended, or
    /// (in a secured deployment) this client may not reach it.
    #[error("no server answered for session {session} (closed, expired, a wrong id, or not reachable by this client)")]
    UnknownSession {
        /// The session id asked for.
        session: String,
    },
    /// The client configuration is invalid (a bad namespace or client id, an
    /// unreadable Zenoh configuration file, a rejected Zenoh setting).
    #[error("invalid configuration: {0}")]
    Config(String),
}

impl ClientError {
    /// A [`ClientError::Zenoh`] naming the operation that failed.
    pub(crate) fn zenoh(what: impl std::fmt::Display, err: impl std::fmt::Display) -> Self {
        ClientError::Zenoh(format!("{what}: {err}"))
    }

    /// A [`ClientError::Timeout`].
    pub(crate) fn timeout(what: impl Into<String>) -> Self {
        ClientError::Timeout { what: what.into() }
    }

    /// The server's error code, for [`ClientError::Rejected`].
    pub fn code(&self) -> Option<ErrorCode> {
        match self {
            ClientError::Rejected(e) => Some(e.code),
            _ => None,
        }
    }

    /// Whether retrying the same call later may succeed (timeouts, a missing
    /// or vanished server, transient server conditions such as
    /// `rate_limited`, `too_many_sessions`, `timeout`).
    pub fn is_transient(&self) -> bool {
        match self {
            ClientError::Timeout { .. } | ClientError::NoServer | ClientError::ServerGone { .. } => true,
            ClientError::Rejected(e) => matches!(
                e.code,
                ErrorCode::RateLimited | ErrorCode::TooManySessions | ErrorCode::Timeout | ErrorCode::ShuttingDown
            ),
            _ => false,
        }
    }
}

impl From<DecodeError> for ClientError {
    fn from(e: DecodeError) -> Self {
        ClientError::Decode(e)
    }
}

impl From<ErrorReply> for ClientError {
    fn from(e: ErrorReply) -> Self {
        ClientError::Rejected(e)
    }
}

/// Whether an error sample on a session's error key means the session is over
/// (`unknown_session`: closed, lease expired, owner gone; `shutting_down`).
pub fn ends_session(code: ErrorCode) -> bool {
    matches!(code, ErrorCode::UnknownSession | ErrorCode::ShuttingDown)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejected_shows_code_name_and_message() {
        let e =
            ClientError::Rejected(ErrorReply::new(ErrorCode::UnknownPreset, "no preset \"fast\"").with_field("preset"));
        let s = e.to_string();
        assert!(s.contains("unknown_preset"), "{s}");
        assert!(s.contains("no preset \"fast\""), "{s}");
        assert_eq!(e.code(), Some(ErrorCode::UnknownPreset));
        assert!(!e.is_transient());
    }

    #[test]
    fn conversions_and_display() {
        let d = DecodeError::Malformed("x".into());
        assert_eq!(ClientError::from(d.clone()), ClientError::Decode(d));
        let r = ErrorReply::new(ErrorCode::RateLimited, "slow down");
        let e = ClientError::from(r.clone());
        assert_eq!(e, ClientError::Rejected(r));
        assert!(e.is_transient());
        assert!(
            ClientError::timeout("a reply on sac/models")
                .to_string()
                .contains("sac/models")
        );
        assert!(ClientError::Version { got: 7 }.to_string().contains('7'));
        assert!(
            ClientError::ServerGone { server: "s1".into() }
                .to_string()
                .contains("s1")
        );
        assert!(
            ClientError::zenoh("declare publisher on a/b", "boom")
                .to_string()
                .contains("a/b: boom")
        );
        assert_eq!(ClientError::NoServer.code(), None);
    }

    #[test]
    fn only_unknown_session_and_shutting_down_end_a_session() {
        for c in ErrorCode::ALL {
            assert_eq!(
                ends_session(c),
                c == ErrorCode::UnknownSession || c == ErrorCode::ShuttingDown,
                "{c}"
            );
        }
    }
}
