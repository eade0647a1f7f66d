//! What a host of untrusted sessions relies on: a step stops at its caller's
//! deadline without committing anything, no parameter can overflow a size or
//! make a step unbounded, and plant times as large as UNIX time work.

use std::cell::Cell;

use proptest::prelude::*;
use sac_core::config::{MAX_PREDICTION_NODES, MAX_SCHEDULE, MAX_STEP_WORK};
use sac_core::{
    Alpha, DynController, DynOutcome, DynScheduled, NoDeadline, SacError, ScheduleOf, StepStatus, TimeSearch,
};
use sac_models::{Preset, PresetError};

const MODELS: &[(&str, &str)] = &[
    ("cart-pendulum", "paper-10hz"),
    ("cart-pendulum-reduced", "paper-1khz"),
    ("pendubot", "paper"),
    ("acrobot", "paper"),
    ("diff-drive", "circle"),
    ("bouncing-ball", "paper-up"),
    ("slip", "stairs"),
    ("walker", "walk"),
];

fn build(model: &str, preset: &str) -> (Preset, Box<dyn DynController>, Box<dyn sac_core::DynPlant>) {
    let (entry, p) = sac_models::resolve(model, Some(preset), &[]).unwrap();
    let ctl = entry.controller(&p).unwrap();
    let plant = entry.plant(&p, &Default::default()).unwrap();
    (p, ctl, plant)
}

/// A deadline that passes on its `n + 1`-th question, counting the questions.
fn after(n: usize, calls: &Cell<usize>) -> impl Fn() -> bool + '_ {
    move || {
        calls.set(calls.get() + 1);
        calls.get() > n
    }
}

/// Outcomes compared bit for bit (Debug prints the shortest round-trip form,
/// and NaN equals NaN).
fn bits(o: &DynOutcome) -> String {
    format!("{o:?}")
}

fn schedule(c: &dyn DynController) -> Vec<DynScheduled> {
    c.export_schedule()
}

#[test]
fn no_deadline_and_a_deadline_that_never_passes_change_nothing() {
    for &(model, preset) in MODELS {
        let (p, mut a, mut plant) = build(model, preset);
        let (_, mut b, _) = build(model, preset);
        let (_, mut c, _) = build(model, preset);
        let (mut oa, mut ob, mut oc) = (DynOutcome::default(), DynOutcome::default(), DynOutcome::default());
        let ts = p.sac.sample_time;
        let never = || false;
        let mut x = vec![0.0; plant.state_dim()];
        for k in 0..60 {
            let t = k as f64 * ts;
            x.copy_from_slice(plant.state());
            let q = plant.location();
            a.step(t, &x, q, &mut oa).unwrap();
            b.step_until(t, &x, q, &mut ob, &NoDeadline).unwrap();
            c.step_until(t, &x, q, &mut oc, &never).unwrap();
            assert_eq!(bits(&oa), bits(&ob), "{model}: step {k}");
            assert_eq!(bits(&oa), bits(&oc), "{model}: step {k}");
            assert_eq!(schedule(&*a), schedule(&*b), "{model}: step {k}");
            assert_eq!(schedule(&*a), schedule(&*c), "{model}: step {k}");
            plant.advance(t + ts, &ScheduleOf(&*a)).unwrap();
        }
    }
}

#[test]
fn a_passed_deadline_interrupts_the_step_and_commits_nothing() {
    for &(model, preset) in MODELS {
        let (p, mut a, mut plant) = build(model, preset);
        let (_, mut b, _) = build(model, preset);
        let ts = p.sac.sample_time;
        let mut x = vec![0.0; plant.state_dim()];
        let (mut oa, mut ob) = (DynOutcome::default(), DynOutcome::default());
        let mut interrupted = 0;
        for k in 0..40 {
            let t = k as f64 * ts;
            x.copy_from_slice(plant.state());
            let q = plant.location();
            // How often a whole step asks.
            let calls = Cell::new(0);
            let (_, mut probe, _) = build(model, preset);
            probe.import_schedule(&schedule(&*a));
            probe.step_until(t, &x, q, &mut ob, &after(usize::MAX, &calls)).unwrap();
            let total = calls.get();
            assert!(total > 0, "{model}: a step never asked its deadline");
            // Interrupt b at a point that moves through the step, then step it in full.
            let n = (k * 7919) % total;
            let before = schedule(&*b);
            let calls = Cell::new(0);
            b.step_until(t, &x, q, &mut ob, &after(n, &calls)).unwrap();
            assert_eq!(calls.get(), n + 1, "{model}: asked again after the deadline passed");
            assert_eq!(ob.status, StepStatus::Timeout, "{model}: step {k} with {n} of {total}");
            assert!(!ob.status.applied() && !ob.has_applied && !ob.has_searched);
            assert_eq!(schedule(&*b), before, "{model}: a timeout changed the schedule");
            interrupted += 1;
            a.step(t, &x, q, &mut oa).unwrap();
            b.step(t, &x, q, &mut ob).unwrap();
            assert_eq!(bits(&oa), bits(&ob), "{model}: the step after a timeout differs");
            assert_eq!(schedule(&*a), schedule(&*b));
            plant.advance(t + ts, &ScheduleOf(&*a)).unwrap();
        }
        assert!(interrupted == 40);
    }
}

