//! ringswarm-launch: the `ringswarm` CLI as a library — engines, the paper-grid reference,
//! experiments and the output contract (ARCHITECTURE.md: processes; README: experiments, CLI).
pub mod bench;

pub mod effects;
pub mod engine;
pub mod experiment;
pub mod fault;
pub mod hosts;
pub mod output;
pub mod plot;
pub mod preflight;
pub mod processes;
pub mod reference;
pub mod report;
