//! Test helper: a separate client process that subscribes to a key expression
//! (e.g. `sac/**`), prints `listening` once declared, and then lives until
//! killed. Tests stop it with SIGSTOP to play a client that froze while
//! subscribed to everything.

use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use sac_e2e::help::TOOL_AFTER_HELP as AFTER_HELP;

/// Test tool: subscribes to a key expression, prints `listening` once
/// declared, then lives until killed.
#[derive(Parser, Debug)]
#[command(version, after_help = AFTER_HELP)]
struct Args {
    /// Zenoh endpoint to connect to (a client session).
    endpoint: String,
    /// Key expression to subscribe to, e.g. `sac/**`.
    key: String,
    /// Zenoh mode: `peer` (the test clients' default) or `client` (the
    /// daemon or router it connects to then routes everything to it).
    #[arg(long, default_value = "peer", value_parser = ["peer", "client"])]
    mode: String,
}

fn main() -> ExitCode {
    let args = Args::parse();
    sac_e2e::help::exit_status(|| run(args))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn run(args: Args) {
    let Args { endpoint, key, mode } = args;
    let mut config = sac_e2e::client_config(&endpoint);
    config.insert_json5("mode", &format!("{mode:?}")).expect("a valid mode");
    let z = zenoh::open(config).await.expect("zenoh session");
    let _sub = z
        .declare_subscriber(key)
        .callback(|_sample| {})
        .await
        .expect("subscriber");
    println!("listening");
    let _ = std::io::stdout().flush();
    loop {
        tokio::time::sleep(Duration::from_secs(3600)).await;
    }
}
