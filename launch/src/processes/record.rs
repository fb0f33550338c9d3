//! The run's record: from the coordinator's final report, or from what was measured when it
//! never came.
use super::{Ended, Supervisor};
use ringswarm::engine::{density_of, finish};
use ringswarm::fault::FaultSpec;
use ringswarm::report::{Percentiles, RunRecord, TickBreakdown};
use ringswarm_agent::report::{AgentTiming, ExitReport};
use ringswarm_coordinator::report::CoordinatorTiming;
use ringswarm_coordinator::report::Report;
use ringswarm_proto::scenario::SyncMode;
use ringswarm_rt::stats::{DurationHist, Summary as StatSummary};

impl Supervisor<'_> {
    /// The run's record: from the coordinator's final report, or — when it never came (the
    /// coordinator was lost) — from the monitor series and the agents' own last words.
    pub(super) fn record(&mut self, ended: Ended, specs: &[FaultSpec]) -> RunRecord {
        let s = self.s;
        let lines: Vec<ExitReport> = self
            .agent_stats
            .values()
            .flatten()
            .filter_map(|l| parse_exit(l))
            .collect();
        // several hosts: the remote agents' exit reports, carried back by the bridges, count in
        // every total; their latencies are pooled apart (the bridge's cost)
        let n_local = lines.len();
        let remote_lines: Vec<ExitReport> =
            self.remotes.iter().flat_map(|r| r.exit_reports()).collect();
        let mut lines = lines;
        lines.extend(remote_lines);
        let mut remote_latencies = Vec::new();
        let (mut ticks_sum, mut entries, mut neighbours) = (0u64, 0u64, 0u64);
        let (mut steps_means, mut steps_max, mut latencies) = (Vec::new(), 0u64, Vec::new());
        let mut ages = Vec::new();
        for (i, v) in lines.iter().enumerate() {
            ticks_sum += v.ticks;
            entries += v.entries_read;
            neighbours += v.neighbours;
            if v.steps_per_world_tick_mean > 0.0 {
                steps_means.push(v.steps_per_world_tick_mean);
            }
            steps_max = steps_max.max(v.steps_per_world_tick_max);
            ages.extend(v.data_age_ticks.iter().map(|&t| t as f64));
            if i < n_local {
                latencies.extend_from_slice(&v.latency_us);
            } else {
                remote_latencies.extend_from_slice(&v.latency_us);
            }
        }
        let per = |v: u64| {
            if ticks_sum > 0 {
                v as f64 / ticks_sum as f64
            } else {
                0.0
            }
        };
        let wall = self.started.elapsed().as_secs_f64();
        // free mode: the world's achieved rate over its tick loop
        let world_loop = match &ended.final_report {
            Some(Report::Final {
                ticks,
                wall_s,
                late_ticks,
                ..
            }) => Some((*ticks, *wall_s, *late_ticks)),
            _ => None,
        };
        let (mut rec, complete, stale, mass_err_max, coord_timing) = match ended.final_report {
            Some(Report::Final {
                complete,
                ticks,
                wall_s: loop_s,
                tick_ms_p50,
                tick_ms_p99,
                tick_ms_max,
                mass_err_max,
                stale,
                final_positions,
                rho,
                rho_d,
                timing,
                ..
            }) => (
                finish(
                    s,
                    "processes",
                    std::mem::take(&mut self.series),
                    final_positions,
                    ticks,
                    wall,
                    Percentiles {
                        p50: tick_ms_p50,
                        p99: tick_ms_p99,
                        max: tick_ms_max,
                    },
                    (per(entries), per(neighbours)),
                    rho,
                    rho_d,
                ),
                complete,
                stale,
                mass_err_max,
                timing.map(|t| (t, loop_s)),
            ),
            _ => {
                // the newest line of each agent that said where it is
                let mut positions: Vec<(u32, f64)> = self
                    .agent_stats
                    .iter()
                    .filter_map(|(&id, ls)| Some((id, parse_exit(ls.last()?)?.x?)))
                    .collect();
                positions.sort_by_key(|p| p.0);
                let (rho, rho_d) = density_of(s, &positions, self.last_tick);
                (
                    finish(
                        s,
                        "processes",
                        std::mem::take(&mut self.series),
                        positions,
                        self.last_tick,
                        wall,
                        Percentiles::default(),
                        (per(entries), per(neighbours)),
                        rho,
                        rho_d,
                    ),
                    false,
                    0,
                    0,
                    None,
                )
            }
        };
        rec.frames = std::mem::take(&mut self.frames);
        rec.summary.complete = complete;
        if ended.failed {
            rec.error = ended.note.clone();
        }
        rec.summary.note = ended.note;
        rec.summary.run_id = self.ns.run().to_string();
        rec.summary.startup_s = self.startup_s;
        rec.summary.world_sched = self.world_sched.clone();
        rec.summary.shutdown_s = self.final_at.map_or(0.0, |t| t.elapsed().as_secs_f64());
        rec.summary.stale_agent_ticks = stale;
        rec.summary.resources = self.resources;
        rec.summary.fields_rejected = lines.iter().map(|v| v.fields_rejected).sum();
        rec.summary.params_rejected = lines.iter().map(|v| v.params_rejected).sum();
        rec.summary.entries_rejected = lines.iter().map(|v| v.entries_rejected).sum();
        rec.summary.fields_behind = lines.iter().map(|v| v.fields_behind).sum();
        rec.summary.sectors_missing = lines.iter().map(|v| v.sectors_missing).sum();
        rec.summary.agents_shared_tables = lines.iter().filter(|v| v.tables_shared).count() as u64;
        ringswarm::engine::set_actuation(
            &mut rec.summary,
            lines
                .iter()
                .map(|v| ringswarm_agent::plant::Actuation {
                    steps: v.body_steps,
                    saturated: v.saturated_steps,
                    max_command: v.max_command,
                })
                .fold(Default::default(), ringswarm_agent::plant::Actuation::merge),
        );
        if let Some((c, loop_s)) = coord_timing {
            rec.summary.timing = Some(breakdown(&c, loop_s, &lines, rec.summary.ticks));
        }
        if s.runtime.sync == SyncMode::Free {
            rec.summary.free = Some(ringswarm::report::FreeStats {
                steps_per_world_tick_mean: steps_means.iter().sum::<f64>()
                    / steps_means.len().max(1) as f64,
                steps_per_world_tick_max: steps_max,
                data_age_ticks: ringswarm::report::LatencyTail::of(&ages).map_or_else(
                    Percentiles::default,
                    |t| Percentiles {
                        p50: t.p50,
                        p99: t.p99,
                        max: t.max,
                    },
                ),
                latency_us: {
                    let mut h = DurationHist::new();
                    latencies.iter().for_each(|&us| h.record_us(us));
                    Percentiles::us(&h)
                },
                held_steps: lines.iter().map(|v| v.held).sum(),
                rate_hz: s.runtime.rate_hz,
                world_rate_hz: world_loop
                    .filter(|w| w.1 > 0.0)
                    .map(|(ticks, loop_s, _)| ticks as f64 / loop_s),
                world_late_ticks: world_loop.map(|w| w.2),
                agent_rate_hz: world_loop.filter(|w| w.1 > 0.0).map(|(_, loop_s, _)| {
                    crate::bench::median(lines.iter().map(|v| v.ticks as f64 / loop_s).collect())
                }),
                latency_us_local: (!self.remotes.is_empty())
                    .then(|| ringswarm::report::LatencyTail::of(&latencies))
                    .flatten(),
                latency_us_remote: (!self.remotes.is_empty())
                    .then(|| ringswarm::report::LatencyTail::of(&remote_latencies))
                    .flatten(),
            });
        }
        if !self.remotes.is_empty() {
            let r = &lines[n_local..];
            rec.summary.remote_agents = Some(ringswarm::report::RemoteAgents {
                reported: r.len() as u64,
                steps: r.iter().map(|v| v.ticks).sum(),
                fields_rejected: r.iter().map(|v| v.fields_rejected).sum(),
                params_rejected: r.iter().map(|v| v.params_rejected).sum(),
                entries_rejected: r.iter().map(|v| v.entries_rejected).sum(),
                sectors_missing: r.iter().map(|v| v.sectors_missing).sum(),
                held_steps: r.iter().map(|v| v.held).sum(),
                hosts: self.remotes.iter().map(remote_host).collect(),
            });
        }
        rec.summary.mass_coord_error_max = rec.summary.mass_coord_error_max.max(mass_err_max);
        let effects = self.log.effects(specs, &rec.timeseries);
        rec.summary.faults = specs
            .iter()
            .zip(effects)
            .map(|(f, (applied_at, effect))| ringswarm::report::FaultRecord {
                spec: f.text.clone(),
                applied_at,
                effect,
            })
            .collect();
        if !self.agent_failures.is_empty() {
            tracing::warn!(
                "agents that did not exit cleanly: {:?}",
                self.agent_failures
            );
        }
        tracing::info!("start-up {:.2} s", self.startup_s);
        rec
    }
}

