//! `ringswarm bench scaling`: the lock-step tick over N × Δ × transport, each read against two
//! baselines measured in the same invocation: the in-process engine on the same scenario (the
//! law and the world with no IPC) and the event-only lock-step ([`floor`]: the run's wake-ups
//! on the runtime's own event services and wait path, its agents at the run's niceness, with
//! no data and no law). Every row says which code path it ran (`path`). Every processes row
//! also carries where its tick went ([`TickBreakdown`], timestamps taken inside the run), CPU
//! per agent-tick, and the memory and descriptors of the coordinator and of one agent.
use super::{median, Machine};
use crate::processes::run_processes;
use anyhow::{Context, Result};
use ringswarm::engine::run_inprocess;
use ringswarm::plot::{loglog_plot, StyledSeries};
use ringswarm::report::{RunRecord, TickBreakdown};
use ringswarm_dev::floor;
use ringswarm_proto::scenario::{Scenario, Wakeup};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// Flags of `ringswarm bench scaling`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Comma-separated swarm sizes.
    #[arg(long, value_delimiter = ',', default_value = "10,30,100,300,1000")]
    pub agents: Vec<usize>,
    /// Comma-separated sensing half-widths Δ (radians, or with `pi`: 0.1pi).
    #[arg(long, value_delimiter = ',', default_value = "0.1pi,pi")]
    pub delta: Vec<String>,
    /// Comma-separated transports (iceoryx2, iceoryx2-shm: iceoryx2 with
    /// `runtime.wakeup = "shm"`, uds).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "iceoryx2,iceoryx2-shm,uds"
    )]
    pub transport: Vec<String>,
    /// Scenario time per run (dt = 1e-3: ticks = 1000·T).
    #[arg(long, default_value_t = 0.2)]
    pub t_final: f64,
    /// Runs per case (medians over runs are reported), in rounds: each round runs every
    /// (Δ, transport) case of one N once, in turns, after one untimed warm-up run.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Timed rounds of the event-only floor per N.
    #[arg(long, default_value_t = 500)]
    pub floor_ticks: usize,
    /// Also run the event-only floor with a wake-up tree, one row per entry: fan-out K (or
    /// `sqrt`: ⌈√N⌉), optionally `xL` for L levels, e.g. `4,10,sqrt,4x2`. Off by default.
    #[arg(long, value_delimiter = ',', value_name = "K[xL]")]
    pub floor_tree: Vec<floor::TreeSpec>,
    /// Runs of each event-only floor per N, taking turns (medians are reported).
    #[arg(long, default_value_t = 1)]
    pub floor_repeats: usize,
    /// Only the event-only floors (serial and `--floor-tree`): no in-process or processes runs.
    #[arg(long)]
    pub only_floor: bool,
    /// KEY=VALUE applied to every run.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

/// One row of `bench.json`'s `scaling`.
#[derive(Debug, Clone, Serialize)]
pub struct ScalingRow {
    /// `iceoryx2`, `iceoryx2-shm` (`runtime.wakeup = "shm"`), `uds`, `inprocess` (the engine
    /// with no IPC), `event-floor`, `event-floor-shm` (its wake-ups through the futex page), or
    /// a wake-up tree floor (`event-tree-k4`, `event-tree-sqrt`, `event-tree-k4x2`).
    pub transport: String,
    /// The code path the row ran.
    pub path: String,
    pub agents: usize,
    /// Δ in radians (`null` for the event-only floor: no law).
    pub delta: Option<f64>,
    pub repeats: usize,
    pub ticks: u64,
    /// Medians over repeats of each run's percentile.
    pub tick_ms_p50: f64,
    pub tick_ms_p99: f64,
    /// Wall seconds of the tick loop per simulated second.
    pub wall_per_sim_s: f64,
    /// CPU (all processes) per agent and tick, µs.
    pub cpu_us_per_agent_tick: Option<f64>,
    /// tick_ms_p50 over the event-only floor's p50 at the same N (of the same wake-up: an
    /// `iceoryx2-shm` row over `event-floor-shm`).
    pub vs_floor: Option<f64>,
    /// tick_ms_p50 over the in-process engine's p50 on the same case.
    pub vs_inprocess: Option<f64>,
    pub startup_s: Option<f64>,
    pub coordinator_peak_fds: Option<usize>,
    pub agent_fds: Option<usize>,
    pub coordinator_rss_mb: Option<f64>,
    pub agent_rss_mb: Option<f64>,
    /// Where the tick went, from the run with the median tick p50.
    pub breakdown: Option<TickBreakdown>,
    /// The event-only floors' own figures (serial and tree rows only).
    pub floor: Option<FloorDetail>,
}

