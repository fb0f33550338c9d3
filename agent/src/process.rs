//! The agent's process loop (DESIGN §5, §7), over any transport: publish the initial state,
//! then block for each tick, serve it, publish. Never spins: `wait_tick` blocks.
use crate::agent::{Agent, ServeError, StepError};
use ringswarm_proto::transport::AgentLink;
use std::time::{Duration, Instant};

/// How the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The coordinator asked to stop.
    Stopped,
    /// No tick for longer than the coordinator grace: the agent holds its position and exits.
    CoordinatorLost,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// How long one wait for a tick blocks before re-checking the grace.
    pub tick_timeout: Duration,
    /// Ticks absent this long ⇒ the coordinator is considered gone.
    pub coordinator_grace: Duration,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            tick_timeout: Duration::from_millis(500),
            coordinator_grace: Duration::from_secs(10),
        }
    }
}

/// Runs the agent until the coordinator stops it or disappears.
pub fn run<L: AgentLink>(agent: &mut Agent, link: &mut L, opts: Options) -> Result<Exit, L::Error> {
    link.publish_state(&agent.state())?;
    let mut last: Option<u64> = None;
    let mut last_seen = Instant::now();
    loop {
        let Some(tick) = link.wait_tick(last, opts.tick_timeout)? else {
            if last_seen.elapsed() > opts.coordinator_grace {
                return Ok(Exit::CoordinatorLost);
            }
            continue;
        };
        last_seen = Instant::now();
        last = Some(tick.tick);
        if tick.stop != 0 {
            return Ok(Exit::Stopped);
        }
        match agent.serve_tick(link, &tick) {
            Ok(_) => {}
            Err(ServeError::Link(e)) => return Err(e),
            Err(ServeError::Step(
                e @ (StepError::NoFields(_) | StepError::NotInSnapshot { .. }),
            )) => {
                // hold position and answer with the current state, so the world keeps us
                tracing::warn!("{e}; holding position");
                link.publish_state(&agent.state())?;
            }
        }
    }
}
