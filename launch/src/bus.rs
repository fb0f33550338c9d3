//! The in-memory transport: one process, sequential, deterministic. The oracle the
//! multi-process runtime is checked against.
use ringswarm_proto::msg::{AgentState, MissionFields, SectorEntry, Tick};
use ringswarm_proto::transport::{AgentLink, WorldLink};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, Default)]
pub struct Bus {
    tick: Option<Tick>,
    fields: Option<Arc<MissionFields>>,
    sectors: Vec<Vec<SectorEntry>>,
    inbox: Vec<AgentState>,
}

impl Bus {
    pub fn new() -> Self {
        Self::default()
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
        Ok(self
            .fields
            .as_ref()
            .filter(|f| have.is_none_or(|h| f.version > h))
            .cloned())
    }
    fn read_sectors(
        &mut self,
        sectors: &[usize],
        out: &mut Vec<SectorEntry>,
    ) -> Result<(), Infallible> {
        for &s in sectors {
            if let Some(v) = self.sectors.get(s) {
                out.extend_from_slice(v);
            }
        }
        Ok(())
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
        self.sectors.resize(sectors.len(), Vec::new());
        for (dst, src) in self.sectors.iter_mut().zip(sectors) {
            dst.clear();
            dst.extend_from_slice(src);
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
