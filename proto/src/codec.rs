//! Encodings: the only module that calls `bincode` or `serde_json`, so the
//! binary format can later move off bincode 2 (unmaintained; its 3.0.0
//! crates.io release is deliberately broken) without touching any caller.
//!
//! # Formats
//!
//! - [`Format::Bincode`], Zenoh encoding [`BINCODE_ENCODING`]
//!   (`application/x-sac-bincode;v3`): the hot path ([`StateMsg`](crate::StateMsg),
//!   [`ActionMsg`](crate::ActionMsg)). The configuration is fixed:
//!   `bincode::config::standard().with_little_endian().with_fixed_int_encoding().with_limit::<65536>()`,
//!   i.e. little-endian, fixed-width integers (u16 = 2 bytes, u32 = 4, u64 = 8),
//!   f64 = 8 bytes IEEE-754, bool = 1 byte, String / Vec = u64 length then
//!   the UTF-8 bytes / elements, Option = 1 tag byte (0 / 1) then the value,
//!   enum = u32 variant index then the fields, struct fields in declaration
//!   order without names or padding. Decoding rejects trailing bytes.
//! - [`Format::Json`], Zenoh encoding [`JSON_ENCODING`] (`application/json`):
//!   every message, with the non-finite float convention of
//!   [`value`](crate::value). Decoding rejects unknown fields and trailing
//!   content.
//!
//! Both decoders refuse inputs over [`MAX_MESSAGE_BYTES`].

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::server_to_client::ErrorCode;

/// The largest payload [`decode`] accepts, in bytes.
pub const MAX_MESSAGE_BYTES: usize = 65536;

/// The Zenoh receive limit (`transport/link/rx/max_message_size`) of a
/// daemon: a request or state plus Zenoh's framing, so an oversized message
/// is dropped by Zenoh before it is reassembled, not read whole.
pub const ZENOH_RX_LIMIT_DAEMON: usize = 2 * MAX_MESSAGE_BYTES;

/// The Zenoh receive limit of clients and routers: the largest reply (the
/// model registry, about a tenth of this) with room to grow.
pub const ZENOH_RX_LIMIT_CLIENT: usize = 1 << 20;

/// The Zenoh encoding of SAC bincode payloads: MIME-like type
/// [`BINCODE_MIME`] with schema [`BINCODE_SCHEMA`].
pub const BINCODE_ENCODING: &str = "application/x-sac-bincode;v3";

/// The type part of [`BINCODE_ENCODING`].
pub const BINCODE_MIME: &str = "application/x-sac-bincode";

/// The schema part of [`BINCODE_ENCODING`]: the version of the bincode
/// layouts, bumped only when a bincode layout changes (`v3` since protocol
/// version 4).
pub const BINCODE_SCHEMA: &str = "v3";

/// The Zenoh encoding of JSON payloads.
pub const JSON_ENCODING: &str = "application/json";

/// A wire format. Serialized (in [`CreateRequest`](crate::CreateRequest) and
/// [`SessionInfo`](crate::SessionInfo)) as `"bincode"` or `"json"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// SAC bincode ([`BINCODE_ENCODING`]): compact, for the hot path.
    #[default]
    Bincode,
    /// JSON ([`JSON_ENCODING`]): readable, for tools and scripts.
    Json,
}

impl Format {
    /// The Zenoh encoding string a sender sets for payloads in this format.
    pub fn encoding(self) -> &'static str {
        match self {
            Format::Bincode => BINCODE_ENCODING,
            Format::Json => JSON_ENCODING,
        }
    }
}

/// Why a payload could not be decoded.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The bytes are not a valid message of the expected type (syntax, field
    /// types, unknown fields, truncated input, bogus lengths).
    #[error("malformed payload: {0}")]
    Malformed(String),
    /// The payload exceeds [`MAX_MESSAGE_BYTES`].
    #[error("payload of {len} bytes exceeds the limit of {max}")]
    TooLarge {
        /// Payload length in bytes.
        len: usize,
        /// [`MAX_MESSAGE_BYTES`].
        max: usize,
    },
    /// The Zenoh encoding is not one this protocol uses.
    #[error("unsupported encoding {0:?}")]
    UnsupportedEncoding(String),
    /// The encoding is SAC bincode, but of another layout version.
    #[error("unsupported protocol version: {0}")]
    UnsupportedVersion(String),
    /// A complete bincode message was followed by extra bytes.
    #[error("{extra} trailing bytes after the message")]
    TrailingBytes {
        /// How many bytes were left over.
        extra: usize,
    },
}

impl DecodeError {
    /// The [`ErrorCode`] a server reports for this error.
    pub fn error_code(&self) -> ErrorCode {
        match self {
            DecodeError::Malformed(_) | DecodeError::TrailingBytes { .. } => ErrorCode::Malformed,
            DecodeError::TooLarge { .. } => ErrorCode::PayloadTooLarge,
            DecodeError::UnsupportedEncoding(_) => ErrorCode::UnsupportedEncoding,
            DecodeError::UnsupportedVersion(_) => ErrorCode::UnsupportedVersion,
        }
    }
}

