//! Precomputed kernel tables the per-agent law reads per neighbour (ARCHITECTURE.md, "The per-agent law"):
//!
//! - K(z), the von Mises smoothing kernel (for ρ(x_i) = w Σ K(d_ij));
//! - F(z) = (f̂ ∗ K)(z), f̂ = f̃·1{|z| ≤ Δ}: the sensing window seen through the KDE, so that
//!   w Σ_j F(d_ij) = (f̂ ∗ ρ)(x_i) with ρ the KDE;
//! - C(z) = ∫_{−π}^{z} K, for the kernel correction of the mass coordinate.
//!
//! All three live on one fine periodic grid, fused: cell m holds the values of K, F and C at
//! z_m and their slopes to z_{m+1} as two four-lane rows ([`Cell`], 64 bytes, one cache line),
//! so a neighbour term is one index computation, two row loads and lane-wise
//! v(z) = v_m + (v_{m+1} − v_m)·(s − m), s = (z + π)/h, then H(z) = C(z) − 1{z > 0}.
//! Outside the kernel's support K = 0 and H = 0 exactly, stored as such (no branch).
use crate::sensing::Lanes;
use ringswarm_model::grid::{Convolver, Grid};
use ringswarm_model::kde::VonMises;
use ringswarm_model::kernel::Morse;
use ringswarm_model::ring::{ccw, TAU};
use std::collections::HashMap;
use std::f64::consts::PI;
use std::sync::{Arc, Mutex, OnceLock};

/// Table resolution: h = 2π/2¹² ≈ 1.5e-3 rad; the linear-interpolation error of K is
/// h²|K''|/8 ≤ 3e-5·K(0) at σ = 0.1, and the 98 KB table stays in L1/L2 (a 2¹⁴ table made the
/// law latency-bound on table loads: measured 2× slower).
pub(crate) const TABLE_CELLS: usize = 1 << 12;

/// One table cell: the lanes [K, F, C, 0] at z_m = −π + m h, and their slopes to z_{m+1} (per
/// cell). H = C − 1{z > 0} is applied at the lookup, so a cell straddling nothing needs no branch.
/// Aligned to a cache line: one neighbour term touches one line.
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C, align(64))]
pub struct Cell {
    v: Lanes,
    dv: Lanes,
}

#[derive(Debug)]
pub struct KernelTables {
    /// Cells m = 0..M, 64 B each (256 KB); neighbours come in ring order, so the reads of one
    /// agent walk the table forwards.
    cells: Cells,
    kernel: VonMises,
    support: f64,
    inv_h: f64,
    /// What the tables were built for: (g, l, Δ, κ) as bits ([`KernelTables::shared`]'s key).
    key: Key,
}

/// (g, l, Δ, κ) as bits: which tables these are.
pub(crate) type Key = [u64; 4];

fn key(model: Morse, delta: f64, kappa: f64) -> Key {
    [
        model.g.to_bits(),
        model.l.to_bits(),
        delta.to_bits(),
        kappa.to_bits(),
    ]
}

/// Where the cells live: built by this process, or the run's one copy, built by the launcher
/// and mapped read-only ([`sealed`]): one physical copy for every agent process of a run, so
/// that a tick's table reads hit the caches that the previous agent warmed (100 private
/// copies were 25 MB of tables competing for 2 cores' caches).
#[derive(Debug)]
enum Cells {
    Built(Box<[Cell; TABLE_CELLS]>),
    Mapped(sealed::Mapped),
}

impl Cells {
    #[inline(always)]
    fn get(&self) -> &[Cell; TABLE_CELLS] {
        match self {
            Cells::Built(b) => b,
            Cells::Mapped(m) => m.cells(),
        }
    }
}

/// The cut as one agent sees it, for the spill lane: a = wrap(x_i − x_c), and x_c.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cut {
    pub a: f64,
    pub x_c: f64,
}

impl Cut {
    /// Unused by the spill-free term.
    const NONE: Cut = Cut { a: 0.0, x_c: 0.0 };
}

