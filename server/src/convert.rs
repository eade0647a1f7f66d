//! Conversions between the wire (`sac-proto`) and the algorithm (`sac-core`,
//! `sac-models`): values, parameters, model descriptions, errors, actions.
//! The server's other modules that name both (`request`, `session`,
//! `replay`) convert through these; ARCHITECTURE.md lists every such file.

use sac_core::{DynOutcome, StepStatus};
use sac_models::{Preset, PresetError};
use sac_proto::{
    ActionMsg, ActionStatus, ControlInfo, ErrorCode, ErrorReply, ModelInfo, ModelList, Param, ParamInfo, PresetInfo,
    StateInfo, Value,
};

/// The registry as the wire describes it.
pub fn model_list<'a>(entries: impl Iterator<Item = &'a sac_models::ModelEntry>) -> ModelList {
    ModelList {
        models: entries.map(model_info).collect(),
    }
}

/// Where a model comes from, as the wire names it.
pub fn origin_name(o: &sac_models::Origin) -> &'static str {
    match o {
        sac_models::Origin::BuiltIn => "built-in",
        sac_models::Origin::File(_) => "file",
        sac_models::Origin::Registered(_) => "registered",
        sac_models::Origin::Inline => "inline",
    }
}

/// One model as the wire describes it.
pub fn model_info(m: &sac_models::ModelEntry) -> ModelInfo {
    let i = &m.info;
    ModelInfo {
        origin: origin_name(&m.origin).to_string(),
        name: i.name.to_string(),
        description: i.description.to_string(),
        hybrid: i.hybrid,
        states: i
            .states
            .iter()
            .map(|s| StateInfo {
                name: s.name.clone(),
                unit: s.unit.clone(),
                angle: s.angle,
            })
            .collect(),
        controls: i
            .controls
            .iter()
            .map(|c| ControlInfo {
                name: c.name.clone(),
                unit: c.unit.clone(),
                min: c.min,
                max: c.max,
            })
            .collect(),
        params: i
            .params
            .iter()
            .map(|p| ParamInfo {
                name: p.name.clone(),
                unit: p.unit.clone(),
                description: p.description.clone(),
                default: p.default,
            })
            .collect(),
        presets: m
            .presets()
            .into_iter()
            .map(|p| PresetInfo {
                name: p.name,
                description: p.description,
            })
            .collect(),
    }
}

/// A wire value as a preset value.
pub fn value_in(v: &Value) -> sac_models::Value {
    match v {
        Value::Num(x) => sac_models::Value::Num(*x),
        Value::List(x) => sac_models::Value::List(x.clone()),
        Value::Text(s) => sac_models::Value::Text(s.clone()),
        Value::Bool(b) => sac_models::Value::Bool(*b),
    }
}

/// A preset value as a wire value.
pub fn value_out(v: &sac_models::Value) -> Value {
    match v {
        sac_models::Value::Num(x) => Value::Num(*x),
        sac_models::Value::List(x) => Value::List(x.clone()),
        sac_models::Value::Text(s) => Value::Text(s.clone()),
        sac_models::Value::Bool(b) => Value::Bool(*b),
    }
}

/// Wire overrides as preset overrides.
pub fn overrides_in(params: &[Param]) -> Vec<(String, sac_models::Value)> {
    params.iter().map(|p| (p.key.clone(), value_in(&p.value))).collect()
}

/// Every resolved field of a preset, for replies and status.
pub fn params_out(p: &Preset) -> Vec<Param> {
    p.fields()
        .into_iter()
        .map(|(key, v)| Param {
            key,
            value: value_out(&v),
        })
        .collect()
}

/// The error a client gets for a preset that cannot be resolved or built.
pub fn preset_error(e: &PresetError) -> ErrorReply {
    let code = match e {
        PresetError::UnknownModel(_) => ErrorCode::UnknownModel,
        PresetError::UnknownPreset { .. } => ErrorCode::UnknownPreset,
        _ => ErrorCode::InvalidParams,
    };
    let mut r = ErrorReply::new(code, e.to_string());
    if let Some(f) = e.field() {
        r = r.with_field(f);
    }
    r
}

