//! What the mass coordinate P(x_i) is, measured (docs/guide/model.md, "Choices where the design is silent"): the agent's
//! P(x_i) = w·(n_i + ½ − G(s_i) + Σ_{j sensed} [H(d_ij) − G(s_j)]) against the KDE mass between
//! the cut and x_i of every agent,
//!
//! P*(x_i) = w Σ_j ∫_{x_c}^{x_i} K(y − x_j) dy (counter-clockwise from x_c),
//!
//! split into the relay's part w·(n_i − n_i*) (n_i* the exact count) and the rest: the cut
//! spill of the agents i does not sense, which the agent cannot know, and the tables'
//! interpolation.
use ringswarm::engine::{initial_layout, steps};
use ringswarm::experiment::{cases, ExperimentName};
use ringswarm_agent::Agent;
use ringswarm_coordinator::monitor::exact_counts;
use ringswarm_coordinator::Coordinator;
use ringswarm_model::kde::VonMises;
use ringswarm_model::ring::{ccw, wrap, TAU};
use ringswarm_proto::scenario::{ControllerKind, Scale, Scenario};
use ringswarm_transport::bus::Bus;
use ringswarm_transport::seam::WorldLink;
use std::sync::Arc;

/// M(z) = ∫_0^z K for any real z (M(z + 2π) = M(z) + 1), from a table of M on [−R, R] (beyond
/// R, K < e^{−60}·K(0) and M = ±½) read by cubic Hermite interpolation with the exact slope K:
/// error ~ h⁴·K'''/384 < 1e-15 for σ ≥ 0.05, far below what is measured.
struct KernelMass {
    reach: f64,
    h: f64,
    /// M and h·K at the nodes −R + i·h.
    m: Vec<f64>,
    slope: Vec<f64>,
}

impl KernelMass {
    const CELLS: usize = 1 << 16;

