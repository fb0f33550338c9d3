//! Stepping every agent of one in-process lock-step tick on the available cores.
//!
//! An agent's step reads only the tick's shared snapshot (the [`Bus`], borrowed) and its own
//! state, so the agents can be stepped in any order, on any thread, with the same bits as one
//! thread; the states come back in id order. The per-tick buffers (the wanted sectors, the copy
//! of a wrapped sector set) are one set per worker thread, and sensing stores nothing per
//! entry: memory grows with N plus the threads, never with N·k.
use anyhow::{anyhow, Context, Result};
use ringswarm_agent::Agent;
use ringswarm_proto::msg::{AgentState, SectorEntry, Tick};
use ringswarm_transport::bus::Bus;
use std::sync::Mutex;

/// Below this many agents per thread a tick is too short to pay for waking a thread.
const MIN_AGENTS_PER_THREAD: usize = 256;
/// Work items per thread: agents differ in cost (a crowd senses more neighbours), so threads
/// take chunks from a shared queue instead of one fixed half each.
const CHUNKS_PER_THREAD: usize = 8;

/// One worker's buffers.
#[derive(Debug, Default)]
struct Scratch {
    wanted: Vec<usize>,
    entries: Vec<SectorEntry>,
}

/// Steps a swarm tick after tick, on `threads` threads.
#[derive(Debug)]
pub struct Stepper {
    scratch: Vec<Scratch>,
}

impl Stepper {
    /// As many threads as cores, but at least [`MIN_AGENTS_PER_THREAD`] agents each.
    pub fn new(agents: usize) -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::with_threads(cores.min(agents / MIN_AGENTS_PER_THREAD))
    }

    /// Exactly `threads` threads (at least 1).
    pub(crate) fn with_threads(threads: usize) -> Self {
        Self {
            scratch: (0..threads.max(1)).map(|_| Scratch::default()).collect(),
        }
    }

    /// The worker threads a tick runs on (the calling one included).
    pub fn threads(&self) -> usize {
        self.scratch.len()
    }

    /// Steps every agent for `tick` from the snapshot on `bus`; their new states, in the
    /// agents' order, into `states`.
    pub fn step(
        &mut self,
        agents: &mut [Agent],
        bus: &Bus,
        tick: &Tick,
        states: &mut Vec<AgentState>,
    ) -> Result<()> {
        states.clear();
        states.extend(agents.iter().map(Agent::state));
        let threads = self.scratch.len();
        let Some((first, rest)) = self.scratch.split_first_mut() else {
            return Ok(());
        };
        if rest.is_empty() {
            return step_chunk(agents, states, bus, tick, first);
        }
        let chunk = agents.len().div_ceil(threads * CHUNKS_PER_THREAD).max(1);
        let queue = Mutex::new(agents.chunks_mut(chunk).zip(states.chunks_mut(chunk)));
        let queue = &queue;
        std::thread::scope(|scope| {
            let workers: Vec<_> = rest
                .iter_mut()
                .map(|sc| scope.spawn(move || work(queue, bus, tick, sc)))
                .collect();
            let mut result = work(queue, bus, tick, first);
            for w in workers {
                let r = w
                    .join()
                    .map_err(|_| anyhow!("an engine worker thread panicked"))
                    .and_then(|r| r);
                result = result.and(r);
            }
            result
        })
    }
}

/// Takes chunks off the queue until it is empty.
fn work<'a, I>(queue: &Mutex<I>, bus: &Bus, tick: &Tick, sc: &mut Scratch) -> Result<()>
where
    I: Iterator<Item = (&'a mut [Agent], &'a mut [AgentState])>,
{
    loop {
        let next = queue
            .lock()
            .map_err(|_| anyhow!("engine work queue poisoned"))?
            .next();
        let Some((agents, states)) = next else {
            return Ok(());
        };
        step_chunk(agents, states, bus, tick, sc)?;
    }
}

/// What [`Agent::serve_tick`] does over the bus (newest fields, validated; the wanted
/// sectors; the step), with the snapshot borrowed instead of copied.
fn step_chunk(
    agents: &mut [Agent],
    states: &mut [AgentState],
    bus: &Bus,
    tick: &Tick,
    sc: &mut Scratch,
) -> Result<()> {
    for (a, st) in agents.iter_mut().zip(states) {
        if let Some(f) = bus.fields_after(a.fields_version()) {
            if let Err(e) = a.apply_fields(f.clone()) {
                tracing::warn!(agent = a.id(), "rejected mission fields: {e}");
            }
        }
        a.wanted_sectors(&mut sc.wanted);
        let entries = bus.entries(&sc.wanted, &mut sc.entries);
        *st = a
            .step(tick, entries)
            .with_context(|| format!("agent {} at tick {}", a.id(), tick.tick))?;
    }
    Ok(())
}
