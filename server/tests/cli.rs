//! The `sacd` binary's command line: its embedded defaults print and parse,
//! flags override them, and bad configurations are refused with exit code 2.

use std::process::Command;

fn sacd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sacd"))
}

#[test]
fn print_config_is_the_documented_defaults() {
    let out = sacd().arg("--print-config").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("max_sessions"));
    assert_eq!(
        sac_server::ServerConfig::from_json5(&text).unwrap(),
        sac_server::ServerConfig::default()
    );
}

#[test]
fn flags_override_the_file_and_bad_configs_exit_2() {
    let out = sacd()
        .args(["--check-config", "--max-sessions", "7", "--namespace", "lab"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["limits"]["max_sessions"], 7);
    assert_eq!(v["namespace"], "lab");
    let dir = std::env::temp_dir().join(format!("sacd-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.json5");
    std::fs::write(&bad, "{ limits: { max_sessions: 0 } }").unwrap();
    let out = sacd().args(["--check-config", "--config"]).arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("max_sessions"));
}

#[test]
fn logs_carry_no_colour_codes_when_stderr_is_not_a_terminal() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    use std::time::Duration;
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .unwrap()
        .port();
    let mut child = sacd()
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .args(["--namespace", &format!("cli{}", std::process::id())])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stderr).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx.recv_timeout(Duration::from_secs(20));
    let _ = child.kill();
    let _ = child.wait();
    let line = line.expect("sacd logs a line when it starts");
    assert!(line.contains("INFO"), "{line:?}");
    assert!(!line.contains('\x1b'), "colour codes in a piped log: {line:?}");
}
