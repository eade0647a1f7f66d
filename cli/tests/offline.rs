//! The offline commands of `sac`, run as a user runs them: what they refuse
//! and how (the network path is in the end-to-end suite, tests/e2e/recording.rs).

use std::process::Command;

fn sac(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sac")).args(args).output().unwrap()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn replay_refuses_what_is_not_a_recording_with_exit_2() {
    let dir = std::env::temp_dir().join(format!("sac-cli-offline-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let o = sac(&["replay", junk.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is not a readable MCAP file"), "{}", stderr(&o));
    let o = sac(&["replay", dir.join("missing.mcap").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cannot read"), "{}", stderr(&o));
    let o = sac(&["plot", junk.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_help_names_every_command() {
    let o = sac(&["--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    for cmd in [
        "models", "sessions", "status", "watch", "model", "record", "replay", "plot", "view", "close",
    ] {
        assert!(help.contains(cmd), "{cmd} missing from --help:\n{help}");
    }
}
