//! Several hosts: the coordinator's host runs the coordinator, its local agents and one hub
//! bridge per remote host (`ringswarm run --listen tcp/ADDR:PORT --remote-agents A..B`, the
//! pair once per remote host: [`plan`]); each other host runs a remote bridge and the agents
//! its hub hands it (`ringswarm host --connect tcp/ADDR:PORT --credentials FILE`). iceoryx2
//! stays inside each host; only `ringswarm-bridge` links Zenoh, so this module only starts it
//! and reads its JSON lines.
//!
//! On `quic/` endpoints the links are mutual TLS. By default the run makes its certificates:
//! for each remote host a fresh CA ([`ringswarm_bridge::pki::RunCa`]) that signs that host's
//! hub's server certificate (named by the `--listen` address) and the host's client
//! certificate. The host's bundle (the CA's certificate, the client certificate and its key)
//! is written to `<out>/credentials` (one remote host) or `<out>/credentials-A-B` (several),
//! mode 0600; each remote host gets its file by whatever means the operator trusts. The hub's
//! own bundle goes to it on its standard input, and no CA key is ever written, so a bundle
//! opens its own hub only and nobody can issue another certificate the run accepts. A user
//! may bring a CA instead (`--tls-ca`, `--tls-cert`, `--tls-key`: the hubs' certificate and
//! key and the CA their clients must be signed by); then no bundle is written.
//! A plain `tcp/` endpoint is refused unless `--insecure` is given, and `hosts.json` says so.
pub mod plan;

use anyhow::{anyhow, bail, Context, Result};
use ringswarm_bridge::creds::TlsMaterial;
use ringswarm_rt::endpoint::LinkKind;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The agents of a run that another host runs, and where the hub listens for it.
#[derive(Debug, Clone)]
pub struct Remote {
    /// Agent ids A..B (B exclusive).
    pub ids: Range<u32>,
    /// The one endpoint the hub listens on, `quic/ADDR:PORT` (or `tcp/` with `--insecure`).
    pub listen: String,
    /// How the link is carried.
    pub link: LinkKind,
    /// The remote host's bundle the run wrote (none on `tcp/` or with a brought CA).
    pub credentials: Option<PathBuf>,
    /// The hub's bundle (its CA, server certificate and key), handed to it on stdin.
    pub hub_tls: Option<String>,
    /// Where the certificates come from: `run` (made for this run), `brought` or `none`.
    pub ca: &'static str,
    /// What the hub reported: the joined host's name, once it joined.
    pub joined: Arc<Mutex<Option<String>>>,
    /// The hub's closing counts (ticks, sectors sent and offered, bytes), once it stopped.
    pub relay: Arc<Mutex<Option<serde_json::Value>>>,
    /// Seconds without a word from the remote host before the hub gives it up
    /// (`--host-timeout`).
    pub host_timeout: f64,
    /// The hub's `host_lost` report (reason, agents, when), if it gave the host up.
    pub lost: Arc<Mutex<Option<serde_json::Value>>>,
}

impl Remote {
    /// One remote host: agents `ids`, its hub on `listen` (checked by [`plan::check_hosts`]
    /// before); on `quic/` its certificates, made for the run (the host's bundle written to
    /// `credentials`) or `brought`.
    fn prepare(
        ids: Range<u32>,
        listen: &str,
        credentials: PathBuf,
        host_timeout: f64,
        brought: Option<&TlsMaterial>,
    ) -> Result<Self> {
        let link = ringswarm_rt::endpoint::link_kind(listen)
            .ok_or_else(|| anyhow!("--listen {listen}: not quic/ or tcp/"))?;
        let (credentials, hub_tls, ca) = match (link, brought) {
            (LinkKind::Tcp, _) => (None, None, "none"),
            (LinkKind::Quic, Some(m)) => (None, Some(m.bundle_text()), "brought"),
            (LinkKind::Quic, None) => {
                let addr = ringswarm_rt::endpoint::endpoint_addr(listen)
                    .ok_or_else(|| anyhow!("--listen {listen}: no address"))?;
                let ca = ringswarm_bridge::pki::RunCa::new(&format!("{}-{}", ids.start, ids.end))?;
                let server = ca.server(addr)?;
                let client = ca.client(
                    &format!("{}-{}", ids.start, ids.end),
                    ringswarm_bridge::pki::Validity::Default,
                )?;
                ringswarm_bridge::creds::write_private(&credentials, &client.bundle_text())?;
                (Some(credentials), Some(server.bundle_text()), "run")
            }
        };
        Ok(Self {
            ids,
            listen: listen.to_string(),
            link,
            credentials,
            hub_tls,
            ca,
            joined: Arc::new(Mutex::new(None)),
            relay: Arc::new(Mutex::new(None)),
            host_timeout,
            lost: Arc::new(Mutex::new(None)),
        })
    }

