//! The ends a bridge between hosts holds on a run's iceoryx2 services (ARCHITECTURE.md,
//! "Several hosts"), each opened from the same [`Services`] specs as the agents' and the world's:
//!
//! - [`IoxDownlink`]: on the coordinator's host, the hub's reading side. It opens the run's
//!   services as an agent would (node `bridge`: one subscriber on the tick, fields, parameters
//!   and every sector, a listener on the `tick` event, a `hello` notifier on `ready` until the
//!   parameters came) and yields what arrived: the newest tick, new fields, the newest snapshot
//!   of each sector as a borrowed slice.
//! - [`IoxStand`]: on the coordinator's host, what one remote agent would hold (node
//!   `agent-<id>`, its states publisher and `ready` notifier); dropping it drops the node, so
//!   the coordinator finds that agent dead as it would a local one.
//! - [`IoxReadyListener`], [`IoxReadyNotifier`]: on a remote host, where the bridge created the
//!   services as the coordinator would ([`IoxWorld`]), its own listener on `ready` (woken by the
//!   agents and by the bridge's Zenoh thread alike) and the notifier that thread wakes it with.
//!
//! iceoryx2 ports are not `Send`: open each of these on the thread that uses it.
//!
//! [`IoxWorld`]: super::world::IoxWorld
use crate::iox::{self, names, IoxError, RunNamespace, RunShape, Services};
use iceoryx2::node::Node;
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, PortFactory as _};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ringswarm_proto::msg::{AgentState, BlobHeader, FieldsHeader, SectorEntry, Tick};
use std::time::{Duration, Instant};

type PubSub<T, H = ()> = publish_subscribe::PortFactory<ipc::Service, T, H>;

/// Name of the node a hub's [`IoxDownlink`] and a remote bridge's [`IoxReadyListener`] run on.
pub const BRIDGE_NODE: &str = "bridge";
/// Name of the node a remote bridge's [`IoxReadyNotifier`] runs on (its Zenoh thread's).
pub const BRIDGE_WAKE_NODE: &str = "bridge-wake";
/// Pause between attempts to open a run whose services do not exist yet.
const OPEN_RETRY: Duration = Duration::from_millis(20);
/// How often [`IoxDownlink::params`] announces itself on `ready` while it polls.
const HELLO_EVERY: Duration = Duration::from_millis(100);

/// Service names, built once (error messages only: nothing is formatted per tick).
struct Names {
    tick: String,
    fields: String,
    params: String,
    ready: String,
    sectors: Vec<String>,
}

/// Mission fields as their sample carried them: the header and the 4·M values.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldsSample {
    pub header: FieldsHeader,
    pub data: Vec<f64>,
}

/// The newest snapshot of one sector: the tick in its header and a copy of its entries, the
/// copy's allocation reused from snapshot to snapshot.
#[derive(Debug, Clone, Default)]
struct SectorCopy {
    tick: Option<u64>,
    entries: Vec<SectorEntry>,
}

/// The hub's agent-like reading side of a run. Ports first, factories next, the node last
/// (drop order).
pub struct IoxDownlink {
    tick_listener: Listener<ipc::Service>,
    tick_sub: Subscriber<ipc::Service, Tick, ()>,
    fields_sub: Subscriber<ipc::Service, [f64], FieldsHeader>,
    params_sub: Subscriber<ipc::Service, [u8], BlobHeader>,
    sector_subs: Vec<Subscriber<ipc::Service, [SectorEntry], u64>>,
    /// Only until the parameters came ([`IoxDownlink::leave_ready`]).
    hello: Option<Notifier<ipc::Service>>,
    _tick: PubSub<Tick>,
    _tick_ev: event::PortFactory<ipc::Service>,
    _fields: PubSub<[f64], FieldsHeader>,
    _params: PubSub<[u8], BlobHeader>,
    _sectors: Vec<PubSub<[SectorEntry], u64>>,
    ready: Option<event::PortFactory<ipc::Service>>,
    _node: Node<ipc::Service>,
    names: Names,
    shape: RunShape,
    copies: Vec<SectorCopy>,
}

