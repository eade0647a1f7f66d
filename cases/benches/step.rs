//! One SAC step per model against one bare nominal rollout over the same
//! horizon with the same integrator, measured in the same run.
//!
//! States come from each case's own closed loop (its SAC phase, before any LQR
//! catch), replayed in order through a controller with the terminal controller
//! off, so a step does the same work it does in the case. After criterion's
//! output a table prints the step / rollout ratio per model. Hybrid cases
//! replay each state with its location, so rollouts cross the same events.
//!
//! A third measurement, the step's first half alone (nominal prediction
//! with Jacobians, adjoint, u₂* at every node), splits the ratio in two:
//! what comes before τ and λ are chosen, and the time search plus the line
//! search's trials, also given per trial (the time search included, so a
//! model with one trial per step shows more than the trial's own cost).

use std::hint::black_box;

use criterion::{Criterion, criterion_group};
use sac_cases::replay::{Replay, STEP_CASES as CASES, replay};
use sac_core::{DynOutcome, StepStatus};

/// Per model, over its replayed states: line-search trials per step, and the
/// share of steps whose every trial was rejected (no improvement).
static SEARCH: std::sync::Mutex<Vec<(&str, f64, f64)>> = std::sync::Mutex::new(Vec::new());

fn search_profile(label: &'static str, r: &Replay) {
    let mut c = (r.fresh)();
    let mut out = DynOutcome::default();
    let (mut trials, mut rejected) = (0u64, 0u64);
    for (t, x, q) in &r.states {
        c.step(*t, x, *q, &mut out).unwrap();
        trials += u64::from(out.iterations);
        rejected += u64::from(out.status == StepStatus::NoImprovement);
    }
    let n = r.states.len().max(1) as f64;
    SEARCH
        .lock()
        .unwrap()
        .push((label, trials as f64 / n, rejected as f64 / n));
}

fn benches(c: &mut Criterion) {
    for (label, id, extra) in CASES {
        let mut r = replay(id, extra);
        search_profile(label, &r);
        let mut out = DynOutcome::default();
        let mut g = c.benchmark_group(label);
        let mut k = 0;
        g.bench_function("step", |b| {
            b.iter(|| {
                if k == r.states.len() {
                    k = 0;
                    r.controller = (r.fresh)();
                }
                let (t, x, q) = &r.states[k];
                r.controller.step(*t, x, *q, &mut out).unwrap();
                k += 1;
                black_box(out.j_pred)
            })
        });
        let mut probe = (r.fresh)();
        let mut k = 0;
        g.bench_function("rollout", |b| {
            b.iter(|| {
                let (t, x, q) = &r.states[k % r.states.len()];
                k += 1;
                black_box(probe.predict(*t, x, *q).unwrap())
            })
        });
        let mut k = 0;
        g.bench_function("sensitivity", |b| {
            b.iter(|| {
                let (t, x, q) = &r.states[k % r.states.len()];
                k += 1;
                black_box(probe.sensitivity(*t, x, *q).unwrap())
            })
        });
        g.finish();
    }
}

criterion_group!(step, benches);

fn mean_ns(group: &str, id: &str) -> Option<f64> {
    let dir =
        std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../target").into());
    let path = format!("{dir}/criterion/{group}/{id}/new/estimates.json");
    let text = std::fs::read_to_string(path).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["mean"]["point_estimate"].as_f64()
}

fn main() {
    step();
    Criterion::default().configure_from_args().final_summary();
    println!(
        "\n{:<11} {:>9} {:>11} {:>7} {:>15} {:>15} {:>12} {:>11} {:>13}",
        "model",
        "step us",
        "rollout us",
        "ratio",
        "before search",
        "search+trials",
        "trials/step",
        "per trial",
        "all rejected"
    );
    println!(
        "{:<11} {:>9} {:>11} {:>7} {:>15} {:>15} {:>12} {:>11} {:>13}",
        "", "", "", "", "(rollouts)", "(rollouts)", "", "(w/ search)", ""
    );
    let search = SEARCH.lock().unwrap().clone();
    for (label, _, _) in CASES {
        if let (Some(s), Some(r)) = (mean_ns(label, "step"), mean_ns(label, "rollout")) {
            let (trials, rejected) = search
                .iter()
                .find(|(l, _, _)| *l == label)
                .map_or((f64::NAN, f64::NAN), |(_, t, r)| (*t, *r));
            let before = mean_ns(label, "sensitivity").unwrap_or(f64::NAN);
            let after = (s - before) / r;
            println!(
                "{:<11} {:>9.2} {:>11.2} {:>7.2} {:>15.2} {:>15.2} {:>12.2} {:>11.2} {:>12.0}%",
                label,
                s * 1e-3,
                r * 1e-3,
                s / r,
                before / r,
                after,
                trials,
                after / trials,
                100.0 * rejected
            );
        }
    }
}
