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

/// The roles of `deploy/secure/router.json5` (a certificate's CN is its role).
pub const ROLES: [&str; 5] = ["router", "sacd", "plant", "operator", "modeler"];

/// A private PKI in a temporary folder: `ca.pem`, and `<role>.pem` /
/// `<role>.key` for every role in [`ROLES`]; plus, under `rogue/`, a `plant`
/// certificate signed by a different CA.
#[derive(Debug)]
pub struct Pki {
    /// The folder (the working directory of every process started with it).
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

fn leaf(issuer: &Issuer<'_, KeyPair>, cn: &str, dir: &Path) {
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
    std::fs::write(dir.join(format!("{cn}.pem")), cert.pem()).expect("write certificate");
    std::fs::write(dir.join(format!("{cn}.key")), key.serialize_pem()).expect("write key");
}

impl Pki {
    /// Makes a fresh CA and the role certificates.
    pub fn make() -> Pki {
        let dir = std::env::temp_dir().join(format!(
            "sac-e2e-pki-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let rogue = dir.join("rogue");
        std::fs::create_dir_all(&rogue).expect("pki dir");
        let (issuer, pem) = ca("sac-test-ca");
        std::fs::write(dir.join("ca.pem"), pem).expect("write CA");
        for role in ROLES {
            leaf(&issuer, role, &dir);
        }
        let (other, pem) = ca("someone-else");
        std::fs::write(rogue.join("ca.pem"), pem).expect("write CA");
        leaf(&other, "plant", &rogue);
        Pki { dir }
    }

    /// `deploy/secure/<file>`.
    pub fn deploy_file(file: &str) -> PathBuf {
        workspace().join("deploy/secure").join(file)
    }

    /// The deployment's `zenoh-<role>.json5` with its certificate paths
    /// resolved in this PKI's folder (for sessions in the test process, whose
    /// working directory is not the PKI's), written next to the certificates.
    pub fn config_for(&self, role: &str) -> PathBuf {
        self.rewrite(role, &self.dir, &format!("{role}-abs.json5"))
    }

    /// Like [`Pki::config_for`]`("plant")`, but presenting the rogue plant
    /// certificate (signed by another CA).
    pub fn rogue_config(&self) -> PathBuf {
        let rogue = self.dir.join("rogue");
        let p = self.rewrite("plant", &rogue, "rogue-abs.json5");
        // The rogue trusts the real router (it only lacks a good certificate).
        let text = std::fs::read_to_string(&p).expect("rogue config");
        let text = text.replace(&path_str(&rogue.join("ca.pem")), &path_str(&self.dir.join("ca.pem")));
        std::fs::write(&p, text).expect("rogue config");
        p
    }

    /// A plant configuration that verifies the router but presents no
    /// certificate of its own.
    pub fn no_cert_config(&self) -> PathBuf {
        let p = self.config_for("plant");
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

    fn rewrite(&self, role: &str, certs: &Path, name: &str) -> PathBuf {
        let text = std::fs::read_to_string(Self::deploy_file(&format!("zenoh-{role}.json5"))).expect("deploy config");
        let mut text = text;
        for f in ["ca.pem", &format!("{role}.pem"), &format!("{role}.key")] {
            text = text.replace(&format!("\"{f}\""), &format!("\"{}\"", path_str(&certs.join(f))));
        }
        let out = self.dir.join(name);
        std::fs::write(&out, text).expect("write config");
        out
    }

    /// Starts `sac-router -c deploy/secure/router.json5` on a free
    /// `tls/localhost` port, in the PKI's folder.
    pub fn router(&self) -> Router {
        let endpoint = format!("tls/localhost:{}", free_port());
        let mut cmd = Command::new(bin("sac-router"));
        cmd.arg("-c")
            .arg(Self::deploy_file("router.json5"))
            .args(["--listen", &endpoint])
            .current_dir(&self.dir);
        cmd.env(
            "RUST_LOG",
            std::env::var("ROUTER_LOG").unwrap_or_else(|_| "warn".into()),
        );
        Router::launch("sac-router-tls", cmd, &endpoint)
    }

    /// Starts `sacd` behind `router` with `deploy/secure/zenoh-sacd.json5`
    /// (namespace `sac`, the one the ACL names) and waits until an operator
    /// sees it.
    pub async fn daemon(&self, router: &Router) -> Daemon {
        let id = format!("srv{}", NEXT.fetch_add(1, Ordering::Relaxed));
        let mut cmd = Command::new(bin("sacd"));
        cmd.args(["--namespace", "sac", "--id", &id, "--mode", "client"])
            .args(["--connect", &router.endpoint])
            .arg("--zenoh-config")
            .arg(Self::deploy_file("zenoh-sacd.json5"))
            .current_dir(&self.dir);
        cmd.env(
            "RUST_LOG",
            std::env::var("SACD_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()),
        );
        let d = Daemon {
            proc: Proc::spawn("sacd-tls", cmd),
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

    /// A Zenoh session in the test process with `role`'s configuration,
    /// connected to `endpoint`.
    pub async fn session(&self, role: &str, endpoint: &str) -> zenoh::Result<zenoh::Session> {
        open(&self.config_for(role), endpoint).await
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
