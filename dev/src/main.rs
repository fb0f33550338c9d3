//! `ringswarm-dev`: the processes the benches and tests start to measure or attack a run.
//! Not a user's tool: every subcommand is started by `ringswarm bench …` or a test.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ringswarm_dev::{engine_case, floor, latency, pki, probe, rogue};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "ringswarm-dev",
    about = "ringswarm's measuring and testing processes (started by the benches and tests)"
)]
struct Args {
    #[command(subcommand)]
    tool: Tool,
}

#[derive(Subcommand, Debug)]
enum Tool {
    /// One case of `ringswarm bench engine` (prints its row as one JSON line).
    EngineCase(engine_case::CaseArgs),
    /// The event-only lock-step world of `ringswarm bench scaling` (it starts its agents).
    FloorWorld(floor::WorldArgs),
    /// One event-only agent of the floor.
    FloorAgent(floor::AgentArgs),
    /// One peer process of a `ringswarm bench latency` row.
    LatencyPeer(latency::peer::PeerArgs),
    /// Certificates for the tests and benches: a CA, a hub's server certificate, a client
    /// certificate, an expired one and one of another CA, as files and bundles in a folder.
    Pki(pki::PkiArgs),
    /// The one-hop latency probe over the bridge between hosts.
    #[command(subcommand)]
    Probe(probe::Role),
    /// A foreign Zenoh session publishing forged states on a run's keys (security tests).
    Rogue {
        #[arg(long)]
        connect: String,
        /// A (stolen) bundle.
        #[arg(long)]
        credentials: Option<PathBuf>,
        /// Or: the CA to check the hub against (PEM) …
        #[arg(long)]
        tls_ca: Option<PathBuf>,
        /// … and, optionally, a certificate and key to offer.
        #[arg(long, requires = "tls_key")]
        tls_cert: Option<PathBuf>,
        #[arg(long, requires = "tls_cert")]
        tls_key: Option<PathBuf>,
        /// Seconds to keep publishing, in [0, 1e6].
        #[arg(long, default_value_t = 3.0, value_parser = ringswarm_rt::clock::parse_seconds)]
        seconds: f64,
        /// Agent ids to forge states for (comma-separated).
        #[arg(long, value_delimiter = ',')]
        ids: Vec<u32>,
    },
}

fn main() -> Result<()> {
    ringswarm_rt::guard::init_logs();
    // the floor's world holds a pidfd and a pipe per agent: the default soft limit would cap N
    ringswarm_rt::guard::raise_fd_limit();
    match Args::parse().tool {
        Tool::EngineCase(c) => engine_case::run_case(&c),
        Tool::FloorWorld(w) => floor::world(&w),
        Tool::FloorAgent(a) => floor::agent(&a),
        Tool::LatencyPeer(p) => latency::peer::run_peer(&p),
        Tool::Probe(role) => {
            ringswarm_rt::guard::arm(Duration::from_millis(200));
            probe::main(&role).context("probe")
        }
        Tool::Pki(a) => pki::write(&a).context("pki"),
        Tool::Rogue {
            connect,
            credentials,
            tls_ca,
            tls_cert,
            tls_key,
            seconds,
            ids,
        } => {
            ringswarm_rt::guard::arm(Duration::from_millis(200));
            let r = rogue::run(&rogue::RogueOptions {
                connect,
                credentials,
                tls_ca,
                tls_cert,
                tls_key,
                duration: Duration::from_secs_f64(seconds),
                ids,
            })
            .context("rogue client")?;
            println!("{}", serde_json::to_string(&r).context("rogue report")?);
            Ok(())
        }
    }
}
