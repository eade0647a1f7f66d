//! Batches (docs/protocol.md, batches): many sessions' states in one sample.
//! A gateway's plants get, bit for bit, the actions of in-process
//! controllers fed the same states; every kind of bad batch or bad entry is
//! refused with its own error, touches only its own session, and leaves a
//! bystander on its own keys verified throughout.

use std::time::Duration;

use sac_client::{Client, ConnectConfig, Gateway, GatewayEvent, PlantId, SessionRequest};
use sac_core::DynOutcome;
use sac_e2e::healthy::{Healthy, same_action};
use sac_e2e::raw::{Raw, attachment_for};
use sac_e2e::{Daemon, unique_ns, within};
use sac_proto::batch::{BatchReader, BatchWriter};
use sac_proto::codec::{self, Format};
use sac_proto::{ActionMsg, ErrorCode, ErrorReply, Param, SessionStatus, StateMsg, Value, keys};

const PLANTS: usize = 8;
const STEPS: u64 = 60;

fn cp_request() -> SessionRequest {
    SessionRequest::new("cart-pendulum-reduced")
        .preset("paper-1khz")
        .set("server.adapt_t_calc", false)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gateway_drives_many_sessions_bit_for_bit() {
    let ns = unique_ns("batch-gw");
    let d = Daemon::start(&ns, &[]).await;
    let bystander = Healthy::start(&d.endpoint, &ns, &d.id, Duration::from_millis(2)).await;
    let mut cfg = ConnectConfig::endpoint(&d.endpoint);
    cfg.namespace = ns.clone();
    let client = Client::connect(cfg).await.unwrap();
    client.wait_for_server(Duration::from_secs(10)).await.unwrap();
    let mut gw = Gateway::open(&client, &d.id).await.unwrap();
    let (entry, preset) = sac_models::resolve("cart-pendulum-reduced", Some("paper-1khz"), &[]).unwrap();
    let mut locals = vec![];
    let mut plants = vec![];
    let mut ids = vec![];
    for _ in 0..PLANTS {
        let s = client.create(cp_request()).await.unwrap();
        ids.push(s.id().to_string());
        plants.push(gw.add(s).await.unwrap());
        locals.push(entry.controller(&preset).unwrap());
    }
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), PLANTS);
    // Each plant starts from its own state, so a mixed-up answer would show.
    let xs = sac_e2e::load::states(0.01, PLANTS * 7);
    let ts = preset.sac.sample_time;
    let mut out = DynOutcome::default();
    let mut events = vec![];
    for k in 0..STEPS {
        let t = k as f64 * ts;
        let states = sac_e2e::load::lockstep_batch(&plants, k, t, &xs, 7);
        gw.publish(&states).await.unwrap();
        let mut got: Vec<Option<ActionMsg>> = vec![None; PLANTS];
        while got.iter().any(Option::is_none) {
            within!(5, gw.next_events(&mut events)).unwrap();
            for ev in events.drain(..) {
                match ev {
                    GatewayEvent::Action(PlantId(p), a) => {
                        assert!(got[p].is_none(), "plant {p}: two actions for step {k}");
                        got[p] = Some(a);
                    }
                    other => panic!("step {k}: {other:?}"),
                }
            }
        }
        for (p, a) in got.into_iter().enumerate() {
            let a = a.unwrap();
            assert_eq!(a.seq, k + 1, "plant {p} answers its own state");
            assert_eq!(a.t0.to_bits(), t.to_bits());
            locals[p].step(t, states[p].x, 0, &mut out).unwrap();
            assert!(
                same_action(&a, &out),
                "plant {p}, step {k}: {a:?} differs from in-process"
            );
        }
    }
    assert_eq!(gw.forged_samples(), 0);
    let st = gw.session(plants[3]).status().await.unwrap();
    assert_eq!((st.counters.states, st.counters.actions), (STEPS, STEPS));
    assert_eq!(st.counters.rejected, 0);
    // A plant's session still answers its own requests through the gateway.
    let params = gw
        .session(plants[0])
        .update(vec![Param::new("sac.gamma", -20.0)])
        .await
        .unwrap();
    assert!(
        params
            .iter()
            .any(|p| p.key == "sac.gamma" && p.value == Value::Num(-20.0))
    );
    gw.close().await.unwrap();
    let r = bystander.finish_report().await;
    assert!(r.verified > 10 && r.forged == 0, "bystander: {r:?}");
}

