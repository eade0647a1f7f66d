//! Every case of the paper's evaluation must show what it must (run in release, as the
//! README's test command does), cp-740 on a fixed 40-point subsample spread over
//! the whole grid, and a rerun must reproduce every action bit for bit.

use std::collections::BTreeSet;

use sac_cases::{Trace, Verdict, case, run_in_process, sweep};
use sac_models::Value;

fn assert_passes(id: &str) -> (Verdict, Trace) {
    let c = case(id).unwrap();
    let trace = run_in_process(&c.setup()).unwrap();
    let v = c.judge(&trace);
    assert_consistent(id, &v);
    assert!(v.pass, "{id} does not show what it must:\n{v}");
    (v, trace)
}

/// A verdict's typed checks agree with themselves: unique names, each bound
/// check passing exactly when its limit holds, the verdict passing exactly
/// when every check does.
fn assert_consistent(id: &str, v: &Verdict) {
    let mut names = BTreeSet::new();
    for c in &v.checks {
        assert!(names.insert(c.name.clone()), "{id}: two checks named {}", c.name);
        if let Some(l) = c.limit {
            assert_eq!(c.pass, l.holds(c.value), "{id}: {c:?}");
        }
    }
    assert_eq!(v.pass, v.checks.iter().all(|c| c.pass), "{id}");
    let zeno = v.check("zeno_grazing").expect("every case checks the integration");
    assert_eq!((zeno.pass, zeno.value), (true, 0.0), "{id}");
}

/// The value of the check `name`, which must have passed.
fn passed(v: &Verdict, name: &str) -> f64 {
    let c = v.check(name).unwrap_or_else(|| panic!("no check {name} in:\n{v}"));
    assert!(c.pass, "{c}");
    c.value
}

#[test]
fn cp_10hz_inverts_after_several_swings_inside_the_track() {
    let (v, _) = assert_passes("cp-10hz");
    assert!(passed(&v, "inverted_from") <= 20.0);
    assert!(passed(&v, "cart_travel") <= 2.0);
    assert!(passed(&v, "swings") >= 2.0);
}

#[test]
fn cp_1khz_reaches_the_papers_cost() {
    let (v, trace) = assert_passes("cp-1khz");
    // The typed checks carry the measurements: the cost is the run's J_pend,
    // the inversion a time inside the run.
    assert_eq!(passed(&v, "cost"), trace.metric);
    let up = passed(&v, "inverted_from");
    assert!(up > 0.0 && up < trace.last().t, "inverted from {up} s");
}

#[test]
fn pendubot_swings_up_and_lqr_holds_it() {
    assert_passes("pendubot");
}

#[test]
fn acrobot_swings_up_and_lqr_holds_it() {
    assert_passes("acrobot");
}

#[test]
fn diff_drive_follows_the_circle() {
    assert_passes("diff-drive");
}

#[test]
fn cp_740_subsample_all_converge() {
    let points = sweep::subsample(40);
    let rows: BTreeSet<usize> = points.iter().map(|p| p.0).collect();
    let cols: BTreeSet<usize> = points.iter().map(|p| p.1).collect();
    assert_eq!(
        rows.len(),
        case::IC_THETA,
        "the subsample must cover every initial angle"
    );
    assert!(
        cols.len() >= 30,
        "the subsample must spread over the velocities ({} columns)",
        cols.len()
    );
    let (results, _) = sweep::run(&points, &[], 0, false).unwrap();
    let failed: Vec<_> = results
        .iter()
        .filter(|r| !r.converged)
        .map(|r| (r.x0, r.theta_end, r.omega_end))
        .collect();
    assert!(failed.is_empty(), "not converged: {failed:?}");
}

#[test]
fn the_same_case_run_twice_gives_bit_identical_actions() {
    for id in ["cp-1khz", "pendubot"] {
        let c = case(id).unwrap();
        let a = run_in_process(&c.setup()).unwrap().actions();
        let b = run_in_process(&c.setup()).unwrap().actions();
        assert!(a.len() > 100);
        assert_eq!(a.len(), b.len(), "{id}");
        for ((u1, t1, l1), (u2, t2, l2)) in a.iter().zip(&b) {
            assert_eq!(t1.to_bits(), t2.to_bits());
            assert_eq!(l1.to_bits(), l2.to_bits());
            assert!(
                u1.iter().zip(u2).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{id}: actions differ"
            );
        }
    }
}

#[test]
fn the_exported_csv_rescores_to_the_reported_cost() {
    // Each row's control must be the one the plant integrated from that row
    // on: score the CSV the way a user would (trapezoid in the state,
    // piecewise constant in u) and get the cost the run reported. With each
    // segment's last row carrying the control from before the next step,
    // cp-1khz scored 2214.02 instead of 2220.62; now it agrees to 1e-8.
    let c = case("cp-1khz").unwrap();
    let setup = c.setup();
    let trace = run_in_process(&setup).unwrap();
    let dir = std::env::temp_dir().join(format!("sac-csv-{}", std::process::id()));
    let path = sac_cases::report::write_csv(&dir, "cp-1khz", &trace).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let (q, r, goal) = (&setup.metric.q, &setup.metric.r, &setup.preset.goal);
    let state_cost = |row: &[f64]| {
        let e0 = sac_core::wrap_angle(row[2] - goal[0]);
        let e1 = row[3] - goal[1];
        0.5 * (q[0] * e0 * e0 + q[1] * e1 * e1)
    };
    let mut j = 0.0;
    for w in rows.windows(2) {
        let dt = w[1][0] - w[0][0];
        let u = w[0][4];
        j += dt * 0.5 * (state_cost(&w[0]) + state_cost(&w[1])) + dt * 0.5 * r[0] * u * u;
    }
    let rel = (j - trace.metric).abs() / trace.metric;
    assert!(rel < 1e-6, "the CSV scores {j}, the run reported {}", trace.metric);
}

