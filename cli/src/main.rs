//! `sac`: inspect and manage the SAC servers (`sacd`) of a namespace, and
//! record, replay, plot and view their sessions.
//!
//! Run `sac --help` for the commands, `sac <command> --help` for their flags.

mod plot;
mod record;
mod replay;
mod tap;
mod view;

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{IsTerminal as _, Write as _};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use sac_client::proto::{self, ModelList, Value};
use sac_client::{Client, CommonArgs, ConnectConfig, Percentiles, SessionStatus};

/// The exit codes and the log default, as `--help` ends (README.md,
/// "Command-line conventions", has the table for every binary).
const AFTER_HELP: &str = "\
Logs go to stderr, filtered by RUST_LOG (default: warn).

Exit status:
  0  success; replay: every action is bit-identical; model check: the file compiles
  1  runtime failure: the command cannot do its work (no server answers, an
     unknown session or model, a file that cannot be read or written);
     criterion not met: replay: an action differs; model check: the file does
     not compile
  2  usage error: a bad flag or value (replay: a malformed --set); or no
     verdict: replay: the recording cannot be read or replayed; model check:
     the file cannot be read";

/// Inspect and manage SAC servers (sacd) and their sessions over Zenoh;
/// record, replay, plot and view sessions.
///
/// The network commands query the servers of one namespace (--namespace, or
/// the SAC_NAMESPACE environment variable) through the Zenoh endpoints given
/// with --connect (default tcp/127.0.0.1:7447, sacd's default listen
/// endpoint). `replay`, `plot`, `model check` and `model show` run offline.
#[derive(Parser, Debug)]
#[command(name = "sac", version, propagate_version = true, after_help = AFTER_HELP)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List the models a server offers: states, controls with their default
    /// bounds, presets (the first, marked *, is the default).
    #[command(after_help = AFTER_HELP)]
    Models {
        /// Print the raw ModelList JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// List every server's sessions: the client bound to each (its id, not the owner capability), age, states received, actions sent.
    #[command(after_help = AFTER_HELP)]
    Sessions {
        /// Print the SessionList JSON of every server (a JSON array) instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// List the servers: sessions hosted / maximum, compute load, state and
    /// action rates, uptime.
    #[command(after_help = AFTER_HELP)]
    Servers {
        /// Print the ServerStatus JSON of every server (a JSON array) instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Show one session's status: parameters, counters, compute time and
    /// latency percentiles, last step.
    #[command(after_help = AFTER_HELP)]
    Status {
        /// The session id (see `sac sessions`).
        session: String,
        /// Print the SessionStatus JSON instead.
        #[arg(long)]
        json: bool,
    },
    /// Live table of every session, refreshed until Ctrl-C: states/s and
    /// actions/s, compute p50/p99, latency p99 (microseconds), deadline
    /// misses, skipped and rejected states.
    ///
    /// Rates are counter differences between two refreshes; on the first
    /// refresh they are averages since each session started.
    #[command(after_help = AFTER_HELP)]
    Watch {
        /// Time between refreshes, milliseconds.
        #[arg(long = "interval-ms", value_name = "MS", default_value_t = 1000)]
        interval_ms: u64,
        /// Print one refresh (without clearing the screen) and exit.
        #[arg(long)]
        once: bool,
    },
    /// Model files (docs/models.md): check one, show any model's equations,
    /// register one on a running server or remove it.
    #[command(subcommand)]
    #[command(after_help = AFTER_HELP)]
    Model(ModelCommand),
    /// Record sessions from the client side, to one MCAP file per session
    /// (docs/recording.md): the states the plants put, the actions the
    /// servers put, the parameters in the session's status. For daemons you
    /// do not run; sacd records its own sessions with `record` in its
    /// config or a create request's `"record": true`. Prints progress, and
    /// the files when stopped (Ctrl-C or --for-s).
    #[command(after_help = AFTER_HELP)]
    Record {
        /// Session ids to record (default: every session seen).
        sessions: Vec<String>,
        /// Directory of the files (created if needed).
        #[arg(long, value_name = "DIR", default_value = "recordings")]
        dir: std::path::PathBuf,
        /// Stop after this many seconds (default: at Ctrl-C).
        #[arg(long = "for-s", alias = "for", value_name = "S", value_parser = seconds_arg)]
        duration_s: Option<f64>,
    },
    /// Replay a recording through the controller (sacd's own step code,
    /// offline): rebuild it from the recorded model and parameters, feed it
    /// the recorded states in order with the recorded updates, and compare
    /// every action bit for bit. Exit 0 when all are identical, 1 at the
    /// first difference (printed with the field and both values), 2 when
    /// the file cannot be read or replayed.
    ///
    /// With --set it is a what-if: the same inputs under changed parameters,
    /// with the predicted costs printed side by side.
    #[command(after_help = AFTER_HELP)]
    Replay {
        /// The recording (its parts {id}.1.mcap … beside it are read too), or
        /// all its parts in order.
        #[arg(required = true)]
        files: Vec<std::path::PathBuf>,
        /// Replay with this parameter changed, KEY=VALUE (repeatable; VALUE is
        /// a number, true/false, [a,b,…] or a name), e.g. --set cost.r=[0.5].
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Write every step, recorded beside replayed, to this CSV file.
        #[arg(long, value_name = "FILE")]
        csv: Option<std::path::PathBuf>,
        /// Print the verdict as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Draw a recording as SVG: every state (angles wrapped), each control
    /// as applied with the action windows, the predicted costs J_init and
    /// J_pred, and the compute time and latency of each step. Offline.
    #[command(after_help = AFTER_HELP)]
    Plot {
        /// The recording (and its parts beside it).
        file: std::path::PathBuf,
        /// The SVG file to write (default: FILE with .svg).
        #[arg(long, short, value_name = "SVG")]
        out: Option<std::path::PathBuf>,
    },
    /// Serve live sessions to the Foxglove app (its WebSocket protocol):
    /// states and actions as channels to plot while the plants run. Loopback
    /// by default (the view has no authentication). Prints the URL on stdout.
    #[command(after_help = AFTER_HELP)]
    View {
        /// Session ids to show (default: every session seen). With exactly
        /// one, its topics are /sac/state and /sac/action as in a recording.
        sessions: Vec<String>,
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1")]
        bind: String,
        /// Port to listen on (Foxglove's default; 0 picks a free one).
        #[arg(long, default_value_t = 8765)]
        port: u16,
        /// Stop after this many seconds (default: at Ctrl-C).
        #[arg(long = "for-s", alias = "for", value_name = "S", value_parser = seconds_arg)]
        duration_s: Option<f64>,
    },
    /// Close a session now (the server stops computing for it). Only its
    /// owner can: give the capability its creator got (`SessionInfo.owner`).
    #[command(after_help = AFTER_HELP)]
    Close {
        /// The session id (see `sac sessions`).
        session: String,
        /// The session's owner capability: its session key, 64 hex digits (the request is
        /// tagged with it; the key itself is never sent).
        #[arg(long, env = "SAC_OWNER")]
        owner: String,
    },
}

#[derive(Subcommand, Debug)]
enum ModelCommand {
    /// Compile a model file and report: its equations, the structure of the
    /// derived Jacobian D_x f, its agreement with finite differences of f at
    /// random states, the compile time and the time of one SAC step. Offline:
    /// needs no server. Exit 0 when the file compiles, 1 when it does not, 2
    /// when it cannot be read.
    #[command(after_help = AFTER_HELP)]
    Check {
        /// The model file.
        file: std::path::PathBuf,
    },
    /// Print a model's equations with its sign conventions: a built-in
    /// model's name (its model file is compiled into this program) or a model
    /// file. Offline.
    #[command(after_help = AFTER_HELP)]
    Show {
        /// A built-in model name (see `sac models`) or a model file's path.
        model: String,
    },
    /// Register a model file's model on a running server (for every client of
    /// that server); prints it as the server lists it.
    #[command(after_help = AFTER_HELP)]
    Register {
        /// The model file.
        file: std::path::PathBuf,
        /// The server (default: the least loaded).
        #[arg(long)]
        server: Option<String>,
    },
    /// Remove a model registered over the wire (sessions running on it keep it).
    #[command(after_help = AFTER_HELP)]
    Remove {
        /// The model's name.
        name: String,
        /// The server (default: the least loaded).
        #[arg(long)]
        server: Option<String>,
    },
}

/// The offline model commands but `check` (in `main`, for its exit codes): no
/// Zenoh session at all.
fn model_offline(cmd: &ModelCommand) -> Option<anyhow::Result<String>> {
    match cmd {
        ModelCommand::Show { model } => Some((|| {
            let text = match sac_modelfile::BUILTIN_FILES.iter().find(|(n, _)| n == model) {
                Some((_, t)) => t.to_string(),
                None if std::path::Path::new(model).is_file() => std::fs::read_to_string(model)?,
                None => {
                    let known: Vec<&str> = sac_modelfile::BUILTIN_FILES.iter().map(|(n, _)| *n).collect();
                    anyhow::bail!(
                        "{model:?} is neither a built-in model ({}) nor a file",
                        known.join(", ")
                    )
                }
            };
            let program = sac_modelfile::compile(&text).map_err(|e| anyhow::anyhow!("{model}: {e}"))?;
            Ok(sac_modelfile::show::equations(&program))
        })()),
        _ => None,
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match &cli.command {
        Command::Replay { files, set, csv, json } => {
            return replay::run(files, set, csv.as_deref(), *json).unwrap_or_else(|e| {
                eprintln!("sac replay: {e:#}");
                ExitCode::from(2)
            });
        }
        Command::Model(ModelCommand::Check { file }) => {
            // Judges the file: 1 when it does not compile, 2 when there is no
            // verdict (it cannot be read).
            let text = match std::fs::read_to_string(file) {
                Ok(t) => t,
                Err(e) => {
                    eprintln!("sac: cannot read {}: {e}", file.display());
                    return ExitCode::from(2);
                }
            };
            return match sac_modelfile::check::check(&text) {
                Ok(report) => {
                    print!("{report}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("sac: {}: {e}", file.display());
                    ExitCode::FAILURE
                }
            };
        }
        Command::Plot { file, out } => {
            let out = out.clone().unwrap_or_else(|| plot::default_out(file));
            return match replay::read(std::slice::from_ref(file)).and_then(|r| plot::plot(&r, &out)) {
                Ok(()) => {
                    println!("{}", out.display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("sac plot: {e:#}");
                    ExitCode::FAILURE
                }
            };
        }
        _ => {}
    }
    match run(cli).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sac: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A `-s` flag's value: seconds, a finite number >= 0 (else a usage error, exit 2).
fn seconds_arg(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if Duration::try_from_secs_f64(x).is_ok() => Ok(x),
        _ => Err(format!("expected seconds, a number >= 0, got {s:?}")),
    }
}

fn seconds(s: Option<f64>) -> anyhow::Result<Option<Duration>> {
    s.map(|s| Duration::try_from_secs_f64(s).map_err(|_| anyhow::anyhow!("--for-s takes seconds >= 0, got {s}")))
        .transpose()
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    if let Command::Model(m) = &cli.command
        && let Some(result) = model_offline(m)
    {
        print!("{}", result?);
        return Ok(());
    }
    let client = Client::connect(ConnectConfig::from(&cli.common)).await?;
    let result = command(&client, cli.command).await;
    if let Err(e) = client.close().await {
        tracing::debug!(error = %e, "closing the client");
    }
    result
}

async fn command(client: &Client, command: Command) -> anyhow::Result<()> {
    let mut out = String::new();
    match command {
        Command::Models { json } => {
            let models = client.models().await?;
            if json {
                out = proto::to_json_string(&ModelList { models });
                out.push('\n');
            } else {
                out = models_table(&models);
            }
        }
        Command::Sessions { json } => {
            let lists = client.sessions().await?;
            if json {
                out = proto::to_json_string(&lists);
                out.push('\n');
            } else {
                out = sessions_table(&lists);
            }
        }
        Command::Servers { json } => {
            let servers = client.servers().await?;
            if json {
                out = proto::to_json_string(&servers);
                out.push('\n');
            } else {
                out = servers_table(&servers);
            }
        }
        Command::Status { session, json } => {
            let s = client.session_status(&session).await?;
            if json {
                out = proto::to_json_string(&s);
                out.push('\n');
            } else {
                out = status_text(&s);
            }
        }
        Command::Close { session, owner } => {
            let reply = client.close_session(&session, &owner).await?;
            if !reply.closed {
                anyhow::bail!("server answered but did not close session {session}");
            }
            let _ = writeln!(out, "closed {}", reply.session);
        }
        Command::Model(ModelCommand::Register { file, server }) => {
            let text =
                std::fs::read_to_string(&file).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", file.display()))?;
            let info = client.register_model(server.as_deref(), &text).await?;
            out = models_table(std::slice::from_ref(&info));
        }
        Command::Model(ModelCommand::Remove { name, server }) => {
            let info = client.remove_model(server.as_deref(), &name).await?;
            let _ = writeln!(out, "removed {}", info.name);
        }
        Command::Model(_) => unreachable!("offline model commands return before connecting"),
        Command::Replay { .. } | Command::Plot { .. } => unreachable!("offline: handled in main"),
        Command::Record {
            sessions,
            dir,
            duration_s,
        } => return record::run(client, &sessions, &dir, seconds(duration_s)?).await,
        Command::View {
            sessions,
            bind,
            port,
            duration_s,
        } => {
            return view::run(
                client,
                view::ViewConfig {
                    bind,
                    port,
                    only: sessions,
                    duration: seconds(duration_s)?,
                },
            )
            .await;
        }
        Command::Watch { interval_ms, once } => return watch(client, Duration::from_millis(interval_ms), once).await,
    }
    print!("{out}");
    Ok(())
}

// ---------------------------------------------------------------------------
// watch

/// Counters of one session at one refresh.
struct Seen {
    at: Instant,
    states: u64,
    actions: u64,
}

async fn watch(client: &Client, interval: Duration, once: bool) -> anyhow::Result<()> {
    let mut seen: HashMap<(String, String), Seen> = HashMap::new();
    let mut ticker = tokio::time::interval(interval.max(Duration::from_millis(50)));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = ticker.tick() => {}
            _ = tokio::signal::ctrl_c() => return Ok(()),
        }
        let statuses = match client.session_statuses().await {
            Ok(s) => s,
            Err(e) if once => return Err(e.into()),
            Err(e) => {
                eprintln!("sac: {e}");
                continue;
            }
        };
        let now = Instant::now();
        let table = watch_table(&statuses, &seen, now);
        seen = statuses
            .iter()
            .map(|s| {
                let seen = Seen {
                    at: now,
                    states: s.counters.states,
                    actions: s.counters.actions,
                };
                ((s.server.clone(), s.session.clone()), seen)
            })
            .collect();
        let mut screen = String::new();
        if !once {
            screen.push_str("\x1b[2J\x1b[H"); // clear, cursor home
        }
        let _ = writeln!(
            screen,
            "sac watch  namespace {}  {} session(s){}",
            client.namespace(),
            statuses.len(),
            if once { "" } else { "  (Ctrl-C to quit)" }
        );
        screen.push_str(&table);
        let mut stdout = std::io::stdout().lock();
        stdout.write_all(screen.as_bytes())?;
        stdout.flush()?;
        if once {
            return Ok(());
        }
    }
}

fn watch_table(statuses: &[SessionStatus], seen: &HashMap<(String, String), Seen>, now: Instant) -> String {
    if statuses.is_empty() {
        return "(no sessions)\n".to_owned();
    }
    let mut t = Table::new(&[
        ("SERVER", false),
        ("SESSION", false),
        ("MODEL", false),
        ("STATES/S", true),
        ("ACTIONS/S", true),
        ("COMPUTE_P50_US", true),
        ("COMPUTE_P99_US", true),
        ("LATENCY_P99_US", true),
        ("MISSES", true),
        ("SKIPPED", true),
        ("REJECTED", true),
    ]);
    for s in statuses {
        let c = &s.counters;
        let (states_rate, actions_rate) = match seen.get(&(s.server.clone(), s.session.clone())) {
            Some(p) => {
                let dt = now.duration_since(p.at).as_secs_f64();
                (
                    rate(c.states.saturating_sub(p.states), dt),
                    rate(c.actions.saturating_sub(p.actions), dt),
                )
            }
            None => (rate(c.states, s.age_s), rate(c.actions, s.age_s)),
        };
        t.row(vec![
            s.server.clone(),
            s.session.clone(),
            s.model.clone(),
            states_rate,
            actions_rate,
            us(&s.compute_us, s.compute_us.p50),
            us(&s.compute_us, s.compute_us.p99),
            us(&s.latency_us, s.latency_us.p99),
            c.deadline_misses.to_string(),
            c.skipped.to_string(),
            c.rejected.to_string(),
        ]);
    }
    t.render()
}

fn rate(count: u64, seconds: f64) -> String {
    if seconds > 0.0 && seconds.is_finite() {
        format!("{:.1}", count as f64 / seconds)
    } else {
        "-".to_owned()
    }
}

fn us(p: &Percentiles, v: f64) -> String {
    if p.count == 0 {
        "-".to_owned()
    } else {
        format!("{v:.0}")
    }
}

// ---------------------------------------------------------------------------
// tables

fn models_table(models: &[proto::ModelInfo]) -> String {
    if models.is_empty() {
        return "(no models)\n".to_owned();
    }
    let mut t = Table::new(&[
        ("NAME", false),
        ("ORIGIN", false),
        ("HYBRID", false),
        ("STATES", false),
        ("CONTROLS", false),
        ("PRESETS", false),
    ]);
    for m in models {
        let states = m.states.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(",");
        let controls = m
            .controls
            .iter()
            .map(|c| format!("{}[{},{}]", c.name, num(c.min), num(c.max)))
            .collect::<Vec<_>>()
            .join(" ");
        let presets = m
            .presets
            .iter()
            .enumerate()
            .map(|(i, p)| if i == 0 { format!("{}*", p.name) } else { p.name.clone() })
            .collect::<Vec<_>>()
            .join(",");
        t.row(vec![
            m.name.clone(),
            m.origin.clone(),
            if m.hybrid { "yes" } else { "no" }.to_owned(),
            format!("{} ({states})", m.states.len()),
            controls,
            presets,
        ]);
    }
    t.render()
}

fn sessions_table(lists: &[proto::SessionList]) -> String {
    if lists.iter().all(|l| l.sessions.is_empty()) {
        return format!("(no sessions on {} server(s))\n", lists.len());
    }
    let mut t = Table::new(&[
        ("SERVER", false),
        ("SESSION", false),
        ("MODEL", false),
        ("PRESET", false),
        // The bound client's id (`SessionSummary.owner` on the wire); not the
        // owner capability that `close --owner` wants.
        ("CLIENT", false),
        ("AGE", true),
        ("STATES", true),
        ("ACTIONS", true),
    ]);
    for l in lists {
        for s in &l.sessions {
            t.row(vec![
                l.server.clone(),
                s.session.clone(),
                s.model.clone(),
                s.preset.clone(),
                s.owner.clone().unwrap_or_else(|| "-".to_owned()),
                duration(s.age_s),
                s.states.to_string(),
                s.actions.to_string(),
            ]);
        }
    }
    t.render()
}

fn servers_table(servers: &[proto::ServerStatus]) -> String {
    if servers.is_empty() {
        return "(no servers answered)\n".to_owned();
    }
    let mut t = Table::new(&[
        ("SERVER", false),
        ("SESSIONS", true),
        ("LOAD", true),
        ("STATES/S", true),
        ("ACTIONS/S", true),
        ("UPTIME", true),
        ("BUILD", false),
    ]);
    for s in servers {
        t.row(vec![
            s.server.clone(),
            format!("{}/{}", s.sessions, s.max_sessions),
            format!("{:.2}", s.load),
            format!("{:.1}", s.states_per_s),
            format!("{:.1}", s.actions_per_s),
            duration(s.uptime_s),
            s.build.clone(),
        ]);
    }
    t.render()
}

fn status_text(s: &SessionStatus) -> String {
    let mut o = String::new();
    let c = &s.counters;
    let _ = writeln!(o, "session    {}", s.session);
    let _ = writeln!(o, "server     {}", s.server);
    let _ = writeln!(o, "model      {} (preset {})", s.model, s.preset);
    let _ = writeln!(o, "client     {}", s.owner.as_deref().unwrap_or("-"));
    let _ = writeln!(o, "age        {} (idle {})", duration(s.age_s), duration(s.idle_s));
    let _ = writeln!(o, "lease      {} ms", s.lease_ms);
    let _ = writeln!(o, "t_calc     {} s", num(s.t_calc_s));
    let _ = writeln!(
        o,
        "counters   states {}  actions {}  skipped {}  stale {}  rejected {}  no_action {}  deadline_misses {}  errors {}",
        c.states, c.actions, c.skipped, c.stale, c.rejected, c.no_action, c.deadline_misses, c.errors
    );
    let _ = writeln!(o, "compute    {}", percentiles(&s.compute_us));
    let _ = writeln!(o, "latency    {}", percentiles(&s.latency_us));
    match &s.last {
        None => {
            let _ = writeln!(o, "last       -");
        }
        Some(l) => {
            let u = l.u.iter().map(|v| num(*v)).collect::<Vec<_>>().join(", ");
            let _ = writeln!(
                o,
                "last       seq {}  t0 {}  {}  u [{u}]  window [{}, {})  J {} -> {}  dJ/dlambda {}",
                l.seq,
                num(l.t0),
                l.status,
                num(l.tau - 0.5 * l.lambda),
                num(l.tau + 0.5 * l.lambda),
                num(l.j_init),
                num(l.j_pred),
                num(l.dj_dlambda)
            );
        }
    }
    let _ = writeln!(o, "params");
    let width = s.params.iter().map(|p| p.key.len()).max().unwrap_or(0);
    for p in &s.params {
        let _ = writeln!(o, "  {:width$} = {}", p.key, value(&p.value));
    }
    o
}

fn percentiles(p: &Percentiles) -> String {
    if p.count == 0 {
        return "-".to_owned();
    }
    format!(
        "p50 {:.0} us  p90 {:.0} us  p99 {:.0} us  max {:.0} us  (n = {})",
        p.p50, p.p90, p.p99, p.max, p.count
    )
}

fn value(v: &Value) -> String {
    match v {
        Value::Num(x) => num(*x),
        Value::List(l) => format!("[{}]", l.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ")),
        Value::Text(s) => format!("{s:?}"),
        Value::Bool(b) => b.to_string(),
    }
}

/// A float in its shortest round-trip form (`inf`, `-inf`, `nan` spelled out).
fn num(x: f64) -> String {
    if x.is_nan() {
        "nan".to_owned()
    } else if x.is_infinite() {
        if x > 0.0 { "inf" } else { "-inf" }.to_owned()
    } else {
        format!("{x}")
    }
}

/// Seconds as `12.5s`, `3m04s`, `2h05m`, `3d04h`.
fn duration(s: f64) -> String {
    if !s.is_finite() || s < 0.0 {
        return "-".to_owned();
    }
    if s < 60.0 {
        return format!("{s:.1}s");
    }
    let total = s as u64;
    let (d, h, m, sec) = (total / 86400, total / 3600 % 24, total / 60 % 60, total % 60);
    if d > 0 {
        format!("{d}d{h:02}h")
    } else if h > 0 {
        format!("{h}h{m:02}m")
    } else {
        format!("{m}m{sec:02}s")
    }
}

/// A plain-text table with aligned columns.
struct Table {
    header: Vec<(&'static str, bool)>,
    rows: Vec<Vec<String>>,
}

impl Table {
    /// Columns as (title, right-aligned).
    fn new(header: &[(&'static str, bool)]) -> Self {
        Table {
            header: header.to_vec(),
            rows: Vec::new(),
        }
    }

    fn row(&mut self, cells: Vec<String>) {
        self.rows.push(cells);
    }

    fn render(&self) -> String {
        let mut width: Vec<usize> = self.header.iter().map(|(h, _)| h.chars().count()).collect();
        for r in &self.rows {
            for (w, c) in width.iter_mut().zip(r) {
                *w = (*w).max(c.chars().count());
            }
        }
        let mut out = String::new();
        let titles: Vec<String> = self.header.iter().map(|(h, _)| (*h).to_owned()).collect();
        for cells in std::iter::once(&titles).chain(&self.rows) {
            let mut line = String::new();
            for (i, c) in cells.iter().enumerate() {
                let w = width.get(i).copied().unwrap_or(0);
                let right = self.header.get(i).is_some_and(|h| h.1);
                if i > 0 {
                    line.push_str("  ");
                }
                if right {
                    let _ = write!(line, "{c:>w$}");
                } else {
                    let _ = write!(line, "{c:<w$}");
                }
            }
            out.push_str(line.trim_end());
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_is_well_formed() {
        Cli::command().debug_assert();
        let cli = Cli::try_parse_from([
            "sac",
            "status",
            "s-1",
            "--json",
            "--namespace",
            "t1",
            "--timeout-ms",
            "100",
        ])
        .unwrap();
        assert_eq!(cli.common.namespace, "t1");
        assert_eq!(cli.common.timeout_ms, 100);
        assert!(matches!(cli.command, Command::Status { ref session, json: true } if session == "s-1"));
        let cli = Cli::try_parse_from(["sac", "--connect", "tcp/127.0.0.1:1", "watch", "--once"]).unwrap();
        assert_eq!(cli.common.connect, vec!["tcp/127.0.0.1:1"]);
        assert!(matches!(
            cli.command,
            Command::Watch {
                interval_ms: 1000,
                once: true
            }
        ));
    }

    #[test]
    fn durations_carry_their_unit_and_the_old_spelling_still_parses() {
        for args in [["sac", "record", "--for-s", "2.5"], ["sac", "record", "--for", "2.5"]] {
            let cli = Cli::try_parse_from(args).unwrap();
            assert!(matches!(cli.command, Command::Record { duration_s: Some(d), .. } if d == 2.5));
        }
        let cli = Cli::try_parse_from(["sac", "view", "--for", "1"]).unwrap();
        assert!(matches!(cli.command, Command::View { duration_s: Some(d), .. } if d == 1.0));
        for bad in ["--for-s=-1", "--for-s=nan", "--for-s=x"] {
            assert!(Cli::try_parse_from(["sac", "record", bad]).is_err(), "{bad}");
        }
        // Only the new spelling is shown.
        let help = Cli::command()
            .find_subcommand_mut("record")
            .unwrap()
            .render_long_help()
            .to_string();
        assert!(help.contains("--for-s") && !help.contains("--for "), "{help}");
        assert!(help.contains("Exit status:"), "{help}");
    }

    #[test]
    fn table_aligns_columns() {
        let mut t = Table::new(&[("A", false), ("NUM", true)]);
        t.row(vec!["xyz".into(), "1".into()]);
        t.row(vec!["q".into(), "1234".into()]);
        assert_eq!(t.render(), "A     NUM\nxyz     1\nq    1234\n");
    }

    #[test]
    fn formatting_helpers() {
        assert_eq!(duration(12.54), "12.5s");
        assert_eq!(duration(184.0), "3m04s");
        assert_eq!(duration(7500.0), "2h05m");
        assert_eq!(duration(3.0 * 86400.0 + 4.0 * 3600.0), "3d04h");
        assert_eq!(num(f64::NEG_INFINITY), "-inf");
        assert_eq!(num(0.1), "0.1");
        assert_eq!(rate(10, 2.0), "5.0");
        assert_eq!(rate(10, 0.0), "-");
        assert_eq!(value(&Value::List(vec![1.0, f64::INFINITY])), "[1, inf]");
    }
}
