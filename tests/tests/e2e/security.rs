//! Mutual TLS over QUIC and access control by identity through a real router,
//! with the deployment's own configs (`deploy/secure/`) and certificates
//! made here in `make-certs.sh`'s layout.
//!
//! - TLS: no certificate, a certificate from another CA, or plain TCP: no
//!   connection; the identities connect and a plant closes its loop.
//! - ACL, key by key: every identity's rights and every wildcard spelling of
//!   what it may not do, checked against a catch-all queryable and
//!   subscriber (so the router's decision is what is tested, not sacd's).
//! - With sacd: a plant creates and drives only as its own tenant, cannot
//!   list sessions, pose as a server, see or forge another plant's actions;
//!   each plant has its own quota; a plant the rules no longer name gets
//!   nothing; an operator reads but cannot create or control.
//! - A burst of queries leaves the mesh and a bystander plant up.

use std::process::Command;
use std::time::Duration;

use sac_client::{Client, ClientError, ConnectConfig, Mode, SessionRequest};
use sac_e2e::bystander::Bystander;
use sac_e2e::secure::{Pki, REVOKED, open};
use sac_e2e::{Proc, bin};
use sac_proto::{ActionMsg, ControlRequest, Format, keys};

fn connect_config(pki: &Pki, identity: &str, endpoint: &str) -> ConnectConfig {
    ConnectConfig {
        endpoints: vec![endpoint.to_string()],
        mode: Mode::Client,
        namespace: "sac".into(),
        zenoh_config: Some(pki.config_for(identity)),
        timeout: Duration::from_secs(2),
        // A plant creates as its own tenant (the only one its rules allow).
        tenant: identity.starts_with("plant-").then(|| identity.to_string()),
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
        .session("plant-1", &router.endpoint)
        .await
        .expect("a plant certificate connects");
    let _ = z.close().await;
    let mut cmd = Command::new(bin("sac-plant"));
    cmd.args(["--mode", "client", "--connect", &router.endpoint, "--namespace", "sac"])
        .args(["--tenant", "plant-1"])
        .arg("--zenoh-config")
        .arg(Pki::zenoh_file("plant-1"))
        .args([
            "--case",
            "cp-1khz",
            "--run",
            "lockstep",
            "--duration",
            "3",
            "--no-files",
        ])
        .current_dir(pki.folder("plant-1"));
    cmd.env("RUST_LOG", "warn");
    let mut plant = Proc::spawn("plant-quic", cmd);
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
    // Plain TCP to the router's port (and QUIC listens on UDP only).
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
    assert!(r.is_err(), "plain TCP reached the secured listener");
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

    // A plant creates its session as its own tenant and drives it.
    let plant = Client::connect(connect_config(&pki, "plant-1", &ep)).await.unwrap();
    let session = plant
        .create(SessionRequest::new("cart-pendulum-reduced").preset("paper-1khz"))
        .await
        .expect("a plant may create");
    let id = session.id().to_string();
    assert!(id.starts_with("plant-1_"), "a tenant's session id: {id}");
    // Not untenanted, nor as another plant: those creates never reach sacd.
    let mut untenanted = connect_config(&pki, "plant-1", &ep);
    untenanted.tenant = None;
    let mut posing = connect_config(&pki, "plant-1", &ep);
    posing.tenant = Some("plant-2".into());
    for cfg in [untenanted, posing] {
        let who = format!("{:?}", cfg.tenant);
        let c = Client::connect(cfg).await.unwrap();
        match c
            .create(SessionRequest::new("cart-pendulum-reduced").server(d.id.clone()))
            .await
        {
            Err(ClientError::Timeout { .. } | ClientError::NoServer) => {}
            r => panic!("plant-1 created with tenant {who}: {:?}", r.map(|s| s.id().to_string())),
        }
        let _ = c.close().await;
    }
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
    // (The router drops the denied query: no server answers, as for a session
    // nobody hosts.)
    match op.control(&id, &owner, &ControlRequest::Close).await {
        Err(ClientError::Timeout { .. } | ClientError::NoServer | ClientError::UnknownSession { .. }) => {}
        r => panic!("an operator's close went through: {r:?}"),
    }

    // Registering models is the modeler's right alone.
    let text = std::fs::read_to_string(sac_e2e::workspace().join("examples/models/pendulum.json5")).unwrap();
    for (who, client) in [("plant-1", &plant), ("operator", &op)] {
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
    let s2 = plant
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
    let impostor = pki.session("plant-2", &ep).await.unwrap();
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

    // Nor see or forge another plant's actions: plant-2's subscriptions to
    // plant-1's actions get nothing, its put on plant-1's action key is
    // dropped; plant-1 (another session of the same identity) sees sacd's.
    let watcher = pki.session("plant-1", &ep).await.unwrap();
    let seen = watcher.declare_subscriber(keys::action("sac", &id)).await.unwrap();
    // (A session of its own: a session delivers its own puts to itself.)
    let spy = pki.session("plant-2", &ep).await.unwrap();
    let spy_exact = spy.declare_subscriber(keys::action("sac", &id)).await.unwrap();
    let spy_wild = spy.declare_subscriber("sac/ses/*/action").await.unwrap();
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

    assert!(
        spy_exact.try_recv().unwrap().is_none() && spy_wild.try_recv().unwrap().is_none(),
        "plant-2 saw plant-1's actions"
    );
    // Nor read its status or close it, even holding the capability.
    let other = Client::connect(connect_config(&pki, "plant-2", &ep)).await.unwrap();
    assert!(
        other.session_status(&id).await.is_err(),
        "plant-2 read plant-1's status"
    );
    match other.control(&id, &owner, &ControlRequest::Close).await {
        Err(ClientError::Timeout { .. } | ClientError::NoServer | ClientError::UnknownSession { .. }) => {}
        r => panic!("plant-2's close of plant-1's session went through: {r:?}"),
    }
    session
        .step(
            seq + 1,
            0.001 * (seq + 1) as f64,
            &[3.0, 0.0],
            0,
            Duration::from_secs(5),
        )
        .await
        .expect("plant-1's session is still there");
    let _ = other.close().await;

    // The owner closes its session (a plant may control).
    session.close().await.expect("the owner may close");
    let _ = impostor.close().await;
    let _ = watcher.close().await;
    let _ = spy.close().await;
}

/// Whether a get on `key` from `z` reaches a catch-all queryable (declared
/// by sacd's identity, which may serve everything under `sac/**`).
async fn query_reaches(z: &zenoh::Session, key: &str) -> bool {
    let replies = z.get(key).timeout(Duration::from_millis(700)).await.unwrap();
    let mut n = 0;
    while let Ok(r) = replies.recv_async().await {
        n += usize::from(r.result().is_ok());
    }
    n > 0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_rules_allow_each_identity_its_keys_and_no_wildcard_past_them() {
    let pki = Pki::make();
    let router = pki.router();
    let ep = router.endpoint.clone();
    // No sacd: a catch-all queryable and subscriber with sacd's identity
    // stand for it, so whatever arrives passed the router's rules.
    let server = pki.session("sacd", &ep).await.unwrap();
    let _q = server
        .declare_queryable("sac/**")
        .callback(|q| {
            use zenoh::Wait;
            let _ = q.reply(q.key_expr().clone(), "reached").wait();
        })
        .await
        .unwrap();
    let puts = server.declare_subscriber("sac/**").await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;

    let s = "srv1";
    let mine = "plant-1_0123456789abcdef0123456789abcdef";
    let theirs = "plant-2_0123456789abcdef0123456789abcdef";
    let untenanted = "0123456789abcdef0123456789abcdef";
    // (identity, key, may query it)
    let cases: Vec<(&str, String, bool)> = vec![
        // An operator reads listings and statuses, key by key ...
        ("operator", format!("sac/srv/{s}/status"), true),
        ("operator", "sac/srv/*/status".into(), true),
        ("operator", "sac/srv/*/sessions".into(), true),
        ("operator", format!("sac/ses/{mine}/status"), true),
        ("operator", "sac/ses/*/status".into(), true),
        ("operator", "sac/models".into(), true),
        // ... and no spelling of a create, a control or a model change.
        ("operator", format!("sac/srv/{s}/create"), false),
        ("operator", format!("sac/srv/{s}/create$*"), false),
        ("operator", format!("sac/srv/{s}/create/plant-1"), false),
        ("operator", format!("sac/srv/{s}/create/*"), false),
        ("operator", format!("sac/srv/{s}/*"), false),
        ("operator", format!("sac/srv/{s}/**"), false),
        ("operator", "sac/srv/*/create".into(), false),
        ("operator", format!("sac/srv/{s}/model"), false),
        ("operator", format!("sac/ses/{mine}/control"), false),
        ("operator", format!("sac/ses/{mine}/control$*"), false),
        ("operator", format!("sac/ses/{mine}/*"), false),
        ("operator", "sac/ses/*/control".into(), false),
        ("operator", "sac/ses/**".into(), false),
        ("operator", "sac/**".into(), false),
        ("operator", "**".into(), false),
        // A modeler: models and placement only.
        ("modeler", format!("sac/srv/{s}/model"), true),
        ("modeler", "sac/models".into(), true),
        ("modeler", format!("sac/srv/{s}/status"), true),
        ("modeler", format!("sac/srv/{s}/create"), false),
        ("modeler", format!("sac/srv/{s}/*"), false),
        ("modeler", "sac/srv/*/sessions".into(), false),
        ("modeler", format!("sac/ses/{mine}/control"), false),
        // A plant: placement, its own tenant's create, its own sessions.
        ("plant-1", "sac/models".into(), true),
        ("plant-1", "sac/srv/*/status".into(), true),
        ("plant-1", format!("sac/srv/{s}/create/plant-1"), true),
        ("plant-1", "sac/srv/*/create/plant-1".into(), true),
        ("plant-1", format!("sac/ses/{mine}/status"), true),
        ("plant-1", format!("sac/ses/{mine}/control"), true),
        ("plant-1", format!("sac/srv/{s}/create"), false),
        ("plant-1", format!("sac/srv/{s}/create/plant-2"), false),
        ("plant-1", format!("sac/srv/{s}/create/*"), false),
        ("plant-1", format!("sac/srv/{s}/create/plant-1$*"), false),
        ("plant-1", format!("sac/srv/{s}/create$*"), false),
        ("plant-1", format!("sac/srv/{s}/*"), false),
        ("plant-1", format!("sac/srv/{s}/model"), false),
        ("plant-1", "sac/srv/*/sessions".into(), false),
        ("plant-1", format!("sac/ses/{theirs}/status"), false),
        ("plant-1", format!("sac/ses/{theirs}/control"), false),
        ("plant-1", format!("sac/ses/{untenanted}/control"), false),
        ("plant-1", "sac/ses/*/status".into(), false),
        ("plant-1", "sac/ses/*/control".into(), false),
        ("plant-1", "sac/ses/plant-$*/control".into(), false),
        ("plant-1", format!("sac/ses/{mine}/*"), false),
        ("plant-1", "sac/**".into(), false),
        ("plant-2", format!("sac/ses/{theirs}/control"), true),
        ("plant-2", format!("sac/ses/{mine}/control"), false),
        // A plant the rules do not name: nothing at all.
        (REVOKED, "sac/models".into(), false),
        (REVOKED, "sac/srv/*/status".into(), false),
        (REVOKED, format!("sac/srv/{s}/create/{REVOKED}"), false),
    ];
    let mut sessions = std::collections::HashMap::new();
    let mut wrong = Vec::new();
    for (who, key, allowed) in &cases {
        if !sessions.contains_key(who) {
            sessions.insert(*who, pki.session(who, &ep).await.unwrap());
        }
        let got = query_reaches(&sessions[who], key).await;
        if got != *allowed {
            wrong.push(format!("{who} get {key}: {}", if got { "reached" } else { "denied" }));
        }
    }
    assert!(wrong.is_empty(), "the rules decided wrongly:\n{}", wrong.join("\n"));

    // Puts: a plant's states reach only its own sessions' keys.
    let p1 = &sessions["plant-1"];
    for (key, allowed) in [
        (format!("sac/ses/{mine}/state"), true),
        (format!("sac/ses/{theirs}/state"), false),
        (format!("sac/ses/{untenanted}/state"), false),
        (format!("sac/ses/{mine}/action"), false),
        (format!("sac/ses/{mine}/error"), false),
        ("sac/ses/*/state".to_string(), false),
    ] {
        while puts.try_recv().unwrap().is_some() {}
        p1.put(&key, "x").await.unwrap();
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut seen = false;
        while let Some(s) = puts.try_recv().unwrap() {
            seen |= s.key_expr().as_str() == key;
        }
        assert_eq!(seen, allowed, "plant-1 put {key}");
    }
    // Subscriptions: a plant receives its own sessions' actions only.
    let own = p1.declare_subscriber(format!("sac/ses/{mine}/action")).await.unwrap();
    let spies = [
        p1.declare_subscriber(format!("sac/ses/{theirs}/action")).await.unwrap(),
        p1.declare_subscriber("sac/ses/*/action").await.unwrap(),
        p1.declare_subscriber("sac/**").await.unwrap(),
    ];
    tokio::time::sleep(Duration::from_millis(300)).await;
    for k in [&mine, &theirs, &untenanted] {
        server.put(format!("sac/ses/{k}/action"), "a").await.unwrap();
        server.put(format!("sac/ses/{k}/error"), "e").await.unwrap();
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let got: Vec<String> = std::iter::from_fn(|| own.try_recv().unwrap())
        .map(|s| s.key_expr().to_string())
        .collect();
    assert_eq!(got, [format!("sac/ses/{mine}/action")]);
    for spy in &spies {
        while let Some(s) = spy.try_recv().unwrap() {
            let k = s.key_expr().as_str();
            assert!(k.starts_with(&format!("sac/ses/{mine}/")), "plant-1 received {k}");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_plant_has_its_own_quota_and_a_revoked_plant_gets_nothing() {
    let pki = Pki::make();
    let router = pki.router();
    let cfg = pki.dir.join("quota.json5");
    std::fs::write(&cfg, "{ limits: { max_sessions_per_tenant: 2 } }").unwrap();
    let d = pki
        .daemon_with(&router, &["--config", &cfg.display().to_string()])
        .await;
    let ep = router.endpoint.clone();
    let p1 = Client::connect(connect_config(&pki, "plant-1", &ep)).await.unwrap();
    let p2 = Client::connect(connect_config(&pki, "plant-2", &ep)).await.unwrap();
    let req = || SessionRequest::new("cart-pendulum-reduced").server(d.id.clone());
    let mut held = Vec::new();
    for _ in 0..2 {
        held.push(p1.create(req()).await.expect("within plant-1's quota"));
    }
    match p1.create(req()).await {
        Err(ClientError::Rejected(e)) => {
            assert_eq!(e.code, sac_proto::ErrorCode::TooManySessions, "{e}");
            assert!(
                e.message.contains("plant-1") && e.message.contains("max_sessions_per_tenant"),
                "{e}"
            );
        }
        r => panic!("plant-1 exceeded its quota: {:?}", r.map(|s| s.id().to_string())),
    }
    // plant-1's full quota leaves plant-2's untouched.
    let s2 = p2.create(req()).await.expect("plant-2 has a quota of its own");
    assert!(s2.id().starts_with("plant-2_"));
    // Closing one frees a slot.
    held.pop().unwrap().close().await.unwrap();
    held.push(p1.create(req()).await.expect("a freed slot"));

    // A plant whose name the rules no longer carry: its certificate passes
    // TLS, but it sees no server and creates nothing.
    let revoked = Client::connect(connect_config(&pki, REVOKED, &ep)).await.unwrap();
    assert!(revoked.servers().await.unwrap_or_default().is_empty());
    match revoked.create(req()).await {
        Err(ClientError::Timeout { .. } | ClientError::NoServer) => {}
        r => panic!("a revoked plant created: {:?}", r.map(|s| s.id().to_string())),
    }
    let lists = Client::connect(connect_config(&pki, "operator", &ep))
        .await
        .unwrap()
        .sessions()
        .await
        .unwrap();
    assert_eq!(lists[0].sessions.len(), 3, "{lists:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_query_burst_leaves_the_secured_mesh_and_its_bystander_up() {
    // The burst that made Zenoh 1.10's TLS link drop sacd's link (and at
    // times abort the router): `sac-secure-burst --transport tls` reproduces
    // it; here the deployment's QUIC link must stay up.
    let pki = Pki::make();
    let mut router = pki.router();
    let d = pki.daemon(&router).await;
    let ep = router.endpoint.clone();
    let op = pki.session("operator", &ep).await.unwrap();
    let tokens = op.liveliness().declare_subscriber("sac/alive/srv/*").await.unwrap();
    let plant = Client::connect(connect_config(&pki, "plant-1", &ep)).await.unwrap();
    let by = Bystander::start(&plant, &d.id, Duration::from_millis(1), Duration::from_millis(250)).await;
    let attacker = pki.session("plant-2", &ep).await.unwrap();
    let mut answered = 0;
    // Mixed, large (the model list) and small replies: the burst that drops
    // links over TLS within a round or two.
    for _round in 0..3 {
        let mut tasks = Vec::new();
        for i in 0..3000 {
            let a = attacker.clone();
            let key = if i % 2 == 0 { "sac/models" } else { "sac/srv/*/status" };
            tasks.push(tokio::spawn(async move {
                let replies = a.get(key).timeout(Duration::from_secs(3)).await.unwrap();
                let mut n = 0;
                while let Ok(r) = replies.recv_async().await {
                    n += usize::from(r.result().is_ok());
                }
                n
            }));
        }
        for t in tasks {
            answered += t.await.unwrap();
        }
        // The bystander's session is still served (a missed action under
        // load is not a lost session; a second without any is).
        tokio::time::sleep(Duration::from_millis(300)).await;
        let before = by.answered();
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert!(by.answered() > before, "the bystander's session stalled after a burst");
    }
    assert!(answered > 0, "no status reply at all");
    assert!(
        matches!(router.proc.child.try_wait(), Ok(None)),
        "the router died:\n{}",
        router.proc.log_text()
    );
    while let Ok(Some(s)) = tokens.try_recv() {
        assert_ne!(
            s.kind(),
            zenoh::sample::SampleKind::Delete,
            "the router dropped sacd's link:\n{}",
            router.proc.log_text()
        );
    }
    let r = by.finish().await;
    assert_eq!(r.lost, None, "the bystander lost its session");
    assert!(r.answered > 100, "the bystander got {} actions", r.answered);
}
