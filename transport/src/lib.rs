//! ringswarm-transport: both ends of every link between the agents and the world.
//!
//! The agent and coordinator logic talk to a transport only through the [`seam`]: one trait
//! per side ([`seam::AgentLink`], [`seam::WorldLink`]). Implementations, selected by
//! `runtime.transport` (and `--engine inprocess` for the bus):
//!
//! - [`iox`]: iceoryx2 shared memory (the default): the run's namespace and janitor, every
//!   service specified once for the side that creates it and the side that opens it, the
//!   agent's end ([`iox::agent::IoxAgent`]), the world's ([`iox::world::IoxWorld`]) and the
//!   ends the host bridge holds ([`iox::relay`]);
//! - [`uds`]: Unix-domain sockets with length-prefixed bincode frames, the baseline the
//!   benches compare with ([`uds::agent::UdsAgent`], [`uds::world::UdsWorld`]);
//! - [`bus`]: the in-memory bus of the in-process engine, the deterministic oracle.
//!
//! This is the only crate that links iceoryx2, besides the measuring tools (`ringswarm-dev`):
//! the bridge relays the run's services through [`iox::relay`] and links only Zenoh.
pub mod bus;
pub mod iox;
pub mod seam;
pub mod uds;
