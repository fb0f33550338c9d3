//! Small plotting helpers built on `plotters`: every plot is written both as
//! `<stem>.png` and `<stem>.svg`.
//!
//! Text is rendered with an embedded DejaVu Sans font (registered once under
//! the `sans-serif` family through plotters' `ab_glyph` backend), so plots look
//! the same on any machine, without system fontconfig.

pub mod delay;
pub mod panels;
pub mod spacetime;

use std::ffi::OsString;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{anyhow, Context, Result};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One curve.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// The 95 % band around a curve: `(x, low, high)` points, drawn filled in its curve's colour.
pub type Band = Vec<(f64, f64, f64)>;

/// Axis scale for y.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum YScale {
    Linear,
    Log,
}

const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static FONT_OK: OnceLock<bool> = OnceLock::new();

const XY_SIZE: (u32, u32) = (1000, 600);
const RING_SIZE: (u32, u32) = (700, 700);

/// At most this many distinct x values get their own tick in `points_plot`.
const MAX_CATEGORY_TICKS: usize = 12;

/// Registers the embedded font as "sans-serif" (once per process): every plot of the project
/// draws with it, whatever fonts the machine has.
pub fn ensure_font() -> Result<()> {
    let ok = *FONT_OK.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!("failed to load the embedded DejaVuSans font"))
    }
}

/// Distinct colours: the "tab10" palette, then golden-angle hues.
fn colour(i: usize) -> RGBColor {
    const TAB10: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    if let Some(c) = TAB10.get(i) {
        return *c;
    }
    let hue = ((i - TAB10.len()) as f64 * 0.618_033_988_75 + 0.07).fract();
    let (r, g, b) = HSLColor(hue, 0.65, 0.42).rgb();
    RGBColor(r, g, b)
}

/// `<stem>.<ext>`, appending rather than replacing (stems may contain dots).
fn with_ext(stem: &Path, ext: &str) -> PathBuf {
    let mut s: OsString = stem.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

fn create_parent(path: &Path) -> Result<()> {
    if let Some(parent) = path.parent() {
        if !parent.as_os_str().is_empty() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating directory {} for plot", parent.display()))?;
        }
    }
    Ok(())
}

/// A picture that can be drawn on any backend.
trait Render {
    fn render<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static;
}

