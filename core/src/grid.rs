//! Prediction grids: a uniform step anchored at t₀, with every instant where the
//! control switches (the schedule's edges, t₀ + t_calc, an action's edges) made a
//! node, so the control is constant on every integration step and fixed-step RK4
//! keeps its fourth order.

/// Breaks closer than this fraction of a step to a uniform node replace that node,
/// so no step is shorter than a quarter of the nominal step (or longer than 1.25×).
const SNAP: f64 = 0.25;

/// Fills `out` with increasing node times from `start` to `end`: the uniform grid
/// t₀ + k·h inside (start, end) merged with `breaks` (sorted, deduplicated by the
/// caller or here), uniform nodes within `SNAP·h` of a break dropped.
pub(crate) fn fill_plan(out: &mut Vec<f64>, t0: f64, h: f64, start: f64, end: f64, breaks: &[f64]) {
    out.clear();
    out.push(start);
    // A few units in the last place of the plan's times (not a fixed fraction
    // of |t|, which at UNIX times would exceed a step).
    let tiny = crate::sac::time_tol(end.abs().max(start.abs()));
    let snap = SNAP * h;
    let mut bi = breaks.partition_point(|&b| b <= start + tiny);
    let mut k = ((start - t0) / h).floor() as i64 + 1;
    let mut last_uniform = false;
    loop {
        let u = t0 + k as f64 * h;
        let b = breaks.get(bi).copied().filter(|&b| b < end - tiny);
        let u_ok = u < end - tiny;
        match (b, u_ok) {
            (None, false) => break,
            (Some(b), _) if !u_ok || b <= u => {
                push_node(out, b, tiny);
                last_uniform = false;
                bi += 1;
                if u_ok && u - b < snap {
                    k += 1;
                }
            }
            (b, _) => {
                // u comes first; a break just after it replaces it.
                if !matches!(b, Some(b) if b - u < snap) && u > start + snap {
                    push_node(out, u, tiny);
                    last_uniform = true;
                }
                k += 1;
            }
        }
    }
    if last_uniform && out.len() > 1 && end - out[out.len() - 1] < snap {
        out.pop();
    }
    push_node(out, end, tiny);
}

#[inline]
fn push_node(out: &mut Vec<f64>, t: f64, tiny: f64) {
    if let Some(&last) = out.last()
        && t <= last + tiny
    {
        return;
    }
    out.push(t);
}

/// Sorts and deduplicates a small break list in place (no allocation).
pub(crate) fn sort_breaks(b: &mut Vec<f64>) {
    b.sort_unstable_by(f64::total_cmp);
    b.dedup();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(t0: f64, h: f64, s: f64, e: f64, br: &[f64]) -> Vec<f64> {
        let mut v = Vec::new();
        fill_plan(&mut v, t0, h, s, e, br);
        v
    }

    fn check(v: &[f64], h: f64, br: &[f64], s: f64, e: f64) {
        assert_eq!(v[0], s);
        assert_eq!(*v.last().unwrap(), e);
        for w in v.windows(2) {
            assert!(w[1] > w[0], "{v:?}");
            assert!(w[1] - w[0] <= (1.0 + SNAP) * h + 1e-12, "step too long in {v:?}");
        }
        for &b in br {
            if b > s && b < e {
                assert!(v.contains(&b), "break {b} missing in {v:?}");
            }
        }
    }

    #[test]
    fn uniform_grid_without_breaks() {
        let v = plan(0.0, 0.1, 0.0, 1.0, &[]);
        assert_eq!(v.len(), 11);
        check(&v, 0.1, &[], 0.0, 1.0);
    }

    #[test]
    fn breaks_become_nodes_and_snap() {
        for br in [
            vec![0.001],
            vec![0.05, 0.3],
            vec![0.099, 0.101],
            vec![0.95],
            vec![0.2, 0.2000001],
        ] {
            let v = plan(0.0, 0.1, 0.0, 1.0, &br);
            check(&v, 0.1, &br, 0.0, 1.0);
        }
    }

    #[test]
    fn partial_plan_aligns_with_the_anchor() {
        let v = plan(0.0, 0.1, 0.33, 1.0, &[0.5]);
        check(&v, 0.1, &[0.5], 0.33, 1.0);
        assert!(v.contains(&0.4) || v.iter().any(|t| (t - 0.4).abs() < 1e-12));
        assert!(v.iter().any(|t| (t - 0.7).abs() < 1e-12));
    }

    #[test]
    fn horizon_not_a_multiple_of_the_step() {
        let v = plan(0.0, 0.1, 0.0, 0.28, &[0.001]);
        check(&v, 0.1, &[0.001], 0.0, 0.28);
    }
}
