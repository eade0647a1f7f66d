//! The hot path in: every state sample arrives here, on a zenoh thread. It is
//! decoded, checked and stored as its session's newest state, and its session
//! queued for a compute thread; nothing blocks. The one computation here: a
//! single state whose session's steps are known to be short (`compute_inline_us`)
//! is stepped on this thread while the compute threads are idle, which saves
//! the round trip a thread wake-up and delays nobody. Rejections are counted
//! and reported (throttled) through the control loop, never published from
//! inside the callback.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use sac_proto::batch::BatchReader;
use sac_proto::codec::{self, Format};
use sac_proto::{ErrorCode, ErrorReply, StateMsg, keys};
use zenoh::bytes::Encoding;
use zenoh::sample::Sample;

use crate::Shared;
use crate::batch::Channel;
use crate::session::{SessionRef, lock};

/// How often one unknown session id is told so.
const UNKNOWN_INTERVAL: Duration = Duration::from_millis(500);

fn report(shared: &Shared, s: &SessionRef, e: ErrorReply, now: Instant) {
    if s.may_report(&e, now) {
        // A full channel means the control loop is swamped: drop the report,
        // the counter already has it.
        let _ = shared.errors.try_send(Report {
            key: keys::error(&shared.ns, &s.id),
            error: e,
            session: Some(s.clone()),
        });
    }
}

/// An error sample for the control loop to publish (tagged with the
/// session's key when there is a session).
#[derive(Debug)]
pub(crate) struct Report {
    pub key: String,
    pub error: ErrorReply,
    pub session: Option<SessionRef>,
}

fn format_of(shared: &Shared, enc: &Encoding, payload: &[u8]) -> Result<Format, ErrorReply> {
    if *enc == shared.bincode_encoding {
        return Ok(Format::Bincode);
    }
    if *enc == Encoding::APPLICATION_JSON {
        return Ok(Format::Json);
    }
    codec::format_for_encoding(&enc.to_string(), payload).map_err(|e| ErrorReply::new(e.error_code(), e.to_string()))
}

/// The wildcard subscriber's callback: states for sessions this server does
/// not host get `unknown_session` — when it is the only server, or the session
/// ended here (in a mesh another server may host it); live sessions have
/// their own subscriber.
pub(crate) fn on_unknown_state(shared: &Arc<Shared>, sample: Sample) {
    let Some(id) = keys::session_of_state_key(&shared.ns, sample.key_expr().as_str()) else {
        return;
    };
    if shared.session(id).is_none() {
        deny_unknown(shared, id, Instant::now());
    }
}

/// Tells a state's sender that `id` is not hosted here, within the budgets.
fn deny_unknown(shared: &Shared, id: &str, now: Instant) {
    if !shared.may_deny(id) {
        return;
    }
    // One budget over all ids: fresh ids must not each earn a reply.
    if !lock(&shared.unknown_bucket).take(now) {
        return;
    }
    let mut told = lock(&shared.unknown_told);
    if told.len() > 4096 {
        told.clear();
    }
    let fresh = told
        .get(id)
        .is_none_or(|t| now.saturating_duration_since(*t) > UNKNOWN_INTERVAL);
    if fresh {
        told.insert(id.to_string(), now);
        let e = ErrorReply::new(
            ErrorCode::UnknownSession,
            format!("no session {id} on server {}", shared.id),
        );
        let _ = shared.errors.try_send(Report {
            key: keys::error(&shared.ns, id),
            error: e,
            session: None,
        });
    }
}

/// A session's own state subscriber's callback.
///
/// One subscriber per session (rather than one wildcard for all) also makes
/// zenoh route each state through a cached resource: for a key it has no
/// local declaration of, zenoh matches the key against every declaration on
/// every sample, which grows with the number of sessions.
pub(crate) fn on_state(shared: &Arc<Shared>, s: &SessionRef, sample: Sample) {
    let now = Instant::now();
    let payload = sample.payload().to_bytes();
    let tag = sample.attachment().map(|a| a.to_bytes());
    let format = || format_of(shared, sample.encoding(), &payload);
    accept(shared, s, &payload, tag.as_deref(), format, None, now);
}

