//! Queries: the model registry, session creation and listing, status, and
//! live updates and closes. Run by the control loop, one at a time.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use sac_proto::codec::{self, Format};
use sac_proto::{
    ControlReply, ControlRequest, ErrorCode, ErrorReply, PROTOCOL_VERSION, Param, ServerStatus, SessionInfo,
    SessionKeys, SessionList, keys,
};
use serde::Serialize;
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::Query;

use crate::session::{EndReason, Session, Spec, lock};
use crate::{Shared, convert, request};

/// The registry as JSON, built once.
pub(crate) fn models_json() -> Vec<u8> {
    codec::encode(&convert::model_list(), Format::Json)
}

pub(crate) async fn reply_raw(q: &Query, key: &str, payload: &[u8]) {
    if let Err(e) = q
        .reply(key, payload.to_vec())
        .encoding(Encoding::APPLICATION_JSON)
        .await
    {
        tracing::debug!("reply on {key} failed: {e}");
    }
}

async fn reply<T: Serialize>(q: &Query, key: &str, msg: &T) {
    reply_raw(q, key, &codec::encode(msg, Format::Json)).await;
}

async fn reply_err(q: &Query, e: &ErrorReply) {
    tracing::debug!(key = %q.key_expr(), "rejected: {e}");
    if let Err(err) = q
        .reply_err(codec::encode(e, Format::Json))
        .encoding(Encoding::APPLICATION_JSON)
        .await
    {
        tracing::debug!("error reply failed: {err}");
    }
}

/// The query's payload, if it has a non-empty one, after the size limit.
fn payload(shared: &Shared, q: &Query) -> Result<Option<(Vec<u8>, Format)>, ErrorReply> {
    let Some(p) = q.payload() else { return Ok(None) };
    let bytes = p.to_bytes();
    if bytes.is_empty() {
        return Ok(None);
    }
    let max = shared.cfg.limits.max_payload_bytes;
    if bytes.len() > max {
        return Err(ErrorReply::new(
            ErrorCode::PayloadTooLarge,
            format!("request of {} bytes exceeds {max}", bytes.len()),
        ));
    }
    let enc = q.encoding().map(|e| e.to_string()).unwrap_or_default();
    let f = codec::format_for_encoding(&enc, &bytes).map_err(|e| ErrorReply::new(e.error_code(), e.to_string()))?;
    Ok(Some((bytes.into_owned(), f)))
}

fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8], f: Format) -> Result<T, ErrorReply> {
    codec::decode(bytes, f).map_err(|e| ErrorReply::new(e.error_code(), e.to_string()))
}

