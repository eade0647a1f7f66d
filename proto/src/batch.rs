//! Batches: many sessions' states in one sample, and their actions back in
//! another, for a process that hosts many plants (a fleet gateway).
//!
//! Zenoh's fixed cost per sample (routing, the subscriber's callback, a
//! wake-up of the receiving thread, a write of the sending one) is several
//! times a SAC step's. A gateway that sends the states of all its plants due
//! at one instant in one sample pays it once for all of them; the server
//! answers with the actions of one batch, or of several, in one sample too.
//!
//! Nothing about a session changes: every entry carries exactly the bytes
//! and the tag the session's own sample would have carried on its own key
//! (`docs/protocol.md`, authentication), so an entry is verified, judged,
//! rate-limited and answered as that sample would be, and one bad entry
//! touches only its own session.
//!
//! # Layout
//!
//! A batch is the bincode (the protocol's configuration) of a list of
//! [`BatchEntry`]: `u64` count, then per entry `u64` length + the session id's
//! UTF-8, the 16 tag bytes, `u64` length + the payload bytes. At most
//! [`MAX_MESSAGE_BYTES`] in all. [`BatchWriter`] builds one without an
//! intermediate list; [`BatchReader`] checks one whole before handing out
//! borrowed entries.

use serde::{Deserialize, Serialize};

use crate::auth::TAG_LEN;
use crate::codec::{DecodeError, MAX_MESSAGE_BYTES};
use crate::keys;

/// One entry of a batch, as a plain struct (the layout's definition; the
/// hot path uses [`BatchWriter`] and [`BatchReader`]).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BatchEntry {
    /// The session the payload belongs to.
    pub session: String,
    /// The payload's tag under the session key, for the session's own key
    /// (`state` for a state, `action` for an action).
    pub tag: [u8; TAG_LEN],
    /// The encoded message: a bincode `StateMsg` (client to server) or
    /// `ActionMsg` (server to client).
    pub payload: Vec<u8>,
}

/// The smallest encoded entry: a 1-byte session id and an empty payload.
const MIN_ENTRY: usize = 8 + 1 + TAG_LEN + 8;

/// Builds a batch in a reused buffer.
#[derive(Clone, Debug)]
pub struct BatchWriter {
    buf: Vec<u8>,
    count: u64,
}

impl Default for BatchWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl BatchWriter {
    /// An empty batch.
    pub fn new() -> Self {
        BatchWriter {
            buf: 0u64.to_le_bytes().to_vec(),
            count: 0,
        }
    }

    /// Empties the batch, keeping its allocation.
    pub fn clear(&mut self) {
        self.buf.clear();
        self.buf.extend_from_slice(&0u64.to_le_bytes());
        self.count = 0;
    }

    /// Entries so far.
    pub fn len(&self) -> usize {
        self.count as usize
    }

    /// Whether there is no entry.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Encoded bytes so far.
    pub fn bytes_len(&self) -> usize {
        self.buf.len()
    }

    /// What one more entry would add, in bytes.
    pub fn entry_len(session: &str, payload: &[u8]) -> usize {
        8 + session.len() + TAG_LEN + 8 + payload.len()
    }

    /// Appends one entry.
    pub fn push(&mut self, session: &str, tag: &[u8; TAG_LEN], payload: &[u8]) {
        self.buf.extend_from_slice(&(session.len() as u64).to_le_bytes());
        self.buf.extend_from_slice(session.as_bytes());
        self.buf.extend_from_slice(tag);
        self.buf.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        self.buf.extend_from_slice(payload);
        self.count += 1;
        self.buf[..8].copy_from_slice(&self.count.to_le_bytes());
    }

    /// The encoded batch.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf
    }
}

/// A batch whose whole layout has been checked: every entry is in bounds,
/// every session id valid, nothing trails, at most [`MAX_MESSAGE_BYTES`].
#[derive(Clone, Copy, Debug)]
pub struct BatchReader<'a> {
    bytes: &'a [u8],
    count: usize,
}

/// One entry of a checked batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EntryRef<'a> {
    /// The session id (a valid id).
    pub session: &'a str,
    /// The tag.
    pub tag: &'a [u8; TAG_LEN],
    /// The payload bytes.
    pub payload: &'a [u8],
}

