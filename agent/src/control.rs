//! The per-agent control law (ARCHITECTURE.md: law):
//!
//! u_i = −V^d(x_i) + V̂^e(x_i) + [J^d(x_i) − K_p E(x_i) − K_i I_i] / max(ρ(x_i), ρ_min)
//!
//! with the integral I_i ← min(max(I_i + dt·E(x_i), −λwN), λwN) (anti-windup by clamping,
//! [`Gains::integrate`]), V̂^e(x_i) = (f̂∗ρ^d)(x_i) − w Σ_{j≠i, |d_ij|≤r_s} F(d_ij),
//! ρ(x_i) = w Σ_{|d_ij|≤r_s} K(d_ij) (self included), E = P^d − P and the mass coordinate
//! P(x_i) = w·(n_i + ∫_{x_c}^{x_i} K(y − x_i) dy + Σ_{j sensed} [∫_{x_c}^{x_i} K(y − x_j) dy
//! − 1{j counted in n_i}]), the agent's own kernel included: its term is ½ − G(s_i). It is the
//! KDE mass between the cut and x_i of every agent but for the relay's error in n_i and the cut
//! spill of the agents not sensed (an arc that reaches one side of the cut misses the other
//! side's: first order in the density at the cut; small because the cut sits at the target's
//! minimum).
//!
//! With s_j = ccw(x_c, x_j) and C̄ the periodic extension of C(z) = ∫_{−π}^{z} K, the bracket is
//! C̄(t_i − s_j) − C̄(−s_j) − 1{s_j < t_i} = H(d_ij) − G(s_j), H(d) = C(d) − 1{d > 0}, and the
//! cut spill G(s_j) = C̄(−s_j) vanishes unless j is within the kernel's support of the cut.
use crate::mass::{self, Between};
use crate::sensing::{Lanes, Neighbourhood, SensePass, Term};
use crate::tables::{Cut, KernelTables};
use ringswarm_model::grid::Grid;
use ringswarm_model::ring::{ccw, wrap, TAU};
use ringswarm_proto::config::AgentConfig;
use ringswarm_proto::msg::MissionFields;
use std::sync::Arc;

/// Gains and constants of the law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub kp: f64,
    pub ki: f64,
    /// Interaction scale w.
    pub w: f64,
    /// ρ_min = 1e-6 · w·N/(2π).
    pub rho_min: f64,
    /// I_max = λ·w·N, the anti-windup bound of the integral state (λ =
    /// `control.integral_limit`; inf: none).
    pub i_max: f64,
}

impl Gains {
    /// One forward-Euler step of the integral state with anti-windup by clamping:
    ///
    /// I_i(k+1) = min(max(I_i(k) + dt·E(x_i), −I_max), I_max),  I_max = λ·w·N
    ///
    /// Inside the bound this is I_i + dt·E, bit for bit; at the bound the integrator stops
    /// accumulating an error the swarm cannot remove (a stalled or saturated swarm) and starts
    /// unwinding as soon as E changes sign. K_i·I_max is the largest command the integral can
    /// add to the numerator J^d − K_p E − K_i I_i.
    #[inline]
    pub fn integrate(&self, integral: f64, e: f64, dt: f64) -> f64 {
        (integral + dt * e).max(-self.i_max).min(self.i_max)
    }
}

/// The terms of u_i, for diagnostics and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    pub u: f64,
    /// E(x_i) = P^d(x_i) − P(x_i).
    pub e: f64,
    /// P(x_i), the mass coordinate: w·(n_i + ½ − G(s_i) + Σ_{j sensed} [H(d_ij) − G(s_j)]).
    pub p: f64,
    /// ρ(x_i).
    pub rho: f64,
    /// V^d(x_i).
    pub vd: f64,
    /// V̂^e(x_i).
    pub ve: f64,
}

/// The law's sensed sums [Σ K(d_ij) + K(0), Σ F(d_ij), Σ H(d_ij), Σ G(s_j)] over the
/// neighbours, in canonical order, as [`LocalLaw::sense`] takes them in the sensing pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensedSums(Lanes);

#[derive(Debug, Clone)]
pub struct LocalLaw {
    gains: Gains,
    tables: Arc<KernelTables>,
    grid: Grid,
}

