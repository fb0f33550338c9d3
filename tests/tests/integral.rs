//! Integral action at its edges: anti-windup (`control.integral_limit`) under a long stop
//! fault, and the default bound on the paper's integral cases.
//!
//! The stop fault is lock-step's straggler as the coordinator's runtime handles it: the stopped
//! agents take no step, the world reuses their last states (marked stale), everybody else goes
//! on; the loop is the in-process engine's ([`run_inprocess`], checked bit for bit below).
use ringswarm::engine::{initial_layout, run_inprocess, steps};
use ringswarm_agent::Agent;
use ringswarm_coordinator::Coordinator;
use ringswarm_proto::scenario::{Scenario, DEFAULT_INTEGRAL_LIMIT};
use ringswarm_transport::bus::Bus;
use ringswarm_transport::seam::WorldLink;
use std::sync::Arc;

fn scenario(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::from_sources(None, &sets).expect("valid scenario")
}

/// What a lock-step run with a stop fault left.
struct Stalled {
    /// max over ticks and agents of |I_i|, and at the last tick.
    integral_max: f64,
    integral_end: f64,
    /// KL when the stopped agents resumed, and at the end.
    kl_at_resume: f64,
    final_kl: f64,
    final_positions: Vec<(u32, f64)>,
}

/// Runs `s` in lock-step with the agents `stopped` frozen over ticks `[from, until)`.
fn run_stalled(s: &Scenario, stopped: &[u32], from: u64, until: u64) -> Stalled {
    let (xs, ranks) = initial_layout(s);
    let mut coord = Coordinator::new(s);
    let config = s.agent_config();
    let mut agents: Vec<Agent> = xs
        .iter()
        .zip(&ranks)
        .enumerate()
        .map(|(i, (&x, &r))| Agent::new(&config, i as u32, x, r))
        .collect();
    for a in &agents {
        coord.ingest(a.state()).expect("initial state");
    }
    let mut bus = Bus::new();
    let (mut wanted, mut scratch) = (Vec::new(), Vec::new());
    let (mut integral_max, mut kl_at_resume) = (0.0f64, f64::NAN);
    let steps = steps(s);
    for k in 0..steps {
        let down = (from..until).contains(&k);
        if down {
            coord.mark_stale(stopped.iter().copied());
        }
        if k == until {
            kl_at_resume = coord.observe(k).kl;
        }
        let out = coord.prepare_tick(k);
        let tick = out.tick;
        if let Some(f) = out.fields {
            bus.publish_fields(&Arc::new(f.clone())).expect("fields");
        }
        bus.publish_tick(&tick, out.sectors).expect("tick");
        for a in agents.iter_mut() {
            if down && stopped.contains(&a.id()) {
                continue;
            }
            if let Some(f) = bus.fields_after(a.fields_version()) {
                a.apply_fields(f.clone()).expect("valid fields");
            }
            a.wanted_sectors(&mut wanted);
            let entries = bus.entries(&wanted, &mut scratch);
            let st = a.step(&tick, entries).expect("step");
            coord.ingest(st).expect("state");
            integral_max = integral_max.max(a.integral().abs());
        }
    }
    Stalled {
        integral_max,
        integral_end: agents
            .iter()
            .map(|a| a.integral().abs())
            .fold(0.0, f64::max),
        kl_at_resume,
        final_kl: coord.observe(steps).kl,
        final_positions: coord.live_states().map(|st| (st.id, st.x)).collect(),
    }
}

/// Half the swarm (every other agent) stopped from t = 0.5 to t = 20.5, then 4 time units to
/// recover, with the paper's K_p = 10, K_i = 0.1 and the anti-windup bound `limit` (λ). The 50
/// frozen agents hold half the mass where it was at t = 0.5, so the others cannot take E(x_i)
/// to 0: unbounded, I_i grows through the stop (measured: to 49.2 = 0.49·w·N by t = 20.5).
fn stalled(limit: &str) -> (Scenario, Stalled) {
    let s = scenario(&[
        "control.kp=10",
        "control.ki=0.1",
        &format!("control.integral_limit={limit}"),
        "plant.t_final=24.5",
    ]);
    let stopped: Vec<u32> = (0..s.swarm.agents as u32).step_by(2).collect();
    let r = run_stalled(&s, &stopped, 500, 20_500);
    (s, r)
}

