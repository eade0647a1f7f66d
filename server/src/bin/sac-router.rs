//! `sac-router`: a Zenoh router built from this workspace's zenoh, reading the
//! same JSON5 configuration as `zenohd` (e.g. deploy/zenohd.json5).
//!
//! Use `zenohd` in production if you have it; this exists so that tests and
//! one-machine setups need no 20-minute `cargo install zenohd`. It supports
//! what this project's deployments use: mode, listen/connect endpoints, TLS,
//! user/password authentication and access control, all from the file.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

/// The exit codes and the log default, as `--help` ends (README.md,
/// "Command-line conventions", has the table for every binary).
const AFTER_HELP: &str = "\
Logs go to stderr, filtered by RUST_LOG (default: info,zenoh=warn).

Exit status:
  0  success: stopped by SIGINT or SIGTERM
  1  runtime failure: the router cannot start (e.g. an endpoint is taken)
  2  usage error: a bad flag, value or configuration";

/// A Zenoh router for SAC deployments, configured like zenohd.
///
/// Without --config: mode router, no multicast scouting, messages larger
/// than SAC sends refused, and every message routed as droppable (a client
/// that stops reading cannot block the others). The short flags are
/// zenohd's.
#[derive(Parser, Debug)]
#[command(version, long_about, after_help = AFTER_HELP)]
struct Args {
    /// A zenohd-style JSON5 configuration file.
    #[arg(long, short, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Endpoint to listen on (repeatable; replaces the file's list).
    #[arg(long, short, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Router or peer to connect to (repeatable; replaces the file's list).
    #[arg(long, short = 'e', value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Extra settings as KEY:JSON5, like zenohd's --cfg (repeatable).
    #[arg(long = "cfg", value_name = "KEY:VALUE")]
    cfg: Vec<String>,
}

fn config(args: &Args) -> Result<zenoh::Config, String> {
    let mut c = match &args.config {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| format!("{}: {e}", p.display()))?,
        None => zenoh::Config::default(),
    };
    let mut set = |k: &str, v: &str| c.insert_json5(k, v).map_err(|e| format!("{k}: {e}"));
    set("mode", "\"router\"")?;
    if args.config.is_none() {
        // Refuse (rather than reassemble) messages larger than SAC sends;
        // zenoh's default is 1 GiB. A file or --cfg may say otherwise.
        set(
            "transport/link/rx/max_message_size",
            &sac_proto::ZENOH_RX_LIMIT_CLIENT.to_string(),
        )?;
        // Route everything as droppable, so a client that stops reading cannot
        // block the router's forwarding to everyone else.
        set("qos/network", sac_server::config::NEVER_BLOCK_QOS)?;
    }
    if args.config.is_none() {
        // Like zenohd, but never scouting unless a file asks for it.
        set("scouting/multicast/enabled", "false")?;
    }
    if !args.listen.is_empty() {
        set(
            "listen/endpoints",
            &serde_json::to_string(&args.listen).unwrap_or_default(),
        )?;
    }
    if !args.connect.is_empty() {
        set(
            "connect/endpoints",
            &serde_json::to_string(&args.connect).unwrap_or_default(),
        )?;
    }
    for kv in &args.cfg {
        let (k, v) = kv
            .split_once(':')
            .ok_or_else(|| format!("--cfg takes KEY:VALUE, got {kv:?}"))?;
        set(k, v)?;
    }
    Ok(c)
}

fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn")))
        .with_writer(std::io::stderr)
        // Colour codes only on a terminal: not in journald, files or pipes.
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let cfg = match config(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("sac-router: {e}");
            return ExitCode::from(2);
        }
    };
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("sac-router: {e}");
            return ExitCode::FAILURE;
        }
    };
    rt.block_on(async {
        let session = match zenoh::open(cfg).await {
            Ok(s) => s,
            Err(e) => {
                eprintln!("sac-router: cannot start: {e}");
                return ExitCode::FAILURE;
            }
        };
        tracing::info!(zid = %session.zid(), "router running");
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {},
            _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {},
        }
        let _ = session.close().await;
        ExitCode::SUCCESS
    })
}