#[test]
fn a_timeout_in_the_nominal_prediction_reports_no_cost() {
    let (p, mut c, _) = build("cart-pendulum", "paper-10hz");
    let mut out = DynOutcome::default();
    let calls = Cell::new(0);
    c.step_until(0.0, &p.x0, 0, &mut out, &after(0, &calls)).unwrap();
    assert_eq!(out.status, StepStatus::Timeout);
    assert!(out.j_init.is_nan());
    assert!(c.export_schedule().is_empty());
    // Always passed: the same.
    c.step_until(0.0, &p.x0, 0, &mut out, &|| true).unwrap();
    assert_eq!(out.status, StepStatus::Timeout);
}

#[test]
fn unix_time_steps_like_time_zero_and_far_times_are_refused() {
    for (model, preset) in [("cart-pendulum", "paper-10hz"), ("cart-pendulum-reduced", "paper-1khz")] {
        let (p, mut c0, _) = build(model, preset);
        let (_, mut c1, _) = build(model, preset);
        let (mut o0, mut o1) = (DynOutcome::default(), DynOutcome::default());
        let epoch = 1.8e9;
        c0.step(0.0, &p.x0, 0, &mut o0).unwrap();
        c1.step(epoch, &p.x0, 0, &mut o1).unwrap();
        assert_eq!(o0.status, StepStatus::Applied, "{model}");
        assert_eq!(o1.status, o0.status, "{model}: {o1:?}");
        let (a0, a1) = (&o0.applied, &o1.applied);
        assert!(
            (a1.u[0] - a0.u[0]).abs() <= 1e-3 * a0.u[0].abs().max(1.0),
            "{model}: {a0:?} {a1:?}"
        );
        assert!(((a1.tau - epoch) - a0.tau).abs() < 1e-5, "{model}: {a0:?} {a1:?}");
        assert!((a1.lambda - a0.lambda).abs() < 1e-5, "{model}: {a0:?} {a1:?}");
        assert!((o1.j_init - o0.j_init).abs() <= 1e-3 * o0.j_init.abs(), "{model}");

        let before = c1.export_schedule();
        let e = c1.step(1e15, &p.x0, 0, &mut o1).unwrap_err();
        assert!(matches!(e, SacError::TimeResolution { t, .. } if t == 1e15), "{e:?}");
        assert!(e.to_string().contains("too large"), "{e}");
        assert_eq!(c1.export_schedule(), before);
    }
}

#[test]
fn unix_time_closed_loop_follows_the_time_zero_one() {
    // The 10 Hz swing-up for 3 s at t = 0 and at t = 1.8e9: the same actions
    // to rounding, so the same trajectory to a small tolerance.
    let epoch = 1.8e9;
    let mut finals = vec![];
    for offset in [0.0, epoch] {
        let (p, mut c, mut plant) = build("cart-pendulum", "paper-10hz");
        plant.set_state(offset, &p.x0, 0).unwrap();
        let mut out = DynOutcome::default();
        let mut x = p.x0.clone();
        let mut applied = 0;
        for k in 0..30 {
            let t = offset + k as f64 * p.sac.sample_time;
            x.copy_from_slice(plant.state());
            c.step(t, &x, 0, &mut out).unwrap();
            applied += out.status.applied() as usize;
            plant.advance(t + p.sac.sample_time, &ScheduleOf(&*c)).unwrap();
        }
        finals.push((plant.state().to_vec(), applied));
    }
    assert_eq!(finals[0].1, finals[1].1);
    for (a, b) in finals[0].0.iter().zip(&finals[1].0) {
        assert!((a - b).abs() < 1e-2, "{:?} vs {:?}", finals[0].0, finals[1].0);
    }
}

