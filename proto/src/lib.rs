//! ringswarm-proto: what crosses a process boundary of a ringswarm run.
//!
//! - [`msg`]: the messages (fixed-size, `#[repr(C)]`, zero-copy) and the mission fields;
//! - [`codec`]: the one bincode codec every blob on the wire goes through;
//! - [`frame`]: the frames of the Unix-socket transport;
//! - [`config`]: what an agent process is told ([`config::AgentConfig`]);
//! - [`scenario`]: the scenario, its keys, parsing and validation;
//! - [`network`]: network effects (delay, jitter, loss) as reproducible draws.
pub mod codec;
pub mod config;
pub mod frame;
pub mod msg;
pub mod network;
pub mod scenario;
