//! The hot path in: every state sample arrives here, on a zenoh thread. It is
//! decoded, checked and stored as its session's newest state; nothing blocks,
//! nothing computes. Rejections are counted and reported (throttled) through
//! the control loop, never published from inside the callback.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use sac_proto::codec::{self, Format};
use sac_proto::{ErrorCode, ErrorReply, StateMsg, keys};
use zenoh::bytes::Encoding;
use zenoh::sample::Sample;

use crate::Shared;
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

/// The state subscriber's callback.
/// The wildcard subscriber's callback: states for sessions this server does
/// not host get `unknown_session` — when it is the only server, or the session
/// ended here (in a mesh another server may host it); live sessions have
/// their own subscriber.
pub(crate) fn on_unknown_state(shared: &Arc<Shared>, sample: Sample) {
    let now = Instant::now();
    let Some(id) = keys::session_of_state_key(&shared.ns, sample.key_expr().as_str()) else {
        return;
    };
    if shared.session(id).is_none() && shared.may_deny(id) {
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
}

/// A session's own state subscriber's callback.
///
/// One subscriber per session (rather than one wildcard for all) also makes
/// zenoh route each state through a cached resource: for a key it has no
/// local declaration of, zenoh matches the key against every declaration on
/// every sample, which grows with the number of sessions.
pub(crate) fn on_state(shared: &Arc<Shared>, s: &SessionRef, sample: Sample) {
    let now = Instant::now();
    let max = shared.cfg.limits.max_payload_bytes;
    let len = sample.payload().len();
    if len > max {
        s.count.rejected.fetch_add(1, Ordering::Relaxed);
        let e = ErrorReply::new(
            ErrorCode::PayloadTooLarge,
            format!("state of {len} bytes exceeds {max}"),
        );
        report(shared, s, e, now);
        return;
    }
    let payload = sample.payload().to_bytes();
    if !s.authentic_state(&payload, sample.attachment()) {
        s.count.not_owner.fetch_add(1, Ordering::Relaxed);
        s.count.rejected.fetch_add(1, Ordering::Relaxed);
        let e = ErrorReply::new(
            ErrorCode::NotOwner,
            "a state must attach its tag under the session key (SessionInfo.owner; docs/protocol.md, authentication)",
        );
        report(shared, s, e, now);
        return;
    }
    let msg = format_of(shared, sample.encoding(), &payload).and_then(|f| {
        codec::decode::<StateMsg>(&payload, f).map_err(|e| ErrorReply::new(e.error_code(), e.to_string()))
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
    match s.offer(msg, now) {
        Ok(enqueue) => {
            shared.total_states.fetch_add(1, Ordering::Relaxed);
            if enqueue {
                let _ = shared.queue.send(s.clone());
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
