//! The coordinator's lock-step loop over any transport (DESIGN §7): agents publish x(k) ⇒ the
//! world collects them (deadline per tick; a straggler's last state is reused) ⇒ publishes the
//! fields, the sector snapshots and tick k+1 ⇒ agents step.
use crate::coordinator::Coordinator;
use crate::report::Report;
use ringswarm_proto::transport::WorldLink;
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
}

#[derive(Debug, Clone)]
pub struct Options {
    /// Per-tick deadline for the agents' states.
    pub deadline: Duration,
    /// How long to wait for every agent's initial state.
    pub startup_timeout: Duration,
    /// Set by a signal handler: finish the current tick, stop the agents, report.
    pub stop: Arc<AtomicBool>,
}

/// `collect_states` tick argument that selects the initial states (tick 0).
pub const INITIAL: u64 = u64::MAX;

/// Nearest-rank percentile of a sorted slice.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

/// Runs the scenario's ticks; reports through `emit`.
pub fn run<W: WorldLink>(
    coord: &mut Coordinator,
    link: &mut W,
    opts: &Options,
    emit: &mut dyn FnMut(Report),
) -> Result<(), RuntimeError<W::Error>> {
    let s = coord.scenario().clone();
    let n = s.swarm.agents;
    let started = Instant::now();
    let mut buf = Vec::with_capacity(n);
    // wait for every initial state in slices, so a stop request is honoured during start-up
    let mut seen = vec![false; n];
    let mut count = 0;
    while count < n
        && started.elapsed() < opts.startup_timeout
        && !opts.stop.load(Ordering::Relaxed)
    {
        let slice =
            (Instant::now() + Duration::from_millis(100)).min(started + opts.startup_timeout);
        link.collect_states(INITIAL, n - count, slice, &mut buf)
            .map_err(RuntimeError::Link)?;
        for st in buf.drain(..) {
            if coord.ingest(st).is_ok() && !seen[st.id as usize] {
                seen[st.id as usize] = true;
                count += 1;
            }
        }
    }
    let missing: Vec<u32> = (0..n as u32).filter(|&i| !seen[i as usize]).collect();
    // stopped during start-up: no error, the loop below ends at once and reports what there is
    if !missing.is_empty() && !opts.stop.load(Ordering::Relaxed) {
        return Err(RuntimeError::Startup {
            missing: missing.len(),
            expected: n,
            waited: started.elapsed(),
            first: missing.into_iter().take(10).collect(),
        });
    }
    emit(Report::Started {
        startup_s: started.elapsed().as_secs_f64(),
    });
    let steps = (s.plant.t_final / s.plant.dt).round() as u64;
    let every = ((0.1 / s.plant.dt).round() as u64).max(1);
    let free = s.runtime.sync == ringswarm_proto::scenario::SyncMode::Free;
    // free mode: the world ticks on its own timer at runtime.rate_hz (scenario time advances
    // dt per period: a time scale of dt·rate against the wall clock)
    let mut pacer = ringswarm_proto::clock::Pacer::new(s.runtime.rate_hz);
    let run_started = Instant::now();
    let mut tick_ms = Vec::with_capacity(steps as usize);
    let mut mass_err_max = 0;
    let mut stale = 0u64;
    let mut k = 0;
    let mut complete = true;
    while k < steps {
        if opts.stop.load(Ordering::Relaxed) {
            complete = false;
            break;
        }
        if k % every == 0 {
            emit(obs(coord.observe(k)));
        }
        if free {
            pacer.wait();
            // drain whatever states arrived, of any tick
            link.collect_states(
                ringswarm_proto::msg::ANY_TICK,
                usize::MAX,
                Instant::now(),
                &mut buf,
            )
            .map_err(RuntimeError::Link)?;
            for st in buf.drain(..) {
                let _ = coord.ingest(st);
            }
        }
        let t0 = Instant::now();
        let out = coord.prepare_tick(k);
        let mut tick = out.tick;
        if let Some(f) = out.fields {
            link.publish_fields(&Arc::new(f.clone()))
                .map_err(RuntimeError::Link)?;
        }
        tick.sent_ns = ringswarm_proto::msg::now_ns();
        link.publish_tick(&tick, out.sectors)
            .map_err(RuntimeError::Link)?;
        let expect = tick.n_live as usize;
        if free {
            mass_err_max = mass_err_max.max(coord.mass_error());
            tick_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            k += 1;
            continue;
        }
        link.collect_states(k, expect, t0 + opts.deadline, &mut buf)
            .map_err(RuntimeError::Link)?;
        let mut answered = 0;
        for st in buf.drain(..) {
            if st.tick == k + 1 && coord.ingest(st).is_ok() {
                answered += 1;
            }
        }
        stale += expect.saturating_sub(answered) as u64;
        mass_err_max = mass_err_max.max(coord.mass_error());
        tick_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        k += 1;
    }
    if complete {
        emit(obs(coord.observe(k)));
    }
    // ask the agents to stop
    let out = coord.prepare_tick(k);
    let mut tick = out.tick;
    tick.stop = 1;
    let sectors: Vec<Vec<_>> = out.sectors.to_vec();
    link.publish_tick(&tick, &sectors)
        .map_err(RuntimeError::Link)?;
    tick_ms.sort_by(f64::total_cmp);
    emit(Report::Final {
        complete,
        ticks: k,
        wall_s: run_started.elapsed().as_secs_f64(),
        tick_ms_p50: percentile(&tick_ms, 0.5),
        tick_ms_p99: percentile(&tick_ms, 0.99),
        tick_ms_max: tick_ms.last().copied().unwrap_or(0.0),
        mass_err_max,
        stale,
        final_positions: coord.live_states().map(|st| (st.id, st.x)).collect(),
        rho: coord.density(),
        rho_d: coord
            .mission_state()
            .map(|m| m.rho_d.clone())
            .unwrap_or_default(),
    });
    Ok(())
}

fn obs(o: crate::coordinator::Observation) -> Report {
    Report::Obs {
        tick: o.tick,
        t: o.t,
        kl: o.kl,
        min_gap: o.min_gap,
        mass_err: o.mass_err,
        n_live: o.n_live,
    }
}
