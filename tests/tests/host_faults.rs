//! Faults across hosts (`launch/scripts/two-hosts.sh`: two network namespaces joined by a veth
//! pair, each "host" with its own /dev/shm). Host a runs `ringswarm run --listen …
//! --remote-agents 16..20` (coordinator, 16 agents, hub bridge), host b `ringswarm host
//! --connect …` (remote bridge, 4 agents). 4 of 20 is below the quarter of the swarm that the
//! coordinator takes for a slow machine, so a host's agents missing a deadline are stragglers
//! (or dead) at once.
//!
//! Each test ends with "nothing left behind": no child of either launcher, nothing in either
//! host's /dev/shm (listed by the script after the launcher ended) nor in this one's.
//!
//! Needs root (network namespaces): not root, each test prints `SKIP <test>: not root` and
//! returns; as root a failed namespace set-up fails the test.
mod host_support;

use host_support::*;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

const N: usize = 20;
const REMOTE: &str = "16..20";

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// `ringswarm run` on host a with agents 16..20 on the other host.
fn coordinator_host(h: &TwoHosts, out: &Path, extra: &[&str], sets: &[&str]) -> HostRun {
    let log = out.join("a.log");
    let shm = out.join("a.shm");
    let ringswarm = bin("ringswarm");
    let n = N.to_string();
    let o = out.join("a").display().to_string();
    let mut args = vec![
        ringswarm.as_str(),
        "run",
        "--quiet",
        "--agents",
        &n,
        "--listen",
        HUB,
        "--remote-agents",
        REMOTE,
        "--out",
        &o,
    ];
    args.extend_from_slice(extra);
    for s in sets {
        args.extend(["--set", s]);
    }
    let a = h.spawn_watched("a", &args, &log, &shm);
    let creds = out.join("a/credentials");
    assert!(
        wait_for(|| creds.is_file(), 20.0),
        "no credentials: {}",
        a.log()
    );
    a
}

/// `ringswarm host` on host b with the run's credentials.
fn remote_host(h: &TwoHosts, out: &Path) -> HostRun {
    let log = out.join("b.log");
    let shm = out.join("b.shm");
    let creds = out.join("a/credentials").display().to_string();
    let o = out.join("b").display().to_string();
    let ringswarm = bin("ringswarm");
    let args = [
        ringswarm.as_str(),
        "host",
        "--connect",
        HUB,
        "--credentials",
        &creds,
        "--out",
        &o,
    ];
    h.spawn_watched("b", &args, &log, &shm)
}

/// Waits until every remote agent runs under host b's launcher, then a little longer (the run
/// has started: the coordinator waits for all 20 initial states).
fn wait_for_remote_agents(b: &HostRun) {
    assert!(
        wait_for(|| { b.agents().len() == 4 }, 60.0),
        "the remote agents never started:\n{}",
        b.log()
    );
    std::thread::sleep(Duration::from_millis(1500));
}

/// The remote bridge under host b's launcher.
fn remote_bridge(b: &HostRun) -> u32 {
    b.remote_bridge().expect("the remote bridge runs")
}

/// The run on host a lost the remote host: it completed with the 16 local agents, converging,
/// and hosts.json records why and when; returns the hub's `host_lost` report.
fn assert_went_on_without_the_host(out: &Path, a: &HostRun) -> serde_json::Value {
    let summary = json(&out.join("a/summary.json"));
    assert_eq!(summary["complete"], true, "{summary}\n{}", a.log());
    assert_eq!(summary["agents_live"].as_u64(), Some(16), "{}", a.log());
    let ids = ids_of(&summary);
    assert_eq!(
        ids,
        (0..16).collect::<Vec<u64>>(),
        "the remote agents are out"
    );
    let kl = summary["kl"].as_array().expect("kl");
    let first = kl.first().and_then(|p| p[1].as_f64()).expect("kl(0)");
    let last = summary["final_kl"].as_f64().expect("final KL");
    assert!(last.is_finite() && last < first, "KL {first} -> {last}");
    let hosts = json(&out.join("a/hosts.json"));
    let lost = hosts["hosts"][1]["lost"].clone();
    let agents: Vec<u64> = lost["agents"]
        .as_array()
        .unwrap_or_else(|| panic!("no host_lost in {hosts}"))
        .iter()
        .filter_map(|v| v.as_u64())
        .collect();
    assert_eq!(agents, vec![16, 17, 18, 19]);
    lost
}

/// The remote host lost the run: `ringswarm host` fails saying so, its agents held and stopped
/// by themselves.
fn assert_host_lost_the_run(b: &mut HostRun, secs: f64) {
    let st = b.finish(secs, "the remote host");
    assert!(!st.success(), "the host side should fail:\n{}", b.log());
    let log = b.log();
    assert!(log.contains("this host lost the run"), "{log}");
    assert!(log.contains("held and stopped by themselves"), "{log}");
}

