//! The `ringswarm` command line: clap's command tree, the single source of the CLI reference
//! (`docs/guide/cli.md` is rendered from [`command`] by `launch/tests/docs.rs`).
//!
//! The doc comments below are the terminal's `--help` text (clap reads them), so they are
//! written as plain text: `runs/<timestamp>` and `[set]` are words there, not HTML or links.
#![allow(rustdoc::invalid_html_tags, rustdoc::broken_intra_doc_links)]
use crate::bench;
use clap::{Parser, Subcommand};
use ringswarm::experiment::{self, ExperimentName};
use ringswarm_proto::scenario::{Engine, Scale, SyncMode, Transport};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "ringswarm",
    version,
    about = "Continuification control of a swarm on a ring",
    after_help = "Without a subcommand, `ringswarm` is `ringswarm run` on the default scenario.\n\n\
Exit codes: 0 a finished run (also one stopped by Ctrl-C, or cut short by a fault that kills \
the coordinator for good: `complete: false` and a `note` in summary.json say so); 2 bad input \
(scenario, flags, fault specs, N beyond this machine's limits), the message naming the key or \
flag and its allowed range, nothing started; 1 any other failure (e.g. the coordinator crashed \
on its own), after writing what was measured.\n\n\
Logs go to stderr; their level is read from RINGSWARM_LOG (e.g. RINGSWARM_LOG=debug)."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run one scenario (the default scenario when no file is given).
    Run(RunArgs),
    /// Run one of the paper's experiments and print its table.
    Experiment(ExperimentArgs),
    /// Run a grid over scenario keys × seeds (a sweep file), with per-case statistics.
    Sweep(SweepArgs),
    /// Benchmarks (`lockstep`, `latency`, `scaling`, `engine`), each against a baseline measured
    /// in the same invocation.
    Bench(BenchArgs),
    /// Run the agents of a run whose coordinator is on another host (`run --listen`).
    Host(HostArgs),
}

#[derive(clap::Args, Debug)]
pub struct HostArgs {
    /// The coordinator host's endpoint, quic/ADDR:PORT (its `run --listen`; tcp/ADDR:PORT only
    /// with --insecure).
    #[arg(long, value_name = "quic/ADDR:PORT", value_parser = ringswarm_rt::endpoint::parse_endpoint)]
    pub connect: String,
    /// This host's bundle (the run's CA certificate, this host's certificate and key; written
    /// by `run --listen` as OUT/credentials, or OUT/credentials-A-B for each of several remote
    /// hosts).
    #[arg(long)]
    pub credentials: Option<PathBuf>,
    /// With your own CA instead of a bundle: the CA certificate the hub must be signed by (PEM).
    #[arg(long, requires_all = ["tls_cert", "tls_key"], conflicts_with = "credentials")]
    pub tls_ca: Option<PathBuf>,
    /// This host's client certificate, signed by the CA the hub trusts (PEM).
    #[arg(long, requires_all = ["tls_ca", "tls_key"])]
    pub tls_cert: Option<PathBuf>,
    /// This host's private key (PEM).
    #[arg(long, requires_all = ["tls_ca", "tls_cert"])]
    pub tls_key: Option<PathBuf>,
    /// Allow a plain tcp/ endpoint: nothing authenticated, nothing encrypted.
    #[arg(long)]
    pub insecure: bool,
    /// Output directory for this host's record (default runs/<timestamp>-host).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// This host's name in the run's outputs (hosts.json, summary.json), 1..=64 of
    /// A-Z a-z 0-9 . _ - (default: the system's host name).
    #[arg(long, value_parser = crate::hosts::parse_host_name)]
    pub name: Option<String>,
}

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub bench: BenchCommand,
    /// Output directory (default runs/<timestamp>-bench-<name>).
    #[arg(long, global = true)]
    pub out: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Multi-process lock-step tick vs N, against the in-process engine.
    Lockstep(bench::lockstep::Args),
    /// One-hop publish→receive latency per message kind and transport, against raw datagrams.
    Latency(bench::latency::Args),
    /// Lock-step tick over N × Δ × transport, with the in-process engine and the event-only floor.
    Scaling(bench::scaling::Args),
    /// The in-process engine's ticks per second up to N = 10⁴.
    Engine(bench::engine::Args),
}

impl BenchCommand {
    /// The bench's name, as typed after `ringswarm bench`.
    pub fn name(&self) -> &'static str {
        match self {
            BenchCommand::Lockstep(_) => "lockstep",
            BenchCommand::Latency(_) => "latency",
            BenchCommand::Scaling(_) => "scaling",
            BenchCommand::Engine(_) => "engine",
        }
    }
}

