//! What the several-hosts tests share: two namespaced "hosts" on this machine
//! (`launch/scripts/two-hosts.sh`), the two launchers, and the in-process oracle to compare with.
//! Each test skips, with a `SKIP <test>: not root` line on stderr, only when not root; as root a
//! failed set-up fails the test with the script's stderr, and the namespaces are removed anyway.
#![allow(dead_code)]
use ringswarm::engine::run_inprocess;
use ringswarm_proto::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

pub const HUB: &str = "quic/10.77.0.1:7447";

/// Effective uid 0 (geteuid() == 0, read from /proc/self/status): what making network
/// namespaces needs.
pub fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|e| e == "0"))
        })
        .unwrap_or(false)
}

/// A fresh tag for a namespace script: 8 characters of [a-z0-9] (the scripts' limit), this
/// process's pid and a counter in base 36, so parallel tests and test binaries never collide.
fn fresh_tag() -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    fn base36(mut v: u64, width: usize) -> String {
        let mut s = vec![b'0'; width];
        for c in s.iter_mut().rev() {
            *c = b"0123456789abcdefghijklmnopqrstuvwxyz"[(v % 36) as usize];
            v /= 36;
        }
        String::from_utf8_lossy(&s).into_owned()
    }
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    // pids stay below 2^22 < 36^5; 36^3 = 46656 set-ups per test binary
    format!(
        "{}{}",
        base36(u64::from(std::process::id()), 5),
        base36(u64::from(n), 3)
    )
}

/// `SKIP <test>: <reason>` on the process's stderr itself, past libtest's capture (which
/// takes only `eprintln!`), so that a passing run shows it and `.ci/test-counts` counts it.
pub fn skip(test: &str, reason: &str) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(format!("SKIP {test}: {reason}\n").as_bytes());
}

/// The one reason the several-hosts tests skip.
pub const NOT_ROOT: &str = "not root (network namespaces need root)";

/// Runs `script ARGS… TAG` (a namespace script's `up`) with a fresh TAG and returns the guard
/// `guard(tag, script)` makes, whose drop runs the script's `down`. Not root: `Err` with the
/// reason to skip for ([`NOT_ROOT`], the only one), the script not run. Root: a failed set-up
/// panics with the script's stderr; the guard exists before the script runs, so the unwinding
/// panic still runs `down` on whatever half of it was made.
pub fn script_up<G>(
    root: bool,
    test: &str,
    script: &Path,
    args: &[&str],
    guard: impl FnOnce(String, PathBuf) -> G,
) -> Result<G, &'static str> {
    if !root {
        return Err(NOT_ROOT);
    }
    let tag = fresh_tag();
    let g = guard(tag.clone(), script.to_path_buf());
    let o = Command::new("bash")
        .arg(script)
        .args(args)
        .arg(&tag)
        .output()
        .unwrap_or_else(|e| panic!("{test}: cannot run {}: {e}", script.display()));
    assert!(
        o.status.success(),
        "{test}: `{} {} {tag}` failed ({}); its stderr:\n{}",
        script.display(),
        args.join(" "),
        o.status,
        String::from_utf8_lossy(&o.stderr).trim()
    );
    Ok(g)
}

/// [`script_up`] for a test: `None` after a `SKIP <test>: <reason>` line where it skips.
fn up_or_skip<G>(
    test: &str,
    script: &Path,
    args: &[&str],
    guard: impl FnOnce(String, PathBuf) -> G,
) -> Option<G> {
    match script_up(is_root(), test, script, args, guard) {
        Ok(g) => Some(g),
        Err(why) => {
            skip(test, why);
            None
        }
    }
}

/// A pair of namespaced hosts, removed on drop (also when a test fails).
pub struct TwoHosts {
    pub tag: String,
    pub script: PathBuf,
}

impl TwoHosts {
    /// The pair; `None` (skipped, the reason on stderr) when not root; a panic with the
    /// script's stderr when root and the set-up fails.
    pub fn up(test: &str) -> Option<Self> {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/scripts/two-hosts.sh");
        up_or_skip(test, &script, &["up"], |tag, script| Self { tag, script })
    }

