//! `paper-cases`: runs the SAC paper's cases in process and reports them.
//!
//! Prints a table (case, pass, cost, final error, steps, compute, per-step
//! p50/p99), writes each trajectory as CSV and an SVG plot per case (unless
//! `--no-csv`, `--no-plot`), and with `--json` prints one JSON object per case
//! instead of the table.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use sac_cases::case::{Check, Limit};
use sac_cases::report::{self, Row};
use sac_cases::{case, cases, plot, sweep};
use sac_models::Value;

/// The exit codes and the log default, as `--help` ends (README.md,
/// "Command-line conventions", has the table for every binary).
const AFTER_HELP: &str = "\
Logs: none (no RUST_LOG); progress goes to stderr, except with --json.

Exit status:
  0  success: every case run passes (a case known not to reproduce as printed
     is reported, not failed)
  1  criterion not met: a case fails its checks, or its run ends in an error
  2  usage error: a bad flag, value or configuration (an unknown case, a
     malformed --set, an override a case does not take, a model file that
     does not compile); or no verdict: the --out directory cannot be created";

/// The runs that are not one registry case: the sweeps and the mass-1d
/// analysis, each with the registry case it follows in the default order.
const EXTRA: [(&str, &str); 3] = [
    ("cp-740", "cp-1khz"),
    ("mass-1d", "acrobot"),
    ("slip-random", "slip-paper"),
];

/// Every case a run without --case runs, in order: the registry's cases
/// (`sac_cases::cases()`), with the sweeps and mass-1d after their kin.
fn all_cases() -> Vec<String> {
    let mut out = Vec::new();
    for c in cases() {
        out.push(c.id.to_string());
        out.extend(
            EXTRA
                .iter()
                .filter(|(_, after)| *after == c.id)
                .map(|(id, _)| id.to_string()),
        );
    }
    // One whose anchor left the registry still runs, last.
    for (id, _) in EXTRA {
        if !out.iter().any(|o| o == id) {
            out.push(id.to_string());
        }
    }
    out
}

/// The command's long description, with every case it runs (from the registry).
fn long_about() -> String {
    format!(
        "Run the paper's cases (its section III) and report pass/fail, cost and compute.\n\n\
         Cases (all of them, in this order, without --case): {}. cp-740 is the \
         740-point initial-condition sweep (cp-740/I/J runs one point), slip-random \
         the {} seeded SLIP trials (slip-random/I runs one); `--list` describes each. \
         Parameters come from the model registry's presets; `--set` overrides them \
         for experiments.",
        all_cases().join(", "),
        case::SLIP_TRIALS
    )
}

/// Run the paper's cases (its section III) and report pass/fail, cost and compute.
#[derive(Parser, Debug)]
#[command(version, long_about = long_about(), after_help = AFTER_HELP)]
struct Args {
    /// Run only this case (repeatable). `cp-740/I/J` runs one grid point,
    /// `slip-random/I` one trial.
    #[arg(long = "case", value_name = "ID")]
    cases: Vec<String>,
    /// Print one JSON object per case (an array) instead of the table.
    #[arg(long)]
    json: bool,
    /// Directory for CSVs and plots.
    #[arg(long, value_name = "DIR", default_value = "out/paper-cases")]
    out: PathBuf,
    /// Write no SVG plot.
    #[arg(long, alias = "no-plots")]
    no_plot: bool,
    /// Write no CSV.
    #[arg(long)]
    no_csv: bool,
    /// Run this many grid points of cp-740 (a fixed subsample spread over the
    /// grid) instead of all 740.
    #[arg(long, value_name = "N")]
    ic: Option<usize>,
    /// Worker threads for the cp-740 sweep (0 = every core).
    #[arg(long, value_name = "N", default_value_t = 0)]
    jobs: usize,
    /// Override a preset field of every case run, KEY=VALUE (repeatable;
    /// VALUE is a number, true/false, [a,b,…] or a name), e.g. `--set sac.dt=0.02`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// List the cases and exit.
    #[arg(long)]
    list: bool,
    /// Run the cases of the model this model file defines (docs/models.md)
    /// from the file instead of the compiled model: the file must carry the
    /// cases' presets (the built-ins re-expressed in models/files do). Without
    /// --case, every single-run case of that model; the sweeps (cp-740,
    /// slip-random) and mass-1d always use the compiled models.
    #[arg(long, value_name = "FILE")]
    model_file: Option<PathBuf>,
}

