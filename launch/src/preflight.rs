//! Pre-flight check for `--engine processes`: can this machine host N agent processes right
//! now? Before the launcher spawns anything, [`check`] compares `swarm.agents` with what the
//! machine allows and refuses with [`ScenarioError::OutOfRange`] on `swarm.agents` (exit code
//! 2, nothing started), whose `allowed` names the binding limit and the per-agent cost behind
//! it, e.g. `1..=2463 on this machine (open-file limit 20000 for the coordinator, which needs
//! ~8.1 per agent + 66 with 1 sensing sector)`.
//!
//! # The limits
//!
//! Each limit is a need that grows with N (S sectors, M grid points, L = [`sector_links`]`(S)`)
//! against a resource measured now ([`Machine::measure`]); the smallest N that breaks one of
//! them is the answer ([`max_agents_for`]), capped at the schema's own 10000:
//!
//! | limit | resource | need |
//! |---|---|---|
//! | coordinator descriptors | hard `RLIMIT_NOFILE` (the coordinator raises its soft limit to it, `guard::raise_fd_limit`) | (7 + L)·N + 3·⌈N/32⌉ + 3·S + 28 + 32 |
//! | launcher descriptors | the launcher's soft `RLIMIT_NOFILE` (it does not raise it) | 2·N + 12 + 32 |
//! | agent descriptors | the same soft limit, inherited by every agent | 37 + 5·L + 32, for any N |
//! | shared memory | free bytes of the `/dev/shm` tmpfs (it also holds the run roots) | (33914 + 4383·L)·N + 3·32·M + 3·32·S·N + 128 KiB |
//! | shared-memory files | free inodes of the same tmpfs | (25 + 3·L)·N + 64 |
//! | tasks | min(pid_max, threads-max, `RLIMIT_NPROC`, cgroup `pids.max`) minus the tasks that exist now | 2·N + 3 + 32 |
//! | memory | `MemAvailable` (and cgroup `memory.max` − usage) | 3.3 MB·N + 64 MiB |
//!
//! The `+ 32` are headroom for descriptors and threads opened transiently (config files,
//! `/proc` reads, tokio's blocking pool).
//!
//! With `runtime.transport = "uds"` (Unix sockets) nothing lives in shared memory and the
//! coordinator holds one socket per agent, so the limits are (measured at N = 100, see the
//! `UDS_*` constants): coordinator descriptors N + 12 + 32 against the hard limit; the launcher's
//! as above; agent descriptors 6 + 32; tasks 2·N + 5 + 32; memory 1.5 MB·N + 64 MiB.
//!
//! # Where the costs come from
//!
//! Measured on a 2-core machine (iceoryx2 0.10, release binaries) by sampling every 10–20 ms `/proc/<pid>/fd` of the
//! coordinator and the launcher, `/proc/<pid>/task`, `statvfs` of `/dev/shm` and
//! `/proc/meminfo` during `ringswarm run --agents N --set plant.t_final=0.05 --quiet` (and
//! `t_final` 0.3–3 for the sector cases):
//!
//! - coordinator peak descriptors, S = 1: 437 at N = 50, 1652 at N = 200, 3270 at N = 400, i.e.
//!   8·N + 3·⌈N/32⌉ + 31 exactly. Per agent: one `.connection` file per publisher–subscriber
//!   pair with that agent (4 + L, so 5 at S = 1), the `.data` segment of its state
//!   publisher, one `.event_mgmt` and one unix socket (event notification); per `states/<b>`
//!   bucket and per sector service 3 (`.dynamic`, `.port_tag`, `.data`). S = 2 and S = 3 add
//!   exactly 1 and 2 per agent (1856, 2060 at N = 200). The peak is
//!   reached after the lazy connection set-up of the first ticks and held to the end; the
//!   `resources.coordinator_fds` of `summary.json` is sampled at start and is lower.
//!   (An earlier build needed ~2.1 per agent; the costs follow the services, re-measure when
//!   they change.)
//! - sector subscribers per agent (L): exactly S for S ≤ 3 (an agent subscribes to its sector
//!   and both neighbours); S = 8 (`control.delta = 0.1pi`): 4.0 with the default target, 7.0 of
//!   8 with a target rotating at ω = 3 (a subscriber lives 1000 ticks after its last use, so a
//!   moving agent holds every sector it crossed in that window); S = 64: 14.6–16.5.
//! - launcher descriptors: 111, 412, 812 at N = 50, 200, 400: a stdout pipe and a pidfd per
//!   agent, 2·N + 12. Agent descriptors: 42 at S = 1, 52 at S = 3: 37 + 5·L.
//! - tasks: 2·N + 3 (two threads per agent: main and the orphan guard; coordinator 2,
//!   launcher 1), at every N.
//! - `/dev/shm` space charged (statvfs before/during): 3.96 MB at N = 100 and 15.46 MB at
//!   N = 400 with S = 1 (38339 B per agent + 124 KiB), 43315 and 47698 B per agent at S = 2, 3
//!   (+4383 B per sector link); inodes 27.1 per agent + 46, +3.0 per link. The segments'
//!   apparent sizes are far larger (`du -sb`: 28 MB at N = 400, and quadratic, the sector
//!   segment holds 2(N + 4) + 2 chunks of N entries) but tmpfs only charges touched pages:
//!   a moving target at M = 65536 touched 2 chunks of the 2 MiB fields segment (+4.16 MB), so
//!   the touched data segments are counted as 3 chunks each of fields and sector snapshots.
//! - memory: an agent's `Private_Dirty` is 3008 kB (`smaps_rollup`), `MemAvailable` dropped
//!   by 0.30 GB at N = 100 and 1.08–1.13 GB at N = 400: 3.3 MB per agent (with page tables and
//!   kernel stacks) + 64 MiB for the coordinator and the launcher.
//!
//! Checked against the real failures, by lowering one process's limit with `prlimit --pid`
//! during a run: the coordinator at 1000 descriptors ran N = 119 and failed at N = 120
//! (`NodeListFailure`), where the need above without headroom is 995 and 1003; the launcher at
//! a soft limit of 1024 ran N = 500 and failed at N = 506 spawning agent 505 (EMFILE), where
//! 2·N + 12 = 1024 (a spawn briefly holds 2 more). With the headroom the check allows 115 and
//! 490.
use nix::sys::resource::{getrlimit, Resource};
use ringswarm_proto::scenario::{Engine, Scenario, ScenarioError, Transport};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The schema's own cap on `swarm.agents` (validated in `Scenario::validate`): never allow more.
pub const SCHEMA_MAX_AGENTS: usize = 10_000;

