//! The originator's timing loop ([`measure`], the same for every row) and the iceoryx2 ends
//! of the `iox` and `bridge` rows: [`ping`] on host a, [`pong`] (the echoing peer).
//!
//! Start-up: the originator resends a first message every [`RESEND`] until its echo comes
//! back (the peer, or the remote relay, may not be subscribed yet; nothing queues for a
//! reader that is not there). Then `warmup + count` round trips, message k sent at
//! t₀ + k·period, each waiting for its own echo (an older echo is counted `late` and
//! dropped, anything else `stray`); a round trip's echo that differs from what was sent is an
//! error. Only the last `count` are recorded: one-hop = (t_echo − t_send) / 2.
use super::kids::Kid;
use super::legs::{fill, Leg, Rx, Tx, STOP};
use super::{Mode, PingArgs, PongArgs};
use ringswarm_bridge::BridgeError;
use ringswarm_proto::msg::SectorEntry;
use ringswarm_rt::stats::DurationHist;
use ringswarm_transport::iox::RunNamespace;
use std::time::{Duration, Instant};

/// How often the first message is resent until the peer answers.
pub const RESEND: Duration = Duration::from_millis(100);
/// How often a blocked peer looks up from its wait (idle timeout).
pub const WAKE: Duration = Duration::from_millis(200);
/// How long a child has to end after the stop message went round.
const CHILD_END: Duration = Duration::from_secs(10);

/// An echo as the originator got it.
#[derive(Debug, Clone, Copy)]
pub struct Echo {
    /// When the receive returned it (before any check).
    pub at: Instant,
    pub seq: u64,
    /// Its payload equals that of the message last sent (meaningful when `seq` matches).
    pub intact: bool,
}

/// One row's way there and back, seen from the originator.
pub trait Hop {
    /// Builds message `seq` (outside the timed span).
    fn prepare(&mut self, seq: u64);
    /// Sends the prepared message.
    fn send(&mut self) -> Result<(), BridgeError>;
    /// Blocks up to `left` for the next echo.
    fn next(&mut self, left: Duration) -> Result<Option<Echo>, BridgeError>;
}

/// Percentiles of one histogram, µs.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Percentiles {
    fn of(h: &DurationHist) -> Self {
        let s = h.summary();
        Self {
            count: s.count,
            p50: s.p50_us,
            p99: s.p99_us,
            p999: h.quantile_us(0.999),
            max: s.max_us,
        }
    }
}

/// What [`measure`] found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Measured {
    /// (t_echo − t_send) / 2, µs.
    pub one_hop_us: Percentiles,
    /// t_echo − t_send, µs.
    pub rtt_us: Percentiles,
    /// From the first message to its first echo, ms (the peer's and relays' start-up).
    pub connect_ms: f64,
    /// Wall time of the recorded rounds, s.
    pub seconds: f64,
    pub late: u64,
    pub stray: u64,
}

#[derive(Default)]
struct Odd {
    late: u64,
    stray: u64,
}

/// Waits until `until` for the echo of `seq`; its arrival instant.
fn echo_of(
    hop: &mut dyn Hop,
    seq: u64,
    until: Instant,
    odd: &mut Odd,
) -> Result<Option<Instant>, BridgeError> {
    while let Some(left) = until.checked_duration_since(Instant::now()) {
        match hop.next(left)? {
            None => {}
            Some(e) if e.seq == seq => {
                if !e.intact {
                    return Err(BridgeError::Protocol(format!(
                        "the echo of message {seq} differs from what was sent"
                    )));
                }
                return Ok(Some(e.at));
            }
            Some(e) if e.seq < seq => odd.late += 1,
            Some(e) => {
                odd.stray += 1;
                tracing::warn!(
                    "an echo of message {} never sent (waiting for {seq})",
                    e.seq
                );
            }
        }
    }
    Ok(None)
}