/// One `--set KEY=VALUE`, parsed strictly: the rules of
/// `sac_proto::Param::parse_assignment` (which `sac replay --set` and
/// `sac-plant --set` use; this crate does not depend on sac-proto), so a
/// malformed item is an error naming it, never dropped.
fn parse_set(s: &str) -> Result<(String, Value), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("expected KEY=VALUE, got {s:?}"))?;
    let (k, v) = (k.trim(), v.trim());
    if k.is_empty() {
        return Err(format!("expected KEY=VALUE, got {s:?}: the key is empty"));
    }
    let value = match v {
        "true" | "false" => Value::Bool(v == "true"),
        _ => match (v.parse::<f64>(), v.strip_prefix('[').and_then(|i| i.strip_suffix(']'))) {
            (Ok(x), _) => Value::Num(x),
            (Err(_), Some(inner)) => Value::List(
                inner
                    .split(',')
                    .map(str::trim)
                    .filter(|e| !e.is_empty())
                    .map(|e| {
                        e.parse::<f64>()
                            .map_err(|_| format!("{k}: {e:?} in {v} is not a number"))
                    })
                    .collect::<Result<_, _>>()?,
            ),
            (Err(_), None) => Value::Text(v.to_string()),
        },
    };
    Ok((k.to_string(), value))
}

