//! Test helper: a separate client process that creates a session bound to its
//! liveliness token, prints the session id, and then just lives until killed.
//! Tests kill it to check that a vanished client frees its session.

use std::time::Duration;

use sac_proto::codec::{self, Format};
use sac_proto::{CreateRequest, SessionInfo, keys};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let (endpoint, ns, server, client) = (
        args.next().expect("endpoint"),
        args.next().expect("namespace"),
        args.next().expect("server"),
        args.next().expect("client id"),
    );
    let z = sac_e2e::client_session(&endpoint).await;
    let _token = z
        .liveliness()
        .declare_token(keys::client_alive(&ns, &client))
        .await
        .expect("token");
    let req = CreateRequest {
        version: sac_proto::PROTOCOL_VERSION,
        model: "cart-pendulum-reduced".into(),
        preset: None,
        overrides: vec![],
        client: Some(client),
        lease_ms: Some(600_000),
        action_format: None,
        model_text: None,
        record: None,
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
