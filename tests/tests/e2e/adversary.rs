//! The isolation invariant as a test suite: "nothing a client sends can stop
//! the daemon or disturb another session". Each test runs attacks against the
//! real `sacd` over loopback beside a bystander session (`Healthy`: a cp-1khz
//! plant in lockstep whose every action is checked bit for bit against an
//! in-process controller fed the same states), then checks that the bystander
//! verified its actions with round trips within a stated bound, that the
//! daemon still answers, and (where the attack involves a running step) that
//! SIGTERM still ends it with exit 0 within its documented bound.
//!
//! Every loop is bounded in count and time.

use std::time::{Duration, Instant};

use sac_e2e::healthy::{Healthy, Report};
use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, Proc, Router, bin, unique_ns, within};
use sac_proto::codec::{self, Format};
use sac_proto::{
    ControlRequest, CreateRequest, ErrorCode, ErrorReply, Param, ServerStatus, SessionInfo, SessionStatus, StateMsg,
    Value, keys,
};

/// A bystander's worst round trip while it is attacked. Its own step is a few
/// µs and an unloaded round trip well under a millisecond; the bound leaves
/// room for a 2-core CI machine running other tests at the same time, and is
/// far below the seconds the attacks used to cost.
const BYSTANDER_P99_MS: f64 = 250.0;

struct Rig {
    d: Daemon,
    raw: Raw,
    healthy: Healthy,
    /// The router everything goes through, when there is one.
    _router: Option<Router>,
}

