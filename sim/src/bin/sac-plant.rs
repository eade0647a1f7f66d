//! `sac-plant`: simulates plants controlled over Zenoh by `sacd`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use sac_cases::{plot, report};
use sac_client::{Client, CommonArgs, ConnectConfig};
use sac_models::Value;
use sac_sim::{Mode, PlantReport, PlantSpec, run_plant};
use tracing_subscriber::EnvFilter;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum RunMode {
    /// Wait for each action (deterministic; what the tests use).
    Lockstep,
    /// Run on the wall clock; late actions are dropped and counted.
    Realtime,
}

/// The exit codes and the log default, as `--help` ends (README.md,
/// "Command-line conventions", has the table for every binary).
const AFTER_HELP: &str = "\
Logs go to stderr, filtered by RUST_LOG (default: warn).

Exit status:
  0  success: every plant meets its criterion (its case's checks; without
     --case: --goal-tolerance if given, else a run without errors)
  1  criterion not met: a plant fails its checks, or its run ends in an error
  2  usage error: a bad flag, value or configuration (an unknown case, a
     malformed --set, a model file that does not compile); or no verdict:
     no Zenoh session, or no server within --wait-s";

/// Every id `--case` takes, for its help: built from the case registry, so
/// it cannot miss one.
fn case_help() -> String {
    let ids: Vec<&str> = sac_cases::cases().iter().map(|c| c.id).collect();
    format!(
        "Paper case to run, judged like `paper-cases` does: {}; cp-740/I/J (one \
         point of the initial-condition grid, I < {}, J < {}); slip-random/I (one \
         of the {} seeded SLIP trials, I < {}). `paper-cases --list` describes them.",
        ids.join(", "),
        sac_cases::case::IC_THETA,
        sac_cases::case::IC_OMEGA,
        sac_cases::case::SLIP_TRIALS,
        sac_cases::case::SLIP_TRIALS
    )
}

/// Simulate a plant (a registry model with its own integrator) whose controller
/// runs in sacd, over Zenoh.
///
/// `--case ID` runs one of the paper's cases (every id is under --case) and
/// judges it like `paper-cases`; or give `--model` (and `--preset`). Writes the
/// trajectory as CSV and an SVG plot (--no-csv, --no-plot), and prints a
/// summary with the state-to-action round-trip percentiles.
#[derive(Parser, Debug)]
#[command(name = "sac-plant", version, long_about, after_help = AFTER_HELP)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Paper case to run.
    #[arg(long, value_name = "ID", conflicts_with = "model", long_help = case_help())]
    case: Option<String>,
    /// A model file (docs/models.md) to simulate and control: the session
    /// sends it inline, so the server needs no model of that name. Alone, it
    /// runs the file's default preset (or --preset); with --case, the case runs
    /// on the file's model (the file must carry the case's preset).
    #[arg(long, value_name = "FILE", conflicts_with = "model")]
    model_file: Option<PathBuf>,
    /// Registry model to run (instead of a case).
    #[arg(long)]
    model: Option<String>,
    /// Without --case: succeed (exit 0) only if the run ends within this
    /// distance of the preset's goal (Euclidean, angles wrapped).
    #[arg(long, value_name = "TOL")]
    goal_tolerance: Option<f64>,
    /// Preset of --model or --model-file (default: the model's first).
    #[arg(long)]
    preset: Option<String>,
    /// Override a preset field for controller and plant, KEY=VALUE (repeatable;
    /// VALUE is a number, true/false, [a,b,…] or a name), e.g. `--set sac.horizon=0.3`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Override a field for the plant only (robustness), e.g. `--plant-set params.h=2.1`.
    #[arg(long = "plant-set", value_name = "KEY=VALUE")]
    plant_sets: Vec<String>,
    /// Simulated seconds (default: the case's, or 10).
    #[arg(long = "duration-s", alias = "duration", value_name = "S", value_parser = seconds_arg)]
    duration_s: Option<f64>,
    /// Lockstep or real time.
    #[arg(long = "run", value_enum, default_value_t = RunMode::Lockstep)]
    run: RunMode,
    /// Plants to run at once in this process, each with its own session.
    #[arg(long, default_value_t = 1)]
    count: usize,
    /// Server to use (default: the least loaded live one).
    #[arg(long)]
    server: Option<String>,
    /// How long to wait for a server to appear, seconds.
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = seconds_arg)]
    wait_s: f64,
    /// How long a lockstep step waits for its action, milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 5000)]
    step_timeout_ms: u64,
    /// When the server goes, move the session to another live server within
    /// this many milliseconds and keep controlling (0: end the run with an error).
    #[arg(long, value_name = "MS", default_value_t = 5000)]
    failover_ms: u64,
    /// Directory for CSVs and plots.
    #[arg(long, value_name = "DIR", default_value = "out/sac-plant")]
    out: PathBuf,
    /// Write no CSV.
    #[arg(long)]
    no_csv: bool,
    /// Write no SVG plot.
    #[arg(long)]
    no_plot: bool,
    /// The old spelling of --no-csv --no-plot.
    #[arg(long, hide = true)]
    no_files: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Ask the server to record each session to an MCAP file (it must allow
    /// it: record.allow_request; docs/recording.md). The file is named in
    /// the session's status (`sac status SESSION`).
    #[arg(long)]
    record: bool,
}

