//! The one-hop latency probe over the bridge (`ringswarm-dev probe`, driven by
//! `launch/scripts/bench-bridge-hop.sh`) on two namespaced hosts (`two-hosts.sh`): the
//! originator on host a, the echoing peer on host b, the probe's relays in between.
//!
//! Needs root (network namespaces): not root, each test prints `SKIP <test>: not root` and
//! returns; as root a failed namespace set-up fails the test.
mod host_support;

use host_support::*;
use serde_json::Value;
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// The probe's two bundles (a CA of its own, `ringswarm-dev pki`): the listening side's and
/// the connecting side's.
fn bundles(out: &Path) -> (String, String) {
    let pki = out.join("pki");
    test_pki(&pki, "10.77.0.1");
    (path_in(&pki, "hub.bundle"), path_in(&pki, "host.bundle"))
}

/// `args` on `host`, output to `log`, that host's /dev/shm listed into `shm` once it ended.
fn spawn_listing(h: &TwoHosts, host: &str, args: &[&str], log: &Path, shm: &Path) -> Child {
    let f = std::fs::File::create(log).expect("log file");
    Command::new("bash")
        .arg(&h.script)
        .args(["exec", &h.tag, host])
        .args(args)
        .env("TWO_HOSTS_SHM_LOG", shm)
        .stdin(Stdio::null())
        .stdout(f.try_clone().expect("log"))
        .stderr(f)
        .spawn()
        .expect("spawn on a host")
}

/// The last JSON line of `log` whose `event` is `event`.
fn event(log: &Path, event: &str) -> Option<Value> {
    log_of(log)
        .lines()
        .rev()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .find(|v| v["event"] == event)
}

fn count(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// p50 ≤ p99 ≤ p99.9 ≤ max, all finite and positive, over `n` samples.
fn assert_ordered(p: &Value, n: u64) {
    assert_eq!(p["count"].as_u64(), Some(n), "{p}");
    let q: Vec<f64> = ["p50", "p99", "p999", "max"]
        .iter()
        .map(|k| p[k].as_f64().unwrap_or(f64::NAN))
        .collect();
    assert!(
        q.iter().all(|v| v.is_finite() && *v > 0.0),
        "finite percentiles: {p}"
    );
    assert!(
        q.windows(2).all(|w| w[0] <= w[1]),
        "ordered percentiles: {p}"
    );
}

/// No process still carries the probe's run id on its command line.
fn assert_none_left(runs: &[&str]) {
    let left: Vec<String> = std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_string_lossy().parse::<u32>().ok())
        .map(|p| cmdline(p).join(" "))
        .filter(|c| runs.iter().any(|r| c.contains(r)) && c.contains("probe"))
        .collect();
    assert!(left.is_empty(), "probe processes left: {left:?}");
}

fn assert_shm_empty(shm: &Path, host: &str) {
    let left = std::fs::read_to_string(shm).expect("the host's /dev/shm listing");
    assert!(
        left.trim().is_empty(),
        "host {host} /dev/shm keeps:\n{left}"
    );
}

