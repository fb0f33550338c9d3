//! `ringswarm bench latency`: one-hop publish→receive latency between two processes, for each
//! message kind of the runtime (`state`, `sector-100`, `sector-1000`, `fields`) through the
//! runtime's own links (iceoryx2: `IoxWorld`/`IoxAgent`, blocking and busy-polled; uds:
//! `UdsWorld`/`UdsAgent`), beside two kernel floors measured in the same invocation: a
//! blocking round trip on a Unix datagram socket of a state-sized message (`raw-datagram`) and
//! a futex wake-up (`futex`, the cheapest blocking wake-up between two processes). Every row
//! states the code path it ran (`path`).
//!
//! Every row is two fresh processes (`ringswarm-dev latency-peer`: a world and an agent for a
//! link, a receiver and a sender for a floor), pinned per [`Placement`], exchanging `warmup +
//! count` answered messages with a fixed pause before each measured one (so nothing queues
//! and a blocking receiver is asleep when the message comes). The receiving side records
//! `recv − sent` (both `CLOCK_MONOTONIC`) in an hdrhistogram and hands it back through a file,
//! with its link's own counters for a link row. Rows run idle and beside a 100-agent lock-step
//! swarm ([`Load`]). Each row has its own [`RunNamespace`], removed afterwards; sockets and
//! histograms live in a temporary directory that is removed too, on every path.
//!
//! Output: `bench.json` (`{name, machine, count, latency: [rows], ratios: [..]}`),
//! `latency_cdf.{png,svg}`, and a Markdown table with the ratios on stdout.
mod plot;
mod swarm;

pub use link::LinkCounters;
use ringswarm_dev::latency::{link, peer, wire};
pub use wire::{Load, Payload, Placement, Transport, Wait};

/// The binary that runs the peers (and the other measuring processes).
pub(crate) const DEV_BINARY: &str = "ringswarm-dev";

use super::Machine;
use anyhow::{anyhow, bail, Context, Result};
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::Histogram;
use nix::sys::signal::{killpg, Signal};
use nix::sys::wait::{waitid, Id, WaitPidFlag};
use nix::unistd::Pid;
use ringswarm_rt::guard::PARENT_ENV;
use ringswarm_transport::iox::RunNamespace;
use serde::Serialize;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Flags of `ringswarm bench latency`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Recorded samples per row.
    #[arg(long, default_value_t = 20_000)]
    pub count: u64,
    /// Rounds per row before recording (discarded: the first pays the lazy connection set-up).
    #[arg(long, default_value_t = 1000)]
    pub warmup: u64,
    /// Comma-separated placements.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Placement::all())]
    pub placement: Vec<Placement>,
    /// Comma-separated loads.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Load::all())]
    pub load: Vec<Load>,
    /// Comma-separated transports.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Transport::all())]
    pub transport: Vec<Transport>,
    /// Comma-separated iceoryx2 receive modes (`busy-poll` burns a core while its rows run).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Wait::all())]
    pub wait: Vec<Wait>,
    /// Comma-separated payloads (the floors, raw-datagram and futex, run once per load and
    /// placement with a state-sized message).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Payload::all())]
    pub payload: Vec<Payload>,
    /// Pause before each message, µs: the receiver is back asleep when the message comes.
    #[arg(long, default_value_t = 20)]
    pub pause_us: u64,
    /// Agents of the `swarm` load.
    #[arg(long, default_value_t = 100)]
    pub swarm_agents: usize,
    /// Longest recording of one row, seconds (0: none). A row that reaches it reports the
    /// samples it has (its `count`): under the swarm load a round can take milliseconds.
    #[arg(long, default_value_t = 6.0)]
    pub row_seconds: f64,
    /// Longest wait for one message or ack inside a row, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub timeout_s: f64,
}

/// What one row measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RowSpec {
    pub transport: Transport,
    pub wait: Wait,
    pub payload: Payload,
    pub load: Load,
    pub placement: Placement,
}