/// One state for session `s`, from its own key or from a batch (`route`: the
/// channel its action goes back on): checked, decoded and offered, or
/// counted and reported. `tag` is the state's tag, `format` says how to read
/// it (asked only once the tag holds).
fn accept(
    shared: &Shared,
    s: &SessionRef,
    payload: &[u8],
    tag: Option<&[u8]>,
    format: impl FnOnce() -> Result<Format, ErrorReply>,
    route: Option<&Arc<Channel>>,
    now: Instant,
) {
    let max = shared.cfg.limits.max_payload_bytes;
    let len = payload.len();
    if len > max {
        s.count.rejected.fetch_add(1, Ordering::Relaxed);
        let e = ErrorReply::new(
            ErrorCode::PayloadTooLarge,
            format!("state of {len} bytes exceeds {max}"),
        );
        report(shared, s, e, now);
        return;
    }
    if !s.authentic_state(payload, tag) {
        s.count.not_owner.fetch_add(1, Ordering::Relaxed);
        s.count.rejected.fetch_add(1, Ordering::Relaxed);
        let e = ErrorReply::new(
            ErrorCode::NotOwner,
            "a state must attach its tag under the session key (SessionInfo.owner; docs/protocol.md, authentication)",
        );
        report(shared, s, e, now);
        return;
    }
    let msg = format().and_then(|f| {
        codec::decode::<StateMsg>(payload, f).map_err(|e| ErrorReply::new(e.error_code(), e.to_string()))
    });
    let msg = match msg {
        Ok(m) => m,
        Err(e) => {
            s.count.rejected.fetch_add(1, Ordering::Relaxed);
            report(shared, s, e, now);
            return;
        }
    };
    if shared.draining.load(Ordering::Acquire) {
        return;
    }
    match s.offer(msg, now, route.cloned()) {
        Ok(enqueue) => {
            shared.total_states.fetch_add(1, Ordering::Relaxed);
            if enqueue {
                if route.is_none() && may_step_here(shared, s) {
                    step_here(shared, s);
                } else {
                    let _ = shared.queue.send(s.clone());
                }
            }
        }
        Err(e) => {
            if e.code != ErrorCode::OutOfOrder {
                s.count.rejected.fetch_add(1, Ordering::Relaxed);
            }
            report(shared, s, e, now);
        }
    }
}

/// The wildcard batch subscriber's callback: opens a channel on its first
/// batch (and asks the control loop for the channel's own subscriber, see
/// [`on_channel_batch`]), and handles its batches until that subscriber is
/// up.
pub(crate) fn on_batch(shared: &Arc<Shared>, sample: Sample) {
    let now = Instant::now();
    let Some(id) = keys::channel_of_batch_state_key(&shared.ns, &shared.id, sample.key_expr().as_str()) else {
        return;
    };
    let channel = match shared.channels.get(&shared.ns, &shared.id, id, now) {
        Ok((c, fresh)) => {
            if fresh {
                let _ = shared.new_channels.try_send(c.clone());
            }
            c
        }
        Err(e) => {
            // No channel to throttle on: the shared unknown-session budget.
            if lock(&shared.unknown_bucket).take(now) {
                let _ = shared.errors.try_send(Report {
                    key: keys::batch_error(&shared.ns, &shared.id, id),
                    error: e,
                    session: None,
                });
            }
            return;
        }
    };
    if !channel.handed_over(&sample) {
        batch(shared, &channel, &sample, now);
    }
}

