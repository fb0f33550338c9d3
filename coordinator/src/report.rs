//! What the coordinator process tells its launcher: one JSON object per line on stdout.
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Report {
    /// Every service exists; agents may open them.
    Ready { agents: usize, sectors: usize },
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
    },
    /// Tick `tick` is about to be published; the launcher may inject faults now (lock-step
    /// and free both wait for its go-ahead, see `ringswarm-coordinator --marks`).
    Mark { tick: u64, t: f64 },
    /// A restarted coordinator took over at `tick` from the samples of `agents` agents.
    Resumed { tick: u64, t: f64, agents: usize },
    /// Something happened to agents (DESIGN §8); `n_live` is N_live afterwards.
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
    },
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
