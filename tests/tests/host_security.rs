//! Several hosts, security (issue 12 item 5): a foreign Zenoh session on the run's network
//! cannot move any agent. Without the run's credentials Zenoh refuses its session; with a copy
//! of them (a stolen file) it can connect, sniff and publish on the run's keys, but the hub
//! answers one join per run and both bridges open only frames sealed with that join's key, so
//! everything it sends is refused, counted and logged, and lock-step still equals in-process
//! to 1e-9 rad. Also: nothing on the coordinator's host listens beyond the `--listen` address.
//!
//! Needs root (network namespaces): not root, each test prints `SKIP <test>: not root` and
//! returns; as root a failed namespace set-up fails the test.
mod host_support;
use host_support::*;
use std::path::Path;

/// The listening TCP sockets and all UDP sockets of the host `host`, from /proc/net.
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
        .filter(|l| !l.trim_start().starts_with("sl") && !l.trim().is_empty())
        .map(str::to_string)
        .collect();
    (listen, udp)
}

/// The rogue client (`ringswarm-dev rogue`) on host b: its one-line report.
fn rogue(h: &TwoHosts, out: &Path, name: &str, creds: Option<&Path>) -> serde_json::Value {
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
    let c = creds.map(|c| c.display().to_string());
    if let Some(c) = &c {
        args.extend(["--credentials", c]);
    }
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

/// ARCHITECTURE.md, several hosts: a rogue client, without and with the run's credentials,
/// publishing forged, replayed and garbage messages on the run's keys during a split lock-step
/// run; every agent ends where the in-process run puts it.
#[test]
fn a_rogue_client_cannot_move_any_agent() {
    let Some(h) = TwoHosts::up("a_rogue_client_cannot_move_any_agent") else {
        return;
    };
    let out = out_dir("rogue");
    // long enough (≈ 10 s here) for both rogues to act while it runs
    let sets = [
        "plant.t_final=6",
        "runtime.deadline_ms=4000",
        "control.delta=0.1pi",
    ];
    let (mut a, alog) = coordinator_host(&h, &out, 20, "10..20", &sets, &[]);
    let (mut b, blog) = remote_host(&h, &out);
    assert!(
        wait_joined(b.id(), 60.0),
        "the remote host never joined:\n{}\n{}",
        log_of(&alog),
        log_of(&blog)
    );

    // nothing listens on the coordinator's host but the one --listen endpoint, and no UDP
    // socket exists (Zenoh's scouting is off)
    let (listen, udp) = sockets(&h, "a");
    // 10.77.0.1:7447 as /proc/net/tcp spells it (address little-endian, port big-endian)
    assert_eq!(
        listen,
        vec!["01004D0A:1D17".to_string()],
        "listeners on host a"
    );
    assert!(udp.is_empty(), "UDP sockets on host a: {udp:?}");

    let refused = rogue(&h, &out, "rogue-without", None);
    assert_eq!(
        refused["session"], false,
        "no credentials, no session: {refused}"
    );
    assert_eq!(refused["sent"].as_u64(), Some(0));
    let stolen = out.join("a/credentials");
    let r = rogue(&h, &out, "rogue-stolen", Some(&stolen));
    assert_eq!(r["session"], true, "the stolen file opens a session: {r}");
    assert!(r["run"].is_string(), "it found the run by sniffing: {r}");
    assert_eq!(
        r["join"], "refused",
        "the run's one host already joined: {r}"
    );
    assert!(
        r["sniffed"].as_u64() > Some(0) && r["sent"].as_u64() > Some(100),
        "{r}"
    );
    assert!(
        r["tokens_dropped"].as_u64() > Some(3),
        "it withdrew tokens on the alive key: {r}"
    );

    let sa = finish(&mut a, 180.0, "the coordinator host", &alog);
    let sb = finish(&mut b, 30.0, "the remote host", &blog);
    assert!(sa.success(), "coordinator host failed:\n{}", log_of(&alog));
    assert!(sb.success(), "remote host failed:\n{}", log_of(&blog));

    let summary = json(&out.join("a/summary.json"));
    assert_eq!(summary["agents_live"].as_u64(), Some(20), "{summary}");
    let worst = worst_gap(&summary, 20, &sets);
    assert!(worst <= 1e-9, "max |x_hosts − x_inprocess| = {worst:e}");
    eprintln!("rogue vs in-process: max |dx| = {worst:e} rad");

    // both bridges counted and logged what they refused
    let hosts = json(&out.join("a/hosts.json"));
    let relay = &hosts["hosts"][1]["relay"];
    assert!(
        relay["refused_up"].as_u64() > Some(100),
        "the hub refused the forged states: {relay}"
    );
    assert_eq!(relay["refused_hellos"].as_u64(), Some(1), "{relay}");
    // the rogue's withdrawn tokens did not make the hub give the live host up
    assert!(
        hosts["hosts"][1]["lost"].is_null(),
        "the hub lost a live host to a rogue token: {hosts}"
    );
    let alog_text = log_of(&alog);
    assert!(
        alog_text.contains("refused a message on ringswarm/"),
        "the hub logs its refusals:\n{alog_text}"
    );
    let blog_text = log_of(&blog);
    assert!(
        blog_text.contains("refused a message on the down key"),
        "the remote bridge logs its refusals:\n{blog_text}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
