//! The Unix-socket transport (`runtime.transport = "uds"`, ARCHITECTURE.md, "iceoryx2 services"): its links in one process
//! (semantics, and peers that misbehave), then real coordinator and agent processes with real
//! signals (ARCHITECTURE.md, "Faults and recovery"). The lock-step equivalence with the in-process engine is
//! `processes::processes_equal_inprocess_to_1e_9`, which runs over every transport.
//!
//! Every process test checks that no process and no file of the run is left.
use ringswarm::engine::run_inprocess;
use ringswarm::fault::FaultSpec;
use ringswarm::report::RunRecord;
use ringswarm_launch::processes::{run_processes_with, Binaries};
use ringswarm_proto::frame::{self, Frame, PROTO};
use ringswarm_proto::msg::{AgentState, MissionFields, SectorEntry, Tick, ANY_TICK};
use ringswarm_proto::scenario::{Scenario, Transport};
use ringswarm_transport::iox::RunNamespace;
use ringswarm_transport::seam::{AgentLink, WorldLink};
use ringswarm_transport::uds::agent::UdsAgent;
use ringswarm_transport::uds::socket_path;
use ringswarm_transport::uds::world::UdsWorld;
use std::borrow::Cow;
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

// ---------------------------------------------------------------------------------------------
// The links in one process
// ---------------------------------------------------------------------------------------------

