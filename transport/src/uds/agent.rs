//! The agent's side of the Unix-socket transport (`runtime.transport = "uds"`, ARCHITECTURE.md, "iceoryx2 services"), the
//! baseline against iceoryx2: [`AgentLink`] over one blocking-style `std` [`UnixStream`] to the
//! coordinator's `world.sock` (see `crate::uds::world` for the world's side and
//! [`ringswarm_proto::frame`] for the frames). No async runtime: one socket, one thread.
//!
//! The socket is non-blocking and every wait is a `poll` with the caller's deadline, so a
//! timed wait never spins and never loses a partly read frame (a read timeout in the middle of
//! a frame would). Reads go into one reused buffer and take whatever the socket holds (a whole
//! tick's frames at once, normally); frames are handled as they complete: sector snapshots,
//! fields and the parameter blob are stored, the newest tick remembered.
//!
//! Sectors: like the iceoryx2 link's `prefetch`, every [`AgentLink::publish_state`] subscribes
//! ahead to the sector of the published position and its two neighbours (all of them when
//! S ≤ 3, or while the position is unknown: a restarted agent reads every sector until it
//! finds its own entry). The `Subscribe` frame goes only when that set changes, in the same
//! write as the `State`, so the world has it before it publishes the tick that state answers.
//! A sector read outside the set (not done by `Agent`) is added to the next subscription.
//!
//! Losing the coordinator is not an error: the link holds what it has, and `wait_tick` /
//! `publish_state` try to reconnect at most every [`RECONNECT_EVERY`], quietly; a resumed
//! coordinator then gets `Hello`, the subscription and the last state again. The process loop
//! decides when to give up (`runtime.coordinator_grace`).
use crate::seam::{self, AgentLink};
use crate::uds::{UdsError, RECONNECT_EVERY};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use ringswarm_model::sectors::MAX_SECTORS;
use ringswarm_proto::frame::{self, Frame, FrameBuf, PROTO};
use ringswarm_proto::msg::{AgentState, MissionFields, SectorEntry, Tick};
use std::f64::consts::{PI, TAU};
use std::io::{self, Read, Write};
use std::os::fd::AsFd;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Pause between attempts to reach a world whose socket does not exist yet (start-up).
const OPEN_RETRY: Duration = Duration::from_millis(10);
/// A write that cannot complete this long (the world stopped reading) drops the connection;
/// the agent reconnects later.
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// Counters of the agent's side of the link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UdsLinkStats {
    /// Requested sectors whose newest snapshot was not of the newest tick (nothing appended).
    pub missing_sectors: u64,
    /// `Subscribe` frames sent.
    pub subscribes: u64,
    pub ticks_received: u64,
    pub fields_received: u64,
    pub params_received: u64,
    /// Connections dropped for a malformed frame or a frame the world must not send.
    pub bad_frames: u64,
    pub protocol_errors: u64,
    /// Connections lost, and made again after a loss.
    pub disconnects: u64,
    pub reconnects: u64,
    /// Waits that ended with data, and by timeout.
    pub wakeups: u64,
    pub timeouts: u64,
}

#[derive(Debug, Default)]
struct Slot {
    tick: Option<u64>,
    entries: Vec<SectorEntry>,
}

/// One agent's Unix-socket endpoint.
pub struct UdsAgent {
    path: PathBuf,
    id: u32,
    n_agents: usize,
    joining: bool,
    stream: Option<UnixStream>,
    /// Whether a connection was ever made (a later one is a reconnect).
    connected_once: bool,
    rbuf: FrameBuf,
    wbuf: Vec<u8>,
    /// S and M from the world's `Welcome` (0 until then).
    sectors: usize,
    grid: usize,
    slots: Vec<Slot>,
    newest_tick: Option<Tick>,
    fields: Option<Arc<MissionFields>>,
    params: Option<Vec<u8>>,
    /// The subscription sent on this connection.
    subscribed: Option<u64>,
    /// Sectors read outside it, for the next `Subscribe`.
    extra: u64,
    last_state: Option<AgentState>,
    last_attempt: Instant,
    stats: UdsLinkStats,
}

