//! The daemon's request handling without the network: a create request
//! validated and resolved into a controller exactly as sacd does, then
//! fuzzed states checked and stepped (`sac_server::request::exercise`).
//! Nothing may panic, and every control must be finite.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = sac_server::request::exercise(data);
});
