//! The world's side of the Unix-socket transport (`runtime.transport = "uds"`, ARCHITECTURE.md, "iceoryx2 services"): the
//! baseline the iceoryx2 transport is measured against. Same [`WorldLink`] semantics as
//! [`crate::iox::world::IoxWorld`]; frames are [`ringswarm_proto::frame`].
//!
//! The coordinator listens on `<run root>/world.sock` ([`socket_path`]). IO runs on a tokio
//! runtime owned by [`UdsWorld`] (one worker thread: the coordinator's own thread does the
//! world's arithmetic): an accept task, and per connection a reader task and a writer task.
//! [`WorldLink`] is synchronous, so the two sides meet in channels and one lock:
//! - Reader → world: states go through a `std::sync::mpsc` channel, so [`collect_states`]
//!   blocks in `recv_timeout` until its deadline (it never spins). A `Subscribe` frame updates
//!   the connection's sector set before the reader forwards the `State` behind it, so the set
//!   is current by the time the world publishes the tick that state answers.
//! - World → writers: each connection has a mailbox (the newest fields, the newest tick's
//!   frames, and once the `Welcome`/`Params` reply) and a [`Notify`]. A writer takes what is
//!   there and writes it with one vectored write (fields, the subscribed sectors, the tick, in
//!   that order, so an agent that reads a tick already has that tick's snapshots). A slow or
//!   SIGSTOPped agent only ever has the newest tick and fields waiting, never a backlog.
//! - Frames are encoded once: the sector snapshots and the tick of one tick into one buffer
//!   shared (`Arc`) by every mailbox, reused when no writer holds it any more; each writer
//!   picks the sectors its agent subscribed to (adjacent ones as one slice). Nothing is
//!   allocated per entry or per connection and tick.
//!
//! Liveness ([`WorldLink::agent_liveness`]): an agent is alive while a connection that said
//! `Hello` with its id is open (a SIGSTOPped process keeps its socket: a straggler, as on
//! iceoryx2); the kernel closes a dead process's socket (EOF or reset), which makes it dead; an
//! open connection for an id whose earlier connection closed is a restarted agent. Closed
//! connections are remembered until [`WorldLink::cleanup_dead`], like dead iceoryx2 nodes.
//!
//! A peer that sends a malformed frame, a frame of the wrong direction or a `Hello` for another
//! run is logged, counted and disconnected; nothing a peer sends can panic the world.
//!
//! [`collect_states`]: WorldLink::collect_states
use crate::iox::{AgentLiveness, RunNamespace, RunShape, MAX_PARAMS};
use crate::seam::WorldLink;
use crate::uds::{socket_path, UdsError, RECONNECT_EVERY};
use ringswarm_model::sectors::MAX_SECTORS;
use ringswarm_proto::frame::{self, Frame, FrameBuf, PROTO};
use ringswarm_proto::msg::{AgentState, FieldsHeader, MissionFields, SectorEntry, Tick, ANY_TICK};
use std::borrow::Cow;
use std::collections::VecDeque;
use std::io::IoSlice;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::unix::OwnedWriteHalf;
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::Notify;

/// How long a resumed world waits for the agents to reconnect before the runtime asks who is
/// alive: four of the agents' reconnect periods ([`RECONNECT_EVERY`]); it returns as soon as
/// all N are back.
pub const RESUME_WAIT: Duration = Duration::from_millis(4 * RECONNECT_EVERY.as_millis() as u64);
/// How long [`UdsWorld::close`] waits for the writers to deliver what is queued (the stop tick).
pub const CLOSE_WAIT: Duration = Duration::from_secs(2);
/// Slices of one vectored write: the `Welcome`/`Params` reply, the fields, up to
/// [`MAX_SECTORS`] sector frames and the tick.
const MAX_SLICES: usize = MAX_SECTORS + 8;
/// Pause after a failed `accept` (e.g. out of descriptors), so the accept loop cannot spin.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(50);

/// Counters of the world's side, for reports and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UdsWorldStats {
    /// As [`crate::iox::world::WorldStats`].
    pub states_collected: u64,
    pub states_discarded: u64,
    pub states_late: u64,
    pub states_bad_id: u64,
    /// `collect_states` wake-ups with a message, and by timeout.
    pub wakeups: u64,
    pub timeouts: u64,
    /// Connections accepted, `Hello`s taken, connections closed.
    pub accepted: u64,
    pub hellos: u64,
    pub closed: u64,
    /// Peers disconnected for a malformed frame, or for a protocol violation (wrong first
    /// frame, wrong direction, another run's N or protocol version).
    pub bad_frames: u64,
    pub protocol_errors: u64,
    /// States whose id was not the one the connection said `Hello` with (dropped).
    pub states_wrong_sender: u64,
    /// Writes that failed (the agent went away while the world was writing to it).
    pub write_errors: u64,
}

