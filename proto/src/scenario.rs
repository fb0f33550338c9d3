//! The scenario schema (DESIGN §9, §10): every parameter of a run, loaded from TOML,
//! overridden with `--set KEY=VALUE`, validated before anything starts.
//!
//! Sources are merged on a [`toml::Table`]: the file (or nothing, i.e. the defaults), then each
//! `--set` in order, then one deserialization and one [`Scenario::validate`], so a value set on the
//! command line passes exactly the same checks as one written in a file. Angles (`target.mu`,
//! `target.modes[i][0]`, `target.omega`, `control.delta`, `disturbance.amplitude`) accept a
//! number in radians or a string with `pi` such as `"0.4pi"`, `"3pi/2"`, `"-pi"`; they are
//! written back as plain numbers.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};

/// Errors from loading, overriding or validating a scenario. Every variant names the key (or
/// the file) and, where it applies, the allowed values.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The scenario file could not be read.
    #[error("cannot read scenario file `{}`: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML (toml's message, with line and column).
    #[error("{message}")]
    Parse { message: String },
    /// A key that is not part of the schema.
    #[error("unknown key `{key}`; allowed keys: {allowed}")]
    UnknownKey { key: String, allowed: String },
    /// A value outside its allowed range.
    #[error("{key} = {value}: out of range, allowed {allowed}")]
    OutOfRange {
        key: String,
        value: String,
        allowed: String,
    },
    /// A value of the wrong type or form (or a malformed `--set`).
    #[error("{key}: {reason}")]
    Invalid { key: String, reason: String },
}

// ---------------------------------------------------------------------------------------------
// Enums
// ---------------------------------------------------------------------------------------------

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
    /// Timing of agent updates (§7).
    pub enum SyncMode {
        /// Barrier per tick; equals the in-process run.
        Lockstep => "lockstep",
        /// Each agent loops on its own timer at `runtime.rate_hz`.
        Free => "free",
    }
}

// ---------------------------------------------------------------------------------------------
// Structs
// ---------------------------------------------------------------------------------------------

/// Parameters of the repulsive Morse kernel f(z) = sign(z)[−G e^{−|z|/L} + e^{−|z|}] (§1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
}

