//! What clients send, validated without Zenoh: a create request up to a built
//! controller, and a state before it is queued. The daemon's handlers call
//! these; so do the fuzz targets (`fuzz/`), which is why they are public and
//! free of I/O.

use std::sync::{Arc, OnceLock};

use sac_core::DynController;
use sac_models::{ModelEntry, Preset};
use sac_proto::codec::{self, Format};
use sac_proto::{Clock, CreateRequest, ErrorCode, ErrorReply, PROTOCOL_VERSION, Param, StateMsg, Value, keys};

use crate::ServerConfig;
use crate::catalogue::Catalogue;
use crate::convert;

/// Server-side session options; they travel as `server.*` overrides, except
/// the clock, which the create request declares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Options {
    /// Keep t_calc above the measured state-to-action latency.
    pub adapt: bool,
    /// The client said its plant runs in lockstep ([`Clock::Lockstep`]):
    /// t_calc never adapts, so the actions depend on the states alone.
    pub lockstep: bool,
}

impl Options {
    /// The options a create request starts from: the server's default
    /// adaptation, off for a lockstep client.
    pub fn for_clock(clock: Option<Clock>, cfg: &ServerConfig) -> Self {
        let lockstep = clock == Some(Clock::Lockstep);
        Options {
            adapt: cfg.timing.adapt_t_calc && !lockstep,
            lockstep,
        }
    }

    /// The options as `server.*` parameters, listed with the preset's in
    /// replies and status (so "the parameters in force" name them too).
    pub fn params(&self) -> Vec<Param> {
        vec![Param::new("server.adapt_t_calc", self.adapt)]
    }
}

/// Every parameter in force, the preset's and the server's, as replies and
/// status list them: sent back as overrides, they change nothing.
pub fn params_in_force(preset: &Preset, opts: Options) -> Vec<Param> {
    let mut params = convert::params_out(preset);
    params.extend(opts.params());
    params
}

/// Splits `server.*` options from the model's overrides.
pub fn split_overrides(params: &[Param], mut opts: Options) -> Result<(Vec<Param>, Options), ErrorReply> {
    let mut rest = Vec::new();
    for p in params {
        match p.key.as_str() {
            "server.adapt_t_calc" => match p.value {
                Value::Bool(true) if opts.lockstep => {
                    return Err(ErrorReply::new(
                        ErrorCode::InvalidParams,
                        "a lockstep session (clock \"lockstep\") never adapts t_calc: its actions must depend on the states alone",
                    )
                    .with_field(&p.key));
                }
                Value::Bool(b) => opts.adapt = b,
                _ => {
                    return Err(
                        ErrorReply::new(ErrorCode::InvalidParams, "server.adapt_t_calc takes a bool")
                            .with_field(&p.key),
                    );
                }
            },
            k if k.starts_with("server.") => {
                return Err(
                    ErrorReply::new(ErrorCode::InvalidParams, format!("unknown server option {k:?}")).with_field(k),
                );
            }
            _ => rest.push(p.clone()),
        }
    }
    Ok((rest, opts))
}

/// Decodes a create request and checks its protocol version.
pub fn decode_create(bytes: &[u8], f: Format) -> Result<CreateRequest, ErrorReply> {
    let req: CreateRequest = codec::decode(bytes, f).map_err(|e| ErrorReply::new(e.error_code(), e.to_string()))?;
    if req.version != PROTOCOL_VERSION {
        return Err(ErrorReply::new(
            ErrorCode::UnsupportedVersion,
            format!(
                "protocol version {} is not supported (this server speaks {PROTOCOL_VERSION})",
                req.version
            ),
        ));
    }
    Ok(req)
}

/// A create request resolved against the registry, with its controller built.
#[allow(missing_debug_implementations)] // the controller is a type-erased trait object
pub struct Prepared {
    /// The model.
    pub entry: Arc<ModelEntry>,
    /// The resolved parameters.
    pub preset: Preset,
    /// The controller, ready to step.
    pub controller: Box<dyn DynController>,
    /// Server-side options.
    pub opts: Options,
    /// The lease, clamped to the server's limits.
    pub lease_ms: u32,
}

/// The model a create request names, with its time per prediction node: a
/// catalogue entry, or the request's own model text compiled (which takes up
/// to milliseconds: sacd runs this off its control loop then).
pub fn resolve_model(
    req: &CreateRequest,
    cfg: &ServerConfig,
    catalogue: &Catalogue,
) -> Result<(Arc<ModelEntry>, f64), ErrorReply> {
    let Some(text) = &req.model_text else {
        return catalogue.get(&req.model).ok_or_else(|| {
            convert::preset_error(&sac_models::PresetError::UnknownModel(req.model.clone())).with_field("model")
        });
    };
    if !cfg.models.allow_inline {
        return Err(ErrorReply::new(
            ErrorCode::InvalidParams,
            "this server does not accept inline models (models.allow_inline)",
        )
        .with_field("model_text"));
    }
    let entry = crate::catalogue::compile_text(text, sac_models::Origin::Inline, cfg.models.max_text_bytes)?;
    if entry.info.name != req.model {
        return Err(ErrorReply::new(
            ErrorCode::InvalidParams,
            format!(
                "the inline model is named {:?} but the request asks for {:?}: they must agree",
                entry.info.name, req.model
            ),
        )
        .with_field("model"));
    }
    let node_ns = crate::catalogue::calibrate(&entry).unwrap_or(1_000.0);
    Ok((Arc::new(entry), node_ns))
}

