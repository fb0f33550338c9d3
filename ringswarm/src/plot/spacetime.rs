//! The space-time picture of a run: the KDE density ρ(x, t) = w Σ_j K(x − x_j(t)) as a heatmap
//! over the ring (x across) and time (t up), with the target's mode drawn over it, so an
//! oscillation, a drift or a fault's dent is seen at a glance. Writes `<stem>.png/.svg`.
use super::{write_both, Render, FONT};
use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use ringswarm_model::kde::VonMises;
use std::f64::consts::PI;
use std::path::Path;

/// Cells across the ring.
const NX: usize = 256;
const SIZE: (u32, u32) = (900, 700);

/// Every agent's position at one recorded time (the monitor samples, every 0.1): `xs[i]` is
/// agent i's, NaN while it is not live (a processes run with faults; in-process every agent is
/// live, so `xs` is the live positions in id order).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub t: f64,
    pub xs: Vec<f64>,
}

impl Frame {
    /// The frame of `n` agents at `t` from the live ones' (id, x); ids ≥ n are ignored.
    pub fn from_ids(t: f64, n: usize, live: &[(u32, f64)]) -> Self {
        let mut xs = vec![f64::NAN; n];
        for &(id, x) in live {
            if let Some(slot) = xs.get_mut(id as usize) {
                *slot = x;
            }
        }
        Self { t, xs }
    }

    /// Positions of the live agents (the finite entries).
    fn live(&self) -> impl Iterator<Item = f64> + '_ {
        self.xs.iter().copied().filter(|x| x.is_finite())
    }
}

/// `positions.csv`: `tick,t,x_0,…,x_{N−1}`, one row per frame, an empty cell where an agent was
/// not live. Nothing when the run recorded no frames.
pub(crate) fn write_csv(path: &Path, rec: &crate::report::RunRecord) -> Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let Some(first) = rec.frames.first() else {
        return Ok(());
    };
    let dt = rec.summary.params.plant.dt;
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    use ringswarm_coordinator::recording::{positions_header, positions_row};
    writeln!(f, "{}", positions_header(first.xs.len()))?;
    for fr in &rec.frames {
        let tick = (fr.t / dt).round() as u64;
        writeln!(f, "{}", positions_row(tick, fr.t, &fr.xs))?;
    }
    f.flush()
        .with_context(|| format!("writing {}", path.display()))
}

/// ρ(x_m, t) on NX cell centres x_m = −π + 2π(m + ½)/NX, for one frame.
fn density(kde: &VonMises, w: f64, xs: &[f64], out: &mut [f64]) {
    for (m, o) in out.iter_mut().enumerate() {
        let x = -PI + 2.0 * PI * (m as f64 + 0.5) / NX as f64;
        *o = w * xs.iter().map(|&xj| kde.k(x - xj)).sum::<f64>();
    }
}

/// A perceptual ramp (viridis' anchors, linearly interpolated), v ∈ [0, 1].
fn ramp(v: f64) -> RGBColor {
    const A: [(u8, u8, u8); 5] = [
        (68, 1, 84),
        (59, 82, 139),
        (33, 145, 140),
        (94, 201, 98),
        (253, 231, 37),
    ];
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let f = v * (A.len() - 1) as f64;
    let i = (f.floor() as usize).min(A.len() - 2);
    let u = f - i as f64;
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * u).round() as u8;
    RGBColor(
        mix(A[i].0, A[i + 1].0),
        mix(A[i].1, A[i + 1].1),
        mix(A[i].2, A[i + 1].2),
    )
}

struct Picture<'a> {
    title: &'a str,
    rows: Vec<(f64, Vec<f64>)>,
    top: f64,
    mode: &'a [(f64, f64)],
}

impl Render for Picture<'_> {
    fn render<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let t0 = self.rows.first().map_or(0.0, |r| r.0);
        let t1 = self.rows.last().map_or(1.0, |r| r.0).max(t0 + 1e-9);
        let dt = (t1 - t0) / (self.rows.len().max(2) - 1) as f64;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 22))
            .margin(16)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(-PI..PI, t0..t1 + dt)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (rad); colour: KDE density ρ(x, t), white: the target's mode")
            .y_desc("t")
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()?;
        let dx = 2.0 * PI / NX as f64;
        let top = self.top.max(f64::MIN_POSITIVE);
        chart.draw_series(self.rows.iter().flat_map(|(t, row)| {
            row.iter().enumerate().map(move |(m, &v)| {
                let x = -PI + m as f64 * dx;
                Rectangle::new([(x, *t), (x + dx, *t + dt)], ramp(v / top).filled())
            })
        }))?;
        chart.draw_series(
            self.mode
                .iter()
                .filter(|p| p.0.is_finite())
                .map(|&(x, t)| Circle::new((x, t + dt / 2.0), 2, WHITE.filled())),
        )?;
        Ok(())
    }
}

