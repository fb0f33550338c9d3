//! The world's side of the iceoryx2 transport (ARCHITECTURE.md, "iceoryx2 services"): the coordinator creates every
//! service of a run, sized for N, and implements [`WorldLink`] on it.
//!
//! Services (names under [`RunNamespace::service_name`]):
//! - `tick` pub/sub [`Tick`] (history 1) + `tick` event: the lock-step clock, world → agents.
//! - `fields` pub/sub `[f64]` (4·M values) with a [`FieldsHeader`], history 1.
//! - `params` pub/sub `[u8]` with a [`BlobHeader`], history 1: the bincode scenario.
//! - `sector/<s>` pub/sub `[SectorEntry]` (up to N entries) with the tick as `u64` user
//!   header, history 1: one snapshot per sector and tick.
//! - `states/<b>` pub/sub [`AgentState`], one publisher per agent of bucket b
//!   ([`iox::state_buckets`]): agents → world.
//! - `ready` event, event id = agent id: "my state is published".
//!
//! Collecting (ARCHITECTURE.md, "Timing"): the `ready` listener is attached once to a [`WaitSet`] (epoll) and
//! drained only with the non-blocking `try_wait`, so its socket never switches blocking mode
//! (a `timed_wait` costs 2 `fcntl` + 1 `setsockopt` before blocking and 2 `fcntl` + an EAGAIN
//! `recvfrom` after). Agents' `ready` notifications are one datagram per listener drain at
//! most: iceoryx2 sends none while an earlier one is still undrained.
//!
//! iceoryx2 ports are not `Send`: build an [`IoxWorld`] on the thread that uses it.
use crate::iox::wake::WakePage;
use crate::iox::{
    self, names, AgentLiveness, IoxError, RunNamespace, RunShape, Services, Wakeup,
    COORDINATOR_NODE, MAX_PARAMS,
};
use crate::seam::WorldLink;
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{ipc, PortFactory as _};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use iceoryx2::waitset::WaitSet;
use ringswarm_proto::msg::{
    AgentState, BlobHeader, FieldsHeader, MissionFields, SectorEntry, Tick,
};
use std::sync::Arc;
use std::time::Instant;

type PubSub<T, H = ()> = publish_subscribe::PortFactory<ipc::Service, T, H>;

/// What the services are sized for and how wake-ups travel.
#[derive(Debug, Clone, Copy)]
struct Layout {
    n_agents: usize,
    sectors: usize,
    grid: usize,
    sector_capacity: usize,
    wakeup: Wakeup,
}

/// Counters of the world's side, for reports and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WorldStats {
    /// States appended by `collect_states`.
    pub states_collected: u64,
    /// States drained that were not for the tick being collected (stragglers, duplicates).
    pub states_discarded: u64,
    /// States of earlier ticks passed on by `collect_states` (stragglers, joining agents).
    pub states_late: u64,
    /// States with an agent id outside 0..N.
    pub states_bad_id: u64,
    /// Listener wake-ups with an event, and wake-ups by timeout, inside `collect_states`.
    pub wakeups: u64,
    pub timeouts: u64,
}

/// Service names, built once (error messages only: nothing is formatted per tick).
struct Names {
    tick: String,
    tick_event: String,
    fields: String,
    params: String,
    ready: String,
    sectors: Vec<String>,
    states: Vec<String>,
}

/// The coordinator's iceoryx2 endpoint for one run.
///
/// Fields are declared ports first, factories next and the node last, so they drop in that
/// order.
pub struct IoxWorld {
    ready_listener: Listener<ipc::Service>,
    /// Holds `ready_listener`'s socket in its epoll set from creation to drop.
    waitset: WaitSet<ipc::Service>,
    tick_notifier: Notifier<ipc::Service>,
    tick_pub: Publisher<ipc::Service, Tick, ()>,
    fields_pub: Publisher<ipc::Service, [f64], FieldsHeader>,
    params_pub: Publisher<ipc::Service, [u8], BlobHeader>,
    sector_pubs: Vec<Publisher<ipc::Service, [SectorEntry], u64>>,
    state_subs: Vec<Subscriber<ipc::Service, AgentState, ()>>,
    _tick_svc: PubSub<Tick>,
    _tick_ev: event::PortFactory<ipc::Service>,
    _fields_svc: PubSub<[f64], FieldsHeader>,
    _params_svc: PubSub<[u8], BlobHeader>,
    _sector_svcs: Vec<PubSub<[SectorEntry], u64>>,
    state_svcs: Vec<PubSub<AgentState>>,
    _ready_ev: event::PortFactory<ipc::Service>,
    _node: Node<ipc::Service>,
    ns: RunNamespace,
    names: Names,
    shape: RunShape,
    /// `runtime.wakeup = "shm"`: the futex page that replaces the `tick` notify and the
    /// `ready` listener (`iox::wake`).
    wake: Option<WakePage>,
    /// `seen[id] == round` ⇔ agent `id` already answered the current `collect_states` call.
    seen: Vec<u64>,
    round: u64,
    dirty: Vec<bool>,
    stats: WorldStats,
}

