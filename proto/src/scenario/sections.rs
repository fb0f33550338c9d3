//! Parameters of the true and the model interaction kernels, and the sections of a scenario
//! (`[swarm]`, `[plant]`, `[target]`, `[control]`, `[disturbance]`, `[runtime]`, `[network]`),
//! each with its defaults. Angles are read through [`super::angle`], `target.modes` through
//! [`super::modes`]; every struct denies unknown fields so a misspelt key is an error.

use serde::{Deserialize, Serialize};

use super::angle;
use super::enums::{
    ControllerKind, CutKind, Engine, InitialKind, MassCoordinate, PlantModel, Scale, SyncMode,
    TargetKind, Transport, Wakeup, WorldSched,
};
use super::modes;

/// Parameters of the repulsive Morse kernel f(z) = sign(z)[−G e^{−|z|/L} + e^{−|z|}] (§1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct KernelParams {
    /// G: amplitude of the attractive term, in [0, 10].
    pub g: f64,
    /// L: length scale of the attractive term, in (0, 10].
    pub l: f64,
}

impl Default for KernelParams {
    fn default() -> Self {
        KernelParams { g: 0.5, l: 0.5 }
    }
}

/// `control.model_kernel.{g,l}`: the controller's model kernel f̃ as given. A parameter left
/// unset takes the plant's, so f̃ = f unless the scenario says otherwise (the kernel
/// experiments set both): f̃ = Morse(g.unwrap_or(G), l.unwrap_or(L)) with (G, L) =
/// `plant.kernel` ([`ModelKernel::resolve`], [`super::Scenario::model_kernel`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelKernel {
    /// G of f̃, in [0, 10]; `None`: `plant.kernel.g`.
    pub g: Option<f64>,
    /// L of f̃, in (0, 10]; `None`: `plant.kernel.l`.
    pub l: Option<f64>,
}

impl ModelKernel {
    /// Both parameters given.
    pub fn explicit(k: KernelParams) -> Self {
        ModelKernel {
            g: Some(k.g),
            l: Some(k.l),
        }
    }

    /// f̃'s parameters: each one given, else the plant's.
    pub fn resolve(&self, plant: &KernelParams) -> KernelParams {
        KernelParams {
            g: self.g.unwrap_or(plant.g),
            l: self.l.unwrap_or(plant.l),
        }
    }
}

/// `[swarm]`: the agents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Swarm {
    /// `swarm.agents`: N, number of agents at launch, in 1..=10000.
    pub agents: usize,
    /// `swarm.scale`: interaction scale, `count` (w = 1) or `mean-field` (w = 1/N).
    pub scale: Scale,
    /// `swarm.late_join`: how many agents (the highest ids) are started only at
    /// `swarm.late_join_at`, at their slot of the initial layout; in 0..N.
    pub late_join: usize,
    /// `swarm.late_join_at`: scenario time the late agents start, in [0, t_final).
    pub late_join_at: f64,
    /// `swarm.initial`: even | random-uniform | jittered | clustered | file, drawn from
    /// `runtime.seed` (the same swarm in every engine and on every host).
    pub initial: InitialKind,
    /// `swarm.jitter`: for `jittered`, the width of each agent's uniform offset as a fraction
    /// of the even spacing 2π/N, in [0, 1] (every agent stays in its own slot).
    pub jitter: f64,
    /// `swarm.cluster_mu`: for `clustered`, the centre μ of the von Mises draws (angle).
    #[serde(deserialize_with = "angle::radians")]
    pub cluster_mu: f64,
    /// `swarm.cluster_k`: for `clustered`, the concentration k, in [0, 700] (0: uniform).
    pub cluster_k: f64,
    /// `swarm.file`: for `file`, a CSV of positions in radians, one agent per line in id order
    /// (a first column `id` and a header line are allowed); relative to the scenario file.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub file: String,
    /// `swarm.positions`: for `file`, the positions read from `swarm.file` (or given inline),
    /// one per agent; the resolved scenario carries them, so every host starts the same swarm.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub positions: Vec<f64>,
}

impl Default for Swarm {
    fn default() -> Self {
        Swarm {
            agents: 100,
            scale: Scale::Count,
            late_join: 0,
            late_join_at: 1.0,
            initial: InitialKind::Even,
            jitter: 0.5,
            cluster_mu: 0.0,
            cluster_k: 2.0,
            file: String::new(),
            positions: Vec::new(),
        }
    }
}

