//! `ringswarm bench lockstep`: lock-step tick cost of the multi-process runtime against the
//! in-process engine on the same scenario, in the same invocation (the baseline), repeated;
//! every figure is a median over repeats of per-run medians/percentiles.
use super::{median, Machine};
use crate::processes::run_processes;
use anyhow::{Context, Result};
use ringswarm::engine::run_inprocess;
use ringswarm::plot::{points_plot, Series, YScale};
use ringswarm::report::RunRecord;
use ringswarm_proto::scenario::Scenario;
use serde::Serialize;
use std::path::Path;

#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub agents: usize,
    pub repeats: usize,
    pub ticks: u64,
    /// Medians over repeats.
    pub tick_ms_p50: f64,
    pub tick_ms_p99: f64,
    pub tick_ms_max: f64,
    pub startup_s: f64,
    pub shutdown_s: f64,
    pub wall_s: f64,
    pub coordinator_fds: usize,
    pub agent_fds: usize,
    pub coordinator_rss_kb: u64,
    pub agents_rss_kb_total: u64,
    /// The in-process engine on the same scenario (one run: it is deterministic).
    pub inprocess_tick_ms_p50: f64,
    /// tick_ms_p50 / inprocess_tick_ms_p50.
    pub ratio_vs_inprocess: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Bench {
    pub name: String,
    pub machine: Machine,
    pub t_final: f64,
    pub rows: Vec<BenchRow>,
}

/// Runs the lock-step benchmark for each N.
pub fn lockstep(
    agents: &[usize],
    repeats: usize,
    t_final: f64,
    sets: &[String],
    out: &Path,
) -> Result<Bench> {
    let mut rows = Vec::new();
    for &n in agents {
        let mut all = vec![
            format!("swarm.agents={n}"),
            format!("plant.t_final={t_final}"),
            "runtime.engine=processes".to_string(),
        ];
        all.extend_from_slice(sets);
        let s = Scenario::from_sources(None, &all)?;
        crate::preflight::check(&s)?;
        let runs: Vec<RunRecord> = (0..repeats.max(1))
            .map(|r| {
                // per-run outputs go to a scratch directory; bench.json keeps the figures
                let scratch = std::env::temp_dir()
                    .join(format!("ringswarm-bench-{}-n{n}-r{r}", std::process::id()));
                let rec = run_processes(&s, &scratch, &mut |_| {});
                let _ = std::fs::remove_dir_all(&scratch);
                rec.with_context(|| format!("N = {n}, repeat {r}"))
            })
            .collect::<Result<_>>()?;
        let base = run_inprocess(&s, &mut |_| {})?;
        let m = |f: &dyn Fn(&RunRecord) -> f64| median(runs.iter().map(f).collect());
        let res = |f: &dyn Fn(&ringswarm::report::Resources) -> f64| {
            median(
                runs.iter()
                    .filter_map(|r| r.summary.resources.as_ref())
                    .map(f)
                    .collect(),
            )
        };
        let p50 = m(&|r| r.summary.tick_ms.p50);
        rows.push(BenchRow {
            agents: n,
            repeats: runs.len(),
            ticks: runs[0].summary.ticks,
            tick_ms_p50: p50,
            tick_ms_p99: m(&|r| r.summary.tick_ms.p99),
            tick_ms_max: m(&|r| r.summary.tick_ms.max),
            startup_s: m(&|r| r.summary.startup_s),
            shutdown_s: m(&|r| r.summary.shutdown_s),
            wall_s: m(&|r| r.summary.wall_s),
            coordinator_fds: res(&|x| x.coordinator_fds as f64) as usize,
            agent_fds: res(&|x| x.agent_fds as f64) as usize,
            coordinator_rss_kb: res(&|x| x.coordinator_rss_kb as f64) as u64,
            agents_rss_kb_total: res(&|x| x.agents_rss_kb_total as f64) as u64,
            inprocess_tick_ms_p50: base.summary.tick_ms.p50,
            ratio_vs_inprocess: p50 / base.summary.tick_ms.p50,
        });
    }
    let bench = Bench {
        name: "lockstep".into(),
        machine: Machine::detect(),
        t_final,
        rows,
    };
    super::write_json(out, &bench)?;
    let pts =
        |f: &dyn Fn(&BenchRow) -> f64| bench.rows.iter().map(|r| (r.agents as f64, f(r))).collect();
    points_plot(
        &out.join("lockstep"),
        "lock-step tick vs N (medians over repeats)",
        "N agents",
        "tick [ms]",
        &[
            Series {
                label: "processes p50".into(),
                points: pts(&|r| r.tick_ms_p50),
            },
            Series {
                label: "processes p99".into(),
                points: pts(&|r| r.tick_ms_p99),
            },
            Series {
                label: "in-process p50".into(),
                points: pts(&|r| r.inprocess_tick_ms_p50),
            },
        ],
        YScale::Log,
    )?;
    Ok(bench)
}

/// A Markdown table of the benchmark.
pub fn table(b: &Bench) -> String {
    let mut t = format!(
        "{}\n\n| N | ticks | tick p50 ms | p99 | max | in-process p50 | ratio | start-up s | shutdown s | coord fds | agent fds | coord RSS MB | agents RSS MB |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        b.machine.line()
    );
    for r in &b.rows {
        t.push_str(&format!(
            "| {} | {} | {:.3} | {:.3} | {:.1} | {:.3} | {:.1} | {:.2} | {:.2} | {} | {} | {:.1} | {:.0} |\n",
            r.agents,
            r.ticks,
            r.tick_ms_p50,
            r.tick_ms_p99,
            r.tick_ms_max,
            r.inprocess_tick_ms_p50,
            r.ratio_vs_inprocess,
            r.startup_s,
            r.shutdown_s,
            r.coordinator_fds,
            r.agent_fds,
            r.coordinator_rss_kb as f64 / 1024.0,
            r.agents_rss_kb_total as f64 / 1024.0
        ));
    }
    t
}

/// Flags of `ringswarm bench lockstep`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Comma-separated swarm sizes.
    #[arg(long, value_delimiter = ',', default_value = "100,1000")]
    pub agents: Vec<usize>,
    /// Runs per size (medians are reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Scenario time per run.
    #[arg(long, default_value_t = 0.5)]
    pub t_final: f64,
    /// KEY=VALUE applied to every run.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

/// Runs the benchmark into `out` and prints its table.
pub fn run(a: &Args, out: &Path) -> Result<()> {
    let b = lockstep(&a.agents, a.repeats, a.t_final, &a.sets, out)?;
    print!("{}", table(&b));
    Ok(())
}
