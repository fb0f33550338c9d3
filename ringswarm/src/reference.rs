//! `controller = "paper-grid"`: the paper's centralised recipe on the grid, in-process only
//! (ARCHITECTURE.md, "The per-agent law"). Not a local law: it reads every agent's position.
//!
//! ρ = KDE of all agents, e = ρ^d − ρ, V^e = f̂ ∗ e, and the source that gives
//! e_t = −K_p e − K_i ∫e:
//!
//! q = K_p e + K_i ∫₀ᵗ e − (eV^d)_x − (ρV^e)_x + [ρ^d_t + (ρ^d V^d)_x],  ρ^d_t = −(J^d)_x,
//!
//! derivatives centred on the grid; U = −(Q + C)/ρ with Q the cumulative trapezoid of q from
//! −π and C the zero-mean-velocity constant C = −Σ(Q/ρ)/Σ(1/ρ) (the kinetic-energy minimum);
//! u_i = U(x_i) by linear interpolation. The integral ∫e is Eulerian (per grid point).
use crate::engine::{finish, initial_layout, record, record_every, steps};
use crate::report::{Percentiles, Progress, RunRecord};
use anyhow::{Context, Result};
use ringswarm_coordinator::mission::Mission;
use ringswarm_coordinator::world::World;
use ringswarm_coordinator::Coordinator;
use ringswarm_model::grid::Grid;
use ringswarm_model::kde::{DensityWindow, VonMises};
use ringswarm_model::kernel::Morse;
use ringswarm_model::ring::TAU;
use ringswarm_proto::msg::AgentState;
use ringswarm_proto::scenario::Scenario;
use std::time::Instant;

/// The grid law's state: the Eulerian integral ∫e, and the buffers every tick reuses.
#[derive(Debug)]
pub struct PaperGrid {
    grid: Grid,
    /// ρ by linear binning and V^e = f̂ ∗ (ρ^d − ρ), from one real forward FFT and two inverse
    /// ones per tick (O(N + M log M)).
    fields: DensityWindow,
    buf: Buffers,
    kp: f64,
    ki: f64,
    rho_min: f64,
    integral: Vec<f64>,
    gauge: Gauge,
}

/// Per-tick grid fields, kept so a tick allocates nothing.
#[derive(Debug, Default)]
struct Buffers {
    rho: Vec<f64>,
    e: Vec<f64>,
    ve: Vec<f64>,
    flux: Vec<f64>,
    q: Vec<f64>,
    u: Vec<f64>,
    /// 1/max(ρ, ρ_min): one division per cell, used by Σ Q/ρ, Σ 1/ρ and U.
    inv_rho: Vec<f64>,
}

/// The integration constant of (ρU)_x = −q.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gauge {
    /// ∫U = 0 (the kinetic-energy minimum): the paper's recipe, the default.
    ZeroMeanVelocity,
    /// ρU at the cut x_c as in the local law (flux at the cut = the target's): a diagnostic
    /// that isolates the gauge from every other difference between the two laws.
    Cut,
}

impl PaperGrid {
    pub fn new(s: &Scenario) -> Result<Self> {
        let grid = Grid::new(s.runtime.grid);
        let mk = s.model_kernel();
        let f = Morse::new(mk.g, mk.l);
        let delta = s.control.delta;
        let w = s.w();
        let fields = DensityWindow::new(grid, &VonMises::new(s.kappa()), w, |z| {
            f.windowed_cell(z, delta, grid.h())
        })
        .context("planning the reference's FFTs")?;
        Ok(Self {
            grid,
            fields,
            buf: Buffers::default(),
            kp: s.control.kp,
            ki: s.control.ki,
            rho_min: 1e-6 * w * s.swarm.agents as f64 / TAU,
            integral: vec![0.0; grid.len()],
            gauge: Gauge::ZeroMeanVelocity,
        })
    }

    /// The same law with another integration constant.
    pub(crate) fn with_gauge(mut self, gauge: Gauge) -> Self {
        self.gauge = gauge;
        self
    }

