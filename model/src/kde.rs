//! Von Mises kernel density estimation on the ring (ARCHITECTURE.md: model).
//!
//! K(z) = e^{κ cos z} / (2π I₀(κ)), κ = 1/σ². With σ = 0.1, κ = 100 and e^{κ} ≈ 2.7e43:
//! we never form it, and write K(z) = e^{κ(cos z − 1)} / (2π I₀ₑ(κ)) with the exponentially
//! scaled Bessel function I₀ₑ(κ) = e^{−κ} I₀(κ).
mod spectral;

pub use spectral::{bin_linear, DensityWindow};

use crate::grid::{ConvWork, Convolver, Grid};
use crate::ring::TAU;

/// Exponentially scaled modified Bessel function of the first kind, I₀ₑ(x) = e^{−|x|} I₀(x).
///
/// Power series Σ (x/2)^{2k}/(k!)² with the e^{−x} factor folded into the first term for
/// |x| ≤ 600 (terms stay in f64 range), the Hankel asymptotic series beyond.
pub fn bessel_i0e(x: f64) -> f64 {
    let x = x.abs();
    if x <= 600.0 {
        let q = 0.25 * x * x;
        let mut term = (-x).exp();
        let mut sum = term;
        let mut k = 1.0;
        loop {
            term *= q / (k * k);
            sum += term;
            if term < sum * 1e-17 {
                break;
            }
            k += 1.0;
        }
        sum
    } else {
        // I₀(x) ~ e^x/√(2πx) Σ ((2k−1)!!)² / (k! 8^k x^k)
        let mut term = 1.0;
        let mut sum = 1.0;
        for k in 1..12 {
            let kf = k as f64;
            term *= (2.0 * kf - 1.0) * (2.0 * kf - 1.0) / (8.0 * kf * x);
            sum += term;
        }
        sum / (TAU * x).sqrt()
    }
}

/// ln I₀(x), safe for large x.
pub fn ln_bessel_i0(x: f64) -> f64 {
    bessel_i0e(x).ln() + x.abs()
}

/// The von Mises smoothing kernel K(z) with concentration κ, and its cumulative table.
#[derive(Debug, Clone)]
pub struct VonMises {
    kappa: f64,
    norm: f64,
    /// C(z) = ∫_{−π}^{z} K on a fine uniform grid over [−π, π], for `cdf`.
    cdf_table: Vec<f64>,
}

/// Cumulative-table cells: C is smooth, and Simpson's rule per cell is fourth order.
const CDF_CELLS: usize = 1 << 12;

impl VonMises {
    /// Kernel with concentration κ (= 1/σ² for a KDE of bandwidth σ).
    pub fn new(kappa: f64) -> Self {
        let norm = 1.0 / (TAU * bessel_i0e(kappa));
        let mut me = Self {
            kappa,
            norm,
            cdf_table: Vec::new(),
        };
        // cumulative Simpson on CDF_CELLS cells (each split in two), then renormalised to 1
        let h = TAU / CDF_CELLS as f64;
        let mut table = Vec::with_capacity(CDF_CELLS + 1);
        let mut acc = 0.0;
        table.push(0.0);
        for c in 0..CDF_CELLS {
            let a = -std::f64::consts::PI + c as f64 * h;
            acc += h / 6.0 * (me.k(a) + 4.0 * me.k(a + 0.5 * h) + me.k(a + h));
            table.push(acc);
        }
        for v in table.iter_mut() {
            *v /= acc;
        }
        me.cdf_table = table;
        me
    }

    /// The kernel of [`VonMises::new`]`(kappa)` from its CDF nodes ([`VonMises::cdf_nodes`]) as
    /// another process built them, without integrating again; `None` unless there are
    /// M + 1 of them, from 0 to 1, non-decreasing (the shape every built table has).
    pub fn with_cdf_nodes(kappa: f64, nodes: Vec<f64>) -> Option<Self> {
        let shaped = nodes.len() == CDF_CELLS + 1
            && nodes.first() == Some(&0.0)
            && nodes.last() == Some(&1.0)
            && nodes.windows(2).all(|w| w[0] <= w[1]);
        (shaped && kappa.is_finite() && kappa > 0.0).then(|| Self {
            kappa,
            norm: 1.0 / (TAU * bessel_i0e(kappa)),
            cdf_table: nodes,
        })
    }

