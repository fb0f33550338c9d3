//! A remote host's side. The bridge joins the hub (mutual TLS on `quic/`), learns the run's shape,
//! parameters and the agents its host runs, creates the run's iceoryx2 services exactly as the
//! coordinator does (`IoxWorld::create`, sized for N) and replays:
//!
//! - every [`Down::Tick`]: the fields (if new), the relayed sector snapshots and the tick, in
//!   the coordinator's order (snapshots, tick, event). Sectors not relayed are published
//!   empty: no agent of this host reads them (they are outside every agent's subscribe-ahead
//!   set, [`crate::want`]);
//! - the agents' states, drained on every `ready` wake-up and sent up with the host's wanted
//!   sectors; agents whose process is gone (no live iceoryx2 node) are reported as
//!   [`Up::Gone`].
//!
//! The bridge holds a Zenoh liveliness token for as long as it runs and sends something up at
//! least every [`BEAT`] (an empty batch when its agents are quiet), so the hub can tell a lost
//! host from a quiet one ([`crate::watch`]). If the hub stops relaying (it lost this host, or
//! its own host went down) the agents hold and stop by themselves after
//! `runtime.coordinator_grace`; once none is left without the stop tick, the bridge ends with
//! an error saying the host lost the run.
//!
//! Zenoh messages arrive on a thread of their own, which queues them and wakes the main
//! thread through the local `ready` event: one thread owns the (non-`Send`) iceoryx2 world
//! and nothing polls. The iceoryx2 ends are the transport's: the world
//! ([`IoxWorld`]), the main thread's own `ready` listener ([`IoxReadyListener`]) and the
//! Zenoh thread's notifier ([`IoxReadyNotifier`]); this module does Zenoh and the glue.
use crate::creds::TlsMaterial;
use crate::want::Want;
use crate::watch::BEAT;
use crate::wire::{self, Down, Hello, Up, Welcome, BRIDGE_PROTO};
use crate::{keys, zconf, BridgeError};
use ringswarm_proto::config::AgentConfig;
use ringswarm_proto::msg::{AgentState, SectorEntry, ANY_TICK};
use ringswarm_transport::iox::relay::{
    IoxReadyListener, IoxReadyNotifier, BRIDGE_NODE, BRIDGE_WAKE_NODE,
};
use ringswarm_transport::iox::world::IoxWorld;
use ringswarm_transport::iox::RunNamespace;
use ringswarm_transport::seam::WorldLink;
use std::collections::BTreeSet;
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How often the main thread looks up from its wait (liveness checks, stop).
const WAKE: Duration = Duration::from_millis(200);
/// After the stop tick, how long to wait for the host's agents to end.
const STOP_GRACE: Duration = Duration::from_secs(3);
/// Once they ended, how long to wait for their exit reports on stdin (the host's launcher
/// writes them there, then closes it, which ends the wait at once). The launcher first reaps
/// its agents (up to 2 s): 1 s lost the reports under CI's parallel load.
const EXITS_WAIT: Duration = Duration::from_secs(4);
/// How long to wait for the hub to confirm the exit reports ([`send_exits`]), and how often to
/// send them again meanwhile; within the 2 s the host's launcher gives the bridge once it
/// handed the reports over.
const EXITS_TAKEN_WAIT: Duration = Duration::from_millis(1500);
const EXITS_RESEND: Duration = Duration::from_millis(250);

/// What `ringswarm-bridge remote` is told.
#[derive(Debug, Clone)]
pub struct RemoteOptions {
    pub connect: String,
    /// On `quic/`: the run's CA and this host's certificate and key (its bundle); `None` on
    /// `tcp/` (`--insecure`).
    pub tls: Option<TlsMaterial>,
    pub join_timeout: Duration,
    /// This host's name as recorded in the run's outputs.
    pub host: String,
}

/// The line printed once the services exist: the host launcher starts `agents` from it.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Joined {
    pub event: String,
    pub run: String,
    pub n_agents: u32,
    pub agents: Vec<u32>,
    pub scenario_toml: String,
}

fn open_session(o: &RemoteOptions) -> Result<zenoh::Session, BridgeError> {
    let deadline = Instant::now() + o.join_timeout;
    loop {
        match zenoh::open(zconf::remote(&o.connect, o.tls.as_ref())?).wait() {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() < deadline => {
                tracing::debug!("connecting to {}: {e}", o.connect);
                std::thread::sleep(Duration::from_millis(200));
            }
            Err(e) => {
                return Err(BridgeError::zenoh(
                    format!("joining {} (gave up after {:?})", o.connect, o.join_timeout),
                    e,
                ))
            }
        }
    }
}