fn main() -> ExitCode {
    let args = Args::parse();
    if args.list {
        for c in cases() {
            println!("{:<11} {}", c.id, c.title);
        }
        println!(
            "{:<11} III-A3 sensitivity to initial conditions: 740 grid points (cp-740/I/J for one)",
            "cp-740"
        );
        println!(
            "{:<11} V-A variations, adjoint and sensitivity through one impact (Fig. 10-12)",
            "mass-1d"
        );
        println!(
            "{:<11} V-C SLIP from {} seeded random starts and goals (slip-random/I for one)",
            "slip-random",
            case::SLIP_TRIALS
        );
        return ExitCode::SUCCESS;
    }
    let mut overrides = Vec::new();
    for s in &args.sets {
        match parse_set(s) {
            Ok(kv) => overrides.push(kv),
            Err(e) => {
                eprintln!("--set: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let mut wanted: Vec<String> = if args.cases.is_empty() {
        all_cases()
    } else {
        args.cases.clone()
    };
    wanted.dedup();
    let file_entry = match &args.model_file {
        None => None,
        Some(path) => {
            let loaded = std::fs::read_to_string(path).map_err(|e| e.to_string()).and_then(|t| {
                sac_modelfile::load(&t, sac_models::Origin::File(path.display().to_string())).map_err(|e| e.to_string())
            });
            match loaded {
                Ok(e) => Some(std::sync::Arc::new(e)),
                Err(e) => {
                    eprintln!("{}: {e}", path.display());
                    return ExitCode::from(2);
                }
            }
        }
    };
    if let Some(entry) = &file_entry {
        let name = entry.info.name.clone();
        let explicit = !args.cases.is_empty();
        wanted.retain(|id| {
            let of_model = case(id).is_some_and(|c| c.model == name);
            if explicit && !of_model {
                eprintln!("{id}: not a single-run case of {name:?}; skipped (--model-file)");
            }
            of_model
        });
        if wanted.is_empty() {
            eprintln!("no single-run case uses the model {name:?}");
            return ExitCode::from(2);
        }
    }
    let with_file = |mut c: sac_cases::Case| {
        c.model_file = file_entry.clone();
        c
    };
    // Refuse overrides that do not apply before running anything (the sweeps
    // would otherwise fail inside their worker threads).
    for id in &wanted {
        let probe = match id.as_str() {
            "cp-740" => Some(case::ic_case(0, 0)),
            "slip-random" => Some(case::slip_trial(0)),
            "mass-1d" => None,
            other => case(other).map(with_file),
        };
        if let Some(mut c) = probe {
            c.overrides.extend(overrides.iter().cloned());
            let built = c.try_setup().and_then(|s| s.entry.controller(&s.preset).map(|_| ()));
            if let Err(e) = built {
                eprintln!("{id}: {e}");
                return ExitCode::from(2);
            }
        }
    }
    if (!args.no_plot || !args.no_csv)
        && let Err(e) = std::fs::create_dir_all(&args.out)
    {
        // No verdict: exit 2, not 1 (1 is "a case fails").
        eprintln!("cannot create {}: {e}", args.out.display());
        return ExitCode::from(2);
    }
    let mut rows = Vec::new();
    for id in &wanted {
        let row = if id == "cp-740" {
            run_sweep(&args, &overrides)
        } else if id == "slip-random" {
            run_slip_trials(&args, &overrides)
        } else if id == "mass-1d" {
            Ok(run_mass_1d(&args))
        } else {
            let Some(mut c) = case(id).map(with_file) else {
                eprintln!("unknown case {id:?}; --list shows them");
                return ExitCode::from(2);
            };
            c.overrides.extend(overrides.iter().cloned());
            if !args.json {
                eprintln!("running {id} ({:.0} s simulated)...", c.duration);
            }
            let setup = match c.try_setup() {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("{id}: {e}");
                    return ExitCode::from(2);
                }
            };
            let trace = match sac_cases::run_in_process(&setup) {
                Ok(t) => t,
                Err(e) => {
                    eprintln!("{id}: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let verdict = c.judge(&trace);
            let mut row = Row::new(&c, &trace, &verdict);
            let file_id = id.replace('/', "_");
            if !args.no_csv {
                match report::write_csv(&args.out, &file_id, &trace) {
                    Ok(p) => row.csv = Some(p),
                    Err(e) => eprintln!("{id}: cannot write CSV: {e}"),
                }
            }
            if !args.no_plot {
                let p = args.out.join(format!("{file_id}.svg"));
                let title = format!(
                    "{} — {} ({})",
                    c.id,
                    c.title,
                    if verdict.pass { "pass" } else { "FAIL" }
                );
                match plot::trace(&p, &title, &trace) {
                    Ok(()) => row.plot = Some(p),
                    Err(e) => eprintln!("{id}: cannot plot: {e}"),
                }
                if c.model == "slip"
                    && let Ok(slip) = sac_models::slip::Slip::of_preset(&setup.preset)
                {
                    let p = args.out.join(format!("{file_id}-path.svg"));
                    if let Err(e) = plot::slip_path(&p, &format!("{} — path over the terrain", c.id), &trace, &slip) {
                        eprintln!("{id}: cannot plot: {e}");
                    }
                }
            }
            Ok(row)
        };
        match row {
            Ok(r) => rows.push(r),
            Err(e) => {
                eprintln!("{id}: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    let passed = rows.iter().filter(|r| r.pass).count();
    let known: Vec<&str> = rows
        .iter()
        .filter(|r| !r.pass && case::DOES_NOT_REPRODUCE.contains(&r.id.as_str()))
        .map(|r| r.id.as_str())
        .collect();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
    } else {
        print!("{}", report::table(&rows));
        println!();
        print!("{}", report::details(&rows));
        println!("{passed}/{} cases pass", rows.len());
        if !known.is_empty() {
            println!(
                "known not to reproduce as printed (reported, not failing the run): {}",
                known.join(", ")
            );
        }
    }
    if passed + known.len() == rows.len() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn run_sweep(args: &Args, overrides: &[(String, Value)]) -> Result<Row, sac_cases::RunError> {
    let points = match args.ic {
        Some(n) => sweep::subsample(n),
        None => sweep::full_grid(),
    };
    let threads = if args.jobs == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    } else {
        args.jobs
    };
    if !args.json {
        eprintln!(
            "running cp-740: {} trajectories of 10 s on {threads} threads...",
            points.len()
        );
    }
    let (results, wall) = sweep::run(&points, overrides, threads, !args.json)?;
    let n = results.len();
    let ok = results.iter().filter(|r| r.converged).count();
    let worst_th = results.iter().map(|r| r.theta_end).fold(0.0, f64::max);
    let worst_om = results.iter().map(|r| r.omega_end).fold(0.0, f64::max);
    let compute: f64 = results.iter().map(|r| r.compute_s).sum();
    let mut ns: Vec<u64> = results.iter().flat_map(|r| r.step_ns.iter().copied()).collect();
    ns.sort_unstable();
    let pct = |p: f64| {
        if ns.is_empty() {
            0.0
        } else {
            ns[sac_cases::trace::nearest_rank(p, ns.len()) - 1] as f64 * 1e-3
        }
    };
    let slowest = results.iter().filter_map(|r| r.settle_s).fold(0.0, f64::max);
    let case = case::ic_case(0, 0);
    let checks = vec![Check::bound(
        "converged",
        ok as f64,
        Limit::AtLeast(n as f64),
        format!("{ok}/{n} converge: |theta(10)| < 1e-3 rad and |theta_dot(10)| < 1e-3 rad/s"),
    )];
    let mut notes = vec![
        format!("worst |theta(10)| = {worst_th:.2e} rad, worst |theta_dot(10)| = {worst_om:.2e} rad/s"),
        format!("slowest to stay within 0.05 rad: {slowest:.2} s"),
        format!(
            "compute {:.3} s per 10 s trajectory; sweep wall {wall:.1} s on {threads} threads",
            compute / n.max(1) as f64
        ),
    ];
    for r in results.iter().filter(|r| !r.converged) {
        notes.push(format!(
            "  not converged: ({:.3}, {:.3}) -> |theta| {:.2e}, |theta_dot| {:.2e}",
            r.x0.0, r.x0.1, r.theta_end, r.omega_end
        ));
    }
    let mut row = Row {
        id: "cp-740".into(),
        title: format!("III-A3 sensitivity to initial conditions ({n} of 740 grid points)"),
        pass: ok == n,
        cost: results.iter().map(|r| r.cost).sum::<f64>() / n.max(1) as f64,
        final_error: worst_th,
        steps: ns.len(),
        compute_s: compute,
        wall_s: wall,
        step_p50_us: pct(50.0),
        step_p99_us: pct(99.0),
        checks,
        notes,
        actions_digest: None,
        paper: case.paper.to_string(),
        csv: None,
        plot: None,
    };
    if !args.no_csv {
        let mut s = String::from("i,j,theta0,theta_dot0,converged,theta_end,theta_dot_end,settle_s,cost,compute_s\n");
        for r in &results {
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{}\n",
                r.i,
                r.j,
                r.x0.0,
                r.x0.1,
                r.converged,
                r.theta_end,
                r.omega_end,
                r.settle_s.map(|t| t.to_string()).unwrap_or_default(),
                r.cost,
                r.compute_s
            ));
        }
        let p = args.out.join("cp-740.csv");
        if std::fs::create_dir_all(&args.out)
            .and_then(|_| std::fs::write(&p, s))
            .is_ok()
        {
            row.csv = Some(p);
        }
    }
    if !args.no_plot {
        let shown: Vec<_> = results.iter().step_by((n / 40).max(1)).collect();
        let series = shown.iter().map(|r| (String::new(), r.theta.clone())).collect();
        let p = args.out.join("cp-740.svg");
        let title = format!(
            "cp-740: theta(t) of {} of {n} initial conditions ({ok}/{n} converge)",
            shown.len()
        );
        if plot::panels(&p, &title, &[("theta [rad]".into(), series)]).is_ok() {
            row.plot = Some(p);
        }
    }
    Ok(row)
}

fn run_slip_trials(args: &Args, overrides: &[(String, Value)]) -> Result<Row, sac_cases::RunError> {
    let n = case::SLIP_TRIALS;
    let threads = if args.jobs == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    } else {
        args.jobs
    };
    if !args.json {
        eprintln!("running slip-random: {n} trials of 10 s on {threads} threads...");
    }
    let (results, wall) = sweep::slip_trials(n, overrides, threads, !args.json)?;
    let ok = results.iter().filter(|r| r.pass).count();
    let compute: f64 = results.iter().map(|r| r.compute_s).sum();
    let longest = results.iter().map(|r| r.wall_s).fold(0.0, f64::max);
    let mut ns: Vec<u64> = results.iter().flat_map(|r| r.step_ns.iter().copied()).collect();
    ns.sort_unstable();
    let pct = |p: f64| {
        if ns.is_empty() {
            0.0
        } else {
            ns[sac_cases::trace::nearest_rank(p, ns.len()) - 1] as f64 * 1e-3
        }
    };
    let checks = vec![
        Check::bound(
            "climbed",
            ok as f64,
            Limit::AtLeast(24.0),
            format!("{ok}/{n} climb without falling (at least 24; the authors' code: 16)"),
        ),
        Check::flag(
            "none_hangs",
            true,
            longest,
            format!("none hangs: the longest trial took {longest:.2} s of wall time"),
        ),
    ];
    let mut notes = vec![format!(
        "compute {:.3} s per 10 s trial; {wall:.1} s wall on {threads} threads",
        compute / n as f64
    )];
    for r in results.iter().filter(|r| !r.pass) {
        notes.push(format!("  trial {} fails:", r.i));
        notes.extend(r.checks.iter().map(|c| format!("    {c}")));
    }
    let case = case::slip_trial(0);
    let mut row = Row {
        id: "slip-random".into(),
        title: format!("V-C SLIP from {n} seeded random starts and goals"),
        pass: ok >= 24,
        cost: f64::NAN,
        final_error: f64::NAN,
        steps: ns.len(),
        compute_s: compute,
        wall_s: wall,
        step_p50_us: pct(50.0),
        step_p99_us: pct(99.0),
        checks,
        notes,
        actions_digest: None,
        paper: case.paper.to_string(),
        csv: None,
        plot: None,
    };
    if !args.no_plot {
        let series = results.iter().map(|r| (String::new(), r.path.clone())).collect();
        let p = args.out.join("slip-random.svg");
        let title = format!("slip-random: body height over x in {n} trials ({ok}/{n} climb)");
        if plot::panels_over(&p, &title, "x [m]", &[("z [m]".into(), series)]).is_ok() {
            row.plot = Some(p);
        }
    }
    Ok(row)
}

fn run_mass_1d(args: &Args) -> Row {
    let started = std::time::Instant::now();
    let m = sac_cases::analysis::mass_1d();
    let wall = started.elapsed().as_secs_f64();
    let checks = m.checks();
    let pass = checks.iter().all(|c| c.pass);
    let mut row = Row {
        id: "mass-1d".into(),
        title: "V-A bouncing mass: variations, hybrid adjoint, Pi and sensitivity (Fig. 10-12)".into(),
        pass,
        cost: m.nu_tf,
        final_error: (m.pi - m.pi_expected).norm(),
        steps: 0,
        compute_s: wall,
        wall_s: wall,
        step_p50_us: 0.0,
        step_p99_us: 0.0,
        checks,
        notes: Vec::new(),
        actions_digest: None,
        paper: "nu(t_f) = 4; impact 0.04 s earlier; Pi of eq. 34; sensitivity changes sign at the impact".into(),
        csv: None,
        plot: None,
    };
    if !args.no_plot {
        let p = args.out.join("mass-1d.svg");
        let v = &m.variations;
        let panels = vec![
            ("z [m] (Fig. 10)".to_string(), m.heights.clone()),
            ("Psi (Fig. 11)".to_string(), vec![v[1].clone(), v[2].clone()]),
            ("cost variation (Fig. 11)".to_string(), vec![v[0].clone(), v[3].clone()]),
            ("sensitivity (Fig. 12)".to_string(), m.sensitivity.clone()),
        ];
        if plot::panels(
            &p,
            "mass-1d: a needle w = -5 at tau = 0.1 s through one impact",
            &panels,
        )
        .is_ok()
        {
            row.plot = Some(p);
        }
    }
    row
}