async fn rig(test: &str, config: &str) -> Rig {
    let ns = unique_ns(test);
    let path = std::env::temp_dir().join(format!("{ns}.json5"));
    std::fs::write(&path, config).unwrap();
    let d = Daemon::start(&ns, &["--config", path.to_str().unwrap()]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let healthy = Healthy::start(&d.endpoint, &ns, &d.id, Duration::from_millis(2)).await;
    Rig {
        d,
        raw,
        healthy,
        _router: None,
    }
}

/// The same with a router between everyone (`sac-router`'s defaults), as in
/// a deployment: there the router forwards every client's samples to every
/// matching subscriber, so eavesdroppers and frozen subscribers see traffic.
async fn routed_rig(test: &str) -> Rig {
    let ns = unique_ns(test);
    let router = Router::start(&[]);
    let d = Daemon::behind(&ns, &router.endpoint, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let healthy = Healthy::start(&d.endpoint, &ns, &d.id, Duration::from_millis(2)).await;
    Rig {
        d,
        raw,
        healthy,
        _router: Some(router),
    }
}

impl Rig {
    async fn create(&self, model: &str, overrides: &[(&str, Value)]) -> Result<SessionInfo, ErrorReply> {
        let over = overrides
            .iter()
            .map(|(k, v)| Param {
                key: (*k).into(),
                value: v.clone(),
            })
            .collect();
        self.raw.create(&self.d.id, model, None, over).await
    }

    /// The server's status, and how long it took to come.
    async fn server_status(&self) -> (ServerStatus, Duration) {
        let t = Instant::now();
        let st: Option<Result<ServerStatus, ErrorReply>> =
            self.raw.get(&keys::server_status(&self.d.ns, &self.d.id), None).await;
        (st.expect("the daemon answers").expect("status"), t.elapsed())
    }

    /// Stops the bystander and checks it was never disturbed.
    async fn bystander(self) -> (Daemon, Report) {
        tokio::time::sleep(Duration::from_millis(800)).await;
        let report = within!(10, self.healthy.finish_report());
        assert!(
            report.verified >= 50,
            "the bystander verified only {} actions",
            report.verified
        );
        let (p50, p99, max) = (report.rtt(50.0), report.rtt(99.0), report.rtt(100.0));
        eprintln!(
            "bystander: {} actions verified bit for bit, round trip p50 {p50:.2} ms, p99 {p99:.2} ms, max {max:.1} ms, {} forged dropped",
            report.verified, report.forged
        );
        assert!(
            p99 < BYSTANDER_P99_MS,
            "the bystander's round trip p99 {p99:.1} ms is over {BYSTANDER_P99_MS} ms"
        );
        let mut d = self.d;
        assert!(
            d.proc.child.try_wait().unwrap().is_none(),
            "sacd exited:\n{}",
            d.proc.log_text()
        );
        (d, report)
    }
}

/// SIGTERM ends sacd with exit 0 within `secs`.
fn sigterm_exits(d: &mut Daemon, secs: f64) {
    let t = Instant::now();
    d.proc.signal("TERM");
    let status = d.proc.wait_exit(secs);
    assert!(
        matches!(status, Some(s) if s.success()),
        "sacd did not exit 0 within {secs} s of SIGTERM ({status:?}):\n{}",
        d.proc.log_text()
    );
    eprintln!("SIGTERM: exit 0 after {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
}

async fn next_error(errors: &sac_e2e::raw::Sub, secs: f64) -> ErrorReply {
    let s = within!(secs, errors.recv_async()).unwrap();
    codec::decode(&s.payload().to_bytes(), Format::Json).unwrap()
}

fn num(v: f64) -> Value {
    Value::Num(v)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn typos_that_would_overflow_a_size_are_refused_at_create_and_update() {
    let r = rig("adv-typo", "{}").await;
    // Each of these once passed validation and pinned a compute thread forever.
    for (key, v) in [
        ("sac.horizon", 1e20),
        ("sac.dt", 1e-20),
        ("sac.horizon", 1e300),
        ("sac.dt", 5e-324),
        ("sac.sample_time", 1e-300),
        ("sac.dt_init", 1e300),
    ] {
        let e = r
            .create("cart-pendulum-reduced", &[(key, num(v))])
            .await
            .expect_err(&format!("{key} = {v} must be refused"));
        assert!(
            matches!(e.code, ErrorCode::InvalidParams | ErrorCode::OverBudget),
            "{key} = {v}: {e}"
        );
    }
    // The same typos by an owner's update are refused, and the session keeps
    // its parameters and keeps stepping.
    let info = r.create("cart-pendulum-reduced", &[]).await.unwrap();
    for (key, v) in [("sac.horizon", 1e20), ("sac.dt", 1e-20)] {
        let req = ControlRequest::Update {
            overrides: vec![Param {
                key: key.into(),
                value: num(v),
            }],
        };
        let e = r.raw.control(&info.session, &req).await.unwrap().expect_err(key);
        assert!(
            matches!(e.code, ErrorCode::InvalidParams | ErrorCode::OverBudget),
            "{key}: {e}"
        );
    }
    let actions = r.raw.subscribe(&info.keys.action).await;
    let x0 = vec![3.0, 0.0];
    r.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 1,
                t: 0.0,
                x: x0,
                q: 0,
            },
        )
        .await;
    within!(5, actions.recv_async()).unwrap();
    let (st, _) = r.server_status().await;
    assert_eq!(st.sessions, 2);
    let (mut d, _) = r.bystander().await;
    sigterm_exits(&mut d, 3.0);
}

/// Parameters that are valid but make a step cost a large fraction of a second
/// (the walker on a 20 µs grid with many line-search trials).
fn heavy() -> Vec<(&'static str, Value)> {
    vec![
        ("sac.dt", num(2e-5)),
        ("sac.k_max", num(30.0)),
        ("sac.omega", num(0.95)),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heavy_sessions_are_refused_by_default() {
    let r = rig("adv-heavy-refused", "{}").await;
    let e = r.create("walker", &heavy()).await.expect_err("over budget");
    assert_eq!(e.code, ErrorCode::OverBudget, "{e}");
    assert!(e.message.contains("(budget."), "the message names the limit: {e}");
    // Memory: the largest grid a single session may have is refused too.
    let e = r
        .create("cart-pendulum", &[("sac.dt", num(1e-5)), ("sac.horizon", num(1.0))])
        .await
        .expect_err("over budget");
    assert!(
        matches!(e.code, ErrorCode::OverBudget | ErrorCode::InvalidParams),
        "{e}"
    );
    // The default walker is admitted.
    r.create("walker", &[]).await.expect("the default walker fits");
    r.bystander().await;
    // The step estimate alone refuses too (a server with a 1 ms budget).
    let r = rig("adv-heavy-estimate", "{ budget: { max_step_estimate_ms: 1 } }").await;
    let e = r.create("walker", &heavy()[..1]).await.expect_err("over budget");
    assert_eq!(e.code, ErrorCode::OverBudget, "{e}");
    assert!(e.message.contains("budget.max_step_estimate_ms"), "{e}");
    r.bystander().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_session_never_steps_on_the_thread_that_receives_states() {
    // The daemon steps a session on the thread that received its state only
    // while its steps are known to be short (`compute_inline_us`); a slow one
    // there would stall every session's states for a whole step. The slow
    // session (steps of a tenth of a second or more, within a generous
    // deadline so they commit actions) gets a state only when the compute
    // threads are asleep (300 ms after its last action), for 4 states past
    // the 8 steps after which a fast one would qualify.
    let r = rig(
        "adv-slow-inline",
        "{ budget: { step_deadline_ms: 2000, max_step_estimate_ms: 100000, max_session_memory_mib: 1024 } }",
    )
    .await;
    let mut slow = heavy();
    slow.push(("sac.horizon", num(1.99)));
    let info = r.create("walker", &slow).await.expect("admitted");
    let actions = r.raw.subscribe(&info.keys.action).await;
    let x0 = sac_models::model("walker").unwrap().default_preset().x0;
    let mut slowest_step = Duration::ZERO;
    let mut shortest_step = Duration::MAX;
    let t_end = Instant::now() + Duration::from_secs(20);
    let mut seq = 0;
    while seq < 12 && Instant::now() < t_end {
        seq += 1;
        let msg = StateMsg {
            seq,
            t: seq as f64 * 0.01,
            x: x0.clone(),
            q: 0,
        };
        r.raw.put_state(&info.session, &msg).await;
        let a = within!(5, actions.recv_async()).unwrap();
        let a: sac_proto::ActionMsg = codec::decode(&a.payload().to_bytes(), Format::Bincode).unwrap();
        assert_eq!(a.seq, seq);
        let step = Duration::from_micros(u64::from(a.compute_us));
        slowest_step = slowest_step.max(step);
        shortest_step = shortest_step.min(step);
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    assert_eq!(seq, 12, "the slow session answered only {seq} states in 20 s");
    eprintln!("the slow session's steps: {shortest_step:?} to {slowest_step:?}");
    // Otherwise the test below proves nothing.
    assert!(shortest_step > Duration::from_millis(60), "{shortest_step:?}");
    let (_, report) = r.bystander().await;
    // A step on the receiving thread would hold the bystander's states for
    // most of its length (the bystander sends every 2 ms).
    assert!(
        report.rtt(100.0) < shortest_step.as_secs_f64() * 1e3 * 0.6,
        "the bystander waited {:.1} ms once, the slow session's steps take {shortest_step:?}",
        report.rtt(100.0)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn steps_past_the_deadline_end_in_timeout_and_starve_nobody() {
    // Admission let through (a generous estimate budget), so only the step
    // deadline and round-robin scheduling protect the bystander.
    let r = rig(
        "adv-deadline",
        "{ budget: { step_deadline_ms: 20, max_step_estimate_ms: 100000, max_session_memory_mib: 1024 } }",
    )
    .await;
    let mut heavy_sessions = vec![];
    for _ in 0..2 {
        let info = r.create("walker", &heavy()).await.expect("admitted");
        let errors = r.raw.subscribe(&info.keys.error).await;
        heavy_sessions.push((info, errors));
    }
    // Feed both as fast as the rate limit allows, for two seconds, while the
    // bystander runs and an operator polls status.
    let entry = sac_models::model("walker").unwrap();
    let x0 = entry.default_preset().x0;
    let t_end = Instant::now() + Duration::from_secs(2);
    let mut seq = 0;
    let mut worst_status = Duration::ZERO;
    while Instant::now() < t_end {
        seq += 1;
        for (info, _) in &heavy_sessions {
            r.raw
                .put_state(
                    &info.session,
                    &StateMsg {
                        seq,
                        t: seq as f64 * 0.01,
                        x: x0.clone(),
                        q: 0,
                    },
                )
                .await;
        }
        if seq % 10 == 0 {
            let t = Instant::now();
            let all: Vec<SessionStatus> = r.raw.get_all(&keys::all_session_status(&r.d.ns)).await;
            worst_status = worst_status.max(t.elapsed());
            assert!(all.len() >= 3);
            let (_, took) = r.server_status().await;
            worst_status = worst_status.max(took);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for (info, errors) in &heavy_sessions {
        let e = next_error(errors, 5.0).await;
        assert_eq!(e.code, ErrorCode::Timeout, "{e}");
        assert!(e.seq.is_some());
        let st: SessionStatus = r
            .raw
            .get(&keys::session_status(&r.d.ns, &info.session), None)
            .await
            .unwrap()
            .unwrap();
        assert!(st.counters.timeouts > 0, "{:?}", st.counters);
    }
    let (st, _) = r.server_status().await;
    assert!(st.load > 0.3, "load counts the pinned threads: {}", st.load);
    eprintln!("slowest status reply during the heavy steps: {worst_status:?}");
    // A status reply never waits for a step (the gets include their own
    // 3 s reply collection, which ends when the daemon's replies are done).
    assert!(worst_status < Duration::from_secs(2), "{worst_status:?}");
    let raw = r.raw.clone();
    let heavy_ids: Vec<String> = heavy_sessions.iter().map(|(i, _)| i.session.clone()).collect();
    let (mut d, _) = r.bystander().await;
    // Both heavy sessions get a state, so steps are running when SIGTERM
    // comes: sacd still exits 0 within the step deadline + 0.5 s grace +
    // Zenoh's close.
    for id in &heavy_ids {
        raw.put_state(
            id,
            &StateMsg {
                seq: seq + 1,
                t: (seq + 1) as f64 * 0.01,
                x: x0.clone(),
                q: 0,
            },
        )
        .await;
    }
    tokio::time::sleep(Duration::from_millis(5)).await;
    sigterm_exits(&mut d, 3.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_subscriber_stalls_nobody() {
    let r = routed_rig("adv-frozen").await;
    frozen_beside(r, "peer").await;
}

/// The same straight to the daemon, the frozen client in Zenoh's client
/// mode: the daemon routes every sample to it, then closes its link when
/// its lease runs out, which must not block the daemon's receive thread
/// (Zenoh's `SO_LINGER`, set to 0 in `.cargo/config.toml`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_client_of_the_daemon_stalls_nobody() {
    let r = rig("adv-frozen-direct", "{}").await;
    frozen_beside(r, "client").await;
}

/// A client subscribed to everything freezes (SIGSTOP) while another fills
/// every queue towards it for three seconds (past its 1 s lease): status
/// answers and the rig's bystander are never held up.
async fn frozen_beside(r: Rig, mode: &str) {
    let mut cmd = std::process::Command::new(bin("sac-e2e-listen"));
    cmd.arg(&r.d.endpoint)
        .arg(format!("{}/**", r.d.ns))
        .args(["--mode", mode]);
    let frozen = Proc::spawn("listen", cmd);
    let t = Instant::now();
    while !frozen.log_text().contains("listening") {
        assert!(t.elapsed() < Duration::from_secs(10), "listener never subscribed");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    frozen.signal("STOP");
    // 16 KiB samples on a key it matches, sent with Zenoh's default
    // congestion control.
    let junk = keys::models(&r.d.ns).replace("/models", "/junk");
    let blob = vec![7u8; 16 * 1024];
    let t_end = Instant::now() + Duration::from_secs(3);
    let (mut puts, mut last_status) = (0, Instant::now());
    let mut worst_status = Duration::ZERO;
    while Instant::now() < t_end {
        if puts < 20_000 {
            let _ = tokio::time::timeout(Duration::from_secs(1), r.raw.z.put(junk.as_str(), blob.clone())).await;
            puts += 1;
        } else {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        if last_status.elapsed() >= Duration::from_millis(100) {
            let (_, took) = r.server_status().await;
            worst_status = worst_status.max(took);
            last_status = Instant::now();
        }
    }
    eprintln!("{puts} junk puts towards the frozen {mode}; slowest status {worst_status:?}");
    assert!(worst_status < Duration::from_secs(1), "{worst_status:?}");
    let (_, report) = r.bystander().await;
    assert!(report.rtt(100.0) < 1000.0, "a stall of {:.0} ms", report.rtt(100.0));
    frozen.signal("CONT");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_message_is_never_read_whole() {
    let r = rig("adv-oversized", "{}").await;
    let before = sac_e2e::load::rss_kib(r.d.proc.pid());
    // 256 MiB to a key that needs no session (the daemon's model queryable).
    let big = vec![0u8; 256 << 20];
    let _ = tokio::time::timeout(Duration::from_secs(10), r.raw.z.put(keys::models(&r.d.ns), big)).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let after = sac_e2e::load::rss_kib(r.d.proc.pid());
    eprintln!("sacd RSS {before} KiB before, {after} KiB after a 256 MiB put");
    assert!(after < before + 64 * 1024, "RSS grew from {before} to {after} KiB");
    r.bystander().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_eavesdropper_can_neither_drive_nor_answer_a_session() {
    let r = routed_rig("adv-forge").await;
    let id = r.healthy.session.clone();
    let state_key = keys::state(&r.d.ns, &id);
    let action_key = keys::action(&r.d.ns, &id);
    let error_key = keys::error(&r.d.ns, &id);
    // The eavesdropper (a Zenoh client of the router) reads the bystander's
    // states with their tags...
    let mut conf = sac_e2e::client_config(&r.d.endpoint);
    conf.insert_json5("mode", r#""client""#).unwrap();
    let spy = zenoh::open(conf).await.unwrap();
    let states = spy.declare_subscriber(state_key.as_str()).await.unwrap();
    let sample = within!(5, states.recv_async()).unwrap();
    let seen_tag = sample.attachment().expect("states carry a tag").to_bytes().to_vec();
    assert_eq!(seen_tag.len(), 16, "the attachment is a tag, not the capability");
    // ...replays one as a close, a later state, and an update: all refused.
    let close = codec::encode(&ControlRequest::Close, Format::Json);
    let replies = spy
        .get(keys::control(&r.d.ns, &id))
        .payload(close)
        .encoding(codec::JSON_ENCODING)
        .attachment(seen_tag.clone())
        .timeout(Duration::from_secs(3))
        .await
        .unwrap();
    let reply = within!(5, replies.recv_async()).unwrap();
    let e: ErrorReply = codec::decode(&reply.result().unwrap_err().payload().to_bytes(), Format::Json).unwrap();
    assert_eq!(e.code, ErrorCode::NotOwner);
    let forged = codec::encode(
        &StateMsg {
            seq: 1 << 40,
            t: 0.0,
            x: vec![0.0, 0.0],
            q: 0,
        },
        Format::Bincode,
    );
    for _ in 0..50 {
        spy.put(state_key.as_str(), forged.clone())
            .encoding(codec::BINCODE_ENCODING)
            .attachment(seen_tag.clone())
            .await
            .unwrap();
        // Forged actions and a forged end of session on the bystander's keys.
        let a = sac_proto::ActionMsg {
            seq: 0,
            t0: 0.0,
            status: sac_proto::ActionStatus::Applied,
            u: vec![1e6],
            tau: 0.0,
            lambda: 1e6,
            tau_m: 0.0,
            j_init: 0.0,
            j_pred: 0.0,
            dj_dlambda: 0.0,
            t_calc: 0.0,
            compute_us: 0,
        };
        spy.put(action_key.as_str(), codec::encode(&a, Format::Bincode))
            .encoding(codec::BINCODE_ENCODING)
            .attachment(vec![0u8; 16])
            .await
            .unwrap();
        let gone = ErrorReply::new(ErrorCode::UnknownSession, "forged");
        spy.put(error_key.as_str(), codec::encode(&gone, Format::Json))
            .encoding(codec::JSON_ENCODING)
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let st: SessionStatus = r
        .raw
        .get(&keys::session_status(&r.d.ns, &id), None)
        .await
        .unwrap()
        .unwrap();
    assert!(st.counters.not_owner >= 50, "{:?}", st.counters);
    let (_, report) = r.bystander().await;
    assert!(
        report.forged >= 1,
        "the forged actions reached the bystander's key and were dropped"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn floods_and_odd_numbers_are_bounded() {
    let r = rig(
        "adv-floods",
        "{ limits: { max_sessions_per_client: 3, max_status_replies: 2, unknown_session_errors_per_s: 10 } }",
    )
    .await;
    // Per-client quota (the bystander's raw client is another client id: none
    // is given, so every anonymous create shares one quota).
    let mut infos = vec![];
    let mut quota_hit = false;
    for _ in 0..5 {
        // A 2 Hz plant: 1000 states per sample time is 2000 states/s.
        let req = CreateRequest {
            client: Some("greedy".into()),
            lease_ms: Some(u32::MAX),
            overrides: vec![Param::new("sac.sample_time", 0.5)],
            ..CreateRequest::new("cart-pendulum-reduced")
        };
        match r.raw.create_with(&r.d.id, &req).await {
            Ok(info) => infos.push(info),
            Err(e) => {
                assert_eq!(e.code, ErrorCode::TooManySessions, "{e}");
                assert!(e.message.contains("max_sessions_per_client"), "{e}");
                quota_hit = true;
            }
        }
    }
    assert_eq!(infos.len(), 3);
    assert!(quota_hit);
    // The lease is capped (5 minutes by default).
    assert_eq!(infos[0].lease_ms, 300_000);
    // A wildcard status gets at most max_status_replies full replies.
    let all: Vec<SessionStatus> = r.raw.get_all(&keys::all_session_status(&r.d.ns)).await;
    assert_eq!(all.len(), 2, "bounded wildcard status");
    // A state flood is limited to state_rate_per_sample (1000) per sample time.
    let info = &infos[0];
    let errors = r.raw.subscribe(&info.keys.error).await;
    for seq in 1..=2000u64 {
        r.raw
            .put_state(
                &info.session,
                &StateMsg {
                    seq,
                    t: seq as f64 * 1e-3,
                    x: vec![3.0, 0.0],
                    q: 0,
                },
            )
            .await;
    }
    let mut rate_limited = false;
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(3) && !rate_limited {
        if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(500), errors.recv_async()).await {
            let e: ErrorReply = codec::decode(&s.payload().to_bytes(), Format::Json).unwrap();
            rate_limited = e.code == ErrorCode::RateLimited;
        }
    }
    assert!(rate_limited, "a flood of 2000 states at once is rate limited");
    let st: SessionStatus = r
        .raw
        .get(&keys::session_status(&r.d.ns, &info.session), None)
        .await
        .unwrap()
        .unwrap();
    assert!(st.counters.states < 1500, "{:?}", st.counters);
    // A seq after which nothing is larger, and a plant time too large for dt.
    tokio::time::sleep(Duration::from_millis(150)).await;
    r.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: u64::MAX,
                t: 5.0,
                x: vec![3.0, 0.0],
                q: 0,
            },
        )
        .await;
    let e = loop {
        let e = next_error(&errors, 5.0).await;
        if e.seq == Some(u64::MAX) {
            break e;
        }
    };
    assert_eq!(e.code, ErrorCode::Malformed, "{e}");
    // Fresh unknown ids: one budget over all ids, not one per id.
    let unknown_errors = r.raw.subscribe(&format!("{}/ses/*/error", r.d.ns)).await;
    let state = codec::encode(
        &StateMsg {
            seq: 1,
            t: 0.0,
            x: vec![0.0],
            q: 0,
        },
        Format::Bincode,
    );
    for i in 0..300 {
        r.raw
            .put_raw(
                &keys::state(&r.d.ns, &format!("nobody{i}")),
                state.clone(),
                codec::BINCODE_ENCODING,
            )
            .await;
    }
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let mut told = 0;
    while let Ok(Some(s)) = unknown_errors.try_recv() {
        if s.key_expr().as_str().contains("/nobody") {
            told += 1;
        }
    }
    eprintln!("300 states for unknown ids: {told} unknown_session errors");
    assert!(told <= 40, "{told} errors for 300 unknown ids within ~1 s");
    r.bystander().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plant_time_too_large_for_its_grid_is_an_error_not_silence() {
    let r = rig("adv-time", "{}").await;
    let info = r.create("cart-pendulum-reduced", &[]).await.unwrap();
    let errors = r.raw.subscribe(&info.keys.error).await;
    let actions = r.raw.subscribe(&info.keys.action).await;
    // UNIX time is fine...
    r.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 1,
                t: 1.8e9,
                x: vec![3.0, 0.0],
                q: 0,
            },
        )
        .await;
    let a = within!(5, actions.recv_async()).unwrap();
    let a: sac_proto::ActionMsg = codec::decode(&a.payload().to_bytes(), Format::Bincode).unwrap();
    assert_eq!(a.status, sac_proto::ActionStatus::Applied);
    // ...1e15 s is not.
    r.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 2,
                t: 1e15,
                x: vec![3.0, 0.0],
                q: 0,
            },
        )
        .await;
    let e = next_error(&errors, 5.0).await;
    assert_eq!((e.code, e.seq), (ErrorCode::InvalidParams, Some(2)), "{e}");
    // A state the model blows up from: the prediction diverges (internal).
    tokio::time::sleep(Duration::from_millis(150)).await;
    r.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 3,
                t: 1.0,
                x: vec![1e308, 1e308],
                q: 0,
            },
        )
        .await;
    let e = next_error(&errors, 5.0).await;
    assert_eq!((e.code, e.seq), (ErrorCode::Internal, Some(3)), "{e}");
    assert!(e.message.contains("diverged"), "{e}");
    r.bystander().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_of_the_old_protocol_gets_a_clear_error() {
    let r = rig("adv-v1", "{}").await;
    for version in [1, 2, 3] {
        let req = CreateRequest {
            version,
            ..CreateRequest::new("cart-pendulum-reduced")
        };
        let e = r.raw.create_with(&r.d.id, &req).await.expect_err("an old version");
        assert_eq!(e.code, ErrorCode::UnsupportedVersion, "{e}");
        assert!(e.message.contains("this server speaks 4"), "{e}");
    }
    // A version-1 bincode state (schema v1) on a live session, correctly tagged.
    let info = r.create("cart-pendulum-reduced", &[]).await.unwrap();
    let errors = r.raw.subscribe(&info.keys.error).await;
    let state = codec::encode(
        &StateMsg {
            seq: 1,
            t: 0.0,
            x: vec![3.0, 0.0],
            q: 0,
        },
        Format::Bincode,
    );
    r.raw
        .put_raw(&info.keys.state, state, "application/x-sac-bincode;v1")
        .await;
    let e = next_error(&errors, 5.0).await;
    assert_eq!(e.code, ErrorCode::UnsupportedVersion, "{e}");
    r.bystander().await;
}
