//! What each injected fault did (ARCHITECTURE.md: faults; README: CLI `faults: [{spec, applied_at, effect}]`): the
//! signals the launcher sent, what the coordinator noticed and when, and the KL and
//! mass-coordinate error around it, from the run's monitor series.
use crate::fault::{FaultSpec, Planned, Step};
use ringswarm_coordinator::coordinator::Observation;
use ringswarm_coordinator::report::AgentEvent;
use serde::Serialize;
use std::time::Instant;

/// Re-converged: KL stays within this factor of the value it settles at…
pub(crate) const RECONVERGED_FACTOR: f64 = 1.1;
/// …or this much above it, whichever is larger (a converged KL of ~0.01 moves by noise).
pub(crate) const RECONVERGED_SLACK: f64 = 1e-3;

/// One fault's outcome.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FaultEffect {
    /// "t=2.000 SIGKILL agent 3", in order.
    pub signals: Vec<String>,
    /// Agents the fault hit.
    pub agents: Vec<u32>,
    /// What the coordinator concluded: dead | straggler | restarted (missing, and a new
    /// process for the id is already alive) | resumed (a new coordinator took over) | held (a
    /// stopped coordinator: the agents held) | none.
    pub detected_as: String,
    /// Scenario time of that conclusion, and wall ms from the first signal to it.
    pub detected_at: Option<f64>,
    pub detection_ms: Option<f64>,
    /// N_live right after detection.
    pub live_after: Option<u32>,
    /// Scenario time at which the agents answered again (joined or rejoined).
    pub rejoined_at: Option<f64>,
    /// KL at the last sample before the fault, its maximum until the next fault (or the end),
    /// and at the end of the run.
    pub kl_before: Option<f64>,
    pub kl_peak: Option<f64>,
    pub kl_after: Option<f64>,
    /// First sample after the peak from which KL stays ≤ max(1.1·K, K + 0.001), K the KL where
    /// the fault's window ends (the next fault, or the end of the run).
    pub reconverged_at: Option<f64>,
    /// max |n_i − n_i^exact| over the ticks after the fault, and the first sample from which it
    /// stayed 0 (`None`: it never went wrong, or was never repaired).
    pub mass_err_peak: i64,
    pub mass_repaired_at: Option<f64>,
}

/// A coordinator report about agents, as the launcher received it.
#[derive(Debug, Clone)]
pub struct Noticed {
    pub event: AgentEvent,
    pub ids: Vec<u32>,
    pub t: f64,
    pub n_live: u32,
    pub at: Instant,
}

/// Everything the supervisor saw of the faults, turned into [`FaultEffect`]s at the end.
#[derive(Debug, Default)]
pub struct FaultLog {
    /// (planned step, wall time it was applied).
    applied: Vec<(Planned, Instant)>,
    noticed: Vec<Noticed>,
    /// (scenario time, wall time) of each coordinator take-over.
    resumed: Vec<(f64, Instant)>,
}

impl FaultLog {
    pub fn applied(&mut self, p: Planned) {
        tracing::warn!("fault: t={:.3} {}", p.t, p.step);
        self.applied.push((p, Instant::now()));
    }

    pub fn noticed(&mut self, n: Noticed) {
        self.noticed.push(n);
    }

    pub fn resumed(&mut self, t: f64) {
        self.resumed.push((t, Instant::now()));
    }

    /// One (scenario time of the first signal — `None` if the fault was never applied, e.g.
    /// the run ended first —, effect) per spec, in spec order.
    pub fn effects(
        &self,
        specs: &[FaultSpec],
        series: &[Observation],
    ) -> Vec<(Option<f64>, FaultEffect)> {
        (0..specs.len())
            .map(|f| {
                let at = self
                    .applied
                    .iter()
                    .find(|(p, _)| p.fault == f)
                    .map(|(p, _)| p.t);
                (at, self.effect_of(f, specs, series))
            })
            .collect()
    }

