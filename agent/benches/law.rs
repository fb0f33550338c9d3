//! Criterion benches of the per-agent law's hot path (ARCHITECTURE.md, "The per-agent law"): what one agent computes per
//! tick, per sensed neighbour.
//!
//! Every case is one agent in a realistic neighbourhood: N agents either evenly spaced (the
//! paper's start) or at the quantiles of the default target vonMises(0, 4) (a converged swarm,
//! the dense case), sensing half-width Δ = π (every agent sensed) or Δ = 0.1π, the agent the one
//! nearest x = 0 (the target's peak: the most neighbours). The benchmark id carries k, the
//! number of sensed neighbours, and the throughput is `Elements(k)` (or the entries read), so
//! criterion's `thrpt` reads directly as neighbour terms per second: ns per term = 1e3 / Melem/s.
//!
//! - `law/compute`: [`LocalLaw::compute`], u_i from a sensed neighbourhood (a view: the sensed
//!   sums of K, F, H and the cut spill re-run the filtering pass with the law's term, plus four
//!   field interpolations);
//! - `law/tables_at`: the table lookups alone ([`KernelTables::at`] at every d_ij, summed);
//! - `law/sense`: [`Sensor::neighbours`], filtering the touched sectors' entries by r_s;
//! - `law/fused`: [`LocalLaw::sense`] then [`LocalLaw::compute_with`], the law's sums taken in
//!   the sensing pass (what a step runs), per entry read;
//! - `law/relay`: the mass-coordinate relay over the neighbourhood;
//! - `agent/step`: the whole [`Agent::step`] (sense, relay, law, integrate) from the entries of
//!   the sectors the agent reads, i.e. the per-agent work of one in-process engine tick.
//!
//! Times are the bench thread's CPU time, not wall time (`model/benches/common/cpu_time.rs`:
//! the two cores are shared with other work).
#[path = "../../model/benches/common/cpu_time.rs"]
mod cpu_time;

use cpu_time::ThreadCpuTime;
use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion, Throughput};
use ringswarm_agent::control::LocalLaw;
use ringswarm_agent::mass;
use ringswarm_agent::sensing::{Neighbourhood, Sensor};
use ringswarm_agent::tables::KernelTables;
use ringswarm_agent::Agent;
use ringswarm_coordinator::mission::Mission;
use ringswarm_coordinator::monitor::exact_counts;
use ringswarm_model::kde::VonMises;
use ringswarm_model::kernel::Morse;
use ringswarm_model::ring::{evenly_spaced, TAU};
use ringswarm_proto::msg::{MissionFields, SectorEntry, Tick};
use ringswarm_proto::scenario::Scenario;
use std::f64::consts::PI;
use std::hint::black_box;
use std::sync::Arc;

/// Positions at the quantiles (i + ½)/N of vonMises(μ = 0, k): the target's shape sampled by N
/// agents, deterministic (no RNG), by inverting a fine cumulative table.
fn von_mises_quantiles(n: usize, k: f64) -> Vec<f64> {
    const CELLS: usize = 1 << 16;
    let h = TAU / CELLS as f64;
    let mut cdf = Vec::with_capacity(CELLS + 1);
    let mut acc = 0.0;
    cdf.push(0.0);
    for c in 0..CELLS {
        let a = -PI + c as f64 * h;
        acc += 0.5 * h * (VonMises::density(a, 0.0, k) + VonMises::density(a + h, 0.0, k));
        cdf.push(acc);
    }
    (0..n)
        .map(|i| {
            let q = (i as f64 + 0.5) / n as f64 * acc;
            let c = cdf.partition_point(|&v| v < q).clamp(1, CELLS);
            let (lo, hi) = (cdf[c - 1], cdf[c]);
            let fr = if hi > lo { (q - lo) / (hi - lo) } else { 0.5 };
            -PI + (c as f64 - 1.0 + fr) * h
        })
        .collect()
}

/// One bench case: the scenario, the swarm, the mission fields and agent i's inputs.
struct Case {
    label: String,
    scenario: Scenario,
    xs: Vec<f64>,
    ranks: Vec<i64>,
    fields: Arc<MissionFields>,
    /// The entries of the sectors agent `me` reads (what the bus hands it).
    entries: Vec<SectorEntry>,
    me: usize,
}

impl Case {
    fn new(layout: &str, n: usize, delta_pi: f64) -> Self {
        let sets = vec![
            format!("swarm.agents={n}"),
            format!("control.delta={}", delta_pi * PI),
            "control.kp=100".to_string(),
        ];
        let scenario = match Scenario::from_sources(None, &sets) {
            Ok(s) => s,
            Err(e) => panic!("bench scenario {sets:?}: {e}"),
        };
        let xs = match layout {
            "even" => evenly_spaced(n),
            _ => von_mises_quantiles(n, 4.0),
        };
        let mut mission = Mission::new(&scenario);
        let state = mission.compute(0.0, 0, n as u32);
        let ranks = exact_counts(&xs, state.fields.x_c);
        // the agent nearest the target's peak at 0: the densest neighbourhood
        let me = (0..n)
            .min_by(|&a, &b| xs[a].abs().total_cmp(&xs[b].abs()))
            .unwrap_or(0);
        let r_s = scenario.sensing_radius();
        let sectors = scenario.sectors();
        let mut snapshots = vec![Vec::new(); sectors.count()];
        for (i, &x) in xs.iter().enumerate() {
            snapshots[sectors.of(x)].push(SectorEntry {
                id: i as u32,
                flags: 0,
                x,
                mass: ranks[i],
                v_world: 0.0,
            });
        }
        let mut wanted = Vec::new();
        sectors.touched(xs[me], r_s, &mut wanted);
        let entries = wanted
            .iter()
            .flat_map(|&s| snapshots[s].iter().copied())
            .collect();
        Self {
            label: format!("{layout}/N={n}/delta={delta_pi}pi"),
            scenario,
            xs,
            ranks,
            fields: Arc::new(state.fields),
            entries,
            me,
        }
    }

