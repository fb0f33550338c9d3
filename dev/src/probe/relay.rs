//! The two relays of the probe's `bridge` row, each the probe-sized twin of a run's bridge:
//!
//! - [`hub`] (host a), as [`ringswarm_bridge::hub`]: a Zenoh router on the one `--endpoint` with the
//!   run's link settings ([`ringswarm_bridge::zconf::hub`]); it answers one `hello` on the run's
//!   `welcome` key with a [`Welcome`], refuses every later one; its main thread sleeps on the
//!   `probe/ping` event, encodes each message as a [`SectorSnap`] and publishes it on `down`
//!   (express, blocking congestion control); a thread of its own receives `up`, decodes each
//!   frame and publishes it on `probe/pong`.
//! - [`remote`] (host b), as [`ringswarm_bridge::replay`]: a Zenoh client ([`ringswarm_bridge::zconf::remote`]) that
//!   joins, then a Zenoh thread queues every `down` frame and wakes the main thread through the
//!   local `probe/pong` event, the one the peer's echoes also ring; the main thread sends the
//!   echoes up and replays the decoded `down` frames on `probe/ping`.
//!
//! A frame that does not decode is refused and counted, never relayed: each relay's last
//! stdout line (`event: relay`) says how many.
use super::legs::{Leg, Rx, Tx, Waker, STOP};
use super::ping::WAKE;
use super::RelayArgs;
use ringswarm_bridge::wire::{self, Hello, SectorSnap, Welcome, BRIDGE_PROTO};
use ringswarm_bridge::{keys, zconf, BridgeError};
use ringswarm_transport::iox::RunNamespace;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long a relay stays after its last frame, so Zenoh flushes it.
const LINGER: Duration = Duration::from_millis(200);

fn snap(seq: u64, entries: &[ringswarm_proto::msg::SectorEntry]) -> SectorSnap {
    SectorSnap {
        s: 0,
        tick: seq,
        entries: entries.to_vec(),
    }
}

fn idle(what: &str, timeout: Duration) -> BridgeError {
    BridgeError::Protocol(format!("{what}: nothing for {timeout:?}"))
}

fn report(v: serde_json::Value) {
    println!("{v}");
}

/// Counts of the hub relay's uplink thread.
#[derive(Default)]
struct UpCounts {
    up: u64,
    refused_up: u64,
}

