//! The closed sets of choices in a scenario (`swarm.scale`, `target.kind`, …), written in
//! kebab-case in TOML, on the command line and in `summary.json`.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

macro_rules! kebab_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident { $( $(#[$vmeta:meta])* $variant:ident => $text:literal ),+ $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
        #[serde(rename_all = "kebab-case")]
        pub enum $name {
            $( $(#[$vmeta])* $variant ),+
        }

        impl $name {
            /// Every variant, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The kebab-case name used in TOML and on the command line.
            pub fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($text => Ok($name::$variant),)+
                    _ => Err(format!(
                        "unknown value `{}`, expected one of: {}",
                        s,
                        [$($text),+].join(", ")
                    )),
                }
            }
        }
    };
}

kebab_enum! {
    /// Interaction scale `w` (§1).
    pub enum Scale {
        /// w = 1, ∫ρ = N (the paper's notation).
        Count => "count",
        /// w = 1/N, ∫ρ = 1.
        MeanField => "mean-field",
    }
}

kebab_enum! {
    /// Shape of the desired density ρ^d (§1); every kind integrates to w·N_live.
    pub enum TargetKind {
        /// ρ^d = w·N·vonMises(x; μ, k).
        VonMises => "von-mises",
        /// ρ^d = w·N·Σ_m c_m vonMises(x; μ_m, k_m), c_m = weight_m / Σ weight.
        MultiVonMises => "multi-von-mises",
        /// ρ^d = w·N/(2π).
        Uniform => "uniform",
        /// ρ^d(x, t) = w·N·vonMises(x; μ + ω t, k), rotating at ω.
        Moving => "moving",
    }
}

kebab_enum! {
    /// Which control law computes u_i (§2).
    pub enum ControllerKind {
        /// The per-agent law of §2, from sensing within r_s plus the mission broadcast.
        Local => "local",
        /// The paper's centralised recipe on the grid (reference; in-process only).
        PaperGrid => "paper-grid",
    }
}

kebab_enum! {
    /// How each agent gets its mass coordinate P(x_i) (§4).
    pub enum MassCoordinate {
        /// Distributed relay between sensed neighbours (default, local).
        Relay => "relay",
        /// Exact counts published by the coordinator (non-local ablation).
        Oracle => "oracle",
    }
}

kebab_enum! {
    /// Where cumulative masses start, the cut x_c (§2).
    pub enum CutKind {
        /// The target's density minimum, moving with the target.
        TargetMin => "target-min",
        /// x_c = ±π.
        Fixed => "fixed",
    }
}

kebab_enum! {
    /// How the run is executed (§5).
    pub enum Engine {
        /// One OS process per agent plus a coordinator, on iceoryx2.
        Processes => "processes",
        /// Same agent and coordinator logic in one process, in-memory transport.
        Inprocess => "inprocess",
    }
}

kebab_enum! {
    /// What carries the messages between processes (`--engine processes`).
    pub enum Transport {
        /// iceoryx2 shared memory (zero-copy; the default).
        Iceoryx2 => "iceoryx2",
        /// Unix-domain stream sockets with length-prefixed bincode frames (the baseline).
        Uds => "uds",
    }
}

kebab_enum! {
    /// The agents' dynamics (`plant.model`).
    pub enum PlantModel {
        /// ẋ_i = u_i + world velocity (the paper's).
        Kinematic => "kinematic",
        /// v̇_i = (u_i − v_i)/τ, ẋ_i = v_i + world velocity (`plant.tau`).
        SecondOrder => "second-order",
    }
}

kebab_enum! {
    /// Where the agents start (`swarm.initial`), drawn from `runtime.seed`.
    pub enum InitialKind {
        /// Evenly spaced, x_i = −π + 2π(i + ½)/N (the paper's).
        Even => "even",
        /// Independent and uniform on the ring.
        RandomUniform => "random-uniform",
        /// Even, each moved uniformly within `swarm.jitter` of its slot.
        Jittered => "jittered",
        /// Independent von Mises draws around `swarm.cluster_mu` with `swarm.cluster_k`.
        Clustered => "clustered",
        /// The positions in the CSV file `swarm.file` (read into `swarm.positions`).
        File => "file",
    }
}

kebab_enum! {
    /// How the world (the coordinator process) is scheduled against its agents.
    pub enum WorldSched {
        /// The default time-sharing class (agents below it by `runtime.agent_nice`).
        Normal => "normal",
        /// `SCHED_FIFO`: the world's loop preempts every agent (root or `CAP_SYS_NICE`).
        Fifo => "fifo",
    }
}

kebab_enum! {
    /// How the lock-step's wake-ups travel between the world and its agents over iceoryx2.
    pub enum Wakeup {
        /// iceoryx2 event services: one Unix datagram per listener (the world's `tick` notify
        /// is N `sendto`), waited for in an epoll wait set.
        Socket => "socket",
        /// Futex words in one page of the run's root: one `FUTEX_WAKE` wakes all N agents,
        /// and only the last missing answer wakes the world (one host only).
        Shm => "shm",
    }
}

kebab_enum! {
    /// Timing of agent updates (ARCHITECTURE.md, "Timing").
    pub enum SyncMode {
        /// Barrier per tick; equals the in-process run.
        Lockstep => "lockstep",
        /// Each agent loops on its own timer at `runtime.rate_hz`.
        Free => "free",
    }
}
