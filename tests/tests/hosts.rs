//! Several hosts on one machine (`launch/scripts/two-hosts.sh`): two network namespaces joined
//! by a veth pair, each "host" with its own /dev/shm. Host a runs `ringswarm run --listen …
//! --remote-agents …` (coordinator, local agents, hub bridge), host b `ringswarm host
//! --connect …` (remote bridge and the other agents); iceoryx2 inside each, Zenoh between.
//!
//! Needs root (network namespaces): not root, each test prints `SKIP <test>: not root` and
//! returns; as root a failed namespace set-up fails the test.
mod host_support;

use host_support::*;
use ringswarm::engine::run_inprocess;
use ringswarm_proto::scenario::Scenario;
use std::time::Duration;

/// ARCHITECTURE.md, "Several hosts": lock-step with 10 of 20 agents on the other host, over
/// a `quic/` link with the run's own certificates, equals the in-process run to 1e-9 rad; the
/// outputs say which host ran which agent and how the link was secured, and neither host leaves
/// anything behind.
#[test]
fn lockstep_split_over_two_hosts_equals_inprocess() {
    let Some(h) = TwoHosts::up("lockstep_split_over_two_hosts_equals_inprocess") else {
        return;
    };
    let out = out_dir("equiv");
    // Δ = 0.1π with 8 sectors (20 agents alone get one), so the remote host needs only
    // some of them
    let sets = [
        "plant.t_final=0.3",
        "runtime.deadline_ms=4000",
        "control.delta=0.1pi",
        "runtime.sectors=8",
    ];
    let (mut a, alog) = coordinator_host(&h, &out, 20, "10..20", &sets, &[]);
    let (mut b, blog) = remote_host(&h, &out);
    let sa = finish(&mut a, 120.0, "the coordinator host", &alog);
    let sb = finish(&mut b, 30.0, "the remote host", &blog);
    assert!(sa.success(), "coordinator host failed:\n{}", log_of(&alog));
    assert!(sb.success(), "remote host failed:\n{}", log_of(&blog));

    let summary = json(&out.join("a/summary.json"));
    let mut all = vec![
        "runtime.engine=inprocess".to_string(),
        "swarm.agents=20".into(),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    let s = Scenario::from_sources(None, &all).expect("scenario");
    let oracle = run_inprocess(&s, &mut |_| {}).expect("inprocess");
    assert_eq!(summary["complete"], true);
    assert_eq!(summary["ticks"].as_u64(), Some(oracle.summary.ticks));
    assert_eq!(summary["agents_live"].as_u64(), Some(20));
    let got = summary["final_positions"].as_array().expect("positions");
    assert_eq!(got.len(), 20);
    let mut worst: f64 = 0.0;
    for (p, q) in got.iter().zip(&oracle.summary.final_positions) {
        assert_eq!(p[0].as_u64(), Some(q.0 as u64));
        let x = p[1].as_f64().expect("x");
        worst = worst.max((x - q.1).abs());
    }
    assert!(worst <= 1e-9, "max |x_hosts − x_inprocess| = {worst:e}");
    eprintln!("two hosts vs in-process: max |dx| = {worst:e} rad");

    let hosts = json(&out.join("a/hosts.json"));
    let remote = &hosts["hosts"][1];
    assert_eq!(remote["role"], "remote");
    assert_eq!(hosts["insecure"], false, "{hosts}");
    assert_eq!(remote["link"], "quic", "{hosts}");
    assert_eq!(remote["ca"], "run", "{hosts}");
    assert_eq!(remote["credentials"], "credentials", "{hosts}");
    assert!(
        remote["host"].is_string(),
        "the joined host is named: {hosts}"
    );
    let ids: Vec<u64> = remote["agents"]
        .as_array()
        .expect("ids")
        .iter()
        .filter_map(|v| v.as_u64())
        .collect();
    assert_eq!(ids, (10..20).collect::<Vec<u64>>());
    assert_eq!(
        hosts["hosts"][0]["agents"].as_array().map(Vec::len),
        Some(10)
    );
    // the sensing rule across hosts: the remote host got only the sectors its agents touch
    let relay = &remote["relay"];
    let (sent, offered) = (
        relay["sectors_sent"].as_u64(),
        relay["sectors_offered"].as_u64(),
    );
    assert!(
        matches!((sent, offered), (Some(s), Some(o)) if s > 0 && s < o),
        "relay {relay}"
    );
    let host = json(&out.join("b/host.json"));
    assert_eq!(host["agents"].as_array().map(Vec::len), Some(10));
    // each host had its own /dev/shm: nothing of the run ever appeared in this one
    let run = summary["run_id"].as_str().unwrap_or_default();
    let ns = ringswarm_transport::iox::RunNamespace::new(run).expect("ns");
    assert!(ns.leftovers().is_empty(), "{:?}", ns.leftovers());
    let _ = std::fs::remove_dir_all(&out);
}

/// A bridge with another CA's bundle (another run's) is refused by the hub's mutual TLS, and
/// so is one speaking plain TCP (`--insecure`) to the hub's `quic/` port; the run then still
/// goes ahead with the right host.
#[test]
fn a_bridge_of_another_ca_is_refused() {
    let Some(h) = TwoHosts::up("a_bridge_of_another_ca_is_refused") else {
        return;
    };
    let out = out_dir("refused");
    let (mut a, alog) = coordinator_host(
        &h,
        &out,
        6,
        "3..6",
        &["plant.t_final=0.05", "runtime.deadline_ms=4000"],
        &[],
    );
    let pki = out.join("pki");
    test_pki(&pki, "10.77.0.1");
    let other = path_in(&pki, "host.bundle");
    let bridge = bin("ringswarm-bridge");
    let plain = HUB.replace("quic/", "tcp/");
    for (name, args) in [
        (
            "another CA",
            vec!["--connect", HUB, "--credentials", other.as_str()],
        ),
        ("plain TCP", vec!["--connect", plain.as_str(), "--insecure"]),
    ] {
        let log = out.join(format!("{}.log", name.replace(' ', "-")));
        let mut full = vec![bridge.as_str(), "remote", "--join-timeout", "3"];
        full.extend(args);
        let mut rogue = h.spawn("b", &full, &log);
        let st = finish(&mut rogue, 30.0, name, &log);
        assert!(!st.success(), "joined with {name}:\n{}", log_of(&log));
    }

    let (mut b, blog) = remote_host(&h, &out);
    assert!(
        finish(&mut a, 120.0, "the coordinator host", &alog).success(),
        "{}",
        log_of(&alog)
    );
    assert!(
        finish(&mut b, 30.0, "the remote host", &blog).success(),
        "{}",
        log_of(&blog)
    );
    assert_eq!(
        json(&out.join("a/summary.json"))["agents_live"].as_u64(),
        Some(6)
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// SIGKILL of an agent on the remote host: its bridge reports it gone, the hub drops its node
/// and the coordinator finds it dead as it would a local agent; the rest run to the end.
#[test]
fn a_sigkilled_remote_agent_is_detected_dead() {
    let Some(h) = TwoHosts::up("a_sigkilled_remote_agent_is_detected_dead") else {
        return;
    };
    let out = out_dir("kill");
    let (mut a, alog) = coordinator_host(
        &h,
        &out,
        10,
        "5..10",
        // long enough that the run is still going when the victim is killed (a quiet machine
        // ran t_f = 3 in under 1.5 s, and the kill then found agent 7 already gone)
        &["plant.t_final=20", "runtime.deadline_ms=500"],
        &[],
    );
    let (mut b, blog) = remote_host(&h, &out);
    let host_pid = b.id();
    let mut victim = None;
    assert!(
        wait_for(
            || {
                victim = children_of(host_pid).into_iter().find(|&p| {
                    let c = cmdline(p);
                    c.iter().any(|a| a.ends_with("ringswarm-agent"))
                        && c.windows(2).any(|w| w[0] == "--id" && w[1] == "7")
                });
                victim.is_some()
            },
            30.0
        ),
        "agent 7 never started on the remote host:\n{}",
        log_of(&blog)
    );
    // let the run start, then kill it
    std::thread::sleep(Duration::from_millis(1500));
    let pid = victim.expect("victim") as i32;
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill the remote agent");
    assert!(
        finish(&mut a, 120.0, "the coordinator host", &alog).success(),
        "{}",
        log_of(&alog)
    );
    let _ = finish(&mut b, 30.0, "the remote host", &blog);
    let summary = json(&out.join("a/summary.json"));
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(
        summary["agents_live"].as_u64(),
        Some(9),
        "{}",
        log_of(&alog)
    );
    let ids: Vec<u64> = summary["final_positions"]
        .as_array()
        .expect("positions")
        .iter()
        .filter_map(|p| p[0].as_u64())
        .collect();
    assert!(
        !ids.contains(&7),
        "the dead agent is out of the swarm: {ids:?}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