/// The bridge row over `quic/`: 200 round trips complete through hub relay → Zenoh → remote
/// relay and back, with finite ordered percentiles; a rogue with a copy of the remote relay's
/// bundle gets no session (the hub takes one) and nothing but the probe's frames is echoed;
/// nothing is left on either host.
#[test]
fn one_hop_over_the_bridge_completes_and_forged_frames_are_not_echoed() {
    let Some(h) =
        TwoHosts::up("one_hop_over_the_bridge_completes_and_forged_frames_are_not_echoed")
    else {
        return;
    };
    let out = out_dir("hop-bridge");
    let (hub_bundle, host_bundle) = bundles(&out);
    let dev = bin("ringswarm-dev");
    let (run_a, run_b) = (
        format!("hopa{}", std::process::id()),
        format!("hopb{}", std::process::id()),
    );
    let (blog, bshm) = (out.join("b.log"), out.join("b.shm"));
    let mut b = spawn_listing(
        &h,
        "b",
        &[
            &dev,
            "probe",
            "pong",
            "--mode",
            "bridge",
            "--connect",
            HUB,
            "--credentials",
            &host_bundle,
            "--run",
            &run_b,
        ],
        &blog,
        &bshm,
    );
    let (alog, ashm) = (out.join("a.log"), out.join("a.shm"));
    // 25 ms apart: the probe lasts ≈ 5.5 s, long enough for the rogue to find it and publish
    let mut a = spawn_listing(
        &h,
        "a",
        &[
            &dev,
            "probe",
            "ping",
            "--mode",
            "bridge",
            "--listen",
            HUB,
            "--credentials",
            &hub_bundle,
            "--run",
            &run_a,
            "--warmup",
            "20",
            "--count",
            "200",
            "--period-ms",
            "25",
        ],
        &alog,
        &ashm,
    );
    assert!(
        wait_for(|| event(&alog, "listening").is_some(), 30.0),
        "the hub relay never listened:\n{}",
        log_of(&alog)
    );
    // the copy of the host's bundle tries once the host holds the hub's one session
    assert!(
        wait_for(|| event(&blog, "joined").is_some(), 30.0),
        "the remote relay never joined:\n{}",
        log_of(&blog)
    );
    let rogue = h.output(
        "b",
        &[
            &dev,
            "rogue",
            "--connect",
            HUB,
            "--credentials",
            &host_bundle,
            "--seconds",
            "1.5",
        ],
    );
    let sa = finish(&mut a, 90.0, "the originator", &alog);
    let sb = finish(&mut b, 30.0, "the peer", &blog);
    assert!(sa.success(), "originator failed:\n{}", log_of(&alog));
    assert!(sb.success(), "peer failed:\n{}", log_of(&blog));

    let r = event(&alog, "result").expect("a result line");
    assert_eq!(r["mode"], "bridge");
    assert_eq!(count(&r, "bytes"), 32);
    assert_ordered(&r["one_hop_us"], 200);
    assert_ordered(&r["rtt_us"], 200);
    // one-hop is half the round trip
    let (hop50, rtt50) = (
        r["one_hop_us"]["p50"].as_f64().unwrap_or(0.0),
        r["rtt_us"]["p50"].as_f64().unwrap_or(0.0),
    );
    assert!((rtt50 / hop50 - 2.0).abs() < 0.02, "{r}");
    assert_eq!(
        count(&r, "stray"),
        0,
        "an echo of a message never sent: {r}"
    );
    eprintln!("one-hop over the bridge: {}", r["one_hop_us"]);

    // the rogue tried during the probe and got no session
    let rogue: Value = serde_json::from_str(
        rogue
            .lines()
            .find(|l| l.starts_with('{'))
            .unwrap_or_else(|| panic!("no rogue report: {rogue}")),
    )
    .expect("rogue report");
    assert_eq!(rogue["session"], false, "one session per hub: {rogue}");
    assert_eq!(count(&rogue, "sent"), 0, "{rogue}");
    let hub = &r["peer"];
    assert_eq!(hub["side"], "hub", "{r}");
    assert_eq!(count(hub, "refused_up"), 0, "{hub}");
    assert_eq!(count(hub, "refused_hellos"), 0, "{hub}");
    let pong = event(&blog, "pong").expect("a pong line");
    let remote = &pong["relay"];
    assert_eq!(count(remote, "refused_down"), 0, "{remote}");
    // the remote relay replayed only the hub's frames, the hub only the remote's echoes, and
    // the peer echoed only what the remote relay replayed
    let sent = 1 + 20 + 200 + 1;
    assert!(count(remote, "down") >= sent - 1 && count(remote, "down") <= count(hub, "down"));
    assert_eq!(count(&pong, "echoed"), count(remote, "down"), "{pong}");
    assert_eq!(count(remote, "up"), count(&pong, "echoed"), "{pong}");
    assert!(count(hub, "up") <= count(remote, "up"), "{hub} {remote}");

    assert_shm_empty(&ashm, "a");
    assert_shm_empty(&bshm, "b");
    assert_none_left(&[&run_a, &run_b]);
    let _ = std::fs::remove_dir_all(&out);
}

