//! iceoryx2 plumbing that the coordinator and every agent must agree on (ARCHITECTURE.md, "iceoryx2 services"): one
//! isolated namespace per run, the service names, how each service is sized, the node names,
//! the errors, and the janitor that removes what dead runs left behind. The endpoints over
//! them: the agent's ([`agent::IoxAgent`]), the world's ([`world::IoxWorld`]) and those of
//! the bridge between hosts ([`relay`]: the hub's downlink and stands, a remote bridge's own
//! `ready` listener and notifier).
//!
//! Facts this module is built on (iceoryx2 0.10, measured):
//! - Every shared-memory object of a run starts with the config's `prefix` and every file lives
//!   under its `root_path`, so a per-run prefix and root isolate parallel runs completely.
//! - The root goes on tmpfs (`/dev/shm/iox2rs/<run>/`): iceoryx2 fsyncs its static service
//!   files, which made service creation 5–10× slower on the ext4 `/tmp`.
//! - Even a clean shutdown leaves the `…node.…global_mgmt` segment and empty directories
//!   behind, and a crash leaves everything, so the end of a run and the janitor remove
//!   `/dev/shm/<prefix>*` plus the root. That is only safe once no process of the run lives.
//! - The three dead-node cleanup flags are off: cleanup happens in the coordinator on a
//!   liveness check and in the janitor, never inside agents or the tick loop (upstream races
//!   #1578, #1880 hit concurrent cleanups).
pub mod agent;
pub mod relay;
pub mod services;
pub mod waitset;
pub mod wake;
pub mod world;

pub use services::{EventSpec, PubSubSpec, Services};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeState, NodeView};
use iceoryx2::prelude::{
    ipc, AttributeSet, AttributeSpecifier, AttributeVerifier, CallbackProgression, FileName,
    NodeName, SemanticString, ServiceName, SignalHandlingMode, WaitSet, WaitSetBuilder,
};
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
pub use ringswarm_proto::scenario::Wakeup;
use std::io;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// Where run roots live by default: tmpfs, next to the shared-memory objects.
pub const DEFAULT_BASE: &str = "/dev/shm/iox2rs";
/// Where POSIX shared memory objects appear on Linux (not configurable in iceoryx2).
pub const SHM_DIR: &str = "/dev/shm";
/// Longest run id: keeps root + prefix + iceoryx2's 30-digit socket names inside the 108-byte
/// `sun_path` of the per-listener unix sockets.
pub const MAX_RUN_LEN: usize = 16;
/// File in a run's root naming the pid of the process that owns the run (the launcher).
pub const OWNER_FILE: &str = "owner.pid";
/// A root without an owner file is left alone this long: it may be a run being claimed.
pub const UNCLAIMED_GRACE: Duration = Duration::from_secs(30);
/// Ports and nodes allowed beyond N on every service: a restarted or late agent gets a new
/// node while its dead predecessor is not cleaned yet, and a monitor may attach.
pub const SLACK: usize = 4;
/// Largest mission-parameter blob the `params` service carries.
pub(crate) const MAX_PARAMS: usize = 64 * 1024;
/// Agents per `states/<b>` bucket: the coordinator's `receive()` scans every publisher of a
/// service on each call, so N publishers on one service cost O(N²) per tick; buckets of 32
/// drained only when one of their agents signalled cut that to O(N·32).
pub const STATE_BUCKET_SIZE: usize = 32;
/// Value of the `proto` attribute stamped on the tick service; bump on any protocol change.
pub(crate) const PROTO_VERSION: &str = "ringswarm/1";
/// Name of the coordinator's node.
pub(crate) const COORDINATOR_NODE: &str = "coordinator";

/// The services of a run, as the `what` of [`RunNamespace::service_name`].
pub mod names {
    /// Pub/sub `Tick`, history 1, plus the event service of the same name (world → agents).
    pub const TICK: &str = "tick";
    /// Pub/sub `[f64]` with a `FieldsHeader` user header, history 1.
    pub const FIELDS: &str = "fields";
    /// Pub/sub `[u8]` with a `BlobHeader` user header, history 1: the bincode scenario.
    pub const PARAMS: &str = "params";
    /// Event, agents → world, event id = agent id.
    pub const READY: &str = "ready";

    /// Pub/sub `[SectorEntry]` with a `u64` (tick) user header, history 1.
    pub fn sector(s: usize) -> String {
        format!("sector/{s}")
    }
    /// Pub/sub `AgentState`, one publisher per agent of the bucket.
    pub fn states(bucket: usize) -> String {
        format!("states/{bucket}")
    }
}