/// Descriptors the coordinator holds per agent besides its sector links: 4 connections, the
/// agent's state `.data`, one `.event_mgmt`, one socket (measured 8 per agent at S = 1,
/// 7 + L(1)).
pub(crate) const COORD_FDS_PER_AGENT: u64 = 7;
/// Coordinator descriptors per sector link of an agent (one `.connection`).
pub(crate) const COORD_FDS_PER_LINK: u64 = 1;
/// Coordinator descriptors per `states/<b>` bucket and per sector service (`.dynamic`,
/// `.port_tag`, the publisher's `.data`).
pub(crate) const COORD_FDS_PER_SERVICE: u64 = 3;
/// Coordinator descriptors independent of N and S (measured: 8·N + 3·⌈N/32⌉ + 31 at S = 1).
pub(crate) const COORD_FDS_FIXED: u64 = 28;
/// Descriptors the launcher holds per agent: its stdout pipe and its pidfd.
pub(crate) const LAUNCHER_FDS_PER_AGENT: u64 = 2;
/// Launcher descriptors independent of N (measured 2·N + 12).
pub(crate) const LAUNCHER_FDS_FIXED: u64 = 12;
/// An agent's descriptors without its sector subscribers (measured 42 at S = 1, 52 at S = 3).
pub(crate) const AGENT_FDS_FIXED: u64 = 37;
/// An agent's descriptors per sector subscriber.
pub(crate) const AGENT_FDS_PER_LINK: u64 = 5;
/// Headroom on every descriptor limit for transient opens.
pub(crate) const FD_HEADROOM: u64 = 32;

/// `/dev/shm` bytes charged per agent besides its sector links (measured 38339 B per agent at
/// L = 1, minus one link).
pub(crate) const SHM_BYTES_PER_AGENT: u64 = 33_914;
/// `/dev/shm` bytes per sector link of an agent (S = 1, 2, 3 at N = 200: +4383 B per link).
pub(crate) const SHM_BYTES_PER_LINK: u64 = 4_383;
/// `/dev/shm` bytes independent of N (measured 124 KiB, rounded up).
pub(crate) const SHM_BYTES_FIXED: u64 = 128 * 1024;
/// Chunks of a data segment counted as touched (measured: 2 of the fields segment with a
/// target republished every tick).
pub(crate) const SHM_TOUCHED_CHUNKS: u64 = 3;
/// Bytes per grid point of a fields sample (4 arrays of f64).
pub(crate) const FIELDS_BYTES_PER_POINT: u64 = 32;
/// Bytes per entry of a sector snapshot (`SectorEntry`).
pub(crate) const SECTOR_ENTRY_BYTES: u64 = 32;
/// tmpfs inodes per agent besides its sector links (measured 27.1 per agent at L = 1,
/// rounded).
pub(crate) const SHM_INODES_PER_AGENT: u64 = 25;
/// tmpfs inodes per sector link of an agent.
pub(crate) const SHM_INODES_PER_LINK: u64 = 3;
/// tmpfs inodes independent of N (measured 46).
pub(crate) const SHM_INODES_FIXED: u64 = 64;

/// Tasks (threads: each takes a pid) per agent process: main and the orphan guard.
pub(crate) const TASKS_PER_AGENT: u64 = 2;
/// Tasks of the coordinator (2) and the launcher (1).
pub(crate) const TASKS_FIXED: u64 = 3;
/// Headroom on the task limit.
pub(crate) const TASK_HEADROOM: u64 = 32;

/// Memory per agent process: `Private_Dirty` 3008 kB plus page tables and kernel stacks.
pub(crate) const MEM_BYTES_PER_AGENT: u64 = 3_300_000;
/// Memory of the coordinator and the launcher.
pub(crate) const MEM_BYTES_FIXED: u64 = 64 * 1024 * 1024;

