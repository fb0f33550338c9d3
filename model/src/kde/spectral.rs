//! ρ and V^e = f ∗ (ρ^d − ρ) on a grid from real-input FFTs: what the paper-grid reference
//! needs every tick, for one forward and two inverse half-length transforms.
//!
//! With c_n the linearly binned counts of the agents ([`bin_linear`]), K_n = K(wrap(n h)) and
//! f_n = f(wrap(n h)) the sampled kernels, and X̂ the DFT of X:
//!
//! ```text
//!   ρ_m   = w Σ_n K(x_m − x_n) c_n          ⇒  ρ̂   = w K̂ ĉ,
//!   V^e_m = h Σ_n f(x_m − x_n) (ρ^d − ρ)_n  ⇒  V̂^e = h f̂ (ρ̂^d − ρ̂),
//! ```
//!
//! so ĉ (one real forward transform) gives both spectra, and ρ, V^e are two real inverse
//! transforms (each ≈ half a complex one of length M). K̂ and f̂ are transformed once; ρ̂^d
//! again only when ρ^d changes (a static target: once per run). The same sums as a binned KDE
//! followed by an FFT convolution of e = ρ^d − ρ, rounded differently (≈ 1e-16 relative).
use super::VonMises;
use crate::grid::Grid;
use crate::ring::wrap;
use realfft::num_complex::Complex;
use realfft::{ComplexToReal, FftError, RealFftPlanner, RealToComplex};
use std::sync::Arc;

/// Linear binning onto the grid, c_n = Σ_j [(1 − φ_j) 1{n = ⌊s_j⌋} + φ_j 1{n = ⌊s_j⌋ + 1}],
/// s_j = (x_j + π)/h, φ_j = s_j − ⌊s_j⌋ (indices mod M); `counts` is overwritten.
pub fn bin_linear(grid: Grid, positions: &[f64], counts: &mut Vec<f64>) {
    let m = grid.len();
    let inv_h = 1.0 / grid.h();
    counts.clear();
    counts.resize(m, 0.0);
    for &x in positions {
        let s = (wrap(x) + std::f64::consts::PI) * inv_h;
        let i = (s.floor() as usize).min(m - 1);
        let fr = s - i as f64;
        let j = if i + 1 == m { 0 } else { i + 1 };
        counts[i] += 1.0 - fr;
        counts[j] += fr;
    }
}

/// The plans, the kernels' spectra and every buffer of the ρ / V^e pipeline.
pub struct DensityWindow {
    grid: Grid,
    fwd: Arc<dyn RealToComplex<f64>>,
    inv: Arc<dyn ComplexToReal<f64>>,
    /// w K̂ (so that ρ̂ = wk · ĉ).
    wk: Vec<Complex<f64>>,
    /// (h/M) f̂ (the 1/M of the inverse transform folded in).
    fh: Vec<Complex<f64>>,
    /// ρ̂^d and the ρ^d it is the transform of.
    d_hat: Vec<Complex<f64>>,
    d_seen: Vec<f64>,
    counts: Vec<f64>,
    c_hat: Vec<Complex<f64>>,
    /// Inputs of the two inverse transforms (they are overwritten by them).
    rho_in: Vec<Complex<f64>>,
    ve_in: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

impl std::fmt::Debug for DensityWindow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DensityWindow")
            .field("grid", &self.grid)
            .finish()
    }
}

impl DensityWindow {
    /// The pipeline for agents of weight w, the smoothing kernel K and the window kernel g
    /// (the sensed model kernel f̂ restricted to |z| ≤ Δ), both sampled at z_n = wrap(n h).
    pub fn new(
        grid: Grid,
        kernel: &VonMises,
        w: f64,
        g: impl Fn(f64) -> f64,
    ) -> Result<Self, FftError> {
        let m = grid.len();
        let mut planner = RealFftPlanner::<f64>::new();
        let fwd = planner.plan_fft_forward(m);
        let inv = planner.plan_fft_inverse(m);
        let mut scratch = fwd.make_scratch_vec();
        if inv.get_scratch_len() > scratch.len() {
            scratch = inv.make_scratch_vec();
        }
        let mut spectrum = |v: &dyn Fn(f64) -> f64, scale: f64| {
            let mut samples: Vec<f64> = (0..m).map(|n| v(wrap(n as f64 * grid.h()))).collect();
            let mut out = fwd.make_output_vec();
            fwd.process_with_scratch(&mut samples, &mut out, &mut scratch)?;
            out.iter_mut().for_each(|c| *c *= scale);
            Ok::<_, FftError>(out)
        };
        let wk = spectrum(&|z| kernel.k(z), w)?;
        let fh = spectrum(&g, grid.h() / m as f64)?;
        Ok(Self {
            grid,
            wk,
            fh,
            d_hat: fwd.make_output_vec(),
            d_seen: Vec::new(),
            counts: Vec::with_capacity(m),
            c_hat: fwd.make_output_vec(),
            rho_in: fwd.make_output_vec(),
            ve_in: fwd.make_output_vec(),
            scratch,
            fwd,
            inv,
        })
    }