fn malformed(why: impl Into<String>) -> DecodeError {
    DecodeError::Malformed(format!("batch: {}", why.into()))
}

/// Reads a little-endian u64 length at `at`, as a `usize` no larger than
/// what is left after it.
fn len_at(bytes: &[u8], at: usize) -> Result<usize, DecodeError> {
    let raw = bytes
        .get(at..at + 8)
        .ok_or_else(|| malformed(format!("truncated at byte {at}")))?;
    let n = u64::from_le_bytes(raw.try_into().expect("8 bytes"));
    let left = (bytes.len() - at - 8) as u64;
    if n > left {
        return Err(malformed(format!(
            "a length of {n} at byte {at} runs past the end ({left} bytes left)"
        )));
    }
    Ok(n as usize)
}

/// The entry at `at` and where the next one starts; `at` must be in a
/// checked batch, or this checks it.
fn entry_at(bytes: &[u8], at: usize) -> Result<(EntryRef<'_>, usize), DecodeError> {
    let n = len_at(bytes, at)?;
    let s = at + 8;
    let session =
        std::str::from_utf8(&bytes[s..s + n]).map_err(|_| malformed(format!("session id at byte {s} is not UTF-8")))?;
    keys::validate_id(session).map_err(|e| malformed(format!("session id {session:?}: {e}")))?;
    let t = s + n;
    let tag: &[u8; TAG_LEN] = bytes
        .get(t..t + TAG_LEN)
        .ok_or_else(|| malformed(format!("truncated tag at byte {t}")))?
        .try_into()
        .expect("TAG_LEN bytes");
    let p = t + TAG_LEN;
    let m = len_at(bytes, p)?;
    let payload = &bytes[p + 8..p + 8 + m];
    Ok((EntryRef { session, tag, payload }, p + 8 + m))
}

impl<'a> BatchReader<'a> {
    /// Checks a whole batch.
    pub fn new(bytes: &'a [u8]) -> Result<Self, DecodeError> {
        if bytes.len() > MAX_MESSAGE_BYTES {
            return Err(DecodeError::TooLarge {
                len: bytes.len(),
                max: MAX_MESSAGE_BYTES,
            });
        }
        let head = bytes.get(..8).ok_or_else(|| malformed("shorter than its count"))?;
        let count = u64::from_le_bytes(head.try_into().expect("8 bytes"));
        // A count that cannot fit is refused before anything is walked.
        if count > ((bytes.len() - 8) / MIN_ENTRY) as u64 {
            return Err(malformed(format!(
                "{count} entries cannot fit in {} bytes",
                bytes.len()
            )));
        }
        let mut at = 8;
        for _ in 0..count {
            at = entry_at(bytes, at)?.1;
        }
        if at != bytes.len() {
            return Err(DecodeError::TrailingBytes {
                extra: bytes.len() - at,
            });
        }
        Ok(BatchReader {
            bytes,
            count: count as usize,
        })
    }