/// Keys of the attributes the coordinator stamps on the tick service; agents verify
/// `proto` and `n_agents` on open and read `sectors` and `grid`.
pub(crate) mod attr {
    pub const PROTO: &str = "proto";
    pub(crate) const N_AGENTS: &str = "n_agents";
    pub(crate) const SECTORS: &str = "sectors";
    pub(crate) const GRID: &str = "grid";
    pub(crate) const WAKEUP: &str = "wakeup";
}

/// What the coordinator created a run's services for; stamped as attributes on the tick
/// service so an agent can check N and learn S and M without any other channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunShape {
    pub n_agents: usize,
    pub sectors: usize,
    pub grid: usize,
    /// How the tick and ready wake-ups travel (`runtime.wakeup`); a run created without the
    /// attribute uses the event services (`socket`).
    pub wakeup: Wakeup,
}

impl RunShape {
    /// The attributes the tick service is created with.
    pub(crate) fn specifier(&self) -> Result<AttributeSpecifier, IoxError> {
        let mut spec = AttributeSpecifier::new();
        for (k, v) in [
            (attr::PROTO, PROTO_VERSION.to_string()),
            (attr::N_AGENTS, self.n_agents.to_string()),
            (attr::SECTORS, self.sectors.to_string()),
            (attr::GRID, self.grid.to_string()),
            (attr::WAKEUP, self.wakeup.as_str().to_string()),
        ] {
            spec = spec
                .define(&attr_key(k)?, &attr_value(&v)?)
                .map_err(|e| attr_err(format!("{k}={v}: {e:?}")))?;
        }
        Ok(spec)
    }

    /// What an opener requires: the same protocol and the same N.
    pub fn verifier(n_agents: usize) -> Result<AttributeVerifier, IoxError> {
        let mut ver = AttributeVerifier::new();
        for (k, v) in [
            (attr::PROTO, PROTO_VERSION.to_string()),
            (attr::N_AGENTS, n_agents.to_string()),
        ] {
            ver = ver
                .require(&attr_key(k)?, &attr_value(&v)?)
                .map_err(|e| attr_err(format!("{k}={v}: {e:?}")))?;
        }
        Ok(ver)
    }

    /// Reads the shape back from a service's attributes.
    pub fn from_attributes(set: &AttributeSet) -> Result<Self, IoxError> {
        let get = |k: &str| -> Result<usize, IoxError> {
            let key = attr_key(k)?;
            set.key_value(&key, 0)
                .and_then(|v| v.to_string().parse().ok())
                .ok_or_else(|| attr_err(format!("attribute {k} missing or not a number")))
        };
        let wakeup = match attr_key(attr::WAKEUP)
            .ok()
            .and_then(|k| set.key_value(&k, 0).map(|v| v.to_string()))
        {
            None => Wakeup::Socket,
            Some(v) => v
                .parse()
                .map_err(|e| attr_err(format!("attribute {}={v}: {e}", attr::WAKEUP)))?,
        };
        Ok(Self {
            n_agents: get(attr::N_AGENTS)?,
            sectors: get(attr::SECTORS)?,
            grid: get(attr::GRID)?,
            wakeup,
        })
    }
}

fn attr_err(reason: String) -> IoxError {
    IoxError::OpenService {
        name: format!("ringswarm/{}", names::TICK),
        reason,
    }
}

fn attr_key(k: &str) -> Result<AttributeKey, IoxError> {
    AttributeKey::new(k.as_bytes()).map_err(|e| attr_err(format!("attribute key {k}: {e:?}")))
}

fn attr_value(v: &str) -> Result<AttributeValue, IoxError> {
    AttributeValue::new(v.as_bytes()).map_err(|e| attr_err(format!("attribute value {v}: {e:?}")))
}

/// Number of `states/<b>` services for N agents (1 up to 32 agents: then it is the plain
/// shared service).
pub fn state_buckets(n_agents: usize) -> usize {
    n_agents.div_ceil(STATE_BUCKET_SIZE).max(1)
}

/// The bucket agent `id` publishes its state on.
pub fn state_bucket(id: u32, buckets: usize) -> usize {
    id as usize % buckets.max(1)
}

/// Name of agent `id`'s node; the coordinator maps dead nodes back to agents by it.
pub fn agent_node_name(id: u32) -> String {
    format!("agent-{id}")
}

