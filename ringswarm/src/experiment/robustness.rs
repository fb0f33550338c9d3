//! `experiment robustness`: the local law on robot-like plants (DESIGN §13), one plant key
//! varied at a time with the others off, for K_p ∈ {10, 100} × Δ ∈ {0.2π, π}.
//!
//! Sections (each a sweep of the library's [`crate::sweep`], in-process and parallel, written
//! under `sweeps/<section>/`):
//! - `baseline`: every plant key off (the kinematic plant of the paper);
//! - `v_max`: the command saturated to [−v_max, v_max];
//! - `tau`: the second-order plant v̇ = (u − v)/τ;
//! - `actuation_noise`: σ_a (Euler–Maruyama).
//!
//! Seeds vary `runtime.seed` and, with `swarm.initial = "random-uniform"`, the initial layout:
//! the saturated and lagged plants are deterministic, so an even start would give every seed
//! the same run and no spread; a random start gives the spread over initial conditions, the
//! noise runs over both. Each point is the mean over the seeds with the seeded bootstrap 95 %
//! interval of [`crate::sweep::stats`].
//!
//! And `disturbance-v_max`: the disturbance of `experiment disturbance` (d̂ ∈ {π/2, 3π/2},
//! uniform in x, switched on at t = 3; K_p ∈ {10, 100}, Δ = π, the even start of the paper,
//! deterministic: one run per point). The unsaturated run of each (K_p, d̂) is traced tick by
//! tick for u*, the largest |u_i| the law demands from the switch-on on (it must cancel the
//! interaction V^d as well as d̂, so u* exceeds d̂); then v_max = r·u* for r below and at 1,
//! each run traced for its own demand and how often the command is clamped after the
//! switch-on. Rejected: the final KL within [`REJECTED_FACTOR`] of the unsaturated run's.
use super::{case_params, kl_series_at, CaseParams};
use crate::engine::run_inprocess_traced;
use crate::plot::panels::{loglog_panels, Panel};
use crate::plot::StyledSeries;
use crate::sweep::{self, spec::Axis, spec::Spec, stats, RunRow, Runner};
use anyhow::{Context, Result};
use ringswarm_proto::scenario::{PlantModel, Scale, Scenario};
use serde::Serialize;
use std::f64::consts::PI;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

pub const KPS: [f64; 2] = [10.0, 100.0];
pub const DELTAS: [f64; 2] = [0.2 * PI, PI];
/// Seeds per point by default.
pub const DEFAULT_SEEDS: u64 = 5;

/// A final KL at most this many times the unsaturated run's counts as the disturbance rejected.
pub const REJECTED_FACTOR: f64 = 2.0;

/// How the experiment runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// Runs per point (seeds 0..seeds).
    pub seeds: u64,
    /// Runs at once.
    pub jobs: usize,
    /// The test-size experiment: 30 agents, t_f = 1, two values per key.
    pub quick: bool,
}

/// One swept plant key.
struct Key {
    section: &'static str,
    key: &'static str,
    /// Fixed beside it (the second-order model for τ).
    set: &'static [&'static str],
    full: &'static [f64],
    quick: &'static [f64],
    label: &'static str,
}

const KEYS: [Key; 3] = [
    Key {
        section: "v_max",
        key: "plant.v_max",
        set: &[],
        full: &[0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0],
        quick: &[0.3, 30.0],
        label: "v_max (rad per time unit)",
    },
    Key {
        section: "tau",
        key: "plant.tau",
        set: &["plant.model=second-order"],
        full: &[0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0],
        quick: &[0.003, 0.3],
        label: "τ (time units)",
    },
    Key {
        section: "actuation_noise",
        key: "plant.actuation_noise",
        set: &[],
        full: &[0.001, 0.01, 0.03, 0.1, 0.3, 1.0],
        quick: &[0.01, 1.0],
        label: "σ_a (rad per √time unit)",
    },
];

/// v_max / u* of `disturbance-v_max` (u*: the unsaturated run's demanded peak after the
/// switch-on).
const RATIOS: [f64; 10] = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.25];
const RATIOS_QUICK: [f64; 2] = [0.5, 2.0];
const D_HATS: [f64; 2] = [0.5 * PI, 1.5 * PI];

