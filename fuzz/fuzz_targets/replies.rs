//! Everything a server sends that the SDK decodes (JSON): session info,
//! control replies, lists, statuses, model lists, errors.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sac_proto::codec::{Format, decode};
use sac_proto::{ControlReply, ErrorReply, ModelList, ServerStatus, SessionInfo, SessionList, SessionStatus};

fuzz_target!(|data: &[u8]| {
    let f = Format::Json;
    let _ = decode::<SessionInfo>(data, f);
    let _ = decode::<ControlReply>(data, f);
    let _ = decode::<SessionList>(data, f);
    let _ = decode::<SessionStatus>(data, f);
    let _ = decode::<ServerStatus>(data, f);
    let _ = decode::<ModelList>(data, f);
    if let Ok(e) = decode::<ErrorReply>(data, f) {
        // Error text is shown to people: it must render.
        let _ = e.to_string();
    }
});
