//! PLACEHOLDER so the workspace builds while the preflight helper works: replace this whole file.
use ringswarm_proto::scenario::{Scenario, ScenarioError};

pub fn check(_s: &Scenario) -> Result<(), ScenarioError> {
    Ok(())
}
