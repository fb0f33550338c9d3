//! The scenario schema: every parameter of a run, loaded from TOML, overridden with
//! `--set KEY=VALUE`, validated before anything starts ([`reference::keys`] lists them).
//!
//! Sources are merged on a [`toml::Table`]: the file (or nothing, i.e. the defaults), then each
//! `--set` in order, then one deserialization and one [`Scenario::validate`], so a value set on the
//! command line passes exactly the same checks as one written in a file. Angles (`target.mu`,
//! `target.modes[i][0]`, `target.omega`, `control.delta`, `disturbance.amplitude`) accept a
//! number in radians or a string with `pi` such as `"0.4pi"`, `"3pi/2"`, `"-pi"`; they are
//! written back as plain numbers.

mod angle;
mod enums;
mod keys;
mod modes;
pub mod reference;
mod sections;
mod validate;

/// The range checks of [`Scenario::validate`], for values that come from scenario keys.
pub(crate) mod ranges {
    pub(crate) use super::validate::{int_range, kernel, range};
}

use std::path::{Path, PathBuf};

use ringswarm_model::layout::Initial;
use ringswarm_model::sectors::Sectors;
use serde::{Deserialize, Serialize};

pub use angle::{parse_angle, Angle};
pub use enums::{
    ControllerKind, CutKind, Engine, InitialKind, MassCoordinate, PlantModel, Scale, SyncMode,
    TargetKind, Transport, Wakeup, WorldSched,
};
pub use sections::{
    Control, Disturbance, KernelParams, ModelKernel, Network, Plant, Runtime, Swarm, TargetSpec,
    DEFAULT_INTEGRAL_LIMIT,
};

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

/// Most ticks a run may have (t_f = 10⁵ at dt = 10⁻³): a run of 10⁸ ticks already takes hours.
pub(crate) const MAX_TICKS: f64 = 1e8;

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

impl Scenario {
    /// Parse a TOML document and validate it. Missing keys take their defaults.
    pub fn from_toml_str(text: &str) -> Result<Scenario, ScenarioError> {
        let scenario = keys::from_table(parse_table(text)?)?;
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
        for set in sets {
            keys::apply_set(&mut table, set)?;
        }
        let mut scenario = keys::from_table(table)?;
        scenario.read_positions(file.and_then(Path::parent))?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// The scenario as a TOML document; [`Scenario::from_toml_str`] reads it back unchanged.
    pub fn to_toml_string(&self) -> String {
        // Only a seed beyond i64::MAX (rejected by `validate`) cannot be written as TOML.
        toml::to_string(self)
            .unwrap_or_else(|e| format!("# cannot write scenario {:?} as TOML: {e}\n", self.name))
    }

    /// The initial layout (`swarm.*`), to be placed by [`ringswarm_model::layout::positions`]
    /// with `runtime.seed`.
    pub fn initial(&self) -> Initial {
        let s = &self.swarm;
        match s.initial {
            InitialKind::Even => Initial::Even,
            InitialKind::RandomUniform => Initial::RandomUniform,
            InitialKind::Jittered => Initial::Jittered { width: s.jitter },
            InitialKind::Clustered => Initial::Clustered {
                mu: s.cluster_mu,
                k: s.cluster_k,
            },
            InitialKind::File => Initial::Positions(s.positions.clone()),
        }
    }

    /// The N starting positions: [`Scenario::initial`] under `runtime.seed`.
    pub fn initial_positions(&self) -> Vec<f64> {
        ringswarm_model::layout::positions(&self.initial(), self.swarm.agents, self.runtime.seed)
    }

    /// `swarm.initial = "file"`: reads `swarm.file` (relative to `base`, the scenario file's
    /// directory) into `swarm.positions`, unless they are given already. One position in
    /// radians per line, in id order; a line `id,x` takes its last field; blank lines, `#`
    /// comments and a first line that is not a number (a header) are skipped.
    fn read_positions(&mut self, base: Option<&Path>) -> Result<(), ScenarioError> {
        let s = &mut self.swarm;
        if s.initial != InitialKind::File || !s.positions.is_empty() {
            return Ok(());
        }
        if s.file.is_empty() {
            return Err(ScenarioError::Invalid {
                key: "swarm.file".into(),
                reason:
                    "swarm.initial = \"file\" needs a CSV of positions here (or swarm.positions)"
                        .into(),
            });
        }
        let path = match base {
            Some(b) if Path::new(&s.file).is_relative() => b.join(&s.file),
            _ => PathBuf::from(&s.file),
        };
        let text = std::fs::read_to_string(&path).map_err(|source| ScenarioError::Io {
            path: path.clone(),
            source,
        })?;
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let field = line.rsplit(',').next().unwrap_or(line).trim();
            match field.parse::<f64>() {
                Ok(x) => s.positions.push(x),
                Err(_) if s.positions.is_empty() && i == 0 => {} // a header
                Err(_) => {
                    return Err(ScenarioError::Invalid {
                        key: "swarm.file".into(),
                        reason: format!(
                            "{}:{}: `{field}` is not a position in radians",
                            path.display(),
                            i + 1
                        ),
                    })
                }
            }
        }
        Ok(())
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

    /// The controller's model kernel f̃: `control.model_kernel`, each parameter not given
    /// taken from the plant's kernel f (`plant.kernel`).
    pub fn model_kernel(&self) -> KernelParams {
        self.control.model_kernel.resolve(&self.plant.kernel)
    }

    /// Sensing radius r_s = Δ + m·σ.
    pub fn sensing_radius(&self) -> f64 {
        self.control.delta + self.control.sensing_margin * self.control.sigma
    }

    /// The sectors of the world's state snapshots: `runtime.sectors` when set, else
    /// [`Sectors::for_swarm`] of r_s and N. World and agents both take theirs from here (an
    /// agent through [`crate::config::AgentConfig::sectors`]).
    pub fn sectors(&self) -> Sectors {
        match self.runtime.sectors {
            0 => Sectors::for_swarm(self.sensing_radius(), self.swarm.agents),
            s => Sectors::with_count(s as usize),
        }
    }
}

fn parse_table(text: &str) -> Result<toml::Table, ScenarioError> {
    text.parse::<toml::Table>()
        .map_err(|e| ScenarioError::Parse {
            message: format!("invalid scenario TOML: {e}"),
        })
}

#[cfg(test)]
mod tests;
