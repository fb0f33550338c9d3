//! Fault injection: which scenario times the coordinator stops at, and the signals sent there
//! (ARCHITECTURE.md, "Faults and recovery"). The coordinator's own outage and stop are timed by the wall clock.
use super::{Spawn, Supervisor};
use anyhow::Result;
use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;
use ringswarm::fault::Step;
use std::time::{Duration, Instant};
use tokio::io::AsyncWriteExt;

impl Supervisor<'_> {
    /// Scenario times at which the coordinator must stop for the launcher: every planned step
    /// the coordinator can time (its own outage is timed by the wall clock) and the late join.
    pub(super) fn marks(&self, after: f64) -> Vec<f64> {
        let mut m: Vec<f64> = self
            .plan
            .iter()
            .filter(|p| !matches!(p.step, Step::SpawnCoordinator | Step::ContCoordinator))
            .map(|p| p.t)
            .collect();
        if self.s.swarm.late_join > 0 {
            m.push(self.s.swarm.late_join_at);
        }
        m.retain(|&t| t >= after);
        m.sort_by(f64::total_cmp);
        m.dedup();
        m
    }

    pub(super) async fn go_ahead(&mut self) {
        if let Some(stdin) = self.coordinator.as_mut().and_then(|c| c.stdin.as_mut()) {
            if stdin.write_all(b"go\n").await.is_err() || stdin.flush().await.is_err() {
                tracing::debug!("coordinator stdin closed");
            }
        }
    }

    /// Applies every planned step due at scenario time `t` (a mark).
    pub(super) async fn apply_due(&mut self, t: f64) -> Result<()> {
        for i in 0..self.plan.len() {
            let p = self.plan[i];
            if self.done[i] || p.t > t + 1e-9 {
                continue;
            }
            if matches!(p.step, Step::SpawnCoordinator | Step::ContCoordinator) {
                continue; // timed by the wall clock once its kill/stop happened
            }
            self.apply(i).await?;
        }
        if self.s.swarm.late_join > 0 && !self.late_spawned && t + 1e-9 >= self.s.swarm.late_join_at
        {
            self.late_spawned = true;
            let n = self.s.swarm.agents as u32;
            for id in n - self.s.swarm.late_join as u32..n {
                self.spawn_agent(id, Spawn::Late)?;
            }
            tracing::info!("late join: {} agents at t={t:.3}", self.s.swarm.late_join);
        }
        Ok(())
    }

    /// The wall-clock duration of `dt_scenario` scenario time at the world's nominal pace.
    pub(super) fn wall_of(&self, dt_scenario: f64) -> Duration {
        let pace = self.s.plant.dt * self.s.runtime.rate_hz;
        Duration::from_secs_f64((dt_scenario / pace).clamp(0.0, 3600.0))
    }

    /// The coordinator-side partner of plan step `i` (its respawn or SIGCONT), if any.
    pub(super) fn partner(&self, i: usize, step: Step) -> Option<usize> {
        let f = self.plan[i].fault;
        self.plan
            .iter()
            .enumerate()
            .find(|(j, p)| *j != i && p.fault == f && p.step == step && !self.done[*j])
            .map(|(j, _)| j)
    }

    pub(super) async fn apply(&mut self, i: usize) -> Result<()> {
        let p = self.plan[i];
        self.done[i] = true;
        match p.step {
            Step::KillAgent(id) => {
                if let Some(&pid) = self.agents.get(&id) {
                    self.killed.insert(pid);
                    let _ = killpg(Pid::from_raw(pid as i32), Signal::SIGKILL);
                    self.stopped.remove(&id);
                }
            }
            Step::StopAgent(id) => {
                if let Some(&pid) = self.agents.get(&id) {
                    let _ = killpg(Pid::from_raw(pid as i32), Signal::SIGSTOP);
                    self.stopped.insert(id);
                }
            }
            Step::ContAgent(id) => {
                if let Some(&pid) = self.agents.get(&id) {
                    let _ = killpg(Pid::from_raw(pid as i32), Signal::SIGCONT);
                    self.stopped.remove(&id);
                }
            }
            Step::SpawnAgent(id) => self.spawn_agent(id, Spawn::Restart)?,
            Step::KillCoordinator => {
                if let Some(c) = &self.coordinator {
                    self.killed.insert(c.pid);
                }
                self.signal_coordinator(Signal::SIGKILL);
                if let Some(j) = self.partner(i, Step::SpawnCoordinator) {
                    let when = Instant::now() + self.wall_of(self.plan[j].t - p.t);
                    self.timers.push((when, j));
                }
            }
            Step::StopCoordinator => {
                self.signal_coordinator(Signal::SIGSTOP);
                self.coordinator_stopped = true;
                if let Some(j) = self.partner(i, Step::ContCoordinator) {
                    let when = Instant::now() + self.wall_of(self.plan[j].t - p.t);
                    self.timers.push((when, j));
                }
            }
            Step::ContCoordinator => {
                self.signal_coordinator(Signal::SIGCONT);
                self.coordinator_stopped = false;
            }
            Step::SpawnCoordinator => {
                if self.coordinator.is_some() {
                    // the old incarnation has not been reaped yet: retry shortly
                    self.done[i] = false;
                    self.timers
                        .push((Instant::now() + Duration::from_millis(20), i));
                    return Ok(());
                }
                self.epoch += 1;
                self.spawn_coordinator(true)?;
            }
        }
        self.log.applied(p);
        Ok(())
    }

    /// Whether a respawn of the coordinator is still to come.
    pub(super) fn respawn_pending(&self) -> bool {
        self.timers
            .iter()
            .any(|&(_, j)| self.plan[j].step == Step::SpawnCoordinator)
    }
}