/// The table values at one offset d = d_ij.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lookup {
    /// K(d).
    pub k: f64,
    /// F(d) = (f̂ ∗ K)(d).
    pub f: f64,
    /// H(d) = C(d) − 1{d > 0}: the part of j's kernel mass on i's far side of x_i, minus
    /// whether j is counted behind i.
    pub h: f64,
}

impl KernelTables {
    /// Tables for the model kernel f̃, window half-width Δ and KDE concentration κ.
    pub fn new(model: Morse, delta: f64, kappa: f64) -> Self {
        let grid = Grid::new(TABLE_CELLS);
        let kernel = VonMises::new(kappa);
        let kv = grid.sample(|x| kernel.k(x));
        // F = f̂ ∗ K on the grid; the table is indexed by offset z = −π + m h
        let conv = Convolver::new(grid, |z| model.windowed_cell(z, delta, grid.h()));
        let f = conv.apply(&kv);
        let support = kernel.support();
        // K and C are tabulated within the kernel's support of 0 (cells near_lo..near_hi and
        // the end of the last); beyond, K = 0 and C is 0 or 1 to f64 precision.
        let reach = ((support * TABLE_CELLS as f64 / TAU).ceil() as usize + 1).min(TABLE_CELLS / 2);
        let near_lo = TABLE_CELLS / 2 - reach;
        let near_hi = (TABLE_CELLS / 2 + reach).min(TABLE_CELLS);
        // (K, C) at the grid node m, m = near_lo..=near_hi (periodic K, C(π) = 1)
        let kc = |m: usize| {
            let c = if m == TABLE_CELLS {
                1.0
            } else {
                kernel.cdf(grid.x(m))
            };
            (kv[m % TABLE_CELLS], c)
        };
        let cells: Vec<Cell> = (0..TABLE_CELLS)
            .map(|m| {
                let f1 = f[(m + 1) % TABLE_CELLS];
                let (f0, df) = (f[m], f1 - f[m]);
                if (near_lo..near_hi).contains(&m) {
                    let ((k0, c0), (k1, c1)) = (kc(m), kc(m + 1));
                    Cell {
                        v: [k0, f0, c0, 0.0],
                        dv: [k1 - k0, df, c1 - c0, 0.0],
                    }
                } else {
                    // beyond the support on the far side, C = 1 and z > 0: H = 1 − 1 = 0
                    let c = if m >= TABLE_CELLS / 2 { 1.0 } else { 0.0 };
                    Cell {
                        v: [0.0, f0, c, 0.0],
                        dv: [0.0, df, 0.0, 0.0],
                    }
                }
            })
            .collect();
        let Ok(cells) = cells.into_boxed_slice().try_into() else {
            unreachable!("one cell per grid node")
        };
        Self::assemble(Cells::Built(cells), kernel, key(model, delta, kappa))
    }

    /// Tables from their cells (built or mapped) and kernel: the rest follows from those.
    fn assemble(cells: Cells, kernel: VonMises, key: Key) -> Self {
        Self {
            cells,
            support: kernel.support(),
            kernel,
            inv_h: TABLE_CELLS as f64 / TAU,
            key,
        }
    }

    /// The cells, wherever they live.
    #[inline(always)]
    pub(crate) fn cells(&self) -> &[Cell; TABLE_CELLS] {
        self.cells.get()
    }

    /// Whether these cells are a run's shared copy (mapped), not built by this process.
    pub fn is_mapped(&self) -> bool {
        matches!(self.cells, Cells::Mapped(_))
    }

    /// [`KernelTables::shared`] for a law's model kernel f̃, Δ and κ: the law's tables.
    pub fn of_law(c: &ringswarm_proto::config::LawConfig) -> Arc<Self> {
        Self::shared(
            Morse::new(c.model_kernel.g, c.model_kernel.l),
            c.delta,
            c.kappa(),
        )
    }

