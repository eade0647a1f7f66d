//! Every built-in re-expressed as a model file agrees with the compiled model:
//! the same presets field for field, and g, h, D_x f, guards, resets and
//! their Jacobians at random states.

use sac_models::{Origin, Preset};

fn file_of(name: &str) -> &'static str {
    sac_modelfile::BUILTIN_FILES
        .iter()
        .find(|(n, _)| *n == name)
        .unwrap_or_else(|| panic!("no file for {name}"))
        .1
}

fn same_presets(name: &str) {
    let builtin = sac_models::model(name).unwrap();
    let file = sac_modelfile::load(file_of(name), Origin::BuiltIn).unwrap_or_else(|e| panic!("{name}: {e}"));
    let (a, b): (Vec<Preset>, Vec<Preset>) = (builtin.presets(), file.presets());
    assert_eq!(a.len(), b.len(), "{name}: preset count");
    for (pa, pb) in a.iter().zip(&b) {
        // The descriptions are prose; everything else must match exactly.
        let mut pb = pb.clone();
        pb.description = pa.description.clone();
        assert_eq!(*pa, pb, "{name}: preset {}", pa.name);
    }
    assert_eq!(builtin.info, file.info, "{name}: states, controls, params");
}

#[test]
fn every_builtin_has_a_file() {
    for m in sac_models::models() {
        file_of(&m.info.name);
    }
}

#[test]
fn each_file_has_the_builtins_presets_and_description() {
    for (name, _) in sac_modelfile::BUILTIN_FILES {
        same_presets(name);
    }
}

/// A small deterministic generator (the tests must not depend on a seed source).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.next()).collect()
    }
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (x.is_nan() && y.is_nan()) || (x - y).abs() <= tol * (1.0 + x.abs() + y.abs()))
}

/// g, h, f, D_x f, guards, their gradients, resets and their Jacobians agree
/// to a few ulps (the file's expressions may round differently than the
/// hand-written code, never more).
fn same_functions(name: &str) {
    let builtin = sac_models::model(name).unwrap();
    let file = sac_modelfile::load(file_of(name), Origin::BuiltIn).unwrap();
    let mut rng = Lcg(0x5ac);
    for preset in builtin.presets() {
        let a = builtin.model(&preset).unwrap();
        let b = file.model(&preset).unwrap();
        let (n, m) = (a.states(), a.controls());
        assert_eq!(
            (n, m, a.locations()),
            (b.states(), b.controls(), b.locations()),
            "{name}"
        );
        for _ in 0..200 {
            let x = rng.vec(n, 2.0);
            let u = rng.vec(m, 3.0);
            let t = 5.0 * rng.next().abs();
            for q in 0..a.locations() as u16 {
                let ctx = format!("{name}/{} q={q} x={x:?} u={u:?}", preset.name);
                assert!(
                    close(&a.dynamics(t, q, &x, &u), &b.dynamics(t, q, &x, &u), 1e-12),
                    "f {ctx}"
                );
                let (ga, ha) = a.affine(t, q, &x);
                let (gb, hb) = b.affine(t, q, &x);
                assert!(close(&ga, &gb, 1e-12), "g {ctx}: {ga:?} vs {gb:?}");
                assert!(close(&ha, &hb, 1e-12), "h {ctx}: {ha:?} vs {hb:?}");
                let (ja, jb) = (a.jacobian(t, q, &x, &u), b.jacobian(t, q, &x, &u));
                assert!(close(&ja, &jb, 1e-9), "D_x f {ctx}: {ja:?} vs {jb:?}");
                assert_eq!(a.guard_count(q), b.guard_count(q), "{ctx}");
                for k in 0..a.guard_count(q) {
                    let (pa, pb) = (a.guard(t, q, k, &x), b.guard(t, q, k, &x));
                    assert!(close(&[pa], &[pb], 1e-12), "guard {k} {ctx}: {pa} vs {pb}");
                    let (da, db) = (a.guard_gradient(t, q, k, &x), b.guard_gradient(t, q, k, &x));
                    assert!(close(&da, &db, 1e-9), "D_x guard {k} {ctx}: {da:?} vs {db:?}");
                    let (ra, rb) = (a.reset(t, q, k, &x), b.reset(t, q, k, &x));
                    assert_eq!(ra.0, rb.0, "reset {k} target {ctx}");
                    assert!(close(&ra.1, &rb.1, 1e-12), "reset {k} {ctx}");
                    let (ja, jb) = (a.reset_jacobian(t, q, k, &x), b.reset_jacobian(t, q, k, &x));
                    assert!(close(&ja, &jb, 1e-9), "D_x reset {k} {ctx}: {ja:?} vs {jb:?}");
                }
            }
        }
    }
}

