//! The async Rust SDK for `sacd`, the networked Sequential Action Control
//! server, and the home of the `sac` command-line tool.
//!
//! # Concepts
//!
//! - A **server** (`sacd`) hosts many controller **sessions** on a Zenoh
//!   network; several servers may share one network (a mesh). Every key
//!   lives under a **namespace** (`"sac"` by default). The wire protocol is
//!   [`sac_proto`] (re-exported as [`proto`]), specified in
//!   `docs/protocol.md`.
//! - A [`Client`] is one Zenoh session plus a client id, announced by a
//!   liveliness token: sessions it creates end when it goes away. It is
//!   configured by a [`ConnectConfig`] (or, in command-line tools, by the
//!   shared [`CommonArgs`] flags) and answers the discovery queries:
//!   [`Client::models`], [`Client::servers`], [`Client::sessions`],
//!   [`Client::wait_for_server`].
//! - [`Client::create`] turns a [`SessionRequest`] (model, preset, parameter
//!   overrides, optional server) into a [`Session`]: the plant's hot path. It
//!   [`publish`](Session::publish)es states and receives actions with
//!   [`next_action`](Session::next_action) / [`next_event`](Session::next_event),
//!   or both in lockstep with [`step`](Session::step). Waiting never hangs
//!   once the server is gone ([`ClientError::ServerGone`]).
//! - An action is a control `u` on a plant-time window
//!   `[tau - lambda/2, tau + lambda/2)`. An [`ActionSchedule`] (plain data)
//!   keeps the received actions and answers "which control applies at plant
//!   time t" with the protocol's rules: newest action wins, zero elsewhere,
//!   late actions apply for what is left of their window.
//! - A process hosting many plants on one server (a fleet's gateway) can
//!   hand their sessions to a [`Gateway`]: it sends the states of any number
//!   of plants in one sample and receives their actions batched, which costs
//!   both sides a fraction of a sample per state (the protocol's batches).
//!   When its server goes, [`Gateway::failover`] moves the whole fleet to
//!   one live server, as [`Session::failover`] moves one session.
//! - Every failure is a [`ClientError`]; a server's refusal is
//!   [`ClientError::Rejected`] carrying its [`ErrorReply`].
//!
//! Zenoh needs a multi-threaded tokio runtime (it panics in a
//! `current_thread` one): use `#[tokio::main(flavor = "multi_thread")]`.
//!
//! # Example
//!
//! A plant loop: connect, list the models, create a session with overrides,
//! then publish the state, receive the action, apply it through the schedule,
//! and close.
//!
//! ```no_run
//! use std::time::Duration;
//!
//! use sac_client::{ActionSchedule, Client, ConnectConfig, SessionRequest};
//!
//! #[tokio::main(flavor = "multi_thread", worker_threads = 2)]
//! async fn main() -> Result<(), sac_client::ClientError> {
//!     let client = Client::connect(ConnectConfig::endpoint("tcp/127.0.0.1:7447")).await?;
//!     client.wait_for_server(Duration::from_secs(10)).await?;
//!     for m in client.models().await? {
//!         println!("{}: {} states, {} controls", m.name, m.states.len(), m.controls.len());
//!     }
//!
//!     let req = SessionRequest::new("cart-pendulum")
//!         .preset("paper-10hz")
//!         .set("sac.horizon", 1.5)
//!         .set("cost.q", vec![200.0, 0.0, 0.0, 50.0]);
//!     let session = client.create(req).await?;
//!     let nu = session.info().nu as usize;
//!     let mut schedule = ActionSchedule::new(nu);
//!     let mut u = vec![0.0; nu];
//!
//!     // A toy plant: x = [theta, theta_dot, x_c, x_c_dot], sampled every 0.1 s.
//!     let (dt, mut t, mut x) = (0.1, 0.0, vec![std::f64::consts::PI, 0.0, 0.0, 0.0]);
//!     for seq in 0..100 {
//!         let action = session.step(seq, t, &x, 0, Duration::from_millis(500)).await?;
//!         schedule.insert(&action, t);
//!         // Integrate over [t, t + dt), splitting at every control switch.
//!         let mut a = t;
//!         let mut edges = Vec::new();
//!         schedule.switch_times(t, t + dt, |s| edges.push(s));
//!         edges.push(t + dt);
//!         for b in edges {
//!             schedule.control(a, &mut u);
//!             x[3] += u[0] * (b - a); // (the real dynamics go here)
//!             a = b;
//!         }
//!         t += dt;
//!         schedule.prune_before(t);
//!     }
//!     println!("round trip: {:?}", session.latency_stats());
//!     session.close().await?;
//!     client.close().await
//! }
//! ```
//!
//! Without lockstep, publish at the plant's own rate and drain actions as they
//! come: `session.publish(seq, t, &x, 0).await?` then, in another branch of a
//! `tokio::select!`, `session.next_action().await?`.

#![deny(missing_docs)]

mod client;
mod config;
mod error;
mod gateway;
mod schedule;
mod session;

pub use client::{Client, SessionRequest, pick_server};
pub use config::{
    CommonArgs, ConnectConfig, DEFAULT_ENDPOINT, DEFAULT_LEASE_MS, DEFAULT_TIMEOUT, Mode, default_client_id,
    sanitize_id,
};
pub use error::{ClientError, Result, ends_session};
pub use gateway::{Gateway, GatewayEvent, PlantId, PlantState};
pub use schedule::{ActionSchedule, Insertion, Window};
pub use session::{Event, LATENCY_WINDOW, Session};

/// The wire protocol crate, re-exported so users need no separate dependency.
pub use sac_proto as proto;
pub use sac_proto::{
    ActionMsg, ActionStatus, Clock, ErrorCode, ErrorReply, Format, ModelInfo, Param, Percentiles, ServerStatus,
    SessionInfo, SessionList, SessionStatus, Value,
};

// Network smoke tests without a server (two Zenoh sessions on loopback). In
// the library's own test harness, not tests/: one zenoh link less in CI.
#[cfg(test)]
mod tests {
    mod no_server;
}
