//! The iceoryx2 and uds rows of `bench latency`: one hop through the runtime's own links.
//!
//! The row's two processes are a world and an agent holding the very links a run gives its
//! coordinator and its agents (`IoxWorld`/`IoxAgent`, `UdsWorld`/`UdsAgent`), opened the way
//! `ringswarm-coordinator` and `ringswarm-agent` open them (the world creates, the agent opens
//! and waits for its parameters, publishes its initial state, and the world collects it). They
//! then run a lock-step of one agent in which every message is one of the calls a tick makes
//! ([`WorldLink`], [`AgentLink`]), and the row measures one of them:
//! - `state`: the agent's `publish_state` → the world's `collect_states`;
//! - `sector-100`, `sector-1000`: the world's `publish_tick` with one sector snapshot of that
//!   many entries → the agent's `wait_tick` + `sector_view`;
//! - `fields`: the world's `publish_fields` + `publish_tick` → the agent's `wait_tick` +
//!   `read_fields`.
//!
//! The other direction of each round is the runtime's answer to it (the next tick, the
//! agent's state), so nothing queues; the measured message is sent a fixed pause after its
//! receiver went back to waiting, so a blocking receiver is asleep when it comes. The sender
//! stamps `CLOCK_MONOTONIC` just before the link call (into `AgentState::mass` or
//! `Tick::sent_ns`), the receiver just after the data is usable (the state collected, the
//! sector lent, the fields read). `busy-poll` rows call the same functions with a zero timeout
//! in a loop (`sched_yield` between calls on one core), as free mode calls `wait_tick`.
//!
//! The world is a one-agent world (N = 1, one sector, the runtime's default grid) whose sector
//! snapshots hold the payload's entries (`IoxWorld::create_with_sector_capacity`; a uds frame
//! has no such bound): the services, and so the shared-memory pools the hop goes through, are
//! those of one agent, as in the other rows. The world waits for its agent's one answer per
//! round. The sender's time inside its own link calls is logged (p50, p99) beside the
//! recorder's figures, for `docs/bench/latency/diagnose.sh`. The recording side writes, beside its histogram, what its link's own
//! counters (which only the runtime's link keeps) moved by over the rounds, start-up and stop
//! excluded ([`LinkCounters`]).
use super::peer::{self, PeerArgs, LINK_FILE};
use super::wire::{self, mono_ns, Payload, Transport, Wait, FIELDS_GRID};
use anyhow::{bail, ensure, Context, Result};
use hdrhistogram::Histogram;
use ringswarm_proto::frame::{self, Frame};
use ringswarm_proto::msg::{AgentState, FieldsHeader, MissionFields, SectorEntry, Tick};
use ringswarm_transport::iox::agent::IoxAgent;
use ringswarm_transport::iox::world::IoxWorld;
use ringswarm_transport::iox::RunNamespace;
use ringswarm_transport::seam::{AgentLink, WorldLink};
use ringswarm_transport::uds::{self, agent::UdsAgent, world::UdsWorld};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The mission-parameter blob the world publishes (the agent waits for it, as at start-up,
/// and does not decode it).
const PARAMS: &[u8] = b"ringswarm bench latency";
/// `collect_states`' tick argument for the agent's initial state (tick 0), as the
/// coordinator's `INITIAL`.
const INITIAL: u64 = u64::MAX;

/// What the runtime's link on the recording side counted over the row's rounds (warm-up
/// included; start-up and stop not).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkCounters {
    /// `world` or `agent`: whose link received the measured messages.
    pub side: String,
    /// Ticks the agent's link received, or states the world's link collected.
    pub messages: u64,
    /// Waits that ended with an event (iceoryx2: the wait set fired; uds: `poll` or the
    /// channel returned), and waits that ended by timeout.
    pub wakeups: u64,
    pub timeouts: u64,
}

/// A link's counters at one moment.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    messages: u64,
    wakeups: u64,
    timeouts: u64,
}

impl Counts {
    /// What moved from `from` to `self`, as the row reports it.
    fn since(self, from: Counts, side: &str) -> LinkCounters {
        LinkCounters {
            side: side.into(),
            messages: self.messages.saturating_sub(from.messages),
            wakeups: self.wakeups.saturating_sub(from.wakeups),
            timeouts: self.timeouts.saturating_sub(from.timeouts),
        }
    }
}

/// A runtime link that keeps counters.
trait Counted {
    fn counts(&self) -> Counts;
}

/// `Counted` from a link's `stats()`: the messages it counts (states collected by a world,
/// ticks received by an agent), its wake-ups and its timeouts.
macro_rules! counted {
    ($($link:ty => $messages:ident),+ $(,)?) => {$(
        impl Counted for $link {
            fn counts(&self) -> Counts {
                let s = self.stats();
                Counts {
                    messages: s.$messages,
                    wakeups: s.wakeups,
                    timeouts: s.timeouts,
                }
            }
        }
    )+};
}