impl RowSpec {
    fn label(&self) -> String {
        format!(
            "{} {} {} {} {}",
            self.transport, self.wait, self.payload, self.load, self.placement
        )
    }
}

/// One row of `bench.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub transport: Transport,
    pub wait: Wait,
    pub payload: Payload,
    /// The code path the row ran.
    pub path: String,
    /// Bytes of the measured message: in shared memory (header + payload) for iceoryx2, the
    /// frame (length + bincode body) for uds (for sectors and fields the tick travels beside
    /// them), the datagram for raw-datagram, the timestamp and the futex word for futex.
    pub payload_bytes: usize,
    pub load: Load,
    pub placement: Placement,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
    pub count: u64,
    /// What the runtime's link on the receiving side counted (link rows only): the messages
    /// it received and how its waits ended.
    pub link: Option<LinkCounters>,
    /// (latency µs, fraction ≤) for the CDF plot.
    #[serde(skip)]
    pub cdf: Vec<(f64, f64)>,
}

/// A ratio of two p50s of the same invocation, load and placement.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    /// `iceoryx2/uds p50`, `iceoryx2/raw-datagram p50` or `iceoryx2/futex p50`.
    pub name: String,
    pub load: Load,
    pub placement: Placement,
    pub payload: Payload,
    /// The iceoryx2 receive mode of the numerator.
    pub wait: Wait,
    pub value: f64,
    /// The target, when there is one (`≤ 1.5`, `≤ 0.5`).
    pub target: Option<String>,
    pub met: Option<bool>,
}

/// `bench.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Bench {
    pub name: String,
    pub machine: Machine,
    /// Samples requested per row (a row's own `count` is what it recorded).
    pub count: u64,
    pub warmup: u64,
    pub pause_us: u64,
    pub row_seconds: f64,
    pub swarm_agents: usize,
    /// /proc/loadavg before the first and after the last row: the machine is shared, so
    /// "idle" means idle of this bench only.
    pub loadavg_start: String,
    pub loadavg_end: String,
    pub latency: Vec<Row>,
    pub ratios: Vec<Ratio>,
}

/// Target: iceoryx2 blocking `state` p50 within this factor of the raw datagram's.
pub(crate) const RAW_TARGET: f64 = 1.5;
/// Target: iceoryx2 blocking p50 at most this fraction of uds's for the big payloads.
pub(crate) const UDS_TARGET: f64 = 0.5;

/// Runs the benchmark into `out` and prints its table and ratios.
pub fn run(a: &Args, out: &Path) -> Result<()> {
    let bench = latency(a, out)?;
    print!("{}", table(&bench));
    Ok(())
}

