//! `sac record`: a client-side recorder. It records any session it can read
//! (states from the plants, actions from the servers, parameters from the
//! session's status) to the same MCAP files sacd writes, for daemons an
//! operator does not run. What it cannot see: the server's latency, errors
//! (their samples are for the owner), and the create request (the
//! parameters in force stand in for it, so `sac replay` rebuilds the same
//! controller). Parameter updates show as a new session record in status,
//! not as update records: replay a client-side recording up to an update.

use std::collections::HashMap;
use std::io::{IsTerminal as _, Write as _};
use std::path::Path;
use std::time::{Duration, Instant};

use sac_client::Client;
use sac_client::proto::{CreateRequest, SessionStatus};
use sac_record::{
    ActionRecord, EndRecord, Record, RecordConfig, Recorder, SessionRecord, SessionRecorder, StateRecord, unix_ns,
};

use crate::tap::{Seen, StatesWatch, Tap};

/// The session record of a session known only by its status.
fn header(s: &SessionStatus, names: (Vec<String>, Vec<String>, Vec<bool>)) -> SessionRecord {
    let mut request = CreateRequest::new(s.model.clone());
    request.preset = Some(s.preset.clone());
    request.overrides = s.params.clone();
    let num = |k: &str| {
        s.params
            .iter()
            .find(|p| p.key == k)
            .and_then(|p| match p.value {
                sac_client::proto::Value::Num(x) => Some(x),
                _ => None,
            })
            .unwrap_or(f64::NAN)
    };
    SessionRecord {
        format: sac_record::FORMAT.into(),
        session: s.session.clone(),
        server: s.server.clone(),
        model: s.model.clone(),
        preset: s.preset.clone(),
        owner: s.owner.clone(),
        origin: String::new(),
        request,
        model_text: None,
        params: s.params.clone(),
        state_names: names.0,
        control_names: names.1,
        angles: names.2,
        sample_time: num("sac.sample_time"),
        t_calc: s.t_calc_s,
        adapt: false,
        part: 0,
        recorder: concat!("sac record ", env!("CARGO_PKG_VERSION")).into(),
    }
}

/// Records until Ctrl-C or `duration`, then prints where the files are.
pub async fn run(client: &Client, only: &[String], dir: &Path, duration: Option<Duration>) -> anyhow::Result<()> {
    let models = client.models().await.unwrap_or_default();
    let mut tap = Tap::open(client, only).await?;
    // After the subscriptions: a script may start its plants on this line.
    eprintln!(
        "sac record: recording {} into {} (Ctrl-C to stop)",
        if only.is_empty() {
            "every session".to_string()
        } else {
            only.join(", ")
        },
        dir.display()
    );
    let recorder = Recorder::start(RecordConfig {
        dir: dir.to_path_buf(),
        ..RecordConfig::default()
    })?;
    let mut open: HashMap<String, Option<SessionRecorder>> = HashMap::new();
    let mut watch = StatesWatch::default();
    let (mut states, mut actions) = (0u64, 0u64);
    let started = Instant::now();
    let deadline = duration.map(|d| tokio::time::Instant::now() + d);
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let tty = std::io::stderr().is_terminal();
    loop {
        let sleep = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = sleep => break,
            _ = tick.tick() => {
                let line = format!(
                    "sac record: {} sessions, {states} states, {actions} actions, {} dropped, {:.0} s",
                    open.values().filter(|r| r.is_some()).count(),
                    tap.dropped.load(std::sync::atomic::Ordering::Relaxed),
                    started.elapsed().as_secs_f64()
                );
                if tty {
                    eprint!("\r{line}  ");
                    let _ = std::io::stderr().flush();
                }
            }
            got = tap.rx.recv() => {
                let Some((id, seen, at)) = got else { break };
                watch.note(&id, &seen);
                if !open.contains_key(&id) {
                    // First sight: the status names the model and parameters.
                    let rec = match client.session_status(&id).await {
                        Ok(s) => {
                            let names = models.iter().find(|m| m.name == s.model).map(|m| (
                                m.states.iter().map(|x| x.name.clone()).collect(),
                                m.controls.iter().map(|c| c.name.clone()).collect(),
                                m.states.iter().map(|x| x.angle).collect(),
                            )).unwrap_or_default();
                            eprintln!("{}sac record: session {id} ({} / {} on {})", if tty { "\n" } else { "" }, s.model, s.preset, s.server);
                            Some(recorder.open(header(&s, names)))
                        }
                        Err(e) => {
                            tracing::warn!(session = %id, "not recorded: no status ({e})");
                            None
                        }
                    };
                    open.insert(id.clone(), rec);
                }
                let Some(Some(rec)) = open.get(&id) else { continue };
                match seen {
                    Seen::State(m) => {
                        states += 1;
                        rec.record(Record::State(StateRecord { seq: m.seq, t: m.t, x: m.x, q: m.q, received_ns: at }));
                    }
                    Seen::Action(a) => {
                        actions += 1;
                        rec.record(Record::Action(ActionRecord::of(&a, None, at)));
                    }
                }
            }
        }
    }
    if tty {
        eprintln!();
    }
    let dropped_tap = tap.dropped.load(std::sync::atomic::Ordering::Relaxed);
    for rec in open.values().flatten() {
        rec.close(EndRecord {
            reason: "sac record stopped".into(),
            counters: None,
            dropped: 0,
            time_ns: unix_ns(),
        });
    }
    recorder.sync(Duration::from_secs(10));
    recorder.stop();
    println!(
        "recorded {} sessions, {states} states and {actions} actions in {:.1} s ({dropped_tap} samples dropped by the tap):",
        open.values().flatten().count(),
        started.elapsed().as_secs_f64()
    );
    for rec in open.values().flatten() {
        let s = rec.status();
        println!(
            "  {}  {} records, {} bytes, {} dropped{}",
            s.path,
            s.records,
            s.bytes,
            s.dropped,
            s.error.map(|e| format!(" ({e})")).unwrap_or_default()
        );
    }
    Ok(())
}
