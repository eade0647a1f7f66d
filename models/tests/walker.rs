//! The compliant walker: its Jacobian, guard gradients and reset Jacobians in
//! every location against finite differences, its registry entry, a passive
//! drop whose touchdown time is known in closed form, and energy conservation
//! through whole steps with zero control.

use sac_core::rollout::NO_EVENT;
use sac_core::{ControlSource, Cost, Location, Matrix, Model, Plant, PlantConfig, Vector};
use sac_models::walker::{DOUBLE_STANCE, LEFT_STANCE, RIGHT_STANCE, Walker};

struct Lcg(u64);
impl Lcg {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }
}

fn walker(swing_angle: f64) -> Walker {
    Walker {
        mass: 80.0,
        stiffness: 14000.0,
        rest_length: 1.0,
        gravity: 9.81,
        swing_angle,
    }
}

/// A walking-like state: the body near its height, toes within a stride of it
/// but not under it (the lifted angle uses |x − t|).
fn sample(r: &mut Lcg) -> Vector<7> {
    let x = r.uniform(-1.0, 1.0);
    let toe = |r: &mut Lcg| {
        let d = r.uniform(0.05, 0.6);
        if r.uniform(0.0, 1.0) < 0.5 { x - d } else { x + d }
    };
    let (tl, tr) = (toe(r), toe(r));
    Vector::<7>::from_column_slice(&[
        x,
        r.uniform(-2.0, 2.0),
        r.uniform(0.7, 1.1),
        r.uniform(-1.0, 1.0),
        tl,
        tr,
        r.uniform(0.9, 1.5),
    ])
}

const LOCATIONS: [Location; 3] = [LEFT_STANCE, DOUBLE_STANCE, RIGHT_STANCE];

#[test]
fn jacobian_matches_finite_differences_in_every_location() {
    let m = walker(0.0);
    let mut rng = Lcg(42);
    for _ in 0..300 {
        let x = sample(&mut rng);
        let u = Vector::<2>::new(rng.uniform(-10.0, 10.0), rng.uniform(-10.0, 10.0));
        for q in LOCATIONS {
            let a = m.jacobian(0.0, q, &x, &u);
            let mut fd = Matrix::<7, 7>::zeros();
            for j in 0..7 {
                let h = 1e-6 * (1.0 + x[j].abs());
                let (mut xp, mut xm) = (x, x);
                xp[j] += h;
                xm[j] -= h;
                fd.set_column(
                    j,
                    &((m.dynamics(0.0, q, &xp, &u) - m.dynamics(0.0, q, &xm, &u)) / (2.0 * h)),
                );
            }
            let err = (a - fd).abs().max();
            assert!(
                err <= 1e-6 * (1.0 + a.abs().max()),
                "q={q}: Jacobian off by {err} at {x:?}\n{a}\n{fd}"
            );
            // f = g + h u equals dynamics(), and the combined evaluation agrees.
            let (g, hm) = m.affine(0.0, q, &x);
            assert!((g + hm * u - m.dynamics(0.0, q, &x, &u)).norm() < 1e-12 * (1.0 + g.norm()));
            let (g2, h2, a2) = m.affine_jacobian(0.0, q, &x, &u);
            assert_eq!((g2, h2), (g, hm));
            assert_eq!(a2, a);
        }
    }
}

#[test]
fn controls_act_where_documented() {
    let m = walker(0.0);
    let x = Vector::<7>::from_column_slice(&[0.1, 1.0, 0.93, 0.0, 0.0, 0.4, 1.2]);
    for q in LOCATIONS {
        let (_, h) = m.affine(0.0, q, &x);
        let mut want = Matrix::<7, 2>::zeros();
        want[(1, 1)] = 1.0;
        if q != DOUBLE_STANCE {
            want[(6, 0)] = 1.0;
        }
        assert_eq!(h, want, "q={q}");
    }
    // Standing on the left leg at its static height is an equilibrium.
    let z = 1.0 - 80.0 * 9.81 / 14000.0;
    let rest = Vector::<7>::from_column_slice(&[0.0, 0.0, z, 0.0, 0.0, 0.7, 1.2]);
    assert!(m.dynamics(0.0, LEFT_STANCE, &rest, &Vector::<2>::zeros()).norm() < 1e-12);
}

