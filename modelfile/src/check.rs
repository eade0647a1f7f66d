//! `sac model check`: what a person wants to know about a model file before
//! handing it to a server: that it compiles, what it has, where D_x f is
//! nonzero, that the derived Jacobian agrees with finite differences of f,
//! and what one step costs.

use std::fmt;
use std::sync::Arc;
use std::time::Instant;

use sac_models::Origin;

use crate::compile::compile;
use crate::error::ModelError;
use crate::eval::Backend;
use crate::model::{Bound, entry_with, param_values};

/// The findings on one model file.
#[derive(Clone, Debug)]
pub struct Report {
    /// The equations, readable.
    pub equations: String,
    /// Per location: its name and the structural nonzeros of D_x f (row-major).
    pub sparsity: Vec<(String, Vec<Vec<bool>>)>,
    /// Per location: the size of the program for g, h and D_x f together,
    /// and its unit (tape instructions, or bytes of native code).
    pub tape_len: Vec<(usize, &'static str)>,
    /// Worst relative gap between D_x f and central differences of f, over
    /// random states and controls around each preset's x0.
    pub fd_max_rel: f64,
    /// States and controls tried.
    pub fd_points: usize,
    /// Median time of one SAC step of the default preset from its x0, µs.
    pub step_us: f64,
    /// Compile time (parse, derive, build every preset), µs.
    pub compile_us: f64,
    /// Presets, the default first.
    pub presets: Vec<String>,
}

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Checks a model file: compiles it, then measures.
pub fn check(text: &str) -> Result<Report, ModelError> {
    // Native code before the bind returns (not tiered), so that the step
    // timed below is the native one whatever the model's size.
    let backend = if crate::eval::JIT_AVAILABLE {
        Backend::Jit
    } else {
        Backend::Tape
    };
    let tic = Instant::now();
    let program = Arc::new(compile(text)?);
    let e = entry_with(program.clone(), Origin::Inline, backend)?;
    let compile_us = tic.elapsed().as_secs_f64() * 1e6;
    let (n, m) = (program.n, program.m);
    let sparsity = program
        .locations
        .iter()
        .map(|l| {
            let rows = (0..n)
                .map(|i| {
                    (0..n)
                        .map(|j| program.graph.value(l.jac[j * n + i]) != Some(0.0))
                        .collect()
                })
                .collect();
            (l.name.clone(), rows)
        })
        .collect();
    let presets = e.presets();
    let default = presets[0].clone();
    let bound = Bound::with_backend(
        &program,
        &param_values(&program, &default).map_err(|error| preset_err(&default.name, error))?,
        backend,
    )
    .map_err(|_| ModelError::TooLarge {
        at: crate::error::At {
            path: "(file)".into(),
            pos: None,
        },
        message: "the specialized expressions exceed the node limit".into(),
    })?;
    let tape_len = (0..program.locations.len()).map(|q| bound.flow_size(q)).collect();

    // Finite differences of f against the derived D_x f.
    let mut rng = Lcg(0x5ac_f11e);
    let mut worst: f64 = 0.0;
    let mut points = 0;
    for p in &presets {
        let model = e.model(p).map_err(|error| preset_err(&p.name, error))?;
        for _ in 0..20 {
            let x: Vec<f64> = p.x0.iter().map(|v| v + 0.5 * rng.next()).collect();
            let u: Vec<f64> = (0..m)
                .map(|k| {
                    0.5 * (p.bounds_min[k] + p.bounds_max[k]) + 0.25 * (p.bounds_max[k] - p.bounds_min[k]) * rng.next()
                })
                .collect();
            for q in 0..model.locations() as u16 {
                let a = model.jacobian(0.0, q, &x, &u);
                for j in 0..n {
                    let h = 1e-6 * (1.0 + x[j].abs());
                    let (mut xp, mut xm) = (x.clone(), x.clone());
                    xp[j] += h;
                    xm[j] -= h;
                    let (fp, fm) = (model.dynamics(0.0, q, &xp, &u), model.dynamics(0.0, q, &xm, &u));
                    for i in 0..n {
                        let fd = (fp[i] - fm[i]) / (2.0 * h);
                        let d = a[j * n + i];
                        if fd.is_finite() && d.is_finite() {
                            worst = worst.max((fd - d).abs() / (1.0 + fd.abs().max(d.abs())));
                        }
                    }
                }
                points += 1;
            }
        }
    }

    // One step's time: the median of a few from the default start.
    let mut ctl = e
        .controller(&default)
        .map_err(|error| preset_err(&default.name, error))?;
    let mut out = sac_core::DynOutcome::default();
    let mut times = Vec::new();
    let ts = default.sac.sample_time;
    for k in 0..21 {
        let tic = Instant::now();
        let _ = ctl.step(k as f64 * ts, &default.x0, default.q0, &mut out);
        times.push(tic.elapsed().as_secs_f64() * 1e6);
    }
    times.sort_by(f64::total_cmp);
    Ok(Report {
        equations: crate::show::equations(&program),
        sparsity,
        tape_len,
        fd_max_rel: worst,
        fd_points: points,
        step_us: times[times.len() / 2],
        compile_us,
        presets: presets.iter().map(|p| p.name.clone()).collect(),
    })
}

fn preset_err(name: &str, error: sac_models::PresetError) -> ModelError {
    ModelError::Preset {
        preset: name.to_string(),
        error,
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.equations)?;
        for ((name, rows), (len, unit)) in self.sparsity.iter().zip(&self.tape_len) {
            let nnz: usize = rows.iter().map(|r| r.iter().filter(|&&b| b).count()).sum();
            writeln!(
                f,
                "D_x f in {name:?}: {nnz} structural nonzeros; g, h and D_x f in {len} {unit}"
            )?;
            for r in rows {
                let line: String = r.iter().map(|&b| if b { " x" } else { " ." }).collect();
                writeln!(f, "   {line}")?;
            }
        }
        writeln!(
            f,
            "D_x f vs central differences of f: worst relative gap {:.1e} over {} points ({})",
            self.fd_max_rel,
            self.fd_points,
            if self.fd_max_rel < 1e-5 {
                "agree"
            } else {
                "DISAGREE: check f for kinks or discontinuities"
            }
        )?;
        writeln!(
            f,
            "compile (parse, derive, build {} presets): {:.2} ms",
            self.presets.len(),
            self.compile_us * 1e-3
        )?;
        writeln!(
            f,
            "one SAC step of preset {:?} from x0: {:.1} us (median of 21)",
            self.presets[0], self.step_us
        )
    }
}
