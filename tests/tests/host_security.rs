//! Several hosts, security: the link between hosts is mutual TLS (over QUIC).
//!
//! - A foreign Zenoh client on the run's network gets no session: not without a certificate,
//!   not with one of another CA (another run's), not with an expired one signed by the run's CA,
//!   and not with a copy of the joined host's own certificate (the hub takes one session). The
//!   run goes on and lock-step still equals in-process to 1e-9 rad. Nothing on the coordinator's
//!   host listens beyond the `--listen` address.
//! - What travels on the wire during a run (captured on host a's end of the veth) holds none of
//!   the run's scenario text, no position of a known agent and no byte of a private key; the
//!   same capture of a plain `tcp/` run (`--insecure`) holds all three kinds, so the search
//!   finds them where they are.
//!
//! Needs root (network namespaces): not root, each test prints `SKIP <test>: not root` and
//! returns; as root a failed namespace set-up fails the test.
mod host_support;
use host_support::*;
use std::path::Path;

/// The listening TCP sockets and the local addresses of all UDP sockets of the host `host`,
/// from /proc/net (`ADDR:PORT` in hex, as the kernel spells them).
fn sockets(h: &TwoHosts, host: &str) -> (Vec<String>, Vec<String>) {
    let listen = h
        .output(host, &["cat", "/proc/net/tcp", "/proc/net/tcp6"])
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            // sl local remote st …; st 0A = LISTEN
            (f.len() > 3 && f[3] == "0A").then(|| f[1].to_string())
        })
        .collect();
    let udp = h
        .output(host, &["cat", "/proc/net/udp", "/proc/net/udp6"])
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.len() > 1 && f[0] != "sl").then(|| f[1].to_string())
        })
        .collect();
    (listen, udp)
}

/// The rogue client (`ringswarm-dev rogue`, a test tool) on host b with `flags`: its report.
fn rogue(h: &TwoHosts, out: &Path, name: &str, flags: &[&str]) -> serde_json::Value {
    let dev = bin("ringswarm-dev");
    let log = out.join(format!("{name}.log"));
    let mut args = vec![
        dev.as_str(),
        "rogue",
        "--connect",
        HUB,
        "--seconds",
        "2",
        "--ids",
        "0,5,10,15,19",
    ];
    args.extend_from_slice(flags);
    let mut p = h.spawn("b", &args, &log);
    let st = finish(&mut p, 60.0, name, &log);
    assert!(st.success(), "{name} failed:\n{}", log_of(&log));
    let text = log_of(&log);
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("{name} printed no report:\n{text}"));
    serde_json::from_str(line).expect("rogue report")
}

/// ARCHITECTURE.md, several hosts: with the user's own CA (`--tls-ca`, `--tls-cert`,
/// `--tls-key` on both sides), four rogue clients try to join during a split lock-step run;
/// none gets a session, and every agent ends where the in-process run puts it.
#[test]
fn rogue_clients_are_refused_and_the_run_goes_on() {
    let Some(h) = TwoHosts::up("rogue_clients_are_refused_and_the_run_goes_on") else {
        return;
    };
    let out = out_dir("rogue");
    let pki = out.join("pki");
    test_pki(&pki, "10.77.0.1");
    let p = |n: &str| path_in(&pki, n);
    let (ca, hub_pem, hub_key) = (p("ca.pem"), p("hub.pem"), p("hub.key"));
    let (host_pem, host_key) = (p("host.pem"), p("host.key"));
    // long enough (≈ 10 s here) for the rogues to try while it runs
    let sets = [
        "plant.t_final=4",
        "runtime.deadline_ms=4000",
        "control.delta=0.1pi",
    ];
    let brought = [
        "--tls-ca",
        &ca,
        "--tls-cert",
        &hub_pem,
        "--tls-key",
        &hub_key,
    ];
    let (mut a, alog) = coordinator_host(&h, &out, 20, "10..20", &sets, &brought);
    let host_flags = [
        "--tls-ca",
        &ca,
        "--tls-cert",
        &host_pem,
        "--tls-key",
        &host_key,
    ];
    let (mut b, blog) = remote_host_with(&h, &out, HUB, &host_flags);
    assert!(
        wait_joined(b.id(), 60.0),
        "the remote host never joined:\n{}\n{}",
        log_of(&alog),
        log_of(&blog)
    );

    // nothing listens on the coordinator's host but the one --listen endpoint (QUIC: one UDP
    // socket), no TCP port listens, and no other UDP socket exists (Zenoh's scouting is off)
    let (listen, udp) = sockets(&h, "a");
    assert!(listen.is_empty(), "TCP listeners on host a: {listen:?}");
    // 10.77.0.1:7447 as /proc/net/udp spells it (address little-endian, port big-endian)
    assert_eq!(
        udp,
        vec!["01004D0A:1D17".to_string()],
        "UDP sockets on host a"
    );

    let (other, other_key, expired, expired_key) = (
        p("other.pem"),
        p("other.key"),
        p("expired.pem"),
        p("expired.key"),
    );
    for (name, flags) in [
        ("rogue-no-certificate", vec!["--tls-ca", &ca]),
        (
            "rogue-other-ca",
            vec![
                "--tls-ca",
                &ca,
                "--tls-cert",
                &other,
                "--tls-key",
                &other_key,
            ],
        ),
        (
            "rogue-expired",
            vec![
                "--tls-ca",
                &ca,
                "--tls-cert",
                &expired,
                "--tls-key",
                &expired_key,
            ],
        ),
        // a copy of the joined host's own certificate: the hub takes one session
        (
            "rogue-stolen",
            vec![
                "--tls-ca",
                &ca,
                "--tls-cert",
                &host_pem,
                "--tls-key",
                &host_key,
            ],
        ),
    ] {
        let r = rogue(&h, &out, name, &flags);
        assert_eq!(r["session"], false, "{name} opened a session: {r}");
        assert_eq!(r["sent"].as_u64(), Some(0), "{name}: {r}");
        assert!(r["error"].is_string(), "{name} says why not: {r}");
    }

    let sa = finish(&mut a, 180.0, "the coordinator host", &alog);
    let sb = finish(&mut b, 30.0, "the remote host", &blog);
    assert!(sa.success(), "coordinator host failed:\n{}", log_of(&alog));
    assert!(sb.success(), "remote host failed:\n{}", log_of(&blog));

    let summary = json(&out.join("a/summary.json"));
    assert_eq!(summary["agents_live"].as_u64(), Some(20), "{summary}");
    let worst = worst_gap(&summary, 20, &sets);
    assert!(worst <= 1e-9, "max |x_hosts − x_inprocess| = {worst:e}");
    eprintln!("rogues vs in-process: max |dx| = {worst:e} rad");

    let hosts = json(&out.join("a/hosts.json"));
    assert_eq!(hosts["insecure"], false, "{hosts}");
    let remote = &hosts["hosts"][1];
    assert_eq!(remote["link"], "quic", "{hosts}");
    assert_eq!(remote["ca"], "brought", "{hosts}");
    assert!(
        remote["credentials"].is_null(),
        "no bundle written: {hosts}"
    );
    assert!(!out.join("a/credentials").exists());
    assert_eq!(remote["relay"]["refused_up"].as_u64(), Some(0), "{hosts}");
    assert!(remote["lost"].is_null(), "{hosts}");
    clean(&out);
}

