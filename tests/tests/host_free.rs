//! Several hosts, free-running mode (issue 12 items 3, 4, 7): a free run split over two
//! namespaced hosts converges, and its summary keeps the two hosts apart where they differ:
//! publish→use latency pooled per host (the remote one crossed the bridge) and the remote
//! agents' own counters, carried back by the bridges. Also the shape of the bridge latency
//! bench (`launch/scripts/bench-bridge-latency.sh`) at a tiny size.
//!
//! Needs root (network namespaces): not root, each test prints `SKIP <test>: not root` and
//! returns; as root a failed namespace set-up fails the test.
mod host_support;
use host_support::*;
use std::path::Path;
use std::process::Command;

/// Final KL a free run of 20 agents (Δ = 0.1π, 2 s at 200 Hz, 10 agents remote) must get
/// below. Measured here: KL 2.44 → 0.035, the same in both runs taken on a loaded machine
/// (load average ≈ 10 on 2 cores). The bound leaves about 40 % for free mode's staleness
/// under other load while staying two orders of magnitude below the initial KL.
const KL_BOUND: f64 = 0.05;

/// ARCHITECTURE.md, several hosts: free mode across hosts converges; summary.json has the
/// local and remote latency blocks and the remote agents' counters.
#[test]
fn a_free_run_split_over_two_hosts_converges_and_reports_both_hosts() {
    let Some(h) = TwoHosts::up("a_free_run_split_over_two_hosts_converges") else {
        return;
    };
    let out = out_dir("free");
    let sets = [
        "plant.t_final=2",
        "runtime.rate_hz=200",
        "control.delta=0.1pi",
    ];
    let (mut a, alog) = coordinator_host(&h, &out, 20, "10..20", &sets, &["--sync", "free"]);
    let (mut b, blog) = remote_host(&h, &out);
    let sa = finish(&mut a, 180.0, "the coordinator host", &alog);
    let sb = finish(&mut b, 30.0, "the remote host", &blog);
    assert!(sa.success(), "coordinator host failed:\n{}", log_of(&alog));
    assert!(sb.success(), "remote host failed:\n{}", log_of(&blog));
    let s = json(&out.join("a/summary.json"));
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["agents_live"].as_u64(), Some(20));
    let kl = s["final_kl"].as_f64().expect("final_kl");
    let kl0 = s["kl"][0][1].as_f64().expect("initial KL");
    eprintln!("free over two hosts: KL {kl0:.4} → {kl:.4} (bound {KL_BOUND})");
    assert!(kl < KL_BOUND && kl < kl0, "KL {kl0} → {kl}");

    let f = &s["free"];
    let (loc, rem) = (&f["latency_us_local"], &f["latency_us_remote"]);
    for (name, b) in [("local", loc), ("remote", rem)] {
        let n = b["samples"].as_u64().unwrap_or(0);
        let (p50, p99, p999) = (
            b["p50"].as_f64().unwrap_or(-1.0),
            b["p99"].as_f64().unwrap_or(-1.0),
            b["p999"].as_f64().unwrap_or(-1.0),
        );
        assert!(
            n >= 1000 && 0.0 < p50 && p50 <= p99 && p99 <= p999,
            "{name} latency block {b}"
        );
    }
    eprintln!(
        "publish→use p50: local {} µs, remote {} µs",
        loc["p50"], rem["p50"]
    );
    // the remote agents' own counters came back: all ten, each stepping at about the rate
    let r = &s["remote_agents"];
    assert_eq!(r["reported"].as_u64(), Some(10), "{r}");
    assert!(r["steps"].as_u64() > Some(10 * 200), "{r}");
    assert_eq!(r["fields_rejected"].as_u64(), Some(0), "{r}");
    assert_eq!(r["params_rejected"].as_u64(), Some(0), "{r}");
    // and hosts.json keeps them per agent, next to which host ran which agent
    let hosts = json(&out.join("a/hosts.json"));
    let exits = hosts["hosts"][1]["relay"]["exits"]
        .as_array()
        .expect("exit reports");
    let mut ids: Vec<u64> = exits.iter().filter_map(|e| e["agent"].as_u64()).collect();
    ids.sort_unstable();
    assert_eq!(ids, (10..20).collect::<Vec<u64>>());
    let _ = std::fs::remove_dir_all(&out);
}

/// The bridge latency bench at a tiny size: it runs and prints the table's rows.
#[test]
fn the_bridge_latency_bench_prints_its_table() {
    let Some(h) = TwoHosts::up("the_bridge_latency_bench_prints_its_table") else {
        return;
    };
    drop(h); // the script makes its own pair
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/scripts/bench-bridge-latency.sh");
    let bin_dir = Path::new(&bin("ringswarm"))
        .parent()
        .expect("bin dir")
        .to_path_buf();
    let o = Command::new("bash")
        .arg(&script)
        .args(["6", "0.5", "200"])
        .env("RINGSWARM_BIN_DIR", &bin_dir)
        .output()
        .expect("run the bench");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for row in [
        "| path | samples | p50 µs | p99 µs | p99.9 µs | max µs |",
        "| iceoryx2, one host |",
        "| over the bridge |",
        "| ratio bridge / one host |",
    ] {
        assert!(text.contains(row), "no {row:?} in:\n{text}");
    }
}
