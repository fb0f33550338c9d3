//! `ringswarm bench NAME`: every figure a median or a percentile over repeated runs of a
//! release build, beside a baseline measured in the same invocation, with the machine recorded.
//!
//! - [`lockstep`]: the multi-process lock-step tick against the in-process engine.
//! - [`latency`]: one-hop publish→receive latency of each message kind, per transport, against
//!   a raw Unix-datagram ping-pong (the physical floor).
//! - [`scaling`]: the lock-step tick over N × Δ × transport, the in-process engine and an
//!   event-only lock-step (the floor), with a breakdown of where a tick's time goes.
//! - [`engine`]: the in-process engine's ticks per second at N up to 10⁴.
//!
//! Each writes `bench.json` (`{name, machine, <name>: [rows…], …}`) and its plots into `--out`.
pub mod engine;
pub mod latency;
pub mod lockstep;
pub mod scaling;

pub use ringswarm_rt::machine::{self, Machine};

use anyhow::{Context, Result};
use std::path::Path;

/// Median of a sample (upper median for even sizes); NaN for an empty one.
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Writes `value` as `out/bench.json` (pretty), creating `out`.
pub(crate) fn write_json(out: &Path, value: &impl serde::Serialize) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join("bench.json");
    std::fs::write(&path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("writing {}", path.display()))
}
