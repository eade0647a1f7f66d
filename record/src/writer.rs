//! The recorder: one thread that owns every open recording file, fed through
//! one bounded queue. Whoever records (a compute thread, a Zenoh callback)
//! only tries to enqueue: a full queue drops the record and counts it, so a
//! slow disk never delays a step. Files are bounded: a part is closed and the
//! next one started at `max_file_bytes`, a session stops recording at
//! `max_session_bytes`, and the recorder at `max_total_bytes`, each with the
//! reason in the session's [`RecordingStatus`].

use std::collections::HashMap;
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use sac_proto::RecordingStatus;

use crate::schema::{self, ActionRecord, EndRecord, ErrorRecord, SessionRecord, StateRecord, TOPICS, UpdateRecord};

/// Where and how much the recorder writes.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordConfig {
    /// Directory of the files (created when the first one opens).
    pub dir: PathBuf,
    /// A part is closed and the next begun past this size, bytes.
    pub max_file_bytes: u64,
    /// A session stops recording past this size (all its parts), bytes.
    pub max_session_bytes: u64,
    /// The recorder stops opening and writing past this size (all sessions
    /// since it started), bytes.
    pub max_total_bytes: u64,
    /// Records waiting for the disk before new ones are dropped.
    pub queue: usize,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            dir: PathBuf::from("recordings"),
            max_file_bytes: 256 << 20,
            max_session_bytes: 1 << 30,
            max_total_bytes: 8 << 30,
            queue: 65_536,
        }
    }
}

/// A record of one session, as queued.
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    /// An accepted state.
    State(StateRecord),
    /// A published action.
    Action(ActionRecord),
    /// A reported error or a failed step.
    Error(ErrorRecord),
    /// A parameter update, as it took effect.
    Update(UpdateRecord),
    /// The end of the session.
    End(EndRecord),
}

impl Record {
    fn topic_index(&self) -> usize {
        match self {
            Record::State(_) => 1,
            Record::Action(_) => 2,
            Record::Error(_) => 3,
            Record::Update(_) => 4,
            Record::End(_) => 5,
        }
    }

    fn time_ns(&self) -> u64 {
        match self {
            Record::State(r) => r.received_ns,
            Record::Action(r) => r.published_ns,
            Record::Error(r) => r.time_ns,
            Record::Update(r) => r.time_ns,
            Record::End(r) => r.time_ns,
        }
    }

    fn to_json(&self, buf: &mut Vec<u8>) -> serde_json::Result<()> {
        buf.clear();
        match self {
            Record::State(r) => serde_json::to_writer(&mut *buf, r),
            Record::Action(r) => serde_json::to_writer(&mut *buf, r),
            Record::Error(r) => serde_json::to_writer(&mut *buf, r),
            Record::Update(r) => serde_json::to_writer(&mut *buf, r),
            Record::End(r) => serde_json::to_writer(&mut *buf, r),
        }
    }
}

enum Cmd {
    Open {
        id: Arc<str>,
        header: Box<SessionRecord>,
        stats: Arc<Stats>,
    },
    Record {
        id: Arc<str>,
        record: Record,
    },
    Close {
        id: Arc<str>,
    },
    Sync(Sender<()>),
    Stop,
}

/// An error with its causes ("I/O error …: No space left on device").
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// What a session's status reports about its recording.
#[derive(Debug, Default)]
struct Stats {
    path: Mutex<String>,
    bytes: AtomicU64,
    records: AtomicU64,
    dropped: AtomicU64,
    parts: AtomicU32,
    error: Mutex<Option<String>>,
    /// Recording ended (an error, a cap): later records are counted as dropped.
    stopped: AtomicBool,
    /// The session ended: the writer closes the file even if the close
    /// command itself was dropped.
    closed: AtomicBool,
}

impl Stats {
    fn stop(&self, why: String) {
        tracing::warn!("{why}");
        let mut e = lock(&self.error);
        if e.is_none() {
            *e = Some(why);
        }
        self.stopped.store(true, Ordering::Release);
    }
}

