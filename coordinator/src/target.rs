//! Desired densities ρ^d (ARCHITECTURE.md: model): shapes of unit mass, scaled to w·N_live by the mission.
use ringswarm_model::kde::{bessel_i0e, VonMises};
use ringswarm_model::ring::{wrap, TAU};
use ringswarm_proto::scenario::{TargetKind, TargetSpec};
use std::f64::consts::PI;

/// A target shape g(x, t) with ∫g = 1, and its mass flux j(x, t) (g_t + j_x = 0).
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// vonMises(x; μ, k).
    VonMises { mu: f64, k: f64 },
    /// Σ_m a_m vonMises(x; μ_m, k_m), weights normalised to sum 1.
    Multi { modes: Vec<(f64, f64, f64)> },
    /// 1/(2π).
    Uniform,
    /// vonMises(x; μ₀ + ω t, k): a target rotating at ω, with flux j = ω g.
    Moving { mu0: f64, k: f64, omega: f64 },
}

impl Target {
    pub(crate) fn from_spec(spec: &TargetSpec) -> Self {
        match spec.kind {
            TargetKind::VonMises => Target::VonMises {
                mu: spec.mu,
                k: spec.k,
            },
            TargetKind::MultiVonMises => {
                let total: f64 = spec.modes.iter().map(|m| m[2]).sum();
                Target::Multi {
                    modes: spec
                        .modes
                        .iter()
                        .map(|m| (m[0], m[1], m[2] / total))
                        .collect(),
                }
            }
            TargetKind::Uniform => Target::Uniform,
            TargetKind::Moving => Target::Moving {
                mu0: spec.mu,
                k: spec.k,
                omega: spec.omega,
            },
        }
    }

    /// Whether g depends on t (fields must then be republished every tick).
    pub(crate) fn is_static(&self) -> bool {
        !matches!(self, Target::Moving { omega, .. } if *omega != 0.0)
    }

    /// g(x, t), unit mass.
    pub fn density(&self, x: f64, t: f64) -> f64 {
        match self {
            Target::VonMises { mu, k } => VonMises::density(x, *mu, *k),
            Target::Multi { modes } => modes
                .iter()
                .map(|&(mu, k, a)| a * VonMises::density(x, mu, k))
                .sum(),
            Target::Uniform => 1.0 / TAU,
            Target::Moving { mu0, k, omega } => VonMises::density(x, mu0 + omega * t, *k),
        }
    }

    /// g(x, t) up to a constant factor (no Bessel function): what the mission samples and
    /// normalises on its grid.
    pub fn shape(&self, x: f64, t: f64) -> f64 {
        let vm = |x: f64, mu: f64, k: f64| (k * ((x - mu).cos() - 1.0)).exp();
        match self {
            Target::VonMises { mu, k } => vm(x, *mu, *k),
            Target::Moving { mu0, k, omega } => vm(x, mu0 + omega * t, *k),
            _ => self.density(x, t),
        }
    }

    /// ln of [`Target::shape`], finite wherever the shape is positive in exact arithmetic,
    /// also where the shape itself underflows to 0 (k = 700 puts e^{−1400} opposite the mode):
    /// what the KL metric takes its logarithm of. Mixtures by log-sum-exp over their modes,
    /// with the exponentially scaled Bessel function in each mode's normalisation.
    pub fn ln_shape(&self, x: f64, t: f64) -> f64 {
        let ln_vm = |x: f64, mu: f64, k: f64| k * ((x - mu).cos() - 1.0);
        match self {
            Target::VonMises { mu, k } => ln_vm(x, *mu, *k),
            Target::Moving { mu0, k, omega } => ln_vm(x, mu0 + omega * t, *k),
            Target::Uniform => -TAU.ln(),
            Target::Multi { modes } => {
                let terms = modes
                    .iter()
                    .map(|&(mu, k, a)| a.ln() + ln_vm(x, mu, k) - (TAU * bessel_i0e(k)).ln());
                let top = terms.clone().fold(f64::NEG_INFINITY, f64::max);
                if top == f64::NEG_INFINITY {
                    return top;
                }
                top + terms.map(|l| (l - top).exp()).sum::<f64>().ln()
            }
        }
    }

