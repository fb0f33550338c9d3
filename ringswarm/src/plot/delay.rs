//! The delay plot of `experiment delay`: the lock-step sweep's curves (KL against K_p·τ,
//! log–log, as [`super::loglog_plot`] draws them) with the free-mode runs over them as large
//! triangles at (K_p·τ at the p50 latency, final KL), a horizontal whisker reaching the p99.
use super::{
    colour, draw_legend, draw_styled, positive, positive_bounds, write_both, Render, StyledSeries,
    FONT,
};
use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One free-mode run on the delay plot.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FreePoint {
    pub label: String,
    /// K_p·τ at the p50 latency.
    pub x: f64,
    /// K_p·τ at the p99 latency (the whisker's end).
    pub x_p99: f64,
    pub y: f64,
}

const SIZE: (u32, u32) = (1100, 720);

struct Delay<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    series: &'a [StyledSeries],
    free: &'a [FreePoint],
}

/// A log axis label with two significant digits below 1 (0.0067, 0.20), one above.
fn decimal(v: f64) -> String {
    let d = if v > 0.0 && v < 1.0 {
        ((-v.log10()).ceil() as usize + 1).min(8)
    } else {
        1
    };
    format!("{v:.d$}")
}

impl Render for Delay<'_> {
    fn render<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let sweep = self.series.iter().flat_map(|s| s.points.iter().copied());
        let free = self.free.iter().flat_map(|p| [(p.x, p.y), (p.x_p99, p.y)]);
        let (x0, x1, y0, y1) = positive_bounds(sweep.chain(free));
        // room above the data for the legend (one row per curve and per free point)
        let rows = (self.series.len() + self.free.len()) as f64;
        let plot_px = f64::from(SIZE.1) - 130.0;
        let data = ((plot_px - 24.0 - 19.0 * rows) / plot_px).clamp(0.3, 1.0);
        let (ly0, ly1) = ((y0 / 1.5).ln(), (y1 * 1.5).ln());
        let top = (ly0 + (ly1 - ly0) / data).exp();
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 24))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(
                (x0 / 1.3..x1 * 1.3).log_scale(),
                (y0 / 1.5..top).log_scale(),
            )?;
        chart
            .configure_mesh()
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .x_label_formatter(&|v| decimal(*v))
            .y_label_formatter(&|v| decimal(*v))
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()?;
        draw_styled(&mut chart, self.series)?;
        for (j, p) in self.free.iter().enumerate() {
            if !positive(p.x, p.y) {
                continue;
            }
            let c = colour(self.series.len() + j);
            if positive(p.x_p99, p.y) {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(p.x, p.y), (p.x_p99, p.y)],
                    c.stroke_width(2),
                )))?;
                chart.draw_series(std::iter::once(
                    EmptyElement::at((p.x_p99, p.y))
                        + PathElement::new(vec![(0, -6), (0, 6)], c.stroke_width(2)),
                ))?;
            }
            chart
                .draw_series(std::iter::once(TriangleMarker::new(
                    (p.x, p.y),
                    9,
                    c.filled(),
                )))?
                .label(p.label.clone())
                .legend(move |(lx, ly)| TriangleMarker::new((lx + 10, ly), 6, c.filled()));
        }
        draw_legend(&mut chart, 14)?;
        Ok(())
    }
}

/// `<stem>.png/.svg`: `series` as lines with markers (dashed ones dashed), `free` as
/// triangles with p99 whiskers. Points that are not finite and positive are left out.
pub(crate) fn delay_plot(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[StyledSeries],
    free: &[FreePoint],
) -> Result<()> {
    write_both(
        stem,
        SIZE,
        &Delay {
            title,
            x_label,
            y_label,
            series,
            free,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_labels_keep_two_significant_digits_below_one() {
        assert_eq!(decimal(0.0067), "0.0067");
        assert_eq!(decimal(0.2), "0.20");
        assert_eq!(decimal(2.0), "2.0");
    }

    #[test]
    fn the_delay_plot_is_written_with_free_points_and_without() {
        let dir = std::env::temp_dir().join(format!("ringswarm-delay-plot-{}", std::process::id()));
        let series = [StyledSeries {
            label: "sweep".into(),
            points: vec![(0.02, 0.3), (0.2, 0.4), (2.0, 1.2)],
            dashed: false,
        }];
        let free = [FreePoint {
            label: "free".into(),
            x: 0.1,
            x_p99: 0.5,
            y: 0.01,
        }];
        for (stem, free) in [("with", &free[..]), ("without", &[][..])] {
            let stem = dir.join(stem);
            delay_plot(&stem, "t", "x", "y", &series, free).expect("plot");
            for ext in ["png", "svg"] {
                let f = stem.with_extension(ext);
                assert!(std::fs::metadata(&f).is_ok_and(|m| m.len() > 1000), "{f:?}");
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
