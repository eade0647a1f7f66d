//! Sample authentication: every state, action, error and control request of
//! a session carries a tag that only its creator and its server can compute.
//!
//! The create reply ([`SessionInfo::owner`](crate::SessionInfo::owner)) hands
//! the creator a 32-byte session key as 64 hex digits. A query reply reaches
//! only the querier, so the key never travels on a published key expression.
//! From then on the Zenoh attachment of each sample is a [`TAG_LEN`]-byte tag:
//!
//! ```text
//! tag = HMAC-SHA256(key, "sac-mac-v2" 0x00 key_expr 0x00 payload)[0..16]
//! ```
//!
//! `key_expr` is the UTF-8 of the key the sample is meant for (the session's
//! `state`, `action`, `error` or `control` key as in
//! [`SessionKeys`](crate::SessionKeys)), so a tag is bound to one session and
//! one direction and cannot be moved to another key. Replays are harmless:
//! a state's `seq` must grow, and an action answers one `seq`.
//!
//! HMAC-SHA256 because every language's standard library has it (Python's
//! `hmac` + `hashlib`), and it costs well under a microsecond on these
//! payload sizes (see the `auth` bench of `sac-server`).

use std::fmt;

use ring::hmac;

/// Bytes of a tag (HMAC-SHA256 truncated to 128 bits).
pub const TAG_LEN: usize = 16;

/// Bytes of a session key.
pub const KEY_LEN: usize = 32;

/// The domain-separation prefix hashed before the key expression.
pub const MAC_DOMAIN: &[u8] = b"sac-mac-v2";

/// A session key could not be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("a session key is {KEY_LEN} bytes as {} lowercase or uppercase hex digits", 2 * KEY_LEN)]
pub struct BadKey;

/// A session's key, ready to tag and verify samples.
#[derive(Clone)]
pub struct SessionKey {
    key: hmac::Key,
}

impl fmt::Debug for SessionKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("SessionKey(..)") // never print the secret
    }
}

impl SessionKey {
    /// A key from its raw bytes.
    pub fn new(bytes: &[u8; KEY_LEN]) -> Self {
        SessionKey {
            key: hmac::Key::new(hmac::HMAC_SHA256, bytes),
        }
    }

    /// A key from its 64 hex digits (as in `SessionInfo.owner`).
    pub fn from_hex(hex: &str) -> Result<Self, BadKey> {
        let s = hex.as_bytes();
        if s.len() != 2 * KEY_LEN {
            return Err(BadKey);
        }
        let mut bytes = [0u8; KEY_LEN];
        for (i, b) in bytes.iter_mut().enumerate() {
            let hi = hex_digit(s[2 * i]).ok_or(BadKey)?;
            let lo = hex_digit(s[2 * i + 1]).ok_or(BadKey)?;
            *b = (hi << 4) | lo;
        }
        Ok(Self::new(&bytes))
    }

    /// A tagger for samples on `key_expr` (the MAC state after the prefix is
    /// kept, so each sample hashes only its payload).
    pub fn signer(&self, key_expr: &str) -> Signer {
        let mut ctx = hmac::Context::with_key(&self.key);
        ctx.update(MAC_DOMAIN);
        ctx.update(&[0]);
        ctx.update(key_expr.as_bytes());
        ctx.update(&[0]);
        Signer { ctx }
    }
}

fn hex_digit(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// Writes `bytes` as lowercase hex.
pub fn to_hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(2 * bytes.len());
    for b in bytes {
        s.push(DIGITS[(b >> 4) as usize] as char);
        s.push(DIGITS[(b & 15) as usize] as char);
    }
    s
}

/// Tags and verifies the samples of one key expression of one session.
#[derive(Clone)]
pub struct Signer {
    ctx: hmac::Context,
}

impl fmt::Debug for Signer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Signer(..)")
    }
}

impl Signer {
    /// The tag of `payload`.
    pub fn tag(&self, payload: &[u8]) -> [u8; TAG_LEN] {
        let mut ctx = self.ctx.clone();
        ctx.update(payload);
        let full = ctx.sign();
        let mut t = [0u8; TAG_LEN];
        t.copy_from_slice(&full.as_ref()[..TAG_LEN]);
        t
    }

    /// Whether `tag` (a sample's attachment) is `payload`'s tag. Compares in
    /// constant time; a missing or wrong-length tag is simply false.
    pub fn verify(&self, payload: &[u8], tag: Option<&[u8]>) -> bool {
        let Some(tag) = tag else { return false };
        if tag.len() != TAG_LEN {
            return false;
        }
        let want = self.tag(payload);
        want.iter().zip(tag).fold(0u8, |d, (a, b)| d | (a ^ b)) == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEX: &str = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f";

    #[test]
    fn tags_bind_key_key_expr_and_payload() {
        let k = SessionKey::from_hex(HEX).unwrap();
        let s = k.signer("sac/ses/a/state");
        let t = s.tag(b"payload");
        assert!(s.verify(b"payload", Some(&t)));
        assert!(!s.verify(b"payloae", Some(&t)));
        assert!(!s.verify(b"payload", Some(&t[..15])));
        assert!(!s.verify(b"payload", None));
        assert!(!k.signer("sac/ses/a/action").verify(b"payload", Some(&t)));
        assert!(!k.signer("sac/ses/b/state").verify(b"payload", Some(&t)));
        let other = SessionKey::from_hex(&HEX.replace("1f", "ff")).unwrap();
        assert!(!other.signer("sac/ses/a/state").verify(b"payload", Some(&t)));
        assert_eq!(
            SessionKey::from_hex(&HEX.to_uppercase())
                .unwrap()
                .signer("sac/ses/a/state")
                .tag(b"payload"),
            t
        );
    }

    #[test]
    fn known_answer() {
        // HMAC-SHA256 with key 00..1f over "sac-mac-v2\0sac/ses/a/state\0payload",
        // computed independently (Python: hmac.new(key, msg, hashlib.sha256)).
        let k = SessionKey::from_hex(HEX).unwrap();
        assert_eq!(
            to_hex(&k.signer("sac/ses/a/state").tag(b"payload")),
            KNOWN_TAG,
            "the tag layout changed: docs/protocol.md specifies it"
        );
    }

    const KNOWN_TAG: &str = "6db02efc8f8ae1ab5fb0cbe13de70622";

    #[test]
    fn bad_keys() {
        assert!(SessionKey::from_hex("").is_err());
        assert!(SessionKey::from_hex(&HEX[1..]).is_err());
        assert!(SessionKey::from_hex(&HEX.replace('0', "g")).is_err());
        assert_eq!(to_hex(&[0, 1, 0xab, 0xff]), "0001abff");
        assert_eq!(format!("{:?}", SessionKey::from_hex(HEX).unwrap()), "SessionKey(..)");
    }
}