#[derive(Default)]
struct Counters {
    accepted: AtomicU64,
    hellos: AtomicU64,
    closed: AtomicU64,
    bad_frames: AtomicU64,
    protocol_errors: AtomicU64,
    states_wrong_sender: AtomicU64,
    write_errors: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// A lock that a panicking holder cannot poison for everyone else: the data behind these locks
/// (queues of `Arc`s, a registry) stays consistent at every await-free step.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// What readers hand to the world's thread.
enum Inbound {
    State(AgentState),
    Hello { id: u32, joining: bool },
}

/// Encoded frames handed out as `Arc`s, recycled: a buffer is written again once no mailbox
/// and no writer holds it (normally by the next publication, so steady state allocates
/// nothing). [`POOL`] of them rotate, so one agent that holds a buffer for long (SIGSTOPped,
/// its socket full) does not make every publication allocate.
struct Pool<T> {
    items: Vec<Arc<T>>,
    /// Replaced (left to its holders) when every buffer is held.
    victim: usize,
}

const POOL: usize = 3;

impl<T: Clone + Default> Pool<T> {
    fn new() -> Self {
        Self {
            items: Vec::with_capacity(POOL),
            victim: 0,
        }
    }

    /// Index of a buffer nobody else holds; its old contents are the caller's to clear.
    fn free(&mut self) -> usize {
        if let Some(i) = self
            .items
            .iter_mut()
            .position(|a| Arc::get_mut(a).is_some())
        {
            return i;
        }
        if self.items.len() < POOL {
            self.items.push(Arc::default());
            return self.items.len() - 1;
        }
        let i = self.victim;
        self.victim = (i + 1) % POOL;
        self.items[i] = Arc::default();
        i
    }

    /// The buffer at `i`, writable: [`Pool::free`] made sure nobody else holds it, so this
    /// never clones.
    fn get_mut(&mut self, i: usize) -> &mut T {
        Arc::make_mut(&mut self.items[i])
    }
}

/// The encoded frames of one tick: every sector snapshot, then the tick, in one buffer.
#[derive(Default, Clone)]
struct TickFrames {
    buf: Vec<u8>,
    sectors: Vec<Range<usize>>,
    tick: Range<usize>,
}

impl TickFrames {
    /// Appends to `bufs[k..]` the subscribed sectors (bit s of `mask`) and the tick, merging
    /// adjacent ranges into one slice; returns the new count.
    fn select<'a>(&'a self, mask: u64, bufs: &mut [&'a [u8]], mut k: usize) -> usize {
        let mut run: Option<Range<usize>> = None;
        let wanted = self
            .sectors
            .iter()
            .enumerate()
            .filter(|(s, _)| *s < 64 && mask >> s & 1 == 1)
            .map(|(_, r)| r)
            .chain(std::iter::once(&self.tick));
        for r in wanted {
            match &mut run {
                Some(cur) if cur.end == r.start => cur.end = r.end,
                _ => {
                    if let Some(cur) = run.replace(r.clone()) {
                        bufs[k] = &self.buf[cur];
                        k += 1;
                    }
                }
            }
        }
        if let Some(cur) = run {
            bufs[k] = &self.buf[cur];
            k += 1;
        }
        k
    }
}

/// What is waiting to be written to one connection: only the newest of each kind.
#[derive(Default)]
struct Mailbox {
    /// `Welcome` + `Params`, once, first.
    hello: Option<Arc<Vec<u8>>>,
    fields: Option<Arc<Vec<u8>>>,
    tick: Option<Arc<TickFrames>>,
    /// Write what is pending, then shut the connection down.
    close: bool,
}

/// One agent's connection, from its `Hello` on.
struct Conn {
    agent: u32,
    /// Sectors the agent subscribed to (bit s = sector s).
    mask: AtomicU64,
    mailbox: Mutex<Mailbox>,
    wake: Notify,
}

#[derive(Default)]
struct Registry {
    /// Connections that said `Hello` and are open.
    open: Vec<Arc<Conn>>,
    /// Agent ids of connections that closed since the last `cleanup_dead`.
    closed: Vec<u32>,
    /// The newest fields frame: a new connection gets it with its `Params`.
    fields: Option<Arc<Vec<u8>>>,
    writers: Vec<tokio::task::JoinHandle<()>>,
    closing: bool,
}

/// What the IO tasks share with the world.
struct Shared {
    path: PathBuf,
    shape: RunShape,
    all_sectors: u64,
    /// `Welcome` + `Params`, encoded once.
    hello: Arc<Vec<u8>>,
    reg: Mutex<Registry>,
    inbound: mpsc::Sender<Inbound>,
    counters: Counters,
}

/// The coordinator's Unix-socket endpoint for one run.
pub struct UdsWorld {
    shared: Arc<Shared>,
    inbound: mpsc::Receiver<Inbound>,
    rt: Option<tokio::runtime::Runtime>,
    /// States that arrived while no `collect_states` ran (the resume wait).
    pending: VecDeque<AgentState>,
    /// `seen[id] == round` ⇔ agent `id` already answered the current `collect_states` call.
    seen: Vec<u64>,
    round: u64,
    /// Buffers of the ticks' frames, and of the fields frames.
    frames: Pool<TickFrames>,
    fields: Pool<Vec<u8>>,
    stats: UdsWorldStats,
}

impl UdsWorld {
    /// Binds `<root of ns>/world.sock` (it must not exist: another coordinator, or a stale one
    /// to `resume`) and starts accepting agents. Each agent gets S, M and `params_blob` right
    /// after its `Hello`.
    pub fn create(
        ns: &RunNamespace,
        n_agents: usize,
        sectors: usize,
        grid: usize,
        params_blob: &[u8],
    ) -> Result<Self, UdsError> {
        Self::build(ns, n_agents, sectors, grid, params_blob, false)
    }

