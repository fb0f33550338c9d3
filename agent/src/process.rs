//! The agent's process loop (ARCHITECTURE.md, "Processes", "Timing", "Faults and recovery"), over any transport: publish the initial
//! state, then block for each tick, serve it, publish. Never spins: `wait_tick` blocks.
//!
//! Without a coordinator (ARCHITECTURE.md, "Faults and recovery") an agent holds its position and republishes its state
//! every [`Options::tick_timeout`] (so a restarted coordinator gets the agents' latest samples
//! without waiting for a tick); after [`Options::coordinator_grace`] it stops by itself.
use crate::agent::{Agent, ServeError, StepError};
use ringswarm_proto::config::AgentConfig;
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

    /// The agent's timing as its run told it; `params` the blob the agent started from.
    pub fn for_config(c: &ringswarm_proto::config::AgentConfig, params: Vec<u8>) -> Self {
        Self {
            coordinator_grace: Duration::from_secs_f64(c.timing.coordinator_grace),
            max_staleness: c.timing.max_staleness,
            params,
            ..Self::default()
        }
    }
}

/// Steps on one world tick whose age in world ticks waits for the next tick (which tells the
/// world's pace); beyond this many, the rest are counted at the age of the newest of them (an
/// upper bound). Only a stalled world with `runtime.max_staleness` above it gets there.
const PENDING: usize = 256;

/// Values in each quantile sketch of the exit report ([`Staleness::age_us_sketch`]).
pub const SKETCH: usize = 200;

/// How stale the data a free-running agent acted on was, in memory fixed at creation (two
/// histograms and one short buffer): an agent may run for hours at ~1 kHz, and every step is
/// recorded.
///
/// Per step, the data's age — the world tick the step used (its fields, snapshots and world
/// velocity), from its publication by the world to the step:
/// - in µs: now − the tick's publication time;
/// - in world ticks: how many ticks the world published after that one and before the step.
///   An agent reads the newest tick it has, so on one host this is 0 unless the delivery lags
///   (a bridge, a busy socket); it is known once the next tick arrives, whose number and
///   publication time give the world's pace in between (ticks in between are taken as evenly
///   spaced; the last tick of a run is closed at the pace before it).
///
/// Per world tick used: how many of its own steps the agent took on it (at most
/// `runtime.max_staleness`: then it holds).
#[derive(Debug, Clone)]
pub struct Staleness {
    /// Steps skipped (position held) because the world's data was older than the bound.
    pub held: u64,
    /// Steps taken; world ticks used (closed), the steps taken on those, the most on one.
    steps: u64,
    ticks_used: u64,
    closed_steps: u64,
    steps_per_tick_max: u64,
    /// The world tick being stepped on: its number, its publication time (ns since the Unix
    /// epoch) and the steps taken on it.
    current: Option<(u64, u64, u64)>,
    /// The steps on `current` whose age in ticks is not known yet: ns since its publication.
    pending: Vec<u64>,
    /// Steps on `current` beyond [`PENDING`]: how many, and the newest one's offset.
    overflow: (u64, u64),
    /// The world's pace between the last two ticks used (ticks, ns): for the steps on the
    /// last tick of a run, which no newer tick closes.
    pace: Option<(u64, u64)>,
    age_ticks: Option<hdrhistogram::Histogram<u64>>,
    age: DurationHist,
}

impl Default for Staleness {
    fn default() -> Self {
        Self {
            held: 0,
            steps: 0,
            ticks_used: 0,
            closed_steps: 0,
            steps_per_tick_max: 0,
            current: None,
            pending: Vec::with_capacity(PENDING),
            overflow: (0, 0),
            pace: None,
            // constant bounds within hdrhistogram's limits (2 significant digits, exact below
            // 256): `Some`; a `None` would only record nothing, never panic
            age_ticks: hdrhistogram::Histogram::new_with_bounds(1, 1 << 32, 2).ok(),
            age: DurationHist::new(),
        }
    }
}