/// Whether `needle` occurs in `hay`.
fn holds(hay: &[u8], needle: &[u8]) -> bool {
    !needle.is_empty() && hay.windows(needle.len()).any(|w| w == needle)
}

/// One short split run (N = 6, agents 3..6 on host b) over `hub`, host a's veth captured by
/// tcpdump for its whole length; returns the capture and the run's output folder.
fn captured_run(h: &TwoHosts, out: &Path, hub: &str, extra: &[&str], sets: &[&str]) -> Vec<u8> {
    use nix::sys::signal::{kill, Signal};
    use nix::unistd::Pid;
    let pcap = out.join("wire.pcap");
    let tlog = out.join("tcpdump.log");
    let veth = format!("rsv{}a", h.tag);
    let pcap_s = pcap.display().to_string();
    let mut dump = h.spawn(
        "a",
        &[
            "tcpdump", "-i", &veth, "-n", "-s", "0", "-U", "-Z", "root", "-w", &pcap_s,
        ],
        &tlog,
    );
    assert!(
        wait_for(|| log_of(&tlog).contains("listening on"), 20.0),
        "tcpdump did not start (it is installed by .ci/run):\n{}",
        log_of(&tlog)
    );
    let ringswarm = bin("ringswarm");
    let o = out.join("a").display().to_string();
    let alog = out.join("a.log");
    let mut args = vec![
        ringswarm.as_str(),
        "run",
        "--quiet",
        "--agents",
        "6",
        "--listen",
        hub,
        "--remote-agents",
        "3..6",
        "--out",
        &o,
    ];
    args.extend_from_slice(extra);
    for s in sets {
        args.extend(["--set", s]);
    }
    let mut a = h.spawn("a", &args, &alog);
    let creds = out.join("a/credentials");
    let flags: Vec<String> = if extra.contains(&"--insecure") {
        vec!["--insecure".into()]
    } else {
        assert!(
            wait_for(|| creds.is_file(), 20.0),
            "no credentials: {}",
            log_of(&alog)
        );
        vec!["--credentials".into(), creds.display().to_string()]
    };
    let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
    let (mut b, blog) = remote_host_with(h, out, hub, &flags);
    let sa = finish(&mut a, 120.0, "the coordinator host", &alog);
    let sb = finish(&mut b, 30.0, "the remote host", &blog);
    let _ = kill(Pid::from_raw(dump.id() as i32), Signal::SIGTERM);
    let _ = finish(&mut dump, 10.0, "tcpdump", &tlog);
    assert!(sa.success(), "coordinator host failed:\n{}", log_of(&alog));
    assert!(sb.success(), "remote host failed:\n{}", log_of(&blog));
    std::fs::read(&pcap).expect("the capture")
}