    /// A restarted coordinator (ARCHITECTURE.md, "Faults and recovery"): removes the dead coordinator's socket file, binds
    /// anew, and waits up to [`RESUME_WAIT`] for the agents to reconnect (they retry every
    /// [`RECONNECT_EVERY`] and resend their state), so that the runtime's liveness question
    /// right after finds them.
    pub fn resume(
        ns: &RunNamespace,
        n_agents: usize,
        sectors: usize,
        grid: usize,
        params_blob: &[u8],
    ) -> Result<Self, UdsError> {
        let mut w = Self::build(ns, n_agents, sectors, grid, params_blob, true)?;
        w.await_reconnects(RESUME_WAIT);
        Ok(w)
    }

    fn build(
        ns: &RunNamespace,
        n_agents: usize,
        sectors: usize,
        grid: usize,
        params_blob: &[u8],
        resume: bool,
    ) -> Result<Self, UdsError> {
        let path = socket_path(ns);
        let shape = RunShape {
            n_agents,
            sectors,
            grid,
            wakeup: crate::iox::Wakeup::Socket,
        };
        if n_agents == 0 || sectors == 0 || grid == 0 || sectors > MAX_SECTORS {
            return Err(UdsError::setup(
                &path,
                format!("nothing to size for: {shape:?} (1..={MAX_SECTORS} sectors)"),
            ));
        }
        if params_blob.len() > MAX_PARAMS {
            return Err(UdsError::setup(
                &path,
                format!(
                    "parameter blob of {} bytes exceeds {MAX_PARAMS}",
                    params_blob.len()
                ),
            ));
        }
        let mut hello = Vec::with_capacity(params_blob.len() + 32);
        let as_u32 = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
        for f in [
            Frame::Welcome {
                proto: PROTO,
                n_agents: as_u32(n_agents),
                sectors: as_u32(sectors),
                grid: as_u32(grid),
            },
            Frame::Params(Cow::Borrowed(params_blob)),
        ] {
            frame::encode_into(&f, &mut hello).map_err(|e| UdsError::frame(&path, "world", e))?;
        }
        std::fs::create_dir_all(ns.root())
            .map_err(|e| UdsError::io(&path, "creating the run root", e))?;
        if resume {
            remove_stale_socket(&path)?;
        }
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("uds-io")
            .enable_io()
            .enable_time()
            .build()
            .map_err(|e| UdsError::io(&path, "starting the IO runtime", e))?;
        let listener = {
            let _rt = rt.enter();
            UnixListener::bind(&path).map_err(|e| {
                UdsError::io(
                    &path,
                    if resume {
                        "binding the socket"
                    } else {
                        "binding the socket (a stale one needs --resume)"
                    },
                    e,
                )
            })?
        };
        let (tx, rx) = mpsc::channel();
        let shared = Arc::new(Shared {
            path,
            shape,
            all_sectors: if sectors >= 64 {
                u64::MAX
            } else {
                (1u64 << sectors) - 1
            },
            hello: Arc::new(hello),
            reg: Mutex::new(Registry::default()),
            inbound: tx,
            counters: Counters::default(),
        });
        rt.spawn(accept_loop(listener, shared.clone()));
        Ok(Self {
            shared,
            inbound: rx,
            rt: Some(rt),
            pending: VecDeque::new(),
            seen: vec![0; n_agents],
            round: 0,
            frames: Pool::new(),
            fields: Pool::new(),
            stats: UdsWorldStats::default(),
        })
    }

