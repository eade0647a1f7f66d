//! What a recording holds: one JSON record type per topic, each with the JSON
//! Schema written into the file, so that any MCAP reader (Foxglove, the `mcap`
//! Python package) decodes and plots it without this crate.
//!
//! Floats are JSON numbers, printed shortest-exact and parsed exactly (the
//! workspace's serde_json has `float_roundtrip`), so a replay sees the very
//! doubles the daemon saw. The few that may be NaN (`j_init`, `j_pred` and
//! `tau_m` of a terminal action, `tau_m` of a step that stopped before
//! choosing, `dj_dlambda` of a `no_descent`) are written `"nan"`, as on the
//! wire.

use serde::{Deserialize, Serialize};

use sac_proto::value::{flex_f64, flex_vec};
use sac_proto::{ActionMsg, ActionStatus, Counters, CreateRequest, ErrorCode, ErrorReply, Param};

/// The value of [`SessionRecord::format`]; a reader refuses other formats.
pub const FORMAT: &str = "sac-recording/1";

/// The MCAP profile of the files.
pub const PROFILE: &str = "sac";

/// A topic of a recording: its name, its schema's name and its JSON Schema.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Topic {
    /// Topic (MCAP channel) name.
    pub name: &'static str,
    /// Schema name.
    pub schema_name: &'static str,
    /// JSON Schema (draft 2020-12) of its messages.
    pub schema: &'static str,
}

/// Every topic, in the order they are declared in a file.
pub const TOPICS: [Topic; 6] = [SESSION, STATE, ACTION, ERROR, UPDATE, END];

/// One per file, first: what the session is and how it was created.
pub const SESSION: Topic = Topic {
    name: "/sac/session",
    schema_name: "sac.SessionRecord",
    schema: r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"sac.SessionRecord","type":"object",
"required":["format","session","server","model","preset","request","params","state_names","control_names","angles","sample_time","t_calc","adapt","part","recorder"],
"properties":{"format":{"type":"string"},"session":{"type":"string"},"server":{"type":"string"},"model":{"type":"string"},
"preset":{"type":"string"},"owner":{"type":["string","null"]},"origin":{"type":"string"},
"request":{"type":"object","description":"the create request as the client sent it (docs/protocol.md)"},
"model_text":{"type":["string","null"],"description":"the model file of a model defined at run time"},
"params":{"type":"array","items":{"type":"object","properties":{"key":{"type":"string"},"value":{}}}},
"state_names":{"type":"array","items":{"type":"string"}},"control_names":{"type":"array","items":{"type":"string"}},
"angles":{"type":"array","items":{"type":"boolean"}},"sample_time":{"type":["number","string"]},
"t_calc":{"type":["number","string"]},"adapt":{"type":"boolean"},"part":{"type":"integer"},"recorder":{"type":"string"}}}"#,
};

/// Every state the session accepted, with its arrival time.
pub const STATE: Topic = Topic {
    name: "/sac/state",
    schema_name: "sac.StateRecord",
    schema: r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"sac.StateRecord","type":"object",
"required":["seq","t","x","q","received_ns"],
"properties":{"seq":{"type":"integer"},"t":{"type":"number","description":"plant time, s"},
"x":{"type":"array","items":{"type":"number"}},"q":{"type":"integer","description":"hybrid location"},
"received_ns":{"type":"integer","description":"arrival at the recorder, ns since the Unix epoch"}}}"#,
};

/// Every action published, with its compute time and latency.
pub const ACTION: Topic = Topic {
    name: "/sac/action",
    schema_name: "sac.ActionRecord",
    schema: r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"sac.ActionRecord","type":"object",
"required":["seq","t0","status","u","tau","lambda","tau_m","j_init","j_pred","dj_dlambda","t_calc","compute_us","published_ns"],
"properties":{"seq":{"type":"integer"},"t0":{"type":["number","string"]},
"status":{"enum":["applied","deferred","no_improvement","no_descent","terminal"]},
"u":{"type":"array","items":{"type":["number","string"]}},"tau":{"type":["number","string"]},
"lambda":{"type":["number","string"]},
"tau_m":{"type":["number","string"],"description":"the application time eq. 17 chose (NaN: none)"},"j_init":{"type":["number","string"]},"j_pred":{"type":["number","string"]},
"dj_dlambda":{"type":["number","string"]},"t_calc":{"type":["number","string"]},"compute_us":{"type":"integer"},
"latency_us":{"type":["number","null"],"description":"state arrival to the action's put on the server, µs"},
"published_ns":{"type":"integer","description":"ns since the Unix epoch"}}}"#,
};

/// Every error the session reported (throttled as on the wire), and every
/// failed step.
pub const ERROR: Topic = Topic {
    name: "/sac/error",
    schema_name: "sac.ErrorRecord",
    schema: r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"sac.ErrorRecord","type":"object",
"required":["code","message","step","time_ns"],
"properties":{"code":{"type":"string"},"message":{"type":"string"},"seq":{"type":["integer","null"]},
"field":{"type":["string","null"]},"step":{"type":"boolean","description":"a failed or interrupted step (not a rejected input)"},
"time_ns":{"type":"integer"}}}"#,
};

