//! Test-only reference: the law's sensed sum as it was before the fused table — F on one
//! table, (K, C) on a second one covering the kernel's support, read by `Neighbour` — so the
//! fused kernel ([`super::LocalLaw::compute`]) can be checked against it to 1e-12.
use crate::sensing::Neighbourhood;
use crate::tables::TABLE_CELLS;
use ringswarm_model::grid::{Convolver, Grid};
use ringswarm_model::kde::VonMises;
use ringswarm_model::kernel::Morse;
use ringswarm_model::ring::{ccw, wrap, TAU};
use std::f64::consts::PI;

/// The two-table layout of the kernel tables.
pub(crate) struct TwoTables {
    f: Vec<f64>,
    near: Vec<[f64; 2]>,
    near_lo: usize,
    kernel: VonMises,
    inv_h: f64,
}

impl TwoTables {
    pub fn new(model: Morse, delta: f64, kappa: f64) -> Self {
        let grid = Grid::new(TABLE_CELLS);
        let kernel = VonMises::new(kappa);
        let kv = grid.sample(|x| kernel.k(x));
        let conv = Convolver::new(grid, |z| model.windowed_cell(z, delta, grid.h()));
        let mut f = conv.apply(&kv);
        let reach = ((kernel.support() * TABLE_CELLS as f64 / TAU).ceil() as usize + 1)
            .min(TABLE_CELLS / 2);
        let near_lo = TABLE_CELLS / 2 - reach;
        let near_hi = (TABLE_CELLS / 2 + reach).min(TABLE_CELLS);
        let mut near: Vec<[f64; 2]> = (near_lo..near_hi)
            .map(|m| [kv[m], kernel.cdf(grid.x(m))])
            .collect();
        near.push([
            kv[near_hi % TABLE_CELLS],
            if near_hi == TABLE_CELLS {
                1.0
            } else {
                kernel.cdf(grid.x(near_hi))
            },
        ]);
        f.push(f[0]);
        Self {
            f,
            near,
            near_lo,
            kernel,
            inv_h: TABLE_CELLS as f64 / TAU,
        }
    }

    /// (K, F, H) at z, the old way: F from its table, K and C from the near table.
    fn at(&self, z: f64) -> [f64; 3] {
        let s = (z + PI) * self.inv_h;
        let i = (s as usize).min(TABLE_CELLS - 1);
        let fr = s - i as f64;
        let f = self.f[i] + (self.f[i + 1] - self.f[i]) * fr;
        match i.checked_sub(self.near_lo) {
            Some(r) if r + 1 < self.near.len() => {
                let (a, b) = (&self.near[r], &self.near[r + 1]);
                let c = a[1] + (b[1] - a[1]) * fr;
                [
                    a[0] + (b[0] - a[0]) * fr,
                    f,
                    if z > 0.0 { c - 1.0 } else { c },
                ]
            }
            _ => [0.0, f, 0.0],
        }
    }

    fn cut_spill(&self, s: f64) -> f64 {
        if s <= PI {
            self.kernel.cdf(-s)
        } else {
            self.kernel.cdf(TAU - s) - 1.0
        }
    }

    /// (Σ K incl. K(0), Σ F, Σ H − G) over `nbhd` plus the own spill, as the law sums them.
    pub fn sums(&self, x: f64, x_c: f64, nbhd: &Neighbourhood) -> [f64; 3] {
        let reach = self.kernel.support();
        let (mut k, mut f, mut corr) = (self.kernel.peak(), 0.0, 0.0);
        for nb in nbhd.iter() {
            let [lk, lf, lh] = self.at(nb.d);
            k += lk;
            f += lf;
            corr += lh;
            if wrap(nb.x - x_c).abs() < reach {
                corr -= self.cut_spill(ccw(x_c, nb.x));
            }
        }
        if wrap(x - x_c).abs() < reach {
            corr -= self.cut_spill(ccw(x_c, x));
        }
        [k, f, corr]
    }
}

