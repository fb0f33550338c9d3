//! `ringswarm-bridge`: relays one run's iceoryx2 services between hosts over Zenoh.
//! `hub` runs on the coordinator's host, `remote` on each other host; the launcher starts
//! them (`ringswarm run --listen …`, `ringswarm host --connect …`).
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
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
        /// The one endpoint to listen on, tcp/ADDR:PORT.
        #[arg(long)]
        listen: String,
        /// The run's scenario file, handed to the remote host's launcher.
        #[arg(long)]
        scenario: PathBuf,
        /// `user:password` file (0600), also the list of accepted users.
        #[arg(long)]
        credentials: PathBuf,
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
        /// The hub's endpoint, tcp/ADDR:PORT.
        #[arg(long)]
        connect: String,
        /// `user:password` file handed out by the coordinator's host.
        #[arg(long)]
        credentials: Option<PathBuf>,
        /// Seconds to keep trying to join, in [0, 1e6].
        #[arg(long, default_value_t = 30.0, value_parser = ringswarm_rt::clock::parse_seconds)]
        join_timeout: f64,
        /// This host's name in the run's outputs (default: the system's host name).
        #[arg(long)]
        host: Option<String>,
    },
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
            open_timeout,
            host_timeout,
        } => hub::run(&hub::HubOptions {
            run,
            n_agents: agents,
            remote,
            listen,
            scenario,
            credentials,
            open_timeout: Duration::from_secs_f64(open_timeout),
            host_timeout: Duration::from_secs_f64(host_timeout),
        })
        .context("hub bridge"),
        Side::Remote {
            connect,
            credentials,
            join_timeout,
            host,
        } => replay::run(&replay::RemoteOptions {
            connect,
            credentials,
            join_timeout: Duration::from_secs_f64(join_timeout),
            host: host.unwrap_or_else(host_name),
        })
        .context("remote bridge"),
    }
}
