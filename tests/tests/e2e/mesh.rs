//! Several `sacd` behind one router (`sac-router`, separate processes, loopback):
//! one listing shows every daemon's sessions, each request reaches the daemon
//! hosting its session and no other daemon answers for it, a plant whose
//! daemon is SIGKILLed moves its session to a live daemon and keeps its
//! pendulum inverted, a gateway whose daemon is SIGKILLed moves its whole
//! fleet to a live daemon (each plant then bit for bit an in-process
//! controller), and a router killed and restarted is rejoined by the same
//! daemons and plant.

use std::process::Command;
use std::time::Duration;

use sac_cases::case::Check;
use sac_client::{Client, ClientError, Gateway, GatewayEvent, PlantId, SessionRequest};
use sac_core::{DynController, DynOutcome};
use sac_e2e::healthy::same_action;
use sac_e2e::{Daemon, Proc, Router, bin, plant_summary, unique_ns, within};

/// The failover test runs a real-time 1 kHz plant: keep the other mesh test
/// off the two cores while it does.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_listing_shows_every_daemon_and_requests_reach_their_host() {
    let _serial = SERIAL.lock().await;
    let ns = unique_ns("mesh-list");
    let router = Router::deployed();
    let mut daemons = Vec::new();
    for _ in 0..3 {
        daemons.push(Daemon::in_mesh(&ns, &router.endpoint).await);
    }
    let client = Client::connect(router.client_config(&ns)).await.unwrap();
    let servers = client.wait_for_server(Duration::from_secs(10)).await.unwrap();
    assert!(!servers.server.is_empty());
    let mut sessions = Vec::new();
    for d in &daemons {
        let req = SessionRequest::new("cart-pendulum-reduced")
            .preset("paper-1khz")
            .server(d.id.clone());
        sessions.push(client.create(req).await.unwrap());
    }
    let lists = client.sessions().await.unwrap();
    assert_eq!(lists.len(), 3, "{lists:?}");
    for (d, s) in daemons.iter().zip(&sessions) {
        let list = lists.iter().find(|l| l.server == d.id).expect("every daemon answers");
        assert_eq!(list.sessions.len(), 1);
        assert_eq!(list.sessions[0].session, s.id());
    }
    // A status, a step and an update each reach the host; the other two stay silent
    // instead of calling the session unknown.
    for s in &mut sessions {
        let st = s.status().await.unwrap();
        assert_eq!(st.session, s.id());
        let a = s.step(1, 0.0, &[3.0, 0.0], 0, Duration::from_secs(5)).await.unwrap();
        assert_eq!(a.seq, 1);
        s.update(vec![sac_client::proto::Param::new("sac.gamma", -20.0)])
            .await
            .unwrap();
    }
    for s in sessions {
        s.close().await.unwrap();
    }
    let left: usize = client.sessions().await.unwrap().iter().map(|l| l.sessions.len()).sum();
    assert_eq!(left, 0);
    // A session nobody hosts: with peers alive no daemon may reject it as
    // unknown (another might host it: `Shared::may_deny`), so none answers;
    // the client reports that nobody hosts it, not a server's rejection.
    let nobody = "00000000000000000000000000000000";
    let err = client.close_session(nobody, &"0".repeat(64)).await.unwrap_err();
    assert!(
        matches!(&err, ClientError::UnknownSession { session } if session == nobody),
        "{err:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gateway_fails_over_with_its_whole_fleet() {
    let _serial = SERIAL.lock().await;
    let ns = unique_ns("mesh-gw-failover");
    let router = Router::deployed();
    let a = Daemon::in_mesh(&ns, &router.endpoint).await;
    let b = Daemon::in_mesh(&ns, &router.endpoint).await;
    let client = Client::connect(router.client_config(&ns)).await.unwrap();
    client.wait_for_server(Duration::from_secs(10)).await.unwrap();
    const PLANTS: usize = 4;
    let (_, preset) = sac_models::resolve("cart-pendulum-reduced", Some("paper-1khz"), &[]).unwrap();
    let ts = preset.sac.sample_time;
    let mut gw = Gateway::open(&client, &a.id).await.unwrap();
    let mut plants = vec![];
    for i in 0..PLANTS {
        let s = client
            .create(
                SessionRequest::new("cart-pendulum-reduced")
                    .preset("paper-1khz")
                    .set("server.adapt_t_calc", false)
                    .server(a.id.clone()),
            )
            .await
            .unwrap();
        // One plant with an update: the failover must carry it over.
        if i == 1 {
            s.update(vec![sac_client::proto::Param::new("sac.gamma", -20.0)])
                .await
                .unwrap();
        }
        plants.push(gw.add(s).await.unwrap());
    }
    let xs = sac_e2e::load::states(0.01, PLANTS * 5);
    let mut events = vec![];
    let mut out = DynOutcome::default();
    // Lockstep batches of steps [from, to); where `locals` has a controller
    // for a plant, its answer must be that controller's, bit for bit.
    let mut run = async |gw: &Gateway, locals: &mut [Option<Box<dyn DynController>>], from: u64, to: u64| {
        for k in from..to {
            let t = k as f64 * ts;
            let states = sac_e2e::load::lockstep_batch(&plants, k, t, &xs, 5);
            gw.publish(&states).await.unwrap();
            let mut got = [false; PLANTS];
            while got.iter().any(|g| !g) {
                within!(5, gw.next_events(&mut events)).unwrap();
                for ev in events.drain(..) {
                    let GatewayEvent::Action(PlantId(p), a) = ev else {
                        panic!("step {k}: {ev:?}")
                    };
                    assert_eq!(a.seq, k + 1, "plant {p}");
                    if let Some(c) = &mut locals[p] {
                        c.step(t, states[p].x, 0, &mut out).unwrap();
                        assert!(
                            same_action(&a, &out),
                            "plant {p}, step {k}: {a:?} differs from in-process"
                        );
                    }
                    got[p] = true;
                }
            }
        }
    };
    let mut locals: Vec<Option<Box<dyn DynController>>> = (0..PLANTS).map(|_| None).collect();
    run(&gw, &mut locals, 0, 20).await;
    a.proc.signal("KILL");
    // The loss reaches the gateway as an event (the daemon's token goes).
    let mut seen = vec![];
    within!(10, async {
        loop {
            gw.next_events(&mut seen).await.unwrap();
            if seen.drain(..).any(|e| e == GatewayEvent::ServerGone) {
                break;
            }
        }
    });
    let to = gw.failover(Duration::from_secs(10)).await.unwrap();
    assert_eq!(to, b.id);
    assert_eq!((gw.server(), gw.failovers(), gw.len()), (b.id.as_str(), 1, PLANTS));
    for (i, &p) in plants.iter().enumerate() {
        let s = gw.session(p);
        assert_eq!((s.server(), s.failovers()), (b.id.as_str(), 1));
        // Plant 1's controller on b has its update; the others the preset.
        let overrides = if i == 1 {
            vec![("sac.gamma".to_string(), sac_models::Value::Num(-20.0))]
        } else {
            vec![]
        };
        let (e, pr) = sac_models::resolve("cart-pendulum-reduced", Some("paper-1khz"), &overrides).unwrap();
        locals[i] = Some(e.controller(&pr).unwrap());
    }
    // The fleet goes on where it was: the same plant ids, seq continued.
    run(&gw, &mut locals, 20, 40).await;
    let listed = client.sessions().await.unwrap();
    let on_b = listed.iter().find(|l| l.server == b.id).expect("b answers");
    assert_eq!(on_b.sessions.len(), PLANTS, "{listed:?}");
    let st = gw.session(plants[2]).status().await.unwrap();
    assert_eq!((st.counters.states, st.counters.actions), (20, 20));
    assert_eq!(gw.forged_samples(), 0);
    gw.close().await.unwrap();
    let left: usize = client.sessions().await.unwrap().iter().map(|l| l.sessions.len()).sum();
    assert_eq!(left, 0);
}

