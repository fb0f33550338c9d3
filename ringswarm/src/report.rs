//! What a run reports (docs/guide/outputs.md): the `summary.json` record and the series behind the CSV
//! and the plots.
use ringswarm_coordinator::coordinator::Observation;
use ringswarm_rt::stats::{DurationHist, Summary as StatSummary};
use schemars::JsonSchema;
use serde::Serialize;

/// Median, 99th percentile and maximum of a sample (nearest-rank).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, JsonSchema)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl Percentiles {
    /// From a histogram of durations, in ms.
    pub fn ms(h: &DurationHist) -> Self {
        let s = h.summary();
        Self {
            p50: s.p50_us / 1e3,
            p99: s.p99_us / 1e3,
            max: s.max_us / 1e3,
        }
    }

    /// From a histogram of durations, in µs.
    pub fn us(h: &DurationHist) -> Self {
        let s = h.summary();
        Self {
            p50: s.p50_us,
            p99: s.p99_us,
            max: s.max_us,
        }
    }
}

/// One applied fault and what followed.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct FaultRecord {
    pub spec: String,
    /// Scenario time of its first signal (`null`: never applied, the run ended first).
    pub applied_at: Option<f64>,
    pub effect: crate::effects::FaultEffect,
}

/// Descriptors and resident memory (kB) of the coordinator (the maximum over the run) and of
/// one agent (at start).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, JsonSchema)]
pub struct Resources {
    pub coordinator_fds: usize,
    pub coordinator_rss_kb: u64,
    pub agent_fds: usize,
    pub agent_rss_kb: u64,
    /// Σ RSS over every agent, kB.
    pub agents_rss_kb_total: u64,
}

/// Staleness of a free-running run (docs/guide/outputs.md, "summary.json").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct FreeStats {
    /// Own steps an agent took on one world tick: the mean over agents of each one's mean over
    /// the ticks it used, and the most any agent took on one (≤ `runtime.max_staleness`: with
    /// that many an agent holds).
    pub steps_per_world_tick_mean: f64,
    pub steps_per_world_tick_max: u64,
    /// Age of the data a step acted on, in world ticks: how many ticks the world published
    /// after the one the step used and before the step (0: it had the newest), pooled over
    /// agents' steps (nearest rank over their quantile sketches).
    pub data_age_ticks: Percentiles,
    /// The same age in µs: the world's publication of the tick → the agent's step with it,
    /// pooled over agents.
    pub latency_us: Percentiles,
    /// Steps agents skipped, holding their position, because the world's data was older than
    /// `runtime.max_staleness` ticks (e.g. while the coordinator was down); Σ over agents.
    pub held_steps: u64,
    /// The rate asked for (`runtime.rate_hz`), Hz.
    pub rate_hz: f64,
    /// The world's achieved tick rate over its loop (ticks / loop wall time), Hz; `None` when
    /// the coordinator never reported.
    pub world_rate_hz: Option<f64>,
    /// World periods that started late (the world's timer loop fell behind then).
    pub world_late_ticks: Option<u64>,
    /// Median over agents of their own steps per second of the world's loop, Hz.
    pub agent_rate_hz: Option<f64>,
    /// Several hosts: publish→use latency of the coordinator's host's agents (then
    /// `latency_us` pools these only) and of the remote host's agents, whose data crossed the
    /// bridge; both from the same run, so their ratio is the bridge's cost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_us_local: Option<LatencyTail>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_us_remote: Option<LatencyTail>,
}

