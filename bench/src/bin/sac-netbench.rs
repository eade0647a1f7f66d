//! `sac-netbench`: the daemon's speed over real Zenoh on loopback, printed as
//! tables (a benchmark that reports, never a test that fails on timing).
//!
//! It starts its own `sacd` (with `--bench-echo`) as a separate process and
//! measures, in one run and between the same two processes:
//! 1. a bare Zenoh ping-pong of the state's and the action's payload sizes;
//! 2. the state → action round trip of a cp-1khz session (lockstep);
//! 3. capacity: cp-1khz sessions stepped at 100 Hz by plants in this process
//!    ([`sac_e2e::load`]), ramped until more than 0.1% of actions arrive later
//!    than 10 ms, beside a bystander session whose every action is checked
//!    bit for bit against an in-process controller. `sac-loadbench` does the same through a router, for one
//!    daemon or a mesh, and soaks;
//! 4. with `--record`: the round trip and the daemon's CPU per state of a
//!    session recorded to an MCAP file (docs/recording.md) against one that
//!    is not, in alternating blocks of the same run.

use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use clap::Parser;
use sac_client::{Client, ConnectConfig, SessionRequest};
use sac_e2e::healthy::Healthy;
use sac_e2e::help::BENCH_AFTER_HELP as AFTER_HELP;
use sac_e2e::load::{self, pct, states};
use sac_e2e::{Proc, free_port, unique_ns};
use sac_proto::codec::{self, Format};
use sac_proto::{ActionMsg, ActionStatus, StateMsg};

