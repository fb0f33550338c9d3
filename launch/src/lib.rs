//! ringswarm-launch: the `ringswarm` binary's own parts — running a scenario as real
//! processes and supervising them, several hosts, the machine's limits, and the benches.
//! The engine, experiments and outputs it drives are the `ringswarm` library's.
pub mod bench;
pub mod cli;
pub mod hosts;
pub mod preflight;
pub mod processes;
