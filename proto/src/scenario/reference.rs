//! The scenario keys as a reference table: for every key of [`Scenario::KEYS`] its type, its
//! default (read from [`Scenario::default`]), the values it allows (read from the validator
//! itself, by probing it with values outside every range) and what it means. The user guide's
//! key table (`docs/guide/scenario.md`) is rendered from [`keys`], so it cannot drift from the
//! code that checks a scenario.

use super::{Scenario, ScenarioError};

/// One row of the key table.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyRef {
    /// The dotted key, as in `--set KEY=VALUE`.
    pub key: &'static str,
    /// `integer`, `number`, `angle`, `string`, `one of …`, `list`.
    pub kind: String,
    /// The default, as TOML would write it (`unset` where there is none).
    pub default: String,
    /// What the validator allows, in its own words.
    pub allowed: String,
    /// What the key does.
    pub meaning: &'static str,
}

/// Keys whose values are angles: radians, or a string with `pi`.
pub const ANGLE_KEYS: &[&str] = &[
    "swarm.cluster_mu",
    "target.mu",
    "target.omega",
    "control.delta",
    "disturbance.amplitude",
];

/// What each key does (the one part of the table that is prose).
pub const MEANINGS: &[(&str, &str)] = &[
    ("name", "names the output directory, `runs/<UTC timestamp>-<name>`"),
    ("swarm.agents", "N, the number of agents at launch"),
    ("swarm.scale", "`count`: w = 1 (∫ρ = N, the paper's); `mean-field`: w = 1/N (∫ρ = 1)"),
    ("swarm.late_join", "how many agents (the highest ids) start late, at their slot of the initial layout"),
    ("swarm.late_join_at", "when the late agents start (scenario time; checked when `swarm.late_join` > 0)"),
    ("swarm.initial", "where the agents start, drawn from `runtime.seed` by counter-based draws (the same swarm in every engine, transport and host)"),
    ("swarm.jitter", "`jittered`: each agent moved uniformly within ±½·jitter·2π/N of its even slot"),
    ("swarm.cluster_mu", "`clustered`: the centre μ of the von Mises draws"),
    ("swarm.cluster_k", "`clustered`: the concentration k of the von Mises draws (0: uniform)"),
    ("swarm.file", "`file`: a CSV of positions in radians, one agent per line in id order (`id,x` lines and a header allowed), relative to the scenario file"),
    ("swarm.positions", "`file`: the positions read from `swarm.file` (or given inline), one per agent; a run's `scenario.toml` carries them"),
    ("plant.dt", "the forward-Euler step dt"),
    ("plant.t_final", "t_f, the simulated duration; t_f/dt is at most 10⁸ ticks"),
    ("plant.kernel.g", "G of the true Morse kernel f(z) = sign(z)[−G e^{−|z|/L} + e^{−|z|}]"),
    ("plant.kernel.l", "L of the true Morse kernel f"),
    ("plant.v_max", "the commanded velocity u_i is saturated to [−v_max, v_max] (the world velocity is nature's and is not)"),
    ("plant.model", "`kinematic`: ẋ_i = v_world + u_i; `second-order`: v̇_i = (u_i − v_i)/τ, integrated exactly over a step"),
    ("plant.tau", "τ of the `second-order` model"),
    ("plant.actuation_noise", "σ_a: x_i += σ_a √dt ξ each tick, ξ ~ N(0, 1) drawn from (`runtime.seed`, agent, tick)"),
    ("plant.sensing_noise", "σ_s: each perceived neighbour position is x_j + σ_s ξ, drawn per (observer, observed, tick); the local law's sensors only"),
    ("target.kind", "the desired density ρ^d"),
    ("target.mu", "the von Mises mean μ"),
    ("target.k", "the von Mises concentration k"),
    ("target.modes", "`multi-von-mises`: `[[mu, k, weight], …]`, weight > 0"),
    ("target.omega", "`moving`: the rotation rate ω, μ(t) = μ + ωt"),
    ("control.kp", "K_p (forward Euler of the −K_p e mode is unstable for dt·K_p ≥ 2)"),
    ("control.ki", "K_i, the integral gain"),
    ("control.integral_limit", "λ, the anti-windup bound of the local law's integral, |I_i| ≤ λ·w·N (`inf`: none); the paper-grid reference integrates unbounded"),
    ("control.delta", "Δ, the sensing half-width"),
    ("control.sigma", "σ, the KDE bandwidth (κ = 1/σ²)"),
    ("control.controller", "`local`: the per-agent law; `paper-grid`: the centralised reference (in-process only)"),
    ("control.mass_coordinate", "how agents learn n_i: `relay` (local) or `oracle` (non-local, `local: false` in `summary.json`)"),
    ("control.sensing_margin", "m in the sensing radius r_s = Δ + mσ"),
    ("control.cut", "x_c: `target-min`, the target's minimum, or `fixed`, ±π"),
    ("control.model_kernel.g", "G of f̃, the kernel the controller believes in; unset: `plant.kernel.g`"),
    ("control.model_kernel.l", "L of f̃; unset: `plant.kernel.l`"),
    ("disturbance.amplitude", "d̂ in d = d̂·step(t − t_on), uniform in x"),
    ("disturbance.t_on", "the disturbance's switch-on time"),
    ("runtime.engine", "`processes`: one OS process per agent and a coordinator; `inprocess`: one deterministic process"),
    ("runtime.sync", "`lockstep`: the world waits for every agent each tick; `free`: everyone on their own timer (processes only)"),
    ("runtime.transport", "between processes: iceoryx2 shared memory, or Unix-domain sockets (the baseline); ignored in-process"),
    ("runtime.wakeup", "lock-step wake-ups over iceoryx2: `socket` (iceoryx2 events, one datagram per listener) or `shm` (futex words in one shared page: one wake for all N agents; one host, iceoryx2 only)"),
    ("runtime.sectors", "S, the sectors the world's state snapshots are cut into; an agent reads only the ≤ 3 its sensing arc touches. `0`: chosen from N and r_s (as many as r_s allows with 256 agents or more in each on average; one when that leaves ≤ 3)"),
    ("runtime.grid", "M, the grid of the mission fields and of the metrics"),
    ("runtime.rate_hz", "the world's and the agents' rate in `free` mode"),
    ("runtime.seed", "the seed of every random draw (layouts, noise, network effects, the victims of `agents=COUNT` faults)"),
    ("runtime.deadline_ms", "lock-step deadline per tick (wall ms); a missing agent is then checked for liveness"),
    ("runtime.coordinator_grace", "wall seconds an agent holds without a tick before it stops by itself"),
    ("runtime.max_staleness", "free mode: own steps on the same world tick before an agent holds"),
    ("runtime.agent_nice", "niceness every agent process adds to the launcher's (capped at 19), so the world runs above its agents"),
    ("runtime.world_sched", "`fifo`: the coordinator's loop under `SCHED_FIFO` (root or `CAP_SYS_NICE`; if refused the run goes on and `summary.json` `world_sched` says why)"),
    ("network.delay", "an agent perceives its neighbours as they were that many ticks ago"),
    ("network.jitter", "extra delay per (neighbour, tick), uniform in 0..=J ticks"),
    ("network.loss", "probability that a neighbour is missing from one agent's perception at one tick"),
    ("network.fields_delay", "the mission fields reach the agents that many ticks late"),
];

