//! The two processes of a `bench latency` row and what they agree on: the runtime's own
//! links for the iceoryx2 and uds rows ([`link`]), the kernel floors beside them ([`peer`]:
//! a Unix datagram round trip; [`futex`]: a futex wake-up).
pub mod futex;
pub mod link;
pub mod peer;
pub mod wire;
