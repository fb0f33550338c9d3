//! The paper's experiments (README: experiments) in the count scale: the local law against the
//! paper-grid reference, with the oracle mass coordinate and with the default relay, and the
//! paper's claims.
//!
//! One test function so the ~80 runs are shared (run on all cores by `run_cases`).
use ringswarm::experiment::{cases, run_cases, Case, CaseResult, ExperimentName};
use ringswarm::reference::{run_paper_grid_with, Gauge};
use ringswarm_proto::scenario::{ControllerKind, MassCoordinate, Scale};
use std::collections::HashMap;

/// Cases where the gauge of (ρU)_x = −q matters: the local law pins the flux at the cut to the
/// target's (it cannot know the global ∫U), the reference picks ∫U = 0. Measured: the
/// reference run with the cut gauge agrees with the local law to < 0.5 % on these (3.8 % for
/// G = L = 0.1), checked in 1b.
const GAUGE_SENSITIVE: &[&str] = &[
    "kp=10 delta=0.2pi",
    "kp=10 d=0.5pi",
    "kp=10 d=1.5pi",
    "G=L=0.1",
];

/// The local law with the oracle mass coordinate (the law alone): every tolerance above the
/// default 5 % of final KL, and its reason (the bound leaves ~1.4× room over the measured gap).
const WIDER: &[(&str, f64, &str)] = &[
    (
        "kp=10 delta=0.2pi",
        0.15,
        "gauge: the zero-mean-velocity reference vs the cut's flux (measured 10.4 %)",
    ),
    (
        "kp=10 d=0.5pi",
        0.40,
        "gauge under a disturbance: the reference's ∫U = 0 absorbs part of d̂ (measured 28.4 %)",
    ),
    (
        "kp=10 d=1.5pi",
        0.10,
        "gauge under a disturbance (measured 5.2 %)",
    ),
];

/// The default law (the relay mass coordinate): every tolerance above 5 %, and its reason. The
/// relay's final KL equals the oracle's on every case to 6 digits (measured; its count is exact
/// throughout on every case but K_p = 1000 with Δ < π, whose largest count errors are 41–84),
/// so the gaps and their reasons are the oracle's.
const WIDER_RELAY: &[(&str, f64, &str)] = &[
    (
        "kp=10 delta=0.2pi",
        0.15,
        "gauge, as with the oracle (measured 10.4 %, the relay's KL equal to the oracle's)",
    ),
    (
        "kp=10 d=0.5pi",
        0.40,
        "gauge under a disturbance, as with the oracle (measured 28.4 %)",
    ),
    (
        "kp=10 d=1.5pi",
        0.10,
        "gauge under a disturbance, as with the oracle (measured 5.2 %)",
    ),
];

