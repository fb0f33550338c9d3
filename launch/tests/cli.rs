//! The `ringswarm` binary: outputs (docs/guide/outputs.md) and bad input (exit code 2, key named).
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ringswarm"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ringswarm-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn json(p: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).expect("valid JSON")
}

#[test]
fn run_writes_the_output_contract() {
    let out = tmp("run");
    let st = bin()
        .args([
            "run",
            "--engine",
            "inprocess",
            "--quiet",
            "--agents",
            "40",
            "--set",
            "plant.t_final=0.5",
            "--out",
        ])
        .arg(&out)
        .status()
        .expect("spawn");
    assert!(st.success());
    let s = json(&out.join("summary.json"));
    for key in [
        "scenario",
        "engine",
        "sync",
        "agents",
        "agents_live",
        "controller",
        "scale",
        "final_kl",
        "kl",
        "final_positions",
        "ticks",
        "wall_s",
        "tick_ms",
        "samples_received_per_agent_tick",
        "mass_coord_error_max",
        "faults",
        "complete",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(s["agents"], 40);
    assert_eq!(s["ticks"], 500);
    assert_eq!(s["final_positions"].as_array().map(|a| a.len()), Some(40));
    // KL every 0.1 from 0 to t_final, starting from the evenly spaced value
    let kl = s["kl"].as_array().expect("kl array");
    assert_eq!(kl.len(), 6);
    assert!(kl[5][1].as_f64().unwrap_or(f64::NAN) < kl[0][1].as_f64().unwrap_or(0.0));
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).expect("csv");
    assert!(csv.starts_with("tick,t,kl,"));
    for plot in ["kl", "density", "ring"] {
        for ext in ["png", "svg"] {
            let p = out.join(format!("{plot}.{ext}"));
            assert!(
                std::fs::metadata(&p)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{}",
                p.display()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// Bad faults and impossible combinations are bad input too: exit 2, the error names the part,
/// and nothing was started (no output directory, well under a second).
#[test]
fn bad_faults_exit_2_before_anything_starts() {
    let cases: &[(&[&str], &str)] = &[
        (&["--fault", "kill:agent=200@1"], "agent id 200"),
        (&["--fault", "explode:agent=1@1"], "explode"),
        (&["--fault", "kill:agent=1"], "@"),
        (&["--fault", "kill:agents=5@9"], "t_final"),
        (&["--fault", "stop:coordinator@1"], "coordinator"),
        (&["--fault", "kill:agents=0@1"], "count"),
        // the reference law is centralised: not something agent processes can run
        (
            &["--set", "control.controller=paper-grid"],
            "control.controller",
        ),
        (
            &["--engine", "inprocess", "--fault", "kill:agent=1@1"],
            "runtime.engine",
        ),
        (&["--set", "runtime.deadline_ms=0"], "runtime.deadline_ms"),
        (&["--set", "swarm.late_join=100"], "swarm.late_join"),
        (
            &["--set", "runtime.coordinator_grace=0"],
            "runtime.coordinator_grace",
        ),
        (
            &["--set", "runtime.deadline_ms=6000"],
            "runtime.deadline_ms",
        ),
        (
            &["--fault", "kill:coordinator@0.5..6"],
            "runtime.coordinator_grace",
        ),
    ];
    for (args, part) in cases {
        let out_dir = tmp("badfault");
        let t0 = std::time::Instant::now();
        let out = bin()
            .args(["run", "--quiet", "--out"])
            .arg(&out_dir)
            .args(*args)
            .output()
            .expect("spawn");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(part),
            "{args:?}: error does not name {part}: {err}"
        );
        assert!(!out_dir.exists(), "{args:?}: something was started");
        assert!(t0.elapsed().as_secs_f64() < 2.0, "{args:?}");
    }
}

#[test]
fn bad_input_exits_2_and_names_the_key() {
    let cases: &[(&[&str], &str)] = &[
        (&["--set", "control.kp=-1"], "control.kp"),
        (&["--set", "control.kp=2500"], "control.kp"),
        (
            &["--set", "control.sensing_margin=-1"],
            "control.sensing_margin",
        ),
        (&["--set", "swarm.agents=0"], "swarm.agents"),
        (&["--set", "control.delta=4"], "control.delta"),
        (&["--set", "control.sigma=nan"], "control.sigma"),
        (&["--set", "control.nonsense=1"], "control.nonsense"),
        (&["--set", "target.kind=spiral"], "target.kind"),
        // 6·10¹² ticks: refused, not a 48 TB allocation
        (&["--set", "plant.dt=1e-12"], "plant.dt"),
    ];
    for (args, key) in cases {
        let out = bin()
            .args(["run", "--engine", "inprocess", "--quiet", "--out"])
            .arg(tmp("bad"))
            .args(*args)
            .output()
            .expect("spawn");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(key),
            "{args:?}: error does not name {key}: {err}"
        );
    }
    // a malformed file and an unknown key in a file
    let dir = tmp("files");
    std::fs::create_dir_all(&dir).expect("dir");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[control\nkp = 1").expect("write");
    let out = bin()
        .args(["run", "--quiet"])
        .arg(&bad)
        .output()
        .expect("spawn");
    assert_eq!(out.status.code(), Some(2));
    let unknown = dir.join("unknown.toml");
    std::fs::write(&unknown, "[plant]\nspeed = 3\n").expect("write");
    let out = bin()
        .args(["run", "--quiet"])
        .arg(&unknown)
        .output()
        .expect("spawn");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("plant.speed"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_scenario_file_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).expect("scenarios/") {
        let p = e.expect("entry").path();
        if p.extension().and_then(|x| x.to_str()) == Some("toml") {
            ringswarm_proto::scenario::Scenario::load(&p)
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 25, "one file per paper case: found {n}");
}

#[test]
fn experiment_writes_results_and_a_table() {
    let out = tmp("exp");
    let o = bin()
        .args([
            "experiment",
            "kernel",
            "--quiet",
            "--set",
            "plant.t_final=0.3",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("spawn");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("| kernel | G=L=0.1 local |"), "{stdout}");
    let r = json(&out.join("results.json"));
    let cases = r["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 6);
    for c in cases {
        for k in [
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
            assert!(c["params"].get(k).is_some(), "params lacks {k}");
        }
        assert!(c["final_kl"].as_f64().is_some() && c["kl_at_3"].as_f64().is_some());
    }
    assert!(out.join("kernel.png").exists() && out.join("kernel.svg").exists());
    let _ = std::fs::remove_dir_all(&out);
}

/// The measuring and attacking tools live in `ringswarm-dev`: the user's binaries neither list
/// nor run them.
#[test]
fn the_shipped_binaries_carry_no_test_tools() {
    let help = bin().args(["bench", "--help"]).output().expect("spawn");
    assert!(help.status.success());
    let text = String::from_utf8_lossy(&help.stdout);
    for gone in ["floor-world", "floor-agent", "latency-peer", "engine-case"] {
        assert!(
            !text.contains(gone),
            "`ringswarm bench --help` lists {gone}"
        );
        let o = bin()
            .args(["bench", gone, "--help"])
            .output()
            .expect("spawn");
        assert_eq!(
            o.status.code(),
            Some(2),
            "`ringswarm bench {gone}` still runs"
        );
    }
    let bridge =
        std::path::Path::new(env!("CARGO_BIN_EXE_ringswarm")).with_file_name("ringswarm-bridge");
    assert!(bridge.is_file(), "no {}", bridge.display());
    let help = Command::new(&bridge).arg("--help").output().expect("spawn");
    assert!(help.status.success());
    let text = String::from_utf8_lossy(&help.stdout);
    for gone in ["rogue", "probe"] {
        assert!(
            !text.contains(gone),
            "`ringswarm-bridge --help` lists {gone}"
        );
        let o = Command::new(&bridge)
            .args([gone, "--help"])
            .output()
            .expect("spawn");
        assert_eq!(
            o.status.code(),
            Some(2),
            "`ringswarm-bridge {gone}` still runs"
        );
    }
}

/// `run --listen` and `host --connect` take `quic/ADDR:PORT` (or `tcp/` with `--insecure`, not
/// `tls/`) with an address some host can have,
/// and `--listen` one of this host's: anything else exits 2 at once, naming the flag and what
/// is expected, with nothing started (no output directory, no credentials), rather than a run
/// waiting 60 s for a host that can never join.
#[test]
fn an_endpoint_no_host_can_have_exits_2_naming_the_flag_before_anything_starts() {
    let run = [
        "run",
        "--quiet",
        "--agents",
        "4",
        "--remote-agents",
        "2..4",
        "--listen",
    ];
    let host = ["host", "--connect"];
    let form = "expected quic/ADDR:PORT";
    // an address of no interface here (TEST-NET-1, RFC 5737): the hub could never listen on it
    let elsewhere = "expected an address of this host";
    // Zenoh's TLS-over-TCP link is refused with its reason (it is not sound in Zenoh 1.10)
    let tls = "tls/ (TLS over TCP) is not offered";
    let cases: [(&[&str], &str, &str, &str); 7] = [
        (&run, "tls/127.0.0.1:7447", "--listen", tls),
        (&host, "tls/127.0.0.1:7447", "--connect", tls),
        (&run, "quic/999.1.1.1:7447", "--listen", form),
        (&run, "quic/[::g]:7447", "--listen", form),
        (&run, "quic/192.0.2.1:7447", "--listen", elsewhere),
        (&host, "quic/999.1.1.1:7447", "--connect", form),
        (&host, "quic/hub_1:7447", "--connect", form),
    ];
    for (args, endpoint, flag, expected) in cases {
        let out = tmp("bad-endpoint");
        let t0 = std::time::Instant::now();
        let o = bin()
            .args(args)
            .args([endpoint, "--out"])
            .arg(&out)
            .output()
            .expect("spawn");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: does not name {flag}: {err}");
        assert!(err.contains(expected), "{args:?}: {err}");
        assert!(err.contains(endpoint), "{args:?}: {err}");
        assert!(
            t0.elapsed().as_secs_f64() < 5.0,
            "{args:?}: {:?}",
            t0.elapsed()
        );
        assert!(!out.exists(), "{args:?}: {} was made", out.display());
    }
}

/// `target.k` at the top of its range (700): the target is e^{−1400} opposite its mode, below
/// f64's range; the KL metric takes the target's logarithm and stays finite (∞ before).
#[test]
fn the_sharpest_target_gives_a_finite_kl() {
    let out = tmp("k700");
    let o = bin()
        .args(["run", "--engine", "inprocess", "--quiet", "--agents", "40"])
        .args([
            "--set",
            "plant.t_final=0.3",
            "--set",
            "target.k=700",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("spawn");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = json(&out.join("summary.json"));
    let kl = s["final_kl"].as_f64();
    assert!(
        kl.is_some_and(f64::is_finite),
        "final_kl {:?}",
        s["final_kl"]
    );
    let series = s["kl"].as_array().expect("kl series");
    assert!(!series.is_empty());
    for p in series {
        let v = p[1].as_f64();
        assert!(v.is_some_and(|v| v.is_finite() && v > 0.0), "{p}");
    }
    // 40 evenly spaced agents start near the uniform density: KL(uniform ‖ vonMises(700)) is
    // ln I₀(700) ≈ 695.8
    let first = series[0][1].as_f64().unwrap_or(f64::NAN);
    assert!((first - 695.8).abs() < 1.0, "KL at t = 0: {first}");
    let _ = std::fs::remove_dir_all(&out);
}
