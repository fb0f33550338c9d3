//! The coordinator's tick logic, transport-agnostic: ingest agents' states, then for each tick
//! publish the mission fields (when they change), the world's sector snapshots and the tick.
//!
//! Everything here is rebuilt from the agents' latest samples: a restarted coordinator that
//! receives the same samples produces the same output.
mod history;
mod late_fields;

use crate::mission::{Mission, MissionState};
use crate::monitor;
use crate::world::World;
use history::History;
use late_fields::LateFields;
use ringswarm_model::kde::VonMises;
use ringswarm_model::sectors::Sectors;
use ringswarm_proto::msg::{flags, AgentState, MissionFields, SectorEntry, Tick};
use ringswarm_proto::network::OWNER_COPY;
use ringswarm_proto::scenario::{MassCoordinate, Scenario};

/// Why an agent's sample was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IngestError {
    #[error("agent id {id} out of range 0..{n}")]
    Id { id: u32, n: usize },
    #[error("agent {id}: position {x} is not in [-pi, pi)")]
    Position { id: u32, x: f64 },
    #[error("agent {id} joins without a position and the world has none on record")]
    UnknownPosition { id: u32 },
}

/// What [`Coordinator::ingest`] did with a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ingested {
    /// The agent's newest sample.
    Updated,
    /// Older than the one kept, or from an agent not live that is not (re)joining: ignored.
    Ignored,
    /// The agent's first sample (start-up, a late joiner) or a (re)joining agent
    /// ([`flags::JOINING`]) that was not live: it is live now.
    Joined,
}

/// What one tick publishes.
#[derive(Debug)]
pub struct TickOutput<'a> {
    pub tick: Tick,
    /// The fields, when their version changed since the previous tick.
    pub fields: Option<&'a MissionFields>,
    /// One snapshot per sector.
    pub sectors: &'a [Vec<SectorEntry>],
}

/// One monitor sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub tick: u64,
    pub t: f64,
    pub kl: f64,
    pub min_gap: f64,
    /// max_i |n_i − n_i^exact| over live agents.
    pub mass_err: i64,
    /// The same, maximum over every tick since the previous sample (what the relay repaired
    /// between two samples, e.g. after agents died or joined).
    pub mass_err_window: i64,
    pub n_live: u32,
    /// L² between ρ and ρ^d, both of unit mass (`model::metrics::l2`).
    pub l2: f64,
    /// W₁ on the circle between the live agents and ρ^d (`model::metrics::w1`).
    pub w1: f64,
}

#[derive(Debug)]
pub struct Coordinator {
    scenario: Scenario,
    mission: Mission,
    world: World,
    sectors: Sectors,
    kde: VonMises,
    state: Option<MissionState>,
    latest: Vec<Option<AgentState>>,
    live: Vec<bool>,
    snapshots: Vec<Vec<SectorEntry>>,
    ids: Vec<u32>,
    xs: Vec<f64>,
    vs: Vec<f64>,
    published_version: u64,
    /// Exact mass coordinates at the last prepared tick, by id (−1: not live).
    exact: Vec<i64>,
    exact_tick: u64,
    /// max of [`Coordinator::record_mass_error`] since the last [`Coordinator::observe`].
    mass_err_window: i64,
    /// `network.delay` > 0: the past states the snapshots show.
    history: Option<History>,
    /// `network.fields_delay` > 0: the fields still in flight.
    late: Option<LateFields>,
}

impl Coordinator {
    pub fn new(scenario: &Scenario) -> Self {
        let n = scenario.swarm.agents;
        let sectors = scenario.sectors();
        Self {
            scenario: scenario.clone(),
            mission: Mission::new(scenario),
            world: World::new(scenario),
            sectors,
            kde: VonMises::new(scenario.kappa()),
            state: None,
            latest: vec![None; n],
            live: vec![true; n],
            snapshots: vec![Vec::new(); sectors.count()],
            ids: Vec::with_capacity(n),
            xs: Vec::with_capacity(n),
            vs: Vec::with_capacity(n),
            published_version: 0,
            exact: vec![-1; n],
            exact_tick: 0,
            mass_err_window: 0,
            history: (scenario.network.delay > 0).then(|| History::new(n, scenario.network.delay)),
            late: (scenario.network.fields_delay > 0)
                .then(|| LateFields::new(scenario.network.fields_delay)),
        }
    }

