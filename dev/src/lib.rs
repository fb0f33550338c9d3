//! ringswarm-dev: the tools that measure and attack ringswarm, kept out of the binaries a
//! user runs (`ringswarm`, `ringswarm-bridge`). The benches and tests spawn the
//! `ringswarm-dev` binary, found beside them like the run's own binaries.
//!
//! - [`engine_case`]: one case of `bench engine` in a fresh process (its own peak memory);
//! - [`floor`]: the event-only lock-step floor of `bench scaling` (wake-ups, no data, no law);
//! - [`latency`]: the two peers of each `bench latency` row;
//! - [`pki`]: certificates for the tests and benches (good, expired, of another CA);
//! - [`probe`]: the one-hop latency probe over the bridge between hosts;
//! - [`rogue`]: a foreign Zenoh client for the security tests.
pub mod engine_case;
pub mod floor;
pub mod latency;
pub mod pki;
pub mod probe;
pub mod rogue;
