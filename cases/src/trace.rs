//! What a closed-loop run records: the plant at its own resolution, and every
//! controller step with the action it produced and what it cost to compute.

use sac_core::{DynOutcome, DynPlant, Location, StepStatus};

/// One controller step as seen from the plant's side.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    /// Plant time of the state the step answered.
    pub t0: f64,
    /// The state it answered.
    pub x: Vec<f64>,
    /// Its location.
    pub q: Location,
    /// What the step decided.
    pub status: StepStatus,
    /// The committed action (u, τ, λ), if any.
    pub action: Option<(Vec<f64>, f64, f64)>,
    /// J₁,init (NaN for terminal-controller steps).
    pub j_init: f64,
    /// Predicted J₁ with the action.
    pub j_pred: f64,
    /// dJ₁/dλ⁺ at τ.
    pub dj_dlambda: f64,
    /// Line-search trials.
    pub iterations: u32,
    /// Compute time of the step, in nanoseconds (in-process) or the round trip
    /// (over the network).
    pub compute_ns: u64,
}

impl StepRecord {
    /// A record of an in-process step.
    pub fn from_outcome(t0: f64, x: &[f64], q: Location, o: &DynOutcome, compute_ns: u64) -> Self {
        StepRecord {
            t0,
            x: x.to_vec(),
            q,
            status: o.status,
            action: o
                .has_applied
                .then(|| (o.applied.u.clone(), o.applied.tau, o.applied.lambda)),
            j_init: o.j_init,
            j_pred: o.j_pred,
            dj_dlambda: o.dj_dlambda,
            iterations: o.iterations,
            compute_ns,
        }
    }
}

/// A plant sample at integration resolution: time, location, state, applied control.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantSample {
    /// Time.
    pub t: f64,
    /// Location.
    pub q: Location,
    /// State.
    pub x: Vec<f64>,
    /// Control applied from this instant.
    pub u: Vec<f64>,
}

/// Everything a run records.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// State names.
    pub state_names: Vec<String>,
    /// Control names.
    pub control_names: Vec<String>,
    /// Which states are angles (plotted and judged wrapped).
    pub angles: Vec<bool>,
    /// The plant at its integration resolution.
    pub plant: Vec<PlantSample>,
    /// Every controller step.
    pub steps: Vec<StepRecord>,
    /// The metric the plant integrated (J_pend of eq. 19 with the case's weights).
    pub metric: f64,
    /// Guard crossings the plant took.
    pub events: usize,
    /// Whether the plant reported Zeno chatter or a grazing contact.
    pub zeno: bool,
    /// Whether a grazing contact happened.
    pub grazing: bool,
    /// Wall-clock time of the whole run (controller and plant), in seconds.
    pub wall_s: f64,
}

impl Trace {
    /// Appends the plant's last advance. Its first node is the previous
    /// advance's last one (same time, same state): it is not repeated, but its
    /// control is taken from this advance, since a row's control is the one
    /// integrated from its instant on, and only this advance (under the
    /// schedule the step just committed) applied it. Reading it from the
    /// previous advance gave the control before the step, wrong in about a
    /// quarter of cp-1khz's rows.
    pub fn record_plant(&mut self, plant: &dyn DynPlant) {
        let first = self.plant.is_empty();
        let mut i = 0;
        plant.visit_last(&mut |t, q, x, u| {
            if first || i > 0 {
                self.plant.push(PlantSample {
                    t,
                    q,
                    x: x.to_vec(),
                    u: u.to_vec(),
                });
            } else if let Some(last) = self.plant.last_mut() {
                last.u.clear();
                last.u.extend_from_slice(u);
            }
            i += 1;
        });
    }

    /// The states the controller stepped on while SAC was in charge (not the
    /// terminal controller), the first `max` of them, as (t₀, x, q): what the
    /// benches replay through a fresh controller.
    pub fn sac_states(&self, max: usize) -> Vec<(f64, Vec<f64>, u16)> {
        self.steps
            .iter()
            .filter(|s| s.status != StepStatus::Terminal)
            .take(max)
            .map(|s| (s.t0, s.x.clone(), s.q))
            .collect()
    }

    /// Sum of the step compute times, in seconds.
    pub fn compute_s(&self) -> f64 {
        self.steps.iter().map(|s| s.compute_ns as f64).sum::<f64>() * 1e-9
    }

    /// The p-th percentile (0–100) of step compute times, in microseconds.
    pub fn step_percentile_us(&self, p: f64) -> f64 {
        let mut v: Vec<u64> = self.steps.iter().map(|s| s.compute_ns).collect();
        if v.is_empty() {
            return 0.0;
        }
        v.sort_unstable();
        v[nearest_rank(p, v.len()) - 1] as f64 * 1e-3
    }

    /// The last plant sample.
    pub fn last(&self) -> &PlantSample {
        self.plant.last().expect("a run records at least one sample")
    }

    /// A 64-bit FNV-1a digest of every committed action's bits (u, τ, λ) in
    /// order: equal digests mean bit-identical action sequences.
    pub fn actions_digest(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |v: f64| {
            for b in v.to_bits().to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        };
        for (u, tau, lambda) in self.steps.iter().filter_map(|s| s.action.as_ref()) {
            u.iter().for_each(|v| eat(*v));
            eat(*tau);
            eat(*lambda);
        }
        h
    }

    /// The committed actions in order, as (u, τ, λ): what "the same actions"
    /// means when two runs are compared.
    pub fn actions(&self) -> Vec<(Vec<f64>, f64, f64)> {
        self.steps.iter().filter_map(|s| s.action.clone()).collect()
    }
}

/// The 1-based rank of the p-th percentile (0–100) of `n` sorted samples:
/// nearest rank, ⌈p/100 · n⌉ held to 1..=n, a rank within 1e-9 of a whole
/// number counting as that number. The same definition as the wire side's
/// `sac_proto::stats::rank` (this crate is on the algorithm side and does not
/// depend on it); 1 for `n == 0`, which callers check first.
pub fn nearest_rank(p: f64, n: usize) -> usize {
    let x = p.clamp(0.0, 100.0) * n as f64 / 100.0;
    let whole = x.round();
    let r = if (x - whole).abs() <= 1e-9 * whole.max(1.0) {
        whole
    } else {
        x.ceil()
    };
    (r as usize).clamp(1, n.max(1))
}
