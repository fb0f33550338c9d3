//! The controller sees only neighbours within r_s (ARCHITECTURE.md, "What each process may know"), and with Δ = π the law reduces
//! to the cancellation of ARCHITECTURE.md, "The per-agent law".
use ringswarm_agent::Agent;
use ringswarm_coordinator::Coordinator;
use ringswarm_model::ring::wrap;
use ringswarm_proto::msg::SectorEntry;
use ringswarm_proto::scenario::Scenario;
use std::f64::consts::PI;
use std::sync::Arc;

fn scenario(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::from_sources(None, &sets).expect("valid scenario")
}

/// Sector entries and fields of tick 0 for agents at `xs` (all sectors concatenated).
fn tick0(
    s: &Scenario,
    xs: &[f64],
) -> (
    ringswarm_proto::msg::Tick,
    Arc<ringswarm_proto::msg::MissionFields>,
    Vec<SectorEntry>,
) {
    let mut c = Coordinator::new(s);
    let ranks = ringswarm_coordinator::monitor::exact_counts(xs, c_cut(s));
    for (i, &x) in xs.iter().enumerate() {
        c.ingest(ringswarm_proto::msg::AgentState {
            id: i as u32,
            flags: 0,
            tick: 0,
            x,
            mass: ranks[i],
        })
        .expect("ingest");
    }
    let out = c.prepare_tick(0);
    let fields = Arc::new(out.fields.expect("first tick publishes fields").clone());
    let entries: Vec<SectorEntry> = out.sectors.iter().flatten().copied().collect();
    (out.tick, fields, entries)
}

fn c_cut(s: &Scenario) -> f64 {
    ringswarm_coordinator::mission::Mission::new(s).cut(0.0)
}

/// u_0 of agent 0 at x = 0 with the others at `xs[1..]`.
fn u_of_agent0(s: &Scenario, xs: &[f64]) -> f64 {
    let (tick, fields, entries) = tick0(s, xs);
    let ranks = ringswarm_coordinator::monitor::exact_counts(xs, c_cut(s));
    let mut a = Agent::new(&s.agent_config(), 0, xs[0], ranks[0]);
    a.apply_fields(fields).expect("fields");
    a.step(&tick, &entries).expect("step");
    a.last_output().expect("output").u
}

#[test]
fn an_agent_beyond_the_sensing_radius_cannot_change_u() {
    let s = scenario(&["control.delta=0.2pi", "control.mass_coordinate=\"oracle\""]);
    let r_s = s.sensing_radius();
    // a small cluster around 0, plus one probe agent at a variable distance
    let base: Vec<f64> = vec![0.0, 0.05, -0.07, 0.12, -0.2, 0.3];
    let with_probe = |d: f64| {
        let mut v = base.clone();
        v.push(wrap(d));
        v
    };
    let outside = u_of_agent0(&s, &with_probe(r_s + 1e-9));
    let farther = u_of_agent0(&s, &with_probe(r_s + 0.7));
    assert_eq!(
        outside.to_bits(),
        farther.to_bits(),
        "u changed by an agent beyond r_s"
    );
    let inside = u_of_agent0(&s, &with_probe(r_s - 0.3));
    assert_ne!(
        inside.to_bits(),
        farther.to_bits(),
        "an agent within r_s must change u"
    );
    // the relay version too (mass coordinate from neighbours only)
    let s = scenario(&["control.delta=0.2pi"]);
    let a = u_of_agent0(&s, &with_probe(-(r_s + 1e-9)));
    let b = u_of_agent0(&s, &with_probe(-(r_s + 1.1)));
    assert_eq!(a.to_bits(), b.to_bits());
}

#[test]
fn full_sensing_cancels_the_fields_and_leaves_minus_kp_e_over_rho() {
    let s = scenario(&["control.delta=pi", "control.mass_coordinate=\"oracle\""]);
    let xs = ringswarm_model::ring::evenly_spaced(40)
        .into_iter()
        .map(|x| wrap(x + 0.3 * x.sin()))
        .collect::<Vec<_>>();
    let (tick, fields, entries) = tick0(&s, &xs);
    // with Δ = π, f̂ = f̃: V^d and f̂∗ρ^d are the same field, bit for bit
    assert_eq!(fields.vd, fields.fhat_rhod);
    let ranks = ringswarm_coordinator::monitor::exact_counts(&xs, c_cut(&s));
    let tables = ringswarm_agent::tables::KernelTables::new(
        ringswarm_model::kernel::Morse::new(0.5, 0.5),
        PI,
        s.kappa(),
    );
    for i in [0usize, 7, 19, 33] {
        let mut a = Agent::new(&s.agent_config(), i as u32, xs[i], ranks[i]);
        a.apply_fields(fields.clone()).expect("fields");
        a.step(&tick, &entries).expect("step");
        let o = a.last_output().expect("output");
        let sensed_f: f64 = xs
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, &xj)| tables.at(wrap(xs[i] - xj)).f)
            .sum();
        // u_i = −V^d + (f̂∗ρ^d − w Σ F) − K_p E/ρ  with −V^d + f̂∗ρ^d = 0
        let expect = -sensed_f - s.control.kp * o.e / o.rho;
        assert!(
            (o.u - expect).abs() <= 1e-12 * (1.0 + expect.abs()),
            "agent {i}: u = {} vs {expect}",
            o.u
        );
    }
}