/// uds: the coordinator's descriptors per agent (its connection's socket).
pub(crate) const UDS_COORD_FDS_PER_AGENT: u64 = 1;
/// uds: the coordinator's other descriptors (measured N + 12 at N = 100: stdio, the listener,
/// tokio's epoll and eventfd, the stdin pipe to the launcher).
pub(crate) const UDS_COORD_FDS_FIXED: u64 = 12;
/// uds: an agent's descriptors (measured 6: stdio, its socket, the orphan guard's).
pub(crate) const UDS_AGENT_FDS: u64 = 6;
/// uds: tasks of the coordinator (main, stdin reader, the IO worker, the orphan guard) and
/// the launcher.
pub(crate) const UDS_TASKS_FIXED: u64 = 5;
/// uds: memory per agent process (measured: `MemAvailable` dropped by 1.15 MB per agent at
/// N = 100, `Private_Dirty` 0.9 MB; rounded up for socket buffers of a stopped agent).
pub(crate) const UDS_MEM_BYTES_PER_AGENT: u64 = 1_500_000;

/// Where POSIX shared memory (and every run root) lives.
const SHM_DIR: &str = "/dev/shm";
/// Upper end of the searches, far above any cap, so the binding limit is known even when the
/// schema's cap wins.
const SEARCH_MAX: u64 = 1 << 32;

/// Sector subscribers an agent holds at its peak, L(S) = min(S, 6 + ⌈S/4⌉): every sector up to
/// S = 8 (measured: S for S ≤ 3, 7.0 of 8 with a fast-rotating target), then S/4 + 6
/// (measured 14.6–16.5 at S = 64, where L = 22).
pub fn sector_links(sectors: usize) -> u64 {
    let s = sectors.max(1) as u64;
    s.min(6 + s.div_ceil(4))
}

/// The machine's resources as measured now: the inputs of [`max_agents_for`]. A resource that
/// cannot be measured (no such file, not Linux) counts as unlimited, `u64::MAX`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Machine {
    /// Soft `RLIMIT_NOFILE` of this process: the launcher's, and every agent's.
    pub nofile_soft: u64,
    /// Hard `RLIMIT_NOFILE`: the coordinator's, once it raised its soft limit.
    pub nofile_hard: u64,
    /// Free bytes of the `/dev/shm` tmpfs.
    pub shm_free_bytes: u64,
    /// Free inodes of the `/dev/shm` tmpfs.
    pub shm_free_inodes: u64,
    /// Tasks (threads) that can still be created, under the tightest task limit.
    pub pids_available: u64,
    /// Which task limit that is.
    pub pids_source: &'static str,
    /// `MemAvailable`, or less if a memory cgroup leaves less.
    pub mem_available_bytes: u64,
}

/// What this machine allows for one multi-process run, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Limits {
    /// Largest N the run can have, 0..=[`SCHEMA_MAX_AGENTS`].
    pub max_agents: usize,
    /// The limit that gives `max_agents` and the cost behind it.
    pub binding: String,
    // The inputs:
    pub nofile_hard: u64,
    pub shm_free_bytes: u64,
    pub pids_available: u64,
    pub nofile_soft: u64,
    pub shm_free_inodes: u64,
    pub mem_available_bytes: u64,
    /// M and S the needs were computed for.
    pub grid: usize,
    pub sectors: usize,
}

/// The limits of this machine now for an iceoryx2 run on `grid` points and `sectors` sectors.
pub fn limits(grid: usize, sectors: usize) -> Limits {
    limits_with(&Machine::measure(), grid, sectors)
}

/// [`limits`] for given machine resources.
pub fn limits_with(m: &Machine, grid: usize, sectors: usize) -> Limits {
    limits_with_transport(m, grid, sectors, Transport::Iceoryx2)
}

/// [`limits_with`] for a run on `transport`.
pub(crate) fn limits_with_transport(
    m: &Machine,
    grid: usize,
    sectors: usize,
    transport: Transport,
) -> Limits {
    let (max_agents, binding) = max_agents_for_transport(m, grid, sectors, transport);
    Limits {
        max_agents,
        binding,
        nofile_hard: m.nofile_hard,
        shm_free_bytes: m.shm_free_bytes,
        pids_available: m.pids_available,
        nofile_soft: m.nofile_soft,
        shm_free_inodes: m.shm_free_inodes,
        mem_available_bytes: m.mem_available_bytes,
        grid,
        sectors,
    }
}

/// The grid M and the sector count S a scenario's services are sized for.
pub fn shape(s: &Scenario) -> (usize, usize) {
    (s.runtime.grid, s.sectors().count())
}

/// Fails with `OutOfRange` on `swarm.agents` if the scenario runs as processes and N exceeds
/// what this machine allows now; returns the limits otherwise. The in-process engine starts no
/// process and is never refused.
pub fn check(s: &Scenario) -> Result<Limits, ScenarioError> {
    let (grid, sectors) = shape(s);
    let l = limits_with_transport(&Machine::measure(), grid, sectors, s.runtime.transport);
    verdict(s, l)
}