/// The timing loop (see the module doc), ending with the stop message.
pub fn measure(hop: &mut dyn Hop, a: &PingArgs) -> Result<Measured, BridgeError> {
    let timeout = a.common.timeout();
    let mut odd = Odd::default();
    let t_connect = Instant::now();
    let mut seq = 0u64;
    loop {
        hop.prepare(seq);
        hop.send()?;
        if echo_of(hop, seq, Instant::now() + RESEND, &mut odd)?.is_some() {
            break;
        }
        if t_connect.elapsed() >= timeout {
            return Err(BridgeError::Protocol(format!(
                "no echo within {timeout:?}: is the peer up?"
            )));
        }
        seq += 1;
    }
    let connect_ms = t_connect.elapsed().as_secs_f64() * 1e3;
    let period = Duration::from_secs_f64(a.period_ms / 1e3);
    let (mut one_hop, mut rtt) = (DurationHist::with_digits(3), DurationHist::with_digits(3));
    let start = Instant::now();
    let mut recording = start;
    for k in 0..a.warmup + a.count {
        seq += 1;
        if k == a.warmup {
            recording = Instant::now();
        }
        hop.prepare(seq);
        if let Some(wait) = (start + period * k as u32).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let t0 = Instant::now();
        hop.send()?;
        let at = echo_of(hop, seq, t0 + timeout, &mut odd)?.ok_or_else(|| {
            BridgeError::Protocol(format!("no echo of message {seq} within {timeout:?}"))
        })?;
        if k >= a.warmup {
            let d = at - t0;
            rtt.record(d);
            one_hop.record(d / 2);
        }
    }
    let seconds = recording.elapsed().as_secs_f64();
    hop.prepare(STOP);
    hop.send()?;
    if echo_of(hop, STOP, Instant::now() + timeout, &mut odd)?.is_none() {
        return Err(BridgeError::Protocol(format!(
            "the stop message did not come back within {timeout:?}"
        )));
    }
    Ok(Measured {
        one_hop_us: Percentiles::of(&one_hop),
        rtt_us: Percentiles::of(&rtt),
        connect_ms,
        seconds,
        late: odd.late,
        stray: odd.stray,
    })
}

/// The originator's iceoryx2 end: writes `probe/ping`, reads `probe/pong`.
struct IoxHop {
    tx: Tx,
    rx: Rx,
    msg: Vec<SectorEntry>,
    seq: u64,
}

impl Hop for IoxHop {
    fn prepare(&mut self, seq: u64) {
        self.seq = seq;
        fill(&mut self.msg, seq);
    }

    fn send(&mut self) -> Result<(), BridgeError> {
        self.tx.send(self.seq, &self.msg)
    }

    fn next(&mut self, left: Duration) -> Result<Option<Echo>, BridgeError> {
        let deadline = Instant::now() + left;
        loop {
            let msg = &self.msg;
            if let Some(e) = self.rx.take(|at, seq, entries| Echo {
                at,
                seq,
                intact: entries == msg.as_slice(),
            })? {
                return Ok(Some(e));
            }
            match deadline.checked_duration_since(Instant::now()) {
                Some(l) if !l.is_zero() => {
                    self.rx.wait(l)?;
                }
                _ => return Ok(None),
            }
        }
    }
}

/// The result line of `probe ping`.
#[derive(Debug, serde::Serialize)]
struct PingReport<'a> {
    event: &'static str,
    mode: Mode,
    payload: super::Payload,
    bytes: usize,
    warmup: u64,
    count: u64,
    period_ms: f64,
    #[serde(flatten)]
    measured: &'a Measured,
    /// The hub relay's counts (`bridge`), the one-host peer's (`iox`).
    peer: Option<serde_json::Value>,
}

fn print_json(v: &impl serde::Serialize) -> Result<(), BridgeError> {
    let line = serde_json::to_string(v).map_err(|e| BridgeError::Protocol(e.to_string()))?;
    println!("{line}");
    Ok(())
}

/// `probe ping`: runs the row and prints one `result` line.
pub fn ping(a: &PingArgs) -> Result<(), BridgeError> {
    let (measured, peer) = match a.mode {
        Mode::Zenoh => (super::raw::ping(a)?, None),
        Mode::Iox | Mode::Bridge => iox_ping(a)?,
    };
    print_json(&PingReport {
        event: "result",
        mode: a.mode,
        payload: a.common.payload,
        bytes: a.common.payload.bytes(),
        warmup: a.warmup,
        count: a.count,
        period_ms: a.period_ms,
        measured: &measured,
        peer,
    })
}

