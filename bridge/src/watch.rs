//! Whether the remote host is still there, as the hub sees it. Two signs, whichever comes
//! first:
//!
//! - **withdrawn**: the remote bridge holds a Zenoh liveliness token ([`crate::keys::alive`]);
//!   Zenoh withdraws it the moment that bridge's session ends — at once when its process dies
//!   on `tcp/` (the kernel closes its TCP connection), after Zenoh's 10 s lease on a silent
//!   link, which is also how a dead process looks on `quic/` (UDP: nothing is closed), so
//!   there the silence below comes first;
//! - **silent**: the remote bridge sends something up at least every [`BEAT`] (its agents'
//!   states, or an empty batch as a heartbeat), so nothing heard for the host timeout `T`
//!   means the link is cut: a partition shorter than `T` only makes the host's agents
//!   stragglers, a longer one loses the host.
//!
//! Nobody but the joined host can give either sign: on `quic/` the hub takes one session at a
//! time, that of a client certificate signed by the run's CA. A withdrawn token is still
//! believed only if no token is left on the key when the hub asks (a liveliness query), so a
//! token of another session (on `tcp/`, `--insecure`) cannot make the hub give up a live host.
//! (A token still held only hides a real withdrawal: the silence timer then loses the host
//! within `T`.)
//!
//! A lost host is final for the run: the hub drops its agents' nodes, the coordinator finds
//! them dead (N_live shrinks, ρ^d is rescaled) and nothing is relayed to that host any more.
use crate::{keys, BridgeError};
use std::time::{Duration, Instant};
use zenoh::handlers::FifoChannelHandler;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

/// The longest a healthy remote bridge stays silent: it sends an empty batch when it has sent
/// nothing for this long.
pub const BEAT: Duration = ringswarm_rt::clock::HOST_BEAT;

/// How long the hub waits for the answer to its liveliness query after a withdrawal.
const TOKEN_QUERY: Duration = Duration::from_millis(500);

// `--host-timeout`: one definition for the bridge and the launcher
pub use ringswarm_rt::clock::{parse_host_timeout, DEFAULT_HOST_TIMEOUT_S, HOST_TIMEOUT_S};

/// Why the hub gave a host up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Lost {
    /// Its liveliness token was withdrawn: its bridge's session ended.
    Withdrawn,
    /// Nothing heard from it for this long (≥ the host timeout).
    Silent(Duration),
}

impl Lost {
    pub fn reason(&self) -> String {
        match self {
            Lost::Withdrawn => {
                "its bridge's Zenoh session ended (liveliness token withdrawn)".into()
            }
            Lost::Silent(d) => format!("nothing heard from it for {:.2} s", d.as_secs_f64()),
        }
    }
}

/// The hub's watch over one remote host.
pub(crate) struct HostWatch {
    session: zenoh::Session,
    key: String,
    tokens: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    timeout: Duration,
    last_heard: Option<Instant>,
}

impl HostWatch {
    /// Subscribes to the run's liveliness token; the silence timer starts at the first message.
    pub fn declare(
        session: &zenoh::Session,
        run: &str,
        timeout: Duration,
    ) -> Result<Self, BridgeError> {
        let key = keys::alive(run);
        let tokens = session
            .liveliness()
            .declare_subscriber(&key)
            .history(true)
            .wait()
            .map_err(|e| BridgeError::zenoh(format!("watching {key}"), e))?;
        Ok(Self {
            session: session.clone(),
            key,
            tokens,
            timeout,
            last_heard: None,
        })
    }

    /// Whether any liveliness token is still declared on the key (asked, not remembered: a
    /// withdrawal seen may be a rogue's own token). A failed query believes the withdrawal.
    fn token_left(&self) -> bool {
        let replies = match self
            .session
            .liveliness()
            .get(&self.key)
            .timeout(TOKEN_QUERY)
            .wait()
        {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!("asking for tokens on {}: {e}", self.key);
                return false;
            }
        };
        let mut left = false;
        while let Ok(r) = replies.recv() {
            left |= r.result().is_ok_and(|s| s.kind() == SampleKind::Put);
        }
        left
    }

    /// Something arrived from the host.
    pub fn heard(&mut self, now: Instant) {
        self.last_heard = Some(now);
    }

    /// Whether the host is lost by now.
    pub fn check(&mut self, now: Instant) -> Option<Lost> {
        let mut withdrawn = false;
        while let Ok(Some(s)) = self.tokens.try_recv() {
            match s.kind() {
                SampleKind::Put => tracing::info!("remote host alive ({})", s.key_expr()),
                SampleKind::Delete => withdrawn = true,
            }
        }
        // one query however many withdrawals queued up (a rogue may flicker a token)
        if withdrawn {
            if !self.token_left() {
                return Some(Lost::Withdrawn);
            }
            tracing::warn!(
                "a token on {} was withdrawn, another is still held",
                self.key
            );
        }
        let quiet = now.duration_since(self.last_heard?);
        (quiet >= self.timeout).then_some(Lost::Silent(quiet))
    }
}
