//! The event-only lock-step: the floor any lock-step tick over iceoryx2 stands on.
//!
//! A tick must wake every agent once and collect one answer from each. This probe does only
//! that, with the runtime's own event services (`iox::services`: the `tick` event with N
//! listeners, the `ready` event with the agent id as event id), blocking waits, no data and no
//! law. `bench scaling` reads every lock-step tick against it.
//!
//! Processes: the bench spawns `ringswarm bench floor-world`, which spawns N
//! `ringswarm bench floor-agent` children (each its own process group, with the orphan guard),
//! creates the services in a fresh run namespace, times `ticks` rounds after a warm-up, stops
//! the agents, reaps them, removes the namespace and prints one JSON line.
use anyhow::{bail, Context, Result};
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::prelude::EventId;
use ringswarm_proto::guard::PARENT_ENV;
use ringswarm_proto::iox::{RunNamespace, Services};
use ringswarm_proto::stats::{DurationHist, Summary};
use serde::{Deserialize, Serialize};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Event id on `tick` that asks floor agents to exit.
const STOP: usize = 1;
/// Rounds run and discarded before timing (the first pays lazy connection set-up).
const WARMUP: usize = 50;
/// How long an agent retries opening the services, and a round may take at most.
const PATIENCE: Duration = Duration::from_secs(60);

/// Flags of the hidden `bench floor-world`.
#[derive(clap::Args, Debug, Clone)]
pub struct WorldArgs {
    #[arg(long)]
    pub agents: usize,
    #[arg(long, default_value_t = 500)]
    pub ticks: usize,
}

/// Flags of the hidden `bench floor-agent`.
#[derive(clap::Args, Debug, Clone)]
pub struct AgentArgs {
    #[arg(long)]
    pub run: String,
    #[arg(long)]
    pub id: usize,
    #[arg(long)]
    pub agents: usize,
}

/// What `floor-world` prints.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct FloorResult {
    pub agents: usize,
    /// Notify all → all answers in, per round.
    pub tick: Summary,
    pub startup_s: f64,
    /// (world + Σ agents) CPU over the timed rounds / (N × rounds), µs: what waking and
    /// answering alone cost, the floor of `cpu_us_per_agent_tick`.
    #[serde(default)]
    pub cpu_us_per_agent_tick: Option<f64>,
}

/// What a floor agent prints when told to stop: its CPU over the timed rounds.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct AgentCpu {
    cpu_s: f64,
}

