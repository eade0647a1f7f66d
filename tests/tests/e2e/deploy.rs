//! The deploy/ files work together: deploy/up.sh brings up a router
//! (deploy/zenohd.json5), sacd behind it (deploy/sacd.json5) and a plant that
//! swings a pendulum up through both, and exits 0 only if it succeeded.

use std::process::Command;

use sac_e2e::{bin_dir, free_port, unique_ns, workspace};

#[test]
fn up_sh_brings_up_router_daemon_and_a_plant_that_succeeds() {
    let out_dir = std::env::temp_dir().join(unique_ns("deploy"));
    let out = Command::new(workspace().join("deploy/up.sh"))
        .env("SAC_PORT", free_port().to_string())
        .env("SAC_NAMESPACE", unique_ns("deploy"))
        .env("SAC_BIN", bin_dir())
        .env("SAC_CASE", "cp-1khz")
        .env("SAC_OUT", &out_dir)
        .env("PATH", "/usr/bin:/bin") // use sac-router even where zenohd is installed
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let logs = ["router.log", "sacd.log"].map(|f| std::fs::read_to_string(out_dir.join(f)).unwrap_or_default());
    assert_eq!(
        out.status.code(),
        Some(0),
        "stdout:\n{stdout}\nstderr:\n{stderr}\nlogs:\n{}",
        logs.join("\n---\n")
    );
    assert!(stdout.contains("success"), "{stdout}");
    assert!(out_dir.join("cp-1khz.csv").exists() && out_dir.join("cp-1khz.svg").exists());
    // The daemon really was behind the router: it ran in client mode.
    assert!(logs[1].contains("sacd ready"), "{}", logs[1]);
}
