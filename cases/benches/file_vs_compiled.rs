//! A SAC step on a model file's model against the same step on the compiled
//! model, measured in the same run: each case's own closed-loop states
//! (its SAC phase) replayed in order through both controllers. After
//! criterion's output a table prints file / compiled per model; then the
//! same ratio from alternating rounds of each (the median of their ratios,
//! which a shared machine's drifting speed does not skew as it does two
//! separate criterion runs); then the compile time (parse + derive; then the
//! whole load with every preset built) of every re-expressed built-in, and
//! for the default tiered bind the time until it can step (tapes) and until
//! its native code is in use.
//!
//! `cargo bench -p sac-cases --bench file_vs_compiled`; `-- alternating`
//! runs only the alternating rounds and the compile times.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

use criterion::{Criterion, criterion_group};
use sac_cases::{case, run_in_process};
use sac_core::{DynController, DynOutcome};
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

/// Rounds and steps per round of the alternating measurement.
const ROUNDS: usize = 21;
const ROUND_STEPS: usize = 200;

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
    let states = trace.sac_states(2000);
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

/// Steps `ctl` through `states[k..k + n]` (wrapping, with a fresh controller
/// at each wrap as the criterion loop does), returning the seconds taken.
fn run_steps(r: &Replay, ctl: &mut Box<dyn DynController>, k: &mut usize, n: usize) -> f64 {
    let mut out = DynOutcome::default();
    let t = Instant::now();
    for _ in 0..n {
        if *k == r.states.len() {
            *k = 0;
            *ctl = (r.fresh)();
        }
        let (t0, x, q) = &r.states[*k];
        let _ = ctl.step(*t0, x, *q, &mut out);
        black_box(out.j_pred);
        *k += 1;
    }
    t.elapsed().as_secs_f64()
}

/// The file model's step time over the compiled one's, robust to a machine
/// whose speed drifts (a shared VM): rounds of the same number of steps on
/// each, alternating, and the median of the rounds' ratios.
fn interleaved_ratio(replays: &[(&'static str, Replay)], label: &str, rounds: usize, steps: usize) -> Option<f64> {
    let a = &replays.iter().find(|(l, _)| *l == "compiled")?.1;
    let b = &replays.iter().find(|(l, _)| *l == label)?.1;
    let (mut ca, mut cb) = ((a.fresh)(), (b.fresh)());
    let (mut ka, mut kb) = (0, 0);
    // Warm both (caches, branch predictors, the first wrap).
    run_steps(a, &mut ca, &mut ka, steps);
    run_steps(b, &mut cb, &mut kb, steps);
    let mut ratios: Vec<f64> = (0..rounds)
        .map(|_| {
            let ta = run_steps(a, &mut ca, &mut ka, steps);
            let tb = run_steps(b, &mut cb, &mut kb, steps);
            tb / ta
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    Some(ratios[rounds / 2])
}

fn main() {
    steps();
    Criterion::default().configure_from_args().final_summary();
    // Alternating rounds: without a criterion filter, or with the filter
    // `alternating` (which no criterion benchmark matches, so only these
    // run). Another filter (`-- file-slip`) wants criterion's figures only.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    if filter.is_none() || filter.as_deref() == Some("alternating") {
        println!(
            "\nalternating rounds, file / compiled step time (median of {ROUNDS} rounds of {ROUND_STEPS} steps each):"
        );
        println!("{:<11} {:>8} {:>8}", "case", "tape", "jit");
        for id in CASES {
            let r = replays(id);
            let cell = |label: &str| {
                interleaved_ratio(&r, label, ROUNDS, ROUND_STEPS).map_or("-".to_string(), |v| format!("{v:.2}"))
            };
            println!("{id:<11} {:>8} {:>8}", cell("tape"), cell("jit"));
        }
    }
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
        "\n{:<22} {:>11} {:>13} {:>12} {:>15} {:>16} {:>12}",
        "model file", "compile ms", "bind tape ms", "bind jit ms", "tiered: ready", "native after ms", "load all ms"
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
        let (bt, bj, bti) = (bind(Backend::Tape), bind(Backend::Jit), bind(Backend::Tiered));
        // Tiered: from the bind's start until its native code is in use.
        let native = {
            let program = sac_modelfile::compile(text).unwrap();
            let e = sac_modelfile::load(text, Origin::BuiltIn).unwrap();
            let params = sac_modelfile::model::param_values(&program, &e.default_preset()).unwrap();
            best_ms(5, || {
                let b = sac_modelfile::model::Bound::with_backend(&program, &params, Backend::Tiered).unwrap();
                assert!(b.wait_native(std::time::Duration::from_secs(5)));
            })
        };
        let l = best_ms(5, || {
            black_box(sac_modelfile::load(text, Origin::BuiltIn).unwrap());
        });
        println!("{name:<22} {c:>11.2} {bt:>13.2} {bj:>12.2} {bti:>15.2} {native:>16.2} {l:>12.2}");
    }
}
