//! Corrupted mission data against real agent processes (DESIGN §8: "corrupted or out-of-range
//! fields: rejected, counted, never applied"). The coordinator runs on the test thread; at
//! marks a rogue publisher on the run's own `fields` and `params` services sends bad samples.
//! The run must end exactly where a clean run ends, with every bad sample counted.
use ringswarm_coordinator::link::IoxWorld;
use ringswarm_coordinator::report::Report;
use ringswarm_coordinator::runtime::{self, Options};
use ringswarm_coordinator::Coordinator;
use ringswarm_launch::engine::initial_layout;
use ringswarm_launch::processes::Binaries;
use ringswarm_proto::codec;
use ringswarm_proto::guard::PARENT_ENV;
use ringswarm_proto::iox::{names, RunNamespace};
use ringswarm_proto::msg::{BlobHeader, FieldsHeader, MissionParams};
use ringswarm_proto::scenario::Scenario;
use ringswarm_proto::sectors::Sectors;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Bad {
    /// Header says `grid`, the payload is one value short of 4·grid.
    ShortPayload,
    /// Header and payload agree on grid/2, the run's grid is `grid`.
    WrongGrid,
    /// A NaN in V^d.
    Nan,
    /// +inf in P^d.
    Inf,
    /// Finite but wrong values (V^d × 10) under an old version: applied, it would move agents.
    Stale(u64),
    /// Random bytes as the parameter blob.
    RandomParams,
    /// The good blob, but its header claims one byte more.
    ParamsLen,
}

/// (tick, corruption). Field samples carry versions 2, 3, … (newer than the coordinator's 1)
/// unless stale. Injection starts at tick 20: every agent has applied version 1 by then.
const PLAN: [(u64, Bad); 8] = [
    (20, Bad::ShortPayload),
    (40, Bad::WrongGrid),
    (60, Bad::Nan),
    (80, Bad::Inf),
    (100, Bad::Stale(1)),
    (120, Bad::Stale(0)),
    (140, Bad::RandomParams),
    (160, Bad::ParamsLen),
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
    let blob = codec::encode(&MissionParams {
        scenario_toml: s.to_toml_string(),
    })
    .expect("blob");
    let mut finals = None;
    {
        // every iceoryx2 port of this process lives in this scope
        let sectors = Sectors::for_radius(s.sensing_radius()).count();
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
            let child = Command::new(&bins.agent)
                .args([
                    "--id",
                    &i.to_string(),
                    "--run",
                    ns.run(),
                    "--agents",
                    &n.to_string(),
                ])
                .args([
                    "--x0",
                    &format!("{:e}", xs[i]),
                    "--rank",
                    &ranks[i].to_string(),
                ])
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
                    h.version = 99 + v;
                }
                Bad::RandomParams | Bad::ParamsLen => {
                    let (bytes, len) = if bad == Bad::ParamsLen {
                        (blob.clone(), blob.len() as u64 + 1)
                    } else {
                        let mut r = 0x9e37_79b9_7f4a_7c15_u64;
                        let b: Vec<u8> = (0..200)
                            .map(|_| {
                                r ^= r << 13;
                                r ^= r >> 7;
                                r ^= r << 17;
                                r as u8
                            })
                            .collect();
                        assert!(
                            codec::decode::<MissionParams>(&b).is_err(),
                            "random decodes"
                        );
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
        let num = |k: &str| {
            v[k].as_u64()
                .unwrap_or_else(|| panic!("agent {i}: {k} in {v}"))
        };
        assert_eq!(v["agent"].as_u64(), Some(i as u64));
        agents.push(AgentOut {
            x: v["x"]
                .as_f64()
                .unwrap_or_else(|| panic!("agent {i}: x in {v}")),
            ticks: num("ticks"),
            fields_rejected: num("fields_rejected"),
            params_rejected: num("params_rejected"),
            log,
        });
    }
    let _ = std::fs::remove_dir_all(&tmp);
    drop(guard);
    assert!(
        ns.leftovers().is_empty(),
        "left in /dev/shm: {:?}",
        ns.leftovers()
    );
    (finals.expect("final report"), agents)
}

/// `fields_rejected` as the agent counts it today (agent/src/link.rs `read_fields`,
/// agent/src/agent.rs `serve_tick`): the link keeps the newest sample and hands it back on every
/// tick while its version is newer than the applied one, and the agent validates (and counts)
/// it again each tick; a sample not newer than the applied version (stale) is dropped by the
/// link before validation, uncounted, and ends the re-counting of the bad one before it. In
/// lock-step every agent serves every tick and reads the sample sent at the mark before it, so
/// this is exact: 4 bad samples × 20 ticks each = 80. (Counted once per sample, stale included,
/// it would be 6.)
fn expected_fields_rejected(steps: u64) -> u64 {
    let mut newest_is_bad = false;
    (0..steps)
        .map(|k| {
            match PLAN.iter().find(|p| p.0 == k).map(|p| p.1) {
                Some(Bad::Stale(_)) => newest_is_bad = false,
                Some(Bad::RandomParams | Bad::ParamsLen) | None => {}
                Some(_) => newest_is_bad = true,
            }
            newest_is_bad as u64
        })
        .sum()
}

#[test]
fn corrupted_fields_and_params_are_counted_and_never_applied() {
    let started = Instant::now();
    let sets = [
        "swarm.agents=4".to_string(),
        "plant.t_final=0.3".to_string(),
    ];
    let s = Scenario::from_sources(None, &sets).expect("scenario");
    let steps = (s.plant.t_final / s.plant.dt).round() as u64;
    assert!(PLAN.iter().all(|p| p.0 < steps));
    let (clean_final, clean) = run(&s, "c", false);
    let (bad_final, bad) = run(&s, "b", true);
    let want = expected_fields_rejected(steps);
    assert_eq!(want, 80);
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
        assert_eq!(b.params_rejected, 2, "agent {i}\n{}", b.log);
        // each rejected for its own reason: grid size (short payload, wrong grid: 20 ticks
        // each), non-finite (NaN, inf); never the cut or anything else
        let count = |needle: &str| b.log.matches(needle).count() as u64;
        assert_eq!(
            count("rejected mission fields"),
            want,
            "agent {i}\n{}",
            b.log
        );
        assert_eq!(count("grid size"), 40, "agent {i}\n{}", b.log);
        assert_eq!(count("non-finite value in vd"), 20, "agent {i}\n{}", b.log);
        assert_eq!(count("non-finite value in pd"), 20, "agent {i}\n{}", b.log);
        assert_eq!(count("rejected a mission-parameter blob"), 2, "agent {i}");
        assert_eq!(
            count("header says"),
            1,
            "agent {i}: the length check\n{}",
            b.log
        );
        // nothing corrupted was applied: the corrupt run ends where the clean one ends
        assert!((c.x - b.x).abs() <= 1e-12, "agent {i}: {} vs {}", c.x, b.x);
    }
    assert_eq!(clean_final.len(), s.swarm.agents);
    assert_eq!(bad_final.len(), s.swarm.agents);
    for ((ia, xa), (ib, xb)) in clean_final.iter().zip(&bad_final) {
        assert_eq!(ia, ib);
        assert!(
            (xa - xb).abs() <= 1e-12,
            "coordinator, agent {ia}: {xa} vs {xb}"
        );
        assert!(
            (xa - clean[*ia as usize].x).abs() <= 1e-12,
            "agent {ia} vs coordinator"
        );
    }
    eprintln!("wall {:.2} s", started.elapsed().as_secs_f64());
}