counted! {
    IoxWorld => states_collected,
    UdsWorld => states_collected,
    IoxAgent => ticks_received,
    UdsAgent => ticks_received,
}

/// The agent's link as `ringswarm-agent` uses it: the seam, and the wait for the parameters.
trait BenchAgent: AgentLink + Counted {
    fn wait_params(&mut self, timeout: Duration) -> Result<Vec<u8>, Self::Error>;
}

impl BenchAgent for IoxAgent {
    fn wait_params(&mut self, timeout: Duration) -> Result<Vec<u8>, Self::Error> {
        self.params(timeout)
    }
}

impl BenchAgent for UdsAgent {
    fn wait_params(&mut self, timeout: Duration) -> Result<Vec<u8>, Self::Error> {
        self.params(timeout)
    }
}

/// The row's world has one agent, id 0.
const AGENTS: usize = 1;

/// Entries a sector snapshot of the row's world holds: the sector payload's (1 otherwise).
pub fn sector_capacity(payload: Payload) -> usize {
    payload.sector_len().unwrap_or(1).max(1)
}

/// Whether the world (else the agent) receives the measured message.
fn world_records(payload: Payload) -> bool {
    Transport::Iceoryx2.recorder(payload) == 0
}

/// `latency-peer --role world`.
pub fn run_world(a: &PeerArgs, timeout: Duration) -> Result<()> {
    let ns = RunNamespace::new(&a.run).context("latency namespace")?;
    match a.transport {
        Transport::Iceoryx2 => {
            let cap = sector_capacity(a.payload);
            let mut w =
                IoxWorld::create_with_sector_capacity(&ns, AGENTS, 1, FIELDS_GRID, cap, PARAMS)
                    .context("creating the run's services")?;
            world_loop(&mut w, a, timeout)
        }
        Transport::Uds => {
            let mut w = UdsWorld::create(&ns, AGENTS, 1, FIELDS_GRID, PARAMS)
                .context("listening for the agent")?;
            let r = world_loop(&mut w, a, timeout);
            // deliver the stop tick before the process ends, as the coordinator does
            w.close(uds::world::CLOSE_WAIT);
            r
        }
        t => bail!("{t} is not a runtime link"),
    }
}

/// `latency-peer --role agent`.
pub fn run_agent(a: &PeerArgs, timeout: Duration) -> Result<()> {
    let ns = RunNamespace::new(&a.run).context("latency namespace")?;
    let n = AGENTS;
    match a.transport {
        Transport::Iceoryx2 => {
            let mut l = IoxAgent::open(&ns, 0, n, timeout).context("opening the run")?;
            agent_loop(&mut l, a, timeout)
        }
        Transport::Uds => {
            let path = uds::socket_path(&ns);
            let mut l =
                UdsAgent::open(&path, 0, n, false, timeout).context("connecting to the world")?;
            agent_loop(&mut l, a, timeout)
        }
        t => bail!("{t} is not a runtime link"),
    }
}

/// Busy-poll between two calls: give the CPU away when the peer shares it.
fn spin(yield_spin: bool) {
    if yield_spin {
        std::thread::yield_now();
    } else {
        std::hint::spin_loop();
    }
}

/// Collects the agent's state for `tick` (`collect_states`' argument: the state of tick + 1,
/// [`INITIAL`]'s of tick 0), blocking in the link or polling it.
fn collect_one<W: WorldLink>(
    w: &mut W,
    tick: u64,
    wait: Wait,
    yield_spin: bool,
    timeout: Duration,
    buf: &mut Vec<AgentState>,
) -> Result<AgentState> {
    let want = tick.wrapping_add(1);
    let deadline = Instant::now() + timeout;
    loop {
        buf.clear();
        let until = match wait {
            Wait::Blocking => deadline,
            Wait::BusyPoll => Instant::now(),
        };
        w.collect_states(tick, 1, until, buf)
            .with_context(|| format!("collecting the state of tick {want}"))?;
        if let Some(st) = buf.iter().find(|s| s.tick == want) {
            return Ok(*st);
        }
        ensure!(
            Instant::now() < deadline,
            "no state of tick {want} within {timeout:?}"
        );
        if wait == Wait::BusyPoll {
            spin(yield_spin);
        }
    }
}

