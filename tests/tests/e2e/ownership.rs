//! Session ownership, against the real `sacd` over loopback: only the creator,
//! holding the capability `SessionInfo.owner`, may drive or close its session.
//! Another client that knows the (public) session id — with no attachment, or
//! a wrong one — is refused with `not_owner` and counted, and the owner's
//! session carries on undisturbed.

use std::time::Duration;

use sac_client::{Client, ClientError, ConnectConfig, SessionRequest};
use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, unique_ns};
use sac_proto::{ControlRequest, ErrorCode, Param, SessionStatus, StateMsg, keys};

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
    let session = owner
        .create(SessionRequest::new("cart-pendulum-reduced").preset("paper-1khz"))
        .await
        .unwrap();
    let id = session.id().to_string();
    assert_eq!(session.info().owner.len(), 64);
    let a = session
        .step(1, 0.0, &[3.0, 0.0], 0, Duration::from_secs(5))
        .await
        .unwrap();
    assert_eq!(a.seq, 1);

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
        tokio::time::sleep(Duration::from_millis(150)).await; // past the error throttle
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
    // No action answered the stranger's states.
    tokio::time::sleep(Duration::from_millis(200)).await;
    while let Ok(Some(s)) = actions.try_recv() {
        let a: sac_proto::ActionMsg = sac_proto::decode(&s.payload().to_bytes(), sac_proto::Format::Bincode).unwrap();
        assert!(a.seq < 100, "a stranger's state was computed: seq {}", a.seq);
    }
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

    // Counted, and the owner's session is untouched: same horizon, still stepping.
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
        .step(2, 0.001, &[3.0, 0.0], 0, Duration::from_secs(5))
        .await
        .unwrap();
    assert_eq!(a.seq, 2);
    assert!(!a.u.is_empty() || a.j_init.is_finite());
    // The owner can update and close.
    session.update(vec![Param::new("sac.horizon", 0.3)]).await.unwrap();
    session.close().await.unwrap();
}
