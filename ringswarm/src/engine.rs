//! `--engine inprocess`: the coordinator and every agent in one process over the in-memory
//! [`Bus`], in lock-step (ARCHITECTURE.md, "Timing"). Deterministic (agents step in parallel on the cores,
//! each from the same shared snapshot, with the same bits as one thread); the oracle for the
//! multi-process runtime.
mod parallel;

use crate::plot::spacetime::Frame;
use crate::reference;
use crate::report::{Percentiles, Progress, RunRecord, Summary};
use anyhow::{Context, Result};
use ringswarm_agent::plant::Actuation;
use ringswarm_agent::Agent;
use ringswarm_coordinator::coordinator::Observation;
use ringswarm_coordinator::mission::Mission;
use ringswarm_coordinator::monitor::exact_counts;
use ringswarm_coordinator::Coordinator;
use ringswarm_model::metrics;
use ringswarm_proto::msg::AgentState;
use ringswarm_proto::scenario::{ControllerKind, MassCoordinate, Scenario};
use ringswarm_transport::bus::Bus;
use ringswarm_transport::seam::WorldLink;
use std::sync::Arc;
use std::time::Instant;

/// Number of lock-step ticks of a run: round(t_final / dt).
pub fn steps(s: &Scenario) -> u64 {
    (s.plant.t_final / s.plant.dt).round() as u64
}

/// Ticks between monitor samples: 0.1 time units.
pub fn record_every(s: &Scenario) -> u64 {
    ((0.1 / s.plant.dt).round() as u64).max(1)
}

/// Initial layout and launch ranks (mass coordinate from the initial cut).
pub fn initial_layout(s: &Scenario) -> (Vec<f64>, Vec<i64>) {
    let xs = s.initial_positions();
    let x_c = Mission::new(s).cut(0.0);
    let ranks = exact_counts(&xs, x_c);
    (xs, ranks)
}

/// Runs a scenario in-process with whichever controller it names.
pub fn run_inprocess(s: &Scenario, progress: &mut dyn FnMut(Progress)) -> Result<RunRecord> {
    match s.control.controller {
        ControllerKind::Local => run_local(s, progress),
        ControllerKind::PaperGrid => reference::run_paper_grid(s, progress),
    }
}

/// The threads that step the agents of `s` in-process: the local law's `parallel::Stepper`
/// (cores, but ≥ 256 agents each); the paper-grid reference runs on the calling thread.
pub fn worker_threads(s: &Scenario) -> usize {
    match s.control.controller {
        ControllerKind::Local => parallel::Stepper::new(s.swarm.agents).threads(),
        ControllerKind::PaperGrid => 1,
    }
}

fn run_local(s: &Scenario, progress: &mut dyn FnMut(Progress)) -> Result<RunRecord> {
    run_local_on(s, progress, parallel::Stepper::new(s.swarm.agents), None)
}

/// What a traced run hands its observer after every tick k: the agents after their step (each
/// [`Agent::x`] is x(k+1), its [`Agent::last_motion`] the step's world velocity and command).
pub type TickObserver<'a> = &'a mut dyn FnMut(u64, &[Agent]);

/// [`run_inprocess`] of the local law, handing `observe` every agent after every tick (the
/// per-tick record a test checks the plant against; the paper-grid reference has no agents).
pub fn run_inprocess_traced(s: &Scenario, observe: TickObserver<'_>) -> Result<RunRecord> {
    anyhow::ensure!(
        s.control.controller == ControllerKind::Local,
        "a traced run needs control.controller = local"
    );
    run_local_on(
        s,
        &mut |_| {},
        parallel::Stepper::new(s.swarm.agents),
        Some(observe),
    )
}

