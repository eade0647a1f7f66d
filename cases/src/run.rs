//! The in-process closed loop: step the controller at every sample, integrate
//! the plant under the committed schedule until the next sample, record both.

use std::sync::Arc;
use std::time::Instant;

use sac_core::{DynOutcome, ScheduleOf};
use sac_models::{Metric, ModelEntry, Preset, PresetError};

use crate::trace::{PlantSample, StepRecord, Trace};

/// Why a run could not complete.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The preset does not build.
    #[error(transparent)]
    Preset(#[from] PresetError),
    /// A step or the plant failed.
    #[error("at t = {t}: {source}")]
    Sac {
        /// Plant time.
        t: f64,
        /// The error.
        source: sac_core::SacError,
    },
}

/// A closed-loop simulation to run.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The model.
    pub entry: Arc<ModelEntry>,
    /// The controller's preset.
    pub preset: Preset,
    /// The plant's preset (the same, or with other physical parameters for a
    /// robustness run).
    pub plant: Preset,
    /// What the plant integrates as the run's cost.
    pub metric: Metric,
    /// Simulated time, in seconds.
    pub duration: f64,
}

impl Setup {
    /// Number of samples the run takes.
    pub fn samples(&self) -> usize {
        (self.duration / self.preset.sac.sample_time).round() as usize
    }
}

/// Runs `setup` to the end with the controller in this process.
pub fn run_in_process(setup: &Setup) -> Result<Trace, RunError> {
    let started = Instant::now();
    let mut ctl = setup.entry.controller(&setup.preset)?;
    let mut plant = setup.entry.plant(&setup.plant, &setup.metric)?;
    let ts = setup.preset.sac.sample_time;
    let mut trace = new_trace(setup);
    trace.plant.push(PlantSample {
        t: plant.time(),
        q: plant.location(),
        x: plant.state().to_vec(),
        u: vec![0.0; plant.control_dim()],
    });
    let mut out = DynOutcome::default();
    let mut x = vec![0.0; plant.state_dim()];
    for k in 0..setup.samples() {
        // Sample times are k·t_s, not accumulated sums, so runs do not drift.
        let t0 = k as f64 * ts;
        x.copy_from_slice(plant.state());
        let q = plant.location();
        let tic = Instant::now();
        ctl.step(t0, &x, q, &mut out)
            .map_err(|source| RunError::Sac { t: t0, source })?;
        let ns = tic.elapsed().as_nanos() as u64;
        trace.steps.push(StepRecord::from_outcome(t0, &x, q, &out, ns));
        let end = plant
            .advance((k + 1) as f64 * ts, &ScheduleOf(&*ctl))
            .map_err(|source| RunError::Sac { t: t0, source })?;
        trace.events += end.events;
        trace.zeno |= end.zeno;
        trace.grazing |= end.grazing;
        trace.record_plant(&*plant);
    }
    trace.metric = plant.metric();
    trace.wall_s = started.elapsed().as_secs_f64();
    Ok(trace)
}

/// An empty trace with the model's names.
pub fn new_trace(setup: &Setup) -> Trace {
    let info = &setup.entry.info;
    Trace {
        state_names: info.states.iter().map(|s| s.name.to_string()).collect(),
        control_names: info.controls.iter().map(|c| c.name.to_string()).collect(),
        angles: info.states.iter().map(|s| s.angle).collect(),
        ..Trace::default()
    }
}
