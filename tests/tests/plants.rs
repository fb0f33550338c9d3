//! Robot-like plants (`plant.v_max`, `plant.model = "second-order"`, `plant.actuation_noise`):
//! saturation checked tick by tick from the recorded motion, the lag's limit τ → 0, noise
//! reproducible by seed, and `experiment robustness --quick` end to end.
use ringswarm::engine::{initial_layout, run_inprocess, run_inprocess_traced};
use ringswarm::report::RunRecord;
use ringswarm_model::ring::wrap;
use ringswarm_proto::scenario::Scenario;
use std::path::PathBuf;
use std::process::{Command, Output};

fn scenario(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::from_sources(None, &sets).expect("scenario")
}

fn run(sets: &[&str]) -> RunRecord {
    run_inprocess(&scenario(sets), &mut |_| {}).expect("run")
}

fn ringswarm(args: &[&str]) -> Output {
    let bin = ringswarm_launch::processes::binary("ringswarm").expect("ringswarm binary");
    Command::new(bin)
        .args(args)
        .output()
        .expect("run ringswarm")
}

fn out_dir(name: &str) -> PathBuf {
    ringswarm_tests::fresh_dir("plants", name)
}

/// Every agent at every tick: x(k+1) − x(k) − dt·v_world is the applied command's step and
/// never longer than dt·v_max, while the law demanded more (K_p = 100 from an even start, a
/// disturbance moving the world).
#[test]
fn saturation_holds_for_every_agent_at_every_tick() {
    let v_max = 0.4;
    let vm = format!("plant.v_max={v_max}");
    let s = scenario(&[
        "swarm.agents=40",
        "control.kp=100",
        "plant.t_final=1",
        "disturbance.amplitude=0.3",
        "disturbance.t_on=0.5",
        &vm,
    ]);
    let dt = s.plant.dt;
    let (mut xs, _) = initial_layout(&s);
    let (mut ticks, mut clamped, mut worst) = (0u64, 0u64, 0.0f64);
    let mut world_moved = false;
    let rec = run_inprocess_traced(&s, &mut |k, agents| {
        ticks += 1;
        for a in agents {
            let m = a.last_motion();
            let i = a.id() as usize;
            let step = wrap(a.x() - xs[i] - dt * m.v_world);
            worst = worst.max(step.abs() / dt);
            assert!(
                step.abs() <= dt * v_max * (1.0 + 1e-9),
                "agent {i} tick {k}: moved {step:e} beyond the world's, more than dt·v_max"
            );
            assert!(m.applied.abs() <= v_max, "agent {i} tick {k}: {m:?}");
            if m.demanded.abs() > v_max {
                clamped += 1;
                assert_eq!(m.applied, v_max.copysign(m.demanded), "{m:?}");
            }
            world_moved |= m.v_world.abs() > 0.1;
            xs[i] = a.x();
        }
    })
    .expect("run");
    assert_eq!(ticks, 1000);
    // the limit was reached: without saturation the steps above would be longer
    assert!(clamped > 1000, "{clamped} clamped agent-ticks");
    assert!(worst > 0.99 * v_max, "fastest own motion {worst}");
    assert!(world_moved, "the world velocity was never on");
    let sm = &rec.summary;
    assert!(sm.max_command > v_max, "{}", sm.max_command);
    let frac = clamped as f64 / (ticks * 40) as f64;
    assert!(
        (sm.saturated_fraction - frac).abs() < 1e-12,
        "{} vs {frac}",
        sm.saturated_fraction
    );
    // and the same run unsaturated demands that speed and is not clamped
    let free = run(&[
        "swarm.agents=40",
        "control.kp=100",
        "plant.t_final=1",
        "disturbance.amplitude=0.3",
        "disturbance.t_on=0.5",
    ]);
    assert_eq!(free.summary.saturated_fraction, 0.0);
    assert!(free.summary.max_command > v_max);
}

fn max_gap(a: &[(u32, f64)], b: &[(u32, f64)]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            assert_eq!(p.0, q.0);
            wrap(p.1 - q.1).abs()
        })
        .fold(0.0, f64::max)
}

#[test]
fn the_second_order_plant_approaches_the_kinematic_run_as_tau_shrinks() {
    let base = ["swarm.agents=40", "control.kp=10", "plant.t_final=1"];
    let kin = run(&base);
    let mut gaps = Vec::new();
    for tau in ["0.1", "0.03", "0.01", "0.003", "0.001", "0.0001"] {
        let t = format!("plant.tau={tau}");
        let mut sets = base.to_vec();
        sets.extend(["plant.model=second-order", t.as_str()]);
        let lag = run(&sets);
        gaps.push((
            tau,
            max_gap(&kin.summary.final_positions, &lag.summary.final_positions),
            (lag.summary.final_kl - kin.summary.final_kl).abs(),
        ));
    }
    for w in gaps.windows(2) {
        assert!(w[1].1 < w[0].1, "positions: {gaps:?}");
        assert!(w[1].2 < w[0].2, "final KL: {gaps:?}");
    }
    // τ = 0.1 is a visible lag at K_p = 10; τ = dt is within a small fraction of it, and
    // τ = dt/10 (e^{−dt/τ} = e^{−10}) is the kinematic run up to rounding's growth
    assert!(gaps[0].1 > 1e-3, "{gaps:?}");
    assert!(gaps[4].1 < gaps[0].1 / 20.0, "{gaps:?}");
    assert!(gaps[5].1 < 1e-3 * gaps[0].1, "{gaps:?}");
}