    /// The tables for these parameters, built once per process and shared (the in-process
    /// engine runs N agents with identical tables; an agent process holds one entry). An agent
    /// process adopts its run's shared copy first ([`KernelTables::adopt`]), and then finds it
    /// here under the parameters it was built for.
    pub fn shared(model: Morse, delta: f64, kappa: f64) -> Arc<Self> {
        cache()
            .entry(key(model, delta, kappa))
            .or_insert_with(|| Arc::new(Self::new(model, delta, kappa)))
            .clone()
    }

    /// K(z), F(z) and H(z) for z ∈ [−π, π): one cell read ([`KernelTables::lanes`]).
    #[inline]
    pub fn at(&self, z: f64) -> Lookup {
        let [k, f, h, _] = self.lanes(z);
        Lookup { k, f, h }
    }

    /// The lanes [K(z), F(z), H(z), 0], z ∈ [−π, π): s = (z + π)/h, m = ⌊s⌋ (clamped into the
    /// table, so any z, even NaN, reads a cell), v = v_m + dv_m·(s − m) lane-wise, then
    /// H = C − 1{z > 0}. Subtracting 0 leaves the other lanes' bits as they are.
    #[inline(always)]
    pub fn lanes(&self, z: f64) -> Lanes {
        let s = (z + PI) * self.inv_h;
        // s ∈ [0, M]: the signed cast is one instruction (the unsigned one two), same index
        let i = (s as i64).clamp(0, TABLE_CELLS as i64 - 1) as usize;
        let fr = s - i as f64;
        let c = &self.cells()[i];
        let step = if z > 0.0 { 1.0 } else { 0.0 };
        let sub = [0.0, 0.0, step, 0.0];
        std::array::from_fn(|l| (c.v[l] + c.dv[l] * fr) - sub[l])
    }

    /// The law's term with the cut spill ([`Cut`]): the lanes of [`KernelTables::lanes`], and
    /// G(s_j) in the fourth if j is within the kernel's support of the cut. x_j − x_c ≡
    /// (x_i − x_c) − d_ij (mod 2π) with |a − d| ≤ 2π, so j's distance from the cut along the
    /// ring is min(t, 2π − t), t = |a − d|; the exact CDF is read only for those.
    #[inline(always)]
    pub fn lanes_cut(&self, cut: Cut, d: f64, x_j: f64) -> Lanes {
        let reach = self.support;
        let mut l = self.lanes(d);
        let t = (cut.a - d).abs();
        if t < reach || TAU - t < reach {
            l[3] = self.cut_spill(ccw(cut.x_c, x_j));
        }
        l
    }

    /// `sum` += Σ_k lanes(d_k), k in order, lane by lane: one block of the fused pass. On AVX2
    /// the index of four neighbours is computed at once and each cell's four lanes are one
    /// vector, with the same IEEE operations per lane as [`KernelTables::lanes`] (no FMA): the
    /// same bits.
    #[inline]
    pub fn add_block(&self, d: &[f64], sum: &mut Lanes) {
        #[cfg(target_arch = "x86_64")]
        if simd::available() {
            return simd::add::<false>(self, d, d, Cut::NONE, sum);
        }
        for &d in d {
            for (s, t) in sum.iter_mut().zip(self.lanes(d)) {
                *s += t;
            }
        }
    }

    /// [`KernelTables::add_block`] with the cut spill: `sum` += Σ_k lanes_cut(cut, d_k, x_k).
    #[inline]
    pub(crate) fn add_block_cut(&self, cut: Cut, d: &[f64], x: &[f64], sum: &mut Lanes) {
        debug_assert_eq!(d.len(), x.len());
        #[cfg(target_arch = "x86_64")]
        if simd::available() {
            return simd::add::<true>(self, d, x, cut, sum);
        }
        for (&d, &x) in d.iter().zip(x) {
            for (s, t) in sum.iter_mut().zip(self.lanes_cut(cut, d, x)) {
                *s += t;
            }
        }
    }

