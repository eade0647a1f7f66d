//! Model files over the network, against the real `sacd`: loaded at start,
//! registered and removed on a running daemon, sent inline with a create;
//! every kind of bad model refused with `bad_model` and its kind while a
//! bystander session keeps its bit-for-bit actions; a model that is NaN at
//! some state errs that step only; `sac-plant --model-file` swings a cart-pole
//! up through a daemon that never heard of it; the re-expressed paper cases
//! pass over the network with the in-process file model's actions; and the
//! Python client of `examples/python` registers and drives a model.

use std::process::Command;
use std::time::Duration;

use sac_e2e::healthy::Healthy;
use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, bin, unique_ns, within, workspace};
use sac_proto::codec::{self, Format};
use sac_proto::{
    CreateRequest, ErrorCode, ErrorReply, ModelInfo, ModelList, ModelRequest, SessionInfo, StateMsg, keys,
};

fn example(name: &str) -> String {
    let p = workspace().join("examples/models").join(format!("{name}.json5"));
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

async fn models(raw: &Raw, ns: &str) -> Vec<ModelInfo> {
    let list: ModelList = raw
        .get(&keys::models(ns), None)
        .await
        .expect("a models reply")
        .expect("models");
    list.models
}

async fn model_request(raw: &Raw, d: &Daemon, req: &ModelRequest) -> Result<ModelInfo, ErrorReply> {
    raw.get(&keys::model_admin(&d.ns, &d.id), Some(codec::encode(req, Format::Json)))
        .await
        .expect("a reply to the model request")
}

fn register(text: &str) -> ModelRequest {
    ModelRequest::Register {
        version: sac_proto::PROTOCOL_VERSION,
        text: text.to_string(),
    }
}

fn inline(name: &str, text: &str) -> CreateRequest {
    let mut r = CreateRequest::new(name);
    r.model_text = Some(text.to_string());
    r
}

/// Functions that double at each level: 2^30 leaves if inlined naively.
fn deep_functions() -> String {
    let mut f = vec![r#"f0: { args: ["x"], expr: "x + 1" }"#.to_string()];
    for i in 1..=30 {
        f.push(format!(
            r#"f{i}: {{ args: ["x"], expr: "f{}(x) * f{}(x + 1)" }}"#,
            i - 1,
            i - 1
        ));
    }
    f.push(r#"big: { args: ["x"], expr: "f30(x)" }"#.into());
    f.join(", ")
}

fn bad_kind(e: &ErrorReply) -> &str {
    assert_eq!(e.code, ErrorCode::BadModel, "{e}");
    e.message.split(']').next().unwrap_or("").trim_start_matches('[')
}

/// A state gets an action (not an error) from session `info`.
async fn one_action(raw: &Raw, info: &SessionInfo, x: Vec<f64>, seq: u64, q: u16) -> bool {
    let sub = raw.subscribe(&info.keys.action).await;
    raw.put_state(&info.session, &StateMsg { seq, t: 0.0, x, q }).await;
    tokio::time::timeout(Duration::from_secs(5), sub.recv_async())
        .await
        .is_ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn files_at_start_registration_and_inline_models_beside_a_healthy_session() {
    let ns = unique_ns("model-files");
    let pendulum = workspace().join("examples/models/pendulum.json5");
    let d = Daemon::start(&ns, &["--model", pendulum.to_str().unwrap()]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    let healthy = Healthy::start(&d.endpoint, &ns, &d.id, Duration::from_millis(2)).await;

    // Loaded at start: listed with its origin, and a session runs on it.
    let list = models(&raw, &ns).await;
    let p = list
        .iter()
        .find(|m| m.name == "pendulum")
        .expect("the file's model is listed");
    assert_eq!(p.origin, "file");
    assert!(list.iter().any(|m| m.name == "slip" && m.origin == "built-in"));
    let info = raw.create(&d.id, "pendulum", Some("swing-up"), vec![]).await.unwrap();
    assert_eq!(info.state_names, ["theta", "omega"]);
    assert!(
        one_action(&raw, &info, vec![3.0, 0.0], 1, 0).await,
        "no action on the file model"
    );

    // Registered on the running daemon: listed, usable, a collision refused.
    let cart = example("cart-pole");
    let reg = model_request(&raw, &d, &register(&cart)).await.expect("registered");
    assert_eq!((reg.name.as_str(), reg.origin.as_str()), ("cart-pole", "registered"));
    assert!(
        models(&raw, &ns)
            .await
            .iter()
            .any(|m| m.name == "cart-pole" && m.origin == "registered")
    );
    let e = model_request(&raw, &d, &register(&cart)).await.unwrap_err();
    assert_eq!(e.code, ErrorCode::ModelExists, "{e}");
    let e = model_request(&raw, &d, &register(&cart.replace("\"cart-pole\"", "\"pendulum\"")))
        .await
        .unwrap_err();
    assert_eq!(e.code, ErrorCode::ModelExists, "a file model's name is taken too: {e}");
    let running = raw.create(&d.id, "cart-pole", None, vec![]).await.unwrap();
    assert!(one_action(&raw, &running, vec![0.0, 0.0, 3.0, 0.0], 1, 0).await);

    // Removed: gone from the list, new sessions refused, the running one keeps it.
    let remove = |name: &str| ModelRequest::Remove {
        version: sac_proto::PROTOCOL_VERSION,
        name: name.to_string(),
    };
    model_request(&raw, &d, &remove("cart-pole")).await.expect("removed");
    assert!(!models(&raw, &ns).await.iter().any(|m| m.name == "cart-pole"));
    let e = raw.create(&d.id, "cart-pole", None, vec![]).await.unwrap_err();
    assert_eq!(e.code, ErrorCode::UnknownModel, "{e}");
    assert!(
        one_action(&raw, &running, vec![0.0, 0.0, 3.0, 0.0], 2, 0).await,
        "the running session lost its model"
    );
    for name in ["slip", "pendulum"] {
        let e = model_request(&raw, &d, &remove(name)).await.unwrap_err();
        assert_eq!(e.code, ErrorCode::InvalidParams, "{name}: {e}");
    }

    // Inline: private to the session, never listed; the name must agree.
    let quad = example("planar-quadrotor");
    let info = raw
        .create_with(&d.id, &inline("planar-quadrotor", &quad))
        .await
        .unwrap();
    assert_eq!(info.nu, 2);
    assert!(one_action(&raw, &info, vec![0.0; 6], 1, 0).await);
    assert!(!models(&raw, &ns).await.iter().any(|m| m.name == "planar-quadrotor"));
    let e = raw.create_with(&d.id, &inline("drone", &quad)).await.unwrap_err();
    assert_eq!(e.code, ErrorCode::InvalidParams, "{e}");

    // Every kind of bad model, registered and inline: bad_model with its kind.
    let good = example("pendulum").replace("\"pendulum\"", "\"p2\"");
    let cases: Vec<(&str, String)> = vec![
        ("syntax", good.replacen("{", "{{", 1)),
        (
            "syntax",
            good.replace("(m * g * l * sin(theta)", "(m * g * * l * sin(theta)"),
        ),
        ("unknown_symbol", good.replace("sin(theta)", "sin(thetaa)")),
        ("count", good.replace("f: [\n      \"omega\",", "f: [")),
        (
            "duplicate",
            good.replace(
                "{ name: \"omega\", unit: \"rad/s\" }",
                "{ name: \"theta\", unit: \"rad/s\" }",
            ),
        ),
        (
            "cycle",
            good.replace("inertia: \"m * l^2\"", "inertia: \"m * l^2 * loop\", loop: \"inertia\""),
        ),
        (
            "not_affine",
            good.replace("- b * omega + tau)", "- b * omega + tau * tau)"),
        ),
        (
            "too_large",
            good.replace(
                "defs: {",
                &format!(
                    "functions: {{ {} }},\n  defs: {{ huge: \"big(theta)\",",
                    deep_functions()
                ),
            ),
        ),
        ("invalid", good.replace("min: -2.0, max: 2.0", "min: 0.5, max: 2.0")),
        ("preset", good.replace("x0: [3.141592653589793, 0],", "x0: [1, 2, 3],")),
    ];
    for (kind, text) in &cases {
        let e = model_request(&raw, &d, &register(text)).await.unwrap_err();
        assert_eq!(bad_kind(&e), *kind, "register: {e}");
        let e = raw.create_with(&d.id, &inline("p2", text)).await.unwrap_err();
        assert_eq!(bad_kind(&e), *kind, "inline: {e}");
    }
    // A text over the request size limit is refused before it is read.
    let e = model_request(&raw, &d, &register(&format!("{good}//{}", "x".repeat(70_000))))
        .await
        .unwrap_err();
    assert_eq!(e.code, ErrorCode::PayloadTooLarge, "{e}");
    let e = raw
        .create_with(&d.id, &inline("p2", &good.replace("sin(theta)", "sin(thetaa)")))
        .await
        .unwrap_err();
    assert!(e.message.contains("did you mean \"theta\""), "{e}");
    assert!(
        !models(&raw, &ns).await.iter().any(|m| m.name == "p2"),
        "a refused model was listed"
    );

    // NaN at some state: that step errs, the next good state steps.
    let nan = good.replace("(m * g * l * sin(theta)", "(m * g * l * sin(theta) + 1 / (theta - 2)");
    let info = raw.create_with(&d.id, &inline("p2", &nan)).await.unwrap();
    let errors = raw.subscribe(&info.keys.error).await;
    raw.put_state(
        &info.session,
        &StateMsg {
            seq: 1,
            t: 0.0,
            x: vec![2.0, 0.0],
            q: 0,
        },
    )
    .await;
    let err = within!(5, errors.recv_async()).unwrap();
    let err: ErrorReply = codec::decode(&err.payload().to_bytes(), Format::Json).unwrap();
    assert_eq!(err.code, ErrorCode::Internal, "{err}");
    assert!(err.message.contains("diverged"), "{err}");
    assert!(
        one_action(&raw, &info, vec![3.0, 0.0], 2, 0).await,
        "the session is poisoned"
    );

    // Let the bystander run on a while: it must have been stepping all along.
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let report = within!(10, healthy.finish_report());
    assert!(report.verified >= 50, "the bystander verified only {}", report.verified);
    assert!(
        report.rtt(99.0) < 250.0,
        "the bystander's p99 round trip {} ms",
        report.rtt(99.0)
    );
    eprintln!(
        "bystander: {} actions verified, round trip p50 {:.2} ms p99 {:.2} ms",
        report.verified,
        report.rtt(50.0),
        report.rtt(99.0)
    );
    let st: Option<Result<sac_proto::ServerStatus, ErrorReply>> =
        raw.get(&keys::server_status(&d.ns, &d.id), None).await;
    assert!(st.unwrap().is_ok(), "the daemon still answers");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_model_file_at_start_stops_sacd_with_its_error() {
    let dir = std::env::temp_dir().join(unique_ns("bad-model-dir"));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.json5");
    std::fs::write(&bad, example("pendulum").replace("sin(theta)", "sin(thetaa)")).unwrap();
    let out = Command::new(bin("sacd"))
        .args([
            "--namespace",
            &unique_ns("bad-model"),
            "--listen",
            "tcp/127.0.0.1:0",
            "--model",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.json5") && err.contains("thetaa") && err.contains("line"),
        "{err}"
    );
}

fn plant(d: &Daemon, args: &[&str]) -> std::process::Output {
    Command::new(bin("sac-plant"))
        .args(["--connect", &d.endpoint, "--namespace", &d.ns, "--no-files", "--json"])
        .args(args)
        .output()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sac_plant_swings_up_a_model_file_through_a_daemon_that_never_heard_of_it() {
    let ns = unique_ns("plant-file");
    let d = Daemon::start(&ns, &[]).await;
    let file = workspace().join("examples/models/cart-pole.json5");
    let out = plant(
        &d,
        &[
            "--model-file",
            file.to_str().unwrap(),
            "--duration",
            "8",
            "--goal-tolerance",
            "0.1",
        ],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(summary[0]["success"], true, "{summary:#}");
    // A plant with other physical parameters than the controller's model.
    let out = plant(
        &d,
        &[
            "--model-file",
            file.to_str().unwrap(),
            "--duration",
            "8",
            "--plant-set",
            "params.m_p=0.11",
        ],
    );
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_paper_cases_run_over_the_network_from_their_model_files() {
    let ns = unique_ns("cases-files");
    let d = Daemon::start(&ns, &[]).await;
    for id in ["cp-1khz", "pendubot", "ball-up", "slip"] {
        let case = sac_cases::case(id).unwrap();
        let file = workspace().join("models/files").join(format!("{}.json5", case.model));
        let out = plant(&d, &["--case", id, "--model-file", file.to_str().unwrap()]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{id}: {text}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
        // In process with the same file model: the same actions, bit for bit.
        let entry = sac_modelfile::load(&std::fs::read_to_string(&file).unwrap(), sac_models::Origin::Inline).unwrap();
        let mut local = case.clone();
        local.model_file = Some(std::sync::Arc::new(entry));
        let trace = sac_cases::run_in_process(&local.setup()).unwrap();
        assert_eq!(
            summary[0]["actions_digest"].as_str().unwrap(),
            format!("{:016x}", trace.actions_digest()),
            "{id}: the network changed the file model's actions"
        );
        assert_eq!(summary[0]["success"], true, "{id}");
    }
}

/// A Python environment with zenoh-python, made once under target/ (pip from PyPI).
fn python() -> std::path::PathBuf {
    let venv = workspace().join("target/py-zenoh");
    let py = venv.join("bin/python");
    let ok = |p: &std::path::Path| {
        Command::new(p)
            .args(["-c", "import zenoh"])
            .status()
            .is_ok_and(|s| s.success())
    };
    if !ok(&py) {
        let st = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .status()
            .expect("python3 runs");
        assert!(st.success(), "python3 -m venv failed");
        let st = Command::new(venv.join("bin/pip"))
            .args(["install", "--quiet", "eclipse-zenoh==1.10.*"])
            .status()
            .expect("pip runs");
        assert!(st.success(), "pip install eclipse-zenoh failed");
    }
    assert!(ok(&py), "zenoh-python does not import");
    py
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_python_client_registers_the_cart_pole_and_swings_it_up() {
    let py = python();
    let ns = unique_ns("python");
    let d = Daemon::start(&ns, &[]).await;
    let script = workspace().join("examples/python/register_and_drive.py");
    let out = tokio::task::spawn_blocking(move || {
        Command::new(py)
            .arg(script)
            .args(["--connect", &d.endpoint, "--namespace", &ns, "--seconds", "6"])
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("registered cart-pole origin registered"), "{text}");
}

fn sac(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin("sac")).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sac_model_commands_check_show_register_and_remove() {
    // Offline: no daemon anywhere.
    let file = workspace().join("examples/models/cart-pole.json5");
    let (code, out, err) = sac(&["model", "check", file.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    for want in [
        "cart-pole (4 states, 1 controls)",
        "structural nonzeros",
        "agree",
        "one SAC step",
        "compile",
    ] {
        assert!(out.contains(want), "{want:?} missing from:\n{out}");
    }
    let bad = std::env::temp_dir().join(format!("{}.json5", unique_ns("bad-check")));
    std::fs::write(&bad, example("pendulum").replace("sin(theta)", "sin(thetaa)")).unwrap();
    let (code, _, err) = sac(&["model", "check", bad.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(
        err.contains("thetaa") && err.contains("line") && err.contains("did you mean"),
        "{err}"
    );
    let (code, out, err) = sac(&["model", "show", "slip"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("location 0 \"stance\"") && out.contains("guard"), "{out}");
    let (code, _, err) = sac(&["model", "show", "no-such-model"]);
    assert_eq!(code, 1);
    assert!(err.contains("cart-pendulum"), "the error lists the built-ins: {err}");

    // Against a daemon: register, list with its origin, remove.
    let ns = unique_ns("sac-model-cli");
    let d = Daemon::start(&ns, &[]).await;
    let at = ["--connect", d.endpoint.as_str(), "--namespace", ns.as_str()];
    let run = |extra: &[&str]| {
        let mut a: Vec<&str> = at.to_vec();
        a.extend_from_slice(extra);
        sac(&a)
    };
    let (code, out, err) = run(&["model", "register", file.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("cart-pole") && out.contains("registered"), "{out}");
    let (_, out, _) = run(&["models"]);
    assert!(
        out.contains("ORIGIN") && out.contains("registered") && out.contains("built-in"),
        "{out}"
    );
    let (code, out, err) = run(&["model", "remove", "cart-pole"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("removed cart-pole"), "{out}");
    let (code, _, err) = run(&["model", "remove", "slip"]);
    assert_eq!(code, 1);
    assert!(err.contains("only models registered"), "{err}");
}
