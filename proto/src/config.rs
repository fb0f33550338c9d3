//! What an agent process is told: [`AgentConfig`], the mission-parameter blob.
//!
//! The coordinator publishes it once (with history, so late joiners and restarted agents get
//! it), built from the scenario by [`Scenario::agent_config`]. It holds the law's parameters —
//! Δ, σ, m, K_p, K_i, the *model* kernel f̃, the mass-coordinate mode —, the swarm's launch
//! size and scale, the step, the grid, its own body (saturation, lag, actuation noise: the
//! plant applies them, the law never reads them), how the network and its sensors perceive
//! neighbours and the agent's timing. It has no field for the world's true kernel f, the disturbance schedule or the
//! target: those are nature's and the mission's, and an agent learns of them only through its
//! world velocity and the broadcast fields. An agent's id and its run's address come from its
//! command line.
use serde::{Deserialize, Serialize};

use crate::codec::{self, CodecError};
use crate::scenario::{KernelParams, MassCoordinate, PlantModel, Scenario, ScenarioError};

/// Why a mission-parameter blob was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not a bincode [`AgentConfig`] (truncated, corrupted, another version).
    #[error("mission parameters: {0}")]
    Codec(#[from] CodecError),
    /// Decodes, but a value is out of its scenario key's range.
    #[error("mission parameters: {0}")]
    Invalid(#[from] ScenarioError),
}

/// The law's parameters (the agent's controller reads nothing else of the run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LawConfig {
    /// K_p, proportional gain.
    pub kp: f64,
    /// K_i, integral gain.
    pub ki: f64,
    /// Δ, half-width of the sensing window f̂ = f̃·1{|z| ≤ Δ}, rad.
    pub delta: f64,
    /// σ, KDE bandwidth (κ = 1/σ²), rad.
    pub sigma: f64,
    /// m in r_s = Δ + m·σ.
    pub sensing_margin: f64,
    /// G, L of the model kernel f̃ the law compensates (not the plant's f).
    pub model_kernel: KernelParams,
    /// How P(x_i) is obtained: the relay, or the coordinator's exact counts (ablation).
    pub mass_coordinate: MassCoordinate,
    /// λ of the anti-windup clamp |I_i| ≤ λ·w·N (time units; infinite: none).
    pub integral_limit: f64,
}

impl LawConfig {
    /// Sensing radius r_s = Δ + m·σ.
    pub fn sensing_radius(&self) -> f64 {
        self.delta + self.sensing_margin * self.sigma
    }

    /// KDE concentration κ = 1/σ².
    pub fn kappa(&self) -> f64 {
        1.0 / (self.sigma * self.sigma)
    }
}

/// How the network shapes what the agent perceives of its neighbours (`network.*`): the
/// draws are a function of (seed, observer, observed, tick), so every engine perceives alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerceptionConfig {
    /// `runtime.seed`.
    pub seed: u64,
    /// D, ticks (the world's snapshots already show x_j(k − D)).
    pub delay: u64,
    /// J: extra age per (neighbour, tick), uniform in 0..=J ticks.
    pub jitter: u64,
    /// Probability that a neighbour's entry is missing at one tick.
    pub loss: f64,
    /// σ_s: each perceived neighbour position is x_j + σ_s ξ (rad).
    pub sensing_noise: f64,
}

/// The agent's body (`[plant]`'s robot keys): how a commanded velocity becomes motion. The
/// plant applies it; the law never reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantConfig {
    /// The commanded velocity is saturated to [−v_max, v_max]; `None`: no saturation.
    pub v_max: Option<f64>,
    /// τ of a second-order plant (v̇ = (u − v)/τ); `None`: kinematic.
    pub tau: Option<f64>,
    /// σ_a of the Euler–Maruyama actuation noise.
    pub actuation_noise: f64,
}

/// The agent process's own timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingConfig {
    /// Wall seconds without a tick before the agent considers the coordinator gone.
    pub coordinator_grace: f64,
    /// Free mode: own steps on one world tick before the agent holds its position.
    pub max_staleness: u64,
}

