//! Batch channels: a gateway's states of many sessions in one sample, and
//! their actions back in another (`sac_proto::batch`).
//!
//! In: the ingest callback walks a batch and offers every entry to its
//! session exactly as a state on the session's own key would be (same tag,
//! checks, counters and errors), marking the state with the channel it came
//! on. Out: a compute thread appends the action to its own [`Outbox`] instead
//! of publishing it, and sends each channel's entries as one sample when it
//! runs out of work, or once a batch is full or old. A thread never goes idle
//! with an action unsent, and no lock is shared between threads on the way
//! out.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use sac_proto::auth::TAG_LEN;
use sac_proto::batch::BatchWriter;
use sac_proto::{ErrorCode, ErrorReply, keys};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::key_expr::KeyExpr;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

use crate::session::{Lease, lock};
use crate::stats::Bucket;

/// A channel idle this long is forgotten (its slot freed).
pub const CHANNEL_IDLE: Duration = Duration::from_secs(60);

/// An outbox sends a channel's batch once it holds this many actions (a
/// gateway's whole batch of cp-1khz states comes back in one sample)...
const FLUSH_ENTRIES: usize = 256;
/// ...or this many bytes (well inside a message's limit)...
const FLUSH_BYTES: usize = 48 * 1024;
/// ...or its oldest action has waited this long, whichever comes first.
const FLUSH_AGE: Duration = Duration::from_micros(500);

/// Batch-level errors a channel gets per second at most.
const CHANNEL_ERRORS_PER_S: f64 = 2.0;

/// One client's batch channel on this server.
#[derive(Debug)]
pub(crate) struct Channel {
    pub id: String,
    /// The tenant its entries must belong to (`None`: untenanted sessions).
    pub tenant: Option<String>,
    action_key: KeyExpr<'static>,
    /// Declared by the first compute thread that sends on it: a put on an
    /// undeclared key is matched against every declaration (every session's
    /// subscribers), a declared publisher's goes through a cached resource.
    publisher: OnceLock<Publisher<'static>>,
    /// Its own subscriber, once the control loop declared it (dropped when
    /// the channel is forgotten: its callback holds the channel).
    pub subscriber: Mutex<Option<Subscriber<()>>>,
    /// Set by the channel's own subscriber on its first batch: from then on
    /// the wildcard leaves the channel's batches to it.
    own: AtomicBool,
    /// The batch the wildcard handled last while `own` was unset: the own
    /// subscriber's first batch may be that very sample (Zenoh hands one
    /// sample to both, in either order), which must not count twice.
    last_wild: Mutex<Option<ZBytes>>,
    pub error_key: String,
    /// Forgotten after [`CHANNEL_IDLE`] without a batch.
    lease: Lease,
    errors: Mutex<Bucket>,
}

impl Channel {
    /// For the wildcard subscriber: whether the channel's own subscriber has
    /// this batch (else the wildcard handles it, and remembers it).
    pub fn handed_over(&self, sample: &Sample) -> bool {
        if self.own.load(Ordering::Acquire) {
            return true;
        }
        *lock(&self.last_wild) = Some(sample.payload().clone());
        false
    }

    /// For the channel's own subscriber: whether to handle this batch (not
    /// when the wildcard already did, on the hand-over).
    pub fn take_over(&self, sample: &Sample) -> bool {
        if self.own.load(Ordering::Acquire) {
            return true;
        }
        self.own.store(true, Ordering::Release);
        let seen = lock(&self.last_wild).take();
        seen.is_none_or(|b| b.to_bytes() != sample.payload().to_bytes())
    }

    /// A batch came at `now`.
    pub fn touch(&self, now: Instant) {
        self.lease.touch(now);
    }

    /// Whether a batch-level error may be sent now.
    pub fn may_report(&self, now: Instant) -> bool {
        lock(&self.errors).take(now)
    }
}

/// The channels of this server, bounded.
#[derive(Debug)]
pub(crate) struct Channels {
    map: Mutex<HashMap<String, Arc<Channel>>>,
    max: usize,
    epoch: Instant,
}

impl Channels {
    pub fn new(max: usize, epoch: Instant) -> Self {
        Channels {
            map: Mutex::new(HashMap::new()),
            max,
            epoch,
        }
    }

    /// The channel `id` (a valid id), opened on its first batch (then
    /// `true`); refused when `max` channels are open.
    pub fn get(&self, ns: &str, server: &str, id: &str, now: Instant) -> Result<(Arc<Channel>, bool), ErrorReply> {
        let mut map = lock(&self.map);
        if let Some(c) = map.get(id) {
            c.lease.touch(now);
            return Ok((c.clone(), false));
        }
        if map.len() >= self.max {
            return Err(ErrorReply::new(
                ErrorCode::OverBudget,
                format!(
                    "this server answers {} batch channels at once (limits.max_batch_channels); one frees after {} s idle",
                    self.max,
                    CHANNEL_IDLE.as_secs()
                ),
            ));
        }
        let action_key = KeyExpr::try_from(keys::batch_action(ns, server, id))
            .map_err(|e| ErrorReply::new(ErrorCode::Malformed, format!("channel {id}: {e}")))?;
        let c = Arc::new(Channel {
            id: id.to_string(),
            tenant: keys::tenant_of_session(id).map(str::to_string),
            action_key,
            publisher: OnceLock::new(),
            subscriber: Mutex::new(None),
            own: AtomicBool::new(false),
            last_wild: Mutex::new(None),
            error_key: keys::batch_error(ns, server, id),
            lease: Lease::new(self.epoch, now, CHANNEL_IDLE),
            errors: Mutex::new(Bucket::new(CHANNEL_ERRORS_PER_S)),
        });
        map.insert(id.to_string(), c.clone());
        tracing::debug!(channel = %id, open = map.len(), "batch channel opened");
        Ok((c, true))
    }

