//! Batches (protocol 5.13), read by the daemon from any client: a reader
//! either refuses the bytes whole or hands out entries that write back to
//! the very same bytes.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sac_proto::batch::{BatchReader, BatchWriter};

fuzz_target!(|data: &[u8]| {
    if let Ok(r) = BatchReader::new(data) {
        let mut w = BatchWriter::new();
        for e in r.entries() {
            w.push(e.session, e.tag, e.payload);
        }
        assert_eq!(w.len(), r.len());
        assert_eq!(w.as_bytes(), data, "a checked batch is exactly its entries");
    }
});