/// Percentiles of pooled latency samples, µs, by nearest rank: p_q = v_(⌈q·n⌉) of the sorted
/// samples v_(1) ≤ … ≤ v_(n) (p99.9 needs ≥ 10³ samples to mean anything).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, JsonSchema)]
pub struct LatencyTail {
    pub samples: u64,
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl LatencyTail {
    /// From raw samples (non-finite ones are dropped); `None` without any.
    pub fn of(v: &[f64]) -> Option<Self> {
        let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let at = |q: f64| v[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        Some(Self {
            samples: n as u64,
            p50: at(0.5),
            p99: at(0.99),
            p999: at(0.999),
            max: v[n - 1],
        })
    }
}

/// Several hosts: the remote hosts' agents' own counters, from their exit reports carried
/// back by the bridges (they are also in the run's totals above), and each remote host.
#[derive(Debug, Clone, Default, PartialEq, Serialize, JsonSchema)]
pub struct RemoteAgents {
    /// Remote agents whose exit report came back.
    pub reported: u64,
    /// Σ steps they took.
    pub steps: u64,
    pub fields_rejected: u64,
    pub params_rejected: u64,
    pub entries_rejected: u64,
    pub sectors_missing: u64,
    pub held_steps: u64,
    /// Each remote host, in the order of `--remote-agents`.
    pub hosts: Vec<RemoteHost>,
}

/// One remote host of a run: which agents it ran and whether it was lost.
#[derive(Debug, Clone, Default, PartialEq, Serialize, JsonSchema)]
pub struct RemoteHost {
    /// The name its bridge gave when it joined (none: it never joined).
    pub host: Option<String>,
    /// Its hub's `--listen` endpoint.
    pub endpoint: String,
    pub agents: Vec<u32>,
    /// `ran`, `lost` (given up mid-run: its agents are dead to the run) or `never joined`.
    pub status: &'static str,
    /// Its agents whose exit report came back (none from a lost host).
    pub reported: u64,
}

/// Where a lock-step tick's wall time goes (processes engine), from timestamps taken inside
/// the run. Coordinator stages are percentiles over ticks; agent stages are the median over
/// agents of each agent's own p50 and p99 (`max_us`: the largest over agents, `count`: agents).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, JsonSchema)]
pub struct TickBreakdown {
    /// World velocities, sector snapshots, fields.
    pub coordinator_prepare: StatSummary,
    /// Fields, snapshots and tick published, every agent notified (the fan-out).
    pub coordinator_publish: StatSummary,
    /// Tick published → every expected state collected.
    pub coordinator_collect: StatSummary,
    /// Tick published → the agent runs with it.
    pub agent_wake: StatSummary,
    /// The agent's reads, law and integration.
    pub agent_work: StatSummary,
    /// The agent's state publish + `ready` notify.
    pub agent_publish: StatSummary,
    /// Tick published → the agent's state published.
    pub agent_answer: StatSummary,
    /// Wall seconds of the coordinator's tick loop (start-up and shutdown excluded).
    pub tick_loop_s: f64,
    /// CPU seconds during the tick loop: the coordinator, and Σ over agents.
    pub coordinator_cpu_s: f64,
    pub agents_cpu_s: f64,
    /// (coordinator + agents CPU) / (agents × ticks), µs.
    pub cpu_us_per_agent_tick: f64,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Summary {
    pub scenario: String,
    pub engine: String,
    pub sync: String,
    pub agents: usize,
    pub agents_live: u32,
    pub controller: String,
    pub scale: String,
    /// G, L of the model kernel f̃ the controller used: `control.model_kernel`, each parameter
    /// not given taken from the plant's kernel f (`plant.kernel`).
    pub model_kernel: ringswarm_proto::scenario::KernelParams,
    pub mass_coordinate: String,
    /// False for the oracle mass coordinate and the paper-grid controller (not a local law).
    pub local: bool,
    pub final_kl: f64,
    /// [t, KL] every 0.1 time units.
    pub kl: Vec<[f64; 2]>,
    /// L² = (∫(p − q)²)^{1/2} between ρ and ρ^d, both of unit mass, at the end and every 0.1.
    pub final_l2: f64,
    pub l2: Vec<[f64; 2]>,
    /// W₁ on the circle between the live agents (1/N each) and ρ^d, at the end and every 0.1.
    pub final_w1: f64,
    pub w1: Vec<[f64; 2]>,
    /// The first sample time after which KL stays within 5 % of its transient around the
    /// final KL (`model::metrics::settling_time`).
    pub settling_time: Option<f64>,
    /// The largest KL at or after `disturbance.t_on` (a disturbance on only).
    pub peak_kl_after_disturbance: Option<f64>,
    pub final_positions: Vec<(u32, f64)>,
    pub ticks: u64,
    pub wall_s: f64,
    pub tick_ms: Percentiles,
    /// Sector-snapshot entries an agent read per tick (mean over agents and ticks).
    pub samples_received_per_agent_tick: f64,
    /// Neighbours within r_s per agent and tick (mean).
    pub neighbours_per_agent_tick: f64,
    pub mass_coord_error_max: i64,
    pub min_gap_min: f64,
    /// The largest |u_i| the law demanded of any agent at any tick, before `plant.v_max`
    /// saturated it (the speed an unsaturated robot would need).
    pub max_command: f64,
    /// The fraction of agent-ticks whose command exceeded `plant.v_max` and was clamped (0
    /// without saturation).
    pub saturated_fraction: f64,
    pub faults: Vec<FaultRecord>,
    pub complete: bool,
    /// Why the run did not complete, when it did not (e.g. the coordinator was lost).
    pub note: Option<String>,
    /// Mission-field samples and parameter blobs the agents rejected (wrong size, NaN/inf,
    /// stale version; undecodable), summed over agents: never applied.
    pub fields_rejected: u64,
    pub params_rejected: u64,
    /// The iceoryx2 namespace of a multi-process run (empty in-process).
    pub run_id: String,
    /// Seconds from spawning the coordinator to every agent's initial state (processes).
    pub startup_s: f64,
    /// Processes: how the world's loop was scheduled (`normal`, `fifo`, or `normal (fifo
    /// refused: …)`), with agents at niceness `runtime.agent_nice` below it.
    pub world_sched: Option<String>,
    /// Seconds from the coordinator's final report to the last child reaped (processes).
    pub shutdown_s: f64,
    /// Agent-ticks whose state missed the deadline (the stale state was used).
    pub stale_agent_ticks: u64,
    /// Processes only: descriptors and resident memory sampled once the run started.
    pub resources: Option<Resources>,
    /// Free-running mode only: how old the data an agent used was.
    pub free: Option<FreeStats>,
    /// Sector entries agents refused (non-finite or off-ring position, impossible mass
    /// coordinate, non-finite own world velocity): never applied.
    pub entries_rejected: u64,
    /// Agent-ticks served with fields older than the version the tick named.
    pub fields_behind: u64,
    /// Sector snapshots an agent asked for and did not get for a tick (a partial
    /// neighbourhood), Σ over agents.
    pub sectors_missing: u64,
    /// Processes, lock-step: where a tick's time goes, from timestamps taken inside the run.
    pub timing: Option<TickBreakdown>,
    /// Processes: agents whose law read the run's one shared copy of the kernel tables (the
    /// launcher's, sealed) rather than a copy they built (Σ over agent processes' exits).
    pub agents_shared_tables: u64,
    /// Several hosts: the remote agents' own counters.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub remote_agents: Option<RemoteAgents>,
    /// Every parameter of the run: the resolved scenario, its keys as in a scenario file
    /// (docs/guide/scenario.md).
    #[schemars(with = "serde_json::Map<String, serde_json::Value>")]
    pub params: ringswarm_proto::scenario::Scenario,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunRecord {
    pub summary: Summary,
    pub timeseries: Vec<Observation>,
    /// Final KDE and target on the grid.
    pub rho: Vec<f64>,
    /// Every agent's position at each monitor sample (`spacetime.png`, `positions.csv`).
    pub frames: Vec<crate::plot::spacetime::Frame>,
    pub rho_d: Vec<f64>,
    /// Set when the run failed (e.g. the coordinator crashed, not by a fault): the record
    /// holds what was measured and the CLI exits non-zero after writing it.
    pub error: Option<String>,
}

/// Progress shown while a run goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub t: f64,
    pub t_final: f64,
    pub kl: f64,
    pub n_live: u32,
}
