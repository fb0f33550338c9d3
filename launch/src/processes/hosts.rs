//! The supervisor's side of several hosts (see [`crate::hosts`]): on the coordinator's host it
//! starts one hub bridge per remote host next to the coordinator and leaves each host's ids to
//! it;
//! on a remote host ([`run_host`]) it starts the remote bridge and then the agents the hub
//! handed out, with the same supervision as a local run (process groups, orphan guard, staged
//! stop).
use super::{binary, Binaries, Event, Spawn, Supervisor, GRACE};
use crate::hosts::parse_joined;
use anyhow::{bail, Context, Result};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use ringswarm_bridge::creds::TlsSource;
use ringswarm_proto::scenario::Scenario;
use ringswarm_rt::endpoint::LinkKind;
use ringswarm_rt::guard::PARENT_ENV;
use ringswarm_transport::iox::RunNamespace;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

/// How long the hub bridge gets to end by itself: after the stop tick it waits up to 9 s for
/// the remote agents' exit reports (the bridge's `EXITS_WAIT`), then prints its counts;
/// killed before, the run would lose both.
const HUB_END: Duration = Duration::from_secs(11);

/// The hub bridge process and the task reading its lines.
pub(super) struct BridgeProc {
    child: Child,
    lines: tokio::task::JoinHandle<()>,
}

/// The bridge binary, found like the others.
pub fn bridge_binary() -> Result<PathBuf> {
    Ok(binary("ringswarm-bridge")?)
}

impl Supervisor<'_> {
    /// Whether agent `id` runs on another host (then this launcher does not start it).
    pub(super) fn is_remote(&self, id: u32) -> bool {
        self.remotes.iter().any(|r| r.contains(id))
    }

    /// Starts one hub bridge per remote host (none for a single-host run).
    pub(super) fn spawn_bridges(&mut self) -> Result<()> {
        let bin = bridge_binary()?;
        for r in self.remotes.clone() {
            let b = self.spawn_bridge(&bin, r)?;
            self.bridges.push(b);
        }
        Ok(())
    }

    /// Starts the hub bridge of remote host `r`; its `joined`, `host_lost` and `stopped`
    /// lines are recorded in `r`.
    fn spawn_bridge(&self, bin: &Path, r: crate::hosts::Remote) -> Result<BridgeProc> {
        let ids: Vec<String> = r.ids.clone().map(|i| i.to_string()).collect();
        let mut cmd = Command::new(bin);
        match &r.hub_tls {
            // its bundle (with its server key) on stdin: in no file
            Some(_) => cmd.arg("hub").arg("--credentials").arg("-"),
            None => cmd.arg("hub").arg("--insecure"),
        };
        let mut child = cmd
            .arg("--run")
            .arg(self.ns.run())
            .arg("--agents")
            .arg(self.s.swarm.agents.to_string())
            .arg("--remote")
            .arg(ids.join(","))
            .arg("--listen")
            .arg(&r.listen)
            .arg("--scenario")
            .arg(&self.scenario_file)
            .arg("--host-timeout")
            .arg(r.host_timeout.to_string())
            .env(PARENT_ENV, &self.me)
            .process_group(0)
            .stdin(if r.hub_tls.is_some() {
                Stdio::piped()
            } else {
                Stdio::null()
            })
            .stdout(Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("spawning {}", bin.display()))?;
        if let (Some(text), Some(stdin)) = (&r.hub_tls, child.stdin.take()) {
            // a pipe's buffer (64 kB) holds a bundle (≈ 2 kB): one write, no wait for the
            // reader; then both ends of ours are closed, so the hub reads to EOF
            use std::io::Write;
            use std::os::fd::AsFd;
            let fd = stdin
                .as_fd()
                .try_clone_to_owned()
                .context("the hub bridge's stdin")?;
            drop(stdin);
            std::fs::File::from(fd)
                .write_all(text.as_bytes())
                .context("handing the hub bridge its certificates")?;
        }
        let stdout = child.stdout.take().context("bridge stdout")?;
        let (joined, relay, lost) = (r.joined.clone(), r.relay.clone(), r.lost.clone());
        let listen = r.listen.clone();
        let how = match (&r.credentials, r.link) {
            (Some(c), _) => format!("--credentials {}", c.display()),
            (None, ringswarm_rt::endpoint::LinkKind::Tcp) => "--insecure".to_string(),
            (None, _) => "--tls-ca CA.pem --tls-cert HOST.pem --tls-key HOST.key".to_string(),
        };
        let lines = tokio::spawn(async move {
            let mut lines = BufReader::new(stdout).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                    continue;
                };
                match v["event"].as_str() {
                    Some("listening") => eprintln!(
                        "waiting for agents {}..{} (up to 60 s): on their host run\n  ringswarm host --connect {listen} {how}",
                        r.ids.start,
                        r.ids.end,
                    ),
                    Some("joined") => {
                        let host = v["host"].as_str().unwrap_or("?").to_string();
                        tracing::info!("host {host} joined on {listen} with agents {}", v["agents"]);
                        if let Ok(mut g) = joined.lock() {
                            *g = Some(host);
                        }
                    }
                    Some("host_lost") => {
                        tracing::warn!(
                            "the remote host on {listen} is lost ({}): agents {} are dead to \
                             this run",
                            v["reason"].as_str().unwrap_or("?"),
                            v["agents"]
                        );
                        if let Ok(mut g) = lost.lock() {
                            *g = Some(v);
                        }
                    }
                    Some("stopped") => {
                        if let Ok(mut g) = relay.lock() {
                            *g = Some(v);
                        }
                    }
                    _ => {}
                }
            }
        });
        Ok(BridgeProc { child, lines })
    }

    /// Ends the bridges (each ends by itself after the stop tick; this is for every other
    /// path). They all get the same [`HUB_END`] from now: they end concurrently.
    pub(super) async fn stop_bridges(&mut self) {
        let until = tokio::time::Instant::now() + HUB_END;
        for BridgeProc { mut child, lines } in std::mem::take(&mut self.bridges) {
            if tokio::time::timeout_at(until, child.wait()).await.is_err() {
                let _ = child.start_kill();
                let _ = child.wait().await;
            }
            // its last line (the relay counts) is read before the record is written
            let _ = tokio::time::timeout(GRACE, lines).await;
        }
    }
}

