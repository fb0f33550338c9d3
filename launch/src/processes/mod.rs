//! `--engine processes`: the coordinator and N agents as OS processes over iceoryx2 (or Unix
//! sockets, `runtime.transport = "uds"`: each agent gets `--transport`), supervised
//! with tokio (ARCHITECTURE.md, "Processes"): each child leads its own process group and carries the orphan guard;
//! the stop is staged (stop tick from the coordinator, grace, SIGTERM to every group, SIGKILL);
//! Ctrl-C once stops cooperatively (partial results are still written), twice kills.
//!
//! Faults (ARCHITECTURE.md, "Faults and recovery", `--fault`) are injected here with real signals: the coordinator reports a
//! `mark` before each tick at which a fault is due and waits for the launcher's go-ahead on its
//! stdin, so a fault lands exactly between two ticks. The coordinator's own outage and stop
//! cannot be timed by it, so they are timed by the wall clock: T2 − T scenario time units last
//! (T2 − T)/(dt·runtime.rate_hz) seconds (the nominal pace of the world).
mod children;
mod events;
mod hosts;
mod inject;
mod record;

use anyhow::{Context, Result};
use ringswarm::effects::FaultLog;
use ringswarm::fault::{FaultSpec, Planned};
use ringswarm::report::{Progress, RunRecord};
use ringswarm_agent::tables::{sealed::SealedTables, KernelTables};
use ringswarm_coordinator::coordinator::Observation;
use ringswarm_coordinator::report::Report;
use ringswarm_proto::scenario::Scenario;
use ringswarm_transport::iox::RunNamespace;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tokio::process::ChildStdin;
use tokio::sync::mpsc;

pub use hosts::{bridge_binary, run_host};

/// Grace between the stop tick and SIGTERM, and between SIGTERM and SIGKILL.
pub const GRACE: Duration = Duration::from_secs(2);

pub use ringswarm_rt::run::{binary, run_id};

/// The two child executables.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Binaries {
    pub coordinator: PathBuf,
    pub agent: PathBuf,
}

impl Binaries {
    /// Found with [`binary`].
    pub fn locate() -> Result<Self> {
        Ok(Self {
            coordinator: binary("ringswarm-coordinator")?,
            agent: binary("ringswarm-agent")?,
        })
    }
}