/// `probe relay-hub`.
pub fn hub(a: &RelayArgs) -> Result<(), BridgeError> {
    let timeout = a.common.timeout();
    let ns = RunNamespace::new(&a.common.run_id())?;
    let run = ns.run().to_string();
    let tls = super::tls_of(&a.endpoint, a.credentials.as_deref())?;
    let node = ns.node("probe-hub")?;
    let rx = Rx::open(&node, &ns, Leg::Ping, timeout)?;
    let session = zenoh::open(zconf::hub(&a.endpoint, tls.as_ref())?)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("listening on {}", a.endpoint), e))?;
    // the join, as the hub: one hello claims the run
    let welcome = wire::encode(
        "welcome",
        &Welcome {
            proto: BRIDGE_PROTO.into(),
            run: run.clone(),
            n_agents: 0,
            sectors: 1,
            grid: 0,
            params: Vec::new(),
            scenario_toml: String::new(),
            agents: Vec::new(),
        },
    )?;
    let joined = Arc::new(AtomicBool::new(false));
    let refused_hellos = Arc::new(AtomicU64::new(0));
    let wkey = keys::welcome(&run);
    let _queryable = {
        let (joined, refused, reply_key) = (joined.clone(), refused_hellos.clone(), wkey.clone());
        session
            .declare_queryable(&wkey)
            .callback(move |q| {
                let hello = q
                    .payload()
                    .map(|p| wire::decode::<Hello>("hello", &p.to_bytes()));
                let ok = matches!(&hello, Some(Ok(h)) if h.proto == BRIDGE_PROTO);
                if !ok
                    || joined
                        .compare_exchange(false, true, Ordering::SeqCst, Ordering::SeqCst)
                        .is_err()
                {
                    refused.fetch_add(1, Ordering::SeqCst);
                    let _ = q.reply_err("refused").wait();
                    return;
                }
                if let Err(e) = q.reply(reply_key.as_str(), welcome.clone()).wait() {
                    tracing::warn!("welcome: {e}");
                    joined.store(false, Ordering::SeqCst);
                }
            })
            .wait()
            .map_err(|e| BridgeError::zenoh(format!("declaring {wkey}"), e))?
    };
    let publisher = zconf::frames_publisher(&session, keys::down(&run), "down")?;
    report(serde_json::json!({"event": "listening", "endpoint": a.endpoint, "run": run}));

    let stop = Arc::new(AtomicBool::new(false));
    let up = {
        let (session, ns, stop) = (session.clone(), ns.clone(), stop.clone());
        let n = a.common.payload.entries();
        std::thread::Builder::new()
            .name("uplink".into())
            .spawn(move || hub_uplink(&session, &ns, n, &stop, timeout))
            .map_err(|e| BridgeError::Protocol(format!("spawning the uplink thread: {e}")))?
    };
    let (mut down, mut before_join, mut bytes_down) = (0u64, 0u64, 0u64);
    let mut heard = Instant::now();
    let r = loop {
        let mut stopped = false;
        let mut failed = None;
        while let Some(msg) = rx.take(|_, seq, e| (seq, wire::encode("down", &snap(seq, e))))? {
            heard = Instant::now();
            let (seq, frame) = msg;
            let frame = match frame {
                Ok(f) => f,
                Err(e) => {
                    failed = Some(e);
                    break;
                }
            };
            // no bridge joined yet: the originator resends
            if !joined.load(Ordering::SeqCst) {
                before_join += 1;
                continue;
            }
            bytes_down += frame.len() as u64;
            if let Err(e) = publisher.put(frame).wait() {
                failed = Some(BridgeError::zenoh("sending down", e));
                break;
            }
            down += 1;
            stopped |= seq == STOP;
        }
        if let Some(e) = failed {
            break Err(e);
        }
        if stopped {
            break Ok(());
        }
        if heard.elapsed() >= timeout {
            break Err(idle("hub relay, probe/ping", timeout));
        }
        rx.wait(WAKE)?;
    };
    if r.is_err() {
        stop.store(true, Ordering::SeqCst);
    }
    let u = up
        .join()
        .map_err(|_| BridgeError::Protocol("the uplink thread panicked".into()))?;
    r?;
    let u = u?;
    report(serde_json::json!({
        "event": "relay", "side": "hub", "down": down, "up": u.up,
        "refused_up": u.refused_up, "refused_hellos": refused_hellos.load(Ordering::SeqCst),
        "before_join": before_join, "bytes_down": bytes_down,
    }));
    std::thread::sleep(LINGER);
    Ok(())
}

/// The hub relay's up thread: `up` frames, decoded, onto `probe/pong`.
fn hub_uplink(
    session: &zenoh::Session,
    ns: &RunNamespace,
    n: usize,
    stop: &AtomicBool,
    timeout: Duration,
) -> Result<UpCounts, BridgeError> {
    let node = ns.node("probe-hub-up")?;
    let tx = Tx::open(&node, ns, Leg::Pong, n, timeout)?;
    let key = keys::up(ns.run());
    let sub = session
        .declare_subscriber(&key)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("subscribing to {key}"), e))?;
    let mut c = UpCounts::default();
    let mut heard = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        let sample = match sub.recv_timeout(WAKE) {
            Ok(Some(s)) => s,
            Ok(None) if heard.elapsed() >= timeout => return Err(idle("hub relay, up", timeout)),
            Ok(None) => continue,
            Err(e) => return Err(BridgeError::zenoh("receiving up", e)),
        };
        let bytes = sample.payload().to_bytes();
        let snap = match wire::decode::<SectorSnap>("up", &bytes) {
            Ok(s) => s,
            Err(e) => {
                c.refused_up += 1;
                tracing::warn!("refused a frame on {key}: {e} ({} so far)", c.refused_up);
                continue;
            }
        };
        heard = Instant::now();
        tx.send(snap.tick, &snap.entries)?;
        c.up += 1;
        if snap.tick == STOP {
            break;
        }
    }
    Ok(c)
}

/// Opens the client session, retrying until `timeout` (the hub may start later).
fn connect(a: &RelayArgs) -> Result<zenoh::Session, BridgeError> {
    let deadline = Instant::now() + a.common.timeout();
    let tls = super::tls_of(&a.endpoint, a.credentials.as_deref())?;
    loop {
        match zenoh::open(zconf::remote(&a.endpoint, tls.as_ref())?).wait() {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() < deadline => {
                tracing::debug!("connecting to {}: {e}", a.endpoint);
                std::thread::sleep(Duration::from_millis(200));
            }
            Err(e) => return Err(BridgeError::zenoh(format!("joining {}", a.endpoint), e)),
        }
    }
}