/// A `-s` flag's value: seconds, a finite number >= 0 (else a usage error, exit 2).
fn seconds_arg(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if Duration::try_from_secs_f64(x).is_ok() => Ok(x),
        _ => Err(format!("expected seconds, a number >= 0, got {s:?}")),
    }
}

/// `--set` and `--plant-set` items, parsed strictly: a malformed one is an
/// error naming it, never dropped.
fn parse_sets(sets: &[String]) -> Result<Vec<(String, Value)>, String> {
    use sac_client::proto::{Param, Value as Wire};
    sets.iter()
        .map(|s| {
            let Param { key, value } = Param::parse_assignment(s)?;
            let value = match value {
                Wire::Num(x) => Value::Num(x),
                Wire::List(l) => Value::List(l),
                Wire::Text(t) => Value::Text(t),
                Wire::Bool(b) => Value::Bool(b),
            };
            Ok((key, value))
        })
        .collect()
}

fn summary_json(i: usize, r: &PlantReport) -> serde_json::Value {
    serde_json::json!({
        "plant": i,
        "session": r.session,
        "server": r.server,
        "success": r.success(),
        "cost": r.trace.metric,
        "steps": r.trace.steps.len(),
        "rtt_us": { "p50": r.rtt_us.p50, "p90": r.rtt_us.p90, "p99": r.rtt_us.p99, "max": r.rtt_us.max },
        "applied": r.applied, "partly_late": r.partly_late, "late": r.late, "errors": r.errors,
        "wall_s": r.trace.wall_s,
        "failovers": r.failovers.iter().map(|f| serde_json::json!({ "t": f.t, "to": f.to, "gap_s": f.gap_s })).collect::<Vec<_>>(),
        "max_gap_s": r.max_gap_s,
        "actions_digest": format!("{:016x}", r.trace.actions_digest()),
        "checks": r.verdict.as_ref().map(|v| v.checks.clone()).unwrap_or_default(),
    })
}

