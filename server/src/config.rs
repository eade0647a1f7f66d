//! The server's configuration: embedded documented defaults (`sacd.json5`), a
//! file that overrides any subset of them, and the zenoh session built from it.

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

/// Zenoh's `qos/network` that re-marks every message received as droppable
/// (sacd's `zenoh.never_block`, and sac-router's default).
pub const NEVER_BLOCK_QOS: &str = r#"[{ id: "sac-never-block", messages: ["put", "delete", "query"], flows: ["ingress"], overwrite: { congestion_control: "drop" } }]"#;

/// The built-in defaults, with a comment on every field.
pub const DEFAULTS: &str = include_str!("../sacd.json5");

/// The largest `compute_inline_us` accepted.
pub const MAX_INLINE_US: u64 = 1000;

/// Everything `sacd` is configured with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Key-expression prefix.
    pub namespace: String,
    /// Server id; empty means "sacd-<host>-<pid>".
    pub id: String,
    /// Compute threads; 0 means one per core.
    pub compute_threads: usize,
    /// Busy-wait before a compute thread sleeps, µs.
    pub compute_spin_us: u64,
    /// A state whose session's steps all took at most this long (µs) is
    /// stepped on the thread that received it while the compute threads are
    /// idle; 0: never.
    pub compute_inline_us: u64,
    /// Echo `<ns>/bench/ping` to `<ns>/bench/pong` (benchmark baseline).
    pub bench_echo: bool,
    /// Subscribe to every session's states to answer `unknown_session` for
    /// the ones not hosted (off in a mesh: each daemon would receive every
    /// plant's states).
    pub answer_unknown_sessions: bool,
    /// The zenoh session.
    pub zenoh: ZenohSection,
    /// Admission and input limits.
    pub limits: Limits,
    /// The timing contract.
    pub timing: Timing,
    /// What one session may cost.
    pub budget: Budget,
    /// Models beyond the built-in ones.
    pub models: ModelsSection,
    /// Session recordings.
    pub record: RecordSection,
}

/// Session recordings (MCAP files).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordSection {
    /// Record every session unless its request declines.
    pub all: bool,
    /// Create requests may ask for recording.
    pub allow_request: bool,
    /// Directory of the files.
    pub dir: std::path::PathBuf,
    /// Part size, MiB.
    pub max_file_mib: u64,
    /// Per-session cap, MiB.
    pub max_session_mib: u64,
    /// Whole-daemon cap, MiB.
    pub max_total_mib: u64,
    /// Records queued for the disk before new ones are dropped.
    pub queue: usize,
}

impl RecordSection {
    /// The recorder's configuration.
    pub fn recorder(&self) -> sac_record::RecordConfig {
        sac_record::RecordConfig {
            dir: self.dir.clone(),
            max_file_bytes: self.max_file_mib.saturating_mul(1 << 20),
            max_session_bytes: self.max_session_mib.saturating_mul(1 << 20),
            max_total_bytes: self.max_total_mib.saturating_mul(1 << 20),
            queue: self.queue,
        }
    }
}

/// Model files: loaded at start, registered over the wire, inline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelsSection {
    /// Model files or directories of them, loaded at start.
    pub files: Vec<std::path::PathBuf>,
    /// Clients may register and remove models.
    pub allow_register: bool,
    /// Creates may carry a model text.
    pub allow_inline: bool,
    /// Most models registered at once.
    pub max_registered: usize,
    /// Largest model text over the wire, bytes.
    pub max_text_bytes: usize,
}

/// The zenoh session's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohSection {
    /// "peer" or "client".
    pub mode: String,
    /// Listen endpoints.
    pub listen: Vec<String>,
    /// Connect endpoints.
    pub connect: Vec<String>,
    /// A zenoh JSON5 file applied first ("" for none).
    pub config_file: String,
    /// Link lease in ms.
    pub lease_ms: u64,
    /// Forward everything received as droppable (a stalled peer never blocks).
    pub never_block: bool,
}

/// Limits, each with the error a client gets when it hits it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Most sessions (too_many_sessions).
    pub max_sessions: usize,
    /// Largest payload (payload_too_large).
    pub max_payload_bytes: usize,
    /// Fastest state rate per session (rate_limited).
    pub max_state_rate_hz: f64,
    /// Smallest lease a session may ask for.
    pub min_lease_ms: u32,
    /// Largest lease a session may ask for.
    pub max_lease_ms: u32,
    /// Lease when a session asks for none.
    pub default_lease_ms: u32,
    /// Most sessions one client id may hold (too_many_sessions).
    pub max_sessions_per_client: usize,
    /// Most sessions one tenant (`{ns}/srv/{id}/create/{tenant}`) may hold.
    pub max_sessions_per_tenant: usize,
    /// Most full status replies to a wildcard status query.
    pub max_status_replies: usize,
    /// `unknown_session` errors per second for states of sessions not hosted,
    /// over all ids.
    pub unknown_session_errors_per_s: f64,
    /// Error samples per code per session at most this often, ms (0: all).
    pub error_interval_ms: u32,
    /// Batch channels answered at once.
    pub max_batch_channels: usize,
}

