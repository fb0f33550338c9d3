//! `provenance.json`: what every output directory (run, experiment, sweep) records so a figure
//! can be traced to the exact run — the ringswarm version, the git commit it was built from
//! (where the build saw a git checkout), the resolved scenario (as TOML) and its SHA-256, the
//! seed, the command line and the time.
use anyhow::{Context, Result};
use ringswarm_proto::scenario::Scenario;
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::path::Path;

/// The record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    pub ringswarm_version: &'static str,
    pub git_commit: Option<&'static str>,
    /// SHA-256 of `scenario_toml`, hex.
    pub scenario_sha256: String,
    pub scenario_toml: String,
    pub seed: u64,
    pub command: Vec<String>,
    pub created_unix_s: u64,
}

/// The provenance of a directory made from `s` (`seed` overrides the scenario's own, for a
/// directory of several seeds).
pub fn of(s: &Scenario, seed: Option<u64>) -> Provenance {
    let toml = s.to_toml_string();
    let hash = Sha256::digest(toml.as_bytes());
    Provenance {
        ringswarm_version: env!("CARGO_PKG_VERSION"),
        git_commit: option_env!("RINGSWARM_GIT_COMMIT"),
        scenario_sha256: hash.iter().map(|b| format!("{b:02x}")).collect(),
        scenario_toml: toml,
        seed: seed.unwrap_or(s.runtime.seed),
        command: std::env::args().collect(),
        created_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    }
}

/// Writes `dir/provenance.json` for scenario `s`.
pub fn write(dir: &Path, s: &Scenario, seed: Option<u64>) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("provenance.json");
    let text = serde_json::to_string_pretty(&of(s, seed)).context("provenance")?;
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_follows_the_resolved_scenario() {
        let a = of(&Scenario::default(), None);
        assert_eq!(a.scenario_sha256.len(), 64);
        assert_eq!(
            a.scenario_sha256,
            of(&Scenario::default(), None).scenario_sha256
        );
        let mut s = Scenario::default();
        s.control.kp = 11.0;
        assert_ne!(of(&s, None).scenario_sha256, a.scenario_sha256);
        assert_eq!(a.ringswarm_version, env!("CARGO_PKG_VERSION"));
    }
}