    pub fn contains(&self, id: u32) -> bool {
        self.ids.contains(&id)
    }

    /// The remote agents' exit reports, as the hub's closing line carried them back
    /// (`exits`; none if the remote host never sent them).
    pub(crate) fn exit_reports(&self) -> Vec<ringswarm_agent::report::ExitReport> {
        let relay = self.relay.lock().ok().and_then(|g| g.clone());
        relay
            .and_then(|v| v.get("exits").and_then(|e| e.as_array()).cloned())
            .unwrap_or_default()
            .into_iter()
            .filter_map(|e| serde_json::from_value(e).ok())
            .collect()
    }

    /// The hub's `host_lost` report, if it gave the remote host up.
    pub(crate) fn lost_report(&self) -> Option<serde_json::Value> {
        self.lost.lock().ok().and_then(|g| g.clone())
    }

    /// `ran`, `lost` or `never joined`, as `hosts.json` and `summary.json` say it.
    pub fn status(&self) -> &'static str {
        match (self.joined_host(), self.lost_report()) {
            (_, Some(_)) => "lost",
            (Some(_), None) => "ran",
            (None, None) => "never joined",
        }
    }

    /// The joined host's name, if the remote host joined.
    pub fn joined_host(&self) -> Option<String> {
        self.joined.lock().ok().and_then(|g| g.clone())
    }
}

/// How a run's links are secured: `insecure` allows plain `tcp/` endpoints; `brought` is a
/// user's own CA and hub certificate (`--tls-ca`, `--tls-cert`, `--tls-key`), checked.
#[derive(Debug, Clone, Default)]
pub struct LinkSecurity {
    pub insecure: bool,
    pub brought: Option<TlsMaterial>,
}

