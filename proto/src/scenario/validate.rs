//! Allowed ranges: every value is checked before anything starts, and the first violation is
//! reported with the key and the allowed range (`control.kp = -1: out of range, allowed …`).

use std::f64::consts::PI;
use std::fmt;

use ringswarm_model::sectors::Sectors;
use std::ops::{Bound, RangeBounds};

use super::{
    InitialKind, KernelParams, Scenario, ScenarioError, TargetKind, Transport, Wakeup, MAX_TICKS,
};
use Bound::{Excluded, Included};

fn out_of_range(key: &str, value: impl fmt::Display, allowed: impl Into<String>) -> ScenarioError {
    ScenarioError::OutOfRange {
        key: key.to_string(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// v finite and in `r`, written as an interval: `(0, 0.1]`, `[0, inf)`.
pub(crate) fn range(key: &str, v: f64, r: impl RangeBounds<f64>) -> Result<(), ScenarioError> {
    if v.is_finite() && r.contains(&v) {
        return Ok(());
    }
    let lo = match r.start_bound() {
        Included(a) => format!("[{a}"),
        Excluded(a) => format!("({a}"),
        Bound::Unbounded => "(-inf".into(),
    };
    let hi = match r.end_bound() {
        Included(b) => format!("{b}]"),
        Excluded(b) => format!("{b})"),
        Bound::Unbounded => "inf)".into(),
    };
    Err(out_of_range(key, v, format!("{lo}, {hi}")))
}

/// An integer in `lo..=hi`; `unit` follows the range in the message.
pub(crate) fn int_range(
    key: &str,
    v: u64,
    lo: u64,
    hi: u64,
    unit: &str,
) -> Result<(), ScenarioError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(out_of_range(key, v, format!("{lo}..={hi}{unit}")))
    }
}

fn finite(key: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(out_of_range(key, v, "any finite number"))
    }
}

pub(crate) fn kernel(prefix: &str, k: &KernelParams) -> Result<(), ScenarioError> {
    range(&format!("{prefix}.g"), k.g, 0.0..=10.0)?;
    range(&format!("{prefix}.l"), k.l, (Excluded(0.0), Included(10.0)))
}

fn invalid(key: &str, reason: String) -> ScenarioError {
    ScenarioError::Invalid {
        key: key.into(),
        reason,
    }
}

impl Scenario {
    /// Check every value against its allowed range; the first violation is returned.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.name.is_empty()
            || self.name.contains(['/', '\\'])
            || self.name.chars().any(char::is_control)
        {
            let why = "must be non-empty, without `/`, `\\` or control characters";
            return Err(invalid("name", format!("{:?}: {why}", self.name)));
        }
        let (s, p) = (&self.swarm, &self.plant);
        int_range("swarm.agents", s.agents as u64, 1, 10_000, "")?;
        if s.late_join >= s.agents {
            let n = s.agents;
            let allowed =
                format!("0..{n} (fewer than swarm.agents = {n}: someone must start at t = 0)");
            return Err(out_of_range("swarm.late_join", s.late_join, allowed));
        }

        range("swarm.jitter", s.jitter, 0.0..=1.0)?;
        finite("swarm.cluster_mu", s.cluster_mu)?;
        range("swarm.cluster_k", s.cluster_k, 0.0..=700.0)?;
        match (s.initial, s.positions.len()) {
            (InitialKind::File, n) if n != s.agents => {
                let from = if s.file.is_empty() {
                    String::new()
                } else {
                    format!(" (read from swarm.file {:?})", s.file)
                };
                return Err(invalid(
                    "swarm.positions",
                    format!(
                        "{n} positions{from} for swarm.agents = {}: one per agent",
                        s.agents
                    ),
                ));
            }
            (InitialKind::File, _) => {
                for (i, &x) in s.positions.iter().enumerate() {
                    finite(&format!("swarm.positions[{i}]"), x)?;
                }
            }
            (kind, n) if n > 0 => {
                return Err(invalid(
                    "swarm.positions",
                    format!("given with swarm.initial = \"{kind}\"; it is read only with \"file\""),
                ));
            }
            _ => {}
        }