    pub fn sectors(&self) -> Sectors {
        self.sectors
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Takes an agent's newest sample (the coordinator's only input about positions).
    ///
    /// A sample from an agent that is not live is ignored unless it carries
    /// [`flags::JOINING`]: a late joiner (its position given) or a restarted agent, whose
    /// process lost its state: it sends a non-finite x and the world puts it back where its
    /// body was last seen (the agents own their positions; the world remembers the last one
    /// each published).
    pub fn ingest(&mut self, s: AgentState) -> Result<Ingested, IngestError> {
        let n = self.latest.len();
        let id = s.id as usize;
        let slot = self
            .latest
            .get_mut(id)
            .ok_or(IngestError::Id { id: s.id, n })?;
        let joining = s.flags & flags::JOINING != 0;
        if joining && !s.x.is_finite() {
            let Some(old) = slot.as_mut() else {
                return Err(IngestError::UnknownPosition { id: s.id });
            };
            // a live agent restarted before anyone noticed it: its body stays where it was
            old.flags = flags::JOINING;
            let was_live = std::mem::replace(&mut self.live[id], true);
            return Ok(if was_live {
                Ingested::Updated
            } else {
                Ingested::Joined
            });
        }
        if !(s.x.is_finite() && (-std::f64::consts::PI..std::f64::consts::PI).contains(&s.x)) {
            return Err(IngestError::Position { id: s.id, x: s.x });
        }
        let fresh = !self.live[id] || slot.is_none();
        if !self.live[id] && !joining {
            return Ok(Ingested::Ignored);
        }
        match slot {
            Some(old) if old.tick > s.tick && !joining && !fresh => Ok(Ingested::Ignored),
            _ => {
                *slot = Some(s);
                self.live[id] = true;
                Ok(if fresh {
                    Ingested::Joined
                } else {
                    Ingested::Updated
                })
            }
        }
    }

    /// Whether agent `id` is live (part of N_live).
    pub fn is_live(&self, id: u32) -> bool {
        self.live.get(id as usize).copied().unwrap_or(false)
    }

    /// Starts the fields' version counter at `epoch`·2³²: a restarted coordinator's fields
    /// must be newer than its predecessor's, or agents would reject them as stale.
    pub fn set_epoch(&mut self, epoch: u32) {
        self.mission.set_version_base((epoch as u64) << 32);
    }

    /// Marks the latest states of `ids` as reused ([`flags::STALE`], seen by their neighbours in
    /// the sector entries): their agents missed a deadline. The agent's next own state clears
    /// it (it replaces the stored one with its own flags).
    pub fn mark_stale(&mut self, ids: impl IntoIterator<Item = u32>) {
        for id in ids {
            if let Some(Some(st)) = self.latest.get_mut(id as usize) {
                st.flags |= flags::STALE;
            }
        }
    }

    /// Marks an agent dead (or alive again): ρ^d is rescaled to N_live from the next tick.
    pub fn set_live(&mut self, id: u32, live: bool) {
        if let Some(l) = self.live.get_mut(id as usize) {
            *l = live;
        }
    }

    pub fn n_live(&self) -> u32 {
        self.live_states().count() as u32
    }

    /// Latest sample of every live agent, in id order.
    pub fn live_states(&self) -> impl Iterator<Item = &AgentState> {
        self.latest
            .iter()
            .zip(&self.live)
            .filter_map(|(s, &l)| if l { s.as_ref() } else { None })
    }

    pub fn latest(&self, id: u32) -> Option<&AgentState> {
        self.latest.get(id as usize).and_then(|s| s.as_ref())
    }

    /// Current mission state (after the first [`Coordinator::prepare_tick`]).
    pub fn mission_state(&self) -> Option<&MissionState> {
        self.state.as_ref()
    }

