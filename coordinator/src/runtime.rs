//! The coordinator's loop over any transport (ARCHITECTURE.md: timing, faults): agents publish x(k) ⇒ the world
//! collects them (deadline per tick) ⇒ publishes the fields, the sector snapshots and tick k+1
//! ⇒ agents step.
//!
//! Faults (ARCHITECTURE.md: faults) are handled here and in [`crate::liveness`], transport-agnostically:
//! - an agent missing at the deadline is checked through the transport's liveness: a dead one
//!   leaves N_live (ρ^d is rescaled from the next tick) and its resources are cleaned; a live
//!   one (e.g. SIGSTOPped) becomes a *straggler*: its last state is reused and the lock-step no
//!   longer waits for it, until it answers a tick again;
//! - a (re)joining agent ([`ringswarm_proto::msg::flags::JOINING`]) becomes live on its first
//!   sample;
//! - a restarted coordinator ([`Options::resume`]) rebuilds from the agents' latest samples
//!   and continues at their newest tick.
use crate::coordinator::Coordinator;
use crate::liveness::{check_liveness, dead_among, event, ingest, remove_dead, Faults};
use crate::report::{AgentEvent, CoordinatorTiming, Report};
use ringswarm_proto::msg::{AgentState, ANY_TICK};
use ringswarm_rt::stats::DurationHist;
use ringswarm_transport::seam::WorldLink;
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError<E: std::error::Error + 'static> {
    #[error("transport: {0}")]
    Link(#[source] E),
    #[error("start-up: {missing} of {expected} agents had not published their initial state after {waited:.1?} (first missing ids: {first:?})")]
    Startup {
        missing: usize,
        expected: usize,
        waited: Duration,
        first: Vec<u32>,
    },
    #[error("resume: no agent published a state within {0:.1?}; nothing to resume from")]
    NothingToResume(Duration),
}

#[derive(Debug, Clone)]
pub struct Options {
    /// Per-tick deadline for the agents' states.
    pub deadline: Duration,
    /// How long to wait for every agent's initial state.
    pub startup_timeout: Duration,
    /// Set by a signal handler: finish the current tick, stop the agents, report.
    pub stop: Arc<AtomicBool>,
    /// Ticks before which the loop reports [`Report::Mark`] and calls the mark hook (the
    /// launcher injects its faults there).
    pub marks: BTreeSet<u64>,
    /// A restarted coordinator: wait for whichever agents are alive, continue at their tick.
    pub resume: bool,
    /// Agents that start later (`swarm.late_join`): not waited for at start-up.
    pub late: BTreeSet<u32>,
}

/// `collect_states` tick argument that selects the initial states (tick 0).
pub const INITIAL: u64 = u64::MAX;

/// At a deadline, more than this fraction of the expected agents missing (all alive) means
/// the machine is slow, not that they straggle: the tick waits one more deadline (at most
/// [`SLOW_ROUNDS`] times) before marking anyone.
const SLOW_FRACTION: f64 = 0.25;
const SLOW_ROUNDS: u32 = 10;

