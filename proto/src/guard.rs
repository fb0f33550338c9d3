//! The orphan guard: an agent or coordinator process must not outlive the launcher that
//! started it (ARCHITECTURE.md: processes, dora-style). Two mechanisms: the kernel's parent-death signal, and a
//! watchdog thread that notices re-parenting (it covers the race where the parent died before
//! `prctl` ran, and parents whose spawning thread is not the main thread).
use std::time::Duration;

/// Environment variable through which the launcher passes its pid.
pub const PARENT_ENV: &str = "RINGSWARM_PARENT_PID";

/// Arms the guard if the process was started by a launcher (`RINGSWARM_PARENT_PID` set):
/// SIGKILL on parent death, and exit(3) within `poll` when re-parented.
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
    if !check() {
        eprintln!("orphan guard: launcher {parent} is gone; exiting");
        std::process::exit(3);
    }
    let spawned = std::thread::Builder::new()
        .name("orphan-guard".into())
        .spawn(move || loop {
            std::thread::sleep(poll);
            if !check() {
                eprintln!("orphan guard: launcher {parent} is gone; exiting");
                std::process::exit(3);
            }
        });
    if let Err(e) = spawned {
        tracing::warn!("orphan guard: cannot start the watchdog thread: {e}");
    }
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
