//! `ringswarm experiment NAME`: the paper's experiments (docs/results.md), each case run in-process
//! with the local law and, beside it, the paper-grid reference; and the network experiments
//! (`delay`, `loss`: [`network`]), local law only.
pub mod network;
pub mod robustness;
pub mod schedule;

use crate::engine::run_inprocess;
use crate::plot::{line_plot, points_plot, Series, YScale};
use crate::report::RunRecord;
use anyhow::{Context, Result};
use ringswarm_proto::scenario::{ControllerKind, KernelParams, ModelKernel, Scale, Scenario};
use schemars::JsonSchema;
use serde::Serialize;
use std::f64::consts::PI;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExperimentName {
    LimitedSensing,
    Disturbance,
    Kernel,
    Integral,
    All,
    /// Sensing delay sweep (not in `all`).
    Delay,
    /// Entry-loss sweep (not in `all`).
    Loss,
    /// Robot-like plants: saturation, second-order lag, actuation noise (not in `all`).
    Robustness,
}

impl std::fmt::Display for ExperimentName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::LimitedSensing => "limited-sensing",
            Self::Disturbance => "disturbance",
            Self::Kernel => "kernel",
            Self::Integral => "integral",
            Self::All => "all",
            Self::Delay => "delay",
            Self::Loss => "loss",
            Self::Robustness => "robustness",
        })
    }
}

/// `params` of a case in `results.json` (delta in radians).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CaseParams {
    pub kp: f64,
    pub ki: f64,
    pub delta: f64,
    pub d_hat: f64,
    /// G, L of the model kernel f̃ the case ran with (the plant's unless the case sets them).
    pub g: f64,
    pub l: f64,
    pub scale: String,
    pub sensing_margin: f64,
    pub controller: String,
    pub mass_coordinate: String,
    /// Grid points M of the fields (and of the paper-grid law).
    pub grid: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CaseResult {
    pub experiment: String,
    pub name: String,
    pub params: CaseParams,
    pub final_kl: f64,
    pub kl_at_3: f64,
    /// L² and W₁ to the target at t_f, the 5 % settling time of KL, the peak KL after a
    /// disturbance's switch-on (the definitions of `summary.json`).
    pub final_l2: f64,
    pub final_w1: f64,
    pub settling_time: Option<f64>,
    pub peak_kl_after_disturbance: Option<f64>,
    pub mass_coord_error_max: i64,
    pub wall_s: f64,
    /// [t, KL] every 0.1.
    pub kl: Vec<[f64; 2]>,
    /// `delay` and `loss` cases: delay, K_p·τ, oscillation, settled.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub network: Option<network::NetworkCase>,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Results {
    pub experiment: String,
    pub scale: String,
    pub cases: Vec<CaseResult>,
    /// `delay`: the free-mode processes runs at their measured latency.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub free: Vec<network::free::FreeCase>,
    pub wall_s: f64,
}

/// One case to run: which experiment, a name, the scenario.
#[derive(Debug, Clone)]
pub struct Case {
    pub experiment: &'static str,
    pub name: String,
    pub scenario: Scenario,
}

fn base(scale: Scale, sets: &[String]) -> Result<Scenario> {
    let mut all = vec![
        format!("swarm.scale={scale}"),
        "runtime.engine=inprocess".to_string(),
    ];
    all.extend_from_slice(sets);
    Ok(Scenario::from_sources(None, &all)?)
}

fn with(s: &Scenario, f: impl FnOnce(&mut Scenario)) -> Scenario {
    let mut s = s.clone();
    f(&mut s);
    s
}

fn pi_label(x: f64) -> String {
    format!("{}pi", (x / PI * 100.0).round() / 100.0)
}

/// Grid of the paper-grid reference in experiments. At the paper's M = 512 the reference is
/// not converged on the unstable K_p = 10, Δ ≤ 0.2π cases (final KL 0.168 at M = 512, 0.204 at
/// M = 2048 and 0.2045 at M = 8192, where the local law gives 0.2046 at any M); M = 2048 is.
pub(crate) const REFERENCE_GRID: usize = 2048;

