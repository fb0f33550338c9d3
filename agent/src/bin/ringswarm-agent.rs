//! `ringswarm-agent --id I --run RUN`: one agent process (ARCHITECTURE.md, "Processes"). Thin: the loop is
//! `ringswarm_agent::process::run` over the iceoryx2 link, or the Unix-socket one with
//! `--transport uds`.
use anyhow::{Context, Result};
use clap::Parser;
use ringswarm_agent::process::{self, Exit, Options};
use ringswarm_agent::report::{ExitKind, ExitReport};
use ringswarm_agent::tables::KernelTables;
use ringswarm_agent::Agent;
use ringswarm_proto::config::AgentConfig;
use ringswarm_proto::scenario::Transport;
use ringswarm_transport::iox::agent::IoxAgent;
use ringswarm_transport::iox::RunNamespace;
use ringswarm_transport::seam::AgentLink;
use ringswarm_transport::uds::agent::UdsAgent;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "ringswarm-agent", about = "One ringswarm agent process")]
struct Args {
    /// Agent id, 0..N.
    #[arg(long)]
    id: u32,
    /// Run id (the iceoryx2 namespace the launcher created).
    #[arg(long)]
    run: String,
    /// Number of agents N (sizes the services it opens).
    #[arg(long)]
    agents: usize,
    /// Initial position x_i(0) (default: the paper's evenly spaced layout).
    #[arg(long, allow_hyphen_values = true)]
    x0: Option<f64>,
    /// Launch rank: the initial mass coordinate n_i (default: the id).
    #[arg(long)]
    rank: Option<i64>,
    /// Free-running: step on the agent's own timer at this rate (Hz) instead of lock-step.
    #[arg(long, value_parser = ringswarm_rt::clock::parse_rate)]
    free_rate: Option<f64>,
    /// Seconds to wait for the coordinator's services, in [0, 1e6].
    #[arg(long, default_value_t = 30.0, value_parser = ringswarm_rt::clock::parse_seconds)]
    open_timeout: f64,
    /// (Re)join a running swarm (late join or restart): with `--x0`, a late joiner entering there;
    /// without, a restarted agent that takes its position from the world's snapshot.
    #[arg(long)]
    join: bool,
    /// iceoryx2 | uds: what the coordinator of this run listens on (its `runtime.transport`).
    #[arg(long, default_value = "iceoryx2")]
    transport: Transport,
    /// Niceness to add to the inherited one at start, 0..=19, capped at 19
    /// (`runtime.agent_nice`: agents below the world).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(i32).range(0..=19))]
    nice: i32,
    /// An inherited descriptor of the run's kernel tables, sealed, built once by the launcher
    /// (without it, or if it is refused, the agent builds its own: same values).
    #[arg(long, value_parser = clap::value_parser!(i32).range(3..))]
    tables_fd: Option<i32>,
}

/// The one transport-specific step of start-up: wait for the mission parameters (iceoryx2:
/// the `params` service with history; uds: the frame the world sends after `Hello`).
trait WaitParams: AgentLink {
    fn wait_params(&mut self, timeout: Duration) -> Result<Vec<u8>, Self::Error>;
}

impl WaitParams for IoxAgent {
    fn wait_params(&mut self, timeout: Duration) -> Result<Vec<u8>, Self::Error> {
        self.params(timeout)
    }
}

impl WaitParams for UdsAgent {
    fn wait_params(&mut self, timeout: Duration) -> Result<Vec<u8>, Self::Error> {
        self.params(timeout)
    }
}

fn main() {
    ringswarm_rt::guard::init_logs();
    let args = Args::parse();
    // first, so that every thread started afterwards (the guard's too) inherits it
    if args.nice > 0 {
        if let Err(e) = ringswarm_rt::sched::raise_nice(args.nice) {
            tracing::warn!(
                "--nice {}: {e}; running at the launcher's priority",
                args.nice
            );
        }
    }
    // the launcher gone: the coordinator stops the run within a tick and this agent leaves on
    // its stop tick; if none comes (the coordinator is gone too), it leaves its loop by itself
    // a little later and still removes its shared memory on the way out
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let s = stop.clone();
    ringswarm_rt::guard::arm_graceful(
        Duration::from_millis(200),
        ORPHAN_DELAY,
        ORPHAN_GRACE,
        move || s.store(true, std::sync::atomic::Ordering::Relaxed),
    );
    // before anything else is opened, so the descriptor can only be the launcher's
    if let Some(fd) = args.tables_fd {
        if let Err(e) = KernelTables::adopt(fd) {
            tracing::warn!("--tables-fd {fd}: {e}; building this agent's own tables");
        }
    }
    match run(args, stop) {
        Ok(Exit::Stopped | Exit::Signalled) => {}
        Ok(Exit::CoordinatorLost) => {
            eprintln!("agent: no tick from the coordinator within the grace period; stopped");
            std::process::exit(4);
        }
        Err(e) => {
            eprintln!("agent: {e:#}");
            std::process::exit(1);
        }
    }
}

