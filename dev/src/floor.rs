//! The event-only lock-step: the floor any lock-step tick over iceoryx2 stands on.
//!
//! A tick must wake every agent once and collect one answer from each. This probe does only
//! that, on the runtime's own event services (`iox::services`: the `tick` event, the `ready`
//! event with the agent id as event id) and with the runtime's own wait path, no data and no
//! law. `bench scaling` reads every lock-step tick against it.
//!
//! What runs is what a lock-step run runs for its wake-ups ([`PATH`]): the world notifies
//! `tick` and collects the answers the way `IoxWorld::collect_states` does (its `ready`
//! listener attached once to a wait set, drained with `try_wait`, blocking in `epoll`:
//! `iox::waitset`); each agent waits the way `IoxAgent::wait_tick` does (its `tick` listener in
//! a wait set of its own, the same three calls) and runs at the agents' niceness
//! (`runtime.agent_nice`, `--agent-nice`), as `ringswarm-agent` does. Each process reports
//! its niceness and whether it holds an epoll instance, so a row shows the path it measured.
//!
//! Two shapes of the wake-up ([`Tree`]): the serial floor (the world's one `notify` sends one
//! datagram per agent, serially, from its own thread), and a wake-up tree (the world notifies
//! only the roots; every agent with children first notifies its own group's event service
//! `tick-g<id>`, then answers). The tree asks whether the world's serial fan-out, preempted by
//! each agent it wakes on 2 cores, is what bounds the floor. Every agent still answers the world
//! directly on `ready`.
//!
//! Processes: the bench spawns `ringswarm-dev floor-world`, which spawns N
//! `ringswarm-dev floor-agent` children (each its own process group, with the orphan guard),
//! creates the services in a fresh run namespace, times `ticks` rounds after a warm-up, stops
//! the agents, reaps them, removes the namespace and prints one JSON line.
use anyhow::{bail, Context, Result};
use iceoryx2::prelude::{ipc, EventId};
use iceoryx2::service::port_factory::event::PortFactory;
use ringswarm_rt::guard::PARENT_ENV;
use ringswarm_rt::stats::{DurationHist, Summary};
use ringswarm_transport::iox::wake::WakePage;
use ringswarm_transport::iox::{names, waitset, EventSpec, RunNamespace, Services, Wakeup, SLACK};
use serde::{Deserialize, Serialize};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::str::FromStr;
use std::time::{Duration, Instant};

/// Event id on `tick` (and on every group service) that asks floor agents to exit.
const STOP: usize = 1;
/// Rounds run and discarded before timing (the first pays lazy connection set-up).
const WARMUP: usize = 50;
/// How long an agent retries opening the services, and waits for a tick.
const PATIENCE: Duration = Duration::from_secs(60);
/// Deepest wake-up tree `--floor-tree` accepts (`k^levels` must stay far from overflow).
const MAX_LEVELS: usize = 4;

/// The code path the floor runs, for the bench's rows and docs.
pub const PATH: &str = "tick event → N agent processes at runtime.agent_nice, each waiting as \
IoxAgent::wait_tick does (wait set + try_wait) → ready event, collected as \
IoxWorld::collect_states does (wait set + try_wait); no data, no law";

/// The code path of the floor with `runtime.wakeup = "shm"`.
pub const PATH_SHM: &str = "tick word → one FUTEX_WAKE for N agent processes at \
runtime.agent_nice, each waiting as IoxAgent::wait_tick does with runtime.wakeup = shm \
(FUTEX_WAIT on the tick word) → ready counter, the last missing answer waking the world as \
IoxWorld::collect_states does (FUTEX_WAIT on the counter); no data, no law";

/// The niceness a lock-step run gives its agents (`runtime.agent_nice`'s default).
fn default_agent_nice() -> u64 {
    ringswarm_proto::scenario::Runtime::default().agent_nice
}

/// The shape of the wake-up: `levels = 0` is the serial floor (every agent a root, woken by
/// the world). With `levels = L ≥ 1` and fan-out `k`, agent `i`'s level is the largest `ℓ ≤ L`
/// with `k^ℓ | i`; the roots (level L, `i % k^L == 0`) are woken by the world, every other agent
/// by its parent `i − (i mod k^(ℓ+1))`. So `L = 1` is groups of k consecutive ids led by the
/// first, and `L = 2` also groups k group leaders under a super-leader. A pure function of
/// (N, k, L): the world and each agent derive the same tree from their command lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tree {
    pub fanout: usize,
    pub levels: usize,
}

impl Tree {
    /// The serial floor.
    pub const SERIAL: Tree = Tree {
        fanout: 0,
        levels: 0,
    };