/// [`check`] against given limits.
pub(crate) fn verdict(s: &Scenario, l: Limits) -> Result<Limits, ScenarioError> {
    let n = s.swarm.agents;
    if s.runtime.engine != Engine::Processes || n <= l.max_agents {
        return Ok(l);
    }
    let allowed = if l.max_agents == 0 {
        format!("none on this machine ({})", l.binding)
    } else {
        format!("1..={} on this machine ({})", l.max_agents, l.binding)
    };
    Err(ScenarioError::OutOfRange {
        key: "swarm.agents".to_string(),
        value: n.to_string(),
        allowed,
    })
}

/// One limit: the largest N whose need fits, and what it is.
struct Bound {
    max: u64,
    why: String,
}

/// Largest n in 0..=SEARCH_MAX with `need(n) <= have` (`need` non-decreasing); 0 if even one
/// agent does not fit.
fn largest(have: u64, need: impl Fn(u64) -> u64) -> u64 {
    let (mut lo, mut hi) = (0u64, SEARCH_MAX);
    if need(1) > have {
        return 0;
    }
    while lo < hi {
        let mid = lo + (hi - lo).div_ceil(2);
        if need(mid) <= have {
            lo = mid;
        } else {
            hi = mid - 1;
        }
    }
    lo
}

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1024.0 * 1024.0))
}

/// Coordinator descriptors for n agents: (7 + L)·n + 3·⌈n/32⌉ + 3·S + 28 + headroom.
fn coordinator_fds(n: u64, sectors: u64, links: u64) -> u64 {
    let buckets = n
        .div_ceil(ringswarm_transport::iox::STATE_BUCKET_SIZE as u64)
        .max(1);
    (COORD_FDS_PER_AGENT + COORD_FDS_PER_LINK * links).saturating_mul(n)
        + COORD_FDS_PER_SERVICE * (buckets + sectors)
        + COORD_FDS_FIXED
        + FD_HEADROOM
}

/// `/dev/shm` bytes for n agents: per agent and link, plus the touched chunks of the fields
/// (4·M f64) and of each sector's snapshots (n entries), plus the fixed part.
fn shm_bytes(n: u64, grid: u64, sectors: u64, links: u64) -> u64 {
    (SHM_BYTES_PER_AGENT + SHM_BYTES_PER_LINK * links)
        .saturating_mul(n)
        .saturating_add(SHM_TOUCHED_CHUNKS * FIELDS_BYTES_PER_POINT * grid)
        .saturating_add((SHM_TOUCHED_CHUNKS * SECTOR_ENTRY_BYTES * sectors).saturating_mul(n))
        .saturating_add(SHM_BYTES_FIXED)
}

/// The largest N this machine allows for a run on `grid` points and `sectors` sectors, and
/// the limit that binds (see the module docs for each need and its measurement). Never more
/// than [`SCHEMA_MAX_AGENTS`]; when that cap is what binds, the text still names the tightest
/// machine limit.
pub fn max_agents_for(m: &Machine, grid: usize, sectors: usize) -> (usize, String) {
    tightest_of(iox_bounds(m, grid, sectors))
}

/// [`max_agents_for`] for a run on `transport`: the iceoryx2 needs, or the Unix-socket ones
/// (no shared memory; one socket per agent in the coordinator, see the module docs).
pub(crate) fn max_agents_for_transport(
    m: &Machine,
    grid: usize,
    sectors: usize,
    transport: Transport,
) -> (usize, String) {
    match transport {
        Transport::Iceoryx2 => max_agents_for(m, grid, sectors),
        Transport::Uds => tightest_of(uds_bounds(m)),
    }
}

/// The launcher's own descriptors: the same over every transport.
fn launcher_bound(m: &Machine) -> Bound {
    let launcher_fixed = LAUNCHER_FDS_FIXED + FD_HEADROOM;
    Bound {
        max: largest(m.nofile_soft, |n| {
            LAUNCHER_FDS_PER_AGENT.saturating_mul(n) + launcher_fixed
        }),
        why: format!(
            "open-file soft limit {} of the launcher, which holds {LAUNCHER_FDS_PER_AGENT} per \
             agent + {launcher_fixed}; `ulimit -n` raises it",
            m.nofile_soft
        ),
    }
}

/// Tasks for `per_agent` threads per agent and `fixed` more.
fn task_bound(m: &Machine, per_agent: u64, fixed: u64) -> Bound {
    let fixed = fixed + TASK_HEADROOM;
    Bound {
        max: largest(m.pids_available, |n| per_agent.saturating_mul(n) + fixed),
        why: format!(
            "{} more tasks allowed by {}, the run needs {per_agent} per agent + {fixed}",
            m.pids_available, m.pids_source
        ),
    }
}

/// Memory for `per_agent` bytes per agent process and `fixed` more.
fn memory_bound(m: &Machine, per_agent: u64, fixed: u64) -> Bound {
    Bound {
        max: largest(m.mem_available_bytes, |n| {
            per_agent.saturating_mul(n).saturating_add(fixed)
        }),
        why: format!(
            "{} of available memory, each agent process needs ~{:.1} MiB, plus {}",
            mib(m.mem_available_bytes),
            per_agent as f64 / (1024.0 * 1024.0),
            mib(fixed)
        ),
    }
}