impl IoxDownlink {
    /// Opens the run's services for `n_agents` (node [`BRIDGE_NODE`]), retrying until `ready`
    /// exists (the coordinator creates it last) or `timeout` passed. Its `hello` notifier on
    /// `ready` signals with event id `hello_id` (one of the agents it stands for).
    pub fn open(
        ns: &RunNamespace,
        n_agents: usize,
        hello_id: u32,
        timeout: Duration,
    ) -> Result<Self, IoxError> {
        let n = n_agents;
        let node = ns.node(BRIDGE_NODE)?;
        let svc = Services::for_agents(n);
        let deadline = Instant::now() + timeout;
        let ready = loop {
            match svc.ready().builder(&node, ns)?.open() {
                Ok(r) => break r,
                Err(e) if Instant::now() < deadline => {
                    tracing::debug!("waiting for the run's services: {e}");
                    std::thread::sleep(OPEN_RETRY);
                }
                Err(e) => return Err(IoxError::open(&svc.ready().name(ns), e)),
            }
        };
        let open_err = |name: String| move |e: &dyn std::fmt::Display| IoxError::open(&name, e);
        let port_err = |name: String, p: &'static str| {
            move |e: &dyn std::fmt::Display| IoxError::port(&name, p, e)
        };
        let spec = svc.tick();
        let tick = spec
            .builder(&node, ns)?
            .open_with_attributes(&RunShape::verifier(n)?)
            .map_err(|e| open_err(spec.name(ns))(&e))?;
        let shape = RunShape::from_attributes(tick.attributes())?;
        let tick_ev = svc
            .tick_event()
            .builder(&node, ns)?
            .open()
            .map_err(|e| open_err(svc.tick_event().name(ns))(&e))?;
        let fields = svc
            .fields()
            .builder(&node, ns)?
            .open()
            .map_err(|e| open_err(svc.fields().name(ns))(&e))?;
        let params = svc
            .params()
            .builder(&node, ns)?
            .open()
            .map_err(|e| open_err(svc.params().name(ns))(&e))?;
        let mut sectors = Vec::with_capacity(shape.sectors);
        let mut sector_subs = Vec::with_capacity(shape.sectors);
        for s in 0..shape.sectors {
            let spec = svc.sector(s);
            let f = spec
                .builder(&node, ns)?
                .open()
                .map_err(|e| open_err(spec.name(ns))(&e))?;
            sector_subs.push(
                f.subscriber_builder()
                    .create()
                    .map_err(|e| port_err(spec.name(ns), "subscriber")(&e))?,
            );
            sectors.push(f);
        }
        let tn = svc.tick().name(ns);
        let service_names = Names {
            tick: tn.clone(),
            fields: svc.fields().name(ns),
            params: svc.params().name(ns),
            ready: svc.ready().name(ns),
            sectors: (0..shape.sectors)
                .map(|s| ns.service_name(&names::sector(s)))
                .collect(),
        };
        Ok(Self {
            tick_listener: tick_ev
                .listener_builder()
                .create()
                .map_err(|e| port_err(tn.clone(), "listener")(&e))?,
            tick_sub: tick
                .subscriber_builder()
                .create()
                .map_err(|e| port_err(tn.clone(), "subscriber")(&e))?,
            fields_sub: fields
                .subscriber_builder()
                .create()
                .map_err(|e| port_err(service_names.fields.clone(), "subscriber")(&e))?,
            params_sub: params
                .subscriber_builder()
                .create()
                .map_err(|e| port_err(service_names.params.clone(), "subscriber")(&e))?,
            sector_subs,
            hello: Some(
                ready
                    .notifier_builder()
                    .default_event_id(EventId::new(hello_id as usize))
                    .create()
                    .map_err(|e| port_err(service_names.ready.clone(), "notifier")(&e))?,
            ),
            _tick: tick,
            _tick_ev: tick_ev,
            _fields: fields,
            _params: params,
            _sectors: sectors,
            ready: Some(ready),
            _node: node,
            names: service_names,
            shape,
            copies: vec![SectorCopy::default(); shape.sectors],
        })
    }

    /// N, S and M as the coordinator created the run.
    pub fn shape(&self) -> RunShape {
        self.shape
    }

    /// The parameter blob, waiting up to `timeout`. As an agent does: the history reaches a
    /// late subscriber when the coordinator next updates its connections, which it does on
    /// each `ready` wake-up, so announce on `ready` every 100 ms while polling.
    pub fn params(&mut self, timeout: Duration) -> Result<Vec<u8>, IoxError> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut newest = None;
            while let Some(s) = self
                .params_sub
                .receive()
                .map_err(|e| IoxError::receive(&self.names.params, e))?
            {
                if s.user_header().len == s.payload().len() as u64 {
                    newest = Some(s.payload().to_vec());
                }
            }
            if let Some(b) = newest {
                return Ok(b);
            }
            if Instant::now() >= deadline {
                return Err(IoxError::NoParams {
                    name: self.names.params.clone(),
                    waited: timeout,
                });
            }
            self.hello
                .as_ref()
                .ok_or_else(|| IoxError::LeftReady {
                    name: self.names.ready.clone(),
                })?
                .notify()
                .map_err(|e| IoxError::publish(&self.names.ready, e))?;
            std::thread::sleep(HELLO_EVERY);
        }
    }

    /// Drops the `hello` notifier and this node's handle on `ready` (port first, then the
    /// service), once the parameters came. The coordinator sizes `ready` for N agents + 1
    /// world + `SLACK` nodes and notifiers; with K hubs the stands ([`IoxStand`]) alone already
    /// hold what the remote agents would (one node each), so a hub that kept its own would take
    /// K of the `SLACK` meant for restarted agents: nodes on `ready` = (N − R) + R + 1 = N + 1
    /// for any K.
    pub fn leave_ready(&mut self) {
        self.hello = None;
        self.ready = None;
    }

    /// Waits on the `tick` listener once, up to `timeout` (a signal ends the wait early, as a
    /// timeout does), then takes every tick sample delivered; the newest of them, if any. It
    /// blocks: never spins.
    pub fn wait_tick(&mut self, timeout: Duration) -> Result<Option<Tick>, IoxError> {
        match self.tick_listener.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => return Err(IoxError::wait(&self.names.tick, e)),
        }
        let mut newest = None;
        while let Some(s) = self
            .tick_sub
            .receive()
            .map_err(|e| IoxError::receive(&self.names.tick, e))?
        {
            newest = Some(*s.payload());
        }
        Ok(newest)
    }

    /// The newest fields sample delivered since the last call, if any.
    pub fn receive_fields(&mut self) -> Result<Option<FieldsSample>, IoxError> {
        let mut fields = None;
        while let Some(s) = self
            .fields_sub
            .receive()
            .map_err(|e| IoxError::receive(&self.names.fields, e))?
        {
            fields = Some(FieldsSample {
                header: *s.user_header(),
                data: s.payload().to_vec(),
            });
        }
        Ok(fields)
    }

    /// Takes every sector snapshot delivered since the last call: the newest of each sector
    /// replaces the one held ([`IoxDownlink::sector`]). Every sector is read, all S: cheap on
    /// one host, and a snapshot is then never missed for want of a subscriber made too late.
    pub fn receive_sectors(&mut self) -> Result<(), IoxError> {
        for ((sub, copy), name) in self
            .sector_subs
            .iter()
            .zip(&mut self.copies)
            .zip(&self.names.sectors)
        {
            while let Some(sample) = sub.receive().map_err(|e| IoxError::receive(name, e))? {
                copy.tick = Some(*sample.user_header());
                copy.entries.clear();
                copy.entries.extend_from_slice(sample.payload());
            }
        }
        Ok(())
    }

    /// Sector `s`'s newest snapshot received ([`IoxDownlink::receive_sectors`]): the tick in
    /// its header and its entries; `None` before any came, or for `s` out of 0..S.
    pub fn sector(&self, s: usize) -> Option<(u64, &[SectorEntry])> {
        let c = self.copies.get(s)?;
        Some((c.tick?, &c.entries))
    }
}

