//! What the network does to one agent's perception before its sensors read it (ARCHITECTURE.md: network effects):
//! jitter and loss, drawn per (observer, observed, tick) from `runtime.seed` by
//! [`ringswarm_proto::network::Draws`], so every engine and transport perceives the same.
//!
//! The fixed part of the delay, D, is the world's (its snapshots already show x_j(k − D)).
//! On top of it, at tick k, each neighbour entry j of the snapshot:
//! - is lost with probability p (missing from this agent's perception at this tick);
//! - else is perceived a_ij(k) ∈ 0..=J ticks older: x_j(k − D − a), taken from the snapshot
//!   this agent received a ticks ago (the last J + 1 are kept, sorted by id). A neighbour that
//!   was not in that older snapshot (outside the sectors read then) is not perceived.
//!
//! The agent's own entry is never touched (its world velocity is nature's, and it knows its
//! own position), and the [`OWNER_COPY`] entries of other agents are dropped (an observer sees
//! each agent once, in the sector of its perceived position). The per-tick path reuses its
//! buffers: no allocation once they have grown.
use ringswarm_proto::config::PerceptionConfig;
use ringswarm_proto::msg::SectorEntry;
use ringswarm_proto::network::{Draws, Stream, OWNER_COPY};

/// One received snapshot: (id, x, n) of every other agent, sorted by id.
#[derive(Debug, Clone, Default)]
struct Received {
    tick: Option<u64>,
    seen: Vec<(u32, f64, i64)>,
}

/// An agent's view through the network.
#[derive(Debug, Clone)]
pub(crate) struct Perception {
    id: u32,
    draws: Draws,
    /// Anything to do at all (delay, jitter or loss on).
    active: bool,
    history: Vec<Received>,
    out: Vec<SectorEntry>,
    lost: u64,
    /// σ_s of the sensors.
    noise: f64,
}

impl Perception {
    pub fn new(net: &PerceptionConfig, id: u32) -> Self {
        let draws = Draws {
            seed: net.seed,
            loss: net.loss,
            jitter: net.jitter,
        };
        let depth = if net.jitter > 0 {
            net.jitter as usize + 1
        } else {
            0
        };
        Self {
            id,
            draws,
            active: net.delay > 0 || net.jitter > 0 || net.loss > 0.0 || net.sensing_noise > 0.0,
            history: vec![Received::default(); depth],
            out: Vec::new(),
            lost: 0,
            noise: net.sensing_noise,
        }
    }

    /// Neighbour entries lost or not found at their jittered age so far (the tests' check of
    /// the loss and jitter draws; a run reports the loss the world applied).
    #[cfg(test)]
    fn dropped(&self) -> u64 {
        self.lost
    }

    /// The entries this agent perceives at `tick` from the ones it read. With no network
    /// effect on, `entries` itself (bit-identical to a run without this stage).
    pub fn perceive<'a>(&'a mut self, tick: u64, entries: &'a [SectorEntry]) -> &'a [SectorEntry] {
        if !self.active {
            return entries;
        }
        self.remember(tick, entries);
        self.out.clear();
        for e in entries {
            if e.id == self.id {
                self.out.push(*e);
                continue;
            }
            if e.flags & OWNER_COPY != 0 {
                continue;
            }
            if self.draws.lost(self.id, e.id, tick) {
                self.lost += 1;
                continue;
            }
            let age = self.draws.jitter(self.id, e.id, tick);
            let seen = if age == 0 {
                Some((e.x, e.mass))
            } else {
                self.older(tick.checked_sub(age), e.id)
            };
            match seen {
                Some((x, mass)) => {
                    let x = self.sensed(x, e.id, tick);
                    self.out.push(SectorEntry { x, mass, ..*e })
                }
                None => self.lost += 1,
            }
        }
        &self.out
    }

    /// What the sensors make of neighbour `id` at `x`: x + σ_s ξ, ξ ~ N(0, 1) drawn from
    /// (runtime.seed, observer, observed, tick).
    #[inline]
    fn sensed(&self, x: f64, id: u32, tick: u64) -> f64 {
        if self.noise == 0.0 {
            return x;
        }
        let xi = ringswarm_model::draw::normal(self.draws.seed, self.id, id, tick, Stream::Sensing);
        ringswarm_model::ring::wrap(x + self.noise * xi)
    }