impl Staleness {
    /// One step taken at `now_ns` on world tick `tick`, published at `sent_ns` (0: unknown,
    /// the step then counts for the steps per tick only).
    pub fn step(&mut self, tick: u64, sent_ns: u64, now_ns: u64) {
        match self.current {
            Some((t, _, ref mut n)) if t == tick => *n += 1,
            _ => {
                self.close(Some((tick, sent_ns)));
                self.current = Some((tick, sent_ns, 1));
            }
        }
        self.steps += 1;
        if sent_ns == 0 {
            return;
        }
        let offset = now_ns.saturating_sub(sent_ns);
        self.age.record_ns(offset);
        if self.pending.len() < PENDING {
            self.pending.push(offset);
        } else {
            self.overflow = (self.overflow.0 + 1, offset);
        }
    }

    /// Closes the tick being stepped on: its steps per tick, and its steps' ages in ticks now
    /// that `next` (the next tick's number and publication time) tells the world's pace in
    /// between; without one (the run ended, or a clock went back), the last pace seen.
    fn close(&mut self, next: Option<(u64, u64)>) {
        let Some((tick, sent, n)) = self.current.take() else {
            return;
        };
        self.ticks_used += 1;
        self.closed_steps += n;
        self.steps_per_tick_max = self.steps_per_tick_max.max(n);
        if let Some((t, s)) = next.filter(|&(t, s)| t > tick && s > sent && sent > 0) {
            self.pace = Some((t - tick, s - sent));
        }
        // ticks published in (sent, sent + offset]: offset / period; no pace known yet (a
        // single tick): the step had the newest there was
        let pace = self.pace;
        let age = |offset: u64| {
            pace.map_or(0, |(dt, ds)| {
                (u128::from(offset) * u128::from(dt) / u128::from(ds)) as u64
            })
        };
        if let Some(h) = &mut self.age_ticks {
            for &o in &self.pending {
                h.saturating_record(age(o));
            }
            if self.overflow.0 > 0 {
                // the newest step's age bounds those before it
                let _ = h.record_n(age(self.overflow.1).min(h.high()), self.overflow.0);
            }
        }
        self.pending.clear();
        self.overflow = (0, 0);
    }

    /// Ends the recording: the steps on the last tick are closed by `next` (the stop tick,
    /// when it says when it was published) or at the last pace seen.
    pub fn finish(&mut self, next: Option<(u64, u64)>) {
        self.close(next);
    }

    /// Steps taken (not held).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Own steps per world tick used: the mean, and the most on one tick (ticks closed by a
    /// newer one or by [`Staleness::finish`]; 0 before any).
    pub fn steps_per_world_tick(&self) -> (f64, u64) {
        if self.ticks_used == 0 {
            return (0.0, 0);
        }
        (
            self.closed_steps as f64 / self.ticks_used as f64,
            self.steps_per_tick_max,
        )
    }

    /// The data's age in world ticks at `q` ∈ [0, 1] (closed ticks only; 0 when empty).
    pub fn age_ticks(&self, q: f64) -> u64 {
        self.age_ticks
            .as_ref()
            .filter(|h| !h.is_empty())
            .map_or(0, |h| h.value_at_quantile(q.clamp(0.0, 1.0)))
    }

    /// The data's age in µs at `q` ∈ [0, 1] (0 when empty).
    pub fn age_us(&self, q: f64) -> f64 {
        self.age.quantile_us(q)
    }

    /// [`SKETCH`] ages in world ticks at evenly spaced quantiles 0, …, 1 (min to max): what the
    /// exit report carries, so the launcher can pool agents into percentiles. Empty without
    /// a recorded age.
    pub fn age_ticks_sketch(&self) -> Vec<u64> {
        if self.age_ticks.as_ref().is_none_or(|h| h.is_empty()) {
            return Vec::new();
        }
        quantiles().map(|q| self.age_ticks(q)).collect()
    }

    /// Likewise for the age in µs.
    pub fn age_us_sketch(&self) -> Vec<f64> {
        if self.age.is_empty() {
            return Vec::new();
        }
        quantiles().map(|q| self.age_us(q)).collect()
    }
}

