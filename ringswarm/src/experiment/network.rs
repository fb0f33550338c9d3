//! `experiment delay` and `experiment loss`: how much sensing delay and how much loss the local
//! law survives (not part of `all`, which is the paper's set).
//!
//! Delay margin. Linearised about ρ = ρ^d with Δ = π, the law moves agent i with
//! ẋ_i ≈ −K_p E(x_i)/ρ(x_i), E = P^d − P. Its own position enters undelayed and its neighbours'
//! D ticks late: for a long-wave perturbation e of the swarm,
//!
//! ```text
//! ė(t) = −a e(t) − b e(t − τ),   a = K_p·wK(0)/ρ,  b = K_p·(1 − wK(0)/ρ),  τ = D·dt,
//! ```
//!
//! (wK(0) is the agent's own share of the KDE ρ(x_i)). With a = 0 this is the classic
//! ė = −K_p e(t − τ): the characteristic equation s + K_p e^{−sτ} = 0 has a root on the
//! imaginary axis s = iω when ω = K_p and ωτ = π/2, so it is stable iff K_p τ < π/2. With
//! a > 0 (0 ≤ r = a/b < 1) the boundary moves out to b τ = arccos(−r)/√(1 − r²).
pub mod free;

use super::{Case, CaseResult, Results};
use crate::plot::delay::{delay_plot, FreePoint};
use crate::plot::{points_plot, Series, StyledSeries, YScale};
use crate::report::RunRecord;
use anyhow::Result;
use ringswarm_proto::scenario::Scenario;
use schemars::JsonSchema;
use serde::Serialize;
use std::f64::consts::PI;
use std::path::Path;

pub(crate) const KPS: [f64; 2] = [10.0, 100.0];
pub(crate) const DELTAS: [f64; 2] = [0.2 * PI, PI];
pub(crate) const DELAYS: [u64; 8] = [0, 2, 5, 10, 20, 50, 100, 200];
pub(crate) const LOSSES: [f64; 6] = [0.0, 0.05, 0.1, 0.3, 0.5, 0.8];

/// Settled: KL over the last time unit varies by at most this fraction of its mean …
const SETTLED_SPREAD: f64 = 0.1;
/// … and ends below this (the initial evenly spaced KL is ln I₀(4) ≈ 2.4).
const SETTLED_KL: f64 = 0.1;

/// What a delay or loss case adds to its row in `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct NetworkCase {
    pub delay: u64,
    pub loss: f64,
    /// τ = delay·dt.
    pub tau: f64,
    /// K_p·τ, against the margin π/2.
    pub kp_tau: f64,
    /// max KL over t ≥ 1.
    pub max_kl_after_1: f64,
    /// max − min of KL over the last time unit (at the 0.1 sampling).
    pub kl_amplitude_last: f64,
    pub settled: bool,
}

fn name(kp: f64, delta: f64) -> String {
    format!("kp={kp} delta={}", super::pi_label(delta))
}

/// K_p × Δ × one network setting per entry of `settings`.
fn grid(experiment: &'static str, settings: &[(String, Scenario)]) -> Vec<Case> {
    let mut out = Vec::new();
    for kp in KPS {
        for delta in DELTAS {
            for (label, net) in settings {
                let case = format!("{} {label}", name(kp, delta));
                out.push(Case {
                    experiment,
                    name: case.clone(),
                    scenario: super::with(net, |s| {
                        s.control.kp = kp;
                        s.control.delta = delta;
                        s.name = format!("{experiment} {case}");
                    }),
                });
            }
        }
    }
    out
}

pub(super) fn delay_cases(b: &Scenario) -> Vec<Case> {
    let settings: Vec<(String, Scenario)> = DELAYS
        .iter()
        .map(|&d| {
            (
                format!("delay={d}"),
                super::with(b, |s| s.network.delay = d),
            )
        })
        .collect();
    grid("delay", &settings)
}

pub(super) fn loss_cases(b: &Scenario) -> Vec<Case> {
    let settings: Vec<(String, Scenario)> = LOSSES
        .iter()
        .map(|&p| (format!("loss={p}"), super::with(b, |s| s.network.loss = p)))
        .collect();
    grid("loss", &settings)
}

/// What a run's KL series says about oscillation and settling.
pub(super) struct KlStats {
    /// max KL over t ≥ 1.
    pub max_kl_after_1: f64,
    /// max − min of KL over the last time unit (at the 0.1 sampling).
    pub amplitude: f64,
    pub settled: bool,
}

/// [`KlStats`] of `rec`'s KL series.
pub(super) fn kl_stats(rec: &RunRecord) -> KlStats {
    let kl = &rec.summary.kl;
    let t_end = kl.last().map_or(0.0, |p| p[0]);
    let last: Vec<f64> = kl
        .iter()
        .filter(|p| p[0] >= t_end - 1.0 - 1e-9)
        .map(|p| p[1])
        .collect();
    let hi = last.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lo = last.iter().copied().fold(f64::INFINITY, f64::min);
    let mean = last.iter().sum::<f64>() / last.len().max(1) as f64;
    let amplitude = hi - lo;
    KlStats {
        max_kl_after_1: kl
            .iter()
            .filter(|p| p[0] >= 1.0)
            .map(|p| p[1])
            .fold(f64::NAN, f64::max),
        amplitude,
        settled: amplitude <= SETTLED_SPREAD * mean && rec.summary.final_kl <= SETTLED_KL,
    }
}