impl IoxWorld {
    /// Creates every service of the run in `ns` (they must not exist yet: a stale namespace is
    /// the janitor's job) and publishes `params_blob` with history, so agents that open later
    /// still get it.
    pub fn create(
        ns: &RunNamespace,
        n_agents: usize,
        sectors: usize,
        grid: usize,
        params_blob: &[u8],
    ) -> Result<Self, IoxError> {
        Self::create_with_wakeup(ns, n_agents, sectors, grid, params_blob, Wakeup::Socket)
    }

    /// [`IoxWorld::create`] with the run's wake-ups travelling as `wakeup` says
    /// (`runtime.wakeup`; stamped on the tick service, so agents follow it).
    pub fn create_with_wakeup(
        ns: &RunNamespace,
        n_agents: usize,
        sectors: usize,
        grid: usize,
        params_blob: &[u8],
        wakeup: Wakeup,
    ) -> Result<Self, IoxError> {
        let layout = Layout {
            n_agents,
            sectors,
            grid,
            sector_capacity: n_agents,
            wakeup,
        };
        Self::build(ns, layout, params_blob, false)
    }

    /// [`IoxWorld::create`] with sector snapshots of up to `sector_capacity` entries instead
    /// of N: a world of few agents that publishes big sectors (`bench latency`'s one-agent
    /// world, which measures a 1000-entry sector's hop without the services of 1000 agents).
    pub fn create_with_sector_capacity(
        ns: &RunNamespace,
        n_agents: usize,
        sectors: usize,
        grid: usize,
        sector_capacity: usize,
        params_blob: &[u8],
    ) -> Result<Self, IoxError> {
        let layout = Layout {
            n_agents,
            sectors,
            grid,
            sector_capacity: sector_capacity.max(1),
            wakeup: Wakeup::Socket,
        };
        Self::build(ns, layout, params_blob, false)
    }

    /// A restarted coordinator (ARCHITECTURE.md, "Faults and recovery"): removes the dead nodes' ports (the previous
    /// coordinator's among them), then opens the services the agents still hold (creating
    /// any that vanished) with fresh ports. Agents' subscribers connect to the new publishers
    /// on their first send; their states reach the new subscribers from their next publish
    /// (agents republish while they wait for a tick).
    pub fn resume(
        ns: &RunNamespace,
        n_agents: usize,
        sectors: usize,
        grid: usize,
        params_blob: &[u8],
    ) -> Result<Self, IoxError> {
        let cleaned = ns.cleanup_dead_nodes()?;
        tracing::info!("resume: cleaned dead nodes {cleaned:?}");
        let layout = Layout {
            n_agents,
            sectors,
            grid,
            sector_capacity: n_agents,
            // the run's own, read from its tick service
            wakeup: Wakeup::Socket,
        };
        Self::build(ns, layout, params_blob, true)
    }

    fn build(
        ns: &RunNamespace,
        layout: Layout,
        params_blob: &[u8],
        resume: bool,
    ) -> Result<Self, IoxError> {
        let Layout {
            n_agents,
            sectors,
            grid,
            sector_capacity,
            wakeup,
        } = layout;
        let mut shape = RunShape {
            n_agents,
            sectors,
            grid,
            wakeup,
        };
        if n_agents == 0 || sectors == 0 || grid == 0 {
            return Err(IoxError::create(
                &ns.service_name(names::TICK),
                format!("nothing to size for: {shape:?}"),
            ));
        }
        if params_blob.len() > MAX_PARAMS {
            return Err(IoxError::create(
                &ns.service_name(names::PARAMS),
                format!(
                    "parameter blob of {} bytes exceeds {MAX_PARAMS}",
                    params_blob.len()
                ),
            ));
        }
        let t0 = Instant::now();
        let node = ns.node(COORDINATOR_NODE)?;
        // `create()` for a new run, `open_or_create()` for a resumed one; the spec (name, types,
        // sizes) is the one agents open with (`iox::services`).
        macro_rules! make {
            ($spec:expr) => {{
                let spec = &$spec;
                let b = spec.builder(&node, ns)?;
                if resume {
                    b.open_or_create()
                        .map_err(|e| IoxError::create(&spec.name(ns), e))
                } else {
                    b.create().map_err(|e| IoxError::create(&spec.name(ns), e))
                }
            }};
        }
        let n = n_agents;
        let svc = Services::for_agents(n);
        let port = |spec_name: String, port: &'static str| {
            move |e: &dyn std::fmt::Display| IoxError::port(&spec_name, port, e)
        };