/// Render the same picture with the PNG and the SVG backend.
fn write_both<R: Render>(stem: &Path, size: (u32, u32), pic: &R) -> Result<()> {
    ensure_font()?;
    let png = with_ext(stem, "png");
    let svg = with_ext(stem, "svg");
    create_parent(&png)?;
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        pic.render(&root)
            .and_then(|()| root.present().map_err(anyhow::Error::from))
            .with_context(|| format!("writing plot {}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        pic.render(&root)
            .and_then(|()| root.present().map_err(anyhow::Error::from))
            .with_context(|| format!("writing plot {}", svg.display()))?;
    }
    Ok(())
}

/// Tick label: plain decimals in a moderate range, otherwise scientific.
/// Values within `1e-9 * span` of zero print as "0" (hides float noise).
fn fmt_tick(v: f64, span: f64) -> String {
    let v = if v.abs() <= 1e-9 * span.abs() { 0.0 } else { v };
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { "0".into() } else { format!("{v}") };
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let s = format!("{v:.6}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" {
            "0".into()
        } else {
            s.to_string()
        }
    } else {
        let s = format!("{v:.3e}");
        match s.split_once('e') {
            Some((m, e)) => {
                let m = m.trim_end_matches('0').trim_end_matches('.');
                format!("{m}e{e}")
            }
            None => s,
        }
    }
}

/// Whether a point can be drawn on the given y scale.
fn usable(p: &(f64, f64), y: YScale) -> bool {
    p.0.is_finite() && p.1.is_finite() && (y == YScale::Linear || p.1 > 0.0)
}

/// Split a series into drawable runs; unusable points break the line.
fn segments(points: &[(f64, f64)], y: YScale) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for p in points {
        if usable(p, y) {
            cur.push(*p);
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

fn min_max(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// Pad a linear range by `frac` of its span (or a sensible amount if degenerate).
fn pad_linear(range: Option<(f64, f64)>, frac: f64, default: (f64, f64)) -> (f64, f64) {
    let Some((lo, hi)) = range else {
        return default;
    };
    let span = hi - lo;
    let (lo, hi) = if span > f64::EPSILON * lo.abs().max(hi.abs()) && span.is_finite() {
        (lo - frac * span, hi + frac * span)
    } else {
        let d = if lo.abs() > 0.0 { 0.1 * lo.abs() } else { 1.0 };
        (lo - d, hi + d)
    };
    if lo.is_finite() && hi.is_finite() && hi > lo {
        (lo, hi)
    } else {
        default
    }
}

/// Pad a positive range multiplicatively (i.e. linearly in log10).
fn pad_log(range: Option<(f64, f64)>, frac: f64) -> (f64, f64) {
    let default = (0.1, 10.0);
    let Some((lo, hi)) = range else {
        return default;
    };
    let (llo, lhi) = (lo.log10(), hi.log10());
    let span = lhi - llo;
    let (llo, lhi) = if span > 1e-9 {
        (llo - frac * span, lhi + frac * span)
    } else {
        (llo - 0.5, lhi + 0.5)
    };
    let (lo, hi) = (10f64.powf(llo), 10f64.powf(lhi));
    if lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo {
        (lo, hi)
    } else {
        default
    }
}

/// Everything an x–y chart needs, computed once for both backends.
struct XySpec<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    series: &'a [Series],
    /// `bands[i]` is drawn under `series[i]` (fewer bands than series: the rest have none).
    bands: &'a [Band],
    y_scale: YScale,
    markers: bool,
    x_range: (f64, f64),
    y_range: (f64, f64),
    /// Explicit x ticks (the distinct x values), for categorical-ish data.
    x_ticks: Option<Vec<f64>>,
    has_data: bool,
    legend: bool,
}

impl<'a> XySpec<'a> {
    #[allow(clippy::too_many_arguments)]
    fn new(
        title: &'a str,
        x_label: &'a str,
        y_label: &'a str,
        series: &'a [Series],
        bands: &'a [Band],
        y_scale: YScale,
        markers: bool,
    ) -> Self {
        let pts = || {
            series
                .iter()
                .flat_map(|s| s.points.iter())
                .filter(move |p| usable(p, y_scale))
        };
        let band_pts = || {
            bands
                .iter()
                .flatten()
                .flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)])
                .filter(move |p| usable(p, y_scale))
        };
        let xs = min_max(pts().map(|p| p.0));
        let ys = min_max(pts().copied().chain(band_pts()).map(|p| p.1));
        let x_pad = if markers { 0.08 } else { 0.0 };
        let x_range = pad_linear(xs, x_pad, (0.0, 1.0));
        let y_range = match y_scale {
            YScale::Linear => pad_linear(ys, 0.05, (0.0, 1.0)),
            YScale::Log => pad_log(ys, 0.05),
        };
        let x_ticks = if markers {
            let mut v: Vec<f64> = pts().map(|p| p.0).collect();
            v.sort_by(f64::total_cmp);
            v.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0));
            (!v.is_empty() && v.len() <= MAX_CATEGORY_TICKS).then_some(v)
        } else {
            None
        };
        let legend = match series {
            [] => false,
            [only] => !only.label.is_empty(),
            _ => true,
        };
        XySpec {
            title,
            x_label,
            y_label,
            series,
            bands,
            y_scale,
            markers,
            x_range,
            y_range,
            x_ticks,
            has_data: xs.is_some(),
            legend,
        }
    }
}