#[test]
fn noisy_runs_are_bit_identical_per_seed_and_differ_across_seeds() {
    let noisy = |seed: &str| {
        run(&[
            "swarm.agents=30",
            "plant.t_final=0.5",
            "plant.actuation_noise=0.3",
            "plant.sensing_noise=0.02",
            seed,
        ])
    };
    let bits = |r: &RunRecord| -> Vec<u64> {
        r.summary
            .final_positions
            .iter()
            .map(|p| p.1.to_bits())
            .chain(r.summary.kl.iter().map(|p| p[1].to_bits()))
            .collect()
    };
    let a = noisy("runtime.seed=7");
    assert_eq!(bits(&a), bits(&noisy("runtime.seed=7")));
    let b = noisy("runtime.seed=8");
    assert_ne!(bits(&a), bits(&b));
    // different in every agent, not in one draw
    let differ = a
        .summary
        .final_positions
        .iter()
        .zip(&b.summary.final_positions)
        .filter(|(p, q)| p.1 != q.1)
        .count();
    assert_eq!(differ, 30);
}

#[test]
fn experiment_robustness_quick_writes_its_bands_plots_and_thresholds() {
    let out = out_dir("robustness");
    let o = ringswarm(&[
        "experiment",
        "robustness",
        "--quick",
        "--seeds",
        "2",
        "--jobs",
        "2",
        "--quiet",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    for h in [
        "plant.v_max",
        "plant.tau",
        "plant.actuation_noise",
        "K_p·τ",
        "rejected",
    ] {
        assert!(table.contains(h), "{h} missing from\n{table}");
    }
    let text = std::fs::read_to_string(out.join("results.json")).expect("results.json");
    let r: serde_json::Value = serde_json::from_str(&text).expect("results.json parses");
    assert_eq!(r["experiment"], "robustness");
    assert_eq!(r["seeds"], 2);
    let cases = r["cases"].as_array().expect("cases");
    // baseline 4 points, each key 4 × 2 values
    assert_eq!(cases.len(), 4 + 3 * 8);
    for c in cases {
        for p in [
            "kp",
            "ki",
            "delta",
            "d_hat",
            "g",
            "l",
            "scale",
            "sensing_margin",
            "controller",
        ] {
            assert!(!c["params"][p].is_null(), "params.{p}: {c}");
        }
        assert!(c["final_kl"].as_f64().is_some_and(f64::is_finite), "{c}");
        assert!(c["kl_at_3"].as_f64().is_some(), "{c}");
        for band in ["final_kl_band", "final_w1_band"] {
            let b = &c[band];
            assert_eq!(b["n"], 2, "{band}: {c}");
            let (lo, m, hi) = (
                b["ci_lo"].as_f64().expect("ci_lo"),
                b["mean"].as_f64().expect("mean"),
                b["ci_hi"].as_f64().expect("ci_hi"),
            );
            assert!(lo <= m && m <= hi, "{band}: {b}");
        }
        assert_eq!(c["initial"], "random-uniform");
        assert_eq!(c["seeds"], 2);
    }
    let section = |s: &str| cases.iter().filter(|c| c["section"] == s).count();
    assert_eq!(
        [
            section("baseline"),
            section("v_max"),
            section("tau"),
            section("actuation_noise")
        ],
        [4, 8, 8, 8]
    );
    // saturation is reported where it is on, the lag's K_p·τ where it is
    for c in cases.iter().filter(|c| c["section"] == "v_max") {
        let v = c["plant"]["v_max"].as_f64().expect("v_max");
        assert_eq!(c["value"].as_f64(), Some(v));
        let f = c["saturated_fraction"].as_f64().expect("fraction");
        assert!((0.0..=1.0).contains(&f), "{c}");
        if v < 1.0 {
            assert!(f > 0.0, "{c}");
        }
    }
    for c in cases.iter().filter(|c| c["section"] == "tau") {
        let kt = c["kp_tau"].as_f64().expect("kp_tau");
        let want =
            c["params"]["kp"].as_f64().expect("kp") * c["plant"]["tau"].as_f64().expect("tau");
        assert!((kt - want).abs() < 1e-12, "{c}");
    }
    let sat = r["saturation"].as_array().expect("saturation");
    assert_eq!(sat.len(), 2 * 2 * 3);
    assert_eq!(r["thresholds"].as_array().expect("thresholds").len(), 4);
    for c in sat {
        assert!(
            c["max_command_after_on"].as_f64().is_some_and(|u| u > 0.0),
            "{c}"
        );
        assert!(c["rejected"].is_boolean(), "{c}");
    }
    for p in [
        "robustness-v_max",
        "robustness-tau",
        "robustness-actuation_noise",
        "robustness-disturbance-v_max",
    ] {
        for ext in ["png", "svg"] {
            assert!(out.join(format!("{p}.{ext}")).exists(), "{p}.{ext}");
        }
    }
    // the sweeps are the library's: their run files and summaries are there
    for s in ["baseline", "v_max", "tau", "actuation_noise"] {
        assert!(
            out.join("sweeps").join(s).join("summary.csv").exists(),
            "{s}"
        );
        assert!(
            out.join("sweeps").join(s).join("runs.parquet").exists(),
            "{s}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn robustness_flags_are_checked_and_refused_elsewhere() {
    let o = ringswarm(&["experiment", "robustness", "--seeds", "0", "--quick"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--seeds"));
    let o = ringswarm(&["experiment", "delay", "--seeds", "3"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--seeds") && err.contains("robustness"),
        "{err}"
    );
}