#[derive(clap::Args, Debug, Default)]
pub struct RunArgs {
    /// Scenario TOML file (docs/guide/scenario.md); omitted keys take their defaults.
    pub scenario: Option<PathBuf>,
    /// processes | inprocess (overrides runtime.engine).
    #[arg(long)]
    pub engine: Option<Engine>,
    /// Number of agents (overrides swarm.agents).
    #[arg(long)]
    pub agents: Option<usize>,
    /// lockstep | free (overrides runtime.sync).
    #[arg(long)]
    pub sync: Option<SyncMode>,
    /// iceoryx2 | uds (overrides runtime.transport): shared memory, or the Unix-socket baseline.
    #[arg(long)]
    pub transport: Option<Transport>,
    /// KEY=VALUE override of any scenario key, e.g. --set control.kp=100 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Fault to inject, ACTION:TARGET@T[..T2] (repeatable; needs --engine processes).
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<String>,
    /// Output directory (default runs/<timestamp>-<name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Listen for a remote host on this endpoint, quic/ADDR:PORT (mutual TLS; tcp/ADDR:PORT only
    /// with --insecure): one per --remote-agents range, in the same order (repeatable or
    /// comma-separated).
    #[arg(
        long,
        value_name = "quic/ADDR:PORT",
        value_delimiter = ',',
        requires = "remote_agents",
        value_parser = ringswarm_rt::endpoint::parse_endpoint
    )]
    pub listen: Vec<String>,
    /// Agent ids A..B (B exclusive) run by one remote host that joins with `ringswarm host`;
    /// repeat (or comma-separate) for several hosts, each paired with its own --listen.
    #[arg(long, value_name = "A..B", value_delimiter = ',', requires = "listen",
          value_parser = crate::hosts::parse_range)]
    pub remote_agents: Vec<std::ops::Range<u32>>,
    /// Seconds without a word from a remote host before it is given up, its agents dead to
    /// the run, in [1, 9] (default 3), and shorter than runtime.coordinator_grace; a shorter
    /// partition only makes them stragglers.
    #[arg(long, requires = "listen", value_parser = crate::hosts::parse_host_timeout)]
    pub host_timeout: Option<f64>,
    /// Allow plain tcp/ endpoints in --listen: nothing authenticated, nothing encrypted
    /// (hosts.json records it).
    #[arg(long, requires = "listen")]
    pub insecure: bool,
    /// Your own CA instead of the run's: the CA certificate (PEM) every remote host's client
    /// certificate must be signed by.
    #[arg(long, requires_all = ["listen", "tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// With --tls-ca: the hubs' server certificate (PEM), naming every --listen address.
    #[arg(long, requires_all = ["tls_ca", "tls_key"])]
    pub tls_cert: Option<PathBuf>,
    /// With --tls-ca: the hubs' private key (PEM).
    #[arg(long, requires_all = ["tls_ca", "tls_cert"])]
    pub tls_key: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct ExperimentArgs {
    /// limited-sensing | disturbance | kernel | integral | all (the paper's set) | delay | loss
    /// | robustness
    pub name: ExperimentName,
    /// Interaction scale: count (w = 1, the paper's) or mean-field (w = 1/N).
    #[arg(long, default_value = "count")]
    pub scale: Scale,
    /// Output directory (default runs/<timestamp>-experiment-<name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// KEY=VALUE applied to every case (e.g. --set plant.t_final=3).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// `delay`: free-mode processes runs at these rates (Hz, each in (0, 1e5]), drawn at their
    /// measured publish→use latency; `none` skips them.
    #[arg(long, value_name = "HZ,…|none", default_value = experiment::network::free::DEFAULT_RATES,
          value_parser = experiment::network::free::parse_rates)]
    pub free_rates: experiment::network::free::FreeRates,
    /// `robustness`: runs per point, seeds 0..K, in [1, 1000] (default 5).
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub seeds: Option<u64>,
    /// `robustness`: runs at once, in [1, 256] (default: the cores).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=256))]
    pub jobs: Option<u64>,
    /// `robustness`: the test-size experiment (30 agents, t_f = 1, two values per key).
    #[arg(long)]
    pub quick: bool,
}

#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// The sweep file (TOML: name, scenario, seeds, first_seed, [set], [grid]).
    pub file: PathBuf,
    /// Output directory (default runs/sweep-<name>): a second invocation into the same
    /// directory runs only what is missing.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Runs at once (in-process), in 1..=256 (default: the cores).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub jobs: Option<u16>,
    /// inprocess (default) or processes (one run at a time, N + 1 processes each).
    #[arg(long, default_value = "inprocess")]
    pub engine: Engine,
    /// Run every case again, finished or not.
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The whole command tree (what `ringswarm --help` prints from).
pub fn command() -> clap::Command {
    <Cli as clap::CommandFactory>::command()
}