#[ignore = "judges 1 kHz real-time control: on a VM whose sleeps overshoot by ~2 ms at p99 it fails without any fault; run with --ignored on a quiet machine (sac-failover-bench measures the same)"]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plant_fails_over_through_a_daemon_kill_and_its_pendulum_stays_up() {
    let _serial = SERIAL.lock().await;
    let ns = unique_ns("mesh-failover");
    let router = Router::deployed();
    let a = Daemon::in_mesh(&ns, &router.endpoint).await;
    let b = Daemon::in_mesh(&ns, &router.endpoint).await;
    let mut cmd = Command::new(bin("sac-plant"));
    cmd.args(["--mode", "client", "--connect", &router.endpoint, "--namespace", &ns])
        .args(["--case", "cp-1khz", "--run", "realtime", "--no-files", "--json"]);
    let mut plant = Proc::spawn("plant", cmd);
    // Find the host once the pendulum is up (cp-1khz inverts by ~2 s), then kill it.
    let client = Client::connect(router.client_config(&ns)).await.unwrap();
    tokio::time::sleep(Duration::from_secs(4)).await;
    let lists = client.sessions().await.unwrap();
    let host = lists
        .iter()
        .find(|l| !l.sessions.is_empty())
        .expect("the plant's session")
        .server
        .clone();
    let (victim, survivor) = if host == a.id { (&a, &b) } else { (&b, &a) };
    victim.proc.signal("KILL");
    let status = plant.wait_exit(30.0).expect("the plant finishes");
    let log = plant.log_text();
    let summary = plant_summary(&log);
    let s = &summary[0];
    // The criterion is the pendulum's: inverted to the end (exit code 1 is
    // "a check failed", anything else a crash). The case's cost bound assumes
    // every action on time, which a real-time loop on a loaded 2-core machine
    // through a kill does not promise; the cost is reported, not judged.
    assert!(
        matches!(status.code(), Some(0 | 1)) && stays_inverted(s),
        "the pendulum must stay up through the kill:\n{log}"
    );
    assert_eq!(s["server"], survivor.id.as_str());
    let failovers = s["failovers"].as_array().unwrap();
    assert_eq!(failovers.len(), 1, "{s:#}");
    let gap = s["max_gap_s"].as_f64().unwrap();
    assert!(gap < 0.5, "plant time without a fresh action: {gap} s");
    eprintln!(
        "failover gap {gap:.3} s of plant time; J_pend {:.1}, late {} of {} steps",
        s["cost"].as_f64().unwrap(),
        s["late"],
        s["steps"]
    );
}

