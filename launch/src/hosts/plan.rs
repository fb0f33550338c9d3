//! Several remote hosts on one command line: `--remote-agents A..B` once per remote host, each
//! paired, in order, with its own `--listen quic/ADDR:PORT` (both repeatable or
//! comma-separated). One endpoint per host, rather than one address whose port is counted up,
//! because the hosts are often on different links (each hub then listens on the address
//! facing its host) and because the pairing is written out where a user reads it.
//!
//! Checked before anything starts (bad input, exit 2, naming the flag): as many `--listen` as
//! `--remote-agents`; every range inside 0..N and disjoint from the others (an agent runs on
//! one host); no two endpoints that would bind the same socket.
use super::{check_endpoint, check_remote_ids};
use ringswarm_proto::scenario::ScenarioError;
use std::net::{IpAddr, ToSocketAddrs};
use std::ops::Range;

fn invalid(key: &str, reason: String) -> ScenarioError {
    ScenarioError::Invalid {
        key: key.into(),
        reason,
    }
}

/// The whole plan: counts, each range, overlaps, each endpoint, endpoint clashes.
pub fn check_hosts(
    ranges: &[Range<u32>],
    listens: &[String],
    n_agents: usize,
) -> Result<(), ScenarioError> {
    if ranges.len() != listens.len() {
        return Err(invalid(
            "--listen",
            format!(
                "{} --listen endpoint(s) for {} --remote-agents range(s): give one --listen \
                 per remote host, in the order of --remote-agents",
                listens.len(),
                ranges.len()
            ),
        ));
    }
    for r in ranges {
        check_remote_ids(r, n_agents)?;
    }
    check_disjoint(ranges)?;
    for l in listens {
        check_endpoint(l).map_err(|e| match e {
            ScenarioError::Invalid { reason, .. } => invalid("--listen", reason),
            other => other,
        })?;
    }
    check_no_clash(listens)
}

/// No agent in two ranges.
fn check_disjoint(ranges: &[Range<u32>]) -> Result<(), ScenarioError> {
    for (i, a) in ranges.iter().enumerate() {
        if let Some(b) = ranges[i + 1..]
            .iter()
            .find(|b| a.start < b.end && b.start < a.end)
        {
            return Err(invalid(
                "--remote-agents",
                format!(
                    "{}..{} and {}..{} overlap: each agent runs on exactly one host",
                    a.start, a.end, b.start, b.end
                ),
            ));
        }
    }
    Ok(())
}

/// Each hub can listen on its `--listen` endpoint (already checked by [`check_hosts`]): the
/// address resolves to one this host has and the port is free, tried by binding it and letting
/// it go at once. An address of another host would leave the hub bridge unable to start and the
/// run waiting for a host that can never join.
pub fn check_can_listen(listens: &[String]) -> Result<(), ScenarioError> {
    for l in listens {
        let Some((host, port)) = addr_port(l) else {
            continue;
        };
        let addrs: Vec<std::net::SocketAddr> = match (host, port).to_socket_addrs() {
            Ok(a) => a.collect(),
            Err(e) => {
                return Err(invalid(
                    "--listen",
                    format!("{l}: {host} does not resolve ({e}); expected an address of this host"),
                ))
            }
        };
        let mut why = format!("{host} resolves to no address");
        let bound = addrs.iter().any(|a| match std::net::TcpListener::bind(a) {
            Ok(_) => true,
            Err(e) => {
                why = e.to_string();
                false
            }
        });
        if !bound {
            return Err(invalid(
                "--listen",
                format!(
                    "{l}: the hub cannot listen there ({why}); expected an address of this host \
                     and a free port"
                ),
            ));
        }
    }
    Ok(())
}

/// `quic/ADDR:PORT` or `tcp/ADDR:PORT` split into address and port (already checked by
/// [`check_endpoint`]).
fn addr_port(e: &str) -> Option<(&str, u16)> {
    let (h, p) = e
        .strip_prefix("quic/")
        .or_else(|| e.strip_prefix("tcp/"))?
        .rsplit_once(':')?;
    Some((
        h.trim_start_matches('[').trim_end_matches(']'),
        p.parse().ok()?,
    ))
}

