//! The event-only floor probe of `bench scaling` (`ringswarm-dev floor-world`) with a
//! wake-up tree: every agent answers every round, a leader that dies fails the probe instead of
//! hanging it or passing it, and neither leaves a process or an iceoryx2 file behind.
use ringswarm_rt::guard::PARENT_ENV;
use ringswarm_transport::iox::RunNamespace;
use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn run_id(tag: &str) -> String {
    format!("flt{tag}{:x}", std::process::id() & 0xffffff)
}

/// `floor-world` with this test as its launcher (the orphan guard takes the probe down with us).
fn world(run: &str, agents: usize, ticks: usize, tree: (usize, usize), extra: &[&str]) -> Child {
    let bin = ringswarm_launch::processes::binary("ringswarm-dev").expect("ringswarm-dev binary");
    Command::new(bin)
        .args(["floor-world", "--run", run, "--agents"])
        .arg(agents.to_string())
        .arg("--ticks")
        .arg(ticks.to_string())
        .arg("--tree-fanout")
        .arg(tree.0.to_string())
        .arg("--tree-levels")
        .arg(tree.1.to_string())
        .args(extra)
        .env(PARENT_ENV, std::process::id().to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn floor-world")
}

/// Command lines (NUL → space) of the floor agents of `run`.
fn agents_of(run: &str) -> Vec<(u32, String)> {
    let needle = format!(" floor-agent --run {run} ");
    let mut v = Vec::new();
    for e in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) {
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            if cmd.contains(&needle) {
                v.push((pid, cmd));
            }
        }
    }
    v
}

/// Where `pid` is: its state and kernel wait channel, for a probe that did not finish.
fn whereabouts(pid: u32) -> String {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let state = stat
        .rfind(')')
        .and_then(|i| stat[i + 2..].split_whitespace().next())
        .unwrap_or("?")
        .to_string();
    let wchan = std::fs::read_to_string(format!("/proc/{pid}/wchan")).unwrap_or_default();
    format!("{pid} {state} {wchan}")
}

/// Reads `pipe` to its end on a thread of its own.
fn reader<R: Read + Send + 'static>(pipe: Option<R>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_string(&mut s);
        }
        s
    })
}