/// What an event-only floor row adds: the tree's shape and where the world's time went.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FloorDetail {
    /// 0 levels: the serial floor.
    pub fanout: usize,
    pub levels: usize,
    /// Median over repeats of (this tree's p50 / the serial floor's p50 of the same repeat).
    pub vs_serial_paired: Option<f64>,
    pub world_cpu_us_per_tick: Option<f64>,
    pub world_preempted_per_tick: Option<f64>,
    pub notify_us_p50: Option<f64>,
    pub forwarders_on_other_cpu: Option<f64>,
    /// The agents' niceness (`runtime.agent_nice`, as the runs' agents) and the range the
    /// floor's agents reported running at.
    pub agent_nice: Option<u64>,
    pub agents_nice_range: Option<(i32, i32)>,
    /// Floor agents that waited in a wait set (an epoll instance) of the N, and the world.
    pub agents_in_epoll: Option<usize>,
    pub world_in_epoll: Option<bool>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ScalingBench {
    pub name: String,
    pub machine: Machine,
    pub t_final: f64,
    pub repeats: usize,
    pub wall_s: f64,
    pub scaling: Vec<ScalingRow>,
    /// Ratios of runs of one round (seconds apart), over the rounds.
    pub paired: Vec<PairedRatio>,
}

/// One ratio of two cases of one N, taken round by round: `of` / `to` of the tick p50 of the
/// two runs of each round, so a drift of the machine's speed between rounds cancels.
#[derive(Debug, Clone, Serialize)]
pub struct PairedRatio {
    /// `limited / full` (the narrowest Δ against the widest, one transport) or
    /// `iceoryx2 / uds` (one Δ; also `iceoryx2-shm / uds`).
    pub ratio: String,
    /// The transport of a `limited / full` ratio; `null` for a transport ratio.
    pub transport: Option<String>,
    pub agents: usize,
    /// Δ of a transport ratio; `null` for `limited / full`.
    pub delta: Option<f64>,
    pub rounds: usize,
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

/// [`PairedRatio`] of the run lists `of` and `to` (one run per round each).
fn paired(
    ratio: String,
    transport: Option<String>,
    agents: usize,
    delta: Option<f64>,
    of: &[RunRecord],
    to: &[RunRecord],
) -> Option<PairedRatio> {
    let v: Vec<f64> = of
        .iter()
        .zip(to)
        .map(|(a, b)| a.summary.tick_ms.p50 / b.summary.tick_ms.p50)
        .filter(|r| r.is_finite())
        .collect();
    if v.is_empty() {
        return None;
    }
    let (min, max) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &r| {
            (lo.min(r), hi.max(r))
        });
    Some(PairedRatio {
        ratio,
        transport,
        agents,
        delta,
        rounds: v.len(),
        median: median(v),
        min,
        max,
    })
}

fn scenario(a: &Args, n: usize, delta: &str, extra: &[String]) -> Result<Scenario> {
    let mut sets = vec![
        format!("swarm.agents={n}"),
        format!("plant.t_final={}", a.t_final),
        format!("control.delta={delta}"),
    ];
    sets.extend_from_slice(extra);
    sets.extend_from_slice(&a.sets);
    Ok(Scenario::from_sources(None, &sets)?)
}