    /// Kernel of bandwidth σ (κ = 1/σ²).
    pub fn with_sigma(sigma: f64) -> Self {
        Self::new(1.0 / (sigma * sigma))
    }

    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    /// K(z) = e^{κ(cos z − 1)} / (2π I₀ₑ(κ)).
    #[inline]
    pub fn k(&self, z: f64) -> f64 {
        self.norm * (self.kappa * (z.cos() - 1.0)).exp()
    }

    /// Half-width beyond which K(z)/K(0) < 1e-16 (π when the kernel never gets that small):
    /// summing K only over |z| ≤ support changes no result at f64 precision.
    pub fn support(&self) -> f64 {
        let c = 1.0 - 36.8 / self.kappa;
        if c <= -1.0 {
            std::f64::consts::PI
        } else {
            c.acos()
        }
    }

    /// K(0), the peak value.
    pub fn peak(&self) -> f64 {
        self.norm
    }

    /// C(z) = ∫_{−π}^{z} K(y) dy for z ∈ [−π, π] (so C(0) = ½), interpolated from a fine table.
    #[inline]
    pub fn cdf(&self, z: f64) -> f64 {
        let s = (z + std::f64::consts::PI) / TAU * CDF_CELLS as f64;
        if s <= 0.0 {
            return 0.0;
        }
        if s >= CDF_CELLS as f64 {
            return 1.0;
        }
        let i = s as usize;
        let fr = s - i as f64;
        self.cdf_table[i] * (1.0 - fr) + self.cdf_table[i + 1] * fr
    }

    /// The nodes C(−π + m·2π/M), m = 0..=M (M = 2¹²), that [`VonMises::cdf`] interpolates
    /// linearly: for a vectorised form of it, which must read the same table.
    pub fn cdf_nodes(&self) -> &[f64] {
        &self.cdf_table
    }

    /// Von Mises *density* with mean μ and concentration k (a target shape; integrates to 1).
    pub fn density(x: f64, mu: f64, k: f64) -> f64 {
        (k * ((x - mu).cos() - 1.0)).exp() / (TAU * bessel_i0e(k))
    }

    /// ρ(x) = w Σ_j K(x − x_j) evaluated at every point of `points`.
    pub fn kde(&self, w: f64, positions: &[f64], points: &[f64]) -> Vec<f64> {
        points
            .iter()
            .map(|&x| w * positions.iter().map(|&xj| self.k(x - xj)).sum::<f64>())
            .collect()
    }

    /// ρ(x_m) = w Σ_j K(x_m − x_j) on an M-point uniform grid of [−π, π), each agent's
    /// kernel evaluated only within [`VonMises::support`] of it (O(N·support/h), not O(N·M)).
    pub fn kde_grid(&self, w: f64, positions: &[f64], m: usize) -> Vec<f64> {
        let h = TAU / m as f64;
        let reach = (self.support() / h).ceil() as i64;
        let mut out = vec![0.0; m];
        if 2 * reach + 1 >= m as i64 {
            let pts: Vec<f64> = (0..m)
                .map(|i| -std::f64::consts::PI + i as f64 * h)
                .collect();
            return self.kde(w, positions, &pts);
        }
        let (sh, ch) = h.sin_cos();
        for &xj in positions {
            let c = ((xj + std::f64::consts::PI) / h).round() as i64;
            // cos/sin of z = x_m − x_j advanced by the rotation (cos h, sin h): one exp per point
            let z0 = -std::f64::consts::PI + (c - reach) as f64 * h - xj;
            let (mut s, mut co) = z0.sin_cos();
            for o in -reach..=reach {
                let idx = (c + o).rem_euclid(m as i64) as usize;
                out[idx] += self.norm * (self.kappa * (co - 1.0)).exp();
                let nc = co * ch - s * sh;
                s = s * ch + co * sh;
                co = nc;
            }
        }
        for v in &mut out {
            *v *= w;
        }
        out
    }
}

/// K tabulated on a fine grid (2¹⁶ cells over the kernel's support, linear interpolation:
/// error ≤ h²|K''|/8 ≈ 1e-8·K(0) at σ = 0.1) for grid KDEs evaluated every step.
#[derive(Debug, Clone)]
pub struct KdeTable {
    kernel: VonMises,
    values: Vec<f64>,
    inv_h: f64,
    support: f64,
}