    pub fn new(fanout: usize, levels: usize) -> Result<Self> {
        anyhow::ensure!(
            levels <= MAX_LEVELS,
            "tree levels {levels}: at most {MAX_LEVELS}"
        );
        anyhow::ensure!(
            levels == 0 || (2..=10_000).contains(&fanout),
            "tree fan-out {fanout}: allowed 2..=10000"
        );
        Ok(Self { fanout, levels })
    }

    pub fn is_serial(&self) -> bool {
        self.levels == 0
    }

    /// `k^e`, saturating (beyond N every power behaves the same).
    fn pow(&self, e: usize) -> usize {
        (0..e).fold(1usize, |p, _| p.saturating_mul(self.fanout))
    }

    fn level(&self, i: usize) -> usize {
        (1..=self.levels)
            .rev()
            .find(|&l| i.is_multiple_of(self.pow(l)))
            .unwrap_or(0)
    }

    /// Who wakes agent `i`: `None` for the world.
    pub fn parent(&self, i: usize) -> Option<usize> {
        let l = self.level(i);
        (l < self.levels).then(|| i - i % self.pow(l + 1))
    }

    /// Whom agent `i` wakes, among `0..n`.
    pub fn children(&self, i: usize, n: usize) -> Vec<usize> {
        let mut out = Vec::new();
        for m in 0..self.level(i) {
            let step = self.pow(m);
            for t in 1..self.fanout {
                match t.checked_mul(step).and_then(|d| i.checked_add(d)) {
                    Some(j) if j < n => out.push(j),
                    _ => break,
                }
            }
        }
        out
    }

    /// How many agents the world itself wakes.
    pub fn roots(&self, n: usize) -> usize {
        n.div_ceil(self.pow(self.levels))
    }

    /// The world's `tick` event: the runtime's, with one listener per root.
    fn tick_spec(&self, svc: &Services, n: usize) -> EventSpec {
        EventSpec {
            max_listeners: self.roots(n) + SLACK,
            ..svc.tick_event()
        }
    }

    /// `tick-g<p>`: agent `p` → its children, sized for them (`p`'s node and the world's, which
    /// creates it, beside theirs).
    fn group_spec(&self, p: usize, n: usize) -> EventSpec {
        let children = self.children(p, n).len();
        EventSpec {
            what: format!("{}-g{p}", names::TICK),
            max_notifiers: 1 + SLACK,
            max_listeners: children + SLACK,
            max_nodes: children + 2 + SLACK,
            max_event_id: Some(STOP),
        }
    }
}

/// A `--floor-tree` entry: `K`, `sqrt` (⌈√N⌉ for each N), each optionally `xL` for L levels
/// (default 1): `4`, `10`, `sqrt`, `4x2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TreeSpec {
    /// `None`: ⌈√N⌉.
    pub fanout: Option<usize>,
    pub levels: usize,
}

impl TreeSpec {
    /// The tree for `n` agents (⌈√N⌉ at least 2).
    pub fn at(&self, n: usize) -> Result<Tree> {
        let k = self
            .fanout
            .unwrap_or_else(|| ((n as f64).sqrt().ceil() as usize).max(2));
        Tree::new(k, self.levels)
    }

    /// The row's transport: `event-tree-k4`, `event-tree-sqrt`, `event-tree-k4x2`.
    pub fn label(&self) -> String {
        let k = self.fanout.map_or("sqrt".to_string(), |k| format!("k{k}"));
        match self.levels {
            1 => format!("event-tree-{k}"),
            l => format!("event-tree-{k}x{l}"),
        }
    }
}

impl FromStr for TreeSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (k, l) = s.split_once('x').unwrap_or((s, "1"));
        let levels: usize = l
            .parse()
            .map_err(|_| format!("{s:?}: levels {l:?} is not a number"))?;
        if !(1..=MAX_LEVELS).contains(&levels) {
            return Err(format!("{s:?}: levels 1..={MAX_LEVELS}"));
        }
        let fanout = match k {
            "sqrt" => None,
            k => match k.parse::<usize>() {
                Ok(k) if (2..=10_000).contains(&k) => Some(k),
                _ => return Err(format!("{s:?}: fan-out must be 2..=10000 or sqrt")),
            },
        };
        Ok(Self { fanout, levels })
    }
}