    /// u_i for every agent, given ρ^d, V^d and J^d on the grid and the cut (for the cut
    /// gauge); advances ∫e by dt.
    pub fn controls(
        &mut self,
        xs: &[f64],
        rho_d: &[f64],
        vd: &[f64],
        jd: &[f64],
        dt: f64,
        x_c: Option<f64>,
    ) -> Result<Vec<f64>> {
        let mut u = Vec::with_capacity(xs.len());
        self.controls_into(xs, rho_d, vd, jd, dt, x_c, &mut u)?;
        Ok(u)
    }

    /// [`PaperGrid::controls`] into `out`, every grid buffer reused.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn controls_into(
        &mut self,
        xs: &[f64],
        rho_d: &[f64],
        vd: &[f64],
        jd: &[f64],
        dt: f64,
        x_c: Option<f64>,
        out: &mut Vec<f64>,
    ) -> Result<()> {
        let g = self.grid;
        let m = g.len();
        let b = &mut self.buf;
        self.fields
            .apply(xs, rho_d, &mut b.rho, &mut b.ve)
            .context("the reference's FFTs")?;
        let (rho, ve) = (&b.rho, &b.ve);
        // e = ρ^d − ρ, the flux ρ(V^d − V^e), 1/max(ρ, ρ_min) and its sum Σ 1/ρ (separate
        // zipped passes: each vectorises)
        let rho_min = self.rho_min;
        b.e.clear();
        b.e.extend(rho_d.iter().zip(rho).map(|(d, r)| d - r));
        b.flux.clear();
        b.flux
            .extend(rho.iter().zip(vd).zip(ve).map(|((r, v), e)| r * (v - e)));
        b.inv_rho.clear();
        b.inv_rho.extend(rho.iter().map(|r| 1.0 / r.max(rho_min)));
        let den: f64 = b.inv_rho.iter().sum();
        // q = K_p e + K_i ∫e − (J^d)_x + (ρ(V^d − V^e))_x, centred derivatives (the interior
        // from shifted slices, so it vectorises; the two wrapped ends apart); then ∫e += dt·e
        let inv2h = 1.0 / (2.0 * g.h());
        let (e, fl, ig) = (&b.e, &b.flux, &self.integral);
        let q_at = |i: usize, prev: usize, next: usize| {
            self.kp * e[i] + self.ki * ig[i] - (jd[next] - jd[prev]) * inv2h
                + (fl[next] - fl[prev]) * inv2h
        };
        b.q.clear();
        b.q.push(q_at(0, m - 1, 1));
        b.q.extend(
            e[1..m - 1]
                .iter()
                .zip(&ig[1..m - 1])
                .zip(jd[2..].iter().zip(&jd[..m - 2]))
                .zip(fl[2..].iter().zip(&fl[..m - 2]))
                .map(|(((ei, ii), (jn, jp)), (fn_, fp))| {
                    self.kp * ei + self.ki * ii - (jn - jp) * inv2h + (fn_ - fp) * inv2h
                }),
        );
        b.q.push(q_at(m - 1, m - 2, 0));
        for (ii, ei) in self.integral.iter_mut().zip(&b.e) {
            *ii += dt * ei;
        }
        let q = &b.q;
        // Q = cumulative trapezoid of q from −π, into `u` until U replaces it, with the sum
        // Σ Q/ρ of the zero-mean-velocity constant
        let big_q = &mut b.u;
        big_q.clear();
        big_q.resize(m, 0.0);
        let h = g.h();
        let (mut acc, mut num) = (0.0, 0.0);
        let q_next = q[1..].iter().chain(&q[..1]);
        for (((bq, inv), qi), qn) in big_q.iter_mut().zip(&b.inv_rho).zip(q).zip(q_next) {
            *bq = acc;
            num += acc * inv;
            acc += 0.5 * (qi + qn) * h;
        }
        let c = match (self.gauge, x_c) {
            (Gauge::ZeroMeanVelocity, _) | (_, None) => -num / den,
            (Gauge::Cut, Some(x_c)) => {
                // ρU(x_c) = ρ(x_c)(−V^d + V^e)(x_c) + J^d(x_c): the local law's gauge
                let at = |v: &[f64]| g.interp(v, x_c);
                -g.integral_from_minus_pi(big_q, q, x_c) - at(rho) * (at(ve) - at(vd)) - at(jd)
            }
        };
        for (a, &inv) in big_q.iter_mut().zip(&b.inv_rho) {
            *a = -(*a + c) * inv;
        }
        let u = &b.u;
        out.clear();
        out.extend(xs.iter().map(|&x| g.interp(u, x)));
        Ok(())
    }
}

