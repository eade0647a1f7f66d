//! The `sac-plant` binary's command line on its own (no server needed): it
//! explains itself, refuses what it cannot run with exit code 2 and a clear
//! message, and gives up on an unreachable router instead of hanging. (Its
//! runs against a real `sacd` are in `tests/tests/e2e/plants.rs`.)

use std::process::Command;
use std::time::{Duration, Instant};

fn plant() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sac-plant"))
}

#[test]
fn help_explains_the_cases_and_failover() {
    let out = plant().arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for flag in ["--case", "--run", "--failover-ms", "--zenoh-config"] {
        assert!(text.contains(flag), "--help does not mention {flag}:\n{text}");
    }
}

#[test]
fn an_unknown_case_exits_2_and_says_which() {
    let out = plant().args(["--case", "no-such-case"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown case") && err.contains("no-such-case"), "{err}");
}

#[test]
fn an_unreachable_router_is_an_error_not_a_hang() {
    let t0 = Instant::now();
    let out = plant()
        .args([
            "--case",
            "cp-1khz",
            "--mode",
            "client",
            "--connect",
            "tcp/127.0.0.1:1",
            "--no-files",
        ])
        .env("RUST_LOG", "error")
        .output()
        .unwrap();
    assert!(t0.elapsed() < Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("tcp/127.0.0.1:1"), "{err}");
}
