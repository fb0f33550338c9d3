//! `ringswarm-dev pki --out DIR --addr ADDR`: the certificates the tests and benches need,
//! made with the run's own issuer ([`ringswarm_bridge::pki::RunCa`]) and written to `DIR`
//! (mode 0600):
//!
//! - `ca.pem`: a CA; `hub.pem`, `hub.key`: a server certificate for `ADDR` it signed;
//!   `host.pem`, `host.key`: a client certificate it signed (a user's own CA, brought with
//!   `--tls-ca`, `--tls-cert`, `--tls-key`);
//! - `hub.bundle`, `host.bundle`: the same as bundles (the probe's `--credentials`);
//! - `expired.pem`, `expired.key`: a client certificate the same CA signed whose validity
//!   ended in 2002;
//! - `other-ca.pem`, `other.pem`, `other.key`: a client certificate of another CA (another
//!   run's).
use ringswarm_bridge::creds::{write_private, TlsMaterial};
use ringswarm_bridge::pki::{RunCa, Validity};
use ringswarm_bridge::BridgeError;
use std::path::PathBuf;

/// What `pki` is told.
#[derive(clap::Args, Debug, Clone)]
pub struct PkiArgs {
    /// The folder to write to (created).
    #[arg(long)]
    pub out: PathBuf,
    /// The hub's address, the server certificate's name (an IP address or a DNS name).
    #[arg(long)]
    pub addr: String,
}

fn put(a: &PkiArgs, name: &str, text: &str) -> Result<(), BridgeError> {
    write_private(&a.out.join(name), text)
}

fn files(a: &PkiArgs, stem: &str, m: &TlsMaterial) -> Result<(), BridgeError> {
    put(
        a,
        &format!("{stem}.pem"),
        m.cert.as_deref().unwrap_or_default(),
    )?;
    put(
        a,
        &format!("{stem}.key"),
        m.key.as_deref().unwrap_or_default(),
    )
}

/// Writes every file of the module's list.
pub fn write(a: &PkiArgs) -> Result<(), BridgeError> {
    std::fs::create_dir_all(&a.out).map_err(|e| BridgeError::Credentials {
        path: a.out.display().to_string(),
        reason: e.to_string(),
    })?;
    let ca = RunCa::new("test")?;
    put(a, "ca.pem", &ca.cert_pem())?;
    let hub = ca.server(&a.addr)?;
    let host = ca.client("test-host", Validity::Default)?;
    files(a, "hub", &hub)?;
    files(a, "host", &host)?;
    put(a, "hub.bundle", &hub.bundle_text())?;
    put(a, "host.bundle", &host.bundle_text())?;
    files(a, "expired", &ca.client("expired", Validity::Expired)?)?;
    let other = RunCa::new("other")?;
    put(a, "other-ca.pem", &other.cert_pem())?;
    files(a, "other", &other.client("other-host", Validity::Default)?)?;
    Ok(())
}
