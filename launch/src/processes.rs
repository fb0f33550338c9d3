//! `--engine processes`: the coordinator and N agents as OS processes over iceoryx2, supervised
//! with tokio (DESIGN §5): each child leads its own process group and carries the orphan guard;
//! the stop is staged (stop tick from the coordinator, grace, SIGTERM to every group, SIGKILL);
//! Ctrl-C once stops cooperatively (partial results are still written), twice kills.
use crate::engine::{finish, initial_layout};
use crate::report::{Percentiles, Progress, RunRecord};
use anyhow::{anyhow, bail, Context, Result};
use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;
use ringswarm_coordinator::coordinator::Observation;
use ringswarm_coordinator::report::Report;
use ringswarm_proto::guard::PARENT_ENV;
use ringswarm_proto::iox::RunNamespace;
use ringswarm_proto::scenario::{Scenario, SyncMode};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::mpsc;

/// Grace between the stop tick and SIGTERM, and between SIGTERM and SIGKILL.
pub const GRACE: Duration = Duration::from_secs(2);

/// Where the child binaries are: `RINGSWARM_BIN_DIR`, else next to the running executable
/// (and its parent, for test binaries in `target/<profile>/deps`).
pub fn binary(name: &str) -> Result<PathBuf> {
    let mut dirs = Vec::new();
    if let Ok(d) = std::env::var("RINGSWARM_BIN_DIR") {
        dirs.push(PathBuf::from(d));
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(d) = exe.parent() {
            dirs.push(d.to_path_buf());
            if let Some(p) = d.parent() {
                dirs.push(p.to_path_buf());
            }
        }
    }
    dirs.iter()
        .map(|d| d.join(name))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            anyhow!(
                "cannot find the `{name}` binary in {dirs:?}: build the workspace \
                 (cargo build --release) or set RINGSWARM_BIN_DIR"
            )
        })
}

/// A short unique run id, [a-z0-9]{≤16}.
pub fn run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("r{:x}{:x}", std::process::id() & 0xfffff, nanos & 0xffffff)
}

enum Event {
    Line(String),
    CoordinatorEof,
    Agent {
        id: u32,
        status: Option<i32>,
        stats: Option<String>,
    },
}

struct Children {
    coordinator: Child,
    agents: Vec<(u32, u32)>, // (id, pid = pgid)
}

impl Children {
    fn signal_all(&self, sig: Signal) {
        if let Some(pid) = self.coordinator.id() {
            let _ = killpg(Pid::from_raw(pid as i32), sig);
        }
        for &(_, pid) in &self.agents {
            let _ = killpg(Pid::from_raw(pid as i32), sig);
        }
    }
}

/// The two child executables.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Binaries {
    pub coordinator: PathBuf,
    pub agent: PathBuf,
}

impl Binaries {
    /// Found with [`binary`].
    pub fn locate() -> Result<Self> {
        Ok(Self {
            coordinator: binary("ringswarm-coordinator")?,
            agent: binary("ringswarm-agent")?,
        })
    }
}