#[test]
fn each_file_computes_what_the_compiled_model_computes() {
    for (name, _) in sac_modelfile::BUILTIN_FILES {
        same_functions(name);
    }
}

/// The SLIP's penalty and paths, and the differential drive's circle, agree
/// with the compiled ones at random states (the preset's parameters, and the
/// values the presets use).
#[test]
fn penalties_and_paths_agree() {
    use std::sync::Arc;

    use sac_core::{Reference, Vector};
    use sac_modelfile::model::FileModel;
    use sac_models::RegistryModel;

    let mut rng = Lcg(0x5119);
    let program = Arc::new(sac_modelfile::compile(file_of("slip")).unwrap());
    let slip = sac_models::model("slip").unwrap();
    // A staircase down, where the compiled penalty's early-out (an upper
    // bound on the terrain that assumes rise >= 0) decides some values: the
    // file keeps the same test.
    let down: Vec<(String, sac_models::Value)> = [("params.steps", 3.0), ("params.rise", -0.4)]
        .iter()
        .map(|(k, v)| (k.to_string(), sac_models::Value::Num(*v)))
        .collect();
    let mut down = slip.resolve(None, &down).unwrap();
    down.name = "stairs down (steps 3, rise -0.4)".into();
    for preset in slip.presets().into_iter().chain([down]) {
        let a = sac_models::slip::Slip::of_preset(&preset).unwrap();
        let b = FileModel::<8, 3>::bind(&program, &preset).unwrap();
        for params in [[0.5, 1e4], [0.3, 2.0]] {
            let pa = a.penalty("terrain-clearance", &params).unwrap();
            let pb = b.penalty("terrain-clearance", &params).unwrap();
            let mut active = 0;
            for _ in 0..2000 {
                // Over all four stairs, the body around the terrain's height.
                let mut x = Vector::<8>::from_column_slice(&rng.vec(8, 2.0));
                x[0] = 1.5 + 2.0 * x[0];
                x[4] += 1.0;
                let ((va, ga), (vb, gb)) = ((pa.0)(&x), (pb.0)(&x));
                active += usize::from(va > 0.0);
                let ctx = format!("slip/{} penalty {params:?} x={x:?}", preset.name);
                assert!(close(&[va], &[vb], 1e-12), "{ctx}: {va} vs {vb}");
                // The x entry is the z entry times the terrain's slope, which
                // the compiled code forms as s (1 - s) and the file's derivative
                // as s e^-a / (1 + e^-a): on a tread, where s is 1 - 1e-9, 1 - s
                // keeps only 7 digits, and the weight 1e4 times the clearance
                // squared scales that ulp of 1 up past 1e-9. Compare the
                // gradient relative to its own size.
                let scale = 1.0 + ga.amax().max(gb.amax());
                assert!(
                    close(ga.as_slice(), gb.as_slice(), 1e-9 * scale),
                    "{ctx}: {ga:?} vs {gb:?}"
                );
            }
            assert!(
                active > 100,
                "slip/{}: the penalty was active at {active} states only",
                preset.name
            );
        }
        for name in ["held-height", "terrain-height"] {
            let params = [0.7, -0.3, 1.75];
            let (ra, rb) = (a.path(name, &params).unwrap(), b.path(name, &params).unwrap());
            let law = |r: Reference<8>| match r {
                Reference::Held { law, .. } if name == "held-height" => law,
                Reference::OfState(law) if name == "terrain-height" => law,
                _ => panic!("slip/{}: {name} is of the wrong kind", preset.name),
            };
            let (la, lb) = (law(ra), law(rb));
            for _ in 0..500 {
                let mut x = Vector::<8>::from_column_slice(&rng.vec(8, 2.0));
                x[6] = 1.5 + 2.0 * x[6];
                let t = 5.0 * rng.next().abs();
                let ((xa, da), (xb, db)) = (la(t, &x), lb(t, &x));
                let ctx = format!("slip/{} path {name} x={x:?}", preset.name);
                assert!(close(xa.as_slice(), xb.as_slice(), 1e-12), "{ctx}: {xa:?} vs {xb:?}");
                assert!(close(da.as_slice(), db.as_slice(), 1e-9), "{ctx}: {da:?} vs {db:?}");
            }
        }
    }

    let program = Arc::new(sac_modelfile::compile(file_of("diff-drive")).unwrap());
    let preset = sac_models::model("diff-drive").unwrap().default_preset();
    let b = FileModel::<3, 2>::bind(&program, &preset).unwrap();
    for params in [[1.0, 0.5, 0.0, 0.0], [2.5, -0.7, 0.3, -1.2]] {
        let ra = sac_models::diff_drive::DiffDrive.path("circle", &params).unwrap();
        let rb = b.path("circle", &params).unwrap();
        let (Reference::Function(fa), Reference::Function(fb)) = (ra, rb) else {
            panic!("diff-drive: circle is a path of time");
        };
        for _ in 0..500 {
            let t = 20.0 * rng.next().abs();
            let (xa, xb) = (fa(t), fb(t));
            assert!(
                close(xa.as_slice(), xb.as_slice(), 1e-12),
                "diff-drive circle {params:?} t={t}: {xa:?} vs {xb:?}"
            );
        }
    }
}

