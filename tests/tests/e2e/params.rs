//! The parameters in force, over the wire: what a create returns can be sent
//! back and changes nothing, for every preset of every model; a lockstep
//! client's session never adapts t_calc, so two identical lockstep runs give
//! identical actions.

use std::process::Command;

use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, bin, unique_ns};
use sac_proto::{Clock, ControlRequest, CreateRequest, ErrorCode, ModelList, Param, Value, keys};

fn adapt_of(params: &[Param]) -> Option<&Value> {
    params.iter().find(|p| p.key == "server.adapt_t_calc").map(|p| &p.value)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_parameters_a_create_returns_round_trip_for_every_preset() {
    let ns = unique_ns("params-rt");
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let models: ModelList = raw
        .get(&keys::models(&ns), None)
        .await
        .expect("a reply")
        .expect("model list");
    let mut checked = 0;
    for m in &models.models {
        for p in &m.presets {
            let first = raw
                .create(&d.id, &m.name, Some(&p.name), vec![])
                .await
                .unwrap_or_else(|e| panic!("{}/{}: {e:?}", m.name, p.name));
            // Sent back as overrides, the parameters in force are the identity.
            let again = raw
                .create(&d.id, &m.name, Some(&p.name), first.params.clone())
                .await
                .unwrap_or_else(|e| panic!("{}/{} with its own params: {e:?}", m.name, p.name));
            assert_eq!(again.params, first.params, "{}/{}", m.name, p.name);
            assert!(adapt_of(&first.params).is_some(), "the server's options are listed");
            for s in [&first.session, &again.session] {
                raw.control(s, &ControlRequest::Close).await;
            }
            checked += 1;
        }
    }
    assert!(checked >= 10, "only {checked} presets were checked");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lockstep_session_never_adapts_and_says_so() {
    let ns = unique_ns("params-clock");
    // The daemon's default adapts t_calc (timing.adapt_t_calc = true).
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let req = |clock, overrides: Vec<Param>| CreateRequest {
        preset: Some("paper-1khz".into()),
        overrides,
        clock,
        ..CreateRequest::new("cart-pendulum-reduced")
    };
    let unsaid = raw.create_with(&d.id, &req(None, vec![])).await.unwrap();
    assert_eq!(adapt_of(&unsaid.params), Some(&Value::Bool(true)));
    let real = raw
        .create_with(&d.id, &req(Some(Clock::RealTime), vec![]))
        .await
        .unwrap();
    assert_eq!(adapt_of(&real.params), Some(&Value::Bool(true)));
    let lock = raw
        .create_with(&d.id, &req(Some(Clock::Lockstep), vec![]))
        .await
        .unwrap();
    assert_eq!(adapt_of(&lock.params), Some(&Value::Bool(false)));
    // Asking a lockstep session to adapt is a contradiction, refused by name.
    let e = raw
        .create_with(
            &d.id,
            &req(Some(Clock::Lockstep), vec![Param::new("server.adapt_t_calc", true)]),
        )
        .await
        .unwrap_err();
    assert_eq!(e.code, ErrorCode::InvalidParams);
    assert_eq!(e.field.as_deref(), Some("server.adapt_t_calc"));
    // And so is an update that tries it later.
    let up = raw
        .control(
            &lock.session,
            &ControlRequest::Update {
                overrides: vec![Param::new("server.adapt_t_calc", true)],
            },
        )
        .await
        .expect("a reply");
    assert_eq!(up.unwrap_err().code, ErrorCode::InvalidParams);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_identical_lockstep_runs_give_identical_actions() {
    let ns = unique_ns("params-det");
    // Adaptation on by default, and a latency allowance larger than cp-1khz's
    // t_calc (1 ms): a session that adapted would change its actions within
    // the first 32 steps.
    let d = Daemon::start(&ns, &[]).await;
    let run = || {
        let out = Command::new(bin("sac-plant"))
            .args(["--connect", &d.endpoint, "--namespace", &ns, "--no-files", "--json"])
            .args(["--case", "cp-1khz", "--duration", "0.5"])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value = serde_json::from_str(&text)
            .unwrap_or_else(|e| panic!("no JSON ({e}): {text}\n{}", String::from_utf8_lossy(&out.stderr)));
        v[0]["actions_digest"].as_str().unwrap().to_string()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b, "two lockstep runs of the same case differ");
    let case = sac_cases::case("cp-1khz").unwrap();
    let mut setup = case.setup();
    setup.duration = 0.5;
    let local = sac_cases::run_in_process(&setup).unwrap();
    assert_eq!(
        a,
        format!("{:016x}", local.actions_digest()),
        "and equal the in-process run"
    );
}
