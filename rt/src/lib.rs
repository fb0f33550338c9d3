//! ringswarm-rt: what every process of a run does around its logic.
//!
//! Neither mathematics nor transport: the operating-system side of being one process of a
//! run, shared by the agent, the coordinator, the bridge and the launcher.
//!
//! - [`guard`]: the orphan guard (a process never outlives its launcher), the fd limit, logs;
//! - [`sched`]: agents below the world (niceness), the world optionally real-time;
//! - [`clock`]: the free-running pacer and the parsers of durations and rates;
//! - [`endpoint`]: the `tcp/ADDR:PORT` endpoints between hosts, checked where they are given;
//! - [`stats`]: duration histograms and their percentiles, process CPU time;
//! - [`run`]: a run's id and where its binaries are;
//! - [`machine`]: the machine a figure was measured on, load averages, CPU seconds.
pub mod clock;
pub mod endpoint;
pub mod guard;
pub mod machine;
pub mod run;
pub mod sched;
pub mod stats;
