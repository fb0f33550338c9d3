//! The two processes of a `bench latency` row and what they agree on.
pub mod peer;
pub mod wire;