impl Default for Swarm {
    fn default() -> Self {
        Swarm {
            agents: 100,
            scale: Scale::Count,
            late_join: 0,
            late_join_at: 1.0,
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
}

impl Default for Plant {
    fn default() -> Self {
        Plant {
            dt: 1e-3,
            t_final: 6.0,
            kernel: KernelParams::default(),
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
    #[serde(deserialize_with = "de_target_mu")]
    pub mu: f64,
    /// `target.k`: k, von Mises concentration, in [0, 700].
    pub k: f64,
    /// `target.modes`: `[[μ_m, k_m, weight_m], …]` for multi-von-mises (μ_m an angle).
    #[serde(deserialize_with = "de_target_modes")]
    pub modes: Vec<[f64; 3]>,
    /// `target.omega`: ω, angular speed of the `moving` target (rad per time unit), |ω| ≤ 1000.
    #[serde(deserialize_with = "de_target_omega")]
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

/// `[control]`: the control law (§2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Control {
    /// `control.kp`: K_p, proportional gain, > 0 with dt·K_p < 2.
    pub kp: f64,
    /// `control.ki`: K_i, integral gain on I_i = ∫ E(x_i) dt, ≥ 0.
    pub ki: f64,
    /// `control.delta`: Δ, sensing half-width of the window f̂ = f̃·1{|z| ≤ Δ} (angle), in (0, π].
    #[serde(deserialize_with = "de_control_delta")]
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
    /// `control.model_kernel.{g,l}`: G, L of the controller's model kernel f̃.
    pub model_kernel: KernelParams,
}

impl Default for Control {
    fn default() -> Self {
        Control {
            kp: 10.0,
            ki: 0.0,
            delta: std::f64::consts::PI,
            sigma: 0.1,
            controller: ControllerKind::Local,
            mass_coordinate: MassCoordinate::Relay,
            sensing_margin: 4.0,
            cut: CutKind::TargetMin,
            model_kernel: KernelParams::default(),
        }
    }
}

/// `[disturbance]`: d(x, t) = d̂·step(t − t_on), uniform in x.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbance {
    /// `disturbance.amplitude`: d̂, velocity added to every agent from t_on on (rad per time unit).
    #[serde(deserialize_with = "de_disturbance_amplitude")]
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

/// A complete scenario: one TOML file, sections as below.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// `name`: scenario name (used in `runs/<timestamp>-<name>`); non-empty, no `/` or `\`.
    pub name: String,
    /// `[swarm]`: N and the interaction scale.
    pub swarm: Swarm,
    /// `[plant]`: dt, t_f and the true kernel f.
    pub plant: Plant,
    /// `[target]`: the desired density ρ^d.
    pub target: TargetSpec,
    /// `[control]`: gains, sensing and the model kernel f̃.
    pub control: Control,
    /// `[disturbance]`: the step disturbance d.
    pub disturbance: Disturbance,
    /// `[runtime]`: engine, sync, grid M, rate and seed.
    pub runtime: Runtime,
    /// `[network]`: sensing delay, jitter, loss and fields delay.
    pub network: Network,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "default".to_string(),
            swarm: Swarm::default(),
            plant: Plant::default(),
            target: TargetSpec::default(),
            control: Control::default(),
            disturbance: Disturbance::default(),
            runtime: Runtime::default(),
            network: Network::default(),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Loading, overriding, validating
// ---------------------------------------------------------------------------------------------

const PI: f64 = std::f64::consts::PI;
/// Most ticks a run may have (t_f = 10⁵ at dt = 10⁻³): a run of 10⁸ ticks already takes hours.
pub const MAX_TICKS: f64 = 1e8;

impl Scenario {
    /// Every settable dotted key (file and `--set`).
    pub const KEYS: &'static [&'static str] = &[
        "name",
        "swarm.agents",
        "swarm.scale",
        "swarm.late_join",
        "swarm.late_join_at",
        "plant.dt",
        "plant.t_final",
        "plant.kernel.g",
        "plant.kernel.l",
        "target.kind",
        "target.mu",
        "target.k",
        "target.modes",
        "target.omega",
        "control.kp",
        "control.ki",
        "control.delta",
        "control.sigma",
        "control.controller",
        "control.mass_coordinate",
        "control.sensing_margin",
        "control.cut",
        "control.model_kernel.g",
        "control.model_kernel.l",
        "disturbance.amplitude",
        "disturbance.t_on",
        "runtime.engine",
        "runtime.sync",
        "runtime.transport",
        "runtime.grid",
        "runtime.rate_hz",
        "runtime.seed",
        "runtime.deadline_ms",
        "runtime.coordinator_grace",
        "runtime.max_staleness",
        "network.delay",
        "network.jitter",
        "network.loss",
        "network.fields_delay",
    ];

    /// Parse a TOML document and validate it. Missing keys take their defaults.
    pub fn from_toml_str(text: &str) -> Result<Scenario, ScenarioError> {
        let table = parse_table(text)?;
        let scenario = from_table(table)?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Read a scenario file, parse and validate it. I/O and TOML errors name the file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        Scenario::from_sources(Some(path), &[])
    }

    /// The file (or the defaults when `None`), then each `"KEY=VALUE"` override in order, then
    /// validation. VALUE is a TOML value (`100`, `1e-3`, `"x"`, `[[0, 4, 1]]`) or, if it is not
    /// valid TOML, a bare string (`moving`, `0.4pi`).
    pub fn from_sources(file: Option<&Path>, sets: &[String]) -> Result<Scenario, ScenarioError> {
        let mut table = match file {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
                    path: path.to_path_buf(),
                    source,
                })?;
                parse_table(&text).map_err(|e| match e {
                    ScenarioError::Parse { message } => ScenarioError::Parse {
                        message: format!("{}: {}", path.display(), message),
                    },
                    other => other,
                })?
            }
            None => toml::Table::new(),
        };
        // Unknown keys in the file are reported before the overrides are applied.
        check_keys(&table, "")?;
        for set in sets {
            apply_set(&mut table, set)?;
        }
        let scenario = from_table(table)?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Check every value against its allowed range; the first violation is returned.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        // name
        if self.name.is_empty()
            || self.name.contains(['/', '\\'])
            || self.name.chars().any(char::is_control)
        {
            return Err(ScenarioError::Invalid {
                key: "name".into(),
                reason: format!(
                    "{:?}: must be non-empty, without `/`, `\\` or control characters",
                    self.name
                ),
            });
        }

        // swarm
        let n = self.swarm.agents;
        if !(1..=10_000).contains(&n) {
            return Err(out_of_range("swarm.agents", n, "1..=10000"));
        }
        if self.swarm.late_join >= n {
            return Err(out_of_range(
                "swarm.late_join",
                self.swarm.late_join,
                format!("0..{n} (fewer than swarm.agents = {n}: someone must start at t = 0)"),
            ));
        }

        // plant
        let p = &self.plant;
        range("plant.dt", p.dt, Lo::Open(0.0), Hi::Closed(0.1))?;
        range("plant.t_final", p.t_final, Lo::Open(0.0), Hi::Closed(1e5))?;
        let ticks = (p.t_final / p.dt).round();
        if ticks > MAX_TICKS {
            return Err(ScenarioError::Invalid {
                key: "plant.dt".into(),
                reason: format!(
                    "{:e}: plant.t_final / plant.dt = {ticks:e} ticks, allowed at most {MAX_TICKS:e} \
                     (raise plant.dt to at least {:e} or shorten plant.t_final)",
                    p.dt,
                    p.t_final / MAX_TICKS
                ),
            });
        }
        check_kernel("plant.kernel", &p.kernel)?;
        if self.swarm.late_join > 0 {
            range(
                "swarm.late_join_at",
                self.swarm.late_join_at,
                Lo::Closed(0.0),
                Hi::Open(p.t_final),
            )?;
        }

        // target
        let t = &self.target;
        finite("target.mu", t.mu)?;
        range("target.k", t.k, Lo::Closed(0.0), Hi::Closed(700.0))?;
        if t.kind == TargetKind::MultiVonMises && t.modes.is_empty() {
            return Err(ScenarioError::Invalid {
                key: "target.modes".into(),
                reason: "must be non-empty for target.kind = \"multi-von-mises\" \
                         (a list [[mu, k, weight], …])"
                    .into(),
            });
        }
        for (i, [mu, k, weight]) in t.modes.iter().copied().enumerate() {
            finite(&format!("target.modes[{i}].mu"), mu)?;
            range(
                &format!("target.modes[{i}].k"),
                k,
                Lo::Closed(0.0),
                Hi::Closed(700.0),
            )?;
            range(
                &format!("target.modes[{i}].weight"),
                weight,
                Lo::Open(0.0),
                Hi::Open(f64::INFINITY),
            )?;
        }
        range(
            "target.omega",
            t.omega,
            Lo::Closed(-1000.0),
            Hi::Closed(1000.0),
        )?;

        // control
        let c = &self.control;
        if !(c.kp.is_finite() && c.kp > 0.0 && p.dt * c.kp < 2.0) {
            let bound = if p.dt.is_finite() && p.dt > 0.0 {
                format!(" (plant.dt = {}, so control.kp < {})", p.dt, 2.0 / p.dt)
            } else {
                String::new()
            };
            return Err(out_of_range(
                "control.kp",
                c.kp,
                format!("(0, inf) and plant.dt*control.kp < 2{bound}"),
            ));
        }
        range("control.ki", c.ki, Lo::Closed(0.0), Hi::Open(f64::INFINITY))?;
        if !(c.delta > 0.0 && c.delta <= PI) {
            return Err(out_of_range("control.delta", c.delta, "(0, pi]"));
        }
        range("control.sigma", c.sigma, Lo::Closed(0.02), Hi::Closed(1.0))?;
        range(
            "control.sensing_margin",
            c.sensing_margin,
            Lo::Closed(0.0),
            Hi::Closed(10.0),
        )?;
        check_kernel("control.model_kernel", &c.model_kernel)?;

        // disturbance
        let d = &self.disturbance;
        finite("disturbance.amplitude", d.amplitude)?;
        range(
            "disturbance.t_on",
            d.t_on,
            Lo::Closed(0.0),
            Hi::Open(f64::INFINITY),
        )?;

        // runtime
        let r = &self.runtime;
        if !(16..=65_536).contains(&r.grid) {
            return Err(out_of_range("runtime.grid", r.grid, "16..=65536"));
        }
        range("runtime.rate_hz", r.rate_hz, Lo::Open(0.0), Hi::Closed(1e5))?;
        if r.seed > i64::MAX as u64 {
            return Err(out_of_range(
                "runtime.seed",
                r.seed,
                "0..=9223372036854775807 (a TOML integer)",
            ));
        }
        range(
            "runtime.deadline_ms",
            r.deadline_ms,
            Lo::Closed(1.0),
            Hi::Closed(60_000.0),
        )?;
        range(
            "runtime.coordinator_grace",
            r.coordinator_grace,
            Lo::Closed(0.5),
            Hi::Closed(3600.0),
        )?;
        if r.deadline_ms >= 1e3 * r.coordinator_grace {
            return Err(ScenarioError::Invalid {
                key: "runtime.deadline_ms".into(),
                reason: format!(
                    "{} ms must be shorter than runtime.coordinator_grace = {} s: agents waiting \
                     for a tick through one deadline would give up on the coordinator",
                    r.deadline_ms, r.coordinator_grace
                ),
            });
        }
        if !(1..=1_000_000).contains(&r.max_staleness) {
            return Err(out_of_range(
                "runtime.max_staleness",
                r.max_staleness,
                "1..=1000000",
            ));
        }
        let n = &self.network;
        if n.delay > 10_000 {
            return Err(out_of_range("network.delay", n.delay, "0..=10000 (ticks)"));
        }
        if n.jitter > 1_000 {
            return Err(out_of_range("network.jitter", n.jitter, "0..=1000 (ticks)"));
        }
        range("network.loss", n.loss, Lo::Closed(0.0), Hi::Open(1.0))?;
        if n.fields_delay > 10_000 {
            return Err(out_of_range(
                "network.fields_delay",
                n.fields_delay,
                "0..=10000 (ticks)",
            ));
        }
        Ok(())
    }