/// The bincode configuration of the protocol (see the module docs).
fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
        .with_limit::<MAX_MESSAGE_BYTES>()
}

/// Picks the decoder for a payload from its Zenoh encoding string (as
/// `Encoding::to_string()` gives it) and, for untyped payloads, its content.
///
/// - `application/json` or `text/json`, with or without a `;schema` suffix:
///   [`Format::Json`].
/// - [`BINCODE_ENCODING`] (`application/x-sac-bincode;v3`): [`Format::Bincode`];
///   `application/x-sac-bincode` with any other (or no) schema:
///   [`DecodeError::UnsupportedVersion`].
/// - `zenoh/bytes` (Zenoh's default, what `z_put` and most CLIs send) or
///   `""`, with or without a schema: sniffed: if the first non-whitespace byte
///   is `{`, `[` or `"` the payload is JSON, otherwise bincode. Sniffing is a
///   convenience for tools typing JSON by hand: bincode senders must set
///   [`BINCODE_ENCODING`], since an untyped bincode `StateMsg` whose first
///   non-whitespace byte happens to be one of those characters (e.g.
///   `seq = 123`) would be read as JSON.
/// - anything else: [`DecodeError::UnsupportedEncoding`].
///
/// The MIME type part is compared ASCII-case-insensitively, the schema
/// exactly.
pub fn format_for_encoding(encoding: &str, payload: &[u8]) -> Result<Format, DecodeError> {
    let (mime, schema) = match encoding.split_once(';') {
        Some((m, s)) => (m.trim(), Some(s)),
        None => (encoding.trim(), None),
    };
    if mime.eq_ignore_ascii_case(JSON_ENCODING) || mime.eq_ignore_ascii_case("text/json") {
        Ok(Format::Json)
    } else if mime.eq_ignore_ascii_case(BINCODE_MIME) {
        match schema {
            Some(BINCODE_SCHEMA) => Ok(Format::Bincode),
            Some(other) => Err(DecodeError::UnsupportedVersion(format!(
                "bincode layout {other:?}, this side speaks {BINCODE_SCHEMA:?}"
            ))),
            None => Err(DecodeError::UnsupportedVersion(format!(
                "{BINCODE_MIME} without a version, expected {BINCODE_ENCODING:?}"
            ))),
        }
    } else if mime.is_empty() || mime.eq_ignore_ascii_case("zenoh/bytes") {
        Ok(sniff(payload))
    } else {
        Err(DecodeError::UnsupportedEncoding(encoding.to_owned()))
    }
}

/// JSON if the first non-whitespace byte opens an object, array or string.
fn sniff(payload: &[u8]) -> Format {
    match payload.iter().find(|b| !b.is_ascii_whitespace()) {
        Some(b'{' | b'[' | b'"') => Format::Json,
        _ => Format::Bincode,
    }
}

/// Encodes `msg` in format `f` into a new buffer.
///
/// # Panics
///
/// Only if `T`'s `Serialize` implementation fails, which no type of this
/// crate does.
pub fn encode<T: Serialize>(msg: &T, f: Format) -> Vec<u8> {
    let mut buf = Vec::new();
    encode_into(msg, f, &mut buf);
    buf
}

/// Encodes `msg` in format `f` into `buf`, replacing its content but keeping
/// its allocation (for the hot path: one buffer per session).
///
/// # Panics
///
/// As [`encode`].
pub fn encode_into<T: Serialize>(msg: &T, f: Format, buf: &mut Vec<u8>) {
    buf.clear();
    match f {
        Format::Bincode => {
            bincode::serde::encode_into_std_write(msg, buf, bincode_config())
                .expect("bincode encoding of a sac-proto message cannot fail");
        }
        Format::Json => {
            serde_json::to_writer(buf, msg).expect("JSON encoding of a sac-proto message cannot fail");
        }
    }
}

/// Encodes `msg` as JSON text (for logs, CLIs and error replies).
///
/// # Panics
///
/// As [`encode`].
pub fn to_json_string<T: Serialize>(msg: &T) -> String {
    serde_json::to_string(msg).expect("JSON encoding of a sac-proto message cannot fail")
}

/// Decodes one message of type `T` in format `f`.
///
/// Rejects payloads over [`MAX_MESSAGE_BYTES`] ([`DecodeError::TooLarge`]),
/// malformed or truncated input and unknown JSON fields
/// ([`DecodeError::Malformed`]), and bytes after a complete bincode message
/// ([`DecodeError::TrailingBytes`]; trailing non-whitespace after JSON is
/// [`DecodeError::Malformed`]).
pub fn decode<T: DeserializeOwned>(bytes: &[u8], f: Format) -> Result<T, DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    match f {
        Format::Bincode => {
            let (msg, used) = bincode::serde::decode_from_slice(bytes, bincode_config())
                .map_err(|e| DecodeError::Malformed(e.to_string()))?;
            if used != bytes.len() {
                return Err(DecodeError::TrailingBytes {
                    extra: bytes.len() - used,
                });
            }
            Ok(msg)
        }
        Format::Json => serde_json::from_slice(bytes).map_err(|e| DecodeError::Malformed(e.to_string())),
    }
}
