//! Golden encodings: a fixed StateMsg and ActionMsg against literal bytes and
//! JSON texts. docs/protocol.md prints the same bytes (checked in `docs.rs`).

use super::*;

/// bincode of [`golden_state`]: 58 bytes.
pub(crate) const STATE_BINCODE: [u8; 58] = [
    0x2a, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // seq = 42
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04, 0x40, // t = 2.5
    0x04, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // len(x) = 4
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xd0, 0x3f, // x[0] = 0.25
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe0, 0xbf, // x[1] = -0.5
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x08, 0x40, // x[2] = 3.0
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf8, 0x3f, // x[3] = 1.5
    0x00, 0x00, // q = 0
];

/// bincode of [`golden_action`]: 96 bytes.
pub(crate) const ACTION_BINCODE: [u8; 96] = [
    0x2a, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // seq = 42
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04, 0x40, // t0 = 2.5
    0x00, 0x00, 0x00, 0x00, // status = 0 (applied)
    0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // len(u) = 1
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0xc0, // u[0] = -3.5
    0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0x04, 0x40, // tau = 2.5625
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xb0, 0x3f, // lambda = 0.0625
    0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0x04, 0x40, // tau_m = 2.5625
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x29, 0x40, // j_init = 12.5
    0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0x27, 0x40, // j_pred = 11.75
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x38, 0xc0, // dj_dlambda = -24.0
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x90, 0x3f, // t_calc = 0.015625
    0x52, 0x03, 0x00, 0x00, // compute_us = 850
];

pub(crate) const STATE_JSON: &str = r#"{"seq":42,"t":2.5,"x":[0.25,-0.5,3.0,1.5],"q":0}"#;

pub(crate) const ACTION_JSON: &str = r#"{"seq":42,"t0":2.5,"status":"applied","u":[-3.5],"tau":2.5625,"lambda":0.0625,"tau_m":2.5625,"j_init":12.5,"j_pred":11.75,"dj_dlambda":-24.0,"t_calc":0.015625,"compute_us":850}"#;

pub(crate) const TERMINAL_JSON: &str = r#"{"seq":43,"t0":2.5625,"status":"terminal","u":[1.25],"tau":2.59375,"lambda":0.0625,"tau_m":"nan","j_init":"nan","j_pred":"nan","dj_dlambda":"nan","t_calc":0.015625,"compute_us":12}"#;

#[test]
fn state_bincode_is_golden() {
    let bytes = encode(&golden_state(), Format::Bincode);
    assert_eq!(bytes, STATE_BINCODE, "got {}", hex(&bytes));
    let back: StateMsg = decode(&STATE_BINCODE, Format::Bincode).unwrap();
    assert_eq!(back, golden_state());
}

#[test]
fn action_bincode_is_golden() {
    let bytes = encode(&golden_action(), Format::Bincode);
    assert_eq!(bytes, ACTION_BINCODE, "got {}", hex(&bytes));
    let back: ActionMsg = decode(&ACTION_BINCODE, Format::Bincode).unwrap();
    assert_eq!(back, golden_action());
    assert_eq!((back.start(), back.end()), (2.53125, 2.59375));
}

#[test]
fn state_json_is_golden() {
    assert_eq!(
        String::from_utf8(encode(&golden_state(), Format::Json)).unwrap(),
        STATE_JSON
    );
    assert_eq!(
        decode::<StateMsg>(STATE_JSON.as_bytes(), Format::Json).unwrap(),
        golden_state()
    );
}

#[test]
fn action_json_is_golden() {
    assert_eq!(
        String::from_utf8(encode(&golden_action(), Format::Json)).unwrap(),
        ACTION_JSON
    );
    assert_eq!(
        decode::<ActionMsg>(ACTION_JSON.as_bytes(), Format::Json).unwrap(),
        golden_action()
    );
}

#[test]
fn terminal_action_json_writes_nan_as_string() {
    assert_eq!(to_json_string(&terminal_action()), TERMINAL_JSON);
    let back: ActionMsg = decode(TERMINAL_JSON.as_bytes(), Format::Json).unwrap();
    assert!(back.j_init.is_nan() && back.j_pred.is_nan() && back.dj_dlambda.is_nan());
    assert_eq!(back.u, vec![1.25]);
}

