//! The iceoryx2 transport end to end in one process: a coordinator thread over `IoxWorld` and
//! one thread per agent over `IoxAgent` (iceoryx2 ports are not `Send`, so every link is built
//! inside its thread), running the real `Coordinator` and `Agent` in lock-step. The final
//! positions must equal the in-process engine's (ARCHITECTURE.md, "Timing"), and the run must leave nothing in
//! /dev/shm or under its root.
use ringswarm::engine;
use ringswarm_agent::Agent;
use ringswarm_coordinator::Coordinator;
use ringswarm_proto::scenario::Scenario;
use ringswarm_transport::iox::agent::{IoxAgent, LinkStats};
use ringswarm_transport::iox::world::{IoxWorld, WorldStats};
use ringswarm_transport::iox::{self, RunNamespace};
use ringswarm_transport::seam::{AgentLink, WorldLink};
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(20);

/// A run id unique to this process and call, so tests (and test binaries) run in parallel.
fn run_id(tag: &str) -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    format!(
        "il{}{tag}{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

fn scenario(agents: usize, sets: &[&str]) -> Scenario {
    let mut all: Vec<String> = vec![
        format!("swarm.agents={agents}"),
        "plant.t_final=0.05".to_string(),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    Scenario::from_sources(None, &all).expect("valid scenario")
}

/// Removes the run's resources even when an assertion fails half-way.
struct Cleanup(RunNamespace);
impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = self.0.remove_all();
    }
}

struct IoxRun {
    positions: Vec<(u32, f64)>,
    world: WorldStats,
    agents: Vec<LinkStats>,
    tick_ms: Vec<f64>,
}

/// The lock-step loop of `engine::run_local`, with the coordinator and every agent on its own
/// thread and node.
fn run_over_iox(s: &Scenario, ns: &RunNamespace) -> IoxRun {
    let n = s.swarm.agents;
    let s = Arc::new(s.clone());
    let blob = ringswarm_proto::codec::encode(&s.to_toml_string()).expect("encode scenario");
    let (xs, ranks) = engine::initial_layout(&s);

    let world = {
        let (s, ns) = (s.clone(), ns.clone());
        std::thread::spawn(move || {
            let mut coord = Coordinator::new(&s);
            let sectors = coord.sectors().count();
            let mut link =
                IoxWorld::create(&ns, n, sectors, s.runtime.grid, &blob).expect("create world");
            let mut buf = Vec::new();
            link.collect_states(u64::MAX, n, Instant::now() + WAIT, &mut buf)
                .expect("initial states");
            assert_eq!(buf.len(), n, "initial states");
            for st in buf.drain(..) {
                assert_eq!(st.tick, 0);
                coord.ingest(st).expect("ingest");
            }
            let steps = engine::steps(&s);
            let every = engine::record_every(&s);
            let mut tick_ms = Vec::new();
            for k in 0..steps {
                if k % every == 0 {
                    coord.observe(k); // as the engine does: it may compute the mission
                }
                let t0 = Instant::now();
                let out = coord.prepare_tick(k);
                let tick = out.tick;
                if let Some(f) = out.fields {
                    link.publish_fields(&Arc::new(f.clone())).expect("fields");
                }
                link.publish_tick(&tick, out.sectors).expect("tick");
                link.collect_states(k, n, Instant::now() + WAIT, &mut buf)
                    .expect("collect");
                assert_eq!(buf.len(), n, "states of tick {k}");
                for st in buf.drain(..) {
                    assert_eq!(st.tick, k + 1);
                    coord.ingest(st).expect("ingest");
                }
                tick_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            }
            assert!(ns.agent_liveness().expect("list").dead.is_empty());
            let out = coord.prepare_tick(steps);
            let mut stop = out.tick;
            stop.stop = 1;
            let sectors: Vec<_> = out.sectors.to_vec();
            link.publish_tick(&stop, &sectors).expect("stop");
            let positions: Vec<(u32, f64)> = coord.live_states().map(|st| (st.id, st.x)).collect();
            (positions, link.stats(), tick_ms)
        })
    };

    let agents: Vec<_> = (0..n)
        .map(|i| {
            let ns = ns.clone();
            let (x0, r0) = (xs[i], ranks[i]);
            std::thread::spawn(move || {
                let id = i as u32;
                let mut link = IoxAgent::open(&ns, id, n, WAIT).expect("open agent");
                let blob = link.params(WAIT).expect("params");
                let toml: String = ringswarm_proto::codec::decode(&blob).expect("decode");
                let sc = Scenario::from_toml_str(&toml).expect("scenario from params");
                let mut agent = Agent::new(&sc.agent_config(), id, x0, r0);
                link.publish_state(&agent.state()).expect("initial state");
                let mut last = None;
                let (mut wanted, mut copy, mut scratch) = (Vec::new(), Vec::new(), Vec::new());
                loop {
                    let t = link
                        .wait_tick(last, WAIT)
                        .expect("wait")
                        .expect("a tick within the wait");
                    last = Some(t.tick);
                    if t.stop != 0 {
                        break;
                    }
                    // the lent view is the entries read_sectors appends, call after call (the
                    // held sample stays current), and one sector is lent, not copied
                    agent.wanted_sectors(&mut wanted);
                    copy.clear();
                    link.read_sectors(&wanted, &mut copy).expect("read sectors");
                    assert!(!copy.is_empty(), "agent {id} tick {}: no entries", t.tick);
                    scratch.clear();
                    let view = link.sector_view(&wanted, &mut scratch).expect("view");
                    assert_eq!(view, &copy[..], "agent {id} tick {} {wanted:?}", t.tick);
                    assert_eq!(scratch.is_empty(), wanted.len() == 1, "{wanted:?}");
                    agent
                        .serve_tick(&mut link, &t)
                        .unwrap_or_else(|e| panic!("agent {id} tick {}: {e}", t.tick));
                }
                link.stats()
            })
        })
        .collect();

    let agent_stats: Vec<LinkStats> = agents
        .into_iter()
        .map(|h| h.join().expect("agent thread"))
        .collect();
    let (positions, world, tick_ms) = world.join().expect("world thread");
    IoxRun {
        positions,
        world,
        agents: agent_stats,
        tick_ms,
    }
}