fn refused(p: &Preset) -> String {
    let entry = sac_models::model("cart-pendulum").unwrap();
    match entry.controller(p) {
        Err(PresetError::Invalid(e)) => e.to_string(),
        Err(e) => panic!("not a config error: {e}"),
        Ok(_) => panic!("accepted {:?}", p.sac),
    }
}

#[test]
fn sizes_that_used_to_wrap_are_refused_with_their_limit() {
    let base = sac_models::model("cart-pendulum").unwrap().default_preset();
    let mut p = base.clone();
    p.sac.horizon = 1e20;
    assert!(refused(&p).contains("100000 nodes"), "{}", refused(&p));
    let mut p = base.clone();
    p.sac.dt = 1e-20;
    assert!(refused(&p).contains("100000 nodes"), "{}", refused(&p));
    let mut p = base.clone();
    (p.sac.horizon, p.sac.dt, p.sac.sample_time) = (1e-12, 1e-13, 1e-13);
    assert!(refused(&p).contains("resolution"), "{}", refused(&p));
    let mut p = base.clone();
    p.sac.dt = 1e-9;
    assert!(refused(&p).contains("100000 nodes"), "{}", refused(&p));
    let mut p = base.clone();
    p.sac.sample_time = 1e-9;
    assert!(refused(&p).contains("4092 samples"), "{}", refused(&p));
    let mut p = base.clone();
    p.sac.line_search.dt_init = 1e300;
    assert!(refused(&p).contains("4092 samples"), "{}", refused(&p));
    let mut p = base.clone();
    p.sac.dt = 2e-5; // 75001 nodes: allowed alone, not with k_max = 60
    p.sac.line_search.k_max = 60;
    assert!(refused(&p).contains("4000000"), "{}", refused(&p));
    p.sac.line_search.k_max = 8;
    p.sac.dt = 1.5e-4;
    assert!(sac_models::model("cart-pendulum").unwrap().controller(&p).is_ok());
}

#[test]
fn work_reports_the_buffers() {
    for &(model, preset) in MODELS {
        let (p, c, _) = build(model, preset);
        let w = c.work();
        let grid = (p.sac.horizon / p.sac.dt).ceil() as usize + 1;
        assert!(w.nodes > grid + 2 * p.sac.max_events, "{model}: {w:?}");
        assert!(w.nodes <= MAX_PREDICTION_NODES);
        assert!(
            w.rollouts_per_step >= f64::from(p.sac.line_search.k_max) + 3.0,
            "{model}: {w:?}"
        );
        assert!(w.memory_bytes > w.nodes * 2 * 8 * p.x0.len(), "{model}: {w:?}");
        assert!(w.nodes as f64 * w.rollouts_per_step <= MAX_STEP_WORK as f64);
    }
}

/// A heap bound for a 4-state, 1-control controller: two node buffers, the
/// plan, breaks and waiting table, the schedule, the cost's barriers, slack.
fn memory_bound(node_size: usize) -> usize {
    2 * MAX_PREDICTION_NODES * node_size + 3 * MAX_PREDICTION_NODES * 8 + (MAX_SCHEDULE + 2) * 64 + 64 * 1024
}

fn extreme() -> impl Strategy<Value = f64> {
    prop_oneof![
        1 => prop::sample::select(vec![
            0.0,
            -0.0,
            -1.0,
            -1e300,
            5e-324,
            2.2e-308,
            1e-310,
            1e-300,
            1e-20,
            1e-9,
            1e20,
            1e300,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ]),
        6 => prop::sample::select(vec![1e-3, 5e-3, 0.01, 0.02, 0.05, 0.1, 0.3, 0.5, 1.0, 1.5, 3.0]),
        3 => 1e-4..3.0f64,
    ]
}

