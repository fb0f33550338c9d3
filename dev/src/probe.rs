//! The one-hop latency probe over the bridge (`ringswarm-dev probe …`;
//! `launch/scripts/bench-bridge-hop.sh` drives it). A ping-pong: the originator on
//! host a publishes a small message, a peer on host b echoes it, and the originator stamps
//! send and receive with its one monotonic clock, so no clock skew between hosts enters:
//!
//!   one-hop = (t_echo − t_send) / 2,
//!
//! recorded per round trip in the project's histogram (`proto::stats::DurationHist`, 3
//! significant digits) and reported as p50 / p99 / p99.9 / max. Three rows, one code path for
//! the timing ([`ping::measure`]):
//!
//! - **`iox`**: originator and peer on one host, iceoryx2 only (no bridge);
//! - **`zenoh`**: originator and peer each holding a Zenoh session (the run's configurations,
//!   [`ringswarm_bridge::zconf`], over the endpoint's link: `quic/` with the bundles given, or
//!   plain `tcp/`), the message as raw bytes: what Zenoh over the wire costs, without our relay;
//! - **`bridge`**: the run's path. Host a: originator → iceoryx2 → hub relay → Zenoh;
//!   host b: → remote relay → iceoryx2 → peer, and the echo back the same way. The relays
//!   ([`relay`]) join as a run's bridges do (one `hello`, a [`ringswarm_bridge::wire::Welcome`]),
//!   use the run's keys ([`ringswarm_bridge::keys`]) under the probe's own run id, encode
//!   each message as a [`ringswarm_bridge::wire::SectorSnap`] with [`ringswarm_bridge::wire::encode`],
//!   with the same threads and wake-ups as [`ringswarm_bridge::hub`] and
//!   [`ringswarm_bridge::replay`]. A frame that does not decode is refused and counted, never
//!   echoed.
//!
//! Payloads ([`Payload`]): `state` is one 32-byte entry (an `AgentState`'s size), `sector-1000`
//! a 1000-entry sector snapshot (32 kB). Waits are blocking (iceoryx2 listeners, Zenoh
//! channel receives); a fixed send period keeps the probe from saturating anything.
pub mod kids;
pub mod legs;
pub mod ping;
pub mod raw;
pub mod relay;

use std::path::PathBuf;
use std::time::Duration;

/// What the probe is told: one role per process.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum Role {
    /// Host a: the originator; times the round trips and prints the result line.
    Ping(PingArgs),
    /// Host b (or host a for `iox`): the peer that echoes every message.
    Pong(PongArgs),
    /// Host a, `bridge` row: the hub relay (the originator starts it).
    RelayHub(RelayArgs),
    /// Host b, `bridge` row: the remote relay (the peer starts it).
    RelayRemote(RelayArgs),
}

/// Which row.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// iceoryx2 on one host.
    Iox,
    /// Zenoh between the hosts, raw bytes.
    Zenoh,
    /// Our bridge between the hosts.
    Bridge,
}

/// What one message carries.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Payload {
    /// One 32-byte entry: an agent state's size.
    #[value(name = "state")]
    #[serde(rename = "state")]
    State,
    /// A 1000-entry sector snapshot (32 kB).
    #[value(name = "sector-1000")]
    #[serde(rename = "sector-1000")]
    Sector1000,
}

impl Payload {
    pub fn entries(self) -> usize {
        match self {
            Payload::State => 1,
            Payload::Sector1000 => 1000,
        }
    }

    pub fn bytes(self) -> usize {
        self.entries() * std::mem::size_of::<ringswarm_proto::msg::SectorEntry>()
    }

    fn arg(self) -> &'static str {
        match self {
            Payload::State => "state",
            Payload::Sector1000 => "sector-1000",
        }
    }
}

/// What every role takes.
#[derive(clap::Args, Debug, Clone)]
pub struct Common {
    /// iceoryx2 run id of this host's probe services (1–16 of [a-z0-9]; default from the pid).
    #[arg(long, value_parser = parse_run)]
    pub run: Option<String>,
    #[arg(long, value_enum, default_value = "state")]
    pub payload: Payload,
    /// Longest wait, seconds, in [0.1, 600]: for the peer to answer at start, for any one echo,
    /// and for a relay or peer with nothing to do.
    #[arg(long, default_value_t = 30.0, value_parser = parse_timeout)]
    pub timeout: f64,
}

impl Common {
    pub fn run_id(&self) -> String {
        self.run
            .clone()
            .unwrap_or_else(|| format!("hop{:x}", std::process::id()))
    }

    pub fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.timeout)
    }

    /// The flags to hand a child process.
    fn child_args(&self, run: &str) -> Vec<String> {
        vec![
            "--run".into(),
            run.into(),
            "--payload".into(),
            self.payload.arg().into(),
            "--timeout".into(),
            self.timeout.to_string(),
        ]
    }
}

/// `probe ping`.
#[derive(clap::Args, Debug, Clone)]
pub struct PingArgs {
    #[arg(long, value_enum)]
    pub mode: Mode,
    #[command(flatten)]
    pub common: Common,
    /// Round trips before recording, in [0, 1000000].
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    pub warmup: u64,
    /// Recorded round trips, in [1, 10000000].
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub count: u64,
    /// Send period, ms, in [0, 1000]: message k leaves at k·period (or at once when the
    /// previous echo came later); 0 sends each message as soon as the last echo is in.
    #[arg(long, default_value_t = 1.0, value_parser = parse_period_ms)]
    pub period_ms: f64,
    /// `zenoh`, `bridge`: the one endpoint to listen on, quic/ADDR:PORT or tcp/ADDR:PORT.
    #[arg(long, value_parser = parse_endpoint, required_if_eq_any = [("mode", "zenoh"), ("mode", "bridge")])]
    pub listen: Option<String>,
    /// On quic/: the listening side's bundle (CA, server certificate and key).
    #[arg(long)]
    pub credentials: Option<PathBuf>,
}

