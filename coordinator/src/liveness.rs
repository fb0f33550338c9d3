//! Who is live (ARCHITECTURE.md, "Faults and recovery"): an agent missing at a deadline is dead (its iceoryx2 node is
//! gone: it leaves N_live and its ports are cleaned), restarted (a new process for the same id
//! is alive) or a straggler (alive but silent, e.g. SIGSTOPped: its last state is reused); a
//! (re)joining agent is live from its first sample. Transport-agnostic: liveness comes from
//! [`WorldLink::agent_liveness`].
use crate::coordinator::{Coordinator, Ingested};
use crate::report::{AgentEvent, Report};
use crate::runtime::RuntimeError;
use ringswarm_proto::msg::AgentState;
use ringswarm_transport::seam::WorldLink;
use std::collections::BTreeSet;

/// Bookkeeping of one run: who straggles, what was counted.
pub(crate) struct Faults {
    pub(crate) stragglers: BTreeSet<u32>,
    pub(crate) stale: u64,
    pub(crate) dead: u64,
}

/// Ingests one sample; reports an agent that joined.
pub(crate) fn ingest(
    coord: &mut Coordinator,
    st: AgentState,
    k: u64,
    emit: &mut dyn FnMut(Report),
) -> bool {
    match coord.ingest(st) {
        Ok(Ingested::Joined) => {
            emit(event(coord, AgentEvent::Joined, vec![st.id], k));
            true
        }
        Ok(Ingested::Updated) => true,
        Ok(Ingested::Ignored) => false,
        Err(e) => {
            tracing::warn!("{e}");
            false
        }
    }
}

/// (dead, restarted) ids, each sorted.
pub(crate) type Verdict = (Vec<u32>, Vec<u32>);

/// Of `ids`, those whose process is dead, and those that run in a new process (restarted).
pub(crate) fn dead_among<W: WorldLink>(
    link: &mut W,
    ids: &[u32],
) -> Result<Verdict, RuntimeError<W::Error>> {
    if ids.is_empty() {
        return Ok((Vec::new(), Vec::new()));
    }
    let Some(l) = link.agent_liveness().map_err(RuntimeError::Link)? else {
        return Ok((Vec::new(), Vec::new()));
    };
    let mut dead: Vec<u32> = ids.iter().copied().filter(|&i| !l.is_alive(i)).collect();
    dead.sort_unstable();
    let mut restarted: Vec<u32> = ids
        .iter()
        .copied()
        .filter(|i| l.restarted.binary_search(i).is_ok())
        .collect();
    restarted.sort_unstable();
    Ok((dead, restarted))
}

/// Takes dead agents out of N_live (ρ^d follows from the next tick) and cleans their
/// resources.
pub(crate) fn remove_dead<W: WorldLink>(
    coord: &mut Coordinator,
    link: &mut W,
    dead: &[u32],
    k: u64,
    faults: &mut Faults,
    emit: &mut dyn FnMut(Report),
) -> Result<(), RuntimeError<W::Error>> {
    if dead.is_empty() {
        return Ok(());
    }
    for &id in dead {
        coord.set_live(id, false);
        faults.stragglers.remove(&id);
    }
    faults.dead += dead.len() as u64;
    emit(event(coord, AgentEvent::Dead, dead.to_vec(), k));
    let cleaned = link.cleanup_dead().map_err(RuntimeError::Link)?;
    tracing::info!(
        tick = k,
        "agents {dead:?} dead; {cleaned} dead nodes cleaned"
    );
    Ok(())
}

/// Between ticks, every 0.1 time units: stragglers that died since (lock-step), or any live
/// agent that died (free mode, which has no deadline to notice a silence by); and free-mode
/// stragglers, whose newest state lags the world by more than `runtime.max_staleness` ticks.
pub(crate) fn check_liveness<W: WorldLink>(
    coord: &mut Coordinator,
    link: &mut W,
    k: u64,
    free: bool,
    faults: &mut Faults,
    emit: &mut dyn FnMut(Report),
) -> Result<(), RuntimeError<W::Error>> {
    let suspects: Vec<u32> = if free {
        coord.live_states().map(|st| st.id).collect()
    } else {
        faults.stragglers.iter().copied().collect()
    };
    let (dead, _) = dead_among(link, &suspects)?;
    remove_dead(coord, link, &dead, k, faults, emit)?;
    if free {
        let lag = coord.scenario().runtime.max_staleness;
        let (mut late, mut back) = (Vec::new(), Vec::new());
        for st in coord.live_states() {
            let behind = st.tick.saturating_add(lag) < k;
            match (behind, faults.stragglers.contains(&st.id)) {
                (true, false) => late.push(st.id),
                (false, true) => back.push(st.id),
                _ => {}
            }
        }
        for id in &back {
            faults.stragglers.remove(id);
        }
        faults.stragglers.extend(&late);
        if !late.is_empty() {
            emit(event(coord, AgentEvent::Straggler, late, k));
        }
        if !back.is_empty() {
            emit(event(coord, AgentEvent::Rejoined, back, k));
        }
    }
    Ok(())
}

pub(crate) fn event(coord: &Coordinator, kind: AgentEvent, ids: Vec<u32>, k: u64) -> Report {
    Report::Agents {
        event: kind,
        ids,
        tick: k,
        t: k as f64 * coord.scenario().plant.dt,
        n_live: coord.n_live(),
    }
}
