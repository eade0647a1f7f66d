//! The recorder against a real file system: what it writes reads back, parts
//! rotate, caps stop it with a reason, and write errors never reach the caller.

use std::path::{Path, PathBuf};
use std::time::Duration;

use sac_proto::{ActionMsg, ActionStatus, CreateRequest, ErrorCode, ErrorReply, Param};
use sac_record::{
    ActionRecord, EndRecord, ErrorRecord, Record, RecordConfig, Recorder, Recording, SessionRecord, StateRecord,
    UpdateRecord, file_path,
};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sac-record-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn header(id: &str) -> SessionRecord {
    SessionRecord {
        format: sac_record::FORMAT.into(),
        session: id.into(),
        server: "srv".into(),
        model: "cart-pendulum".into(),
        preset: "paper".into(),
        owner: None,
        origin: "built-in".into(),
        request: CreateRequest::new("cart-pendulum"),
        model_text: None,
        params: vec![Param::new("sac.horizon", 1.5)],
        state_names: vec!["th".into(), "om".into()],
        control_names: vec!["a".into()],
        angles: vec![true, false],
        sample_time: 0.01,
        t_calc: 0.0,
        adapt: false,
        part: 0,
        recorder: "test".into(),
    }
}

fn state(i: u64) -> Record {
    Record::State(StateRecord {
        seq: i,
        t: i as f64 * 0.01,
        x: vec![1.0 / (i as f64 + 3.0), -(i as f64)],
        q: 0,
        received_ns: 1_000 + i,
    })
}

fn action(i: u64) -> Record {
    Record::Action(ActionRecord::of(
        &ActionMsg {
            seq: i,
            t0: i as f64 * 0.01,
            status: ActionStatus::Applied,
            u: vec![(i as f64).sin()],
            tau: i as f64 * 0.01 + 0.005,
            lambda: 0.01,
            tau_m: i as f64 * 0.01 + 0.004,
            j_init: 2.0 / (i as f64 + 1.0),
            j_pred: 1.0 / (i as f64 + 1.0),
            dj_dlambda: -0.5,
            t_calc: 0.0,
            compute_us: 12,
        },
        Some(30.0),
        2_000 + i,
    ))
}

fn end() -> EndRecord {
    EndRecord {
        reason: "closed by its client".into(),
        counters: None,
        dropped: 0,
        time_ns: 9_999,
    }
}

fn config(dir: &Path) -> RecordConfig {
    RecordConfig {
        dir: dir.to_path_buf(),
        ..RecordConfig::default()
    }
}