        // The tick service carries the run's shape as attributes; a resumed coordinator
        // checks them instead.
        let spec = svc.tick();
        let name = spec.name(ns);
        let tick_svc = if resume {
            spec.builder(&node, ns)?
                .open_with_attributes(&RunShape::verifier(n)?)
                .map_err(|e| IoxError::open(&name, e))?
        } else {
            spec.builder(&node, ns)?
                .create_with_attributes(&shape.specifier()?)
                .map_err(|e| IoxError::create(&name, e))?
        };
        if resume {
            // a resumed world wakes its agents the way the run was created to
            shape.wakeup = RunShape::from_attributes(tick_svc.attributes())?.wakeup;
        }
        let tick_pub = tick_svc
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port(name.clone(), "publisher")(&e))?;
        let tick_ev = make!(svc.tick_event())?;
        let tick_notifier = tick_ev
            .notifier_builder()
            .create()
            .map_err(|e| port(name.clone(), "notifier")(&e))?;

        let fields_svc = make!(svc.fields())?;
        let fields_pub = fields_svc
            .publisher_builder()
            .initial_max_slice_len(4 * grid)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port(svc.fields().name(ns), "publisher")(&e))?;

        let name = svc.params().name(ns);
        let params_svc = make!(svc.params())?;
        let params_pub = params_svc
            .publisher_builder()
            .initial_max_slice_len(params_blob.len().max(1))
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port(name.clone(), "publisher")(&e))?;
        let mut sample = params_pub
            .loan_slice_uninit(params_blob.len())
            .map_err(|e| IoxError::publish(&name, e))?
            .write_from_slice(params_blob);
        *sample.user_header_mut() = BlobHeader {
            len: params_blob.len() as u64,
        };
        sample.send().map_err(|e| IoxError::publish(&name, e))?;

        let mut sector_svcs = Vec::with_capacity(sectors);
        let mut sector_pubs = Vec::with_capacity(sectors);
        for s in 0..sectors {
            let spec = svc.sector(s);
            let sector = make!(spec)?;
            sector_pubs.push(
                sector
                    .publisher_builder()
                    .initial_max_slice_len(sector_capacity)
                    .max_loaned_samples(1)
                    .create()
                    .map_err(|e| port(spec.name(ns), "publisher")(&e))?,
            );
            sector_svcs.push(sector);
        }

        // States: N publishers in buckets, one subscriber (the coordinator).
        let buckets = iox::state_buckets(n);
        let mut state_svcs = Vec::with_capacity(buckets);
        let mut state_subs = Vec::with_capacity(buckets);
        for b in 0..buckets {
            let spec = svc.states(b);
            let states = make!(spec)?;
            state_subs.push(
                states
                    .subscriber_builder()
                    .create()
                    .map_err(|e| port(spec.name(ns), "subscriber")(&e))?,
            );
            state_svcs.push(states);
        }

        let t_states = t0.elapsed();
        // The wake page, if the run uses it, exists before `ready` tells agents to open.
        let wake = match shape.wakeup {
            Wakeup::Socket => None,
            Wakeup::Shm => Some(WakePage::create(&ns.root(), resume)?),
        };
        // The ready event comes last: an agent that can open it knows every other service
        // exists.
        let ready_ev = make!(svc.ready())?;
        let ready_listener = ready_ev
            .listener_builder()
            .create()
            .map_err(|e| port(svc.ready().name(ns), "listener")(&e))?;

        let waitset = iox::waitset::attach_once(&ready_listener, &svc.ready().name(ns))?;
        // start-up breakdown (RINGSWARM_LOG=crate::iox::world=debug)
        tracing::debug!(
            agents = n_agents,
            sectors,
            until_states_us = t_states.as_micros() as u64,
            total_us = t0.elapsed().as_micros() as u64,
            "services created"
        );
        let names = Names {
            tick: ns.service_name(names::TICK),
            tick_event: format!("{} (event)", ns.service_name(names::TICK)),
            fields: ns.service_name(names::FIELDS),
            params: ns.service_name(names::PARAMS),
            ready: ns.service_name(names::READY),
            sectors: (0..sectors)
                .map(|s| ns.service_name(&names::sector(s)))
                .collect(),
            states: (0..buckets)
                .map(|b| ns.service_name(&names::states(b)))
                .collect(),
        };
        Ok(Self {
            ready_listener,
            waitset,
            tick_notifier,
            tick_pub,
            fields_pub,
            params_pub,
            sector_pubs,
            state_subs,
            _tick_svc: tick_svc,
            _tick_ev: tick_ev,
            _fields_svc: fields_svc,
            _params_svc: params_svc,
            _sector_svcs: sector_svcs,
            state_svcs,
            _ready_ev: ready_ev,
            _node: node,
            ns: ns.clone(),
            names,
            shape,
            wake,
            seen: vec![0; n],
            round: 0,
            dirty: vec![false; buckets],
            stats: WorldStats::default(),
        })
    }

    pub fn shape(&self) -> RunShape {
        self.shape
    }

    pub fn stats(&self) -> WorldStats {
        self.stats
    }

    /// Agents whose publisher is currently attached to the states services.
    pub fn connected_agents(&self) -> usize {
        use iceoryx2::prelude::PortFactory as _;
        self.state_svcs
            .iter()
            .map(|s| s.dynamic_config().number_of_publishers())
            .sum()
    }

    /// Collects states with `state.tick == state_tick` into `out` until `expect` distinct
    /// agents answered or `deadline` passed. States of earlier ticks are appended too (not
    /// counted): a straggler's catch-up or a joining agent's first state. [`WorldLink::collect_states`] is this with
    /// `tick + 1`; the initial states (tick 0, before any tick was published) use it directly.
    ///
    /// Blocks on the `ready` listener (a timed wait); it never spins. The ids in the events say
    /// which `states/<b>` buckets to drain, so only those are scanned.
    pub fn collect_states_for(
        &mut self,
        state_tick: u64,
        expect: usize,
        deadline: Instant,
        out: &mut Vec<AgentState>,
    ) -> Result<(), IoxError> {
        self.round += 1;
        let round = self.round;
        let mut got = 0usize;
        let n = self.shape.n_agents;
        let buckets = self.state_subs.len();
        // The first pass drains what arrived before the call: every bucket, because events
        // consumed by an earlier call may have left states behind.
        self.dirty.iter_mut().for_each(|d| *d = true);
        loop {
            // Consume the events *before* draining, so a state published after the drain
            // leaves an event (a readable socket) that wakes the next wait. With the wake
            // page, its counter is read before the drain for the same reason, and every bucket
            // is drained (the counter names no agent).
            let (ready_seen, delivered) = match &self.wake {
                Some(w) => {
                    self.dirty.iter_mut().for_each(|d| *d = true);
                    (w.ready_seen(), 0)
                }
                None => {
                    let dirty = &mut self.dirty;
                    let delivered =
                        iox::waitset::drain(&self.ready_listener, &self.names.ready, |id| {
                            let id = id.as_value();
                            if id < n {
                                dirty[iox::state_bucket(id as u32, buckets)] = true;
                            }
                        })?;
                    (0, delivered)
                }
            };
            // Late joiners: a subscriber created after the last send gets the history only
            // when the publisher updates its connections. Cheap when nothing changed.
            self.params_pub
                .update_connections()
                .map_err(|e| IoxError::publish(&self.names.params, e))?;
            for (b, sub) in self.state_subs.iter().enumerate() {
                if !std::mem::take(&mut self.dirty[b]) {
                    continue;
                }
                loop {
                    let sample = sub
                        .receive()
                        .map_err(|e| IoxError::receive(&self.names.states[b], e))?;
                    let Some(sample) = sample else { break };
                    let st = *sample.payload();
                    drop(sample);
                    let id = st.id as usize;
                    if id >= n {
                        self.stats.states_bad_id += 1;
                    } else if state_tick != ringswarm_proto::msg::ANY_TICK && st.tick < state_tick {
                        // a straggler catching up, or a (re)joining agent: passed on (its
                        // position is the newest the world has), not counted as an answer
                        self.stats.states_late += 1;
                        out.push(st);
                    } else if st.tick != state_tick && state_tick != ringswarm_proto::msg::ANY_TICK
                        || self.seen[id] == round
                    {
                        self.stats.states_discarded += 1;
                    } else {
                        self.seen[id] = round;
                        out.push(st);
                        got += 1;
                        self.stats.states_collected += 1;
                    }
                }
            }
            if got >= expect {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(());
            }
            // A drain that delivered events may have left the next answer's wake-up unsent
            // (`iox::waitset`): drain again before blocking.
            if delivered > 0 {
                continue;
            }
            // Block in the wait set until the `ready` socket is readable; the drain at the top
            // of the loop then marks the buckets of the ids it delivers.
            // a signal interrupting the wait is a spurious wake-up (`fired` false)
            let fired = match &self.wake {
                // only the answer that completes the round wakes the world
                Some(w) => w.wait_answers(ready_seen, expect - got, deadline - now)?,
                None => iox::waitset::wait_once(&self.waitset, deadline - now, &self.names.ready)?,
            };
            if fired {
                self.stats.wakeups += 1;
            } else {
                self.stats.timeouts += 1;
            }
        }
    }
}