/// The legend corner that covers the fewest data (preferring upper right).
fn legend_corner(spec: &XySpec<'_>) -> SeriesLabelPosition {
    let ty = |v: f64| match spec.y_scale {
        YScale::Linear => v,
        YScale::Log => v.log10(),
    };
    let (x0, x1) = spec.x_range;
    let (y0, y1) = (ty(spec.y_range.0), ty(spec.y_range.1));
    let norm = |p: &(f64, f64)| ((p.0 - x0) / (x1 - x0), (ty(p.1) - y0) / (y1 - y0));

    // Rough legend box as a fraction of the plotting area (about 880x480 px).
    let chars = spec
        .series
        .iter()
        .map(|s| s.label.chars().count().max(9))
        .max()
        .unwrap_or(9);
    let bw = ((chars * 9 + 70) as f64 / 880.0).min(0.9);
    let bh = ((spec.series.len() * 22 + 30) as f64 / 480.0).min(0.95);

    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let mut hits = [0usize; 4];
    let mut count = |(nx, ny): (f64, f64)| {
        for (h, (_, right, upper)) in hits.iter_mut().zip(corners.iter()) {
            let in_x = if *right { nx > 1.0 - bw } else { nx < bw };
            let in_y = if *upper { ny > 1.0 - bh } else { ny < bh };
            if in_x && in_y {
                *h += 1;
            }
        }
    };
    for s in spec.series {
        for seg in segments(&s.points, spec.y_scale) {
            let mut prev: Option<(f64, f64)> = None;
            for p in seg.iter().map(norm) {
                if let Some(q) = prev {
                    // Sample the line between points, so sparse series count too.
                    let d = (p.0 - q.0).hypot(p.1 - q.1);
                    let steps = ((d / 0.01).ceil() as usize).clamp(1, 100);
                    for k in 1..steps {
                        let t = k as f64 / steps as f64;
                        count((q.0 + t * (p.0 - q.0), q.1 + t * (p.1 - q.1)));
                    }
                }
                count(p);
                prev = Some(p);
            }
        }
    }
    let mut best = 0;
    for (i, h) in hits.iter().enumerate() {
        if *h < hits[best] {
            best = i;
        }
    }
    corners
        .into_iter()
        .nth(best)
        .map_or(SeriesLabelPosition::UpperRight, |c| c.0)
}

/// A linear axis whose labelled ticks sit exactly on the given values.
struct TickedAxis {
    inner: RangedCoordf64,
    ticks: Vec<f64>,
}

impl Ranged for TickedAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.inner.range()
    }
}

/// A log10 axis with readable ticks: decades, or 1-2-5 (then 1..9) steps when the
/// range spans few decades, or plain linear ticks within a single factor of ~2.
struct LogAxis {
    inner: LogCoord<f64>,
    lo: f64,
    hi: f64,
}

impl LogAxis {
    fn new(lo: f64, hi: f64) -> Self {
        LogAxis {
            inner: LogCoord::from((lo..hi).log_scale()),
            lo,
            hi,
        }
    }

    /// All `m * 10^k` (m in `mantissas`) inside the range, ascending.
    fn multiples(&self, mantissas: &[f64]) -> Vec<f64> {
        let k0 = self.lo.log10().floor() as i32;
        let k1 = self.hi.log10().ceil() as i32;
        let mut out = Vec::new();
        for k in k0..=k1 {
            let decade = 10f64.powi(k);
            for m in mantissas {
                let v = m * decade;
                if v >= self.lo * (1.0 - 1e-12) && v <= self.hi * (1.0 + 1e-12) {
                    out.push(v);
                }
            }
        }
        out
    }
}

impl Ranged for LogAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        let max = hint.max_num_points().max(2);
        if hint.weight().allow_light_points() {
            let all = self.multiples(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
            return if all.len() <= max { all } else { Vec::new() };
        }
        let decades = self.multiples(&[1.0]);
        if decades.len() >= 3 {
            let step = decades.len().div_ceil(max);
            return decades.into_iter().step_by(step).collect();
        }
        for mantissas in [
            &[1.0, 2.0, 5.0][..],
            &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
        ] {
            let v = self.multiples(mantissas);
            if v.len() >= 3 && v.len() <= max {
                return v;
            }
        }
        RangedCoordf64::from(self.lo..self.hi).key_points(max)
    }

    fn range(&self) -> Range<f64> {
        self.lo..self.hi
    }
}

impl Render for XySpec<'_> {
    fn render<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        render_xy(root, self)
    }
}

fn render_xy<DB>(root: &DrawingArea<DB, Shift>, spec: &XySpec<'_>) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let xr = RangedCoordf64::from(spec.x_range.0..spec.x_range.1);
    let yr = spec.y_range.0..spec.y_range.1;
    match (&spec.x_ticks, spec.y_scale) {
        (None, YScale::Linear) => draw_xy(root, xr, RangedCoordf64::from(yr), spec),
        (None, YScale::Log) => draw_xy(root, xr, LogAxis::new(yr.start, yr.end), spec),
        (Some(t), YScale::Linear) => draw_xy(
            root,
            TickedAxis {
                inner: xr,
                ticks: t.clone(),
            },
            RangedCoordf64::from(yr),
            spec,
        ),
        (Some(t), YScale::Log) => draw_xy(
            root,
            TickedAxis {
                inner: xr,
                ticks: t.clone(),
            },
            LogAxis::new(yr.start, yr.end),
            spec,
        ),
    }
}

