//! The agent's side of the iceoryx2 transport (ARCHITECTURE.md, "iceoryx2 services"): opens the services the coordinator
//! created (see `crate::iox::world`) and implements [`AgentLink`] on them.
//!
//! Sensing by sectors: the agent holds a subscriber only for the sectors it needs. iceoryx2
//! delivers a sample to a subscriber only if the subscriber existed when the publisher sent
//! (or last updated its connections), so a subscriber created after the world published tick
//! k's snapshots gets nothing for tick k. The link therefore subscribes *ahead*: each
//! [`AgentLink::publish_state`] ensures subscribers for the sector of the published position
//! and its two neighbours (sectors are at least r_s wide, so that is a superset of what the
//! sensing arc can touch at that position), before the world can publish the next tick. A
//! subscriber neither requested nor covered that way for 1000 consecutive `read_sectors`
//! calls is dropped. Connections therefore grow as N·3, not N·S.
//!
//! Waiting for a tick (ARCHITECTURE.md, "Processes", "Timing"): the `tick` listener is attached once, at open, to a
//! [`WaitSet`] (epoll on Linux) and is only ever drained with the non-blocking
//! `Listener::try_wait`. iceoryx2's listener is a Unix datagram socket whose blocking mode is
//! switched per call: a `timed_wait` sets it blocking (2 `fcntl`) with a receive timeout (1
//! `setsockopt`), and every drain sets it non-blocking again (2 `fcntl`) — seven system calls
//! per wait where epoll needs one. With the socket left non-blocking for good, a tick costs
//! the agent `epoll_wait` + one `recvfrom` (the wake-up datagram) + one `sendto` (`ready`, skipped
//! when the coordinator has not yet drained an earlier one).
//!
//! iceoryx2 ports are not `Send`: open an [`IoxAgent`] on the thread that uses it.
use crate::iox::wake::WakePage;
use crate::iox::{self, names, IoxError, RunNamespace, RunShape, Services, Wakeup};
use crate::seam::{self, AgentLink};
use iceoryx2::node::Node;
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, PortFactory as _};
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use iceoryx2::waitset::WaitSet;
use ringswarm_proto::msg::{
    AgentState, BlobHeader, FieldsHeader, MissionFields, SectorEntry, Tick,
};
use std::f64::consts::{PI, TAU};
use std::sync::Arc;
use std::time::{Duration, Instant};

type PubSub<T, H = ()> = publish_subscribe::PortFactory<ipc::Service, T, H>;

/// Pause between attempts to open a run whose services do not exist yet.
const OPEN_RETRY: Duration = Duration::from_millis(10);
/// Pause between polls for the mission parameters.
const PARAMS_POLL: Duration = Duration::from_millis(10);
/// How often an agent waiting for its parameters re-announces itself on `ready`.
const HELLO_EVERY: Duration = Duration::from_millis(100);
/// `read_sectors` calls after which an unused sector subscriber is dropped.
pub const SECTOR_IDLE_CALLS: u64 = 1000;

/// Counters of the agent's side of the link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Requested sectors whose newest snapshot was not of the newest tick seen (nothing was
    /// appended for them).
    pub missing_sectors: u64,
    /// Sector subscribers held now, created in total, and dropped for being idle.
    pub sector_subscribers: usize,
    pub sector_subscribes: u64,
    pub sector_drops: u64,
    /// Tick samples and fields samples received.
    pub ticks_received: u64,
    pub fields_received: u64,
    /// Wait-set wake-ups with an event and by timeout (or signal) inside `wait_tick`.
    pub wakeups: u64,
    pub timeouts: u64,
}

/// Service names, built once (error messages only: nothing is formatted per tick).
struct Names {
    tick: String,
    fields: String,
    params: String,
    states: String,
    ready: String,
}

