//! `runtime.wakeup = "shm"`: the lock-step's two wake-ups as futex words in one shared page.
//!
//! iceoryx2's event services notify each listener on its own: the default event concept sends
//! one Unix datagram per listener, so the world's `tick` notify costs N `sendto`, serially, on
//! its own thread. Its shared-memory semaphore concept still posts one semaphore per listener,
//! and its timed wait polls (thousands of `sched_yield`, then sleeps), which the runtime's
//! "block, never spin" rules out. This page replaces both directions with futex words:
//!
//! - **tick** (world → agents): every agent sleeps in `FUTEX_WAIT` on the same word `T`. The
//!   world publishes the tick sample, increments `T` and calls `FUTEX_WAKE(T, all)` once: one
//!   system call wakes all N sleepers. An agent loads `T` *before* it looks at the tick
//!   sample, and `FUTEX_WAIT(T, seen)` returns at once if `T ≠ seen`, so a tick published
//!   between the look and the wait is never slept through.
//! - **ready** (agents → world): each agent increments the counter `R` after publishing its
//!   state. The world, before it sleeps, stores the value `W = R_seen + (answers missing)` it
//!   waits for; the agent whose increment makes `R == W` wakes it (`FUTEX_WAKE(R, 1)`), every
//!   other agent makes no system call. Both sides use sequentially consistent operations
//!   (agent: increment `R`, then load `W`; world: store `W`, then load `R`), so either the
//!   agent sees the new `W` or the world sees the new `R`: an answer cannot be missed. The
//!   counter is only a wake-up; what counts as an answer is still decided by the states the
//!   world drains, and the deadline bounds every wait, so a dead or stopped agent is named as
//!   before (node liveness decides which).
//!
//! The page is a file in the run's root (tmpfs), so the run's cleanup removes it with
//! everything else of the run; a SIGKILLed process leaves nothing the janitor does not remove.
//! It works between processes of one host only: a multi-host run keeps the socket wake-up.
use super::IoxError;
use rustix::thread::futex;
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// The page's file in the run's root.
pub const WAKE_FILE: &str = "wake.page";
const PAGE: usize = 4096;
/// Word offsets, each on its own cache line: the tick word `T`, the ready counter `R`, the
/// value the world waits for `W`, and a magic that marks a finished page.
const TICK: usize = 0;
const READY: usize = 64;
const WANT: usize = 128;
const MAGIC_AT: usize = 192;
const MAGIC: u32 = 0x7273_7731; // "rsw1"

/// One run's wake page, mapped for the holder's lifetime.
pub struct WakePage {
    map: memmap2::MmapMut,
    path: PathBuf,
    _file: File,
}

impl std::fmt::Debug for WakePage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WakePage")
            .field("path", &self.path)
            .finish()
    }
}

fn io_err(what: &'static str, path: &Path, e: std::io::Error) -> IoxError {
    IoxError::Io {
        what,
        path: path.to_path_buf(),
        source: e,
    }
}

impl WakePage {
    /// Creates the page in `root` (the world, before the `ready` service that tells agents the
    /// run exists), or, with `reuse`, maps the one a previous coordinator of the run made (a
    /// resumed world: its agents keep the page they mapped).
    pub fn create(root: &Path, reuse: bool) -> Result<Self, IoxError> {
        let path = root.join(WAKE_FILE);
        if reuse && path.exists() {
            return Self::open(root);
        }
        let tmp = root.join(format!("{WAKE_FILE}.{}", std::process::id()));
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(|e| io_err("creating the wake page", &tmp, e))?;
        file.set_len(PAGE as u64)
            .map_err(|e| io_err("sizing the wake page", &tmp, e))?;
        let page = Self::map(file, path.clone())?;
        page.word(MAGIC_AT).store(MAGIC, Ordering::Release);
        // renamed once sized and marked: an agent never maps a short or unmarked file
        std::fs::rename(&tmp, &path).map_err(|e| io_err("renaming the wake page", &tmp, e))?;
        Ok(page)
    }