// ---- Part II: hybrid impulsive systems ----

#[test]
fn mass_1d_variation_adjoint_reset_and_sensitivity() {
    let m = sac_cases::analysis::mass_1d();
    let checks = m.checks();
    assert_eq!(checks.len(), 6);
    for c in &checks {
        assert!(c.pass, "mass-1d: {c}");
        assert_eq!(c.limit.map_or(c.pass, |l| l.holds(c.value)), c.pass, "{}", c.name);
    }
}

#[test]
fn ball_up_bounces_higher_with_the_hybrid_adjoint_and_not_with_the_smooth() {
    assert_passes("ball-up");
    assert_passes("ball-up-smooth");
}

#[test]
fn ball_down_removes_the_bounce_with_the_hybrid_adjoint_and_stalls_with_the_smooth() {
    assert_passes("ball-down");
    assert_passes("ball-down-smooth");
}

#[test]
fn walker_walks_ten_seconds_at_the_goal_speed() {
    assert_passes("walker");
    // The authors' own line search (200 ms, four halvings) walks as well.
    let mut c = case("walker").unwrap();
    c.preset = "paper";
    let v = c.judge(&run_in_process(&c.setup()).unwrap());
    assert_consistent("walker/paper", &v);
    assert!(v.pass, "walker, paper preset:\n{v}");
}

#[test]
fn slip_passes_with_the_authors_line_search_too() {
    let mut c = case("slip").unwrap();
    c.overrides.push(("sac.dt_init".into(), Value::Num(0.2)));
    c.overrides.push(("sac.k_max".into(), Value::Num(4.0)));
    let v = c.judge(&run_in_process(&c.setup()).unwrap());
    assert_consistent("slip/authors-search", &v);
    assert!(v.pass, "slip, 200 ms and four halvings:\n{v}");
}

#[test]
fn slip_climbs_all_four_steps_at_the_goal_speed_without_falling_tripping_or_zeno() {
    // Every check of the issue: within 20% of 0.7 m/s each way, all four
    // steps, the body above the terrain, the toe out of the risers in flight,
    // no grazing or Zeno.
    let c = case("slip").unwrap();
    let trace = run_in_process(&c.setup()).unwrap();
    assert!(
        !trace.zeno && !trace.grazing,
        "zeno {} grazing {}",
        trace.zeno,
        trace.grazing
    );
    let v = c.judge(&trace);
    assert_consistent("slip", &v);
    assert!(v.pass, "slip:\n{v}");
    let g = case::slip_gait(&trace, &case::paper_slip());
    assert!(g.mean_v.0 >= 0.56 && g.mean_v.1 >= 0.56, "{:?}", g.mean_v);
}

#[test]
fn slip_with_the_paper_cost_is_safe_but_slow() {
    // The departures of the default preset, measured: the paper's Q without
    // the clearance penalty climbs safely but about 25% slow (the reason for
    // the velocity weight), and the faster weight without the penalty is the
    // one that trips in the random trials (the reason for the penalty).
    let mut c = case("slip").unwrap();
    c.overrides.push((
        "cost.q".into(),
        Value::List(vec![0.0, 70.0, 0.0, 70.0, 50.0, 0.0, 0.0, 0.0]),
    ));
    c.overrides.push(("cost.penalty".into(), Value::Text("none".into())));
    let trace = run_in_process(&c.setup()).unwrap();
    let g = case::slip_gait(&trace, &case::paper_slip());
    assert!(!g.fell && g.final_terrain > 1.99, "{g:?}");
    assert!(g.mean_v.0 < 0.56 && g.mean_v.1 < 0.56, "{:?}", g.mean_v);
}

#[test]
fn slip_random_trials_climb_and_none_hangs() {
    let (results, _) = sweep::slip_trials(case::SLIP_TRIALS, &[], 2, false).unwrap();
    let ok = results.iter().filter(|r| r.pass).count();
    assert!(
        ok >= 24,
        "{ok}/25 climb:\n{:#?}",
        results
            .iter()
            .filter(|r| !r.pass)
            .map(|r| (
                r.i,
                r.checks
                    .iter()
                    .filter(|c| !c.pass)
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
            ))
            .collect::<Vec<_>>()
    );
    // A hang would be a run that never ends; bound each one generously.
    for r in &results {
        assert!(r.wall_s < 30.0, "trial {} took {} s", r.i, r.wall_s);
    }
}

#[test]
fn slip_random_trials_trip_without_the_clearance_penalty() {
    // The default's velocity weight alone puts bodies into steps (17 of 25
    // climb here): the penalty is what makes the faster gait safe.
    let none = [("cost.penalty".to_string(), Value::Text("none".into()))];
    let (results, _) = sweep::slip_trials(case::SLIP_TRIALS, &none, 2, false).unwrap();
    let ok = results.iter().filter(|r| r.pass).count();
    assert!(ok < 24, "{ok}/25 climb without the penalty");
}
