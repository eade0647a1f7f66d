//! The step bench's work as a fixed amount, for counting instructions where
//! timings are too noisy to compare builds (a VM without hardware counters):
//! one model's replayed states (`sac_cases::replay`), each stepped once by a
//! fresh controller, or each predicted once by a bare rollout.
//!
//! ```sh
//! cargo build --release -p sac-cases --example work
//! valgrind --tool=callgrind --toggle-collect='work::run' \
//!     ./target/release/examples/work cp-1khz step
//! ```
//!
//! counts only what `run` executes (the steps, or the rollouts), the same in
//! every run of a build; `bench/count-step-work.sh` does it for every model
//! and both kinds and prints instructions per step, per rollout and their
//! ratio. Without valgrind it just does the work and prints the count of
//! states.

use std::hint::black_box;

use sac_cases::replay::{Replay, STEP_CASES, replay};
use sac_core::DynOutcome;

#[inline(never)]
fn run(r: &mut Replay, step: bool) -> f64 {
    let mut out = DynOutcome::default();
    let mut acc = 0.0;
    for (t, x, q) in &r.states {
        acc += if step {
            r.controller.step(*t, x, *q, &mut out).unwrap();
            out.j_pred
        } else {
            r.controller.predict(*t, x, *q).unwrap()
        };
    }
    acc
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(label), Some(kind)) = (args.first(), args.get(1)) else {
        eprintln!("usage: work MODEL step|rollout   (MODEL: one of the step bench's labels)");
        std::process::exit(2);
    };
    let Some((_, id, extra)) = STEP_CASES.iter().find(|(l, _, _)| l == label) else {
        eprintln!("unknown model {label}");
        std::process::exit(2);
    };
    let step = match kind.as_str() {
        "step" => true,
        "rollout" => false,
        _ => {
            eprintln!("kind is step or rollout, not {kind}");
            std::process::exit(2);
        }
    };
    let mut r = replay(id, extra);
    black_box(run(&mut r, step));
    println!("{label} {kind} {}", r.states.len());
}