/// The plant a case ran with.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantParams {
    pub v_max: Option<f64>,
    pub model: String,
    /// τ of the second-order model (None: kinematic).
    pub tau: Option<f64>,
    pub actuation_noise: f64,
}

/// One point of a section: the mean over its seeds and the bootstrap bands.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobustCase {
    pub experiment: String,
    pub section: String,
    pub name: String,
    /// The varied key (`plant.v_max`, `plant.tau`, `plant.actuation_noise`; none in
    /// `baseline`) and its value.
    pub key: Option<String>,
    pub value: Option<f64>,
    pub params: CaseParams,
    pub plant: PlantParams,
    pub initial: String,
    /// Runs behind the point.
    pub seeds: usize,
    /// Means over the seeds.
    pub final_kl: f64,
    pub kl_at_3: f64,
    pub final_w1: f64,
    /// n, mean, sd and the 95 % interval of final KL and of final W₁ over the seeds.
    pub final_kl_band: Option<stats::Stats>,
    pub final_w1_band: Option<stats::Stats>,
    /// The largest |u_i| demanded (before saturation) over the seeds' runs, and the mean
    /// fraction of agent-ticks saturated.
    pub max_command: f64,
    pub saturated_fraction: f64,
    /// `tau`: K_p·τ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kp_tau: Option<f64>,
}

/// One run of `disturbance-v_max`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SaturationCase {
    pub experiment: String,
    pub section: String,
    pub name: String,
    pub params: CaseParams,
    pub plant: PlantParams,
    /// v_max / u* (None: unsaturated, the reference that measured u*).
    pub ratio: Option<f64>,
    pub final_kl: f64,
    pub kl_at_3: f64,
    pub final_w1: f64,
    pub peak_kl_after_disturbance: Option<f64>,
    /// Over the whole run (`summary.json`'s).
    pub max_command: f64,
    pub saturated_fraction: f64,
    /// From the switch-on on: the largest |u_i| demanded, and the fraction of agent-ticks
    /// whose command was clamped.
    pub max_command_after_on: f64,
    pub saturated_fraction_after_on: f64,
    /// final KL ≤ [`REJECTED_FACTOR`] × the unsaturated run's.
    pub rejected: bool,
}

/// Per (K_p, d̂): the saturation level the disturbance needs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Threshold {
    pub kp: f64,
    pub d_hat: f64,
    /// The unsaturated run's largest |u_i| after the switch-on, and over the whole run.
    pub demanded_after_on: f64,
    pub demanded_max: f64,
    /// The largest v_max on the grid that does not reject it and the smallest that does
    /// (every larger one rejecting too).
    pub v_max_failing: Option<f64>,
    pub v_max_rejecting: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobustnessResults {
    pub experiment: String,
    pub scale: String,
    pub quick: bool,
    pub seeds: u64,
    pub cases: Vec<RobustCase>,
    pub saturation: Vec<SaturationCase>,
    pub thresholds: Vec<Threshold>,
    pub wall_s: f64,
}

fn plant_params(s: &Scenario) -> PlantParams {
    let second = s.plant.model == PlantModel::SecondOrder;
    PlantParams {
        v_max: s.plant.v_max,
        model: s.plant.model.to_string(),
        tau: second.then_some(s.plant.tau),
        actuation_noise: s.plant.actuation_noise,
    }
}

/// The fixed keys of every case: the scale, in-process, the user's `--set`s, the quick size.
fn common(scale: Scale, sets: &[String], quick: bool) -> Vec<String> {
    let mut v = vec![
        format!("swarm.scale={scale}"),
        "runtime.engine=inprocess".to_string(),
    ];
    if quick {
        v.extend(["swarm.agents=30".to_string(), "plant.t_final=1".to_string()]);
    }
    v.extend_from_slice(sets);
    v
}

fn num(v: f64) -> String {
    format!("{v}")
}

