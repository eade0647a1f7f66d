//! What a client sends besides states: create and control requests (JSON, and
//! bincode for good measure), behind the encoding sniffing sacd applies to
//! every payload. The first byte picks the encoding string.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sac_proto::codec::{Format, decode, encode, format_for_encoding};
use sac_proto::{ControlRequest, CreateRequest};

const ENCODINGS: [&str; 5] = [
    "",
    "application/json",
    "application/x-sac-bincode;v2",
    "text/plain",
    "zenoh/bytes",
];

fuzz_target!(|data: &[u8]| {
    let Some((&sel, body)) = data.split_first() else { return };
    let enc = ENCODINGS[sel as usize % ENCODINGS.len()];
    let formats: Vec<Format> = match format_for_encoding(enc, body) {
        Ok(f) => vec![f],
        Err(_) => vec![Format::Json, Format::Bincode],
    };
    for f in formats {
        if let Ok(r) = decode::<CreateRequest>(body, f) {
            assert_eq!(
                decode::<CreateRequest>(&encode(&r, f), f).ok().map(|x| x.model),
                Some(r.model)
            );
        }
        if let Ok(r) = decode::<ControlRequest>(body, f) {
            assert!(decode::<ControlRequest>(&encode(&r, f), f).is_ok());
        }
    }
});