/// A batch of `entries` (session, owner key, state) on `channel`, each tagged
/// for its session's state key with the owner key given (a wrong one to forge).
fn batch(ns: &str, entries: &[(&str, &str, &StateMsg)]) -> Vec<u8> {
    let mut w = BatchWriter::new();
    for (session, owner, s) in entries {
        let payload = codec::encode(*s, Format::Bincode);
        let tag = attachment_for(owner, &keys::state(ns, session), &payload);
        let tag: [u8; 16] = tag.try_into().unwrap_or([0; 16]);
        w.push(session, &tag, &payload);
    }
    w.as_bytes().to_vec()
}

async fn next_error(sub: &sac_e2e::raw::Sub) -> ErrorReply {
    let s = within!(5, sub.recv_async()).unwrap();
    codec::decode(&s.payload().to_bytes(), Format::Json).unwrap()
}

async fn status(raw: &Raw, session: &str) -> SessionStatus {
    raw.get(&keys::session_status(&raw.ns, session), None)
        .await
        .unwrap()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_batches_and_bad_entries_touch_nothing_else() {
    let ns = unique_ns("batch-bad");
    let path = std::env::temp_dir().join(format!("{ns}.json5"));
    std::fs::write(&path, "{ limits: { error_interval_ms: 0, max_batch_channels: 2 } }").unwrap();
    let d = Daemon::start(&ns, &["--config", path.to_str().unwrap()]).await;
    let healthy = Healthy::start(&d.endpoint, &ns, &d.id, Duration::from_millis(2)).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let over = || {
        vec![Param {
            key: "server.adapt_t_calc".into(),
            value: Value::Bool(false),
        }]
    };
    let a = raw
        .create(&d.id, "cart-pendulum-reduced", Some("paper-1khz"), over())
        .await
        .unwrap();
    let b = raw
        .create(&d.id, "cart-pendulum-reduced", Some("paper-1khz"), over())
        .await
        .unwrap();
    let (ka, kb) = (raw.owner(&a.session).unwrap(), raw.owner(&b.session).unwrap());
    let channel = "gtest1";
    let actions = raw.subscribe(&keys::batch_action(&ns, &d.id, channel)).await;
    let refused = raw.subscribe(&keys::batch_error(&ns, &d.id, channel)).await;
    let a_errors = raw.subscribe(&a.keys.error).await;
    let b_errors = raw.subscribe(&b.keys.error).await;
    let nowhere_errors = raw.subscribe(&keys::error(&ns, "nosuch")).await;
    let x = sac_e2e::load::states(0.01, 3).remove(2);
    let st = |seq: u64, x: Vec<f64>| StateMsg {
        seq,
        t: seq as f64 * 0.001,
        x,
        q: 0,
    };
    // A batch on any channel (tags are the entries'; the sample has none).
    let put_on = |channel: &str, bytes: Vec<u8>, enc: &'static str| {
        let (raw, key) = (raw.clone(), keys::batch_state(&ns, &d.id, channel));
        async move { raw.put_raw_as(&key, bytes, enc, None).await }
    };
    let put = |bytes: Vec<u8>, enc: &'static str| put_on(channel, bytes, enc);

    // 1. Whole batches that cannot be read: each refused on the channel's
    //    error key with its own code, nothing offered to anyone.
    put(vec![0xff; 40], codec::BINCODE_ENCODING).await;
    assert_eq!(next_error(&refused).await.code, ErrorCode::Malformed);
    let mut huge_count = batch(&ns, &[(&a.session, &ka, &st(1, x.clone()))]);
    huge_count[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    put(huge_count, codec::BINCODE_ENCODING).await;
    assert_eq!(next_error(&refused).await.code, ErrorCode::Malformed);
    let good = batch(&ns, &[(&a.session, &ka, &st(1, x.clone()))]);
    put(good.clone(), codec::JSON_ENCODING).await;
    assert_eq!(next_error(&refused).await.code, ErrorCode::UnsupportedEncoding);
    assert_eq!(status(&raw, &a.session).await.counters.states, 0);

    // 2. One batch, one good entry for A and one bad entry of each kind: A
    //    is answered on the channel, every other entry is refused on its own
    //    session's key (or, unknown, on the id's), and nothing else moves.
    let mixed = batch(
        &ns,
        &[
            (&b.session, &ka, &st(1, x.clone())),               // B's state with A's key
            ("nosuch", &ka, &st(1, x.clone())),                 // no such session
            (&a.session, &ka, &st(1, x.clone())),               // good
            (&a.session, &ka, &st(1, x.clone())),               // A again, same seq
            (&b.session, &kb, &st(2, vec![1.0; 3])),            // wrong dimension
            (&b.session, &kb, &st(3, vec![f64::NAN; x.len()])), // not finite
        ],
    );
    put(mixed, codec::BINCODE_ENCODING).await;
    let s = within!(5, actions.recv_async()).unwrap();
    let bytes = s.payload().to_bytes();
    let r = BatchReader::new(&bytes).unwrap();
    let entries: Vec<_> = r.entries().collect();
    assert_eq!(entries.len(), 1, "one action: A's");
    assert_eq!(entries[0].session, a.session);
    let signer = sac_proto::auth::SessionKey::from_hex(&ka)
        .unwrap()
        .signer(&a.keys.action);
    assert!(
        signer.verify(entries[0].payload, Some(entries[0].tag)),
        "tagged as A's own action"
    );
    let act: ActionMsg = codec::decode(entries[0].payload, Format::Bincode).unwrap();
    assert_eq!(act.seq, 1);
    assert_eq!(next_error(&a_errors).await.code, ErrorCode::OutOfOrder);
    let mut b_codes = vec![];
    for _ in 0..3 {
        b_codes.push(next_error(&b_errors).await.code);
    }
    assert_eq!(
        b_codes,
        [ErrorCode::NotOwner, ErrorCode::DimensionMismatch, ErrorCode::NonFinite]
    );
    assert_eq!(next_error(&nowhere_errors).await.code, ErrorCode::UnknownSession);
    let (sa, sb) = (status(&raw, &a.session).await, status(&raw, &b.session).await);
    assert_eq!((sa.counters.states, sa.counters.actions), (1, 1));
    assert_eq!((sb.counters.states, sb.counters.actions), (0, 0));
    assert_eq!((sb.counters.not_owner, sb.counters.rejected), (1, 3));

    // 3. A tenant's channel carries only that tenant's sessions.
    let t_refused = raw.subscribe(&keys::batch_error(&ns, &d.id, "acme_g1")).await;
    put_on(
        "acme_g1",
        batch(&ns, &[(&b.session, &kb, &st(10, x.clone()))]),
        codec::BINCODE_ENCODING,
    )
    .await;
    assert_eq!(next_error(&b_errors).await.code, ErrorCode::NotOwner);
    assert_eq!(status(&raw, &b.session).await.counters.states, 0);

    // 4. The channel limit (2 here: gtest1, acme_g1): a third is refused.
    let third = raw.subscribe(&keys::batch_error(&ns, &d.id, "gtest3")).await;
    put_on(
        "gtest3",
        batch(&ns, &[(&b.session, &kb, &st(11, x.clone()))]),
        codec::BINCODE_ENCODING,
    )
    .await;
    assert_eq!(next_error(&third).await.code, ErrorCode::OverBudget);
    assert!(t_refused.try_recv().unwrap().is_none());
    assert_eq!(status(&raw, &b.session).await.counters.states, 0);

    // 5. The open channels still work: B's good state gets its action.
    put(
        batch(&ns, &[(&b.session, &kb, &st(12, x.clone()))]),
        codec::BINCODE_ENCODING,
    )
    .await;
    let s = within!(5, actions.recv_async()).unwrap();
    let bytes = s.payload().to_bytes();
    let r = BatchReader::new(&bytes).unwrap();
    assert_eq!(r.entries().map(|e| e.session).collect::<Vec<_>>(), [b.session.as_str()]);

    let report = healthy.finish_report().await;
    assert!(report.verified > 10 && report.forged == 0, "bystander: {report:?}");
    assert!(d.proc.log_text().lines().all(|l| !l.contains("panicked")));
}

/// A client subscribed to everything (every channel's actions too) freezes
/// while a gateway drives its plants flat out: the gateway's batches are
/// still answered, and a bystander on its own keys is never stalled. (States
/// and actions are droppable by design, so on a loaded machine a batch may be
/// lost now and then: a plant sends its next state, as this loop does.)
///
/// Straight to the daemon, the frozen client in Zenoh's client mode: the
/// daemon routes every sample to it until its lease runs out, then closes its
/// link. With Zenoh's 10 s `SO_LINGER` that close blocked the daemon's
/// receive thread in the kernel (the socket's buffers full), and every
/// session with it: 7 runs in 8 failed here before `.cargo/config.toml` set
/// the linger to 0.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_client_of_the_daemon_stalls_no_batch() {
    let ns = unique_ns("batch-frozen");
    let d = Daemon::start(&ns, &[]).await;
    frozen_beside_a_gateway(&d, "client").await;
}