/// `<stem>.png/.svg` of a run from its recorded frames, the target's mode at each frame's
/// time computed by the mission (argmax of ρ^d on the grid). Nothing when the run recorded no
/// frames (a processes run whose coordinator never reported a sample).
pub(crate) fn for_run(stem: &Path, rec: &crate::report::RunRecord) -> Result<()> {
    if rec.frames.is_empty() {
        return Ok(());
    }
    let s = &rec.summary.params;
    let mut mission = ringswarm_coordinator::mission::Mission::new(s);
    let grid = ringswarm_model::grid::Grid::new(s.runtime.grid);
    let mode: Vec<(f64, f64)> = rec
        .frames
        .iter()
        .map(|f| {
            let tick = (f.t / s.plant.dt).round() as u64;
            let rho_d = mission
                .compute(f.t, tick, f.live().count().max(1) as u32)
                .rho_d;
            let m = rho_d
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map_or(0, |p| p.0);
            (grid.x(m), f.t)
        })
        .collect();
    spacetime_plot(
        stem,
        &format!("{}: density over space and time", s.name),
        &rec.frames,
        &mode,
        s.kappa(),
        s.w(),
    )
}

/// Draws `frames` (each the agents' positions at time t; NaN entries are left out) as ρ(x, t) with the KDE kernel of
/// concentration `kappa` and interaction scale `w`, and `mode` as (x, t) points.
pub(crate) fn spacetime_plot(
    stem: &Path,
    title: &str,
    frames: &[Frame],
    mode: &[(f64, f64)],
    kappa: f64,
    w: f64,
) -> Result<()> {
    let kde = VonMises::new(kappa);
    let rows: Vec<(f64, Vec<f64>)> = frames
        .iter()
        .map(|f| {
            let mut row = vec![0.0; NX];
            density(&kde, w, &f.live().collect::<Vec<_>>(), &mut row);
            (f.t, row)
        })
        .collect();
    let top = rows
        .iter()
        .flat_map(|r| r.1.iter())
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    write_both(
        stem,
        SIZE,
        &Picture {
            title,
            rows,
            top,
            mode,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_from_ids_leaves_dead_agents_out_of_the_density() {
        let f = Frame::from_ids(0.5, 4, &[(0, -1.0), (2, 1.0), (9, 0.0)]);
        assert_eq!(f.xs.len(), 4);
        assert!(f.xs[1].is_nan() && f.xs[3].is_nan());
        assert_eq!(f.live().collect::<Vec<_>>(), vec![-1.0, 1.0]);
        let kde = VonMises::new(100.0);
        let mut row = vec![0.0; NX];
        density(&kde, 1.0, &f.live().collect::<Vec<_>>(), &mut row);
        let mass: f64 = row.iter().sum::<f64>() * 2.0 * PI / NX as f64;
        assert!((mass - 2.0).abs() < 1e-6, "{mass}");
    }

    #[test]
    fn the_density_of_a_frame_integrates_to_w_n_and_peaks_at_the_agents() {
        let kde = VonMises::new(100.0);
        let mut row = vec![0.0; NX];
        density(&kde, 1.0, &[0.0, 0.01, -0.01], &mut row);
        let mass: f64 = row.iter().sum::<f64>() * 2.0 * PI / NX as f64;
        assert!((mass - 3.0).abs() < 1e-6, "{mass}");
        let peak = row
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|p| p.0);
        assert!(matches!(peak, Some(127 | 128)), "{peak:?}");
        assert_eq!(ramp(0.0), RGBColor(68, 1, 84));
        assert_eq!(ramp(1.0), RGBColor(253, 231, 37));
        assert_eq!(ramp(f64::NAN), RGBColor(68, 1, 84));
    }
}