    /// Builds tick `tick`: fields (if changed), world velocities and sector snapshots from the
    /// latest samples of live agents.
    ///
    /// With `network.delay` = D > 0 an entry shows x_j(k − D) and n_j(k − D) (what observers
    /// perceive) beside the current v_world (nature's, for the plant of j), in the sector of
    /// x_j(k − D); when the agent's current position lies in another sector, a copy flagged
    /// [`OWNER_COPY`] goes there too, so that j finds its own v_world in the sectors its
    /// sensing arc touches. Each agent appears at most once per sector (capacity N holds).
    /// With `network.fields_delay` = F > 0 the published fields are those of F ticks ago.
    pub fn prepare_tick(&mut self, tick: u64) -> TickOutput<'_> {
        let t = tick as f64 * self.scenario.plant.dt;
        self.ids.clear();
        self.xs.clear();
        let mut masses = Vec::with_capacity(self.latest.len());
        let mut flags = Vec::with_capacity(self.latest.len());
        for (s, &l) in self.latest.iter().zip(&self.live) {
            if let (Some(s), true) = (s, l) {
                self.ids.push(s.id);
                self.xs.push(s.x);
                masses.push(s.mass);
                flags.push(s.flags);
            }
        }
        let n_live = self.ids.len() as u32;
        if self.mission.needs_update(n_live, tick) {
            self.state = Some(self.mission.compute(t, tick, n_live));
        }
        let x_c = match &self.state {
            Some(st) => st.fields.x_c,
            None => -std::f64::consts::PI,
        };
        let fields_version = match (&self.state, &mut self.late) {
            (Some(st), Some(late)) => late.at(tick, &st.fields).version,
            (Some(st), None) => st.fields.version,
            (None, _) => 0,
        };
        let exact = monitor::exact_counts(&self.xs, x_c);
        self.exact.iter_mut().for_each(|e| *e = -1);
        for (&id, &e) in self.ids.iter().zip(&exact) {
            self.exact[id as usize] = e;
        }
        self.exact_tick = tick;
        let oracle = self.scenario.control.mass_coordinate == MassCoordinate::Oracle;
        if oracle {
            masses = exact;
        }
        self.world.velocities(&self.xs, t, &mut self.vs);
        for s in &mut self.snapshots {
            s.clear();
        }
        if let Some(h) = &mut self.history {
            for (id, l) in self.live.iter().enumerate() {
                if !l {
                    h.forget(id);
                }
            }
        }
        for k in 0..self.ids.len() {
            let x = self.xs[k];
            let mut entry = SectorEntry {
                id: self.ids[k],
                flags: flags[k],
                x,
                mass: masses[k],
                v_world: self.vs[k],
            };
            if let Some(h) = &mut self.history {
                let (x_seen, n_seen) = h.record(entry.id as usize, tick, x, masses[k]);
                // a (re)joining agent reads where its body is from its entry: show it now
                if entry.flags & flags::JOINING == 0 {
                    entry.x = x_seen;
                }
                // the oracle's count is the coordinator's own, of now
                if !oracle && entry.flags & flags::JOINING == 0 {
                    entry.mass = n_seen;
                }
            }
            let (here, seen) = (self.sectors.of(x), self.sectors.of(entry.x));
            self.snapshots[seen].push(entry);
            if here != seen {
                self.snapshots[here].push(SectorEntry {
                    flags: entry.flags | OWNER_COPY,
                    ..entry
                });
            }
        }
        let fields = match (&self.state, &self.late) {
            (Some(_), Some(late)) => late.visible(),
            (Some(st), None) => Some(&st.fields),
            (None, _) => None,
        }
        .filter(|f| f.version != self.published_version);
        self.published_version = fields_version;
        TickOutput {
            tick: Tick {
                tick,
                t,
                n_live,
                stop: 0,
                fields_version,
                sent_ns: 0,
            },
            fields,
            sectors: &self.snapshots,
        }
    }

    /// Positions of live agents in id order.
    pub fn positions(&self) -> Vec<f64> {
        self.live_states().map(|s| s.x).collect()
    }

    /// KDE of the live agents on the mission grid.
    pub fn density(&self) -> Vec<f64> {
        monitor::kde_on_grid(
            &self.kde,
            self.mission.grid(),
            self.scenario.w(),
            &self.positions(),
        )
    }

    /// max_i |n_i − n_i^exact| over the live agents that answered the last tick: their
    /// estimate n_i was computed from the positions and cut of that tick, so it is compared
    /// with the exact counts of that tick (kept by [`Coordinator::prepare_tick`]).
    pub fn mass_error(&self) -> i64 {
        self.live_states()
            .filter_map(|s| {
                let e = *self.exact.get(s.id as usize)?;
                (e >= 0 && s.tick == self.exact_tick.saturating_add(1))
                    .then_some(s.mass.saturating_sub(e).saturating_abs())
            })
            .max()
            .unwrap_or(0)
    }

    /// [`Coordinator::mass_error`] of this tick, kept for the next sample's window maximum.
    pub fn record_mass_error(&mut self) -> i64 {
        let e = self.mass_error();
        self.mass_err_window = self.mass_err_window.max(e);
        e
    }

    /// Monitor sample from the latest states (call after the agents answered tick−1).
    pub fn observe(&mut self, tick: u64) -> Observation {
        let t = tick as f64 * self.scenario.plant.dt;
        let n_live = self.n_live();
        if self.mission.needs_update(n_live, tick) || self.state.is_none() {
            self.state = Some(self.mission.compute(t, tick, n_live));
        }
        let xs = self.positions();
        let rho = monitor::kde_on_grid(&self.kde, self.mission.grid(), self.scenario.w(), &xs);
        let (kl, l2, w1, x_c) = match &self.state {
            Some(st) => (
                monitor::kl_ln(&rho, &st.ln_rho_d_hat),
                ringswarm_model::metrics::l2(&rho, &st.rho_d),
                ringswarm_model::metrics::w1(&xs, &st.rho_d),
                st.fields.x_c,
            ),
            None => (f64::NAN, f64::NAN, f64::NAN, -std::f64::consts::PI),
        };
        let exact = monitor::exact_counts(&xs, x_c);
        let mass_err = self
            .live_states()
            .zip(&exact)
            .map(|(s, &e)| s.mass.saturating_sub(e).saturating_abs())
            .max()
            .unwrap_or(0);
        let mass_err_window = std::mem::take(&mut self.mass_err_window).max(mass_err);
        Observation {
            tick,
            t,
            kl,
            min_gap: monitor::min_gap(&xs),
            mass_err,
            mass_err_window,
            n_live,
            l2,
            w1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringswarm_proto::scenario::Scenario;

    fn state(id: u32, tick: u64, x: f64) -> AgentState {
        AgentState {
            id,
            flags: 0,
            tick,
            x,
            mass: id as i64,
        }
    }

    #[test]
    fn a_stragglers_reused_state_is_flagged_stale_until_it_answers() {
        let s = Scenario::from_sources(None, &["swarm.agents=3".to_string()]).expect("scenario");
        let mut c = Coordinator::new(&s);
        for i in 0..3 {
            c.ingest(state(i, 0, -1.0 + i as f64)).expect("ingest");
        }
        c.mark_stale([1]);
        let flags_of = |c: &mut Coordinator, id: u32| {
            c.prepare_tick(0)
                .sectors
                .iter()
                .flatten()
                .find(|e| e.id == id)
                .map(|e| e.flags)
        };
        assert_eq!(flags_of(&mut c, 1), Some(flags::STALE));
        assert_eq!(flags_of(&mut c, 0), Some(0));
        c.ingest(state(1, 1, 0.1)).expect("fresh state");
        assert_eq!(flags_of(&mut c, 1), Some(0));
    }

    #[test]
    fn an_absurd_mass_estimate_saturates_the_error_instead_of_wrapping() {
        let s = Scenario::from_sources(None, &["swarm.agents=3".to_string()]).expect("scenario");
        let mut c = Coordinator::new(&s);
        for i in 0..3 {
            c.ingest(state(i, 0, -1.0 + i as f64)).expect("ingest");
        }
        let _ = c.prepare_tick(0);
        let mut bad = state(1, 1, 0.0);
        bad.mass = i64::MIN;
        c.ingest(bad).expect("ingest");
        assert_eq!(c.record_mass_error(), i64::MAX);
        assert_eq!(c.observe(1).mass_err, i64::MAX);
    }

    #[test]
    fn with_a_delay_observers_see_the_past_and_the_owner_finds_its_entry_where_it_is() {
        let s = Scenario::from_sources(
            None,
            &["swarm.agents=2".to_string(), "network.delay=2".to_string()],
        )
        .expect("scenario");
        let mut c = Coordinator::new(&s);
        // agent 1 jumps across the ring at tick 1: its sector changes at once
        let path = [-3.0, 3.0, 3.0, 3.0];
        let mut seen = Vec::new();
        for (k, &x) in path.iter().enumerate() {
            c.ingest(state(0, k as u64, 0.0)).expect("ingest");
            c.ingest(state(1, k as u64, x)).expect("ingest");
            let sectors = c.sectors();
            let out = c.prepare_tick(k as u64);
            let mine: Vec<(usize, SectorEntry)> = out
                .sectors
                .iter()
                .enumerate()
                .flat_map(|(i, es)| es.iter().filter(|e| e.id == 1).map(move |e| (i, *e)))
                .collect();
            // exactly one entry for the observers, in the sector of the perceived position
            let plain: Vec<_> = mine
                .iter()
                .filter(|m| m.1.flags & OWNER_COPY == 0)
                .collect();
            assert_eq!(plain.len(), 1);
            assert_eq!(plain[0].0, sectors.of(plain[0].1.x));
            // and the owner's v_world in the sector it is in now
            assert!(mine.iter().any(|m| m.0 == sectors.of(x)));
            assert!(mine.iter().all(|m| m.1.v_world == plain[0].1.v_world));
            seen.push(plain[0].1.x);
        }
        assert_eq!(seen, [-3.0, -3.0, -3.0, 3.0]);
    }
}