/// The sweep of one section: K_p × Δ × (the key's values, if any).
fn section_spec(name: &str, common: &[String], key: Option<&Key>, opts: &Options) -> Result<Spec> {
    let mut set = common.to_vec();
    set.push("swarm.initial=random-uniform".into());
    let mut grid = vec![
        Axis {
            key: "control.delta".into(),
            values: DELTAS.iter().map(|d| num(*d)).collect(),
        },
        Axis {
            key: "control.kp".into(),
            values: KPS.iter().map(|k| num(*k)).collect(),
        },
    ];
    if let Some(k) = key {
        set.extend(k.set.iter().map(|s| s.to_string()));
        let values = if opts.quick { k.quick } else { k.full };
        grid.push(Axis {
            key: k.key.into(),
            values: values.iter().map(|v| num(*v)).collect(),
        });
    }
    // the sweep file the outputs keep (`sweep.toml`), parsed back: what ran is what it says,
    // and `ringswarm sweep sweeps/<section>/sweep.toml` runs the section again
    let mut text = format!(
        "name = \"robustness-{name}\"\nseeds = {}\n[set]\n",
        opts.seeds
    );
    let mut last: Vec<(&str, &str)> = Vec::new();
    for (k, v) in set.iter().filter_map(|s| s.split_once('=')) {
        last.retain(|(k2, _)| *k2 != k);
        last.push((k, v));
    }
    for (k, v) in last {
        text.push_str(&format!("{k:?} = {}\n", toml_value(v)));
    }
    text.push_str("[grid]\n");
    for a in &grid {
        text.push_str(&format!("{:?} = [{}]\n", a.key, a.values.join(", ")));
    }
    Spec::parse(&text, None).with_context(|| format!("the {name} sweep:\n{text}"))
}

/// A `--set` value as TOML: as given when it is a TOML value (a number, an array), else quoted.
fn toml_value(v: &str) -> String {
    if format!("x = {v}").parse::<toml::Table>().is_ok() {
        v.to_string()
    } else {
        format!("{v:?}")
    }
}

fn case_name(kp: f64, delta: f64, key: Option<(&str, f64)>) -> String {
    let mut n = format!("kp={kp} delta={}", super::pi_label(delta));
    if let Some((k, v)) = key {
        n.push_str(&format!(" {k}={v}"));
    }
    n
}

fn robust_cases(
    spec: &Spec,
    dir: &Path,
    section: &str,
    key: Option<&Key>,
) -> Result<Vec<RobustCase>> {
    let cases = spec.cases()?;
    let rows = sweep::load_rows(spec, &cases, dir);
    let mut out = Vec::new();
    for c in &cases {
        let mine: Vec<&RunRow> = rows.iter().filter(|r| r.case == c.index).collect();
        anyhow::ensure!(!mine.is_empty(), "{section}: case {} has no runs", c.label);
        let s = &c.scenario;
        let vals = |f: &dyn Fn(&RunRow) -> f64| -> Vec<f64> { mine.iter().map(|r| f(r)).collect() };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let kl = vals(&|r| r.final_kl);
        let w1 = vals(&|r| r.final_w1);
        let value = key.map(|k| match k.section {
            "v_max" => s.plant.v_max.unwrap_or(f64::NAN),
            "tau" => s.plant.tau,
            _ => s.plant.actuation_noise,
        });
        out.push(RobustCase {
            experiment: "robustness".into(),
            section: section.into(),
            name: case_name(
                s.control.kp,
                s.control.delta,
                key.zip(value).map(|(k, v)| (k.key, v)),
            ),
            key: key.map(|k| k.key.to_string()),
            value,
            params: case_params(s),
            plant: plant_params(s),
            initial: s.swarm.initial.to_string(),
            seeds: mine.len(),
            final_kl: mean(&kl),
            kl_at_3: mean(&vals(&|r| kl_series_at(&r.kl, 3.0))),
            final_w1: mean(&w1),
            final_kl_band: stats::stats(&kl, c.index as u64),
            final_w1_band: stats::stats(&w1, c.index as u64),
            max_command: vals(&|r| r.max_command).into_iter().fold(0.0, f64::max),
            saturated_fraction: mean(&vals(&|r| r.saturated_fraction)),
            kp_tau: (section == "tau").then_some(s.control.kp * s.plant.tau),
        });
    }
    Ok(out)
}

