//! The two processes of a latency row (`ringswarm-dev latency-peer`): a sender that
//! stamps each message with `CLOCK_MONOTONIC` just before publishing it, and a receiver that
//! stamps it again as soon as it is usable and records the difference. The receiver
//! acknowledges every message on the same kind of channel and the sender publishes the next
//! one only after the ack, after a fixed pause, so messages never queue and every blocking
//! receive starts from a receiver that is asleep.
//!
//! What "publish" and "usable" mean per transport (the same on both sides of the comparison:
//! the sender's timestamp is taken once its data is ready in its own memory, the receiver's
//! once the data can be read in its own address space):
//! - iceoryx2: the timestamp precedes the loan and the copy into shared memory (the runtime
//!   publishes from its own vectors the same way); usable = `receive()` returned the sample
//!   (zero-copy: it is read in place).
//! - uds: the timestamp precedes the bincode encode and the write; usable = the frame was read
//!   and decoded.
//! - raw-datagram: the timestamp precedes `send`; usable = `recv` returned.
use super::wire::{
    self, mono_ns, EntryFrame, FieldsFrame, Payload, Role, SectorFrame, StateFrame, Transport,
    Wait, RAW_BYTES, STOP,
};
use anyhow::{anyhow, bail, ensure, Context, Result};
use hdrhistogram::serialization::{Serializer, V2Serializer};
use hdrhistogram::Histogram;
use iceoryx2::node::Node;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, PortFactory as _};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ringswarm_proto::codec;
use ringswarm_proto::msg::{AgentState, FieldsHeader, SectorEntry};
use ringswarm_transport::iox::RunNamespace;
use std::io::{BufReader, IoSlice, Read, Write};
use std::os::unix::net::{UnixDatagram, UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Largest latency the histogram holds (60 s, in ns); longer ones are clamped (and would
/// have failed the round's timeout anyway).
pub const MAX_NS: u64 = 60_000_000_000;
/// File in the row directory the receiver writes its histogram to (hdrhistogram V2).
pub const HIST_FILE: &str = "latency.hdr";
/// iceoryx2 service names of a row (each row has its own namespace).
const DATA: &str = "latency/data";
const ACK: &str = "latency/ack";
/// Socket file names in the row directory.
const UDS_SOCK: &str = "uds.sock";
const RAW_RX: &str = "raw-rx.sock";
const RAW_TX: &str = "raw-tx.sock";

/// Flags of `ringswarm-dev latency-peer` (set by `ringswarm bench latency`, not by hand).
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {
    #[arg(long, value_enum)]
    pub role: Role,
    #[arg(long, value_enum)]
    pub transport: Transport,
    #[arg(long, value_enum, default_value = "blocking")]
    pub wait: Wait,
    #[arg(long, value_enum)]
    pub payload: Payload,
    /// Rounds before recording (the first pays the lazy connection set-up).
    #[arg(long, default_value_t = 1000)]
    pub warmup: u64,
    /// Recorded rounds.
    #[arg(long, default_value_t = 20_000)]
    pub count: u64,
    /// CPU to pin this process to.
    #[arg(long)]
    pub cpu: usize,
    /// iceoryx2 run id of the row's namespace.
    #[arg(long)]
    pub run: String,
    /// The row's directory: sockets and the receiver's histogram.
    #[arg(long)]
    pub dir: PathBuf,
    /// Sender: pause before each message, µs.
    #[arg(long, default_value_t = 20)]
    pub pause_us: u64,
    /// Busy-poll receiver: `sched_yield` between empty polls (one-core placement: a pure
    /// spinner would starve the sender it shares the CPU with).
    #[arg(long)]
    pub yield_spin: bool,
    /// Sender: stop recording after this many seconds even before `count` (0: never).
    #[arg(long, default_value_t = 0.0)]
    pub max_seconds: f64,
    /// Longest wait for one message, one ack or the start-up, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub timeout_s: f64,
    /// The iceoryx2 events' largest event id: 1 by default, as on the runtime's `tick` event
    /// (`iox::services`). Every wake of a listener drains one counter per possible id; the
    /// diagnosis (`docs/bench/latency/diagnose.sh`) sets 255, iceoryx2's default, to compare.
    #[arg(long, default_value = "1")]
    pub event_id_max: Option<usize>,
}

/// A decoded message: sequence number, the sender's timestamp and the receiver's.
#[derive(Debug, Clone, Copy)]
struct Got {
    seq: u64,
    sent_ns: u64,
    recv_ns: u64,
}

/// The sender's end of a transport.
trait SendEnd {
    /// Publishes message `seq`, stamped with the clock just before publishing.
    fn send(&mut self, seq: u64) -> Result<()>;
    /// Blocks until the acknowledgement of `seq` arrives.
    fn wait_ack(&mut self, seq: u64) -> Result<()>;
}

/// The receiver's end of a transport.
trait RecvEnd {
    /// Waits (blocking or spinning, per the row) for the next message.
    fn recv(&mut self) -> Result<Got>;
    fn ack(&mut self, seq: u64) -> Result<()>;
}

/// `ringswarm-dev latency-peer`.
pub fn run_peer(a: &PeerArgs) -> Result<()> {
    pin_to(a.cpu)?;
    // the pause between rounds is a sleep: without slack it lasts what it says
    if let Err(e) = nix::sys::prctl::set_timerslack(1) {
        tracing::warn!("prctl(PR_SET_TIMERSLACK): {e}");
    }
    // a peer must not outlive the bench that started it
    ringswarm_rt::guard::arm(Duration::from_millis(200));
    let timeout = Duration::from_secs_f64(a.timeout_s.max(0.1));
    let what = format!("{:?} {} {} {}", a.role, a.transport, a.wait, a.payload);
    match a.role {
        Role::Sender => {
            let mut end: Box<dyn SendEnd> = match a.transport {
                Transport::Iceoryx2 => Box::new(IoxSend::open(a, timeout)?),
                Transport::Uds => Box::new(UdsSend::connect(a, timeout)?),
                Transport::RawDatagram => Box::new(RawSend::connect(a, timeout)?),
            };
            sender_loop(end.as_mut(), a).with_context(|| what.clone())
        }
        Role::Receiver => {
            let mut end: Box<dyn RecvEnd> = match a.transport {
                Transport::Iceoryx2 => Box::new(IoxRecv::create(a, timeout)?),
                Transport::Uds => Box::new(UdsRecv::accept(a, timeout)?),
                Transport::RawDatagram => Box::new(RawRecv::bind(a, timeout)?),
            };
            let h = receiver_loop(end.as_mut(), a.warmup).with_context(|| what.clone())?;
            drop(end);
            tracing::info!(
                "{what}: n {} p50 {} ns p99 {} ns max {} ns",
                h.len(),
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.99),
                h.max()
            );
            write_histogram(&a.dir, &h)
        }
    }
}

fn pin_to(cpu: usize) -> Result<()> {
    use nix::sched::{sched_setaffinity, CpuSet};
    let mut set = CpuSet::new();
    set.set(cpu).with_context(|| format!("CPU {cpu}"))?;
    sched_setaffinity(nix::unistd::Pid::from_raw(0), &set)
        .with_context(|| format!("sched_setaffinity to CPU {cpu}"))
}

fn sender_loop(end: &mut dyn SendEnd, a: &PeerArgs) -> Result<()> {
    let pause = Duration::from_micros(a.pause_us);
    let budget = (a.max_seconds > 0.0).then(|| Duration::from_secs_f64(a.max_seconds));
    let mut recording: Option<Instant> = None;
    for seq in 0..a.warmup + a.count {
        if seq == a.warmup {
            recording = Some(Instant::now());
        }
        if let (Some(t0), Some(b)) = (recording, budget) {
            if t0.elapsed() >= b {
                tracing::info!(
                    "time budget of {b:?} spent after {} recorded rounds",
                    seq - a.warmup
                );
                break;
            }
        }
        if !pause.is_zero() {
            std::thread::sleep(pause);
        }
        end.send(seq)
            .with_context(|| format!("sending message {seq}"))?;
        end.wait_ack(seq)
            .with_context(|| format!("waiting for the ack of message {seq}"))?;
    }
    end.send(STOP).context("sending the stop message")?;
    end.wait_ack(STOP)
        .context("waiting for the ack of the stop message")
}

fn receiver_loop(end: &mut dyn RecvEnd, warmup: u64) -> Result<Histogram<u64>> {
    let mut h = Histogram::<u64>::new_with_bounds(1, MAX_NS, 3).context("histogram")?;
    let mut expect = 0u64;
    loop {
        let got = end
            .recv()
            .with_context(|| format!("receiving message {expect}"))?;
        if got.seq == STOP {
            end.ack(STOP)?;
            return Ok(h);
        }
        ensure!(
            got.seq == expect,
            "expected message {expect}, got {}: messages were lost or queued",
            got.seq
        );
        if got.seq >= warmup {
            let d = got.recv_ns.saturating_sub(got.sent_ns).clamp(1, MAX_NS);
            h.record(d).context("recording a latency")?;
        }
        end.ack(got.seq)
            .with_context(|| format!("acknowledging message {}", got.seq))?;
        expect += 1;
    }
}

/// Written then renamed, so the bench never reads half a histogram.
fn write_histogram(dir: &Path, h: &Histogram<u64>) -> Result<()> {
    let mut bytes = Vec::new();
    V2Serializer::new()
        .serialize(h, &mut bytes)
        .map_err(|e| anyhow!("serializing the histogram: {e:?}"))?;
    let tmp = dir.join(format!("{HIST_FILE}.tmp"));
    std::fs::write(&tmp, &bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, dir.join(HIST_FILE))
        .with_context(|| format!("renaming {}", tmp.display()))
}

/// Retries `f` until it succeeds or `timeout` passes (the other peer is still setting up).
fn retry<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Result<T>) -> Result<T> {
    let until = Instant::now() + timeout;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if Instant::now() >= until => {
                return Err(e.context(format!("{what}: gave up after {timeout:?}")))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
}

// ---------------------------------------------------------------------------------------
// iceoryx2

type PubSub<T, H = ()> = publish_subscribe::PortFactory<ipc::Service, T, H>;

/// The data service of a row: one of the runtime's message kinds, configured as the runtime
/// configures it (the user headers, buffer 1, no history needed: nothing ever queues).
enum DataSvc {
    State(PubSub<AgentState>),
    Sector(PubSub<[SectorEntry], u64>),
    Fields(PubSub<[f64], FieldsHeader>),
}

impl DataSvc {
    fn subscribers(&self) -> usize {
        match self {
            DataSvc::State(s) => s.dynamic_config().number_of_subscribers(),
            DataSvc::Sector(s) => s.dynamic_config().number_of_subscribers(),
            DataSvc::Fields(s) => s.dynamic_config().number_of_subscribers(),
        }
    }
}

/// The four services of a row; dropped after the ports that use them.
struct IoxServices {
    data: DataSvc,
    data_ev: event::PortFactory<ipc::Service>,
    ack: PubSub<u64>,
    ack_ev: event::PortFactory<ipc::Service>,
}

/// Creates (receiver) or opens (sender) the row's services, all sized for one writer and one
/// reader.
fn iox_services(
    node: &Node<ipc::Service>,
    ns: &RunNamespace,
    payload: Payload,
    event_id_max: Option<usize>,
    create: bool,
) -> Result<IoxServices> {
    macro_rules! make {
        ($b:expr, $what:expr) => {
            if create {
                $b.create()
                    .map_err(|e| anyhow!("creating service {}: {e}", $what))
            } else {
                $b.open()
                    .map_err(|e| anyhow!("opening service {}: {e}", $what))
            }
        };
    }
    macro_rules! ev {
        ($b:expr) => {{
            let b = $b.max_notifiers(1).max_listeners(1).max_nodes(2);
            match event_id_max {
                Some(m) => b.event_id_max_value(m),
                None => b,
            }
        }};
    }
    macro_rules! pubsub {
        ($b:expr) => {
            $b.max_publishers(1)
                .max_subscribers(1)
                .max_nodes(2)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(1)
        };
    }
    let data_name = ns.iox_service_name(DATA)?;
    let b = node.service_builder(&data_name);
    let data = match payload {
        Payload::State => {
            DataSvc::State(make!(pubsub!(b.publish_subscribe::<AgentState>()), DATA)?)
        }
        Payload::Sector100 | Payload::Sector1000 => DataSvc::Sector(make!(
            pubsub!(b.publish_subscribe::<[SectorEntry]>().user_header::<u64>()),
            DATA
        )?),
        Payload::Fields => DataSvc::Fields(make!(
            pubsub!(b.publish_subscribe::<[f64]>().user_header::<FieldsHeader>()),
            DATA
        )?),
    };
    let data_ev = make!(
        ev!(node.service_builder(&data_name).event()),
        format!("{DATA} (event)")
    )?;
    let ack_name = ns.iox_service_name(ACK)?;
    let ack = make!(
        pubsub!(node.service_builder(&ack_name).publish_subscribe::<u64>()),
        ACK
    )?;
    let ack_ev = make!(
        ev!(node.service_builder(&ack_name).event()),
        format!("{ACK} (event)")
    )?;
    Ok(IoxServices {
        data,
        data_ev,
        ack,
        ack_ev,
    })
}

/// Waits on `listener` until it fires; `Ok(false)` on timeout. A signal is a spurious
/// wake-up.
fn wait_event(listener: &Listener<ipc::Service>, timeout: Duration) -> Result<bool> {
    match listener.timed_wait(|_| {}, timeout) {
        Ok(n) => Ok(n > 0),
        Err(ListenerWaitError::InterruptSignal) => Ok(false),
        Err(e) => Err(anyhow!("waiting on the listener: {e}")),
    }
}

enum DataPub {
    State(Publisher<ipc::Service, AgentState, ()>),
    Sector(Publisher<ipc::Service, [SectorEntry], u64>),
    Fields(Publisher<ipc::Service, [f64], FieldsHeader>),
}

enum DataSub {
    State(Subscriber<ipc::Service, AgentState, ()>),
    Sector(Subscriber<ipc::Service, [SectorEntry], u64>, usize),
    Fields(Subscriber<ipc::Service, [f64], FieldsHeader>),
}

impl DataSub {
    /// The message if one is there; the receiver's timestamp is taken right after
    /// `receive()` hands the sample out.
    fn try_take(&self) -> Result<Option<Got>> {
        let err = |e: &dyn std::fmt::Display| anyhow!("receive on {DATA}: {e}");
        let got = |seq: u64, sent_ns: u64, recv_ns: u64| Got {
            seq,
            sent_ns,
            recv_ns,
        };
        Ok(match self {
            DataSub::State(s) => match s.receive().map_err(|e| err(&e))? {
                Some(x) => {
                    let recv_ns = mono_ns()?;
                    let p = x.payload();
                    Some(got(p.tick, p.mass as u64, recv_ns))
                }
                None => None,
            },
            DataSub::Sector(s, n) => match s.receive().map_err(|e| err(&e))? {
                Some(x) => {
                    let recv_ns = mono_ns()?;
                    let p = x.payload();
                    ensure!(p.len() == *n, "sector of {} entries, expected {n}", p.len());
                    Some(got(p[0].mass as u64, *x.user_header(), recv_ns))
                }
                None => None,
            },
            DataSub::Fields(s) => match s.receive().map_err(|e| err(&e))? {
                Some(x) => {
                    let recv_ns = mono_ns()?;
                    let h = x.user_header();
                    Some(got(h.version, h.tick, recv_ns))
                }
                None => None,
            },
        })
    }
}

/// The sender's data, built once in its own memory (as the runtime holds its states, sector
/// vectors and fields) and copied into a loaned sample per message.
enum IoxSource {
    State(AgentState),
    Sector(Vec<SectorEntry>),
    Fields(FieldsHeader, Vec<f64>),
}

/// Ports are declared first, then the services, then the node: they drop in that order.
struct IoxSend {
    data: DataPub,
    notifier: Option<Notifier<ipc::Service>>,
    ack_sub: Subscriber<ipc::Service, u64, ()>,
    ack_listener: Listener<ipc::Service>,
    _svcs: IoxServices,
    _node: Node<ipc::Service>,
    src: IoxSource,
    timeout: Duration,
}

impl IoxSend {
    fn open(a: &PeerArgs, timeout: Duration) -> Result<Self> {
        let ns = RunNamespace::new(&a.run).context("latency namespace")?;
        let node = ns.node("latency-sender")?;
        let svcs = retry("opening the receiver's services", timeout, || {
            iox_services(&node, &ns, a.payload, a.event_id_max, false)
        })?;
        let port = |what: &str, e: &dyn std::fmt::Display| anyhow!("creating {what}: {e}");
        let (data, src) = match &svcs.data {
            DataSvc::State(s) => (
                DataPub::State(
                    s.publisher_builder()
                        .max_loaned_samples(1)
                        .create()
                        .map_err(|e| port("the data publisher", &e))?,
                ),
                IoxSource::State(wire::sample_state(7)),
            ),
            DataSvc::Sector(s) => {
                let n = a.payload.sector_len().unwrap_or(1);
                (
                    DataPub::Sector(
                        s.publisher_builder()
                            .initial_max_slice_len(n)
                            .max_loaned_samples(1)
                            .create()
                            .map_err(|e| port("the data publisher", &e))?,
                    ),
                    IoxSource::Sector(wire::sample_entries(n)),
                )
            }
            DataSvc::Fields(s) => {
                let values = wire::sample_fields();
                (
                    DataPub::Fields(
                        s.publisher_builder()
                            .initial_max_slice_len(values.len())
                            .max_loaned_samples(1)
                            .create()
                            .map_err(|e| port("the data publisher", &e))?,
                    ),
                    IoxSource::Fields(wire::fields_header(), values),
                )
            }
        };
        let notifier = match a.wait {
            Wait::Blocking => Some(
                svcs.data_ev
                    .notifier_builder()
                    .create()
                    .map_err(|e| port("the data notifier", &e))?,
            ),
            Wait::BusyPoll => None,
        };
        let ack_sub = svcs
            .ack
            .subscriber_builder()
            .create()
            .map_err(|e| port("the ack subscriber", &e))?;
        let ack_listener = svcs
            .ack_ev
            .listener_builder()
            .create()
            .map_err(|e| port("the ack listener", &e))?;
        // the receiver created its ports right after the services; wait until they are there
        retry("waiting for the receiver's ports", timeout, || {
            let listeners = svcs.data_ev.dynamic_config().number_of_listeners();
            ensure!(
                svcs.data.subscribers() >= 1 && (notifier.is_none() || listeners >= 1),
                "receiver not connected yet"
            );
            Ok(())
        })?;
        Ok(Self {
            data,
            notifier,
            ack_sub,
            ack_listener,
            _svcs: svcs,
            _node: node,
            src,
            timeout,
        })
    }
}

impl SendEnd for IoxSend {
    fn send(&mut self, seq: u64) -> Result<()> {
        let err = |e: &dyn std::fmt::Display| anyhow!("publish on {DATA}: {e}");
        let t = mono_ns()?;
        match (&self.data, &self.src) {
            (DataPub::State(p), IoxSource::State(s)) => {
                let mut s = *s;
                s.tick = seq;
                s.mass = t as i64;
                p.send_copy(s).map_err(|e| err(&e))?;
            }
            (DataPub::Sector(p), IoxSource::Sector(entries)) => {
                let mut sample = p
                    .loan_slice_uninit(entries.len())
                    .map_err(|e| err(&e))?
                    .write_from_slice(entries);
                sample.payload_mut()[0].mass = seq as i64;
                *sample.user_header_mut() = t;
                sample.send().map_err(|e| err(&e))?;
            }
            (DataPub::Fields(p), IoxSource::Fields(h, values)) => {
                let mut sample = p
                    .loan_slice_uninit(values.len())
                    .map_err(|e| err(&e))?
                    .write_from_slice(values);
                *sample.user_header_mut() = FieldsHeader {
                    version: seq,
                    tick: t,
                    ..*h
                };
                sample.send().map_err(|e| err(&e))?;
            }
            _ => bail!("publisher and source of different payloads"),
        }
        if let Some(n) = &self.notifier {
            let woken = n.notify().map_err(|e| anyhow!("notify on {DATA}: {e}"))?;
            ensure!(woken >= 1, "notify on {DATA}: no listener");
        }
        Ok(())
    }

    fn wait_ack(&mut self, seq: u64) -> Result<()> {
        let until = Instant::now() + self.timeout;
        loop {
            if let Some(s) = self
                .ack_sub
                .receive()
                .map_err(|e| anyhow!("receive on {ACK}: {e}"))?
            {
                let got = *s.payload();
                ensure!(got == seq, "ack of message {got}, expected {seq}");
                return Ok(());
            }
            let now = Instant::now();
            ensure!(now < until, "no ack within {:?}", self.timeout);
            wait_event(&self.ack_listener, until - now)?;
        }
    }
}

struct IoxRecv {
    data: DataSub,
    listener: Option<Listener<ipc::Service>>,
    ack_pub: Publisher<ipc::Service, u64, ()>,
    ack_notifier: Notifier<ipc::Service>,
    _svcs: IoxServices,
    _node: Node<ipc::Service>,
    yield_spin: bool,
    timeout: Duration,
}

impl IoxRecv {
    fn create(a: &PeerArgs, timeout: Duration) -> Result<Self> {
        let ns = RunNamespace::new(&a.run).context("latency namespace")?;
        let node = ns.node("latency-receiver")?;
        let svcs = iox_services(&node, &ns, a.payload, a.event_id_max, true)?;
        let port = |what: &str, e: &dyn std::fmt::Display| anyhow!("creating {what}: {e}");
        let data = match &svcs.data {
            DataSvc::State(s) => DataSub::State(
                s.subscriber_builder()
                    .create()
                    .map_err(|e| port("the data subscriber", &e))?,
            ),
            DataSvc::Sector(s) => DataSub::Sector(
                s.subscriber_builder()
                    .create()
                    .map_err(|e| port("the data subscriber", &e))?,
                a.payload.sector_len().unwrap_or(1),
            ),
            DataSvc::Fields(s) => DataSub::Fields(
                s.subscriber_builder()
                    .create()
                    .map_err(|e| port("the data subscriber", &e))?,
            ),
        };
        let listener = match a.wait {
            Wait::Blocking => Some(
                svcs.data_ev
                    .listener_builder()
                    .create()
                    .map_err(|e| port("the data listener", &e))?,
            ),
            Wait::BusyPoll => None,
        };
        let ack_pub = svcs
            .ack
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port("the ack publisher", &e))?;
        let ack_notifier = svcs
            .ack_ev
            .notifier_builder()
            .create()
            .map_err(|e| port("the ack notifier", &e))?;
        Ok(Self {
            data,
            listener,
            ack_pub,
            ack_notifier,
            _svcs: svcs,
            _node: node,
            yield_spin: a.yield_spin,
            timeout,
        })
    }
}

