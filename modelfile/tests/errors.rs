//! Bad model files: each kind of mistake is a typed error naming its place,
//! never a panic; an expression that is NaN at some state is a step error,
//! and the controller works again at the next good state.

use sac_modelfile::{ModelError, load};
use sac_models::Origin;

const GOOD: &str = r#"{
  name: "m",
  states: [{ name: "theta", angle: true }, { name: "omega" }],
  controls: [{ name: "tau", min: -1, max: 1 }],
  params: [{ name: "g", default: 9.81 }],
  defs: { s: "sin(theta)" },
  dynamics: { f: ["omega", "g * s + tau"] },
  presets: [{ name: "p", x0: [3, 0] }],
}"#;

fn err(text: &str) -> ModelError {
    match load(text, Origin::Inline) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e,
    }
}

fn with(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "{from}");
    GOOD.replacen(from, to, 1)
}

#[test]
fn the_good_file_loads() {
    load(GOOD, Origin::Inline).unwrap();
}

#[test]
fn a_json5_syntax_error_names_line_and_column() {
    let e = err(&with(
        r#"params: [{ name: "g", default: 9.81 }],"#,
        r#"params: [{ name: "g", default: 9.81 ],"#,
    ));
    assert_eq!(e.code(), "syntax", "{e}");
    let pos = e.at().and_then(|a| a.pos).unwrap_or_else(|| panic!("no position: {e}"));
    assert_eq!(pos.line, 5, "{e}");
    assert!(e.to_string().contains("line 5"), "{e}");
}