/// A step status on the wire.
pub fn status_out(s: StepStatus) -> ActionStatus {
    match s {
        StepStatus::Applied => ActionStatus::Applied,
        StepStatus::Deferred => ActionStatus::Deferred,
        StepStatus::NoImprovement => ActionStatus::NoImprovement,
        StepStatus::NoDescent => ActionStatus::NoDescent,
        StepStatus::Terminal => ActionStatus::Terminal,
        // The session answers a timed-out step with the `timeout` error, not
        // an action; should one be built anyway, it carries no control.
        StepStatus::Timeout => ActionStatus::NoImprovement,
    }
}

/// Fills `msg` (reusing its vector) with the action answering state (seq, t0).
pub fn action_into(msg: &mut ActionMsg, seq: u64, t0: f64, o: &DynOutcome, t_calc: f64, compute_us: u32) {
    msg.seq = seq;
    msg.t0 = t0;
    msg.status = status_out(o.status);
    msg.u.clear();
    if o.has_applied {
        msg.u.extend_from_slice(&o.applied.u);
        msg.tau = o.applied.tau;
        msg.lambda = o.applied.lambda;
    } else {
        msg.tau = 0.0;
        msg.lambda = 0.0;
    }
    msg.tau_m = o.tau;
    msg.j_init = o.j_init;
    msg.j_pred = o.j_pred;
    msg.dj_dlambda = o.dj_dlambda;
    msg.t_calc = t_calc;
    msg.compute_us = compute_us;
}

/// An empty action message to reuse.
pub fn empty_action() -> ActionMsg {
    ActionMsg {
        seq: 0,
        t0: 0.0,
        status: ActionStatus::NoDescent,
        u: Vec::with_capacity(8),
        tau: 0.0,
        lambda: 0.0,
        tau_m: f64::NAN,
        j_init: 0.0,
        j_pred: 0.0,
        dj_dlambda: 0.0,
        t_calc: 0.0,
        compute_us: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_registry_model_is_listed_with_its_presets() {
        let list = model_list(sac_models::models().iter());
        assert_eq!(list.models.len(), sac_models::models().len());
        let cp = list.models.iter().find(|m| m.name == "cart-pendulum-reduced").unwrap();
        assert!(cp.presets.iter().any(|p| p.name == "paper-1khz"));
        assert_eq!(cp.states.len(), 2);
    }

    #[test]
    fn values_round_trip() {
        for v in [
            Value::Num(1.5),
            Value::List(vec![1.0, 2.0]),
            Value::Text("box-qp".into()),
            Value::Bool(true),
        ] {
            assert_eq!(value_out(&value_in(&v)), v);
        }
    }

    #[test]
    fn preset_errors_map_to_codes() {
        assert_eq!(
            preset_error(&PresetError::UnknownModel("x".into())).code,
            ErrorCode::UnknownModel
        );
        let e = preset_error(&PresetError::UnknownKey("sac.nope".into()));
        assert_eq!(e.code, ErrorCode::InvalidParams);
        assert_eq!(e.field.as_deref(), Some("sac.nope"));
    }

    #[test]
    fn only_a_committed_action_carries_a_control() {
        // A deferred step commits nothing, so its action has no control, as
        // docs/protocol.md says (it once said the opposite).
        let mut msg = empty_action();
        let mut o = DynOutcome {
            status: StepStatus::Deferred,
            ..DynOutcome::default()
        };
        o.applied.u = vec![1.0];
        action_into(&mut msg, 1, 0.0, &o, 0.0, 0);
        assert_eq!(msg.status, ActionStatus::Deferred);
        assert!(msg.u.is_empty() && !msg.status.has_control());
        o.status = StepStatus::Applied;
        o.has_applied = true;
        action_into(&mut msg, 2, 0.0, &o, 0.0, 0);
        assert_eq!(msg.u, vec![1.0]);
        assert!(msg.status.has_control());
    }
}
