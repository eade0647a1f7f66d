//! How a client reaches the Zenoh network: [`ConnectConfig`], and
//! [`CommonArgs`], the command-line flags every SAC tool shares.

use std::path::{Path, PathBuf};
use std::time::Duration;

use sac_proto::keys;

use crate::error::{ClientError, Result};

/// `sacd`'s default listen endpoint, and so the default endpoint a client
/// connects to.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// The query timeout used when none is configured.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(5);

/// The default `transport/link/tx/lease` of a client, milliseconds: a hung
/// client is noticed by its neighbours in about this long.
pub const DEFAULT_LEASE_MS: u64 = 1000;

/// The Zenoh mode of the client's session.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Mode {
    /// A Zenoh peer (the default): talks to `sacd` directly, no router needed.
    /// The session opens even when the endpoint is down and keeps retrying, so
    /// a plant may start before the server.
    #[default]
    Peer,
    /// A Zenoh client: everything goes through the routers (or peers) in
    /// `endpoints`; opening fails when none is reachable.
    Client,
}

impl Mode {
    /// The Zenoh configuration name (`"peer"`, `"client"`).
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
        }
    }
}

/// Everything [`Client::connect`](crate::Client::connect) needs.
///
/// Translated into a Zenoh configuration by [`ConnectConfig::to_zenoh_config`]:
///
/// 1. start from the JSON5 (or YAML) file [`zenoh_config`](Self::zenoh_config)
///    if set (TLS, credentials, anything Zenoh supports), else from Zenoh's
///    defaults;
/// 2. apply over it: `mode`, `scouting/multicast/enabled = false` (always:
///    SAC tools never scout), `transport/link/tx/lease = lease_ms`, and
///    `connect/endpoints` / `listen/endpoints`. With a file, an **empty**
///    `endpoints` or `listen` keeps the file's value; without a file they are
///    always set (so a client never listens on all interfaces by accident);
/// 3. without a file, also `connect/retry` = 100 ms initial, 1 s maximum
///    period, so a client reconnects within about a second after `sacd`
///    restarts.
#[derive(Clone, Debug, PartialEq)]
pub struct ConnectConfig {
    /// Zenoh endpoints to connect to (`connect/endpoints`), e.g.
    /// `tcp/10.0.0.2:7447`. Default: [`DEFAULT_ENDPOINT`].
    pub endpoints: Vec<String>,
    /// Zenoh endpoints to listen on (`listen/endpoints`). Default: none.
    pub listen: Vec<String>,
    /// Peer (default) or client mode.
    pub mode: Mode,
    /// The SAC namespace, the prefix of every key. Default `"sac"`.
    pub namespace: String,
    /// This client's id (1 to 64 of `A-Z a-z 0-9 _ -`), announced by the
    /// liveliness token `{ns}/alive/cli/{id}` and sent as the owner of the
    /// sessions it creates. `None`: `"<hostname>-<pid>-<random hex>"`
    /// ([`default_client_id`]).
    pub client_id: Option<String>,
    /// A Zenoh configuration file loaded first; the fields above are applied
    /// over it.
    pub zenoh_config: Option<PathBuf>,
    /// Timeout of every query (models, create, status, control). Default 5 s.
    pub timeout: Duration,
    /// `transport/link/tx/lease`, milliseconds. Default 1000.
    pub lease_ms: u64,
    /// Create sessions on behalf of this tenant (1 to 24 of `A-Z a-z 0-9 -`):
    /// on `{ns}/srv/{id}/create/{tenant}`, so their ids start with
    /// `{tenant}_` and the server counts them against the tenant's quota.
    /// In the secured deployment it is the plant certificate's name, the
    /// only tenant its ACL lets it create for. Default: none.
    pub tenant: Option<String>,
}