/// What a processes row runs, per transport.
fn processes_path(transport: &str) -> String {
    let (world, agent, wakeup) = match transport {
        "uds" => ("UdsWorld (tokio)", "UdsAgent", ""),
        "iceoryx2-shm" => (
            "IoxWorld",
            "IoxAgent",
            ", runtime.wakeup = shm (futex words, one FUTEX_WAKE per tick)",
        ),
        _ => ("IoxWorld", "IoxAgent", ""),
    };
    format!(
        "ringswarm run: the coordinator over {world} and N ringswarm-agent processes over \
         {agent} at runtime.agent_nice{wakeup}"
    )
}

/// What the in-process row runs.
const INPROCESS_PATH: &str = "the in-process engine: the same agent and world logic over the \
    in-memory bus, one process, no IPC";

/// How the floor of `n` agents is scheduled: as the runs it is compared with (`--set` applies).
fn floor_sched(a: &Args, n: usize, wakeup: Wakeup) -> Result<floor::Sched> {
    let delta = a.delta.first().map_or("pi", |d| d.as_str());
    let s = scenario(a, n, delta, &[])?;
    Ok(floor::Sched {
        agent_nice: s.runtime.agent_nice,
        world_fifo: s.runtime.world_sched == ringswarm_proto::scenario::WorldSched::Fifo,
        wakeup,
    })
}

/// The scenario keys a `--transport` entry stands for.
fn transport_sets(t: &str) -> Vec<String> {
    match t {
        "iceoryx2-shm" => vec![
            "runtime.transport=iceoryx2".into(),
            "runtime.wakeup=shm".into(),
        ],
        t => vec![format!("runtime.transport={t}")],
    }
}

/// Repeat `r` of one processes case.
fn processes_run(s: &Scenario, transport: &str, r: usize) -> Result<RunRecord> {
    let n = s.swarm.agents;
    let scratch = std::env::temp_dir().join(format!(
        "ringswarm-scaling-{}-{transport}-n{n}-d{:.4}-r{r}",
        std::process::id(),
        s.control.delta
    ));
    let rec = run_processes(s, &scratch, &mut |_| {});
    let _ = std::fs::remove_dir_all(&scratch);
    let rec = rec.with_context(|| format!("{transport}, N = {n}, repeat {r}"))?;
    if let Some(e) = &rec.error {
        anyhow::bail!("{transport}, N = {n}, repeat {r}: {e}");
    }
    Ok(rec)
}

/// The processes runs of one case, summarised (medians over repeats).
fn processes_row(s: &Scenario, transport: &str, runs: &[RunRecord]) -> Result<ScalingRow> {
    let n = s.swarm.agents;
    anyhow::ensure!(!runs.is_empty(), "{transport}, N = {n}: no runs");
    let m = |f: &dyn Fn(&RunRecord) -> Option<f64>| {
        let v: Vec<f64> = runs.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| median(v))
    };
    let p50 = m(&|r| Some(r.summary.tick_ms.p50)).unwrap_or(f64::NAN);
    // the run whose p50 is the median one gives the breakdown
    let mid = runs
        .iter()
        .min_by(|a, b| {
            (a.summary.tick_ms.p50 - p50)
                .abs()
                .total_cmp(&(b.summary.tick_ms.p50 - p50).abs())
        })
        .and_then(|r| r.summary.timing);
    let sim_s = |r: &RunRecord| r.summary.ticks as f64 * s.plant.dt;
    Ok(ScalingRow {
        transport: transport.to_string(),
        path: processes_path(transport),
        agents: n,
        delta: Some(s.control.delta),
        repeats: runs.len(),
        ticks: runs[0].summary.ticks,
        tick_ms_p50: p50,
        tick_ms_p99: m(&|r| Some(r.summary.tick_ms.p99)).unwrap_or(f64::NAN),
        wall_per_sim_s: m(&|r| r.summary.timing.map(|t| t.tick_loop_s / sim_s(r)))
            .unwrap_or(f64::NAN),
        cpu_us_per_agent_tick: m(&|r| r.summary.timing.map(|t| t.cpu_us_per_agent_tick)),
        vs_floor: None,
        vs_inprocess: None,
        startup_s: m(&|r| Some(r.summary.startup_s)),
        coordinator_peak_fds: m(&|r| r.summary.resources.map(|x| x.coordinator_fds as f64))
            .map(|v| v as usize),
        agent_fds: m(&|r| r.summary.resources.map(|x| x.agent_fds as f64)).map(|v| v as usize),
        coordinator_rss_mb: m(&|r| {
            r.summary
                .resources
                .map(|x| x.coordinator_rss_kb as f64 / 1024.0)
        }),
        agent_rss_mb: m(&|r| r.summary.resources.map(|x| x.agent_rss_kb as f64 / 1024.0)),
        breakdown: mid,
        floor: None,
    })
}