fn check_hybrid(m: &Walker) {
    let mut rng = Lcg(17);
    for _ in 0..300 {
        let x = sample(&mut rng);
        for q in LOCATIONS {
            for k in 0..m.guard_count(q) {
                let g = m.guard_gradient(0.0, q, k, &x);
                let mut gf = Vector::<7>::zeros();
                let mut jr = Matrix::<7, 7>::zeros();
                for j in 0..7 {
                    let h = 1e-6 * (1.0 + x[j].abs());
                    let (mut xp, mut xm) = (x, x);
                    xp[j] += h;
                    xm[j] -= h;
                    gf[j] = (m.guard(0.0, q, k, &xp) - m.guard(0.0, q, k, &xm)) / (2.0 * h);
                    jr.set_column(
                        j,
                        &((m.reset(0.0, q, k, &xp).1 - m.reset(0.0, q, k, &xm).1) / (2.0 * h)),
                    );
                }
                assert!(
                    (g - gf).abs().max() <= 1e-6 * (1.0 + g.abs().max()),
                    "guard {q}/{k} gradient {g} vs {gf}"
                );
                let j = m.reset_jacobian(0.0, q, k, &x);
                assert!(
                    (j - jr).abs().max() <= 1e-6 * (1.0 + j.abs().max()),
                    "reset {q}/{k} Jacobian\n{j}\n{jr}"
                );
            }
        }
    }
}

#[test]
fn guards_and_resets_match_finite_differences() {
    check_hybrid(&walker(0.0));
    check_hybrid(&walker(69f64.to_radians()));
}

#[test]
fn guards_and_resets_follow_the_convention() {
    let m = walker(0.0);
    let a = 69f64.to_radians();
    let x = Vector::<7>::from_column_slice(&[0.2, 1.1, a.sin() - 1e-9, -0.2, 0.0, -0.5, a]);
    // Left stance: the right leg touches down ahead at x + L0 cos α.
    assert_eq!(m.guard_count(LEFT_STANCE), 1);
    assert!(m.guard(0.0, LEFT_STANCE, 0, &x) <= 0.0);
    let (q, y) = m.reset(0.0, LEFT_STANCE, 0, &x);
    assert_eq!(q, DOUBLE_STANCE);
    assert!((y[5] - (0.2 + a.cos())).abs() < 1e-15);
    assert_eq!((y[4], y[6]), (x[4], x[6]));
    // Right stance: the left leg does.
    let (q, y) = m.reset(0.0, RIGHT_STANCE, 0, &x);
    assert_eq!((q, y[5]), (DOUBLE_STANCE, x[5]));
    assert!((y[4] - (0.2 + a.cos())).abs() < 1e-15);
    // Double support: guard 0 lifts the left leg into right stance, guard 1 the
    // right leg into left stance; the new swing angle is the lifted leg's angle
    // with the ground.
    assert_eq!(m.guard_count(DOUBLE_STANCE), 2);
    let z = (1.0f64 - 0.35 * 0.35).sqrt() + 1e-12;
    let d = Vector::<7>::from_column_slice(&[0.3, 1.1, z, 0.1, -0.05, 0.6, 0.0]);
    assert!(m.guard(0.0, DOUBLE_STANCE, 0, &d) <= 0.0, "left leg at full length");
    assert!(m.guard(0.0, DOUBLE_STANCE, 1, &d) > 0.0, "right leg compressed");
    let (q, y) = m.reset(0.0, DOUBLE_STANCE, 0, &d);
    assert_eq!(q, RIGHT_STANCE);
    assert!((y[6] - z.atan2(0.35)).abs() < 1e-12);
    assert_eq!(y.rows(0, 6), d.rows(0, 6));
    let (q, y) = m.reset(0.0, DOUBLE_STANCE, 1, &d);
    assert_eq!(q, LEFT_STANCE);
    assert!(
        (y[6] - z.atan2(0.3)).abs() < 1e-12,
        "a leading leg lifts at its own angle"
    );
    // A fixed swing angle overrides it.
    let (_, y) = walker(1.2).reset(0.0, DOUBLE_STANCE, 0, &d);
    assert_eq!(y[6], 1.2);
}

