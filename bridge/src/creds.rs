//! A link's TLS material: the CA that the other side must be signed by, and this side's own
//! certificate and private key, all PEM.
//!
//! A remote host's **bundle** is one file (mode 0600) holding the run's CA certificate, that
//! host's client certificate and its private key, in this order; `ringswarm run --listen quic/…`
//! writes one per remote host. A user who brings their own CA gives the three files instead
//! (`--tls-ca`, `--tls-cert`, `--tls-key`); both are checked here before any link is opened:
//! every file exists, every certificate parses as X.509 and is valid now, the key is a PEM
//! private key.
use crate::BridgeError;
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

/// One side's TLS material, PEM text. `cert` and `key` are absent only for a client that
/// offers no certificate (the refusal test's rogue).
#[derive(Clone, PartialEq, Eq)]
pub struct TlsMaterial {
    /// The CA certificate(s) the other side must be signed by.
    pub ca: String,
    pub cert: Option<String>,
    pub key: Option<String>,
}

impl std::fmt::Debug for TlsMaterial {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "TlsMaterial {{ ca: {} bytes, cert: {}, key: <hidden> }}",
            self.ca.len(),
            self.cert.is_some()
        )
    }
}

/// The PEM blocks of `text`, in order: (label, whole block text including its BEGIN/END lines).
fn pem_blocks(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut cur: Option<(String, String)> = None;
    for line in text.lines() {
        let l = line.trim();
        if let Some(label) = l
            .strip_prefix("-----BEGIN ")
            .and_then(|r| r.strip_suffix("-----"))
        {
            cur = Some((label.to_string(), format!("{l}\n")));
        } else if let Some((label, mut body)) = cur.take() {
            body.push_str(l);
            body.push('\n');
            if l.starts_with("-----END ") {
                out.push((label, body));
            } else {
                cur = Some((label, body));
            }
        }
    }
    out
}

fn is_key_label(label: &str) -> bool {
    matches!(label, "PRIVATE KEY" | "RSA PRIVATE KEY" | "EC PRIVATE KEY")
}

/// Checks that `pem` holds at least one X.509 certificate, each valid now; `what` names the
/// file or flag in the error.
fn check_certs(pem: &str, what: &str) -> Result<(), BridgeError> {
    let bad = |reason: String| BridgeError::Credentials {
        path: what.to_string(),
        reason,
    };
    let mut n = 0;
    for p in x509_parser::pem::Pem::iter_from_buffer(pem.as_bytes()) {
        let p = p.map_err(|e| bad(format!("not PEM: {e}")))?;
        if p.label != "CERTIFICATE" {
            continue;
        }
        let c = p
            .parse_x509()
            .map_err(|e| bad(format!("certificate {} does not parse: {e}", n + 1)))?;
        if !c.validity().is_valid() {
            let v = c.validity();
            return Err(bad(format!(
                "certificate {} is not valid now (valid from {} to {})",
                n + 1,
                v.not_before,
                v.not_after
            )));
        }
        n += 1;
    }
    if n == 0 {
        return Err(bad("no PEM certificate in it".into()));
    }
    Ok(())
}

/// Checks that `pem` is one PEM private key.
fn check_key(pem: &str, what: &str) -> Result<(), BridgeError> {
    let blocks = pem_blocks(pem);
    match blocks.iter().filter(|(l, _)| is_key_label(l)).count() {
        1 => Ok(()),
        n => Err(BridgeError::Credentials {
            path: what.to_string(),
            reason: format!("expected one PEM private key, found {n}"),
        }),
    }
}

/// The text of `path`; `-` is standard input (how the launcher hands a hub its bundle, so its
/// server key is in no file).
fn read(path: &Path, flag: &str) -> Result<String, BridgeError> {
    if path == Path::new("-") {
        let mut s = String::new();
        return std::io::Read::read_to_string(&mut std::io::stdin(), &mut s)
            .map(|_| s)
            .map_err(|e| BridgeError::Credentials {
                path: format!("{flag} - (standard input)"),
                reason: e.to_string(),
            });
    }
    std::fs::read_to_string(path).map_err(|e| BridgeError::Credentials {
        path: format!("{flag} {}", path.display()),
        reason: e.to_string(),
    })
}