/// The network columns of a delay or loss case.
pub(super) fn network_case(s: &Scenario, rec: &RunRecord) -> NetworkCase {
    let st = kl_stats(rec);
    let tau = s.network.delay as f64 * s.plant.dt;
    NetworkCase {
        delay: s.network.delay,
        loss: s.network.loss,
        tau,
        kp_tau: s.control.kp * tau,
        max_kl_after_1: st.max_kl_after_1,
        kl_amplitude_last: st.amplitude,
        settled: st.settled,
    }
}

/// The delay margin of ė = −a e(t) − b e(t − τ) as K_p τ, for the own share r₀ = wK(0)/ρ of
/// the local density: b τ* = arccos(−r)/√(1 − r²), r = a/b = r₀/(1 − r₀); π/2 at r₀ = 0, no
/// limit once r ≥ 1.
pub fn margin_kp_tau(own_share: f64) -> f64 {
    let r = own_share / (1.0 - own_share);
    if r >= 1.0 {
        return f64::INFINITY;
    }
    (-r).acos() / (1.0 - r * r).sqrt() / (1.0 - own_share)
}

/// The delay margin at one offset from the target's centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarginPoint {
    /// |x − μ| (rad).
    pub offset: f64,
    /// ρ^d(μ + offset).
    pub rho_d: f64,
    /// The agent's own share of the KDE there, wK(0)/ρ^d.
    pub own_share: f64,
    /// [`margin_kp_tau`] of that share.
    pub kp_tau: f64,
}

/// [`margin_kp_tau`] at each of `offsets` from the von Mises target's centre of `s`: the own
/// share wK(0)/ρ^d with ρ^d = w·N·f^d (the KDE's kernel K of bandwidth `control.sigma`), so the
/// linearisation's margin is read where the swarm is dense and where it is thin.
pub fn margins(s: &Scenario, offsets: &[f64]) -> Vec<MarginPoint> {
    let own = s.w() * ringswarm_model::kde::VonMises::new(s.kappa()).peak();
    let mass = s.w() * s.swarm.agents as f64;
    offsets
        .iter()
        .map(|&offset| {
            let rho_d = mass
                * ringswarm_model::kde::VonMises::density(
                    s.target.mu + offset,
                    s.target.mu,
                    s.target.k,
                );
            MarginPoint {
                offset,
                rho_d,
                own_share: own / rho_d,
                kp_tau: margin_kp_tau(own / rho_d),
            }
        })
        .collect()
}

/// Cases drawn as space-time pictures: K_p = 100, Δ = π, the settings below.
const PICTURED: [&str; 5] = ["delay=0", "delay=20", "delay=50", "loss=0.3", "loss=0.8"];

/// Re-runs the [`PICTURED`] cases of `cases` and writes `spacetime-<case>.png/.svg` for each.
pub(super) fn spacetimes(cases: &[Case], out: &Path) -> Result<()> {
    for c in cases {
        let pictured = PICTURED
            .iter()
            .any(|p| c.name == format!("{} {p}", name(100.0, PI)));
        if !pictured {
            continue;
        }
        let rec = crate::engine::run_inprocess(&c.scenario, &mut |_| {})?;
        let stem = format!("spacetime-{}", c.name.replace([' ', '='], "_"));
        crate::plot::spacetime::for_run(&out.join(stem), &rec)?;
    }
    Ok(())
}

/// A Markdown table of a delay or loss experiment.
pub(super) fn table(res: &Results) -> String {
    let mut t = format!(
        "\n### {} ({} scale)\n\n| case | K_p·τ | final KL | max KL (t ≥ 1) | KL amplitude, last 1 | settled | max mass-coord error |\n|---|---:|---:|---:|---:|:---:|---:|\n",
        res.experiment, res.scale
    );
    for c in &res.cases {
        let Some(n) = &c.network else { continue };
        t.push_str(&format!(
            "| {} | {:.2} | {:.4} | {:.4} | {:.4} | {} | {} |\n",
            c.name,
            n.kp_tau,
            c.final_kl,
            n.max_kl_after_1,
            n.kl_amplitude_last,
            if n.settled { "yes" } else { "no" },
            c.mass_coord_error_max
        ));
    }
    if !res.free.is_empty() {
        t.push_str(&free::table(&res.free));
    }
    t
}

fn by_kp_delta(cases: &[&CaseResult]) -> Vec<(String, Vec<CaseResult>)> {
    let mut out: Vec<(String, Vec<CaseResult>)> = Vec::new();
    for c in cases {
        let key = format!(
            "K_p = {}, Δ = {}",
            c.params.kp,
            super::pi_label(c.params.delta)
        );
        match out.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push((*c).clone()),
            None => out.push((key, vec![(*c).clone()])),
        }
    }
    out
}