    /// Waits until all N agents said `Hello` again or `wait` passed; keeps their states.
    fn await_reconnects(&mut self, wait: Duration) {
        let n = self.shared.shape.n_agents;
        let until = Instant::now() + wait;
        let mut back = vec![false; n];
        let mut count = 0;
        while count < n {
            let now = Instant::now();
            if now >= until {
                break;
            }
            match self.inbound.recv_timeout(until - now) {
                Ok(Inbound::Hello { id, .. }) => {
                    if let Some(b) = back.get_mut(id as usize) {
                        if !std::mem::replace(b, true) {
                            count += 1;
                        }
                    }
                }
                Ok(Inbound::State(st)) => self.pending.push_back(st),
                Err(_) => break,
            }
        }
        tracing::info!("resume: {count} of {n} agents reconnected to the new socket");
    }

    pub fn socket_path(&self) -> &Path {
        &self.shared.path
    }

    pub fn shape(&self) -> RunShape {
        self.shared.shape
    }

    /// Agents with an open connection now.
    pub fn connected_agents(&self) -> usize {
        lock(&self.shared.reg).open.len()
    }

    pub fn stats(&self) -> UdsWorldStats {
        let c = &self.shared.counters;
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        UdsWorldStats {
            accepted: get(&c.accepted),
            hellos: get(&c.hellos),
            closed: get(&c.closed),
            bad_frames: get(&c.bad_frames),
            protocol_errors: get(&c.protocol_errors),
            states_wrong_sender: get(&c.states_wrong_sender),
            write_errors: get(&c.write_errors),
            ..self.stats
        }
    }

    /// Delivers what is queued (the stop tick) within `timeout`, closes every connection and
    /// removes the socket file. Idempotent; also run on drop.
    pub fn close(&mut self, timeout: Duration) {
        let Some(rt) = self.rt.take() else {
            return;
        };
        let writers = {
            let mut reg = lock(&self.shared.reg);
            reg.closing = true;
            for c in &reg.open {
                lock(&c.mailbox).close = true;
                c.wake.notify_one();
            }
            std::mem::take(&mut reg.writers)
        };
        let flushed = rt.block_on(async {
            tokio::time::timeout(timeout, async {
                for w in writers {
                    let _ = w.await;
                }
            })
            .await
        });
        if flushed.is_err() {
            tracing::warn!(
                "uds: some agents did not take their last frames within {timeout:?}; closing anyway"
            );
        }
        rt.shutdown_background();
        match std::fs::remove_file(&self.shared.path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => tracing::warn!("uds: removing {}: {e}", self.shared.path.display()),
        }
    }

    /// `collect_states` for states of tick `state_tick` exactly (or [`ANY_TICK`]), as
    /// [`crate::iox::world::IoxWorld::collect_states_for`].
    pub fn collect_states_for(
        &mut self,
        state_tick: u64,
        expect: usize,
        deadline: Instant,
        out: &mut Vec<AgentState>,
    ) -> Result<(), UdsError> {
        self.round += 1;
        let mut got = 0usize;
        while let Some(st) = self.pending.pop_front() {
            self.take(st, state_tick, &mut got, out);
        }
        loop {
            while let Ok(ib) = self.inbound.try_recv() {
                self.on_inbound(ib, state_tick, &mut got, out);
            }
            if got >= expect {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(());
            }
            match self.inbound.recv_timeout(deadline - now) {
                Ok(ib) => {
                    self.stats.wakeups += 1;
                    self.on_inbound(ib, state_tick, &mut got, out);
                }
                Err(mpsc::RecvTimeoutError::Timeout) => self.stats.timeouts += 1,
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(UdsError::setup(
                        &self.shared.path,
                        "the IO runtime is gone (world closed)",
                    ))
                }
            }
        }
    }

