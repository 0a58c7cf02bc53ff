//! Draws a [`Figure`] as SVG (into a string) with `plotters`: stacked panels, axis labels
//! with units, legends. Layout only: the data come decimated from [`super::compute`].

use super::{Figure, Kind, Panel, ReportError, Series};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::error::Error;

type Draw = Result<(), Box<dyn Error>>;

/// Width of a figure and height of one panel [px].
const WIDTH: u32 = 1000;
const PANEL_HEIGHT: u32 = 420;
const TITLE_HEIGHT: u32 = 40;

/// The palette, by [`Series::color`]: truth black, scale grey, then blue, orange, red,
/// green.
const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 0, 0),
    RGBColor(140, 140, 140),
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// The figure as an SVG document.
pub fn svg(fig: &Figure) -> Result<String, ReportError> {
    let mut out = String::new();
    draw_figure(fig, &mut out).map_err(|e| ReportError::Plot {
        file: fig.file.clone(),
        detail: e.to_string(),
    })?;
    Ok(out)
}

fn draw_figure(fig: &Figure, out: &mut String) -> Draw {
    let n = fig.panels.len().max(1);
    let height = TITLE_HEIGHT + PANEL_HEIGHT * n as u32;
    let root = SVGBackend::with_string(out, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(&fig.title, ("sans-serif", 22))?;
    for (panel, area) in fig.panels.iter().zip(root.split_evenly((n, 1))) {
        draw_panel(&area, panel)?;
    }
    root.present()?;
    Ok(())
}

/// The data range of a panel along one axis (positive values only on a log axis), padded.
fn range(p: &Panel, pick: impl Fn(&(f64, f64)) -> f64, log: bool, pad: bool) -> (f64, f64) {
    let mut values: Vec<f64> = p
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(&pick))
        .collect();
    if pad {
        // Band tops count on the vertical axis.
        values.extend(p.series.iter().flat_map(|s| s.upper.iter().copied()));
    }
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return if log { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        let (a, b) = (lo.log10(), hi.log10().max(lo.log10() + 0.1));
        let m = if pad { 0.05 * (b - a) } else { 0.0 };
        (10f64.powf(a - m), 10f64.powf(b + m))
    } else {
        // A constant series gets a range around it.
        let mid = 0.5 * (lo + hi);
        let min_span = (1e-6 * mid.abs()).max(1e-300);
        let (lo, hi) = if hi - lo < min_span {
            (mid - 0.5 * min_span, mid + 0.5 * min_span)
        } else {
            (lo, hi)
        };
        let m = if pad { 0.06 } else { 0.01 } * (hi - lo);
        (lo - m, hi + m)
    }
}

/// Tick labels: plain numbers in a readable range, otherwise `1e-6` style.
fn tick(v: &f64) -> String {
    let a = v.abs();
    if *v == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.1e}");
        s.replace(".0e", "e")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

fn draw_panel(area: &DrawingArea<SVGBackend, Shift>, p: &Panel) -> Draw {
    let (x0, x1) = range(p, |q| q.0, p.log_x, false);
    let (y0, y1) = p
        .y_range
        .unwrap_or_else(|| range(p, |q| q.1, p.log_y, true));
    match (p.log_x, p.log_y) {
        (false, false) => chart(area, p, x0..x1, y0..y1),
        (true, true) => chart(area, p, (x0..x1).log_scale(), (y0..y1).log_scale()),
        (true, false) => chart(area, p, (x0..x1).log_scale(), y0..y1),
        (false, true) => chart(area, p, x0..x1, (y0..y1).log_scale()),
    }
}

/// The corner of the panel with the fewest data points near it, for the legend.
fn legend_corner(p: &Panel, x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    let norm = |v: f64, (a, b): (f64, f64), log: bool| {
        if log {
            (v.max(f64::MIN_POSITIVE).log10() - a.log10()) / (b.log10() - a.log10())
        } else {
            (v - a) / (b - a)
        }
    };
    let mut count = [0usize; 4];
    for s in &p.series {
        for &(px, py) in &s.points {
            let (u, v) = (norm(px, x, p.log_x), norm(py, y, p.log_y));
            if u < 0.4 && v > 0.65 {
                count[0] += 1;
            }
            if u > 0.6 && v > 0.65 {
                count[1] += 1;
            }
            if u < 0.4 && v < 0.35 {
                count[2] += 1;
            }
            if u > 0.6 && v < 0.35 {
                count[3] += 1;
            }
        }
    }
    let order = [1, 0, 3, 2];
    let best = order.into_iter().min_by_key(|&i| count[i]).unwrap_or(1);
    match best {
        0 => SeriesLabelPosition::UpperLeft,
        2 => SeriesLabelPosition::LowerLeft,
        3 => SeriesLabelPosition::LowerRight,
        _ => SeriesLabelPosition::UpperRight,
    }
}

fn chart<X, Y>(area: &DrawingArea<SVGBackend, Shift>, p: &Panel, x: X, y: Y) -> Draw
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 17))
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(80)
        .build_cartesian_2d(x, y)?;
    let xr = chart.x_range();
    let yr = chart.y_range();
    chart
        .configure_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .axis_desc_style(("sans-serif", 15))
        .label_style(("sans-serif", 13))
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()?;
    for s in p.series.iter().filter(|s| s.kind == Kind::Band) {
        draw_series(&mut chart, s, p)?;
    }
    for s in p.series.iter().filter(|s| s.kind != Kind::Band) {
        draw_series(&mut chart, s, p)?;
    }
    chart
        .configure_series_labels()
        .position(legend_corner(p, (xr.start, xr.end), (yr.start, yr.end)))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(120, 120, 120))
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

fn draw_series<X, Y>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, Y>>,
    s: &Series,
    p: &Panel,
) -> Draw
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let c = color(s.color);
    let ok = |q: &(f64, f64)| {
        q.0.is_finite() && q.1.is_finite() && (!p.log_x || q.0 > 0.0) && (!p.log_y || q.1 > 0.0)
    };
    // What lies outside a given vertical range is drawn at its edge.
    let clamp = |q: (f64, f64)| match p.y_range {
        Some((lo, hi)) => (q.0, q.1.clamp(lo, hi)),
        None => q,
    };
    let points: Vec<(f64, f64)> = s.points.iter().copied().filter(ok).map(clamp).collect();
    let width = if s.color == 0 { 3 } else { 2 };
    let style = c.stroke_width(width);
    let label = s.label.clone();
    match s.kind {
        Kind::Line => {
            chart
                .draw_series(LineSeries::new(points, style))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], style));
        }
        Kind::Dashed => {
            chart
                .draw_series(DashedLineSeries::new(points, 8, 5, style))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], style));
        }
        Kind::Markers | Kind::LineMarkers => {
            if s.kind == Kind::LineMarkers {
                chart.draw_series(LineSeries::new(points.clone(), style))?;
            }
            chart
                .draw_series(points.iter().map(|&q| Circle::new(q, 4, c.filled())))?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 11, y), 4, c.filled()));
        }
        Kind::Band => {
            let mut outline: Vec<(f64, f64)> = s.points.clone();
            outline.extend(s.points.iter().zip(&s.upper).rev().map(|(q, &u)| (q.0, u)));
            outline.retain(ok);
            let outline: Vec<(f64, f64)> = outline.into_iter().map(clamp).collect();
            let fill = c.mix(0.22).filled();
            chart
                .draw_series(std::iter::once(Polygon::new(outline, fill)))?
                .label(label)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 22, y + 5)], fill));
        }
    }
    Ok(())
}
