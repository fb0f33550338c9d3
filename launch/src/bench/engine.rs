//! `ringswarm bench engine`: ticks per second of the in-process engine (`--engine inprocess`,
//! [`run_inprocess`]) over N × Δ × controller, up to N = 10⁴.
//!
//! Every case runs in its own child process (this binary's hidden `bench engine-case`), so the
//! peak resident memory it reports (`VmHWM`, read by the child from `/proc/self/status` when the
//! run is over) belongs to that case alone and not to whichever earlier case grew the heap. The
//! child prints its row as one JSON line on stdout; the parent gathers the rows into
//! `bench.json`, plots ticks/s against N (log-log, one line per controller and Δ) and prints a
//! Markdown table.
//!
//! A case is the default scenario with K_p = 100 (the case: N = 10⁴, Δ = 0.1π,
//! K_p = 100), then every `--set`, then the case's N, Δ and controller, run for `--ticks` ticks
//! (t_final = ticks · dt). The default tick count shrinks with N (see [`default_ticks`]): an
//! N = 10⁴ tick of the local law costs seconds, an N = 100 tick a fraction of a millisecond.
use super::Machine;
use anyhow::{bail, Context, Result};
use ringswarm::engine::{run_inprocess, steps, worker_threads};
use ringswarm::plot::{loglog_plot, StyledSeries};
use ringswarm_proto::scenario::{parse_angle, ControllerKind, Scenario, ScenarioError};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

/// Flags of `ringswarm bench engine`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Comma-separated swarm sizes.
    #[arg(long, value_delimiter = ',', default_value = "100,1000,10000")]
    pub agents: Vec<usize>,
    /// Comma-separated sensing half-widths Δ: radians or a string with `pi` ("0.1pi", "pi/2").
    #[arg(long, value_delimiter = ',', default_value = "0.1pi", value_parser = parse_delta)]
    pub delta: Vec<f64>,
    /// Comma-separated controllers (local | paper-grid).
    #[arg(long, value_delimiter = ',', default_value = "local,paper-grid")]
    pub controller: Vec<ControllerKind>,
    /// Ticks per case (default: round(2·10⁷ / N^1.5) clamped to 10..=2000, i.e. 2000 at
    /// N = 100, 632 at N = 1000, 20 at N = 10⁴).
    #[arg(long)]
    pub ticks: Option<u64>,
    /// KEY=VALUE applied to every case (after the bench's control.kp=100, before the case's
    /// own N, Δ and controller, which these may not set).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

/// Flags of the hidden `bench engine-case`: one case, run in this process, its row printed as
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

/// `bench.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Bench {
    pub name: String,
    pub machine: Machine,
    /// The `--set` overrides every case used (after the bench's own control.kp=100).
    pub sets: Vec<String>,
    /// `/proc/loadavg`'s 1, 5 and 15 minute averages before the first case and after the
    /// last: the cores may be shared, and a loaded machine slows every figure here.
    pub loadavg_start: String,
    pub loadavg_end: String,
    pub engine: Vec<EngineRow>,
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

fn parse_delta(text: &str) -> Result<f64, String> {
    parse_angle(text).ok_or_else(|| {
        format!("invalid angle {text:?}: a number in radians or a string such as \"0.1pi\"")
    })
}

/// Default ticks for N agents: round(2·10⁷ / N^1.5) within 10..=2000. A local-law tick costs
/// ~N² (every agent scans its sectors' entries, about N·r_s/π of them), so this keeps the
/// N = 1000 and N = 10⁴ cases at tens of seconds each on a 2-core machine, and the N = 100
/// case long enough (2000 ticks) for stable percentiles.
pub fn default_ticks(n: usize) -> u64 {
    let t = 2e7 / (n.max(1) as f64).powf(1.5);
    (t.round() as u64).clamp(10, 2000)
}