impl Default for ConnectConfig {
    fn default() -> Self {
        ConnectConfig {
            endpoints: vec![DEFAULT_ENDPOINT.to_owned()],
            listen: Vec::new(),
            mode: Mode::Peer,
            namespace: keys::DEFAULT_NS.to_owned(),
            client_id: None,
            zenoh_config: None,
            timeout: DEFAULT_TIMEOUT,
            lease_ms: DEFAULT_LEASE_MS,
            tenant: None,
        }
    }
}

impl ConnectConfig {
    /// The default configuration, connecting to `ep` only.
    pub fn endpoint(ep: &str) -> Self {
        ConnectConfig {
            endpoints: vec![ep.to_owned()],
            ..ConnectConfig::default()
        }
    }

    /// The client id to use: [`client_id`](Self::client_id), validated, or a
    /// fresh [`default_client_id`].
    pub fn resolve_client_id(&self) -> Result<String> {
        match &self.client_id {
            Some(id) => {
                keys::validate_id(id).map_err(|e| ClientError::Config(format!("client id {id:?}: {e}")))?;
                Ok(id.clone())
            }
            None => Ok(default_client_id()),
        }
    }

    /// The Zenoh configuration this client opens its session with (see the
    /// type's documentation for the rules).
    pub fn to_zenoh_config(&self) -> Result<zenoh::Config> {
        keys::validate_ns(&self.namespace)
            .map_err(|e| ClientError::Config(format!("namespace {:?}: {e}", self.namespace)))?;
        let mut c = match &self.zenoh_config {
            Some(path) => load_zenoh_config(path)?,
            None => zenoh::Config::default(),
        };
        let file = self.zenoh_config.is_some();
        set(&mut c, "mode", &json(self.mode.as_str()))?;
        set(&mut c, "scouting/multicast/enabled", "false")?;
        set(&mut c, "transport/link/tx/lease", &self.lease_ms.to_string())?;
        // Refuse (rather than reassemble) messages larger than SAC's largest
        // reply; zenoh's default is 1 GiB.
        set(
            &mut c,
            "transport/link/rx/max_message_size",
            &sac_proto::ZENOH_RX_LIMIT_CLIENT.to_string(),
        )?;
        if !file || !self.endpoints.is_empty() {
            set(&mut c, "connect/endpoints", &json(&self.endpoints))?;
        }
        if !file || !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", &json(&self.listen))?;
        }
        if !file {
            // `connect/retry` must be inserted as a whole object.
            set(
                &mut c,
                "connect/retry",
                "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}",
            )?;
        }
        Ok(c)
    }
}

/// Loads a Zenoh configuration file: JSON5 whatever its extension, YAML for
/// `.yaml` / `.yml`.
fn load_zenoh_config(path: &Path) -> Result<zenoh::Config> {
    let bad = |e: &dyn std::fmt::Display| ClientError::Config(format!("zenoh config {}: {e}", path.display()));
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if matches!(ext, "json" | "json5" | "yaml" | "yml") {
        zenoh::Config::from_file(path).map_err(|e| bad(&e))
    } else {
        let text = std::fs::read_to_string(path).map_err(|e| bad(&e))?;
        zenoh::Config::from_json5(&text).map_err(|e| bad(&e))
    }
}

fn set(c: &mut zenoh::Config, key: &str, value: &str) -> Result<()> {
    c.insert_json5(key, value)
        .map_err(|e| ClientError::Config(format!("zenoh setting {key} = {value}: {e}")))
}

fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    // Strings and lists of strings cannot fail to serialize.
    serde_json::to_string(v).unwrap_or_else(|_| "null".to_owned())
}

/// A fresh client id: `"<hostname or 'client'>-<pid>-<8 random hex digits>"`,
/// with every character outside `[A-Za-z0-9_-]` replaced by `_` and the host
/// name shortened so the id fits in [`keys::MAX_ID_LEN`].
pub fn default_client_id() -> String {
    let host = hostname().unwrap_or_else(|| "client".to_owned());
    let tail = format!("-{}-{:08x}", std::process::id(), rand::random::<u32>());
    let mut host = sanitize_id(&host);
    host.truncate(keys::MAX_ID_LEN - tail.len());
    if host.is_empty() {
        host.push_str("client");
    }
    host + &tail
}