        range("plant.dt", p.dt, (Excluded(0.0), Included(0.1)))?;
        range("plant.t_final", p.t_final, (Excluded(0.0), Included(1e5)))?;
        // The tick count sizes buffers: refuse it before anything is allocated from it.
        let ticks = (p.t_final / p.dt).round();
        if ticks > MAX_TICKS {
            return Err(invalid(
                "plant.dt",
                format!(
                    "{:e}: plant.t_final / plant.dt = {ticks:e} ticks, allowed at most \
                     {MAX_TICKS:e} (raise plant.dt to at least {:e} or shorten plant.t_final)",
                    p.dt,
                    p.t_final / MAX_TICKS
                ),
            ));
        }
        kernel("plant.kernel", &p.kernel)?;
        if let Some(v) = p.v_max {
            range("plant.v_max", v, (Excluded(0.0), Included(1e6)))?;
        }
        range("plant.tau", p.tau, (Excluded(0.0), Included(100.0)))?;
        range("plant.actuation_noise", p.actuation_noise, 0.0..=100.0)?;
        range("plant.sensing_noise", p.sensing_noise, 0.0..=PI)?;
        if s.late_join > 0 {
            range("swarm.late_join_at", s.late_join_at, 0.0..p.t_final)?;
        }
        self.validate_target()?;
        self.validate_control()?;
        finite("disturbance.amplitude", self.disturbance.amplitude)?;
        range("disturbance.t_on", self.disturbance.t_on, 0.0..)?;
        self.validate_runtime()
    }

    fn validate_target(&self) -> Result<(), ScenarioError> {
        let t = &self.target;
        finite("target.mu", t.mu)?;
        range("target.k", t.k, 0.0..=700.0)?;
        if t.kind == TargetKind::MultiVonMises && t.modes.is_empty() {
            let why = "must be non-empty for target.kind = \"multi-von-mises\" \
                       (a list [[mu, k, weight], …])";
            return Err(invalid("target.modes", why.into()));
        }
        for (i, [mu, k, weight]) in t.modes.iter().copied().enumerate() {
            finite(&format!("target.modes[{i}].mu"), mu)?;
            range(&format!("target.modes[{i}].k"), k, 0.0..=700.0)?;
            range(
                &format!("target.modes[{i}].weight"),
                weight,
                (Excluded(0.0), Bound::Unbounded),
            )?;
        }
        range("target.omega", t.omega, -1000.0..=1000.0)
    }

    fn validate_control(&self) -> Result<(), ScenarioError> {
        let (c, dt) = (&self.control, self.plant.dt);
        // Forward Euler on ẋ = −K_p x is stable for dt·K_p < 2.
        if !(c.kp.is_finite() && c.kp > 0.0 && dt * c.kp < 2.0) {
            let bound = if dt.is_finite() && dt > 0.0 {
                format!(" (plant.dt = {dt}, so control.kp < {})", 2.0 / dt)
            } else {
                String::new()
            };
            let allowed = format!("(0, inf) and plant.dt*control.kp < 2{bound}");
            return Err(out_of_range("control.kp", c.kp, allowed));
        }
        range("control.ki", c.ki, 0.0..)?;
        if c.integral_limit.is_nan() || c.integral_limit <= 0.0 {
            let allowed = "(0, inf] (time units: |I_i| <= control.integral_limit * w * N; \
                           inf: no anti-windup)";
            return Err(out_of_range(
                "control.integral_limit",
                c.integral_limit,
                allowed,
            ));
        }
        if !(c.delta > 0.0 && c.delta <= PI) {
            return Err(out_of_range("control.delta", c.delta, "(0, pi]"));
        }
        range("control.sigma", c.sigma, 0.02..=1.0)?;
        range("control.sensing_margin", c.sensing_margin, 0.0..=10.0)?;
        // what is not given is the plant's, checked above
        kernel("control.model_kernel", &self.model_kernel())
    }

    fn validate_runtime(&self) -> Result<(), ScenarioError> {
        let (r, n) = (&self.runtime, &self.network);
        int_range("runtime.grid", r.grid as u64, 16, 65_536, "")?;
        range("runtime.rate_hz", r.rate_hz, (Excluded(0.0), Included(1e5)))?;
        int_range(
            "runtime.seed",
            r.seed,
            0,
            i64::MAX as u64,
            " (a TOML integer)",
        )?;
        range("runtime.deadline_ms", r.deadline_ms, 1.0..=60_000.0)?;
        range(
            "runtime.coordinator_grace",
            r.coordinator_grace,
            0.5..=3600.0,
        )?;
        if r.deadline_ms >= 1e3 * r.coordinator_grace {
            return Err(invalid(
                "runtime.deadline_ms",
                format!(
                    "{} ms must be shorter than runtime.coordinator_grace = {} s: agents waiting \
                     for a tick through one deadline would give up on the coordinator",
                    r.deadline_ms, r.coordinator_grace
                ),
            ));
        }
        int_range("runtime.max_staleness", r.max_staleness, 1, 1_000_000, "")?;
        int_range("runtime.agent_nice", r.agent_nice, 0, 19, "")?;
        if r.wakeup == Wakeup::Shm && r.transport != Transport::Iceoryx2 {
            return Err(invalid(
                "runtime.wakeup",
                format!(
                    "`shm` wakes iceoryx2 agents through shared memory; with runtime.transport \
                     = {} use `socket`",
                    r.transport.as_str()
                ),
            ));
        }
        if r.sectors != 0 {
            let most = Sectors::most_for_radius(self.sensing_radius());
            let allowed = format!(
                "0 (chosen from N and r_s) or 1..={most}: {most} sectors of the ring are the most \
                 no narrower than r_s = {:.4} rad",
                self.sensing_radius()
            );
            if r.sectors > most as u64 {
                return Err(ScenarioError::OutOfRange {
                    key: "runtime.sectors".into(),
                    value: r.sectors.to_string(),
                    allowed,
                });
            }
        }
        int_range("network.delay", n.delay, 0, 10_000, " (ticks)")?;
        int_range("network.jitter", n.jitter, 0, 1_000, " (ticks)")?;
        range("network.loss", n.loss, (Included(0.0), Excluded(1.0)))?;
        int_range(
            "network.fields_delay",
            n.fields_delay,
            0,
            10_000,
            " (ticks)",
        )
    }
}