/// Validates the whole request (client id, options, preset, overrides)
/// against its model and builds the controller, or says what is wrong.
pub fn prepare_create(req: &CreateRequest, cfg: &ServerConfig, entry: Arc<ModelEntry>) -> Result<Prepared, ErrorReply> {
    if let Some(c) = &req.client {
        keys::validate_id(c)
            .map_err(|e| ErrorReply::new(ErrorCode::Malformed, format!("client id: {e}")).with_field("client"))?;
    }
    let (overrides, opts) = split_overrides(&req.overrides, Options::for_clock(req.clock, cfg))?;
    let preset = entry
        .resolve(req.preset.as_deref(), &convert::overrides_in(&overrides))
        .map_err(|e| convert::preset_error(&e))?;
    let controller = entry.controller(&preset).map_err(|e| convert::preset_error(&e))?;
    let limits = &cfg.limits;
    let lease_ms = req
        .lease_ms
        .unwrap_or(limits.default_lease_ms)
        .clamp(limits.min_lease_ms, limits.max_lease_ms);
    Ok(Prepared {
        entry,
        preset,
        controller,
        opts,
        lease_ms,
    })
}

/// An update's overrides on top of the parameters and options in force
/// (`current`, `opts`), validated whole, and the controller they build.
pub fn prepare_update(
    entry: &ModelEntry,
    current: &Preset,
    opts: Options,
    overrides: &[Param],
) -> Result<(Preset, Box<dyn DynController>, Options), ErrorReply> {
    let (rest, opts) = split_overrides(overrides, opts)?;
    let mut preset = current.clone();
    preset
        .apply(&convert::overrides_in(&rest))
        .map_err(|e| convert::preset_error(&e))?;
    let controller = entry.controller(&preset).map_err(|e| convert::preset_error(&e))?;
    Ok((preset, controller, opts))
}

/// The largest `seq` a state may carry: 2⁵³, so that JSON clients (whose
/// numbers are doubles) represent every seq exactly, and so that a session can
/// never be wedged by a seq after which nothing is larger.
pub const MAX_SEQ: u64 = 1 << 53;

/// Checks a state against its session's model: dimension, location, finite
/// time and components, seq in range. (Order and rate are the session's own
/// business.)
pub fn check_state(msg: &StateMsg, nx: usize, locations: usize, model: &str) -> Result<(), ErrorReply> {
    let reject = |code, text: String| ErrorReply::new(code, text).with_seq(msg.seq);
    if msg.seq > MAX_SEQ {
        return Err(reject(
            ErrorCode::Malformed,
            format!("seq {} is above the largest allowed, 2^53 = {MAX_SEQ}", msg.seq),
        ));
    }
    if msg.x.len() != nx {
        return Err(reject(
            ErrorCode::DimensionMismatch,
            format!("state has {} entries, model {model} needs {nx}", msg.x.len()),
        ));
    }
    if msg.q as usize >= locations {
        return Err(reject(
            ErrorCode::DimensionMismatch,
            format!("location {} does not exist", msg.q),
        ));
    }
    if !msg.t.is_finite() {
        return Err(reject(ErrorCode::NonFinite, "state time is not finite".into()));
    }
    if let Some(i) = msg.x.iter().position(|v| !v.is_finite()) {
        return Err(reject(
            ErrorCode::NonFinite,
            format!("state component {i} is not finite"),
        ));
    }
    Ok(())
}

/// What a controller is estimated to cost, for admission.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cost {
    /// The worst step, s: prediction nodes × predictions per step × the
    /// model's measured time per node.
    pub step_s: f64,
    /// The controller's heap, bytes.
    pub memory_bytes: usize,
}

impl Cost {
    /// The estimate for `controller`, given its model's time per node (ns).
    pub fn of(controller: &dyn DynController, node_ns: f64) -> Cost {
        let w = controller.work();
        Cost {
            step_s: w.nodes as f64 * w.rollouts_per_step * node_ns * 1e-9,
            memory_bytes: w.memory_bytes,
        }
    }
}

