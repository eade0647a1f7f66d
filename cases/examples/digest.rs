//! A digest of every case's closed loop: the bits of every plant sample and
//! committed action, hashed, with the line-search trials per step and the
//! counts of step statuses. Two builds
//! whose digests agree applied the same actions to the same plants; a change
//! meant to make the step cheaper without changing what it applies is checked
//! by running this before and after it.
//!
//! `cargo run --release -p sac-cases --example digest [CASE ...]`

use std::collections::BTreeMap;
use std::hash::{DefaultHasher, Hasher};

use sac_cases::{case, cases, run_in_process};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let ids: Vec<String> = if args.is_empty() {
        let mut v: Vec<String> = cases().into_iter().map(|c| c.id.to_string()).collect();
        // The wavy floor, three grid points of cp-740 and one random SLIP
        // trial (standing for their sweeps).
        v.extend(
            [
                "ball-wavy",
                "cp-740/0/0",
                "cp-740/6/20",
                "cp-740/13/31",
                "slip-random/3",
            ]
            .map(String::from),
        );
        v
    } else {
        args
    };
    println!(
        "{:<16} {:>16} {:>6} {:>7}  statuses",
        "case", "digest", "steps", "trials"
    );
    for id in ids {
        let Some(c) = case(&id) else {
            eprintln!("unknown case {id}");
            std::process::exit(2);
        };
        let trace = run_in_process(&c.setup()).expect("case runs");
        let mut h = DefaultHasher::new();
        for p in &trace.plant {
            h.write_u64(p.t.to_bits());
            h.write_u16(p.q);
            p.x.iter().chain(&p.u).for_each(|v| h.write_u64(v.to_bits()));
        }
        let mut statuses = BTreeMap::new();
        let mut trials = 0u64;
        for s in &trace.steps {
            trials += u64::from(s.iterations);
            *statuses.entry(s.status.name()).or_insert(0u32) += 1;
            if let Some((u, tau, lambda)) = &s.action {
                u.iter().chain([tau, lambda]).for_each(|v| h.write_u64(v.to_bits()));
            }
        }
        h.write_u64(trace.metric.to_bits());
        let st: Vec<String> = statuses.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let per_step = trials as f64 / trace.steps.len().max(1) as f64;
        println!(
            "{id:<16} {:>16x} {:>6} {per_step:>7.2}  {}",
            h.finish(),
            trace.steps.len(),
            st.join(", ")
        );
    }
}
