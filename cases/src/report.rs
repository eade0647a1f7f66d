//! Reporting runs: a table for people, JSON for tools, CSV for data.

use std::fmt::Write as _;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::case::{Case, Check, Verdict};
use crate::trace::Trace;

/// One row of the report: a case with what it showed and what it cost.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// Case id.
    pub id: String,
    /// What it reproduces.
    pub title: String,
    /// Whether it shows what the case says it must (case.rs).
    pub pass: bool,
    /// The run's cost (the case's metric; J_pend for cp-1khz).
    pub cost: f64,
    /// Norm of the wrapped tracking error at the end.
    pub final_error: f64,
    /// Controller steps.
    pub steps: usize,
    /// Controller compute, summed over steps, in seconds.
    pub compute_s: f64,
    /// Wall time of the whole closed loop (controller, plant, recording), in seconds.
    pub wall_s: f64,
    /// Median step compute time, in µs.
    pub step_p50_us: f64,
    /// 99th-percentile step compute time, in µs.
    pub step_p99_us: f64,
    /// Each check, typed (name, pass, measured value, limit, detail): the
    /// verdict's for a single run, the sweep's own for cp-740 and
    /// slip-random, the analysis's for mass-1d.
    pub checks: Vec<Check>,
    /// Further lines for people under the checks (a sweep's worst cases,
    /// its compute, the trials that failed).
    pub notes: Vec<String>,
    /// [`Trace::actions_digest`] of a single run, as 16 hex digits: another
    /// implementation of the same loop (the Python package, a networked
    /// plant) compares its actions with it bit for bit. `None` for sweeps.
    pub actions_digest: Option<String>,
    /// The paper's own figures.
    pub paper: String,
    /// Where the trajectory CSV went.
    pub csv: Option<PathBuf>,
    /// Where the plot went.
    pub plot: Option<PathBuf>,
}

impl Row {
    /// The row of a single run.
    pub fn new(case: &Case, trace: &Trace, verdict: &Verdict) -> Self {
        Row {
            id: case.id.to_string(),
            title: case.title.to_string(),
            pass: verdict.pass,
            cost: trace.metric,
            final_error: verdict.final_error,
            steps: trace.steps.len(),
            compute_s: trace.compute_s(),
            wall_s: trace.wall_s,
            step_p50_us: trace.step_percentile_us(50.0),
            step_p99_us: trace.step_percentile_us(99.0),
            checks: verdict.checks.clone(),
            notes: Vec::new(),
            actions_digest: Some(format!("{:016x}", trace.actions_digest())),
            paper: case.paper.to_string(),
            csv: None,
            plot: None,
        }
    }
}

/// The table, as printed.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::new();
    let w = rows.iter().map(|r| r.id.len()).max().unwrap_or(0).max(11);
    let _ = writeln!(
        s,
        "{:<w$} {:<5} {:>10} {:>11} {:>9} {:>11} {:>9} {:>9} {:>9}",
        "case", "pass", "cost", "final err", "steps", "compute s", "wall s", "p50 us", "p99 us"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<w$} {:<5} {:>10.1} {:>11.3e} {:>9} {:>11.4} {:>9.3} {:>9.2} {:>9.2}",
            r.id,
            if r.pass { "PASS" } else { "FAIL" },
            r.cost,
            r.final_error,
            r.steps,
            r.compute_s,
            r.wall_s,
            r.step_p50_us,
            r.step_p99_us
        );
    }
    s
}

/// The checks of every row, for the detail under the table.
pub fn details(rows: &[Row]) -> String {
    let mut s = String::new();
    for r in rows {
        let _ = writeln!(s, "{} — {}\n  paper: {}", r.id, r.title, r.paper);
        for c in &r.checks {
            let _ = writeln!(s, "  {c}");
        }
        for n in &r.notes {
            let _ = writeln!(s, "  {n}");
        }
        if let Some(p) = &r.plot {
            let _ = writeln!(s, "  plot: {}", p.display());
        }
        if let Some(p) = &r.csv {
            let _ = writeln!(s, "  csv:  {}", p.display());
        }
    }
    s
}

/// Writes `<dir>/<id>.csv` (the plant at integration resolution) and
/// `<dir>/<id>-steps.csv` (every controller step); returns the first path.
pub fn write_csv(dir: &Path, id: &str, trace: &Trace) -> io::Result<PathBuf> {
    fs::create_dir_all(dir)?;
    let mut s = String::from("t,q");
    for n in trace.state_names.iter().chain(&trace.control_names) {
        let _ = write!(s, ",{n}");
    }
    s.push('\n');
    for p in &trace.plant {
        let _ = write!(s, "{},{}", p.t, p.q);
        for v in p.x.iter().chain(&p.u) {
            let _ = write!(s, ",{v}");
        }
        s.push('\n');
    }
    let path = dir.join(format!("{id}.csv"));
    fs::write(&path, s)?;

    let mut s = String::from("t0,status");
    for n in &trace.control_names {
        let _ = write!(s, ",{n}");
    }
    s.push_str(",tau,lambda,j_init,j_pred,dj_dlambda,iterations,compute_us\n");
    for st in &trace.steps {
        let _ = write!(s, "{},{}", st.t0, st.status.name());
        match &st.action {
            Some((u, tau, lambda)) => {
                for v in u {
                    let _ = write!(s, ",{v}");
                }
                let _ = write!(s, ",{tau},{lambda}");
            }
            None => {
                for _ in &trace.control_names {
                    s.push(',');
                }
                s.push_str(",,");
            }
        }
        let _ = writeln!(
            s,
            ",{},{},{},{},{:.3}",
            st.j_init,
            st.j_pred,
            st.dj_dlambda,
            st.iterations,
            st.compute_ns as f64 * 1e-3
        );
    }
    fs::write(dir.join(format!("{id}-steps.csv")), s)?;
    Ok(path)
}