    /// The lanes [K(0), 0, 0, 0]: where the law's sums start (the agent's own kernel counts in
    /// ρ(x_i)).
    pub fn start(&self) -> Lanes {
        [self.k0(), 0.0, 0.0, 0.0]
    }

    /// K(0).
    pub fn k0(&self) -> f64 {
        self.kernel.peak()
    }

    /// C(z) = ∫_{−π}^{z} K, z ∈ [−π, π].
    #[inline]
    pub fn cdf(&self, z: f64) -> f64 {
        self.kernel.cdf(z)
    }

    /// The nodes [`KernelTables::cdf`] interpolates.
    fn cdf_nodes(&self) -> &[f64] {
        self.kernel.cdf_nodes()
    }

    /// Half-width beyond which K is below 1e-16·K(0).
    pub fn support(&self) -> f64 {
        self.support
    }

    /// G(s) = C̄(−s) for an agent at s = ccw(x_c, x_j) ∈ [0, 2π) from the cut: the mass of its
    /// kernel lying before the cut (s small, > 0) or, negated, the mass past it that belongs to
    /// the far end (s near 2π, < 0). Zero unless j is within the kernel's support of the cut.
    /// Not inlined: an exact CDF, called for the few neighbours near the cut, kept out of the
    /// fused pass's loop body so the law's term inlines into it.
    #[inline(never)]
    pub fn cut_spill(&self, s: f64) -> f64 {
        if s <= PI {
            self.cdf(-s)
        } else {
            self.cdf(TAU - s) - 1.0
        }
    }
}

/// The process's tables by parameters ([`KernelTables::shared`]).
fn cache() -> std::sync::MutexGuard<'static, HashMap<Key, Arc<KernelTables>>> {
    static CACHE: OnceLock<Mutex<HashMap<Key, Arc<KernelTables>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    match cache.lock() {
        Ok(m) => m,
        Err(poisoned) => poisoned.into_inner(),
    }
}

pub mod sealed;
#[cfg(target_arch = "x86_64")]
mod simd;

#[cfg(test)]
mod tests {
    use super::*;

    /// The block sums (AVX2 where this CPU has it) have the bits of the one-by-one sums of
    /// [`KernelTables::lanes`] and [`KernelTables::lanes_cut`], for every block length around
    /// the quad boundaries, offsets on and next to ±π, 0 and the cells' edges, and the cut on
    /// either side.
    #[test]
    fn block_sums_are_the_sequential_sums() {
        use ringswarm_model::ring::wrap;
        let t = KernelTables::new(Morse::new(0.5, 0.5), 0.4 * PI, 100.0);
        let h = TAU / TABLE_CELLS as f64;
        let mut d: Vec<f64> = [PI, -PI, 0.0, -0.0, 1e-300, -1e-300, 4.0, -4.0, 7.0, -7.0]
            .into_iter()
            .flat_map(|c| [c, c.next_up(), c.next_down()])
            .collect();
        d.extend((0..300).map(|i| wrap(-3.1 + 0.0213 * i as f64 + 0.3 * (1.7 * i as f64).sin())));
        d.extend((0..40).map(|i| -PI + (2000 + i) as f64 * h));
        let x: Vec<f64> = d.iter().map(|&d| wrap(0.9 - 1.3 * d)).collect();
        let seq = |len: usize, term: &dyn Fn(f64, f64) -> Lanes| {
            let mut sum = [1.25, -0.5, 0.0, 0.0];
            for (&d, &x) in d[..len].iter().zip(&x[..len]) {
                for (s, t) in sum.iter_mut().zip(term(d, x)) {
                    *s += t;
                }
            }
            sum
        };
        let cuts = [
            Cut { a: 0.3, x_c: -1.0 },
            Cut { a: -2.9, x_c: 2.5 },
            Cut {
                a: PI - 0.01,
                x_c: 0.0,
            },
        ];
        let mut spilled = 0;
        for len in (0..=9).chain([31, 63, 64, 65, 66, 67, d.len()]) {
            let mut b = [1.25, -0.5, 0.0, 0.0];
            t.add_block(&d[..len], &mut b);
            let want = seq(len, &|d, _| t.lanes(d));
            assert_eq!(b.map(f64::to_bits), want.map(f64::to_bits), "len {len}");
            for cut in cuts {
                let mut b = [1.25, -0.5, 0.0, 0.0];
                t.add_block_cut(cut, &d[..len], &x[..len], &mut b);
                let want = seq(len, &|d, x| t.lanes_cut(cut, d, x));
                assert_eq!(
                    b.map(f64::to_bits),
                    want.map(f64::to_bits),
                    "len {len}, {cut:?}"
                );
                spilled += usize::from(want[3] != 0.0);
            }
        }
        assert!(spilled > 10, "the spill lane was exercised {spilled} times");
        // a NaN offset reads a cell like any other (the sum is NaN, nothing panics)
        let mut b = [0.0; 4];
        t.add_block(&[0.1, f64::NAN, 0.2], &mut b);
        assert!(b[0].is_nan());
    }