/// Runs the scenario as processes; `out` receives `scenario.toml`.
pub fn run_processes(
    s: &Scenario,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunRecord> {
    run_processes_with(s, out, &Binaries::locate()?, &[], progress)
}

/// [`run_processes`] with explicit child binaries and faults to inject.
pub fn run_processes_with(
    s: &Scenario,
    out: &Path,
    bins: &Binaries,
    faults: &[FaultSpec],
    progress: &mut dyn FnMut(Progress),
) -> Result<RunRecord> {
    run_processes_on(s, out, bins, faults, &[], progress)
}

/// [`run_processes_with`], with each remote host's agents (`remotes[i].ids`) run by that host
/// behind a hub bridge of its own ([`crate::hosts`]).
pub fn run_processes_on(
    s: &Scenario,
    out: &Path,
    bins: &Binaries,
    faults: &[FaultSpec],
    remotes: &[crate::hosts::Remote],
    progress: &mut dyn FnMut(Progress),
) -> Result<RunRecord> {
    let plan = ringswarm::fault::plan(faults, s.swarm.agents, s.plant.t_final, s.runtime.seed)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the supervisor runtime")?;
    let base = RunNamespace::base();
    match ringswarm_transport::iox::sweep_stale(&base) {
        Ok(removed) if !removed.is_empty() => {
            tracing::info!("janitor removed stale runs {removed:?}")
        }
        Ok(_) => {}
        Err(e) => tracing::warn!("janitor: {e}"),
    }
    let ns = RunNamespace::new(&run_id()).context("run namespace")?;
    ns.claim(std::process::id())
        .context("claiming the run namespace")?;
    let result = rt.block_on(async {
        let mut sup = Supervisor::new(s, &ns, out, bins, plan, progress)?;
        sup.remotes = remotes.to_vec();
        let r = sup.run().await;
        // whatever happened, no child outlives the run, and none is still running when the
        // run's files are removed (it could create more)
        sup.kill_all();
        sup.reap(Duration::from_secs(2)).await;
        sup.stop_bridges().await;
        let rec = r?;
        Ok::<_, anyhow::Error>(sup.record(rec, faults))
    });
    if let Err(e) = ns.remove_all() {
        tracing::warn!("removing run {}: {e}", ns.run());
    }
    let left = ns.leftovers();
    if !left.is_empty() {
        tracing::warn!(
            "run {} left {} iceoryx2 files: {left:?}",
            ns.run(),
            left.len()
        );
    }
    result
}

enum Event {
    Line {
        epoch: u32,
        line: String,
    },
    CoordinatorExit {
        epoch: u32,
        status: Option<i32>,
    },
    Agent {
        id: u32,
        pid: u32,
        status: Option<i32>,
        stats: Option<String>,
    },
}

/// How the supervision ended, before the record is built.
struct Ended {
    final_report: Option<Report>,
    note: Option<String>,
    /// The coordinator failed on its own (not by a fault, not Ctrl-C).
    failed: bool,
}

/// One running coordinator incarnation.
struct CoordinatorProc {
    pid: u32,
    epoch: u32,
    stdin: Option<ChildStdin>,
}

struct Supervisor<'a> {
    s: &'a Scenario,
    ns: &'a RunNamespace,
    bins: &'a Binaries,
    scenario_file: PathBuf,
    me: String,
    tx: mpsc::UnboundedSender<Event>,
    rx: mpsc::UnboundedReceiver<Event>,
    progress: &'a mut dyn FnMut(Progress),
    started: Instant,
    coordinator: Option<CoordinatorProc>,
    epoch: u32,
    /// Current process of each agent id (pid = pgid).
    agents: BTreeMap<u32, u32>,
    /// Agent processes spawned and not yet reaped.
    running: usize,
    /// Agents (and the coordinator) the launcher SIGSTOPped and has not continued.
    stopped: BTreeSet<u32>,
    coordinator_stopped: bool,
    /// Pids the launcher killed on purpose (their exit status is not a failure).
    killed: BTreeSet<u32>,
    plan: Vec<Planned>,
    done: Vec<bool>,
    log: FaultLog,
    /// Wall-clock timers for the coordinator's own faults: (when, plan index).
    timers: Vec<(Instant, usize)>,
    late_spawned: bool,
    series: Vec<Observation>,
    /// Every agent's position at each monitor sample (NaN: not live), for `spacetime`.
    frames: Vec<ringswarm::plot::spacetime::Frame>,
    agent_stats: BTreeMap<u32, Vec<String>>,
    agent_failures: Vec<(u32, Option<i32>)>,
    run_started: bool,
    startup_s: f64,
    /// How the coordinator said its loop is scheduled (`Ready.sched`).
    world_sched: Option<String>,
    final_at: Option<Instant>,
    resources: Option<ringswarm::report::Resources>,
    last_tick: u64,
    /// Agents run by other hosts, and the hub bridges standing in for them (one per host).
    remotes: Vec<crate::hosts::Remote>,
    bridges: Vec<hosts::BridgeProc>,
    /// The run's kernel tables, built once and sealed: every agent maps this one copy
    /// (`--tables-fd`) instead of building its own (none: they build their own).
    tables: Option<SealedTables>,
    /// Every agent's launch slot x_i(0) and rank (its mass coordinate at start), computed
    /// once: per spawn it was O(N), so O(N²) of the launcher's serial start-up.
    layout: (Vec<f64>, Vec<i64>),
}

impl<'a> Supervisor<'a> {
    fn new(
        s: &'a Scenario,
        ns: &'a RunNamespace,
        out: &Path,
        bins: &'a Binaries,
        plan: Vec<Planned>,
        progress: &'a mut dyn FnMut(Progress),
    ) -> Result<Self> {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let scenario_file = out.join("scenario.toml");
        std::fs::write(&scenario_file, s.to_toml_string())
            .with_context(|| format!("writing {}", scenario_file.display()))?;
        let (tx, rx) = mpsc::unbounded_channel::<Event>();
        let done = vec![false; plan.len()];
        let tables = KernelTables::of_law(&s.agent_config().law)
            .seal()
            .inspect_err(|e| tracing::warn!("{e}; every agent builds its own kernel tables"))
            .ok();
        Ok(Self {
            s,
            ns,
            bins,
            scenario_file,
            me: std::process::id().to_string(),
            tx,
            rx,
            progress,
            started: Instant::now(),
            coordinator: None,
            epoch: 0,
            agents: BTreeMap::new(),
            running: 0,
            stopped: BTreeSet::new(),
            coordinator_stopped: false,
            killed: BTreeSet::new(),
            plan,
            done,
            log: FaultLog::default(),
            timers: Vec::new(),
            late_spawned: false,
            series: Vec::new(),
            frames: Vec::new(),
            agent_stats: BTreeMap::new(),
            agent_failures: Vec::new(),
            run_started: false,
            startup_s: 0.0,
            world_sched: None,
            final_at: None,
            resources: None,
            last_tick: 0,
            remotes: Vec::new(),
            bridges: Vec::new(),
            tables,
            layout: ringswarm::engine::initial_layout(s),
        })
    }
}

#[derive(Debug, Clone, Copy)]
enum Spawn {
    Launch,
    Late,
    Restart,
}