/// Replaces every character outside `[A-Za-z0-9_-]` by `_`.
pub fn sanitize_id(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn hostname() -> Option<String> {
    let from_file = |p: &str| std::fs::read_to_string(p).ok();
    [
        from_file("/proc/sys/kernel/hostname"),
        from_file("/etc/hostname"),
        std::env::var("HOSTNAME").ok(),
        std::env::var("COMPUTERNAME").ok(),
    ]
    .into_iter()
    .flatten()
    .map(|h| h.trim().to_owned())
    .find(|h| !h.is_empty())
}

/// The command-line flags every SAC tool shares (`sac`, the examples,
/// `sac-plant`): flatten them into a clap parser with `#[command(flatten)]`
/// and turn them into a [`ConnectConfig`] with `ConnectConfig::from(&args)`.
/// The flags are global, so they may follow a sub-command.
#[derive(Clone, Debug, Default, PartialEq, clap::Args)]
pub struct CommonArgs {
    /// Zenoh endpoint to connect to (repeatable). Default: tcp/127.0.0.1:7447,
    /// sacd's default listen endpoint (none when --zenoh-config is given: the
    /// file's endpoints are kept).
    #[arg(long = "connect", value_name = "EP", global = true)]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable). Default: none.
    #[arg(long = "listen", value_name = "EP", global = true)]
    pub listen: Vec<String>,
    /// Zenoh mode: "peer" talks to sacd directly and waits for it if it is not
    /// up yet; "client" goes through a router and fails if none is reachable.
    #[arg(long, value_enum, default_value_t = Mode::Peer, global = true)]
    pub mode: Mode,
    /// SAC namespace (key prefix) shared with the servers.
    #[arg(long, value_name = "NS", env = "SAC_NAMESPACE", default_value = keys::DEFAULT_NS, global = true)]
    pub namespace: String,
    /// A Zenoh JSON5 configuration file (TLS, credentials ...) loaded first;
    /// the other flags are applied over it.
    #[arg(long = "zenoh-config", value_name = "FILE", global = true)]
    pub zenoh_config: Option<PathBuf>,
    /// Timeout of each query to the servers, milliseconds.
    #[arg(long = "timeout-ms", value_name = "MS", default_value_t = 5000, global = true)]
    pub timeout_ms: u64,
    /// Create sessions on behalf of this tenant (on `<ns>/srv/<id>/create/<tenant>`;
    /// their ids start with `<tenant>_` and count against the server's
    /// per-tenant quota). In the secured deployment: the plant certificate's name.
    #[arg(long, value_name = "NAME", global = true, env = "SAC_TENANT")]
    pub tenant: Option<String>,
}

impl From<&CommonArgs> for ConnectConfig {
    fn from(a: &CommonArgs) -> Self {
        let endpoints = if !a.connect.is_empty() {
            a.connect.clone()
        } else if a.zenoh_config.is_some() {
            Vec::new()
        } else {
            vec![DEFAULT_ENDPOINT.to_owned()]
        };
        ConnectConfig {
            endpoints,
            listen: a.listen.clone(),
            mode: a.mode,
            namespace: a.namespace.clone(),
            client_id: None,
            zenoh_config: a.zenoh_config.clone(),
            timeout: Duration::from_millis(a.timeout_ms),
            lease_ms: DEFAULT_LEASE_MS,
            tenant: a.tenant.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn get(c: &zenoh::Config, key: &str) -> serde_json::Value {
        serde_json::from_str(&c.get_json(key).unwrap()).unwrap()
    }

    #[test]
    fn defaults() {
        let c = ConnectConfig::default();
        assert_eq!(c.endpoints, vec!["tcp/127.0.0.1:7447"]);
        assert!(c.listen.is_empty());
        assert_eq!(c.mode, Mode::Peer);
        assert_eq!(c.namespace, "sac");
        assert_eq!(c.client_id, None);
        assert_eq!(c.timeout, Duration::from_secs(5));
        assert_eq!(c.lease_ms, 1000);
        let e = ConnectConfig::endpoint("tcp/10.0.0.2:7000");
        assert_eq!(e.endpoints, vec!["tcp/10.0.0.2:7000"]);
        assert_eq!(e.namespace, "sac");
    }

    #[test]
    fn zenoh_config_translation() {
        let cfg = ConnectConfig {
            endpoints: vec!["tcp/127.0.0.1:7001".into(), "tcp/127.0.0.1:7002".into()],
            listen: vec!["tcp/127.0.0.1:7003".into()],
            mode: Mode::Client,
            lease_ms: 1500,
            ..ConnectConfig::default()
        };
        let z = cfg.to_zenoh_config().unwrap();
        assert_eq!(get(&z, "mode"), serde_json::json!("client"));
        assert_eq!(get(&z, "scouting/multicast/enabled"), serde_json::json!(false));
        assert_eq!(get(&z, "transport/link/tx/lease"), serde_json::json!(1500));
        assert_eq!(
            get(&z, "connect/endpoints"),
            serde_json::json!(["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"])
        );
        assert_eq!(get(&z, "listen/endpoints"), serde_json::json!(["tcp/127.0.0.1:7003"]));
        let retry = get(&z, "connect/retry");
        assert_eq!(retry["period_init_ms"], serde_json::json!(100));
        assert_eq!(retry["period_max_ms"], serde_json::json!(1000));

        // Defaults: peer, listening nowhere.
        let z = ConnectConfig::default().to_zenoh_config().unwrap();
        assert_eq!(get(&z, "mode"), serde_json::json!("peer"));
        assert_eq!(get(&z, "listen/endpoints"), serde_json::json!([]));
        assert_eq!(get(&z, "connect/endpoints"), serde_json::json!(["tcp/127.0.0.1:7447"]));
        assert_eq!(get(&z, "transport/link/tx/lease"), serde_json::json!(1000));
    }

    #[test]
    fn file_is_loaded_first_and_fields_applied_over_it() {
        let dir = std::env::temp_dir().join(format!(
            "sac-client-cfg-{}-{}",
            std::process::id(),
            rand::random::<u32>()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("z.json5");
        std::fs::write(
            &path,
            r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9001"] },
                 listen: { endpoints: ["tcp/127.0.0.1:9002"] },
                 scouting: { multicast: { enabled: true } },
                 transport: { link: { tx: { lease: 7000 } } },
                 queries_default_timeout: 1234 }"#,
        )
        .unwrap();
        // Empty endpoint lists keep the file's; everything else is applied.
        let cfg = ConnectConfig {
            endpoints: vec![],
            zenoh_config: Some(path.clone()),
            ..ConnectConfig::default()
        };
        let z = cfg.to_zenoh_config().unwrap();
        assert_eq!(get(&z, "mode"), serde_json::json!("peer"));
        assert_eq!(get(&z, "connect/endpoints"), serde_json::json!(["tcp/127.0.0.1:9001"]));
        assert_eq!(get(&z, "listen/endpoints"), serde_json::json!(["tcp/127.0.0.1:9002"]));
        assert_eq!(get(&z, "scouting/multicast/enabled"), serde_json::json!(false));
        assert_eq!(get(&z, "transport/link/tx/lease"), serde_json::json!(1000));
        assert_eq!(get(&z, "queries_default_timeout"), serde_json::json!(1234));
        // Non-empty ones override the file.
        let cfg = ConnectConfig {
            endpoints: vec!["tcp/127.0.0.1:9100".into()],
            zenoh_config: Some(path.clone()),
            ..ConnectConfig::default()
        };
        let z = cfg.to_zenoh_config().unwrap();
        assert_eq!(get(&z, "connect/endpoints"), serde_json::json!(["tcp/127.0.0.1:9100"]));
        // Any extension is read as JSON5.
        let other = dir.join("z.conf");
        std::fs::copy(&path, &other).unwrap();
        let cfg = ConnectConfig {
            zenoh_config: Some(other),
            ..ConnectConfig::default()
        };
        assert_eq!(
            get(&cfg.to_zenoh_config().unwrap(), "queries_default_timeout"),
            serde_json::json!(1234)
        );
        // A missing file is a configuration error.
        let cfg = ConnectConfig {
            zenoh_config: Some(dir.join("missing.json5")),
            ..ConnectConfig::default()
        };
        assert!(matches!(cfg.to_zenoh_config(), Err(ClientError::Config(_))));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_namespace_bad_endpoint_and_bad_id_are_config_errors() {
        let cfg = ConnectConfig {
            namespace: "a/*".into(),
            ..ConnectConfig::default()
        };
        assert!(matches!(cfg.to_zenoh_config(), Err(ClientError::Config(_))));
        let cfg = ConnectConfig {
            endpoints: vec!["not an endpoint".into()],
            ..ConnectConfig::default()
        };
        assert!(matches!(cfg.to_zenoh_config(), Err(ClientError::Config(_))));
        let cfg = ConnectConfig {
            client_id: Some("a/b".into()),
            ..ConnectConfig::default()
        };
        assert!(matches!(cfg.resolve_client_id(), Err(ClientError::Config(_))));
        let cfg = ConnectConfig {
            client_id: Some("plant-7".into()),
            ..ConnectConfig::default()
        };
        assert_eq!(cfg.resolve_client_id().unwrap(), "plant-7");
    }

    #[test]
    fn default_client_ids_are_valid_and_distinct() {
        let a = default_client_id();
        let b = default_client_id();
        assert_ne!(a, b);
        for id in [&a, &b] {
            keys::validate_id(id).unwrap();
            assert!(id.contains(&format!("-{}-", std::process::id())), "{id}");
        }
        assert_eq!(sanitize_id("my.host name/x"), "my_host_name_x");
        assert_eq!(sanitize_id("ok-_09"), "ok-_09");
    }

    #[derive(clap::Parser, Debug)]
    struct Cli {
        #[command(flatten)]
        common: CommonArgs,
    }

    #[test]
    fn common_args_to_connect_config() {
        let cli = Cli::try_parse_from(["x", "--namespace", "lab/bench-2"]).unwrap();
        let c = ConnectConfig::from(&cli.common);
        assert_eq!(c.endpoints, vec![DEFAULT_ENDPOINT]);
        assert_eq!(c.namespace, "lab/bench-2");
        assert_eq!(c.mode, Mode::Peer);
        assert_eq!(c.timeout, Duration::from_millis(5000));

        let cli = Cli::try_parse_from([
            "x",
            "--connect",
            "tcp/127.0.0.1:1",
            "--connect",
            "tcp/127.0.0.1:2",
            "--listen",
            "tcp/127.0.0.1:3",
            "--mode",
            "client",
            "--timeout-ms",
            "250",
        ])
        .unwrap();
        let c = ConnectConfig::from(&cli.common);
        assert_eq!(c.endpoints, vec!["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]);
        assert_eq!(c.listen, vec!["tcp/127.0.0.1:3"]);
        assert_eq!(c.mode, Mode::Client);
        assert_eq!(c.timeout, Duration::from_millis(250));

        // With a config file and no --connect, the file's endpoints are kept.
        let cli = Cli::try_parse_from(["x", "--zenoh-config", "/tmp/z.json5"]).unwrap();
        let c = ConnectConfig::from(&cli.common);
        assert!(c.endpoints.is_empty());
        assert_eq!(c.zenoh_config, Some(PathBuf::from("/tmp/z.json5")));

        assert!(Cli::try_parse_from(["x", "--mode", "router"]).is_err());
    }
}
