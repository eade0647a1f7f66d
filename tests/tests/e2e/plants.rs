//! Remote plants (`sac-plant`, a separate process) against the real `sacd`:
//! every closed-loop paper case (smooth and hybrid) passes over the network with the same actions as in
//! process; fifty plants at once all swing up; a plant started before its
//! daemon waits for it; a daemon killed under a running plant is a typed
//! error, not a hang.

use std::process::Command;
use std::time::{Duration, Instant};

use sac_e2e::{Daemon, Proc, bin, free_port, unique_ns};

fn plant(d: &Daemon, args: &[&str]) -> Command {
    let mut c = Command::new(bin("sac-plant"));
    c.args(["--connect", &d.endpoint, "--namespace", &d.ns, "--no-files", "--json"])
        .args(args);
    c
}

fn json_of(out: &std::process::Output) -> Vec<serde_json::Value> {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(&text).unwrap_or_else(|e| {
        panic!(
            "sac-plant printed no JSON ({e}):\n{text}\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_case_passes_over_the_network_with_in_process_actions() {
    let ns = unique_ns("cases-net");
    let d = Daemon::start(&ns, &[]).await;
    let cases = [
        "cp-10hz",
        "cp-1khz",
        "pendubot",
        "acrobot",
        "diff-drive",
        "cp-740/6/0",
        "cp-740/13/30",
        // Hybrid: the location travels with each state, events happen on both sides.
        "ball-up",
        "ball-down-smooth",
        "walker",
        // The default SLIP: its clearance penalty is resolved by the daemon.
        "slip",
        "slip-random/3",
    ];
    for id in cases {
        let out = plant(&d, &["--case", id]).output().unwrap();
        let summary = &json_of(&out)[0];
        assert_eq!(out.status.code(), Some(0), "{id} failed over the network: {summary:#}");
        assert_eq!(summary["success"], true);
        let case = sac_cases::case(id).unwrap();
        let local = sac_cases::run_in_process(&case.setup()).unwrap();
        assert_eq!(
            summary["actions_digest"].as_str().unwrap(),
            format!("{:016x}", local.actions_digest()),
            "{id}: the network changed the actions"
        );
        assert_eq!(summary["steps"].as_u64().unwrap() as usize, local.steps.len());
        assert_eq!(summary["late"], 0);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_plants_at_once_all_swing_up() {
    let ns = unique_ns("fifty");
    let d = Daemon::start(&ns, &[]).await;
    // cp-1khz swings up by 1.9 s; 2.5 s each keeps the test short.
    let out = plant(&d, &["--case", "cp-1khz", "--count", "50", "--duration", "2.5"])
        .output()
        .unwrap();
    let reports = json_of(&out);
    assert_eq!(reports.len(), 50);
    let failed: Vec<_> = reports.iter().filter(|r| r["success"] != true).collect();
    assert!(failed.is_empty(), "{} of 50 failed: {failed:#?}", failed.len());
    let sessions: std::collections::BTreeSet<_> = reports
        .iter()
        .map(|r| r["session"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(sessions.len(), 50, "each plant has its own session");
    assert_eq!(out.status.code(), Some(0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plant_started_before_its_daemon_waits_and_connects() {
    let ns = unique_ns("early-plant");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut cmd = Command::new(bin("sac-plant"));
    cmd.args([
        "--connect",
        &endpoint,
        "--namespace",
        &ns,
        "--no-files",
        "--json",
        "--case",
        "cp-10hz",
    ]);
    cmd.args(["--duration", "12", "--wait-s", "30"]);
    let mut p = Proc::spawn("early-plant", cmd);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert!(
        p.child.try_wait().unwrap().is_none(),
        "the plant gave up before the daemon started:\n{}",
        p.log_text()
    );
    let _d = Daemon::start_on(&ns, &endpoint, &[]).await;
    let status = p.wait_exit(60.0).expect("the plant finishes once the daemon is up");
    assert_eq!(status.code(), Some(0), "{}", p.log_text());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_daemon_killed_under_a_running_plant_is_a_typed_error_not_a_hang() {
    let ns = unique_ns("killed-daemon");
    let d = Daemon::start(&ns, &[]).await;
    let mut cmd = plant(&d, &["--case", "cp-1khz", "--run", "realtime", "--duration", "60"]);
    cmd.env("RUST_LOG", "error");
    let mut p = Proc::spawn("plant", cmd);
    // Let it run, then kill the daemon under it.
    tokio::time::sleep(Duration::from_millis(2000)).await;
    assert!(
        p.child.try_wait().unwrap().is_none(),
        "plant ended early:\n{}",
        p.log_text()
    );
    d.proc.signal("KILL");
    let t0 = Instant::now();
    let status = p
        .wait_exit(15.0)
        .expect("the plant must notice the daemon is gone, not hang");
    let took = t0.elapsed();
    assert_ne!(status.code(), Some(0));
    let log = p.log_text();
    assert!(
        log.contains("gone"),
        "the plant should report the server as gone:\n{log}"
    );
    eprintln!("plant reported the dead daemon after {took:?}");
}