#[test]
fn terminal_action_bincode_keeps_nan_bits() {
    let mut a = terminal_action();
    a.j_init = f64::from_bits(0xfff8_0000_dead_beef);
    let bytes = encode(&a, Format::Bincode);
    let back: ActionMsg = decode(&bytes, Format::Bincode).unwrap();
    assert_eq!(back.j_init.to_bits(), 0xfff8_0000_dead_beef);
    assert_eq!(back.j_pred.to_bits(), f64::NAN.to_bits());
}

#[test]
fn value_encodings() {
    let cases: [(Value, &str, &[u8]); 7] = [
        (Value::Num(1.5), "1.5", &[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xf8, 0x3f]),
        (
            Value::Num(f64::INFINITY),
            r#""inf""#,
            &[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xf0, 0x7f],
        ),
        (
            Value::Num(f64::NEG_INFINITY),
            r#""-inf""#,
            &[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xf0, 0xff],
        ),
        (
            Value::List(vec![1.0, f64::INFINITY]),
            r#"[1.0,"inf"]"#,
            &[
                1, 0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xf0, 0x3f, 0, 0, 0, 0, 0, 0, 0xf0, 0x7f,
            ],
        ),
        (
            Value::Text("box-qp".into()),
            r#""box-qp""#,
            &[2, 0, 0, 0, 6, 0, 0, 0, 0, 0, 0, 0, b'b', b'o', b'x', b'-', b'q', b'p'],
        ),
        (Value::Bool(true), "true", &[3, 0, 0, 0, 1]),
        (Value::List(vec![]), "[]", &[1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]),
    ];
    for (v, json, bin) in cases {
        assert_eq!(to_json_string(&v), json, "{v:?}");
        assert_eq!(decode::<Value>(json.as_bytes(), Format::Json).unwrap(), v);
        assert_eq!(encode(&v, Format::Bincode), bin, "{v:?}");
        assert_eq!(decode::<Value>(bin, Format::Bincode).unwrap(), v);
    }
    // NaN in JSON.
    assert_eq!(to_json_string(&Value::Num(f64::NAN)), r#""nan""#);
    assert!(matches!(decode::<Value>(br#""nan""#, Format::Json).unwrap(), Value::Num(x) if x.is_nan()));
    // Integers read as numbers.
    assert_eq!(decode::<Value>(b"3", Format::Json).unwrap(), Value::Num(3.0));
    assert_eq!(decode::<Value>(b"-3", Format::Json).unwrap(), Value::Num(-3.0));
    assert_eq!(
        decode::<Value>(b"[1, -2, 0.5]", Format::Json).unwrap(),
        Value::List(vec![1.0, -2.0, 0.5])
    );
    // The documented ambiguity: a text equal to "inf" comes back as a number.
    let t = Value::Text("inf".into());
    assert_eq!(
        decode::<Value>(&encode(&t, Format::Json), Format::Json).unwrap(),
        Value::Num(f64::INFINITY)
    );
    // ... but survives bincode.
    assert_eq!(
        decode::<Value>(&encode(&t, Format::Bincode), Format::Bincode).unwrap(),
        t
    );
    // Other shapes are refused.
    for bad in [
        &b"null"[..],
        b"{}",
        br#"["a"]"#,
        b"[[1]]",
        br#"[1,"Infinity"]"#,
        b"[true]",
    ] {
        assert!(
            decode::<Value>(bad, Format::Json).is_err(),
            "{}",
            String::from_utf8_lossy(bad)
        );
    }
}

#[test]
fn param_and_request_json() {
    let p = Param::new("cost.q", vec![1.0, 0.0]);
    assert_eq!(to_json_string(&p), r#"{"key":"cost.q","value":[1.0,0.0]}"#);
    assert_eq!(to_json_string(&ControlRequest::Close), r#""close""#);
    let up = ControlRequest::Update {
        overrides: vec![Param::new("sac.horizon", 2.0)],
    };
    assert_eq!(
        to_json_string(&up),
        r#"{"update":{"overrides":[{"key":"sac.horizon","value":2.0}]}}"#
    );
    let req = CreateRequest::new("cart-pendulum");
    assert_eq!(
        to_json_string(&req),
        r#"{"version":4,"model":"cart-pendulum","preset":null,"overrides":[],"client":null,"lease_ms":null,"action_format":null,"model_text":null,"record":null,"clock":null}"#
    );
    // Optional fields may be left out.
    let min: CreateRequest = decode(br#"{"version":4,"model":"cart-pendulum"}"#, Format::Json).unwrap();
    assert_eq!(min, req);
    // The clock's names.
    let lock: CreateRequest = decode(br#"{"version":4,"model":"m","clock":"lockstep"}"#, Format::Json).unwrap();
    assert_eq!(lock.clock, Some(Clock::Lockstep));
    let rt: CreateRequest = decode(br#"{"version":4,"model":"m","clock":"real_time"}"#, Format::Json).unwrap();
    assert_eq!(rt.clock, Some(Clock::RealTime));
    assert!(decode::<CreateRequest>(br#"{"version":4,"model":"m","clock":"wall"}"#, Format::Json).is_err());
    // Required ones may not.
    assert!(decode::<CreateRequest>(br#"{"model":"cart-pendulum"}"#, Format::Json).is_err());
    assert!(decode::<CreateRequest>(br#"{"version":1}"#, Format::Json).is_err());
}

#[test]
fn enums_json_names_and_codes() {
    for (s, name) in [
        (ActionStatus::Applied, "applied"),
        (ActionStatus::Deferred, "deferred"),
        (ActionStatus::NoImprovement, "no_improvement"),
        (ActionStatus::NoDescent, "no_descent"),
        (ActionStatus::Terminal, "terminal"),
    ] {
        assert_eq!(s.name(), name);
        assert_eq!(to_json_string(&s), format!("\"{name}\""));
        assert_eq!(encode(&s, Format::Bincode), (s as u32).to_le_bytes());
    }
    for (i, c) in ErrorCode::ALL.iter().enumerate() {
        assert_eq!(c.code() as usize, i + 1);
        assert_eq!(ErrorCode::from_code(c.code()), Some(*c));
        assert_eq!(to_json_string(c), format!("\"{}\"", c.name()));
        assert_eq!(
            decode::<ErrorCode>(format!("\"{}\"", c.name()).as_bytes(), Format::Json).unwrap(),
            *c
        );
    }
    assert_eq!(ErrorCode::from_code(0), None);
    assert_eq!(ErrorCode::from_code(21), None);
    assert_eq!(ErrorCode::BadModel.code(), 19);
    assert_eq!(ErrorCode::ModelExists.code(), 20);
    assert_eq!(ErrorCode::OverBudget.code(), 18);
    assert_eq!(ErrorCode::Timeout.code(), 17);
    assert_eq!(ErrorCode::NonFinite.name(), "non_finite");
    assert_eq!(to_json_string(&Format::Bincode), r#""bincode""#);
    assert_eq!(to_json_string(&Format::Json), r#""json""#);
    let e = ErrorReply::new(ErrorCode::OutOfOrder, "seq 7 after 9").with_seq(7);
    assert_eq!(
        to_json_string(&e),
        r#"{"code":"out_of_order","message":"seq 7 after 9","seq":7,"field":null}"#
    );
    assert_eq!(e.to_string(), "out_of_order: seq 7 after 9 (seq 7)");
}

#[test]
fn model_bounds_may_be_infinite() {
    let c = ControlInfo {
        name: "force".into(),
        unit: "N".into(),
        min: f64::NEG_INFINITY,
        max: f64::INFINITY,
    };
    let json = to_json_string(&c);
    assert_eq!(json, r#"{"name":"force","unit":"N","min":"-inf","max":"inf"}"#);
    assert_eq!(decode::<ControlInfo>(json.as_bytes(), Format::Json).unwrap(), c);
}