/// Asks the hub for the run as host `host` (its [`Hello`]) until a welcome in this bridge's
/// protocol comes back or `timeout` passes; `at` names the endpoint in the error.
pub fn ask_welcome(
    session: &zenoh::Session,
    host: &str,
    at: &str,
    timeout: Duration,
) -> Result<Welcome, BridgeError> {
    let hello = wire::encode(
        "hello",
        &Hello {
            proto: BRIDGE_PROTO.into(),
            host: host.into(),
        },
    )?;
    let deadline = Instant::now() + timeout;
    loop {
        let replies = session
            .get("ringswarm/*/welcome")
            .payload(hello.clone())
            .timeout(Duration::from_secs(1))
            .wait()
            .map_err(|e| BridgeError::zenoh("asking for the run", e))?;
        while let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => {
                    let w: Welcome = wire::decode("welcome", &sample.payload().to_bytes())?;
                    if w.proto != BRIDGE_PROTO {
                        return Err(BridgeError::Protocol(format!(
                            "hub speaks {}, this bridge {BRIDGE_PROTO}",
                            w.proto
                        )));
                    }
                    return Ok(w);
                }
                Err(e) => tracing::warn!("the hub refused: {:?}", e.payload().to_bytes()),
            }
        }
        if Instant::now() >= deadline {
            return Err(BridgeError::Protocol(format!(
                "no run answered at {at} within {timeout:?}"
            )));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Joins, replays until the stop tick (and the agents' exit), then returns.
pub fn run(o: &RemoteOptions) -> Result<(), BridgeError> {
    let session = open_session(o)?;
    let w = ask_welcome(&session, &o.host, &o.connect, o.join_timeout)?;
    // the blob goes on to this host's agents, which check it again; refused here, nothing starts
    AgentConfig::decode(&w.params)?;
    let ns = RunNamespace::new(&w.run)?;
    let mut refused = 0u64;
    let (n, sectors) = (w.n_agents as usize, w.sectors as usize);
    let mut world = IoxWorld::create(&ns, n, sectors, w.grid as usize, &w.params)?;
    // our own listener on `ready` (iceoryx2 allows 1 + SLACK): woken by agents and by the
    // down thread alike
    let listener = IoxReadyListener::open(&ns, n, BRIDGE_NODE)?;
    let up = zconf::frames_publisher(&session, keys::up(&w.run), "up")?;
    let token_key = keys::alive(&w.run);
    let _alive = session
        .liveliness()
        .declare_token(&token_key)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("declaring {token_key}"), e))?;
    let (tx, rx) = mpsc::channel::<Vec<u8>>();
    let wake_id = w.agents.first().copied().unwrap_or(0);
    let down = {
        let (session, ns, run) = (session.clone(), ns.clone(), w.run.clone());
        std::thread::Builder::new()
            .name("downlink".into())
            .spawn(move || downlink(&session, &ns, n, &run, wake_id, &tx))
            .map_err(|e| BridgeError::Protocol(format!("spawning the downlink thread: {e}")))?
    };
    println!(
        "{}",
        serde_json::to_string(&Joined {
            event: "joined".into(),
            run: w.run.clone(),
            n_agents: w.n_agents,
            agents: w.agents.clone(),
            scenario_toml: w.scenario_toml.clone(),
        })
        .map_err(|e| BridgeError::Protocol(e.to_string()))?
    );

    let mine: BTreeSet<u32> = w.agents.iter().copied().collect();
    let mut want = Want::new(sectors);
    let mut seen: BTreeSet<u32> = BTreeSet::new();
    let mut states: Vec<AgentState> = Vec::new();
    let mut snapshots: Vec<Vec<SectorEntry>> = vec![Vec::new(); sectors];
    let mut stopped_at: Option<Instant> = None;
    let mut last_check = Instant::now();
    let mut last_sent = Instant::now();
    let mut any_alive_once = false;
    loop {
        listener.timed_wait(WAKE)?;
        states.clear();
        world.collect_states_for(ANY_TICK, 0, Instant::now(), &mut states)?;
        states.retain(|s| mine.contains(&s.id));
        // the heartbeat: an empty batch when nothing else went up for a beat
        if !states.is_empty() || last_sent.elapsed() >= BEAT {
            last_sent = Instant::now();
            for s in &states {
                seen.insert(s.id);
                want.saw(s.id, s.x.is_finite().then_some(s.x));
            }
            let msg = wire::encode(
                "up",
                &Up::States {
                    states: std::mem::take(&mut states),
                    want: want.set(),
                },
            )?;
            up.put(msg)
                .wait()
                .map_err(|e| BridgeError::zenoh("sending states", e))?;
        }
        while let Ok(bytes) = rx.try_recv() {
            match wire::decode::<Down>("down", &bytes) {
                Ok(Down::Tick {
                    tick,
                    fields,
                    sectors: snaps,
                }) => {
                    if let Some(f) = fields {
                        world.publish_fields(&Arc::new(f.to_fields()))?;
                    }
                    snapshots.iter_mut().for_each(Vec::clear);
                    for s in snaps {
                        if let Some(slot) = snapshots.get_mut(s.s as usize) {
                            *slot = s.entries;
                        }
                    }
                    world.publish_tick(&tick, &snapshots)?;
                    if tick.stop != 0 && stopped_at.is_none() {
                        stopped_at = Some(Instant::now());
                    }
                }
                Ok(Down::ExitsTaken) => {}
                Err(e) => {
                    refused += 1;
                    tracing::warn!(
                        "refused a message on the down key: {e} ({refused} refused so far)"
                    );
                }
            }
        }
        if last_check.elapsed() >= WAKE {
            last_check = Instant::now();
            if let Some(l) = world.agent_liveness()? {
                let gone: Vec<u32> = seen.iter().copied().filter(|&id| !l.is_alive(id)).collect();
                if !gone.is_empty() {
                    for id in &gone {
                        seen.remove(id);
                        want.forget(*id);
                    }
                    tracing::info!("agents {gone:?} are gone on this host");
                    let msg = wire::encode("up", &Up::Gone { ids: gone })?;
                    up.put(msg)
                        .wait()
                        .map_err(|e| BridgeError::zenoh("sending gone", e))?;
                    world.cleanup_dead()?;
                }
                let any_alive = mine.iter().any(|&id| l.is_alive(id));
                any_alive_once |= any_alive;
                if let Some(at) = stopped_at {
                    if !any_alive || at.elapsed() >= STOP_GRACE {
                        break;
                    }
                } else if any_alive_once && !any_alive {
                    return Err(BridgeError::Protocol(format!(
                        "this host lost the run: no stop tick came and all its agents {:?} \
                         stopped by themselves (the hub gave this host up, or its own host is \
                         down)",
                        w.agents
                    )));
                }
            }
        }
        if down.is_finished() && stopped_at.is_none() {
            return Err(BridgeError::Protocol("the downlink thread ended".into()));
        }
    }
    drop(listener);
    tracing::info!("refused {refused} messages on the down key");
    let lines = exit_lines();
    tracing::info!("sending {} exit reports to the hub", lines.len());
    let msg = wire::encode("up", &Up::Exits { lines })?;
    send_exits(&up, &rx, &msg)
}

