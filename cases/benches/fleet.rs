//! One cp-1khz step when K controllers share a thread, stepped round-robin as
//! a daemon's compute thread steps its sessions: each step finds the others'
//! data in the caches instead of its own. `cargo bench -p sac-cases --bench fleet`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use sac_cases::{case, run_in_process};
use sac_core::{DynController, DynOutcome};
use sac_models::Value;

fn fleet(c: &mut Criterion) {
    let case = case("cp-1khz").unwrap();
    let trace = run_in_process(&case.setup()).unwrap();
    let states = trace.sac_states(2000);
    let mut overrides = case.overrides.clone();
    overrides.push(("terminal".into(), Value::Bool(false)));
    let (entry, preset) = sac_models::resolve(case.model, Some(case.preset), &overrides).unwrap();
    let mut g = c.benchmark_group("fleet");
    for k in [1usize, 16, 100, 400, 1000] {
        let mut ctl: Vec<Box<dyn DynController>> = (0..k).map(|_| entry.controller(&preset).unwrap()).collect();
        let mut out = DynOutcome::default();
        // Controller i replays the trace from its own offset, one state per turn.
        let mut turn = 0usize;
        g.bench_function(format!("{k} controllers"), |b| {
            b.iter(|| {
                let i = turn % k;
                let n = (turn / k + i * 7) % states.len();
                if n == 0 {
                    ctl[i] = entry.controller(&preset).unwrap();
                }
                let (t, x, q) = &states[n];
                ctl[i].step(*t, x, *q, &mut out).unwrap();
                turn += 1;
                black_box(out.j_pred)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, fleet);
criterion_main!(benches);
