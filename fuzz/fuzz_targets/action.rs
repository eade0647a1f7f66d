//! ActionMsg, the hot-path message the SDK decodes: bincode and JSON.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sac_proto::ActionMsg;
use sac_proto::codec::{Format, decode, encode};

fuzz_target!(|data: &[u8]| {
    for f in [Format::Bincode, Format::Json] {
        if let Ok(m) = decode::<ActionMsg>(data, f) {
            let again: ActionMsg = decode(&encode(&m, f), f).expect("a decoded action re-decodes");
            assert_eq!((again.seq, again.u.len(), again.status), (m.seq, m.u.len(), m.status));
        }
    }
});