/// Measures every row and writes `bench.json` and the plots into `out`.
pub fn latency(a: &Args, out: &Path) -> Result<Bench> {
    let exe = std::env::current_exe().context("locating the ringswarm executable")?;
    // the peers are ringswarm-dev processes, built beside this binary
    let peer_exe = ringswarm_rt::run::binary(DEV_BINARY)?;
    let cpus = usable_cpus()?;
    let mut placements = dedup(&a.placement);
    if cpus.len() < 2 && placements.contains(&Placement::TwoCores) {
        tracing::warn!("only one usable CPU: skipping the two-cores placement");
        eprintln!("latency: only one usable CPU, skipping the two-cores placement");
        placements.retain(|p| *p != Placement::TwoCores);
    }
    if placements.is_empty() {
        bail!("no placement to run");
    }
    let specs = row_specs(a, &placements);
    if specs.is_empty() {
        bail!("the flags select no row");
    }
    match ringswarm_transport::iox::sweep_stale(&RunNamespace::base()) {
        Ok(r) if !r.is_empty() => tracing::info!("janitor removed stale runs {r:?}"),
        Ok(_) => {}
        Err(e) => tracing::warn!("janitor: {e}"),
    }
    let tmp = TempDir::create(
        &std::env::temp_dir().join(format!("ringswarm-latency-{}", std::process::id())),
    )?;
    let loadavg_start = crate::bench::machine::loadavg();
    let mut rows = Vec::with_capacity(specs.len());
    let started = Instant::now();
    let loads = dedup(&a.load);
    let mut idx = 0usize;
    for load in loads {
        let swarm = match load {
            Load::Idle => None,
            Load::Swarm => {
                eprintln!("latency: starting a {}-agent swarm", a.swarm_agents);
                let mut s = swarm::Swarm::start(&exe, a.swarm_agents, &tmp.path.join("swarm"))?;
                s.wait_ticking()?;
                Some(s)
            }
        };
        for spec in specs.iter().filter(|s| s.load == load) {
            idx += 1;
            let t_row = Instant::now();
            let row = run_row(&peer_exe, a, &tmp.path, &cpus, *spec, idx)
                .with_context(|| format!("row {}", spec.label()))?;
            eprintln!(
                "latency: [{idx}/{}] {:<48} p50 {:>9.2} µs  p99 {:>9.2} µs  n {:>6}  {:>5.1} s ({:.0} s)",
                specs.len(),
                spec.label(),
                row.p50_us,
                row.p99_us,
                row.count,
                t_row.elapsed().as_secs_f64(),
                started.elapsed().as_secs_f64()
            );
            rows.push(row);
        }
        if let Some(s) = swarm {
            s.stop().context("stopping the swarm")?;
        }
    }
    let ratios = ratios(&rows);
    let bench = Bench {
        name: "latency".into(),
        machine: Machine::detect(),
        count: a.count,
        warmup: a.warmup,
        pause_us: a.pause_us,
        row_seconds: a.row_seconds,
        swarm_agents: a.swarm_agents,
        loadavg_start,
        loadavg_end: crate::bench::machine::loadavg(),
        latency: rows,
        ratios,
    };
    super::write_json(out, &bench)?;
    plot_cdfs(out, &bench)?;
    Ok(bench)
}

fn dedup<T: Copy + PartialEq>(v: &[T]) -> Vec<T> {
    let mut out = Vec::new();
    for x in v {
        if !out.contains(x) {
            out.push(*x);
        }
    }
    out
}

/// Every row the flags select, in the order they run (load, placement, transport, payload).
pub(crate) fn row_specs(a: &Args, placements: &[Placement]) -> Vec<RowSpec> {
    let payloads = dedup(&a.payload);
    let transports = dedup(&a.transport);
    let waits = dedup(&a.wait);
    let mut out = Vec::new();
    for load in dedup(&a.load) {
        for &placement in placements {
            let mut push = |transport, wait, payload| {
                out.push(RowSpec {
                    transport,
                    wait,
                    payload,
                    load,
                    placement,
                })
            };
            for floor in [Transport::RawDatagram, Transport::Futex] {
                if transports.contains(&floor) {
                    push(floor, Wait::Blocking, Payload::State);
                }
            }
            for &t in transports.iter().filter(|t| t.is_link()) {
                let ws: Vec<Wait> = match t {
                    Transport::Iceoryx2 => waits.clone(),
                    _ => vec![Wait::Blocking],
                };
                for w in ws {
                    for &p in &payloads {
                        push(t, w, p);
                    }
                }
            }
        }
    }
    out
}

/// The CPUs this process may run on, lowest first: the first is "CPU 0" of the placements,
/// the second "CPU 1".
fn usable_cpus() -> Result<Vec<usize>> {
    let set = nix::sched::sched_getaffinity(Pid::from_raw(0)).context("sched_getaffinity")?;
    let cpus: Vec<usize> = (0..nix::sched::CpuSet::count())
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect();
    if cpus.is_empty() {
        bail!("no usable CPU in the affinity mask");
    }
    Ok(cpus)
}

/// A directory removed (recursively) when dropped.
struct TempDir {
    path: PathBuf,
}

impl TempDir {
    fn create(path: &Path) -> Result<Self> {
        let _ = std::fs::remove_dir_all(path);
        std::fs::create_dir_all(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
        })
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if let Err(e) = std::fs::remove_dir_all(&self.path) {
            if e.kind() != std::io::ErrorKind::NotFound {
                tracing::warn!("removing {}: {e}", self.path.display());
            }
        }
    }
}

