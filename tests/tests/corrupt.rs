//! Corrupted mission data against real agent processes (ARCHITECTURE.md, "Faults and recovery": "corrupted or out-of-range
//! fields: rejected, counted, never applied"). The coordinator runs on the test thread; at
//! marks a rogue publisher on the run's own `fields` and `params` services sends bad samples.
//! The run must end exactly where a clean run ends, with every bad sample counted.
use ringswarm::engine::initial_layout;
use ringswarm_coordinator::report::Report;
use ringswarm_coordinator::runtime::{self, Options};
use ringswarm_coordinator::Coordinator;
use ringswarm_launch::processes::Binaries;

use ringswarm_proto::config::AgentConfig;
use ringswarm_proto::msg::{BlobHeader, FieldsHeader};
use ringswarm_proto::scenario::Scenario;
use ringswarm_rt::guard::PARENT_ENV;
use ringswarm_transport::iox::world::IoxWorld;
use ringswarm_transport::iox::{names, RunNamespace};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Bad {
    ShortPayload,
    WrongGrid,
    Nan,
    Inf,
    Stale(u64),
    RandomParams,
    ParamsLen,
}

/// (tick, corruption), sent before that tick. Field samples are a copy of the coordinator's
/// (version 1) with versions 2, 3, … unless stale; injection starts at tick 20, when every agent
/// has applied version 1.
const PLAN: [(u64, Bad); 8] = [
    (20, Bad::ShortPayload),  // header grid M, payload 4M − 1 values
    (40, Bad::WrongGrid),     // header and payload agree on M/2, the run's grid is M
    (60, Bad::Nan),           // a NaN in V^d
    (80, Bad::Inf),           // +inf in P^d
    (100, Bad::Stale(1)),     // V^d × 10 (finite: applied, it would move the agents), old version
    (120, Bad::Stale(0)),     // the same, version 0
    (140, Bad::RandomParams), // 200 bytes that do not decode
    (160, Bad::ParamsLen),    // the good blob, its header claiming one byte more
];

fn run_id(tag: &str) -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    format!(
        "cr{tag}{}x{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// Kills (by pid: only our own children) whatever is still running and removes the run's
/// files, also when an assertion fails half-way.
struct Cleanup {
    ns: RunNamespace,
    children: Vec<Child>,
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = self.ns.remove_all();
    }
}

#[derive(Debug)]
struct AgentOut {
    x: f64,
    ticks: u64,
    fields_rejected: u64,
    params_rejected: u64,
    log: String,
}