/// End to end: every preset's controller built from the file predicts the
/// same J₁,init as the compiled one from random states near the preset's start
/// in every location (penalties, references, barriers and events included),
/// and its first step from x0 takes the same decision.
#[test]
fn each_files_controllers_predict_and_step_as_the_compiled_ones() {
    let mut rng = Lcg(0x57e9);
    for (name, _) in sac_modelfile::BUILTIN_FILES {
        let builtin = sac_models::model(name).unwrap();
        let file = sac_modelfile::load(file_of(name), Origin::BuiltIn).unwrap();
        for preset in builtin.presets() {
            let mut a = builtin.controller(&preset).unwrap();
            let mut b = file.controller(&preset).unwrap();
            let n = preset.x0.len();
            for trial in 0..20 {
                let x: Vec<f64> = if trial == 0 {
                    preset.x0.clone()
                } else {
                    preset.x0.iter().zip(rng.vec(n, 0.2)).map(|(x, d)| x + d).collect()
                };
                for q in 0..a.locations() as u16 {
                    let (ja, jb) = (a.predict(0.0, &x, q).unwrap(), b.predict(0.0, &x, q).unwrap());
                    assert!(
                        close(&[ja], &[jb], 1e-9),
                        "{name}/{} q={q} x={x:?}: J1 {ja} vs {jb}",
                        preset.name
                    );
                }
            }
            let mut oa = sac_core::DynOutcome::default();
            let mut ob = sac_core::DynOutcome::default();
            a.step(0.0, &preset.x0, preset.q0, &mut oa).unwrap();
            b.step(0.0, &preset.x0, preset.q0, &mut ob).unwrap();
            let ctx = format!("{name}/{} first step", preset.name);
            assert_eq!(oa.status, ob.status, "{ctx}: {oa:?} vs {ob:?}");
            assert_eq!(oa.has_applied, ob.has_applied, "{ctx}");
            assert_eq!(oa.iterations, ob.iterations, "{ctx}");
            assert_eq!(oa.prediction, ob.prediction, "{ctx}");
            assert!(
                close(&[oa.j_init, oa.j_pred], &[ob.j_init, ob.j_pred], 1e-9),
                "{ctx}: {oa:?} vs {ob:?}"
            );
            let act = |o: &sac_core::DynOutcome| [o.applied.u.clone(), vec![o.applied.tau, o.applied.lambda]].concat();
            assert!(
                close(&act(&oa), &act(&ob), 1e-9),
                "{ctx}: {:?} vs {:?}",
                oa.applied,
                ob.applied
            );
        }
    }
}

