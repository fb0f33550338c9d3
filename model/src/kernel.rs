//! The interaction kernel: repulsive Morse (ARCHITECTURE.md, "The model").
//!
//! f(z) = sign(z)[−G e^{−|z|/L} + e^{−|z|}], evaluated on the wrapped distance, with
//! f(0) = 0 and f(−π) = f(π) = 0 so that f is odd *and* 2π-periodic.
use crate::ring::wrap;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Morse kernel parameters (G, L); the paper's plant uses G = L = 0.5.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Morse {
    pub g: f64,
    pub l: f64,
}

impl Morse {
    pub fn new(g: f64, l: f64) -> Self {
        Self { g, l }
    }

    /// f(z) for any angle z (wrapped first).
    #[inline]
    pub fn f(&self, z: f64) -> f64 {
        let d = wrap(z);
        if d == 0.0 || d == -PI {
            return 0.0;
        }
        let a = d.abs();
        let e = (-a).exp();
        // e^{−a/L}: one exp when 1/L is a small integer (the paper's L = 0.5 gives e²)
        let inv_l = 1.0 / self.l;
        let el = if inv_l == inv_l.round() && (1.0..=4.0).contains(&inv_l) {
            e.powi(inv_l as i32)
        } else {
            (-a / self.l).exp()
        };
        let v = -self.g * el + e;
        if d > 0.0 {
            v
        } else {
            -v
        }
    }

    /// f̂(z) = f(z)·1{|z| ≤ Δ}: the kernel seen through a sensing window of half-width Δ.
    /// On the window edge the value is halved (the midpoint of the jump) so grid quadratures
    /// of f̂ stay second order.
    #[inline]
    pub fn windowed(&self, z: f64, delta: f64) -> f64 {
        let a = wrap(z).abs();
        if a < delta {
            self.f(z)
        } else if a == delta {
            0.5 * self.f(z)
        } else {
            0.0
        }
    }
}

impl Morse {
    /// f̂ sampled for a grid of spacing h: f(z) times the fraction of the cell
    /// [z − h/2, z + h/2] that lies inside the window |z| ≤ Δ. A grid quadrature of f̂ ∗ ρ then
    /// stays second order across the window's jumps at ±Δ (plain sampling is first order there
    /// and put a 20 % error on the paper-grid law's final KL at Δ = 0.1π, M = 512).
    pub fn windowed_cell(&self, z: f64, delta: f64, h: f64) -> f64 {
        let a = wrap(z).abs();
        let lo = a - 0.5 * h;
        let hi = a + 0.5 * h;
        let frac = if hi <= delta {
            1.0
        } else if lo >= delta {
            0.0
        } else {
            (delta - lo) / h
        };
        if frac == 0.0 {
            0.0
        } else {
            frac * self.f(z)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_periodic_and_zero_at_zero_and_pi() {
        let k = Morse::new(0.5, 0.5);
        assert_eq!(k.f(0.0), 0.0);
        assert_eq!(k.f(PI), 0.0);
        assert_eq!(k.f(-PI), 0.0);
        for i in 1..200 {
            let z = -PI + i as f64 * 0.0314;
            assert!((k.f(z) + k.f(-z)).abs() < 1e-15, "odd at {z}");
            assert!(
                (k.f(z) - k.f(z + 2.0 * PI)).abs() < 1e-12,
                "periodic at {z}"
            );
        }
        // repulsive near zero: f(0+) = 1 − G
        assert!((k.f(1e-12) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn window_cuts_beyond_delta() {
        let k = Morse::new(0.5, 0.5);
        assert_eq!(k.windowed(0.5, 0.4), 0.0);
        assert_eq!(k.windowed(0.3, 0.4), k.f(0.3));
        assert_eq!(k.windowed(-0.3, 0.4), k.f(-0.3));
    }
}
