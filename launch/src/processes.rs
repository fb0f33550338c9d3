//! `--engine processes`: the coordinator and N agents as OS processes over iceoryx2, supervised
//! with tokio (DESIGN §5): each child leads its own process group and carries the orphan guard;
//! the stop is staged (stop tick from the coordinator, grace, SIGTERM to every group, SIGKILL);
//! Ctrl-C once stops cooperatively (partial results are still written), twice kills.
//!
//! Faults (DESIGN §8, `--fault`) are injected here with real signals: the coordinator reports a
//! `mark` before each tick at which a fault is due and waits for the launcher's go-ahead on its
//! stdin, so a fault lands exactly between two ticks. The coordinator's own outage and stop
//! cannot be timed by it, so they are timed by the wall clock: T2 − T scenario time units last
//! (T2 − T)/(dt·runtime.rate_hz) seconds (the nominal pace of the world).
use crate::effects::{FaultLog, Noticed};
use crate::engine::{finish, initial_layout};
use crate::fault::{FaultSpec, Planned, Step};
use crate::report::{Percentiles, Progress, RunRecord};
use anyhow::{anyhow, bail, Context, Result};
use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;
use ringswarm_coordinator::coordinator::{Coordinator, Observation};
use ringswarm_coordinator::report::{AgentEvent, Report};
use ringswarm_proto::guard::PARENT_ENV;
use ringswarm_proto::iox::RunNamespace;
use ringswarm_proto::msg::AgentState;
use ringswarm_proto::scenario::{Scenario, SyncMode};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::{ChildStdin, Command};
use tokio::sync::mpsc;

/// Grace between the stop tick and SIGTERM, and between SIGTERM and SIGKILL.
pub const GRACE: Duration = Duration::from_secs(2);

/// Where the child binaries are: `RINGSWARM_BIN_DIR`, else next to the running executable
/// (and its parent, for test binaries in `target/<profile>/deps`).
pub fn binary(name: &str) -> Result<PathBuf> {
    let mut dirs = Vec::new();
    if let Ok(d) = std::env::var("RINGSWARM_BIN_DIR") {
        dirs.push(PathBuf::from(d));
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(d) = exe.parent() {
            dirs.push(d.to_path_buf());
            if let Some(p) = d.parent() {
                dirs.push(p.to_path_buf());
            }
        }
    }
    dirs.iter()
        .map(|d| d.join(name))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            anyhow!(
                "cannot find the `{name}` binary in {dirs:?}: build the workspace \
                 (cargo build --release) or set RINGSWARM_BIN_DIR"
            )
        })
}

