//! The supervision loop: the coordinator's reports, children's exits, fault timers, Ctrl-C.
use super::{Ended, Event, Spawn, Supervisor, GRACE};
use anyhow::{bail, Result};
use nix::sys::signal::Signal;
use ringswarm::effects::Noticed;
use ringswarm::report::Progress;
use ringswarm_coordinator::coordinator::Observation;
use ringswarm_coordinator::report::{AgentEvent, Report};
use std::time::{Duration, Instant};

impl Supervisor<'_> {
    pub(super) async fn run(&mut self) -> Result<Ended> {
        self.spawn_coordinator(false)?;
        let mut final_report: Option<Report> = None;
        let mut note = None;
        let mut failed = false;
        let mut agents_started = false;
        let mut interrupts = 0;
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        // set when the coordinator is gone for good: agents stop by themselves within their
        // grace; after that (and ours) they are stopped
        let mut lost_at: Option<Instant> = None;
        loop {
            let coordinator_gone = self.coordinator.is_none() && !self.respawn_pending();
            if coordinator_gone && self.running == 0 {
                break;
            }
            let next_timer = self.timers.iter().map(|&(w, _)| w).min();
            let agent_grace = Duration::from_secs_f64(self.s.runtime.coordinator_grace) + GRACE;
            tokio::select! {
                ev = self.rx.recv() => {
                    let Some(ev) = ev else { break };
                    match ev {
                        Event::Line { epoch, line } => {
                            if epoch != self.epoch { continue; }
                            match serde_json::from_str::<Report>(&line) {
                                Ok(Report::Ready { sched, .. }) if !agents_started => {
                                    agents_started = true;
                                    self.world_sched = Some(sched);
                                    self.spawn_bridges()?;
                                    let n = self.s.swarm.agents - self.s.swarm.late_join;
                                    for id in 0..n as u32 {
                                        if !self.is_remote(id) {
                                            self.spawn_agent(id, Spawn::Launch)?;
                                        }
                                    }
                                }
                                Ok(Report::Started { startup_s }) if !self.run_started => {
                                    self.run_started = true;
                                    self.startup_s = startup_s;
                                    self.sample_resources();
                                }
                                Ok(Report::Obs { tick, t, kl, min_gap, mass_err, mass_err_window, n_live, l2, w1 }) => {
                                    self.last_tick = self.last_tick.max(tick);
                                    (self.progress)(Progress { t, t_final: self.s.plant.t_final, kl, n_live });
                                    self.series.push(Observation { tick, t, kl, min_gap, mass_err, mass_err_window, n_live, l2, w1 });
                                    if self.series.len().is_multiple_of(10) {
                                        self.sample_peak();
                                    }
                                }
                                Ok(Report::Positions { t, xs, .. }) => self.positions(t, &xs),
                                Ok(Report::Mark { tick, t }) => {
                                    self.last_tick = self.last_tick.max(tick);
                                    self.apply_due(t).await?;
                                    self.go_ahead().await;
                                }
                                Ok(Report::Agents { event, ids, t, n_live, .. }) => {
                                    if matches!(event, AgentEvent::Joined | AgentEvent::Rejoined) {
                                        tracing::info!("coordinator: agents {ids:?} {event:?} at t={t:.3}, {n_live} live");
                                    } else {
                                        tracing::warn!("coordinator: agents {ids:?} {event:?} at t={t:.3}, {n_live} live");
                                    }
                                    self.log.noticed(Noticed { event, ids, t, n_live, at: Instant::now() });
                                }
                                Ok(Report::Resumed { tick, t, agents }) => {
                                    tracing::info!("coordinator {} resumed at t={t:.3} from {agents} agents", self.epoch);
                                    self.last_tick = self.last_tick.max(tick);
                                    self.log.resumed(t);
                                }
                                Ok(f @ Report::Final { .. }) => {
                                    self.final_at = Some(Instant::now());
                                    final_report = Some(f);
                                    // stopped agents must run to see the stop tick
                                    self.signal_agents(Signal::SIGCONT);
                                    self.stopped.clear();
                                }
                                Ok(_) => {}
                                Err(_) => tracing::debug!("coordinator: {line}"),
                            }
                        }
                        Event::CoordinatorExit { epoch, status } => {
                            if self.coordinator.as_ref().is_some_and(|c| c.epoch == epoch) {
                                let pid = self.coordinator.as_ref().map(|c| c.pid);
                                self.coordinator = None;
                                if final_report.is_none() && !self.respawn_pending() {
                                    let on_purpose = pid.is_some_and(|p| self.killed.contains(&p));
                                    failed |= !on_purpose && interrupts == 0;
                                    let why = if on_purpose { "killed by a fault" } else { "exited" };
                                    note = Some(format!(
                                        "the coordinator {why} (status {status:?}) at tick {} without a final report; agents held and stopped by themselves",
                                        self.last_tick
                                    ));
                                    if !self.run_started {
                                        self.signal_all(Signal::SIGTERM);
                                        bail!("the coordinator exited ({status:?}) before the run started; see its stderr above");
                                    }
                                    lost_at = Some(Instant::now());
                                    // a stopped agent cannot notice anything
                                    self.signal_agents(Signal::SIGCONT);
                                }
                            }
                        }
                        Event::Agent { id, pid, status, stats } => {
                            self.reaped(id, pid, stats);
                            // exit 4: the agent stopped by itself after losing the coordinator
                            let expected = self.killed.contains(&pid)
                                || (status == Some(4) && lost_at.is_some());
                            if status != Some(0) && !expected {
                                self.agent_failures.push((id, status));
                                if !self.run_started {
                                    // a missing or crashed agent before the start: no point waiting
                                    self.signal_all(Signal::SIGTERM);
                                    tokio::time::sleep(Duration::from_millis(200)).await;
                                    bail!("agent {id} exited with status {status:?} before the run started; see its stderr above");
                                }
                            }
                        }
                    }
                }
                _ = async {
                    match next_timer {
                        Some(w) => tokio::time::sleep_until(w.into()).await,
                        None => std::future::pending::<()>().await,
                    }
                } => {
                    let now = Instant::now();
                    let due: Vec<usize> = self.timers.iter().filter(|&&(w, _)| w <= now).map(|&(_, j)| j).collect();
                    self.timers.retain(|&(w, _)| w > now);
                    for j in due {
                        self.apply(j).await?;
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
                        // no more faults; a stopped process must run to stop
                        self.timers.clear();
                        self.signal_all(Signal::SIGCONT);
                        if self.coordinator.is_some() {
                            note.get_or_insert_with(|| format!(
                                "interrupted (Ctrl-C or SIGTERM) at tick {} of {}",
                                self.last_tick,
                                (self.s.plant.t_final / self.s.plant.dt).round() as u64
                            ));
                            self.signal_coordinator(Signal::SIGINT);
                        } else {
                            note.get_or_insert_with(|| "interrupted while the coordinator was down".into());
                            self.signal_agents(Signal::SIGTERM);
                        }
                    } else {
                        self.signal_all(Signal::SIGKILL);
                    }
                }
                _ = tokio::time::sleep(GRACE), if final_report.is_some() && self.coordinator.is_none() => {
                    self.staged_stop().await;
                    break;
                }
                _ = async {
                    match lost_at {
                        Some(at) => tokio::time::sleep_until((at + agent_grace).into()).await,
                        None => std::future::pending::<()>().await,
                    }
                } => {
                    tracing::warn!("agents still running {agent_grace:?} after the coordinator was lost; stopping them");
                    self.staged_stop().await;
                    break;
                }
            }
        }
        Ok(Ended {
            final_report,
            note,
            failed,
        })
    }
}
