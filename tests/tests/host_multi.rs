//! Several remote hosts in one run (`launch/scripts/hosts.sh 3`): host a runs `ringswarm run`
//! with `--remote-agents 10..20 --listen quic/10.77.1.1:7447 --remote-agents 20..30 --listen
//! quic/10.77.2.1:7447` (coordinator, agents 0..10, one hub bridge per remote host); hosts b
//! and c, each in its own network namespace with its own /dev/shm and its own veth to host a,
//! run `ringswarm host --connect …` with their own bundle.
//!
//! Each namespaced test ends with "nothing left behind": no child of any launcher, nothing in
//! any host's /dev/shm (listed by the script after its launcher ended) nor in this one's.
//!
//! Needs root (network namespaces): not root, each test prints `SKIP <test>: not root` and
//! returns; as root a failed namespace set-up fails the test.
mod host_support;

use host_support::*;
use std::path::Path;
use std::process::Command;

const N: usize = 30;
/// The remote hosts, their agents and their bundle on host a.
const REMOTES: [(&str, &str, &str); 2] = [
    ("b", "10..20", "credentials-10-20"),
    ("c", "20..30", "credentials-20-30"),
];

/// `ringswarm run` on host a with agents 10..20 on host b and 20..30 on host c; returns once
/// both credentials files exist.
fn coordinator_host(h: &Hosts, out: &Path, sets: &[&str]) -> HostRun {
    let ringswarm = bin("ringswarm");
    let n = N.to_string();
    let o = out.join("a").display().to_string();
    let hubs: Vec<String> = REMOTES.iter().map(|r| h.hub(r.0)).collect();
    let mut args = vec![
        ringswarm.as_str(),
        "run",
        "--quiet",
        "--agents",
        &n,
        "--out",
        &o,
    ];
    for (r, hub) in REMOTES.iter().zip(&hubs) {
        args.extend(["--remote-agents", r.1, "--listen", hub]);
    }
    for s in sets {
        args.extend(["--set", s]);
    }
    let a = h.spawn("a", &args, &out.join("a.log"), &out.join("a.shm"));
    for r in REMOTES {
        let creds = out.join("a").join(r.2);
        assert!(
            wait_for(|| creds.is_file(), 20.0),
            "no {}: {}",
            r.2,
            a.log()
        );
    }
    a
}

/// `ringswarm host` on `host` with its own credentials file.
fn remote_host(h: &Hosts, out: &Path, host: &str) -> HostRun {
    let r = REMOTES.iter().find(|r| r.0 == host).expect("a remote host");
    let creds = out.join("a").join(r.2).display().to_string();
    let o = out.join(host).display().to_string();
    let hub = h.hub(host);
    let name = format!("rack-{host}");
    let ringswarm = bin("ringswarm");
    let args = [
        ringswarm.as_str(),
        "host",
        "--connect",
        &hub,
        "--credentials",
        &creds,
        "--out",
        &o,
        "--name",
        &name,
    ];
    h.spawn(
        host,
        &args,
        &out.join(format!("{host}.log")),
        &out.join(format!("{host}.shm")),
    )
}

fn ids(v: &serde_json::Value) -> Vec<u64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not a list: {v}"))
        .iter()
        .filter_map(|i| i.as_u64())
        .collect()
}

