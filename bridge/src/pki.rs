//! A run's own certificate authority (`ringswarm run --listen quic/…`): a fresh CA per run, a
//! server certificate per hub (its subject alternative name is the hub's listen address) and
//! a client certificate per remote host. The CA's private key lives only in the launcher's
//! memory while it issues them: no file holds it, so nobody (the holder of a stolen bundle
//! included) can issue another certificate the run's hubs would accept.
use crate::creds::TlsMaterial;
use crate::BridgeError;
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose,
};

fn pki_err(what: &str, e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Credentials {
        path: format!("<{what}>"),
        reason: e.to_string(),
    }
}

/// The run's CA: its certificate and (in memory only) its key.
pub struct RunCa {
    cert: rcgen::Certificate,
    key: KeyPair,
}

impl std::fmt::Debug for RunCa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RunCa {{ key: <hidden> }}")
    }
}

/// When an issued certificate is valid: the default (for as long as the run's CA is trusted)
/// or a window that ended in the past (the expired-certificate test).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Validity {
    Default,
    Expired,
}

impl RunCa {
    /// A fresh CA named after the run (`name` appears in its subject only).
    pub fn new(name: &str) -> Result<Self, BridgeError> {
        let key = KeyPair::generate().map_err(|e| pki_err("CA key", e))?;
        let mut p = CertificateParams::default();
        let mut dn = DistinguishedName::new();
        dn.push(DnType::CommonName, format!("ringswarm run CA {name}"));
        p.distinguished_name = dn;
        p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        p.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::CrlSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        let cert = p
            .self_signed(&key)
            .map_err(|e| pki_err("CA certificate", e))?;
        Ok(Self { cert, key })
    }

    /// The CA certificate, PEM.
    pub fn cert_pem(&self) -> String {
        self.cert.pem()
    }

    fn issue(
        &self,
        cn: &str,
        sans: Vec<String>,
        usage: ExtendedKeyUsagePurpose,
        validity: Validity,
    ) -> Result<TlsMaterial, BridgeError> {
        let key = KeyPair::generate().map_err(|e| pki_err("key", e))?;
        let mut p = CertificateParams::new(sans).map_err(|e| pki_err("certificate names", e))?;
        let mut dn = DistinguishedName::new();
        dn.push(DnType::CommonName, cn);
        p.distinguished_name = dn;
        p.is_ca = IsCa::ExplicitNoCa;
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![usage];
        if validity == Validity::Expired {
            p.not_before = rcgen::date_time_ymd(2001, 1, 1);
            p.not_after = rcgen::date_time_ymd(2002, 1, 1);
        }
        let cert = p
            .signed_by(&key, &self.cert, &self.key)
            .map_err(|e| pki_err("certificate", e))?;
        Ok(TlsMaterial {
            ca: self.cert_pem(),
            cert: Some(cert.pem()),
            key: Some(key.serialize_pem()),
        })
    }

    /// A hub's server certificate for `addr` (an IP address or a DNS name: its SAN), with the
    /// CA it verifies its clients against.
    pub fn server(&self, addr: &str) -> Result<TlsMaterial, BridgeError> {
        self.issue(
            &format!("ringswarm hub {addr}"),
            vec![addr.to_string()],
            ExtendedKeyUsagePurpose::ServerAuth,
            Validity::Default,
        )
    }

    /// A remote host's client certificate (`name` is its common name), with the CA it
    /// verifies its hub against: the content of that host's bundle.
    pub fn client(&self, name: &str, validity: Validity) -> Result<TlsMaterial, BridgeError> {
        self.issue(
            &format!("ringswarm host {name}"),
            Vec::new(),
            ExtendedKeyUsagePurpose::ClientAuth,
            validity,
        )
    }
}

/// Checks that the certificate of `m` (a hub's) names `addr`, an IP address or a DNS name,
/// among its subject alternative names: the remote bridge verifies the hub's certificate
/// against the address it connects to, so a certificate for another name would leave every
/// host unable to join.
pub fn check_names(m: &TlsMaterial, addr: &str) -> Result<(), BridgeError> {
    use x509_parser::extensions::GeneralName;
    let bad = |reason: String| BridgeError::Credentials {
        path: "--tls-cert".into(),
        reason,
    };
    let pem = m.cert.as_deref().unwrap_or_default();
    let first = x509_parser::pem::Pem::iter_from_buffer(pem.as_bytes())
        .next()
        .ok_or_else(|| bad("no PEM certificate in it".into()))?
        .map_err(|e| bad(format!("not PEM: {e}")))?;
    let cert = first
        .parse_x509()
        .map_err(|e| bad(format!("does not parse: {e}")))?;
    let ip: Option<std::net::IpAddr> = addr.parse().ok();
    let mut names = Vec::new();
    if let Ok(Some(san)) = cert.subject_alternative_name() {
        for n in &san.value.general_names {
            match n {
                GeneralName::DNSName(d) => {
                    if ip.is_none() && d.eq_ignore_ascii_case(addr) {
                        return Ok(());
                    }
                    names.push(d.to_string());
                }
                GeneralName::IPAddress(b) => {
                    let got = match b.len() {
                        4 => <[u8; 4]>::try_from(*b).ok().map(std::net::IpAddr::from),
                        16 => <[u8; 16]>::try_from(*b).ok().map(std::net::IpAddr::from),
                        _ => None,
                    };
                    if got.is_some() && got == ip {
                        return Ok(());
                    }
                    if let Some(g) = got {
                        names.push(g.to_string());
                    }
                }
                _ => {}
            }
        }
    }
    Err(bad(format!(
        "the hub's certificate does not name {addr} (its subject alternative names: {}); the \
         remote host checks the hub against the address it connects to",
        if names.is_empty() {
            "none".to_string()
        } else {
            names.join(", ")
        }
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_ca_issues_parsable_certificates() {
        let ca = RunCa::new("t").expect("ca");
        let s = ca.server("10.77.0.1").expect("server");
        let c = ca.client("A-B", Validity::Default).expect("client");
        for m in [&s, &c] {
            m.check("t").expect("parses");
            assert_eq!(m.ca, ca.cert_pem());
        }
        let old = ca.client("old", Validity::Expired).expect("expired");
        assert!(old.check("t").is_err(), "an expired certificate is refused");
        assert_ne!(RunCa::new("t").expect("ca").cert_pem(), ca.cert_pem());
        assert!(!format!("{ca:?}").contains("PRIVATE"));
        check_names(&s, "10.77.0.1").expect("names its address");
        let e = check_names(&s, "10.77.0.2").expect_err("another address");
        assert!(e.to_string().contains("10.77.0.1"), "{e}");
        let named = ca.server("hub.example").expect("dns");
        check_names(&named, "HUB.example").expect("names its host");
    }
}
