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

impl Report {
    /// One line of JSON.
    pub fn line(&self) -> String {
        serde_json::to_string(self)
            .unwrap_or_else(|e| format!("{{\"kind\":\"error\",\"message\":\"{e}\"}}"))
    }
}
