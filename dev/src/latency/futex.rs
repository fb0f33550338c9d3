//! The futex floor of `bench latency`: the cheapest blocking wake-up between two processes.
//!
//! Both peers map one page of a file in the row directory (`MAP_SHARED`). The sender stores
//! its timestamp and the message's sequence number into the page and calls `FUTEX_WAKE` on
//! the sequence word; the receiver sleeps in `FUTEX_WAIT` on that word until it changes, then
//! reads the timestamp. The ack goes back the same way on a second word. No socket, no copy
//! through the kernel: what is left is the system call that wakes the other process and the
//! scheduler switching to it.
use super::peer::{retry, Got, PeerArgs, RecvEnd, SendEnd};
use super::wire::{mono_ns, STOP};
use anyhow::{ensure, Context, Result};
use rustix::thread::futex;
use std::fs::{File, OpenOptions};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The page's file in the row directory.
const PAGE_FILE: &str = "futex.page";
const PAGE: usize = 4096;
/// Byte offsets in the page: the message word and its timestamp, then (on its own cache line)
/// the ack word.
const MSG: usize = 0;
const STAMP: usize = 8;
const ACK: usize = 64;
/// The word value that means "stop"; message `seq` is `seq + 1` (0 is the initial value).
const STOP_WORD: u32 = u32::MAX;

fn word_of(seq: u64) -> Result<u32> {
    if seq == STOP {
        return Ok(STOP_WORD);
    }
    u32::try_from(seq + 1)
        .ok()
        .filter(|w| *w != STOP_WORD)
        .context("too many messages for the futex word")
}

fn seq_of(word: u32) -> u64 {
    if word == STOP_WORD {
        STOP
    } else {
        u64::from(word) - 1
    }
}

/// The shared page, mapped for the peer's lifetime.
struct Page {
    map: memmap2::MmapMut,
    _file: File,
}

impl Page {
    fn map(file: File) -> Result<Self> {
        // SAFETY: the file is the row's own (created in the row directory by the receiver and
        // never truncated while mapped) and both processes access the page only through the
        // atomics below, so the other process writing to it is no data race.
        #[allow(unsafe_code)]
        let map = unsafe { memmap2::MmapOptions::new().len(PAGE).map_mut(&file) }
            .context("mapping the futex page")?;
        Ok(Self { map, _file: file })
    }

    fn u32_at(&self, off: usize) -> &AtomicU32 {
        debug_assert!(off.is_multiple_of(4) && off + 4 <= PAGE);
        // SAFETY: the mapping is page-aligned and PAGE bytes long, `off` is a multiple of 4
        // within it, and the reference cannot outlive `self`, which keeps the mapping. Every
        // access to the page, in both processes, is atomic.
        #[allow(unsafe_code)]
        unsafe {
            AtomicU32::from_ptr(self.map.as_ptr().add(off).cast::<u32>().cast_mut())
        }
    }

    fn u64_at(&self, off: usize) -> &AtomicU64 {
        debug_assert!(off.is_multiple_of(8) && off + 8 <= PAGE);
        // SAFETY: as `u32_at`, with 8-byte alignment.
        #[allow(unsafe_code)]
        unsafe {
            AtomicU64::from_ptr(self.map.as_ptr().add(off).cast::<u64>().cast_mut())
        }
    }
}

/// Sleeps in `FUTEX_WAIT` until `word` is no longer `seen` or `until` passes; returns the new
/// value. A wake-up with the value unchanged (spurious, or a signal) waits again.
fn wait_change(word: &AtomicU32, seen: u32, until: Instant, what: &str) -> Result<u32> {
    loop {
        let v = word.load(Ordering::Acquire);
        if v != seen {
            return Ok(v);
        }
        let now = Instant::now();
        ensure!(now < until, "no {what} within the timeout");
        let left = until - now;
        let ts = futex::Timespec {
            tv_sec: left.as_secs() as _,
            tv_nsec: left.subsec_nanos() as _,
        };
        match futex::wait(word, futex::Flags::empty(), seen, Some(&ts)) {
            Ok(()) => {}
            // the value changed before the call slept, a signal, or the timeout: look again
            Err(
                rustix::io::Errno::AGAIN | rustix::io::Errno::INTR | rustix::io::Errno::TIMEDOUT,
            ) => {}
            Err(e) => return Err(e).context("FUTEX_WAIT"),
        }
    }
}

