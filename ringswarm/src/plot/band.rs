//! Band plots of `experiment robustness`: a metric's mean over seeds against a swept key, with
//! its bootstrap 95 % interval shaded, one band per group, log–log; one panel per metric side
//! by side, each group's baseline (the key off) as a dashed horizontal line.
use super::{colour, positive, positive_bounds, write_both, Render, FONT};
use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One group's curve: (x, mean, interval low, interval high) per point, and the group's value
/// with the key off.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub label: String,
    pub points: Vec<(f64, f64, f64, f64)>,
    pub baseline: Option<f64>,
}

/// One panel: a metric's bands.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub y_label: String,
    pub bands: Vec<Band>,
}

const PANEL_SIZE: (u32, u32) = (760, 640);

struct Bands<'a> {
    title: &'a str,
    x_label: &'a str,
    panels: &'a [Panel],
}

fn draw_panel<DB>(area: &DrawingArea<DB, Shift>, x_label: &str, p: &Panel) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let pts = p.bands.iter().flat_map(|b| {
        b.points
            .iter()
            .flat_map(|&(x, m, lo, hi)| [(x, m), (x, lo), (x, hi)])
            .chain(b.baseline.map(|y| (b.points.first().map_or(1.0, |q| q.0), y)))
    });
    let (x0, x1, y0, y1) = positive_bounds(pts);
    let (x0, x1) = (x0 / 1.3, x1 * 1.3);
    // room above the data for the legend (one row per band)
    let (ly0, ly1) = ((y0 / 1.5).ln(), (y1 * 1.5).ln());
    let y_top = (ly0 + (ly1 - ly0) * (1.0 + 0.09 * p.bands.len() as f64)).exp();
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
    for (i, b) in p.bands.iter().enumerate() {
        let c = colour(i);
        let pts: Vec<(f64, f64, f64, f64)> = b
            .points
            .iter()
            .copied()
            .filter(|&(x, m, lo, hi)| positive(x, m) && positive(x, lo) && positive(x, hi))
            .collect();
        let mut outline: Vec<(f64, f64)> = pts.iter().map(|&(x, _, _, hi)| (x, hi)).collect();
        outline.extend(pts.iter().rev().map(|&(x, _, lo, _)| (x, lo)));
        if outline.len() >= 3 {
            chart.draw_series(std::iter::once(Polygon::new(outline, c.mix(0.18).filled())))?;
        }
        let line = c.stroke_width(2);
        let mean: Vec<(f64, f64)> = pts.iter().map(|&(x, m, _, _)| (x, m)).collect();
        chart
            .draw_series(LineSeries::new(mean.clone(), line))?
            .label(b.label.clone())
            .legend(move |(lx, ly)| PathElement::new(vec![(lx, ly), (lx + 20, ly)], line));
        chart.draw_series(mean.iter().map(|&q| Circle::new(q, 3, c.filled())))?;
        if let Some(y) = b.baseline.filter(|y| y.is_finite() && *y > 0.0) {
            chart.draw_series(DashedLineSeries::new(
                vec![(x0, y), (x1, y)],
                6,
                6,
                c.stroke_width(1),
            ))?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .margin(10)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.35))
        .draw()?;
    Ok(())
}

impl Render for Bands<'_> {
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

/// Panels side by side, each a log–log band plot of its metric against `x_label`'s key (the
/// mean as a line with markers, the interval shaded, the baseline dashed); writes `<stem>.png`
/// and `<stem>.svg`. Points that are not finite and positive are left out.
pub fn band_plot(stem: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<()> {
    let pic = Bands {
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

    #[test]
    fn a_band_plot_writes_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("ringswarm-band-{}", std::process::id()));
        let band = |k: f64| Band {
            label: format!("K_p = {k}"),
            points: (1..6)
                .map(|i| {
                    let x = 10f64.powi(i - 3);
                    (x, k * x, 0.8 * k * x, 1.2 * k * x)
                })
                .collect(),
            baseline: Some(k * 0.01),
        };
        let panel = |y: &str| Panel {
            y_label: y.into(),
            bands: vec![band(1.0), band(3.0)],
        };
        band_plot(&dir.join("b"), "test", "x", &[panel("KL"), panel("W1")]).expect("plot");
        for ext in ["png", "svg"] {
            let len = std::fs::metadata(dir.join(format!("b.{ext}")))
                .expect("written")
                .len();
            assert!(len > 1000, "{ext}: {len} bytes");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
