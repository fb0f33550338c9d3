//! The orphan guard: an agent or coordinator process must not outlive the launcher that
//! started it (ARCHITECTURE.md, "Processes"). Two mechanisms: the kernel's parent-death
//! signal, and a watchdog thread that notices the launcher's exit (it covers the race where the
//! parent died before `prctl` ran, and parents whose spawning thread is not the main thread).
//!
//! The watchdog blocks on a pidfd of the launcher ([`ParentWatch`]): it wakes once, when the
//! launcher exits, instead of polling `getppid` on a timer. At N = 1000 a 200 ms poll was 5000
//! wake-ups per second, ≈ 4 % of a run's CPU; the timer remains the fallback where `pidfd_open` is refused.
use rustix::event::{poll, PollFd, PollFlags};
use rustix::fd::OwnedFd;
use rustix::process::{pidfd_open, Pid, PidfdFlags};
use std::time::Duration;

/// Environment variable through which the launcher passes its pid.
pub const PARENT_ENV: &str = "RINGSWARM_PARENT_PID";

/// A process this one waits for the exit of, by pidfd (no wake-up until it exits).
#[derive(Debug)]
pub struct ParentWatch {
    fd: OwnedFd,
}

impl ParentWatch {
    /// A watch on process `pid`, or `None` where the kernel refuses a pidfd (then poll).
    ///
    /// The caller must check that `pid` is still its parent *after* this returns: a dead parent
    /// re-parents its children at once, so if `getppid()` is still `pid` then, the pidfd is the
    /// parent's and not a process that reused its pid.
    pub fn new(pid: i32) -> Option<Self> {
        // the pid comes from the environment: only a positive one names a process
        if pid <= 0 {
            return None;
        }
        let pid = Pid::from_raw(pid)?;
        pidfd_open(pid, PidfdFlags::empty())
            .ok()
            .map(|fd| Self { fd })
    }

    /// Blocks until the watched process has exited (a pidfd is readable from then on).
    pub(crate) fn wait_gone(&self) {
        loop {
            let mut fds = [PollFd::new(&self.fd, PollFlags::IN)];
            match poll(&mut fds, None) {
                Ok(n) if n > 0 => return,
                // EINTR, or a wake-up with nothing ready: wait again
                Ok(_) | Err(rustix::io::Errno::INTR) => continue,
                // anything else (EBADF, ENOMEM): a pidfd that cannot be polled says nothing,
                // so hand back and let the caller's check decide
                Err(_) => return,
            }
        }
    }
}

/// Arms the guard if the process was started by a launcher (`RINGSWARM_PARENT_PID` set):
/// SIGKILL on parent death, and exit(3) as soon as the launcher is gone (by pidfd; within
/// `poll` where no pidfd can be had).
pub fn arm(poll: Duration) {
    let Some(parent) = std::env::var(PARENT_ENV)
        .ok()
        .and_then(|v| v.parse::<i32>().ok())
    else {
        return;
    };
    if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL) {
        tracing::warn!("orphan guard: prctl(PR_SET_PDEATHSIG) failed: {e}");
    }
    let check = move || nix::unistd::getppid().as_raw() == parent;
    let gone = move || {
        eprintln!("orphan guard: launcher {parent} is gone; exiting");
        std::process::exit(3);
    };
    // the pidfd before the check (see ParentWatch::new)
    let watch = ParentWatch::new(parent);
    if !check() {
        gone();
    }
    let spawned = std::thread::Builder::new()
        .name("orphan-guard".into())
        .spawn(move || loop {
            // a pidfd wakes once, at the launcher's exit; without one, this polls every `poll`
            // (and a pidfd readable while the parent is still ours, which cannot happen, never
            // makes it spin)
            if let Some(w) = &watch {
                w.wait_gone();
            }
            if !check() {
                gone();
            }
            std::thread::sleep(poll);
        });
    if let Err(e) = spawned {
        tracing::warn!("orphan guard: cannot start the watchdog thread: {e}");
    }
}