/// What handling one frame asks of the connection.
enum Next {
    Keep,
    Drop,
}

impl UdsAgent {
    /// Connects agent `id` (of a run of `n_agents`) to the world's socket at `path`, retrying
    /// every 10 ms until the socket accepts or `timeout` passed, and says `Hello`. `joining`:
    /// a late or restarted agent.
    pub fn open(
        path: &Path,
        id: u32,
        n_agents: usize,
        joining: bool,
        timeout: Duration,
    ) -> Result<Self, UdsError> {
        if id as usize >= n_agents {
            return Err(UdsError::setup(
                path,
                format!("agent id {id} out of range 0..{n_agents}"),
            ));
        }
        let mut link = Self {
            path: path.to_path_buf(),
            id,
            n_agents,
            joining,
            stream: None,
            connected_once: false,
            rbuf: FrameBuf::new(),
            wbuf: Vec::with_capacity(256),
            sectors: 0,
            grid: 0,
            slots: Vec::new(),
            newest_tick: None,
            fields: None,
            params: None,
            subscribed: None,
            extra: 0,
            last_state: None,
            last_attempt: Instant::now(),
            stats: UdsLinkStats::default(),
        };
        let started = Instant::now();
        loop {
            match link.connect() {
                Ok(()) => return Ok(link),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::NotFound | io::ErrorKind::ConnectionRefused
                    ) =>
                {
                    let waited = started.elapsed();
                    if waited >= timeout {
                        return Err(UdsError::Timeout {
                            path: link.path.clone(),
                            reason: format!("agent {id}: the world's socket does not accept ({e})"),
                            waited,
                        });
                    }
                    std::thread::sleep(OPEN_RETRY.min(timeout - waited));
                }
                Err(e) => return Err(UdsError::io(path, "connecting", e)),
            }
        }
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    pub fn stats(&self) -> UdsLinkStats {
        self.stats
    }

    pub fn is_connected(&self) -> bool {
        self.stream.is_some()
    }

    /// The mission-parameter blob, waiting up to `timeout`: the world sends it right after
    /// `Hello`. Consumed: [`AgentLink::read_params`] then reports only later ones (a resumed
    /// coordinator's).
    pub fn params(&mut self, timeout: Duration) -> Result<Vec<u8>, UdsError> {
        let started = Instant::now();
        if self.pump_until(started + timeout, |l| l.params.is_some())? {
            if let Some(p) = self.params.take() {
                return Ok(p);
            }
        }
        Err(UdsError::Timeout {
            path: self.path.clone(),
            reason: format!("agent {}: no mission parameters", self.id),
            waited: started.elapsed(),
        })
    }

    /// One connection attempt; on success `Hello` (and, on a reconnect, the subscription and
    /// the last state, so a resumed world has this agent back at once) in one write.
    fn connect(&mut self) -> io::Result<()> {
        self.last_attempt = Instant::now();
        let s = UnixStream::connect(&self.path)?;
        s.set_nonblocking(true)?;
        self.stream = Some(s);
        self.rbuf.clear();
        self.subscribed = None;
        self.wbuf.clear();
        let hello = Frame::Hello {
            proto: PROTO,
            id: self.id,
            n_agents: u32::try_from(self.n_agents).unwrap_or(u32::MAX),
            joining: self.joining && !self.connected_once,
        };
        let reconnect = self.connected_once;
        self.connected_once = true;
        self.encode(&hello).map_err(io::Error::other)?;
        if let Some(st) = self.last_state {
            self.encode_state(&st).map_err(io::Error::other)?;
        }
        if let Err(e) = self.send_wbuf() {
            self.lost(&format!("writing Hello: {e}"));
            return Err(e);
        }
        if reconnect {
            self.stats.reconnects += 1;
            tracing::info!(agent = self.id, "reconnected to {}", self.path.display());
        }
        Ok(())
    }

