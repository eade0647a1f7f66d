//! `sac-failover-bench`: how long a plant goes without a fresh action when the
//! daemon hosting its session is SIGKILLed, over many kills (a benchmark that
//! reports, not a test).
//!
//! It starts a router (`sac-router`), three `sacd` behind it and one real-time
//! cp-1khz plant (`sac-plant`), all separate processes on loopback. Every
//! `--period-s` it finds the daemon hosting the plant's session, SIGKILLs it
//! and starts a replacement, `--kills` times. Then it prints each failover's
//! gap (plant time from the last fresh action before the kill to the first
//! after) with p50 and max, and whether the pendulum stayed inverted.

use std::process::Command;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use sac_client::Client;
use sac_e2e::help::BENCH_AFTER_HELP as AFTER_HELP;
use sac_e2e::{Daemon, Proc, Router, bin, unique_ns};

/// Failover gaps of a real-time plant through repeated daemon kills.
#[derive(Parser, Debug)]
#[command(version, long_about, after_help = AFTER_HELP)]
struct Args {
    /// Daemons to kill, one after another.
    #[arg(long, default_value_t = 10)]
    kills: usize,
    /// Seconds between kills (the first after one period plus the swing-up).
    #[arg(long, value_name = "S", default_value_t = 4.0)]
    period_s: f64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    sac_e2e::help::exit_status(|| measure(args))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn measure(args: Args) {
    let ns = unique_ns("failover-bench");
    let router = Router::deployed();
    let mut daemons = Vec::new();
    for _ in 0..3 {
        daemons.push(Daemon::in_mesh(&ns, &router.endpoint).await);
    }
    let duration = 3.0 + (args.kills as f64 + 1.0) * args.period_s;
    let mut cmd = Command::new(bin("sac-plant"));
    cmd.args(["--mode", "client", "--connect", &router.endpoint, "--namespace", &ns])
        .args([
            "--case",
            "cp-1khz",
            "--run",
            "realtime",
            "--no-csv",
            "--no-plot",
            "--json",
        ])
        .args(["--duration-s", &duration.to_string()]);
    cmd.env("RUST_LOG", "error");
    let mut plant = Proc::spawn("plant", cmd);
    let client = Client::connect(router.client_config(&ns)).await.expect("connect");
    eprintln!(
        "router, 3 daemons and a real-time cp-1khz plant ({duration:.0} s) are up; {} kills",
        args.kills
    );
    tokio::time::sleep(Duration::from_secs_f64(3.0)).await;
    for k in 0..args.kills {
        tokio::time::sleep(Duration::from_secs_f64(args.period_s)).await;
        let lists = client.sessions().await.unwrap_or_default();
        let Some(host) = lists.iter().find(|l| !l.sessions.is_empty()).map(|l| l.server.clone()) else {
            eprintln!("kill {}: the plant's session is on no daemon", k + 1);
            continue;
        };
        let i = daemons.iter().position(|d| d.id == host).expect("a daemon of ours");
        let victim = daemons.remove(i);
        victim.proc.signal("KILL");
        eprintln!("kill {}: SIGKILL {host}", k + 1);
        drop(victim);
        daemons.push(Daemon::in_mesh(&ns, &router.endpoint).await);
    }
    let status = plant.wait_exit(duration + 30.0);
    let log = plant.log_text();
    let summary = sac_e2e::plant_summary(&log);
    let s = &summary[0];
    let mut gaps: Vec<f64> = s["failovers"]
        .as_array()
        .map(|a| a.iter().filter_map(|f| f["gap_s"].as_f64()).collect())
        .unwrap_or_default();
    println!("failover   t [s]   gap [ms]   to");
    for (i, f) in s["failovers"].as_array().into_iter().flatten().enumerate() {
        println!(
            "{:>8} {:>7.3} {:>10.1}   {}",
            i + 1,
            f["t"].as_f64().unwrap_or(f64::NAN),
            1e3 * f["gap_s"].as_f64().unwrap_or(f64::NAN),
            f["to"].as_str().unwrap_or("?")
        );
    }
    gaps.sort_by(f64::total_cmp);
    if !gaps.is_empty() {
        println!(
            "{} failovers: gap p50 {:.1} ms, max {:.1} ms of plant time (t_s = 1 ms)",
            gaps.len(),
            1e3 * sac_proto::stats::percentile(&gaps, 50.0).unwrap_or(f64::NAN),
            1e3 * gaps[gaps.len() - 1]
        );
    }
    println!(
        "plant: {} (exit {:?}), cost {:.1}, late {}, partly late {}",
        if s["success"] == true {
            "pendulum inverted to the end"
        } else {
            "FAILED"
        },
        status.and_then(|s| s.code()),
        s["cost"].as_f64().unwrap_or(f64::NAN),
        s["late"],
        s["partly_late"]
    );
    for c in s["checks"].as_array().into_iter().flatten() {
        println!(
            "  [{}] {}",
            if c["pass"] == true { "ok" } else { "FAIL" },
            c["detail"].as_str().unwrap_or("")
        );
    }
}