/// `tcp/` endpoints only with `--insecure` (a usage error naming `--listen` otherwise), and a
/// brought certificate must name every `quic/` address it serves.
pub fn check_security(
    listens: &[String],
    sec: &LinkSecurity,
) -> Result<(), ringswarm_proto::scenario::ScenarioError> {
    let invalid = |key: &str, reason: String| ringswarm_proto::scenario::ScenarioError::Invalid {
        key: key.into(),
        reason,
    };
    for l in listens {
        match ringswarm_rt::endpoint::link_kind(l) {
            Some(LinkKind::Tcp) if !sec.insecure => {
                return Err(invalid(
                    "--listen",
                    format!(
                        "{l}: plain tcp/ authenticates nobody and encrypts nothing; use \
                         quic/ADDR:PORT (mutual TLS, certificates made for the run), or give \
                         --insecure"
                    ),
                ))
            }
            Some(LinkKind::Quic) => {
                if let (Some(m), Some(addr)) =
                    (&sec.brought, ringswarm_rt::endpoint::endpoint_addr(l))
                {
                    ringswarm_bridge::pki::check_names(m, addr)
                        .map_err(|e| invalid("--tls-cert", e.to_string()))?;
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// Every remote host of a run (`ranges[i]` behind a hub on `listens[i]`), checked
/// ([`plan::check_hosts`], [`check_security`]: exit 2 on a bad plan) and, on `quic/` with the
/// run's own certificates, each given a bundle of its own in `out`: `credentials` when there
/// is one remote host, `credentials-A-B` for each of several. Each host's link has its own CA,
/// so one host's bundle cannot open another's hub.
pub fn prepare_hosts(
    ranges: &[Range<u32>],
    listens: &[String],
    n_agents: usize,
    out: &Path,
    host_timeout: f64,
    sec: &LinkSecurity,
) -> Result<Vec<Remote>> {
    plan::check_hosts(ranges, listens, n_agents)?;
    check_security(listens, sec)?;
    plan::check_can_listen(listens)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    ranges
        .iter()
        .zip(listens)
        .map(|(ids, listen)| {
            let file = if ranges.len() == 1 {
                "credentials".to_string()
            } else {
                format!("credentials-{}-{}", ids.start, ids.end)
            };
            Remote::prepare(
                ids.clone(),
                listen,
                out.join(file),
                host_timeout,
                sec.brought.as_ref(),
            )
        })
        .collect()
}

// `--host-timeout`: one definition for the launcher and the bridge
pub use ringswarm_rt::clock::{parse_host_timeout, DEFAULT_HOST_TIMEOUT_S};

/// The faults a run with remote agents can take: only the coordinator's (kill or stop of the
/// coordinator on this host); the remote agents' processes are another launcher's.
pub fn check_faults(
    faults: &[ringswarm::fault::FaultSpec],
) -> Result<(), ringswarm_proto::scenario::ScenarioError> {
    match faults
        .iter()
        .find(|f| f.target != ringswarm::fault::Target::Coordinator)
    {
        None => Ok(()),
        Some(f) => Err(ringswarm_proto::scenario::ScenarioError::Invalid {
            key: "--fault".into(),
            reason: format!(
                "{:?}: with --remote-agents only the coordinator's faults \
                 (kill:coordinator@T[..T2], stop:coordinator@T..T2) are supported",
                f.text
            ),
        }),
    }
}

/// `A..B` (B exclusive, A < B); a bad range is a usage error naming the flag.
pub fn parse_range(text: &str) -> Result<Range<u32>, String> {
    let (a, b) = text
        .split_once("..")
        .ok_or_else(|| format!("--remote-agents {text:?}: expected A..B, e.g. 10..20"))?;
    let a: u32 = a
        .trim()
        .parse()
        .map_err(|_| format!("--remote-agents {text:?}: A must be an agent id"))?;
    let b: u32 = b
        .trim()
        .parse()
        .map_err(|_| format!("--remote-agents {text:?}: B must be an agent id"))?;
    if a >= b {
        return Err(format!(
            "--remote-agents {text:?}: needs A < B (B is exclusive)"
        ));
    }
    Ok(a..b)
}

/// The ids must stay inside 0..N (checked for each remote host's range).
pub(crate) fn check_remote_ids(
    ids: &Range<u32>,
    n_agents: usize,
) -> Result<(), ringswarm_proto::scenario::ScenarioError> {
    if ids.end as usize > n_agents {
        return Err(ringswarm_proto::scenario::ScenarioError::Invalid {
            key: "--remote-agents".into(),
            reason: format!(
                "{}..{} reaches beyond the run's agents 0..{n_agents}",
                ids.start, ids.end
            ),
        });
    }
    Ok(())
}

/// `quic/ADDR:PORT` or `tcp/ADDR:PORT`, the transports the bridge links (`ringswarm_rt::endpoint`).
pub fn check_endpoint(e: &str) -> Result<(), ringswarm_proto::scenario::ScenarioError> {
    ringswarm_rt::endpoint::check_endpoint(e).map_err(|err| {
        ringswarm_proto::scenario::ScenarioError::Invalid {
            key: "--listen/--connect".into(),
            reason: err.to_string(),
        }
    })
}

/// Which host ran which agent: `hosts.json` in the run's output directory. The coordinator's
/// host first, then one entry per remote host in the order of `--remote-agents`, each with its
/// `status`: `ran`, `lost` (its `lost` report says why and when) or `never joined`, its `link`
/// (`tls` or `tcp`) and `ca` (`run`, `brought` or `none`); `insecure` at the top says whether
/// any link was plain TCP (`--insecure`).
pub fn write_hosts(out: &Path, n_agents: usize, remotes: &[Remote]) -> Result<()> {
    let local: Vec<u32> = (0..n_agents as u32)
        .filter(|&i| !remotes.iter().any(|r| r.contains(i)))
        .collect();
    let mut hosts = vec![serde_json::json!(
        {"host": local_host_name(), "role": "coordinator", "agents": local}
    )];
    hosts.extend(remotes.iter().map(|r| {
        serde_json::json!({
            "host": r.joined_host(),
            "role": "remote",
            "status": r.status(),
            "endpoint": r.listen,
            "link": r.link.name(),
            "ca": r.ca,
            "credentials": r.credentials.as_ref().and_then(|c| c.file_name()).map(|f| f.to_string_lossy()),
            "agents": r.ids.clone().collect::<Vec<u32>>(),
            "relay": r.relay.lock().ok().and_then(|g| g.clone()),
            "host_timeout_s": r.host_timeout,
            "lost": r.lost_report(),
        })
    }));
    let insecure = remotes.iter().any(|r| r.link == LinkKind::Tcp);
    let v = serde_json::json!({ "insecure": insecure, "hosts": hosts });
    let path = out.join("hosts.json");
    let text = serde_json::to_string_pretty(&v).map_err(|e| anyhow!("hosts.json: {e}"))?;
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// This machine's host name.
/// `ringswarm host --name NAME`: 1..=64 characters of A-Z a-z 0-9 . _ - (it names the host in
/// file contents and logs, so nothing that needs quoting).
pub fn parse_host_name(text: &str) -> Result<String, String> {
    let ok = (1..=64).contains(&text.len())
        && text
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'));
    if ok {
        Ok(text.to_string())
    } else {
        Err(format!(
            "{text:?}: a host name is 1..=64 characters of A-Z a-z 0-9 . _ -"
        ))
    }
}

pub(crate) fn local_host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// What a remote bridge prints once it created the run's services on its host.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct Joined {
    pub run: String,
    pub n_agents: u32,
    pub agents: Vec<u32>,
    pub scenario_toml: String,
}

/// Parses the remote bridge's `joined` line.
pub(crate) fn parse_joined(line: &str) -> Result<Joined> {
    let j: Joined = serde_json::from_str(line)
        .with_context(|| format!("the bridge's first line is not a join report: {line}"))?;
    if j.agents.iter().any(|&i| i >= j.n_agents) {
        bail!(
            "the hub handed out agents {:?} outside 0..{}",
            j.agents,
            j.n_agents
        );
    }
    Ok(j)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_and_endpoints() {
        assert_eq!(parse_range("10..20"), Ok(10..20));
        for bad in ["10", "20..10", "3..3", "a..4", "1..-2"] {
            assert!(parse_range(bad).is_err(), "{bad}");
        }
        assert!(check_remote_ids(&(10..20), 20).is_ok());
        assert!(check_remote_ids(&(10..21), 20).is_err());
        assert!(check_endpoint("tcp/10.77.0.1:7447").is_ok());
        assert!(check_endpoint("tcp/10.77.0.1:0").is_err());
        assert!(check_endpoint("udp/10.77.0.1:7447").is_err());
    }

    #[test]
    fn host_names_are_checked() {
        assert_eq!(parse_host_name("rack-2.b_1").as_deref(), Ok("rack-2.b_1"));
        for bad in ["", "a b", "x/y", "é", &"h".repeat(65)] {
            assert!(parse_host_name(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn host_timeouts_and_faults_across_hosts() {
        assert_eq!(parse_host_timeout("3"), Ok(3.0));
        for bad in ["0.9", "9.5", "nan", "x"] {
            let e = parse_host_timeout(bad).expect_err(bad);
            assert!(e.starts_with("--host-timeout"), "{e}");
        }
        let spec = |t: &str| t.parse::<ringswarm::fault::FaultSpec>().expect("spec");
        assert!(check_faults(&[spec("kill:coordinator@1.0..1.2")]).is_ok());
        let e = check_faults(&[spec("kill:coordinator@1"), spec("stop:agent=3@1..2")])
            .expect_err("an agent fault across hosts");
        assert!(e.to_string().contains("stop:agent=3@1..2"), "{e}");
    }

    #[test]
    fn plain_tcp_needs_insecure_and_bundles_are_private_and_fresh() {
        use std::os::unix::fs::PermissionsExt;
        let tcp = vec!["tcp/10.77.0.1:7447".to_string()];
        let e = check_security(&tcp, &LinkSecurity::default()).expect_err("tcp without --insecure");
        assert!(e.to_string().contains("--insecure"), "{e}");
        let insecure = LinkSecurity {
            insecure: true,
            brought: None,
        };
        assert!(check_security(&tcp, &insecure).is_ok());
        let d = std::env::temp_dir().join(format!("rs-creds-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("dir");
        let p = d.join("credentials");
        let bundle = |p: &Path| {
            let r = Remote::prepare(0..2, "quic/127.0.0.1:7447", p.to_path_buf(), 3.0, None)
                .expect("prepared");
            assert_eq!(r.ca, "run");
            assert!(r
                .hub_tls
                .as_deref()
                .is_some_and(|t| t.contains("PRIVATE KEY")));
            std::fs::read_to_string(p).expect("read")
        };
        let a = bundle(&p);
        let mode = std::fs::metadata(&p).expect("meta").permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        let b = bundle(&p);
        assert_ne!(a, b, "a new run gets new certificates");
        TlsMaterial::load_bundle(&p, "--credentials").expect("a valid bundle");
        let plain =
            Remote::prepare(0..2, "tcp/127.0.0.1:7447", d.join("x"), 3.0, None).expect("prepared");
        assert!(plain.credentials.is_none() && plain.hub_tls.is_none());
        assert!(!d.join("x").exists(), "no bundle for a plain link");
        let _ = std::fs::remove_dir_all(&d);
    }
}
