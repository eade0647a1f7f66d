//! `sacd`: the SAC control server daemon.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use sac_server::ServerConfig;
use tracing_subscriber::EnvFilter;

/// The exit codes and the log default, as `--help` ends (README.md,
/// "Command-line conventions", has the table for every binary).
const AFTER_HELP: &str = "\
Logs go to stderr, filtered by RUST_LOG (default: info,zenoh=warn,cranelift=warn).

Exit status:
  0    success: stopped by SIGINT or SIGTERM
  1    runtime failure: the Zenoh session cannot open, the server stops on an error
  2    usage error: a bad flag, value or configuration (or a model file that does not compile)
  130  a second SIGINT or SIGTERM while stopping: exited at once";

/// The Zenoh mode (`--mode`); the same values as every SAC tool's `--mode`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ZenohMode {
    /// A Zenoh peer: talks to the others directly, no router needed.
    Peer,
    /// A Zenoh client: everything goes through the routers in --connect.
    Client,
}

/// sacd hosts Sequential Action Control sessions over Zenoh.
///
/// Clients create sessions (a registry model plus overrides of its preset),
/// publish plant states on `<ns>/ses/<id>/state` and receive actions (u, λ, τ)
/// on `<ns>/ses/<id>/action`. Status is JSON on `<ns>/srv/<id>/status` and
/// `<ns>/ses/<id>/status`, readable with any Zenoh `get`. With no arguments
/// sacd runs as a Zenoh peer listening on tcp/127.0.0.1:7447; no router is
/// needed.
#[derive(Parser, Debug)]
#[command(version, long_about, after_help = AFTER_HELP)]
struct Args {
    /// Configuration file (JSON5; any subset of the defaults, see --print-config).
    #[arg(long, short, value_name = "FILE", env = "SACD_CONFIG")]
    config: Option<PathBuf>,
    /// Print the built-in default configuration, with comments, and exit.
    #[arg(long)]
    print_config: bool,
    /// Print the configuration in effect (defaults + file + flags) and exit;
    /// the model files are compiled first, to check them.
    #[arg(long)]
    check_config: bool,
    /// Server id (default: sacd-<host>-<pid>).
    #[arg(long)]
    id: Option<String>,
    /// Key-expression namespace shared with clients (default: sac).
    #[arg(long, env = "SAC_NAMESPACE")]
    namespace: Option<String>,
    /// Zenoh mode: "peer" (the default) listens and talks to clients directly,
    /// no router needed; "client" goes through the routers in --connect,
    /// waiting for one if none is reachable yet and surviving its restarts
    /// (default: the config's zenoh.mode).
    #[arg(long, value_enum)]
    mode: Option<ZenohMode>,
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; replaces the config's list).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Router or peer to connect to, e.g. tcp/10.0.0.2:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// A zenoh JSON5 config applied before the settings above (TLS, credentials).
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Most sessions this server hosts.
    #[arg(long)]
    max_sessions: Option<usize>,
    /// Compute threads (0: one per core).
    #[arg(long)]
    compute_threads: Option<usize>,
    /// Echo <ns>/bench/ping to <ns>/bench/pong (the baseline sac-netbench measures).
    #[arg(long)]
    bench_echo: bool,
    /// A model file (docs/models.md), or a directory of *.json5 model files,
    /// to serve beside the built-in models (repeatable; adds to the config's
    /// models.files). A file that does not compile stops sacd with its error.
    #[arg(long = "model", value_name = "FILE")]
    models: Vec<PathBuf>,
    /// Record every session to an MCAP file (record.all; a create request
    /// can still decline with "record": false). See docs/recording.md.
    #[arg(long)]
    record_all: bool,
    /// Directory of the session recordings (record.dir; default: ./recordings).
    #[arg(long, value_name = "DIR")]
    record_dir: Option<PathBuf>,
}

