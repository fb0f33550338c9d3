//! `ringswarm sweep SWEEP.toml`: a grid over scenario keys × seeds, run in parallel, resumable,
//! with per-case statistics and plots.
//!
//! Every finished run is written at once, atomically (`runs/case-CCCC-seed-S.json`, written
//! beside and renamed), so an interrupted sweep keeps every finished run and a second
//! invocation runs only what is missing (`force` re-runs everything). Once the runs are done
//! (or stopped), the outputs are rebuilt from every run file present: `runs.csv` and
//! `runs.parquet` (one row per case and seed, [`parquet`]), `summary.csv` (one row per case: n, mean, standard deviation and a seeded
//! bootstrap 95 % interval of each metric, [`stats`]), one plot per metric against the first
//! swept key with the interval as a filled band, and KL(t) per case as its mean with a band.
pub mod parquet;
pub mod spec;
pub mod stats;

use crate::engine::run_inprocess;
use crate::experiment::ProcessRunner;
use crate::plot::{band_plot, Series, YScale};
use crate::report::RunRecord;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use spec::{Case, Spec};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// The metrics a sweep aggregates, in column order.
pub const METRICS: [&str; 5] = [
    "final_kl",
    "final_l2",
    "final_w1",
    "settling_time",
    "peak_kl_after_disturbance",
];

/// One run of a sweep: its case, seed and metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRow {
    pub case: usize,
    pub label: String,
    pub seed: u64,
    /// (key, value) of each swept key.
    pub point: Vec<(String, String)>,
    pub final_kl: f64,
    pub final_l2: f64,
    pub final_w1: f64,
    pub settling_time: Option<f64>,
    pub peak_kl_after_disturbance: Option<f64>,
    pub wall_s: f64,
    /// The largest |u_i| demanded before saturation, and the saturated fraction of
    /// agent-ticks (`summary.json`'s).
    #[serde(default)]
    pub max_command: f64,
    #[serde(default)]
    pub saturated_fraction: f64,
    /// [t, KL] every 0.1.
    pub kl: Vec<[f64; 2]>,
}

impl RunRow {
    fn of(case: &Case, seed: u64, rec: &RunRecord) -> Self {
        let s = &rec.summary;
        RunRow {
            case: case.index,
            label: case.label.clone(),
            seed,
            point: case.point.clone(),
            final_kl: s.final_kl,
            final_l2: s.final_l2,
            final_w1: s.final_w1,
            settling_time: s.settling_time,
            peak_kl_after_disturbance: s.peak_kl_after_disturbance,
            wall_s: s.wall_s,
            max_command: s.max_command,
            saturated_fraction: s.saturated_fraction,
            kl: s.kl.clone(),
        }
    }

    /// The value of metric `m` (one of [`METRICS`]); NaN where it does not apply.
    pub fn metric(&self, m: &str) -> f64 {
        match m {
            "final_kl" => self.final_kl,
            "final_l2" => self.final_l2,
            "final_w1" => self.final_w1,
            "settling_time" => self.settling_time.unwrap_or(f64::NAN),
            "peak_kl_after_disturbance" => self.peak_kl_after_disturbance.unwrap_or(f64::NAN),
            _ => f64::NAN,
        }
    }
}

/// How the runs are executed.
pub enum Runner<'a> {
    /// The in-process engine on `jobs` threads.
    InProcess { jobs: usize },
    /// Real processes, one run at a time (each run is N + 1 processes already).
    Processes(ProcessRunner<'a>),
}

/// What a sweep invocation did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Outcome {
    pub runs: usize,
    /// Run now.
    pub ran: usize,
    /// Found finished from an earlier invocation.
    pub kept: usize,
    /// Not run (stopped first).
    pub missing: usize,
}

fn run_file(dir: &Path, case: usize, seed: u64) -> PathBuf {
    dir.join("runs")
        .join(format!("case-{case:04}-seed-{seed}.json"))
}

/// Writes `bytes` to `path` atomically (a temporary file beside it, then a rename).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {}", tmp.display()))
}

/// A finished run of `case` at `seed` in `dir`, if one is there and is that case's.
fn finished(dir: &Path, case: &Case, seed: u64) -> Option<RunRow> {
    let text = std::fs::read_to_string(run_file(dir, case.index, seed)).ok()?;
    let row: RunRow = serde_json::from_str(&text).ok()?;
    (row.label == case.label && row.seed == seed).then_some(row)
}