/// The scenarios of `disturbance-v_max` for K_p × d̂: with `demand` None the unsaturated
/// references; else, for each (K_p, d̂, u*) of `demand` (u* the reference's largest |u_i|
/// after the switch-on), v_max = r·u* for each ratio r.
fn saturation_scenarios(
    common: &[String],
    quick: bool,
    demand: Option<&[(f64, f64, f64)]>,
) -> Result<Vec<(Option<f64>, Scenario)>> {
    let ratios: &[f64] = if quick { &RATIOS_QUICK } else { &RATIOS };
    let t_on = if quick { 0.5 } else { 3.0 };
    let mut out = Vec::new();
    for kp in KPS {
        for d in D_HATS {
            let sat: Vec<Option<(f64, f64)>> = match demand {
                None => vec![None],
                Some(refs) => {
                    let Some(&(_, _, u)) = refs.iter().find(|r| r.0 == kp && r.1 == d) else {
                        continue;
                    };
                    ratios.iter().map(|&r| Some((r, r * u))).collect()
                }
            };
            for rv in sat {
                let mut sets = common.to_vec();
                sets.extend([
                    format!("control.kp={kp}"),
                    format!("disturbance.amplitude={d}"),
                    format!("disturbance.t_on={t_on}"),
                ]);
                if let Some((_, v)) = rv {
                    sets.push(format!("plant.v_max={v}"));
                }
                let mut s = Scenario::from_sources(None, &sets)?;
                s.name = format!(
                    "robustness disturbance-v_max kp={kp} d={}{}",
                    super::pi_label(d),
                    rv.map_or(String::new(), |(r, _)| format!(" v_max={r}u*"))
                );
                out.push((rv.map(|(r, _)| r), s));
            }
        }
    }
    Ok(out)
}

/// Runs one traced `disturbance-v_max` case.
fn saturation_case(ratio: Option<f64>, s: &Scenario) -> Result<SaturationCase> {
    let on = (s.disturbance.t_on / s.plant.dt).round() as u64;
    let (mut demanded, mut clamped, mut after) = (0.0f64, 0u64, 0u64);
    let v_max = s.plant.v_max.unwrap_or(f64::INFINITY);
    let rec = run_inprocess_traced(s, &mut |k, agents| {
        if k < on {
            return;
        }
        for a in agents {
            let u = a.last_motion().demanded.abs();
            demanded = demanded.max(u);
            after += 1;
            if u > v_max {
                clamped += 1;
            }
        }
    })
    .with_context(|| s.name.clone())?;
    let sm = &rec.summary;
    Ok(SaturationCase {
        experiment: "robustness".into(),
        section: "disturbance-v_max".into(),
        name: s
            .name
            .trim_start_matches("robustness disturbance-v_max ")
            .into(),
        params: case_params(s),
        plant: plant_params(s),
        ratio,
        final_kl: sm.final_kl,
        kl_at_3: kl_series_at(&sm.kl, 3.0),
        final_w1: sm.final_w1,
        peak_kl_after_disturbance: sm.peak_kl_after_disturbance,
        max_command: sm.max_command,
        saturated_fraction: sm.saturated_fraction,
        max_command_after_on: demanded,
        saturated_fraction_after_on: if after > 0 {
            clamped as f64 / after as f64
        } else {
            0.0
        },
        rejected: false,
    })
}

/// Runs the traced cases on `jobs` threads, in order.
fn run_saturation(
    scenarios: &[(Option<f64>, Scenario)],
    jobs: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<SaturationCase>> {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Vec<Mutex<Option<Result<SaturationCase>>>> =
        scenarios.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, scenarios.len().max(1)) {
            scope.spawn(|| loop {
                if failed.load(Ordering::Relaxed) {
                    break;
                }
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some((r, s)) = scenarios.get(i) else {
                    break;
                };
                let res = saturation_case(*r, s);
                if res.is_err() {
                    failed.store(true, Ordering::Relaxed);
                }
                progress();
                if let Ok(mut slot) = slots[i].lock() {
                    *slot = Some(res);
                }
            });
        }
    });
    let out: Vec<SaturationCase> = slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .map_err(|_| anyhow::anyhow!("a case worker panicked"))?
                .unwrap_or_else(|| Err(anyhow::anyhow!("a case did not run")))
        })
        .collect::<Result<_>>()?;
    Ok(out)
}