/// f, g, h, D_x f, guards and resets of two models at one state, in the
/// locations `qs` (as `same_functions` does for the presets).
fn same_at(a: &dyn sac_core::DynModel, b: &dyn sac_core::DynModel, qs: u16, x: &[f64], u: &[f64], t: f64, ctx: &str) {
    for q in 0..qs {
        let ctx = format!("{ctx} q={q} x={x:?} u={u:?}");
        assert!(
            close(&a.dynamics(t, q, x, u), &b.dynamics(t, q, x, u), 1e-12),
            "f {ctx}"
        );
        let (ga, ha) = a.affine(t, q, x);
        let (gb, hb) = b.affine(t, q, x);
        assert!(close(&ga, &gb, 1e-12), "g {ctx}: {ga:?} vs {gb:?}");
        assert!(close(&ha, &hb, 1e-12), "h {ctx}: {ha:?} vs {hb:?}");
        let (ja, jb) = (a.jacobian(t, q, x, u), b.jacobian(t, q, x, u));
        assert!(close(&ja, &jb, 1e-9), "D_x f {ctx}: {ja:?} vs {jb:?}");
        assert_eq!(a.guard_count(q), b.guard_count(q), "{ctx}");
        for k in 0..a.guard_count(q) {
            let (pa, pb) = (a.guard(t, q, k, x), b.guard(t, q, k, x));
            assert!(close(&[pa], &[pb], 1e-12), "guard {k} {ctx}: {pa} vs {pb}");
            let (da, db) = (a.guard_gradient(t, q, k, x), b.guard_gradient(t, q, k, x));
            assert!(close(&da, &db, 1e-9), "D_x guard {k} {ctx}: {da:?} vs {db:?}");
            let (ra, rb) = (a.reset(t, q, k, x), b.reset(t, q, k, x));
            assert_eq!(ra.0, rb.0, "reset {k} target {ctx}");
            assert!(close(&ra.1, &rb.1, 1e-12), "reset {k} {ctx}");
            let (ja, jb) = (a.reset_jacobian(t, q, k, x), b.reset_jacobian(t, q, k, x));
            assert!(close(&ja, &jb, 1e-9), "D_x reset {k} {ctx}: {ja:?} vs {jb:?}");
        }
    }
}

/// The parameters that change the compiled models' structure (the SLIP's
/// stair count and scuff switch, a downward staircase, the walker's and the
/// ball's alternatives) give the same functions in the file, at states spread
/// over the terrain. One difference is structural and expected: a file has a
/// fixed number of locations, so with scuff = 0 the file keeps its (then
/// unreachable) third location where the compiled SLIP has two.
#[test]
fn structural_parameters_agree() {
    use sac_models::Value;

    let cases: &[(&str, &[(&str, f64)])] = &[
        ("slip", &[("params.steps", 7.0)]),
        ("slip", &[("params.steps", 1.0), ("params.rise", -0.3)]),
        (
            "slip",
            &[("params.steps", 64.0), ("params.run", 0.05), ("params.sharpness", 20.0)],
        ),
        ("slip", &[("params.scuff", 0.0)]),
        ("slip", &[("params.scuff", 0.0), ("params.steps", 0.0)]),
        ("walker", &[("params.swing_angle", 1.2)]),
        (
            "bouncing-ball",
            &[("params.amplitude", 0.3), ("params.wavenumber", 8.0), ("params.e", 0.7)],
        ),
        ("bouncing-mass", &[("params.e", 0.4)]),
    ];
    let mut rng = Lcg(0x57c7);
    for (name, overrides) in cases {
        let builtin = sac_models::model(name).unwrap();
        let file = sac_modelfile::load(file_of(name), Origin::BuiltIn).unwrap();
        let sets: Vec<(String, Value)> = overrides.iter().map(|(k, v)| (k.to_string(), Value::Num(*v))).collect();
        let preset = builtin.resolve(None, &sets).unwrap();
        let (a, b) = (builtin.model(&preset).unwrap(), file.model(&preset).unwrap());
        let (n, m) = (a.states(), a.controls());
        let scuff_off = *name == "slip" && preset.param("scuff") == 0.0;
        if scuff_off {
            assert_eq!((a.locations(), b.locations()), (2, 3), "{name} {overrides:?}");
        } else {
            assert_eq!(a.locations(), b.locations(), "{name} {overrides:?}");
        }
        for _ in 0..500 {
            let mut x = rng.vec(n, 2.0);
            if *name == "slip" {
                // Body and toe over the stairs (edges at i * run).
                let span = preset.param("steps").max(1.0) * preset.param("run");
                x[0] = span * (0.5 + 0.75 * x[0]);
                x[6] = x[0] + 0.5 * x[6];
            }
            let u = rng.vec(m, 3.0);
            let t = 5.0 * rng.next().abs();
            same_at(
                &*a,
                &*b,
                a.locations() as u16,
                &x,
                &u,
                t,
                &format!("{name} {overrides:?}"),
            );
        }
    }
}