/// Runs the sweep into `dir`: what is not there yet (everything with `force`), until `stop`
/// is set; `progress(done, total)` after each run; then writes the outputs from every
/// finished run.
pub fn run(
    spec: &Spec,
    dir: &Path,
    runner: Runner<'_>,
    force: bool,
    stop: &AtomicBool,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Outcome> {
    std::fs::create_dir_all(dir.join("runs"))
        .with_context(|| format!("creating {}", dir.join("runs").display()))?;
    std::fs::write(dir.join("sweep.toml"), &spec.text).context("writing sweep.toml")?;
    let cases = spec.cases()?;
    crate::provenance::write(dir, &cases[0].scenario, None)?;
    let all: Vec<(usize, u64)> = cases
        .iter()
        .flat_map(|c| spec.seed_list().map(move |s| (c.index, s)))
        .collect();
    let todo: Vec<(usize, u64)> = all
        .iter()
        .copied()
        .filter(|&(c, s)| force || finished(dir, &cases[c], s).is_none())
        .collect();
    let kept = all.len() - todo.len();
    let done = AtomicUsize::new(kept);
    progress(kept, all.len());
    let one = |c: usize, seed: u64, rec: Result<RunRecord>| -> Result<()> {
        let case = &cases[c];
        let rec = rec.with_context(|| format!("case {} seed {seed}", case.label))?;
        let row = RunRow::of(case, seed, &rec);
        write_atomic(&run_file(dir, c, seed), &serde_json::to_vec(&row)?)?;
        progress(done.fetch_add(1, Ordering::Relaxed) + 1, all.len());
        Ok(())
    };
    let scenario_of = |c: usize, seed: u64| {
        spec.scenario(&cases[c].point, seed)
            .with_context(|| format!("case {} seed {seed}", cases[c].label))
    };
    match runner {
        Runner::InProcess { jobs } => {
            let next = AtomicUsize::new(0);
            let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
            std::thread::scope(|scope| {
                for _ in 0..jobs.clamp(1, todo.len().max(1)) {
                    scope.spawn(|| loop {
                        if stop.load(Ordering::Relaxed) {
                            break;
                        }
                        let Some(&(c, seed)) = todo.get(next.fetch_add(1, Ordering::Relaxed))
                        else {
                            break;
                        };
                        let r = scenario_of(c, seed)
                            .and_then(|s| one(c, seed, run_inprocess(&s, &mut |_| {})));
                        if let Err(e) = r {
                            if let Ok(mut slot) = first_error.lock() {
                                slot.get_or_insert(e);
                            }
                            stop.store(true, Ordering::Relaxed);
                        }
                    });
                }
            });
            if let Some(e) = first_error.into_inner().ok().flatten() {
                // what finished is kept; the outputs still say so
                write_outputs(spec, &cases, dir)?;
                return Err(e);
            }
        }
        Runner::Processes(runner) => {
            for &(c, seed) in &todo {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                let s = scenario_of(c, seed)?;
                let run_dir = dir.join("runs").join(format!("case-{c:04}-seed-{seed}"));
                one(c, seed, runner(&s, &run_dir))?;
            }
        }
    }
    let present = write_outputs(spec, &cases, dir)?;
    Ok(Outcome {
        runs: all.len(),
        ran: present - kept.min(present),
        kept,
        missing: all.len() - present,
    })
}

/// Every finished run of `cases` in `dir`, in case and seed order.
pub fn load_rows(spec: &Spec, cases: &[Case], dir: &Path) -> Vec<RunRow> {
    cases
        .iter()
        .flat_map(|c| spec.seed_list().filter_map(move |s| finished(dir, c, s)))
        .collect()
}

/// A swept value as a number for a plot's x axis (an angle string such as `"0.4pi"` too).
fn numeric(v: &str) -> Option<f64> {
    ringswarm_proto::scenario::parse_angle(v.trim_matches('"'))
}

/// `runs.csv`, `summary.csv` and the plots from the finished runs; returns how many there were.
fn write_outputs(spec: &Spec, cases: &[Case], dir: &Path) -> Result<usize> {
    let rows = load_rows(spec, cases, dir);
    let axes: Vec<&str> = spec.grid.iter().map(|a| a.key.as_str()).collect();
    let opt = |v: f64| {
        if v.is_finite() {
            v.to_string()
        } else {
            String::new()
        }
    };
    let csv_text = |s: &str| s.trim_matches('"').replace(',', ";");
    // runs.csv
    let mut out = String::new();
    out.push_str("case,label,seed");
    for a in &axes {
        out.push_str(&format!(",{a}"));
    }
    out.push_str(&format!(",{},wall_s\n", METRICS.join(",")));
    for r in &rows {
        out.push_str(&format!("{},\"{}\",{}", r.case, r.label, r.seed));
        for (_, v) in &r.point {
            out.push_str(&format!(",{}", csv_text(v)));
        }
        for m in METRICS {
            out.push_str(&format!(",{}", opt(r.metric(m))));
        }
        out.push_str(&format!(",{}\n", r.wall_s));
    }
    write_atomic(&dir.join("runs.csv"), out.as_bytes())?;
    let tmp = dir.join(format!("runs.parquet.tmp.{}", std::process::id()));
    parquet::write(&tmp, &axes, &rows)?;
    std::fs::rename(&tmp, dir.join("runs.parquet")).context("renaming runs.parquet")?;
    // summary.csv
    let mut out = String::from("case,label");
    for a in &axes {
        out.push_str(&format!(",{a}"));
    }
    for m in METRICS {
        out.push_str(&format!(",{m}_n,{m}_mean,{m}_sd,{m}_ci_lo,{m}_ci_hi"));
    }
    out.push('\n');
    let mut per_case: Vec<(&Case, Vec<Option<stats::Stats>>)> = Vec::new();
    for c in cases {
        let mine: Vec<&RunRow> = rows.iter().filter(|r| r.case == c.index).collect();
        if mine.is_empty() {
            continue;
        }
        let st: Vec<Option<stats::Stats>> = METRICS
            .iter()
            .map(|m| {
                let v: Vec<f64> = mine.iter().map(|r| r.metric(m)).collect();
                stats::stats(&v, c.index as u64)
            })
            .collect();
        out.push_str(&format!("{},\"{}\"", c.index, c.label));
        for (_, v) in &c.point {
            out.push_str(&format!(",{}", csv_text(v)));
        }
        for s in &st {
            match s {
                Some(s) => out.push_str(&format!(
                    ",{},{},{},{},{}",
                    s.n, s.mean, s.sd, s.ci_lo, s.ci_hi
                )),
                None => out.push_str(",0,,,,"),
            }
        }
        out.push('\n');
        per_case.push((c, st));
    }
    write_atomic(&dir.join("summary.csv"), out.as_bytes())?;
    plots(spec, &per_case, &rows, dir)?;
    let mut f = std::fs::File::create(dir.join("cases.txt")).context("cases.txt")?;
    for c in cases {
        writeln!(f, "{} {}", c.index, c.label)?;
    }
    Ok(rows.len())
}

/// One plot per metric against the first swept key (one line per value of the other keys, the
/// 95 % interval as a band around it), and KL(t) per case (mean over seeds, with its band).
fn plots(
    spec: &Spec,
    per_case: &[(&Case, Vec<Option<stats::Stats>>)],
    rows: &[RunRow],
    dir: &Path,
) -> Result<()> {
    let Some(first) = spec.grid.first() else {
        return Ok(());
    };
    for (mi, m) in METRICS.iter().enumerate() {
        let mut groups: Vec<(String, Vec<(f64, stats::Stats)>)> = Vec::new();
        for (c, st) in per_case {
            let (Some(s), Some(x)) = (st[mi], numeric(&c.point[0].1)) else {
                continue;
            };
            let rest: Vec<String> = c.point[1..]
                .iter()
                .map(|(k, v)| format!("{k}={}", v.trim_matches('"')))
                .collect();
            let name = if rest.is_empty() {
                m.to_string()
            } else {
                rest.join(",")
            };
            match groups.iter_mut().find(|g| g.0 == name) {
                Some(g) => g.1.push((x, s)),
                None => groups.push((name, vec![(x, s)])),
            }
        }
        if groups.is_empty() {
            continue;
        }
        let mut series = Vec::new();
        let mut bands = Vec::new();
        for (name, mut pts) in groups.into_iter().take(8) {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            series.push(Series {
                label: format!("{name} (mean, 95 % CI)"),
                points: pts.iter().map(|(x, s)| (*x, s.mean)).collect(),
            });
            bands.push(pts.iter().map(|(x, s)| (*x, s.ci_lo, s.ci_hi)).collect());
        }
        let y = if m.contains("kl") {
            YScale::Log
        } else {
            YScale::Linear
        };
        band_plot(
            &dir.join(m),
            &format!("{m} — {} ({} seeds per case)", spec.name, spec.seeds),
            &first.key,
            m,
            &series,
            &bands,
            y,
            true,
        )?;
    }
    // KL(t): mean and bootstrap interval over seeds, per case (the first 8)
    let mut series = Vec::new();
    let mut bands = Vec::new();
    for (c, _) in per_case.iter().take(8) {
        let mine: Vec<&RunRow> = rows.iter().filter(|r| r.case == c.index).collect();
        let len = mine.iter().map(|r| r.kl.len()).min().unwrap_or(0);
        let mut mean = Vec::new();
        let mut band = Vec::new();
        for k in 0..len {
            let v: Vec<f64> = mine.iter().map(|r| r.kl[k][1]).collect();
            if let Some(s) = stats::stats(&v, k as u64) {
                let t = mine[0].kl[k][0];
                mean.push((t, s.mean));
                band.push((t, s.ci_lo, s.ci_hi));
            }
        }
        series.push(Series {
            label: c.label.clone(),
            points: mean,
        });
        bands.push(band);
    }
    band_plot(
        &dir.join("kl_t"),
        &format!("KL over time — {} (mean over seeds, 95 % CI)", spec.name),
        "t",
        "D_KL(ρ̂ ‖ ρ̂^d)",
        &series,
        &bands,
        YScale::Log,
        false,
    )
}