/// Flags of `ringswarm-dev floor-world`.
#[derive(clap::Args, Debug, Clone)]
pub struct WorldArgs {
    #[arg(long)]
    pub agents: usize,
    #[arg(long, default_value_t = 500)]
    pub ticks: usize,
    /// Wake-up tree fan-out (with `--tree-levels` ≥ 1).
    #[arg(long, default_value_t = 0)]
    pub tree_fanout: usize,
    /// Wake-up tree depth; 0: the serial floor.
    #[arg(long, default_value_t = 0)]
    pub tree_levels: usize,
    /// Run id (default: a fresh one); lets a test check what the run left behind.
    #[arg(long)]
    pub run: Option<String>,
    /// How long one round may take before the probe fails, ms.
    #[arg(long, default_value_t = 60_000)]
    pub patience_ms: u64,
    /// Niceness the agents add to the one they inherit, as `runtime.agent_nice` (0..=19).
    #[arg(long, default_value_t = default_agent_nice())]
    pub agent_nice: u64,
    /// Put the world under `SCHED_FIFO`, as `runtime.world_sched = "fifo"` does.
    #[arg(long)]
    pub world_fifo: bool,
    /// How the wake-ups travel, as `runtime.wakeup`: socket (the event services) or shm
    /// (the futex page; serial only).
    #[arg(long, default_value = "socket")]
    pub wakeup: Wakeup,
}

/// Flags of `ringswarm-dev floor-agent`.
#[derive(clap::Args, Debug, Clone)]
pub struct AgentArgs {
    #[arg(long)]
    pub run: String,
    #[arg(long)]
    pub id: usize,
    #[arg(long)]
    pub agents: usize,
    #[arg(long, default_value_t = 0)]
    pub tree_fanout: usize,
    #[arg(long, default_value_t = 0)]
    pub tree_levels: usize,
    /// Niceness to add first thing, as `ringswarm-agent --nice`.
    #[arg(long, default_value_t = 0)]
    pub nice: u64,
    #[arg(long, default_value = "socket")]
    pub wakeup: Wakeup,
    /// Rounds the world runs after the hello (`--wakeup shm`: the next wake-up is the stop).
    #[arg(long, default_value_t = 0)]
    pub rounds: usize,
}

/// What `floor-world` prints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FloorResult {
    pub agents: usize,
    /// Tree fan-out and depth (0 levels: the serial floor).
    #[serde(default)]
    pub fanout: usize,
    #[serde(default)]
    pub levels: usize,
    /// Notify all → all answers in, per round.
    pub tick: Summary,
    pub startup_s: f64,
    /// (world + Σ agents) CPU over the timed rounds / (N × rounds), µs: what waking and
    /// answering alone cost, the floor of `cpu_us_per_agent_tick`.
    #[serde(default)]
    pub cpu_us_per_agent_tick: Option<f64>,
    /// Rounds the world ran (warm-up, timed, and the start-up hello) and the answers it
    /// counted, one per agent per round: `answers == agents × rounds` or the probe failed.
    #[serde(default)]
    pub rounds: u64,
    #[serde(default)]
    pub answers: u64,
    /// The world's own CPU per timed round, µs: the serial fan-out's cost on its thread.
    #[serde(default)]
    pub world_cpu_us_per_tick: Option<f64>,
    /// The world's involuntary context switches per timed round: how often the agents it
    /// woke took its core from it.
    #[serde(default)]
    pub world_preempted_per_tick: Option<f64>,
    /// Time inside the world's `notify` per timed round.
    #[serde(default)]
    pub notify: Option<Summary>,
    /// Share of the timed wake-ups of agents with children that ran on another CPU than the
    /// world's (sampled right after its `notify`): whether the tree's forwarding runs beside
    /// the world's fan-out or after it.
    #[serde(default)]
    pub forwarders_on_other_cpu: Option<f64>,
    /// The niceness the agents asked for (`--agent-nice`) and the lowest and highest one they
    /// reported running at.
    #[serde(default)]
    pub agent_nice: Option<u64>,
    #[serde(default)]
    pub agents_nice_range: Option<(i32, i32)>,
    /// Agents that reported holding an epoll instance (their wait set), and whether the world
    /// does: every process waiting the runtime's way has one.
    #[serde(default)]
    pub agents_in_epoll: Option<usize>,
    #[serde(default)]
    pub world_in_epoll: Option<bool>,
    /// Whether the world ran under `SCHED_FIFO`.
    #[serde(default)]
    pub world_fifo: Option<bool>,
    /// `socket` or `shm` (`runtime.wakeup`).
    #[serde(default)]
    pub wakeup: Option<String>,
}

/// What a floor agent prints when told to stop: its CPU over the timed rounds, (agents with
/// children only) the CPU it ran on at each timed wake-up, its niceness, and whether it holds
/// an epoll instance.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct AgentReport {
    cpu_s: f64,
    #[serde(default)]
    cpus: Vec<u16>,
    #[serde(default)]
    nice: Option<i32>,
    #[serde(default)]
    epoll: bool,
}