fn draw_xy<DB, X, Y>(root: &DrawingArea<DB, Shift>, x: X, y: Y, spec: &XySpec<'_>) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(root)
        .caption(spec.title, (FONT, 26))
        .margin(18)
        .x_label_area_size(55)
        .y_label_area_size(85)
        .build_cartesian_2d(x, y)?;

    let x_span = spec.x_range.1 - spec.x_range.0;
    let y_span = match spec.y_scale {
        YScale::Linear => spec.y_range.1 - spec.y_range.0,
        YScale::Log => 0.0,
    };
    let fmt_x = |v: &f64| fmt_tick(*v, x_span);
    let fmt_y = |v: &f64| fmt_tick(*v, y_span);
    chart
        .configure_mesh()
        .x_desc(spec.x_label)
        .y_desc(spec.y_label)
        .x_label_formatter(&fmt_x)
        .y_label_formatter(&fmt_y)
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 18))
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .draw()?;

    fill_bands(&mut chart, spec.bands, spec.y_scale)?;

    for (i, s) in spec.series.iter().enumerate() {
        let c = colour(i);
        let line = c.stroke_width(2);
        let segs = segments(&s.points, spec.y_scale);
        let anno = if spec.markers {
            let marks: Vec<(f64, f64)> = segs.iter().flatten().copied().collect();
            chart.draw_series(segs.into_iter().map(|seg| PathElement::new(seg, line)))?;
            chart.draw_series(marks.into_iter().map(|p| Circle::new(p, 5, c.filled())))?
        } else {
            chart.draw_series(segs.into_iter().map(|seg| PathElement::new(seg, line)))?
        };
        if spec.legend {
            let label = if s.label.is_empty() {
                format!("series {}", i + 1)
            } else {
                s.label.clone()
            };
            let markers = spec.markers;
            anno.label(label).legend(move |(lx, ly)| {
                let r = if markers { 4 } else { 0 };
                EmptyElement::at((lx + 10, ly))
                    + PathElement::new(vec![(-10, 0), (10, 0)], line)
                    + Circle::new((0, 0), r, c.filled())
            });
        }
    }

    if spec.legend {
        chart
            .configure_series_labels()
            .position(legend_corner(spec))
            .margin(12)
            .legend_area_size(30)
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.35))
            .draw()?;
    }

    if !spec.has_data {
        let (w, h) = root.dim_in_pixel();
        let grey = BLACK.mix(0.5);
        let style = TextStyle::from((FONT, 22).into_font())
            .color(&grey)
            .pos(Pos::new(HPos::Center, VPos::Center));
        root.draw(&Text::new(
            "no finite data",
            (w as i32 / 2, h as i32 / 2),
            style,
        ))?;
    }
    Ok(())
}

/// Fills `bands[i]` (`(x, low, high)`) in the colour of the i-th curve, lighter: one polygon
/// per run of drawable points ([`band_runs`]), drawn before the curves so they lie on top.
fn fill_bands<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    bands: &[Band],
    y: YScale,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    for (i, band) in bands.iter().enumerate() {
        let fill = colour(i).mix(0.2).filled();
        for run in band_runs(band, y) {
            let outline: Vec<(f64, f64)> = run
                .iter()
                .map(|&(x, _, hi)| (x, hi))
                .chain(run.iter().rev().map(|&(x, lo, _)| (x, lo)))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(outline, fill)))?;
        }
    }
    Ok(())
}

/// The runs of consecutive band points that can be drawn (finite; on a log scale, both bounds
/// positive), each of at least two points.
fn band_runs(band: &[(f64, f64, f64)], y: YScale) -> Vec<Vec<(f64, f64, f64)>> {
    let mut runs = vec![Vec::new()];
    for &p in band {
        if usable(&(p.0, p.1), y) && usable(&(p.0, p.2), y) {
            if let Some(r) = runs.last_mut() {
                r.push(p);
            }
        } else {
            runs.push(Vec::new());
        }
    }
    runs.retain(|r| r.len() >= 2);
    runs
}