/// The two processes of a row and what they occupy; on drop (every path) the peers not reaped
/// yet are killed (their pids cannot be recycled before we reap them) and the namespace and
/// directory are removed.
struct RowGuard {
    peers: Vec<Child>,
    ns: RunNamespace,
    dir: TempDir,
}

impl Drop for RowGuard {
    fn drop(&mut self) {
        for c in &mut self.peers {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = killpg(Pid::from_raw(c.id() as i32), Signal::SIGKILL);
                let _ = c.wait();
            }
        }
        // only now that no process of the row is alive
        if let Err(e) = self.ns.remove_all() {
            tracing::warn!("removing namespace {}: {e}", self.ns.run());
        }
        // `dir` is removed when the fields drop, after this
    }
}

/// The iceoryx2 run id of row `idx`: the bench's pid in hex, so a test can look for
/// leftovers of exactly this bench.
pub(crate) fn row_run_id(pid: u32, idx: usize) -> String {
    format!("lat{pid:x}r{idx}")
}

fn run_row(
    exe: &Path,
    a: &Args,
    tmp: &Path,
    cpus: &[usize],
    spec: RowSpec,
    idx: usize,
) -> Result<Row> {
    let run = row_run_id(std::process::id(), idx);
    let ns = RunNamespace::new(&run).context("row namespace")?;
    // the owner file keeps the janitor of a concurrent run away from this live row
    ns.claim(std::process::id())
        .context("claiming the row namespace")?;
    let dir = TempDir::create(&tmp.join(format!("row{idx}")))?;
    let mut guard = RowGuard {
        peers: Vec::new(),
        ns,
        dir,
    };
    let dir = guard.dir.path.clone();
    // the side that receives the measured message on the second CPU, the sender on the first
    let (roles, driver) = spec.transport.roles();
    let recorder = spec.transport.recorder(spec.payload);
    let (rx_cpu, tx_cpu) = match spec.placement {
        Placement::OneCore => (cpus[0], cpus[0]),
        Placement::TwoCores => (*cpus.get(1).unwrap_or(&cpus[0]), cpus[0]),
    };
    let (first_cpu, second_cpu) = if recorder == 0 {
        (rx_cpu, tx_cpu)
    } else {
        (tx_cpu, rx_cpu)
    };
    let peer = |role: wire::Role, cpu: usize| -> Result<Child> {
        let name = role.as_str();
        let log = std::fs::File::create(dir.join(format!("{name}.log")))
            .with_context(|| format!("{name} log"))?;
        let mut cmd = Command::new(exe);
        cmd.args(["latency-peer", "--role", name])
            .args(["--transport", spec.transport.as_str()])
            .args(["--wait", spec.wait.as_str()])
            .args(["--payload", spec.payload.as_str()])
            .args(["--warmup", &a.warmup.to_string()])
            .args(["--count", &a.count.to_string()])
            .args(["--cpu", &cpu.to_string()])
            .args(["--run", &run])
            .arg("--dir")
            .arg(&dir)
            .args(["--pause-us", &a.pause_us.to_string()])
            .args(["--max-seconds", &a.row_seconds.to_string()])
            .args(["--timeout-s", &a.timeout_s.to_string()]);
        if spec.wait == Wait::BusyPoll && first_cpu == second_cpu {
            cmd.arg("--yield-spin");
        }
        cmd.env(PARENT_ENV, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .process_group(0)
            .spawn()
            .with_context(|| format!("spawning the {name} ({})", exe.display()))
    };
    // the first creates the services / binds the sockets the second waits for
    guard.peers.push(peer(roles[0], first_cpu)?);
    guard.peers.push(peer(roles[1], second_cpu)?);

    let limit = Duration::from_secs_f64(
        60.0 + 3.0 * a.timeout_s
            + if a.row_seconds > 0.0 {
                2.0 * a.row_seconds
            } else {
                (a.warmup + a.count) as f64 * 5e-3
            },
    );
    let ends = wait_peers(&mut guard.peers, driver, limit)?;
    if ends.iter().any(|e| *e != PeerEnd::Exited(0)) {
        let log = |role: wire::Role| swarm::tail(&dir.join(format!("{}.log", role.as_str())));
        let why = if ends.contains(&PeerEnd::TimedOut) {
            format!("did not finish within {limit:?}")
        } else {
            format!(
                "failed: {} {:?}, {} {:?}",
                roles[0].as_str(),
                ends[0],
                roles[1].as_str(),
                ends[1]
            )
        };
        bail!(
            "the row {why}; {}: {}; {}: {}",
            roles[0].as_str(),
            log(roles[0]),
            roles[1].as_str(),
            log(roles[1])
        );
    }
    let hist = read_histogram(&dir.join(peer::HIST_FILE))?;
    if hist.is_empty() {
        bail!("the receiver recorded no sample");
    }
    let payload_bytes = match spec.transport {
        Transport::Iceoryx2 => spec.payload.shm_bytes(),
        Transport::Uds => link::uds_frame_bytes(spec.payload)?,
        Transport::RawDatagram => wire::RAW_BYTES,
        Transport::Futex => wire::FUTEX_BYTES,
    };
    let link = if spec.transport.is_link() {
        let path = dir.join(peer::LINK_FILE);
        let text = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        Some(
            serde_json::from_slice(&text)
                .with_context(|| format!("decoding {}", path.display()))?,
        )
    } else {
        None
    };
    drop(guard);
    let mut row = summarize(spec, payload_bytes, &hist);
    row.link = link;
    Ok(row)
}

/// How a peer ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PeerEnd {
    Exited(i32),
    Signalled(Signal),
    TimedOut,
}