/// The scenario of one case; t_final = ticks · dt so the engine runs exactly `ticks` ticks.
pub(crate) fn case_scenario(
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

/// `bench engine-case`: runs one case in this process and prints its row as one JSON line.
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
    let cpu_s = cpu_seconds().context("getrusage")?;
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

/// User + system CPU seconds of this process so far.
fn cpu_seconds() -> Result<f64> {
    use nix::sys::resource::{getrusage, UsageWho};
    use nix::sys::time::TimeValLike;
    let u = getrusage(UsageWho::RUSAGE_SELF)?;
    Ok((u.user_time().num_microseconds() + u.system_time().num_microseconds()) as f64 * 1e-6)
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

/// Runs one case in a child process (this binary, `bench engine-case`) and parses its row.
fn spawn_case(
    agents: usize,
    delta: f64,
    controller: ControllerKind,
    ticks: u64,
    sets: &[String],
) -> Result<EngineRow> {
    let exe = std::env::current_exe().context("locating the ringswarm binary")?;
    let mut cmd = Command::new(&exe);
    cmd.args(["bench", "engine-case"])
        .args(["--agents", &agents.to_string()])
        .args(["--delta", &delta.to_string()])
        .args(["--controller", controller.as_str()])
        .args(["--ticks", &ticks.to_string()]);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    let out = cmd
        .stdin(Stdio::null())
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("starting {}", exe.display()))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!(
            "the case's process failed ({}); stdout: {stdout}",
            out.status
        );
    }
    let line = stdout
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .context("the case's process printed no row")?;
    serde_json::from_str(line).with_context(|| format!("parsing the case's row {line:?}"))
}

/// Runs every case (N × Δ × controller, in that nesting) into `out`.
pub fn engine(a: &Args, out: &Path) -> Result<Bench> {
    if a.agents.is_empty() || a.delta.is_empty() || a.controller.is_empty() {
        bail!("bench engine: --agents, --delta and --controller need at least one value each");
    }
    let mut cases = Vec::new();
    for &n in &a.agents {
        for &delta in &a.delta {
            for &c in &a.controller {
                let ticks = a.ticks.unwrap_or_else(|| default_ticks(n));
                // every case is checked before the first one runs: bad input costs nothing
                case_scenario(n, delta, c, ticks, &a.sets)
                    .with_context(|| format!("case {c} N = {n} delta = {delta}"))?;
                cases.push((n, delta, c, ticks));
            }
        }
    }
    let loadavg_start = super::machine::loadavg();
    let mut rows = Vec::with_capacity(cases.len());
    for (i, &(n, delta, c, ticks)) in cases.iter().enumerate() {
        eprintln!(
            "bench engine: case {}/{}: {c}, N = {n}, delta = {}, {ticks} ticks",
            i + 1,
            cases.len(),
            fmt_delta(delta)
        );
        let row = spawn_case(n, delta, c, ticks, &a.sets)
            .with_context(|| format!("case {c} N = {n} delta = {}", fmt_delta(delta)))?;
        tracing::info!(?row, "bench engine case done");
        rows.push(row);
    }
    let bench = Bench {
        name: "engine".into(),
        machine: Machine::detect(),
        sets: a.sets.clone(),
        loadavg_start,
        loadavg_end: super::machine::loadavg(),
        engine: rows,
    };
    super::write_json(out, &bench)?;
    plot(&out.join("engine"), &bench)?;
    Ok(bench)
}

/// Δ as a multiple of π ("0.1π"), or radians when it is not a short one.
fn fmt_delta(delta: f64) -> String {
    let q = delta / PI;
    let r = (q * 1e4).round() / 1e4;
    if (q - r).abs() < 1e-9 {
        if r == 1.0 {
            "π".into()
        } else {
            format!("{r}π")
        }
    } else {
        format!("{delta:.4} rad")
    }
}

