//! A free-running agent (`process::run_free`) against a world that ticks 4× slower than the
//! agent steps and whose ticks reach it 3 ticks late (as over a bridge): what it records says
//! how stale its data was — at most `runtime.max_staleness` own steps on one world tick, data
//! 3 world ticks old — and its loop allocates nothing per step once warm (a counting global
//! allocator, dhat in testing mode), so an agent running for hours holds the memory it had
//! after its first steps.
use ringswarm_agent::process::{self, Exit, Options, Staleness};
use ringswarm_agent::Agent;
use ringswarm_coordinator::mission::Mission;
use ringswarm_model::ring::evenly_spaced;
use ringswarm_proto::msg::{now_ns, AgentState, MissionFields, SectorEntry, Tick};
use ringswarm_proto::scenario::Scenario;
use ringswarm_transport::seam::AgentLink;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

/// The world's period, and the agent's rate: 4 steps per world tick.
const WORLD_PERIOD_NS: u64 = 10_000_000;
const AGENT_HZ: f64 = 400.0;
/// World ticks a tick takes to reach the agent.
const LAG: u64 = 3;
const RUN: Duration = Duration::from_millis(1500);
const WARM: u64 = 50;

/// A world on the wall clock: tick k is published at `t0_ns + k·period`; the agent gets the
/// newest one published `LAG` periods ago. The same swarm every tick except the agent's own
/// entry.
struct SlowWorld {
    me: u32,
    started: Instant,
    t0_ns: u64,
    fields: Option<Arc<MissionFields>>,
    sectors: Vec<Vec<SectorEntry>>,
    own_sector: usize,
    n: u32,
    served: u64,
    blocks_at_warm: Option<u64>,
    blocks_at_end: Option<u64>,
}

#[derive(Debug, thiserror::Error)]
#[error("fake world")]
struct Never;

impl AgentLink for SlowWorld {
    type Error = Never;

    fn wait_tick(&mut self, _after: Option<u64>, _t: Duration) -> Result<Option<Tick>, Never> {
        let published = (now_ns() - self.t0_ns) / WORLD_PERIOD_NS;
        let k = published.saturating_sub(LAG);
        let stop = self.started.elapsed() >= RUN;
        self.served += 1;
        if self.served == WARM {
            self.blocks_at_warm = Some(dhat::HeapStats::get().total_blocks);
        }
        if stop {
            self.blocks_at_end = Some(dhat::HeapStats::get().total_blocks);
        }
        Ok(Some(Tick {
            tick: k,
            t: k as f64 * 1e-3,
            n_live: self.n,
            stop: u32::from(stop),
            fields_version: 1,
            sent_ns: self.t0_ns + k * WORLD_PERIOD_NS,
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
        let me = self.me;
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
fn a_free_agent_four_times_faster_than_a_lagging_world() {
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
    let mut world = SlowWorld {
        me: me as u32,
        started: Instant::now(),
        // the world has been ticking for a while: the agent's first tick is tick 2
        t0_ns: now_ns() - (LAG + 2) * WORLD_PERIOD_NS,
        fields: Some(fields),
        own_sector: sectors.of(xs[me]),
        sectors: snaps,
        n: n as u32,
        served: 0,
        blocks_at_warm: None,
        blocks_at_end: None,
    };
    let mut agent = Agent::new(&s.agent_config(), me as u32, xs[me], ranks[me]);
    let opts = Options {
        max_staleness: 6,
        ..Options::default()
    };
    let mut stale = Staleness::default();
    let exit = process::run_free(&mut agent, &mut world, AGENT_HZ, opts, &mut stale).expect("run");
    assert_eq!(exit, Exit::Stopped);
    let steps = stale.steps();
    assert!(steps > 2 * WARM, "{steps} steps");
    assert_eq!(agent.stats().ticks, steps, "every step served");
    let (mean, max) = stale.steps_per_world_tick();
    // 4 steps per world tick when the agent keeps its rate, fewer on a loaded machine; never
    // more than the bound, where it holds
    assert!(max <= 6 && (1.0..=4.5).contains(&mean), "{mean} / {max}");
    // the data was 3 world ticks old: 30–40 ms
    assert_eq!(stale.age_ticks(0.5), 3);
    let p50 = stale.age_us(0.5);
    assert!((29_700.0..41_000.0).contains(&p50), "{p50} µs");
    let (warm, end) = (
        world.blocks_at_warm.expect("warm-up reached"),
        world.blocks_at_end.expect("stop reached"),
    );
    assert_eq!(
        end - warm,
        0,
        "{} heap allocations in {} steady-state steps",
        end - warm,
        steps - WARM
    );
}
