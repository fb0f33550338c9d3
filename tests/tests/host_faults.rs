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
//! Needs root and network namespaces: each test says why and passes without running where
//! they cannot be made.
use ringswarm_launch::engine::run_inprocess;
use ringswarm_proto::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const HUB: &str = "tcp/10.77.0.1:7447";
const N: usize = 20;
const REMOTE: &str = "16..20";

/// Effective uid 0, from /proc.
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|e| e == "0"))
        })
        .unwrap_or(false)
}

/// A pair of namespaced hosts, removed on drop (also when a test fails).
struct TwoHosts {
    tag: String,
    script: PathBuf,
}

impl TwoHosts {
    /// The pair, or `None` (with the reason on stderr) where it cannot be made.
    fn up(test: &str) -> Option<Self> {
        if !is_root() {
            eprintln!("SKIP {test}: needs root to make network namespaces");
            return None;
        }
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/scripts/two-hosts.sh");
        match Command::new("bash").arg(&script).arg("up").output() {
            Ok(o) if o.status.success() => Some(Self {
                tag: String::from_utf8_lossy(&o.stdout).trim().to_string(),
                script,
            }),
            Ok(o) => {
                eprintln!(
                    "SKIP {test}: network namespaces unavailable: {}",
                    String::from_utf8_lossy(&o.stderr).trim()
                );
                None
            }
            Err(e) => {
                eprintln!("SKIP {test}: cannot run {}: {e}", script.display());
                None
            }
        }
    }

    /// `args` on host `host`, output to `log`; once they ended the script lists what is left
    /// in that host's /dev/shm into `shm`.
    fn spawn(&self, host: &str, args: &[&str], log: &Path, shm: &Path) -> Child {
        let f = std::fs::File::create(log).expect("log file");
        Command::new("bash")
            .arg(&self.script)
            .args(["exec", &self.tag, host])
            .args(args)
            .env("TWO_HOSTS_SHM_LOG", shm)
            // the launcher's info lines say when agents rejoin
            .env("RINGSWARM_LOG", "warn,ringswarm_launch=info")
            .stdin(Stdio::null())
            .stdout(f.try_clone().expect("log"))
            .stderr(f)
            .spawn()
            .expect("spawn on a host")
    }

    /// The wire between the hosts, down or up.
    fn link(&self, state: &str) {
        let st = Command::new("bash")
            .arg(&self.script)
            .args(["link", &self.tag, state])
            .status()
            .expect("two-hosts.sh link");
        assert!(st.success(), "link {state} failed");
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(&self.script)
            .args(["down", &self.tag])
            .status();
    }
}

fn bin(name: &str) -> String {
    ringswarm_launch::processes::binary(name)
        .expect("built binaries")
        .display()
        .to_string()
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "ringswarm-hostfaults-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("out dir");
    d
}

/// Removes a passed test's outputs (kept with RINGSWARM_KEEP_OUT=1, to look at them).
fn clean(out: &Path) {
    if std::env::var_os("RINGSWARM_KEEP_OUT").is_none() {
        let _ = std::fs::remove_dir_all(out);
    }
}