    /// Entries.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether there is no entry.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The entries, in order.
    pub fn entries(&self) -> impl Iterator<Item = EntryRef<'a>> + 'a {
        let bytes = self.bytes;
        let mut at = 8;
        (0..self.count).map_while(move |_| {
            // Checked in `new`: this cannot fail.
            let (e, next) = entry_at(bytes, at).ok()?;
            at = next;
            Some(e)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Format, decode, encode};

    fn sample() -> Vec<BatchEntry> {
        vec![
            BatchEntry {
                session: "a".into(),
                tag: [7; TAG_LEN],
                payload: vec![1, 2, 3],
            },
            BatchEntry {
                session: "plant-1_0123456789abcdef0123456789abcdef".into(),
                tag: [0xab; TAG_LEN],
                payload: vec![],
            },
        ]
    }

    #[test]
    fn the_writer_writes_the_bincode_of_a_list_of_entries() {
        let list = sample();
        let mut w = BatchWriter::new();
        assert_eq!(w.as_bytes(), encode(&Vec::<BatchEntry>::new(), Format::Bincode));
        for e in &list {
            w.push(&e.session, &e.tag, &e.payload);
        }
        assert_eq!(w.as_bytes(), encode(&list, Format::Bincode));
        assert_eq!(w.len(), 2);
        let back: Vec<BatchEntry> = decode(w.as_bytes(), Format::Bincode).unwrap();
        assert_eq!(back, list);
        let r = BatchReader::new(w.as_bytes()).unwrap();
        let got: Vec<_> = r.entries().collect();
        assert_eq!(got.len(), 2);
        for (g, e) in got.iter().zip(&list) {
            assert_eq!(
                (g.session, g.tag, g.payload),
                (e.session.as_str(), &e.tag, e.payload.as_slice())
            );
        }
        assert_eq!(
            BatchWriter::entry_len("a", &[1, 2, 3]),
            w.bytes_len() - 8 - BatchWriter::entry_len(&list[1].session, &[])
        );
        w.clear();
        assert!(w.is_empty() && BatchReader::new(w.as_bytes()).unwrap().is_empty());
    }

    #[test]
    fn every_malformed_batch_is_refused_whole() {
        let mut w = BatchWriter::new();
        for e in sample() {
            w.push(&e.session, &e.tag, &e.payload);
        }
        let good = w.as_bytes().to_vec();
        // Every truncation, and one byte too many.
        for cut in 0..good.len() {
            assert!(BatchReader::new(&good[..cut]).is_err(), "cut at {cut}");
        }
        let mut long = good.clone();
        long.push(0);
        assert!(matches!(
            BatchReader::new(&long),
            Err(DecodeError::TrailingBytes { extra: 1 })
        ));
        // Counts and lengths that would overflow or allocate.
        for count in [u64::MAX, u64::MAX / 2, 3, 1 << 40] {
            let mut b = good.clone();
            b[..8].copy_from_slice(&count.to_le_bytes());
            assert!(BatchReader::new(&b).is_err(), "count {count}");
        }
        for len in [u64::MAX, u64::MAX - 7, 1 << 62, 1000] {
            let mut b = good.clone();
            b[8..16].copy_from_slice(&len.to_le_bytes());
            assert!(BatchReader::new(&b).is_err(), "session length {len}");
            let mut b = good.clone();
            b[8 + 8 + 1 + TAG_LEN..8 + 8 + 1 + TAG_LEN + 8].copy_from_slice(&len.to_le_bytes());
            assert!(BatchReader::new(&b).is_err(), "payload length {len}");
        }
        // Ids that are not ids.
        for bad in ["", "a/b", "*", "é", &"x".repeat(65)] {
            let mut w = BatchWriter::new();
            w.push(bad, &[0; TAG_LEN], b"p");
            assert!(BatchReader::new(w.as_bytes()).is_err(), "id {bad:?}");
        }
        let mut b = good;
        b[16] = 0xff; // the id "a" becomes invalid UTF-8
        assert!(BatchReader::new(&b).is_err());
        let huge = vec![0u8; MAX_MESSAGE_BYTES + 1];
        assert!(matches!(BatchReader::new(&huge), Err(DecodeError::TooLarge { .. })));
    }

    proptest::proptest! {
        /// A batch with one byte changed is refused whole, or reads back to
        /// entries that write exactly those bytes again: nothing is half read.
        #[test]
        fn a_read_batch_is_exactly_its_entries(
            entries in proptest::collection::vec(
                ("[A-Za-z0-9_-]{1,12}", proptest::collection::vec(proptest::prelude::any::<u8>(), 0..40)),
                0..6,
            ),
            at in proptest::prelude::any::<usize>(),
            byte in proptest::prelude::any::<u8>(),
        ) {
            let mut w = BatchWriter::new();
            for (session, payload) in &entries {
                w.push(session, &[9; TAG_LEN], payload);
            }
            let mut bytes = w.as_bytes().to_vec();
            let i = at % bytes.len();
            bytes[i] = byte;
            if let Ok(r) = BatchReader::new(&bytes) {
                let mut again = BatchWriter::new();
                for e in r.entries() {
                    again.push(e.session, e.tag, e.payload);
                }
                proptest::prop_assert_eq!(again.len(), r.len());
                proptest::prop_assert_eq!(again.as_bytes(), &bytes[..]);
            }
        }
    }
}