/// `ringswarm host --connect ENDPOINT --credentials FILE [--name NAME]`: joins the run, runs
/// the agents the hub hands out until they end, then removes this host's part of the run.
/// `tls` is where this host's certificates come from (checked here, a usage error naming the
/// flag); a plain `tcp/` endpoint needs `insecure`.
pub fn run_host(
    connect: &str,
    tls: &TlsSource,
    insecure: bool,
    name: Option<&str>,
    out: &Path,
    bins: &Binaries,
) -> Result<()> {
    crate::hosts::check_endpoint(connect)?;
    let usage = |reason: String| ringswarm_proto::scenario::ScenarioError::Invalid {
        key: "--connect".into(),
        reason,
    };
    let kind = ringswarm_rt::endpoint::link_kind(connect)
        .ok_or_else(|| usage(format!("{connect}: not quic/ or tcp/")))?;
    if kind == LinkKind::Tcp && !insecure {
        return Err(usage(format!(
            "{connect}: plain tcp/ authenticates nobody and encrypts nothing; use \
             quic/ADDR:PORT with this host's bundle (--credentials FILE), or give --insecure"
        ))
        .into());
    }
    if let Err(e) = tls.resolve(kind) {
        return Err(ringswarm_proto::scenario::ScenarioError::Invalid {
            key: "--credentials".into(),
            reason: e.to_string(),
        }
        .into());
    }
    let mut flags: Vec<std::ffi::OsString> = Vec::new();
    let mut flag = |f: &str, p: &Option<PathBuf>| {
        if let Some(p) = p {
            flags.push(f.into());
            flags.push(p.into());
        }
    };
    flag("--credentials", &tls.bundle);
    flag("--tls-ca", &tls.ca);
    flag("--tls-cert", &tls.cert);
    flag("--tls-key", &tls.key);
    if insecure {
        flags.push("--insecure".into());
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the supervisor runtime")?;
    rt.block_on(host_async(connect, &flags, name, out, bins))
}

async fn host_async(
    connect: &str,
    tls_flags: &[std::ffi::OsString],
    name: Option<&str>,
    out: &Path,
    bins: &Binaries,
) -> Result<()> {
    let bin = bridge_binary()?;
    let me = std::process::id().to_string();
    let mut cmd = Command::new(&bin);
    cmd.arg("remote").arg("--connect").arg(connect);
    cmd.args(tls_flags);
    if let Some(n) = name {
        cmd.arg("--host").arg(n);
    }
    let mut bridge: Child = cmd
        .env(PARENT_ENV, &me)
        .process_group(0)
        // the agents' exit reports go back through it (see below)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("spawning {}", bin.display()))?;
    let stdout = bridge.stdout.take().context("bridge stdout")?;
    // held here: tokio's `Child::wait` closes a stdin it still holds
    let exits_to_bridge = bridge.stdin.take();
    let mut lines = BufReader::new(stdout).lines();
    let first = tokio::select! {
        l = lines.next_line() => l.context("reading the bridge")?,
        st = bridge.wait() => bail!("the bridge could not join {connect} (status {:?}); see its error above", st.ok().and_then(|s| s.code())),
    };
    let Some(first) = first else {
        let st = bridge.wait().await.ok().and_then(|s| s.code());
        bail!("the bridge could not join {connect} (status {st:?}); see its error above");
    };
    let j = parse_joined(&first)?;
    let s = Scenario::from_toml_str(&j.scenario_toml).context("the run's scenario")?;
    if s.swarm.agents != j.n_agents as usize {
        bail!(
            "the hub says N = {}, its scenario {}",
            j.n_agents,
            s.swarm.agents
        );
    }
    let ns = RunNamespace::new(&j.run).context("run namespace")?;
    ns.claim(std::process::id())
        .context("claiming the run namespace")?;
    tracing::info!("joined run {} with agents {:?}", j.run, j.agents);
    let sv = supervise(&s, &ns, out, bins, &j.agents, &mut bridge).await;
    let end = match sv.bridge_end {
        // it ended during supervision (the run lost, or it failed): nobody to hand them to
        Some(end) => {
            drop(exits_to_bridge);
            end
        }
        None => {
            // the agents' exit reports, one line each, to the bridge, which sends them to the
            // hub (the run's outputs count the remote agents too); then EOF
            if let Some(mut stdin) = exits_to_bridge {
                use tokio::io::AsyncWriteExt;
                let text: String = sv.exits.iter().map(|l| format!("{l}\n")).collect();
                tracing::info!("handing {} exit reports to the bridge", sv.exits.len());
                if let Err(e) = stdin.write_all(text.as_bytes()).await {
                    tracing::warn!("handing the exit reports to the bridge: {e}");
                }
            }
            await_bridge(&mut bridge).await
        }
    };
    if let Err(e) = ns.remove_all() {
        tracing::warn!("removing run {}: {e}", ns.run());
    }
    let host = serde_json::json!({
        "run": j.run,
        "host": crate::hosts::local_host_name(),
        "connect": connect,
        "insecure": insecure_link(connect),
        "agents": j.agents,
    });
    std::fs::write(out.join("host.json"), host.to_string())
        .with_context(|| format!("writing {}", out.join("host.json").display()))?;
    if !end.clean || sv.held > 0 {
        bail!(
            "the bridge {} and no stop tick came: this host lost the run ({} of its {} \
             agents held and stopped by themselves after runtime.coordinator_grace)",
            end.what,
            sv.held,
            j.agents.len()
        )
    }
    sv.result
}

/// Whether `connect` is a plain `tcp/` link (`host.json` says so).
fn insecure_link(connect: &str) -> bool {
    ringswarm_rt::endpoint::link_kind(connect) == Some(LinkKind::Tcp)
}

/// The agents of this host under the local launcher's supervision, until all have ended.
async fn supervise(
    s: &Scenario,
    ns: &RunNamespace,
    out: &Path,
    bins: &Binaries,
    ids: &[u32],
    bridge: &mut Child,
) -> Supervised {
    let failed = |e| Supervised {
        result: Err(e),
        exits: Vec::new(),
        held: 0,
        bridge_end: None,
    };
    let mut progress = |_: ringswarm::report::Progress| {};
    let mut sup = match Supervisor::new(s, ns, out, bins, Vec::new(), &mut progress) {
        Ok(s) => s,
        Err(e) => return failed(e),
    };
    for &id in ids {
        if let Err(e) = sup.spawn_agent(id, Spawn::Launch) {
            return failed(e);
        }
    }
    // set once the bridge ended: this host's agents get until then to stop by themselves
    let mut give_up_at: Option<tokio::time::Instant> = None;
    let mut bridge_end: Option<BridgeEnd> = None;
    let mut interrupts = 0;
    let result = loop {
        if sup.running == 0 {
            break Ok(());
        }
        tokio::select! {
            ev = sup.rx.recv() => match ev {
                Some(Event::Agent { id, pid, status, stats }) => {
                    if status != Some(0) && !sup.killed.contains(&pid) {
                        tracing::warn!("agent {id} exited with status {status:?}");
                        sup.agent_failures.push((id, status));
                    }
                    sup.reaped(id, pid, stats);
                }
                Some(_) => {}
                None => break Ok(()),
            },
            st = bridge.wait(), if bridge_end.is_none() => {
                let end = BridgeEnd::of(st);
                // after the stop tick the agents are ending already; otherwise they have lost
                // their world and hold until runtime.coordinator_grace, then stop (exit 4)
                let wait = if end.clean {
                    GRACE
                } else {
                    tracing::warn!(
                        "the bridge {}: this host lost the run; its agents hold and stop by \
                         themselves within runtime.coordinator_grace = {} s",
                        end.what, s.runtime.coordinator_grace
                    );
                    Duration::from_secs_f64(s.runtime.coordinator_grace) + GRACE
                };
                give_up_at = Some(tokio::time::Instant::now() + wait);
                bridge_end = Some(end);
            }
            _ = async {
                match give_up_at {
                    Some(at) => tokio::time::sleep_until(at).await,
                    None => std::future::pending::<()>().await,
                }
            } => {
                give_up_at = None;
                tracing::warn!("agents still running after the bridge ended: stopping them");
                sup.staged_stop().await;
            }
            _ = tokio::signal::ctrl_c() => {
                interrupts += 1;
                if interrupts == 1 {
                    eprintln!("\nstopping this host's agents (Ctrl-C again to kill)…");
                    sup.staged_stop().await;
                } else {
                    sup.kill_all();
                }
            }
        }
    };
    sup.kill_all();
    sup.reap(Duration::from_secs(2)).await;
    // the bridge is not stopped here: it ends by itself once it sent the agents' exit
    // reports (the caller hands them over, then gives it GRACE and applies the faults rule)
    // exit 4: an agent stopped by itself, no tick having come within runtime.coordinator_grace
    let held = sup
        .agent_failures
        .iter()
        .filter(|(_, st)| *st == Some(4))
        .count();
    Supervised {
        result,
        exits: sup.agent_stats.values().flatten().cloned().collect(),
        held,
        bridge_end,
    }
}

/// What [`supervise`] hands back: its own result, the agents' exit reports (for the bridge
/// to carry to the hub), how many agents held and stopped by themselves (exit 4), and how the
/// bridge ended if it ended during supervision.
struct Supervised {
    result: Result<()>,
    exits: Vec<String>,
    held: usize,
    bridge_end: Option<BridgeEnd>,
}

/// The bridge's end after the exit reports were handed over: GRACE for it to send them and
/// exit, then SIGTERM (and GRACE more, then SIGKILL). Stopped by us counts as clean: the
/// agents' statuses then say whether the run was lost.
async fn await_bridge(bridge: &mut Child) -> BridgeEnd {
    if let Ok(st) = tokio::time::timeout(GRACE, bridge.wait()).await {
        return BridgeEnd::of(st);
    }
    tracing::warn!("the bridge did not end within {GRACE:?} of the exit reports: stopping it");
    if let Some(p) = bridge.id() {
        let _ = kill(Pid::from_raw(p as i32), Signal::SIGTERM);
    }
    if tokio::time::timeout(GRACE, bridge.wait()).await.is_err() {
        let _ = bridge.start_kill();
        let _ = bridge.wait().await;
    }
    BridgeEnd {
        clean: true,
        what: "was stopped".into(),
    }
}

/// How the remote bridge ended: cleanly (exit 0, after the stop tick) or not, and in words.
struct BridgeEnd {
    clean: bool,
    what: String,
}

impl BridgeEnd {
    fn of(st: std::io::Result<std::process::ExitStatus>) -> Self {
        use std::os::unix::process::ExitStatusExt;
        match st {
            Ok(s) if s.success() => Self {
                clean: true,
                what: "exited 0".into(),
            },
            Ok(s) => Self {
                clean: false,
                what: match (s.code(), s.signal()) {
                    (Some(c), _) => format!("exited with status {c} (see its error above)"),
                    (None, Some(sig)) => format!("was killed by signal {sig}"),
                    _ => format!("ended ({s})"),
                },
            },
            Err(e) => Self {
                clean: false,
                what: format!("could not be waited for ({e})"),
            },
        }
    }
}