async fn ping_pong(z: &zenoh::Session, ns: &str, payload: Vec<u8>, warm: usize, n: usize) -> Vec<f64> {
    let sub = z.declare_subscriber(format!("{ns}/bench/pong")).await.unwrap();
    let publ = z
        .declare_publisher(format!("{ns}/bench/ping"))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .await
        .unwrap();
    let mut out = Vec::with_capacity(n);
    for i in 0..warm + n {
        let t = Instant::now();
        publ.put(payload.clone())
            .encoding(codec::BINCODE_ENCODING)
            .await
            .unwrap();
        tokio::time::timeout(Duration::from_secs(5), sub.recv_async())
            .await
            .expect("pong")
            .unwrap();
        if i >= warm {
            out.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    out
}

async fn latency(client: &Client, ns: &str, n: usize) {
    let xs = states(0.001, 10_000);
    let state = StateMsg {
        seq: 1,
        t: 0.0,
        x: xs[100].clone(),
        q: 0,
    };
    let action = ActionMsg {
        seq: 1,
        t0: 0.0,
        status: ActionStatus::Applied,
        u: vec![25.0],
        tau: 0.0015,
        lambda: 0.001,
        tau_m: 0.0015,
        j_init: 1.0,
        j_pred: 0.5,
        dj_dlambda: -1.0,
        t_calc: 0.001,
        compute_us: 3,
    };
    let (sb, ab) = (
        codec::encode(&state, Format::Bincode),
        codec::encode(&action, Format::Bincode),
    );
    let mut bare_state = ping_pong(client.zenoh(), ns, sb.clone(), 1000, n).await;
    let mut bare_action = ping_pong(client.zenoh(), ns, ab.clone(), 1000, n).await;

    let req = SessionRequest::new("cart-pendulum-reduced")
        .preset("paper-1khz")
        .set("server.adapt_t_calc", false);
    let session = client.create(req).await.unwrap();
    let mut rtt = Vec::with_capacity(n);
    let warm = 1000;
    for k in 0..warm + n {
        let x = &xs[k % xs.len()];
        let t = Instant::now();
        session
            .step(k as u64 + 1, k as f64 * 1e-3, x, 0, Duration::from_secs(5))
            .await
            .unwrap();
        if k >= warm {
            rtt.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    let st = session.status().await.unwrap();
    let step = st.compute_us.p50;
    let _ = session.close().await;
    let (p50, p99) = (pct(&mut rtt, 50.0), pct(&mut rtt, 99.0));
    let bare50 = pct(&mut bare_state, 50.0).max(pct(&mut bare_action, 50.0));
    println!("\nlatency over loopback, {n} round trips each after 1000 warm-up (µs)");
    println!(
        "{:<34} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "path", "bytes", "min", "p50", "p99", "p99.9", "max"
    );
    for (name, bytes, v) in [
        ("bare zenoh ping-pong (state size)", sb.len(), &mut bare_state),
        ("bare zenoh ping-pong (action size)", ab.len(), &mut bare_action),
        ("state -> action, cp-1khz session", sb.len(), &mut rtt),
    ] {
        let mn = v.iter().copied().fold(f64::INFINITY, f64::min);
        let mx = v.iter().copied().fold(0.0, f64::max);
        println!(
            "{:<34} {:>7} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1}",
            name,
            bytes,
            mn,
            pct(v, 50.0),
            pct(v, 99.0),
            pct(v, 99.9),
            mx
        );
    }
    println!(
        "one SAC step in the daemon (p50 of the session's compute times): {step:.1} µs; load average {}",
        sac_e2e::load_average()
    );
    let target = bare50 + step + 20.0;
    println!(
        "target p50 <= bare p50 + step + 20 = {target:.1} µs: measured {p50:.1} µs ({}); target p99 <= 2 x p50 = {:.1}: measured {p99:.1} ({})",
        if p50 <= target { "met" } else { "missed" },
        2.0 * p50,
        if p99 <= 2.0 * p50 { "met" } else { "missed" }
    );
}

/// Lockstep round trips of `session`, µs, and the daemon's CPU per state over
/// them, µs.
async fn lockstep(session: &sac_client::Session, xs: &[Vec<f64>], from: usize, n: usize, sacd: u32) -> (Vec<f64>, f64) {
    let mut rtt = Vec::with_capacity(n);
    let cpu0 = load::cpu_s(sacd);
    for k in from..from + n {
        let x = &xs[k % xs.len()];
        let t = Instant::now();
        session
            .step(k as u64 + 1, k as f64 * 1e-3, x, 0, Duration::from_secs(5))
            .await
            .unwrap();
        rtt.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let cpu = (load::cpu_s(sacd) - cpu0) * 1e6 / n as f64;
    (rtt, cpu)
}

/// Recording off and on, in alternating blocks between the same processes.
async fn recording(client: &Client, n: usize, sacd: u32) {
    let xs = states(0.001, 10_000);
    let req = |record| {
        SessionRequest::new("cart-pendulum-reduced")
            .preset("paper-1khz")
            .set("server.adapt_t_calc", false)
            .record(record)
    };
    let (off, on) = (
        client.create(req(false)).await.unwrap(),
        client.create(req(true)).await.unwrap(),
    );
    let block = 2000;
    let _ = lockstep(&off, &xs, 0, 1000, sacd).await;
    let _ = lockstep(&on, &xs, 0, 1000, sacd).await;
    let (mut r_off, mut r_on, mut c_off, mut c_on) = (Vec::new(), Vec::new(), 0.0, 0.0);
    let blocks = n.div_ceil(block);
    for b in 0..blocks {
        let from = 1000 + b * block;
        let (r, c) = lockstep(&off, &xs, from, block, sacd).await;
        r_off.extend(r);
        c_off += c / blocks as f64;
        let (r, c) = lockstep(&on, &xs, from, block, sacd).await;
        r_on.extend(r);
        c_on += c / blocks as f64;
    }
    let st = on.status().await.unwrap();
    let rec = st.recording.clone().expect("the session is recorded");
    let _ = (off.close().await, on.close().await);
    println!(
        "
recording off vs on: cp-1khz lockstep, {} round trips each in alternating blocks of {block} (µs)",
        blocks * block
    );
    println!(
        "{:<22} {:>8} {:>8} {:>8} {:>8} {:>16}",
        "session", "p50", "p99", "p99.9", "max", "sacd cpu/state"
    );
    for (name, v, c) in [("recording off", &mut r_off, c_off), ("recording on", &mut r_on, c_on)] {
        let mx = v.iter().copied().fold(0.0, f64::max);
        println!(
            "{:<22} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>16.1}",
            name,
            pct(v, 50.0),
            pct(v, 99.0),
            pct(v, 99.9),
            mx,
            c
        );
    }
    let (p99_off, p99_on) = (pct(&mut r_off, 99.0), pct(&mut r_on, 99.0));
    println!(
        "p99 with recording / without: {:.3} (target <= 1.10: {}); the file: {} bytes, {} records, {} dropped{}",
        p99_on / p99_off,
        if p99_on <= 1.10 * p99_off { "met" } else { "missed" },
        rec.bytes,
        rec.records,
        rec.dropped,
        rec.error.map(|e| format!(", {e}")).unwrap_or_default()
    );
}

async fn capacity(
    client: &Client,
    levels: &[usize],
    drive: load::Drive,
    seconds: f64,
    sacd: u32,
    endpoint: &str,
    ns: &str,
) {
    println!(
        "\ncapacity: cp-1khz sessions stepped at 100 Hz by plants in this process ({}), {seconds} s per level",
        match drive {
            load::Drive::Sessions => "each on its own session's keys",
            load::Drive::Gateway => "through one gateway: batches",
            load::Drive::Lockstep => "through one gateway in lockstep: one batch per period",
        }
    );
    // One more session throughout, in lockstep from its own Zenoh session,
    // every action checked bit for bit against an in-process controller.
    let bystander = Healthy::start(endpoint, ns, "bench", load::PERIOD).await;
    println!(
        "{:>8} {:>10} {:>10} {:>10} {:>8} {:>9} {:>9} {:>9} {:>10} {:>11} {:>13} {:>14} {:>15}",
        "sessions",
        "states/s",
        "sent",
        "received",
        "late %",
        "p50 ms",
        "p99 ms",
        "p99.9 ms",
        "sacd cpu",
        "plants cpu",
        "sacd us/state",
        "plant us/state",
        "load 1/5/15 m"
    );
    let ramp = load::ramp(client, levels, drive, seconds, &[sacd], |r| {
        let l = &r.total;
        // Over the plants' run, not the total (which includes closing the sessions).
        let rate = l.sent as f64 / r.seconds.max(1e-9);
        let (sacd_us, plant_us) = r.cpu_us_per_state();
        println!(
            "{:>8} {:>10.0} {:>10} {:>10} {:>8.3} {:>9.2} {:>9.2} {:>9.2} {:>9.0}% {:>10.0}% {:>13.1} {:>14.1} {:>15}",
            r.sessions,
            rate,
            l.sent,
            l.received,
            r.late_pct(),
            r.p50_ms,
            r.p99_ms,
            r.p999_ms,
            100.0 * l.daemons_cpu,
            100.0 * l.own_cpu,
            sacd_us,
            plant_us,
            sac_e2e::load_average()
        );
    })
    .await;
    let best = ramp.sustained;
    println!("sustained with < 0.1% of actions later than 10 ms: {best} sessions (target >= 1000)");
    match bystander.finish_result().await {
        Ok(r) => println!(
            "bystander (one more cp-1khz session, lockstep at 100 Hz through every level): {}",
            r.summary()
        ),
        Err(e) => println!("bystander FAILED: {e}"),
    }
}

/// sacd's speed over real Zenoh on loopback: a bare ping-pong, the state →
/// action round trip, and capacity in sessions.
///
/// Starts its own sacd (--bench-echo) as a separate process and measures
/// between the same two processes: a bare Zenoh ping-pong of the state's and
/// the action's payload sizes; the round trip of a cp-1khz session
/// (lockstep); capacity: cp-1khz sessions stepped at 100 Hz, ramped through
/// --levels until more than 0.1% of actions arrive later than 10 ms.
#[derive(Parser, Debug)]
#[command(version, long_about, after_help = AFTER_HELP)]
struct Args {
    /// Measure the round trips only (no capacity ramp).
    #[arg(long, conflicts_with = "capacity_only")]
    latency_only: bool,
    /// Measure the capacity only (no round trips).
    #[arg(long)]
    capacity_only: bool,
    /// Also compare a recorded session with an unrecorded one (round trip,
    /// sacd CPU per state), in alternating blocks of the same run.
    #[arg(long)]
    record: bool,
    /// Round trips per measurement.
    #[arg(long = "n", value_name = "ROUND_TRIPS", default_value_t = 10_000)]
    n: usize,
    /// Session counts to ramp through, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = [100, 250, 500, 750, 1000, 1250, 1500, 2000])]
    levels: Vec<usize>,
    /// Seconds per ramp level.
    #[arg(long = "level-s", alias = "seconds", value_name = "S", default_value_t = 5.0)]
    level_s: f64,
    /// sacd configuration file of the daemon it starts (its --config).
    #[arg(long, value_name = "FILE")]
    sacd_config: Option<std::path::PathBuf>,
    /// Pin the daemon to CPU 0 and this process (the plants) to CPU 1
    /// (taskset), so figures are per daemon core and less at the mercy of
    /// the load generator.
    #[arg(long)]
    pin: bool,
    /// A Zenoh configuration file for this process's session (e.g. the
    /// low-latency transport, which both ends must use).
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<std::path::PathBuf>,
    /// The sacd binary to start (default: this build's; e.g. a copy built
    /// from another commit, to compare in one run).
    #[arg(long, value_name = "FILE")]
    sacd: Option<std::path::PathBuf>,
    /// How the capacity ramp's plants reach the daemon: `sessions` (each its
    /// own session's keys, one sample per state), `gateway` (the states due
    /// in the same millisecond in one batch, their actions batched back) or
    /// `lockstep` (through one gateway, every plant's state of a period in one
    /// batch: a fleet stepped together).
    #[arg(long, value_name = "HOW", default_value_t = load::Drive::Sessions)]
    drive: load::Drive,
}

fn main() -> ExitCode {
    let args = Args::parse();
    // Before the runtime starts its threads: they inherit the CPU mask.
    if let Err(e) = sac_e2e::place(args.sacd.as_deref(), args.pin) {
        eprintln!("sac-netbench: {e}");
        return ExitCode::from(2);
    }
    sac_e2e::help::exit_status(|| measure(args))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn measure(args: Args) {
    let (n, seconds, levels) = (args.n, args.level_s, args.levels.clone());

    let ns = unique_ns("netbench");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let rec_dir = std::env::temp_dir().join(format!("sac-netbench-{}", std::process::id()));
    let mut cmd = Command::new(sac_e2e::sacd_bin());
    cmd.args([
        "--namespace",
        &ns,
        "--id",
        "bench",
        "--listen",
        &endpoint,
        "--bench-echo",
        "--record-dir",
        rec_dir.to_str().expect("a UTF-8 temp dir"),
    ]);
    if let Some(c) = &args.sacd_config {
        cmd.arg("--config").arg(c);
    }
    cmd.env("RUST_LOG", std::env::var("SACD_LOG").unwrap_or_else(|_| "warn".into()));
    let _sacd = Proc::spawn("sacd-bench", sac_e2e::pinned(cmd));
    let mut cfg = ConnectConfig::endpoint(&endpoint);
    cfg.namespace = ns.clone();
    cfg.zenoh_config = args.zenoh_config.clone();
    let client = Client::connect(cfg).await.expect("connect");
    client.wait_for_server(Duration::from_secs(20)).await.expect("sacd up");
    println!(
        "sac-netbench: sacd ({}, pid {}) and this process on loopback, peer to peer{}; load average {}",
        sac_e2e::sacd_bin().display(),
        _sacd.pid(),
        if args.pin {
            "; sacd pinned to CPU 0, this process to CPU 1"
        } else {
            ""
        },
        sac_e2e::load_average()
    );
    if !args.capacity_only {
        latency(&client, &ns, n).await;
    }
    if args.record {
        recording(&client, n, _sacd.pid()).await;
    }
    if !args.latency_only {
        capacity(&client, &levels, args.drive, seconds, _sacd.pid(), &endpoint, &ns).await;
    }
    let _ = client.close().await;
    let _ = std::fs::remove_dir_all(&rec_dir);
}