#[test]
fn the_harness_is_the_in_process_engine() {
    // no stop: the same bits as `run_inprocess`
    let s = scenario(&["control.ki=0.1", "control.delta=0.1pi", "plant.t_final=0.5"]);
    let mine = run_stalled(&s, &[], 0, 0);
    let engine = run_inprocess(&s, &mut |_| {}).expect("engine");
    let bits = |v: &[(u32, f64)]| v.iter().map(|&(i, x)| (i, x.to_bits())).collect::<Vec<_>>();
    assert_eq!(
        bits(&mine.final_positions),
        bits(&engine.summary.final_positions)
    );
    assert_eq!(mine.final_kl.to_bits(), engine.summary.final_kl.to_bits());
}

/// Anti-windup: with λ = 0.2 the integral state of every agent stays within λ·w·N = 20
/// through a stop of 20 time units that winds an unbounded integrator up to 49; the swarm
/// recovers after the stop either way.
#[test]
fn the_integral_stays_bounded_under_a_long_stop_fault() {
    let (s, r) = stalled("0.2");
    let bound = 0.2 * s.w() * s.swarm.agents as f64;
    eprintln!(
        "stop fault, λ = 0.2: |I_i| max {}, at the end {}, KL at resume {}, final KL {}",
        r.integral_max, r.integral_end, r.kl_at_resume, r.final_kl
    );
    // the bound held, and was reached: the stop really pushed the integrator against it
    assert_eq!(r.integral_max, bound, "λ·w·N = {bound}");
    assert!(r.final_kl < 0.02, "recovery: final KL {}", r.final_kl);

    // the same stop without a bound: I_i grows through it (what the clamp prevents)
    let (_, free) = stalled("inf");
    eprintln!(
        "stop fault, no bound: |I_i| max {}, final KL {}",
        free.integral_max, free.final_kl
    );
    assert!(
        free.integral_max > 2.0 * bound,
        "unbounded |I_i| max {}",
        free.integral_max
    );
}

/// The default bound λ = [`DEFAULT_INTEGRAL_LIMIT`] is never reached on the paper's integral
/// cases (K_i = 0.1, t_f = 6, both scales), so they run bit for bit as without anti-windup.
/// Prints max |I_i|/(w·N) per case (measured: count 0.28 at Δ = 0.1π, 1.13 with f̃ at
/// G = L = 0.9; mean-field 0.026 and 0.075).
#[test]
fn the_default_bound_leaves_the_papers_integral_cases_unchanged() {
    for scale in ["count", "mean-field"] {
        for case in [
            &["control.delta=0.1pi"][..],
            &["control.model_kernel.g=0.9", "control.model_kernel.l=0.9"][..],
        ] {
            let run = |limit: Option<&str>| {
                let scale = format!("swarm.scale={scale}");
                let mut sets = vec!["control.kp=10", "control.ki=0.1", &scale];
                sets.extend(limit);
                sets.extend_from_slice(case);
                let s = scenario(&sets);
                (run_stalled(&s, &[], 0, 0), s)
            };
            let (bounded, s) = run(None);
            assert_eq!(s.control.integral_limit, DEFAULT_INTEGRAL_LIMIT);
            let (free, _) = run(Some("control.integral_limit=inf"));
            let wn = s.w() * s.swarm.agents as f64;
            eprintln!(
                "{scale} {case:?}: max |I_i|/(w·N) = {:.4}, final KL {:.4}",
                free.integral_max / wn,
                free.final_kl
            );
            assert!(free.integral_max < DEFAULT_INTEGRAL_LIMIT * wn);
            let bits =
                |v: &[(u32, f64)]| v.iter().map(|&(i, x)| (i, x.to_bits())).collect::<Vec<_>>();
            assert_eq!(
                bits(&bounded.final_positions),
                bits(&free.final_positions),
                "{scale} {case:?}"
            );
        }
    }
}