/// Sends the exit reports (`msg`, an encoded [`Up::Exits`]) until the hub says it has them
/// ([`Down::ExitsTaken`]): again every [`EXITS_RESEND`], for at most [`EXITS_TAKEN_WAIT`].
/// Ending the session right after one send lost them under load (the reports of one host of
/// two never reached its hub); the hub takes the first copy only.
fn send_exits(
    up: &zenoh::pubsub::Publisher<'_>,
    rx: &mpsc::Receiver<Vec<u8>>,
    msg: &[u8],
) -> Result<(), BridgeError> {
    let deadline = Instant::now() + EXITS_TAKEN_WAIT;
    up.put(msg.to_vec())
        .wait()
        .map_err(|e| BridgeError::zenoh("sending the exit reports", e))?;
    loop {
        let resend = Instant::now() + EXITS_RESEND;
        while let Some(left) = resend.checked_duration_since(Instant::now()) {
            let bytes = match rx.recv_timeout(left) {
                Ok(b) => b,
                Err(mpsc::RecvTimeoutError::Timeout) => break,
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
            };
            let taken = wire::decode::<Down>("down", &bytes).ok();
            if taken == Some(Down::ExitsTaken) {
                return Ok(());
            }
        }
        if Instant::now() >= deadline {
            tracing::warn!("the hub did not confirm the exit reports within {EXITS_TAKEN_WAIT:?}");
            return Ok(());
        }
        // the hub may have ended meanwhile (then its confirmation was what got lost)
        if let Err(e) = up.put(msg.to_vec()).wait() {
            tracing::debug!("sending the exit reports again: {e}");
            return Ok(());
        }
    }
}

/// The agents' exit reports the host's launcher writes to stdin, until it closes it or
/// [`EXITS_WAIT`] passed (stdin may be a terminal that never closes).
fn exit_lines() -> Vec<String> {
    let (tx, rx) = mpsc::channel();
    let _reader = std::thread::Builder::new()
        .name("exits".into())
        .spawn(move || {
            for l in std::io::stdin().lines() {
                let Ok(l) = l else { break };
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
    let deadline = Instant::now() + EXITS_WAIT;
    let mut lines = Vec::new();
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match rx.recv_timeout(left) {
            Ok(l) if l.trim_start().starts_with('{') => lines.push(l),
            Ok(_) => {}
            Err(e) => {
                tracing::debug!("exit reports: {e}");
                break;
            }
        }
    }
    lines
}

/// The down thread: queues every message from the hub and wakes the main thread.
fn downlink(
    session: &zenoh::Session,
    ns: &RunNamespace,
    n: usize,
    run: &str,
    wake_id: u32,
    tx: &mpsc::Sender<Vec<u8>>,
) -> Result<(), BridgeError> {
    let wake = IoxReadyNotifier::open(ns, n, BRIDGE_WAKE_NODE, wake_id)?;
    let key = keys::down(run);
    let sub = session
        .declare_subscriber(&key)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("subscribing to {key}"), e))?;
    while let Ok(sample) = sub.recv() {
        if tx.send(sample.payload().to_bytes().into_owned()).is_err() {
            break;
        }
        wake.notify()?;
    }
    Ok(())
}
