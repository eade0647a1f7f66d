//! `sac-loadbench`: how many sessions one daemon and a mesh of daemons
//! sustain through a router, and whether memory stays flat under a long soak.
//! A benchmark that reports (tables, CSV, an SVG plot), never a test.
//!
//! It starts `sac-router` and `--daemons N` copies of `sacd` behind it, all on
//! loopback, and plants in this process ([`sac_e2e::load`]: cp-1khz sessions
//! stepped at 100 Hz, placed by the SDK on the least-loaded daemon).
//!
//! - Ramp: levels of sessions, `--level-s` seconds each, until more than 0.1% of
//!   actions are late (answer their state more than 10 ms after it was sent,
//!   or never); the last level under is what the mesh sustains.
//! - Soak (`--soak-s SECONDS`): one run at `--sessions N` (or `--fraction` of the
//!   ramp's result), sampled every `--window-s` seconds: late actions, CPU and
//!   every daemon's RSS, printed as it goes, written to `soak.csv` and
//!   `soak.svg` under `--out`, and summarised (RSS drift after warm-up).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use sac_client::Client;
use sac_e2e::healthy::Healthy;
use sac_e2e::help::BENCH_AFTER_HELP as AFTER_HELP;
use sac_e2e::load::{self, Run, Window};
use sac_e2e::secure::{Pki, Transport};
use sac_e2e::{Daemon, Router, unique_ns};

/// Sessions sustained by sacd behind a router (one daemon or a mesh), and a
/// memory soak.
#[derive(Parser, Debug)]
#[command(version, after_help = AFTER_HELP)]
struct Args {
    /// Daemons behind the router (1 = one daemon; 3 = the mesh of deploy/README.md).
    #[arg(long, default_value_t = 1)]
    daemons: usize,
    /// Session counts to ramp through, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = [250, 500, 750, 1000, 1250, 1500, 1750, 2000, 2500])]
    levels: Vec<usize>,
    /// Seconds per ramp level.
    #[arg(long = "level-s", alias = "seconds", value_name = "S", default_value_t = 5.0)]
    level_s: f64,
    /// Soak for this many seconds after the ramp (0: no soak).
    #[arg(long = "soak-s", alias = "soak", value_name = "S", default_value_t = 0.0)]
    soak_s: f64,
    /// Sessions in the soak (default: --fraction of what the ramp sustained; given, with --soak-s, the ramp is skipped).
    #[arg(long)]
    sessions: Option<usize>,
    /// Fraction of the ramp's result to soak at.
    #[arg(long, default_value_t = 0.8)]
    fraction: f64,
    /// Soak sampling window, seconds.
    #[arg(long = "window-s", alias = "window", value_name = "S", default_value_t = 10.0)]
    window_s: f64,
    /// Seconds of soak counted as warm-up in the RSS drift.
    #[arg(long = "warmup-s", alias = "warmup", value_name = "S", default_value_t = 60.0)]
    warmup_s: f64,
    /// sacd configuration of every daemon (default: deploy/mesh/sacd.json5,
    /// the mesh tests' own; its endpoints are replaced by the router's).
    #[arg(long)]
    sacd_config: Option<PathBuf>,
    /// Where soak.csv and soak.svg go.
    #[arg(long, default_value = "out/loadbench")]
    out: PathBuf,
    /// Run through the secured mesh instead (deploy/secure/: mutual TLS on
    /// this link, its rules; the plants connect as the sacd identity, which
    /// may hold any number of untenanted sessions) to compare with plain TCP.
    #[arg(long, value_enum)]
    secure: Option<SecureLink>,
    /// Pin the daemons to CPU 0 and this process (the plants) and the router
    /// to CPU 1 (taskset), so figures are per daemon core and less at the
    /// mercy of the load generator.
    #[arg(long)]
    pin: bool,
    /// The sacd binary to start (default: this build's; e.g. a copy built
    /// from another commit, to compare in one run).
    #[arg(long, value_name = "FILE")]
    sacd: Option<PathBuf>,
    /// How the plants reach the daemons: `sessions` (each its own session's
    /// keys, one sample per state) or `gateway` (one gateway per daemon: the
    /// states due in the same millisecond in one batch, actions batched back)
    /// or `lockstep` (one gateway per daemon, every plant's state of a period
    /// in one batch).
    #[arg(long, value_name = "HOW", default_value_t = load::Drive::Sessions)]
    drive: load::Drive,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum SecureLink {
    Quic,
    Tls,
}

fn mib(kib: u64) -> f64 {
    kib as f64 / 1024.0
}

fn print_level(r: &Run) {
    let l = &r.total;
    // Over the plants' run, not the total (which includes closing the sessions).
    let rate = l.sent as f64 / r.seconds.max(1e-9);
    let placement: Vec<String> = r.placement.iter().map(|(_, n)| n.to_string()).collect();
    let (sacd_us, plant_us) = r.cpu_us_per_state();
    println!(
        "{:>8} {:>14} {:>9.0} {:>9} {:>8.3} {:>8.2} {:>8.2} {:>8.2} {:>9.0}% {:>9.0}% {:>8.1} {:>8.1} {:>10.1} {:>15}",
        r.sessions,
        placement.join("/"),
        rate,
        l.sent,
        r.late_pct(),
        r.p50_ms,
        r.p99_ms,
        r.p999_ms,
        100.0 * l.daemons_cpu,
        100.0 * l.own_cpu,
        sacd_us,
        plant_us,
        mib(l.rss_kib.iter().sum()),
        sac_e2e::load_average()
    );
}

fn print_window(w: &Window) {
    let rss: Vec<String> = w.rss_kib.iter().map(|&k| format!("{:.1}", mib(k))).collect();
    println!(
        "{:>7.0} {:>9} {:>8.3} {:>9.0}% {:>9.0}% {:>15}  {}",
        w.t,
        w.sent,
        100.0 * w.late as f64 / w.sent.max(1) as f64,
        100.0 * w.daemons_cpu,
        100.0 * w.own_cpu,
        sac_e2e::load_average(),
        rss.join(" ")
    );
    let _ = std::io::stdout().flush();
}

fn soak_files(out: &std::path::Path, run: &Run) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| e.to_string())?;
    let mut csv = String::from("t_s,sent,received,late,daemons_cpu,own_cpu");
    for i in 0..run.total.rss_kib.len() {
        csv += &format!(",rss_kib_{i}");
    }
    csv.push('\n');
    for w in &run.windows {
        csv += &format!(
            "{:.1},{},{},{},{:.3},{:.3}",
            w.t, w.sent, w.received, w.late, w.daemons_cpu, w.own_cpu
        );
        for k in &w.rss_kib {
            csv += &format!(",{k}");
        }
        csv.push('\n');
    }
    std::fs::write(out.join("soak.csv"), csv).map_err(|e| e.to_string())?;
    let rss: Vec<sac_cases::plot::Series> = (0..run.total.rss_kib.len())
        .map(|i| {
            (
                format!("sacd {i} RSS [MiB]"),
                run.windows.iter().map(|w| (w.t, mib(w.rss_kib[i]))).collect(),
            )
        })
        .collect();
    let late = vec![(
        "late [% of states]".to_string(),
        run.windows
            .iter()
            .map(|w| (w.t, 100.0 * w.late as f64 / w.sent.max(1) as f64))
            .collect(),
    )];
    let cpu = vec![(
        "daemons CPU [cores]".to_string(),
        run.windows.iter().map(|w| (w.t, w.daemons_cpu)).collect(),
    )];
    sac_cases::plot::panels(
        &out.join("soak.svg"),
        &format!("soak: {} sessions", run.sessions),
        &[("RSS".into(), rss), ("late".into(), late), ("CPU".into(), cpu)],
    )
}