/// The recorder thread's handle; dropping it closes every file.
#[derive(Debug)]
pub struct Recorder {
    tx: Sender<Cmd>,
    thread: Mutex<Option<JoinHandle<()>>>,
    dir: PathBuf,
}

impl std::fmt::Debug for Cmd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Cmd")
    }
}

impl Recorder {
    /// Starts the recorder thread. Nothing touches the disk until a session
    /// opens.
    pub fn start(cfg: RecordConfig) -> io::Result<Recorder> {
        let (tx, rx) = crossbeam_channel::bounded(cfg.queue.max(16));
        let dir = cfg.dir.clone();
        let thread = std::thread::Builder::new()
            .name("sac-recorder".into())
            .spawn(move || Writer::new(cfg).run(&rx))?;
        Ok(Recorder {
            tx,
            thread: Mutex::new(Some(thread)),
            dir,
        })
    }

    /// The directory files go to.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Starts recording a session: its file is opened on the recorder thread
    /// (an error shows in [`SessionRecorder::status`]).
    pub fn open(&self, header: SessionRecord) -> SessionRecorder {
        let id: Arc<str> = Arc::from(header.session.as_str());
        let stats = Arc::new(Stats::default());
        *lock(&stats.path) = file_path(&self.dir, &id, 0).display().to_string();
        let cmd = Cmd::Open {
            id: id.clone(),
            header: Box::new(header),
            stats: stats.clone(),
        };
        if self.tx.try_send(cmd).is_err() {
            stats.stop(format!(
                "recording of session {id} not started: the recorder's queue is full"
            ));
        }
        SessionRecorder {
            id,
            tx: self.tx.clone(),
            stats,
        }
    }

    /// Waits until everything queued so far is written (and the files
    /// flushed), at most `timeout`; whether it was.
    pub fn sync(&self, timeout: Duration) -> bool {
        let (tx, rx) = crossbeam_channel::bounded(1);
        self.tx.send_timeout(Cmd::Sync(tx), timeout).is_ok() && rx.recv_timeout(timeout).is_ok()
    }

