//! Sessions end when they should and the daemon stops cleanly: a lease without
//! states, a client that vanishes (its liveliness token goes with it), an
//! explicit close, and SIGTERM (exit code 0, clients told).

use std::process::Command;
use std::time::{Duration, Instant};

use sac_e2e::healthy::Healthy;
use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, Proc, bin, unique_ns, within};
use sac_proto::codec::{self, Format};
use sac_proto::{ControlRequest, CreateRequest, ErrorCode, ErrorReply, SessionList, SessionStatus, StateMsg, keys};

async fn sessions_on(raw: &Raw, d: &Daemon) -> Vec<String> {
    let lists: Vec<SessionList> = raw.get_all(&keys::sessions(&d.ns, &d.id)).await;
    lists
        .into_iter()
        .flat_map(|l| l.sessions.into_iter().map(|s| s.session))
        .collect()
}

async fn wait_gone(raw: &Raw, d: &Daemon, id: &str, secs: f64) -> Duration {
    let t0 = Instant::now();
    while sessions_on(raw, d).await.iter().any(|s| s == id) {
        assert!(
            t0.elapsed().as_secs_f64() < secs,
            "session {id} still alive after {secs} s"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    t0.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lease_without_states_frees_the_session() {
    let ns = unique_ns("lease");
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let req = CreateRequest {
        lease_ms: Some(400),
        ..CreateRequest::new("cart-pendulum-reduced")
    };
    let info = raw.create_with(&d.id, &req).await.unwrap();
    let errors = raw.subscribe(&info.keys.error).await;
    // States keep it alive past its lease...
    for k in 0..8u64 {
        raw.put_state(
            &info.session,
            &StateMsg {
                seq: k + 1,
                t: k as f64,
                x: vec![3.0, 0.0],
                q: 0,
            },
        )
        .await;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(sessions_on(&raw, &d).await.contains(&info.session));
    // ...and silence ends it, with a last word on its error key.
    wait_gone(&raw, &d, &info.session, 3.0).await;
    let e: ErrorReply = codec::decode(
        &within!(2, errors.recv_async()).unwrap().payload().to_bytes(),
        Format::Json,
    )
    .unwrap();
    assert_eq!(e.code, ErrorCode::UnknownSession);
    assert!(e.message.contains("lease"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_vanished_client_frees_its_sessions() {
    let ns = unique_ns("vanish");
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let mut cmd = Command::new(bin("sac-e2e-holder"));
    cmd.args([&d.endpoint, &ns, &d.id, "holder-1"]);
    let holder = Proc::spawn("holder", cmd);
    let t0 = Instant::now();
    let id = loop {
        let out = holder.log_text();
        if let Some(line) = out.lines().find(|l| l.len() == 32) {
            break line.to_string();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "holder did not create its session:\n{out}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(sessions_on(&raw, &d).await.contains(&id));
    let st: SessionStatus = raw.get(&keys::session_status(&ns, &id), None).await.unwrap().unwrap();
    assert_eq!(st.owner.as_deref(), Some("holder-1"));
    // Another client's session steps throughout, checked action by action.
    let bystander = Healthy::start(&d.endpoint, &ns, &d.id, Duration::from_millis(2)).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    holder.signal("KILL");
    // Its lease is ten minutes: only the liveliness token can end it this fast.
    let took = wait_gone(&raw, &d, &id, 5.0).await;
    eprintln!("session freed {took:?} after the client was killed");
    tokio::time::sleep(Duration::from_millis(200)).await;
    let verified = bystander.finish().await;
    assert!(verified > 50, "the bystander kept stepping: {verified} actions");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn close_ends_a_session_at_once() {
    let ns = unique_ns("close");
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let info = raw.create(&d.id, "pendubot", None, vec![]).await.unwrap();
    let r = raw
        .control(&info.session, &ControlRequest::Close)
        .await
        .unwrap()
        .unwrap();
    assert!(r.closed);
    assert!(!sessions_on(&raw, &d).await.contains(&info.session));
    let e = raw
        .control(&info.session, &ControlRequest::Close)
        .await
        .unwrap()
        .unwrap_err();
    assert_eq!(e.code, ErrorCode::UnknownSession);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_stops_the_daemon_cleanly_with_exit_code_0() {
    let ns = unique_ns("sigterm");
    let mut d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let info = raw.create(&d.id, "acrobot", None, vec![]).await.unwrap();
    let errors = raw.subscribe(&info.keys.error).await;
    let alive = raw
        .z
        .liveliness()
        .declare_subscriber(keys::server_alive(&ns, &d.id))
        .history(true)
        .await
        .unwrap();
    within!(5, alive.recv_async()).unwrap();
    d.proc.signal("TERM");
    let status = d.proc.wait_exit(10.0).expect("sacd exits after SIGTERM");
    assert_eq!(status.code(), Some(0), "log:\n{}", d.proc.log_text());
    // Clients were told, and the server's token is gone.
    let e: ErrorReply = codec::decode(
        &within!(2, errors.recv_async()).unwrap().payload().to_bytes(),
        Format::Json,
    )
    .unwrap();
    assert_eq!(e.code, ErrorCode::ShuttingDown);
    let gone = within!(5, alive.recv_async()).unwrap();
    assert_eq!(gone.kind(), zenoh::sample::SampleKind::Delete);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_update_changes_parameters_without_dropping_a_step() {
    use sac_proto::{Param, Value};
    let ns = unique_ns("update");
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let info = raw
        .create(&d.id, "cart-pendulum-reduced", Some("paper-1khz"), vec![])
        .await
        .unwrap();
    let actions = raw.subscribe(&info.keys.action).await;
    let mut answered = 0;
    for k in 0..400u64 {
        if k == 200 {
            // Retune while states keep coming: a shorter horizon and a new gamma.
            let over = vec![
                Param {
                    key: "sac.horizon".into(),
                    value: Value::Num(0.2),
                },
                Param {
                    key: "sac.gamma".into(),
                    value: Value::Num(-15.0),
                },
            ];
            let r = raw
                .control(&info.session, &ControlRequest::Update { overrides: over })
                .await
                .unwrap()
                .unwrap();
            assert!(!r.closed);
            let get = |k: &str| r.params.iter().find(|p| p.key == k).map(|p| p.value.clone());
            assert_eq!(get("sac.horizon"), Some(Value::Num(0.2)));
            assert_eq!(get("sac.gamma"), Some(Value::Num(-15.0)));
        }
        raw.put_state(
            &info.session,
            &StateMsg {
                seq: k + 1,
                t: k as f64 * 1e-3,
                x: vec![3.0 - k as f64 * 1e-3, 0.5],
                q: 0,
            },
        )
        .await;
        let a: sac_proto::ActionMsg = codec::decode(
            &within!(5, actions.recv_async()).unwrap().payload().to_bytes(),
            Format::Bincode,
        )
        .unwrap();
        assert_eq!(a.seq, k + 1, "every state is answered, before and after the update");
        answered += 1;
    }
    assert_eq!(answered, 400);
    let st: SessionStatus = raw.get(&info.keys.status, None).await.unwrap().unwrap();
    assert_eq!(st.counters.actions, 400);
    assert_eq!(st.counters.skipped, 0);
    assert!(
        st.params
            .iter()
            .any(|p| p.key == "sac.horizon" && p.value == Value::Num(0.2))
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_session_limit_is_enforced_with_a_clear_error() {
    let ns = unique_ns("limit");
    let d = Daemon::start(&ns, &["--max-sessions", "2"]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let a = raw.create(&d.id, "pendubot", None, vec![]).await.unwrap();
    raw.create(&d.id, "pendubot", None, vec![]).await.unwrap();
    let e = raw.create(&d.id, "pendubot", None, vec![]).await.unwrap_err();
    assert_eq!(e.code, ErrorCode::TooManySessions);
    assert!(e.message.contains('2'), "{}", e.message);
    // Freeing one makes room again.
    raw.control(&a.session, &ControlRequest::Close).await.unwrap().unwrap();
    raw.create(&d.id, "pendubot", None, vec![]).await.unwrap();
}

/// The names of `pid`'s threads.
fn thread_names(pid: u32) -> Vec<String> {
    let dir = std::fs::read_dir(format!("/proc/{pid}/task")).expect("the daemon's threads");
    dir.filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("comm")).ok())
        .map(|n| n.trim().to_string())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn zenoh_runtime_in_the_environment_wins_over_sacds_own_sizing() {
    // sacd sizes zenoh's runtimes for small machines unless `ZENOH_RUNTIME`
    // says otherwise (README: the acceptor handed over to the receiving
    // runtime). Without it zenoh runs an acceptor thread; with it none, and
    // links accepted while idle and while a plant is being served carry
    // actions bit for bit.
    let ns = unique_ns("zrt");
    let plain = Daemon::start(&ns, &[]).await;
    let threads = thread_names(plain.proc.pid());
    assert!(
        threads.iter().any(|t| t.starts_with("acc-")),
        "zenoh's own layout has an acceptor thread: {threads:?}"
    );
    let endpoint = format!("tcp/127.0.0.1:{}", sac_e2e::free_port());
    let id = "srv-handover".to_string();
    let mut cmd = Command::new(sac_e2e::sacd_bin());
    cmd.args(["--namespace", &ns, "--id", &id, "--listen", &endpoint])
        .env("RUST_LOG", "info,zenoh=warn")
        .env(
            "ZENOH_RUNTIME",
            "(rx: (worker_threads: 1), tx: (worker_threads: 1), app: (worker_threads: 1), acc: (handover: rx))",
        );
    let d = Daemon {
        proc: Proc::spawn("sacd-handover", cmd),
        endpoint,
        ns: ns.clone(),
        id,
    };
    d.wait_ready(20.0).await;
    let threads = thread_names(d.proc.pid());
    assert!(
        threads.iter().any(|t| t.starts_with("rx-")),
        "no receiving thread: {threads:?}"
    );
    assert!(
        !threads.iter().any(|t| t.starts_with("acc-")),
        "an acceptor thread although ZENOH_RUNTIME handed it over: {threads:?}"
    );
    let pace = Duration::from_millis(2);
    let first = Healthy::start(&d.endpoint, &ns, &d.id, pace).await;
    let served = |h: &Healthy| h.progress() >= 100 || h.failed();
    let t_end = Instant::now() + Duration::from_secs(20);
    while !served(&first) && Instant::now() < t_end {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let second = Healthy::start(&d.endpoint, &ns, &d.id, pace).await;
    while !(served(&first) && served(&second)) && Instant::now() < t_end {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (a, b) = (first.finish().await, second.finish().await);
    assert!(
        a >= 100 && b >= 100,
        "actions verified: {a} and {b} (want 100 each within 20 s)"
    );
}
