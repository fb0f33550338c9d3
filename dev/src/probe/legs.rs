//! The probe's two iceoryx2 legs on one host, `probe/ping` (towards the echoing peer) and
//! `probe/pong` (back to the originator): each a publish/subscribe service of
//! `[SectorEntry]` with the message's sequence number as `u64` user header, exactly the
//! shape of a run's `sector/<s>` services, plus an event service of the same name that wakes
//! the reader, as the run's `tick` event does. Every process of a host opens them with
//! `open_or_create` and the same sizes, so start-up order does not matter.
//!
//! A message of sequence number `seq` carries [`pattern`]`(seq, n)`, so the originator can
//! check that the echo it got is the message it sent, bit for bit.
use iceoryx2::node::Node;
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ringswarm_bridge::BridgeError;
use ringswarm_proto::msg::SectorEntry;
use ringswarm_transport::iox::{IoxError, RunNamespace};
use std::time::{Duration, Instant};

/// The sequence number of the last message: every process relays or echoes it, then ends.
pub const STOP: u64 = u64::MAX;

/// One direction on a host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Leg {
    /// Originator → echoing peer (on host b: remote bridge → peer).
    Ping,
    /// Echoing peer → originator (on host a: hub bridge → originator).
    Pong,
}

impl Leg {
    fn what(self) -> &'static str {
        match self {
            Leg::Ping => "probe/ping",
            Leg::Pong => "probe/pong",
        }
    }
}

/// The payload of message `seq`: `n` entries, every field a function of `seq` and the index.
pub fn pattern(seq: u64, n: usize) -> Vec<SectorEntry> {
    let mut v = vec![SectorEntry::default(); n];
    fill(&mut v, seq);
    v
}

/// Overwrites `v` with [`pattern`]`(seq, v.len())` without allocating.
pub fn fill(v: &mut [SectorEntry], seq: u64) {
    for (i, e) in v.iter_mut().enumerate() {
        *e = SectorEntry {
            id: i as u32,
            flags: (seq as u32) ^ (i as u32),
            x: seq as f64 * 1e-3 + i as f64,
            mass: (seq as i64).wrapping_add(i as i64),
            v_world: -(i as f64) - 0.5,
        };
    }
}

type Data = publish_subscribe::PortFactory<ipc::Service, [SectorEntry], u64>;

/// Both services of one leg. Ports made from them must be dropped before them.
struct Service {
    data: Data,
    ev: event::PortFactory<ipc::Service>,
    name: String,
}