/// Waits for `child` at most `limit`, polling, with its output read as it comes (a full pipe
/// cannot stall it). If it is still running then, the panic says where the world and each
/// agent of `run` are and what the world printed, then kills it.
fn finish(
    mut child: Child,
    run: &str,
    limit: Duration,
) -> (std::process::ExitStatus, String, String) {
    let out = reader(child.stdout.take());
    let err = reader(child.stderr.take());
    let until = Instant::now() + limit;
    let status = loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            break s;
        }
        if Instant::now() >= until {
            let world = whereabouts(child.id());
            let agents: Vec<String> = agents_of(run)
                .into_iter()
                .map(|(pid, cmd)| {
                    let id = cmd.split(" --id ").nth(1).unwrap_or("?");
                    let id = id.split(' ').next().unwrap_or("?");
                    format!("agent {id}: {}", whereabouts(pid))
                })
                .collect();
            let _ = child.kill();
            let _ = child.wait();
            let err = err.join().unwrap_or_default();
            panic!(
                "floor-world still running after {limit:?}\nworld: {world}\n{}\nstderr: {err}",
                agents.join("\n")
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = out.join().expect("stdout reader");
    let err = err.join().expect("stderr reader");
    (status, out, err)
}

fn assert_clean(run: &str) {
    let ns = RunNamespace::new(run).expect("ns");
    assert!(ns.leftovers().is_empty(), "leftovers: {:?}", ns.leftovers());
    let left = agents_of(run);
    assert!(left.is_empty(), "floor agents left: {left:?}");
}

#[test]
fn the_tree_floor_collects_every_answer_of_every_round_and_leaves_nothing() {
    let (n, ticks) = (30usize, 100usize);
    for (k, levels) in [(4, 1), (3, 2)] {
        let run = run_id(&format!("{k}x{levels}"));
        // a missing answer fails the probe (naming the agents) before the test gives up
        let (status, out, err) = finish(
            world(&run, n, ticks, (k, levels), &["--patience-ms", "10000"]),
            &run,
            Duration::from_secs(30),
        );
        assert!(status.success(), "k {k} L {levels}: {status}: {err}");
        let line = out.lines().last().expect("a JSON line");
        let r: serde_json::Value = serde_json::from_str(line).expect("JSON");
        assert_eq!(r["fanout"], k);
        assert_eq!(r["levels"], levels);
        assert_eq!(r["tick"]["count"], ticks as u64);
        let rounds = r["rounds"].as_u64().expect("rounds");
        assert!(rounds > ticks as u64, "{r}");
        assert_eq!(r["answers"].as_u64(), Some(n as u64 * rounds), "{r}");
        assert!(r["cpu_us_per_agent_tick"].as_f64().is_some(), "{r}");
        assert_clean(&run);
    }
}

#[test]
fn a_killed_group_leader_fails_the_tree_floor_and_leaves_nothing() {
    let run = run_id("kill");
    // many rounds: the probe can only end by failing
    let child = world(&run, 30, 1_000_000, (4, 1), &["--patience-ms", "1500"]);
    let until = Instant::now() + Duration::from_secs(10);
    let leader = loop {
        let agents = agents_of(&run);
        if agents.len() == 30 {
            break agents
                .into_iter()
                .find(|(_, cmd)| cmd.contains(" --id 4 "))
                .map(|(pid, _)| pid)
                .expect("agent 4");
        }
        assert!(Instant::now() < until, "30 floor agents not up within 10 s");
        std::thread::sleep(Duration::from_millis(50));
    };
    // let the rounds start, then take away agent 4: it leads 5, 6 and 7
    std::thread::sleep(Duration::from_millis(500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(leader as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill agent 4");
    let (status, out, err) = finish(child, &run, Duration::from_secs(15));
    assert!(!status.success(), "the probe passed without agent 4: {out}");
    assert!(out.trim().is_empty(), "a result without agent 4: {out}");
    assert!(err.contains("answered within"), "{err}");
    // agent 4 is among the missing (its group too, unless it died between forwarding the
    // tick and answering, or before the first round)
    assert!(err.contains("(missing e.g. [4"), "{err}");
    assert_clean(&run);
}

/// This process's niceness (field 19 of /proc/self/stat): the probe's processes inherit it.
fn own_nice() -> i64 {
    let stat = std::fs::read_to_string("/proc/self/stat").expect("/proc/self/stat");
    let after = &stat[stat.rfind(')').expect("comm") + 2..];
    after
        .split_whitespace()
        .nth(16)
        .and_then(|v| v.parse().ok())
        .expect("nice")
}

/// The floor waits as the runtime does and is scheduled as a run is: every agent and the
/// world block in a wait set (an epoll instance), and the agents run `runtime.agent_nice`
/// (10 by default, or `--agent-nice`) above the niceness they inherit, as `ringswarm-agent`.
#[test]
fn the_serial_floor_waits_and_is_niced_as_a_run() {
    let own = own_nice();
    for (extra, nice) in [(&[][..], 10), (&["--agent-nice", "3"][..], 3)] {
        let run = run_id(&format!("n{nice}"));
        let (status, out, err) = finish(
            world(&run, 3, 20, (0, 0), extra),
            &run,
            Duration::from_secs(30),
        );
        assert!(status.success(), "{status}: {err}");
        let line = out.lines().last().expect("a JSON line");
        let r: serde_json::Value = serde_json::from_str(line).expect("JSON");
        assert_eq!(r["agent_nice"].as_u64(), Some(nice as u64), "{r}");
        let want = (own + nice).min(19);
        assert_eq!(
            r["agents_nice_range"],
            serde_json::json!([want, want]),
            "{r}"
        );
        assert_eq!(r["agents_in_epoll"].as_u64(), Some(3), "{r}");
        assert_eq!(r["world_in_epoll"], true, "{r}");
        assert_eq!(
            r["answers"].as_u64(),
            Some(3 * r["rounds"].as_u64().expect("rounds"))
        );
        assert_clean(&run);
    }
}

/// `--wakeup shm`: every agent answers every round through the futex page (one wake-up for
/// all of them), none waits in a wait set, and the page goes with the run.
#[test]
fn the_shm_floor_collects_every_answer_and_leaves_nothing() {
    let run = run_id("shm");
    let (n, ticks) = (12usize, 100usize);
    let (status, out, err) = finish(
        world(&run, n, ticks, (0, 0), &["--wakeup", "shm"]),
        &run,
        Duration::from_secs(30),
    );
    assert!(status.success(), "{status}: {err}");
    let line = out.lines().last().expect("a JSON line");
    let r: serde_json::Value = serde_json::from_str(line).expect("JSON");
    assert_eq!(r["wakeup"], "shm", "{r}");
    assert_eq!(r["tick"]["count"], ticks as u64);
    let rounds = r["rounds"].as_u64().expect("rounds");
    assert!(rounds > ticks as u64, "{r}");
    assert_eq!(r["answers"].as_u64(), Some(n as u64 * rounds), "{r}");
    assert_eq!(r["agents_in_epoll"].as_u64(), Some(0), "{r}");
    assert!(r["cpu_us_per_agent_tick"].as_f64().is_some(), "{r}");
    assert_clean(&run);
    // a tree cannot go with it
    let shmt = run_id("shmt");
    let (status, _, err) = finish(
        world(&shmt, 4, 10, (2, 1), &["--wakeup", "shm"]),
        &shmt,
        Duration::from_secs(30),
    );
    assert!(!status.success() && err.contains("--wakeup shm"), "{err}");
}

/// A SIGKILLed agent fails the shm floor (a missing answer cannot pass as a slow one) and
/// leaves nothing, the wake page included.
#[test]
fn a_killed_agent_fails_the_shm_floor_and_leaves_nothing() {
    let run = run_id("shk");
    let child = world(
        &run,
        8,
        1_000_000,
        (0, 0),
        &["--wakeup", "shm", "--patience-ms", "1500"],
    );
    let until = Instant::now() + Duration::from_secs(10);
    let victim = loop {
        let agents = agents_of(&run);
        if agents.len() == 8 {
            break agents
                .into_iter()
                .find(|(_, cmd)| cmd.contains(" --id 3 "))
                .map(|(pid, _)| pid)
                .expect("agent 3");
        }
        assert!(Instant::now() < until, "8 floor agents not up within 10 s");
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_millis(500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(victim as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill agent 3");
    let (status, out, err) = finish(child, &run, Duration::from_secs(15));
    assert!(!status.success(), "the probe passed without agent 3: {out}");
    assert!(err.contains("answered within"), "{err}");
    assert_clean(&run);
}