    fn on_inbound(
        &mut self,
        ib: Inbound,
        state_tick: u64,
        got: &mut usize,
        out: &mut Vec<AgentState>,
    ) {
        match ib {
            Inbound::State(st) => self.take(st, state_tick, got, out),
            Inbound::Hello { id, joining } => {
                tracing::debug!(agent = id, joining, "uds: agent connected")
            }
        }
    }

    /// Sorts one state exactly like the iceoryx2 world does.
    fn take(
        &mut self,
        st: AgentState,
        state_tick: u64,
        got: &mut usize,
        out: &mut Vec<AgentState>,
    ) {
        let id = st.id as usize;
        if id >= self.seen.len() {
            self.stats.states_bad_id += 1;
        } else if state_tick != ANY_TICK && st.tick < state_tick {
            // a straggler catching up, or a (re)joining agent: passed on, not counted
            self.stats.states_late += 1;
            out.push(st);
        } else if (st.tick != state_tick && state_tick != ANY_TICK) || self.seen[id] == self.round {
            self.stats.states_discarded += 1;
        } else {
            self.seen[id] = self.round;
            out.push(st);
            *got += 1;
            self.stats.states_collected += 1;
        }
    }
}

impl Drop for UdsWorld {
    fn drop(&mut self) {
        self.close(CLOSE_WAIT);
    }
}

/// Removes a socket file left by a dead coordinator (only a socket: anything else at that path
/// is not ours to delete).
fn remove_stale_socket(path: &Path) -> Result<(), UdsError> {
    use std::os::unix::fs::FileTypeExt;
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_socket() => std::fs::remove_file(path)
            .map_err(|e| UdsError::io(path, "removing the stale socket", e)),
        Ok(_) => Err(UdsError::setup(path, "exists and is not a socket")),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(UdsError::io(path, "inspecting the stale socket", e)),
    }
}

impl WorldLink for UdsWorld {
    type Error = UdsError;

    /// Encodes the fields once (the four arrays borrowed, not copied) and puts them in every
    /// mailbox, replacing fields not written yet; kept for connections that come later.
    fn publish_fields(&mut self, fields: &Arc<MissionFields>) -> Result<(), UdsError> {
        let grid = self.shared.shape.grid;
        let arrays = [&fields.vd, &fields.fhat_rhod, &fields.pd, &fields.jd];
        if let Some(bad) = arrays.iter().find(|a| a.len() != grid) {
            return Err(UdsError::setup(
                &self.shared.path,
                format!(
                    "field of {} values, the world is sized for grid {grid}",
                    bad.len()
                ),
            ));
        }
        let f = Frame::Fields {
            header: FieldsHeader {
                version: fields.version,
                tick: fields.tick,
                x_c: fields.x_c,
                n_live: fields.n_live,
                grid: u32::try_from(grid).unwrap_or(u32::MAX),
            },
            vd: Cow::Borrowed(fields.vd.as_slice()),
            fhat_rhod: Cow::Borrowed(fields.fhat_rhod.as_slice()),
            pd: Cow::Borrowed(fields.pd.as_slice()),
            jd: Cow::Borrowed(fields.jd.as_slice()),
        };
        let i = self.fields.free();
        let buf = self.fields.get_mut(i);
        buf.clear();
        frame::encode_into(&f, buf).map_err(|e| UdsError::frame(&self.shared.path, "world", e))?;
        let bytes = self.fields.items[i].clone();
        let mut reg = lock(&self.shared.reg);
        reg.fields = Some(bytes.clone());
        for c in &reg.open {
            lock(&c.mailbox).fields = Some(bytes.clone());
            c.wake.notify_one();
        }
        Ok(())
    }

    /// Encodes every sector snapshot and the tick once, then hands the same frames to every
    /// connection; its writer sends the sectors it subscribed to, then the tick.
    fn publish_tick(&mut self, tick: &Tick, sectors: &[Vec<SectorEntry>]) -> Result<(), UdsError> {
        let shared = self.shared.clone();
        let path = &shared.path;
        if sectors.len() != shared.shape.sectors {
            return Err(UdsError::setup(
                path,
                format!(
                    "{} snapshots for a world of {} sectors",
                    sectors.len(),
                    shared.shape.sectors
                ),
            ));
        }
        let i = self.frames.free();
        let frames = self.frames.get_mut(i);
        frames.buf.clear();
        frames.sectors.clear();
        for (s, entries) in sectors.iter().enumerate() {
            let at = frames.buf.len();
            frame::encode_into(
                &Frame::Sector {
                    s: s as u32,
                    tick: tick.tick,
                    entries: Cow::Borrowed(entries.as_slice()),
                },
                &mut frames.buf,
            )
            .map_err(|e| UdsError::frame(path, format!("world (sector {s})"), e))?;
            frames.sectors.push(at..frames.buf.len());
        }
        let at = frames.buf.len();
        frame::encode_into(&Frame::Tick(*tick), &mut frames.buf)
            .map_err(|e| UdsError::frame(path, "world (tick)", e))?;
        frames.tick = at..frames.buf.len();
        let frames = &self.frames.items[i];
        let reg = lock(&shared.reg);
        for c in &reg.open {
            lock(&c.mailbox).tick = Some(frames.clone());
            c.wake.notify_one();
        }
        Ok(())
    }