/// Everything an agent process is told about its run (the module's header says what it
/// leaves out, and why).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    /// N, agents at launch (ρ_min = 1e-6·w·N/(2π), the sensors' capacity).
    pub agents: usize,
    /// Interaction scale w: 1 (`count`) or 1/N (`mean-field`).
    pub w: f64,
    /// Forward-Euler step dt.
    pub dt: f64,
    /// M, points of the grid the mission fields are sampled on.
    pub grid: usize,
    /// S, sectors of the world's state snapshots ([`Scenario::sectors`]): the agent reads the
    /// ones its sensing arc touches.
    pub sectors: usize,
    pub law: LawConfig,
    pub plant: PlantConfig,
    pub perception: PerceptionConfig,
    pub timing: TimingConfig,
}

impl Default for AgentConfig {
    /// The default scenario's configuration.
    fn default() -> Self {
        Scenario::default().agent_config()
    }
}

impl AgentConfig {
    /// Sensing radius r_s = Δ + m·σ.
    pub fn sensing_radius(&self) -> f64 {
        self.law.sensing_radius()
    }

    /// The blob the coordinator publishes.
    pub fn encode(&self) -> Result<Vec<u8>, CodecError> {
        codec::encode(self)
    }

    /// A received blob, decoded and checked: another process wrote it, so every value is held
    /// to its scenario key's range before anything is sized from it.
    pub fn decode(blob: &[u8]) -> Result<Self, ConfigError> {
        let c: Self = codec::decode(blob)?;
        c.validate()?;
        Ok(c)
    }

    /// Each value against the range of the scenario key it comes from; the first violation.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        use crate::scenario::ranges::{int_range, kernel, range};
        use std::ops::Bound::{Excluded, Included};
        int_range("swarm.agents", self.agents as u64, 1, 10_000, "")?;
        let n = self.agents as f64;
        if !(self.w == 1.0 || self.w == 1.0 / n) {
            let allowed = format!("1 (count) or 1/N = {} (mean-field)", 1.0 / n);
            return Err(ScenarioError::OutOfRange {
                key: "swarm.scale".into(),
                value: format!("w = {}", self.w),
                allowed,
            });
        }
        range("plant.dt", self.dt, (Excluded(0.0), Included(0.1)))?;
        int_range("runtime.grid", self.grid as u64, 16, 65_536, "")?;
        let l = &self.law;
        range("control.kp", l.kp, (Excluded(0.0), Excluded(2.0 / self.dt)))?;
        range("control.ki", l.ki, 0.0..)?;
        range(
            "control.delta",
            l.delta,
            (Excluded(0.0), Included(std::f64::consts::PI)),
        )?;
        range("control.sigma", l.sigma, 0.02..=1.0)?;
        range("control.sensing_margin", l.sensing_margin, 0.0..=10.0)?;
        kernel("control.model_kernel", &l.model_kernel)?;
        let most = ringswarm_model::sectors::Sectors::most_for_radius(l.sensing_radius());
        int_range("runtime.sectors", self.sectors as u64, 1, most as u64, "")?;
        if l.integral_limit.is_nan() || l.integral_limit <= 0.0 {
            return Err(ScenarioError::OutOfRange {
                key: "control.integral_limit".into(),
                value: l.integral_limit.to_string(),
                allowed: "(0, inf]".into(),
            });
        }
        let p = &self.perception;
        int_range("runtime.seed", p.seed, 0, i64::MAX as u64, "")?;
        int_range("network.delay", p.delay, 0, 10_000, " (ticks)")?;
        int_range("network.jitter", p.jitter, 0, 1_000, " (ticks)")?;
        range("network.loss", p.loss, (Included(0.0), Excluded(1.0)))?;
        range(
            "plant.sensing_noise",
            p.sensing_noise,
            0.0..=std::f64::consts::PI,
        )?;
        let b = &self.plant;
        if let Some(v) = b.v_max {
            range("plant.v_max", v, (Excluded(0.0), Included(1e6)))?;
        }
        if let Some(tau) = b.tau {
            range("plant.tau", tau, (Excluded(0.0), Included(100.0)))?;
        }
        range("plant.actuation_noise", b.actuation_noise, 0.0..=100.0)?;
        let t = &self.timing;
        range(
            "runtime.coordinator_grace",
            t.coordinator_grace,
            0.5..=3600.0,
        )?;
        int_range("runtime.max_staleness", t.max_staleness, 1, 1_000_000, "")
    }
}

