//! `sac plot`: a recording drawn like `paper-cases` draws a case: one panel per
//! state (angles wrapped), each control as applied with the action windows,
//! the predicted costs, and the compute time and latency of every step.

use std::path::{Path, PathBuf};

use sac_cases::plot::{Series, panels, wrap_angle};
use sac_client::ActionSchedule;
use sac_record::Recording;

/// Draws `rec` into the SVG file `out`.
pub fn plot(rec: &Recording, out: &Path) -> anyhow::Result<()> {
    let s = &rec.session;
    let states: Vec<_> = rec.states().collect();
    let actions: Vec<_> = rec.actions().collect();
    let mut out_panels: Vec<(String, Vec<Series>)> = Vec::new();
    for (i, name) in s.state_names.iter().enumerate() {
        let angle = s.angles.get(i).copied().unwrap_or(false);
        let pts = states
            .iter()
            .filter_map(|r| r.x.get(i).map(|&x| (r.t, if angle { wrap_angle(x) } else { x })))
            .collect();
        out_panels.push((name.clone(), vec![(String::new(), pts)]));
    }
    // The control the plant applied: the newest action wins where windows
    // overlap (the SDK's own schedule), sampled at every switch.
    let nu = s.control_names.len();
    let mut schedule = ActionSchedule::new(nu);
    for a in &actions {
        schedule.insert(&a.to_action(), a.t0);
    }
    let (t0, t1) = match (states.first(), states.last()) {
        (Some(a), Some(b)) => (a.t, b.t),
        _ => (0.0, 0.0),
    };
    let mut times = vec![t0];
    schedule.switch_times(t0, t1, |t| times.push(t));
    times.push(t1);
    let mut u = vec![0.0; nu];
    for (k, name) in s.control_names.iter().enumerate() {
        let mut applied = Vec::with_capacity(2 * times.len());
        for w in times.windows(2) {
            schedule.control(w[0], &mut u);
            applied.push((w[0], u[k]));
            applied.push((w[1], u[k]));
        }
        let mut windows = Vec::new();
        for a in &actions {
            if let Some(&v) = a.u.get(k) {
                let (lo, hi) = (a.tau - 0.5 * a.lambda, a.tau + 0.5 * a.lambda);
                windows.extend([(lo, 0.0), (lo, v), (hi, v), (hi, 0.0)]);
            }
        }
        out_panels.push((
            name.clone(),
            vec![("applied".into(), applied), ("actions".into(), windows)],
        ));
    }
    let finite = |f: fn(&sac_record::ActionRecord) -> f64| -> Vec<(f64, f64)> {
        actions
            .iter()
            .map(|a| (a.t0, f(a)))
            .filter(|p| p.1.is_finite())
            .collect()
    };
    out_panels.push((
        "cost".into(),
        vec![
            ("J_init".into(), finite(|a| a.j_init)),
            ("J_pred".into(), finite(|a| a.j_pred)),
        ],
    ));
    out_panels.push((
        "µs".into(),
        vec![
            ("compute".into(), finite(|a| a.compute_us as f64)),
            ("latency".into(), finite(|a| a.latency_us.unwrap_or(f64::NAN))),
        ],
    ));
    let title = format!(
        "{} / {}: session {} on {} ({} states, {} actions)",
        s.model,
        s.preset,
        s.session,
        s.server,
        states.len(),
        actions.len()
    );
    panels(out, &title, &out_panels).map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", out.display()))
}

/// `FILE.mcap` → `FILE.svg`.
pub fn default_out(file: &Path) -> PathBuf {
    file.with_extension("svg")
}
