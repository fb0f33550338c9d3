//! ringswarm-coordinator: the mission (what the swarm should look like), the world (what nature
//! does to the agents and what their sensors perceive), the clock and the monitor.
//!
//! The coordinator never computes a control input u_i and keeps no state it cannot rebuild from
//! the agents' latest samples (ARCHITECTURE.md, "What each process may know").
pub mod coordinator;

pub mod liveness;
pub mod mission;
pub mod monitor;
pub mod recording;
pub mod report;
pub mod runtime;
pub mod target;

pub mod world;

pub use coordinator::{Coordinator, TickOutput};