/// A Markdown table of the benchmark.
pub fn table(b: &Bench) -> String {
    let mut t = format!(
        "{}\nload average (1, 5, 15 min): {} at the start, {} at the end\n\n| controller | N | Δ | K_p | ticks | wall s | CPU s | ticks/s | tick p50 ms | tick p99 ms | peak RSS MB | threads | sensed/agent/tick | neighbours/agent/tick |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        b.machine.line(),
        b.loadavg_start,
        b.loadavg_end
    );
    for r in &b.engine {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {} | {:.3} | {:.3} | {:.0} | {} | {:.0} | {:.0} |\n",
            r.controller,
            r.agents,
            fmt_delta(r.delta),
            r.kp,
            r.ticks,
            r.wall_s,
            r.cpu_s,
            fmt_rate(r.ticks_per_s),
            r.tick_ms_p50,
            r.tick_ms_p99,
            r.peak_rss_mb,
            r.threads,
            r.sensed_per_agent_tick,
            r.neighbours_per_agent_tick,
        ));
    }
    t
}

/// Three significant digits, no exponent for the usual range.
fn fmt_rate(v: f64) -> String {
    if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

/// One line of the plot.
struct Line {
    label: String,
    points: Vec<(f64, f64)>,
}

/// The plot's lines: one per (controller, Δ) in first-seen order, points sorted by N.
fn lines(b: &Bench) -> Vec<Line> {
    let deltas: Vec<u64> = {
        let mut d: Vec<u64> = b.engine.iter().map(|r| r.delta.to_bits()).collect();
        d.sort_unstable();
        d.dedup();
        d
    };
    let mut out: Vec<(String, u64, Line)> = Vec::new();
    for r in &b.engine {
        if !(r.ticks_per_s.is_finite() && r.ticks_per_s > 0.0) {
            continue;
        }
        let key = r.delta.to_bits();
        let idx = match out
            .iter()
            .position(|(c, d, _)| *c == r.controller && *d == key)
        {
            Some(i) => i,
            None => {
                let label = if deltas.len() > 1 {
                    format!("{}, Δ = {}", r.controller, fmt_delta(r.delta))
                } else {
                    r.controller.clone()
                };
                out.push((
                    r.controller.clone(),
                    key,
                    Line {
                        label,
                        points: Vec::new(),
                    },
                ));
                out.len() - 1
            }
        };
        out[idx].2.points.push((r.agents as f64, r.ticks_per_s));
    }
    out.into_iter()
        .map(|(_, _, mut l)| {
            l.points.sort_by(|a, b| a.0.total_cmp(&b.0));
            l
        })
        .collect()
}

/// `<stem>.png` and `<stem>.svg`: ticks/s against N, both axes logarithmic.
fn plot(stem: &Path, b: &Bench) -> Result<()> {
    let series: Vec<StyledSeries> = lines(b)
        .into_iter()
        .map(|l| StyledSeries {
            label: l.label,
            points: l.points,
            dashed: false,
        })
        .collect();
    loglog_plot(
        stem,
        "in-process engine: ticks per second vs N",
        "N agents",
        "ticks per second",
        &series,
    )
}

/// Runs the benchmark, writes `bench.json` and plots into `out`, prints the table.
pub fn run(args: &Args, out: &Path) -> Result<()> {
    let b = engine(args, out)?;
    print!("{}", table(&b));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_ticks_shrink_with_n() {
        assert_eq!(default_ticks(100), 2000);
        assert_eq!(default_ticks(1000), 632);
        assert_eq!(default_ticks(10_000), 20);
        assert_eq!(default_ticks(1_000_000), 10);
    }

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
    fn deltas_format_as_multiples_of_pi() {
        assert_eq!(fmt_delta(0.1 * PI), "0.1π");
        assert_eq!(fmt_delta(PI), "π");
        assert_eq!(parse_delta("0.1pi"), Ok(0.1 * PI));
        assert!(parse_delta("tenth").is_err());
    }
}
