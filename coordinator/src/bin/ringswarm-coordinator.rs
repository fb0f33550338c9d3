//! `ringswarm-coordinator --run RUN --scenario FILE`: the mission, the world, the clock and
//! the monitor as one process (ARCHITECTURE.md: processes). Reports to the launcher as JSON lines on stdout.
use anyhow::{Context, Result};
use clap::Parser;
use ringswarm_coordinator::coordinator::Coordinator;
use ringswarm_coordinator::report::Report;
use ringswarm_coordinator::runtime::{self, Options};
use ringswarm_model::sectors::Sectors;
use ringswarm_proto::scenario::{Scenario, Transport, WorldSched};
use ringswarm_transport::iox::world::IoxWorld;
use ringswarm_transport::iox::RunNamespace;
use ringswarm_transport::seam::WorldLink;
use ringswarm_transport::uds::world::UdsWorld;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "ringswarm-coordinator",
    about = "The ringswarm coordinator process"
)]
struct Args {
    /// Run id (the iceoryx2 namespace).
    #[arg(long)]
    run: String,
    /// Scenario TOML.
    #[arg(long)]
    scenario: PathBuf,
    /// Per-tick deadline for the agents' states, ms (default: the scenario's
    /// `runtime.deadline_ms`).
    #[arg(long, value_parser = ringswarm_rt::clock::parse_deadline_ms)]
    deadline_ms: Option<f64>,
    /// Seconds to wait for every agent's initial state, in [0, 1e6].
    #[arg(long, default_value_t = 60.0, value_parser = ringswarm_rt::clock::parse_seconds)]
    startup_timeout: f64,
    /// Scenario times (comma-separated) at which to report a `mark` and wait for a line on
    /// stdin before going on: the launcher injects faults there.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    marks: Vec<f64>,
    /// Take over a run whose coordinator died: open its services, rebuild from the agents'
    /// latest samples.
    #[arg(long)]
    resume: bool,
    /// Incarnation number (0 for the first coordinator of a run): fields versions start at
    /// epoch·2³² so agents take the new ones.
    #[arg(long, default_value_t = 0)]
    epoch: u32,
    /// Seconds to wait at a mark for the launcher's go-ahead, in [0, 1e6].
    #[arg(long, default_value_t = 10.0, value_parser = ringswarm_rt::clock::parse_seconds)]
    mark_timeout: f64,
}

/// Reads go-ahead lines from stdin on a thread (std has no timed read); the channel closes at
/// EOF, and a closed channel means "nobody is there to wait for".
fn go_aheads() -> std::sync::mpsc::Receiver<()> {
    let (tx, rx) = std::sync::mpsc::channel();
    let spawned = std::thread::Builder::new()
        .name("stdin".into())
        .spawn(move || {
            let mut line = String::new();
            let stdin = std::io::stdin();
            while matches!(stdin.read_line(&mut line), Ok(n) if n > 0) {
                line.clear();
                if tx.send(()).is_err() {
                    break;
                }
            }
        });
    if let Err(e) = spawned {
        tracing::warn!("cannot read stdin: {e}; marks will not wait");
    }
    rx
}

fn main() {
    ringswarm_rt::guard::init_logs();
    ringswarm_rt::guard::arm(Duration::from_millis(200));
    ringswarm_rt::guard::raise_fd_limit();
    if let Err(e) = run(Args::parse()) {
        eprintln!("coordinator: {e:#}");
        std::process::exit(1);
    }
}

fn emit(r: Report) {
    let mut out = std::io::stdout().lock();
    // the launcher reads line by line; a closed pipe means it is gone, and the guard handles that
    let _ = writeln!(out, "{}", r.line());
    let _ = out.flush();
}

fn run(a: Args) -> Result<()> {
    let scenario = Scenario::load(&a.scenario).context("--scenario")?;
    let ns = RunNamespace::new(&a.run).context("--run")?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handlers")?;
    }
    let blob = scenario
        .agent_config()
        .encode()
        .context("encoding the mission parameters")?;
    let n = scenario.swarm.agents;
    let sectors = Sectors::for_radius(scenario.sensing_radius()).count();
    let grid = scenario.runtime.grid;
    match scenario.runtime.transport {
        Transport::Iceoryx2 => {
            let mut link = if a.resume {
                IoxWorld::resume(&ns, n, sectors, grid, &blob)
                    .with_context(|| format!("resuming run {}", a.run))?
            } else {
                IoxWorld::create(&ns, n, sectors, grid, &blob)
                    .with_context(|| format!("creating the services of run {}", a.run))?
            };
            serve(&a, &scenario, stop, &mut link)
        }
        Transport::Uds => {
            let mut link = if a.resume {
                UdsWorld::resume(&ns, n, sectors, grid, &blob)
                    .with_context(|| format!("resuming run {} on its socket", a.run))?
            } else {
                UdsWorld::create(&ns, n, sectors, grid, &blob)
                    .with_context(|| format!("listening for the agents of run {}", a.run))?
            };
            let done = serve(&a, &scenario, stop, &mut link);
            // deliver the stop tick before the process ends
            link.close(ringswarm_transport::uds::world::CLOSE_WAIT);
            done
        }
    }
}

/// Everything after the transport is up, the same over every transport.
fn serve<W: WorldLink>(
    a: &Args,
    scenario: &Scenario,
    stop: Arc<AtomicBool>,
    link: &mut W,
) -> Result<()> {
    let n = scenario.swarm.agents;
    let sectors = Sectors::for_radius(scenario.sensing_radius()).count();
    let sched = match scenario.runtime.world_sched {
        WorldSched::Normal => "normal".to_string(),
        WorldSched::Fifo => match ringswarm_rt::sched::fifo_self() {
            Ok(()) => "fifo".to_string(),
            Err(e) => {
                tracing::warn!(
                    "runtime.world_sched = fifo: {e}; the world runs at normal priority"
                );
                format!("normal ({e})")
            }
        },
    };
    emit(Report::Ready {
        agents: n,
        sectors,
        sched,
    });
    let mut coord = Coordinator::new(scenario);
    coord.set_epoch(a.epoch);
    let dt = scenario.plant.dt;
    let deadline_ms = a.deadline_ms.unwrap_or(scenario.runtime.deadline_ms);
    anyhow::ensure!(
        deadline_ms.is_finite() && deadline_ms >= 1.0,
        "--deadline-ms {deadline_ms}: allowed [1, 60000]"
    );
    let late = scenario.swarm.late_join;
    let opts = Options {
        deadline: Duration::from_secs_f64(deadline_ms.min(60_000.0) / 1e3),
        startup_timeout: Duration::from_secs_f64(a.startup_timeout),
        stop,
        marks: a
            .marks
            .iter()
            .filter(|t| t.is_finite() && **t >= 0.0)
            .map(|t| (t / dt).round() as u64)
            .collect(),
        resume: a.resume,
        late: ((n - late) as u32..n as u32).collect(),
    };
    let go = if opts.marks.is_empty() {
        None
    } else {
        Some(go_aheads())
    };
    let wait = Duration::from_secs_f64(a.mark_timeout.clamp(0.0, 3600.0));
    let mut mark = |tick: u64, _t: f64| {
        if let Some(rx) = &go {
            if let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(wait) {
                tracing::warn!(
                    tick,
                    "no go-ahead from the launcher within {wait:?}; going on"
                );
            }
        }
    };
    runtime::run(&mut coord, link, &opts, &mut emit, &mut mark).context("run")?;
    Ok(())
}