/// The tolerance of a case (by name prefix) in `wider`, and why.
fn tolerance(wider: &[(&str, f64, &'static str)], base: &str) -> (f64, &'static str) {
    wider
        .iter()
        .find(|(prefix, _, _)| base.starts_with(prefix))
        .map_or((0.05, "default"), |&(_, tol, why)| (tol, why))
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn local_law_matches_the_reference_and_the_paper_claims_hold() {
    let all = cases(ExperimentName::All, Scale::Count, &[]).expect("cases");
    // local cases with the oracle mass coordinate, next to the paper-grid ones
    let mut runs: Vec<Case> = Vec::new();
    for c in &all {
        if c.name.ends_with("m=0") {
            continue;
        }
        let mut c: Case = c.clone();
        if c.scenario.control.controller == ControllerKind::Local {
            c.scenario.control.mass_coordinate = MassCoordinate::Oracle;
            c.name = c.name.replace(" local", " oracle");
        }
        runs.push(c);
    }
    // the relay (default) local runs, for the claims and the relay check
    for c in &all {
        if c.scenario.control.controller == ControllerKind::Local && !c.name.ends_with("m=0") {
            runs.push(c.clone());
        }
    }
    let results = run_cases(&runs, &|_| {}).expect("runs");
    let by: HashMap<(String, String), &CaseResult> = results
        .iter()
        .map(|r| ((r.experiment.clone(), r.name.clone()), r))
        .collect();
    let get = |e: &str, n: &str| -> f64 {
        by.get(&(e.to_string(), n.to_string()))
            .unwrap_or_else(|| panic!("missing case {e} / {n}"))
            .final_kl
    };

    // 1. the local law vs paper-grid, with the oracle mass coordinate (the law alone) and with
    // the default relay: 5 % of final KL, wider only where `WIDER` / `WIDER_RELAY` say why
    let mut failures = Vec::new();
    for (suffix, label, wider) in [
        (" oracle", "oracle", WIDER),
        (" local", "relay", WIDER_RELAY),
    ] {
        for r in results.iter().filter(|r| r.name.ends_with(suffix)) {
            let base = r.name.trim_end_matches(suffix);
            let grid = get(&r.experiment, &format!("{base} paper-grid"));
            let (tol, why) = tolerance(wider, base);
            let d = rel(r.final_kl, grid);
            if d > tol {
                failures.push(format!(
                    "{} {base}: {} {:.4} vs grid {grid:.4} ({:.1} %, allowed {:.0} %: {why})",
                    r.experiment,
                    label,
                    r.final_kl,
                    d * 100.0,
                    tol * 100.0
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "local vs paper-grid:\n{}",
        failures.join("\n")
    );

    // 1a. the relay costs nothing measurable against the oracle count: final KL within 1 %
    // (measured: equal to 6 digits on every case)
    for r in results.iter().filter(|r| r.name.ends_with(" local")) {
        let base = r.name.trim_end_matches(" local");
        let oracle = get(&r.experiment, &format!("{base} oracle"));
        assert!(
            rel(r.final_kl, oracle) < 0.01,
            "{} {base}: relay {} vs oracle {oracle}",
            r.experiment,
            r.final_kl
        );
    }

    // 1b. on the gauge-sensitive cases the cut-gauge reference agrees to 5 %
    for c in all.iter().filter(|c| {
        c.scenario.control.controller == ControllerKind::PaperGrid
            && GAUGE_SENSITIVE.iter().any(|g| c.name.starts_with(g))
    }) {
        let rec = run_paper_grid_with(&c.scenario, Gauge::Cut, &mut |_| {}).expect("cut gauge run");
        let base = c.name.trim_end_matches(" paper-grid");
        let local = get(c.experiment, &format!("{base} oracle"));
        assert!(
            rel(local, rec.summary.final_kl) < 0.05,
            "{base}: local {local} vs cut-gauge reference {}",
            rec.summary.final_kl
        );
    }

    // 2. the relay equals the exact count when nobody crosses the cut (Δ = 0.1π)
    let relay = by[&(
        "limited-sensing".to_string(),
        "kp=10 delta=0.1pi local".to_string(),
    )];
    assert_eq!(relay.mass_coord_error_max, 0, "relay error at Δ = 0.1π");

    // 3. the paper's claims (relay, the default law)
    let ls = |kp: &str, d: &str| get("limited-sensing", &format!("kp={kp} delta={d} local"));
    assert!(
        ls("10", "1pi") < ls("10", "0.1pi"),
        "K_p = 10: full sensing must beat Δ = 0.1π"
    );
    for kp in ["100", "1000"] {
        let v: Vec<f64> = ["0.1pi", "0.2pi", "0.4pi", "0.7pi", "1pi"]
            .iter()
            .map(|d| ls(kp, d))
            .collect();
        let (lo, hi) = v
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(
            (hi - lo) / lo < 0.10,
            "K_p = {kp}: KL across Δ {v:?} differs by ≥ 10 %"
        );
    }
    for d in ["0.5pi", "1.5pi"] {
        let k10 = get("disturbance", &format!("kp=10 d={d} local"));
        let k100 = get("disturbance", &format!("kp=100 d={d} local"));
        assert!(
            k100 < k10,
            "d̂ = {d}: K_p = 100 ({k100}) must beat K_p = 10 ({k10})"
        );
    }
    for case in ["delta=0.1pi", "G=L=0.9"] {
        let off = get("integral", &format!("{case} ki=0 local"));
        let on = get("integral", &format!("{case} ki=0.1 local"));
        assert!(on <= off, "{case}: integral action raised KL {off} -> {on}");
    }
}