/// `[plant]`: the agents' dynamics ẋ_i = w Σ_{j≠i} f(d_ij) + d(x_i, t) + u_i.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Plant {
    /// `plant.dt`: forward-Euler step dt, in (0, 0.1].
    pub dt: f64,
    /// `plant.t_final`: t_f, simulated duration, in (0, 100000].
    pub t_final: f64,
    /// `plant.kernel.{g,l}`: G, L of the true interaction kernel f.
    pub kernel: KernelParams,
    /// `plant.v_max`: the commanded velocity u_i is saturated to [−v_max, v_max] (rad per time
    /// unit, in (0, 1e6]; unset: no saturation). The world velocity is nature's and is not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v_max: Option<f64>,
    /// `plant.model`: kinematic (ẋ_i = u_i + v_world) | second-order (v̇_i = (u_i − v_i)/τ).
    pub model: PlantModel,
    /// `plant.tau`: τ of the second-order plant, in (0, 100] time units.
    pub tau: f64,
    /// `plant.actuation_noise`: σ_a, Euler–Maruyama noise x += σ_a √dt ξ per agent and tick,
    /// in [0, 100] (rad per √time unit).
    pub actuation_noise: f64,
    /// `plant.sensing_noise`: σ_s, each perceived neighbour position x_j + σ_s ξ per observer,
    /// observed and tick, in [0, π] rad.
    pub sensing_noise: f64,
}

impl Default for Plant {
    fn default() -> Self {
        Plant {
            dt: 1e-3,
            t_final: 6.0,
            kernel: KernelParams::default(),
            v_max: None,
            model: PlantModel::Kinematic,
            tau: 0.1,
            actuation_noise: 0.0,
            sensing_noise: 0.0,
        }
    }
}

/// `[target]`: the desired density ρ^d (the mission).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetSpec {
    /// `target.kind`: von-mises | multi-von-mises | uniform | moving.
    pub kind: TargetKind,
    /// `target.mu`: μ, centre of the von Mises target (angle, rad); for `moving`, μ at t = 0.
    #[serde(deserialize_with = "angle::radians")]
    pub mu: f64,
    /// `target.k`: k, von Mises concentration, in [0, 700].
    pub k: f64,
    /// `target.modes`: `[[μ_m, k_m, weight_m], …]` for multi-von-mises (μ_m an angle).
    #[serde(deserialize_with = "modes::deserialize")]
    pub modes: Vec<[f64; 3]>,
    /// `target.omega`: ω, angular speed of the `moving` target (rad per time unit), |ω| ≤ 1000.
    #[serde(deserialize_with = "angle::radians")]
    pub omega: f64,
}

impl Default for TargetSpec {
    fn default() -> Self {
        TargetSpec {
            kind: TargetKind::VonMises,
            mu: 0.0,
            k: 4.0,
            modes: Vec::new(),
            omega: 0.5,
        }
    }
}

/// Default of `control.integral_limit`, λ in |I_i| ≤ λ·w·N: above the largest |I_i| of the
/// paper's integral cases (1.13·w·N, count scale, f̃ with G = L = 0.9, at t_f = 6), which
/// therefore run as without anti-windup.
pub const DEFAULT_INTEGRAL_LIMIT: f64 = 2.0;

/// `[control]`: the control law (§2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Control {
    /// `control.kp`: K_p, proportional gain, > 0 with dt·K_p < 2.
    pub kp: f64,
    /// `control.ki`: K_i, integral gain on I_i = ∫ E(x_i) dt, ≥ 0.
    pub ki: f64,
    /// `control.integral_limit`: λ, the anti-windup bound of the local law's integral state,
    /// |I_i| ≤ λ·w·N (N = `swarm.agents`): I_i is integrated with clamping,
    /// I_i ← min(max(I_i + dt·E(x_i), −λwN), λwN). In time units (the largest possible error,
    /// the whole swarm's mass w·N, held for λ), in (0, inf]; inf: no anti-windup.
    pub integral_limit: f64,
    /// `control.delta`: Δ, sensing half-width of the window f̂ = f̃·1{|z| ≤ Δ} (angle), in (0, π].
    #[serde(deserialize_with = "angle::radians")]
    pub delta: f64,
    /// `control.sigma`: σ, KDE bandwidth (κ = 1/σ²), in [0.02, 1] rad.
    pub sigma: f64,
    /// `control.controller`: local (per-agent law) | paper-grid (centralised reference).
    pub controller: ControllerKind,
    /// `control.mass_coordinate`: relay (distributed) | oracle (exact, non-local ablation).
    pub mass_coordinate: MassCoordinate,
    /// `control.sensing_margin`: m in r_s = Δ + m·σ, in [0, 10].
    pub sensing_margin: f64,
    /// `control.cut`: x_c, target-min (the target's minimum) | fixed (±π).
    pub cut: CutKind,
    /// `control.model_kernel.{g,l}`: G, L of the controller's model kernel f̃; each one unset
    /// follows `plant.kernel` (f̃ = f by default).
    pub model_kernel: ModelKernel,
}

impl Default for Control {
    fn default() -> Self {
        Control {
            kp: 10.0,
            ki: 0.0,
            integral_limit: DEFAULT_INTEGRAL_LIMIT,
            delta: std::f64::consts::PI,
            sigma: 0.1,
            controller: ControllerKind::Local,
            mass_coordinate: MassCoordinate::Relay,
            sensing_margin: 4.0,
            cut: CutKind::TargetMin,
            model_kernel: ModelKernel::default(),
        }
    }
}