/// [`SKETCH`] evenly spaced quantiles from 0 to 1.
fn quantiles() -> impl Iterator<Item = f64> {
    (0..SKETCH).map(|i| i as f64 / (SKETCH - 1) as f64)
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
        match AgentConfig::decode(&blob) {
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
/// data was into `stale` ([`Staleness`], fixed memory), finished when the loop ends.
pub fn run_free<L: AgentLink>(
    agent: &mut Agent,
    link: &mut L,
    rate_hz: f64,
    opts: Options,
    stale: &mut Staleness,
) -> Result<Exit, L::Error> {
    let r = run_free_loop(agent, link, rate_hz, opts, stale);
    // no-op after the stop tick closed it
    stale.finish(None);
    r
}

fn run_free_loop<L: AgentLink>(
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
            stale.finish(Some((tick.tick, tick.sent_ns)));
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
        stale.step(tick.tick, tick.sent_ns, now);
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

    /// A world ticking every 1 ms and an agent stepping every 250 µs (4× faster), its ticks
    /// delivered `lag` ticks late: steps `steps` of them, each on the newest tick it has.
    fn four_times_faster(lag: u64, steps: u64) -> Staleness {
        const MS: u64 = 1_000_000;
        let t0 = 1_700_000_000 * 1_000 * MS;
        let mut st = Staleness::default();
        for j in 0..steps {
            let now = 10 * MS + j * MS / 4;
            let tick = now / MS - lag;
            st.step(tick, t0 + tick * MS, t0 + now);
        }
        st.finish(None);
        st
    }

    /// Steps on the same tick and the data's age say what they are named, not how far the
    /// agent's own step count ran ahead of the world's (that difference, the old figure,
    /// would be ~3/4 of the steps here: 30 000).
    #[test]
    fn staleness_of_an_agent_four_times_faster_than_the_world() {
        let st = four_times_faster(0, 40_000);
        assert_eq!(st.steps(), 40_000);
        assert_eq!(st.steps_per_world_tick(), (4.0, 4));
        // it always had the newest tick: 0 ticks old, and less than one world period in µs
        assert_eq!(st.age_ticks(1.0), 0);
        assert!(
            st.age_us(0.0) >= 0.0 && st.age_us(1.0) < 1_000.0,
            "{}",
            st.age_us(1.0)
        );
        // the ages are 0, 250, 500 and 750 µs, a quarter each (2 significant digits)
        assert!((st.age_us(0.5) - 250.0).abs() < 5.0, "{}", st.age_us(0.5));
        // delivered 3 ticks late (a bridge): 3 ticks old, 3–4 periods in µs
        let st = four_times_faster(3, 40_000);
        assert_eq!(st.steps_per_world_tick(), (4.0, 4));
        assert_eq!((st.age_ticks(0.0), st.age_ticks(1.0)), (3, 3));
        assert!(st.age_us(0.0) >= 2_970.0 && st.age_us(1.0) < 4_050.0);
        let sketch = st.age_ticks_sketch();
        assert_eq!(sketch.len(), SKETCH);
        assert!(sketch.iter().all(|&a| a == 3), "{sketch:?}");
        assert_eq!(st.age_us_sketch().len(), SKETCH);
        assert!(Staleness::default().age_us_sketch().is_empty());
    }

    /// A stalled world: the steps on its last tick had the newest data (0 ticks old), however
    /// many there are, and the buffer of steps waiting for the next tick never grows past its
    /// capacity.
    #[test]
    fn a_stalled_world_holds_memory_and_says_zero_ticks() {
        let mut st = Staleness::default();
        let cap = st.pending.capacity();
        for j in 0..1_000_000u64 {
            st.step(7, 1_000, 2_000 + j);
        }
        assert_eq!(st.pending.capacity(), cap);
        assert_eq!(st.overflow.0, 1_000_000 - PENDING as u64);
        // the next tick comes 1 s later: every step on tick 7 was before it, 0 ticks old
        st.step(8, 1_000 + 1_000_000_000, 1_000_002_000);
        assert_eq!(st.age_ticks(1.0), 0);
        assert_eq!(st.steps_per_world_tick(), (1_000_000.0, 1_000_000));
        st.finish(None);
        assert_eq!(st.steps_per_world_tick(), (500_000.5, 1_000_000));
        assert_eq!(st.pending.capacity(), cap);
    }

    /// Before its first tick an agent waits the start-up grace, not the (shorter) coordinator
    /// grace: hundreds of processes opening their services take longer than 5 s (N = 1000 with
    /// every default used to lose its agents during start-up).
    #[test]
    fn the_coordinator_grace_counts_from_the_first_tick() {
        let s = Scenario::default();
        let mut agent = Agent::new(&s.agent_config(), 0, 0.0, 0);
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