/// SIGKILL of the remote host's bridge mid-run. A QUIC link has no connection the kernel
/// closes for a dead process, so the hub hears nothing from it and gives the host up after the
/// host timeout (3 s by default; Zenoh's 10 s lease would withdraw its liveliness token later),
/// then drops the 4 nodes it stood in for: the coordinator finds those agents dead and the run
/// completes with the 16 local ones. On host b the agents, without their world, hold and stop by themselves after
/// `runtime.coordinator_grace` (exit 4), and `ringswarm host` exits non-zero saying the host
/// lost the run.
#[test]
fn a_sigkilled_remote_bridge_loses_its_host_and_the_run_goes_on() {
    let Some(h) = TwoHosts::up("a_sigkilled_remote_bridge_loses_its_host_and_the_run_goes_on")
    else {
        return;
    };
    let out = out_dir("bridge-kill");
    // the grace must exceed the host timeout (3 s): the run refuses it otherwise
    let sets = ["plant.t_final=12", "runtime.coordinator_grace=3.5"];
    let mut a = coordinator_host(&h, &out, &[], &sets);
    let mut b = remote_host(&h, &out);
    wait_for_remote_agents(&b);
    let victim = remote_bridge(&b);
    let killed_ms = unix_ms();
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(victim as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill the remote bridge");
    let sa = a.finish(180.0, "the coordinator host");
    assert!(sa.success(), "coordinator host failed:\n{}", a.log());
    assert_host_lost_the_run(&mut b, 60.0);

    let lost = assert_went_on_without_the_host(&out, &a);
    let reason = lost["reason"].as_str().unwrap_or_default();
    assert!(reason.contains("nothing heard from it for 3"), "{lost}");
    let noticed_ms = lost["unix_ms"].as_u64().expect("when") as i64 - killed_ms as i64;
    eprintln!("remote bridge SIGKILL: host lost after {noticed_ms} ms");
    // the host timeout counts from the last batch heard (a heartbeat at most 0.25 s before
    // the kill), plus the hub's polling and scheduling
    assert!(
        (2500..4500).contains(&noticed_ms),
        "the hub noticed after {noticed_ms} ms"
    );
    // the agents were dropped from the first 0.1-unit sample after the loss on
    let series = std::fs::read_to_string(out.join("a/timeseries.csv")).expect("csv");
    let live: Vec<u64> = series
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(5).and_then(|v| v.parse().ok()))
        .collect();
    assert_eq!(live.first(), Some(&20), "{series}");
    assert_eq!(live.last(), Some(&16), "{series}");
    assert!(live.windows(2).all(|w| w[1] <= w[0]), "nobody comes back");
    a.left_nothing("coordinator host");
    b.left_nothing("remote host");
    clean(&out);
}

/// A partition of the remote host shorter than the host timeout: the link goes down for 1.5 s.
/// The coordinator's deadline marks the 4 remote agents stragglers (their last states reused,
/// counted in `stale_agent_ticks`); the hub keeps them (it heard from the host within
/// `--host-timeout 8`); Zenoh's TCP session outlives the cut (its lease is 10 s) and once the
/// link is back the relayed ticks flow again, the agents answer and rejoin, and the run
/// completes with all 20.
#[test]
fn a_short_partition_makes_stragglers_that_rejoin() {
    let Some(h) = TwoHosts::up("a_short_partition_makes_stragglers_that_rejoin") else {
        return;
    };
    let out = out_dir("partition");
    let sets = ["plant.t_final=20", "runtime.coordinator_grace=20"];
    let mut a = coordinator_host(&h, &out, &["--host-timeout", "8"], &sets);
    let mut b = remote_host(&h, &out);
    wait_for_remote_agents(&b);
    h.link("down");
    std::thread::sleep(Duration::from_millis(1500));
    h.link("up");
    let sa = a.finish(240.0, "the coordinator host");
    assert!(sa.success(), "coordinator host failed:\n{}", a.log());
    let sb = b.finish(60.0, "the remote host");
    assert!(sb.success(), "remote host failed:\n{}", b.log());

    let summary = json(&out.join("a/summary.json"));
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(summary["agents_live"].as_u64(), Some(20), "{}", a.log());
    assert_eq!(ids_of(&summary), (0..20).collect::<Vec<u64>>());
    let stale = summary["stale_agent_ticks"].as_u64().expect("stale");
    eprintln!("1.5 s partition: {stale} stale agent-ticks");
    assert!(stale > 0, "the partition left no straggler");
    let log = a.log();
    assert!(log.contains("Straggler"), "{log}");
    assert!(log.contains("Rejoined"), "{log}");
    let hosts = json(&out.join("a/hosts.json"));
    assert!(hosts["hosts"][1]["lost"].is_null(), "{hosts}");
    assert!(summary["final_kl"].as_f64().is_some_and(f64::is_finite));
    a.left_nothing("coordinator host");
    b.left_nothing("remote host");
    clean(&out);
}

