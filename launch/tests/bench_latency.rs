//! `ringswarm bench latency` end to end with a tiny count: every transport × payload row is
//! measured and plausible, each runs the code path it names (the runtime's own links for
//! iceoryx2 and uds, whose counters show every message went through them; the kernel floors,
//! named for what they are), the plots are written, and nothing of the bench is left behind
//! (no peer process, no iceoryx2 file of its namespaces, no temporary directory).
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "ringswarm-latency-test-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Pids of live processes whose command line contains `needle`.
fn processes_mentioning(needle: &str) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir("/proc") {
        for e in rd.flatten() {
            let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
                continue;
            };
            if let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) {
                if String::from_utf8_lossy(&cmd).contains(needle) {
                    out.push(pid);
                }
            }
        }
    }
    out
}

fn entries_starting_with(dir: &Path, prefix: &str) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .filter_map(|e| e.file_name().to_str().map(str::to_string))
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn latency_bench_measures_every_row_and_leaves_nothing() {
    let out = tmp("out");
    let started = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_ringswarm"))
        .args(["bench", "latency", "--count", "300", "--warmup", "100"])
        .args(["--placement", "one-core", "--load", "idle", "--out"])
        .arg(&out)
        .spawn()
        .expect("spawn ringswarm bench latency");
    let pid = child.id();
    let status = loop {
        if let Some(st) = child.try_wait().expect("wait") {
            break st;
        }
        if started.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("bench latency did not finish within 120 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "bench latency failed: {status}");

    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let b: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    assert_eq!(b["name"], "latency");
    assert!(b["machine"]["cores"].as_u64().is_some());
    assert_eq!(b["count"], 300);
    let rows = b["latency"].as_array().expect("latency rows");
    let row = |transport: &str, wait: &str, payload: &str| {
        rows.iter()
            .find(|r| r["transport"] == transport && r["wait"] == wait && r["payload"] == payload)
    };
    let mut expected = vec![
        ("raw-datagram", "blocking", "state"),
        ("futex", "blocking", "state"),
    ];
    for payload in ["state", "sector-100", "sector-1000", "fields"] {
        for (t, w) in [
            ("iceoryx2", "blocking"),
            ("iceoryx2", "busy-poll"),
            ("uds", "blocking"),
        ] {
            expected.push((t, w, payload));
        }
    }
    assert_eq!(rows.len(), expected.len(), "rows: {rows:#?}");
    for (t, w, p) in expected {
        let r = row(t, w, p).unwrap_or_else(|| panic!("no row {t} {w} {p}"));
        let f = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{t} {w} {p}: {k}"));
        assert!(
            r["count"].as_u64().unwrap_or(0) > 0,
            "{t} {w} {p}: no sample"
        );
        assert!(f("p50_us") > 0.0, "{t} {w} {p}: p50 {}", f("p50_us"));
        assert!(
            f("p50_us") <= f("p99_us")
                && f("p99_us") <= f("p999_us")
                && f("p999_us") <= f("max_us"),
            "{t} {w} {p}: percentiles out of order: {r}"
        );
        assert!(f("mean_us") > 0.0 && f("mean_us") <= f("max_us"));
        assert!(r["payload_bytes"].as_u64().unwrap_or(0) >= 12);
        assert_eq!(r["load"], "idle");
        assert_eq!(r["placement"], "one-core");
        let path = r["path"]
            .as_str()
            .unwrap_or_else(|| panic!("{t} {w} {p}: no path"));
        let link = &r["link"];
        match t {
            "iceoryx2" | "uds" => {
                // the runtime's own link calls, and its own counters on the receiving side
                let (world, agent) = if t == "iceoryx2" {
                    ("IoxWorld", "IoxAgent")
                } else {
                    ("UdsWorld", "UdsAgent")
                };
                let (side, call) = match p {
                    "state" => (
                        "world",
                        format!("{agent}::publish_state → {world}::collect_states"),
                    ),
                    "fields" => (
                        "agent",
                        format!("{world}::publish_fields + publish_tick → {agent}::wait_tick"),
                    ),
                    _ => (
                        "agent",
                        format!(
                            "{world}::publish_tick with one sector snapshot → {agent}::wait_tick"
                        ),
                    ),
                };
                assert!(path.starts_with(&call), "{t} {w} {p}: {path}");
                assert_eq!(link["side"], side, "{t} {w} {p}: {link}");
                let got = link["messages"].as_u64().unwrap_or(0);
                let rounds = r["count"].as_u64().unwrap_or(0) + 100;
                assert!(
                    got >= rounds,
                    "{t} {w} {p}: the link saw {got} of {rounds}: {link}"
                );
                let woke = link["wakeups"].as_u64().unwrap_or(0);
                if w == "blocking" {
                    // asleep in the link when the message came: woken by it, nearly every time
                    assert!(woke >= rounds / 2, "{t} {w} {p}: {woke} wake-ups: {link}");
                } else {
                    assert!(path.contains("zero timeout"), "{path}");
                    assert_eq!(woke, 0, "{t} {w} {p}: a polled link never sleeps: {link}");
                }
            }
            "raw-datagram" => {
                assert!(
                    path.contains("Unix datagram") && !path.contains("floor"),
                    "{path}"
                );
                assert!(link.is_null());
            }
            _ => {
                assert!(
                    path.contains("FUTEX_WAKE") && path.contains("FUTEX_WAIT"),
                    "{path}"
                );
                assert!(link.is_null());
            }
        }
    }
    let ratios = b["ratios"].as_array().expect("ratios");
    for name in ["iceoryx2/raw-datagram p50", "iceoryx2/futex p50"] {
        assert!(
            ratios
                .iter()
                .any(|r| r["name"] == name && r["wait"] == "blocking"),
            "no {name}"
        );
    }
    assert_eq!(
        ratios
            .iter()
            .filter(|r| r["name"] == "iceoryx2/uds p50" && r["wait"] == "blocking")
            .count(),
        4
    );
    for f in ["latency_cdf.png", "latency_cdf.svg"] {
        let m = std::fs::metadata(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(m.len() > 1000, "{f} is empty");
    }

    // nothing of the bench is left: its row namespaces are `lat<pid hex>r<row>`
    let ids = format!("lat{pid:x}r");
    assert!(
        processes_mentioning(&ids).is_empty(),
        "processes of the bench left: {:?}",
        processes_mentioning(&ids)
    );
    let scratch_arg = format!("ringswarm-latency-{pid}/");
    assert!(
        processes_mentioning(&scratch_arg).is_empty(),
        "processes using the bench's directory left"
    );
    let shm = entries_starting_with(Path::new("/dev/shm"), &format!("rs{ids}"));
    assert!(shm.is_empty(), "/dev/shm entries left: {shm:?}");
    let roots = entries_starting_with(Path::new("/dev/shm/iox2rs"), &ids);
    assert!(roots.is_empty(), "namespace roots left: {roots:?}");
    let scratch = std::env::temp_dir().join(format!("ringswarm-latency-{pid}"));
    assert!(!scratch.exists(), "{} left", scratch.display());
    let _ = std::fs::remove_dir_all(&out);
}