/// The in-process engine on the same case (deterministic: one run; its tick p50 is already
/// a median over ticks).
fn inprocess_row(s: &Scenario) -> Result<ScalingRow> {
    let mut s = s.clone();
    s.runtime.engine = ringswarm_proto::scenario::Engine::Inprocess;
    let cpu0 = ringswarm_rt::stats::process_cpu();
    let t0 = Instant::now();
    let rec = run_inprocess(&s, &mut |_| {})?;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = ringswarm_rt::stats::process_cpu().saturating_sub(cpu0);
    let ticks = rec.summary.ticks.max(1);
    Ok(ScalingRow {
        transport: "inprocess".into(),
        path: INPROCESS_PATH.into(),
        agents: s.swarm.agents,
        delta: Some(s.control.delta),
        repeats: 1,
        ticks: rec.summary.ticks,
        tick_ms_p50: rec.summary.tick_ms.p50,
        tick_ms_p99: rec.summary.tick_ms.p99,
        wall_per_sim_s: wall / (ticks as f64 * s.plant.dt),
        cpu_us_per_agent_tick: Some(
            cpu.as_secs_f64() * 1e6 / (ticks * s.swarm.agents as u64) as f64,
        ),
        vs_floor: None,
        vs_inprocess: None,
        startup_s: None,
        coordinator_peak_fds: None,
        agent_fds: None,
        coordinator_rss_mb: None,
        agent_rss_mb: None,
        breakdown: None,
        floor: None,
    })
}

/// The event-only floor at N, serial (`tree` = None) or with a wake-up tree, from its runs
/// (medians over them); `serial` are the serial floor's runs of the same rounds, paired by
/// index with `runs`.
fn floor_row(
    n: usize,
    variant: &FloorVariant,
    runs: &[floor::FloorResult],
    serial: &[floor::FloorResult],
) -> ScalingRow {
    let tree = variant.tree;
    let m = |f: &dyn Fn(&floor::FloorResult) -> Option<f64>| {
        let v: Vec<f64> = runs.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| median(v))
    };
    let paired: Vec<f64> = runs
        .iter()
        .zip(serial)
        .map(|(t, s)| t.tick.p50_us / s.tick.p50_us)
        .filter(|r| r.is_finite())
        .collect();
    let first = runs.first();
    ScalingRow {
        transport: variant.label(),
        path: match tree {
            None if variant.wakeup == Wakeup::Shm => floor::PATH_SHM.to_string(),
            None => floor::PATH.to_string(),
            Some(_) => format!(
                "{}; an agent with children first notifies its group's event",
                floor::PATH
            ),
        },
        agents: n,
        delta: None,
        repeats: runs.len(),
        ticks: first.map_or(0, |f| f.tick.count),
        tick_ms_p50: m(&|f| Some(f.tick.p50_us / 1e3)).unwrap_or(f64::NAN),
        tick_ms_p99: m(&|f| Some(f.tick.p99_us / 1e3)).unwrap_or(f64::NAN),
        wall_per_sim_s: f64::NAN,
        cpu_us_per_agent_tick: m(&|f| f.cpu_us_per_agent_tick),
        vs_floor: None,
        vs_inprocess: None,
        startup_s: m(&|f| Some(f.startup_s)),
        coordinator_peak_fds: None,
        agent_fds: None,
        coordinator_rss_mb: None,
        agent_rss_mb: None,
        breakdown: None,
        floor: Some(FloorDetail {
            fanout: first.map_or(0, |f| f.fanout),
            levels: first.map_or(0, |f| f.levels),
            vs_serial_paired: (!variant.is_serial_socket() && !paired.is_empty())
                .then(|| median(paired)),
            world_cpu_us_per_tick: m(&|f| f.world_cpu_us_per_tick),
            world_preempted_per_tick: m(&|f| f.world_preempted_per_tick),
            notify_us_p50: m(&|f| f.notify.map(|s| s.p50_us)),
            forwarders_on_other_cpu: m(&|f| f.forwarders_on_other_cpu),
            agent_nice: first.and_then(|f| f.agent_nice),
            agents_nice_range: runs
                .iter()
                .filter_map(|f| f.agents_nice_range)
                .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1))),
            agents_in_epoll: runs.iter().filter_map(|f| f.agents_in_epoll).min(),
            world_in_epoll: runs
                .iter()
                .filter_map(|f| f.world_in_epoll)
                .reduce(|a, b| a && b),
        }),
    }
}