/// A partition longer than the host timeout (`--host-timeout 1`, 3 s cut) is a lost host, as
/// a killed bridge is: the hub hears nothing for 1 s and gives the host up; the run completes
/// with the 16 local agents; the remote agents, left without ticks, stop by themselves after
/// `runtime.coordinator_grace` and `ringswarm host` fails saying the host lost the run.
#[test]
fn a_long_partition_loses_the_host() {
    let Some(h) = TwoHosts::up("a_long_partition_loses_the_host") else {
        return;
    };
    let out = out_dir("long-partition");
    let sets = ["plant.t_final=12", "runtime.coordinator_grace=2"];
    let mut a = coordinator_host(&h, &out, &["--host-timeout", "1"], &sets);
    let mut b = remote_host(&h, &out);
    wait_for_remote_agents(&b);
    h.link("down");
    std::thread::sleep(Duration::from_millis(3000));
    h.link("up");
    let sa = a.finish(180.0, "the coordinator host");
    assert!(sa.success(), "coordinator host failed:\n{}", a.log());
    assert_host_lost_the_run(&mut b, 60.0);
    let lost = assert_went_on_without_the_host(&out, &a);
    let silent = lost["silent_s"].as_f64().expect("lost by silence");
    assert!((1.0..2.5).contains(&silent), "{lost}");
    a.left_nothing("coordinator host");
    b.left_nothing("remote host");
    clean(&out);
}

/// The coordinator's host restarts its coordinator with remote agents
/// (`--fault kill:coordinator@1.0..1.2`). The hub keeps its ports on the services the agents
/// hold, the remote agents hold and republish through both bridges, the resumed coordinator
/// finds them alive (the hub's nodes) and continues at their newest tick: the run ends where
/// the in-process oracle does, to 1e-9 rad, as the single-host restart does.
#[test]
fn a_coordinator_restart_resumes_the_remote_agents_exactly() {
    let Some(h) = TwoHosts::up("a_coordinator_restart_resumes_the_remote_agents_exactly") else {
        return;
    };
    let out = out_dir("coord-restart");
    let sets = ["plant.t_final=2", "runtime.deadline_ms=4000"];
    let mut a = coordinator_host(&h, &out, &["--fault", "kill:coordinator@1.0..1.2"], &sets);
    let mut b = remote_host(&h, &out);
    let sa = a.finish(240.0, "the coordinator host");
    assert!(sa.success(), "coordinator host failed:\n{}", a.log());
    let sb = b.finish(60.0, "the remote host");
    assert!(sb.success(), "remote host failed:\n{}", b.log());

    let summary = json(&out.join("a/summary.json"));
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(summary["faults"][0]["effect"]["detected_as"], "resumed");
    assert_eq!(summary["agents_live"].as_u64(), Some(N as u64));
    let oracle = oracle(N, &sets);
    let worst = worst_gap(&summary, N, &sets);
    eprintln!("coordinator restart across hosts vs in-process: max |dx| = {worst:e} rad");
    assert!(worst <= 1e-9, "max |dx| = {worst:e}");
    let kl = summary["final_kl"].as_f64().expect("final KL");
    assert!(
        (kl - oracle.summary.final_kl).abs() <= 1e-9,
        "KL {kl} vs {}",
        oracle.summary.final_kl
    );
    a.left_nothing("coordinator host");
    b.left_nothing("remote host");
    clean(&out);
}

/// `--host-timeout` outside [1, 9] s, and an agent fault across hosts, are usage errors (exit
/// 2) naming the flag, with nothing started. Needs no namespaces.
#[test]
fn bad_host_flags_are_usage_errors() {
    let ringswarm = bin("ringswarm");
    for (extra, needle) in [
        (vec!["--host-timeout", "0.1"], "--host-timeout"),
        (vec!["--host-timeout", "60"], "--host-timeout"),
        (vec!["--fault", "kill:agent=3@0.5"], "--fault"),
        // the host timeout must be shorter than the agents' grace (both seconds)
        (
            vec![
                "--host-timeout",
                "5",
                "--set",
                "runtime.coordinator_grace=5",
            ],
            "must be shorter than runtime.coordinator_grace",
        ),
    ] {
        let o = Command::new(&ringswarm)
            .args([
                "run",
                "--quiet",
                "--agents",
                "6",
                "--listen",
                "quic/127.0.0.1:7447",
                "--remote-agents",
                "3..6",
                "--out",
            ])
            .arg(std::env::temp_dir().join(format!("ringswarm-hostflags-{}", std::process::id())))
            .args(&extra)
            .output()
            .expect("run ringswarm");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(
        std::env::temp_dir().join(format!("ringswarm-hostflags-{}", std::process::id())),
    );
}
