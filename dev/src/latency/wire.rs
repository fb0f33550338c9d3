//! What a latency row is made of: the axes (transport, wait, payload, placement, load), the
//! clock both peers read, and the messages each transport carries.
//!
//! The clock is `CLOCK_MONOTONIC`: it is system-wide, so a timestamp taken in the sender can be
//! subtracted from one taken in the receiver, and it is read through the vDSO (tens of ns).
use anyhow::{Context, Result};
use nix::time::{clock_gettime, ClockId};
use ringswarm_proto::msg::{AgentState, FieldsHeader, SectorEntry};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Grid size M of the mission fields the runtime publishes (the payload is 4·M values).
pub(crate) const FIELDS_GRID: usize = 512;
/// Sequence number of the message that ends a row (acknowledged, never recorded).
pub const STOP: u64 = u64::MAX;
/// Size of the raw-datagram message: an `AgentState`, so the floor moves the same bytes as
/// the `state` rows.
pub const RAW_BYTES: usize = std::mem::size_of::<AgentState>();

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
        /// iceoryx2 publish-subscribe sample (+ an event notification when blocking).
        Iceoryx2 = "iceoryx2",
        /// A Unix stream socket with length-prefixed bincode frames.
        Uds = "uds",
        /// A blocking `UnixDatagram` ping-pong of a state-sized message: the floor.
        RawDatagram = "raw-datagram",
    }
);

axis!(
    /// How the receiver waits for the message.
    Wait {
        /// Sleeps in the kernel until woken (the runtime's way).
        Blocking = "blocking",
        /// Spins on `receive()`: burns a core, no wake-up to pay.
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

/// Ring role of a peer process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    Sender,
    Receiver,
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

/// An `AgentState` as a uds frame body: the same fields in the same order, so bincode writes
/// what a serde-derived `AgentState` would.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct StateFrame {
    pub id: u32,
    pub flags: u32,
    /// The sequence number of the round.
    pub tick: u64,
    pub x: f64,
    /// The sender's `CLOCK_MONOTONIC` timestamp (ns) in the latency rows.
    pub mass: i64,
}

/// A `SectorEntry` on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct EntryFrame {
    pub id: u32,
    pub flags: u32,
    pub x: f64,
    pub mass: i64,
    pub v_world: f64,
}

/// A sector snapshot on the wire: the tick header (here the timestamp) and the entries (the
/// first entry's `mass` carries the sequence number).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct SectorFrame {
    pub tick: u64,
    pub entries: Vec<EntryFrame>,
}

/// The mission fields on the wire: the `FieldsHeader` scalars (`version` = sequence number,
/// `tick` = timestamp) and the 4·M values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct FieldsFrame {
    pub version: u64,
    pub tick: u64,
    pub x_c: f64,
    pub n_live: u32,
    pub grid: u32,
    pub values: Vec<f64>,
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

pub(crate) fn state_frame(s: &AgentState) -> StateFrame {
    StateFrame {
        id: s.id,
        flags: s.flags,
        tick: s.tick,
        x: s.x,
        mass: s.mass,
    }
}

pub(crate) fn entry_frames(e: &[SectorEntry]) -> Vec<EntryFrame> {
    e.iter()
        .map(|e| EntryFrame {
            id: e.id,
            flags: e.flags,
            x: e.x,
            mass: e.mass,
            v_world: e.v_world,
        })
        .collect()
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