    /// Maps the page the world created in `root`.
    pub fn open(root: &Path) -> Result<Self, IoxError> {
        let path = root.join(WAKE_FILE);
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(&path)
            .map_err(|e| io_err("opening the wake page", &path, e))?;
        let len = file
            .metadata()
            .map_err(|e| io_err("reading the wake page's size", &path, e))?
            .len();
        if len < PAGE as u64 {
            return Err(IoxError::open(
                &path.display().to_string(),
                format!("wake page of {len} bytes, expected {PAGE}"),
            ));
        }
        let page = Self::map(file, path.clone())?;
        if page.word(MAGIC_AT).load(Ordering::Acquire) != MAGIC {
            return Err(IoxError::open(
                &path.display().to_string(),
                "not a wake page of this protocol",
            ));
        }
        Ok(page)
    }

    fn map(file: File, path: PathBuf) -> Result<Self, IoxError> {
        // SAFETY: the file is the run's own (in the run's root, created by the world, never
        // truncated while mapped) and every process touches the page only through the atomics
        // of `word`, so another process writing to it is no data race.
        #[allow(unsafe_code)]
        let map = unsafe { memmap2::MmapOptions::new().len(PAGE).map_mut(&file) }
            .map_err(|e| io_err("mapping the wake page", &path, e))?;
        Ok(Self {
            map,
            path,
            _file: file,
        })
    }

    fn word(&self, off: usize) -> &AtomicU32 {
        debug_assert!(off.is_multiple_of(4) && off + 4 <= PAGE);
        // SAFETY: the mapping is page-aligned and PAGE bytes long, `off` is a multiple of 4
        // inside it, and the reference cannot outlive `self`, which holds the mapping. Every
        // access to the page, in every process, is atomic.
        #[allow(unsafe_code)]
        unsafe {
            AtomicU32::from_ptr(self.map.as_ptr().add(off).cast::<u32>().cast_mut())
        }
    }

    fn name(&self) -> String {
        self.path.display().to_string()
    }

    // ---- tick: world → all agents

    /// The tick word now: load it before looking at the tick sample, then wait on this value.
    pub fn tick_seen(&self) -> u32 {
        self.word(TICK).load(Ordering::SeqCst)
    }

    /// Wakes every agent sleeping in [`WakePage::wait_tick`]: one system call for all of them.
    /// Call it after the tick sample is published.
    pub fn wake_all(&self) -> Result<usize, IoxError> {
        let w = self.word(TICK);
        w.fetch_add(1, Ordering::SeqCst);
        futex::wake(w, futex::Flags::empty(), i32::MAX as u32)
            .map_err(|e| IoxError::publish(&self.name(), format!("FUTEX_WAKE: {e}")))
    }

    /// Sleeps until the tick word is no longer `seen` or `timeout` passes; `true` if it
    /// changed. A signal or a spurious wake-up returns `false` as a timeout does: the caller
    /// looks at the sample again either way.
    pub fn wait_tick(&self, seen: u32, timeout: Duration) -> Result<bool, IoxError> {
        wait_word(self.word(TICK), seen, timeout, &self.name())
    }

    // ---- ready: agents → world

    /// An agent's answer: counts it, and wakes the world if it is the one it waits for.
    pub fn answer(&self) -> Result<(), IoxError> {
        let v = self
            .word(READY)
            .fetch_add(1, Ordering::SeqCst)
            .wrapping_add(1);
        if v == self.word(WANT).load(Ordering::SeqCst) {
            self.wake_world()?;
        }
        Ok(())
    }

    /// Counts an answer and wakes the world whatever it waits for (an agent announcing itself
    /// at start-up, so the world refreshes its connections).
    pub fn hello(&self) -> Result<(), IoxError> {
        self.word(READY).fetch_add(1, Ordering::SeqCst);
        self.wake_world()
    }

    fn wake_world(&self) -> Result<(), IoxError> {
        futex::wake(self.word(READY), futex::Flags::empty(), 1)
            .map(|_| ())
            .map_err(|e| IoxError::publish(&self.name(), format!("FUTEX_WAKE: {e}")))
    }

