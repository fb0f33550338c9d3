//! Initial layouts (`swarm.initial`): where the N agents start, as a pure function of the
//! layout, N and the seed, so every engine, transport and host starts the same swarm.
//!
//! Each random layout draws agent i's numbers from the counter-based stream
//! [`Stream::Layout`] with key (i, attempt) ([`crate::draw`]): the position of one agent does
//! not depend on the order in which agents are placed, nor on N for the random kinds.
use crate::draw::{uniform, Stream};
use crate::ring::{evenly_spaced, wrap, TAU};
use std::f64::consts::PI;

/// How the agents start.
#[derive(Debug, Clone, PartialEq)]
pub enum Initial {
    /// x_i = −π + 2π(i + ½)/N.
    Even,
    /// Independent, uniform on the ring.
    RandomUniform,
    /// Even, each moved by U(−½, ½)·`width`·2π/N (`width` ∈ [0, 1]: every agent stays in its own
    /// slot, so the ids keep the ring's order).
    Jittered { width: f64 },
    /// Independent von Mises(μ, k) draws (k = 0: uniform).
    Clustered { mu: f64, k: f64 },
    /// Given positions, one per agent (wrapped onto the ring).
    Positions(Vec<f64>),
}

/// The N starting positions of `initial` under `seed`, each in [−π, π).
///
/// ```
/// use ringswarm_model::layout::{positions, Initial};
/// let a = positions(&Initial::RandomUniform, 5, 7);
/// assert_eq!(a, positions(&Initial::RandomUniform, 5, 7)); // reproducible
/// assert_ne!(a, positions(&Initial::RandomUniform, 5, 8)); // the seed matters
/// assert!(a.iter().all(|x| (-std::f64::consts::PI..std::f64::consts::PI).contains(x)));
/// ```
pub fn positions(initial: &Initial, n: usize, seed: u64) -> Vec<f64> {
    let u = |i: usize, attempt: u64| uniform(seed, i as u32, 0, attempt, Stream::Layout);
    match initial {
        Initial::Even => evenly_spaced(n),
        Initial::RandomUniform => (0..n).map(|i| wrap(-PI + TAU * u(i, 0))).collect(),
        Initial::Jittered { width } => evenly_spaced(n)
            .into_iter()
            .enumerate()
            .map(|(i, x)| wrap(x + (u(i, 0) - 0.5) * width * TAU / n as f64))
            .collect(),
        Initial::Clustered { mu, k } => (0..n)
            .map(|i| wrap(mu + von_mises_offset(*k, |a| u(i, a))))
            .collect(),
        Initial::Positions(xs) => xs.iter().map(|&x| wrap(x)).collect(),
    }
}

/// One draw of θ ~ von Mises(0, k) on (−π, π] by Best & Fisher's rejection (1979), the
/// uniforms taken from `u(attempt)`; k below 1e-6 is uniform. The acceptance rate exceeds 65 %
/// for every k, so 200 attempts fail with probability below 10⁻⁹⁰; should they, the last
/// candidate is used.
fn von_mises_offset(k: f64, u: impl Fn(u64) -> f64) -> f64 {
    if k < 1e-6 {
        return -PI + TAU * u(0);
    }
    let tau = 1.0 + (1.0 + 4.0 * k * k).sqrt();
    let rho = (tau - (2.0 * tau).sqrt()) / (2.0 * k);
    let r = (1.0 + rho * rho) / (2.0 * rho);
    let mut theta = 0.0;
    for attempt in 0..200u64 {
        let (u1, u2, u3) = (u(3 * attempt), u(3 * attempt + 1), u(3 * attempt + 2));
        let z = (PI * u1).cos();
        let f = (1.0 + r * z) / (r + z);
        let c = k * (r - f);
        theta = f.clamp(-1.0, 1.0).acos() * if u3 < 0.5 { -1.0 } else { 1.0 };
        if c * (2.0 - c) - u2 > 0.0 || (c / u2).ln() + 1.0 - c >= 0.0 {
            return theta;
        }
    }
    theta
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ring::ccw;

    #[test]
    fn even_is_the_evenly_spaced_layout() {
        assert_eq!(positions(&Initial::Even, 7, 3), evenly_spaced(7));
    }

    #[test]
    fn jitter_keeps_every_agent_in_its_slot_and_the_order() {
        let n = 50;
        let xs = positions(&Initial::Jittered { width: 1.0 }, n, 11);
        let even = evenly_spaced(n);
        let half = 0.5 * TAU / n as f64;
        for (x, e) in xs.iter().zip(&even) {
            assert!(wrap(x - e).abs() <= half + 1e-12, "{x} vs {e}");
        }
        // the ids still run counter-clockwise from −π
        assert!(xs.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(positions(&Initial::Jittered { width: 0.0 }, n, 11), even);
    }

    #[test]
    fn random_uniform_has_the_uniform_moments() {
        let n = 20_000;
        let xs = positions(&Initial::RandomUniform, n, 5);
        let mean_cos = xs.iter().map(|x| x.cos()).sum::<f64>() / n as f64;
        let mean_sin = xs.iter().map(|x| x.sin()).sum::<f64>() / n as f64;
        // E cos = E sin = 0, sd 1/√(2n)
        let bound = 5.0 / (2.0 * n as f64).sqrt();
        assert!(mean_cos.abs() < bound && mean_sin.abs() < bound);
        // an agent's position does not depend on N
        assert_eq!(positions(&Initial::RandomUniform, 3, 5), xs[..3]);
    }

    #[test]
    fn clustered_has_the_von_mises_mean_resultant_length() {
        // E cos(θ − μ) = I₁(k)/I₀(k): 0.4464 at k = 1, 0.8635 at k = 4 (tables)
        let n = 40_000;
        for (k, a) in [(1.0, 0.446_390_6), (4.0, 0.863_525_9)] {
            let mu = 2.5;
            let xs = positions(&Initial::Clustered { mu, k }, n, 9);
            let r = xs.iter().map(|x| (x - mu).cos()).sum::<f64>() / n as f64;
            let s = xs.iter().map(|x| (x - mu).sin()).sum::<f64>() / n as f64;
            assert!((r - a).abs() < 0.01, "k = {k}: {r} vs {a}");
            assert!(s.abs() < 0.01, "k = {k}: symmetric about μ, {s}");
        }
    }

    #[test]
    fn given_positions_are_wrapped_onto_the_ring() {
        let xs = positions(&Initial::Positions(vec![0.5, 4.0, -PI]), 3, 0);
        assert_eq!(xs[0], 0.5);
        assert!((xs[1] - (4.0 - TAU)).abs() < 1e-15);
        assert_eq!(xs[2], -PI);
        assert!(xs.iter().all(|&x| ccw(-PI, x) < TAU));
    }
}