/// `delay`: final KL and max KL after t = 1 against K_p·τ (log–log; delay 0 is in the table),
/// with the margin K_p τ = π/2 as a dashed vertical line and the free-mode runs
/// (`res.free`) at their measured K_p·τ. `loss`: final KL and the mass-coordinate error
/// against the loss probability.
pub(super) fn plots(res: &Results, out: &Path) -> Result<()> {
    let cases: Vec<&CaseResult> = res.cases.iter().filter(|c| c.network.is_some()).collect();
    let groups = by_kp_delta(&cases);
    let title = format!("{} ({} scale)", res.experiment, res.scale);
    if res.experiment == "delay" {
        let mut series = Vec::new();
        let (mut y0, mut y1) = (f64::INFINITY, 0.0f64);
        for (key, cs) in &groups {
            let pts = |f: &dyn Fn(&CaseResult) -> f64| -> Vec<(f64, f64)> {
                cs.iter()
                    .filter_map(|c| c.network.as_ref().map(|n| (n.kp_tau, f(c))))
                    .collect()
            };
            let fin = pts(&|c| c.final_kl);
            let max = pts(&|c| c.network.as_ref().map_or(f64::NAN, |n| n.max_kl_after_1));
            for &(_, y) in fin.iter().chain(&max) {
                if y.is_finite() && y > 0.0 {
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
            series.push(StyledSeries {
                label: format!("{key}: final KL"),
                points: fin,
                dashed: false,
            });
            series.push(StyledSeries {
                label: format!("{key}: max KL, t ≥ 1"),
                points: max,
                dashed: true,
            });
        }
        let free: Vec<FreePoint> = res
            .free
            .iter()
            .map(|c| FreePoint {
                label: format!(
                    "free {} Hz, K_p = {}: final KL at K_p·τ(p50), whisker to p99",
                    c.rate_hz, c.kp
                ),
                x: c.kp_tau_p50,
                x_p99: c.kp_tau_p99,
                y: c.final_kl,
            })
            .collect();
        for p in &free {
            if p.y.is_finite() && p.y > 0.0 {
                y0 = y0.min(p.y);
                y1 = y1.max(p.y);
            }
        }
        if y1 > 0.0 {
            series.push(StyledSeries {
                label: "K_p τ = π/2 (margin of ė = −K_p e(t − τ))".to_string(),
                points: vec![(PI / 2.0, y0), (PI / 2.0, y1)],
                dashed: true,
            });
        }
        delay_plot(
            &out.join("delay"),
            &title,
            "K_p·τ (τ = delay·dt; free mode: τ = p50 latency × agent rate × dt)",
            "D_KL",
            &series,
            &free,
        )?;
    } else {
        let line = |f: &dyn Fn(&CaseResult) -> f64| -> Vec<Series> {
            groups
                .iter()
                .map(|(key, cs)| Series {
                    label: key.clone(),
                    points: cs
                        .iter()
                        .filter_map(|c| c.network.as_ref().map(|n| (n.loss, f(c))))
                        .collect(),
                })
                .collect()
        };
        points_plot(
            &out.join("loss"),
            &title,
            "loss probability",
            "final D_KL",
            &line(&|c| c.final_kl),
            YScale::Log,
        )?;
        points_plot(
            &out.join("loss-mass-error"),
            &format!("{title}: mass coordinate"),
            "loss probability",
            "max |n_i − n_i exact|",
            &line(&|c| c.mass_coord_error_max as f64),
            YScale::Linear,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_margin_is_pi_over_2_without_the_own_share_and_grows_with_it() {
        assert!((margin_kp_tau(0.0) - PI / 2.0).abs() < 1e-12);
        assert!(margin_kp_tau(0.05) > PI / 2.0);
        assert!(margin_kp_tau(0.2) > margin_kp_tau(0.05));
        assert_eq!(margin_kp_tau(0.5), f64::INFINITY);
    }

    /// The margin table of the results document (delay section), from the default scenario
    /// (count scale, N = 100, σ = 0.1, von Mises target k = 4): printed with `--nocapture`,
    /// and each documented figure checked against the code.
    #[test]
    fn the_documented_margins_are_the_default_scenarios() {
        let m = margins(&Scenario::default(), &[0.0, 0.5, 1.0]);
        for p in &m {
            eprintln!(
                "| {:.1} | {:.1} | {:.4} | {:.2} |",
                p.offset, p.rho_d, p.own_share, p.kp_tau
            );
        }
        let shown: Vec<String> = m.iter().map(|p| format!("{:.2}", p.kp_tau)).collect();
        assert_eq!(shown, ["1.72", "1.82", "3.52"], "{m:?}");
        assert_eq!(format!("{:.1}", m[0].rho_d), "76.9", "{m:?}");
    }
}
