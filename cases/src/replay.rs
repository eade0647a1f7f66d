//! The step bench's models and their states: each case's SAC phase replayed
//! through a controller with the terminal controller off, so a step does the
//! work it does in the case. Shared by `benches/step.rs` (time) and
//! `examples/work.rs` (instructions, under callgrind).

use sac_core::DynController;
use sac_models::Value;

use crate::{case, run_in_process};

/// Preset fields set on top of a case.
pub type Overrides = &'static [(&'static str, f64)];

/// The authors' own line search (200 ms, four halvings), for comparison.
pub const AUTHORS_SEARCH: Overrides = &[("sac.dt_init", 0.2), ("sac.k_max", 4.0)];

/// (label, case, overrides): every case as it runs, the ball over the
/// authors' wavy floor, and the hybrid ones with the authors' line search.
pub const STEP_CASES: [(&str, &str, Overrides); 13] = [
    ("cp-10hz", "cp-10hz", &[]),
    ("cp-1khz", "cp-1khz", &[]),
    ("cp-740", "cp-740", &[]),
    ("pendubot", "pendubot", &[]),
    ("acrobot", "acrobot", &[]),
    ("diff-drive", "diff-drive", &[]),
    ("ball-up", "ball-up", &[]),
    ("ball-down", "ball-down", &[]),
    ("ball-wavy", "ball-wavy", &[]),
    ("slip", "slip", &[]),
    ("slip-ls5", "slip", AUTHORS_SEARCH),
    ("walker", "walker", &[]),
    ("walker-ls5", "walker", AUTHORS_SEARCH),
];

/// A case's SAC states (at most 2000, in order) and fresh controllers for them.
pub struct Replay {
    /// (t, x, q) of each step.
    pub states: Vec<(f64, Vec<f64>, u16)>,
    /// A controller that has stepped nothing yet.
    pub controller: Box<dyn DynController>,
    /// Makes another such controller.
    pub fresh: Box<dyn Fn() -> Box<dyn DynController>>,
}

impl std::fmt::Debug for Replay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Replay")
            .field("states", &self.states.len())
            .finish_non_exhaustive()
    }
}

/// Runs case `id` (cp-740 is its grid point (6, 20)) with `extra` on top and
/// keeps its SAC states.
///
/// # Panics
/// On an unknown id or a case that does not run: the bench's list is fixed.
pub fn replay(id: &str, extra: &[(&str, f64)]) -> Replay {
    let mut c = match id {
        "cp-740" => case::ic_case(6, 20),
        _ => case(id).unwrap(),
    };
    c.overrides
        .extend(extra.iter().map(|(k, v)| (k.to_string(), Value::Num(*v))));
    let trace = run_in_process(&c.setup()).unwrap();
    let states = trace.sac_states(2000);
    let mut overrides = c.overrides.clone();
    overrides.push(("terminal".into(), Value::Bool(false)));
    let (entry, preset) = sac_models::resolve(c.model, Some(c.preset), &overrides).unwrap();
    let fresh = move || entry.controller(&preset).unwrap();
    Replay {
        states,
        controller: fresh(),
        fresh: Box::new(fresh),
    }
}
