//! Criterion benches of the density estimate on the M-point grid (ARCHITECTURE.md, "The model") and of the FFT
//! convolution every mission field is built on.
//!
//! - `kde/exact`: [`VonMises::kde_grid`], the monitor's KDE (one exp per grid point within the
//!   kernel's support of each agent), M = 512, N = 100 and 1000;
//! - `kde/table`: [`KdeTable::kde_grid`], the tabulated kernel the paper-grid law uses each tick;
//! - `grid/convolve`: [`Convolver::apply`] (rustfft forward, product, inverse), M = 512, 2048.
//!
//! Throughput is per agent for the KDE (`Elements(N)`) and per grid point for the convolution.
//! The KL metric lives in the coordinator's monitor; its bench is in `coordinator/benches`.
//!
//! Times are the bench thread's CPU time, not wall time (`model/benches/common/cpu_time.rs`:
//! the two cores are shared with other work).
#[path = "common/cpu_time.rs"]
mod cpu_time;

use cpu_time::ThreadCpuTime;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use ringswarm_model::grid::{Convolver, Grid};
use ringswarm_model::kde::{KdeTable, VonMises};
use ringswarm_model::kernel::Morse;
use ringswarm_model::ring::evenly_spaced;
use std::f64::consts::PI;
use std::hint::black_box;

/// σ = 0.1 (the default bandwidth): κ = 100.
const KAPPA: f64 = 100.0;

fn bench_kde(c: &mut Criterion<ThreadCpuTime>) {
    let kernel = VonMises::new(KAPPA);
    let table = KdeTable::new(kernel.clone());
    let m = 512;

    let mut g = c.benchmark_group("kde/exact");
    for n in [100, 1000] {
        let xs = evenly_spaced(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::new(format!("M={m}"), format!("N={n}")), |b| {
            b.iter(|| kernel.kde_grid(1.0, black_box(&xs), m))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("kde/table");
    for n in [100, 1000] {
        let xs = evenly_spaced(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::new(format!("M={m}"), format!("N={n}")), |b| {
            b.iter(|| table.kde_grid(1.0, black_box(&xs), m))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("grid/convolve");
    for m in [512, 2048] {
        let grid = Grid::new(m);
        let f = Morse::new(0.5, 0.5);
        let conv = Convolver::new(grid, |z| f.windowed_cell(z, 0.1 * PI, grid.h()));
        let rho = grid.sample(|x| 100.0 * VonMises::density(x, 0.0, 4.0));
        g.throughput(Throughput::Elements(m as u64));
        g.bench_function(BenchmarkId::from_parameter(format!("M={m}")), |b| {
            b.iter(|| conv.apply(black_box(&rho)))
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
    targets = bench_kde
}
criterion_main!(benches);
