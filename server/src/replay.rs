//! A recording stepped again, offline, through the daemon's own code: the
//! create request resolved as a create resolves it ([`request::prepare_create`]),
//! updates applied as an update applies them ([`request::prepare_update`],
//! [`carry_schedule`]), each state the daemon stepped fed to the same
//! `step_until`, and its action built by the same conversion. Nothing else
//! enters a step (the daemon's only clock input, the adaptive t_calc, is in
//! each recorded action), so without changed parameters every action must
//! come out bit for bit as recorded; with them (a what-if) the differences
//! are what the change would have done to the same inputs.

use std::collections::HashMap;
use std::sync::Arc;

use sac_core::{DynOutcome, StepStatus};
use sac_models::ModelEntry;
use sac_proto::{ActionMsg, ErrorCode, ErrorReply, Param};
use sac_record::{Record, Recording, StateRecord};

use crate::catalogue::{Catalogue, compile_text};
use crate::session::{carry_schedule, step_error};
use crate::{ServerConfig, convert, request};

/// One replayed step beside its recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// The state's seq.
    pub seq: u64,
    /// Its plant time, s.
    pub t: f64,
    /// The action recorded.
    pub recorded: ActionMsg,
    /// The action replayed, or the error the replayed step failed with.
    pub replayed: Result<ActionMsg, ErrorReply>,
}

/// The first place a replay parts from its recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// Which step (1 = the first stepped state).
    pub step: usize,
    /// The state's seq.
    pub seq: u64,
    /// Its plant time, s.
    pub t: f64,
    /// The field that differs (`status`, `u[0]`, `tau`, …, or `error`).
    pub field: String,
    /// The recorded value.
    pub recorded: String,
    /// The replayed value.
    pub replayed: String,
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Steps replayed (recorded actions and failed steps).
    pub steps: usize,
    /// Of them, with every field bit-identical.
    pub identical: usize,
    /// The first difference, if any.
    pub first: Option<Difference>,
    /// States recorded but never stepped by the daemon (a newer one arrived
    /// first): skipped here too.
    pub skipped: usize,
    /// Steps the daemon interrupted at its deadline (they committed nothing):
    /// not replayed.
    pub timeouts: usize,
    /// Parameter updates applied.
    pub updates: usize,
    /// Every step, recorded beside replayed.
    pub rows: Vec<Row>,
}

/// Why a recording cannot be replayed at all.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Its model or parameters do not build a controller here.
    #[error("cannot rebuild the controller: {0}")]
    Build(ErrorReply),
    /// An action answers a state the recording does not hold.
    #[error("the action for seq {0} has no recorded state (the recording dropped records: see its end record)")]
    MissingState(u64),
}

/// Bits of a float, NaNs all alike.
fn bits(x: f64) -> u64 {
    if x.is_nan() { f64::NAN.to_bits() } else { x.to_bits() }
}

fn show(x: f64) -> String {
    format!("{x:e} (bits {:016x})", x.to_bits())
}

/// The first field in which two actions differ (every float by its bits).
pub fn differ(a: &ActionMsg, b: &ActionMsg) -> Option<(String, String, String)> {
    if a.status != b.status {
        return Some(("status".into(), a.status.to_string(), b.status.to_string()));
    }
    if a.u.len() != b.u.len() {
        return Some(("u".into(), format!("{:?}", a.u), format!("{:?}", b.u)));
    }
    for (i, (x, y)) in a.u.iter().zip(&b.u).enumerate() {
        if bits(*x) != bits(*y) {
            return Some((format!("u[{i}]"), show(*x), show(*y)));
        }
    }
    for (name, x, y) in [
        ("tau", a.tau, b.tau),
        ("lambda", a.lambda, b.lambda),
        ("j_init", a.j_init, b.j_init),
        ("j_pred", a.j_pred, b.j_pred),
        ("dj_dlambda", a.dj_dlambda, b.dj_dlambda),
        ("t_calc", a.t_calc, b.t_calc),
    ] {
        if bits(x) != bits(y) {
            return Some((name.into(), show(x), show(y)));
        }
    }
    None
}

/// The recording's model: its own model file when it has one, else the
/// built-in of that name.
fn model_of(rec: &Recording) -> Result<Arc<ModelEntry>, ReplayError> {
    let s = &rec.session;
    match &s.model_text {
        Some(text) => {
            let entry = compile_text(text, sac_models::Origin::Inline, usize::MAX).map_err(ReplayError::Build)?;
            Ok(Arc::new(entry))
        }
        None => Catalogue::builtins().get(&s.model).map(|(e, _)| e).ok_or_else(|| {
            ReplayError::Build(ErrorReply::new(
                ErrorCode::UnknownModel,
                format!(
                    "{:?} is not a built-in model and the recording holds no model file",
                    s.model
                ),
            ))
        }),
    }
}