/// The compute and memory budget: what a session may cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Budget {
    /// A step is interrupted after this long (error `timeout`), ms.
    pub step_deadline_ms: f64,
    /// Admission: the estimated worst step must fit this, ms (over_budget).
    pub max_step_estimate_ms: f64,
    /// Admission: one session's controller memory, MiB (over_budget).
    pub max_session_memory_mib: f64,
    /// Admission: all sessions' controller memory, MiB (over_budget).
    pub max_total_memory_mib: f64,
    /// States per sample time a session may send (rate_limited), as a
    /// multiple of 1 / sample_time; capped by limits.max_state_rate_hz.
    pub state_rate_per_sample: f64,
}

/// The timing contract.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// Raise t_calc above the measured latency.
    pub adapt_t_calc: bool,
    /// Network allowance added to the measured latency, in ms.
    pub network_allowance_ms: f64,
}

impl Default for ServerConfig {
    fn default() -> Self {
        json5::from_str(DEFAULTS).expect("the embedded sacd.json5 parses")
    }
}

/// Merges `overlay` into `base` key by key (objects recursively).
fn merge(base: &mut serde_json::Value, overlay: serde_json::Value) {
    match (base, overlay) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

impl ServerConfig {
    /// The defaults with `text` (JSON5, any subset of fields) applied over them.
    pub fn from_json5(text: &str) -> Result<Self> {
        let mut base: serde_json::Value = json5::from_str(DEFAULTS).context("embedded defaults")?;
        let overlay: serde_json::Value = json5::from_str(text).context("config is not valid JSON5")?;
        merge(&mut base, overlay);
        let cfg: ServerConfig = serde_json::from_value(base).context("config has an unknown or mistyped field")?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The defaults with the file at `path` applied over them.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        Self::from_json5(&text).with_context(|| format!("in {}", path.display()))
    }

    /// Checks ranges and names.
    pub fn validate(&self) -> Result<()> {
        sac_proto::keys::validate_ns(&self.namespace).map_err(|e| anyhow::anyhow!("namespace: {e}"))?;
        if !self.id.is_empty() {
            sac_proto::keys::validate_id(&self.id).map_err(|e| anyhow::anyhow!("id: {e}"))?;
        }
        if !matches!(self.zenoh.mode.as_str(), "peer" | "client" | "router") {
            bail!(
                "zenoh.mode must be \"peer\", \"client\" or \"router\", got {:?}",
                self.zenoh.mode
            );
        }
        if self.compute_inline_us > MAX_INLINE_US {
            bail!(
                "compute_inline_us must be at most {MAX_INLINE_US}: a longer step on the thread that receives the states would hold up every session's"
            );
        }
        let l = &self.limits;
        if l.max_sessions == 0 {
            bail!("limits.max_sessions must be at least 1");
        }
        if l.max_payload_bytes < 64 {
            bail!("limits.max_payload_bytes must be at least 64");
        }
        if l.max_state_rate_hz.is_nan() || l.max_state_rate_hz <= 0.0 {
            bail!("limits.max_state_rate_hz must be positive");
        }
        if !(l.min_lease_ms <= l.default_lease_ms && l.default_lease_ms <= l.max_lease_ms && l.min_lease_ms > 0) {
            bail!("limits: need 0 < min_lease_ms <= default_lease_ms <= max_lease_ms");
        }
        if l.max_sessions_per_client == 0 {
            bail!("limits.max_sessions_per_client must be at least 1");
        }
        if l.max_batch_channels == 0 {
            bail!("limits.max_batch_channels must be at least 1");
        }
        if l.max_sessions_per_tenant == 0 {
            bail!("limits.max_sessions_per_tenant must be at least 1");
        }
        if l.unknown_session_errors_per_s.is_nan() || l.unknown_session_errors_per_s <= 0.0 {
            bail!("limits.unknown_session_errors_per_s must be positive");
        }
        let b = &self.budget;
        for (name, v) in [
            ("budget.step_deadline_ms", b.step_deadline_ms),
            ("budget.max_step_estimate_ms", b.max_step_estimate_ms),
            ("budget.max_session_memory_mib", b.max_session_memory_mib),
            ("budget.max_total_memory_mib", b.max_total_memory_mib),
            ("budget.state_rate_per_sample", b.state_rate_per_sample),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{name} must be a positive number, got {v}");
            }
        }
        if self.models.max_text_bytes == 0 || self.models.max_text_bytes > sac_modelfile::compile::MAX_FILE_BYTES {
            bail!(
                "models.max_text_bytes must be 1 to {} (a model file's limit)",
                sac_modelfile::compile::MAX_FILE_BYTES
            );
        }
        if self.timing.network_allowance_ms.is_nan() || self.timing.network_allowance_ms < 0.0 {
            bail!("timing.network_allowance_ms must be >= 0");
        }
        if self.zenoh.lease_ms < 100 {
            bail!("zenoh.lease_ms must be at least 100");
        }
        let r = &self.record;
        if r.max_file_mib == 0 || r.max_session_mib == 0 || r.max_total_mib == 0 || r.queue == 0 {
            bail!("record.max_file_mib, max_session_mib, max_total_mib and queue must be at least 1");
        }
        Ok(())
    }

    /// The server id, generated when not configured.
    pub fn server_id(&self) -> String {
        if !self.id.is_empty() {
            return self.id.clone();
        }
        let host = std::fs::read_to_string("/etc/hostname").unwrap_or_default();
        let host: String = host
            .trim()
            .chars()
            .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
            .take(32)
            .collect();
        let host = if host.is_empty() { "host".to_string() } else { host };
        format!("sacd-{host}-{}", std::process::id())
    }

    /// The zenoh configuration this server opens its session with.
    pub fn zenoh_config(&self) -> Result<zenoh::Config> {
        let z = &self.zenoh;
        let mut c = if z.config_file.is_empty() {
            zenoh::Config::default()
        } else {
            zenoh::Config::from_file(&z.config_file)
                .map_err(|e| anyhow::anyhow!("zenoh config {}: {e}", z.config_file))?
        };
        let set = |c: &mut zenoh::Config, k: &str, v: String| {
            c.insert_json5(k, &v)
                .map_err(|e| anyhow::anyhow!("zenoh config {k} = {v}: {e}"))
        };
        set(&mut c, "mode", serde_json::to_string(&z.mode)?)?;
        // A client reaches everything through its routers and listens on
        // nothing (so several daemons behind one router share a host).
        let listen: &[String] = if z.mode == "client" { &[] } else { &z.listen };
        let file = !z.config_file.is_empty();
        // With a file, an empty list keeps the file's endpoints (as in the SDK).
        if !file || !listen.is_empty() || z.mode == "client" {
            set(&mut c, "listen/endpoints", serde_json::to_string(listen)?)?;
        }
        if !file || !z.connect.is_empty() {
            set(&mut c, "connect/endpoints", serde_json::to_string(&z.connect)?)?;
        }
        if !file {
            set(&mut c, "scouting/multicast/enabled", "false".into())?;
        }
        if z.mode == "client" {
            // A daemon behind a router waits for it (and survives its restarts)
            // instead of exiting when it is not up yet.
            set(&mut c, "connect/timeout_ms", "-1".into())?;
            set(&mut c, "connect/exit_on_failure", "false".into())?;
        }
        set(&mut c, "transport/link/tx/lease", z.lease_ms.to_string())?;
        // Stamp actions with HLC timestamps (the wire promises a server timestamp).
        set(&mut c, "timestamping/enabled", "true".into())?;
        // Many sessions publish at once: give the action priority room for a
        // burst (zenoh's default is 2 batches) and wait a little before dropping.
        // Actions are droppable so a stalled client cannot block a compute thread.
        set(&mut c, "transport/link/tx/queue/size/real_time", "16".into())?;
        set(&mut c, "transport/link/tx/queue/size/data", "16".into())?;
        set(
            &mut c,
            "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
            "20000".into(),
        )?;
        // Nothing this daemon receives may exceed the protocol's largest message
        // (zenoh would otherwise reassemble up to 1 GiB before any check).
        set(
            &mut c,
            "transport/link/rx/max_message_size",
            sac_proto::ZENOH_RX_LIMIT_DAEMON.to_string(),
        )?;
        // Everything this daemon receives is forwarded as droppable, whatever its
        // sender asked: a client that stops reading (SIGSTOP, a full
        // subscriber) must never block the daemon's routing of others' samples
        // or its replies (a reply inherits its query's congestion control).
        if z.never_block {
            set(&mut c, "qos/network", NEVER_BLOCK_QOS.into())?;
        }
        // Whatever still blocks (declarations, liveliness) gives a stalled peer
        // one second, not zenoh's five, before its link is closed.
        set(
            &mut c,
            "transport/link/tx/queue/congestion_control/block/wait_before_close",
            "1000000".into(),
        )?;
        // Reconnect to a restarted router quickly instead of backing off to 4 s.
        set(
            &mut c,
            "connect/retry",
            "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into(),
        )?;
        refuse_downgrade(&c, &z.config_file)?;
        Ok(c)
    }
}