/// Admission: refuses (`over_budget`) a controller whose estimated step or
/// memory exceeds the budget, `others_bytes` being what the server's other
/// sessions already hold. Called on every create and update.
pub fn admit(cost: Cost, others_bytes: usize, budget: &crate::config::Budget) -> Result<(), ErrorReply> {
    let mib = |b: usize| b as f64 / (1024.0 * 1024.0);
    let over = |text: String| Err(ErrorReply::new(ErrorCode::OverBudget, text));
    if cost.step_s * 1e3 > budget.max_step_estimate_ms {
        return over(format!(
            "a step of these parameters is estimated at {:.1} ms, over this server's {} ms \
             (budget.max_step_estimate_ms): use a coarser sac.dt, a shorter sac.horizon or fewer line-search trials",
            cost.step_s * 1e3,
            budget.max_step_estimate_ms
        ));
    }
    if mib(cost.memory_bytes) > budget.max_session_memory_mib {
        return over(format!(
            "the controller would take {:.1} MiB, over this server's {} MiB per session (budget.max_session_memory_mib)",
            mib(cost.memory_bytes),
            budget.max_session_memory_mib
        ));
    }
    if mib(cost.memory_bytes + others_bytes) > budget.max_total_memory_mib {
        return over(format!(
            "the controller would take {:.1} MiB and the server's sessions already hold {:.1} MiB, over its {} MiB \
             (budget.max_total_memory_mib)",
            mib(cost.memory_bytes),
            mib(others_bytes),
            budget.max_total_memory_mib
        ));
    }
    Ok(())
}

/// The state rate limit of a session, Hz: `state_rate_per_sample` states per
/// sample time, never above `limits.max_state_rate_hz`.
pub fn state_rate_hz(cfg: &ServerConfig, sample_time: f64) -> f64 {
    (cfg.budget.state_rate_per_sample / sample_time).min(cfg.limits.max_state_rate_hz)
}

/// How far one input got in [`exercise`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Reach {
    /// The create request decoded and had the right version.
    pub decoded: bool,
    /// It was valid and built a controller.
    pub prepared: bool,
    /// States that passed [`check_state`] and were stepped.
    pub stepped: usize,
}

/// The daemon's request handling on arbitrary bytes, without the network:
/// a create request (JSON, up to the first NUL byte) validated and resolved
/// into a controller exactly as sacd does, then up to four states made from
/// the rest — each `[q: u8][n: u8][t: f64 LE][n × f64 LE]`, with `n` taken
/// modulo `nx + 2` so wrong dimensions occur too — checked like sacd checks
/// them and, if accepted, stepped. Panics if a step returns a non-finite
/// control. (The states' wire decoding has its own fuzz target.)
///
/// The body of the `daemon_request` fuzz target, and replayed over its kept
/// corpus by this crate's tests (so CI runs it without nightly).
pub fn exercise(data: &[u8]) -> Reach {
    let mut reach = Reach::default();
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (head, rest) = data.split_at(split);
    let Ok(req) = decode_create(head, Format::Json) else {
        return reach;
    };
    reach.decoded = true;
    let cfg = ServerConfig::default();
    static CATALOGUE: OnceLock<Catalogue> = OnceLock::new();
    let catalogue = CATALOGUE.get_or_init(Catalogue::builtins);
    let Ok((entry, _)) = resolve_model(&req, &cfg, catalogue) else {
        return reach;
    };
    let Ok(mut p) = prepare_create(&req, &cfg, entry) else {
        return reach;
    };
    // As sacd does, with a pessimistic time per node (1 µs, about a walker's).
    if admit(Cost::of(&*p.controller, 1_000.0), 0, &cfg.budget).is_err() {
        return reach;
    }
    reach.prepared = true;
    let (nx, locations) = (p.controller.state_dim(), p.controller.locations());
    let mut out = sac_core::DynOutcome::default();
    let mut bytes = rest.get(1..).unwrap_or(&[]);
    let f64_at = |b: &mut &[u8]| -> Option<f64> {
        let (v, tail) = b.split_first_chunk::<8>()?;
        *b = tail;
        Some(f64::from_le_bytes(*v))
    };
    for seq in 1..=4u64 {
        let [q, n, tail @ ..] = bytes else { break };
        let (q, n) = (u16::from(*q), usize::from(*n) % (nx + 2));
        bytes = tail;
        let Some(t) = f64_at(&mut bytes) else { break };
        let x: Option<Vec<f64>> = (0..n).map(|_| f64_at(&mut bytes)).collect();
        let Some(x) = x else { break };
        let msg = StateMsg { seq, t, x, q };
        if check_state(&msg, nx, locations, &p.entry.info.name).is_err() {
            continue;
        }
        reach.stepped += 1;
        if p.controller.step(msg.t, &msg.x, msg.q, &mut out).is_ok() && out.has_applied {
            assert!(
                out.applied.u.iter().all(|u| u.is_finite()),
                "a non-finite control from {req:?} {msg:?}"
            );
        }
    }
    reach
}
