//! Bad input of every kind gets its documented error, the daemon stays up, and
//! a healthy session beside it keeps receiving correct actions throughout.

use std::time::Duration;

use sac_e2e::healthy::Healthy;
use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, unique_ns, within};
use sac_proto::codec::{self, Format};
use sac_proto::{ErrorCode, ErrorReply, Param, ServerStatus, StateMsg, Value, keys};

/// A daemon that publishes every error sample (no 100 ms throttle per code),
/// so one bad input after another each gets its own without waiting.
const EVERY_ERROR: &str = "{ limits: { error_interval_ms: 0 } }";

struct Setup {
    d: Daemon,
    raw: Raw,
    healthy: Healthy,
}

async fn setup(test: &str, config: Option<&str>) -> Setup {
    let ns = unique_ns(test);
    let mut extra = vec![];
    let path;
    if let Some(text) = config {
        path = std::env::temp_dir().join(format!("{ns}.json5"));
        std::fs::write(&path, text).unwrap();
        extra.push("--config".to_string());
        extra.push(path.display().to_string());
    }
    let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
    let d = Daemon::start(&ns, &extra).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let healthy = Healthy::start(&d.endpoint, &ns, &d.id, Duration::from_millis(2)).await;
    Setup { d, raw, healthy }
}

impl Setup {
    /// Lets the healthy session run a while, checks the daemon still answers,
    /// and that the healthy session verified actions all along.
    async fn finish(self) {
        tokio::time::sleep(Duration::from_millis(800)).await;
        let st: Option<Result<ServerStatus, ErrorReply>> =
            self.raw.get(&keys::server_status(&self.d.ns, &self.d.id), None).await;
        assert!(matches!(st, Some(Ok(_))), "the daemon stopped answering");
        let verified = within!(10, self.healthy.finish());
        assert!(verified >= 50, "the healthy session verified only {verified} actions");
        let mut d = self.d;
        assert!(
            d.proc.child.try_wait().unwrap().is_none(),
            "sacd exited:\n{}",
            d.proc.log_text()
        );
    }

    async fn victim(&self) -> (sac_proto::SessionInfo, sac_e2e::raw::Sub) {
        let info = self
            .raw
            .create(&self.d.id, "cart-pendulum-reduced", None, vec![])
            .await
            .expect("victim session");
        let errors = self.raw.subscribe(&info.keys.error).await;
        (info, errors)
    }
}

