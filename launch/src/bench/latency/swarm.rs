//! The `swarm` load: a lock-step swarm (`ringswarm run`) running beside the latency peers,
//! so the rows show what a hop costs while the machine does the runtime's real work.
//!
//! The launcher is started from the bench's own executable, leads its own process group and
//! carries `RINGSWARM_PARENT_PID` (its orphan guard kills it if the bench dies; its agents
//! and coordinator have their own guards against it). It is stopped like a user would stop
//! it, SIGINT (cooperative stop), then SIGKILL on timeout; [`Swarm`]'s `Drop` does the
//! same on every error path, and whatever of its children is still alive afterwards is
//! killed by pid (recorded with its start time, so a recycled pid is never hit).
use anyhow::{bail, Context, Result};
use nix::sys::signal::{kill, killpg, Signal};
use nix::unistd::Pid;
use ringswarm_rt::guard::PARENT_ENV;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Longest wait for the swarm to start ticking.
const START_TIMEOUT: Duration = Duration::from_secs(60);
/// Longest wait for the cooperative stop before SIGKILL.
const STOP_TIMEOUT: Duration = Duration::from_secs(30);
/// Window over which the coordinator must keep waking up to count as ticking.
const WINDOW: Duration = Duration::from_millis(250);
/// Voluntary context switches of the coordinator per window that mean "ticking": it sleeps
/// on the ready event at least once per tick, and a 100-agent lock-step swarm ticks at
/// hundreds of Hz on this machine; start-up (initial states) is at most N wake-ups, once.
const MIN_SWITCHES: u64 = 50;

/// A process of the swarm, identified by pid and start time (field 22 of /proc/pid/stat).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Proc {
    pid: i32,
    start: u64,
}

/// A running background swarm.
pub struct Swarm {
    child: Option<Child>,
    children: Vec<Proc>,
    dir: PathBuf,
    agents: usize,
}

impl Swarm {
    /// Starts `exe run --agents N …` with its output in `dir` (created; the caller removes
    /// it).
    pub fn start(exe: &Path, agents: usize, dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let log = std::fs::File::create(dir.join("swarm.log")).context("swarm log")?;
        let child = Command::new(exe)
            .args(["run", "--agents", &agents.to_string()])
            .args(["--set", "plant.t_final=100000", "--quiet", "--out"])
            .arg(dir.join("out"))
            .env(PARENT_ENV, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .process_group(0)
            .spawn()
            .with_context(|| format!("spawning the swarm ({} run)", exe.display()))?;
        tracing::info!(pid = child.id(), agents, "swarm started");
        Ok(Self {
            child: Some(child),
            children: Vec::new(),
            dir: dir.to_path_buf(),
            agents,
        })
    }

    fn pid(&self) -> Option<i32> {
        self.child.as_ref().map(|c| c.id() as i32)
    }

    /// Blocks until every agent and the coordinator run and the coordinator keeps waking up
    /// (it is ticking), recording them for the clean-up.
    pub(crate) fn wait_ticking(&mut self) -> Result<()> {
        let Some(launcher) = self.pid() else {
            bail!("the swarm was stopped")
        };
        let until = Instant::now() + START_TIMEOUT;
        let mut last: Option<u64> = None;
        let mut good = 0;
        loop {
            if let Some(c) = self.child.as_mut() {
                if let Some(st) = c.try_wait().context("polling the swarm")? {
                    bail!(
                        "the swarm exited early ({st}); its log: {}",
                        tail(&self.dir.join("swarm.log"))
                    );
                }
            }
            ensure_before(until, "the swarm to tick", &self.dir)?;
            let kids = children_of(launcher);
            for k in &kids {
                if !self.children.iter().any(|p| p.pid == k.0.pid) {
                    self.children.push(k.0);
                }
            }
            let agents = kids.iter().filter(|k| k.1 == "ringswarm-agent").count();
            let coord = kids.iter().find(|k| k.1.starts_with("ringswarm-coord"));
            match (agents >= self.agents, coord) {
                (true, Some(c)) => {
                    let sw = voluntary_switches(c.0.pid);
                    if let (Some(prev), Some(now)) = (last, sw) {
                        if now.saturating_sub(prev) >= MIN_SWITCHES {
                            good += 1;
                        } else {
                            good = 0;
                        }
                    }
                    last = sw;
                    if good >= 2 {
                        tracing::info!(agents, "swarm ticking");
                        return Ok(());
                    }
                }
                _ => last = None,
            }
            std::thread::sleep(WINDOW);
        }
    }

    /// Stops the swarm: SIGINT, wait, SIGKILL on timeout, then kills any child left.
    pub fn stop(mut self) -> Result<()> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<()> {
        let Some(mut child) = self.child.take() else {
            return Ok(());
        };
        let pg = Pid::from_raw(child.id() as i32);
        // its children not seen yet (the launcher is still alive: no pid was recycled)
        for k in children_of(pg.as_raw()) {
            if !self.children.contains(&k.0) {
                self.children.push(k.0);
            }
        }
        let _ = killpg(pg, Signal::SIGINT);
        let until = Instant::now() + STOP_TIMEOUT;
        let mut status = None;
        while Instant::now() < until {
            if let Some(st) = child.try_wait().context("waiting for the swarm")? {
                status = Some(st);
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let killed = status.is_none();
        if killed {
            tracing::warn!("the swarm did not stop within {STOP_TIMEOUT:?}: SIGKILL");
            let _ = killpg(pg, Signal::SIGKILL);
            child.wait().context("reaping the swarm")?;
        }
        // the orphan guards end the rest within 200 ms; whoever is left gets SIGKILL
        let until = Instant::now() + Duration::from_secs(3);
        while self.children.iter().any(|p| alive(*p)) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(50));
        }
        for p in self.children.iter().filter(|p| alive(**p)) {
            tracing::warn!(pid = p.pid, "swarm process left: SIGKILL");
            let _ = kill(Pid::from_raw(p.pid), Signal::SIGKILL);
        }
        // a killed launcher cannot remove its namespace: the janitor does (it keeps live runs)
        if let Err(e) =
            ringswarm_transport::iox::sweep_stale(&ringswarm_transport::iox::RunNamespace::base())
        {
            tracing::warn!("janitor: {e}");
        }
        if killed {
            bail!("the swarm did not stop within {STOP_TIMEOUT:?} and was killed");
        }
        Ok(())
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        if let Err(e) = self.shutdown() {
            tracing::warn!("stopping the swarm: {e:#}");
        }
    }
}

fn ensure_before(until: Instant, what: &str, dir: &Path) -> Result<()> {
    if Instant::now() >= until {
        bail!(
            "timed out after {START_TIMEOUT:?} waiting for {what}; its log: {}",
            tail(&dir.join("swarm.log"))
        );
    }
    Ok(())
}

/// The last lines of a log, for an error message.
pub fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(8)..].join(" | ")
}