/// The next tick after `last`, blocking in the link or polling it.
fn wait_one<A: AgentLink>(
    l: &mut A,
    last: Option<u64>,
    wait: Wait,
    yield_spin: bool,
    timeout: Duration,
) -> Result<Tick> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = match wait {
            Wait::Blocking => deadline.saturating_duration_since(Instant::now()),
            Wait::BusyPoll => Duration::ZERO,
        };
        if let Some(t) = l.wait_tick(last, left).context("waiting for a tick")? {
            return Ok(t);
        }
        ensure!(
            Instant::now() < deadline,
            "no tick after {last:?} within {timeout:?}"
        );
        if wait == Wait::BusyPoll {
            spin(yield_spin);
        }
    }
}

/// Logs the sender's time inside its link calls (ns): what the hop costs before it leaves.
fn log_send(h: &Histogram<u64>) {
    if !h.is_empty() {
        tracing::info!(
            "sender's link calls: p50 {} ns p99 {} ns",
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99)
        );
    }
}

/// Writes the histogram and the link's counters into the row directory.
fn finish(dir: &Path, h: &Histogram<u64>, c: LinkCounters) -> Result<()> {
    tracing::info!(
        "n {} p50 {} ns p99 {} ns max {} ns; link {c:?}",
        h.len(),
        h.value_at_quantile(0.5),
        h.value_at_quantile(0.99),
        h.max()
    );
    let path = dir.join(LINK_FILE);
    std::fs::write(&path, serde_json::to_vec(&c)?)
        .with_context(|| format!("writing {}", path.display()))?;
    peer::write_histogram(dir, h)
}

fn world_loop<W: WorldLink + Counted>(w: &mut W, a: &PeerArgs, timeout: Duration) -> Result<()> {
    let records = world_records(a.payload);
    // one sector: the payload's snapshot, empty for the rows that measure something else
    let sectors = vec![wire::sample_entries(a.payload.sector_len().unwrap_or(0))];
    let mut fields = Arc::new(wire::sample_mission_fields());
    let mut h = peer::histogram()?;
    let mut send = peer::histogram()?;
    let mut buf = Vec::with_capacity(4);
    // start-up: the agent has its parameters and its subscriptions once its first state is in
    collect_one(w, INITIAL, Wait::Blocking, false, timeout, &mut buf)
        .context("waiting for the agent's initial state")?;
    let from = w.counts();
    let pause = Duration::from_micros(a.pause_us);
    let budget = (a.max_seconds > 0.0).then(|| Duration::from_secs_f64(a.max_seconds));
    let mut recording: Option<Instant> = None;
    let mut k = 0u64;
    while k < a.warmup + a.count {
        if k == a.warmup {
            recording = Some(Instant::now());
        }
        if let (Some(t0), Some(b)) = (recording, budget) {
            if t0.elapsed() >= b {
                tracing::info!(
                    "time budget of {b:?} spent after {} recorded rounds",
                    k - a.warmup
                );
                break;
            }
        }
        let mut tick = Tick {
            tick: k,
            t: k as f64 * 1e-3,
            n_live: 1,
            stop: 0,
            fields_version: 0,
            sent_ns: 0,
        };
        match a.payload {
            Payload::State => {
                // the go: the agent answers a pause after it woke
                w.publish_tick(&tick, &sectors)?;
                let st = collect_one(w, k, a.wait, a.yield_spin, timeout, &mut buf)?;
                let recv_ns = mono_ns()?;
                if k >= a.warmup {
                    peer::record(&mut h, st.mass as u64, recv_ns)?;
                }
            }
            Payload::Sector100 | Payload::Sector1000 => {
                std::thread::sleep(pause);
                tick.sent_ns = mono_ns()?;
                w.publish_tick(&tick, &sectors)?;
                peer::record(&mut send, tick.sent_ns, mono_ns()?)?;
                collect_one(w, k, Wait::Blocking, false, timeout, &mut buf)?;
            }
            Payload::Fields => {
                std::thread::sleep(pause);
                let sent_ns = mono_ns()?;
                let f = Arc::make_mut(&mut fields);
                f.version = k + 1;
                f.tick = k;
                tick.fields_version = k + 1;
                tick.sent_ns = sent_ns;
                w.publish_fields(&fields)?;
                w.publish_tick(&tick, &sectors)?;
                peer::record(&mut send, sent_ns, mono_ns()?)?;
                collect_one(w, k, Wait::Blocking, false, timeout, &mut buf)?;
            }
        }
        k += 1;
    }
    let to = w.counts();
    log_send(&send);
    // stop, and wait for the agent's last state: it has read the stop tick
    let stop = Tick {
        tick: k,
        stop: 1,
        ..Tick::default()
    };
    w.publish_tick(&stop, &sectors)?;
    collect_one(w, k, Wait::Blocking, false, timeout, &mut buf)
        .context("waiting for the agent to take the stop tick")?;
    if records {
        finish(&a.dir, &h, to.since(from, "world"))?;
    }
    Ok(())
}