/// Arms the guard for a process that has something to save when its launcher vanishes (the
/// coordinator writes its record, an agent leaves its loop and removes its shared memory):
/// once the launcher (`RINGSWARM_PARENT_PID`) is gone, it waits `delay`, calls `on_gone`
/// (which asks the process to stop, e.g. by setting its stop flag) and, should the process
/// still run `grace` later, exits with status 3. No parent-death signal: a SIGKILL would leave
/// nothing a chance to be saved (and the kernel sends it when the *thread* that spawned the
/// process ends, not the launcher). Returns whether a launcher is watched.
pub fn arm_graceful(
    poll: Duration,
    delay: Duration,
    grace: Duration,
    on_gone: impl FnOnce() + Send + 'static,
) -> bool {
    let Some(parent) = std::env::var(PARENT_ENV)
        .ok()
        .and_then(|v| v.parse::<i32>().ok())
    else {
        return false;
    };
    let check = move || nix::unistd::getppid().as_raw() == parent;
    // the pidfd before the check (see ParentWatch::new)
    let watch = ParentWatch::new(parent);
    let spawned = std::thread::Builder::new()
        .name("orphan-guard".into())
        .spawn(move || {
            // a pidfd wakes once, at the launcher's exit; without one (or should it fail),
            // this polls every `poll`
            while check() {
                if let Some(w) = &watch {
                    w.wait_gone();
                }
                if check() {
                    std::thread::sleep(poll);
                }
            }
            tracing::warn!("orphan guard: launcher {parent} is gone; stopping");
            std::thread::sleep(delay);
            on_gone();
            std::thread::sleep(grace);
            eprintln!("orphan guard: still running {grace:?} after the stop request; exiting");
            std::process::exit(3);
        });
    if let Err(e) = spawned {
        tracing::warn!("orphan guard: cannot start the watchdog thread: {e}");
    }
    true
}

/// Raises the soft RLIMIT_NOFILE to the hard limit: the coordinator holds a few descriptors per
/// agent (≈ 5–8 at N = 1000), the default soft limit of 1024 is not enough.
pub fn raise_fd_limit() {
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    match getrlimit(Resource::RLIMIT_NOFILE) {
        Ok((soft, hard)) if soft < hard => {
            if let Err(e) = setrlimit(Resource::RLIMIT_NOFILE, hard, hard) {
                tracing::warn!("cannot raise RLIMIT_NOFILE from {soft} to {hard}: {e}");
            }
        }
        Ok(_) => {}
        Err(e) => tracing::warn!("getrlimit(RLIMIT_NOFILE): {e}"),
    }
}

/// Open descriptors and resident memory (kB) of a process, from /proc.
pub fn resources(pid: u32) -> (usize, u64) {
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.count())
        .unwrap_or(0);
    let rss = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0);
    (fds, rss)
}

/// Logs to stderr at the level in `RINGSWARM_LOG` (default `warn`): the same set-up for the
/// launcher, the coordinator and every agent.
pub fn init_logs() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("RINGSWARM_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    /// The watch sleeps while the process lives and returns once it has exited.
    #[test]
    fn a_watch_returns_when_the_process_exits_and_not_before() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .expect("spawn sleep");
        let watch = ParentWatch::new(child.id() as i32).expect("pidfd_open");
        let (tx, rx) = std::sync::mpsc::channel();
        let waiter = std::thread::spawn(move || {
            watch.wait_gone();
            tx.send(Instant::now()).expect("send");
        });
        assert!(
            rx.recv_timeout(Duration::from_millis(300)).is_err(),
            "the watch returned while the process was alive"
        );
        let killed = Instant::now();
        child.kill().expect("kill");
        let back = rx
            .recv_timeout(Duration::from_secs(5))
            .expect("watch never returned");
        assert!(back >= killed);
        waiter.join().expect("join");
        let _ = child.wait();
    }

    #[test]
    fn no_watch_on_an_impossible_pid() {
        assert!(ParentWatch::new(0).is_none());
        assert!(ParentWatch::new(-5).is_none());
    }
}