/// `[disturbance]`: d(x, t) = d̂·step(t − t_on), uniform in x.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbance {
    /// `disturbance.amplitude`: d̂, velocity added to every agent from t_on on (rad per time unit).
    #[serde(deserialize_with = "angle::radians")]
    pub amplitude: f64,
    /// `disturbance.t_on`: t_on, switch-on time of the step, ≥ 0.
    pub t_on: f64,
}

impl Default for Disturbance {
    fn default() -> Self {
        Disturbance {
            amplitude: 0.0,
            t_on: 3.0,
        }
    }
}

/// `[runtime]`: how the run is executed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Runtime {
    /// `runtime.engine`: processes (one OS process per agent) | inprocess.
    pub engine: Engine,
    /// `runtime.sync`: lockstep (barrier per tick) | free (own timers).
    pub sync: SyncMode,
    /// `runtime.transport`: iceoryx2 (shared memory) | uds (Unix sockets, the baseline).
    pub transport: Transport,
    /// `runtime.grid`: M, points of the grid for fields and KL, in [16, 65536].
    pub grid: usize,
    /// `runtime.rate_hz`: r, agent loop rate in `free` sync, in (0, 100000] Hz.
    pub rate_hz: f64,
    /// `runtime.seed`: seed for every random choice (e.g. `--fault kill:agents=K`), ≤ 2^63 − 1.
    pub seed: u64,
    /// `runtime.deadline_ms`: lock-step deadline per tick, wall ms, in [1, 60000]. An agent
    /// whose state is not in by then is checked for liveness: dead ⇒ removed, alive ⇒ a
    /// straggler whose last state is reused until it answers again.
    pub deadline_ms: f64,
    /// `runtime.coordinator_grace`: wall seconds an agent holds its position without a tick
    /// before it stops by itself (the coordinator is considered gone), in [0.5, 3600].
    pub coordinator_grace: f64,
    /// `runtime.max_staleness`: free mode, own steps an agent keeps moving on the same world
    /// tick (stale neighbours, velocity, fields) before it holds its position, in 1..=1000000.
    pub max_staleness: u64,
    /// `runtime.agent_nice`: niceness every agent process adds to the one it inherits at
    /// start (capped at 19), in 0..=19. Agents
    /// below the world keep the world's clock (free mode) and fan-out from being starved when
    /// N agents share few cores; 0 = the launcher's own.
    pub agent_nice: u64,
    /// `runtime.world_sched`: normal | fifo (the coordinator under `SCHED_FIFO`; if the machine
    /// refuses, the run goes on at normal priority and summary.json says so).
    pub world_sched: WorldSched,
    /// `runtime.wakeup`: socket | shm, how the lock-step's tick and ready wake-ups travel
    /// over iceoryx2 (`shm`: futex words in shared memory; iceoryx2 transport, one host).
    pub wakeup: Wakeup,
    /// `runtime.sectors`: S, the sectors the world's state snapshots are cut into (an agent
    /// reads the ≤ 3 its sensing arc touches). 0 (the default): chosen from N and r_s
    /// (`ringswarm_model::sectors::Sectors::for_swarm`); else 1..=⌊2π/r_s⌋, at most 64, so each
    /// sector stays at least r_s wide.
    pub sectors: u64,
}

impl Default for Runtime {
    fn default() -> Self {
        Runtime {
            engine: Engine::Processes,
            sync: SyncMode::Lockstep,
            transport: Transport::Iceoryx2,
            grid: 512,
            rate_hz: 1000.0,
            seed: 0,
            deadline_ms: 200.0,
            coordinator_grace: 5.0,
            max_staleness: 200,
            agent_nice: 10,
            world_sched: WorldSched::Normal,
            wakeup: Wakeup::Socket,
            sectors: 0,
        }
    }
}

/// `[network]`: communication effects applied where perception is made, identically in every
/// engine and transport (every draw is a counter-based function of
/// (`runtime.seed`, observer, observed, tick)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Network {
    /// `network.delay`: sensing delay in ticks, 0..=10000. An agent perceives its neighbours
    /// as they were that many ticks ago; its own position it knows now.
    pub delay: u64,
    /// `network.jitter`: extra delay per (neighbour, tick), uniform in 0..=J ticks, 0..=1000.
    pub jitter: u64,
    /// `network.loss`: probability that a neighbour's entry is missing from one agent's
    /// perception at one tick, in [0, 1).
    pub loss: f64,
    /// `network.fields_delay`: ticks by which the broadcast mission fields arrive late,
    /// 0..=10000.
    pub fields_delay: u64,
}

impl Default for Network {
    fn default() -> Self {
        Network {
            delay: 0,
            jitter: 0,
            loss: 0.0,
            fields_delay: 0,
        }
    }
}

impl Network {
    /// Largest age, in ticks, of a perceived neighbour state: delay + jitter.
    pub fn max_age(&self) -> u64 {
        self.delay + self.jitter
    }

    /// True when no effect is on (the default).
    pub fn is_ideal(&self) -> bool {
        self.delay == 0 && self.jitter == 0 && self.loss == 0.0 && self.fields_delay == 0
    }
}