/// A private namespace base per test, so nothing here can meet another run.
struct Base(PathBuf);
impl Base {
    fn new(tag: &str) -> Self {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let p = std::env::temp_dir().join(format!(
            "rsu{}{tag}{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&p);
        Self(p)
    }
    fn ns(&self) -> RunNamespace {
        RunNamespace::with_base("uds", &self.0).expect("namespace")
    }
}
impl Drop for Base {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn until(mut cond: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < WAIT {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

fn state(id: u32, tick: u64, x: f64) -> AgentState {
    AgentState {
        id,
        flags: 0,
        tick,
        x,
        mass: id as i64,
    }
}

fn fields(version: u64, grid: usize) -> Arc<MissionFields> {
    Arc::new(MissionFields {
        version,
        tick: 0,
        x_c: 0.5,
        n_live: 3,
        vd: vec![1.0; grid],
        fhat_rhod: vec![2.0; grid],
        pd: vec![3.0; grid],
        jd: vec![4.0; grid],
    })
}

/// One entry per sector, whose id is the sector.
fn snapshots(sectors: usize) -> Vec<Vec<SectorEntry>> {
    (0..sectors)
        .map(|s| {
            vec![SectorEntry {
                id: s as u32,
                ..Default::default()
            }]
        })
        .collect()
}

fn ids(entries: &[SectorEntry]) -> Vec<u32> {
    entries.iter().map(|e| e.id).collect()
}

/// The world and two agents, link by link: parameters after `Hello`, states in, fields once
/// each, only the subscribed sectors (own sector and both neighbours of the published
/// position), every sector for a restarted agent (unknown position), the newest fields for a
/// late connection, and liveness (open ⇒ alive, closed ⇒ dead, a new connection ⇒ restarted).
#[test]
fn links_in_one_process() {
    let base = Base::new("links");
    let ns = base.ns();
    let (n, s, grid) = (3, 8, 16);
    let mut world = UdsWorld::create(&ns, n, s, grid, b"the params").expect("world");
    let path = socket_path(&ns);
    let mut a0 = UdsAgent::open(&path, 0, n, false, WAIT).expect("agent 0");
    let mut a1 = UdsAgent::open(&path, 1, n, false, WAIT).expect("agent 1");
    assert_eq!(a0.params(WAIT).expect("params"), b"the params");
    assert_eq!(a1.params(WAIT).expect("params"), b"the params");
    assert_eq!(a0.read_params().expect("read"), None, "handed out once");

    // sector width π/4: x = −3 is in sector 0, x = 0.1 in sector 4
    a0.publish_state(&state(0, 0, -3.0)).expect("publish");
    a1.publish_state(&state(1, 0, 0.1)).expect("publish");
    let mut out = Vec::new();
    world
        .collect_states(u64::MAX, 2, Instant::now() + WAIT, &mut out)
        .expect("collect");
    assert_eq!(out.len(), 2, "{out:?}");

    world.publish_fields(&fields(1, grid)).expect("fields");
    let tick = Tick {
        tick: 0,
        n_live: 3,
        ..Default::default()
    };
    world.publish_tick(&tick, &snapshots(s)).expect("tick");
    for a in [&mut a0, &mut a1] {
        let t = a.wait_tick(None, WAIT).expect("wait").expect("a tick");
        assert_eq!(t.tick, 0);
        let f = a.read_fields(None).expect("fields").expect("version 1");
        assert_eq!((f.version, f.pd.len(), f.jd[3]), (1, grid, 4.0));
        assert!(a.read_fields(None).expect("fields").is_none(), "once");
    }
    let mut got = Vec::new();
    a0.read_sectors(&[7, 0, 1], &mut got).expect("read");
    assert_eq!(ids(&got), [7, 0, 1]);
    got.clear();
    a0.read_sectors(&[4], &mut got).expect("read");
    assert!(got.is_empty(), "sector 4 was not subscribed: {got:?}");
    assert_eq!(a0.stats().missing_sectors, 1);
    got.clear();
    a1.read_sectors(&[3, 4, 5], &mut got).expect("read");
    assert_eq!(ids(&got), [3, 4, 5]);
    // the view: one sector lent (nothing copied), several copied, the same entries
    let mut scratch = Vec::new();
    assert_eq!(ids(a1.sector_view(&[4], &mut scratch).expect("view")), [4]);
    assert!(scratch.is_empty(), "one sector was copied");
    assert_eq!(
        ids(a1.sector_view(&[5, 3], &mut scratch).expect("view")),
        [5, 3]
    );
    assert_eq!(ids(&scratch), [5, 3]);

    // a tick is not newer than itself
    assert_eq!(
        a0.wait_tick(Some(0), Duration::from_millis(30))
            .expect("wait"),
        None
    );

    // liveness: both open
    let l = world.agent_liveness().expect("live").expect("known");
    assert_eq!(l.alive, [0, 1]);
    assert!(l.dead.is_empty() && l.restarted.is_empty());
    // agent 1's process "dies": its socket closes
    drop(a1);
    assert!(until(|| world
        .agent_liveness()
        .ok()
        .flatten()
        .is_some_and(|l| l.dead == [1])));
    // a new process for id 1 (restarted: position unknown) gets the params and the newest fields
    let mut a1 = UdsAgent::open(&path, 1, n, true, WAIT).expect("agent 1 again");
    assert_eq!(a1.params(WAIT).expect("params"), b"the params");
    let l = world.agent_liveness().expect("live").expect("known");
    assert_eq!(
        (l.alive.clone(), l.restarted.clone()),
        (vec![0, 1], vec![1])
    );
    assert_eq!(world.cleanup_dead().expect("cleanup"), 1);
    let l = world.agent_liveness().expect("live").expect("known");
    assert!(l.restarted.is_empty() && l.dead.is_empty(), "{l:?}");

    a1.publish_state(&AgentState {
        flags: ringswarm_proto::msg::flags::JOINING,
        ..state(1, 0, f64::NAN)
    })
    .expect("publish");
    a0.publish_state(&state(0, 1, -3.0)).expect("publish");
    out.clear();
    // both in (whatever their tick): the world then has agent 1's subscription too
    world
        .collect_states(ANY_TICK, 2, Instant::now() + WAIT, &mut out)
        .expect("collect");
    assert!(out.iter().any(|st| st.id == 0 && st.tick == 1), "{out:?}");
    assert!(out.iter().any(|st| st.id == 1 && st.x.is_nan()), "{out:?}");
    world
        .publish_tick(
            &Tick {
                tick: 1,
                ..Default::default()
            },
            &snapshots(s),
        )
        .expect("tick");
    let t = a1.wait_tick(Some(0), WAIT).expect("wait").expect("tick 1");
    assert_eq!(t.tick, 1);
    let f = a1
        .read_fields(None)
        .expect("fields")
        .expect("the newest, on connect");
    assert_eq!(f.version, 1);
    got.clear();
    a1.read_sectors(&(0..s).collect::<Vec<_>>(), &mut got)
        .expect("read");
    assert_eq!(ids(&got), (0..s as u32).collect::<Vec<_>>(), "every sector");

    // the stop tick reaches everyone before the world closes; then the socket is gone
    world
        .publish_tick(
            &Tick {
                tick: 2,
                stop: 1,
                ..Default::default()
            },
            &snapshots(s),
        )
        .expect("stop");
    world.close(Duration::from_secs(5));
    for a in [&mut a0, &mut a1] {
        let t = a
            .wait_tick(Some(1), WAIT)
            .expect("wait")
            .expect("stop tick");
        assert_eq!(t.stop, 1);
    }
    assert!(!path.exists(), "socket file left");
    let ws = world.stats();
    assert_eq!((ws.bad_frames, ws.protocol_errors), (0, 0), "{ws:?}");
}

/// Reads until the world closes the connection (or 10 s pass); what it sent.
fn read_until_closed(s: &mut UnixStream) -> Vec<u8> {
    s.set_read_timeout(Some(WAIT)).expect("timeout");
    let mut got = Vec::new();
    let _ = s.read_to_end(&mut got);
    got
}

/// Peers that misbehave are logged, counted and disconnected, and the world goes on serving
/// the others; nothing panics.
#[test]
fn a_misbehaving_peer_is_dropped_and_counted() {
    let base = Base::new("rogue");
    let ns = base.ns();
    let mut world = UdsWorld::create(&ns, 2, 1, 16, b"p").expect("world");
    let path = socket_path(&ns);
    let hello = |id: u32, n: u32| {
        frame::encode(&Frame::Hello {
            proto: PROTO,
            id,
            n_agents: n,
            joining: false,
        })
        .expect("encode")
    };
    let cases: Vec<(&str, Vec<u8>)> = vec![
        (
            "garbage body",
            vec![5, 0, 0, 0, 0xff, 0xfe, 0xfd, 0xfc, 0xfb],
        ),
        ("oversized prefix", u32::MAX.to_le_bytes().to_vec()),
        ("empty frame", vec![0, 0, 0, 0]),
        (
            "no Hello first",
            frame::encode(&Frame::State(state(0, 0, 0.0))).expect("encode"),
        ),
        ("another run's N", hello(0, 7)),
        ("an id beyond N", hello(2, 2)),
        ("a world frame from an agent", {
            let mut b = hello(1, 2);
            frame::encode_into(&Frame::Tick(Tick::default()), &mut b).expect("encode");
            b
        }),
        ("truncated, then EOF", {
            let b = hello(1, 2);
            b[..b.len() - 1].to_vec()
        }),
    ];
    for (what, bytes) in &cases {
        let mut s = UnixStream::connect(&path).expect("connect");
        s.write_all(bytes).expect("write");
        if *what == "truncated, then EOF" {
            s.shutdown(std::net::Shutdown::Write).expect("shutdown");
        }
        // the world hangs up (after its Welcome/Params, for a valid Hello)
        let _ = read_until_closed(&mut s);
    }
    let st = world.stats();
    assert_eq!(
        st.bad_frames + st.protocol_errors,
        cases.len() as u64,
        "{st:?}"
    );
    assert!(st.bad_frames >= 4 && st.protocol_errors >= 4, "{st:?}");
    // agent 1 said Hello once (then sent a Tick): it counts as a closed connection
    let l = world.agent_liveness().expect("live").expect("known");
    assert!(l.alive.is_empty(), "{l:?}");
    // a state for somebody else is dropped, not taken
    let mut a0 = UdsAgent::open(&path, 0, 2, false, WAIT).expect("agent 0");
    a0.params(WAIT).expect("params");
    a0.publish_state(&state(1, 0, 0.0)).expect("publish");
    a0.publish_state(&state(0, 0, 0.0)).expect("publish");
    let mut out = Vec::new();
    world
        .collect_states(u64::MAX, 1, Instant::now() + WAIT, &mut out)
        .expect("collect");
    assert_eq!(ids_of(&out), [0]);
    assert_eq!(world.stats().states_wrong_sender, 1);
}

fn ids_of(states: &[AgentState]) -> Vec<u32> {
    states.iter().map(|s| s.id).collect()
}

/// A world that sends garbage: the agent counts it, drops the connection, holds (no error, no
/// panic) and reconnects at most every 250 ms, saying `Hello` again.
#[test]
fn an_agent_survives_a_misbehaving_world() {
    let base = Base::new("badworld");
    std::fs::create_dir_all(&base.0).expect("dir");
    let path = base.0.join("world.sock");
    let listener = UnixListener::bind(&path).expect("bind");
    let fake = std::thread::spawn(move || {
        let mut hellos = Vec::new();
        for round in 0..2 {
            let (mut s, _) = listener.accept().expect("accept");
            let mut b = [0u8; 64];
            let n = s.read(&mut b).expect("hello");
            // the first frame (a reconnect sends the subscription and the state behind it)
            let len = u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize;
            let first = b.get(4..4 + len).filter(|_| 4 + len <= n);
            hellos.push(
                first
                    .and_then(|f| frame::decode(f).ok())
                    .map_or("?", |f| f.kind()),
            );
            let mut out = Vec::new();
            for f in [
                Frame::Welcome {
                    proto: PROTO,
                    n_agents: 1,
                    sectors: 1,
                    grid: 16,
                },
                Frame::Params(Cow::Borrowed(b"p")),
            ] {
                frame::encode_into(&f, &mut out).expect("encode");
            }
            if round == 0 {
                out.extend_from_slice(&[9, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9]);
            }
            s.write_all(&out).expect("write");
            std::thread::sleep(Duration::from_millis(200));
        }
        hellos
    });
    let mut a = UdsAgent::open(&path, 0, 1, false, WAIT).expect("open");
    assert_eq!(a.params(WAIT).expect("params"), b"p");
    let t0 = Instant::now();
    assert_eq!(
        a.wait_tick(None, Duration::from_millis(100))
            .expect("no error"),
        None
    );
    assert_eq!(a.stats().bad_frames, 1);
    assert!(!a.is_connected());
    a.publish_state(&state(0, 0, 0.0))
        .expect("holding is not an error");
    // the reconnect comes after 250 ms, not before
    assert!(until(|| {
        let _ = a.wait_tick(None, Duration::from_millis(20));
        a.is_connected()
    }));
    assert!(
        t0.elapsed() >= Duration::from_millis(240),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(a.params(WAIT).expect("params again"), b"p");
    assert_eq!(a.stats().reconnects, 1);
    assert_eq!(fake.join().expect("fake world"), ["Hello", "Hello"]);
}

// ---------------------------------------------------------------------------------------------
// Real processes
// ---------------------------------------------------------------------------------------------

fn scenario(sets: &[&str]) -> Scenario {
    let mut all = vec![
        "runtime.engine=processes".to_string(),
        "runtime.transport=uds".to_string(),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    Scenario::from_sources(None, &all).expect("valid scenario")
}

fn out_dir(name: &str) -> PathBuf {
    ringswarm_tests::fresh_dir("uds", name)
}

/// Runs `s` as processes with `faults`, writes the outputs, and checks that nothing of the
/// run is left.
fn run(s: &Scenario, faults: &[&str], name: &str) -> RunRecord {
    let specs: Vec<FaultSpec> = faults.iter().map(|f| f.parse().expect("spec")).collect();
    let bins = Binaries::locate().expect("binaries built (cargo build --release)");
    let out = out_dir(name);
    let rec = run_processes_with(s, &out, &bins, &specs, &mut |_| {}).expect("run");
    ringswarm::output::write_run(&out, &rec, s.runtime.grid).expect("outputs");
    assert!(out.join("summary.json").is_file());
    assert_eq!(rec.summary.params.runtime.transport, Transport::Uds);
    assert_clean(&rec.summary.run_id);
    let _ = std::fs::remove_dir_all(&out);
    rec
}

/// No file of the run (its root holds the socket) and no process naming it is left.
fn assert_clean(run_id: &str) {
    let ns = RunNamespace::new(run_id).expect("ns");
    assert!(ns.leftovers().is_empty(), "leftovers: {:?}", ns.leftovers());
    assert!(!socket_path(&ns).exists());
    let mut alive = Vec::new();
    for e in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains("ringswarm-") && cmd.contains(&format!("--run {run_id} ")) {
            alive.push(cmd);
        }
    }
    assert!(alive.is_empty(), "processes left: {alive:?}");
}

/// max |x_a − x_b| (wrapped) over agents, in id order.
fn max_dx(a: &[(u32, f64)], b: &[(u32, f64)]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(a, b)| {
            assert_eq!(a.0, b.0);
            ringswarm_model::ring::wrap(a.1 - b.1).abs()
        })
        .fold(0.0, f64::max)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// Sector subscriptions on uds follow the neighbours, not N: with Δ = π one sector holds
/// everyone; with Δ = 0.1π in 8 sectors (`runtime.sectors`) an agent is sent only the three around it.
#[test]
fn sector_reads_track_the_neighbours_not_n() {
    let narrow = run(
        &scenario(&[
            "swarm.agents=60",
            "plant.t_final=0.1",
            "control.delta=0.1pi",
            "runtime.sectors=8",
        ]),
        &[],
        "narrow",
    );
    let wide = run(
        &scenario(&["swarm.agents=60", "plant.t_final=0.1", "control.delta=pi"]),
        &[],
        "wide",
    );
    let (n, w) = (&narrow.summary, &wide.summary);
    assert!(n.complete && w.complete);
    assert!(
        (w.samples_received_per_agent_tick - 60.0).abs() < 1e-9,
        "{}",
        w.samples_received_per_agent_tick
    );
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
    // and equal to the in-process engine, which reads the same sectors
    let oracle = run_inprocess(
        &scenario(&[
            "swarm.agents=60",
            "plant.t_final=0.1",
            "control.delta=0.1pi",
            "runtime.sectors=8",
        ]),
        &mut |_| {},
    )
    .expect("oracle");
    assert!(max_dx(&n.final_positions, &oracle.summary.final_positions) < 1e-9);
}

#[test]
fn free_mode_runs_and_reports_staleness() {
    let rec = run(
        &scenario(&[
            "swarm.agents=20",
            "plant.t_final=1",
            "runtime.sync=free",
            "runtime.rate_hz=1000",
        ]),
        &[],
        "free",
    );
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
    assert!(
        free.steps_per_world_tick_mean >= 1.0
            && free.steps_per_world_tick_max <= rec.summary.params.runtime.max_staleness,
        "{free:?}"
    );
    assert!(free.data_age_ticks.max.is_finite(), "{free:?}");
}

/// SIGKILL of an agent: its socket closes, the coordinator finds it dead at that tick's
/// deadline, N_live drops, the rest goes on.
#[test]
fn agent_death_is_detected_on_uds() {
    let s = scenario(&["swarm.agents=20", "plant.t_final=1"]);
    let rec = run(&s, &["kill:agent=4@0.5"], "death");
    let sm = &rec.summary;
    assert!(sm.complete);
    let e = &sm.faults[0].effect;
    assert_eq!(e.detected_as, "dead", "{e:?}");
    assert!(close(e.detected_at.expect("detected"), 0.5, 1e-9));
    let ms = e.detection_ms.expect("ms");
    assert!((150.0..2000.0).contains(&ms), "detection took {ms} ms");
    assert_eq!(e.live_after, Some(19));
    assert_eq!(sm.agents_live, 19);
    assert_eq!(sm.final_positions.len(), 19);
    for o in &rec.timeseries {
        assert_eq!(
            o.n_live,
            if o.t <= 0.5 + 1e-9 { 20 } else { 19 },
            "t={}",
            o.t
        );
    }
}

/// SIGSTOP: the socket stays open, so the agent is a straggler (its last state reused) until
/// SIGCONT, then back.
#[test]
fn straggler_on_uds_is_reused_then_rejoins() {
    let s = scenario(&["swarm.agents=20", "plant.t_final=1"]);
    let rec = run(&s, &["stop:agent=3@0.3..0.6"], "straggler");
    let sm = &rec.summary;
    assert!(sm.complete);
    let e = &sm.faults[0].effect;
    assert_eq!(e.detected_as, "straggler", "{e:?}");
    assert_eq!(e.live_after, Some(20));
    assert!(close(e.detected_at.expect("detected"), 0.3, 1e-9));
    // SIGCONT at 0.6: the agent answers again once it has the CPU back, a few ticks later
    // on two loaded cores (0.611 measured under a load of 12)
    assert!(close(e.rejoined_at.expect("rejoined"), 0.6, 0.04), "{e:?}");
    assert!(
        (250..=400).contains(&sm.stale_agent_ticks),
        "stale agent-ticks {}",
        sm.stale_agent_ticks
    );
    assert_eq!(sm.agents_live, 20);
}

/// A restarted agent (a new process that lost everything: it finds its own entry in the
/// snapshots of every sector) and 4 late joiners.
#[test]
fn restart_and_late_join_on_uds() {
    let s = scenario(&[
        "swarm.agents=20",
        "plant.t_final=1.5",
        "control.delta=0.2pi",
        "swarm.late_join=4",
        "swarm.late_join_at=0.8",
    ]);
    let rec = run(&s, &["restart:agent=5@0.3"], "restart");
    let sm = &rec.summary;
    assert!(sm.complete);
    let e = &sm.faults[0].effect;
    assert!(
        matches!(e.detected_as.as_str(), "restarted" | "none"),
        "{e:?}"
    );
    let back = e.rejoined_at.expect("rejoined");
    assert!((0.3..0.4).contains(&back), "rejoined at {back}");
    for o in &rec.timeseries {
        let want = if o.t <= 0.8 + 1e-9 { 16 } else { 20 };
        assert_eq!(o.n_live, want, "t={}", o.t);
    }
    assert_eq!(sm.agents_live, 20);
    assert_eq!(sm.final_positions.len(), 20);
    assert!(sm.final_positions.iter().all(|p| p.1.is_finite()));
    assert_eq!(rec.timeseries.last().map(|o| o.mass_err), Some(0));
}

/// The coordinator killed for good: the agents lose the socket, hold, try to reconnect
/// (quietly) and stop by themselves after `runtime.coordinator_grace`; the launcher keeps what
/// was measured.
#[test]
fn coordinator_lost_on_uds_agents_stop_by_themselves() {
    let s = scenario(&[
        "swarm.agents=10",
        "plant.t_final=2",
        "runtime.coordinator_grace=1",
    ]);
    let t0 = Instant::now();
    let rec = run(&s, &["kill:coordinator@0.5"], "coord-lost");
    let sm = &rec.summary;
    assert!(!sm.complete);
    assert!(sm.note.as_deref().unwrap_or("").contains("coordinator"));
    assert!(t0.elapsed().as_secs_f64() < 8.0, "{:?}", t0.elapsed());
    assert_eq!(sm.final_positions.len(), 10, "positions from the agents");
    let last = rec.timeseries.last().expect("series").t;
    assert!(close(last, 0.5, 0.11), "last sample at {last}");
}

/// SIGSTOP/SIGCONT of the coordinator: its sockets stay open, the agents hold, and lock-step
/// resumes from the same tick: the run equals the oracle.
#[test]
fn a_stopped_coordinator_on_uds_is_held_and_resumes_exactly() {
    let s = scenario(&["swarm.agents=20", "plant.t_final=1.5"]);
    let rec = run(&s, &["stop:coordinator@0.5..0.8"], "coord-stop");
    let sm = &rec.summary;
    assert!(sm.complete, "{:?}", sm.note);
    assert_eq!(sm.faults[0].effect.detected_as, "held");
    let oracle = run_inprocess(&s, &mut |_| {}).expect("oracle");
    let dx = max_dx(&sm.final_positions, &oracle.summary.final_positions);
    assert!(dx < 1e-9, "max |dx| = {dx}");
}

/// SIGKILL of the coordinator and a new one (`--resume`) 0.2 s later: it binds the socket
/// anew, the agents reconnect and resend their state, and the run continues at their tick,
/// ending exactly where the oracle does.
#[test]
fn coordinator_restart_on_uds_resumes_where_it_died() {
    let s = scenario(&["swarm.agents=20", "plant.t_final=1.5"]);
    let rec = run(&s, &["kill:coordinator@1.0..1.2"], "coord-restart");
    let sm = &rec.summary;
    assert!(sm.complete, "{:?}", sm.note);
    let e = &sm.faults[0].effect;
    assert_eq!(e.detected_as, "resumed");
    assert!(close(e.detected_at.expect("resumed"), 1.0, 1e-9));
    let oracle = run_inprocess(&s, &mut |_| {}).expect("oracle");
    assert_eq!(sm.final_positions.len(), 20);
    let dx = max_dx(&sm.final_positions, &oracle.summary.final_positions);
    assert!(dx < 1e-9, "max |dx| = {dx}");
}

/// The fault soak of `faults.rs` over uds: 50 agents, 20 random kills, stops and restarts.
#[test]
fn soak_twenty_random_faults_on_uds() {
    let s = scenario(&["swarm.agents=50", "plant.t_final=3", "runtime.seed=7"]);
    let specs = ringswarm::fault::random_specs(50, 3.0, 20, 7);
    eprintln!("soak faults: {}", specs.join(" "));
    let refs: Vec<&str> = specs.iter().map(String::as_str).collect();
    let rec = run(&s, &refs, "soak");
    let sm = &rec.summary;
    assert!(sm.complete, "{:?}", sm.note);
    assert_eq!(sm.faults.len(), 20);
    for f in &sm.faults {
        assert!(f.applied_at.is_some(), "{} never applied", f.spec);
        assert!(
            f.effect.detected_as != "none" || f.effect.rejoined_at.is_some(),
            "{}: {:?}",
            f.spec,
            f.effect
        );
    }
    assert_eq!(sm.agents_live, 50, "{specs:?}");
    assert!(sm.final_kl.is_finite());
}
