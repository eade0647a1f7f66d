//! Recording, replay, plots and the live view, end to end: a `sac-plant` run
//! through a recording `sacd`, the file read back by the reader, replayed bit
//! for bit by `sac replay` and differently under a changed weight, drawn by
//! `sac plot`; a recording directory that cannot be written, reported in the
//! status while the session steps on; and the Foxglove live view (`sac view`)
//! delivering states and actions to a real WebSocket client.

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use sac_client::{Client, SessionRequest};
use sac_e2e::{Daemon, Proc, Router, bin, free_port, unique_ns, wait_until, within};
use sac_record::Recording;

fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sac-e2e-rec-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn plant(d: &Daemon, args: &[&str]) -> std::process::Output {
    Command::new(bin("sac-plant"))
        .args(["--connect", &d.endpoint, "--namespace", &d.ns, "--no-files", "--json"])
        .args(args)
        .output()
        .unwrap()
}

/// The one recording in `dir`, once its last part is finished (the session's
/// end closes it on the recorder thread).
async fn finished_recording(dir: &Path) -> (PathBuf, Recording) {
    let mcaps = || -> Vec<PathBuf> {
        std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect()
    };
    wait_until(15.0, async || {
        let [one] = &mcaps()[..] else { return None };
        let r = Recording::read_with_parts(one).ok()?;
        (r.complete && r.end().is_some()).then(|| (one.clone(), r))
    })
    .await
    .unwrap_or_else(|| panic!("no finished recording in {}: {:?}", dir.display(), mcaps()))
}

