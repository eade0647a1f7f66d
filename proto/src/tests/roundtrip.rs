//! Property tests: every message survives bincode bit for bit and JSON bit
//! for bit up to NaN payloads (JSON "nan" reads back as the canonical NaN).

use proptest::prelude::*;

use super::*;

/// Any float, with the special values over-represented and raw bit patterns
/// (signalling NaNs, negative NaNs, subnormals) included.
fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => any::<f64>(),
        2 => -1e6..1e6f64,
        1 => any::<u64>().prop_map(f64::from_bits),
        1 => prop_oneof![
            Just(f64::NAN),
            Just(-f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(-0.0),
            Just(f64::MIN_POSITIVE),
            Just(f64::MAX),
            Just(f64::MIN),
            Just(f64::EPSILON),
            Just(5e-324),
        ],
    ]
}

fn floats() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(float(), 0..12)
}

/// What a float becomes after JSON: NaNs lose payload and sign.
fn canon(x: f64) -> f64 {
    if x.is_nan() { f64::NAN } else { x }
}

fn canon_vec(v: &[f64]) -> Vec<f64> {
    v.iter().copied().map(canon).collect()
}

fn text() -> impl Strategy<Value = String> {
    prop_oneof![
        "[a-z0-9_.-]{0,16}",
        "\\PC{0,12}",
        // Escapes JSON must handle.
        Just("quote \" backslash \\ tab \t nl \n nul \u{0}".to_owned()),
    ]
}

fn value() -> impl Strategy<Value = Value> {
    prop_oneof![
        float().prop_map(Value::Num),
        floats().prop_map(Value::List),
        text().prop_map(Value::Text),
        any::<bool>().prop_map(Value::Bool),
    ]
}

/// The JSON image of a value: canonical NaNs, and texts spelling a
/// non-finite float read back as numbers (documented).
fn canon_value(v: &Value) -> Value {
    match v {
        Value::Num(x) => Value::Num(canon(*x)),
        Value::List(l) => Value::List(canon_vec(l)),
        Value::Text(t) if t == "inf" => Value::Num(f64::INFINITY),
        Value::Text(t) if t == "-inf" => Value::Num(f64::NEG_INFINITY),
        Value::Text(t) if t == "nan" => Value::Num(f64::NAN),
        other => other.clone(),
    }
}

fn param() -> impl Strategy<Value = Param> {
    ("[a-z]{1,8}(\\.[a-z_]{1,10})?", value()).prop_map(|(key, value)| Param { key, value })
}

fn params() -> impl Strategy<Value = Vec<Param>> {
    prop::collection::vec(param(), 0..6)
}

fn canon_params(p: &[Param]) -> Vec<Param> {
    p.iter()
        .map(|p| Param {
            key: p.key.clone(),
            value: canon_value(&p.value),
        })
        .collect()
}

fn state() -> impl Strategy<Value = StateMsg> {
    (any::<u64>(), float(), floats(), any::<u16>()).prop_map(|(seq, t, x, q)| StateMsg { seq, t, x, q })
}

fn status() -> impl Strategy<Value = ActionStatus> {
    prop_oneof![
        Just(ActionStatus::Applied),
        Just(ActionStatus::Deferred),
        Just(ActionStatus::NoImprovement),
        Just(ActionStatus::NoDescent),
        Just(ActionStatus::Terminal),
    ]
}

fn action() -> impl Strategy<Value = ActionMsg> {
    (
        (any::<u64>(), float(), status(), floats()),
        (
            float(),
            float(),
            float(),
            float(),
            float(),
            float(),
            float(),
            any::<u32>(),
        ),
    )
        .prop_map(
            |((seq, t0, status, u), (tau, lambda, tau_m, j_init, j_pred, dj_dlambda, t_calc, compute_us))| ActionMsg {
                seq,
                t0,
                status,
                u,
                tau,
                lambda,
                tau_m,
                j_init,
                j_pred,
                dj_dlambda,
                t_calc,
                compute_us,
            },
        )
}

fn create() -> impl Strategy<Value = CreateRequest> {
    (
        any::<u16>(),
        text(),
        proptest::option::of(text()),
        params(),
        proptest::option::of("[A-Za-z0-9_-]{1,64}"),
        proptest::option::of(any::<u32>()),
        proptest::option::of(prop_oneof![Just(Format::Bincode), Just(Format::Json)]),
        proptest::option::of(text()),
        proptest::option::of(any::<bool>()),
        proptest::option::of(prop_oneof![Just(Clock::Lockstep), Just(Clock::RealTime)]),
    )
        .prop_map(
            |(version, model, preset, overrides, client, lease_ms, action_format, model_text, record, clock)| {
                CreateRequest {
                    version,
                    model,
                    preset,
                    overrides,
                    client,
                    lease_ms,
                    action_format,
                    model_text,
                    record,
                    clock,
                }
            },
        )
}