    /// As [`crate::iox::world::IoxWorld`]: states for `tick + 1` (`u64::MAX` wraps to the initial
    /// states, tick 0), or of any tick for [`ANY_TICK`].
    fn collect_states(
        &mut self,
        tick: u64,
        expect: usize,
        deadline: Instant,
        out: &mut Vec<AgentState>,
    ) -> Result<(), UdsError> {
        let state_tick = if tick == ANY_TICK {
            tick
        } else {
            tick.wrapping_add(1)
        };
        self.collect_states_for(state_tick, expect, deadline, out)
    }

    /// Alive: an open connection; dead: only closed ones; restarted: both.
    fn agent_liveness(&mut self) -> Result<Option<AgentLiveness>, UdsError> {
        let reg = lock(&self.shared.reg);
        let mut alive: Vec<u32> = reg.open.iter().map(|c| c.agent).collect();
        alive.sort_unstable();
        alive.dedup();
        let mut dead = reg.closed.clone();
        dead.sort_unstable();
        dead.dedup();
        let restarted: Vec<u32> = dead
            .iter()
            .copied()
            .filter(|id| alive.binary_search(id).is_ok())
            .collect();
        dead.retain(|id| alive.binary_search(id).is_err());
        Ok(Some(AgentLiveness {
            alive,
            dead,
            dead_nodes: reg.closed.len(),
            restarted,
        }))
    }

    /// Forgets the closed connections (their tasks are gone already).
    fn cleanup_dead(&mut self) -> Result<usize, UdsError> {
        let mut reg = lock(&self.shared.reg);
        let n = reg.closed.len();
        reg.closed.clear();
        reg.writers.retain(|w| !w.is_finished());
        Ok(n)
    }
}

async fn accept_loop(listener: UnixListener, shared: Arc<Shared>) {
    let mut serial = 0u64;
    loop {
        match listener.accept().await {
            Ok((stream, _)) => {
                serial += 1;
                bump(&shared.counters.accepted);
                tokio::spawn(serve(stream, shared.clone(), serial));
            }
            Err(e) => {
                tracing::warn!("uds {}: accept: {e}", shared.path.display());
                tokio::time::sleep(ACCEPT_BACKOFF).await;
            }
        }
    }
}

/// Why a connection ended.
enum End {
    /// EOF or a reset: the peer closed (or its process died).
    Closed,
    Error(UdsError),
}

/// One connection's reader: the `Hello` registers it (and starts its writer); then
/// subscriptions and states until the peer closes or misbehaves.
async fn serve(stream: UnixStream, shared: Arc<Shared>, serial: u64) {
    let (mut rd, wr) = stream.into_split();
    let mut wr = Some(wr);
    let mut fb = FrameBuf::new();
    let mut conn: Option<Arc<Conn>> = None;
    let end = 'read: loop {
        let n = match rd.read(fb.spare()).await {
            Ok(0) => {
                break match fb.finish() {
                    Ok(()) => End::Closed,
                    Err(e) => {
                        bump(&shared.counters.bad_frames);
                        End::Error(UdsError::frame(&shared.path, peer(&conn, serial), e))
                    }
                }
            }
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            // a reset is how a killed agent's socket may end
            Err(_) => break End::Closed,
        };
        fb.filled(n);
        loop {
            match fb.next_frame() {
                Ok(Some(f)) => {
                    if let Err(e) = handle(&shared, &mut conn, &mut wr, f, serial) {
                        bump(&shared.counters.protocol_errors);
                        break 'read End::Error(e);
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    bump(&shared.counters.bad_frames);
                    break 'read End::Error(UdsError::frame(&shared.path, peer(&conn, serial), e));
                }
            }
        }
    };
    match end {
        End::Closed => tracing::debug!("uds: {} closed", peer(&conn, serial)),
        End::Error(e) => tracing::warn!("{e}; disconnected"),
    }
    bump(&shared.counters.closed);
    if let Some(c) = conn {
        let mut reg = lock(&shared.reg);
        reg.open.retain(|o| !Arc::ptr_eq(o, &c));
        reg.closed.push(c.agent);
        lock(&c.mailbox).close = true;
        c.wake.notify_one();
    }
}