/// Marks each saturated run rejected or not against the unsaturated run of its (K_p, d̂).
fn mark_rejected(mut out: Vec<SaturationCase>) -> Vec<SaturationCase> {
    // rejected: against the unsaturated run of the same (K_p, d̂)
    let reference: Vec<(f64, f64, f64)> = out
        .iter()
        .filter(|c| c.ratio.is_none())
        .map(|c| (c.params.kp, c.params.d_hat, c.final_kl))
        .collect();
    for c in &mut out {
        if let Some(&(_, _, kl)) = reference
            .iter()
            .find(|r| r.0 == c.params.kp && r.1 == c.params.d_hat)
        {
            c.rejected = c.final_kl <= REJECTED_FACTOR * kl;
        }
    }
    out
}

fn thresholds(cases: &[SaturationCase]) -> Vec<Threshold> {
    let mut out = Vec::new();
    for kp in KPS {
        for d in D_HATS {
            let mine: Vec<&SaturationCase> = cases
                .iter()
                .filter(|c| c.params.kp == kp && c.params.d_hat == d)
                .collect();
            let Some(free) = mine.iter().find(|c| c.ratio.is_none()) else {
                continue;
            };
            let mut sat: Vec<&&SaturationCase> =
                mine.iter().filter(|c| c.ratio.is_some()).collect();
            sat.sort_by(|a, b| {
                let v = |c: &SaturationCase| c.plant.v_max.unwrap_or(f64::INFINITY);
                v(a).total_cmp(&v(b))
            });
            // the smallest v_max from which on every larger one rejects
            let first_ok = (0..sat.len())
                .find(|&i| sat[i..].iter().all(|c| c.rejected))
                .unwrap_or(sat.len());
            out.push(Threshold {
                kp,
                d_hat: d,
                demanded_after_on: free.max_command_after_on,
                demanded_max: free.max_command,
                v_max_failing: first_ok
                    .checked_sub(1)
                    .and_then(|i| sat.get(i))
                    .and_then(|c| c.plant.v_max),
                v_max_rejecting: sat.get(first_ok).and_then(|c| c.plant.v_max),
            });
        }
    }
    out
}

/// Runs the experiment into `out`: the sweeps under `sweeps/`, `results.json`, one plot per
/// key (`robustness-<section>.png/.svg`) and the disturbance's (`robustness-disturbance-v_max`);
/// prints the tables.
pub fn run(scale: Scale, sets: &[String], out: &Path, quiet: bool, opts: Options) -> Result<()> {
    let started = std::time::Instant::now();
    let common = common(scale, sets, opts.quick);
    let mut specs: Vec<(&str, Option<&Key>, Spec)> = vec![(
        "baseline",
        None,
        section_spec("baseline", &common, None, &opts)?,
    )];
    for k in &KEYS {
        specs.push((
            k.section,
            Some(k),
            section_spec(k.section, &common, Some(k), &opts)?,
        ));
    }
    let mut even = common.clone();
    even.push("swarm.initial=even".into());
    let refs = saturation_scenarios(&even, opts.quick, None)?;
    let ratios = if opts.quick {
        RATIOS_QUICK.len()
    } else {
        RATIOS.len()
    };
    let total: u64 = specs
        .iter()
        .map(|(_, _, s)| s.cases().map_or(0, |c| c.len() as u64) * s.seeds)
        .sum::<u64>()
        + (refs.len() * (1 + ratios)) as u64;
    let pb = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total)
    };
    let stop = AtomicBool::new(false);
    let mut cases = Vec::new();
    let mut base_done = 0u64;
    for (section, key, spec) in &specs {
        let dir = out.join("sweeps").join(section);
        pb.set_message(section.to_string());
        let o = sweep::run(
            spec,
            &dir,
            Runner::InProcess { jobs: opts.jobs },
            false,
            &stop,
            &|done, _| pb.set_position(base_done + done as u64),
        )
        .with_context(|| format!("section {section}"))?;
        base_done += o.runs as u64;
        cases.extend(robust_cases(spec, &dir, section, *key)?);
    }
    pb.set_message("disturbance-v_max");
    // first the unsaturated references, whose demanded speed u* sets the saturation levels
    let mut saturation = run_saturation(&refs, opts.jobs, &|| pb.inc(1))?;
    let demand: Vec<(f64, f64, f64)> = saturation
        .iter()
        .map(|c| (c.params.kp, c.params.d_hat, c.max_command_after_on))
        .collect();
    let sat = saturation_scenarios(&even, opts.quick, Some(&demand))?;
    saturation.extend(run_saturation(&sat, opts.jobs, &|| pb.inc(1))?);
    let saturation = mark_rejected(saturation);
    pb.finish_and_clear();
    let res = RobustnessResults {
        experiment: "robustness".into(),
        scale: scale.to_string(),
        quick: opts.quick,
        seeds: opts.seeds,
        thresholds: thresholds(&saturation),
        cases,
        saturation,
        wall_s: started.elapsed().as_secs_f64(),
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if let Some((_, _, spec)) = specs.first() {
        if let Some(c) = spec.cases()?.first() {
            crate::provenance::write(out, &c.scenario, None)?;
        }
    }
    let path = out.join("results.json");
    std::fs::write(&path, serde_json::to_string_pretty(&res)?)
        .with_context(|| format!("writing {}", path.display()))?;
    plots(&res, out)?;
    print!("{}", table(&res));
    println!(
        "{} points ({} runs) + {} disturbance runs in {:.1} s -> {}",
        res.cases.len(),
        base_done,
        res.saturation.len(),
        res.wall_s,
        out.display()
    );
    Ok(())
}