    /// `args` on host `host` ("a" or "b"), stdout and stderr to `log`.
    pub fn spawn(&self, host: &str, args: &[&str], log: &Path) -> Child {
        let f = std::fs::File::create(log).expect("log file");
        Command::new("bash")
            .arg(&self.script)
            .args(["exec", &self.tag, host])
            .args(args)
            .stdin(Stdio::null())
            .stdout(f.try_clone().expect("log"))
            .stderr(f)
            .spawn()
            .expect("spawn on a host")
    }

    /// `args` on host `host`, output to `log`; once they ended the script lists what is left
    /// in that host's /dev/shm into `shm`.
    pub fn spawn_watched(&self, host: &str, args: &[&str], log: &Path, shm: &Path) -> HostRun {
        let exec = (&self.script, self.tag.as_str(), "TWO_HOSTS_SHM_LOG");
        spawn_watched(exec, host, args, log, shm)
    }

    /// The wire between the hosts, down or up.
    pub fn link(&self, state: &str) {
        let st = Command::new("bash")
            .arg(&self.script)
            .args(["link", &self.tag, state])
            .status()
            .expect("two-hosts.sh link");
        assert!(st.success(), "link {state} failed");
    }

    /// `args` on host `host`, run to the end; its stdout.
    pub fn output(&self, host: &str, args: &[&str]) -> String {
        let o = Command::new("bash")
            .arg(&self.script)
            .args(["exec", &self.tag, host])
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("run on a host");
        String::from_utf8_lossy(&o.stdout).into_owned()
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

pub fn bin(name: &str) -> String {
    ringswarm_launch::processes::binary(name)
        .expect("built binaries")
        .display()
        .to_string()
}

pub fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ringswarm-hostsec-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("out dir");
    d
}

pub fn wait_for(mut cond: impl FnMut() -> bool, secs: f64) -> bool {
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
pub fn finish(c: &mut Child, secs: f64, what: &str, log: &Path) -> std::process::ExitStatus {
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

pub fn log_of(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

pub fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("written")).expect("json")
}

/// `ringswarm run` on host a with agents `remote` on the other host (`extra`: more flags).
pub fn coordinator_host(
    h: &TwoHosts,
    out: &Path,
    n: usize,
    remote: &str,
    sets: &[&str],
    extra: &[&str],
) -> (Child, PathBuf) {
    let log = out.join("a.log");
    let ringswarm = bin("ringswarm");
    let n = n.to_string();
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
        remote,
        "--out",
        &o,
    ];
    args.extend_from_slice(extra);
    for s in sets {
        args.extend(["--set", s]);
    }
    let c = h.spawn("a", &args, &log);
    // the run's own certificates: the host's bundle is written before the hub listens
    if !extra.iter().any(|e| *e == "--tls-ca" || *e == "--insecure") {
        let creds = out.join("a/credentials");
        assert!(
            wait_for(|| creds.is_file(), 20.0),
            "no credentials: {}",
            log_of(&log)
        );
    }
    (c, log)
}

/// `ringswarm host` on host b with the run's bundle.
pub fn remote_host(h: &TwoHosts, out: &Path) -> (Child, PathBuf) {
    let creds = out.join("a/credentials").display().to_string();
    remote_host_with(h, out, HUB, &["--credentials", &creds])
}

/// `ringswarm host --connect HUB` on host b with `flags` (its certificates, or --insecure).
pub fn remote_host_with(h: &TwoHosts, out: &Path, hub: &str, flags: &[&str]) -> (Child, PathBuf) {
    let log = out.join("b.log");
    let o = out.join("b").display().to_string();
    let ringswarm = bin("ringswarm");
    let mut args = vec![ringswarm.as_str(), "host", "--connect", hub, "--out", &o];
    args.extend_from_slice(flags);
    let c = h.spawn("b", &args, &log);
    (c, log)
}

/// A CA of the test's own, written by `ringswarm-dev pki` into `dir` for a hub on `addr`
/// (`ca.pem`, `hub.*`, `host.*`, `expired.*`, `other-ca.pem`, `other.*`, the bundles
/// `hub.bundle` and `host.bundle`).
pub fn test_pki(dir: &Path, addr: &str) {
    let o = Command::new(bin("ringswarm-dev"))
        .args(["pki", "--out"])
        .arg(dir)
        .args(["--addr", addr])
        .output()
        .expect("ringswarm-dev pki");
    assert!(
        o.status.success(),
        "ringswarm-dev pki: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `dir/name` as a string, for command lines.
pub fn path_in(dir: &Path, name: &str) -> String {
    dir.join(name).display().to_string()
}

/// Children of process `pid` (they carry RINGSWARM_PARENT_PID=pid).
pub fn children_of(pid: u32) -> Vec<u32> {
    let needle = format!("{}={pid}", ringswarm_rt::guard::PARENT_ENV);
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

pub fn cmdline(pid: u32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|c| {
            c.split(|&b| b == 0)
                .map(|s| String::from_utf8_lossy(s).into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// Waits until `ringswarm host` (pid `host_pid`) runs at least one agent: its bridge has joined.
pub fn wait_joined(host_pid: u32, secs: f64) -> bool {
    wait_for(
        || {
            children_of(host_pid)
                .into_iter()
                .any(|p| cmdline(p).iter().any(|a| a.ends_with("ringswarm-agent")))
        },
        secs,
    )
}

/// The in-process run of the same scenario (`sets`, N agents): the oracle.
pub fn oracle(n: usize, sets: &[&str]) -> ringswarm::report::RunRecord {
    let mut all = vec![
        "runtime.engine=inprocess".to_string(),
        format!("swarm.agents={n}"),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    let s = Scenario::from_sources(None, &all).expect("scenario");
    run_inprocess(&s, &mut |_| {}).expect("inprocess")
}

/// max |x_hosts − x_inprocess| over the agents of `summary` (same ids, same order).
pub fn worst_gap(summary: &serde_json::Value, n: usize, sets: &[&str]) -> f64 {
    let o = oracle(n, sets);
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(summary["ticks"].as_u64(), Some(o.summary.ticks));
    let got = summary["final_positions"].as_array().expect("positions");
    assert_eq!(got.len(), o.summary.final_positions.len());
    let mut worst: f64 = 0.0;
    for (p, q) in got.iter().zip(&o.summary.final_positions) {
        assert_eq!(p[0].as_u64(), Some(q.0 as u64));
        worst = worst.max((p[1].as_f64().expect("x") - q.1).abs());
    }
    worst
}

/// K namespaced hosts (`launch/scripts/hosts.sh`): host a joined to each other host b, c, …
/// by a veth pair of its own, each with its own /dev/shm; removed on drop.
pub struct Hosts {
    pub tag: String,
    pub script: PathBuf,
}

impl Hosts {
    /// `k` hosts; `None` (skipped, the reason on stderr) when not root; a panic with the
    /// script's stderr when root and the set-up fails.
    pub fn up(k: usize, test: &str) -> Option<Self> {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/scripts/hosts.sh");
        let k = k.to_string();
        up_or_skip(test, &script, &["up", &k], |tag, script| Self {
            tag,
            script,
        })
    }

    /// The endpoint host a's hub for `host` listens on: `tcp/10.77.I.1:7447`.
    pub fn hub(&self, host: &str) -> String {
        let o = Command::new("bash")
            .arg(&self.script)
            .args(["addr", host])
            .output()
            .expect("hosts.sh addr");
        assert!(o.status.success(), "hosts.sh addr {host}");
        format!("quic/{}:7447", String::from_utf8_lossy(&o.stdout).trim())
    }

    /// `args` on `host`, output to `log`; once they ended the script lists what is left in
    /// that host's /dev/shm into `shm`.
    pub fn spawn(&self, host: &str, args: &[&str], log: &Path, shm: &Path) -> HostRun {
        let exec = (&self.script, self.tag.as_str(), "HOSTS_SHM_LOG");
        spawn_watched(exec, host, args, log, shm)
    }

    /// `args` on `host`, run to the end (no /dev/shm listing); its exit status and output.
    pub fn run(&self, host: &str, args: &[&str]) -> std::process::Output {
        Command::new("bash")
            .arg(&self.script)
            .args(["exec", &self.tag, host])
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("run on a host")
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(&self.script)
            .args(["down", &self.tag])
            .status();
    }
}

/// `args` on `host` through `exec` = (script, tag, the script's /dev/shm listing variable),
/// output to `log`, the listing to `shm`; the launcher's and the bridges' info lines (who
/// joined, rejoined, was lost, reported) are in the log.
fn spawn_watched(
    exec: (&PathBuf, &str, &str),
    host: &str,
    args: &[&str],
    log: &Path,
    shm: &Path,
) -> HostRun {
    let (script, tag, shm_var) = exec;
    let f = std::fs::File::create(log).expect("log file");
    let child = Command::new("bash")
        .arg(script)
        .args(["exec", tag, host])
        .args(args)
        .env(shm_var, shm)
        .env(
            "RINGSWARM_LOG",
            "warn,ringswarm_launch=info,ringswarm_bridge=info",
        )
        .stdin(Stdio::null())
        .stdout(f.try_clone().expect("log"))
        .stderr(f)
        .spawn()
        .expect("spawn on a host");
    let launcher = launcher_of(child.id());
    HostRun {
        child,
        launcher,
        log: log.to_path_buf(),
        shm: shm.to_path_buf(),
    }
}

/// The launcher a host's `sh` wrapper runs (its child once `mount` is done).
pub fn launcher_of(sh: u32) -> u32 {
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
pub struct HostRun {
    pub child: Child,
    pub launcher: u32,
    pub log: PathBuf,
    pub shm: PathBuf,
}

impl HostRun {
    pub fn finish(&mut self, secs: f64, what: &str) -> std::process::ExitStatus {
        finish(&mut self.child, secs, what, &self.log)
    }

    pub fn log(&self) -> String {
        log_of(&self.log)
    }

    /// No child of this host's launcher is left, and its /dev/shm is empty.
    pub fn left_nothing(&self, what: &str) {
        let kids = children_of(self.launcher);
        assert!(kids.is_empty(), "{what}: children left: {kids:?}");
        let shm = std::fs::read_to_string(&self.shm)
            .unwrap_or_else(|e| panic!("{what}: no /dev/shm listing: {e}"));
        assert!(shm.trim().is_empty(), "{what}: /dev/shm keeps\n{shm}");
    }

    /// The agents this host's launcher runs now.
    pub fn agents(&self) -> Vec<u32> {
        children_of(self.launcher)
            .into_iter()
            .filter(|&p| cmdline(p).iter().any(|a| a.ends_with("ringswarm-agent")))
            .collect()
    }

    /// The remote bridge under this host's launcher, if it runs.
    pub fn remote_bridge(&self) -> Option<u32> {
        children_of(self.launcher).into_iter().find(|&p| {
            let c = cmdline(p);
            c.iter().any(|a| a.ends_with("ringswarm-bridge")) && c.iter().any(|a| a == "remote")
        })
    }
}

/// Removes a passed test's outputs (kept with RINGSWARM_KEEP_OUT=1, to look at them).
pub fn clean(out: &Path) {
    if std::env::var_os("RINGSWARM_KEEP_OUT").is_none() {
        let _ = std::fs::remove_dir_all(out);
    }
}

/// The agent ids of `summary.json`'s final positions.
pub fn ids_of(summary: &serde_json::Value) -> Vec<u64> {
    summary["final_positions"]
        .as_array()
        .expect("positions")
        .iter()
        .filter_map(|p| p[0].as_u64())
        .collect()
}