/// A configuration that sets up TLS (a root CA or a certificate) must use
/// only encrypted endpoints: a plain `tcp/` one, e.g. from a mesh config's
/// `connect` laid over a secure zenoh file, would silently serve clients
/// without certificates, or wait for a router that is not there.
fn refuse_downgrade(c: &zenoh::Config, file: &str) -> Result<()> {
    let tls = [
        "transport/link/tls/root_ca_certificate",
        "transport/link/tls/connect_certificate",
        "transport/link/tls/listen_certificate",
    ]
    .iter()
    .any(|k| c.get_json(k).is_ok_and(|v| v != "null" && v != "\"\""));
    if !tls {
        return Ok(());
    }
    for key in ["connect/endpoints", "listen/endpoints"] {
        let eps: Vec<String> = c
            .get_json(key)
            .ok()
            .and_then(|v| serde_json::from_str(&v).ok())
            .unwrap_or_default();
        if let Some(ep) = eps.iter().find(|e| !(e.starts_with("tls/") || e.starts_with("quic/"))) {
            bail!(
                "refusing to start: the zenoh config {file:?} sets up TLS, but {key} has the plain endpoint {ep:?}; \
                 give the secured endpoint (e.g. --connect tls/localhost:7448) instead of downgrading"
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_parse_and_validate() {
        let c = ServerConfig::default();
        c.validate().unwrap();
        assert_eq!(c.namespace, "sac");
        assert_eq!(c.zenoh.listen, vec!["tcp/127.0.0.1:7447".to_string()]);
        c.zenoh_config().unwrap();
    }

    #[test]
    fn an_inline_step_budget_past_a_millisecond_is_refused() {
        let c = ServerConfig::from_json5("{ compute_inline_us: 1000 }").unwrap();
        c.validate().unwrap();
        let e = ServerConfig::from_json5("{ compute_inline_us: 1001 }")
            .unwrap_err()
            .to_string();
        assert!(e.contains("compute_inline_us must be at most 1000"), "{e}");
    }

    #[test]
    fn a_file_overrides_a_subset() {
        let c = ServerConfig::from_json5("{ namespace: 'lab', limits: { max_sessions: 3 } }").unwrap();
        assert_eq!(c.namespace, "lab");
        assert_eq!(c.limits.max_sessions, 3);
        assert_eq!(c.limits.max_payload_bytes, 65536);
    }

    #[test]
    fn a_tls_config_with_a_plain_endpoint_is_refused() {
        let dir = std::env::temp_dir().join(format!("sacd-tls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("z.json5");
        std::fs::write(
            &file,
            r#"{ mode: "client", connect: { endpoints: ["tls/localhost:7448"] },
                 transport: { link: { tls: { root_ca_certificate: "ca.pem" } } } }"#,
        )
        .unwrap();
        let f = file.display().to_string();
        // The file's own endpoint: fine.
        let ok = ServerConfig::from_json5(&format!("{{ zenoh: {{ mode: 'client', config_file: '{f}' }} }}")).unwrap();
        ok.zenoh_config().unwrap();
        // A mesh config's plain connect laid over it: refused, saying why.
        let bad = ServerConfig::from_json5(&format!(
            "{{ zenoh: {{ mode: 'client', config_file: '{f}', connect: ['tcp/127.0.0.1:7447'] }} }}"
        ))
        .unwrap();
        let e = bad.zenoh_config().unwrap_err().to_string();
        assert!(e.contains("plain endpoint") && e.contains("tcp/127.0.0.1:7447"), "{e}");
        // Without TLS, plain endpoints are the default.
        ServerConfig::default().zenoh_config().unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn unknown_fields_and_bad_values_are_errors() {
        assert!(ServerConfig::from_json5("{ limitz: {} }").is_err());
        assert!(ServerConfig::from_json5("{ limits: { max_sessions: 0 } }").is_err());
        assert!(ServerConfig::from_json5("{ namespace: 'a/*' }").is_err());
        assert!(ServerConfig::from_json5("{ zenoh: { mode: 'satellite' } }").is_err());
    }
}