/// The agent id of a node named by [`agent_node_name`].
pub(crate) fn parse_agent_node_name(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("agent-")?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// Agent ids of a run by node state ([`RunNamespace::agent_liveness`]), each sorted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AgentLiveness {
    pub alive: Vec<u32>,
    pub dead: Vec<u32>,
    /// Dead nodes of any kind (agents, a previous coordinator), cleaned or not.
    pub dead_nodes: usize,
    /// Alive agents that also left a dead node (a new process for the same id: restarted).
    pub restarted: Vec<u32>,
}

impl AgentLiveness {
    pub fn is_alive(&self, id: u32) -> bool {
        self.alive.binary_search(&id).is_ok()
    }
}

/// Everything that can go wrong on the iceoryx2 transport; each variant names the service
/// (or node, or path) involved so a failing run says where.
#[derive(Debug, thiserror::Error)]
pub enum IoxError {
    #[error("run id {run:?}: {reason}")]
    BadRun { run: String, reason: String },
    #[error("node {name}: {reason}")]
    Node { name: String, reason: String },
    #[error("create service {name}: {reason}")]
    CreateService { name: String, reason: String },
    #[error("open service {name}: {reason}")]
    OpenService { name: String, reason: String },
    #[error("service {name}: create {port}: {reason}")]
    Port {
        name: String,
        port: &'static str,
        reason: String,
    },
    #[error("publish on {name}: {reason}")]
    Publish { name: String, reason: String },
    #[error("receive on {name}: {reason}")]
    Receive { name: String, reason: String },
    #[error("wait on {name}: {reason}")]
    Wait { name: String, reason: String },
    /// A bridge's downlink ([`relay::IoxDownlink::params`]) got no parameter blob in time.
    #[error("receive on {name}: no parameters within {waited:?}")]
    NoParams { name: String, waited: Duration },
    /// A bridge's downlink announced itself on `ready` after it left it
    /// ([`relay::IoxDownlink::leave_ready`]).
    #[error("publish on {name}: the hub left `ready` already")]
    LeftReady { name: String },
    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

impl IoxError {
    pub fn create(name: &str, e: impl std::fmt::Display) -> Self {
        IoxError::CreateService {
            name: name.to_string(),
            reason: e.to_string(),
        }
    }
    pub fn open(name: &str, e: impl std::fmt::Display) -> Self {
        IoxError::OpenService {
            name: name.to_string(),
            reason: e.to_string(),
        }
    }
    pub fn port(name: &str, port: &'static str, e: impl std::fmt::Display) -> Self {
        IoxError::Port {
            name: name.to_string(),
            port,
            reason: e.to_string(),
        }
    }
    pub fn publish(name: &str, e: impl std::fmt::Display) -> Self {
        IoxError::Publish {
            name: name.to_string(),
            reason: e.to_string(),
        }
    }
    pub fn receive(name: &str, e: impl std::fmt::Display) -> Self {
        IoxError::Receive {
            name: name.to_string(),
            reason: e.to_string(),
        }
    }
    pub fn wait(name: &str, e: impl std::fmt::Display) -> Self {
        IoxError::Wait {
            name: name.to_string(),
            reason: e.to_string(),
        }
    }
}

/// One run's isolated iceoryx2 namespace: prefix `rs<run>_` for every shared-memory object and
/// file, root `<base>/<run>/` for static configs, node directories and unix sockets.
#[derive(Debug, Clone)]
pub struct RunNamespace {
    run: String,
    base: PathBuf,
    config: Config,
}

impl RunNamespace {
    /// The namespace of `run` (1–16 chars of `[a-z0-9]`) under [`DEFAULT_BASE`].
    pub fn new(run: &str) -> Result<Self, IoxError> {
        Self::with_base(run, Path::new(DEFAULT_BASE))
    }

