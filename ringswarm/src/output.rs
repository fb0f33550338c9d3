//! Writing a run's outputs (README: CLI): `summary.json`, `timeseries.csv`, and the plots.
use crate::plot::{line_plot, ring_plot, Series, YScale};
use crate::report::RunRecord;
use anyhow::{Context, Result};
use ringswarm_coordinator::recording;
use ringswarm_model::grid::Grid;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `runs/<timestamp>-<name>` under the current directory.
pub fn default_out_dir(name: &str) -> PathBuf {
    let ts = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!("{}-{}", format_ts(ts), name))
}

/// UTC `YYYYmmdd-HHMMSS` from Unix seconds (civil-from-days, no time-zone database needed).
fn format_ts(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

/// Writes summary.json, timeseries.csv and the three plots into `dir`.
pub fn write_run(dir: &Path, rec: &RunRecord, grid: usize) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    crate::provenance::write(dir, &rec.summary.params, None)?;
    let summary = dir.join("summary.json");
    let text = serde_json::to_string_pretty(&rec.summary).context("serialising summary")?;
    std::fs::write(&summary, text).with_context(|| format!("writing {}", summary.display()))?;

    let csv = dir.join("timeseries.csv");
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&csv).with_context(|| format!("creating {}", csv.display()))?,
    );
    writeln!(f, "{}", recording::TIMESERIES_HEADER)?;
    for o in &rec.timeseries {
        writeln!(f, "{}", recording::timeseries_row(o))?;
    }
    f.flush()
        .with_context(|| format!("writing {}", csv.display()))?;

    let s = &rec.summary;
    let mut kl = vec![Series {
        label: if s.faults.is_empty() {
            String::new()
        } else {
            format!("KL ({} → {} live)", s.agents, s.agents_live)
        },
        points: s.kl.iter().map(|p| (p[0], p[1])).collect(),
    }];
    // each applied fault as a vertical line across the KL range, labelled with its spec
    let finite =
        s.kl.iter()
            .map(|p| p[1])
            .filter(|k| k.is_finite() && *k > 0.0);
    let (lo, hi) = finite.fold((f64::INFINITY, 0.0f64), |(l, h), k| (l.min(k), h.max(k)));
    if lo < hi {
        for f in &s.faults {
            if let Some(t) = f.applied_at {
                kl.push(Series {
                    label: f.spec.clone(),
                    points: vec![(t, lo), (t, hi)],
                });
            }
        }
    }
    line_plot(
        &dir.join("kl"),
        &format!(
            "KL divergence — {} ({}, {})",
            s.scenario, s.controller, s.scale
        ),
        "t",
        "D_KL(ρ̂ ‖ ρ̂^d)",
        &kl,
        YScale::Log,
    )?;
    let g = Grid::new(grid);
    let pts = g.points();
    if rec.rho.len() == grid && rec.rho_d.len() == grid {
        line_plot(
            &dir.join("density"),
            &format!("final density vs target — {}", s.scenario),
            "x [rad]",
            "ρ",
            &[
                Series {
                    label: "ρ (KDE of agents)".into(),
                    points: pts.iter().copied().zip(rec.rho.iter().copied()).collect(),
                },
                Series {
                    label: "ρ^d (target)".into(),
                    points: pts.iter().copied().zip(rec.rho_d.iter().copied()).collect(),
                },
            ],
            YScale::Linear,
        )?;
        let target: Vec<(f64, f64)> = pts.iter().copied().zip(rec.rho_d.iter().copied()).collect();
        let xs: Vec<f64> = s.final_positions.iter().map(|p| p.1).collect();
        ring_plot(
            &dir.join("ring"),
            &format!(
                "agents at t = {:.2} — {}",
                s.params.plant.t_final, s.scenario
            ),
            &xs,
            &target,
        )?;
    }
    crate::plot::spacetime::for_run(&dir.join("spacetime"), rec)?;
    crate::plot::spacetime::write_csv(&dir.join("positions.csv"), rec)?;
    Ok(())
}
