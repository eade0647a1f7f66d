//! The end-to-end suite: real binaries (`sacd`, `sac-router`, `sac-plant`,
//! `sac`) over real Zenoh on loopback. One test binary with a module per
//! subject, not one binary per file: each binary links zenoh, and on two cores
//! those links were minutes of every CI run.
//!
//! Run one subject with `cargo test --release -p sac-e2e --test e2e mesh::`.

mod adversary;
mod bad_input;
mod batch;
mod deploy;
mod lifecycle;
mod mesh;
mod model_files;
mod ownership;
mod params;
mod plants;
mod recording;
mod secure_walkthrough;
mod security;
mod status;
mod wire_lockstep;