impl Service {
    /// Opens or creates the leg's services, retrying while another process is creating them.
    fn open(
        node: &Node<ipc::Service>,
        ns: &RunNamespace,
        leg: Leg,
        timeout: Duration,
    ) -> Result<Self, BridgeError> {
        let name = ns.service_name(leg.what());
        let iname = ns.iox_service_name(leg.what())?;
        let deadline = Instant::now() + timeout;
        let data = loop {
            // one publisher and one subscriber per host; a queue of 2 so a message resent
            // while the peer starts never pushes out the one it answers
            let r = node
                .service_builder(&iname)
                .publish_subscribe::<[SectorEntry]>()
                .user_header::<u64>()
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(4)
                .history_size(0)
                .subscriber_max_buffer_size(2)
                .subscriber_max_borrowed_samples(1)
                .open_or_create();
            match r {
                Ok(d) => break d,
                Err(e) if Instant::now() < deadline => {
                    tracing::debug!("{name}: {e}; retrying");
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(e) => return Err(IoxError::open(&name, e).into()),
            }
        };
        let ev = loop {
            // two notifiers: the writer, and on host b the remote bridge's Zenoh thread
            let r = node
                .service_builder(&iname)
                .event()
                .max_notifiers(2)
                .max_listeners(1)
                .max_nodes(4)
                .event_id_max_value(1)
                .open_or_create();
            match r {
                Ok(ev) => break ev,
                Err(e) if Instant::now() < deadline => {
                    tracing::debug!("{name} event: {e}; retrying");
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(e) => return Err(IoxError::open(&name, e).into()),
            }
        };
        Ok(Self { data, ev, name })
    }
}

/// The writing end of a leg: publisher and notifier (fields in drop order).
pub(crate) struct Tx {
    publisher: Publisher<ipc::Service, [SectorEntry], u64>,
    notifier: Notifier<ipc::Service>,
    svc: Service,
}

impl Tx {
    /// The writer of `leg` for messages of `n` entries.
    pub fn open(
        node: &Node<ipc::Service>,
        ns: &RunNamespace,
        leg: Leg,
        n: usize,
        timeout: Duration,
    ) -> Result<Self, BridgeError> {
        let svc = Service::open(node, ns, leg, timeout)?;
        let publisher = svc
            .data
            .publisher_builder()
            .initial_max_slice_len(n.max(1))
            .max_loaned_samples(1)
            .create()
            .map_err(|e| IoxError::port(&svc.name, "publisher", e))?;
        let notifier = svc
            .ev
            .notifier_builder()
            .default_event_id(EventId::new(0))
            .create()
            .map_err(|e| IoxError::port(&svc.name, "notifier", e))?;
        Ok(Self {
            publisher,
            notifier,
            svc,
        })
    }

    /// Publishes message `seq` (copied into shared memory) and wakes the reader.
    pub fn send(&self, seq: u64, entries: &[SectorEntry]) -> Result<(), BridgeError> {
        let name = &self.svc.name;
        let mut s = self
            .publisher
            .loan_slice_uninit(entries.len())
            .map_err(|e| IoxError::publish(name, e))?
            .write_from_slice(entries);
        *s.user_header_mut() = seq;
        s.send().map_err(|e| IoxError::publish(name, e))?;
        self.notifier
            .notify()
            .map_err(|e| IoxError::publish(name, e))?;
        Ok(())
    }
}

/// A notifier alone on a leg's event: how the remote bridge's Zenoh thread wakes its main
/// thread, which waits on that event for the peer's echoes.
pub(crate) struct Waker {
    notifier: Notifier<ipc::Service>,
    svc: Service,
}

impl Waker {
    pub fn open(
        node: &Node<ipc::Service>,
        ns: &RunNamespace,
        leg: Leg,
        timeout: Duration,
    ) -> Result<Self, BridgeError> {
        let svc = Service::open(node, ns, leg, timeout)?;
        let notifier = svc
            .ev
            .notifier_builder()
            .default_event_id(EventId::new(0))
            .create()
            .map_err(|e| IoxError::port(&svc.name, "notifier", e))?;
        Ok(Self { notifier, svc })
    }

    pub fn wake(&self) -> Result<(), BridgeError> {
        self.notifier
            .notify()
            .map_err(|e| IoxError::publish(&self.svc.name, e))?;
        Ok(())
    }
}

/// The reading end of a leg: subscriber and listener (fields in drop order).
pub(crate) struct Rx {
    subscriber: Subscriber<ipc::Service, [SectorEntry], u64>,
    listener: Listener<ipc::Service>,
    svc: Service,
}

impl Rx {
    pub fn open(
        node: &Node<ipc::Service>,
        ns: &RunNamespace,
        leg: Leg,
        timeout: Duration,
    ) -> Result<Self, BridgeError> {
        let svc = Service::open(node, ns, leg, timeout)?;
        let subscriber = svc
            .data
            .subscriber_builder()
            .create()
            .map_err(|e| IoxError::port(&svc.name, "subscriber", e))?;
        let listener = svc
            .ev
            .listener_builder()
            .create()
            .map_err(|e| IoxError::port(&svc.name, "listener", e))?;
        Ok(Self {
            subscriber,
            listener,
            svc,
        })
    }

    /// Sleeps on the event for at most `timeout` (never spins); true if woken.
    pub fn wait(&self, timeout: Duration) -> Result<bool, BridgeError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(IoxError::wait(&self.svc.name, e).into()),
        }
    }

    /// The next message, if one is there, handed to `f` in place (zero-copy) with the
    /// instant `receive()` returned it.
    pub fn take<R>(
        &self,
        f: impl FnOnce(Instant, u64, &[SectorEntry]) -> R,
    ) -> Result<Option<R>, BridgeError> {
        match self
            .subscriber
            .receive()
            .map_err(|e| IoxError::receive(&self.svc.name, e))?
        {
            Some(s) => {
                let at = Instant::now();
                Ok(Some(f(at, *s.user_header(), s.payload())))
            }
            None => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_differ_by_seq_and_fill_matches() {
        let a = pattern(7, 3);
        assert_ne!(a, pattern(8, 3));
        let mut b = pattern(1, 3);
        fill(&mut b, 7);
        assert_eq!(a, b);
        assert_eq!(a[2].id, 2);
    }
}