#[test]
fn an_expression_syntax_error_names_its_field_line_and_column() {
    let e = err(&with(r#""g * s + tau""#, r#""g * s + * tau""#));
    assert_eq!(e.code(), "syntax");
    let at = e.at().unwrap();
    assert_eq!(at.path, "dynamics.f[1]");
    let pos = at.pos.unwrap();
    assert_eq!(pos.line, 7, "{e}");
    // The column of the second `*` in the file.
    let line = with(r#""g * s + tau""#, r#""g * s + * tau""#)
        .lines()
        .nth(6)
        .unwrap()
        .to_string();
    assert_eq!(pos.column, line.find("* tau").unwrap() + 1, "{e}");
}

#[test]
fn an_unknown_name_suggests_the_nearest() {
    let e = err(&with(r#""g * s + tau""#, r#""g * sin(thetta) + tau""#));
    match &e {
        ModelError::UnknownSymbol { name, nearest, .. } => {
            assert_eq!(name, "thetta");
            assert_eq!(nearest.as_deref(), Some("theta"));
        }
        other => panic!("{other}"),
    }
    assert!(e.to_string().contains("did you mean \"theta\""), "{e}");
    let e = err(&with(r#""g * s + tau""#, r#""g * sinn(theta) + tau""#));
    assert_eq!(e.code(), "unknown_symbol");
    assert!(e.to_string().contains("sin()"), "{e}");
    let e = err(&with(r#"x0: [3, 0]"#, r#"x0: [3, 0], q0: "nowhere""#));
    assert_eq!(e.code(), "unknown_symbol", "{e}");
    let e = err(&with(r#"{ name: "p", x0: [3, 0] }"#, r#"{ name: "p", base: "nope" }"#));
    assert_eq!(e.code(), "unknown_symbol", "{e}");
}

#[test]
fn wrong_counts_are_refused() {
    for (from, to) in [
        (r#"f: ["omega", "g * s + tau"]"#, r#"f: ["omega"]"#),
        (
            r#"f: ["omega", "g * s + tau"]"#,
            r#"g: ["omega", "g * s"], h: [["0"], ["1", "2"]]"#,
        ),
        (r#""g * s + tau""#, r#""atan2(theta) + tau""#),
        (
            r#"states: [{ name: "theta", angle: true }, { name: "omega" }],"#,
            "states: [],",
        ),
        (r#"presets: [{ name: "p", x0: [3, 0] }],"#, "presets: [],"),
    ] {
        let e = err(&with(from, to));
        assert_eq!(e.code(), "count", "{to}: {e}");
    }
}

#[test]
fn duplicates_are_refused() {
    for (from, to) in [
        (r#"{ name: "omega" }"#, r#"{ name: "theta" }"#),
        (
            r#"defs: { s: "sin(theta)" },"#,
            r#"defs: { s: "sin(theta)", s: "cos(theta)" },"#,
        ),
        (r#"defs: { s: "sin(theta)" },"#, r#"defs: { g: "sin(theta)", s: "1" },"#),
        (
            r#"presets: [{ name: "p", x0: [3, 0] }],"#,
            r#"presets: [{ name: "p" }, { name: "p" }],"#,
        ),
    ] {
        let e = err(&with(from, to));
        assert!(matches!(e.code(), "duplicate" | "schema"), "{to}: {e}");
        assert!(
            e.to_string().contains("more than once") || e.to_string().contains("duplicate"),
            "{e}"
        );
    }
}

#[test]
fn cycles_are_refused_with_the_circle() {
    let e = err(&with(
        r#"defs: { s: "sin(theta)" },"#,
        r#"defs: { s: "sin(theta) + a", a: "b", b: "s" },"#,
    ));
    match &e {
        ModelError::Cycle { cycle, .. } => {
            assert_eq!(cycle.len(), 4, "{cycle:?}");
            assert_eq!(cycle.first(), cycle.last());
        }
        other => panic!("{other}"),
    }
    let e = err(&with(
        r#"defs: { s: "sin(theta)" },"#,
        r#"functions: { f: { args: ["x"], expr: "g(x)" }, g: { args: ["x"], expr: "f(x) + 1" } }, defs: { s: "f(theta)" },"#,
    ));
    assert_eq!(e.code(), "cycle", "{e}");
}

#[test]
fn a_control_that_does_not_enter_affinely_is_refused_naming_state_and_control() {
    let e = err(&with(r#""g * s + tau""#, r#""g * s + tau * abs(tau)""#));
    assert_eq!(e.code(), "not_affine");
    let text = e.to_string();
    assert!(
        text.contains("\"omega\"") && text.contains("\"tau\"") && text.contains("g(x) + h(x) u"),
        "{text}"
    );
    for (from, to) in [
        (r#""g * s + tau""#, r#""g * sin(tau) + tau""#),
        (r#""g * s + tau""#, r#""max(tau, 0)""#),
        (
            r#"f: ["omega", "g * s + tau"]"#,
            r#"g: ["omega", "tau"], h: [["0"], ["1"]]"#,
        ),
        (
            r#"f: ["omega", "g * s + tau"]"#,
            r#"g: ["omega", "0"], h: [["0"], ["tau"]]"#,
        ),
    ] {
        assert_eq!(err(&with(from, to)).code(), "not_affine", "{to}");
    }
    // Affine with state-dependent gain and a control inside a definition is fine.
    load(
        &with(r#""g * s + tau""#, r#""g * s + cos(theta) * tau / 2""#),
        Origin::Inline,
    )
    .unwrap();
}

#[test]
fn size_limits_are_typed_errors() {
    // Too many states.
    let states: Vec<String> = (0..13).map(|i| format!("{{ name: \"x{i}\" }}")).collect();
    let text = format!(
        r#"{{ name: "big", states: [{}], controls: [{{ name: "u", min: -1, max: 1 }}], dynamics: {{ f: [{}] }}, presets: [{{ name: "p" }}] }}"#,
        states.join(", "),
        vec!["\"u\""; 13].join(", ")
    );
    assert_eq!(err(&text).code(), "too_large");
    // A file over the byte limit.
    let huge = format!("{GOOD}\n//{}", "x".repeat(sac_modelfile::compile::MAX_FILE_BYTES));
    assert_eq!(err(&huge).code(), "too_large");
    // Functions that double at each level: 2^40 leaves if inlined naively.
    let mut funcs = vec![r#"f0: { args: ["x"], expr: "x + 1" }"#.to_string()];
    for i in 1..=40 {
        funcs.push(format!(
            r#"f{i}: {{ args: ["x"], expr: "f{}(x) * f{}(x + 1)" }}"#,
            i - 1,
            i - 1
        ));
    }
    let text = with(
        r#"defs: { s: "sin(theta)" },"#,
        &format!(r#"functions: {{ {} }}, defs: {{ s: "f40(theta)" }},"#, funcs.join(", ")),
    );
    let e = err(&text);
    assert_eq!(e.code(), "too_large", "{e}");
    // A deep expression.
    let deep = format!("{}theta{}", "sin(".repeat(100), ")".repeat(100));
    assert_eq!(err(&with(r#""sin(theta)""#, &format!("\"{deep}\""))).code(), "syntax");
}

#[test]
fn values_that_are_not_allowed_are_refused() {
    for (from, to) in [
        (r#"min: -1, max: 1"#, r#"min: 0.5, max: 1"#),
        (r#"min: -1, max: 1"#, r#"min: -1, max: -1"#),
        (r#"{ name: "omega" }"#, r#"{ name: "sin" }"#),
        (r#"{ name: "omega" }"#, r#"{ name: "t" }"#),
        (r#"{ name: "omega" }"#, r#"{ name: "2x" }"#),
        (r#"name: "m","#, r#"name: "has space","#),
    ] {
        let e = err(&with(from, to));
        assert!(matches!(e.code(), "invalid" | "duplicate"), "{to}: {e}");
    }
}

#[test]
fn a_preset_that_does_not_build_names_its_field() {
    for (to, field) in [
        (r#"{ name: "p", x0: [3, 0, 1] }"#, "x0"),
        (r#"{ name: "p", "sac.nope": 1 }"#, "sac.nope"),
        (r#"{ name: "p", cost: { r: [-1] } }"#, "R"),
        (r#"{ name: "p", "params.g": "heavy" }"#, "params.g"),
        (r#"{ name: "p", "cost.penalty": "none-such" }"#, "cost.penalty"),
    ] {
        let e = err(&with(r#"{ name: "p", x0: [3, 0] }"#, to));
        assert_eq!(e.code(), "preset", "{to}: {e}");
        assert!(e.to_string().contains(field), "{to}: {e}");
    }
    // No LQR gain where the control has no authority (h = 0 at the goal, theta = pi/2).
    let text = with(r#""g * s + tau""#, r#""tau * cos(theta)""#).replace(
        r#"{ name: "p", x0: [3, 0] }"#,
        r#"{ name: "p", terminal: { gain: "lqr", enter: [1, 1], exit: [2, 2] }, goal: [1.5707963267948966, 0] }"#,
    );
    let e = err(&text);
    assert_eq!(e.code(), "preset", "{e}");
    assert!(e.to_string().contains("terminal.gain"), "{e}");
}

#[test]
fn a_nan_at_some_state_is_a_step_error_and_the_next_good_state_steps() {
    // 1 / theta: infinite at theta = 0.
    let text = with(r#""g * s + tau""#, r#""g / theta + tau""#);
    let e = load(&text, Origin::Inline).unwrap();
    let p = e.default_preset();
    let mut c = e.controller(&p).unwrap();
    let mut out = sac_core::DynOutcome::default();
    let bad = c.step(0.0, &[0.0, 0.0], 0, &mut out);
    assert!(
        bad.is_err(),
        "a non-finite prediction must be an error, got {:?}",
        out.status
    );
    c.step(0.01, &[3.0, 0.0], 0, &mut out)
        .expect("the next good state steps");
    assert!(out.j_init.is_finite());
}

#[test]
fn every_example_file_agrees_with_finite_differences() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/models");
    let mut n = 0;
    for f in std::fs::read_dir(dir).unwrap() {
        let path = f.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let report = sac_modelfile::check::check(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(report.fd_max_rel < 1e-5, "{}: {}", path.display(), report.fd_max_rel);
        n += 1;
    }
    for (name, text) in sac_modelfile::BUILTIN_FILES {
        let report = sac_modelfile::check::check(text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(report.fd_max_rel < 1e-5, "{name}: {}", report.fd_max_rel);
    }
    assert!(n >= 4);
}

mod never_panics {
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

        /// Any text: an error or a model, never a panic.
        #[test]
        fn arbitrary_text(s in "\\PC{0,300}") {
            let _ = sac_modelfile::load(&s, sac_models::Origin::Inline);
        }

        /// The good file with one byte range replaced by noise.
        #[test]
        fn mutated_files(at in 0usize..400, len in 0usize..20, noise in "[ -~]{0,20}") {
            let g = super::GOOD;
            let at = at.min(g.len());
            let end = (at + len).min(g.len());
            if g.is_char_boundary(at) && g.is_char_boundary(end) {
                let text = format!("{}{}{}", &g[..at], noise, &g[end..]);
                let _ = sac_modelfile::load(&text, sac_models::Origin::Inline);
            }
        }

        /// Random expressions in the dynamics.
        #[test]
        fn random_expressions(e in "[a-z0-9+*/^()., -]{1,60}") {
            let text = super::GOOD.replacen("g * s + tau", &e.replace('"', ""), 1);
            let _ = sac_modelfile::load(&text, sac_models::Origin::Inline);
        }
    }
}

#[test]
fn a_control_in_a_comparison_sign_or_condition_is_not_affine() {
    for f in [
        "g * s + (tau > 0)",
        "g * s + sign(tau)",
        "g * s + if(tau, 1, 0)",
        "g * s + tau * (tau < 1)",
    ] {
        let e = err(&with(r#""g * s + tau""#, &format!("\"{f}\"")));
        assert_eq!(e.code(), "not_affine", "{f}: {e}");
    }
    // A comparison of the state alone is fine (a piecewise drift).
    load(
        &with(r#""g * s + tau""#, r#""g * s * (theta > 0) + tau""#),
        Origin::Inline,
    )
    .unwrap();
}

#[test]
fn a_parameter_exponent_has_a_finite_derivative_at_zero() {
    let text = with(r#""g * s + tau""#, r#""pow(theta, g) + tau""#).replace("default: 9.81", "default: 2");
    let e = load(&text, Origin::Inline).unwrap();
    let m = e.model(&e.default_preset()).unwrap();
    let j = m.jacobian(0.0, 0, &[0.0, 0.0], &[0.0]);
    assert!(j.iter().all(|v| v.is_finite()), "{j:?}");
    let j = m.jacobian(0.0, 0, &[1.5, 0.0], &[0.0]);
    assert!((j[1] - 3.0).abs() < 1e-12, "d/dtheta theta^2 at 1.5 = {}", j[1]);
}

#[test]
fn a_preset_based_on_an_lqr_preset_can_turn_the_terminal_off() {
    let text = with(
        r#"presets: [{ name: "p", x0: [3, 0] }],"#,
        r#"presets: [{ name: "lqr", cost: { q: [10, 1] }, terminal: { gain: "lqr", enter: [0.1, 1], exit: [0.2, 2] } }, { name: "off", base: "lqr", terminal: false }],"#,
    )
    .replace(r#"{ name: "theta", angle: true }"#, r#"{ name: "theta" }"#);
    let e = load(&text, Origin::Inline).unwrap();
    let lqr = e.preset("lqr").unwrap();
    let gain = &lqr.terminal.as_ref().unwrap().gain;
    assert_eq!(gain.len(), 2);
    assert!(
        gain[0] > 0.0,
        "an upright pendulum's LQR gain pushes against the fall: {gain:?}"
    );
    assert!(e.preset("off").unwrap().terminal.is_none());
}

#[test]
fn a_guard_has_at_most_sixteen_branches() {
    let branches: Vec<&str> = vec![r#"{ when: "theta - 100", to: "a" }"#; 17];
    let text = format!(
        r#"{{ name: "b", states: [{{ name: "theta" }}], controls: [{{ name: "u", min: -1, max: 1 }}],
            locations: [{{ name: "a", dynamics: {{ f: ["u"] }}, guards: [{{ guard: "theta", to: "a", branches: [{}] }}] }}],
            presets: [{{ name: "p", x0: [1] }}] }}"#,
        branches.join(", ")
    );
    assert_eq!(err(&text).code(), "too_large");
}

#[test]
fn the_fuzz_corpus_replays_without_a_panic() {
    // fuzz/run.sh fuzzes the same call (fuzz_targets/model_file.rs) on nightly;
    // its kept corpus is replayed here so CI covers it without nightly.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../fuzz/corpus/model_file");
    let mut n = 0;
    for f in std::fs::read_dir(dir).unwrap() {
        let bytes = std::fs::read(f.unwrap().path()).unwrap();
        let _ = load(&String::from_utf8_lossy(&bytes), Origin::Inline);
        n += 1;
    }
    assert!(n >= 4, "{n} corpus files");
}