fn check_case(tag: &str, agents: usize, sets: &[&str]) {
    let s = scenario(agents, sets);
    let ns = RunNamespace::new(&run_id(tag)).expect("namespace");
    ns.claim(std::process::id()).expect("claim");
    let guard = Cleanup(ns.clone());

    let run = run_over_iox(&s, &ns);
    let oracle = engine::run_inprocess(&s, &mut |_| {}).expect("in-process run");
    let want = &oracle.summary.final_positions;
    assert_eq!(run.positions.len(), want.len());
    for ((ia, xa), (ib, xb)) in run.positions.iter().zip(want) {
        assert_eq!(ia, ib);
        assert!(
            (xa - xb).abs() <= 1e-9,
            "agent {ia}: iceoryx2 {xa} vs in-process {xb}"
        );
    }
    assert_eq!(
        run.world.states_collected,
        (agents * (engine::steps(&s) as usize + 1)) as u64
    );
    for (i, a) in run.agents.iter().enumerate() {
        assert_eq!(
            a.missing_sectors, 0,
            "agent {i} missed sector snapshots: {a:?}"
        );
    }
    let mut t = run.tick_ms.clone();
    t.sort_by(f64::total_cmp);
    eprintln!(
        "{tag}: N={agents} ticks={} tick_ms p50={:.3} max={:.3} world={:?} agent0={:?}",
        t.len(),
        t[t.len() / 2],
        t[t.len() - 1],
        run.world,
        run.agents[0]
    );

    // Every node dropped cleanly: only iceoryx2's global node counter, the empty directories
    // and our owner file remain; `remove_all` takes those too.
    let left = ns.leftovers();
    let unexpected: Vec<_> = left
        .iter()
        .filter(|p| p.is_file())
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            !(name.ends_with(".global_mgmt") || name == iox::OWNER_FILE)
        })
        .collect();
    assert!(
        unexpected.is_empty(),
        "left after a clean drop: {unexpected:?}"
    );
    assert!(ns.remove_all().expect("remove") > 0);
    assert!(ns.leftovers().is_empty(), "{:?}", ns.leftovers());
    drop(guard);
}

#[test]
fn four_agents_one_sector_match_the_inprocess_engine() {
    check_case("a", 4, &[]);
}

#[test]
fn four_agents_eight_sectors_match_the_inprocess_engine() {
    // Δ = 0.1π: r_s ≈ 0.71 allows S = 8 sectors (4 agents alone get one); agents
    // subscribe to 3 of them.
    check_case("b", 4, &["control.delta=\"0.1pi\"", "runtime.sectors=8"]);
}

#[test]
fn forty_agents_two_state_buckets_match_the_inprocess_engine() {
    // 40 agents → 2 `states/<b>` buckets; Δ = 0.2π allows S = 6 (40 agents alone get one).
    check_case("c", 40, &["control.delta=\"0.2pi\"", "runtime.sectors=6"]);
}