/// Adds `s` once per controller (local law, paper-grid reference).
fn push_both(out: &mut Vec<Case>, experiment: &'static str, name: &str, s: &Scenario) {
    for (label, c) in [
        ("local", ControllerKind::Local),
        ("paper-grid", ControllerKind::PaperGrid),
    ] {
        out.push(Case {
            experiment,
            name: format!("{name} {label}"),
            scenario: with(s, |s| {
                s.control.controller = c;
                if c == ControllerKind::PaperGrid {
                    s.runtime.grid = s.runtime.grid.max(REFERENCE_GRID);
                }
                s.name = format!("{experiment} {name} {label}");
            }),
        });
    }
}

/// The cases of one experiment (the paper's set-up with the variants we report beside it).
pub fn cases(name: ExperimentName, scale: Scale, sets: &[String]) -> Result<Vec<Case>> {
    let b = base(scale, sets)?;
    let names: Vec<ExperimentName> = match name {
        ExperimentName::All => vec![
            ExperimentName::LimitedSensing,
            ExperimentName::Disturbance,
            ExperimentName::Kernel,
            ExperimentName::Integral,
        ],
        n => vec![n],
    };
    let mut out = Vec::new();
    for n in names {
        match n {
            ExperimentName::LimitedSensing => {
                for kp in [10.0, 100.0, 1000.0] {
                    for frac in [0.1, 0.2, 0.4, 0.7, 1.0] {
                        let delta = frac * PI;
                        let name = format!("kp={kp} delta={}", pi_label(delta));
                        let s = with(&b, |s| {
                            s.control.kp = kp;
                            s.control.delta = delta;
                        });
                        push_both(&mut out, "limited-sensing", &name, &s);
                        // the same local law sensing exactly Δ (m = 0)
                        out.push(Case {
                            experiment: "limited-sensing",
                            name: format!("{name} local m=0"),
                            scenario: with(&s, |s| {
                                s.control.sensing_margin = 0.0;
                                s.name = format!("limited-sensing {name} local m=0");
                            }),
                        });
                    }
                }
            }
            ExperimentName::Disturbance => {
                for kp in [10.0, 100.0] {
                    for d_hat in [0.5 * PI, 1.5 * PI] {
                        let s = with(&b, |s| {
                            s.control.kp = kp;
                            s.disturbance.amplitude = d_hat;
                            s.disturbance.t_on = 3.0;
                        });
                        push_both(
                            &mut out,
                            "disturbance",
                            &format!("kp={kp} d={}", pi_label(d_hat)),
                            &s,
                        );
                    }
                }
            }
            ExperimentName::Kernel => {
                for gl in [0.1, 0.5, 0.9] {
                    let s = with(&b, |s| {
                        s.control.kp = 10.0;
                        s.control.model_kernel =
                            ModelKernel::explicit(KernelParams { g: gl, l: gl });
                    });
                    push_both(&mut out, "kernel", &format!("G=L={gl}"), &s);
                }
            }
            ExperimentName::Integral => {
                for ki in [0.0, 0.1] {
                    let s = with(&b, |s| {
                        s.control.kp = 10.0;
                        s.control.ki = ki;
                        s.control.delta = 0.1 * PI;
                    });
                    push_both(&mut out, "integral", &format!("delta=0.1pi ki={ki}"), &s);
                    let s = with(&b, |s| {
                        s.control.kp = 10.0;
                        s.control.ki = ki;
                        s.control.model_kernel =
                            ModelKernel::explicit(KernelParams { g: 0.9, l: 0.9 });
                    });
                    push_both(&mut out, "integral", &format!("G=L=0.9 ki={ki}"), &s);
                }
            }
            ExperimentName::Delay => out.extend(network::delay_cases(&b)),
            ExperimentName::Loss => out.extend(network::loss_cases(&b)),
            // its own runner ([`robustness::run`]): sweeps over seeds
            ExperimentName::All | ExperimentName::Robustness => {}
        }
    }
    Ok(out)
}

