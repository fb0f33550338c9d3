//! `latency_cdf.{png,svg}`: the latency CDFs of a run, one panel per payload (rows) and per
//! load × placement (columns), one line per transport, log x axis, so the floor, the body and
//! the tail of every distribution can be read off the same figure.
//!
//! Built like `ringswarm::plot` (plotters, both backends, the embedded DejaVu Sans font), with
//! the panel grid and the log-x CDF axes that module does not have.
use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

const FONT: &str = "sans-serif";
const PANEL: (u32, u32) = (560, 380);

/// One line of a panel: a label and its (latency µs, cumulative fraction) points.
pub(crate) struct Cdf {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// One panel of the grid.
pub(crate) struct Panel {
    pub title: String,
    pub lines: Vec<Cdf>,
}

/// The colour of a line by its label, so a transport has the same colour in every panel.
fn colour(label: &str) -> RGBColor {
    if label.starts_with("iceoryx2 busy") {
        RGBColor(255, 127, 14)
    } else if label.starts_with("iceoryx2") {
        RGBColor(31, 119, 180)
    } else if label.starts_with("uds") {
        RGBColor(214, 39, 40)
    } else if label.starts_with("raw") {
        RGBColor(44, 160, 44)
    } else if label.starts_with("futex") {
        RGBColor(148, 103, 189)
    } else {
        RGBColor(127, 127, 127)
    }
}

/// Writes `<stem>.png` and `<stem>.svg`: `panels` laid out `cols` per row.
pub(crate) fn cdf_grid(stem: &Path, title: &str, panels: &[Panel], cols: usize) -> Result<()> {
    if panels.is_empty() {
        return Ok(());
    }
    ringswarm::plot::ensure_font()?;
    let cols = cols.clamp(1, panels.len());
    let rows = panels.len().div_ceil(cols);
    let size = (PANEL.0 * cols as u32, PANEL.1 * rows as u32 + 50);
    let (lo, hi) = x_range(panels);
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    if let Some(d) = png.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw(&root, title, panels, rows, cols, (lo, hi))
            .and_then(|()| root.present().map_err(anyhow::Error::from))
            .with_context(|| format!("writing plot {}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw(&root, title, panels, rows, cols, (lo, hi))
            .and_then(|()| root.present().map_err(anyhow::Error::from))
            .with_context(|| format!("writing plot {}", svg.display()))?;
    }
    Ok(())
}

/// One x range for every panel (whole decades around the data), so panels compare by eye.
fn x_range(panels: &[Panel]) -> (f64, f64) {
    let xs = panels
        .iter()
        .flat_map(|p| p.lines.iter())
        .flat_map(|l| l.points.iter())
        .map(|p| p.0)
        .filter(|x| x.is_finite() && *x > 0.0);
    let (lo, hi) = xs.fold((f64::INFINITY, 0.0f64), |(lo, hi), x| {
        (lo.min(x), hi.max(x))
    });
    if !(lo.is_finite() && hi > 0.0) {
        return (0.1, 1000.0);
    }
    let lo = 10f64.powf(lo.log10().floor());
    let hi = 10f64.powf(hi.log10().ceil()).max(lo * 10.0);
    (lo, hi)
}

fn draw<DB>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Panel],
    rows: usize,
    cols: usize,
    x: (f64, f64),
) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(50);
    top.draw(&Text::new(
        title.to_string(),
        (20, 14),
        (FONT, 24).into_font().color(&BLACK),
    ))?;
    let areas = body.split_evenly((rows, cols));
    for (area, p) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, (FONT, 17))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(45)
            .build_cartesian_2d((x.0..x.1).log_scale(), 0.0..1.0)?;
        chart
            .configure_mesh()
            .x_desc("latency [µs] (log)")
            .y_desc("fraction ≤ x")
            .x_label_formatter(&|v| fmt_us(*v))
            .y_labels(6)
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 13))
            .bold_line_style(BLACK.mix(0.12))
            .light_line_style(BLACK.mix(0.04))
            .draw()?;
        for l in &p.lines {
            let c = colour(&l.label);
            let style = c.stroke_width(2);
            let pts: Vec<(f64, f64)> = l
                .points
                .iter()
                .copied()
                .filter(|q| q.0 > 0.0 && q.0.is_finite())
                .collect();
            chart
                .draw_series(std::iter::once(PathElement::new(pts, style)))?
                .label(l.label.clone())
                .legend(move |(lx, ly)| PathElement::new(vec![(lx, ly), (lx + 18, ly)], style));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font((FONT, 12))
            .margin(6)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()?;
    }
    Ok(())
}

fn fmt_us(v: f64) -> String {
    if v >= 1.0 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}