/// Runs the paper-grid law with the paper's zero-mean-velocity gauge.
pub(crate) fn run_paper_grid(
    s: &Scenario,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunRecord> {
    run_paper_grid_with(s, Gauge::ZeroMeanVelocity, progress)
}

/// Runs the paper-grid law with the given gauge.
pub fn run_paper_grid_with(
    s: &Scenario,
    gauge: Gauge,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunRecord> {
    let started = Instant::now();
    let (mut xs, _) = initial_layout(s);
    let mut mission = Mission::new(s);
    let world = World::new(s);
    let mut law = PaperGrid::new(s)?.with_gauge(gauge);
    // the coordinator only monitors here (KL, gaps); mass coordinates are not used
    let mut coord = Coordinator::new(s);
    let n_live = xs.len() as u32;
    let steps = steps(s);
    let every = record_every(s);
    let dt = s.plant.dt;
    let mut series = Vec::new();
    let mut tick_ms = ringswarm_rt::stats::DurationHist::with_digits(3);
    let mut v = Vec::new();
    let mut u = Vec::new();
    // the agents' bodies (`plant.v_max`, `plant.model`, `plant.actuation_noise`) are the
    // local law's (the grid law has no sensors: `plant.sensing_noise` does not apply)
    let config = s.agent_config();
    let mut bodies: Vec<ringswarm_agent::plant::Body> = (0..xs.len() as u32)
        .map(|i| ringswarm_agent::plant::Body::new(&config.plant, i, s.runtime.seed, dt))
        .collect();
    let mut state = mission.compute(0.0, 0, n_live);
    // no mass coordinate in the grid law: ingest exact counts so the monitor reports 0 error
    let cuts = Mission::new(s);
    let ingest = |coord: &mut Coordinator, xs: &[f64], tick: u64| -> Result<()> {
        let x_c = cuts.cut(tick as f64 * dt);
        let exact = ringswarm_coordinator::monitor::exact_counts(xs, x_c);
        for (i, &x) in xs.iter().enumerate() {
            coord
                .ingest(AgentState {
                    id: i as u32,
                    flags: 0,
                    tick,
                    x,
                    mass: exact[i],
                })
                .context("paper-grid state")?;
        }
        Ok(())
    };
    for k in 0..steps {
        if k % every == 0 {
            ingest(&mut coord, &xs, k)?;
            record(&mut coord, k, s, &mut series, progress);
        }
        let t0 = Instant::now();
        let t = k as f64 * dt;
        if mission.needs_update(n_live, k) {
            state = mission.compute(t, k, n_live);
        }
        let f = &state.fields;
        law.controls_into(&xs, &state.rho_d, &f.vd, &f.jd, dt, Some(f.x_c), &mut u)?;
        world.velocities(&xs, t, &mut v);
        for (((x, vi), ui), b) in xs.iter_mut().zip(&v).zip(&u).zip(&mut bodies) {
            *x = b.step(*x, *vi, *ui, dt, k);
        }
        tick_ms.record(t0.elapsed());
    }
    ingest(&mut coord, &xs, steps)?;
    record(&mut coord, steps, s, &mut series, progress);
    let rho = coord.density();
    let rho_d = coord
        .mission_state()
        .map(|m| m.rho_d.clone())
        .unwrap_or_default();
    let final_positions = xs.iter().enumerate().map(|(i, &x)| (i as u32, x)).collect();
    let actuation = bodies
        .iter()
        .map(ringswarm_agent::plant::Body::actuation)
        .fold(Default::default(), ringswarm_agent::plant::Actuation::merge);
    let mut rec = finish(
        s,
        "inprocess",
        series,
        final_positions,
        steps,
        started.elapsed().as_secs_f64(),
        Percentiles::ms(&tick_ms),
        (xs.len() as f64, xs.len() as f64),
        rho,
        rho_d,
    );
    crate::engine::set_actuation(&mut rec.summary, actuation);
    Ok(rec)
}
