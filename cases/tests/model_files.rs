//! The example model files (examples/models) control their plants in
//! process, each preset judged by what it is for; and the built-ins
//! re-expressed as files (models/files) run their paper cases with the same
//! verdict and cost as the compiled models.

use std::sync::Arc;

use sac_cases::{Setup, Trace, run_in_process};
use sac_core::wrap_angle;
use sac_models::{Metric, ModelEntry, Origin};

fn example(name: &str) -> Arc<ModelEntry> {
    let path = format!("{}/../examples/models/{name}.json5", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    Arc::new(sac_modelfile::load(&text, Origin::File(path.clone())).unwrap_or_else(|e| panic!("{path}: {e}")))
}

fn run(entry: &Arc<ModelEntry>, preset: &str, duration: f64) -> Trace {
    let preset = entry.preset(preset).unwrap();
    let setup = Setup {
        entry: entry.clone(),
        plant: preset.clone(),
        preset,
        metric: Metric::default(),
        duration,
    };
    run_in_process(&setup).unwrap()
}

/// The first time from which `ok` holds to the end of the run.
fn held_from(trace: &Trace, ok: impl Fn(&[f64]) -> bool) -> Option<f64> {
    let mut from = None;
    for s in &trace.plant {
        if ok(&s.x) {
            from.get_or_insert(s.t);
        } else {
            from = None;
        }
    }
    from
}

fn max_abs(trace: &Trace, i: usize) -> f64 {
    trace.plant.iter().map(|s| s.x[i].abs()).fold(0.0, f64::max)
}

#[test]
fn the_pendulum_swings_up_within_its_torque_limit_and_balances() {
    let e = example("pendulum");
    let t = run(&e, "swing-up", 12.0);
    let held = held_from(&t, |x| wrap_angle(x[0]).abs() < 0.1);
    let u_max = t.plant.iter().map(|s| s.u[0].abs()).fold(0.0, f64::max);
    println!(
        "pendulum swing-up: balanced from {held:?} s, |tau| <= {u_max:.3}, cost {:.2}",
        t.metric
    );
    assert!(held.is_some_and(|h| h < 10.0), "balanced from {held:?}");
    assert!(u_max <= 2.0 + 1e-12, "torque {u_max}");
    let b = run(&e, "balance", 5.0);
    let held = held_from(&b, |x| wrap_angle(x[0]).abs() < 0.02);
    println!("pendulum balance: within 0.02 rad from {held:?} s");
    assert!(held.is_some_and(|h| h < 3.0), "balanced from {held:?}");
}

#[test]
fn the_cart_pole_swings_up_and_stays_on_its_track() {
    let e = example("cart-pole");
    let t = run(&e, "swing-up", 10.0);
    let held = held_from(&t, |x| wrap_angle(x[2]).abs() < 0.1);
    let track = max_abs(&t, 0);
    println!(
        "cart-pole swing-up: balanced from {held:?} s, |x| <= {track:.2} m, cost {:.2}",
        t.metric
    );
    assert!(held.is_some_and(|h| h < 5.0), "balanced from {held:?}");
    assert!(track < 2.5, "the cart left the track: {track}");
}

#[test]
fn the_planar_quadrotor_reaches_its_goal_and_recovers_from_a_roll() {
    let e = example("planar-quadrotor");
    let t = run(&e, "reach", 6.0);
    let last = &t.plant.last().unwrap().x;
    let err = ((last[0] - 1.0).powi(2) + (last[1] - 1.0).powi(2)).sqrt();
    println!("quadrotor reach: final position error {err:.4} m, final state {last:?}");
    assert!(err < 0.05, "{last:?}");
    let r = run(&e, "recover", 6.0);
    let last = &r.plant.last().unwrap().x;
    let held = held_from(&r, |x| wrap_angle(x[2]).abs() < 0.05);
    println!("quadrotor recover: level from {held:?} s, final state {last:?}");
    assert!(held.is_some_and(|h| h < 4.0), "level from {held:?}");
    assert!(last[0].abs() < 0.1 && last[1].abs() < 0.1, "{last:?}");
}

#[test]
fn the_hopper_pumps_its_hops_to_the_target_height() {
    let e = example("hopper");
    let t = run(&e, "hop", 10.0);
    // Apexes: flight samples where z_dot changes sign from + to -.
    let mut apexes = Vec::new();
    for w in t.plant.windows(2) {
        if w[0].q == 0 && w[1].q == 0 && w[0].x[1] > 0.0 && w[1].x[1] <= 0.0 {
            apexes.push(w[1].x[0]);
        }
    }
    println!(
        "hopper: {} apexes, last {:?}, events {}",
        apexes.len(),
        &apexes[apexes.len().saturating_sub(5)..],
        t.events
    );
    assert!(!t.zeno, "the hopper chattered");
    assert!(apexes.len() >= 5, "{apexes:?}");
    for a in &apexes[apexes.len() - 3..] {
        assert!((1.0..1.25).contains(a), "apex {a} (all: {apexes:?})");
    }
}

/// Each paper case run from its model's file: the same verdict and the same
/// cost as the compiled model. The file's expressions round differently in
/// the last bits (an `(a + b) / c` where the code wrote `a / c + b / c`), so
/// the costs agree to a relative 1e-9, not bit for bit; where a hybrid case
/// is sensitive enough for that to change a discrete decision, the case
/// says so here rather than being left out.
#[test]
fn every_paper_case_runs_from_its_model_file_with_the_same_verdict_and_cost() {
    let mut lines = Vec::new();
    let mut failures = Vec::new();
    for c in sac_cases::cases() {
        let (_, text) = sac_modelfile::BUILTIN_FILES
            .iter()
            .find(|(n, _)| *n == c.model)
            .unwrap_or_else(|| panic!("no model file for {}", c.model));
        let entry = Arc::new(sac_modelfile::load(text, Origin::BuiltIn).unwrap());
        let compiled = run_in_process(&c.setup()).unwrap();
        let mut f = c.clone();
        f.model_file = Some(entry);
        let from_file = run_in_process(&f.setup()).unwrap();
        let (vc, vf) = (c.judge(&compiled), f.judge(&from_file));
        let rel = (compiled.metric - from_file.metric).abs() / compiled.metric.abs().max(1e-300);
        let line = format!(
            "{:<16} compiled {} cost {:.9e} | file {} cost {:.9e} | rel {rel:.1e} | wall {:.2} s vs {:.2} s",
            c.id,
            if vc.pass { "pass" } else { "FAIL" },
            compiled.metric,
            if vf.pass { "pass" } else { "FAIL" },
            from_file.metric,
            compiled.wall_s,
            from_file.wall_s
        );
        println!("{line}");
        if vc.pass != vf.pass {
            failures.push(line.clone());
        } else if rel > 1e-9 {
            // Accepted only where the compiled model itself is this sensitive:
            // moving its start by 1e-12 must move its own cost as much.
            let mut p = c.clone();
            let x0: Vec<f64> = c.setup().preset.x0.iter().map(|v| v + 1e-12).collect();
            p.overrides.push(("x0".into(), sac_models::Value::List(x0)));
            let perturbed = run_in_process(&p.setup()).unwrap();
            let own = (compiled.metric - perturbed.metric).abs() / compiled.metric.abs();
            println!(
                "{:<16} the compiled model's own cost moves by {own:.1e} for a 1e-12 change of x0",
                c.id
            );
            if own < rel / 100.0 {
                failures.push(format!("{line} (the compiled model moves only {own:.1e})"));
            }
        }
        lines.push(line);
    }
    assert!(failures.is_empty(), "differ:\n{}", failures.join("\n"));
}
