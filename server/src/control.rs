//! Queries: the model registry, session creation and listing, status, and
//! live updates and closes. Run by the control loop, one at a time.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use sac_proto::codec::{self, Format};
use sac_proto::{
    ControlReply, ControlRequest, CreateRequest, ErrorCode, ErrorReply, PROTOCOL_VERSION, Param, ServerStatus,
    SessionInfo, SessionKeys, SessionList, keys,
};
use sac_record::SessionRecord;
use serde::Serialize;
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::Query;

use crate::session::{EndReason, Session, Spec, Update, lock};
use crate::{Shared, convert, request};

// (A reply's congestion control is the query's: zenoh ignores the replier's.)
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
    sac_proto::auth::to_hex(&b)
}

/// A fresh session key and its hex form (the owner's capability).
fn session_key() -> (sac_proto::auth::SessionKey, String) {
    use rand::RngCore;
    let mut b = [0u8; sac_proto::auth::KEY_LEN];
    rand::rngs::OsRng.fill_bytes(&mut b);
    (sac_proto::auth::SessionKey::new(&b), sac_proto::auth::to_hex(&b))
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

/// `{ns}/srv/{id}/create` and `{ns}/srv/{id}/create/{tenant}`: a
/// `CreateRequest` in, a `SessionInfo` out.
pub(crate) async fn create_query(shared: &Arc<Shared>, q: Query) {
    let plain = keys::create(&shared.ns, &shared.id);
    let key = q.key_expr().as_str();
    // A create addressed through a wildcard would create one session on
    // every server that sees it: only an exact key creates. A tenant's name
    // has no wildcard characters (validate_tenant), so a key that passes is
    // concrete.
    let tenant = if key == plain {
        None
    } else {
        match key.strip_prefix(plain.as_str()).and_then(|t| t.strip_prefix('/')) {
            Some(t) if keys::validate_tenant(t).is_ok() => Some(t.to_string()),
            _ => return,
        }
    };
    let own_key = key.to_string();
    match payload(shared, &q) {
        Ok(None) => {
            let e = ErrorReply::new(ErrorCode::Malformed, "a create needs a CreateRequest payload");
            reply_err(&q, &e).await
        }
        Ok(Some((bytes, f))) => match create(shared, &bytes, f, tenant.as_deref()).await {
            Ok(info) => reply(&q, &own_key, &info).await,
            Err(e) => reply_err(&q, &e).await,
        },
        Err(e) => reply_err(&q, &e).await,
    }
}

async fn create(
    shared: &Arc<Shared>,
    bytes: &[u8],
    f: Format,
    tenant: Option<&str>,
) -> Result<SessionInfo, ErrorReply> {
    let req = request::decode_create(bytes, f)?;
    let record = match req.record {
        Some(true) if !shared.cfg.record.allow_request => {
            return Err(ErrorReply::new(
                ErrorCode::InvalidParams,
                "this server does not record sessions on request (record.allow_request)",
            )
            .with_field("record"));
        }
        Some(r) => r,
        None => shared.cfg.record.all,
    };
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
    let holder = req.client.as_deref();
    let held = shared
        .all_sessions()
        .iter()
        .filter(|s| s.owner.as_deref() == holder)
        .count();
    if held >= limits.max_sessions_per_client {
        return Err(ErrorReply::new(
            ErrorCode::TooManySessions,
            format!(
                "client {} already holds {held} sessions, this server's maximum per client \
                 (limits.max_sessions_per_client)",
                holder.unwrap_or("(without an id)")
            ),
        ));
    }
    if let Some(tenant) = tenant {
        let held = shared
            .all_sessions()
            .iter()
            .filter(|s| keys::tenant_of_session(&s.id) == Some(tenant))
            .count();
        if held >= limits.max_sessions_per_tenant {
            return Err(ErrorReply::new(
                ErrorCode::TooManySessions,
                format!(
                    "tenant {tenant} already holds {held} sessions, this server's maximum per tenant \
                     (limits.max_sessions_per_tenant)"
                ),
            ));
        }
    }
    let (entry, node_ns) = if req.model_text.is_some() {
        // Compiling a model text takes up to milliseconds: off the control loop.
        let (r, sh) = (req.clone(), shared.clone());
        tokio::task::spawn_blocking(move || request::resolve_model(&r, &sh.cfg, &sh.catalogue))
            .await
            .map_err(|e| ErrorReply::new(ErrorCode::Internal, format!("model compile task: {e}")))??
    } else {
        request::resolve_model(&req, &shared.cfg, &shared.catalogue)?
    };
    let request::Prepared {
        entry,
        preset,
        controller,
        opts,
        lease_ms,
    } = request::prepare_create(&req, &shared.cfg, entry)?;
    let cost = request::Cost::of(&*controller, node_ns);
    request::admit(cost, shared.memory_bytes.load(Ordering::Relaxed), &shared.cfg.budget)?;
    let id = match tenant {
        Some(t) => format!("{}{}", keys::tenant_session_prefix(t), session_id()),
        None => session_id(),
    };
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
    let params = request::params_in_force(&preset, opts);
    let (nx, nu) = (controller.state_dim(), controller.control_dim());
    let rate_hz = request::state_rate_hz(&shared.cfg, preset.sac.sample_time);
    let (key, owner_token) = session_key();
    let model_name = entry.info.name.clone();
    let state_names: Vec<String> = entry.info.states.iter().map(|s| s.name.clone()).collect();
    let control_names: Vec<String> = entry.info.controls.iter().map(|c| c.name.clone()).collect();
    let recording = record.then(|| {
        shared.recorder.open(SessionRecord {
            format: sac_record::FORMAT.into(),
            session: id.clone(),
            server: shared.id.clone(),
            model: model_name.clone(),
            preset: preset_name.clone(),
            owner: req.client.clone(),
            origin: convert::origin_name(&entry.origin).into(),
            model_text: req
                .model_text
                .clone()
                .or_else(|| shared.catalogue.text(&model_name).map(|t| t.to_string())),
            // The text is kept once, in model_text.
            request: CreateRequest {
                model_text: None,
                ..req.clone()
            },
            params: params.clone(),
            state_names: state_names.clone(),
            control_names: control_names.clone(),
            angles: entry.info.states.iter().map(|s| s.angle).collect(),
            sample_time: preset.sac.sample_time,
            t_calc: preset.sac.t_calc,
            adapt: opts.adapt,
            part: 0,
            recorder: concat!("sacd ", env!("CARGO_PKG_VERSION")).into(),
        })
    });
    let spec = Spec {
        id: id.clone(),
        entry,
        node_ns,
        preset_name: preset_name.clone(),
        preset,
        controller,
        owner: req.client.clone(),
        key,
        ns: shared.ns.clone(),
        format,
        lease_ms,
        max_rate_hz: rate_hz,
        opts,
        allowance_s: shared.cfg.timing.network_allowance_ms * 1e-3,
        step_deadline: Duration::from_secs_f64(shared.cfg.budget.step_deadline_ms * 1e-3),
        error_interval: Duration::from_millis(u64::from(shared.cfg.limits.error_interval_ms)),
        step_estimate_s: cost.step_s,
        memory_bytes: cost.memory_bytes,
        recording,
    };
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
    shared.memory_bytes.fetch_add(cost.memory_bytes, Ordering::Relaxed);
    shared
        .sessions
        .write()
        .unwrap_or_else(|e| e.into_inner())
        .insert(id.clone(), session);
    tracing::info!(
        session = %id,
        model = %model_name,
        preset = %preset_name,
        owner = ?req.client,
        inline = req.model_text.is_some(),
        step_estimate_us = cost.step_s * 1e6,
        "session created"
    );
    Ok(SessionInfo {
        version: PROTOCOL_VERSION,
        session: id.clone(),
        server: shared.id.clone(),
        model: model_name,
        preset: preset_name,
        nx: nx as u32,
        nu: nu as u32,
        state_names,
        control_names,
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
        models: shared.catalogue.names(),
    };
    reply(&q, &keys::server_status(&shared.ns, &shared.id), &status).await;
}

/// `{ns}/ses/*/status`: one reply per session whose key the query matches,
/// at most `limits.max_status_replies` of them for a wildcard (in session-id
/// order; the sessions list names them all).
pub(crate) async fn session_status(shared: &Arc<Shared>, q: Query) {
    let now = Instant::now();
    let prefix = format!("{}/ses/", shared.ns);
    // A concrete key: one lookup, whatever the number of sessions.
    if let Some(id) = q
        .key_expr()
        .as_str()
        .strip_prefix(&prefix)
        .and_then(|r| r.strip_suffix("/status"))
        && keys::validate_id(id).is_ok()
    {
        if let Some(s) = shared.session(id) {
            reply(&q, &keys::session_status(&shared.ns, id), &s.status(&shared.id, now)).await;
        }
        return;
    }
    let mut sent = 0;
    for s in shared.all_sessions() {
        let key = keys::session_status(&shared.ns, &s.id);
        let Ok(ke) = KeyExpr::try_from(key.as_str()) else {
            continue;
        };
        if q.key_expr().intersects(&ke) {
            if sent == shared.cfg.limits.max_status_replies {
                tracing::debug!(key = %q.key_expr(), "wildcard status cut at {sent} replies");
                break;
            }
            reply(&q, &key, &s.status(&shared.id, now)).await;
            sent += 1;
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
    if !s.authentic_control(&bytes, q.attachment()) {
        s.count.not_owner.fetch_add(1, Ordering::Relaxed);
        let e = ErrorReply::new(
            ErrorCode::NotOwner,
            "a control request must attach its tag under the session key (SessionInfo.owner; docs/protocol.md, authentication)",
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
        ControlRequest::Update { overrides } => match update(shared, &s, &overrides) {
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

/// Applies overrides to a live session, validated and admitted like a create,
/// and swaps the controller between two steps (keeping its committed
/// schedule). Never waits for a running step: if the core is busy, the new
/// controller waits in `Session::update` and the compute thread swaps it in
/// before its next step.
fn update(shared: &Shared, s: &Session, overrides: &[Param]) -> Result<Vec<Param>, ErrorReply> {
    let (preset, opts, old_bytes) = {
        let v = lock(&s.view);
        (v.preset.clone(), v.opts, v.memory_bytes)
    };
    let (preset, controller, opts) = request::prepare_update(&s.entry, &preset, opts, overrides)?;
    let cost = request::Cost::of(&*controller, s.node_ns);
    let others = shared.memory_bytes.load(Ordering::Relaxed).saturating_sub(old_bytes);
    request::admit(cost, others, &shared.cfg.budget)?;
    let params = request::params_in_force(&preset, opts);
    let sac = preset.sac;
    let up = Update {
        controller,
        horizon: sac.horizon,
        sample_time: sac.sample_time,
        t_calc: sac.t_calc,
        adapt: opts.adapt,
        overrides: overrides.to_vec(),
        params: params.clone(),
    };
    let apply = |mut core: std::sync::MutexGuard<'_, crate::session::Core>, up| {
        s.record_update(&up);
        core.apply(up);
    };
    match s.core.try_lock() {
        Ok(core) => apply(core, up),
        Err(std::sync::TryLockError::Poisoned(p)) => apply(p.into_inner(), up),
        Err(std::sync::TryLockError::WouldBlock) => *lock(&s.update) = Some(up),
    }
    s.set_rate(request::state_rate_hz(&shared.cfg, sac.sample_time));
    shared.memory_bytes.fetch_add(cost.memory_bytes, Ordering::Relaxed);
    shared.memory_bytes.fetch_sub(old_bytes, Ordering::Relaxed);
    {
        let mut v = lock(&s.view);
        v.preset = preset;
        v.params = params.clone();
        v.t_calc = sac.t_calc;
        v.opts = opts;
        v.step_estimate_s = cost.step_s;
        v.memory_bytes = cost.memory_bytes;
    }
    tracing::info!(session = %s.id, changed = overrides.len(), "session updated");
    Ok(params)
}

/// `{ns}/srv/{id}/model`: register or remove a model (a `ModelRequest` in,
/// the `ModelInfo` registered or removed out).
pub(crate) async fn model_admin(shared: &Arc<Shared>, q: Query) {
    let own_key = keys::model_admin(&shared.ns, &shared.id);
    // Like create: only the exact key changes this server's registry.
    if q.key_expr().as_str() != own_key {
        return;
    }
    let result = match payload(shared, &q) {
        Ok(None) => Err(ErrorReply::new(
            ErrorCode::Malformed,
            "a model request needs a ModelRequest payload",
        )),
        Ok(Some((bytes, f))) => model_request(shared, &bytes, f).await,
        Err(e) => Err(e),
    };
    match result {
        Ok(info) => reply(&q, &own_key, &info).await,
        Err(e) => reply_err(&q, &e).await,
    }
}

async fn model_request(shared: &Arc<Shared>, bytes: &[u8], f: Format) -> Result<sac_proto::ModelInfo, ErrorReply> {
    let req: sac_proto::ModelRequest = decode(bytes, f)?;
    let version = match &req {
        sac_proto::ModelRequest::Register { version, .. } | sac_proto::ModelRequest::Remove { version, .. } => *version,
    };
    if version != PROTOCOL_VERSION {
        return Err(ErrorReply::new(
            ErrorCode::UnsupportedVersion,
            format!("protocol version {version} is not supported (this server speaks {PROTOCOL_VERSION})"),
        ));
    }
    let models = &shared.cfg.models;
    if !models.allow_register {
        return Err(ErrorReply::new(
            ErrorCode::InvalidParams,
            "this server does not accept model registrations (models.allow_register)",
        ));
    }
    match req {
        sac_proto::ModelRequest::Register { text, .. } => {
            let max = models.max_text_bytes;
            // Compile and calibrate off the control loop (milliseconds).
            let (entry, node_ns, text) = tokio::task::spawn_blocking(move || {
                let entry = crate::catalogue::compile_text(&text, sac_models::Origin::Registered(String::new()), max)?;
                let node_ns = crate::catalogue::calibrate(&entry).unwrap_or(1_000.0);
                Ok::<_, ErrorReply>((entry, node_ns, text))
            })
            .await
            .map_err(|e| ErrorReply::new(ErrorCode::Internal, format!("model compile task: {e}")))??;
            let entry = shared
                .catalogue
                .register(entry, &text, node_ns, models.max_registered)?;
            tracing::info!(model = %entry.info.name, node_ns, "model registered");
            Ok(convert::model_info(&entry))
        }
        sac_proto::ModelRequest::Remove { name, .. } => {
            let gone = shared.catalogue.remove(&name)?;
            tracing::info!(model = %gone.info.name, "model removed");
            Ok(convert::model_info(&gone))
        }
    }
}