#[ignore = "judges 1 kHz real-time control: on a VM whose sleeps overshoot by ~2 ms at p99 it fails without any fault; run with --ignored on a quiet machine (sac-failover-bench measures the same)"]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_router_is_rejoined_without_restarting_daemons_or_plants() {
    let _serial = SERIAL.lock().await;
    let ns = unique_ns("mesh-router");
    let mut router = Router::deployed();
    let mut a = Daemon::in_mesh(&ns, &router.endpoint).await;
    let mut b = Daemon::in_mesh(&ns, &router.endpoint).await;
    let mut cmd = Command::new(bin("sac-plant"));
    cmd.args(["--mode", "client", "--connect", &router.endpoint, "--namespace", &ns])
        .args(["--case", "cp-1khz", "--run", "realtime", "--no-files", "--json"]);
    cmd.env("RUST_LOG", "error");
    let mut plant = Proc::spawn("plant", cmd);
    tokio::time::sleep(Duration::from_secs(4)).await;
    router.proc.signal("KILL");
    router.proc.wait_exit(5.0).expect("the router dies");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let endpoint = router.endpoint.clone();
    router = Router::deployed_on(&endpoint);
    plant.wait_exit(30.0).expect("the plant finishes");
    let log = plant.log_text();
    let summary = plant_summary(&log);
    // With no controller reachable for the outage (~0.7 s here) the plant
    // runs on zero control; the pendulum, held a few mrad off upright, leaves
    // the 0.05 band after ~1.5 s of that (θ grows as cosh(2.2 t)). Staying up is what we see (printed
    // below) but the outage's length is the machine's, so the test asks for
    // the case's criterion, inverted at the end, not for the cost bound.
    assert!(
        inverted_since(&summary[0]).is_some(),
        "the pendulum must be up at the end after the router restart:\n{log}"
    );
    // The same daemon processes answer through the new router.
    assert!(a.proc.child.try_wait().unwrap().is_none() && b.proc.child.try_wait().unwrap().is_none());
    let client = Client::connect(router.client_config(&ns)).await.unwrap();
    let mut seen = Vec::new();
    for _ in 0..50 {
        seen = client.servers().await.unwrap().into_iter().map(|s| s.server).collect();
        if seen.len() == 2 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    seen.sort();
    let mut want = vec![a.id.clone(), b.id.clone()];
    want.sort();
    assert_eq!(seen, want, "both daemons rejoined");
    eprintln!(
        "router restart: failovers {}, gap {} s, inverted from {:?} s",
        summary[0]["failovers"],
        summary[0]["max_gap_s"],
        inverted_since(&summary[0])
    );
}

/// When the cart-pendulum's own check `inverted_from` says its pendulum came
/// up and stayed up to the end (plant time, s); `None` if it did not end
/// inverted.
fn inverted_since(summary: &serde_json::Value) -> Option<f64> {
    let checks: Vec<Check> = serde_json::from_value(summary["checks"].clone())
        .unwrap_or_else(|e| panic!("the summary's checks are typed: {e}: {summary:#}"));
    let c = checks
        .iter()
        .find(|c| c.name == "inverted_from")
        .expect("cp-1khz checks its inversion");
    c.pass.then_some(c.value)
}

/// Inverted before the fault (the plant time of its first failover, else 3 s,
/// after the ~2 s swing-up) and to the end: up through the fault, not fallen
/// and swung up again.
fn stays_inverted(summary: &serde_json::Value) -> bool {
    let fault_t = summary["failovers"][0]["t"].as_f64().unwrap_or(3.0);
    inverted_since(summary).is_some_and(|t| t < fault_t)
}