/// How the floor's processes are scheduled: as the lock-step run they are compared with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sched {
    /// `runtime.agent_nice`.
    pub agent_nice: u64,
    /// `runtime.world_sched = "fifo"`.
    pub world_fifo: bool,
    /// `runtime.wakeup`.
    pub wakeup: Wakeup,
}

impl Default for Sched {
    fn default() -> Self {
        Self {
            agent_nice: default_agent_nice(),
            world_fifo: false,
            wakeup: Wakeup::Socket,
        }
    }
}

/// This process's niceness.
fn own_nice() -> Option<i32> {
    rustix::process::getpriority_process(None).ok()
}

/// Whether this process holds an epoll instance (a wait set's), from its descriptors' links.
fn holds_epoll() -> bool {
    std::fs::read_dir("/proc/self/fd").is_ok_and(|rd| {
        rd.flatten().any(|e| {
            std::fs::read_link(e.path())
                .is_ok_and(|l| l.to_string_lossy() == "anon_inode:[eventpoll]")
        })
    })
}

/// Runs the probe for `agents` with wake-up `tree`, scheduled as `sched`, in a child
/// `floor-world` process.
pub fn measure(agents: usize, ticks: usize, tree: Tree, sched: Sched) -> Result<FloorResult> {
    let exe = ringswarm_rt::run::binary("ringswarm-dev")?;
    let mut cmd = Command::new(exe);
    cmd.args(["floor-world", "--agents"])
        .arg(agents.to_string())
        .arg("--ticks")
        .arg(ticks.to_string())
        .arg("--tree-fanout")
        .arg(tree.fanout.to_string())
        .arg("--tree-levels")
        .arg(tree.levels.to_string())
        .arg("--agent-nice")
        .arg(sched.agent_nice.to_string())
        .arg("--wakeup")
        .arg(sched.wakeup.as_str());
    if sched.world_fifo {
        cmd.arg("--world-fifo");
    }
    let out = cmd
        .env(PARENT_ENV, std::process::id().to_string())
        .stdin(Stdio::null())
        .stderr(Stdio::inherit())
        .output()
        .context("running the event-only floor")?;
    if !out.status.success() {
        bail!("event-only floor at N = {agents}, {tree:?}: {}", out.status);
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().context("floor-world printed nothing")?;
    serde_json::from_str(line).with_context(|| format!("floor-world printed {line:?}"))
}

/// Kills and reaps the agents when dropped, whatever happened.
struct Agents(Vec<Child>);

impl Drop for Agents {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Removes the namespace when dropped (after the agents: declared first, dropped last).
struct Namespace(RunNamespace);

impl Drop for Namespace {
    fn drop(&mut self) {
        if let Err(e) = self.0.remove_all() {
            tracing::warn!("floor: removing {}: {e}", self.0.run());
        }
    }
}

/// CPU seconds and involuntary context switches of this process so far.
fn usage() -> Result<(f64, i64)> {
    use nix::sys::resource::{getrusage, UsageWho};
    let u = getrusage(UsageWho::RUSAGE_SELF)?;
    Ok((
        ringswarm_rt::machine::cpu_seconds()?,
        u.involuntary_context_switches() as i64,
    ))
}

/// The CPU this thread runs on (`u16::MAX` where it cannot be told).
fn this_cpu() -> u16 {
    nix::sched::sched_getcpu().map_or(u16::MAX, |c| c.min(u16::MAX as usize - 1) as u16)
}

fn create(
    spec: &EventSpec,
    node: &iceoryx2::node::Node<ipc::Service>,
    ns: &RunNamespace,
) -> Result<PortFactory<ipc::Service>> {
    spec.builder(node, ns)?
        .create()
        .map_err(|e| anyhow::anyhow!("creating {}: {e}", spec.name(ns)))
}

/// `floor-world`: the coordinator of the probe.
pub fn world(a: &WorldArgs) -> Result<()> {
    ringswarm_rt::guard::arm(Duration::from_millis(200));
    ringswarm_rt::guard::raise_fd_limit();
    anyhow::ensure!(
        (1..=10_000).contains(&a.agents),
        "--agents {}: allowed 1..=10000",
        a.agents
    );
    let tree = Tree::new(a.tree_fanout, a.tree_levels)?;
    anyhow::ensure!(
        a.wakeup == Wakeup::Socket || tree.is_serial(),
        "--wakeup shm wakes every agent at once: no wake-up tree (--tree-levels 0)"
    );
    anyhow::ensure!(
        a.agent_nice <= 19,
        "--agent-nice {}: allowed 0..=19",
        a.agent_nice
    );
    let world_fifo = a.world_fifo && {
        match ringswarm_rt::sched::fifo_self() {
            Ok(()) => true,
            Err(e) => {
                tracing::warn!("--world-fifo: {e}; the floor's world runs at normal priority");
                false
            }
        }
    };
    let patience = Duration::from_millis(a.patience_ms.max(1));
    let run = a
        .run
        .clone()
        .unwrap_or_else(|| format!("fl{}", ringswarm_rt::run::run_id()));
    let run: String = run
        .chars()
        .take(ringswarm_transport::iox::MAX_RUN_LEN)
        .collect();
    let ns = Namespace(RunNamespace::new(&run)?);
    ns.0.claim(std::process::id())
        .context("claiming the namespace")?;
    let started = Instant::now();
    let node = ns.0.node("coordinator")?;
    let n = a.agents;
    let svc = Services::for_agents(n);
    let tick = create(&tree.tick_spec(&svc, n), &node, &ns.0)?;
    let notifier = tick
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("tick notifier: {e}"))?;
    // the group services live as long as the world holds them
    let groups: Vec<PortFactory<ipc::Service>> = (0..n)
        .filter(|&p| !tree.children(p, n).is_empty())
        .map(|p| create(&tree.group_spec(p, n), &node, &ns.0))
        .collect::<Result<_>>()?;
    // as IoxWorld: the wake page exists before `ready` tells agents to open
    let page = match a.wakeup {
        Wakeup::Socket => None,
        Wakeup::Shm => Some(WakePage::create(&ns.0.root(), false)?),
    };
    let ready = svc
        .ready()
        .builder(&node, &ns.0)?
        .create()
        .map_err(|e| anyhow::anyhow!("creating {}: {e}", svc.ready().name(&ns.0)))?;
    let listener = ready
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("ready listener: {e}"))?;
    let ready_name = svc.ready().name(&ns.0);
    let ready_ws = waitset::attach_once(&listener, &ready_name)?;
    // the services exist before any agent starts: N processes retrying to open them would
    // keep both cores busy
    let exe = std::env::current_exe().context("locating the ringswarm-dev binary")?;
    let me = std::process::id().to_string();
    let mut agents = Agents(Vec::with_capacity(n));
    for id in 0..n {
        let child = Command::new(&exe)
            .args(["floor-agent", "--run", &run, "--id"])
            .arg(id.to_string())
            .arg("--agents")
            .arg(n.to_string())
            .arg("--tree-fanout")
            .arg(tree.fanout.to_string())
            .arg("--tree-levels")
            .arg(tree.levels.to_string())
            .arg("--nice")
            .arg(a.agent_nice.to_string())
            .arg("--wakeup")
            .arg(a.wakeup.as_str())
            .arg("--rounds")
            .arg((WARMUP + a.ticks).to_string())
            .env(PARENT_ENV, &me)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .process_group(0)
            .spawn()
            .context("spawning a floor agent")?;
        agents.0.push(child);
    }
    let mut seen = vec![0usize; n];
    let mut answers = 0u64;
    // one answer from every agent, or the round (and the probe) fails: a missing answer
    // cannot pass as a slow one. As `IoxWorld::collect_states`: drain what is pending, block
    // in the wait set, drain again.
    // with the wake page: the counter names no agent, so a round is N increments
    let mut counted = 0u32;
    let mut collect = |round: usize, seen: &mut [usize]| -> Result<()> {
        let mut got = 0;
        let until = Instant::now() + patience;
        if let Some(w) = &page {
            loop {
                let v = w.ready_seen();
                got = v.wrapping_sub(counted) as usize;
                if got >= n {
                    break;
                }
                let now = Instant::now();
                if now >= until {
                    bail!("round {round}: {got} of {n} floor agents answered within {patience:?}");
                }
                w.wait_answers(v, n - got, until - now)?;
            }
            counted = counted.wrapping_add(n as u32);
            answers += n as u64;
            return Ok(());
        }
        loop {
            let delivered = waitset::drain(&listener, &ready_name, |id| {
                let id = id.as_value();
                if id < n && seen[id] != round {
                    seen[id] = round;
                    got += 1;
                }
            })?;
            if got >= n {
                break;
            }
            // as the world: block only after a drain that delivered nothing (`iox::waitset`)
            if delivered > 0 {
                continue;
            }
            let now = Instant::now();
            if now >= until {
                let missing: Vec<usize> = (0..n).filter(|&i| seen[i] != round).take(8).collect();
                bail!(
                    "round {round}: {got} of {n} floor agents answered within {patience:?} \
                     (missing e.g. {missing:?})"
                );
            }
            // a signal interrupting the wait is a spurious wake-up: drain and look again
            waitset::wait_once(&ready_ws, until - now, &ready_name)?;
        }
        answers += got as u64;
        Ok(())
    };
    // each agent announces itself once it has opened its services
    collect(1, &mut seen)?;
    let startup_s = started.elapsed().as_secs_f64();
    let mut hist = DurationHist::new();
    let mut notify_hist = DurationHist::new();
    let mut world_cpus = Vec::with_capacity(a.ticks);
    let mut world_from = (0.0, 0);
    for r in 0..WARMUP + a.ticks {
        if r == WARMUP {
            world_from = usage()?;
        }
        let t0 = Instant::now();
        match &page {
            Some(w) => {
                w.wake_all()?;
            }
            None => {
                notifier
                    .notify()
                    .map_err(|e| anyhow::anyhow!("notify tick: {e}"))?;
            }
        }
        if r >= WARMUP {
            notify_hist.record(t0.elapsed());
            world_cpus.push(this_cpu());
        }
        collect(r + 2, &mut seen)?;
        if r >= WARMUP {
            hist.record(t0.elapsed());
        }
    }
    let world_to = usage()?;
    let rounds = (WARMUP + a.ticks + 1) as u64;
    match &page {
        // the agents counted the rounds: the next wake-up is the stop
        Some(w) => {
            w.wake_all()?;
        }
        None => {
            notifier
                .notify_with_custom_event_id(EventId::new(STOP))
                .map_err(|e| anyhow::anyhow!("notify stop: {e}"))?;
        }
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut agents_cpu = Some(0.0);
    let (mut other, mut sampled) = (0usize, 0usize);
    let mut nice_range: Option<(i32, i32)> = None;
    let mut in_epoll = 0usize;
    let world_in_epoll = holds_epoll();
    for c in &mut agents.0 {
        while c.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
        // one that has not exited by now will not report: reading its pipe would wait for it
        if c.try_wait().ok().flatten().is_none() {
            let _ = c.kill();
            let _ = c.wait();
        }
        // an agent that printed nothing leaves the CPU column empty rather than low
        let mut line = String::new();
        let report = c
            .stdout
            .take()
            .and_then(|mut so| std::io::Read::read_to_string(&mut so, &mut line).ok())
            .and_then(|_| serde_json::from_str::<AgentReport>(line.trim()).ok());
        if let Some(rep) = &report {
            if let Some(v) = rep.nice {
                nice_range = Some(nice_range.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))));
            }
            in_epoll += usize::from(rep.epoll);
            for (w, f) in world_cpus.iter().zip(&rep.cpus) {
                if *w != u16::MAX && *f != u16::MAX {
                    sampled += 1;
                    other += usize::from(w != f);
                }
            }
        }
        agents_cpu = agents_cpu.zip(report).map(|(sum, r)| sum + r.cpu_s);
    }
    drop(agents);
    let timed = a.ticks.max(1) as f64;
    let world_cpu = world_to.0 - world_from.0;
    let cpu_us_per_agent_tick =
        agents_cpu.map(|a_cpu| (world_cpu + a_cpu) * 1e6 / (n as f64 * timed));
    drop((
        ready_ws, listener, notifier, ready, groups, tick, page, node,
    ));
    println!(
        "{}",
        serde_json::to_string(&FloorResult {
            agents: n,
            fanout: tree.fanout,
            levels: tree.levels,
            tick: hist.summary(),
            startup_s,
            cpu_us_per_agent_tick,
            rounds,
            answers,
            world_cpu_us_per_tick: Some(world_cpu * 1e6 / timed),
            world_preempted_per_tick: Some((world_to.1 - world_from.1) as f64 / timed),
            notify: Some(notify_hist.summary()),
            forwarders_on_other_cpu: (sampled > 0).then(|| other as f64 / sampled as f64),
            agent_nice: Some(a.agent_nice),
            agents_nice_range: nice_range,
            agents_in_epoll: Some(in_epoll),
            world_in_epoll: Some(world_in_epoll),
            world_fifo: Some(world_fifo),
            wakeup: Some(a.wakeup.as_str().to_string()),
        })?
    );
    Ok(())
}

