//! The endpoints between hosts, `quic/ADDR:PORT` (mutual TLS 1.3 over QUIC) or `tcp/ADDR:PORT`
//! (plain, only with `--insecure`) (`run --listen`, `host --connect`, the bridge's): checked where they are
//! given, before anything starts, so that an address no host can have (`quic/999.1.1.1:7447`)
//! is a usage error rather than a run waiting for a host that can never connect.
use std::net::{Ipv4Addr, Ipv6Addr};

/// The form every endpoint error states.
pub const ENDPOINT_FORM: &str = "quic/ADDR:PORT (or tcp/ADDR:PORT with --insecure), ADDR an IPv4 \
     address (four parts in 0..=255), an IPv6 address in brackets or a host name, PORT in \
     1..=65535";

/// How an endpoint's link is carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkKind {
    /// `quic/`: mutual TLS 1.3 over QUIC, the run's certificates on both sides.
    ///
    /// Zenoh's `tls/` link (TLS over TCP) is not offered: in Zenoh 1.10 it reads and writes one
    /// rustls connection from two tasks at once through an `UnsafeCell`
    /// (<https://github.com/eclipse-zenoh/zenoh/issues/2557>), which corrupted a bridge's heap
    /// under two-way traffic (a free-mode run aborted in `rustls::Error::clone`). Zenoh's QUIC link keeps the two directions in
    /// separate quinn streams and takes the same certificates.
    Quic,
    /// `tcp/`: plain TCP, nothing authenticated or encrypted (`--insecure` only).
    Tcp,
}

impl LinkKind {
    /// `quic` or `tcp`, as endpoints and `hosts.json` spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Quic => "quic",
            Self::Tcp => "tcp",
        }
    }
}

/// The link kind of an endpoint (checked by [`check_endpoint`] or not: only its prefix).
pub fn link_kind(text: &str) -> Option<LinkKind> {
    if text.starts_with("quic/") {
        Some(LinkKind::Quic)
    } else if text.starts_with("tcp/") {
        Some(LinkKind::Tcp)
    } else {
        None
    }
}

/// The ADDR of `quic/ADDR:PORT` or `tcp/ADDR:PORT`, brackets of an IPv6 address removed: what
/// a hub's certificate names.
pub fn endpoint_addr(text: &str) -> Option<&str> {
    let rest = text
        .strip_prefix("quic/")
        .or_else(|| text.strip_prefix("tcp/"))?;
    let (host, _) = rest.rsplit_once(':')?;
    Some(
        host.strip_prefix('[')
            .and_then(|h| h.strip_suffix(']'))
            .unwrap_or(host),
    )
}

/// What is wrong with an endpoint, and the form it must have.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{text:?}: {why}; expected {ENDPOINT_FORM}")]
pub struct EndpointError {
    pub text: String,
    pub why: String,
}

/// A host name (RFC 1123): 1..=253 characters, dot-separated labels of 1..=63 of
/// A-Z a-z 0-9 -, none starting or ending with -, the last not all digits (that would be a
/// dotted number, not a name).
fn host_name_problem(h: &str) -> Option<String> {
    if h.len() > 253 {
        return Some(format!("host name of {} characters (at most 253)", h.len()));
    }
    let labels: Vec<&str> = h.split('.').collect();
    for l in &labels {
        let ok = (1..=63).contains(&l.len())
            && l.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-')
            && !l.starts_with('-')
            && !l.ends_with('-');
        if !ok {
            return Some(format!(
                "{h:?} is not a host name (label {l:?}: 1..=63 of A-Z a-z 0-9 -, not starting \
                 or ending with -)"
            ));
        }
    }
    if labels
        .last()
        .is_some_and(|l| l.bytes().all(|b| b.is_ascii_digit()))
    {
        return Some(format!(
            "{h:?} is neither an IPv4 address nor a host name (a name's last label is not all \
             digits)"
        ));
    }
    None
}