/// A tiered bind (the default) computes the tape's bits before its native
/// code lands and the same bits after: the switch changes no action.
fn tiered_matches_the_tape<const N: usize, const M: usize>(name: &str) {
    use sac_core::{Matrix, Model, Vector};
    use sac_modelfile::eval::Backend;
    use sac_modelfile::model::FileModel;
    use std::sync::Arc;
    let program = Arc::new(sac_modelfile::compile(file_of(name)).unwrap());
    let entry = sac_modelfile::load(file_of(name), Origin::BuiltIn).unwrap();
    let preset = entry.default_preset();
    let tape = FileModel::<N, M>::bind_with(&program, &preset, Backend::Tape).unwrap();
    // A program of its own, so the tiered bind is not the tape's cached one.
    let program2 = Arc::new(sac_modelfile::compile(file_of(name)).unwrap());
    let tiered = FileModel::<N, M>::bind_with(&program2, &preset, Backend::Tiered).unwrap();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let mut rng = Lcg(0x71e);
    let mut compare = |stage: &str| {
        for _ in 0..100 {
            let x = Vector::<N>::from_column_slice(&rng.vec(N, 2.0));
            let u = Vector::<M>::from_column_slice(&rng.vec(M, 3.0));
            let t = rng.next().abs();
            for q in 0..tape.locations() as u16 {
                let ctx = format!("{name} {stage} q={q}");
                let same = |a: &[f64], b: &[f64], what: &str| assert_eq!(bits(a), bits(b), "{what} {ctx}");
                same(
                    tape.dynamics(t, q, &x, &u).as_slice(),
                    tiered.dynamics(t, q, &x, &u).as_slice(),
                    "f",
                );
                let (a, b) = (tape.affine_jacobian(t, q, &x, &u), tiered.affine_jacobian(t, q, &x, &u));
                same(a.0.as_slice(), b.0.as_slice(), "g");
                same(a.1.as_slice(), b.1.as_slice(), "h");
                same(a.2.as_slice(), b.2.as_slice(), "D_x f");
                let (ja, jb): (Matrix<N, N>, Matrix<N, N>) =
                    (tape.jacobian(t, q, &x, &u), tiered.jacobian(t, q, &x, &u));
                same(ja.as_slice(), jb.as_slice(), "jacobian");
                for k in 0..tape.guard_count(q) {
                    same(&[tape.guard(t, q, k, &x)], &[tiered.guard(t, q, k, &x)], "guard");
                    let (ra, rb) = (tape.reset(t, q, k, &x), tiered.reset(t, q, k, &x));
                    assert_eq!(ra.0, rb.0, "reset target {ctx}");
                    same(ra.1.as_slice(), rb.1.as_slice(), "reset");
                    same(
                        tape.reset_jacobian(t, q, k, &x).as_slice(),
                        tiered.reset_jacobian(t, q, k, &x).as_slice(),
                        "reset jacobian",
                    );
                }
            }
        }
    };
    compare("before the switch");
    if sac_modelfile::eval::JIT_AVAILABLE {
        assert!(
            tiered.bound().wait_native(std::time::Duration::from_secs(30)),
            "{name}: the native code never landed"
        );
    }
    assert!(!tape.bound().is_native(), "{name}: the tape backend stays on the tape");
    compare("after the switch");
}

#[test]
fn a_tiered_bind_gives_the_tapes_bits_before_and_after_its_native_code_lands() {
    tiered_matches_the_tape::<8, 3>("slip");
    tiered_matches_the_tape::<4, 2>("bouncing-ball");
    tiered_matches_the_tape::<3, 2>("diff-drive");
    tiered_matches_the_tape::<4, 1>("pendubot");
}
