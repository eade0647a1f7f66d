//! A model's equations as text, for `sac model show` and `sac model check`.

use std::fmt::Write;

use crate::compile::Program;
use crate::format::{DynamicsDoc, Expr};

fn list(out: &mut String, d: &DynamicsDoc, states: &[String], controls: &[String]) {
    if let Some(f) = &d.f {
        for (s, e) in states.iter().zip(f) {
            let _ = writeln!(out, "    d{s}/dt = {}", e.0);
        }
    }
    if let (Some(g), Some(h)) = (&d.g, &d.h) {
        for (i, s) in states.iter().enumerate() {
            let mut line = g.get(i).map(|e| e.0.clone()).unwrap_or_default();
            for (k, c) in controls.iter().enumerate() {
                if let Some(e) = h.get(i).and_then(|r| r.get(k))
                    && e.0.trim() != "0"
                {
                    let _ = write!(line, " + ({}) * {c}", e.0);
                }
            }
            let _ = writeln!(out, "    d{s}/dt = {line}");
        }
    }
}

fn defs(out: &mut String, indent: &str, d: &[(String, Expr)]) {
    for (k, e) in d {
        let _ = writeln!(out, "{indent}{k} = {}", e.0);
    }
}

/// The equations of a compiled model file, readable.
pub fn equations(p: &Program) -> String {
    let d = &p.doc;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{} ({} states, {} controls{})",
        d.name,
        p.n,
        p.m,
        if p.hybrid { ", hybrid" } else { "" }
    );
    if !d.description.is_empty() {
        let _ = writeln!(out, "  {}", d.description);
    }
    let _ = writeln!(out, "states:");
    for s in &d.states {
        let _ = writeln!(
            out,
            "  {:<12} [{}]{}",
            s.name,
            s.unit,
            if s.angle {
                " angle (errors wrap to [-pi, pi])"
            } else {
                ""
            }
        );
    }
    let _ = writeln!(out, "controls:");
    for c in &d.controls {
        let _ = writeln!(out, "  {:<12} [{}] in [{}, {}]", c.name, c.unit, c.min, c.max);
    }
    if !d.params.is_empty() {
        let _ = writeln!(out, "parameters:");
        for q in &d.params {
            let _ = writeln!(out, "  {:<12} = {} [{}] {}", q.name, q.default, q.unit, q.description);
        }
    }
    if !d.functions.0.is_empty() {
        let _ = writeln!(out, "functions:");
        for (k, f) in &d.functions.0 {
            let _ = writeln!(out, "  {k}({}) = {}", f.args.join(", "), f.expr.0);
        }
    }
    if !d.defs.0.is_empty() {
        let _ = writeln!(out, "definitions:");
        defs(&mut out, "  ", &d.defs.0);
    }
    let states: Vec<String> = d.states.iter().map(|s| s.name.clone()).collect();
    let controls: Vec<String> = d.controls.iter().map(|c| c.name.clone()).collect();
    if let Some(dy) = &d.dynamics {
        let _ = writeln!(out, "dynamics:");
        list(&mut out, dy, &states, &controls);
    }
    for (i, l) in d.locations.iter().enumerate() {
        let _ = writeln!(out, "location {i} {:?}:", l.name);
        defs(&mut out, "    ", &l.defs.0);
        list(&mut out, &l.dynamics, &states, &controls);
        for g in &l.guards {
            let _ = writeln!(out, "    guard {:?}: {} <= 0  ->  {}", g.name, g.guard.0, g.to);
            for b in &g.branches {
                let _ = writeln!(out, "      unless {} > 0: -> {}", b.when.0, b.to);
            }
            if let Some(r) = &g.reset {
                for (s, e) in states.iter().zip(r) {
                    if e.0.trim() != s {
                        let _ = writeln!(out, "      {s}+ = {}", e.0);
                    }
                }
            }
        }
    }
    for (k, pd) in &d.penalties.0 {
        let _ = writeln!(out, "penalty {k:?}({}): {}", pd.params.join(", "), pd.expr.0);
    }
    for (k, pd) in &d.paths.0 {
        let xs: Vec<&str> = pd.x.iter().map(|e| e.0.as_str()).collect();
        let _ = writeln!(
            out,
            "path {k:?}({}) [{:?}]: x_d = [{}]",
            pd.params.join(", "),
            pd.kind,
            xs.join(", ")
        );
    }
    let names: Vec<&str> = d.presets.iter().map(|p| p.name.as_str()).collect();
    let _ = writeln!(out, "presets: {}", names.join(", "));
    out
}
