//! What a latency row is made of: the axes (transport, wait, payload, placement, load), the
//! clock both peers read, the data each message carries, and the code path each row runs.
//!
//! The clock is `CLOCK_MONOTONIC`: it is system-wide, so a timestamp taken in the sender can be
//! subtracted from one taken in the receiver, and it is read through the vDSO (tens of ns).
use anyhow::{Context, Result};
use nix::time::{clock_gettime, ClockId};
use ringswarm_proto::msg::{AgentState, FieldsHeader, MissionFields, SectorEntry};
use serde::Serialize;
use std::fmt;

/// Grid size M of the mission fields the runtime publishes (the payload is 4·M values).
pub(crate) const FIELDS_GRID: usize = 512;
/// Sequence number of the message that ends a row (acknowledged, never recorded).
pub const STOP: u64 = u64::MAX;
/// Size of the raw-datagram message: an `AgentState`, so the datagram moves the same bytes as
/// the `state` rows.
pub const RAW_BYTES: usize = std::mem::size_of::<AgentState>();
/// What the futex row writes into its shared page per message: the 8-byte timestamp and the
/// 4-byte futex word.
pub const FUTEX_BYTES: usize = 12;

/// `CLOCK_MONOTONIC` now, in ns.
pub fn mono_ns() -> Result<u64> {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).context("clock_gettime(CLOCK_MONOTONIC)")?;
    Ok(t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
}

macro_rules! axis {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $s:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum, Serialize)]
        pub enum $name {
            $($(#[$vm])* #[value(name = $s)] #[serde(rename = $s)] $v),+
        }
        impl $name {
            pub fn as_str(self) -> &'static str {
                match self { $($name::$v => $s),+ }
            }
            pub fn all() -> Vec<Self> {
                vec![$($name::$v),+]
            }
        }
        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

axis!(
    /// What carries the message from one process to the other.
    Transport {
        /// The runtime's iceoryx2 link: `IoxWorld` and `IoxAgent`.
        Iceoryx2 = "iceoryx2",
        /// The runtime's Unix-socket link: `UdsWorld` (tokio) and `UdsAgent`.
        Uds = "uds",
        /// A blocking round trip on a Unix datagram socket (`send` → `recv`) of a state-sized
        /// message: a kernel wake-up plus a copy through the socket.
        RawDatagram = "raw-datagram",
        /// A futex wake-up: a store into a page both processes map, `FUTEX_WAKE` →
        /// `FUTEX_WAIT` returns. The cheapest blocking wake-up between two processes.
        Futex = "futex",
    }
);

axis!(
    /// How the receiver waits for the message.
    Wait {
        /// Sleeps in the kernel until woken (the runtime's way).
        Blocking = "blocking",
        /// Calls the same link functions with a zero timeout in a loop: burns a core, no
        /// wake-up to pay (never the runtime's way: a reference).
        BusyPoll = "busy-poll",
    }
);

axis!(
    /// The message kinds of the runtime.
    Payload {
        /// One `AgentState` (agent → world).
        State = "state",
        /// A sector snapshot of 100 `SectorEntry` with the u64 tick header.
        Sector100 = "sector-100",
        /// A sector snapshot of 1000 `SectorEntry`.
        Sector1000 = "sector-1000",
        /// The 4·M mission fields (M = 512) with a `FieldsHeader`.
        Fields = "fields",
    }
);

axis!(
    /// Where the two peers run.
    Placement {
        /// Both pinned to the first CPU: a wake-up is a context switch on the same vCPU.
        OneCore = "one-core",
        /// Sender on the first CPU, receiver on the second: a wake-up crosses vCPUs.
        TwoCores = "two-cores",
    }
);

axis!(
    /// What else runs on the machine.
    Load {
        /// Nothing of ours.
        Idle = "idle",
        /// A 100-agent lock-step swarm (`ringswarm run`) beside the peers.
        Swarm = "swarm",
    }
);

/// Role of a peer process: a world and an agent for the runtime's links (iceoryx2, uds), a
/// sender and a receiver for the kernel floors (raw-datagram, futex).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    World,
    Agent,
    Sender,
    Receiver,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::World => "world",
            Role::Agent => "agent",
            Role::Sender => "sender",
            Role::Receiver => "receiver",
        }
    }
}

impl Transport {
    /// Whether the row runs one of the runtime's links (else a kernel floor).
    pub fn is_link(self) -> bool {
        matches!(self, Transport::Iceoryx2 | Transport::Uds)
    }

    /// The row's two processes: the one started first (it creates the services or binds the
    /// socket), the one started second, and which of them ends the row (0 or 1).
    pub fn roles(self) -> ([Role; 2], usize) {
        if self.is_link() {
            ([Role::World, Role::Agent], 0)
        } else {
            ([Role::Receiver, Role::Sender], 1)
        }
    }