/// Stores `value` into `word` and wakes the one process sleeping on it.
fn set_and_wake(word: &AtomicU32, value: u32) -> Result<()> {
    word.store(value, Ordering::Release);
    futex::wake(word, futex::Flags::empty(), 1).context("FUTEX_WAKE")?;
    Ok(())
}

pub(crate) struct FutexSend {
    page: Page,
    acked: u32,
    timeout: Duration,
}

impl FutexSend {
    pub(crate) fn open(a: &PeerArgs, timeout: Duration) -> Result<Self> {
        let path = a.dir.join(PAGE_FILE);
        // the receiver creates the page; it is ready once it has its full length
        let file = retry("opening the receiver's futex page", timeout, || {
            let f = OpenOptions::new()
                .read(true)
                .write(true)
                .open(&path)
                .with_context(|| format!("opening {}", path.display()))?;
            let len = f.metadata().context("futex page")?.len();
            ensure!(len as usize >= PAGE, "futex page of {len} bytes");
            Ok(f)
        })?;
        Ok(Self {
            page: Page::map(file)?,
            acked: 0,
            timeout,
        })
    }
}

impl SendEnd for FutexSend {
    fn send(&mut self, seq: u64) -> Result<()> {
        let w = word_of(seq)?;
        let t = mono_ns()?;
        self.page.u64_at(STAMP).store(t, Ordering::Relaxed);
        set_and_wake(self.page.u32_at(MSG), w)
    }

    fn wait_ack(&mut self, seq: u64) -> Result<()> {
        let want = word_of(seq)?;
        let until = Instant::now() + self.timeout;
        let got = wait_change(self.page.u32_at(ACK), self.acked, until, "ack")?;
        ensure!(
            got == want,
            "ack of message {}, expected {seq}",
            seq_of(got)
        );
        self.acked = got;
        Ok(())
    }
}

pub(crate) struct FutexRecv {
    page: Page,
    seen: u32,
    timeout: Duration,
}

impl FutexRecv {
    pub(crate) fn create(a: &PeerArgs, timeout: Duration) -> Result<Self> {
        let path = a.dir.join(PAGE_FILE);
        let tmp = a.dir.join(format!("{PAGE_FILE}.tmp"));
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&tmp)
            .with_context(|| format!("creating {}", tmp.display()))?;
        file.set_len(PAGE as u64).context("sizing the futex page")?;
        // renamed once sized: the sender never maps a short file
        std::fs::rename(&tmp, &path).with_context(|| format!("renaming {}", tmp.display()))?;
        Ok(Self {
            page: Page::map(file)?,
            seen: 0,
            timeout,
        })
    }
}

impl RecvEnd for FutexRecv {
    fn recv(&mut self) -> Result<Got> {
        let until = Instant::now() + self.timeout;
        let w = wait_change(self.page.u32_at(MSG), self.seen, until, "message")?;
        let recv_ns = mono_ns()?;
        self.seen = w;
        Ok(Got {
            seq: seq_of(w),
            sent_ns: self.page.u64_at(STAMP).load(Ordering::Relaxed),
            recv_ns,
        })
    }

    fn ack(&mut self, seq: u64) -> Result<()> {
        set_and_wake(self.page.u32_at(ACK), word_of(seq)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_round_trip_and_never_collide_with_stop_or_the_initial_value() {
        for seq in [0u64, 1, 20_000, u64::from(u32::MAX) - 2] {
            let w = word_of(seq).expect("word");
            assert!(w != 0 && w != STOP_WORD);
            assert_eq!(seq_of(w), seq);
        }
        assert_eq!(word_of(STOP).expect("stop"), STOP_WORD);
        assert_eq!(seq_of(STOP_WORD), STOP);
        assert!(word_of(u64::from(u32::MAX) - 1).is_err());
    }
}
