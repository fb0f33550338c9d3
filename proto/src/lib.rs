//! ringswarm-proto: what every process of a ringswarm run agrees on.
//!
//! Pure math (no IPC) so it can be tested alone, plus the wire types.
pub mod clock;
pub mod codec;
pub mod frame;
pub mod grid;
pub mod guard;
pub mod iox;
pub mod kde;
pub mod kernel;
pub mod msg;
pub mod network;
pub mod ring;
pub mod scenario;
pub mod sched;
pub mod sectors;
pub mod stats;
pub mod transport;
pub mod uds;