    /// The scenario as a TOML document; [`Scenario::from_toml_str`] reads it back unchanged.
    pub fn to_toml_string(&self) -> String {
        // Only a seed beyond i64::MAX (rejected by `validate`) cannot be written as TOML.
        toml::to_string(self)
            .unwrap_or_else(|e| format!("# cannot write scenario {:?} as TOML: {e}\n", self.name))
    }

    /// Interaction scale w: 1 (`count`) or 1/N (`mean-field`).
    pub fn w(&self) -> f64 {
        match self.swarm.scale {
            Scale::Count => 1.0,
            Scale::MeanField => 1.0 / self.swarm.agents.max(1) as f64,
        }
    }

    /// KDE concentration κ = 1/σ².
    pub fn kappa(&self) -> f64 {
        1.0 / (self.control.sigma * self.control.sigma)
    }

    /// Sensing radius r_s = Δ + m·σ.
    pub fn sensing_radius(&self) -> f64 {
        self.control.delta + self.control.sensing_margin * self.control.sigma
    }
}

fn allowed_keys() -> String {
    Scenario::KEYS.join(", ")
}

fn parse_table(text: &str) -> Result<toml::Table, ScenarioError> {
    text.parse::<toml::Table>()
        .map_err(|e| ScenarioError::Parse {
            message: format!("invalid scenario TOML: {e}"),
        })
}