fn run_local_on(
    s: &Scenario,
    progress: &mut dyn FnMut(Progress),
    mut stepper: parallel::Stepper,
    mut observe: Option<TickObserver<'_>>,
) -> Result<RunRecord> {
    let started = Instant::now();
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
        coord.ingest(a.state()).context("initial state")?;
    }
    let mut bus = Bus::new();
    let steps = steps(s);
    let every = record_every(s);
    let mut series = Vec::new();
    let mut tick_ms = ringswarm_rt::stats::DurationHist::with_digits(3);
    let mut states = Vec::with_capacity(agents.len());
    let mut mass_err_max = 0i64;
    let mut frames = Vec::new();
    let frame = |c: &Coordinator, k: u64| Frame {
        t: k as f64 * s.plant.dt,
        xs: c.positions(),
    };
    for k in 0..steps {
        if k % every == 0 {
            record(&mut coord, k, s, &mut series, progress);
            frames.push(frame(&coord, k));
        }
        let t0 = Instant::now();
        let out = coord.prepare_tick(k);
        let tick = out.tick;
        if let Some(f) = out.fields {
            bus.publish_fields(&Arc::new(f.clone()))?;
        }
        bus.publish_tick(&tick, out.sectors)?;
        stepper.step(&mut agents, &bus, &tick, &mut states)?;
        if let Some(o) = observe.as_mut() {
            o(k, &agents);
        }
        for st in states.drain(..) {
            coord.ingest(st).context("agent state")?;
        }
        mass_err_max = mass_err_max.max(coord.record_mass_error());
        tick_ms.record(t0.elapsed());
    }
    record(&mut coord, steps, s, &mut series, progress);
    frames.push(frame(&coord, steps));
    let (entries, neighbours, ticks) = agents.iter().fold((0u64, 0u64, 0u64), |acc, a| {
        let st = a.stats();
        (
            acc.0 + st.entries_read,
            acc.1 + st.neighbours,
            acc.2 + st.ticks,
        )
    });
    let per = |v: u64| {
        if ticks > 0 {
            v as f64 / ticks as f64
        } else {
            0.0
        }
    };
    let rho = coord.density();
    let rho_d = coord
        .mission_state()
        .map(|m| m.rho_d.clone())
        .unwrap_or_default();
    let final_positions = coord.live_states().map(|st| (st.id, st.x)).collect();
    let mut rec = finish(
        s,
        "inprocess",
        series,
        final_positions,
        steps,
        started.elapsed().as_secs_f64(),
        Percentiles::ms(&tick_ms),
        (per(entries), per(neighbours)),
        rho,
        rho_d,
    );
    rec.summary.mass_coord_error_max = rec.summary.mass_coord_error_max.max(mass_err_max);
    rec.summary.entries_rejected = agents.iter().map(|a| a.stats().entries_rejected).sum();
    rec.summary.fields_behind = agents.iter().map(|a| a.stats().fields_behind).sum();
    set_actuation(
        &mut rec.summary,
        agents
            .iter()
            .map(Agent::actuation)
            .fold(Default::default(), Actuation::merge),
    );
    rec.frames = frames;
    Ok(rec)
}

/// `max_command` and `saturated_fraction` of a summary from the bodies' actuation.
pub fn set_actuation(summary: &mut Summary, a: Actuation) {
    summary.max_command = a.max_command;
    summary.saturated_fraction = a.saturated_fraction();
}

/// The KDE of `positions` ((id, x) of the live agents; the others are not live) and the target
/// on the grid at tick `k`, as the coordinator reports them: what a record read back from a
/// run's files (or rebuilt after a lost coordinator) carries as `rho` and `rho_d`.
pub fn density_of(s: &Scenario, positions: &[(u32, f64)], k: u64) -> (Vec<f64>, Vec<f64>) {
    let mut c = Coordinator::new(s);
    let mut have = vec![false; s.swarm.agents];
    for &(id, x) in positions {
        let st = AgentState {
            id,
            x,
            ..AgentState::default()
        };
        if c.ingest(st).is_ok() {
            if let Some(h) = have.get_mut(id as usize) {
                *h = true;
            }
        }
    }
    for (id, h) in have.iter().enumerate() {
        if !h {
            c.set_live(id as u32, false);
        }
    }
    c.observe(k);
    let rho_d = c
        .mission_state()
        .map(|m| m.rho_d.clone())
        .unwrap_or_default();
    (c.density(), rho_d)
}

pub(crate) fn record(
    coord: &mut Coordinator,
    k: u64,
    s: &Scenario,
    series: &mut Vec<Observation>,
    progress: &mut dyn FnMut(Progress),
) {
    let obs = coord.observe(k);
    progress(Progress {
        t: obs.t,
        t_final: s.plant.t_final,
        kl: obs.kl,
        n_live: obs.n_live,
    });
    series.push(obs);
}