/// Where probing cannot reach a key's check (a text key, a list, a bound no TOML value
/// crosses, a check that applies only with another key), its allowed values in words.
const ALLOWED_IN_WORDS: &[(&str, &str)] = &[
    ("name", "non-empty, without `/`, `\\` or control characters"),
    ("swarm.file", "a path, read when `swarm.initial = \"file\"`"),
    ("swarm.positions", "one finite position per agent, with `swarm.initial = \"file\"` only"),
    ("target.modes", "`[[mu, k, weight], …]`: mu an angle, k in [0, 700], weight in (0, inf); non-empty for `multi-von-mises`"),
    ("runtime.seed", "0..=9223372036854775807 (a TOML integer)"),
    ("runtime.sectors", "0, or 1..=⌊2π/r_s⌋ (each sector at least r_s = Δ + m·σ wide), at most 64"),
    ("swarm.late_join_at", "[0, plant.t_final)"),
    ("control.model_kernel.g", "[0, 10], as `plant.kernel.g`"),
    ("control.model_kernel.l", "(0, 10], as `plant.kernel.l`"),
];

fn lookup<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut parts = key.split('.');
    let mut v = table.get(parts.next()?)?;
    for p in parts {
        v = v.as_table()?.get(p)?;
    }
    Some(v)
}

