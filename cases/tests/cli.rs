//! The `paper-cases` binary as a user runs it: a bad `--set` is refused with
//! exit code 2 and the field named, before anything runs; a good run exits 0.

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
