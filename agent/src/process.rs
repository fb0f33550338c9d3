//! The agent's process loop (ARCHITECTURE.md: processes, timing, faults), over any transport: publish the initial
//! state, then block for each tick, serve it, publish. Never spins: `wait_tick` blocks.
//!
//! Without a coordinator (ARCHITECTURE.md: faults) an agent holds its position and republishes its state
//! every [`Options::tick_timeout`] (so a restarted coordinator gets the agents' latest samples
//! without waiting for a tick); after [`Options::coordinator_grace`] it stops by itself.
use crate::agent::{Agent, ServeError, StepError};
use ringswarm_proto::msg::MissionParams;
use ringswarm_rt::stats::DurationHist;
use ringswarm_transport::seam::AgentLink;
use std::time::{Duration, Instant};

/// How the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The coordinator asked to stop.
    Stopped,
    /// No tick for longer than the coordinator grace: the agent holds its position and exits.
    CoordinatorLost,
    /// SIGTERM/SIGINT ([`Options::stop`]): the loop ended between two ticks.
    Signalled,
}

#[derive(Debug, Clone)]
pub struct Options {
    /// How long one wait for a tick blocks before the agent republishes its state (heartbeat)
    /// and re-checks the grace.
    pub tick_timeout: Duration,
    /// Ticks absent this long ⇒ the coordinator is considered gone (`runtime.coordinator_grace`).
    /// Counted from the last tick the agent saw: before the first one, start-up (hundreds of
    /// processes opening their services) may take longer, and [`Options::startup_grace`] applies.
    pub coordinator_grace: Duration,
    /// How long the agent waits for the first tick at all.
    pub startup_grace: Duration,
    /// Free mode: own steps on the same world tick before holding (`runtime.max_staleness`).
    pub max_staleness: u64,
    /// The mission parameters the agent runs with (encoded), to tell a republished blob from a
    /// changed or corrupted one.
    pub params: Vec<u8>,
    /// Set by a signal handler: stop between two ticks (the caller then reports its counters).
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            tick_timeout: Duration::from_millis(250),
            coordinator_grace: Duration::from_secs(5),
            startup_grace: Duration::from_secs(60),
            max_staleness: 200,
            params: Vec::new(),
            stop: None,
        }
    }
}

impl Options {
    fn stopped(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
    }

