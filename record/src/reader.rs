//! Reading a recording back: its session record and its records in the order
//! they were written (which is the order the session saw them: one writer
//! thread, one queue).

use std::path::{Path, PathBuf};

use crate::schema::{self, ActionRecord, EndRecord, ErrorRecord, SessionRecord, StateRecord, UpdateRecord};
use crate::writer::Record;

/// Why a recording cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// It is not an MCAP file, or is damaged before its first record.
    #[error("{path} is not a readable MCAP file: {message}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the MCAP reader said.
        message: String,
    },
    /// It is MCAP but not a SAC recording, or of another format version.
    #[error("{path} is not a SAC session recording: {message}")]
    NotARecording {
        /// The file.
        path: PathBuf,
        /// Why not.
        message: String,
    },
}

/// One session's recording: all its parts, in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// The first part's session record.
    pub session: SessionRecord,
    /// Every record after it.
    pub records: Vec<Record>,
    /// Parts read.
    pub parts: usize,
    /// Whether the last part ended cleanly (a footer); `false` when the writer
    /// stopped mid-file (a crash, a full disk): what was read is still valid.
    pub complete: bool,
}

impl Recording {
    /// Reads the parts of one session's recording, in the given order (the
    /// first part first).
    pub fn read(paths: &[PathBuf]) -> Result<Recording, ReadError> {
        let mut out: Option<Recording> = None;
        for path in paths {
            let (session, records, complete) = read_part(path)?;
            match &mut out {
                None => {
                    out = Some(Recording {
                        session,
                        records,
                        parts: 1,
                        complete,
                    })
                }
                Some(r) => {
                    if session.session != r.session.session {
                        return Err(ReadError::NotARecording {
                            path: path.clone(),
                            message: format!(
                                "it records session {}, the first file session {}",
                                session.session, r.session.session
                            ),
                        });
                    }
                    r.records.extend(records);
                    r.parts += 1;
                    r.complete = complete;
                }
            }
        }
        out.ok_or_else(|| ReadError::NotARecording {
            path: PathBuf::new(),
            message: "no file given".into(),
        })
    }

    /// Reads one file and, when it is a session's first part, the parts after
    /// it beside it (`{id}.1.mcap`, `{id}.2.mcap` …).
    pub fn read_with_parts(path: &Path) -> Result<Recording, ReadError> {
        let mut paths = vec![path.to_path_buf()];
        if let Some(stem) = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(".mcap"))
            && !stem.contains('.')
        {
            let dir = path.parent().unwrap_or(Path::new("."));
            for part in 1.. {
                let p = dir.join(format!("{stem}.{part}.mcap"));
                if !p.exists() {
                    break;
                }
                paths.push(p);
            }
        }
        Recording::read(&paths)
    }

    /// The states, in order.
    pub fn states(&self) -> impl Iterator<Item = &StateRecord> {
        self.records.iter().filter_map(|r| match r {
            Record::State(s) => Some(s),
            _ => None,
        })
    }

    /// The actions, in order.
    pub fn actions(&self) -> impl Iterator<Item = &ActionRecord> {
        self.records.iter().filter_map(|r| match r {
            Record::Action(a) => Some(a),
            _ => None,
        })
    }

    /// The errors, in order.
    pub fn errors(&self) -> impl Iterator<Item = &ErrorRecord> {
        self.records.iter().filter_map(|r| match r {
            Record::Error(e) => Some(e),
            _ => None,
        })
    }

    /// The end record, if the session's end was recorded.
    pub fn end(&self) -> Option<&EndRecord> {
        self.records.iter().rev().find_map(|r| match r {
            Record::End(e) => Some(e),
            _ => None,
        })
    }
}

fn read_part(path: &Path) -> Result<(SessionRecord, Vec<Record>, bool), ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mcap_err = |e: mcap::McapError| ReadError::Mcap {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let not = |message: String| ReadError::NotARecording {
        path: path.to_path_buf(),
        message,
    };
    // A part the writer never finished has no footer: read what is there.
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into()).map_err(mcap_err)?;
    let mut session: Option<SessionRecord> = None;
    let mut records = Vec::new();
    let mut complete = true;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                if session.is_none() {
                    return Err(mcap_err(e));
                }
                complete = false;
                break;
            }
        };
        let data: &[u8] = &m.data;
        let bad = |e: serde_json::Error| not(format!("a {} record does not decode: {e}", m.channel.topic));
        let topic = m.channel.topic.as_str();
        if topic == schema::SESSION.name {
            let s: SessionRecord = serde_json::from_slice(data).map_err(bad)?;
            if s.format != schema::FORMAT {
                return Err(not(format!(
                    "its format is {:?}, this reader reads {:?}",
                    s.format,
                    schema::FORMAT
                )));
            }
            if session.is_none() {
                session = Some(s);
            }
            continue;
        }
        if session.is_none() {
            return Err(not(format!(
                "its first record is on {topic}, not {}",
                schema::SESSION.name
            )));
        }
        let r = match topic {
            t if t == schema::STATE.name => Record::State(serde_json::from_slice(data).map_err(bad)?),
            t if t == schema::ACTION.name => Record::Action(serde_json::from_slice(data).map_err(bad)?),
            t if t == schema::ERROR.name => Record::Error(serde_json::from_slice(data).map_err(bad)?),
            t if t == schema::UPDATE.name => Record::Update(serde_json::from_slice::<UpdateRecord>(data).map_err(bad)?),
            t if t == schema::END.name => Record::End(serde_json::from_slice(data).map_err(bad)?),
            _ => continue, // a later format's topic: skipped, not refused
        };
        records.push(r);
    }
    if !bytes.ends_with(b"\x89MCAP0\r\n") {
        complete = false;
    }
    let session = session.ok_or_else(|| not(format!("it holds no {} record", schema::SESSION.name)))?;
    Ok((session, records, complete))
}
