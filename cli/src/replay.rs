//! `sac replay`: a recording stepped again through sacd's own step code
//! (`sac_server::replay`), with the verdict and, for a what-if, the predicted
//! costs side by side.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use sac_proto::Param;
use sac_record::Recording;
use sac_server::replay::{Report, Row, replay};

/// Reads the recording in `files` (one file: its parts beside it too).
pub fn read(files: &[PathBuf]) -> anyhow::Result<Recording> {
    Ok(match files {
        [one] => Recording::read_with_parts(one)?,
        many => Recording::read(many)?,
    })
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v.filter(|x| x.is_finite()) {
        s += x;
        n += 1;
    }
    if n == 0 { f64::NAN } else { s / n as f64 }
}

fn side_by_side(rows: &[Row]) -> String {
    let ok: Vec<(&sac_proto::ActionMsg, &sac_proto::ActionMsg)> = rows
        .iter()
        .filter_map(|r| r.replayed.as_ref().ok().map(|b| (&r.recorded, b)))
        .collect();
    let applied = |replayed: bool| {
        ok.iter()
            .filter(|(a, b)| if replayed { b } else { a }.status.has_control())
            .count()
    };
    let mut out = String::new();
    let _ = writeln!(out, "{:<28} {:>16} {:>16}", "", "recorded", "replayed");
    let _ = writeln!(
        out,
        "{:<28} {:>16} {:>16}",
        "steps with a control",
        applied(false),
        applied(true)
    );
    for (name, f) in [
        (
            "mean J_init (no action)",
            (|a: &sac_proto::ActionMsg| a.j_init) as fn(&sac_proto::ActionMsg) -> f64,
        ),
        ("mean J_pred (with it)", |a| a.j_pred),
        ("mean J_pred - J_init", |a| a.j_pred - a.j_init),
    ] {
        let _ = writeln!(
            out,
            "{:<28} {:>16.6} {:>16.6}",
            name,
            mean(ok.iter().map(|p| f(p.0))),
            mean(ok.iter().map(|p| f(p.1)))
        );
    }
    out
}

fn first_rows(rows: &[Row], from: usize, n: usize) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>8} {:>10} {:>14} {:>14} {:>14} {:>14}  u recorded / replayed",
        "seq", "t [s]", "J_init rec", "J_init rep", "J_pred rec", "J_pred rep"
    );
    for r in rows.iter().skip(from).take(n) {
        match &r.replayed {
            Ok(b) => {
                let _ = writeln!(
                    out,
                    "{:>8} {:>10.4} {:>14.6} {:>14.6} {:>14.6} {:>14.6}  {:?} / {:?}",
                    r.seq, r.t, r.recorded.j_init, b.j_init, r.recorded.j_pred, b.j_pred, r.recorded.u, b.u
                );
            }
            Err(e) => {
                let _ = writeln!(out, "{:>8} {:>10.4}  replayed step failed: {}", r.seq, r.t, e.message);
            }
        }
    }
    out
}

fn write_csv(path: &Path, rows: &[Row]) -> anyhow::Result<()> {
    let mut s = String::from(
        "seq,t,status_recorded,status_replayed,u0_recorded,u0_replayed,tau_recorded,tau_replayed,lambda_recorded,lambda_replayed,j_init_recorded,j_init_replayed,j_pred_recorded,j_pred_replayed\n",
    );
    for r in rows {
        let a = &r.recorded;
        let (st, u, tau, lambda, ji, jp) = match &r.replayed {
            Ok(b) => (
                b.status.to_string(),
                b.u.first().copied().unwrap_or(f64::NAN),
                b.tau,
                b.lambda,
                b.j_init,
                b.j_pred,
            ),
            Err(e) => (e.code.to_string(), f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN),
        };
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.seq,
            r.t,
            a.status,
            st,
            a.u.first().copied().unwrap_or(f64::NAN),
            u,
            a.tau,
            tau,
            a.lambda,
            lambda,
            a.j_init,
            ji,
            a.j_pred,
            jp
        );
    }
    std::fs::write(path, s).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

/// The report as text.
pub fn describe(rec: &Recording, what_if: &[Param], r: &Report) -> String {
    let s = &rec.session;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "session {} ({} / {}), recorded by {} on {}: {} file(s){}",
        s.session,
        s.model,
        s.preset,
        s.recorder,
        s.server,
        rec.parts,
        if rec.complete {
            ""
        } else {
            ", the last one cut short (read up to where it ends)"
        }
    );
    if let Some(end) = rec.end()
        && end.dropped > 0
    {
        let _ = writeln!(
            out,
            "warning: the recorder dropped {} records; steps after the first gap may not replay",
            end.dropped
        );
    }
    for p in what_if {
        let _ = writeln!(out, "what-if: {} = {}", p.key, sac_proto::to_json_string(&p.value));
    }
    let _ = writeln!(
        out,
        "replayed {} steps ({} parameter updates); {} states the daemon never stepped (a newer one came first); \
         {} steps interrupted at the deadline, not replayed",
        r.steps, r.updates, r.skipped, r.timeouts
    );
    match &r.first {
        None => {
            let _ = writeln!(out, "every action is bit-identical to the recording");
        }
        Some(d) => {
            let _ = writeln!(
                out,
                "{} of {} steps bit-identical; the first difference is at step {} (seq {}, t = {} s), in {}:\n  recorded {}\n  replayed {}",
                r.identical, r.steps, d.step, d.seq, d.t, d.field, d.recorded, d.replayed
            );
            if !what_if.is_empty() {
                let _ = writeln!(out, "\npredicted costs over the steps with an action both ways:");
                out.push_str(&side_by_side(&r.rows));
                let at = r.rows.iter().position(|row| row.seq == d.seq).unwrap_or(0);
                let _ = writeln!(out, "\nfrom the first difference:");
                out.push_str(&first_rows(&r.rows, at, 10));
            }
        }
    }
    out
}

/// `sac replay`: exit 0 when every action is bit-identical, 1 at the first
/// difference.
pub fn run(files: &[PathBuf], sets: &[String], csv: Option<&Path>, json: bool) -> anyhow::Result<ExitCode> {
    let rec = read(files)?;
    let what_if = sets
        .iter()
        .map(|s| Param::parse_assignment(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(anyhow::Error::msg)?;
    let report = replay(&rec, &what_if)?;
    if let Some(p) = csv {
        write_csv(p, &report.rows)?;
    }
    if json {
        let first = report.first.as_ref().map(|d| {
            serde_json::json!({"step": d.step, "seq": d.seq, "t": d.t, "field": d.field,
                "recorded": d.recorded, "replayed": d.replayed})
        });
        let v = serde_json::json!({
            "session": rec.session.session, "model": rec.session.model, "preset": rec.session.preset,
            "steps": report.steps, "identical": report.identical, "skipped": report.skipped,
            "timeouts": report.timeouts, "updates": report.updates, "first_difference": first,
        });
        println!("{v}");
    } else {
        print!("{}", describe(&rec, &what_if, &report));
    }
    Ok(if report.first.is_none() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