/// Checks `quic/ADDR:PORT` or `tcp/ADDR:PORT` (see [`ENDPOINT_FORM`]).
pub fn check_endpoint(text: &str) -> Result<(), EndpointError> {
    let fail = |why: String| EndpointError {
        text: text.to_string(),
        why,
    };
    let rest = text
        .strip_prefix("quic/")
        .or_else(|| text.strip_prefix("tcp/"))
        .ok_or_else(|| {
            if text.starts_with("tls/") {
                fail(
                    "tls/ (TLS over TCP) is not offered: Zenoh 1.10's TLS link uses one rustls \
                     connection from two tasks at once \
                     (https://github.com/eclipse-zenoh/zenoh/issues/2557); quic/ gives the same \
                     mutual TLS 1.3"
                        .into(),
                )
            } else {
                fail("only the quic/ and tcp/ transports are linked".into())
            }
        })?;
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| fail("no :PORT".into()))?;
    match port.parse::<u16>() {
        Ok(p) if p > 0 => {}
        _ => return Err(fail(format!("port {port:?} is not in 1..=65535"))),
    }
    if host.is_empty() {
        return Err(fail("no ADDR".into()));
    }
    if let Some(inner) = host.strip_prefix('[') {
        let ok = inner
            .strip_suffix(']')
            .is_some_and(|a| a.parse::<Ipv6Addr>().is_ok());
        return if ok {
            Ok(())
        } else {
            Err(fail(format!("{host} is not an IPv6 address")))
        };
    }
    if host.contains(':') {
        return Err(fail(format!(
            "{host:?}: an IPv6 address goes in brackets, e.g. quic/[::1]:7447"
        )));
    }
    if host.bytes().all(|b| b.is_ascii_digit() || b == b'.') {
        return match host.parse::<Ipv4Addr>() {
            Ok(_) => Ok(()),
            Err(_) => Err(fail(format!(
                "{host} is not an IPv4 address (four parts, each in 0..=255)"
            ))),
        };
    }
    match host_name_problem(host) {
        None => Ok(()),
        Some(why) => Err(fail(why)),
    }
}

/// [`check_endpoint`] as a command-line value parser (`run --listen`, `host --connect`): the
/// endpoint, or the error (the flag is named by the parser's caller).
pub fn parse_endpoint(text: &str) -> Result<String, EndpointError> {
    check_endpoint(text).map(|()| text.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn good_endpoints_pass() {
        for ok in [
            "tcp/10.77.0.1:7447",
            "tcp/0.0.0.0:1",
            "tcp/255.255.255.255:65535",
            "tcp/[::1]:7447",
            "tcp/[fe80::1]:7447",
            "tcp/localhost:7447",
            "tcp/hub-1.example.org:7447",
            "quic/10.77.0.1:7447",
            "quic/[::1]:7447",
        ] {
            assert_eq!(check_endpoint(ok), Ok(()), "{ok}");
        }
    }

    #[test]
    fn bad_endpoints_say_why_and_the_form() {
        for (bad, why) in [
            ("tcp/999.1.1.1:7447", "not an IPv4 address"),
            ("tcp/1.2.3:7447", "not an IPv4 address"),
            ("tcp/1.2.3.4.5:7447", "not an IPv4 address"),
            ("tcp/256.0.0.1:7447", "not an IPv4 address"),
            ("tcp/[::g]:7447", "not an IPv6 address"),
            ("tcp/[::1:7447", "not an IPv6 address"),
            ("tcp/::1:7447", "brackets"),
            ("tcp/host_name:7447", "not a host name"),
            ("tcp/-host:7447", "not a host name"),
            ("tcp/a..b:7447", "not a host name"),
            (
                "tcp/host.123:7447",
                "neither an IPv4 address nor a host name",
            ),
            ("tcp/10.77.0.1:0", "not in 1..=65535"),
            ("tcp/10.77.0.1:65536", "not in 1..=65535"),
            ("tcp/10.77.0.1", "no :PORT"),
            ("tcp/:7447", "no ADDR"),
            ("udp/10.77.0.1:7447", "only the quic/ and tcp/ transports"),
            ("tls/10.77.0.1:7447", "tls/ (TLS over TCP) is not offered"),
            ("quic/10.77.0.1", "no :PORT"),
        ] {
            let e = check_endpoint(bad).expect_err(bad).to_string();
            assert!(e.contains(why), "{bad}: {e}");
            assert!(e.contains(ENDPOINT_FORM), "{bad}: {e}");
        }
        assert_eq!(
            parse_endpoint("tcp/10.77.0.1:7447").as_deref(),
            Ok("tcp/10.77.0.1:7447")
        );
        assert_eq!(link_kind("quic/1.2.3.4:5"), Some(LinkKind::Quic));
        assert_eq!(link_kind("tcp/1.2.3.4:5"), Some(LinkKind::Tcp));
        assert_eq!(link_kind("udp/1.2.3.4:5"), None);
        assert_eq!(endpoint_addr("quic/[::1]:7447"), Some("::1"));
        assert_eq!(endpoint_addr("quic/10.77.0.1:7447"), Some("10.77.0.1"));
        assert_eq!(endpoint_addr("tcp/hub.example:1"), Some("hub.example"));
    }
}
