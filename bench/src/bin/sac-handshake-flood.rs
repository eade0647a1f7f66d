//! `sac-handshake-flood`: how long a flood of failed TLS handshakes keeps a
//! secured router from accepting new joins (a benchmark that reports, not a
//! test).
//!
//! It starts the secured mesh's router (`deploy/secure/router.json5`) on the
//! chosen link, then for `--flood-s` seconds opens `--rate` sessions a second
//! with a certificate from another CA (each fails its handshake), while a
//! probe tries to open a session with a good plant certificate every 200 ms.
//! It reports the share of probes that joined during the flood, and how long
//! after the flood stopped the first probe joined again.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use sac_e2e::help::BENCH_AFTER_HELP as AFTER_HELP;
use sac_e2e::secure::{Pki, Transport, open};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Link {
    Quic,
    Tls,
}

/// Failed-handshake floods against the secured router, per link.
#[derive(Parser, Debug)]
#[command(version, long_about, after_help = AFTER_HELP)]
struct Args {
    /// The link the router listens on; give it several times to compare.
    #[arg(long = "transport", value_enum, default_values_t = [Link::Quic, Link::Tls])]
    transports: Vec<Link>,
    /// Failed handshakes started per second.
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// How long the flood lasts, seconds.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    flood_s: f64,
    /// Give up waiting for the router to accept again after this long, seconds.
    #[arg(long, value_name = "S", default_value_t = 90.0)]
    give_up_s: f64,
}

struct Outcome {
    attempts: usize,
    probes_during: usize,
    joined_during: usize,
    slowest_join_s: f64,
    refused_after_s: Option<f64>,
}

async fn probe(cfg: &std::path::Path, ep: &str) -> bool {
    match tokio::time::timeout(Duration::from_secs(1), open(cfg, ep)).await {
        Ok(Ok(z)) => {
            let _ = z.close().await;
            true
        }
        _ => false,
    }
}

async fn run(link: Link, args: &Args) -> Outcome {
    let pki = Pki::make();
    let router = pki.router_with(if link == Link::Quic {
        Transport::Quic
    } else {
        Transport::Tls
    });
    let ep = router.endpoint.clone();
    let good = pki.config_for("plant-1");
    let rogue = pki.rogue_config();
    assert!(
        probe(&good, &ep).await,
        "the router does not accept a good plant before the flood"
    );
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let start = Instant::now();
    let flood_end = start + Duration::from_secs_f64(args.flood_s);
    let flood = {
        let (rogue, ep) = (rogue.clone(), ep.clone());
        tokio::spawn(async move {
            let mut n = 0;
            let mut tick = tokio::time::interval(period);
            while Instant::now() < flood_end {
                tick.tick().await;
                let (rogue, ep) = (rogue.clone(), ep.clone());
                tokio::spawn(async move {
                    if let Ok(Ok(z)) = tokio::time::timeout(Duration::from_secs(2), open(&rogue, &ep)).await {
                        let _ = z.close().await;
                    }
                });
                n += 1;
            }
            n
        })
    };
    let (mut probes_during, mut joined_during, mut slowest_join_s) = (0, 0, 0.0f64);
    while Instant::now() < flood_end {
        probes_during += 1;
        let t = Instant::now();
        joined_during += usize::from(probe(&good, &ep).await);
        // Opening a session may block past its timeout: the probe's own time
        // is what a joining plant waits.
        slowest_join_s = slowest_join_s.max(t.elapsed().as_secs_f64());
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let attempts = flood.await.unwrap_or(0);
    let stopped = Instant::now();
    let mut refused_after_s = None;
    while stopped.elapsed().as_secs_f64() < args.give_up_s {
        if probe(&good, &ep).await {
            refused_after_s = Some(stopped.elapsed().as_secs_f64());
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    Outcome {
        attempts,
        probes_during,
        joined_during,
        slowest_join_s,
        refused_after_s,
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    sac_e2e::help::exit_status(|| measure(args))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn measure(args: Args) {
    println!(
        "{:.0} failed handshakes/s for {:.0} s (certificate of another CA); a good plant tries to join every 200 ms\n",
        args.rate, args.flood_s
    );
    println!(
        "{:<6} {:>9} {:>22} {:>14} {:>28}",
        "link", "attempts", "joins during flood", "slowest probe", "joins refused after flood"
    );
    for &link in &args.transports {
        let o = run(link, &args).await;
        println!(
            "{:<6} {:>9} {:>22} {:>14} {:>28}",
            format!("{link:?}").to_lowercase(),
            o.attempts,
            format!("{}/{}", o.joined_during, o.probes_during),
            format!("{:.2} s", o.slowest_join_s),
            match o.refused_after_s {
                Some(s) => format!("{s:.1} s"),
                None => format!("> {:.0} s (gave up)", args.give_up_s),
            }
        );
    }
}
