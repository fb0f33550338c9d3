//! ringswarm-bridge: a run's iceoryx2 services relayed between hosts over Zenoh.
//!
//! iceoryx2 shared memory stays inside each host; one bridge per host carries the same
//! services over Zenoh (TCP, user/password authentication), so agents and the coordinator
//! never learn that a peer is remote:
//!
//! - on the coordinator's host one [`hub`] per remote host opens the run's services as an agent would and
//!   relays tick, fields, parameters and the sector snapshots the remote host asks for;
//!   it publishes the remote agents' states and ready signals as those agents would;
//! - on a remote host the [`replay`] bridge creates the services as the coordinator would
//!   (sized for N) and replays them to the local agents.
//!
//! Only this crate links Zenoh, and it links no iceoryx2: every iceoryx2 end it holds is the
//! transport's ([`ringswarm_transport::iox::relay`] for the hub's downlink and stands and the
//! remote bridge's own `ready` listener and notifier, [`ringswarm_transport::iox::world`] for
//! the remote host's world), opened from the same service specs as the agents' and the
//! coordinator's. This crate does Zenoh, the seal, the watch over the other host and the glue.
pub mod creds;
pub mod hub;
pub mod keys;
pub mod replay;
pub mod seal;
pub mod want;
pub mod watch;
pub mod wire;
pub mod zconf;

/// Everything that can stop a bridge; each variant says which side and what.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("iceoryx2: {0}")]
    Iox(#[from] ringswarm_transport::iox::IoxError),
    #[error("zenoh: {what}: {reason}")]
    Zenoh { what: String, reason: String },
    #[error("codec: {what}: {source}")]
    Codec {
        what: &'static str,
        source: ringswarm_proto::codec::CodecError,
    },
    /// The hub handed over mission parameters that do not decode or are out of range.
    #[error("{0}")]
    Params(#[from] ringswarm_proto::config::ConfigError),
    /// The hub's scenario file.
    #[error("--scenario: {0}")]
    Scenario(#[from] ringswarm_proto::scenario::ScenarioError),
    #[error("credentials file {path}: {reason}")]
    Credentials { path: String, reason: String },
    #[error("{0}")]
    Protocol(String),
}

impl BridgeError {
    /// A Zenoh failure while doing `what`.
    pub fn zenoh(what: impl Into<String>, e: impl std::fmt::Display) -> Self {
        Self::Zenoh {
            what: what.into(),
            reason: e.to_string(),
        }
    }
}