fn join_key(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// A dotted path naming a section (e.g. `plant.kernel`) rather than a leaf key.
fn is_section(path: &str) -> bool {
    Scenario::KEYS
        .iter()
        .any(|k| k.len() > path.len() && k.starts_with(path) && k.as_bytes()[path.len()] == b'.')
}

fn is_key(path: &str) -> bool {
    Scenario::KEYS.contains(&path)
}

/// Every key present in `table` must be a known key or section.
fn check_keys(table: &toml::Table, prefix: &str) -> Result<(), ScenarioError> {
    for (k, v) in table {
        let path = join_key(prefix, k);
        if is_key(&path) {
            continue; // a type mismatch (e.g. a table) is reported by deserialization
        }
        if is_section(&path) {
            if let toml::Value::Table(sub) = v {
                check_keys(sub, &path)?;
            }
            continue; // a non-table at a section path is a type error, reported later
        }
        return Err(ScenarioError::UnknownKey {
            key: path,
            allowed: allowed_keys(),
        });
    }
    Ok(())
}

/// Parse a `--set` VALUE: a TOML value, else the bare string.
fn parse_set_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    if let Ok(mut t) = doc.parse::<toml::Table>() {
        if t.len() == 1 {
            if let Some(v) = t.remove("v") {
                return v;
            }
        }
    }
    toml::Value::String(raw.to_string())
}

fn apply_set(table: &mut toml::Table, set: &str) -> Result<(), ScenarioError> {
    let Some((key, raw)) = set.split_once('=') else {
        return Err(ScenarioError::Invalid {
            key: set.to_string(),
            reason: "expected --set KEY=VALUE".into(),
        });
    };
    let key = key.trim();
    if !is_key(key) {
        return Err(ScenarioError::UnknownKey {
            key: key.to_string(),
            allowed: allowed_keys(),
        });
    }
    let value = parse_set_value(raw.trim());
    let parts: Vec<&str> = key.split('.').collect();
    let (leaf, sections) = match parts.split_last() {
        Some(x) => x,
        None => {
            return Err(ScenarioError::Invalid {
                key: key.to_string(),
                reason: "empty key".into(),
            })
        }
    };
    let mut cur = table;
    let mut path = String::new();
    for s in sections {
        path = join_key(&path, s);
        let entry = cur
            .entry(s.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            other => {
                return Err(ScenarioError::Invalid {
                    key: path,
                    reason: format!("expected a table, found {}", other.type_str()),
                })
            }
        };
    }
    cur.insert(leaf.to_string(), value);
    Ok(())
}

/// Deserialize a merged table; a type error is attributed to the dotted key that causes it.
fn from_table(table: toml::Table) -> Result<Scenario, ScenarioError> {
    check_keys(&table, "")?;
    match Scenario::deserialize(toml::Value::Table(table.clone())) {
        Ok(s) => Ok(s),
        Err(e) => {
            let mut leaves = Vec::new();
            collect_leaves(&table, "", &mut leaves);
            for (path, value) in leaves {
                let single = singleton(&path, value.clone());
                if let Err(e1) = Scenario::deserialize(toml::Value::Table(single)) {
                    let msg = e1.message().trim().to_string();
                    let reason = msg
                        .strip_prefix(&format!("{path}: "))
                        .map(str::to_string)
                        .unwrap_or(msg);
                    return Err(ScenarioError::Invalid { key: path, reason });
                }
            }
            Err(ScenarioError::Parse {
                message: format!("invalid scenario: {}", e.message().trim()),
            })
        }
    }
}

/// Leaves of the table: keys whose value is not a section table.
fn collect_leaves<'a>(
    table: &'a toml::Table,
    prefix: &str,
    out: &mut Vec<(String, &'a toml::Value)>,
) {
    for (k, v) in table {
        let path = join_key(prefix, k);
        match v {
            toml::Value::Table(sub) if is_section(&path) => collect_leaves(sub, &path, out),
            _ => out.push((path, v)),
        }
    }
}

fn singleton(path: &str, value: toml::Value) -> toml::Table {
    let mut value = value;
    for part in path.rsplit('.') {
        let mut t = toml::Table::new();
        t.insert(part.to_string(), value);
        value = toml::Value::Table(t);
    }
    match value {
        toml::Value::Table(t) => t,
        _ => toml::Table::new(),
    }
}

// ---------------------------------------------------------------------------------------------
// Range checks
// ---------------------------------------------------------------------------------------------

enum Lo {
    Open(f64),
    Closed(f64),
}

enum Hi {
    Open(f64),
    Closed(f64),
}