/// What a hub holds for one remote agent: what that agent would hold on this host (its node,
/// its states publisher, its `ready` notifier). Ports first, factories next, the node last.
pub struct IoxStand {
    ready: Notifier<ipc::Service>,
    states: Publisher<ipc::Service, AgentState, ()>,
    _svc: PubSub<AgentState>,
    _ready: event::PortFactory<ipc::Service>,
    _node: Node<ipc::Service>,
    states_name: String,
    ready_name: String,
}

impl IoxStand {
    /// Opens agent `id`'s ends in a run of `n_agents` (node `agent-<id>`, the states bucket of
    /// `id`, `ready` with event id `id`).
    pub fn open(ns: &RunNamespace, n_agents: usize, id: u32) -> Result<Self, IoxError> {
        let node = ns.node(&iox::agent_node_name(id))?;
        let svc = Services::for_agents(n_agents);
        let spec = svc.states(iox::state_bucket(id, iox::state_buckets(n_agents)));
        let (states_name, ready_name) = (spec.name(ns), svc.ready().name(ns));
        let states = spec
            .builder(&node, ns)?
            .open()
            .map_err(|e| IoxError::open(&states_name, e))?;
        let ready = svc
            .ready()
            .builder(&node, ns)?
            .open()
            .map_err(|e| IoxError::open(&ready_name, e))?;
        Ok(Self {
            ready: ready
                .notifier_builder()
                .default_event_id(EventId::new(id as usize))
                .create()
                .map_err(|e| IoxError::port(&ready_name, "notifier", e))?,
            states: states
                .publisher_builder()
                .max_loaned_samples(1)
                .create()
                .map_err(|e| IoxError::port(&states_name, "publisher", e))?,
            _svc: states,
            _ready: ready,
            _node: node,
            states_name,
            ready_name,
        })
    }

