//! The Zenoh key expressions of a run: everything lives under `ringswarm/<run>/`, so runs (and
//! a rogue client's guesses at other runs) never share a key.

/// `ringswarm/<run>/welcome`: the hub's queryable; a remote bridge asks it for the run's shape,
/// parameters and the agent ids it is to host.
pub fn welcome(run: &str) -> String {
    format!("ringswarm/{run}/welcome")
}

/// `ringswarm/<run>/down`: hub → remote hosts, one [`crate::wire::Down`] per tick.
pub fn down(run: &str) -> String {
    format!("ringswarm/{run}/down")
}

/// `ringswarm/<run>/up`: remote hosts → hub, [`crate::wire::Up`] batches of states.
pub fn up(run: &str) -> String {
    format!("ringswarm/{run}/up")
}

/// `ringswarm/<run>/alive`: the remote bridge's Zenoh liveliness token. Zenoh withdraws it when
/// that bridge's session ends (its process died, its TCP connection closed, or its lease of
/// 10 s expired), which is how the hub learns that the host is gone.
pub fn alive(run: &str) -> String {
    format!("ringswarm/{run}/alive")
}
