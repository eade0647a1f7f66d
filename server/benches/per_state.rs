//! What sacd adds to each state for isolation, measured against the decode it
//! does anyway (same run): the sample tag (the client's tag and the server's
//! check), and the budget checks (the state's validation, the rate limit, the
//! step deadline's clock reads). `cargo bench -p sac-server --bench per_state`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use sac_proto::auth::SessionKey;
use sac_proto::codec::{self, Format};
use sac_proto::{StateMsg, keys};
use sac_server::request::check_state;
use sac_server::stats::Bucket;

fn per_state(c: &mut Criterion) {
    // The cart-pendulum state of docs/protocol.md: 58 bytes of bincode.
    let msg = StateMsg {
        seq: 42,
        t: 2.5,
        x: vec![0.25, -0.5, 3.0, 1.5],
        q: 0,
    };
    let payload = codec::encode(&msg, Format::Bincode);
    let key = SessionKey::new(&[7u8; 32]);
    let signer = key.signer(&keys::state("sac", "0123456789abcdef0123456789abcdef"));
    let tag = signer.tag(&payload);

    let mut g = c.benchmark_group("per_state");
    g.bench_function("baseline: decode the state", |b| {
        b.iter(|| codec::decode::<StateMsg>(black_box(&payload), Format::Bincode).unwrap())
    });
    g.bench_function("auth: tag (client)", |b| b.iter(|| signer.tag(black_box(&payload))));
    g.bench_function("auth: verify (server)", |b| {
        b.iter(|| assert!(signer.verify(black_box(&payload), Some(black_box(&tag)))))
    });
    let mut bucket = Bucket::new(1e9);
    g.bench_function("budget: check, rate limit, deadline", |b| {
        b.iter(|| {
            check_state(black_box(&msg), 4, 1, "cart-pendulum").unwrap();
            let now = Instant::now();
            assert!(bucket.take(now));
            // The step deadline: one clock read to set it, and its checks (every
            // 256 nodes and before each line-search trial: a cp-1khz step, 11
            // nodes and up to 4 trials, makes about 5).
            let due = now + Duration::from_millis(250);
            for _ in 0..5 {
                black_box(Instant::now() >= due);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, per_state);
criterion_main!(benches);