    /// The namespace of `run` with its root under `base` (tests use a private base so the
    /// janitor they exercise cannot see other runs).
    pub fn with_base(run: &str, base: &Path) -> Result<Self, IoxError> {
        let bad = |reason: &str| IoxError::BadRun {
            run: run.to_string(),
            reason: reason.to_string(),
        };
        validate_run(run).map_err(|r| bad(&r))?;
        if !base.is_absolute() {
            return Err(bad("the namespace base must be an absolute path"));
        }
        let prefix = prefix_of(run);
        let root = format!("{}/", base.join(run).display());
        // Unix socket paths are root + prefix + ~36 chars; sun_path holds 107.
        if root.len() + prefix.len() > 64 {
            return Err(bad(&format!(
                "root {root} is too long for iceoryx2's unix socket names"
            )));
        }
        let mut config = Config::default(); // not global_config(): no config-file lookup
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| bad(&format!("prefix {prefix}: {e:?}")))?;
        let root_path = iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| bad(&format!("root {root}: {e:?}")))?;
        config.global.set_root_path(&root_path);
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config.global.service.cleanup_dead_nodes_on_open = false;
        // Every subscriber preallocates (and touches) this many slots for the connections of
        // departed publishers that still hold unread samples: iceoryx2's default of 128 made
        // it the largest part of an agent's start-up CPU (BENCHMARKS.md, "N = 1000 start-up").
        // A run's publishers are the coordinator's, one per epoch; SLACK restarts are plenty.
        config
            .defaults
            .publish_subscribe
            .subscriber_expired_connection_buffer = SLACK;
        Ok(Self {
            run: run.to_string(),
            base: base.to_path_buf(),
            config,
        })
    }

    /// The default base every run's root lives under ([`DEFAULT_BASE`]): what the janitor
    /// sweeps.
    pub fn base() -> PathBuf {
        PathBuf::from(DEFAULT_BASE)
    }

    pub fn run(&self) -> &str {
        &self.run
    }

    /// The prefix of every shared-memory object and file of this run: `rs<run>_`. The `_`
    /// cannot occur in a run id, so no run's prefix is a prefix of another's.
    pub fn prefix(&self) -> String {
        prefix_of(&self.run)
    }

    /// The run's root directory, `<base>/<run>`.
    pub fn root(&self) -> PathBuf {
        self.base.join(&self.run)
    }

    /// The iceoryx2 config every node of this run must be built with.
    pub fn config(&self) -> Config {
        self.config.clone()
    }

    /// The service name for `what` (see [`names`]). The prefix already isolates runs, so the
    /// name only says what the service is.
    pub fn service_name(&self, what: &str) -> String {
        format!("ringswarm/{what}")
    }

    /// [`RunNamespace::service_name`] as an iceoryx2 name.
    pub fn iox_service_name(&self, what: &str) -> Result<ServiceName, IoxError> {
        let name = self.service_name(what);
        ServiceName::new(&name).map_err(|e| IoxError::CreateService {
            name: name.clone(),
            reason: format!("invalid service name: {e:?}"),
        })
    }

    /// A node of this run: the run's config, and no signal handlers, so SIGTERM keeps its
    /// default action and the launcher's staged stop works.
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, IoxError> {
        let node_err = |reason: String| IoxError::Node {
            name: name.to_string(),
            reason,
        };
        self.ensure_root().map_err(|e| IoxError::Io {
            what: "creating the run root",
            path: self.root(),
            source: e,
        })?;
        let node_name = NodeName::new(name).map_err(|e| node_err(format!("{e:?}")))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| node_err(e.to_string()))
    }

    /// A WaitSet without signal handlers (see [`RunNamespace::node`]).
    pub fn waitset(&self, what: &str) -> Result<WaitSet<ipc::Service>, IoxError> {
        WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IoxError::wait(&self.service_name(what), e))
    }

    /// Marks `pid` as the owner of this run (the janitor removes the run once that process is
    /// gone). Creates the root; the file is written then renamed, so a reader never sees half
    /// a pid.
    pub fn claim(&self, pid: u32) -> io::Result<()> {
        let root = self.root();
        self.ensure_root()?;
        let tmp = root.join(format!("{OWNER_FILE}.{}", std::process::id()));
        std::fs::write(&tmp, format!("{pid}\n"))?;
        std::fs::rename(&tmp, root.join(OWNER_FILE))
    }

    /// Creates the root (and the base). Retried because [`RunNamespace::remove_all`] of
    /// another run may remove the empty base between our `mkdir`s.
    fn ensure_root(&self) -> io::Result<()> {
        let root = self.root();
        let mut tries = 0;
        loop {
            match std::fs::create_dir_all(&root) {
                Err(e) if e.kind() == io::ErrorKind::NotFound && tries < 10 => tries += 1,
                other => return other,
            }
        }
    }

    /// The pid in the run's owner file, if it has a readable one.
    pub fn owner(&self) -> Option<u32> {
        read_owner(&self.root())
    }

    /// Every path this run occupies: `/dev/shm` entries with the prefix, the root and
    /// everything under it. Empty after [`RunNamespace::remove_all`].
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let mut out = shm_entries(&self.prefix());
        let root = self.root();
        if root.symlink_metadata().is_ok() {
            out.push(root.clone());
            walk(&root, &mut out);
        }
        out
    }

    /// Removes every resource of this run (shared memory first, then the root, so an
    /// interrupted removal still leaves the owner file for the janitor), and the base too if
    /// no other run is left in it, so a finished run leaves nothing in /dev/shm. Returns how
    /// many entries were removed. Only call it when no process of the run is alive: live
    /// processes keep their mappings but lose every file they would open next.
    pub fn remove_all(&self) -> io::Result<usize> {
        let mut removed = 0;
        for p in shm_entries(&self.prefix()) {
            match std::fs::remove_file(&p) {
                Ok(()) => removed += 1,
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(e),
            }
        }
        let root = self.root();
        if root.symlink_metadata().is_ok() {
            removed += remove_tree(&root)?;
        }
        // Fails (harmlessly) while other runs live there.
        let _ = std::fs::remove_dir(&self.base);
        Ok(removed)
    }

    /// The agents of this run by node state (ARCHITECTURE.md, "Faults and recovery"): `alive` has a node that is alive (or
    /// cannot be inspected); `dead` has only dead nodes (the process is gone without cleaning
    /// up; a SIGSTOPped process stays alive). A restarted agent has a dead and an alive node: it
    /// is alive. Lists the node directory (milliseconds): call it on a deadline miss.
    pub fn agent_liveness(&self) -> Result<AgentLiveness, IoxError> {
        let mut alive = Vec::new();
        let mut dead = Vec::new();
        let mut dead_nodes = 0;
        Node::<ipc::Service>::list(&self.config, |state| {
            let (list, details) = match &state {
                NodeState::Alive(v) => (&mut alive, v.details().clone()),
                NodeState::Dead(v) => {
                    dead_nodes += 1;
                    (&mut dead, v.details().clone())
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                    return CallbackProgression::Continue
                }
            };
            if let Some(id) = details
                .as_ref()
                .and_then(|d| parse_agent_node_name(d.name().as_str()))
            {
                list.push(id);
            }
            CallbackProgression::Continue
        })
        .map_err(|e| IoxError::Node {
            name: format!("list of run {}", self.run),
            reason: e.to_string(),
        })?;
        alive.sort_unstable();
        alive.dedup();
        dead.sort_unstable();
        dead.dedup();
        let restarted: Vec<u32> = dead
            .iter()
            .copied()
            .filter(|id| alive.binary_search(id).is_ok())
            .collect();
        dead.retain(|id| alive.binary_search(id).is_err());
        Ok(AgentLiveness {
            alive,
            dead,
            dead_nodes,
            restarted,
        })
    }

    /// Removes the resources of every dead node of the run: their ports leave every service,
    /// so the slots can be reused by restarted agents or a restarted coordinator. Returns the
    /// names of the nodes cleaned; one that could not be cleaned is logged and left for the
    /// next call or the janitor.
    pub(crate) fn cleanup_dead_nodes(&self) -> Result<Vec<String>, IoxError> {
        let mut dead = Vec::new();
        Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                dead.push(view);
            }
            CallbackProgression::Continue
        })
        .map_err(|e| IoxError::Node {
            name: format!("list of run {}", self.run),
            reason: e.to_string(),
        })?;
        let mut cleaned = Vec::new();
        for view in dead {
            let name = view
                .details()
                .as_ref()
                .map(|d| d.name().as_str().to_string())
                .unwrap_or_default();
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned.push(name),
                Err(e) => tracing::warn!(node = %name, "dead node not cleaned: {e:?}"),
            }
        }
        Ok(cleaned)
    }

    /// Whether any node of this run is alive (or cannot be inspected, which counts as alive).
    fn any_node_alive(&self) -> bool {
        let mut alive = false;
        let listed = Node::<ipc::Service>::list(&self.config, |state| match state {
            NodeState::Dead(_) | NodeState::Undefined(_) => CallbackProgression::Continue,
            NodeState::Alive(_) | NodeState::Inaccessible(_) => {
                alive = true;
                CallbackProgression::Stop
            }
        });
        // A run whose node directory cannot even be listed has no process that could use it.
        listed.is_ok() && alive
    }
}

