//! The `zenoh` row: the same ping-pong with Zenoh alone, the run's configurations and
//! certificates ([`ringswarm_bridge::zconf`]) and the run's publisher settings (express, blocking
//! congestion control), but no relay process, no iceoryx2 and no codec: a message is
//! `seq` (8 bytes, little-endian) followed by the payload's bytes, and the peer puts the very
//! sample it got back. What the `bridge` row costs above this is what our bridge adds.
//! Keys: `ringswarm/<run>/raw/ping` and `…/raw/pong`.
use super::legs::{pattern, STOP};
use super::ping::{measure, Echo, Hop, Measured, WAKE};
use super::{PingArgs, PongArgs};
use ringswarm_bridge::{zconf, BridgeError};
use std::time::{Duration, Instant};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;
use zenoh::Wait;

/// How long the peer stays after echoing the stop message, so Zenoh flushes it.
const LINGER: Duration = Duration::from_millis(200);

/// The bytes of message `seq` of `n` entries.
fn message(seq: u64, n: usize) -> Vec<u8> {
    let mut b = Vec::with_capacity(8 + 32 * n);
    b.extend_from_slice(&seq.to_le_bytes());
    for e in pattern(seq, n) {
        b.extend_from_slice(&e.id.to_le_bytes());
        b.extend_from_slice(&e.flags.to_le_bytes());
        b.extend_from_slice(&e.x.to_le_bytes());
        b.extend_from_slice(&e.mass.to_le_bytes());
        b.extend_from_slice(&e.v_world.to_le_bytes());
    }
    b
}

fn seq_of(b: &[u8]) -> Option<u64> {
    let head: [u8; 8] = b.get(..8)?.try_into().ok()?;
    Some(u64::from_le_bytes(head))
}

struct RawHop {
    publisher: Publisher<'static>,
    sub: Subscriber<FifoChannelHandler<Sample>>,
    n: usize,
    expect: Vec<u8>,
    pending: Option<Vec<u8>>,
}

impl Hop for RawHop {
    fn prepare(&mut self, seq: u64) {
        self.expect = message(seq, self.n);
        self.pending = Some(self.expect.clone());
    }

    fn send(&mut self) -> Result<(), BridgeError> {
        let m = self.pending.take().unwrap_or_default();
        self.publisher
            .put(m)
            .wait()
            .map_err(|e| BridgeError::zenoh("sending ping", e))
    }

    fn next(&mut self, left: Duration) -> Result<Option<Echo>, BridgeError> {
        match self.sub.recv_timeout(left) {
            Ok(Some(s)) => {
                let at = Instant::now();
                let b = s.payload().to_bytes();
                Ok(Some(Echo {
                    at,
                    seq: seq_of(&b).unwrap_or(0),
                    intact: *b == *self.expect,
                }))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(BridgeError::zenoh("receiving pong", e)),
        }
    }
}

/// The originator: a router on `--listen`, as the hub is.
pub fn ping(a: &PingArgs) -> Result<Measured, BridgeError> {
    let listen = a.listen.clone().unwrap_or_default();
    let tls = super::tls_of(&listen, a.credentials.as_deref())?;
    let session = zenoh::open(zconf::hub(&listen, tls.as_ref())?)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("listening on {listen}"), e))?;
    let run = a.common.run_id();
    let publisher = session
        .declare_publisher(format!("ringswarm/{run}/raw/ping"))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| BridgeError::zenoh("declaring the ping publisher", e))?;
    let sub = session
        .declare_subscriber(format!("ringswarm/{run}/raw/pong"))
        .wait()
        .map_err(|e| BridgeError::zenoh("subscribing to pong", e))?;
    let mut hop = RawHop {
        publisher,
        sub,
        n: a.common.payload.entries(),
        expect: Vec::new(),
        pending: None,
    };
    let m = measure(&mut hop, a)?;
    // the peer lingers after the stop; leave it time to see its echo through
    std::thread::sleep(LINGER);
    Ok(m)
}

/// The peer: a client of `--connect`, as a remote bridge is; echoes until the stop message.
pub fn pong(a: &PongArgs) -> Result<(), BridgeError> {
    let connect = a.connect.clone().unwrap_or_default();
    let tls = super::tls_of(&connect, a.credentials.as_deref())?;
    let timeout = a.common.timeout();
    let deadline = Instant::now() + timeout;
    let session = loop {
        match zenoh::open(zconf::remote(&connect, tls.as_ref())?).wait() {
            Ok(s) => break s,
            Err(e) if Instant::now() < deadline => {
                tracing::debug!("connecting to {connect}: {e}");
                std::thread::sleep(Duration::from_millis(200));
            }
            Err(e) => return Err(BridgeError::zenoh(format!("joining {connect}"), e)),
        }
    };
    let sub = session
        .declare_subscriber("ringswarm/*/raw/ping")
        .wait()
        .map_err(|e| BridgeError::zenoh("subscribing to ping", e))?;
    let mut publisher: Option<Publisher<'static>> = None;
    let mut echoed = 0u64;
    let mut heard = Instant::now();
    loop {
        let s = match sub.recv_timeout(WAKE) {
            Ok(Some(s)) => s,
            Ok(None) if heard.elapsed() >= timeout => {
                return Err(BridgeError::Protocol(format!(
                    "nothing to echo for {timeout:?}: the originator is gone"
                )))
            }
            Ok(None) => continue,
            Err(e) => return Err(BridgeError::zenoh("receiving ping", e)),
        };
        heard = Instant::now();
        if publisher.is_none() {
            let key = s.key_expr().as_str().replace("/raw/ping", "/raw/pong");
            publisher = Some(
                session
                    .declare_publisher(key)
                    .congestion_control(zenoh::qos::CongestionControl::Block)
                    .express(true)
                    .wait()
                    .map_err(|e| BridgeError::zenoh("declaring the pong publisher", e))?,
            );
        }
        let seq = seq_of(&s.payload().to_bytes());
        if let Some(p) = &publisher {
            p.put(s.payload().clone())
                .wait()
                .map_err(|e| BridgeError::zenoh("sending pong", e))?;
            echoed += 1;
        }
        if seq == Some(STOP) {
            break;
        }
    }
    println!(
        "{}",
        serde_json::json!({"event": "pong", "mode": "zenoh", "echoed": echoed})
    );
    std::thread::sleep(LINGER);
    super::end_session(session);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_carries_its_seq_and_the_payload_size() {
        let m = message(42, 1000);
        assert_eq!(m.len(), 8 + 32_000);
        assert_eq!(seq_of(&m), Some(42));
        assert_ne!(message(43, 1000)[8..], m[8..]);
        assert_eq!(seq_of(b"short"), None);
    }
}