    /// Publishes and signals `st`. An error (e.g. while the coordinator is down) is the
    /// caller's to count: the agent would simply try again with its next state.
    pub fn publish(&self, st: &AgentState) -> Result<(), IoxError> {
        self.states
            .send_copy(*st)
            .map_err(|e| IoxError::publish(&self.states_name, e))?;
        self.ready
            .notify()
            .map_err(|e| IoxError::publish(&self.ready_name, e))?;
        Ok(())
    }
}

/// A listener of its own on a run's `ready` event (the service allows 1 + `SLACK`), on a node
/// of its own. Port first, then the service, the node last.
pub struct IoxReadyListener {
    listener: Listener<ipc::Service>,
    _ready: event::PortFactory<ipc::Service>,
    _node: Node<ipc::Service>,
    name: String,
}

impl IoxReadyListener {
    /// Opens `ready` of a run of `n_agents` on node `node` and a listener on it.
    pub fn open(ns: &RunNamespace, n_agents: usize, node: &str) -> Result<Self, IoxError> {
        let node = ns.node(node)?;
        let spec = Services::for_agents(n_agents).ready();
        let name = spec.name(ns);
        let ready = spec
            .builder(&node, ns)?
            .open()
            .map_err(|e| IoxError::open(&name, e))?;
        let listener = ready
            .listener_builder()
            .create()
            .map_err(|e| IoxError::port(&name, "listener", e))?;
        Ok(Self {
            listener,
            _ready: ready,
            _node: node,
            name,
        })
    }

    /// Blocks until a notification or `timeout` (a signal ends the wait early, as a timeout
    /// does), consuming what is pending; how many notifications it consumed.
    pub fn timed_wait(&self, timeout: Duration) -> Result<u64, IoxError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n),
            Err(ListenerWaitError::InterruptSignal) => Ok(0),
            Err(e) => Err(IoxError::wait(&self.name, e)),
        }
    }
}

/// A notifier of its own on a run's `ready` event, on a node of its own: wakes whoever
/// listens there with event id `id`. Port first, then the service, the node last.
pub struct IoxReadyNotifier {
    notifier: Notifier<ipc::Service>,
    _ready: event::PortFactory<ipc::Service>,
    _node: Node<ipc::Service>,
    name: String,
}

impl IoxReadyNotifier {
    /// Opens `ready` of a run of `n_agents` on node `node` and a notifier with event id `id`.
    pub fn open(ns: &RunNamespace, n_agents: usize, node: &str, id: u32) -> Result<Self, IoxError> {
        let node = ns.node(node)?;
        let spec = Services::for_agents(n_agents).ready();
        let name = spec.name(ns);
        let ready = spec
            .builder(&node, ns)?
            .open()
            .map_err(|e| IoxError::open(&name, e))?;
        let notifier = ready
            .notifier_builder()
            .default_event_id(EventId::new(id as usize))
            .create()
            .map_err(|e| IoxError::port(&name, "notifier", e))?;
        Ok(Self {
            notifier,
            _ready: ready,
            _node: node,
            name,
        })
    }