/// Waits for the two peers without polling, `driver` (the one that ends the row: the world
/// or the sender) first: `waitid(WNOWAIT)` leaves each exited peer a zombie, so the watchdog
/// that kills both on `limit` can never hit a recycled pid; the peers are reaped only after
/// the watchdog is gone. A failed driver takes the other down at once (it would only wait for
/// its timeout).
fn wait_peers(peers: &mut [Child], driver: usize, limit: Duration) -> Result<Vec<PeerEnd>> {
    let pids: Vec<i32> = peers.iter().map(|c| c.id() as i32).collect();
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let groups = pids.clone();
    let watchdog = std::thread::Builder::new()
        .name("latency-watchdog".into())
        .spawn(move || {
            if let Err(mpsc::RecvTimeoutError::Timeout) = stop_rx.recv_timeout(limit) {
                for g in groups {
                    let _ = killpg(Pid::from_raw(g), Signal::SIGKILL);
                }
                true
            } else {
                false
            }
        })
        .context("starting the row watchdog")?;
    let wait_one = |pid: i32| -> Result<nix::sys::wait::WaitStatus> {
        loop {
            match waitid(
                Id::Pid(Pid::from_raw(pid)),
                WaitPidFlag::WEXITED | WaitPidFlag::WNOWAIT,
            ) {
                Err(nix::errno::Errno::EINTR) => continue,
                other => return other.with_context(|| format!("waitid({pid})")),
            }
        }
    };
    let other = 1 - driver.min(1);
    let first = wait_one(pids[driver.min(1)]);
    if !matches!(first, Ok(nix::sys::wait::WaitStatus::Exited(_, 0))) {
        let _ = killpg(Pid::from_raw(pids[other]), Signal::SIGKILL);
    }
    let second = wait_one(pids[other]);
    drop(stop_tx);
    let timed_out = watchdog
        .join()
        .map_err(|_| anyhow!("the row watchdog panicked"))?;
    let mut ends = Vec::new();
    for c in peers.iter_mut() {
        let st = c.wait().context("reaping a peer")?;
        use std::os::unix::process::ExitStatusExt;
        ends.push(match (st.code(), st.signal()) {
            (Some(code), _) => PeerEnd::Exited(code),
            _ if timed_out => PeerEnd::TimedOut,
            (None, Some(s)) => PeerEnd::Signalled(Signal::try_from(s).unwrap_or(Signal::SIGKILL)),
            (None, None) => PeerEnd::Signalled(Signal::SIGKILL),
        });
    }
    first?;
    second?;
    Ok(ends)
}