    pub fn grid(&self) -> Grid {
        self.grid
    }

    /// ρ (binned KDE of `positions`, each in [−π, π)) and V^e = g ∗ (ρ^d − ρ) on the grid, into
    /// `rho` and `ve`; allocation-free once the outputs have grown to M.
    pub fn apply(
        &mut self,
        positions: &[f64],
        rho_d: &[f64],
        rho: &mut Vec<f64>,
        ve: &mut Vec<f64>,
    ) -> Result<(), FftError> {
        let m = self.grid.len();
        if self.d_seen.as_slice() != rho_d {
            self.d_seen.clear();
            self.d_seen.extend_from_slice(rho_d);
            self.counts.clear();
            self.counts.extend_from_slice(rho_d);
            self.fwd
                .process_with_scratch(&mut self.counts, &mut self.d_hat, &mut self.scratch)?;
        }
        bin_linear(self.grid, positions, &mut self.counts);
        self.fwd
            .process_with_scratch(&mut self.counts, &mut self.c_hat, &mut self.scratch)?;
        let inv_m = 1.0 / m as f64;
        let spectra = self
            .wk
            .iter()
            .zip(&self.c_hat)
            .zip(&self.fh)
            .zip(&self.d_hat);
        for ((r, v), (((wk, c), fh), d)) in self.rho_in.iter_mut().zip(&mut self.ve_in).zip(spectra)
        {
            let p = wk * c;
            *r = p * inv_m;
            *v = fh * (d - p);
        }
        // the spectra of real fields: the DC (and, M even, Nyquist) terms are real
        let last = self.c_hat.len() - 1;
        for v in [&mut self.rho_in, &mut self.ve_in] {
            v[0].im = 0.0;
            if m.is_multiple_of(2) {
                v[last].im = 0.0;
            }
        }
        rho.resize(m, 0.0);
        ve.resize(m, 0.0);
        self.inv
            .process_with_scratch(&mut self.rho_in, rho, &mut self.scratch)?;
        self.inv
            .process_with_scratch(&mut self.ve_in, ve, &mut self.scratch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Convolver;
    use crate::kde::BinnedKde;
    use crate::kernel::Morse;
    use std::f64::consts::PI;

    /// The fused pipeline equals a binned KDE followed by an FFT convolution of ρ^d − ρ.
    #[test]
    fn equals_binned_kde_then_convolution() {
        let k = VonMises::with_sigma(0.1);
        let f = Morse::new(0.5, 0.5);
        let xs = [0.1, 0.2, 3.1, -3.1, -1.0, 3.13, -PI, 0.100_01];
        for m in [512usize, 2048, 1000] {
            let grid = Grid::new(m);
            let rho_d = grid.sample(|x| 8.0 * VonMises::density(x, 0.3, 4.0));
            let g = |z: f64| f.windowed_cell(z, 0.3 * PI, grid.h());
            let mut fused = DensityWindow::new(grid, &k, 2.0, g).expect("plans");
            let (mut rho, mut ve) = (Vec::new(), Vec::new());
            for _ in 0..2 {
                fused
                    .apply(&xs, &rho_d, &mut rho, &mut ve)
                    .expect("transforms of the plan's own lengths");
            }
            let mut binned = BinnedKde::new(&k, m);
            let mut rho_ref = Vec::new();
            binned.kde_grid_into(2.0, &xs, &mut rho_ref);
            let e: Vec<f64> = rho_d.iter().zip(&rho_ref).map(|(d, r)| d - r).collect();
            let ve_ref = Convolver::new(grid, g).apply(&e);
            let peak = rho_ref.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
            let vpeak = ve_ref.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
            for i in 0..m {
                assert!(
                    (rho[i] - rho_ref[i]).abs() <= 1e-13 * peak,
                    "M = {m}, ρ[{i}]: {} vs {}",
                    rho[i],
                    rho_ref[i]
                );
                assert!(
                    (ve[i] - ve_ref[i]).abs() <= 1e-12 * vpeak,
                    "M = {m}, V^e[{i}]: {} vs {}",
                    ve[i],
                    ve_ref[i]
                );
            }
            // a new target is transformed again
            let rho_d2: Vec<f64> = rho_d.iter().map(|v| 2.0 * v).collect();
            let mut ve2 = Vec::new();
            fused
                .apply(&xs, &rho_d2, &mut rho, &mut ve2)
                .expect("transforms");
            let e2: Vec<f64> = rho_d2.iter().zip(&rho_ref).map(|(d, r)| d - r).collect();
            let ve2_ref = Convolver::new(grid, g).apply(&e2);
            for i in 0..m {
                assert!((ve2[i] - ve2_ref[i]).abs() <= 1e-12 * vpeak.max(1.0));
            }
        }
    }
}
