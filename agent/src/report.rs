//! What an agent process tells its launcher when it exits: one JSON line on stdout, written
//! and read through this one type.
use ringswarm_rt::stats::Summary;
use serde::{Deserialize, Serialize};

/// How the agent's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExitKind {
    Stopped,
    CoordinatorLost,
    Signalled,
}

/// Where one agent's lock-step ticks went (wall time, from the world's publication of a tick).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentTiming {
    /// Tick published by the world → this agent running with it (the fan-out and the wake-up).
    pub wake: Summary,
    /// Fields, sector reads, the law and the integration.
    pub work: Summary,
    /// Publishing the state and signalling `ready`.
    pub publish: Summary,
    /// Tick published → this agent's state published.
    pub answer: Summary,
    /// CPU seconds (user + system) of this process while it served ticks.
    pub cpu_s: f64,
}

/// The exit line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExitReport {
    pub agent: u32,
    pub exit: ExitKind,
    /// Final position (`null` if it is not finite).
    pub x: Option<f64>,
    pub mass: i64,
    pub ticks: u64,
    pub entries_read: u64,
    pub neighbours: u64,
    pub fields_rejected: u64,
    pub params_rejected: u64,
    /// Sector entries the sensors refused (corrupted).
    #[serde(default)]
    pub entries_rejected: u64,
    /// Ticks served with fields older than the version the tick names.
    #[serde(default)]
    pub fields_behind: u64,
    /// Requested sectors missing from a tick (a partial neighbourhood).
    #[serde(default)]
    pub sectors_missing: u64,
    /// Free mode: steps held because the world's data was too old.
    pub held: u64,
    /// Free mode: own steps taken on one world tick, the mean over the ticks used and the most
    /// (at most `runtime.max_staleness`: with that many the agent holds).
    #[serde(default)]
    pub steps_per_world_tick_mean: f64,
    #[serde(default)]
    pub steps_per_world_tick_max: u64,
    /// Free mode: the age in world ticks of the data each step acted on (ticks the world
    /// published after the one used, before the step), as a quantile sketch:
    /// [`crate::process::SKETCH`] values at evenly spaced quantiles 0 … 1, min to max (the
    /// launcher pools them into percentiles).
    #[serde(default)]
    pub data_age_ticks: Vec<u64>,
    /// Free mode: the same data's age in µs (the world's publication of the tick → its use),
    /// a quantile sketch likewise.
    pub latency_us: Vec<f64>,
    #[serde(default)]
    pub timing: Option<AgentTiming>,
    /// Steps its body took, steps whose command was saturated, and the largest |u_i| the law
    /// demanded before saturation.
    #[serde(default)]
    pub body_steps: u64,
    #[serde(default)]
    pub saturated_steps: u64,
    #[serde(default)]
    pub max_command: f64,
    /// The law read the run's shared kernel tables (the launcher's sealed copy), not its own.
    #[serde(default)]
    pub tables_shared: bool,
}

impl ExitReport {
    /// One line of JSON (a non-finite number cannot occur: `x` is an option, the rest are
    /// counters and means of counters).
    pub fn line(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }
}
