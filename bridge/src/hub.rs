//! The coordinator's host side. The hub opens the run's iceoryx2 services as an agent would and
//! stands in for the remote agents:
//!
//! - **down** (this thread): woken by the `tick` event, it reads the tick, any new fields and
//!   the snapshots of every sector (all S locally: cheap, and a snapshot is then never missed
//!   for want of a subscriber made too late), and sends one [`Down::Tick`] carrying only the
//!   sectors the remote host asked for;
//! - **up** (a thread of its own): per remote agent an iceoryx2 node `agent-<id>` with a states
//!   publisher and a `ready` notifier, exactly what that agent would hold; each [`Up::States`]
//!   is published and signalled as the agent would, and the host's wanted sectors are stored
//!   before, so the next tick carries them. [`Up::Gone`] drops that agent's node: the
//!   coordinator then finds it dead as it would a local agent.
//! - **a lost host** ([`crate::watch`]: its bridge's liveliness token withdrawn, or nothing
//!   heard for the host timeout): every node it stood in for is dropped at once, the hub says
//!   `host_lost` on stdout and relays nothing more to that host. The coordinator finds its
//!   agents dead and the run goes on with the others.
//! - **several remote hosts**: one hub per host, each with its own endpoint, credentials file,
//!   join, seal and watch; they share only the run's iceoryx2 services, where each reads as
//!   one agent would (K hubs stand for at least K remote agents, so the readers stay within
//!   N) and holds the stands of its own ids, leaving `ready` once the parameters came
//!   ([`Downlink::leave_ready`]): the coordinator's service sizes hold for any number of hubs,
//!   and one lost host drops only its own agents.
//! - **the coordinator's death** does not end the hub: its ports stay open on the services
//!   the agents hold, and a resumed coordinator (`--resume`) publishes on them again.
//!
//! The coordinator publishes the next tick only after every state is in, so the wanted set a
//! tick is sent with is the one its states came with.
use crate::creds::Credentials;
use crate::seal::{Dir, Seal};
use crate::watch::{HostWatch, Lost};
use crate::wire::{self, Down, FieldsSnap, Hello, SectorSnap, Up, Welcome, BRIDGE_PROTO};
use crate::{keys, zconf, BridgeError};
use iceoryx2::node::Node;
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, PortFactory as _};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ringswarm_proto::msg::{AgentState, BlobHeader, FieldsHeader, SectorEntry, Tick};
use ringswarm_proto::scenario::Scenario;
use ringswarm_transport::iox::{self, names, IoxError, RunNamespace, RunShape, Services};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};
use zenoh::Wait;

type PubSub<T, H = ()> = publish_subscribe::PortFactory<ipc::Service, T, H>;

/// How often a blocked wait looks up from its wait (to notice a stop).
const WAKE: Duration = Duration::from_millis(250);
/// How long the hub stays after relaying the stop tick, so it reaches the remote host.
const LINGER: Duration = Duration::from_millis(500);
/// After the stop tick, how long it waits for the remote agents' exit reports: the remote
/// bridge waits up to 3 s for its agents to end (`replay::STOP_GRACE`), then up to 4 s for
/// the reports on stdin, so 9 s covers the slowest clean end (1.5 s and 5 s proved too short
/// on a loaded 2-core machine in free mode). The wait ends as soon as they arrive. The
/// coordinator's host launcher gives the hub this plus its grace (`launch` `HUB_END`).
const EXITS_WAIT: Duration = Duration::from_secs(9);

/// What `ringswarm-bridge hub` is told.
#[derive(Debug, Clone)]
pub struct HubOptions {
    pub run: String,
    pub n_agents: usize,
    /// The agent ids that run on the remote host.
    pub remote: Vec<u32>,
    pub listen: String,
    /// The run's scenario file (for the remote host's launcher).
    pub scenario: PathBuf,
    /// `user:password`, also the Zenoh dictionary of accepted users.
    pub credentials: PathBuf,
    /// How long to wait for the run's services and parameters.
    pub open_timeout: Duration,
    /// Nothing heard from the remote host this long ⇒ it is lost ([`crate::watch`]).
    pub host_timeout: Duration,
}

/// One JSON line on stdout for the launcher (`listening`, `joined`, `host_lost`, `stopped`).
fn report(v: serde_json::Value) {
    println!("{v}");
}

