//! PNG plots: the three metrics over time (the paper's Fig. numerical), trajectories on the
//! map with the maintained tree (Fig. our_simulation), the learned h contour beside the
//! ground truth (Fig. prediction), and the sweep's error bars (Fig. qua).

use crate::run::{Env, RunResult};
use crate::sweep::SweepRow;
use anyhow::{Result, anyhow};
use dcm_core::Vec2;
use dcm_core::gp::OnlineGp;
use dcm_core::link::{BarrierForm, GpLinkModel, LinkEval, LinkModel, LinkQuery};
use dcm_plot::color;
use dcm_world::RssiField;
use plotters::prelude::*;
use std::path::Path;

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plot: {e:?}")
}

/// Fig. numerical: D_min, lambda_2 (smooth solid, nearest dashed-looking thin) and average
/// perturbation over time, one line per run.
pub fn metrics(runs: &[RunResult], r_s: f64, dt: f64, path: &Path) -> Result<()> {
    dcm_plot::register_font();
    let root = BitMapBackend::new(path, (1500, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 3));
    let steps = runs.iter().map(|r| r.records.len()).max().unwrap_or(1);
    let t_max = steps as f64 * dt;
    type Getter = fn(&crate::run::StepRecord) -> f64;
    let series: [(&str, Getter); 3] = [
        ("D_min to robots/obstacles (m)", |r| {
            r.d_min_robots.min(r.d_min_obstacles)
        }),
        ("algebraic connectivity (smooth truth)", |r| {
            r.lambda2_smooth
        }),
        ("average control perturbation", |r| r.perturbation),
    ];
    for (panel, (title, get)) in panels.iter().zip(series) {
        let mut y_max = 0.0f64;
        for r in runs {
            for rec in &r.records {
                y_max = y_max.max(get(rec));
            }
        }
        let y_max = if y_max > 0.0 { y_max * 1.1 } else { 1.0 };
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_max, 0.0..y_max)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .light_line_style(WHITE)
            .draw()
            .map_err(err)?;
        for (k, r) in runs.iter().enumerate() {
            let c = color(k);
            chart
                .draw_series(LineSeries::new(
                    r.records.iter().map(|rec| (rec.step as f64 * dt, get(rec))),
                    c.stroke_width(2),
                ))
                .map_err(err)?
                .label(r.method.label())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
        }
        if title.starts_with("D_min") {
            chart
                .draw_series(LineSeries::new(
                    vec![(0.0, r_s), (t_max, r_s)],
                    BLACK.stroke_width(1),
                ))
                .map_err(err)?
                .label("R_s")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

fn map_chart<'a, DB: DrawingBackend + 'a>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    map: &dcm_world::OccupancyMap,
    caption: &str,
) -> Result<
    ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
> {
    let b = map.bounds();
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(b.min.x..b.max.x, b.min.y..b.max.y)
        .map_err(err)?;
    chart.configure_mesh().disable_mesh().draw().map_err(err)?;
    let res = map.resolution();
    chart
        .draw_series(map.occupied_centers().iter().map(|c| {
            Rectangle::new(
                [
                    (c.x - res / 2.0, c.y - res / 2.0),
                    (c.x + res / 2.0, c.y + res / 2.0),
                ],
                RGBColor(90, 90, 90).filled(),
            )
        }))
        .map_err(err)?;
    Ok(chart)
}

/// Fig. our_simulation: trajectories on the map, start (circle) and task place (cross), and
/// the tree maintained at the last step.
pub fn trajectories(env: &Env, run: &RunResult, goals: &[Vec2], path: &Path) -> Result<()> {
    dcm_plot::register_font();
    let b = env.map.bounds();
    let w = 800u32;
    let h = ((b.max.y - b.min.y) / (b.max.x - b.min.x) * f64::from(w)) as u32 + 40;
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = map_chart(
        &root,
        &env.map,
        &format!("{}: trajectories and final tree", run.method.label()),
    )?;
    let n = run.final_x.len();
    for (i, goal) in goals.iter().enumerate().take(n) {
        let c = color(i);
        chart
            .draw_series(LineSeries::new(
                run.records.iter().map(|r| (r.x[i].x, r.x[i].y)),
                c.stroke_width(2),
            ))
            .map_err(err)?;
        if let Some(first) = run.records.first() {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (first.x[i].x, first.x[i].y),
                    5,
                    c.filled(),
                )))
                .map_err(err)?;
        }
        chart
            .draw_series(std::iter::once(Cross::new(
                (goal.x, goal.y),
                8,
                c.stroke_width(3),
            )))
            .map_err(err)?;
        let p = run.final_x[i];
        chart
            .draw_series(std::iter::once(Circle::new(
                (p.x, p.y),
                8,
                c.stroke_width(2),
            )))
            .map_err(err)?;
    }
    if let Some(last) = run.records.last() {
        for e in &last.report.tree {
            let (a, bb) = (last.x[e.a], last.x[e.b]);
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(a.x, a.y), (bb.x, bb.y)],
                    6,
                    4,
                    RED.stroke_width(2),
                ))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