/// The janitor: removes every run under `base` whose owner process is gone and none of whose
/// nodes is alive, together with its `/dev/shm` objects, and returns the removed run ids.
/// A run without an owner file is only removed once its root is older than
/// [`UNCLAIMED_GRACE`]. A run that cannot be removed (e.g. another user's) is skipped and not
/// listed; only an unreadable `base` is an error. Meant for launcher start-up and a timer,
/// never the tick loop. A recycled pid makes a dead run look alive; it is then kept, which is
/// the safe mistake.
pub fn sweep_stale(base: &Path) -> io::Result<Vec<String>> {
    let entries = match std::fs::read_dir(base) {
        Ok(rd) => rd,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e),
    };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let Some(run) = entry.file_name().to_str().map(str::to_string) else {
            continue;
        };
        if validate_run(&run).is_err() || !entry.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        let Ok(ns) = RunNamespace::with_base(&run, base) else {
            continue;
        };
        let root = ns.root();
        let owner_gone = match read_owner(&root) {
            Some(pid) => !Path::new(&format!("/proc/{pid}")).exists(),
            None => std::fs::metadata(&root)
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| SystemTime::now().duration_since(t).ok())
                .is_some_and(|age| age >= UNCLAIMED_GRACE),
        };
        if owner_gone && !ns.any_node_alive() && ns.remove_all().is_ok() {
            removed.push(run);
        }
    }
    Ok(removed)
}

