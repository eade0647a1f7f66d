//! Listening in on sessions from the outside, as any Zenoh client may: the
//! states plants put and the actions servers put, decoded, with the session
//! they belong to. `sac record` and `sac view` are built on it.
//!
//! A tap cannot check who put a sample (the tags need the session key, which
//! only the owner holds), so it shows what was on the wire: in a deployment
//! where anyone may put on a session's keys, so may its recording.

use std::collections::HashSet;

use sac_client::Client;
use sac_client::proto::codec::{self, Format};
use sac_client::proto::{ActionMsg, StateMsg, keys};
use tokio::sync::mpsc;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

/// One sample seen.
#[derive(Debug)]
pub enum Seen {
    /// A plant's state.
    State(StateMsg),
    /// A server's action.
    Action(ActionMsg),
}

/// The subscriptions and what they deliver.
#[derive(Debug)]
pub struct Tap {
    /// (session id, sample, arrival in Unix ns).
    pub rx: mpsc::Receiver<(String, Seen, u64)>,
    /// Samples dropped because the consumer fell behind.
    pub dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
    _subs: (Subscriber<()>, Subscriber<()>),
}

fn decode<T: serde::de::DeserializeOwned>(s: &Sample) -> Option<T> {
    let bytes = s.payload().to_bytes();
    let f = codec::format_for_encoding(&s.encoding().to_string(), &bytes).unwrap_or(Format::Bincode);
    codec::decode(&bytes, f).ok()
}

/// Says once per session when actions arrive but no states: in a Zenoh
/// network of peers without a router, a peer does not forward what other
/// peers publish, so a tap connected only to the daemon sees the daemon's
/// actions and none of the plants' states.
#[derive(Debug, Default)]
pub struct StatesWatch {
    seen: std::collections::HashMap<String, (u64, u64, bool)>,
}

impl StatesWatch {
    /// Notes one sample; warns on stderr the first time a session has 100
    /// actions and no state.
    pub fn note(&mut self, id: &str, seen: &Seen) {
        let e = self.seen.entry(id.to_string()).or_default();
        match seen {
            Seen::State(_) => e.0 += 1,
            Seen::Action(_) => e.1 += 1,
        }
        if e.0 == 0 && e.1 == 100 && !e.2 {
            e.2 = true;
            eprintln!(
                "warning: session {id}: 100 actions and no state seen. The plant's states do not reach this \
                 process: connect it through a Zenoh router (peers do not route for each other), or to the plant."
            );
        }
    }
}

/// The session id in `{ns}/ses/{id}/{leaf}`.
fn session_of<'k>(ns: &str, key: &'k str, leaf: &str) -> Option<&'k str> {
    key.strip_prefix(ns)?
        .strip_prefix("/ses/")?
        .strip_suffix(leaf)?
        .strip_suffix('/')
}

impl Tap {
    /// Subscribes to the states and actions of `only` (every session when
    /// empty) in the client's namespace.
    pub async fn open(client: &Client, only: &[String]) -> anyhow::Result<Tap> {
        let (tx, rx) = mpsc::channel(65_536);
        let dropped = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let ns = client.namespace().to_string();
        let only: std::sync::Arc<HashSet<String>> = std::sync::Arc::new(only.iter().cloned().collect());
        let sub = |leaf: &'static str, key: String| {
            let (tx, ns, only, dropped) = (tx.clone(), ns.clone(), only.clone(), dropped.clone());
            client.zenoh().declare_subscriber(key).callback(move |s: Sample| {
                let Some(id) = session_of(&ns, s.key_expr().as_str(), leaf) else {
                    return;
                };
                if !only.is_empty() && !only.contains(id) {
                    return;
                }
                let seen = if leaf == "state" {
                    decode::<StateMsg>(&s).map(Seen::State)
                } else {
                    decode::<ActionMsg>(&s).map(Seen::Action)
                };
                if let Some(seen) = seen
                    && tx.try_send((id.to_string(), seen, sac_record::unix_ns())).is_err()
                {
                    dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })
        };
        let z = |e: zenoh::Error| anyhow::anyhow!("cannot subscribe: {e}");
        let states = sub("state", keys::all_states(&ns)).await.map_err(z)?;
        let actions = sub("action", keys::action(&ns, "*")).await.map_err(z)?;
        Ok(Tap {
            rx,
            dropped,
            _subs: (states, actions),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_session_is_read_from_the_key() {
        assert_eq!(session_of("sac", "sac/ses/abc/state", "state"), Some("abc"));
        assert_eq!(session_of("sac", "sac/ses/t_x/action", "action"), Some("t_x"));
        assert_eq!(session_of("sac", "other/ses/abc/state", "state"), None);
        assert_eq!(session_of("sac", "sac/ses/abc/error", "state"), None);
    }
}
