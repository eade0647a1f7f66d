//! The daemon's request handling without the network: a create request
//! (JSON, up to the first NUL byte) validated and resolved into a controller
//! exactly as sacd does, then the rest of the input cut into bincode states,
//! each checked like sacd checks them and, if accepted, stepped. Nothing may
//! panic, and every step either fails with an error or returns finite numbers.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sac_core::DynOutcome;
use sac_proto::StateMsg;
use sac_proto::codec::{Format, decode};
use sac_server::ServerConfig;
use sac_server::request::{check_state, decode_create, prepare_create};

fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (head, rest) = data.split_at(split);
    let Ok(req) = decode_create(head, Format::Json) else {
        return;
    };
    let cfg = ServerConfig::default();
    let Ok(mut p) = prepare_create(&req, &cfg) else { return };
    let (nx, locations) = (p.controller.state_dim(), p.controller.locations());
    let mut out = DynOutcome::default();
    for chunk in rest.get(1..).unwrap_or(&[]).chunks(64).take(4) {
        let Ok(msg) = decode::<StateMsg>(chunk, Format::Bincode) else {
            continue;
        };
        if check_state(&msg, nx, locations, p.entry.info.name).is_err() {
            continue;
        }
        if p.controller.step(msg.t, &msg.x, msg.q, &mut out).is_ok() && out.has_applied {
            assert!(
                out.applied.u.iter().all(|u| u.is_finite()),
                "a non-finite control from {req:?} {msg:?}"
            );
        }
    }
});