impl LocalLaw {
    /// The law of an agent told `config` (its law's parameters, N, w and M).
    pub fn new(config: &AgentConfig) -> Self {
        let (c, w) = (&config.law, config.w);
        Self {
            gains: Gains {
                kp: c.kp,
                ki: c.ki,
                w,
                rho_min: 1e-6 * w * config.agents as f64 / TAU,
                i_max: c.integral_limit * w * config.agents as f64,
            },
            tables: KernelTables::of_law(c),
            grid: Grid::new(config.grid),
        }
    }

    pub fn gains(&self) -> Gains {
        self.gains
    }

    /// Whether the law reads a run's shared tables ([`KernelTables::adopt`]).
    pub fn tables_mapped(&self) -> bool {
        self.tables.is_mapped()
    }

    /// Runs the sensing `pass` of the agent and takes the law's sensed sums in it (one table
    /// cell per neighbour, and the cut spill where it can be nonzero), for the cut `x_c` of the
    /// mission. The law is handed the pass, never the sector entries, so what it reads is
    /// (d_ij, x_j) of the neighbours within r_s:
    ///
    /// ```
    /// # use ringswarm_agent::{control::LocalLaw, sensing::Sensor};
    /// # use ringswarm_proto::{config::AgentConfig, msg::SectorEntry};
    /// # let c = AgentConfig::default();
    /// # let (law, entries) = (LocalLaw::new(&c), [SectorEntry::default()]);
    /// let mut sensor = Sensor::new(1, c.sensing_radius(), c.agents);
    /// let (nbhd, _sums) = law.sense(sensor.pass(0.5, &entries), 0.0);
    /// assert_eq!(nbhd.len(), 1); // agent 0 at x = 0, within r_s of x_1 = 0.5
    /// ```
    ///
    /// and it does not compile with the entries themselves:
    ///
    /// ```compile_fail
    /// # use ringswarm_agent::{control::LocalLaw, sensing::Sensor};
    /// # use ringswarm_proto::{config::AgentConfig, msg::SectorEntry};
    /// # let c = AgentConfig::default();
    /// # let (law, entries) = (LocalLaw::new(&c), [SectorEntry::default()]);
    /// let (nbhd, _sums) = law.sense(&entries[..], 0.0);
    /// ```
    pub fn sense<'a>(&self, pass: SensePass<'_, 'a>, x_c: f64) -> (Neighbourhood<'a>, SensedSums) {
        let (nbhd, sums, _) = self.sense_counting(pass, x_c, None);
        (nbhd, sums)
    }

    /// [`LocalLaw::sense`], and in the same pass the relay's count of the neighbours
    /// `between` ([`mass::count_between`]) when the agent's arc reaches the cut (where the
    /// relay counts); `None` if it was not taken (then the relay counts for itself).
    pub(crate) fn sense_counting<'a>(
        &self,
        pass: SensePass<'_, 'a>,
        x_c: f64,
        between: Option<Between>,
    ) -> (Neighbourhood<'a>, SensedSums, Option<u64>) {
        let t = &*self.tables;
        match self.spill_reach(pass.x(), x_c, pass.radius()) {
            Some(cut) => {
                let counted = std::cell::Cell::new(0);
                let term = CutTerm {
                    tables: t,
                    cut,
                    between,
                    counted: &counted,
                };
                let (nbhd, lanes) = pass.run(t.start(), term);
                let counted = between.map(|_| counted.get());
                (nbhd, SensedSums(lanes), counted)
            }
            None => {
                let (nbhd, lanes) = pass.run(t.start(), CellTerm(t));
                (nbhd, SensedSums(lanes), None)
            }
        }
    }

    /// The cut as the agent sees it (a = wrap(x_i − x_c)) if its sensing arc reaches within the
    /// kernel's support of the cut (then some neighbour's kernel may spill across it), else
    /// `None`.
    fn spill_reach(&self, x: f64, x_c: f64, radius: f64) -> Option<Cut> {
        let a = wrap(x - x_c);
        (a.abs() < radius + self.tables.support()).then_some(Cut { a, x_c })
    }

    /// u_i for agent at `x` with sensed `nbhd`, mass-coordinate estimate `n_i` and integral
    /// state `integral` = I_i, under the mission `fields` (the sensed sums taken over `nbhd`
    /// again: [`LocalLaw::sense`] then [`LocalLaw::compute_with`] is the one-pass way).
    pub fn compute(
        &self,
        x: f64,
        nbhd: &Neighbourhood,
        fields: &MissionFields,
        n_i: i64,
        integral: f64,
    ) -> ControlOutput {
        let (t, x_c) = (&*self.tables, fields.x_c);
        let lanes = match self.spill_reach(x, x_c, nbhd.radius()) {
            Some(cut) => nbhd.sum(
                t.start(),
                CutTerm {
                    tables: t,
                    cut,
                    between: None,
                    counted: &std::cell::Cell::new(0),
                },
            ),
            None => nbhd.sum(t.start(), CellTerm(t)),
        };
        self.compute_with(x, SensedSums(lanes), fields, n_i, integral)
    }

    /// u_i from the sensed sums of [`LocalLaw::sense`].
    pub fn compute_with(
        &self,
        x: f64,
        sums: SensedSums,
        fields: &MissionFields,
        n_i: i64,
        integral: f64,
    ) -> ControlOutput {
        let g = self.gains;
        let x_c = fields.x_c;
        let reach = self.tables.support();
        // the cut spill Σ G(s_j) is 0 (exactly: a sum of zeros) unless the arc reaches the cut
        let [k_sum, f_sum, h_sum, spill] = sums.0;
        let a = wrap(x - x_c);
        let corr = h_sum - spill;
        // the agent's own kernel spills across the cut like any neighbour's: its share of
        // the KDE mass between x_c and x_i is ½ − G(s_i), not ½
        let corr = if a.abs() < reach {
            corr - self.tables.cut_spill(ccw(x_c, x))
        } else {
            corr
        };
        let rho = g.w * k_sum;
        let total = g.w * fields.n_live as f64;
        let pd = interp_cyclic(self.grid, &fields.pd, x, total);
        let p = g.w * (n_i as f64 + 0.5 + corr);
        let e = pd - p;
        let vd = self.grid.interp(&fields.vd, x);
        let ve = self.grid.interp(&fields.fhat_rhod, x) - g.w * f_sum;
        let jd = self.grid.interp(&fields.jd, x);
        let u = -vd + ve + (jd - g.kp * e - g.ki * integral) / rho.max(g.rho_min);
        ControlOutput {
            u,
            e,
            p,
            rho,
            vd,
            ve,
        }
    }
}

