//! `sac view`: a live view for Foxglove. It taps sessions over Zenoh (like
//! `sac record`) and serves their states and actions as channels of a
//! Foxglove WebSocket server (the `foxglove` crate), for the Foxglove app to
//! plot while the plants run. One session watched: its topics are
//! `/sac/state` and `/sac/action`, as in a recording, so one layout
//! (`docs/foxglove/cart-pendulum-layout.json`) serves both; several: each
//! session's are `/sac/{session}/state` and `/sac/{session}/action`.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use sac_client::Client;
use sac_record::{ActionRecord, StateRecord, schema};

use crate::tap::{Seen, StatesWatch, Tap};

/// Where the live view listens.
#[derive(Clone, Debug)]
pub struct ViewConfig {
    /// Bind address (loopback by default: the view has no authentication).
    pub bind: String,
    /// Port (0 for any free one, printed).
    pub port: u16,
    /// Sessions to show (every one seen when empty).
    pub only: Vec<String>,
    /// Stop after this long (until Ctrl-C when `None`).
    pub duration: Option<Duration>,
}

struct Channels {
    state: Arc<RawChannel>,
    action: Arc<RawChannel>,
}

fn channel(ctx: &Arc<Context>, topic: String, t: &schema::Topic) -> anyhow::Result<Arc<RawChannel>> {
    ChannelBuilder::new(topic)
        .message_encoding("json")
        .schema(Schema::new(t.schema_name, "jsonschema", t.schema.as_bytes()))
        .context(ctx)
        .build_raw()
        .map_err(|e| anyhow::anyhow!("cannot declare a Foxglove channel: {e}"))
}

/// Serves the view until Ctrl-C or the configured duration.
pub async fn run(client: &Client, cfg: ViewConfig) -> anyhow::Result<()> {
    let ctx = Context::new();
    let server = WebSocketServer::new()
        .name(concat!("sac view ", env!("CARGO_PKG_VERSION")))
        .bind(cfg.bind.clone(), cfg.port)
        .context(&ctx)
        .start()
        .await
        .map_err(|e| anyhow::anyhow!("cannot start the Foxglove server on {}:{}: {e}", cfg.bind, cfg.port))?;
    // One line on stdout a script can wait for; the rest on stderr.
    println!("sac view: ws://{}:{}", cfg.bind, server.port());
    eprintln!(
        "sac view: in Foxglove, Open connection → Foxglove WebSocket → ws://{}:{}; showing {}",
        cfg.bind,
        server.port(),
        if cfg.only.is_empty() {
            "every session".to_string()
        } else {
            cfg.only.join(", ")
        }
    );
    let mut tap = Tap::open(client, &cfg.only).await?;
    let single = cfg.only.len() == 1;
    let mut channels: HashMap<String, Channels> = HashMap::new();
    let deadline = cfg.duration.map(|d| tokio::time::Instant::now() + d);
    let mut buf = Vec::with_capacity(512);
    let mut watch = StatesWatch::default();
    loop {
        let sleep = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        };
        let (id, seen, at) = tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = sleep => break,
            got = tap.rx.recv() => match got { Some(g) => g, None => break },
        };
        watch.note(&id, &seen);
        if !channels.contains_key(&id) {
            let prefix = if single {
                "/sac".to_string()
            } else {
                format!("/sac/{id}")
            };
            let c = Channels {
                state: channel(&ctx, format!("{prefix}/state"), &schema::STATE)?,
                action: channel(&ctx, format!("{prefix}/action"), &schema::ACTION)?,
            };
            eprintln!("sac view: session {id} on {prefix}/state and {prefix}/action");
            channels.insert(id.clone(), c);
        }
        let c = &channels[&id];
        buf.clear();
        let target = match seen {
            Seen::State(m) => {
                let r = StateRecord {
                    seq: m.seq,
                    t: m.t,
                    x: m.x,
                    q: m.q,
                    received_ns: at,
                };
                serde_json::to_writer(&mut buf, &r)?;
                &c.state
            }
            Seen::Action(a) => {
                serde_json::to_writer(&mut buf, &ActionRecord::of(&a, None, at))?;
                &c.action
            }
        };
        target.log_with_meta(&buf, PartialMetadata { log_time: Some(at) });
    }
    let _ = server.stop();
    Ok(())
}
