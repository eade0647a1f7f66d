//! StateMsg, the hot-path message sacd decodes: bincode and JSON. Whatever
//! decodes must re-encode and decode to the same value.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sac_proto::StateMsg;
use sac_proto::codec::{Format, decode, encode};

fuzz_target!(|data: &[u8]| {
    for f in [Format::Bincode, Format::Json] {
        if let Ok(m) = decode::<StateMsg>(data, f) {
            let again: StateMsg = decode(&encode(&m, f), f).expect("a decoded state re-decodes");
            // NaN never equals itself; compare bit patterns.
            assert_eq!(again.seq, m.seq);
            assert_eq!(again.t.to_bits(), m.t.to_bits());
            assert_eq!(again.q, m.q);
            assert!(
                again
                    .x
                    .iter()
                    .zip(&m.x)
                    .all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()))
            );
        }
    }
});
