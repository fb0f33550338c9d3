//! `ringswarm-bridge`: relays one run's iceoryx2 services between hosts over Zenoh.
//! `hub` runs on the coordinator's host, `remote` on each other host; the launcher starts
//! them (`ringswarm run --listen …`, `ringswarm host --connect …`).
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ringswarm_bridge::creds::{TlsMaterial, TlsSource};
use ringswarm_bridge::{hub, replay, watch};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "ringswarm-bridge",
    about = "Relays a ringswarm run between hosts over Zenoh"
)]
struct Args {
    #[command(subcommand)]
    side: Side,
}

#[derive(Subcommand, Debug)]
enum Side {
    /// On the coordinator's host: stands in for the remote agents.
    Hub {
        /// Run id (the iceoryx2 namespace).
        #[arg(long)]
        run: String,
        /// N, as the coordinator created the run.
        #[arg(long)]
        agents: usize,
        /// Agent ids run by the remote host (comma-separated).
        #[arg(long, value_delimiter = ',', required = true)]
        remote: Vec<u32>,
        /// The one endpoint to listen on, quic/ADDR:PORT (tcp/ADDR:PORT: no security).
        #[arg(long)]
        listen: String,
        /// The run's scenario file, handed to the remote host's launcher.
        #[arg(long)]
        scenario: PathBuf,
        /// On quic/: the hub's bundle (the CA every client certificate must be signed by, the
        /// hub's server certificate and key, PEM); `-` reads it from standard input.
        #[arg(long)]
        credentials: Option<PathBuf>,
        /// On quic/: the same as three files instead of a bundle.
        #[command(flatten)]
        tls: TlsArgs,
        /// Allow a plain tcp/ endpoint: nothing authenticated, nothing encrypted.
        #[arg(long)]
        insecure: bool,
        /// Seconds to wait for the run's services and parameters, in [0, 1e6].
        #[arg(long, default_value_t = 30.0, value_parser = ringswarm_rt::clock::parse_seconds)]
        open_timeout: f64,
        /// Seconds without a word from the remote host before it is lost (its agents are then
        /// dead to the run), in [1, 9]; a partition shorter than this only makes them stragglers.
        #[arg(long, default_value_t = watch::DEFAULT_HOST_TIMEOUT_S, value_parser = watch::parse_host_timeout)]
        host_timeout: f64,
    },
    /// On another host: replays the run's services to this host's agents.
    Remote {
        /// The hub's endpoint, quic/ADDR:PORT (tcp/ADDR:PORT: no security).
        #[arg(long)]
        connect: String,
        /// The host's bundle (the run's CA, this host's certificate and key) handed out by
        /// the coordinator's host.
        #[arg(long)]
        credentials: Option<PathBuf>,
        #[command(flatten)]
        tls: TlsArgs,
        /// Allow a plain tcp/ endpoint: nothing authenticated, nothing encrypted.
        #[arg(long)]
        insecure: bool,
        /// Seconds to keep trying to join, in [0, 1e6].
        #[arg(long, default_value_t = 30.0, value_parser = ringswarm_rt::clock::parse_seconds)]
        join_timeout: f64,
        /// This host's name in the run's outputs (default: the system's host name).
        #[arg(long)]
        host: Option<String>,
    },
}

/// A brought CA and certificate: all three files or none.
#[derive(clap::Args, Debug)]
struct TlsArgs {
    /// CA certificate (PEM) the other side must be signed by.
    #[arg(long)]
    tls_ca: Option<PathBuf>,
    /// This side's certificate (PEM).
    #[arg(long)]
    tls_cert: Option<PathBuf>,
    /// This side's private key (PEM).
    #[arg(long)]
    tls_key: Option<PathBuf>,
}

impl TlsArgs {
    fn source(self, bundle: Option<PathBuf>) -> TlsSource {
        TlsSource {
            bundle,
            ca: self.tls_ca,
            cert: self.tls_cert,
            key: self.tls_key,
        }
    }
}

/// The TLS material of `endpoint`; a plain `tcp/` one only with `--insecure`.
fn tls_for(endpoint: &str, source: &TlsSource, insecure: bool) -> Result<Option<TlsMaterial>> {
    let kind = ringswarm_bridge::zconf::check_endpoint(endpoint)?;
    if kind == ringswarm_rt::endpoint::LinkKind::Tcp && !insecure {
        anyhow::bail!(
            "{endpoint}: plain tcp/ authenticates nobody and encrypts nothing; use \
             quic/ADDR:PORT, or give --insecure"
        );
    }
    Ok(source.resolve(kind)?)
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

fn main() -> Result<()> {
    ringswarm_rt::guard::init_logs();
    ringswarm_rt::guard::arm(Duration::from_millis(200));
    match Args::parse().side {
        Side::Hub {
            run,
            agents,
            remote,
            listen,
            scenario,
            credentials,
            tls,
            insecure,
            open_timeout,
            host_timeout,
        } => hub::run(&hub::HubOptions {
            tls: tls_for(&listen, &tls.source(credentials), insecure)?,
            run,
            n_agents: agents,
            remote,
            listen,
            scenario,
            open_timeout: Duration::from_secs_f64(open_timeout),
            host_timeout: Duration::from_secs_f64(host_timeout),
        })
        .context("hub bridge"),
        Side::Remote {
            connect,
            credentials,
            tls,
            insecure,
            join_timeout,
            host,
        } => replay::run(&replay::RemoteOptions {
            tls: tls_for(&connect, &tls.source(credentials), insecure)?,
            connect,
            join_timeout: Duration::from_secs_f64(join_timeout),
            host: host.unwrap_or_else(host_name),
        })
        .context("remote bridge"),
    }
}
