//! Reads the fleet's ground-truth record (`truth.csv`) and reports: the progress line, the
//! run summary (`summary.md`) and plots (`metrics.png`: lambda_2 under both truths and
//! D_min over time; `trajectories.png`: the true paths on the map).

use anyhow::{Context, Result};
use dcm_config::Site;
use dcm_core::Vec2;
use plotters::prelude::*;
use std::path::Path;

/// One parsed row of truth.csv.
struct Row {
    t: f64,
    min_dist: f64,
    min_clear: f64,
    l2s: f64,
    l2n: f64,
    /// Control points.
    p: Vec<Vec2>,
    stopped: Vec<bool>,
}

fn parse(path: &Path) -> Result<(Vec<String>, Vec<Row>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let n = header.iter().filter(|h| h.starts_with("px")).count();
    let mut rows = vec![];
    for line in lines {
        let v: Vec<&str> = line.split(',').collect();
        if v.len() != header.len() {
            continue; // a partially flushed last line
        }
        let f = |name: &str| {
            col(name)
                .and_then(|c| v[c].parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        let p = (0..n)
            .map(|i| Vec2::new(f(&format!("px{i}")), f(&format!("py{i}"))))
            .collect();
        let stopped = (0..n).map(|i| f(&format!("stopped{i}")) != 0.0).collect();
        rows.push(Row {
            t: f("t_s"),
            min_dist: f("min_dist_m"),
            min_clear: f("min_clearance_m"),
            l2s: f("lambda2_smooth"),
            l2n: f("lambda2_nearest"),
            p,
            stopped,
        });
    }
    Ok((header, rows))
}

fn goal_dist(p: &[Vec2], goals: &[Vec2]) -> f64 {
    p.iter()
        .zip(goals)
        .map(|(a, b)| (a - b).norm())
        .sum::<f64>()
        / p.len().max(1) as f64
}

/// The once-a-second progress line (None until the fleet has written a row).
pub fn progress_line(path: &Path, goals: &[Vec2]) -> Option<String> {
    let (_, rows) = parse(path).ok()?;
    let last = rows.last()?;
    let min_l2 = rows.iter().map(|r| r.l2s).fold(f64::INFINITY, f64::min);
    Some(format!(
        "sim t={:5.1}s  lambda2 smooth={:.3} (min so far {:.3})  D_min={:.3} m  mean distance to task places {:.2} m  stopped {}",
        last.t,
        last.l2s,
        min_l2,
        last.min_dist.min(last.min_clear),
        goal_dist(&last.p, goals),
        last.stopped.iter().filter(|s| **s).count()
    ))
}

/// Writes summary.md and the plots; returns the summary text.
pub fn write(truth: &Path, site: &Site, out: &Path) -> Result<String> {
    let (_, rows) = parse(truth)?;
    let goals = site.scenario.goals();
    let r_s = site.scenario.control.r_s;
    let (Some(first), Some(last)) = (rows.first(), rows.last()) else {
        anyhow::bail!("{} has no rows", truth.display());
    };
    let min = |f: fn(&Row) -> f64| rows.iter().map(f).fold(f64::INFINITY, f64::min);
    let lost_s = rows.iter().filter(|r| r.l2s <= 0.0).count();
    let lost_n = rows.iter().filter(|r| r.l2n <= 0.0).count();
    let s = format!(
        "# dcm-stack run: {}\n\n| metric | value |\n|---|---|\n| simulated time | {:.1} s ({} truth rows) |\n| min lambda_2 (smooth truth) | {:.3} ({} rows with lambda_2 = 0) |\n| min lambda_2 (nearest truth) | {:.3} ({} rows with lambda_2 = 0) |\n| min robot-robot distance | {:.3} m (R_s = {r_s} m) |\n| min clearance to obstacles | {:.3} m |\n| mean distance to task places | {:.2} m -> {:.2} m |\n",
        site.config.name,
        last.t,
        rows.len(),
        min(|r| r.l2s),
        lost_s,
        min(|r| r.l2n),
        lost_n,
        min(|r| r.min_dist),
        min(|r| r.min_clear),
        goal_dist(&first.p, &goals),
        goal_dist(&last.p, &goals),
    );
    std::fs::write(out.join("summary.md"), &s)?;
    dcm_plot::register_font();
    plot_metrics(&rows, r_s, &out.join("metrics.png"))?;
    let world = dcm_world::World::load(&site.config.world)?;
    plot_paths(&rows, &goals, &world.map, &out.join("trajectories.png"))?;
    Ok(s)
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plot: {e:?}")
}

fn plot_metrics(rows: &[Row], r_s: f64, path: &Path) -> Result<()> {
    let root = BitMapBackend::new(path, (1200, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 2));
    let t_max = rows.last().map_or(1.0, |r| r.t).max(1e-3);
    let l2_max = rows.iter().map(|r| r.l2s.max(r.l2n)).fold(0.5, f64::max) * 1.1;
    let mut c = ChartBuilder::on(&panels[0])
        .caption(
            "lambda_2 of the true graph (blue: smooth, red: nearest)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..t_max, 0.0..l2_max)
        .map_err(err)?;
    c.configure_mesh().draw().map_err(err)?;
    c.draw_series(LineSeries::new(
        rows.iter().map(|r| (r.t, r.l2s)),
        BLUE.stroke_width(2),
    ))
    .map_err(err)?;
    c.draw_series(LineSeries::new(
        rows.iter().map(|r| (r.t, r.l2n)),
        RED.stroke_width(1),
    ))
    .map_err(err)?;
    let d_max = rows
        .iter()
        .map(|r| r.min_dist.min(r.min_clear))
        .fold(0.5, f64::max)
        * 1.1;
    let mut c = ChartBuilder::on(&panels[1])
        .caption(
            "D_min to robots/obstacles (m), R_s in black",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..t_max, 0.0..d_max)
        .map_err(err)?;
    c.configure_mesh().draw().map_err(err)?;
    c.draw_series(LineSeries::new(
        rows.iter().map(|r| (r.t, r.min_dist.min(r.min_clear))),
        BLUE.stroke_width(2),
    ))
    .map_err(err)?;
    c.draw_series(LineSeries::new(vec![(0.0, r_s), (t_max, r_s)], BLACK))
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

fn plot_paths(
    rows: &[Row],
    goals: &[Vec2],
    map: &dcm_world::OccupancyMap,
    path: &Path,
) -> Result<()> {
    let b = map.bounds();
    let w = 700u32;
    let h = ((b.max.y - b.min.y) / (b.max.x - b.min.x) * f64::from(w)) as u32;
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut c = ChartBuilder::on(&root)
        .margin(10)
        .build_cartesian_2d(b.min.x..b.max.x, b.min.y..b.max.y)
        .map_err(err)?;
    let res = map.resolution();
    c.draw_series(map.occupied_centers().iter().map(|p| {
        Rectangle::new(
            [
                (p.x - res / 2.0, p.y - res / 2.0),
                (p.x + res / 2.0, p.y + res / 2.0),
            ],
            RGBColor(90, 90, 90).filled(),
        )
    }))
    .map_err(err)?;
    let colors = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    let n = rows.first().map_or(0, |r| r.p.len());
    for i in 0..n {
        let col = colors[i % colors.len()];
        c.draw_series(LineSeries::new(
            rows.iter().map(|r| (r.p[i].x, r.p[i].y)),
            col.stroke_width(2),
        ))
        .map_err(err)?;
        if let Some(g) = goals.get(i) {
            c.draw_series(std::iter::once(Cross::new(
                (g.x, g.y),
                8,
                col.stroke_width(3),
            )))
            .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}
