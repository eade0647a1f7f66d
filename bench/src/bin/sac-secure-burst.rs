//! `sac-secure-burst`: does the secured mesh stay up under a burst of
//! ordinary queries? (A benchmark that reports, not a test; the test is
//! `security.rs`'s `a_query_burst_leaves_the_secured_mesh_and_its_bystander_up`.)
//!
//! Each round starts a fresh mesh on the chosen transport: `sac-router` with
//! `deploy/secure/router.json5` (or the plain `deploy/zenohd.json5` for
//! `tcp`), one `sacd`, and a bystander plant (`plant-1`) stepping a session
//! every millisecond, waiting at most 250 ms for each action. A second plant
//! (`plant-2`) then fires `--gets`
//! concurrent gets, alternately `sac/models` and `sac/srv/*/status` (what a
//! plant's identity may ask; `--status-only` for the latter alone).
//! The round is lost when the router dies, `sacd`'s liveliness token
//! disappears (the router dropped its link, which ends every session it
//! hosts) or the bystander's session goes a second without an action;
//! actions that miss their 250 ms are counted apart. Round 0 has no burst:
//! it is the bystander's baseline.
//!
//! Over `tls`, Zenoh 1.10.2's TLS link shares one rustls stream between a
//! reading and a writing task through an `UnsafeCell` (upstream
//! eclipse-zenoh/zenoh#2557); under a burst the router drops links or aborts.
//! `sac-secure-burst --transport tls` is the reproduction.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use sac_client::Client;
use sac_e2e::bystander::Bystander;
use sac_e2e::help::BENCH_AFTER_HELP as AFTER_HELP;
use sac_e2e::secure::{Pki, Transport};
use sac_e2e::{Daemon, Router, client_session};
use zenoh::sample::SampleKind;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Link {
    /// Mutual TLS over Zenoh's QUIC link (the deployment's default).
    Quic,
    /// Mutual TLS over Zenoh's TLS-over-TCP link.
    Tls,
    /// Plain TCP, no TLS and no ACL (the baseline).
    Tcp,
}

/// Query bursts against a secured mesh, round by round, with a bystander plant.
#[derive(Parser, Debug)]
#[command(version, long_about, after_help = AFTER_HELP)]
struct Args {
    /// The link the mesh runs on; give it several times to compare.
    #[arg(long = "transport", value_enum, default_values_t = [Link::Quic, Link::Tls, Link::Tcp])]
    transports: Vec<Link>,
    /// Rounds with a burst, per transport (plus one baseline round).
    #[arg(long, default_value_t = 20)]
    rounds: usize,
    /// Concurrent gets per burst.
    #[arg(long, default_value_t = 3000)]
    gets: usize,
    /// Only `sac/srv/*/status` (small replies) instead of alternating it with
    /// `sac/models` (the model list, tens of KiB).
    #[arg(long)]
    status_only: bool,
    /// Print one JSON object per transport instead of the table.
    #[arg(long)]
    json: bool,
}

/// One mesh: its processes and a way to open a client of a role.
struct Mesh {
    pki: Option<Pki>,
    router: Router,
    daemon: Daemon,
}

impl Mesh {
    async fn start(link: Link) -> Mesh {
        match link {
            Link::Tcp => {
                let router = Router::deployed();
                let daemon = Daemon::in_mesh("sac", &router.endpoint).await;
                Mesh {
                    pki: None,
                    router,
                    daemon,
                }
            }
            Link::Quic | Link::Tls => {
                let pki = Pki::make();
                let t = if link == Link::Quic {
                    Transport::Quic
                } else {
                    Transport::Tls
                };
                let router = pki.router_with(t);
                let daemon = pki.daemon(&router).await;
                Mesh {
                    pki: Some(pki),
                    router,
                    daemon,
                }
            }
        }
    }

    async fn session(&self, role: &str) -> zenoh::Session {
        match &self.pki {
            Some(pki) => pki.session(role, &self.router.endpoint).await.expect("a role connects"),
            None => client_session(&self.router.endpoint).await,
        }
    }
}

#[derive(Default)]
struct Tally {
    rounds: usize,
    lost: usize,
    link_drops: usize,
    router_crashes: usize,
    missed: usize,
    answered: usize,
    replies: usize,
    asked: usize,
    base_rtt: (f64, f64),
    burst_rtt: Vec<f64>,
    burst_s: Vec<f64>,
}

fn pct(sorted: &[f64], p: f64) -> f64 {
    sac_proto::stats::percentile(sorted, p).unwrap_or(f64::NAN)
}

