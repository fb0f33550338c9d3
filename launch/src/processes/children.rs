//! Spawning, signalling and reaping the children (each the leader of its own process group).
use super::{CoordinatorProc, Event, Spawn, Supervisor, GRACE};
use anyhow::{Context, Result};
use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;
use ringswarm_proto::scenario::SyncMode;
use ringswarm_rt::guard::PARENT_ENV;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::Command;

impl Supervisor<'_> {
    pub(super) fn spawn_coordinator(&mut self, resume: bool) -> Result<()> {
        let after = if resume {
            self.last_tick as f64 * self.s.plant.dt
        } else {
            0.0
        };
        let marks: Vec<String> = self.marks(after).iter().map(|t| format!("{t}")).collect();
        let mut cmd = Command::new(&self.bins.coordinator);
        cmd.arg("--run")
            .arg(self.ns.run())
            .arg("--scenario")
            .arg(&self.scenario_file)
            .arg("--out")
            .arg(self.scenario_file.parent().unwrap_or(Path::new(".")))
            .arg("--epoch")
            .arg(self.epoch.to_string());
        if !marks.is_empty() {
            cmd.arg("--marks").arg(marks.join(","));
        }
        if resume {
            cmd.arg("--resume")
                .arg("--startup-timeout")
                .arg(format!("{}", self.s.runtime.coordinator_grace.min(10.0)));
        }
        let mut child = cmd
            .env(PARENT_ENV, &self.me)
            .process_group(0)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("spawning {}", self.bins.coordinator.display()))?;
        let pid = child.id().context("coordinator pid")?;
        let stdout = child.stdout.take().context("coordinator stdout")?;
        let stdin = child.stdin.take();
        let epoch = self.epoch;
        let tx = self.tx.clone();
        tokio::spawn(async move {
            let mut lines = BufReader::new(stdout).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                if tx.send(Event::Line { epoch, line }).is_err() {
                    break;
                }
            }
            let status = child.wait().await.ok().and_then(|st| st.code());
            let _ = tx.send(Event::CoordinatorExit { epoch, status });
        });
        self.coordinator = Some(CoordinatorProc { pid, epoch, stdin });
        Ok(())
    }

    /// Spawns agent `id`: at its launch slot, as a late joiner (`--join --x0`), or restarted
    /// (`--join`, position from the world).
    pub(super) fn spawn_agent(&mut self, id: u32, how: Spawn) -> Result<()> {
        let (xs, ranks) = &self.layout;
        let i = id as usize;
        let mut cmd = Command::new(&self.bins.agent);
        cmd.arg("--id")
            .arg(id.to_string())
            .arg("--run")
            .arg(self.ns.run())
            .arg("--agents")
            .arg(self.s.swarm.agents.to_string())
            .arg("--transport")
            .arg(self.s.runtime.transport.as_str());
        match how {
            Spawn::Launch => {
                cmd.arg("--x0")
                    .arg(format!("{:e}", xs[i]))
                    .arg("--rank")
                    .arg(ranks[i].to_string());
            }
            Spawn::Late => {
                cmd.arg("--join").arg("--x0").arg(format!("{:e}", xs[i]));
            }
            Spawn::Restart => {
                cmd.arg("--join");
            }
        }
        if self.s.runtime.agent_nice > 0 {
            cmd.arg("--nice").arg(self.s.runtime.agent_nice.to_string());
        }
        if let Some(t) = &self.tables {
            cmd.arg("--tables-fd").arg(t.fd().to_string());
        }
        if self.s.runtime.sync == SyncMode::Free {
            cmd.arg("--free-rate")
                .arg(self.s.runtime.rate_hz.to_string());
        }
        let mut child = cmd
            .env(PARENT_ENV, &self.me)
            .process_group(0)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("spawning agent {id} ({})", self.bins.agent.display()))?;
        let pid = child.id().context("agent pid")?;
        self.agents.insert(id, pid);
        self.running += 1;
        let tx = self.tx.clone();
        tokio::spawn(async move {
            let mut stats = None;
            if let Some(so) = child.stdout.take() {
                let mut lines = BufReader::new(so).lines();
                while let Ok(Some(l)) = lines.next_line().await {
                    stats = Some(l);
                }
            }
            let status = child.wait().await.ok().and_then(|st| st.code());
            let _ = tx.send(Event::Agent {
                id,
                pid,
                status,
                stats,
            });
        });
        Ok(())
    }

    pub(super) fn signal_coordinator(&self, sig: Signal) {
        if let Some(c) = &self.coordinator {
            let _ = killpg(Pid::from_raw(c.pid as i32), sig);
        }
    }

    pub(super) fn signal_agents(&self, sig: Signal) {
        for &pid in self.agents.values() {
            let _ = killpg(Pid::from_raw(pid as i32), sig);
        }
    }

    pub(super) fn signal_all(&self, sig: Signal) {
        self.signal_coordinator(sig);
        self.signal_agents(sig);
    }

    /// Agent process `pid` (id `id`) exited, saying `stats` last.
    pub(super) fn reaped(&mut self, id: u32, pid: u32, stats: Option<String>) {
        self.running = self.running.saturating_sub(1);
        if self.agents.get(&id) == Some(&pid) {
            self.agents.remove(&id);
        }
        if let Some(l) = stats {
            self.agent_stats.entry(id).or_default().push(l);
        }
    }

    /// Waits (up to `limit`) until every child was reaped; keeps their last lines.
    pub(super) async fn reap(&mut self, limit: Duration) {
        let until = Instant::now() + limit;
        while (self.running > 0 || self.coordinator.is_some()) && Instant::now() < until {
            match tokio::time::timeout_at(until.into(), self.rx.recv()).await {
                Ok(Some(Event::Agent { id, pid, stats, .. })) => self.reaped(id, pid, stats),
                Ok(Some(Event::CoordinatorExit { .. })) => self.coordinator = None,
                Ok(Some(Event::Line { .. })) => {}
                _ => break,
            }
        }
    }

    /// Last resort, on every exit path: SIGKILL to every child not reaped yet (reaped ones
    /// are forgotten, so a recycled pid is never hit).
    pub(super) fn kill_all(&mut self) {
        self.signal_all(Signal::SIGKILL);
    }

    /// Staged stop: whoever is still here gets SIGTERM, then SIGKILL; their last lines are
    /// kept.
    pub(super) async fn staged_stop(&mut self) {
        self.signal_all(Signal::SIGCONT);
        self.signal_all(Signal::SIGTERM);
        self.reap(GRACE).await;
        self.signal_all(Signal::SIGKILL);
        self.reap(Duration::from_millis(500)).await;
    }

    /// The coordinator's descriptors and memory grow after the first ticks (lazy connections):
    /// keep their maximum over the run, sampled every 1 time unit.
    pub(super) fn sample_peak(&mut self) {
        let (Some(r), Some(c)) = (self.resources.as_mut(), self.coordinator.as_ref()) else {
            return;
        };
        let (fds, rss) = ringswarm_rt::guard::resources(c.pid);
        r.coordinator_fds = r.coordinator_fds.max(fds);
        r.coordinator_rss_kb = r.coordinator_rss_kb.max(rss);
    }

    pub(super) fn sample_resources(&mut self) {
        use ringswarm_rt::guard::resources;
        let c = self
            .coordinator
            .as_ref()
            .map(|c| resources(c.pid))
            .unwrap_or_default();
        let a = self
            .agents
            .values()
            .next()
            .map(|&p| resources(p))
            .unwrap_or_default();
        let total = self.agents.values().map(|&p| resources(p).1).sum();
        self.resources = Some(ringswarm::report::Resources {
            coordinator_fds: c.0,
            coordinator_rss_kb: c.1,
            agent_fds: a.0,
            agent_rss_kb: a.1,
            agents_rss_kb_total: total,
        });
    }
}