/// u_i with the reference sums: the tail of the law, unchanged.
pub fn compute(
    law: &super::LocalLaw,
    tables: &TwoTables,
    x: f64,
    nbhd: &Neighbourhood,
    fields: &ringswarm_proto::msg::MissionFields,
    n_i: i64,
    integral: f64,
) -> super::ControlOutput {
    let g = law.gains;
    let [k_sum, f_sum, corr] = tables.sums(x, fields.x_c, nbhd);
    let rho = g.w * k_sum;
    let total = g.w * fields.n_live as f64;
    let pd = super::interp_cyclic(law.grid, &fields.pd, x, total);
    let p = g.w * (n_i as f64 + 0.5 + corr);
    let e = pd - p;
    let vd = law.grid.interp(&fields.vd, x);
    let ve = law.grid.interp(&fields.fhat_rhod, x) - g.w * f_sum;
    let jd = law.grid.interp(&fields.jd, x);
    let u = -vd + ve + (jd - g.kp * e - g.ki * integral) / rho.max(g.rho_min);
    super::ControlOutput {
        u,
        e,
        p,
        rho,
        vd,
        ve,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensing::Sensor;
    use ringswarm_coordinator::mission::Mission;
    use ringswarm_coordinator::monitor::exact_counts;
    use ringswarm_model::ring::evenly_spaced;
    use ringswarm_proto::msg::SectorEntry;
    use ringswarm_proto::scenario::Scenario;

    /// Layouts of N agents: the paper's even start, a swarm bunched towards 0 (converging on a
    /// von Mises target), and one with two agents on the cut (x = ±π) and coincident pairs.
    fn layouts(n: usize) -> Vec<Vec<f64>> {
        let even = evenly_spaced(n);
        let bunched = even.iter().map(|&x| x * (x.abs() / PI).powf(0.6)).collect();
        let mut edges: Vec<f64> = even
            .iter()
            .map(|&x| wrap(x + 0.37 * (3.0 * x).sin()))
            .collect();
        edges[0] = -PI;
        edges[1] = -PI;
        edges[2] = edges[3];
        vec![even, bunched, edges]
    }

    /// Every agent of every paper scenario (`scenarios/*.toml`), at N = 100 and at each layout:
    /// the fused kernel gives the reference law's u_i, E, ρ and V̂^e to 1e-12.
    #[test]
    fn the_fused_kernel_equals_the_two_table_law() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .expect("scenarios/")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        assert!(files.len() >= 20, "{} scenario files", files.len());
        let mut compared = 0usize;
        let mut worst = 0.0f64;
        for path in &files {
            let s = Scenario::from_sources(Some(path), &["swarm.agents=100".to_string()])
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let n = s.swarm.agents;
            let law = super::super::LocalLaw::new(&s.agent_config());
            let mk = s.model_kernel();
            let two = TwoTables::new(Morse::new(mk.g, mk.l), s.control.delta, s.kappa());
            let fields = Mission::new(&s).compute(0.0, 0, n as u32).fields;
            for xs in layouts(n) {
                let ranks = exact_counts(&xs, fields.x_c);
                let entries: Vec<SectorEntry> = xs
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| SectorEntry {
                        id: i as u32,
                        flags: 0,
                        x,
                        mass: ranks[i],
                        v_world: 0.0,
                    })
                    .collect();
                for (i, &x) in xs.iter().enumerate() {
                    let nbhd = Sensor::new(i as u32, s.sensing_radius(), n).neighbours(x, &entries);
                    let new = law.compute(x, &nbhd, &fields, ranks[i], 0.3);
                    let old = compute(&law, &two, x, &nbhd, &fields, ranks[i], 0.3);
                    for (a, b, what) in [
                        (new.u, old.u, "u"),
                        (new.e, old.e, "E"),
                        (new.rho, old.rho, "rho"),
                        (new.ve, old.ve, "Ve"),
                    ] {
                        let err = (a - b).abs() / b.abs().max(1.0);
                        worst = worst.max(err);
                        assert!(
                            err <= 1e-12,
                            "{}: agent {i} at {x}: {what} = {a} (fused) vs {b} (reference)",
                            path.display()
                        );
                    }
                    compared += 1;
                }
            }
        }
        assert!(compared >= 20 * 300, "{compared} agents compared");
        eprintln!("fused vs reference law: {compared} agents, worst relative difference {worst:e}");
    }
}