    /// The scenario's timing; `params` the blob the agent started from.
    pub fn for_scenario(s: &ringswarm_proto::scenario::Scenario, params: Vec<u8>) -> Self {
        Self {
            coordinator_grace: Duration::from_secs_f64(s.runtime.coordinator_grace),
            max_staleness: s.runtime.max_staleness,
            params,
            ..Self::default()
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
    /// Steps skipped (position held) because the world's data was older than the bound.
    pub held: u64,
}

/// Checks a republished parameter blob: one that does not decode is counted and dropped (the
/// agent keeps the one it has); a valid one that differs cannot be applied mid-run and is
/// logged.
fn check_params<L: AgentLink>(
    agent: &mut Agent,
    link: &mut L,
    opts: &Options,
) -> Result<(), L::Error> {
    if let Some(blob) = link.read_params()? {
        match ringswarm_proto::codec::decode::<MissionParams>(&blob) {
            Err(e) => {
                agent.reject_params();
                tracing::warn!(
                    agent = agent.id(),
                    "rejected a mission-parameter blob: {e}; keeping the last good one"
                );
            }
            Ok(_) if blob != opts.params && !opts.params.is_empty() => tracing::warn!(
                agent = agent.id(),
                "mission parameters changed mid-run; keeping the ones this agent started with"
            ),
            Ok(_) => {}
        }
    }
    Ok(())
}

/// `--sync free`: step on the agent's own timer at `rate_hz` with the newest world data
/// (neighbour states, world velocity, fields), whatever their age, up to
/// [`Options::max_staleness`] steps on the same world tick; then hold. Records how stale the
/// data was.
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
    let mut last_publish = Instant::now();
    let mut pacer = ringswarm_rt::clock::Pacer::new(rate_hz);
    let mut steps: u64 = 0;
    let mut world_tick = None;
    let mut same_tick = 0u64;
    loop {
        if opts.stopped() {
            return Ok(Exit::Signalled);
        }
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
            link.publish_state(&agent.state())?;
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
        if last_seen.elapsed() > opts.coordinator_grace {
            return Ok(Exit::CoordinatorLost);
        }
        if world_tick == Some(tick.tick) {
            same_tick += 1;
        } else {
            world_tick = Some(tick.tick);
            same_tick = 0;
        }
        if same_tick >= opts.max_staleness {
            // the world's data is too old to move on: hold, and say so now and then
            stale.held += 1;
            if last_publish.elapsed() >= opts.tick_timeout {
                link.publish_state(&agent.state())?;
                last_publish = Instant::now();
            }
            continue;
        }
        stale.ticks.push(steps.saturating_sub(tick.tick));
        if tick.sent_ns > 0 {
            stale.latency_us.push(age.as_secs_f64() * 1e6);
        }
        steps += 1;
        check_params(agent, link, &opts)?;
        last_publish = Instant::now();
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

/// Where a lock-step agent's ticks go ([`crate::report::AgentTiming`]), recorded without
/// allocating.
#[derive(Debug, Clone, Default)]
pub struct Timing {
    pub wake: DurationHist,
    pub work: DurationHist,
    pub publish: DurationHist,
    pub answer: DurationHist,
    /// CPU time at the first tick, and the CPU time spent serving ticks since.
    cpu_at_first: Option<Duration>,
    pub cpu: Duration,
}

impl Timing {
    pub fn report(&self) -> crate::report::AgentTiming {
        crate::report::AgentTiming {
            wake: self.wake.summary(),
            work: self.work.summary(),
            publish: self.publish.summary(),
            answer: self.answer.summary(),
            cpu_s: self.cpu.as_secs_f64(),
        }
    }
}

/// Runs the agent until the coordinator stops it or disappears; records where each tick's
/// time went into `timing` (the CPU time once, at the end: no system call per tick for it).
pub fn run<L: AgentLink>(
    agent: &mut Agent,
    link: &mut L,
    opts: Options,
    timing: &mut Timing,
) -> Result<Exit, L::Error> {
    let r = run_loop(agent, link, opts, timing);
    if let Some(c0) = timing.cpu_at_first {
        timing.cpu = ringswarm_rt::stats::process_cpu().saturating_sub(c0);
    }
    r
}

fn run_loop<L: AgentLink>(
    agent: &mut Agent,
    link: &mut L,
    opts: Options,
    timing: &mut Timing,
) -> Result<Exit, L::Error> {
    link.publish_state(&agent.state())?;
    let mut last: Option<u64> = None;
    let mut last_seen = Instant::now();
    loop {
        if opts.stopped() {
            return Ok(Exit::Signalled);
        }
        let Some(tick) = link.wait_tick(last, opts.tick_timeout)? else {
            let grace = if last.is_some() {
                opts.coordinator_grace
            } else {
                opts.startup_grace.max(opts.coordinator_grace)
            };
            if last_seen.elapsed() > grace {
                return Ok(Exit::CoordinatorLost);
            }
            // hold, and republish: a straggling world or a restarted coordinator needs it
            link.publish_state(&agent.state())?;
            continue;
        };
        // after a long gap (this process was stopped, or the world was), the newest tick and
        // the newest snapshots may be one tick apart for a moment: holding once is expected
        let woke = last_seen.elapsed() > opts.tick_timeout;
        last_seen = Instant::now();
        last = Some(tick.tick);
        if tick.stop != 0 {
            return Ok(Exit::Stopped);
        }
        let woke_ns = ringswarm_proto::msg::now_ns();
        let t0 = Instant::now();
        timing
            .cpu_at_first
            .get_or_insert_with(ringswarm_rt::stats::process_cpu);
        check_params(agent, link, &opts)?;
        match agent.serve_tick(link, &tick) {
            Ok(_) => {
                if tick.sent_ns > 0 && !woke {
                    let publish = agent.last_publish();
                    timing.wake.record_ns(woke_ns.saturating_sub(tick.sent_ns));
                    timing.work.record(t0.elapsed().saturating_sub(publish));
                    timing.publish.record(publish);
                    timing
                        .answer
                        .record_ns(ringswarm_proto::msg::now_ns().saturating_sub(tick.sent_ns));
                }
            }
            Err(ServeError::Link(e)) => return Err(e),
            Err(ServeError::Step(
                e @ (StepError::NoFields(_) | StepError::NotInSnapshot { .. }),
            )) => {
                // hold position and answer with the current state, so the world keeps us
                if agent.is_joining() || woke {
                    tracing::debug!("{e}; joining or just woken");
                } else {
                    tracing::warn!("{e}; holding position");
                }
                link.publish_state(&agent.state())?;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringswarm_proto::msg::{AgentState, MissionFields, SectorEntry, Tick};
    use ringswarm_proto::scenario::Scenario;
    use std::sync::Arc;

    /// A link whose coordinator never ticks (it is still starting up, or gone).
    struct Silent {
        published: usize,
    }

    impl AgentLink for Silent {
        type Error = std::io::Error;
        fn wait_tick(
            &mut self,
            _after: Option<u64>,
            timeout: Duration,
        ) -> Result<Option<Tick>, Self::Error> {
            std::thread::sleep(timeout);
            Ok(None)
        }
        fn read_fields(
            &mut self,
            _have: Option<u64>,
        ) -> Result<Option<Arc<MissionFields>>, Self::Error> {
            Ok(None)
        }
        fn read_sectors(
            &mut self,
            _sectors: &[usize],
            _out: &mut Vec<SectorEntry>,
        ) -> Result<(), Self::Error> {
            Ok(())
        }
        fn publish_state(&mut self, _state: &AgentState) -> Result<(), Self::Error> {
            self.published += 1;
            Ok(())
        }
    }

    /// Before its first tick an agent waits the start-up grace, not the (shorter) coordinator
    /// grace: hundreds of processes opening their services take longer than 5 s (N = 1000 with
    /// every default used to lose its agents during start-up).
    #[test]
    fn the_coordinator_grace_counts_from_the_first_tick() {
        let s = Scenario::default();
        let mut agent = Agent::new(&s, 0, 0.0, 0);
        let mut link = Silent { published: 0 };
        let opts = Options {
            tick_timeout: Duration::from_millis(20),
            coordinator_grace: Duration::from_millis(100),
            startup_grace: Duration::from_millis(400),
            ..Options::default()
        };
        let t0 = Instant::now();
        let exit = run(&mut agent, &mut link, opts, &mut Timing::default()).expect("run");
        let waited = t0.elapsed();
        assert_eq!(exit, Exit::CoordinatorLost);
        assert!(
            waited >= Duration::from_millis(400),
            "gave up after {waited:?}"
        );
        assert!(waited < Duration::from_secs(3), "{waited:?}");
        // it kept announcing itself while it waited (heartbeats)
        assert!(link.published > 5, "{}", link.published);
    }
}
