//! The monitor: what a run is judged by (ARCHITECTURE.md: model, mass coordinate).
use crate::coordinator::Coordinator;
use crate::report::Report;
use ringswarm_model::grid::Grid;
use ringswarm_model::kde::VonMises;
use ringswarm_model::ring::{ccw, TAU};

/// D_KL(ρ̂ ‖ ρ̂^d) = Σ_m ρ̂_m ln(ρ̂_m/ρ̂^d_m), both normalised to sum to 1 on the grid.
pub fn kl(rho: &[f64], rho_d: &[f64]) -> f64 {
    let s: f64 = rho.iter().sum();
    let sd: f64 = rho_d.iter().sum();
    rho.iter()
        .zip(rho_d)
        .map(|(&p, &q)| {
            let p = p / s;
            let q = q / sd;
            if p > 0.0 {
                p * (p / q).ln()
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
