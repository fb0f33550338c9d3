//! The field's distances between the swarm and its target, and two figures of a KL series.
//!
//! On the M-point grid x_m = −π + m·h (h = 2π/M), densities normalised alike to unit mass:
//! p_m = ρ_m/(h Σρ), q_m = ρ^d_m/(h Σρ^d).
//! - L² = (h Σ_m (p_m − q_m)²)^{1/2} ([`l2`]);
//! - W₁ on the circle between the agents' empirical measure μ (mass 1/N each) and q:
//!   W₁ = min_c ∫_{−π}^{π} |F_μ(x) − G(x) − c| dx, with F_μ the step CDF of the agents and G the
//!   target's CDF by the trapezoid rule (piecewise linear between nodes) ([`w1`]). The integrand
//!   is piecewise linear between the nodes and the agents, so the integral is exact for every
//!   c, and the convex minimum over c is found to 1e-13;
//! - the settling time of a KL series: the first sample after which KL stays within
//!   [`SETTLE_FRACTION`] of the transient |KL₀ − KL_f| around its final value ([`settling_time`]);
//! - the peak KL at or after a disturbance's switch-on ([`peak_after`]).
use crate::ring::TAU;
use std::f64::consts::PI;

/// The band of [`settling_time`], as a fraction of the transient: the 5 % settling time.
pub const SETTLE_FRACTION: f64 = 0.05;

/// `values` normalised to a density on the grid (h Σ = 1); `None` if their sum is not positive.
fn density(values: &[f64]) -> Option<Vec<f64>> {
    let h = TAU / values.len() as f64;
    let s: f64 = values.iter().sum::<f64>() * h;
    (s > 0.0 && s.is_finite()).then(|| values.iter().map(|v| v / s).collect())
}

/// L² = (h Σ_m (p_m − q_m)²)^{1/2} between `rho` and `rho_d` on the same grid, both normalised
/// to unit mass; NaN if either has no mass.
///
/// ```
/// # use ringswarm_model::{grid::Grid, metrics::l2};
/// let g = Grid::new(64);
/// let (rho, rho_d) = (g.sample(|x| 1.0 + x.cos()), g.sample(|_| 1.0));
/// // ∫ (cos x / 2π)² dx = 1/(4π)
/// assert!((l2(&rho, &rho_d) - 0.5 / std::f64::consts::PI.sqrt()).abs() < 1e-12);
/// ```
pub fn l2(rho: &[f64], rho_d: &[f64]) -> f64 {
    let (Some(p), Some(q)) = (density(rho), density(rho_d)) else {
        return f64::NAN;
    };
    let h = TAU / rho.len() as f64;
    (h * p
        .iter()
        .zip(&q)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>())
    .sqrt()
}

/// W₁ on the circle between the agents at `positions` (each in [−π, π), mass 1/N) and the
/// density `rho_d` sampled on the grid x_m = −π + m·2π/M; NaN without agents or target mass.
///
/// ```
/// # use ringswarm_model::{grid::Grid, metrics::w1, ring::evenly_spaced};
/// let uniform = Grid::new(128).sample(|_| 1.0);
/// // every agent at one point: the mean distance to it, π/2
/// assert!((w1(&[0.0; 10], &uniform) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
/// // evenly spaced: a quarter of the spacing, π/(2N)
/// let n = 50.0;
/// assert!((w1(&evenly_spaced(50), &uniform) - std::f64::consts::PI / (2.0 * n)).abs() < 1e-9);
/// ```
pub fn w1(positions: &[f64], rho_d: &[f64]) -> f64 {
    let (Some(q), false) = (density(rho_d), positions.is_empty()) else {
        return f64::NAN;
    };
    let m = q.len();
    let h = TAU / m as f64;
    // G at the nodes, G(x_0 = −π) = 0, G(x_M = π) = 1 by the periodic trapezoid rule
    let mut g = Vec::with_capacity(m + 1);
    g.push(0.0);
    for i in 0..m {
        let next = g[i] + 0.5 * h * (q[i] + q[(i + 1) % m]);
        g.push(next);
    }
    let mut xs: Vec<f64> = positions.iter().map(|&x| x.clamp(-PI, PI)).collect();
    xs.sort_by(f64::total_cmp);
    let n = xs.len() as f64;
    // the pieces of D = F_μ − G: (length, D at the left end, D at the right end)
    let mut pieces: Vec<(f64, f64, f64)> = Vec::with_capacity(m + xs.len());
    let g_at = |x: f64| {
        let s = ((x + PI) / h).clamp(0.0, m as f64);
        let i = (s.floor() as usize).min(m - 1);
        g[i] + (g[i + 1] - g[i]) * (s - i as f64)
    };
    let (mut a, mut next_agent, mut count) = (-PI, 0usize, 0usize);
    for node in 1..=m {
        let b = -PI + node as f64 * h;
        loop {
            while next_agent < xs.len() && xs[next_agent] <= a {
                count += 1;
                next_agent += 1;
            }
            let cut = if next_agent < xs.len() && xs[next_agent] < b {
                xs[next_agent]
            } else {
                b
            };
            let f = count as f64 / n;
            if cut > a {
                pieces.push((cut - a, f - g_at(a), f - g_at(cut)));
            }
            a = cut;
            if cut >= b {
                break;
            }
        }
    }
    // ∫|D − c|, exact for piecewise-linear D
    let cost = |c: f64| -> f64 {
        pieces
            .iter()
            .map(|&(len, da, db)| {
                let (u, v) = (da - c, db - c);
                if u * v >= 0.0 {
                    len * 0.5 * (u + v).abs()
                } else {
                    len * (u * u + v * v) / (2.0 * (u.abs() + v.abs()))
                }
            })
            .sum()
    };
    let (mut lo, mut hi) = pieces.iter().fold(
        (f64::INFINITY, f64::NEG_INFINITY),
        |(l, h), &(_, da, db)| (l.min(da).min(db), h.max(da).max(db)),
    );
    // golden-section search on the convex cost
    let r = (5f64.sqrt() - 1.0) / 2.0;
    while hi - lo > 1e-13 {
        let c1 = hi - r * (hi - lo);
        let c2 = lo + r * (hi - lo);
        if cost(c1) <= cost(c2) {
            hi = c2;
        } else {
            lo = c1;
        }
    }
    cost(0.5 * (lo + hi))
}