/// (pid, start time) and command name of a /proc/<pid>/stat line.
fn parse_stat(text: &str) -> Option<(Proc, String, i32)> {
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let pid = text[..open].trim().parse().ok()?;
    let comm = text[open + 1..close].to_string();
    let rest: Vec<&str> = text[close + 1..].split_whitespace().collect();
    // rest[0] is field 3 (state): ppid is field 4, start time field 22
    let ppid = rest.get(1)?.parse().ok()?;
    let start = rest.get(19)?.parse().ok()?;
    Some((Proc { pid, start }, comm, ppid))
}

fn stat_of(pid: i32) -> Option<(Proc, String, i32)> {
    parse_stat(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)
}

/// The children of `parent`, with their command names.
fn children_of(parent: i32) -> Vec<(Proc, String)> {
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    rd.flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<i32>().ok())
        .filter_map(stat_of)
        .filter(|(_, _, ppid)| *ppid == parent)
        .map(|(p, comm, _)| (p, comm))
        .collect()
}

/// Whether the process recorded as `p` still exists (a zombie does not count).
fn alive(p: Proc) -> bool {
    let Ok(text) = std::fs::read_to_string(format!("/proc/{}/stat", p.pid)) else {
        return false;
    };
    let zombie = text
        .rfind(')')
        .is_some_and(|c| text[c + 1..].trim_start().starts_with('Z'));
    parse_stat(&text).is_some_and(|(q, _, _)| q == p) && !zombie
}

fn voluntary_switches(pid: i32) -> Option<u64> {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))?
        .trim()
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_lines_parse() {
        let line = "4242 (ringswarm-agent) S 4000 4242 4242 0 -1 4194560 173 0 0 0 1 2 0 0 20 0 2 0 987654 12345 67 18446744073709551615";
        let (p, comm, ppid) = parse_stat(line).expect("parses");
        assert_eq!(p.pid, 4242);
        assert_eq!(comm, "ringswarm-agent");
        assert_eq!(ppid, 4000);
        assert_eq!(p.start, 987654);
        // a name with spaces and parentheses
        let odd = "7 (a (b) c) R 1 7 7 0 -1 0 0 0 0 0 0 0 0 0 20 0 1 0 55 0 0";
        let (p, comm, ppid) = parse_stat(odd).expect("parses");
        assert_eq!((p.pid, comm.as_str(), ppid, p.start), (7, "a (b) c", 1, 55));
    }
}