/// A line plot; writes `<stem>.png` (1000x600) and `<stem>.svg`. Series get distinct colours and a legend
/// (skip legend when a single series has an empty label). Log scale ignores points with y <= 0.
///
/// Non-finite points (and, on a log scale, points with y <= 0) are left out and break the line.
pub(crate) fn line_plot(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    y: YScale,
) -> Result<()> {
    let spec = XySpec::new(title, x_label, y_label, series, &[], y, false);
    write_both(stem, XY_SIZE, &spec)
}

/// A line plot with a filled band under each curve: `bands[i]` (`(x, low, high)`, e.g. a 95 %
/// confidence interval) in the colour of `series[i]`, lighter. Otherwise as `line_plot`;
/// `markers` also marks each point (for a few categorical x values, as [`points_plot`]).
#[allow(clippy::too_many_arguments)]
pub fn band_plot(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    bands: &[Band],
    y: YScale,
    markers: bool,
) -> Result<()> {
    let spec = XySpec::new(title, x_label, y_label, series, bands, y, markers);
    write_both(stem, XY_SIZE, &spec)
}

/// Grouped values against a categorical-ish x (e.g. final KL vs Δ/π for each K_p): draws each series as a line with point markers.
///
/// When there are at most 12 distinct x values, the x ticks sit exactly on them.
pub fn points_plot(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    y: YScale,
) -> Result<()> {
    let spec = XySpec::new(title, x_label, y_label, series, &[], y, true);
    write_both(stem, XY_SIZE, &spec)
}

/// Agents on the ring: a unit circle with one dot per agent at angle x (x in radians, 0 at the right, counter-clockwise),
/// and the target density drawn as a closed curve at radius 1 + 0.5 * rho_d(x)/max(rho_d) (points (x, rho_d)),
/// title on top; writes `<stem>.png` (700x700) and `<stem>.svg`.
///
/// Non-finite positions are skipped; the target curve is omitted when it has no finite, positive maximum
/// (negative densities are drawn as 0).
pub(crate) fn ring_plot(
    stem: &Path,
    title: &str,
    positions: &[f64],
    target: &[(f64, f64)],
) -> Result<()> {
    let agents: Vec<(f64, f64)> = positions
        .iter()
        .filter(|x| x.is_finite())
        .map(|&x| (x.cos(), x.sin()))
        .collect();

    let mut tgt: Vec<(f64, f64)> = target
        .iter()
        .filter(|(x, r)| x.is_finite() && r.is_finite())
        .map(|&(x, r)| (x, r.max(0.0)))
        .collect();
    tgt.sort_by(|a, b| a.0.total_cmp(&b.0));
    let max = tgt.iter().map(|p| p.1).fold(0.0_f64, f64::max);
    let curve: Vec<(f64, f64)> = if max > 0.0 && tgt.len() >= 2 {
        let mut c: Vec<(f64, f64)> = tgt
            .iter()
            .map(|&(x, r)| {
                let rad = 1.0 + 0.5 * r / max;
                (rad * x.cos(), rad * x.sin())
            })
            .collect();
        if let Some(&first) = c.first() {
            c.push(first);
        }
        c
    } else {
        Vec::new()
    };

    let pic = RingSpec {
        title,
        agents,
        curve,
    };
    write_both(stem, RING_SIZE, &pic)
}

/// Agent dots and target curve, already in Cartesian coordinates.
struct RingSpec<'a> {
    title: &'a str,
    agents: Vec<(f64, f64)>,
    curve: Vec<(f64, f64)>,
}

impl Render for RingSpec<'_> {
    fn render<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        render_ring(root, self.title, &self.agents, &self.curve)
    }
}