/// KL at time t (the sample nearest to it).
fn kl_at(rec: &RunRecord, t: f64) -> f64 {
    kl_series_at(&rec.summary.kl, t)
}

/// KL at time t of a [t, KL] series (the sample nearest to it).
pub(crate) fn kl_series_at(kl: &[[f64; 2]], t: f64) -> f64 {
    kl.iter()
        .min_by(|a, b| (a[0] - t).abs().total_cmp(&(b[0] - t).abs()))
        .map_or(f64::NAN, |p| p[1])
}

/// The `params` of a case run with scenario `s`.
pub(crate) fn case_params(s: &Scenario) -> CaseParams {
    CaseParams {
        kp: s.control.kp,
        ki: s.control.ki,
        delta: s.control.delta,
        d_hat: s.disturbance.amplitude,
        g: s.model_kernel().g,
        l: s.model_kernel().l,
        scale: s.swarm.scale.to_string(),
        sensing_margin: s.control.sensing_margin,
        controller: s.control.controller.to_string(),
        mass_coordinate: s.control.mass_coordinate.to_string(),
        grid: s.runtime.grid,
    }
}

fn case_result(c: &Case, rec: &RunRecord) -> CaseResult {
    let s = &c.scenario;
    CaseResult {
        experiment: c.experiment.to_string(),
        name: c.name.clone(),
        params: case_params(s),
        final_kl: rec.summary.final_kl,
        kl_at_3: kl_at(rec, 3.0),
        final_l2: rec.summary.final_l2,
        final_w1: rec.summary.final_w1,
        settling_time: rec.summary.settling_time,
        peak_kl_after_disturbance: rec.summary.peak_kl_after_disturbance,
        mass_coord_error_max: rec.summary.mass_coord_error_max,
        wall_s: rec.summary.wall_s,
        kl: rec.summary.kl.clone(),
        network: matches!(c.experiment, "delay" | "loss").then(|| network::network_case(s, rec)),
    }
}

/// Runs `cases` on all cores (each case is sequential and deterministic), the longest first
/// ([`schedule::longest_first`]); the results come back in the order of `cases`.
pub fn run_cases(
    cases: &[Case],
    on_done: &(dyn Fn(&CaseResult) + Sync),
) -> Result<Vec<CaseResult>> {
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(cases.len().max(1));
    let order = schedule::longest_first(cases.iter().map(|c| &c.scenario));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<Result<CaseResult>>>> =
        cases.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(&i) = order.get(k) else { break };
                let c = &cases[i];
                let r = run_inprocess(&c.scenario, &mut |_| {})
                    .with_context(|| format!("case {}", c.name))
                    .map(|rec| case_result(c, &rec));
                if let Ok(cr) = &r {
                    on_done(cr);
                }
                if let Ok(mut slot) = slots[i].lock() {
                    *slot = Some(r);
                }
            });
        }
    });
    slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .map_err(|_| anyhow::anyhow!("a case worker panicked"))?
                .unwrap_or_else(|| Err(anyhow::anyhow!("a case did not run")))
        })
        .collect()
}

/// Runs a scenario as real processes (an agent process per agent and a coordinator) into a
/// run directory and returns its record: process supervision is the CLI's, so an experiment
/// that needs processes (free mode in `delay`) is handed it. The runner checks the machine's
/// limits before it spawns anything.
pub type ProcessRunner<'a> = &'a mut dyn FnMut(&Scenario, &Path) -> Result<RunRecord>;

