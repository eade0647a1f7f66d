//! A SAC step on a model file's model against the same step on the compiled
//! model, measured in the same run: each case's own closed-loop states
//! (its SAC phase) replayed in order through both controllers. After
//! criterion's output a table prints file / compiled per model, and the
//! compile time (parse + derive; then the whole load with every preset built)
//! of every re-expressed built-in.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

use criterion::{Criterion, criterion_group};
use sac_cases::{case, run_in_process};
use sac_core::{DynController, DynOutcome, StepStatus};
use sac_modelfile::eval::Backend;
use sac_models::{ModelEntry, Origin, Value};

const CASES: [&str; 10] = [
    "cp-10hz",
    "cp-1khz",
    "pendubot",
    "acrobot",
    "diff-drive",
    "ball-up",
    "ball-down",
    "slip",
    "walker",
    "cp-740",
];

struct Replay {
    states: Vec<(f64, Vec<f64>, u16)>,
    fresh: Box<dyn Fn() -> Box<dyn DynController>>,
}

fn file_of(model: &str, backend: Backend) -> Arc<ModelEntry> {
    let (_, text) = sac_modelfile::BUILTIN_FILES.iter().find(|(n, _)| *n == model).unwrap();
    Arc::new(sac_modelfile::load_with(text, Origin::BuiltIn, backend).unwrap())
}

/// The backends a file model can run on in this build.
fn backends() -> Vec<(&'static str, Backend)> {
    let mut b = vec![("tape", Backend::Tape)];
    if sac_modelfile::eval::JIT_AVAILABLE {
        b.push(("jit", Backend::Jit));
    }
    b
}

fn replays(id: &str) -> Vec<(&'static str, Replay)> {
    let c = if id == "cp-740" {
        case::ic_case(6, 20)
    } else {
        case(id).unwrap()
    };
    let trace = run_in_process(&c.setup()).unwrap();
    let states: Vec<(f64, Vec<f64>, u16)> = trace
        .steps
        .iter()
        .filter(|s| s.status != StepStatus::Terminal)
        .take(2000)
        .map(|s| (s.t0, s.x.clone(), s.q))
        .collect();
    let mut overrides = c.overrides.clone();
    overrides.push(("terminal".into(), Value::Bool(false)));
    let compiled = Arc::new(sac_models::model(c.model).unwrap().clone());
    let make = |e: Arc<ModelEntry>| {
        let p = e.resolve(Some(c.preset), &overrides).unwrap();
        Replay {
            states: states.clone(),
            fresh: Box::new(move || e.controller(&p).unwrap()),
        }
    };
    let mut out = vec![("compiled", make(compiled))];
    for (label, b) in backends() {
        out.push((label, make(file_of(c.model, b))));
    }
    out
}

fn bench_steps(c: &mut Criterion) {
    for id in CASES {
        let mut g = c.benchmark_group(format!("file-{id}"));
        for (label, r) in replays(id) {
            let mut ctl = (r.fresh)();
            let mut out = DynOutcome::default();
            let mut k = 0;
            g.bench_function(label, |bch| {
                bch.iter(|| {
                    if k == r.states.len() {
                        k = 0;
                        ctl = (r.fresh)();
                    }
                    let (t, x, q) = &r.states[k];
                    // A file step may differ in the last bits: never unwrap a
                    // step error the compiled model would not have had.
                    let _ = ctl.step(*t, x, *q, &mut out);
                    k += 1;
                    black_box(out.j_pred)
                })
            });
        }
        g.finish();
    }
}

criterion_group!(steps, bench_steps);

fn mean_ns(group: &str, id: &str) -> Option<f64> {
    let dir =
        std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../target").into());
    let path = format!("{dir}/criterion/{group}/{id}/new/estimates.json");
    let text = std::fs::read_to_string(path).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["mean"]["point_estimate"].as_f64()
}

/// The best of `n` runs of `f`, in ms.
fn best_ms(n: usize, mut f: impl FnMut()) -> f64 {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    steps();
    Criterion::default().configure_from_args().final_summary();
    println!(
        "\n{:<11} {:>12} {:>12} {:>8} {:>12} {:>8}",
        "case", "compiled us", "tape us", "ratio", "jit us", "ratio"
    );
    for id in CASES {
        let g = format!("file-{id}");
        let Some(a) = mean_ns(&g, "compiled") else { continue };
        let cell = |label: &str| match mean_ns(&g, label) {
            Some(v) if sac_modelfile::eval::JIT_AVAILABLE || label == "tape" => {
                (format!("{:.2}", v * 1e-3), format!("{:.2}", v / a))
            }
            _ => ("-".to_string(), "-".to_string()),
        };
        let (t, tr) = cell("tape");
        let (j, jr) = cell("jit");
        println!("{id:<11} {:>12.2} {t:>12} {tr:>8} {j:>12} {jr:>8}", a * 1e-3);
    }
    println!(
        "\n{:<22} {:>12} {:>14} {:>14} {:>20}",
        "model file", "compile ms", "bind tape ms", "bind jit ms", "load (all presets) ms"
    );
    for (name, text) in sac_modelfile::BUILTIN_FILES {
        // Parse, resolve, derive.
        let c = best_ms(20, || {
            black_box(sac_modelfile::compile(text).unwrap());
        });
        // One preset's parameters folded in and its programs built (what a
        // session create costs on top of the compile).
        let bind = |b: Backend| {
            let program = sac_modelfile::compile(text).unwrap();
            let e = sac_modelfile::load(text, Origin::BuiltIn).unwrap();
            let params = sac_modelfile::model::param_values(&program, &e.default_preset()).unwrap();
            // Fresh each time (a session create with new parameter values;
            // the same values again come from the program's cache).
            best_ms(10, || {
                black_box(sac_modelfile::model::Bound::with_backend(&program, &params, b).unwrap());
            })
        };
        let (bt, bj) = (bind(Backend::Tape), bind(Backend::Jit));
        let l = best_ms(5, || {
            black_box(sac_modelfile::load(text, Origin::BuiltIn).unwrap());
        });
        println!("{name:<22} {c:>12.2} {bt:>14.2} {bj:>14.2} {l:>20.2}");
    }
}