    /// Closes every file and ends the thread.
    pub fn stop(&self) {
        let _ = self.tx.send(Cmd::Stop);
        if let Some(t) = lock(&self.thread).take() {
            let _ = t.join();
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One session's end of the recorder: cheap to clone, never blocks.
#[derive(Clone, Debug)]
pub struct SessionRecorder {
    id: Arc<str>,
    tx: Sender<Cmd>,
    stats: Arc<Stats>,
}

impl SessionRecorder {
    /// Queues a record, or counts it as dropped when the queue is full or
    /// recording has stopped.
    pub fn record(&self, record: Record) {
        if self.stats.stopped.load(Ordering::Acquire) {
            self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let cmd = Cmd::Record {
            id: self.id.clone(),
            record,
        };
        match self.tx.try_send(cmd) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Writes the end record and closes the file (soon, on the recorder
    /// thread, even when the queue is full).
    pub fn close(&self, mut end: EndRecord) {
        end.dropped = self.stats.dropped.load(Ordering::Relaxed);
        self.record(Record::End(end));
        self.stats.closed.store(true, Ordering::Release);
        let _ = self.tx.try_send(Cmd::Close { id: self.id.clone() });
    }

    /// How the recording goes.
    pub fn status(&self) -> RecordingStatus {
        let s = &self.stats;
        RecordingStatus {
            path: lock(&s.path).clone(),
            bytes: s.bytes.load(Ordering::Relaxed),
            records: s.records.load(Ordering::Relaxed),
            dropped: s.dropped.load(Ordering::Relaxed),
            parts: s.parts.load(Ordering::Relaxed),
            error: lock(&s.error).clone(),
        }
    }
}

/// `{dir}/{id}.mcap`, then `{id}.1.mcap`, `{id}.2.mcap` … (ids are key
/// chunks; anything but `[A-Za-z0-9_-]` becomes `_`).
pub fn file_path(dir: &Path, id: &str, part: u32) -> PathBuf {
    let safe: String = id
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if part == 0 {
        dir.join(format!("{safe}.mcap"))
    } else {
        dir.join(format!("{safe}.{part}.mcap"))
    }
}

/// A file that counts how far it has been written (the MCAP writer seeks back
/// only within what it wrote).
struct Counted {
    inner: BufWriter<File>,
    pos: u64,
    /// The file's size so far, read by the writer thread between records.
    size: Arc<AtomicU64>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        self.size.fetch_max(self.pos, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}

/// Chunks are small so that a crash loses little and a part's size is known
/// to within one chunk.
const CHUNK_BYTES: u64 = 64 << 10;
/// Files with new records are flushed this often.
const FLUSH_EVERY: Duration = Duration::from_secs(1);

struct Open {
    header: SessionRecord,
    stats: Arc<Stats>,
    file: Option<mcap::Writer<Counted>>,
    /// The size of the current part.
    size: Arc<AtomicU64>,
    channels: [u16; TOPICS.len()],
    sequence: u32,
    /// The size of the finished parts.
    done_bytes: u64,
    dirty: bool,
}

struct Writer {
    cfg: RecordConfig,
    sessions: HashMap<Arc<str>, Open>,
    total: u64,
    buf: Vec<u8>,
}

type NewFile = (mcap::Writer<Counted>, Arc<AtomicU64>, [u16; TOPICS.len()]);

/// Creates a part's file (never over an existing one) and starts it.
fn create_file(dir: &Path, header: &SessionRecord) -> Result<NewFile, String> {
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("cannot create the recording directory {}: {e}", dir.display()))?;
    let path = file_path(dir, &header.session, header.part);
    let file = File::options()
        .write(true)
        .create_new(true)
        .open(&path)
        .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    start_file(file, &path, header)
}

/// Writes a part's header, schemas, channels and session record.
fn start_file(file: File, path: &Path, header: &SessionRecord) -> Result<NewFile, String> {
    let size = Arc::new(AtomicU64::new(0));
    let counted = Counted {
        inner: BufWriter::with_capacity(CHUNK_BYTES as usize, file),
        pos: 0,
        size: size.clone(),
    };
    let werr = |e: mcap::McapError| format!("cannot write {}: {}", path.display(), chain(&e));
    let mut w = mcap::WriteOptions::new()
        .profile(schema::PROFILE)
        .library(concat!("sac-record ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Lz4))
        .chunk_size(Some(CHUNK_BYTES))
        .create(counted)
        .map_err(werr)?;
    let mut channels = [0u16; TOPICS.len()];
    let meta = std::collections::BTreeMap::new();
    for (i, t) in TOPICS.iter().enumerate() {
        let schema = w
            .add_schema(t.schema_name, "jsonschema", t.schema.as_bytes())
            .map_err(werr)?;
        channels[i] = w.add_channel(schema, t.name, "json", &meta).map_err(werr)?;
    }
    let json = serde_json::to_vec(header).map_err(|e| format!("cannot encode the session record: {e}"))?;
    let now = schema::unix_ns();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channels[0],
            sequence: 0,
            log_time: now,
            publish_time: now,
        },
        &json,
    )
    .map_err(werr)?;
    Ok((w, size, channels))
}

impl Writer {
    fn new(cfg: RecordConfig) -> Self {
        Writer {
            cfg,
            sessions: HashMap::new(),
            total: 0,
            buf: Vec::with_capacity(1024),
        }
    }

    fn run(mut self, rx: &Receiver<Cmd>) {
        let mut last_flush = Instant::now();
        loop {
            match rx.recv_timeout(FLUSH_EVERY) {
                Ok(Cmd::Open { id, header, stats }) => self.open(id, *header, stats),
                Ok(Cmd::Record { id, record }) => self.write(&id, &record),
                Ok(Cmd::Close { id }) => self.close(&id),
                Ok(Cmd::Sync(done)) => {
                    self.flush_all();
                    let _ = done.send(());
                }
                Ok(Cmd::Stop) | Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => {}
            }
            if last_flush.elapsed() >= FLUSH_EVERY {
                self.flush_all();
                let ended: Vec<Arc<str>> = self
                    .sessions
                    .iter()
                    .filter(|(_, o)| o.stats.closed.load(Ordering::Acquire))
                    .map(|(id, _)| id.clone())
                    .collect();
                for id in ended {
                    self.close(&id);
                }
                last_flush = Instant::now();
            }
        }
        let ids: Vec<Arc<str>> = self.sessions.keys().cloned().collect();
        for id in ids {
            self.close(&id);
        }
    }

    fn open(&mut self, id: Arc<str>, header: SessionRecord, stats: Arc<Stats>) {
        if self.total >= self.cfg.max_total_bytes {
            stats.stop(format!(
                "recording of session {id} not started: this recorder has written its maximum of {} MiB \
                 (record.max_total_mib)",
                self.cfg.max_total_bytes >> 20
            ));
            return;
        }
        let file = create_file(&self.cfg.dir, &header);
        self.open_file(id, header, stats, file);
    }

    fn open_file(&mut self, id: Arc<str>, header: SessionRecord, stats: Arc<Stats>, file: Result<NewFile, String>) {
        match file {
            Ok((w, size, channels)) => {
                stats.parts.store(1, Ordering::Relaxed);
                stats.records.store(1, Ordering::Relaxed);
                tracing::info!(session = %id, path = %lock(&stats.path), "recording");
                self.sessions.insert(
                    id,
                    Open {
                        header,
                        stats,
                        file: Some(w),
                        size,
                        channels,
                        sequence: 1,
                        done_bytes: 0,
                        dirty: true,
                    },
                );
            }
            Err(e) => {
                stats.stop(format!("recording of session {id} stopped: {e}"));
                // Kept without a file: what still arrives is counted as dropped.
                self.sessions.insert(
                    id,
                    Open {
                        header,
                        stats,
                        file: None,
                        size: Arc::default(),
                        channels: [0; TOPICS.len()],
                        sequence: 0,
                        done_bytes: 0,
                        dirty: false,
                    },
                );
            }
        }
    }

    fn write(&mut self, id: &str, record: &Record) {
        let Some(o) = self.sessions.get_mut(id) else {
            return; // its open failed: the status says why
        };
        let Some(w) = o.file.as_mut() else {
            o.stats.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        if let Err(e) = record.to_json(&mut self.buf) {
            o.stats.dropped.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(session = %id, "cannot encode a record: {e}");
            return;
        }
        let t = record.time_ns();
        // The chunk being built is not counted until it is written: parts
        // end within one chunk of their limit.
        let before = o.size.load(Ordering::Relaxed);
        let put = w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: o.channels[record.topic_index()],
                sequence: o.sequence,
                log_time: t,
                publish_time: t,
            },
            &self.buf,
        );
        if let Err(e) = put {
            o.file = None;
            o.stats.dropped.fetch_add(1, Ordering::Relaxed);
            o.stats.stop(format!(
                "recording of session {id} stopped: cannot write {}: {}",
                lock(&o.stats.path),
                chain(&e)
            ));
            return;
        }
        let after = o.size.load(Ordering::Relaxed);
        self.total += after - before;
        o.sequence = o.sequence.wrapping_add(1);
        o.dirty = true;
        o.stats.records.fetch_add(1, Ordering::Relaxed);
        o.stats.bytes.store(o.done_bytes + after, Ordering::Relaxed);
        if let Record::Update(u) = record {
            o.header.params = u.params.clone();
            o.header.t_calc = u.t_calc;
            o.header.adapt = u.adapt;
        }
        if o.done_bytes + after >= self.cfg.max_session_bytes {
            Self::finish(id, o);
            o.stats.stop(format!(
                "recording of session {id} stopped at its maximum of {} MiB (record.max_session_mib); \
                 the session steps on",
                self.cfg.max_session_bytes >> 20
            ));
        } else if self.total >= self.cfg.max_total_bytes {
            Self::finish(id, o);
            o.stats.stop(format!(
                "recording of session {id} stopped: this recorder has written its maximum of {} MiB \
                 (record.max_total_mib); the session steps on",
                self.cfg.max_total_bytes >> 20
            ));
        } else if after >= self.cfg.max_file_bytes && !matches!(record, Record::End(_)) {
            Self::finish(id, o);
            o.header.part += 1;
            *lock(&o.stats.path) = file_path(&self.cfg.dir, id, o.header.part).display().to_string();
            match create_file(&self.cfg.dir, &o.header) {
                Ok((w, size, channels)) => {
                    o.file = Some(w);
                    o.size = size;
                    o.channels = channels;
                    o.stats.parts.fetch_add(1, Ordering::Relaxed);
                    o.stats.records.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => o.stats.stop(format!("recording of session {id} stopped: {e}")),
            }
        }
    }

    /// Ends the current part (writes its summary and footer).
    fn finish(id: &str, o: &mut Open) {
        if let Some(mut w) = o.file.take() {
            match w.finish() {
                Ok(_) => {
                    let mut c = w.into_inner();
                    if let Err(e) = c.flush() {
                        o.stats.stop(format!("recording of session {id}: cannot flush: {e}"));
                    }
                    o.done_bytes += o.size.load(Ordering::Relaxed);
                    o.stats.bytes.store(o.done_bytes, Ordering::Relaxed);
                }
                Err(e) => o.stats.stop(format!(
                    "recording of session {id}: cannot finish the file: {}",
                    chain(&e)
                )),
            }
        }
    }

    fn close(&mut self, id: &str) {
        if let Some(mut o) = self.sessions.remove(id) {
            Self::finish(id, &mut o);
            tracing::info!(session = %id, records = o.stats.records.load(Ordering::Relaxed),
                dropped = o.stats.dropped.load(Ordering::Relaxed), "recording closed");
        }
    }

    fn flush_all(&mut self) {
        for (id, o) in &mut self.sessions {
            if !o.dirty {
                continue;
            }
            o.dirty = false;
            if let Some(w) = o.file.as_mut() {
                // Ends the open chunk, so what is recorded so far is on disk.
                if let Err(e) = w.flush() {
                    o.file = None;
                    o.stats.stop(format!(
                        "recording of session {id} stopped: cannot write: {}",
                        chain(&e)
                    ));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_disk_stops_recording_with_the_error_and_drops_what_follows() {
        // /dev/full takes every write and fails it with ENOSPC at the flush.
        let Ok(file) = File::options().write(true).open("/dev/full") else {
            panic!("this test needs /dev/full (Linux)");
        };
        let mut header: SessionRecord = serde_json::from_str(
            r#"{"format":"sac-recording/1","session":"full","server":"s","model":"m","preset":"p",
            "request":{"version":3,"model":"m"},"params":[],"state_names":["x"],"control_names":["u"],
            "angles":[false],"sample_time":0.01,"t_calc":0.0,"adapt":false,"part":0,"recorder":"test"}"#,
        )
        .unwrap();
        header.session = "full".into();
        let stats = Arc::new(Stats::default());
        let mut w = Writer::new(RecordConfig::default());
        let id: Arc<str> = Arc::from("full");
        let started = start_file(file, Path::new("/dev/full"), &header);
        w.open_file(id.clone(), header, stats.clone(), started);
        let state = |i: u64| {
            Record::State(StateRecord {
                seq: i,
                t: i as f64,
                x: vec![(i as f64).sin()],
                q: 0,
                received_ns: i,
            })
        };
        let mut i = 0;
        while !stats.stopped.load(Ordering::Acquire) && i < 1_000_000 {
            w.write(&id, &state(i));
            i += 1;
            if i % 1000 == 0 {
                w.flush_all();
            }
        }
        for j in 0..10 {
            w.write(&id, &state(i + j));
        }
        let why = lock(&stats.error).clone().expect("the write error is reported");
        assert!(why.contains("No space left on device"), "{why}");
        assert!(stats.stopped.load(Ordering::Acquire));
        assert!(
            stats.dropped.load(Ordering::Relaxed) >= 10,
            "records after the error are counted"
        );
    }
}
