//! The multi-process runtime (ARCHITECTURE.md, "Processes", "iceoryx2 services", "Timing"): real coordinator and agent processes over
//! iceoryx2 (the equivalence test over the Unix-socket transport too; the rest of uds is
//! `uds.rs`), against the in-process oracle.
use ringswarm::engine::run_inprocess;
use ringswarm::report::RunRecord;
use ringswarm_launch::processes::{run_processes, run_processes_with, Binaries};
use ringswarm_proto::scenario::{Scenario, Transport};
use std::path::PathBuf;
use std::sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

/// The two tests that load the machine most (1000 agent processes; 100 of them for 6000 ticks)
/// take this lock for writing, every other test of this file for reading: they run alone, so
/// neither they nor the others have their deadlines and waits measured against each other.
static MACHINE: RwLock<()> = RwLock::new(());

fn shared() -> RwLockReadGuard<'static, ()> {
    MACHINE.read().unwrap_or_else(PoisonError::into_inner)
}

fn alone() -> RwLockWriteGuard<'static, ()> {
    MACHINE.write().unwrap_or_else(PoisonError::into_inner)
}

fn scenario(sets: &[&str]) -> Scenario {
    let mut all = vec!["runtime.engine=processes".to_string()];
    all.extend(sets.iter().map(|s| s.to_string()));
    Scenario::from_sources(None, &all).expect("valid scenario")
}

fn out_dir(name: &str) -> PathBuf {
    ringswarm_tests::fresh_dir("proc", name)
}

fn processes(s: &Scenario, name: &str) -> RunRecord {
    let out = out_dir(name);
    let rec = run_processes(s, &out, &mut |_| {}).expect("processes run");
    let _ = std::fs::remove_dir_all(&out);
    rec
}

/// Processes whose command line mentions `needle` (our children carry the run id).
fn processes_mentioning(needle: &str) -> Vec<u32> {
    let mut v = Vec::new();
    if let Ok(rd) = std::fs::read_dir("/proc") {
        for e in rd.flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            if let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) {
                if String::from_utf8_lossy(&cmd).contains(needle) {
                    v.push(pid);
                }
            }
        }
    }
    v
}