/// One event-only floor of an N: the serial one over either wake-up, or a tree (socket).
struct FloorVariant<'a> {
    tree: Option<&'a floor::TreeSpec>,
    wakeup: Wakeup,
}

impl FloorVariant<'_> {
    fn label(&self) -> String {
        match (self.tree, self.wakeup) {
            (Some(t), _) => t.label(),
            (None, Wakeup::Shm) => "event-floor-shm".into(),
            (None, Wakeup::Socket) => "event-floor".into(),
        }
    }

    fn is_serial_socket(&self) -> bool {
        self.tree.is_none() && self.wakeup == Wakeup::Socket
    }
}

/// Runs the benchmark into `out`, prints its table.
/// One processes case of one N: a Δ and a transport, and its runs.
struct Case {
    /// Δ as given (`0.1pi`).
    label: String,
    transport: String,
    scenario: Scenario,
    runs: Vec<RunRecord>,
}

impl Case {
    fn delta(&self) -> f64 {
        self.scenario.control.delta
    }
}

/// Runs every case of one N `repeats` times, taking turns: one run each per round, the order
/// reversed every other round, after one untimed run (the first processes run after the
/// floors and the in-process rows starts on a colder machine than those after it). Each ratio
/// between two cases then compares runs seconds apart, and a drift of the machine's speed
/// within the rounds cancels.
fn run_in_rounds(n: usize, cases: &mut [Case], repeats: usize) -> Result<()> {
    if let Some(c) = cases.first() {
        let (t, d) = (&c.transport, &c.label);
        eprintln!("scaling: {t}, N = {n}, delta = {d}, warm-up (not reported)");
        processes_run(&c.scenario, t, usize::MAX)?;
    }
    for rep in 0..repeats.max(1) {
        let order: Vec<usize> = if rep % 2 == 0 {
            (0..cases.len()).collect()
        } else {
            (0..cases.len()).rev().collect()
        };
        for i in order {
            let c = &mut cases[i];
            let (t, d) = (&c.transport, &c.label);
            eprintln!("scaling: {t}, N = {n}, delta = {d}, repeat {rep}");
            let rec = processes_run(&c.scenario, t, rep)?;
            c.runs.push(rec);
        }
    }
    Ok(())
}

