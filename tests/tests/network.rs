//! Network effects (`network.*`): the delay and loss experiments end to end on a reduced
//! set-up, what loss and delay do to a full run, and bad values at the command line.
use ringswarm::engine::run_inprocess;
use ringswarm_proto::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ringswarm(args: &[&str]) -> Output {
    let bin = ringswarm_launch::processes::binary("ringswarm").expect("ringswarm binary");
    Command::new(bin)
        .args(args)
        .output()
        .expect("run ringswarm")
}

fn out_dir(name: &str) -> PathBuf {
    ringswarm_tests::fresh_dir("net", name)
}

fn results(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("results.json")).expect("results.json");
    serde_json::from_str(&text).expect("results.json parses")
}

fn scenario(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::from_sources(None, &sets).expect("scenario")
}

/// `experiment NAME` on N = 20, t_f = 1.2: every case of the grid, its network columns, the
/// plots and the space-time pictures.
fn experiment(name: &str, cases: usize, plots: &[&str]) -> serde_json::Value {
    let out = out_dir(name);
    let o = ringswarm(&[
        "experiment",
        name,
        "--quiet",
        "--set",
        "swarm.agents=20",
        "--set",
        "plant.t_final=1.2",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("K_p·τ") && table.contains("settled"),
        "{table}"
    );
    let r = results(&out);
    let cs = r["cases"].as_array().expect("cases");
    assert_eq!(cs.len(), cases);
    for c in cs {
        assert!(c["final_kl"].as_f64().is_some_and(f64::is_finite), "{c}");
        assert!(c["network"]["max_kl_after_1"].as_f64().is_some(), "{c}");
        assert!(c["network"]["settled"].is_boolean(), "{c}");
    }
    for p in plots {
        assert!(out.join(format!("{p}.png")).exists(), "{p}.png");
        assert!(out.join(format!("{p}.svg")).exists(), "{p}.svg");
    }
    let pictures = std::fs::read_dir(&out)
        .expect("out dir")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("spacetime-"))
        .count();
    assert!(pictures >= 4, "{pictures} space-time files");
    let _ = std::fs::remove_dir_all(&out);
    r
}

#[test]
fn experiment_delay_runs_its_grid_with_kp_tau_and_the_plot() {
    let r = experiment("delay", 2 * 2 * 8, &["delay"]);
    let cs = r["cases"].as_array().expect("cases");
    let kp_tau: Vec<f64> = cs
        .iter()
        .filter_map(|c| c["network"]["kp_tau"].as_f64())
        .collect();
    // K_p = 10, Δ = 0.2π first: delays 0..200 ticks at dt = 1e-3
    assert_eq!(kp_tau[..8], [0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0]);
}

#[test]
fn experiment_loss_runs_its_grid_with_the_mass_error() {
    let r = experiment("loss", 2 * 2 * 6, &["loss", "loss-mass-error"]);
    let cs = r["cases"].as_array().expect("cases");
    assert!(cs.iter().all(|c| c["mass_coord_error_max"].is_i64()));
    assert!(cs.iter().all(|c| c["network"]["loss"].is_f64()));
}

