//! Criterion benches of the coordinator's per-tick work: the mission fields (ARCHITECTURE.md, "The per-agent law"), the
//! world's pairwise interaction sum (ARCHITECTURE.md, "The model"), the KL metric and a whole `prepare_tick`.
//!
//! - `mission/compute`: [`Mission::compute`], every field at once (ρ^d, V^d, f̂∗ρ^d, P^d, J^d),
//!   for the static default target and a rotating one (recomputed every tick), M = 512, 2048;
//! - `field/vd`, `field/fhat_rhod`: the two FFT convolutions alone (f̃ ∗ ρ^d, f̂ ∗ ρ^d);
//! - `field/pd`: the cumulative integral from the cut; `field/jd`: sampling the target's flux;
//! - `monitor/kl`: D_KL(ρ̂ ‖ ρ̂^d) on the grid;
//! - `world/velocities`: w Σ_{j≠i} f(d_ij) for every agent, N = 100, 1000 and 10⁴ (the exact
//!   O(N log N) sum: sort, then one-sided recurrences), throughput in agents, with ids in ring
//!   order (`sorted`, the paper's start) and in an order unrelated to it (`shuffled`: as after
//!   agents overtook, the sort then has real work to do);
//! - `coordinator/prepare_tick`: a whole tick of the coordinator (velocities, exact mass
//!   counts, sector snapshots), N = 1000 and 10⁴.
//!
//! Times are the bench thread's CPU time, not wall time (`model/benches/common/cpu_time.rs`:
//! the two cores are shared with other work).
#[path = "../../model/benches/common/cpu_time.rs"]
mod cpu_time;

use cpu_time::ThreadCpuTime;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use ringswarm_coordinator::mission::Mission;
use ringswarm_coordinator::monitor;
use ringswarm_coordinator::target::Target;
use ringswarm_coordinator::world::World;
use ringswarm_coordinator::Coordinator;
use ringswarm_model::grid::{Convolver, Grid};
use ringswarm_model::kde::VonMises;
use ringswarm_model::kernel::Morse;
use ringswarm_model::ring::evenly_spaced;
use ringswarm_proto::msg::AgentState;
use ringswarm_proto::scenario::Scenario;
use std::hint::black_box;

fn scenario(sets: &[String]) -> Scenario {
    match Scenario::from_sources(None, sets) {
        Ok(s) => s,
        Err(e) => panic!("bench scenario {sets:?}: {e}"),
    }
}

/// A Fisher–Yates shuffle driven by xorshift64 from a fixed seed: deterministic, no RNG crate.
fn shuffle(xs: &[f64]) -> Vec<f64> {
    let mut v = xs.to_vec();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for i in (1..v.len()).rev() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        v.swap(i, (state % (i as u64 + 1)) as usize);
    }
    v
}

fn bench_fields(c: &mut Criterion<ThreadCpuTime>) {
    let n = 100u32;
    let grids = [512usize, 2048];

    let mut g = c.benchmark_group("mission/compute");
    for m in grids {
        for (name, extra) in [
            ("static", vec![]),
            (
                "moving",
                vec!["target.kind=moving".to_string(), "target.omega=0.5".into()],
            ),
        ] {
            let mut sets = vec![
                format!("runtime.grid={m}"),
                "control.delta=0.1pi".to_string(),
            ];
            sets.extend(extra);
            let mut mission = Mission::new(&scenario(&sets));
            g.throughput(Throughput::Elements(m as u64));
            g.bench_function(BenchmarkId::new(name, format!("M={m}")), |b| {
                let mut tick = 0u64;
                b.iter(|| {
                    tick += 1;
                    mission.compute(black_box(tick as f64 * 1e-3), tick, n)
                })
            });
        }
    }
    g.finish();

    // the individual fields, built the way `Mission` builds them
    let f = Morse::new(0.5, 0.5);
    let delta = 0.1 * std::f64::consts::PI;
    let moving = Target::Moving {
        mu0: 0.0,
        k: 4.0,
        omega: 0.5,
    };
    struct PerGrid {
        m: usize,
        grid: Grid,
        rho_d: Vec<f64>,
        rho: Vec<f64>,
        model: Convolver,
        window: Convolver,
    }
    let per: Vec<PerGrid> = grids
        .iter()
        .map(|&m| {
            let s = scenario(&[format!("runtime.grid={m}")]);
            let grid = Grid::new(m);
            let kernel = VonMises::new(s.kappa());
            PerGrid {
                m,
                grid,
                rho_d: Mission::new(&s).compute(0.0, 0, n).rho_d,
                rho: monitor::kde_on_grid(&kernel, grid, 1.0, &evenly_spaced(n as usize)),
                model: Convolver::new(grid, |z| f.f(z)),
                window: Convolver::new(grid, |z| f.windowed_cell(z, delta, grid.h())),
            }
        })
        .collect();
    type Op = fn(&PerGrid, &Target) -> f64;
    let ops: [(&str, Op); 5] = [
        ("field/vd", |p, _| p.model.apply(black_box(&p.rho_d))[0]),
        ("field/fhat_rhod", |p, _| {
            p.window.apply(black_box(&p.rho_d))[0]
        }),
        ("field/pd", |p, _| {
            p.grid
                .cumulative_from_cut(black_box(&p.rho_d), -std::f64::consts::PI)[0]
        }),
        ("field/jd", |p, t| {
            p.grid.sample(|x| t.shape_flux(x, black_box(0.25)) * 100.0)[0]
        }),
        ("monitor/kl", |p, _| {
            monitor::kl(black_box(&p.rho), black_box(&p.rho_d))
        }),
    ];
    for (name, op) in ops {
        let mut g = c.benchmark_group(name);
        for p in &per {
            g.throughput(Throughput::Elements(p.m as u64));
            g.bench_function(BenchmarkId::from_parameter(format!("M={}", p.m)), |b| {
                b.iter(|| op(p, &moving))
            });
        }
        g.finish();
    }

    let mut g = c.benchmark_group("world/velocities");
    for n in [100usize, 1000, 10_000] {
        if n >= 10_000 {
            g.sample_size(10);
        }
        let world = World::new(&scenario(&[format!("swarm.agents={n}")]));
        let sorted = evenly_spaced(n);
        // the same positions with ids in no relation to the order on the ring (a fixed
        // pseudo-random permutation), as in an engine run once agents overtook each other
        let shuffled = shuffle(&sorted);
        let mut v = Vec::new();
        g.throughput(Throughput::Elements(n as u64));
        for (order, xs) in [("sorted", &sorted), ("shuffled", &shuffled)] {
            g.bench_function(BenchmarkId::new(order, format!("N={n}")), |b| {
                b.iter(|| world.velocities(black_box(xs), 0.0, &mut v))
            });
        }
    }
    g.finish();

    let mut g = c.benchmark_group("coordinator/prepare_tick");
    g.sample_size(10);
    for n in [1000usize, 10_000] {
        let s = scenario(&[format!("swarm.agents={n}"), "control.delta=0.1pi".into()]);
        let mut coord = Coordinator::new(&s);
        for (i, &x) in evenly_spaced(n).iter().enumerate() {
            if let Err(e) = coord.ingest(AgentState {
                id: i as u32,
                flags: 0,
                tick: 0,
                x,
                mass: i as i64,
            }) {
                panic!("ingest: {e}");
            }
        }
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::from_parameter(format!("N={n}")), |b| {
            b.iter(|| coord.prepare_tick(black_box(1)).tick.n_live)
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
    targets = bench_fields
}
criterion_main!(benches);