struct SectorSlot {
    /// The newest snapshot (its user header is its tick), held until a newer one replaces it,
    /// so the law reads the entries where the world wrote them instead of a copy. It keeps one
    /// of the publisher's chunks borrowed: the sector services allow each subscriber two (one
    /// held, one being received; `Services::sector`). Declared before `sub`, so it is released
    /// first.
    held: Option<Sample<ipc::Service, [SectorEntry], u64>>,
    sub: Subscriber<ipc::Service, [SectorEntry], u64>,
    /// `read_sectors` call count when the sector was last requested or prefetched.
    used: u64,
}

impl SectorSlot {
    /// The held snapshot's entries if it is of tick `newest`.
    fn current(&self, newest: Option<u64>) -> Option<&[SectorEntry]> {
        self.held
            .as_ref()
            .filter(|h| newest == Some(*h.user_header()))
            .map(|h| h.payload())
    }
}

/// One agent's iceoryx2 endpoint. Fields are declared ports first, factories next and the
/// node last, so they drop in that order.
pub struct IoxAgent {
    tick_listener: Listener<ipc::Service>,
    /// Holds `tick_listener`'s socket in its epoll set from open to drop (module docs).
    waitset: WaitSet<ipc::Service>,
    tick_sub: Subscriber<ipc::Service, Tick, ()>,
    fields_sub: Subscriber<ipc::Service, [f64], FieldsHeader>,
    params_sub: Option<Subscriber<ipc::Service, [u8], BlobHeader>>,
    state_pub: Publisher<ipc::Service, AgentState, ()>,
    ready: Notifier<ipc::Service>,
    slots: Vec<Option<SectorSlot>>,
    sector_svcs: Vec<Option<PubSub<[SectorEntry], u64>>>,
    params_svc: PubSub<[u8], BlobHeader>,
    _services: Factories,
    node: Node<ipc::Service>,
    ns: RunNamespace,
    names: Names,
    id: u32,
    shape: RunShape,
    newest_tick: Option<Tick>,
    calls: u64,
    stats: LinkStats,
    /// `runtime.wakeup = "shm"` (the run's tick service says): the futex page that replaces
    /// the `tick` listener and the `ready` notify (`iox::wake`).
    wake: Option<WakePage>,
}

/// Factories kept only so the services stay open for the agent's lifetime.
struct Factories {
    _tick: PubSub<Tick>,
    _tick_ev: event::PortFactory<ipc::Service>,
    _fields: PubSub<[f64], FieldsHeader>,
    _states: PubSub<AgentState>,
    _ready: event::PortFactory<ipc::Service>,
}

/// Whether a failed open attempt may succeed later (the coordinator is still creating).
enum Attempt {
    Retry(IoxError),
    Fatal(IoxError),
}

fn pubsub_retry(e: &PublishSubscribeOpenError) -> bool {
    matches!(
        e,
        PublishSubscribeOpenError::DoesNotExist
            | PublishSubscribeOpenError::IsMarkedForDestruction
            | PublishSubscribeOpenError::ServiceInCorruptedState
            | PublishSubscribeOpenError::HangsInCreation
            | PublishSubscribeOpenError::InternalFailure
            | PublishSubscribeOpenError::Interrupt
    )
}

fn event_retry(e: &EventOpenError) -> bool {
    matches!(
        e,
        EventOpenError::DoesNotExist
            | EventOpenError::IsMarkedForDestruction
            | EventOpenError::ServiceInCorruptedState
            | EventOpenError::HangsInCreation
            | EventOpenError::InternalFailure
            | EventOpenError::Interrupt
    )
}

fn classify<E: std::fmt::Display>(name: &str, e: E, retry: bool) -> Attempt {
    let err = IoxError::open(name, e);
    if retry {
        Attempt::Retry(err)
    } else {
        Attempt::Fatal(err)
    }
}

struct Opened {
    services: Factories,
    params_svc: PubSub<[u8], BlobHeader>,
    shape: RunShape,
    tick_listener: Listener<ipc::Service>,
    tick_sub: Subscriber<ipc::Service, Tick, ()>,
    fields_sub: Subscriber<ipc::Service, [f64], FieldsHeader>,
    params_sub: Subscriber<ipc::Service, [u8], BlobHeader>,
    state_pub: Publisher<ipc::Service, AgentState, ()>,
    ready: Notifier<ipc::Service>,
}