/// The law's term [K, F, H, 0] of a neighbour: one table cell ([`KernelTables::lanes`]).
struct CellTerm<'a>(&'a KernelTables);

impl Term for CellTerm<'_> {
    const READS_X: bool = false;

    #[inline(always)]
    fn at(&self, d: f64, _x: f64) -> Lanes {
        self.0.lanes(d)
    }

    #[inline(always)]
    fn add_block(&self, d: &[f64], _x: &[f64], sum: &mut Lanes) {
        self.0.add_block(d, sum);
    }
}

/// The law's term [K, F, H, G] of a neighbour of an agent whose arc reaches the cut: the
/// table cell and the cut spill G(s_j) ([`KernelTables::lanes_cut`]); and, block by block
/// over the same neighbours, the relay's count of those `between` (the relay counts only for
/// agents with the cut within r_s, whose arcs reach it).
struct CutTerm<'a> {
    tables: &'a KernelTables,
    cut: Cut,
    between: Option<Between>,
    counted: &'a std::cell::Cell<u64>,
}

impl Term for CutTerm<'_> {
    #[inline(always)]
    fn at(&self, d: f64, x: f64) -> Lanes {
        self.tables.lanes_cut(self.cut, d, x)
    }

    #[inline(always)]
    fn add_block(&self, d: &[f64], x: &[f64], sum: &mut Lanes) {
        self.tables.add_block_cut(self.cut, d, x, sum);
        if let Some(b) = self.between {
            self.counted
                .set(self.counted.get() + mass::count_between(b, x));
        }
    }
}

/// Linear interpolation of a field that is continuous modulo `period` (P^d jumps from w·N_live
/// back to 0 at the cut): unwrap the cell, interpolate, wrap back into [0, period).
fn interp_cyclic(grid: Grid, v: &[f64], x: f64, period: f64) -> f64 {
    let h = grid.h();
    let s = (wrap(x) + std::f64::consts::PI) / h;
    let i = (s.floor() as usize).min(v.len() - 1);
    let j = if i + 1 == v.len() { 0 } else { i + 1 };
    let fr = s - i as f64;
    let a = v[i];
    let mut b = v[j];
    if b - a < -0.5 * period {
        b += period;
    }
    let r = a + (b - a) * fr;
    if r >= period {
        r - period
    } else {
        r
    }
}