    /// j(x, t) up to the same factor as [`Target::shape`].
    pub fn shape_flux(&self, x: f64, t: f64) -> f64 {
        match self {
            Target::Moving { omega, .. } => omega * self.shape(x, t),
            _ => 0.0,
        }
    }

    /// j(x, t): the target's own mass flux (0 for a static target, ω g for a rotating one).
    pub fn flux(&self, x: f64, t: f64) -> f64 {
        match self {
            Target::Moving { omega, .. } => omega * self.density(x, t),
            _ => 0.0,
        }
    }

    /// argmin_x g(x, t): where the `target-min` cut sits. Exact for single von Mises shapes;
    /// for a mixture, the minimum over a fine sampling (first one on ties).
    pub fn minimum(&self, t: f64) -> f64 {
        match self {
            Target::VonMises { mu, .. } => wrap(mu + PI),
            Target::Moving { mu0, omega, .. } => wrap(mu0 + omega * t + PI),
            Target::Uniform => -PI,
            Target::Multi { .. } => {
                let n = 8192;
                let mut best = (-PI, f64::INFINITY);
                for i in 0..n {
                    let x = -PI + TAU * i as f64 / n as f64;
                    let g = self.density(x, t);
                    if g < best.1 {
                        best = (x, g);
                    }
                }
                best.0
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_have_unit_mass_and_minimum_is_thinnest() {
        let specs = [
            Target::VonMises { mu: 0.3, k: 4.0 },
            Target::Multi {
                modes: vec![(-1.5, 6.0, 0.5), (1.5, 6.0, 0.5)],
            },
            Target::Uniform,
            Target::Moving {
                mu0: 0.0,
                k: 4.0,
                omega: 0.5,
            },
        ];
        for g in &specs {
            let n = 4096;
            let h = TAU / n as f64;
            let mass: f64 = (0..n).map(|i| g.density(-PI + i as f64 * h, 1.0) * h).sum();
            assert!((mass - 1.0).abs() < 1e-9, "{g:?}: mass {mass}");
            for i in 0..n {
                let x = -PI + i as f64 * h;
                let (a, b) = (g.shape(x, 1.0).ln(), g.ln_shape(x, 1.0));
                assert!(
                    (a - b).abs() <= 1e-12 * a.abs().max(1.0),
                    "{g:?} at {x}: {a} vs {b}"
                );
            }
            let m = g.minimum(1.0);
            let gm = g.density(m, 1.0);
            for i in 0..n {
                assert!(g.density(-PI + i as f64 * h, 1.0) >= gm - 1e-12);
            }
        }
    }

    #[test]
    fn ln_shape_stays_finite_where_the_shape_underflows() {
        let specs = [
            Target::VonMises { mu: 0.0, k: 700.0 },
            Target::Multi {
                modes: vec![(-1.5, 700.0, 0.25), (1.5, 700.0, 0.75)],
            },
        ];
        for g in &specs {
            // opposite the mode(s) the shape is 0 in f64, its logarithm about −1400
            let x = if matches!(g, Target::Multi { .. }) {
                -PI
            } else {
                PI
            };
            assert_eq!(g.shape(x, 0.0), 0.0, "{g:?}");
            let l = g.ln_shape(x, 0.0);
            assert!(l.is_finite() && l < -700.0, "{g:?}: {l}");
        }
        // at k = 700: −700·(1 − cos z) exactly
        let g = &specs[0];
        assert!((g.ln_shape(PI, 0.0) + 1400.0).abs() < 1e-9);
        // the mixture: ln(0.75 e^{700(cos(x−1.5)−1)} / (2π I₀ₑ(700)) + 0.25 …) at x = 1.5
        let want = (0.75 + 0.25 * (700.0 * ((3.0f64).cos() - 1.0)).exp()).ln()
            - (TAU * bessel_i0e(700.0)).ln();
        assert!((specs[1].ln_shape(1.5, 0.0) - want).abs() < 1e-12);
    }
}
