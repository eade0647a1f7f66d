//! Replays the kept corpus of the `daemon_request` fuzz target
//! (`fuzz/corpus/daemon_request`) through the same function, so every input
//! the fuzzer found interesting keeps being checked in CI without nightly.

use std::path::Path;

#[test]
fn the_daemon_request_corpus_replays_without_a_panic() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/daemon_request");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("corpus entry").path())
        .collect();
    files.sort();
    let (mut decoded, mut prepared, mut stepped) = (0, 0, 0);
    for f in &files {
        let data = std::fs::read(f).expect("corpus file");
        let r = sac_server::request::exercise(&data);
        decoded += r.decoded as usize;
        prepared += r.prepared as usize;
        stepped += r.stepped;
    }
    eprintln!(
        "{} inputs: {decoded} decoded, {prepared} built a controller, {stepped} states stepped",
        files.len()
    );
    // The corpus must keep reaching the controller, or it tests only the parser.
    assert!(files.len() > 10 && prepared > 0 && stepped > 0);
}
