//! `ringswarm-dev engine-case`: one case of `ringswarm bench engine`, run in a fresh process so
//! the peak resident memory it reports (`VmHWM`, read from `/proc/self/status` when the run is
//! over) belongs to that case alone. It prints its row as one JSON line on stdout; the bench
//! gathers the rows.
use anyhow::{bail, Context, Result};
use ringswarm::engine::{run_inprocess, steps, worker_threads};
use ringswarm_proto::scenario::{parse_angle, ControllerKind, Scenario, ScenarioError};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Flags of `ringswarm-dev engine-case`: one case, run in this process, its row printed as
/// one JSON line on stdout.
#[derive(clap::Args, Debug, Clone)]
pub struct CaseArgs {
    #[arg(long)]
    pub agents: usize,
    /// Δ in radians (or a `pi` string).
    #[arg(long, value_parser = parse_delta)]
    pub delta: f64,
    #[arg(long)]
    pub controller: ControllerKind,
    #[arg(long)]
    pub ticks: u64,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

/// One case's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EngineRow {
    pub controller: String,
    pub agents: usize,
    /// Δ, radians.
    pub delta: f64,
    pub kp: f64,
    pub ticks: u64,
    /// Wall time of the whole [`run_inprocess`] call (set-up, ticks and the monitor's samples
    /// every 0.1 time units), without process start-up.
    pub wall_s: f64,
    /// ticks / wall_s.
    pub ticks_per_s: f64,
    /// CPU time (user + system) of the child process over its whole life: on shared cores
    /// wall_s also counts time the case waited for a core, this does not.
    pub cpu_s: f64,
    /// Per-tick wall time as the engine measures it (one lock-step tick, monitor excluded).
    pub tick_ms_p50: f64,
    pub tick_ms_p99: f64,
    /// Peak resident set of the child that ran the case (`VmHWM`), MiB.
    pub peak_rss_mb: f64,
    /// Worker threads that stepped the agents (the engine's own count, calling thread
    /// included: sampling `/proc` after the run would miss the scoped workers).
    pub threads: usize,
    /// Sector entries each agent read per tick, averaged (borrowed from the shared snapshot;
    /// for the paper-grid controller, N: it reads every position).
    pub sensed_per_agent_tick: f64,
    /// Neighbours within r_s per agent and tick, averaged (paper-grid: N).
    pub neighbours_per_agent_tick: f64,
}

/// Keys the bench sets per case: a `--set` of one of them would be silently overridden.
const CASE_KEYS: [(&str, &str); 5] = [
    ("swarm.agents", "--agents"),
    ("control.delta", "--delta"),
    ("control.controller", "--controller"),
    ("plant.t_final", "--ticks"),
    (
        "runtime.engine",
        "nothing (the bench runs the in-process engine)",
    ),
];

/// An angle flag: radians or a string with `pi` ("0.1pi", "pi/2").
pub fn parse_delta(text: &str) -> Result<f64, String> {
    parse_angle(text).ok_or_else(|| {
        format!("invalid angle {text:?}: a number in radians or a string such as \"0.1pi\"")
    })
}

/// The scenario of one case; t_final = ticks · dt so the engine runs exactly `ticks` ticks.
pub fn case_scenario(
    agents: usize,
    delta: f64,
    controller: ControllerKind,
    ticks: u64,
    sets: &[String],
) -> Result<Scenario> {
    for set in sets {
        let key = set.split('=').next().unwrap_or_default().trim();
        if let Some((_, flag)) = CASE_KEYS.iter().find(|(k, _)| *k == key) {
            return Err(ScenarioError::Invalid {
                key: key.to_string(),
                reason: format!("bench engine sets it per case; use {flag} instead of --set"),
            }
            .into());
        }
    }
    if ticks == 0 {
        bail!("bench engine: --ticks must be at least 1");
    }
    let mut all = vec!["control.kp=100".to_string()];
    all.extend_from_slice(sets);
    all.extend([
        format!("swarm.agents={agents}"),
        // Display of f64 round-trips: the child gets Δ to the bit
        format!("control.delta={delta}"),
        format!("control.controller={controller}"),
        "runtime.engine=inprocess".to_string(),
    ]);
    let mut s = Scenario::from_sources(None, &all)?;
    s.plant.t_final = ticks as f64 * s.plant.dt;
    s.validate()?;
    if steps(&s) != ticks {
        bail!(
            "bench engine: {ticks} ticks of dt = {} do not round-trip through t_final = {}",
            s.plant.dt,
            s.plant.t_final
        );
    }
    Ok(s)
}