impl RecvEnd for IoxRecv {
    fn recv(&mut self) -> Result<Got> {
        let start = Instant::now();
        match &self.listener {
            // the runtime's way: sleep on the event, then take the sample
            Some(l) => loop {
                let elapsed = start.elapsed();
                ensure!(
                    elapsed < self.timeout,
                    "no message within {:?}",
                    self.timeout
                );
                if wait_event(l, self.timeout - elapsed)? {
                    if let Some(g) = self.data.try_take()? {
                        return Ok(g);
                    }
                }
            },
            // busy-poll: spin on receive(), checking the clock only now and then
            None => {
                let mut spins = 0u32;
                loop {
                    if let Some(g) = self.data.try_take()? {
                        return Ok(g);
                    }
                    if self.yield_spin {
                        std::thread::yield_now();
                    } else {
                        std::hint::spin_loop();
                    }
                    spins = spins.wrapping_add(1);
                    if spins & 4095 == 0 {
                        ensure!(
                            start.elapsed() < self.timeout,
                            "no message within {:?}",
                            self.timeout
                        );
                    }
                }
            }
        }
    }

    fn ack(&mut self, seq: u64) -> Result<()> {
        self.ack_pub
            .send_copy(seq)
            .map_err(|e| anyhow!("publish on {ACK}: {e}"))?;
        let woken = self
            .ack_notifier
            .notify()
            .map_err(|e| anyhow!("notify on {ACK}: {e}"))?;
        ensure!(woken >= 1, "notify on {ACK}: no listener");
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// uds: length-prefixed bincode frames over a Unix stream socket

/// Writes `u32 LE length + body` with one `writev` (no copy into a frame buffer); a partial
/// write (never seen for these sizes) is finished with `write_all`.
fn write_frame(stream: &mut UnixStream, body: &[u8]) -> Result<()> {
    let len = u32::try_from(body.len())
        .context("frame too long")?
        .to_le_bytes();
    let total = len.len() + body.len();
    let n = stream
        .write_vectored(&[IoSlice::new(&len), IoSlice::new(body)])
        .context("writing a frame")?;
    if n < total {
        if n < len.len() {
            stream.write_all(&len[n..]).context("writing a frame")?;
            stream.write_all(body).context("writing a frame")?;
        } else {
            stream
                .write_all(&body[n - len.len()..])
                .context("writing a frame")?;
        }
    }
    Ok(())
}

/// Reads one frame body into `buf` (reused: its capacity stays).
fn read_frame(reader: &mut BufReader<UnixStream>, buf: &mut Vec<u8>) -> Result<()> {
    let mut len = [0u8; 4];
    reader
        .read_exact(&mut len)
        .context("reading a frame length")?;
    let len = u32::from_le_bytes(len) as usize;
    ensure!(len <= codec::MAX_BLOB, "frame of {len} bytes");
    buf.resize(len, 0);
    reader.read_exact(buf).context("reading a frame body")
}

/// The sender's frame, built once; sequence and time are set per message.
enum UdsSource {
    State(StateFrame),
    Sector(SectorFrame),
    Fields(FieldsFrame),
}

struct UdsSend {
    stream: UnixStream,
    reader: BufReader<UnixStream>,
    src: UdsSource,
    buf: Vec<u8>,
}

impl UdsSend {
    fn connect(a: &PeerArgs, timeout: Duration) -> Result<Self> {
        let path = a.dir.join(UDS_SOCK);
        let stream = retry("connecting to the receiver", timeout, || {
            UnixStream::connect(&path).with_context(|| format!("connecting to {}", path.display()))
        })?;
        stream.set_read_timeout(Some(timeout))?;
        let reader = BufReader::with_capacity(64 * 1024, stream.try_clone()?);
        let src = match a.payload {
            Payload::State => UdsSource::State(wire::state_frame(&wire::sample_state(7))),
            Payload::Sector100 | Payload::Sector1000 => UdsSource::Sector(SectorFrame {
                tick: 0,
                entries: wire::entry_frames(&wire::sample_entries(
                    a.payload.sector_len().unwrap_or(1),
                )),
            }),
            Payload::Fields => {
                let h = wire::fields_header();
                UdsSource::Fields(FieldsFrame {
                    version: 0,
                    tick: 0,
                    x_c: h.x_c,
                    n_live: h.n_live,
                    grid: h.grid,
                    values: wire::sample_fields(),
                })
            }
        };
        Ok(Self {
            stream,
            reader,
            src,
            buf: Vec::with_capacity(64),
        })
    }
}

impl SendEnd for UdsSend {
    fn send(&mut self, seq: u64) -> Result<()> {
        let t = mono_ns()?;
        let body = match &mut self.src {
            UdsSource::State(s) => {
                s.tick = seq;
                s.mass = t as i64;
                codec::encode(s)?
            }
            UdsSource::Sector(s) => {
                s.tick = t;
                if let Some(e) = s.entries.first_mut() {
                    e.mass = seq as i64;
                }
                codec::encode(s)?
            }
            UdsSource::Fields(f) => {
                f.version = seq;
                f.tick = t;
                codec::encode(f)?
            }
        };
        write_frame(&mut self.stream, &body)
    }

    fn wait_ack(&mut self, seq: u64) -> Result<()> {
        read_frame(&mut self.reader, &mut self.buf)?;
        let got: u64 = codec::decode(&self.buf)?;
        ensure!(got == seq, "ack of message {got}, expected {seq}");
        Ok(())
    }
}

struct UdsRecv {
    reader: BufReader<UnixStream>,
    stream: UnixStream,
    payload: Payload,
    buf: Vec<u8>,
    _listener: UnixListener,
}

impl UdsRecv {
    fn accept(a: &PeerArgs, timeout: Duration) -> Result<Self> {
        let path = a.dir.join(UDS_SOCK);
        let listener =
            UnixListener::bind(&path).with_context(|| format!("binding {}", path.display()))?;
        let (stream, _) = listener.accept().context("accepting the sender")?;
        stream.set_read_timeout(Some(timeout))?;
        // big enough for the largest frame: one read when the whole frame is there
        let reader = BufReader::with_capacity(256 * 1024, stream.try_clone()?);
        Ok(Self {
            reader,
            stream,
            payload: a.payload,
            buf: Vec::with_capacity(64 * 1024),
            _listener: listener,
        })
    }
}

impl RecvEnd for UdsRecv {
    fn recv(&mut self) -> Result<Got> {
        read_frame(&mut self.reader, &mut self.buf)?;
        let (seq, sent_ns) = match self.payload {
            Payload::State => {
                let s: StateFrame = codec::decode(&self.buf)?;
                (s.tick, s.mass as u64)
            }
            Payload::Sector100 | Payload::Sector1000 => {
                let s: SectorFrame = codec::decode(&self.buf)?;
                let n = self.payload.sector_len().unwrap_or(1);
                ensure!(
                    s.entries.len() == n,
                    "sector of {} entries, expected {n}",
                    s.entries.len()
                );
                let first: &EntryFrame = &s.entries[0];
                (first.mass as u64, s.tick)
            }
            Payload::Fields => {
                let f: FieldsFrame = codec::decode(&self.buf)?;
                (f.version, f.tick)
            }
        };
        Ok(Got {
            seq,
            sent_ns,
            recv_ns: mono_ns()?,
        })
    }

    fn ack(&mut self, seq: u64) -> Result<()> {
        write_frame(&mut self.stream, &codec::encode(&seq)?)
    }
}

/// Bytes of the uds frame of `payload` (length prefix + bincode body), for the table.
pub fn uds_frame_bytes(payload: Payload) -> Result<usize> {
    let t = u64::MAX / 3; // a realistic 64-bit timestamp's varint length
    let body = match payload {
        Payload::State => {
            let mut s = wire::state_frame(&wire::sample_state(7));
            s.mass = t as i64;
            codec::encode(&s)?
        }
        Payload::Sector100 | Payload::Sector1000 => codec::encode(&SectorFrame {
            tick: t,
            entries: wire::entry_frames(&wire::sample_entries(payload.sector_len().unwrap_or(1))),
        })?,
        Payload::Fields => {
            let h = wire::fields_header();
            codec::encode(&FieldsFrame {
                version: 1,
                tick: t,
                x_c: h.x_c,
                n_live: h.n_live,
                grid: h.grid,
                values: wire::sample_fields(),
            })?
        }
    };
    Ok(4 + body.len())
}

// ---------------------------------------------------------------------------------------
// raw-datagram: the floor

fn raw_encode(seq: u64, sent_ns: u64) -> [u8; RAW_BYTES] {
    let mut b = [0u8; RAW_BYTES];
    b[..8].copy_from_slice(&seq.to_le_bytes());
    b[8..16].copy_from_slice(&sent_ns.to_le_bytes());
    b
}

fn le_u64(b: &[u8]) -> Result<u64> {
    let a: [u8; 8] = b
        .get(..8)
        .and_then(|s| s.try_into().ok())
        .context("short datagram")?;
    Ok(u64::from_le_bytes(a))
}

struct RawSend {
    sock: UnixDatagram,
}

impl RawSend {
    fn connect(a: &PeerArgs, timeout: Duration) -> Result<Self> {
        let me = a.dir.join(RAW_TX);
        let sock = UnixDatagram::bind(&me).with_context(|| format!("binding {}", me.display()))?;
        let peer = a.dir.join(RAW_RX);
        retry("connecting to the receiver", timeout, || {
            sock.connect(&peer)
                .with_context(|| format!("connecting to {}", peer.display()))
        })?;
        sock.set_read_timeout(Some(timeout))?;
        Ok(Self { sock })
    }
}

impl SendEnd for RawSend {
    fn send(&mut self, seq: u64) -> Result<()> {
        let b = raw_encode(seq, mono_ns()?);
        let n = self.sock.send(&b).context("send")?;
        ensure!(n == b.len(), "short send of {n} bytes");
        Ok(())
    }

    fn wait_ack(&mut self, seq: u64) -> Result<()> {
        let mut b = [0u8; 64];
        let n = self.sock.recv(&mut b).context("recv of the ack")?;
        let got = le_u64(&b[..n])?;
        ensure!(got == seq, "ack of message {got}, expected {seq}");
        Ok(())
    }
}

struct RawRecv {
    sock: UnixDatagram,
    connected: bool,
}

impl RawRecv {
    fn bind(a: &PeerArgs, timeout: Duration) -> Result<Self> {
        let me = a.dir.join(RAW_RX);
        let sock = UnixDatagram::bind(&me).with_context(|| format!("binding {}", me.display()))?;
        sock.set_read_timeout(Some(timeout))?;
        Ok(Self {
            sock,
            connected: false,
        })
    }
}

impl RecvEnd for RawRecv {
    fn recv(&mut self) -> Result<Got> {
        let mut b = [0u8; 64];
        let (n, recv_ns) = if self.connected {
            let n = self.sock.recv(&mut b).context("recv")?;
            (n, mono_ns()?)
        } else {
            // the first datagram says where the acks go
            let (n, from) = self.sock.recv_from(&mut b).context("recv_from")?;
            let recv_ns = mono_ns()?;
            let path = from
                .as_pathname()
                .context("the sender's socket has no path")?
                .to_path_buf();
            self.sock
                .connect(&path)
                .with_context(|| format!("connecting to {}", path.display()))?;
            self.connected = true;
            (n, recv_ns)
        };
        ensure!(n == RAW_BYTES, "datagram of {n} bytes");
        Ok(Got {
            seq: le_u64(&b[..8])?,
            sent_ns: le_u64(&b[8..16])?,
            recv_ns,
        })
    }

    fn ack(&mut self, seq: u64) -> Result<()> {
        self.sock
            .send(&seq.to_le_bytes())
            .context("send of the ack")?;
        Ok(())
    }
}
