//! Network smoke tests without any sacd: two Zenoh sessions on 127.0.0.1
//! (one listening, the client connecting to it), multicast scouting off.
//! Every query must come back quickly and say that no server is there.

use std::time::{Duration, Instant};

use crate::proto::keys;
use crate::{Client, ClientError, ConnectConfig, SessionRequest};

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

fn unique_ns(tag: &str) -> String {
    format!("test-{tag}-{}-{:08x}", std::process::id(), rand::random::<u32>())
}

/// A plain Zenoh peer listening on 127.0.0.1:`port` (no SAC queryables).
async fn listener(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", r#""peer""#.to_owned()),
        ("listen/endpoints", format!(r#"["tcp/127.0.0.1:{port}"]"#)),
        ("connect/endpoints", "[]".to_owned()),
        ("scouting/multicast/enabled", "false".to_owned()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    zenoh::open(c).await.unwrap()
}

async fn client(port: u16, ns: &str) -> Client {
    let cfg = ConnectConfig {
        namespace: ns.to_owned(),
        timeout: Duration::from_millis(500),
        ..ConnectConfig::endpoint(&format!("tcp/127.0.0.1:{port}"))
    };
    Client::connect(cfg).await.unwrap()
}

/// Waits (bounded) until `net` sees the liveliness token of `client`.
async fn wait_token(net: &zenoh::Session, ns: &str, client: &str) -> bool {
    let want = keys::client_alive(ns, client);
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        let replies = net
            .liveliness()
            .get(keys::all_clients_alive(ns))
            .timeout(Duration::from_millis(500))
            .await
            .unwrap();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result()
                && s.key_expr().as_str() == want
            {
                return true;
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    false
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queries_without_a_server_end_quickly() {
    tokio::time::timeout(Duration::from_secs(30), async {
        let port = free_port();
        let net = listener(port).await;
        let ns = unique_ns("noserver");
        let c = client(port, &ns).await;
        assert!(wait_token(&net, &ns, c.id()).await, "the client token never showed up");
        assert_eq!(c.namespace(), ns);

        let t = Instant::now();
        match c.models().await {
            Err(ClientError::NoServer | ClientError::Timeout { .. }) => {}
            other => panic!("models() without a server: {other:?}"),
        }
        assert!(t.elapsed() < Duration::from_secs(3), "models() took {:?}", t.elapsed());

        assert!(c.servers().await.unwrap().is_empty());
        assert!(c.sessions().await.unwrap().is_empty());
        assert!(c.session_statuses().await.unwrap().is_empty());
        // Nobody hosts it: said so at once, not as a timeout to retry.
        assert!(matches!(
            c.session_status("s-1").await,
            Err(ClientError::UnknownSession { session }) if session == "s-1"
        ));
        // A mistyped id is refused before anything is sent, as what it is.
        assert!(matches!(
            c.session_status("s 1").await,
            Err(ClientError::InvalidId { what: "session", .. })
        ));
        assert!(matches!(
            c.server_status("srv-1").await,
            Err(ClientError::NoServer | ClientError::Timeout { .. })
        ));
        assert!(matches!(
            c.close_session("s-1", &"0123".repeat(16)).await,
            Err(ClientError::UnknownSession { .. })
        ));
        // A capability that is not a session key is refused before anything is sent.
        assert!(matches!(
            c.close_session("s-1", "0123").await,
            Err(ClientError::Config(_))
        ));

        let t = Instant::now();
        assert!(matches!(
            c.wait_for_server(Duration::from_millis(300)).await,
            Err(ClientError::NoServer)
        ));
        assert!(
            t.elapsed() < Duration::from_secs(3),
            "wait_for_server took {:?}",
            t.elapsed()
        );

        assert!(matches!(
            c.create(SessionRequest::new("cart-pendulum")).await,
            Err(ClientError::NoServer)
        ));
        assert!(matches!(
            c.create(SessionRequest::new("cart-pendulum").server("srv-1")).await,
            Err(ClientError::NoServer | ClientError::Timeout { .. })
        ));
        // An invalid server id is refused before anything is sent.
        assert!(matches!(
            c.create(SessionRequest::new("m").server("a/*")).await,
            Err(ClientError::InvalidId { what: "server", .. })
        ));

        // Closing the client removes its token.
        let id = c.id().to_owned();
        c.close().await.unwrap();
        let gone = async {
            loop {
                let replies = net.liveliness().get(keys::client_alive(&ns, &id)).await.unwrap();
                if replies.recv_async().await.map(|r| r.result().is_err()).unwrap_or(true) {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        };
        tokio::time::timeout(Duration::from_secs(10), gone)
            .await
            .expect("the client token outlived close()");
        net.close().await.unwrap();
    })
    .await
    .expect("test timed out");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_mode_fails_without_a_router_and_peer_mode_waits() {
    tokio::time::timeout(Duration::from_secs(30), async {
        let port = free_port(); // nothing listens here
        let cfg = ConnectConfig {
            mode: crate::Mode::Client,
            namespace: unique_ns("nortr"),
            ..ConnectConfig::endpoint(&format!("tcp/127.0.0.1:{port}"))
        };
        assert!(matches!(Client::connect(cfg).await, Err(ClientError::Zenoh(_))));

        // A peer opens anyway and finds the network once it comes up.
        let ns = unique_ns("late");
        let c = client(port, &ns).await;
        assert!(c.servers().await.unwrap().is_empty());
        let net = listener(port).await;
        assert!(wait_token(&net, &ns, c.id()).await, "the peer never connected");
        c.close().await.unwrap();
        net.close().await.unwrap();
    })
    .await
    .expect("test timed out");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn from_session_declares_the_token_and_leaves_the_session_open() {
    tokio::time::timeout(Duration::from_secs(30), async {
        let port = free_port();
        let net = listener(port).await;
        let ns = unique_ns("from");
        let z = zenoh::open(
            ConnectConfig::endpoint(&format!("tcp/127.0.0.1:{port}"))
                .to_zenoh_config()
                .unwrap(),
        )
        .await
        .unwrap();
        assert!(matches!(
            Client::from_session(z.clone(), ns.clone(), "bad/id").await,
            Err(ClientError::Config(_))
        ));
        let c = Client::from_session(z.clone(), ns.clone(), "plant-7")
            .await
            .unwrap()
            .with_timeout(Duration::from_millis(300));
        assert_eq!(c.id(), "plant-7");
        assert_eq!(c.timeout(), Duration::from_millis(300));
        assert!(wait_token(&net, &ns, "plant-7").await);
        c.close().await.unwrap();
        assert!(!z.is_closed());
        z.close().await.unwrap();
        net.close().await.unwrap();
    })
    .await
    .expect("test timed out");
}
