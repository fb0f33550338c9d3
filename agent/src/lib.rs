//! ringswarm-agent: one robot of the swarm.
//!
//! The controller sees only what ARCHITECTURE.md, "What each process may know" allows: its own state, the neighbours within the
//! sensing radius r_s (a [`sensing::Neighbourhood`], which can only be built by filtering with
//! r_s) and the mission broadcast. The plant (nature) is separate and the controller never
//! reads it.
pub mod agent;
pub mod control;

pub mod mass;
pub mod perception;
pub mod plant;
pub mod process;
pub mod report;
pub mod sensing;
pub mod tables;

pub use agent::Agent;
