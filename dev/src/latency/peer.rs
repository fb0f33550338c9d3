//! The processes of a `bench latency` row (`ringswarm-dev latency-peer`).
//!
//! iceoryx2 and uds rows run the runtime's own links, a world and an agent ([`super::link`]).
//! The kernel floors beside them (raw-datagram, futex) are a sender that stamps each message
//! with `CLOCK_MONOTONIC` just before sending it and a receiver that stamps it again as soon as
//! it is usable and records the difference. The receiver acknowledges every message the same
//! way and the sender sends the next one only after the ack, after a fixed pause, so messages
//! never queue and every blocking receive starts from a receiver that is asleep.
//!
//! - raw-datagram: the timestamp precedes `send`; usable = `recv` returned.
//! - futex: the timestamp precedes the store into the shared page and `FUTEX_WAKE`; usable =
//!   `FUTEX_WAIT` returned and the new sequence number is read.
use super::wire::{mono_ns, Payload, Role, Transport, Wait, RAW_BYTES, STOP};
use super::{futex, link};
use anyhow::{anyhow, ensure, Context, Result};
use hdrhistogram::serialization::{Serializer, V2Serializer};
use hdrhistogram::Histogram;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Largest latency the histogram holds (60 s, in ns); longer ones are clamped (and would
/// have failed the round's timeout anyway).
pub const MAX_NS: u64 = 60_000_000_000;
/// File in the row directory the receiver writes its histogram to (hdrhistogram V2).
pub const HIST_FILE: &str = "latency.hdr";
/// File in the row directory the recording side of a link row writes its link's counters to
/// (JSON, [`link::LinkCounters`]).
pub const LINK_FILE: &str = "link.json";
/// Socket file names in the row directory.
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
    /// spinner would starve the peer it shares the CPU with).
    #[arg(long)]
    pub yield_spin: bool,
    /// Sender: stop recording after this many seconds even before `count` (0: never).
    #[arg(long, default_value_t = 0.0)]
    pub max_seconds: f64,
    /// Longest wait for one message, one ack or the start-up, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub timeout_s: f64,
}

/// A decoded message: sequence number, the sender's timestamp and the receiver's.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Got {
    pub(crate) seq: u64,
    pub(crate) sent_ns: u64,
    pub(crate) recv_ns: u64,
}

/// The sender's end of a transport.
pub(crate) trait SendEnd {
    /// Publishes message `seq`, stamped with the clock just before publishing.
    fn send(&mut self, seq: u64) -> Result<()>;
    /// Blocks until the acknowledgement of `seq` arrives.
    fn wait_ack(&mut self, seq: u64) -> Result<()>;
}

/// The receiver's end of a transport.
pub(crate) trait RecvEnd {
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
    let (roles, _) = a.transport.roles();
    ensure!(
        roles.contains(&a.role),
        "a {} row has the roles {} and {}, not {}",
        a.transport,
        roles[0].as_str(),
        roles[1].as_str(),
        a.role.as_str()
    );
    match a.role {
        Role::World => link::run_world(a, timeout).with_context(|| what.clone()),
        Role::Agent => link::run_agent(a, timeout).with_context(|| what.clone()),
        Role::Sender => {
            let mut end: Box<dyn SendEnd> = match a.transport {
                Transport::Futex => Box::new(futex::FutexSend::open(a, timeout)?),
                _ => Box::new(RawSend::connect(a, timeout)?),
            };
            sender_loop(end.as_mut(), a).with_context(|| what.clone())
        }
        Role::Receiver => {
            let mut end: Box<dyn RecvEnd> = match a.transport {
                Transport::Futex => Box::new(futex::FutexRecv::create(a, timeout)?),
                _ => Box::new(RawRecv::bind(a, timeout)?),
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

/// An empty latency histogram (ns, 3 significant digits).
pub(crate) fn histogram() -> Result<Histogram<u64>> {
    Histogram::<u64>::new_with_bounds(1, MAX_NS, 3).context("histogram")
}

/// Records one latency, clamped to the histogram's range.
pub(crate) fn record(h: &mut Histogram<u64>, sent_ns: u64, recv_ns: u64) -> Result<()> {
    let d = recv_ns.saturating_sub(sent_ns).clamp(1, MAX_NS);
    h.record(d).context("recording a latency")
}

fn receiver_loop(end: &mut dyn RecvEnd, warmup: u64) -> Result<Histogram<u64>> {
    let mut h = histogram()?;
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
            record(&mut h, got.sent_ns, got.recv_ns)?;
        }
        end.ack(got.seq)
            .with_context(|| format!("acknowledging message {}", got.seq))?;
        expect += 1;
    }
}

/// Written then renamed, so the bench never reads half a histogram.
pub(crate) fn write_histogram(dir: &Path, h: &Histogram<u64>) -> Result<()> {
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
pub(crate) fn retry<T>(
    what: &str,
    timeout: Duration,
    mut f: impl FnMut() -> Result<T>,
) -> Result<T> {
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
// raw-datagram: a blocking round trip on a Unix datagram socket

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
