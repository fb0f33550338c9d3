//! The transport seam: what an agent and the world need from whatever carries their messages.
//!
//! Implemented by the in-memory bus (`--engine inprocess`), by iceoryx2 shared memory, and by a
//! Unix-socket baseline; the agent and coordinator logic is the same over all of them.
use crate::iox::AgentLiveness;
use ringswarm_proto::msg::{AgentState, MissionFields, SectorEntry, Tick};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The agent's side.
pub trait AgentLink {
    type Error: std::error::Error + Send + Sync + 'static;
    /// Blocks (without spinning) until a tick newer than `after` is published; `Ok(None)` on
    /// timeout.
    fn wait_tick(
        &mut self,
        after: Option<u64>,
        timeout: Duration,
    ) -> Result<Option<Tick>, Self::Error>;
    /// Mission fields to consider: the newest sample received since the last call whatever its
    /// version (iceoryx2: each sample once, so the caller's validation counts a stale or
    /// corrupted one once), or, for a transport that only holds the current fields (the
    /// in-memory bus), those if newer than `have`.
    fn read_fields(&mut self, have: Option<u64>)
        -> Result<Option<Arc<MissionFields>>, Self::Error>;
    /// Appends the current snapshot of each listed sector to `out`.
    fn read_sectors(
        &mut self,
        sectors: &[usize],
        out: &mut Vec<SectorEntry>,
    ) -> Result<(), Self::Error>;
    /// The entries [`AgentLink::read_sectors`] would append, as one slice: a transport that
    /// holds them contiguously lends them (no copy per tick), any other appends them to
    /// `scratch` (cleared first) and lends that. Same entries, same order.
    fn sector_view<'a>(
        &'a mut self,
        sectors: &[usize],
        scratch: &'a mut Vec<SectorEntry>,
    ) -> Result<&'a [SectorEntry], Self::Error> {
        scratch.clear();
        self.read_sectors(sectors, scratch)?;
        Ok(scratch)
    }
    /// Publishes the agent's state.
    fn publish_state(&mut self, state: &AgentState) -> Result<(), Self::Error>;
    /// A mission-parameter blob published since the last call (a restarted coordinator
    /// republishes it; a corrupted one must be rejected by the caller). In-memory: never.
    fn read_params(&mut self) -> Result<Option<Vec<u8>>, Self::Error> {
        Ok(None)
    }
    /// Requested sectors for which `read_sectors` had no snapshot of the newest tick (the
    /// neighbourhood of that tick was partial), so far.
    fn missing_sectors(&self) -> u64 {
        0
    }
}

/// Appends to `out`, in the order of `sectors`, each sector's entries that `current` has (a
/// sector it has none of, e.g. not of the newest tick, adds nothing): the body of
/// [`AgentLink::read_sectors`] for a transport that keeps each sector's newest snapshot.
pub fn append_sectors<'a>(
    sectors: &[usize],
    out: &mut Vec<SectorEntry>,
    current: impl Fn(usize) -> Option<&'a [SectorEntry]>,
) {
    for &s in sectors {
        if let Some(e) = current(s) {
            out.extend_from_slice(e);
        }
    }
}

/// The same entries as [`append_sectors`] as one slice: the sector's own when one is wanted
/// (no copy), else gathered into `scratch` (cleared first). The body of
/// [`AgentLink::sector_view`] for such a transport.
pub(crate) fn lend_sectors<'a>(
    sectors: &[usize],
    scratch: &'a mut Vec<SectorEntry>,
    current: impl Fn(usize) -> Option<&'a [SectorEntry]>,
) -> &'a [SectorEntry] {
    if let [s] = sectors {
        return current(*s).unwrap_or(&[]);
    }
    scratch.clear();
    append_sectors(sectors, scratch, current);
    scratch
}

/// The world's (coordinator's) side.
pub trait WorldLink {
    type Error: std::error::Error + Send + Sync + 'static;
    fn publish_fields(&mut self, fields: &Arc<MissionFields>) -> Result<(), Self::Error>;
    /// Publishes the sector snapshots, then the tick that makes them current.
    fn publish_tick(
        &mut self,
        tick: &Tick,
        sectors: &[Vec<SectorEntry>],
    ) -> Result<(), Self::Error>;
    /// Collects states published for `tick` into `out` until `expect` distinct agents answered
    /// or `deadline` passed. States of earlier ticks (stragglers catching up, joining agents)
    /// may be appended too; they do not count towards `expect`.
    fn collect_states(
        &mut self,
        tick: u64,
        expect: usize,
        deadline: Instant,
        out: &mut Vec<AgentState>,
    ) -> Result<(), Self::Error>;
    /// Which agents' processes are alive, if the transport can tell (ARCHITECTURE.md, "Faults and recovery": iceoryx2 node
    /// liveness; a SIGSTOPped process is alive). `None`: everyone is (in-memory transport).
    fn agent_liveness(&mut self) -> Result<Option<AgentLiveness>, Self::Error> {
        Ok(None)
    }
    /// Releases what dead agents left behind (their ports); returns how many were cleaned.
    fn cleanup_dead(&mut self) -> Result<usize, Self::Error> {
        Ok(0)
    }
}