fn try_open(
    node: &Node<ipc::Service>,
    ns: &RunNamespace,
    id: u32,
    n_agents: usize,
) -> Result<Opened, Attempt> {
    let fatal = Attempt::Fatal;
    let svc = Services::for_agents(n_agents);
    // Opening: a service that does not exist yet (or is half created) may appear later.
    let pubsub = |name: String| {
        move |e: PublishSubscribeOpenError| {
            let r = pubsub_retry(&e);
            classify(&name, e, r)
        }
    };
    let event = |name: String| {
        move |e: EventOpenError| {
            let r = event_retry(&e);
            classify(&name, e, r)
        }
    };
    // `ready` is created last by the coordinator: once it opens, every other service exists.
    let spec = svc.ready();
    let ready_ev = spec
        .builder(node, ns)
        .map_err(fatal)?
        .open()
        .map_err(event(spec.name(ns)))?;
    let spec = svc.tick();
    let tick_name = spec.name(ns);
    let tick = spec
        .builder(node, ns)
        .map_err(fatal)?
        .open_with_attributes(&RunShape::verifier(n_agents).map_err(fatal)?)
        .map_err(pubsub(tick_name.clone()))?;
    let shape = RunShape::from_attributes(tick.attributes()).map_err(fatal)?;
    let spec = svc.tick_event();
    let tick_ev = spec
        .builder(node, ns)
        .map_err(fatal)?
        .open()
        .map_err(event(format!("{} (event)", spec.name(ns))))?;
    let spec = svc.fields();
    let fields_name = spec.name(ns);
    let fields = spec
        .builder(node, ns)
        .map_err(fatal)?
        .open()
        .map_err(pubsub(fields_name.clone()))?;
    let spec = svc.params();
    let params_name = spec.name(ns);
    let params = spec
        .builder(node, ns)
        .map_err(fatal)?
        .open()
        .map_err(pubsub(params_name.clone()))?;
    let spec = svc.states(iox::state_bucket(id, iox::state_buckets(n_agents)));
    let states_name = spec.name(ns);
    let states = spec
        .builder(node, ns)
        .map_err(fatal)?
        .open()
        .map_err(pubsub(states_name.clone()))?;

    // Ports: failures here are not transient (e.g. more agents than the run was sized for).
    let port = |name: &str, port: &'static str, e: &dyn std::fmt::Display| {
        Attempt::Fatal(IoxError::port(name, port, e))
    };
    let tick_sub = tick
        .subscriber_builder()
        .create()
        .map_err(|e| port(&tick_name, "subscriber", &e))?;
    let tick_listener = tick_ev
        .listener_builder()
        .create()
        .map_err(|e| port(&tick_name, "listener", &e))?;
    let fields_sub = fields
        .subscriber_builder()
        .create()
        .map_err(|e| port(&fields_name, "subscriber", &e))?;
    let params_sub = params
        .subscriber_builder()
        .create()
        .map_err(|e| port(&params_name, "subscriber", &e))?;
    let state_pub = states
        .publisher_builder()
        .max_loaned_samples(1)
        .create()
        .map_err(|e| port(&states_name, "publisher", &e))?;
    let ready = ready_ev
        .notifier_builder()
        .default_event_id(EventId::new(id as usize))
        .create()
        .map_err(|e| port(&svc.ready().name(ns), "notifier", &e))?;
    Ok(Opened {
        services: Factories {
            _tick: tick,
            _tick_ev: tick_ev,
            _fields: fields,
            _states: states,
            _ready: ready_ev,
        },
        params_svc: params,
        shape,
        tick_listener,
        tick_sub,
        fields_sub,
        params_sub,
        state_pub,
        ready,
    })
}