/// Two hubs cannot listen on one socket. The same port is refused unless both addresses are
/// different literal IPs, neither of them a wildcard (0.0.0.0, ::): a name may resolve to the
/// other address, and a wildcard takes the port on every address.
fn check_no_clash(listens: &[String]) -> Result<(), ScenarioError> {
    for (i, a) in listens.iter().enumerate() {
        let Some((ha, pa)) = addr_port(a) else {
            continue;
        };
        for b in &listens[i + 1..] {
            let Some((hb, pb)) = addr_port(b) else {
                continue;
            };
            if pa != pb {
                continue;
            }
            let distinct_ips = match (ha.parse::<IpAddr>(), hb.parse::<IpAddr>()) {
                (Ok(x), Ok(y)) => x != y && !x.is_unspecified() && !y.is_unspecified(),
                _ => false,
            };
            if !distinct_ips {
                return Err(invalid(
                    "--listen",
                    format!(
                        "{a} and {b} use port {pa} on the same (or possibly the same) address: \
                         give each remote host its own port, or distinct literal IP addresses"
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hub_must_be_able_to_listen_on_its_endpoint() {
        let free = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        let port = free.local_addr().expect("addr").port();
        drop(free);
        assert!(check_can_listen(&ep(&[&format!("tcp/127.0.0.1:{port}")])).is_ok());
        // a port in use, an address of no interface here (TEST-NET-1, RFC 5737)
        let held = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        let busy = format!("tcp/127.0.0.1:{}", held.local_addr().expect("addr").port());
        for bad in [busy.as_str(), "tcp/192.0.2.1:7447"] {
            let e = check_can_listen(&ep(&[bad])).expect_err(bad);
            let text = e.to_string();
            assert!(text.contains("cannot listen there"), "{bad}: {text}");
            assert_eq!(key_of(e), "--listen", "{bad}");
        }
    }

    fn ep(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// One remote host's range (a one-range list literal reads as a typo to clippy).
    fn one(r: Range<u32>) -> Vec<Range<u32>> {
        std::iter::once(r).collect()
    }

    fn key_of(e: ScenarioError) -> String {
        match e {
            ScenarioError::Invalid { key, .. } => key,
            other => panic!("{other}"),
        }
    }

    #[test]
    fn one_or_several_hosts_pass() {
        assert!(check_hosts(&one(10..20), &ep(&["tcp/10.77.0.1:7447"]), 20).is_ok());
        let three = [40..70, 70..100];
        let l = ep(&["tcp/10.77.1.1:7447", "tcp/10.77.2.1:7447"]);
        assert!(
            check_hosts(&three, &l, 100).is_ok(),
            "distinct IPs, one port"
        );
        let l = ep(&["tcp/10.77.1.1:7447", "tcp/10.77.1.1:7448"]);
        assert!(
            check_hosts(&three, &l, 100).is_ok(),
            "one IP, distinct ports"
        );
    }

    #[test]
    fn bad_plans_name_their_flag() {
        let two = ep(&["tcp/10.77.1.1:7447", "tcp/10.77.2.1:7447"]);
        for (ranges, listens, n, key, needle) in [
            (
                vec![10..20, 20..30],
                ep(&["tcp/10.77.1.1:7447"]),
                30,
                "--listen",
                "1 --listen",
            ),
            (one(10..20), two.clone(), 30, "--listen", "2 --listen"),
            (
                vec![10..20, 15..30],
                two.clone(),
                30,
                "--remote-agents",
                "overlap",
            ),
            (
                vec![10..20, 0..11],
                two.clone(),
                30,
                "--remote-agents",
                "overlap",
            ),
            (
                vec![10..20, 20..31],
                two.clone(),
                30,
                "--remote-agents",
                "beyond",
            ),
            (
                vec![10..20, 20..30],
                ep(&["tcp/10.77.1.1:7447", "tcp/10.77.1.1:7447"]),
                30,
                "--listen",
                "port 7447",
            ),
            (
                vec![10..20, 20..30],
                ep(&["tcp/0.0.0.0:7447", "tcp/10.77.2.1:7447"]),
                30,
                "--listen",
                "port 7447",
            ),
            (
                vec![10..20, 20..30],
                ep(&["tcp/localhost:7447", "tcp/127.0.0.1:7447"]),
                30,
                "--listen",
                "port 7447",
            ),
            (
                vec![10..20, 20..30],
                ep(&["tcp/10.77.1.1:7447", "udp/10.77.2.1:7447"]),
                30,
                "--listen",
                "tcp/ADDR:PORT",
            ),
        ] {
            let e = check_hosts(&ranges, &listens, n).expect_err(needle);
            let text = e.to_string();
            assert!(text.contains(needle), "{ranges:?} {listens:?}: {text}");
            assert_eq!(key_of(e), key, "{ranges:?} {listens:?}");
        }
    }
}
