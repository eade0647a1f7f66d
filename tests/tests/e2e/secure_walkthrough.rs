//! The secured walk-through of `deploy/README.md`, run as it is written: the
//! block between `<!-- walkthrough -->` and `<!-- /walkthrough -->`, by bash
//! from the workspace root, in a throw-away `$HOME` (so `make-certs.sh`'s
//! default folder is a temporary one). Only `cargo build --release` is
//! skipped: the binaries it would build are the ones under test.

use std::process::Command;

use sac_e2e::{Proc, bin_dir, workspace};

fn walkthrough() -> String {
    let readme = std::fs::read_to_string(workspace().join("deploy/README.md")).unwrap();
    let start = readme
        .find("<!-- walkthrough -->")
        .expect("the walk-through's start marker");
    let end = readme
        .find("<!-- /walkthrough -->")
        .expect("the walk-through's end marker");
    let block = &readme[start..end];
    let body = block
        .split_once("```sh\n")
        .and_then(|(_, b)| b.rsplit_once("```"))
        .map(|(b, _)| b)
        .expect("a sh block between the markers");
    assert!(
        body.starts_with("cargo build --release\n"),
        "the walk-through builds first"
    );
    body.trim_start_matches("cargo build --release\n").to_string()
}

#[test]
fn the_secure_walkthrough_works_as_written() {
    // It uses the fixed port of the deployment: refuse clearly if taken.
    let udp = std::net::UdpSocket::bind("127.0.0.1:7448");
    assert!(
        udp.is_ok(),
        "UDP port 7448 (the walk-through's router) is taken: {udp:?}"
    );
    drop(udp);
    let mut script = walkthrough();
    let bins = bin_dir().display().to_string();
    let written = "B=$PWD/target/release";
    assert!(script.contains(written), "the walk-through sets {written}");
    if bins != workspace().join("target/release").display().to_string() {
        script = script.replace(written, &format!("B={bins}"));
    }
    let home = std::env::temp_dir().join(format!("sac-walkthrough-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&home);
    std::fs::create_dir_all(&home).unwrap();
    let mut cmd = Command::new("bash");
    cmd.arg("-c")
        .arg(format!(
            "set -euo pipefail\ntrap 'kill $(jobs -p) 2>/dev/null; wait' EXIT\n{script}"
        ))
        .current_dir(workspace())
        .env("HOME", &home)
        .env_remove("SAC_CERTS")
        .env_remove("XDG_CONFIG_HOME")
        .env("RUST_LOG", "warn");
    let mut p = Proc::spawn("walkthrough", cmd);
    let status = p.wait_exit(180.0);
    let log = p.log_text();
    assert_eq!(
        status.and_then(|s| s.code()),
        Some(0),
        "the walk-through failed:\n{log}"
    );
    assert!(log.contains("on sacd-1: success"), "the plant did not swing up:\n{log}");
    assert!(log.contains("sacd-1"), "the operator did not list sacd-1:\n{log}");
    assert!(
        log.contains("cart-pole"),
        "the modeler did not register cart-pole:\n{log}"
    );
    // The keys went where the README says, private.
    let certs = home.join(".config/sac/certs");
    for id in ["ca", "router", "sacd", "operator", "modeler", "plant-1", "plant-2"] {
        assert!(certs.join(id).is_dir(), "{id}/ missing in {}", certs.display());
    }
    assert!(
        !workspace().join("deploy/secure/certs").exists(),
        "keys were written into the checkout"
    );
    use std::os::unix::fs::PermissionsExt;
    for f in ["ca/ca.key", "plant-1/key.pem", "sacd/key.pem"] {
        let mode = std::fs::metadata(certs.join(f)).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{f} is {mode:o}");
    }
    assert!(!certs.join("plant-1/ca.key").exists(), "the CA key left ca/");
    let _ = std::fs::remove_dir_all(&home);
}

#[test]
fn the_shipped_router_config_is_the_generators_output() {
    let out = Command::new(workspace().join("deploy/secure/router-config.sh"))
        .args(["plant-1", "plant-2"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let shipped = std::fs::read_to_string(workspace().join("deploy/secure/router.json5")).unwrap();
    assert!(
        String::from_utf8_lossy(&out.stdout) == shipped,
        "deploy/secure/router.json5 differs from `router-config.sh plant-1 plant-2`: regenerate it"
    );
    // And the generator refuses names that would break the tenant prefix.
    for bad in ["a_b", "sacd", "x*", ""] {
        let out = Command::new(workspace().join("deploy/secure/router-config.sh"))
            .arg(bad)
            .output()
            .unwrap();
        assert!(!out.status.success(), "router-config.sh accepted {bad:?}");
    }
}

#[test]
fn make_certs_never_replaces_a_ca_and_keeps_keys_private() {
    let dir = std::env::temp_dir().join(format!("sac-make-certs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |args: &[&str]| {
        Command::new(workspace().join("deploy/secure/make-certs.sh"))
            .arg("--dir")
            .arg(&dir)
            .args(args)
            .output()
            .unwrap()
    };
    assert!(run(&["init"]).status.success());
    let ca = std::fs::read(dir.join("ca/ca.pem")).unwrap();
    let again = run(&["init"]);
    assert!(!again.status.success(), "a second init succeeded");
    assert!(String::from_utf8_lossy(&again.stderr).contains("refusing to replace"));
    assert_eq!(std::fs::read(dir.join("ca/ca.pem")).unwrap(), ca, "the CA changed");
    assert!(run(&["plant", "robot-7"]).status.success());
    assert!(
        !run(&["plant", "robot-7"]).status.success(),
        "a plant was re-issued over itself"
    );
    assert!(!run(&["plant", "bad_name"]).status.success());
    use std::os::unix::fs::PermissionsExt;
    let mode = |p: &str| std::fs::metadata(dir.join(p)).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(""), 0o700);
    assert_eq!(mode("ca"), 0o700);
    assert_eq!(mode("ca/ca.key"), 0o600);
    assert_eq!(mode("robot-7/key.pem"), 0o600);
    let subject = Command::new("openssl")
        .args(["x509", "-noout", "-subject", "-in"])
        .arg(dir.join("robot-7/cert.pem"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&subject.stdout).contains("CN = robot-7"));
    let _ = std::fs::remove_dir_all(&dir);
}