#[test]
fn what_is_recorded_reads_back_in_order() {
    let dir = tmp("roundtrip");
    let rec = Recorder::start(config(&dir)).unwrap();
    let s = rec.open(header("s1"));
    let mut sent = Vec::new();
    for i in 1..=500 {
        sent.push(state(i));
        sent.push(action(i));
        if i == 250 {
            sent.push(Record::Update(UpdateRecord {
                overrides: vec![Param::new("cost.r", vec![0.5])],
                params: vec![Param::new("cost.r", vec![0.5])],
                t_calc: 0.001,
                adapt: false,
                time_ns: 5,
            }));
            sent.push(Record::Error(ErrorRecord::of(
                &ErrorReply::new(ErrorCode::OutOfOrder, "late").with_seq(3),
                false,
                6,
            )));
        }
    }
    for r in &sent {
        s.record(r.clone());
    }
    s.close(end());
    assert!(rec.sync(Duration::from_secs(10)));
    rec.stop();
    let status = s.status();
    assert_eq!(status.error, None);
    assert_eq!(status.dropped, 0);
    assert_eq!(status.records, sent.len() as u64 + 2, "header + records + end");
    let path = file_path(&dir, "s1", 0);
    assert_eq!(status.path, path.display().to_string());
    let r = Recording::read_with_parts(&path).unwrap();
    assert!(r.complete);
    assert_eq!(r.session, header("s1"));
    assert_eq!(r.records.len(), sent.len() + 1);
    assert_eq!(&r.records[..sent.len()], &sent[..]);
    assert_eq!(r.end().unwrap().reason, "closed by its client");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn parts_rotate_and_the_session_cap_stops_recording_with_a_reason() {
    let dir = tmp("rotate");
    let rec = Recorder::start(RecordConfig {
        max_file_bytes: 200 << 10,
        max_session_bytes: 700 << 10,
        ..config(&dir)
    })
    .unwrap();
    let s = rec.open(header("s2"));
    let n = 40_000u64;
    for i in 1..=n {
        s.record(state(i));
        s.record(action(i));
        if i % 1000 == 0 {
            assert!(rec.sync(Duration::from_secs(10)));
        }
    }
    assert!(rec.sync(Duration::from_secs(10)));
    let status = s.status();
    let why = status.error.clone().expect("the cap stops recording");
    assert!(why.contains("record.max_session_mib"), "{why}");
    assert!(status.parts >= 3, "{status:?}");
    assert!(status.dropped > 0, "records after the cap are counted: {status:?}");
    // Within one chunk (64 KiB) of the cap.
    assert!(
        status.bytes >= 700 << 10 && status.bytes < (700 << 10) + (200 << 10),
        "{status:?}"
    );
    s.close(end());
    rec.stop();
    let r = Recording::read_with_parts(&file_path(&dir, "s2", 0)).unwrap();
    assert_eq!(r.parts as u32, status.parts);
    // The parts hold one unbroken run of records.
    let seqs: Vec<u64> = r.states().map(|s| s.seq).collect();
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "a gap between parts");
    assert_eq!(seqs[0], 1);
    assert_eq!(
        r.states().count() as u64 + r.actions().count() as u64 + status.dropped,
        2 * n
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unwritable_directory_is_reported_and_never_reaches_the_caller() {
    // A directory below a regular file cannot exist (root or not).
    let dir = tmp("unwritable");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("file"), b"x").unwrap();
    let rec = Recorder::start(config(&dir.join("file").join("recordings"))).unwrap();
    let s = rec.open(header("s3"));
    for i in 1..=100 {
        s.record(state(i));
    }
    assert!(rec.sync(Duration::from_secs(10)));
    let status = s.status();
    let why = status.error.expect("an error");
    assert!(why.contains("cannot create the recording directory"), "{why}");
    assert!(status.dropped >= 1, "{}", status.dropped);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_foxglove_layout_plots_fields_the_schemas_have() {
    // docs/foxglove/cart-pendulum-layout.json names message paths like
    // "/sac/state.x[0]": each topic must be a recording topic and each field
    // one its schema describes, or the panel stays empty.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/foxglove/cart-pendulum-layout.json");
    let layout: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let mut checked = 0;
    for (panel, cfg) in layout["configById"].as_object().unwrap() {
        let paths: Vec<&str> = match cfg["paths"].as_array() {
            Some(p) => p.iter().map(|p| p["value"].as_str().unwrap()).collect(),
            None => vec![cfg["topicPath"].as_str().unwrap()],
        };
        for p in paths {
            let (topic, field) = p.split_once('.').unwrap_or((p, ""));
            let t = sac_record::TOPICS
                .iter()
                .find(|t| t.name == topic)
                .unwrap_or_else(|| panic!("{panel}: {topic} is not a recording topic"));
            let schema: serde_json::Value = serde_json::from_str(t.schema).unwrap();
            let field = field.split('[').next().unwrap();
            assert!(
                field.is_empty() || schema["properties"].get(field).is_some(),
                "{panel}: {topic} has no field {field}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 10, "{checked}");
    // Every layout id is a configured panel.
    let text = layout["layout"].to_string();
    for id in layout["configById"].as_object().unwrap().keys() {
        assert!(text.contains(id.as_str()), "{id} is configured but not placed");
    }
}
