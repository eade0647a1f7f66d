//! Status for operators: a plain Zenoh `get` (what any Zenoh CLI sends) on the
//! documented keys returns JSON, and the `sac` CLI reads the same.

use std::process::Command;

use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, bin, unique_ns, wait_until};
use sac_proto::{SessionStatus, StateMsg, keys};
use serde_json::Value;

/// Every reply to a get on `selector`, as (key, JSON).
async fn plain_get(z: &zenoh::Session, selector: &str) -> Vec<(String, Value)> {
    let replies = z
        .get(selector)
        .timeout(std::time::Duration::from_secs(3))
        .await
        .unwrap();
    let mut out = vec![];
    while let Ok(r) = replies.recv_async().await {
        let s = r.result().expect("no error replies to a plain get");
        assert_eq!(s.encoding().to_string(), "application/json", "{}", s.key_expr());
        let v: Value = serde_json::from_slice(&s.payload().to_bytes()).expect("JSON");
        out.push((s.key_expr().to_string(), v));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plain_get_reads_every_status_as_json() {
    let ns = unique_ns("status");
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let a = raw
        .create(&d.id, "cart-pendulum-reduced", Some("paper-1khz"), vec![])
        .await
        .unwrap();
    let b = raw.create(&d.id, "pendubot", None, vec![]).await.unwrap();
    let actions = raw.subscribe(&a.keys.action).await;
    for k in 0..5u64 {
        raw.put_state(
            &a.session,
            &StateMsg {
                seq: k + 1,
                t: k as f64 * 1e-3,
                x: vec![3.0, 0.0],
                q: 0,
            },
        )
        .await;
        actions.recv_async().await.unwrap();
    }

    // What an operator types: `get <ns>/**`.
    let all = plain_get(&raw.z, &format!("{ns}/**")).await;
    let keys_seen: Vec<&str> = all.iter().map(|(k, _)| k.as_str()).collect();
    for k in [
        keys::models(&ns),
        keys::sessions(&ns, &d.id),
        keys::server_status(&ns, &d.id),
        keys::session_status(&ns, &a.session),
        keys::session_status(&ns, &b.session),
    ] {
        assert!(keys_seen.contains(&k.as_str()), "no reply on {k}; got {keys_seen:?}");
    }
    // The control queryable stays silent for payload-less gets.
    assert!(!keys_seen.iter().any(|k| k.ends_with("/control")));

    let by_key = |k: String| all.iter().find(|(key, _)| *key == k).map(|(_, v)| v.clone()).unwrap();
    let models = by_key(keys::models(&ns));
    assert!(
        models["models"]
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m["name"] == "acrobot")
    );
    let server = by_key(keys::server_status(&ns, &d.id));
    assert_eq!(server["sessions"], 2);
    assert_eq!(server["server"], d.id.as_str());
    assert!(server["uptime_s"].as_f64().unwrap() > 0.0);
    let st = by_key(keys::session_status(&ns, &a.session));
    assert_eq!(st["model"], "cart-pendulum-reduced");
    assert_eq!(st["counters"]["states"], 5);
    assert_eq!(st["counters"]["actions"], 5);
    assert_eq!(st["compute_us"]["count"], 5);
    assert!(st["last"]["seq"] == 5);
    assert!(
        st["params"]
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["key"] == "sac.horizon")
    );
    let list = by_key(keys::sessions(&ns, &d.id));
    assert_eq!(list["sessions"].as_array().unwrap().len(), 2);

    // Narrower selectors work too: all servers' status, one session's status.
    assert_eq!(plain_get(&raw.z, &keys::all_server_status(&ns)).await.len(), 1);
    assert_eq!(plain_get(&raw.z, &keys::all_session_status(&ns)).await.len(), 2);
    assert_eq!(plain_get(&raw.z, &keys::session_status(&ns, &b.session)).await.len(), 1);
}

fn sac(d: &Daemon, args: &[&str]) -> (i32, String) {
    let out = Command::new(bin("sac"))
        .args(["--connect", &d.endpoint, "--namespace", &d.ns])
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sac_cli_lists_models_sessions_status_and_watch() {
    let ns = unique_ns("cli");
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let a = raw.create(&d.id, "acrobot", None, vec![]).await.unwrap();
    raw.put_state(
        &a.session,
        &StateMsg {
            seq: 1,
            t: 0.0,
            x: vec![3.0, 0.0, 3.0, 0.0],
            q: 0,
        },
    )
    .await;
    // The CLI must see the state counted: wait until the server has.
    let status_key = keys::session_status(&ns, &a.session);
    wait_until(10.0, async || {
        let st: SessionStatus = raw.get(&status_key, None).await?.ok()?;
        (st.counters.states == 1).then_some(())
    })
    .await
    .expect("the server counts the state within 10 s");

    let (code, out) = sac(&d, &["models"]);
    assert_eq!(code, 0);
    for m in ["cart-pendulum", "pendubot", "acrobot", "diff-drive"] {
        assert!(out.contains(m), "models table lacks {m}:\n{out}");
    }
    let (code, out) = sac(&d, &["sessions"]);
    assert_eq!(code, 0);
    assert!(out.contains(&a.session), "{out}");
    let (code, out) = sac(&d, &["status", &a.session, "--json"]);
    assert_eq!(code, 0);
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["session"], a.session.as_str());
    assert_eq!(v["counters"]["states"], 1);
    let (code, out) = sac(&d, &["watch", "--once"]);
    assert_eq!(code, 0);
    assert!(out.contains(&a.session[..8]), "{out}");
    let (code, out) = sac(&d, &["servers"]);
    assert_eq!(code, 0);
    assert!(out.contains(&d.id), "{out}");
    let (code, _) = sac(&d, &["status", "00000000000000000000000000000000"]);
    assert_ne!(code, 0, "an unknown session is an error");
}