/// An orphaned agent waits this long for the coordinator's stop tick before it stops itself.
const ORPHAN_DELAY: Duration = Duration::from_secs(2);
/// And exits this long after that, should its loop not end.
const ORPHAN_GRACE: Duration = Duration::from_secs(10);

fn run(a: Args, stop: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Result<Exit> {
    let ns = RunNamespace::new(&a.run).context("--run")?;
    let timeout = Duration::from_secs_f64(a.open_timeout);
    match a.transport {
        Transport::Iceoryx2 => {
            let mut link = IoxAgent::open(&ns, a.id, a.agents, timeout)
                .with_context(|| format!("agent {}: opening run {}", a.id, a.run))?;
            serve(&a, &mut link, timeout, stop)
        }
        Transport::Uds => {
            let path = ringswarm_transport::uds::socket_path(&ns);
            let mut link = UdsAgent::open(&path, a.id, a.agents, a.join, timeout)
                .with_context(|| format!("agent {}: connecting to run {}", a.id, a.run))?;
            serve(&a, &mut link, timeout, stop)
        }
    }
}

/// Everything after the link is open, the same over every transport.
fn serve<L: WaitParams>(
    a: &Args,
    link: &mut L,
    timeout: Duration,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> Result<Exit> {
    // a blob that does not decode is counted and the agent waits for a good one
    let started = std::time::Instant::now();
    let mut rejected = 0;
    let (blob, config) = loop {
        let left = timeout.saturating_sub(started.elapsed());
        let blob = link.wait_params(left).context("mission parameters")?;
        match AgentConfig::decode(&blob) {
            Ok(p) => break (blob, p),
            Err(e) if started.elapsed() < timeout => {
                rejected += 1;
                tracing::warn!("agent {}: rejected a mission-parameter blob: {e}", a.id);
            }
            Err(e) => return Err(e).context("the mission parameters"),
        }
    };
    anyhow::ensure!(
        (a.id as usize) < config.agents,
        "--id {} out of range 0..{}",
        a.id,
        config.agents
    );
    let mut agent = match (a.join, a.x0) {
        (true, Some(x0)) => Agent::joining_at(&config, a.id, x0),
        (true, None) => Agent::restarted(&config, a.id),
        (false, x0) => {
            let x0 = x0.unwrap_or_else(|| {
                ringswarm_model::ring::evenly_spaced(config.agents)[a.id as usize]
            });
            Agent::new(&config, a.id, x0, a.rank.unwrap_or(a.id as i64))
        }
    };
    for _ in 0..rejected {
        agent.reject_params();
    }
    // SIGTERM (the launcher's staged stop) or SIGINT: leave the loop between two ticks and still
    // print the counters and the position
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handlers")?;
    }
    let opts = Options {
        stop: Some(stop),
        ..Options::for_config(&config, blob)
    };
    let mut stale = process::Staleness::default();
    let mut timing = process::Timing::default();
    let exit = match a.free_rate {
        Some(rate) => process::run_free(&mut agent, link, rate, opts, &mut stale),
        None => process::run(&mut agent, link, opts, &mut timing),
    }
    .with_context(|| format!("agent {}", a.id))?;
    let st = agent.stats();
    let (steps_mean, steps_max) = stale.steps_per_world_tick();
    // one JSON line for the launcher: what this agent read, how stale it was, where its ticks went
    let report = ExitReport {
        agent: a.id,
        exit: match exit {
            Exit::Stopped => ExitKind::Stopped,
            Exit::CoordinatorLost => ExitKind::CoordinatorLost,
            Exit::Signalled => ExitKind::Signalled,
        },
        x: Some(agent.x()).filter(|x| x.is_finite()),
        mass: agent.mass(),
        ticks: st.ticks,
        entries_read: st.entries_read,
        neighbours: st.neighbours,
        fields_rejected: st.fields_rejected,
        params_rejected: st.params_rejected,
        entries_rejected: st.entries_rejected,
        fields_behind: st.fields_behind,
        sectors_missing: link.missing_sectors(),
        held: stale.held,
        steps_per_world_tick_mean: steps_mean,
        steps_per_world_tick_max: steps_max,
        data_age_ticks: stale.age_ticks_sketch(),
        latency_us: stale.age_us_sketch(),
        timing: (!timing.answer.is_empty()).then(|| timing.report()),
        tables_shared: agent.tables_mapped(),
        body_steps: agent.actuation().steps,
        saturated_steps: agent.actuation().saturated,
        // a line carries finite numbers only
        max_command: Some(agent.actuation().max_command)
            .filter(|u| u.is_finite())
            .unwrap_or(f64::MAX),
    };
    println!("{}", report.line());
    Ok(exit)
}