fn out_of_range(key: &str, value: impl fmt::Display, allowed: impl Into<String>) -> ScenarioError {
    ScenarioError::OutOfRange {
        key: key.to_string(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// `lo < v < hi` style check; NaN and ±inf always fail (all values must be finite).
fn range(key: &str, v: f64, lo: Lo, hi: Hi) -> Result<(), ScenarioError> {
    let (lo_ok, lo_txt) = match lo {
        Lo::Open(a) => (v > a, format!("({a}")),
        Lo::Closed(a) => (v >= a, format!("[{a}")),
    };
    let (hi_ok, hi_txt) = match hi {
        Hi::Open(b) => (v < b, format!("{b})")),
        Hi::Closed(b) => (v <= b, format!("{b}]")),
    };
    if v.is_finite() && lo_ok && hi_ok {
        Ok(())
    } else {
        Err(out_of_range(key, v, format!("{lo_txt}, {hi_txt}")))
    }
}

fn finite(key: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(out_of_range(key, v, "any finite number"))
    }
}

fn check_kernel(prefix: &str, k: &KernelParams) -> Result<(), ScenarioError> {
    range(
        &format!("{prefix}.g"),
        k.g,
        Lo::Closed(0.0),
        Hi::Closed(10.0),
    )?;
    range(&format!("{prefix}.l"), k.l, Lo::Open(0.0), Hi::Closed(10.0))
}

// ---------------------------------------------------------------------------------------------
// Angles
// ---------------------------------------------------------------------------------------------

const ANGLE_FORMS: &str = "a number in radians, or a string such as \"pi\", \"-pi\", \"0.4pi\", \
                           \"0.4*pi\", \"1.5 pi\", \"pi/2\", \"3pi/2\"";

/// Parse an angle string: a plain number (radians) or `[sign][coef][*]pi[/denom]`.
pub fn parse_angle(text: &str) -> Option<f64> {
    let s: String = text
        .chars()
        .filter(|c| !c.is_whitespace())
        .collect::<String>()
        .to_ascii_lowercase()
        .replace('π', "pi");
    if s.is_empty() {
        return None;
    }
    let Some(at) = s.find("pi") else {
        return s.parse::<f64>().ok();
    };
    let (before, after) = (&s[..at], &s[at + 2..]);
    let coef = match before {
        "" | "+" => 1.0,
        "-" => -1.0,
        b => {
            // "0.4*pi" or "0.4pi": a number, optionally followed by `*`.
            let c = b.strip_suffix('*').unwrap_or(b).parse::<f64>().ok()?;
            if !c.is_finite() {
                return None;
            }
            c
        }
    };
    let denom = if after.is_empty() {
        1.0
    } else {
        let d = after.strip_prefix('/')?.parse::<f64>().ok()?;
        if !(d.is_finite() && d != 0.0) {
            return None;
        }
        d
    };
    Some(coef * PI / denom)
}

struct AngleVisitor<'k>(&'k str);

impl Visitor<'_> for AngleVisitor<'_> {
    type Value = f64;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "an angle, {ANGLE_FORMS}")
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
        Ok(v)
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
        Ok(v as f64)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
        Ok(v as f64)
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
        parse_angle(v).ok_or_else(|| {
            E::custom(format!(
                "{}: invalid angle {v:?}; accepted: {ANGLE_FORMS}",
                self.0
            ))
        })
    }
}

fn de_angle<'de, D: Deserializer<'de>>(d: D, key: &str) -> Result<f64, D::Error> {
    d.deserialize_any(AngleVisitor(key))
}

fn de_target_mu<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    de_angle(d, "target.mu")
}

fn de_target_omega<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    de_angle(d, "target.omega")
}

fn de_control_delta<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    de_angle(d, "control.delta")
}

fn de_disturbance_amplitude<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    de_angle(d, "disturbance.amplitude")
}

/// One `[mu, k, weight]` entry, `mu` an angle.
struct ModeSeed(usize);

impl<'de> de::DeserializeSeed<'de> for ModeSeed {
    type Value = [f64; 3];

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<[f64; 3], D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for ModeSeed {
    type Value = [f64; 3];

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "entry {} as [mu, k, weight], mu an angle ({ANGLE_FORMS})",
            self.0
        )
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; 3], A::Error> {
        let i = self.0;
        let wrong_len = || {
            de::Error::custom(format!(
                "target.modes: entry {i}: expected exactly 3 numbers [mu, k, weight]"
            ))
        };
        let mu_key = format!("target.modes: entry {i}, mu");
        let mu = seq
            .next_element_seed(AngleSeed(&mu_key))?
            .ok_or_else(wrong_len)?;
        let k: f64 = seq.next_element()?.ok_or_else(wrong_len)?;
        let weight: f64 = seq.next_element()?.ok_or_else(wrong_len)?;
        if seq.next_element::<de::IgnoredAny>()?.is_some() {
            return Err(wrong_len());
        }
        Ok([mu, k, weight])
    }
}

struct AngleSeed<'k>(&'k str);

impl<'de> de::DeserializeSeed<'de> for AngleSeed<'_> {
    type Value = f64;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<f64, D::Error> {
        de_angle(d, self.0)
    }
}

