//! `ringswarm-coordinator --run RUN --scenario FILE`: the mission, the world, the clock and
//! the monitor as one process (ARCHITECTURE.md, "Processes"). Reports to the launcher as JSON lines on stdout.
use anyhow::{Context, Result};
use clap::Parser;
use ringswarm_coordinator::coordinator::Coordinator;
use ringswarm_coordinator::recording::Recording;
use ringswarm_coordinator::report::Report;
use ringswarm_coordinator::runtime::{self, Options};
use ringswarm_proto::scenario::{Scenario, Transport, WorldSched};
use ringswarm_transport::iox::world::IoxWorld;
use ringswarm_transport::iox::RunNamespace;
use ringswarm_transport::seam::WorldLink;
use ringswarm_transport::uds::world::UdsWorld;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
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
    /// The run directory: the coordinator streams its recording there as the run goes
    /// (`coordinator.jsonl`, `timeseries.csv`, `positions.csv`) and, should its launcher
    /// vanish, stops the run and writes `summary.json` itself.
    #[arg(long)]
    out: Option<PathBuf>,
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

/// How long an orphaned coordinator may take to stop the run and write its record.
const ORPHAN_GRACE: Duration = Duration::from_secs(20);

fn main() {
    ringswarm_rt::guard::init_logs();
    // the launcher gone: stop the run (the agents get the stop tick and remove their shared
    // memory), then write the record and remove what is left of the run
    let stop = Arc::new(AtomicBool::new(false));
    let orphaned = Arc::new(AtomicBool::new(false));
    let (s, o) = (stop.clone(), orphaned.clone());
    ringswarm_rt::guard::arm_graceful(
        Duration::from_millis(200),
        Duration::ZERO,
        ORPHAN_GRACE,
        move || {
            o.store(true, Ordering::Relaxed);
            s.store(true, Ordering::Relaxed);
        },
    );
    ringswarm_rt::guard::raise_fd_limit();
    if let Err(e) = run(Args::parse(), stop, &orphaned) {
        eprintln!("coordinator: {e:#}");
        std::process::exit(1);
    }
}

/// Where the coordinator's reports go: the launcher (JSON lines on stdout) and the run
/// directory's recording.
struct Emitter {
    rec: Option<Recording>,
}

impl Emitter {
    fn emit(&mut self, r: Report) {
        let line = r.line();
        let mut out = std::io::stdout().lock();
        // the launcher reads line by line; a closed pipe means it is gone, and the guard
        // handles that
        let _ = writeln!(out, "{line}");
        let _ = out.flush();
        if let Some(rec) = &mut self.rec {
            if let Err(e) = rec.record(&r, &line) {
                tracing::warn!("recording: {e}; the launcher still gets every report");
                self.rec = None;
            }
        }
    }
}

fn run(a: Args, stop: Arc<AtomicBool>, orphaned: &AtomicBool) -> Result<()> {
    let scenario = Scenario::load(&a.scenario).context("--scenario")?;
    let ns = RunNamespace::new(&a.run).context("--run")?;
    let rec = match &a.out {
        Some(dir) => Some(
            Recording::create(dir, scenario.swarm.agents, a.resume)
                .with_context(|| format!("--out {}", dir.display()))?,
        ),
        None => None,
    };
    let mut em = Emitter { rec };
    let result = run_on(&a, &scenario, &ns, stop, &mut em, orphaned);
    if orphaned.load(Ordering::Relaxed) {
        // every port of this process is closed by now; the agents stopped on the stop tick
        // and removed their own files, so what is left (dead nodes, the run's root) is this
        // run's alone
        match ns.remove_all() {
            Ok(n) => tracing::info!("orphaned: removed {n} files of run {}", a.run),
            Err(e) => tracing::warn!("orphaned: removing run {}: {e}", a.run),
        }
        if let (Some(rec), Some(dir)) = (&em.rec, &a.out) {
            let parent = std::env::var(ringswarm_rt::guard::PARENT_ENV).unwrap_or_default();
            let note = format!(
                "the launcher (pid {parent}) vanished; the coordinator stopped the run and \
                 wrote this record (agents' own counters and fault effects are missing)"
            );
            rec.write_orphan_summary(&scenario, &a.run, &note)
                .with_context(|| format!("writing {}", dir.join("summary.json").display()))?;
        }
    }
    result
}

fn run_on(
    a: &Args,
    scenario: &Scenario,
    ns: &RunNamespace,
    stop: Arc<AtomicBool>,
    em: &mut Emitter,
    orphaned: &AtomicBool,
) -> Result<()> {
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handlers")?;
    }
    let blob = scenario
        .agent_config()
        .encode()
        .context("encoding the mission parameters")?;
    let n = scenario.swarm.agents;
    let sectors = scenario.sectors().count();
    let grid = scenario.runtime.grid;
    match scenario.runtime.transport {
        Transport::Iceoryx2 => {
            let mut link = if a.resume {
                IoxWorld::resume(ns, n, sectors, grid, &blob)
                    .with_context(|| format!("resuming run {}", a.run))?
            } else {
                IoxWorld::create_with_wakeup(ns, n, sectors, grid, &blob, scenario.runtime.wakeup)
                    .with_context(|| format!("creating the services of run {}", a.run))?
            };
            serve(a, scenario, stop, &mut link, em, orphaned)
        }
        Transport::Uds => {
            let mut link = if a.resume {
                UdsWorld::resume(ns, n, sectors, grid, &blob)
                    .with_context(|| format!("resuming run {} on its socket", a.run))?
            } else {
                UdsWorld::create(ns, n, sectors, grid, &blob)
                    .with_context(|| format!("listening for the agents of run {}", a.run))?
            };
            let done = serve(a, scenario, stop, &mut link, em, orphaned);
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
    em: &mut Emitter,
    orphaned: &AtomicBool,
) -> Result<()> {
    let n = scenario.swarm.agents;
    let sectors = scenario.sectors().count();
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
    em.emit(Report::Ready {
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
    let done = runtime::run(&mut coord, link, &opts, &mut |r| em.emit(r), &mut mark);
    if orphaned.load(Ordering::Relaxed) {
        await_agents_gone(link, ORPHAN_AGENTS_WAIT);
    }
    done.context("run")
}

/// How long an orphaned coordinator waits, after the stop tick, for the agents to exit.
const ORPHAN_AGENTS_WAIT: Duration = Duration::from_secs(3);

/// Until no agent process of the run is alive (by the transport's liveness) or `wait` passed.
fn await_agents_gone<W: WorldLink>(link: &mut W, wait: Duration) {
    let until = std::time::Instant::now() + wait;
    while std::time::Instant::now() < until {
        match link.agent_liveness() {
            Ok(Some(l)) if !l.alive.is_empty() => {}
            _ => return,
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    tracing::warn!("orphaned: agents still alive {wait:?} after the stop tick");
}