#[test]
fn an_agent_waits_for_the_coordinator_and_times_out_without_one() {
    let ns = RunNamespace::new(&run_id("d")).expect("namespace");
    let _guard = Cleanup(ns.clone());
    let t0 = Instant::now();
    let err = match IoxAgent::open(&ns, 0, 4, Duration::from_millis(100)) {
        Ok(_) => panic!("opened a run nobody created"),
        Err(e) => e.to_string(),
    };
    let waited = t0.elapsed();
    assert!(waited >= Duration::from_millis(100), "{waited:?}");
    assert!(err.contains("ringswarm/ready"), "{err}");
    // A world for 4 agents refuses an agent that believes in 5: both sides size the services
    // from one spec, so the first service it opens (`ready`) is already too small for it, and
    // that is fatal at once, not retried until the timeout.
    let world = IoxWorld::create(&ns, 4, 1, 16, b"p").expect("world");
    let t0 = Instant::now();
    let err = match IoxAgent::open(&ns, 0, 5, Duration::from_secs(5)) {
        Ok(_) => panic!("opened a run sized for another N"),
        Err(e) => e.to_string(),
    };
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    assert!(
        err.contains("ringswarm/ready") && err.contains("Notifiers"),
        "{err}"
    );
    drop(world);
}

#[test]
fn the_janitor_removes_runs_whose_owner_is_dead_and_keeps_live_ones() {
    let base = Path::new("/dev/shm").join(format!("iox2rs-janitor-{}", std::process::id()));
    let dead = RunNamespace::with_base(&run_id("e"), &base).expect("namespace");
    let live = RunNamespace::with_base(&run_id("f"), &base).expect("namespace");
    let _g = (Cleanup(dead.clone()), Cleanup(live.clone()));
    // A pid that certainly existed and is gone: a reaped child.
    let mut child = std::process::Command::new("true").spawn().expect("spawn");
    let gone = child.id();
    child.wait().expect("reap");
    for (ns, owner) in [(&dead, gone), (&live, std::process::id())] {
        ns.claim(owner).expect("claim");
        // Real iceoryx2 resources: a node with a service, then a crash-like leftover.
        let world = IoxWorld::create(ns, 2, 1, 16, b"blob").expect("world");
        drop(world);
        assert!(!ns.leftovers().is_empty());
    }
    let removed = iox::sweep_stale(&base).expect("sweep");
    assert_eq!(removed, vec![dead.run().to_string()]);
    assert!(dead.leftovers().is_empty(), "{:?}", dead.leftovers());
    assert!(!live.leftovers().is_empty());
    live.remove_all().expect("remove");
    assert!(!base.exists(), "the last run out removes the base");
}

/// Child side of the liveness test: opens agent 1 of the run named in the environment,
/// announces itself and waits to be killed. Does nothing unless spawned by that test.
#[test]
#[ignore = "helper process for a_killed_agent_is_reported_dead_and_cleaned"]
fn helper_agent_that_waits_to_be_killed() {
    let Ok(run) = std::env::var("RINGSWARM_IOX_HELPER_RUN") else {
        return;
    };
    let ns = RunNamespace::new(&run).expect("namespace");
    let mut link = IoxAgent::open(&ns, 1, 2, WAIT).expect("open agent");
    link.publish_state(&ringswarm_proto::msg::AgentState {
        id: 1,
        ..Default::default()
    })
    .expect("hello");
    // Blocks (no spinning) until SIGKILL; gives up on its own after WAIT.
    let _ = link.wait_tick(None, WAIT);
}

#[test]
fn a_killed_agent_is_reported_dead_and_cleaned() {
    let ns = RunNamespace::new(&run_id("k")).expect("namespace");
    ns.claim(std::process::id()).expect("claim");
    let _guard = Cleanup(ns.clone());
    let mut world = IoxWorld::create(&ns, 2, 1, 16, b"p").expect("world");
    let mut child = std::process::Command::new(std::env::current_exe().expect("exe"))
        .args([
            "--ignored",
            "--exact",
            "helper_agent_that_waits_to_be_killed",
            "--nocapture",
        ])
        .env("RINGSWARM_IOX_HELPER_RUN", ns.run())
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("spawn helper");
    let mut buf = Vec::new();
    world
        .collect_states_for(0, 1, Instant::now() + WAIT, &mut buf)
        .expect("collect");
    assert_eq!(buf.len(), 1, "the helper agent never announced itself");
    assert_eq!(world.connected_agents(), 1);
    let live = ns.agent_liveness().expect("list");
    assert_eq!((live.alive.as_slice(), live.dead.len()), (&[1][..], 0));
    child.kill().expect("SIGKILL");
    child.wait().expect("reap");
    let live = ns.agent_liveness().expect("list");
    assert_eq!((live.alive.len(), live.dead.as_slice()), (0, &[1][..]));
    assert_eq!(world.cleanup_dead().expect("cleanup"), 1);
    assert!(ns.agent_liveness().expect("list").dead.is_empty());
    assert_eq!(
        world.connected_agents(),
        0,
        "the dead agent's publisher is gone"
    );
    drop(world);
    ns.remove_all().expect("remove");
    assert!(ns.leftovers().is_empty(), "{:?}", ns.leftovers());
}
