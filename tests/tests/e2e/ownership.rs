//! Session ownership, against the real `sacd` over loopback: only the creator,
//! holding the capability `SessionInfo.owner`, may drive or close its session.
//! Another client that knows the (public) session id — with no attachment, or
//! a wrong one — is refused with `not_owner` and counted, and the owner's
//! session carries on undisturbed.

use std::time::Duration;

use sac_client::{Client, ClientError, ConnectConfig, SessionRequest};
use sac_core::DynOutcome;
use sac_e2e::healthy::same_action;
use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, unique_ns, wait_until};
use sac_proto::{ActionMsg, ControlRequest, ErrorCode, Param, SessionStatus, StateMsg, keys};

/// The session's status once its `not_owner` counter has reached `n`.
async fn refused(raw: &Raw, ns: &str, id: &str, n: u64) -> SessionStatus {
    let key = keys::session_status(ns, id);
    wait_until(10.0, async || {
        let st: SessionStatus = raw.get(&key, None).await?.ok()?;
        (st.counters.not_owner >= n).then_some(st)
    })
    .await
    .unwrap_or_else(|| panic!("the server did not count {n} refusals within 10 s"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_client_can_neither_drive_nor_update_nor_close_a_session() {
    let ns = unique_ns("ownership");
    let d = Daemon::start(&ns, &[]).await;
    let owner = Client::connect(ConnectConfig {
        namespace: ns.clone(),
        ..ConnectConfig::endpoint(&d.endpoint)
    })
    .await
    .unwrap();
    // A fixed t_calc, so the owner's actions can be checked bit for bit
    // against a controller here fed only the owner's states.
    let session = owner
        .create(
            SessionRequest::new("cart-pendulum-reduced")
                .preset("paper-1khz")
                .set("server.adapt_t_calc", false),
        )
        .await
        .unwrap();
    let (entry, preset) = sac_models::resolve("cart-pendulum-reduced", Some("paper-1khz"), &[]).unwrap();
    let mut local = entry.controller(&preset).unwrap();
    let mut out = DynOutcome::default();
    let id = session.id().to_string();
    assert_eq!(session.info().owner.len(), 64);
    let a = session
        .step(1, 0.0, &[3.0, 0.0], 0, Duration::from_secs(5))
        .await
        .unwrap();
    assert_eq!(a.seq, 1);
    local.step(0.0, &[3.0, 0.0], 0, &mut out).unwrap();
    assert!(
        same_action(&a, &out),
        "step 1 differs from the local controller's: {a:?}"
    );

    // A stranger with the id (listings show it) but not the capability.
    let stranger = Raw::connect(&d.endpoint, &ns).await;
    let errors = stranger.subscribe(&keys::error(&ns, &id)).await;
    let actions = stranger.subscribe(&keys::action(&ns, &id)).await;
    let wrong = "ffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffff";
    for (k, owner_bytes) in [None, Some(wrong), Some("")].into_iter().enumerate() {
        let s = StateMsg {
            seq: 100 + k as u64,
            t: 0.1,
            x: vec![0.5, 0.0],
            q: 0,
        };
        stranger.put_state_as(&id, &s, owner_bytes).await;
        refused(&stranger, &ns, &id, k as u64 + 1).await;
    }
    let e: sac_proto::ErrorReply = sac_proto::decode(
        &tokio::time::timeout(Duration::from_secs(5), errors.recv_async())
            .await
            .unwrap()
            .unwrap()
            .payload()
            .to_bytes(),
        sac_proto::Format::Json,
    )
    .unwrap();
    assert_eq!(e.code, ErrorCode::NotOwner, "{e:?}");
    // All three refused, none taken as a state.
    let st = refused(&stranger, &ns, &id, 3).await;
    assert_eq!((st.counters.not_owner, st.counters.states), (3, 1), "{:?}", st.counters);
    // No action answered the stranger's states: had the server taken one, its
    // action would come out before the answer to the owner's next state.
    let a = session
        .step(2, 0.001, &[3.0, 0.0], 0, Duration::from_secs(5))
        .await
        .unwrap();
    assert_eq!(a.seq, 2);
    loop {
        let s = tokio::time::timeout(Duration::from_secs(5), actions.recv_async())
            .await
            .expect("the stranger's subscriber sees the owner's action 2")
            .unwrap();
        let seen: ActionMsg = sac_proto::decode(&s.payload().to_bytes(), sac_proto::Format::Bincode).unwrap();
        assert!(seen.seq < 100, "a stranger's state was computed: seq {}", seen.seq);
        if seen.seq == 2 {
            break;
        }
    }
    local.step(0.001, &[3.0, 0.0], 0, &mut out).unwrap();
    assert!(
        same_action(&a, &out),
        "step 2 differs from the local controller's: {a:?}"
    );

    for owner_bytes in [None, Some(wrong)] {
        let r = stranger
            .control_as(&id, &ControlRequest::Close, owner_bytes)
            .await
            .expect("a reply");
        assert_eq!(r.unwrap_err().code, ErrorCode::NotOwner);
        let up = ControlRequest::Update {
            overrides: vec![Param::new("sac.horizon", 0.5)],
        };
        let r = stranger.control_as(&id, &up, owner_bytes).await.expect("a reply");
        assert_eq!(r.unwrap_err().code, ErrorCode::NotOwner);
    }
    // The SDK without the capability is refused the same way.
    let other = Client::connect(ConnectConfig {
        namespace: ns.clone(),
        ..ConnectConfig::endpoint(&d.endpoint)
    })
    .await
    .unwrap();
    match other.close_session(&id, wrong).await {
        Err(ClientError::Rejected(e)) => assert_eq!(e.code, ErrorCode::NotOwner),
        r => panic!("a stranger's close: {r:?}"),
    }

    // Counted, and the owner's session is untouched: same horizon, and its
    // next action still the local controller's, bit for bit.
    let st: SessionStatus = stranger
        .get(&keys::session_status(&ns, &id), None)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(st.counters.not_owner, 3 + 4 + 1, "{:?}", st.counters);
    assert!(
        st.params
            .iter()
            .any(|p| p.key == "sac.horizon" && p.value == sac_proto::Value::Num(0.28)),
        "{:?}",
        st.params
    );
    let a = session
        .step(3, 0.002, &[3.0, 0.0], 0, Duration::from_secs(5))
        .await
        .unwrap();
    assert_eq!(a.seq, 3);
    local.step(0.002, &[3.0, 0.0], 0, &mut out).unwrap();
    assert!(
        same_action(&a, &out),
        "step 3 differs from the local controller's: {a:?}"
    );
    // The owner can update and close.
    session.update(vec![Param::new("sac.horizon", 0.3)]).await.unwrap();
    session.close().await.unwrap();
}