/// Every parameter update, at the point it took effect (before the next step).
pub const UPDATE: Topic = Topic {
    name: "/sac/update",
    schema_name: "sac.UpdateRecord",
    schema: r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"sac.UpdateRecord","type":"object",
"required":["overrides","params","t_calc","adapt","time_ns"],
"properties":{"overrides":{"type":"array","items":{"type":"object"}},"params":{"type":"array","items":{"type":"object"}},
"t_calc":{"type":["number","string"]},"adapt":{"type":"boolean"},"time_ns":{"type":"integer"}}}"#,
};

/// The last record of a session: why it ended and its counters.
pub const END: Topic = Topic {
    name: "/sac/end",
    schema_name: "sac.EndRecord",
    schema: r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"sac.EndRecord","type":"object",
"required":["reason","dropped","time_ns"],
"properties":{"reason":{"type":"string"},"counters":{"type":["object","null"]},"dropped":{"type":"integer"},"time_ns":{"type":"integer"}}}"#,
};

/// What the session is and how it was created: enough to rebuild its
/// controller (`request`, `model_text`) and to label plots.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionRecord {
    /// [`FORMAT`].
    pub format: String,
    /// Session id.
    pub session: String,
    /// The hosting server's id.
    pub server: String,
    /// Model name.
    pub model: String,
    /// Preset name.
    pub preset: String,
    /// The owning client's id, if any.
    #[serde(default)]
    pub owner: Option<String>,
    /// Where the model came from (`built-in`, `file`, `registered`, `inline`).
    #[serde(default)]
    pub origin: String,
    /// The create request as the client sent it. A client-side recording
    /// (`sac record`), which never saw it, has one naming the model, the
    /// preset and the parameters in force as overrides.
    pub request: CreateRequest,
    /// The model file of a model defined at run time (inline, loaded or
    /// registered), so the recording replays without the server.
    #[serde(default)]
    pub model_text: Option<String>,
    /// The parameters in force when this part began.
    pub params: Vec<Param>,
    /// State component names.
    pub state_names: Vec<String>,
    /// Control component names.
    pub control_names: Vec<String>,
    /// Which state components are angles (plots wrap them).
    pub angles: Vec<bool>,
    /// The plant's sampling time, s.
    #[serde(with = "flex_f64")]
    pub sample_time: f64,
    /// t_calc at the start, s.
    #[serde(with = "flex_f64")]
    pub t_calc: f64,
    /// Whether the server adapts t_calc to the measured latency.
    pub adapt: bool,
    /// 0 for the first file, then 1, 2 … for each rotation.
    pub part: u32,
    /// Who wrote it: `sacd <version>` or `sac record <version>`.
    pub recorder: String,
}

/// A state the session accepted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateRecord {
    /// Plant sequence number.
    pub seq: u64,
    /// Plant time, s.
    pub t: f64,
    /// The state.
    pub x: Vec<f64>,
    /// Hybrid location.
    pub q: u16,
    /// When it reached the recorder, ns since the Unix epoch.
    pub received_ns: u64,
}

/// An action the session published: every field of the [`ActionMsg`], and
/// when it went out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionRecord {
    /// `seq` of the state it answers.
    pub seq: u64,
    /// `t` of that state.
    #[serde(with = "flex_f64")]
    pub t0: f64,
    /// What the step produced.
    pub status: ActionStatus,
    /// The control (empty without one).
    #[serde(with = "flex_vec")]
    pub u: Vec<f64>,
    /// Window centre, plant s.
    #[serde(with = "flex_f64")]
    pub tau: f64,
    /// Window length, s.
    #[serde(with = "flex_f64")]
    pub lambda: f64,
    /// The application time eq. 17 chose, plant s (NaN: none). Absent in
    /// recordings from before protocol version 4: read as NaN.
    #[serde(with = "flex_f64", default = "nan")]
    pub tau_m: f64,
    /// Predicted cost without the action.
    #[serde(with = "flex_f64")]
    pub j_init: f64,
    /// Predicted cost with it.
    #[serde(with = "flex_f64")]
    pub j_pred: f64,
    /// Mode insertion gradient at τ.
    #[serde(with = "flex_f64")]
    pub dj_dlambda: f64,
    /// t_calc the step used, s.
    #[serde(with = "flex_f64")]
    pub t_calc: f64,
    /// Compute time of the step, µs.
    pub compute_us: u32,
    /// State arrival to action put on the server, µs (`None` in a client-side
    /// recording, which does not see the server's clock).
    #[serde(default)]
    pub latency_us: Option<f64>,
    /// When it was put (or, client side, received), ns since the Unix epoch.
    pub published_ns: u64,
}

