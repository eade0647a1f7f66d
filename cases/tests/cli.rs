//! The `paper-cases` binary (and `sac-plant`'s command line) as a user runs
//! it: a bad `--set` is refused with exit code 2 and the field named, before
//! anything runs; a good run exits 0; `--help` names every case and ends with
//! the exit codes; the old flag spellings still parse.

use std::process::Command;

fn paper_cases(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_paper-cases"))
        .args(args)
        .output()
        .expect("paper-cases runs")
}

#[test]
fn overrides_that_do_not_apply_exit_2_naming_the_field() {
    for (case, set, says) in [
        ("slip", "q=1", "\"q\""),
        ("slip-random", "q=1", "\"q\""),
        ("cp-740", "cost.q=1", "cost.q"),
        ("walker", "cost.penalty=terrain-clearance", "cost.penalty"),
        ("slip", "cost.penalty_params=[1]", "cost.penalty_params"),
    ] {
        let out = paper_cases(&["--case", case, "--no-plots", "--no-csv", "--set", set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{case} --set {set}: {err}");
        assert!(err.contains(says), "{case} --set {set}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn a_passing_case_exits_0_and_writes_its_table() {
    let dir = std::env::temp_dir().join(format!("paper-cases-cli-{}", std::process::id()));
    let out = paper_cases(&["--case", "ball-up", "--out", dir.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(text.contains("1/1 cases pass"), "{text}");
    assert!(dir.join("ball-up.csv").exists() && dir.join("ball-up.svg").exists());
    std::fs::remove_dir_all(&dir).ok();
    // Plots alone still get their directory.
    let out = paper_cases(&["--case", "ball-up", "--no-csv", "--out", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0));
    assert!(
        dir.join("ball-up.svg").exists(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_printed_setting_known_not_to_reproduce_is_reported_without_failing_the_run() {
    let out = paper_cases(&["--case", "slip-paper", "--case", "mass-1d", "--no-plots", "--no-csv"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("slip-paper") && text.contains("FAIL"), "{text}");
    assert!(text.contains("known not to reproduce as printed"), "{text}");
    assert_eq!(out.status.code(), Some(0), "{text}");
}

/// `sac-plant`, built beside `paper-cases` by `cargo test --workspace` (the
/// sac-sim package's own tests need it).
fn sac_plant(args: &[&str]) -> std::process::Output {
    let dir = std::path::Path::new(env!("CARGO_BIN_EXE_paper-cases"))
        .parent()
        .expect("the binaries' directory")
        .to_path_buf();
    let exe = dir.join("sac-plant");
    assert!(
        exe.exists(),
        "{} is not built; run the tests with `cargo test --workspace --release`",
        exe.display()
    );
    Command::new(exe)
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .expect("sac-plant runs")
}

fn help(out: std::process::Output) -> String {
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// The exit-code table both `--help`s end with (README.md, "Command-line
/// conventions"): the same three lines for a binary that judges a criterion.
fn assert_exit_table(binary: &str, help: &str) {
    for line in [
        "Exit status:",
        "  0  success: every",
        "  1  criterion not met: a",
        "  2  usage error: a bad flag, value or configuration",
        "no verdict",
    ] {
        assert!(help.contains(line), "{binary} --help lacks {line:?}:\n{help}");
    }
}

#[test]
fn paper_cases_help_names_every_case_it_runs_and_its_exit_codes() {
    let text = help(paper_cases(&["--help"]));
    let mut ids: Vec<String> = sac_cases::cases().iter().map(|c| c.id.to_string()).collect();
    ids.extend(["cp-740", "mass-1d", "slip-random", "cp-740/I/J", "slip-random/I"].map(String::from));
    for id in &ids {
        assert!(
            text.contains(id.as_str()),
            "paper-cases --help does not name {id}:\n{text}"
        );
    }
    // And every case `--list` shows.
    let list = help(paper_cases(&["--list"]));
    for id in list.lines().filter_map(|l| l.split_whitespace().next()) {
        assert!(
            text.contains(id),
            "paper-cases --help does not name {id} of --list:\n{text}"
        );
    }
    assert_exit_table("paper-cases", &text);
    assert!(text.contains("Logs: none"), "{text}");
    for flag in ["--no-csv", "--no-plot"] {
        assert!(text.contains(flag), "{flag}:\n{text}");
    }
}

#[test]
fn sac_plant_help_names_every_case_it_takes_and_its_exit_codes() {
    let text = help(sac_plant(&["--help"]));
    for c in sac_cases::cases() {
        assert!(text.contains(c.id), "sac-plant --help does not name {}:\n{text}", c.id);
        // ... and it takes every case it names: the run gets as far as the
        // connection (to nothing: exit 2 with the endpoint named).
        let out = sac_plant(&[
            "--case",
            c.id,
            "--mode",
            "client",
            "--connect",
            "tcp/127.0.0.1:1",
            "--wait-s",
            "0",
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {err}", c.id);
        assert!(
            err.contains("tcp/127.0.0.1:1") && !err.contains("unknown case"),
            "{}: {err}",
            c.id
        );
    }
    for id in ["cp-740/I/J", "slip-random/I"] {
        assert!(text.contains(id), "sac-plant --help does not name {id}:\n{text}");
    }
    assert_exit_table("sac-plant", &text);
    assert!(text.contains("RUST_LOG (default: warn)"), "{text}");
    for flag in [
        "--no-csv",
        "--no-plot",
        "--duration-s",
        "--wait-s",
        "--step-timeout-ms",
        "--mode",
    ] {
        assert!(text.contains(flag), "{flag}:\n{text}");
    }
    // The old spellings parse but are not shown.
    for old in ["--no-files", "--duration "] {
        assert!(!text.contains(old), "{old} is shown:\n{text}");
    }
}

#[test]
fn a_malformed_set_exits_2_naming_it_before_anything_runs() {
    for (set, says) in [
        ("cost.r=[0.5,x]", "\"x\" in [0.5,x] is not a number"),
        ("sac.dt", "expected KEY=VALUE"),
        ("=1", "the key is empty"),
    ] {
        let out = paper_cases(&["--case", "ball-up", "--no-plot", "--no-csv", "--set", set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "paper-cases --set {set}: {err}");
        assert!(
            err.contains(says) && !err.contains("running"),
            "paper-cases --set {set}: {err}"
        );
        // sac-plant refuses it before it looks for a server (none runs here).
        let out = sac_plant(&["--case", "cp-1khz", "--no-csv", "--no-plot", "--set", set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "sac-plant --set {set}: {err}");
        assert!(err.contains(says), "sac-plant --set {set}: {err}");
        let out = sac_plant(&["--case", "cp-1khz", "--no-csv", "--no-plot", "--plant-set", set]);
        assert_eq!(out.status.code(), Some(2), "sac-plant --plant-set {set}");
    }
}

#[test]
fn the_old_spellings_still_parse() {
    // paper-cases: --no-plots is --no-plot.
    for flag in ["--no-plots", "--no-plot"] {
        let out = paper_cases(&["--list", flag]);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{flag}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // sac-plant: each spelling gets past clap to the (malformed) --set, which
    // is refused before any connection: a flag clap did not know would be
    // refused with "unexpected argument" instead.
    for flags in [
        &["--duration", "1", "--no-files"][..],
        &["--duration-s", "1", "--no-csv", "--no-plot"][..],
        &[
            "--wait-s",
            "0.5",
            "--step-timeout-ms",
            "10",
            "--failover-ms",
            "0",
            "--timeout-ms",
            "100",
        ][..],
    ] {
        let mut args = vec!["--case", "cp-1khz", "--set", "k=[x]"];
        args.extend_from_slice(flags);
        let out = sac_plant(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
        assert!(
            err.contains("is not a number") && !err.contains("unexpected argument"),
            "{flags:?}: {err}"
        );
    }
    // A duration below zero is a usage error, from clap.
    let out = sac_plant(&["--case", "cp-1khz", "--wait-s=-1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--wait-s"));
}

#[test]
fn the_json_report_carries_typed_checks() {
    // mass-1d (an analysis) and cp-1khz (a run): each check is an object a
    // script reads by name, not a line of prose.
    let out = paper_cases(&[
        "--case",
        "mass-1d",
        "--case",
        "cp-1khz",
        "--json",
        "--no-plot",
        "--no-csv",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let checks = |id: &str| {
        rows.as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == id)
            .unwrap_or_else(|| panic!("no row {id}"))["checks"]
            .as_array()
            .unwrap()
            .clone()
    };
    let m = checks("mass-1d");
    assert_eq!(m.len(), 6);
    let nu = m.iter().find(|c| c["name"] == "nu_tf").expect("nu_tf");
    assert_eq!(nu["pass"], true);
    assert!((nu["value"].as_f64().unwrap() - 4.0).abs() < 0.05);
    let cost = checks("cp-1khz")
        .into_iter()
        .find(|c| c["name"] == "cost")
        .expect("cost");
    assert!(
        cost["value"].as_f64().unwrap() < 2660.0 && cost["limit"].is_object(),
        "{cost}"
    );
}
