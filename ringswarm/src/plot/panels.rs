//! Log–log panels side by side, each a [`super::band_plot`]-style chart on log–log axes: one
//! curve per group (drawn as [`super::loglog_plot`] draws its series) with its 95 % band filled
//! under it (a [`Band`], as in the sweep plots), and each group's baseline (e.g. the swept key
//! off) as a dashed horizontal line in the group's colour. `experiment robustness` draws one
//! metric per panel (final KL, final W₁) against the swept plant key.
use super::{
    colour, draw_legend, draw_styled, fill_bands, positive, positive_bounds, write_both, Band,
    Render, StyledSeries, YScale, FONT,
};
use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One panel: a metric's curves, `bands[i]` under `series[i]`, `baselines[i]` the i-th
/// group's value without the swept key (none: not drawn).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    pub y_label: String,
    pub series: Vec<StyledSeries>,
    pub bands: Vec<Band>,
    pub baselines: Vec<Option<f64>>,
}

const PANEL_SIZE: (u32, u32) = (760, 640);

struct Panels<'a> {
    title: &'a str,
    x_label: &'a str,
    panels: &'a [Panel],
}

fn draw_panel<DB>(area: &DrawingArea<DB, Shift>, x_label: &str, p: &Panel) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let x_of = p
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|q| q.0))
        .find(|x| x.is_finite() && *x > 0.0)
        .unwrap_or(1.0);
    let pts = p
        .series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .chain(
            p.bands
                .iter()
                .flatten()
                .flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]),
        )
        .chain(p.baselines.iter().flatten().map(|&y| (x_of, y)));
    let (x0, x1, y0, y1) = positive_bounds(pts);
    let (x0, x1) = (x0 / 1.3, x1 * 1.3);
    // room above the data for the legend (one row per curve)
    let (ly0, ly1) = ((y0 / 1.5).ln(), (y1 * 1.5).ln());
    let y_top = (ly0 + (ly1 - ly0) * (1.0 + 0.09 * p.series.len() as f64)).exp();
    let mut chart = ChartBuilder::on(area)
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(72)
        .build_cartesian_2d((x0..x1).log_scale(), ((y0 / 1.5)..y_top).log_scale())?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(p.y_label.as_str())
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()?;
    // a log x axis draws positive x only
    let bands: Vec<Band> = p
        .bands
        .iter()
        .map(|b| b.iter().copied().filter(|q| q.0 > 0.0).collect())
        .collect();
    fill_bands(&mut chart, &bands, YScale::Log)?;
    for (i, y) in p.baselines.iter().enumerate() {
        if let Some(&y) = y.as_ref().filter(|y| positive(1.0, **y)) {
            chart.draw_series(DashedLineSeries::new(
                vec![(x0, y), (x1, y)],
                6,
                6,
                colour(i).stroke_width(1),
            ))?;
        }
    }
    draw_styled(&mut chart, &p.series)?;
    draw_legend(&mut chart, 14)?;
    Ok(())
}

impl Render for Panels<'_> {
    fn render<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let root = root.titled(self.title, (FONT, 22))?;
        let areas = root.split_evenly((1, self.panels.len().max(1)));
        for (area, p) in areas.iter().zip(self.panels) {
            draw_panel(area, self.x_label, p)?;
        }
        Ok(())
    }
}

/// `panels` side by side against `x_label`'s key, log–log; writes `<stem>.png` and
/// `<stem>.svg`. Points that are not finite and positive are left out.
pub fn loglog_panels(stem: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<()> {
    let pic = Panels {
        title,
        x_label,
        panels,
    };
    let size = (PANEL_SIZE.0 * panels.len().max(1) as u32, PANEL_SIZE.1);
    write_both(stem, size, &pic)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each panel fills one polygon per band and draws its curves; both files are written.
    #[test]
    fn panels_write_png_and_svg_with_a_filled_band_per_curve() {
        let dir = std::env::temp_dir().join(format!("ringswarm-panels-{}", std::process::id()));
        let curve = |k: f64| StyledSeries {
            label: format!("K_p = {k}"),
            points: (1..6)
                .map(|i| (10f64.powi(i - 3), k * 10f64.powi(i - 3)))
                .collect(),
            dashed: false,
        };
        let band = |k: f64| -> Band {
            (1..6)
                .map(|i| {
                    let x = 10f64.powi(i - 3);
                    (x, 0.8 * k * x, 1.2 * k * x)
                })
                .collect()
        };
        let panel = |y: &str| Panel {
            y_label: y.into(),
            series: vec![curve(1.0), curve(3.0)],
            bands: vec![band(1.0), band(3.0)],
            baselines: vec![Some(0.01), None],
        };
        let stem = dir.join("p");
        loglog_panels(&stem, "test", "x", &[panel("KL"), panel("W1")]).expect("plot");
        for ext in ["png", "svg"] {
            let len = std::fs::metadata(stem.with_extension(ext))
                .expect("written")
                .len();
            assert!(len > 1000, "{ext}: {len} bytes");
        }
        let svg = std::fs::read_to_string(stem.with_extension("svg")).expect("svg");
        assert_eq!(
            svg.matches("<polygon").count(),
            4,
            "two bands in two panels"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