fn render_ring<DB>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    agents: &[(f64, f64)],
    curve: &[(f64, f64)],
) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let body = root.margin(12, 0, 0, 0).titled(title, (FONT, 26))?;
    let (w, h) = body.dim_in_pixel();
    let side = w.min(h);
    let square = body.shrink(((w - side) / 2, (h - side) / 2), (side, side));

    const R: f64 = 1.85;
    let mut chart = ChartBuilder::on(&square)
        .margin(8)
        .build_cartesian_2d(-R..R, -R..R)?;

    // Circles are drawn as pixel-radius circle elements (rounder than polylines).
    let px_per_unit = {
        let (c, e) = (
            chart.backend_coord(&(0.0, 0.0)),
            chart.backend_coord(&(1.0, 0.0)),
        );
        f64::from(e.0 - c.0)
    };
    let circle = |radius: f64, style: ShapeStyle| {
        Circle::new(
            (0.0, 0.0),
            (radius * px_per_unit).round().max(1.0) as u32,
            style,
        )
    };

    // Reference: faint circle at the density maximum, then the ring itself.
    chart.draw_series(std::iter::once(circle(
        1.5,
        BLACK.mix(0.12).stroke_width(1),
    )))?;
    chart.draw_series(std::iter::once(circle(
        1.0,
        BLACK.mix(0.75).stroke_width(2),
    )))?;

    // Angle ticks and labels at 0, π/2, ±π, −π/2.
    let ticks = [
        (0.0, "0", HPos::Left, VPos::Center),
        (90.0, "π/2", HPos::Center, VPos::Bottom),
        (180.0, "±π", HPos::Right, VPos::Center),
        (270.0, "−π/2", HPos::Center, VPos::Top),
    ];
    let label_colour = BLACK.mix(0.7);
    for (deg, text, hp, vp) in ticks {
        let a: f64 = f64::to_radians(deg);
        let (c, s) = (a.cos(), a.sin());
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(0.94 * c, 0.94 * s), (1.06 * c, 1.06 * s)],
            BLACK.mix(0.75).stroke_width(2),
        )))?;
        let style = TextStyle::from((FONT, 17).into_font())
            .color(&label_colour)
            .pos(Pos::new(hp, vp));
        chart.draw_series(std::iter::once(Text::new(
            text,
            (1.58 * c, 1.58 * s),
            style,
        )))?;
    }

    let tc = colour(3);
    if !curve.is_empty() {
        chart
            .draw_series(std::iter::once(PathElement::new(
                curve.to_vec(),
                tc.stroke_width(2),
            )))?
            .label("target density")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], tc.stroke_width(2)));
    }

    let ac = colour(0);
    let dot = if agents.len() > 300 { 3 } else { 5 };
    chart
        .draw_series(
            agents
                .iter()
                .map(|&p| Circle::new(p, dot, ac.mix(0.8).filled())),
        )?
        .label(format!("agents (N = {})", agents.len()))
        .legend(move |(x, y)| Circle::new((x + 10, y), 5, ac.filled()));

    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .margin(4)
        .legend_area_size(28)
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn temp_dir(name: &str) -> PathBuf {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        std::env::temp_dir().join(format!(
            "ringswarm-plot-{name}-{}-{nanos}-{n}",
            std::process::id()
        ))
    }

    /// Check both files exist and are non-empty, the PNG has the expected size and
    /// the SVG carries the title text.
    fn check(stem: &Path, title: &str, size: (u32, u32)) {
        let png = std::fs::read(with_ext(stem, "png")).expect("png written");
        assert!(png.len() > 100, "png too small");
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "png signature");
        let w = u32::from_be_bytes([png[16], png[17], png[18], png[19]]);
        let h = u32::from_be_bytes([png[20], png[21], png[22], png[23]]);
        assert_eq!((w, h), size);
        let svg = std::fs::read_to_string(with_ext(stem, "svg")).expect("svg written");
        assert!(!svg.is_empty());
        assert!(svg.contains(title), "svg lacks the title {title:?}");
        assert!(svg.contains("<text"), "svg has no text");
    }

    fn kl_series() -> Vec<Series> {
        [1.0, 2.0, 4.0]
            .iter()
            .map(|&kp| Series {
                label: format!("K_p = {kp}"),
                points: (0..200)
                    .map(|i| {
                        let t = f64::from(i) * 0.05;
                        (t, 2.0 * (-kp * t / 3.0).exp() + 1e-3)
                    })
                    .collect(),
            })
            .collect()
    }

    #[test]
    fn line_plot_linear_and_log() {
        let dir = temp_dir("line");
        let series = kl_series();
        let stem = dir.join("nested").join("kl_linear");
        line_plot(
            &stem,
            "KL linear",
            "t [s]",
            "KL(ρ‖ρ_d)",
            &series,
            YScale::Linear,
        )
        .expect("linear plot");
        check(&stem, "KL linear", XY_SIZE);

        let stem = dir.join("kl_log.v1");
        line_plot(&stem, "KL log", "t [s]", "KL", &series, YScale::Log).expect("log plot");
        check(&stem, "KL log", XY_SIZE);
        // The dot in the stem is kept, not replaced.
        assert!(dir.join("kl_log.v1.png").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The band is filled (one polygon per finite run, in the curve's colour, lighter) and its
    /// bounds widen the y range; a non-finite bound breaks the band instead of spoiling it.
    #[test]
    fn band_plot_fills_the_interval() {
        let dir = temp_dir("band");
        let series = vec![Series {
            label: "mean".into(),
            points: vec![(0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 2.0), (4.0, 1.0)],
        }];
        let band: Band = vec![
            (0.0, 0.5, 1.5),
            (1.0, 1.5, 2.5),
            (2.0, f64::NAN, 3.5),
            (3.0, 1.5, 2.5),
            (4.0, 0.5, 9.0),
        ];
        let stem = dir.join("band");
        band_plot(
            &stem,
            "band",
            "x",
            "y",
            &series,
            std::slice::from_ref(&band),
            YScale::Linear,
            false,
        )
        .expect("band plot");
        check(&stem, "band", XY_SIZE);
        let svg = std::fs::read_to_string(stem.with_extension("svg")).expect("svg");
        assert_eq!(
            svg.matches("<polygon").count(),
            2,
            "one polygon per finite run"
        );
        assert_eq!(band_runs(&band, YScale::Linear).len(), 2);
        let spec = XySpec::new(
            "",
            "",
            "",
            &series,
            std::slice::from_ref(&band),
            YScale::Linear,
            false,
        );
        assert!(
            spec.y_range.1 >= 9.0,
            "the band's top is in range: {:?}",
            spec.y_range
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn line_plot_single_unlabelled_series() {
        let dir = temp_dir("single");
        let stem = dir.join("single");
        let s = vec![Series {
            label: String::new(),
            points: vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0), (3.0, 2.0)],
        }];
        line_plot(&stem, "Single", "x", "y", &s, YScale::Linear).expect("plot");
        check(&stem, "Single", XY_SIZE);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let dir = temp_dir("degenerate");
        let empty: Vec<Series> = Vec::new();
        let nan = vec![Series {
            label: "nan".into(),
            points: vec![(f64::NAN, f64::NAN), (f64::INFINITY, 1.0)],
        }];
        let nonpos = vec![Series {
            label: "zero".into(),
            points: vec![(0.0, 0.0), (1.0, -1.0)],
        }];
        let constant = vec![Series {
            label: "const".into(),
            points: vec![(2.0, 5.0), (2.0, 5.0)],
        }];
        let no_points = vec![
            Series {
                label: "a".into(),
                points: vec![],
            },
            Series {
                label: String::new(),
                points: vec![],
            },
        ];
        for (k, s) in [&empty, &nan, &nonpos, &constant, &no_points]
            .into_iter()
            .enumerate()
        {
            for y in [YScale::Linear, YScale::Log] {
                let title = format!("Degenerate {k} {y:?}");
                let stem = dir.join(format!("line_{k}_{y:?}"));
                line_plot(&stem, &title, "x", "y", s, y).expect("line plot");
                check(&stem, &title, XY_SIZE);
                let stem = dir.join(format!("points_{k}_{y:?}"));
                points_plot(&stem, &title, "x", "y", s, y).expect("points plot");
                check(&stem, &title, XY_SIZE);
            }
        }
        let stem = dir.join("ring_empty");
        ring_plot(&stem, "Empty ring", &[], &[]).expect("empty ring");
        check(&stem, "Empty ring", RING_SIZE);
        let stem = dir.join("ring_nan");
        ring_plot(
            &stem,
            "NaN ring",
            &[f64::NAN, 0.5],
            &[(0.0, f64::NAN), (1.0, 0.0), (2.0, 0.0)],
        )
        .expect("nan ring");
        check(&stem, "NaN ring", RING_SIZE);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn points_plot_writes_files() {
        let dir = temp_dir("points");
        let stem = dir.join("final_kl");
        let series: Vec<Series> = [0.5, 1.0, 2.0]
            .iter()
            .map(|&kp| Series {
                label: format!("K_p = {kp}"),
                points: [0.25, 0.5, 0.75, 1.0]
                    .iter()
                    .map(|&d: &f64| (d, 0.02 * d * d / kp + 0.001))
                    .collect(),
            })
            .collect();
        points_plot(&stem, "Final KL", "Δ/π", "final KL", &series, YScale::Log).expect("plot");
        check(&stem, "Final KL", XY_SIZE);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn ring_plot_writes_files() {
        let dir = temp_dir("ring");
        let stem = dir.join("ring");
        let positions: Vec<f64> = (0..40)
            .map(|i| -std::f64::consts::PI + 0.7 + f64::from(i) * 0.09)
            .collect();
        let target: Vec<(f64, f64)> = (0..256)
            .map(|i| {
                let x = -std::f64::consts::PI + f64::from(i) * std::f64::consts::TAU / 256.0;
                (x, 1.0 + 0.8 * (2.0 * x).cos())
            })
            .collect();
        ring_plot(&stem, "Ring t = 10 s", &positions, &target).expect("ring");
        check(&stem, "Ring t = 10 s", RING_SIZE);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// One curve of a [`loglog_plot`]; `dashed` draws it as a dashed line (e.g. a baseline).
#[derive(Clone, Debug, PartialEq)]
pub struct StyledSeries {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

struct LogLog<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    series: &'a [StyledSeries],
}

impl Render for LogLog<'_> {
    fn render<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let pts = self.series.iter().flat_map(|s| s.points.iter().copied());
        let (x0, x1, y0, y1) = positive_bounds(pts);
        let (x0, x1) = (x0 / 1.3, x1 * 1.3);
        let (y0, y1) = (y0 / 1.5, y1 * 1.5);
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 24))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?;
        chart
            .configure_mesh()
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()?;
        draw_styled(&mut chart, self.series)?;
        draw_legend(&mut chart, 15)?;
        Ok(())
    }
}

/// A chart with both axes logarithmic.
type LogChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<LogCoord<f64>, LogCoord<f64>>>;

/// Whether a point can be drawn on log–log axes: finite and positive.
fn positive(x: f64, y: f64) -> bool {
    x.is_finite() && y.is_finite() && x > 0.0 && y > 0.0
}

/// (x_min, x_max, y_min, y_max) of the drawable points, or a decade each way if none.
fn positive_bounds(points: impl Iterator<Item = (f64, f64)>) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in points.filter(|&(x, y)| positive(x, y)) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (1.0, 10.0, 1.0, 10.0)
    } else {
        (x0, x1, y0, y1)
    }
}