/// The first time of `series` ([t, KL] pairs in time order) after which KL stays within
/// [`SETTLE_FRACTION`]·|KL₀ − KL_f| of the final KL_f; `None` for an empty or non-finite series.
///
/// ```
/// # use ringswarm_model::metrics::settling_time;
/// let s: Vec<[f64; 2]> = (0..=10).map(|i| [i as f64, (-(i as f64)).exp()]).collect();
/// // |e^{−t} − e^{−10}| ≤ 0.05·(1 − e^{−10}) first at t = 3 (e^{−3} ≈ 0.0498)
/// assert_eq!(settling_time(&s), Some(3.0));
/// ```
pub fn settling_time(series: &[[f64; 2]]) -> Option<f64> {
    let (first, last) = (series.first()?[1], series.last()?[1]);
    if !(first.is_finite() && last.is_finite()) {
        return None;
    }
    let band = SETTLE_FRACTION * (first - last).abs();
    let mut settled = series.last()?[0];
    for p in series.iter().rev() {
        if (p[1] - last).abs() > band || !p[1].is_finite() {
            break;
        }
        settled = p[0];
    }
    Some(settled)
}

/// The largest KL at or after `t_on` in `series`; `None` if no sample is that late.
///
/// ```
/// # use ringswarm_model::metrics::peak_after;
/// let s = [[0.0, 2.0], [1.0, 0.1], [2.0, 0.4], [3.0, 0.2]];
/// assert_eq!(peak_after(&s, 1.5), Some(0.4));
/// assert_eq!(peak_after(&s, 4.0), None);
/// ```
pub fn peak_after(series: &[[f64; 2]], t_on: f64) -> Option<f64> {
    series
        .iter()
        .filter(|p| p[0] >= t_on - 1e-9)
        .map(|p| p[1])
        .reduce(f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;
    use crate::kde::VonMises;

    #[test]
    fn l2_is_zero_for_equal_shapes_whatever_their_mass() {
        let g = Grid::new(256);
        let rho = g.sample(|x| VonMises::density(x, 0.3, 4.0));
        let twice: Vec<f64> = rho.iter().map(|v| 2.0 * v).collect();
        assert!(l2(&rho, &twice) < 1e-15);
        assert!(l2(&[0.0; 8], &rho[..8]).is_nan());
    }

    #[test]
    fn w1_of_two_points_halfway_round_against_uniform() {
        // half the mass at −π/2, half at π/2: each point's nearest half-ring, mean distance π/4
        let uniform = Grid::new(512).sample(|_| 1.0);
        let got = w1(&[-PI / 2.0, PI / 2.0], &uniform);
        assert!((got - PI / 4.0).abs() < 1e-9, "{got}");
    }

    #[test]
    fn w1_of_a_point_against_a_narrow_target_is_their_arc_distance() {
        // a target concentrated near μ (k = 500) and every agent at x: W₁ ≈ |x − μ| on the ring
        let g = Grid::new(4096);
        let mu = 2.8;
        let target = g.sample(|x| VonMises::density(x, mu, 500.0));
        for x in [2.0, -3.0, 0.0] {
            let arc = crate::ring::wrap(x - mu).abs();
            let got = w1(&[x; 7], &target);
            // the target's own spread adds E|θ| ≈ √(2/(πk)) ≈ 0.036 around the arc
            assert!((got - arc).abs() < 0.04, "x = {x}: {got} vs {arc}");
        }
        // and it is symmetric under a rotation of both
        let shifted = g.sample(|x| VonMises::density(x, mu - 1.0, 500.0));
        let a = w1(&[2.0], &target);
        let b = w1(&[1.0], &shifted);
        assert!((a - b).abs() < 1e-3, "{a} vs {b}");
    }

    #[test]
    fn settling_needs_the_whole_tail_in_the_band() {
        // re-leaves the band at t = 3: settles only after
        let s = [
            [0.0, 1.0],
            [1.0, 0.0],
            [2.0, 0.0],
            [3.0, 0.5],
            [4.0, 0.0],
            [5.0, 0.0],
        ];
        assert_eq!(settling_time(&s), Some(4.0));
        assert_eq!(settling_time(&[]), None);
        assert_eq!(settling_time(&[[0.0, 1.0]]), Some(0.0));
    }
}
