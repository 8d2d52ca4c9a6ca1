//! PNG plots of the report (plotters, with the bundled font of `dcm-plot`).

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plot: {e:?}")
}

/// One line of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label (empty: no legend entry).
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Line width (1 = a thin tail line, 2 = a median line).
    pub width: u32,
    /// Points (NaNs are skipped).
    pub points: Vec<(f64, f64)>,
}

/// A chart panel.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Title.
    pub title: String,
    /// x axis label.
    pub x_desc: String,
    /// y axis label.
    pub y_desc: String,
    /// Log x axis.
    pub x_log: bool,
    /// Log y axis.
    pub y_log: bool,
    /// Lines.
    pub series: Vec<Series>,
    /// Horizontal reference lines (value, label).
    pub hlines: Vec<(f64, String)>,
}

/// A short axis label: integers above 10, one decimal above 1, else two significant digits.
fn compact(v: f64) -> String {
    let a = v.abs();
    if a >= 10.0 || a == 0.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn range(v: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite() && (!log || *x > 0.0)) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (if log { 0.1 } else { 0.0 }, 1.0);
    }
    if log {
        (lo / 1.5, hi * 1.5)
    } else {
        let pad = ((hi - lo) * 0.08).max(1e-9);
        ((lo - pad).min(0.0f64.max(lo - pad)), hi + pad)
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    p: &Panel,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let xs = p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0));
    let (x0, x1) = range(xs, p.x_log);
    let ys = p
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|q| q.1))
        .chain(p.hlines.iter().map(|h| h.0));
    let (y0, y1) = range(ys, p.y_log);
    let mut b = ChartBuilder::on(area);
    b.caption(&p.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(38)
        .y_label_area_size(62);
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            let fmt = |v: &f64| compact(*v);
            chart
                .configure_mesh()
                .x_labels(if p.x_log { 6 } else { 10 })
                .y_labels(8)
                .x_label_formatter(&fmt)
                .y_label_formatter(&fmt)
                .x_desc(p.x_desc.as_str())
                .y_desc(p.y_desc.as_str())
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(err)?;
            for (v, label) in &p.hlines {
                let c = BLACK.mix(0.6);
                chart
                    .draw_series(LineSeries::new(vec![(x0, *v), (x1, *v)], c.stroke_width(1)))
                    .map_err(err)?
                    .label(label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c));
            }
            for s in &p.series {
                let pts: Vec<(f64, f64)> = s
                    .points
                    .iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite() && (!p.y_log || *y > 0.0))
                    .collect();
                let c = s.color;
                let style = if s.width >= 2 {
                    c.stroke_width(s.width)
                } else {
                    c.mix(0.7).stroke_width(1)
                };
                let ann = chart
                    .draw_series(LineSeries::new(pts.clone(), style))
                    .map_err(err)?;
                if !s.label.is_empty() {
                    let w = s.width;
                    ann.label(s.label.as_str()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(w))
                    });
                }
                if s.width >= 2 {
                    chart
                        .draw_series(pts.iter().map(|q| Circle::new(*q, 3, c.filled())))
                        .map_err(err)?;
                } else {
                    chart
                        .draw_series(pts.iter().map(|q| Cross::new(*q, 3, c.stroke_width(1))))
                        .map_err(err)?;
                }
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.5))
                .label_font(("sans-serif", 12))
                .draw()
                .map_err(err)?;
        }};
    }
    match (p.x_log, p.y_log) {
        (true, true) => body!(
            b.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(err)?
        ),
        (true, false) => body!(
            b.build_cartesian_2d((x0..x1).log_scale(), y0..y1)
                .map_err(err)?
        ),
        (false, true) => body!(
            b.build_cartesian_2d(x0..x1, (y0..y1).log_scale())
                .map_err(err)?
        ),
        (false, false) => body!(b.build_cartesian_2d(x0..x1, y0..y1).map_err(err)?),
    }
    Ok(())
}

/// Draws `panels` side by side (`cols` per row) into `path`.
pub fn figure(path: &Path, panels: &[Panel], cols: usize, panel_size: (u32, u32)) -> Result<()> {
    dcm_plot::register_font();
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(
        path,
        (panel_size.0 * cols as u32, panel_size.1 * rows as u32),
    )
    .into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let areas = root.split_evenly((rows, cols));
    for (a, p) in areas.iter().zip(panels) {
        draw_panel(a, p)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_figure() {
        let dir = std::env::temp_dir().join(format!("dcm-bench-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = Panel {
            title: "t".into(),
            x_desc: "x".into(),
            y_desc: "y".into(),
            x_log: true,
            y_log: true,
            series: vec![Series {
                label: "a".into(),
                color: dcm_plot::color(0),
                width: 2,
                points: vec![(1.0, 2.0), (10.0, 30.0), (100.0, f64::NAN)],
            }],
            hlines: vec![(5.0, "target".into())],
        };
        let path = dir.join("f.png");
        figure(
            &path,
            &[
                p.clone(),
                Panel {
                    x_log: false,
                    y_log: false,
                    ..p
                },
            ],
            2,
            (300, 200),
        )
        .unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 1000);
        std::fs::remove_dir_all(dir).unwrap();
    }
}
