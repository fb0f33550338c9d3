//! The M-point grid on S and the operations fields need: circular convolution (rustfft),
//! periodic interpolation and cumulative integrals.
//!
//! Grid points x_m = −π + 2π m / M, spacing h = 2π/M. Grid integrals are the (periodic)
//! trapezoid rule, which for periodic smooth fields is spectrally accurate.
use crate::ring::{wrap, TAU};
use rustfft::{num_complex::Complex, Fft, FftPlanner};
use std::f64::consts::PI;
use std::sync::Arc;

/// A uniform periodic grid of M points on [−π, π).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    m: usize,
}

impl Grid {
    pub fn new(m: usize) -> Self {
        assert!(m >= 2, "a grid needs at least 2 points");
        Self { m }
    }
    pub fn len(&self) -> usize {
        self.m
    }
    pub fn is_empty(&self) -> bool {
        false
    }
    /// Spacing h = 2π/M.
    pub fn h(&self) -> f64 {
        TAU / self.m as f64
    }
    /// x_m = −π + m h.
    pub fn x(&self, i: usize) -> f64 {
        -PI + i as f64 * self.h()
    }
    pub fn points(&self) -> Vec<f64> {
        (0..self.m).map(|i| self.x(i)).collect()
    }
    /// Samples g on the grid: v_m = g(x_m).
    pub fn sample(&self, g: impl Fn(f64) -> f64) -> Vec<f64> {
        (0..self.m).map(|i| g(self.x(i))).collect()
    }

    /// Linear interpolation of a periodic grid field at any angle.
    #[inline]
    pub fn interp(&self, v: &[f64], x: f64) -> f64 {
        let s = (wrap(x) + PI) / self.h();
        let i = (s.floor() as usize).min(self.m - 1);
        let fr = s - i as f64;
        let j = if i + 1 == self.m { 0 } else { i + 1 };
        v[i] * (1.0 - fr) + v[j] * fr
    }

    /// ∫ v over the ring (periodic trapezoid).
    pub fn integral(&self, v: &[f64]) -> f64 {
        v.iter().sum::<f64>() * self.h()
    }

    /// Q(x) = ∫_{−π}^{x} v̄, with v̄ the periodic linear interpolant of v; x ∈ [−π, π).
    pub fn integral_from_minus_pi(&self, cum: &[f64], v: &[f64], x: f64) -> f64 {
        let h = self.h();
        let s = (wrap(x) + PI) / h;
        let i = (s.floor() as usize).min(self.m - 1);
        let fr = s - i as f64;
        let j = if i + 1 == self.m { 0 } else { i + 1 };
        let vx = v[i] * (1.0 - fr) + v[j] * fr;
        cum[i] + 0.5 * (v[i] + vx) * fr * h
    }

    /// Cumulative trapezoid from −π: Q_m = ∫_{−π}^{x_m} v̄ (length M).
    pub fn cumulative(&self, v: &[f64]) -> Vec<f64> {
        let h = self.h();
        let mut out = Vec::with_capacity(self.m);
        let mut acc = 0.0;
        for i in 0..self.m {
            out.push(acc);
            let j = if i + 1 == self.m { 0 } else { i + 1 };
            acc += 0.5 * (v[i] + v[j]) * h;
        }
        out
    }

    /// P_m = ∫_{x_c}^{x_m} v̄ going counter-clockwise from the cut x_c, in [0, ∫v).
    pub fn cumulative_from_cut(&self, v: &[f64], x_c: f64) -> Vec<f64> {
        let cum = self.cumulative(v);
        let total = self.integral(v);
        let q_c = self.integral_from_minus_pi(&cum, v, x_c);
        cum.iter()
            .map(|&q| {
                let p = q - q_c;
                if p < 0.0 {
                    p + total
                } else {
                    p
                }
            })
            .collect()
    }

    /// Centred first derivative (periodic), second order.
    pub fn derivative(&self, v: &[f64]) -> Vec<f64> {
        let m = self.m;
        let inv = 1.0 / (2.0 * self.h());
        (0..m)
            .map(|i| (v[(i + 1) % m] - v[(i + m - 1) % m]) * inv)
            .collect()
    }
}

/// Circular convolution with a fixed kernel g on a grid, by FFT:
/// (g ∗ v)(x_m) = h Σ_n g(x_m − x_n) v_n.
pub struct Convolver {
    grid: Grid,
    fwd: Arc<dyn Fft<f64>>,
    inv: Arc<dyn Fft<f64>>,
    kernel_hat: Vec<Complex<f64>>,
}

impl std::fmt::Debug for Convolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Convolver")
            .field("grid", &self.grid)
            .finish()
    }
}