fn wait_for(mut cond: impl FnMut() -> bool, secs: f64) -> bool {
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < secs {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// Waits for `c` to exit within `secs`; kills it (and fails) otherwise.
fn finish(c: &mut Child, secs: f64, what: &str, log: &Path) -> std::process::ExitStatus {
    let mut st = None;
    wait_for(
        || {
            st = c.try_wait().ok().flatten();
            st.is_some()
        },
        secs,
    );
    match st {
        Some(s) => s,
        None => {
            let _ = c.kill();
            let _ = c.wait();
            panic!(
                "{what} did not end within {secs} s; its log:\n{}",
                log_of(log)
            );
        }
    }
}

fn log_of(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("written")).expect("json")
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// Children of process `pid` (they carry RINGSWARM_PARENT_PID=pid).
fn children_of(pid: u32) -> Vec<u32> {
    let needle = format!("{}={pid}", ringswarm_proto::guard::PARENT_ENV);
    let mut v = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if let Ok(env) = std::fs::read(format!("/proc/{p}/environ")) {
            if env.split(|&b| b == 0).any(|kv| kv == needle.as_bytes()) {
                v.push(p);
            }
        }
    }
    v
}

fn cmdline(pid: u32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|c| {
            c.split(|&b| b == 0)
                .map(|s| String::from_utf8_lossy(s).into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// The launcher a host's `sh` wrapper runs (its child once `mount` is done).
fn launcher_of(sh: u32) -> u32 {
    let mut pid = None;
    assert!(
        wait_for(
            || {
                pid = std::fs::read_to_string(format!("/proc/{sh}/task/{sh}/children"))
                    .ok()
                    .and_then(|t| {
                        t.split_whitespace()
                            .filter_map(|p| p.parse::<u32>().ok())
                            .find(|&p| {
                                cmdline(p)
                                    .first()
                                    .is_some_and(|c| c.ends_with("/ringswarm"))
                            })
                    });
                pid.is_some()
            },
            20.0
        ),
        "no launcher under {sh}"
    );
    pid.expect("launcher")
}

/// One host's processes: the wrapper, the launcher, the log and the /dev/shm listing.
struct HostRun {
    child: Child,
    launcher: u32,
    log: PathBuf,
    shm: PathBuf,
}

impl HostRun {
    fn finish(&mut self, secs: f64, what: &str) -> std::process::ExitStatus {
        finish(&mut self.child, secs, what, &self.log)
    }

    fn log(&self) -> String {
        log_of(&self.log)
    }

    /// No child of this host's launcher is left, and its /dev/shm is empty.
    fn left_nothing(&self, what: &str) {
        let kids = children_of(self.launcher);
        assert!(kids.is_empty(), "{what}: children left: {kids:?}");
        let shm = std::fs::read_to_string(&self.shm)
            .unwrap_or_else(|e| panic!("{what}: no /dev/shm listing: {e}"));
        assert!(shm.trim().is_empty(), "{what}: /dev/shm keeps\n{shm}");
    }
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
    let child = h.spawn("a", &args, &log, &shm);
    let launcher = launcher_of(child.id());
    let creds = out.join("a/credentials");
    assert!(
        wait_for(|| creds.is_file(), 20.0),
        "no credentials: {}",
        log_of(&log)
    );
    HostRun {
        child,
        launcher,
        log,
        shm,
    }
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
    let child = h.spawn("b", &args, &log, &shm);
    let launcher = launcher_of(child.id());
    HostRun {
        child,
        launcher,
        log,
        shm,
    }
}

/// Waits until every remote agent runs under host b's launcher, then a little longer (the run
/// has started: the coordinator waits for all 20 initial states).
fn wait_for_remote_agents(b: &HostRun) {
    assert!(
        wait_for(
            || {
                children_of(b.launcher)
                    .into_iter()
                    .filter(|&p| cmdline(p).iter().any(|a| a.ends_with("ringswarm-agent")))
                    .count()
                    == 4
            },
            60.0
        ),
        "the remote agents never started:\n{}",
        b.log()
    );
    std::thread::sleep(Duration::from_millis(1500));
}

/// The remote bridge under host b's launcher.
fn remote_bridge(b: &HostRun) -> u32 {
    children_of(b.launcher)
        .into_iter()
        .find(|&p| {
            let c = cmdline(p);
            c.iter().any(|a| a.ends_with("ringswarm-bridge")) && c.iter().any(|a| a == "remote")
        })
        .expect("the remote bridge runs")
}

fn ids_of(summary: &serde_json::Value) -> Vec<u64> {
    summary["final_positions"]
        .as_array()
        .expect("positions")
        .iter()
        .filter_map(|p| p[0].as_u64())
        .collect()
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

/// SIGKILL of the remote host's bridge mid-run. Its liveliness token goes with its Zenoh
/// session at once, so the hub drops the 4 nodes it stood in for within a fraction of a
/// second: the coordinator finds those agents dead and the run completes with the 16 local
/// ones. On host b the agents, without their world, hold and stop by themselves after
/// `runtime.coordinator_grace` (exit 4), and `ringswarm host` exits non-zero saying the host
/// lost the run.
#[test]
fn a_sigkilled_remote_bridge_loses_its_host_and_the_run_goes_on() {
    let Some(h) = TwoHosts::up("a_sigkilled_remote_bridge_loses_its_host_and_the_run_goes_on")
    else {
        return;
    };
    let out = out_dir("bridge-kill");
    let sets = ["plant.t_final=12", "runtime.coordinator_grace=2"];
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
    assert!(reason.contains("liveliness"), "{lost}");
    let noticed_ms = lost["unix_ms"].as_u64().expect("when") as i64 - killed_ms as i64;
    eprintln!("remote bridge SIGKILL: host lost after {noticed_ms} ms");
    assert!(
        (0..2000).contains(&noticed_ms),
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
    let mut all = vec![
        "runtime.engine=inprocess".to_string(),
        format!("swarm.agents={N}"),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    let s = Scenario::from_sources(None, &all).expect("scenario");
    let oracle = run_inprocess(&s, &mut |_| {}).expect("inprocess");
    let got = summary["final_positions"].as_array().expect("positions");
    assert_eq!(got.len(), N);
    let mut worst: f64 = 0.0;
    for (p, q) in got.iter().zip(&oracle.summary.final_positions) {
        assert_eq!(p[0].as_u64(), Some(q.0 as u64));
        worst = worst.max((p[1].as_f64().expect("x") - q.1).abs());
    }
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
    ] {
        let o = Command::new(&ringswarm)
            .args([
                "run",
                "--quiet",
                "--agents",
                "6",
                "--listen",
                "tcp/127.0.0.1:7447",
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