fn iox_ping(a: &PingArgs) -> Result<(Measured, Option<serde_json::Value>), BridgeError> {
    let run = a.common.run_id();
    let ns = RunNamespace::new(&run)?;
    let timeout = a.common.timeout();
    let mut args = a.common.child_args(&run);
    let (kid, event) = match a.mode {
        Mode::Bridge => {
            args.splice(0..0, ["relay-hub".to_string()]);
            args.extend(["--endpoint".into(), a.listen.clone().unwrap_or_default()]);
            if let Some(creds) = &a.credentials {
                args.extend(["--credentials".into(), creds.display().to_string()]);
            }
            (Kid::spawn("hub relay", &args)?, "relay")
        }
        _ => {
            args.splice(0..0, ["pong".to_string(), "--mode".into(), "iox".into()]);
            (Kid::spawn("one-host peer", &args)?, "pong")
        }
    };
    let r = (|| {
        if a.mode == Mode::Bridge {
            kid.wait_event("listening", timeout)?;
        }
        let node = ns.node("probe-ping")?;
        let n = a.common.payload.entries();
        let mut hop = IoxHop {
            tx: Tx::open(&node, &ns, Leg::Ping, n, timeout)?,
            rx: Rx::open(&node, &ns, Leg::Pong, timeout)?,
            msg: vec![SectorEntry::default(); n],
            seq: 0,
        };
        measure(&mut hop, a)
    })();
    // the child ends after the stop message (or is killed), then the host's files go
    let peer = match r {
        Ok(_) => kid.finish(event, CHILD_END),
        Err(_) => {
            drop(kid);
            Ok(None)
        }
    };
    let removed = ns.remove_all();
    let m = r?;
    let peer = peer?;
    removed
        .map_err(|e| BridgeError::Protocol(format!("removing the probe's iceoryx2 files: {e}")))?;
    Ok((m, peer))
}

/// The result line of `probe pong`.
#[derive(Debug, serde::Serialize)]
struct PongReport {
    event: &'static str,
    mode: Mode,
    echoed: u64,
    /// The remote relay's counts (`bridge`).
    relay: Option<serde_json::Value>,
}

/// `probe pong`: echoes every message until the stop message, then prints one `pong` line.
pub fn pong(a: &PongArgs) -> Result<(), BridgeError> {
    if a.mode == Mode::Zenoh {
        return super::raw::pong(a);
    }
    let run = a.common.run_id();
    let ns = RunNamespace::new(&run)?;
    let timeout = a.common.timeout();
    let kid = match a.mode {
        Mode::Bridge => {
            let mut args = a.common.child_args(&run);
            args.splice(0..0, ["relay-remote".to_string()]);
            args.extend(["--endpoint".into(), a.connect.clone().unwrap_or_default()]);
            if let Some(creds) = &a.credentials {
                args.extend(["--credentials".into(), creds.display().to_string()]);
            }
            Some(Kid::spawn("remote relay", &args)?)
        }
        _ => None,
    };
    let r = echo_all(&ns, a.common.payload.entries(), timeout);
    let relay = match (kid, &r) {
        (Some(k), Ok(_)) => k.finish("relay", CHILD_END),
        _ => Ok(None),
    };
    let removed = ns.remove_all();
    let echoed = r?;
    let relay = relay?;
    removed
        .map_err(|e| BridgeError::Protocol(format!("removing the probe's iceoryx2 files: {e}")))?;
    print_json(&PongReport {
        event: "pong",
        mode: a.mode,
        echoed,
        relay,
    })
}

/// Reads `probe/ping`, writes each message back on `probe/pong`, until the stop message.
fn echo_all(ns: &RunNamespace, n: usize, timeout: Duration) -> Result<u64, BridgeError> {
    let node = ns.node("probe-pong")?;
    let rx = Rx::open(&node, ns, Leg::Ping, timeout)?;
    let tx = Tx::open(&node, ns, Leg::Pong, n, timeout)?;
    let mut echoed = 0u64;
    let mut heard = Instant::now();
    loop {
        // straight from the sample's shared memory into the echo's
        while let Some(r) = rx.take(|_, seq, entries| tx.send(seq, entries).map(|()| seq))? {
            let seq = r?;
            echoed += 1;
            heard = Instant::now();
            if seq == STOP {
                return Ok(echoed);
            }
        }
        if heard.elapsed() >= timeout {
            return Err(BridgeError::Protocol(format!(
                "nothing to echo for {timeout:?}: the originator is gone"
            )));
        }
        rx.wait(WAKE)?;
    }
}
