//! Mutual TLS and access control for tests: a private CA made per test, the
//! deployment's own configs (`deploy/secure/`), and processes started in the
//! certificate folder (Zenoh resolves TLS paths against the working directory).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::Ordering;

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};

use crate::{Daemon, NEXT, Proc, Router, bin, free_port, workspace};

/// The encrypted links the secured mesh can run on (both mutual TLS, the
/// same certificates and ACL; `deploy/README.md` says why QUIC is the default).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transport {
    /// Zenoh's TLS-over-TCP link (`tls/`).
    Tls,
    /// Zenoh's QUIC link (`quic/`, TLS 1.3 inside QUIC over UDP).
    Quic,
}

impl Transport {
    /// The locator scheme.
    pub fn scheme(self) -> &'static str {
        match self {
            Transport::Tls => "tls",
            Transport::Quic => "quic",
        }
    }
}

/// The identities of `deploy/secure/router.json5` (a certificate's CN is its
/// identity): the roles, and the two plants it is generated for.
pub const IDENTITIES: [&str; 6] = ["router", "sacd", "operator", "modeler", "plant-1", "plant-2"];

/// A plant with a good certificate that `router.json5` does not name (one
/// revoked by regenerating the rules without it).
pub const REVOKED: &str = "plant-3";

/// A private PKI in a temporary folder, laid out as `make-certs.sh` lays it
/// out: `ca/ca.pem`, and a folder per identity in [`IDENTITIES`] (and
/// [`REVOKED`]) holding `ca.pem`, `cert.pem` and `key.pem`; plus `rogue/`, a
/// `plant-1` certificate signed by a different CA.
#[derive(Debug)]
pub struct Pki {
    /// The folder.
    pub dir: PathBuf,
}

fn ca(name: &str) -> (Issuer<'static, KeyPair>, String) {
    let key = KeyPair::generate().expect("CA key");
    let mut p = CertificateParams::new(Vec::<String>::new()).expect("CA params");
    p.distinguished_name.push(DnType::CommonName, name);
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let pem = p.self_signed(&key).expect("CA certificate").pem();
    (Issuer::new(p, key), pem)
}

fn leaf(issuer: &Issuer<'_, KeyPair>, ca_pem: &str, cn: &str, dir: &Path) {
    let sans = if cn == "router" {
        vec!["localhost".to_string(), "127.0.0.1".to_string()]
    } else {
        Vec::new()
    };
    let mut p = CertificateParams::new(sans).expect("leaf params");
    p.distinguished_name.push(DnType::CommonName, cn);
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
    let key = KeyPair::generate().expect("leaf key");
    let cert = p.signed_by(&key, issuer).expect("leaf certificate");
    std::fs::create_dir_all(dir).expect("identity dir");
    std::fs::write(dir.join("ca.pem"), ca_pem).expect("write CA");
    std::fs::write(dir.join("cert.pem"), cert.pem()).expect("write certificate");
    std::fs::write(dir.join("key.pem"), key.serialize_pem()).expect("write key");
}