/// One remote host as `summary.json`'s `remote_agents.hosts` lists it.
fn remote_host(r: &crate::hosts::Remote) -> ringswarm::report::RemoteHost {
    ringswarm::report::RemoteHost {
        host: r.joined_host(),
        endpoint: r.listen.clone(),
        agents: r.ids.clone().collect(),
        status: r.status(),
        reported: r.exit_reports().len() as u64,
    }
}

impl Supervisor<'_> {
    /// A [`Report::Positions`](ringswarm_coordinator::report::Report::Positions) line: the
    /// frame at `t`, agent i's position at `xs[i]` (NaN for an agent not live then).
    pub(super) fn positions(&mut self, t: f64, xs: &[(u32, f64)]) {
        self.frames
            .push(ringswarm::plot::spacetime::Frame::from_ids(
                t,
                self.s.swarm.agents,
                xs,
            ));
    }
}

/// An agent's exit line ([`ExitReport`], its only stdout line; logs go to stderr). One that
/// does not parse is ignored, and logged at debug level.
fn parse_exit(line: &str) -> Option<ExitReport> {
    match serde_json::from_str(line) {
        Ok(r) => Some(r),
        Err(e) => {
            tracing::debug!("agent line not understood ({e}): {line}");
            None
        }
    }
}

/// The tick breakdown from the coordinator's timing and each agent's.
fn breakdown(
    c: &CoordinatorTiming,
    loop_s: f64,
    lines: &[ExitReport],
    ticks: u64,
) -> TickBreakdown {
    let agents: Vec<AgentTiming> = lines.iter().filter_map(|l| l.timing).collect();
    let pool = |f: &dyn Fn(&AgentTiming) -> StatSummary| {
        let all: Vec<StatSummary> = agents.iter().map(f).collect();
        StatSummary {
            p50_us: crate::bench::median(all.iter().map(|s| s.p50_us).collect()),
            p99_us: crate::bench::median(all.iter().map(|s| s.p99_us).collect()),
            max_us: all.iter().map(|s| s.max_us).fold(0.0, f64::max),
            count: all.len() as u64,
        }
    };
    let agents_cpu_s: f64 = agents.iter().map(|a| a.cpu_s).sum();
    let agent_ticks = (agents.len() as u64 * ticks).max(1) as f64;
    TickBreakdown {
        coordinator_prepare: c.prepare,
        coordinator_publish: c.publish,
        coordinator_collect: c.collect,
        agent_wake: pool(&|a| a.wake),
        agent_work: pool(&|a| a.work),
        agent_publish: pool(&|a| a.publish),
        agent_answer: pool(&|a| a.answer),
        tick_loop_s: loop_s,
        coordinator_cpu_s: c.cpu_s,
        agents_cpu_s,
        cpu_us_per_agent_tick: (c.cpu_s + agents_cpu_s) * 1e6 / agent_ticks,
    }
}