fn control() -> impl Strategy<Value = ControlRequest> {
    prop_oneof![
        Just(ControlRequest::Close),
        params().prop_map(|overrides| ControlRequest::Update { overrides })
    ]
}

/// Bit-exact equality: the bincode images are equal (bincode copies every
/// float's 64 bits and is injective).
fn same_bits<T: serde::Serialize>(a: &T, b: &T) -> bool {
    encode(a, Format::Bincode) == encode(b, Format::Bincode)
}

/// Round trip through bincode; must be bit-exact.
fn via_bincode<T: serde::Serialize + serde::de::DeserializeOwned>(msg: &T) -> T {
    let bytes = encode(msg, Format::Bincode);
    // Decoding the same buffer through encode_into gives the same bytes.
    let mut buf = vec![0xAA; 3];
    encode_into(msg, Format::Bincode, &mut buf);
    assert_eq!(buf, bytes);
    decode(&bytes, Format::Bincode).expect("bincode round trip")
}

/// Round trip through JSON.
fn via_json<T: serde::Serialize + serde::de::DeserializeOwned>(msg: &T) -> T {
    let bytes = encode(msg, Format::Json);
    decode(&bytes, Format::Json).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&bytes)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn state_round_trips(s in state()) {
        prop_assert!(same_bits(&via_bincode(&s), &s));
        let expected = StateMsg { t: canon(s.t), x: canon_vec(&s.x), ..s.clone() };
        prop_assert!(same_bits(&via_json(&s), &expected));
        prop_assert_eq!(encode(&s, Format::Bincode).len(), 26 + 8 * s.x.len());
        // An untyped JSON state is recognised as JSON.
        prop_assert_eq!(format_for_encoding("zenoh/bytes", &encode(&s, Format::Json)), Ok(Format::Json));
    }

    #[test]
    fn action_round_trips(a in action()) {
        prop_assert!(same_bits(&via_bincode(&a), &a));
        let expected = ActionMsg {
            t0: canon(a.t0),
            u: canon_vec(&a.u),
            tau: canon(a.tau),
            lambda: canon(a.lambda),
            tau_m: canon(a.tau_m),
            j_init: canon(a.j_init),
            j_pred: canon(a.j_pred),
            dj_dlambda: canon(a.dj_dlambda),
            t_calc: canon(a.t_calc),
            ..a.clone()
        };
        prop_assert!(same_bits(&via_json(&a), &expected));
        prop_assert_eq!(encode(&a, Format::Bincode).len(), 88 + 8 * a.u.len());
    }

    #[test]
    fn value_round_trips(v in value()) {
        prop_assert!(same_bits(&via_bincode(&v), &v));
        prop_assert!(same_bits(&via_json(&v), &canon_value(&v)));
    }

    #[test]
    fn param_round_trips(p in param()) {
        prop_assert!(same_bits(&via_bincode(&p), &p));
        let expected = Param { key: p.key.clone(), value: canon_value(&p.value) };
        prop_assert!(same_bits(&via_json(&p), &expected));
    }

    #[test]
    fn create_request_round_trips(r in create()) {
        prop_assert!(same_bits(&via_bincode(&r), &r));
        let expected = CreateRequest { overrides: canon_params(&r.overrides), ..r.clone() };
        prop_assert!(same_bits(&via_json(&r), &expected));
    }

    #[test]
    fn control_request_round_trips(c in control()) {
        prop_assert!(same_bits(&via_bincode(&c), &c));
        let expected = match &c {
            ControlRequest::Update { overrides } => ControlRequest::Update { overrides: canon_params(overrides) },
            ControlRequest::Close => ControlRequest::Close,
        };
        prop_assert!(same_bits(&via_json(&c), &expected));
    }

    /// Decoding arbitrary bytes never panics, whatever the format.
    #[test]
    fn garbage_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let _ = decode::<StateMsg>(&bytes, Format::Bincode);
        let _ = decode::<ActionMsg>(&bytes, Format::Bincode);
        let _ = decode::<CreateRequest>(&bytes, Format::Json);
        let _ = decode::<ControlRequest>(&bytes, Format::Json);
        let _ = decode::<Value>(&bytes, Format::Bincode);
    }
}