    /// Which of [`Transport::roles`] receives the measured message of a `payload` row and
    /// records it: the world for `state`, the agent for the world's messages, the receiver.
    pub fn recorder(self, payload: Payload) -> usize {
        usize::from(self.is_link() && payload != Payload::State)
    }
}

/// The code path a row runs, as `bench.json` and the table state it.
pub fn path(transport: Transport, wait: Wait, payload: Payload) -> String {
    let polled = match wait {
        Wait::Blocking => "",
        Wait::BusyPoll => ", called with a zero timeout in a loop",
    };
    let (world, agent, agent_wait, world_wait) = match transport {
        Transport::Iceoryx2 => (
            "IoxWorld",
            "IoxAgent",
            "wait set + try_wait",
            "wait set + try_wait",
        ),
        Transport::Uds => (
            "UdsWorld",
            "UdsAgent",
            "poll on its socket",
            "tokio reader task → channel",
        ),
        Transport::RawDatagram => {
            return "a blocking round trip on a Unix datagram socket: UnixDatagram send → \
                    blocking recv, answered the same way (a kernel wake-up and a 32-byte copy)"
                .into()
        }
        Transport::Futex => {
            return "a futex wake-up: a store into a page both processes map + FUTEX_WAKE → \
                    FUTEX_WAIT returns, answered the same way (the cheapest blocking wake-up \
                    between two processes)"
                .into()
        }
    };
    match payload {
        Payload::State => format!(
            "{agent}::publish_state → {world}::collect_states ({world_wait}{polled}); \
             answered with {world}::publish_tick"
        ),
        Payload::Sector100 | Payload::Sector1000 => format!(
            "{world}::publish_tick with one sector snapshot → {agent}::wait_tick \
             ({agent_wait}{polled}) + sector_view; answered with {agent}::publish_state"
        ),
        Payload::Fields => format!(
            "{world}::publish_fields + publish_tick → {agent}::wait_tick \
             ({agent_wait}{polled}) + read_fields; answered with {agent}::publish_state"
        ),
    }
}

impl Payload {
    /// Number of `SectorEntry` of a sector payload.
    pub(crate) fn sector_len(self) -> Option<usize> {
        match self {
            Payload::Sector100 => Some(100),
            Payload::Sector1000 => Some(1000),
            Payload::State | Payload::Fields => None,
        }
    }

    /// Bytes the message occupies in shared memory (user header + payload).
    pub fn shm_bytes(self) -> usize {
        match self {
            Payload::State => std::mem::size_of::<AgentState>(),
            Payload::Sector100 | Payload::Sector1000 => {
                8 + self.sector_len().unwrap_or(0) * std::mem::size_of::<SectorEntry>()
            }
            Payload::Fields => {
                std::mem::size_of::<FieldsHeader>() + 4 * FIELDS_GRID * std::mem::size_of::<f64>()
            }
        }
    }
}

/// Plausible values: an agent at `i` on the ring, so no field is trivially zero (bincode's
/// varints would otherwise make the frames unrealistically short).
pub(crate) fn sample_state(i: usize) -> AgentState {
    AgentState {
        id: i as u32,
        flags: 0,
        tick: 0,
        x: -std::f64::consts::PI + 0.001 * i as f64 + 0.123_456_789,
        mass: i as i64,
    }
}

/// The entries of a sector snapshot of `n` agents.
pub(crate) fn sample_entries(n: usize) -> Vec<SectorEntry> {
    (0..n)
        .map(|i| {
            let s = sample_state(i);
            SectorEntry {
                id: s.id,
                flags: s.flags,
                x: s.x,
                mass: s.mass,
                v_world: 0.25 * s.x.sin() + 1e-3,
            }
        })
        .collect()
}

/// The 4·M field values.
pub(crate) fn sample_fields() -> Vec<f64> {
    (0..4 * FIELDS_GRID)
        .map(|i| 0.5 + (i as f64 * 0.01).cos() / 3.0)
        .collect()
}

/// The mission fields the world publishes: [`sample_fields`] as the four arrays behind
/// [`fields_header`]'s scalars (version and tick are set per round).
pub(crate) fn sample_mission_fields() -> MissionFields {
    let v = sample_fields();
    let h = fields_header();
    let m = FIELDS_GRID;
    MissionFields {
        version: 0,
        tick: 0,
        x_c: h.x_c,
        n_live: h.n_live,
        vd: v[..m].to_vec(),
        fhat_rhod: v[m..2 * m].to_vec(),
        pd: v[2 * m..3 * m].to_vec(),
        jd: v[3 * m..].to_vec(),
    }
}

/// The scalars of the fields header the sender publishes (sequence and time are set per
/// round).
pub(crate) fn fields_header() -> FieldsHeader {
    FieldsHeader {
        version: 0,
        tick: 0,
        x_c: -1.0,
        n_live: 100,
        grid: FIELDS_GRID as u32,
    }
}