/// One round; `gets == 0` is the baseline.
async fn round(link: Link, gets: usize, mixed: bool, t: &mut Tally) {
    let mut mesh = Mesh::start(link).await;
    let op = mesh.session("operator").await;
    let tokens = op
        .liveliness()
        .declare_subscriber("sac/alive/srv/*")
        .await
        .expect("liveliness subscriber");
    let client = Client::from_session(mesh.session("plant-1").await, "sac", "bystander")
        .await
        .expect("bystander client")
        .with_tenant("plant-1")
        .expect("tenant");
    let by = Bystander::start(
        &client,
        &mesh.daemon.id,
        Duration::from_millis(1),
        Duration::from_millis(250),
    )
    .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let attacker = mesh.session("plant-2").await;
    let begun = Instant::now();
    let mut tasks = Vec::with_capacity(gets);
    for i in 0..gets {
        let key = match (mixed, i % 2) {
            (false, _) => "sac/srv/*/status",
            (true, 0) => "sac/models",
            (true, _) => "sac/srv/*/status",
        };
        let a = attacker.clone();
        tasks.push(tokio::spawn(async move {
            let Ok(replies) = a.get(key).timeout(Duration::from_secs(3)).await else {
                return 0;
            };
            let mut n = 0;
            while let Ok(r) = replies.recv_async().await {
                n += usize::from(r.result().is_ok());
            }
            n
        }));
    }
    for task in tasks {
        t.replies += task.await.unwrap_or(0);
    }
    t.asked += gets;
    if gets > 0 {
        t.burst_s.push(begun.elapsed().as_secs_f64());
    }
    // The session must still be served: a second with no action at all is a
    // lost one (a single missed action is load, counted apart).
    tokio::time::sleep(Duration::from_millis(300)).await;
    let before = by.answered();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let stalled = by.answered() == before;
    let mut drops = 0;
    while let Ok(Some(s)) = tokens.try_recv() {
        drops += usize::from(s.kind() == SampleKind::Delete);
    }
    let crashed = !matches!(mesh.router.proc.child.try_wait(), Ok(None));
    let r = by.finish().await;
    let lost = drops > 0 || crashed || stalled || r.lost.is_some();
    if gets == 0 {
        t.base_rtt = (r.rtt(50.0), r.rtt(99.0));
    } else {
        t.burst_rtt.extend(&r.rtt_ms);
        t.rounds += 1;
        t.link_drops += usize::from(drops > 0);
        t.router_crashes += usize::from(crashed);
        t.lost += usize::from(lost);
        t.missed += r.missed;
        t.answered += r.answered;
    }
    if lost {
        let log = mesh.router.proc.log_text();
        let last = log.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("");
        eprintln!(
            "\n  lost: router {}, sacd's token dropped {drops}x, bystander {}; router's last line: {last}",
            if crashed { "died" } else { "up" },
            r.lost.as_deref().unwrap_or(if stalled { "stalled" } else { "served" })
        );
    }
    let _ = op.close().await;
    let _ = attacker.close().await;
    mesh.daemon.proc.signal("TERM");
    let _ = mesh.daemon.proc.wait_exit(5.0);
}

fn main() -> ExitCode {
    let args = Args::parse();
    sac_e2e::help::exit_status(|| measure(args))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn measure(args: Args) {
    let what = if !args.status_only {
        "sac/models + sac/srv/*/status"
    } else {
        "sac/srv/*/status"
    };
    if !args.json {
        println!(
            "{} rounds of {} concurrent gets of {what} from a plant, fresh mesh per round, bystander at ~1 kHz\n",
            args.rounds, args.gets
        );
        println!(
            "{:<6} {:>6} {:>5} {:>10} {:>8} {:>10} {:>8} {:>14} {:>14} {:>9}",
            "link",
            "rounds",
            "lost",
            "link drops",
            "crashes",
            "missed",
            "replies",
            "base p50/p99",
            "burst p50/p99",
            "burst s"
        );
    }
    for &link in &args.transports {
        let mut t = Tally::default();
        round(link, 0, !args.status_only, &mut t).await;
        for k in 0..args.rounds {
            if !args.json {
                eprint!("\r{link:?}: round {}/{}", k + 1, args.rounds);
            }
            round(link, args.gets, !args.status_only, &mut t).await;
        }
        if !args.json {
            eprint!("\r");
        }
        t.burst_rtt.sort_by(f64::total_cmp);
        t.burst_s.sort_by(f64::total_cmp);
        let name = format!("{link:?}").to_lowercase();
        if args.json {
            println!(
                "{}",
                serde_json::json!({
                    "transport": name, "rounds": t.rounds, "lost": t.lost, "link_drops": t.link_drops,
                    "router_crashes": t.router_crashes, "bystander_missed": t.missed, "bystander_answered": t.answered,
                    "replies": t.replies, "asked": t.asked,
                    "bystander_rtt_ms": {"base_p50": t.base_rtt.0, "base_p99": t.base_rtt.1,
                        "burst_p50": pct(&t.burst_rtt, 50.0), "burst_p99": pct(&t.burst_rtt, 99.0)},
                    "burst_s_p50": pct(&t.burst_s, 50.0),
                })
            );
        } else {
            println!(
                "{:<6} {:>6} {:>5} {:>10} {:>8} {:>10} {:>8} {:>14} {:>14} {:>9.2}",
                name,
                t.rounds,
                t.lost,
                t.link_drops,
                t.router_crashes,
                format!("{}/{}", t.missed, t.missed + t.answered),
                format!("{}/{}", t.replies, t.asked),
                format!("{:.2}/{:.2}", t.base_rtt.0, t.base_rtt.1),
                format!("{:.2}/{:.2}", pct(&t.burst_rtt, 50.0), pct(&t.burst_rtt, 99.0)),
                pct(&t.burst_s, 50.0)
            );
        }
    }
    if !args.json {
        println!(
            "\nlost = rounds where the bystander's session was lost: the router died, dropped sacd's link (its \
             liveliness token went) or the session went a second without an action; missed = the bystander's states \
             whose action did not come within 250 ms / all its states in burst rounds; replies = replies received / \
             gets sent (3 s timeout); round trips in ms (state put to action)"
        );
    }
}
