//! Mutual TLS and role-based access control through a real router, with the
//! deployment's own configs (`deploy/secure/`) and certificates made here.
//!
//! - TLS: no certificate, a certificate from another CA, or plain TCP: no
//!   connection; the role certificates connect and a plant closes its loop.
//! - ACL: a plant creates and drives its session but cannot list sessions,
//!   pose as a server or forge another session's actions; an operator lists
//!   and reads everything but cannot create or control.

use std::process::Command;
use std::time::Duration;

use sac_client::{Client, ClientError, ConnectConfig, Mode, SessionRequest};
use sac_e2e::secure::{Pki, open};
use sac_e2e::{Proc, bin};
use sac_proto::{ActionMsg, ControlRequest, Format, keys};

fn connect_config(pki: &Pki, role: &str, endpoint: &str) -> ConnectConfig {
    ConnectConfig {
        endpoints: vec![endpoint.to_string()],
        mode: Mode::Client,
        namespace: "sac".into(),
        zenoh_config: Some(pki.config_for(role)),
        timeout: Duration::from_secs(2),
        ..ConnectConfig::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_certificate_of_the_mesh_there_is_no_connection() {
    let pki = Pki::make();
    let router = pki.router();
    let d = pki.daemon(&router).await;

    // The role certificate connects, sees the daemon, and a plant process
    // with the deployment's config closes its loop through TLS and the ACL.
    let z = pki
        .session("plant", &router.endpoint)
        .await
        .expect("a plant certificate connects");
    let _ = z.close().await;
    let mut cmd = Command::new(bin("sac-plant"));
    cmd.args(["--mode", "client", "--connect", &router.endpoint, "--namespace", "sac"])
        .arg("--zenoh-config")
        .arg(Pki::deploy_file("zenoh-plant.json5"))
        .args([
            "--case",
            "cp-1khz",
            "--run",
            "lockstep",
            "--duration",
            "3",
            "--no-files",
        ])
        .current_dir(&pki.dir);
    cmd.env("RUST_LOG", "warn");
    let mut plant = Proc::spawn("plant-tls", cmd);
    let status = plant.wait_exit(60.0).expect("the plant finishes");
    let log = plant.log_text();
    assert!(
        log.contains(&format!("on {}: success", d.id)) && status.code() == Some(0),
        "the plant must swing up through {}:\n{log}",
        d.id
    );

    // No client certificate: the TLS handshake fails and so does the open.
    let r = open(&pki.no_cert_config(), &router.endpoint).await;
    assert!(r.is_err(), "a client without a certificate connected");
    // A certificate from another CA, even with the right role name.
    let r = open(&pki.rogue_config(), &router.endpoint).await;
    assert!(r.is_err(), "a client with a foreign certificate connected");
    // Plain TCP to the TLS port.
    let port = router.endpoint.rsplit(':').next().unwrap();
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"client\"".to_string()),
        ("connect/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
        ("scouting/multicast/enabled", "false".into()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    let r = tokio::time::timeout(Duration::from_secs(20), zenoh::open(c))
        .await
        .expect("the open gives up");
    assert!(r.is_err(), "plain TCP reached the TLS listener");
    // The daemon is unaffected by the refused attempts.
    let op = Client::connect(connect_config(&pki, "operator", &router.endpoint))
        .await
        .unwrap();
    let servers = op.servers().await.unwrap();
    assert_eq!(
        servers.iter().map(|s| s.server.as_str()).collect::<Vec<_>>(),
        [d.id.as_str()]
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn roles_limit_plants_and_operators_to_their_rights() {
    let pki = Pki::make();
    let router = pki.router();
    let d = pki.daemon(&router).await;
    let ep = router.endpoint.clone();

    // A plant creates its session and drives it.
    let plant = Client::connect(connect_config(&pki, "plant", &ep)).await.unwrap();
    let mut session = plant
        .create(SessionRequest::new("cart-pendulum-reduced").preset("paper-1khz"))
        .await
        .expect("a plant may create");
    let id = session.id().to_string();
    let owner = session.info().owner.clone();
    assert_eq!(session.info().server, d.id);
    let a = session
        .step(1, 0.0, &[3.0, 0.0], 0, Duration::from_secs(5))
        .await
        .expect("a plant may drive its session");
    assert_eq!(a.seq, 1);
    let st = session.status().await.expect("a plant may read its session's status");
    assert_eq!(st.session, id);

    // ... but it cannot list anyone's sessions: the listing never reaches sacd.
    let lists = plant.sessions().await.unwrap();
    assert!(lists.is_empty(), "a plant listed sessions: {lists:?}");

    // An operator lists everything and reads every status ...
    let op = Client::connect(connect_config(&pki, "operator", &ep)).await.unwrap();
    let lists = op.sessions().await.unwrap();
    assert_eq!(lists.len(), 1, "{lists:?}");
    assert!(lists[0].sessions.iter().any(|s| s.session == id), "{lists:?}");
    assert_eq!(op.session_status(&id).await.unwrap().session, id);
    assert!(!op.models().await.unwrap().is_empty());
    // ... but creates nothing (the create never reaches a server) ...
    match op
        .create(SessionRequest::new("cart-pendulum-reduced").server(d.id.clone()))
        .await
    {
        Err(ClientError::Timeout { .. } | ClientError::NoServer) => {}
        r => panic!("an operator created a session: {:?}", r.map(|s| s.id().to_string())),
    }
    // ... and controls nothing, even holding the owner capability.
    match op.control(&id, &owner, &ControlRequest::Close).await {
        Err(ClientError::Timeout { .. } | ClientError::NoServer) => {}
        r => panic!("an operator's close went through: {r:?}"),
    }

    // Registering models is the modeler's right alone.
    let text = std::fs::read_to_string(sac_e2e::workspace().join("examples/models/pendulum.json5")).unwrap();
    for (who, client) in [("plant", &plant), ("operator", &op)] {
        match client.register_model(Some(&d.id), &text).await {
            Err(ClientError::Timeout { .. } | ClientError::NoServer) => {}
            r => panic!("a {who} registered a model: {r:?}"),
        }
    }
    let modeler = Client::connect(connect_config(&pki, "modeler", &ep)).await.unwrap();
    let info = modeler
        .register_model(Some(&d.id), &text)
        .await
        .expect("a modeler registers");
    assert_eq!((info.name.as_str(), info.origin.as_str()), ("pendulum", "registered"));
    let mut s2 = plant
        .create(SessionRequest::new("pendulum"))
        .await
        .expect("a plant may create a session on a registered model");
    s2.step(1, 0.0, &[3.0, 0.0], 0, Duration::from_secs(5))
        .await
        .expect("and drive it");
    match modeler
        .create(SessionRequest::new("pendulum").server(d.id.clone()))
        .await
    {
        Err(ClientError::Timeout { .. } | ClientError::NoServer) => {}
        r => panic!("a modeler created a session: {:?}", r.map(|s| s.id().to_string())),
    }
    modeler
        .remove_model(Some(&d.id), "pendulum")
        .await
        .expect("a modeler removes");

    // A plant cannot pose as a server: its queryable and token are dropped.
    let impostor = pki.session("plant", &ep).await.unwrap();
    let _q = impostor
        .declare_queryable(keys::server_status("sac", "fake"))
        .callback(|q| {
            use zenoh::Wait;
            let _ = q.reply(q.key_expr().clone(), "{}").wait();
        })
        .await
        .unwrap();
    let _t = impostor
        .liveliness()
        .declare_token(keys::server_alive("sac", "fake"))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let servers: Vec<String> = op.servers().await.unwrap().into_iter().map(|s| s.server).collect();
    assert_eq!(servers, std::slice::from_ref(&d.id));
    let alive = op
        .zenoh()
        .liveliness()
        .get(keys::all_servers_alive("sac"))
        .timeout(Duration::from_secs(1))
        .await
        .unwrap();
    let mut tokens = Vec::new();
    while let Ok(r) = alive.recv_async().await {
        if let Ok(s) = r.result() {
            tokens.push(s.key_expr().to_string());
        }
    }
    assert_eq!(tokens, [keys::server_alive("sac", &d.id)]);

    // Nor forge another session's actions: a plant may subscribe to actions
    // (it sees sacd's), but its own put on an action key is dropped.
    let watcher = pki.session("plant", &ep).await.unwrap();
    let seen = watcher.declare_subscriber(keys::action("sac", &id)).await.unwrap();
    let decode = |s: zenoh::sample::Sample| -> ActionMsg {
        sac_proto::decode(&s.payload().to_bytes(), Format::Bincode)
            .unwrap_or_else(|e| panic!("a forged action reached a subscriber: {e}"))
    };
    // Step until the watcher's subscription has reached the router.
    let mut seq = 2;
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        session
            .step(seq, 0.001 * seq as f64, &[3.0, 0.0], 0, Duration::from_secs(5))
            .await
            .expect("the owner keeps driving");
        seq += 1;
        if let Ok(Some(s)) = seen.try_recv() {
            decode(s);
            break;
        }
        assert!(std::time::Instant::now() < deadline, "the watcher never saw an action");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    while let Ok(Some(s)) = seen.try_recv() {
        decode(s);
    }
    impostor.put(keys::action("sac", &id), vec![1u8, 2, 3]).await.unwrap();
    let a = session
        .step(seq, 0.001 * seq as f64, &[3.0, 0.0], 0, Duration::from_secs(5))
        .await
        .expect("the owner keeps driving");
    assert_eq!(a.seq, seq);
    // Every sample the watcher gets decodes (a forged one would panic in
    // `decode`) until sacd's answer to this state: an earlier state's action
    // may still be on its way to the watcher.
    loop {
        let next = tokio::time::timeout(Duration::from_secs(5), seen.recv_async())
            .await
            .expect("the watcher gets sacd's action")
            .unwrap();
        let got = decode(next).seq;
        assert!(got <= seq, "the watcher saw seq {got} after {seq}");
        if got == seq {
            break;
        }
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    while let Ok(Some(s)) = seen.try_recv() {
        decode(s);
    }

    // The owner closes its session (a plant may control).
    session.close().await.expect("the owner may close");
    let _ = impostor.close().await;
    let _ = watcher.close().await;
}