fn group_label(kp: f64, delta: f64) -> String {
    format!(
        "K_p = {kp}, Δ = {}",
        super::pi_label(delta).replace("pi", "π")
    )
}

/// A group's curve (the means) and band (the 95 % intervals) from `(x, stats)` points.
fn curve(label: String, pts: &[(f64, stats::Stats)]) -> (StyledSeries, crate::plot::Band) {
    (
        StyledSeries {
            label,
            points: pts.iter().map(|(x, s)| (*x, s.mean)).collect(),
            dashed: false,
        },
        pts.iter().map(|(x, s)| (*x, s.ci_lo, s.ci_hi)).collect(),
    )
}

fn plots(res: &RobustnessResults, out: &Path) -> Result<()> {
    type Metric = fn(&RobustCase) -> Option<stats::Stats>;
    let metrics: [(&str, Metric); 2] = [
        ("final D_KL", |c| c.final_kl_band),
        ("final W₁", |c| c.final_w1_band),
    ];
    for k in &KEYS {
        let mut panels: Vec<Panel> = metrics
            .iter()
            .map(|(y, _)| Panel {
                y_label: (*y).into(),
                ..Panel::default()
            })
            .collect();
        for kp in KPS {
            for delta in DELTAS {
                let of = |section: &str| -> Vec<&RobustCase> {
                    res.cases
                        .iter()
                        .filter(|c| {
                            c.section == section && c.params.kp == kp && c.params.delta == delta
                        })
                        .collect()
                };
                let base = of("baseline");
                let mine = of(k.section);
                for (panel, (_, f)) in panels.iter_mut().zip(&metrics) {
                    let pts: Vec<(f64, stats::Stats)> = mine
                        .iter()
                        .filter_map(|c| Some((c.value?, f(c)?)))
                        .collect();
                    let (series, band) = curve(group_label(kp, delta), &pts);
                    panel.series.push(series);
                    panel.bands.push(band);
                    panel
                        .baselines
                        .push(base.first().and_then(|c| f(c)).map(|s| s.mean));
                }
            }
        }
        loglog_panels(
            &out.join(format!("robustness-{}", k.section)),
            &format!(
                "final KL and W₁ against {} (mean over {} seeds, 95 % bootstrap band; dashed: key off)",
                k.key, res.seeds
            ),
            k.label,
            &panels,
        )?;
    }
    // the disturbance under saturation: final KL against v_max / u* (one run per point)
    let mut panel = Panel {
        y_label: "final D_KL".into(),
        ..Panel::default()
    };
    for kp in KPS {
        for d in D_HATS {
            let mine: Vec<&SaturationCase> = res
                .saturation
                .iter()
                .filter(|c| c.params.kp == kp && c.params.d_hat == d)
                .collect();
            panel.series.push(StyledSeries {
                label: format!("K_p = {kp}, d̂ = {}", super::pi_label(d).replace("pi", "π")),
                points: mine
                    .iter()
                    .filter_map(|c| Some((c.ratio?, c.final_kl)))
                    .collect(),
                dashed: false,
            });
            panel.bands.push(Vec::new());
            panel
                .baselines
                .push(mine.iter().find(|c| c.ratio.is_none()).map(|c| c.final_kl));
        }
    }
    loglog_panels(
        &out.join("robustness-disturbance-v_max"),
        "disturbance d̂ switched on under saturation (Δ = π, even start; dashed: unsaturated)",
        "v_max / u* (u*: the unsaturated run's largest abs(u_i) after the switch-on)",
        &[panel],
    )
}