impl IoxAgent {
    /// Opens agent `id`'s endpoint in the run `ns` (node `agent-<id>`), retrying every 10 ms
    /// until the coordinator has created the services or `timeout` passed. The run must have
    /// been created for `n_agents` agents (checked against the coordinator's attributes).
    pub fn open(
        ns: &RunNamespace,
        id: u32,
        n_agents: usize,
        timeout: Duration,
    ) -> Result<Self, IoxError> {
        if id as usize >= n_agents {
            return Err(IoxError::open(
                &ns.service_name(names::READY),
                format!("agent id {id} out of range 0..{n_agents}"),
            ));
        }
        let t0 = Instant::now();
        let deadline = t0 + timeout;
        let node = ns.node(&iox::agent_node_name(id))?;
        let t_node = t0.elapsed();
        let mut attempts = 0u32;
        let opened = loop {
            attempts += 1;
            match try_open(&node, ns, id, n_agents) {
                Ok(o) => break o,
                Err(Attempt::Fatal(e)) => return Err(e),
                Err(Attempt::Retry(e)) => {
                    let now = Instant::now();
                    if now >= deadline {
                        return Err(match e {
                            IoxError::OpenService { name, reason } => IoxError::OpenService {
                                name,
                                reason: format!("{reason} (gave up after {timeout:?})"),
                            },
                            other => other,
                        });
                    }
                    std::thread::sleep(OPEN_RETRY.min(deadline - now));
                }
            }
        };
        let t_open = t0.elapsed();
        let sectors = opened.shape.sectors;
        // created by the world before `ready`, which this agent could open: it exists
        let wake = match opened.shape.wakeup {
            Wakeup::Socket => None,
            Wakeup::Shm => Some(WakePage::open(&ns.root())?),
        };
        let waitset =
            iox::waitset::attach_once(&opened.tick_listener, &ns.service_name(names::TICK))?;
        // start-up breakdown (RINGSWARM_LOG=crate::iox::agent=debug)
        tracing::debug!(
            agent = id,
            node_us = t_node.as_micros() as u64,
            services_and_ports_us = (t_open - t_node).as_micros() as u64,
            attempts,
            "opened"
        );
        let states = names::states(iox::state_bucket(id, iox::state_buckets(n_agents)));
        let names = Names {
            tick: ns.service_name(names::TICK),
            fields: ns.service_name(names::FIELDS),
            params: ns.service_name(names::PARAMS),
            states: ns.service_name(&states),
            ready: ns.service_name(names::READY),
        };
        Ok(Self {
            tick_listener: opened.tick_listener,
            waitset,
            tick_sub: opened.tick_sub,
            fields_sub: opened.fields_sub,
            params_sub: Some(opened.params_sub),
            state_pub: opened.state_pub,
            ready: opened.ready,
            slots: (0..sectors).map(|_| None).collect(),
            sector_svcs: (0..sectors).map(|_| None).collect(),
            params_svc: opened.params_svc,
            _services: opened.services,
            node,
            ns: ns.clone(),
            names,
            id,
            shape: opened.shape,
            newest_tick: None,
            calls: 0,
            stats: LinkStats::default(),
            wake,
        })
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    /// N, S and M as the coordinator created the run.
    pub fn shape(&self) -> RunShape {
        self.shape
    }

    pub fn stats(&self) -> LinkStats {
        LinkStats {
            sector_subscribers: self.slots.iter().flatten().count(),
            ..self.stats
        }
    }

    /// The mission-parameter blob (bincode), waiting up to `timeout`.
    ///
    /// The blob is published once, with history; iceoryx2 hands the history to a subscriber
    /// that joined later only when the publisher next updates its connections, which the
    /// coordinator does on every `ready` wake-up. So while waiting, the agent announces itself
    /// on `ready` every 100 ms and polls every 10 ms (start-up only; no event exists for it).
    pub fn params(&mut self, timeout: Duration) -> Result<Vec<u8>, IoxError> {
        let name = self.ns.service_name(names::PARAMS);
        let deadline = Instant::now() + timeout;
        let sub = match self.params_sub.take() {
            Some(s) => s,
            None => self
                .params_svc
                .subscriber_builder()
                .create()
                .map_err(|e| IoxError::port(&name, "subscriber", e))?,
        };
        let ready_name = self.ns.service_name(names::READY);
        let mut last_hello: Option<Instant> = None;
        loop {
            if let Some(blob) = blob_of(&sub, &name)? {
                // kept: a restarted coordinator republishes, and a corrupted blob must not
                // replace the good one (`read_params`)
                self.params_sub = Some(sub);
                return Ok(blob);
            }
            let now = Instant::now();
            if now >= deadline {
                self.params_sub = Some(sub);
                return Err(IoxError::receive(
                    &name,
                    format!("no mission parameters within {timeout:?}"),
                ));
            }
            if last_hello.is_none_or(|t| now.duration_since(t) >= HELLO_EVERY) {
                match &self.wake {
                    Some(w) => w.hello()?,
                    None => {
                        self.ready
                            .notify()
                            .map_err(|e| IoxError::publish(&ready_name, e))?;
                    }
                }
                last_hello = Some(now);
            }
            std::thread::sleep(PARAMS_POLL.min(deadline - now));
        }
    }

    /// The node's name, for logs.
    pub fn node_name(&self) -> String {
        self.node.name().as_str().to_string()
    }

    /// Makes sure sector `s` has a subscriber and marks it used now.
    fn ensure_sector(&mut self, s: usize) -> Result<(), IoxError> {
        if let Some(slot) = self.slots.get_mut(s).and_then(Option::as_mut) {
            slot.used = self.calls;
            return Ok(());
        }
        let name = self.ns.service_name(&names::sector(s));
        if s >= self.shape.sectors {
            return Err(IoxError::open(
                &name,
                format!("sector index out of range 0..{}", self.shape.sectors),
            ));
        }
        if self.sector_svcs[s].is_none() {
            let svc = Services::for_agents(self.shape.n_agents)
                .sector(s)
                .builder(&self.node, &self.ns)?
                .open()
                .map_err(|e| IoxError::open(&name, e))?;
            self.sector_svcs[s] = Some(svc);
        }
        let Some(svc) = &self.sector_svcs[s] else {
            return Err(IoxError::open(&name, "service not open"));
        };
        let sub = svc
            .subscriber_builder()
            .create()
            .map_err(|e| IoxError::port(&name, "subscriber", e))?;
        self.slots[s] = Some(SectorSlot {
            held: None,
            sub,
            used: self.calls,
        });
        self.stats.sector_subscribes += 1;
        Ok(())
    }

    /// Subscribes ahead to every sector the sensing arc can touch from `x`: its own sector and
    /// both neighbours (each sector is ≥ r_s wide), or all of them when S ≤ 3. Same arithmetic
    /// as `Sectors::of`.
    fn prefetch(&mut self, x: f64) -> Result<(), IoxError> {
        let c = self.shape.sectors;
        if c <= 3 {
            for s in 0..c {
                self.ensure_sector(s)?;
            }
            return Ok(());
        }
        let width = TAU / c as f64;
        let own = (((x + PI) / width).floor() as usize).min(c - 1);
        for s in [(own + c - 1) % c, own, (own + 1) % c] {
            self.ensure_sector(s)?;
        }
        Ok(())
    }
}

impl IoxAgent {
    /// Receives the newest snapshot of each requested sector into its slot (subscribing to it
    /// if needed), counts in [`LinkStats::missing_sectors`] each one that is not of the newest
    /// tick seen by `wait_tick`, and drops the subscribers idle for [`SECTOR_IDLE_CALLS`]
    /// calls. Returns that newest tick.
    fn receive_sectors(&mut self, sectors: &[usize]) -> Result<Option<u64>, IoxError> {
        self.calls += 1;
        let newest = self.newest_tick.map(|t| t.tick);
        for &s in sectors {
            self.ensure_sector(s)?;
            let Some(slot) = self.slots[s].as_mut() else {
                continue;
            };
            while let Some(sample) = slot
                .sub
                .receive()
                .map_err(|e| IoxError::receive(&self.ns.service_name(&names::sector(s)), e))?
            {
                // the one held so far goes back to the publisher here
                slot.held = Some(sample);
            }
            if slot.current(newest).is_none() {
                self.stats.missing_sectors += 1;
            }
        }
        for slot in self.slots.iter_mut() {
            if slot
                .as_ref()
                .is_some_and(|sl| self.calls - sl.used >= SECTOR_IDLE_CALLS)
            {
                *slot = None;
                self.stats.sector_drops += 1;
            }
        }
        Ok(newest)
    }