impl KdeTable {
    const CELLS: usize = 1 << 16;

    pub fn new(kernel: VonMises) -> Self {
        let support = kernel.support();
        let h = support / Self::CELLS as f64;
        let values = (0..=Self::CELLS + 1)
            .map(|i| kernel.k(i as f64 * h))
            .collect();
        Self {
            kernel,
            values,
            inv_h: 1.0 / h,
            support,
        }
    }

    /// K(z) for |z| ≤ π (0 beyond the support).
    #[inline]
    pub fn k(&self, z: f64) -> f64 {
        let s = z.abs() * self.inv_h;
        let i = s as usize;
        if i >= Self::CELLS {
            return 0.0;
        }
        let fr = s - i as f64;
        self.values[i] + (self.values[i + 1] - self.values[i]) * fr
    }

    /// ρ(x_m) = w Σ_j K(x_m − x_j) on an M-point grid, like [`VonMises::kde_grid`].
    pub fn kde_grid(&self, w: f64, positions: &[f64], m: usize) -> Vec<f64> {
        let h = TAU / m as f64;
        let reach = (self.support / h).ceil() as i64;
        if 2 * reach + 1 >= m as i64 {
            return self.kernel.kde_grid(w, positions, m);
        }
        let mut out = vec![0.0; m];
        for &xj in positions {
            let c = ((xj + std::f64::consts::PI) / h).round() as i64;
            let z0 = -std::f64::consts::PI + c as f64 * h - xj;
            for o in -reach..=reach {
                let idx = (c + o).rem_euclid(m as i64) as usize;
                out[idx] += self.k(z0 + o as f64 * h);
            }
        }
        for v in &mut out {
            *v *= w;
        }
        out
    }
}

/// ρ on an M-point grid by linear binning and one FFT convolution, O(N + M log M) per call
/// instead of O(N·support/h):
///
///   c_n = Σ_j [(1 − φ_j) 1{n = ⌊s_j⌋} + φ_j 1{n = ⌊s_j⌋ + 1}],  s_j = (x_j + π)/h, φ_j = s_j − ⌊s_j⌋,
///   ρ_m = w Σ_n K(x_m − x_n) c_n,
///
/// i.e. each K(x_m − x_j) replaced by its linear interpolation between the two neighbouring
/// grid offsets: relative error ≤ h²·max|K''|/(8 K(0)) ≈ (h/σ)²/8 (1.2e-4 at M = 2048,
/// σ = 0.1). Plans, the kernel's transform and every buffer are kept across calls.
#[derive(Debug)]
pub struct BinnedKde {
    grid: Grid,
    conv: Convolver,
    counts: Vec<f64>,
    work: ConvWork,
}

impl BinnedKde {
    pub fn new(kernel: &VonMises, m: usize) -> Self {
        let grid = Grid::new(m);
        Self {
            grid,
            conv: Convolver::new(grid, |z| kernel.k(z)),
            counts: vec![0.0; m],
            work: ConvWork::default(),
        }
    }

