//! `ringswarm bench engine` end to end: the real binary, tiny cases, each in its own child.
use std::path::PathBuf;
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "ringswarm-bench-engine-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn bench_engine_writes_rows_and_plots() {
    let out = tmp("rows");
    let res = Command::new(env!("CARGO_BIN_EXE_ringswarm"))
        .args([
            "bench", "engine", "--agents", "50", "--ticks", "20", "--out",
        ])
        .arg(&out)
        .output()
        .expect("spawn ringswarm");
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success(),
        "bench engine failed: {}\n{stdout}",
        String::from_utf8_lossy(&res.stderr)
    );
    assert!(stdout.contains("| local | 50 |"), "table: {stdout}");
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let b: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    assert_eq!(b["name"], "engine");
    assert!(b["machine"]["cores"].as_u64().unwrap_or(0) >= 1);
    let rows = b["engine"].as_array().expect("engine rows");
    let mut controllers: Vec<&str> = rows
        .iter()
        .filter_map(|r| r["controller"].as_str())
        .collect();
    controllers.sort_unstable();
    assert_eq!(controllers, ["local", "paper-grid"]);
    for r in rows {
        let num = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));
        assert_eq!(r["agents"], 50);
        assert_eq!(r["ticks"], 20);
        assert_eq!(num("kp"), 100.0);
        assert!((num("delta") - 0.1 * std::f64::consts::PI).abs() < 1e-12);
        assert!(num("ticks_per_s") > 0.0, "{r}");
        assert!(num("peak_rss_mb") > 0.0, "{r}");
        assert!(num("wall_s") > 0.0 && num("tick_ms_p99") >= num("tick_ms_p50"));
        assert!(r["threads"].as_u64().unwrap_or(0) >= 1);
    }
    for f in ["engine.png", "engine.svg"] {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{f} missing or empty");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bench_engine_rejects_a_set_of_a_case_key() {
    let out = tmp("reject");
    let res = Command::new(env!("CARGO_BIN_EXE_ringswarm"))
        .args(["bench", "engine", "--agents", "50", "--ticks", "5"])
        .args(["--set", "swarm.agents=7", "--out"])
        .arg(&out)
        .output()
        .expect("spawn ringswarm");
    assert_eq!(res.status.code(), Some(2), "bad input exits 2");
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(
        err.contains("swarm.agents") && err.contains("--agents"),
        "{err}"
    );
    assert!(!out.join("bench.json").exists());
}
