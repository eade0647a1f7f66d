//! What the math tests share: one SAC configuration, varied per test.

use sac_core::{AdjointKind, Alpha, ApplyWindow, Fallback, LineSearch, SacConfig, Saturation, TimeSearch};

/// Acting at t₀ (no time search), 10 ms samples, γ = −10, a line search from
/// 0.1 s with six halvings accepting any decrease, the hybrid adjoint.
pub fn config(horizon: f64, dt: f64) -> SacConfig {
    SacConfig {
        horizon,
        dt,
        sample_time: 0.01,
        t_calc: 0.0,
        alpha: Alpha::Relative(-10.0),
        time_search: TimeSearch::Off,
        line_search: LineSearch {
            dt_init: 0.1,
            omega: 0.5,
            k_max: 6,
            dj_min: 0.0,
            dj_min_frac: 0.0,
            fallback: Fallback::LastIfNoWorse,
        },
        saturation: Saturation::Elementwise,
        apply: ApplyWindow::Sample,
        adjoint: AdjointKind::Hybrid,
        max_events: 64,
    }
}