/// One lock-step run: coordinator here, `n` agent processes; with `inject`, the [`PLAN`].
/// Returns the coordinator's final positions and each agent's report (by id).
fn run(s: &Scenario, tag: &str, inject: bool) -> (Vec<(u32, f64)>, Vec<AgentOut>) {
    let bins = Binaries::locate().expect("binaries (cargo build --release)");
    let ns = RunNamespace::new(&run_id(tag)).expect("namespace");
    let mut guard = Cleanup {
        ns: ns.clone(),
        children: Vec::new(),
    };
    ns.claim(std::process::id()).expect("claim the run");
    let tmp = std::env::temp_dir().join(format!("ringswarm-corrupt-{}", ns.run()));
    std::fs::create_dir_all(&tmp).expect("log dir");
    let n = s.swarm.agents;
    let grid = s.runtime.grid;
    let blob = s.agent_config().encode().expect("blob");
    let mut finals = None;
    {
        // every iceoryx2 port of this process lives in this scope
        let sectors = s.sectors().count();
        let mut link = IoxWorld::create(&ns, n, sectors, grid, &blob).expect("create world");
        let node = ns.node("rogue").expect("rogue node");
        let fname = ns.iox_service_name(names::FIELDS).expect("name");
        let fields_svc = node
            .service_builder(&fname)
            .publish_subscribe::<[f64]>()
            .user_header::<FieldsHeader>()
            .open()
            .expect("open fields");
        let pname = ns.iox_service_name(names::PARAMS).expect("name");
        let params_svc = node
            .service_builder(&pname)
            .publish_subscribe::<[u8]>()
            .user_header::<BlobHeader>()
            .open()
            .expect("open params");
        // sees the coordinator's fields (to corrupt a copy of them)
        let spy = fields_svc.subscriber_builder().create().expect("spy");
        let fields_pub = fields_svc
            .publisher_builder()
            .initial_max_slice_len(4 * grid)
            .max_loaned_samples(1)
            .create()
            .expect("rogue fields publisher");
        let params_pub = params_svc
            .publisher_builder()
            .initial_max_slice_len(blob.len() + 256)
            .max_loaned_samples(1)
            .create()
            .expect("rogue params publisher");

        let (xs, ranks) = initial_layout(s);
        for i in 0..n {
            let log = std::fs::File::create(tmp.join(format!("{i}.log"))).expect("log file");
            let args = format!(
                "--id {i} --run {} --agents {n} --x0 {:e} --rank {}",
                ns.run(),
                xs[i],
                ranks[i]
            );
            let child = Command::new(&bins.agent)
                .args(args.split(' '))
                .env(PARENT_ENV, std::process::id().to_string())
                .env("RINGSWARM_LOG", "warn")
                .process_group(0)
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(log)
                .spawn()
                .expect("spawn agent");
            guard.children.push(child);
        }

        let mut good: Option<(FieldsHeader, Vec<f64>)> = None;
        let mut mark = |tick: u64, _t: f64| {
            if good.is_none() {
                let smp = spy
                    .receive()
                    .expect("spy receive")
                    .expect("coordinator's fields");
                assert_eq!(smp.user_header().version, 1, "first fields version");
                good = Some((*smp.user_header(), smp.payload().to_vec()));
            }
            let Some(&(_, bad)) = PLAN.iter().find(|p| p.0 == tick) else {
                return;
            };
            let (h0, data0) = good.as_ref().expect("good fields");
            let (mut h, mut data) = (*h0, data0.clone());
            h.tick = tick;
            h.version = 2 + PLAN.iter().position(|p| p.0 == tick).expect("planned") as u64;
            let g = grid;
            match bad {
                Bad::ShortPayload => data.truncate(4 * g - 1),
                Bad::WrongGrid => {
                    data = data.iter().step_by(2).copied().collect();
                    h.grid = (g / 2) as u32;
                }
                Bad::Nan => data[g / 3] = f64::NAN,
                Bad::Inf => data[2 * g + g / 2] = f64::INFINITY,
                Bad::Stale(v) => {
                    data[..g].iter_mut().for_each(|y| *y *= 10.0);
                    h.version = v;
                }
                Bad::RandomParams | Bad::ParamsLen => {
                    let (bytes, len) = if bad == Bad::ParamsLen {
                        (blob.clone(), blob.len() as u64 + 1)
                    } else {
                        let b: Vec<u8> = (0..200u32)
                            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
                            .collect();
                        assert!(AgentConfig::decode(&b).is_err(), "random decodes");
                        (b, 200)
                    };
                    let mut smp = params_pub
                        .loan_slice_uninit(bytes.len())
                        .expect("loan params")
                        .write_from_slice(&bytes);
                    *smp.user_header_mut() = BlobHeader { len };
                    smp.send().expect("send params");
                    return;
                }
            }
            let mut smp = fields_pub
                .loan_slice_uninit(data.len())
                .expect("loan fields")
                .write_from_slice(&data);
            *smp.user_header_mut() = h;
            smp.send().expect("send fields");
        };
        let opts = Options {
            deadline: Duration::from_secs_f64(s.runtime.deadline_ms / 1e3),
            startup_timeout: Duration::from_secs(30),
            stop: Arc::new(AtomicBool::new(false)),
            marks: if inject {
                PLAN.iter().map(|p| p.0).collect()
            } else {
                Default::default()
            },
            resume: false,
            late: Default::default(),
        };
        let mut emit = |r: Report| {
            if let Report::Final {
                complete,
                stale,
                final_positions,
                ..
            } = r
            {
                assert!(complete, "run incomplete");
                assert_eq!(stale, 0, "stale agent-ticks: lock-step lost an answer");
                finals = Some(final_positions);
            }
        };
        let mut coord = Coordinator::new(s);
        runtime::run(&mut coord, &mut link, &opts, &mut emit, &mut mark).expect("coordinator");
    }
    let mut agents = Vec::new();
    for (i, child) in guard.children.drain(..).enumerate() {
        let out = child.wait_with_output().expect("agent output");
        let log = std::fs::read_to_string(tmp.join(format!("{i}.log"))).unwrap_or_default();
        assert!(out.status.success(), "agent {i}: {:?}\n{log}", out.status);
        let line = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value = serde_json::from_str(line.trim()).expect("agent JSON line");
        let num = |k: &str| v[k].as_u64().expect(k);
        assert_eq!(num("agent"), i as u64);
        agents.push(AgentOut {
            x: v["x"].as_f64().expect("x"),
            ticks: num("ticks"),
            fields_rejected: num("fields_rejected"),
            params_rejected: num("params_rejected"),
            log,
        });
    }
    let _ = std::fs::remove_dir_all(&tmp);
    drop(guard);
    let left = ns.leftovers();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    (finals.expect("final report"), agents)
}

