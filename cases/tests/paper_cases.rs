//! Every case of PAPER-CASES.md must show what it must (run in release, as the
//! README's test command does), cp-740 on a fixed 40-point subsample spread over
//! the whole grid, and a rerun must reproduce every action bit for bit.

use std::collections::BTreeSet;

use sac_cases::{case, run_in_process, sweep};

fn assert_passes(id: &str) {
    let c = case(id).unwrap();
    let trace = run_in_process(&c.setup()).unwrap();
    let v = c.judge(&trace);
    assert!(v.pass, "{id} does not show what it must:\n{}", v.checks.join("\n"));
}

#[test]
fn cp_10hz_inverts_after_several_swings_inside_the_track() {
    assert_passes("cp-10hz");
}

#[test]
fn cp_1khz_reaches_the_papers_cost() {
    assert_passes("cp-1khz");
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
