//! The coordinator's own recording of a run, streamed into the run directory as the run goes,
//! so that nothing measured depends on the launcher staying alive.
//!
//! Every [`Report`] line the coordinator sends the launcher is also appended to
//! `coordinator.jsonl`; each monitor sample becomes a row of `timeseries.csv` and
//! `positions.csv` at once (line-buffered: a SIGKILL loses at most the line being written).
//! The launcher rewrites both CSV files from the same rows when the run ends ([`timeseries_row`],
//! [`positions_row`] are the one definition of their format). A coordinator that outlives its
//! launcher also writes `summary.json` ([`Recording::write_orphan_summary`]): the fields of the
//! launcher's summary it knows, `complete: false` and a note.
use crate::coordinator::Observation;
use crate::report::Report;
use ringswarm_proto::scenario::Scenario;
use std::fs::{File, OpenOptions};
use std::io::{self, LineWriter, Write};
use std::path::{Path, PathBuf};

/// The header of `timeseries.csv`.
pub const TIMESERIES_HEADER: &str =
    "tick,t,kl,min_gap,mass_coord_error,agents_live,mass_coord_error_window,l2,w1";

/// One row of `timeseries.csv` (no newline).
pub fn timeseries_row(o: &Observation) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{}",
        o.tick, o.t, o.kl, o.min_gap, o.mass_err, o.n_live, o.mass_err_window, o.l2, o.w1
    )
}

/// The header of `positions.csv` for `n` agents.
pub fn positions_header(n: usize) -> String {
    let head: Vec<String> = (0..n).map(|i| format!("x_{i}")).collect();
    format!("tick,t,{}", head.join(","))
}

/// One row of `positions.csv` (no newline): every agent's x by id, an empty cell for an agent
/// that was not live (NaN), at full precision.
pub fn positions_row(tick: u64, t: f64, xs: &[f64]) -> String {
    let cells: Vec<String> = xs
        .iter()
        .map(|x| {
            if x.is_finite() {
                x.to_string()
            } else {
                String::new()
            }
        })
        .collect();
    format!("{tick},{t},{}", cells.join(","))
}

/// The streams of one coordinator into its run directory.
#[derive(Debug)]
pub struct Recording {
    dir: PathBuf,
    n: usize,
    lines: LineWriter<File>,
    timeseries: LineWriter<File>,
    positions: LineWriter<File>,
    kl: Vec<[f64; 2]>,
    last_obs: Option<Observation>,
    min_gap: f64,
    last_final: Option<Report>,
    started: std::time::Instant,
}

fn open(path: &Path, append: bool) -> io::Result<(LineWriter<File>, bool)> {
    let f = OpenOptions::new()
        .create(true)
        .append(append)
        .write(true)
        .truncate(!append)
        .open(path)
        .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
    let empty = f.metadata().map(|m| m.len() == 0).unwrap_or(true);
    Ok((LineWriter::new(f), empty))
}

