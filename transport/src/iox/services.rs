//! Every iceoryx2 service of a run, specified once (ARCHITECTURE.md: iceoryx2 services): name, payload and header types,
//! and the sizes iceoryx2 fixes at creation. The coordinator calls `.create()` (or
//! `.open_or_create()` when it resumes) on [`PubSubSpec::builder`] and agents call `.open()` on
//! the very same builder, so the two sides cannot drift apart: an opener that asks for more
//! than the creator made fails with iceoryx2's own incompatibility error instead of misreading.
//!
//! Sizes depend only on N (every agent is one node, the coordinator one more, plus
//! [`SLACK`] for a restarted agent whose dead predecessor is not cleaned yet): an agent knows N
//! from its command line and learns S and M from the tick service's attributes
//! ([`RunShape`](super::RunShape)).
use super::{names, state_buckets, IoxError, RunNamespace, SLACK};
use iceoryx2::node::Node;
use iceoryx2::prelude::{ipc, IceoryxSend, ZeroCopySend};
use iceoryx2::service::builder::{event, publish_subscribe};
use ringswarm_proto::msg::{AgentState, BlobHeader, FieldsHeader, SectorEntry, Tick};
use std::fmt::Debug;
use std::marker::PhantomData;

/// A publish/subscribe service: payload `P` (a type or a slice), user header `H`.
#[derive(Debug)]
pub struct PubSubSpec<P: ?Sized, H = ()> {
    /// The `what` of [`RunNamespace::service_name`].
    pub what: String,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
    /// Samples a late subscriber gets on connecting (1: "the newest", 0: none).
    pub history: usize,
    /// Per-subscriber queue; with safe overflow (iceoryx2's default) the oldest sample goes.
    pub buffer: usize,
    pub borrowed: usize,
    _types: PhantomData<(Box<P>, H)>,
}

impl<P, H> PubSubSpec<P, H>
where
    P: Debug + IceoryxSend + ?Sized + 'static,
    H: Debug + ZeroCopySend,
{
    fn new(what: String, publishers: usize, subscribers: usize, nodes: usize) -> Self {
        Self {
            what,
            max_publishers: publishers,
            max_subscribers: subscribers,
            max_nodes: nodes,
            history: 1,
            buffer: 1,
            borrowed: 1,
            _types: PhantomData,
        }
    }

    /// The service's full name, for errors and logs.
    pub fn name(&self, ns: &RunNamespace) -> String {
        ns.service_name(&self.what)
    }

    /// The builder with this spec's name, types and sizes applied; finish it with `.create()`
    /// (coordinator), `.open()` (agents) or `.open_or_create()` (a resumed coordinator).
    pub fn builder(
        &self,
        node: &Node<ipc::Service>,
        ns: &RunNamespace,
    ) -> Result<publish_subscribe::Builder<P, H, ipc::Service>, IoxError> {
        Ok(node
            .service_builder(&ns.iox_service_name(&self.what)?)
            .publish_subscribe::<P>()
            .user_header::<H>()
            .max_publishers(self.max_publishers)
            .max_subscribers(self.max_subscribers)
            .max_nodes(self.max_nodes)
            .history_size(self.history)
            .subscriber_max_buffer_size(self.buffer)
            .subscriber_max_borrowed_samples(self.borrowed))
    }
}

/// An event service.
#[derive(Debug, Clone)]
pub struct EventSpec {
    pub what: String,
    pub max_notifiers: usize,
    pub max_listeners: usize,
    pub max_nodes: usize,
    /// Largest event id (the `ready` event carries the agent id).
    pub max_event_id: Option<usize>,
}

impl EventSpec {
    pub fn name(&self, ns: &RunNamespace) -> String {
        ns.service_name(&self.what)
    }

    /// The builder with this spec applied (see [`PubSubSpec::builder`]).
    pub fn builder(
        &self,
        node: &Node<ipc::Service>,
        ns: &RunNamespace,
    ) -> Result<event::Builder<ipc::Service>, IoxError> {
        let b = node
            .service_builder(&ns.iox_service_name(&self.what)?)
            .event()
            .max_notifiers(self.max_notifiers)
            .max_listeners(self.max_listeners)
            .max_nodes(self.max_nodes);
        Ok(match self.max_event_id {
            Some(m) => b.event_id_max_value(m),
            None => b,
        })
    }
}