fn session_id() -> String {
    use rand::RngCore;
    let mut b = [0u8; 16];
    rand::thread_rng().fill_bytes(&mut b);
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// `{ns}/srv/{id}/sessions`: the list (a payload here is a misdirected create).
pub(crate) async fn sessions(shared: &Arc<Shared>, q: Query) {
    let own_key = keys::sessions(&shared.ns, &shared.id);
    match payload(shared, &q) {
        Ok(None) => {
            let now = Instant::now();
            let list = SessionList {
                server: shared.id.clone(),
                sessions: shared.all_sessions().iter().map(|s| s.summary(now)).collect(),
            };
            reply(&q, &own_key, &list).await;
        }
        Ok(Some(_)) => {
            let e = ErrorReply::new(
                ErrorCode::Malformed,
                format!(
                    "{own_key} lists and takes no payload; create on {}",
                    keys::create(&shared.ns, &shared.id)
                ),
            );
            reply_err(&q, &e).await
        }
        Err(e) => reply_err(&q, &e).await,
    }
}

/// `{ns}/srv/{id}/create`: a `CreateRequest` in, a `SessionInfo` out.
pub(crate) async fn create_query(shared: &Arc<Shared>, q: Query) {
    let own_key = keys::create(&shared.ns, &shared.id);
    // A create addressed through a wildcard would create one session on
    // every server that sees it: only the exact key creates.
    if q.key_expr().as_str() != own_key {
        return;
    }
    match payload(shared, &q) {
        Ok(None) => {
            let e = ErrorReply::new(ErrorCode::Malformed, "a create needs a CreateRequest payload");
            reply_err(&q, &e).await
        }
        Ok(Some((bytes, f))) => match create(shared, &bytes, f).await {
            Ok(info) => reply(&q, &own_key, &info).await,
            Err(e) => reply_err(&q, &e).await,
        },
        Err(e) => reply_err(&q, &e).await,
    }
}

async fn create(shared: &Arc<Shared>, bytes: &[u8], f: Format) -> Result<SessionInfo, ErrorReply> {
    let req = request::decode_create(bytes, f)?;
    if shared.draining.load(Ordering::Acquire) {
        return Err(ErrorReply::new(ErrorCode::ShuttingDown, "the server is shutting down"));
    }
    let limits = &shared.cfg.limits;
    if shared.session_count() >= limits.max_sessions {
        return Err(ErrorReply::new(
            ErrorCode::TooManySessions,
            format!(
                "server {} already hosts its maximum of {} sessions",
                shared.id, limits.max_sessions
            ),
        ));
    }
    let request::Prepared {
        entry,
        preset,
        controller,
        opts,
        lease_ms,
    } = request::prepare_create(&req, &shared.cfg)?;
    let id = session_id();
    let format = req.action_format.unwrap_or(Format::Bincode);
    let z = |e: zenoh::Error| ErrorReply::new(ErrorCode::Internal, format!("zenoh: {e}"));
    // Drop, not Block: a stalled client must never stall a compute thread.
    // Not express: under load zenoh batches actions instead of queueing one
    // batch per action (its queues hold only a few batches).
    // Declared key expressions travel as numeric ids and route through a cached
    // resource: without them zenoh matches each sample's key against every
    // declaration, which grows with the number of sessions.
    let action_key = shared
        .zenoh
        .declare_keyexpr(keys::action(&shared.ns, &id))
        .await
        .map_err(z)?;
    let error_key = shared
        .zenoh
        .declare_keyexpr(keys::error(&shared.ns, &id))
        .await
        .map_err(z)?;
    let action_pub = shared
        .zenoh
        .declare_publisher(action_key)
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .await
        .map_err(z)?;
    let error_pub = shared
        .zenoh
        .declare_publisher(error_key)
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(z)?;
    let preset_name = preset.name.clone();
    let params = convert::params_out(&preset);
    let (nx, nu) = (controller.state_dim(), controller.control_dim());
    let spec = Spec {
        id: id.clone(),
        entry,
        preset_name: preset_name.clone(),
        preset,
        controller,
        owner: req.client.clone(),
        token: session_id(),
        format,
        lease_ms,
        max_rate_hz: limits.max_state_rate_hz,
        adapt: opts.adapt,
        allowance_s: shared.cfg.timing.network_allowance_ms * 1e-3,
    };
    let owner_token = spec.token.clone();
    let session = Arc::new(Session::new(
        spec,
        shared.started,
        shared.zenoh.clone(),
        action_pub,
        error_pub,
    ));
    let (sh, weak) = (shared.clone(), Arc::downgrade(&session));
    let state_key = shared
        .zenoh
        .declare_keyexpr(keys::state(&shared.ns, &id))
        .await
        .map_err(z)?;
    let sub = shared
        .zenoh
        .declare_subscriber(state_key)
        .callback(move |sample| {
            if let Some(s) = weak.upgrade() {
                crate::ingest::on_state(&sh, &s, sample);
            }
        })
        .await
        .map_err(z)?;
    *lock(&session.state_sub) = Some(sub);
    shared
        .sessions
        .write()
        .unwrap_or_else(|e| e.into_inner())
        .insert(id.clone(), session);
    tracing::info!(session = %id, model = entry.info.name, preset = %preset_name, owner = ?req.client, "session created");
    Ok(SessionInfo {
        version: PROTOCOL_VERSION,
        session: id.clone(),
        server: shared.id.clone(),
        model: entry.info.name.to_string(),
        preset: preset_name,
        nx: nx as u32,
        nu: nu as u32,
        state_names: entry.info.states.iter().map(|s| s.name.to_string()).collect(),
        control_names: entry.info.controls.iter().map(|c| c.name.to_string()).collect(),
        params,
        lease_ms,
        action_format: format,
        keys: SessionKeys::new(&shared.ns, &id),
        owner: owner_token,
    })
}

/// `{ns}/srv/{id}/status`.
pub(crate) async fn server_status(shared: &Arc<Shared>, q: Query) {
    let rates = *lock(&shared.rates);
    let status = ServerStatus {
        version: PROTOCOL_VERSION,
        server: shared.id.clone(),
        build: concat!("sacd ", env!("CARGO_PKG_VERSION")).to_string(),
        uptime_s: shared.started.elapsed().as_secs_f64(),
        sessions: shared.session_count() as u32,
        max_sessions: shared.cfg.limits.max_sessions as u32,
        load: rates.load,
        states_per_s: rates.states_per_s,
        actions_per_s: rates.actions_per_s,
        models: sac_models::models().iter().map(|m| m.info.name.to_string()).collect(),
    };
    reply(&q, &keys::server_status(&shared.ns, &shared.id), &status).await;
}

/// `{ns}/ses/*/status`: one reply per session whose key the query matches.
pub(crate) async fn session_status(shared: &Arc<Shared>, q: Query) {
    let now = Instant::now();
    for s in shared.all_sessions() {
        let key = keys::session_status(&shared.ns, &s.id);
        let Ok(ke) = KeyExpr::try_from(key.as_str()) else {
            continue;
        };
        if q.key_expr().intersects(&ke) {
            reply(&q, &key, &s.status(&shared.id, now)).await;
        }
    }
}

/// `{ns}/ses/{id}/control`: update or close. Payload-less queries (a CLI's
/// `get sac/**`) get no reply.
pub(crate) async fn control(shared: &Arc<Shared>, q: Query) {
    let (bytes, f) = match payload(shared, &q) {
        Ok(Some(p)) => p,
        Ok(None) => return,
        Err(e) => return reply_err(&q, &e).await,
    };
    let key = q.key_expr().as_str().to_string();
    let prefix = format!("{}/ses/", shared.ns);
    let Some(id) = key.strip_prefix(&prefix).and_then(|r| r.strip_suffix("/control")) else {
        return;
    };
    if keys::validate_id(id).is_err() {
        return; // a wildcard: requests go to one session
    }
    let Some(s) = shared.session(id) else {
        if !shared.may_deny(id) {
            return; // another server of the mesh may host it
        }
        let e = ErrorReply::new(
            ErrorCode::UnknownSession,
            format!("no session {id} on server {}", shared.id),
        );
        return reply_err(&q, &e).await;
    };
    if !s.is_owner(q.attachment()) {
        s.count.not_owner.fetch_add(1, Ordering::Relaxed);
        let e = ErrorReply::new(
            ErrorCode::NotOwner,
            "a control request must attach the session's owner capability (SessionInfo.owner)",
        );
        return reply_err(&q, &e).await;
    }
    let req: ControlRequest = match decode(&bytes, f) {
        Ok(r) => r,
        Err(e) => return reply_err(&q, &e).await,
    };
    match req {
        ControlRequest::Close => {
            shared.end(id, EndReason::Closed).await;
            reply(
                &q,
                &key,
                &ControlReply {
                    session: id.to_string(),
                    closed: true,
                    params: vec![],
                },
            )
            .await;
        }
        ControlRequest::Update { overrides } => match update(&s, &overrides) {
            Ok(params) => {
                reply(
                    &q,
                    &key,
                    &ControlReply {
                        session: id.to_string(),
                        closed: false,
                        params,
                    },
                )
                .await
            }
            Err(e) => reply_err(&q, &e).await,
        },
    }
}

/// Applies overrides to a live session, validated like a create, and swaps the
/// controller between two steps (keeping its committed schedule).
fn update(s: &Session, overrides: &[Param]) -> Result<Vec<Param>, ErrorReply> {
    let adapt = lock(&s.core).adapt;
    let (rest, opts) = request::split_overrides(overrides, request::Options { adapt })?;
    let mut preset = lock(&s.core).preset.clone();
    preset
        .apply(&convert::overrides_in(&rest))
        .map_err(|e| convert::preset_error(&e))?;
    let mut controller = s.entry.controller(&preset).map_err(|e| convert::preset_error(&e))?;
    let params = convert::params_out(&preset);
    let mut core = lock(&s.core);
    controller.import_schedule(&core.controller.export_schedule());
    let t_calc = preset.sac.t_calc;
    core.controller = controller;
    core.t_calc_base = t_calc;
    core.t_calc = t_calc;
    core.adapt = opts.adapt;
    core.preset = preset;
    drop(core);
    tracing::info!(session = %s.id, changed = overrides.len(), "session updated");
    Ok(params)
}
