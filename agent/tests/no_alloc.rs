//! The lock-step step loop allocates nothing per tick once warm (issue: the hot path).
//!
//! `process::run` serves 2000 ticks of a 100-agent, Δ = π world against an in-memory fake
//! link (the sector snapshot is the whole swarm, the agent's own entry follows its published
//! state); a counting global allocator (dhat in testing mode) takes the number of heap blocks
//! ever allocated at tick 100 and at the stop tick: they must be equal.
use ringswarm_agent::process::{self, Exit, Options, Timing};
use ringswarm_agent::Agent;
use ringswarm_coordinator::mission::Mission;
use ringswarm_model::ring::evenly_spaced;
use ringswarm_proto::msg::{AgentState, MissionFields, SectorEntry, Tick};
use ringswarm_proto::scenario::Scenario;
use ringswarm_transport::seam::AgentLink;
use std::sync::Arc;
use std::time::Duration;

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

const WARM: u64 = 100;
const TICKS: u64 = 2000;

/// A world that answers at once: tick k + 1 after the state for tick k, the same swarm every
/// tick except the agent's own entry.
struct FakeWorld {
    me: usize,
    fields: Option<Arc<MissionFields>>,
    sectors: Vec<Vec<SectorEntry>>,
    own_sector: usize,
    tick: u64,
    n: u32,
    published: u64,
    blocks_at_warm: Option<u64>,
    blocks_at_end: Option<u64>,
}

#[derive(Debug, thiserror::Error)]
#[error("fake world")]
struct Never;

impl AgentLink for FakeWorld {
    type Error = Never;

    fn wait_tick(&mut self, after: Option<u64>, _t: Duration) -> Result<Option<Tick>, Never> {
        let next = after.map_or(0, |a| a + 1);
        self.tick = next;
        if next == WARM {
            self.blocks_at_warm = Some(dhat::HeapStats::get().total_blocks);
        }
        if next == TICKS {
            self.blocks_at_end = Some(dhat::HeapStats::get().total_blocks);
        }
        Ok(Some(Tick {
            tick: next,
            t: next as f64 * 1e-3,
            n_live: self.n,
            stop: u32::from(next >= TICKS),
            fields_version: 1,
            sent_ns: ringswarm_proto::msg::now_ns(),
        }))
    }

    fn read_fields(&mut self, _have: Option<u64>) -> Result<Option<Arc<MissionFields>>, Never> {
        Ok(self.fields.take())
    }

    fn read_sectors(&mut self, sectors: &[usize], out: &mut Vec<SectorEntry>) -> Result<(), Never> {
        for &s in sectors {
            if let Some(snap) = self.sectors.get(s) {
                out.extend_from_slice(snap);
            }
        }
        Ok(())
    }

    fn publish_state(&mut self, state: &AgentState) -> Result<(), Never> {
        self.published += 1;
        let me = self.me as u32;
        if let Some(e) = self.sectors[self.own_sector]
            .iter_mut()
            .find(|e| e.id == me)
        {
            e.x = state.x;
            e.mass = state.mass;
        }
        Ok(())
    }
}

#[test]
fn the_step_loop_allocates_nothing_per_tick_once_warm() {
    let _profiler = dhat::Profiler::builder().testing().build();
    let n = 100;
    let s = Scenario::from_sources(None, &[format!("swarm.agents={n}")]).expect("scenario");
    let xs = evenly_spaced(n);
    let mut mission = Mission::new(&s);
    let fields = Arc::new(mission.compute(0.0, 0, n as u32).fields);
    let ranks = ringswarm_coordinator::monitor::exact_counts(&xs, fields.x_c);
    let sectors = s.sectors();
    let mut snaps = vec![Vec::new(); sectors.count()];
    for (i, &x) in xs.iter().enumerate() {
        snaps[sectors.of(x)].push(SectorEntry {
            id: i as u32,
            flags: 0,
            x,
            mass: ranks[i],
            v_world: 0.01,
        });
    }
    let me = 37;
    let mut world = FakeWorld {
        me,
        fields: Some(fields),
        own_sector: sectors.of(xs[me]),
        sectors: snaps,
        tick: 0,
        n: n as u32,
        published: 0,
        blocks_at_warm: None,
        blocks_at_end: None,
    };
    let mut agent = Agent::new(&s.agent_config(), me as u32, xs[me], ranks[me]);
    let mut timing = Timing::default();
    let exit = process::run(&mut agent, &mut world, Options::default(), &mut timing).expect("run");
    assert_eq!(exit, Exit::Stopped);
    assert_eq!(agent.stats().ticks, TICKS, "every tick served");
    assert!(
        world.published > TICKS,
        "{} states published",
        world.published
    );
    assert!(agent.x().is_finite());
    let (warm, end) = (
        world.blocks_at_warm.expect("warm-up tick reached"),
        world.blocks_at_end.expect("stop tick reached"),
    );
    assert_eq!(
        end - warm,
        0,
        "{} heap allocations in {} steady-state ticks",
        end - warm,
        TICKS - WARM
    );
}
