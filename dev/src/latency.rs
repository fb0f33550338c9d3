//! The two processes of a `bench latency` row and what they agree on: the runtime's own
//! links for the iceoryx2 and uds rows ([`link`]), the raw-datagram floor beside them
//! ([`peer`]).
pub mod link;
pub mod peer;
pub mod wire;