/// Runs an experiment, writes `results.json` and one plot per experiment, prints the table.
pub fn run(
    name: ExperimentName,
    scale: Scale,
    sets: &[String],
    out: &Path,
    quiet: bool,
    free_rates: &[f64],
    processes: ProcessRunner<'_>,
) -> Result<()> {
    if name == ExperimentName::Robustness {
        let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
        let opts = robustness::Options {
            seeds: robustness::DEFAULT_SEEDS,
            jobs,
            quick: false,
        };
        return robustness::run(scale, sets, out, quiet, opts);
    }
    let started = std::time::Instant::now();
    let cases = cases(name, scale, sets)?;
    let pb = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(cases.len() as u64)
    };
    let results = run_cases(&cases, &|c| {
        pb.inc(1);
        pb.set_message(c.name.clone());
    })?;
    pb.finish_and_clear();
    let free = match name {
        ExperimentName::Delay => {
            network::free::run(&base(scale, sets)?, free_rates, out, quiet, processes)?
        }
        _ => Vec::new(),
    };
    let res = Results {
        experiment: name.to_string(),
        scale: scale.to_string(),
        cases: results,
        free,
        wall_s: started.elapsed().as_secs_f64(),
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // the first case's scenario stands for the experiment's (the cases differ in their keys,
    // each of which results.json lists)
    if let Some(c) = cases.first() {
        crate::provenance::write(out, &c.scenario, None)?;
    }
    let path = out.join("results.json");
    std::fs::write(&path, serde_json::to_string_pretty(&res)?)
        .with_context(|| format!("writing {}", path.display()))?;
    plots(&res, out)?;
    if matches!(name, ExperimentName::Delay | ExperimentName::Loss) {
        network::spacetimes(&cases, out)?;
    }
    print!("{}", table(&res));
    let free = match res.free.len() {
        0 => String::new(),
        n => format!(" (+ {n} free-mode processes runs)"),
    };
    println!(
        "{} cases{free} in {:.1} s -> {}",
        res.cases.len(),
        res.wall_s,
        out.display()
    );
    Ok(())
}

/// A Markdown table: one row per case.
pub fn table(res: &Results) -> String {
    if matches!(res.experiment.as_str(), "delay" | "loss") {
        return network::table(res);
    }
    let mut t = format!(
        "\n### {} ({} scale)\n\n| experiment | case | final KL | KL(t=3) | max mass-coord error |\n|---|---|---:|---:|---:|\n",
        res.experiment, res.scale
    );
    for c in &res.cases {
        t.push_str(&format!(
            "| {} | {} | {:.4} | {:.4} | {} |\n",
            c.experiment, c.name, c.final_kl, c.kl_at_3, c.mass_coord_error_max
        ));
    }
    t
}

fn plots(res: &Results, out: &Path) -> Result<()> {
    let mut experiments: Vec<&str> = res.cases.iter().map(|c| c.experiment.as_str()).collect();
    experiments.dedup();
    for e in experiments {
        let cases: Vec<&CaseResult> = res.cases.iter().filter(|c| c.experiment == e).collect();
        let title = format!("{e} ({} scale)", res.scale);
        if matches!(e, "delay" | "loss") {
            network::plots(res, out)?;
        } else if e == "limited-sensing" {
            // final KL vs Δ/π, one line per (K_p, variant)
            let mut keys: Vec<(f64, String)> = Vec::new();
            for c in &cases {
                let k = (c.params.kp, variant(c));
                if !keys.contains(&k) {
                    keys.push(k);
                }
            }
            let series: Vec<Series> = keys
                .iter()
                .map(|(kp, v)| Series {
                    label: format!("K_p = {kp}, {v}"),
                    points: cases
                        .iter()
                        .filter(|c| c.params.kp == *kp && variant(c) == *v)
                        .map(|c| (c.params.delta / PI, c.final_kl))
                        .collect(),
                })
                .collect();
            points_plot(
                &out.join(e),
                &title,
                "Δ/π",
                "final D_KL",
                &series,
                YScale::Log,
            )?;
        } else {
            let series: Vec<Series> = cases
                .iter()
                .map(|c| Series {
                    label: c.name.clone(),
                    points: c.kl.iter().map(|p| (p[0], p[1])).collect(),
                })
                .collect();
            line_plot(&out.join(e), &title, "t", "D_KL", &series, YScale::Log)?;
        }
    }
    Ok(())
}

fn variant(c: &CaseResult) -> String {
    if c.params.controller == "local" {
        format!("local m={}", c.params.sensing_margin)
    } else {
        c.params.controller.clone()
    }
}