fn heat(v: f64, lo: f64, hi: f64) -> RGBColor {
    let t = ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
    // blue -> white -> red
    if t < 0.5 {
        let s = t * 2.0;
        RGBColor((255.0 * s) as u8, (255.0 * s) as u8, 255)
    } else {
        let s = (1.0 - t) * 2.0;
        RGBColor(255, (255.0 * s) as u8, (255.0 * s) as u8)
    }
}

/// Fig. prediction: for the link tx -> (receiver anywhere), with tx fixed at robot `tx`'s
/// start, the ground truth R - eps (smooth truth) beside the learned h after the first step
/// and at the end; the 0-level set is drawn in black.
pub fn prediction(
    env: &Env,
    run: &RunResult,
    form: BarrierForm,
    prior: dcm_core::prior::PriorMean,
    eps: f64,
    tx_robot: usize,
    path: &Path,
) -> Result<()> {
    dcm_plot::register_font();
    let (Some(first), Some(last)) = (&run.gp_first, &run.gp_last) else {
        return Ok(());
    };
    let Some(rec0) = run.records.first() else {
        return Ok(());
    };
    let tx = rec0.x[tx_robot];
    let b = env.map.bounds();
    let step = 0.05;
    let nx = ((b.max.x - b.min.x) / step) as usize;
    let ny = ((b.max.y - b.min.y) / step) as usize;
    let mut pts = Vec::with_capacity(nx * ny);
    for iy in 0..ny {
        for ix in 0..nx {
            pts.push(Vec2::new(
                b.min.x + (ix as f64 + 0.5) * step,
                b.min.y + (iy as f64 + 0.5) * step,
            ));
        }
    }
    let truth: Vec<f64> = pts.iter().map(|p| env.smooth.rssi(tx, *p) - eps).collect();
    let eval = |gp: &OnlineGp| -> Vec<f64> {
        let mut m = GpLinkModel::new(gp.clone(), form, 512).with_prior(prior, eps);
        let q: Vec<LinkQuery> = pts.iter().map(|p| LinkQuery::at(tx, *p)).collect();
        let mut out = vec![LinkEval::default(); q.len()];
        m.eval(&q, &mut out);
        out.iter().map(|e| e.h).collect()
    };
    let fields = [
        ("ground truth R - eps (smooth)", truth),
        ("learned h after step 1", eval(first)),
        ("learned h at the end", eval(last)),
    ];
    let w = 600u32;
    let h = ((b.max.y - b.min.y) / (b.max.x - b.min.x) * f64::from(w)) as u32 + 40;
    let root = BitMapBackend::new(path, (3 * w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 3));
    for (panel, (title, vals)) in panels.iter().zip(fields.iter()) {
        let mut chart = map_chart(panel, &env.map, title)?;
        chart
            .draw_series(pts.iter().zip(vals.iter()).map(|(p, v)| {
                let c = if v.abs() < 0.25 {
                    BLACK
                } else {
                    heat(*v, -10.0, 10.0)
                };
                Rectangle::new(
                    [
                        (p.x - step / 2.0, p.y - step / 2.0),
                        (p.x + step / 2.0, p.y + step / 2.0),
                    ],
                    c.filled(),
                )
            }))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                (tx.x, tx.y),
                8,
                GREEN.filled(),
            )))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Fig. qua: mean and standard deviation per team size of D_min, lambda_2 and perturbation,
