//! The monitor: what a run is judged by (ARCHITECTURE.md: model, mass coordinate).
use crate::coordinator::Coordinator;
use crate::report::Report;
use ringswarm_model::grid::Grid;
use ringswarm_model::kde::VonMises;
use ringswarm_model::ring::{ccw, TAU};

/// D_KL(ρ̂ ‖ ρ̂^d) = Σ_m ρ̂_m ln(ρ̂_m/ρ̂^d_m), both normalised to sum to 1 on the grid.
/// Infinite where ρ^d is 0 and ρ is not: for a target whose values may underflow, use
/// [`kl_ln`] with the target's logarithm.
pub fn kl(rho: &[f64], rho_d: &[f64]) -> f64 {
    let ln_sd = rho_d.iter().sum::<f64>().ln();
    let ln_q: Vec<f64> = rho_d.iter().map(|q| q.ln() - ln_sd).collect();
    kl_ln(rho, &ln_q)
}

/// D_KL(ρ̂ ‖ ρ̂^d) with the target given as ln ρ̂^d_m (normalised to sum to 1 on the grid):
/// Σ_m ρ̂_m (ln ρ̂_m − ln ρ̂^d_m). Finite for any finite ln ρ̂^d, also where ρ̂^d itself would
/// underflow (a von Mises target with k = 700 is e^{−1400} opposite its mode).
pub fn kl_ln(rho: &[f64], ln_rho_d_hat: &[f64]) -> f64 {
    let s: f64 = rho.iter().sum();
    rho.iter()
        .zip(ln_rho_d_hat)
        .map(|(&p, &ln_q)| {
            let p = p / s;
            if p > 0.0 {
                p * (p.ln() - ln_q)
            } else {
                0.0
            }
        })
        .sum()
}

/// KDE of all `positions` on the grid (exact kernel), ρ(x_m) = w Σ_j K(x_m − x_j).
pub fn kde_on_grid(kernel: &VonMises, grid: Grid, w: f64, positions: &[f64]) -> Vec<f64> {
    kernel.kde_grid(w, positions, grid.len())
}

/// Smallest wrapped gap between consecutive agents (2π for a single agent).
pub fn min_gap(positions: &[f64]) -> f64 {
    if positions.len() < 2 {
        return TAU;
    }
    let mut xs = positions.to_vec();
    xs.sort_by(f64::total_cmp);
    let mut g = TAU - (xs[xs.len() - 1] - xs[0]);
    for w in xs.windows(2) {
        g = g.min(w[1] - w[0]);
    }
    g
}

/// Exact mass coordinates: for each agent, the number of agents counter-clockwise between the
/// cut x_c and it (what the relay estimates; ARCHITECTURE.md: mass coordinate).
pub fn exact_counts(positions: &[f64], x_c: f64) -> Vec<i64> {
    let mut order: Vec<(f64, usize)> = positions
        .iter()
        .enumerate()
        .map(|(i, &x)| (ccw(x_c, x), i))
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut out = vec![0; positions.len()];
    for (rank, &(_, i)) in order.iter().enumerate() {
        out[i] = rank as i64;
    }
    out
}

/// The [`Report::Positions`] of the sample at `tick`: every live agent's (id, x), in id order.
pub fn positions(coord: &Coordinator, tick: u64) -> Report {
    Report::Positions {
        tick,
        t: tick as f64 * coord.scenario().plant.dt,
        xs: coord.live_states().map(|st| (st.id, st.x)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringswarm_model::kde::ln_bessel_i0;
    use ringswarm_model::ring::evenly_spaced;

    #[test]
    fn evenly_spaced_agents_give_ln_i0_of_k() {
        let grid = Grid::new(512);
        let k = VonMises::with_sigma(0.1);
        let rho = kde_on_grid(&k, grid, 1.0, &evenly_spaced(100));
        let rho_d = grid.sample(|x| 100.0 * VonMises::density(x, 0.0, 4.0));
        let d = kl(&rho, &rho_d);
        assert!((d - ln_bessel_i0(4.0)).abs() < 1e-3, "KL = {d}");
    }

    /// Evenly spaced agents against vonMises(0, k): KL = ln I₀(k) up to the KDE's ripple, also
    /// at the top of `target.k`'s range, where ρ^d underflows to 0 opposite the mode (the plain
    /// ratio then gives ∞).
    #[test]
    fn kl_stays_finite_and_right_where_the_target_underflows() {
        let grid = Grid::new(512);
        let k = VonMises::with_sigma(0.1);
        let rho = kde_on_grid(&k, grid, 1.0, &evenly_spaced(100));
        for kappa in [4.0, 100.0, 600.0, 700.0] {
            let mut s = ringswarm_proto::scenario::Scenario::default();
            s.target.k = kappa;
            let st = crate::mission::Mission::new(&s).compute(0.0, 0, 100);
            let d = kl_ln(&rho, &st.ln_rho_d_hat);
            let want = ln_bessel_i0(kappa);
            assert!(
                (d - want).abs() < 1e-3 * want,
                "k = {kappa}: KL = {d}, ln I0(k) = {want}"
            );
        }
        // the plain form on the same target: ∞ (what the metric must not report)
        let mut s = ringswarm_proto::scenario::Scenario::default();
        s.target.k = 700.0;
        let st = crate::mission::Mission::new(&s).compute(0.0, 0, 100);
        assert!(st.rho_d.contains(&0.0));
        assert_eq!(kl(&rho, &st.rho_d), f64::INFINITY);
    }

    #[test]
    fn kde_integrates_to_w_n() {
        let grid = Grid::new(512);
        let k = VonMises::with_sigma(0.1);
        let xs = [0.1, 0.2, 3.1, -3.1, -1.0];
        for w in [1.0, 0.2] {
            let rho = kde_on_grid(&k, grid, w, &xs);
            assert!((grid.integral(&rho) - w * xs.len() as f64).abs() < 1e-9);
        }
    }

    #[test]
    fn counts_start_at_the_cut() {
        let xs = [3.0, -3.0, 0.0, 1.0];
        assert_eq!(exact_counts(&xs, 2.0), vec![0, 1, 2, 3]);
        assert!((min_gap(&xs) - (TAU - 6.0)).abs() < 1e-12);
    }
}
