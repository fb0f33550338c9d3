//! The in-memory transport: one process, deterministic. The oracle the multi-process runtime
//! is checked against.
//!
//! The tick's sector snapshots are kept once, contiguously in sector order (`offsets[s]..
//! offsets[s + 1]` is sector s), and agents *borrow* them ([`Bus::entries`]): memory grows with
//! N, not with N·k. Only a wanted set that wraps past the last sector (e.g. sectors 0, 1 and
//! S − 1) is copied, into the caller's scratch buffer, in the order asked for, so every agent
//! sees exactly the entries, in exactly the order, an agent process reads.
use crate::seam::{AgentLink, WorldLink};
use ringswarm_proto::msg::{AgentState, MissionFields, SectorEntry, Tick};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, Default)]
pub struct Bus {
    tick: Option<Tick>,
    fields: Option<Arc<MissionFields>>,
    /// Every sector's entries, sector after sector.
    entries: Vec<SectorEntry>,
    /// Sector s is `entries[offsets[s]..offsets[s + 1]]`.
    offsets: Vec<usize>,
    inbox: Vec<AgentState>,
}

impl Bus {
    pub fn new() -> Self {
        Self::default()
    }

    /// The current tick, if one was published.
    pub fn tick(&self) -> Option<Tick> {
        self.tick
    }

    /// The newest fields if newer than version `have`.
    pub fn fields_after(&self, have: Option<u64>) -> Option<&Arc<MissionFields>> {
        self.fields
            .as_ref()
            .filter(|f| have.is_none_or(|h| f.version > h))
    }

    fn sector(&self, s: usize) -> &[SectorEntry] {
        match (self.offsets.get(s), self.offsets.get(s + 1)) {
            (Some(&a), Some(&b)) => &self.entries[a..b],
            _ => &[],
        }
    }

    /// The entries of sectors `wanted`, in that order: borrowed when they are consecutive
    /// (s, s + 1, …), else copied into `scratch`.
    pub fn entries<'a>(
        &'a self,
        wanted: &[usize],
        scratch: &'a mut Vec<SectorEntry>,
    ) -> &'a [SectorEntry] {
        let sectors = self.offsets.len().saturating_sub(1);
        let consecutive = wanted.windows(2).all(|w| w[1] == w[0] + 1);
        match (wanted.first(), wanted.last()) {
            (Some(&a), Some(&b)) if consecutive && b < sectors => {
                &self.entries[self.offsets[a]..self.offsets[b + 1]]
            }
            (None, _) | (_, None) => &[],
            _ => {
                scratch.clear();
                for &s in wanted {
                    scratch.extend_from_slice(self.sector(s));
                }
                scratch
            }
        }
    }
}

impl AgentLink for Bus {
    type Error = Infallible;
    fn wait_tick(
        &mut self,
        after: Option<u64>,
        _timeout: Duration,
    ) -> Result<Option<Tick>, Infallible> {
        Ok(self.tick.filter(|t| after.is_none_or(|a| t.tick > a)))
    }
    fn read_fields(&mut self, have: Option<u64>) -> Result<Option<Arc<MissionFields>>, Infallible> {
        Ok(self.fields_after(have).cloned())
    }
    fn read_sectors(
        &mut self,
        sectors: &[usize],
        out: &mut Vec<SectorEntry>,
    ) -> Result<(), Infallible> {
        for &s in sectors {
            out.extend_from_slice(self.sector(s));
        }
        Ok(())
    }
    fn sector_view<'a>(
        &'a mut self,
        sectors: &[usize],
        scratch: &'a mut Vec<SectorEntry>,
    ) -> Result<&'a [SectorEntry], Infallible> {
        Ok(self.entries(sectors, scratch))
    }
    fn publish_state(&mut self, state: &AgentState) -> Result<(), Infallible> {
        self.inbox.push(*state);
        Ok(())
    }
}

impl WorldLink for Bus {
    type Error = Infallible;
    fn publish_fields(&mut self, fields: &Arc<MissionFields>) -> Result<(), Infallible> {
        self.fields = Some(fields.clone());
        Ok(())
    }
    fn publish_tick(
        &mut self,
        tick: &Tick,
        sectors: &[Vec<SectorEntry>],
    ) -> Result<(), Infallible> {
        self.entries.clear();
        self.offsets.clear();
        self.offsets.push(0);
        for src in sectors {
            self.entries.extend_from_slice(src);
            self.offsets.push(self.entries.len());
        }
        self.tick = Some(*tick);
        Ok(())
    }
    fn collect_states(
        &mut self,
        _tick: u64,
        _expect: usize,
        _deadline: Instant,
        out: &mut Vec<AgentState>,
    ) -> Result<(), Infallible> {
        out.append(&mut self.inbox);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(id: u32) -> SectorEntry {
        SectorEntry {
            id,
            flags: 0,
            x: 0.0,
            mass: 0,
            v_world: 0.0,
        }
    }

    #[test]
    fn borrowed_or_copied_the_entries_are_those_read_sectors_gives() {
        let mut bus = Bus::new();
        let sectors: Vec<Vec<SectorEntry>> = (0..5u32)
            .map(|s| (0..s + 1).map(|k| entry(10 * s + k)).collect())
            .collect();
        let tick = Tick {
            tick: 3,
            ..Tick::default()
        };
        bus.publish_tick(&tick, &sectors).ok();
        for wanted in [vec![1, 2, 3], vec![0, 1, 4], vec![0, 4], vec![4], vec![]] {
            let mut read = Vec::new();
            bus.read_sectors(&wanted, &mut read).ok();
            let mut scratch = Vec::new();
            let got = bus.entries(&wanted, &mut scratch);
            assert_eq!(got, &read[..], "{wanted:?}");
            // consecutive sectors are borrowed: nothing was copied
            if wanted.windows(2).all(|w| w[1] == w[0] + 1) {
                assert!(scratch.is_empty(), "{wanted:?} copied");
            }
        }
        // a sector past the last one reads as empty, as over the wire
        let mut scratch = Vec::new();
        assert!(bus.entries(&[7], &mut scratch).is_empty());
    }
}