/// `probe relay-remote`.
pub fn remote(a: &RelayArgs) -> Result<(), BridgeError> {
    let timeout = a.common.timeout();
    let session = connect(a)?;
    // the join of a run's remote bridge, as host "probe"
    let w = ringswarm_bridge::replay::ask_welcome(&session, "probe", &a.endpoint, timeout)?;
    report(serde_json::json!({"event": "joined", "run": w.run}));
    let ns = RunNamespace::new(&a.common.run_id())?;
    let n = a.common.payload.entries();
    let node = ns.node("probe-remote")?;
    let tx = Tx::open(&node, &ns, Leg::Ping, n, timeout)?;
    let rx = Rx::open(&node, &ns, Leg::Pong, timeout)?;
    let up = zconf::frames_publisher(&session, keys::up(&w.run), "up")?;
    let (frames_tx, frames) = mpsc::channel::<Vec<u8>>();
    let stop = Arc::new(AtomicBool::new(false));
    let down = {
        let (session, ns, run, stop) = (session.clone(), ns.clone(), w.run.clone(), stop.clone());
        std::thread::Builder::new()
            .name("downlink".into())
            .spawn(move || remote_downlink(&session, &ns, &run, &frames_tx, &stop, timeout))
            .map_err(|e| BridgeError::Protocol(format!("spawning the downlink thread: {e}")))?
    };
    let (mut n_up, mut n_down, mut refused_down) = (0u64, 0u64, 0u64);
    let mut heard = Instant::now();
    let r = (|| loop {
        rx.wait(WAKE)?;
        let mut stopped = false;
        while let Some(frame) = rx.take(|_, seq, e| (seq, wire::encode("up", &snap(seq, e))))? {
            let (seq, frame) = (frame.0, frame.1?);
            up.put(frame)
                .wait()
                .map_err(|e| BridgeError::zenoh("sending up", e))?;
            n_up += 1;
            heard = Instant::now();
            stopped |= seq == STOP;
        }
        while let Ok(bytes) = frames.try_recv() {
            match wire::decode::<SectorSnap>("down", &bytes) {
                Ok(s) => {
                    tx.send(s.tick, &s.entries)?;
                    n_down += 1;
                    heard = Instant::now();
                }
                Err(e) => {
                    refused_down += 1;
                    tracing::warn!("refused a frame on the down key: {e} ({refused_down} so far)");
                }
            }
        }
        if stopped {
            return Ok(());
        }
        if heard.elapsed() >= timeout {
            return Err(idle("remote relay", timeout));
        }
    })();
    stop.store(true, Ordering::SeqCst);
    let d = down
        .join()
        .map_err(|_| BridgeError::Protocol("the downlink thread panicked".into()))?;
    r?;
    d?;
    report(serde_json::json!({
        "event": "relay", "side": "remote", "down": n_down, "up": n_up,
        "refused_down": refused_down,
    }));
    std::thread::sleep(LINGER);
    super::end_session(session);
    Ok(())
}

/// The remote relay's Zenoh thread: queues every `down` frame and rings `probe/pong`'s event.
fn remote_downlink(
    session: &zenoh::Session,
    ns: &RunNamespace,
    run: &str,
    frames: &mpsc::Sender<Vec<u8>>,
    stop: &AtomicBool,
    timeout: Duration,
) -> Result<(), BridgeError> {
    let node = ns.node("probe-remote-wake")?;
    let waker = Waker::open(&node, ns, Leg::Pong, timeout)?;
    let key = keys::down(run);
    let sub = session
        .declare_subscriber(&key)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("subscribing to {key}"), e))?;
    while !stop.load(Ordering::SeqCst) {
        match sub.recv_timeout(WAKE) {
            Ok(Some(s)) => {
                if frames.send(s.payload().to_bytes().into_owned()).is_err() {
                    break;
                }
                waker.wake()?;
            }
            Ok(None) => {}
            Err(e) => return Err(BridgeError::zenoh("receiving down", e)),
        }
    }
    Ok(())
}