    /// Forgets the channels idle for [`CHANNEL_IDLE`].
    pub fn sweep(&self, now: Instant) {
        lock(&self.map).retain(|id, c| {
            let keep = !c.lease.expired(now);
            if !keep {
                drop(lock(&c.subscriber).take());
                tracing::debug!(channel = %id, "batch channel idle: forgotten");
            }
            keep
        });
    }

    /// Forgets every channel (shutdown).
    pub fn close(&self) {
        for (_, c) in lock(&self.map).drain() {
            drop(lock(&c.subscriber).take());
        }
    }
}

/// One compute thread's actions not yet sent, per channel.
pub(crate) struct Outbox {
    zenoh: zenoh::Session,
    open: Vec<Open>,
    /// Emptied writers, reused.
    spare: Vec<BatchWriter>,
}

struct Open {
    channel: Arc<Channel>,
    batch: BatchWriter,
    since: Instant,
}

impl Outbox {
    pub fn new(zenoh: zenoh::Session) -> Self {
        Outbox {
            zenoh,
            open: Vec::new(),
            spare: Vec::new(),
        }
    }

    /// Appends an action (bincode, tagged for the session's action key).
    pub fn push(&mut self, channel: &Arc<Channel>, session: &str, tag: &[u8; TAG_LEN], action: &[u8]) {
        let i = match self.open.iter().position(|o| Arc::ptr_eq(&o.channel, channel)) {
            Some(i) => i,
            None => {
                self.open.push(Open {
                    channel: channel.clone(),
                    batch: self.spare.pop().unwrap_or_default(),
                    since: Instant::now(),
                });
                self.open.len() - 1
            }
        };
        self.open[i].batch.push(session, tag, action);
    }

    /// Whether a batch is full or old enough to go now.
    pub fn due(&self, now: Instant) -> bool {
        self.open.iter().any(|o| {
            o.batch.len() >= FLUSH_ENTRIES
                || o.batch.bytes_len() >= FLUSH_BYTES
                || now.saturating_duration_since(o.since) >= FLUSH_AGE
        })
    }

    pub fn is_empty(&self) -> bool {
        self.open.is_empty()
    }

    /// Sends every channel's batch.
    pub fn flush(&mut self) {
        for mut o in self.open.drain(..) {
            let publisher = match o.channel.publisher.get() {
                Some(p) => Ok(p),
                None => self
                    .zenoh
                    .declare_publisher(o.channel.action_key.clone())
                    .encoding(sac_proto::BINCODE_ENCODING)
                    .congestion_control(zenoh::qos::CongestionControl::Drop)
                    .priority(zenoh::qos::Priority::RealTime)
                    .wait()
                    // Two threads may race here: one publisher is kept.
                    .map(|p| o.channel.publisher.get_or_init(|| p)),
            };
            let put = publisher.and_then(|p| p.put(o.batch.as_bytes()).wait());
            if let Err(e) = put {
                tracing::warn!(channel = %o.channel.id, actions = o.batch.len(), "cannot publish a batch: {e}");
            }
            o.batch.clear();
            self.spare.push(o.batch);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channels_are_bounded_bound_to_their_tenant_and_forgotten_when_idle() {
        let t0 = Instant::now();
        let secs = |s: u64| t0 + Duration::from_secs(s);
        let c = Channels::new(2, t0);
        let (g1, fresh) = c.get("sac", "s1", "g1", t0).unwrap();
        assert!(fresh);
        assert_eq!(g1.tenant, None);
        assert!(!c.get("sac", "s1", "g1", t0).unwrap().1, "opened once");
        let (t, _) = c.get("sac", "s1", "acme_g2", t0).unwrap();
        assert_eq!(t.tenant.as_deref(), Some("acme"));
        assert_eq!(t.error_key, "sac/srv/s1/batch/acme_g2/error");
        assert_eq!(c.get("sac", "s1", "g3", t0).unwrap_err().code, ErrorCode::OverBudget);
        // g1 is used at 30 s, acme_g2 never again: past a minute only g1 stays.
        c.get("sac", "s1", "g1", secs(30)).unwrap();
        c.sweep(secs(59));
        assert_eq!(
            c.get("sac", "s1", "g3", secs(59)).unwrap_err().code,
            ErrorCode::OverBudget
        );
        c.sweep(secs(61));
        assert!(c.get("sac", "s1", "g3", secs(61)).unwrap().1, "a slot freed");
        assert!(!c.get("sac", "s1", "g1", secs(61)).unwrap().1, "g1 kept");
    }
}