    /// Keeps this tick's snapshot (other agents, one entry each) for later jittered reads.
    fn remember(&mut self, tick: u64, entries: &[SectorEntry]) {
        let depth = self.history.len();
        if depth == 0 {
            return;
        }
        let slot = &mut self.history[(tick % depth as u64) as usize];
        slot.tick = Some(tick);
        slot.seen.clear();
        slot.seen.extend(
            entries
                .iter()
                .filter(|e| e.id != self.id && e.flags & OWNER_COPY == 0)
                .map(|e| (e.id, e.x, e.mass)),
        );
        slot.seen.sort_unstable_by_key(|s| s.0);
    }

    /// (x, n) of `id` in the snapshot received at `tick`, if it is still kept and held `id`.
    fn older(&self, tick: Option<u64>, id: u32) -> Option<(f64, i64)> {
        let tick = tick?;
        let slot = self
            .history
            .get((tick % self.history.len() as u64) as usize)?;
        if slot.tick != Some(tick) {
            return None;
        }
        let i = slot.seen.binary_search_by_key(&id, |s| s.0).ok()?;
        Some((slot.seen[i].1, slot.seen[i].2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(sets: &[&str]) -> ringswarm_proto::scenario::Scenario {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        ringswarm_proto::scenario::Scenario::from_sources(None, &sets).expect("scenario")
    }

    fn entry(id: u32, x: f64, flags: u32) -> SectorEntry {
        SectorEntry {
            id,
            flags,
            x,
            mass: id as i64,
            v_world: 0.25,
        }
    }

    #[test]
    fn an_ideal_network_passes_the_entries_through() {
        let mut p = Perception::new(&scenario(&[]).agent_config().perception, 0);
        let es = [entry(0, 0.0, 0), entry(1, 0.1, OWNER_COPY)];
        assert_eq!(p.perceive(3, &es), &es);
    }

    #[test]
    fn loss_drops_neighbours_never_the_own_entry_and_copies_are_for_their_owner() {
        let mut p = Perception::new(
            &scenario(&["network.loss=0.5", "swarm.agents=50"])
                .agent_config()
                .perception,
            0,
        );
        let es: Vec<SectorEntry> = (0..50).map(|i| entry(i, i as f64 * 0.01, 0)).collect();
        let mut kept = 0;
        for k in 0..100 {
            let seen = p.perceive(k, &es);
            assert!(seen.iter().any(|e| e.id == 0));
            kept += seen.len() - 1;
        }
        // 4900 Bernoulli(½) draws: 5 standard deviations is 175
        assert!((kept as f64 - 2450.0).abs() < 175.0, "{kept}");
        assert_eq!(p.dropped() as usize, 4900 - kept);
        // same key, same draw: a second agent 0 perceives exactly the same
        let mut q = Perception::new(
            &scenario(&["network.loss=0.5", "swarm.agents=50"])
                .agent_config()
                .perception,
            0,
        );
        assert_eq!(q.perceive(7, &es), p.perceive(7, &es));
        // another agent's owner copy is dropped, its own kept
        let mut d = Perception::new(&scenario(&["network.delay=2"]).agent_config().perception, 0);
        let es = [
            entry(0, 0.0, OWNER_COPY),
            entry(1, 0.1, OWNER_COPY),
            entry(1, 0.2, 0),
        ];
        assert_eq!(d.perceive(0, &es), &[es[0], es[2]]);
    }

    #[test]
    fn jitter_reads_older_snapshots() {
        let mut p = Perception::new(
            &scenario(&["network.jitter=3"]).agent_config().perception,
            0,
        );
        // neighbour 1 moves by 0.01 per tick: x(k) = 0.01 k, so its age is visible
        let mut ages = [0usize; 4];
        for k in 0..400u64 {
            let es = [entry(0, 0.0, 0), entry(1, 0.01 * k as f64, 0)];
            let seen = p.perceive(k, &es);
            if let Some(e) = seen.iter().find(|e| e.id == 1) {
                let age = (k as f64 - e.x / 0.01).round() as usize;
                ages[age] += 1;
            }
        }
        // each age 0..=3 about a quarter of the time; the first ticks miss old snapshots
        assert!(ages.iter().all(|&a| a > 60), "{ages:?}");
        assert!(ages.iter().sum::<usize>() + p.dropped() as usize == 400);
    }
}
