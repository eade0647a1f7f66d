//! The network must not change the math: a session on the real `sacd`, driven
//! over the raw wire in lockstep, answers every state with the action an
//! in-process controller computes from the same state, bit for bit.

use sac_core::{DynOutcome, ScheduleOf};
use sac_e2e::raw::Raw;
use sac_e2e::{Daemon, unique_ns, within};
use sac_proto::{ActionStatus, Param, StateMsg, Value, codec};

async fn compare(d: &Daemon, raw: &Raw, case_id: &str, seconds: f64) {
    let case = sac_cases::case(case_id).unwrap();
    let setup = case.setup();
    let mut overrides: Vec<Param> = case
        .overrides
        .iter()
        .map(|(k, v)| {
            let value = match v {
                sac_models::Value::Num(x) => Value::Num(*x),
                sac_models::Value::List(x) => Value::List(x.clone()),
                sac_models::Value::Text(s) => Value::Text(s.clone()),
                sac_models::Value::Bool(b) => Value::Bool(*b),
            };
            Param { key: k.clone(), value }
        })
        .collect();
    overrides.push(Param {
        key: "server.adapt_t_calc".into(),
        value: Value::Bool(false),
    });
    let info = raw
        .create(&d.id, case.model, Some(case.preset), overrides)
        .await
        .expect("created");
    let actions = raw.subscribe(&info.keys.action).await;
    let errors = raw.subscribe(&info.keys.error).await;

    let mut local = setup.entry.controller(&setup.preset).unwrap();
    let mut plant = setup.entry.plant(&setup.plant, &setup.metric).unwrap();
    let ts = setup.preset.sac.sample_time;
    let mut out = DynOutcome::default();
    let n = (seconds / ts).round() as u64;
    let mut compared = 0;
    for k in 0..n {
        let t = k as f64 * ts;
        let x = plant.state().to_vec();
        raw.put_state(
            &info.session,
            &StateMsg {
                seq: k + 1,
                t,
                x: x.clone(),
                q: 0,
            },
        )
        .await;
        local.step(t, &x, 0, &mut out).unwrap();
        let sample = within!(5, actions.recv_async()).unwrap();
        let a: sac_proto::ActionMsg = codec::decode(&sample.payload().to_bytes(), codec::Format::Bincode).unwrap();
        assert!(
            errors.try_recv().ok().flatten().is_none(),
            "{case_id}: error sample at step {k}"
        );
        assert_eq!(a.seq, k + 1, "{case_id}: answers the state it was sent");
        assert_eq!(a.t0.to_bits(), t.to_bits());
        let local_status = out.status.name();
        assert_eq!(a.status.name(), local_status, "{case_id}: status differs at step {k}");
        if out.has_applied {
            assert!(a.status.has_control() || a.status == ActionStatus::Terminal);
            assert_eq!(
                a.tau.to_bits(),
                out.applied.tau.to_bits(),
                "{case_id}: tau differs at step {k}"
            );
            assert_eq!(
                a.lambda.to_bits(),
                out.applied.lambda.to_bits(),
                "{case_id}: lambda differs at step {k}"
            );
            assert_eq!(a.u.len(), out.applied.u.len());
            for (r, l) in a.u.iter().zip(&out.applied.u) {
                assert_eq!(r.to_bits(), l.to_bits(), "{case_id}: u differs at step {k}");
            }
            compared += 1;
        } else {
            assert!(a.u.is_empty());
        }
        plant.advance((k + 1) as f64 * ts, &ScheduleOf(&*local)).unwrap();
    }
    assert!(compared > 10, "{case_id}: too few actions to compare ({compared})");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_actions_are_bit_identical_to_in_process() {
    let ns = unique_ns("lockstep");
    let d = Daemon::start(&ns, &[]).await;
    let raw = Raw::connect(&d.endpoint, &ns).await;
    for (case, seconds) in [
        ("cp-10hz", 12.0),
        ("cp-1khz", 3.0),
        ("pendubot", 3.0),
        ("acrobot", 4.0),
        ("diff-drive", 6.0),
    ] {
        compare(&d, &raw, case, seconds).await;
    }
}