/// Runs the hub until the coordinator's stop tick has been relayed.
pub fn run(o: &HubOptions) -> Result<(), BridgeError> {
    let ns = RunNamespace::new(&o.run)?;
    let creds = Credentials::load(&o.credentials)?;
    let scenario_toml = Scenario::load(&o.scenario)?.to_toml_string();
    if o.remote.iter().any(|&id| id as usize >= o.n_agents) || o.remote.is_empty() {
        return Err(BridgeError::Protocol(format!(
            "remote agent ids {:?} must be a non-empty subset of 0..{}",
            o.remote, o.n_agents
        )));
    }
    let mut down = Downlink::open(&ns, o.n_agents, o.remote[0], o.open_timeout)?;
    let params = down.params(o.open_timeout)?;
    // several hubs in one run: none keeps a node on `ready` beyond its stands (see below)
    down.leave_ready();
    let shape = down.shape;
    let session = zenoh::open(zconf::hub(&o.listen, &creds, &o.credentials)?)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("listening on {}", o.listen), e))?;

    // security: one bridge joins; its Welcome carries a fresh key that seals every later
    // message both ways (crate::seal), so a second session with the same credentials can
    // neither join nor publish anything the hub or the remote host would accept
    let seal = Arc::new(OnceLock::<Seal>::new());
    let fresh = Seal::fresh().map_err(|e| BridgeError::Protocol(format!("/dev/urandom: {e}")))?;
    let welcome = wire::encode(
        "welcome",
        &Welcome {
            seal_key: fresh.key(),
            proto: BRIDGE_PROTO.into(),
            run: o.run.clone(),
            n_agents: shape.n_agents as u32,
            sectors: shape.sectors as u32,
            grid: shape.grid as u32,
            params,
            scenario_toml,
            agents: o.remote.clone(),
        },
    )?;
    let key = keys::welcome(&o.run);
    let joined = Arc::new(AtomicBool::new(false));
    let j = joined.clone();
    let remote_ids = o.remote.clone();
    let reply_key = key.clone();
    let (sealed, key_bytes) = (seal.clone(), fresh.key());
    let refused_hellos = Arc::new(AtomicU64::new(0));
    let rh = refused_hellos.clone();
    let _queryable = session
        .declare_queryable(&key)
        .callback(move |q| {
            let hello = q
                .payload()
                .map(|p| wire::decode::<Hello>("hello", &p.to_bytes()));
            match hello {
                Some(Ok(h)) if h.proto == BRIDGE_PROTO => {
                    // the first hello claims the run; every later one is refused
                    if j.compare_exchange(false, true, Ordering::SeqCst, Ordering::SeqCst).is_err() {
                        let n = rh.fetch_add(1, Ordering::SeqCst) + 1;
                        tracing::warn!(
                            "refused a second join from {:?}: the run's host already joined ({n} refused)",
                            h.host
                        );
                        let _ = q.reply_err("already joined").wait();
                        return;
                    }
                    sealed.get_or_init(|| Seal::from_key(key_bytes));
                    if let Err(e) = q.reply(reply_key.as_str(), welcome.clone()).wait() {
                        tracing::warn!("welcome to {}: {e}", h.host);
                        // not delivered: the next hello may claim the run again
                        j.store(false, Ordering::SeqCst);
                    } else {
                        report(serde_json::json!({
                            "event": "joined", "host": h.host, "agents": remote_ids,
                        }));
                    }
                }
                other => {
                    tracing::warn!("refused a hello: {other:?}");
                    let _ = q.reply_err("bad hello").wait();
                }
            }
        })
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("declaring {key}"), e))?;
    let publisher = zconf::frames_publisher(&session, keys::down(&o.run), "down")?;
    report(serde_json::json!({"event": "listening", "endpoint": o.listen, "run": o.run}));

    let want = Arc::new(AtomicU64::new(0));
    let flags = Arc::new(Flags::default());
    let watch = HostWatch::declare(&session, &o.run, o.host_timeout)?;
    let (exits_tx, exits_rx) = std::sync::mpsc::channel::<Vec<String>>();
    let up = {
        let (session, ns, want, flags) = (session.clone(), ns.clone(), want.clone(), flags.clone());
        let (ids, n, seal, exits) = (o.remote.clone(), o.n_agents, seal.clone(), exits_tx);
        std::thread::Builder::new()
            .name("uplink".into())
            .spawn(move || {
                uplink(
                    &session,
                    &ns,
                    n,
                    &ids,
                    &want,
                    &flags,
                    UpEnds { seal, exits, watch },
                )
            })
            .map_err(|e| BridgeError::Protocol(format!("spawning the uplink thread: {e}")))?
    };
    let mut counts = RelayCounts::default();
    let r = down.relay(&publisher, &want, &seal, &flags.lost, &mut counts);
    // from here on the remote host may leave (its run is over): that is no loss
    flags.ended.store(true, Ordering::SeqCst);
    // the remote agents' exit reports: they come once the stop tick reached them (a lost
    // host sends none)
    let exits = match &r {
        Ok(()) if !flags.lost.load(Ordering::SeqCst) => exits_rx.recv_timeout(EXITS_WAIT).ok(),
        _ => {
            std::thread::sleep(LINGER);
            None
        }
    };
    if let (Some(_), Some(seal)) = (&exits, seal.get()) {
        // the remote bridge sends them until told (crate::replay::send_exits)
        let taken = wire::encode("down", &Down::ExitsTaken)?;
        if let Err(e) = publisher.put(seal.seal(Dir::Down, &taken)).wait() {
            tracing::warn!("confirming the exit reports: {e}");
        }
    }
    let exits: Option<Vec<serde_json::Value>> = exits.map(|ls| {
        ls.iter()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    });
    flags.stop.store(true, Ordering::SeqCst);
    let u = up
        .join()
        .map_err(|_| BridgeError::Protocol("the uplink thread panicked".into()))?;
    report(serde_json::json!({
        "event": "stopped",
        "ticks": counts.ticks,
        "sectors_sent": counts.sectors_sent,
        "sectors_offered": counts.sectors_offered,
        "bytes_down": counts.bytes_down,
        "refused_up": u.as_ref().ok().copied().unwrap_or(0),
        "refused_hellos": refused_hellos.load(Ordering::SeqCst),
        "exits": exits,
    }));
    r.and(u.map(|_| ()))
}