fn sac(args: &[&str]) -> std::process::Output {
    Command::new(bin("sac")).args(args).output().unwrap()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_plant_run_replays_bit_for_bit_and_a_changed_weight_differs() {
    let dir = tmp_dir("replay");
    let ns = unique_ns("record");
    let d = Daemon::start(&ns, &["--record-all", "--record-dir", dir.to_str().unwrap()]).await;
    let out = plant(&d, &["--case", "cp-1khz", "--duration", "2"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let summary: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    let steps = summary[0]["steps"].as_u64().unwrap() as usize;
    let (file, rec) = finished_recording(&dir).await;

    // Every state and action the loop exchanged is there, in order.
    assert_eq!(rec.session.model, "cart-pendulum-reduced");
    assert_eq!(rec.session.session, summary[0]["session"].as_str().unwrap());
    let states: Vec<_> = rec.states().collect();
    let actions: Vec<_> = rec.actions().collect();
    assert!(states.len() >= steps, "{} states recorded, {steps} steps", states.len());
    assert!(
        actions.len() >= steps,
        "{} actions recorded, {steps} steps",
        actions.len()
    );
    assert!(states.windows(2).all(|w| w[0].seq < w[1].seq));
    let seqs: std::collections::HashSet<u64> = states.iter().map(|s| s.seq).collect();
    assert!(
        actions.iter().all(|a| seqs.contains(&a.seq)),
        "an action without its state"
    );
    assert!(actions.iter().all(|a| a.latency_us.is_some_and(|l| l > 0.0)));
    let end = rec.end().unwrap();
    assert_eq!(end.dropped, 0);
    assert_eq!(end.counters.as_ref().unwrap().actions, actions.len() as u64);

    // The same inputs through the same step: every action identical.
    let f = file.to_str().unwrap();
    let same = sac(&["replay", f]);
    assert_eq!(same.status.code(), Some(0), "{}", text(&same));
    assert!(text(&same).contains("every action is bit-identical"), "{}", text(&same));
    let json = sac(&["replay", f, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["steps"].as_u64().unwrap() as usize, actions.len());
    assert_eq!(v["identical"], v["steps"]);

    // A changed control weight: the first step that differs, and the costs.
    let csv = dir.join("what-if.csv");
    let changed = sac(&["replay", f, "--set", "cost.r=[0.5]", "--csv", csv.to_str().unwrap()]);
    let t = text(&changed);
    assert_eq!(changed.status.code(), Some(1), "{t}");
    assert!(t.contains("the first difference is at step"), "{t}");
    assert!(
        t.contains("what-if: cost.r = [0.5]") && t.contains("mean J_pred"),
        "{t}"
    );
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        rows.lines().count(),
        actions.len() + 1,
        "a CSV row per step and a header"
    );

    // A bad parameter is an error, not a verdict.
    let bad = sac(&["replay", f, "--set", "cost.r=[0.5, x]"]);
    assert_eq!(bad.status.code(), Some(2), "{}", text(&bad));

    // And a picture of it.
    let svg = dir.join("run.svg");
    let p = sac(&["plot", f, "-o", svg.to_str().unwrap()]);
    assert_eq!(p.status.code(), Some(0), "{}", text(&p));
    let drawn = std::fs::read_to_string(&svg).unwrap();
    assert!(drawn.starts_with("<svg") && drawn.contains("J_pred") && drawn.contains("latency"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_side_recording_replays_bit_for_bit_too() {
    // `sac record` sees no create request: the parameters in force from the
    // session's status stand in for it, which only works because the flat
    // parameter view round-trips.
    // Through a router, as a deployment has one: peers do not forward other
    // peers' samples, so a tap beside the daemon would see no states.
    let dir = tmp_dir("client-side");
    let ns = unique_ns("record-client");
    let router = Router::start(&[]);
    let d = Daemon::behind(&ns, &router.endpoint, &[]).await;
    let mut rec = Command::new(bin("sac"));
    rec.args([
        "--mode",
        "client",
        "--connect",
        &router.endpoint,
        "--namespace",
        &ns,
        "record",
        "--dir",
        dir.to_str().unwrap(),
        "--for",
        "6",
    ]);
    let mut rec = Proc::spawn("sac-record", rec);
    wait_until(15.0, async || {
        rec.log_text()
            .contains("sac record: recording every session")
            .then_some(())
    })
    .await
    .unwrap_or_else(|| panic!("sac record did not start:\n{}", rec.log_text()));
    // One second of the swing-up (too short for the case's criterion: its
    // verdict is not the point here).
    let out = plant(&d, &["--case", "cp-1khz", "--duration", "1"]);
    assert!(out.status.code().is_some(), "{}", text(&out));
    let status = rec.wait_exit(20.0).expect("sac record stops after --for");
    assert!(status.success(), "{}", rec.log_text());
    let (file, r) = finished_recording(&dir).await;
    assert!(r.session.recorder.starts_with("sac record"), "{}", r.session.recorder);
    assert!(
        r.states().count() >= 1000 && r.actions().count() >= 1000,
        "{}",
        rec.log_text()
    );
    let same = sac(&["replay", file.to_str().unwrap()]);
    assert_eq!(same.status.code(), Some(0), "{}", text(&same));
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unwritable_recording_path_is_reported_and_the_session_steps_on() {
    let dir = tmp_dir("unwritable");
    // Below a regular file no directory can be made, root or not.
    std::fs::write(dir.join("file"), b"x").unwrap();
    let bad = dir.join("file").join("recordings");
    let ns = unique_ns("record-bad");
    let d = Daemon::start(&ns, &["--record-dir", bad.to_str().unwrap()]).await;
    let client = Client::connect(sac_client::ConnectConfig {
        namespace: ns.clone(),
        ..sac_client::ConnectConfig::endpoint(&d.endpoint)
    })
    .await
    .unwrap();
    let recorded = client
        .create(
            SessionRequest::new("cart-pendulum-reduced")
                .preset("paper-1khz")
                .record(true),
        )
        .await
        .unwrap();
    let plain = client
        .create(SessionRequest::new("cart-pendulum-reduced").preset("paper-1khz"))
        .await
        .unwrap();
    let x0 = [std::f64::consts::PI, 0.0];
    for seq in 1..=50u64 {
        for s in [&recorded, &plain] {
            let a = within!(10, s.step(seq, seq as f64 * 1e-3, &x0, 0, Duration::from_secs(5))).unwrap();
            assert_eq!(a.seq, seq);
        }
    }
    let st = client.session_status(recorded.id()).await.unwrap();
    let r = st.recording.expect("a recorded session reports its recording");
    let why = r.error.clone().expect("the error is in the status");
    assert!(why.contains("cannot create the recording directory"), "{why}");
    assert_eq!(st.counters.actions, 50, "the session stepped on");
    assert!(r.dropped >= 50, "{r:?}");
    let other = client.session_status(plain.id()).await.unwrap();
    assert!(other.recording.is_none(), "the other session is not recorded");
    assert_eq!(other.counters.actions, 50);
    let _ = client.close().await;
    let _ = std::fs::remove_dir_all(&dir);
}

/// Reads WebSocket messages until `f` says stop or the deadline passes.
fn ws_read(ws: &mut tungstenite::WebSocket<TcpStream>, secs: f64, mut f: impl FnMut(tungstenite::Message) -> bool) {
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < deadline {
        match ws.read() {
            Ok(m) => {
                if f(m) {
                    return;
                }
            }
            Err(tungstenite::Error::Io(e))
                if e.kind() == std::io::ErrorKind::WouldBlock || e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("websocket: {e}"),
        }
    }
    panic!("websocket: nothing more within {secs} s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_view_serves_states_and_actions_to_a_foxglove_client() {
    let ns = unique_ns("view");
    let router = Router::start(&[]);
    let d = Daemon::behind(&ns, &router.endpoint, &[]).await;
    let port = free_port();
    let mut view = Command::new(bin("sac"));
    view.args([
        "--mode",
        "client",
        "--connect",
        &router.endpoint,
        "--namespace",
        &ns,
        "view",
        "--port",
        &port.to_string(),
        "--for",
        "60",
    ]);
    let view = Proc::spawn("sac-view", view);
    let mut plant = Command::new(bin("sac-plant"));
    // On the wall clock, so it is still running when the client subscribes.
    plant
        .args([
            "--mode",
            "client",
            "--connect",
            &d.endpoint,
            "--namespace",
            &ns,
            "--no-files",
            "--case",
            "cp-1khz",
        ])
        .args(["--run", "realtime", "--duration", "30"]);
    let _plant = Proc::spawn("sac-plant", plant);

    // Connect as the Foxglove app does: its subprotocol, then subscribe to
    // the channels the server advertises.
    let stream = wait_until(15.0, async || TcpStream::connect(("127.0.0.1", port)).ok())
        .await
        .unwrap_or_else(|| panic!("sac view never listened:\n{}", view.log_text()));
    stream.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let mut req =
        tungstenite::client::IntoClientRequest::into_client_request(format!("ws://127.0.0.1:{port}")).unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::client(req, stream).expect("websocket handshake");
    let (mut state_ch, mut action_ch) = (None, None);
    ws_read(&mut ws, 20.0, |m| {
        if let tungstenite::Message::Text(t) = m {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().unwrap() {
                    let topic = c["topic"].as_str().unwrap();
                    assert_eq!(c["encoding"], "json");
                    if topic.ends_with("/state") {
                        state_ch = c["id"].as_u64();
                    } else if topic.ends_with("/action") {
                        action_ch = c["id"].as_u64();
                    }
                }
            }
        }
        state_ch.is_some() && action_ch.is_some()
    });
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": state_ch.unwrap()}, {"id": 2, "channelId": action_ch.unwrap()}]});
    ws.send(tungstenite::Message::Text(sub.to_string().into())).unwrap();
    let (mut states, mut actions) = (0, 0);
    ws_read(&mut ws, 20.0, |m| {
        if let tungstenite::Message::Binary(b) = m {
            assert_eq!(b[0], 1, "message data");
            let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
            let v: serde_json::Value = serde_json::from_slice(&b[13..]).unwrap();
            match sub {
                1 => {
                    assert_eq!(v["x"].as_array().unwrap().len(), 2, "{v}"); // the reduced cart-pendulum
                    states += 1;
                }
                2 => {
                    assert!(
                        v["status"].is_string() && v["j_init"].is_number() || v["j_init"].is_string(),
                        "{v}"
                    );
                    actions += 1;
                }
                other => panic!("subscription {other}"),
            }
        }
        states >= 50 && actions >= 50
    });
    let _ = ws.close(None);
    drop(view);
}
