//! What the coordinator process tells its launcher: one JSON object per line on stdout.
use ringswarm_rt::stats::Summary;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Report {
    /// Every service exists; agents may open them.
    Ready {
        agents: usize,
        sectors: usize,
        /// How the world's loop is scheduled: `normal`, `fifo`, or `normal (fifo refused: …)`.
        #[serde(default)]
        sched: String,
    },
    /// All agents published their initial state.
    Started { startup_s: f64 },
    /// A monitor sample (every 0.1 time units).
    Obs {
        tick: u64,
        t: f64,
        kl: f64,
        min_gap: f64,
        mass_err: i64,
        /// max per-tick mass-coordinate error since the previous sample
        #[serde(default)]
        mass_err_window: i64,
        n_live: u32,
        /// L² and W₁ to the target at this sample.
        #[serde(default)]
        l2: f64,
        #[serde(default)]
        w1: f64,
    },
    /// The live agents' positions at a monitor sample, right after its `Obs` (same tick): what
    /// the launcher draws the run's space-time picture from and writes to `positions.csv`.
    /// (id, x) in id order at full precision (shortest round-trip decimal), so the picture of a
    /// processes run equals the in-process one; a line is ≤ ~26 bytes per agent.
    Positions {
        tick: u64,
        t: f64,
        xs: Vec<(u32, f64)>,
    },
    /// Tick `tick` is about to be published; the launcher may inject faults now (lock-step
    /// and free both wait for its go-ahead, see `ringswarm-coordinator --marks`).
    Mark { tick: u64, t: f64 },
    /// A restarted coordinator took over at `tick` from the samples of `agents` agents.
    Resumed { tick: u64, t: f64, agents: usize },
    /// Something happened to agents (ARCHITECTURE.md: faults); `n_live` is N_live afterwards.
    Agents {
        event: AgentEvent,
        ids: Vec<u32>,
        tick: u64,
        t: f64,
        n_live: u32,
    },
    /// The run ended (completely or not).
    Final {
        complete: bool,
        ticks: u64,
        wall_s: f64,
        /// Lock-step cycle (publish tick → all states in) per tick, ms.
        tick_ms_p50: f64,
        tick_ms_p99: f64,
        tick_ms_max: f64,
        mass_err_max: i64,
        /// Agents that missed a deadline (their stale state was used), summed over ticks.
        stale: u64,
        final_positions: Vec<(u32, f64)>,
        rho: Vec<f64>,
        rho_d: Vec<f64>,
        /// Where the coordinator's part of each lock-step tick went.
        #[serde(default)]
        timing: Option<CoordinatorTiming>,
        /// Free mode: world periods that started late (the timer loop could not keep
        /// `runtime.rate_hz` then).
        #[serde(default)]
        late_ticks: u64,
    },
}

/// The coordinator's side of a lock-step tick, wall time per tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CoordinatorTiming {
    /// The world (interactions, disturbance), the sector snapshots and the fields.
    pub prepare: Summary,
    /// Publishing fields, snapshots and the tick, and notifying every agent (the fan-out).
    pub publish: Summary,
    /// Tick published → every expected state in (the agents' part and the drain).
    pub collect: Summary,
    /// CPU seconds (user + system) of the coordinator during the tick loop.
    pub cpu_s: f64,
}

/// What the coordinator noticed about agents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AgentEvent {
    /// Missing at the deadline and their process is gone: removed from N_live, cleaned.
    Dead,
    /// Missing at the deadline but alive (e.g. SIGSTOPped): their last state is reused.
    Straggler,
    /// Missing at the deadline, and a new process for the same id is alive (restarted): waited
    /// for like a straggler until it joins.
    Restarted,
    /// Stragglers that answered a tick again.
    Rejoined,
    /// First sample of a late joiner or a restarted agent: live again.
    Joined,
}

impl Report {
    /// One line of JSON.
    pub fn line(&self) -> String {
        serde_json::to_string(self)
            .unwrap_or_else(|e| format!("{{\"kind\":\"error\",\"message\":\"{e}\"}}"))
    }
}
