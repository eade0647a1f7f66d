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

#[test]
fn every_preset_round_trips_through_its_flat_view() {
    // The parameters a create returns, sent back, must change nothing: once
    // `fields()` reported β with the time search off (sending it back turned
    // the search on), γ with a fixed α_d, terminal gains with no terminal
    // controller, and an empty `reference.samples` that replaced the reference.
    for m in sac_models::models() {
        for p in m.presets() {
            let mut back = p.clone();
            back.apply(&p.fields())
                .unwrap_or_else(|e| panic!("{}/{}: {e}", m.info.name, p.name));
            assert_eq!(
                back, p,
                "{}/{}: apply(fields()) changed the preset",
                m.info.name, p.name
            );
            // And from the model's default preset, as a client that names
            // only the model would send them.
            let mut from_default = m.default_preset();
            from_default.apply(&p.fields()).unwrap();
            assert_eq!(from_default.sac, p.sac, "{}/{} from the default", m.info.name, p.name);
            assert_eq!(from_default.terminal, p.terminal, "{}/{} terminal", m.info.name, p.name);
            assert_eq!(
                from_default.reference, p.reference,
                "{}/{} reference",
                m.info.name, p.name
            );
        }
    }
}