impl Recording {
    /// Starts the streams in `dir` for `n` agents; `resume` (a restarted coordinator) appends
    /// to what its predecessor wrote.
    pub fn create(dir: &Path, n: usize, resume: bool) -> io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let (lines, _) = open(&dir.join("coordinator.jsonl"), resume)?;
        let (mut timeseries, empty) = open(&dir.join("timeseries.csv"), resume)?;
        if empty {
            writeln!(timeseries, "{TIMESERIES_HEADER}")?;
        }
        let (mut positions, empty) = open(&dir.join("positions.csv"), resume)?;
        if empty {
            writeln!(positions, "{}", positions_header(n))?;
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            n,
            lines,
            timeseries,
            positions,
            kl: Vec::new(),
            last_obs: None,
            min_gap: f64::INFINITY,
            last_final: None,
            started: std::time::Instant::now(),
        })
    }

    /// Appends `r` (whose JSON line is `line`) to the streams.
    pub fn record(&mut self, r: &Report, line: &str) -> io::Result<()> {
        writeln!(self.lines, "{line}")?;
        match r {
            &Report::Obs {
                tick,
                t,
                kl,
                min_gap,
                mass_err,
                mass_err_window,
                n_live,
                l2,
                w1,
            } => {
                let o = Observation {
                    tick,
                    t,
                    kl,
                    min_gap,
                    mass_err,
                    mass_err_window,
                    n_live,
                    l2,
                    w1,
                };
                self.kl.push([t, kl]);
                self.last_obs = Some(o);
                self.min_gap = self.min_gap.min(min_gap);
                writeln!(self.timeseries, "{}", timeseries_row(&o))?;
            }
            Report::Positions { tick, t, xs } => {
                let mut all = vec![f64::NAN; self.n];
                for &(id, x) in xs {
                    if let Some(slot) = all.get_mut(id as usize) {
                        *slot = x;
                    }
                }
                writeln!(self.positions, "{}", positions_row(*tick, *t, &all))?;
            }
            Report::Final { .. } => self.last_final = Some(r.clone()),
            _ => {}
        }
        Ok(())
    }

    /// `summary.json` from what this coordinator recorded, for a run whose launcher vanished:
    /// the launcher's field names for what the coordinator knows (the agents' own counters and
    /// the fault bookkeeping were the launcher's), `complete: false` and `note`.
    pub fn write_orphan_summary(&self, s: &Scenario, run_id: &str, note: &str) -> io::Result<()> {
        let (ticks, tick_ms, mass_err_max, stale, finals) = match &self.last_final {
            Some(Report::Final {
                ticks,
                tick_ms_p50,
                tick_ms_p99,
                tick_ms_max,
                mass_err_max,
                stale,
                final_positions,
                ..
            }) => (
                *ticks,
                serde_json::json!({"p50": tick_ms_p50, "p99": tick_ms_p99, "max": tick_ms_max}),
                *mass_err_max,
                *stale,
                final_positions.clone(),
            ),
            _ => (0, serde_json::Value::Null, 0, 0, Vec::new()),
        };
        let summary = serde_json::json!({
            "scenario": s.name,
            "engine": "processes",
            "sync": s.runtime.sync.as_str(),
            "agents": s.swarm.agents,
            "agents_live": finals.len(),
            "controller": s.control.controller.as_str(),
            "scale": s.swarm.scale.as_str(),
            "mass_coordinate": s.control.mass_coordinate.as_str(),
            "final_kl": self.kl.last().map(|p| p[1]),
            "final_l2": self.last_obs.map(|o| o.l2),
            "final_w1": self.last_obs.map(|o| o.w1),
            "kl": self.kl,
            "final_positions": finals,
            "ticks": ticks,
            "wall_s": self.started.elapsed().as_secs_f64(),
            "tick_ms": tick_ms,
            "mass_coord_error_max": mass_err_max,
            "min_gap_min": self.min_gap.is_finite().then_some(self.min_gap),
            "stale_agent_ticks": stale,
            "faults": [],
            "complete": false,
            "note": note,
            "run_id": run_id,
            "written_by": "coordinator",
        });
        let path = self.dir.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).map_err(io::Error::other)?;
        std::fs::write(&path, text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_keep_full_precision_and_leave_dead_agents_empty() {
        assert_eq!(
            positions_row(7, 0.007, &[0.1 + 0.2, f64::NAN, -1.0]),
            "7,0.007,0.30000000000000004,,-1"
        );
        assert_eq!(positions_header(2), "tick,t,x_0,x_1");
    }

    #[test]
    fn a_resumed_coordinator_appends_without_a_second_header() {
        let dir = std::env::temp_dir().join(format!("ringswarm-rec-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let obs = Report::Obs {
            tick: 100,
            t: 0.1,
            kl: 2.0,
            min_gap: 0.01,
            mass_err: 0,
            mass_err_window: 0,
            n_live: 2,
            l2: 0.5,
            w1: 0.25,
        };
        for resume in [false, true] {
            let mut r = Recording::create(&dir, 2, resume).expect("create");
            r.record(&obs, &obs.line()).expect("record");
        }
        let ts = std::fs::read_to_string(dir.join("timeseries.csv")).expect("read");
        assert_eq!(
            ts.lines().filter(|l| l.starts_with("tick,")).count(),
            1,
            "{ts}"
        );
        assert_eq!(ts.lines().count(), 3, "{ts}");
        let jl = std::fs::read_to_string(dir.join("coordinator.jsonl")).expect("read");
        assert_eq!(jl.lines().count(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
