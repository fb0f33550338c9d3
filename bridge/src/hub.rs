//! The coordinator's host side. The hub opens the run's iceoryx2 services as an agent would and
//! stands in for the remote agents; its iceoryx2 ends are the transport's
//! ([`ringswarm_transport::iox::relay`]), and the hub itself does the Zenoh side, the watch
//! and the glue:
//!
//! - **down** (this thread): woken by the `tick` event ([`IoxDownlink::wait_tick`]), it reads
//!   the tick, any new fields and the snapshots of every sector (all S locally: cheap, and a
//!   snapshot is then never missed for want of a subscriber made too late), and sends one
//!   [`Down::Tick`] carrying only the sectors the remote host asked for;
//! - **up** (a thread of its own): per remote agent an [`IoxStand`], an iceoryx2 node
//!   `agent-<id>` with a states publisher and a `ready` notifier, exactly what that agent
//!   would hold; each [`Up::States`]
//!   is published and signalled as the agent would, and the host's wanted sectors are stored
//!   before, so the next tick carries them. [`Up::Gone`] drops that agent's node: the
//!   coordinator then finds it dead as it would a local agent.
//! - **a lost host** ([`crate::watch`]: its bridge's liveliness token withdrawn, or nothing
//!   heard for the host timeout): every node it stood in for is dropped at once, the hub says
//!   `host_lost` on stdout and relays nothing more to that host. The coordinator finds its
//!   agents dead and the run goes on with the others.
//! - **several remote hosts**: one hub per host, each with its own endpoint, certificate, join
//!   and watch; they share only the run's iceoryx2 services, where each reads as
//!   one agent would (K hubs stand for at least K remote agents, so the readers stay within
//!   N) and holds the stands of its own ids, leaving `ready` once the parameters came
//!   ([`IoxDownlink::leave_ready`]): the coordinator's service sizes hold for any number of hubs,
//!   and one lost host drops only its own agents.
//! - **the coordinator's death** does not end the hub: its ports stay open on the services
//!   the agents hold, and a resumed coordinator (`--resume`) publishes on them again.
//!
//! The coordinator publishes the next tick only after every state is in, so the wanted set a
//! tick is sent with is the one its states came with.
use crate::creds::TlsMaterial;
use crate::watch::{HostWatch, Lost};
use crate::wire::{self, Down, FieldsSnap, Hello, SectorSnap, Up, Welcome, BRIDGE_PROTO};
use crate::{keys, zconf, BridgeError};
use ringswarm_proto::scenario::Scenario;
use ringswarm_transport::iox::relay::{IoxDownlink, IoxStand};
use ringswarm_transport::iox::RunNamespace;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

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
    /// On `quic/`: the CA its clients must be signed by and its own server certificate and
    /// key; `None` on `tcp/` (`--insecure`).
    pub tls: Option<TlsMaterial>,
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
    let scenario_toml = Scenario::load(&o.scenario)?.to_toml_string();
    if o.remote.iter().any(|&id| id as usize >= o.n_agents) || o.remote.is_empty() {
        return Err(BridgeError::Protocol(format!(
            "remote agent ids {:?} must be a non-empty subset of 0..{}",
            o.remote, o.n_agents
        )));
    }
    let mut down = IoxDownlink::open(&ns, o.n_agents, o.remote[0], o.open_timeout)?;
    let params = down.params(o.open_timeout)?;
    // several hubs in one run: none keeps a node on `ready` beyond its stands (see below)
    down.leave_ready();
    let shape = down.shape();
    let session = zenoh::open(zconf::hub(&o.listen, o.tls.as_ref())?)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("listening on {}", o.listen), e))?;

    // one remote host per hub: the hub takes one Zenoh session at a time (a second one is
    // refused in the handshake), and of the hellos on that session only the first joins;
    // integrity, confidentiality and replay protection are the TLS link's
    let welcome = wire::encode(
        "welcome",
        &Welcome {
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
        let (ids, n, exits) = (o.remote.clone(), o.n_agents, exits_tx);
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
                    UpEnds { exits, watch },
                )
            })
            .map_err(|e| BridgeError::Protocol(format!("spawning the uplink thread: {e}")))?
    };
    let mut counts = RelayCounts::default();
    let r = relay(
        &mut down,
        &publisher,
        &want,
        &joined,
        &flags.lost,
        &mut counts,
    );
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
    if exits.is_some() {
        // the remote bridge sends them until told (crate::replay::send_exits)
        let taken = wire::encode("down", &Down::ExitsTaken)?;
        if let Err(e) = publisher.put(taken).wait() {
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

/// Relays every tick until the stop tick. Never spins: it blocks on the `tick` listener.
fn relay(
    down: &mut IoxDownlink,
    publisher: &zenoh::pubsub::Publisher<'_>,
    want: &AtomicU64,
    joined: &AtomicBool,
    lost: &AtomicBool,
    counts: &mut RelayCounts,
) -> Result<(), BridgeError> {
    let n_sectors = down.shape().sectors;
    let mut last: Option<u64> = None;
    let mut send_errors = 0u64;
    loop {
        let Some(tick) = down.wait_tick(WAKE)? else {
            continue;
        };
        if last.is_some_and(|l| tick.tick <= l) {
            continue;
        }
        last = Some(tick.tick);
        let fields = down.receive_fields()?.map(|f| FieldsSnap {
            header: f.header,
            data: f.data,
        });
        down.receive_sectors()?;
        let w = want.load(Ordering::SeqCst);
        let sectors: Vec<SectorSnap> = (0..n_sectors)
            .filter(|s| w & (1u64 << s) != 0)
            .filter_map(|s| {
                let (t, entries) = down.sector(s)?;
                (t == tick.tick).then(|| SectorSnap {
                    s: s as u32,
                    tick: tick.tick,
                    entries: entries.to_vec(),
                })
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
            // no bridge joined yet (the coordinator waits for the remote agents before its
            // first tick, so this is not expected)
            if !joined.load(Ordering::SeqCst) {
                tracing::warn!("tick {} before any host joined: not sent", tick.tick);
                continue;
            }
            counts.ticks += 1;
            counts.sectors_sent += n_sent;
            counts.sectors_offered += n_sectors as u64;
            counts.bytes_down += msg.len() as u64;
            if let Err(e) = publisher.put(msg).wait() {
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

/// What the up thread holds beyond the run: where the remote agents' exit reports go, and
/// the watch over the remote host.
struct UpEnds {
    exits: std::sync::mpsc::Sender<Vec<String>>,
    watch: HostWatch,
}

/// The up thread: remote states into the local services, as the remote agents would; the
/// host's liveliness and silence watched between messages. The hub's one session is the
/// joined host's TLS link, so what arrives is that host's; it returns how many messages it
/// refused (undecodable, or for agents it does not host).
fn uplink(
    session: &zenoh::Session,
    ns: &RunNamespace,
    n: usize,
    ids: &[u32],
    want: &AtomicU64,
    flags: &Flags,
    ends: UpEnds,
) -> Result<u64, BridgeError> {
    let UpEnds { exits, mut watch } = ends;
    let mut stands = BTreeMap::new();
    for &id in ids {
        stands.insert(id, IoxStand::open(ns, n, id)?);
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
        match wire::decode::<Up>("up", &bytes) {
            Ok(Up::States { states, want: w }) => {
                // a decoded message (the heartbeat among them) is word from the host
                watch.heard(Instant::now());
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
                watch.heard(Instant::now());
                let _ = exits.send(lines);
            }
            Ok(Up::Gone { ids }) => {
                watch.heard(Instant::now());
                for id in ids {
                    if stands.remove(&id).is_some() {
                        tracing::info!("remote agent {id} is gone: its node is dropped");
                    }
                }
            }
            Err(e) => {
                refused += 1;
                tracing::warn!("refused a message on {key}: {e} ({refused} refused so far)");
            }
        }
    }
    Ok(refused)
}

/// How often the uplink looks at the host's liveliness and silence.
const CHECK: Duration = Duration::from_millis(100);

/// Gives the remote host up: its agents' nodes are dropped (the coordinator finds them dead),
/// the launcher is told, and the down side stops relaying to it.
fn lose_host(stands: &mut BTreeMap<u32, IoxStand>, why: Lost, flags: &Flags) {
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