impl Convolver {
    /// Prepares g ∗ · on `grid`; g is sampled at the wrapped grid offsets z_n = wrap(n h).
    pub fn new(grid: Grid, g: impl Fn(f64) -> f64) -> Self {
        let mut planner = FftPlanner::new();
        let m = grid.len();
        let fwd = planner.plan_fft_forward(m);
        let inv = planner.plan_fft_inverse(m);
        let mut kernel_hat: Vec<Complex<f64>> = (0..m)
            .map(|n| Complex::new(g(wrap(n as f64 * grid.h())), 0.0))
            .collect();
        fwd.process(&mut kernel_hat);
        Self {
            grid,
            fwd,
            inv,
            kernel_hat,
        }
    }

    pub fn grid(&self) -> Grid {
        self.grid
    }

    /// g ∗ v on the grid into `out`, with the FFT buffers of `work` reused (no allocation
    /// once `work` has grown to the grid): the same arithmetic as [`Convolver::apply`].
    pub fn apply_into(&self, v: &[f64], out: &mut Vec<f64>, work: &mut ConvWork) {
        let m = self.grid.len();
        work.buf.clear();
        work.buf.extend(v.iter().map(|&r| Complex::new(r, 0.0)));
        let need = self
            .fwd
            .get_inplace_scratch_len()
            .max(self.inv.get_inplace_scratch_len());
        work.scratch.resize(need, Complex::new(0.0, 0.0));
        self.fwd
            .process_with_scratch(&mut work.buf, &mut work.scratch);
        for (b, k) in work.buf.iter_mut().zip(&self.kernel_hat) {
            *b *= *k;
        }
        self.inv
            .process_with_scratch(&mut work.buf, &mut work.scratch);
        let scale = self.grid.h() / m as f64;
        out.clear();
        out.extend(work.buf.iter().map(|c| c.re * scale));
    }

    /// g ∗ v on the grid.
    pub fn apply(&self, v: &[f64]) -> Vec<f64> {
        let m = self.grid.len();
        let mut buf: Vec<Complex<f64>> = v.iter().map(|&r| Complex::new(r, 0.0)).collect();
        self.fwd.process(&mut buf);
        for (b, k) in buf.iter_mut().zip(&self.kernel_hat) {
            *b *= *k;
        }
        self.inv.process(&mut buf);
        let scale = self.grid.h() / m as f64;
        buf.iter().map(|c| c.re * scale).collect()
    }
}

/// The FFT buffers of a [`Convolver`], kept by the caller across calls.
#[derive(Debug, Clone, Default)]
pub struct ConvWork {
    buf: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

/// Direct O(M²) circular convolution, the reference for [`Convolver`].
pub fn convolve_direct(grid: Grid, g: impl Fn(f64) -> f64, v: &[f64]) -> Vec<f64> {
    let m = grid.len();
    let h = grid.h();
    (0..m)
        .map(|i| {
            (0..m)
                .map(|n| g(wrap((i as f64 - n as f64) * h)) * v[n])
                .sum::<f64>()
                * h
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kde::VonMises;
    use crate::kernel::Morse;

    #[test]
    fn fft_convolution_equals_direct_sum() {
        let grid = Grid::new(512);
        let rho = grid.sample(|x| 100.0 * VonMises::density(x, 0.3, 4.0));
        for delta in [0.1 * PI, 0.4 * PI, PI] {
            let f = Morse::new(0.5, 0.5);
            let g = |z: f64| f.windowed(z, delta);
            let fast = Convolver::new(grid, g).apply(&rho);
            let slow = convolve_direct(grid, g, &rho);
            for (a, b) in fast.iter().zip(&slow) {
                assert!((a - b).abs() < 1e-10, "Δ={delta}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn apply_into_equals_apply_and_reuses_its_buffers() {
        let grid = Grid::new(2048);
        let f = Morse::new(0.5, 0.5);
        let conv = Convolver::new(grid, |z| f.windowed(z, 0.3));
        let mut work = ConvWork::default();
        let mut out = Vec::new();
        for mu in [0.3, -2.0] {
            let rho = grid.sample(|x| 100.0 * VonMises::density(x, mu, 4.0));
            conv.apply_into(&rho, &mut out, &mut work);
            assert_eq!(out, conv.apply(&rho));
        }
    }

    #[test]
    fn cumulative_from_cut_wraps_and_totals() {
        let grid = Grid::new(256);
        let v = grid.sample(|x| VonMises::density(x, 0.0, 4.0));
        let p = grid.cumulative_from_cut(&v, PI);
        assert!(p[0].abs() < 1e-12);
        assert!(
            (p[128] - 0.5).abs() < 1e-6,
            "half the mass at 0: {}",
            p[128]
        );
        let p2 = grid.cumulative_from_cut(&v, 0.0);
        assert!(p2[128].abs() < 1e-12 && (p2[0] - 0.5).abs() < 1e-6);
    }

    #[test]
    fn interp_is_periodic() {
        let grid = Grid::new(64);
        let v = grid.sample(|x| x.sin());
        assert!((grid.interp(&v, PI - 1e-9) - grid.interp(&v, -PI)).abs() < 1e-6);
        assert!((grid.interp(&v, 1.0) - 1f64.sin()).abs() < 2e-3);
    }
}