fn peer(conn: &Option<Arc<Conn>>, serial: u64) -> String {
    match conn {
        Some(c) => format!("agent {}", c.agent),
        None => format!("connection #{serial}"),
    }
}

/// One frame from an agent.
fn handle(
    shared: &Arc<Shared>,
    conn: &mut Option<Arc<Conn>>,
    wr: &mut Option<OwnedWriteHalf>,
    f: Frame<'static>,
    serial: u64,
) -> Result<(), UdsError> {
    let path = &shared.path;
    let shape = shared.shape;
    match (f, conn.as_ref()) {
        (
            Frame::Hello {
                proto,
                id,
                n_agents,
                joining,
            },
            None,
        ) => {
            let who = format!("connection #{serial} (agent {id})");
            if proto != PROTO {
                return Err(UdsError::protocol(
                    path,
                    who,
                    format!("protocol {proto}, this world speaks {PROTO}"),
                ));
            }
            if n_agents as usize != shape.n_agents || id as usize >= shape.n_agents {
                return Err(UdsError::protocol(
                    path,
                    who,
                    format!(
                        "agent {id} of {n_agents}: this run has {} agents",
                        shape.n_agents
                    ),
                ));
            }
            let Some(w) = wr.take() else {
                return Err(UdsError::protocol(path, who, "no write half"));
            };
            let c = Arc::new(Conn {
                agent: id,
                mask: AtomicU64::new(0),
                mailbox: Mutex::new(Mailbox::default()),
                wake: Notify::new(),
            });
            {
                // under the registry lock: a fields publication either reaches this mailbox
                // or is the one registered here, never neither
                let mut reg = lock(&shared.reg);
                if reg.closing {
                    return Err(UdsError::protocol(path, who, "the world is closing"));
                }
                {
                    let mut m = lock(&c.mailbox);
                    m.hello = Some(shared.hello.clone());
                    m.fields = reg.fields.clone();
                }
                reg.open.push(c.clone());
                let writer = tokio::spawn(write_loop(c.clone(), w, shared.clone()));
                reg.writers.push(writer);
            }
            c.wake.notify_one();
            bump(&shared.counters.hellos);
            let _ = shared.inbound.send(Inbound::Hello { id, joining });
            *conn = Some(c);
            Ok(())
        }
        (Frame::Subscribe { sectors }, Some(c)) => {
            c.mask
                .store(sectors & shared.all_sectors, Ordering::Release);
            Ok(())
        }
        (Frame::State(st), Some(c)) => {
            if st.id != c.agent {
                // an agent speaks for itself only
                bump(&shared.counters.states_wrong_sender);
                tracing::debug!(
                    "uds: agent {} sent a state for agent {}: dropped",
                    c.agent,
                    st.id
                );
                return Ok(());
            }
            shared
                .inbound
                .send(Inbound::State(st))
                .map_err(|_| UdsError::protocol(path, peer(conn, serial), "the world is gone"))
        }
        (f, None) => Err(UdsError::protocol(
            path,
            peer(conn, serial),
            format!("first frame must be Hello, got {}", f.kind()),
        )),
        (f, Some(_)) => Err(UdsError::protocol(
            path,
            peer(conn, serial),
            format!("{} is not a frame an agent sends", f.kind()),
        )),
    }
}

/// One connection's writer: whatever the mailbox holds, in one vectored write per wake-up.
async fn write_loop(c: Arc<Conn>, mut w: OwnedWriteHalf, shared: Arc<Shared>) {
    loop {
        c.wake.notified().await;
        let (hello, fields, tick, close) = {
            let mut m = lock(&c.mailbox);
            (m.hello.take(), m.fields.take(), m.tick.take(), m.close)
        };
        let written = {
            let mut bufs: [&[u8]; MAX_SLICES] = [&[]; MAX_SLICES];
            let mut k = 0;
            for b in [&hello, &fields].into_iter().flatten() {
                bufs[k] = b.as_slice();
                k += 1;
            }
            if let Some(t) = &tick {
                k = t.select(c.mask.load(Ordering::Acquire), &mut bufs, k);
            }
            write_all_vectored(&mut w, &mut bufs[..k]).await
        };
        // let go of the frames at once: the world reuses the tick buffer when nobody holds it
        drop((hello, fields, tick));
        if let Err(e) = written {
            bump(&shared.counters.write_errors);
            tracing::debug!("uds: writing to agent {}: {e}", c.agent);
            break;
        }
        if close {
            break;
        }
    }
    let _ = w.shutdown().await;
}