fn read_histogram(path: &Path) -> Result<Histogram<u64>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Deserializer::new()
        .deserialize(&mut bytes.as_slice())
        .map_err(|e| anyhow!("decoding {}: {e:?}", path.display()))
}

/// Quantiles the CDF is drawn through: the body every 0.5 %, then the tail.
fn cdf_quantiles() -> Vec<f64> {
    let mut q: Vec<f64> = (0..200).map(|k| k as f64 / 200.0).collect();
    q.extend([0.995, 0.998, 0.999, 0.9995, 0.9999, 1.0]);
    q
}

fn summarize(spec: RowSpec, payload_bytes: usize, h: &Histogram<u64>) -> Row {
    let us = |ns: u64| ns as f64 / 1000.0;
    Row {
        transport: spec.transport,
        wait: spec.wait,
        payload: spec.payload,
        path: wire::path(spec.transport, spec.wait, spec.payload),
        payload_bytes,
        load: spec.load,
        placement: spec.placement,
        p50_us: us(h.value_at_quantile(0.5)),
        p99_us: us(h.value_at_quantile(0.99)),
        p999_us: us(h.value_at_quantile(0.999)),
        max_us: us(h.max()),
        mean_us: h.mean() / 1000.0,
        count: h.len(),
        link: None,
        cdf: cdf_quantiles()
            .into_iter()
            .map(|q| (us(h.value_at_quantile(q)), q))
            .collect(),
    }
}

fn find(
    rows: &[Row],
    load: Load,
    placement: Placement,
    transport: Transport,
    wait: Wait,
    payload: Payload,
) -> Option<&Row> {
    rows.iter().find(|r| {
        r.load == load
            && r.placement == placement
            && r.transport == transport
            && r.wait == wait
            && r.payload == payload
    })
}

/// The ratios of p50s within each load × placement: iceoryx2/uds per payload, iceoryx2 state
/// / raw-datagram and iceoryx2 state / futex, for each iceoryx2 receive mode; the targets
/// apply to blocking.
pub fn ratios(rows: &[Row]) -> Vec<Ratio> {
    let mut out = Vec::new();
    let mut groups: Vec<(Load, Placement)> = Vec::new();
    for r in rows {
        if !groups.contains(&(r.load, r.placement)) {
            groups.push((r.load, r.placement));
        }
    }
    for (load, placement) in groups {
        for wait in Wait::all() {
            // iceoryx2's state hop against each floor; a target applies to blocking only
            let floors = [
                (
                    Transport::RawDatagram,
                    "iceoryx2/raw-datagram p50",
                    Some(RAW_TARGET),
                ),
                (Transport::Futex, "iceoryx2/futex p50", None),
            ];
            for (floor, name, target) in floors {
                let pair = (
                    find(
                        rows,
                        load,
                        placement,
                        Transport::Iceoryx2,
                        wait,
                        Payload::State,
                    ),
                    find(rows, load, placement, floor, Wait::Blocking, Payload::State),
                );
                if let (Some(i), Some(f)) = pair {
                    let value = i.p50_us / f.p50_us;
                    let target = target.filter(|_| wait == Wait::Blocking);
                    out.push(Ratio {
                        name: name.into(),
                        load,
                        placement,
                        payload: Payload::State,
                        wait,
                        value,
                        target: target.map(|t| format!("≤ {t}")),
                        met: target.map(|t| value <= t),
                    });
                }
            }
            for payload in Payload::all() {
                if let (Some(i), Some(u)) = (
                    find(rows, load, placement, Transport::Iceoryx2, wait, payload),
                    find(
                        rows,
                        load,
                        placement,
                        Transport::Uds,
                        Wait::Blocking,
                        payload,
                    ),
                ) {
                    let value = i.p50_us / u.p50_us;
                    let targeted = wait == Wait::Blocking
                        && matches!(payload, Payload::Sector1000 | Payload::Fields);
                    out.push(Ratio {
                        name: "iceoryx2/uds p50".into(),
                        load,
                        placement,
                        payload,
                        wait,
                        value,
                        target: targeted.then(|| format!("≤ {UDS_TARGET}")),
                        met: targeted.then_some(value <= UDS_TARGET),
                    });
                }
            }
        }
    }
    out
}

