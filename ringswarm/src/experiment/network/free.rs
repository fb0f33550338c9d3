//! The free-mode points of `experiment delay`: a few cases of the sweep run as real agent
//! processes in free mode (`ringswarm run --sync free`, the same code path) at each
//! `--free-rates` rate, placed on the delay plot at their measured publish→use latency.
//!
//! Conversion. A world tick used L µs after its publication by an agent stepping at r Hz is
//! L·r/10⁶ of the agent's periods old, and each period advances the scenario by dt:
//!
//! ```text
//! D = L·r/10⁶ ticks,   τ = D·dt,   x = K_p·τ,
//! ```
//!
//! with r the agents' achieved rate (`free.agent_rate_hz`, the median over agents), not the
//! asked one, and L the p50 (the p99 drawn as a whisker).
use super::kl_stats;
use crate::report::{Percentiles, RunRecord};
use anyhow::{bail, Context, Result};
use ringswarm_proto::scenario::{Engine, Scenario, SyncMode};
use schemars::JsonSchema;
use serde::Serialize;
use std::f64::consts::PI;
use std::path::Path;

/// `--free-rates` when not given, Hz.
pub const DEFAULT_RATES: &str = "200,1000";
/// Largest rate accepted, Hz (the range of `runtime.rate_hz`).
pub(crate) const MAX_RATE_HZ: f64 = 1e5;
/// The sweep's cases also run free: Δ = π, where the loop margin is what breaks, at both K_p.
pub const CASES: [(f64, f64); 2] = [(10.0, PI), (100.0, PI)];

/// The rates of `--free-rates` (empty: `none`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FreeRates(pub Vec<f64>);

/// Parses `--free-rates`: `none`, or comma-separated rates, each in (0, 1e5] Hz.
pub fn parse_rates(text: &str) -> Result<FreeRates, String> {
    if text.trim() == "none" {
        return Ok(FreeRates(Vec::new()));
    }
    text.split(',')
        .map(|r| {
            let v: f64 = r.trim().parse().map_err(|_| {
                format!(
                    "{r:?} is not a number; allowed: none or rates in (0, 1e5] Hz, e.g. 200,1000"
                )
            })?;
            if v > 0.0 && v <= MAX_RATE_HZ {
                Ok(v)
            } else {
                Err(format!(
                    "{v} Hz is out of range; allowed: each rate in (0, 1e5] Hz, or none"
                ))
            }
        })
        .collect::<Result<Vec<_>, _>>()
        .map(FreeRates)
}

/// A publish→use latency of `latency_us` at an agent rate of `agent_rate_hz`, in ticks:
/// D = L·r/10⁶ (see the module docs).
pub(crate) fn latency_ticks(latency_us: f64, agent_rate_hz: f64) -> f64 {
    latency_us * agent_rate_hz / 1e6
}

/// One free-mode run of `results.json`'s `free` array.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct FreeCase {
    pub name: String,
    pub kp: f64,
    /// Radians.
    pub delta: f64,
    pub agents: usize,
    /// Asked (`runtime.rate_hz`), Hz.
    pub rate_hz: f64,
    /// Achieved by the world's timer loop, Hz.
    pub world_rate_hz: Option<f64>,
    /// Achieved by the agents (median), Hz: the r of D = L·r/10⁶.
    pub agent_rate_hz: Option<f64>,
    /// Publish→use, µs, pooled over agents.
    pub latency_us: Percentiles,
    pub latency_ticks_p50: f64,
    pub latency_ticks_p99: f64,
    /// K_p·τ at the p50 latency (the plot's x) and at the p99 (the whisker's end).
    pub kp_tau_p50: f64,
    pub kp_tau_p99: f64,
    /// Own steps an agent took on one world tick (mean over agents) and the data's age in
    /// world ticks (summary.json `free`).
    pub steps_per_world_tick_mean: f64,
    pub data_age_ticks: Percentiles,
    pub final_kl: f64,
    pub max_kl_after_1: f64,
    pub kl_amplitude_last: f64,
    pub settled: bool,
    pub wall_s: f64,
    /// The run's own outputs (summary.json, plots), relative to the experiment's directory.
    pub out: String,
}

fn case_name(kp: f64, delta: f64, rate: f64) -> String {
    format!("{} free {rate}Hz", super::name(kp, delta))
}

