//! `ringswarm bench scaling` end to end, tiny: every kind of row is there and says which code
//! path it ran (the event-only floor the runtime's wait path at the agents' niceness), the
//! ratios are taken in the same invocation, the breakdown adds up, and nothing is left behind.
use std::process::Command;

/// This process's niceness (field 19 of /proc/self/stat): the bench's processes inherit it.
fn own_nice() -> i64 {
    let stat = std::fs::read_to_string("/proc/self/stat").expect("/proc/self/stat");
    let after = &stat[stat.rfind(')').expect("comm") + 2..];
    after
        .split_whitespace()
        .nth(16)
        .and_then(|v| v.parse().ok())
        .expect("nice")
}

/// `ringswarm bench scaling --agents 6 ARGS --out OUT`, its output.
fn bench_scaling(args: &[&str], out: &std::path::Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ringswarm"))
        .args(["bench", "scaling", "--agents", "6"])
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("spawn")
}

#[test]
fn scaling_bench_writes_rows_ratios_breakdown_and_plot() {
    let out = std::env::temp_dir().join(format!("ringswarm-bench-scaling-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = bench_scaling(
        &[
            "--delta",
            "pi",
            "--transport",
            "iceoryx2,iceoryx2-shm",
            "--repeats",
            "1",
            "--t-final",
            "0.05",
            "--floor-ticks",
            "50",
        ],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let b: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert!(b["machine"]["cores"].as_u64().unwrap_or(0) >= 1);
    let rows = b["scaling"].as_array().expect("rows");
    let row = |t: &str| {
        rows.iter()
            .find(|r| r["transport"] == t)
            .unwrap_or_else(|| panic!("no {t} row in {text}"))
    };
    let floor = row("event-floor");
    assert!(floor["tick_ms_p50"].as_f64().unwrap_or(0.0) > 0.0);
    assert_eq!(floor["ticks"].as_u64(), Some(50));
    // the floor waits as the runtime does, its agents niced as the run's agents
    let path = floor["path"].as_str().expect("floor path");
    assert!(
        path.contains("IoxAgent::wait_tick") && path.contains("IoxWorld::collect_states"),
        "{path}"
    );
    let detail = &floor["floor"];
    assert_eq!(detail["agent_nice"].as_u64(), Some(10), "{detail}");
    let own = own_nice();
    let want = (own + 10).min(19);
    assert_eq!(
        detail["agents_nice_range"],
        serde_json::json!([want, want]),
        "{detail}"
    );
    assert_eq!(detail["agents_in_epoll"].as_u64(), Some(6), "{detail}");
    assert_eq!(detail["world_in_epoll"], true, "{detail}");
    // the shm floor: its wake-ups through the futex page, read against the socket floor
    let shm_floor = row("event-floor-shm");
    let path = shm_floor["path"].as_str().expect("shm floor path");
    assert!(
        path.contains("FUTEX_WAKE") && path.contains("runtime.wakeup = shm"),
        "{path}"
    );
    assert_eq!(shm_floor["ticks"].as_u64(), Some(50));
    let ratio = shm_floor["vs_floor"].as_f64().expect("shm floor × floor");
    let want = shm_floor["tick_ms_p50"].as_f64().expect("p50")
        / floor["tick_ms_p50"].as_f64().expect("p50");
    assert!((ratio - want).abs() <= 1e-9 * want, "{ratio} vs {want}");
    assert_eq!(shm_floor["floor"]["agents_in_epoll"].as_u64(), Some(0));
    // an iceoryx2-shm run is read against the shm floor
    let ioxs = row("iceoryx2-shm");
    assert_eq!(ioxs["ticks"].as_u64(), Some(50));
    assert!(ioxs["path"]
        .as_str()
        .is_some_and(|p| p.contains("wakeup = shm")));
    let ratio = ioxs["vs_floor"].as_f64().expect("× floor");
    let want = ioxs["tick_ms_p50"].as_f64().expect("p50")
        / shm_floor["tick_ms_p50"].as_f64().expect("p50");
    assert!((ratio - want).abs() <= 1e-9 * want, "{ratio} vs {want}");
    for r in rows {
        assert!(
            r["path"].as_str().is_some_and(|p| !p.is_empty()),
            "a row without its path: {r}"
        );
    }
    let inproc = row("inprocess");
    let iox = row("iceoryx2");
    assert_eq!(iox["ticks"].as_u64(), Some(50));
    let p50 = iox["tick_ms_p50"].as_f64().expect("p50");
    assert!(p50 > 0.0 && p50 <= iox["tick_ms_p99"].as_f64().expect("p99"));
    let ratio = iox["vs_inprocess"].as_f64().expect("ratio");
    let want = p50 / inproc["tick_ms_p50"].as_f64().expect("inprocess p50");
    assert!((ratio - want).abs() <= 1e-9 * want, "{ratio} vs {want}");
    assert!(iox["cpu_us_per_agent_tick"].as_f64().unwrap_or(0.0) > 0.0);
    assert!(iox["coordinator_peak_fds"].as_u64().unwrap_or(0) > 0);
    let bd = &iox["breakdown"];
    // an agent's answer (tick sent → its state published) contains its wake-up and its work
    let answer = bd["agent_answer"]["p50_us"].as_f64().expect("answer");
    let wake = bd["agent_wake"]["p50_us"].as_f64().expect("wake");
    assert!(answer >= wake && wake > 0.0, "{bd}");
    assert_eq!(bd["agent_wake"]["count"].as_u64(), Some(6));
    for f in ["scaling.png", "scaling.svg"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // nothing of the floor's or the runs' namespaces is left
    let left: Vec<_> = std::fs::read_dir("/dev/shm/iox2rs")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with("fl"))
                .collect()
        })
        .unwrap_or_default();
    let shm: Vec<_> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with("rsfl"))
                .collect()
        })
        .unwrap_or_default();
    let _ = std::fs::remove_dir_all(&out);
    assert!(left.is_empty() && shm.is_empty(), "{left:?} {shm:?}");
}

