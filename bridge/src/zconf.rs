//! The Zenoh configurations of the two sides: one endpoint, no scouting (nothing is announced
//! or listened for beyond it), no admin space. On `quic/` both sides authenticate: the hub
//! presents its server certificate and requires a client certificate signed by the run's CA
//! (mutual TLS); the remote bridge presents its certificate and verifies the hub's against the
//! same CA and the address it connects to. `tcp/` (`--insecure`) carries everything in clear
//! and authenticates nobody.
use crate::creds::TlsMaterial;
use crate::BridgeError;
use base64::Engine;
use ringswarm_rt::endpoint::LinkKind;
use zenoh::Config;

fn set(c: &mut Config, key: &str, json5: &str) -> Result<(), BridgeError> {
    c.insert_json5(key, json5)
        .map_err(|e| BridgeError::zenoh(format!("config {key}"), e))
}

fn quoted(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

/// Refuses anything but `quic/ADDR:PORT` or `tcp/ADDR:PORT` (`ringswarm_rt::endpoint`): the
/// transports this build links, with an address some host can have.
pub fn check_endpoint(e: &str) -> Result<LinkKind, BridgeError> {
    ringswarm_rt::endpoint::check_endpoint(e)
        .map_err(|err| BridgeError::Protocol(format!("endpoint {err}")))?;
    ringswarm_rt::endpoint::link_kind(e)
        .ok_or_else(|| BridgeError::Protocol(format!("endpoint {e:?}: no link kind")))
}

/// `quic/` needs TLS material and `tcp/` takes none: anything else is the caller's mistake.
fn check_link(endpoint: &str, tls: Option<&TlsMaterial>) -> Result<LinkKind, BridgeError> {
    match (check_endpoint(endpoint)?, tls) {
        (LinkKind::Quic, None) => Err(BridgeError::Protocol(format!(
            "{endpoint}: a quic/ endpoint needs the run's certificates"
        ))),
        (LinkKind::Tcp, Some(_)) => Err(BridgeError::Protocol(format!(
            "{endpoint}: certificates given for a plain tcp/ endpoint (use quic/)"
        ))),
        (k, _) => Ok(k),
    }
}

fn common(c: &mut Config) -> Result<(), BridgeError> {
    set(c, "scouting/multicast/enabled", "false")?;
    set(c, "scouting/gossip/enabled", "false")?;
    // no admin space: nobody can query the bridge's internals
    set(c, "adminspace/enabled", "false")?;
    Ok(())
}

fn b64(pem: &str) -> String {
    quoted(&base64::engine::general_purpose::STANDARD.encode(pem.as_bytes()))
}

/// The TLS keys common to both sides: the CA the other side is verified against, mutual
/// authentication, and a link closed when the other side's certificate expires.
fn tls_common(c: &mut Config, m: &TlsMaterial) -> Result<(), BridgeError> {
    set(
        c,
        "transport/link/tls/root_ca_certificate_base64",
        &b64(&m.ca),
    )?;
    // a client without a certificate offers none (and is refused by the hub)
    let mtls = if m.cert.is_some() { "true" } else { "false" };
    set(c, "transport/link/tls/enable_mtls", mtls)?;
    set(c, "transport/link/tls/close_link_on_expiration", "true")?;
    Ok(())
}

/// The hub: a router listening on `listen` only, for one session at a time (one remote host
/// per hub); on `quic/` with `tls` as its server certificate and key, accepting only clients
/// whose certificate the CA in `tls` signed.
pub fn hub(listen: &str, tls: Option<&TlsMaterial>) -> Result<Config, BridgeError> {
    check_link(listen, tls)?;
    let mut c = Config::default();
    set(&mut c, "mode", "\"router\"")?;
    set(&mut c, "listen/endpoints", &format!("[{}]", quoted(listen)))?;
    set(&mut c, "connect/endpoints", "[]")?;
    set(&mut c, "transport/unicast/max_sessions", "1")?;
    common(&mut c)?;
    if let Some(m) = tls {
        let (Some(cert), Some(key)) = (&m.cert, &m.key) else {
            return Err(BridgeError::Protocol(
                "the hub needs its server certificate and key".into(),
            ));
        };
        tls_common(&mut c, m)?;
        set(
            &mut c,
            "transport/link/tls/listen_certificate_base64",
            &b64(cert),
        )?;
        set(
            &mut c,
            "transport/link/tls/listen_private_key_base64",
            &b64(key),
        )?;
    }
    Ok(c)
}

/// A remote bridge: a client of `connect`, listening nowhere; on `quic/` it presents the
/// certificate in `tls` (absent: the hub refuses it, the test of a client without one) and
/// verifies the hub against the CA in `tls`.
pub fn remote(connect: &str, tls: Option<&TlsMaterial>) -> Result<Config, BridgeError> {
    check_link(connect, tls)?;
    let mut c = Config::default();
    set(&mut c, "mode", "\"client\"")?;
    set(
        &mut c,
        "connect/endpoints",
        &format!("[{}]", quoted(connect)),
    )?;
    set(&mut c, "listen/endpoints", "[]")?;
    // a QUIC handshake sent before the hub listens gets no answer (UDP: nothing refuses it);
    // without this the first try would wait Zenoh's 10 s before the next one
    set(&mut c, "transport/unicast/open_timeout", "2000")?;
    common(&mut c)?;
    if let Some(m) = tls {
        tls_common(&mut c, m)?;
        set(&mut c, "transport/link/tls/verify_name_on_connect", "true")?;
        if let (Some(cert), Some(key)) = (&m.cert, &m.key) {
            set(
                &mut c,
                "transport/link/tls/connect_certificate_base64",
                &b64(cert),
            )?;
            set(
                &mut c,
                "transport/link/tls/connect_private_key_base64",
                &b64(key),
            )?;
        }
    }
    Ok(c)
}

/// A publisher of the run's frames on `key` (`what` names it in errors): blocking congestion
/// control (a frame is never dropped) and express (sent at once, not batched). One place, so
/// the hub, the remote bridge and the one-hop probe send alike.
pub fn frames_publisher(
    session: &zenoh::Session,
    key: String,
    what: &str,
) -> Result<zenoh::pubsub::Publisher<'static>, BridgeError> {
    use zenoh::Wait;
    session
        .declare_publisher(key)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("declaring the {what} publisher"), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_quic_or_tcp_with_a_port() {
        assert_eq!(
            check_endpoint("quic/10.77.0.1:7447").ok(),
            Some(LinkKind::Quic)
        );
        assert_eq!(check_endpoint("tcp/[::1]:7447").ok(), Some(LinkKind::Tcp));
        for bad in [
            "udp/1.2.3.4:1",
            "tcp/1.2.3.4",
            "quic/:1",
            "tcp/h:99999",
            "quic/999.1.1.1:7447",
        ] {
            assert!(check_endpoint(bad).is_err(), "{bad}");
        }
        let ca = crate::pki::RunCa::new("t").expect("ca");
        let server = ca.server("127.0.0.1").expect("server");
        let client = ca
            .client("h", crate::pki::Validity::Default)
            .expect("client");
        assert!(hub("quic/127.0.0.1:7447", Some(&server)).is_ok());
        assert!(remote("quic/127.0.0.1:7447", Some(&client)).is_ok());
        assert!(hub("tcp/127.0.0.1:7447", None).is_ok());
        assert!(
            hub("quic/127.0.0.1:7447", None).is_err(),
            "quic without certificates"
        );
        assert!(remote("tcp/127.0.0.1:7447", Some(&client)).is_err());
    }
}