/// The free-mode row of `rec`, a run of `s`.
pub(crate) fn free_case(s: &Scenario, rec: &RunRecord, out: &str) -> FreeCase {
    let free = rec.summary.free;
    let latency = free.map(|f| f.latency_us).unwrap_or_default();
    let r = free.and_then(|f| f.agent_rate_hz).unwrap_or(f64::NAN);
    let (p50, p99) = (latency_ticks(latency.p50, r), latency_ticks(latency.p99, r));
    let st = kl_stats(rec);
    FreeCase {
        name: case_name(s.control.kp, s.control.delta, s.runtime.rate_hz),
        kp: s.control.kp,
        delta: s.control.delta,
        agents: s.swarm.agents,
        rate_hz: s.runtime.rate_hz,
        world_rate_hz: free.and_then(|f| f.world_rate_hz),
        agent_rate_hz: free.and_then(|f| f.agent_rate_hz),
        latency_us: latency,
        latency_ticks_p50: p50,
        latency_ticks_p99: p99,
        kp_tau_p50: s.control.kp * p50 * s.plant.dt,
        kp_tau_p99: s.control.kp * p99 * s.plant.dt,
        steps_per_world_tick_mean: free.map_or(f64::NAN, |f| f.steps_per_world_tick_mean),
        data_age_ticks: free.map(|f| f.data_age_ticks).unwrap_or_default(),
        final_kl: rec.summary.final_kl,
        max_kl_after_1: st.max_kl_after_1,
        kl_amplitude_last: st.amplitude,
        settled: st.settled,
        wall_s: rec.summary.wall_s,
        out: out.to_string(),
    }
}

/// Runs [`CASES`] × `rates` one after another (nothing else of the experiment runs meanwhile,
/// so the latency is the transport's and the machine's, not the sweep's), each written like a
/// `run` into `out/free-kp<K_p>-<rate>hz/`; `base` is the experiment's scenario (its `--set`s).
pub fn run(
    base: &Scenario,
    rates: &[f64],
    out: &Path,
    quiet: bool,
    processes: super::super::ProcessRunner<'_>,
) -> Result<Vec<FreeCase>> {
    let mut cases = Vec::new();
    for &(kp, delta) in &CASES {
        for &rate in rates {
            let s = super::super::with(base, |s| {
                s.control.kp = kp;
                s.control.delta = delta;
                s.runtime.engine = Engine::Processes;
                s.runtime.sync = SyncMode::Free;
                s.runtime.rate_hz = rate;
                s.name = format!("delay {}", case_name(kp, delta, rate));
            });
            s.validate()?;
            let dir_name = format!("free-kp{kp}-{rate}hz");
            let dir = out.join(&dir_name);
            if !quiet {
                eprintln!(
                    "free mode: {} ({} agent processes)…",
                    s.name, s.swarm.agents
                );
            }
            let rec = processes(&s, &dir).with_context(|| format!("free-mode case {}", s.name))?;
            crate::output::write_run(&dir, &rec, s.runtime.grid)
                .with_context(|| format!("writing {}", dir.display()))?;
            if let Some(e) = &rec.error {
                bail!(
                    "free-mode case {}: {e} (partial results in {})",
                    s.name,
                    dir.display()
                );
            }
            cases.push(free_case(&s, &rec, &dir_name));
        }
    }
    Ok(cases)
}

/// The Markdown table of the free-mode cases.
pub fn table(cases: &[FreeCase]) -> String {
    let mut t = String::from(
        "\n### free mode (processes, measured latency)\n\n| case | world / agent Hz | latency p50 / p99 µs | p50 / p99 ticks | K_p·τ p50 | final KL | max KL (t ≥ 1) | settled |\n|---|---:|---:|---:|---:|---:|---:|:---:|\n",
    );
    let hz = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0}"));
    for c in cases {
        t.push_str(&format!(
            "| {} | {} / {} | {:.0} / {:.0} | {:.1} / {:.1} | {:.3} | {:.4} | {:.4} | {} |\n",
            c.name,
            hz(c.world_rate_hz),
            hz(c.agent_rate_hz),
            c.latency_us.p50,
            c.latency_us.p99,
            c.latency_ticks_p50,
            c.latency_ticks_p99,
            c.kp_tau_p50,
            c.final_kl,
            c.max_kl_after_1,
            if c.settled { "yes" } else { "no" }
        ));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_latency_converts_to_ticks_at_the_agents_rate() {
        // 11.7 ms at 1000 Hz is 11.7 periods; 3.1 ms at 200 Hz is 0.62
        assert!((latency_ticks(11_700.0, 1000.0) - 11.7).abs() < 1e-12);
        assert!((latency_ticks(3_100.0, 200.0) - 0.62).abs() < 1e-12);
        assert_eq!(latency_ticks(0.0, 1000.0), 0.0);
    }

    #[test]
    fn free_rates_parse_none_lists_and_refuse_out_of_range() {
        assert_eq!(parse_rates("none"), Ok(FreeRates(vec![])));
        assert_eq!(
            parse_rates(DEFAULT_RATES),
            Ok(FreeRates(vec![200.0, 1000.0]))
        );
        assert_eq!(parse_rates(" 50 "), Ok(FreeRates(vec![50.0])));
        for bad in ["0", "-5", "1e6", "abc", "200,", "NaN"] {
            let e = parse_rates(bad).expect_err(bad);
            assert!(e.contains("(0, 1e5]"), "{bad}: {e}");
        }
    }
}