impl Pki {
    /// Makes a fresh CA and the identities' certificates.
    pub fn make() -> Pki {
        let dir = std::env::temp_dir().join(format!(
            "sac-e2e-pki-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(dir.join("ca")).expect("pki dir");
        let (issuer, pem) = ca("sac-test-ca");
        std::fs::write(dir.join("ca/ca.pem"), &pem).expect("write CA");
        for id in IDENTITIES.iter().chain([&REVOKED]) {
            leaf(&issuer, &pem, id, &dir.join(id));
        }
        // The rogue trusts the real router (it only lacks a good certificate).
        let (other, _) = ca("someone-else");
        leaf(&other, &pem, "plant-1", &dir.join("rogue"));
        Pki { dir }
    }

    /// Wraps a folder made by `deploy/secure/make-certs.sh`.
    pub fn at(dir: &Path) -> Pki {
        Pki { dir: dir.to_path_buf() }
    }

    /// `deploy/secure/<file>`.
    pub fn deploy_file(file: &str) -> PathBuf {
        workspace().join("deploy/secure").join(file)
    }

    /// The folder of an identity (or `rogue`): where its processes run.
    pub fn folder(&self, identity: &str) -> PathBuf {
        self.dir.join(identity)
    }

    /// The deployment's Zenoh file for `identity` (`zenoh-sacd.json5` for
    /// sacd, else `zenoh-client.json5`).
    pub fn zenoh_file(identity: &str) -> PathBuf {
        Self::deploy_file(if identity == "sacd" {
            "zenoh-sacd.json5"
        } else {
            "zenoh-client.json5"
        })
    }

    /// The deployment's Zenoh file for `identity` with its certificate paths
    /// made absolute in that identity's folder (for sessions in the test
    /// process, whose working directory is not the folder), written there.
    pub fn config_for(&self, identity: &str) -> PathBuf {
        let folder = self.folder(identity);
        let mut text = std::fs::read_to_string(Self::zenoh_file(identity)).expect("deploy config");
        for f in ["ca.pem", "cert.pem", "key.pem"] {
            text = text.replace(&format!("\"{f}\""), &format!("\"{}\"", path_str(&folder.join(f))));
        }
        let out = folder.join("zenoh-abs.json5");
        std::fs::write(&out, text).expect("write config");
        out
    }

    /// A plant configuration presenting the rogue `plant-1` certificate
    /// (signed by another CA).
    pub fn rogue_config(&self) -> PathBuf {
        self.config_for("rogue")
    }

    /// A plant configuration that verifies the router but presents no
    /// certificate of its own.
    pub fn no_cert_config(&self) -> PathBuf {
        let p = self.config_for("plant-1");
        let text = std::fs::read_to_string(&p).expect("config");
        let text: String = text
            .lines()
            .filter(|l| !l.contains("connect_certificate") && !l.contains("connect_private_key"))
            .map(|l| format!("{l}\n"))
            .collect();
        let out = self.dir.join("no-cert-abs.json5");
        std::fs::write(&out, text).expect("config");
        out
    }

    /// Starts `sac-router -c deploy/secure/router.json5` on a free port with
    /// the deployment's transport (QUIC), in the PKI's folder.
    pub fn router(&self) -> Router {
        self.router_with(Transport::Quic)
    }

    /// Like [`Pki::router`], on `transport`.
    pub fn router_with(&self, transport: Transport) -> Router {
        let endpoint = format!("{}/localhost:{}", transport.scheme(), free_port());
        // As deploy/secure/router.json5 listens (one QUIC stream per link).
        let listen = match transport {
            Transport::Quic => format!("{endpoint}?multistream=0"),
            Transport::Tls => endpoint.clone(),
        };
        let mut cmd = Command::new(bin("sac-router"));
        cmd.arg("-c")
            .arg(Self::deploy_file("router.json5"))
            .args(["--listen", &listen])
            .current_dir(self.folder("router"));
        cmd.env(
            "RUST_LOG",
            std::env::var("ROUTER_LOG").unwrap_or_else(|_| "warn".into()),
        );
        match transport {
            Transport::Tls => Router::launch("sac-router-tls", cmd, &endpoint),
            Transport::Quic => {
                // UDP has no connect to poll: a client session opens once the
                // router listens (and fails at once before).
                let mut router = Router {
                    proc: Proc::spawn("sac-router-quic", cmd),
                    endpoint,
                };
                let operator = self.config_for("operator");
                let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
                loop {
                    if let Ok(Some(s)) = router.proc.child.try_wait() {
                        panic!("sac-router-quic exited with {s}:\n{}", router.proc.log_text());
                    }
                    let ep = router.endpoint.clone();
                    // A thread and runtime of its own: this may be called
                    // from inside a runtime, which may neither block nor
                    // drop another.
                    let opened = std::thread::scope(|t| {
                        t.spawn(|| {
                            let rt = tokio::runtime::Builder::new_multi_thread()
                                .worker_threads(1)
                                .enable_all()
                                .build()
                                .expect("runtime");
                            rt.block_on(async {
                                let z = open(&operator, &ep).await?;
                                z.close().await
                            })
                        })
                        .join()
                        .expect("probe")
                    });
                    if opened.is_ok() {
                        break;
                    }
                    assert!(
                        std::time::Instant::now() < deadline,
                        "sac-router-quic did not listen on {}",
                        router.endpoint
                    );
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
                router
            }
        }
    }

    /// Starts `sacd` behind `router` with `deploy/secure/zenoh-sacd.json5`
    /// (namespace `sac`, the one the ACL names) and waits until an operator
    /// sees it.
    pub async fn daemon(&self, router: &Router) -> Daemon {
        self.daemon_with(router, &[]).await
    }

    /// Like [`Pki::daemon`], with extra arguments.
    pub async fn daemon_with(&self, router: &Router, extra: &[&str]) -> Daemon {
        let id = format!("srv{}", NEXT.fetch_add(1, Ordering::Relaxed));
        let mut cmd = Command::new(crate::sacd_bin());
        cmd.args(["--namespace", "sac", "--id", &id, "--mode", "client"])
            .args(extra)
            .args(["--connect", &router.endpoint])
            .arg("--zenoh-config")
            .arg(Self::zenoh_file("sacd"))
            .current_dir(self.folder("sacd"));
        cmd.env(
            "RUST_LOG",
            std::env::var("SACD_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()),
        );
        let d = Daemon {
            proc: Proc::spawn("sacd-secure", crate::pinned(cmd)),
            endpoint: router.endpoint.clone(),
            ns: "sac".into(),
            id,
        };
        let op = self
            .session("operator", &router.endpoint)
            .await
            .expect("an operator connects");
        d.wait_ready_on(&op, 20.0).await;
        let _ = op.close().await;
        d
    }

    /// A Zenoh session in the test process as `identity`, connected to
    /// `endpoint`.
    pub async fn session(&self, identity: &str, endpoint: &str) -> zenoh::Result<zenoh::Session> {
        open(&self.config_for(identity), endpoint).await
    }
}

/// Opens a session from a config file, connecting to `endpoint` only.
pub async fn open(config: &Path, endpoint: &str) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::from_file(config)?;
    c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))?;
    zenoh::open(c).await
}

fn path_str(p: &Path) -> String {
    p.display().to_string()
}