/// `floor-agent`: wakes on its parent's event (the world's `tick` for a root), wakes its own
/// children if it has any, answers on `ready` with its id; nothing else. Niced and waiting as
/// a runtime agent is (module docs).
pub fn agent(a: &AgentArgs) -> Result<()> {
    // first thing, as `ringswarm-agent`: every thread created later inherits it
    if a.nice > 0 {
        let by = i32::try_from(a.nice.min(19)).unwrap_or(19);
        if let Err(e) = ringswarm_rt::sched::raise_nice(by) {
            tracing::warn!("--nice {}: {e}", a.nice);
        }
    }
    ringswarm_rt::guard::arm(Duration::from_millis(200));
    let tree = Tree::new(a.tree_fanout, a.tree_levels)?;
    let n = a.agents;
    anyhow::ensure!(a.id < n, "--id {} of {n} agents", a.id);
    let ns = RunNamespace::new(&a.run)?;
    let node = ns.node(&format!("agent-{}", a.id))?;
    let svc = Services::for_agents(n);
    let wake_spec = match tree.parent(a.id) {
        None => tree.tick_spec(&svc, n),
        Some(p) => tree.group_spec(p, n),
    };
    let forward_spec = (!tree.children(a.id, n).is_empty()).then(|| tree.group_spec(a.id, n));
    let open = |spec: &EventSpec| -> Result<Result<PortFactory<ipc::Service>, String>> {
        Ok(spec.builder(&node, &ns)?.open().map_err(|e| e.to_string()))
    };
    let until = Instant::now() + PATIENCE;
    let mut pause = Duration::from_millis(5);
    let (wake, ready, forward) = loop {
        let wake = open(&wake_spec)?;
        let ready = open(&svc.ready())?;
        let forward = forward_spec.as_ref().map(open).transpose()?;
        match (wake, ready, forward) {
            (Ok(w), Ok(r), None) => break (w, r, None),
            (Ok(w), Ok(r), Some(Ok(f))) => break (w, r, Some(f)),
            _ if Instant::now() < until => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(100));
            }
            (w, r, f) => bail!(
                "opening the floor services: {:?} / {:?} / {:?}",
                w.err(),
                r.err(),
                f.and_then(|f| f.err())
            ),
        }
    };
    if a.wakeup == Wakeup::Shm {
        return agent_shm(a, &ns, ready);
    }
    let listener = wake
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("tick listener: {e}"))?;
    let wake_name = wake_spec.name(&ns);
    let wake_ws = waitset::attach_once(&listener, &wake_name)?;
    let notifier = ready
        .notifier_builder()
        .default_event_id(EventId::new(a.id))
        .create()
        .map_err(|e| anyhow::anyhow!("ready notifier: {e}"))?;
    let forwarder = forward
        .as_ref()
        .map(|f| {
            f.notifier_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("group notifier: {e}"))
        })
        .transpose()?;
    notifier
        .notify()
        .map_err(|e| anyhow::anyhow!("hello: {e}"))?;
    // CPU from the first timed round's wake-up on (the world times rounds after WARMUP)
    let (mut gos, mut cpu_from) = (0usize, 0.0);
    let mut cpus = Vec::new();
    loop {
        // as `IoxAgent::wait_tick`: drain what is pending, block in the wait set, drain again
        let (mut go, mut stop) = (false, false);
        let until = Instant::now() + PATIENCE;
        // every drain that delivers an event ends the wait (go or stop), so this blocks only
        // after a drain that delivered nothing (`iox::waitset`)
        loop {
            waitset::drain(&listener, &wake_name, |id| {
                if id.as_value() == STOP {
                    stop = true;
                } else {
                    go = true;
                }
            })?;
            let now = Instant::now();
            if go || stop || now >= until {
                break;
            }
            waitset::wait_once(&wake_ws, until - now, &wake_name)?;
        }
        if stop {
            if let Some(f) = &forwarder {
                f.notify_with_custom_event_id(EventId::new(STOP))
                    .map_err(|e| anyhow::anyhow!("forwarding stop: {e}"))?;
            }
            let cpu_s = ringswarm_rt::machine::cpu_seconds()? - cpu_from;
            let report = AgentReport {
                cpu_s,
                cpus,
                nice: own_nice(),
                epoll: holds_epoll(),
            };
            println!("{}", serde_json::to_string(&report)?);
            return Ok(());
        }
        if go {
            gos += 1;
            if gos == WARMUP + 1 {
                cpu_from = ringswarm_rt::machine::cpu_seconds()?;
            }
            // children first: their wake-ups then run beside this agent's answer
            if let Some(f) = &forwarder {
                if gos > WARMUP {
                    cpus.push(this_cpu());
                }
                f.notify()
                    .map_err(|e| anyhow::anyhow!("forwarding the tick: {e}"))?;
            }
            notifier
                .notify()
                .map_err(|e| anyhow::anyhow!("ready: {e}"))?;
        } else {
            bail!("no tick within {PATIENCE:?}");
        }
    }
}