#[test]
fn bad_network_values_exit_2_naming_the_key() {
    for (set, key) in [
        ("network.loss=1.5", "network.loss"),
        ("network.delay=-1", "network.delay"),
        ("network.jitter=100000", "network.jitter"),
    ] {
        let o = ringswarm(&["run", "--engine", "inprocess", "--quiet", "--set", set]);
        assert_eq!(o.status.code(), Some(2), "{set}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(key), "{set}: {err}");
    }
}

/// The default run (K_p = 10, Δ = π) with a loss probability of 0.3: measured, it does not
/// converge to the lossless KL (0.010) but stays far below the initial ln I₀(4) ≈ 2.43 (0.55 in
/// the loss table of docs/results.md), and the relay's direct count misses the lost agents between the cut and i.
#[test]
fn a_loss_of_0_3_degrades_the_default_run_but_does_not_diverge() {
    let lossy = run_inprocess(&scenario(&["network.loss=0.3"]), &mut |_| {}).expect("run");
    let ideal = run_inprocess(&scenario(&[]), &mut |_| {}).expect("run");
    let (l, i) = (lossy.summary.final_kl, ideal.summary.final_kl);
    assert!(l > 5.0 * i, "{l} vs {i}");
    assert!(l < 1.0, "{l}");
    assert!(lossy.summary.mass_coord_error_max > 0);
    assert_eq!(ideal.summary.mass_coord_error_max, 0);
}

/// K_p = 100 with Δ = π: a delay well inside the margin K_p τ < π/2 changes little, one far
/// beyond it does not settle.
#[test]
fn a_delay_beyond_the_margin_destabilises_and_one_inside_does_not() {
    let run = |delay: u64| {
        run_inprocess(
            &scenario(&["control.kp=100", &format!("network.delay={delay}")]),
            &mut |_| {},
        )
        .expect("run")
        .summary
        .final_kl
    };
    let (none, inside, beyond) = (run(0), run(2), run(50));
    assert!(inside < 1.5 * none, "delay 2: {inside} vs {none}");
    assert!(beyond > 5.0 * none, "delay 50: {beyond} vs {none}");
}

/// `--free-rates`: out-of-range or malformed values are refused before anything runs.
#[test]
fn bad_free_rates_exit_2_naming_the_flag() {
    for bad in ["0", "2e5", "fast"] {
        let o = ringswarm(&["experiment", "delay", "--quiet", "--free-rates", bad]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("--free-rates") && err.contains("(0, 1e5]"),
            "{bad}: {err}"
        );
    }
}

/// `experiment delay` with one free-mode rate on N = 10, t_f = 0.3: the `free` entries (both
/// K_p at Δ = π) carry a positive latency in ticks, converted as L·r/10⁶, the plot is written,
/// and each free run's own outputs include its space-time picture (free mode, processes).
#[test]
fn experiment_delay_places_free_mode_runs_at_their_measured_latency() {
    let out = out_dir("delay-free");
    let o = ringswarm(&[
        "experiment",
        "delay",
        "--quiet",
        "--set",
        "swarm.agents=10",
        "--set",
        "plant.t_final=0.3",
        "--free-rates",
        "200",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("free mode"));
    let r = results(&out);
    let free = r["free"].as_array().expect("free array");
    assert_eq!(free.len(), 2, "{free:?}");
    for f in free {
        let ticks = f["latency_ticks_p50"].as_f64().expect("ticks");
        let us = f["latency_us"]["p50"].as_f64().expect("µs");
        let rate = f["agent_rate_hz"].as_f64().expect("agent rate");
        assert!(ticks > 0.0 && us > 0.0 && rate > 0.0, "{f}");
        assert!(
            (ticks - us * rate / 1e6).abs() < 1e-9 * ticks.max(1.0),
            "{f}"
        );
        let kp = f["kp"].as_f64().expect("kp");
        let kp_tau = f["kp_tau_p50"].as_f64().expect("kp_tau");
        assert!((kp_tau - kp * ticks * 1e-3).abs() < 1e-12, "{f}");
        assert!(f["final_kl"].as_f64().is_some_and(f64::is_finite), "{f}");
        assert!(f["steps_per_world_tick_mean"].as_f64().is_some(), "{f}");
        assert!(f["data_age_ticks"]["p99"].as_f64().is_some(), "{f}");
        assert_eq!(f["rate_hz"].as_f64(), Some(200.0));
        let run = out.join(f["out"].as_str().expect("out"));
        for file in [
            "summary.json",
            "spacetime.png",
            "spacetime.svg",
            "positions.csv",
        ] {
            assert!(run.join(file).exists(), "{}", run.join(file).display());
        }
    }
    for ext in ["png", "svg"] {
        assert!(out.join(format!("delay.{ext}")).exists());
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// `positions.csv` as rows of (t, every agent's x).
fn positions(dir: &Path) -> Vec<(f64, Vec<f64>)> {
    let text = std::fs::read_to_string(dir.join("positions.csv")).expect("positions.csv");
    let mut lines = text.lines();
    let head = lines.next().expect("header");
    assert!(head.starts_with("tick,t,x_0,"), "{head}");
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            let t = cells[1].parse().expect("t");
            let xs = cells[2..].iter().map(|c| c.parse().expect("x")).collect();
            (t, xs)
        })
        .collect()
}

/// A lock-step processes `run` (N = 12, t_f = 0.5) over each transport writes the space-time
/// picture and `positions.csv`, and the positions at every sample equal the in-process run's
/// to 1e-9 rad.
#[test]
fn processes_runs_record_positions_equal_to_inprocess_and_draw_the_spacetime() {
    let sets = ["swarm.agents=12", "plant.t_final=0.5", "control.kp=100"];
    let oracle = run_inprocess(&scenario(&sets), &mut |_| {}).expect("in-process run");
    assert_eq!(oracle.frames.len(), 6);
    for transport in ["iceoryx2", "uds"] {
        let out = out_dir(&format!("pos-{transport}"));
        let mut args = vec!["run", "--quiet", "--transport", transport];
        for s in &sets {
            args.extend(["--set", s]);
        }
        args.extend(["--out", out.to_str().expect("utf-8 path")]);
        let o = ringswarm(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for f in ["spacetime.png", "spacetime.svg"] {
            assert!(out.join(f).exists(), "{transport}: {f}");
        }
        let rows = positions(&out);
        assert_eq!(rows.len(), oracle.frames.len(), "{transport}");
        for ((t, xs), f) in rows.iter().zip(&oracle.frames) {
            assert!((t - f.t).abs() < 1e-12, "{transport}: t {t} vs {}", f.t);
            assert_eq!(xs.len(), f.xs.len());
            for (a, b) in xs.iter().zip(&f.xs) {
                assert!((a - b).abs() < 1e-9, "{transport} t = {t}: {a} vs {b}");
            }
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}
