//! `ringswarm bench engine`: ticks per second of the in-process engine (`--engine inprocess`,
//! [`ringswarm::engine::run_inprocess`]) over N × Δ × controller, up to N = 10⁴.
//!
//! Every case runs in its own child process (`ringswarm-dev engine-case`), so the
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
use ringswarm::plot::{loglog_plot, StyledSeries};
use ringswarm_dev::engine_case::{case_scenario, parse_delta, EngineRow};
use ringswarm_proto::scenario::ControllerKind;
use serde::Serialize;
use std::f64::consts::PI;
use std::path::Path;
use std::process::{Command, Stdio};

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

/// Default ticks for N agents: round(2·10⁷ / N^1.5) within 10..=2000. A local-law tick costs
/// ~N² (every agent scans its sectors' entries, about N·r_s/π of them), so this keeps the
/// N = 1000 and N = 10⁴ cases at tens of seconds each on a 2-core machine, and the N = 100
/// case long enough (2000 ticks) for stable percentiles.
pub fn default_ticks(n: usize) -> u64 {
    let t = 2e7 / (n.max(1) as f64).powf(1.5);
    (t.round() as u64).clamp(10, 2000)
}

/// Runs one case in a child process (`ringswarm-dev engine-case`) and parses its row.
fn spawn_case(
    agents: usize,
    delta: f64,
    controller: ControllerKind,
    ticks: u64,
    sets: &[String],
) -> Result<EngineRow> {
    let exe = ringswarm_rt::run::binary(super::latency::DEV_BINARY)?;
    let mut cmd = Command::new(&exe);
    cmd.arg("engine-case")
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
    fn deltas_format_as_multiples_of_pi() {
        assert_eq!(fmt_delta(0.1 * PI), "0.1π");
        assert_eq!(fmt_delta(PI), "π");
    }
}