/// `probe pong`.
#[derive(clap::Args, Debug, Clone)]
pub struct PongArgs {
    #[arg(long, value_enum)]
    pub mode: Mode,
    #[command(flatten)]
    pub common: Common,
    /// `zenoh`, `bridge`: the originator's endpoint, quic/ADDR:PORT or tcp/ADDR:PORT.
    #[arg(long, value_parser = parse_endpoint, required_if_eq_any = [("mode", "zenoh"), ("mode", "bridge")])]
    pub connect: Option<String>,
    /// On quic/: the connecting side's bundle (CA, client certificate and key).
    #[arg(long)]
    pub credentials: Option<PathBuf>,
}

/// `probe relay-hub` (`--endpoint` is listened on) and `probe relay-remote` (connected to).
#[derive(clap::Args, Debug, Clone)]
pub struct RelayArgs {
    #[command(flatten)]
    pub common: Common,
    #[arg(long, value_parser = parse_endpoint)]
    pub endpoint: String,
    #[arg(long)]
    pub credentials: Option<PathBuf>,
}

/// The TLS material for `endpoint`: the bundle at `bundle` on `quic/`, none on `tcp/`.
pub fn tls_of(
    endpoint: &str,
    bundle: Option<&std::path::Path>,
) -> Result<Option<ringswarm_bridge::creds::TlsMaterial>, ringswarm_bridge::BridgeError> {
    let kind = ringswarm_bridge::zconf::check_endpoint(endpoint)?;
    ringswarm_bridge::creds::TlsSource {
        bundle: bundle.map(Into::into),
        ..Default::default()
    }
    .resolve(kind)
}

fn parse_run(s: &str) -> Result<String, String> {
    let ok = (1..=16).contains(&s.len())
        && s.bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit());
    if ok {
        Ok(s.to_string())
    } else {
        Err(format!("run id {s:?}: 1-16 characters of [a-z0-9]"))
    }
}

fn parse_in(s: &str, what: &str, lo: f64, hi: f64) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (lo..=hi).contains(&v) => Ok(v),
        _ => Err(format!("{what} {s:?}: expected a number in [{lo}, {hi}]")),
    }
}

fn parse_timeout(s: &str) -> Result<f64, String> {
    parse_in(s, "timeout (s)", 0.1, 600.0)
}

fn parse_period_ms(s: &str) -> Result<f64, String> {
    parse_in(s, "period (ms)", 0.0, 1000.0)
}

fn parse_endpoint(s: &str) -> Result<String, String> {
    ringswarm_bridge::zconf::check_endpoint(s)
        .map(|_| s.to_string())
        .map_err(|e| e.to_string())
}

/// Ends a probe's Zenoh session, waiting at most `CLOSE_WAIT` for it. Over `quic/` a peer that
/// has already exited sends nothing back (UDP: no connection the kernel closes), and Zenoh's
/// close then waits for its own 10 s timeout; the probe has reported by now, so it does not.
pub fn end_session(session: zenoh::Session) {
    use zenoh::Wait;
    const CLOSE_WAIT: Duration = Duration::from_secs(1);
    let (done_tx, done) = std::sync::mpsc::channel();
    let closing = std::thread::Builder::new()
        .name("close".into())
        .spawn(move || {
            if let Err(e) = session.close().wait() {
                tracing::debug!("closing the session: {e}");
            }
            let _ = done_tx.send(());
        });
    if closing.is_ok() && done.recv_timeout(CLOSE_WAIT).is_err() {
        tracing::debug!("the session did not close within {CLOSE_WAIT:?}; exiting");
    }
}

/// Runs one role.
pub fn main(role: &Role) -> Result<(), ringswarm_bridge::BridgeError> {
    match role {
        Role::Ping(a) => ping::ping(a),
        Role::Pong(a) => ping::pong(a),
        Role::RelayHub(a) => relay::hub(a),
        Role::RelayRemote(a) => relay::remote(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser, Debug)]
    struct T {
        #[command(subcommand)]
        role: Role,
    }

    #[test]
    fn flags_are_checked_with_their_range() {
        let ok = T::try_parse_from(["t", "ping", "--mode", "iox", "--payload", "sector-1000"]);
        let Ok(T {
            role: Role::Ping(p),
        }) = ok
        else {
            panic!("{ok:?}")
        };
        assert_eq!(p.common.payload.bytes(), 32_000);
        assert_eq!((p.count, p.warmup, p.period_ms), (10_000, 1000, 1.0));
        for bad in [
            vec!["t", "ping", "--mode", "iox", "--period-ms", "2000"],
            vec!["t", "ping", "--mode", "iox", "--count", "0"],
            vec!["t", "ping", "--mode", "iox", "--timeout", "0"],
            vec!["t", "ping", "--mode", "iox", "--run", "Bad_Id"],
            // the Zenoh rows need an endpoint and credentials
            vec!["t", "ping", "--mode", "bridge"],
            vec!["t", "pong", "--mode", "zenoh", "--credentials", "c"],
            vec![
                "t",
                "pong",
                "--mode",
                "zenoh",
                "--connect",
                "udp/1.2.3.4:5",
                "--credentials",
                "c",
            ],
        ] {
            let e = T::try_parse_from(&bad).expect_err("refused");
            assert_eq!(e.exit_code(), 2, "{bad:?}: {e}");
        }
        let e = T::try_parse_from(["t", "ping", "--mode", "iox", "--period-ms=-1"])
            .expect_err("refused");
        assert!(e.to_string().contains("[0, 1000]"), "{e}");
    }
}