/// Runs the scenario as processes; `out` receives `scenario.toml`.
pub fn run_processes(
    s: &Scenario,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunRecord> {
    run_processes_with(s, out, &Binaries::locate()?, progress)
}

/// [`run_processes`] with explicit child binaries.
pub fn run_processes_with(
    s: &Scenario,
    out: &Path,
    bins: &Binaries,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunRecord> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the supervisor runtime")?;
    let base = RunNamespace::base();
    match ringswarm_proto::iox::sweep_stale(&base) {
        Ok(removed) if !removed.is_empty() => {
            tracing::info!("janitor removed stale runs {removed:?}")
        }
        Ok(_) => {}
        Err(e) => tracing::warn!("janitor: {e}"),
    }
    let ns = RunNamespace::new(&run_id()).context("run namespace")?;
    ns.claim(std::process::id())
        .context("claiming the run namespace")?;
    let result = rt.block_on(supervise(s, &ns, out, bins, progress));
    if let Err(e) = ns.remove_all() {
        tracing::warn!("removing run {}: {e}", ns.run());
    }
    let left = ns.leftovers();
    if !left.is_empty() {
        tracing::warn!(
            "run {} left {} iceoryx2 files: {left:?}",
            ns.run(),
            left.len()
        );
    }
    result
}

async fn supervise(
    s: &Scenario,
    ns: &RunNamespace,
    out: &Path,
    bins: &Binaries,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunRecord> {
    let started = Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let scenario_file = out.join("scenario.toml");
    std::fs::write(&scenario_file, s.to_toml_string())
        .with_context(|| format!("writing {}", scenario_file.display()))?;
    let coordinator_bin = &bins.coordinator;
    let agent_bin = &bins.agent;
    let me = std::process::id().to_string();
    let (tx, mut rx) = mpsc::unbounded_channel::<Event>();

    let mut coordinator = Command::new(coordinator_bin)
        .arg("--run")
        .arg(ns.run())
        .arg("--scenario")
        .arg(&scenario_file)
        .env(PARENT_ENV, &me)
        .process_group(0)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("spawning {}", coordinator_bin.display()))?;
    let stdout = coordinator.stdout.take().context("coordinator stdout")?;
    {
        let tx = tx.clone();
        tokio::spawn(async move {
            let mut lines = BufReader::new(stdout).lines();
            while let Ok(Some(l)) = lines.next_line().await {
                if tx.send(Event::Line(l)).is_err() {
                    break;
                }
            }
            let _ = tx.send(Event::CoordinatorEof);
        });
    }
    let mut children = Children {
        coordinator,
        agents: Vec::new(),
    };

    let (xs, ranks) = initial_layout(s);
    let free_args: Vec<String> = if s.runtime.sync == SyncMode::Free {
        vec!["--free-rate".into(), s.runtime.rate_hz.to_string()]
    } else {
        Vec::new()
    };
    let n = s.swarm.agents;
    let mut series: Vec<Observation> = Vec::new();
    let mut final_report: Option<Report> = None;
    let mut agents_started = false;
    let mut run_started = false;
    let mut agent_stats: Vec<String> = Vec::new();
    let mut agent_failures: Vec<(u32, Option<i32>)> = Vec::new();
    let mut agents_exited = 0usize;
    let mut interrupts = 0;
    let mut terminate =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    let mut coordinator_done = false;
    let mut startup_s = 0.0;
    let mut final_at: Option<Instant> = None;
    let mut resources = None;

    loop {
        if coordinator_done && agents_exited >= children.agents.len() {
            break;
        }
        tokio::select! {
            ev = rx.recv() => {
                let Some(ev) = ev else { break };
                match ev {
                    Event::Line(l) => match serde_json::from_str::<Report>(&l) {
                        Ok(Report::Ready { .. }) if !agents_started => {
                            agents_started = true;
                            for i in 0..n {
                                let mut child = Command::new(agent_bin)
                                    .arg("--id").arg(i.to_string())
                                    .arg("--run").arg(ns.run())
                                    .arg("--agents").arg(n.to_string())
                                    .arg("--x0").arg(format!("{:e}", xs[i]))
                                    .arg("--rank").arg(ranks[i].to_string())
                                    .args(free_args.iter())
                                    .env(PARENT_ENV, &me)
                                    .process_group(0)
                                    .stdin(Stdio::null())
                                    .stdout(Stdio::piped())
                                    .kill_on_drop(true)
                                    .spawn()
                                    .with_context(|| format!("spawning agent {i} ({})", agent_bin.display()))?;
                                let pid = child.id().context("agent pid")?;
                                children.agents.push((i as u32, pid));
                                let tx = tx.clone();
                                tokio::spawn(async move {
                                    let mut stats = None;
                                    if let Some(so) = child.stdout.take() {
                                        let mut lines = BufReader::new(so).lines();
                                        while let Ok(Some(l)) = lines.next_line().await {
                                            stats = Some(l);
                                        }
                                    }
                                    let status = child.wait().await.ok().and_then(|st| st.code());
                                    let _ = tx.send(Event::Agent { id: i as u32, status, stats });
                                });
                            }
                        }
                        Ok(Report::Started { startup_s: st }) => {
                            run_started = true;
                            startup_s = st;
                            let c = children.coordinator.id().map(ringswarm_proto::guard::resources).unwrap_or_default();
                            let a = children.agents.first().map(|&(_, p)| ringswarm_proto::guard::resources(p)).unwrap_or_default();
                            let total = children.agents.iter().map(|&(_, p)| ringswarm_proto::guard::resources(p).1).sum();
                            resources = Some(crate::report::Resources {
                                coordinator_fds: c.0,
                                coordinator_rss_kb: c.1,
                                agent_fds: a.0,
                                agent_rss_kb: a.1,
                                agents_rss_kb_total: total,
                            });
                        }
                        Ok(Report::Obs { tick, t, kl, min_gap, mass_err, n_live }) => {
                            progress(Progress { t, t_final: s.plant.t_final, kl, n_live });
                            series.push(Observation { tick, t, kl, min_gap, mass_err, n_live });
                        }
                        Ok(f @ Report::Final { .. }) => {
                            final_at = Some(Instant::now());
                            final_report = Some(f);
                        }
                        Ok(_) => {}
                        Err(_) => tracing::debug!("coordinator: {l}"),
                    },
                    Event::CoordinatorEof => {
                        coordinator_done = true;
                        if final_report.is_none() {
                            // it died or failed: the agents would hold and time out; stop them now
                            children.signal_all(Signal::SIGTERM);
                        }
                    }
                    Event::Agent { id, status, stats } => {
                        agents_exited += 1;
                        if let Some(l) = stats {
                            agent_stats.push(l);
                        }
                        if status != Some(0) {
                            agent_failures.push((id, status));
                            if !run_started {
                                // a missing or crashed agent before the start: no point waiting
                                children.signal_all(Signal::SIGTERM);
                                if tokio::time::timeout(GRACE, children.coordinator.wait()).await.is_err() {
                                    children.signal_all(Signal::SIGKILL);
                                    let _ = children.coordinator.wait().await;
                                }
                                bail!("agent {id} exited with status {status:?} before the run started; see its stderr above");
                            }
                        }
                    }
                }
            }
            _ = async {
                // Ctrl-C, or SIGTERM from whoever runs us: the same staged, cooperative stop
                match terminate.as_mut() {
                    Some(t) => tokio::select! { _ = tokio::signal::ctrl_c() => {}, _ = t.recv() => {} },
                    None => { let _ = tokio::signal::ctrl_c().await; }
                }
            } => {
                interrupts += 1;
                if interrupts == 1 {
                    eprintln!("\nstopping (Ctrl-C again to kill)…");
                    if let Some(pid) = children.coordinator.id() {
                        let _ = nix::sys::signal::kill(Pid::from_raw(pid as i32), Signal::SIGINT);
                    }
                } else {
                    children.signal_all(Signal::SIGKILL);
                }
            }
            _ = tokio::time::sleep(GRACE), if final_report.is_some() || coordinator_done => {
                // staged stop: the stop tick went out; whoever is still here gets SIGTERM, then SIGKILL
                children.signal_all(Signal::SIGTERM);
                tokio::time::sleep(GRACE).await;
                children.signal_all(Signal::SIGKILL);
                tokio::time::sleep(Duration::from_millis(100)).await;
                while let Ok(ev) = rx.try_recv() {
                    if let Event::Agent { stats: Some(l), .. } = ev { agent_stats.push(l); }
                }
                break;
            }
        }
    }
    let status = children
        .coordinator
        .wait()
        .await
        .context("waiting for the coordinator")?;
    let Some(Report::Final {
        complete,
        ticks,
        wall_s: _,
        tick_ms_p50,
        tick_ms_p99,
        tick_ms_max,
        mass_err_max,
        stale,
        final_positions,
        rho,
        rho_d,
    }) = final_report
    else {
        bail!("the coordinator exited ({status}) without a final report; see its stderr above");
    };
    let (mut ticks_sum, mut entries, mut neighbours) = (0u64, 0u64, 0u64);
    let (mut stale_mean_sum, mut stale_max, mut latencies) = (0.0, 0u64, Vec::new());
    for l in &agent_stats {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(l) {
            ticks_sum += v["ticks"].as_u64().unwrap_or(0);
            entries += v["entries_read"].as_u64().unwrap_or(0);
            neighbours += v["neighbours"].as_u64().unwrap_or(0);
            stale_mean_sum += v["stale_ticks_mean"].as_f64().unwrap_or(0.0);
            stale_max = stale_max.max(v["stale_ticks_max"].as_u64().unwrap_or(0));
            if let Some(a) = v["latency_us"].as_array() {
                latencies.extend(a.iter().filter_map(|x| x.as_f64()));
            }
        }
    }
    let per = |v: u64| {
        if ticks_sum > 0 {
            v as f64 / ticks_sum as f64
        } else {
            0.0
        }
    };
    let mut rec = finish(
        s,
        "processes",
        series,
        final_positions,
        ticks,
        started.elapsed().as_secs_f64(),
        Percentiles {
            p50: tick_ms_p50,
            p99: tick_ms_p99,
            max: tick_ms_max,
        },
        (per(entries), per(neighbours)),
        rho,
        rho_d,
    );
    rec.summary.complete = complete;
    rec.summary.run_id = ns.run().to_string();
    rec.summary.startup_s = startup_s;
    rec.summary.shutdown_s = final_at.map_or(0.0, |t| t.elapsed().as_secs_f64());
    rec.summary.stale_agent_ticks = stale;
    rec.summary.resources = resources;
    if s.runtime.sync == SyncMode::Free {
        rec.summary.free = Some(crate::report::FreeStats {
            staleness_ticks_mean: stale_mean_sum / agent_stats.len().max(1) as f64,
            staleness_ticks_max: stale_max,
            latency_us: Percentiles::of(&latencies),
        });
    }
    rec.summary.mass_coord_error_max = rec.summary.mass_coord_error_max.max(mass_err_max);
    if !agent_failures.is_empty() {
        tracing::warn!("agents that did not exit cleanly: {agent_failures:?}");
    }
    tracing::info!("start-up {startup_s:.2} s");
    Ok(rec)
}