/// Runs the scenario's ticks; reports through `emit`; `mark(tick, t)` is called at each of
/// [`Options::marks`] after its `Mark` report (it may block while faults are injected).
pub fn run<W: WorldLink>(
    coord: &mut Coordinator,
    link: &mut W,
    opts: &Options,
    emit: &mut dyn FnMut(Report),
    mark: &mut dyn FnMut(u64, f64),
) -> Result<(), RuntimeError<W::Error>> {
    let s = coord.scenario().clone();
    let dt = s.plant.dt;
    let started = Instant::now();
    let mut buf = Vec::with_capacity(s.swarm.agents);
    let k0 = startup(coord, link, opts, &mut buf, emit)?;
    emit(Report::Started {
        startup_s: started.elapsed().as_secs_f64(),
    });
    let steps = (s.plant.t_final / dt).round() as u64;
    let every = ((0.1 / dt).round() as u64).max(1);
    let free = s.runtime.sync == ringswarm_proto::scenario::SyncMode::Free;
    // free mode: the world ticks on its own timer at runtime.rate_hz (scenario time advances
    // dt per period: a time scale of dt·rate against the wall clock)
    let mut pacer = ringswarm_rt::clock::Pacer::new(s.runtime.rate_hz);
    let run_started = Instant::now();
    let mut tick_ms = DurationHist::with_digits(3);
    let mut mass_err_max = 0;
    let mut faults = Faults {
        stragglers: BTreeSet::new(),
        stale: 0,
        dead: 0,
    };
    let mut answered = vec![false; s.swarm.agents];
    let (mut t_prepare, mut t_publish, mut t_collect) = (
        DurationHist::new(),
        DurationHist::new(),
        DurationHist::new(),
    );
    let cpu0 = ringswarm_rt::stats::process_cpu();
    let mut k = k0;
    let mut complete = true;
    while k < steps {
        if opts.stop.load(Ordering::Relaxed) {
            complete = false;
            break;
        }
        if k % every == 0 {
            if k > k0 || !opts.resume {
                emit(obs(coord.observe(k)));
                emit(crate::monitor::positions(coord, k));
            }
            // stragglers that died meanwhile, and (free mode) anyone who died
            check_liveness(coord, link, k, free, &mut faults, emit)?;
        }
        if opts.marks.contains(&k) {
            emit(Report::Mark {
                tick: k,
                t: k as f64 * dt,
            });
            mark(k, k as f64 * dt);
        }
        if free {
            pacer.wait();
            // drain whatever states arrived, of any tick
            link.collect_states(ANY_TICK, usize::MAX, Instant::now(), &mut buf)
                .map_err(RuntimeError::Link)?;
            for st in buf.drain(..) {
                ingest(coord, st, k, emit);
            }
        }
        // whoever straggles is perceived with their last state: say so in the entries
        coord.mark_stale(faults.stragglers.iter().copied());
        let t0 = Instant::now();
        let out = coord.prepare_tick(k);
        let t1 = Instant::now();
        let mut tick = out.tick;
        if let Some(f) = out.fields {
            link.publish_fields(&Arc::new(f.clone()))
                .map_err(RuntimeError::Link)?;
        }
        tick.sent_ns = ringswarm_proto::msg::now_ns();
        link.publish_tick(&tick, out.sectors)
            .map_err(RuntimeError::Link)?;
        let t2 = Instant::now();
        t_prepare.record(t1 - t0);
        t_publish.record(t2 - t1);
        if free {
            mass_err_max = mass_err_max.max(coord.record_mass_error());
            tick_ms.record(t0.elapsed());
            k += 1;
            continue;
        }
        // the first tick of a run pays the lazy connection set-up: give it the start-up time
        let deadline = if k == k0 {
            opts.startup_timeout
        } else {
            opts.deadline
        };
        collect_tick(
            coord,
            link,
            k,
            deadline,
            &mut answered,
            &mut faults,
            &mut buf,
            emit,
        )?;
        t_collect.record(t2.elapsed());
        mass_err_max = mass_err_max.max(coord.record_mass_error());
        tick_ms.record(t0.elapsed());
        k += 1;
    }
    if complete {
        emit(obs(coord.observe(k)));
        emit(crate::monitor::positions(coord, k));
    }
    // ask the agents to stop
    let out = coord.prepare_tick(k);
    let mut tick = out.tick;
    tick.stop = 1;
    let sectors: Vec<Vec<_>> = out.sectors.to_vec();
    link.publish_tick(&tick, &sectors)
        .map_err(RuntimeError::Link)?;
    let tick = tick_ms.summary();
    emit(Report::Final {
        complete,
        ticks: k,
        wall_s: run_started.elapsed().as_secs_f64(),
        tick_ms_p50: tick.p50_us / 1e3,
        tick_ms_p99: tick.p99_us / 1e3,
        tick_ms_max: tick.max_us / 1e3,
        mass_err_max,
        stale: faults.stale,
        final_positions: coord.live_states().map(|st| (st.id, st.x)).collect(),
        rho: coord.density(),
        rho_d: coord
            .mission_state()
            .map(|m| m.rho_d.clone())
            .unwrap_or_default(),
        late_ticks: if free { pacer.late() } else { 0 },
        timing: Some(CoordinatorTiming {
            prepare: t_prepare.summary(),
            publish: t_publish.summary(),
            collect: t_collect.summary(),
            cpu_s: ringswarm_rt::stats::process_cpu()
                .saturating_sub(cpu0)
                .as_secs_f64(),
        }),
    });
    Ok(())
}

/// Waits for the initial states and returns the first tick to run. A fresh run waits for every
/// agent but the late joiners; a resumed one for the agents whose processes are alive, and
/// continues at the newest tick among their states.
fn startup<W: WorldLink>(
    coord: &mut Coordinator,
    link: &mut W,
    opts: &Options,
    buf: &mut Vec<AgentState>,
    emit: &mut dyn FnMut(Report),
) -> Result<u64, RuntimeError<W::Error>> {
    let n = coord.scenario().swarm.agents;
    let started = Instant::now();
    let expected: BTreeSet<u32> = if opts.resume {
        match link.agent_liveness().map_err(RuntimeError::Link)? {
            Some(l) => l.alive.into_iter().filter(|&i| (i as usize) < n).collect(),
            None => (0..n as u32).collect(),
        }
    } else {
        (0..n as u32).filter(|i| !opts.late.contains(i)).collect()
    };
    let tick = if opts.resume { ANY_TICK } else { INITIAL };
    let mut seen = BTreeSet::new();
    let mut newest = 0;
    // in slices, so a stop request is honoured during start-up
    while seen.len() < expected.len()
        && started.elapsed() < opts.startup_timeout
        && !opts.stop.load(Ordering::Relaxed)
    {
        let slice =
            (Instant::now() + Duration::from_millis(100)).min(started + opts.startup_timeout);
        link.collect_states(tick, expected.len() - seen.len(), slice, buf)
            .map_err(RuntimeError::Link)?;
        for st in buf.drain(..) {
            if coord.ingest(st).is_ok() {
                newest = newest.max(st.tick);
                seen.insert(st.id);
            }
        }
    }
    if opts.resume {
        if seen.is_empty() && !opts.stop.load(Ordering::Relaxed) {
            return Err(RuntimeError::NothingToResume(started.elapsed()));
        }
        emit(Report::Resumed {
            tick: newest,
            t: newest as f64 * coord.scenario().plant.dt,
            agents: seen.len(),
        });
        return Ok(newest);
    }
    let missing: Vec<u32> = expected.difference(&seen).copied().collect();
    // stopped during start-up: no error, the loop ends at once and reports what there is
    if !missing.is_empty() && !opts.stop.load(Ordering::Relaxed) {
        return Err(RuntimeError::Startup {
            missing: missing.len(),
            expected: expected.len(),
            waited: started.elapsed(),
            first: missing.into_iter().take(10).collect(),
        });
    }
    Ok(0)
}