/// The services of a run of `n` agents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Services {
    pub n_agents: usize,
}

impl Services {
    pub fn for_agents(n_agents: usize) -> Self {
        Self { n_agents }
    }

    /// Every agent is one node, the coordinator one more.
    fn nodes(&self) -> usize {
        self.n_agents + 1 + SLACK
    }

    /// A broadcast: one writer (the coordinator), N readers, the newest sample only (buffer 1,
    /// history 1: keeps the publisher's data segment at ~2 chunks per subscriber).
    fn broadcast<P, H>(&self, what: String) -> PubSubSpec<P, H>
    where
        P: Debug + IceoryxSend + ?Sized + 'static,
        H: Debug + ZeroCopySend,
    {
        PubSubSpec::new(what, 1 + SLACK, self.n_agents + SLACK, self.nodes())
    }

    /// `tick`: the lock-step clock, world → agents; carries the run's [`RunShape`] attributes.
    ///
    /// [`RunShape`]: super::RunShape
    pub fn tick(&self) -> PubSubSpec<Tick> {
        self.broadcast(names::TICK.into())
    }

    /// The `tick` event that wakes the agents. Its ids are 0 (a tick) and 1 (the event-only
    /// floor's stop): a listener's wake-up walks one counter per possible id, and iceoryx2's
    /// default of 256 ids cost ≈ 1 µs per wake-up (measured by `bench latency`'s diagnosis).
    pub fn tick_event(&self) -> EventSpec {
        EventSpec {
            what: names::TICK.into(),
            max_notifiers: 1 + SLACK,
            max_listeners: self.n_agents + SLACK,
            max_nodes: self.nodes(),
            max_event_id: Some(1),
        }
    }

    /// `fields`: the four grid arrays (4·M values) behind a [`FieldsHeader`].
    pub fn fields(&self) -> PubSubSpec<[f64], FieldsHeader> {
        self.broadcast(names::FIELDS.into())
    }

    /// `params`: the bincode scenario behind a [`BlobHeader`]; history gives it to late joiners.
    pub fn params(&self) -> PubSubSpec<[u8], BlobHeader> {
        self.broadcast(names::PARAMS.into())
    }

    /// `sector/<s>`: the snapshot of one sector (up to N entries), the tick as user header.
    /// Two borrowed samples per subscriber: an agent holds the newest snapshot (its law reads
    /// it in place) while it receives the next one.
    pub fn sector(&self, s: usize) -> PubSubSpec<[SectorEntry], u64> {
        PubSubSpec {
            borrowed: 2,
            ..self.broadcast(names::sector(s))
        }
    }

    /// `states/<b>`: agents → world, one publisher per agent of bucket `b`, one subscriber.
    /// No history; buffer 2 so a state published just before the next tick's is not lost.
    pub fn states(&self, bucket: usize) -> PubSubSpec<AgentState> {
        let per_bucket = self.n_agents.div_ceil(state_buckets(self.n_agents));
        PubSubSpec {
            history: 0,
            buffer: 2,
            ..PubSubSpec::new(
                names::states(bucket),
                per_bucket + SLACK,
                1 + SLACK,
                per_bucket + 1 + SLACK,
            )
        }
    }

    /// `ready`: agents → world, event id = agent id ("my state is published"). Created last:
    /// an agent that can open it knows every other service exists.
    pub fn ready(&self) -> EventSpec {
        EventSpec {
            what: names::READY.into(),
            max_notifiers: self.n_agents + SLACK,
            max_listeners: 1 + SLACK,
            max_nodes: self.nodes(),
            max_event_id: Some(self.n_agents),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_follow_n() {
        let s = Services::for_agents(100);
        assert_eq!(s.tick().max_subscribers, 100 + SLACK);
        assert_eq!(s.sector(3).what, "sector/3");
        // 100 agents in 4 buckets of 25
        assert_eq!(s.states(1).max_publishers, 25 + SLACK);
        assert_eq!(s.states(1).history, 0);
        assert_eq!(s.ready().max_event_id, Some(100));
    }
}
