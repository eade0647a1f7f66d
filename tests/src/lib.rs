//! # sac-e2e: the test kit for end-to-end tests
//!
//! Tests start the real `sacd` binary (and routers, plants) as child processes
//! on loopback, each on its own port and namespace so tests run in parallel
//! without seeing each other, and talk to them from a separate Zenoh session.
//! Every child is killed by PID when its handle drops; every wait has a deadline.

#![deny(missing_docs)]

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// Bounds every await in a test.
#[macro_export]
macro_rules! within {
    ($secs:expr, $fut:expr) => {
        tokio::time::timeout(std::time::Duration::from_secs_f64($secs as f64), $fut)
            .await
            .unwrap_or_else(|_| panic!("timed out after {} s: {}", $secs, stringify!($fut)))
    };
}

/// Polls `probe` until it yields a value — at once, then every 20 ms — for at
/// most `secs` (a probe still running at the deadline is dropped): `None`
/// when the deadline came first. Tests wait for a condition with this
/// instead of sleeping a fixed time and hoping it holds by then; to show that
/// something does *not* happen, wait for a later event that would come after
/// it, then look.
#[must_use = "a wait that timed out must fail the test"]
pub async fn wait_until<T>(secs: f64, mut probe: impl AsyncFnMut() -> Option<T>) -> Option<T> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
    loop {
        match tokio::time::timeout_at(deadline, probe()).await {
            Ok(Some(v)) => return Some(v),
            Ok(None) if tokio::time::Instant::now() < deadline => {}
            _ => return None,
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The directory holding the workspace's built binaries (the test's profile).
pub fn bin_dir() -> PathBuf {
    // Test executables live in target/<profile>/deps; binaries one level up.
    // (and the kit's own binaries directly in target/<profile>).
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe.parent().expect("executable dir");
    if dir.file_name().is_some_and(|n| n == "deps") {
        dir.parent().expect("profile dir").to_path_buf()
    } else {
        dir.to_path_buf()
    }
}

/// A workspace binary by name, built by `cargo test --workspace`.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} is not built; run the tests with `cargo test --workspace --release`",
        p.display()
    );
    p
}

/// The `sacd` the kit starts: `$SACD_BIN` when set (a benchmark comparing
/// with a daemon built from another commit, in the same run), else this
/// build's.
pub fn sacd_bin() -> PathBuf {
    if let Some(p) = SACD.get() {
        return p.clone();
    }
    match std::env::var_os("SACD_BIN") {
        Some(p) => PathBuf::from(p),
        None => bin("sacd"),
    }
}

static SACD: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();

/// Starts `path` as `sacd` from now on (a benchmark's `--sacd`).
pub fn use_sacd(path: PathBuf) {
    let _ = SACD.set(path);
}

