//! Test helper: a separate client process that creates a session bound to its
//! liveliness token, prints the session id, and then just lives until killed.
//! Tests kill it to check that a vanished client frees its session.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use sac_e2e::help::TOOL_AFTER_HELP as AFTER_HELP;
use sac_proto::codec::{self, Format};
use sac_proto::{CreateRequest, SessionInfo, keys};

/// Test tool: creates a session bound to its liveliness token, prints the
/// session id, then lives until killed (10 minutes at most).
#[derive(Parser, Debug)]
#[command(version, after_help = AFTER_HELP)]
struct Args {
    /// Zenoh endpoint to connect to (a client session).
    endpoint: String,
    /// SAC namespace.
    namespace: String,
    /// Server id to create the session on.
    server: String,
    /// Client id the session is bound to (its liveliness token).
    client: String,
}

fn main() -> ExitCode {
    let args = Args::parse();
    sac_e2e::help::exit_status(|| run(args))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn run(args: Args) {
    let Args {
        endpoint,
        namespace: ns,
        server,
        client,
    } = args;
    let z = sac_e2e::client_session(&endpoint).await;
    let _token = z
        .liveliness()
        .declare_token(keys::client_alive(&ns, &client))
        .await
        .expect("token");
    let req = CreateRequest {
        client: Some(client),
        lease_ms: Some(600_000),
        ..CreateRequest::new("cart-pendulum-reduced")
    };
    let replies = z
        .get(keys::create(&ns, &server))
        .payload(codec::encode(&req, Format::Json))
        .encoding(codec::JSON_ENCODING)
        .timeout(Duration::from_secs(5))
        .await
        .expect("get");
    let reply = replies.recv_async().await.expect("a reply");
    let info: SessionInfo =
        codec::decode(&reply.result().expect("created").payload().to_bytes(), Format::Json).unwrap();
    println!("{}", info.session);
    tokio::time::sleep(Duration::from_secs(600)).await;
}