/// `ringswarm-dev engine-case`: runs one case in this process and prints its row as one JSON line.
pub fn run_case(a: &CaseArgs) -> Result<()> {
    let s = case_scenario(a.agents, a.delta, a.controller, a.ticks, &a.sets)?;
    tracing::info!(
        agents = a.agents,
        delta = a.delta,
        controller = %a.controller,
        ticks = a.ticks,
        "bench engine case"
    );
    let t0 = Instant::now();
    let rec = run_inprocess(&s, &mut |_| {}).context("in-process engine")?;
    let wall_s = t0.elapsed().as_secs_f64();
    let proc = ProcStatus::read().context("reading /proc/self/status")?;
    let cpu_s = ringswarm_rt::machine::cpu_seconds().context("getrusage")?;
    let sm = &rec.summary;
    let row = EngineRow {
        controller: a.controller.to_string(),
        agents: a.agents,
        delta: s.control.delta,
        kp: s.control.kp,
        ticks: sm.ticks,
        wall_s,
        ticks_per_s: sm.ticks as f64 / wall_s,
        cpu_s,
        tick_ms_p50: sm.tick_ms.p50,
        tick_ms_p99: sm.tick_ms.p99,
        peak_rss_mb: proc.vm_hwm_kb as f64 / 1024.0,
        threads: worker_threads(&s),
        sensed_per_agent_tick: sm.samples_received_per_agent_tick,
        neighbours_per_agent_tick: sm.neighbours_per_agent_tick,
    };
    println!("{}", serde_json::to_string(&row)?);
    Ok(())
}

/// What the bench reads from `/proc/self/status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ProcStatus {
    vm_hwm_kb: u64,
}

impl ProcStatus {
    fn read() -> Result<Self> {
        let text = std::fs::read_to_string("/proc/self/status")?;
        Self::parse(&text)
    }

    fn parse(text: &str) -> Result<Self> {
        let field = |name: &str| -> Result<u64> {
            let line = text
                .lines()
                .find(|l| l.starts_with(name))
                .with_context(|| format!("no {name} line"))?;
            let value = line[name.len()..]
                .split_whitespace()
                .next()
                .with_context(|| format!("empty {name} line"))?;
            value
                .parse()
                .with_context(|| format!("{name} {value:?} is not a number"))
        };
        Ok(Self {
            vm_hwm_kb: field("VmHWM:")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringswarm::engine::steps;
    use std::f64::consts::PI;

    #[test]
    fn case_scenario_runs_exactly_the_ticks_and_keeps_kp_overridable() {
        let s = case_scenario(50, 0.1 * PI, ControllerKind::PaperGrid, 37, &[]).expect("case");
        assert_eq!(steps(&s), 37);
        assert_eq!(s.control.kp, 100.0);
        assert_eq!(s.control.controller, ControllerKind::PaperGrid);
        let s = case_scenario(50, PI, ControllerKind::Local, 5, &["control.kp=10".into()])
            .expect("case");
        assert_eq!(s.control.kp, 10.0);
    }

    #[test]
    fn case_keys_cannot_be_set() {
        let e = case_scenario(50, PI, ControllerKind::Local, 5, &["swarm.agents=3".into()])
            .expect_err("reserved key");
        assert!(format!("{e:#}").contains("--agents"), "{e:#}");
        assert!(e.downcast_ref::<ScenarioError>().is_some());
    }

    #[test]
    fn proc_status_parses() {
        let text = "Name:\tx\nVmHWM:\t  123456 kB\nThreads:\t1\n";
        assert_eq!(
            ProcStatus::parse(text).expect("parse"),
            ProcStatus { vm_hwm_kb: 123_456 }
        );
        assert!(ProcStatus::parse("Threads: 1\n").is_err());
    }

    #[test]
    fn deltas_parse_as_multiples_of_pi() {
        assert_eq!(parse_delta("0.1pi"), Ok(0.1 * PI));
        assert!(parse_delta("tenth").is_err());
    }
}