    /// The ready counter now: load it before draining the states.
    pub fn ready_seen(&self) -> u32 {
        self.word(READY).load(Ordering::SeqCst)
    }

    /// Sleeps until `missing` more answers than `seen` were counted or `timeout` passes (the
    /// world, after draining the states counted up to `seen`); `true` if the counter moved.
    pub fn wait_answers(
        &self,
        seen: u32,
        missing: usize,
        timeout: Duration,
    ) -> Result<bool, IoxError> {
        let want = seen.wrapping_add(missing.min(u32::MAX as usize) as u32);
        self.word(WANT).store(want, Ordering::SeqCst);
        let r = self.word(READY);
        if r.load(Ordering::SeqCst) != seen {
            return Ok(true);
        }
        wait_word(r, seen, timeout, &self.name())
    }
}

/// `FUTEX_WAIT(word, seen, timeout)`: `true` if the word is no longer `seen` afterwards.
fn wait_word(word: &AtomicU32, seen: u32, timeout: Duration, name: &str) -> Result<bool, IoxError> {
    let ts = futex::Timespec {
        tv_sec: timeout.as_secs().min(i64::MAX as u64) as _,
        tv_nsec: timeout.subsec_nanos() as _,
    };
    match futex::wait(word, futex::Flags::empty(), seen, Some(&ts)) {
        Ok(())
        | Err(rustix::io::Errno::AGAIN | rustix::io::Errno::INTR | rustix::io::Errno::TIMEDOUT) => {
            Ok(word.load(Ordering::SeqCst) != seen)
        }
        Err(e) => Err(IoxError::wait(name, format!("FUTEX_WAIT: {e}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn root(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rs-wake-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("dir");
        d
    }

    #[test]
    fn a_tick_wakes_a_sleeper_and_a_stale_value_does_not_sleep() {
        let dir = root("tick");
        let world = WakePage::create(&dir, false).expect("create");
        let agent = WakePage::open(&dir).expect("open");
        let seen = agent.tick_seen();
        let t = std::thread::spawn(move || {
            let t0 = Instant::now();
            let woke = agent
                .wait_tick(seen, Duration::from_secs(10))
                .expect("wait");
            (woke, t0.elapsed())
        });
        std::thread::sleep(Duration::from_millis(50));
        world.wake_all().expect("wake");
        let (woke, took) = t.join().expect("join");
        assert!(woke && took < Duration::from_secs(5), "{woke} {took:?}");
        // the word moved on: waiting on the old value returns at once
        let t0 = Instant::now();
        assert!(world
            .wait_tick(seen, Duration::from_secs(10))
            .expect("wait"));
        assert!(t0.elapsed() < Duration::from_secs(1));
        // nothing happens: the wait times out, reporting no change
        let now = world.tick_seen();
        assert!(!world
            .wait_tick(now, Duration::from_millis(20))
            .expect("wait"));
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn the_world_wakes_when_the_last_missing_answer_comes() {
        let dir = root("ready");
        let world = WakePage::create(&dir, false).expect("create");
        let agent = WakePage::open(&dir).expect("open");
        let seen = world.ready_seen();
        let t = std::thread::spawn(move || {
            for _ in 0..3 {
                std::thread::sleep(Duration::from_millis(20));
                agent.answer().expect("answer");
            }
        });
        let t0 = Instant::now();
        let mut moved = false;
        while world.ready_seen().wrapping_sub(seen) < 3 && t0.elapsed() < Duration::from_secs(5) {
            let now = world.ready_seen();
            let missing = 3 - now.wrapping_sub(seen) as usize;
            moved |= world
                .wait_answers(now, missing, Duration::from_secs(5))
                .expect("wait");
        }
        t.join().expect("join");
        assert_eq!(world.ready_seen().wrapping_sub(seen), 3);
        assert!(moved && t0.elapsed() < Duration::from_secs(4));
        // reused by a resumed world, a foreign file refused
        drop(WakePage::create(&dir, true).expect("reuse"));
        std::fs::write(dir.join(WAKE_FILE), vec![0u8; PAGE]).expect("write");
        assert!(WakePage::open(&dir).is_err());
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }
}