/// The run's record from what an engine measured: the monitor's series, the final positions,
/// the tick count and timing, the sensing counts (entries read and neighbours kept per agent
/// and tick) and the final density against the target. Shared by the in-process engine and
/// the CLI's processes engine, so both report alike.
#[allow(clippy::too_many_arguments)]
pub fn finish(
    s: &Scenario,
    engine: &str,
    series: Vec<Observation>,
    final_positions: Vec<(u32, f64)>,
    ticks: u64,
    wall_s: f64,
    tick_ms: Percentiles,
    (samples, neighbours): (f64, f64),
    rho: Vec<f64>,
    rho_d: Vec<f64>,
) -> RunRecord {
    let last = series.last().copied();
    let kl: Vec<[f64; 2]> = series.iter().map(|o| [o.t, o.kl]).collect();
    let local = s.control.controller == ControllerKind::Local
        && s.control.mass_coordinate == MassCoordinate::Relay;
    RunRecord {
        summary: Summary {
            scenario: s.name.clone(),
            engine: engine.to_string(),
            sync: s.runtime.sync.to_string(),
            agents: s.swarm.agents,
            agents_live: last.map_or(0, |o| o.n_live),
            controller: s.control.controller.to_string(),
            scale: s.swarm.scale.to_string(),
            model_kernel: s.model_kernel(),
            mass_coordinate: s.control.mass_coordinate.to_string(),
            local,
            final_kl: last.map_or(f64::NAN, |o| o.kl),
            kl: kl.clone(),
            final_l2: last.map_or(f64::NAN, |o| o.l2),
            l2: series.iter().map(|o| [o.t, o.l2]).collect(),
            final_w1: last.map_or(f64::NAN, |o| o.w1),
            w1: series.iter().map(|o| [o.t, o.w1]).collect(),
            settling_time: metrics::settling_time(&kl),
            peak_kl_after_disturbance: (s.disturbance.amplitude != 0.0)
                .then(|| metrics::peak_after(&kl, s.disturbance.t_on))
                .flatten(),
            final_positions,
            ticks,
            wall_s,
            tick_ms,
            samples_received_per_agent_tick: samples,
            neighbours_per_agent_tick: neighbours,
            mass_coord_error_max: series.iter().map(|o| o.mass_err).max().unwrap_or(0),
            min_gap_min: series
                .iter()
                .map(|o| o.min_gap)
                .fold(f64::INFINITY, f64::min),
            max_command: 0.0,
            saturated_fraction: 0.0,
            faults: Vec::new(),
            complete: true,
            note: None,
            fields_rejected: 0,
            params_rejected: 0,
            run_id: String::new(),
            startup_s: 0.0,
            world_sched: None,
            shutdown_s: 0.0,
            stale_agent_ticks: 0,
            free: None,
            resources: None,
            timing: None,
            remote_agents: None,
            entries_rejected: 0,
            fields_behind: 0,
            sectors_missing: 0,
            agents_shared_tables: 0,
            params: s.clone(),
        },
        timeseries: series,
        rho,
        rho_d,
        frames: Vec::new(),
        error: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringswarm_model::ring::evenly_spaced;

    fn run_with(sets: &[&str]) -> RunRecord {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let s = Scenario::from_sources(None, &sets).expect("scenario");
        run_inprocess(&s, &mut |_| {}).expect("run")
    }

    #[test]
    fn a_saturated_agent_never_moves_faster_than_v_max() {
        // one agent (no interaction, no disturbance: the world velocity is 0) far from the
        // target's centre, where the law demands more than v_max
        let r = run_with(&[
            "swarm.agents=1",
            "swarm.initial=file",
            "swarm.positions=[2.5]",
            "plant.t_final=2",
            "plant.v_max=0.3",
        ]);
        let xs: Vec<f64> = r.frames.iter().map(|f| f.xs[0]).collect();
        let mut fastest = 0.0f64;
        for w in xs.windows(2) {
            fastest = fastest.max(ringswarm_model::ring::wrap(w[1] - w[0]).abs() / 0.1);
        }
        assert!(fastest <= 0.3 + 1e-12, "{fastest}");
        // and it did move at the limit: the law asked for more
        assert!(fastest > 0.299, "{fastest}");
    }

    #[test]
    fn a_second_order_plant_approaches_the_kinematic_one_as_tau_shrinks() {
        let base = ["swarm.agents=40", "plant.t_final=1"];
        let kin = run_with(&base).summary.final_positions;
        let gap = |tau: &str| {
            let mut sets = base.to_vec();
            let tau = format!("plant.tau={tau}");
            sets.extend(["plant.model=second-order", tau.as_str()]);
            let lag = run_with(&sets).summary.final_positions;
            kin.iter()
                .zip(&lag)
                .map(|(a, b)| ringswarm_model::ring::wrap(a.1 - b.1).abs())
                .fold(0.0, f64::max)
        };
        let (slow, fast, instant) = (gap("0.05"), gap("0.005"), gap("1e-9"));
        assert!(fast < slow / 3.0, "τ = 0.05: {slow:e}, τ = 0.005: {fast:e}");
        assert!(instant < 1e-12, "τ = 1e-9: {instant:e}");
    }

    #[test]
    fn noisy_runs_are_the_seeds() {
        let noisy = |seed: &str| {
            run_with(&[
                "swarm.agents=30",
                "plant.t_final=0.5",
                "plant.actuation_noise=0.2",
                "plant.sensing_noise=0.01",
                seed,
            ])
            .summary
            .final_positions
        };
        let a = noisy("runtime.seed=1");
        assert_eq!(a, noisy("runtime.seed=1"));
        assert_ne!(a, noisy("runtime.seed=2"));
        let quiet = run_with(&["swarm.agents=30", "plant.t_final=0.5"])
            .summary
            .final_positions;
        assert_ne!(a, quiet);
    }

    #[test]
    fn a_run_reports_the_fields_metrics() {
        let sets: Vec<String> = [
            "swarm.agents=60",
            "plant.t_final=4",
            "disturbance.amplitude=1.5",
            "disturbance.t_on=2",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let s = Scenario::from_sources(None, &sets).expect("scenario");
        let r = run_inprocess(&s, &mut |_| {}).expect("run").summary;
        let (l2, w1) = (&r.l2, &r.w1);
        assert_eq!(l2.len(), r.kl.len());
        assert_eq!(w1.len(), r.kl.len());
        // the swarm converges: both distances fall from the even start
        assert!(l2[0][1] > 5.0 * l2[19][1], "{l2:?}");
        assert!(w1[0][1] > 5.0 * w1[19][1], "{w1:?}");
        assert_eq!(r.final_l2, l2[l2.len() - 1][1]);
        assert_eq!(r.final_w1, w1[w1.len() - 1][1]);
        // the disturbance's step shows in the peak, which is at least KL at the switch-on
        let peak = r.peak_kl_after_disturbance.expect("a disturbance is on");
        let at_on =
            r.kl.iter()
                .find(|p| (p[0] - 2.0).abs() < 1e-9)
                .expect("t = 2")[1];
        assert!(peak > at_on && peak >= r.final_kl, "{peak} vs {at_on}");
        let ts = r.settling_time.expect("settles");
        assert!((0.0..=4.0).contains(&ts), "{ts}");
    }

    #[test]
    fn parallel_steps_give_the_bits_of_one_thread() {
        // K_p = 100 crowds the agents (overtaking, wrapped sector sets, uneven chunks)
        let s = Scenario::from_sources(
            None,
            &[
                "swarm.agents=700".into(),
                "control.kp=100".into(),
                "control.delta=0.1pi".into(),
                "runtime.sectors=8".into(),
                "plant.t_final=0.15".into(),
            ],
        )
        .expect("test scenario");
        let one = run_local_on(&s, &mut |_| {}, parallel::Stepper::with_threads(1), None)
            .expect("one thread");
        let three = run_local_on(&s, &mut |_| {}, parallel::Stepper::with_threads(3), None)
            .expect("three threads");
        assert_eq!(one.summary.ticks, 150);
        let bits = |r: &RunRecord| -> Vec<(u32, u64)> {
            r.summary
                .final_positions
                .iter()
                .map(|&(id, x)| (id, x.to_bits()))
                .collect()
        };
        assert_eq!(bits(&one), bits(&three));
        assert_eq!(
            one.summary.neighbours_per_agent_tick,
            three.summary.neighbours_per_agent_tick
        );
        // and the agents did move
        let start = evenly_spaced(700);
        assert!(one
            .summary
            .final_positions
            .iter()
            .any(|&(id, x)| (x - start[id as usize]).abs() > 1e-3));
    }

    #[test]
    fn the_sector_count_changes_what_is_read_not_the_run() {
        let run = |sectors: &str| {
            let s = Scenario::from_sources(
                None,
                &[
                    "swarm.agents=200".into(),
                    "control.delta=0.1pi".into(),
                    "plant.t_final=0.15".into(),
                    format!("runtime.sectors={sectors}"),
                ],
            )
            .expect("test scenario");
            run_inprocess(&s, &mut |_| {}).expect("run")
        };
        let (one, eight) = (run("1"), run("8"));
        // the same neighbours, summed in another order: equal up to rounding
        assert_eq!(
            one.summary.neighbours_per_agent_tick,
            eight.summary.neighbours_per_agent_tick
        );
        let gap = one
            .summary
            .final_positions
            .iter()
            .zip(&eight.summary.final_positions)
            .map(|(a, b)| {
                assert_eq!(a.0, b.0);
                (a.1 - b.1).abs()
            })
            .fold(0.0, f64::max);
        assert!(gap < 1e-9, "{gap}");
        // one sector holds everyone; the three of eight an arc touches, far fewer
        assert_eq!(one.summary.samples_received_per_agent_tick, 200.0);
        assert!(
            eight.summary.samples_received_per_agent_tick < 0.8 * 200.0,
            "{}",
            eight.summary.samples_received_per_agent_tick
        );
    }

    #[test]
    fn worker_threads_are_the_ones_the_stepper_uses() {
        let at = |n: usize, c: &str| {
            Scenario::from_sources(
                None,
                &[
                    format!("swarm.agents={n}"),
                    format!("control.controller={c}"),
                ],
            )
            .expect("scenario")
        };
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(worker_threads(&at(10_000, "local")), cores.min(39));
        assert_eq!(worker_threads(&at(100, "local")), 1);
        assert_eq!(worker_threads(&at(10_000, "paper-grid")), 1);
    }
}