/// The paired ratios of one N's cases: per transport the narrowest Δ over the widest, and per
/// Δ each iceoryx2 transport over uds.
fn paired_ratios(n: usize, cases: &[Case]) -> Vec<PairedRatio> {
    let find = |t: &str, d: f64| cases.iter().find(|c| c.transport == t && c.delta() == d);
    let (lo, hi) = cases
        .iter()
        .map(Case::delta)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
            (lo.min(d), hi.max(d))
        });
    let mut out = Vec::new();
    if lo < hi {
        for l in cases.iter().filter(|c| c.delta() == lo) {
            if let Some(f) = find(&l.transport, hi) {
                let (ratio, t) = ("limited / full".to_string(), Some(l.transport.clone()));
                out.extend(paired(ratio, t, n, None, &l.runs, &f.runs));
            }
        }
    }
    for u in cases.iter().filter(|c| c.transport == "uds") {
        for t in ["iceoryx2", "iceoryx2-shm"] {
            if let Some(x) = find(t, u.delta()) {
                let ratio = format!("{t} / uds");
                out.extend(paired(ratio, None, n, Some(u.delta()), &x.runs, &u.runs));
            }
        }
    }
    out
}

pub fn run(a: &Args, out: &Path) -> Result<()> {
    let started = Instant::now();
    for t in &a.transport {
        anyhow::ensure!(
            ["iceoryx2", "iceoryx2-shm", "uds"].contains(&t.as_str()),
            "--transport {t}: allowed iceoryx2, iceoryx2-shm, uds"
        );
    }
    let mut rows = Vec::new();
    for &n in &a.agents {
        // the serial floor and the trees of one N take turns, `floor_repeats` rounds of them:
        // on a shared machine each ratio then compares runs seconds apart
        // (the serial socket floor first: the others are paired with it)
        let variants: Vec<FloorVariant> = [Wakeup::Socket, Wakeup::Shm]
            .into_iter()
            .map(|wakeup| FloorVariant { tree: None, wakeup })
            .chain(a.floor_tree.iter().map(|t| FloorVariant {
                tree: Some(t),
                wakeup: Wakeup::Socket,
            }))
            .collect();
        let mut runs: Vec<Vec<floor::FloorResult>> = vec![Vec::new(); variants.len()];
        for rep in 0..a.floor_repeats.max(1) {
            for (v, variant) in variants.iter().enumerate() {
                let label = variant.label();
                eprintln!("scaling: event-only floor, N = {n}, {label}, repeat {rep}");
                let shape = variant.tree.map_or(Ok(floor::Tree::SERIAL), |t| t.at(n))?;
                let sched = floor_sched(a, n, variant.wakeup)?;
                runs[v].push(floor::measure(n, a.floor_ticks, shape, sched)?);
            }
        }
        for (v, variant) in variants.iter().enumerate() {
            rows.push(floor_row(n, variant, &runs[v], &runs[0]));
        }
    }
    let deltas = if a.only_floor { &[][..] } else { &a.delta[..] };
    let mut pairs = Vec::new();
    for &n in &a.agents {
        let mut cases = Vec::new();
        for delta in deltas {
            let s = scenario(a, n, delta, &[])?;
            eprintln!("scaling: in-process, N = {n}, delta = {delta}");
            rows.push(inprocess_row(&s)?);
            for t in &a.transport {
                let s = scenario(a, n, delta, &transport_sets(t))?;
                crate::preflight::check(&s)?;
                cases.push(Case {
                    label: delta.clone(),
                    transport: t.clone(),
                    scenario: s,
                    runs: Vec::new(),
                });
            }
        }
        run_in_rounds(n, &mut cases, a.repeats)?;
        for c in &cases {
            rows.push(processes_row(&c.scenario, &c.transport, &c.runs)?);
        }
        pairs.extend(paired_ratios(n, &cases));
    }
    // ratios within this invocation
    let floor_of = |n: usize, transport: &str, rows: &[ScalingRow]| {
        // the shm floor itself is read against the socket floor: what the wake-up saves
        let floor = if transport.ends_with("-shm") && transport != "event-floor-shm" {
            "event-floor-shm"
        } else {
            "event-floor"
        };
        rows.iter()
            .find(|r| r.transport == floor && r.agents == n)
            .map(|r| r.tick_ms_p50)
    };
    let inproc_of = |n: usize, d: Option<f64>, rows: &[ScalingRow]| {
        rows.iter()
            .find(|r| r.transport == "inprocess" && r.agents == n && r.delta == d)
            .map(|r| r.tick_ms_p50)
    };
    let snapshot = rows.clone();
    for r in rows.iter_mut().filter(|r| r.transport != "event-floor") {
        r.vs_floor = floor_of(r.agents, &r.transport, &snapshot).map(|f| r.tick_ms_p50 / f);
        if r.transport != "inprocess" {
            r.vs_inprocess = inproc_of(r.agents, r.delta, &snapshot).map(|i| r.tick_ms_p50 / i);
        }
    }
    let bench = ScalingBench {
        name: "scaling".into(),
        machine: Machine::detect(),
        t_final: a.t_final,
        repeats: a.repeats,
        wall_s: started.elapsed().as_secs_f64(),
        scaling: rows,
        paired: pairs,
    };
    super::write_json(out, &bench)?;
    plot(&bench, out)?;
    print!("{}", table(&bench));
    Ok(())
}