/// What the two sides tell each other: the run ended (stop tick relayed), the host is lost,
/// the uplink is to stop.
#[derive(Debug, Default)]
struct Flags {
    ended: AtomicBool,
    lost: AtomicBool,
    stop: AtomicBool,
}

/// What the down side relayed: ticks, sector snapshots sent against those the coordinator
/// published (S per tick), bytes; ticks after the host was lost are not relayed, not counted.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct RelayCounts {
    pub ticks: u64,
    pub sectors_sent: u64,
    pub sectors_offered: u64,
    pub bytes_down: u64,
}

/// The hub's agent-like reading side. Ports first, factories next, the node last (drop order).
struct Downlink {
    tick_listener: Listener<ipc::Service>,
    tick_sub: Subscriber<ipc::Service, Tick, ()>,
    fields_sub: Subscriber<ipc::Service, [f64], FieldsHeader>,
    params_sub: Subscriber<ipc::Service, [u8], BlobHeader>,
    sector_subs: Vec<Subscriber<ipc::Service, [SectorEntry], u64>>,
    /// Only until the parameters came ([`Downlink::leave_ready`]).
    hello: Option<Notifier<ipc::Service>>,
    _tick: PubSub<Tick>,
    _tick_ev: event::PortFactory<ipc::Service>,
    _fields: PubSub<[f64], FieldsHeader>,
    _params: PubSub<[u8], BlobHeader>,
    _sectors: Vec<PubSub<[SectorEntry], u64>>,
    ready: Option<event::PortFactory<ipc::Service>>,
    _node: Node<ipc::Service>,
    ns: RunNamespace,
    shape: RunShape,
}