/// What must not be readable on the wire: the scenario's text (its keys and values as the
/// hub's welcome carries them, the run id), the final position of every agent as the f64 the
/// states and snapshots carry, and, given a bundle, its private key (PEM text and DER bytes).
fn secrets(out: &Path, bundle: Option<&str>) -> Vec<(String, Vec<u8>)> {
    let summary = json(&out.join("a/summary.json"));
    let mut v: Vec<(String, Vec<u8>)> = ["t_final", "deadline_ms", "von-mises", "[control]"]
        .iter()
        .map(|s| (format!("scenario text {s:?}"), s.as_bytes().to_vec()))
        .collect();
    let run = summary["run_id"].as_str().expect("run id").to_string();
    v.push((format!("run id {run:?}"), run.into_bytes()));
    for p in summary["final_positions"].as_array().expect("positions") {
        let x = p[1].as_f64().expect("x");
        v.push((
            format!("agent {} at x = {x}", p[0]),
            x.to_le_bytes().to_vec(),
        ));
    }
    // every sampled position (the states the agents published for those ticks, which the
    // remote agents' cross the link; the final positions are one step past the last state sent)
    let csv = std::fs::read_to_string(out.join("a/positions.csv")).expect("positions.csv");
    for line in csv.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        for (j, cell) in cells.iter().enumerate().skip(2) {
            if let Ok(x) = cell.parse::<f64>() {
                v.push((
                    format!("agent {} at tick {} x = {x}", j - 2, cells[0]),
                    x.to_le_bytes().to_vec(),
                ));
            }
        }
    }
    if let Some(text) = bundle {
        let key: String = text
            .split("-----BEGIN PRIVATE KEY-----")
            .nth(1)
            .and_then(|k| k.split("-----END").next())
            .expect("a key in the bundle")
            .split_whitespace()
            .collect();
        for line in key.as_bytes().chunks(32) {
            v.push(("the key's PEM text".into(), line.to_vec()));
        }
        let der = decode_base64(&key);
        // the key's secret part sits past its fixed header; any 16 bytes of it would tell
        for c in der[der.len() / 2..].chunks(16).filter(|c| c.len() == 16) {
            v.push(("the key's DER bytes".into(), c.to_vec()));
        }
    }
    v
}

/// Standard base64 (no line breaks) to bytes.
fn decode_base64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let (mut out, mut acc, mut bits) = (Vec::new(), 0u32, 0);
    for v in s.bytes().filter_map(val) {
        acc = (acc << 6) | u32::from(v);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

/// The veth during a run over `quic/` holds none of the run's secrets; over `tcp/`
/// (`--insecure`, recorded in hosts.json) the same search finds the scenario and the positions.
#[test]
fn the_wire_carries_no_scenario_position_or_key() {
    let Some(h) = TwoHosts::up("the_wire_carries_no_scenario_position_or_key") else {
        return;
    };
    let sets = [
        "plant.t_final=0.3",
        "runtime.deadline_ms=4000",
        "target.kind=von-mises",
    ];
    let out = out_dir("wire-quic");
    let wire = captured_run(&h, &out, HUB, &[], &sets);
    assert!(
        wire.len() > 20_000,
        "the capture holds the run's traffic: {} bytes",
        wire.len()
    );
    // QUIC v1 long-header packets (the TLS 1.3 handshake): a first byte with the header-form
    // and fixed bits set, then the version 0x00000001
    assert!(
        wire.windows(5)
            .any(|w| w[0] & 0xC0 == 0xC0 && w[1..] == [0, 0, 0, 1]),
        "no QUIC handshake captured"
    );
    let bundle = std::fs::read_to_string(out.join("a/credentials")).expect("bundle");
    let hosts = json(&out.join("a/hosts.json"));
    assert_eq!(hosts["insecure"], false, "{hosts}");
    assert_eq!(hosts["hosts"][1]["ca"], "run", "{hosts}");
    for (what, bytes) in secrets(&out, Some(&bundle)) {
        assert!(!holds(&wire, &bytes), "the quic/ wire shows {what}");
    }
    clean(&out);

    // the control: in clear, the same search finds what it looks for
    let out = out_dir("wire-tcp");
    let plain = "tcp/10.77.0.1:7448";
    let wire = captured_run(&h, &out, plain, &["--insecure"], &sets);
    let hosts = json(&out.join("a/hosts.json"));
    assert_eq!(hosts["insecure"], true, "{hosts}");
    assert_eq!(hosts["hosts"][1]["link"], "tcp", "{hosts}");
    let found: Vec<String> = secrets(&out, None)
        .into_iter()
        .filter(|(_, b)| holds(&wire, b))
        .map(|(w, _)| w)
        .collect();
    for kind in ["scenario text", "run id", "agent "] {
        assert!(
            found.iter().any(|w| w.starts_with(kind)),
            "the tcp/ wire should show {kind}…; found {found:?}"
        );
    }
    clean(&out);
}