/// Every initial layout (`swarm.initial`): agents whose ids are not in ring order (random and
/// clustered draws), a jittered one and a file of positions start, rank and relay alike as
/// processes and in-process, to 1e-9 rad; the layout is the seed's, not the even one.
#[test]
fn every_initial_layout_runs_as_processes_as_in_process() {
    let _machine = shared();
    let dir = out_dir("layout-file");
    std::fs::create_dir_all(&dir).expect("dir");
    let csv = dir.join("xs.csv");
    let xs: Vec<String> = (0..20)
        .map(|i| format!("{}", -3.0 + 0.05 * (i * i) as f64))
        .collect();
    std::fs::write(&csv, xs.join("\n")).expect("csv");
    let file = format!("swarm.file={:?}", csv.display().to_string());
    for layout in [
        vec!["swarm.initial=random-uniform"],
        vec!["swarm.initial=jittered", "swarm.jitter=1"],
        vec![
            "swarm.initial=clustered",
            "swarm.cluster_mu=2",
            "swarm.cluster_k=3",
        ],
        vec!["swarm.initial=file", file.as_str()],
    ] {
        let mut sets = vec![
            "swarm.agents=20",
            "plant.t_final=0.5",
            "runtime.deadline_ms=4000",
            "runtime.seed=5",
        ];
        sets.extend(layout.iter().copied());
        let s = scenario(&sets);
        let start = s.initial_positions();
        assert_ne!(
            start,
            ringswarm_model::ring::evenly_spaced(20),
            "{layout:?}"
        );
        let a = processes(&s, "layout");
        let b = run_inprocess(&s, &mut |_| {}).expect("inprocess");
        assert!(a.summary.complete, "{layout:?}");
        let worst = a
            .summary
            .final_positions
            .iter()
            .zip(&b.summary.final_positions)
            .map(|(p, q)| {
                assert_eq!(p.0, q.0);
                (p.1 - q.1).abs()
            })
            .fold(0.0, f64::max);
        assert!(worst <= 1e-9, "{layout:?}: max |dx| = {worst:e}");
        // the relay starts from the layout's exact ranks: no mass-coordinate error at all
        assert_eq!(b.summary.mass_coord_error_max, 0, "{layout:?}");
        assert_eq!(a.summary.mass_coord_error_max, 0, "{layout:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The robot keys of `[plant]` together (saturation, a second-order lag, actuation and
/// sensing noise drawn from the seed): the agent processes' bodies move as the in-process
/// engine's, to 1e-9 rad.
#[test]
fn robot_plants_run_as_processes_as_in_process() {
    let _machine = shared();
    let s = scenario(&[
        "swarm.agents=20",
        "plant.t_final=0.5",
        "runtime.deadline_ms=4000",
        "runtime.seed=3",
        "plant.v_max=1.5",
        "plant.model=second-order",
        "plant.tau=0.05",
        "plant.actuation_noise=0.1",
        "plant.sensing_noise=0.02",
    ]);
    let a = processes(&s, "robot");
    let b = run_inprocess(&s, &mut |_| {}).expect("inprocess");
    assert!(a.summary.complete);
    let worst = a
        .summary
        .final_positions
        .iter()
        .zip(&b.summary.final_positions)
        .map(|(p, q)| (p.1 - q.1).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-9, "max |dx| = {worst:e}");
    // and the keys did something
    let plain = run_inprocess(
        &scenario(&["swarm.agents=20", "plant.t_final=0.5", "runtime.seed=3"]),
        &mut |_| {},
    )
    .expect("plain");
    assert_ne!(plain.summary.final_positions, b.summary.final_positions);
}

/// Over every transport (iceoryx2 with either wake-up, uds): the multi-process lock-step run
/// equals the in-process engine (ARCHITECTURE.md, "Timing").
#[test]
fn processes_equal_inprocess_to_1e_9() {
    let _machine = shared();
    let cases = Transport::ALL
        .iter()
        .map(|t| (*t, "socket"))
        .chain([(Transport::Iceoryx2, "shm")]);
    for (transport, wakeup) in cases {
        // a generous deadline: equality holds as long as no agent straggles on a loaded machine
        let s = scenario(&[
            "swarm.agents=30",
            "plant.t_final=1",
            "runtime.deadline_ms=4000",
            &format!("runtime.transport={transport}"),
            &format!("runtime.wakeup={wakeup}"),
        ]);
        let a = processes(&s, &format!("equiv-{transport}-{wakeup}"));
        assert_eq!(a.summary.params.runtime.wakeup.as_str(), wakeup);
        let transport = &format!("{transport} ({wakeup})");
        let b = run_inprocess(&s, &mut |_| {}).expect("inprocess");

        assert!(a.summary.complete, "{transport}");
        assert_eq!(a.summary.ticks, b.summary.ticks, "{transport}");
        assert_eq!(a.summary.final_positions.len(), 30, "{transport}");
        // every agent's law read the launcher's one sealed copy of the kernel tables
        assert_eq!(a.summary.agents_shared_tables, 30, "{transport}");
        for (p, q) in a
            .summary
            .final_positions
            .iter()
            .zip(&b.summary.final_positions)
        {
            assert_eq!(p.0, q.0);
            assert!(
                (p.1 - q.1).abs() <= 1e-9,
                "{transport}: agent {}: {} vs {}",
                p.0,
                p.1,
                q.1
            );
        }
        assert!(
            (a.summary.final_kl - b.summary.final_kl).abs() < 1e-9,
            "{transport}"
        );
    }
}

/// With sensing delay, jitter, loss and a fields delay on, the processes still equal the
/// in-process engine to 1e-9 rad (every draw is keyed by seed, observer, observed, tick), and
/// the network visibly changed the run.
#[test]
fn processes_equal_inprocess_with_delay_jitter_and_loss() {
    let _machine = shared();
    let net = [
        "swarm.agents=20",
        "plant.t_final=0.5",
        "runtime.deadline_ms=4000",
        "runtime.seed=11",
        "network.delay=5",
        "network.jitter=3",
        "network.loss=0.2",
        "network.fields_delay=2",
    ];
    let s = scenario(&net);
    let a = processes(&s, "equiv-network");
    let b = run_inprocess(&s, &mut |_| {}).expect("inprocess");
    let ideal = run_inprocess(&scenario(&net[..4]), &mut |_| {}).expect("inprocess, ideal");
    assert!(a.summary.complete);
    assert_eq!(a.summary.ticks, b.summary.ticks);
    assert_eq!(a.summary.final_positions.len(), 20);
    let gap = |p: &RunRecord, q: &RunRecord| {
        p.summary
            .final_positions
            .iter()
            .zip(&q.summary.final_positions)
            .map(|(x, y)| (x.1 - y.1).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        gap(&a, &b) <= 1e-9,
        "processes vs inprocess: {}",
        gap(&a, &b)
    );
    assert!(gap(&b, &ideal) > 1e-6, "the network changed nothing");
}

#[test]
fn sector_sensing_reads_neighbours_not_n() {
    let _machine = shared();
    let narrow = processes(
        &scenario(&[
            "swarm.agents=60",
            "plant.t_final=0.1",
            "control.delta=0.1pi",
            "runtime.sectors=8",
        ]),
        "narrow",
    );
    let wide = processes(
        &scenario(&["swarm.agents=60", "plant.t_final=0.1", "control.delta=pi"]),
        "wide",
    );
    let (n, w) = (&narrow.summary, &wide.summary);
    // full sensing: one sector, every agent reads all 60 entries and senses the other 59
    assert!(
        (w.samples_received_per_agent_tick - 60.0).abs() < 1e-9,
        "{}",
        w.samples_received_per_agent_tick
    );
    assert!((w.neighbours_per_agent_tick - 59.0).abs() < 1e-9);
    // Δ = 0.1π (r_s ≈ 0.71): three of eight sectors, as set (≤ 3 r_s of ring for a 2 r_s arc), so the
    // entries read follow the neighbours within r_s, not N
    assert!(
        n.samples_received_per_agent_tick < 0.6 * 60.0,
        "{}",
        n.samples_received_per_agent_tick
    );
    assert!(
        n.samples_received_per_agent_tick <= 2.0 * (n.neighbours_per_agent_tick + 1.0),
        "read {} for {} neighbours",
        n.samples_received_per_agent_tick,
        n.neighbours_per_agent_tick
    );
}

#[test]
fn a_run_leaves_no_process_and_no_iceoryx2_file() {
    let _machine = shared();
    let s = scenario(&["swarm.agents=20", "plant.t_final=0.5"]);
    let rec = processes(&s, "clean");
    let sm = &rec.summary;
    assert!(sm.complete);
    assert!(sm.final_kl < 1.0, "converging: {}", sm.final_kl);
    assert!(!sm.run_id.is_empty());
    assert!(
        processes_mentioning(&sm.run_id).is_empty(),
        "children of {} still alive",
        sm.run_id
    );
    let ns = ringswarm_transport::iox::RunNamespace::new(&sm.run_id).expect("namespace");
    assert_eq!(
        ns.leftovers(),
        Vec::<PathBuf>::new(),
        "iceoryx2 files left by {}",
        sm.run_id
    );
    let prefix = ns.prefix();
    let shm: Vec<String> = std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(shm.is_empty(), "/dev/shm still holds {shm:?}");
}

#[test]
fn a_crashing_agent_binary_is_a_clear_error_not_a_hang() {
    let _machine = shared();
    let dir = out_dir("fakebin");
    std::fs::create_dir_all(&dir).expect("dir");
    let fake = dir.join("ringswarm-agent");
    std::fs::write(
        &fake,
        "#!/bin/sh\necho 'fake agent: crashing' >&2\nexit 7\n",
    )
    .expect("write");
    let mut perm = std::fs::metadata(&fake).expect("meta").permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o755);
    std::fs::set_permissions(&fake, perm).expect("chmod");
    let real = Binaries::locate().expect("binaries built");
    let bins = Binaries {
        coordinator: real.coordinator,
        agent: fake,
    };
    let t0 = std::time::Instant::now();
    let err = run_processes_with(
        &scenario(&["swarm.agents=5", "plant.t_final=0.1"]),
        &dir.join("out"),
        &bins,
        &[],
        &mut |_| {},
    )
    .expect_err("must fail");
    assert!(t0.elapsed().as_secs() < 20, "took {:?}", t0.elapsed());
    let msg = format!("{err:#}");
    assert!(msg.contains("agent") && msg.contains("exited"), "{msg}");
    let missing = Binaries {
        coordinator: bins.coordinator.clone(),
        agent: dir.join("does-not-exist"),
    };
    let err = run_processes_with(
        &scenario(&["swarm.agents=5", "plant.t_final=0.1"]),
        &dir.join("out2"),
        &missing,
        &[],
        &mut |_| {},
    )
    .expect_err("must fail");
    assert!(format!("{err:#}").contains("does-not-exist"), "{err:#}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn free_running_converges_and_reports_staleness() {
    let _machine = shared();
    let s = scenario(&[
        "swarm.agents=20",
        "plant.t_final=1",
        "runtime.sync=free",
        "runtime.rate_hz=1000",
    ]);
    let rec = processes(&s, "free");
    let sm = &rec.summary;
    assert!(sm.complete);
    let kl0 = sm.kl.first().map(|p| p[1]).unwrap_or(0.0);
    assert!(
        sm.final_kl < 0.5 * kl0,
        "free mode must converge: {kl0} -> {}",
        sm.final_kl
    );
    let free = sm.free.expect("free-mode stats");
    assert!(
        free.latency_us.p50 > 0.0 && free.latency_us.p50 < 1e6,
        "{free:?}"
    );
    // the world's timer never runs ahead of its rate (late periods are not made up for)
    let world = free.world_rate_hz.expect("world rate");
    assert!(world > 0.0 && world <= 1.05 * free.rate_hz, "{free:?}");
    assert!(
        free.world_late_ticks.is_some_and(|l| l <= sm.ticks),
        "{free:?}"
    );
    let agents = free.agent_rate_hz.expect("agent rate");
    assert!(agents > 0.0 && agents <= 1.05 * free.rate_hz, "{free:?}");
    // staleness: own steps on one world tick, within the bound where an agent holds; on one
    // host an agent reads the newest tick, so its data is mostly 0 world ticks old (the old
    // figure, own steps − world tick, accumulated the two rates' difference instead)
    assert!(
        free.steps_per_world_tick_mean >= 1.0
            && free.steps_per_world_tick_max <= s.runtime.max_staleness,
        "{free:?}"
    );
    assert!(free.data_age_ticks.p50 <= 1.0, "{free:?}");
}

/// The launcher as a real process: Ctrl-C (SIGINT) stops cooperatively and still writes the
/// outputs, marked incomplete; SIGKILL of the launcher takes every child with it.
fn launcher(args: &[&str], out: &std::path::Path) -> std::process::Child {
    let bin = ringswarm_launch::processes::binary("ringswarm").expect("ringswarm binary");
    std::process::Command::new(bin)
        .args(["run", "--quiet", "--out"])
        .arg(out)
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn launcher")
}

/// Children of launcher `pid` (they carry RINGSWARM_PARENT_PID=pid in their environment).
fn children_of(pid: u32) -> Vec<u32> {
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

/// The coordinator among a launcher's children.
fn coordinator_among(kids: &[u32]) -> u32 {
    kids.iter()
        .copied()
        .find(|&p| {
            std::fs::read(format!("/proc/{p}/cmdline"))
                .map(|c| String::from_utf8_lossy(&c).contains("ringswarm-coordinator"))
                .unwrap_or(false)
        })
        .expect("coordinator")
}

/// The `summary.json` a launcher wrote into `out`.
fn summary_in(out: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary written"),
    )
    .expect("json")
}

/// Launcher `pid` left no child and its run (named in `summary`) no iceoryx2 file.
fn assert_left_nothing(pid: u32, summary: &serde_json::Value) {
    assert!(children_of(pid).is_empty());
    let run = summary["run_id"].as_str().unwrap_or_default().to_string();
    let ns = ringswarm_transport::iox::RunNamespace::new(&run).expect("ns");
    assert!(ns.leftovers().is_empty(), "{:?}", ns.leftovers());
}

fn wait_for(mut cond: impl FnMut() -> bool, secs: f64) -> bool {
    let t0 = std::time::Instant::now();
    while t0.elapsed().as_secs_f64() < secs {
        if cond() {
            return true;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    false
}

#[test]
fn ctrl_c_stops_cleanly_and_keeps_partial_results() {
    let _machine = shared();
    let out = out_dir("ctrlc");
    let mut child = launcher(&["--agents", "10", "--set", "plant.t_final=1000"], &out);
    let pid = child.id();
    assert!(
        wait_for(|| children_of(pid).len() >= 11, 20.0),
        "children never started"
    );
    std::thread::sleep(std::time::Duration::from_millis(500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .expect("SIGINT");
    let status = child.wait().expect("wait");
    assert!(status.success(), "{status}");
    let s = summary_in(&out);
    assert_eq!(s["complete"], false);
    // the note says what stopped the run
    let note = s["note"].as_str().unwrap_or_default();
    assert!(note.contains("interrupted"), "note: {:?}", s["note"]);
    assert!(s["ticks"].as_u64().unwrap_or(0) > 0);
    assert!(out.join("timeseries.csv").exists() && out.join("kl.png").exists());
    assert_left_nothing(pid, &s);
    let _ = std::fs::remove_dir_all(&out);
}

/// A coordinator that dies on its own (SIGKILL from outside, not a `--fault`): the agents hold
/// and stop by themselves after `runtime.coordinator_grace`, the launcher writes what was
/// measured (`complete: false`, a note) and exits non-zero.
#[test]
fn a_crashed_coordinator_keeps_partial_results_and_fails_the_run() {
    let _machine = shared();
    let out = out_dir("coordcrash");
    let mut child = launcher(
        &[
            "--agents",
            "8",
            "--set",
            "plant.t_final=1000",
            "--set",
            "runtime.coordinator_grace=1",
        ],
        &out,
    );
    let pid = child.id();
    assert!(
        wait_for(|| children_of(pid).len() >= 9, 20.0),
        "children never started"
    );
    std::thread::sleep(std::time::Duration::from_millis(700));
    let coord = coordinator_among(&children_of(pid));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(coord as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("SIGKILL");
    let t0 = std::time::Instant::now();
    let status = child.wait().expect("wait");
    assert_eq!(status.code(), Some(1), "{status}");
    // the agents' grace (1 s) plus the launcher's
    assert!(t0.elapsed().as_secs_f64() < 6.0, "{:?}", t0.elapsed());
    let s = summary_in(&out);
    assert_eq!(s["complete"], false);
    assert!(
        s["note"].as_str().unwrap_or("").contains("coordinator"),
        "{s}"
    );
    assert_eq!(s["final_positions"].as_array().map(Vec::len), Some(8));
    assert!(out.join("timeseries.csv").exists() && out.join("kl.png").exists());
    assert_left_nothing(pid, &s);
    let _ = std::fs::remove_dir_all(&out);
}

/// Ctrl-C while the coordinator is down (killed by a fault, agents holding): the launcher
/// stops the agents with SIGTERM, they leave their loop and report where they are, and the
/// outputs hold every agent's position.
#[test]
fn ctrl_c_during_a_coordinator_outage_keeps_every_position() {
    let _machine = shared();
    let out = out_dir("ctrlc-outage");
    let mut child = launcher(
        &[
            "--agents",
            "6",
            "--set",
            "plant.t_final=1000",
            "--set",
            "runtime.coordinator_grace=60",
            "--fault",
            "kill:coordinator@0.3",
        ],
        &out,
    );
    let pid = child.id();
    assert!(
        wait_for(|| children_of(pid).len() >= 7, 20.0),
        "children never started"
    );
    // the coordinator is gone once only the 6 agents are left
    assert!(
        wait_for(|| children_of(pid).len() == 6, 20.0),
        "the coordinator was not killed"
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .expect("SIGINT");
    let status = child.wait().expect("wait");
    assert!(status.success(), "{status}");
    let s = summary_in(&out);
    assert_eq!(s["complete"], false);
    assert_eq!(
        s["final_positions"].as_array().map(Vec::len),
        Some(6),
        "{s}"
    );
    assert_left_nothing(pid, &s);
    let _ = std::fs::remove_dir_all(&out);
}

/// SIGKILL of the launcher mid-run: the coordinator notices (pidfd), stops the run with the
/// stop tick, so every agent leaves its loop and removes its own shared memory, then removes
/// what is left of the run and writes what it recorded: within seconds nothing of the run is
/// left, and the run directory holds `summary.json` (`complete: false`, a note naming the
/// launcher, every agent's final position) beside the streamed series.
#[test]
fn a_sigkilled_launcher_leaves_a_record_and_nothing_else() {
    sigkill_the_launcher("orphans", "iceoryx2", &[]);
}

/// The same over the uds transport: the orphaned coordinator closes its socket after the stop
/// tick and removes the run's root with the socket file.
#[test]
fn a_sigkilled_launcher_leaves_a_record_and_nothing_else_over_uds() {
    sigkill_the_launcher("orphans-uds", "uds", &[]);
}

/// The same with `runtime.wakeup = "shm"`: the wake page goes with the run's root.
#[test]
fn a_sigkilled_launcher_leaves_a_record_and_nothing_else_with_the_shm_wakeup() {
    sigkill_the_launcher(
        "orphans-shm",
        "iceoryx2",
        &["--set", "runtime.wakeup=\"shm\""],
    );
}

fn sigkill_the_launcher(name: &str, transport: &str, extra: &[&str]) {
    let _machine = shared();
    let out = out_dir(name);
    let transport = format!("runtime.transport=\"{transport}\"");
    let mut args = vec![
        "--agents",
        "10",
        "--set",
        "plant.t_final=1000",
        "--set",
        &transport,
    ];
    args.extend_from_slice(extra);
    let mut child = launcher(&args, &out);
    let pid = child.id();
    assert!(
        wait_for(|| children_of(pid).len() >= 11, 20.0),
        "children never started"
    );
    // a few monitor samples streamed (one every 0.1 time units)
    let rows = || {
        std::fs::read_to_string(out.join("timeseries.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    assert!(wait_for(|| rows() >= 4, 20.0), "no series streamed");
    child.kill().expect("SIGKILL launcher");
    let _ = child.wait();
    let killed = std::time::Instant::now();
    assert!(
        wait_for(|| children_of(pid).is_empty(), 10.0),
        "orphans left after 10 s: {:?}",
        children_of(pid)
    );
    let left = killed.elapsed();
    assert!(
        wait_for(|| out.join("summary.json").is_file(), 2.0),
        "no summary.json from the orphaned coordinator"
    );
    let s = summary_in(&out);
    assert_eq!(s["complete"], false, "{s}");
    assert_eq!(s["written_by"], "coordinator", "{s}");
    assert!(
        s["note"].as_str().unwrap_or_default().contains("launcher"),
        "{s}"
    );
    assert_eq!(
        s["final_positions"].as_array().map(Vec::len),
        Some(10),
        "{s}"
    );
    let kl = s["kl"].as_array().map(Vec::len).unwrap_or(0);
    assert!(kl >= 3, "{kl} KL samples");
    assert!(s["final_kl"].as_f64().is_some_and(f64::is_finite), "{s}");
    // the streams hold one row per sample, and they went on until the stop
    assert!(rows() > kl, "timeseries.csv {} rows, {kl} samples", rows());
    let positions = std::fs::read_to_string(out.join("positions.csv")).expect("positions.csv");
    assert!(positions.lines().count() > kl, "{positions}");
    // nothing of the run left, without any janitor's help
    let run = s["run_id"].as_str().unwrap_or_default().to_string();
    let ns = ringswarm_transport::iox::RunNamespace::new(&run).expect("ns");
    assert!(ns.leftovers().is_empty(), "{:?}", ns.leftovers());
    eprintln!(
        "launcher SIGKILL ({transport}): every process gone after {left:?}, the record written"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The default scenario (N = 100, 6000 ticks) as 100 processes equals the in-process run to
/// 1e-9 rad (DESIGN's timing contract on the case users run first). Runs alone (`alone`); the
/// deadline is 4 s rather than 200 ms because the equality holds only while no agent
/// straggles, and a straggler on a loaded machine says nothing about the engines.
#[test]
fn default_scenario_processes_equal_inprocess() {
    let _machine = alone();
    let s = scenario(&["runtime.deadline_ms=4000"]);
    let a = processes(&s, "equiv-default");
    let b = run_inprocess(&s, &mut |_| {}).expect("inprocess");
    let worst = a
        .summary
        .final_positions
        .iter()
        .zip(&b.summary.final_positions)
        .map(|(p, q)| (p.1 - q.1).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-9, "max |Δx| = {worst}");
    println!(
        "default scenario: max |x_processes - x_inprocess| = {worst:e}, final KL {}",
        a.summary.final_kl
    );
}

/// CPU ticks (utime + stime) a process has used, from /proc/<pid>/stat.
fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // fields after the command name (which may hold spaces) start after the last ')'
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let get = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
    get(11) + get(12)
}

#[test]
fn idle_agents_do_not_spin() {
    let _machine = shared();
    let out = out_dir("idle");
    let mut child = launcher(&["--agents", "5", "--set", "plant.t_final=1000"], &out);
    let pid = child.id();
    assert!(
        wait_for(|| children_of(pid).len() >= 6, 20.0),
        "children never started"
    );
    std::thread::sleep(std::time::Duration::from_millis(300));
    // freeze the coordinator: the agents now wait for a tick that does not come
    let kids = children_of(pid);
    let coord = coordinator_among(&kids);
    let agents: Vec<u32> = kids.into_iter().filter(|&p| p != coord).collect();
    let stop = |sig| {
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(coord as i32), sig).expect("signal")
    };
    stop(nix::sys::signal::Signal::SIGSTOP);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let before: u64 = agents.iter().map(|&p| cpu_ticks(p)).sum();
    std::thread::sleep(std::time::Duration::from_secs(2));
    let after: u64 = agents.iter().map(|&p| cpu_ticks(p)).sum();
    stop(nix::sys::signal::Signal::SIGCONT);
    child.kill().expect("kill launcher");
    let _ = child.wait();
    // 5 agents × 2 s at 100 ticks/s would be 1000 ticks if they spun; allow 2 % of one core
    assert!(
        after - before <= 20,
        "idle agents used {} CPU ticks in 2 s",
        after - before
    );
    assert!(wait_for(|| children_of(pid).is_empty(), 2.0));
    let base = ringswarm_transport::iox::RunNamespace::base();
    let _ = ringswarm_transport::iox::sweep_stale(&base);
    let _ = std::fs::remove_dir_all(&out);
}

/// N = 1000 with every default starts (the coordinator grace counts from an agent's first tick,
/// not from its launch) and runs a few ticks. Runs alone (`alone`): 1000 processes starting at
/// once would otherwise be measured against the other tests' waits and deadlines.
#[test]
fn a_thousand_agents_start_with_the_defaults() {
    let _machine = alone();
    let s = scenario(&["swarm.agents=1000", "plant.t_final=0.02"]);
    let rec = processes(&s, "thousand");
    assert!(rec.summary.complete, "{:?}", rec.summary.note);
    assert_eq!(rec.summary.ticks, 20);
    assert_eq!(rec.summary.agents_live, 1000);
}

/// Niceness of process `pid` (field 19 of `/proc/PID/stat`, counted after the command name).
fn nice_of(pid: u32) -> Option<i32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(16)?.parse().ok()
}

/// `runtime.agent_nice`: every agent runs that much below the world; the coordinator keeps
/// the launcher's priority, and summary.json says how the world was scheduled.
#[test]
fn agents_run_below_the_world() {
    let _machine = shared();
    let out = out_dir("nice");
    let mut l = launcher(
        &[
            "--agents",
            "6",
            "--set",
            "plant.t_final=3",
            "--set",
            "runtime.agent_nice=7",
            "--set",
            "runtime.world_sched=normal",
        ],
        &out,
    );
    let own = nice_of(std::process::id()).expect("own niceness");
    let want = (own + 7).min(19);
    let mut seen = (Vec::new(), None);
    let started = wait_for(
        || {
            let kids = children_of(l.id());
            let agents: Vec<i32> = kids
                .iter()
                .filter(|&&p| {
                    std::fs::read(format!("/proc/{p}/cmdline"))
                        .map(|c| String::from_utf8_lossy(&c).contains("ringswarm-agent"))
                        .unwrap_or(false)
                })
                .filter_map(|&p| nice_of(p))
                .collect();
            let coord = kids
                .iter()
                .find(|&&p| {
                    std::fs::read(format!("/proc/{p}/cmdline"))
                        .map(|c| String::from_utf8_lossy(&c).contains("ringswarm-coordinator"))
                        .unwrap_or(false)
                })
                .and_then(|&p| nice_of(p));
            seen = (agents, coord);
            // an agent takes its niceness first thing after exec: one seen in between is at 0
            seen.0.len() == 6 && seen.0.iter().all(|&n| n == want) && seen.1.is_some()
        },
        30.0,
    );
    assert!(
        started,
        "6 agents at niceness {want} and a coordinator: saw {seen:?}"
    );
    assert_eq!(
        seen.1,
        Some(own),
        "the coordinator keeps the launcher's niceness"
    );
    let status = l.wait().expect("launcher");
    assert!(status.success(), "{status}");
    let sm = summary_in(&out);
    assert_eq!(sm["world_sched"], "normal");
    assert_left_nothing(l.id(), &sm);
}

/// `ringswarm sweep --engine processes`: every (case, seed) a real run of agent processes, one
/// at a time, and its rows equal those of the same sweep in-process (the layouts differ by
/// seed, the engines agree: final KL to 1e-9), with nothing of any run left behind.
#[test]
fn a_sweep_of_processes_equals_the_same_sweep_in_process() {
    let _machine = shared();
    let dir = out_dir("sweep");
    std::fs::create_dir_all(&dir).expect("dir");
    let file = dir.join("sweep.toml");
    std::fs::write(
        &file,
        "name = \"p\"\nseeds = 2\n[set]\n\"swarm.agents\" = 10\n\"plant.t_final\" = 0.3\n\
         \"swarm.initial\" = \"random-uniform\"\n[grid]\n\"control.kp\" = [10, 100]\n",
    )
    .expect("sweep file");
    let bin = ringswarm_launch::processes::binary("ringswarm").expect("ringswarm binary");
    let rows = |engine: &str| -> Vec<Vec<String>> {
        let out = dir.join(engine);
        let o = std::process::Command::new(&bin)
            .args([
                "sweep", "--quiet", "--jobs", "1", "--engine", engine, "--out",
            ])
            .arg(&out)
            .arg(&file)
            .output()
            .expect("spawn sweep");
        assert!(
            o.status.success(),
            "{engine}: {}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let text = std::fs::read_to_string(out.join("runs.csv")).expect("runs.csv");
        text.lines()
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect()
    };
    let procs = rows("processes");
    let inproc = rows("inprocess");
    assert_eq!(procs.len(), 5, "a header and 2 cases × 2 seeds: {procs:?}");
    assert_eq!(procs[0], inproc[0], "the same columns");
    let col = |name: &str| procs[0].iter().position(|h| h == name).expect(name);
    let kl = col("final_kl");
    let mut finals = Vec::new();
    for (p, i) in procs[1..].iter().zip(&inproc[1..]) {
        assert_eq!(p[..kl], i[..kl], "the same case, label, seed and point");
        let (a, b): (f64, f64) = (
            p[kl].parse().expect("final_kl"),
            i[kl].parse().expect("final_kl"),
        );
        assert!(
            (a - b).abs() <= 1e-9,
            "processes {a} vs in-process {b}: {p:?}"
        );
        finals.push(a);
    }
    assert!(
        finals[0] != finals[1],
        "different seeds are different layouts: {finals:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
