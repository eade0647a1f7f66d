//! The model file parser and compiler on arbitrary text: an error or a model,
//! never a panic, a hang or an unbounded allocation (every size is capped).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(entry) = sac_modelfile::load(&text, sac_models::Origin::Inline) {
        // A model that compiles must also build and step its default preset.
        let p = entry.default_preset();
        if let Ok(mut c) = entry.controller(&p) {
            let mut out = sac_core::DynOutcome::default();
            let _ = c.step(0.0, &p.x0, p.q0, &mut out);
        }
    }
});