impl ActionRecord {
    /// The record of `a`, put at `published_ns` after `latency_us`.
    pub fn of(a: &ActionMsg, latency_us: Option<f64>, published_ns: u64) -> Self {
        ActionRecord {
            seq: a.seq,
            t0: a.t0,
            status: a.status,
            u: a.u.clone(),
            tau: a.tau,
            lambda: a.lambda,
            tau_m: a.tau_m,
            j_init: a.j_init,
            j_pred: a.j_pred,
            dj_dlambda: a.dj_dlambda,
            t_calc: a.t_calc,
            compute_us: a.compute_us,
            latency_us,
            published_ns,
        }
    }

    /// The action message it records.
    pub fn to_action(&self) -> ActionMsg {
        ActionMsg {
            seq: self.seq,
            t0: self.t0,
            status: self.status,
            u: self.u.clone(),
            tau: self.tau,
            lambda: self.lambda,
            tau_m: self.tau_m,
            j_init: self.j_init,
            j_pred: self.j_pred,
            dj_dlambda: self.dj_dlambda,
            t_calc: self.t_calc,
            compute_us: self.compute_us,
        }
    }
}

fn nan() -> f64 {
    f64::NAN
}

/// An error the session reported, or a step that failed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorRecord {
    /// Its code.
    pub code: ErrorCode,
    /// Its message.
    pub message: String,
    /// The state's seq, when it is about one.
    #[serde(default)]
    pub seq: Option<u64>,
    /// The offending field, if any.
    #[serde(default)]
    pub field: Option<String>,
    /// A failed or interrupted step (as opposed to a rejected input).
    pub step: bool,
    /// ns since the Unix epoch.
    pub time_ns: u64,
}

impl ErrorRecord {
    /// The record of `e`.
    pub fn of(e: &ErrorReply, step: bool, time_ns: u64) -> Self {
        ErrorRecord {
            code: e.code,
            message: e.message.clone(),
            seq: e.seq,
            field: e.field.clone(),
            step,
            time_ns,
        }
    }
}

/// A parameter update as it took effect.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UpdateRecord {
    /// The overrides the client sent.
    pub overrides: Vec<Param>,
    /// All parameters in force after it.
    pub params: Vec<Param>,
    /// t_calc after it, s.
    #[serde(with = "flex_f64")]
    pub t_calc: f64,
    /// Whether t_calc adapts after it.
    pub adapt: bool,
    /// ns since the Unix epoch.
    pub time_ns: u64,
}

/// The last record: why the session (or its recording) ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndRecord {
    /// Why.
    pub reason: String,
    /// The session's counters at the end (server side).
    #[serde(default)]
    pub counters: Option<Counters>,
    /// Records dropped because the recorder fell behind.
    pub dropped: u64,
    /// ns since the Unix epoch.
    pub time_ns: u64,
}

/// Now, in ns since the Unix epoch (the recordings' time base).
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos().min(u64::MAX as u128) as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_json_and_names_its_title() {
        for t in TOPICS {
            let v: serde_json::Value =
                serde_json::from_str(t.schema).unwrap_or_else(|e| panic!("{}: schema is not JSON: {e}", t.name));
            assert_eq!(v["title"], t.schema_name, "{}", t.name);
            for r in v["required"].as_array().expect("required") {
                let k = r.as_str().expect("a name");
                assert!(
                    v["properties"].get(k).is_some(),
                    "{}: {k} required but not described",
                    t.name
                );
            }
        }
    }

    #[test]
    fn an_action_round_trips_bit_for_bit_through_json() {
        let a = ActionRecord {
            seq: 7,
            t0: 0.1 + 0.2,
            status: ActionStatus::Terminal,
            u: vec![-0.0, 1.0 / 3.0, f64::MIN_POSITIVE, 5e-324],
            tau: 1e300,
            lambda: 0.0,
            tau_m: 0.1 + 0.2 + 1e-3,
            j_init: f64::NAN,
            j_pred: f64::NAN,
            dj_dlambda: -1.234_567_890_123_456_7e-17,
            t_calc: 0.002,
            compute_us: 41,
            latency_us: Some(60.5),
            published_ns: u64::MAX,
        };
        let back: ActionRecord = serde_json::from_slice(&serde_json::to_vec(&a).unwrap()).unwrap();
        let bits = |r: &ActionRecord| {
            let mut v: Vec<u64> = r.u.iter().map(|x| x.to_bits()).collect();
            v.extend([r.t0, r.tau, r.lambda, r.tau_m, r.dj_dlambda, r.t_calc].map(f64::to_bits));
            v
        };
        assert_eq!(bits(&a), bits(&back));
        assert!(back.j_init.is_nan() && back.j_pred.is_nan());
        assert_eq!(back.published_ns, u64::MAX);
    }

    #[test]
    fn the_states_keys_match_their_schema() {
        let s = StateRecord {
            seq: 1,
            t: 0.5,
            x: vec![1.0, 2.0],
            q: 0,
            received_ns: 3,
        };
        let v = serde_json::to_value(&s).unwrap();
        let schema: serde_json::Value = serde_json::from_str(STATE.schema).unwrap();
        for k in v.as_object().unwrap().keys() {
            assert!(schema["properties"].get(k).is_some(), "{k} missing from the schema");
        }
    }
}