    /// Tries to reconnect if there is no connection and the last attempt is a period old;
    /// `true` if it connected now (the last state went with the `Hello`).
    fn reconnect_if_due(&mut self) -> bool {
        if self.stream.is_some() || self.last_attempt.elapsed() < RECONNECT_EVERY {
            return false;
        }
        match self.connect() {
            Ok(()) => true,
            Err(e) => {
                tracing::debug!(agent = self.id, "reconnecting: {e}");
                false
            }
        }
    }

    /// Drops the connection (the world died, closed, or misbehaved); what was received stays.
    fn lost(&mut self, why: &str) {
        if self.stream.take().is_some() {
            self.stats.disconnects += 1;
            tracing::info!(
                agent = self.id,
                "lost the world's socket ({why}); holding, reconnecting every {RECONNECT_EVERY:?}"
            );
        }
        self.rbuf.clear();
        self.subscribed = None;
        self.last_attempt = Instant::now();
    }

    fn encode(&mut self, f: &Frame<'_>) -> Result<(), UdsError> {
        frame::encode_into(f, &mut self.wbuf)
            .map(|_| ())
            .map_err(|e| UdsError::frame(&self.path, format!("agent {}", self.id), e))
    }

    /// Appends `Subscribe` (if the set changed) and `State` to the write buffer.
    fn encode_state(&mut self, st: &AgentState) -> Result<(), UdsError> {
        if self.sectors > 0 {
            let mask = self.mask_for(st.x) | std::mem::take(&mut self.extra);
            if self.subscribed != Some(mask) {
                self.encode(&Frame::Subscribe { sectors: mask })?;
                self.subscribed = Some(mask);
                self.stats.subscribes += 1;
            }
        }
        self.encode(&Frame::State(*st))
    }