/// Lock-step: collects the answers to tick `k` from every live agent that is not a straggler,
/// until the deadline; then sorts the missing ones into dead and stragglers.
#[allow(clippy::too_many_arguments)]
fn collect_tick<W: WorldLink>(
    coord: &mut Coordinator,
    link: &mut W,
    k: u64,
    deadline: Duration,
    answered: &mut [bool],
    faults: &mut Faults,
    buf: &mut Vec<AgentState>,
    emit: &mut dyn FnMut(Report),
) -> Result<(), RuntimeError<W::Error>> {
    let expected: Vec<u32> = coord
        .live_states()
        .map(|st| st.id)
        .filter(|id| !faults.stragglers.contains(id))
        .collect();
    // nobody to wait for but stragglers: wait (one deadline) for any of them, so scenario time
    // keeps the deadline's pace instead of racing
    let only_stragglers = expected.is_empty() && !faults.stragglers.is_empty();
    answered.iter_mut().for_each(|a| *a = false);
    let mut got = 0usize;
    let mut rejoined = Vec::new();
    let mut rounds = 0;
    loop {
        let until = Instant::now() + deadline;
        while got < expected.len() || (only_stragglers && rejoined.is_empty()) {
            link.collect_states(k, (expected.len() - got).max(1), until, buf)
                .map_err(RuntimeError::Link)?;
            for st in buf.drain(..) {
                let id = st.id as usize;
                if !ingest(coord, st, k, emit) || st.tick != k + 1 || id >= answered.len() {
                    continue;
                }
                if !std::mem::replace(&mut answered[id], true) {
                    if faults.stragglers.remove(&st.id) {
                        rejoined.push(st.id);
                    } else {
                        got += 1;
                    }
                }
            }
            if Instant::now() >= until {
                break;
            }
        }
        if got >= expected.len() {
            break;
        }
        let missing: Vec<u32> = expected
            .iter()
            .copied()
            .filter(|&i| !answered[i as usize])
            .collect();
        let (dead, restarted) = dead_among(link, &missing)?;
        let slow = (missing.len() - dead.len()) as f64 > SLOW_FRACTION * expected.len() as f64;
        rounds += 1;
        if slow && dead.is_empty() && rounds < SLOW_ROUNDS {
            tracing::warn!(
                tick = k,
                "{} of {} agents late after {deadline:?}: waiting once more",
                missing.len(),
                expected.len()
            );
            continue;
        }
        let (restarts, stragglers): (Vec<u32>, Vec<u32>) = missing
            .iter()
            .copied()
            .filter(|i| dead.binary_search(i).is_err())
            .partition(|i| restarted.binary_search(i).is_ok());
        remove_dead(coord, link, &dead, k, faults, emit)?;
        for (kind, ids) in [
            (AgentEvent::Straggler, stragglers),
            (AgentEvent::Restarted, restarts),
        ] {
            if !ids.is_empty() {
                faults.stragglers.extend(&ids);
                emit(event(coord, kind, ids, k));
            }
        }
        if !restarted.is_empty() {
            // the old processes' ports
            link.cleanup_dead().map_err(RuntimeError::Link)?;
        }
        break;
    }
    if !rejoined.is_empty() {
        emit(event(coord, AgentEvent::Rejoined, rejoined, k));
    }
    let answers = answered.iter().filter(|&&a| a).count() as u64;
    faults.stale += (coord.n_live() as u64).saturating_sub(answers);
    Ok(())
}

fn obs(o: crate::coordinator::Observation) -> Report {
    Report::Obs {
        tick: o.tick,
        t: o.t,
        kl: o.kl,
        min_gap: o.min_gap,
        mass_err: o.mass_err,
        mass_err_window: o.mass_err_window,
        n_live: o.n_live,
        l2: o.l2,
        w1: o.w1,
    }
}