/// The limits of a Unix-socket run (module docs, "uds").
fn uds_bounds(m: &Machine) -> Vec<Bound> {
    let coord_fixed = UDS_COORD_FDS_FIXED + FD_HEADROOM;
    let agent_need = UDS_AGENT_FDS + FD_HEADROOM;
    vec![
        Bound {
            max: largest(m.nofile_hard, |n| {
                UDS_COORD_FDS_PER_AGENT.saturating_mul(n) + coord_fixed
            }),
            why: format!(
                "open-file limit {} for the uds coordinator, which holds \
                 {UDS_COORD_FDS_PER_AGENT} socket per agent + {coord_fixed}",
                m.nofile_hard
            ),
        },
        launcher_bound(m),
        Bound {
            max: largest(m.nofile_soft, |_| agent_need),
            why: format!(
                "open-file soft limit {} inherited by every agent, which needs {agent_need} on uds",
                m.nofile_soft
            ),
        },
        task_bound(m, TASKS_PER_AGENT, UDS_TASKS_FIXED),
        memory_bound(m, UDS_MEM_BYTES_PER_AGENT, MEM_BYTES_FIXED),
    ]
}

/// The limits of an iceoryx2 run (module docs).
fn iox_bounds(m: &Machine, grid: usize, sectors: usize) -> Vec<Bound> {
    let s = sectors.max(1) as u64;
    let l = sector_links(sectors);
    let grid = grid as u64;
    let plural = if s == 1 { "" } else { "s" };

    let mut bounds = Vec::new();

    let coord_fixed = coordinator_fds(0, s, l); // one bucket: ⌈n/32⌉ ≤ n/32 + 1
    let coord_per = (COORD_FDS_PER_AGENT + COORD_FDS_PER_LINK * l) as f64
        + COORD_FDS_PER_SERVICE as f64 / ringswarm_transport::iox::STATE_BUCKET_SIZE as f64;
    bounds.push(Bound {
        max: largest(m.nofile_hard, |n| coordinator_fds(n, s, l)),
        why: format!(
            "open-file limit {} for the coordinator, which needs ~{coord_per:.1} per agent + \
             {coord_fixed} with {s} sensing sector{plural}",
            m.nofile_hard
        ),
    });

    bounds.push(launcher_bound(m));

    let agent_need = AGENT_FDS_FIXED + AGENT_FDS_PER_LINK * l + FD_HEADROOM;
    bounds.push(Bound {
        max: largest(m.nofile_soft, |_| agent_need),
        why: format!(
            "open-file soft limit {} inherited by every agent, which needs {agent_need} with \
             {s} sensing sector{plural}",
            m.nofile_soft
        ),
    });

    let shm_per =
        SHM_BYTES_PER_AGENT + SHM_BYTES_PER_LINK * l + SHM_TOUCHED_CHUNKS * SECTOR_ENTRY_BYTES * s;
    let shm_fixed = shm_bytes(0, grid, s, l);
    bounds.push(Bound {
        max: largest(m.shm_free_bytes, |n| shm_bytes(n, grid, s, l)),
        why: format!(
            "{} free in {SHM_DIR}, the run needs ~{:.1} KiB per agent + {}",
            mib(m.shm_free_bytes),
            shm_per as f64 / 1024.0,
            mib(shm_fixed)
        ),
    });

    let inodes_per = SHM_INODES_PER_AGENT + SHM_INODES_PER_LINK * l;
    bounds.push(Bound {
        max: largest(m.shm_free_inodes, |n| {
            inodes_per.saturating_mul(n) + SHM_INODES_FIXED
        }),
        why: format!(
            "{} free inodes in {SHM_DIR}, the run needs {inodes_per} files per agent + \
             {SHM_INODES_FIXED}",
            m.shm_free_inodes
        ),
    });

    bounds.push(task_bound(m, TASKS_PER_AGENT, TASKS_FIXED));
    bounds.push(memory_bound(m, MEM_BYTES_PER_AGENT, MEM_BYTES_FIXED));
    bounds
}

/// The smallest of `bounds`, capped at the schema's own maximum.
fn tightest_of(bounds: Vec<Bound>) -> (usize, String) {
    let mut tightest = Bound {
        max: u64::MAX,
        why: String::new(),
    };
    for b in bounds {
        if b.max < tightest.max {
            tightest = b;
        }
    }
    let cap = SCHEMA_MAX_AGENTS as u64;
    if tightest.max >= cap {
        (
            SCHEMA_MAX_AGENTS,
            format!(
                "the scenario schema's cap swarm.agents <= {SCHEMA_MAX_AGENTS}; the tightest \
                 machine limit would allow {}: {}",
                tightest.max, tightest.why
            ),
        )
    } else {
        (tightest.max as usize, tightest.why)
    }
}