impl Scenario {
    /// What the scenario tells each agent ([`AgentConfig`]): the law's keys of `[control]`
    /// (the model kernel f̃, not `plant.kernel`), N and w, dt, M, the perception keys of
    /// `[network]` and the agent's timing. The inverse direction does not exist: an agent
    /// cannot rebuild the scenario from it.
    pub fn agent_config(&self) -> AgentConfig {
        let (c, n, r) = (&self.control, &self.network, &self.runtime);
        AgentConfig {
            agents: self.swarm.agents,
            w: self.w(),
            dt: self.plant.dt,
            grid: r.grid,
            sectors: self.sectors().count(),
            law: LawConfig {
                kp: c.kp,
                ki: c.ki,
                delta: c.delta,
                sigma: c.sigma,
                sensing_margin: c.sensing_margin,
                model_kernel: self.model_kernel(),
                mass_coordinate: c.mass_coordinate,
                integral_limit: c.integral_limit,
            },
            plant: PlantConfig {
                v_max: self.plant.v_max,
                tau: (self.plant.model == PlantModel::SecondOrder).then_some(self.plant.tau),
                actuation_noise: self.plant.actuation_noise,
            },
            perception: PerceptionConfig {
                seed: r.seed,
                delay: n.delay,
                jitter: n.jitter,
                loss: n.loss,
                sensing_noise: self.plant.sensing_noise,
            },
            timing: TimingConfig {
                coordinator_grace: r.coordinator_grace,
                max_staleness: r.max_staleness,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(sets: &[&str]) -> Scenario {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Scenario::from_sources(None, &sets).expect("scenario")
    }

    #[test]
    fn round_trips_through_its_blob() {
        let c = scenario(&["swarm.scale=\"mean-field\"", "network.jitter=3"]).agent_config();
        let back = AgentConfig::decode(&c.encode().expect("encode")).expect("decode");
        assert_eq!(back, c);
        assert_eq!(back.w, 0.01);
        assert_eq!(back.perception.jitter, 3);
    }

    #[test]
    fn carries_the_model_kernel_and_no_world_parameter() {
        let s = scenario(&[
            "plant.kernel.g=0.2",
            "control.model_kernel.g=0.9",
            "control.model_kernel.l=0.9",
            "disturbance.amplitude=7.5",
        ]);
        let c = s.agent_config();
        assert_eq!(c.law.model_kernel, KernelParams { g: 0.9, l: 0.9 });
        // the plant's G = 0.2 and the disturbance's 7.5 are nowhere in the blob
        let json = format!("{c:?}");
        assert!(!json.contains("0.2"), "{json}");
        assert!(!json.contains("7.5"), "{json}");
    }

    #[test]
    fn refuses_a_blob_out_of_range_naming_the_key() {
        let c = AgentConfig {
            grid: 1 << 30,
            ..AgentConfig::default()
        };
        let err = AgentConfig::decode(&c.encode().expect("encode")).expect_err("too large");
        assert!(err.to_string().contains("runtime.grid"), "{err}");
        let mut c = AgentConfig::default();
        c.law.delta = f64::NAN;
        assert!(c
            .validate()
            .expect_err("NaN")
            .to_string()
            .contains("control.delta"));
        let c = AgentConfig {
            w: 0.5,
            ..AgentConfig::default()
        };
        assert!(c
            .validate()
            .expect_err("w")
            .to_string()
            .contains("swarm.scale"));
        let blob = AgentConfig::default().encode().expect("encode");
        assert!(matches!(
            AgentConfig::decode(&blob[..blob.len() - 1]),
            Err(ConfigError::Codec(_))
        ));
    }
}