/// Writes every slice, in as few `writev`s as the socket allows (one, normally).
async fn write_all_vectored<W: AsyncWrite + Unpin>(
    w: &mut W,
    mut bufs: &mut [&[u8]],
) -> std::io::Result<()> {
    loop {
        while bufs.first().is_some_and(|b| b.is_empty()) {
            bufs = &mut std::mem::take(&mut bufs)[1..];
        }
        if bufs.is_empty() {
            return Ok(());
        }
        let mut iov = [IoSlice::new(&[]); MAX_SLICES];
        let k = bufs.len().min(MAX_SLICES);
        for (slot, b) in iov.iter_mut().zip(bufs.iter()) {
            *slot = IoSlice::new(b);
        }
        let mut n = w.write_vectored(&iov[..k]).await?;
        if n == 0 {
            return Err(std::io::ErrorKind::WriteZero.into());
        }
        while let Some(first) = bufs.first_mut() {
            if n < first.len() {
                *first = &first[n..];
                break;
            }
            n -= first.len();
            bufs = &mut std::mem::take(&mut bufs)[1..];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pooled_buffers_are_reused_once_let_go() {
        let mut p: Pool<Vec<u8>> = Pool::new();
        let i = p.free();
        p.get_mut(i).extend_from_slice(&[1; 100]);
        let cap = p.items[i].capacity();
        // nobody holds it: the same buffer, capacity kept
        assert_eq!(p.free(), i);
        let held = p.items[i].clone();
        let j = p.free();
        assert_ne!(j, i, "held by a mailbox");
        let held2 = p.items[j].clone();
        let k = p.free();
        let held3 = p.items[k].clone();
        assert_eq!(p.items.len(), POOL);
        // all held: one is replaced, its holders keep theirs
        let v = p.free();
        assert_eq!(Arc::strong_count(&p.items[v]), 1);
        assert_eq!(held[0], 1);
        drop((held, held2, held3));
        // let go: reused, the pool does not grow
        let f = p.free();
        assert_eq!(Arc::strong_count(&p.items[f]), 1);
        assert_eq!(p.items.len(), POOL);
        assert!(cap >= 100);
    }

    #[test]
    fn tick_frames_select_merges_adjacent_sectors() {
        let f = TickFrames {
            buf: (0..100u8).collect(),
            sectors: vec![0..10, 10..20, 20..30, 30..40],
            tick: 40..45,
        };
        let mut bufs: [&[u8]; MAX_SLICES] = [&[]; MAX_SLICES];
        // all four and the tick: one slice
        let k = f.select(0b1111, &mut bufs, 0);
        assert_eq!(k, 1);
        assert_eq!(bufs[0].len(), 45);
        // sectors 0 and 3: 0..10, then 30..45
        let k = f.select(0b1001, &mut bufs, 0);
        assert_eq!(k, 2);
        assert_eq!((bufs[0][0], bufs[0].len()), (0, 10));
        assert_eq!((bufs[1][0], bufs[1].len()), (30, 15));
        // nothing subscribed: the tick alone
        let k = f.select(0, &mut bufs, 1);
        assert_eq!(k, 2);
        assert_eq!(bufs[1], &f.buf[40..45]);
    }

    #[test]
    fn vectored_writes_deliver_everything_in_order() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("rt");
        rt.block_on(async {
            let (mut a, mut b) = UnixStream::pair().expect("pair");
            let big: Vec<u8> = (0..600_000u32).map(|i| i as u8).collect();
            let parts: Vec<&[u8]> = vec![b"", b"ab", &big, b"", b"z"];
            let want: Vec<u8> = parts.concat();
            let reader = tokio::spawn(async move {
                let mut got = Vec::new();
                let _ = b.read_to_end(&mut got).await;
                got
            });
            let mut bufs = parts.clone();
            write_all_vectored(&mut a, &mut bufs).await.expect("write");
            drop(a);
            assert_eq!(reader.await.expect("join"), want);
        });
    }
}