/// The two baselines of the same invocation: iceoryx2 on one host and raw Zenoh over the
/// veth (plain TCP), 200 round trips each of a 1000-entry snapshot, with ordered percentiles.
#[test]
fn the_baselines_complete_on_the_same_hosts() {
    let Some(h) = TwoHosts::up("the_baselines_complete_on_the_same_hosts") else {
        return;
    };
    let out = out_dir("hop-base");
    // the raw baseline is Zenoh over plain TCP
    let plain = HUB.replace("quic/", "tcp/");
    let dev = bin("ringswarm-dev");
    let run = format!("hopi{}", std::process::id());
    let common = [
        "--payload",
        "sector-1000",
        "--warmup",
        "20",
        "--count",
        "200",
    ];

    let (ilog, ishm) = (out.join("iox.log"), out.join("iox.shm"));
    let mut args = vec![
        dev.as_str(),
        "probe",
        "ping",
        "--mode",
        "iox",
        "--run",
        &run,
    ];
    args.extend(common);
    let mut i = spawn_listing(&h, "a", &args, &ilog, &ishm);
    assert!(
        finish(&mut i, 60.0, "the iox row", &ilog).success(),
        "{}",
        log_of(&ilog)
    );
    let r = event(&ilog, "result").expect("a result line");
    assert_eq!(count(&r, "bytes"), 32_000);
    assert_ordered(&r["one_hop_us"], 200);
    assert_eq!(count(&r, "stray"), 0);
    // the peer echoed at least the first message, the 220 rounds and the stop
    assert!(count(&r["peer"], "echoed") >= 222, "{r}");
    assert_shm_empty(&ishm, "a");

    let (blog, bshm) = (out.join("zb.log"), out.join("zb.shm"));
    let mut b = spawn_listing(
        &h,
        "b",
        &[
            &dev,
            "probe",
            "pong",
            "--mode",
            "zenoh",
            "--connect",
            &plain,
        ],
        &blog,
        &bshm,
    );
    let (alog, ashm) = (out.join("za.log"), out.join("za.shm"));
    let mut args = vec![
        dev.as_str(),
        "probe",
        "ping",
        "--mode",
        "zenoh",
        "--listen",
        &plain,
        "--run",
        &run,
    ];
    args.extend(common);
    let mut a = spawn_listing(&h, "a", &args, &alog, &ashm);
    assert!(
        finish(&mut a, 60.0, "the zenoh row", &alog).success(),
        "{}",
        log_of(&alog)
    );
    assert!(
        finish(&mut b, 30.0, "the zenoh peer", &blog).success(),
        "{}",
        log_of(&blog)
    );
    let r = event(&alog, "result").expect("a result line");
    assert_eq!(r["mode"], "zenoh");
    assert_ordered(&r["one_hop_us"], 200);
    assert_eq!(count(&r, "stray"), 0);
    assert!(count(&event(&blog, "pong").expect("pong line"), "echoed") >= 222);
    assert_none_left(&[&run]);
    let _ = std::fs::remove_dir_all(&out);
}

/// Bad input is refused before anything starts: exit 2, naming the flag and its range.
#[test]
fn probe_flags_out_of_range_exit_2() {
    let o = Command::new(bin("ringswarm-dev"))
        .args(["probe", "ping", "--mode", "iox", "--period-ms", "5000"])
        .output()
        .expect("runs");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--period-ms") && err.contains("[0, 1000]"),
        "{err}"
    );
}