impl Downlink {
    /// Opens the run's services (node `bridge`), retrying until `ready` exists (the
    /// coordinator creates it last) or `timeout` passed.
    fn open(
        ns: &RunNamespace,
        n: usize,
        hello_id: u32,
        timeout: Duration,
    ) -> Result<Self, BridgeError> {
        let node = ns.node("bridge")?;
        let svc = Services::for_agents(n);
        let deadline = Instant::now() + timeout;
        let ready = loop {
            match svc.ready().builder(&node, ns)?.open() {
                Ok(r) => break r,
                Err(e) if Instant::now() < deadline => {
                    tracing::debug!("waiting for the run's services: {e}");
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => return Err(IoxError::open(&svc.ready().name(ns), e).into()),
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
                .map_err(|e| port_err(svc.fields().name(ns), "subscriber")(&e))?,
            params_sub: params
                .subscriber_builder()
                .create()
                .map_err(|e| port_err(svc.params().name(ns), "subscriber")(&e))?,
            sector_subs,
            hello: Some(
                ready
                    .notifier_builder()
                    .default_event_id(EventId::new(hello_id as usize))
                    .create()
                    .map_err(|e| port_err(svc.ready().name(ns), "notifier")(&e))?,
            ),
            _tick: tick,
            _tick_ev: tick_ev,
            _fields: fields,
            _params: params,
            _sectors: sectors,
            ready: Some(ready),
            _node: node,
            ns: ns.clone(),
            shape,
        })
    }

    /// The parameter blob. As an agent does: the history reaches a late subscriber when the
    /// coordinator next updates its connections, which it does on each `ready` wake-up, so
    /// announce on `ready` every 100 ms while polling.
    fn params(&mut self, timeout: Duration) -> Result<Vec<u8>, BridgeError> {
        let name = self.ns.service_name(names::PARAMS);
        let deadline = Instant::now() + timeout;
        loop {
            let mut newest = None;
            while let Some(s) = self
                .params_sub
                .receive()
                .map_err(|e| IoxError::receive(&name, e))?
            {
                if s.user_header().len == s.payload().len() as u64 {
                    newest = Some(s.payload().to_vec());
                }
            }
            if let Some(b) = newest {
                return Ok(b);
            }
            if Instant::now() >= deadline {
                return Err(
                    IoxError::receive(&name, format!("no parameters within {timeout:?}")).into(),
                );
            }
            let ready = self.ns.service_name(names::READY);
            self.hello
                .as_ref()
                .ok_or_else(|| IoxError::publish(&ready, "the hub left `ready` already"))?
                .notify()
                .map_err(|e| IoxError::publish(&ready, e))?;
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Drops the `hello` notifier and this node's handle on `ready` (port first, then the
    /// service), once the parameters came. The coordinator sizes `ready` for N agents + 1
    /// world + `SLACK` nodes and notifiers; with K hubs the stands alone already hold what the
    /// remote agents would (one node each), so a hub that kept its own would take K of the
    /// `SLACK` meant for restarted agents: nodes on `ready` = (N − R) + R + 1 = N + 1 for any K.
    fn leave_ready(&mut self) {
        self.hello = None;
        self.ready = None;
    }

    /// Relays every tick until the stop tick. Never spins: it blocks on the `tick` listener.
    fn relay(
        &mut self,
        publisher: &zenoh::pubsub::Publisher<'_>,
        want: &AtomicU64,
        seal: &OnceLock<Seal>,
        lost: &AtomicBool,
        counts: &mut RelayCounts,
    ) -> Result<(), BridgeError> {
        let tick_name = self.ns.service_name(names::TICK);
        let mut copies: Vec<(Option<u64>, Vec<SectorEntry>)> =
            vec![(None, Vec::new()); self.shape.sectors];
        let mut last: Option<u64> = None;
        let mut send_errors = 0u64;
        loop {
            match self.tick_listener.timed_wait(|_| {}, WAKE) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(IoxError::wait(&tick_name, e).into()),
            }
            let mut newest = None;
            while let Some(s) = self
                .tick_sub
                .receive()
                .map_err(|e| IoxError::receive(&tick_name, e))?
            {
                newest = Some(*s.payload());
            }
            let Some(tick) = newest else { continue };
            if last.is_some_and(|l| tick.tick <= l) {
                continue;
            }
            last = Some(tick.tick);
            let fields_name = self.ns.service_name(names::FIELDS);
            let mut fields = None;
            while let Some(s) = self
                .fields_sub
                .receive()
                .map_err(|e| IoxError::receive(&fields_name, e))?
            {
                fields = Some(FieldsSnap {
                    header: *s.user_header(),
                    data: s.payload().to_vec(),
                });
            }
            for (s, sub) in self.sector_subs.iter().enumerate() {
                while let Some(sample) = sub
                    .receive()
                    .map_err(|e| IoxError::receive(&self.ns.service_name(&names::sector(s)), e))?
                {
                    copies[s].0 = Some(*sample.user_header());
                    copies[s].1.clear();
                    copies[s].1.extend_from_slice(sample.payload());
                }
            }
            let w = want.load(Ordering::SeqCst);
            let sectors: Vec<SectorSnap> = copies
                .iter()
                .enumerate()
                .filter(|(s, c)| w & (1u64 << s) != 0 && c.0 == Some(tick.tick))
                .map(|(s, c)| SectorSnap {
                    s: s as u32,
                    tick: tick.tick,
                    entries: c.1.clone(),
                })
                .collect();
            let n_sent = sectors.len() as u64;
            let msg = wire::encode(
                "down",
                &Down::Tick {
                    tick,
                    fields,
                    sectors,
                },
            )?;
            // a lost host gets nothing more; a failed send is the watch's business, not fatal
            if !lost.load(Ordering::SeqCst) {
                // no bridge joined yet: nobody could open it (the coordinator waits for the
                // remote agents before its first tick, so this is not expected)
                let Some(seal) = seal.get() else {
                    tracing::warn!("tick {} before any host joined: not sent", tick.tick);
                    continue;
                };
                counts.ticks += 1;
                counts.sectors_sent += n_sent;
                counts.sectors_offered += self.shape.sectors as u64;
                counts.bytes_down += msg.len() as u64;
                if let Err(e) = publisher.put(seal.seal(Dir::Down, &msg)).wait() {
                    send_errors += 1;
                    if send_errors == 1 {
                        tracing::warn!("sending tick {} to the remote host: {e}", tick.tick);
                    }
                }
            }
            if tick.stop != 0 {
                return Ok(());
            }
        }
    }
}

/// What the hub holds for one remote agent: what that agent would hold on this host.
struct Stand {
    ready: Notifier<ipc::Service>,
    states: Publisher<ipc::Service, AgentState, ()>,
    _svc: PubSub<AgentState>,
    _ready: event::PortFactory<ipc::Service>,
    _node: Node<ipc::Service>,
}

impl Stand {
    fn open(ns: &RunNamespace, n: usize, id: u32) -> Result<Self, BridgeError> {
        let node = ns.node(&iox::agent_node_name(id))?;
        let svc = Services::for_agents(n);
        let spec = svc.states(iox::state_bucket(id, iox::state_buckets(n)));
        let states = spec
            .builder(&node, ns)?
            .open()
            .map_err(|e| IoxError::open(&spec.name(ns), e))?;
        let ready = svc
            .ready()
            .builder(&node, ns)?
            .open()
            .map_err(|e| IoxError::open(&svc.ready().name(ns), e))?;
        Ok(Self {
            ready: ready
                .notifier_builder()
                .default_event_id(EventId::new(id as usize))
                .create()
                .map_err(|e| IoxError::port(&svc.ready().name(ns), "notifier", e))?,
            states: states
                .publisher_builder()
                .max_loaned_samples(1)
                .create()
                .map_err(|e| IoxError::port(&spec.name(ns), "publisher", e))?,
            _svc: states,
            _ready: ready,
            _node: node,
        })
    }

    /// Publishes and signals `st`. An error (e.g. while the coordinator is down) is the
    /// caller's to count: the agent would simply try again with its next state.
    fn publish(&self, st: &AgentState) -> Result<(), IoxError> {
        self.states
            .send_copy(*st)
            .map_err(|e| IoxError::publish("ringswarm/states", e))?;
        self.ready
            .notify()
            .map_err(|e| IoxError::publish("ringswarm/ready", e))?;
        Ok(())
    }
}

/// What the up thread holds beyond the run: the join's seal, where the remote agents' exit
/// reports go, and the watch over the remote host.
struct UpEnds {
    seal: Arc<OnceLock<Seal>>,
    exits: std::sync::mpsc::Sender<Vec<String>>,
    watch: HostWatch,
}

/// The up thread: remote states into the local services, as the remote agents would; the
/// host's liveliness and silence watched between messages. Only frames sealed by the joined
/// bridge are taken, and only they count as hearing from the host (a rogue's frames can
/// neither keep a lost host alive nor feed the coordinator); it returns how many it refused.
fn uplink(
    session: &zenoh::Session,
    ns: &RunNamespace,
    n: usize,
    ids: &[u32],
    want: &AtomicU64,
    flags: &Flags,
    ends: UpEnds,
) -> Result<u64, BridgeError> {
    let UpEnds {
        seal,
        exits,
        mut watch,
    } = ends;
    let mut stands = BTreeMap::new();
    for &id in ids {
        stands.insert(id, Stand::open(ns, n, id)?);
    }
    let key = keys::up(ns.run());
    let sub = session
        .declare_subscriber(&key)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("subscribing to {key}"), e))?;
    let (mut refused, mut publish_errors) = (0u64, 0u64);
    let mut last_check = Instant::now();
    while !flags.stop.load(Ordering::SeqCst) {
        let now = Instant::now();
        if now.duration_since(last_check) >= CHECK && !flags.lost.load(Ordering::SeqCst) {
            last_check = now;
            if let Some(why) = watch.check(now) {
                if !flags.ended.load(Ordering::SeqCst) {
                    lose_host(&mut stands, why, flags);
                }
            }
        }
        let sample = match sub.recv_timeout(CHECK) {
            Ok(Some(s)) => s,
            Ok(None) => continue,
            Err(e) => return Err(BridgeError::zenoh("receiving states", e)),
        };
        if flags.lost.load(Ordering::SeqCst) {
            // a lost host is final: what it still sends is dropped
            continue;
        }
        let bytes = sample.payload().to_bytes();
        let opened = match seal.get() {
            Some(s) => s.open(Dir::Up, &bytes),
            None => Err(crate::seal::Refused::Tag),
        };
        let payload = match opened {
            Ok(p) => p,
            Err(e) => {
                refused += 1;
                tracing::warn!("refused a message on {key}: {e} ({refused} refused so far)");
                continue;
            }
        };
        // only a sealed frame (the heartbeat among them) is word from the host
        watch.heard(Instant::now());
        match wire::decode::<Up>("up", payload) {
            Ok(Up::States { states, want: w }) => {
                // before the states: the tick they complete must carry these sectors
                want.store(w, Ordering::SeqCst);
                for st in &states {
                    match stands.get(&st.id) {
                        Some(stand) => {
                            if let Err(e) = stand.publish(st) {
                                publish_errors += 1;
                                tracing::debug!(
                                    "state of agent {}: {e} ({publish_errors} so far)",
                                    st.id
                                );
                            }
                        }
                        None => {
                            refused += 1;
                            tracing::warn!("state for agent {} not hosted remotely: dropped ({refused} so far)", st.id);
                        }
                    }
                }
            }
            Ok(Up::Exits { lines }) => {
                let _ = exits.send(lines);
            }
            Ok(Up::Gone { ids }) => {
                for id in ids {
                    if stands.remove(&id).is_some() {
                        tracing::info!("remote agent {id} is gone: its node is dropped");
                    }
                }
            }
            Err(e) => {
                refused += 1;
                tracing::warn!("undecodable message on {key}: {e}");
            }
        }
    }
    Ok(refused)
}

/// How often the uplink looks at the host's liveliness and silence.
const CHECK: Duration = Duration::from_millis(100);

/// Gives the remote host up: its agents' nodes are dropped (the coordinator finds them dead),
/// the launcher is told, and the down side stops relaying to it.
fn lose_host(stands: &mut BTreeMap<u32, Stand>, why: Lost, flags: &Flags) {
    flags.lost.store(true, Ordering::SeqCst);
    let ids: Vec<u32> = stands.keys().copied().collect();
    stands.clear();
    tracing::warn!("remote host lost: {}; agents {ids:?} dropped", why.reason());
    let unix_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64);
    report(serde_json::json!({
        "event": "host_lost",
        "reason": why.reason(),
        "silent_s": match why { Lost::Silent(d) => Some(d.as_secs_f64()), Lost::Withdrawn => None },
        "agents": ids,
        "unix_ms": unix_ms,
    }));
}