fn delta_label(d: Option<f64>) -> String {
    d.map_or("-".into(), |d| format!("{:.2}π", d / std::f64::consts::PI))
}

fn plot(b: &ScalingBench, out: &Path) -> Result<()> {
    let mut keys: Vec<(String, Option<f64>)> = Vec::new();
    for r in &b.scaling {
        let k = (r.transport.clone(), r.delta);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let series: Vec<StyledSeries> = keys
        .iter()
        .map(|(t, d)| StyledSeries {
            label: match d {
                Some(_) => format!("{t}, Δ = {}", delta_label(*d)),
                None if t == "event-floor" => "event-only floor".to_string(),
                None if t == "event-floor-shm" => "event-only floor (shm wake-up)".to_string(),
                None => t.clone(),
            },
            points: b
                .scaling
                .iter()
                .filter(|r| &r.transport == t && r.delta == *d)
                .map(|r| (r.agents as f64, r.tick_ms_p50))
                .collect(),
            dashed: t == "inprocess" || is_floor(t),
        })
        .collect();
    loglog_plot(
        &out.join("scaling"),
        "lock-step tick p50 vs N (in-process and event-only floor dashed)",
        "N agents",
        "tick p50 [ms]",
        &series,
    )
}

/// The Markdown tables: one row per case, then where the tick went.
pub fn table(b: &ScalingBench) -> String {
    let f = |v: Option<f64>, p: usize| v.map_or("–".into(), |v| format!("{v:.p$}"));
    let mut t = format!(
        "{}\n\n| transport | N | Δ | tick p50 ms | p99 | × floor | × in-process | wall s / sim s | CPU µs / agent-tick | start-up s | coord fds | agent fds | coord RSS MB | agent RSS MB |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        b.machine.line()
    );
    for r in &b.scaling {
        t.push_str(&format!(
            "| {} | {} | {} | {:.3} | {:.3} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.transport,
            r.agents,
            delta_label(r.delta),
            r.tick_ms_p50,
            r.tick_ms_p99,
            f(r.vs_floor, 2),
            f(r.vs_inprocess, 1),
            f(Some(r.wall_per_sim_s).filter(|v| v.is_finite()), 2),
            f(r.cpu_us_per_agent_tick, 1),
            f(r.startup_s, 2),
            f(r.coordinator_peak_fds.map(|v| v as f64), 0),
            f(r.agent_fds.map(|v| v as f64), 0),
            f(r.coordinator_rss_mb, 1),
            f(r.agent_rss_mb, 1),
        ));
    }
    // which code path each kind of row ran
    let mut paths: Vec<(&str, &str)> = Vec::new();
    for r in &b.scaling {
        if !paths.iter().any(|(t, _)| *t == r.transport) {
            paths.push((&r.transport, &r.path));
        }
    }
    t.push_str("\nWhat each row runs:\n\n");
    for (transport, path) in paths {
        t.push_str(&format!("- `{transport}`: {path}\n"));
    }
    if b.scaling.iter().any(|r| r.floor.is_some()) {
        let cores = b.machine.cores.max(1) as f64;
        t.push_str("\nThe event-only floors (serial: the world wakes all N; tree: it wakes the roots, each agent with children wakes them first):\n\n| transport | N | fan-out | levels | runs | tick p50 ms | p99 | × serial | × serial (paired) | CPU µs / agent-tick | N·CPU / cores ms | world CPU µs / tick | world preempted / tick | world notify µs p50 | forwarders on other CPU | agents' nice | agents / world in a wait set |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|\n");
        for r in &b.scaling {
            if let Some(x) = &r.floor {
                let (k, l) = if x.levels == 0 {
                    ("–".to_string(), "0".to_string())
                } else {
                    (x.fanout.to_string(), x.levels.to_string())
                };
                let nice = x.agents_nice_range.map_or("–".to_string(), |(lo, hi)| {
                    if lo == hi {
                        lo.to_string()
                    } else {
                        format!("{lo}–{hi}")
                    }
                });
                let epoll = format!(
                    "{} / {}",
                    x.agents_in_epoll.map_or("–".to_string(), |v| v.to_string()),
                    x.world_in_epoll
                        .map_or("–", |w| if w { "yes" } else { "no" })
                );
                t.push_str(&format!(
                    "| {} | {} | {k} | {l} | {} | {:.3} | {:.3} | {} | {} | {} | {} | {} | {} | {} | {} | {nice} | {epoll} |\n",
                    r.transport,
                    r.agents,
                    r.repeats,
                    r.tick_ms_p50,
                    r.tick_ms_p99,
                    f(r.vs_floor, 2),
                    f(x.vs_serial_paired, 2),
                    f(r.cpu_us_per_agent_tick, 1),
                    // N agents' CPU spread over every core: no wake-up shape ticks faster
                    f(r.cpu_us_per_agent_tick.map(|c| c * r.agents as f64 / cores / 1e3), 3),
                    f(x.world_cpu_us_per_tick, 0),
                    f(x.world_preempted_per_tick, 1),
                    f(x.notify_us_p50, 0),
                    f(x.forwarders_on_other_cpu, 2),
                ));
            }
        }
    }
    // `--only-floor` runs no processes case: no breakdown to show
    if b.scaling.iter().all(|r| r.breakdown.is_none()) {
        return t;
    }
    t.push_str("\nWhere the tick went (µs, p50; agents: median over agents of their own p50):\n\n| transport | N | Δ | coord prepare | coord publish + fan-out | coord collect | agent wake | agent work | agent publish | agent answer |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in &b.scaling {
        if let Some(x) = &r.breakdown {
            t.push_str(&format!(
                "| {} | {} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.1} | {:.1} | {:.0} |\n",
                r.transport,
                r.agents,
                delta_label(r.delta),
                x.coordinator_prepare.p50_us,
                x.coordinator_publish.p50_us,
                x.coordinator_collect.p50_us,
                x.agent_wake.p50_us,
                x.agent_work.p50_us,
                x.agent_publish.p50_us,
                x.agent_answer.p50_us,
            ));
        }
    }
    if !b.paired.is_empty() {
        t.push_str("\nPaired ratios (tick p50 of the two runs of one round, seconds apart; median and range over the rounds; `limited / full`: the narrowest Δ over the widest):\n\n| ratio | transport | N | Δ | rounds | median | min | max |\n|---|---|---:|---:|---:|---:|---:|---:|\n");
        for p in &b.paired {
            t.push_str(&format!(
                "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} |\n",
                p.ratio,
                p.transport.as_deref().unwrap_or("–"),
                p.agents,
                delta_label(p.delta),
                p.rounds,
                p.median,
                p.min,
                p.max,
            ));
        }
    }
    t
}

/// The serial event-only floor or a wake-up tree floor.
fn is_floor(transport: &str) -> bool {
    transport.starts_with("event-floor") || transport.starts_with("event-tree-")
}