fn config(args: &Args) -> Result<ServerConfig> {
    let mut c = match &args.config {
        Some(p) => ServerConfig::from_file(p)?,
        None => ServerConfig::default(),
    };
    if let Some(v) = &args.id {
        c.id = v.clone();
    }
    if let Some(v) = &args.namespace {
        c.namespace = v.clone();
    }
    if let Some(v) = args.mode {
        c.zenoh.mode = match v {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
        .to_string();
    }
    if !args.listen.is_empty() {
        c.zenoh.listen = args.listen.clone();
    }
    if !args.connect.is_empty() {
        c.zenoh.connect = args.connect.clone();
    }
    if let Some(v) = &args.zenoh_config {
        c.zenoh.config_file = v.display().to_string();
    }
    if let Some(v) = args.max_sessions {
        c.limits.max_sessions = v;
    }
    if let Some(v) = args.compute_threads {
        c.compute_threads = v;
    }
    if args.bench_echo {
        c.bench_echo = true;
    }
    c.models.files.extend(args.models.iter().cloned());
    if args.record_all {
        c.record.all = true;
    }
    if let Some(d) = &args.record_dir {
        c.record.dir = d.clone();
    }
    c.validate()?;
    // A model file that does not compile is bad input (exit 2), found before
    // the Zenoh session opens; the server compiles them again when it starts.
    for path in sac_server::catalogue::model_files(&c.models.files)? {
        sac_server::catalogue::load_file(&path)?;
    }
    Ok(c)
}

/// Resolves on the first SIGINT or SIGTERM; a second one exits at once.
async fn shutdown_signal() {
    use tokio::signal::unix::{SignalKind, signal};
    let (Ok(mut term), Ok(mut int)) = (signal(SignalKind::terminate()), signal(SignalKind::interrupt())) else {
        tracing::error!("cannot install signal handlers; stop sacd with SIGKILL");
        return std::future::pending().await;
    };
    tokio::select! {
        _ = term.recv() => tracing::info!("SIGTERM: stopping"),
        _ = int.recv() => tracing::info!("SIGINT: stopping"),
    }
    tokio::spawn(async move {
        tokio::select! {
            _ = term.recv() => {},
            _ = int.recv() => {},
        }
        tracing::warn!("second signal: exiting now");
        std::process::exit(130);
    });
}

async fn serve(cfg: ServerConfig) -> Result<()> {
    let zcfg = cfg.zenoh_config()?;
    // Say which transport and identity this daemon runs with, before a
    // connect that may wait for its router.
    let get = |k: &str| zcfg.get_json(k).unwrap_or_else(|_| "null".into());
    tracing::info!(
        mode = %get("mode"),
        listen = %get("listen/endpoints"),
        connect = %get("connect/endpoints"),
        certificate = %get("transport/link/tls/connect_certificate"),
        root_ca = %get("transport/link/tls/root_ca_certificate"),
        "opening the zenoh session"
    );
    let zenoh = zenoh::open(zcfg)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("cannot open the zenoh session")?;
    sac_server::run(zenoh, cfg, shutdown_signal()).await
}

/// Sizes zenoh's own runtimes for small machines unless the operator did.
///
/// Zenoh starts several multi-threaded runtimes (rx, tx, app, ...) whose
/// default sizes suit servers with many cores; on two cores their extra
/// threads compete with the compute pool and cut capacity by a third
/// (measured with sac-netbench). `ZENOH_RUNTIME` in the environment wins:
/// handing the acceptor's runtime to the receiving one (`acc: (handover:
/// rx)`) saves a thread wake-up per sample on a daemon pinned to one CPU,
/// but made it late more often near its capacity (README), so it is the
/// operator's choice, not the default.
#[allow(unsafe_code)]
fn size_zenoh_runtimes() {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    if std::env::var_os("ZENOH_RUNTIME").is_none() && cores <= 4 {
        // SAFETY: called first thing in main, before any thread exists, so no
        // other thread can read the environment concurrently.
        unsafe {
            std::env::set_var(
                "ZENOH_RUNTIME",
                "(rx: (worker_threads: 1), tx: (worker_threads: 1), app: (worker_threads: 1))",
            );
        }
    }
}

fn main() -> ExitCode {
    size_zenoh_runtimes();
    let args = Args::parse();
    if args.print_config {
        print!("{}", sac_server::config::DEFAULTS);
        return ExitCode::SUCCESS;
    }
    tracing_subscriber::fmt()
        // Cranelift logs every model file's compiled code at info: not by default.
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn,cranelift=warn")),
        )
        .with_writer(std::io::stderr)
        // Colour codes only on a terminal: not in journald, files or pipes.
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let cfg = match config(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("sacd: {e:#}");
            return ExitCode::from(2);
        }
    };
    if args.check_config {
        println!("{}", serde_json::to_string_pretty(&cfg).unwrap_or_default());
        return ExitCode::SUCCESS;
    }
    // Zenoh runs its own runtimes; two async workers are plenty for queries.
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("sacd: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(serve(cfg)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}