    /// ρ(x_m) = w Σ_j K(x_m − x_j) (binned) into `out`, for positions on [−π, π).
    pub fn kde_grid_into(&mut self, w: f64, positions: &[f64], out: &mut Vec<f64>) {
        let inv_h = 1.0 / self.grid.h();
        bin_linear(self.grid, positions, &mut self.counts);
        // the convolver computes h Σ_n g(x_m − x_n) v_n: v = c·w/h gives w Σ_n K c_n
        let scale = w * inv_h;
        for c in &mut self.counts {
            *c *= scale;
        }
        self.conv.apply_into(&self.counts, out, &mut self.work);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kernel_from_its_nodes_is_the_built_one() {
        let k = VonMises::new(100.0);
        let n = VonMises::with_cdf_nodes(100.0, k.cdf_nodes().to_vec()).expect("nodes");
        assert_eq!((k.peak(), k.support()), (n.peak(), n.support()));
        for z in [-3.0, -0.1, 0.0, 0.05, 2.9] {
            assert_eq!(k.cdf(z).to_bits(), n.cdf(z).to_bits());
            assert_eq!(k.k(z).to_bits(), n.k(z).to_bits());
        }
        let mut bad = k.cdf_nodes().to_vec();
        bad.swap(1000, 1001);
        assert!(
            VonMises::with_cdf_nodes(100.0, bad).is_none(),
            "unordered nodes"
        );
        assert!(
            VonMises::with_cdf_nodes(100.0, vec![0.0, 1.0]).is_none(),
            "too few"
        );
        assert!(
            VonMises::with_cdf_nodes(0.0, k.cdf_nodes().to_vec()).is_none(),
            "κ = 0"
        );
    }

    #[test]
    fn i0_matches_reference_values() {
        // I₀(4) = 11.301921952136330, I₀ₑ(100) = 0.03994437929909668 (scipy.special)
        assert!((bessel_i0e(4.0) * 4f64.exp() - 11.301_921_952_136_33).abs() < 1e-12);
        assert!((bessel_i0e(100.0) - 0.039_944_379_299_096_7).abs() < 1e-15);
        assert!((bessel_i0e(0.0) - 1.0).abs() < 1e-15);
        // the two branches agree where they meet
        let a = bessel_i0e(600.0);
        let b = {
            let x: f64 = 600.0;
            let mut t = 1.0;
            let mut s = 1.0;
            for k in 1..12 {
                let kf = k as f64;
                t *= (2.0 * kf - 1.0).powi(2) / (8.0 * kf * x);
                s += t;
            }
            s / (TAU * x).sqrt()
        };
        assert!((a - b).abs() < 1e-13 * a);
    }

    #[test]
    fn truncated_grid_kde_equals_full_sum() {
        let k = VonMises::with_sigma(0.1);
        let xs = [0.1, 0.2, 3.1, -3.1, -1.0, 3.13];
        let pts: Vec<f64> = (0..512)
            .map(|i| -std::f64::consts::PI + i as f64 * TAU / 512.0)
            .collect();
        let full = k.kde(1.0, &xs, &pts);
        let fast = k.kde_grid(1.0, &xs, 512);
        for (a, b) in full.iter().zip(&fast) {
            assert!((a - b).abs() < 1e-11 * k.peak());
        }
    }

    #[test]
    fn tabulated_kde_matches_exact() {
        let k = VonMises::with_sigma(0.1);
        let t = KdeTable::new(k.clone());
        let xs = [0.1, 0.2, 3.1, -3.1, -1.0, 3.13];
        let a = k.kde_grid(1.0, &xs, 2048);
        let b = t.kde_grid(1.0, &xs, 2048);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-7 * k.peak());
        }
    }

    #[test]
    fn binned_kde_is_within_the_interpolation_bound_of_the_exact_one() {
        let k = VonMises::with_sigma(0.1);
        let xs = [
            0.1,
            0.2,
            3.1,
            -3.1,
            -1.0,
            3.13,
            -std::f64::consts::PI,
            0.100_01,
        ];
        for m in [512usize, 2048] {
            let mut binned = BinnedKde::new(&k, m);
            let mut out = Vec::new();
            binned.kde_grid_into(2.0, &xs, &mut out);
            let exact = k.kde_grid(2.0, &xs, m);
            let h = TAU / m as f64;
            // w·(h/σ)²/8 of the peak per agent (linear interpolation of K, |K''| ≤ K(0)/σ²),
            // twice over for the FFT's rounding
            let bound = 2.0 * 2.0 * xs.len() as f64 * k.peak() * (h / 0.1).powi(2) / 8.0;
            for (a, b) in out.iter().zip(&exact) {
                assert!(
                    (a - b).abs() <= bound,
                    "M = {m}: {a} vs {b} (bound {bound:e})"
                );
            }
            // mass is kept exactly: ∫ρ = w·N
            let mass: f64 = out.iter().sum::<f64>() * h;
            assert!(
                (mass - 2.0 * xs.len() as f64).abs() < 1e-9,
                "M = {m}: {mass}"
            );
        }
    }

    #[test]
    fn kernel_integrates_to_one_and_cdf_is_half_at_zero() {
        let k = VonMises::with_sigma(0.1);
        let n = 20000;
        let h = TAU / n as f64;
        let s: f64 = (0..n)
            .map(|i| k.k(-std::f64::consts::PI + i as f64 * h) * h)
            .sum();
        assert!((s - 1.0).abs() < 1e-12, "∫K = {s}");
        assert!((k.cdf(0.0) - 0.5).abs() < 1e-12);
        assert!(k.cdf(-0.5) < 1e-6 && k.cdf(0.5) > 1.0 - 1e-6);
    }
}
