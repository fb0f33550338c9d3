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

/// Staleness seen by a free-running agent.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Staleness {
    /// Own steps minus the world tick used, per step.
    pub ticks: Vec<u64>,
    /// Wall time from the world's publication of the tick to its use, µs, per step.
    pub latency_us: Vec<f64>,
}

/// `--sync free`: step on the agent's own timer at `rate_hz` with the newest world data
/// (neighbour states, world velocity, fields), whatever their age; record how stale they were.
pub fn run_free<L: AgentLink>(
    agent: &mut Agent,
    link: &mut L,
    rate_hz: f64,
    opts: Options,
    stale: &mut Staleness,
) -> Result<Exit, L::Error> {
    link.publish_state(&agent.state())?;
    // wait for the first world tick (blocking), then run on the timer
    let mut last_seen = Instant::now();
    let mut pacer = ringswarm_proto::clock::Pacer::new(rate_hz);
    let mut steps: u64 = 0;
    loop {
        let got = if steps == 0 {
            link.wait_tick(None, opts.tick_timeout)?
        } else {
            pacer.wait();
            link.wait_tick(None, Duration::ZERO)?
        };
        let Some(tick) = got else {
            if last_seen.elapsed() > opts.coordinator_grace {
                return Ok(Exit::CoordinatorLost);
            }
            continue;
        };
        if tick.stop != 0 {
            return Ok(Exit::Stopped);
        }
        if steps == 0 {
            pacer.restart();
        }
        let now = ringswarm_proto::msg::now_ns();
        // the world's tick is as fresh as its publication: a dead coordinator stops refreshing it
        let age = Duration::from_nanos(now.saturating_sub(tick.sent_ns));
        last_seen = Instant::now().checked_sub(age).unwrap_or_else(Instant::now);
        stale.ticks.push(steps.saturating_sub(tick.tick));
        if tick.sent_ns > 0 {
            stale.latency_us.push(age.as_secs_f64() * 1e6);
        }
        steps += 1;
        match agent.serve_tick(link, &tick) {
            Ok(_) => {}
            Err(ServeError::Link(e)) => return Err(e),
            Err(ServeError::Step(e)) => {
                tracing::debug!("{e}; holding position");
                link.publish_state(&agent.state())?;
            }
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