fn fraction() -> impl Strategy<Value = f64> {
    prop_oneof![
        1 => prop::sample::select(vec![0.0, 1.0, -0.5, 5e-324, 1.0 - f64::EPSILON, f64::NAN, 2.0]),
        6 => 0.01..0.99f64,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn any_configuration_is_refused_or_bounded(
        hybrid in any::<bool>(),
        horizon in extreme(),
        dt in extreme(),
        sample_time in extreme(),
        t_calc in prop_oneof![3 => Just(0.0), 1 => extreme()],
        dt_init in extreme(),
        omega in fraction(),
        k_max in prop_oneof![8 => 0u32..=12, 1 => Just(60), 1 => Just(61), 1 => Just(u32::MAX)],
        max_events in prop_oneof![
            1 => Just(0usize),
            8 => 1usize..200,
            1 => Just(10_000),
            1 => Just(10_001),
            1 => Just(usize::MAX),
        ],
        alpha in extreme(),
        relative in any::<bool>(),
        search in prop_oneof![Just(None), (extreme(), any::<bool>()).prop_map(Some)],
        dj_min in prop_oneof![3 => Just(0.0), 1 => extreme().prop_map(|v| -v)],
    ) {
        let (model, preset) = if hybrid { ("bouncing-mass", "paper") } else { ("cart-pendulum", "paper-10hz") };
        let entry = sac_models::model(model).unwrap();
        let mut p = entry.preset(preset).unwrap();
        let s = &mut p.sac;
        (s.horizon, s.dt, s.sample_time, s.t_calc) = (horizon, dt, sample_time, t_calc);
        (s.line_search.dt_init, s.line_search.omega, s.line_search.k_max) = (dt_init, omega, k_max);
        s.line_search.dj_min = dj_min;
        s.max_events = max_events;
        s.alpha = if relative { Alpha::Relative(-alpha) } else { Alpha::Fixed(-alpha) };
        s.time_search = match search {
            None => TimeSearch::Off,
            Some((beta, refine)) => TimeSearch::On { beta, refine },
        };
        check(hybrid, &p)?;
    }

    /// Only the fields that become sizes, around the preset, with more extremes.
    #[test]
    fn any_size_is_refused_or_bounded(
        hybrid in any::<bool>(),
        horizon in extreme(),
        dt in extreme(),
        sample_time in extreme(),
        dt_init in extreme(),
        k_max in prop_oneof![0u32..=61, Just(u32::MAX)],
        max_events in prop_oneof![0usize..=10_001, Just(usize::MAX)],
    ) {
        let (model, preset) = if hybrid { ("bouncing-mass", "paper") } else { ("cart-pendulum", "paper-10hz") };
        let mut p = sac_models::model(model).unwrap().preset(preset).unwrap();
        let s = &mut p.sac;
        (s.horizon, s.dt, s.sample_time, s.line_search.dt_init) = (horizon, dt, sample_time, dt_init);
        (s.line_search.k_max, s.max_events) = (k_max, max_events);
        check(hybrid, &p)?;
    }
}

/// Refused with the error `validate` gives, or built within the caps, and a
/// step from x₀ completes.
fn check(hybrid: bool, p: &Preset) -> Result<(), TestCaseError> {
    let entry = sac_models::model(if hybrid { "bouncing-mass" } else { "cart-pendulum" }).unwrap();
    let validated = p.sac.validate();
    match entry.controller(p) {
        Err(PresetError::Invalid(e)) => {
            prop_assert_eq!(Some(e), validated.err());
        }
        Err(e) => prop_assert!(false, "not a config error: {}", e),
        Ok(mut c) => {
            prop_assert!(validated.is_ok());
            if std::env::var_os("ISOLATION_VERBOSE").is_some() {
                eprintln!("accepted {:?} -> {:?}", p.sac, c.work());
            }
            let w = c.work();
            prop_assert!(w.nodes <= MAX_PREDICTION_NODES, "{:?}", w);
            prop_assert!(w.nodes as f64 * w.rollouts_per_step <= MAX_STEP_WORK as f64, "{:?}", w);
            let node = if hybrid {
                size_of::<sac_core::Node<2, 1>>()
            } else {
                size_of::<sac_core::Node<4, 1>>()
            };
            prop_assert!(w.memory_bytes <= memory_bound(node), "{:?}", w);
            let mut out = DynOutcome::default();
            // The step completes (Ok, or a typed error such as divergence).
            match c.step(0.0, &p.x0, 0, &mut out) {
                Ok(()) => prop_assert!(out.status != StepStatus::Timeout),
                Err(SacError::Diverged { .. }) => {}
                Err(e) => prop_assert!(false, "unexpected error {}", e),
            }
        }
    }
    Ok(())
}