    /// Sector `s`'s held snapshot if it is of tick `newest`.
    fn current(&self, s: usize, newest: Option<u64>) -> Option<&[SectorEntry]> {
        self.slots.get(s)?.as_ref()?.current(newest)
    }

    /// Takes every tick sample delivered so far; the newest is kept.
    fn receive_ticks(&mut self) -> Result<(), IoxError> {
        while let Some(s) = self
            .tick_sub
            .receive()
            .map_err(|e| IoxError::receive(&self.names.tick, e))?
        {
            self.newest_tick = Some(*s.payload());
            self.stats.ticks_received += 1;
        }
        Ok(())
    }

    /// [`AgentLink::wait_tick`] on the wake page: the tick word is read before the tick
    /// sample, so a tick published after the look changes the word and `FUTEX_WAIT` returns at
    /// once; otherwise the agent sleeps until the world's one `FUTEX_WAKE` or the timeout.
    fn wait_tick_shm(
        &mut self,
        after: Option<u64>,
        timeout: Duration,
    ) -> Result<Option<Tick>, IoxError> {
        let deadline = Instant::now() + timeout;
        loop {
            let seen = match &self.wake {
                Some(w) => w.tick_seen(),
                None => return Ok(None),
            };
            self.receive_ticks()?;
            if let Some(t) = self.newest_tick {
                if after.is_none_or(|a| t.tick > a) {
                    return Ok(Some(t));
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let moved = match &self.wake {
                Some(w) => w.wait_tick(seen, deadline - now)?,
                None => false,
            };
            if moved {
                self.stats.wakeups += 1;
            } else {
                self.stats.timeouts += 1;
            }
        }
    }

    /// Consumes the pending wake-ups of the `tick` listener without blocking (the socket
    /// stays non-blocking: no `fcntl`).
    fn drain_tick_events(&mut self) -> Result<usize, IoxError> {
        iox::waitset::drain(&self.tick_listener, &self.names.tick, |_| {})
    }
}

/// The newest blob on the params subscriber, if any. A sample whose length disagrees with its
/// header comes back empty: it cannot decode, so the caller rejects and counts it.
fn blob_of(
    sub: &Subscriber<ipc::Service, [u8], BlobHeader>,
    name: &str,
) -> Result<Option<Vec<u8>>, IoxError> {
    let mut newest = None;
    while let Some(sample) = sub.receive().map_err(|e| IoxError::receive(name, e))? {
        let want = sample.user_header().len;
        let blob = sample.payload();
        newest = Some(if want == blob.len() as u64 {
            blob.to_vec()
        } else {
            tracing::warn!("{name}: blob of {} bytes, header says {want}", blob.len());
            Vec::new()
        });
    }
    Ok(newest)
}

impl AgentLink for IoxAgent {
    type Error = IoxError;

    /// Blocks in the wait set (epoll, no spinning) until a tick newer than `after` arrives or
    /// `timeout` passes (`Ok(None)`).
    ///
    /// The tick sample is read first (shared memory, no system call); only if it is not new
    /// does the agent block. The wait set reports the listener readable while a wake-up
    /// datagram is pending (level-triggered), so a tick published between the read and the
    /// wait still wakes it. Wake-ups are drained with `try_wait` before the sample is read
    /// again or the agent blocks, and it blocks only after a drain that delivered nothing
    /// (`iox::waitset`), so a consumed event never hides a tick.
    fn wait_tick(
        &mut self,
        after: Option<u64>,
        timeout: Duration,
    ) -> Result<Option<Tick>, IoxError> {
        if self.wake.is_some() {
            return self.wait_tick_shm(after, timeout);
        }
        let deadline = Instant::now() + timeout;
        // what the last drain delivered; None: a wake-up fired (or none was looked for) since
        let mut last_drain: Option<usize> = None;
        loop {
            self.receive_ticks()?;
            if let Some(t) = self.newest_tick {
                if after.is_none_or(|a| t.tick > a) {
                    if last_drain.is_none() {
                        // found without consuming its wake-up: consume it now, or it would
                        // wake the next wait for nothing
                        self.drain_tick_events()?;
                    }
                    return Ok(Some(t));
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // block only after a drain that delivered nothing (`iox::waitset`): one that
            // delivered events may have left the next tick's wake-up unsent, and the tick it
            // announced is read first
            if last_drain != Some(0) {
                let delivered = self.drain_tick_events()?;
                last_drain = Some(delivered);
                if delivered > 0 {
                    continue;
                }
            }
            // a signal interrupting the wait is a spurious wake-up (`fired` false)
            let fired = iox::waitset::wait_once(&self.waitset, deadline - now, &self.names.tick)?;
            if fired {
                self.stats.wakeups += 1;
            } else {
                self.stats.timeouts += 1;
            }
            last_drain = None;
        }
    }

    /// The newest fields sample received since the last call, whatever its version: each
    /// sample is handed out once, so a corrupted or stale one is validated (and counted) once,
    /// by the agent, and never replaces the good one it holds.
    fn read_fields(&mut self, _have: Option<u64>) -> Result<Option<Arc<MissionFields>>, IoxError> {
        let mut newest = None;
        while let Some(s) = self
            .fields_sub
            .receive()
            .map_err(|e| IoxError::receive(&self.names.fields, e))?
        {
            newest = Some(Arc::new(MissionFields::from_sample(
                s.user_header(),
                s.payload(),
            )));
            self.stats.fields_received += 1;
        }
        Ok(newest)
    }

    /// Appends the newest snapshot of each requested sector, in the order requested, if it is
    /// of the newest tick seen by `wait_tick`; otherwise appends nothing for that sector and
    /// counts it in [`LinkStats::missing_sectors`].
    fn read_sectors(
        &mut self,
        sectors: &[usize],
        out: &mut Vec<SectorEntry>,
    ) -> Result<(), IoxError> {
        let newest = self.receive_sectors(sectors)?;
        let me = &*self;
        seam::append_sectors(sectors, out, |s| me.current(s, newest));
        Ok(())
    }

    /// [`AgentLink::read_sectors`]' entries without a copy when one sector is wanted (the
    /// held sample's payload, in shared memory), with one copy into `scratch` otherwise.
    fn sector_view<'a>(
        &'a mut self,
        sectors: &[usize],
        scratch: &'a mut Vec<SectorEntry>,
    ) -> Result<&'a [SectorEntry], IoxError> {
        let newest = self.receive_sectors(sectors)?;
        let me = &*self;
        Ok(seam::lend_sectors(sectors, scratch, |s| {
            me.current(s, newest)
        }))
    }

    /// A blob published on `params` since the last call (a truncated one comes back empty).
    fn missing_sectors(&self) -> u64 {
        self.stats.missing_sectors
    }

    fn read_params(&mut self) -> Result<Option<Vec<u8>>, IoxError> {
        match &self.params_sub {
            Some(sub) => blob_of(sub, &self.names.params),
            None => Ok(None),
        }
    }

    /// Publishes the state and signals `ready` with event id = agent id. Subscribes ahead to
    /// the sectors around the published position first (module docs), so they exist before the
    /// world publishes the tick that needs them.
    fn publish_state(&mut self, state: &AgentState) -> Result<(), IoxError> {
        self.prefetch(state.x)?;
        self.state_pub
            .send_copy(*state)
            .map_err(|e| IoxError::publish(&self.names.states, e))?;
        match &self.wake {
            Some(w) => w.answer()?,
            None => {
                self.ready
                    .notify()
                    .map_err(|e| IoxError::publish(&self.names.ready, e))?;
            }
        }
        Ok(())
    }
}
