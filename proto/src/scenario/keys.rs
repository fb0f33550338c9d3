//! Dotted keys (`control.kp`, `plant.kernel.g`, …): the table of settable keys, `--set
//! KEY=VALUE` applied to the merged TOML table, and deserialization errors attributed to the
//! dotted key that caused them (by [`serde_path_to_error`], with `deny_unknown_fields` on every
//! section).

use serde_path_to_error::Segment;

use super::{modes, Scenario, ScenarioError};

impl Scenario {
    /// Every settable dotted key (file and `--set`).
    pub const KEYS: &'static [&'static str] = &[
        "name",
        "swarm.agents",
        "swarm.scale",
        "swarm.late_join",
        "swarm.late_join_at",
        "swarm.initial",
        "swarm.jitter",
        "swarm.cluster_mu",
        "swarm.cluster_k",
        "swarm.file",
        "swarm.positions",
        "plant.dt",
        "plant.t_final",
        "plant.kernel.g",
        "plant.kernel.l",
        "plant.v_max",
        "plant.model",
        "plant.tau",
        "plant.actuation_noise",
        "plant.sensing_noise",
        "target.kind",
        "target.mu",
        "target.k",
        "target.modes",
        "target.omega",
        "control.kp",
        "control.ki",
        "control.integral_limit",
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
        "runtime.agent_nice",
        "runtime.world_sched",
        "runtime.wakeup",
        "runtime.sectors",
        "network.delay",
        "network.jitter",
        "network.loss",
        "network.fields_delay",
    ];
}

fn unknown_key(key: String) -> ScenarioError {
    ScenarioError::UnknownKey {
        key,
        allowed: Scenario::KEYS.join(", "),
    }
}

/// Parse a `--set` VALUE: a TOML value, else the bare string.
fn parse_set_value(raw: &str) -> toml::Value {
    match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) if t.len() == 1 => t.remove("v"),
        _ => None,
    }
    .unwrap_or_else(|| toml::Value::String(raw.to_string()))
}

/// Apply one `"KEY=VALUE"` to the merged table; KEY must be one of [`Scenario::KEYS`].
pub(super) fn apply_set(table: &mut toml::Table, set: &str) -> Result<(), ScenarioError> {
    let Some((key, raw)) = set.split_once('=') else {
        return Err(ScenarioError::Invalid {
            key: set.to_string(),
            reason: "expected --set KEY=VALUE".into(),
        });
    };
    let key = key.trim();
    if !Scenario::KEYS.contains(&key) {
        return Err(unknown_key(key.to_string()));
    }
    let mut parts: Vec<&str> = key.split('.').collect();
    // A key of KEYS is never empty, so `split` gave at least one part.
    let leaf = parts.pop().unwrap_or(key);
    let mut cur = table;
    for (depth, section) in parts.iter().enumerate() {
        let entry = cur
            .entry(section.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            other => {
                return Err(ScenarioError::Invalid {
                    key: parts[..=depth].join("."),
                    reason: format!("expected a table, found {}", other.type_str()),
                })
            }
        };
    }
    cur.insert(leaf.to_string(), parse_set_value(raw.trim()));
    Ok(())
}

/// Deserialize a merged table. An unknown field becomes [`ScenarioError::UnknownKey`], any
/// other error [`ScenarioError::Invalid`] on the dotted key where it occurred.
pub(super) fn from_table(table: toml::Table) -> Result<Scenario, ScenarioError> {
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
        let key = dotted_key(e.path());
        let reason = e.inner().message().trim().to_string();
        // serde's `Error::unknown_field` text, raised by `deny_unknown_fields`; the path
        // already ends with the offending key.
        if reason.starts_with("unknown field `") {
            unknown_key(key)
        } else if key.is_empty() {
            ScenarioError::Parse {
                message: format!("invalid scenario: {reason}"),
            }
        } else {
            ScenarioError::Invalid { key, reason }
        }
    })
}

/// `control.kp`, `target.modes[1]`; a slot inside a mode entry by its name,
/// `target.modes[1].mu` (modes are the schema's only list of lists).
fn dotted_key(path: &serde_path_to_error::Path) -> String {
    let mut key = String::new();
    for segment in path.iter() {
        match segment {
            Segment::Seq { index } if key.ends_with(']') => {
                key.push('.');
                key.push_str(modes::FIELDS.get(*index).copied().unwrap_or("?"));
            }
            Segment::Seq { index } => key.push_str(&format!("[{index}]")),
            Segment::Map { key: k } | Segment::Enum { variant: k } => {
                if !key.is_empty() {
                    key.push('.');
                }
                key.push_str(k);
            }
            Segment::Unknown => key.push_str(".?"),
        }
    }
    key
}
