//! One SAC step over the network: connect to sacd, create a
//! `cart-pendulum-reduced` session with preset `paper-1khz`, send the state
//! (theta = pi, theta_dot = 0), print the action, close.
//!
//! ```text
//! cargo run --release -p sac-client --example step_once -- --connect tcp/127.0.0.1:7447
//! ```

use std::time::Duration;

use clap::Parser;
use sac_client::{Client, CommonArgs, ConnectConfig, SessionRequest};

#[derive(Parser, Debug)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let client = Client::connect(ConnectConfig::from(&args.common)).await?;
    client.wait_for_server(Duration::from_secs(10)).await?;

    let req = SessionRequest::new("cart-pendulum-reduced").preset("paper-1khz");
    let session = client.create(req).await?;
    println!(
        "session {} on {}: states {:?}, controls {:?}",
        session.id(),
        session.server(),
        session.info().state_names,
        session.info().control_names
    );

    let a = session
        .step(1, 0.0, &[std::f64::consts::PI, 0.0], 0, Duration::from_secs(2))
        .await?;
    println!(
        "action: {} u = {:?} on [{}, {}), J {} -> {}, computed in {} us",
        a.status,
        a.u,
        a.start(),
        a.end(),
        a.j_init,
        a.j_pred,
        a.compute_us
    );

    session.close().await?;
    client.close().await?;
    Ok(())
}