/// A channel's own subscriber's callback. One subscriber per channel, as one
/// per session, because Zenoh routes a sample on a key with no subscriber of
/// its own by matching it against every declaration (every session's), on
/// every sample.
pub(crate) fn on_channel_batch(shared: &Arc<Shared>, channel: &Arc<Channel>, sample: Sample) {
    let now = Instant::now();
    channel.touch(now);
    if channel.take_over(&sample) {
        batch(shared, channel, &sample, now);
    }
}

/// Every entry of a batch goes to its session as if it had come on the
/// session's own key, and its action back on the channel. A batch that
/// cannot be read is refused whole (an error sample on the channel's error
/// key); one bad entry is that session's business only.
fn batch(shared: &Shared, channel: &Arc<Channel>, sample: &Sample, now: Instant) {
    let refuse = |e: ErrorReply| {
        tracing::debug!(channel = %channel.id, error = %e, "batch refused");
        if channel.may_report(now) {
            let _ = shared.errors.try_send(Report {
                key: channel.error_key.clone(),
                error: e,
                session: None,
            });
        }
    };
    if *sample.encoding() != shared.bincode_encoding {
        return refuse(ErrorReply::new(
            ErrorCode::UnsupportedEncoding,
            format!(
                "a batch is {} (docs/protocol.md, batches), not {}",
                sac_proto::BINCODE_ENCODING,
                sample.encoding()
            ),
        ));
    }
    let payload = sample.payload().to_bytes();
    let batch = match BatchReader::new(&payload) {
        Ok(b) => b,
        Err(e) => return refuse(ErrorReply::new(e.error_code(), e.to_string())),
    };
    for entry in batch.entries() {
        let Some(s) = shared.session(entry.session) else {
            deny_unknown(shared, entry.session, now);
            continue;
        };
        if keys::tenant_of_session(entry.session) != channel.tenant.as_deref() {
            s.count.not_owner.fetch_add(1, Ordering::Relaxed);
            s.count.rejected.fetch_add(1, Ordering::Relaxed);
            let e = ErrorReply::new(
                ErrorCode::NotOwner,
                format!(
                    "batch channel {} may carry only {} sessions",
                    channel.id,
                    channel
                        .tenant
                        .as_deref()
                        .map_or("untenanted".to_string(), |t| format!("tenant {t}'s"))
                ),
            );
            report(shared, &s, e, now);
            continue;
        }
        accept(
            shared,
            &s,
            entry.payload,
            Some(entry.tag),
            || Ok(Format::Bincode),
            Some(channel),
            now,
        );
    }
}

/// Whether `s`'s next step may run on this (receiving) thread: its steps are
/// known to be short and every compute thread is asleep with nothing queued,
/// so nobody waits behind it and a wake-up on another CPU is saved. Under
/// load the compute threads are running or spinning and everything goes to
/// them; on a daemon with one CPU (no spin) it never happens: there a
/// wake-up is a cheap switch and the step would only delay reading.
fn may_step_here(shared: &Shared, s: &SessionRef) -> bool {
    shared.pool.step_here
        && shared.pool.all_parked()
        && shared.queue.is_empty()
        && s.may_step_inline(shared.cfg.compute_inline_us)
}

/// One turn of `s` on this thread, as a compute thread would take it.
fn step_here(shared: &Shared, s: &SessionRef) {
    thread_local! {
        // Only batched actions use an outbox: a batch entry for the same
        // session may replace this state in its inbox before the turn takes
        // it, and its action then goes out through this one, flushed at once.
        static OUT: std::cell::RefCell<Option<crate::batch::Outbox>> = const { std::cell::RefCell::new(None) };
    }
    let tic = Instant::now();
    let (published, more) = OUT.with(|o| {
        let mut o = o.borrow_mut();
        let out = o.get_or_insert_with(|| crate::batch::Outbox::new(shared.zenoh.clone()));
        let turn = s.process(out);
        out.flush();
        turn
    });
    shared.pool.took(tic, published);
    if more {
        let _ = shared.queue.send(s.clone());
    }
}