/// `fields_rejected` as the agent counts it: the link hands each received sample out once and
/// the agent validates it once, so every bad field sample of the plan counts once — the stale
/// ones (version not newer than the applied one) included.
fn expected_fields_rejected() -> u64 {
    PLAN.iter()
        .filter(|p| !matches!(p.1, Bad::RandomParams | Bad::ParamsLen))
        .count() as u64
}

#[test]
fn corrupted_fields_and_params_are_counted_and_never_applied() {
    let started = Instant::now();
    let sets = ["swarm.agents=4", "plant.t_final=0.3"].map(String::from);
    let s = Scenario::from_sources(None, &sets).expect("scenario");
    let steps = (s.plant.t_final / s.plant.dt).round() as u64;
    assert!(PLAN.iter().all(|p| p.0 < steps));
    let (clean_final, clean) = run(&s, "c", false);
    let (bad_final, bad) = run(&s, "b", true);
    let want = expected_fields_rejected();
    assert_eq!(want, 6);
    for (i, (c, b)) in clean.iter().zip(&bad).enumerate() {
        eprintln!(
            "agent {i}: clean rejected {}/{}, corrupt run rejected fields {} params {}, ticks {}, \
             |dx| {:e}",
            c.fields_rejected,
            c.params_rejected,
            b.fields_rejected,
            b.params_rejected,
            b.ticks,
            (c.x - b.x).abs()
        );
        assert_eq!(
            (c.fields_rejected, c.params_rejected),
            (0, 0),
            "clean run, agent {i}"
        );
        assert_eq!((c.ticks, b.ticks), (steps, steps), "agent {i}");
        assert_eq!(b.fields_rejected, want, "agent {i}\n{}", b.log);
        // the random blob and the blob whose header disagrees, once each
        assert_eq!(b.params_rejected, 2, "agent {i}");
        // each rejected once, for its own reason (agents log every rejection): grid size for
        // the short payload and the wrong grid, non-finite for NaN and inf, stale for two
        let reasons = [
            ("rejected mission fields", want),
            ("grid size", 2),
            ("non-finite value in vd", 1),
            ("non-finite value in pd", 1),
            ("stale", 2),
            ("rejected a mission-parameter blob", 2),
            ("header says", 1),
        ];
        for (needle, n) in reasons {
            let got = b.log.matches(needle).count() as u64;
            assert_eq!(got, n, "agent {i}: {needle:?}\n{}", b.log);
        }
        // nothing corrupted was applied: the corrupt run ends where the clean one ends
        assert!((c.x - b.x).abs() <= 1e-12, "agent {i}: {} vs {}", c.x, b.x);
    }
    // the runs did move the agents, so equal positions mean something
    let (x0, _) = initial_layout(&s);
    assert!(clean.iter().zip(&x0).all(|(c, x)| (c.x - x).abs() > 1e-3));
    assert_eq!(clean_final.len(), s.swarm.agents);
    assert_eq!(bad_final.len(), s.swarm.agents);
    for (((ia, xa), (ib, xb)), c) in clean_final.iter().zip(&bad_final).zip(&clean) {
        assert_eq!(ia, ib);
        assert!((xa - xb).abs() <= 1e-12, "coordinator, {ia}: {xa} vs {xb}");
        assert!((xa - c.x).abs() <= 1e-12, "coordinator vs agent {ia}");
    }
    eprintln!("wall {:.2} s", started.elapsed().as_secs_f64());
}