/// The variants listed by serde's "unknown variant `…`, expected one of `a`, `b`" (or
/// "expected `a` or `b`") message.
fn variants(reason: &str) -> Option<String> {
    if !reason.starts_with("unknown variant") {
        return None;
    }
    let (_, list) = reason.split_once("expected ")?;
    let list = list.trim_start_matches("one of ").trim_end_matches('.');
    Some(list.replace(" or ", ", "))
}

/// What the validator says about `key = probe`, when it rejects it with a range.
fn probe(key: &str, value: &str) -> Option<String> {
    match Scenario::from_sources(None, &[format!("{key}={value}")]) {
        Err(ScenarioError::OutOfRange {
            key: k, allowed, ..
        }) if k == key => Some(allowed),
        Err(ScenarioError::Invalid { key: k, reason }) if k == key => variants(&reason),
        _ => None,
    }
}

/// Every key of [`Scenario::KEYS`], in that order.
pub fn keys() -> Vec<KeyRef> {
    let defaults = toml::Table::try_from(Scenario::default()).unwrap_or_default();
    Scenario::KEYS
        .iter()
        .map(|&key| {
            let value = lookup(&defaults, key);
            let is_enum = matches!(value, Some(toml::Value::String(_))) && key != "name";
            let allowed = ALLOWED_IN_WORDS
                .iter()
                .find(|(k, _)| *k == key)
                .map(|(_, a)| a.to_string())
                .or_else(|| {
                    let probes: &[&str] = if is_enum {
                        &["\"?\""]
                    } else {
                        &["-1e300", "1e300", "9223372036854775807", "nan"]
                    };
                    probes.iter().find_map(|p| probe(key, p))
                })
                .unwrap_or_else(|| "any".into());
            let kind = if ANGLE_KEYS.contains(&key) {
                "angle".to_string()
            } else {
                match value {
                    Some(toml::Value::Integer(_)) => "integer".into(),
                    Some(toml::Value::Float(_)) => "number".into(),
                    Some(toml::Value::Array(_)) => "list".into(),
                    Some(toml::Value::String(_)) if is_enum => "string (one of)".into(),
                    Some(toml::Value::String(_)) => "string".into(),
                    _ if key == "swarm.file" => "string".into(),
                    _ if key == "swarm.positions" => "list".into(),
                    _ => "number".into(),
                }
            };
            let default = match value {
                Some(toml::Value::String(s)) => format!("`{s}`"),
                Some(toml::Value::Array(a)) if a.is_empty() => "`[]`".into(),
                Some(v) => format!("`{v}`"),
                None if key.starts_with("control.model_kernel.") => "the plant's".into(),
                None => "unset".into(),
            };
            let meaning = MEANINGS
                .iter()
                .find(|(k, _)| *k == key)
                .map(|(_, m)| *m)
                .unwrap_or("");
            KeyRef {
                key,
                kind,
                default,
                allowed,
                meaning,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_has_a_meaning_and_every_meaning_a_key() {
        for key in Scenario::KEYS {
            assert!(
                MEANINGS.iter().any(|(k, _)| k == key),
                "{key} has no entry in MEANINGS"
            );
        }
        for (k, _) in MEANINGS.iter().chain(ALLOWED_IN_WORDS) {
            assert!(Scenario::KEYS.contains(k), "{k} is not a scenario key");
        }
    }

    #[test]
    fn every_key_has_what_it_allows() {
        for row in keys() {
            assert_ne!(
                row.allowed, "any",
                "{}: the validator gave no range",
                row.key
            );
        }
    }

    #[test]
    fn ranges_come_from_the_validator() {
        let rows = keys();
        let get = |k: &str| rows.iter().find(|r| r.key == k).expect("key");
        assert_eq!(get("plant.dt").allowed, "(0, 0.1]");
        assert_eq!(get("swarm.agents").allowed, "1..=10000");
        assert!(get("runtime.engine").allowed.contains("`inprocess`"));
        assert_eq!(get("swarm.agents").default, "`100`");
    }
}