    pub fn notify(&self) -> Result<(), IoxError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| IoxError::publish(&self.name, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::iox::world::IoxWorld;
    use crate::seam::WorldLink;
    use ringswarm_proto::msg::{MissionFields, ANY_TICK};
    use std::sync::Arc;

    const WAIT: Duration = Duration::from_secs(5);

    /// Removes the run's resources even when an assertion fails half-way.
    struct Cleanup(RunNamespace);
    impl Drop for Cleanup {
        fn drop(&mut self) {
            let _ = self.0.remove_all();
        }
    }

    fn entry(id: u32, x: f64) -> SectorEntry {
        SectorEntry {
            id,
            x,
            ..SectorEntry::default()
        }
    }

    #[test]
    fn a_hub_reads_and_stands_in_as_an_agent_would() {
        let ns = RunNamespace::new(&format!("rl{}", std::process::id())).expect("ns");
        let _clean = Cleanup(ns.clone());
        let (n, sectors, grid) = (2, 3, 4);
        let blob = b"params".to_vec();
        let mut world = IoxWorld::create(&ns, n, sectors, grid, &blob).expect("world");
        let mut down = IoxDownlink::open(&ns, n, 1, WAIT).expect("downlink");
        assert_eq!(
            down.shape(),
            RunShape {
                n_agents: n,
                sectors,
                grid,
                wakeup: crate::iox::Wakeup::Socket,
            }
        );
        // the world hands the history to late subscribers when it updates its connections,
        // which collecting does
        let mut states = Vec::new();
        world
            .collect_states_for(ANY_TICK, 0, Instant::now(), &mut states)
            .expect("collect");
        assert_eq!(down.params(WAIT).expect("params"), blob);

        // a stand publishes as agent 1 would
        let stand = IoxStand::open(&ns, n, 1).expect("stand");
        let st = AgentState {
            id: 1,
            tick: 1,
            x: 0.25,
            ..AgentState::default()
        };
        stand.publish(&st).expect("publish");
        world
            .collect_states_for(1, 1, Instant::now() + WAIT, &mut states)
            .expect("collect");
        assert_eq!(states, vec![st]);

        // what the world publishes arrives as it was sent
        let fields = MissionFields {
            version: 3,
            tick: 1,
            n_live: 2,
            vd: vec![1.0; grid],
            fhat_rhod: vec![2.0; grid],
            pd: vec![3.0; grid],
            jd: vec![4.0; grid],
            ..MissionFields::default()
        };
        world.publish_fields(&Arc::new(fields)).expect("fields");
        let tick = Tick {
            tick: 1,
            ..Tick::default()
        };
        let snaps = vec![vec![entry(0, -1.0)], Vec::new(), vec![entry(1, 2.0)]];
        world.publish_tick(&tick, &snaps).expect("tick");
        assert_eq!(down.wait_tick(WAIT).expect("wait"), Some(tick));
        let f = down.receive_fields().expect("fields").expect("new fields");
        assert_eq!((f.header.version, f.data.len()), (3, 4 * grid));
        assert_eq!(f.data[grid], 2.0);
        assert_eq!(down.receive_fields().expect("fields"), None);
        down.receive_sectors().expect("sectors");
        for (s, want) in snaps.iter().enumerate() {
            assert_eq!(down.sector(s), Some((1, want.as_slice())), "sector {s}");
        }
        assert_eq!(down.sector(sectors), None);

        // once it left `ready`, the downlink cannot announce itself any more
        down.leave_ready();
        assert!(matches!(
            down.params(Duration::from_millis(50)),
            Err(IoxError::LeftReady { .. })
        ));
    }

    #[test]
    fn a_ready_notifier_wakes_a_ready_listener() {
        let ns = RunNamespace::new(&format!("rw{}", std::process::id())).expect("ns");
        let _clean = Cleanup(ns.clone());
        let _world = IoxWorld::create(&ns, 2, 1, 4, b"p").expect("world");
        let listener = IoxReadyListener::open(&ns, 2, BRIDGE_NODE).expect("listener");
        let notifier = IoxReadyNotifier::open(&ns, 2, BRIDGE_WAKE_NODE, 1).expect("notifier");
        assert_eq!(
            listener
                .timed_wait(Duration::from_millis(10))
                .expect("wait"),
            0
        );
        notifier.notify().expect("notify");
        assert!(listener.timed_wait(WAIT).expect("wait") >= 1);
    }
}