impl Machine {
    /// Measures this machine now (see the field docs). Cheap: a few syscalls and one read of
    /// `/proc/<pid>/status` per process.
    pub fn measure() -> Machine {
        let (nofile_soft, nofile_hard) = match getrlimit(Resource::RLIMIT_NOFILE) {
            Ok(l) => l,
            Err(e) => {
                tracing::warn!("preflight: getrlimit(RLIMIT_NOFILE): {e}; not checked");
                (u64::MAX, u64::MAX)
            }
        };
        let (shm_free_bytes, shm_free_inodes) = shm_free(Path::new(SHM_DIR));
        let (pids_available, pids_source) = tasks_available();
        Machine {
            nofile_soft,
            nofile_hard,
            shm_free_bytes,
            shm_free_inodes,
            pids_available,
            pids_source,
            mem_available_bytes: mem_available(),
        }
    }
}

/// Free bytes and inodes of the filesystem at `dir`. A tmpfs mounted without a size (or inode)
/// limit reports 0 blocks (inodes): that is unlimited, not full.
#[allow(clippy::unnecessary_cast)] // fsblkcnt_t and c_ulong are 32 bits on some targets
fn shm_free(dir: &Path) -> (u64, u64) {
    match nix::sys::statvfs::statvfs(dir) {
        Ok(st) => {
            let bytes = if st.blocks() == 0 {
                u64::MAX
            } else {
                (st.blocks_available() as u64).saturating_mul(st.fragment_size() as u64)
            };
            let inodes = if st.files() == 0 {
                u64::MAX
            } else {
                st.files_free() as u64
            };
            (bytes, inodes)
        }
        Err(e) => {
            tracing::warn!("preflight: statvfs({}): {e}; not checked", dir.display());
            (u64::MAX, u64::MAX)
        }
    }
}

fn read_u64(path: impl AsRef<Path>) -> Option<u64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// The value of a `Key:  value ...` line of a `/proc` status-like file (first field).
fn field<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(':'))
        .and_then(|v| v.split_whitespace().next())
}

/// Tasks that can still be created, and which limit says so: pid_max and threads-max minus
/// every task now, the soft `RLIMIT_NPROC` minus the tasks of our real uid (not enforced for
/// root), and each enclosing pids cgroup's `pids.max − pids.current`.
fn tasks_available() -> (u64, &'static str) {
    let my_uid = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| field(&s, "Uid").and_then(|v| v.parse::<u64>().ok()));
    let (mut all, mut mine) = (0u64, 0u64);
    if let Ok(dir) = std::fs::read_dir("/proc") {
        for e in dir.flatten() {
            let name = e.file_name();
            let Some(name) = name.to_str() else { continue };
            if name.is_empty() || !name.bytes().all(|b| b.is_ascii_digit()) {
                continue;
            }
            let Ok(status) = std::fs::read_to_string(e.path().join("status")) else {
                continue; // exited meanwhile
            };
            let threads = field(&status, "Threads")
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(1);
            all += threads;
            if field(&status, "Uid").and_then(|v| v.parse::<u64>().ok()) == my_uid {
                mine += threads;
            }
        }
    }
    let mut best = (u64::MAX, "no task limit");
    let mut consider = |avail: u64, what: &'static str| {
        if avail < best.0 {
            best = (avail, what);
        }
    };
    if let Some(max) = read_u64("/proc/sys/kernel/pid_max") {
        consider(
            max.saturating_sub(all),
            "kernel.pid_max minus the tasks running",
        );
    }
    if let Some(max) = read_u64("/proc/sys/kernel/threads-max") {
        consider(
            max.saturating_sub(all),
            "kernel.threads-max minus the tasks running",
        );
    }
    if my_uid != Some(0) {
        if let Ok((soft, _)) = getrlimit(Resource::RLIMIT_NPROC) {
            if soft != nix::sys::resource::RLIM_INFINITY {
                consider(
                    soft.saturating_sub(mine),
                    "RLIMIT_NPROC minus this user's tasks",
                );
            }
        }
    }
    if let Some(avail) = cgroup_headroom("pids", ("pids.max", "pids.current"), None) {
        consider(avail, "the pids cgroup (pids.max minus pids.current)");
    }
    best
}

/// `MemAvailable` of /proc/meminfo, or the headroom of an enclosing memory cgroup if smaller.
fn mem_available() -> u64 {
    let meminfo = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| field(&s, "MemAvailable").and_then(|v| v.parse::<u64>().ok()))
        .map(|kb| kb.saturating_mul(1024))
        .unwrap_or(u64::MAX);
    let cgroup = cgroup_headroom(
        "memory",
        ("memory.limit_in_bytes", "memory.usage_in_bytes"),
        Some(("memory.max", "memory.current")),
    )
    .unwrap_or(u64::MAX);
    meminfo.min(cgroup)
}

