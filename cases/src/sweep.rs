//! The cp-740 sweep (Sec. III-A3): 20 × 37 initial conditions, each a 10 s
//! closed loop, spread over every core with progress on stderr.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use sac_core::wrap_angle;

use crate::case::{IC_OMEGA, IC_THETA, converged_740, ic, ic_case};
use crate::run::{RunError, run_in_process};

/// One trajectory of the sweep.
#[derive(Clone, Debug)]
pub struct IcResult {
    /// Grid indices (θ₀, θ̇₀).
    pub i: usize,
    /// Index of θ̇₀.
    pub j: usize,
    /// Initial condition.
    pub x0: (f64, f64),
    /// Whether |θ(10)| < 1e-3 and |θ̇(10)| < 1e-3.
    pub converged: bool,
    /// |θ(10)| (wrapped).
    pub theta_end: f64,
    /// |θ̇(10)|.
    pub omega_end: f64,
    /// First time after which |θ| stays below 0.05 rad.
    pub settle_s: Option<f64>,
    /// The run's metric.
    pub cost: f64,
    /// Controller compute of the run, in seconds.
    pub compute_s: f64,
    /// Step compute times, in ns.
    pub step_ns: Vec<u64>,
    /// θ(t) thinned to 10 ms, for plots of a subsample.
    pub theta: Vec<(f64, f64)>,
}

/// Every grid point, row-major in θ₀.
pub fn full_grid() -> Vec<(usize, usize)> {
    (0..IC_THETA).flat_map(|i| (0..IC_OMEGA).map(move |j| (i, j))).collect()
}

/// A fixed subsample of `n` points spread over the whole grid: a stride through
/// the row-major grid coprime with its width, so every θ₀ and many θ̇₀ appear.
pub fn subsample(n: usize) -> Vec<(usize, usize)> {
    let total = IC_THETA * IC_OMEGA;
    let stride = 19; // coprime with 37 and with 740
    (0..n.min(total))
        .map(|k| (k * stride) % total)
        .map(|p| (p / IC_OMEGA, p % IC_OMEGA))
        .collect()
}

/// Runs the given grid points, with extra preset overrides, on `jobs` threads.
pub fn run(
    points: &[(usize, usize)],
    overrides: &[(String, sac_models::Value)],
    jobs: usize,
    progress: bool,
) -> Result<(Vec<IcResult>, f64), RunError> {
    let started = Instant::now();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .expect("thread pool");
    let done = Arc::new(AtomicUsize::new(0));
    let last_report = Arc::new(Mutex::new(Instant::now()));
    let total = points.len();
    let results: Result<Vec<IcResult>, RunError> = pool.install(|| {
        points
            .par_iter()
            .map(|&(i, j)| {
                let mut case = ic_case(i, j);
                case.overrides.extend(overrides.iter().cloned());
                let trace = run_in_process(&case.setup())?;
                let (converged, theta_end, omega_end) = converged_740(&trace);
                let mut settle = None;
                for s in &trace.plant {
                    if wrap_angle(s.x[0]).abs() <= 0.05 {
                        settle.get_or_insert(s.t);
                    } else {
                        settle = None;
                    }
                }
                let theta = trace
                    .plant
                    .iter()
                    .step_by(10)
                    .map(|s| (s.t, wrap_angle(s.x[0])))
                    .collect();
                let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                if progress {
                    let mut last = last_report.lock().unwrap_or_else(|e| e.into_inner());
                    if last.elapsed() > Duration::from_secs(2) || n == total {
                        *last = Instant::now();
                        let el = started.elapsed().as_secs_f64();
                        let eta = el / n as f64 * (total - n) as f64;
                        eprintln!(
                            "cp-740: {n}/{total} ({:.0}%), {el:.1} s elapsed, ~{eta:.0} s left",
                            100.0 * n as f64 / total as f64
                        );
                    }
                }
                Ok(IcResult {
                    i,
                    j,
                    x0: ic(i, j),
                    converged,
                    theta_end,
                    omega_end,
                    settle_s: settle,
                    cost: trace.metric,
                    compute_s: trace.compute_s(),
                    step_ns: trace.steps.iter().map(|s| s.compute_ns).collect(),
                    theta,
                })
            })
            .collect()
    });
    Ok((results?, started.elapsed().as_secs_f64()))
}

/// One of the SLIP's seeded random trials.
#[derive(Clone, Debug)]
pub struct SlipTrial {
    /// Trial index (the seed).
    pub i: usize,
    /// Whether it climbed without falling (the case's verdict).
    pub pass: bool,
    /// The verdict's checks.
    pub checks: Vec<crate::case::Check>,
    /// Controller compute of the run, in seconds.
    pub compute_s: f64,
    /// Wall-clock time of the whole run (the hang bound), in seconds.
    pub wall_s: f64,
    /// Step compute times, in ns.
    pub step_ns: Vec<u64>,
    /// (x, z) of the body, thinned to 10 ms, for the overview plot.
    pub path: Vec<(f64, f64)>,
}

/// Runs SLIP trials `0..n` (the seeded random starts and goals of case.rs).
pub fn slip_trials(
    n: usize,
    overrides: &[(String, sac_models::Value)],
    jobs: usize,
    progress: bool,
) -> Result<(Vec<SlipTrial>, f64), RunError> {
    let started = Instant::now();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .expect("thread pool");
    let done = AtomicUsize::new(0);
    let results: Result<Vec<SlipTrial>, RunError> = pool.install(|| {
        (0..n)
            .into_par_iter()
            .map(|i| {
                let mut case = crate::case::slip_trial(i);
                case.overrides.extend(overrides.iter().cloned());
                let trace = run_in_process(&case.setup())?;
                let verdict = case.judge(&trace);
                let k = done.fetch_add(1, Ordering::Relaxed) + 1;
                if progress {
                    eprintln!(
                        "slip-random: {k}/{n} (trial {i}: {})",
                        if verdict.pass { "climbs" } else { "FAILS" }
                    );
                }
                Ok(SlipTrial {
                    i,
                    pass: verdict.pass,
                    checks: verdict.checks,
                    compute_s: trace.compute_s(),
                    wall_s: trace.wall_s,
                    step_ns: trace.steps.iter().map(|s| s.compute_ns).collect(),
                    path: trace.plant.iter().step_by(10).map(|s| (s.x[0], s.x[4])).collect(),
                })
            })
            .collect()
    });
    Ok((results?, started.elapsed().as_secs_f64()))
}