struct ModesVisitor;

impl<'de> Visitor<'de> for ModesVisitor {
    type Value = Vec<[f64; 3]>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a list [[mu, k, weight], …]")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::new();
        while let Some(m) = seq.next_element_seed(ModeSeed(out.len()))? {
            out.push(m);
        }
        Ok(out)
    }
}

fn de_target_modes<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 3]>, D::Error> {
    d.deserialize_seq(ModesVisitor)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sets(items: &[&str]) -> Vec<String> {
        items.iter().map(|s| s.to_string()).collect()
    }

    fn err_with_sets(items: &[&str]) -> ScenarioError {
        match Scenario::from_sources(None, &sets(items)) {
            Ok(s) => panic!("expected an error for {items:?}, got {s:?}"),
            Err(e) => e,
        }
    }

    #[test]
    fn defaults_validate() {
        let s = Scenario::default();
        s.validate().expect("defaults are valid");
        assert_eq!(s.name, "default");
        assert_eq!(s.swarm.agents, 100);
        assert_eq!(s.control.delta, PI);
        assert_eq!(s.runtime.engine, Engine::Processes);
        assert_eq!(s.w(), 1.0);
        assert!((s.kappa() - 100.0).abs() < 1e-9);
        assert!((s.sensing_radius() - (PI + 0.4)).abs() < 1e-12);
        // Empty document and no sources give the defaults too.
        assert_eq!(Scenario::from_toml_str("").expect("empty"), s);
        assert_eq!(Scenario::from_sources(None, &[]).expect("none"), s);
    }

    #[test]
    fn every_key_is_settable_and_serialized() {
        let text = Scenario::default().to_toml_string();
        let table: toml::Table = text.parse().expect("toml");
        let mut leaves = Vec::new();
        collect_leaves(&table, "", &mut leaves);
        let mut got: Vec<String> = leaves.into_iter().map(|(p, _)| p).collect();
        let mut want: Vec<String> = Scenario::KEYS.iter().map(|s| s.to_string()).collect();
        got.sort();
        want.sort();
        assert_eq!(got, want);
    }

    #[test]
    fn round_trip() {
        let mut s = Scenario {
            name: "round-trip".into(),
            ..Scenario::default()
        };
        s.swarm.scale = Scale::MeanField;
        s.plant.dt = 1e-4;
        s.target.kind = TargetKind::MultiVonMises;
        s.target.modes = vec![[-PI / 2.0, 4.0, 1.0], [0.7 * PI, 8.5, 2.0]];
        s.control.delta = 0.1 * PI;
        s.control.ki = 0.1;
        s.control.model_kernel = KernelParams { g: 0.9, l: 0.9 };
        s.disturbance.amplitude = 1.5 * PI;
        s.runtime.seed = 12345;
        s.runtime.sync = SyncMode::Free;
        s.runtime.engine = Engine::Processes;
        let text = s.to_toml_string();
        let back = Scenario::from_toml_str(&text).expect("round trip parses");
        assert_eq!(back, s, "{text}");
        let d = Scenario::default();
        assert_eq!(
            Scenario::from_toml_str(&d.to_toml_string()).expect("defaults"),
            d
        );
    }

    #[test]
    fn angle_strings() {
        let cases: &[(&str, f64)] = &[
            ("pi", PI),
            ("-pi", -PI),
            ("0.4pi", 0.4 * PI),
            ("0.4*pi", 0.4 * PI),
            ("3pi/2", 1.5 * PI),
            ("pi/2", PI / 2.0),
            ("1.5 pi", 1.5 * PI),
            ("-3pi/2", -1.5 * PI),
            ("2*pi/3", 2.0 * PI / 3.0),
            ("π", PI),
            ("1.25", 1.25),
        ];
        for &(text, want) in cases {
            let got = parse_angle(text).unwrap_or_else(|| panic!("{text} should parse"));
            assert!((got - want).abs() < 1e-12, "{text}: {got} vs {want}");
        }
        for bad in ["", "pie", "2pi3", "pi/0", "x pi", "pi/", "*pi", "0.4pipi"] {
            assert!(parse_angle(bad).is_none(), "{bad:?} should be rejected");
        }
    }

    #[test]
    fn angle_strings_in_toml() {
        let s = Scenario::from_toml_str(
            "[control]\ndelta = \"0.4pi\"\n[disturbance]\namplitude = \"3pi/2\"\n\
             [target]\nmu = \"pi\"\nomega = 1\n",
        )
        .expect("parses");
        assert!((s.control.delta - 0.4 * PI).abs() < 1e-12);
        assert!((s.disturbance.amplitude - 1.5 * PI).abs() < 1e-12);
        assert!((s.target.mu - PI).abs() < 1e-12);
        assert_eq!(s.target.omega, 1.0);
        // Serialized as plain numbers.
        let text = s.to_toml_string();
        assert!(!text.contains("pi"), "{text}");
    }

    #[test]
    fn bad_angle_names_key_and_forms() {
        let e = Scenario::from_toml_str("[control]\ndelta = \"half pi\"\n").expect_err("bad");
        let msg = e.to_string();
        assert!(msg.contains("control.delta"), "{msg}");
        assert!(msg.contains("0.4pi"), "{msg}");
        let e = err_with_sets(&["target.modes=[[\"bogus\", 4, 1]]"]);
        let msg = e.to_string();
        assert!(msg.contains("target.modes"), "{msg}");
        assert!(msg.contains("mu"), "{msg}");
    }

    #[test]
    fn set_overrides() {
        let s = Scenario::from_sources(
            None,
            &sets(&[
                "plant.dt=1e-4",
                "control.kp=100",
                "swarm.agents=250",
                "target.kind=moving",
                "control.delta=0.4pi",
                "swarm.scale=\"mean-field\"",
                "runtime.sync=free",
                "name=my-case",
                "control.model_kernel.g=0.9",
            ]),
        )
        .expect("overrides apply");
        assert_eq!(s.plant.dt, 1e-4);
        assert_eq!(s.control.kp, 100.0);
        assert_eq!(s.swarm.agents, 250);
        assert_eq!(s.target.kind, TargetKind::Moving);
        assert!((s.control.delta - 0.4 * PI).abs() < 1e-12);
        assert_eq!(s.swarm.scale, Scale::MeanField);
        assert_eq!(s.runtime.sync, SyncMode::Free);
        assert_eq!(s.name, "my-case");
        assert_eq!(s.control.model_kernel.g, 0.9);
        assert_eq!(s.control.model_kernel.l, 0.5);
        assert!((s.w() - 1.0 / 250.0).abs() < 1e-15);

        let s = Scenario::from_sources(
            None,
            &sets(&[
                "target.kind=multi-von-mises",
                "target.modes=[[0,4,1],[3,4,1],[\"-pi/2\", 2.5, 0.5]]",
            ]),
        )
        .expect("modes");
        assert_eq!(
            s.target.modes,
            vec![[0.0, 4.0, 1.0], [3.0, 4.0, 1.0], [-PI / 2.0, 2.5, 0.5]]
        );
    }

    #[test]
    fn set_overrides_file_in_order() {
        let dir = std::env::temp_dir().join(format!("ringswarm-scenario-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp dir");
        let path = dir.join("case.toml");
        std::fs::write(
            &path,
            "name = \"file\"\n[control]\nkp = 100\ndelta = \"0.1pi\"\n",
        )
        .expect("write");
        let loaded = Scenario::load(&path).expect("load");
        assert_eq!(loaded.control.kp, 100.0);
        assert_eq!(loaded.name, "file");
        let s = Scenario::from_sources(Some(&path), &sets(&["control.kp=1000", "control.kp=10"]))
            .expect("file + sets");
        assert_eq!(s.control.kp, 10.0);
        assert!((s.control.delta - 0.1 * PI).abs() < 1e-12);

        // I/O and parse errors name the file.
        let missing = dir.join("missing.toml");
        let e = Scenario::load(&missing).expect_err("missing");
        assert!(matches!(e, ScenarioError::Io { .. }));
        assert!(e.to_string().contains("missing.toml"), "{e}");
        std::fs::write(&path, "[control\nkp = 1\n").expect("write");
        let e = Scenario::load(&path).expect_err("syntax");
        assert!(matches!(e, ScenarioError::Parse { .. }));
        assert!(e.to_string().contains("case.toml"), "{e}");
        assert!(e.to_string().contains("line 1"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn unknown_key_in_set() {
        let e = err_with_sets(&["control.kq=1"]);
        match &e {
            ScenarioError::UnknownKey { key, allowed } => {
                assert_eq!(key, "control.kq");
                assert!(allowed.contains("control.kp"));
            }
            other => panic!("wrong error {other:?}"),
        }
        assert!(e.to_string().contains("control.kq"));
        let e = err_with_sets(&["control=1"]);
        assert!(matches!(e, ScenarioError::UnknownKey { .. }), "{e:?}");
        let e = err_with_sets(&["control.kp"]);
        assert!(matches!(e, ScenarioError::Invalid { .. }), "{e:?}");
    }

    #[test]
    fn unknown_key_in_file() {
        for (text, key) in [
            ("[control]\nkp = 10\ngain = 3\n", "control.gain"),
            ("[plant.kernel]\ng = 0.5\nh = 1\n", "plant.kernel.h"),
            ("[bogus]\nx = 1\n", "bogus"),
            ("title = \"x\"\n", "title"),
        ] {
            let e = Scenario::from_toml_str(text).expect_err(text);
            match &e {
                ScenarioError::UnknownKey { key: k, .. } => assert_eq!(k, key),
                other => panic!("wrong error {other:?}"),
            }
            assert!(e.to_string().contains(key), "{e}");
        }
    }

    #[test]
    fn type_errors_name_the_key() {
        let e = err_with_sets(&["control.kp=fast"]);
        assert!(matches!(e, ScenarioError::Invalid { .. }), "{e:?}");
        assert!(e.to_string().contains("control.kp"), "{e}");
        let e = err_with_sets(&["target.kind=gaussian"]);
        assert!(e.to_string().contains("target.kind"), "{e}");
        assert!(e.to_string().contains("von-mises"), "{e}");
        let e = Scenario::from_toml_str("[plant]\nkernel = 3\n").expect_err("kernel");
        assert!(e.to_string().contains("plant.kernel"), "{e}");
        let e = err_with_sets(&["swarm.agents=-5"]);
        assert!(e.to_string().contains("swarm.agents"), "{e}");
        let e = err_with_sets(&["target.modes=[[0, 4]]"]);
        assert!(e.to_string().contains("target.modes"), "{e}");
    }

    fn assert_rejects(items: &[&str], key: &str) {
        let e = err_with_sets(items);
        let msg = e.to_string();
        assert!(msg.contains(key), "{items:?}: {msg}");
        assert!(msg.contains("allowed"), "{items:?}: {msg}");
    }

    #[test]
    fn out_of_range_values() {
        let e = err_with_sets(&["control.kp=-1"]);
        assert_eq!(
            e.to_string(),
            "control.kp = -1: out of range, allowed (0, inf) and plant.dt*control.kp < 2 \
             (plant.dt = 0.001, so control.kp < 2000)"
        );
        let e = err_with_sets(&["control.kp=2000"]);
        let msg = e.to_string();
        assert!(
            msg.contains("control.kp") && msg.contains("plant.dt"),
            "{msg}"
        );
        assert_rejects(&["plant.dt=0.01", "control.kp=250"], "control.kp");
        assert!(Scenario::from_sources(None, &sets(&["plant.dt=0.01", "control.kp=150"])).is_ok());
        assert_rejects(&["control.sensing_margin=-1"], "control.sensing_margin");
        assert_rejects(&["swarm.agents=0"], "swarm.agents");
        assert_rejects(&["swarm.agents=10001"], "swarm.agents");
        assert_rejects(&["control.delta=4"], "control.delta");
        assert_rejects(&["control.delta=0"], "control.delta");
        assert_rejects(&["control.sigma=nan"], "control.sigma");
        assert_rejects(&["control.sigma=0.01"], "control.sigma");
        assert_rejects(&["plant.dt=0"], "plant.dt");
        // 6e12 ticks: refused before anything is sized from it
        assert_rejects(&["plant.dt=1e-12"], "plant.dt");
        assert!(Scenario::from_sources(None, &sets(&["plant.t_final=1e5"])).is_ok());
        assert_rejects(&["plant.t_final=inf"], "plant.t_final");
        assert_rejects(&["plant.kernel.l=0"], "plant.kernel.l");
        assert_rejects(&["control.model_kernel.g=11"], "control.model_kernel.g");
        assert_rejects(&["target.mu=nan"], "target.mu");
        assert_rejects(&["target.k=701"], "target.k");
        assert_rejects(&["target.omega=1001"], "target.omega");
        assert_rejects(&["control.ki=-0.1"], "control.ki");
        assert_rejects(&["disturbance.amplitude=-inf"], "disturbance.amplitude");
        assert_rejects(&["disturbance.t_on=-1"], "disturbance.t_on");
        assert_rejects(&["runtime.grid=8"], "runtime.grid");
        assert_rejects(&["runtime.rate_hz=0"], "runtime.rate_hz");
        assert_rejects(&["network.delay=10001"], "network.delay");
        assert_rejects(&["network.jitter=1001"], "network.jitter");
        assert_rejects(&["network.loss=1"], "network.loss");
        assert_rejects(&["network.loss=-0.1"], "network.loss");
        assert_rejects(&["network.fields_delay=10001"], "network.fields_delay");
        assert!(Scenario::from_sources(
            None,
            &sets(&["network.delay=5", "network.jitter=2", "network.loss=0.3"])
        )
        .is_ok());
        assert_rejects(&["target.modes=[[0, 4, 0]]"], "target.modes[0].weight");
        assert_rejects(&["target.modes=[[0, -1, 1]]"], "target.modes[0].k");
        let e = err_with_sets(&["target.kind=multi-von-mises"]);
        assert!(e.to_string().contains("target.modes"), "{e}");
        let e = err_with_sets(&["name=\"\""]);
        assert!(e.to_string().contains("name"), "{e}");
        let mut s = Scenario::default();
        s.runtime.seed = u64::MAX;
        assert!(s.validate().is_err());
    }

    #[test]
    fn enums_display_kebab_case() {
        assert_eq!(Scale::MeanField.to_string(), "mean-field");
        assert_eq!(TargetKind::MultiVonMises.to_string(), "multi-von-mises");
        assert_eq!(ControllerKind::PaperGrid.to_string(), "paper-grid");
        assert_eq!(MassCoordinate::Oracle.to_string(), "oracle");
        assert_eq!(CutKind::TargetMin.to_string(), "target-min");
        assert_eq!(Engine::Inprocess.to_string(), "inprocess");
        assert_eq!(SyncMode::Lockstep.to_string(), "lockstep");
        for k in TargetKind::ALL {
            assert_eq!(k.to_string().parse::<TargetKind>(), Ok(*k));
        }
        assert!("nope".parse::<Engine>().is_err());
    }
}