/// Lock-step, N = 30 split 10/10/10 over three hosts, equals the in-process run to 1e-9 rad.
/// `hosts.json` and `summary.json` record each host and its agents; each host's bundle
/// is its own (host c's is refused by host b's hub); nothing is left on any host.
#[test]
fn lockstep_split_over_three_hosts_equals_inprocess() {
    let Some(h) = Hosts::up(3, "lockstep_split_over_three_hosts_equals_inprocess") else {
        return;
    };
    let out = out_dir("multi-equiv");
    // Δ = 0.1π with 8 sectors (30 agents alone get one), so each remote host needs
    // only some of them
    let sets = [
        "plant.t_final=0.3",
        "runtime.deadline_ms=4000",
        "control.delta=0.1pi",
        "runtime.sectors=8",
    ];
    let mut a = coordinator_host(&h, &out, &sets);
    let (creds_b, creds_c) = (
        std::fs::read_to_string(out.join("a").join(REMOTES[0].2)).expect("creds b"),
        std::fs::read_to_string(out.join("a").join(REMOTES[1].2)).expect("creds c"),
    );
    assert_ne!(creds_b, creds_c, "each host gets a bundle of its own");
    // host c's bundle does not open host b's hub (each host's link has a CA of its own)
    let bridge = bin("ringswarm-bridge");
    let wrong = out.join("a").join(REMOTES[1].2).display().to_string();
    let hub_b = h.hub("b");
    let o = h.run(
        "b",
        &[
            &bridge,
            "remote",
            "--connect",
            &hub_b,
            "--credentials",
            &wrong,
            "--join-timeout",
            "3",
        ],
    );
    assert!(
        !o.status.success(),
        "host c's credentials joined host b's hub: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let mut b = remote_host(&h, &out, "b");
    let mut c = remote_host(&h, &out, "c");
    let sa = a.finish(180.0, "the coordinator host");
    let sb = b.finish(60.0, "host b");
    let sc = c.finish(60.0, "host c");
    assert!(sa.success(), "coordinator host failed:\n{}", a.log());
    assert!(sb.success(), "host b failed:\n{}", b.log());
    assert!(sc.success(), "host c failed:\n{}", c.log());

    let summary = json(&out.join("a/summary.json"));
    assert_eq!(summary["agents_live"].as_u64(), Some(N as u64), "{summary}");
    let worst = worst_gap(&summary, N, &sets);
    eprintln!("three hosts vs in-process: max |dx| = {worst:e} rad");
    assert!(worst <= 1e-9, "max |x_hosts − x_inprocess| = {worst:e}");

    let hosts = json(&out.join("a/hosts.json"));
    let list = hosts["hosts"].as_array().expect("hosts");
    assert_eq!(list.len(), 3, "{hosts}");
    assert_eq!(list[0]["role"], "coordinator");
    assert_eq!(ids(&list[0]["agents"]), (0..10).collect::<Vec<u64>>());
    for (e, (host, range, file)) in list[1..].iter().zip(REMOTES) {
        let (lo, hi) = range.split_once("..").expect("A..B");
        let want: Vec<u64> = (lo.parse().expect("A")..hi.parse().expect("B")).collect();
        assert_eq!(e["role"], "remote", "{e}");
        assert_eq!(
            e["host"],
            format!("rack-{host}"),
            "`ringswarm host --name`: {e}"
        );
        assert_eq!(e["status"], "ran", "{e}");
        assert_eq!(e["endpoint"].as_str(), Some(h.hub(host).as_str()), "{e}");
        assert_eq!(e["credentials"].as_str(), Some(file), "{e}");
        assert_eq!(ids(&e["agents"]), want, "{e}");
        assert!(e["lost"].is_null(), "{e}");
        // the sensing rule per host: only the sectors its own agents touch
        let relay = &e["relay"];
        let (sent, offered) = (
            relay["sectors_sent"].as_u64(),
            relay["sectors_offered"].as_u64(),
        );
        assert!(
            matches!((sent, offered), (Some(s), Some(o)) if s > 0 && s < o),
            "relay {relay}"
        );
        assert_eq!(relay["exits"].as_array().map(Vec::len), Some(10), "{e}");
        let host_json = json(&out.join(host).join("host.json"));
        assert_eq!(ids(&host_json["agents"]), want);
    }
    let remote = &summary["remote_agents"];
    assert_eq!(remote["reported"].as_u64(), Some(20), "{remote}");
    let per_host = remote["hosts"].as_array().expect("remote_agents.hosts");
    assert_eq!(per_host.len(), 2, "{remote}");
    for e in per_host {
        assert_eq!(e["status"], "ran", "{e}");
        assert_eq!(e["reported"].as_u64(), Some(10), "{e}");
    }

    a.left_nothing("coordinator host");
    b.left_nothing("host b");
    c.left_nothing("host c");
    let run = summary["run_id"].as_str().unwrap_or_default();
    let ns = ringswarm_transport::iox::RunNamespace::new(run).expect("ns");
    assert!(ns.leftovers().is_empty(), "{:?}", ns.leftovers());
    clean(&out);
}

/// One of the two remote hosts is lost mid-run (SIGKILL of host c's bridge): its hub drops
/// the nodes of agents 20..30, the coordinator finds them dead and the run completes with the
/// 20 others; host b's agents run to the end and report back, host c's hold and stop by
/// themselves and `ringswarm host` there fails saying the host lost the run. Nothing is left on
/// any host.
#[test]
fn one_lost_host_of_two_leaves_the_run_going() {
    let Some(h) = Hosts::up(3, "one_lost_host_of_two_leaves_the_run_going") else {
        return;
    };
    let out = out_dir("multi-lost");
    // a killed bridge on quic/ is heard of no more and given up after the host timeout (3 s);
    // until then the lock-step waits for its agents, so host b's agents must hold longer than
    // that without a tick (the default grace, 5 s)
    let sets = ["plant.t_final=12", "runtime.coordinator_grace=5"];
    let mut a = coordinator_host(&h, &out, &sets);
    let mut b = remote_host(&h, &out, "b");
    let mut c = remote_host(&h, &out, "c");
    for (r, name) in [(&b, "b"), (&c, "c")] {
        assert!(
            wait_for(|| r.agents().len() == 10, 60.0),
            "host {name}'s agents never all started:\n{}",
            r.log()
        );
    }
    // the run has started (the coordinator waits for all 30 initial states)
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let victim = c.remote_bridge().expect("host c's bridge runs");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(victim as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill host c's bridge");

    let sa = a.finish(240.0, "the coordinator host");
    assert!(sa.success(), "coordinator host failed:\n{}", a.log());
    let sb = b.finish(60.0, "host b");
    assert!(sb.success(), "host b failed:\n{}", b.log());
    let sc = c.finish(60.0, "host c");
    assert!(!sc.success(), "host c should fail:\n{}", c.log());
    assert!(c.log().contains("this host lost the run"), "{}", c.log());

    let summary = json(&out.join("a/summary.json"));
    assert_eq!(summary["complete"], true, "{summary}\n{}", a.log());
    assert_eq!(summary["agents_live"].as_u64(), Some(20), "{}", a.log());
    assert_eq!(ids_of(&summary), (0..20).collect::<Vec<u64>>());
    let kl = summary["kl"].as_array().expect("kl");
    let first = kl.first().and_then(|p| p[1].as_f64()).expect("kl(0)");
    let last = summary["final_kl"].as_f64().expect("final KL");
    assert!(last.is_finite() && last < first, "KL {first} -> {last}");

    let hosts = json(&out.join("a/hosts.json"));
    let (hb, hc) = (&hosts["hosts"][1], &hosts["hosts"][2]);
    assert_eq!(hb["status"], "ran", "{hosts}");
    assert!(hb["lost"].is_null(), "{hosts}");
    assert_eq!(hb["relay"]["exits"].as_array().map(Vec::len), Some(10));
    assert_eq!(hc["status"], "lost", "{hosts}");
    assert_eq!(ids(&hc["lost"]["agents"]), (20..30).collect::<Vec<u64>>());
    let reason = hc["lost"]["reason"].as_str().unwrap_or_default();
    assert!(reason.contains("nothing heard from it"), "{hosts}");
    let per_host = &summary["remote_agents"]["hosts"];
    assert_eq!(per_host[0]["status"], "ran", "{per_host}");
    assert_eq!(per_host[0]["reported"].as_u64(), Some(10), "{per_host}");
    assert_eq!(per_host[1]["status"], "lost", "{per_host}");
    assert_eq!(per_host[1]["reported"].as_u64(), Some(0), "{per_host}");
    assert_eq!(summary["remote_agents"]["reported"].as_u64(), Some(10));

    a.left_nothing("coordinator host");
    b.left_nothing("host b");
    c.left_nothing("host c");
    clean(&out);
}

/// Bad combinations of `--listen` and `--remote-agents` are usage errors (exit 2) naming the
/// flag, with nothing started: no credentials written, no output directory made. Needs no
/// namespaces.
#[test]
fn bad_several_host_flags_are_usage_errors() {
    let ringswarm = bin("ringswarm");
    let (l1, l2) = ("quic/127.0.0.1:7447", "quic/127.0.0.1:7448");
    let pki = std::env::temp_dir().join(format!("ringswarm-multiflags-pki-{}", std::process::id()));
    test_pki(&pki, "10.77.0.1");
    let p = |n: &str| path_in(&pki, n);
    let (ca, hub_pem, hub_key, expired) =
        (p("ca.pem"), p("hub.pem"), p("hub.key"), p("expired.pem"));
    let out = std::env::temp_dir().join(format!("ringswarm-multiflags-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    for (args, needle) in [
        // one --listen for two ranges
        (
            vec!["--remote-agents", "10..20,20..30", "--listen", l1],
            "--listen",
        ),
        // two --listen for one range
        (
            vec!["--remote-agents", "10..20", "--listen", l1, "--listen", l2],
            "--listen",
        ),
        // overlapping ranges
        (
            vec![
                "--remote-agents",
                "10..20",
                "--remote-agents",
                "15..30",
                "--listen",
                l1,
                "--listen",
                l2,
            ],
            "--remote-agents",
        ),
        // an id beyond N
        (
            vec![
                "--remote-agents",
                "10..20,20..31",
                "--listen",
                &format!("{l1},{l2}"),
            ],
            "--remote-agents",
        ),
        // the same port on the same address
        (
            vec![
                "--remote-agents",
                "10..20,20..30",
                "--listen",
                l1,
                "--listen",
                l1,
            ],
            "--listen",
        ),
        // --listen without --remote-agents
        (vec!["--listen", l1], "--remote-agents"),
        // plain TCP without --insecure
        (
            vec![
                "--remote-agents",
                "10..20",
                "--listen",
                "tcp/127.0.0.1:7447",
            ],
            "--insecure",
        ),
        // a brought certificate for another address than the hub's
        (
            vec![
                "--remote-agents",
                "10..20",
                "--listen",
                l1,
                "--tls-ca",
                &ca,
                "--tls-cert",
                &hub_pem,
                "--tls-key",
                &hub_key,
            ],
            "does not name 127.0.0.1",
        ),
        // an expired brought certificate, a missing CA file
        (
            vec![
                "--remote-agents",
                "10..20",
                "--listen",
                l1,
                "--tls-ca",
                &ca,
                "--tls-cert",
                &expired,
                "--tls-key",
                &hub_key,
            ],
            "not valid now",
        ),
        (
            vec![
                "--remote-agents",
                "10..20",
                "--listen",
                l1,
                "--tls-ca",
                "/nonexistent/ca.pem",
                "--tls-cert",
                &hub_pem,
                "--tls-key",
                &hub_key,
            ],
            "--tls-ca",
        ),
    ] {
        let o = Command::new(&ringswarm)
            .args(["run", "--quiet", "--agents", "30", "--out"])
            .arg(&out)
            .args(&args)
            .output()
            .expect("run ringswarm");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?}: something was started: {out:?}");
    }
    // `ringswarm host --name`: a name that would need quoting is refused before anything starts
    for bad in ["a b", "", "x/y"] {
        let o = Command::new(&ringswarm)
            .args(["host", "--connect", l1, "--name", bad, "--out"])
            .arg(&out)
            .output()
            .expect("run ringswarm host");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "--name {bad:?}: {err}");
        assert!(err.contains("--name"), "--name {bad:?}: {err}");
        assert!(!out.exists(), "--name {bad:?}: something was started");
    }
    // `ringswarm host`: plain TCP only with --insecure, quic/ only with certificates
    for (args, needle) in [
        (vec!["--connect", "tcp/127.0.0.1:7447"], "--insecure"),
        (vec!["--connect", l1], "--credentials"),
        (
            vec!["--connect", l1, "--credentials", "/nonexistent/bundle"],
            "/nonexistent/bundle",
        ),
    ] {
        let o = Command::new(&ringswarm)
            .arg("host")
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .expect("run ringswarm host");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&pki);
}