fn band_cell(s: &Option<stats::Stats>) -> String {
    match s {
        Some(s) => format!("{:.4} [{:.4}, {:.4}]", s.mean, s.ci_lo, s.ci_hi),
        None => "-".into(),
    }
}

/// The Markdown tables: one per section.
pub fn table(res: &RobustnessResults) -> String {
    let mut t = String::new();
    let sections = ["baseline", "v_max", "tau", "actuation_noise"];
    for section in sections {
        let key = KEYS.iter().find(|k| k.section == section);
        t.push_str(&format!(
            "\n### robustness: {} ({} scale, {} seeds per point, random-uniform start)\n\n",
            key.map_or("every plant key off", |k| k.key),
            res.scale,
            res.seeds
        ));
        let (kcol, kp_tau) = match section {
            "baseline" => ("", false),
            "tau" => (" τ | K_p·τ |", true),
            "v_max" => (" v_max |", false),
            _ => (" σ_a |", false),
        };
        let sat = section == "v_max";
        t.push_str(&format!(
            "| K_p | Δ |{kcol} final KL [95 % CI] | final W₁ [95 % CI] | max abs(u){} |\n",
            if sat { " | saturated" } else { "" }
        ));
        let cols = 5 + usize::from(section != "baseline") + usize::from(kp_tau) + usize::from(sat);
        t.push_str(&format!("|{}\n", "---:|".repeat(cols)));
        for c in res.cases.iter().filter(|c| c.section == section) {
            let mut row = format!("| {} | {} |", c.params.kp, super::pi_label(c.params.delta));
            if let Some(v) = c.value {
                row.push_str(&format!(" {v} |"));
            }
            if let Some(x) = c.kp_tau {
                row.push_str(&format!(" {x:.3} |"));
            }
            row.push_str(&format!(
                " {} | {} | {:.2} |",
                band_cell(&c.final_kl_band),
                band_cell(&c.final_w1_band),
                c.max_command
            ));
            if sat {
                row.push_str(&format!(" {:.3} |", c.saturated_fraction));
            }
            t.push_str(&row);
            t.push('\n');
        }
    }
    t.push_str(&saturation_table(res));
    t
}

/// The tables of `disturbance-v_max`: every run, then the thresholds.
pub fn saturation_table(res: &RobustnessResults) -> String {
    let mut t = format!(
        "\n### robustness: disturbance under saturation ({} scale, Δ = π, even start)\n\n\
         | K_p | d̂ | v_max/u* | v_max | final KL | peak KL after on | max abs(u) after on | saturated after on | rejected |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|:---:|\n",
        res.scale
    );
    for c in &res.saturation {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {:.4} | {} | {:.3} | {:.3} | {} |\n",
            c.params.kp,
            super::pi_label(c.params.d_hat),
            c.ratio.map_or("off".into(), |r| format!("{r}")),
            c.plant.v_max.map_or("off".into(), |v| format!("{v:.3}")),
            c.final_kl,
            c.peak_kl_after_disturbance
                .map_or("-".into(), |p| format!("{p:.4}")),
            c.max_command_after_on,
            c.saturated_fraction_after_on,
            if c.ratio.is_none() {
                "(reference)"
            } else if c.rejected {
                "yes"
            } else {
                "no"
            }
        ));
    }
    t.push_str(
        "\n| K_p | d̂ | d̂ (rad/time) | u*: max abs(u) after on, unsaturated | over the run | largest v_max failing | smallest v_max rejecting |\n\
         |---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for h in &res.thresholds {
        let u = h.demanded_after_on;
        let v = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.3} ({:.2} u*)", x / u));
        t.push_str(&format!(
            "| {} | {} | {:.3} | {:.3} | {:.3} | {} | {} |\n",
            h.kp,
            super::pi_label(h.d_hat),
            h.d_hat,
            h.demanded_after_on,
            h.demanded_max,
            v(h.v_max_failing),
            v(h.v_max_rejecting)
        ));
    }
    t
}