    fn effect_of(&self, f: usize, specs: &[FaultSpec], series: &[Observation]) -> FaultEffect {
        let steps: Vec<&(Planned, Instant)> =
            self.applied.iter().filter(|(p, _)| p.fault == f).collect();
        let mut e = FaultEffect {
            detected_as: "none".into(),
            ..FaultEffect::default()
        };
        let Some(&&(first, first_at)) = steps.first() else {
            return e;
        };
        e.signals = steps
            .iter()
            .map(|(p, _)| format!("t={:.3} {}", p.t, p.step))
            .collect();
        let mut agents: Vec<u32> = steps.iter().filter_map(|(p, _)| agent_of(p.step)).collect();
        agents.sort_unstable();
        agents.dedup();
        let coordinator = agents.is_empty();
        e.agents = agents.clone();
        let hits = |n: &Noticed| n.ids.iter().any(|i| agents.binary_search(i).is_ok());
        let stop_only = steps
            .iter()
            .all(|(p, _)| matches!(p.step, Step::StopCoordinator | Step::ContCoordinator));
        if coordinator && stop_only {
            // nobody detects a stopped coordinator: the agents hold until it runs again
            e.detected_as = "held".into();
        } else if coordinator {
            if let Some(&(t, at)) = self.resumed.iter().find(|(_, at)| *at >= first_at) {
                e.detected_as = "resumed".into();
                e.detected_at = Some(t);
                e.detection_ms = Some(at.duration_since(first_at).as_secs_f64() * 1e3);
            }
        } else if let Some(n) = self.noticed.iter().find(|n| {
            n.at >= first_at
                && matches!(
                    n.event,
                    AgentEvent::Dead | AgentEvent::Straggler | AgentEvent::Restarted
                )
                && hits(n)
        }) {
            e.detected_as = match n.event {
                AgentEvent::Dead => "dead",
                AgentEvent::Restarted => "restarted",
                _ => "straggler",
            }
            .into();
            e.detected_at = Some(n.t);
            e.detection_ms = Some(n.at.duration_since(first_at).as_secs_f64() * 1e3);
            e.live_after = Some(n.n_live);
        }
        if !coordinator {
            e.rejoined_at = self
                .noticed
                .iter()
                .rev()
                .find(|n| {
                    n.at >= first_at
                        && matches!(n.event, AgentEvent::Joined | AgentEvent::Rejoined)
                        && hits(n)
                })
                .map(|n| n.t);
        }
        // the KL window: from the fault to the next fault's start (or the end)
        let t0 = first.t;
        let next = specs
            .iter()
            .enumerate()
            .filter(|&(g, _)| g != f)
            .filter_map(|(g, _)| {
                self.applied
                    .iter()
                    .find(|(p, _)| p.fault == g)
                    .map(|(p, _)| p.t)
            })
            .filter(|&t| t > t0)
            .fold(f64::INFINITY, f64::min);
        e.kl_before = series.iter().rev().find(|o| o.t <= t0).map(|o| o.kl);
        let window: Vec<&Observation> = series.iter().filter(|o| o.t > t0 && o.t <= next).collect();
        let peak = window
            .iter()
            .copied()
            .filter(|o| o.kl.is_finite())
            .max_by(|a, b| a.kl.total_cmp(&b.kl));
        e.kl_peak = peak.map(|o| o.kl);
        e.kl_after = series.last().map(|o| o.kl);
        // settled: from here on KL stays within 10 % (or 0.001) of where the window ends —
        // not of the pre-fault value, since a smaller swarm settles higher (a rougher KDE)
        if let (Some(peak), Some(end)) = (peak, window.last()) {
            let bound = (RECONVERGED_FACTOR * end.kl).max(end.kl + RECONVERGED_SLACK);
            let after_peak: Vec<&&Observation> = window.iter().filter(|o| o.t >= peak.t).collect();
            let last_above = after_peak.iter().rposition(|o| o.kl > bound);
            e.reconverged_at = match last_above {
                None => after_peak.first().map(|o| o.t),
                Some(i) => after_peak.get(i + 1).map(|o| o.t),
            };
        }
        // the per-tick error (window maxima), not only the error at the samples: the relay
        // repairs within a few ticks
        e.mass_err_peak = window
            .iter()
            .map(|o| o.mass_err.max(o.mass_err_window))
            .max()
            .unwrap_or(0);
        let from = e.detected_at.unwrap_or(t0);
        let settled = window
            .iter()
            .rposition(|o| o.mass_err_window > 0 || o.mass_err > 0);
        e.mass_repaired_at = match settled {
            None => None,
            Some(i) => window.get(i + 1).filter(|o| o.t > from).map(|o| o.t),
        };
        e
    }
}

fn agent_of(s: Step) -> Option<u32> {
    match s {
        Step::KillAgent(i) | Step::StopAgent(i) | Step::ContAgent(i) | Step::SpawnAgent(i) => {
            Some(i)
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(t: f64, kl: f64, window: i64, n_live: u32) -> Observation {
        Observation {
            tick: (t * 1000.0).round() as u64,
            t,
            kl,
            min_gap: 0.1,
            mass_err: 0,
            mass_err_window: window,
            n_live,
            l2: 0.0,
            w1: 0.0,
        }
    }

    #[test]
    fn a_death_is_measured_from_the_series_and_the_reports() {
        let spec: FaultSpec = "kill:agent=3@2.0".parse().expect("spec");
        let mut log = FaultLog::default();
        log.applied(Planned {
            t: 2.0,
            step: Step::KillAgent(3),
            fault: 0,
        });
        log.noticed(Noticed {
            event: AgentEvent::Dead,
            ids: vec![3],
            t: 2.0,
            n_live: 9,
            at: Instant::now(),
        });
        // before, a peak, a slow settling above the old level, then flat
        let series = [
            obs(1.9, 0.010, 0, 10),
            obs(2.0, 0.010, 0, 10),
            obs(2.1, 0.050, 4, 9),
            obs(2.2, 0.030, 1, 9),
            obs(2.3, 0.0125, 0, 9),
            obs(2.4, 0.0121, 0, 9),
            obs(2.5, 0.0120, 0, 9),
        ];
        let out = log.effects(std::slice::from_ref(&spec), &series);
        let (at, e) = &out[0];
        assert_eq!(*at, Some(2.0));
        assert_eq!(e.detected_as, "dead");
        assert_eq!((e.detected_at, e.live_after), (Some(2.0), Some(9)));
        assert_eq!((e.kl_before, e.kl_peak), (Some(0.010), Some(0.050)));
        // settles at 0.0120: within max(10 %, 0.001) from t = 2.3 on, though above 0.010
        assert_eq!(e.reconverged_at, Some(2.3));
        assert_eq!((e.mass_err_peak, e.mass_repaired_at), (4, Some(2.3)));
    }

    #[test]
    fn a_fault_never_applied_has_no_effect() {
        let spec: FaultSpec = "stop:agent=1@5.0..5.5".parse().expect("spec");
        let out = FaultLog::default().effects(&[spec], &[obs(1.0, 0.1, 0, 4)]);
        assert_eq!(out[0].0, None);
        assert_eq!(out[0].1.detected_as, "none");
        assert!(out[0].1.signals.is_empty());
    }
}