impl TlsMaterial {
    /// Checks every part (see the module's text); `what` names the source in errors.
    pub fn check(&self, what: &str) -> Result<(), BridgeError> {
        check_certs(&self.ca, &format!("{what}: CA"))?;
        match (&self.cert, &self.key) {
            (Some(c), Some(k)) => {
                check_certs(c, &format!("{what}: certificate"))?;
                check_key(k, &format!("{what}: key"))
            }
            (None, None) => Ok(()),
            _ => Err(BridgeError::Credentials {
                path: what.to_string(),
                reason: "a certificate needs its key and a key its certificate".into(),
            }),
        }
    }

    /// The three files of `--tls-ca`, `--tls-cert`, `--tls-key`, each checked, an error naming
    /// the flag.
    pub fn load_files(ca: &Path, cert: &Path, key: &Path) -> Result<Self, BridgeError> {
        let m = Self {
            ca: read(ca, "--tls-ca")?,
            cert: Some(read(cert, "--tls-cert")?),
            key: Some(read(key, "--tls-key")?),
        };
        check_certs(&m.ca, &format!("--tls-ca {}", ca.display()))?;
        check_certs(
            m.cert.as_deref().unwrap_or_default(),
            &format!("--tls-cert {}", cert.display()),
        )?;
        check_key(
            m.key.as_deref().unwrap_or_default(),
            &format!("--tls-key {}", key.display()),
        )?;
        Ok(m)
    }

    /// A bundle's text: CA certificate, certificate, key (the form [`Self::parse_bundle`] reads).
    pub fn bundle_text(&self) -> String {
        let mut s = String::from(
            "# ringswarm host bundle: the run's CA, this host's certificate and its private key\n",
        );
        s.push_str(&self.ca);
        for p in [&self.cert, &self.key].into_iter().flatten() {
            s.push_str(p);
        }
        s
    }

    /// Reads a bundle's text without judging validity: the first certificate is the CA, the
    /// second this host's, the one private key its key.
    pub fn parse_bundle(text: &str, what: &str) -> Result<Self, BridgeError> {
        let blocks = pem_blocks(text);
        let certs: Vec<&String> = blocks
            .iter()
            .filter(|(l, _)| l == "CERTIFICATE")
            .map(|(_, b)| b)
            .collect();
        let keys: Vec<&String> = blocks
            .iter()
            .filter(|(l, _)| is_key_label(l))
            .map(|(_, b)| b)
            .collect();
        if certs.len() != 2 || keys.len() != 1 {
            return Err(BridgeError::Credentials {
                path: what.to_string(),
                reason: format!(
                    "a bundle holds two PEM certificates (the run's CA, then this host's) and \
                     one private key; found {} and {}",
                    certs.len(),
                    keys.len()
                ),
            });
        }
        Ok(Self {
            ca: certs[0].clone(),
            cert: Some(certs[1].clone()),
            key: Some(keys[0].clone()),
        })
    }

    /// Reads and checks the bundle at `path` (`flag` names where it was given).
    pub fn load_bundle(path: &Path, flag: &str) -> Result<Self, BridgeError> {
        let what = format!("{flag} {}", path.display());
        let m = Self::parse_bundle(&read(path, flag)?, &what)?;
        m.check(&what)?;
        Ok(m)
    }
}

/// Where a side's TLS material comes from: a bundle (`--credentials FILE`) or the three files
/// of a brought CA (`--tls-ca`, `--tls-cert`, `--tls-key`, all three or none).
#[derive(Debug, Clone, Default)]
pub struct TlsSource {
    pub bundle: Option<std::path::PathBuf>,
    pub ca: Option<std::path::PathBuf>,
    pub cert: Option<std::path::PathBuf>,
    pub key: Option<std::path::PathBuf>,
}