/// `floor-agent --wakeup shm`: as `IoxAgent` with `runtime.wakeup = "shm"`, sleeps in
/// `FUTEX_WAIT` on the tick word and answers on the ready counter; after `--rounds` rounds the
/// next wake-up is the stop. `ready` is held only so the agent's node looks like a run's.
fn agent_shm(a: &AgentArgs, ns: &RunNamespace, ready: PortFactory<ipc::Service>) -> Result<()> {
    let page = WakePage::open(&ns.root())?;
    // read before the hello: the world wakes the first round only after every hello
    let mut last = page.tick_seen();
    page.hello()?;
    let (mut gos, mut cpu_from) = (0usize, 0.0);
    loop {
        let until = Instant::now() + PATIENCE;
        loop {
            let v = page.tick_seen();
            if v != last {
                last = v;
                break;
            }
            let now = Instant::now();
            if now >= until {
                bail!("no tick within {PATIENCE:?}");
            }
            page.wait_tick(last, until - now)?;
        }
        if gos >= a.rounds {
            let report = AgentReport {
                cpu_s: ringswarm_rt::machine::cpu_seconds()? - cpu_from,
                cpus: Vec::new(),
                nice: own_nice(),
                epoll: holds_epoll(),
            };
            println!("{}", serde_json::to_string(&report)?);
            drop(ready);
            return Ok(());
        }
        gos += 1;
        if gos == WARMUP + 1 {
            cpu_from = ringswarm_rt::machine::cpu_seconds()?;
        }
        page.answer()?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every agent is woken exactly once: by the world (a root) or by the one parent that
    /// lists it as a child, and a parent always has a smaller id.
    #[test]
    fn every_agent_has_one_waker() {
        for (k, l) in [(2, 1), (4, 1), (4, 2), (10, 1), (3, 3), (32, 2), (2, 4)] {
            let t = Tree::new(k, l).expect("tree");
            for n in [1, 2, 5, 30, 97, 100, 1000] {
                let mut woken = vec![0usize; n];
                let roots: Vec<usize> = (0..n).filter(|&i| t.parent(i).is_none()).collect();
                assert_eq!(roots.len(), t.roots(n), "k {k} L {l} N {n}");
                for &r in &roots {
                    woken[r] += 1;
                }
                for p in 0..n {
                    let ch = t.children(p, n);
                    assert!(ch.len() <= l * (k - 1), "k {k} L {l}: {p} has {ch:?}");
                    for c in ch {
                        assert_eq!(t.parent(c), Some(p), "k {k} L {l} N {n}: {c}");
                        assert!(c > p);
                        woken[c] += 1;
                    }
                }
                assert!(
                    woken.iter().all(|&w| w == 1),
                    "k {k} L {l} N {n}: {woken:?}"
                );
            }
        }
    }

    #[test]
    fn one_level_is_groups_of_k() {
        let t = Tree::new(4, 1).expect("tree");
        assert_eq!(t.children(0, 30), vec![1, 2, 3]);
        assert_eq!(t.children(28, 30), vec![29]);
        assert_eq!(t.parent(29), Some(28));
        assert_eq!(t.roots(30), 8);
        let two = Tree::new(4, 2).expect("tree");
        assert_eq!(two.children(0, 100), vec![1, 2, 3, 4, 8, 12]);
        assert_eq!(two.roots(100), 7);
        let serial = Tree::SERIAL;
        assert_eq!(serial.roots(100), 100);
        assert!(serial.children(0, 100).is_empty());
        assert_eq!(serial.parent(7), None);
    }

    #[test]
    fn tree_specs_parse() {
        let p = |s: &str| s.parse::<TreeSpec>();
        assert_eq!(p("4").map(|t| t.label()), Ok("event-tree-k4".to_string()));
        assert_eq!(p("sqrt").map(|t| t.label()), Ok("event-tree-sqrt".into()));
        assert_eq!(p("4x2").map(|t| t.label()), Ok("event-tree-k4x2".into()));
        assert!(p("1").is_err() && p("4x0").is_err() && p("x2").is_err() && p("4x9").is_err());
        let sqrt = p("sqrt").expect("sqrt");
        assert_eq!(sqrt.at(100).expect("tree").fanout, 10);
        assert_eq!(sqrt.at(300).expect("tree").fanout, 18);
        assert_eq!(sqrt.at(1).expect("tree").fanout, 2);
    }
}