    fn sensor(&self) -> Sensor {
        Sensor::new(
            self.me as u32,
            self.scenario.sensing_radius(),
            self.scenario.swarm.agents,
        )
    }

    fn nbhd(&self) -> Neighbourhood<'_> {
        self.sensor().neighbours(self.xs[self.me], &self.entries)
    }

    fn tables(&self) -> Arc<KernelTables> {
        let (c, mk) = (&self.scenario.control, self.scenario.model_kernel());
        KernelTables::shared(Morse::new(mk.g, mk.l), c.delta, self.scenario.kappa())
    }
}

fn cases() -> Vec<Case> {
    let mut v = Vec::new();
    for layout in ["even", "vm4"] {
        for n in [100, 1000] {
            for delta_pi in [1.0, 0.1] {
                v.push(Case::new(layout, n, delta_pi));
            }
        }
    }
    v
}

fn bench_law(c: &mut Criterion<ThreadCpuTime>) {
    let cases = cases();

    let mut g = c.benchmark_group("law/compute");
    for case in &cases {
        let law = LocalLaw::new(&case.scenario.agent_config());
        let nbhd = case.nbhd();
        let k = nbhd.len();
        let x = case.xs[case.me];
        let n_i = case.ranks[case.me];
        g.throughput(Throughput::Elements(k as u64));
        g.bench_function(BenchmarkId::new(&case.label, format!("k={k}")), |b| {
            b.iter(|| law.compute(black_box(x), black_box(&nbhd), &case.fields, n_i, 0.0))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("law/tables_at");
    for case in &cases {
        let tables = case.tables();
        let ds: Vec<f64> = case.nbhd().iter().map(|n| n.d).collect();
        g.throughput(Throughput::Elements(ds.len() as u64));
        g.bench_function(
            BenchmarkId::new(&case.label, format!("k={}", ds.len())),
            |b| {
                b.iter(|| {
                    let mut acc = [0.0; 3];
                    for &d in black_box(&ds) {
                        let l = tables.at(d);
                        acc[0] += l.k;
                        acc[1] += l.f;
                        acc[2] += l.h;
                    }
                    acc
                })
            },
        );
    }
    g.finish();

    let mut g = c.benchmark_group("law/sense");
    for case in &cases {
        let e = case.entries.len();
        let x = case.xs[case.me];
        let mut sensor = case.sensor();
        g.throughput(Throughput::Elements(e as u64));
        g.bench_function(BenchmarkId::new(&case.label, format!("entries={e}")), |b| {
            b.iter(|| sensor.neighbours(black_box(x), &case.entries).len())
        });
    }
    g.finish();

    let mut g = c.benchmark_group("law/fused");
    for case in &cases {
        let law = LocalLaw::new(&case.scenario.agent_config());
        let e = case.entries.len();
        let x = case.xs[case.me];
        let n_i = case.ranks[case.me];
        let mut sensor = case.sensor();
        g.throughput(Throughput::Elements(e as u64));
        g.bench_function(BenchmarkId::new(&case.label, format!("entries={e}")), |b| {
            b.iter(|| {
                let x_c = case.fields.x_c;
                let (nbhd, sums) = law.sense(sensor.pass(black_box(x), &case.entries), x_c);
                (
                    nbhd.len(),
                    law.compute_with(x, sums, &case.fields, n_i, 0.0),
                )
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("law/relay");
    for case in &cases {
        let nbhd = case.nbhd();
        let k = nbhd.len();
        let x = case.xs[case.me];
        let n = case.xs.len() as u32;
        g.throughput(Throughput::Elements(k as u64));
        g.bench_function(BenchmarkId::new(&case.label, format!("k={k}")), |b| {
            b.iter(|| mass::relay(case.ranks[case.me], black_box(x), case.fields.x_c, n, &nbhd))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("agent/step");
    for case in &cases {
        let e = case.entries.len();
        let mut agent = Agent::new(
            &case.scenario.agent_config(),
            case.me as u32,
            case.xs[case.me],
            case.ranks[case.me],
        );
        if let Err(err) = agent.apply_fields(case.fields.clone()) {
            panic!("{}: fields rejected: {err}", case.label);
        }
        let tick = Tick {
            tick: 0,
            t: 0.0,
            n_live: case.xs.len() as u32,
            stop: 0,
            fields_version: case.fields.version,
            sent_ns: 0,
        };
        // one step first so the neighbourhood buffer exists (the steady state of a run)
        if let Err(err) = agent.step(&tick, &case.entries) {
            panic!("{}: {err}", case.label);
        }
        let warm = agent.clone();
        g.throughput(Throughput::Elements(e as u64));
        g.bench_function(BenchmarkId::new(&case.label, format!("entries={e}")), |b| {
            b.iter_batched(
                || warm.clone(),
                // the agent is returned so its drop falls outside the timed routine
                |mut a| {
                    let r = a.step(&tick, black_box(&case.entries)).map(|s| s.x);
                    (a, r)
                },
                BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

/// Criterion on the thread's CPU clock (see `cpu_time`: the cores are shared).
fn config() -> Criterion<ThreadCpuTime> {
    Criterion::default().with_measurement(ThreadCpuTime)
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_law
}
criterion_main!(benches);