impl TlsSource {
    /// Whether any of it was given.
    pub fn is_given(&self) -> bool {
        self.bundle.is_some() || self.ca.is_some() || self.cert.is_some() || self.key.is_some()
    }

    /// The material for an endpoint of link kind `kind`: read and checked on `quic/`, none on
    /// `tcp/`; an error names the flag that is missing, extra or bad.
    pub fn resolve(
        &self,
        kind: ringswarm_rt::endpoint::LinkKind,
    ) -> Result<Option<TlsMaterial>, BridgeError> {
        use ringswarm_rt::endpoint::LinkKind;
        let bad = |path: &str, reason: &str| BridgeError::Credentials {
            path: path.into(),
            reason: reason.into(),
        };
        match kind {
            LinkKind::Tcp if self.is_given() => Err(bad(
                "--credentials/--tls-*",
                "a plain tcp/ endpoint takes no certificates (use quic/ADDR:PORT)",
            )),
            LinkKind::Tcp => Ok(None),
            LinkKind::Quic => match (&self.bundle, &self.ca, &self.cert, &self.key) {
                (Some(b), None, None, None) => {
                    Ok(Some(TlsMaterial::load_bundle(b, "--credentials")?))
                }
                (None, Some(ca), Some(cert), Some(key)) => {
                    Ok(Some(TlsMaterial::load_files(ca, cert, key)?))
                }
                (None, None, None, None) => Err(bad(
                    "--credentials",
                    "a quic/ endpoint needs the host's bundle (--credentials FILE) or \
                     --tls-ca, --tls-cert and --tls-key",
                )),
                (Some(_), ..) => Err(bad(
                    "--credentials",
                    "give either the bundle or --tls-ca/--tls-cert/--tls-key, not both",
                )),
                _ => Err(bad(
                    "--tls-ca/--tls-cert/--tls-key",
                    "all three are needed together",
                )),
            },
        }
    }
}

/// Writes `text` to `path`, readable by its owner only (0600), replacing any older file.
pub fn write_private(path: &Path, text: &str) -> Result<(), BridgeError> {
    let err = |e: std::io::Error| BridgeError::Credentials {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(err)?;
    f.write_all(text.as_bytes()).map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pki::RunCa;

    #[test]
    fn bundles_round_trip_and_bad_ones_are_refused() {
        let ca = RunCa::new("t").expect("ca");
        let m = ca
            .client("h", crate::pki::Validity::Default)
            .expect("client");
        let text = m.bundle_text();
        let back = TlsMaterial::parse_bundle(&text, "b").expect("parses");
        assert_eq!(back, m);
        back.check("b").expect("valid");
        assert!(
            !format!("{m:?}").contains("PRIVATE"),
            "the key is not logged"
        );
        for bad in ["", "junk", &m.ca] {
            assert!(TlsMaterial::parse_bundle(bad, "b").is_err());
        }
        let no_cert = TlsMaterial {
            ca: "-----BEGIN CERTIFICATE-----\nAAAA\n-----END CERTIFICATE-----\n".into(),
            cert: None,
            key: None,
        };
        let e = no_cert.check("--tls-ca x").expect_err("garbage DER");
        assert!(e.to_string().contains("--tls-ca x"), "{e}");

        let d = std::env::temp_dir().join(format!("rs-bundle-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("dir");
        let p = d.join("bundle");
        write_private(&p, &text).expect("written");
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&p).expect("meta").permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        assert_eq!(TlsMaterial::load_bundle(&p, "--credentials").expect("l"), m);
        let e = TlsMaterial::load_files(&d.join("nope"), &p, &p).expect_err("missing");
        assert!(e.to_string().contains("--tls-ca"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