#[test]
fn registry_builds_the_walker_from_its_preset() {
    let entry = sac_models::model("walker").unwrap();
    assert!(entry.info.hybrid);
    let names: Vec<_> = entry.info.states.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["x", "x_dot", "z", "z_dot", "t_l", "t_r", "alpha"]);
    let p = entry.preset("paper").unwrap();
    assert_eq!(p.x0.len(), 7);
    assert_eq!(p.q0, LEFT_STANCE);
    let mut ctl = entry.controller(&p).unwrap();
    let plant = entry.plant(&p, &Default::default()).unwrap();
    assert_eq!((plant.state_dim(), plant.control_dim()), (7, 2));
    let mut out = sac_core::DynOutcome::default();
    ctl.step(0.0, &p.x0, p.q0, &mut out).unwrap();
    // At rest the cost is ½·100·1.1² per second of horizon.
    assert!(
        (out.j_init - 0.5 * 100.0 * 1.21 * p.sac.horizon).abs() < 1e-6,
        "J_init = {}",
        out.j_init
    );
    // Bad physical parameters are refused.
    for (key, v) in [
        ("params.k", -1.0),
        ("params.swing_angle", 2.0),
        ("params.swing_angle", -0.1),
    ] {
        let (_, p) = sac_models::resolve("walker", Some("paper"), &[(key.into(), sac_models::Value::Num(v))]).unwrap();
        assert!(entry.controller(&p).is_err(), "{key} = {v} accepted");
    }
}

struct Zero;
impl ControlSource for Zero {
    fn control(&self, _t: f64, u: &mut [f64]) {
        u.fill(0.0);
    }
    fn switches(&self, _a: f64, _b: f64, _f: &mut dyn FnMut(f64)) {}
}

fn plant(m: Walker, dt: f64, x0: Vector<7>, q0: Location) -> Plant<Walker, 7, 2> {
    let metric = Cost::new(
        Matrix::<7, 7>::zeros(),
        Matrix::<7, 7>::zeros(),
        Matrix::<2, 2>::identity(),
        Vector::<7>::zeros(),
        [false; 7],
    );
    Plant::new(
        m,
        PlantConfig {
            dt,
            metric,
            max_events: 100,
        },
        0.0,
        x0,
        q0,
    )
}

#[test]
fn a_vertical_drop_touches_down_when_the_closed_form_says() {
    // Over a vertical stance leg at rest length the body oscillates about
    // z_eq = L0 − mg/k with ω = √(k/m) and no horizontal force; the swing toe
    // z − L0 sin α reaches the ground at cos(ω t) = (L0 sin α − z_eq)/(L0 − z_eq).
    let m = walker(0.0);
    let a = 69f64.to_radians();
    let z_eq = 1.0 - m.mass * m.gravity / m.stiffness;
    let w = (m.stiffness / m.mass).sqrt();
    let t_td = ((a.sin() - z_eq) / (1.0 - z_eq)).acos() / w;
    let mut p = plant(
        m,
        1e-4,
        Vector::<7>::from_column_slice(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, a]),
        LEFT_STANCE,
    );
    let end = p.advance(t_td + 0.01, &Zero).unwrap();
    assert_eq!(end.events, 1);
    let ev = p.last_nodes().iter().find(|n| n.event != NO_EVENT).unwrap();
    assert!(
        (ev.t - t_td).abs() < 1e-9,
        "touchdown at {} s, closed form {t_td} s",
        ev.t
    );
    assert_eq!(p.location(), DOUBLE_STANCE);
    assert!((p.state()[5] - a.cos()).abs() < 1e-9, "right toe at {}", p.state()[5]);
}

#[test]
fn energy_is_conserved_through_passive_steps() {
    // From just after a liftoff of a 1.1 m/s gait, zero control: the springs are
    // conservative and the resets put the new leg down (or lift it) at rest
    // length, so the energy only moves between its parts.
    let m = walker(0.0);
    let x0 = Vector::<7>::from_column_slice(&[0.0, 1.092, 0.941, 0.033, 0.121, -0.339, 70.2f64.to_radians()]);
    let e0 = m.energy(LEFT_STANCE, &x0);
    let mut p = plant(m, 1e-4, x0, LEFT_STANCE);
    let mut visited = vec![LEFT_STANCE];
    let mut events = 0;
    let mut worst: f64 = 0.0;
    for k in 1..=120 {
        events += p.advance(k as f64 * 0.01, &Zero).unwrap().events;
        for n in p.last_nodes() {
            worst = worst.max((m.energy(n.q, &n.x) - e0).abs() / e0);
            if visited.last() != Some(&n.q) {
                visited.push(n.q);
            }
        }
    }
    assert!(events >= 4, "only {events} events: {visited:?}");
    assert!(
        visited.starts_with(&[LEFT_STANCE, DOUBLE_STANCE, RIGHT_STANCE, DOUBLE_STANCE]),
        "{visited:?}"
    );
    assert!(worst < 1e-6, "energy drifted by {worst:e} (relative)");
}