/// Every series as a line (dashed where asked) with round markers, each in the legend.
fn draw_styled<'a, DB>(chart: &mut LogChart<'a, DB>, series: &[StyledSeries]) -> Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
{
    for (i, s) in series.iter().enumerate() {
        let c = colour(i);
        let line = c.stroke_width(2);
        let points: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|&(x, y)| positive(x, y))
            .collect();
        let anno = if s.dashed {
            chart.draw_series(DashedLineSeries::new(points.clone(), 8, 6, line))?
        } else {
            chart.draw_series(LineSeries::new(points.clone(), line))?
        };
        let dashed = s.dashed;
        anno.label(s.label.clone()).legend(move |(lx, ly)| {
            let end = if dashed { lx + 8 } else { lx + 20 };
            PathElement::new(vec![(lx, ly), (end, ly)], line)
        });
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
    }
    Ok(())
}

/// The legend box in the upper left, labels at `font_px`.
fn draw_legend<'a, DB>(chart: &mut LogChart<'a, DB>, font_px: u32) -> Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .margin(12)
        .label_font((FONT, font_px))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.35))
        .draw()?;
    Ok(())
}

/// A log-log plot with markers (e.g. tick time against N); writes `<stem>.png` and `.svg`.
/// Points that are not finite and positive are left out.
pub fn loglog_plot(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[StyledSeries],
) -> Result<()> {
    let pic = LogLog {
        title,
        x_label,
        y_label,
        series,
    };
    write_both(stem, XY_SIZE, &pic)
}