    fn new(kappa: f64) -> Self {
        let kernel = VonMises::new(kappa);
        let c = 1.0 - 60.0 / kappa;
        let reach = if c <= -1.0 {
            std::f64::consts::PI
        } else {
            c.acos()
        };
        let h = 2.0 * reach / Self::CELLS as f64;
        // 5-point Gauss–Legendre per cell, accumulated outwards from M(0) = 0
        let nodes = [
            (0.0, 128.0 / 225.0),
            (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
            (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
            (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
            (0.906_179_845_938_664, 0.236_926_885_056_189_1),
        ];
        let cell = |a: f64| -> f64 {
            nodes
                .iter()
                .map(|&(t, w)| w * kernel.k(a + 0.5 * h * (1.0 + t)))
                .sum::<f64>()
                * 0.5
                * h
        };
        let half = Self::CELLS / 2;
        let mut m = vec![0.0; Self::CELLS + 1];
        for i in half..Self::CELLS {
            m[i + 1] = m[i] + cell(-reach + i as f64 * h);
        }
        for i in (0..half).rev() {
            m[i] = m[i + 1] - cell(-reach + i as f64 * h);
        }
        let slope = (0..=Self::CELLS)
            .map(|i| h * kernel.k(-reach + i as f64 * h))
            .collect();
        Self { reach, h, m, slope }
    }

    fn at(&self, z: f64) -> f64 {
        let r = wrap(z);
        let turns = ((z - r) / TAU).round();
        if r >= self.reach {
            return turns + 0.5;
        }
        if r <= -self.reach {
            return turns - 0.5;
        }
        let s = (r + self.reach) / self.h;
        let i = (s.floor() as usize).min(Self::CELLS - 1);
        let t = s - i as f64;
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        let (d0, d1) = (self.slope[i], self.slope[i + 1]);
        let (t2, t3) = (t * t, t * t * t);
        turns
            + (2.0 * t3 - 3.0 * t2 + 1.0) * m0
            + (t3 - 2.0 * t2 + t) * d0
            + (-2.0 * t3 + 3.0 * t2) * m1
            + (t3 - t2) * d1
    }

    /// P*(x_i)/w for every agent: Σ_j [M(a_i − s_j) − M(−s_j)], a = ccw(x_c, x).
    fn exact(&self, xs: &[f64], x_c: f64) -> Vec<f64> {
        let s: Vec<f64> = xs.iter().map(|&x| ccw(x_c, x)).collect();
        s.iter()
            .map(|&a| s.iter().map(|&sj| self.at(a - sj) - self.at(-sj)).sum())
            .collect()
    }
}

/// The largest errors of one run, in agents (P/w).
#[derive(Debug, Default, Clone, Copy)]
struct MassError {
    /// max over ticks and agents of |P − P*|/w.
    total: f64,
    /// max |n_i − n_i*|, the relay's part.
    relay: i64,
    /// max of |P − P* − w(n_i − n_i*)|/w: the unsensed agents' cut spill and the tables.
    spill: f64,
    /// the same from t = 1 on (after the start's transient).
    spill_late: f64,
}

/// Runs `s` in-process (the engine's loop) and measures P against P* at every tick.
fn measure(s: &Scenario) -> MassError {
    let mass = KernelMass::new(s.kappa());
    let w = s.w();
    let (xs, ranks) = initial_layout(s);
    let mut coord = Coordinator::new(s);
    let mut agents: Vec<Agent> = xs
        .iter()
        .zip(&ranks)
        .enumerate()
        .map(|(i, (&x, &r))| Agent::new(&s.agent_config(), i as u32, x, r))
        .collect();
    for a in &agents {
        coord.ingest(a.state()).expect("initial state");
    }
    let mut bus = Bus::new();
    let (mut wanted, mut scratch) = (Vec::new(), Vec::new());
    let mut err = MassError::default();
    let late = (1.0 / s.plant.dt).round() as u64;
    for k in 0..steps(s) {
        let out = coord.prepare_tick(k);
        let tick = out.tick;
        if let Some(f) = out.fields {
            bus.publish_fields(&Arc::new(f.clone())).expect("fields");
        }
        bus.publish_tick(&tick, out.sectors).expect("tick");
        let fields = bus.fields_after(None).expect("fields").clone();
        let xs: Vec<f64> = agents.iter().map(Agent::x).collect();
        let exact = mass.exact(&xs, fields.x_c);
        let counts = exact_counts(&xs, fields.x_c);
        for (i, a) in agents.iter_mut().enumerate() {
            if let Some(f) = bus.fields_after(a.fields_version()) {
                a.apply_fields(f.clone()).expect("valid fields");
            }
            a.wanted_sectors(&mut wanted);
            let entries = bus.entries(&wanted, &mut scratch);
            let st = a.step(&tick, entries).expect("step");
            coord.ingest(st).expect("state");
            let p = a.last_output().expect("output").p / w;
            let relay = a.mass() - counts[i];
            let rest = (p - exact[i] - relay as f64).abs();
            err.total = err.total.max((p - exact[i]).abs());
            err.relay = err.relay.max(relay.abs());
            err.spill = err.spill.max(rest);
            if k >= late {
                err.spill_late = err.spill_late.max(rest);
            }
        }
    }
    err
}

/// The harness' P* is the KDE mass: P* of the last agent counter-clockwise from the cut plus
/// the kernel mass of everyone beyond it is w·N; one agent's own mass from the cut is its
/// kernel's, to 1e-12.
#[test]
fn the_exact_mass_is_the_kde_mass_between_the_cut_and_the_agent() {
    let m = KernelMass::new(100.0);
    let kernel = VonMises::new(100.0);
    for z in [-3.0, -0.4, -0.05, 0.0, 0.01, 0.3, 2.0] {
        // M(z) − M(−π) = C(z), the kernel's CDF from −π
        let c = m.at(z) - m.at(-std::f64::consts::PI);
        assert!(
            (c - kernel.cdf(z)).abs() < 2e-5,
            "z {z}: {c} vs {}",
            kernel.cdf(z)
        );
    }
    assert!((m.at(0.25) + m.at(-0.25)).abs() < 1e-14, "M is odd");
    assert!((m.at(TAU + 0.1) - m.at(0.1) - 1.0).abs() < 1e-14);
    let xs = [-1.0, -0.95, 0.2, 0.21, 3.1];
    let p = m.exact(&xs, -1.02);
    // the agent at 3.1 sits last before the cut: 4 agents and ½ + its own spill lie behind it
    assert!(p.iter().all(|&v| (0.0..=5.0).contains(&v)), "{p:?}");
    let mut sorted = p.clone();
    sorted.sort_by(f64::total_cmp);
    assert_eq!(sorted, p, "P* grows counter-clockwise from the cut");
}

fn paper_case(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::from_sources(None, &sets).expect("valid scenario")
}

/// docs/guide/model.md's description, measured on two of the paper's cases (count scale, K_p = 10, relay):
///
/// - Δ = π: every agent senses both sides of the cut, so P = P* up to the tables'
///   interpolation (< 1e-4 agents) at every tick;
/// - Δ = 0.1π: at the start the evenly spaced agents straddle the cut at ±π, and an agent whose
///   arc reaches one side of the cut only counts that side's spill and misses the other's: the
///   kernel mass the agents before the cut spill past it, Σ_j (½ − M(s_j)) over
///   s_j = (j + ½)·2π/N, ≈ ρ(x_c)·σ/√(2π) = 0.63 agents. Once the swarm has left the cut (t ≥ 1;
///   the cut sits at the target's minimum) the error is back at the tables' level.
#[test]
fn the_mass_coordinate_misses_only_the_spill_of_agents_not_sensed() {
    let full = measure(&paper_case(&["control.delta=pi"]));
    eprintln!("Δ = π: {full:?}");
    assert_eq!(full.relay, 0);
    assert!(full.total < 1e-4, "Δ = π: max |P − P*|/w = {}", full.total);

    let s = paper_case(&["control.delta=0.1pi"]);
    let limited = measure(&s);
    let m = KernelMass::new(s.kappa());
    let n = s.swarm.agents;
    let one_side: f64 = (0..n / 2)
        .map(|j| 0.5 - m.at((j as f64 + 0.5) * TAU / n as f64))
        .sum();
    eprintln!("Δ = 0.1π: {limited:?}, one side's spill at the start {one_side}");
    assert_eq!(limited.relay, 0);
    assert!(
        (limited.spill - one_side).abs() < 1e-3,
        "max |P − P*|/w = {} vs one side's spill {one_side}",
        limited.spill
    );
    assert!(
        limited.spill_late < 2e-4,
        "t ≥ 1: max |P − P*|/w = {}",
        limited.spill_late
    );
}

/// The paper's cases (`experiment all`, local law, relay, both scales): prints the largest
/// |P − P*| per case. `cargo test --release -p ringswarm-tests --test mass_coordinate --
/// --ignored --nocapture` gives the numbers of docs/guide/model.md.
#[test]
#[ignore = "a measurement, not a check: prints the table of docs/guide/model.md (--ignored --nocapture)"]
fn measure_the_mass_coordinate_on_the_papers_cases() {
    for scale in [Scale::Count, Scale::MeanField] {
        let local: Vec<_> = cases(ExperimentName::All, scale, &[])
            .expect("cases")
            .into_iter()
            .filter(|c| c.scenario.control.controller == ControllerKind::Local)
            .collect();
        let next = std::sync::atomic::AtomicUsize::new(0);
        let results = std::sync::Mutex::new(vec![MassError::default(); local.len()]);
        let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
        std::thread::scope(|scope| {
            for _ in 0..workers {
                scope.spawn(|| loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(c) = local.get(i) else { break };
                    let e = measure(&c.scenario);
                    results.lock().expect("results")[i] = e;
                });
            }
        });
        let results = results.into_inner().expect("results");
        println!(
            "\n{scale} scale: | case | max |P − P*|/w | relay max |n − n*| | rest | rest, t ≥ 1 |"
        );
        for (c, e) in local.iter().zip(&results) {
            println!(
                "| {} {} | {:.2e} | {} | {:.2e} | {:.2e} |",
                c.experiment, c.name, e.total, e.relay, e.spill, e.spill_late
            );
        }
    }
}