/// The cases of one N take turns round by round (the order reversed every other round), and
/// the paired ratios are the medians of the per-round ratios.
#[test]
fn scaling_cases_take_turns_and_ratios_are_paired_by_round() {
    let out = std::env::temp_dir().join(format!("ringswarm-bench-paired-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = bench_scaling(
        &[
            "--delta",
            "0.1pi,pi",
            "--transport",
            "iceoryx2,uds",
            "--repeats",
            "2",
            "--t-final",
            "0.03",
            "--floor-ticks",
            "20",
        ],
        &out,
    );
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{}\n{log}", o.status);
    // the runs in the order they ran: round 0 forwards, round 1 backwards
    let ran: Vec<&str> = log
        .lines()
        .filter_map(|l| l.strip_prefix("scaling: "))
        .filter(|l| l.contains(", repeat "))
        .filter(|l| !l.starts_with("event-only"))
        .collect();
    let case = |t: &str, d: &str, r: usize| format!("{t}, N = 6, delta = {d}, repeat {r}");
    let want = [
        case("iceoryx2", "0.1pi", 0),
        case("uds", "0.1pi", 0),
        case("iceoryx2", "pi", 0),
        case("uds", "pi", 0),
        case("uds", "pi", 1),
        case("iceoryx2", "pi", 1),
        case("uds", "0.1pi", 1),
        case("iceoryx2", "0.1pi", 1),
    ];
    assert_eq!(ran, want, "{log}");
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let b: serde_json::Value = serde_json::from_str(&text).expect("json");
    let paired = b["paired"].as_array().expect("paired");
    let find = |ratio: &str, t: Option<&str>| {
        paired
            .iter()
            .filter(|p| p["ratio"] == ratio && t.is_none_or(|t| p["transport"] == t))
            .collect::<Vec<_>>()
    };
    for t in ["iceoryx2", "uds"] {
        let lf = find("limited / full", Some(t));
        assert_eq!(lf.len(), 1, "{t}: {text}");
        assert_eq!(lf[0]["rounds"].as_u64(), Some(2));
        let (m, lo, hi) = (
            lf[0]["median"].as_f64().expect("median"),
            lf[0]["min"].as_f64().expect("min"),
            lf[0]["max"].as_f64().expect("max"),
        );
        assert!(lo > 0.0 && lo <= m && m <= hi, "{}", lf[0]);
    }
    // one transport ratio per Δ
    let tu = find("iceoryx2 / uds", None);
    assert_eq!(tu.len(), 2, "{text}");
    assert!(tu.iter().all(|p| p["delta"].as_f64().is_some()));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("| limited / full | uds | 6 |"), "{table}");
    let _ = std::fs::remove_dir_all(&out);
}