fn main() -> ExitCode {
    let args = Args::parse();
    // Before the runtime starts its threads: they inherit the CPU mask.
    if let Err(e) = sac_e2e::place(args.sacd.as_deref(), args.pin) {
        eprintln!("sac-loadbench: {e}");
        return ExitCode::from(2);
    }
    sac_e2e::help::exit_status(|| measure(args))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn measure(args: Args) {
    let config = args
        .sacd_config
        .clone()
        .unwrap_or_else(|| sac_e2e::deploy_file("mesh/sacd.json5"));
    let config = config.display().to_string();
    let mut daemons = Vec::new();
    let ns = unique_ns("loadbench");
    let (router, client, _pki) = match args.secure {
        None => {
            let router = Router::deployed();
            for _ in 0..args.daemons.max(1) {
                daemons.push(Daemon::behind(&ns, &router.endpoint, &["--config", &config]).await);
            }
            let client = Client::connect(router.client_config(&ns))
                .await
                .expect("connect through the router");
            (router, client, None)
        }
        Some(link) => {
            let pki = Pki::make();
            let router = pki.router_with(match link {
                SecureLink::Quic => Transport::Quic,
                SecureLink::Tls => Transport::Tls,
            });
            for _ in 0..args.daemons.max(1) {
                daemons.push(pki.daemon_with(&router, &["--config", &config]).await);
            }
            let z = pki
                .session("sacd", &router.endpoint)
                .await
                .expect("connect through the router");
            let client = Client::from_session(z, "sac", "loadbench").await.expect("client");
            println!("secured mesh on {link:?}: {}", router.endpoint);
            (router, client, Some(pki))
        }
    };
    let pids: Vec<u32> = daemons.iter().map(|d| d.proc.pid()).collect();
    println!(
        "sac-loadbench: {} sacd ({config}, {}) behind sac-router (pid {}) on loopback; plants in this process (pid {}){}; load average {}",
        daemons.len(),
        sac_e2e::sacd_bin().display(),
        router.proc.pid(),
        std::process::id(),
        if args.pin {
            "; sacd pinned to CPU 0, the plants and the router to CPU 1"
        } else {
            ""
        },
        sac_e2e::load_average()
    );
    let mut best = 0;
    if args.sessions.is_none() || args.soak_s <= 0.0 {
        // The ramp is skipped when the soak's size is given: no header for it then.
        println!(
            "\nramp: cp-1khz sessions at 100 Hz, plants driven by {}, {} s per level; late = answered > 10 ms after the state, or never",
            args.drive, args.level_s
        );
        println!(
            "{:>8} {:>14} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>10} {:>10} {:>8} {:>8} {:>10} {:>15}",
            "sessions",
            "per daemon",
            "states/s",
            "sent",
            "late %",
            "p50 ms",
            "p99 ms",
            "p99.9 ms",
            "sacd cpu",
            "plant cpu",
            "sacd us",
            "plant us",
            "RSS MiB",
            "load 1/5/15 m"
        );
        let ramp = load::ramp(&client, &args.levels, args.drive, args.level_s, &pids, print_level).await;
        best = ramp.sustained;
        match ramp.first_late {
            Some((n, p)) => println!(
                "late actions exceed 0.1% at {n} sessions ({p:.3}%); sustained: {best} sessions on {} daemon(s)",
                daemons.len()
            ),
            None => println!(
                "never above 0.1% up to {best} sessions on {} daemon(s) (raise --levels)",
                daemons.len()
            ),
        }
    }
    if args.soak_s > 0.0 {
        let n = args
            .sessions
            .unwrap_or(((best as f64) * args.fraction).round() as usize)
            .max(1);
        println!(
            "\nsoak: {n} sessions for {} s, a line every {} s (RSS of each daemon in MiB)",
            args.soak_s, args.window_s
        );
        println!(
            "{:>7} {:>9} {:>8} {:>10} {:>10} {:>15}  rss",
            "t s", "sent", "late %", "sacd cpu", "plant cpu", "load 1/5/15 m"
        );
        // One more session, in lockstep from its own Zenoh session through the
        // router, every action checked bit for bit against an in-process
        // controller (plain TCP only: it speaks Zenoh without the PKI).
        let bystander = match args.secure {
            None => Some(Healthy::start(&router.endpoint, &ns, &daemons[0].id, load::PERIOD).await),
            Some(_) => None,
        };
        let run = load::run(&client, n, args.drive, args.soak_s, args.window_s, &pids, print_window).await;
        if let Some(b) = bystander {
            match b.finish_result().await {
                Ok(r) => println!(
                    "bystander (one more session on sacd 0, lockstep at 100 Hz): {}",
                    r.summary()
                ),
                Err(e) => println!("bystander FAILED: {e}"),
            }
        }
        let warm: Vec<&Window> = run.windows.iter().filter(|w| w.t >= args.warmup_s).collect();
        println!(
            "soak total: {} states, late {:.4}%, round trip p50 {:.2} ms p99 {:.2} ms p99.9 {:.2} ms; CPU per state: sacd {:.1} µs, plants {:.1} µs; load average {}",
            run.total.sent,
            run.late_pct(),
            run.p50_ms,
            run.p99_ms,
            run.p999_ms,
            run.cpu_us_per_state().0,
            run.cpu_us_per_state().1,
            sac_e2e::load_average()
        );
        for i in 0..pids.len() {
            let v: Vec<u64> = warm.iter().map(|w| w.rss_kib[i]).collect();
            if let (Some(&first), Some(&last)) = (v.first(), v.last()) {
                let (lo, hi) = (*v.iter().min().unwrap(), *v.iter().max().unwrap());
                println!(
                    "sacd {i}: RSS after {:.0} s warm-up {:.1} MiB, at the end {:.1} MiB ({:+.2}%), range {:.1}..{:.1} MiB ({:.2}% of the first)",
                    args.warmup_s,
                    mib(first),
                    mib(last),
                    100.0 * (last as f64 - first as f64) / first as f64,
                    mib(lo),
                    mib(hi),
                    100.0 * (hi - lo) as f64 / first as f64
                );
            }
        }
        match soak_files(&args.out, &run) {
            Ok(()) => println!("wrote {}/soak.csv and soak.svg", args.out.display()),
            Err(e) => eprintln!("cannot write the soak files: {e}"),
        }
    }
    let _ = client.close().await;
}