impl WorldLink for IoxWorld {
    type Error = IoxError;

    /// Writes the header and the four arrays (vd, fhat_rhod, pd, jd) as one slice.
    fn publish_fields(&mut self, fields: &Arc<MissionFields>) -> Result<(), IoxError> {
        let name = &self.names.fields;
        let grid = self.shape.grid;
        let arrays = [&fields.vd, &fields.fhat_rhod, &fields.pd, &fields.jd];
        if let Some(bad) = arrays.iter().find(|a| a.len() != grid) {
            return Err(IoxError::publish(
                name,
                format!(
                    "field of {} values, service is sized for grid {grid}",
                    bad.len()
                ),
            ));
        }
        let sample = self
            .fields_pub
            .loan_slice_uninit(4 * grid)
            .map_err(|e| IoxError::publish(name, e))?;
        let mut sample = sample.write_from_fn(|i| arrays[i / grid][i % grid]);
        *sample.user_header_mut() = FieldsHeader {
            version: fields.version,
            tick: fields.tick,
            x_c: fields.x_c,
            n_live: fields.n_live,
            grid: grid as u32,
        };
        sample.send().map_err(|e| IoxError::publish(name, e))?;
        Ok(())
    }

    /// Sector snapshots first (each stamped with the tick), then the tick sample, then the
    /// event: an agent woken by the event finds the snapshots of that tick already delivered.
    fn publish_tick(&mut self, tick: &Tick, sectors: &[Vec<SectorEntry>]) -> Result<(), IoxError> {
        if sectors.len() != self.sector_pubs.len() {
            return Err(IoxError::publish(
                &self.ns.service_name("sector"),
                format!(
                    "{} snapshots for {} sector services",
                    sectors.len(),
                    self.sector_pubs.len()
                ),
            ));
        }
        // A late joiner's fields subscriber gets the newest fields (history) now, before the
        // tick that needs them; sends update connections themselves, so the rest is covered.
        self.fields_pub
            .update_connections()
            .map_err(|e| IoxError::publish(&self.names.fields, e))?;
        for ((publ, entries), name) in self
            .sector_pubs
            .iter()
            .zip(sectors)
            .zip(&self.names.sectors)
        {
            let mut sample = publ
                .loan_slice_uninit(entries.len())
                .map_err(|e| IoxError::publish(name, e))?
                .write_from_slice(entries);
            *sample.user_header_mut() = tick.tick;
            sample.send().map_err(|e| IoxError::publish(name, e))?;
        }
        self.tick_pub
            .send_copy(*tick)
            .map_err(|e| IoxError::publish(&self.names.tick, e))?;
        match &self.wake {
            // one FUTEX_WAKE for all N agents
            Some(w) => {
                w.wake_all()?;
            }
            None => {
                self.tick_notifier
                    .notify()
                    .map_err(|e| IoxError::publish(&self.names.tick_event, e))?;
            }
        }
        Ok(())
    }

    /// Agents publish the state for the next tick (x(k+1) after tick k), so this waits for
    /// `state.tick == tick + 1`. `tick = u64::MAX` wraps to 0 and so selects the initial states
    /// agents publish before any tick (the runtime's `INITIAL`).
    fn collect_states(
        &mut self,
        tick: u64,
        expect: usize,
        deadline: Instant,
        out: &mut Vec<AgentState>,
    ) -> Result<(), IoxError> {
        let state_tick = if tick == ringswarm_proto::msg::ANY_TICK {
            tick
        } else {
            tick.wrapping_add(1)
        };
        self.collect_states_for(state_tick, expect, deadline, out)
    }

    fn agent_liveness(&mut self) -> Result<Option<AgentLiveness>, IoxError> {
        self.ns.agent_liveness().map(Some)
    }

    fn cleanup_dead(&mut self) -> Result<usize, IoxError> {
        self.ns.cleanup_dead_nodes().map(|v| v.len())
    }
}