/// Replays `rec` with `what_if` applied on top of its parameters (at the
/// start and after every update); empty for a faithful replay.
pub fn replay(rec: &Recording, what_if: &[Param]) -> Result<Report, ReplayError> {
    let entry = model_of(rec)?;
    let mut req = rec.session.request.clone();
    req.model_text = None;
    req.overrides.extend(what_if.iter().cloned());
    let cfg = ServerConfig::default();
    let prepared = request::prepare_create(&req, &cfg, entry.clone()).map_err(ReplayError::Build)?;
    let (mut preset, mut controller, mut opts) = (prepared.preset, prepared.controller, prepared.opts);
    let mut t_calc = preset.sac.t_calc;
    // A what-if that sets t_calc keeps it; otherwise the recorded one rules.
    let follow_t_calc = !what_if.iter().any(|p| p.key == "sac.t_calc");

    let states: HashMap<u64, &StateRecord> = rec.states().map(|s| (s.seq, s)).collect();
    let mut outcome = DynOutcome::default();
    let mut action = convert::empty_action();
    let mut report = Report {
        steps: 0,
        identical: 0,
        first: None,
        skipped: 0,
        timeouts: 0,
        updates: 0,
        rows: Vec::new(),
    };
    let mut stepped = 0usize;
    let never = || false;
    for r in &rec.records {
        let (seq, recorded, recorded_error) = match r {
            Record::Update(u) => {
                let mut overrides = u.overrides.clone();
                overrides.extend(what_if.iter().cloned());
                let (p, mut c, o) =
                    request::prepare_update(&entry, &preset, opts, &overrides).map_err(ReplayError::Build)?;
                carry_schedule(&*controller, &mut *c);
                (preset, controller, opts) = (p, c, o);
                t_calc = preset.sac.t_calc;
                report.updates += 1;
                continue;
            }
            Record::Action(a) => (a.seq, Some(a.to_action()), None),
            Record::Error(e) if e.step && e.code == ErrorCode::Timeout => {
                report.timeouts += 1;
                continue;
            }
            Record::Error(e) if e.step => match e.seq {
                Some(seq) => (seq, None, Some(e.code)),
                None => continue,
            },
            _ => continue,
        };
        let Some(state) = states.get(&seq) else {
            return Err(ReplayError::MissingState(seq));
        };
        if let Some(a) = &recorded
            && follow_t_calc
            && bits(a.t_calc) != bits(t_calc)
            && controller.set_t_calc(a.t_calc).is_ok()
        {
            t_calc = a.t_calc;
        }
        stepped += 1;
        let result = controller.step_until(state.t, &state.x, state.q, &mut outcome, &never);
        let replayed = match result {
            Err(e) => Err(step_error(e).with_seq(seq)),
            Ok(()) if outcome.status == StepStatus::Timeout => {
                Err(ErrorReply::new(ErrorCode::Timeout, "interrupted").with_seq(seq))
            }
            Ok(()) => {
                let compute_us = recorded.as_ref().map_or(0, |a| a.compute_us);
                convert::action_into(&mut action, seq, state.t, &outcome, t_calc, compute_us);
                Ok(action.clone())
            }
        };
        report.steps += 1;
        let diff = match (&recorded, &replayed, recorded_error) {
            (Some(a), Ok(b), _) => differ(a, b),
            (Some(_), Err(e), _) => Some(("error".into(), "an action".into(), format!("{}: {}", e.code, e.message))),
            (None, Err(e), Some(code)) if e.code == code => None,
            (None, Err(e), Some(code)) => Some(("error".into(), code.to_string(), e.code.to_string())),
            (None, Ok(b), Some(code)) => Some(("error".into(), code.to_string(), format!("an action ({})", b.status))),
            (None, _, None) => None,
        };
        match diff {
            None => report.identical += 1,
            Some((field, recorded, replayed)) => {
                if report.first.is_none() {
                    report.first = Some(Difference {
                        step: stepped,
                        seq,
                        t: state.t,
                        field,
                        recorded,
                        replayed,
                    });
                }
            }
        }
        if let Some(recorded) = recorded {
            report.rows.push(Row {
                seq,
                t: state.t,
                recorded,
                replayed,
            });
        }
    }
    report.skipped = states.len().saturating_sub(stepped + report.timeouts);
    Ok(report)
}