/// A short unique run id, [a-z0-9]{≤16}.
pub fn run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("r{:x}{:x}", std::process::id() & 0xfffff, nanos & 0xffffff)
}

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
    let plan = crate::fault::plan(faults, s.swarm.agents, s.plant.t_final, s.runtime.seed)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the supervisor runtime")?;
    let base = RunNamespace::base();
    match ringswarm_proto::iox::sweep_stale(&base) {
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
        let r = sup.run().await;
        // whatever happened, no child outlives the run, and none is still running when the
        // run's files are removed (it could create more)
        sup.kill_all();
        sup.reap(Duration::from_secs(2)).await;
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
    agent_stats: BTreeMap<u32, Vec<String>>,
    agent_failures: Vec<(u32, Option<i32>)>,
    run_started: bool,
    startup_s: f64,
    final_at: Option<Instant>,
    resources: Option<crate::report::Resources>,
    last_tick: u64,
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
            agent_stats: BTreeMap::new(),
            agent_failures: Vec::new(),
            run_started: false,
            startup_s: 0.0,
            final_at: None,
            resources: None,
            last_tick: 0,
        })
    }

    /// Scenario times at which the coordinator must stop for the launcher: every planned step
    /// the coordinator can time (its own outage is timed by the wall clock) and the late join.
    fn marks(&self, after: f64) -> Vec<f64> {
        let mut m: Vec<f64> = self
            .plan
            .iter()
            .filter(|p| !matches!(p.step, Step::SpawnCoordinator | Step::ContCoordinator))
            .map(|p| p.t)
            .collect();
        if self.s.swarm.late_join > 0 {
            m.push(self.s.swarm.late_join_at);
        }
        m.retain(|&t| t >= after);
        m.sort_by(f64::total_cmp);
        m.dedup();
        m
    }

    fn spawn_coordinator(&mut self, resume: bool) -> Result<()> {
        let after = if resume {
            self.last_tick as f64 * self.s.plant.dt
        } else {
            0.0
        };
        let marks: Vec<String> = self.marks(after).iter().map(|t| format!("{t}")).collect();
        let mut cmd = Command::new(&self.bins.coordinator);
        cmd.arg("--run")
            .arg(self.ns.run())
            .arg("--scenario")
            .arg(&self.scenario_file)
            .arg("--epoch")
            .arg(self.epoch.to_string());
        if !marks.is_empty() {
            cmd.arg("--marks").arg(marks.join(","));
        }
        if resume {
            cmd.arg("--resume")
                .arg("--startup-timeout")
                .arg(format!("{}", self.s.runtime.coordinator_grace.min(10.0)));
        }
        let mut child = cmd
            .env(PARENT_ENV, &self.me)
            .process_group(0)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("spawning {}", self.bins.coordinator.display()))?;
        let pid = child.id().context("coordinator pid")?;
        let stdout = child.stdout.take().context("coordinator stdout")?;
        let stdin = child.stdin.take();
        let epoch = self.epoch;
        let tx = self.tx.clone();
        tokio::spawn(async move {
            let mut lines = BufReader::new(stdout).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                if tx.send(Event::Line { epoch, line }).is_err() {
                    break;
                }
            }
            let status = child.wait().await.ok().and_then(|st| st.code());
            let _ = tx.send(Event::CoordinatorExit { epoch, status });
        });
        self.coordinator = Some(CoordinatorProc { pid, epoch, stdin });
        Ok(())
    }

    /// Spawns agent `id`: at its launch slot, as a late joiner (`--join --x0`), or restarted
    /// (`--join`, position from the world).
    fn spawn_agent(&mut self, id: u32, how: Spawn) -> Result<()> {
        let (xs, ranks) = initial_layout(self.s);
        let i = id as usize;
        let mut cmd = Command::new(&self.bins.agent);
        cmd.arg("--id")
            .arg(id.to_string())
            .arg("--run")
            .arg(self.ns.run())
            .arg("--agents")
            .arg(self.s.swarm.agents.to_string());
        match how {
            Spawn::Launch => {
                cmd.arg("--x0")
                    .arg(format!("{:e}", xs[i]))
                    .arg("--rank")
                    .arg(ranks[i].to_string());
            }
            Spawn::Late => {
                cmd.arg("--join").arg("--x0").arg(format!("{:e}", xs[i]));
            }
            Spawn::Restart => {
                cmd.arg("--join");
            }
        }
        if self.s.runtime.sync == SyncMode::Free {
            cmd.arg("--free-rate")
                .arg(self.s.runtime.rate_hz.to_string());
        }
        let mut child = cmd
            .env(PARENT_ENV, &self.me)
            .process_group(0)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("spawning agent {id} ({})", self.bins.agent.display()))?;
        let pid = child.id().context("agent pid")?;
        self.agents.insert(id, pid);
        self.running += 1;
        let tx = self.tx.clone();
        tokio::spawn(async move {
            let mut stats = None;
            if let Some(so) = child.stdout.take() {
                let mut lines = BufReader::new(so).lines();
                while let Ok(Some(l)) = lines.next_line().await {
                    stats = Some(l);
                }
            }
            let status = child.wait().await.ok().and_then(|st| st.code());
            let _ = tx.send(Event::Agent {
                id,
                pid,
                status,
                stats,
            });
        });
        Ok(())
    }

    fn signal_coordinator(&self, sig: Signal) {
        if let Some(c) = &self.coordinator {
            let _ = killpg(Pid::from_raw(c.pid as i32), sig);
        }
    }

    fn signal_agents(&self, sig: Signal) {
        for &pid in self.agents.values() {
            let _ = killpg(Pid::from_raw(pid as i32), sig);
        }
    }

    fn signal_all(&self, sig: Signal) {
        self.signal_coordinator(sig);
        self.signal_agents(sig);
    }

    /// Agent process `pid` (id `id`) exited, saying `stats` last.
    fn reaped(&mut self, id: u32, pid: u32, stats: Option<String>) {
        self.running = self.running.saturating_sub(1);
        if self.agents.get(&id) == Some(&pid) {
            self.agents.remove(&id);
        }
        if let Some(l) = stats {
            self.agent_stats.entry(id).or_default().push(l);
        }
    }

    /// Waits (up to `limit`) until every child was reaped; keeps their last lines.
    async fn reap(&mut self, limit: Duration) {
        let until = Instant::now() + limit;
        while (self.running > 0 || self.coordinator.is_some()) && Instant::now() < until {
            match tokio::time::timeout_at(until.into(), self.rx.recv()).await {
                Ok(Some(Event::Agent { id, pid, stats, .. })) => self.reaped(id, pid, stats),
                Ok(Some(Event::CoordinatorExit { .. })) => self.coordinator = None,
                Ok(Some(Event::Line { .. })) => {}
                _ => break,
            }
        }
    }

    /// Last resort, on every exit path: SIGKILL to every child not reaped yet (reaped ones
    /// are forgotten, so a recycled pid is never hit).
    fn kill_all(&mut self) {
        self.signal_all(Signal::SIGKILL);
    }

    async fn go_ahead(&mut self) {
        if let Some(stdin) = self.coordinator.as_mut().and_then(|c| c.stdin.as_mut()) {
            if stdin.write_all(b"go\n").await.is_err() || stdin.flush().await.is_err() {
                tracing::debug!("coordinator stdin closed");
            }
        }
    }

    /// Applies every planned step due at scenario time `t` (a mark).
    async fn apply_due(&mut self, t: f64) -> Result<()> {
        for i in 0..self.plan.len() {
            let p = self.plan[i];
            if self.done[i] || p.t > t + 1e-9 {
                continue;
            }
            if matches!(p.step, Step::SpawnCoordinator | Step::ContCoordinator) {
                continue; // timed by the wall clock once its kill/stop happened
            }
            self.apply(i).await?;
        }
        if self.s.swarm.late_join > 0 && !self.late_spawned && t + 1e-9 >= self.s.swarm.late_join_at
        {
            self.late_spawned = true;
            let n = self.s.swarm.agents as u32;
            for id in n - self.s.swarm.late_join as u32..n {
                self.spawn_agent(id, Spawn::Late)?;
            }
            tracing::info!("late join: {} agents at t={t:.3}", self.s.swarm.late_join);
        }
        Ok(())
    }

    /// The wall-clock duration of `dt_scenario` scenario time at the world's nominal pace.
    fn wall_of(&self, dt_scenario: f64) -> Duration {
        let pace = self.s.plant.dt * self.s.runtime.rate_hz;
        Duration::from_secs_f64((dt_scenario / pace).clamp(0.0, 3600.0))
    }

    /// The coordinator-side partner of plan step `i` (its respawn or SIGCONT), if any.
    fn partner(&self, i: usize, step: Step) -> Option<usize> {
        let f = self.plan[i].fault;
        self.plan
            .iter()
            .enumerate()
            .find(|(j, p)| *j != i && p.fault == f && p.step == step && !self.done[*j])
            .map(|(j, _)| j)
    }

    async fn apply(&mut self, i: usize) -> Result<()> {
        let p = self.plan[i];
        self.done[i] = true;
        match p.step {
            Step::KillAgent(id) => {
                if let Some(&pid) = self.agents.get(&id) {
                    self.killed.insert(pid);
                    let _ = killpg(Pid::from_raw(pid as i32), Signal::SIGKILL);
                    self.stopped.remove(&id);
                }
            }
            Step::StopAgent(id) => {
                if let Some(&pid) = self.agents.get(&id) {
                    let _ = killpg(Pid::from_raw(pid as i32), Signal::SIGSTOP);
                    self.stopped.insert(id);
                }
            }
            Step::ContAgent(id) => {
                if let Some(&pid) = self.agents.get(&id) {
                    let _ = killpg(Pid::from_raw(pid as i32), Signal::SIGCONT);
                    self.stopped.remove(&id);
                }
            }
            Step::SpawnAgent(id) => self.spawn_agent(id, Spawn::Restart)?,
            Step::KillCoordinator => {
                if let Some(c) = &self.coordinator {
                    self.killed.insert(c.pid);
                }
                self.signal_coordinator(Signal::SIGKILL);
                if let Some(j) = self.partner(i, Step::SpawnCoordinator) {
                    let when = Instant::now() + self.wall_of(self.plan[j].t - p.t);
                    self.timers.push((when, j));
                }
            }
            Step::StopCoordinator => {
                self.signal_coordinator(Signal::SIGSTOP);
                self.coordinator_stopped = true;
                if let Some(j) = self.partner(i, Step::ContCoordinator) {
                    let when = Instant::now() + self.wall_of(self.plan[j].t - p.t);
                    self.timers.push((when, j));
                }
            }
            Step::ContCoordinator => {
                self.signal_coordinator(Signal::SIGCONT);
                self.coordinator_stopped = false;
            }
            Step::SpawnCoordinator => {
                if self.coordinator.is_some() {
                    // the old incarnation has not been reaped yet: retry shortly
                    self.done[i] = false;
                    self.timers
                        .push((Instant::now() + Duration::from_millis(20), i));
                    return Ok(());
                }
                self.epoch += 1;
                self.spawn_coordinator(true)?;
            }
        }
        self.log.applied(p);
        Ok(())
    }

    /// Whether a respawn of the coordinator is still to come.
    fn respawn_pending(&self) -> bool {
        self.timers
            .iter()
            .any(|&(_, j)| self.plan[j].step == Step::SpawnCoordinator)
    }

    async fn run(&mut self) -> Result<Ended> {
        self.spawn_coordinator(false)?;
        let mut final_report: Option<Report> = None;
        let mut note = None;
        let mut failed = false;
        let mut agents_started = false;
        let mut interrupts = 0;
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        // set when the coordinator is gone for good: agents stop by themselves within their
        // grace; after that (and ours) they are stopped
        let mut lost_at: Option<Instant> = None;
        loop {
            let coordinator_gone = self.coordinator.is_none() && !self.respawn_pending();
            if coordinator_gone && self.running == 0 {
                break;
            }
            let next_timer = self.timers.iter().map(|&(w, _)| w).min();
            let agent_grace = Duration::from_secs_f64(self.s.runtime.coordinator_grace) + GRACE;
            tokio::select! {
                ev = self.rx.recv() => {
                    let Some(ev) = ev else { break };
                    match ev {
                        Event::Line { epoch, line } => {
                            if epoch != self.epoch { continue; }
                            match serde_json::from_str::<Report>(&line) {
                                Ok(Report::Ready { .. }) if !agents_started => {
                                    agents_started = true;
                                    let n = self.s.swarm.agents - self.s.swarm.late_join;
                                    for id in 0..n as u32 {
                                        self.spawn_agent(id, Spawn::Launch)?;
                                    }
                                }
                                Ok(Report::Started { startup_s }) if !self.run_started => {
                                    self.run_started = true;
                                    self.startup_s = startup_s;
                                    self.sample_resources();
                                }
                                Ok(Report::Obs { tick, t, kl, min_gap, mass_err, mass_err_window, n_live }) => {
                                    self.last_tick = self.last_tick.max(tick);
                                    (self.progress)(Progress { t, t_final: self.s.plant.t_final, kl, n_live });
                                    self.series.push(Observation { tick, t, kl, min_gap, mass_err, mass_err_window, n_live });
                                    if self.series.len().is_multiple_of(10) {
                                        self.sample_peak();
                                    }
                                }
                                Ok(Report::Mark { tick, t }) => {
                                    self.last_tick = self.last_tick.max(tick);
                                    self.apply_due(t).await?;
                                    self.go_ahead().await;
                                }
                                Ok(Report::Agents { event, ids, t, n_live, .. }) => {
                                    if matches!(event, AgentEvent::Joined | AgentEvent::Rejoined) {
                                        tracing::info!("coordinator: agents {ids:?} {event:?} at t={t:.3}, {n_live} live");
                                    } else {
                                        tracing::warn!("coordinator: agents {ids:?} {event:?} at t={t:.3}, {n_live} live");
                                    }
                                    self.log.noticed(Noticed { event, ids, t, n_live, at: Instant::now() });
                                }
                                Ok(Report::Resumed { tick, t, agents }) => {
                                    tracing::info!("coordinator {} resumed at t={t:.3} from {agents} agents", self.epoch);
                                    self.last_tick = self.last_tick.max(tick);
                                    self.log.resumed(t);
                                }
                                Ok(f @ Report::Final { .. }) => {
                                    self.final_at = Some(Instant::now());
                                    final_report = Some(f);
                                    // stopped agents must run to see the stop tick
                                    self.signal_agents(Signal::SIGCONT);
                                    self.stopped.clear();
                                }
                                Ok(_) => {}
                                Err(_) => tracing::debug!("coordinator: {line}"),
                            }
                        }
                        Event::CoordinatorExit { epoch, status } => {
                            if self.coordinator.as_ref().is_some_and(|c| c.epoch == epoch) {
                                let pid = self.coordinator.as_ref().map(|c| c.pid);
                                self.coordinator = None;
                                if final_report.is_none() && !self.respawn_pending() {
                                    let on_purpose = pid.is_some_and(|p| self.killed.contains(&p));
                                    failed |= !on_purpose && interrupts == 0;
                                    let why = if on_purpose { "killed by a fault" } else { "exited" };
                                    note = Some(format!(
                                        "the coordinator {why} (status {status:?}) at tick {} without a final report; agents held and stopped by themselves",
                                        self.last_tick
                                    ));
                                    if !self.run_started {
                                        self.signal_all(Signal::SIGTERM);
                                        bail!("the coordinator exited ({status:?}) before the run started; see its stderr above");
                                    }
                                    lost_at = Some(Instant::now());
                                    // a stopped agent cannot notice anything
                                    self.signal_agents(Signal::SIGCONT);
                                }
                            }
                        }
                        Event::Agent { id, pid, status, stats } => {
                            self.reaped(id, pid, stats);
                            // exit 4: the agent stopped by itself after losing the coordinator
                            let expected = self.killed.contains(&pid)
                                || (status == Some(4) && lost_at.is_some());
                            if status != Some(0) && !expected {
                                self.agent_failures.push((id, status));
                                if !self.run_started {
                                    // a missing or crashed agent before the start: no point waiting
                                    self.signal_all(Signal::SIGTERM);
                                    tokio::time::sleep(Duration::from_millis(200)).await;
                                    bail!("agent {id} exited with status {status:?} before the run started; see its stderr above");
                                }
                            }
                        }
                    }
                }
                _ = async {
                    match next_timer {
                        Some(w) => tokio::time::sleep_until(w.into()).await,
                        None => std::future::pending::<()>().await,
                    }
                } => {
                    let now = Instant::now();
                    let due: Vec<usize> = self.timers.iter().filter(|&&(w, _)| w <= now).map(|&(_, j)| j).collect();
                    self.timers.retain(|&(w, _)| w > now);
                    for j in due {
                        self.apply(j).await?;
                    }
                }
                _ = async {
                    // Ctrl-C, or SIGTERM from whoever runs us: the same staged, cooperative stop
                    match terminate.as_mut() {
                        Some(t) => tokio::select! { _ = tokio::signal::ctrl_c() => {}, _ = t.recv() => {} },
                        None => { let _ = tokio::signal::ctrl_c().await; }
                    }
                } => {
                    interrupts += 1;
                    if interrupts == 1 {
                        eprintln!("\nstopping (Ctrl-C again to kill)…");
                        // no more faults; a stopped process must run to stop
                        self.timers.clear();
                        self.signal_all(Signal::SIGCONT);
                        if self.coordinator.is_some() {
                            self.signal_coordinator(Signal::SIGINT);
                        } else {
                            note.get_or_insert_with(|| "interrupted while the coordinator was down".into());
                            self.signal_agents(Signal::SIGTERM);
                        }
                    } else {
                        self.signal_all(Signal::SIGKILL);
                    }
                }
                _ = tokio::time::sleep(GRACE), if final_report.is_some() && self.coordinator.is_none() => {
                    self.staged_stop().await;
                    break;
                }
                _ = async {
                    match lost_at {
                        Some(at) => tokio::time::sleep_until((at + agent_grace).into()).await,
                        None => std::future::pending::<()>().await,
                    }
                } => {
                    tracing::warn!("agents still running {agent_grace:?} after the coordinator was lost; stopping them");
                    self.staged_stop().await;
                    break;
                }
            }
        }
        Ok(Ended {
            final_report,
            note,
            failed,
        })
    }

    /// Staged stop: whoever is still here gets SIGTERM, then SIGKILL; their last lines are
    /// kept.
    async fn staged_stop(&mut self) {
        self.signal_all(Signal::SIGCONT);
        self.signal_all(Signal::SIGTERM);
        let until = Instant::now() + GRACE;
        while self.running > 0 && Instant::now() < until {
            match tokio::time::timeout_at(until.into(), self.rx.recv()).await {
                Ok(Some(Event::Agent { id, pid, stats, .. })) => self.reaped(id, pid, stats),
                Ok(Some(_)) => {}
                _ => break,
            }
        }
        self.signal_all(Signal::SIGKILL);
        tokio::time::sleep(Duration::from_millis(100)).await;
        while let Ok(ev) = self.rx.try_recv() {
            match ev {
                Event::Agent { id, pid, stats, .. } => self.reaped(id, pid, stats),
                Event::CoordinatorExit { .. } => self.coordinator = None,
                Event::Line { .. } => {}
            }
        }
    }

    /// The coordinator's descriptors and memory grow after the first ticks (lazy connections):
    /// keep their maximum over the run, sampled every 1 time unit.
    fn sample_peak(&mut self) {
        let (Some(r), Some(c)) = (self.resources.as_mut(), self.coordinator.as_ref()) else {
            return;
        };
        let (fds, rss) = ringswarm_proto::guard::resources(c.pid);
        r.coordinator_fds = r.coordinator_fds.max(fds);
        r.coordinator_rss_kb = r.coordinator_rss_kb.max(rss);
    }

    fn sample_resources(&mut self) {
        use ringswarm_proto::guard::resources;
        let c = self
            .coordinator
            .as_ref()
            .map(|c| resources(c.pid))
            .unwrap_or_default();
        let a = self
            .agents
            .values()
            .next()
            .map(|&p| resources(p))
            .unwrap_or_default();
        let total = self.agents.values().map(|&p| resources(p).1).sum();
        self.resources = Some(crate::report::Resources {
            coordinator_fds: c.0,
            coordinator_rss_kb: c.1,
            agent_fds: a.0,
            agent_rss_kb: a.1,
            agents_rss_kb_total: total,
        });
    }

    /// The run's record: from the coordinator's final report, or — when it never came (the
    /// coordinator was lost) — from the monitor series and the agents' own last words.
    fn record(&mut self, ended: Ended, specs: &[FaultSpec]) -> RunRecord {
        let s = self.s;
        let lines: Vec<serde_json::Value> = self
            .agent_stats
            .values()
            .flatten()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect();
        let (mut ticks_sum, mut entries, mut neighbours) = (0u64, 0u64, 0u64);
        let (mut stale_mean_sum, mut stale_max, mut latencies) = (0.0, 0u64, Vec::new());
        for v in &lines {
            ticks_sum += v["ticks"].as_u64().unwrap_or(0);
            entries += v["entries_read"].as_u64().unwrap_or(0);
            neighbours += v["neighbours"].as_u64().unwrap_or(0);
            stale_mean_sum += v["stale_ticks_mean"].as_f64().unwrap_or(0.0);
            stale_max = stale_max.max(v["stale_ticks_max"].as_u64().unwrap_or(0));
            if let Some(a) = v["latency_us"].as_array() {
                latencies.extend(a.iter().filter_map(|x| x.as_f64()));
            }
        }
        let per = |v: u64| {
            if ticks_sum > 0 {
                v as f64 / ticks_sum as f64
            } else {
                0.0
            }
        };
        let wall = self.started.elapsed().as_secs_f64();
        let (mut rec, complete, stale, mass_err_max) = match ended.final_report {
            Some(Report::Final {
                complete,
                ticks,
                wall_s: _,
                tick_ms_p50,
                tick_ms_p99,
                tick_ms_max,
                mass_err_max,
                stale,
                final_positions,
                rho,
                rho_d,
            }) => (
                finish(
                    s,
                    "processes",
                    std::mem::take(&mut self.series),
                    final_positions,
                    ticks,
                    wall,
                    Percentiles {
                        p50: tick_ms_p50,
                        p99: tick_ms_p99,
                        max: tick_ms_max,
                    },
                    (per(entries), per(neighbours)),
                    rho,
                    rho_d,
                ),
                complete,
                stale,
                mass_err_max,
            ),
            _ => {
                // the newest line of each agent that said where it is
                let mut positions: Vec<(u32, f64)> = self
                    .agent_stats
                    .iter()
                    .filter_map(|(&id, ls)| {
                        let v: serde_json::Value = serde_json::from_str(ls.last()?).ok()?;
                        Some((id, v["x"].as_f64()?))
                    })
                    .collect();
                positions.sort_by_key(|p| p.0);
                let (rho, rho_d) = density_of(s, &positions, self.last_tick);
                (
                    finish(
                        s,
                        "processes",
                        std::mem::take(&mut self.series),
                        positions,
                        self.last_tick,
                        wall,
                        Percentiles::default(),
                        (per(entries), per(neighbours)),
                        rho,
                        rho_d,
                    ),
                    false,
                    0,
                    0,
                )
            }
        };
        rec.summary.complete = complete;
        if ended.failed {
            rec.error = ended.note.clone();
        }
        rec.summary.note = ended.note;
        rec.summary.run_id = self.ns.run().to_string();
        rec.summary.startup_s = self.startup_s;
        rec.summary.shutdown_s = self.final_at.map_or(0.0, |t| t.elapsed().as_secs_f64());
        rec.summary.stale_agent_ticks = stale;
        rec.summary.resources = self.resources;
        rec.summary.fields_rejected = lines
            .iter()
            .map(|v| v["fields_rejected"].as_u64().unwrap_or(0))
            .sum();
        rec.summary.params_rejected = lines
            .iter()
            .map(|v| v["params_rejected"].as_u64().unwrap_or(0))
            .sum();
        if s.runtime.sync == SyncMode::Free {
            rec.summary.free = Some(crate::report::FreeStats {
                staleness_ticks_mean: stale_mean_sum / lines.len().max(1) as f64,
                staleness_ticks_max: stale_max,
                latency_us: Percentiles::of(&latencies),
                held_steps: lines.iter().map(|v| v["held"].as_u64().unwrap_or(0)).sum(),
            });
        }
        rec.summary.mass_coord_error_max = rec.summary.mass_coord_error_max.max(mass_err_max);
        let effects = self.log.effects(specs, &rec.timeseries);
        rec.summary.faults = specs
            .iter()
            .zip(effects)
            .map(|(f, (applied_at, effect))| crate::report::FaultRecord {
                spec: f.text.clone(),
                applied_at,
                effect,
            })
            .collect();
        if !self.agent_failures.is_empty() {
            tracing::warn!(
                "agents that did not exit cleanly: {:?}",
                self.agent_failures
            );
        }
        tracing::info!("start-up {:.2} s", self.startup_s);
        rec
    }
}

/// KDE and target for `positions` at tick `k`, as the coordinator would have reported them.
fn density_of(s: &Scenario, positions: &[(u32, f64)], k: u64) -> (Vec<f64>, Vec<f64>) {
    let mut c = Coordinator::new(s);
    let mut have = vec![false; s.swarm.agents];
    for &(id, x) in positions {
        let st = AgentState {
            id,
            x,
            ..AgentState::default()
        };
        if c.ingest(st).is_ok() {
            if let Some(h) = have.get_mut(id as usize) {
                *h = true;
            }
        }
    }
    for (id, h) in have.iter().enumerate() {
        if !h {
            c.set_live(id as u32, false);
        }
    }
    c.observe(k);
    let rho_d = c
        .mission_state()
        .map(|m| m.rho_d.clone())
        .unwrap_or_default();
    (c.density(), rho_d)
}

#[derive(Debug, Clone, Copy)]
enum Spawn {
    Launch,
    Late,
    Restart,
}