/// The same through a router, as deployed: it fans the samples out to the
/// frozen client and re-marks everything it forwards droppable.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_subscriber_behind_a_router_stalls_no_batch() {
    let ns = unique_ns("batch-frozen-routed");
    let router = sac_e2e::Router::start(&[]);
    let d = Daemon::behind(&ns, &router.endpoint, &[]).await;
    frozen_beside_a_gateway(&d, "peer").await;
}

async fn frozen_beside_a_gateway(d: &Daemon, mode: &str) {
    const FLEET: usize = 40;
    let ns = &d.ns;
    let mut cmd = std::process::Command::new(sac_e2e::bin("sac-e2e-listen"));
    cmd.arg(&d.endpoint).arg(format!("{ns}/**")).args(["--mode", mode]);
    let frozen = sac_e2e::Proc::spawn("listen", cmd);
    let t = std::time::Instant::now();
    while !frozen.log_text().contains("listening") {
        assert!(t.elapsed() < Duration::from_secs(10), "listener never subscribed");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    frozen.signal("STOP");
    let bystander = Healthy::start(&d.endpoint, ns, &d.id, Duration::from_millis(2)).await;
    let mut cfg = ConnectConfig::endpoint(&d.endpoint);
    cfg.namespace = ns.clone();
    let client = Client::connect(cfg).await.unwrap();
    client.wait_for_server(Duration::from_secs(10)).await.unwrap();
    let mut gw = Gateway::open(&client, &d.id).await.unwrap();
    let mut plants = vec![];
    for _ in 0..FLEET {
        plants.push(gw.add(client.create(cp_request()).await.unwrap()).await.unwrap());
    }
    let xs = sac_e2e::load::states(0.01, 50);
    let mut events = vec![];
    let (mut complete, mut missed) = (0usize, 0usize);
    // Past the frozen client's lease (1 s) and the close of its link.
    let t_end = std::time::Instant::now() + Duration::from_secs(3);
    let mut k = 0u64;
    while std::time::Instant::now() < t_end && k < 5000 {
        k += 1;
        let states = sac_e2e::load::lockstep_batch(&plants, k - 1, k as f64 * 0.001, &xs, 1);
        gw.publish(&states).await.unwrap();
        // Lockstep per batch: every plant's action, or the next batch after
        // 250 ms (late answers to an earlier batch are skipped).
        let deadline = tokio::time::Instant::now() + Duration::from_millis(250);
        let mut got = 0;
        while got < FLEET {
            match tokio::time::timeout_at(deadline, gw.next_events(&mut events)).await {
                Ok(r) => r.unwrap(),
                Err(_) => break,
            }
            for ev in events.drain(..) {
                match ev {
                    GatewayEvent::Action(_, a) if a.seq == k => got += 1,
                    GatewayEvent::Action(_, a) if a.seq < k => {}
                    other => panic!("batch {k}: {other:?}"),
                }
            }
        }
        if got == FLEET {
            complete += 1;
        } else {
            missed += 1;
        }
    }
    eprintln!("{k} batches of {FLEET} beside a frozen {mode} of {ns}/**: {missed} not answered in full");
    assert!(complete > 50, "only {complete} batches answered in 3 s");
    assert!(
        missed * 100 <= k as usize,
        "{missed} of {k} batches not answered in full"
    );
    let r = bystander.finish_report().await;
    assert!(r.verified > 10 && r.forged == 0, "bystander: {r:?}");
    assert!(r.rtt(100.0) < 1000.0, "the bystander stalled {:.0} ms", r.rtt(100.0));
    frozen.signal("CONT");
    gw.close().await.unwrap();
}