async fn run(args: Args) -> Result<bool, String> {
    let sets = parse_sets(&args.sets)?;
    let plant_sets = parse_sets(&args.plant_sets)?;
    let mode = if args.run == RunMode::Lockstep {
        Mode::Lockstep
    } else {
        Mode::RealTime
    };
    let model_text = match &args.model_file {
        Some(p) => Some(std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?),
        None => None,
    };
    // Compiled here once to fail early with the file's own error.
    let file_entry = match &model_text {
        Some(t) => Some(std::sync::Arc::new(
            sac_modelfile::load(t, sac_models::Origin::Inline).map_err(|e| {
                format!(
                    "{}: {e}",
                    args.model_file
                        .as_ref()
                        .map(|p| p.display().to_string())
                        .unwrap_or_default()
                )
            })?,
        )),
        None => None,
    };
    let model_name = args
        .model
        .clone()
        .or_else(|| file_entry.as_ref().map(|e| e.info.name.clone()));
    let mut spec = match (&args.case, &model_name) {
        (Some(id), _) => {
            let mut case = sac_cases::case(id).ok_or_else(|| format!("unknown case {id:?}"))?;
            if let Some(e) = &file_entry {
                if e.info.name != case.model {
                    return Err(format!(
                        "case {id} is of model {:?}, the file defines {:?}",
                        case.model, e.info.name
                    ));
                }
                case.model_file = Some(e.clone());
            }
            let mut spec = PlantSpec::for_case(case, mode);
            spec.model_text = model_text.clone();
            spec
        }
        (None, Some(m)) => PlantSpec {
            case: None,
            goal_tolerance: args.goal_tolerance,
            record: None,
            model_text: model_text.clone(),
            model: m.clone(),
            preset: args.preset.clone(),
            overrides: vec![],
            plant_overrides: vec![],
            metric: Default::default(),
            duration: 10.0,
            mode,
            step_timeout: Duration::from_secs(5),
            server: None,
            failover: None,
        },
        (None, None) => return Err("give --case, --model or --model-file (see --help)".into()),
    };
    spec.overrides.extend(sets);
    spec.record = args.record.then_some(true);
    if let Some(c) = spec.case.as_mut() {
        c.overrides = spec.overrides.clone();
    }
    spec.plant_overrides = plant_sets;
    if let Some(d) = args.duration_s {
        spec.duration = d;
        if let Some(c) = spec.case.as_mut() {
            c.duration = d;
        }
    }
    spec.step_timeout = Duration::from_millis(args.step_timeout_ms);
    spec.server = args.server.clone();
    spec.failover = (args.failover_ms > 0).then(|| Duration::from_millis(args.failover_ms));

    // Through a router (client mode) zenoh fails at once if it is not up yet:
    // keep trying for as long as we would wait for a server.
    let deadline = std::time::Instant::now() + Duration::from_secs_f64(args.wait_s);
    let client = loop {
        match Client::connect(ConnectConfig::from(&args.common)).await {
            Ok(c) => break c,
            Err(e) if std::time::Instant::now() < deadline => {
                tracing::info!("cannot connect yet ({e}); retrying");
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err(e) => return Err(e.to_string()),
        }
    };
    let server = client
        .wait_for_server(Duration::from_secs_f64(args.wait_s))
        .await
        .map_err(|e| e.to_string())?;
    if !args.json {
        eprintln!(
            "server {} is up ({} sessions); running {} plant(s), {:?}",
            server.server, server.sessions, args.count, mode
        );
    }
    let mut tasks = Vec::new();
    for _ in 0..args.count {
        let (c, s) = (client.clone(), spec.clone());
        tasks.push(tokio::spawn(async move { run_plant(&c, &s).await }));
    }
    let mut all_ok = true;
    let mut json = Vec::new();
    for (i, t) in tasks.into_iter().enumerate() {
        let r = match t.await.map_err(|e| e.to_string())? {
            Ok(r) => r,
            Err(e) => {
                all_ok = false;
                eprintln!("plant {i}: {e}");
                json.push(serde_json::json!({ "plant": i, "success": false, "error": e.to_string() }));
                continue;
            }
        };
        all_ok &= r.success();
        let (csv, svg) = (!args.no_csv && !args.no_files, !args.no_plot && !args.no_files);
        if (csv || svg) && (i == 0 || args.count <= 4) {
            let id = match &args.case {
                Some(c) => c.replace('/', "_"),
                None => spec.model.clone(),
            };
            let id = if args.count > 1 { format!("{id}-{i}") } else { id };
            if let Err(e) = std::fs::create_dir_all(&args.out) {
                eprintln!("plant {i}: cannot create {}: {e}", args.out.display());
            }
            if csv && let Err(e) = report::write_csv(&args.out, &id, &r.trace) {
                eprintln!("plant {i}: cannot write CSV: {e}");
            }
            let title = format!(
                "{id} over the network ({:?}): {}",
                mode,
                if r.success() { "success" } else { "FAILED" }
            );
            if svg && let Err(e) = plot::trace(&args.out.join(format!("{id}.svg")), &title, &r.trace) {
                eprintln!("plant {i}: cannot plot: {e}");
            }
        }
        if args.json {
            json.push(summary_json(i, &r));
        } else {
            println!(
                "plant {i}: session {} on {}: {} — cost {:.1}, {} steps, round trip p50 {:.0} us p99 {:.0} us, late {} (partly {}), errors {}, {:.2} s",
                r.session,
                r.server,
                if r.success() { "success" } else { "FAILED" },
                r.trace.metric,
                r.trace.steps.len(),
                r.rtt_us.p50,
                r.rtt_us.p99,
                r.late,
                r.partly_late,
                r.errors,
                r.trace.wall_s
            );
            for f in &r.failovers {
                println!(
                    "  failover at t = {:.3} s to server {}: {:.3} s without a fresh action",
                    f.t, f.to, f.gap_s
                );
            }
            if !r.failovers.is_empty() {
                println!(
                    "  longest stretch without a fresh action: {:.3} s of plant time",
                    r.max_gap_s
                );
            }
            if let Some(v) = &r.verdict {
                for c in &v.checks {
                    println!("  {c}");
                }
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&json).unwrap_or_default());
    }
    let _ = client.close().await;
    Ok(all_ok)
}

fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn")))
        .with_writer(std::io::stderr)
        // Colour codes only on a terminal: not in journald, files or pipes.
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            // No verdict: exit 2, not 1 (1 is "a criterion is not met").
            eprintln!("sac-plant: {e}");
            return ExitCode::from(2);
        }
    };
    match rt.block_on(run(args)) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("sac-plant: {e}");
            ExitCode::from(2)
        }
    }
}
