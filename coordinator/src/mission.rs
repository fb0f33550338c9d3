//! The mission: the desired density ρ^d(x, t) = w·N_live·g(x, t), the cut x_c and the grid
//! fields every agent's law reads (ARCHITECTURE.md: law):
//!
//! V^d = f̃ ∗ ρ^d,  f̂ ∗ ρ^d (f̂ = f̃·1{|z| ≤ Δ}),  P^d(x) = ∫_{x_c}^{x} ρ^d,  J^d = w·N_live·j.
use crate::target::Target;
use ringswarm_model::grid::{Convolver, Grid};
use ringswarm_model::kernel::Morse;
use ringswarm_proto::msg::MissionFields;
use ringswarm_proto::scenario::{CutKind, Scenario};
use std::f64::consts::PI;

#[derive(Debug)]
pub struct Mission {
    grid: Grid,
    target: Target,
    w: f64,
    cut: CutKind,
    model: Convolver,
    window: Convolver,
    version: u64,
    last: Option<(u32, u64)>,
}

/// The mission's fields plus ρ^d itself on the grid (for the monitor and the reference law).
#[derive(Debug, Clone)]
pub struct MissionState {
    pub fields: MissionFields,
    pub rho_d: Vec<f64>,
    /// ln ρ̂^d_m, the logarithm of ρ^d normalised to sum to 1 on the grid, formed from the
    /// shape's logarithm: finite where ρ^d underflows to 0 (what the KL metric reads).
    pub ln_rho_d_hat: Vec<f64>,
}

impl Mission {
    pub fn new(scenario: &Scenario) -> Self {
        let grid = Grid::new(scenario.runtime.grid);
        let mk = scenario.model_kernel();
        let f_model = Morse::new(mk.g, mk.l);
        let delta = scenario.control.delta;
        Self {
            grid,
            target: Target::from_spec(&scenario.target),
            w: scenario.w(),
            cut: scenario.control.cut,
            model: Convolver::new(grid, |z| f_model.f(z)),
            window: Convolver::new(grid, |z| f_model.windowed_cell(z, delta, grid.h())),
            version: 0,
            last: None,
        }
    }

    pub fn grid(&self) -> Grid {
        self.grid
    }

    pub fn target(&self) -> &Target {
        &self.target
    }

    /// x_c(t): the target's minimum (`target-min`) or ±π (`fixed`, stored as −π).
    pub fn cut(&self, t: f64) -> f64 {
        match self.cut {
            CutKind::TargetMin => self.target.minimum(t),
            CutKind::Fixed => -PI,
        }
    }

    /// Versions continue above `base` (see `Coordinator::set_epoch`).
    pub(crate) fn set_version_base(&mut self, base: u64) {
        self.version = self.version.max(base);
    }

    /// Whether fields computed for (`n_live`, tick) would differ from the last published ones.
    pub fn needs_update(&self, n_live: u32, tick: u64) -> bool {
        match self.last {
            None => true,
            Some((n, k)) => n != n_live || (!self.target.is_static() && k != tick),
        }
    }

    /// Computes the fields at scenario time t for N_live agents; bumps the version.
    pub fn compute(&mut self, t: f64, tick: u64, n_live: u32) -> MissionState {
        let grid = self.grid;
        let shape = grid.sample(|x| self.target.shape(x, t));
        // normalise on the grid so that ∫ρ^d = w·N_live exactly (ARCHITECTURE.md: model)
        let mass = self.w * n_live as f64;
        let scale = mass / grid.integral(&shape);
        let rho_d: Vec<f64> = shape.iter().map(|g| g * scale).collect();
        // ρ̂^d_m = shape_m / Σ shape (the scale cancels); the sum is the peak's order, no underflow
        let ln_sum = shape.iter().sum::<f64>().ln();
        let ln_rho_d_hat = grid.sample(|x| self.target.ln_shape(x, t) - ln_sum);
        let jd = grid.sample(|x| self.target.shape_flux(x, t) * scale);
        let x_c = self.cut(t);
        self.version += 1;
        self.last = Some((n_live, tick));
        MissionState {
            fields: MissionFields {
                version: self.version,
                tick,
                x_c,
                n_live,
                vd: self.model.apply(&rho_d),
                fhat_rhod: self.window.apply(&rho_d),
                pd: grid.cumulative_from_cut(&rho_d, x_c),
                jd,
            },
            rho_d,
            ln_rho_d_hat,
        }
    }
}