    /// The spill lane's bits at the cut's edges: neighbours on the cut, one ulp either side of
    /// it, at the kernel's reach from it, on ±π, with the cut itself on −π and near π.
    #[test]
    fn the_spill_lane_at_the_cut_is_the_scalar_one() {
        let t = KernelTables::new(Morse::new(0.5, 0.5), 0.4 * PI, 100.0);
        let r = t.support();
        for x_c in [-PI, -1.0, 0.0, PI.next_down(), 2.0] {
            let mut x: Vec<f64> = [0.0, r, -r, 0.5 * r, 1e-9, PI, -PI - x_c, PI - x_c]
                .into_iter()
                .map(|o| ringswarm_model::ring::wrap(x_c + o))
                .flat_map(|v| [v, v.next_up(), v.next_down()])
                .filter(|v| (-PI..PI).contains(v))
                .collect();
            x.extend([-PI, PI.next_down()]);
            for a in [0.0, 0.2, -0.3, r, PI - 0.1] {
                // every neighbour's offset within reach of a: all of them spill
                let d: Vec<f64> = (0..x.len())
                    .map(|k| a + 0.01 * (k % 7) as f64 - 0.03)
                    .collect();
                let cut = Cut { a, x_c };
                let mut b = [0.0; 4];
                t.add_block_cut(cut, &d, &x, &mut b);
                let mut want = [0.0; 4];
                for (&d, &x) in d.iter().zip(&x) {
                    for (w, l) in want.iter_mut().zip(t.lanes_cut(cut, d, x)) {
                        *w += l;
                    }
                }
                assert_eq!(
                    b.map(f64::to_bits),
                    want.map(f64::to_bits),
                    "x_c {x_c}, a {a}"
                );
                assert!(want[3] != 0.0);
            }
        }
    }

    #[test]
    fn sensed_kernel_is_odd_and_matches_quadrature() {
        let t = KernelTables::new(Morse::new(0.5, 0.5), 0.4 * PI, 100.0);
        assert!(t.at(0.0).f.abs() < 1e-12);
        let vm = VonMises::new(100.0);
        let f = Morse::new(0.5, 0.5);
        for z in [0.05, 0.2, 0.4 * PI - 0.1, 0.4 * PI + 0.2] {
            assert!((t.at(z).f + t.at(-z).f).abs() < 1e-9, "odd at {z}");
            // midpoint quadrature of ∫ f̂(s) K(z − s) ds on each side of the jumps
            let n = 200_000;
            let h = 2.0 * 0.4 * PI / n as f64;
            let q: f64 = (0..n)
                .map(|i| {
                    let s = -0.4 * PI + (i as f64 + 0.5) * h;
                    f.f(s) * vm.k(z - s) * h
                })
                .sum();
            assert!(
                (t.at(z).f - q).abs() < 2e-4,
                "F({z}) = {} vs {q}",
                t.at(z).f
            );
            assert!((t.at(z).k - vm.k(z)).abs() < 5e-5 * vm.peak());
        }
    }
}