/// The Markdown table of the rows, then the ratios.
pub fn table(b: &Bench) -> String {
    let mut t = format!(
        "{}\nload average before / after: {} / {}\n\n| load | placement | transport | wait | payload | bytes | p50 µs | p99 µs | p99.9 µs | max µs | mean µs | count |\n|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n",
        b.machine.line(),
        b.loadavg_start,
        b.loadavg_end
    );
    for r in &b.latency {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.1} | {:.2} | {} |\n",
            r.load,
            r.placement,
            r.transport,
            r.wait,
            r.payload,
            r.payload_bytes,
            r.p50_us,
            r.p99_us,
            r.p999_us,
            r.max_us,
            r.mean_us,
            r.count
        ));
    }
    t.push_str("\nWhat each row runs:\n\n");
    let mut seen: Vec<(Transport, Wait, Payload)> = Vec::new();
    for r in &b.latency {
        if !seen.contains(&(r.transport, r.wait, r.payload)) {
            seen.push((r.transport, r.wait, r.payload));
            t.push_str(&format!(
                "- `{} {} {}`: {}\n",
                r.transport, r.wait, r.payload, r.path
            ));
        }
    }
    t.push_str(
        "\n| load | placement | ratio | iceoryx2 wait | payload | value | target | met |\n|---|---|---|---|---|---:|---|---|\n",
    );
    for r in &b.ratios {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.2} | {} | {} |\n",
            r.load,
            r.placement,
            r.name,
            r.wait,
            r.payload,
            r.value,
            r.target.as_deref().unwrap_or("-"),
            match r.met {
                Some(true) => "yes",
                Some(false) => "**no**",
                None => "-",
            }
        ));
    }
    t
}

/// One panel per payload × (load, placement), one line per transport; the kernel floors
/// (raw-datagram, futex: state-sized) are drawn in every panel of their load and placement.
fn plot_cdfs(out: &Path, b: &Bench) -> Result<()> {
    let mut groups: Vec<(Load, Placement)> = Vec::new();
    let mut payloads: Vec<Payload> = Vec::new();
    for r in &b.latency {
        if !groups.contains(&(r.load, r.placement)) {
            groups.push((r.load, r.placement));
        }
        if r.transport.is_link() && !payloads.contains(&r.payload) {
            payloads.push(r.payload);
        }
    }
    if payloads.is_empty() {
        payloads.push(Payload::State);
    }
    let mut panels = Vec::new();
    for &payload in &payloads {
        for &(load, placement) in &groups {
            let lines = b
                .latency
                .iter()
                .filter(|r| r.load == load && r.placement == placement)
                .filter(|r| r.payload == payload || !r.transport.is_link())
                .map(|r| plot::Cdf {
                    label: match (r.transport, r.wait) {
                        (Transport::RawDatagram, _) => "raw-datagram (32 B round trip)".into(),
                        (Transport::Futex, _) => "futex wake-up".into(),
                        (t, Wait::Blocking) => format!("{t} blocking"),
                        (t, Wait::BusyPoll) => format!("{t} busy-poll"),
                    },
                    points: r.cdf.clone(),
                })
                .collect();
            panels.push(plot::Panel {
                title: format!("{payload} — {load}, {placement}"),
                lines,
            });
        }
    }
    plot::cdf_grid(
        &out.join("latency_cdf"),
        &format!(
            "one-hop latency CDF (log x), {} samples/row requested",
            b.count
        ),
        &panels,
        groups.len(),
    )
}