async fn next_error(errors: &sac_e2e::raw::Sub) -> ErrorReply {
    let s = within!(5, errors.recv_async()).unwrap();
    codec::decode(&s.payload().to_bytes(), Format::Json).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_payloads_get_malformed() {
    let s = setup("malformed", Some(EVERY_ERROR)).await;
    let (info, errors) = s.victim().await;
    s.raw
        .put_raw(&info.keys.state, vec![1, 2, 3], codec::BINCODE_ENCODING)
        .await;
    assert_eq!(next_error(&errors).await.code, ErrorCode::Malformed);
    s.raw
        .put_raw(&info.keys.state, b"{\"seq\": 1, \"t\": ".to_vec(), codec::JSON_ENCODING)
        .await;
    assert_eq!(next_error(&errors).await.code, ErrorCode::Malformed);
    s.raw.put_raw(&info.keys.state, b"hello".to_vec(), "text/plain").await;
    assert_eq!(next_error(&errors).await.code, ErrorCode::UnsupportedEncoding);
    s.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wrong_dimensions_get_dimension_mismatch() {
    let s = setup("dimension", Some(EVERY_ERROR)).await;
    let (info, errors) = s.victim().await;
    s.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 1,
                t: 0.0,
                x: vec![1.0, 2.0, 3.0],
                q: 0,
            },
        )
        .await;
    let e = next_error(&errors).await;
    assert_eq!(e.code, ErrorCode::DimensionMismatch);
    assert_eq!(e.seq, Some(1));
    s.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 2,
                t: 0.0,
                x: vec![1.0, 2.0],
                q: 5,
            },
        )
        .await;
    assert_eq!(next_error(&errors).await.code, ErrorCode::DimensionMismatch);
    s.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nan_and_infinite_states_get_non_finite() {
    let s = setup("nan", Some(EVERY_ERROR)).await;
    let (info, errors) = s.victim().await;
    let actions = s.raw.subscribe(&info.keys.action).await;
    s.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 1,
                t: 0.0,
                x: vec![f64::NAN, 0.0],
                q: 0,
            },
        )
        .await;
    assert_eq!(next_error(&errors).await.code, ErrorCode::NonFinite);
    s.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 2,
                t: f64::INFINITY,
                x: vec![0.0, 0.0],
                q: 0,
            },
        )
        .await;
    assert_eq!(next_error(&errors).await.code, ErrorCode::NonFinite);
    // The session itself is not poisoned: a good state still gets an action.
    s.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 3,
                t: 0.0,
                x: vec![3.0, 0.0],
                q: 0,
            },
        )
        .await;
    within!(5, actions.recv_async()).unwrap();
    s.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_models_and_presets_are_refused() {
    let s = setup("unknown-model", None).await;
    let e = s.raw.create(&s.d.id, "warp-drive", None, vec![]).await.unwrap_err();
    assert_eq!(e.code, ErrorCode::UnknownModel);
    let e = s
        .raw
        .create(&s.d.id, "pendubot", Some("nope"), vec![])
        .await
        .unwrap_err();
    assert_eq!(e.code, ErrorCode::UnknownPreset);
    s.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn invalid_parameters_are_refused_with_the_field() {
    let s = setup("invalid-params", None).await;
    let p = |k: &str, v: Value| {
        vec![Param {
            key: k.into(),
            value: v,
        }]
    };
    for (over, field) in [
        (p("sac.horizon", Value::Num(-1.0)), None),
        (p("cost.r", Value::List(vec![-0.3])), None),
        (p("cost.q", Value::List(vec![1.0, 2.0, 3.0])), Some("cost.q")),
        (p("sac.nonsense", Value::Num(1.0)), Some("sac.nonsense")),
        (p("sac.saturation", Value::Text("magic".into())), Some("sac.saturation")),
        (p("bounds.min", Value::List(vec![1.0])), None),
        (p("server.warp", Value::Bool(true)), Some("server.warp")),
        // The cart-pendulum defines no extra running cost.
        (
            p("cost.penalty", Value::Text("terrain-clearance".into())),
            Some("cost.penalty"),
        ),
    ] {
        let key = over[0].key.clone();
        let e = s
            .raw
            .create(&s.d.id, "cart-pendulum-reduced", None, over)
            .await
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::InvalidParams, "{key}: {e}");
        if let Some(f) = field {
            assert_eq!(e.field.as_deref(), Some(f), "{key}");
        }
    }
    // A live update is validated the same way and leaves the session as it was.
    let (info, _) = s.victim().await;
    let r = s
        .raw
        .control(
            &info.session,
            &sac_proto::ControlRequest::Update {
                overrides: p("sac.omega", Value::Num(2.0)),
            },
        )
        .await;
    assert_eq!(r.unwrap().unwrap_err().code, ErrorCode::InvalidParams);
    s.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversized_payloads_get_payload_too_large() {
    let s = setup("oversized", None).await;
    let (info, errors) = s.victim().await;
    let big = StateMsg {
        seq: 1,
        t: 0.0,
        x: vec![0.0; 10_000],
        q: 0,
    };
    s.raw.put_state(&info.session, &big).await;
    assert_eq!(next_error(&errors).await.code, ErrorCode::PayloadTooLarge);
    let huge = vec![b' '; 100_000];
    let r: Option<Result<sac_proto::SessionInfo, ErrorReply>> =
        s.raw.get(&keys::create(&s.d.ns, &s.d.id), Some(huge)).await;
    assert_eq!(r.unwrap().unwrap_err().code, ErrorCode::PayloadTooLarge);
    // A create sent to the listing key is refused, naming the create key.
    let r: Option<Result<sac_proto::SessionList, ErrorReply>> =
        s.raw.get(&keys::sessions(&s.d.ns, &s.d.id), Some(b"{}".to_vec())).await;
    let e = r.unwrap().unwrap_err();
    assert_eq!(e.code, ErrorCode::Malformed);
    assert!(e.message.contains(&keys::create(&s.d.ns, &s.d.id)), "{e:?}");
    s.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn states_for_unknown_sessions_get_unknown_session() {
    let s = setup("unknown-session", None).await;
    let ghost = "0123456789abcdef0123456789abcdef";
    let errors = s.raw.subscribe(&keys::error(&s.d.ns, ghost)).await;
    s.raw
        .put_state(
            ghost,
            &StateMsg {
                seq: 1,
                t: 0.0,
                x: vec![0.0, 0.0],
                q: 0,
            },
        )
        .await;
    assert_eq!(next_error(&errors).await.code, ErrorCode::UnknownSession);
    let r = s.raw.control(ghost, &sac_proto::ControlRequest::Close).await;
    assert_eq!(r.unwrap().unwrap_err().code, ErrorCode::UnknownSession);
    s.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn out_of_order_states_are_dropped_and_counted() {
    let s = setup("out-of-order", None).await;
    let (info, errors) = s.victim().await;
    let actions = s.raw.subscribe(&info.keys.action).await;
    s.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 5,
                t: 0.5,
                x: vec![3.0, 0.0],
                q: 0,
            },
        )
        .await;
    within!(5, actions.recv_async()).unwrap();
    s.raw
        .put_state(
            &info.session,
            &StateMsg {
                seq: 3,
                t: 0.3,
                x: vec![3.0, 0.0],
                q: 0,
            },
        )
        .await;
    let e = next_error(&errors).await;
    assert_eq!(e.code, ErrorCode::OutOfOrder);
    assert_eq!(e.seq, Some(3));
    let st: sac_proto::SessionStatus = s.raw.get(&info.keys.status, None).await.unwrap().unwrap();
    assert_eq!(st.counters.stale, 1);
    assert_eq!(st.counters.actions, 1);
    s.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_beyond_the_rate_limit_gets_rate_limited() {
    let s = setup("flood", Some("{ limits: { max_state_rate_hz: 1000 } }")).await;
    let (info, errors) = s.victim().await;
    for k in 0..3000u64 {
        s.raw
            .put_state(
                &info.session,
                &StateMsg {
                    seq: k + 1,
                    t: k as f64 * 1e-3,
                    x: vec![3.0, 0.0],
                    q: 0,
                },
            )
            .await;
    }
    let mut codes = vec![];
    while let Ok(Ok(sample)) = tokio::time::timeout(Duration::from_millis(500), errors.recv_async()).await {
        let e: ErrorReply = codec::decode(&sample.payload().to_bytes(), Format::Json).unwrap();
        codes.push(e.code);
    }
    assert!(codes.contains(&ErrorCode::RateLimited), "got {codes:?}");
    // Error samples are throttled: a flood does not become a flood of errors.
    assert!(codes.len() < 100, "{} error samples", codes.len());
    let st: sac_proto::SessionStatus = s.raw.get(&info.keys.status, None).await.unwrap().unwrap();
    assert!(st.counters.rejected > 1000, "rejected {}", st.counters.rejected);
    s.finish().await;
}