/// and the mean task progress (the fraction of the way to the task places; issue 13's
/// comparison with the oracle).
pub fn sweep(rows: &[SweepRow], path: &Path) -> Result<()> {
    dcm_plot::register_font();
    let root = BitMapBackend::new(path, (2000, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 4));
    let mut methods: Vec<String> = rows.iter().map(|r| r.method.clone()).collect();
    methods.dedup();
    methods.sort();
    methods.dedup();
    let sizes: Vec<usize> = {
        let mut s: Vec<usize> = rows.iter().map(|r| r.n).collect();
        s.sort();
        s.dedup();
        s
    };
    let x_max = sizes.last().copied().unwrap_or(1) as f64 + 3.0;
    type Getter = fn(&SweepRow) -> (f64, f64);
    let metrics: [(&str, Getter); 4] = [
        ("D_min (m)", |r| (r.d_min.0, r.d_min.1)),
        ("min algebraic connectivity (smooth)", |r| {
            (r.lambda2.0, r.lambda2.1)
        }),
        ("average control perturbation", |r| {
            (r.perturbation.0, r.perturbation.1)
        }),
        ("task progress (mean over trials)", |r| (r.progress, 0.0)),
    ];
    for (panel, (title, get)) in panels.iter().zip(metrics) {
        let y_max = rows
            .iter()
            .map(|r| {
                let (m, s) = get(r);
                m + s
            })
            .fold(0.0f64, f64::max)
            .max(1e-3)
            * 1.15;
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("team size")
            .light_line_style(WHITE)
            .draw()
            .map_err(err)?;
        for (k, m) in methods.iter().enumerate() {
            let c = color(k);
            let off = (k as f64 - 1.0) * 0.6;
            let pts: Vec<(f64, f64, f64)> = rows
                .iter()
                .filter(|r| &r.method == m)
                .map(|r| {
                    let (mu, sd) = get(r);
                    (r.n as f64 + off, mu, sd)
                })
                .collect();
            chart
                .draw_series(pts.iter().map(|&(x, mu, sd)| {
                    ErrorBar::new_vertical(x, (mu - sd).max(0.0), mu, mu + sd, c.filled(), 8)
                }))
                .map_err(err)?
                .label(m.clone())
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, c.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// A recording seen from above (the README's picture when the Foxglove app cannot run): each
/// robot's path from `/tf`, the last tree from `/dcm/tree` at the last poses, red where a
/// direction has h < 0 and green where both are certified, and the task places of the last
/// `/scene`.
pub fn recording(
    map: &dcm_world::OccupancyMap,
    rec: &dcm_record::reader::Recording,
    title: &str,
    path: &Path,
) -> Result<()> {
    use dcm_record::foxglove::messages::{FrameTransforms, SceneUpdate};
    use dcm_record::topics::{self, Tree};
    use std::collections::BTreeMap;
    dcm_plot::register_font();
    let mut paths: BTreeMap<u16, Vec<(f64, f64)>> = BTreeMap::new();
    for m in rec.topic(topics::TF) {
        let tf: FrameTransforms = m.proto()?;
        for t in tf.transforms {
            let (Some(id), Some(p)) = (
                t.child_frame_id
                    .strip_prefix("robot_")
                    .and_then(|i| i.parse::<u16>().ok()),
                t.translation,
            ) else {
                continue;
            };
            paths.entry(id).or_default().push((p.x, p.y));
        }
    }
    if paths.is_empty() {
        anyhow::bail!("the recording has no /tf poses");
    }
    let b = map.bounds();
    let w = 800u32;
    let h = ((b.max.y - b.min.y) / (b.max.x - b.min.x) * f64::from(w)) as u32 + 40;
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = map_chart(&root, map, title)?;
    for (k, (_, pts)) in paths.iter().enumerate() {
        let c = color(k);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
            .map_err(err)?;
        if let (Some(&a), Some(&z)) = (pts.first(), pts.last()) {
            chart
                .draw_series([
                    Circle::new(a, 5, c.filled()),
                    Circle::new(z, 8, c.stroke_width(2)),
                ])
                .map_err(err)?;
        }
    }
    if let Some(scene) = rec.topic(topics::SCENE).last() {
        let s: SceneUpdate = scene.proto()?;
        for e in s.entities.iter().filter(|e| e.id == "goals") {
            for (k, c) in e.cubes.iter().enumerate() {
                if let Some(p) = c.pose.and_then(|p| p.position) {
                    chart
                        .draw_series([Cross::new((p.x, p.y), 8, color(k).stroke_width(3))])
                        .map_err(err)?;
                }
            }
        }
    }
    if let Some(t) = rec.topic(topics::TREE).last() {
        let t: Tree = t.json()?;
        for e in &t.edges {
            let (Some(a), Some(bb)) = (
                paths.get(&e.a).and_then(|p| p.last()),
                paths.get(&e.b).and_then(|p| p.last()),
            ) else {
                continue;
            };
            let h = match (e.h_ab, e.h_ba) {
                (Some(x), Some(y)) => x.min(y),
                _ => f64::NAN,
            };
            let c = if h >= 0.0 { RGBColor(20, 160, 40) } else { RED };
            chart
                .draw_series(LineSeries::new(vec![*a, *bb], c.stroke_width(3)))
                .map_err(err)?;
            chart
                .draw_series([Text::new(
                    format!("{h:.1}"),
                    ((a.0 + bb.0) / 2.0, (a.1 + bb.1) / 2.0),
                    ("sans-serif", 14),
                )])
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}