fn validate_run(run: &str) -> Result<(), String> {
    if run.is_empty() || run.len() > MAX_RUN_LEN {
        return Err(format!("must be 1..={MAX_RUN_LEN} characters"));
    }
    if !run
        .bytes()
        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit())
    {
        return Err("only [a-z0-9] is allowed".to_string());
    }
    Ok(())
}

fn prefix_of(run: &str) -> String {
    format!("rs{run}_")
}

fn read_owner(root: &Path) -> Option<u32> {
    std::fs::read_to_string(root.join(OWNER_FILE))
        .ok()?
        .trim()
        .parse()
        .ok()
}

fn shm_entries(prefix: &str) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    rd.flatten()
        .filter(|e| {
            e.file_name()
                .to_str()
                .is_some_and(|n| n.starts_with(prefix))
        })
        .map(|e| e.path())
        .collect()
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        out.push(p.clone());
        if is_dir {
            walk(&p, out);
        }
    }
}

/// Removes `path` recursively (without following symlinks), counting the entries removed;
/// entries that vanish meanwhile are not an error.
fn remove_tree(path: &Path) -> io::Result<usize> {
    let meta = match path.symlink_metadata() {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut n = 0;
    let result = if meta.is_dir() {
        match std::fs::read_dir(path) {
            Ok(rd) => {
                for e in rd {
                    n += remove_tree(&e?.path())?;
                }
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(n),
            Err(e) => return Err(e),
        }
        std::fs::remove_dir(path)
    } else {
        std::fs::remove_file(path)
    };
    match result {
        Ok(()) => Ok(n + 1),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(n),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_checked() {
        assert!(RunNamespace::new("abc123").is_ok());
        assert!(RunNamespace::new("").is_err());
        assert!(RunNamespace::new("Abc").is_err());
        assert!(RunNamespace::new("a_b").is_err());
        assert!(RunNamespace::new("a234567890123456").is_ok());
        assert!(RunNamespace::new("a2345678901234567").is_err());
        assert!(RunNamespace::with_base("abc", Path::new("rel")).is_err());
    }

    #[test]
    fn namespace_layout() {
        let ns = RunNamespace::new("t7").expect("ns");
        assert_eq!(ns.prefix(), "rst7_");
        assert_eq!(ns.root(), PathBuf::from("/dev/shm/iox2rs/t7"));
        let c = ns.config();
        assert_eq!(c.global.prefix.as_bytes(), b"rst7_");
        assert!(!c.global.node.cleanup_dead_nodes_on_creation);
        assert!(!c.global.node.cleanup_dead_nodes_on_destruction);
        assert!(!c.global.service.cleanup_dead_nodes_on_open);
        assert_eq!(ns.service_name(names::TICK), "ringswarm/tick");
    }

    #[test]
    fn node_names_round_trip() {
        assert_eq!(parse_agent_node_name(&agent_node_name(17)), Some(17));
        assert_eq!(parse_agent_node_name("agent-"), None);
        assert_eq!(parse_agent_node_name("agent-+1"), None);
        assert_eq!(parse_agent_node_name("coordinator"), None);
    }

    #[test]
    fn buckets() {
        assert_eq!(state_buckets(1), 1);
        assert_eq!(state_buckets(32), 1);
        assert_eq!(state_buckets(33), 2);
        assert_eq!(state_buckets(1000), 32);
        assert_eq!(state_bucket(33, 2), 1);
    }
}