#[cfg(test)]
mod reference;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensing::Sensor;
    use ringswarm_model::kde::VonMises;
    use ringswarm_proto::msg::SectorEntry;
    use std::f64::consts::PI;

    /// The relay's count taken in the sensing pass is the relay's own count, for agents with
    /// the cut behind, ahead and far, across the block boundaries of the pass.
    #[test]
    fn the_count_in_the_pass_is_the_relays_count() {
        let s = ringswarm_proto::scenario::Scenario::from_sources(
            None,
            &["swarm.agents=300".to_string()],
        )
        .expect("scenario");
        let law = LocalLaw::new(&s.agent_config());
        let r = s.sensing_radius();
        let entries: Vec<SectorEntry> = (0..300u32)
            .map(|i| SectorEntry {
                id: i,
                flags: 0,
                x: wrap(-3.0 + 0.021 * i as f64 + 0.2 * (1.3 * i as f64).sin()),
                mass: i64::from(i),
                v_world: 0.0,
            })
            .collect();
        let mut counted_some = 0;
        for x_c in [-PI, -1.0, 0.5, 3.0] {
            for k in 0..40 {
                let x = wrap(x_c - 1.2 * r + 0.06 * r * k as f64);
                let plan = mass::plan(x, x_c, r);
                let mut sensor = Sensor::new(7, r, 300);
                let (nbhd, _, counted) =
                    law.sense_counting(sensor.pass(x, &entries), x_c, plan.between());
                assert_eq!(
                    counted.is_some(),
                    plan.between().is_some(),
                    "x {x}, x_c {x_c}"
                );
                let own = mass::relay_counted(5, 300, plan, &nbhd, None);
                let fused = mass::relay_counted(5, 300, plan, &nbhd, counted);
                assert_eq!(own, fused, "x {x}, x_c {x_c}");
                assert_eq!(own, mass::relay(5, x, x_c, 300, &nbhd));
                counted_some += usize::from(counted.is_some_and(|c| c > 0));
            }
        }
        assert!(counted_some > 20, "{counted_some} agents counted someone");
    }

    /// An agent alone just past the cut: P(x_i) is the part of its own kernel between x_c and
    /// x_i (ARCHITECTURE.md: mass coordinate: the KDE mass between the cut and the agent), not ½ of it.
    #[test]
    fn own_kernel_mass_at_the_cut_is_counted_exactly() {
        let s = ringswarm_proto::scenario::Scenario::from_sources(
            None,
            &["swarm.agents=1".to_string()],
        )
        .expect("scenario");
        let law = LocalLaw::new(&s.agent_config());
        let m = s.runtime.grid;
        let x_c = -1.0;
        let fields = MissionFields {
            version: 1,
            x_c,
            n_live: 1,
            vd: vec![0.0; m],
            fhat_rhod: vec![0.0; m],
            pd: vec![0.0; m],
            jd: vec![0.0; m],
            ..Default::default()
        };
        let k = VonMises::new(s.kappa());
        for off in [0.02, 0.05, 0.1, 0.2, -0.05] {
            let x = x_c + off;
            let nbhd = Sensor::new(0, s.sensing_radius(), 1).neighbours(x, &[]);
            // n_i = 0 after the cut, N − 1 = 0 before it too (one agent)
            let out = law.compute(x, &nbhd, &fields, 0, 0.0);
            let p = -out.e;
            // ∫_{x_c}^{x} K(y − x) dy along the ring, by the midpoint rule
            let arc = ringswarm_model::ring::ccw(x_c, x);
            let cells = 200_000;
            let h = arc / cells as f64;
            let exact: f64 = (0..cells)
                .map(|c| k.k(x_c + (c as f64 + 0.5) * h - x) * h)
                .sum();
            assert!(
                (p - exact).abs() < 2e-3,
                "offset {off}: P = {p}, the KDE mass between the cut and x_i is {exact}"
            );
        }
    }
}
