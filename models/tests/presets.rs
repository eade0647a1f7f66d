//! The flat preset view of the extra running cost (`cost.penalty`): visible,
//! settable, and refused with the field when wrong.

use sac_models::{PresetError, Value, resolve};

fn build(model: &str, over: &[(&str, Value)]) -> Result<(), PresetError> {
    let over: Vec<(String, Value)> = over.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    let (entry, p) = resolve(model, None, &over)?;
    entry.controller(&p).map(|_| ())
}

fn field(e: PresetError) -> String {
    match e {
        PresetError::BadValue { key, .. } | PresetError::Dimension { key, .. } | PresetError::WrongType { key, .. } => {
            key
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_slip_default_shows_its_penalty_and_builds_with_or_without_it() {
    let (_, p) = resolve("slip", None, &[]).unwrap();
    assert_eq!(p.get("cost.penalty"), Some(Value::Text("terrain-clearance".into())));
    assert_eq!(p.get("cost.penalty_params"), Some(Value::List(vec![0.5, 1e4])));
    build("slip", &[]).unwrap();
    build("slip", &[("cost.penalty", Value::Text("none".into()))]).unwrap();
    build("slip", &[("cost.penalty_params", Value::List(vec![0.3, 100.0]))]).unwrap();
    let (_, cp) = resolve("cart-pendulum", None, &[]).unwrap();
    assert_eq!(cp.get("cost.penalty"), Some(Value::Text("none".into())));
}

#[test]
fn wrong_penalties_are_refused_with_the_field() {
    let text = |s: &str| Value::Text(s.into());
    let e = build("cart-pendulum", &[("cost.penalty", text("terrain-clearance"))]).unwrap_err();
    assert_eq!(field(e), "cost.penalty");
    let e = build("slip", &[("cost.penalty", text("nonsense"))]).unwrap_err();
    assert_eq!(field(e), "cost.penalty");
    let e = build("slip", &[("cost.penalty_params", Value::List(vec![0.5]))]).unwrap_err();
    assert_eq!(field(e), "cost.penalty_params");
    let e = build(
        "slip",
        &[("cost.penalty_params", Value::List(vec![0.5, f64::INFINITY]))],
    )
    .unwrap_err();
    assert_eq!(field(e), "cost.penalty_params");
    let e = build(
        "slip",
        &[
            ("cost.penalty", text("none")),
            ("cost.penalty_params", Value::List(vec![1.0])),
        ],
    )
    .unwrap_err();
    assert_eq!(field(e), "cost.penalty_params");
    let e = build("slip", &[("cost.penalty", Value::Num(1.0))]).unwrap_err();
    assert_eq!(field(e), "cost.penalty");
}