    /// Writes the whole write buffer (waiting for room up to [`WRITE_TIMEOUT`]).
    fn send_wbuf(&mut self) -> io::Result<()> {
        let Some(s) = self.stream.as_mut() else {
            return Ok(());
        };
        let deadline = Instant::now() + WRITE_TIMEOUT;
        let mut off = 0;
        while off < self.wbuf.len() {
            match s.write(&self.wbuf[off..]) {
                Ok(0) => return Err(io::ErrorKind::WriteZero.into()),
                Ok(n) => off += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    let now = Instant::now();
                    if now >= deadline {
                        return Err(io::Error::new(
                            io::ErrorKind::TimedOut,
                            "the world does not read",
                        ));
                    }
                    wait_fd(s, PollFlags::POLLOUT, deadline - now)?;
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// The subscription for a published position: its sector and both neighbours (sectors
    /// are ≥ r_s wide, so a superset of what the sensing arc touches there); every sector
    /// when S ≤ 3 or the position is unknown. Same arithmetic as `Sectors::of`.
    fn mask_for(&self, x: f64) -> u64 {
        let c = self.sectors;
        let all = if c >= 64 { u64::MAX } else { (1u64 << c) - 1 };
        if c <= 3 || !x.is_finite() {
            return all;
        }
        let width = TAU / c as f64;
        let own = (((x + PI) / width).floor() as usize).min(c - 1);
        [(own + c - 1) % c, own, (own + 1) % c]
            .iter()
            .fold(0, |m, &s| m | 1u64 << s)
    }

    /// Reads whatever the socket holds now and handles every complete frame. A lost or
    /// misbehaving connection is dropped (not an error); only a world of another shape is.
    fn drain(&mut self) -> Result<(), UdsError> {
        loop {
            let Some(s) = self.stream.as_mut() else {
                return Ok(());
            };
            let spare = self.rbuf.spare();
            let room = spare.len();
            match s.read(spare) {
                Ok(0) => {
                    self.handle_frames()?;
                    let why = match self.rbuf.finish() {
                        Ok(()) => "the world closed it".to_string(),
                        Err(e) => e.to_string(),
                    };
                    self.lost(&why);
                    return Ok(());
                }
                Ok(n) => {
                    self.rbuf.filled(n);
                    if !self.handle_frames()? {
                        return Ok(());
                    }
                    // a short read emptied the socket: no need to ask again
                    if n < room {
                        return Ok(());
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(()),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    self.lost(&e.to_string());
                    return Ok(());
                }
            }
        }
    }

    /// Handles the complete frames buffered; `false` if the connection was dropped.
    fn handle_frames(&mut self) -> Result<bool, UdsError> {
        loop {
            match self.rbuf.next_frame() {
                Ok(Some(f)) => {
                    if let Next::Drop = self.on_frame(f)? {
                        return Ok(false);
                    }
                }
                Ok(None) => return Ok(true),
                Err(e) => {
                    self.stats.bad_frames += 1;
                    tracing::warn!(
                        "{}; dropping the connection",
                        UdsError::frame(&self.path, "the world", e)
                    );
                    self.lost("bad frame");
                    return Ok(false);
                }
            }
        }
    }

    fn on_frame(&mut self, f: Frame<'static>) -> Result<Next, UdsError> {
        match f {
            Frame::Welcome {
                proto,
                n_agents,
                sectors,
                grid,
            } => {
                let bad = |reason: String| Err(UdsError::setup(&self.path, reason));
                if proto != PROTO {
                    return bad(format!(
                        "the world speaks protocol {proto}, this agent {PROTO}"
                    ));
                }
                if n_agents as usize != self.n_agents {
                    return bad(format!(
                        "the run was created for {n_agents} agents, this agent for {}",
                        self.n_agents
                    ));
                }
                let s = sectors as usize;
                if s == 0 || s > MAX_SECTORS || (self.sectors != 0 && self.sectors != s) {
                    return bad(format!(
                        "the world has {s} sectors (this agent had {})",
                        self.sectors
                    ));
                }
                self.sectors = s;
                self.grid = grid as usize;
                self.slots.resize_with(s, Slot::default);
            }
            Frame::Params(blob) => {
                self.params = Some(blob.into_owned());
                self.stats.params_received += 1;
            }
            Frame::Fields {
                header,
                vd,
                fhat_rhod,
                pd,
                jd,
            } => {
                // passed on as received: the agent validates (and counts) a bad one
                self.fields = Some(Arc::new(MissionFields {
                    version: header.version,
                    tick: header.tick,
                    x_c: header.x_c,
                    n_live: header.n_live,
                    vd: vd.into_owned(),
                    fhat_rhod: fhat_rhod.into_owned(),
                    pd: pd.into_owned(),
                    jd: jd.into_owned(),
                }));
                self.stats.fields_received += 1;
            }
            Frame::Sector { s, tick, entries } => match self.slots.get_mut(s as usize) {
                Some(slot) => {
                    slot.tick = Some(tick);
                    slot.entries = entries.into_owned();
                }
                None => {
                    self.stats.protocol_errors += 1;
                    tracing::warn!(
                        "uds {}: snapshot of sector {s}, the world has {}; ignored",
                        self.path.display(),
                        self.sectors
                    );
                }
            },
            Frame::Tick(t) => {
                self.newest_tick = Some(t);
                self.stats.ticks_received += 1;
            }
            other => {
                self.stats.protocol_errors += 1;
                tracing::warn!(
                    "{}; dropping the connection",
                    UdsError::protocol(
                        &self.path,
                        "the world",
                        format!("sent {}, a frame only agents send", other.kind())
                    )
                );
                self.lost("protocol error");
                return Ok(Next::Drop);
            }
        }
        Ok(Next::Keep)
    }

    /// Reads and handles frames until `done` or `deadline`, blocking in `poll` between reads
    /// (or sleeping until the next reconnect attempt while there is no connection). `true` if
    /// `done` (checked after reading what the socket holds).
    fn pump_until(
        &mut self,
        deadline: Instant,
        done: impl Fn(&Self) -> bool,
    ) -> Result<bool, UdsError> {
        // Nothing to wait for yet and time to wait: `poll` first, read when it says so (one
        // read that would only say EAGAIN saved per tick). Otherwise read what is there first:
        // the caller wants the newest.
        let mut read = done(self) || Instant::now() >= deadline;
        loop {
            self.reconnect_if_due();
            if read {
                self.drain()?;
            }
            read = true;
            if done(self) {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            let waited = self
                .stream
                .as_ref()
                .map(|s| wait_fd(s, PollFlags::POLLIN, deadline - now));
            match waited {
                Some(Ok(true)) => self.stats.wakeups += 1,
                Some(Ok(false)) => self.stats.timeouts += 1,
                Some(Err(e)) => self.lost(&format!("poll: {e}")),
                None => {
                    let next = self.last_attempt + RECONNECT_EVERY;
                    std::thread::sleep(next.min(deadline).saturating_duration_since(now));
                }
            }
        }
    }
}

/// Blocks until `fd` is ready for `events` or `timeout` passed (rounded up to whole ms, so a
/// wait never returns early and turns into a spin); `false` on timeout or a signal.
fn wait_fd(fd: &UnixStream, events: PollFlags, timeout: Duration) -> io::Result<bool> {
    let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
    let t = PollTimeout::try_from(ms).map_err(|e| io::Error::other(format!("{e:?}")))?;
    let mut fds = [PollFd::new(fd.as_fd(), events)];
    match poll(&mut fds, t) {
        Ok(n) => Ok(n > 0),
        // SIGSTOP/SIGCONT of this process (a straggler fault): a spurious wake-up
        Err(nix::errno::Errno::EINTR) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

impl UdsAgent {
    /// Checks the requested sectors (an index past the last one is an error once the
    /// Welcome named the count), asks for any not subscribed yet, and counts each one without
    /// a snapshot of the newest tick in [`UdsLinkStats::missing_sectors`]. Returns that tick.
    fn check_sectors(&mut self, sectors: &[usize]) -> Result<Option<u64>, UdsError> {
        let newest = self.newest_tick.map(|t| t.tick);
        for &s in sectors {
            if s >= self.slots.len() {
                if self.sectors == 0 {
                    // no Welcome yet: nothing can be there
                    self.stats.missing_sectors += 1;
                    continue;
                }
                return Err(UdsError::setup(
                    &self.path,
                    format!("sector index {s} out of range 0..{}", self.sectors),
                ));
            }
            if self.subscribed.is_none_or(|m| m >> s & 1 == 0) {
                self.extra |= 1u64 << s;
            }
            if self.current(s, newest).is_none() {
                self.stats.missing_sectors += 1;
            }
        }
        Ok(newest)
    }

    /// Sector `s`'s snapshot if it is of tick `newest`.
    fn current(&self, s: usize, newest: Option<u64>) -> Option<&[SectorEntry]> {
        self.slots
            .get(s)
            .filter(|sl| sl.tick.is_some() && sl.tick == newest)
            .map(|sl| &sl.entries[..])
    }
}

impl AgentLink for UdsAgent {
    type Error = UdsError;

    /// Blocks (in `poll`) until a tick newer than `after` arrived or `timeout` passed; first
    /// reads everything the socket holds, so the tick returned is the newest received.
    fn wait_tick(
        &mut self,
        after: Option<u64>,
        timeout: Duration,
    ) -> Result<Option<Tick>, UdsError> {
        let newer = |l: &Self| {
            l.newest_tick
                .is_some_and(|t| after.is_none_or(|a| t.tick > a))
        };
        if self.pump_until(Instant::now() + timeout, newer)? {
            Ok(self.newest_tick)
        } else {
            Ok(None)
        }
    }

    /// The newest fields received since the last call, whatever their version: each sample is
    /// handed out once (as on iceoryx2), so a bad one is validated and counted once.
    fn read_fields(&mut self, _have: Option<u64>) -> Result<Option<Arc<MissionFields>>, UdsError> {
        Ok(self.fields.take())
    }

    /// Appends each requested sector's snapshot if it is of the newest tick; otherwise nothing
    /// for it, counted in [`UdsLinkStats::missing_sectors`].
    fn read_sectors(
        &mut self,
        sectors: &[usize],
        out: &mut Vec<SectorEntry>,
    ) -> Result<(), UdsError> {
        let newest = self.check_sectors(sectors)?;
        let me = &*self;
        seam::append_sectors(sectors, out, |s| me.current(s, newest));
        Ok(())
    }

    /// [`AgentLink::read_sectors`]' entries, lent from the received snapshot when one sector
    /// is wanted (no copy), copied into `scratch` otherwise.
    fn sector_view<'a>(
        &'a mut self,
        sectors: &[usize],
        scratch: &'a mut Vec<SectorEntry>,
    ) -> Result<&'a [SectorEntry], UdsError> {
        let newest = self.check_sectors(sectors)?;
        let me = &*self;
        Ok(seam::lend_sectors(sectors, scratch, |s| {
            me.current(s, newest)
        }))
    }

    /// Sends the subscription (when it changed) and the state in one write. Without a
    /// connection the state is kept for the next reconnect, and `Ok`: the agent holds.
    fn publish_state(&mut self, state: &AgentState) -> Result<(), UdsError> {
        self.last_state = Some(*state);
        if self.reconnect_if_due() || self.stream.is_none() {
            return Ok(());
        }
        self.wbuf.clear();
        self.encode_state(state)?;
        if let Err(e) = self.send_wbuf() {
            self.lost(&format!("writing the state: {e}"));
        }
        Ok(())
    }

    /// A parameter blob received since the last call (a resumed coordinator resends it).
    fn missing_sectors(&self) -> u64 {
        self.stats.missing_sectors
    }

    fn read_params(&mut self) -> Result<Option<Vec<u8>>, UdsError> {
        Ok(self.params.take())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn link(sectors: usize) -> UdsAgent {
        UdsAgent {
            path: PathBuf::from("/nonexistent/world.sock"),
            id: 0,
            n_agents: 1,
            joining: false,
            stream: None,
            connected_once: false,
            rbuf: FrameBuf::new(),
            wbuf: Vec::new(),
            sectors,
            grid: 16,
            slots: (0..sectors).map(|_| Slot::default()).collect(),
            newest_tick: None,
            fields: None,
            params: None,
            subscribed: None,
            extra: 0,
            last_state: None,
            last_attempt: Instant::now(),
            stats: UdsLinkStats::default(),
        }
    }

    #[test]
    fn the_subscription_covers_the_sensing_arc() {
        use ringswarm_model::sectors::Sectors;
        let r = 0.1 * PI + 0.4;
        let sec = Sectors::with_count(Sectors::most_for_radius(r));
        let l = link(sec.count());
        let mut touched = Vec::new();
        for i in 0..1000 {
            let x = -PI + TAU * i as f64 / 1000.0;
            let m = l.mask_for(x);
            assert_eq!(m.count_ones(), 3);
            sec.touched(x, r, &mut touched);
            for s in &touched {
                assert_eq!(m >> s & 1, 1, "x={x} sector {s}");
            }
        }
        assert_eq!(l.mask_for(f64::NAN), (1 << sec.count()) - 1);
        assert_eq!(link(3).mask_for(0.0), 0b111);
        assert_eq!(link(64).mask_for(f64::NAN), u64::MAX);
    }

    #[test]
    fn a_missing_world_is_a_timeout_naming_the_socket() {
        let t0 = Instant::now();
        let err = UdsAgent::open(
            Path::new("/nonexistent/ringswarm/world.sock"),
            0,
            1,
            false,
            Duration::from_millis(50),
        )
        .err()
        .expect("no world");
        assert!(t0.elapsed() < Duration::from_secs(2));
        assert!(err.to_string().contains("world.sock"), "{err}");
    }
}