/// The smallest `limit − usage` over this process's cgroup of `controller` and its ancestors,
/// cgroup v1 (`/sys/fs/cgroup/<controller>/<path>`, files `v1`) or v2 (`/sys/fs/cgroup/<path>`,
/// files `v2`, or `v1` if `None`: pids uses the same names). `None` if no level has a limit.
fn cgroup_headroom(controller: &str, v1: (&str, &str), v2: Option<(&str, &str)>) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let mut best: Option<u64> = None;
    for line in text.lines() {
        let mut parts = line.splitn(3, ':');
        let (Some(id), Some(ctrls), Some(path)) = (parts.next(), parts.next(), parts.next()) else {
            continue;
        };
        let (base, files) = if ctrls.split(',').any(|c| c == controller) {
            (PathBuf::from("/sys/fs/cgroup").join(controller), v1)
        } else if id == "0" && ctrls.is_empty() {
            (PathBuf::from("/sys/fs/cgroup"), v2.unwrap_or(v1))
        } else {
            continue;
        };
        let mut dir = base.join(path.trim_start_matches('/'));
        loop {
            if let (Some(limit), Some(usage)) =
                (read_u64(dir.join(files.0)), read_u64(dir.join(files.1)))
            {
                // "max" (v2) does not parse; v1's "unlimited" is a huge number, harmless.
                let h = limit.saturating_sub(usage);
                best = Some(best.map_or(h, |b| b.min(h)));
            }
            if dir == base || !dir.pop() || !dir.starts_with(&base) {
                break;
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A machine where nothing binds before the schema's cap.
    fn roomy() -> Machine {
        Machine {
            nofile_soft: 1 << 30,
            nofile_hard: 1 << 30,
            shm_free_bytes: 1 << 50,
            shm_free_inodes: 1 << 40,
            pids_available: 1 << 30,
            pids_source: "test",
            mem_available_bytes: 1 << 50,
        }
    }

    fn scenario(sets: &[&str]) -> Scenario {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Scenario::from_sources(None, &sets).expect("valid scenario")
    }

    #[test]
    fn this_machine_hosts_at_least_100_agents() {
        let l = limits(512, 1);
        eprintln!("{l:#?}");
        assert!(l.max_agents >= 100, "{l:?}");
        assert!(l.max_agents <= SCHEMA_MAX_AGENTS);
        assert!(!l.binding.is_empty());
        assert_eq!((l.grid, l.sectors), (512, 1));
        let m = Machine::measure();
        assert!(m.nofile_soft <= m.nofile_hard, "{m:?}");
        assert!(m.pids_available > 0 && m.shm_free_bytes > 0, "{m:?}");
    }

    #[test]
    fn sector_links_follow_the_measurements() {
        assert_eq!(
            (1..=9).map(sector_links).collect::<Vec<_>>(),
            [1, 2, 3, 4, 5, 6, 7, 8, 9]
        );
        assert_eq!(sector_links(64), 22);
        assert_eq!(sector_links(0), 1);
    }

    #[test]
    fn coordinator_need_reproduces_the_measured_peaks() {
        // 437, 1652, 3270 at N = 50, 200, 400 (S = 1); 2060 at N = 200, S = 3.
        for (n, s, peak) in [(50, 1, 437), (200, 1, 1652), (400, 1, 3270), (200, 3, 2060)] {
            let need = coordinator_fds(n, s, sector_links(s as usize)) - FD_HEADROOM;
            assert!(need.abs_diff(peak) <= 3, "N={n} S={s}: {need} vs {peak}");
        }
    }

    #[test]
    fn the_coordinator_fd_limit_can_bind() {
        let m = Machine {
            nofile_hard: 1000,
            ..roomy()
        };
        let (max, why) = max_agents_for(&m, 512, 1);
        assert!(why.contains("coordinator") && why.contains("1000"), "{why}");
        // 8.1 per agent + 63: 115 agents (995 descriptors), the largest N that fits.
        assert_eq!(max, 115, "{why}");
        assert!(coordinator_fds(max as u64, 1, 1) <= 1000);
        assert!(coordinator_fds(max as u64 + 1, 1, 1) > 1000);
        // More sectors, fewer agents.
        let (max8, why8) = max_agents_for(&m, 512, 8);
        assert!(max8 < max && why8.contains("8 sensing sectors"), "{why8}");
    }

    #[test]
    fn the_launcher_fd_limit_can_bind() {
        let m = Machine {
            nofile_soft: 1000,
            ..roomy()
        };
        let (max, why) = max_agents_for(&m, 512, 1);
        assert!(why.contains("launcher"), "{why}");
        assert_eq!(max, (1000 - 12 - 32) / 2);
    }

    #[test]
    fn the_agent_fd_limit_can_bind() {
        let m = Machine {
            nofile_soft: 60,
            ..roomy()
        };
        let (max, why) = max_agents_for(&m, 512, 1);
        assert_eq!(max, 0, "{why}");
        assert!(why.contains("every agent"), "{why}");
    }

    #[test]
    fn shared_memory_can_bind() {
        let m = Machine {
            shm_free_bytes: 64 << 20, // a container's default /dev/shm
            ..roomy()
        };
        let (max, why) = max_agents_for(&m, 512, 1);
        assert!(
            why.contains("/dev/shm") && why.contains("64.0 MiB"),
            "{why}"
        );
        assert!((1500..2000).contains(&max), "{max}: {why}");
        assert!(shm_bytes(max as u64, 512, 1, 1) <= 64 << 20);
        assert!(shm_bytes(max as u64 + 1, 512, 1, 1) > 64 << 20);
        // A larger grid takes a little more.
        assert!(max_agents_for(&m, 65536, 1).0 < max);
        let m = Machine {
            shm_free_inodes: 10_000,
            ..roomy()
        };
        let (max, why) = max_agents_for(&m, 512, 1);
        assert!(why.contains("inodes"), "{why}");
        assert_eq!(max, (10_000 - 64) / 28);
    }

    #[test]
    fn tasks_can_bind() {
        let m = Machine {
            pids_available: 500,
            pids_source: "kernel.pid_max minus the tasks running",
            ..roomy()
        };
        let (max, why) = max_agents_for(&m, 512, 1);
        assert_eq!(max, (500 - 35) / 2);
        assert!(why.contains("pid_max") && why.contains("500"), "{why}");
    }

    #[test]
    fn memory_can_bind() {
        let m = Machine {
            mem_available_bytes: 1 << 30,
            ..roomy()
        };
        let (max, why) = max_agents_for(&m, 512, 1);
        assert!(why.contains("memory"), "{why}");
        assert_eq!(
            max as u64,
            ((1u64 << 30) - MEM_BYTES_FIXED) / MEM_BYTES_PER_AGENT
        );
    }

    #[test]
    fn uds_is_not_bound_by_shared_memory_but_by_its_sockets() {
        // a container's 64 MiB /dev/shm caps iceoryx2, not the Unix-socket transport
        let m = Machine {
            shm_free_bytes: 64 << 20,
            shm_free_inodes: 1000,
            ..roomy()
        };
        let (iox, _) = max_agents_for_transport(&m, 512, 1, Transport::Iceoryx2);
        let (uds, why) = max_agents_for_transport(&m, 512, 1, Transport::Uds);
        assert!(iox < 100, "{iox}");
        assert_eq!(uds, SCHEMA_MAX_AGENTS, "{why}");
        let m = Machine {
            nofile_hard: 1000,
            ..roomy()
        };
        let (uds, why) = max_agents_for_transport(&m, 512, 8, Transport::Uds);
        assert!(
            why.contains("uds coordinator") && why.contains("1000"),
            "{why}"
        );
        assert_eq!(uds as u64, 1000 - UDS_COORD_FDS_FIXED - FD_HEADROOM);
        // the same machine allows far fewer on iceoryx2 (~8 descriptors per agent)
        assert!(max_agents_for(&m, 512, 8).0 < uds / 5);
        // and the scenario's transport is what `verdict` is given
        let s = scenario(&["swarm.agents=900", "runtime.transport=uds"]);
        assert!(verdict(&s, limits_with_transport(&m, 512, 8, Transport::Uds)).is_ok());
        assert!(verdict(&s, limits_with(&m, 512, 8)).is_err());
    }

    #[test]
    fn never_more_than_the_schema_cap() {
        let (max, why) = max_agents_for(&roomy(), 512, 1);
        assert_eq!(max, SCHEMA_MAX_AGENTS);
        assert!(
            why.contains("schema") && why.contains("coordinator"),
            "{why}"
        );
    }

    #[test]
    fn verdict_refuses_n_above_the_max_naming_key_and_range() {
        let m = Machine {
            nofile_hard: 1000,
            ..roomy()
        };
        let l = limits_with(&m, 512, 1);
        assert_eq!(l.max_agents, 115);
        let err = verdict(&scenario(&["swarm.agents=116"]), l.clone()).expect_err("refused");
        match &err {
            ScenarioError::OutOfRange {
                key,
                value,
                allowed,
            } => {
                assert_eq!(key, "swarm.agents");
                assert_eq!(value, "116");
                assert!(allowed.starts_with("1..=115 on this machine (open-file limit 1000"));
            }
            other => panic!("{other:?}"),
        }
        assert!(err.to_string().contains("swarm.agents = 116"), "{err}");
        assert_eq!(
            verdict(&scenario(&["swarm.agents=115"]), l.clone()).expect("fits"),
            l
        );
        // The in-process engine starts no process.
        let inproc = scenario(&["swarm.agents=116", "runtime.engine=inprocess"]);
        assert!(verdict(&inproc, l).is_ok());
        // Not even one agent.
        let l0 = limits_with(
            &Machine {
                nofile_soft: 10,
                ..roomy()
            },
            512,
            1,
        );
        let e0 = verdict(&scenario(&["swarm.agents=1"]), l0).expect_err("refused");
        assert!(
            e0.to_string().contains("allowed none on this machine"),
            "{e0}"
        );
    }

    #[test]
    fn check_on_this_machine() {
        let s = scenario(&[]);
        let l = check(&s).expect("the default 100 agents fit");
        assert_eq!((l.grid, l.sectors), shape(&s));
        if l.max_agents < SCHEMA_MAX_AGENTS {
            let over = format!("swarm.agents={}", l.max_agents + 1);
            match check(&scenario(&[&over])) {
                Err(ScenarioError::OutOfRange { key, allowed, .. }) => {
                    assert_eq!(key, "swarm.agents");
                    // Measured again: a few tasks may have come or gone meanwhile.
                    assert!(allowed.starts_with("1..="), "{allowed}");
                    assert!(allowed.contains("on this machine ("), "{allowed}");
                }
                other => panic!("{other:?}"),
            }
        }
    }
}
