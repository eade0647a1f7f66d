use sac_models::Value;
fn parse(v: &str) -> Value {
    if v == "true" || v == "false" {
        return Value::Bool(v == "true");
    }
    if let Ok(x) = v.parse::<f64>() {
        return Value::Num(x);
    }
    if v.starts_with('[') {
        return Value::List(
            v.trim_matches(|c| c == '[' || c == ']')
                .split(',')
                .map(|s| s.trim().parse().unwrap())
                .collect(),
        );
    }
    Value::Text(v.into())
}
fn main() {
    let mut args = std::env::args().skip(1);
    let id = args.next().unwrap_or("cp-1khz".into());
    let mut c = sac_cases::case(&id).unwrap();
    let mut dur = None;
    for a in args {
        let (k, v) = a.split_once('=').unwrap();
        if k == "duration" {
            dur = Some(v.parse().unwrap());
            continue;
        }
        c.overrides.push((k.into(), parse(v)));
    }
    if let Some(d) = dur {
        c.duration = d;
    }
    let t = sac_cases::run_in_process(&c.setup()).unwrap();
    let v = c.judge(&t);
    println!(
        "{} pass={} metric={:.1} final_err={:.3e} compute={:.4}s wall={:.4}s p50={:.2}us p99={:.2}us",
        id,
        v.pass,
        t.metric,
        v.final_error,
        t.compute_s(),
        t.wall_s,
        t.step_percentile_us(50.0),
        t.step_percentile_us(99.0)
    );
    for c in v.checks {
        println!("  {c}");
    }
    let mut counts = std::collections::BTreeMap::new();
    for s in &t.steps {
        *counts.entry(format!("{:?}", s.status)).or_insert(0) += 1;
    }
    println!("  statuses {counts:?}");
    if std::env::var("TRACE").is_ok() {
        let every: usize = std::env::var("TRACE").unwrap().parse().unwrap_or(10);
        for s in t.steps.iter().step_by(every) {
            println!(
                "{:.3} {:?} x={:?} a={:?} J={:.2}",
                s.t0,
                s.status,
                s.x.iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
                s.action.as_ref().map(|a| (a.0[0], a.1, a.2)),
                s.j_init
            );
        }
    }
}