/// CPUs (a `taskset -c` list) the daemons the kit starts are pinned to
/// (unset: not pinned). See [`pin_daemons`].
static DAEMON_CPUS: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Pins every daemon started after this to `cpus` (a `taskset -c` list such
/// as `"0"`), so a benchmark's figures are per daemon core.
pub fn pin_daemons(cpus: &str) {
    let _ = DAEMON_CPUS.set(cpus.to_string());
}

/// `cmd` (a daemon) run under `taskset -c <cpus>` when daemons are pinned,
/// else as is.
pub fn pinned(cmd: Command) -> Command {
    let Some(cpus) = DAEMON_CPUS.get() else {
        return cmd;
    };
    let mut t = Command::new("taskset");
    t.args(["-c", cpus]).arg(cmd.get_program()).args(cmd.get_args());
    if let Some(dir) = cmd.get_current_dir() {
        t.current_dir(dir);
    }
    for (k, v) in cmd.get_envs() {
        match v {
            Some(v) => t.env(k, v),
            None => t.env_remove(k),
        };
    }
    t
}

/// Pins this process (every thread it has and will have) and the processes
/// it starts from now on to `cpus`, with `taskset`; daemons pinned by
/// [`pin_daemons`] go where they are told. Call it before any thread starts.
///
/// # Errors
/// When `taskset` is missing or refuses.
pub fn pin_self(cpus: &str) -> Result<(), String> {
    let pid = std::process::id().to_string();
    let out = Command::new("taskset")
        .args(["-a", "-c", "-p", cpus, &pid])
        .output()
        .map_err(|e| format!("cannot run taskset (util-linux): {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "taskset -c {cpus}: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// A benchmark's process placement, before its runtime starts: start `sacd`
/// (when given) instead of this build's, and with `pin` the daemons on CPU 0
/// and this process (and everything else it starts) on CPU 1.
///
/// # Errors
/// When pinning fails (see [`pin_self`]).
pub fn place(sacd: Option<&Path>, pin: bool) -> Result<(), String> {
    if let Some(p) = sacd {
        use_sacd(p.to_path_buf());
    }
    if pin {
        pin_self("1").map_err(|e| format!("--pin: {e}"))?;
        pin_daemons("0");
    }
    Ok(())
}

/// The machine's load averages over 1, 5 and 15 minutes, from /proc/loadavg.
pub fn load_average() -> String {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let v: Vec<&str> = text.split_whitespace().take(3).collect();
    if v.len() == 3 { v.join(" ") } else { "unknown".into() }
}

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// A free TCP port on 127.0.0.1 (bound, read, released).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

static NEXT: AtomicU32 = AtomicU32::new(0);

/// A namespace no other test or run uses.
pub fn unique_ns(test: &str) -> String {
    let t: String = test
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    format!("t{}-{}-{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed), t)
}

/// A child process killed (by PID) when dropped.
#[derive(Debug)]
pub struct Proc {
    /// The child.
    pub child: Child,
    /// What it is, for messages.
    pub name: String,
    /// Where its stderr goes.
    pub log: PathBuf,
}

impl Proc {
    /// Spawns `cmd`, sending its stdout and stderr to a log file.
    pub fn spawn(name: &str, mut cmd: Command) -> Proc {
        let dir = std::env::temp_dir().join("sac-e2e-logs");
        std::fs::create_dir_all(&dir).expect("log dir");
        let log = dir.join(format!(
            "{name}-{}-{}.log",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let f = std::fs::File::create(&log).expect("log file");
        let child = cmd
            .stdout(Stdio::from(f.try_clone().expect("log")))
            .stderr(Stdio::from(f))
            .stdin(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Proc {
            child,
            name: name.to_string(),
            log,
        }
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends a signal by PID.
    pub fn signal(&self, sig: &str) {
        let _ = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(self.pid().to_string())
            .status();
    }

    /// Waits for the process to exit, up to `secs`.
    pub fn wait_exit(&mut self, secs: f64) -> Option<ExitStatus> {
        let deadline = Instant::now() + Duration::from_secs_f64(secs);
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// Its log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A running `sacd`.
#[derive(Debug)]
pub struct Daemon {
    /// The process.
    pub proc: Proc,
    /// The endpoint it listens on.
    pub endpoint: String,
    /// Its namespace.
    pub ns: String,
    /// Its server id.
    pub id: String,
}

impl Daemon {
    /// Starts `sacd` as a peer on a free loopback port in namespace `ns`, with
    /// extra arguments, and waits until it answers its status query.
    pub async fn start(ns: &str, extra: &[&str]) -> Daemon {
        let port = free_port();
        Self::start_on(ns, &format!("tcp/127.0.0.1:{port}"), extra).await
    }

    /// Starts `sacd` listening on `endpoint`.
    pub async fn start_on(ns: &str, endpoint: &str, extra: &[&str]) -> Daemon {
        let id = format!("srv{}", NEXT.fetch_add(1, Ordering::Relaxed));
        let d = Self::spawn(ns, endpoint, &id, extra);
        d.wait_ready(20.0).await;
        d
    }

    /// Spawns `sacd` without waiting for it.
    pub fn spawn(ns: &str, endpoint: &str, id: &str, extra: &[&str]) -> Daemon {
        let mut cmd = Command::new(sacd_bin());
        cmd.args(["--namespace", ns, "--id", id, "--listen", endpoint])
            .args(extra);
        cmd.env(
            "RUST_LOG",
            std::env::var("SACD_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()),
        );
        Daemon {
            proc: Proc::spawn("sacd", pinned(cmd)),
            endpoint: endpoint.to_string(),
            ns: ns.to_string(),
            id: id.to_string(),
        }
    }

    /// Waits until the daemon answers its status query.
    pub async fn wait_ready(&self, secs: f64) {
        let z = client_session(&self.endpoint).await;
        self.wait_ready_on(&z, secs).await;
        let _ = z.close().await;
    }

    /// Waits until the daemon answers its status query through `z`.
    pub async fn wait_ready_on(&self, z: &zenoh::Session, secs: f64) {
        let key = sac_proto::keys::server_status(&self.ns, &self.id);
        let ready = wait_until(secs, async || {
            let r = z.get(&key).timeout(Duration::from_millis(500)).await.ok()?;
            while let Ok(reply) = r.recv_async().await {
                if reply.result().is_ok() {
                    return Some(());
                }
            }
            None
        })
        .await;
        assert!(
            ready.is_some(),
            "sacd did not become ready; log:\n{}",
            self.proc.log_text()
        );
    }
}

/// A running `sac-router` (a zenoh router) on a free loopback port.
#[derive(Debug)]
pub struct Router {
    /// The process.
    pub proc: Proc,
    /// The endpoint it listens on.
    pub endpoint: String,
}

impl Router {
    /// Starts a router listening on a free port, with extra arguments.
    pub fn start(extra: &[&str]) -> Router {
        Self::start_on(&format!("tcp/127.0.0.1:{}", free_port()), extra)
    }

    /// Starts a router listening on `endpoint` (e.g. again after a kill).
    pub fn start_on(endpoint: &str, extra: &[&str]) -> Router {
        let mut cmd = Command::new(bin("sac-router"));
        cmd.args(["--listen", endpoint]).args(extra);
        cmd.env("RUST_LOG", "warn");
        Self::launch("sac-router", cmd, endpoint)
    }

    /// Spawns `cmd` (a router listening on `endpoint`, a loopback TCP or TLS
    /// locator) and waits until it accepts connections: a client-mode session
    /// opened before that fails at once.
    pub fn launch(name: &str, cmd: Command, endpoint: &str) -> Router {
        let mut router = Router {
            proc: Proc::spawn(name, cmd),
            endpoint: endpoint.to_string(),
        };
        let port = endpoint.rsplit(':').next().unwrap_or_default();
        let addr = format!("127.0.0.1:{port}");
        let deadline = Instant::now() + Duration::from_secs(20);
        while std::net::TcpStream::connect(&addr).is_err() {
            if let Ok(Some(s)) = router.proc.child.try_wait() {
                panic!("{name} exited with {s}:\n{}", router.proc.log_text());
            }
            assert!(Instant::now() < deadline, "{name} did not listen on {endpoint}");
            std::thread::sleep(Duration::from_millis(50));
        }
        router
    }
}

/// The JSON summary `sac-plant --json` prints last (after any log lines) in
/// `log`, its whole output.
pub fn plant_summary(log: &str) -> serde_json::Value {
    let start = if log.starts_with('[') {
        0
    } else {
        log.find("\n[").unwrap_or_else(|| panic!("no JSON summary in:\n{log}")) + 1
    };
    serde_json::from_str(&log[start..]).unwrap_or_else(|e| panic!("{e}:\n{log}"))
}

/// `deploy/<rel>`: the deployment files the tests start processes with.
pub fn deploy_file(rel: &str) -> PathBuf {
    workspace().join("deploy").join(rel)
}

impl Router {
    /// Starts a router with `deploy/zenohd.json5` on a free port.
    pub fn deployed() -> Router {
        Self::deployed_on(&format!("tcp/127.0.0.1:{}", free_port()))
    }

    /// Starts a router with `deploy/zenohd.json5` listening on `endpoint`.
    pub fn deployed_on(endpoint: &str) -> Router {
        let cfg = deploy_file("zenohd.json5").display().to_string();
        Self::start_on(endpoint, &["-c", &cfg])
    }

    /// An SDK configuration reaching namespace `ns` through this router (as a
    /// Zenoh client, so opening fails when the router is unreachable).
    pub fn client_config(&self, ns: &str) -> sac_client::ConnectConfig {
        sac_client::ConnectConfig {
            mode: sac_client::Mode::Client,
            endpoints: vec![self.endpoint.clone()],
            namespace: ns.to_string(),
            ..sac_client::ConnectConfig::default()
        }
    }
}

impl Daemon {
    /// Starts a mesh daemon behind `router` with `deploy/mesh/sacd.json5`.
    pub async fn in_mesh(ns: &str, router: &str) -> Daemon {
        let cfg = deploy_file("mesh/sacd.json5").display().to_string();
        Self::behind(ns, router, &["--config", &cfg]).await
    }

    /// Starts `sacd` in client mode behind `router` and waits until it answers
    /// through it.
    pub async fn behind(ns: &str, router: &str, extra: &[&str]) -> Daemon {
        let mut args = vec!["--mode", "client", "--connect", router];
        args.extend_from_slice(extra);
        Self::start_on(ns, router, &args).await
    }
}

/// A zenoh peer session on loopback that connects to `endpoint` (multicast off,
/// no listener, a short lease so the daemon notices when it goes away).
pub async fn client_session(endpoint: &str) -> zenoh::Session {
    zenoh::open(client_config(endpoint)).await.expect("zenoh session")
}

/// The zenoh configuration of a test client.
pub fn client_config(endpoint: &str) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", "[]".to_string()),
        ("connect/endpoints", format!("[\"{endpoint}\"]")),
        ("scouting/multicast/enabled", "false".to_string()),
        ("transport/link/tx/lease", "1000".to_string()),
        (
            "connect/retry",
            "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}".to_string(),
        ),
    ] {
        c.insert_json5(k, &v).unwrap_or_else(|e| panic!("{k}: {e}"));
    }
    c
}

pub mod help;
pub mod load;
pub mod secure;

/// A bystander plant that tolerates lost actions: it steps a session through
/// the SDK as fast as `pace` allows, waits at most `patience` for each
/// action, and counts what arrived, what did not, and whether the session
/// itself was lost (its server gone, or the session ended). For measuring a
/// mesh under load, where a dropped action is expected and a lost session is
/// the failure.
pub mod bystander {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::time::{Duration, Instant};

    use sac_client::{Client, ClientError, SessionRequest};

    /// What the bystander saw.
    #[derive(Clone, Debug, Default)]
    pub struct Report {
        /// Actions received in time.
        pub answered: usize,
        /// States whose action did not arrive within the patience.
        pub missed: usize,
        /// The session was lost: why.
        pub lost: Option<String>,
        /// Round trips of the answered states, ms, sorted.
        pub rtt_ms: Vec<f64>,
    }

    impl Report {
        /// The p-th percentile (0-100, nearest rank: `sac_proto::stats`) of
        /// the round trips, ms; NaN when none was answered.
        pub fn rtt(&self, p: f64) -> f64 {
            sac_proto::stats::percentile(&self.rtt_ms, p).unwrap_or(f64::NAN)
        }
    }

    /// A running bystander.
    #[derive(Debug)]
    pub struct Bystander {
        stop: Arc<AtomicBool>,
        answered: Arc<AtomicUsize>,
        task: tokio::task::JoinHandle<Report>,
        /// Its session's id.
        pub session: String,
    }

    impl Bystander {
        /// Creates a cart-pendulum-reduced session on `server` through
        /// `client` and starts stepping it.
        pub async fn start(client: &Client, server: &str, pace: Duration, patience: Duration) -> Bystander {
            let s = client
                .create(
                    SessionRequest::new("cart-pendulum-reduced")
                        .preset("paper-1khz")
                        .server(server),
                )
                .await
                .expect("the bystander's session");
            let session = s.id().to_string();
            let stop = Arc::new(AtomicBool::new(false));
            let answered = Arc::new(AtomicUsize::new(0));
            let (flag, count) = (stop.clone(), answered.clone());
            let task = tokio::spawn(async move {
                let mut r = Report::default();
                let mut seq = 1u64;
                while !flag.load(Ordering::Relaxed) {
                    let sent = Instant::now();
                    match s.step(seq, seq as f64 * 1e-3, &[3.0, 0.0], 0, patience).await {
                        Ok(_) => {
                            r.answered += 1;
                            count.fetch_add(1, Ordering::Relaxed);
                            r.rtt_ms.push(sent.elapsed().as_secs_f64() * 1e3);
                        }
                        Err(ClientError::Timeout { .. }) => r.missed += 1,
                        Err(e) => {
                            r.lost = Some(e.to_string());
                            break;
                        }
                    }
                    seq += 1;
                    tokio::time::sleep(pace).await;
                }
                sac_proto::stats::sort(&mut r.rtt_ms);
                r
            });
            Bystander {
                stop,
                answered,
                task,
                session,
            }
        }

        /// Actions received so far.
        pub fn answered(&self) -> usize {
            self.answered.load(Ordering::Relaxed)
        }

        /// Stops it and returns what it saw.
        pub async fn finish(self) -> Report {
            self.stop.store(true, Ordering::Relaxed);
            self.task.await.expect("bystander task")
        }
    }
}

/// Speaking the wire directly (no SDK), as a client in another language would.
pub mod raw {
    use std::time::Duration;

    use sac_proto::codec::{self, Format};
    use sac_proto::{ControlReply, ControlRequest, CreateRequest, ErrorReply, Param, SessionInfo, StateMsg, keys};
    use zenoh::bytes::Encoding;
    use zenoh::handlers::FifoChannelHandler;
    use zenoh::pubsub::Subscriber;
    use zenoh::sample::Sample;

    /// A raw client: a zenoh session and a namespace. It remembers the owner
    /// capability (session key) of every session it created and tags states
    /// and control requests for that session with it (the `_as` variants
    /// choose: a 64-hex-digit key tags, anything else is attached as it is).
    #[derive(Debug, Clone)]
    pub struct Raw {
        /// The session.
        pub z: zenoh::Session,
        /// The namespace.
        pub ns: String,
        /// Creates go to `{ns}/srv/{id}/create/{tenant}` when set.
        pub tenant: Option<String>,
        owners: std::sync::Arc<std::sync::Mutex<std::collections::HashMap<String, String>>>,
    }

    /// What a sample or query for `key` carrying `payload` attaches when told
    /// `owner`: the tag under that session key (docs/protocol.md 4.6) when it
    /// is one, else its bytes as they are (to test garbage).
    pub fn attachment_for(owner: &str, key: &str, payload: &[u8]) -> Vec<u8> {
        match sac_proto::auth::SessionKey::from_hex(owner) {
            Ok(k) => k.signer(key).tag(payload).to_vec(),
            Err(_) => owner.as_bytes().to_vec(),
        }
    }

    /// A reply: the decoded payload or the server's error.
    pub type Reply<T> = Result<T, ErrorReply>;

    /// A subscriber with a FIFO handler.
    pub type Sub = Subscriber<FifoChannelHandler<Sample>>;

    impl Raw {
        /// Connects to `endpoint`.
        pub async fn connect(endpoint: &str, ns: &str) -> Raw {
            Self::with_session(crate::client_session(endpoint).await, ns)
        }

        /// Speaks through an open session (a secured one, say).
        pub fn with_session(z: zenoh::Session, ns: &str) -> Raw {
            Raw {
                z,
                ns: ns.to_string(),
                tenant: None,
                owners: Default::default(),
            }
        }

        /// The same client creating on behalf of `tenant`.
        pub fn as_tenant(mut self, tenant: &str) -> Raw {
            self.tenant = Some(tenant.to_string());
            self
        }

        /// A get with an optional JSON payload; the first reply, decoded.
        pub async fn get<T: serde::de::DeserializeOwned>(
            &self,
            key: &str,
            payload: Option<Vec<u8>>,
        ) -> Option<Reply<T>> {
            self.get_as(key, payload, None).await
        }

        /// A get with an optional payload and attachment.
        pub async fn get_as<T: serde::de::DeserializeOwned>(
            &self,
            key: &str,
            payload: Option<Vec<u8>>,
            attachment: Option<&str>,
        ) -> Option<Reply<T>> {
            let mut g = self.z.get(key).timeout(Duration::from_secs(5));
            let payload_bytes = payload.clone();
            if let Some(p) = payload {
                g = g.payload(p).encoding(Encoding::APPLICATION_JSON);
            }
            if let Some(a) = attachment {
                g = g.attachment(attachment_for(a, key, payload_bytes.as_deref().unwrap_or(&[])));
            }
            let replies = g.await.expect("get");
            let reply = replies.recv_async().await.ok()?;
            Some(match reply.result() {
                Ok(s) => Ok(codec::decode(&s.payload().to_bytes(), Format::Json).expect("reply decodes")),
                Err(e) => Err(codec::decode(&e.payload().to_bytes(), Format::Json).expect("error decodes")),
            })
        }

        /// Every reply to a get without payload, decoded.
        pub async fn get_all<T: serde::de::DeserializeOwned>(&self, key: &str) -> Vec<T> {
            let replies = self.z.get(key).timeout(Duration::from_secs(3)).await.expect("get");
            let mut out = vec![];
            while let Ok(r) = replies.recv_async().await {
                if let Ok(s) = r.result() {
                    out.push(codec::decode(&s.payload().to_bytes(), Format::Json).expect("reply decodes"));
                }
            }
            out
        }

        /// Creates a session on `server`.
        pub async fn create(
            &self,
            server: &str,
            model: &str,
            preset: Option<&str>,
            overrides: Vec<Param>,
        ) -> Reply<SessionInfo> {
            let req = CreateRequest {
                preset: preset.map(Into::into),
                overrides,
                ..CreateRequest::new(model)
            };
            self.create_with(server, &req).await
        }

        /// Creates a session from a full request.
        pub async fn create_with(&self, server: &str, req: &CreateRequest) -> Reply<SessionInfo> {
            let payload = codec::encode(req, Format::Json);
            let r: Reply<SessionInfo> = self
                .get(
                    &match &self.tenant {
                        Some(t) => keys::create_as(&self.ns, server, t),
                        None => keys::create(&self.ns, server),
                    },
                    Some(payload),
                )
                .await
                .expect("the server replies to a create");
            if let Ok(info) = &r {
                self.owners
                    .lock()
                    .unwrap()
                    .insert(info.session.clone(), info.owner.clone());
            }
            r
        }

        /// The owner capability of a session this client created.
        pub fn owner(&self, session: &str) -> Option<String> {
            self.owners.lock().unwrap().get(session).cloned()
        }

        /// Sends a control request (with the session's owner capability, when known).
        pub async fn control(&self, session: &str, req: &ControlRequest) -> Option<Reply<ControlReply>> {
            let owner = self.owner(session);
            self.control_as(session, req, owner.as_deref()).await
        }

        /// Sends a control request with the given attachment (or none).
        pub async fn control_as(
            &self,
            session: &str,
            req: &ControlRequest,
            owner: Option<&str>,
        ) -> Option<Reply<ControlReply>> {
            self.get_as(
                &keys::control(&self.ns, session),
                Some(codec::encode(req, Format::Json)),
                owner,
            )
            .await
        }

        /// Subscribes to a key with a FIFO handler.
        pub async fn subscribe(&self, key: &str) -> Subscriber<FifoChannelHandler<Sample>> {
            self.z.declare_subscriber(key.to_string()).await.expect("subscriber")
        }

        /// Puts raw bytes with an encoding (on a state key of a session this
        /// client created, with its owner capability attached).
        pub async fn put_raw(&self, key: &str, bytes: Vec<u8>, encoding: &str) {
            let owner = keys::session_of_state_key(&self.ns, key).and_then(|s| self.owner(s));
            self.put_raw_as(key, bytes, encoding, owner.as_deref()).await;
        }

        /// Puts raw bytes with an encoding and the given attachment (or none).
        pub async fn put_raw_as(&self, key: &str, bytes: Vec<u8>, encoding: &str, owner: Option<&str>) {
            let tag = owner.map(|a| attachment_for(a, key, &bytes));
            let mut p = self.z.put(key, bytes).encoding(encoding.to_string());
            if let Some(t) = tag {
                p = p.attachment(t);
            }
            p.await.expect("put");
        }

        /// Puts a state in bincode.
        pub async fn put_state(&self, session: &str, s: &StateMsg) {
            self.put_raw(
                &keys::state(&self.ns, session),
                codec::encode(s, Format::Bincode),
                codec::BINCODE_ENCODING,
            )
            .await;
        }

        /// Puts a state in bincode with the given attachment (or none).
        pub async fn put_state_as(&self, session: &str, s: &StateMsg, owner: Option<&str>) {
            self.put_raw_as(
                &keys::state(&self.ns, session),
                codec::encode(s, Format::Bincode),
                codec::BINCODE_ENCODING,
                owner,
            )
            .await;
        }
    }
}

/// A healthy session running beside a test's misbehaviour: it drives a
/// cp-1khz session in lockstep and checks every action against an in-process
/// controller fed the same states, until stopped.
pub mod healthy {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;

    use sac_core::{DynOutcome, ScheduleOf};
    use sac_proto::{ActionMsg, Param, StateMsg, Value, codec};

    use crate::raw::Raw;

    /// A running healthy session.
    #[derive(Debug)]
    pub struct Healthy {
        stop: Arc<AtomicBool>,
        steps: Arc<std::sync::atomic::AtomicUsize>,
        task: tokio::task::JoinHandle<Result<Report, String>>,
        /// The session it drives.
        pub session: String,
    }

    /// What a healthy session saw.
    #[derive(Clone, Debug, Default)]
    pub struct Report {
        /// Actions verified bit for bit against the in-process controller.
        pub verified: usize,
        /// Samples on its action key without the server's tag (dropped).
        pub forged: usize,
        /// State-to-action round trips, ms, sorted.
        pub rtt_ms: Vec<f64>,
        /// The server's own time for each step (the action's `compute_us`),
        /// µs, sorted: the step's cost inside the daemon under its load.
        pub compute_us: Vec<f64>,
    }

    impl Report {
        /// One line for a benchmark's output: what was verified, the round trips.
        pub fn summary(&self) -> String {
            let step = |p| sac_proto::stats::percentile(&self.compute_us, p).unwrap_or(0.0);
            format!(
                "{} actions verified bit for bit against in-process, round trip p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; its step in the server p50 {:.0} us, p99 {:.0} us",
                self.verified,
                self.rtt(50.0),
                self.rtt(99.0),
                self.rtt(100.0),
                step(50.0),
                step(99.0)
            )
        }

        /// The p-th percentile (0-100, nearest rank: `sac_proto::stats`) of
        /// the round trips, ms; 0 when there were none.
        pub fn rtt(&self, p: f64) -> f64 {
            sac_proto::stats::percentile(&self.rtt_ms, p).unwrap_or(0.0)
        }
    }

    /// Whether the server's action `a` is, bit for bit, the one an
    /// in-process controller fed the same states committed (`out`): the same
    /// τ and u, or no action where it committed none.
    pub fn same_action(a: &ActionMsg, out: &DynOutcome) -> bool {
        if out.has_applied {
            a.tau.to_bits() == out.applied.tau.to_bits()
                && a.u.len() == out.applied.u.len()
                && a.u.iter().zip(&out.applied.u).all(|(r, l)| r.to_bits() == l.to_bits())
        } else {
            a.u.is_empty()
        }
    }

    impl Healthy {
        /// Starts it on `server`, pacing steps at least `pace` apart.
        pub async fn start(endpoint: &str, ns: &str, server: &str, pace: Duration) -> Healthy {
            Self::start_with(Raw::connect(endpoint, ns).await, server, pace).await
        }

        /// Like [`Healthy::start`], through a client of the caller's (a
        /// secured session, say).
        pub async fn start_with(raw: Raw, server: &str, pace: Duration) -> Healthy {
            let (entry, preset) = sac_models::resolve("cart-pendulum-reduced", Some("paper-1khz"), &[]).unwrap();
            let over = vec![Param {
                key: "server.adapt_t_calc".into(),
                value: Value::Bool(false),
            }];
            let info = raw
                .create(server, "cart-pendulum-reduced", Some("paper-1khz"), over)
                .await
                .expect("healthy session");
            let actions = raw.subscribe(&info.keys.action).await;
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            let steps = Arc::new(std::sync::atomic::AtomicUsize::new(0));
            let done = steps.clone();
            let session = info.session.clone();
            let signer = sac_proto::auth::SessionKey::from_hex(&info.owner)
                .unwrap()
                .signer(&info.keys.action);
            let task = tokio::spawn(async move {
                let mut report = Report::default();
                let mut local = entry.controller(&preset).unwrap();
                let mut plant = entry.plant(&preset, &Default::default()).unwrap();
                let ts = preset.sac.sample_time;
                let mut out = DynOutcome::default();
                let mut k = 0u64;
                while !flag.load(Ordering::Relaxed) {
                    let t = k as f64 * ts;
                    let x = plant.state().to_vec();
                    let sent = std::time::Instant::now();
                    raw.put_state(
                        &info.session,
                        &StateMsg {
                            seq: k + 1,
                            t,
                            x: x.clone(),
                            q: 0,
                        },
                    )
                    .await;
                    local.step(t, &x, 0, &mut out).unwrap();
                    let sample = loop {
                        let s = tokio::time::timeout(Duration::from_secs(5), actions.recv_async())
                            .await
                            .map_err(|_| format!("healthy session: no action for step {k} within 5 s"))?
                            .map_err(|e| e.to_string())?;
                        let tag = s.attachment().map(|a| a.to_bytes());
                        if signer.verify(&s.payload().to_bytes(), tag.as_deref()) {
                            break s;
                        }
                        report.forged += 1; // not the server's: a client drops it
                    };
                    report.rtt_ms.push(sent.elapsed().as_secs_f64() * 1e3);
                    let a: ActionMsg = codec::decode(&sample.payload().to_bytes(), codec::Format::Bincode)
                        .map_err(|e| e.to_string())?;
                    if a.seq != k + 1 {
                        return Err(format!(
                            "healthy session: action answers seq {} instead of {}",
                            a.seq,
                            k + 1
                        ));
                    }
                    if !same_action(&a, &out) {
                        return Err(format!("healthy session: wrong action at step {k}"));
                    }
                    report.compute_us.push(f64::from(a.compute_us));
                    plant
                        .advance((k + 1) as f64 * ts, &ScheduleOf(&*local))
                        .map_err(|e| e.to_string())?;
                    k += 1;
                    done.store(k as usize, Ordering::Relaxed);
                    tokio::time::sleep(pace).await;
                }
                report.verified = k as usize;
                sac_proto::stats::sort(&mut report.rtt_ms);
                sac_proto::stats::sort(&mut report.compute_us);
                Ok(report)
            });
            Healthy {
                stop,
                steps,
                task,
                session,
            }
        }

        /// Whether it has already stopped on its own (a missing or wrong action).
        pub fn failed(&self) -> bool {
            self.task.is_finished()
        }

        /// Actions verified so far.
        pub fn progress(&self) -> usize {
            self.steps.load(Ordering::Relaxed)
        }

        /// Stops it and returns what it saw, or why it stopped on its own.
        pub async fn finish_result(self) -> Result<Report, String> {
            self.stop.store(true, Ordering::Relaxed);
            self.task.await.map_err(|e| e.to_string())?
        }

        /// Stops it and returns how many actions it verified; panics if any was wrong.
        pub async fn finish(self) -> usize {
            self.finish_report().await.verified
        }

        /// Stops it and returns what it saw; panics if any action was wrong
        /// or missing.
        pub async fn finish_report(self) -> Report {
            self.stop.store(true, Ordering::Relaxed);
            match self.task.await.expect("healthy task") {
                Ok(r) => r,
                Err(e) => panic!("{e}"),
            }
        }
    }
}