/// Runs the probe for `agents` in a child `floor-world` process.
pub fn measure(agents: usize, ticks: usize) -> Result<FloorResult> {
    let exe = std::env::current_exe().context("locating the ringswarm binary")?;
    let out = Command::new(exe)
        .args(["bench", "floor-world", "--agents"])
        .arg(agents.to_string())
        .arg("--ticks")
        .arg(ticks.to_string())
        .env(PARENT_ENV, std::process::id().to_string())
        .stdin(Stdio::null())
        .stderr(Stdio::inherit())
        .output()
        .context("running the event-only floor")?;
    if !out.status.success() {
        bail!("event-only floor at N = {agents}: {}", out.status);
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

/// `floor-world`: the coordinator of the probe.
pub fn world(a: &WorldArgs) -> Result<()> {
    ringswarm_proto::guard::arm(Duration::from_millis(200));
    ringswarm_proto::guard::raise_fd_limit();
    anyhow::ensure!(
        (1..=10_000).contains(&a.agents),
        "--agents {}: allowed 1..=10000",
        a.agents
    );
    let run = format!("fl{}", crate::processes::run_id());
    let run: String = run
        .chars()
        .take(ringswarm_proto::iox::MAX_RUN_LEN)
        .collect();
    let ns = Namespace(RunNamespace::new(&run)?);
    ns.0.claim(std::process::id())
        .context("claiming the namespace")?;
    let started = Instant::now();
    let node = ns.0.node("coordinator")?;
    let svc = Services::for_agents(a.agents);
    let tick = svc
        .tick_event()
        .builder(&node, &ns.0)?
        .create()
        .map_err(|e| anyhow::anyhow!("creating {}: {e}", svc.tick_event().name(&ns.0)))?;
    let notifier = tick
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("tick notifier: {e}"))?;
    let ready = svc
        .ready()
        .builder(&node, &ns.0)?
        .create()
        .map_err(|e| anyhow::anyhow!("creating {}: {e}", svc.ready().name(&ns.0)))?;
    let listener = ready
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("ready listener: {e}"))?;
    // the services exist before any agent starts: N processes retrying to open them would
    // keep both cores busy
    let exe = std::env::current_exe().context("locating the ringswarm binary")?;
    let me = std::process::id().to_string();
    let mut agents = Agents(Vec::with_capacity(a.agents));
    for id in 0..a.agents {
        let child = Command::new(&exe)
            .args(["bench", "floor-agent", "--run", &run, "--id"])
            .arg(id.to_string())
            .arg("--agents")
            .arg(a.agents.to_string())
            .env(PARENT_ENV, &me)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .process_group(0)
            .spawn()
            .context("spawning a floor agent")?;
        agents.0.push(child);
    }
    let n = a.agents;
    let mut seen = vec![0usize; n];
    // each agent announces itself once it has opened both services
    let collect = |round: usize, seen: &mut [usize]| -> Result<()> {
        let mut got = 0;
        let until = Instant::now() + PATIENCE;
        while got < n {
            let now = Instant::now();
            if now >= until {
                bail!("round {round}: {got} of {n} floor agents answered within {PATIENCE:?}");
            }
            match listener.timed_wait(
                |ev| {
                    let id = ev.id.as_value();
                    if id < n && seen[id] != round {
                        seen[id] = round;
                        got += 1;
                    }
                },
                until - now,
            ) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => bail!("waiting on ready: {e}"),
            }
        }
        Ok(())
    };
    collect(1, &mut seen)?;
    let startup_s = started.elapsed().as_secs_f64();
    let mut hist = DurationHist::new();
    let mut world_cpu = 0.0;
    for r in 0..WARMUP + a.ticks {
        if r == WARMUP {
            world_cpu = super::machine::cpu_seconds()?;
        }
        let t0 = Instant::now();
        notifier
            .notify()
            .map_err(|e| anyhow::anyhow!("notify tick: {e}"))?;
        collect(r + 2, &mut seen)?;
        if r >= WARMUP {
            hist.record(t0.elapsed());
        }
    }
    world_cpu = super::machine::cpu_seconds()? - world_cpu;
    notifier
        .notify_with_custom_event_id(EventId::new(STOP))
        .map_err(|e| anyhow::anyhow!("notify stop: {e}"))?;
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut agents_cpu = Some(0.0);
    for c in &mut agents.0 {
        while c.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
        // an agent that printed nothing leaves the CPU column empty rather than low
        let mut line = String::new();
        let cpu = c
            .stdout
            .take()
            .and_then(|mut so| std::io::Read::read_to_string(&mut so, &mut line).ok())
            .and_then(|_| serde_json::from_str::<AgentCpu>(line.trim()).ok());
        agents_cpu = agents_cpu.zip(cpu).map(|(sum, c)| sum + c.cpu_s);
    }
    drop(agents);
    let cpu_us_per_agent_tick =
        agents_cpu.map(|a_cpu| (world_cpu + a_cpu) * 1e6 / (n * a.ticks.max(1)) as f64);
    drop((listener, notifier, ready, tick, node));
    println!(
        "{}",
        serde_json::to_string(&FloorResult {
            agents: n,
            tick: hist.summary(),
            startup_s,
            cpu_us_per_agent_tick,
        })?
    );
    Ok(())
}

/// `floor-agent`: wakes on `tick`, answers on `ready` with its id; nothing else.
pub fn agent(a: &AgentArgs) -> Result<()> {
    ringswarm_proto::guard::arm(Duration::from_millis(200));
    let ns = RunNamespace::new(&a.run)?;
    let node = ns.node(&format!("agent-{}", a.id))?;
    let svc = Services::for_agents(a.agents);
    let until = Instant::now() + PATIENCE;
    let mut pause = Duration::from_millis(5);
    let (tick, ready) = loop {
        let tick = svc.tick_event().builder(&node, &ns)?.open();
        let ready = svc.ready().builder(&node, &ns)?.open();
        match (tick, ready) {
            (Ok(t), Ok(r)) => break (t, r),
            _ if Instant::now() < until => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(100));
            }
            (t, r) => bail!("opening the floor services: {:?} / {:?}", t.err(), r.err()),
        }
    };
    let listener = tick
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("tick listener: {e}"))?;
    let notifier = ready
        .notifier_builder()
        .default_event_id(EventId::new(a.id))
        .create()
        .map_err(|e| anyhow::anyhow!("ready notifier: {e}"))?;
    notifier
        .notify()
        .map_err(|e| anyhow::anyhow!("hello: {e}"))?;
    // CPU from the first timed round's wake-up on (the world times rounds after WARMUP)
    let (mut gos, mut cpu_from) = (0usize, 0.0);
    loop {
        let (mut go, mut stop) = (false, false);
        match listener.timed_wait(
            |ev| {
                if ev.id.as_value() == STOP {
                    stop = true;
                } else {
                    go = true;
                }
            },
            PATIENCE,
        ) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => bail!("waiting on tick: {e}"),
        }
        if stop {
            let cpu_s = super::machine::cpu_seconds()? - cpu_from;
            println!("{}", serde_json::to_string(&AgentCpu { cpu_s })?);
            return Ok(());
        }
        if go {
            gos += 1;
            if gos == WARMUP + 1 {
                cpu_from = super::machine::cpu_seconds()?;
            }
            notifier
                .notify()
                .map_err(|e| anyhow::anyhow!("ready: {e}"))?;
        } else {
            bail!("no tick within {PATIENCE:?}");
        }
    }
}