fn agent_loop<A: BenchAgent>(l: &mut A, a: &PeerArgs, timeout: Duration) -> Result<()> {
    let records = !world_records(a.payload);
    l.wait_params(timeout)
        .context("waiting for the mission parameters")?;
    let mut state = wire::sample_state(0);
    state.tick = 0;
    // the initial state (it also subscribes the link to the sectors around the position)
    l.publish_state(&state)?;
    let entries = a.payload.sector_len().unwrap_or(0);
    let pause = Duration::from_micros(a.pause_us);
    let mut h = peer::histogram()?;
    let mut send = peer::histogram()?;
    let mut scratch: Vec<SectorEntry> = Vec::new();
    let mut last: Option<u64> = None;
    // the rounds: from the first tick's wait to the stop tick's, which is not one of them
    let from = l.counts();
    let mut to;
    loop {
        to = l.counts();
        let tick = wait_one(l, last, a.wait, a.yield_spin, timeout)?;
        let k = tick.tick;
        last = Some(k);
        state.tick = k + 1;
        if tick.stop != 0 {
            l.publish_state(&state)?;
            break;
        }
        match a.payload {
            Payload::State => {
                std::thread::sleep(pause);
                let sent_ns = mono_ns()?;
                state.mass = sent_ns as i64;
                l.publish_state(&state)?;
                peer::record(&mut send, sent_ns, mono_ns()?)?;
                continue;
            }
            Payload::Sector100 | Payload::Sector1000 => {
                let view = l.sector_view(&[0], &mut scratch)?;
                let recv_ns = mono_ns()?;
                ensure!(
                    view.len() == entries && view.first().is_some_and(|e| e.id == 0),
                    "tick {k}: a sector of {} entries, expected {entries}",
                    view.len()
                );
                if k >= a.warmup {
                    peer::record(&mut h, tick.sent_ns, recv_ns)?;
                }
            }
            Payload::Fields => {
                let f = l.read_fields(None)?;
                let recv_ns = mono_ns()?;
                let f = f.with_context(|| format!("tick {k}: no fields"))?;
                ensure!(
                    f.version == tick.fields_version && f.vd.len() == FIELDS_GRID,
                    "tick {k}: fields version {} of {} values, expected {}",
                    f.version,
                    f.vd.len(),
                    tick.fields_version
                );
                if k >= a.warmup {
                    peer::record(&mut h, tick.sent_ns, recv_ns)?;
                }
            }
        }
        l.publish_state(&state)?;
    }
    log_send(&send);
    if records {
        finish(&a.dir, &h, to.since(from, "agent"))?;
    }
    Ok(())
}

/// Bytes the uds link writes for `payload`'s message: the runtime's frame of it (length prefix
/// and body; a sector or the fields travel with the tick's own frame, not counted here).
pub fn uds_frame_bytes(payload: Payload) -> Result<usize> {
    let t = u64::MAX / 3; // a realistic 64-bit timestamp
    let f: MissionFields = wire::sample_mission_fields();
    let entries = wire::sample_entries(payload.sector_len().unwrap_or(0));
    let mut state = wire::sample_state(0);
    state.mass = t as i64;
    let frame = match payload {
        Payload::State => Frame::State(state),
        Payload::Sector100 | Payload::Sector1000 => Frame::Sector {
            s: 0,
            tick: 1,
            entries: Cow::Borrowed(&entries),
        },
        Payload::Fields => Frame::Fields {
            header: FieldsHeader {
                version: 1,
                tick: 1,
                x_c: f.x_c,
                n_live: f.n_live,
                grid: FIELDS_GRID as u32,
            },
            vd: Cow::Borrowed(&f.vd),
            fhat_rhod: Cow::Borrowed(&f.fhat_rhod),
            pd: Cow::Borrowed(&f.pd),
            jd: Cow::Borrowed(&f.jd),
        },
    };
    Ok(frame::encode(&frame)?.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_world_is_sized_for_the_sector_it_publishes() {
        assert_eq!(sector_capacity(Payload::State), 1);
        assert_eq!(sector_capacity(Payload::Fields), 1);
        assert_eq!(sector_capacity(Payload::Sector100), 100);
        assert_eq!(sector_capacity(Payload::Sector1000), 1000);
        assert!(world_records(Payload::State) && !world_records(Payload::Fields));
    }

    #[test]
    fn uds_frames_grow_with_the_payload() {
        let b = |p| uds_frame_bytes(p).expect("frame");
        assert!(b(Payload::State) >= 20);
        assert!(b(Payload::Sector1000) > 9 * b(Payload::Sector100));
        assert!(b(Payload::Fields) >= 4 * FIELDS_GRID * 8);
    }
}
